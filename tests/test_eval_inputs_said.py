"""What ``tcstereo eval`` says of inputs it misread or passed over: a file given as PRED, frame
entries that are no files (a broken link, a FIFO, a folder), the temporal metrics skipped though
the run holds a calibration and poses, and ``--est-poses`` without ``--ref-poses``.

On the tiny sequence of :mod:`test_evaluation` (a plane moving towards the camera, 32 x 48
pixels, 3 frames).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from tcstereo_cli.cli.main import cli
from tcstereo_cli.errors import InputError
from tcstereo_cli.evaluation import evaluate
from tcstereo_cli.io.poses import Trajectory, write_tum
from test_evaluation import CALIB, N, make_sequence, poses

WHAT_PRED_IS = "PRED must be a folder of disparity maps numbered by frame (.png, .npy, .pfm) or a tcstereo run folder"


def eval_cli(*args: object):
    return CliRunner().invoke(cli, ["eval", *map(str, args)])


def test_a_file_given_as_pred_is_said_to_be_one(tmp_path: Path) -> None:
    """``tcstereo eval base/calib.json`` said "prediction folder not found" (with --gt) or "nothing to
    evaluate" (without): it is a file, and PRED a folder."""
    seq, pred = make_sequence(tmp_path)
    calib = seq / "calib.json"
    with pytest.raises(InputError) as err:
        evaluate(calib, seq)
    assert str(err.value) == f"{calib}: a file; {WHAT_PRED_IS}"
    for args in ((calib,), (calib, "--gt", seq)):  # said before what the options lack
        res = eval_cli(*args)
        assert res.exit_code == 1 and res.output == f"Error: {calib}: a file; {WHAT_PRED_IS}\n", res.output
    one = pred / "000001.npy"  # a disparity map: its folder is meant
    res = eval_cli(one, "--gt", seq)
    assert res.exit_code == 1
    assert res.output == f"Error: {one}: a file; {WHAT_PRED_IS} (such as {pred}, which holds it)\n"
    with pytest.raises(InputError, match="prediction folder not found"):
        evaluate(tmp_path / "nope", seq)


def _no_file(entry: Path, kind: str) -> str:
    """Replace the file ``entry`` with a broken link, a FIFO or a folder; what eval calls it."""
    entry.unlink()
    if kind == "link":
        entry.symlink_to(entry.parent / "gone.npy")
        return f"a broken symbolic link (to {entry.parent / 'gone.npy'})"
    if kind == "fifo":
        os.mkfifo(entry)
        return "a FIFO"
    entry.mkdir()
    return "a folder"


@pytest.mark.parametrize("kind", ["link", "fifo", "folder"])
def test_a_frame_entry_that_is_no_file_is_named(tmp_path: Path, kind: str) -> None:
    """A prediction named as frame 1 that is a broken link, a FIFO or a folder was passed over: with
    ground truth, "no prediction for ground truth"; without, the self-consistency silently skipped
    frame 1 (one pair, 0 -> 2). The ground truth's alike became a prediction without ground truth."""
    if kind == "fifo" and not hasattr(os, "mkfifo"):
        pytest.skip("no FIFOs here")
    seq, pred = make_sequence(tmp_path)
    what = _no_file(pred / "000001.npy", kind)
    said = (f"{pred}: 1 entry named as a frame's file is not a file: 000001.npy ({what}); put the frame's file in its "
            "place, or remove it")
    for kwargs in ({"gt": seq}, {"poses": seq / "poses_tum.txt", "calib": seq / "calib.json"}):
        with pytest.raises(InputError) as err:
            evaluate(pred, **kwargs)
        assert str(err.value) == said
    res = eval_cli(pred, "--gt", seq)
    assert res.exit_code == 1 and res.output == f"Error: {said}\n", res.output
    truth = seq / "disp"
    what = _no_file(truth / "000002.npy", kind)
    (pred / "000001.npy").rmdir() if kind == "folder" else (pred / "000001.npy").unlink()
    np.save(pred / "000001.npy", np.zeros((4, 4), np.float32))
    with pytest.raises(InputError, match=rf"^{truth}: 1 entry named as a frame's file is not a file: 000002\.npy "):
        evaluate(pred, seq)


def test_several_entries_that_are_no_files_are_named_in_one_line(tmp_path: Path) -> None:
    seq, pred = make_sequence(tmp_path)
    _no_file(pred / "000000.npy", "folder")
    _no_file(pred / "000002.npy", "link")
    res = eval_cli(pred, "--gt", seq)
    assert res.exit_code == 1 and len(res.output.splitlines()) == 1
    assert res.output == (f"Error: {pred}: 2 entries named as a frame's file are not files: 000000.npy (a folder), "
                          f"000002.npy (a broken symbolic link (to {pred / 'gone.npy'})); put the frames' files in their place, "
                          "or remove them\n")


def _run_folder(root: Path, pred: Path) -> Path:
    """A ``tcstereo run --poses auto`` output of the 3 frames: their predictions, its calibration
    and frame times in run.json, its estimated poses (5 % long steps) in poses_tum.txt."""
    out = root / "run"
    (out / "disp").mkdir(parents=True)
    for k in range(N):
        (out / "disp" / f"{k:06d}.npy").write_bytes((pred / f"{k:06d}.npy").read_bytes())
    (out / "run.json").write_text(json.dumps({
        "tool": "tcstereo", "complete": True, "frames_done": list(range(N)),
        "settings": {"frames": {"start": 0, "end": N, "stride": 1}, "inputs": {"left": {"frames": N}},
                     "calibration": CALIB.to_dict()},
        "per_frame": [{"index": k, "t": 0.1 * k} for k in range(N)]}))
    write_tum(out / "poses_tum.txt", Trajectory(poses(scale=1.05), 0.1 * np.arange(N)))
    return out


def test_the_temporal_metrics_skipped_say_what_to_pass(tmp_path: Path) -> None:
    """``eval RUN --ref-poses REF`` said "they need poses and a calibration" though the run holds its
    calibration (run.json) and its estimated poses (RUN/poses_tum.txt)."""
    seq, pred = make_sequence(tmp_path)
    run = _run_folder(tmp_path, pred)
    r = evaluate(run, ref_poses=seq / "poses_tum.txt")
    assert r.trajectory is not None and r.trajectory["rpe"]["trans_pct"] == pytest.approx(5.0, abs=1e-6)
    assert (f"temporal metrics skipped: they need poses (the calibration is {run / 'run.json'}): pass --gt a sequence "
            "folder (its poses_tum.txt and calib.json are used) for the consistency against the ground truth, or "
            f"--poses FILE (such as {run / 'poses_tum.txt'}, the run's estimated poses) for the self-consistency of "
            "the predictions") in r.notes
    # what it names is what the self-consistency takes
    assert len(evaluate(run, poses=run / "poses_tum.txt").self_pairs) == N - 1
    # ground truth without poses (a folder of maps): only --poses is missing
    r = evaluate(run, seq / "disp")
    assert (f"temporal metrics skipped: they need poses (the calibration is {run / 'run.json'}): pass --poses FILE "
            f"(such as {run / 'poses_tum.txt'}, the run's estimated poses)") in r.notes
    # a plain folder: neither poses nor a calibration
    r = evaluate(pred, seq / "disp")
    assert "temporal metrics skipped: they need poses and a calibration: pass --poses FILE and --calib FILE" in r.notes
    r = evaluate(pred, est_poses=seq / "poses_tum.txt", ref_poses=seq / "poses_tum.txt")
    assert ("temporal metrics skipped: they need poses and a calibration: pass --gt a sequence folder (its "
            "poses_tum.txt and calib.json are used) for the consistency against the ground truth, or --poses FILE and "
            "--calib FILE for the self-consistency of the predictions") in r.notes
    res = eval_cli(run, "--ref-poses", seq / "poses_tum.txt")
    assert res.exit_code == 0, res.output
    assert f"--poses FILE (such as {run / 'poses_tum.txt'}, the run's estimated poses)" in res.output


def test_est_poses_without_ref_poses_is_said_to_need_them(tmp_path: Path) -> None:
    """``eval RUN --est-poses X`` said "nothing to evaluate: give --gt, or --poses ..., or --ref-poses"."""
    seq, pred = make_sequence(tmp_path)
    for extra in ((), ("--gt", seq)):
        res = eval_cli(pred, "--est-poses", seq / "poses_tum.txt", *extra)
        assert res.exit_code == 2, res.output
        assert "Error: --est-poses needs --ref-poses, the reference trajectory to score it against" in res.output
        assert "nothing to evaluate" not in res.output


def test_a_run_whose_recorded_calibration_is_no_calibration_is_refused(tmp_path: Path) -> None:
    """InputError is also a ValueError: the ``except ValueError`` around the run's recorded
    calibration passed a bad one over, and eval went on without one ("poses given without a
    calibration"). It is refused naming run.json."""
    seq, pred = make_sequence(tmp_path)
    run = _run_folder(tmp_path, pred)
    doc = json.loads((run / "run.json").read_text())
    doc["settings"]["calibration"]["fx"] = 1e308
    (run / "run.json").write_text(json.dumps(doc))
    with pytest.raises(InputError, match=rf"^{run / 'run.json'}: calibration: fx 1e\+308 px is beyond any camera"):
        evaluate(run, poses=run / "poses_tum.txt")
