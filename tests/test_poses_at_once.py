"""read_poses reads TUM and KITTI files all at once: the same poses, bit for bit, and the same
errors as reading them line by line (poses._read_lines, the line-by-line reader)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tcstereo_cli.errors import InputError
from tcstereo_cli.io.poses import _data_lines, _read_lines, read_poses

SAMPLE = Path(__file__).resolve().parent.parent / "sample_data"


def _line_by_line(path: Path, fmt: str):
    return _read_lines(path, _data_lines(path), fmt)  # type: ignore[arg-type]


def _same(path: Path, fmt: str) -> None:
    fast, slow = read_poses(path, fmt), _line_by_line(path, fmt)  # type: ignore[arg-type]
    assert np.array_equal(fast.T_world_cam, slow.T_world_cam)
    assert (fast.timestamps is None) == (slow.timestamps is None)
    if slow.timestamps is not None:
        assert np.array_equal(fast.timestamps, slow.timestamps)


def _tum(tmp_path: Path, rng: np.random.Generator, n: int, decimals: int | None) -> Path:
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[: n // 10] *= rng.uniform(0.991, 1.009, size=(n // 10, 1))  # off unit length, within the tolerance
    t = rng.normal(scale=5, size=(n, 3))
    stamps = 1.6e9 + np.cumsum(rng.uniform(0.01, 0.1, size=n))
    rows = np.column_stack([stamps, t, q])
    fmt = "%.17g" if decimals is None else f"%.{decimals}f"
    path = tmp_path / f"tum_{decimals}.txt"
    np.savetxt(path, rows, fmt=fmt, header="timestamp tx ty tz qx qy qz qw")
    return path


def _kitti(tmp_path: Path, rng: np.random.Generator, n: int, decimals: int | None) -> Path:
    R = Rotation.random(n, random_state=int(rng.integers(1 << 30))).as_matrix()
    T = np.concatenate([R, rng.normal(size=(n, 3, 1))], axis=2).reshape(n, 12)
    path = tmp_path / f"kitti_{decimals}.txt"
    np.savetxt(path, T, fmt="%.17g" if decimals is None else f"%.{decimals}f")
    return path


@pytest.mark.parametrize("decimals", [None, 9, 6, 4])
def test_tum_same_poses(tmp_path: Path, decimals: int | None) -> None:
    _same(_tum(tmp_path, np.random.default_rng(decimals or 0), 3000, decimals), "tum")


@pytest.mark.parametrize("decimals", [None, 9, 6, 5, 4])
def test_kitti_same_poses(tmp_path: Path, decimals: int | None) -> None:
    """5 and 4 decimals: most matrices are made orthonormal (nearest_rotation), line by line."""
    _same(_kitti(tmp_path, np.random.default_rng(decimals or 0), 2000, decimals), "kitti")


def test_sample_data_same_poses() -> None:
    _same(SAMPLE / "poses_tum.txt", "tum")
    _same(SAMPLE / "poses_kitti.txt", "kitti")


def test_clean_files_take_the_fast_path_and_only_doubted_lines_go_line_by_line(tmp_path, monkeypatch) -> None:
    """The comparisons above hold trivially if the fast path always falls back: a clean full-precision
    file goes through no line-by-line pose at all, and a 4-decimal TUM file only through those the
    screen doubts (its quaternions off unit length beyond the screen's margin are none here)."""
    from tcstereo_cli.io import poses

    calls = []
    line_pose = poses._line_pose
    monkeypatch.setattr(poses, "_line_pose", lambda *a: calls.append(1) or line_pose(*a))
    monkeypatch.setattr(poses, "_read_lines", lambda *a: pytest.fail("the line-by-line reader was used"))
    rng = np.random.default_rng(5)
    for path, fmt in ((_tum(tmp_path, rng, 500, None), "tum"), (_kitti(tmp_path, rng, 500, None), "kitti")):
        assert read_poses(path, fmt).T_world_cam.shape == (500, 4, 4)
    assert calls == []


_TUM_LINE = "1.0 0 0 0 0 0 0 1"
_BAD_TUM = {
    "count": "2.0 0 0 0 0 0 1",
    "malformed": "2.0 0 0 x 0 0 0 1",
    "underscore": "2.0 0 0 1_0 0 0 0 1",
    "nan": "2.0 nan 0 0 0 0 0 1",
    "inf": "2.0 0 inf 0 0 0 0 1",
    "zero quaternion": "2.0 0 0 0 0 0 0 0",
    "far from unit": "2.0 0 0 0 0 0 0 1.02",
    "just beyond": "2.0 0 0 0 0 0 0 1.0100001",
    "just within": "2.0 0 0 0 0 0 0 1.0099999",
    "time back": "0.5 0 0 0 0 0 0 1",
}


@pytest.mark.parametrize("case", sorted(_BAD_TUM))
@pytest.mark.parametrize("at", [0, 3])
def test_tum_same_errors(tmp_path: Path, case: str, at: int) -> None:
    """The same message (file and line) for each bad line, and the first bad line named when there are two."""
    lines = [f"{i + 3}.0 0 0 0 0 0 0 1" for i in range(6)]
    lines[at] = _BAD_TUM[case].replace("2.0", f"{at + 3}.0") if case != "time back" else _BAD_TUM[case]
    lines[5] = "9.0 0 0 0 0 0 0 5"  # a later bad quaternion: never the one named
    path = tmp_path / "poses.txt"
    path.write_text("# comment\n\n" + "\n".join(lines) + "\n")
    try:
        _line_by_line(path, "tum")
    except InputError as err:
        expected = str(err)
    with pytest.raises(InputError) as fast:
        read_poses(path, "tum")
    assert str(fast.value) == expected
    assert f"{path} line " in expected


@pytest.mark.parametrize("row", ["1 0 0 0 0 1 0 0 0 0 1", "2 0 0 0 0 2 0 0 0 0 2 0", "1 0 0 0 0 -1 0 0 0 0 1 0",
                                 "1 0 0 0 0 1 0 0 0 0 1 nan", "1 0 0 0 0 1 0 0 0 0 1 y", "1 0.01 0 0 0 1 0 0 0 0 1 0"])
def test_kitti_same_errors(tmp_path: Path, row: str) -> None:
    path = tmp_path / "poses.txt"
    path.write_text("\n".join(["1 0 0 0 0 1 0 0 0 0 1 0"] * 3 + [row] + ["1 0 0 0 0 1 0 0 0 0 1 0"]) + "\n")
    try:
        expected = _line_by_line(path, "kitti")
    except InputError as err:
        with pytest.raises(InputError) as fast:
            read_poses(path, "kitti")
        assert str(fast.value) == str(err) and "line 4" in str(err)
    else:
        assert np.array_equal(read_poses(path, "kitti").T_world_cam, expected.T_world_cam)
