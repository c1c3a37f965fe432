"""The shipped general detector (`general-small.pt`, trained on simulated buildings; see README.md)."""
from __future__ import annotations

from pathlib import Path

from models.config import ModelError

GENERAL_SMALL = "general-small.pt"


def shipped_general_path(must_exist: bool = True) -> Path:
    """Path of the shipped small general detector; ModelError if it is missing and must exist."""
    path = Path(__file__).with_name(GENERAL_SMALL)
    if must_exist and not path.is_file():
        raise ModelError(f"the shipped general detector {path} is missing; train one with "
                         "doorqual train-general --dataset DIR --out CKPT and pass --model CKPT")
    return path
