"""scripts/memory_flat.py removes its temporary work folder (``tcstereo_memory_flat_*``) when
it ends, also on an error or Ctrl-C, unless ``--keep``; it left it behind every time."""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))

import memory_flat  # noqa: E402

TINY = ["--size", "32x24", "--short", "1", "--long", "2", "--method", "sgbm"]


@pytest.fixture()
def tmp_root(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """The folder new temporary folders go to, for this test alone."""
    root = tmp_path / "tmp"
    root.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(root))
    return root


def _fake_measure(seen: list[Path], fail: BaseException | None = None):  # noqa: ANN202
    def measure(source: Path, out_root: Path, frames: int, method: str, extra: list[str]) -> dict[str, object]:
        assert out_root.is_dir() and (source / "poses_tum.txt").is_file()  # the sequence was generated in it
        seen.append(out_root)
        if fail is not None and frames == 2:
            raise fail
        return {"frames": frames, "peak_rss_bytes": 100 * 2**20, "wall_s": 0.1, "frames_written": frames,
                "complete": True}
    return measure


def test_the_temporary_work_folder_is_removed_at_the_end(tmp_root: Path, monkeypatch, capsys) -> None:
    seen: list[Path] = []
    monkeypatch.setattr(memory_flat, "measure", _fake_measure(seen))
    assert memory_flat.main(TINY) == 0
    assert "ratio 1.000 (flat" in capsys.readouterr().out
    assert seen[0].name.startswith("tcstereo_memory_flat_") and seen[0].parent == tmp_root
    assert list(tmp_root.iterdir()) == []


@pytest.mark.parametrize("fail", [SystemExit("tcstereo run on 2 frames failed (exit 1):\n..."), KeyboardInterrupt()])
def test_the_temporary_work_folder_is_removed_on_an_error_and_on_ctrl_c(tmp_root: Path, monkeypatch,
                                                                      fail: BaseException) -> None:
    seen: list[Path] = []
    monkeypatch.setattr(memory_flat, "measure", _fake_measure(seen, fail))
    with pytest.raises(type(fail)):
        memory_flat.main(TINY)
    assert len(seen) == 2 and list(tmp_root.iterdir()) == []


def test_keep_keeps_it_and_says_where_and_work_is_always_kept(tmp_root: Path, tmp_path: Path, monkeypatch,
                                                             capsys) -> None:
    seen: list[Path] = []
    monkeypatch.setattr(memory_flat, "measure", _fake_measure(seen))
    assert memory_flat.main([*TINY, "--keep"]) == 0
    (kept,) = tmp_root.iterdir()
    assert kept == seen[0] and capsys.readouterr().out.splitlines()[0] == f"work folder (kept): {kept}"
    assert (kept / "plane-32x24-2" / "poses_tum.txt").is_file()
    work = tmp_path / "work"
    assert memory_flat.main([*TINY, "--work", str(work)]) == 0
    assert (work / "plane-32x24-2" / "poses_tum.txt").is_file() and list(tmp_root.iterdir()) == [kept]
    with pytest.raises(SystemExit) as exc:
        memory_flat.main([*TINY, "--work", str(work), "--keep"])
    assert exc.value.code == 2
    assert capsys.readouterr().err.splitlines()[-1].endswith(
        "error: --keep does nothing with --work (a --work folder is always kept)")
