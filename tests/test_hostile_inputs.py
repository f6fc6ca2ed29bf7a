"""Hostile files where a command reads a folder or a file: a FIFO (reading it waits for a writer for
ever), a link to a device that never ends (``/dev/zero``), a broken link. Each is refused in one
line naming it, before anything is read, with no hang and no memory spent.

Run in a subprocess with a time limit and a memory cap, so that a regression fails the test
instead of hanging it or filling the machine's memory."""

from __future__ import annotations

import os
import resource
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tcstereo_cli.io.disparity import write_ply

_MEMORY_CAP = 2 << 30  # bytes of address space: a command that reads /dev/zero hits it in a second


def _cap_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (_MEMORY_CAP, _MEMORY_CAP))


def _tcstereo(*args: object, cwd: Path) -> subprocess.CompletedProcess[str]:
    """``python -m tcstereo_cli ARGS`` in ``cwd``, within 60 s and :data:`_MEMORY_CAP`."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "tcstereo_cli", *map(str, args)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=60, preexec_fn=_cap_memory, check=False)


@pytest.fixture
def clouds(tmp_path: Path) -> Path:
    """A folder ``pf`` of two clouds, in ``tmp_path``."""
    folder = tmp_path / "pf"
    folder.mkdir()
    for k in range(2):
        write_ply(folder / f"00000{k}.ply", np.array([[0.001, 0.001, 1.0]], dtype=np.float32))
    return folder


def _add(folder: Path, kind: str) -> str:
    """Put a hostile ``.ply`` entry of ``kind`` in ``folder``; what the refusal calls it."""
    if kind == "fifo":
        os.mkfifo(folder / "fifo.ply")
        return "fifo.ply (a FIFO)"
    if kind == "device":
        (folder / "zero.ply").symlink_to("/dev/zero")
        return "zero.ply (a character device)"
    (folder / "broken.ply").symlink_to("gone.ply")
    return "broken.ply (a broken symbolic link (to gone.ply))"


def _one_error_line(result: subprocess.CompletedProcess[str]) -> str:
    assert result.returncode == 1, (result.stdout, result.stderr)
    assert "Traceback" not in result.stderr and not result.stdout, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    return lines[0]


@pytest.mark.parametrize("kind", ["fifo", "device", "broken"])
def test_fuse_refuses_a_folder_entry_that_is_no_regular_file(clouds: Path, kind: str) -> None:
    """`fuse pf` with pf/fifo.ply hung for ever; with pf/zero.ply -> /dev/zero it read until memory
    ran out (a MemoryError traceback)."""
    what = _add(clouds, kind)
    line = _one_error_line(_tcstereo("fuse", "pf", "-o", "out/a.ply", cwd=clouds.parent))
    assert line == f"Error: pf: {what} is not a regular file; remove it, or name the clouds to fuse one by one"
    assert not (clouds.parent / "out" / "a.ply").exists()


def test_fuse_names_every_entry_of_a_folder_that_is_no_regular_file(clouds: Path) -> None:
    found = sorted(_add(clouds, kind) for kind in ("fifo", "device", "broken"))
    line = _one_error_line(_tcstereo("fuse", "pf", "-o", "a.ply", cwd=clouds.parent))
    assert line == (f"Error: pf: {', '.join(found)} are not regular files; remove them, or name the clouds to fuse "
                    "one by one")


@pytest.mark.parametrize("kind", ["fifo", "device", "broken"])
def test_fuse_refuses_a_cloud_given_that_is_no_regular_file(clouds: Path, kind: str) -> None:
    """A FIFO given by name was "no such file or folder"."""
    name, what = _add(clouds, kind).split(" (", 1)
    line = _one_error_line(_tcstereo("fuse", "pf/000000.ply", f"pf/{name}", "-o", "a.ply", cwd=clouds.parent))
    assert line == f"Error: pf/{name}: {what.removesuffix(')')}, not a regular file; a cloud is a .ply file"
