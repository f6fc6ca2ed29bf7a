"""``tcstereo eval`` on long runs: metrics.json streamed as json.dumps writes it, report.md's summary
of the frames above REPORT_FRAMES_MAX, the binned per-frame plots above PLOT_BINS, and
scripts/eval_scale.py."""

from __future__ import annotations

import errno
import json
import math
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tcstereo_cli.errors import OutputError
from tcstereo_cli.eval_report import (
    EVAL_TOOL, PLOT_BINS, REPORT_FRAMES_MAX, bin_series, json_chunks, metrics_json_chunks, write_report,
)
from tcstereo_cli.evaluation import EvalResult, evaluate
from tcstereo_cli.io.json_values import jsonable
from test_evaluation import make_sequence

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import eval_scale  # noqa: E402


def old_metrics_json(result: EvalResult) -> bytes:
    """metrics.json as write_report wrote it before it was streamed: one json.dumps of the document."""
    return (json.dumps({"tool": EVAL_TOOL, **result.to_dict()}, indent=2, ensure_ascii=False) + "\n").encode()


def frame(k: int, epe: float, n_valid: int = 100) -> dict[str, Any]:
    return {"frame": k, "pred": Path(f"pred/{k:06d}.npy"), "gt": Path(f"gt/{k:06d}.npy"),
            "all": {"epe": epe, "bad1": float(k), "bad3": 0.0, "d1": 0.0, "density": 100.0, "n_valid": n_valid}}


def pair(k: int, abs_dd: float) -> dict[str, Any]:
    return {"frame": k, "next": k + 1, "alignment": "projection",
            "all": {"abs_dd": abs_dd, "abs_dd_gt1": 0.0, "abs_dd_gt3": 0.0, "relu_de": 0.2, "de_gt1": 0.0,
                    "de_gt3": 0.0, "de_gt5": 0.0, "density": 100.0, "n_valid": 100}}


#: the pairs of the long run whose |Δd| stands out (the others: 0.1 px); 50 and 77 tie
STANDING_OUT = {3: 5.0, 50: 4.0, 77: 4.0, 10: 3.0}


def long_run(n: int) -> EvalResult:
    """A result of ``n`` frames: frame k of EPE k / 100 px and >1px k %, but the last of no valid pixel
    (EPE NaN) when ``n`` > 101; a pair from every frame but the last, |Δd| 0.1 px but :data:`STANDING_OUT`."""
    frames = [frame(k, k / 100) for k in range(min(n, 101))] + [frame(k, math.nan, 0) for k in range(101, n)]
    return EvalResult(frames=frames, pairs=[pair(k, STANDING_OUT.get(k, 0.1)) for k in range(n - 1)],
                      summary={"n_frames": n, "accuracy": None, "temporal": None, "self_consistency": None},
                      inputs={"pred": Path("pred"), "gt": Path("gt")})


def frame_rows(md: str) -> list[str]:
    """The table rows of report.md that begin with a frame number."""
    return [ln for ln in md.splitlines() if ln.startswith("| ") and ln[2].isdigit()]


# ----------------------------------------------------------------------------- metrics.json

def test_metrics_json_of_an_evaluation_is_the_one_json_dumps_wrote(tmp_path: Path) -> None:
    seq, pred = make_sequence(tmp_path)
    r = evaluate(pred, seq, max_disp=10.5)  # frame 2 without a valid pixel: NaN -> null
    write_report(r, tmp_path / "report")
    assert (tmp_path / "report" / "metrics.json").read_bytes() == old_metrics_json(r)
    assert not [p for p in (tmp_path / "report").iterdir() if p.name.startswith(".")]  # no temporary left


def test_metrics_json_chunks_write_each_row_apart_as_json_dumps_would() -> None:
    """Numpy scalars, NaN, paths, non-ASCII text, a newline in a note, nested and empty lists and dicts:
    joined, the pieces are json.dumps' text; and no piece holds more than a row."""
    r = long_run(150)
    r.frames[0]["all"]["epe"] = np.float32(0.25)
    r.inputs.update(calib=Path("caméra/calib.json"), calibration={}, flow=None, extra=(1, 2))
    r.summary["accuracy"] = {"all": {"epe": np.float64(0.5), "n_valid": np.int64(7), "bad1": math.inf}}
    r.self_pairs = []
    r.histogram = {"edges": [0.0, 0.25], "counts": [3], "overflow": 0}
    r.notes = ["|Δd| above 1 px\nin 3 pairs", 'a "quoted" path \\ here']
    text = "".join(metrics_json_chunks(r))
    assert text.encode() == old_metrics_json(r)
    assert '\n  "self_consistency_pairs": [],\n' in text and '"calibration": {},' in text
    pieces = list(metrics_json_chunks(r))
    assert len(pieces) > len(r.frames) + len(r.pairs)
    assert max(map(len, pieces)) < 700  # a frame's row is about 420 characters; the whole is 150 000
    for doc in ({}, {"frames": []}, {"pairs": [{"é": math.nan}], 1: "Δ"}):
        for ascii_only in (False, True):
            assert "".join(json_chunks(doc, ascii_only)) == json.dumps(jsonable(doc), indent=2, ensure_ascii=ascii_only)


@pytest.mark.parametrize("charset", ["utf-8", "cp1252"])
def test_eval_json_prints_what_one_json_dumps_printed(tmp_path: Path, charset: str) -> None:
    """--json, streamed a row at a time: the text json.dumps made of the whole, a path's é as it is
    on a UTF stdout and escaped (\\u00e9) on another."""
    from click.testing import CliRunner

    from tcstereo_cli.cli.main import cli

    seq, pred = make_sequence(tmp_path / "séquence")
    res = CliRunner(charset=charset).invoke(cli, ["eval", str(pred), "--gt", str(seq), "--max-disp", "10.5", "--json"])
    assert res.exit_code == 0, res.output
    r = evaluate(pred, seq, max_disp=10.5)
    assert res.stdout == json.dumps(r.to_dict(), indent=2, ensure_ascii=charset != "utf-8") + "\n"
    assert ("séquence" in res.stdout) == (charset == "utf-8")


def test_a_fault_writing_metrics_json_leaves_the_earlier_report_whole(tmp_path: Path, monkeypatch) -> None:
    """A full disk at metrics.json's fsync, and a row that cannot be written halfway through the
    frames: every file is still the first report's, and no temporary is left."""
    from tcstereo_cli.io import atomic

    seq, pred = make_sequence(tmp_path)
    out = tmp_path / "report"
    write_report(evaluate(pred, seq), out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    second = evaluate(pred, seq, max_disp=10.5)

    def full(fd: int) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    with monkeypatch.context() as m:
        m.setattr(atomic.os, "fsync", full)
        with pytest.raises(OutputError, match=r"cannot write .*metrics.json: No space left on device"):
            write_report(second, out)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    second.frames[1]["pred"] = object()  # json cannot write it: raised with frame 0 already streamed
    with pytest.raises(TypeError, match="not JSON serializable"):
        write_report(second, out)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    fresh = tmp_path / "new" / "report"  # the folders a failed report made go too
    with pytest.raises(TypeError):
        write_report(second, fresh)
    assert not (tmp_path / "new").exists()


def test_an_earlier_report_is_known_by_its_opening_without_parsing_it_whole(tmp_path: Path, monkeypatch) -> None:
    """Replacing a report reads the first line of its metrics.json, not the whole (30 MB at 20,000
    frames); one written before eval said "tool" is still parsed, and another tool's is refused."""
    from tcstereo_cli import eval_report

    seq, pred = make_sequence(tmp_path)
    out = tmp_path / "report"
    first = evaluate(pred, seq)
    write_report(first, out)
    parsed: list[str] = []
    real_loads = json.loads
    monkeypatch.setattr(eval_report.json, "loads", lambda text, **kw: parsed.append(text[:20]) or real_loads(text, **kw))
    assert eval_report.is_eval_record(out / "metrics.json") and parsed == []
    write_report(first, out)
    assert parsed == []
    legacy = first.to_dict()  # as eval wrote it before it said "tool"
    (out / "metrics.json").write_text(json.dumps(legacy, indent=2))
    assert eval_report.is_eval_record(out / "metrics.json") and len(parsed) == 1
    (out / "metrics.json").write_text('{\n  "tool": "tcstereo evaluation",\n  "frames": []\n}')
    assert not eval_report.is_eval_record(out / "metrics.json")


# ----------------------------------------------------------------------------- report.md

def test_report_md_lists_every_frame_up_to_the_threshold(tmp_path: Path) -> None:
    assert REPORT_FRAMES_MAX == 100
    write_report(long_run(REPORT_FRAMES_MAX), tmp_path)
    md = (tmp_path / "report.md").read_text()
    rows = frame_rows(md)
    assert len(rows) == 100 and rows[0] == "| 0 | 0.000 | 0.00 | 0.00 | 0.00 | 0.100 | 0.200 |"
    assert rows[42] == "| 42 | 0.420 | 42.00 | 0.00 | 0.00 | 0.100 | 0.200 |"
    assert rows[99] == "| 99 | 0.990 | 99.00 | 0.00 | 0.00 | – | – |"  # no pair from the last frame
    assert "Spread over the frames" not in md and "metrics.json" not in md


def test_report_md_summarises_the_frames_above_the_threshold(tmp_path: Path) -> None:
    """102 frames: no row per frame, but where they are, the percentiles over the frames (the frame of
    no valid pixel left out) and the 10 worst by EPE and by |Δd| (ties in frame order)."""
    write_report(long_run(102), tmp_path)
    md = (tmp_path / "report.md").read_text()
    part = md[md.index("## Per frame (all pixels)"):]
    assert part.splitlines()[2] == (
        "102 frames: more than report.md lists (it lists every frame of a run of at most 100). Every frame's "
        'metrics are in metrics.json: "frames" (the accuracy of each, by region) and "pairs" (the |Δd| and ReLU(Δe) '
        "of each frame and the next). Below: their spread over the frames, and the frames that score worst.")
    spread = part[part.index("### Spread over the frames"):part.index("### The 10 frames of highest EPE")]
    assert spread.splitlines()[2:11] == [
        "| metric | of | min | median | p90 | p99 | max |",
        "|---|---|---|---|---|---|---|",
        "| EPE (px) | 101 frames | 0.000 | 0.500 | 0.900 | 0.990 | 1.000 |",
        "| >1px % | 102 frames | 0.00 | 50.50 | 90.90 | 99.99 | 101.00 |",
        "| >3px % | 102 frames | 0.00 | 0.00 | 0.00 | 0.00 | 0.00 |",
        "| D1 % | 102 frames | 0.00 | 0.00 | 0.00 | 0.00 | 0.00 |",
        "| \\|Δd\\| (px) | 101 pairs | 0.100 | 0.100 | 0.100 | 4.000 | 5.000 |",
        "| ReLU(Δe) (px) | 101 pairs | 0.200 | 0.200 | 0.200 | 0.200 | 0.200 |",
        "",
    ]
    by_epe = part[part.index("### The 10 frames of highest EPE"):part.index("### The 10 frames of highest |Δd|")]
    assert [row.split(" | ")[0] for row in frame_rows(by_epe)] == [f"| {k}" for k in range(100, 90, -1)]
    assert frame_rows(by_epe)[0] == "| 100 | 1.000 | 100.00 | 0.00 | 0.00 | 0.100 | 0.200 |"
    by_dd = part[part.index("### The 10 frames of highest |Δd| (from the frame to the next)"):]
    assert [int(row.split(" | ")[0][2:]) for row in frame_rows(by_dd)] == [3, 50, 77, 10, 0, 1, 2, 4, 5, 6]
    assert frame_rows(by_dd)[0] == "| 3 | 0.030 | 3.00 | 0.00 | 0.00 | 5.000 | 0.200 |"
    assert len(frame_rows(md)) == 20


# ----------------------------------------------------------------------------- plots

def test_bin_series_by_hand() -> None:
    """10 points in 3 runs of 4, 3 and 3: each its x range's middle, and the median, min and max of its
    finite values (run 2 holds a NaN)."""
    b = bin_series(np.arange(10), [3, 1, 2, 8, math.nan, 5, 0, 4, 9, 7], 3)
    assert b.x.tolist() == [1.5, 5.0, 8.0]
    assert b.median.tolist() == [2.5, 2.5, 7.0]
    assert b.low.tolist() == [1.0, 0.0, 4.0]
    assert b.high.tolist() == [8.0, 5.0, 9.0]
    assert b.size == 4
    few = bin_series([10, 20], [math.nan, 2.0], 5)  # fewer points than bins: a run each
    assert few.x.tolist() == [10.0, 20.0] and few.high.tolist()[1] == 2.0 and math.isnan(few.median[0])
    assert few.size == 1
    assert bin_series([], [], 5).x.tolist() == [] and bin_series([], [], 5).size == 0
    with pytest.raises(ValueError, match="bins must be at least 1, got 0"):
        bin_series([1], [1], 0)
    with pytest.raises(ValueError, match="must be 1-D of one length"):
        bin_series([1, 2], [1], 3)


def plotted(monkeypatch, result: EvalResult, tmp_path: Path) -> dict[str, Any]:
    """The figures write_report renders, by file name, kept instead of turned into PNG."""
    from tcstereo_cli import viz

    figures: list[Any] = []
    monkeypatch.setattr(viz, "figure_png", lambda fig: figures.append(fig) or b"png")
    names = [p.name for p in write_report(result, tmp_path) if p.suffix == ".png"]
    return dict(zip(names, figures))


def test_per_frame_plots_are_binned_above_plot_bins(tmp_path: Path, monkeypatch) -> None:
    """At PLOT_BINS frames each point is drawn, marked; at 2 * PLOT_BINS + 1 the series are drawn as
    PLOT_BINS medians in a min-max band (the frames in runs of 3 then 2, the 400 pairs in runs of 2),
    and the titles say so."""
    assert PLOT_BINS == 200
    short = plotted(monkeypatch, long_run(PLOT_BINS), tmp_path / "short")
    ax = short["per_frame_epe.png"].axes[0]
    assert ax.get_title() == "End-point error per frame"
    assert [len(line.get_xdata()) for line in ax.get_lines()] == [200] and ax.get_lines()[0].get_marker() == "."
    assert not ax.collections

    long = plotted(monkeypatch, long_run(2 * PLOT_BINS + 1), tmp_path / "long")
    ax = long["per_frame_epe.png"].axes[0]
    assert ax.get_title() == "End-point error per frame\n(median of runs of up to 3 frames; band: their min to max)"
    (line,) = ax.get_lines()
    assert len(line.get_xdata()) == 200 and line.get_marker() == "None"
    assert line.get_xdata()[:2].tolist() == [1.0, 3.5]  # frames 0-2, 3-4
    assert line.get_ydata()[:2].tolist() == pytest.approx([0.01, 0.035])
    assert len(ax.collections) == 1  # the band
    ax = long["per_frame_temporal.png"].axes[0]
    assert ax.get_title() == ("Temporal consistency per frame pair\n"
                              "(median of runs of up to 2 pairs; band: their min to max)")
    assert [len(line.get_xdata()) for line in ax.get_lines()] == [200, 200] and len(ax.collections) == 2


# ----------------------------------------------------------------------------- scripts/eval_scale.py

def test_eval_scale_writes_a_sequence_eval_reads_and_reports_its_figures(tmp_path: Path, capsys) -> None:
    seq, pred = eval_scale.write_scale_sequence(tmp_path / "s", 3, 8, 6)
    assert sorted(p.name for p in (seq / "disp").iterdir()) == ["000000.npy", "000001.npy", "000002.npy"]
    assert sorted(p.name for p in pred.iterdir()) == ["000000.npy", "000001.npy", "000002.npy"]
    assert np.load(seq / "disp" / "000001.npy").shape == (6, 8)
    r = evaluate(pred, seq)
    assert len(r.frames) == 3 and len(r.pairs) == 2 and set(r.frames[0]) >= {"noc", "occ"}
    assert eval_scale.main(["--frames", "3", "--size", "8x6", "--work", str(tmp_path / "w"),
                            "--json", str(tmp_path / "scale.json")]) == 0
    (row,) = json.loads((tmp_path / "scale.json").read_text())["rows"]
    report = (tmp_path / "w" / "report-8x6-3" / "report.md").read_text()
    assert row["frames"] == 3 and row["again"]["report_md_lines"] == report.count("\n") + 1
    for run in ("new", "again"):  # into a new folder, then replacing that report
        assert row[run]["wall_s"] > 0 and row[run]["peak_rss_mib"] > 10
    assert capsys.readouterr().out.splitlines()[2].split()[0] == "3"
    assert os.path.getsize(tmp_path / "w" / "report-8x6-3" / "metrics.json") / 2**20 == pytest.approx(
        row["again"]["metrics_json_mib"], abs=0.005)


def test_the_scale_script_removes_its_temporary_work_folder(tmp_path, monkeypatch, capsys):
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    assert eval_scale.main(["--frames", "2", "--size", "16x12"]) == 0
    assert "       2 " in capsys.readouterr().out
    assert list(tmp_path.iterdir()) == []
