"""Where tensors live: `--device auto|cpu|cuda|cuda:N|mps`, and mixed precision on CUDA.

`auto` takes the first CUDA GPU when there is one, else Apple's MPS, else the CPU. On CUDA the
forward pass runs in bfloat16 where the GPU supports it (Ampere and newer); losses, the
Hungarian matching and the optimizer stay in float32. The CPU path is float32 throughout, so
the same seed gives the same weights as before devices existed.
"""
from __future__ import annotations

import contextlib
import os

import torch

from models.config import ModelError

DEVICES = ("auto", "cpu", "cuda", "cuda:N", "mps")   # what --device accepts, for help texts


def resolve_device(name: "str | torch.device | None" = "auto") -> torch.device:
    """The torch device for `name`; ModelError, saying what there is, when it is not here."""
    if isinstance(name, torch.device):
        return name
    name = (name or "auto").strip().lower()
    if name == "auto":
        if torch.cuda.is_available():
            return torch.device("cuda", 0)
        if torch.backends.mps.is_available():
            return torch.device("mps")
        return torch.device("cpu")
    if name == "cpu":
        return torch.device("cpu")
    if name == "mps":
        if not torch.backends.mps.is_available():
            raise ModelError("--device mps: this machine has no Apple GPU (MPS); use --device auto or cpu")
        return torch.device("mps")
    if name == "cuda" or name.startswith("cuda:"):
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        index = 0 if name == "cuda" else name.split(":", 1)[1]
        if not str(index).isdigit():
            raise ModelError(f"--device {name}: write cuda or cuda:N with N a GPU number, e.g. cuda:0")
        if int(index) >= count:
            there = f"it has {count} (cuda:0..cuda:{count - 1})" if count else "this machine has none (or torch is a CPU build)"
            raise ModelError(f"--device {name}: no such CUDA GPU, {there}; use --device auto or cpu")
        return torch.device("cuda", int(index))
    raise ModelError(f"--device {name!r} is not one of {', '.join(DEVICES)}")


def autocast(device: torch.device):
    """The forward pass's precision context: bfloat16 on a CUDA GPU that has it, else nothing."""
    if device.type == "cuda" and torch.cuda.is_bf16_supported():
        return torch.autocast("cuda", dtype=torch.bfloat16)
    return contextlib.nullcontext()


def loader_workers(device: torch.device) -> int:
    """Processes that prepare batches while a GPU computes (none on the CPU: it has no idle cores)."""
    return 0 if device.type == "cpu" else max(1, min(4, (os.cpu_count() or 2) - 1))


def to_device(targets: list[dict], device: torch.device) -> list[dict]:
    return [{k: v.to(device, non_blocking=True) for k, v in t.items()} for t in targets]
