"""scripts/poses_auto_table.py: ``--help`` printed an empty table (it took ``--help`` for the
folder), no argument raised an IndexError and a missing folder printed an empty table too."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "poses_auto_table.py"
sys.path.insert(0, str(SCRIPT.parent))

import poses_auto_table  # noqa: E402


def test_help_is_help_and_not_a_table() -> None:
    res = subprocess.run([sys.executable, str(SCRIPT), "--help"], capture_output=True, text=True, check=False)
    assert res.returncode == 0 and res.stderr == ""
    assert res.stdout.startswith("usage: poses_auto_table.py [-h] OUT\n")
    assert "Print the Markdown table of scripts/poses_auto_many.sh OUT" in res.stdout and "| sequence" not in res.stdout


def test_a_missing_or_wrong_folder_is_refused_in_one_line(tmp_path: Path, capsys, monkeypatch) -> None:
    monkeypatch.setattr(sys, "argv", [str(SCRIPT)])  # argparse's name of the program
    cases = [(tmp_path / "nope", 2, f"{tmp_path / 'nope'}: no such folder"),
             (SCRIPT, 2, f"{SCRIPT}: not a folder"),
             (tmp_path, 1, f"{tmp_path}: no eval-*-auto.json in it (made by bash scripts/poses_auto_many.sh "
                           f"{tmp_path})")]
    for out, code, message in cases:
        with pytest.raises(SystemExit) as exc:
            poses_auto_table.main([str(out)])
        captured = capsys.readouterr()
        assert exc.value.code == code and captured.out == ""
        assert captured.err == f"poses_auto_table.py: error: {message}\n"
    with pytest.raises(SystemExit) as exc:
        poses_auto_table.main([])
    assert exc.value.code == 2 and "error: the following arguments are required: OUT" in capsys.readouterr().err


def test_a_results_folder_gives_its_table(tmp_path: Path, capsys) -> None:
    def evaluation(epe: float, dd: float) -> dict:
        return {"summary": {"accuracy": {"all": {"epe": epe}}, "temporal": {"all": {"abs_dd": dd}}},
                "trajectory": {"rpe": {"trans_pct": 0.93, "rot_deg_per_m": 0.119, "distance_m": 0.48}}}

    (tmp_path / "eval-easy-1-auto.json").write_text(json.dumps(evaluation(2.005, 0.540)))
    (tmp_path / "eval-easy-1-true.json").write_text(json.dumps(evaluation(2.007, 0.540)))
    (tmp_path / "run-easy-1-auto").mkdir()
    (tmp_path / "run-easy-1-auto" / "run.json").write_text(json.dumps(
        {"per_frame": [{"pose_ms": 0.0}, {"pose_ms": 80.0}, {"pose_ms": 90.0}], "poses": {"direct": [3]}}))
    assert poses_auto_table.main([str(tmp_path)]) == 0
    assert capsys.readouterr().out.splitlines()[2] == (
        "| easy-1 (0.48 m) | 0 (1) | 0.93 % | 0.119 deg/m | 2.005 / 2.007 | 0.540 / 0.540 | 85.0 | yes |")
