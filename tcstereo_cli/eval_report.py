"""``report.md``, ``metrics.json`` and the PNG plots of ``tcstereo eval``, rendered from an
:class:`~tcstereo_cli.evaluation.EvalResult`; and the cell format and Markdown table writer that every
results table of the project (eval, bench) shares.

:func:`write_report` writes them all or none; :func:`summary_tables` gives the summary as tables
of formatted strings, for ``report.md`` and the terminal (the notes under them are the result's own,
``result.notes``). :func:`check_report_dir` decides whether a folder may take a report: one that
holds no file of the names eval writes, or an earlier evaluation's (its ``metrics.json`` says
``"tool": "tcstereo eval"``, :func:`is_eval_record`), which a new one replaces.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from tcstereo_cli.errors import OutputError
from tcstereo_cli.evaluation import HOLE_RULE, EvalResult
from tcstereo_cli.io.atomic import atomic_files
from tcstereo_cli.io.frames import IMAGE_SUFFIXES
from tcstereo_cli.run_report import RUN_JSON
from tcstereo_cli.wording import plural

__all__ = ["ACCURACY_COLUMNS", "EVAL_FILES", "EVAL_TOOL", "SELF_COLUMNS", "TEMPORAL_COLUMNS", "check_report_dir",
           "format_cell", "is_eval_record", "markdown_table", "summary_tables", "write_report"]

#: what ``metrics.json`` says it is (its ``"tool"``), so that a later evaluation knows the report as one
EVAL_TOOL = "tcstereo eval"
#: the keys of :meth:`~tcstereo_cli.evaluation.EvalResult.to_dict`: a ``metrics.json`` of exactly these,
#: without ``"tool"``, is an evaluation's written before ``metrics.json`` said ``"tool"``
_RESULT_KEYS = frozenset({"inputs", "summary", "trajectory", "frames", "pairs", "self_consistency_pairs",
                          "histogram", "notes"})
#: what :func:`_plot_files` can write
_PLOTS = ("per_frame_epe.png", "per_frame_temporal.png", "error_hist.png")
#: every name an evaluation writes into its folder
EVAL_FILES = ("metrics.json", "report.md", *_PLOTS)


def format_cell(v: Any, digits: int = 3) -> str:
    """A number for a results table: integers as they are, others with ``digits`` decimals, and
    ``–`` for none, NaN or infinity (numpy scalars alike)."""
    if v is None:
        return "–"
    if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
        return str(int(v))
    v = float(v)
    return "–" if not math.isfinite(v) else f"{v:.{digits}f}"


def markdown_table(header: list[str], rows: list[list[str]]) -> list[str]:
    """A GitHub markdown table as lines (``|`` in cells escaped), followed by one blank line."""

    def line(cells: list[str]) -> str:
        return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"

    return [line(header), "|" + "|".join("---" for _ in header) + "|", *(line(r) for r in rows), ""]


# (key, column header); units are in the table titles
ACCURACY_COLUMNS = (("epe", "EPE"), ("bad1", ">1px"), ("bad3", ">3px"), ("d1", "D1"), ("density", "density"), ("n_valid", "pixels"))
TEMPORAL_COLUMNS = (("abs_dd", "|Δd|"), ("abs_dd_gt1", "|Δd|>1px"), ("abs_dd_gt3", "|Δd|>3px"),
                    ("relu_de", "ReLU(Δe)"), ("de_gt1", "Δe>1px"), ("de_gt3", "Δe>3px"), ("density", "density"),
                    ("n_valid", "pixels"))
SELF_COLUMNS = (("abs_dd", "|Δd|"), ("abs_dd_gt1", "|Δd|>1px"), ("abs_dd_gt3", "|Δd|>3px"), ("n_valid", "pixels"))


def summary_tables(result: EvalResult) -> list[tuple[str, list[str], list[list[str]]]]:
    """The summary as ``(title, header, rows)`` tables of formatted strings (for report.md and the CLI)."""
    tables = []
    s = result.summary
    if s.get("accuracy"):
        rows = [[region] + [format_cell(stats[k]) for k, _ in ACCURACY_COLUMNS] for region, stats in s["accuracy"].items()]
        tables.append(("Accuracy (EPE in px, rates in %)", ["region"] + [h for _, h in ACCURACY_COLUMNS], rows))
    if s.get("temporal"):
        rows = [[region] + [format_cell(stats[k]) for k, _ in TEMPORAL_COLUMNS] for region, stats in s["temporal"].items()]
        tables.append(("Temporal consistency, aligned with ground truth (px, rates in %)", ["region"] + [h for _, h in TEMPORAL_COLUMNS], rows))
    if s.get("self_consistency"):
        sc = s["self_consistency"]
        tables.append(("Self-consistency, aligned with the prediction (px, rates in %)", [h for _, h in SELF_COLUMNS],
                       [[format_cell(sc[k]) for k, _ in SELF_COLUMNS]]))
    tr = result.trajectory
    if tr:
        rows = []
        for name in ("ate_se3", "ate_sim3"):
            a = tr.get(name)
            if a is None and name in tr:  # undefined: a trajectory that does not move (a note says which)
                rows.append([f"ATE {name[4:].upper()} (m)", "– (undefined: see the note)"])
            elif a:
                rows.append([f"ATE {name[4:].upper()} (m)", f"rmse {format_cell(a['rmse'], 4)}, mean {format_cell(a['mean'], 4)}, "
                             f"median {format_cell(a['median'], 4)}, max {format_cell(a['max'], 4)}, scale {format_cell(a['scale'], 4)}"])
        r = tr["rpe"]
        rows.append(["RPE translation", f"{format_cell(r['trans_pct'])} % of {format_cell(r['distance_m'])} m travelled, "
                     f"mean {format_cell(r['trans_mean_m'], 4)} m per step"])
        rows.append(["RPE rotation", f"{format_cell(r['rot_deg_per_m'])} deg/m, mean {format_cell(r['rot_mean_deg'], 4)} deg per step"])
        if tr.get("associated_by_time"):
            rows.append(["pairs", f"{tr['pairs']}, paired by nearest timestamp"])
        tables.append(("Trajectory", ["metric", "value"], rows))
    return tables


def _plot_files(result: EvalResult, out: Path) -> dict[Path, bytes]:
    """The PNG plots this result has, as ``{path in out: bytes}`` (rendered in memory)."""
    from matplotlib.figure import Figure  # no pyplot: no global state, no GUI backend
    from matplotlib.ticker import MaxNLocator

    from tcstereo_cli.viz import figure_png

    written: dict[Path, bytes] = {}

    def save(fig: Figure, name: str) -> None:
        written[out / name] = figure_png(fig)

    def per_frame_axes(ax: Any, xlabel: str, ylabel: str, title: str) -> None:
        """Label a plot over frames (integer ticks), grid and legend it."""
        ax.set_xlabel(xlabel)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.grid(alpha=0.3)
        ax.legend()

    if result.frames:
        fig = Figure(figsize=(7, 3.5))
        ax = fig.add_subplot()
        idx = [f["frame"] for f in result.frames]
        for region in ("all", "noc", "occ"):
            if region in result.frames[0]:
                ax.plot(idx, [f[region]["epe"] for f in result.frames], marker=".", label=region)
        per_frame_axes(ax, "frame", "EPE (px)", "End-point error per frame")
        save(fig, "per_frame_epe.png")
    if result.pairs or result.self_pairs:
        fig = Figure(figsize=(7, 3.5))
        ax = fig.add_subplot()
        if result.pairs:
            ax.plot([p["frame"] for p in result.pairs], [p["all"]["abs_dd"] for p in result.pairs], marker=".", label="|Δd| (GT alignment)")
            ax.plot([p["frame"] for p in result.pairs], [p["all"]["relu_de"] for p in result.pairs], marker=".", label="ReLU(Δe)")
        if result.self_pairs:
            ax.plot([p["frame"] for p in result.self_pairs], [p["abs_dd"] for p in result.self_pairs], marker=".", ls="--", label="|Δd| self-consistency")
        per_frame_axes(ax, "frame t (pair t, t+1)", "px", "Temporal consistency per frame pair")
        save(fig, "per_frame_temporal.png")
    if result.histogram is not None:
        edges = np.asarray(result.histogram["edges"])
        counts = np.asarray(result.histogram["counts"], dtype=np.float64)
        fig = Figure(figsize=(7, 3.5))
        ax = fig.add_subplot()
        ax.bar(edges[:-1], counts, width=np.diff(edges), align="edge")
        if counts.any():
            ax.set_yscale("log")
        ax.set_xlabel("|d - d_gt| (px)")
        ax.set_ylabel("pixels")
        ax.set_title(f"Error histogram (all frames; {plural(result.histogram['overflow'], 'pixel')} > {edges[-1]:g} px)")
        ax.grid(alpha=0.3)
        save(fig, "error_hist.png")
    return written


def _report_markdown(result: EvalResult, plots: list[Path]) -> str:
    lines = ["# tcstereo evaluation", ""]
    inputs = result.inputs
    for key in ("pred", "gt", "occ", "noc", "oov", "flow", "poses", "calib", "max_disp"):
        if inputs.get(key) is not None:
            lines.append(f"- {key}: `{inputs[key]}`")
    lines += [f"- frames: {result.summary.get('n_frames', 0)}", ""]
    lines += ["Pooling: EPE is the mean of per-frame means; rates are pixel-weighted over all frames; "
              "temporal metrics are means over all valid pixels of all consecutive pairs.", "", HOLE_RULE, ""]
    for title, header, rows in summary_tables(result):
        lines += [f"## {title}", ""] + markdown_table(header, rows)
    notes = result.notes
    for note in notes:
        lines.append(f"> {note}")
    if notes:
        lines.append("")
    if plots:
        lines += ["## Plots", ""] + [f"![{p.stem}]({p.name})" for p in plots] + [""]
    if result.frames:
        temporal = {p["frame"]: p for p in result.pairs}
        header = ["frame", "EPE", ">1px %", ">3px %", "D1 %"] + (["|Δd|", "ReLU(Δe)"] if temporal else [])
        rows = []
        for f in result.frames:
            a = f["all"]
            row = [str(f["frame"]), format_cell(a["epe"]), format_cell(a["bad1"], 2), format_cell(a["bad3"], 2), format_cell(a["d1"], 2)]
            if temporal:
                p = temporal.get(f["frame"])
                row += [format_cell(p["all"]["abs_dd"]), format_cell(p["all"]["relu_de"])] if p else ["–", "–"]
            rows.append(row)
        lines += ["## Per frame (all pixels)", ""] + markdown_table(header, rows)
    return "\n".join(lines)


def is_eval_record(path: Path) -> bool:
    """Whether the file at ``path`` is the ``metrics.json`` of a ``tcstereo eval``: a JSON object that
    says ``"tool": "tcstereo eval"`` (:data:`EVAL_TOOL`), or, from before it said so, one whose keys are
    exactly those of :meth:`~tcstereo_cli.evaluation.EvalResult.to_dict`."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):  # ValueError: UnicodeDecodeError, JSONDecodeError
        return False
    return isinstance(doc, dict) and (doc.get("tool") == EVAL_TOOL or set(doc) == _RESULT_KEYS)


def _frame_images(out: Path) -> list[str]:
    """The names of the images in ``out`` that a frame folder holds (:data:`IMAGE_SUFFIXES`, the
    stem ending in a frame number: ``000012.png``, ``000012_10.png``), sorted; eval's plots aside."""
    return sorted(p.name for p in out.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and not p.name.startswith(".")
                  and p.stem[-1:].isdigit() and p.name not in _PLOTS)


def check_report_dir(out: Path) -> None:
    """Refuse ``out`` unless an evaluation may write its report there (called before anything is
    computed, and again by :func:`write_report`): a folder not there yet, or one holding none of
    :data:`EVAL_FILES` but those of an earlier evaluation, known by its ``metrics.json``
    (:func:`is_eval_record`), which the new one replaces as a rerun of ``tcstereo bench`` replaces
    its results. Other files in the folder are left alone. A ``report.md`` or ``metrics.json`` of
    the user's, a tcstereo run's folder (its ``report.md``) and a folder of images numbered as frames
    (two or more, :func:`_frame_images`: a run of that folder would read the plots as frames) are refused.

    Raises:
        OutputError: ``ex: holds metrics.json, report.md, which tcstereo eval did not write (its
            metrics.json does not say "tool": "tcstereo eval"); move them, or choose another -o``;
            a file at ``out``; a run's folder; a folder of images numbered as frames.
    """
    if os.path.lexists(out) and not out.is_dir():
        raise OutputError(f"{out}: output path exists and is not a folder")
    if not out.is_dir():
        return
    if (out / RUN_JSON).is_file():
        raise OutputError(f"{out} holds a tcstereo run, whose report.md the evaluation's would replace; "
                          f"choose another -o (such as {out / 'eval'})")
    frames = _frame_images(out)
    if len(frames) >= 2:  # a sequence's frames, not one figure named fig1.png
        shown = ", ".join(frames[:2]) + (", ..." if len(frames) > 2 else "")
        raise OutputError(f"{out} holds images numbered as frames ({shown}): the report's PNG plots would be "
                          "read as frames among them; choose another -o")
    held = [name for name in EVAL_FILES if os.path.lexists(out / name)]
    if not held or is_eval_record(out / "metrics.json"):
        return
    why = (f"its metrics.json does not say \"tool\": \"{EVAL_TOOL}\"" if os.path.lexists(out / "metrics.json")
           else "no metrics.json")
    raise OutputError(f"{out}: holds {', '.join(held)}, which tcstereo eval did not write ({why}); move them, "
                      "or choose another -o")


def _missing_folders(out: Path) -> list[Path]:
    """``out`` and the folders above it that do not exist yet, innermost first: those writing into
    ``out`` makes."""
    return [folder for folder in [out, *out.parents] if not os.path.lexists(folder)]


def write_report(result: EvalResult, out_dir: str | Path) -> list[Path]:
    """Write ``metrics.json`` (``{"tool": "tcstereo eval", **result.to_dict()}``), ``report.md`` and
    the PNG plots into ``out_dir``, all or none (:func:`~tcstereo_cli.io.atomic.atomic_files`: a full
    disk leaves an earlier report whole, and removes the folders this call made, left empty).

    Plots: ``per_frame_epe.png`` (with ground truth), ``per_frame_temporal.png``
    (with pairs), ``error_hist.png`` (with ground truth); those of an earlier evaluation this result
    has none of are removed, so the folder holds one evaluation. A folder holding files of those
    names that no evaluation wrote is refused (:func:`check_report_dir`), and so is a run's folder.

    Returns:
        the written paths.
    Raises:
        OutputError: the folder may not take a report, or it or a file cannot be written.
    """
    out = Path(out_dir)
    check_report_dir(out)
    plots = _plot_files(result, out)
    metrics = json.dumps({"tool": EVAL_TOOL, **result.to_dict()}, indent=2, ensure_ascii=False) + "\n"
    report = _report_markdown(result, list(plots))
    made = _missing_folders(out)
    try:
        written = atomic_files({out / "metrics.json": metrics.encode(), out / "report.md": report.encode(), **plots})
    except BaseException:
        for folder in made:  # nothing was written: the folders made for it go too (only when left empty)
            try:
                folder.rmdir()
            except OSError:
                break
        raise
    for name in _PLOTS:  # a plot an earlier evaluation into this folder made and this one does not
        if out / name not in plots and (out / name).is_file():
            (out / name).unlink()
    return written
