"""Training data: clips of ``T`` consecutive stereo frames from several sources, mixed by weight.

Sources (:func:`parse_data_spec` reads them from ``--data``):

* ``synth[:W]`` -- clips rendered on the fly by :func:`tcstereo_cli.synth.clips.make_clip_batch`
  at the crop size (CPU or CUDA), then colour-jittered and erased (no spatial change);
* ``pool:DIR[:W]`` -- clips pre-rendered by the same generator into a folder of shards
  (:mod:`tcstereo_cli.train.pool`), fully augmented when drawn (CPU training);
* ``DIR[:W]`` -- sequence folders in our layout (``left/ right/ disp/*.npy calib.json
  poses_tum.txt``, see docs/architecture.md): ``DIR`` itself or every sequence below it;
* ``tartanair:DIR[:W]`` -- the TartanAir layout (``image_left/NNNNNN_left.png
  image_right/NNNNNN_right.png depth_left/NNNNNN_left_depth.npy pose_left.txt``, 640x480
  frames) anywhere below ``DIR``; its poses are read by
  :func:`tcstereo_cli.io.poses.read_tartanair_poses` (NED body axes turned into the camera's).

Folder sources draw a random sequence (weighted by its number of clips) and a random
start, and get the full stereo augmentation (:mod:`tcstereo_cli.train.augment`).
Sequences shorter than ``T`` are left out, with a note (:attr:`ClipSource.notes`), and so
are folders of our layout that hold some of ``left/ right/ disp/ calib.json`` but not all
(the note names what the first lacks; ``disp/`` alone, as a ``tcstereo run`` folder holds it,
is no part of a sequence); a source left without any is refused, naming them. A
TartanAir trajectory without one of its files (``pose_left.txt`` included) is refused. A
sequence whose ``calib.json`` looks wrong (a baseline over 5 m, ...) gets a note of its own
(:func:`tcstereo_cli.calibration_fit.calibration_warnings`, as ``run`` and ``eval`` warn).

The crop: ``synth`` renders its clips at the crop size; every source of stored frames
(``pool``, our layout, TartanAir) is refused when it starts if its frames are smaller
than the crop on either axis, naming the folder, its frame size, the crop and the largest
crop that fits every stored frame of ``--data`` (:func:`check_crop_fits`,
:class:`CropDoesNotFit`); they are never enlarged to fit. What a crop may be (multiples of
32 that the network can take, :func:`size_refusal`) is one rule, which ``--crop``, ``--val-size``
and that hint share. Sizes are ``(H, W)`` and printed ``HxW``, as ``--crop`` takes them.

A *batch* is a dict: ``left``, ``right`` ``[B, T, 3, H, W]`` float32 in ``[0, 255]``;
``disp`` ``[B, T, 1, H, W]`` float32 positive pixels; ``valid`` ``[B, T, 1, H, W]`` bool;
``T_world_cam`` ``[B, T, 4, 4]`` float64; ``K`` ``[B, 3, 3]`` float64; ``baseline``
``[B]`` float64 metres.

Determinism: the batch of optimiser step ``s`` on rank ``r`` depends only on
``(seed, s, r)`` (:meth:`ClipStream.batch_at`), so resuming at step ``s`` replays the
exact stream without saving any iterator state. Generator seeds used for training are
always ``>= 2**31`` (:data:`TRAIN_SEED_MIN`); held-out validation sequences use seeds
below it (:data:`VALIDATION_SEED_BASE`), so they are never trained on.
"""

from __future__ import annotations

import math
import os
import re
import struct
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from torch import Tensor

from tcstereo_cli.errors import InputError
from tcstereo_cli.io.poses import read_tartanair_poses
from tcstereo_cli.train.augment import AugmentConfig, augment_clip
from tcstereo_cli.wording import inflect, plural

if TYPE_CHECKING:
    from tcstereo_cli.geometry.camera import StereoCalibration

__all__ = [
    "SIZE_MULTIPLE",
    "TARTANAIR_BASELINE_M",
    "TARTANAIR_K",
    "TARTANAIR_SIZE",
    "TARTANAIR_TEST_KEYWORDS",
    "TRAIN_SEED_MIN",
    "VALIDATION_SEED_BASE",
    "ClipSource",
    "ClipStream",
    "CropDoesNotFit",
    "DataSpec",
    "SequenceFolderSource",
    "SynthSource",
    "TartanAirSource",
    "build_sources",
    "check_crop_fits",
    "largest_crop",
    "make_validation_clips",
    "parse_data_spec",
    "resolve_data_spec",
    "size_refusal",
]

#: the source kinds of ``--data`` (a plain ``DIR`` is a folder of sequences in our layout)
DATA_KINDS = ("synth", "pool", "tartanair")
#: smallest generator seed of a training clip; validation seeds lie below it
TRAIN_SEED_MIN = 2**31
#: first generator seed of the held-out validation clips
VALIDATION_SEED_BASE = 900_000
#: training sizes (``--crop``, ``--val-size``) are multiples of this on both axes
SIZE_MULTIPLE = 32

#: TartanAir intrinsics (640x480 images) and baseline, as the reference uses them (SPEC 3.10)
TARTANAIR_K = np.array([[320.0, 0.0, 320.0], [0.0, 320.0, 240.0], [0.0, 0.0, 1.0]])
TARTANAIR_BASELINE_M = 0.25
#: ``(H, W)`` of every TartanAir frame: :data:`TARTANAIR_K` holds for this size only
TARTANAIR_SIZE = (480, 640)
#: the reference's TartanAir test split (``scene/{Easy,Hard}/part``, SPEC 3.10), left out by default
TARTANAIR_TEST_KEYWORDS: tuple[str, ...] = tuple(
    f"{scene}/{level}/{part}"
    for scene, part in [
        ("abandonedfactory", "P002"), ("amusement", "P007"), ("carwelding", "P003"),
        ("endofworld", "P006"), ("gascola", "P001"), ("hospital", "P042"), ("office", "P006"),
        ("office2", "P004"), ("oldtown", "P006"), ("soulcity", "P008"),
    ]
    for level in ("Easy", "Hard")
)

Batch = dict[str, Tensor]


# ----------------------------------------------------------------------------- specs


@dataclass(frozen=True)
class DataSpec:
    """One ``--data`` entry: ``kind`` in ``synth | pool | folder | tartanair``, its path, its weight."""

    kind: str
    path: Path | None = None
    weight: float = 1.0


def _split_weight(text: str) -> tuple[str, float]:
    head, sep, tail = text.rpartition(":")
    if sep and head:
        try:
            w = float(tail)
        except ValueError:
            return text, 1.0
        if not math.isfinite(w) or w <= 0:
            raise ValueError(f"data source {text!r}: the weight must be a positive number, got {tail!r}")
        return head, w
    return text, 1.0


def parse_data_spec(text: str) -> list[DataSpec]:
    """Parse ``"synth[:W],pool:DIR[:W],DIR[:W],tartanair:DIR[:W]"`` (comma-separated).

    A trailing ``:number`` is the weight (default 1). Paths are not checked here.

    Raises:
        ValueError: empty entry, a non-positive weight.

    Example:
        >>> parse_data_spec("synth:3,tartanair:/d/tartan:0.5")
        [DataSpec(kind='synth', path=None, weight=3.0), DataSpec(kind='tartanair', path=PosixPath('/d/tartan'), weight=0.5)]
    """
    specs = []
    for raw in text.split(","):
        item = raw.strip()
        if not item:
            raise ValueError(f"--data {text!r}: empty source between commas")
        body, weight = _split_weight(item)
        kind, _, folder = body.partition(":")
        if body == "synth":
            specs.append(DataSpec("synth", None, weight))
        elif kind == "synth":
            raise ValueError(f"--data {item!r}: the weight of synth must be a number, e.g. synth:2")
        elif kind in ("tartanair", "pool") and not folder:
            raise ValueError(f"--data: '{kind}' needs a folder, e.g. {kind}:/data/{kind}")
        elif kind in ("tartanair", "pool"):
            specs.append(DataSpec(kind, Path(folder), weight))
        elif folder and not Path(body).exists() and Path(kind).is_dir():  # a folder, and a weight that is none
            raise ValueError(f"--data {item!r}: the weight after the folder {kind!r} must be a number, e.g. {kind}:2")
        elif folder and re.fullmatch(r"[A-Za-z][A-Za-z0-9_-]*", kind) and not Path(body).exists():
            raise ValueError(f"--data {item!r}: unknown source kind {kind!r}; the known ones are "
                             f"{', '.join(DATA_KINDS)} (or a sequence folder DIR)")
        else:
            specs.append(DataSpec("folder", Path(body), weight))
    return specs


def resolve_data_spec(text: str) -> str:
    """``text`` (a ``--data`` spec) with every folder made absolute (against the working
    directory), weights and ``synth`` as written; a spec :func:`parse_data_spec` refuses is
    returned unchanged.

    Example:
        >>> resolve_data_spec("synth:2,/d/seqs:0.5")
        'synth:2,/d/seqs:0.5'
    """
    try:
        parse_data_spec(text)
    except ValueError:
        return text
    out = []
    for raw in text.split(","):
        item = raw.strip()
        body, _ = _split_weight(item)
        suffix = item[len(body):]  # ":W" as written, or ""
        kind, _, folder = body.partition(":")
        if body == "synth":
            out.append(item)
        elif kind in ("tartanair", "pool"):
            out.append(f"{kind}:{Path(folder).resolve()}{suffix}")
        else:
            out.append(f"{Path(body).resolve()}{suffix}")
    return ",".join(out)


# ----------------------------------------------------------------------------- sources


class ClipSource(ABC):
    """A supply of training clips.

    Attributes:
        name: how messages name the source.
        notes: what a user should know about it, found when it was built (one line each).
        frame_sizes: ``(H, W)`` of its stored frames that were checked against the crop, each once
            (none for generated clips).
    """

    name: str
    notes: tuple[str, ...] = ()
    frame_sizes: tuple[tuple[int, int], ...] = ()

    @abstractmethod
    def sample(self, n: int, rng: np.random.Generator) -> Batch:
        """``n`` clips as a batch (see the module docstring), on the source's device."""


class SynthSource(ClipSource):
    """Clips rendered on the fly by the synthetic generator, at the crop size.

    Args:
        frames: ``T``. crop: ``(H, W)``. preset: ``easy``, ``hard`` or ``mix`` (each
            call picks one of the two at random). device: where to render.
        augment: photometric augmentation (its spatial part is switched off).
    """

    def __init__(
        self,
        frames: int,
        crop: tuple[int, int],
        preset: str = "mix",
        device: str | torch.device = "cpu",
        augment: AugmentConfig | None = None,
    ) -> None:
        if preset not in ("easy", "hard", "mix"):
            raise ValueError(f"SynthSource: preset must be easy, hard or mix, got {preset!r}")
        self.name = f"synth:{preset}"
        self.frames, self.crop, self.preset, self.device = frames, crop, preset, device
        self.augment = replace(augment or AugmentConfig(), spatial=False, crop=None)

    def sample(self, n: int, rng: np.random.Generator) -> Batch:
        from tcstereo_cli.synth.clips import make_clip_batch

        preset = self.preset if self.preset != "mix" else ("easy", "hard")[int(rng.integers(0, 2))]
        seed = int(rng.integers(TRAIN_SEED_MIN, 2**32))
        raw = make_clip_batch(n, self.frames, self.crop, seed, preset, self.device, occlusion=False)
        return _augment_batch(_normalise_batch(raw), rng, self.augment)


def _coarsest_cells(h: int, w: int, norm_factor: int) -> int:
    """Elements of an ``h x w`` input's map at ``1 / norm_factor`` (stride-2 convolutions round up)."""
    return -(-h // norm_factor) * -(-w // norm_factor)


def _too_coarse(size: tuple[int, int], norm_factor: int, network: str | None) -> str | None:
    """Why ``size`` leaves a single element at the network's coarsest instance-normalised map
    (a phrase that follows the size: ``leaves 1x1 at ...``), or None when it leaves more."""
    h, w = size
    if _coarsest_cells(h, w, norm_factor) > 1:
        return None
    m = SIZE_MULTIPLE
    small = next(n for n in range(m, m * norm_factor + 1, m) if _coarsest_cells(m, n, norm_factor) > 1)
    return (f"leaves 1x1 at the coarsest level of the {network + ' ' if network else ''}network "
            f"(1/{norm_factor} of it), too small for its instance norm; the smallest that work are "
            f"{m}x{small} and {small}x{m}")


def size_refusal(size: tuple[int, int], norm_factor: int = 1, network: str | None = None) -> str | None:
    """Why ``size = (H, W)`` cannot be a training size (``--crop``, ``--val-size``), or None when it can.

    The one rule of those sizes, which their options, :class:`~tcstereo_cli.train.loop.TrainConfig`
    and the hint of :class:`CropDoesNotFit` all apply: positive multiples of
    :data:`SIZE_MULTIPLE` that leave more than one element at the network's coarsest
    instance-normalised map, ``1 / norm_factor`` of the input
    (:func:`~tcstereo_cli.train.loop.coarsest_norm_factor`; 1: no network to ask).

    Args:
        size: ``(H, W)``. norm_factor: the network's. network: its name in the reason (a preset).

    Returns:
        A phrase that follows the size's name, e.g. ``height and width must be positive
        multiples of 32, got 30x64 (HxW)``, or ``32x32 leaves 1x1 at the coarsest level of the
        fast network (1/32 of it), ...``; None for a size that works.
    """
    h, w = size
    m = SIZE_MULTIPLE
    if h <= 0 or w <= 0 or h % m or w % m:
        return f"height and width must be positive multiples of {m}, got {h}x{w} (HxW)"
    reason = _too_coarse(size, norm_factor, network)
    # a square size reads the same either way round; the smallest that work are named both ways round
    return None if reason is None else f"{h}x{w}{'' if h == w else ' (HxW)'} {reason}"


def largest_crop(sizes: Sequence[tuple[int, int]], norm_factor: int = 1) -> tuple[int, int] | None:
    """The largest crop ``(H, W)`` that fits in frames of every ``(H, W)`` of ``sizes`` and that
    :func:`size_refusal` accepts, or None when none does.

    The sizes it accepts are closed upwards (a larger multiple leaves as many elements at
    the coarsest map, or more), so the largest is the pair of multiples of
    :data:`SIZE_MULTIPLE` at or below the smallest height and the smallest width when it is
    accepted, and none fits when it is not.
    """
    m = SIZE_MULTIPLE
    fit = (min(h for h, _ in sizes) // m * m, min(w for _, w in sizes) // m * m)
    return fit if size_refusal(fit, norm_factor) is None else None


class CropDoesNotFit(InputError):
    """Stored frames smaller than the crop on either axis (:func:`check_crop_fits`).

    The message names ``where``, its frame size and the crop, then the largest crop that
    fits all of ``sizes`` and that ``--crop`` accepts for the network (:func:`largest_crop`),
    or that none does and why. Every size is printed ``HxW``, as ``--crop`` takes it.

    Attributes:
        where: the folder of the frames. size: their ``(H, W)``. crop: the ``(H, W)`` refused.
        sizes: ``(H, W)`` of every stored frame the hint is for (``size`` among them).
    """

    def __init__(
        self,
        where: str | Path,
        size: tuple[int, int],
        crop: tuple[int, int],
        sizes: Sequence[tuple[int, int]] = (),
        norm_factor: int = 1,
        network: str | None = None,
    ) -> None:
        self.where, self.size, self.crop = where, tuple(size), tuple(crop)
        self.sizes = tuple(dict.fromkeys([self.size, *(tuple(s) for s in sizes)]))
        (h, w), (ch, cw) = self.size, self.crop
        low, narrow = min(s[0] for s in self.sizes), min(s[1] for s in self.sizes)
        them = ("them" if (low, narrow) == (h, w) else
                f"all the stored frames (the lowest are {low} high, the narrowest {narrow} wide)")
        fit = largest_crop(self.sizes, norm_factor)
        m = SIZE_MULTIPLE
        if fit is not None:
            hint = f"the largest --crop that fits {them} is {fit[0]}x{fit[1]} (HxW)"
        elif low < m or narrow < m:
            hint = f"no --crop fits {them}: --crop takes multiples of {m}"
        else:
            within = (low // m * m, narrow // m * m)
            hint = (f"no --crop fits {them}: the largest within them, {within[0]}x{within[1]} (HxW), "
                    f"{_too_coarse(within, norm_factor, network)}")
        super().__init__(f"{where}: frames of {h}x{w} (HxW) are smaller than --crop {ch}x{cw} (HxW); {hint}")


def check_crop_fits(
    where: str | Path,
    size: tuple[int, int],
    crop: tuple[int, int],
    sizes: Sequence[tuple[int, int]] = (),
    norm_factor: int = 1,
    network: str | None = None,
) -> None:
    """Refuse frames of ``size = (H, W)`` smaller than ``crop`` on either axis.

    Args:
        where: how the message names the frames (their folder). size, crop: ``(H, W)``.
        sizes: the other stored frames the crop must fit (the hint fits them all).
        norm_factor, network: those of :func:`size_refusal`, which the hint's crop passes.

    Raises:
        CropDoesNotFit: naming ``where``, the frame size, the crop and the largest crop that
            fits, or that none does.
    """
    (h, w), (ch, cw) = size, crop
    if h >= ch and w >= cw:
        return
    raise CropDoesNotFit(where, size, crop, sizes, norm_factor, network)


@dataclass(frozen=True)
class _Sequence:
    folder: Path  # the sequence (our layout) or trajectory (TartanAir) folder
    left: list[Path]
    right: list[Path]
    disp: list[Path]
    K: np.ndarray
    baseline_m: float
    T_world_cam: np.ndarray
    depth: bool  # files hold depth (TartanAir), not disparity
    size: tuple[int, int] | None = None  # (H, W) of every frame; None: that of the clip's first left image
    numbers: list[int] | None = None  # frame numbers of the file names (TartanAir), quoted in errors
    notes: tuple[str, ...] = ()  # what a user should know about it (its calibration), said if it is kept

    def frame(self, i: int) -> str:
        """How errors name frame ``i``: its file-name number (``000012``) where known, else ``i``."""
        return f"{self.numbers[i]:06d}" if self.numbers is not None else str(i)


def _size_error(
    path: Path, found: tuple[int, ...], expected: tuple[int, int], frame: str, tartanair: bool
) -> InputError:
    """The :class:`InputError` for a frame file of shape ``found`` (``H, W, ...``) where ``expected`` was due."""
    fh, fw = found[:2]
    if tartanair:
        return InputError(
            f"{path}: TartanAir frames are 640x480 (width x height), this one is {fw}x{fh} (frame {frame})"
        )
    h, w = expected
    return InputError(
        f"{path}: {fw}x{fh} (width x height), but the clip's first left image is {w}x{h} (frame {frame})"
    )


class _FolderSource(ClipSource):
    """Random clips from a list of sequences on disk, fully augmented.

    Sequences shorter than ``frames`` are left out, with a note; the frames of those kept
    must be at least ``augment.crop`` (:func:`check_crop_fits`, on the first left image; the
    hint of a refusal fits every sequence kept). The notes of the sequences kept
    (:attr:`_Sequence.notes`) are the source's too, after those of what was left out.

    Args:
        partial: the folders of our layout left out for holding only part of a sequence, with
            the parts each lacks (:func:`_partial_folders`), said in the first note or in the refusal.

    Raises:
        InputError: no sequence of ``frames`` frames; :class:`CropDoesNotFit`: a sequence
            smaller than the crop.
    """

    def __init__(
        self,
        name: str,
        sequences: list[_Sequence],
        frames: int,
        augment: AugmentConfig,
        partial: Sequence[tuple[Path, tuple[str, ...]]] = (),
    ) -> None:
        self.name = name
        self.frames = frames
        self.augment = augment
        self.sequences = [s for s in sequences if len(s.left) >= frames]
        if not self.sequences:
            longest = max(sequences, key=lambda s: len(s.left))
            also = f"; besides, {_partial_phrase(partial)}" if partial else ""
            raise InputError(f"{name}: no sequence has at least {frames} frames (--frames); the longest of its "
                             f"{len(sequences)}, {longest.folder}, has {len(longest.left)}{also}")
        partial_note = (
            (f"{name}: {len(partial)} of {plural(len(partial) + len(sequences), 'folder')} with part of a sequence "
             f"({' '.join(_OUR_PARTS)}) {inflect(len(partial), 'lacks', 'lack')} the rest and "
             f"{inflect(len(partial), 'is', 'are')} left out, the first {_lacking(*partial[0])}",)
            if partial else ()
        )
        self.notes = (*partial_note, *_short_sequence_notes(name, sequences, frames),
                      *(note for seq in self.sequences for note in seq.notes))
        if augment.spatial and augment.crop is not None:
            sizes = [seq.size or _image_size(seq.left[0]) for seq in self.sequences]
            self.frame_sizes = tuple(dict.fromkeys(sizes))
            for seq, size in zip(self.sequences, sizes):
                check_crop_fits(seq.folder, size, augment.crop, self.frame_sizes)
        counts = np.array([len(s.left) - frames + 1 for s in self.sequences], dtype=np.float64)
        self._p = counts / counts.sum()

    def _load(self, seq: _Sequence, start: int) -> dict[str, Tensor]:
        from tcstereo_cli.io.disparity import read_disparity
        from tcstereo_cli.io.frames import read_rgb

        lefts, rights, disps = [], [], []
        size = seq.size
        for i in range(start, start + self.frames):
            number = seq.numbers[i] if seq.numbers is not None else i
            left = read_rgb(seq.left[i], number)
            size = size or left.shape[:2]
            right = read_rgb(seq.right[i], number)
            if seq.depth:
                disp = _read_depth_as_disparity(seq.disp[i], seq.K, seq.baseline_m)
            else:
                disp = read_disparity(seq.disp[i])
            if not np.any(np.isfinite(disp) & (disp > 0)):
                raise InputError(f"{seq.disp[i]}: no valid ground truth: every value NaN, infinite or <= 0")
            for path, arr in ((seq.left[i], left), (seq.right[i], right), (seq.disp[i], disp)):
                if arr.shape[:2] != size:
                    raise _size_error(path, arr.shape, size, seq.frame(i), tartanair=seq.depth)
            lefts.append(left)
            rights.append(right)
            disps.append(disp)
        img = lambda a: torch.from_numpy(np.stack(a)).permute(0, 3, 1, 2).float()  # noqa: E731
        disp = torch.from_numpy(np.stack(disps)).float()[:, None]
        return {
            "left": img(lefts),
            "right": img(rights),
            "disp": disp,
            "valid": disp > 0,
            "K": torch.from_numpy(seq.K.copy()),
            "T_world_cam": torch.from_numpy(seq.T_world_cam[start : start + self.frames].copy()),
            "baseline": torch.tensor(seq.baseline_m, dtype=torch.float64),
        }

    def sample(self, n: int, rng: np.random.Generator) -> Batch:
        clips = []
        for _ in range(n):
            seq = self.sequences[int(rng.choice(len(self.sequences), p=self._p))]
            start = int(rng.integers(0, len(seq.left) - self.frames + 1))
            clips.append(augment_clip(self._load(seq, start), rng, self.augment))
        return _stack_clips(clips)


def _short_sequence_notes(name: str, sequences: list[_Sequence], frames: int) -> tuple[str, ...]:
    """The note on the sequences of ``name`` shorter than ``frames`` (none when there are none)."""
    short = [s for s in sequences if len(s.left) < frames]
    if not short:
        return ()
    first, n = short[0], len(short[0].left)
    k = len(short)
    return (f"{name}: {k} of {plural(len(sequences), 'sequence')} {inflect(k, 'has', 'have')} fewer than "
            f"{plural(frames, 'frame')} (--frames) and {inflect(k, 'is', 'are')} left out, the first "
            f"{first.folder} ({plural(n, 'frame')})",)


def _read_depth_as_disparity(path: Path, K: np.ndarray, baseline_m: float) -> np.ndarray:
    """Disparity ``[H, W]`` float32 from a depth ``.npy`` (metres); invalid depth -> 0."""
    from tcstereo_cli.geometry.camera import StereoCalibration, disparity_from_depth

    depth = _read_depth(path).astype(np.float64)
    if depth.ndim != 2:
        raise InputError(f"{path}: depth must be [H, W], got shape {list(depth.shape)}")
    calib = StereoCalibration(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), float(baseline_m))
    return disparity_from_depth(depth, calib)


#: the parts of a sequence folder in our layout (a name ending in ``/`` is a folder)
_OUR_PARTS = ("left/", "right/", "disp/", "calib.json")
#: ... and of a TartanAir trajectory folder
_TARTANAIR_PARTS = ("image_left/", "image_right/", "depth_left/", "pose_left.txt")


def _is_our_sequence(d: Path) -> bool:
    return all((d / part).is_dir() if part.endswith("/") else (d / part).is_file() for part in _OUR_PARTS)


def _folders_holding(root: Path, parts: Sequence[str]) -> dict[Path, tuple[str, ...]]:
    """``{folder: the parts it holds, in the order of parts}`` of ``root`` and every folder below
    it that holds at least one of ``parts`` (names; one ending in ``/`` is a folder, a link to one
    included), in sorted order. Links to folders are not descended into, as ``Path.rglob`` does not."""
    found: dict[Path, tuple[str, ...]] = {}
    for top, dirs, files in os.walk(root):
        names = {f"{d}/" for d in dirs} | set(files)
        held = tuple(part for part in parts if part in names)
        if held:
            found[Path(top)] = held
    return dict(sorted(found.items()))


#: what a folder of ``tcstereo run`` holds of :data:`_OUR_PARTS` (beside its run.json): alone it is no
#: part of a sequence
_RUN_OUTPUT_PARTS = ("disp/",)


def _partial_folders(
    root: Path, parts: Sequence[str], not_alone: Sequence[str] = ()
) -> tuple[list[Path], list[tuple[Path, tuple[str, ...]]]]:
    """The folders of ``root`` (itself or below it) that hold all of ``parts``, and those that hold
    some but not all, each with the parts it lacks (:func:`_folders_holding`); a folder holding
    only parts of ``not_alone`` is neither."""
    whole, partial = [], []
    for d, held in _folders_holding(root, parts).items():
        if len(held) == len(parts):
            whole.append(d)
        elif not set(held) <= set(not_alone):
            partial.append((d, tuple(p for p in parts if p not in held)))
    return whole, partial


def _lacking(folder: Path, lacks: Sequence[str]) -> str:
    """``DIR (no calib.json)``, ``DIR (no right/ or calib.json)``: a folder of :func:`_partial_folders`."""
    return f"{folder} ({_no(lacks)})"


def _no(lacks: Sequence[str]) -> str:
    """``no calib.json``, ``no right/ or calib.json``, ``no left/, right/ or disp/``."""
    return f"no {lacks[0] if len(lacks) == 1 else ', '.join(lacks[:-1]) + ' or ' + lacks[-1]}"


def _partial_phrase(partial: Sequence[tuple[Path, tuple[str, ...]]]) -> str:
    """``DIR holds part of a sequence (no calib.json)`` for one folder of :func:`_partial_folders`,
    ``2 folders hold part of a sequence, the first DIR (no right/ or calib.json)`` for more."""
    d, lacks = partial[0]
    if len(partial) == 1:
        return f"{d} holds part of a sequence ({_no(lacks)})"
    return f"{len(partial)} folders hold part of a sequence, the first {_lacking(d, lacks)}"


def _calibration_notes(calib_file: Path, calib: StereoCalibration, size: tuple[int, int]) -> tuple[str, ...]:
    """The note on ``calib``, read from ``calib_file``, for frames of ``size`` ``(H, W)``: what
    :func:`~tcstereo_cli.calibration_fit.calibration_warnings` finds wrong with it (a baseline over
    5 m, ...), as ``run`` and ``eval`` warn it, in one line naming the file; none when nothing is."""
    from tcstereo_cli.calibration_fit import calibration_warnings

    found = calibration_warnings(calib, size)
    return (f"{calib_file}: {'; '.join(found)}",) if found else ()


def _read_our_sequence(d: Path) -> _Sequence:
    from tcstereo_cli.io.calib import read_calibration
    from tcstereo_cli.io.disparity import list_frame_files
    from tcstereo_cli.io.frames import open_frames
    from tcstereo_cli.io.poses import read_poses

    left_src = open_frames(d / "left")
    right_src = open_frames(d / "right")
    disp_files = list_frame_files(d / "disp", suffixes=(".npy", ".pfm", ".png"))
    pose_file = d / "poses_tum.txt"
    if not pose_file.is_file():
        raise InputError(f"{pose_file}: missing (training on a sequence needs its poses)")
    traj = read_poses(pose_file)
    calib = read_calibration(d / "calib.json")
    left_numbers = getattr(left_src, "numbers", None)
    right_numbers = getattr(right_src, "numbers", None)
    if left_numbers is not None and right_numbers is not None:
        # pair the three views by the frame number of their file names, never by position
        views = (
            ("left", "left image", dict(zip(left_numbers, left_src.files))),
            ("right", "right image", dict(zip(right_numbers, right_src.files))),
            ("disp", "disparity", disp_files),
        )
        numbers = sorted(set().union(*(files for _, _, files in views)))
        for n in numbers:
            for folder, what, files in views:
                if n not in files:
                    raise InputError(f"{d}: frame {n:06d} has no {what} (no {folder}/{n:06d}.* file)")
        left, right, disp = ([files[n] for n in numbers] for _, _, files in views)
    else:
        left, right, disp = list(left_src.files), list(right_src.files), list(disp_files.values())
    n = len(left)
    if not (len(right) == len(disp) == len(traj) == n):
        raise InputError(
            f"{d}: {n} left, {len(right)} right, {len(disp)} disparity files and {len(traj)} poses; they must match"
        )
    notes = _calibration_notes(d / "calib.json", calib, _image_size(left[0])) if left else ()
    return _Sequence(
        d, left, right, disp, calib.K.astype(np.float64), float(calib.baseline_m),
        traj.T_world_cam, depth=False, notes=notes,
    )


class SequenceFolderSource(_FolderSource):
    """Sequence folders in our layout: ``root`` itself, or every sequence folder below it.

    A folder that holds some of ``left/ right/ disp/ calib.json`` but not all is left out, with
    a note naming how many and the first, with what it lacks; when no whole sequence folder is
    found, the refusal names them so. A folder holding ``disp/`` alone is what ``tcstereo run``
    writes, and is passed over in silence. A ``calib.json`` that looks wrong gets a note of its own.
    """

    def __init__(self, root: Path, frames: int, augment: AugmentConfig) -> None:
        root = Path(root)
        if not root.is_dir():
            raise InputError(f"{root}: training data folder not found")
        dirs, partial = ([root], []) if _is_our_sequence(root) else _partial_folders(root, _OUR_PARTS,
                                                                                     _RUN_OUTPUT_PARTS)
        if not dirs:
            raise InputError(f"{root}: no sequence folder ({' '.join(_OUR_PARTS)}) found"
                             + (f"; {_partial_phrase(partial)}" if partial else ""))
        super().__init__(str(root), [_read_our_sequence(d) for d in dirs], frames, augment, partial)


def _numbered_files(d: Path, suffix: str) -> dict[int, Path]:
    """``{frame number: file}`` of the ``NNNNNN<suffix>`` files in ``d`` (empty if ``d`` is missing).

    Raises:
        InputError: a file ending in ``suffix``'s extension without a frame number, or two
            files of one frame number (names them).
    """
    ext = suffix[suffix.rindex("."):]
    name = re.compile(rf"(\d+){re.escape(suffix)}")
    out: dict[int, Path] = {}
    for f in sorted(d.glob(f"*{ext}")):
        m = name.fullmatch(f.name)
        if m is None:
            raise InputError(f"{f}: not a TartanAir frame file name (expected NNNNNN{suffix})")
        n = int(m.group(1))
        if n in out:
            raise InputError(f"{f}: a second file for frame {n:06d} (besides {out[n].name})")
        out[n] = f
    return out


def _image_size(path: Path) -> tuple[int, int]:
    """``(H, W)`` of an image file: from its PNG header alone (24 bytes), else by decoding it."""
    from tcstereo_cli.io.frames import read_rgb

    try:
        with path.open("rb") as f:
            head = f.read(24)
    except OSError as err:
        raise InputError(f"{path}: cannot read image: {err.strerror or err}") from None
    if head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR":
        w, h = struct.unpack(">II", head[16:24])
        return h, w
    return read_rgb(path).shape[:2]


def _npy_shape(path: Path) -> tuple[int, ...]:
    """Shape of the array in a depth ``.npy`` file, from its header (the data is memory-mapped, not
    read); a file that cannot be mapped so is read by :func:`_read_depth`, which says why.

    Raises:
        InputError: not a ``.npy`` file of numbers (:func:`~tcstereo_cli.io.disparity.read_npy`).
    """
    try:
        return tuple(np.load(path, mmap_mode="r", allow_pickle=False).shape)
    except (OSError, ValueError):
        return _read_depth(path).shape


def _read_depth(path: Path) -> np.ndarray:
    """The depth array of a TartanAir ``.npy`` file, read as the sequence folders' disparity is
    (:func:`~tcstereo_cli.io.disparity.read_npy`: ``PATH: not a depth array (not a NumPy .npy file)``
    for a file of another kind).

    Raises:
        InputError: a missing or unreadable file, or one that holds no array of numbers.
    """
    from tcstereo_cli.io.disparity import read_npy

    return read_npy(path, "depth")


_TARTANAIR_VIEWS = (  # folder, file-name suffix, what errors call it
    ("image_left", "_left.png", "left image"),
    ("image_right", "_right.png", "right image"),
    ("depth_left", "_left_depth.npy", "depth"),
)


def _read_tartanair_trajectory(d: Path) -> _Sequence:
    """The trajectory in folder ``d`` (``image_left/ image_right/ depth_left/ pose_left.txt``).

    Files are paired by the frame number of their names, which must run without gaps,
    one pose line per frame. The first frame's left, right and depth must be 640x480
    (their headers are read); later frames are checked when a clip draws them.

    Raises:
        InputError: no left images; a frame without its right image or depth (or the
            reverse), or a gap in the numbers (names the frame); a pose count that differs
            from the frame count; a first frame that is not 640x480 (names the file).
    """
    poses = read_tartanair_poses(d / "pose_left.txt")
    files = [_numbered_files(d / folder, suffix) for folder, suffix, _ in _TARTANAIR_VIEWS]
    if not files[0]:
        raise InputError(f"{d / 'image_left'}: no left images (NNNNNN_left.png)")
    numbers = sorted(set().union(*files))
    for n in numbers:
        for view, (folder, suffix, what) in zip(files, _TARTANAIR_VIEWS):
            if n not in view:
                raise InputError(f"{d}: frame {n:06d} has no {what} ({folder}/{n:06d}{suffix} not found)")
    for a, b in zip(numbers, numbers[1:]):
        if b != a + 1:
            raise InputError(f"{d}: frame {a + 1:06d} is missing (the frame numbers jump from {a:06d} to {b:06d})")
    if len(poses) != len(numbers):
        raise InputError(
            f"{d / 'pose_left.txt'}: {len(poses)} poses for {len(numbers)} frames "
            f"({numbers[0]:06d} to {numbers[-1]:06d}); there must be one line per frame"
        )
    left, right, depth = ([view[n] for n in numbers] for view in files)
    first = f"{numbers[0]:06d}"
    depth_shape = _npy_shape(depth[0])
    if len(depth_shape) != 2:
        raise InputError(f"{depth[0]}: depth must be [H, W], got shape {list(depth_shape)} (frame {first})")
    for path, shape in ((left[0], _image_size(left[0])), (right[0], _image_size(right[0])),
                        (depth[0], depth_shape)):
        if shape != TARTANAIR_SIZE:
            raise _size_error(path, shape, TARTANAIR_SIZE, first, tartanair=True)
    return _Sequence(
        d, left, right, depth, TARTANAIR_K.copy(), TARTANAIR_BASELINE_M, poses, depth=True,
        size=TARTANAIR_SIZE, numbers=numbers,
    )


class TartanAirSource(_FolderSource):
    """Every TartanAir trajectory folder (one holding any of ``image_left/ image_right/
    depth_left/ pose_left.txt``) below ``root``, ``root`` included.

    Disparity is ``fx·B / depth = 80 / depth``; intrinsics and baseline are the
    dataset's fixed ones (:data:`TARTANAIR_K`), which hold for 640x480 frames only, so
    frames of another size are refused, not rescaled (:func:`_read_tartanair_trajectory`
    checks each trajectory's files and first frame now, the other frames when drawn).
    Trajectories whose path contains one of ``exclude`` (default: the reference's test
    split) are skipped; when they are all that is found, the refusal says so and names them.

    Raises:
        InputError: ``root`` missing or without trajectories, only trajectories of ``exclude``,
            a trajectory without ``pose_left.txt`` (names the file), or a malformed trajectory.
    """

    def __init__(
        self,
        root: Path,
        frames: int,
        augment: AugmentConfig,
        exclude: Sequence[str] = TARTANAIR_TEST_KEYWORDS,
    ) -> None:
        root = Path(root)
        if not root.is_dir():
            raise InputError(f"{root}: TartanAir folder not found")
        seqs, excluded = [], []
        for d, held in _folders_holding(root, _TARTANAIR_PARTS).items():
            rel = f"/{d.resolve().as_posix().lower()}/"
            if any(f"/{k.lower().strip('/')}/" in rel for k in exclude):
                excluded.append(d)
                continue
            if "pose_left.txt" not in held:  # a missing file is refused naming it, as a missing frame is
                raise InputError(f"{d / 'pose_left.txt'}: missing (the TartanAir trajectory {d} holds "
                                 f"{' '.join(held)}; training on it needs its poses)")
            seqs.append(_read_tartanair_trajectory(d))
        if not seqs and excluded:
            raise InputError(_all_excluded(root, excluded, tuple(exclude) == TARTANAIR_TEST_KEYWORDS))
        if not seqs:
            raise InputError(f"{root}: no TartanAir trajectory ({' '.join(_TARTANAIR_PARTS)}) found")
        super().__init__(f"tartanair:{root}", seqs, frames, augment)


def _all_excluded(root: Path, excluded: Sequence[Path], test_split: bool) -> str:
    """The refusal of a TartanAir folder whose trajectories are all left out as ``excluded``:
    how many, and which (up to 5, below ``root``); ``test_split``: ``exclude`` is the reference's
    test split (:data:`TARTANAIR_TEST_KEYWORDS`)."""
    why = (f"the reference's {len(TARTANAIR_TEST_KEYWORDS)} test trajectories, which training leaves out"
           if test_split else "the trajectories excluded from training")
    if len(excluded) == 1:
        return f"{root}: no TartanAir trajectory to train on: the one found, {excluded[0]}, is one of {why}"
    names = [d.relative_to(root).as_posix() for d in excluded[:5]]
    more = f" and {len(excluded) - 5} more" if len(excluded) > 5 else ""
    listed = f"{', '.join(names)}{more}" if more else f"{', '.join(names[:-1])} and {names[-1]}"
    return f"{root}: no TartanAir trajectory to train on: the {len(excluded)} found ({listed}) are among {why}"


def build_sources(
    specs: Sequence[DataSpec],
    frames: int,
    crop: tuple[int, int],
    synth_preset: str = "mix",
    synth_device: str | torch.device = "cpu",
    augment: AugmentConfig | None = None,
    norm_factor: int = 1,
    network: str | None = None,
) -> list[ClipSource]:
    """The :class:`ClipSource` of every spec (folders are scanned now; errors name them).

    Stored frames smaller than ``crop`` are refused once every source is scanned
    (:class:`CropDoesNotFit`, for the first folder found too small), with the largest crop
    that fits all the stored frames of ``specs`` and that ``--crop`` accepts for a network of
    ``norm_factor`` named ``network`` (:func:`size_refusal`; the defaults: any multiple of 32).
    """
    aug = replace(augment or AugmentConfig(), crop=crop, spatial=True)
    out: list[ClipSource] = []
    refused: CropDoesNotFit | None = None
    sizes: list[tuple[int, int]] = []
    for spec in specs:
        try:
            if spec.kind == "synth":
                source: ClipSource = SynthSource(frames, crop, synth_preset, synth_device, aug)
            elif spec.kind == "pool":
                from tcstereo_cli.train.pool import PoolSource

                source = PoolSource(spec.path, frames, crop, aug)
            elif spec.kind == "tartanair":
                source = TartanAirSource(spec.path, frames, aug)
            elif spec.kind == "folder":
                source = SequenceFolderSource(spec.path, frames, aug)
            else:
                raise ValueError(f"build_sources: unknown kind {spec.kind!r}")
        except CropDoesNotFit as err:  # said once the hint can fit every source's frames
            refused = refused or err
            sizes += err.sizes
            continue
        sizes += source.frame_sizes
        out.append(source)
    if refused is not None:
        raise CropDoesNotFit(refused.where, refused.size, crop, sizes, norm_factor, network) from None
    return out


# ----------------------------------------------------------------------------- batches


def _normalise_batch(raw: dict) -> Batch:
    """Dtypes of the module docstring; drops keys the trainer does not use."""
    out = {
        "left": raw["left"].float(),
        "right": raw["right"].float(),
        "disp": raw["disp"].float(),
        "valid": raw["valid"] > 0.5 if raw["valid"].dtype != torch.bool else raw["valid"],
        "T_world_cam": raw["T_world_cam"].to(torch.float64),
        "K": raw["K"].to(torch.float64),
        "baseline": torch.as_tensor(raw["baseline"]).to(torch.float64).reshape(-1),
    }
    B, T = out["left"].shape[:2]
    for key, shape in (("disp", (B, T, 1)), ("valid", (B, T, 1)), ("T_world_cam", (B, T, 4, 4)), ("K", (B, 3, 3))):
        if tuple(out[key].shape[: len(shape)]) != shape:
            raise ValueError(f"clip batch: {key} must start with {list(shape)}, got {list(out[key].shape)}")
    if out["baseline"].shape != (B,):
        raise ValueError(f"clip batch: baseline must be [{B}], got {list(out['baseline'].shape)}")
    return out


def _stack_clips(clips: list[dict[str, Tensor]]) -> Batch:
    keys = ("left", "right", "disp", "valid", "T_world_cam", "K", "baseline")
    return {k: torch.stack([c[k] for c in clips]) for k in keys}


def _augment_batch(batch: Batch, rng: np.random.Generator, cfg: AugmentConfig) -> Batch:
    n = batch["left"].shape[0]
    clips = [augment_clip({k: v[i] for k, v in batch.items()}, rng, cfg) for i in range(n)]
    return _stack_clips(clips)


class ClipStream:
    """Batches of clips drawn from weighted sources, a pure function of ``(seed, step, rank)``.

    Every batch item picks its source at random by weight; items of one source are
    drawn together. Items are ordered by source.

    Args:
        sources: clip sources. weights: one positive weight per source.
        batch: clips per batch (per rank). seed: stream seed. rank: process rank (DDP).
        device: where batches are delivered.
    """

    def __init__(
        self,
        sources: Sequence[ClipSource],
        weights: Sequence[float],
        batch: int,
        seed: int,
        rank: int = 0,
        device: str | torch.device = "cpu",
    ) -> None:
        if len(sources) != len(weights) or not sources:
            raise ValueError(f"ClipStream: {len(sources)} sources but {len(weights)} weights")
        w = np.asarray(weights, dtype=np.float64)
        if np.any(w <= 0):
            raise ValueError(f"ClipStream: weights must be positive, got {list(weights)}")
        self.sources = list(sources)
        self.p = w / w.sum()
        self.batch, self.seed, self.rank, self.device = batch, seed, rank, torch.device(device)

    def batch_at(self, step: int) -> Batch:
        """The batch of optimiser step ``step`` (0-based) on this rank."""
        rng = np.random.default_rng([self.seed, step, self.rank])
        picks = rng.choice(len(self.sources), size=self.batch, p=self.p)
        parts = []
        for s, source in enumerate(self.sources):
            n = int(np.count_nonzero(picks == s))
            if n:
                sub = np.random.default_rng(rng.integers(0, 2**63))
                parts.append({k: v.to(self.device) for k, v in source.sample(n, sub).items()})
        return {k: torch.cat([p[k] for p in parts]) for k in parts[0]}


def make_validation_clips(
    presets: Sequence[str] = ("easy", "hard"),
    clips_per_preset: int = 2,
    frames: int = 4,
    size: tuple[int, int] = (256, 320),
    device: str | torch.device = "cpu",
) -> dict[str, Batch]:
    """Held-out generated clips: ``{preset: batch}``, seeds ``VALIDATION_SEED_BASE + k``.

    No augmentation. The seeds are fixed, so every run validates on the same clips,
    and lie below :data:`TRAIN_SEED_MIN`, so no training clip shares them.
    """
    from tcstereo_cli.synth.clips import make_clip_batch

    out = {}
    for k, preset in enumerate(presets):
        raw = make_clip_batch(clips_per_preset, frames, size, VALIDATION_SEED_BASE + k, preset, device)
        out[preset] = _normalise_batch(raw)
    return out
