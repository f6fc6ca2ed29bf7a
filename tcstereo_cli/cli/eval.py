"""``tcstereo eval``: accuracy, temporal consistency and trajectory error of a prediction folder."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

import click

from tcstereo_cli.cli.errors import handle_errors
from tcstereo_cli.cli.options import (
    FiniteFloatRange,
    NonEmptyPath,
    calibration_options,
    check_one_calibration,
    pose_options,
    refuse_an_input_as_output,
    resolve_calibration,
)

if TYPE_CHECKING:
    from tcstereo_cli.evaluation import EvalResult

_PATH = NonEmptyPath(path_type=Path)  # '' names no folder: Path('') would be the current one

#: the ASCII spellings of what the tables and notes write otherwise (|Δd| as |dd|, ReLU(Δe) as
#: ReLU(de), the dash of no value as -), for a terminal or file whose encoding lacks them
_ASCII_SPELLINGS = str.maketrans({"Δ": "d", "–": "-", "—": "-", "→": "->", "×": "x", "≥": ">=", "≤": "<="})


#: eval's --calib help after the files every command reads: what it does with an unrectified rig, and its default
_CALIB_RIG_HELP = (
    "An unrectified rig (K1 D1 K2 D2 R T, a Kalibr camchain, an ASL/EuRoC mav0 folder) is refused: the predictions "
    "are of the rectified view. Default: a --gt sequence's calib.json, else the calibration a run folder's run.json "
    "records (of a run that rectified its frames, the rectified one)."
)

#: eval's --poses help: how a plain folder and a run folder pair poses with frames
_POSES_HELP = (
    "Camera-to-world poses (T_world_cam) of the left camera, translations in metres: TUM, KITTI, EuRoC .csv or TartanAir pose_left.txt. "
    "Pose i is frame i's when the file has one pose per frame; TUM / EuRoC at another rate is matched by the "
    "frames' times, which only a tcstereo run folder records (run.json): for a plain folder of predictions, a "
    "file of another length is refused. Files are taken as the left camera's as written: KITTI odometry ground "
    "truth (poses/NN.txt) is camera 0's (grey, image_0/), about 6 cm from colour camera 2 (image_2/). "
    "With --gt, the poses are checked against the ground truth of the first frame pairs: a note says when "
    "they do not fit it (a file written world-to-camera, other axes), and which reading of the file does. "
    "Default, for a tcstereo run folder: the pose file the run was given (run.json settings.poses), while its "
    "sha256 is the one recorded, unless --gt is a sequence folder with poses of its own; a --poses auto run's "
    "estimate (RUN/poses_tum.txt), made from the predictions scored, only when given."
)


class _EvalCommand(click.Command):
    """eval's command: its help, which spells |Δd| and ReLU(Δe), written in what stdout can encode
    (:func:`for_stream`), as the tables are."""

    def get_help(self, ctx: click.Context) -> str:
        return for_stream(super().get_help(ctx), sys.stdout)


@click.command("eval", cls=_EvalCommand)
@click.argument("pred", type=_PATH)
@click.option("--gt", type=_PATH, help="Ground truth: a sequence folder (uses disp/, occ/, flow/, calib.json, poses_tum.txt), "
              "a KITTI training folder (disp_occ_0/; occluded: not in disp_noc_0/), a Middlebury / ETH3D scene folder "
              "(one frame: disp0GT.pfm or disp0.pfm, split by mask0nocc.png) or a disparity folder.")
@pose_options(file_help=_POSES_HELP)
@calibration_options(rig_help=_CALIB_RIG_HELP)
@click.option("--occ", "occ_dir", type=_PATH, help="Occlusion masks (PNG, 255 = occluded), by frame index; "
              "mask0nocc*.png as Middlebury / ETH3D mean them (255 = non-occluded, 128 = occluded).")
@click.option("--flow", "flow_dir", type=_PATH, help="Ground-truth flow t->t+1 (.npy [H, W, 2], named 000012.npy or "
              "TartanAir's 000012_000013_flow.npy) for the temporal alignment; PNG validity masks (255 = valid) are read "
              "from flow_valid/ beside it, and without them every flow vector is taken as valid.")
@click.option("--max-disp", type=FiniteFloatRange(min=0, min_open=True), default=None,
              help="Ignore ground truth at or above this disparity (px); default: none, every pixel with ground truth "
              "counts. --max-disp 192 reproduces the reference's scoring (TC-Stereo's evaluation counts only ground truth "
              "below 192 px).")
@click.option("-o", "--out", "--output", "report_dir", type=NonEmptyPath(file_okay=False, path_type=Path), default=None,
              metavar="REPORT_DIR", help="Write metrics.json, report.md and plots into this folder (made when missing). "
              "An earlier evaluation's there are replaced; a folder holding a report.md or metrics.json that eval did "
              "not write, a run's folder or frame folder, an input, or a folder of numbered images is refused.")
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
    consistency |Δd| and ReLU(Δe) of consecutive frames. Without --gt: the
    self-consistency |Δd| of the predictions, given --poses and a calibration;
    for a run given a pose file (tcstereo run --poses FILE), that file (while
    unchanged) and the run's calibration serve without them. With --ref-poses:
    trajectory errors (ATE, RPE) of --est-poses.

    The tables (or --json) go to stdout, the notes on the result to stderr
    (--json holds them in its "notes").
    """
    from tcstereo_cli.eval_report import write_report
    from tcstereo_cli.evaluation import check_prediction_path, evaluate, nothing_to_evaluate

    check_prediction_path(pred)  # a file given as PRED (its calib.json) is said before what the options lack
    # a file is passed on as a path so that error messages can name it
    check_one_calibration(calib_path, fx, fy, cx, cy, baseline)
    calib = calib_path if calib_path is not None else resolve_calibration(None, fx, fy, cx, cy, baseline)[0]
    if est_poses is not None and ref_poses is None:
        raise click.UsageError("--est-poses needs --ref-poses, the reference trajectory to score it against")
    # poses without a calibration are refused by evaluate, unless PRED is a run that rectified its frames;
    # without any, a run's are the pose file it was given, where it is unchanged (as with --gt)
    if gt is None and poses_path is None and ref_poses is None and (nothing := nothing_to_evaluate(pred)) is not None:
        raise click.UsageError(nothing)
    if pose_format is not None and poses_path is None and est_poses is None:
        raise click.UsageError("--pose-format needs --poses or --est-poses")
    if report_dir is not None:
        _check_report_dir(report_dir, pred)  # before anything is computed
        refuse_an_input_as_output(report_dir, [Path(f) for f in (pred, gt, occ_dir, flow_dir) if f is not None])
    result = evaluate(
        pred, gt=gt, occ_dir=occ_dir, poses=poses_path, calib=calib, max_disp=max_disp,
        flow_dir=flow_dir, pose_format=pose_format, est_poses=est_poses, ref_poses=ref_poses,
    )
    if report_dir is not None:  # and the inputs evaluate found (a dataset's noc/, flow_valid/...) as one of them
        folders = [pred, gt, flow_dir, *(result.inputs.get(k) for k in ("pred", "gt", "occ", "noc", "oov", "flow", "flow_valid"))]
        refuse_an_input_as_output(report_dir, [Path(f) for f in folders if f is not None])
    # a line on what the report folder holds that eval cannot tell stale is one of the notes (--json holds it)
    written = write_report(result, report_dir, warn=result.notes.append) if report_dir is not None else []

    if as_json:  # the notes are in the document: nothing on stderr, so that 2>&1 stays JSON
        _print_json(result)
        return
    _print_tables(result)
    if written:
        click.echo(for_stream(f"report written to {report_dir} ({', '.join(p.name for p in written)})", sys.stdout))


def _print_json(result: EvalResult) -> None:
    """Print ``result.to_dict()`` as JSON (indented, ASCII where stdout is not UTF:
    :func:`ascii_only`) to stdout, a row of frames or pairs at a time
    (:func:`~tcstereo_cli.eval_report.json_chunks`), as one ``json.dumps`` of it would print."""
    from tcstereo_cli.eval_report import json_chunks

    for chunk in json_chunks(result.sections(), ensure_ascii=ascii_only(sys.stdout)):
        click.echo(chunk, nl=False)
    click.echo()


def _check_report_dir(report_dir: Path, pred: Path) -> None:
    """Refuse an ``-o`` that is, or lies in, what a run recorded (its frame folders, its files, its
    inputs: :func:`~tcstereo_cli.cli.outputs.refuse_a_run_path_as_output`, as ``export-video`` and
    ``fuse`` refuse it), of the run ``pred`` is or of a run ``-o`` lies in, and a folder that may not
    take a report (:func:`~tcstereo_cli.eval_report.check_report_dir`: files eval did not write)."""
    from tcstereo_cli.cli.outputs import refuse_a_run_path_as_output
    from tcstereo_cli.eval_report import EVAL_FILES, check_report_dir
    from tcstereo_cli.run_folder import run_folder_of, runs_holding

    read = run_folder_of(pred)
    runs = [*([read] if read is not None else []), *runs_holding(report_dir / EVAL_FILES[0])]
    refuse_a_run_path_as_output(report_dir, runs, "eval")
    check_report_dir(report_dir)


def ascii_only(stream: TextIO) -> bool:
    """Whether text for ``stream`` is to be written in ASCII: its encoding is not a UTF one
    (``PYTHONIOENCODING=cp1252``, a Windows console); rich's own test (``Console.options.ascii_only``),
    by which its tables draw ASCII borders and ``run``'s progress bars ASCII bars."""
    return not (getattr(stream, "encoding", None) or "utf-8").lower().startswith("utf")


def for_stream(text: str, stream: TextIO) -> str:
    """``text`` as ``stream`` can write it: itself where its encoding is a UTF one, else with the
    ASCII spellings of the tables' signs (:data:`_ASCII_SPELLINGS`: ``|dd|``, ``ReLU(de)``) and any
    other character the encoding lacks (in a path) as ``?``."""
    if not ascii_only(stream):
        return text
    text = text.translate(_ASCII_SPELLINGS)
    encoding = getattr(stream, "encoding", None) or "ascii"
    try:
        return text.encode(encoding, errors="replace").decode(encoding)
    except LookupError:  # an encoding Python does not know
        return text.encode("ascii", errors="replace").decode("ascii")


def _print_tables(result: EvalResult) -> None:
    """Print the frames evaluated and the summary tables to stdout, and the notes to stderr, in
    what each can encode (:func:`for_stream`)."""
    from rich.console import Console
    from rich.table import Table

    from tcstereo_cli.eval_report import summary_tables
    from tcstereo_cli.wording import plural

    console = Console()
    if not console.is_terminal:  # a log or a pipe: do not squeeze the columns into 80, as bench does
        console = Console(width=200)

    def out(text: str) -> str:
        return for_stream(text, console.file)

    console.print(out(f"{plural(result.summary.get('n_frames', 0), 'frame')} evaluated in {result.inputs['pred']}"))
    for title, header, rows in summary_tables(result):
        table = Table(title=out(title), title_justify="left")
        for i, h in enumerate(header):
            text_column = (i == 0 and h in ("region", "metric")) or len(header) == 2
            table.add_column(out(h), justify="left" if text_column else "right")
        for row in rows:
            table.add_row(*map(out, row))
        console.print(table)
    errors = Console(stderr=True)
    for note in result.notes:  # one line each, in a log or a pipe; a path's [x] is no markup
        errors.print(for_stream(f"note: {note}", errors.file), style="dim", soft_wrap=True, markup=False,
                     highlight=False)
