"""``tcstereo info`` and the help text of every command."""

from __future__ import annotations

import importlib.util
import json

import pytest
from click.testing import CliRunner

from tcstereo_cli import __version__
from tcstereo_cli.cli.main import COMMANDS, cli


def test_info_lists_versions_device_and_methods():
    result = CliRunner().invoke(cli, ["info"])
    assert result.exit_code == 0, result.output
    assert f"tcstereo {__version__}" in result.output
    assert "opencv" in result.output and "torch" in result.output
    assert "device: " in result.output
    assert "  sgbm" in result.output and "  tcstereo" in result.output
    assert "default weights:" in result.output


def test_info_says_whether_ros_bags_can_be_read(monkeypatch):
    from importlib import metadata

    from tcstereo_cli import pipeline

    real = metadata.version
    installed = real("rosbags")  # the test extra installs it
    assert f"ROS bags: readable (rosbags {installed})" in CliRunner().invoke(cli, ["info"]).output

    def without_rosbags(name: str) -> str:
        if name == "rosbags":
            raise metadata.PackageNotFoundError(name)
        return real(name)

    monkeypatch.setattr(pipeline.metadata, "version", without_rosbags)
    assert "ROS bags: not readable: pip install 'tcstereo[ros]'" in CliRunner().invoke(cli, ["info"]).output


@pytest.mark.parametrize("fast_bf16, line", [
    (True, "--precision auto: bf16 (this CPU has bf16 matrix units: AMX or AVX-512-BF16)"),
    (False, "--precision auto: fp32 (this CPU has no bf16 matrix units, AMX or AVX-512-BF16, so bf16 would be slower)"),
])
def test_info_says_which_precision_auto_picks_on_this_cpu(monkeypatch, fast_bf16, line):
    from tcstereo_cli.model import predictor

    monkeypatch.setattr(predictor, "cpu_has_fast_bf16", lambda: fast_bf16)
    monkeypatch.setattr(predictor.torch.cuda, "is_available", lambda: False)
    result = CliRunner().invoke(cli, ["info"])
    assert result.exit_code == 0, result.output
    assert line in result.output.splitlines()
    device = json.loads(CliRunner().invoke(cli, ["info", "--json"]).output)["device"]
    assert device["auto_precision"] == line.split()[2] and device["cpu_fast_bf16"] is fast_bf16


def test_info_json_is_machine_readable():
    result = CliRunner().invoke(cli, ["info", "--json"])
    assert result.exit_code == 0, result.output
    info = json.loads(result.output)
    assert info["versions"]["tcstereo"] == __version__
    assert info["methods"]["sgbm"]["available"] is True
    assert info["default_method"] in info["methods"]
    assert info["device"]["device"] in ("cpu", "cuda")


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_command_has_help_text(name):
    module = COMMANDS[name].split(":")[0]
    if importlib.util.find_spec(module) is None:
        pytest.skip(f"{module} is not written yet")
    result = CliRunner().invoke(cli, [name, "--help"])
    assert result.exit_code == 0, result.output
    assert f"Usage: cli {name}" in result.output or f"Usage: tcstereo {name}" in result.output
    body = result.output.split("Options:")[0]
    assert len(body.strip().splitlines()) >= 2  # a description besides the usage line


def test_group_help_lists_the_commands():
    missing = [m for m in (t.split(":")[0] for t in COMMANDS.values()) if importlib.util.find_spec(m) is None]
    if missing:
        pytest.skip(f"the group help loads every command module; not written yet: {', '.join(missing)}")
    result = CliRunner().invoke(cli, ["--help"])
    assert result.exit_code == 0
    for name in ("run", "export-video", "info"):
        assert name in result.output


def test_info_writes_weight_lineage_by_hash_prefix_and_steps():
    from tcstereo_cli.cli.info import _weights_field

    averaged = [{"path": "a.pt", "sha256": "0d67963b" + "0" * 56, "total_steps": 12400, "weight": 0.5},
                {"path": "b.pt", "sha256": "fc07f511" + "1" * 56, "total_steps": 13500, "weight": 0.5}]
    assert _weights_field("averaged", averaged) == "0.5 x 0d67963b (12400 steps) + 0.5 x fc07f511 (13500 steps)"
    assert _weights_field("init", {"sha256": "79aca32b" + "2" * 56, "steps": 11200}) == "79aca32b (11200 steps)"
    assert _weights_field("init", None) is None and _weights_field("steps", 7) == 7
    assert _weights_field("steps", 0, averaged=True) == "0 (no training of its own: an average of trained weights)"
    assert _weights_field("steps", 0) == 0
