"""``report.md``, ``metrics.json`` and the PNG plots of ``tcstereo eval``, rendered from an
:class:`~tcstereo_cli.evaluation.EvalResult`; and the cell format, Markdown table writer and list of
metrics (:data:`ACCURACY_METRICS`, :data:`TEMPORAL_METRICS`: which, in what order, headed and
formatted how) that every results table of the project (eval, bench) shares.

:func:`write_report` writes them as one set, holding the folder's lock, ``metrics.json`` made a row
at a time (:func:`metrics_json_chunks`); ``report.md`` lists every frame of a run of at most
:data:`REPORT_FRAMES_MAX` frames and summarises longer ones (percentiles, the worst frames), and the
per-frame plots of a series longer than :data:`PLOT_BINS` show it binned (:func:`bin_series`).
:func:`summary_tables` gives the summary as tables
of formatted strings, for ``report.md`` and the terminal (the notes under them are the result's own,
``result.notes``). :func:`check_report_dir` decides whether a folder may take a report: one that
holds no file of the names eval writes, or an earlier evaluation's (its ``metrics.json`` says
``"tool": "tcstereo eval"``, :func:`is_eval_record`), which a new one replaces.
"""

from __future__ import annotations

import io
import json
import math
import os
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tcstereo_cli.errors import OutputError
from tcstereo_cli.evaluation import HOLE_RULE, EvalResult
from tcstereo_cli.io.atomic import atomic_files, is_temporary, kept_folder, make_output_folder
from tcstereo_cli.io.frames import IMAGE_SUFFIXES
from tcstereo_cli.io.json_values import jsonable
from tcstereo_cli.run_folder import FolderLock, remove_stale_temporaries
from tcstereo_cli.run_report import RUN_JSON
from tcstereo_cli.wording import inflect, plural

__all__ = ["ACCURACY_METRICS", "EVAL_FILES", "EVAL_TOOL", "PLOT_BINS", "REPORT_FRAMES_MAX", "TEMPORAL_METRICS",
           "Metric", "SeriesBins", "accuracy_per_frame", "bin_series", "check_report_dir", "format_cell",
           "is_eval_record", "json_chunks", "markdown_table", "metrics_json_chunks", "pair_axis_label",
           "summary_tables", "temporal_per_pair", "write_report"]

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
#: how ``metrics.json`` opens as eval writes it (:func:`metrics_json_chunks`): its ``"tool"`` first
_RECORD_OPENING = ('{\n  "tool": ' + json.dumps(EVAL_TOOL) + ",").encode()
#: the keys of ``metrics.json`` that hold a row per frame or pair, converted and written one row at a time
_ROW_KEYS = frozenset({"frames", "pairs", "self_consistency_pairs"})
#: report.md lists every frame of a run of at most this many frames (a table one reads through); a
#: longer run gets a summary instead (percentiles over the frames, the worst frames), metrics.json
#: holding every frame's row (5,000 frames made a table of 5,040 lines that no one reads)
REPORT_FRAMES_MAX = 100
#: how many frames the summary of a long run lists as the worst, by EPE and by |Δd|
WORST_FRAMES = 10
#: the percentiles over the frames that the summary of a long run gives (0 and 100: the least and greatest)
FRAME_PERCENTILES = (0, 50, 90, 99, 100)
#: a per-frame plot draws each point of a series of at most this many (about 3 px apart across the
#: plot's width); a longer series is drawn as this many runs of consecutive points, each its median
#: in a band from its least to its greatest value (at thousands of frames the points made a solid band)
PLOT_BINS = 200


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


@dataclass(frozen=True)
class Metric:
    """A metric as the results tables show it: an entry of :data:`ACCURACY_METRICS` or
    :data:`TEMPORAL_METRICS`, the lists that every table's columns follow (eval's summary and
    report.md's frames, bench's table and the metrics its results.json keeps): a metric that
    :mod:`tcstereo_cli.metrics` computes is shown once it has an entry there.

    Attributes:
        key: its key in the stats of a frame, a pair or a summary's region
            (:func:`~tcstereo_cli.metrics.disparity_metrics`, :func:`~tcstereo_cli.metrics.temporal_metrics`).
        name: its column header where the table's title gives the units (eval's summary tables): ``">1px"``.
        rate: a rate in % (else a length in px).
        per_frame: whether the tables of frames and pairs show it (report.md's rows of frames and their
            spread, bench's table, and bench's results.json keeps it); else eval's summary tables alone.
        self_consistency: whether the self-consistency summary has it (a temporal metric of the
            predictions alone, :func:`~tcstereo_cli.metrics.self_consistency`).
    """

    key: str
    name: str
    rate: bool
    per_frame: bool = True
    self_consistency: bool = False

    @property
    def digits(self) -> int:
        """The decimals of its cells in the tables of frames and pairs and bench's: 2 of a rate, 3 of
        a length (eval's summary tables give 3 of each, :func:`format_cell`)."""
        return 2 if self.rate else 3

    @property
    def label(self) -> str:
        """Its column header in the tables of frames and bench's: the name, with ``%`` after a rate's (``">1px %"``)."""
        return f"{self.name} %" if self.rate else self.name

    @property
    def spread_label(self) -> str:
        """Its row in report.md's spread over the frames: the name and its unit (``"EPE (px)"``, ``">1px %"``)."""
        return self.label if self.rate else f"{self.name} (px)"


#: the accuracy metrics against ground truth (:func:`~tcstereo_cli.metrics.disparity_metrics`), in column order
ACCURACY_METRICS = (
    Metric("epe", "EPE", rate=False),
    Metric("bad1", ">1px", rate=True),
    Metric("bad3", ">3px", rate=True),
    Metric("d1", "D1", rate=True),
)
#: the temporal-consistency metrics of consecutive frames (:func:`~tcstereo_cli.metrics.temporal_metrics`),
#: in column order
TEMPORAL_METRICS = (
    Metric("abs_dd", "|Δd|", rate=False, self_consistency=True),
    Metric("abs_dd_gt1", "|Δd|>1px", rate=True, per_frame=False, self_consistency=True),
    Metric("abs_dd_gt3", "|Δd|>3px", rate=True, per_frame=False, self_consistency=True),
    Metric("relu_de", "ReLU(Δe)", rate=False),
    Metric("de_gt1", "Δe>1px", rate=True, per_frame=False),
    Metric("de_gt3", "Δe>3px", rate=True, per_frame=False),
)
#: the counts after the metrics in eval's summary tables, ``(key, column header)``
_DENSITY, _PIXELS = ("density", "density"), ("n_valid", "pixels")


def accuracy_per_frame() -> list[Metric]:
    """The :data:`ACCURACY_METRICS` that the tables of frames show (``per_frame``): report.md's rows
    of frames and their spread, bench's table and its results.json."""
    return [m for m in ACCURACY_METRICS if m.per_frame]


def temporal_per_pair() -> list[Metric]:
    """The :data:`TEMPORAL_METRICS` that the tables of frames and pairs show (``per_frame``), of the
    pair of a frame and the next: report.md's rows of frames and their spread, bench's table and its
    results.json."""
    return [m for m in TEMPORAL_METRICS if m.per_frame]


def summary_tables(result: EvalResult) -> list[tuple[str, list[str], list[list[str]]]]:
    """The summary as ``(title, header, rows)`` tables of formatted strings (for report.md and the CLI)."""
    tables = []
    s = result.summary
    # (key, column header) of each table; units are in the titles
    accuracy = [*((m.key, m.name) for m in ACCURACY_METRICS), _DENSITY, _PIXELS]
    temporal = [*((m.key, m.name) for m in TEMPORAL_METRICS), _DENSITY, _PIXELS]
    self_consistency = [*((m.key, m.name) for m in TEMPORAL_METRICS if m.self_consistency), _PIXELS]
    if s.get("accuracy"):
        rows = [[region] + [format_cell(stats[k]) for k, _ in accuracy] for region, stats in s["accuracy"].items()]
        tables.append(("Accuracy (EPE in px, rates in %)", ["region"] + [h for _, h in accuracy], rows))
    if s.get("temporal"):
        rows = [[region] + [format_cell(stats[k]) for k, _ in temporal] for region, stats in s["temporal"].items()]
        tables.append(("Temporal consistency, aligned with ground truth (px, rates in %)", ["region"] + [h for _, h in temporal], rows))
    if s.get("self_consistency"):
        sc = s["self_consistency"]
        tables.append(("Self-consistency, aligned with the prediction (px, rates in %)", [h for _, h in self_consistency],
                       [[format_cell(sc[k]) for k, _ in self_consistency]]))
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


@dataclass(frozen=True)
class SeriesBins:
    """A series cut into runs of consecutive points (:func:`bin_series`), one entry per run.

    Attributes:
        x: the middle of the run's x range (its first and last x).
        median, low, high: the median, least and greatest of the run's finite y; NaN for a run without one.
        size: the most points a run holds.
    """

    x: np.ndarray
    median: np.ndarray
    low: np.ndarray
    high: np.ndarray
    size: int


def _run_stats(values: np.ndarray) -> tuple[float, float, float]:
    """``(median, least, greatest)`` of the finite ``values``; NaN for each when none is."""
    v = values[np.isfinite(values)]
    if not v.size:
        return math.nan, math.nan, math.nan
    return float(np.median(v)), float(v.min()), float(v.max())


def bin_series(x: Sequence[float] | np.ndarray, y: Sequence[float] | np.ndarray, bins: int) -> SeriesBins:
    """The series ``y`` over ``x`` (x in order) cut into ``bins`` runs of consecutive points as equal in
    length as can be (``np.array_split``: the first ones a point longer), or a run per point where it
    has fewer; each run's x is the middle of its x range, with the median, least and greatest of its
    finite y (NaN, a frame without a valid pixel, left out).

    Example:
        >>> b = bin_series([0, 1, 2, 3, 4], [5.0, 1.0, 2.0, 9.0, 4.0], 2)
        >>> b.x.tolist(), b.median.tolist(), b.low.tolist(), b.high.tolist(), b.size
        ([1.0, 3.5], [2.0, 6.5], [1.0, 4.0], [5.0, 9.0], 3)

    Raises:
        ValueError: ``bins`` below 1, or ``x`` and ``y`` not of one length.
    """
    if bins < 1:
        raise ValueError(f"bin_series: bins must be at least 1, got {bins}")
    xs, ys = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if xs.ndim != 1 or xs.shape != ys.shape:
        raise ValueError(f"bin_series: x and y must be 1-D of one length, got {xs.shape} and {ys.shape}")
    runs = np.array_split(np.arange(xs.size), min(bins, xs.size)) if xs.size else []
    stats = np.array([_run_stats(ys[r]) for r in runs], dtype=np.float64).reshape(-1, 3)
    middles = np.array([(xs[r[0]] + xs[r[-1]]) / 2 for r in runs], dtype=np.float64)
    return SeriesBins(middles, stats[:, 0], stats[:, 1], stats[:, 2], max((len(r) for r in runs), default=0))


def _plot_series(ax: Any, x: np.ndarray, y: np.ndarray, label: str, **style: Any) -> int | None:
    """Draw ``y`` over ``x`` on ``ax``: each point, marked, for a series of at most :data:`PLOT_BINS`;
    a longer one as the medians of :func:`bin_series` (:data:`PLOT_BINS` runs), in a band of the
    line's colour from each run's least to its greatest value. Returns the most points a run holds
    where binned, else None."""
    if len(x) <= PLOT_BINS:
        ax.plot(x, y, marker=".", label=label, **style)
        return None
    b = bin_series(x, y, PLOT_BINS)
    (line,) = ax.plot(b.x, b.median, label=label, **style)
    ax.fill_between(b.x, b.low, b.high, color=line.get_color(), alpha=0.25, linewidth=0)
    return b.size


def _values(rows: Sequence[Mapping[str, Any]], key: str, region: str | None = "all") -> np.ndarray:
    """``row[region][key]`` (``row[key]`` with no region) of each row of a result's frames or pairs, as floats."""
    return np.array([(row if region is None else row[region])[key] for row in rows], dtype=np.float64)


def _binned_title(title: str, runs: Sequence[int | None], unit: str) -> str:
    """A per-frame plot's title, saying how its binned series are drawn (``runs``: what
    :func:`_plot_series` returned for each), with the longest run."""
    longest = max((r for r in runs if r is not None), default=None)
    return title if longest is None else f"{title}\n(median of runs of up to {longest} {unit}; band: their min to max)"


def pair_axis_label(pairs: Iterable[Mapping[str, Any]]) -> str:
    """The x-axis label of a plot over frame pairs (rows with ``"frame"`` and ``"next"``: eval's
    pairs and self-consistency pairs, bench's per-pair rows), each drawn at its first frame t: ``"frame
    t (pair t, t+3)"`` when every pair is k frames apart (a run's ``--stride 3``), ``"frame t (pair t
    and the next frame scored)"`` when they are not all as far apart (or there is none)."""
    steps = {int(p["next"]) - int(p["frame"]) for p in pairs}
    if len(steps) == 1:
        return f"frame t (pair t, t+{steps.pop()})"
    return "frame t (pair t and the next frame scored)"


def _plot_files(result: EvalResult, out: Path) -> dict[Path, bytes]:
    """The PNG plots this result has, as ``{path in out: bytes}`` (rendered in memory); a series
    longer than :data:`PLOT_BINS` is drawn binned (:func:`_plot_series`)."""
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
        idx = _values(result.frames, "frame", None)
        runs = [_plot_series(ax, idx, _values(result.frames, "epe", region), region)
                for region in ("all", "noc", "occ") if region in result.frames[0]]
        per_frame_axes(ax, "frame", "EPE (px)", _binned_title("End-point error per frame", runs, "frames"))
        save(fig, "per_frame_epe.png")
    if result.pairs or result.self_pairs:
        fig = Figure(figsize=(7, 3.5))
        ax = fig.add_subplot()
        runs = []
        if result.pairs:
            at = _values(result.pairs, "frame", None)
            runs.append(_plot_series(ax, at, _values(result.pairs, "abs_dd"), "|Δd| (GT alignment)"))
            runs.append(_plot_series(ax, at, _values(result.pairs, "relu_de"), "ReLU(Δe)"))
        if result.self_pairs:
            runs.append(_plot_series(ax, _values(result.self_pairs, "frame", None), _values(result.self_pairs, "abs_dd", None),
                                     "|Δd| self-consistency", ls="--"))
        per_frame_axes(ax, pair_axis_label([*result.pairs, *result.self_pairs]), "px",
                       _binned_title("Temporal consistency per frame pair", runs, "pairs"))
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


def _frame_header(temporal: bool) -> list[str]:
    """The header of report.md's rows of frames (:func:`_frame_row`)."""
    return ["frame", *(m.label for m in accuracy_per_frame()), *(m.label for m in temporal_per_pair() if temporal)]


def _frame_row(frame: Mapping[str, Any], pair: Mapping[str, Any] | None, temporal: bool) -> list[str]:
    """A frame's row in report.md: its :func:`accuracy_per_frame` over all pixels and, with
    ``temporal``, the :func:`temporal_per_pair` of its pair to the next frame (``–`` without one)."""
    row = [str(frame["frame"]), *(format_cell(frame["all"][m.key], m.digits) for m in accuracy_per_frame())]
    if temporal:
        row += [format_cell(pair["all"][m.key], m.digits) if pair else "–" for m in temporal_per_pair()]
    return row


def _percentile_name(q: float) -> str:
    """A column of :data:`FRAME_PERCENTILES`: ``min``, ``median``, ``max`` or ``p90``."""
    return {0: "min", 50: "median", 100: "max"}.get(q, f"p{q:g}")


def _spread_table(result: EvalResult) -> tuple[list[str], list[list[str]]]:
    """``(header, rows)``: the :data:`FRAME_PERCENTILES` over the frames of each of
    :func:`accuracy_per_frame` (over all pixels), and over the pairs of each of :func:`temporal_per_pair`,
    of those with a value."""
    groups = ((result.frames, "frame", accuracy_per_frame()), (result.pairs, "pair", temporal_per_pair()))
    rows = []
    for entries, what, metrics in groups:
        for m in metrics if entries else ():
            v = _values(entries, m.key)
            v = v[np.isfinite(v)]
            qs = np.percentile(v, FRAME_PERCENTILES) if v.size else [math.nan] * len(FRAME_PERCENTILES)
            rows.append([m.spread_label, plural(v.size, what), *(format_cell(q, m.digits) for q in qs)])
    return ["metric", "of", *map(_percentile_name, FRAME_PERCENTILES)], rows


def _worst(rows: Sequence[Mapping[str, Any]], key: str) -> list[Mapping[str, Any]]:
    """The :data:`WORST_FRAMES` rows of highest ``row["all"][key]``, highest first (in their order
    where equal), of those with a value."""
    v = _values(rows, key)
    order = np.argsort(-v, kind="stable")  # NaN last
    return [rows[i] for i in order[:WORST_FRAMES] if math.isfinite(v[i])]


def _per_frame_summary(result: EvalResult) -> list[str]:
    """report.md's part on the frames of a run too long to list (more than :data:`REPORT_FRAMES_MAX`):
    where their rows are, the spread of their metrics and the worst frames, by EPE and by |Δd|."""
    pairs = {p["frame"]: p for p in result.pairs}
    temporal = bool(pairs)
    header = _frame_header(temporal)
    pair_metrics = " and ".join(m.name for m in temporal_per_pair())
    where = '"frames" (the accuracy of each, by region)' + (f' and "pairs" (the {pair_metrics} of each frame and '
                                                           'the next)' if temporal else "")
    lines = ["## Per frame (all pixels)", "",
             f"{len(result.frames)} frames: more than report.md lists (it lists every frame of a run of at most "
             f"{REPORT_FRAMES_MAX}). Every frame's metrics are in metrics.json: {where}. Below: their spread over the "
             "frames, and the frames that score worst.", "", "### Spread over the frames", ""]
    lines += markdown_table(*_spread_table(result))
    worst = _worst(result.frames, "epe")
    lines += [f"### The {plural(len(worst), 'frame')} of highest EPE", ""]
    lines += markdown_table(header, [_frame_row(f, pairs.get(f["frame"]), temporal) for f in worst])
    if temporal:
        frames = {f["frame"]: f for f in result.frames}
        worst = _worst(result.pairs, "abs_dd")
        lines += [f"### The {plural(len(worst), 'frame')} of highest |Δd| (from the frame to the next)", ""]
        lines += markdown_table(header, [_frame_row(frames[p["frame"]], p, temporal) for p in worst])
    return lines


def _per_frame_table(result: EvalResult) -> list[str]:
    """report.md's table of every frame, for a run of at most :data:`REPORT_FRAMES_MAX` frames."""
    pairs = {p["frame"]: p for p in result.pairs}
    rows = [_frame_row(f, pairs.get(f["frame"]), bool(pairs)) for f in result.frames]
    return ["## Per frame (all pixels)", ""] + markdown_table(_frame_header(bool(pairs)), rows)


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
    if len(result.frames) > REPORT_FRAMES_MAX:
        lines += _per_frame_summary(result)
    elif result.frames:
        lines += _per_frame_table(result)
    return "\n".join(lines)


def _json_text(value: Any, level: int, ensure_ascii: bool) -> str:
    """``value`` (JSON-ready) as ``json.dumps(indent=2)`` writes it nested ``level`` deep in a
    document: each line after its first indented by ``2 * level`` spaces more (JSON text breaks
    lines only between elements: a string's newline is written ``\\n``)."""
    return json.dumps(value, indent=2, ensure_ascii=ensure_ascii).replace("\n", "\n" + "  " * level)


def json_chunks(doc: Mapping[str, Any], ensure_ascii: bool = False) -> Iterator[str]:
    """``json.dumps(jsonable(doc), indent=2, ensure_ascii=ensure_ascii)`` in pieces, without making
    it, or the JSON-ready copy of ``doc``, whole: the lists of a row per frame or pair (the keys
    :data:`_ROW_KEYS`) are made JSON-ready and encoded a row at a time, the other values each at once."""
    yield "{"
    for i, (key, value) in enumerate(doc.items()):
        yield ("," if i else "") + "\n  " + _json_text(str(key), 1, ensure_ascii) + ": "
        if key in _ROW_KEYS and value:
            for j, row in enumerate(value):
                yield ("[" if j == 0 else ",") + "\n    " + _json_text(jsonable(row), 2, ensure_ascii)
            yield "\n  ]"
        else:
            yield _json_text(jsonable(value), 1, ensure_ascii)
    yield "\n}" if doc else "}"


def metrics_json_chunks(result: EvalResult) -> Iterator[str]:
    """The text of ``metrics.json`` in pieces (:func:`json_chunks`): once joined, exactly
    ``json.dumps({"tool": EVAL_TOOL, **result.to_dict()}, indent=2, ensure_ascii=False) + "\\n"``."""
    yield from json_chunks({"tool": EVAL_TOOL, **result.sections()})
    yield "\n"


def is_eval_record(path: Path) -> bool:
    """Whether the file at ``path`` is the ``metrics.json`` of a ``tcstereo eval``: a JSON object that
    says ``"tool": "tcstereo eval"`` (:data:`EVAL_TOOL`), or, from before it said so, one whose keys are
    exactly those of :meth:`~tcstereo_cli.evaluation.EvalResult.to_dict`. One that opens as eval
    writes it (:data:`_RECORD_OPENING`) is known by its first line, read alone: a long run's
    metrics.json (30 MB at 20,000 frames) is not parsed whole to be replaced."""
    try:
        with open(path, "rb") as f:
            if f.read(len(_RECORD_OPENING)) == _RECORD_OPENING:
                return True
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
    raise OutputError(f"{out}: holds {', '.join(held)}, which tcstereo eval did not write ({why}); move "
                      f"{inflect(len(held), 'it', 'them')}, or choose another -o")


def _missing_folders(out: Path) -> list[Path]:
    """``out`` and the folders above it that do not exist yet, innermost first: those writing into
    ``out`` makes."""
    return [folder for folder in [out, *out.parents] if not os.path.lexists(folder)]


def _metrics_json(result: EvalResult) -> bytes:
    """The bytes of ``metrics.json``, encoded a piece at a time (:func:`metrics_json_chunks`): the
    result is never made JSON-ready whole, and the file's bytes are held once."""
    buffer = io.BytesIO()
    for chunk in metrics_json_chunks(result):
        buffer.write(chunk.encode("utf-8"))
    return buffer.getvalue()


def _own_temporaries(out: Path) -> list[Path]:
    """The hidden temporaries of eval's own files (:data:`EVAL_FILES`) in the folder ``out``, as
    atomic writes name them (``.report.tmp-0123abcd.md``, :func:`~tcstereo_cli.io.atomic.is_temporary`):
    what an evaluation killed while writing its report (SIGKILL, a power cut) left; sorted. Those of
    other names are not eval's: another command may be writing them."""
    def own(name: str) -> bool:
        return is_temporary(name) and any(name.startswith(f".{Path(f).stem}.tmp-") and name.endswith(Path(f).suffix)
                                          for f in EVAL_FILES)

    return sorted(p for p in out.iterdir() if own(p.name) and p.is_file())


def _write_files(out: Path, contents: Mapping[Path, bytes]) -> list[Path]:
    """Write ``contents`` (``metrics.json``, ``report.md``, the plots, in ``out``) as one set
    (:func:`~tcstereo_cli.io.atomic.atomic_files`: a fault writing any, or an interruption before the
    renames, leaves every file as it was; one during them is held until all are renamed), then
    remove the plots of an earlier evaluation that this one has none of, once the new report is in
    place (also when an interruption held through the renames is raised), so that the folder holds
    one evaluation. Returns the paths, in the order of ``contents``."""
    report = out / "report.md"
    stale = [out / name for name in _PLOTS if out / name not in contents and (out / name).is_file()]
    try:
        return atomic_files(contents)
    finally:
        if stale and _holds(report, contents[report]):
            for path in stale:
                path.unlink(missing_ok=True)


def _holds(path: Path, data: bytes) -> bool:
    """Whether the file at ``path`` holds ``data``."""
    try:
        return path.read_bytes() == data
    except OSError:
        return False


def write_report(result: EvalResult, out_dir: str | Path, warn: Callable[[str], None] | None = None) -> list[Path]:
    """Write ``metrics.json`` (``{"tool": "tcstereo eval", **result.to_dict()}``, made a row at a
    time: :func:`metrics_json_chunks`), ``report.md`` and the PNG plots into ``out_dir``, as one set
    (:func:`_write_files`: a full disk, or a Ctrl-C or SIGTERM at any moment, leaves all the earlier
    files or all the new ones; a failed write removes the folders this call made, left empty).

    While it writes, it holds the folder's :class:`~tcstereo_cli.run_folder.FolderLock` (another
    evaluation writing there, or a run or train, is refused, naming it: ``OUT is in use by another
    tcstereo eval; ...``), and first removes the temporaries of its own files that an evaluation
    killed outright (SIGKILL) left there (:func:`_own_temporaries`). ``warn`` is called with one
    line about those left where the file system takes no locks.

    ``report.md`` lists every frame of a run of at most :data:`REPORT_FRAMES_MAX` frames; of a longer
    one it gives the percentiles of the per-frame metrics and the :data:`WORST_FRAMES` frames of highest
    EPE and of highest |Δd|, and says that metrics.json holds every frame. Plots:
    ``per_frame_epe.png`` (with ground truth), ``per_frame_temporal.png`` (with pairs), a series of more
    than :data:`PLOT_BINS` points binned (:func:`bin_series`), and ``error_hist.png`` (with ground
    truth); those of an earlier evaluation this result has none of are removed, so the folder holds
    one evaluation. A folder holding files of those names that no evaluation wrote is refused
    (:func:`check_report_dir`), and so is a run's folder.

    Returns:
        the written paths.
    Raises:
        OutputError: the folder may not take a report, is in use, or it or a file cannot be written.
    """
    out = Path(out_dir)
    check_report_dir(out)
    plots = _plot_files(result, out)
    report = _report_markdown(result, list(plots))
    contents = {out / "metrics.json": _metrics_json(result), out / "report.md": report.encode(), **plots}
    made = _missing_folders(out)
    refused = False  # by another evaluation that holds the folder (which it may have just made)
    try:
        make_output_folder(out)
        try:
            lock = FolderLock(out, command="tcstereo eval")
        except OutputError:
            refused = out.is_dir()
            raise
        with lock, kept_folder(out, "the evaluation", identity=lock.identity):
            check_report_dir(out)  # again, now that no other evaluation writes there
            remove_stale_temporaries(out, _own_temporaries(out), lock, warn, "tcstereo eval")
            written = _write_files(out, contents)
    except BaseException:
        # the folders made for the report go too, when left empty (nothing was written); not a folder that
        # another evaluation made meanwhile and holds (the lock refused this one)
        for folder in made if not refused else ():
            try:
                folder.rmdir()
            except OSError:
                break
        raise
    return written
