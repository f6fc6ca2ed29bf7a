"""``tcstereo train --resume`` of a finished run at its own ``--steps``: as ``tcstereo run
--resume`` of a complete run, it exits 0, writes nothing and says so in one line (it exited 1
with "the training run is complete (step 2 of 2)"); a larger ``--steps`` continues the run."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import torch
from click.testing import CliRunner

from test_train_data import _fake_sequence
from test_train_loop import _config
from tcstereo_cli.cli.main import cli
from tcstereo_cli.train.loop import train

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture()
def finished_run(tmp_path: Path) -> Path:
    """A finished 2-step run of the tiny network (with a moving average and validation, so
    that every file a run writes is there)."""
    _fake_sequence(tmp_path / "seq", 4)
    out = tmp_path / "run"
    train(_config(tmp_path / "seq", steps=2, ema=0.5, val_presets=("easy",), val_clips=1, val_frames=2,
                  val_size=(32, 64)), out, quiet=True)
    return out


def _files(out: Path) -> dict[str, tuple[bytes, int]]:
    """Every file under ``out``: its bytes and modification time."""
    return {str(p.relative_to(out)): (p.read_bytes(), p.stat().st_mtime_ns)
            for p in sorted(out.rglob("*")) if p.is_file()}


def _train(*args: str):  # noqa: ANN202
    return CliRunner().invoke(cli, ["train", *args])


def test_a_finished_run_resumed_at_its_own_steps_exits_0_and_writes_nothing(finished_run: Path) -> None:
    before = _files(finished_run)
    assert {"checkpoints/last.pt", "model_fp16.pt", "ema/model_fp16.pt", "train.csv", "val.csv", "log.jsonl",
            "curves.png", "config.json", "summary.json"} <= set(before)
    line = (f"{finished_run}: the training run is complete (step 2 of 2); nothing was done "
            "(--resume --steps N continues it to step N)\n")
    for args in (["--steps", "2"], [], ["--device", "cpu", "--quiet"]):
        res = _train("--out", str(finished_run), "--resume", *args)
        assert (res.exit_code, res.output) == (0, line), res.output
        assert _files(finished_run) == before


def test_the_library_reports_the_finished_run_unchanged(finished_run: Path) -> None:
    before = _files(finished_run)
    saved = json.loads((finished_run / "summary.json").read_text())
    cfg = _config(finished_run.parent / "seq", steps=2, ema=0.5, val_presets=("easy",), val_clips=1, val_frames=2,
                  val_size=(32, 64))
    result = train(cfg, finished_run, resume=True, quiet=True)
    assert result.unchanged and not result.interrupted and result.step == 2 and result.steps_per_s == 0.0
    assert result.weights == {k: Path(v) for k, v in saved["weights"].items()}
    assert result.last_train == saved["last_train"] and result.last_val == saved["last_val"]
    state = torch.load(finished_run / "checkpoints" / "last.pt", weights_only=False)["model"]
    assert all(torch.equal(v, state[k]) for k, v in result.model.state_dict().items())
    assert _files(finished_run) == before


def test_a_larger_steps_still_continues_the_finished_run(finished_run: Path) -> None:
    before = _files(finished_run)
    res = _train("--out", str(finished_run), "--resume", "--steps", "3", "--quiet")
    assert res.exit_code == 0, res.output
    assert res.output.startswith("step 3/3  (") and f"model_fp16: {finished_run / 'model_fp16.pt'}\n" in res.output
    with open(finished_run / "train.csv", newline="") as f:
        assert [r["step"] for r in csv.DictReader(f)] == ["1", "2", "3"]
    after = _files(finished_run)
    for name in ("checkpoints/last.pt", "model_fp16.pt", "model_fp16.json", "ema/model_fp16.pt", "summary.json"):
        assert after[name][0] != before[name][0], name
