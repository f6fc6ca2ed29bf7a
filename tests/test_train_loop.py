"""Training loop: schedule, exact resume after a stop, outputs, validation, the CLI."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from test_train_data import _fake_sequence
from tcstereo_cli.errors import InputError, OutputError
from tcstereo_cli.train.loop import TrainConfig, one_cycle_factor, train, validate

#: a network small enough to train a few steps in seconds
TINY_MODEL = {
    "hidden_dims": [16, 16], "n_gru_layers": 2, "n_downsample": 3, "encoder_dims": [16, 16, 24],
    "feature_dim": 32, "motion_dim": 16, "grad_context_dim": 8, "completion_dim": 16,
    "corr_levels": 2, "corr_radius": 2, "iters": 1,
}


def _config(data: Path, **kw) -> TrainConfig:
    base = dict(preset="fast", data=str(data), steps=4, batch=1, frames=2, crop=(32, 64), iters=1,
                precision="fp32", val_every=0, ckpt_every=0, val_presets=(), model_config=TINY_MODEL, seed=3)
    base.update(kw)
    return TrainConfig(**base)


@pytest.fixture(scope="module")
def seq_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("seqs") / "s0"
    _fake_sequence(d, 4)
    return d


def test_one_cycle_factor_matches_torch_onecycle() -> None:
    p = torch.nn.Parameter(torch.zeros(1))
    opt = torch.optim.SGD([p], lr=1.0)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=1.0, total_steps=200, pct_start=0.05,
                                                anneal_strategy="linear", cycle_momentum=False)
    for step in range(199):
        assert one_cycle_factor(step, 200, 0.05) == pytest.approx(opt.param_groups[0]["lr"], rel=1e-9, abs=1e-12)
        opt.step()
        sched.step()
    assert one_cycle_factor(0, 200, 0.05) == pytest.approx(1 / 25)
    assert one_cycle_factor(9, 200, 0.05) == pytest.approx(1.0)


@pytest.fixture(scope="module")
def straight_run(tmp_path_factory: pytest.TempPathFactory, seq_dir: Path) -> tuple[Path, object]:
    out = tmp_path_factory.mktemp("runs") / "a"
    return out, train(_config(seq_dir, ema=0.5), out, quiet=True, command="tcstereo train ...")


def test_stop_then_resume_equals_an_uninterrupted_run(tmp_path: Path, seq_dir: Path, straight_run) -> None:
    from tcstereo_cli.model.tcstereo import TCStereo

    cfg = _config(seq_dir, ema=0.5)
    out_a, straight = straight_run
    assert straight.step == 4 and not straight.interrupted

    # Ctrl-C during step 2: the loop finishes that step, writes the checkpoint and stops.
    first = train(cfg, tmp_path / "b", quiet=True,
                  on_step=lambda step, rec: os.kill(os.getpid(), signal.SIGINT) if step == 2 else None)
    assert first.interrupted and first.step == 2 and first.weights == {}
    assert (tmp_path / "b" / "checkpoints" / "last.pt").is_file()
    with pytest.raises(InputError, match=r"the run is at step 2, past --steps 1; --steps must be larger than 2 to "
                                         r"continue it, or --steps 2 to end it there and export its weights$"):
        train(_config(seq_dir, ema=0.5, steps=1), tmp_path / "b", resume=True, quiet=True)
    resumed = train(cfg, tmp_path / "b", resume=True, quiet=True)
    assert resumed.step == 4 and not resumed.interrupted

    a, b = straight.model.state_dict(), resumed.model.state_dict()
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)
    torch.manual_seed(cfg.seed)
    init = TCStereo(cfg.model_config_object()).state_dict()
    assert not all(torch.equal(a[k], init[k]) for k in a)  # training moved the weights

    # the moving average resumes exactly too, and lies between the start and the end
    from tcstereo_cli.model.weights import load_checkpoint

    ema_a = load_checkpoint(out_a / "ema" / "model.pt")[0].state_dict()
    ema_b = load_checkpoint(tmp_path / "b" / "ema" / "model.pt")[0].state_dict()
    assert all(torch.equal(ema_a[k], ema_b[k]) for k in ema_a)
    moved = [k for k in a if a[k].is_floating_point() and not torch.equal(a[k], init[k])]
    start_gap = sum(float((ema_a[k] - init[k]).abs().sum()) for k in moved)
    end_gap = sum(float((ema_a[k] - a[k]).abs().sum()) for k in moved)
    total = sum(float((a[k] - init[k]).abs().sum()) for k in moved)
    assert 0 < start_gap < total and 0 < end_gap < total

    rows_a = (out_a / "train.csv").read_text().splitlines()
    rows_b = (tmp_path / "b" / "train.csv").read_text().splitlines()
    assert len(rows_a) == 5  # header + 4 steps
    col = rows_a[0].split(",").index("loss")
    assert [r.split(",")[col] for r in rows_a[1:]] == [r.split(",")[col] for r in rows_b[1:]]
    assert len((tmp_path / "b" / "log.jsonl").read_text().splitlines()) == 4
    assert (tmp_path / "b" / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_bad_frame_mid_run_saves_the_last_step_and_the_resume_is_exact(
    tmp_path: Path, seq_dir: Path, straight_run
) -> None:
    """Every left image turns unreadable after step 2: the run stops with a one-line error
    that names the file and says the state of step 2 is saved; with the images back,
    --resume ends with the weights and the logged losses of the uninterrupted run."""
    import csv
    import re
    import shutil

    data = tmp_path / "seq"
    shutil.copytree(seq_dir, data)
    images = {f: f.read_bytes() for f in (data / "left").glob("*.png")}

    def spoil(step: int, record: dict) -> None:
        if step == 2:
            for f in images:
                f.write_bytes(b"not an image")

    cfg = _config(data, ema=0.5)
    run = tmp_path / "run"
    with pytest.raises(InputError) as caught:
        train(cfg, run, quiet=True, on_step=spoil)
    state = run / "checkpoints" / "last.pt"
    assert re.fullmatch(rf"{re.escape(str(data / 'left'))}/\d{{6}}\.png: cannot decode image \(frame \d\) "
                        rf"\(making the batch of step 3\); the training state of step 2 is saved in "
                        rf"{re.escape(str(state))}: fix the data, then continue with --resume", str(caught.value))
    assert torch.load(state, weights_only=True)["step"] == 2
    for f, content in images.items():
        f.write_bytes(content)
    resumed = train(cfg, run, resume=True, quiet=True)
    assert resumed.step == 4 and not resumed.interrupted
    a, b = straight_run[1].model.state_dict(), resumed.model.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)

    def losses(out: Path) -> list[str]:
        with open(out / "train.csv", newline="") as f:
            return [r["loss"] for r in csv.DictReader(f)]

    assert losses(run) == losses(straight_run[0])


def test_exported_weights_carry_preset_recipe_steps_and_hash(tmp_path: Path, seq_dir: Path, straight_run) -> None:
    from tcstereo_cli.model.weights import load_checkpoint

    out, result = straight_run
    meta = json.loads((out / "model_fp16.json").read_text())
    model, ck = load_checkpoint(result.weights["model_fp16"])
    assert ck["preset"] == "fast" and ck["sha256"] == meta["sha256"] and meta["steps"] == 4
    assert ck["extra"]["steps"] == 4 and ck["extra"]["recipe"]["command"] == "tcstereo train ..."
    assert ck["extra"]["recipe"]["config"]["crop"] == [32, 64] and "ema_decay" not in ck["extra"]
    ema_meta = json.loads((out / "ema" / "model_fp16.json").read_text())
    assert ema_meta["ema_decay"] == 0.5 and ema_meta["steps"] == 4 and ema_meta["sha256"] != meta["sha256"]
    assert result.weights["ema_model_fp16"] == out / "ema" / "model_fp16.pt"
    stored = torch.load(result.weights["model_fp16"], weights_only=True)["state_dict"]
    assert {v.dtype for v in stored.values() if v.is_floating_point()} == {torch.float16}
    trained = result.model.state_dict()
    for k, v in model.state_dict().items():  # fp16 copy = the trained weights rounded
        assert torch.allclose(v.float(), trained[k].float(), rtol=1e-3, atol=1e-3)
    with pytest.raises(OutputError, match="already holds a training run"):
        train(_config(seq_dir), out, quiet=True)
    with pytest.raises(InputError, match=r"^--resume: --batch 2, but the run was trained with 1; only --steps, "
                                         r"--val-every, --ckpt-every, --device and --quiet may change$"):
        train(_config(seq_dir, batch=2, ema=0.5), out, resume=True, quiet=True)
    with pytest.raises(InputError, match="no training state"):
        train(_config(seq_dir), tmp_path / "empty", resume=True, quiet=True)
    # resuming the finished run changes nothing: not its weights, not the recipe that made them
    before = {p: p.read_bytes() for p in (out / "model_fp16.json", out / "model_fp16.pt")}
    again = train(_config(seq_dir, ema=0.5), out, resume=True, quiet=True, command="tcstereo train --resume")
    assert again.unchanged and again.step == 4 and again.weights == result.weights
    # --steps below the finished step said "complete (step 4 of 2)"
    with pytest.raises(InputError, match=rf"^{out}: the run is at step 4, past --steps 2; --steps must be larger "
                                         r"than 4 to continue it$"):
        train(_config(seq_dir, ema=0.5, steps=2), out, resume=True, quiet=True)
    assert {p: p.read_bytes() for p in before} == before


def test_fine_tuning_records_what_it_started_from(tmp_path: Path, seq_dir: Path, straight_run) -> None:
    """A run with init_weights exports the init's hash and steps, also across a stop and resume."""
    out_a, _ = straight_run
    parent = json.loads((out_a / "model_fp16.json").read_text())
    assert parent["total_steps"] == 4 and parent["init"] is None
    cfg = _config(seq_dir, steps=3, init_weights=str(out_a / "model_fp16.pt"))
    first = train(cfg, tmp_path / "ft", quiet=True,
                  on_step=lambda step, rec: os.kill(os.getpid(), signal.SIGINT) if step == 1 else None)
    assert first.interrupted
    done = train(cfg, tmp_path / "ft", resume=True, quiet=True)
    meta = json.loads((tmp_path / "ft" / "model_fp16.json").read_text())
    assert done.step == 3 and meta["steps"] == 3 and meta["total_steps"] == 3 + 4
    assert meta["init"]["sha256"] == parent["sha256"] and meta["init"]["steps"] == 4
    assert meta["init"]["path"] == str(out_a / "model_fp16.pt")


class _ConstantModel(torch.nn.Module):
    """Predicts the same disparity everywhere (a stand-in for TCStereo with known outputs)."""

    def __init__(self, value: float) -> None:
        super().__init__()
        self.value = value
        self.p = torch.nn.Parameter(torch.zeros(1))

    def forward(self, left, right, temporal=None, iters=1, min_coverage=0.0):  # noqa: ANN001, ANN201
        from tcstereo_cli.model.tcstereo import ModelOutput

        b, _, H, W = left.shape
        disp = torch.full((b, 1, H, W), self.value)
        return ModelOutput(disp=disp, disp_q=disp[:, :, ::8, ::8] / 8, net_list=[], fmap1=torch.zeros(b, 1, H // 8, W // 8))


def test_validate_hand_values_with_a_constant_prediction(seq_dir: Path) -> None:
    from tcstereo_cli.train.augment import AugmentConfig
    from tcstereo_cli.train.data import SequenceFolderSource

    src = SequenceFolderSource(seq_dir, frames=2, augment=AugmentConfig(crop=(32, 64), rescale_prob=0.0,
                                                                        eraser_prob=0.0))
    clips = src.sample(1, np.random.default_rng(0))
    g0, g1 = float(clips["disp"][0, 0, 0, 0, 0]), float(clips["disp"][0, 1, 0, 0, 0])  # constant GT per frame
    out = validate(_ConstantModel(3.0), {"easy": clips}, iters=1, precision="fp32", device=torch.device("cpu"))
    assert out["easy/epe"] == pytest.approx((abs(3 - g0) + abs(3 - g1)) / 2, rel=1e-5)
    assert out["easy/bad3"] == pytest.approx(50.0 * ((abs(3 - g0) > 3) + (abs(3 - g1) > 3)))
    # Camera t+1 is 0.1 m ahead of camera t: its constant 3 px (z = fx*B/3) seen from camera t
    # lies at z + 0.1 m, i.e. fx*B / (z + 0.1) px; |Δd| = 3 - that.
    fb = float(clips["K"][0, 0, 0] * clips["baseline"][0])
    assert out["easy/abs_dd"] == pytest.approx(3.0 - fb / (fb / 3.0 + 0.1), rel=1e-4)


def test_cli_trains_one_step_and_rejects_bad_options(tmp_path: Path, seq_dir: Path) -> None:
    from tcstereo_cli.cli.main import cli

    runner = CliRunner()
    out = tmp_path / "cli"
    res = runner.invoke(cli, ["train", "--data", str(seq_dir), "--steps", "1", "--out", str(out), "--batch", "1",
                              "--frames", "1", "--crop", "32x64", "--iters", "1", "--val-presets", "none",
                              "--precision", "fp32", "--ema", "0.9", "--quiet"])
    assert res.exit_code == 0, res.output
    assert "step 1/1" in res.output and (out / "model_fp16.pt").is_file() and (out / "ema" / "model_fp16.pt").is_file()
    assert json.loads((out / "config.json").read_text())["config"]["ema"] == 0.9
    assert json.loads((out / "config.json").read_text())["command"].startswith("tcstereo ")
    bad = runner.invoke(cli, ["train", "--steps", "1", "--out", str(tmp_path / "x"), "--crop", "30x64"])
    assert bad.exit_code == 2 and "multiples of 32" in bad.output
    missing = runner.invoke(cli, ["train", "--out", str(tmp_path / "y")])
    assert missing.exit_code == 2 and "--steps is required" in missing.output
    bad_ema = runner.invoke(cli, ["train", "--steps", "1", "--out", str(tmp_path / "e"), "--ema", "1"])
    assert bad_ema.exit_code == 2 and "--ema" in bad_ema.output
    nothing = runner.invoke(cli, ["train", "--out", str(tmp_path / "z"), "--resume"])
    assert nothing.exit_code == 1 and "no training state" in nothing.output


def test_validation_scores_the_moving_average_too(tmp_path: Path, seq_dir: Path) -> None:
    """With ema, val.csv has ema/ columns: the same metrics of the averaged weights, which
    after two steps at decay 0.5 are not the trained ones."""
    cfg = _config(seq_dir, steps=2, ema=0.5, val_presets=("easy",), val_clips=1, val_frames=2, val_size=(64, 64))
    result = train(cfg, tmp_path / "v", quiet=True)
    header = (tmp_path / "v" / "val.csv").read_text().splitlines()[0].split(",")
    assert {"easy/epe", "ema/easy/epe", "ema/easy/bad3", "ema/easy/abs_dd"} <= set(header)
    val = result.last_val
    assert np.isfinite(val["ema/easy/epe"]) and val["ema/easy/epe"] != val["easy/epe"]
