"""The training loop: clips through the inference ``Predictor.step``, AdamW + one-cycle,
mixed precision, gradient clipping, checkpoints, exact resume, logs, validation, plots.

One optimiser step per batch of clips (SPEC section 5): frame 0 of every clip starts
from an empty stream (WTA initialisation), later frames use the state the predictor
returns (detached, so no back-propagation through time). Each frame's loss
(:func:`~tcstereo_cli.train.losses.frame_loss`) divided by ``T`` is back-propagated at
once, so only one frame's graph is alive at a time; under DDP the gradients are
averaged across ranks on the last frame only, and the logged loss parts are their mean
over the ranks (:func:`~tcstereo_cli.train.distributed.mean_over_ranks`). Gradient-norm clipping (1.0), then
AdamW (eps 1e-8, weight decay 1e-5) and the one-cycle learning rate
(:func:`one_cycle_factor`).

Precision: ``auto`` is bf16 autocast on a CPU with fast bf16 units, bf16 on CUDA where
supported, else fp16 with a ``GradScaler``; ``fp32`` turns autocast off.

Output folder ``OUT``:

* ``checkpoints/last.pt`` -- the training state (model, optimiser, scheduler, scaler,
  RNG states, step, config), written atomically every ``ckpt_every`` steps, on Ctrl-C /
  SIGTERM and at the end; ``--resume`` continues from it exactly (the data stream is a
  pure function of the step, see :class:`~tcstereo_cli.train.data.ClipStream`); a data
  file that turns out bad when a batch is made (unreadable, no valid ground truth, ...)
  also writes it, for the last completed step, before the one-line error; resuming a
  finished run at its own ``steps`` writes nothing at all (``TrainResult.unchanged``);
* ``train.csv``, ``val.csv`` and ``log.jsonl`` -- one record per step / validation,
  appended as training goes (on resume, records past the checkpoint are dropped); a
  step record splits its time into ``data_s`` (making the batch) and ``compute_s``;
* ``curves.png`` -- training loss and validation EPE / ``|Δd|`` against the step;
* ``config.json`` -- the configuration and the command (the recipe);
* ``model.pt`` and ``model_fp16.pt`` (+ ``model_fp16.json``) -- final weights in our
  checkpoint format (:func:`tcstereo_cli.model.weights.save_checkpoint`) with preset,
  recipe, step count and sha256; the fp16 copy is the one to ship;
* ``ema/`` -- with ``ema > 0``, the same three files for the moving average of the
  weights (:mod:`tcstereo_cli.train.ema`), which validation also scores (``ema/...``
  columns of ``val.csv``);
* ``summary.json`` -- at the end of every session (stopped or finished): the step, whether
  it stopped early, ``steps_per_s`` and ``session_train_s`` of the session, the last
  training record and validation, the exported weights; a session that trains no step
  keeps the figures of the one that trained up to its step (or, when no summary says them,
  the whole run's) and records the run's last step.
"""

from __future__ import annotations

import contextlib
import csv
import functools
import json
import random
import signal
import threading
import time
import warnings
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch import nn

from tcstereo_cli.errors import InputError, OutputError
from tcstereo_cli.io.atomic import atomic_dump, atomic_save, atomic_write, is_temporary, make_output_folder
from tcstereo_cli.run_folder import FolderLock, remove_stale_temporaries, temporaries
from tcstereo_cli.train.data import (
    Batch, ClipStream, build_sources, make_validation_clips, parse_data_spec, resolve_data_spec, size_refusal,
)
from tcstereo_cli.train.distributed import (
    ReportedByRankZero, any_true, any_true_each, barrier, first_message, init_distributed, mean_over_ranks,
    process_device, reported_once,
)
from tcstereo_cli.train.ema import WeightEMA
from tcstereo_cli.train.losses import LossConfig, frame_loss

if TYPE_CHECKING:
    from tcstereo_cli.model.config import ModelConfig
    from tcstereo_cli.model.predictor import Predictor

__all__ = [
    "StopFlag",
    "TrainConfig",
    "TrainResult",
    "coarsest_norm_factor",
    "load_run_config",
    "one_cycle_factor",
    "option_name",
    "option_value",
    "plot_curves",
    "train",
    "train_step",
    "training_predictor",
    "validate",
]

STATE_FORMAT = "tcstereo-train-state"
STATE_VERSION = 1
#: options that may change when a run is resumed; all others must match the saved run
RESUMABLE_OVERRIDES = ("steps", "val_every", "ckpt_every")
#: settings of :func:`train` outside the run's config, which a resume may also give anew
RESUMABLE_SETTINGS = ("device", "quiet")
#: TrainConfig fields that ``tcstereo train`` has no option for (set through the library only)
LIBRARY_ONLY_FIELDS = ("weight_decay", "pct_start", "grad_clip", "model_config", "loss")

_TRAIN_FIELDS = ("step", "time_s", "lr", "loss", "cv", "dc", "dsr", "gdp", "gsr", "gdp_grad", "epe",
                 "grad_norm", "skipped", "data_s", "compute_s", "steps_per_s")


# ----------------------------------------------------------------------------- configuration


def val_frames_refusal(frames: int) -> str:
    """Why ``frames`` (below 2) cannot be a validation clip's length. Validation scores the
    temporal mode, and its ``|Δd|`` (``abs_dd`` in val.csv and curves.png) compares each frame
    with the next: one frame would leave it undefined (it came out as ``nan``), and its EPE would
    be that of the first frame alone, which starts from no earlier frame."""
    return (f"a validation clip needs at least 2 frames (2 to 64): its |Δd| (abs_dd) compares each frame "
            f"with the next; got {frames}")


@dataclass(frozen=True)
class TrainConfig:
    """Everything that determines a training run (saved with it; the recipe).

    Attributes:
        preset: model preset (:func:`tcstereo_cli.model.registry.get_config`).
        data: ``--data`` spec (:func:`~tcstereo_cli.train.data.parse_data_spec`).
        steps: optimiser steps in total.
        batch: clips per step and process. frames: ``T``, frames per clip.
        crop: ``(H, W)`` training size, multiples of 32 that leave more than one element at the
            network's coarsest instance-normalised level (:func:`coarsest_norm_factor`; 32x32
            does not for ``fast``): :func:`~tcstereo_cli.train.data.size_refusal`, the rule
            of ``val_size`` too.
        lr: peak learning rate. weight_decay: AdamW decay. pct_start: warm-up fraction.
        iters: refinement iterations (None: the preset's).
        grad_clip: gradient-norm clip.
        seed: seed of the model initialisation and of the data stream.
        synth_preset: ``easy``, ``hard`` or ``mix`` for generated clips.
        precision: ``auto``, ``fp32``, ``bf16`` or ``fp16``.
        val_every, ckpt_every: periods in steps (0: only at the end).
        val_clips, val_frames, val_size, val_presets: the held-out validation clips
            (no preset: no validation at all).
        init_weights: checkpoint to start from (fine-tuning), or None.
        ema: decay of the moving average of the weights exported to ``ema/`` (0: none).
        model_config: overrides of the preset's ``ModelConfig`` fields (e.g. for tiny tests).
        loss: overrides of :class:`LossConfig` fields.
    """

    preset: str = "fast"
    data: str = "synth"
    steps: int = 1000
    batch: int = 4
    frames: int = 2
    crop: tuple[int, int] = (256, 320)
    lr: float = 2e-4
    weight_decay: float = 1e-5
    pct_start: float = 0.01
    iters: int | None = None
    grad_clip: float = 1.0
    seed: int = 0
    synth_preset: str = "mix"
    precision: str = "auto"
    val_every: int = 500
    ckpt_every: int = 250
    val_clips: int = 2
    val_frames: int = 4
    val_size: tuple[int, int] = (256, 320)
    val_presets: tuple[str, ...] = ("easy", "hard")
    init_weights: str | None = None
    ema: float = 0.0
    model_config: dict[str, Any] = field(default_factory=dict)
    loss: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("crop", "val_size", "val_presets"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        for name, lo in (("steps", 1), ("batch", 1), ("frames", 1), ("val_every", 0), ("ckpt_every", 0),
                         ("val_clips", 1)):
            if int(getattr(self, name)) < lo:
                raise ValueError(f"TrainConfig: {name} must be >= {lo}, got {getattr(self, name)}")
        if self.val_presets and int(self.val_frames) < 2:  # without validation it is never used
            raise ValueError(f"TrainConfig: val_frames: {val_frames_refusal(self.val_frames)}")
        factor = coarsest_norm_factor(self.model_config_object())
        for name in ("crop", "val_size"):
            # the rule the hint of a source too small for the crop applies too (CropDoesNotFit)
            reason = size_refusal(getattr(self, name), factor, self.preset)
            if reason is not None:
                raise ValueError(f"TrainConfig: {name} {reason}")
        if not (self.lr > 0 and self.grad_clip > 0 and 0 < self.pct_start < 1):
            raise ValueError(f"TrainConfig: need lr > 0, grad_clip > 0, 0 < pct_start < 1 (got {self.lr}, "
                             f"{self.grad_clip}, {self.pct_start})")
        if not 0.0 <= self.ema < 1.0:
            raise ValueError(f"TrainConfig: ema must be in [0, 1), got {self.ema}")
        if self.synth_preset not in ("easy", "hard", "mix"):
            raise ValueError(f"TrainConfig: synth_preset must be easy, hard or mix, got {self.synth_preset!r}")
        LossConfig(**self.loss)  # unknown loss fields fail here

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict (tuples become lists)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "TrainConfig":
        """Inverse of :meth:`to_dict`; unknown keys raise ``ValueError``."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown TrainConfig fields: {unknown}")
        return cls(**data)

    def model_config_object(self) -> Any:
        """The ``ModelConfig`` of the preset with :attr:`model_config` applied."""
        from tcstereo_cli.model.config import ModelConfig
        from tcstereo_cli.model.registry import get_config

        try:
            base = get_config(self.preset).to_dict()
        except KeyError as err:
            raise ValueError(str(err).strip("'\"")) from None
        unknown = sorted(set(self.model_config) - set(base))
        if unknown:
            raise ValueError(f"TrainConfig.model_config: unknown ModelConfig fields {unknown}")
        return ModelConfig.from_dict({**base, **self.model_config})


def coarsest_norm_factor(config: ModelConfig) -> int:
    """How many times smaller than the network's input its coarsest instance-normalised map is.

    Instance norm (non-affine, no running statistics) needs more than one element per channel,
    in training and validation alike; torch raises "Expected more than 1 spatial element"
    otherwise. With TDC (``config.tdc``) the coarsest such map is the completion's third
    level (``conv_8_16`` / ``conv_16_16``, a quarter of the feature grid: 1/32 of the input for
    ``fast``, 1/16 for ``official``); without it, the first decoder step of the dual-space
    gradient refiner (``gradient_refiner.conv_16_8``, half the feature grid); without either,
    the matching-feature head (the feature grid, ``config.factor``).
    """
    if config.tdc:
        return 4 * config.factor
    if config.dual_space:
        return 2 * config.factor
    return config.factor


def option_name(field_name: str) -> str:
    """The ``tcstereo train`` option that sets TrainConfig field (or :func:`train` setting)
    ``field_name``: ``--val-every``, ``--init`` for ``init_weights``; a field without an option
    (:data:`LIBRARY_ONLY_FIELDS`) by its own name."""
    if field_name in LIBRARY_ONLY_FIELDS:
        return field_name
    return "--init" if field_name == "init_weights" else "--" + field_name.replace("_", "-")


def option_value(config: TrainConfig, field_name: str) -> str:
    """A field of ``config`` as ``tcstereo train`` takes it after its option, for messages:
    ``32x64 (HxW)`` (sizes are height x width), ``easy,hard`` (``none``), ``the preset's own (5)``
    for iterations left to the preset."""
    value = getattr(config, field_name)
    if field_name == "iters" and value is None:
        return f"the preset's own ({config.model_config_object().iters})"
    if field_name == "init_weights" and value is None:
        return "none (from scratch)"
    if field_name == "val_presets":
        return ",".join(value) or "none"
    if field_name in ("crop", "val_size"):
        return f"{value[0]}x{value[1]} (HxW)"
    if isinstance(value, dict):
        return json.dumps(value, sort_keys=True)
    return str(value)


def one_cycle_factor(step: int, total: int, pct_start: float = 0.01, div: float = 25.0,
                     final_div: float = 1e4) -> float:
    """Learning-rate multiplier of the linear one-cycle schedule at ``step`` (0-based).

    Rises linearly from ``1/div`` to 1 over the first ``pct_start·(total-1)`` steps, then
    falls linearly to ``1/(div·final_div)`` at ``total - 1`` -- torch's ``OneCycleLR`` with
    ``anneal_strategy='linear'``, written as a pure function of the step so the schedule
    can be recomputed for a longer run on resume. The reference uses ``total = steps + 100``.
    """
    up_end = float(pct_start * total) - 1.0
    down_end = float(total) - 1.0
    lo, hi, end = 1.0 / div, 1.0, 1.0 / (div * final_div)
    if step <= up_end:
        return lo + (hi - lo) * (step / up_end if up_end > 0 else 1.0)
    frac = min((step - up_end) / max(down_end - up_end, 1e-12), 1.0)
    return hi + (end - hi) * frac


# ----------------------------------------------------------------------------- stop requests


class StopFlag:
    """Set by Ctrl-C / SIGTERM (or a caller) to stop after the current step, with a checkpoint."""

    def __init__(self) -> None:
        self.requested = False
        #: the signal that asked for the stop first (``signal.SIGINT`` / ``SIGTERM``), None if none did
        self.signum: int | None = None

    def request(self) -> None:
        """Ask the loop to save and stop after the step in progress."""
        self.requested = True


@contextlib.contextmanager
def _signals_handled_by(handler: Any) -> Iterator[None]:
    """SIGINT and SIGTERM handled by ``handler`` (a function, or ``signal.SIG_IGN``) in the block,
    the handlers put back after it. A signal the process was started ignoring (a background job of
    a script) stays ignored; off the main thread, where Python sets none, signals are left alone."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)
           if signal.getsignal(s) != signal.SIG_IGN}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _stop_on_signals(flag: StopFlag) -> contextlib.AbstractContextManager[None]:
    """First SIGINT / SIGTERM sets ``flag``; a second SIGINT raises ``KeyboardInterrupt``; later ones
    are ignored."""
    aborted = False

    def handler(signum: int, frame: Any) -> None:
        nonlocal aborted
        if aborted:  # the abort is under way: one more Ctrl-C does not cut its clean-up short
            return
        if flag.requested and signum == signal.SIGINT:
            aborted = True
            raise KeyboardInterrupt
        if flag.signum is None:
            flag.signum = signum
        flag.request()

    return _signals_handled_by(handler)


# ----------------------------------------------------------------------------- state files


def _rng_state() -> dict[str, Any]:
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    py = random.getstate()
    out: dict[str, Any] = {
        "torch": torch.get_rng_state(),
        "numpy": {"kind": kind, "keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos),
                  "has_gauss": int(has_gauss), "cached": float(cached)},
        "python": [py[0], list(py[1]), py[2]],
    }
    if torch.cuda.is_available():
        out["cuda"] = torch.cuda.get_rng_state_all()
    return out


def _set_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    n = state["numpy"]
    np.random.set_state((n["kind"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["cached"]))
    py = state["python"]
    random.setstate((py[0], tuple(py[1]), py[2]))
    if "cuda" in state and torch.cuda.is_available() and len(state["cuda"]) == torch.cuda.device_count():
        torch.cuda.set_rng_state_all(state["cuda"])


#: what a run writes before its first checkpoint: a folder holding these alone (a run stopped before it
#: saved one) is trained into afresh
_RUN_START_FILES = ("config.json", "train.csv", "log.jsonl")


def _not_a_run_start(out_dir: Path) -> list[str]:
    """The names in ``out_dir`` (sorted) that a run stopped before its first checkpoint does not
    leave: a new run would write over a user's files there (``val.csv`` deleted, ``train.csv``
    rewritten), the data folder given as ``--out``, or a finished run whose ``checkpoints/`` was
    deleted (its ``model.pt`` replaced). Hidden files and a ``checkpoints/`` holding nothing but the
    temporaries of a checkpoint a killed run was writing (:func:`~tcstereo_cli.io.atomic.is_temporary`)
    are left alone."""
    if not out_dir.is_dir():
        return []
    state = _state_path(out_dir).parent
    return sorted(p.name for p in out_dir.iterdir()
                  if not p.name.startswith(".") and p.name not in _RUN_START_FILES
                  and not (p == state and p.is_dir() and all(is_temporary(c.name) for c in p.iterdir())))


def _holds_a_run(out_dir: Path) -> OutputError:
    """The refusal of a fresh run into ``out_dir``, which holds a training state."""
    return OutputError(f"{out_dir}: already holds a training run; pass --resume to continue it or choose another --out")


def _state_path(out_dir: Path) -> Path:
    return out_dir / "checkpoints" / "last.pt"


def _read_state(out_dir: Path) -> dict[str, Any]:
    path = _state_path(out_dir)
    if not path.is_file():
        raise InputError(f"{path}: no training state to resume (run without --resume first)")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 - any unpickling fault means a bad file
        raise InputError(f"{path}: cannot read the training state ({type(err).__name__}: {err})") from None
    if not isinstance(obj, dict) or obj.get("format") != STATE_FORMAT or obj.get("version") != STATE_VERSION:
        raise InputError(f"{path}: not a tcstereo training state (format {STATE_FORMAT} v{STATE_VERSION})")
    return obj


def load_run_config(out_dir: str | Path) -> TrainConfig:
    """The :class:`TrainConfig` saved in a run folder's training state (for ``--resume``). It reads
    the folder without its lock: :func:`train` given a function of the saved settings reads them
    itself, once it holds the folder (as ``tcstereo train --resume`` does)."""
    return _saved_config(_read_state(Path(out_dir)), Path(out_dir))


def _saved_config(state: dict[str, Any], out_dir: Path) -> TrainConfig:
    """The :class:`TrainConfig` of the training ``state`` read from ``out_dir`` (:func:`_read_state`).

    Raises:
        InputError: ``OUT/checkpoints/last.pt: bad saved config (...)``.
    """
    try:
        return TrainConfig.from_dict(state["config"])
    except (KeyError, TypeError, ValueError) as err:
        raise InputError(f"{_state_path(out_dir)}: bad saved config ({err})") from None


def _train_folders(out_dir: Path) -> tuple[Path, ...]:
    """The folders a training run writes into: ``out_dir``, its ``checkpoints/`` and ``ema/``."""
    return out_dir, _state_path(out_dir).parent, out_dir / "ema"


def _remove_temporaries(out_dir: Path, lock: FolderLock, warn: Callable[[str], None] | None) -> None:
    """Remove the hidden temporaries that a run killed mid-write left in the run folder ``out_dir``
    (:func:`_train_folders`), whose ``lock`` this process holds
    (:func:`~tcstereo_cli.run_folder.remove_stale_temporaries`)."""
    found = [p for folder in _train_folders(out_dir) for p in temporaries(folder)]  # (and in disp/... of each: none)
    remove_stale_temporaries(out_dir, found, lock, warn, "tcstereo train")


# ----------------------------------------------------------------------------- logs


class _Logs:
    """Append-only CSV and JSON-lines logs (rank 0); truncated to the resumed step."""

    def __init__(self, out_dir: Path, start_step: int) -> None:
        self.train_csv = out_dir / "train.csv"
        self.val_csv = out_dir / "val.csv"
        self.jsonl = out_dir / "log.jsonl"
        self.train_rows: list[dict[str, Any]] = []
        self.val_rows: list[dict[str, Any]] = []
        self._val_fields: list[str] | None = None
        if start_step == 0:
            self.val_csv.unlink(missing_ok=True)
            self._rewrite(self.jsonl, "")
        if start_step > 0:
            self.train_rows = [r for r in self._read_csv(self.train_csv) if int(float(r["step"])) <= start_step]
            self.val_rows = [r for r in self._read_csv(self.val_csv) if int(float(r["step"])) <= start_step]
            records = []
            if self.jsonl.is_file():
                for line in self.jsonl.read_text().splitlines():
                    with contextlib.suppress(ValueError):
                        rec = json.loads(line)
                        if int(rec.get("step", 0)) <= start_step:
                            records.append(line)
            self._rewrite(self.jsonl, "\n".join(records) + ("\n" if records else ""))
        self._rewrite_csv(self.train_csv, list(_TRAIN_FIELDS), self.train_rows)
        if self.val_rows:
            self._val_fields = list(self.val_rows[0].keys())
            self._rewrite_csv(self.val_csv, self._val_fields, self.val_rows)

    @staticmethod
    def _read_csv(path: Path) -> list[dict[str, Any]]:
        if not path.is_file():
            return []
        with path.open(newline="") as f:
            return [dict(r) for r in csv.DictReader(f)]

    @staticmethod
    def _rewrite(path: Path, text: str) -> None:
        with atomic_write(path, "w") as f:
            f.write(text)

    def _rewrite_csv(self, path: Path, names: list[str], rows: list[dict[str, Any]]) -> None:
        with atomic_write(path, "w") as f:
            w = csv.DictWriter(f, fieldnames=names, extrasaction="ignore")
            w.writeheader()
            w.writerows(rows)

    def _append(self, path: Path, names: list[str], row: dict[str, Any]) -> None:
        try:
            with path.open("a", newline="") as f:
                csv.DictWriter(f, fieldnames=names, extrasaction="ignore").writerow(row)
            with self.jsonl.open("a") as f:
                f.write(json.dumps(row) + "\n")
        except OSError as err:
            raise OutputError(f"cannot write {path}: {err.strerror or err}") from None

    def train(self, row: dict[str, Any]) -> None:
        self.train_rows.append(row)
        self._append(self.train_csv, list(_TRAIN_FIELDS), {"kind": "train", **row})

    def val(self, row: dict[str, Any]) -> None:
        self.val_rows.append(row)
        if self._val_fields is None:
            self._val_fields = list(row.keys())
            self._rewrite_csv(self.val_csv, self._val_fields, [])
        self._append(self.val_csv, self._val_fields, {"kind": "val", **row})


def plot_curves(train_rows: list[dict[str, Any]], val_rows: list[dict[str, Any]], path: Path) -> Path:
    """Training loss (raw and smoothed) and validation EPE / ``|Δd|`` against the step, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    steps = np.array([float(r["step"]) for r in train_rows])
    loss = np.array([float(r["loss"]) for r in train_rows])
    if steps.size:
        ax1.plot(steps, loss, color="0.75", lw=0.8, label="loss")
        k = max(1, min(50, steps.size // 10))
        if k > 1:
            smooth = np.convolve(loss, np.ones(k) / k, mode="valid")
            ax1.plot(steps[k - 1:], smooth, color="C0", lw=1.5, label=f"mean of {k}")
        ax1.set_yscale("log")
    ax1.set_xlabel("step")
    ax1.set_title("training loss")
    ax1.legend(loc="upper right")
    if val_rows:
        vsteps = [float(r["step"]) for r in val_rows]
        keys = [k for k in val_rows[0] if k.endswith("/epe") or k.endswith("/abs_dd")]
        for i, key in enumerate(keys):
            ax2.plot(vsteps, [float(r[key]) for r in val_rows], marker="o", ms=3,
                     ls="-" if key.endswith("/epe") else "--", color=f"C{i // 2}", label=key)
        ax2.legend(loc="upper right")
    ax2.set_xlabel("step")
    ax2.set_ylabel("px")
    ax2.set_title("validation (held-out generated clips)")
    fig.tight_layout()
    try:
        atomic_save(path, lambda p: fig.savefig(p, dpi=110))
    finally:
        plt.close(fig)
    return path


# ----------------------------------------------------------------------------- steps


def training_predictor(
    net: nn.Module,
    iters: int,
    precision: str,
    device: str | torch.device,
    wrap: Callable[[nn.Module], nn.Module] | None = None,
) -> Predictor:
    """The :class:`~tcstereo_cli.model.predictor.Predictor` that :func:`train` runs clips through.

    The predictor moves ``net`` to ``device`` and sets its memory format (contiguous for
    fp32 on a CPU, channels_last otherwise); ``wrap`` (e.g. DistributedDataParallel) is
    applied after that, and the predictor runs the wrapped network. DDP must come last:
    it lays out its gradient buckets by the parameters' strides when it is built, and with
    a format changed afterwards torch warns "Grad strides do not match bucket view
    strides" and the averaged gradients of the 4-D weights come back permuted.

    Its ``min_coverage`` is 0: in training every frame after a clip's first uses the
    previous frame's output, however little of the frame its forward warp covers (SPEC
    section 5; the reference never falls back in training). The inference default (0.2)
    falls back per clip, which for a batch where some clips fall back runs the network a
    second time on the others: twice the cost of such a step, and not what the reference
    trains.
    """
    from tcstereo_cli.model.predictor import Predictor

    predictor = Predictor(net, iters=iters, precision=precision, device=device, min_coverage=0.0)
    if wrap is not None:
        predictor.model = wrap(predictor.model)
    return predictor


def _leaves_parameters_unused(config: ModelConfig, iters: int) -> bool:
    """Whether a training step of the network ``config`` at ``iters`` refinement iterations leaves
    some of its parameters without a gradient, which DistributedDataParallel must then be told
    (``find_unused_parameters``, at the price of a search of the autograd graph every step; told so
    of a network that uses them all, torch warns on every rank that it found none).

    Two parts can be left out, the same in every frame of a clip:

    * dual-space refinement's hidden-state updater (``state_updater``) at a single iteration: the
      state it makes feeds the next iteration's GRU, and the last one's is returned detached;
    * the context heads of the levels past the GRUs' (``n_gru_layers`` below 3): the net heads
      serve those levels only through TDC's completion, the input heads only through dual-space
      refinement's context, so a network without both leaves some (with neither, ``layer5`` too).

    No preset at its own iterations leaves any (the mask head without dual-space is used too):
    ``fast`` (2 GRU levels) has both components, the others 3 GRU levels.
    """
    if config.dual_space and iters == 1:
        return True
    return config.n_gru_layers < 3 and not (config.tdc and config.dual_space)


def _data_parallel(model: nn.Module, device: torch.device, find_unused: bool) -> nn.Module:
    """``model`` in DistributedDataParallel, on ``device`` (its process's); ``find_unused``:
    a step leaves parameters without a gradient (:func:`_leaves_parameters_unused`)."""
    return torch.nn.parallel.DistributedDataParallel(
        model, device_ids=[device.index] if device.type == "cuda" else None, find_unused_parameters=find_unused
    )


#: what torch says when the learning rate is scheduled after a step whose update was skipped: the
#: gradient scaler skips the first steps of an fp16 run (and a non-finite gradient any step) by design,
#: while the one-cycle schedule goes on with the step count
_SKIPPED_UPDATE_WARNING = r"Detected call of `lr_scheduler\.step\(\)` before `optimizer\.step\(\)`"


def _schedule_step(scheduler: torch.optim.lr_scheduler.LRScheduler) -> None:
    """Advance the learning-rate schedule by one step, whether or not the step updated the
    weights, without torch's warning about an optimiser step that did not run
    (:data:`_SKIPPED_UPDATE_WARNING`); any other warning is let through."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=_SKIPPED_UPDATE_WARNING, category=UserWarning)
        scheduler.step()


def _batch_or_fault(stream: ClipStream, step: int) -> tuple[Batch | None, str | None]:
    """The batch of ``step`` and None, or None and the one-line message of the data fault
    (:class:`InputError`: a bad frame file, no valid ground truth, ...) that stopped it."""
    try:
        return stream.batch_at(step), None
    except InputError as err:
        return None, str(err)


def train_step(
    model: nn.Module,
    predictor: Any,
    batch: Batch,
    optimizer: torch.optim.Optimizer,
    scaler: torch.amp.GradScaler,
    loss_config: LossConfig,
    grad_clip: float,
    ddp: bool = False,
) -> dict[str, float]:
    """One optimiser step on a batch of clips (see the module docstring).

    Args:
        model: the network being trained (DDP-wrapped when ``ddp``), in train mode.
        predictor: a :class:`~tcstereo_cli.model.predictor.Predictor` around ``model``.
        batch: clips (:mod:`tcstereo_cli.train.data`), on the predictor's device.
        optimizer, scaler: AdamW and the (possibly disabled) gradient scaler.
        loss_config: loss weights. grad_clip: max gradient norm.
        ddp: synchronise gradients on the last frame only.
    Returns:
        the loss parts averaged over the frames, plus ``grad_norm`` and ``skipped``
        (1.0 when a non-finite gradient skipped the update).
    """
    T = batch["left"].shape[1]
    optimizer.zero_grad(set_to_none=True)
    state = predictor.init_state()
    sums: dict[str, float] = {}
    for t in range(T):
        sync = contextlib.nullcontext() if (not ddp or t == T - 1) else model.no_sync()  # type: ignore[operator]
        with sync:
            pred, state = predictor.step(
                batch["left"][:, t], batch["right"][:, t], state,
                K=batch["K"], baseline=batch["baseline"], T_world_cam=batch["T_world_cam"][:, t], grad=True,
            )
            loss, parts = frame_loss(pred.aux, batch["disp"][:, t], batch["valid"][:, t], loss_config)
            scaler.scale(loss / T).backward()
        for k, v in parts.items():
            sums[k] = sums.get(k, 0.0) + v / T
    scaler.unscale_(optimizer)
    params = [p for g in optimizer.param_groups for p in g["params"] if p.grad is not None]
    norm = torch.nn.utils.clip_grad_norm_(params, grad_clip)
    finite = bool(torch.isfinite(norm))
    if scaler.is_enabled():
        scaler.step(optimizer)  # skips the update itself when gradients are not finite
    elif finite:
        optimizer.step()
    scaler.update()
    sums["grad_norm"] = float(norm)
    sums["skipped"] = 0.0 if finite else 1.0
    return sums


def validate(
    model: nn.Module,
    clips: dict[str, Batch],
    iters: int,
    precision: str,
    device: torch.device,
) -> dict[str, float]:
    """EPE, >3px and ``|Δd|`` of the temporal model (true poses) on held-out clips.

    Each clip is streamed from its first frame as at inference; accuracy pools frames
    and temporal consistency pools consecutive pairs with :func:`tcstereo_cli.metrics.aggregate`
    (alignment by the ground-truth disparity and poses, i.e. static-scene projection).

    Returns:
        ``{"<preset>/epe", "<preset>/bad3", "<preset>/abs_dd"}`` for every preset in ``clips``.
    """
    from tcstereo_cli.geometry.camera import StereoCalibration
    from tcstereo_cli.metrics import aggregate, disparity_metrics, temporal_metrics
    from tcstereo_cli.model.predictor import Predictor

    was_training = model.training
    model.eval()
    predictor = Predictor(model, iters=iters, precision=precision, device=device)
    out: dict[str, float] = {}
    try:
        for preset, b in clips.items():
            B, T = b["left"].shape[:2]
            state = predictor.init_state()
            preds = []
            for t in range(T):
                p, state = predictor.step(b["left"][:, t].to(device), b["right"][:, t].to(device), state,
                                          K=b["K"], baseline=b["baseline"], T_world_cam=b["T_world_cam"][:, t])
                preds.append(p.disparity[:, 0].float().cpu().numpy())
            gt = b["disp"][:, :, 0].cpu().numpy() * b["valid"][:, :, 0].cpu().numpy()
            poses = b["T_world_cam"].cpu().numpy()
            acc, tmp = [], []
            for i in range(B):
                K = b["K"][i].cpu().double().numpy()
                calib = StereoCalibration(K[0, 0], K[1, 1], K[0, 2], K[1, 2], float(b["baseline"][i]))
                for t in range(T):
                    acc.append(disparity_metrics(preds[t][i], gt[i, t]))
                    if t + 1 < T:
                        tmp.append(temporal_metrics(preds[t][i], preds[t + 1][i], gt[i, t], poses[i, t],
                                                    poses[i, t + 1], calib)["all"])
            a = aggregate(acc)
            out[f"{preset}/epe"] = a["epe"]
            out[f"{preset}/bad3"] = a["bad3"]
            out[f"{preset}/abs_dd"] = aggregate(tmp, "temporal")["abs_dd"] if tmp else float("nan")
    finally:
        model.train(was_training)
    return out


# ----------------------------------------------------------------------------- the run


@dataclass
class TrainResult:
    """What :func:`train` did.

    Attributes:
        step: completed optimiser steps (in total, over all sessions).
        interrupted: stopped early by a stop request (a checkpoint was written).
        steps_per_s: training steps per second of this session (validation excluded); 0.0 for
            a session that trained no step.
        last_train: the last training record: that of the run's last step, from ``train.csv``,
            for a session that trained none (a stopped run resumed at its own ``steps``, which
            only exports). last_val: the last validation, or None.
        weights: paths of the exported weights (``model.pt``, ``model_fp16.pt``, and with
            ``ema`` the same under ``ema_`` keys), empty when interrupted or not rank 0.
        model: the trained network (unwrapped).
        config: the run's settings: on resume, the saved ones with the :data:`RESUMABLE_OVERRIDES`
            given anew.
        unchanged: a resume of a finished run at its own ``steps``: nothing was done and no
            file was written; ``weights``, ``last_train`` and ``last_val`` are those the run
            finished with (its ``summary.json``), ``model`` holds its trained weights.
    """

    step: int
    interrupted: bool
    steps_per_s: float
    last_train: dict[str, float]
    last_val: dict[str, float] | None
    weights: dict[str, Path]
    model: nn.Module
    config: TrainConfig
    unchanged: bool = False


def _finished_summary(out: Path) -> dict[str, Any] | None:
    """The ``summary.json`` of the run in ``out`` when it says the run finished and exported
    its weights (at its ``step``), or None: never finished, or stopped early."""
    try:
        summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(summary, dict) or summary.get("interrupted") is not False:
        return None
    return summary if isinstance(summary.get("step"), int) else None


def _last_record(rows: list[dict[str, Any]]) -> dict[str, float]:
    """The last of the training records ``rows`` (``train.csv``'s, read back as text, or as made)
    as :func:`train` makes one: numbers (``step`` a whole one), the fields it left empty left out;
    ``{}`` when there is none."""
    record: dict[str, float] = {}
    for name, value in (rows[-1] if rows else {}).items():
        if name in _TRAIN_FIELDS and value not in ("", None):
            with contextlib.suppress(TypeError, ValueError):
                record[name] = int(float(value)) if name == "step" else float(value)
    return record


def _earlier_figures(out: Path, step: int, rows: list[dict[str, Any]]) -> dict[str, float]:
    """``steps_per_s`` and ``session_train_s`` for the ``summary.json`` of a session that trained
    no step (a stopped run resumed at its own step, which only exports its weights): those of the
    ``summary.json`` it replaces when that one ended at this ``step`` (the session that trained up
    to it, or one that kept its figures so), else those of the whole run, from its training
    records ``rows`` (``data_s + compute_s`` of each step)."""
    try:
        earlier = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        earlier = None
    if isinstance(earlier, dict) and earlier.get("step") == step:
        kept = [earlier.get(k) for k in ("steps_per_s", "session_train_s")]
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in kept):
            return {"steps_per_s": float(kept[0]), "session_train_s": float(kept[1])}
    seconds = 0.0
    for row in rows:
        with contextlib.suppress(TypeError, ValueError):
            seconds += float(row.get("data_s") or 0.0) + float(row.get("compute_s") or 0.0)
    return {"steps_per_s": len(rows) / seconds if seconds else 0.0, "session_train_s": seconds}


def _unchanged_result(summary: dict[str, Any], model: nn.Module, config: TrainConfig) -> TrainResult:
    """What :func:`train` returns for a finished run resumed at its own ``steps`` (its settings
    ``config``): what it finished with, nothing done."""
    last_val = summary.get("last_val")
    return TrainResult(
        step=summary["step"], interrupted=False, steps_per_s=0.0,
        last_train=dict(summary.get("last_train") or {}),
        last_val=dict(last_val) if isinstance(last_val, dict) else None,
        weights={k: Path(v) for k, v in (summary.get("weights") or {}).items()},
        model=model, config=config, unchanged=True,
    )


def _recorded_commands(out: Path, saved: dict[str, Any]) -> tuple[str | None, list[str | None]]:
    """The command that made the run in ``out`` and those that resumed it so far: from its
    training state, or (a state written before it kept them) from its ``config.json``."""
    if "command" in saved:
        return saved.get("command"), list(saved.get("resumed_with") or [])
    try:
        recorded = json.loads((out / "config.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None, []
    if not isinstance(recorded, dict):
        return None, []
    return recorded.get("command"), list(recorded.get("resumed_with") or [])


def _data_fault_message(fault: str, step: int, state: Path) -> str:
    """The one-line error of a data fault met making the batch of step ``step + 1``, the
    training state of step ``step`` being saved in ``state``."""
    return (f"{fault} (making the batch of step {step + 1}); the training state of step {step} is saved in "
            f"{state}: fix the data, then continue with --resume")


def _check_resume(saved: TrainConfig, given: TrainConfig) -> TrainConfig:
    """``saved`` with the :data:`RESUMABLE_OVERRIDES` of ``given``; any other field that differs
    is an :class:`InputError` naming each by its option and value."""
    def same(name: str) -> bool:
        a, b = getattr(saved, name), getattr(given, name)
        if name == "data" and a != b:
            # a run saved with relative folders (before they were stored resolved) is the same
            # data when those folders resolve, from here, to the given ones
            return resolve_data_spec(a) == resolve_data_spec(b)
        return a == b

    diff = [f.name for f in fields(TrainConfig) if f.name not in RESUMABLE_OVERRIDES and not same(f.name)]
    if diff:
        changed = "; ".join(f"{option_name(name)} {option_value(given, name)}, but the run was trained with "
                            f"{option_value(saved, name)}" for name in diff)
        free = [option_name(name) for name in RESUMABLE_OVERRIDES + RESUMABLE_SETTINGS]
        raise InputError(f"--resume: {changed}; only {', '.join(free[:-1])} and {free[-1]} may change")
    return replace(saved, **{k: getattr(given, k) for k in RESUMABLE_OVERRIDES})


def _progress(enabled: bool, total: int, start: int) -> Any:
    if not enabled:
        return None
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    bar = Progress(
        TextColumn("train"), BarColumn(), MofNCompleteColumn(),
        TextColumn("loss {task.fields[loss]}  epe {task.fields[epe]}  {task.fields[speed]}"),
        TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
        console=Console(stderr=True),
    )
    bar.add_task("train", total=total, completed=start, loss="-", epe="-", speed="")
    return bar


def _init_lineage(config: TrainConfig, recorded: dict[str, Any] | None) -> dict[str, Any] | None:
    """What a fine-tuning run started from: ``{"path", "format", "sha256", "steps", ...}``.

    Recorded in the training state when the run starts; a state written before that was
    recorded falls back to reading the ``init_weights`` file's description at export.
    """
    if recorded is not None or not config.init_weights:
        return recorded
    from tcstereo_cli.model.tcstereo import TCStereo
    from tcstereo_cli.model.weights import load_weights

    return {"path": str(config.init_weights), **load_weights(TCStereo(config.model_config_object()), config.init_weights)}


def _export_weights(model: nn.Module, config: TrainConfig, out_dir: Path, step: int, command: str | None,
                    last_val: dict[str, float] | None, init: dict[str, Any] | None = None,
                    ema_decay: float | None = None, resumed_with: list[str | None] | None = None) -> dict[str, Path]:
    """Release files of ``model`` in ``out_dir``; ``ema_decay`` marks a moving average's.
    ``command`` made the run; ``resumed_with``, the commands that resumed it, are recorded beside it."""
    from tcstereo_cli.model.weights import export_weights

    init = _init_lineage(config, init)
    init_steps = (init or {}).get("steps") or 0
    recipe: dict[str, Any] = {"command": command}
    if resumed_with:
        recipe["resumed_with"] = list(resumed_with)
    extra = {
        "recipe": {**recipe, "config": config.to_dict()},
        "steps": step,
        "total_steps": step + int(init_steps),
        "init": init,
        "validation": last_val,
        "trained_with": "tcstereo train",
    }
    if ema_decay is not None:
        extra["ema_decay"] = ema_decay
    files, _ = export_weights(out_dir, model, config.preset, extra)
    return files


def train(
    config: TrainConfig | Callable[[TrainConfig], TrainConfig],
    out_dir: str | Path,
    resume: bool = False,
    device: str | torch.device = "auto",
    quiet: bool = False,
    command: str | None = None,
    stop: StopFlag | None = None,
    on_step: Callable[[int, dict[str, float]], None] | None = None,
    warn: Callable[[str], None] | None = None,
) -> TrainResult:
    """Train (or resume training) a TC-Stereo model; see the module docstring.

    Args:
        config: the run's settings. On resume they must equal the saved ones except
            :data:`RESUMABLE_OVERRIDES`; or, on resume only, a function that makes them from the
            saved ones, called once the run folder is locked, before anything else is read there
            (``tcstereo train --resume`` applies the options given anew: reading the saved
            settings first, with :func:`load_run_config`, would read a state that another run
            still writing the folder may replace).
        out_dir: run folder (created). A folder holding a run needs ``resume=True``. While it
            runs, rank 0 holds the folder's :class:`~tcstereo_cli.run_folder.FolderLock` (taken
            before any rank reads the folder); once the run's checks pass, it removes the hidden
            temporaries a run killed mid-write left there.
        resume: continue from ``OUT/checkpoints/last.pt``. A finished run resumed at its own
            ``steps`` writes nothing and returns at once (``TrainResult.unchanged``).
        device: ``auto``, ``cpu``, ``cuda`` (DDP ranks use ``cuda:LOCAL_RANK``).
        quiet: no progress bar.
        command: the command line, stored as the recipe.
        stop: a :class:`StopFlag` (Ctrl-C and SIGTERM also set it).
        on_step: called after every step with ``(steps_done, record)``; under DDP the
            record's loss parts are the mean over the ranks.
        warn: called (on rank 0) with each note about the data, e.g. the sequences left out
            for being shorter than ``frames``, and about temporaries of a killed run left in
            ``out_dir`` because a file system without locks cannot tell them stale.
    Returns:
        :class:`TrainResult`.
    Raises:
        InputError: resume without a state, or with changed settings; bad data folders;
            a bad data file met when a batch is made (the state of the last completed step
            is saved first, and the message says so).
        OutputError: an existing run without ``resume``; unwritable output; the folder is in use
            by another command, naming it (``OUT is in use by another tcstereo train; ...``).
        TypeError: a function for ``config`` without ``resume``.
    """
    with contextlib.ExitStack() as held:  # the run folder's lock and the signal handlers, let go however train ends
        return _train(config, out_dir, resume, device, quiet, command, stop, on_step, warn, held)


def _train(
    wanted: TrainConfig | Callable[[TrainConfig], TrainConfig],
    out_dir: str | Path,
    resume: bool,
    device: str | torch.device,
    quiet: bool,
    command: str | None,
    stop: StopFlag | None,
    on_step: Callable[[int, dict[str, float]], None] | None,
    warn: Callable[[str], None] | None,
    held: contextlib.ExitStack,
) -> TrainResult:
    """:func:`train`; rank 0 enters the :class:`~tcstereo_cli.run_folder.FolderLock` of the run
    folder into ``held``, before any rank reads or writes anything there."""
    from tcstereo_cli.model.predictor import resolve_device, resolve_precision
    from tcstereo_cli.model.tcstereo import TCStereo

    if callable(wanted) and not resume:
        raise TypeError("train: a new run needs its TrainConfig (a function of the saved settings is for resume)")
    out = Path(out_dir)
    base_device = resolve_device(device)
    dist = init_distributed(base_device)
    dev = process_device(base_device, dist)
    if dev.type == "cuda":
        torch.cuda.set_device(dev)
    # another tcstereo train (or run) writing the folder, a --resume of it included, is refused
    # before any rank reads anything there; a folder yet to be made is locked once made (below)
    lock: FolderLock | None = None
    with reported_once(dist, dev):
        if dist.is_main and out.is_dir():
            lock = held.enter_context(FolderLock(out, option="--out", command="tcstereo train"))
    # the checks of the settings, the state and the data: every rank makes them, and when one
    # fails every rank stops with it, reported once (by rank 0), before the first collective of DDP
    with reported_once(dist, dev):
        saved = None
        if resume:
            saved = _read_state(out)
            recorded = _saved_config(saved, out)
            config = _check_resume(recorded, wanted(recorded) if callable(wanted) else wanted)
            trained_on = int(saved.get("world_size", dist.world_size))  # states before it was recorded: not checked
            if trained_on != dist.world_size:
                raise InputError(f"{out}: the run trained on {trained_on} process(es) and this is {dist.world_size}; "
                                 f"resume it on {trained_on} (torchrun --nproc_per_node {trained_on}): each process's "
                                 "clips, and the batch, depend on their number")
            at = int(saved["step"])
            summary = _finished_summary(out)
            finished = summary is not None and summary["step"] == at
            if config.steps < at:  # a run cannot go back: its weights are those of step `at`
                end = "" if finished else f", or --steps {at} to end it there and export its weights"
                raise InputError(f"{out}: the run is at step {at}, past --steps {config.steps}; --steps must be "
                                 f"larger than {at} to continue it{end}")
            if config.steps == at and finished:
                # nothing to do and nothing written: its weights, logs and recipe stay as they are (an
                # interrupted run resumed at its own step, by contrast, ends its schedule there and exports)
                done = TCStereo(config.model_config_object())
                done.load_state_dict(saved["model"])
                return _unchanged_result(summary, done, config)
        elif _state_path(out).exists():
            raise _holds_a_run(out)
        elif (other := _not_a_run_start(out)):
            raise OutputError(f"{out}: holds {', '.join(other[:3])}{', ...' if len(other) > 3 else ''} and no "
                              f"training state ({_state_path(out).relative_to(out)}); a run would write over "
                              "them: choose an empty or new --out")
        else:
            # folders stored absolute, so that --resume works from any working directory
            config = replace(wanted, data=resolve_data_spec(wanted.data))
        # the recipe: the command that made the run; the commands that resumed it beside it
        resumed_with: list[str | None] = []
        if saved is not None:
            first_command, resumed_with = _recorded_commands(out, saved)
            resumed_with = [*resumed_with, command]
            command = first_command
        loss_config = LossConfig(**config.loss)
        precision = resolve_precision(config.precision, dev)

        torch.manual_seed(config.seed)
        model = TCStereo(config.model_config_object())
        init: dict[str, Any] | None = saved.get("init") if saved is not None else None
        if config.init_weights and saved is None:
            from tcstereo_cli.model.weights import load_weights

            init = {"path": str(config.init_weights), **load_weights(model, config.init_weights)}
        iters = config.iters or model.config.iters
        model.to(dev)  # its memory format is the predictor's to set (training_predictor)
        optimizer = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=config.weight_decay, eps=1e-8)
        total = config.steps + 100
        scheduler = torch.optim.lr_scheduler.LambdaLR(
            optimizer, lambda s: one_cycle_factor(s, total, config.pct_start)
        )
        scaler = torch.amp.GradScaler(dev.type, enabled=precision == "fp16")
        ema = WeightEMA(model, config.ema) if config.ema else None
        start = 0
        if saved is not None:
            model.load_state_dict(saved["model"])
            if ema is not None:
                ema.load_state_dict(saved["ema"])
            optimizer.load_state_dict(saved["optimizer"])
            scheduler.load_state_dict(saved["scheduler"])
            scaler.load_state_dict(saved["scaler"])
            _set_rng_state(saved["rng"])
            start = int(saved["step"])
            # the coming step's rate from this schedule: the optimiser holds the saved one, of the old length
            # when --steps changed (the same value when it did not: the same expression of the same step)
            for group, base in zip(optimizer.param_groups, scheduler.base_lrs):
                group["lr"] = base * one_cycle_factor(start, total, config.pct_start)
        model.train()
        specs = parse_data_spec(config.data)
        sources = build_sources(specs, config.frames, config.crop, config.synth_preset, dev,
                                norm_factor=coarsest_norm_factor(model.config), network=config.preset)
    with reported_once(dist, dev):  # once every rank passed its checks: a refused run leaves no folder behind
        if dist.is_main:
            make_output_folder(out)
            if lock is None:
                lock = held.enter_context(FolderLock(out, option="--out", command="tcstereo train"))
                if _state_path(out).exists():  # another train made the folder and ran after the checks above
                    raise _holds_a_run(out)
                if (other := _not_a_run_start(out)):  # or another command wrote into it meanwhile
                    raise OutputError(f"{out}: holds {', '.join(other)}, written since the checks above; "
                                      "choose an empty or new --out")
            _remove_temporaries(out, lock, warn)
    wrap = functools.partial(_data_parallel, device=dev, find_unused=_leaves_parameters_unused(model.config, iters))
    predictor = training_predictor(model, iters, precision, dev, wrap=wrap if dist.enabled else None)
    net: nn.Module = predictor.model
    if dist.is_main and warn is not None:
        for source in sources:
            for note in source.notes:
                warn(note)
    stream = ClipStream(sources, [s.weight for s in specs], config.batch, config.seed, dist.rank, dev)

    logs = _Logs(out, start) if dist.is_main else None
    if dist.is_main:
        with atomic_write(out / "config.json", "w") as f:
            recipe: dict[str, Any] = {"command": command}
            if resumed_with:
                recipe["resumed_with"] = resumed_with
            json.dump({**recipe, "config": config.to_dict(), "world_size": dist.world_size,
                       "device": str(dev), "precision": precision}, f, indent=2)
            f.write("\n")
    val_clips: dict[str, Batch] | None = None
    last_val: dict[str, float] | None = None
    if logs is not None and logs.val_rows:
        last_val = {k: float(v) for k, v in logs.val_rows[-1].items() if k != "step"}
    elapsed0 = float(saved.get("elapsed_s", 0.0)) if saved is not None else 0.0
    t_session = time.perf_counter()
    train_time = 0.0
    steps_here = 0
    speed_ema: float | None = None
    record: dict[str, float] = {}
    flag = stop or StopFlag()

    def save_state(step: int) -> None:
        if not dist.is_main:
            return
        obj = {
            "format": STATE_FORMAT, "version": STATE_VERSION, "step": step, "config": config.to_dict(),
            "model": model.state_dict(), "optimizer": optimizer.state_dict(), "scheduler": scheduler.state_dict(),
            "scaler": scaler.state_dict(), "rng": _rng_state(),
            "elapsed_s": elapsed0 + time.perf_counter() - t_session, "init": init,
            "ema": ema.state_dict() if ema is not None else None,
            "command": command, "resumed_with": resumed_with, "world_size": dist.world_size,
        }
        atomic_dump(_state_path(out), lambda f: torch.save(obj, f))

    def run_validation(step: int) -> None:
        nonlocal val_clips, last_val
        if not dist.is_main or logs is None:
            return
        if val_clips is None:
            val_clips = make_validation_clips(config.val_presets, config.val_clips, config.val_frames,
                                              config.val_size, dev)
        last_val = validate(model, val_clips, iters, precision, dev)
        if ema is not None:
            averaged = validate(ema.averaged_model(model), val_clips, iters, precision, dev)
            last_val.update({f"ema/{k}": v for k, v in averaged.items()})
        logs.val({"step": step, **last_val})
        plot_curves(logs.train_rows, logs.val_rows, out / "curves.png")

    bar = _progress(dist.is_main and not quiet, config.steps, start)
    interrupted = False
    step = start
    signals = held.enter_context(contextlib.ExitStack())  # the loop's handler, then what follows it
    signals.enter_context(_stop_on_signals(flag))
    with bar if bar is not None else contextlib.nullcontext():
        # The batch of the coming step is made at the end of the step before it (after its
        # on_step), so that its fault flag travels in the same all-reduce as the stop flag; only
        # the first batch of a session needs a reduction of its own. Making a batch leaves the
        # global RNGs alone (ClipStream.batch_at draws from generators of its own), so the state
        # saved on a fault, the current one, is that of the last completed step.
        t0 = time.perf_counter()
        batch, fault = _batch_or_fault(stream, step) if step < config.steps else (None, None)
        data_s = time.perf_counter() - t0
        some_fault = any_true(fault is not None, dist, dev)
        while step < config.steps:
            if some_fault:  # every rank stops when one cannot make its batch
                fault = first_message(fault, dist, dev, some=True)
                save_state(step)
                barrier(dist)
                message = _data_fault_message(str(fault), step, _state_path(out))
                raise InputError(message) if dist.is_main else ReportedByRankZero(message)
            t1 = time.perf_counter()
            lr = optimizer.param_groups[0]["lr"]
            parts = mean_over_ranks(
                train_step(net, predictor, batch, optimizer, scaler, loss_config, config.grad_clip, dist.enabled),
                dist, dev,
            )
            _schedule_step(scheduler)
            if ema is not None:
                ema.update(model)
            step += 1
            dt = data_s + time.perf_counter() - t1
            parts.update(data_s=data_s, compute_s=dt - data_s)
            train_time += dt
            steps_here += 1
            speed_ema = 1.0 / dt if speed_ema is None else 0.9 * speed_ema + 0.1 / dt
            record = {"step": step, "time_s": round(elapsed0 + time.perf_counter() - t_session, 3), "lr": lr,
                      "loss": parts["total"], **{k: parts[k] for k in _TRAIN_FIELDS if k in parts},
                      "steps_per_s": speed_ema}
            if logs is not None:
                logs.train(record)
            if bar is not None:
                bar.update(bar.task_ids[0], completed=step, loss=f"{parts['total']:.3f}", epe=f"{parts['epe']:.2f}",
                           speed=f"{speed_ema:.2f} steps/s" if speed_ema >= 1 else f"{1 / speed_ema:.1f} s/step")
            if on_step is not None:
                on_step(step, record)
            # the next batch (none after the last step, nor when this rank stops anyway), then
            # one all-reduce for both flags
            batch = fault = None
            if step < config.steps and not flag.requested:
                t0 = time.perf_counter()
                batch, fault = _batch_or_fault(stream, step)
                data_s = time.perf_counter() - t0
            stopping, some_fault = any_true_each([flag.requested, fault is not None], dist, dev)
            # validate before saving the state of this step: a resume starts after the saved step,
            # so a validation due at it must already be in val.csv
            if config.val_presets and config.val_every and step % config.val_every == 0 and step < config.steps:
                run_validation(step)
            if config.ckpt_every and step % config.ckpt_every == 0 or stopping or step == config.steps:
                save_state(step)
            if stopping and step < config.steps:
                interrupted = True
                break
    signals.close()
    if interrupted:  # its checkpoint is saved: curves.png and summary.json are written, whatever Ctrl-C comes
        signals.enter_context(_signals_handled_by(signal.SIG_IGN))
    weights: dict[str, Path] = {}
    if not interrupted:
        if config.val_presets and (not logs or not logs.val_rows or int(float(logs.val_rows[-1]["step"])) != step):
            run_validation(step)
        if dist.is_main:
            weights = _export_weights(model, config, out, step, command, last_val, init, resumed_with=resumed_with)
            if ema is not None:
                files = _export_weights(ema.averaged_model(model), config, out / "ema", step, command, last_val, init,
                                        ema_decay=config.ema, resumed_with=resumed_with)
                weights.update({f"ema_{k}": v for k, v in files.items()})
            if logs is not None:
                plot_curves(logs.train_rows, logs.val_rows, out / "curves.png")
    elif dist.is_main and logs is not None:
        plot_curves(logs.train_rows, logs.val_rows, out / "curves.png")
    barrier(dist)
    figures = {"steps_per_s": steps_here / train_time if train_time else 0.0, "session_train_s": train_time}
    if not steps_here and logs is not None:  # a session that only exported: the run's last step is the record
        record = _last_record(logs.train_rows)
        figures = _earlier_figures(out, step, logs.train_rows)
    if dist.is_main:
        summary = {"step": step, "interrupted": interrupted, **figures, "last_train": record, "last_val": last_val,
                   "weights": {k: str(v) for k, v in weights.items()}}
        with atomic_write(out / "summary.json", "w") as f:
            json.dump(summary, f, indent=2, default=float)
            f.write("\n")
    return TrainResult(
        step=step, interrupted=interrupted,
        steps_per_s=steps_here / train_time if train_time else 0.0,
        last_train=record, last_val=last_val, weights=weights, model=model, config=config,
    )
