"""A rectified stereo pair with exact ground truth, and scene flow to another time.

The right camera sits ``baseline_m`` along the left camera's ``+x`` axis with the
same orientation and intrinsics, so a surface point at left pixel ``(x, y)`` and
depth ``z`` appears in the right view at ``(x - fx * baseline / z, y)``.

Ground truth of the left view (all from the centre ray of each pixel):

* ``depth``: camera ``z`` of the hit (metres); ``disp = fx * baseline / depth``.
* ``oov``: the hit point projects outside the right image.
* ``occ``: the hit point projects inside the right image but is hidden there:
  a ray cast from the right camera towards it meets another surface first
  (see :func:`tcstereo_cli.synth.renderer.visibility`). ``occ`` and ``oov`` are disjoint.
* ``dynamic``: the pixel sees an independently moving object.
* flow (:func:`scene_flow`): the hit point moved with its object (or the static
  room) to the other time, projected into the other camera; valid where it is
  in front, inside the image and visible there.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from tcstereo_cli.synth.renderer import Hits, render_view, visibility
from tcstereo_cli.synth.scene import SceneBatch
from tcstereo_cli.synth.textures import TextureBank

__all__ = ["StereoFrame", "match_outside_right", "render_stereo", "right_camera", "scene_flow"]


@dataclass
class StereoFrame:
    """One rendered stereo frame per batch element (``B`` elements, ``H x W`` pixels).

    Attributes:
        left, right: ``[B, 3, H, W]`` float32 RGB in ``[0, 255]`` (before sensor effects).
        depth: ``[B, H, W]`` float32 left depth, metres. disp: ``[B, H, W]`` float32 left disparity, pixels.
        right_disp: ``[B, H, W]`` float32 disparity of the right view (its own pixels), pixels.
        occ, oov, dynamic: ``[B, H, W]`` bool masks (see the module docstring).
        obj: ``[B, H, W]`` long surface owner (0 room, ``j + 1`` object ``j``); right_obj likewise.
        hits: the left centre-ray :class:`~tcstereo_cli.synth.renderer.Hits` (flattened, row-major).
    """

    left: torch.Tensor
    right: torch.Tensor
    depth: torch.Tensor
    disp: torch.Tensor
    right_disp: torch.Tensor
    occ: torch.Tensor
    oov: torch.Tensor
    dynamic: torch.Tensor
    obj: torch.Tensor
    right_obj: torch.Tensor
    hits: Hits


def right_camera(T_world_left: torch.Tensor, baseline_m: torch.Tensor) -> torch.Tensor:
    """``[B, 4, 4]`` float64 ``T_world_right = T_world_left @ translate(baseline, 0, 0)``."""
    off = torch.eye(4, dtype=torch.float64, device=T_world_left.device).repeat(T_world_left.shape[0], 1, 1)
    off[:, 0, 3] = baseline_m.to(torch.float64)
    return T_world_left @ off


def match_outside_right(disp: torch.Tensor) -> torch.Tensor:
    """Where the left pixel's match ``x - d`` falls outside the right image (same rows: the rig
    is rectified), i.e. the ``oov`` mask.

    Args:
        disp: ``[..., W]`` left disparity, pixels.
    Returns:
        bool tensor of the same shape.
    """
    width = disp.shape[-1]
    xs = torch.arange(width, device=disp.device, dtype=disp.dtype)
    return (xs - disp < -0.5) | (xs - disp >= width - 0.5)


def render_stereo(
    scene: SceneBatch,
    T_world_left: torch.Tensor,
    K: torch.Tensor,
    baseline_m: torch.Tensor,
    time_s: torch.Tensor,
    height: int,
    width: int,
    bank: TextureBank,
    antialias: bool = True,
    occlusion: bool = True,
) -> StereoFrame:
    """Render both views and the left ground truth.

    Args:
        scene: ``B`` scenes.
        T_world_left: ``[B, 4, 4]`` float64 left camera-to-world.
        K: ``[B, 3, 3]`` float64 intrinsics (shared by both views).
        baseline_m: ``[B]`` metres.
        time_s: ``[B]`` seconds.
        height, width: image size.
        bank: textures.
        antialias: edge-adaptive supersampling of the colour.
        occlusion: compute ``occ`` by ray casting (otherwise all False; ``oov`` is always exact).
    Returns:
        the :class:`StereoFrame`.
    """
    B = scene.kind.shape[0]
    if baseline_m.shape != (B,):
        raise ValueError(f"render_stereo: baseline_m must be [{B}], got {list(baseline_m.shape)}")
    T_right = right_camera(T_world_left, baseline_m)
    left, hits = render_view(scene, T_world_left, K, time_s, height, width, bank, antialias)
    right, hits_r = render_view(scene, T_right, K, time_s, height, width, bank, antialias)
    fb = (K[:, 0, 0] * baseline_m.double()).float()
    depth = hits.depth.view(B, height, width)
    disp = fb[:, None, None] / depth
    right_disp = fb[:, None, None] / hits_r.depth.view(B, height, width)
    oov = match_outside_right(disp)
    if occlusion:
        _, in_view, visible = visibility(scene, T_right, K, time_s, height, width, hits.bidx, hits.world)
        occ = (in_view & ~visible).view(B, height, width) & ~oov
    else:
        occ = torch.zeros_like(oov)
    obj = hits.obj.view(B, height, width)
    moving = (scene.amp.abs().sum(-1) > 0) | (scene.spin_rate != 0)  # [B, N]
    b_ix = torch.arange(B, device=obj.device).view(B, 1, 1).expand_as(obj)
    dynamic = (obj > 0) & moving[b_ix, (obj - 1).clamp(min=0)]
    return StereoFrame(
        left=left, right=right, depth=depth, disp=disp, right_disp=right_disp, occ=occ, oov=oov,
        dynamic=dynamic, obj=obj, right_obj=hits_r.obj.view(B, height, width), hits=hits,
    )


def scene_flow(
    scene: SceneBatch,
    hits: Hits,
    time_s: torch.Tensor,
    time_next: torch.Tensor,
    T_world_next: torch.Tensor,
    K: torch.Tensor,
    height: int,
    width: int,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Optical flow of the left centre rays ``hits`` (at ``time_s``) into a camera at ``time_next``.

    Each hit point moves rigidly with its object, ``T_world_obj(next) @ T_world_obj(now)^-1``
    (the room does not move), and is projected into ``T_world_next``.

    Args:
        hits: centre rays of ``B`` full images (row-major, as returned by ``render_view``).
        time_s, time_next: ``[B]`` seconds.
        T_world_next: ``[B, 4, 4]`` float64 camera of the target frame.
        K: ``[B, 3, 3]`` float64.
    Returns:
        ``(flow [B, H, W, 2] float32 (dx, dy) pixels, valid [B, H, W] bool)``; flow is 0 where not valid.
    """
    B = scene.kind.shape[0]
    T_now = scene.object_poses(time_s)
    T_next = scene.object_poses(time_next)
    motion = T_next @ torch.linalg.inv(T_now)  # [B, N, 4, 4]
    j = (hits.obj - 1).clamp(min=0)
    Mo = motion[hits.bidx, j]
    moved = (Mo[:, :3, :3] * hits.world[:, None, :]).sum(2) + Mo[:, :3, 3]
    moved = torch.where((hits.obj > 0)[:, None], moved, hits.world)
    pix_next, _, visible = visibility(scene, T_world_next, K, time_next, height, width, hits.bidx, moved)
    flow = (pix_next - hits.pix.double()).float()
    flow = torch.where(visible[:, None], flow, torch.zeros_like(flow))
    return flow.view(B, height, width, 2), visible.view(B, height, width)
