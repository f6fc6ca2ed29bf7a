"""Faults of ``tcstereo train`` and ``tcstereo synth`` an audit met: one-frame validation clips
(``abs_dd nan``), an output path under a file or in a folder that cannot be written, raw library
warnings (the learning-rate schedule after a skipped fp16 step, DDP's search for unused
parameters), and the ``summary.json`` of a resume that only exports."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import textwrap
import warnings
from dataclasses import replace
from pathlib import Path

import pytest
import torch
from click.testing import CliRunner

import tcstereo_cli
from test_train_data import _fake_sequence
from test_train_loop import TINY_MODEL, _config
from tcstereo_cli.cli.main import cli
from tcstereo_cli.errors import InputError, OutputError
from tcstereo_cli.train import loop
from tcstereo_cli.train.loop import StopFlag, TrainResult, load_run_config, train

pytestmark = pytest.mark.usefixtures("one_torch_thread")

#: the options of the smallest CLI run: one generated clip a step at the smallest crop
SMALL = ["--data", "synth", "--batch", "1", "--crop", "32x64", "--val-presets", "none", "-q"]
SCHEDULE_WARNING = "Detected call of `lr_scheduler.step()` before `optimizer.step()`"
UNUSED_WARNING = "find_unused_parameters=True was specified"


def _cli(*args: str):  # noqa: ANN202
    return CliRunner().invoke(cli, list(args))


@pytest.fixture(scope="module")
def seq_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("seqs_f") / "s0"
    _fake_sequence(d, 4)
    return d


# ----------------------------------------------------------------------------- 1. one-frame validation clips


@pytest.mark.parametrize("frames", ["1", "0"])
def test_validation_clips_of_one_frame_are_a_usage_error(tmp_path: Path, frames: str) -> None:
    """``--val-frames 1`` trained and printed ``easy/abs_dd nan`` (|Δd| needs two frames), and
    val.csv held ``nan``; ``--val-frames 0`` is said alike (it was "not in the range 1<=x<=64")."""
    out = tmp_path / "tf1b"
    res = _cli("train", *SMALL[:-3], "--steps", "1", "--val-size", "32x64", "--val-clips", "1", "--val-frames", frames,
               "--val-presets", "easy", "--out", str(out), "-q")
    assert res.exit_code == 2, res.output
    assert res.output.splitlines()[-1] == (
        "Error: Invalid value for '--val-frames': a validation clip needs at least 2 frames (2 to 64): its |Δd| "
        f"(abs_dd) compares each frame with the next; got {frames} (see 'cli train --help')")
    assert not out.exists()
    helped = " ".join(_cli("train", "--help").output.split())
    assert "(2 to 64: |Δd| compares each frame with the next). [default: 4]" in helped  # was "[default: 4; x<=64]"
    res = _cli("train", *SMALL[:-3], "--steps", "1", "--val-frames", "65", "--out", str(out), "-q")
    assert res.exit_code == 2 and res.output.splitlines()[-1] == (
        "Error: Invalid value for '--val-frames': a validation clip has at most 64 frames, got 65 (see 'cli train "
        "--help')") and not out.exists()


@pytest.mark.parametrize("frames", [1, 0])
def test_the_library_refuses_validation_clips_of_one_frame_as_the_cli_does(tmp_path: Path, frames: int) -> None:
    """``TrainConfig(val_frames=1)`` was taken: the run trained and its ``abs_dd`` was ``nan``."""
    with pytest.raises(ValueError) as err:
        _config(tmp_path, val_frames=frames, val_presets=("easy",))
    assert _config(tmp_path, val_frames=frames).val_frames == frames  # no validation: the length is never used
    assert str(err.value) == ("TrainConfig: val_frames: a validation clip needs at least 2 frames (2 to 64): its "
                              f"|Δd| (abs_dd) compares each frame with the next; got {frames}")


def test_resuming_a_run_saved_with_one_frame_clips_is_one_line(tmp_path: Path) -> None:
    """A run an older version made with ``val_frames=1`` is refused by name, not by traceback."""
    state = tmp_path / "run" / "checkpoints" / "last.pt"
    state.parent.mkdir(parents=True)
    config = _config(tmp_path, val_frames=2, val_presets=("easy",)).to_dict() | {"val_frames": 1}
    torch.save({"format": loop.STATE_FORMAT, "version": loop.STATE_VERSION, "config": config}, state)
    with pytest.raises(InputError, match=r"last\.pt: bad saved config \(TrainConfig: val_frames: a "
                                                      r"validation clip needs at least 2 frames"):
        loop.load_run_config(tmp_path / "run")


def test_a_validation_figure_that_is_no_number_is_printed_as_a_dash(tmp_path: Path, monkeypatch) -> None:
    """A figure that is no number (a validation with no pixel scored) printed ``nan``."""
    result = TrainResult(step=1, interrupted=False, steps_per_s=1.0, last_train={"loss": 0.5},
                         last_val={"easy/epe": 6.4741, "easy/abs_dd": float("nan")}, weights={}, model=None,
                         config=loop.TrainConfig(steps=1))
    monkeypatch.setattr(loop, "train", lambda *a, **kw: result)
    res = _cli("train", *SMALL, "--steps", "1", "--out", str(tmp_path / "o"))
    assert res.exit_code == 0, res.output
    assert "validation: easy/epe 6.474  easy/abs_dd -\n" in res.output


# ----------------------------------------------------------------------------- 2. output folders


def test_an_out_under_a_file_names_the_file_in_the_way(tmp_path: Path) -> None:
    """train said ``afile/run/val.csv: Not a directory`` (a file it was not even to write), synth
    ``cannot write afile/seq: File exists``."""
    afile = tmp_path / "afile"
    afile.write_text("")
    res = _cli("train", *SMALL, "--steps", "1", "--out", str(afile / "run"))
    assert res.exit_code == 1
    assert res.output == f"Error: cannot write {afile / 'run'}: {afile} is a file, not a folder\n"
    res = _cli("synth", str(afile / "seq"), "--frames", "1", "--size", "64x48", "--no-video", "-q")
    assert res.exit_code == 1
    assert res.output == f"Error: cannot write {afile / 'seq'}: {afile} is a file, not a folder\n"
    assert afile.read_text() == "" and sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def test_a_run_folder_that_cannot_be_created_is_said_so(tmp_path: Path, seq_dir: Path, monkeypatch) -> None:
    """``--out roi/sub`` in a folder that cannot be written said ``cannot write roi/sub/log.jsonl``;
    simulated, so that it runs as root too (whom permissions do not stop)."""
    roi = tmp_path / "roi"
    roi.mkdir()
    real_mkdir = Path.mkdir

    def mkdir(self: Path, *args, **kwargs) -> None:  # noqa: ANN002, ANN003
        if roi in self.parents:
            raise PermissionError(13, "Permission denied", str(self))
        real_mkdir(self, *args, **kwargs)

    monkeypatch.setattr(Path, "mkdir", mkdir)
    with pytest.raises(OutputError, match=rf"^cannot create output folder {roi / 'sub'}: Permission denied$"):
        train(_config(seq_dir, steps=1), roi / "sub", quiet=True)
    res = _cli("train", *SMALL, "--steps", "1", "--out", str(roi / "a" / "sub"))
    assert res.exit_code == 1
    assert res.output == f"Error: cannot create output folder {roi / 'a' / 'sub'}: Permission denied\n"
    assert list(roi.iterdir()) == []


def test_an_fp16_run_skipping_its_first_updates_warns_nothing(tmp_path: Path, seq_dir: Path) -> None:
    """The gradient scaler skips the first steps of an fp16 run (its scale starts too high), and
    torch warned that the schedule was stepped before the optimiser. fp16 autocast and its scaler
    run on a CPU too (slowly)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = train(_config(seq_dir, steps=2, precision="fp16"), tmp_path / "run", quiet=True)
    with (tmp_path / "run" / "train.csv").open() as f:
        first = next(csv.DictReader(f))
    assert first["skipped"] == "1.0", "the scaler no longer skips the first step: the test shows nothing"
    assert result.step == 2
    assert [str(w.message) for w in caught if SCHEDULE_WARNING in str(w.message)] == []


def test_other_warnings_of_the_schedule_step_are_let_through() -> None:
    class Loud:
        def step(self) -> None:
            warnings.warn("another warning", UserWarning)
            warnings.warn(SCHEDULE_WARNING + " ...", UserWarning)

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        loop._schedule_step(Loud())  # type: ignore[arg-type]
    assert [str(w.message) for w in caught] == ["another warning"]


def _params_without_grad(preset: str, iters: int, levels: int) -> set[str]:
    """The parameters of the tiny network of ``preset`` with ``levels`` GRU levels that get no
    gradient in a frame of a training step, the first frame of a clip or the second (either)."""
    from tcstereo_cli.model.tcstereo import TCStereo
    from tcstereo_cli.train.data import make_validation_clips
    from tcstereo_cli.train.losses import LossConfig, frame_loss

    torch.manual_seed(0)
    model = TCStereo(_model_config(preset, iters, levels))
    b = make_validation_clips(("easy",), 1, 2, (32, 64), "cpu")["easy"]
    predictor = loop.training_predictor(model, iters, "fp32", "cpu")
    model.train()
    state = predictor.init_state()
    missing: set[str] = set()
    for t in range(2):
        model.zero_grad(set_to_none=True)
        pred, state = predictor.step(b["left"][:, t], b["right"][:, t], state, K=b["K"], baseline=b["baseline"],
                                     T_world_cam=b["T_world_cam"][:, t], grad=True)
        frame_loss(pred.aux, b["disp"][:, t], b["valid"][:, t], LossConfig())[0].backward()
        missing |= {name for name, p in model.named_parameters() if p.grad is None}
    return missing


def _model_config(preset: str, iters: int, levels: int):  # noqa: ANN202
    """The tiny network's config for ``preset``, with ``levels`` GRU levels."""
    tiny = {**TINY_MODEL, "n_gru_layers": levels, "hidden_dims": [16] * levels}
    return _config(Path("."), preset=preset, iters=iters, model_config=tiny).model_config_object()


@pytest.mark.parametrize("levels", [2, 3])
@pytest.mark.parametrize("iters", [1, 2])
@pytest.mark.parametrize("preset", ["fast", "raft_baseline", "ablation_E", "ablation_F"])
def test_ddp_searches_for_unused_parameters_where_a_step_leaves_some(preset: str, iters: int, levels: int) -> None:
    """DDP was always told to search for unused parameters, and torch warned on every rank that it
    found none. The rule that tells it is checked against the gradients of one step, for each
    kind of network (all components, none, TDC alone, dual-space alone)."""
    missing = _params_without_grad(preset, iters, levels)
    assert loop._leaves_parameters_unused(_model_config(preset, iters, levels), iters) == bool(missing), missing


def test_no_preset_at_its_own_iterations_leaves_a_parameter_unused() -> None:
    from tcstereo_cli.model.registry import available_presets, get_config

    for name in available_presets():
        config = get_config(name)
        assert not loop._leaves_parameters_unused(config, config.iters), name
    assert loop._leaves_parameters_unused(get_config("fast"), 1)  # --iters 1: its state updater feeds nothing


_DDP_SCRIPT = """
import json, sys
from pathlib import Path

import torch
import torch.distributed as dist

from tcstereo_cli.train import loop
from tcstereo_cli.train.distributed import DistInfo
from tcstereo_cli.train.loop import TrainConfig


class OneRank(DistInfo):
    # a world of one process that still trains in DistributedDataParallel, as every rank does
    @property
    def enabled(self):
        return True


def join(device):
    dist.init_process_group("gloo", init_method="file://" + sys.argv[3], rank=0, world_size=1)
    return OneRank()


loop.init_distributed = join
torch.set_num_threads(1)
config = TrainConfig(**json.loads(sys.argv[1]))
result = loop.train(config, Path(sys.argv[2]), device="cpu", quiet=True)
dist.destroy_process_group()
print("trained", result.step)
"""


@pytest.mark.parametrize("iters", [2, 1])
def test_ddp_prints_no_warning_about_its_unused_parameter_search(tmp_path: Path, seq_dir: Path, iters: int) -> None:
    """``torchrun ... train --preset fast`` printed torch's ``find_unused_parameters=True was
    specified ... but did not find any unused parameters`` on every rank; at one iteration the
    search is needed, and the run still trains."""
    config = _config(seq_dir, steps=2, iters=iters).to_dict()
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(Path(tcstereo_cli.__file__).resolve().parents[1]), os.environ.get("PYTHONPATH", "")])}
    done = subprocess.run([sys.executable, "-c", textwrap.dedent(_DDP_SCRIPT), json.dumps(config),
                           str(tmp_path / "run"), str(tmp_path / "store")],
                          capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.splitlines()[-1] == "trained 2"
    assert UNUSED_WARNING not in done.stderr, done.stderr[-3000:]


# ----------------------------------------------------------------------------- 4. summary.json


def test_a_resume_that_only_exports_keeps_the_summary_s_figures(tmp_path: Path, seq_dir: Path) -> None:
    """A stopped run resumed at its own step wrote ``steps_per_s 0.0, session_train_s 0.0,
    last_train {}`` over the real figures, and printed ``step 2/2  (-)  loss -``."""
    out = tmp_path / "run"
    flag = StopFlag()
    train(_config(seq_dir, steps=4), out, quiet=True, stop=flag,
          on_step=lambda step, record: flag.request() if step == 2 else None)
    before = json.loads((out / "summary.json").read_text())
    assert before["step"] == 2 and before["interrupted"] and before["steps_per_s"] > 0
    res = _cli("train", "--out", str(out), "--resume", "--steps", "2", "-q")
    assert res.exit_code == 0, res.output
    loss = before["last_train"]["loss"]
    assert res.output.splitlines()[0] == f"step 2/2  (no step trained now)  loss {loss:.4f}"
    after = json.loads((out / "summary.json").read_text())
    assert not after["interrupted"] and after["weights"]
    for name in ("step", "steps_per_s", "session_train_s"):
        assert after[name] == before[name], name
    assert after["last_train"] == pytest.approx(before["last_train"], rel=1e-12)
    assert isinstance(after["last_train"]["step"], int)
    # without the summary (a run killed after its checkpoint): the whole run's figures, from train.csv
    flag = StopFlag()
    other = tmp_path / "other"
    train(_config(seq_dir, steps=4), other, quiet=True, stop=flag,
          on_step=lambda step, record: flag.request() if step == 2 else None)
    (other / "summary.json").unlink()
    result = train(replace(load_run_config(other), steps=2), other, resume=True, quiet=True)
    assert result.steps_per_s == 0.0 and result.last_train["step"] == 2
    summary = json.loads((other / "summary.json").read_text())
    rows = [line.split(",") for line in (other / "train.csv").read_text().splitlines()]
    seconds = sum(float(r[rows[0].index("data_s")]) + float(r[rows[0].index("compute_s")]) for r in rows[1:])
    assert summary["session_train_s"] == pytest.approx(seconds) and summary["steps_per_s"] == pytest.approx(2 / seconds)
    assert summary["last_train"]["loss"] == pytest.approx(float(rows[2][rows[0].index("loss")]), rel=1e-12)
