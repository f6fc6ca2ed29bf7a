"""Batched training clips rendered straight into tensors (no files).

Each clip of a batch is its own random scene, path, rig and sensor effects; its
``T`` frames are consecutive frames of that path. Clips are rendered at the
requested size directly (a random crop of a larger virtual image is the same
as a random principal point, so the principal point is jittered). The whole
batch (``B * T`` stereo pairs) is one renderer call per view.

Example:
    >>> batch = make_clip_batch(batch=4, frames=2, size=(256, 320), seed=0)  # doctest: +SKIP
    >>> batch["left"].shape  # doctest: +SKIP
    torch.Size([4, 2, 3, 256, 320])
"""

from __future__ import annotations

import numpy as np
import torch

from tcstereo_cli.synth.effects import apply_effects, sample_effects
from tcstereo_cli.synth.presets import get_preset
from tcstereo_cli.synth.scene import SceneBatch, sample_scene
from tcstereo_cli.synth.sequence import focal_from_fov
from tcstereo_cli.synth.stereo import render_stereo
from tcstereo_cli.synth.textures import texture_bank
from tcstereo_cli.synth.trajectory import sample_trajectory

__all__ = ["ground_truth_valid", "make_clip_batch"]


def ground_truth_valid(disp: torch.Tensor) -> torch.Tensor:
    """Where a clip is supervised: ``disp`` (any shape) finite and positive, also where the
    match lies outside the right image, as in the reference's training data and in
    ``tcstereo eval``."""
    return torch.isfinite(disp) & (disp > 0)


def make_clip_batch(
    batch: int,
    frames: int,
    size: tuple[int, int],
    seed: int,
    preset: str = "hard",
    device: str | torch.device = "cpu",
    antialias: bool = True,
    occlusion: bool = True,
    baseline_range: tuple[float, float] = (0.08, 0.3),
    hfov_range: tuple[float, float] = (50.0, 90.0),
) -> dict[str, torch.Tensor]:
    """Render ``batch`` random clips of ``frames`` consecutive stereo frames.

    Args:
        batch: ``B`` clips. frames: ``T`` frames per clip.
        size: ``(H, W)`` pixels.
        seed: the batch is a pure function of ``seed`` (and the other arguments).
        preset: ``easy`` or ``hard`` (motion, dynamic objects, sensor effects).
        device: torch device.
        antialias: edge-adaptive supersampling of the colour.
        occlusion: ray-cast occlusion masks (off: ``occ`` all False, a little faster).
        baseline_range: uniform range of the baseline, metres.
        hfov_range: uniform range of the horizontal field of view, degrees.
    Returns:
        dict of tensors on ``device``:
        ``left``, ``right``: ``[B, T, 3, H, W]`` float32 in ``[0, 255]`` (sensor effects applied);
        ``disp``: ``[B, T, 1, H, W]`` float32 pixels; ``valid``: ``[B, T, 1, H, W]`` bool
        (finite positive disparity; pixels whose match falls outside the right image
        count too, as in the reference's training data and in ``tcstereo eval``);
        ``occ``, ``dynamic``: ``[B, T, 1, H, W]`` bool;
        ``T_world_cam``: ``[B, T, 4, 4]`` float64 left-camera poses; ``K``: ``[B, 3, 3]`` float32;
        ``baseline``: ``[B]`` float32 metres.
    """
    if batch < 1 or frames < 1:
        raise ValueError(f"make_clip_batch: batch and frames must be >= 1, got {batch}, {frames}")
    if len(size) != 2 or min(size) < 8:
        raise ValueError(f"make_clip_batch: size must be (H, W) with both >= 8, got {size}")
    h, w = int(size[0]), int(size[1])
    dev = torch.device(device)
    pre = get_preset(preset)
    bank = texture_bank(dev)
    specs, poses, Ks, bases, times, effects = [], [], [], [], [], []
    for i in range(batch):
        rng = np.random.default_rng(np.random.SeedSequence([seed, i, 0xC11B]))
        hfov = rng.uniform(*hfov_range)
        baseline = rng.uniform(*baseline_range)
        fps = rng.uniform(6.0, 15.0)
        T = sample_trajectory(rng, frames, fps, pre.motion)
        specs.append(sample_scene(rng, T, baseline, hfov, pre, bank))
        fx = focal_from_fov(w, hfov)
        cx = (w - 1) / 2.0 + rng.uniform(-0.15, 0.15) * w
        cy = (h - 1) / 2.0 + rng.uniform(-0.15, 0.15) * h
        Ks.append(np.array([[fx, 0.0, cx], [0.0, fx, cy], [0.0, 0.0, 1.0]]))
        poses.append(T)
        bases.append(baseline)
        times.append(np.arange(frames) / fps)
        effects.append(sample_effects(rng, pre.effects))
    rep = [s for s in specs for _ in range(frames)]
    scene = SceneBatch.stack(rep, dev)
    T_all = torch.as_tensor(np.concatenate(poses, 0), device=dev)
    K_all = torch.as_tensor(np.repeat(np.stack(Ks), frames, 0), device=dev)
    base_all = torch.as_tensor(np.repeat(np.array(bases), frames), device=dev)
    t_all = torch.as_tensor(np.concatenate(times), device=dev)
    fr = render_stereo(scene, T_all, K_all, base_all, t_all, h, w, bank, antialias=antialias, occlusion=occlusion)
    left, right = fr.left, fr.right
    if pre.effects > 0:
        gen = torch.Generator().manual_seed(int(np.random.SeedSequence([seed, 0xEFF]).generate_state(1)[0]))
        outs_l, outs_r = [], []
        for i in range(batch):
            sl = slice(i * frames, (i + 1) * frames)
            outs_l.append(apply_effects(left[sl], effects[i][0], gen))
            outs_r.append(apply_effects(right[sl], effects[i][1], gen))
        left, right = torch.cat(outs_l), torch.cat(outs_r)

    def clip(x: torch.Tensor) -> torch.Tensor:
        return x.reshape((batch, frames) + tuple(x.shape[1:]))

    disp = fr.disp.unsqueeze(1)
    valid = ground_truth_valid(disp)
    return {
        "left": clip(left),
        "right": clip(right),
        "disp": clip(disp),
        "valid": clip(valid),
        "occ": clip(fr.occ.unsqueeze(1)),
        "dynamic": clip(fr.dynamic.unsqueeze(1)),
        "T_world_cam": clip(T_all),
        "K": torch.as_tensor(np.stack(Ks), dtype=torch.float32, device=dev),
        "baseline": torch.as_tensor(np.array(bases), dtype=torch.float32, device=dev),
    }
