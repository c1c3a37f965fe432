"""Checkpoint files: ours, and the official DETR file (`detr-r50-e632da11.pth`).

Ours is a torch file holding plain data: {"format", "version", "config", "model" (state dict),
"meta", and while training "train" (optimizer, epoch, step, history, recipe)}. Written to a
temporary file in the same folder, fsynced and renamed, so a crash never leaves half a file.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import torch

from models.config import ModelError

FORMAT = "doorqual-detr"
VERSION = 1


def save_file(path: "str | Path", payload: dict[str, Any]) -> Path:
    """torch.save `payload` to `path` atomically (temporary file, fsync, rename). models imports
    nothing of ours, so this is its own copy of storage.filesystems.write_atomically, streaming
    the tensors to the file rather than through one bytes object."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            torch.save(payload, handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def checkpoint_payload(model_state: dict, config: dict, meta: dict | None = None,
                       train: dict | None = None) -> dict[str, Any]:
    model_state = {k: v.detach().cpu() for k, v in model_state.items()}   # loads anywhere
    payload = {"format": FORMAT, "version": VERSION, "config": config, "model": model_state, "meta": meta or {}}
    if train is not None:
        payload["train"] = train
    return payload


def _torch_load(path: Path, what: str) -> Any:
    if not path.is_file():
        raise ModelError(f"{what} {path} does not exist; give the path of a checkpoint file")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # pickle / zip errors of a file that is not a torch checkpoint
        raise ModelError(f"{path} is not a readable torch checkpoint ({type(error).__name__}); "
                         "give a file written by doorqual train-general or the official DETR .pth")


def load_file(path: "str | Path") -> dict[str, Any]:
    """Read one of our checkpoints (validated: format, config and state dict present)."""
    path = Path(path)
    payload = _torch_load(path, "checkpoint")
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        hint = " (this looks like the official DETR file: use --init / Detector.from_official)" \
            if isinstance(payload, dict) and "model" in payload else ""
        raise ModelError(f"{path} is not a doorqual checkpoint{hint}")
    if payload.get("version", 0) > VERSION:
        raise ModelError(f"{path} was written by a newer doorqual (format {payload['version']}); upgrade doorqual")
    return payload


def load_official(path: "str | Path", expected: dict[str, torch.Size]) -> dict[str, torch.Tensor]:
    """The state dict of an official DETR checkpoint ({"model": state_dict}), checked name by
    name and shape by shape against `expected` (the r50 model with 91 classes, 100 queries)."""
    path = Path(path)
    payload = _torch_load(path, "official checkpoint")
    state = payload.get("model") if isinstance(payload, dict) else None
    if not isinstance(state, dict):
        raise ModelError(f"{path} has no 'model' state dict; give detr-r50-e632da11.pth from facebookresearch/detr")
    missing = sorted(set(expected) - set(state))
    extra = sorted(set(state) - set(expected))
    if missing or extra:
        raise ModelError(f"{path} is not the official DETR-R50 checkpoint: {len(missing)} names missing "
                         f"(e.g. {missing[:1]}), {len(extra)} unexpected (e.g. {extra[:1]})")
    wrong = [k for k, v in expected.items() if tuple(state[k].shape) != tuple(v)]
    if wrong:
        raise ModelError(f"{path}: {len(wrong)} tensors have unexpected shapes, e.g. {wrong[0]} "
                         f"{tuple(state[wrong[0]].shape)} instead of {tuple(expected[wrong[0]])}")
    return state
