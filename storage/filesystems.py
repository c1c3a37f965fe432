"""Files on the data directory's disk: writing one so a crash never leaves half of it, and
where the directory lives. SQLite in WAL mode keeps its lock and index in shared memory (the
`-shm` file, mmapped), which only processes of one machine can share. Over a network file
system (NFS, SMB, sshfs, ...) it corrupts the database or locks up, so the store refuses one.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

MOUNTS = Path("/proc/self/mounts")
# File systems whose files other machines can open at the same time.
NETWORK_FILESYSTEMS = frozenset({
    "nfs", "nfs4", "cifs", "smb3", "smbfs", "ncpfs", "9p", "afs", "coda", "ceph", "glusterfs", "lustre",
    "gpfs", "beegfs", "ocfs2", "gfs2", "davfs", "fuse.sshfs", "fuse.glusterfs", "fuse.s3fs", "fuse.rclone",
    "fuse.davfs2", "fuse.cephfs", "fuse.gcsfuse", "fuse.juicefs",
})


def _unescape(field: str) -> str:
    """/proc/mounts writes spaces, tabs, newlines and backslashes in octal (\\040 ...)."""
    return field.replace("\\040", " ").replace("\\011", "\t").replace("\\012", "\n").replace("\\134", "\\")


def filesystem_of(path: "str | Path", mounts: Path | None = None) -> str | None:
    """The type of the file system `path` lies on (the longest mount point above it), or None
    where the mount table cannot be read (not Linux)."""
    try:
        lines = (mounts or MOUNTS).read_text().splitlines()
    except OSError:
        return None
    target = os.path.realpath(path)
    best, kind = "", None
    for line in lines:
        fields = line.split()
        if len(fields) < 3:
            continue
        point = _unescape(fields[1])
        inside = target == point or target.startswith(point.rstrip("/") + "/")
        if inside and len(point) >= len(best):
            best, kind = point, fields[2]
    return kind


def network_filesystem(path: "str | Path", mounts: Path | None = None) -> str | None:
    """The network file system type `path` is on, or None when it is a local one."""
    kind = filesystem_of(path, mounts)
    return kind if kind in NETWORK_FILESYSTEMS else None


def write_atomically(path: "str | Path", data: bytes) -> Path:
    """Write `data` to `path` through a temporary file in the same folder, fsynced and renamed:
    a crash leaves the old file or the new one (or a stray temporary), never half of one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
    return path
