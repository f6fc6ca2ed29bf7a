"""The sha256 of a file's contents, read in blocks (a weights file or a pose file need not fit in memory at once)."""

from __future__ import annotations

import hashlib
from pathlib import Path

__all__ = ["file_sha256"]


def file_sha256(path: str | Path) -> str:
    """The sha256 of the file's bytes as a hex string (what ``sha256sum`` prints), read 1 MiB at a time."""
    digest = hashlib.sha256()
    with Path(path).open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()
