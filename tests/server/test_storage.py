"""Uploads streamed to disk: the bytes and the sha256 come out whole whatever the chunking, and
a failed upload leaves no file behind."""

from __future__ import annotations

import asyncio
import hashlib
from collections.abc import AsyncIterator
from pathlib import Path

import numpy as np
import pytest

from server import storage
from server.errors import InvalidLog, TooLarge


def _pieces(data: bytes, seed: int) -> list[bytes]:
    rng = np.random.default_rng(seed)
    out, i = [], 0
    while i < len(data):
        n = int(rng.integers(1, 300_000))
        out.append(data[i : i + n])
        i += n
    return out


async def _stream(pieces: list[bytes], fail_at: int | None = None) -> AsyncIterator[bytes]:
    for k, p in enumerate(pieces):
        if k == fail_at:
            raise ConnectionResetError("client went away")
        await asyncio.sleep(0)
        yield p


def _save(pieces, tmp_path: Path, max_bytes: int = 1 << 30, fail_at: int | None = None):
    return asyncio.run(
        storage.save_upload(_stream(pieces, fail_at), upload_dir=tmp_path, max_bytes=max_bytes)
    )


@pytest.mark.parametrize("size", [1, storage.CHUNK - 1, storage.CHUNK, 3 * storage.CHUNK + 12345])
def test_bytes_and_sha256_survive_any_chunking(tmp_path: Path, size: int) -> None:
    data = np.random.default_rng(size).integers(0, 256, size, dtype=np.uint8).tobytes()
    path, n, sha = _save(_pieces(data, size), tmp_path)
    assert n == size and sha == hashlib.sha256(data).hexdigest()
    assert path.read_bytes() == data


def test_a_failed_or_too_large_upload_leaves_no_file(tmp_path: Path) -> None:
    data = bytes(4 * storage.CHUNK)
    with pytest.raises(TooLarge, match=f"limit of {3 * storage.CHUNK} bytes"):
        _save(_pieces(data, 1), tmp_path, max_bytes=3 * storage.CHUNK)
    with pytest.raises(ConnectionResetError):
        _save(_pieces(data, 2), tmp_path, fail_at=12)
    with pytest.raises(InvalidLog, match="empty upload"):
        _save([], tmp_path)
    assert list(tmp_path.iterdir()) == []
