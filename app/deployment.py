"""What a robot downloads: the environment's deployed checkpoint, and the same detector as an
ONNX file (made from the checkpoint on first request, then kept beside it)."""
from __future__ import annotations

import threading
from pathlib import Path

from storage import Store
from storage.results import ModelRecord, Results

FORMATS = ("pt", "onnx")
_exporting = threading.Lock()   # one export at a time: each takes both cores for seconds


def deployed(store: Store, env_id: int) -> tuple[ModelRecord, Path] | None:
    """The environment's deployed model (Results.deployed_model) and its checkpoint file, or
    None when there is none or its file is missing."""
    results = Results(store)
    model = results.deployed_model(env_id)
    if model is None:
        return None
    path = results.resolve(model.path)
    return (model, path) if path.is_file() else None


def robot_file(checkpoint: Path, fmt: str = "pt") -> Path:
    """The file of `checkpoint` in `fmt`: the checkpoint itself, or its ONNX export beside it
    (`NAME.onnx`, exported and checked against torch when missing or older than the checkpoint)."""
    if fmt not in FORMATS:
        raise ValueError(f"format must be one of {FORMATS}, got {fmt!r}")
    if fmt == "pt":
        return checkpoint
    onnx = checkpoint.with_suffix(".onnx")
    with _exporting:
        if not onnx.is_file() or onnx.stat().st_mtime < checkpoint.stat().st_mtime:
            from models import Detector
            from models.export import export_onnx

            export_onnx(Detector.load(checkpoint), onnx, source=checkpoint.name)
    return onnx
