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


def _weights_line(output: str) -> str:
    """The ``default weights:`` line of ``tcstereo info``."""
    return next(line for line in output.splitlines() if line.startswith("default weights:"))


def _needs_default_weights() -> None:
    from tcstereo_cli.methods import tcstereo

    if not tcstereo.has_default_weights():
        pytest.skip("no default weights shipped")


def test_info_says_the_hash_is_the_tensors_and_the_weights_are_fp16_and_leaves_out_absent_fields():
    """info printed sha256=4109... (what sha256sum of the file is not), no storage dtype, and init=None."""
    import hashlib

    from tcstereo_cli.methods import tcstereo

    _needs_default_weights()
    result = CliRunner().invoke(cli, ["info"])
    assert result.exit_code == 0, result.output
    line = _weights_line(result.output)
    recorded = tcstereo._peek(tcstereo.DEFAULT_WEIGHTS)["sha256"]
    file_hash = hashlib.sha256(tcstereo.DEFAULT_WEIGHTS.read_bytes()).hexdigest()
    assert f", tensor sha256={recorded} (verified), file sha256={file_hash}, storage dtype=float16, " in line
    keys = [item.split("=")[0] for item in line.removeprefix("default weights: ").split(", ")]
    assert "None" not in line and "init" not in keys and "sha256" not in keys


def test_info_checks_the_tensor_hash_as_run_does(monkeypatch, tmp_path):
    """A tampered default.pt still showed its recorded hash, exit 0, while run refused it."""
    import torch

    from tcstereo_cli.errors import CheckpointError
    from tcstereo_cli.methods import tcstereo

    _needs_default_weights()
    checkpoint = torch.load(tcstereo.DEFAULT_WEIGHTS, weights_only=True)
    first = sorted(checkpoint["state_dict"])[0]
    checkpoint["state_dict"][first] = checkpoint["state_dict"][first] + 1
    tampered = tmp_path / "default.pt"
    torch.save(checkpoint, tampered)
    with pytest.raises(CheckpointError, match="weights hash mismatch"):
        tcstereo.create(weights=tampered)
    monkeypatch.setattr(tcstereo, "DEFAULT_WEIGHTS", tampered)
    result = CliRunner().invoke(cli, ["info"])
    assert result.exit_code == 1
    assert f"tensor sha256={checkpoint['sha256']} (MISMATCH: the tensors do not hash to it)" in _weights_line(result.output)
    assert result.output.endswith(f"Error: {tampered}: weights hash mismatch (file corrupted or edited); "
                                  "tcstereo run refuses them (pass --weights, or reinstall)\n")
    result = CliRunner().invoke(cli, ["info", "--json"])
    assert result.exit_code == 1 and "weights hash mismatch" in result.stderr
    assert json.loads(result.stdout)["default_weights"]["sha256_ok"] is False
