"""io/poses.py: TUM / KITTI reading, writing, detection and frame matching."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tcstereo_cli.errors import InputError
from tcstereo_cli.geometry.pose import make_pose
from tcstereo_cli.io.poses import Trajectory, detect_pose_format, read_poses, select_poses, write_kitti, write_tum

S = 0.7071067811865476  # sqrt(0.5)


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def _random_traj(n, seed, stamps=True):
    rng = np.random.default_rng(seed)
    Rs = Rotation.random(n, random_state=seed).as_matrix()
    T = np.stack([make_pose(R, rng.normal(size=3) * 10) for R in Rs])
    return Trajectory(T, np.sort(rng.uniform(0, 100, n)) if stamps else None)


def test_tum_line_90_degrees_about_z(tmp_path):
    p = _write(tmp_path, "poses.txt", f"# timestamp tx ty tz qx qy qz qw\n\n1.5 1 2 3 0 0 {S} {S}\n")
    traj = read_poses(p)
    assert len(traj) == 1
    np.testing.assert_array_equal(traj.timestamps, [1.5])
    expected = np.array([[0, -1, 0, 1], [1, 0, 0, 2], [0, 0, 1, 3], [0, 0, 0, 1]], dtype=np.float64)
    np.testing.assert_allclose(traj[0], expected, atol=1e-15)
    assert traj.T_world_cam.dtype == np.float64 and traj.T_world_cam.shape == (1, 4, 4)


def test_a_byte_order_mark_and_crlf_line_ends_are_read_through(tmp_path):
    p = tmp_path / "bom.txt"
    p.write_bytes(b"\xef\xbb\xbf# timestamp tx ty tz qx qy qz qw\r\n1.5 1 2 3 0 0 0 1\r\n")
    traj = read_poses(p)
    np.testing.assert_array_equal(traj.timestamps, [1.5])
    np.testing.assert_array_equal(traj[0][:3, 3], [1, 2, 3])


def test_kitti_line(tmp_path):
    p = _write(tmp_path, "poses.txt", "1 0 0 0.5 0 1 0 -0.25 0 0 1 2\n0 -1 0 1 1 0 0 2 0 0 1 3\n")
    traj = read_poses(p)
    assert traj.timestamps is None and len(traj) == 2
    np.testing.assert_array_equal(traj[0], [[1, 0, 0, 0.5], [0, 1, 0, -0.25], [0, 0, 1, 2], [0, 0, 0, 1]])
    np.testing.assert_array_equal(traj[1][:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]])


def test_detect_pose_format(tmp_path):
    assert detect_pose_format(_write(tmp_path, "a.txt", "# c\n0 0 0 0 0 0 0 1\n")) == "tum"
    assert detect_pose_format(_write(tmp_path, "b.txt", "\n1 0 0 0 0 1 0 0 0 0 1 0\n")) == "kitti"
    with pytest.raises(InputError, match=r"c\.txt line 2: expected 8 numbers \(TUM\) or 12 \(KITTI\), got 7"):
        detect_pose_format(_write(tmp_path, "c.txt", "#\n0 0 0 0 0 0 1\n"))
    with pytest.raises(InputError, match="no poses"):
        detect_pose_format(_write(tmp_path, "d.txt", "# only a comment\n\n"))


def test_malformed_line_reports_its_number(tmp_path):
    good = "0 0 0 0 0 0 0 1\n"
    p = _write(tmp_path, "poses.txt", "# header\n" + good * 5 + "6 1 2 3 4\n")
    with pytest.raises(InputError, match=r"poses\.txt line 7: expected 8 numbers \(TUM\), got 5$"):
        read_poses(p)
    p = _write(tmp_path, "poses.txt", good + "1 0 0 x 0 0 0 1\n")
    with pytest.raises(InputError, match=r"poses\.txt line 2: malformed number 'x'"):
        read_poses(p)
    p = _write(tmp_path, "poses.txt", good + "1 0 0 0 0 0 0 0\n")
    with pytest.raises(InputError, match=r"line 2: quaternion .* norm 0"):
        read_poses(p)
    p = _write(tmp_path, "poses.txt", "1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 -1 0\n")
    with pytest.raises(InputError, match=r"poses\.txt line 2: rotation has determinant -1"):
        read_poses(p)
    p = _write(tmp_path, "poses.txt", "1 0 0 0 0 1 0 0 0 0 1 nan\n")
    with pytest.raises(InputError, match=r"line 1: pose contains NaN"):
        read_poses(p)
    with pytest.raises(InputError, match="not found"):
        read_poses(tmp_path / "missing.txt")


def test_times_must_increase_and_equal_times_are_none(tmp_path):
    """Two lines swapped gave frames each other's poses without a word; all-zero times are a
    file without times (matched by index), not one time for every pose."""
    line = "{} 0 0 0 0 0 0 1\n"
    p = _write(tmp_path, "swapped.txt", "# t x y z qx qy qz qw\n" + "".join(line.format(t) for t in (0, 0.1, 0.3, 0.2)))
    with pytest.raises(InputError, match=r"swapped\.txt line 5: time 0\.2 s is not after the line before's 0\.3 s; "
                                         r"poses must be in time order"):
        read_poses(p)
    p = _write(tmp_path, "twice.txt", "".join(line.format(t) for t in (0, 0.1, 0.1)))
    with pytest.raises(InputError, match=r"twice\.txt line 3: time 0\.1 s is not after the line before's 0\.1 s"):
        read_poses(p)
    assert read_poses(_write(tmp_path, "zeros.txt", line.format(0) * 3)).timestamps is None


def test_a_kitti_matrix_printed_with_four_decimals_is_read_as_the_rotation_nearest_it(tmp_path):
    R = Rotation.from_euler("xyz", [0.3, -0.2, 0.1]).as_matrix()
    text = " ".join(f"{v:.4f}" for v in make_pose(R, [1.0, 2.0, 3.0])[:3].ravel()) + "\n"
    T = read_poses(_write(tmp_path, "k4.txt", text)).T_world_cam[0]
    np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(T[:3, :3], R, atol=1e-4)
    with pytest.raises(InputError, match=r"k2\.txt line 1: rotation is not orthonormal"):
        read_poses(_write(tmp_path, "k2.txt", " ".join(f"{v:.2f}" for v in make_pose(R, [0, 0, 0])[:3].ravel())))


def test_explicit_format_mismatch(tmp_path):
    p = _write(tmp_path, "poses.txt", "0 0 0 0 0 0 0 1\n")
    with pytest.raises(InputError, match=r"line 1: expected 12 numbers \(KITTI\), got 8"):
        read_poses(p, "kitti")


def test_kitti_write_read_round_trip_is_exact(tmp_path):
    traj = _random_traj(6, seed=1, stamps=False)
    p = tmp_path / "poses_kitti.txt"
    write_kitti(p, traj)
    back = read_poses(p)
    np.testing.assert_array_equal(back.T_world_cam, traj.T_world_cam)
    assert back.timestamps is None
    assert len(p.read_text().splitlines()) == 6


def test_tum_write_read_round_trip(tmp_path):
    traj = _random_traj(6, seed=2)
    p = tmp_path / "poses_tum.txt"
    write_tum(p, traj)
    back = read_poses(p)
    np.testing.assert_array_equal(back.timestamps, traj.timestamps)  # %.17g keeps float64 exactly
    np.testing.assert_allclose(back.T_world_cam, traj.T_world_cam, atol=1e-14)
    np.testing.assert_array_equal(back.T_world_cam[:, :3, 3], traj.T_world_cam[:, :3, 3])
    # a second write of what was read gives the same quaternions to the last bits
    write_tum(tmp_path / "again.txt", back)
    np.testing.assert_allclose(read_poses(tmp_path / "again.txt").T_world_cam, back.T_world_cam, atol=1e-15)


def test_write_tum_without_timestamps_uses_index(tmp_path):
    traj = Trajectory(np.stack([np.eye(4)] * 3))
    write_tum(tmp_path / "p.txt", traj)
    np.testing.assert_array_equal(read_poses(tmp_path / "p.txt").timestamps, [0.0, 1.0, 2.0])


def test_trajectory_shape_checks():
    with pytest.raises(ValueError, match=r"\[N, 4, 4\], got \[4, 4\]"):
        Trajectory(np.eye(4))
    with pytest.raises(ValueError, match=r"timestamps must be \[2\], got \[3\]"):
        Trajectory(np.stack([np.eye(4)] * 2), np.zeros(3))


def test_select_poses_by_index():
    traj = _random_traj(5, seed=3)
    sel = select_poses(traj, 3)
    assert len(sel) == 3
    np.testing.assert_array_equal(sel.T_world_cam, traj.T_world_cam[:3])
    with pytest.raises(InputError, match="5 poses for 7 frames"):
        select_poses(traj, 7)


def test_select_poses_by_nearest_timestamp():
    T = np.stack([make_pose(np.eye(3), np.array([float(i), 0, 0])) for i in range(4)])
    traj = Trajectory(T[[2, 0, 3, 1]], np.array([2.0, 0.0, 3.0, 1.0]))  # unsorted on purpose
    sel = select_poses(traj, 5, frame_timestamps=np.array([0.1, 0.9, 1.6, 2.4, 5.0]))
    np.testing.assert_array_equal(sel.T_world_cam[:, 0, 3], [0.0, 1.0, 2.0, 2.0, 3.0])
    np.testing.assert_array_equal(sel.timestamps, [0.0, 1.0, 2.0, 2.0, 3.0])
    with pytest.raises(InputError, match=r"^poses: 1 of 5 frames have no pose within 0\.5 s \(the first: frame 4, "
                       r"t=5\.000000 s, 2\.000000 s from the nearest pose\); the poses span t=0\.000000-3\.000000 s$"):
        select_poses(traj, 5, frame_timestamps=np.array([0.1, 0.9, 1.6, 2.4, 5.0]), max_dt=0.5)
    # the first frame out of reach is named, not the farthest, and the file starts the message
    with pytest.raises(InputError, match=r"^p\.txt: 2 of 5 frames .* \(the first: frame 3, t=3\.800000 s, 0\.800000 s "):
        select_poses(traj, 5, frame_timestamps=np.array([0.0, 1.0, 2.0, 3.8, 6.0]), max_dt=0.5, where="p.txt")
    with pytest.raises(InputError, match="needs timestamps"):
        select_poses(Trajectory(T), 2, frame_timestamps=np.array([0.0, 1.0]))


def test_select_poses_single_pose_trajectory():
    traj = Trajectory(np.eye(4)[None], np.array([10.0]))
    sel = select_poses(traj, 3, frame_timestamps=np.array([9.0, 10.0, 11.5]))
    np.testing.assert_array_equal(sel.timestamps, [10.0, 10.0, 10.0])
    with pytest.raises(InputError, match=r"1 of 3 frames .* \(the first: frame 2, t=11\.500000 s, 1\.500000 s .* span t=10\.000000-10\.000000 s"):
        select_poses(traj, 3, frame_timestamps=np.array([9.0, 10.0, 11.5]), max_dt=1.0)


EUROC_HEADER = "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z []\n"


def _euroc(tmp_path, lines: str, sensor: bool = True):
    """A mav0 tree: the ground truth CSV and, with ``sensor``, cam0's pose in the body frame:
    turned 90 deg about z, 0.1 m along the body's x."""
    gt = tmp_path / "mav0" / "state_groundtruth_estimate0" / "data.csv"
    gt.parent.mkdir(parents=True)
    gt.write_text(EUROC_HEADER + lines)
    if sensor:
        (tmp_path / "mav0" / "cam0").mkdir()
        (tmp_path / "mav0" / "cam0" / "sensor.yaml").write_text(
            "T_BS:\n  cols: 4\n  rows: 4\n  data: [0, -1, 0, 0.1, 1, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]\n"
        )
    return gt


def test_euroc_ground_truth_becomes_cam0_s_poses(tmp_path):
    """By hand: the body at (1, 2, 3) unturned puts cam0 at (1.1, 2, 3), turned 90 deg; the body
    turned 90 deg about z at the origin puts it at (0, 0.1, 0), turned 180 deg."""
    gt = _euroc(tmp_path, "1403636579763555584,1,2,3,1,0,0,0,0.1,0.2,0.3\n"
                          f"1403636579768555520,0,0,0,{S},0,0,{S},0,0,0\n")
    assert detect_pose_format(gt) == "euroc"
    traj = read_poses(gt)
    Rz90 = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    np.testing.assert_allclose(traj.T_world_cam[0], make_pose(Rz90, [1.1, 2.0, 3.0]), atol=1e-12)
    np.testing.assert_allclose(traj.T_world_cam[1], make_pose(Rz90 @ Rz90, [0.0, 0.1, 0.0]), atol=1e-12)
    np.testing.assert_allclose(traj.timestamps, [1403636579.763555584, 1403636579.768555520], rtol=0, atol=1e-6)
    with pytest.raises(InputError, match=r"data\.csv line 3: expected at least 8 numbers \(EuRoC"):
        read_poses(_write(tmp_path, "mav0/state_groundtruth_estimate0/data.csv", EUROC_HEADER + "1,0,0,0,1,0,0,0\n2,0,0\n"))
    with pytest.raises(InputError, match=r"holds the body's poses; cam0's pose in the body frame is read from .*"
                                         r"cam0/sensor\.yaml, which does not exist"):
        read_poses(_euroc(tmp_path / "bare", "1,0,0,0,1,0,0,0\n", sensor=False))
    with pytest.raises(InputError, match=r"data\.csv line 2: the timestamp '1403636579\.76' is a time in seconds; "
                                         r"EuRoC times are integer nanoseconds"):
        read_poses(_euroc(tmp_path / "secs", "1403636579.76,0,0,0,1,0,0,0\n"))
    bad = _euroc(tmp_path / "skew", "1,0,0,0,1,0,0,0\n")
    (bad.parent.parent / "cam0" / "sensor.yaml").write_text("T_BS:\n  cols: 4\n  rows: 4\n  data: [1, 0.5, 0, 0, 0, 1, 0, "
                                                           "0, 0, 0, 1, 0, 0, 0, 0, 1]\n")
    with pytest.raises(InputError, match=r"cam0/sensor\.yaml T_BS: rotation is not orthonormal"):
        read_poses(bad)


def test_a_tum_file_named_csv_says_its_format_was_guessed(tmp_path):
    """A ``.csv`` is taken for EuRoC ground truth; when it is a TUM file the error said only that
    cam0/sensor.yaml is missing. It says the format was guessed, and what the lines look like."""
    p = _write(tmp_path, "traj.csv", "0 0 0 0 0 0 0 1\n0.1 0.1 0 0 0 0 0 1\n")
    with pytest.raises(InputError, match=r"sensor\.yaml, which does not exist \(the format was guessed from the name "
                       r"\.csv; its lines hold 8 numbers, as TUM's: --pose-format tum reads it so\)$"):
        read_poses(p)
    with pytest.raises(InputError, match=r"does not exist$"):  # the format given: nothing was guessed
        read_poses(p, "euroc")
    assert len(read_poses(p, "tum")) == 2


def test_euroc_columns_in_a_txt_file_name_the_euroc_format(tmp_path):
    """EuRoC ground truth's 17 columns in a file not named .csv: the count error names --pose-format euroc."""
    row = "1403636579763555584," + ",".join(["0", "0", "0", "1", "0", "0", "0"] + ["0.1"] * 9)
    p = _write(tmp_path, "gt.txt", row + "\n")
    hint = r"; 17 numbers is EuRoC ground truth's layout \(timestamp, p xyz, q wxyz, velocities, biases\): " \
           r"--pose-format euroc reads it$"
    with pytest.raises(InputError, match=r"line 1: expected 8 numbers \(TUM\) or 12 \(KITTI\), got 17" + hint):
        detect_pose_format(p)
    with pytest.raises(InputError, match=r"line 1: expected 8 numbers \(TUM\), got 17" + hint):
        read_poses(p, "tum")
    with pytest.raises(InputError, match=r"got 9$"):  # another count: no hint
        detect_pose_format(_write(tmp_path, "nine.txt", "0 0 0 0 0 0 0 1 2\n"))


def test_clock_rates_by_hand() -> None:
    """12 frames 0.04 s apart against 12 poses 0.1 s apart (a 25 fps video of a 10 Hz recording):
    the 12 frames' nearest poses are 0 0 1 1 2 2 2 3 3 4 4 4 (0.00-0.44 s against 0.0-1.1 s), 5
    distinct. A clock of the same rate shifted by 0.06 s, or the frames of a --stride 2 run (0.08 s
    apart, 0.04 s per input frame), are no other rate."""
    from tcstereo_cli.io.poses import ClockRates, clock_rates

    frames, poses = 0.04 * np.arange(12), 0.1 * np.arange(12)
    assert clock_rates(frames, poses) == ClockRates(pytest.approx(0.04), pytest.approx(0.1), True, 12, 5)
    assert clock_rates(frames, frames + 0.06) is None
    used = np.arange(0, 12, 2)
    assert clock_rates(frames[used], frames + 0.06, used) is None
    assert clock_rates(frames[:1], poses) is None
