"""``tcstereo eval``'s ``-o`` and printed output: the folder it may write into (files it did not
write, a run's frame folder, an input, an empty path, a full disk), ``--out``, the notes on stderr,
and a stdout that cannot encode ``Δ``."""

from __future__ import annotations

import errno
import io
import json
import os
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from tcstereo_cli.cli.main import cli
from tcstereo_cli.errors import OutputError
from test_evaluation import make_sequence

# the notes of a scoring without poses
SKIPPED = "note: temporal metrics skipped: they need poses and a calibration: pass --poses FILE and --calib FILE"


def run(*args: object, charset: str = "utf-8") -> object:
    return CliRunner(charset=charset).invoke(cli, ["eval", *map(str, args)])


def _never_computed(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make any evaluation fail the test: a refusal comes before anything is computed."""
    import tcstereo_cli.evaluation

    def evaluate(*args: object, **kwargs: object) -> None:
        raise AssertionError("evaluate was called")

    monkeypatch.setattr(tcstereo_cli.evaluation, "evaluate", evaluate)


def test_files_eval_did_not_write_are_refused_before_anything_is_computed(tmp_path: Path,
                                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    """A user's report.md and metrics.json were replaced, exit 0."""
    seq, pred = make_sequence(tmp_path)
    ex = tmp_path / "ex"
    ex.mkdir()
    (ex / "report.md").write_text("my notes")
    (ex / "metrics.json").write_text('{"mine": 1}')
    _never_computed(monkeypatch)
    res = run(pred, "--gt", seq, "-o", ex)
    assert res.exit_code == 1
    assert res.output == (f"Error: {ex}: holds metrics.json, report.md, which tcstereo eval did not write (its "
                          "metrics.json does not say \"tool\": \"tcstereo eval\"); move them, or choose another -o\n")
    assert (ex / "report.md").read_text() == "my notes" and (ex / "metrics.json").read_text() == '{"mine": 1}'
    (ex / "metrics.json").unlink()
    (ex / "report.md").unlink()
    (ex / "error_hist.png").write_bytes(b"mine")  # a plot's name alone
    res = run(pred, "--gt", seq, "-o", ex)
    assert res.exit_code == 1 and res.output == (f"Error: {ex}: holds error_hist.png, which tcstereo eval did not "
                                                 "write (no metrics.json); move it, or choose another -o\n")
    assert (ex / "error_hist.png").read_bytes() == b"mine"


def test_an_earlier_evaluation_is_replaced_whether_its_metrics_say_tool_or_not(tmp_path: Path) -> None:
    """metrics.json says "tool": "tcstereo eval"; one written before it did (the keys of
    EvalResult.to_dict and no more) is an evaluation's too. Other files stay."""
    seq, pred = make_sequence(tmp_path)
    out = tmp_path / "report"
    assert run(pred, "--gt", seq, "-o", out).exit_code == 0
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["tool"] == "tcstereo eval"
    (out / "mine.txt").write_text("kept")
    del doc["tool"]  # as eval wrote it before
    (out / "metrics.json").write_text(json.dumps(doc))
    res = run(pred, "--poses", seq / "poses_tum.txt", "--calib", seq / "calib.json", "-o", out)
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "mine.txt", "per_frame_temporal.png", "report.md"]
    assert json.loads((out / "metrics.json").read_text())["tool"] == "tcstereo eval"


def test_a_run_s_frame_folder_an_input_of_it_and_a_folder_of_frames_are_refused(
        stereo_sequence, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """-o RUN/rgb dropped the report among the frames; -o the run's left input folder added PNGs
    there, so that a later run found more left frames than right ones."""
    seq = stereo_sequence
    out = tmp_path / "run"
    res = CliRunner().invoke(cli, ["run", str(seq.left), str(seq.right), "-o", str(out), "--calib", str(seq.calib),
                                   "--method", "sgbm", "--max-disp", "16", "--no-video", "-q"])
    assert res.exit_code == 0, res.output
    left = sorted(seq.left.iterdir())
    _never_computed(monkeypatch)
    for folder, what in ((out / "rgb", f"the rgb/ folder of the run {out}"),
                         (out / "disp", f"the disp/ folder of the run {out}"),
                         (seq.left, f"{seq.left}, an input of the run {out}")):
        res = run(out, "--poses", seq.poses_tum, "-o", folder)
        assert res.exit_code == 2, res.output
        assert (f"Error: Invalid value for -o: {folder} is {what}; write the result elsewhere (such as {out / 'eval'})"
                in res.output)
    # a plain folder of predictions: the other run's frame folder is its own still
    res = run(out / "disp", "--poses", seq.poses_tum, "-o", tmp_path / "run" / "depth")
    assert res.exit_code == 2 and f"is the depth/ folder of the run {out}" in res.output
    assert not (out / "rgb").exists() and not (out / "depth").exists() and sorted(seq.left.iterdir()) == left
    # frames that no run recorded: known by their numbered names
    res = run(out, "--poses", seq.poses_tum, "-o", seq.right)
    assert res.exit_code == 2  # the run's input too
    frames = tmp_path / "frames"
    frames.mkdir()
    for k in range(3):
        (frames / f"{k:06d}.png").write_bytes(b"")
    res = run(out, "--poses", seq.poses_tum, "-o", frames)
    assert res.exit_code == 1 and res.output == (f"Error: {frames} holds images numbered as frames (000000.png, "
                                                 "000001.png, ...): the report's PNG plots would be read as frames "
                                                 "among them; choose another -o\n")


def test_a_report_that_cannot_be_written_leaves_no_folder_eval_made(tmp_path: Path,
                                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """A full disk: the folders made for the report were left, empty."""
    from tcstereo_cli.io import atomic

    seq, pred = make_sequence(tmp_path)

    def full(fd: int) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(atomic.os, "fsync", full)
    res = run(pred, "--gt", seq, "-o", tmp_path / "a" / "report")
    assert res.exit_code == 1 and "No space left on device" in res.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pred", "seq"]
    kept = tmp_path / "kept"
    kept.mkdir()
    assert run(pred, "--gt", seq, "-o", kept).exit_code == 1
    assert kept.is_dir() and not list(kept.iterdir())  # a folder that was there stays


def test_notes_go_to_stderr_and_the_tables_and_json_to_stdout(tmp_path: Path) -> None:
    """The notes were on stdout: `eval ... > table.txt` hid them."""
    seq, pred = make_sequence(tmp_path)
    res = run(pred, "--gt", seq / "disp")
    assert res.exit_code == 0, res.output
    assert "Accuracy" in res.stdout and "note:" not in res.stdout
    assert res.stderr == SKIPPED + "\n"
    res = run(pred, "--gt", seq / "disp", "--json")
    assert res.exit_code == 0 and res.stderr == ""
    assert json.loads(res.stdout)["notes"] == [SKIPPED.removeprefix("note: ")]


def test_a_stdout_without_delta_gets_ascii_spellings(tmp_path: Path) -> None:
    """PYTHONIOENCODING=cp1252: UnicodeEncodeError 'charmap' codec can't encode character '\\u0394'."""
    seq, pred = make_sequence(tmp_path)
    res = run(pred, "--gt", seq, "--poses", seq / "poses_tum.txt", "--calib", seq / "calib.json", charset="cp1252")
    assert res.exit_code == 0, res.output
    assert "| region |  |dd| | |dd|>1px | |dd|>3px | ReLU(de) | de>1px | de>3px | density | pixels |" in res.stdout
    assert "Δ" not in res.output
    res = run(pred, "--gt", seq, "--poses", seq / "poses_tum.txt", "--calib", seq / "calib.json", "--json",
              charset="cp1252")
    assert res.exit_code == 0 and json.loads(res.stdout)["summary"]["temporal"]
    res = CliRunner(charset="cp1252").invoke(cli, ["eval", "--help"])  # its help spells them too
    assert res.exit_code == 0 and "consistency |dd| and ReLU(de) of consecutive frames" in " ".join(res.output.split())


def test_for_stream_spells_what_the_encoding_lacks() -> None:
    from tcstereo_cli.cli.eval import ascii_only, for_stream

    ascii_stream = io.TextIOWrapper(io.BytesIO(), encoding="ascii")
    assert ascii_only(ascii_stream) and not ascii_only(io.TextIOWrapper(io.BytesIO(), encoding="utf-8"))
    assert for_stream("café |Δd| – ReLU(Δe)", ascii_stream) == "caf? |dd| - ReLU(de)"
    assert for_stream("café |Δd|", io.TextIOWrapper(io.BytesIO(), encoding="cp1252")) == "café |dd|"
    assert for_stream("|Δd|", io.TextIOWrapper(io.BytesIO(), encoding="utf-8")) == "|Δd|"


def test_out_is_the_option_s_name_and_output_still_works(tmp_path: Path) -> None:
    """eval took -o/--output only: `tcstereo eval ... --out X` failed."""
    seq, pred = make_sequence(tmp_path)
    for spelling in ("--out", "--output"):
        res = run(pred, "--gt", seq, spelling, tmp_path / spelling[2:])
        assert res.exit_code == 0, res.output
        assert (tmp_path / spelling[2:] / "metrics.json").is_file()
    assert "-o, --out, --output REPORT_DIR" in CliRunner().invoke(cli, ["eval", "--help"]).output


@pytest.mark.parametrize("option", ["-o", "--gt", "--occ", "--flow", "--est-poses", "--ref-poses", "--poses", "--calib"])
def test_an_empty_path_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, option: str) -> None:
    """-o '' wrote metrics.json, report.md and the plots into the current folder."""
    seq, pred = make_sequence(tmp_path)
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    others = [] if option in ("--gt", "--ref-poses") else ["--gt", str(seq)]
    if option == "--est-poses":
        others += ["--ref-poses", str(seq / "poses_tum.txt")]
    res = run(pred, *others, option, "")
    assert res.exit_code == 2, res.output
    named = "'-o' / '--out' / '--output'" if option == "-o" else f"'{option}'"
    hint = "; the current folder is ." if option == "-o" else ""
    assert res.output.startswith(f"Error: Invalid value for {named}: empty path{hint} (see "), res.output
    assert not os.listdir(work)


def test_an_empty_prediction_path_is_refused(tmp_path: Path) -> None:
    seq, _ = make_sequence(tmp_path)
    res = run("", "--gt", seq)
    assert res.exit_code == 2 and "Invalid value for 'PRED': empty path" in res.output


def test_write_report_refuses_files_it_did_not_write(tmp_path: Path) -> None:
    """The library's write_report checks the folder as the command does."""
    from tcstereo_cli.eval_report import write_report
    from tcstereo_cli.evaluation import evaluate

    seq, pred = make_sequence(tmp_path)
    out = tmp_path / "ex"
    out.mkdir()
    (out / "report.md").write_text("my notes")
    with pytest.raises(OutputError, match=r"ex: holds report.md, which tcstereo eval did not write \(no metrics.json\)"):
        write_report(evaluate(pred, seq), out)
    assert (out / "report.md").read_text() == "my notes"
    assert [p.name for p in out.iterdir()] == ["report.md"]


def test_one_numbered_figure_does_not_make_a_folder_of_frames(tmp_path):
    """A folder of the user's with one ``fig1.png`` is no frame folder: eval writes its report there."""
    from tcstereo_cli.eval_report import check_report_dir

    (tmp_path / "fig1.png").write_bytes(b"")
    check_report_dir(tmp_path)  # no refusal
    (tmp_path / "fig2.png").write_bytes(b"")
    with pytest.raises(OutputError, match="holds images numbered as frames"):
        check_report_dir(tmp_path)


def test_an_input_given_as_out_is_refused_before_anything_is_computed(tmp_path, monkeypatch):
    """``eval PRED --gt GT -o GT`` computed the whole evaluation, then refused GT as an input."""
    from tcstereo_cli import evaluation

    (tmp_path / "pred").mkdir()
    (tmp_path / "gt" / "disp").mkdir(parents=True)
    for k in range(2):
        np.save(tmp_path / "pred" / f"{k:06d}.npy", np.ones((4, 8), np.float32))
        np.save(tmp_path / "gt" / "disp" / f"{k:06d}.npy", np.ones((4, 8), np.float32))
    monkeypatch.setattr(evaluation, "evaluate", lambda *a, **k: pytest.fail("evaluate ran"))
    res = CliRunner().invoke(cli, ["eval", str(tmp_path / "pred"), "--gt", str(tmp_path / "gt"), "-o", str(tmp_path / "gt")])
    assert res.exit_code == 2 and "input" in res.output, res.output
