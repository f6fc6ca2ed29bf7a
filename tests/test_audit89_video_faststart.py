"""The MP4s written (run previews, export-video) have their index, ``moov``, before the frames,
``mdat`` (``-movflags +faststart``), so that a browser plays them while they download."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from tcstereo_cli.io.video import VideoWriter


def _top_level_atoms(path: Path) -> list[str]:
    """The types of the top-level boxes of an MP4 file, in file order."""
    data = path.read_bytes()
    atoms, pos = [], 0
    while pos + 8 <= len(data):
        size, kind = struct.unpack(">I4s", data[pos:pos + 8])
        if size == 1:  # a 64-bit size follows the type
            size = struct.unpack(">Q", data[pos + 8:pos + 16])[0]
        elif size == 0:  # the box runs to the end of the file
            size = len(data) - pos
        atoms.append(kind.decode("latin-1"))
        pos += size
    return atoms


def test_moov_precedes_mdat(tmp_path: Path) -> None:
    out = tmp_path / "v.mp4"
    with VideoWriter(out, fps=10) as writer:
        for k in range(3):
            writer.write(np.full((24, 32, 3), 40 * k, np.uint8))
    atoms = _top_level_atoms(out)
    assert "moov" in atoms and "mdat" in atoms
    assert atoms.index("moov") < atoms.index("mdat"), atoms
