"""``tcstereo eval`` end to end with CliRunner on the tiny sequence of test_evaluation."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from tcstereo_cli.cli.main import cli
from tcstereo_cli.io.poses import read_poses
from test_evaluation import H, W, count_calibration_reads, make_sequence, write_opencv_calibration


def run(*args: object) -> object:
    return CliRunner().invoke(cli, ["eval", *map(str, args)])


def test_eval_writes_report_with_expected_values(tmp_path: Path) -> None:
    seq, pred = make_sequence(tmp_path)
    out = tmp_path / "report"
    res = run(pred, "--gt", seq, "-o", out)
    assert res.exit_code == 0, res.output
    assert "Accuracy" in res.output and "Temporal consistency" in res.output
    assert "report written to" in res.output
    data = json.loads((out / "metrics.json").read_text())
    acc = data["summary"]["accuracy"]["all"]
    assert acc["epe"] == pytest.approx((0.5 + 0.0625) / 3, abs=1e-5)
    assert acc["bad3"] == pytest.approx(100 * 24 / (3 * H * W))
    assert acc["n_valid"] == 3 * H * W
    assert data["pairs"][0]["all"]["abs_dd"] == pytest.approx(0.5, abs=1e-4)
    assert (out / "report.md").is_file() and (out / "per_frame_epe.png").is_file()
    # a report among the predictions or the ground truth would be read as one of them next time
    for folder in (pred, seq / "disp", seq / "occ"):
        res = run(pred, "--gt", seq, "-o", folder)
        if folder.name == "occ":  # numbered PNGs: refused as such before anything is computed
            assert res.exit_code == 1 and res.output.startswith(f"Error: {folder} holds images numbered as frames "
                                                                "(000000.png, 000001.png, ...)"), res.output
        else:
            assert res.exit_code == 2 and "is one of the inputs; write the result elsewhere" in res.output, folder
        assert not (folder / "metrics.json").exists()


def test_eval_json_output_and_max_disp(tmp_path: Path) -> None:
    seq, pred = make_sequence(tmp_path)
    res = run(pred, "--gt", seq / "disp", "--max-disp", 10.3, "--json")
    assert res.exit_code == 0, res.output
    data = json.loads(res.output)
    assert data["summary"]["accuracy"]["all"]["epe"] == pytest.approx(0.5, abs=1e-5)
    assert data["summary"]["accuracy"]["all"]["n_valid"] == H * W


def test_eval_self_consistency_without_gt(tmp_path: Path) -> None:
    seq, pred = make_sequence(tmp_path)
    res = run(pred, "--poses", seq / "poses_tum.txt", "--calib", seq / "calib.json", "--json")
    assert res.exit_code == 0, res.output
    data = json.loads(res.output)
    assert data["summary"]["accuracy"] is None
    assert data["self_consistency_pairs"][0]["abs_dd"] == pytest.approx(0.5, abs=1e-4)
    flags = ["--fx", 100, "--fy", 100, "--cx", 23.5, "--cy", 15.5, "--baseline", 0.5]
    res = run(pred, "--poses", seq / "poses_tum.txt", *flags)
    assert res.exit_code == 0 and "Self-consistency" in res.output
    res = run(pred, "--poses", seq / "poses_tum.txt", "--fx", 100)
    assert res.exit_code == 2 and "missing --fy" in res.output


def test_eval_missing_frame_is_one_line_error(tmp_path: Path) -> None:
    seq, pred = make_sequence(tmp_path)
    (pred / "000002.npy").unlink()
    res = run(pred, "--gt", seq)
    assert res.exit_code == 1
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: frame 2: no prediction in")
    assert "Traceback" not in res.output


def test_eval_bad_inputs_exit_codes(tmp_path: Path) -> None:
    seq, pred = make_sequence(tmp_path)
    res = run(pred)  # nothing to compare with
    assert res.exit_code == 2 and "nothing to evaluate" in res.output
    res = run(pred, "--gt", seq, "--max-disp", -1)
    assert res.exit_code == 2
    np.save(pred / "000001.npy", np.ones((H + 1, W), np.float32))
    res = run(pred, "--gt", seq)
    assert res.exit_code == 1 and "000001.npy, ground truth " in res.output
    assert "the prediction is 48x33, the ground truth 48x32" in res.output
    bad = tmp_path / "bad_poses.txt"
    bad.write_text("0 0 0 0 0 0 0 1\n1 0 0 oops 0 0 0 1\n")
    res = run(tmp_path / "pred", "--gt", seq / "disp", "--poses", bad, "--calib", seq / "calib.json")
    assert res.exit_code == 1 and "line 2" in res.output


def test_eval_of_a_strided_run_takes_the_poses_its_run_took(stereo_sequence, tmp_path: Path) -> None:
    """A --stride 2 run with --poses auto writes one pose per processed frame (frames 0 and 2)
    (image folders have no times to match by): run --poses takes that file back, and so must
    eval (it refused it). The pair 0 -> 2 then gets the motion the run estimated."""
    seq = stereo_sequence
    out = tmp_path / "run"
    res = CliRunner().invoke(cli, ["run", str(seq.left), str(seq.right), "-o", str(out), "--calib", str(seq.calib),
                                   "--method", "sgbm", "--max-disp", "16", "--stride", "2", "--poses", "auto",
                                   "--no-video", "-q"])
    assert res.exit_code == 0, res.output
    assert len([ln for ln in (out / "poses_tum.txt").read_text().splitlines() if not ln.startswith("#")]) == 2
    res = run(out, "--poses", out / "poses_tum.txt", "--json")
    assert res.exit_code == 0, res.output
    pairs = json.loads(res.output)["self_consistency_pairs"]
    assert [(p["frame"], p["next"]) for p in pairs] == [(0, 2)]
    assert pairs[0]["abs_dd"] < 0.01 and pairs[0]["n_valid"] > 1000  # the estimated motion lines the frames up


def test_eval_trajectory_metrics(tmp_path: Path) -> None:
    seq, pred = make_sequence(tmp_path)
    res = run(pred, "--gt", seq, "--est-poses", seq / "poses_tum.txt", "--ref-poses", seq / "poses_tum.txt", "--json")
    assert res.exit_code == 0, res.output
    tr = json.loads(res.output)["trajectory"]
    assert tr["rpe"]["trans_pct"] == pytest.approx(0.0, abs=1e-9)
    assert tr["ate_se3"]["rmse"] == pytest.approx(0.0, abs=1e-9)
    res = run(pred, "--gt", seq, "--ref-poses", seq / "poses_tum.txt")  # a plain folder has no estimate
    assert res.exit_code == 1 and "--est-poses" in res.output


def test_eval_of_a_run_wants_one_pose_per_input_frame_and_one_calibration(stereo_sequence, tmp_path: Path) -> None:
    seq = stereo_sequence
    out = tmp_path / "run"
    res = CliRunner().invoke(cli, ["run", str(seq.left), str(seq.right), "-o", str(out), "--calib", str(seq.calib),
                                   "--method", "sgbm", "--max-disp", "16", "--end", "3", "--no-video", "-q"])
    assert res.exit_code == 0, res.output
    lines = seq.poses_tum.read_text().splitlines()
    extra = tmp_path / "five.txt"  # one pose too many, in front: by index every pose would be the wrong one
    extra.write_text("\n".join(["-0.1 0 0 0 0 0 0 1", *lines]) + "\n")
    res = run(out, "--poses", extra, "--calib", seq.calib)
    assert res.exit_code == 1 and "five.txt: 5 poses for 4 frames of the run in" in res.output, res.output
    assert "(need one pose per frame: 4, or 3 for the frames processed, or 3 up to the last)" in res.output
    res = run(out, "--poses", seq.poses_tum, "--calib", seq.calib)  # --end 3: poses of all 4 input frames are right
    assert res.exit_code == 0, res.output
    res = run(out, "--poses", seq.poses_tum, "--calib", seq.calib, "--baseline", "0.4")
    assert res.exit_code == 2 and "give either --calib or --fx --fy --cx --cy --baseline, not both" in res.output
    # without --calib the run's own calibration is used, and gives the same figures
    given = json.loads(run(out, "--poses", seq.poses_tum, "--calib", seq.calib, "--json").output)
    recorded = json.loads(run(out, "--poses", seq.poses_tum, "--json").output)
    assert recorded["inputs"]["calib"] == str(out / "run.json")
    assert recorded["summary"]["self_consistency"] == given["summary"]["self_consistency"]


def test_eval_of_a_run_of_timed_frames_takes_the_poses_by_time_as_the_run_did(stereo_sequence, tmp_path: Path) -> None:
    """Videos of 3 and 4 frames (10 fps, times 0.0-0.3 s) run with --end 3: the run took the 4
    poses by time. eval does the same, so a pose file with one more pose in front (t = -0.1 s,
    which by index would shift every pose) scores exactly as the sequence's own file."""
    import cv2

    from tcstereo_cli.io.video import VideoWriter

    seq = stereo_sequence
    for view, n in (("left", 3), ("right", 4)):
        with VideoWriter(tmp_path / f"{view}.mp4", fps=10, quality=10) as vw:
            for f in sorted(getattr(seq, view).glob("*.png"))[:n]:
                vw.write(cv2.cvtColor(cv2.imread(str(f)), cv2.COLOR_BGR2RGB))
    out = tmp_path / "run"
    res = CliRunner().invoke(cli, ["run", str(tmp_path / "left.mp4"), str(tmp_path / "right.mp4"), "-o", str(out),
                                   "--calib", str(seq.calib), "--poses", str(seq.poses_tum), "--method", "sgbm",
                                   "--max-disp", "16", "--end", "3", "--no-video", "-q"])
    assert res.exit_code == 0, res.output
    assert [r["t"] for r in json.loads((out / "run.json").read_text())["per_frame"]] == [0.0, 0.1, 0.2]
    extra = tmp_path / "five.txt"
    extra.write_text("\n".join(["-0.1 0 0 0 0 0 0 1", *seq.poses_tum.read_text().splitlines()]) + "\n")
    scores = []
    for poses in (seq.poses_tum, extra):
        res = run(out, "--poses", poses, "--json")
        assert res.exit_code == 0, res.output
        scores.append(json.loads(res.output)["summary"]["self_consistency"])
    assert scores[0] == scores[1] and scores[0]["n_frames"] == 2 and scores[0]["n_valid"] > 0
    # one pose per frame, but its times 0.2 s after the frames': the run would match them by time and
    # find frame 0 without a pose; eval took pose i for frame i, silently
    shifted = tmp_path / "shifted.txt"
    rows = [line.split() for line in seq.poses_tum.read_text().splitlines() if line.strip() and line[0] != "#"][:3]
    shifted.write_text("".join(f"{float(r[0]) + 0.2:.6f} {' '.join(r[1:])}\n" for r in rows))
    res = run(out, "--poses", shifted)
    assert res.exit_code == 1 and "no pose within" in res.output, res.output


def test_eval_of_a_run_s_disp_folder_scores_it_as_the_run(stereo_sequence, tmp_path: Path) -> None:
    """The right camera lost frame 2, so the run's outputs 0, 1, 2 are input frames 0, 1, 3: its
    disp/ was scored by file number, output 2 against the ground truth of frame 2."""
    from tcstereo_cli.io.disparity import write_disparity

    seq = stereo_sequence
    right = tmp_path / "right"
    shutil.copytree(seq.right, right)
    (right / "000002.png").unlink()
    for k in range(seq.n_frames):  # each frame's own ground truth
        write_disparity(tmp_path / "gt" / f"{k:06d}", np.full((seq.height, seq.width), seq.disparity + k, np.float32),
                        ["npy"])
    out = tmp_path / "run"
    res = CliRunner().invoke(cli, ["run", str(seq.left), str(right), "-o", str(out), "--calib", str(seq.calib),
                                   "--method", "sgbm", "--max-disp", "16", "--no-video", "-q"])
    assert res.exit_code == 0, res.output
    scored = []
    for pred in (out, out / "disp"):
        res = run(pred, "--gt", tmp_path / "gt", "--json")
        assert res.exit_code == 0, res.output
        scored.append(json.loads(res.output))
    assert [Path(r["gt"]).name for r in scored[1]["frames"]] == ["000000.npy", "000001.npy", "000003.npy"]
    assert scored[1]["frames"] == scored[0]["frames"] and scored[1]["summary"] == scored[0]["summary"]


def test_eval_trajectory_error_names_the_short_file(tmp_path: Path) -> None:
    seq, pred = make_sequence(tmp_path)
    one = tmp_path / "one.txt"
    one.write_text("\n".join(seq.joinpath("poses_tum.txt").read_text().splitlines()[:2]) + "\n")  # header, 1 pose
    res = run(pred, "--gt", seq, "--est-poses", seq / "poses_tum.txt", "--ref-poses", one)
    assert res.exit_code == 1 and "trajectory: " in res.output and "one.txt has 1 pose; need at least 2" in res.output


def _timed_folders(seq, root: Path) -> tuple[Path, Path]:
    """The sequence's frames in folders named by their times, 10 frames a second (so the run
    records each frame's time): left/ and right/ under ``root``."""
    t0 = 1_403_636_579_000_000_000
    for view, src in (("left", seq.left), ("right", seq.right)):
        (root / view).mkdir(parents=True)
        for k, f in enumerate(sorted(src.iterdir())):
            (root / view / f"{t0 + 100_000_000 * k}.png").write_bytes(f.read_bytes())
    return root / "left", root / "right"


def _poses_30hz(seq, path: Path, skip: tuple[float, float] | None = None) -> Path:
    """The sequence's motion (along x, per frame) sampled at 30 Hz for a second from the frames'
    first time, leaving out the poses with times in ``skip`` (seconds after the first frame)."""
    step = read_poses(seq.poses_tum).T_world_cam[1, 0, 3]
    lines = []
    for j in range(30):
        t = j / 30.0
        if skip is None or not skip[0] <= t <= skip[1]:
            lines.append(f"{1403636579.0 + t:.6f} {10 * step * t:.9f} 0 0 0 0 0 1")
    path.write_text("\n".join(lines) + "\n")
    return path


def test_an_unfinished_run_s_time_matched_poses_are_those_of_its_finished_frames(stereo_sequence, tmp_path: Path) -> None:
    """Matching poses by time over every frame the run was to do failed for an interrupted run:
    the frames it never did recorded no time."""
    seq = stereo_sequence
    left, right = _timed_folders(seq, tmp_path / "timed")
    poses = _poses_30hz(seq, tmp_path / "poses.txt")
    out = tmp_path / "run"
    res = CliRunner().invoke(cli, ["run", str(left), str(right), "-o", str(out), "--calib", str(seq.calib), "--poses",
                                   str(poses), "--method", "sgbm", "--max-disp", "16", "--no-video", "-q"])
    assert res.exit_code == 0, res.output
    doc = json.loads((out / "run.json").read_text())
    doc.update(complete=False, error="interrupted", frames_done=[0, 1], per_frame=doc["per_frame"][:2])
    (out / "run.json").write_text(json.dumps(doc))
    res = run(out, "--poses", poses, "--json")
    assert res.exit_code == 0, res.output
    assert [(p["frame"], p["next"]) for p in json.loads(res.output)["self_consistency_pairs"]] == [(0, 1)]


def test_a_strided_run_takes_poses_no_further_than_one_input_frame_away(stereo_sequence, tmp_path: Path) -> None:
    """--stride 2 of 10 fps frames: the poses near frame 2 (0.2 s) are missing from 0.1 to 0.3 s.
    The nearest is 0.133 s away, more than one frame interval (0.1 s); the tolerance had become
    the processed frames' interval, 0.2 s, and the far pose was taken silently."""
    seq = stereo_sequence
    left, right = _timed_folders(seq, tmp_path / "timed")
    poses = _poses_30hz(seq, tmp_path / "gap.txt", skip=(0.09, 0.34))
    res = CliRunner().invoke(cli, ["run", str(left), str(right), "-o", str(tmp_path / "run"), "--calib", str(seq.calib),
                                   "--poses", str(poses), "--stride", "2", "--method", "sgbm", "--max-disp", "16",
                                   "--no-video", "-q"])
    assert res.exit_code == 1, res.output
    assert "1 of 2 frames have no pose within 0.1 s (the first: frame 2, " in res.output, res.output


def test_eval_takes_the_kitti_camera_pair_the_run_took(stereo_sequence, tmp_path: Path) -> None:
    """A run over image_2/ with a KITTI calib.txt used P2/P3 (baseline 0.4 m here); eval of that
    run with the same file used P0/P1 (0.2 m)."""
    seq = stereo_sequence
    kitti = tmp_path / "sequences" / "00"
    shutil.copytree(seq.left, kitti / "image_2")  # eval reads the run's recorded (resolved) input path
    shutil.copytree(seq.right, kitti / "image_3")
    rows = [f"50 0 {seq.cx} {t} 0 50 {seq.cy} 0 0 0 1 0" for t in (0, -10, 0, -20)]
    (kitti / "calib.txt").write_text("".join(f"P{i}: {r}\n" for i, r in enumerate(rows)))
    out = tmp_path / "run"
    res = CliRunner().invoke(cli, ["run", str(kitti / "image_2"), str(kitti / "image_3"), "-o", str(out), "--calib",
                                   str(kitti / "calib.txt"), "--method", "sgbm", "--max-disp", "16", "--no-video", "-q"])
    assert res.exit_code == 0, res.output
    res = run(out, "--poses", seq.poses_tum, "--calib", kitti / "calib.txt", "--json")
    assert res.exit_code == 0, res.output
    assert json.loads(res.output)["inputs"]["calibration"]["baseline_m"] == pytest.approx(0.4)


def test_counts_of_one_are_singular(tmp_path: Path) -> None:
    """eval said '1 frames evaluated', '1 prediction(s) without ground truth' and '1 poses, but'."""
    seq, pred = make_sequence(tmp_path)
    gt = tmp_path / "gt"
    gt.mkdir()
    shutil.copy(seq / "disp" / "000000.npy", gt / "000000.npy")
    (pred / "000002.npy").unlink()
    res = run(pred, "--gt", gt)
    assert res.exit_code == 0, res.output
    text = " ".join(res.output.split())  # rich wraps long lines
    assert f"1 frame evaluated in {pred}" in text
    assert f"note: 1 prediction without ground truth ignored, the first: frame 1 (prediction {pred / '000001.npy'})" in text
    one = tmp_path / "one.txt"
    one.write_text("0 0 0 0 0 0 0 1\n")
    seq, pred = make_sequence(tmp_path / "b")
    res = run(pred, "--gt", seq, "--poses", one, "--calib", seq / "calib.json")
    assert res.exit_code == 1 and res.output.startswith(f"Error: {one}: 1 pose for 3 frames, and {pred} has no frame times")


def test_eval_of_a_run_without_estimated_poses_names_the_missing_file(tmp_path: Path) -> None:
    """`eval RUN --ref-poses FILE` on a run without --poses auto said only that both trajectories are
    needed; it names the file the run lacks."""
    seq, pred = make_sequence(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    pred.rename(out / "disp")
    (out / "run.json").write_text(json.dumps({"tool": "tcstereo", "settings": {"frames": {"start": 0, "end": 3, "stride": 1},
                                                            "inputs": {"left": {"frames": 3}}}}))
    res = run(out, "--ref-poses", seq / "poses_tum.txt")
    assert res.exit_code == 1
    assert f"{out} has no poses_tum.txt (written by tcstereo run --poses auto); give them with --est-poses" in res.output


def test_eval_poses_help_says_units_camera_and_kitti_camera_0() -> None:
    """eval's --poses help says what the poses are and what eval assumes of KITTI ground truth."""
    text = " ".join(run("--help").output.split())  # rich / click wrap long lines
    assert "Camera-to-world poses (T_world_cam) of the left camera, translations in metres" in text
    assert "for a plain folder of predictions, a file of another length is refused" in text
    assert "KITTI odometry ground truth (poses/NN.txt) is camera 0's (grey, image_0/), about 6 cm from colour " \
           "camera 2 (image_2/)" in text


@pytest.mark.parametrize("kind", ["json", "opencv"])
def test_eval_opens_and_parses_its_calibration_file_once(tmp_path: Path, monkeypatch, kind: str) -> None:
    """The --calib file was opened four times (the calibration, its doffs, its rig notes, the size it
    states) and an OpenCV one parsed three times; now once, and what it says still counts: the OpenCV
    file made for frames twice the size is scaled to the predictions'."""
    seq, pred = make_sequence(tmp_path)
    calib = seq / "calib.json"
    if kind == "opencv":
        calib = write_opencv_calibration(tmp_path / "stereo.yml", 200.0, 47.5, 31.5, 0.5, (2 * W, 2 * H))
    opens, parses = count_calibration_reads(monkeypatch, calib)
    res = run(pred, "--poses", seq / "poses_tum.txt", "--calib", calib, "--json")
    assert res.exit_code == 0, res.output
    assert (len(opens), len(parses)) == ((1, 1) if kind == "opencv" else (1, 0))
    data = json.loads(res.output)
    fitted = data["inputs"]["calibration"]
    assert (fitted["fx"], fitted["cx"], fitted["cy"]) == (100.0, 23.5, 15.5)
    assert data["self_consistency_pairs"][0]["abs_dd"] == pytest.approx(0.5, abs=1e-4)
    if kind == "opencv":
        assert any(f"the calibration is for {2 * W}x{2 * H} frames; it is scaled" in n for n in data["notes"])


def test_eval_refuses_an_unrectified_rig_in_read_calibration_s_words(tmp_path: Path) -> None:
    """Read once with its facts, an unrectified rig is still refused as before, in one line."""
    import cv2

    seq, pred = make_sequence(tmp_path)
    raw = tmp_path / "raw.yml"
    storage = cv2.FileStorage(str(raw), cv2.FILE_STORAGE_WRITE)
    K = np.array([[100.0, 0, 23.5], [0, 100.0, 15.5], [0, 0, 1]])
    for name, value in (("K1", K), ("D1", np.zeros((1, 5))), ("K2", K), ("D2", np.zeros((1, 5))),
                        ("R", np.eye(3)), ("T", np.array([[-0.5], [0.0], [0.0]]))):
        storage.write(name, value)
    storage.release()
    res = run(pred, "--poses", seq / "poses_tum.txt", "--calib", raw)
    assert res.exit_code != 0
    assert "raw.yml: an unrectified calibration (K1 D1 K2 D2 R T); tcstereo run rectifies" in res.output
