"""Content-addressed image files: `images/ab/abcdef....jpg`, named by the SHA-256 of the bytes.

Decoding is bounded: the header is read first and images over `MAX_PIXELS` are refused before
any pixel is decoded; then a full decode catches truncated and corrupt files.
"""
from __future__ import annotations

import io
import os
import threading
import warnings
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from storage.errors import StoreError
from storage.filesystems import write_atomically

MAX_PIXELS = 40_000_000
PARALLEL_FSYNCS = 16
FORMATS = {"JPEG": "jpg", "PNG": "png"}


@dataclass(frozen=True)
class ImageInfo:
    width: int
    height: int
    ext: str  # "jpg" or "png"


def probe(data: bytes, *, decode: bool = True) -> ImageInfo:
    """Check that `data` is a whole JPEG or PNG of at most MAX_PIXELS; raise StoreError if not.
    `decode=False` stops after the header (format, size, pixel limit): for callers that only
    need the size and leave the full check to `Store.add_captures`."""
    if not data:
        raise StoreError("the image is empty (0 bytes); re-export or re-copy it")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            image = Image.open(io.BytesIO(data))
    except Image.DecompressionBombError:  # Pillow's own, far higher limit: refused from the header
        raise StoreError(_too_large("more than 89 million")) from None
    except UnidentifiedImageError:
        raise StoreError("not a JPEG or PNG image; only JPEG and PNG files can be imported") from None
    if image.format not in FORMATS:
        raise StoreError(f"the image is a {image.format}; only JPEG and PNG can be imported, convert it")
    width, height = image.size
    if width * height > MAX_PIXELS:
        raise StoreError(_too_large(f"{width}x{height}"))
    if width < 1 or height < 1:
        raise StoreError(f"the image has no pixels ({width}x{height})")
    if not decode:
        return ImageInfo(width, height, FORMATS[image.format])
    try:
        image.load()
    except Exception as error:  # Pillow's decoders raise OSError, SyntaxError, ValueError, ...
        raise StoreError(f"the image is truncated or corrupt ({error}); re-export or re-copy it") from None
    return ImageInfo(width, height, FORMATS[image.format])


_POOL: ThreadPoolExecutor | None = None
_POOL_LOCK = threading.Lock()


def _fsync_pool() -> ThreadPoolExecutor:
    """One pool per process for the writers (starting threads per batch costs more than a write)."""
    global _POOL
    with _POOL_LOCK:
        if _POOL is None:
            _POOL = ThreadPoolExecutor(max_workers=PARALLEL_FSYNCS, thread_name_prefix="doorqual-fsync")
        return _POOL


def _forget_pool_after_fork() -> None:
    """A forked child has none of the parent's threads: a copied pool would queue work forever."""
    global _POOL, _POOL_LOCK
    _POOL, _POOL_LOCK = None, threading.Lock()


os.register_at_fork(after_in_child=_forget_pool_after_fork)


def _too_large(size: str) -> str:
    return f"the image claims {size} pixels, over the {MAX_PIXELS // 1_000_000} megapixel limit; downscale it"


def decode_rgb(path: Path) -> np.ndarray:
    """The image at `path` as RGB uint8 [H, W, 3] (EXIF orientation ignored: boxes are in file pixels)."""
    with Image.open(path) as image:
        return np.asarray(image.convert("RGB"))


class ImageFiles:
    """The `images/` folder: write once (temp file, fsync, rename), read by hash."""

    def __init__(self, root: Path):
        self.root = root

    def path(self, sha256: str, ext: str) -> Path:
        return self.root / sha256[:2] / f"{sha256}.{ext}"

    def put(self, data: bytes, sha256: str, ext: str) -> bool:
        """Store `data` under its hash; returns False when the file was there already."""
        final = self.path(sha256, ext)
        if final.exists():
            return False
        write_atomically(final, data)  # never a partial image under its final name
        return True

    def put_many(self, files: list[tuple[bytes, str, str]]) -> list[str]:
        """`put` for several (data, sha256, ext) at once, fsyncing in parallel threads (the
        filesystem commits concurrent fsyncs together); returns the sha256s newly written."""
        if len(files) <= 1:
            return [sha for data, sha, ext in files if self.put(data, sha, ext)]
        futures = [_fsync_pool().submit(self.put, *f) for f in files]
        errors = [future.exception() for future in futures]
        if any(errors):  # all or nothing: take back what this call wrote (disk full, ...)
            for (_, sha, ext), future, error in zip(files, futures, errors):
                if error is None and future.result():
                    self.remove(sha, ext)
            raise next(error for error in errors if error)
        return [sha for (_, sha, _), future in zip(files, futures) if future.result()]

    def remove(self, sha256: str, ext: str) -> None:
        self.path(sha256, ext).unlink(missing_ok=True)
