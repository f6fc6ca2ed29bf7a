"""Sim3 ATE where a trajectory does not move (a camera turning in place): undefined, and said so,
whichever of the two stands still."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.spatial.transform import Rotation

from tcstereo_cli.cli.main import cli
from tcstereo_cli.eval_report import summary_tables, write_report
from tcstereo_cli.evaluation import evaluate
from tcstereo_cli.geometry.pose import make_pose
from tcstereo_cli.io.poses import Trajectory, write_tum
from tcstereo_cli.trajectory_metrics import absolute_trajectory_error, relative_pose_error

N = 10


def _turning(moving: bool) -> np.ndarray:
    """``[N, 4, 4]``: a camera at (1, 2, 3) m turning 3 deg a frame about y; ``moving``: walking
    1 cm along x and 2 cm along z a frame as well."""
    return np.stack([make_pose(Rotation.from_euler("y", 3 * k, degrees=True).as_matrix(),
                               np.array([1.0, 2.0, 3.0]) + (np.array([0.01, 0.0, 0.02]) * k if moving else 0.0))
                     for k in range(N)])


STILL, MOVING = _turning(False), _turning(True)


def _note(which: str) -> str:
    return (f"trajectory: ATE Sim3 is undefined, as the camera centres of the {which} all coincide (a camera that "
            "turns in place or stands still): no scale relates a point to a path (ATE SE3 still applies)")


def test_sim3_ate_is_undefined_against_a_still_reference_and_for_a_still_estimate() -> None:
    """Against a still reference the least-squares scale was 0: the estimate shrunk onto the point,
    'ATE SIM3 rmse 0.0000, scale 0.0000'. A still estimate had umeyama's own message."""
    with pytest.raises(ValueError) as err:
        absolute_trajectory_error(MOVING, STILL, "sim3")
    assert str(err.value) == ("absolute_trajectory_error: the camera centres of the reference all coincide, so no "
                              "scale relates the two: Sim3 ATE is undefined")
    with pytest.raises(ValueError) as err:
        absolute_trajectory_error(STILL, MOVING, "sim3")
    assert str(err.value) == ("absolute_trajectory_error: the camera centres of the estimate all coincide, so no "
                              "scale relates the two: Sim3 ATE is undefined")
    assert absolute_trajectory_error(MOVING, STILL, "se3")["rmse"] == pytest.approx(0.0642, abs=1e-4)


def test_centres_that_coincide() -> None:
    from tcstereo_cli.trajectory_metrics import centres_coincide

    assert centres_coincide(STILL) and not centres_coincide(MOVING)
    nudged = STILL.copy()
    nudged[-1, 0, 3] += 1e-6  # one micrometre is a path
    assert not centres_coincide(nudged)


def test_rpe_ratios_of_a_reference_turning_in_place_are_undefined() -> None:
    """Its steps are rounding (1e-16 m), no distance: the ratios were 7e16 % and so on."""
    r = relative_pose_error(MOVING, STILL)
    assert math.isnan(r["trans_pct"]) and math.isnan(r["rot_deg_per_m"])
    assert all(math.isnan(v) for v in r["per_pair"]["trans_pct"])
    assert r["trans_mean_m"] == pytest.approx(np.hypot(0.01, 0.02))


@pytest.mark.parametrize(("est", "ref", "which"), [(MOVING, STILL, "reference"), (STILL, MOVING, "estimate")],
                         ids=["still reference", "still estimate"])
def test_eval_shows_the_undefined_sim3_row_and_says_why(tmp_path: Path, est: np.ndarray, ref: np.ndarray,
                                                        which: str) -> None:
    """Both cases alike: JSON null, the table's row a dash, and a note naming the trajectory that
    does not move, in the terminal, report.md, metrics.json and --json."""
    pred = tmp_path / "pred"
    pred.mkdir()
    for k in range(3):
        np.save(pred / f"{k:06d}.npy", np.ones((4, 6), np.float32))
    times = np.arange(N) * 0.1
    write_tum(tmp_path / "est.txt", Trajectory(est, times))
    write_tum(tmp_path / "ref.txt", Trajectory(ref, times))
    result = evaluate(pred, est_poses=tmp_path / "est.txt", ref_poses=tmp_path / "ref.txt")
    assert result.trajectory is not None and result.trajectory["ate_sim3"] is None
    (_, _, rows), = [t for t in summary_tables(result) if t[0] == "Trajectory"]
    assert ["ATE SIM3 (m)", "– (undefined: see the note)"] in rows

    write_report(result, tmp_path / "report")
    metrics = json.loads((tmp_path / "report" / "metrics.json").read_text())
    assert metrics["trajectory"]["ate_sim3"] is None and metrics["notes"][-1] == _note(which)
    report = (tmp_path / "report" / "report.md").read_text()
    assert "| ATE SIM3 (m) | – (undefined: see the note) |" in report and f"> {_note(which)}" in report

    args = ["eval", str(pred), "--est-poses", str(tmp_path / "est.txt"), "--ref-poses", str(tmp_path / "ref.txt")]
    doc = json.loads(CliRunner().invoke(cli, [*args, "--json"]).output)
    assert doc["trajectory"]["ate_sim3"] is None and doc["notes"][-1] == _note(which)
    shown = CliRunner().invoke(cli, args).output
    assert "– (undefined: see the note)" in shown and f"note: {_note(which)}" in shown


@pytest.mark.parametrize(("est", "ref", "which"), [(MOVING, STILL, "reference"), (STILL, MOVING, "estimate"),
                                                   (STILL, STILL, "both trajectories")],
                         ids=["still reference", "still estimate", "both still"])
def test_evaluate_itself_notes_why_the_sim3_ate_is_undefined(tmp_path: Path, est: np.ndarray, ref: np.ndarray,
                                                             which: str) -> None:
    """The note was added by the report and the CLI only: evaluate() from Python had no word of it."""
    pred = tmp_path / "pred"
    pred.mkdir()
    for k in range(3):
        np.save(pred / f"{k:06d}.npy", np.ones((4, 6), np.float32))
    result = evaluate(pred, est_poses=Trajectory(est), ref_poses=Trajectory(ref))
    note = _note(which).replace("of the both", "of both")
    assert result.trajectory is not None and result.trajectory["ate_sim3"] is None
    assert result.notes[-1] == note and result.to_dict()["notes"][-1] == note
    assert note.count("ATE Sim3 is undefined") == 1 and sum("Sim3" in n for n in result.notes) == 1


def test_a_pose_without_numbers_given_to_evaluate_is_refused_naming_it(tmp_path: Path) -> None:
    """A Trajectory keeps a NaN pose as a frame without one; eval scores every pose it pairs."""
    from tcstereo_cli.errors import InputError

    pred = tmp_path / "pred"
    pred.mkdir()
    for k in range(3):
        np.save(pred / f"{k:06d}.npy", np.ones((4, 6), np.float32))
    holed = MOVING.copy()
    holed[4] = np.nan
    with pytest.raises(InputError, match=r"^<array> pose 4: pose contains NaN or infinite values$"):
        evaluate(pred, est_poses=holed, ref_poses=MOVING)
    with pytest.raises(InputError, match=r"^<Trajectory> pose 4: pose contains NaN or infinite values$"):
        evaluate(pred, est_poses=MOVING, ref_poses=Trajectory(holed))
