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
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from tcstereo_cli.errors import InputError
from tcstereo_cli.synth.clips import ground_truth_valid
from tcstereo_cli.train.augment import AugmentConfig
from tcstereo_cli.train.data import (
    TRAIN_SEED_MIN, Batch, ClipSource, _augment_batch, _normalise_batch, check_crop_fits,
)

__all__ = ["PoolSource", "render_pool"]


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
    """
    from tcstereo_cli.io.atomic import atomic_dump
    from tcstereo_cli.synth.clips import make_clip_batch

    out_dir.mkdir(parents=True, exist_ok=True)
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


class PoolSource(ClipSource):
    """Random clips of ``frames`` consecutive frames from a rendered pool, augmented when drawn.

    Args:
        root: the pool folder. frames: ``T`` (at most the pool's frame count; a random
            window is taken). crop: ``(H, W)`` training size: clips rendered at exactly
            this size get photometric augmentation only (their principal point is
            already jittered); larger clips also get the random rescale and crop; a pool
            with smaller clips is refused (:func:`~tcstereo_cli.train.data.check_crop_fits`).
        augment: augmentation settings.
    """

    def __init__(
        self, root: Path, frames: int, crop: tuple[int, int], augment: AugmentConfig | None = None
    ) -> None:
        files = sorted(Path(root).glob("pool-*.pt"))
        if not files:
            raise InputError(f"{root}: no pool shards (pool-XXXX.pt); render them with python -m tcstereo_cli.train.pool")
        self.name = f"pool:{root}"
        self.frames = frames
        self.shards = [torch.load(f, weights_only=True, mmap=True) for f in files]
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

    def sample(self, n: int, rng: np.random.Generator) -> Batch:
        picks = rng.integers(0, len(self.index), size=n)
        clips = []
        for p in picks:
            s, i = self.index[int(p)]
            shard = self.shards[s]
            t0 = int(rng.integers(0, shard["left"].shape[1] - self.frames + 1))
            window = slice(t0, t0 + self.frames)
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


def _main() -> None:
    parser = argparse.ArgumentParser(description="Render a pool of synthetic training clips.")
    parser.add_argument("out", type=Path)
    parser.add_argument("--shards", type=int, default=150)
    parser.add_argument("--clips", type=int, default=4)
    parser.add_argument("--frames", type=int, default=3)
    parser.add_argument("--size", default="256x320", help="HxW")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    h, w = (int(v) for v in args.size.lower().split("x"))
    render_pool(args.out, args.shards, args.clips, args.frames, (h, w), args.seed)


if __name__ == "__main__":
    _main()
