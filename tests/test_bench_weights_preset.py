"""``tcstereo bench``: a checkpoint of another network than the rows name is refused before anything runs.

An auditor's ``--raft-weights`` file of the ``fast`` TC-Stereo net ran as "RAFT-Stereo baseline (N=5)"
(3.3 GFLOP/frame instead of the baseline's 11.9), and a ``raft_baseline`` file given as ``--weights``
ran as "TC-Stereo (temporal, true poses)": rows with one network's name and another's numbers.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from tcstereo_cli.bench import BenchConfig, check_weights, run_bench
from tcstereo_cli.cli.main import cli
from tcstereo_cli.errors import CheckpointError

#: the narrow test network (tests/test_bench.py's TINY), here with the method switches set per checkpoint
TINY = {"hidden_dims": (16,), "n_gru_layers": 1, "encoder_dims": (8, 8, 16), "feature_dim": 16, "motion_dim": 16,
        "grad_context_dim": 8, "completion_dim": 8, "n_downsample": 3, "corr_levels": 2}
ALL_OFF = {"temporal": False, "state_fusion": False, "tdc": False, "dual_space": False}
#: checkpoint name -> (recorded preset, switches): every component, none, and two partial ablations
CHECKPOINTS: dict[str, tuple[str, dict[str, bool]]] = {
    "tc": ("tiny", {}),
    "baseline": ("tiny_baseline", ALL_OFF),
    "no-dual": ("tiny_no_dual", {"dual_space": False}),  # as ablation_E: not TC-Stereo
    "temporal-only": ("tiny_temporal", {**ALL_OFF, "temporal": True}),  # as ablation_C: not the baseline
}
NEEDS_TC = ("--weights needs a TC-Stereo network, {} (presets official, fast, ablation_G, ablation_H)")
NEEDS_BASE = ("--raft-weights needs the RAFT-Stereo-style baseline, {} (presets raft_baseline, ablation_A, "
              "ablation_B)")


@pytest.fixture(scope="module")
def tiny_weights(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Tiny checkpoints in our format (:data:`CHECKPOINTS`), by name."""
    import torch

    from tcstereo_cli.model.config import ModelConfig
    from tcstereo_cli.model.tcstereo import TCStereo
    from tcstereo_cli.model.weights import save_checkpoint

    folder = tmp_path_factory.mktemp("weights")
    paths = {}
    for name, (preset, switches) in CHECKPOINTS.items():
        torch.manual_seed(0)
        paths[name] = folder / f"{name}.pt"
        save_checkpoint(paths[name], TCStereo(ModelConfig(**TINY, **switches)), preset)
    return paths


def _refusal(option: str, name: str, weights: dict[str, Path]) -> str:
    """What the refusal of checkpoint ``name`` given as ``option`` says, whole."""
    path, preset = weights[name], CHECKPOINTS[name][0]
    every = "temporal, state_fusion, tdc and dual_space"
    lines = {
        ("--raft-weights", "tc"): f"preset {preset!r} has {every} on; " + NEEDS_BASE.format("all four off")
                                  + ": give this file as --weights",
        ("--weights", "baseline"): f"preset {preset!r} has {every} off; " + NEEDS_TC.format("all four on")
                                   + ": give this file as --raft-weights",
        ("--weights", "no-dual"): f"preset {preset!r} has dual_space off; " + NEEDS_TC.format(f"with {every} all on"),
        ("--weights", "temporal-only"): (f"preset {preset!r} has state_fusion, tdc and dual_space off; "
                                         + NEEDS_TC.format(f"with {every} all on")),
        ("--raft-weights", "temporal-only"): (f"preset {preset!r} has temporal on; "
                                              + NEEDS_BASE.format(f"with {every} all off")),
        ("--raft-weights", "no-dual"): (f"preset {preset!r} has temporal, state_fusion and tdc on; "
                                        + NEEDS_BASE.format(f"with {every} all off")),
    }
    return f"{option} {path}: {lines[option, name]}"


@pytest.mark.parametrize(("option", "name"), [
    ("--raft-weights", "tc"), ("--weights", "baseline"), ("--weights", "no-dual"), ("--weights", "temporal-only"),
    ("--raft-weights", "temporal-only"), ("--raft-weights", "no-dual"),
])
def test_a_checkpoint_of_another_network_than_its_rows_name_is_refused_before_anything_runs(
        option: str, name: str, tmp_path: Path, tiny_weights: dict[str, Path]) -> None:
    """It ran, and its rows were labelled with the network the option is for."""
    methods = ("raft-n5", "sgbm") if option == "--raft-weights" else ("tcstereo", "tcstereo-single", "sgbm")
    field = "raft_weights" if option == "--raft-weights" else "weights"
    out = tmp_path / "out"
    config = BenchConfig(out_dir=out, methods=methods, frames=2, size=(64, 48), device="cpu", quick=True,
                         **{field: tiny_weights[name]})
    with pytest.raises(CheckpointError) as err:
        run_bench(config)
    assert str(err.value) == _refusal(option, name, tiny_weights)
    assert not out.exists()  # no sequence generated, no method run, nothing written


def test_the_cli_refuses_the_auditors_swapped_checkpoints_in_one_line(tmp_path: Path,
                                                                       tiny_weights: dict[str, Path]) -> None:
    base = ["bench", "--quick", "--size", "64x48", "--frames", "2", "--device", "cpu", "-q"]
    for extra, line in (
            (["--methods", "raft-n5", "--raft-weights", str(tiny_weights["tc"])],
             _refusal("--raft-weights", "tc", tiny_weights)),
            (["--methods", "tcstereo", "--weights", str(tiny_weights["baseline"])],
             _refusal("--weights", "baseline", tiny_weights))):
        out = tmp_path / "out"
        res = CliRunner().invoke(cli, [*base, *extra, "-o", str(out)])
        assert (res.exit_code, res.output) == (1, f"Error: {line}\n"), res.output
        assert not out.exists()


def test_each_option_takes_its_own_network_and_the_baseline_rows_run_the_one_given(
        tmp_path: Path, tiny_weights: dict[str, Path]) -> None:
    """A TC-Stereo checkpoint as --weights and an all-off one as --raft-weights pass the check (the
    width of the layers is the checkpoint's, as the ``fast`` preset narrows TC-Stereo); the baseline
    row runs the network of the file given, under the baseline's label."""
    check_weights(BenchConfig(out_dir=tmp_path / "unused", methods=("tcstereo", "raft-n5"),
                              weights=tiny_weights["tc"], raft_weights=tiny_weights["baseline"]))
    assert not (tmp_path / "unused").exists()
    out = tmp_path / "out"
    res = CliRunner().invoke(cli, ["bench", "--quick", "--size", "64x48", "--frames", "2", "--methods", "raft-n5",
                                   "--device", "cpu", "--raft-weights",
                                   str(tiny_weights["baseline"]), "-o", str(out), "-q"])
    assert res.exit_code == 0, res.output
    rows = json.loads((out / "results.json").read_text())["results"]
    assert {(r["label"], r["status"], r["describe"]["weights"]["preset"]) for r in rows} == {
        ("RAFT-Stereo baseline (N=5)", "ok", "tiny_baseline")}
