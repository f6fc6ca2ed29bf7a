"""``tcstereo run --resume`` with options spelled otherwise but resolved alike (the default given, the
factor ``--net-scale auto`` chose, the device ``auto`` chose): the run goes on, keeps the settings its
record has, and a complete one writes nothing; with options that differ, one line names every one of
them as typed, with both values; ``--overwrite`` names what it leaves in the run's frame folders too."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner

import test_resume_point
from test_resume_complete import _state  # every file's bytes, mtime and mode
from test_run_lifecycle import _config, _net_method  # the run settings; a TC-Stereo over a stand-in predictor
from tcstereo_cli.cli.main import cli
from tcstereo_cli.errors import InputError
from tcstereo_cli.methods import registry
from tcstereo_cli.methods.registry import MethodOutput, register_method
from tcstereo_cli.pipeline import run_sequence
from tcstereo_cli.run_folder import others_left

tiny_weights = test_resume_point.tiny_weights  # the fixture: a checkpoint of the tiny network

_FRESH = "give the same options, or use --overwrite for a fresh run, or another -o"


def _settings(out: Path) -> dict[str, Any]:
    return json.loads((out / "run.json").read_text())["settings"]


def _cli(seq, out: Path, *options: str):
    """``tcstereo run LEFT RIGHT --calib CALIB -o OUT --method sgbm -q OPTIONS`` (SGBM's default
    ``--max-disp``)."""
    return CliRunner().invoke(cli, ["run", str(seq.left), str(seq.right), "--calib", str(seq.calib), "-o", str(out),
                                    "--method", "sgbm", "-q", *options])


# ---------------------------------------------------------------- 1. the default --max-disp, --net-scale


def test_sgbm_s_default_max_disp_given_is_the_run_s_own(stereo_sequence, tmp_path):
    """``--resume --max-disp 128`` of a run left at the default was refused: "max_disp differs: None then,
    128.0 now"."""
    seq, out = stereo_sequence, tmp_path / "o"
    run_sequence(_config(seq, out, max_disp=None))
    recorded = _settings(out)
    (out / "disp" / "000002.png").unlink()
    assert run_sequence(_config(seq, out, max_disp=128.0, resume=True)).written == [2]
    assert _settings(out) == recorded  # max_disp None, no method option: as the run gave them
    assert (recorded["max_disp"], recorded["method"]["options"]) == (None, {})
    with pytest.raises(InputError) as caught:
        run_sequence(_config(seq, out, max_disp=64.0, resume=True))
    assert str(caught.value) == (f"--resume: {out / 'run.json'} was made with other options: --max-disp 128 then 64; "
                                 f"{_FRESH}")


class _Scaled:
    """A per-frame method whose network input and description are TC-Stereo's (``--net-scale``; its
    ``fast`` preset works at 640 px, so ``auto`` doubles the 64x48 frames), its disparity 3 px."""

    name = "scaled"
    temporal = False

    def __init__(self, net_scale: float | str = "auto") -> None:
        self.net = _net_method(net_scale)
        self.net_scale = self.net.net_scale

    def network_size(self, size_hw: tuple[int, int]) -> tuple[int, int]:
        return self.net.network_size(size_hw)

    def init_state(self) -> None:
        return None

    def step(self, left, right, state, calib, T_world_cam) -> tuple[MethodOutput, None]:
        return MethodOutput(np.full(left.shape[:2], 3.0, np.float32), {}), None

    def describe(self) -> dict[str, Any]:
        return self.net.describe()


def test_a_net_scale_giving_the_network_input_auto_gave_is_the_run_s_own(stereo_sequence, tmp_path, monkeypatch):
    """``--resume --net-scale 2`` of a run whose ``auto`` made the same network input was refused:
    "method.options.net_scale differs"."""
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    register_method("scaled", _Scaled, "test method", options=("net_scale",))
    seq, out = stereo_sequence, tmp_path / "o"
    options = dict(method="scaled", max_disp=None)
    run_sequence(_config(seq, out, **options))
    recorded = _settings(out)
    assert recorded["method"]["network_size"] == [96, 128] and recorded["method"]["description"]["net_scale"] == "auto"
    result = run_sequence(_config(seq, out, method_options={"net_scale": "2"}, resume=True, **options))
    assert (result.written, result.unchanged) == ([], True)
    (out / "disp" / "000001.png").unlink()
    assert run_sequence(_config(seq, out, method_options={"net_scale": "2"}, resume=True, **options)).written == [1]
    assert _settings(out) == recorded
    with pytest.raises(InputError) as caught:  # 96x72: another network input
        run_sequence(_config(seq, out, method_options={"net_scale": "1.5"}, resume=True, **options))
    assert str(caught.value) == (f"--resume: {out / 'run.json'} was made with other options: --net-scale auto then "
                                 f"1.5; {_FRESH}")


# ---------------------------------------------------------------- 2. a complete run resumed so writes nothing


def test_a_complete_run_resumed_with_its_defaults_spelled_out_writes_nothing(stereo_sequence, tmp_path):
    """``--block-size 5``, ``--max-disp 128`` (and ``--colormap turbo``, ``--format npy,png``) rewrote
    run.json and report.md, and changed the options recorded."""
    seq, out = stereo_sequence, tmp_path / "o"
    assert _cli(seq, out, "--format", "png,npy").exit_code == 0
    before = _state(out)
    for options in (["--format", "png,npy", "--block-size", "5"], ["--format", "png,npy", "--max-disp", "128"],
                    ["--format", "png,npy", "--colormap", "turbo"],
                    ["--format", "npy,png", "--block-size", "5", "--max-disp", "128", "--end", "4"]):
        result = _cli(seq, out, "--resume", *options)
        assert result.exit_code == 0, result.output
        assert f"run.json:  {out / 'run.json'} (unchanged: the run was complete)" in result.output, options
        assert _state(out) == before, options
    assert _settings(out)["method"]["options"] == {}


def test_a_tcstereo_run_resumed_with_its_defaults_spelled_out_keeps_its_record(stereo_sequence, tmp_path,
                                                                               tiny_weights):
    """After ``--iters 5`` then ``--device cpu`` the run's options were ``{'device': 'cpu'}``; a complete
    run resumed so rewrote run.json and report.md."""
    seq, out = stereo_sequence, tmp_path / "o"
    given = {"weights": tiny_weights, "precision": "fp32"}
    net = dict(method="tcstereo", max_disp=None, video=True, end=1)
    run_sequence(_config(seq, out, method_options=given, **net))
    recorded, before = _settings(out), _state(out)
    chosen = recorded["method"]["description"]["device"]  # what auto chose here
    for spelled in ({"iters": 5}, {"device": chosen}, {"iters": 5, "device": chosen, "net_scale": "1"}):
        result = run_sequence(_config(seq, out, method_options={**given, **spelled}, resume=True, **net))
        assert (result.written, result.unchanged) == ([], True), spelled
        assert _state(out) == before, spelled
    (out / "disp" / "000000.png").unlink()  # a frame to write: the record is written, as the run gave it
    spelled = {"iters": 5, "device": chosen, "net_scale": "1"}
    assert run_sequence(_config(seq, out, method_options={**given, **spelled}, resume=True, **net)).written == [0]
    assert _settings(out) == recorded
    assert recorded["method"]["options"] == {"weights": str(tiny_weights), "precision": "fp32"}


# ---------------------------------------------------------------- 3. every option that differs, as typed


def test_a_resume_with_other_options_names_each_as_typed_with_both_values(stereo_sequence, tmp_path):
    """It named one internal key (``outputs.depth differs: False then, True now``,
    ``method.options.block_size differs`` without values), of several that differ."""
    seq, out = stereo_sequence, tmp_path / "o"
    assert _cli(seq, out, "--format", "png,npy", "--no-video").exit_code == 0
    result = _cli(seq, out, "--resume", "--format", "png,npy,pfm", "--depth", "--block-size", "7", "--end", "2")
    assert result.exit_code == 1
    assert result.output == (f"Error: --resume: {out / 'run.json'} was made with other options: --end 4 then 2, "
                             "--block-size 5 then 7, --format png,npy then png,npy,pfm, --depth (off then, on now); "
                             f"{_FRESH}\n")
    assert _cli(seq, out, "--resume", "--format", "png,npy", "--no-video").exit_code == 0  # nothing else differs


def test_options_that_differ_are_named_without_the_settings_they_make(stereo_sequence, tmp_path):
    """``--stride`` changes the frame count, ``--scale`` the size and calibration, ``--ply`` the clouds'
    step: only the options are named; a flag of the method with both values."""
    seq, out = stereo_sequence, tmp_path / "o"
    run_sequence(_config(seq, out))
    with pytest.raises(InputError) as caught:
        run_sequence(_config(seq, out, stride=2, scale=2.0, ply=True, method_options={"fill": True}, resume=True))
    assert str(caught.value) == (f"--resume: {out / 'run.json'} was made with other options: --stride 1 then 2, "
                                 f"--scale 1 then 2, --fill (off then, on now), --ply (off then, on now); {_FRESH}")


# ---------------------------------------------------------------- 4. --overwrite: what stays in the frame folders


def test_overwrite_names_what_it_leaves_in_the_run_s_frame_folders(stereo_sequence, tmp_path):
    """``notes.txt`` was named, ``disp/extra.txt`` left without a word."""
    seq, out = stereo_sequence, tmp_path / "o"
    run_sequence(_config(seq, out))
    (out / "notes.txt").write_text("mine")
    (out / "disp" / "extra.txt").write_text("mine too")
    said: list[str] = []
    run_sequence(_config(seq, out, end=2, overwrite=True), warn=said.append)
    expected = (f"--overwrite removed the earlier run's files from {out}, and left 2 other names there that it did not "
                "write (disp/extra.txt, notes.txt): remove any made from that run (a fused cloud, an exported video, "
                "an eval report), which the new run's files do not match")
    assert said == [expected]
    assert (out / "disp" / "extra.txt").read_text() == "mine too"
    assert sorted(p.name for p in (out / "disp").iterdir()) == ["000000.png", "000001.png", "extra.txt"]


def test_overwrite_names_a_few_of_many_left_files_and_counts_them_all(stereo_sequence, tmp_path):
    seq, out = stereo_sequence, tmp_path / "o"
    run_sequence(_config(seq, out, depth=True))
    for i in range(1000):
        (out / "depth" / f"x{i:04d}.txt").write_text("")
    (out / "disp" / ".hidden").write_text("")
    said: list[str] = []
    run_sequence(_config(seq, out, overwrite=True), warn=said.append)
    left = [name for name in others_left(out) if name.startswith("depth/")]  # the new run writes no depth
    assert (len(left), left[:2], left[-1]) == (1000, ["depth/x0000.txt", "depth/x0001.txt"], "depth/x0999.txt")
    assert said == [f"--overwrite removed the earlier run's files from {out}, and left 1000 other names there that it "
                    "did not write (depth/x0000.txt, depth/x0001.txt, depth/x0002.txt, depth/x0003.txt, "
                    "depth/x0004.txt, depth/x0005.txt, ...): remove any made from that run (a fused cloud, an "
                    "exported video, an eval report), which the new run's files do not match"]
