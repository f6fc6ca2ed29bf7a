"""``run_sequence(auto_poses=True)`` and ``tcstereo run --poses auto``: online poses inside the pipeline.

Scenes:

* the conftest sequence (fronto-parallel noise plane, rig moving 2 px worth
  along ``+x`` per frame) and a static copy of it (every frame = frame 0);
* the three-plane scene of ``tests/test_visual_odometry.py`` (wall, ground,
  card; 320x240, exact depth by ray casting) seen along a known camera path,
  with a test method that returns its exact disparity;
* a flat grey sequence (nothing to track).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from tcstereo_cli.cli.main import cli
from tcstereo_cli.errors import InputError
from tcstereo_cli.geometry.camera import StereoCalibration, disparity_from_depth
from tcstereo_cli.geometry.pose import make_pose, rotation_angle_deg
from tcstereo_cli.geometry.visual_odometry import OnlineTrajectory, VisualOdometry, VOConfig
from tcstereo_cli.io.calib import read_calibration, write_calibration_json
from tcstereo_cli.io.poses import read_poses
from tcstereo_cli.methods import registry
from tcstereo_cli.methods.registry import MethodOutput, register_method
from tcstereo_cli.pipeline import RunConfig, run_sequence


class RecordingMethod:
    """A temporal test method: the ``k``-th frame of a stream gets ``disparities[k]``
    (or ``constant`` everywhere); records the pose of every step; raises
    KeyboardInterrupt at the ``interrupt_at``-th step when set."""

    name = "recording"
    temporal = True

    def __init__(self, disparities: list[np.ndarray] | None = None, constant: float = 5.0,
                 interrupt_at: int | None = None) -> None:
        self.disparities, self.constant, self.interrupt_at = disparities, constant, interrupt_at
        self.poses: list[np.ndarray | None] = []

    def init_state(self) -> int:
        return 0

    def step(self, left, right, state, calib, T_world_cam):
        if self.interrupt_at is not None and len(self.poses) == self.interrupt_at:
            raise KeyboardInterrupt
        self.poses.append(None if T_world_cam is None else T_world_cam.copy())
        if self.disparities is not None:
            disp = self.disparities[state]
        else:
            disp = np.full(left.shape[:2], self.constant, np.float32)
        return MethodOutput(disp, {"k": state}), state + 1

    def describe(self) -> dict[str, Any]:
        return {"name": self.name}


@pytest.fixture
def recording(monkeypatch):
    """``recording(**kwargs)`` registers ``recording`` built with those arguments; returns the made instances."""
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    made: list[RecordingMethod] = []

    def use(**kwargs: Any) -> list[RecordingMethod]:
        def factory() -> RecordingMethod:
            made.append(RecordingMethod(**kwargs))
            return made[-1]

        register_method("recording", factory, "test method", replace=True)
        return made

    return use


def _config(seq, out: Path, **kw) -> RunConfig:
    base = dict(left=seq.left, right=seq.right, out_dir=out, calib=read_calibration(seq.calib), method="sgbm",
                max_disp=16, video=False, auto_poses=True)
    base.update(kw)
    return RunConfig(**base)


def _static(seq):
    """Make every frame of ``seq`` a copy of frame 0 (a camera that does not move)."""
    for view in (seq.left, seq.right):
        for t in range(1, seq.n_frames):
            shutil.copy(view / "000000.png", view / f"{t:06d}.png")
    return seq


def _write_rgb(path: Path, img: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    rgb = img if img.ndim == 3 else np.repeat(img[..., None], 3, axis=2)
    assert cv2.imwrite(str(path), cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR))


def test_static_camera_gives_identity_poses_and_writes_both_files(stereo_sequence, tmp_path):
    seq = _static(stereo_sequence)
    out = tmp_path / "out"
    result = run_sequence(_config(seq, out))
    tum, kitti = read_poses(out / "poses_tum.txt", "tum"), read_poses(out / "poses_kitti.txt", "kitti")
    assert result.pose_files == (out / "poses_tum.txt", out / "poses_kitti.txt")
    assert len(tum) == len(kitti) == 4
    np.testing.assert_allclose(tum.T_world_cam, np.tile(np.eye(4), (4, 1, 1)), atol=1e-6)
    np.testing.assert_allclose(kitti.T_world_cam, tum.T_world_cam, atol=1e-12)
    np.testing.assert_allclose(tum.timestamps, [0.0, 0.1, 0.2, 0.3])  # image folders: 10 fps
    doc = json.loads((out / "run.json").read_text())
    assert doc["settings"]["poses"]["source"] == "auto"
    assert doc["settings"]["poses"]["estimator"]["tracker"] == "lk"
    assert doc["poses"] == {"source": "auto", "files": ["poses_tum.txt", "poses_kitti.txt"], "fallbacks": [], "direct": []}
    assert [r["index"] for r in doc["per_frame"]] == [0, 1, 2, 3]
    assert all(r["pose_ms"] >= 0 for r in doc["per_frame"])
    assert result.pose_ms_per_frame == [r["pose_ms"] for r in doc["per_frame"]]
    assert result.pose_fallbacks == []


def test_half_scale_recovers_the_rig_translation(make_sequence, tmp_path):
    """96x128 input at --scale 0.5: the estimate runs at 48x64 on the method's own (sgbm)
    disparity with the halved intrinsics, and still gives metres: 2 px of a 10 px
    disparity at fx 50 is 2 * 0.5 m / 50 = 0.02 m per frame along x."""
    seq = make_sequence(tmp_path / "seq", height=96, width=128, disparity=10)
    out = tmp_path / "out"
    result = run_sequence(_config(seq, out, scale=0.5, max_disp=32))
    assert result.pose_fallbacks == []
    T = read_poses(out / "poses_kitti.txt", "kitti").T_world_cam
    np.testing.assert_allclose(T[:, :3, 3], [[0.02 * t, 0, 0] for t in range(4)], atol=1e-3)
    assert max(rotation_angle_deg(R) for R in T[:, :3, :3]) < 0.1


def test_a_pose_file_written_world_to_camera_is_named(make_sequence, tmp_path):
    """The rig moves 2 cm a frame along +x. The true camera-to-world file passes; the same poses
    inverted (T_cam_world) move it along -x, which the images contradict, and the warning names
    the readings that fit (with no rotation, w x y z quaternions read as x y z w only turn every
    pose by 180 degrees about x, which leaves a motion along x as it is); a file of identity
    poses fits no reading."""
    from tcstereo_cli.geometry.pose import invert_pose
    from tcstereo_cli.io.poses import Trajectory

    seq = make_sequence(tmp_path / "seq", height=96, width=128, disparity=10)
    true = read_poses(seq.poses_tum)
    np.testing.assert_allclose(true.T_world_cam[:, 0, 3], [0.0, 0.02, 0.04, 0.06], atol=1e-9)
    files = {"true": true, "inverted": Trajectory(np.stack([invert_pose(T) for T in true.T_world_cam]), true.timestamps),
             "still": Trajectory(np.tile(np.eye(4), (4, 1, 1)), true.timestamps)}
    heard: dict[str, list[str]] = {}
    for name, traj in files.items():
        heard[name] = []
        run_sequence(_config(seq, tmp_path / name, auto_poses=False, trajectory=traj, max_disp=32),
                     warn=heard[name].append)
        unused = "sgbm runs every frame on its own and does not use the poses of the pose file"
        assert heard[name][0] == unused  # sgbm: the file is checked all the same
        heard[name] = heard[name][1:]
    assert heard["true"] == []
    assert heard["inverted"] == [
        "the pose file moves the camera from frame 0 to 1 by (-20, +0, +0) mm, turning 0.00 deg, but the images show "
        "(+20, +0, +0) mm, turning 0.00 deg (and the next pair disagrees too); read as world-to-camera (T_cam_world) "
        "or as quaternions in w x y z order, the file agrees with them: is that how it was written? The file's "
        "poses are not used from frame 1 on: they would warp the previous frame by the wrong motion, so these "
        "frames run single-frame, as without poses"]
    assert len(heard["still"]) == 1 and "is it this recording's, in metres, of the left camera (not an IMU's " \
        "body)? The file's poses are not used from frame 1 on" in heard["still"][0]
    assert json.loads((tmp_path / "inverted" / "run.json").read_text())["warnings"][1:] == heard["inverted"]


def _three_plane_sequence(root: Path, n: int = 4):
    """The wall / ground / card scene of test_visual_odometry seen from ``T_world_cam(k) = step^k``
    (per frame 1 deg yaw, -0.5 deg pitch, 8.6 cm); returns ``(left dir, right dir, calib file,
    exact disparities, true poses)``."""
    from test_visual_odometry import CALIB, SCENE, render, rot

    step = make_pose(rot("y", 1.0) @ rot("x", -0.5), np.array([0.03, -0.01, 0.08]))
    poses = np.stack([np.linalg.matrix_power(step, k) for k in range(n)])
    to_right = make_pose(np.eye(3), np.array([CALIB.baseline_m, 0.0, 0.0]))
    disps = []
    for k in range(n):
        left, depth = render(SCENE, poses[k])
        right, _ = render(SCENE, poses[k] @ to_right)
        _write_rgb(root / "left" / f"{k:06d}.png", left)
        _write_rgb(root / "right" / f"{k:06d}.png", right)
        disps.append(disparity_from_depth(depth, CALIB).astype(np.float32))
    write_calibration_json(root / "calib.json", CALIB)
    return root / "left", root / "right", root / "calib.json", disps, poses


def test_known_motion_is_recovered_and_fed_to_the_method(tmp_path, recording):
    left, right, calib, disps, truth = _three_plane_sequence(tmp_path / "seq")
    made = recording(disparities=disps)
    out = tmp_path / "out"
    result = run_sequence(RunConfig(left=left, right=right, out_dir=out, calib=read_calibration(calib),
                                    method="recording", video=False, auto_poses=True))
    assert result.pose_fallbacks == []
    est = read_poses(out / "poses_kitti.txt", "kitti").T_world_cam
    # the method got exactly the written poses, the first frame the identity (the world frame)
    fed = made[0].poses
    np.testing.assert_array_equal(fed[0], np.eye(4))
    for k in range(4):
        np.testing.assert_allclose(fed[k], est[k], atol=1e-12)
    # bound: position within 1 % of the path travelled so far, orientation within 0.05 deg
    # (measured: 0.25 % and 0.009 deg after 3 frames of 8.6 cm and 1.1 deg each)
    path = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(truth[:, :3, 3], axis=0), axis=1))])
    for k in range(1, 4):
        assert np.linalg.norm(est[k, :3, 3] - truth[k, :3, 3]) <= 0.01 * path[k], k
        assert rotation_angle_deg(truth[k, :3, :3].T @ est[k, :3, :3]) <= 0.05, k


def test_frames_rescued_by_direct_alignment_stay_temporal_and_are_recorded(tmp_path, recording, monkeypatch):
    """PnP starved of corners (10 detected, 20 needed) on every frame: the direct alignment, given
    both current views, carries the whole run; run.json lists each rescued frame, none restarts."""
    import tcstereo_cli.run_poses as run_poses

    left, right, calib, disps, truth = _three_plane_sequence(tmp_path / "seq")
    monkeypatch.setattr(run_poses, "VisualOdometry", lambda: VisualOdometry(VOConfig(max_features=10, min_inliers=20)))
    made = recording(disparities=disps)
    out = tmp_path / "out"
    result = run_sequence(RunConfig(left=left, right=right, out_dir=out, calib=read_calibration(calib),
                                    method="recording", video=False, auto_poses=True))
    assert result.pose_fallbacks == []
    assert [rec["info"]["k"] for rec in json.loads((out / "run.json").read_text())["per_frame"]] == [0, 1, 2, 3]
    direct = json.loads((out / "run.json").read_text())["poses"]["direct"]
    assert [d["frame"] for d in direct] == [1, 2, 3] and result.pose_direct == direct
    assert all(d["pnp_reason"].startswith("too few feature matches") for d in direct)
    # what the warning's cause needs: the frames' size and how much of the previous disparity was valid
    assert [(d["frame_size"], d["disparity_valid"]) for d in direct] == [([320, 240], 1.0)] * 3
    est = read_poses(out / "poses_kitti.txt", "kitti").T_world_cam
    for k in range(1, 4):
        np.testing.assert_allclose(made[0].poses[k], est[k], atol=1e-12)
        # the same bounds as PnP's run above: 1 % of the path, 0.05 deg
        path = np.sum(np.linalg.norm(np.diff(truth[: k + 1, :3, 3], axis=0), axis=1))
        assert np.linalg.norm(est[k, :3, 3] - truth[k, :3, 3]) <= 0.01 * path, k
        assert rotation_angle_deg(truth[k, :3, :3].T @ est[k, :3, :3]) <= 0.05, k


def _grey(root: Path, n: int = 3) -> Path:
    """``n`` flat grey 64x48 frames in ``root/left`` and ``root/right``: nothing to track."""
    for k in range(n):
        for view in ("left", "right"):
            _write_rgb(root / view / f"{k:06d}.png", np.full((48, 64, 3), 128, np.uint8))
    return root


def test_flat_grey_sequence_records_fallbacks_and_runs_them_without_pose(tmp_path, recording):
    root = _grey(tmp_path / "grey")
    made = recording(constant=5.0)
    out = tmp_path / "out"
    result = run_sequence(RunConfig(left=root / "left", right=root / "right", out_dir=out,
                                    calib=StereoCalibration(50.0, 50.0, 31.5, 23.5, 0.1),
                                    method="recording", video=False, auto_poses=True))
    doc = json.loads((out / "run.json").read_text())
    falls = doc["poses"]["fallbacks"]
    assert [f["frame"] for f in falls] == [1, 2]
    for f in falls:
        assert f["reason"].startswith("too few feature matches (0 < 20)")
        assert f["n_inliers"] == 0 and f["n_matches"] == 0 and f["reprojection_rmse_px"] is None
        assert "ok" not in f
    assert result.pose_fallbacks == falls
    # Each fallback frame restarts the stream (fresh state: the recorded frame counter is 0
    # again) with the pose written for it; no motion was ever accepted, so that is the identity.
    assert [rec["info"]["k"] for rec in doc["per_frame"]] == [0, 0, 0]
    assert [rec.get("pose_restart") for rec in doc["per_frame"]] == [None, True, True]
    np.testing.assert_array_equal(np.stack(made[0].poses), np.tile(np.eye(4), (3, 1, 1)))
    T = read_poses(out / "poses_tum.txt", "tum").T_world_cam
    np.testing.assert_array_equal(T, np.tile(np.eye(4), (3, 1, 1)))


def test_a_frame_restarted_by_a_failed_pose_is_recorded_as_a_fallback(tmp_path, recording):
    """Its info said fallback false, as if it had run temporal; now it reads as a frame the method fell
    back on (fallback true, temporal false), pose_restart saying why, and the report lists it. A
    method without temporal state (SGBM) lost none: its info stays its own."""
    root = _grey(tmp_path / "grey")
    recording(constant=5.0)
    calib = StereoCalibration(50.0, 50.0, 31.5, 23.5, 0.1)
    out = tmp_path / "out"
    run_sequence(RunConfig(left=root / "left", right=root / "right", out_dir=out, calib=calib, method="recording",
                           video=False, auto_poses=True))
    doc = json.loads((out / "run.json").read_text())
    assert [rec["info"] for rec in doc["per_frame"]] == [
        {"k": 0}, {"k": 0, "temporal": False, "fallback": True}, {"k": 0, "temporal": False, "fallback": True}]
    assert [rec.get("pose_restart") for rec in doc["per_frame"]] == [None, True, True]
    assert ("## Frames without a temporal state\n\n2 of 3:\n\n- restarted by a failed pose estimate: 1, 2\n"
            in (out / "report.md").read_text())
    sgbm = tmp_path / "sgbm"
    run_sequence(RunConfig(left=root / "left", right=root / "right", out_dir=sgbm, calib=calib, method="sgbm",
                           max_disp=16, video=False, auto_poses=True))
    records = json.loads((sgbm / "run.json").read_text())["per_frame"]
    assert [sorted(rec["info"]) for rec in records] == [["num_disparities", "valid_fraction"]] * 3
    assert [rec.get("pose_restart") for rec in records] == [None, True, True]


def _outputs(out: Path) -> dict[str, bytes]:
    """Every output file but run.json and report.md, which record times."""
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file() and p.name not in ("run.json", "report.md")}


def _without_timing(path: Path) -> dict[str, Any]:
    doc = json.loads(path.read_text())
    doc.pop("timing")
    for rec in doc["per_frame"]:
        rec.pop("ms")
        rec.pop("pose_ms")
    return doc


@pytest.mark.parametrize("method", ["recording", "sgbm"])
def test_resume_with_auto_poses_equals_an_uninterrupted_run(stereo_sequence, tmp_path, recording, monkeypatch, method):
    """Interrupted at frame 2 and resumed: the estimates are replayed from frame 0, so the
    trajectory, the poses fed to the method and every output equal an uninterrupted run
    (for sgbm too, although a per-frame method is otherwise not replayed)."""
    from tcstereo_cli.methods import sgbm

    seq = stereo_sequence
    kw = dict(method=method, formats=("png", "npy"), video=True)
    if method == "recording":
        kw["max_disp"] = None
    ref_made = recording()
    ref = tmp_path / "ref"
    run_sequence(_config(seq, ref, **kw))

    out = tmp_path / "out"
    real_step = sgbm.SGBMMethod.step
    if method == "recording":
        recording(interrupt_at=2)
    else:
        calls: list[int] = []

        def failing(self, *args, **kwargs):
            if len(calls) == 2:
                raise KeyboardInterrupt
            calls.append(1)
            return real_step(self, *args, **kwargs)

        monkeypatch.setattr(sgbm.SGBMMethod, "step", failing)
    with pytest.raises(KeyboardInterrupt):
        run_sequence(_config(seq, out, **kw))
    doc = json.loads((out / "run.json").read_text())
    assert doc["frames_done"] == [0, 1] and doc["poses"]["files"] is None
    assert not (out / "poses_tum.txt").exists()

    monkeypatch.setattr(sgbm.SGBMMethod, "step", real_step)
    made = recording()
    result = run_sequence(_config(seq, out, resume=True, **kw))
    assert result.written == [2, 3]
    assert _outputs(out) == _outputs(ref)  # disparities, video and both pose files, byte for byte
    assert _without_timing(out / "run.json") == _without_timing(ref / "run.json")
    T = read_poses(out / "poses_kitti.txt", "kitti").T_world_cam
    np.testing.assert_allclose(T[:, 0, 3], [0.0, 0.04, 0.08, 0.12], atol=1e-3)  # the rig's 4 cm steps
    if method == "recording":
        assert len(made[-1].poses) == 4  # frames 0, 1 replayed, then 2, 3
        for got, want in zip(made[-1].poses, ref_made[0].poses):
            np.testing.assert_array_equal(got, want)


def test_resume_after_the_frames_but_before_the_trajectory_writes_it(stereo_sequence, tmp_path, monkeypatch):
    seq = _static(stereo_sequence)
    ref, out = tmp_path / "ref", tmp_path / "out"
    run_sequence(_config(seq, ref))
    real_write = OnlineTrajectory.write

    def interrupted(self, *args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(OnlineTrajectory, "write", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_sequence(_config(seq, out))
    assert json.loads((out / "run.json").read_text())["frames_done"] == [0, 1, 2, 3]
    monkeypatch.setattr(OnlineTrajectory, "write", real_write)
    result = run_sequence(_config(seq, out, resume=True))
    assert result.written == []
    assert _outputs(out) == _outputs(ref)
    # resuming a finished run replays nothing and reports the files
    assert run_sequence(_config(seq, out, resume=True)).pose_files == (out / "poses_tum.txt", out / "poses_kitti.txt")


def test_auto_poses_need_a_calibration_and_no_pose_file(stereo_sequence, tmp_path):
    seq = stereo_sequence
    with pytest.raises(InputError, match=r"^--poses auto needs a calibration; pass --calib"):
        run_sequence(_config(seq, tmp_path / "a", calib=None))
    with pytest.raises(InputError, match="cannot be combined with a pose file"):
        run_sequence(_config(seq, tmp_path / "b", trajectory=read_poses(seq.poses_tum)))
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def _run(*args: Any):
    return CliRunner().invoke(cli, ["run", *map(str, args)])


def _one_error_line(result, code: int) -> str:
    assert result.exit_code == code, result.output
    assert "Traceback" not in result.output
    errors = [ln for ln in result.output.splitlines() if ln.startswith("Error")]
    assert len(errors) == 1, result.output
    return errors[0]


def test_cli_poses_auto(stereo_sequence, tmp_path):
    seq = _static(stereo_sequence)
    out = tmp_path / "out"
    result = _run(seq.left, seq.right, "-o", out, "--calib", seq.calib, "--method", "sgbm", "--max-disp", "16",
                  "--no-video", "-q", "--poses", "auto")
    assert result.exit_code == 0, result.output
    assert f"poses:     {out / 'poses_tum.txt'}, poses_kitti.txt (auto, 0 single-frame fallbacks, 0 by direct alignment, " in result.output
    np.testing.assert_allclose(read_poses(out / "poses_tum.txt").T_world_cam, np.tile(np.eye(4), (4, 1, 1)), atol=1e-6)
    assert json.loads((out / "run.json").read_text())["settings"]["poses"]["source"] == "auto"


def test_cli_poses_auto_errors(stereo_sequence, tmp_path):
    seq = stereo_sequence
    line = _one_error_line(_run(seq.left, seq.right, "-o", tmp_path / "o", "--method", "sgbm", "-q",
                                "--poses", "auto"), code=1)
    assert line == "Error: --poses auto needs a calibration; pass --calib or --fx/--fy/--cx/--cy/--baseline"
    line = _one_error_line(_run(seq.left, seq.right, "-o", tmp_path / "o", "--calib", seq.calib, "-q",
                                "--poses", "auto", "--pose-format", "tum"), code=2)
    assert "--pose-format is for a pose file, not --poses auto" in line
    # a file called auto is still a file: ./auto
    line = _one_error_line(_run(seq.left, seq.right, "-o", tmp_path / "o", "--calib", seq.calib, "--method", "sgbm",
                                "-q", "--poses", "./auto"), code=1)
    assert "auto" in line and "--poses auto needs" not in line


def test_most_frames_by_direct_alignment_are_warned_about():
    """An audit's SGBM run at the default --max-disp left 15-18 % of the pixels valid: PnP failed
    on every frame and the photometric fallback gave all the motion (RPE 12.5 % against 1.4 %),
    with an empty warnings list."""
    from tcstereo_cli.run_poses import direct_pose_warnings

    direct = [{"frame": k, "pnp_reason": f"too few matches with valid depth ({10 + k} < 20)"} for k in (1, 2, 3)]
    direct.append({"frame": 5, "pnp_reason": "too few PnP inliers (8 of 40 lifted matches, need 16)"})
    (message,) = direct_pose_warnings(direct, 7)
    assert message.startswith("--poses auto: the motion of 4 of 6 frames came from the direct alignment, as tracked "
                              "features failed (most often: too few matches with valid depth (11 < 20)); ")
    assert direct_pose_warnings(direct[:3], 7) == []  # half of the frames or fewer: nothing to say
    assert direct_pose_warnings(direct[:1], 2) == []


def test_the_warning_about_direct_poses_names_what_made_pnp_fail():
    """The cause the warning gives fits the run: small frames of dense disparity (an audit's
    tcstereo run at --scale 0.25, 80x60, was told of SGBM's --max-disp), sparse disparity (SGBM at
    a --max-disp that leaves 17 % of the pixels valid), both, or neither (the PnP reason says it)."""
    from tcstereo_cli.run_poses import direct_pose_warnings

    def entries(size: list[int], valid: float) -> list[dict[str, Any]]:
        return [{"frame": k, "pnp_reason": "too few matches with valid depth (12 < 20)", "frame_size": size,
                 "disparity_valid": valid} for k in range(1, 10)]

    head = ("--poses auto: the motion of 9 of 9 frames came from the direct alignment, as tracked features failed "
            "(most often: too few matches with valid depth (12 < 20)); such poses are less accurate")
    small = ("The frames (80x60 px) are too small to track enough corners (the estimate suits frames 320-1280 px "
             "wide; a --scale below 1 makes them smaller)")
    sparse = ("The disparity is sparse (valid on 17 % of the pixels of those frames, the median): with --method sgbm, "
              "a --max-disp that fits the scene gives more")
    assert direct_pose_warnings(entries([80, 60], 1.0), 10) == [f"{head}. {small}"]
    assert direct_pose_warnings(entries([640, 480], 0.17), 10) == [f"{head}. {sparse}"]
    assert direct_pose_warnings(entries([80, 60], 0.17), 10) == [f"{head}. {small}. {sparse}"]
    assert direct_pose_warnings(entries([640, 480], 0.9), 10) == [head]


def test_a_frame_whose_pose_alone_disagrees_runs_single_frame_and_the_file_is_kept(make_sequence, tmp_path, recording):
    """Frame 0's pose 5 cm off, the others true: pair 0-1 disagrees, so frame 1 runs from a fresh
    state while the file is in doubt, with its pose; pair 1-2 agrees, which clears the file: frame 2
    warps frame 1 by the file's motion (it ran single-frame too, as frame 1 had been given no pose),
    nothing is dropped and nothing is said, and the report says why frame 1 ran single-frame (it
    called it a restart after a failed pose estimate)."""
    from tcstereo_cli.io.poses import Trajectory

    seq = make_sequence(tmp_path / "seq", n_frames=5, height=96, width=128, disparity=10)
    true = read_poses(seq.poses_tum)
    T = true.T_world_cam.copy()
    T[0, 0, 3] -= 0.05
    made = recording(constant=10.0)
    heard: list[str] = []
    out = tmp_path / "out"
    run_sequence(_config(seq, out, auto_poses=False, trajectory=Trajectory(T, true.timestamps), method="recording",
                         max_disp=None), warn=heard.append)
    assert heard == []
    assert [p is None for p in made[0].poses] == [False] * 5
    doc = json.loads((out / "run.json").read_text())
    assert "dropped_from" not in (doc.get("poses") or {})
    assert [r["info"]["k"] for r in doc["per_frame"]] == [0, 0, 1, 2, 3]  # a fresh state at frame 1 only
    assert [r.get("pose_doubted", False) for r in doc["per_frame"]] == [False, True, False, False, False]
    assert not any(r.get("pose_dropped") for r in doc["per_frame"])
    report = (out / "report.md").read_text()
    assert "- from a fresh state, as the pose file's motion to it disagreed with the images (the file was kept): 1\n" in report
    # a method without a state to lose (SGBM) was marked pose_doubted all the same
    run_sequence(_config(seq, tmp_path / "sgbm", auto_poses=False, trajectory=Trajectory(T, true.timestamps)))
    records = json.loads((tmp_path / "sgbm" / "run.json").read_text())["per_frame"]
    assert not any(r.get("pose_doubted") or r.get("pose_dropped") for r in records)


def test_a_pose_file_the_images_contradict_is_dropped_for_the_later_frames(make_sequence, tmp_path, recording):
    """The inverted file of the test above: pair 0-1 disagrees before frame 1 runs, so frame 1
    runs single-frame (a fresh state) while the file is in doubt; pair 1-2 disagrees too, so the
    file is dropped from frame 1 on: every later frame runs without its pose, and frame 1 and every
    later frame are marked as fallbacks with ``pose_dropped``, and the warning says from which frame and why; a resume rebuilds the same
    decision. (The check once decided only after frame 2 ran, so frames 1 and 2 took the wrong
    poses.)"""
    from tcstereo_cli.geometry.pose import invert_pose
    from tcstereo_cli.io.poses import Trajectory

    seq = make_sequence(tmp_path / "seq", n_frames=5, height=96, width=128, disparity=10)
    true = read_poses(seq.poses_tum)
    inverted = Trajectory(np.stack([invert_pose(T) for T in true.T_world_cam]), true.timestamps)
    made = recording(constant=10.0)
    heard: list[str] = []
    out = tmp_path / "out"
    run_sequence(_config(seq, out, auto_poses=False, trajectory=inverted, method="recording", max_disp=None),
                 warn=heard.append)
    assert len(heard) == 1 and heard[0].endswith(
        "is that how it was written? The file's poses are not used from frame 1 on: they would warp the previous "
        "frame by the wrong motion, so these frames run single-frame, as without poses")
    assert [p is None for p in made[0].poses] == [False, False, True, True, True]  # frame 1: in doubt, a fresh state
    doc = json.loads((out / "run.json").read_text())
    assert doc["poses"] == {"source": "file", "dropped_from": 1, "warning": heard[0]}
    assert [r.get("pose_dropped", False) for r in doc["per_frame"]] == [False, True, True, True, True]
    assert [r["info"] for r in doc["per_frame"]][:2] == [{"k": 0}, {"k": 0, "temporal": False, "fallback": True}]
    # a resume from frame 4 replays frames 0-3 and keeps the decision, and its warning
    (out / "disp" / "000004.png").unlink()
    heard.clear()
    run_sequence(_config(seq, out, auto_poses=False, trajectory=inverted, method="recording", max_disp=None,
                         resume=True), warn=heard.append)
    assert heard == [doc["poses"]["warning"]]
    # knowing the decision from the start, the replay gives frame 1 no pose: its fresh state makes the same disparity
    assert [p is None for p in made[1].poses] == [False, True, True, True, True]
    # a per-frame method (SGBM): its records say from which frame the file went unused, as poses.dropped_from
    # does (frame 1 was left unmarked, no frame of SGBM being doubted)
    run_sequence(_config(seq, tmp_path / "sgbm", auto_poses=False, trajectory=inverted))
    sgbm = json.loads((tmp_path / "sgbm" / "run.json").read_text())
    assert sgbm["poses"]["dropped_from"] == 1
    assert [r.get("pose_dropped", False) for r in sgbm["per_frame"]] == [False, True, True, True, True]
    again = json.loads((out / "run.json").read_text())
    assert again["per_frame"][4] == {**doc["per_frame"][4], "ms": again["per_frame"][4]["ms"]}


def test_a_run_recorded_before_the_direct_correlation_check_resumes(make_sequence, tmp_path):
    """``settings.poses.estimator.direct.min_correlation`` came later: a --poses auto run recorded
    without it resumes (it was refused as run with other settings)."""
    seq = make_sequence(tmp_path / "seq", height=96, width=128, disparity=10)
    out = tmp_path / "out"
    run_sequence(_config(seq, out))
    doc = json.loads((out / "run.json").read_text())
    del doc["settings"]["poses"]["estimator"]["direct"]["min_correlation"]
    (out / "run.json").write_text(json.dumps(doc))
    (out / "disp" / "000003.png").unlink()
    assert run_sequence(_config(seq, out, resume=True)).written == [3]
