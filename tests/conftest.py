"""Shared fixtures: a fresh store in a temporary directory and real encoded images."""
from __future__ import annotations

import io
import os
import struct
import zlib

import numpy as np
import pytest
from PIL import Image

os.environ.setdefault("MUJOCO_GL", "osmesa")


def encode_image(width: int = 320, height: int = 240, *, seed: int = 0, fmt: str = "JPEG") -> bytes:
    """A real JPEG/PNG with random content (distinct seeds give distinct bytes)."""
    rng = np.random.default_rng(seed)
    pixels = rng.integers(0, 256, size=(height, width, 3), dtype=np.uint8)
    out = io.BytesIO()
    Image.fromarray(pixels).save(out, fmt, **({"quality": 85} if fmt == "JPEG" else {}))
    return out.getvalue()


def png_claiming(width: int, height: int) -> bytes:
    """A PNG whose header claims `width` x `height` but carries only a few bytes of pixels."""
    def chunk(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))

    header = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header)
            + chunk(b"IDAT", zlib.compress(b"\x00" * 64)) + chunk(b"IEND", b""))


@pytest.fixture
def jpeg():
    """`jpeg(seed=0, width=320, height=240)` -> JPEG bytes."""
    return lambda seed=0, width=320, height=240: encode_image(width, height, seed=seed)


@pytest.fixture
def store(tmp_path):
    from storage import Store

    store = Store.open(tmp_path / "data")
    yield store
    store.close()


@pytest.fixture
def env(store):
    return store.create_environment("lab-floor-1", seed=7)
