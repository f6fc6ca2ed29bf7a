"""evaluate() / write_report() on a tiny constructed sequence with known errors.

The sequence: a fronto-parallel plane 5 m ahead, the camera moving 0.2 m forward
per frame (fx = 100, baseline 0.5 m, so d = 50 / depth): ground truth
d_k = 50 / (5 - 0.2 k). Predictions:

* frame 0: gt + 0.5 everywhere            -> EPE 0.5, nothing above 1 px
* frame 1: gt                               -> EPE 0
* frame 2: gt, plus 4 px on a 4x6 block     -> EPE 96/1536 = 0.0625, >3px = D1 = 24/1536
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from tcstereo_cli.errors import InputError, OutputError
from tcstereo_cli.eval_report import write_report
from tcstereo_cli.evaluation import evaluate
from tcstereo_cli.geometry.camera import StereoCalibration
from tcstereo_cli.io.poses import Trajectory, write_tum
from tcstereo_cli.metrics import temporal_metrics

H, W = 32, 48
CALIB = StereoCalibration(fx=100.0, fy=100.0, cx=23.5, cy=15.5, baseline_m=0.5)
Z0, STEP = 5.0, 0.2
N = 3
BLOCK = (slice(10, 14), slice(20, 26))  # 24 pixels of frame 2


def gt_disp(k: int) -> np.ndarray:
    return np.full((H, W), 50.0 / (Z0 - STEP * k), dtype=np.float32)


def poses(n: int = N, scale: float = 1.0) -> np.ndarray:
    T = np.stack([np.eye(4)] * n)
    T[:, 2, 3] = scale * STEP * np.arange(n)
    return T


def predictions() -> list[np.ndarray]:
    p = [gt_disp(0) + 0.5, gt_disp(1), gt_disp(2)]
    p[2][BLOCK] += 4.0
    return p


def make_sequence(root: Path, with_flow: bool = False) -> tuple[Path, Path]:
    """Write SEQ (ground truth, synth layout) and PRED (npy predictions) under ``root``."""
    seq, pred = root / "seq", root / "pred"
    for d in ("disp", "occ"):
        (seq / d).mkdir(parents=True)
    pred.mkdir()
    occ = np.zeros((H, W), np.uint8)
    occ[:, :12] = 255
    for k, p in enumerate(predictions()):
        np.save(seq / "disp" / f"{k:06d}.npy", gt_disp(k))
        cv2.imwrite(str(seq / "occ" / f"{k:06d}.png"), occ)
        np.save(pred / f"{k:06d}.npy", p)
    (seq / "calib.json").write_text(json.dumps({"fx": 100.0, "fy": 100.0, "cx": 23.5, "cy": 15.5, "baseline": 0.5}))
    write_tum(seq / "poses_tum.txt", Trajectory(poses(), np.arange(N, dtype=np.float64)))
    if with_flow:
        (seq / "flow").mkdir()
        (seq / "flow_valid").mkdir()
        y, x = np.mgrid[0:H, 0:W].astype(np.float64)
        for k in range(N - 1):
            s = (Z0 - STEP * k) / (Z0 - STEP * (k + 1)) - 1.0  # radial zoom about the principal point
            flow = np.stack([(x - 23.5) * s, (y - 15.5) * s], axis=-1).astype(np.float32)
            np.save(seq / "flow" / f"{k:06d}.npy", flow)
            cv2.imwrite(str(seq / "flow_valid" / f"{k:06d}.png"), np.full((H, W), 255, np.uint8))
    return seq, pred


def test_accuracy_per_frame_and_pooled(tmp_path: Path) -> None:
    seq, pred = make_sequence(tmp_path)
    r = evaluate(pred, seq)
    assert [f["frame"] for f in r.frames] == [0, 1, 2]
    assert r.frames[0]["all"]["epe"] == pytest.approx(0.5, abs=1e-5)
    assert r.frames[1]["all"]["epe"] == pytest.approx(0.0, abs=1e-5)
    assert r.frames[2]["all"]["epe"] == pytest.approx(96 / 1536, abs=1e-5)
    assert r.frames[2]["all"]["bad3"] == pytest.approx(100 * 24 / 1536)
    acc = r.summary["accuracy"]
    assert set(acc) == {"all", "noc", "occ"}  # occ/ picked up from the sequence root
    assert acc["all"]["epe"] == pytest.approx((0.5 + 0 + 0.0625) / 3, abs=1e-5)  # mean of frame means
    assert acc["all"]["bad3"] == pytest.approx(100 * 24 / (3 * 1536))  # pixel-weighted
    assert acc["all"]["d1"] == pytest.approx(acc["all"]["bad3"])
    assert acc["occ"]["n_valid"] == 3 * 12 * H
    assert r.frames[0]["occ"]["epe"] == pytest.approx(0.5, abs=1e-5)
    assert r.frames[2]["occ"]["bad3"] == 0.0  # the block is in the non-occluded part
    assert sum(r.histogram["counts"]) + r.histogram["overflow"] == 3 * H * W


def test_temporal_pairs_with_poses_from_the_sequence(tmp_path: Path) -> None:
    seq, pred = make_sequence(tmp_path)
    r = evaluate(pred, seq)
    assert [(p["frame"], p["next"], p["alignment"]) for p in r.pairs] == [(0, 1, "projection"), (1, 2, "projection")]
    # pair (0, 1): frame 1 is perfect, so d~ = g0 and |Δd| = 0.5 exactly, Δe = -0.5 -> ReLU 0
    p01 = r.pairs[0]["all"]
    assert p01["abs_dd"] == pytest.approx(0.5, abs=1e-4)
    assert p01["relu_de"] == pytest.approx(0.0, abs=1e-4)
    # pair (1, 2): the same numbers as temporal_metrics on the arrays, with the poses of frames 1 and 2
    pr, T = predictions(), poses()
    direct = temporal_metrics(pr[1], pr[2], gt_disp(1), T[1], T[2], CALIB,
                              occ=np.arange(W)[None, :].repeat(H, 0) < 12)
    assert r.pairs[1]["all"]["abs_dd"] == pytest.approx(direct["all"]["abs_dd"])
    assert r.pairs[1]["all"]["relu_de"] > 0  # the block raises the error at t+1
    assert r.pairs[1]["occ"]["abs_dd"] == pytest.approx(0.0, abs=1e-4)
    n01, n12 = p01["n_valid"], r.pairs[1]["all"]["n_valid"]
    pooled = r.summary["temporal"]["all"]["abs_dd"]
    assert pooled == pytest.approx((0.5 * n01 + r.pairs[1]["all"]["abs_dd"] * n12) / (n01 + n12), abs=1e-4)
    # self-consistency of pair (0, 1): aligned with the prediction itself, still 0.5
    assert r.self_pairs[0]["abs_dd"] == pytest.approx(0.5, abs=1e-4)


def test_flow_alignment_matches_projection_on_static_scene(tmp_path: Path) -> None:
    seq, pred = make_sequence(tmp_path, with_flow=True)
    r_flow = evaluate(pred, seq)
    assert [p["alignment"] for p in r_flow.pairs] == ["flow", "flow"]
    assert r_flow.inputs["flow_valid"] == seq / "flow_valid"
    seq2, pred2 = make_sequence(tmp_path / "b")
    r_proj = evaluate(pred2, seq2)
    for a, b in zip(r_flow.pairs, r_proj.pairs):
        assert a["all"]["n_valid"] == b["all"]["n_valid"]
        assert a["all"]["abs_dd"] == pytest.approx(b["all"]["abs_dd"], abs=1e-4)
    assert r_flow.notes == [] and r_proj.notes == []
    # a flow file missing: that pair falls back to the poses, and a note says so
    (seq / "flow" / "000001.npy").unlink()
    r_gap = evaluate(pred, seq)
    assert [p["alignment"] for p in r_gap.pairs] == ["flow", "projection"]
    assert r_gap.notes == [f"1 pair of adjacent frames without a flow file in {seq / 'flow'}, aligned by the poses "
                           f"instead; the first from frame 1 (prediction {pred / '000001.npy'}, ground truth "
                           f"{seq / 'disp' / '000001.npy'})"]
    (tmp_path / "noflow").mkdir()
    with pytest.raises(InputError, match=r"noflow: no flow files \(\.npy\)"):
        evaluate(pred, seq, flow_dir=tmp_path / "noflow")


def test_out_of_view_pixels_count_as_occluded(tmp_path: Path) -> None:
    """A sequence's oov/ (match outside the right image) joins occ/: the right view sees neither,
    and KITTI's non-occluded maps leave both out. Columns 20-25 out of view hold frame 2's block."""
    seq, pred = make_sequence(tmp_path)
    (seq / "oov").mkdir()
    oov = np.zeros((H, W), np.uint8)
    oov[:, 20:26] = 255
    for k in range(N):
        cv2.imwrite(str(seq / "oov" / f"{k:06d}.png"), oov)
    r = evaluate(pred, seq)
    assert r.inputs["oov"] == seq / "oov"
    acc = r.summary["accuracy"]
    assert acc["occ"]["n_valid"] == 3 * (12 + 6) * H and acc["noc"]["n_valid"] == 3 * (W - 18) * H
    assert r.frames[2]["occ"]["bad3"] == pytest.approx(100 * 24 / (18 * H))
    assert r.frames[2]["noc"]["bad3"] == 0.0
    # a mask given with --occ is taken alone
    alone = evaluate(pred, seq, occ_dir=seq / "occ")
    assert alone.inputs["oov"] is None and alone.summary["accuracy"]["occ"]["n_valid"] == 3 * 12 * H


def test_gt_as_plain_disparity_folder_and_max_disp(tmp_path: Path) -> None:
    seq, pred = make_sequence(tmp_path)
    r = evaluate(pred, seq / "disp", max_disp=10.3)  # drops frames 1 and 2 (10.42, 10.87 px)
    assert set(r.summary["accuracy"]) == {"all"}  # no occ/ without the sequence root
    assert r.summary["temporal"] is None and any("poses" in n for n in r.notes)
    assert [f["all"]["n_valid"] for f in r.frames] == [H * W, 0, 0]
    assert not any("nothing was scored" in n for n in r.notes)
    none = evaluate(pred, seq / "disp", max_disp=1.0)  # every true disparity is above 1 px
    assert "no frame has a valid ground-truth pixel (0, negative or non-finite or at least --max-disp 1 everywhere): " \
           "nothing was scored" in none.notes
    assert r.summary["accuracy"]["all"]["epe"] == pytest.approx(0.5, abs=1e-5)


def test_self_consistency_without_ground_truth(tmp_path: Path) -> None:
    seq, pred = make_sequence(tmp_path)
    r = evaluate(pred, poses=seq / "poses_tum.txt", calib=seq / "calib.json")
    assert r.frames == [] and r.pairs == []
    assert len(r.self_pairs) == 2
    assert r.self_pairs[0]["abs_dd"] == pytest.approx(0.5, abs=1e-4)
    assert r.summary["self_consistency"]["n_valid"] == sum(p["n_valid"] for p in r.self_pairs)


def test_missing_prediction_names_the_frame(tmp_path: Path) -> None:
    seq, pred = make_sequence(tmp_path)
    (pred / "000001.npy").unlink()
    with pytest.raises(InputError, match=r"frame 1: no prediction in .*pred for ground truth .*000001\.npy"):
        evaluate(pred, seq)


def test_shape_mismatch_names_both_files(tmp_path: Path) -> None:
    seq, pred = make_sequence(tmp_path)
    np.save(pred / "000002.npy", np.ones((H, W + 2), np.float32))
    with pytest.raises(InputError) as err:
        evaluate(pred, seq)
    assert str(err.value) == (f"frame 2 (prediction {pred / '000002.npy'}, ground truth {seq / 'disp' / '000002.npy'}): "
                              "the prediction is 50x32, the ground truth 48x32")


def test_bad_pose_and_calibration_inputs(tmp_path: Path) -> None:
    seq, pred = make_sequence(tmp_path)
    with pytest.raises(InputError, match="without a calibration"):
        evaluate(pred, seq / "disp", poses=seq / "poses_tum.txt")
    short = tmp_path / "short.txt"
    write_tum(short, Trajectory(poses(2), np.arange(2.0)))
    with pytest.raises(InputError, match="2 poses for 3 frames, and .* has no frame times"):
        evaluate(pred, seq, poses=short)
    with pytest.raises(InputError, match="nothing to evaluate"):
        evaluate(pred)
    with pytest.raises(InputError, match="folder not found"):
        evaluate(tmp_path / "nope", seq)


def test_trajectory_section(tmp_path: Path) -> None:
    seq, pred = make_sequence(tmp_path)
    est = tmp_path / "est.txt"
    write_tum(est, Trajectory(poses(scale=1.01), np.arange(N, dtype=np.float64)))
    r = evaluate(pred, seq, est_poses=est, ref_poses=seq / "poses_tum.txt")
    assert r.trajectory["rpe"]["trans_pct"] == pytest.approx(1.0, abs=1e-6)
    assert r.trajectory["ate_sim3"]["rmse"] == pytest.approx(0.0, abs=1e-9)
    assert r.trajectory["ate_se3"]["rmse"] > 0
    assert r.trajectory["pairs"] == N and r.trajectory["associated_by_time"] is False
    kitti = tmp_path / "est_kitti.txt"  # no timestamps: different lengths cannot be paired
    kitti.write_text("".join(" ".join(f"{v:.9f}" for v in T[:3].ravel()) + "\n" for T in poses(2)))
    with pytest.raises(InputError, match="has 2 poses, .* has 3; they must match frame by frame, or both carry timestamps"):
        evaluate(pred, seq, est_poses=kitti, ref_poses=seq / "poses_tum.txt")


def test_trajectories_of_different_rates_are_paired_by_time(tmp_path: Path) -> None:
    from tcstereo_cli.geometry.pose import make_pose

    seq, pred = make_sequence(tmp_path)
    # the reference at 30 Hz along x at 0.3 m/s; the estimate at 10 Hz, 3 ms late, 1 % too long
    t_ref = 100.0 + np.arange(12) / 30
    ref = tmp_path / "ref.txt"
    write_tum(ref, Trajectory(np.stack([make_pose(np.eye(3), [0.3 * (t - 100), 0, 0]) for t in t_ref]), t_ref))
    t_est = 100.003 + np.arange(4) / 10
    est = tmp_path / "est.txt"
    write_tum(est, Trajectory(np.stack([make_pose(np.eye(3), [1.01 * 0.3 * (t - 100.003), 0, 0]) for t in t_est]),
                              t_est))
    r = evaluate(pred, est_poses=est, ref_poses=ref)
    tr = r.trajectory
    assert tr["associated_by_time"] is True and tr["pairs"] == 4
    # paired with reference poses 0, 3, 6, 9: three steps of 0.03 m, estimated 1 % longer
    assert tr["rpe"]["distance_m"] == pytest.approx(0.09, abs=1e-9)
    assert tr["rpe"]["trans_pct"] == pytest.approx(1.0, abs=1e-6)
    for a, b in ((est, ref), (ref, est)):  # either one may be the longer
        assert evaluate(pred, est_poses=a, ref_poses=b).trajectory["pairs"] == 4
    late = tmp_path / "late.txt"  # no reference pose near the estimate's times
    write_tum(late, Trajectory(np.stack([make_pose(np.eye(3), [0.1 * k, 0, 0]) for k in range(4)]), t_est + 50))
    with pytest.raises(InputError, match=r"ref\.txt: 4 of 4 frames have no pose within"):
        evaluate(pred, est_poses=late, ref_poses=ref)


def test_run_output_folder_layout(tmp_path: Path) -> None:
    # a `tcstereo run` folder: predictions in OUT/disp, estimated trajectory in OUT/poses_tum.txt
    seq, pred = make_sequence(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    pred.rename(out / "disp")
    write_tum(out / "poses_tum.txt", Trajectory(poses(scale=1.02), np.arange(N, dtype=np.float64)))
    r = evaluate(out, seq, ref_poses=seq / "poses_tum.txt")
    assert r.inputs["pred"] == out / "disp"
    assert r.trajectory["est"] == str(out / "poses_tum.txt")
    assert r.trajectory["rpe"]["trans_pct"] == pytest.approx(2.0, abs=1e-6)
    assert r.frames[0]["all"]["epe"] == pytest.approx(0.5, abs=1e-5)


def test_write_report_files(tmp_path: Path) -> None:
    seq, pred = make_sequence(tmp_path)
    r = evaluate(pred, seq, max_disp=10.5)  # frame 2 has no valid pixel: NaN must become null
    out = tmp_path / "report"
    written = write_report(r, out)
    names = sorted(p.name for p in written)
    assert names == ["error_hist.png", "metrics.json", "per_frame_epe.png", "per_frame_temporal.png", "report.md"]
    data = json.loads((out / "metrics.json").read_text())
    assert data["summary"]["accuracy"]["all"]["epe"] == pytest.approx(0.25, abs=1e-5)
    assert data["frames"][2]["all"]["epe"] is None
    for png in ("error_hist.png", "per_frame_epe.png", "per_frame_temporal.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (out / "report.md").read_text()
    assert "| all | 0.250 |" in md and "Temporal consistency" in md
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary files left
    (tmp_path / "a-file").write_text("x")
    with pytest.raises(OutputError, match="a-file: output path exists and is not a folder"):
        write_report(r, tmp_path / "a-file")
    # a second evaluation into the folder, without ground truth: the accuracy plots go
    again = write_report(evaluate(pred, poses=seq / "poses_tum.txt", calib=seq / "calib.json"), out)
    assert sorted(p.name for p in again) == ["metrics.json", "per_frame_temporal.png", "report.md"]
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "per_frame_temporal.png", "report.md"]
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "run.json").write_text("{}")
    with pytest.raises(OutputError, match=r"run holds a tcstereo run, whose report.md the evaluation's would replace"):
        write_report(r, tmp_path / "run")



def test_a_report_that_cannot_be_written_whole_leaves_the_earlier_one(tmp_path: Path, monkeypatch) -> None:
    """A full disk two files into a second report: every file is still the first report's."""
    import errno
    import os

    from tcstereo_cli.io import atomic

    seq, pred = make_sequence(tmp_path)
    out = tmp_path / "report"
    write_report(evaluate(pred, seq), out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    real_fsync, calls = os.fsync, []

    def full(fd):  # two of the five files fit
        calls.append(fd)
        if len(calls) > 2:
            raise OSError(errno.ENOSPC, "No space left on device")
        real_fsync(fd)

    monkeypatch.setattr(atomic.os, "fsync", full)
    with pytest.raises(OutputError, match="No space left on device"):
        write_report(evaluate(pred, seq, max_disp=10.5), out)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_a_run_that_paired_its_views_leaving_a_frame_out_is_scored_by_its_input_frames(tmp_path: Path) -> None:
    """The right view lost input frame 1: the run's frames 0 and 1 are input frames 0 and 2
    (run.json per_frame left_input_index). Each prediction equals its input frame's truth, so
    both frames score 0 and the pair, aligned with the poses of input frames 0 and 2, |Δd| 0;
    numbered by the run's frames, frame 1 met input frame 1's truth, 0.45 px off."""
    seq, _ = make_sequence(tmp_path)
    out = tmp_path / "out"
    (out / "disp").mkdir(parents=True)
    np.save(out / "disp" / "000000.npy", gt_disp(0))
    np.save(out / "disp" / "000001.npy", gt_disp(2))
    (out / "run.json").write_text(json.dumps({"tool": "tcstereo", 
        "settings": {"frames": {"start": 0, "end": 2, "stride": 1}, "inputs": {"left": {"frames": 2}}},
        "per_frame": [{"index": 0}, {"index": 1, "left_input_index": 2}]}))
    r = evaluate(out, seq)
    assert [f["frame"] for f in r.frames] == [0, 1] and r.frames[1]["gt"].name == "000002.npy"
    assert [f["all"]["epe"] for f in r.frames] == [pytest.approx(0.0, abs=1e-6)] * 2
    (pair,) = r.pairs
    assert pair["alignment"] == "projection" and pair["all"]["abs_dd"] == pytest.approx(0.0, abs=1e-4)
    assert any("scored against the ground truth of its left input frame" in n for n in r.notes)
    assert gt_disp(2)[0, 0] - gt_disp(1)[0, 0] == pytest.approx(0.453, abs=1e-3)


def test_a_run_of_part_of_the_sequence_is_scored_on_its_own_frames(tmp_path: Path) -> None:
    # `tcstereo run --start 1 --end 3`: frames 1 and 2 of the 3, one estimated pose each
    seq, pred = make_sequence(tmp_path)
    out = tmp_path / "out"
    (out / "disp").mkdir(parents=True)
    for k in (1, 2):
        (out / "disp" / f"{k:06d}.npy").write_bytes((pred / f"{k:06d}.npy").read_bytes())
    (out / "run.json").write_text(json.dumps({"tool": "tcstereo", "settings": {"frames": {"start": 1, "end": 3, "stride": 1},
                                                            "inputs": {"left": {"frames": N}}}}))
    est = poses(scale=1.05)[1:]  # the true frames 1 and 2, the step 5 % long
    write_tum(out / "poses_tum.txt", Trajectory(est, np.array([7.0, 8.0])))  # times of another clock
    r = evaluate(out, seq, ref_poses=seq / "poses_tum.txt")
    assert [f["frame"] for f in r.frames] == [1, 2]
    assert "1 ground-truth frame outside the run's frames ignored" in r.notes
    assert r.frames[0]["all"]["epe"] == pytest.approx(0.0, abs=1e-6)  # frame 1 is predicted exactly
    tr = r.trajectory  # the reference cut to frames 1 and 2 by index, not paired by time
    assert tr["pairs"] == 2 and tr["associated_by_time"] is False
    assert tr["rpe"]["trans_pct"] == pytest.approx(5.0, abs=1e-6)
    # the same file named with --est-poses (or another copy of it): cut the same way
    (out / "copy.txt").write_bytes((out / "poses_tum.txt").read_bytes())
    given = evaluate(out, seq, est_poses=out / "copy.txt", ref_poses=seq / "poses_tum.txt").trajectory
    assert given["pairs"] == 2 and given["rpe"]["trans_pct"] == pytest.approx(5.0, abs=1e-6)
    # a plain folder of predictions still has to answer for every ground-truth frame
    (pred / "000000.npy").unlink()
    with pytest.raises(InputError, match=r"frame 0: no prediction in .*pred for ground truth"):
        evaluate(pred, seq)


def test_euroc_ground_truth_is_a_reference_of_cam0(tmp_path: Path) -> None:
    """A body turning 0.5 rad/s while it moves, its ground truth at 200 Hz; cam0 sits 0.1 m off the
    body's centre. The estimate is cam0's exact path at 20 Hz, so it scores 0 only if the reference
    is turned into cam0's poses; taken as the body's, the lever arm shows."""
    from tcstereo_cli.geometry.pose import make_pose
    from tcstereo_cli.io.poses import read_poses

    _, pred = make_sequence(tmp_path)
    gt = tmp_path / "mav0" / "state_groundtruth_estimate0" / "data.csv"
    gt.parent.mkdir(parents=True)
    (tmp_path / "mav0" / "cam0").mkdir()
    (tmp_path / "mav0" / "cam0" / "sensor.yaml").write_text(
        "T_BS:\n  data: [1, 0, 0, 0.1, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]\n"
    )
    t_ns = 1403636579763555584 + 5_000_000 * np.arange(200)
    rows = []
    for k, t in enumerate(t_ns):
        yaw = 0.5 * k / 200
        rows.append(f"{t},{0.2 * k / 200},{0.1 * k / 200},0,{np.cos(yaw / 2)},0,0,{np.sin(yaw / 2)},0,0,0")
    gt.write_text("#timestamp,p_x,p_y,p_z,q_w,q_x,q_y,q_z,v_x,v_y,v_z\n" + "\n".join(rows) + "\n")
    cam = read_poses(gt)
    est = tmp_path / "est.txt"
    write_tum(est, Trajectory(cam.T_world_cam[::10], cam.timestamps[::10]))
    r = evaluate(pred, est_poses=est, ref_poses=gt).trajectory
    assert r["associated_by_time"] is True and r["pairs"] == 20
    assert r["rpe"]["trans_pct"] < 1e-6 and r["ate_se3"]["rmse"] < 1e-9
    # the body's own poses (the same file without the camera offset) differ from cam0's path
    as_body = tmp_path / "body.txt"
    centres = [make_pose(T[:3, :3], T[:3, 3] - T[:3, :3] @ [0.1, 0, 0]) for T in cam.T_world_cam[::10]]
    write_tum(as_body, Trajectory(np.stack(centres), cam.timestamps[::10]))
    assert evaluate(pred, est_poses=as_body, ref_poses=gt).trajectory["rpe"]["trans_pct"] > 1.0


def test_temporal_metrics_refuse_a_middlebury_disparity_offset(tmp_path: Path) -> None:
    seq, pred = make_sequence(tmp_path)
    calib = tmp_path / "calib.txt"
    calib.write_text("cam0=[100 0 23.5; 0 100 15.5; 0 0 1]\ncam1=[100 0 28.5; 0 100 15.5; 0 0 1]\n"
                     "doffs=5\nbaseline=500\n")
    with pytest.raises(InputError, match=r"calib.txt: Middlebury doffs 5 px: .* evaluate without poses"):
        evaluate(pred, seq / "disp", poses=seq / "poses_tum.txt", calib=calib)
    assert evaluate(pred, seq / "disp", calib=calib).summary["accuracy"] is not None  # accuracy needs no depth


def test_format_cell_is_one_rule_for_eval_and_bench_tables() -> None:
    """bench kept its own: numpy NaN printed 'nan' there and '–' in eval's tables."""
    from tcstereo_cli.eval_report import format_cell

    assert [format_cell(v) for v in (None, np.float32("nan"), float("inf"), 5, np.int64(7), 1.23456)] == [
        "–", "–", "–", "5", "7", "1.235"]
    assert format_cell(np.float32(2.5), 1) == "2.5"


def _opencv_calibration(path: Path, scale: float, size_wh: tuple[int, int]) -> Path:
    """The sequence's calibration (fx 100, cx 23.5, cy 15.5, baseline 0.5) as an OpenCV file of
    rectified projections for frames ``scale`` times as large, stating their size."""
    f, cx, cy = 100.0 * scale, (23.5 + 0.5) * scale - 0.5, (15.5 + 0.5) * scale - 0.5
    P1 = np.array([[f, 0, cx, 0], [0, f, cy, 0], [0, 0, 1, 0]])
    P2 = P1.copy()
    P2[0, 3] = -f * 0.5
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("P1", P1)
    fs.write("P2", P2)
    fs.write("image_width", size_wh[0])
    fs.write("image_height", size_wh[1])
    fs.release()
    return path


def test_a_calibration_file_for_other_frames_is_fitted_to_the_predictions_as_run_does(tmp_path: Path) -> None:
    """eval used a file made for 4x larger frames as it was (fx 400 on 48x32 maps), and took one
    of another aspect ratio silently; run scales the first and refuses the second."""
    seq, pred = make_sequence(tmp_path)
    want = evaluate(pred, seq).summary["temporal"]["all"]["abs_dd"]  # with the sequence's calib.json
    big = _opencv_calibration(tmp_path / "big.yml", 4.0, (4 * W, 4 * H))
    r = evaluate(pred, seq, calib=big)
    assert r.inputs["calibration"] == pytest.approx({"fx": 100.0, "fy": 100.0, "cx": 23.5, "cy": 15.5, "baseline_m": 0.5})
    assert f"{big}: the calibration is for {4 * W}x{4 * H} frames; it is scaled to these {W}x{H} ones" in r.notes
    assert r.summary["temporal"]["all"]["abs_dd"] == pytest.approx(want, rel=1e-6)
    with pytest.raises(InputError, match=rf"wide\.yml: the calibration is for {4 * W}x{3 * H} frames, these are "
                                         rf"{W}x{H} \(another aspect ratio\)"):
        evaluate(pred, seq, calib=_opencv_calibration(tmp_path / "wide.yml", 4.0, (4 * W, 3 * H)))
    off = tmp_path / "off.json"
    off.write_text(json.dumps({"fx": 100.0, "fy": 100.0, "cx": 90.0, "cy": 15.5, "baseline": 0.5}))
    r = evaluate(pred, seq, calib=off)
    assert any(n.startswith(f"the principal point (90, 15.5) lies outside the {W}x{H} frames") for n in r.notes)


def test_a_calibration_file_is_fitted_whatever_its_name_and_a_run_s_record_is_not_checked(tmp_path: Path) -> None:
    """eval skipped the check of any file named run.json: the OpenCV file for 4x larger frames, saved
    under that name, was used as it was (fx 400 on 48x32 maps). A run's recorded calibration is at
    its outputs' size and was checked by the run: it is taken as recorded, unwarned."""
    seq, pred = make_sequence(tmp_path)
    named = _opencv_calibration(tmp_path / "run.json", 4.0, (4 * W, 4 * H))
    r = evaluate(pred, seq, calib=named)
    assert r.inputs["calibration"] == pytest.approx({"fx": 100.0, "fy": 100.0, "cx": 23.5, "cy": 15.5, "baseline_m": 0.5})
    assert f"{named}: the calibration is for {4 * W}x{4 * H} frames; it is scaled to these {W}x{H} ones" in r.notes

    out = tmp_path / "out"  # a run whose recorded principal point is off-centre: no warning of it
    (out / "disp").mkdir(parents=True)
    for k in range(N):
        (out / "disp" / f"{k:06d}.npy").write_bytes((pred / f"{k:06d}.npy").read_bytes())
    recorded = {"fx": 100.0, "fy": 100.0, "cx": 40.0, "cy": 15.5, "baseline_m": 0.5}
    (out / "run.json").write_text(json.dumps({"tool": "tcstereo", "settings": {"frames": {"start": 0, "end": N, "stride": 1},
                                                            "inputs": {"left": {"frames": N}}, "calibration": recorded}}))
    r = evaluate(out, seq / "disp", poses=seq / "poses_tum.txt")
    assert r.inputs["calib"] == str(out / "run.json") and r.inputs["calibration"] == recorded
    assert not any("principal point" in n for n in r.notes)


def test_a_plain_folder_refuses_poses_it_cannot_pair_by_index(tmp_path: Path) -> None:
    """No run.json, so no frame times: a 3x faster pose file (7 poses on 3 frames) was read pose i for
    frame i, silently; it is refused, saying why and what to pass instead."""
    from tcstereo_cli.geometry.pose import make_pose

    seq, pred = make_sequence(tmp_path)
    fast = tmp_path / "fast.txt"
    t = np.arange(7) / 30
    write_tum(fast, Trajectory(np.stack([make_pose(np.eye(3), [0.3 * s, 0, 0]) for s in t]), t))
    with pytest.raises(InputError, match=r"fast\.txt: 7 poses for 3 frames, and .*pred has no frame times \(no run\.json\) "
                       r"to match them by time; pass the tcstereo run folder, whose run\.json has them, or a file of "
                       r"one pose per frame"):
        evaluate(pred, poses=fast, calib=seq / "calib.json")
    # one pose per frame is still paired by index
    assert len(evaluate(pred, poses=seq / "poses_tum.txt", calib=seq / "calib.json").self_pairs) == N - 1


def _curve(t: np.ndarray) -> np.ndarray:
    """``[len(t), 4, 4]`` poses along a parabola, x = t^2 (m), so that poses paired a few steps
    apart cannot be aligned onto each other."""
    from tcstereo_cli.geometry.pose import make_pose

    return np.stack([make_pose(np.eye(3), [s * s, 0.1 * s, 0]) for s in t])


def test_trajectories_as_long_whose_times_disagree_are_paired_by_time(tmp_path: Path) -> None:
    """A reference 3 frames later than the estimate, of as many poses: it was paired by index (an
    ATE of centimetres), though both carry times; by time, 5 poses pair up exactly."""
    _, pred = make_sequence(tmp_path)
    t = np.arange(8) / 10
    est, ref = tmp_path / "est.txt", tmp_path / "ref.txt"
    write_tum(est, Trajectory(_curve(t), t))
    write_tum(ref, Trajectory(_curve(t + 0.3), t + 0.3))
    r = evaluate(pred, est_poses=est, ref_poses=ref)
    tr = r.trajectory
    assert tr["associated_by_time"] is True and tr["pairs"] == 5
    assert tr["ate_se3"]["rmse"] == pytest.approx(0.0, abs=1e-9)
    assert (f"trajectory: 5 poses of {est} paired by time with the nearest of {ref} (at most 0.1 s apart); 3 poses "
            f"of {est} outside {ref}'s times (0.300000-1.000000 s) left out") in r.notes
    # times that agree, or of other clocks (no overlap), keep the pairing by index
    same = evaluate(pred, est_poses=est, ref_poses=est)
    assert same.trajectory["associated_by_time"] is False and same.trajectory["pairs"] == 8
    assert not [n for n in same.notes if n.startswith("trajectory:")]
    write_tum(ref, Trajectory(_curve(t), t + 1000))
    other = evaluate(pred, est_poses=est, ref_poses=ref)
    assert other.trajectory["associated_by_time"] is False and other.trajectory["pairs"] == 8
    assert other.trajectory["ate_se3"]["rmse"] == pytest.approx(0.0, abs=1e-9)
    assert any("do not overlap (other clocks): their 8 poses are paired by index" in n for n in other.notes)


def test_as_many_poses_on_clocks_of_other_rates_are_paired_by_index(tmp_path: Path) -> None:
    """A run of a 25 fps video of a 10 Hz sequence: 12 poses at 0.04 s steps against the reference's
    12 at 0.1 s. Paired by time, the 12 estimates met 5 reference poses (the audit's run scored an RPE
    of 167.6 % so, 5.87 % by index); by index, pose i is frame i's. Here the estimate is the
    reference's path 1 % long: by index an RPE of exactly 1 % and no ATE after scaling."""
    _, pred = make_sequence(tmp_path)
    k = np.arange(12)
    est, ref = tmp_path / "est.txt", tmp_path / "ref.txt"
    path = _curve(0.1 * k)
    scaled = path.copy()
    scaled[:, :3, 3] *= 1.01
    write_tum(est, Trajectory(scaled, 0.04 * k))
    write_tum(ref, Trajectory(path, 0.1 * k))
    r = evaluate(pred, est_poses=est, ref_poses=ref)
    tr = r.trajectory
    assert tr["associated_by_time"] is False and tr["pairs"] == 12
    assert tr["rpe"]["trans_pct"] == pytest.approx(1.0, abs=1e-6)
    assert tr["ate_sim3"]["rmse"] == pytest.approx(0.0, abs=1e-9) and tr["ate_sim3"]["scale"] == pytest.approx(1 / 1.01)
    assert (f"trajectory: {est} and {ref} hold 12 poses each, but their clocks run at different rates (0.04 s against "
            f"0.1 s steps): paired by time, 12 poses of {est} would meet only 5 of {ref}; they are paired by index "
            "(pose i with pose i)") in r.notes
    # the other way round: the reference's 12 poses would meet 5 of the estimate's
    back = evaluate(pred, est_poses=ref, ref_poses=est)
    assert back.trajectory["associated_by_time"] is False and back.trajectory["pairs"] == 12
    assert any(f"paired by time, 12 poses of {est} would meet only 5 of {ref}; they are paired by index" in n
               for n in back.notes)


def write_opencv_calibration(path: Path, fx: float, cx: float, cy: float, baseline_m: float,
                             size_wh: tuple[int, int]) -> Path:
    """An OpenCV YAML of a rectified pair (``P1``, ``P2``) that says it is for frames of ``size_wh``."""
    P1 = np.array([[fx, 0, cx, 0], [0, fx, cy, 0], [0, 0, 1, 0]])
    P2 = P1.copy()
    P2[0, 3] = -fx * baseline_m
    storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for name, value in (("P1", P1), ("P2", P2), ("image_width", size_wh[0]), ("image_height", size_wh[1])):
        storage.write(name, value)
    storage.release()
    return path


def count_calibration_reads(monkeypatch: pytest.MonkeyPatch, path: Path) -> tuple[list[Path], list[object]]:
    """``(opens, parses)``, filled as ``path`` is opened (``Path.open``) and any file is parsed by
    ``cv2.FileStorage``."""
    opens: list[Path] = []
    parses: list[object] = []
    real_open, real_storage = Path.open, cv2.FileStorage

    def counting_open(self: Path, *args: object, **kwargs: object) -> object:
        if self.resolve() == path.resolve():
            opens.append(self)
        return real_open(self, *args, **kwargs)

    def counting_storage(*args: object) -> object:
        parses.append(args[0])
        return real_storage(*args)

    monkeypatch.setattr(Path, "open", counting_open)
    monkeypatch.setattr(cv2, "FileStorage", counting_storage)
    return opens, parses


def test_calibration_for_size_without_facts_opens_and_parses_the_file_once(tmp_path: Path, monkeypatch) -> None:
    """Without facts it read the file's stated size and its notes one by one: two opens, two parses."""
    from tcstereo_cli.calibration_fit import calibration_for_size

    path = write_opencv_calibration(tmp_path / "stereo.yml", 200.0, 47.5, 31.5, 0.5, (2 * W, 2 * H))
    calib = StereoCalibration(fx=200.0, fy=200.0, cx=47.5, cy=31.5, baseline_m=0.5)
    opens, parses = count_calibration_reads(monkeypatch, path)
    fitted, notes = calibration_for_size(calib, str(path), (H, W))
    assert (len(opens), len(parses)) == (1, 1)
    assert (fitted.fx, fitted.cx, fitted.cy) == (100.0, 23.5, 15.5)
    assert notes == [f"{path}: the calibration is for {2 * W}x{2 * H} frames; it is scaled to these {W}x{H} ones"]


def test_a_calibration_given_as_values_is_not_fitted_to_the_sequence_s_file(tmp_path: Path) -> None:
    """A StereoCalibration given beside a sequence whose calib.json says it is for frames twice the
    size is used as given: the sequence's file was taken as the calibration's file and scaled it by 0.5."""
    seq, pred = make_sequence(tmp_path)
    (seq / "calib.json").write_text(json.dumps({"fx": 200.0, "fy": 200.0, "cx": 47.5, "cy": 31.5, "baseline": 0.5,
                                                "image_width": 2 * W, "image_height": 2 * H}))
    result = evaluate(pred, seq, calib=CALIB)
    assert result.inputs["calibration"]["fx"] == pytest.approx(100.0)
    assert not any("scaled" in note for note in result.notes), result.notes
