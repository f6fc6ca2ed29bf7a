"""User-facing faults of ``tcstereo train``: misaligned or empty ground truth, resuming from
elsewhere, the recorded recipe, validation around checkpoints, training states given as
weights, rank-0 output and exit codes, misspelled source kinds."""

from __future__ import annotations

import json
import os
import signal
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from test_train_data import NO_AUG, SEQ_SIZE, _fake_sequence, _fake_tartanair
from test_train_loop import _config
from tcstereo_cli.errors import CheckpointError, InputError
from tcstereo_cli.train import loop
from tcstereo_cli.train.data import SequenceFolderSource, TartanAirSource, parse_data_spec
from tcstereo_cli.train.loop import StopFlag, TrainResult, _check_resume, load_run_config, train


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _stop_after(step: int) -> tuple[StopFlag, object]:
    flag = StopFlag()

    def on_step(done: int, record: dict) -> None:
        if done == step:
            flag.request()

    return flag, on_step


# ----------------------------------------------------------------------------- 1. pairing by frame number


def test_our_layout_pairs_views_by_frame_number_and_names_a_missing_frame(tmp_path: Path) -> None:
    d = tmp_path / "a"
    _fake_sequence(d, 4)
    (d / "disp" / "000001.npy").unlink()
    np.save(d / "disp" / "000004.npy", np.full(SEQ_SIZE, 9.0, dtype=np.float32))
    with pytest.raises(InputError, match=r"a: frame 000001 has no disparity \(no disp/000001\.\* file\)$"):
        SequenceFolderSource(d, frames=2, augment=NO_AUG)


def test_our_layout_pairs_disparity_by_number_not_position(tmp_path: Path) -> None:
    d = tmp_path / "a"
    _fake_sequence(d, 3)
    for view in ("left", "right", "disp"):  # every view renumbered 1..3: still paired frame by frame
        for i in (2, 1, 0):
            f = next((d / view).glob(f"{i:06d}.*"))
            f.rename(f.with_name(f"{i + 1:06d}{f.suffix}"))
    src = SequenceFolderSource(d, frames=3, augment=NO_AUG)
    seq = src.sequences[0]
    assert [p.name for p in seq.disp] == ["000001.npy", "000002.npy", "000003.npy"]
    assert [p.name for p in seq.left] == ["000001.png", "000002.png", "000003.png"]


# ----------------------------------------------------------------------------- 2. no valid ground truth


def test_ground_truth_without_a_valid_pixel_is_refused_naming_the_file(tmp_path: Path) -> None:
    d = tmp_path / "a"
    _fake_sequence(d, 2)
    for i in range(2):
        np.save(d / "disp" / f"{i:06d}.npy", np.full(SEQ_SIZE, -5.0, dtype=np.float32))
    src = SequenceFolderSource(d, frames=2, augment=NO_AUG)
    with pytest.raises(InputError, match=r"disp/000000\.npy: no valid ground truth: every value NaN, "
                                         r"infinite or <= 0$"):
        src.sample(1, np.random.default_rng(0))

    t = _fake_tartanair(tmp_path / "t", "x/Easy/P000", 2, depth_m=float("nan"))
    tsrc = TartanAirSource(t.parent.parent, frames=2, augment=NO_AUG)
    with pytest.raises(InputError, match=r"000000_left_depth\.npy: no valid ground truth: every value NaN"):
        tsrc.sample(1, np.random.default_rng(0))


def test_partly_invalid_ground_truth_still_trains(tmp_path: Path) -> None:
    d = tmp_path / "a"
    _fake_sequence(d, 2)
    for i in range(2):
        a = np.full(SEQ_SIZE, 4.0, dtype=np.float32)
        a[:10] = np.nan
        a[10:20] = np.inf
        a[20:25] = -1
        np.save(d / "disp" / f"{i:06d}.npy", a)
    batch = SequenceFolderSource(d, frames=2, augment=NO_AUG).sample(1, np.random.default_rng(0))
    assert 0 < int(batch["valid"].sum()) < batch["valid"].numel()


# ----------------------------------------------------------------------------- 3.-5. runs and resumes


def test_resume_from_another_directory_and_of_old_relative_runs(tmp_path: Path, monkeypatch) -> None:
    _fake_sequence(tmp_path / "seq", 4)
    monkeypatch.chdir(tmp_path)
    flag, on_step = _stop_after(1)
    first = train(_config(Path("seq"), steps=2), "run", quiet=True, stop=flag, on_step=on_step)
    assert first.interrupted
    saved = json.loads((tmp_path / "run" / "config.json").read_text())["config"]["data"]
    assert saved == str(tmp_path / "seq")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    again = train(load_run_config(tmp_path / "run"), tmp_path / "run", resume=True, quiet=True)
    assert again.step == 2 and not again.interrupted

    # a run saved (by older versions) with the folder as typed still resumes where it was started
    monkeypatch.chdir(tmp_path)
    old = _config(Path("seq"), steps=2)
    given = replace(old, data=str(tmp_path / "seq"))
    assert _check_resume(old, given).data == "seq"
    with pytest.raises(InputError, match=rf"^--resume: --data {tmp_path / 'other'}, but the run was trained with seq; "):
        _check_resume(old, replace(old, data=str(tmp_path / "other")))


def test_a_resume_with_changed_options_names_them_as_the_cli_does_and_every_option_that_may_change(
        tmp_path: Path) -> None:
    """It said "iters is 3 but the saved run used None" and "val_presets is ('easy',) but the saved
    run used ()", and "only steps, val_every, ckpt_every may change" while --device and --quiet may too."""
    saved = _config(tmp_path, iters=None)  # TINY_MODEL's own iterations: 1
    free = "only --steps, --val-every, --ckpt-every, --device and --quiet may change"
    with pytest.raises(InputError, match=rf"^--resume: --iters 3, but the run was trained with the preset's own "
                                         rf"\(1\); {free}$"):
        _check_resume(saved, replace(saved, iters=3))
    with pytest.raises(InputError, match=rf"^--resume: --crop 64x64 \(HxW\), but the run was trained with 32x64 "
                                         rf"\(HxW\); --val-presets easy, but the run was trained with none; {free}$"):
        _check_resume(saved, replace(saved, crop=(64, 64), val_presets=("easy",)))
    with pytest.raises(InputError, match=r"^--resume: --init /w.pt, but the run was trained with none \(from "
                                         r"scratch\); "):
        _check_resume(saved, replace(saved, init_weights="/w.pt"))
    with pytest.raises(InputError, match=r'^--resume: model_config \{"iters": 2\}, but the run was trained with '):
        _check_resume(saved, replace(saved, model_config={"iters": 2}))
    assert _check_resume(saved, replace(saved, steps=9, val_every=3, ckpt_every=2)) == replace(
        saved, steps=9, val_every=3, ckpt_every=2)


def test_resume_keeps_the_original_command_and_records_the_resume(tmp_path: Path, seq_dir_u: Path) -> None:
    out = tmp_path / "run"
    flag, on_step = _stop_after(1)
    train(_config(seq_dir_u, steps=2), out, quiet=True, command="tcstereo train --data D --steps 2",
          stop=flag, on_step=on_step)
    train(load_run_config(out), out, resume=True, quiet=True, command="tcstereo train --out X --resume -q")
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["command"] == "tcstereo train --data D --steps 2"
    assert cfg["resumed_with"] == ["tcstereo train --out X --resume -q"]
    meta = json.loads((out / "model_fp16.json").read_text())
    assert meta["recipe"]["command"] == "tcstereo train --data D --steps 2"
    assert meta["recipe"]["resumed_with"] == ["tcstereo train --out X --resume -q"]


def test_a_resume_on_another_number_of_processes_is_refused(tmp_path: Path, seq_dir_u: Path) -> None:
    """A run trained on 2 ranks resumed on 1 process silently: each rank's clips and the
    effective batch changed, and config.json lost the 2-rank record."""
    out = tmp_path / "run"
    flag, on_step = _stop_after(1)
    train(_config(seq_dir_u, steps=2), out, quiet=True, stop=flag, on_step=on_step)
    state_file = out / "checkpoints" / "last.pt"
    state = torch.load(state_file, map_location="cpu", weights_only=True)
    assert state["world_size"] == 1
    state["world_size"] = 2  # as a 2-rank run saves it
    torch.save(state, state_file)
    with pytest.raises(InputError, match=r"the run trained on 2 process\(es\) and this is 1; resume it on 2 "
                                         r"\(torchrun --nproc_per_node 2\)"):
        train(load_run_config(out), out, resume=True, quiet=True)


@pytest.fixture(scope="module")
def seq_dir_u(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("useqs") / "s0"
    _fake_sequence(d, 4)
    return d


class _Killed(BaseException):
    """Stands for a SIGKILL: nothing after it runs."""


def test_validation_of_a_checkpointed_step_survives_a_kill_right_after_the_checkpoint(
        tmp_path: Path, seq_dir_u: Path, monkeypatch) -> None:
    out = tmp_path / "run"
    cfg = _config(seq_dir_u, steps=2, val_every=1, ckpt_every=1, val_presets=("easy",), val_clips=1,
                  val_frames=2, val_size=(32, 64))
    real = loop.atomic_dump

    def dump_then_die(path, write, *a, **kw):
        real(path, write, *a, **kw)
        if Path(path).name == "last.pt":
            raise _Killed

    monkeypatch.setattr(loop, "atomic_dump", dump_then_die)
    with pytest.raises(_Killed):
        train(cfg, out, quiet=True)
    monkeypatch.setattr(loop, "atomic_dump", real)
    train(load_run_config(out), out, resume=True, quiet=True)
    steps = [int(float(r.split(",")[0])) for r in (out / "val.csv").read_text().splitlines()[1:]]
    assert steps == [1, 2]


# ----------------------------------------------------------------------------- 6. a training state as weights


def test_a_training_state_given_as_weights_is_refused_in_one_line(tmp_path: Path, seq_dir_u: Path) -> None:
    from tcstereo_cli.model.tcstereo import TCStereo
    from tcstereo_cli.model.weights import load_checkpoint, load_weights

    out = tmp_path / "run"
    flag, on_step = _stop_after(1)
    cfg = _config(seq_dir_u, steps=2)
    train(cfg, out, quiet=True, stop=flag, on_step=on_step)
    state = out / "checkpoints" / "last.pt"
    expected = (rf"{state}: a training state \(for tcstereo train --resume\), not model weights; "
                rf"use {out}/model_fp16.pt or {out}/model.pt$")
    with pytest.raises(CheckpointError, match=expected):
        load_checkpoint(state)
    with pytest.raises(CheckpointError, match=expected):  # --init: not taken for an official checkpoint
        load_weights(TCStereo(cfg.model_config_object()), state)


# ----------------------------------------------------------------------------- 7. rank 0 output, SIGTERM


def _fake_result(interrupted: bool, config: loop.TrainConfig) -> TrainResult:
    return TrainResult(step=1, interrupted=interrupted, steps_per_s=1.0, last_train={"loss": 0.5},
                       last_val=None, weights={}, model=None, config=config)


def _cli_args(tmp_path: Path) -> list[str]:
    return ["train", "--steps", "2", "--out", str(tmp_path / "o"), "--val-presets", "none", "-q"]


def test_under_torchrun_only_rank_0_prints_the_summary(tmp_path: Path, monkeypatch) -> None:
    from tcstereo_cli.cli.main import cli

    monkeypatch.setattr(loop, "train", lambda config, *a, **kw: _fake_result(False, config))
    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setenv("RANK", "1")
    res = CliRunner().invoke(cli, _cli_args(tmp_path))
    assert res.exit_code == 0 and res.output == ""
    monkeypatch.setenv("RANK", "0")
    res = CliRunner().invoke(cli, _cli_args(tmp_path))
    assert res.exit_code == 0 and "step 1/2" in res.output


def test_under_torchrun_only_rank_0_prints_an_error_every_rank_stops_with(tmp_path: Path, monkeypatch) -> None:
    from tcstereo_cli.cli.main import cli
    from tcstereo_cli.train.distributed import ReportedByRankZero

    line = "runs/s0/left/000007.png: cannot decode image (making the batch of step 4)"

    def fail(error: type[Exception]):  # noqa: ANN202
        def fake_train(*a, **kw) -> TrainResult:
            raise error(line)
        return fake_train

    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setenv("RANK", "1")
    monkeypatch.setattr(loop, "train", fail(ReportedByRankZero))
    res = CliRunner().invoke(cli, _cli_args(tmp_path))
    assert res.exit_code == 1 and res.output == ""
    monkeypatch.setenv("RANK", "0")
    monkeypatch.setattr(loop, "train", fail(InputError))
    res = CliRunner().invoke(cli, _cli_args(tmp_path))
    assert res.exit_code == 1 and res.output == f"Error: {line}\n"


@pytest.mark.parametrize("signum, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_stopped_train_exits_like_the_rest_of_the_cli(tmp_path: Path, monkeypatch, signum, code) -> None:
    from tcstereo_cli.cli.main import cli

    def fake_train(config: loop.TrainConfig, *a, stop: StopFlag, **kw) -> TrainResult:
        with loop._stop_on_signals(stop):
            os.kill(os.getpid(), signum)
        assert stop.requested
        return _fake_result(True, config)

    monkeypatch.setattr(loop, "train", fake_train)
    res = CliRunner().invoke(cli, _cli_args(tmp_path))
    assert res.exit_code == code, res.output


# ----------------------------------------------------------------------------- 8. unknown source kind


def test_a_misspelled_source_kind_is_named_with_the_known_ones(tmp_path: Path) -> None:
    from tcstereo_cli.cli.main import cli

    with pytest.raises(ValueError, match=r"unknown source kind 'tartanar'; the known ones are synth, pool, tartanair"):
        parse_data_spec(f"tartanar:{tmp_path}")
    res = CliRunner().invoke(cli, ["train", "--steps", "1", "--out", str(tmp_path / "o"),
                                   "--data", f"tartanar:{tmp_path}"])
    assert res.exit_code == 2 and "unknown source kind 'tartanar'" in res.output
    assert parse_data_spec(str(tmp_path))[0].kind == "folder"  # plain folders are untouched


# ----------------------------------------------------------------------------- 9. sequences left out


def train_tiny_from_cli(data: Path, out: Path, monkeypatch) -> Any:
    """``tcstereo train --data DATA`` for one step of the tiny test network (click's result)."""
    from tcstereo_cli.cli.main import cli
    from test_train_loop import TINY_MODEL

    real_train = loop.train
    monkeypatch.setattr(loop, "train", lambda config, *a, **kw: real_train(replace(config, model_config=TINY_MODEL),
                                                                          *a, **kw))
    return CliRunner().invoke(cli, ["train", "--data", str(data), "--steps", "1", "--out", str(out), "--batch", "1",
                                    "--frames", "2", "--crop", "32x64", "--iters", "1", "--precision", "fp32",
                                    "--val-presets", "none", "-q"])


def test_the_cli_names_the_sequences_left_out_for_being_shorter_than_frames(tmp_path: Path, monkeypatch) -> None:
    """One warning line when training starts: how many sequences are too short, and the first."""
    data = tmp_path / "data"
    _fake_sequence(data / "a", 3)
    _fake_sequence(data / "b", 1)
    res = train_tiny_from_cli(data, tmp_path / "o", monkeypatch)
    assert res.exit_code == 0, res.output
    note = (f"warning: {data}: 1 of 2 sequences has fewer than 2 frames (--frames) and is left out, "
            f"the first {data / 'b'} (1 frame)")
    assert res.output.splitlines()[0] == note
    assert res.output.count("warning:") == 1


def test_an_out_folder_that_holds_no_run_is_refused_leaving_its_files(tmp_path: Path, seq_dir_u: Path) -> None:
    """A folder of the user's train.csv, val.csv and config.json (or the data folder itself, or a
    finished run whose checkpoints/ was deleted) was trained into, exit 0: val.csv deleted, the others
    and model.pt written over. A folder holding only what a run writes before its first checkpoint
    (one stopped that early) is still trained into."""
    from tcstereo_cli.errors import OutputError

    out = tmp_path / "other"
    out.mkdir()
    for name in ("train.csv", "val.csv", "config.json", "precious.txt"):
        (out / name).write_text("mine")
    before = {p.name: p.read_text() for p in out.iterdir()}
    with pytest.raises(OutputError) as err:
        train(_config(seq_dir_u, steps=1), out, quiet=True)
    assert str(err.value) == (f"{out}: holds precious.txt, val.csv and no training state (checkpoints/last.pt); a "
                              "run would write over them: choose an empty or new --out")
    assert {p.name: p.read_text() for p in out.iterdir()} == before
    started = tmp_path / "started"
    started.mkdir()
    for name in ("config.json", "train.csv", "log.jsonl"):
        (started / name).write_text("{}")
    (started / ".DS_Store").write_text("")
    assert train(_config(seq_dir_u, steps=1), started, quiet=True).step == 1


def test_extending_a_run_trains_its_next_step_at_the_new_schedule_s_rate(tmp_path: Path, seq_dir_u: Path) -> None:
    """A 3-step run extended to 5: step 4 ran at the 3-step schedule's rate (1.94175e-4 against the
    5-step one's 1.94324e-4 in the audit's case), the optimiser's saved rate; from step 5 the new one."""
    import csv

    out = tmp_path / "run"
    train(_config(seq_dir_u, steps=3), out, quiet=True)
    train(replace(load_run_config(out), steps=5), out, resume=True, quiet=True)
    with (out / "train.csv").open() as f:
        lrs = {int(float(r["step"])): float(r["lr"]) for r in csv.DictReader(f)}
    cfg = load_run_config(out)
    want = [cfg.lr * loop.one_cycle_factor(s - 1, 5 + 100, cfg.pct_start) for s in (4, 5)]
    assert [lrs[4], lrs[5]] == pytest.approx(want, rel=1e-12)
    assert lrs[4] != pytest.approx(cfg.lr * loop.one_cycle_factor(3, 3 + 100, cfg.pct_start), rel=1e-9)


def test_a_folder_with_a_weight_that_is_no_number_and_a_resume_at_its_own_step_are_said_so(
        tmp_path: Path, seq_dir_u: Path) -> None:
    """``--data s1:abc`` with s1 a folder said "unknown source kind 's1'"; a stopped run resumed at
    its own step (no step ran) printed "loss nan"."""
    from tcstereo_cli.cli.main import cli

    (tmp_path / "s1").mkdir()
    with pytest.raises(ValueError, match=r"the weight after the folder '.*s1' must be a number, e\.g\. .*s1:2$"):
        parse_data_spec(f"{tmp_path / 's1'}:abc")
    out = tmp_path / "run"
    flag, on_step = _stop_after(1)
    train(_config(seq_dir_u, steps=3), out, quiet=True, stop=flag, on_step=on_step)
    res = CliRunner().invoke(cli, ["train", "--out", str(out), "--resume", "--steps", "1", "-q"])
    assert res.exit_code == 0, res.output
    loss = json.loads((out / "summary.json").read_text())["last_train"]["loss"]  # that of step 1, the run's last
    assert res.output.splitlines()[0] == f"step 1/1  (no step trained now)  loss {loss:.4f}"
