"""``tcstereo run`` with an unrectified calibration: rendered raw views of a known rig and motion."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from tcstereo_cli.cli.main import cli
from tcstereo_cli.geometry.camera import scaled_intrinsics
from tcstereo_cli.geometry.pose import make_pose
from tcstereo_cli.geometry.rectify import StereoRig, coverage_warnings, rectify_rig
from tcstereo_cli.io.disparity import read_disparity
from tcstereo_cli.io.poses import Trajectory, read_poses, write_tum
from test_pipeline import read_ply
from test_rectify import K as K_PLAIN, _fisheye_rig, _raw_rig, _render, _texture, rot

STEPS = np.array([[0.01 * k, 0.0, 0.1 * k] for k in range(4)])  # the left camera's centre per frame, metres


def _raw_sequence(root: Path) -> tuple[StereoRig, float]:
    """Four raw frame pairs of the rig of ``test_rectify`` walking towards its textured plane (10 cm a
    frame, 1 cm to the right), the rig as an OpenCV file ``raw.yml`` and the poses ``poses.txt``."""
    rig, z0 = _raw_rig()
    tex = _texture()
    for k, c in enumerate(STEPS):
        for view, (K, D, R, t) in (("left", (rig.K1, rig.D1, np.eye(3), -c)), ("right", (rig.K2, rig.D2, rig.R, rig.T - rig.R @ c))):
            (root / view).mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(root / view / f"{k:06d}.png"), _render(K, D, R, t, z0, tex))
    _rig_file(root / "raw.yml", rig)
    write_tum(root / "poses.txt", Trajectory(np.stack([make_pose(np.eye(3), c) for c in STEPS])))
    return rig, z0


def _rig_file(path: Path, rig: StereoRig, size: tuple[int, int] | None = None) -> Path:
    """``rig`` as an OpenCV file (``K1 D1 K2 D2 R T``, and ``image_width``, ``image_height`` from
    ``size`` ``(W, H)`` when given)."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for name in ("K1", "D1", "K2", "D2", "R", "T"):
        fs.write(name, getattr(rig, name))
    if size is not None:
        fs.write("image_width", size[0])
        fs.write("image_height", size[1])
    fs.release()
    return path


def _run(root: Path, out: Path, *extra: str):
    args = ["run", root / "left", root / "right", "-o", out, "--method", "sgbm", "--max-disp", "48",
            "--format", "npy", "--no-video", "-q", *extra]
    return CliRunner().invoke(cli, list(map(str, args)))


def test_raw_views_are_rectified_before_matching(tmp_path: Path) -> None:
    rig, z0 = _raw_sequence(tmp_path)
    result = _run(tmp_path, tmp_path / "out", "--calib", tmp_path / "raw.yml", "--poses", tmp_path / "poses.txt")
    assert result.exit_code == 0, result.output
    rect = rectify_rig(rig, (240, 320))
    doc = json.loads((tmp_path / "out" / "run.json").read_text())
    assert doc["settings"]["rectification"]["P1"] == rect.P1.tolist()
    assert doc["settings"]["calibration"]["fx"] == pytest.approx(rect.calibration.fx)
    assert doc["settings"]["calibration_input"]["R"] == rig.R.tolist()
    assert "rectified with this unrectified rig" in (tmp_path / "out" / "report.md").read_text()
    c = rect.calibration
    assert f"rectified: the views, before matching (fx {c.fx:.2f}, cx {c.cx:.2f}" in result.output

    # frame 0: the plane's disparity at the centre of the rectified left view, from the ray geometry
    ray = rect.R1.T @ np.linalg.inv(rect.P1[:, :3]) @ np.array([160.0, 120.0, 1.0])
    d_true = c.fx * c.baseline_m / (rect.R1 @ (ray * z0 / ray[2]))[2]
    d = read_disparity(tmp_path / "out" / "disp" / "000000.npy")[100:140, 130:190]
    assert abs(float(np.median(d)) - d_true) < 0.25, (np.median(d), d_true)

    # the control: the raw views taken as a rectified pair are matched 10 px off (the 2 deg turn)
    naive = _run(tmp_path, tmp_path / "naive", "--fx", "300", "--fy", "300", "--cx", "159.5", "--cy", "119.5",
                 "--baseline", "0.12")
    assert naive.exit_code == 0, naive.output
    assert "rectified:" not in naive.output
    d_naive = read_disparity(tmp_path / "naive" / "disp" / "000000.npy")[100:140, 130:190]
    assert abs(float(np.median(d_naive[d_naive > 0])) - d_true) > 3.0


def _kalibr_camchain(path: Path, rig: StereoRig, model: str = "equidistant") -> Path:
    """``rig`` as a Kalibr camchain with lenses of distortion ``model`` (``T_cn_cnm1`` is OpenCV's ``R | T``)."""
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = rig.R, rig.T

    def camera(K: np.ndarray, D: np.ndarray) -> str:
        return (f"  camera_model: pinhole\n  intrinsics: {[float(v) for v in (K[0, 0], K[1, 1], K[0, 2], K[1, 2])]!r}\n"
                f"  distortion_model: {model}\n  distortion_coeffs: {D.tolist()!r}\n  resolution: [320, 240]\n")

    rows = "".join(f"  - {row.tolist()!r}\n" for row in T)
    path.write_text("cam0:\n" + camera(rig.K1, rig.D1) + "cam1:\n  T_cn_cnm1:\n" + rows + camera(rig.K2, rig.D2))
    return path


def test_fisheye_views_from_a_kalibr_camchain_are_rectified_before_matching(tmp_path: Path) -> None:
    rig, z0 = _fisheye_rig()
    tex = cv2.resize(_texture(), (1200, 1200), interpolation=cv2.INTER_CUBIC)
    for view, (K, D, R, t) in (("left", (rig.K1, rig.D1, np.eye(3), np.zeros(3))), ("right", (rig.K2, rig.D2, rig.R, rig.T))):
        (tmp_path / view).mkdir()
        cv2.imwrite(str(tmp_path / view / "000000.png"), _render(K, D, R, t, z0, tex, "fisheye", half_extent=4.0))
    chain = _kalibr_camchain(tmp_path / "camchain.yaml", rig)
    result = _run(tmp_path, tmp_path / "out", "--calib", chain, "--max-disp", "16")
    assert result.exit_code == 0, result.output
    doc = json.loads((tmp_path / "out" / "run.json").read_text())
    assert doc["settings"]["calibration_input"]["lens_model"] == "fisheye"
    rect = rectify_rig(rig, (240, 320))
    assert doc["settings"]["calibration"]["fx"] == pytest.approx(110.0)
    c = rect.calibration
    ray = rect.R1.T @ np.linalg.inv(rect.P1[:, :3]) @ np.array([160.0, 120.0, 1.0])
    d_true = c.fx * c.baseline_m / (rect.R1 @ (ray * z0 / ray[2]))[2]
    d = read_disparity(tmp_path / "out" / "disp" / "000000.npy")[100:140, 130:190]
    assert abs(float(np.median(d)) - d_true) < 0.25, (np.median(d), d_true)  # measured 8.94 against 8.80 px
    # the control: the same file read as a radial-tangential rig is rectified wrongly
    radtan = tmp_path / "radtan.yaml"
    radtan.write_text(chain.read_text().replace("equidistant", "radtan"))
    wrong = _run(tmp_path, tmp_path / "wrong", "--calib", radtan, "--max-disp", "16")
    assert wrong.exit_code == 0, wrong.output
    d_wrong = read_disparity(tmp_path / "wrong" / "disp" / "000000.npy")[100:140, 130:190]
    assert abs(float(np.median(d_wrong[d_wrong > 0])) - d_true) > 1.0  # measured 11.75 against 8.80 px


def test_auto_poses_of_a_rectified_run_are_the_physical_camera_s(tmp_path: Path) -> None:
    rig, _ = _raw_sequence(tmp_path)
    result = _run(tmp_path, tmp_path / "out", "--calib", tmp_path / "raw.yml", "--poses", "auto")
    assert result.exit_code == 0, result.output
    est = read_poses(tmp_path / "out" / "poses_kitti.txt", "kitti").T_world_cam
    np.testing.assert_allclose(est[:, :3, 3], STEPS, atol=1.5e-3)  # measured: within 1.1 mm over 30 cm
    # the same motion as the rectified camera sees it: frame 3 5.5 mm to the side, so the check can tell
    rect = rectify_rig(rig, (240, 320))
    truth = np.stack([make_pose(np.eye(3), c) for c in STEPS])
    as_rectified = np.linalg.inv(rect.rectified_poses(truth[:1])) @ rect.rectified_poses(truth)
    assert np.abs(as_rectified[3, :3, 3] - STEPS[3]).max() > 5e-3


def test_world_point_clouds_of_a_rectified_run_are_in_the_world_of_the_pose_files(tmp_path: Path) -> None:
    """With ``--ply-frame world`` each frame's cloud is its camera cloud (rectified left view) turned
    back by ``R1`` into the physical camera and moved by that frame's pose as the pose file has it:
    the given file, or the ``poses_tum.txt`` that ``--poses auto`` wrote. So every frame's cloud lies
    on the plane ``Z = 2 m`` of the world, where the camera clouds see it 10 cm nearer each frame."""
    rig, z0 = _raw_sequence(tmp_path)
    R1 = rectify_rig(rig, (240, 320)).R1
    camera = tmp_path / "camera"
    assert _run(tmp_path, camera, "--calib", tmp_path / "raw.yml", "--ply").exit_code == 0
    clouds = [read_ply(camera / "ply" / f"{k:06d}.ply") for k in range(4)]
    xyz = [np.stack([c["x"], c["y"], c["z"]], 1).astype(np.float64) for c in clouds]
    np.testing.assert_allclose([np.median(c[:, 2]) for c in xyz], z0 - STEPS[:, 2], atol=0.025)
    for poses in (tmp_path / "poses.txt", "auto"):
        out = tmp_path / ("auto" if poses == "auto" else "file")
        result = _run(tmp_path, out, "--calib", tmp_path / "raw.yml", "--poses", poses, "--ply", "--ply-frame", "world")
        assert result.exit_code == 0, result.output
        assert "(world coordinates, every pixel)" in result.output
        T = read_poses(out / "poses_tum.txt" if poses == "auto" else poses).T_world_cam
        for k in range(4):
            rec = read_ply(out / "ply" / f"{k:06d}.ply")
            world = np.stack([rec["x"], rec["y"], rec["z"]], 1).astype(np.float64)
            np.testing.assert_allclose(world, (xyz[k] @ R1) @ T[k, :3, :3].T + T[k, :3, 3], atol=2e-5)
            assert abs(np.median(world[:, 2]) - z0) < 0.025  # measured 1.982-2.006 m (sgbm's bias)
            assert np.array_equal(rec[["r", "g", "b"]], clouds[k][["r", "g", "b"]])
    result = _run(tmp_path, tmp_path / "none", "--calib", tmp_path / "raw.yml", "--ply", "--ply-frame", "world")
    assert result.exit_code == 2 and "--ply-frame world needs poses; pass --poses FILE or --poses auto" in result.output


def test_unrectified_calibration_errors_are_one_line(tmp_path: Path) -> None:
    _raw_sequence(tmp_path)
    fs = cv2.FileStorage(str(tmp_path / "partial.yml"), cv2.FILE_STORAGE_WRITE)
    fs.write("R", np.eye(3))
    fs.write("T", np.array([-0.1, 0.0, 0.0]))
    fs.release()
    result = _run(tmp_path, tmp_path / "out", "--calib", tmp_path / "partial.yml")
    assert result.exit_code == 1 and "Traceback" not in result.output
    assert "partial.yml: an unrectified calibration (R, T) needs K1 D1 K2 D2 R T; missing K1 D1 K2 D2" in result.output
    # calibrated at another aspect ratio than the frames
    rig, _ = _raw_rig()
    result = _run(tmp_path, tmp_path / "out2", "--calib", _rig_file(tmp_path / "wide.yml", rig, (640, 360)))
    assert result.exit_code == 1 and "Traceback" not in result.output
    assert "calibrated at 640x360, the frames are 320x240" in result.output
    assert not (tmp_path / "out2").exists()  # refused before anything was written


def test_the_preview_and_export_video_show_the_rectified_left_view(tmp_path: Path) -> None:
    from tcstereo_cli.io.video import read_video_frames

    rig, _ = _raw_sequence(tmp_path)
    out = tmp_path / "out"
    args = ["run", tmp_path / "left", tmp_path / "right", "-o", out, "--method", "sgbm", "--max-disp", "48",
            "--calib", tmp_path / "raw.yml", "-q"]
    assert CliRunner().invoke(cli, list(map(str, args))).exit_code == 0
    export = CliRunner().invoke(cli, ["export-video", str(out), "-o", str(tmp_path / "again.mp4"), "-q"])
    assert export.exit_code == 0, export.output
    raw = cv2.cvtColor(cv2.imread(str(tmp_path / "left" / "000000.png")), cv2.COLOR_BGR2RGB).astype(float)
    rectified = rectify_rig(rig, (240, 320)).remap(raw.astype(np.uint8), "left").astype(float)
    for video in (out / "disparity.mp4", tmp_path / "again.mp4"):
        frames = read_video_frames(video)
        panel = next(frames)[:240, :320].astype(float)
        frames.close()
        # the rectified view is 1.4 deg turned and zoomed against the raw one: far apart
        assert np.abs(panel - rectified).mean() < 0.3 * np.abs(panel - raw).mean(), video


def test_eval_of_a_rectified_run_uses_its_calibration_and_turns_the_poses(tmp_path: Path) -> None:
    from tcstereo_cli.evaluation import _resolve

    rig, _ = _raw_sequence(tmp_path)
    out = tmp_path / "out"
    assert _run(tmp_path, out, "--calib", tmp_path / "raw.yml", "--poses", tmp_path / "poses.txt").exit_code == 0
    rect = rectify_rig(rig, (240, 320))
    inputs = _resolve(out, None, None, None, tmp_path / "poses.txt", None, None)
    assert inputs.calib == rect.calibration and inputs.calib_src.endswith("run.json (rectified)")
    physical = read_poses(tmp_path / "poses.txt").T_world_cam
    np.testing.assert_allclose(inputs.poses.T_world_cam, rect.rectified_poses(physical), atol=1e-12)
    assert np.abs(inputs.poses.T_world_cam - physical).max() > 1e-2  # R1 turns them: the check can fail
    result = CliRunner().invoke(cli, ["eval", str(out), "--poses", str(tmp_path / "poses.txt"), "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.output)["summary"]["self_consistency"]["abs_dd"] < 0.5
    # a run of rectified frames uses its recorded calibration as it is; a bare folder of
    # predictions without a calibration stays an error of one line
    plain = _run(tmp_path, tmp_path / "plain", "--fx", "300", "--fy", "300", "--cx", "159.5", "--cy", "119.5",
                 "--baseline", "0.12")
    assert plain.exit_code == 0
    result = CliRunner().invoke(cli, ["eval", str(tmp_path / "plain"), "--poses", str(tmp_path / "poses.txt"), "--json"])
    assert result.exit_code == 0 and json.loads(result.output)["inputs"]["calib"] == str(tmp_path / "plain" / "run.json")
    # (a run's own disp/ is the run, so the bare folder is a copy of it)
    shutil.copytree(tmp_path / "plain" / "disp", tmp_path / "bare")
    result = CliRunner().invoke(cli, ["eval", str(tmp_path / "bare"), "--poses", str(tmp_path / "poses.txt")])
    assert result.exit_code == 1 and "given without a calibration: add --calib FILE" in result.output


def test_rgb_frames_are_the_rectified_left_view_the_depth_belongs_to(tmp_path: Path) -> None:
    rig, _ = _raw_sequence(tmp_path)
    out = tmp_path / "out"
    result = _run(tmp_path, out, "--calib", tmp_path / "raw.yml", "--rgb", "--depth")
    assert result.exit_code == 0, result.output
    assert f"rgb:       {out / 'rgb'}" in result.output
    rect = rectify_rig(rig, (240, 320))
    for k in range(4):
        raw = cv2.cvtColor(cv2.imread(str(tmp_path / "left" / f"{k:06d}.png")), cv2.COLOR_BGR2RGB)
        rgb = cv2.cvtColor(cv2.imread(str(out / "rgb" / f"{k:06d}.png")), cv2.COLOR_BGR2RGB)
        np.testing.assert_array_equal(rgb, rect.remap(raw, "left"))  # exactly the view the network matched
        assert np.abs(rgb.astype(int) - raw).mean() > 10  # not the raw frame: the check can fail
        assert cv2.imread(str(out / "depth" / f"{k:06d}.png"), cv2.IMREAD_UNCHANGED).shape == rgb.shape[:2]
    assert "`rgb/` (the processed left frames)" in (out / "report.md").read_text()


def test_a_camchain_whose_cameras_share_no_view_is_refused_in_one_line(tmp_path: Path) -> None:
    """cam1 turned 90 deg: the run used to go on with a wholly black left view (6.9 % of the pixels got
    a disparity), though the cameras see nothing in common."""
    _raw_sequence(tmp_path)
    quarter_turn = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    turned = StereoRig(K_PLAIN, np.zeros(4), K_PLAIN, np.zeros(4), quarter_turn, np.array([-0.2, 0.0, 0.0]))
    chain = _kalibr_camchain(tmp_path / "k_90.yaml", turned, "radtan")
    result = _run(tmp_path, tmp_path / "out", "--calib", chain)
    assert result.exit_code == 1 and "Traceback" not in result.output
    assert result.output.strip().splitlines() == [
        f"Error: {chain}: the stereo rig cannot be rectified (no common view): 0.0 % of the rectified left view and "
        "100.0 % of the right one lie inside the cameras' images; are R and T the right camera's pose in the left "
        "camera's frame?"]
    assert not (tmp_path / "out").exists()


def test_a_rig_whose_rectified_views_are_partly_black_is_warned_about(tmp_path: Path) -> None:
    rig, _ = _raw_sequence(tmp_path)
    toed = replace(rig, R=rot("y", -40.0))
    path = _rig_file(tmp_path / "toed.yml", toed)
    result = _run(tmp_path, tmp_path / "out", "--calib", path, "--end", "1")
    assert result.exit_code == 0, result.output
    (text,) = coverage_warnings(rectify_rig(toed, (240, 320)))
    assert text.startswith("70.7 % of the rectified left view and 100.0 % of the right one lie inside")
    assert f"warning: {path}: {text}" in result.output
    assert json.loads((tmp_path / "out" / "run.json").read_text())["warnings"][0] == f"{path}: {text}"
    plain = _run(tmp_path, tmp_path / "plain", "--calib", tmp_path / "raw.yml", "--end", "1")
    assert plain.exit_code == 0 and "warning" not in plain.output  # the rig as calibrated: wholly covered


def test_a_rig_calibrated_at_twice_the_frame_size_is_scaled_with_a_warning(tmp_path: Path) -> None:
    """As a rectified calibration for frames of another size is: the scaling is said, and right."""
    rig, _ = _raw_sequence(tmp_path)
    twice = replace(rig, K1=scaled_intrinsics(rig.K1, 2.0, 2.0), K2=scaled_intrinsics(rig.K2, 2.0, 2.0))
    path = _rig_file(tmp_path / "twice.yml", twice, (640, 480))
    result = _run(tmp_path, tmp_path / "out", "--calib", path, "--end", "1")
    assert result.exit_code == 0, result.output
    note = f"{path}: the calibration is for 640x480 frames; it is scaled to these 320x240 ones"
    assert f"warning: {note}" in result.output
    doc = json.loads((tmp_path / "out" / "run.json").read_text())
    assert doc["warnings"] == [note]  # the rows of the views rectified so line up: nothing else to say
    np.testing.assert_allclose(doc["settings"]["rectification"]["P1"], rectify_rig(rig, (240, 320)).P1, atol=1e-9)


def test_wrong_calibrations_and_swapped_views_are_warned_about_on_the_first_frame(tmp_path: Path) -> None:
    rig, _ = _raw_sequence(tmp_path)

    def run(name: str, calib: Path, left: str = "left", right: str = "right") -> tuple[str, dict]:
        args = ["run", tmp_path / left, tmp_path / right, "-o", tmp_path / name, "--calib", calib, "--method", "sgbm",
                "--max-disp", "48", "--format", "npy", "--no-video", "--end", "1", "-q"]
        result = CliRunner().invoke(cli, list(map(str, args)))
        assert result.exit_code == 0, result.output
        return result.output, json.loads((tmp_path / name / "run.json").read_text())

    output, doc = run("good", tmp_path / "raw.yml")
    assert "warning" not in output and doc["warnings"] == []
    check = doc["row_check"]
    assert check["frame"] == 0 and check["matches"] > 300 and check["median_offset_px"] < 0.05  # measured 622, 0.009
    assert check["negative_share"] == 0.0

    # K1 and K2 swapped: the rectified rows lie 5 px apart
    _, doc = run("kswap", _rig_file(tmp_path / "kswap.yml", replace(rig, K1=rig.K2, K2=rig.K1)))
    assert doc["row_check"]["median_offset_px"] == pytest.approx(5.2, abs=0.3)  # measured 5.24
    assert doc["warnings"] == [
        f"the views' rows do not line up: median vertical offset {doc['row_check']['median_offset_px']:.1f} px over "
        f"{doc['row_check']['matches']} matches in frame 0: is the rig that of these cameras (K1 and K2 swapped, R "
        "transposed, R and T the other way round?), LEFT and RIGHT in that order?"]
    # LEFT and RIGHT swapped: each view rectified as the other camera's, rows 7 px apart
    output, doc = run("swapped", tmp_path / "raw.yml", "right", "left")
    assert doc["row_check"]["median_offset_px"] == pytest.approx(6.8, abs=0.3)  # measured 6.78
    assert doc["warnings"][0].startswith("the views' rows do not line up: median vertical offset 6.8 px")
    assert f"warning: {doc['warnings'][0]}" in output
    # R transposed: the 2 deg yaw turned the other way, so every disparity is about 20 px too small
    _, doc = run("rt", _rig_file(tmp_path / "rt.yml", replace(rig, R=rig.R.T)))
    assert doc["row_check"]["negative_share"] > 0.95  # measured 0.998, rows 0.74 px apart
    assert doc["warnings"][0].startswith("the views look swapped: 100 % of ")


def test_a_rig_file_s_own_notes_reach_the_run(tmp_path: Path) -> None:
    """What the rig's file says of how it is read (four coefficients and no distortion_model: read as
    pinhole k1 k2 p1 p2) is warned about by the run that rectifies with it (the notes of rig files
    were dropped; only those of rectified calibrations were passed on)."""
    rig, _ = _raw_sequence(tmp_path)
    four = StereoRig(rig.K1, rig.D1[:4], rig.K2, rig.D2[:4], rig.R, rig.T, rig.image_size)
    _rig_file(tmp_path / "four.yml", four)
    result = _run(tmp_path, tmp_path / "out", "--calib", tmp_path / "four.yml")
    assert result.exit_code == 0, result.output
    warnings = json.loads((tmp_path / "out" / "run.json").read_text())["warnings"]
    assert any(w.startswith(f"{tmp_path / 'four.yml'}") and "fisheye" in w for w in warnings), warnings


def test_a_rig_file_given_by_a_relative_path_has_one_name_in_the_run_s_warnings(tmp_path: Path, monkeypatch) -> None:
    """``--calib four.yml`` (relative): the file's own notes named it as typed, while the rig's faults,
    size and coverage notes name it by its resolved path; all name it by the resolved path now."""
    rig, _ = _raw_sequence(tmp_path)
    four = StereoRig(rig.K1, rig.D1[:4], rig.K2, rig.D2[:4], rig.R, rig.T, rig.image_size)
    _rig_file(tmp_path / "four.yml", four)
    monkeypatch.chdir(tmp_path)
    result = _run(tmp_path, tmp_path / "out", "--calib", "four.yml")
    assert result.exit_code == 0, result.output
    warnings = json.loads((tmp_path / "out" / "run.json").read_text())["warnings"]
    about = [w for w in warnings if "four.yml" in w]
    assert any("fisheye" in w for w in about), warnings
    assert all(w.startswith(f"{tmp_path / 'four.yml'}") for w in about), about
