"""The one list of metrics (``eval_report.ACCURACY_METRICS``, ``TEMPORAL_METRICS``) drives every results
table: a metric added to it shows in eval's summary and report.md's frames, and in bench's table and
results.json, with no other edit."""

from __future__ import annotations

from pathlib import Path

import pytest
from test_evaluation import H, W, make_sequence

from tcstereo_cli import bench, eval_report, metrics
from tcstereo_cli.evaluation import evaluate

#: what the stand-in ">2px" metric is, in every pixel set (a rate, so pooling keeps it)
BAD2 = 42.25


def _with_bad2(monkeypatch: pytest.MonkeyPatch) -> None:
    """Have :func:`~tcstereo_cli.metrics.disparity_metrics` give a ``bad2`` too (:data:`BAD2`), as a new
    metric computed there would."""
    computed = metrics.disparity_metrics

    def with_bad2(*args: object, **kwargs: object) -> dict:
        return {**computed(*args, **kwargs), "bad2": BAD2}

    monkeypatch.setattr(metrics, "disparity_metrics", with_bad2)


def _table(tables: list[tuple[str, list[str], list[list[str]]]], title: str) -> tuple[list[str], list[list[str]]]:
    """``(header, rows)`` of the table whose title begins with ``title``."""
    (found,) = [(header, rows) for t, header, rows in tables if t.startswith(title)]
    return found


def _column(header: list[str], rows: list[list[str]], name: str) -> list[str]:
    """The cells of the column ``name``."""
    i = header.index(name)
    return [r[i] for r in rows]


@pytest.mark.parametrize("per_frame", [True, False])
def test_a_metric_added_to_the_list_shows_in_every_table(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                         per_frame: bool) -> None:
    seq, pred = make_sequence(tmp_path)
    _with_bad2(monkeypatch)
    bad2 = eval_report.Metric("bad2", ">2px", rate=True, per_frame=per_frame)
    acc = list(eval_report.ACCURACY_METRICS)
    monkeypatch.setattr(eval_report, "ACCURACY_METRICS", (*acc[:2], bad2, *acc[2:]))  # after >1px
    de5 = eval_report.Metric("de_gt5", "Δe>5px", rate=True, per_frame=per_frame)  # temporal_metrics computes it
    monkeypatch.setattr(eval_report, "TEMPORAL_METRICS", (*eval_report.TEMPORAL_METRICS, de5))

    result = evaluate(pred, seq)
    assert result.frames[0]["all"]["bad2"] == BAD2 and "de_gt5" in result.pairs[0]["all"]

    # eval's summary tables: every metric of the list, at 3 decimals
    header, rows = _table(eval_report.summary_tables(result), "Accuracy")
    assert header[:5] == ["region", "EPE", ">1px", ">2px", ">3px"]
    assert _column(header, rows, ">2px") == ["42.250"] * 3  # all, noc, occ
    header, rows = _table(eval_report.summary_tables(result), "Temporal")
    assert "Δe>5px" in header and all(len(r) == len(header) for r in rows)

    # report.md's rows of frames, and their spread over the frames of a longer run
    report = eval_report._report_markdown(result, [])
    assert ("| frame | EPE | >1px % | >2px % | >3px % | D1 % | \\|Δd\\| | ReLU(Δe) | Δe>5px % |" in report) is per_frame
    assert ("| 42.25 |" in report) is per_frame
    monkeypatch.setattr(eval_report, "REPORT_FRAMES_MAX", 1)
    spread = eval_report._report_markdown(result, [])
    assert ("| >2px % | 3 frames | 42.25 | 42.25 | 42.25 | 42.25 | 42.25 |" in spread) is per_frame
    assert ("| Δe>5px % | 2 pairs |" in spread) is per_frame
    assert ("the |Δd| and ReLU(Δe) and Δe>5px of each frame" in spread) is per_frame

    # bench: the evaluation of a run folder it keeps (results.json) and its table
    sequence = bench.BenchSequence("s", seq, seq, seq, 3, (W, H), gt=seq, calib=seq / "calib.json",
                                   poses=seq / "poses_tum.txt", source="data")
    accuracy, temporal, pairs, _ = bench._evaluation(pred, sequence)
    assert ("bad2" in accuracy["all"]) is per_frame and list(accuracy["all"])[:2] == ["epe", "bad1"]
    assert ("de_gt5" in temporal["all"]) is per_frame
    assert ({"de_gt5", "de_gt5_occ"} <= set(pairs[0])) is per_frame
    row = {"label": "m", "sequence": "s", "status": "ok", "notes": [], "accuracy": accuracy, "temporal": temporal}
    header, rows = _table(bench.summary_tables({"results": [row]}), "Accuracy")
    assert all(len(r) == len(header) for r in rows)
    if per_frame:
        assert header[2:7] == ["EPE", ">1px %", ">2px %", ">3px %", "D1 %"]
        assert {">2px occ", "Δe>5px %", "Δe>5px occ"} <= set(header)
        assert _column(header, rows, ">2px %") == _column(header, rows, ">2px occ") == ["42.25"]
    else:
        assert not {">2px %", ">2px occ", "Δe>5px %"} & set(header)


def test_the_list_gives_the_tables_their_headers_and_digits() -> None:
    """The headers each table gave before there was a list, now made from it."""
    assert [m.label for m in eval_report.accuracy_per_frame()] == ["EPE", ">1px %", ">3px %", "D1 %"]
    assert [m.spread_label for m in eval_report.accuracy_per_frame()] == ["EPE (px)", ">1px %", ">3px %", "D1 %"]
    assert [m.digits for m in eval_report.accuracy_per_frame()] == [3, 2, 2, 2]
    assert [m.spread_label for m in eval_report.temporal_per_pair()] == ["|Δd| (px)", "ReLU(Δe) (px)"]
    assert [m.key for m in eval_report.TEMPORAL_METRICS if m.self_consistency] == ["abs_dd", "abs_dd_gt1", "abs_dd_gt3"]
