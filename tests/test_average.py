"""Weight averaging (model soups): values worked out by hand, lineage, and refusals."""

import json

import pytest
import torch

from tcstereo_cli.errors import CheckpointError
from tcstereo_cli.model.registry import get_config
from tcstereo_cli.model.tcstereo import TCStereo
from tcstereo_cli.model.weights import load_checkpoint, save_checkpoint
from tcstereo_cli.train.average import average_checkpoints, average_state_dicts, main


def test_weighted_mean_of_floats_and_integers_kept() -> None:
    a = {"w": torch.tensor([1.0, 2.0]), "n": torch.tensor(3)}
    b = {"w": torch.tensor([3.0, -2.0]), "n": torch.tensor(3)}
    out = average_state_dicts([a, b], [0.25, 0.75])
    # 0.25 * 1 + 0.75 * 3 = 2.5; 0.25 * 2 + 0.75 * -2 = -1
    assert torch.equal(out["w"], torch.tensor([2.5, -1.0])) and out["w"].dtype == torch.float32
    assert int(out["n"]) == 3


@pytest.mark.parametrize(
    "b, weights, message",
    [
        ({"w": torch.zeros(2), "n": torch.tensor(4)}, [0.5, 0.5], "non-floating"),
        ({"w": torch.zeros(3), "n": torch.tensor(3)}, [0.5, 0.5], "shapes differ"),
        ({"v": torch.zeros(2), "n": torch.tensor(3)}, [0.5, 0.5], "other tensors"),
        ({"w": torch.zeros(2), "n": torch.tensor(3)}, [0.5, 0.6], "sum to 1"),
        ({"w": torch.zeros(2), "n": torch.tensor(3)}, [1.5, -0.5], ">= 0"),
    ],
)
def test_refuses_what_cannot_be_averaged(b, weights, message) -> None:
    a = {"w": torch.zeros(2), "n": torch.tensor(3)}
    with pytest.raises(CheckpointError, match=message):
        average_state_dicts([a, b], weights)


def _checkpoint(path, seed: int, total_steps: int, preset: str = "fast") -> TCStereo:
    torch.manual_seed(seed)
    model = TCStereo(get_config(preset))
    save_checkpoint(path, model, preset, {"steps": 3, "total_steps": total_steps})
    return model


def test_average_checkpoints_writes_the_mean_and_its_lineage(tmp_path) -> None:
    ma = _checkpoint(tmp_path / "a.pt", 0, 100)
    mb = _checkpoint(tmp_path / "b.pt", 1, 130)
    result = average_checkpoints([tmp_path / "a.pt", tmp_path / "b.pt"], tmp_path / "soup", command="cmd")
    model, meta = load_checkpoint(result["files"]["model"])
    sa, sb, s = ma.state_dict(), mb.state_dict(), model.state_dict()
    name = next(k for k in s if s[k].is_floating_point() and s[k].numel() > 10)
    assert torch.allclose(s[name], (sa[name] + sb[name]) / 2, atol=1e-7)
    assert not torch.allclose(s[name], sa[name])  # a real mean, not a copy of the first
    sidecar = json.loads((tmp_path / "soup" / "model_fp16.json").read_text())
    assert sidecar["sha256"] == result["sha256"] == load_checkpoint(result["files"]["model_fp16"])[1]["sha256"]
    # the sources share their history: the count is the largest, not the sum
    assert sidecar["total_steps"] == 130 and sidecar["steps"] == 0 and sidecar["recipe"]["command"] == "cmd"
    shas = [load_checkpoint(tmp_path / n)[1]["sha256"] for n in ("a.pt", "b.pt")]
    assert [e["sha256"] for e in sidecar["averaged"]] == shas
    assert [e["weight"] for e in sidecar["averaged"]] == [0.5, 0.5] and meta["preset"] == "fast"


def test_average_refuses_different_presets(tmp_path) -> None:
    _checkpoint(tmp_path / "a.pt", 0, 1)
    _checkpoint(tmp_path / "b.pt", 0, 1, preset="raft_baseline")
    with pytest.raises(CheckpointError, match="differ"):
        average_checkpoints([tmp_path / "a.pt", tmp_path / "b.pt"], tmp_path / "soup")
    assert not (tmp_path / "soup").exists()  # nothing written


def test_command_line_reports_a_missing_file_in_one_line(tmp_path, capsys) -> None:
    _checkpoint(tmp_path / "a.pt", 0, 1)
    assert main([str(tmp_path / "soup"), str(tmp_path / "a.pt"), str(tmp_path / "nope.pt")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "nope.pt" in err and "not found" in err
