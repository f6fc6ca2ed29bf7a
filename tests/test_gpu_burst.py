"""scripts/gpu_burst.py: the step plan, and a burst whose steps run slower than its probe."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import pytest

from test_train_data import _fake_sequence

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import gpu_burst  # noqa: E402


def test_plan_steps_fits_the_rest_of_the_budget() -> None:
    assert gpu_burst.plan_steps(420, 40, 0.5, 30) == 700
    assert gpu_burst.plan_steps(420, 40.3, 0.5, 30) == 699
    assert gpu_burst.plan_steps(60, 50, 2.0, 30) == 1  # nothing left: still one step


def test_burst_stops_at_its_budget_and_returns_the_small_files(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    seq = tmp_path / "seq"
    _fake_sequence(seq, 3)
    # A probe a thousand times too optimistic: the plan cannot be kept, the deadline must stop it.
    monkeypatch.setattr(gpu_burst, "step_seconds", lambda *a, **k: ([1e-3] * 4, "fp32", None))
    out, work = tmp_path / "out", tmp_path / "work"
    report = gpu_burst.main([
        "--device", "cpu", "--budget-s", "8", "--reserve-s", "4", "--data", str(seq), "--batch", "1",
        "--frames", "1", "--crop", "32x64", "--init", "none", "--val-presets", "none", "--ema", "0.9",
        "--out", str(out), "--work", str(work),
    ])
    assert report["planned_steps"] > 3000
    assert report["stopped_at_budget"] is True
    done = report["steps_done"]
    assert 1 <= done < report["planned_steps"]
    assert sorted(p.name for p in out.iterdir()) == [
        "burst.json", "curves.png", "ema_model_fp16.json", "ema_model_fp16.pt", "model_fp16.json",
        "model_fp16.pt", "train.csv",
    ]
    trained = json.loads((out / "model_fp16.json").read_text())
    averaged = json.loads((out / "ema_model_fp16.json").read_text())
    assert trained["steps"] == averaged["steps"] == done
    assert averaged["ema_decay"] == 0.9 and "ema_decay" not in trained
    assert trained["recipe"]["config"]["steps"] == done  # the schedule was closed where it stopped
    with open(out / "train.csv") as f:
        assert [int(r["step"]) for r in csv.DictReader(f)] == list(range(1, done + 1))
    saved = json.loads((out / "burst.json").read_text())
    assert saved["steps_done"] == done and saved["machine"]["device"] == "cpu"
