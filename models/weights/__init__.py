"""The shipped general detector (`general-mnv2-oid.pt`: a MobileNetV2 backbone pretrained on Open
Images, trained on simulated buildings and real photos; see README.md), and the `small` detector
shipped before it (`general-small.pt`), whose transformer the shipped one's recipe starts from."""
from __future__ import annotations

from pathlib import Path

from models.config import ModelError

GENERAL_DETECTOR = "general-mnv2-oid.pt"


def shipped_general_path(must_exist: bool = True) -> Path:
    """Path of the shipped general detector; ModelError if it is missing and must exist."""
    path = Path(__file__).with_name(GENERAL_DETECTOR)
    if must_exist and not path.is_file():
        raise ModelError(f"the shipped general detector {path} is missing; train one with "
                         "doorqual train-general --dataset DIR --out CKPT and pass --model CKPT")
    return path
