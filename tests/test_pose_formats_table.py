"""io/poses.py's table of pose file formats (``_FORMATS``): the names, the messages and the readers
follow it. Every format in it reads a hand-made file of its own, a format without code of its own
is an error (not read as KITTI's), and ``--pose-format`` offers exactly its names."""

from __future__ import annotations

from pathlib import Path
from typing import get_args

import click
import numpy as np
import pytest

from tcstereo_cli.errors import InputError
from tcstereo_cli.geometry.pose import make_pose
from tcstereo_cli.io import poses
from tcstereo_cli.io.poses import POSE_FORMATS, PoseFormat, detect_pose_format, read_poses, select_poses

S = 0.7071067811865476  # sqrt(0.5)
RZ90 = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])  # 90 degrees about z
#: the camera of a TartanAir body unturned in NED: its x east, its y down, its z north
NED_CAM = np.array([[0.0, 0, 1], [1, 0, 0], [0, 1, 0]])
#: cam0's pose in the body frame of the EuRoC tree below: unturned, 0.1 m along the body's x
SENSOR_YAML = "T_BS:\n  cols: 4\n  rows: 4\n  data: [1, 0, 0, 0.1, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]\n"

#: per format: (file, text, the poses by hand, the times by hand or None)
SAMPLES: dict[str, tuple[str, str, list[np.ndarray], list[float] | None]] = {
    "tum": ("poses.txt", f"# timestamp tx ty tz qx qy qz qw\n1.5 1 2 3 0 0 0 1\n2.5 4 5 6 0 0 {S} {S}\n",
            [make_pose(np.eye(3), [1, 2, 3]), make_pose(RZ90, [4, 5, 6])], [1.5, 2.5]),
    "kitti": ("poses.txt", "1 0 0 1 0 1 0 2 0 0 1 3\n0 -1 0 4 1 0 0 5 0 0 1 6\n",
              [make_pose(np.eye(3), [1, 2, 3]), make_pose(RZ90, [4, 5, 6])], None),
    "euroc": ("mav0/state_groundtruth_estimate0/data.csv",
              "#timestamp, p x y z, q w x y z\n1500000000,1,2,3,1,0,0,0\n2500000000,4,5,6,1,0,0,0,0.1,0.2\n",
              [make_pose(np.eye(3), [1.1, 2, 3]), make_pose(np.eye(3), [4.1, 5, 6])], [1.5, 2.5]),
    "tartanair": ("pose_left.txt", "1 2 3 0 0 0 1\n4 5 6 0 0 0 1\n",
                  [make_pose(NED_CAM, [1, 2, 3]), make_pose(NED_CAM, [4, 5, 6])], None),
}


def _sample(tmp_path: Path, fmt: str) -> Path:
    name, text, _, _ = SAMPLES[fmt]
    path = tmp_path / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    if fmt == "euroc":
        (tmp_path / "mav0" / "cam0").mkdir()
        (tmp_path / "mav0" / "cam0" / "sensor.yaml").write_text(SENSOR_YAML)
    return path


def test_the_names_are_the_table_s_and_the_literal_s() -> None:
    assert POSE_FORMATS == tuple(poses._FORMATS) == get_args(PoseFormat) == ("tum", "kitti", "euroc", "tartanair")
    assert all(name == spec.name for name, spec in poses._FORMATS.items())
    assert "POSE_FORMATS" in poses.__all__


def test_pose_format_offers_the_table_s_names() -> None:
    from tcstereo_cli.cli.options import pose_options

    command = click.command()(pose_options(lambda **_: None))
    choice = next(p.type for p in command.params if p.name == "pose_format")
    assert isinstance(choice, click.Choice) and tuple(choice.choices) == POSE_FORMATS


def test_counts_and_suffixes_tell_one_format_each() -> None:
    counts = [f.numbers for f in poses._FORMATS.values() if f.numbers is not None]
    suffixes = [f.suffix for f in poses._FORMATS.values() if f.suffix is not None]
    assert len(set(counts)) == len(counts) and len(set(suffixes)) == len(suffixes)


@pytest.mark.parametrize("fmt", POSE_FORMATS)
def test_every_format_reads_a_hand_made_file_of_its_own(tmp_path: Path, fmt: str) -> None:
    """Detected and given, with times exactly for the formats whose lines carry them (TUM, EuRoC)."""
    path = _sample(tmp_path, fmt)
    _, _, expected, times = SAMPLES[fmt]
    assert detect_pose_format(path) == fmt
    for given in (None, fmt):
        traj = read_poses(path, given)  # type: ignore[arg-type]
        np.testing.assert_allclose(traj.T_world_cam, np.stack(expected), atol=1e-12)
        if times is None:
            assert traj.timestamps is None
        else:
            np.testing.assert_allclose(traj.timestamps, times, rtol=0, atol=1e-9)
        assert (traj.timestamps is not None) == poses._FORMATS[fmt].timed


@pytest.mark.parametrize("fmt", ["euroc", "foo"])
def test_a_line_of_a_format_without_line_code_is_an_error_not_a_kitti_pose(fmt: str) -> None:
    """12 numbers that make a KITTI pose: only ``"kitti"`` reads them as one."""
    v = np.array([1.0, 0, 0, 1, 0, 1, 0, 2, 0, 0, 1, 3])
    np.testing.assert_array_equal(poses._line_pose(v, "x line 1", "kitti"), make_pose(np.eye(3), [1, 2, 3]))
    with pytest.raises(ValueError, match=f"^_line_pose: no code to read a pose from a line of a '{fmt}' file$"):
        poses._line_pose(v, "x line 1", fmt)  # type: ignore[arg-type]


@pytest.mark.parametrize("at_once", [False, True])
def test_a_format_added_to_the_table_is_detected_listed_and_refused_until_it_has_code(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, at_once: bool) -> None:
    """A format of 5 numbers a line added to the table alone: detection, the messages that list the
    formats and the readers follow the table, and reading it is a ValueError, not KITTI's code."""
    monkeypatch.setitem(poses._FORMATS, "foo", poses._FileFormat("foo", "Foo", numbers=5, timed=False,  # type: ignore[arg-type]
                                                                  at_once=at_once))
    five = tmp_path / "five.txt"
    five.write_text("1 0 0 0 1\n")
    assert detect_pose_format(five) == "foo"
    where = "_read_at_once: no code to read Foo poses at once" if at_once else "_line_pose: no code"
    with pytest.raises(ValueError, match=f"^{where}"):
        read_poses(five)
    nine = tmp_path / "nine.txt"
    nine.write_text("0 0 0 0 0 0 0 1 2\n")
    with pytest.raises(InputError, match=r"line 1: expected 8 numbers \(TUM\), 12 \(KITTI\) or 5 \(Foo\), got 9$"):
        detect_pose_format(nine)
    with pytest.raises(ValueError, match=r"^read_poses: fmt must be 'tum', 'kitti', 'euroc', 'tartanair', 'foo' or "
                                         r"None, got 'bar'$"):
        read_poses(five, "bar")  # type: ignore[arg-type]
    csv = tmp_path / "five.csv"
    csv.write_text("1 0 0 0 1\n")
    with pytest.raises(InputError, match=r"\(the format was guessed from the name \.csv; its lines hold 5 numbers, as "
                                         r"Foo's: --pose-format foo reads it so\)$"):
        read_poses(csv)
    csv.write_text("1 0 0 0 1 0\n")
    with pytest.raises(InputError, match=r"\(the format was guessed from the name \.csv; --pose-format tum, kitti, "
                                         r"tartanair or foo reads another format\)$"):
        read_poses(csv)


def test_matching_by_time_names_every_format_with_times() -> None:
    """EuRoC's poses carry times as TUM's do: the refusal of poses without times names both."""
    with pytest.raises(InputError, match=r"^p\.txt: matching poses to frames by time needs timestamps \(TUM or EuRoC "
                                         r"poses\); these have none$"):
        select_poses(poses.Trajectory(np.stack([np.eye(4)] * 2)), 2, np.array([0.0, 1.0]), where="p.txt")
