"""``tcstereo eval``: accuracy, temporal consistency and trajectory error of a prediction folder."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

import click

from tcstereo_cli.cli.errors import handle_errors
from tcstereo_cli.cli.options import (
    FiniteFloatRange,
    calibration_options,
    check_one_calibration,
    pose_options,
    refuse_an_input_as_output,
    resolve_calibration,
)

if TYPE_CHECKING:
    from tcstereo_cli.evaluation import EvalResult

_PATH = click.Path(path_type=Path)


#: eval's --poses help: how a plain folder and a run folder pair poses with frames
_POSES_HELP = (
    "Camera-to-world poses (T_world_cam) of the left camera, translations in metres: TUM, KITTI, EuRoC .csv or TartanAir pose_left.txt. "
    "Pose i is frame i's when the file has one pose per frame; TUM / EuRoC at another rate is matched by the "
    "frames' times, which only a tcstereo run folder records (run.json): for a plain folder of predictions, a "
    "file of another length is refused. Files are taken as the left camera's as written: KITTI odometry ground "
    "truth (poses/NN.txt) is camera 0's (grey, image_0/), about 6 cm from colour camera 2 (image_2/). "
    "With --gt, the poses are checked against the ground truth of the first frame pairs: a note says when "
    "they do not fit it (a file written world-to-camera, other axes), and which reading of the file does."
)


@click.command("eval")
@click.argument("pred", type=_PATH)
@click.option("--gt", type=_PATH, help="Ground truth: a sequence folder (uses disp/, occ/, flow/, calib.json, poses_tum.txt), "
              "a KITTI training folder (disp_occ_0/; occluded: not in disp_noc_0/), a Middlebury / ETH3D scene folder "
              "(one frame: disp0GT.pfm or disp0.pfm, split by mask0nocc.png) or a disparity folder.")
@pose_options(file_help=_POSES_HELP)
@calibration_options
@click.option("--occ", "occ_dir", type=_PATH, help="Occlusion masks (PNG, 255 = occluded), by frame index; "
              "mask0nocc*.png as Middlebury / ETH3D mean them (255 = non-occluded, 128 = occluded).")
@click.option("--flow", "flow_dir", type=_PATH, help="Ground-truth flow t->t+1 (.npy [H, W, 2], named 000012.npy or "
              "TartanAir's 000012_000013_flow.npy) for the temporal alignment; PNG validity masks (255 = valid) are read "
              "from flow_valid/ beside it, and without them every flow vector is taken as valid.")
@click.option("--max-disp", type=FiniteFloatRange(min=0, min_open=True), default=None,
              help="Ignore ground truth at or above this disparity (px); default: none, every pixel with ground truth "
              "counts. --max-disp 192 reproduces the reference's scoring (TC-Stereo's evaluation counts only ground truth "
              "below 192 px).")
@click.option("-o", "--output", "report_dir", type=_PATH, default=None, help="Write metrics.json, report.md and plots here.")
@click.option("--est-poses", type=_PATH, help="Estimated trajectory to score (default with --ref-poses: PRED/poses_tum.txt).")
@click.option("--ref-poses", type=_PATH, help="Reference trajectory for ATE / RPE.")
@click.option("--json", "as_json", is_flag=True, help="Print the metrics as JSON instead of tables.")
@handle_errors
def command(
    pred: Path,
    gt: Path | None,
    poses_path: Path | None,
    pose_format: str | None,
    calib_path: Path | None,
    fx: float | None,
    fy: float | None,
    cx: float | None,
    cy: float | None,
    baseline: float | None,
    occ_dir: Path | None,
    flow_dir: Path | None,
    max_disp: float | None,
    report_dir: Path | None,
    est_poses: Path | None,
    ref_poses: Path | None,
    as_json: bool,
) -> None:
    """Evaluate the disparity maps in PRED (a folder, or a `tcstereo run` output).

    With --gt: EPE, >1px, >3px and D1 per frame and overall (all, non-occluded
    and occluded pixels), and with poses and calibration the temporal
    consistency |Δd| and ReLU(Δe) of consecutive frames. Without --gt but with
    --poses and a calibration: the self-consistency |Δd| of the predictions.
    With --ref-poses: trajectory errors (ATE, RPE) of --est-poses.
    """
    from tcstereo_cli.eval_report import result_document, write_report
    from tcstereo_cli.evaluation import check_prediction_path, evaluate

    check_prediction_path(pred)  # a file given as PRED (its calib.json) is said before what the options lack
    # a file is passed on as a path so that error messages can name it
    check_one_calibration(calib_path, fx, fy, cx, cy, baseline)
    calib = calib_path if calib_path is not None else resolve_calibration(None, fx, fy, cx, cy, baseline)[0]
    if est_poses is not None and ref_poses is None:
        raise click.UsageError("--est-poses needs --ref-poses, the reference trajectory to score it against")
    # poses without a calibration are refused by evaluate, unless PRED is a run that rectified its frames
    if gt is None and poses_path is None and ref_poses is None:
        raise click.UsageError("nothing to evaluate: give --gt, or --poses with a calibration, or --ref-poses")
    if pose_format is not None and poses_path is None and est_poses is None:
        raise click.UsageError("--pose-format needs --poses or --est-poses")
    result = evaluate(
        pred, gt=gt, occ_dir=occ_dir, poses=poses_path, calib=calib, max_disp=max_disp,
        flow_dir=flow_dir, pose_format=pose_format, est_poses=est_poses, ref_poses=ref_poses,
    )
    if report_dir is not None:  # a report among the predictions or the ground truth would be read as one of them
        folders = [pred, gt, flow_dir, *(result.inputs.get(k) for k in ("pred", "gt", "occ", "noc", "oov", "flow", "flow_valid"))]
        refuse_an_input_as_output(report_dir, [Path(f) for f in folders if f is not None])
    written = write_report(result, report_dir) if report_dir is not None else []

    if as_json:
        click.echo(json.dumps(result_document(result), indent=2, ensure_ascii=False))
        return
    _print_tables(result)
    if written:
        click.echo(f"report written to {report_dir} ({', '.join(p.name for p in written)})")




def _print_tables(result: EvalResult) -> None:
    """Print the frames evaluated, the summary tables and the notes to the terminal."""
    from rich.console import Console
    from rich.table import Table

    from tcstereo_cli.eval_report import result_notes, summary_tables
    from tcstereo_cli.wording import plural

    console = Console()
    if not console.is_terminal:  # a log or a pipe: do not squeeze the columns into 80, as bench does
        console = Console(width=200)
    console.print(f"{plural(result.summary.get('n_frames', 0), 'frame')} evaluated in {result.inputs['pred']}")
    for title, header, rows in summary_tables(result):
        table = Table(title=title, title_justify="left")
        for i, h in enumerate(header):
            text_column = (i == 0 and h in ("region", "metric")) or len(header) == 2
            table.add_column(h, justify="left" if text_column else "right")
        for row in rows:
            table.add_row(*row)
        console.print(table)
    for note in result_notes(result):
        console.print(f"[dim]note: {note}[/dim]", soft_wrap=True)  # one line each, in a log or a pipe
