"""A run's life in its output folder: claimed, locked, cleared, recorded, given up; and what it says
about results it could not get (a search range other than asked, frames without any disparity)."""

from __future__ import annotations

import json
import types
from pathlib import Path

import click
import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from tcstereo_cli import pipeline, run_folder
from tcstereo_cli.cli.main import cli
from tcstereo_cli.errors import InputError, OutputError
from tcstereo_cli.io.calib import read_calibration
from tcstereo_cli.methods import registry, sgbm
from tcstereo_cli.methods.registry import MethodOutput, register_method
from tcstereo_cli.methods.tcstereo import TCStereoMethod, has_default_weights
from tcstereo_cli.pipeline import RunConfig, empty_frame_warnings, run_sequence
from tcstereo_cli.run_folder import claim_out_dir


def _config(seq, out: Path, **kw) -> RunConfig:
    base = dict(left=seq.left, right=seq.right, out_dir=out, calib=read_calibration(seq.calib), method="sgbm",
                max_disp=16, video=False)
    base.update(kw)
    return RunConfig(**base)


def _tree(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` but run.json and report.md (they record times), by relative name."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and p.name not in ("run.json", "report.md")}


def _failing_sgbm_step(monkeypatch, fault: BaseException, at: int = 0) -> None:
    """SGBM's step raises ``fault`` at its ``at``-th call (counted from 0) in each run."""
    real = sgbm.SGBMMethod.step

    def step(self, *args, **kwargs):
        self.calls = getattr(self, "calls", 0) + 1
        if self.calls - 1 == at:
            raise fault
        return real(self, *args, **kwargs)

    monkeypatch.setattr(sgbm.SGBMMethod, "step", step)


# ---------------------------------------------------------------- two runs into one folder


def test_a_run_that_another_claimed_the_folder_from_while_its_method_was_built_is_refused(
        stereo_sequence, tmp_path, monkeypatch):
    """Both runs found the new folder free before either wrote; the one whose method took longer
    to build then wrote over the other's record. Now it looks again once it holds the lock."""
    seq, out = stereo_sequence, tmp_path / "race"
    real_create = pipeline.create_method
    other: dict[str, object] = {}

    def create_slowly(name, **options):
        if not other:  # while the network loads, another run starts, runs and ends in the same folder
            other["started"] = True
            run_sequence(_config(seq, out, end=3, formats=("npy",)))
            other["files"] = _tree(out)
        return real_create(name, **options)

    monkeypatch.setattr(pipeline, "create_method", create_slowly)
    with pytest.raises(OutputError, match=r"race holds an earlier run \(run.json\); pass --resume to continue it, "
                                          r"--overwrite to replace it, or choose another -o"):
        run_sequence(_config(seq, out, end=2, formats=("png",)))
    assert _tree(out) == other["files"]  # the other run's files, untouched
    assert sorted(p.name for p in (out / "disp").iterdir()) == ["000000.npy", "000001.npy", "000002.npy"]
    doc = json.loads((out / "run.json").read_text())
    assert doc["complete"] is True and doc["frames_done"] == [0, 1, 2]
    assert doc["settings"]["outputs"]["formats"] == ["npy"] and doc["settings"]["frames"]["end"] == 3


# ---------------------------------------------------------------- --overwrite, interrupted


def test_an_overwrite_interrupted_while_it_removes_the_earlier_run_leaves_a_run_it_takes_again(
        stereo_sequence, tmp_path, monkeypatch):
    seq, out = stereo_sequence, tmp_path / "ow"
    run_sequence(_config(seq, out, formats=("png", "npy")))
    real_unlink = Path.unlink
    calls: list[Path] = []

    def unlink(self, *args, **kwargs):
        calls.append(self)
        if len(calls) == 2:  # Ctrl-C while the earlier run's files go
            raise KeyboardInterrupt
        return real_unlink(self, *args, **kwargs)

    monkeypatch.setattr(Path, "unlink", unlink)
    with pytest.raises(KeyboardInterrupt):
        run_sequence(_config(seq, out, formats=("png", "npy"), overwrite=True))
    monkeypatch.setattr(Path, "unlink", real_unlink)
    result = run_sequence(_config(seq, out, formats=("png", "npy"), overwrite=True))  # takes the folder again
    assert result.written == [0, 1, 2, 3]
    assert json.loads((out / "run.json").read_text())["complete"] is True
    assert len(list((out / "disp").iterdir())) == 8
    assert [p.name for p in calls] == ["report.md", "000000.png"]  # the record goes last, the 2nd file stopped it


def test_an_overwrite_lists_each_file_of_the_earlier_run_once(stereo_sequence, tmp_path):
    """A record that names a file twice (a format listed twice by a library caller) and a temporary a
    killed run left: what ``--overwrite`` removes holds each path once."""
    seq, out = stereo_sequence, tmp_path / "twice"
    run_sequence(_config(seq, out, end=2, formats=("png", "npy", "png")))
    (out / "disp" / ".000001.tmp-0badc0de.png").write_bytes(b"left by a kill")
    earlier = claim_out_dir(out, [], resume=False, overwrite=True)
    names = [str(p.relative_to(out)) for p in earlier]
    assert sorted(names) == ["disp/.000001.tmp-0badc0de.png", "disp/000000.npy", "disp/000000.png",
                             "disp/000001.npy", "disp/000001.png", "report.md", "run.json"]


# ---------------------------------------------------------------- the record of a complete run


def test_the_record_says_complete_only_once_the_report_is_written(stereo_sequence, tmp_path, monkeypatch):
    seq, out = stereo_sequence, tmp_path / "o"

    def full_disk(path, doc):  # the record and the report, written as one set
        raise OutputError(f"cannot write {path.parent / 'report.md'}: No space left on device")

    monkeypatch.setattr(run_folder, "_write_run_json_and_report", full_disk)
    with pytest.raises(OutputError, match="report.md: No space left on device"):
        run_sequence(_config(seq, out))
    doc = json.loads((out / "run.json").read_text())
    assert doc["complete"] is False and doc["timing"]["finished"] is None
    assert doc["frames_done"] == [0, 1, 2, 3]  # every frame recorded, not only those of the last timed rewrite
    assert doc["error"] == f"OutputError: cannot write {out / 'report.md'}: No space left on device"
    monkeypatch.undo()
    result = run_sequence(_config(seq, out, resume=True))
    assert result.written == [] and "# tcstereo run, 4 of 4 frames" in (out / "report.md").read_text()
    assert json.loads((out / "run.json").read_text())["complete"] is True


# ---------------------------------------------------------------- a run that finished no frame


def test_a_run_that_fails_at_its_first_frame_takes_back_what_it_wrote(stereo_sequence, tmp_path, monkeypatch):
    seq, out = stereo_sequence, tmp_path / "o"
    _failing_sgbm_step(monkeypatch, cv2.error("OpenCV(4.10.0) error: (-215:Assertion failed) in function 'compute'"))
    with pytest.raises(InputError, match=r"^frame 0: sgbm on 64x48 frames failed"):
        run_sequence(_config(seq, out))
    assert not out.exists()  # the folder the run made, empty again, goes too
    monkeypatch.undo()
    assert run_sequence(_config(seq, out)).written == [0, 1, 2, 3]  # the same run, corrected, just runs


def test_a_first_frame_half_written_goes_and_a_folder_the_run_did_not_make_stays(stereo_sequence, tmp_path,
                                                                                 monkeypatch):
    seq, out = stereo_sequence, tmp_path / "o"
    out.mkdir()
    (out / "notes.txt").write_text("mine")

    def full_disk(stem, depth):  # the disparity of frame 0 is written, its depth is not
        raise OutputError(f"cannot write {stem}.npy: No space left on device")

    monkeypatch.setattr(pipeline, "write_depth", full_disk)
    with pytest.raises(OutputError, match=r"depth/000000.npy: No space left on device"):
        run_sequence(_config(seq, out, depth=True))
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]  # no run.json, disp/000000.png or disp/
    monkeypatch.undo()
    assert run_sequence(_config(seq, out, depth=True)).written == [0, 1, 2, 3]
    assert (out / "notes.txt").read_text() == "mine"


def test_an_overwrite_that_fails_at_its_first_frame_leaves_a_folder_a_plain_run_takes(stereo_sequence, tmp_path,
                                                                                    monkeypatch):
    seq, out = stereo_sequence, tmp_path / "o"
    run_sequence(_config(seq, out, rgb=True))
    _failing_sgbm_step(monkeypatch, KeyboardInterrupt())
    with pytest.raises(KeyboardInterrupt):
        run_sequence(_config(seq, out, overwrite=True))
    assert list(out.iterdir()) == []  # the earlier run replaced, by nothing: the folder was there before
    monkeypatch.undo()
    assert run_sequence(_config(seq, out)).written == [0, 1, 2, 3]


def test_a_run_that_finished_frames_or_resumes_keeps_its_record(stereo_sequence, tmp_path, monkeypatch):
    seq, out = stereo_sequence, tmp_path / "o"
    _failing_sgbm_step(monkeypatch, KeyboardInterrupt(), at=1)
    with pytest.raises(KeyboardInterrupt):
        run_sequence(_config(seq, out))
    doc = json.loads((out / "run.json").read_text())
    assert doc["frames_done"] == [0] and doc["error"] == "interrupted"
    assert sorted(p.name for p in (out / "disp").iterdir()) == ["000000.png"]
    # a --resume that fails at the first frame it runs keeps the record it continues
    _failing_sgbm_step(monkeypatch, KeyboardInterrupt(), at=0)
    with pytest.raises(KeyboardInterrupt):
        run_sequence(_config(seq, out, resume=True))
    assert json.loads((out / "run.json").read_text())["frames_done"] == [0]
    monkeypatch.undo()
    assert run_sequence(_config(seq, out, resume=True)).written == [1, 2, 3]


def test_ctrl_c_at_the_first_frame_of_tcstereo_run_leaves_nothing_to_resume(stereo_sequence, tmp_path, monkeypatch):
    seq, out = stereo_sequence, tmp_path / "o"
    _failing_sgbm_step(monkeypatch, KeyboardInterrupt())
    args = ["run", str(seq.left), str(seq.right), "-o", str(out), "--method", "sgbm", "--max-disp", "16",
            "--no-video", "-q"]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 130 and result.output == "interrupted\n"  # no "--resume goes on from there"
    assert not out.exists()
    monkeypatch.undo()
    assert CliRunner().invoke(cli, args).exit_code == 0


# ---------------------------------------------------------------- --net-scale the network cannot take


def _net_method(net_scale: float | str, preset: str = "fast") -> TCStereoMethod:
    """A TCStereoMethod over a stand-in predictor: enough for its sizes and its description."""
    predictor = types.SimpleNamespace(single_frame=False, uses_past=True,
                                      model=types.SimpleNamespace(parameters=lambda: []), describe=lambda: {})
    return TCStereoMethod(predictor, {"preset": preset}, net_scale)


def test_a_network_input_too_small_or_too_large_is_refused_naming_it():
    assert _net_method(1).network_size((17, 33)) == (17, 33)  # ran; 32x16 failed in the instance norm
    with pytest.raises(InputError, match=r"^--net-scale 1 makes the network input 32x16 px for the 32x16 frames; it "
                                         r"must be longer than 32 px on its longer side and at most 8192 px a side$"):
        _net_method(1).network_size((16, 32))
    with pytest.raises(InputError, match=r"^--net-scale 0.2 makes the network input 32x24 px for the 160x120 frames"):
        _net_method(0.2).network_size((120, 160))
    assert _net_method(51.2).network_size((120, 160)) == (6144, 8192)
    with pytest.raises(InputError, match=r"^--net-scale 100 makes the network input 16000x12000 px for the 160x120"):
        _net_method(100).network_size((120, 160))
    with pytest.raises(InputError, match=r"^--net-scale auto \(1\) makes the network input 32x16 px"):
        _net_method("auto", preset="official").network_size((16, 32))


def test_run_refuses_a_network_input_it_cannot_take_before_touching_the_folder(stereo_sequence, tmp_path, monkeypatch):
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    register_method("netty", lambda net_scale="auto": _net_method(net_scale), "test", options=("net_scale",))
    out, earlier = tmp_path / "o", tmp_path / "earlier"
    bad = dict(method="netty", max_disp=None, method_options={"net_scale": 0.5})
    with pytest.raises(InputError, match=r"^--net-scale 0.5 makes the network input 32x24 px for the 64x48 frames"):
        run_sequence(_config(stereo_sequence, out, **bad))
    assert not out.exists()
    run_sequence(_config(stereo_sequence, earlier))
    before = {p: p.read_bytes() for p in earlier.rglob("*") if p.is_file()}
    with pytest.raises(InputError, match=r"^--net-scale 0.5 makes the network input 32x24 px"):
        run_sequence(_config(stereo_sequence, earlier, overwrite=True, **bad))
    assert {p: p.read_bytes() for p in earlier.rglob("*") if p.is_file()} == before  # --overwrite removed nothing


@pytest.mark.skipif(not has_default_weights(), reason="no shipped weights")
def test_tcstereo_run_refuses_a_network_input_it_cannot_take_in_one_line(stereo_sequence, tmp_path):
    seq, out = stereo_sequence, tmp_path / "o"
    result = CliRunner().invoke(cli, ["run", str(seq.left), str(seq.right), "-o", str(out), "--method", "tcstereo",
                                      "--net-scale", "0.5", "--device", "cpu", "--no-video", "-q"])
    assert result.exit_code == 1, result.output
    assert result.output == ("Error: --net-scale 0.5 makes the network input 32x24 px for the 64x48 frames; it must "
                             "be longer than 32 px on its longer side and at most 8192 px a side\n")
    assert not out.exists()


# ---------------------------------------------------------------- out of memory


class _Hungry:
    """A method whose step fails as torch's CPU allocator does."""

    name = "hungry"
    temporal = False
    net_scale = 4.0

    def init_state(self) -> None:
        return None

    def step(self, left, right, state, calib, T_world_cam) -> tuple[MethodOutput, None]:
        raise RuntimeError("[enforce fail at alloc_cpu.cpp:127] err == 0. DefaultCPUAllocator: can't allocate "
                           "memory: you tried to allocate 24576000000 bytes. Error code 12 (Cannot allocate memory)")

    def describe(self) -> dict[str, str]:
        return {"name": self.name}


def test_running_out_of_cpu_memory_is_one_line_naming_the_knob(stereo_sequence, tmp_path, monkeypatch):
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    register_method("hungry", _Hungry, "test")
    with pytest.raises(InputError, match=r"^frame 0: hungry on 64x48 frames ran out of memory; a smaller --net-scale "
                                         r"needs less$"):
        run_sequence(_config(stereo_sequence, tmp_path / "a", method="hungry", max_disp=None))
    monkeypatch.setattr(sgbm.SGBMMethod, "step", _Hungry.step)  # a method without --net-scale
    with pytest.raises(InputError, match=r"^frame 0: sgbm on 64x48 frames ran out of memory; a smaller --scale "
                                         r"needs less$"):
        run_sequence(_config(stereo_sequence, tmp_path / "b"))


# ---------------------------------------------------------------- what a run could not get


def test_an_sgbm_search_other_than_max_disp_is_warned_about(stereo_sequence, tmp_path):
    heard: list[str] = []
    run_sequence(_config(stereo_sequence, tmp_path / "a", max_disp=1), warn=heard.append)
    said = ("sgbm searches disparities 0 to 15 px on the 64x48 frames, not the 1 px of --max-disp 1: OpenCV's SGBM "
            "searches a multiple of 16 disparities, at least 16")
    assert heard == [said]
    assert json.loads((tmp_path / "a" / "run.json").read_text())["warnings"] == [said]
    heard.clear()
    run_sequence(_config(stereo_sequence, tmp_path / "b", max_disp=16, scale=0.75), warn=heard.append)
    assert heard == ["sgbm searches disparities 0 to 15 px on the 48x36 frames, not the 12 px of --max-disp 16 at "
                     "--scale 0.75: OpenCV's SGBM searches a multiple of 16 disparities, at least 16"]
    heard.clear()
    run_sequence(_config(stereo_sequence, tmp_path / "c", max_disp=16), warn=heard.append)
    assert heard == []  # searched as asked
    # searched as asked, but most of the frame is in the band at the left border that gets no disparity
    # (the default 128 on 160 px wide frames left 19 % of the pixels valid, in silence)
    run_sequence(_config(stereo_sequence, tmp_path / "d", max_disp=48), warn=heard.append)
    assert heard == ["sgbm gives no disparity to the 48 columns at the left border of the 64 px wide frames (a pixel "
                     "there has no match for every disparity 0 to 47 px of --max-disp 48), leaving 16 to match: a "
                     "smaller --max-disp, if the scene allows it, leaves more"]


def test_narrow_frames_that_sgbm_cannot_match_are_warned_about(make_sequence, tmp_path):
    seq = make_sequence(tmp_path / "seq", height=37, width=97)
    out = tmp_path / "o"
    result = CliRunner().invoke(cli, ["run", str(seq.left), str(seq.right), "-o", str(out), "--method", "sgbm",
                                      "--format", "npy", "--no-video", "-q"])
    assert result.exit_code == 0, result.output
    assert all(not np.load(out / "disp" / f"{i:06d}.npy").any() for i in range(4))
    said = ["sgbm searches disparities 0 to 95 px on the 97x37 frames, not the 128 px of the default --max-disp: "
            "it searches fewer disparities than the 97 px wide frames have columns; the 96 columns at their left "
            "border get no disparity, leaving 1 to match",
            "frames 0-3 of 4 have no valid disparity: the method matched no pixel (are the views swapped, or the "
            "frames too narrow for the disparities searched?)"]
    assert json.loads((out / "run.json").read_text())["warnings"] == said
    assert [ln for ln in result.output.splitlines() if ln.startswith("warning")] == [f"warning: {t}" for t in said]


def test_frames_without_any_valid_disparity_are_named_in_runs():
    def rec(pct: float) -> dict:
        return {"disparity": {"valid_pct": pct}}

    indices = [0, 2, 4, 6, 8, 10]
    per_frame = {0: rec(0.0), 2: rec(0.0), 4: rec(0.0), 6: rec(12.5), 8: rec(0.0), 10: rec(3.0)}
    assert empty_frame_warnings(indices, per_frame) == [
        "frames 0-4, 8 of 6 have no valid disparity: the method matched no pixel (are the views swapped, or the "
        "frames too narrow for the disparities searched?)"]
    assert empty_frame_warnings(indices, {**per_frame, 0: rec(1.0), 2: rec(1.0), 4: rec(1.0)})[0].startswith(
        "frame 8 of 6 has no valid disparity: ")
    assert empty_frame_warnings(indices, {i: rec(1.0) for i in indices}) == []


# ---------------------------------------------------------------- Ctrl-C before a command's handler


def test_ctrl_c_while_a_command_is_imported_is_interrupted_and_130(monkeypatch):
    from tcstereo_cli.cli import main

    def slow_import(name):
        raise KeyboardInterrupt  # as if during the seconds torch takes to import

    monkeypatch.setattr(main.importlib, "import_module", slow_import)
    for args in (["run", "a", "b"], ["--help"]):  # --help imports every command for its list
        result = CliRunner().invoke(cli, args)
        assert result.exit_code == 130, (args, result.output)
        assert result.output == "interrupted\n"


def test_ctrl_c_while_a_command_reads_its_options_is_interrupted_and_130(monkeypatch):
    from tcstereo_cli.cli import main

    def check(ctx, param, value):
        raise KeyboardInterrupt  # an option callback that imports (the method registry, ...)

    nap = click.Command("nap", params=[click.Option(["--x"], callback=check)], callback=lambda x: None)
    monkeypatch.setitem(main.COMMANDS, "nap", "nap_module:command")
    monkeypatch.setattr(main.importlib, "import_module", lambda name: types.SimpleNamespace(command=nap))
    result = CliRunner().invoke(cli, ["nap", "--x", "1"])
    assert result.exit_code == 130 and result.output == "interrupted\n"


def test_a_run_stopped_after_a_frame_writes_a_report_saying_it_is_incomplete(stereo_sequence, tmp_path, monkeypatch):
    seq, out = stereo_sequence, tmp_path / "o"
    _failing_sgbm_step(monkeypatch, KeyboardInterrupt(), at=2)
    with pytest.raises(KeyboardInterrupt):
        run_sequence(_config(seq, out))
    report = (out / "report.md").read_text()
    assert "| complete | no (interrupted) |" in report and report.startswith("# tcstereo run, 2 of 4 frames")
    monkeypatch.undo()
    run_sequence(_config(seq, out, resume=True))
    assert "| complete | yes |" in (out / "report.md").read_text()
