"""A pool of pre-rendered synthetic training clips on disk.

Rendering a clip costs more CPU time than a training step of the ``fast``
preset, so CPU training renders a pool once (in the background, or on another
machine) and samples from it, with fresh photometric augmentation every time a
clip is drawn. The pool is a folder of shards ``pool-XXXX.pt``, each a dict of
one :func:`tcstereo_cli.synth.clips.make_clip_batch` call:

* ``left``, ``right``: ``[N, T, 3, H, W]`` uint8;
* ``disp``: ``[N, T, 1, H, W]`` float32 pixels; ``valid``: ``[N, T, 1, H, W]`` bool
  (stored, not read back: sampling recomputes it with
  :func:`tcstereo_cli.synth.clips.ground_truth_valid`, because pools rendered before
  the pixels whose match leaves the right image were supervised (4-9 % of the pixels,
  at the left border) stored a mask without them);
* ``T_world_cam``: ``[N, T, 4, 4]`` float64; ``K``: ``[N, 3, 3]`` float64;
  ``baseline``: ``[N]`` float64 metres;
* ``meta``: ``{"seed", "preset", "size", "frames"}``.

Shard ``k`` is rendered from generator seed ``TRAIN_SEED_MIN + seed * 100_000 + k``,
so pools never share scenes with the held-out validation or benchmark seeds.

Render a pool::

    python -m tcstereo_cli.train.pool runs/pool --shards 150 --clips 4 --frames 3 --size 256x320
"""

from __future__ import annotations

import argparse
import pickle
import re
import sys
import zipfile
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from tcstereo_cli.errors import InputError, TcstereoError
from tcstereo_cli.synth.clips import ground_truth_valid
from tcstereo_cli.train.augment import AugmentConfig
from tcstereo_cli.train.data import (
    TRAIN_SEED_MIN, Batch, ClipSource, _augment_batch, _normalise_batch, check_crop_fits,
)
from tcstereo_cli.wording import plural

__all__ = ["SHARD_SHAPES", "PoolSource", "load_shard", "render_pool"]


def shard_seed(seed: int, index: int) -> int:
    """Generator seed of shard ``index`` of a pool made with ``seed``."""
    return TRAIN_SEED_MIN + seed * 100_000 + index


def render_pool(
    out_dir: Path,
    shards: int,
    clips: int,
    frames: int,
    size: tuple[int, int],
    seed: int = 0,
    presets: tuple[str, ...] = ("easy", "hard"),
) -> list[Path]:
    """Render ``shards`` shards of ``clips`` clips (presets alternate); existing shards are kept.

    Returns:
        The shard paths, in order.

    Raises:
        OutputError: ``out_dir`` cannot be made (a file in the way,
            :func:`~tcstereo_cli.io.atomic.make_output_folder`) or a shard cannot be written.
    """
    from tcstereo_cli.io.atomic import atomic_dump, make_output_folder
    from tcstereo_cli.synth.clips import make_clip_batch

    make_output_folder(out_dir)
    paths = []
    for k in range(shards):
        path = out_dir / f"pool-{k:04d}.pt"
        paths.append(path)
        if path.exists():
            continue
        preset = presets[k % len(presets)]
        raw = make_clip_batch(clips, frames, size, shard_seed(seed, k), preset, "cpu", occlusion=False)
        shard = {
            "left": raw["left"].round().clamp(0, 255).to(torch.uint8),
            "right": raw["right"].round().clamp(0, 255).to(torch.uint8),
            "disp": raw["disp"].float(),
            "valid": raw["valid"].bool(),
            "T_world_cam": raw["T_world_cam"].double(),
            "K": raw["K"].double(),
            "baseline": torch.as_tensor(raw["baseline"]).double().reshape(-1),
            "meta": {"seed": shard_seed(seed, k), "preset": preset, "size": list(size), "frames": frames},
        }
        atomic_dump(path, lambda f: torch.save(shard, f))
        print(f"{path.name}: {preset} {clips} clips x {frames} frames {size[0]}x{size[1]}", flush=True)
    return paths


#: what :meth:`PoolSource.sample` reads of a shard, with the shape each must have (``N`` clips of
#: ``T`` frames of ``H x W``; ``valid`` is recomputed from ``disp``, ``meta`` is not read)
SHARD_SHAPES = {
    "left": "[N, T, 3, H, W]", "right": "[N, T, 3, H, W]", "disp": "[N, T, 1, H, W]",
    "T_world_cam": "[N, T, 4, 4]", "K": "[N, 3, 3]", "baseline": "[N]",
}


def _not_a_shard(path: Path, why: str) -> InputError:
    """``PATH: not a pool shard (why)``."""
    return InputError(f"{path}: not a pool shard ({why})")


def load_shard(path: Path) -> dict[str, Tensor]:
    """The shard ``path``, memory-mapped, once it is known to be one: a ``torch.save`` zip archive
    holding the tensors of :data:`SHARD_SHAPES` with shapes that agree.

    Raises:
        InputError: ``PATH: not a pool shard (...)`` naming what is wrong: unreadable, another
            kind of file, cut short, holding objects other than tensors and plain values, or
            lacking a tensor, or one of another shape.
    """
    try:
        with path.open("rb") as f:
            head = f.read(4)
    except OSError as err:
        raise _not_a_shard(path, f"cannot read it: {err.strerror or err}") from None
    if head != b"PK\x03\x04":  # what torch.save writes (render_pool's shards): a zip archive
        raise _not_a_shard(path, "not a zip archive, as torch.save writes them")
    if not zipfile.is_zipfile(path):
        raise _not_a_shard(path, "cut short: its zip archive has no end record; was it copied only in part?")
    try:
        shard = torch.load(path, weights_only=True, mmap=True)
    except pickle.UnpicklingError:
        raise _not_a_shard(path, "it holds objects other than tensors and plain values, or a damaged record of them") from None
    except Exception as err:  # noqa: BLE001 - any fault of the archive's content means a bad file
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise _not_a_shard(path, f"cannot load it: {first}") from None
    if not isinstance(shard, dict):
        raise _not_a_shard(path, f"it holds a {type(shard).__name__}, not a dict of clips")
    lacks = [key for key in SHARD_SHAPES if key not in shard]
    if len(lacks) == len(SHARD_SHAPES):
        held = ", ".join(repr(k) for k in list(shard)[:5]) + (", ..." if len(shard) > 5 else "")
        raise _not_a_shard(path, f"its keys are {held}; a shard's are {', '.join(SHARD_SHAPES)}" if held else
                           f"an empty dict; a shard's keys are {', '.join(SHARD_SHAPES)}")
    if lacks:
        raise _not_a_shard(path, f"it has no {', '.join(lacks)}; a shard holds {', '.join(SHARD_SHAPES)}")
    for key in SHARD_SHAPES:
        if not isinstance(shard[key], Tensor) or shard[key].dtype == torch.bool or shard[key].is_complex():
            what = shard[key].dtype if isinstance(shard[key], Tensor) else type(shard[key]).__name__
            raise _not_a_shard(path, f"its {key} is {what}, not a tensor of real numbers")
    left = shard["left"]
    if left.ndim != 5 or left.shape[2] != 3 or 0 in left.shape:
        raise _not_a_shard(path, f"its left is {list(left.shape)}, not {SHARD_SHAPES['left']}")
    n, t, _, h, w = left.shape
    dims = {"N": n, "T": t, "H": h, "W": w}
    for key, pattern in SHARD_SHAPES.items():
        want = [dims[d] if d in dims else int(d) for d in re.findall(r"\w+", pattern)]
        if list(shard[key].shape) != want:
            raise _not_a_shard(path, f"its {key} is {list(shard[key].shape)}; with its left {list(left.shape)} "
                                     f"it must be {want} ({pattern})")
    return shard


class PoolSource(ClipSource):
    """Random clips of ``frames`` consecutive frames from a rendered pool, augmented when drawn.

    Args:
        root: the pool folder. frames: ``T`` (at most the pool's frame count; a random
            window is taken). crop: ``(H, W)`` training size: clips rendered at exactly
            this size get photometric augmentation only (their principal point is
            already jittered); larger clips also get the random rescale and crop; a pool
            with smaller clips is refused (:func:`~tcstereo_cli.train.data.check_crop_fits`).
        augment: augmentation settings.

    Raises:
        InputError: no shards; a file that is no shard (:func:`load_shard`, naming it); clips
            shorter than ``frames``. When drawn: a shard written over in place since it was loaded.
    """

    def __init__(
        self, root: Path, frames: int, crop: tuple[int, int], augment: AugmentConfig | None = None
    ) -> None:
        files = sorted(Path(root).glob("pool-*.pt"))
        if not files:
            raise InputError(f"{root}: no pool shards (pool-XXXX.pt); render them with python -m tcstereo_cli.train.pool")
        self.name = f"pool:{root}"
        self.frames = frames
        self.files = files
        self.shards = [load_shard(f) for f in files]
        self._stats = [(st.st_ino, st.st_size, st.st_mtime_ns) for st in (f.stat() for f in files)]
        sizes = {(int(shard["left"].shape[-2]), int(shard["left"].shape[-1])) for shard in self.shards}
        self.frame_sizes = tuple(sorted(sizes))
        for size in self.frame_sizes:
            check_crop_fits(root, size, crop, self.frame_sizes)  # the hint fits every shard
        spatial = sizes != {tuple(crop)}
        self.augment = replace(augment or AugmentConfig(), spatial=spatial, crop=tuple(crop) if spatial else None)
        for file, shard in zip(files, self.shards):
            if frames > (pool_frames := int(shard["left"].shape[1])):
                raise InputError(f"{file}: pool clips have {pool_frames} frames, {frames} requested (--frames)")
        self.index = [(s, i) for s, shard in enumerate(self.shards) for i in range(shard["left"].shape[0])]

    def __len__(self) -> int:
        return len(self.index)

    def _check_unchanged(self, s: int) -> None:
        """Refuse to read shard ``s`` when its file was written over in place since it was loaded:
        its data is memory-mapped, and reading a mapped file cut short kills the process (SIGBUS).
        A shard replaced by another file (as :func:`render_pool` writes, by renaming) or removed
        is still read as it was loaded: the mapping keeps the file it was made of."""
        path, (ino, size, mtime) = self.files[s], self._stats[s]
        try:
            st = path.stat()
        except OSError:
            return
        if st.st_ino == ino and (st.st_size, st.st_mtime_ns) != (size, mtime):
            raise InputError(f"{path}: the pool shard was written over since training started "
                             f"({plural(size, 'byte')}, now {plural(st.st_size, 'byte')}); its clips cannot be read")

    def sample(self, n: int, rng: np.random.Generator) -> Batch:
        picks = rng.integers(0, len(self.index), size=n)
        clips = []
        for p in picks:
            s, i = self.index[int(p)]
            shard = self.shards[s]
            t0 = int(rng.integers(0, shard["left"].shape[1] - self.frames + 1))
            window = slice(t0, t0 + self.frames)
            self._check_unchanged(s)
            clips.append({
                "left": shard["left"][i, window],
                "right": shard["right"][i, window],
                "disp": shard["disp"][i, window],
                "valid": ground_truth_valid(shard["disp"][i, window]),
                "T_world_cam": shard["T_world_cam"][i, window],
                "K": shard["K"][i],
                "baseline": shard["baseline"][i],
            })
        batch = {k: torch.stack([c[k] for c in clips]) for k in clips[0]}
        return _augment_batch(_normalise_batch(batch), rng, self.augment)


#: the frame sizes the generator renders, per axis (those of ``tcstereo synth --size``)
SIZE_RANGE = (8, 8192)


def _size_arg(text: str) -> tuple[int, int]:
    """``--size``: ``HxW`` (height x width, as ``tcstereo train --crop``) as ``(H, W)``."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if m is None:
        raise argparse.ArgumentTypeError(f"expected HxW (height x width), e.g. 256x320, got {text!r}")
    h, w = int(m.group(1)), int(m.group(2))
    low, high = SIZE_RANGE
    if not (low <= h <= high and low <= w <= high):
        raise argparse.ArgumentTypeError(f"height and width must be in {low}..{high}, got {h}x{w} (HxW)")
    return h, w


def _whole_arg(minimum: int) -> Callable[[str], int]:
    """The argparse type of a whole number of at least ``minimum``: 1 for a count (``--shards``,
    ``--clips``, ``--frames``), 0 for ``--seed`` (a negative one would reach the validation seeds)."""
    def whole(text: str) -> int:
        try:
            n = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if n < minimum:
            raise argparse.ArgumentTypeError(f"must be at least {minimum}, got {n}")
        return n

    return whole


def _parser() -> argparse.ArgumentParser:
    """The options of ``python -m tcstereo_cli.train.pool``; a bad value is one line of its usage
    error (exit status 2)."""
    parser = argparse.ArgumentParser(
        prog="python -m tcstereo_cli.train.pool",
        description="Render a pool of synthetic training clips (pool-XXXX.pt shards; shards already there are "
                    "kept), for tcstereo train --data pool:OUT.",
    )
    parser.add_argument("out", type=Path, help="the pool folder (made if missing)")
    parser.add_argument("--shards", type=_whole_arg(1), default=150, metavar="N",
                        help="number of shards (default: %(default)s)")
    parser.add_argument("--clips", type=_whole_arg(1), default=4, metavar="N",
                        help="clips per shard (default: %(default)s)")
    parser.add_argument("--frames", type=_whole_arg(1), default=3, metavar="T",
                        help="frames per clip (default: %(default)s)")
    parser.add_argument("--size", type=_size_arg, default=(256, 320), metavar="HxW",
                        help="frame size, height x width as tcstereo train --crop takes it (tcstereo synth --size "
                             f"is width x height), each in {SIZE_RANGE[0]}..{SIZE_RANGE[1]} (default: 256x320)")
    parser.add_argument("--seed", type=_whole_arg(0), default=0,
                        help="pool seed: shard k is rendered from generator seed 2**31 + seed * 100000 + k "
                             "(default: %(default)s)")
    return parser


def _main(argv: list[str] | None = None) -> int:
    """The pool renderer's command line; its exit status (1: a fault said in one line, 130:
    interrupted, the shards written so far kept)."""
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        render_pool(args.out, args.shards, args.clips, args.frames, args.size, args.seed)
    except TcstereoError as err:
        print(f"{parser.prog}: error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"{parser.prog}: interrupted; the shards written are kept, and the same command renders the rest",
              file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    raise SystemExit(_main())
