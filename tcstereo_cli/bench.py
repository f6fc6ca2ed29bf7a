"""``tcstereo bench``: every method on the same held-out sequences, measured in one run.

What is measured, and how:

* **Sequences.** Synthetic ``easy`` and ``hard`` sequences (seeds
  :data:`SYNTH_SEEDS`, 9001 and 9002, reserved for evaluation and never used
  for training) generated with :func:`tcstereo_cli.synth.sequence.write_sequence`
  and cached under ``OUT/data/`` (reused when the same preset, seed, size and
  frame count were generated before), plus any sequence folders the user gives
  (layout of ``docs/architecture.md``; the first ``frames`` frames are used).
* **Methods** (:data:`METHOD_KEYS`): TC-Stereo in temporal mode with the
  sequence's true poses; the same weights in single-frame mode; the all-off
  ``raft_baseline`` network at N = 5 and N = 32 iterations (its shipped weights
  when present, else a seeded random initialisation, reported as
  ``untrained``: its accuracy means nothing, its speed does); OpenCV SGBM with
  holes filled. A ``--weights`` or ``--raft-weights`` file that its methods cannot load
  (corrupt, truncated, a folder, a FIFO, tensors of another architecture), or that holds
  another network than its rows name (:data:`ROW_NETWORKS`: TC-Stereo with every component
  on, the baseline with every one off), is refused before anything is generated or run
  (:func:`check_weights`); a method without weights (none given,
  none shipped) is *skipped* with the reason; one that fails is reported as *failed* with the
  error line.
* **Isolation.** Each (method, sequence) runs in a fresh child process
  (:func:`tcstereo_cli.perf.run_measured` starting :func:`worker_main`) which
  calls :func:`tcstereo_cli.pipeline.run_sequence`, so peak memories do not
  mix and every method pays its own start-up.
* **Accuracy and temporal consistency**: :func:`tcstereo_cli.evaluation.evaluate`
  of the written disparity folder against the ground truth: the metrics of
  :func:`tcstereo_cli.eval_report.accuracy_per_frame` (EPE, >1px, >3px, D1) and
  :func:`~tcstereo_cli.eval_report.temporal_per_pair` (|Δd|, ReLU(Δe)) over all / occluded pixels.
* **Speed**: the pipeline's per-frame method time; ``ms_per_frame`` is the
  median over the frames after :data:`WARMUP_FRAMES` warm-up frames (all
  frames when there are no more than that), ``fps = 1000 / ms_per_frame``.
* **Peak memory**: the child's resident-set high-water mark right after the
  run (``VmHWM``), and on CUDA ``torch.cuda.max_memory_allocated``.
* **Compute efficiency**: the FLOP of one steady-state frame (frame
  :data:`FLOP_FRAME`, after the temporal state exists) counted by
  :func:`tcstereo_cli.perf.count_flops` around one ``method.step``, divided by
  ``ms_per_frame``, as a fraction of the sustained matrix-multiply rate
  measured after the methods (only when a network ran) in the same run on the same device
  (:func:`tcstereo_cli.perf.matmul_rate`): the fastest of the precisions the method's operators
  may run in (:func:`tcstereo_cli.perf.yardstick_rate`: its own, fp32, and tf32 on CUDA). A
  fraction above 1 can only come from the counting convention (fewer multiplications in a
  Winograd or FFT convolution than the counted direct one) or a busier machine while the
  yardstick ran; the row's notes say so and the tables mark it (:data:`OVER_ONE_MARK`).

Outputs in ``OUT``: ``results.json``, ``results.md``, ``plots/accuracy_vs_time.png``,
``plots/temporal_dd.png`` (each with a panel per sequence that has its data, and not written
when none has; the notes say what was left out and why), and per run
``runs/<sequence>/<method>/`` (the ``tcstereo run`` output folder: ``disp/*.npy``,
``run.json``) with the worker's ``bench_job.json`` / ``bench_result.json``. ``OUT`` is new, empty
or a folder a bench wrote (its ``results.json`` or :data:`PENDING_RECORD` says so): one holding
other files (a sequence folder, a ``results.md`` of the user's) is refused before anything is
generated (:func:`check_out_dir`), as every refusal is. A rerun into the
same ``OUT`` removes the plots and run folders the earlier ``results.json`` lists and it did
not write again (:func:`write_outputs`).

A bench stopped midway (Ctrl-C, SIGTERM, a fault in the parent) writes no ``results.json`` or
``results.md``: those of an earlier bench in ``OUT`` are withdrawn before the first run folder is
replaced, and :data:`PENDING_RECORD` lists, from then until the new results are written, the
outputs that record listed and the run folders this bench writes (:func:`_withdraw_record`). The
run folder of the method being run when it stopped is removed then; one a killed bench left is
found in that record by the next bench, which redoes it (a fresh folder) or removes it, with the
other folders neither bench's results list. A run folder holding files bench did not write (no
``bench_job.json``) is refused before any method runs, never deleted.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import statistics
import sys
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tcstereo_cli.allocator import keep_freed_memory
from tcstereo_cli.errors import CheckpointError, InputError, OutputError
from tcstereo_cli.io.atomic import atomic_files, atomic_write, is_temporary
from tcstereo_cli.io.disparity import list_frame_files, read_disparity
from tcstereo_cli.io.json_values import jsonable
from tcstereo_cli.model.config import SWITCHES
from tcstereo_cli.run_folder import utc_now
from tcstereo_cli.wording import inflect, plural

if TYPE_CHECKING:
    from tcstereo_cli.model.config import ModelConfig

__all__ = [
    "BENCH_OUTPUTS",
    "BenchConfig",
    "BenchResult",
    "BenchSequence",
    "METHOD_HELP",
    "METHOD_KEYS",
    "MethodSpec",
    "PENDING_RECORD",
    "RAFT_METHODS",
    "ROW_NETWORKS",
    "SYNTH_SEEDS",
    "TC_METHODS",
    "check_out_dir",
    "check_weights",
    "max_disp_for",
    "plan_methods",
    "plan_sequences",
    "prepare_sequences",
    "result_notes",
    "run_bench",
    "summary_tables",
    "worker_main",
    "write_outputs",
]

#: held-out synthetic sequences: preset -> seed (never used for training)
SYNTH_SEEDS: dict[str, int] = {"easy": 9001, "hard": 9002}
#: method key -> what it runs (``tcstereo bench --help`` lists them so), in table order
METHOD_HELP: dict[str, str] = {
    "tcstereo": "temporal, true poses",
    "tcstereo-single": "same weights, single frame",
    "raft-n5": "the all-off RAFT-Stereo-style baseline at 5 iterations",
    "raft-n32": "the same at 32 iterations",
    "sgbm": "OpenCV, holes filled",
}
#: method keys in table order
METHOD_KEYS: tuple[str, ...] = tuple(METHOD_HELP)
#: the methods of TC-Stereo's network (``--weights``)
TC_METHODS: frozenset[str] = frozenset({"tcstereo", "tcstereo-single"})
#: the methods of the RAFT-Stereo-style baseline (``--raft-weights``)
RAFT_METHODS: frozenset[str] = frozenset({"raft-n5", "raft-n32"})
WARMUP_FRAMES = 2
#: the frame whose FLOP are counted (index 1: the first with a temporal state)
FLOP_FRAME = 1
#: seed of the untrained raft_baseline initialisation
UNTRAINED_SEED = 0
#: checkpoint option -> whether the network its rows name has every one of the method switches on
#: (:data:`~tcstereo_cli.model.config.SWITCHES`)
#: (``--weights``: TC-Stereo, e.g. ``official``, ``fast``) or every one off (``--raft-weights``: the
#: RAFT-Stereo-style baseline, ``raft_baseline`` and the paper's settings A and B); the width of
#: the layers is the checkpoint's, as ``fast`` is TC-Stereo narrowed
ROW_NETWORKS: dict[str, bool] = {"--weights": True, "--raft-weights": False}
DEFAULT_SIZE = (640, 480)
DEFAULT_FRAMES = 20
QUICK_SIZE = (160, 120)
QUICK_FRAMES = 6
_GT_FOLDERS = ("disp", "occ", "oov", "flow", "flow_valid")
#: appended to an efficiency above 100 % in the tables (the row's notes say why)
OVER_ONE_MARK = "†"
#: in ``OUT`` while a bench runs its methods: the outputs it may leave there (an earlier bench's,
#: the run folders it writes), for the next bench to redo or remove if it stops before its results
PENDING_RECORD = ".bench_pending.json"
#: what a bench writes in ``OUT`` (:func:`check_out_dir` refuses a folder holding other files, or
#: these without a bench's record)
BENCH_OUTPUTS = ("results.json", "results.md", "plots", "runs", "data", PENDING_RECORD)

Progress = Callable[[str], None]


# ----------------------------------------------------------------------------- configuration

@dataclass(frozen=True)
class BenchConfig:
    """Settings of one benchmark run.

    Attributes:
        out_dir: output folder (created).
        methods: method keys to run, a subset of :data:`METHOD_KEYS`.
        synth: synthetic presets to generate (subset of :data:`SYNTH_SEEDS`).
        data: extra sequence folders.
        frames: frames per sequence (>= 1).
        size: ``(width, height)`` of the synthetic sequences, pixels.
        device: ``"auto"``, ``"cpu"`` or ``"cuda"`` for the networks and the GEMM yardstick.
        precision: ``"auto"``, ``"fp32"``, ``"bf16"`` or ``"fp16"`` for the networks.
        compile: run the networks through ``torch.compile`` (the compilation falls in
            the warm-up frame).
        weights: TC-Stereo checkpoint (``None``: the shipped default weights).
        raft_weights: raft_baseline checkpoint (``None``: shipped one, else untrained).
        raft_iters: the two iteration counts of the baseline.
        quick: the reduced run (smaller GEMMs for the yardstick).
        timeout_s: limit per (method, sequence) child process, seconds (``None``: none).
    """

    out_dir: Path
    methods: tuple[str, ...] = METHOD_KEYS
    synth: tuple[str, ...] = ("easy", "hard")
    data: tuple[Path, ...] = ()
    frames: int = DEFAULT_FRAMES
    size: tuple[int, int] = DEFAULT_SIZE
    device: str = "auto"
    precision: str = "auto"
    compile: bool = False
    weights: Path | None = None
    raft_weights: Path | None = None
    raft_iters: tuple[int, int] = (5, 32)
    quick: bool = False
    timeout_s: float | None = None

    def __post_init__(self) -> None:
        bad = [m for m in self.methods if m not in METHOD_KEYS]
        if bad or not self.methods:
            raise InputError(f"--methods: unknown {', '.join(bad) or '(none given)'}; choose from {', '.join(METHOD_KEYS)}")
        bad = [s for s in self.synth if s not in SYNTH_SEEDS]
        if bad:
            raise InputError(f"unknown synthetic {inflect(len(bad), 'preset')} {', '.join(bad)}; choose from {', '.join(SYNTH_SEEDS)}")
        if self.frames < 1:
            raise InputError(f"--frames must be >= 1, got {self.frames}")
        if min(self.size) < 8:
            raise InputError(f"--size must be at least 8x8, got {self.size[0]}x{self.size[1]}")
        if not self.synth and not self.data:
            raise InputError("no sequences: give --data folders or keep the synthetic ones")

    @classmethod
    def quick_defaults(cls, out_dir: Path, **overrides: Any) -> "BenchConfig":
        """The ``--quick`` settings (160x120, 6 frames, small GEMMs) with ``overrides``."""
        settings: dict[str, Any] = {"size": QUICK_SIZE, "frames": QUICK_FRAMES, "quick": True}
        settings.update({k: v for k, v in overrides.items() if v is not None})
        return cls(out_dir=out_dir, **settings)


@dataclass(frozen=True)
class BenchSequence:
    """A sequence the methods run on.

    Attributes:
        name: short name used in tables and folder names.
        root: the sequence folder (images, calib.json, poses).
        left, right: the image folders or videos.
        frames: frames used (the first ``frames`` of the sequence).
        size: ``(width, height)``.
        gt: folder to evaluate against (the root, or a view with only the used
            frames' ground truth), or ``None`` without ground truth.
        calib: ``calib.json`` or ``None``; poses: ``poses_tum.txt`` / ``poses_kitti.txt`` or ``None``.
        source: ``"synth"`` or ``"data"``; preset, seed: of a synthetic sequence.
    """

    name: str
    root: Path
    left: Path
    right: Path
    frames: int
    size: tuple[int, int]
    gt: Path | None
    calib: Path | None
    poses: Path | None
    source: str
    preset: str | None = None
    seed: int | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name, "root": str(self.root), "left": str(self.left), "right": str(self.right),
            "frames": self.frames, "size": list(self.size), "gt": None if self.gt is None else str(self.gt),
            "calib": None if self.calib is None else str(self.calib),
            "poses": None if self.poses is None else str(self.poses),
            "source": self.source, "preset": self.preset, "seed": self.seed,
        }


@dataclass(frozen=True)
class MethodSpec:
    """One benchmarked method.

    Attributes:
        key: entry of :data:`METHOD_KEYS`.
        label: what the tables call it.
        method: registry name (``tcstereo`` / ``sgbm``).
        options: registry options (a ``max_disp`` is set per sequence: :func:`max_disp_for`).
        uses_poses: the run gets the sequence's poses.
        network: a torch network (FLOP are counted, the GEMM yardstick applies).
        skip: why it is not run, or ``None``.
        notes: facts the tables should show (e.g. ``untrained``).
    """

    key: str
    label: str
    method: str
    options: dict[str, Any] = field(default_factory=dict)
    uses_poses: bool = False
    network: bool = False
    skip: str | None = None
    notes: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {"key": self.key, "label": self.label, "method": self.method, "options": jsonable(self.options),
                "uses_poses": self.uses_poses, "network": self.network, "skip": self.skip, "notes": list(self.notes)}


@dataclass
class BenchResult:
    """Everything one benchmark run measured (``to_dict`` is ``results.json``)."""

    config: BenchConfig
    sequences: list[BenchSequence]
    methods: list[MethodSpec]
    rows: list[dict[str, Any]]
    matmul: dict[str, dict[str, Any]]
    machine: dict[str, Any]
    started: str
    finished: str | None = None
    command: list[str] | None = None

    def to_dict(self) -> dict[str, Any]:
        c = self.config
        doc: dict[str, Any] = jsonable({
            "tool": "tcstereo bench",
            "command": self.command,
            "started": self.started,
            "finished": self.finished,
            "settings": {
                "quick": c.quick, "frames": c.frames, "size": list(c.size) if c.synth else None, "device": c.device,
                "precision": c.precision, "compile": c.compile, "methods": list(c.methods), "synth": list(c.synth),
                "synth_seeds": {p: SYNTH_SEEDS[p] for p in c.synth}, "data": [str(d) for d in c.data],
                "weights": c.weights, "raft_weights": c.raft_weights, "raft_iters": list(c.raft_iters),
                "warmup_frames": WARMUP_FRAMES, "flop_frame": FLOP_FRAME,
            },
            "machine": self.machine,
            "matmul": self.matmul,
            "sequences": [s.to_dict() for s in self.sequences],
            "methods": [m.to_dict() for m in self.methods],
            "results": self.rows,
        })
        doc["plots"] = _plot_record(doc)
        return doc


def _say(progress: Progress | None, message: str) -> None:
    if progress is not None:
        progress(message)


# ----------------------------------------------------------------------------- sequences

def _synth_plan(config: BenchConfig, preset: str) -> BenchSequence:
    """The synthetic sequence of ``preset``, ``OUT/data/synth-<preset>-s<seed>-<W>x<H>-n<frames>/``,
    as it will be once generated (:func:`_generate_synth`); nothing is read or written."""
    seed = SYNTH_SEEDS[preset]
    w, h = config.size
    name = f"synth-{preset}"
    root = config.out_dir / "data" / f"{name}-s{seed}-{w}x{h}-n{config.frames}"
    return BenchSequence(name=name, root=root, left=root / "left", right=root / "right", frames=config.frames,
                         size=(w, h), gt=root, calib=root / "calib.json", poses=root / "poses_tum.txt",
                         source="synth", preset=preset, seed=seed)


def _generate_synth(seq: BenchSequence, progress: Progress | None) -> None:
    """Generate the synthetic sequence ``seq`` (:func:`_synth_plan`), or reuse it when it is there.

    The folder is written under a temporary name and renamed when complete, so
    a folder with the final name is always a whole sequence.
    """
    assert seq.preset is not None and seq.seed is not None
    root, (w, h) = seq.root, seq.size
    if (root / "calib.json").is_file():
        _say(progress, f"reusing {root}")
        return
    from tcstereo_cli.synth.sequence import SequenceConfig, write_sequence

    _say(progress, f"generating {seq.name} (seed {seq.seed}, {w}x{h}, {seq.frames} frames)")
    tmp = root.with_name("." + root.name + ".partial")
    if tmp.exists():
        shutil.rmtree(tmp)
    write_sequence(tmp, SequenceConfig(frames=seq.frames, width=w, height=h, seed=seq.seed, preset=seq.preset),
                   video=False)
    if root.exists():
        shutil.rmtree(root)
    tmp.rename(root)


def _first_existing(*paths: Path) -> Path | None:
    return next((p for p in paths if p.exists()), None)


def _gt_view(root: Path, frames: int, dest: Path) -> Path:
    """A folder holding only frames ``< frames`` of ``root``'s ground truth (links, or copies
    where links fail) plus its calib.json and poses, for :func:`evaluate` on a prefix."""
    if dest.exists():
        shutil.rmtree(dest)
    dest.mkdir(parents=True)
    for sub in _GT_FOLDERS:
        src = root / sub
        if not src.is_dir():
            continue
        idx = list_frame_files(src, (".png", ".npy", ".pfm"))
        (dest / sub).mkdir(parents=True)
        for i, f in idx.items():
            if i >= frames:
                continue
            for g in src.glob(f.stem + ".*"):  # every format of that frame
                target = dest / sub / g.name
                try:
                    target.symlink_to(g.resolve())
                except OSError:
                    shutil.copy2(g, target)
    for name in ("calib.json", "poses_tum.txt", "poses_kitti.txt"):
        if (root / name).is_file():
            shutil.copy2(root / name, dest / name)
    return dest


def _data_sequence(config: BenchConfig, root: Path) -> BenchSequence:
    """A user-given sequence folder (left/ right/ or left.mp4 right.mp4; ground truth optional),
    checked so that the bench stops before any method runs: the views pair up, and the
    calibration, the poses and the first ground-truth frame read and fit the frames. Its ``gt``
    is ``root`` (:func:`prepare_sequences` swaps in a view of the used frames)."""
    from tcstereo_cli.io.calib import read_calibration
    from tcstereo_cli.io.frames import check_stereo_pair, open_frames
    from tcstereo_cli.io.poses import read_poses

    root = Path(root)
    if not root.is_dir():
        raise InputError(f"--data {root}: folder not found")
    left = _first_existing(root / "left", root / "left.mp4")
    right = _first_existing(root / "right", root / "right.mp4")
    if left is None or right is None:
        raise InputError(f"--data {root}: no left/ and right/ image folders (or left.mp4 and right.mp4)")
    ls, rs = open_frames(left), open_frames(right)
    check_stereo_pair(ls, rs, end=config.frames, end_option="--frames")
    n = min(len(ls), len(rs), config.frames)
    h, w = ls.size
    calib = _first_existing(root / "calib.json")
    poses = _first_existing(root / "poses_tum.txt", root / "poses_kitti.txt")
    if calib is not None:
        read_calibration(calib)
    if poses is not None:
        read_poses(poses)
    gt: Path | None = None
    if (root / "disp").is_dir():
        gt_files = list_frame_files(root / "disp")
        if gt_files:
            first = next(iter(gt_files.values()))
            gh, gw = read_disparity(first).shape
            if (gh, gw) != (h, w):
                raise InputError(f"--data {root}: ground truth {first.name} is {gw}x{gh} but the frames are {w}x{h}")
        gt = root
    return BenchSequence(name=root.resolve().name, root=root, left=left, right=right, frames=n, size=(w, h), gt=gt,
                         calib=calib, poses=poses, source="data")


def plan_sequences(config: BenchConfig) -> list[BenchSequence]:
    """The sequences of ``config``, the synthetic ones (not generated yet: :func:`_synth_plan`) then
    the ``--data`` ones, checked (:func:`_data_sequence`); nothing is generated or written, so
    that what refuses a bench (a bad ``--data`` folder, a folder of ``OUT`` that is not bench's)
    does before minutes of generation.

    Raises:
        InputError: a ``--data`` folder is missing, has no stereo frames, holds a calibration,
            poses or ground truth that do not read or fit; two sequences share a name.
    """
    data = [_data_sequence(config, d) for d in config.data]
    names = [f"synth-{p}" for p in config.synth] + [s.name for s in data]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(f"--data: two sequences are named {dup[0]!r}; rename one folder")
    return [_synth_plan(config, p) for p in config.synth] + data


def prepare_sequences(config: BenchConfig, progress: Progress | None = None,
                      planned: list[BenchSequence] | None = None) -> list[BenchSequence]:
    """The synthetic sequences (generated or reused) then the ``--data`` ones, in that order.

    ``planned``: what :func:`plan_sequences` returned for ``config`` (None: it is called here), so
    the ``--data`` folders are checked first, before anything is generated or written. A ``--data``
    sequence whose ground truth goes on past the frames used is given a view of those frames'
    (:func:`_gt_view`, under ``OUT/data/``).

    Raises:
        InputError: as :func:`plan_sequences`.
    """
    seqs = plan_sequences(config) if planned is None else planned
    config.out_dir.mkdir(parents=True, exist_ok=True)
    ready = []
    for seq in seqs:
        if seq.source == "synth":
            _generate_synth(seq, progress)
        elif seq.gt is not None and max(list_frame_files(seq.gt / "disp"), default=-1) >= seq.frames:
            seq = replace(seq, gt=_gt_view(seq.root, seq.frames, config.out_dir / "data" / f"gt-{seq.name}-n{seq.frames}"))
        ready.append(seq)
    return ready


def max_disp_for(seq: BenchSequence, method: str) -> float | None:
    """The ``max_disp`` bench gives the registry's ``method`` on ``seq``, pixels: None for a method that
    declares no search range (:func:`~tcstereo_cli.methods.registry.default_max_disp`: it takes no
    ``max_disp``); else 1.1 x the largest ground-truth disparity of its used frames (the range a user
    sets for the rig), or without ground truth its default scaled from 640 px to the width (``128 *
    width / 640`` for ``sgbm``); at least 16."""
    from tcstereo_cli.methods.registry import default_max_disp

    default = default_max_disp(method)
    if default is None:
        return None
    if seq.gt is not None:
        files = list_frame_files(seq.gt / "disp")
        peak = max((float(np.max(read_disparity(f))) for i, f in files.items() if i < seq.frames), default=0.0)
        if peak > 0:
            return float(max(16.0, math.ceil(1.1 * peak)))
    return float(max(16.0, default * seq.size[0] / 640.0))


# ----------------------------------------------------------------------------- methods

def _weights_folder() -> Path:
    return Path(__file__).resolve().parent / "weights"


def _shipped_raft_weights() -> Path | None:
    """A shipped raft_baseline checkpoint: ``tcstereo_cli/weights/raft_baseline*.pt[h]``, if any."""
    folder = _weights_folder()
    if not folder.is_dir():
        return None
    found = sorted(p for p in folder.iterdir() if p.name.startswith("raft_baseline") and p.suffix in (".pt", ".pth"))
    return found[0] if found else None


def _given_checkpoints(config: BenchConfig) -> list[tuple[str, Path]]:
    """The checkpoint files ``config`` gives that a requested method loads, each with its option:
    ``("--weights", path)`` for the TC-Stereo methods, ``("--raft-weights", path)`` for the baseline."""
    given = []
    if config.weights is not None and TC_METHODS & set(config.methods):
        given.append(("--weights", Path(config.weights)))
    if config.raft_weights is not None and RAFT_METHODS & set(config.methods):
        given.append(("--raft-weights", Path(config.raft_weights)))
    return given


def _presets_with(on: bool) -> list[str]:
    """The registered presets whose method switches (:data:`~tcstereo_cli.model.config.SWITCHES`)
    are all ``on`` (True) or all off (False)."""
    from tcstereo_cli.model.registry import PRESETS

    return [name for name, p in PRESETS.items() if all(getattr(p.config, s) is on for s in SWITCHES)]


def _listed(names: Sequence[str]) -> str:
    """``"a"``, ``"a and b"``, ``"a, b and c"``."""
    return " and ".join(filter(None, (", ".join(names[:-1]), names[-1])))


def _network_mismatch(option: str, preset: str | None, model_config: ModelConfig) -> str | None:
    """Why the network a checkpoint given as ``option`` loads into (``preset``: the one it records,
    or for a file not in our format the one it is read as; ``model_config``: the network's) is not
    the one the option's rows name (:data:`ROW_NETWORKS`), or ``None`` when it is: ``preset 'fast'
    has temporal, state_fusion, tdc and dual_space on; --raft-weights needs ...``."""
    on = ROW_NETWORKS[option]
    wrong = [s for s in SWITCHES if bool(getattr(model_config, s)) is not on]
    if not wrong:
        return None
    state = "on" if on else "off"
    what = "a TC-Stereo network" if on else "the RAFT-Stereo-style baseline"
    every = len(wrong) == len(SWITCHES)  # the other option's network
    switches = f"all four {state}" if every else f"with {_listed(SWITCHES)} all {state}"
    line = (f"preset {preset!r} has {_listed(wrong)} {'off' if on else 'on'}; {option} needs {what}, {switches} "
            f"(presets {', '.join(_presets_with(on))})")
    return (line + f": give this file as {next(o for o in ROW_NETWORKS if o != option)}") if every else line


def check_weights(config: BenchConfig) -> None:
    """Refuse a checkpoint file given in ``config`` that its methods cannot load, or that holds
    another network than their rows name, before anything is generated or run (:func:`run_bench`
    calls it first).

    Each of :func:`_given_checkpoints` is loaded as ``tcstereo run`` loads its weights before it
    makes a folder: the method is built (:func:`~tcstereo_cli.methods.registry.create_method`,
    whose loader starts with :func:`~tcstereo_cli.model.weights.check_checkpoint_file`), here on the
    CPU in fp32, so that the check takes no accelerator memory from the runs measured after it. The
    network built must then be the one the option's rows are labelled with (:data:`ROW_NETWORKS`):
    the rows "TC-Stereo (...)" of ``--weights`` claim every TC-Stereo component, the rows
    "RAFT-Stereo baseline (N=...)" of ``--raft-weights`` none (:func:`_network_mismatch`), so that a
    table never shows one network's accuracy and speed under the other's name.

    Raises:
        CheckpointError: the option, the file and what is wrong, in one line: ``--weights w.pt: is
            a FIFO, not a checkpoint file``, ``--weights w.pt: not a PyTorch checkpoint (.pt /
            .pth)``, ``--raft-weights r.pt: checkpoint does not fit the model (...)``,
            ``--raft-weights r.pt: preset 'fast' has temporal, state_fusion, tdc and dual_space
            on; --raft-weights needs the RAFT-Stereo-style baseline, all four off (presets
            raft_baseline, ablation_A, ablation_B): give this file as --weights``.
    """
    from tcstereo_cli.methods.registry import create_method
    from tcstereo_cli.methods.tcstereo import TCStereoMethod

    for option, path in _given_checkpoints(config):
        try:
            method = create_method("tcstereo", weights=path, device="cpu", precision="fp32")
        except CheckpointError as err:  # the file's fault (another, e.g. no adapter, passes on as it is)
            why = str(err)  # the loaders' messages start with the file: "w.pt: is a FIFO, ..."
            line = f"{option} {why}" if why.startswith(f"{path}:") else f"{option} {path}: {why}"
            raise CheckpointError(line) from None
        assert isinstance(method, TCStereoMethod)
        mismatch = _network_mismatch(option, method.weights_info.get("preset"), method.predictor.model.config)
        if mismatch is not None:
            raise CheckpointError(f"{option} {path}: {mismatch}")


def _tcstereo_weights_problem(weights: Path | None) -> str | None:
    """Why TC-Stereo cannot run (``None``: it can): no ``weights`` given and none shipped, or no
    adapter. A file given is loadable, or :func:`check_weights` has refused it."""
    if weights is not None:
        return None
    try:
        from tcstereo_cli.methods import tcstereo
        if tcstereo.has_default_weights():
            return None
    except (ImportError, NotImplementedError) as err:
        return f"TC-Stereo adapter not available ({type(err).__name__}: {err})".replace(" ()", "")
    return "no shipped TC-Stereo weights (tcstereo_cli/weights/); pass --weights FILE"


def _untrained_raft_path(out_dir: Path) -> Path:
    """Where :func:`_build_untrained_raft` saves the untrained ``raft_baseline`` checkpoint: ``OUT/data/``."""
    return out_dir / "data" / f"raft_baseline-untrained-seed{UNTRAINED_SEED}.pt"


def _build_untrained_raft(path: Path) -> None:
    """Save a seeded random initialisation of the ``raft_baseline`` preset at ``path``
    (:func:`_untrained_raft_path`) in our checkpoint format, unless it is there (built once), so the
    method adapter loads it like any weights."""
    if path.is_file():
        return
    import torch

    from tcstereo_cli.model.registry import get_config
    from tcstereo_cli.model.tcstereo import TCStereo
    from tcstereo_cli.model.weights import save_checkpoint

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(UNTRAINED_SEED)
        model = TCStereo(get_config("raft_baseline"))
    save_checkpoint(path, model, "raft_baseline", extra={"untrained": True, "seed": UNTRAINED_SEED})


def _with_untrained_raft(config: BenchConfig, specs: list[MethodSpec]) -> list[MethodSpec]:
    """``specs`` once the untrained checkpoint the baseline's specs load (:func:`plan_methods`: no
    weights given and none shipped) is built (:func:`_build_untrained_raft`); a spec whose model
    cannot be built is skipped, with the reason."""
    path = _untrained_raft_path(config.out_dir).resolve()
    users = [k for k, spec in enumerate(specs) if spec.skip is None and spec.options.get("weights") == path]
    if not users:
        return specs
    try:
        _build_untrained_raft(path)
    except (ImportError, AttributeError, NotImplementedError, ValueError, CheckpointError) as err:
        problem = f"raft_baseline model not available ({type(err).__name__}: {err})"
        return [replace(spec, skip=problem) if k in users else spec for k, spec in enumerate(specs)]
    return specs


def plan_methods(config: BenchConfig) -> list[MethodSpec]:
    """The requested methods, in :data:`METHOD_KEYS` order, each with its options or the reason it is
    skipped (no weights given and none shipped). The checkpoint files ``config`` gives are taken as
    loadable and holding the network each row's label names: :func:`check_weights` refuses one that
    is not, and :func:`run_bench` calls it first.
    Nothing is written: the baseline without weights given or shipped loads the untrained checkpoint
    :func:`_with_untrained_raft` builds once the bench has passed its checks."""
    net_common: dict[str, Any] = {}
    if config.device != "auto":
        net_common["device"] = config.device
    if config.precision != "auto":
        net_common["precision"] = config.precision
    if config.compile:
        net_common["compile"] = True
    specs: list[MethodSpec] = []
    tc_problem = None
    if TC_METHODS & set(config.methods):
        tc_problem = _tcstereo_weights_problem(config.weights)
    tc_opts = dict(net_common)
    if config.weights is not None:
        tc_opts["weights"] = Path(config.weights).resolve()

    raft_path: Path | None = None
    raft_notes: tuple[str, ...] = ()
    if RAFT_METHODS & set(config.methods):
        raft_path = config.raft_weights or _shipped_raft_weights()
        if raft_path is None:
            raft_path = _untrained_raft_path(config.out_dir)
            raft_notes = ("untrained (no raft_baseline weights; speed only)",)
    short, long_ = config.raft_iters
    for key in config_order(config.methods):
        if key == "tcstereo":
            specs.append(MethodSpec(key, "TC-Stereo (temporal, true poses)", "tcstereo", dict(tc_opts),
                                    uses_poses=True, network=True, skip=tc_problem))
        elif key == "tcstereo-single":
            specs.append(MethodSpec(key, "TC-Stereo (single-frame)", "tcstereo", {**tc_opts, "single_frame": True},
                                    network=True, skip=tc_problem))
        elif key in RAFT_METHODS:
            iters = short if key == "raft-n5" else long_
            opts = {**net_common, "iters": iters, "single_frame": True}
            if raft_path is not None:
                opts["weights"] = Path(raft_path).resolve()
            specs.append(MethodSpec(key, f"RAFT-Stereo baseline (N={iters})", "tcstereo", opts, network=True,
                                    notes=raft_notes))
        elif key == "sgbm":
            specs.append(MethodSpec(key, "OpenCV SGBM (filled)", "sgbm", {"fill": True}))
    return specs


def config_order(methods: Sequence[str]) -> list[str]:
    """``methods`` in :data:`METHOD_KEYS` order, without repeats."""
    return [k for k in METHOD_KEYS if k in set(methods)]


# ----------------------------------------------------------------------------- the child process

def _method_precision(describe: dict[str, Any], requested: str | None, device: str | None) -> str:
    """The precision a network ran in: its ``describe()['precision']`` when concrete, else the
    predictor's resolution of the requested one."""
    p = describe.get("precision")
    if p in ("fp32", "bf16", "fp16"):
        return str(p)
    from tcstereo_cli.model.predictor import resolve_device, resolve_precision

    return resolve_precision(requested or "auto", resolve_device(device or "auto"))


def _die_with_parent(parent_pid: int) -> None:
    """Have this process killed (SIGKILL) when its parent ``parent_pid`` dies, on Linux, and exit
    now if it is dead already: a bench killed outright (``kill -9``, the OOM killer), which cannot
    take its child down as it does on Ctrl-C, leaves no worker writing on into a run folder the
    next bench redoes or removes. Elsewhere, or without ``prctl``, nothing is done."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes
    import signal

    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return
    pr_set_pdeathsig = 1  # <linux/prctl.h>
    if prctl(pr_set_pdeathsig, int(signal.SIGKILL), 0, 0, 0) == 0 and os.getppid() != parent_pid:
        os._exit(1)  # the parent died before the request was made: nothing will send the signal


def worker_main(job_path: str | Path) -> int:
    """Body of a benchmark child process: run one method on one sequence.

    Reads ``bench_job.json`` (written by :func:`run_bench`), dies with the bench that started it
    (:func:`_die_with_parent`), runs
    :func:`tcstereo_cli.pipeline.run_sequence` into the job's ``out_dir``,
    records the process's peak memory, then (network methods) counts the FLOP
    of frame :data:`FLOP_FRAME` with a fresh method instance. Writes
    ``bench_result.json``: ``{"status": "ok", "ms": [...], "peak_rss_bytes",
    "cuda_peak_bytes", "flop": {...} | None, "describe", "precision",
    "fallback_frames"}`` or ``{"status": "error", "type", "message", "traceback"}``.

    Returns:
        the process exit status (0 ok, 1 error).
    """
    keep_freed_memory()  # as the commands do, so the child times what `tcstereo run` runs
    job = json.loads(Path(job_path).read_text(encoding="utf-8"))
    if job.get("parent_pid") is not None:
        _die_with_parent(int(job["parent_pid"]))
    result_path = Path(job["result"])
    try:
        out = _worker_run(job)
        code = 0
    except BaseException as err:  # noqa: BLE001 - reported to the parent, which decides
        out = {"status": "error", "type": type(err).__name__, "message": " ".join(str(err).split()),
               "traceback": traceback.format_exc()}
        code = 1
    with atomic_write(result_path, "w") as f:
        json.dump(jsonable(out), f, indent=2)
    return code


def _worker_run(job: dict[str, Any]) -> dict[str, Any]:
    from tcstereo_cli.io.calib import read_calibration
    from tcstereo_cli.io.poses import read_poses
    from tcstereo_cli.perf import cuda_peak_bytes, peak_rss_bytes
    from tcstereo_cli.pipeline import RunConfig, run_sequence

    calib = read_calibration(job["calib"]) if job.get("calib") else None
    traj = read_poses(job["poses"]) if job.get("poses") else None
    options = dict(job["options"])
    network = bool(job["network"])
    device = options.get("device")
    if network:
        import torch

        if torch.cuda.is_available() and (device or "auto") != "cpu":
            torch.cuda.reset_peak_memory_stats()
    config = RunConfig(left=Path(job["left"]), right=Path(job["right"]), out_dir=Path(job["out_dir"]), calib=calib,
                       calib_source=job.get("calib"), trajectory=traj, poses_path=Path(job["poses"]) if traj else None,
                       method=job["method"], method_options=options, end=int(job["frames"]), formats=("npy",),
                       video=False, overwrite=True)  # the bench owns its run folders
    run = run_sequence(config)
    peak = peak_rss_bytes()
    cuda_peak = cuda_peak_bytes("cuda") if network and (device or "auto") != "cpu" else None
    doc = json.loads(run.run_json.read_text(encoding="utf-8"))
    describe = doc["settings"]["method"].get("description") or {}
    fallbacks = [r["index"] for r in doc.get("per_frame", []) if (r.get("info") or {}).get("fallback")]
    flop = None
    precision = None
    if network:
        precision = _method_precision(describe, options.get("precision"), device)
        if len(run.indices) > FLOP_FRAME:
            flop = _count_frame_flops(job, calib, traj)
    return {"status": "ok", "ms": run.ms_per_frame, "indices": run.indices, "peak_rss_bytes": peak,
            "cuda_peak_bytes": cuda_peak, "flop": flop, "describe": describe, "precision": precision,
            "fallback_frames": fallbacks}


def _count_frame_flops(job: dict[str, Any], calib: Any, traj: Any) -> dict[str, Any]:
    """FLOP of frame :data:`FLOP_FRAME` (the frames before it are stepped normally)."""
    from tcstereo_cli.io.frames import open_frames
    from tcstereo_cli.methods.registry import create_method
    from tcstereo_cli.perf import count_flops

    # The same network uncompiled: the work is the same and FlopCounterMode sees every op.
    options = {k: v for k, v in job["options"].items() if k != "compile"}
    method = create_method(job["method"], **options)
    state = method.init_state()
    pairs = zip(open_frames(job["left"]).iter_frames(0, FLOP_FRAME + 1), open_frames(job["right"]).iter_frames(0, FLOP_FRAME + 1))
    counted = None
    for (i, left), (_, right) in pairs:
        pose = traj[i] if traj is not None else None
        if i < FLOP_FRAME:
            _, state = method.step(left, right, state, calib, pose)
        else:
            (_, state), counted = count_flops(method.step, left, right, state, calib, pose)
    assert counted is not None
    return {"frame": FLOP_FRAME, **counted.to_dict()}


# ----------------------------------------------------------------------------- the parent

def _rate_dtypes(device: str, ran_in: set[str]) -> tuple[str, ...]:
    """The GEMM rates to measure: fp32 and bf16, every precision a method ran in, and on CUDA
    tf32 when cuDNN may run fp32 convolutions on tensor cores (torch's default)."""
    import torch

    tf32 = ("tf32",) if device.startswith("cuda") and torch.backends.cudnn.allow_tf32 else ()
    return tuple(dict.fromkeys(("fp32", "bf16", *sorted(ran_in), *tf32)))


def _measure_matmul(config: BenchConfig, device: str, ran_in: set[str],
                    progress: Progress | None) -> dict[str, dict[str, Any]]:
    """The sustained GEMM rate of each of :func:`_rate_dtypes` on ``device``, by dtype."""
    from tcstereo_cli.perf import matmul_rate

    rates = {}
    for dtype in _rate_dtypes(device, ran_in):
        if device.startswith("cuda"):
            max_n = 4096 if config.quick else 8192
        else:
            max_n = (1024 if dtype == "fp32" else 2048) if config.quick else (2048 if dtype == "fp32" else 4096)
        _say(progress, f"measuring the {dtype} matrix-multiply rate on {device} (n up to {max_n})")
        r = matmul_rate(device, dtype, max_n=max_n, repeats=3 if config.quick else 5,
                        sample_s=0.1 if config.quick else 0.3)
        rates[dtype] = r.to_dict()
    return rates


def _median_ms(ms: Sequence[float]) -> tuple[float | None, int]:
    """Median over the frames after the warm-up (all frames when too few) and how many were used."""
    timed = list(ms[WARMUP_FRAMES:]) if len(ms) > WARMUP_FRAMES else list(ms)
    return (float(statistics.median(timed)) if timed else None), len(timed)


def _pick(stats: dict[str, Any] | None, keys: Sequence[str]) -> dict[str, Any] | None:
    return None if stats is None else {k: stats.get(k) for k in (*keys, "n_valid")}


def _evaluation(run_dir: Path, seq: BenchSequence) -> tuple[dict[str, Any] | None, dict[str, Any] | None, list[dict[str, Any]], list[str]]:
    """``(accuracy, temporal, per_pair, notes)`` of a run folder against ``seq``'s ground truth."""
    from tcstereo_cli.eval_report import accuracy_per_frame, temporal_per_pair  # the metrics every results table shows
    from tcstereo_cli.evaluation import evaluate

    if seq.gt is None:
        return None, None, [], ["no ground truth: accuracy and temporal metrics skipped"]
    ev = evaluate(run_dir, gt=seq.gt)
    s = ev.summary
    acc_keys, temp_keys = [m.key for m in accuracy_per_frame()], [m.key for m in temporal_per_pair()]
    acc = {r: _pick(v, acc_keys) for r, v in s["accuracy"].items()} if s.get("accuracy") else None
    temp = {r: _pick(v, temp_keys) for r, v in s["temporal"].items()} if s.get("temporal") else None
    pairs = [{"frame": p["frame"], "next": p["next"], **{k: p["all"][k] for k in temp_keys},
              **({f"{k}_occ": p["occ"][k] for k in temp_keys} if "occ" in p else {})}
             for p in ev.pairs]
    return acc, temp, pairs, [_bench_note(note, seq) for note in ev.notes]


def _bench_note(note: str, seq: BenchSequence) -> str:
    """An eval note as bench says it: eval's advice to pass ``--poses`` / ``--calib``, which bench
    does not take, becomes what to put in the sequence folder."""
    if not note.startswith("temporal metrics skipped: they need"):
        return note
    missing = [what for what, absent in (("poses (poses_tum.txt or poses_kitti.txt)", seq.poses is None),
                                         ("a calibration (calib.json)", seq.calib is None)) if absent]
    return (f"temporal metrics skipped: they need {' and '.join(missing) or 'poses and a calibration'} in the "
            f"sequence folder {seq.root}")


def _row_base(spec: MethodSpec, seq: BenchSequence) -> dict[str, Any]:
    return {"method": spec.key, "label": spec.label, "sequence": seq.name, "status": "ok", "reason": None,
            "notes": list(spec.notes), "accuracy": None, "temporal": None, "per_pair": [], "speed": None,
            "memory": None, "compute": None, "run_dir": None, "describe": None, "fallback_frames": []}


def _add_efficiency(row: dict[str, Any], matmul: dict[str, dict[str, Any]]) -> None:
    """Fill ``row["compute"]``'s yardstick (:func:`~tcstereo_cli.perf.yardstick_rate`: the fastest
    measured rate among the arithmetic the method's operators may run in) and the efficiency
    against it; the row's notes say when that rate is not its own precision's, and why an
    efficiency is above 100 %."""
    from tcstereo_cli.perf import compute_efficiency, yardstick_rate

    comp = row["compute"]
    rates = {d: float(r["flop_per_s"]) for d, r in matmul.items()}
    dtype, rate = yardstick_rate(comp["precision"], rates) or (None, None)
    ms = (row["speed"] or {}).get("ms_per_frame")
    eff = compute_efficiency(comp["flop_per_frame"], None if ms is None else ms / 1000.0, rate)
    comp.update(rate_dtype=dtype, rate_flop_per_s=rate, efficiency=eff)
    own = rates.get(comp["precision"])
    if dtype is not None and dtype != comp["precision"]:
        mine = "not measured" if own is None else f"{own / 1e9:.0f} GFLOP/s"
        row["notes"].append(f"efficiency against the {dtype} rate, faster here than {comp['precision']} products "
                            f"({mine}): its operators may run in {dtype}")
    if eff is not None and eff > 1:
        row["notes"].append(f"{OVER_ONE_MARK} efficiency {100 * eff:.0f} % is above 100 % by the counting convention: "
                            "convolutions are counted as direct ones (2 FLOP per multiply-add) and a faster algorithm "
                            "(Winograd, FFT) does fewer, or the machine was busier while the yardstick ran")


def _skip_reason(spec: MethodSpec, seq: BenchSequence) -> str | None:
    """Why ``spec`` is not run on ``seq`` (its own reason, or poses or a calibration it needs and
    the sequence lacks), or ``None``: it is run, into :func:`_run_folder`."""
    if spec.skip is not None:
        return spec.skip
    if spec.uses_poses and (seq.poses is None or seq.calib is None):
        lacks = " and ".join(n for n, absent in (("poses_tum.txt (or poses_kitti.txt)", seq.poses is None),
                                                 ("calib.json", seq.calib is None)) if absent)
        return f"needs {lacks} in the sequence folder"
    return None


def _run_folder(spec: MethodSpec, seq: BenchSequence) -> Path:
    """The run folder of ``spec`` on ``seq``, relative to ``OUT``: ``runs/<sequence>/<method>``."""
    return Path("runs", seq.name, spec.key)


def _run_one(config: BenchConfig, spec: MethodSpec, seq: BenchSequence) -> dict[str, Any]:
    """Run ``spec`` on ``seq`` in a child process and turn what it reports into a result row.

    The run folder is made afresh (an earlier one removed: :func:`run_bench` has checked that it is
    bench's). One this bench stops in (Ctrl-C, SIGTERM, a fault before its row) is removed, and
    ``runs/<sequence>/`` and ``runs/`` once empty, as it is no result; the child is down by then
    (:func:`~tcstereo_cli.perf.run_measured`)."""
    row = _row_base(spec, seq)
    skip = _skip_reason(spec, seq)
    if skip is not None:
        row.update(status="skipped", reason=skip)
        return row
    run_dir = config.out_dir / _run_folder(spec, seq)
    if run_dir.exists():
        shutil.rmtree(run_dir)
    try:
        return _measure(config, spec, seq, row, run_dir)
    except BaseException:
        shutil.rmtree(run_dir, ignore_errors=True)
        with contextlib.suppress(OSError):  # runs/<sequence>/ and runs/, when this was their only run
            run_dir.parent.rmdir()
            run_dir.parent.parent.rmdir()
        raise


def _measure(config: BenchConfig, spec: MethodSpec, seq: BenchSequence, row: dict[str, Any],
             run_dir: Path) -> dict[str, Any]:
    """:func:`_run_one`'s measurement: ``spec`` run on ``seq`` into ``run_dir`` (made here) in a child
    process, timed, its peak memory taken, evaluated; ``row`` filled and returned."""
    from tcstereo_cli.perf import run_measured

    run_dir.mkdir(parents=True)
    options = dict(spec.options)
    max_disp = max_disp_for(seq, spec.method)
    if max_disp is not None:
        options["max_disp"] = max_disp
    job = {
        "method": spec.method, "options": jsonable(options), "network": spec.network,
        "left": str(seq.left), "right": str(seq.right), "frames": seq.frames,
        "calib": None if seq.calib is None else str(seq.calib),
        "poses": None if not spec.uses_poses or seq.poses is None else str(seq.poses),
        "out_dir": str(run_dir), "result": str(run_dir / "bench_result.json"), "parent_pid": os.getpid(),
    }
    job_path = run_dir / "bench_job.json"
    with atomic_write(job_path, "w") as f:
        json.dump(job, f, indent=2)
    cmd = [sys.executable, "-c", "import sys; from tcstereo_cli.bench import worker_main; sys.exit(worker_main(sys.argv[1]))",
           str(job_path)]
    child = run_measured(cmd, timeout_s=config.timeout_s, env=dict(os.environ))
    row["run_dir"] = str(run_dir)
    result_file = run_dir / "bench_result.json"
    if child.timed_out:
        row.update(status="failed", reason=f"timed out after {config.timeout_s:g} s")
        return row
    if not result_file.is_file():
        tail = " ".join(child.stderr.strip().splitlines()[-1:]) or f"exit status {child.returncode}"
        row.update(status="failed", reason=f"child process died: {tail}")
        return row
    res = json.loads(result_file.read_text(encoding="utf-8"))
    if res["status"] != "ok":
        status = "skipped" if res["type"] == "CheckpointError" else "failed"
        row.update(status=status, reason=f"{res['type']}: {res['message']}")
        return row

    ms_med, n_timed = _median_ms(res["ms"])
    row["speed"] = {
        "ms_per_frame": ms_med, "fps": None if not ms_med else 1000.0 / ms_med, "frames_timed": n_timed,
        "warmup_frames": min(WARMUP_FRAMES, len(res["ms"])) if len(res["ms"]) > WARMUP_FRAMES else 0,
        "ms_all": res["ms"], "process_wall_s": child.wall_s,
    }
    if len(res["ms"]) <= WARMUP_FRAMES:
        row["notes"].append(f"only {plural(len(res['ms']), 'frame')}: median over all frames, no warm-up excluded")
    row["memory"] = {"peak_rss_bytes": res["peak_rss_bytes"], "process_peak_rss_bytes": child.peak_rss_bytes,
                     "cuda_peak_bytes": res["cuda_peak_bytes"]}
    row["describe"] = res["describe"]
    row["fallback_frames"] = res["fallback_frames"]
    if spec.network:
        flop = res["flop"]
        ms_ok = ms_med is not None and ms_med > 0
        total = flop["total"] if flop else None
        row["compute"] = {
            "flop_per_frame": total, "flop_frame": None if flop is None else flop["frame"],
            "by_operator": None if flop is None else flop["by_operator"], "precision": res["precision"] or "fp32",
            "achieved_flop_per_s": total / (ms_med / 1000.0) if total and ms_ok else None,
            "rate_dtype": None, "rate_flop_per_s": None, "efficiency": None,  # filled by _add_efficiency
        }
        if flop is None:
            row["notes"].append(f"FLOP not counted: needs more than {plural(FLOP_FRAME, 'frame')}")
    try:
        acc, temp, pairs, notes = _evaluation(run_dir, seq)
    except InputError as err:  # this row's scores only: the other rows, and its speed, still count
        row.update(status="failed", reason=f"evaluation: {err}")
        return row
    row.update(accuracy=acc, temporal=temp, per_pair=pairs)
    row["notes"].extend(notes)
    return row


def run_bench(config: BenchConfig, progress: Progress | None = None, command: list[str] | None = None) -> BenchResult:
    """Run the whole benchmark (see the module docstring) and write its outputs.

    Args:
        config: what to run.
        progress: called with one line per step (``None``: silent).
        command: the command line, recorded in results.json.
    Returns:
        :class:`BenchResult` (also written to ``OUT/results.json`` etc. by :func:`write_outputs`).
    Raises:
        InputError: bad settings or ``--data`` folders.
        CheckpointError: a checkpoint file given that its methods cannot load, or that holds another
            network than their rows name (:func:`check_weights`).
        OutputError: ``OUT`` holds files no bench wrote (:func:`check_out_dir`), or a run folder in it
            does (:func:`_check_run_folders`).
    """
    from tcstereo_cli.model.predictor import resolve_device
    from tcstereo_cli.perf import machine_info
    from tcstereo_cli.pipeline import software_versions

    started = utc_now()
    # every refusal comes before anything is generated or written (generating takes minutes at 640x480)
    check_weights(config)  # a --weights file no method can load, or of another network: refused before OUT is made
    device = str(resolve_device(config.device))
    check_out_dir(config.out_dir)  # a folder of the user's, a dataset's
    planned_seqs = plan_sequences(config)  # the --data folders checked, nothing generated
    specs = plan_methods(config)

    def run_folders(seqs: list[BenchSequence]) -> set[Path]:
        return {_run_folder(spec, seq) for seq in seqs for spec in specs if _skip_reason(spec, seq) is None}

    _check_run_folders(config.out_dir, run_folders(planned_seqs))  # a run folder of the user's
    _claim_out_dir(config.out_dir)
    seqs = prepare_sequences(config, progress, planned_seqs)
    specs = _with_untrained_raft(config, specs)
    planned = run_folders(seqs)
    # an earlier bench's record no longer describes the run folders this one replaces: withdrawn before
    # the first is, so that a rerun stopped midway leaves no results listing a folder it wiped, and kept
    # with this one's folders in PENDING_RECORD, so that the next bench finds what a stopped one left
    earlier = _withdraw_record(config.out_dir, planned)
    machine = {**machine_info(device), "device": device, "versions": software_versions()}
    rows = []
    for seq in seqs:
        for spec in specs:
            _say(progress, f"{spec.label} on {seq.name}")
            row = _run_one(config, spec, seq)
            if row["status"] != "ok":
                _say(progress, f"  {row['status']}: {row['reason']}")
            rows.append(row)
    # the yardstick, on the same device in the same run (after the methods, only when a network ran)
    measured = [r for r in rows if r["compute"] is not None]
    ran_in = {r["compute"]["precision"] for r in measured}
    matmul = _measure_matmul(config, device, ran_in, progress) if measured else {}
    for row in measured:
        _add_efficiency(row, matmul)
    result = BenchResult(config, seqs, specs, rows, matmul, machine, started, utc_now(), command)
    write_outputs(result, earlier)
    return result


# ----------------------------------------------------------------------------- tables and files

def _mib(n_bytes: int | None) -> float | None:
    return None if n_bytes is None else n_bytes / 2**20


def _metric(row: dict[str, Any], section: str, region: str, key: str) -> Any:
    block = row.get(section) or {}
    return (block.get(region) or {}).get(key)


def _status_cell(row: dict[str, Any]) -> str:
    if row["status"] == "ok" and any(n.startswith("untrained") for n in row["notes"]):
        return "untrained"
    return str(row["status"])


def result_notes(result: BenchResult | dict[str, Any]) -> list[str]:
    """One line per (method, sequence) that was skipped, failed or carries notes:
    ``"<label> on <sequence>: <status>: <reason or notes>"``, then one per plot not written or
    written without some sequences' panels, saying why."""
    doc = result.to_dict() if isinstance(result, BenchResult) else result
    lines = []
    for r in doc["results"]:
        parts = ([r["reason"]] if r.get("reason") else []) + list(r.get("notes") or [])
        if r["status"] != "ok" or parts:
            lines.append(f"{r['label']} on {r['sequence']}: {r['status']}" + (f": {'; '.join(parts)}" if parts else ""))
    return lines + _plot_notes(doc)


def _efficiency_cell(efficiency: float | None) -> str:
    """An efficiency in %, marked with :data:`OVER_ONE_MARK` above 100 % (the row's notes say why)."""
    from tcstereo_cli.eval_report import format_cell

    cell = format_cell(None if efficiency is None else 100.0 * efficiency, 1)
    return cell + OVER_ONE_MARK if efficiency is not None and efficiency > 1 else cell


def summary_tables(result: BenchResult | dict[str, Any]) -> list[tuple[str, list[str], list[list[str]]]]:
    """The two result tables as ``(title, header, rows)`` of formatted strings (results.md and the CLI).

    Table 1: accuracy (all / occluded pixels) and temporal consistency; table 2:
    speed, peak memory and compute efficiency.
    """
    # one cell format and one list of metrics for every results table
    from tcstereo_cli.eval_report import accuracy_per_frame, format_cell, temporal_per_pair

    doc = result.to_dict() if isinstance(result, BenchResult) else result
    rows = doc["results"]
    columns = [(section, region, m) for section, metrics in (("accuracy", accuracy_per_frame()), ("temporal", temporal_per_pair()))
               for region in ("all", "occ") for m in metrics]
    acc_header = ["method", "sequence", *(m.label if region == "all" else f"{m.name} {region}" for _, region, m in columns),
                  "status"]
    acc_rows = [[r["label"], r["sequence"], *(format_cell(_metric(r, section, region, m.key), m.digits)
                                              for section, region, m in columns), _status_cell(r)] for r in rows]
    perf_header = ["method", "sequence", "ms/frame", "frames/s", "peak RSS MiB", "CUDA peak MiB", "GFLOP/frame",
                   "achieved GFLOP/s", "rate used", "efficiency %"]
    perf_rows = []
    for r in rows:
        sp, mem, comp = r.get("speed") or {}, r.get("memory") or {}, r.get("compute") or {}
        rate = comp.get("rate_flop_per_s")
        perf_rows.append([
            r["label"], r["sequence"], format_cell(sp.get("ms_per_frame"), 1), format_cell(sp.get("fps"), 2),
            format_cell(_mib(mem.get("peak_rss_bytes")), 0), format_cell(_mib(mem.get("cuda_peak_bytes")), 0),
            format_cell(None if comp.get("flop_per_frame") is None else comp["flop_per_frame"] / 1e9, 1),
            format_cell(None if comp.get("achieved_flop_per_s") is None else comp["achieved_flop_per_s"] / 1e9, 1),
            "–" if rate is None else f"{comp['rate_dtype']} {rate / 1e9:.0f} GFLOP/s",
            _efficiency_cell(comp.get("efficiency")),
        ])
    return [
        ("Accuracy (px, %) and temporal consistency (px)", acc_header, acc_rows),
        ("Speed, memory and compute efficiency", perf_header, perf_rows),
    ]


def _settings_text(s: dict[str, Any]) -> str:
    """The frames a bench ran, from its ``settings``: ``"640x480, 20 frames per sequence"`` of
    generated sequences, else the first frames of each given one (the sizes are the sequences')."""
    given = f"the first {s['frames']} frames of each sequence given (or fewer)"
    if s.get("size") is None:  # --no-synth: no size was generated, and a given sequence may have fewer frames
        return given
    generated = f"{s['size'][0]}x{s['size'][1]}, {s['frames']} frames per generated sequence"
    return f"{generated}; {given}" if s.get("data") else generated


def _markdown(doc: dict[str, Any], plots: list[Path]) -> str:
    from tcstereo_cli.eval_report import markdown_table  # one markdown-table writer in the project

    m, s = doc["machine"], doc["settings"]
    lines = ["# tcstereo bench", ""]
    if doc.get("command"):
        lines += [f"Command: `{' '.join(doc['command'])}`", ""]
    gpu = f", GPU {m['gpu']['name']}" if m.get("gpu") else ""
    lines += [f"- machine: {m['cpu']} ({m['cpu_cores']} cores{gpu}), device `{m['device']}`, torch {m['torch']} "
              f"({m['torch_threads']} threads)",
              f"- settings: {_settings_text(s)}, median time after {s['warmup_frames']} warm-up frames (over all "
              f"frames of a sequence of no more)"
              f"{', quick run' if s['quick'] else ''}"]
    for dtype, r in doc["matmul"].items():
        lines.append(f"- sustained {dtype} matrix-multiply rate: {r['flop_per_s'] / 1e9:.0f} GFLOP/s "
                     f"(n={r['n']}, median of {len(r['samples'])})")
    for seq in doc["sequences"]:
        what = f"synthetic `{seq['preset']}`, seed {seq['seed']}" if seq["source"] == "synth" else f"`{seq['root']}`"
        lines.append(f"- sequence {seq['name']}: {what}, {seq['size'][0]}x{seq['size'][1]}, {seq['frames']} frames")
    lines.append("")
    for title, header, rows in summary_tables(doc):
        lines += [f"## {title}", "", *markdown_table(header, rows)]
    notes = result_notes(doc)
    if notes:
        lines += ["## Notes", "", *(f"- {n}" for n in notes), ""]
    lines += ["Efficiency = counted FLOP per frame / time per frame / the fastest matrix-multiply rate among the "
              "arithmetic the method's operators may run in (its precision, fp32, and tf32 on CUDA). FlopCounterMode "
              "counts matmul, convolution and attention only, convolutions as direct ones: a fast algorithm "
              f"(Winograd, FFT) does fewer multiplications, so above 100 % (marked {OVER_ONE_MARK}) is that "
              "convention, not a faster device.", ""]
    for p in plots:
        lines += [f"![{p.stem}](plots/{p.name})", ""]
    return "\n".join(lines)


def _accuracy_points(rows: list[dict[str, Any]]) -> list[tuple[str, float, float]]:
    """``(label, ms/frame, EPE)`` of the ok rows that have both."""
    points = []
    for r in rows:
        ms, epe = (r.get("speed") or {}).get("ms_per_frame"), _metric(r, "accuracy", "all", "epe")
        if r["status"] == "ok" and ms and epe is not None:
            points.append((r["label"], ms, epe))
    return points


def _temporal_curves(rows: list[dict[str, Any]]) -> list[tuple[str, list[int], list[float]]]:
    """``(label, frames, |Δd|)`` of the ok rows with per-pair scores."""
    return [(r["label"], [p["frame"] for p in r["per_pair"]], [p["abs_dd"] for p in r["per_pair"]])
            for r in rows if r["status"] == "ok" and r.get("per_pair")]


def _draw_accuracy(ax: Any, rows: list[dict[str, Any]], name: str) -> None:
    """Sequence ``name``'s panel of ``accuracy_vs_time.png``: EPE against ms/frame, one point per method."""
    for label, ms, epe in _accuracy_points(rows):
        ax.scatter([ms], [epe], s=40)
        ax.annotate(label, (ms, epe), textcoords="offset points", xytext=(4, 4), fontsize=7)
    ax.set_xscale("log")
    ax.set_xlabel("ms / frame (log)")
    ax.set_ylabel("EPE (px)")
    ax.set_title(f"Accuracy vs time: {name}")
    ax.grid(alpha=0.3)


def _draw_temporal(ax: Any, rows: list[dict[str, Any]], name: str) -> None:
    """Sequence ``name``'s panel of ``temporal_dd.png``: per-pair |Δd|, one curve per method."""
    from matplotlib.ticker import MaxNLocator

    from tcstereo_cli.eval_report import pair_axis_label  # one label for a plot over pairs, as eval's

    for label, frames, dd in _temporal_curves(rows):
        ax.plot(frames, dd, marker=".", label=label)
    ax.set_xlabel(pair_axis_label(p for r in rows if r["status"] == "ok" for p in r.get("per_pair") or ()))
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylabel("|Δd| (px)")
    ax.set_title(f"Temporal consistency: {name}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)


@dataclass(frozen=True)
class _PlotSpec:
    """One of bench's plots: its file in ``OUT/plots/``, what a panel shows (for the reason one is
    left out), the data of a sequence's panel, how a panel is drawn, and the start of the
    evaluation's note when it skipped those scores (``None``: no such note)."""

    file: str
    shows: str
    data: Callable[[list[dict[str, Any]]], list[Any]]
    draw: Callable[[Any, list[dict[str, Any]], str], None]
    skipped_note: str | None = None


#: bench's plots, one panel per sequence with data
PLOTS: tuple[_PlotSpec, ...] = (
    _PlotSpec("accuracy_vs_time.png", "an EPE", _accuracy_points, _draw_accuracy),
    _PlotSpec("temporal_dd.png", "per-pair |Δd|", _temporal_curves, _draw_temporal, "temporal metrics skipped"),
)


def _why_no_panel(rows: list[dict[str, Any]], seq: dict[str, Any], spec: _PlotSpec) -> str:
    """Why sequence ``seq`` (whose result rows are ``rows``) has no panel in ``spec``'s plot."""
    if not any(r["status"] == "ok" for r in rows):  # skipped, failed, or ran and failed to be scored
        return "no method was run and scored on it"
    if seq["gt"] is None:
        return "it has no ground truth (disp/)"
    prefix = spec.skipped_note
    skipped = [n for r in rows for n in r.get("notes") or [] if prefix is not None and n.startswith(prefix)]
    return skipped[0] if skipped else f"no method has {spec.shows} on it"


def _plot_record(doc: dict[str, Any]) -> list[dict[str, Any]]:
    """For each of :data:`PLOTS`: ``{"file": "plots/<name>" or None when not drawn, "sequences":
    the panels drawn, "left_out": {sequence: why it has no panel}}`` (results.json's ``plots``)."""
    record = []
    for spec in PLOTS:
        drawn, left_out = [], {}
        for seq in doc["sequences"]:
            rows = [r for r in doc["results"] if r["sequence"] == seq["name"]]
            if spec.data(rows):
                drawn.append(seq["name"])
            else:
                left_out[seq["name"]] = _why_no_panel(rows, seq, spec)
        record.append({"file": f"plots/{spec.file}" if drawn else None, "name": spec.file, "sequences": drawn,
                       "left_out": left_out})
    return record


def _plot_notes(doc: dict[str, Any]) -> list[str]:
    """One line per plot not drawn, or drawn without some sequences' panels, and why."""
    lines = []
    for plot in doc["plots"] if "plots" in doc else _plot_record(doc):
        why = "; ".join(f"{name}: {reason}" for name, reason in plot["left_out"].items())
        if plot["file"] is None:
            lines.append(f"plots/{plot['name']} not written, no sequence has data ({why})")
        elif why:
            lines.append(f"plots/{plot['name']} has no panel for {why}")
    return lines


def _plots(doc: dict[str, Any], out: Path) -> dict[Path, bytes]:
    """The plots of ``doc`` that have data (``doc["plots"]``), as ``{path in out: PNG bytes}``."""
    from matplotlib.figure import Figure

    from tcstereo_cli.viz import figure_png

    written: dict[Path, bytes] = {}
    for spec, plot in zip(PLOTS, doc["plots"]):
        if plot["file"] is None:
            continue
        fig = Figure(figsize=(5 * len(plot["sequences"]), 4))
        for k, name in enumerate(plot["sequences"]):
            spec.draw(fig.add_subplot(1, len(plot["sequences"]), k + 1),
                      [r for r in doc["results"] if r["sequence"] == name], name)
        written[out / spec.file] = figure_png(fig)
    return written


def _read_record(out: Path, name: str = "results.json") -> dict[str, Any] | None:
    """The record ``name`` (``results.json``, or :data:`PENDING_RECORD`) an earlier bench left in
    ``out``, or ``None`` (none, or not bench's)."""
    try:
        doc = json.loads((out / name).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) and doc.get("tool") == "tcstereo bench" else None


def _recorded_outputs(doc: dict[str, Any]) -> set[Path]:
    """The plots and run folders a bench's record (``results.json``, or :data:`PENDING_RECORD`)
    lists, relative to its ``OUT`` (a record from before ``plots`` was listed: every plot name
    bench writes)."""
    names = {spec.file for spec in PLOTS}
    plots = doc.get("plots")
    if isinstance(plots, list):
        files = [p.get("file") for p in plots if isinstance(p, dict)]
    else:
        files = [f"plots/{n}" for n in names]
    found = {Path(f) for f in files if isinstance(f, str) and Path(f).parent == Path("plots") and Path(f).name in names}
    for row in doc.get("results") or []:
        parts = Path(str(row.get("run_dir") or "")).parts[-3:]  # OUT/runs/<sequence>/<method>, wherever OUT was
        if len(parts) == 3 and parts[0] == "runs" and parts[1] not in (".", "..") and parts[2] in METHOD_KEYS:
            found.add(Path(*parts))
    return found


def _retire(out: Path, stale: set[Path]) -> None:
    """Remove an earlier bench's outputs (:func:`_recorded_outputs`) that this one did not write:
    its plots and its run folders (those holding ``bench_job.json``), and the folder of each once
    empty (``plots/``, ``runs/<sequence>/``); nothing else is touched."""
    for rel in sorted(stale):
        path = out / rel
        if rel.parts[0] == "plots" and path.is_file():
            path.unlink()
        elif rel.parts[0] == "runs" and not path.is_symlink() and (path / "bench_job.json").is_file():
            shutil.rmtree(path)
        else:
            continue
        if not any(path.parent.iterdir()):
            path.parent.rmdir()


def check_out_dir(out: Path) -> None:
    """Refuse ``out`` unless a bench may write there: a folder not there yet, an empty one, or one a
    bench wrote, known by its record (:func:`_read_record`: the ``results.json``, or the
    :data:`PENDING_RECORD` of a bench that has not finished, says ``"tool": "tcstereo bench"``). As
    ``tcstereo run`` refuses a folder holding what a run writes without a run's record, a folder
    holding files of its own is refused (a sequence folder, a ``results.md`` or ``plots/`` of the
    user's), before anything is generated or written (:func:`run_bench` calls it first); a bench
    replaces only what its record lists (:func:`_retire`).

    Raises:
        OutputError: ``bx: holds plots, results.json, results.md but no results of tcstereo bench
            (its results.json is not one tcstereo bench wrote); a bench would write over them: move
            them, or choose another -o``; for a folder of other files, that a bench writes into a new
            or empty folder, or one a bench wrote.
    """
    if os.path.lexists(out) and not out.is_dir():
        raise OutputError(f"{out}: output path exists and is not a folder")
    if not out.is_dir() or _read_record(out) is not None or _read_record(out, PENDING_RECORD) is not None:
        return
    held = sorted(p.name for p in out.iterdir() if not p.name.startswith("."))  # .DS_Store, .gitkeep: no one's
    if not held:
        return
    ours = [n for n in held if n in BENCH_OUTPUTS]
    named = ours or held
    names = ", ".join(named[:4]) + (f" and {len(named) - 4} more" if len(named) > 4 else "")
    why = "its results.json is not one tcstereo bench wrote" if os.path.lexists(out / "results.json") \
        else "no results.json"
    if ours:
        raise OutputError(f"{out}: holds {names} but no results of tcstereo bench ({why}); a bench would write over "
                          "them: move them, or choose another -o")
    raise OutputError(f"{out}: holds {names}, which tcstereo bench did not write ({why}); a bench writes into a new "
                      "or empty folder, or one a bench wrote: choose another -o")


def _claim_out_dir(out: Path) -> None:
    """Make ``out`` (:func:`check_out_dir` has let it through) and, where it holds no bench's record
    yet, write :data:`PENDING_RECORD` listing nothing: a bench stopped before its first run (while
    it generates the sequences) leaves a folder the next bench knows as a bench's."""
    out.mkdir(parents=True, exist_ok=True)
    if _read_record(out) is None and _read_record(out, PENDING_RECORD) is None:
        with atomic_write(out / PENDING_RECORD, "w") as f:
            json.dump(_pending_record(set()), f, indent=2)
            f.write("\n")


def _check_run_folders(out: Path, planned: set[Path]) -> None:
    """Refuse to start when a run folder this bench would replace (``planned``, relative to ``out``)
    holds files bench did not write: a folder without ``bench_job.json`` (atomic writes'
    temporaries aside), a file or a symbolic link there. An empty folder, or one of bench's, is
    replaced.

    Raises:
        OutputError: ``OUT/runs/seq/sgbm: holds files tcstereo bench did not write (no
            bench_job.json); move them, or choose another -o``.
    """
    for rel in sorted(planned):
        path = out / rel
        if path.is_symlink() or (path.exists() and not path.is_dir()):
            raise OutputError(f"{path}: is not a run folder tcstereo bench wrote; move it, or choose another -o")
        if (path.is_dir() and not (path / "bench_job.json").is_file()
                and any(not is_temporary(p.name) for p in path.iterdir())):
            raise OutputError(f"{path}: holds files tcstereo bench did not write (no bench_job.json); move them, "
                              "or choose another -o")


def _pending_record(outputs: set[Path]) -> dict[str, Any]:
    """:data:`PENDING_RECORD` listing ``outputs`` (plots and run folders relative to ``OUT``) as
    ``results.json`` lists them, for :func:`_recorded_outputs`."""
    plots = sorted(p for p in outputs if p.parts[0] == "plots")
    runs = sorted(p for p in outputs if p.parts[0] == "runs")
    return {"tool": "tcstereo bench", "pending": "a bench started here and has not written its results.json: the "
            "outputs it may have left, which the next bench redoes or removes",
            "plots": [{"file": p.as_posix()} for p in plots], "results": [{"run_dir": p.as_posix()} for p in runs]}


def _withdraw_record(out: Path, planned: set[Path]) -> dict[str, Any]:
    """Take back the record of ``out`` before this bench replaces any of its outputs, and return
    the outputs :func:`write_outputs` retires once the new ones are written.

    The plots and run folders the earlier ``results.json`` lists, those a bench stopped before its
    results left in :data:`PENDING_RECORD`, and ``planned`` (the run folders this one writes,
    relative to ``out``) are written to :data:`PENDING_RECORD`; then the earlier ``results.json``
    and ``results.md`` are removed. A bench stopped from here on (even killed) leaves no results
    listing a folder it wiped, and a record by which the next one redoes or removes what it left.
    Returns that record (:func:`_pending_record`)."""
    earlier = _read_record(out)
    outputs = set(planned)
    for doc in (earlier, _read_record(out, PENDING_RECORD)):
        if doc is not None:
            outputs |= _recorded_outputs(doc)
    record = _pending_record(outputs)
    with atomic_write(out / PENDING_RECORD, "w") as f:
        json.dump(record, f, indent=2)
        f.write("\n")
    if earlier is not None:
        for name in ("results.json", "results.md"):
            (out / name).unlink(missing_ok=True)
    return record


def write_outputs(result: BenchResult, earlier: dict[str, Any] | None = None) -> list[Path]:
    """Write ``results.json``, ``plots/*.png`` (those with data) and ``results.md`` into
    ``result.config.out_dir``, all or none (:func:`~tcstereo_cli.io.atomic.atomic_files`), then
    remove what the ``earlier`` benches there wrote (the record :func:`_withdraw_record` returned)
    and this one did not (:func:`_retire`), then :data:`PENDING_RECORD`; returns the written paths."""
    out = result.config.out_dir
    doc = result.to_dict()
    plots = _plots(doc, out / "plots")
    results = json.dumps(doc, indent=2, allow_nan=False) + "\n"
    written = atomic_files({out / "results.json": results.encode(), **plots,
                            out / "results.md": _markdown(doc, list(plots)).encode()})
    if earlier is not None:
        _retire(out, _recorded_outputs(earlier) - _recorded_outputs(doc))
        (out / PENDING_RECORD).unlink(missing_ok=True)
    return written
