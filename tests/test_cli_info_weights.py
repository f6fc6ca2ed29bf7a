"""``tcstereo info --weights PATH``: a trained model described as the shipped weights are
(``info --weights runs/ft/model_fp16.pt`` said "No such option"), and one line for what is no
weights file."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
import torch
from click.testing import CliRunner

from test_train_data import _fake_sequence
from test_train_loop import _config
from tcstereo_cli.cli.main import cli
from tcstereo_cli.train.loop import train

PASS = "pass the model_fp16.pt (or model.pt) of a tcstereo train run, or no --weights for the shipped ones"


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """``(parent, fine-tuned)``: a 1-step run of the tiny network and a 1-step fine-tuning of it."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("info_weights")
    _fake_sequence(root / "seq", 4)
    parent, child = root / "base", root / "ft"
    train(_config(root / "seq", steps=1), parent, quiet=True, command="tcstereo train --out base")
    train(_config(root / "seq", steps=1, init_weights=str(parent / "model_fp16.pt")), child, quiet=True,
          command="tcstereo train --out ft --init base/model_fp16.pt")
    torch.set_num_threads(threads)
    return parent, child


def _info(*args: str):  # noqa: ANN202
    return CliRunner().invoke(cli, ["info", *args])


def _weights_line(output: str) -> str:
    return next(line for line in output.splitlines() if line.startswith("weights: "))


def test_info_describes_trained_weights_as_the_shipped_ones(runs: tuple[Path, Path]) -> None:
    parent, child = runs
    weights = child / "model_fp16.pt"
    meta = json.loads((child / "model_fp16.json").read_text())
    parent_sha = json.loads((parent / "model_fp16.json").read_text())["sha256"]
    res = _info("--weights", str(weights))
    assert res.exit_code == 0, res.output
    assert "default weights:" not in res.output
    assert _weights_line(res.output) == (
        f"weights: path={weights}, preset=fast, net_width=640, tensor sha256={meta['sha256']} (verified), "
        f"file sha256={hashlib.sha256(weights.read_bytes()).hexdigest()}, storage dtype=float16, "
        f"size_bytes={weights.stat().st_size}, steps=1, total_steps=2, "
        f"init={parent_sha[:8]} (1 step) from {parent / 'model_fp16.pt'}, "
        f"recipe=tcstereo train --out ft --init base/model_fp16.pt")
    described = json.loads(_info("--weights", str(weights), "--json").output)
    assert "default_weights" not in described
    w = described["weights"]
    assert w["sha256"] == meta["sha256"] and w["sha256_ok"] is True and w["dtype"] == "float16"
    assert w["init"]["sha256"] == parent_sha and w["steps"] == 1 and w["total_steps"] == 2
    full = json.loads(_info("--weights", str(child / "model.pt"), "--json").output)["weights"]
    assert full["dtype"] == "float32" and full["sha256_ok"] is True and full["preset"] == "fast"


def test_info_checks_the_hash_of_a_weights_file_as_run_does(runs: tuple[Path, Path], tmp_path: Path) -> None:
    from tcstereo_cli.errors import CheckpointError
    from tcstereo_cli.model.weights import load_checkpoint

    checkpoint = torch.load(runs[1] / "model_fp16.pt", weights_only=True)
    first = sorted(checkpoint["state_dict"])[0]
    checkpoint["state_dict"][first] = checkpoint["state_dict"][first] + 1
    tampered = tmp_path / "model_fp16.pt"
    torch.save(checkpoint, tampered)
    with pytest.raises(CheckpointError, match="weights hash mismatch"):
        load_checkpoint(tampered)
    res = _info("--weights", str(tampered))
    assert res.exit_code == 1
    assert f"tensor sha256={checkpoint['sha256']} (MISMATCH: the tensors do not hash to it)" in _weights_line(res.output)
    assert res.output.endswith(f"Error: {tampered}: weights hash mismatch (file corrupted or edited); "
                               "tcstereo run refuses them\n")
    res = _info("--weights", str(tampered), "--json")
    assert res.exit_code == 1 and json.loads(res.stdout)["weights"]["sha256_ok"] is False


def test_info_says_in_one_line_what_is_no_weights_file_and_what_to_pass(runs: tuple[Path, Path],
                                                                         tmp_path: Path) -> None:
    _, run = runs
    state = run / "checkpoints" / "last.pt"
    (tmp_path / "notes.txt").write_text("not weights\n")
    torch.save({"fnet.conv1.weight": torch.zeros(1)}, tmp_path / "official.pth")
    cases = {
        run / "missing.pt": f"no such file; {PASS}",
        run: f"a folder, not a weights file; pass {run / 'model_fp16.pt'}",
        tmp_path: f"a folder, not a weights file; {PASS}",
        state: f"a training state (for tcstereo train --resume), not model weights; use {run / 'model_fp16.pt'} or "
               f"{run / 'model.pt'}",
        run / "model_fp16.json": f"not a checkpoint (torch cannot read it); pass {run / 'model_fp16.pt'}",
        tmp_path / "notes.txt": f"not a checkpoint (torch cannot read it); {PASS}",
        tmp_path / "official.pth": "a PyTorch file, not a tcstereo checkpoint (it records no preset, recipe or hash; "
                                   f"tcstereo run --weights still takes the authors' weights); {PASS}",
    }
    for path, what in cases.items():
        for json_flag in ((), ("--json",)):
            res = _info("--weights", str(path), *json_flag)
            assert res.exit_code == 1, (path, res.output)
            assert res.output == f"Error: {path}: {what}\n", path
