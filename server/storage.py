"""Artifacts on disk: uploads are streamed to a temporary file with a size limit, hashed, then
moved to a content-addressed path (uploads/<sha256>.mcap), so nothing half-written remains.

A temp file's name carries the host, pid and process start time of the API process writing it.
A process killed mid-upload (SIGKILL, OOM, power loss) cannot delete its file, so the next
upload on that host removes every temp file whose process is gone
(`remove_dead_partial_uploads`); files of live processes and of other hosts are left alone."""

from __future__ import annotations

import asyncio
import hashlib
import os
import socket
import uuid
from collections.abc import AsyncIterator
from pathlib import Path

from server.errors import Forbidden, InvalidLog, TooLarge

CHUNK = 1 << 20
PARTIAL_PREFIX = ".incoming-"


def _start_ticks(pid: int) -> str | None:
    """The process's start time in clock ticks since boot (/proc/<pid>/stat field 22), or None
    when no such process: with the pid it names one process, even after the pid is reused."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat.rsplit(")", 1)[1].split()[19]  # fields after "(comm)" start at field 3


def _partial_name() -> str:
    pid = os.getpid()
    return f"{PARTIAL_PREFIX}{socket.gethostname()}-{pid}-{_start_ticks(pid)}-{uuid.uuid4().hex}"


def remove_dead_partial_uploads(upload_dir: Path) -> int:
    """Delete this host's upload temp files whose writing process is gone; return how many."""
    host = socket.gethostname()
    removed = 0
    for tmp in upload_dir.glob(f"{PARTIAL_PREFIX}*"):
        parts = tmp.name.removeprefix(PARTIAL_PREFIX).rsplit("-", 3)
        if len(parts) != 4 or parts[0] != host or not parts[1].isdigit():
            continue  # another host's upload (shared data dir) or not ours
        if _start_ticks(int(parts[1])) == parts[2]:
            continue  # its process is alive: an upload in progress
        tmp.unlink(missing_ok=True)
        removed += 1
    return removed


async def save_upload(
    chunks: AsyncIterator[bytes], *, upload_dir: Path, max_bytes: int
) -> tuple[Path, int, str]:
    """Stream `chunks` to a temp file under `upload_dir`; TooLarge past `max_bytes`.

    Returns (temp path, size, sha256). The caller moves it with `commit_upload` once checked,
    or deletes it.
    """
    upload_dir.mkdir(parents=True, exist_ok=True)
    remove_dead_partial_uploads(upload_dir)
    tmp = upload_dir / _partial_name()
    digest = hashlib.sha256()
    size = 0
    # Hashing and writing run in a thread, CHUNK bytes at a time, while the event loop receives
    # the next CHUNK (hashlib and file writes release the GIL): the loop keeps serving other
    # requests during a large upload, and receiving overlaps the hashing.
    pending: asyncio.Future[None] | None = None
    batch: list[bytes] = []
    batched = 0
    try:
        with open(tmp, "wb") as f:

            def sink(data: bytes) -> None:
                digest.update(data)
                f.write(data)

            try:
                async for chunk in chunks:
                    size += len(chunk)
                    if size > max_bytes:
                        raise TooLarge(f"upload exceeds the limit of {max_bytes} bytes")
                    batch.append(chunk)
                    batched += len(chunk)
                    if batched >= CHUNK:
                        if pending is not None:
                            await pending
                        pending = asyncio.ensure_future(asyncio.to_thread(sink, b"".join(batch)))
                        batch, batched = [], 0
                if pending is not None:
                    await pending
                    pending = None
                if batch:
                    sink(b"".join(batch))
            finally:
                if pending is not None:  # an error mid-upload: let the thread finish first
                    await asyncio.gather(pending, return_exceptions=True)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    if size == 0:
        tmp.unlink(missing_ok=True)
        raise InvalidLog("empty upload: no file content")
    return tmp, size, digest.hexdigest()


def commit_upload(tmp: Path, *, upload_dir: Path, sha256: str) -> Path:
    final = upload_dir / f"{sha256}.mcap"
    os.replace(tmp, final)
    return final


def sha256_of(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(CHUNK):
            digest.update(chunk)
    return digest.hexdigest()


def resolve_under_roots(uri: str, roots: list[Path]) -> Path:
    """The real path of a `{"uri"}` submission; Forbidden unless under an allowed root."""
    raw = uri.removeprefix("file://")
    if "://" in raw:
        raise InvalidLog(f"unsupported URI scheme in {uri!r}: only local paths and file://")
    path = Path(raw)
    if not path.is_absolute():
        raise InvalidLog(f"uri must be an absolute path, got {uri!r}")
    real = path.resolve()
    for root in roots:
        if real.is_relative_to(Path(root).resolve()):
            break
    else:
        raise Forbidden(f"path {uri!r} is outside the allowed roots")
    if not real.is_file():
        raise InvalidLog(f"no such file: {uri!r}")
    return real
