"""Audit 97: what eval's library functions do with inputs of the wrong form.

* :func:`~tcstereo_cli.metrics.aggregate` given the region dicts of ``region_metrics`` /
  ``temporal_metrics`` refuses them, instead of pooling nothing into NaN;
* :func:`~tcstereo_cli.evaluation.evaluate` with poses that leave no pixel in view (millimetres
  read as metres) says so, in its notes and on ``tcstereo eval``'s stderr;
* ``evaluate`` refuses arguments of another type, naming the parameter, and takes a list of 4x4
  poses as the ``[N, 4, 4]`` array it is.

On the tiny sequence of :mod:`test_evaluation` (a plane 5 m ahead, the camera 0.2 m nearer each
frame, 32 x 48 pixels, 3 frames).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from tcstereo_cli.cli.main import cli
from tcstereo_cli.errors import InputError
from tcstereo_cli.evaluation import evaluate
from tcstereo_cli.io.poses import Trajectory, write_tum
from tcstereo_cli.metrics import aggregate, region_metrics, temporal_metrics
from test_evaluation import CALIB, N, gt_disp, make_sequence, poses


def test_aggregate_refuses_region_dicts_instead_of_returning_nan() -> None:
    g = gt_disp(0)[:2, :3]
    occ = np.array([[True, False, False], [False, False, True]])
    frames = [region_metrics(g + 0.5, g, occ=occ)] * 2  # {"all": {...}, "noc": {...}, "occ": {...}}
    with pytest.raises(ValueError, match=r"^aggregate: entry 0 holds region dicts \('all', 'noc', 'occ'\), .*"
                                         r"pass one region's, e.g. aggregate\(\[f\['all'\] for f in frames\]\)$"):
        aggregate(frames)
    pairs = [temporal_metrics(g, g, g, np.eye(4), np.eye(4), CALIB)]  # {"all": {...}}
    with pytest.raises(ValueError, match=r"region dicts \('all',\)"):
        aggregate(pairs, "temporal")
    with pytest.raises(ValueError, match=r"^aggregate: entry 0 has no 'n_valid' \(its keys: epe\)"):
        aggregate([{"epe": 1.0}])
    pooled = aggregate([f["all"] for f in frames])  # one region's: pooled as before
    assert pooled["epe"] == pytest.approx(0.5) and pooled["n_valid"] == 12 and pooled["n_frames"] == 2


@pytest.mark.parametrize("with_flow", [False, True])
def test_poses_in_millimetres_leaving_no_pixel_in_view_are_named(tmp_path: Path, with_flow: bool) -> None:
    """Read as metres, the camera moves 200 m a frame towards a plane 5 m away: behind it at once, so
    that no pixel is in view and the self-consistency is NaN, and the temporal metrics too where the
    poses place the pixels (with flow, the flow places them and only their values are the poses');
    the note says why."""
    seq, pred = make_sequence(tmp_path, with_flow=with_flow)
    mm = tmp_path / "poses_mm.txt"
    write_tum(mm, Trajectory(poses(scale=1000.0), np.arange(N, dtype=np.float64)))
    r = evaluate(pred, seq, poses=mm)
    temporal = r.summary["temporal"]["all"]["n_valid"]
    assert (temporal > 0) == with_flow and r.summary["self_consistency"]["n_valid"] == 0
    assert [n for n in r.notes if "in view" in n] == [
        f"the poses {mm} leave no pixel of frame t in view in frame t+1: projected with them, 0 of the "
        f"{(N - 1) * gt_disp(0)[::4, ::4].size} sampled pixels with ground truth in 2 pairs land in front of camera t+1 and within "
        f"its frame (the temporal metrics count {temporal} pixels, the self-consistency 0); the camera moves a "
        "median 200 (the poses' units) from frame to frame, the scene is a median 4.9 m away (fx * baseline / "
        "disparity): are the poses in millimetres (or another unit) rather than metres, or of another sequence?"]
    assert not [n for n in evaluate(pred, seq).notes if "in view" in n]  # the sequence's own poses, in metres
    res = CliRunner().invoke(cli, ["eval", str(pred), "--gt", str(seq), "--poses", str(mm)])
    assert res.exit_code == 0, res.output
    assert f"note: the poses {mm} leave no pixel of frame t in view in frame t+1" in res.output


def test_evaluate_names_a_parameter_given_the_wrong_type(tmp_path: Path) -> None:
    seq, pred = make_sequence(tmp_path)
    calib = {"fx": 100.0, "fy": 100.0, "cx": 23.5, "cy": 15.5, "baseline": 0.5}
    with pytest.raises(InputError, match=r"^calib: expected a calibration file path or a StereoCalibration, got dict"):
        evaluate(pred, seq, calib=calib)  # type: ignore[arg-type]
    with pytest.raises(InputError, match=r"^max_disp: expected a number of pixels, got str '50'$"):
        evaluate(pred, seq, max_disp="50")  # type: ignore[arg-type]
    with pytest.raises(InputError, match=r"^poses: expected a pose file path, a Trajectory or an \[N, 4, 4\] array "
                                         r"of T_world_cam poses, got dict$"):
        evaluate(pred, seq, poses={"0": np.eye(4)})  # type: ignore[arg-type]
    with pytest.raises(InputError, match=r"^poses: .* got ndarray of shape \[4, 4\]$"):
        evaluate(pred, seq, poses=np.eye(4))
    with pytest.raises(InputError, match=r"^gt: expected a folder path, got int$"):
        evaluate(pred, 3)  # type: ignore[arg-type]
    # what the docstring promises: a StereoCalibration, and the poses as a list of 4x4 arrays
    as_list = evaluate(pred, seq, poses=list(poses()), calib=CALIB)
    assert as_list.summary["temporal"] == evaluate(pred, seq, poses=poses(), calib=CALIB).summary["temporal"]
    assert as_list.inputs["poses"] == "<array>" and as_list.summary["temporal"]["all"]["n_valid"] > 0
