"""The robot side: send a folder of images or a bag to a doorqual server.

Resumable: the client first asks which SHA-256 hashes the server already has for the
environment and sends only the rest, so a run cut off by a lost network is finished by running
it again. Network errors, 429 and 5xx answers are retried with exponential backoff (and
jitter); any other refusal is the image's fault, is reported with the server's reason, and
does not stop the run; 401/403 stop it (the token is wrong for this environment).
"""
from __future__ import annotations

import hashlib
import json
import random
import ssl
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator
from urllib.parse import quote

import httpx
from tqdm import tqdm

from app.errors import UsageError

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")
CHECK_BATCH = 1000
RETRY_STATUSES = frozenset({429, 500, 502, 503, 504})


@dataclass(frozen=True)
class Item:
    """One image to send: its file name, a way to read its bytes, and its metadata."""

    name: str
    read: Callable[[], bytes]
    metadata: dict


@dataclass
class UploadSummary:
    found: int = 0            # images in the source
    already: int = 0          # the server had them before this run (skipped)
    uploaded: int = 0         # stored by this run
    duplicates: int = 0       # sent, and the server answered "same bytes as capture N"
    failed: list[tuple[str, str]] = field(default_factory=list)  # (name, reason)
    retries: int = 0
    bytes_sent: int = 0
    seconds: float = 0.0

    def to_dict(self) -> dict:
        return {"found": self.found, "already_on_server": self.already, "uploaded": self.uploaded,
                "duplicates": self.duplicates, "failed": [{"name": n, "reason": r} for n, r in self.failed],
                "retries": self.retries, "bytes_sent": self.bytes_sent, "seconds": round(self.seconds, 3)}

    def text(self) -> str:
        lines = [f"{self.found} images: {self.already} already on the server, {self.uploaded} uploaded, "
                 f"{self.duplicates} duplicates, {len(self.failed)} failed "
                 f"({self.bytes_sent / 1e6:.1f} MB in {self.seconds:.1f} s, {self.retries} retries)"]
        lines += [f"  failed {name}: {reason}" for name, reason in self.failed[:20]]
        if len(self.failed) > 20:
            lines.append(f"  ... and {len(self.failed) - 20} more")
        if self.failed:
            lines.append("run the same command again to retry the failed images (the rest are skipped)")
        return "\n".join(lines)


def _sidecar(path: Path) -> dict:
    """Metadata from `NAME.json` next to `NAME.jpg` (robot, captured_at, pose, ...), when present."""
    sidecar = path.with_suffix(".json")
    if not sidecar.is_file():
        return {}
    try:
        data = json.loads(sidecar.read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise UsageError(f"{sidecar} is not valid JSON ({error}); fix or remove it") from None
    if not isinstance(data, dict):
        raise UsageError(f"{sidecar} must hold a JSON object of capture metadata")
    return data


def folder_items(folder: Path) -> list[Item]:
    paths = sorted(p for p in folder.rglob("*") if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
    return [Item(p.name, p.read_bytes, {**_sidecar(p), "filename": p.name}) for p in paths]


def bag_items(path: Path, topic: str | None, fps: float, pose_topic: str | None) -> Iterator[Item]:
    from labeling.bags import read_bag

    for frame in read_bag(path, topic, fps=fps, pose_topic=pose_topic):
        ext = "png" if frame.image_bytes.startswith(b"\x89PNG") else "jpg"
        metadata = {"captured_at": frame.captured_at, "filename": f"frame_{frame.timestamp_ns}.{ext}"}
        if frame.pose is not None:
            metadata["pose"] = list(frame.pose)
        data = frame.image_bytes
        yield Item(metadata["filename"], lambda data=data: data, metadata)


class Uploader:
    """Sends items to one environment of one server, with retries."""

    def __init__(self, server: str, token: str, env: str, *, retries: int = 5, backoff_s: float = 0.5,
                 max_backoff_s: float = 30.0, timeout_s: float = 60.0, ca_cert: str | None = None) -> None:
        self.base = server.rstrip("/") + "/api/v1/environments/" + quote(env, safe="")
        self.env = env
        self.retries, self.backoff_s, self.max_backoff_s = retries, backoff_s, max_backoff_s
        # A site server often has its own CA: trust it explicitly rather than turning checks off.
        verify = ssl.create_default_context(cafile=ca_cert) if ca_cert else True
        self.client = httpx.Client(headers={"Authorization": f"Bearer {token}"}, timeout=timeout_s, verify=verify)
        self.lock = threading.Lock()
        self.summary = UploadSummary()

    def close(self) -> None:
        self.client.close()

    def _request(self, method: str, url: str, **kwargs) -> httpx.Response:
        """The answer, retrying network errors and 429/5xx; the last failure is raised/returned."""
        for attempt in range(self.retries + 1):
            try:
                answer = self.client.request(method, url, **kwargs)
                if answer.status_code not in RETRY_STATUSES or attempt == self.retries:
                    return answer
                wait = float(answer.headers.get("retry-after", "0") or 0)
            except httpx.TransportError:
                if attempt == self.retries:
                    raise
                wait = 0.0
            with self.lock:
                self.summary.retries += 1
            delay = min(self.max_backoff_s, self.backoff_s * 2**attempt)
            time.sleep(max(wait, delay * random.uniform(0.5, 1.0)))
        raise AssertionError("unreachable")

    def _refusal(self, answer: httpx.Response) -> str:
        try:
            return str(answer.json().get("error", answer.text))
        except (json.JSONDecodeError, AttributeError):
            return f"HTTP {answer.status_code}"

    def _stop_on_auth(self, answer: httpx.Response) -> None:
        if answer.status_code in (401, 403):
            raise UsageError(f"the server refused the token for environment {self.env!r}: {self._refusal(answer)}")

    def missing(self, hashes: list[str]) -> set[str]:
        """The hashes the server does not have yet."""
        out: set[str] = set()
        for start in range(0, len(hashes), CHECK_BATCH):
            chunk = hashes[start:start + CHECK_BATCH]
            try:
                answer = self._request("POST", f"{self.base}/captures/check", json={"sha256": chunk})
            except httpx.TransportError as error:
                raise UsageError(f"cannot reach the server ({error}); check --server and the network") from None
            self._stop_on_auth(answer)
            if answer.status_code != 200:
                raise UsageError(f"the server could not check hashes: {self._refusal(answer)}")
            out.update(answer.json()["missing"])
        return out

    def send(self, item: Item, data: bytes) -> None:
        content_type = "image/png" if data.startswith(b"\x89PNG") else "image/jpeg"
        files = {"image": (item.name, data, content_type)}
        form = {"metadata": json.dumps(item.metadata)}
        try:
            answer = self._request("POST", f"{self.base}/captures", files=files, data=form)
        except httpx.TransportError as error:
            with self.lock:
                self.summary.failed.append((item.name, f"network: {error}"))
            return
        self._stop_on_auth(answer)
        with self.lock:
            if answer.status_code == 201:
                self.summary.uploaded += 1
                self.summary.bytes_sent += len(data)
            elif answer.status_code == 200:
                self.summary.duplicates += 1
            else:
                self.summary.failed.append((item.name, self._refusal(answer)))


def upload(
    source: str | Path, server: str, token: str, env: str, *, topic: str | None = None,
    fps: float = 1.0, pose_topic: str | None = None, workers: int = 4, retries: int = 5,
    backoff_s: float = 0.5, progress: bool | None = None, on_sent: Callable[[Item], None] | None = None,
    ca_cert: str | None = None,
) -> UploadSummary:
    """Send the images of `source` (a folder or a bag) that the server lacks; see the module doc."""
    from labeling.bags import is_bag

    source = Path(source)
    started = time.monotonic()
    if is_bag(source):
        # Bags are read twice (hash, then send) so a long run never holds every frame in memory.
        def items() -> Iterator[Item]:
            return bag_items(source, topic, fps, pose_topic)
    elif source.is_dir():
        listed = folder_items(source)

        def items() -> Iterator[Item]:
            return iter(listed)
    else:
        raise UsageError(f"{source} is neither a folder of images nor a ROS bag; pass a folder or a .bag")
    hashes = [hashlib.sha256(item.read()).hexdigest() for item in items()]
    uploader = Uploader(server, token, env, retries=retries, backoff_s=backoff_s, ca_cert=ca_cert)
    try:
        summary = uploader.summary
        summary.found = len(hashes)
        missing = uploader.missing(list(dict.fromkeys(hashes)))
        summary.already = sum(1 for h in hashes if h not in missing)
        bar = tqdm(total=len(hashes), initial=summary.already, unit="img", desc=f"upload to {env}",
                   disable=(not progress) if progress is not None else None)
        queued: set[str] = set()

        def work(item: Item, data: bytes) -> None:
            uploader.send(item, data)
            bar.update(1)
            if on_sent is not None:
                on_sent(item)

        with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
            futures = []
            for item, sha in zip(items(), hashes):
                if sha not in missing:
                    continue
                if sha in queued:
                    summary.duplicates += 1
                    bar.update(1)
                    continue
                queued.add(sha)  # the same bytes twice in the source are sent once
                futures.append(pool.submit(work, item, item.read()))
                # Bound what is read ahead of the network.
                while sum(not f.done() for f in futures) > 4 * workers:
                    time.sleep(0.005)
            for future in futures:
                future.result()  # re-raises UsageError (token refused) or a bug
        bar.close()
        summary.seconds = time.monotonic() - started
        return summary
    finally:
        uploader.close()
