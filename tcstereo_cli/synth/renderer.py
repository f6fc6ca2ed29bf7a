"""Batched ray caster for :mod:`tcstereo_cli.synth.scene` scenes, pure torch (CPU or CUDA).

Rays. A ray is a pixel position ``(x, y)`` of one camera of the batch (pixel
centres at integers, see :mod:`tcstereo_cli.geometry.camera`). Its direction in
the camera frame is ``K^-1 [x, y, 1]``, whose ``z`` is 1, so the ray parameter
``s`` *is the camera depth* of the hit. Rays whose position lies outside
``[-0.5, W - 0.5) x [-0.5, H - 0.5)`` are not cast (``obj = -1``, depth ``inf``).

Casting, without Python loops over pixels or objects:

1. every object's local bounding box is projected to a conservative pixel
   rectangle (the whole image when it straddles the camera plane);
2. rays are bucketed by their nearest pixel cell; every (object, cell inside its
   rectangle, ray in that cell) triple becomes a candidate;
3. each candidate gets an exact analytic intersection in the object's frame
   (sphere, slab box, quad, capped cylinder); the nearest per ray wins with a
   ``scatter_reduce`` (``amin`` on depth, then ``amax`` on the surface code, so
   ties resolve the same way on every device);
4. the room (an axis-aligned box around the camera) is intersected densely;
   an object hit counts only if nearer than the room.

Surface code. ``obj = 0`` is the room, ``obj = j + 1`` is object ``j``; ``face``
is a per-primitive face index (box/room: ``2 * axis + side``; cylinder: 0 side,
1 cap ``+z``, 2 cap ``-z``; sphere/quad: 0).

Shading. Lambertian: ``albedo * (ambient + diffuse * max(0, n . l))``, albedo =
texture * tint, the normal turned to face the camera (quads are two-sided). It
does not depend on the viewpoint, so a surface point has the same colour in
both views (up to the texture filter, whose mip level follows the footprint).

Anti-aliasing. Ground truth comes from the centre ray of each pixel. Colour is
the centre sample everywhere except at pixels whose 3x3 neighbourhood holds
more than one surface code, where it is the mean of the centre and four
rotated-grid sub-samples (edge-adaptive supersampling).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from tcstereo_cli.synth.scene import BOX, CYLINDER, QUAD, SPHERE, SceneBatch
from tcstereo_cli.synth.textures import TILE, TextureBank

__all__ = ["Hits", "cast_rays", "pixel_grid", "render_view", "shade", "visibility"]

NEAR = 1e-3  # metres: hits nearer than this are ignored
_SUBSAMPLES = ((-0.375, -0.125), (0.125, -0.375), (0.375, 0.125), (-0.125, 0.375))
_VIS_REL_TOL = 2e-4  # visibility: a surface must be this much (relative) nearer than the point to hide it
_VIS_ABS_TOL = 1e-4  # metres


@dataclass
class Hits:
    """Nearest hits of ``R`` rays (flattened over the batch).

    Attributes:
        bidx: ``[R]`` long, batch element of each ray.
        pix: ``[R, 2]`` float32 pixel positions ``(x, y)``.
        depth: ``[R]`` float32 camera depth, metres (``inf`` where not cast).
        obj: ``[R]`` long surface owner: 0 room, ``j + 1`` object ``j``, -1 not cast.
        face: ``[R]`` long face index (see the module docstring).
        world: ``[R, 3]`` float64 world hit points (NaN where not cast).
    """

    bidx: torch.Tensor
    pix: torch.Tensor
    depth: torch.Tensor
    obj: torch.Tensor
    face: torch.Tensor
    world: torch.Tensor

    @property
    def code(self) -> torch.Tensor:
        """``[R]`` long surface code ``obj * 8 + face`` (-8 where not cast)."""
        return self.obj * 8 + self.face


def pixel_grid(batch: int, height: int, width: int, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """All pixel centres of ``batch`` images: ``(bidx [B*H*W] long, pix [B*H*W, 2] float32)``, row-major."""
    ys, xs = torch.meshgrid(
        torch.arange(height, device=device, dtype=torch.float32),
        torch.arange(width, device=device, dtype=torch.float32),
        indexing="ij",
    )
    pix = torch.stack([xs.reshape(-1), ys.reshape(-1)], 1).repeat(batch, 1)
    bidx = torch.arange(batch, device=device).repeat_interleave(height * width)
    return bidx, pix


def _check_cams(scene: SceneBatch, T_world_cam: torch.Tensor, K: torch.Tensor, time_s: torch.Tensor) -> None:
    b = scene.kind.shape[0]
    if T_world_cam.shape != (b, 4, 4) or K.shape != (b, 3, 3) or time_s.shape != (b,):
        raise ValueError(
            f"renderer: need T_world_cam [{b},4,4], K [{b},3,3], time_s [{b}]; got "
            f"{list(T_world_cam.shape)}, {list(K.shape)}, {list(time_s.shape)}"
        )


def _local_extent(scene: SceneBatch) -> torch.Tensor:
    """``[B, N, 3]`` half extents of each object's local bounding box."""
    ext = scene.size.clone()
    sph = scene.kind == SPHERE
    ext[sph] = scene.size[sph][:, :1].expand(-1, 3)
    ext[scene.kind == QUAD, 2] = 0.0
    cyl = scene.kind == CYLINDER
    ext[cyl, 1] = scene.size[cyl][:, 0]
    return ext


def _pixel_rects(
    scene: SceneBatch, T_cam_obj: torch.Tensor, K: torch.Tensor, height: int, width: int
) -> torch.Tensor:
    """``[B, N, 4]`` long conservative pixel rectangles ``(x0, y0, x1, y1)`` (inclusive); empty: ``x0 > x1``."""
    ext = _local_extent(scene)
    signs = torch.tensor(
        [[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=torch.float64, device=ext.device
    )
    corners = ext[:, :, None, :] * signs  # [B, N, 8, 3]
    cam = corners @ T_cam_obj[:, :, :3, :3].transpose(-1, -2) + T_cam_obj[:, :, None, :3, 3]
    z = cam[..., 2]
    all_front = (z > NEAR).all(-1)
    any_front = (z > NEAR).any(-1)
    zc = z.clamp(min=NEAR)
    fx, fy = K[:, 0, 0, None, None], K[:, 1, 1, None, None]
    cx, cy = K[:, 0, 2, None, None], K[:, 1, 2, None, None]
    px = fx * cam[..., 0] / zc + cx
    py = fy * cam[..., 1] / zc + cy
    big = 1e7
    x0 = torch.where(all_front, px.min(-1).values.clamp(-big, big), torch.full_like(z[..., 0], -big))
    x1 = torch.where(all_front, px.max(-1).values.clamp(-big, big), torch.full_like(z[..., 0], big))
    y0 = torch.where(all_front, py.min(-1).values.clamp(-big, big), torch.full_like(z[..., 0], -big))
    y1 = torch.where(all_front, py.max(-1).values.clamp(-big, big), torch.full_like(z[..., 0], big))
    rect = torch.stack(
        [x0.floor().clamp(0, width - 1), y0.floor().clamp(0, height - 1), x1.ceil().clamp(-1, width - 1), y1.ceil().clamp(-1, height - 1)],
        -1,
    ).long()
    off = ~any_front | (scene.kind == 0) | (x1 < -0.5) | (y1 < -0.5) | (x0 > width - 0.5) | (y0 > height - 0.5)
    rect[off] = torch.tensor([1, 1, 0, 0], device=rect.device)
    return rect


def _segment_arange(counts: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """For ``counts [G]``: ``(group [sum], rank within group [sum])``."""
    total = int(counts.sum())
    group = torch.repeat_interleave(torch.arange(counts.numel(), device=counts.device), counts, output_size=total)
    starts = torch.cumsum(counts, 0) - counts
    rank = torch.arange(total, device=counts.device) - starts[group]
    return group, rank


def _hit_sphere(o: torch.Tensor, d: torch.Tensor, c: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    a = (d * d).sum(1)
    b = (o * d).sum(1)
    disc = b * b - a * c
    den = -b + torch.sqrt(disc.clamp(min=0))
    t = c / den  # the near root in a cancellation-free form
    ok = (disc >= 0) & (den > 0) & (c > 0) & (t > NEAR)
    return torch.where(ok, t, torch.full_like(t, math.inf)), torch.zeros_like(t, dtype=torch.long)


def _hit_box(o: torch.Tensor, d: torch.Tensor, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    d = torch.where(d.abs() < 1e-12, torch.full_like(d, 1e-12), d)
    inv = 1.0 / d
    tc = -o * inv
    hw = h * inv.abs()
    tn = tc - hw
    tnear, axis = tn.max(1)
    tfar = (tc + hw).min(1).values
    ok = (tnear <= tfar) & (tnear > NEAR)
    side = (d.gather(1, axis[:, None])[:, 0] < 0).long()
    return torch.where(ok, tnear, torch.full_like(tnear, math.inf)), axis * 2 + side


def _hit_quad(o: torch.Tensor, d: torch.Tensor, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    dz = torch.where(d[:, 2].abs() < 1e-12, torch.full_like(d[:, 2], 1e-12), d[:, 2])
    t = -o[:, 2] / dz
    x = o[:, 0] + t * d[:, 0]
    y = o[:, 1] + t * d[:, 1]
    ok = (t > NEAR) & (x.abs() <= h[:, 0]) & (y.abs() <= h[:, 1])
    return torch.where(ok, t, torch.full_like(t, math.inf)), torch.zeros_like(t, dtype=torch.long)


def _hit_cylinder(o: torch.Tensor, d: torch.Tensor, h: torch.Tensor, c: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    inf = torch.full_like(o[:, 0], math.inf)
    a = d[:, 0] ** 2 + d[:, 1] ** 2
    b = o[:, 0] * d[:, 0] + o[:, 1] * d[:, 1]
    disc = b * b - a * c
    den = -b + torch.sqrt(disc.clamp(min=0))
    ts = c / den
    zs = o[:, 2] + ts * d[:, 2]
    side_ok = (disc >= 0) & (den > 0) & (c > 0) & (ts > NEAR) & (zs.abs() <= h[:, 2])
    ts = torch.where(side_ok, ts, inf)
    dz = torch.where(d[:, 2].abs() < 1e-12, torch.full_like(d[:, 2], 1e-12), d[:, 2])
    zc = torch.where(dz > 0, -h[:, 2], h[:, 2])  # the cap facing the ray
    tc = (zc - o[:, 2]) / dz
    xc = o[:, 0] + tc * d[:, 0]
    yc = o[:, 1] + tc * d[:, 1]
    cap_ok = (tc > NEAR) & (xc * xc + yc * yc <= h[:, 0] ** 2)
    tc = torch.where(cap_ok, tc, inf)
    face = torch.where(ts <= tc, torch.zeros_like(dz, dtype=torch.long), torch.where(dz > 0, 2, 1))
    return torch.minimum(ts, tc), face


def _object_frames(scene: SceneBatch, T_world_cam: torch.Tensor, K: torch.Tensor, time_s: torch.Tensor) -> dict:
    T_world_obj = scene.object_poses(time_s)  # [B, N, 4, 4] float64
    T_obj_world = torch.linalg.inv(T_world_obj)
    T_obj_cam = T_obj_world @ T_world_cam[:, None]
    Kinv = torch.linalg.inv(K)
    M = T_obj_cam[..., :3, :3] @ Kinv[:, None]  # local ray direction = M @ [x, y, 1]
    o = T_obj_cam[..., :3, 3]
    r2 = scene.size[..., 0] ** 2
    c_sph = (o * o).sum(-1) - r2
    c_cyl = o[..., 0] ** 2 + o[..., 1] ** 2 - r2
    return dict(T_world_obj=T_world_obj, T_cam_obj=torch.linalg.inv(T_obj_cam), M=M.float(), o=o.float(),
                c_sph=c_sph.float(), c_cyl=c_cyl.float(), Kinv=Kinv)


def cast_rays(
    scene: SceneBatch,
    T_world_cam: torch.Tensor,
    K: torch.Tensor,
    time_s: torch.Tensor,
    height: int,
    width: int,
    bidx: torch.Tensor,
    pix: torch.Tensor,
) -> Hits:
    """Nearest surface along each ray.

    Args:
        scene: ``B`` scenes.
        T_world_cam: ``[B, 4, 4]`` float64 camera-to-world of the camera of each batch element.
        K: ``[B, 3, 3]`` float64 intrinsics.
        time_s: ``[B]`` seconds (object poses are evaluated at this time).
        height, width: image size that bounds the rays.
        bidx: ``[R]`` long batch element of each ray.
        pix: ``[R, 2]`` float32 pixel positions.
    Returns:
        the :class:`Hits`.
    """
    _check_cams(scene, T_world_cam, K, time_s)
    if bidx.dim() != 1 or pix.shape != (bidx.shape[0], 2):
        raise ValueError(f"cast_rays: need bidx [R] and pix [R, 2], got {list(bidx.shape)}, {list(pix.shape)}")
    dev = pix.device
    B, N = scene.kind.shape
    R = bidx.shape[0]
    fr = _object_frames(scene, T_world_cam, K, time_s)
    pix = pix.float()
    inside = (pix[:, 0] >= -0.5) & (pix[:, 0] < width - 0.5) & (pix[:, 1] >= -0.5) & (pix[:, 1] < height - 0.5)
    cell_x = torch.floor(pix[:, 0] + 0.5).long().clamp(0, width - 1)
    cell_y = torch.floor(pix[:, 1] + 0.5).long().clamp(0, height - 1)
    ncell = B * height * width
    cell = torch.where(inside, bidx * (height * width) + cell_y * width + cell_x, torch.full_like(bidx, ncell))
    order = torch.argsort(cell, stable=True)
    cell_count = torch.bincount(cell, minlength=ncell + 1)[:ncell]
    cell_start = torch.cumsum(cell_count, 0) - cell_count

    # (object, cell) pairs inside each object's rectangle, then (object, ray) candidates
    rect = _pixel_rects(scene, fr["T_cam_obj"], K, height, width).view(B * N, 4)
    rw = (rect[:, 2] - rect[:, 0] + 1).clamp(min=0)
    rh = (rect[:, 3] - rect[:, 1] + 1).clamp(min=0)
    pair, rank = _segment_arange(rw * rh)
    px_cell = rect[pair, 0] + rank % rw[pair]
    py_cell = rect[pair, 1] + torch.div(rank, rw[pair], rounding_mode="floor")
    cells = torch.div(pair, N, rounding_mode="floor") * (height * width) + py_cell * width + px_cell
    counts = cell_count[cells]
    keep = counts > 0
    pair, cells, counts = pair[keep], cells[keep], counts[keep]
    grp, k = _segment_arange(counts)
    ray = order[cell_start[cells[grp]] + k]
    cand = pair[grp]  # flattened (b, n)

    # exact intersections per primitive kind
    kind = scene.kind.view(-1)[cand]
    xy1 = torch.cat([pix[ray], torch.ones(ray.shape[0], 1, device=dev)], 1)
    M = fr["M"].view(B * N, 3, 3)
    t_all = torch.full((ray.shape[0],), math.inf, device=dev)
    f_all = torch.zeros(ray.shape[0], dtype=torch.long, device=dev)
    size = scene.size.view(B * N, 3).float()
    o_all = fr["o"].view(B * N, 3)
    for kd in (SPHERE, BOX, QUAD, CYLINDER):
        sel = torch.nonzero(kind == kd)[:, 0]
        if sel.numel() == 0:
            continue
        ci = cand[sel]
        Mi = M[ci]
        xs = xy1[sel]
        d = Mi[:, :, 0] * xs[:, 0:1] + Mi[:, :, 1] * xs[:, 1:2] + Mi[:, :, 2]
        o = o_all[ci]
        if kd == SPHERE:
            t, f = _hit_sphere(o, d, fr["c_sph"].view(-1)[ci])
        elif kd == BOX:
            t, f = _hit_box(o, d, size[ci])
        elif kd == QUAD:
            t, f = _hit_quad(o, d, size[ci])
        else:
            t, f = _hit_cylinder(o, d, size[ci], fr["c_cyl"].view(-1)[ci])
        t_all[sel] = t
        f_all[sel] = f
    best = torch.full((R,), math.inf, device=dev).scatter_reduce(0, ray, t_all, "amin")
    win = torch.isfinite(t_all) & (t_all == best[ray])
    obj_code = (cand % N + 1) * 8 + f_all
    best_code = torch.full((R,), -1, dtype=torch.long, device=dev).scatter_reduce(0, ray[win], obj_code[win], "amax")

    # the room, densely
    Kinv = fr["Kinv"]
    Rwc = T_world_cam[:, :3, :3]
    A = (Rwc @ Kinv)[bidx]  # world ray direction = A @ [x, y, 1]
    p64 = pix.double()
    d_w = A[:, :, 0] * p64[:, 0:1] + A[:, :, 1] * p64[:, 1:2] + A[:, :, 2]  # float64
    o_w = T_world_cam[bidx, :3, 3]
    d_safe = torch.where(d_w.abs() < 1e-15, torch.full_like(d_w, 1e-15), d_w)
    lim = torch.where(d_safe > 0, scene.room_max[bidx], scene.room_min[bidx])
    s_ax = (lim - o_w) / d_safe
    s_room, axis = s_ax.min(1)
    room_face = axis * 2 + (d_safe.gather(1, axis[:, None])[:, 0] > 0).long()

    use_obj = (best_code >= 0) & (best.double() < s_room)
    depth64 = torch.where(use_obj, best.double(), s_room)
    obj = torch.where(use_obj, torch.div(best_code, 8, rounding_mode="floor"), torch.zeros_like(best_code))
    face = torch.where(use_obj, best_code % 8, room_face)
    world = o_w + depth64[:, None] * d_w
    obj = torch.where(inside, obj, torch.full_like(obj, -1))
    depth = torch.where(inside, depth64.float(), torch.full_like(best, math.inf))
    world = torch.where(inside[:, None], world, torch.full_like(world, math.nan))
    return Hits(bidx=bidx, pix=pix, depth=depth, obj=obj, face=face, world=world)


def _surface_geometry(
    scene: SceneBatch, hits: Hits, T_world_obj: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per cast ray: ``(normal_world [R,3], c1 [R], c2 [R], stretch [R])`` with (c1, c2) the texture-plane
    coordinates in metres and ``stretch`` >= 1 the extra texture compression of the mapping."""
    R = hits.obj.shape[0]
    dev = hits.obj.device
    B, N = scene.kind.shape
    is_obj = hits.obj > 0
    j = (hits.obj - 1).clamp(min=0)
    Two = T_world_obj[hits.bidx, j]  # [R, 4, 4]
    local = torch.where(
        is_obj[:, None],
        ((hits.world - Two[:, :3, 3])[:, :, None] * Two[:, :3, :3]).sum(1),
        hits.world,
    )
    kind = torch.where(is_obj, scene.kind[hits.bidx, j], torch.full_like(hits.obj, BOX))
    size = scene.size[hits.bidx, j]
    n_loc = torch.zeros(R, 3, dtype=torch.float64, device=dev)
    axis = torch.div(hits.face, 2, rounding_mode="floor").clamp(max=2)
    # boxes: face 2a+1 is the +a side; room: face 2a+1 is the max wall whose normal points to -a
    sign = torch.where(hits.face % 2 == 1, 1.0, -1.0).double()
    sign = torch.where(is_obj, sign, -sign)
    stretch = torch.ones(R, dtype=torch.float64, device=dev)
    boxlike = kind == BOX
    n_loc[boxlike] = F.one_hot(axis[boxlike], 3).double() * sign[boxlike, None]
    sph = kind == SPHERE
    n_sph = local[sph] / size[sph, :1]
    n_loc[sph] = n_sph
    sph_axis = n_sph.abs().argmax(1)
    axis = axis.clone()
    axis[sph] = sph_axis
    stretch[sph] = 1.0 / n_sph.abs().max(1).values.clamp(min=0.5)
    quad = kind == QUAD
    n_loc[quad, 2] = 1.0
    axis[quad] = 2
    cyl = kind == CYLINDER
    side = cyl & (hits.face == 0)
    n_loc[side, 0] = local[side, 0] / size[side, 0]
    n_loc[side, 1] = local[side, 1] / size[side, 0]
    caps = cyl & (hits.face > 0)
    n_loc[caps, 2] = torch.where(hits.face[caps] == 1, 1.0, -1.0).double()
    axis[cyl] = 2
    # texture plane coordinates: drop the axis along the normal
    first = torch.where(axis == 0, 2, 0)
    second = torch.where(axis == 1, 2, 1)
    c1 = local.gather(1, first[:, None])[:, 0]
    c2 = local.gather(1, second[:, None])[:, 0]
    ang = torch.atan2(local[side, 1], local[side, 0])
    c1[side] = ang * size[side, 0]
    c2[side] = local[side, 2]
    n_world = torch.where(is_obj[:, None], (Two[:, :3, :3] * n_loc[:, None, :]).sum(2), n_loc)
    return n_world, c1, c2, stretch


def shade(
    scene: SceneBatch, hits: Hits, T_world_cam: torch.Tensor, K: torch.Tensor, time_s: torch.Tensor, bank: TextureBank
) -> torch.Tensor:
    """Colour of each hit.

    Returns:
        ``[R, 3]`` float32 RGB in ``[0, 255]`` (0 where the ray was not cast).
    """
    cast = hits.obj >= 0
    out = torch.zeros(hits.obj.shape[0], 3, device=hits.obj.device)
    if not bool(cast.any()):
        return out
    sub = Hits(*(getattr(hits, f)[cast] for f in ("bidx", "pix", "depth", "obj", "face", "world")))
    T_world_obj = scene.object_poses(time_s)
    n_world, c1, c2, stretch = _surface_geometry(scene, sub, T_world_obj)
    slot = torch.where(sub.obj > 0, 5 + sub.obj, sub.face)
    b = sub.bidx
    scale = scene.tex_scale[b, slot]
    off = scene.uv_offset[b, slot]
    u = c1 / scale + off[:, 0]
    v = c2 / scale + off[:, 1]
    view = sub.world - T_world_cam[b, :3, 3]
    dist = view.norm(dim=1)
    view_dir = view / dist[:, None]
    cos = (n_world * view_dir).sum(1)
    n_world = torch.where(cos[:, None] > 0, -n_world, n_world)
    focal = 0.5 * (K[b, 0, 0] + K[b, 1, 1])
    texels = dist / focal / cos.abs().clamp(min=0.25) * stretch * (TILE / scale)
    level = torch.log2(texels.clamp(min=1e-6))
    tex = bank.sample(scene.tex[b, slot], u.float(), v.float(), level.float())
    lam = scene.ambient[b] + scene.diffuse[b] * (n_world * scene.light_dir[b]).sum(1).clamp(min=0)
    rgb = tex * scene.tint[b, slot].float() * lam[:, None].float() * 255.0
    out[cast] = rgb.clamp(0, 255)
    return out


def render_view(
    scene: SceneBatch,
    T_world_cam: torch.Tensor,
    K: torch.Tensor,
    time_s: torch.Tensor,
    height: int,
    width: int,
    bank: TextureBank,
    antialias: bool = True,
) -> tuple[torch.Tensor, Hits]:
    """Render one view of every batch element.

    Args:
        scene, T_world_cam, K, time_s: as in :func:`cast_rays`.
        height, width: image size.
        bank: textures.
        antialias: edge-adaptive supersampling of the colour.
    Returns:
        ``(rgb [B, 3, H, W] float32 in [0, 255], hits)`` where ``hits`` are the
        centre rays of all pixels, row-major per image (reshape to ``[B, H, W]``).
    """
    B = scene.kind.shape[0]
    bidx, pix = pixel_grid(B, height, width, scene.device)
    hits = cast_rays(scene, T_world_cam, K, time_s, height, width, bidx, pix)
    rgb = shade(scene, hits, T_world_cam, K, time_s, bank)
    if antialias:
        code = hits.code.view(B, 1, height, width).float()
        edge = (F.max_pool2d(code, 3, 1, 1) != -F.max_pool2d(-code, 3, 1, 1)).view(-1)
        e = torch.nonzero(edge)[:, 0]
        if e.numel():
            offs = torch.tensor(_SUBSAMPLES, device=pix.device)
            s_pix = (pix[e][:, None, :] + offs[None]).reshape(-1, 2)
            s_b = bidx[e].repeat_interleave(len(_SUBSAMPLES))
            s_hits = cast_rays(scene, T_world_cam, K, time_s, height, width, s_b, s_pix)
            s_rgb = shade(scene, s_hits, T_world_cam, K, time_s, bank).view(-1, len(_SUBSAMPLES), 3)
            rgb[e] = (rgb[e] + s_rgb.sum(1)) / (1 + len(_SUBSAMPLES))
    return rgb.view(B, height, width, 3).permute(0, 3, 1, 2).contiguous(), hits


def visibility(
    scene: SceneBatch,
    T_world_cam: torch.Tensor,
    K: torch.Tensor,
    time_s: torch.Tensor,
    height: int,
    width: int,
    bidx: torch.Tensor,
    points_world: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Whether world points are seen by a camera: project, cast a ray towards each, compare depths.

    Args:
        bidx: ``[R]`` long batch element of each point; points_world: ``[R, 3]`` float64.
    Returns:
        ``(pix [R, 2] float64 projections, in_view [R] bool (in front and inside the image),
        visible [R] bool (in view and no surface nearer along the ray than the point,
        with a tolerance of 2e-4 relative + 0.1 mm))``.
    """
    T_cam_world = torch.linalg.inv(T_world_cam)[bidx]  # [R, 4, 4]
    p = (T_cam_world[:, :3, :3] * points_world[:, None, :]).sum(2) + T_cam_world[:, :3, 3]
    z = p[:, 2]
    zs = torch.where(z > NEAR, z, torch.ones_like(z))
    Kb = K[bidx]
    px = Kb[:, 0, 0] * p[:, 0] / zs + Kb[:, 0, 2]
    py = Kb[:, 1, 1] * p[:, 1] / zs + Kb[:, 1, 2]
    pix = torch.stack([px, py], 1)
    in_view = (
        torch.isfinite(z) & (z > NEAR) & (px >= -0.5) & (px < width - 0.5) & (py >= -0.5) & (py < height - 0.5)
    )
    ray_pix = torch.where(in_view[:, None], pix, torch.full_like(pix, -10.0)).float()
    hits = cast_rays(scene, T_world_cam, K, time_s, height, width, bidx, ray_pix)
    # the ray is cast through the float32 pixel position: compare along the ray with the point's own depth
    visible = in_view & (hits.depth.double() >= z - (_VIS_REL_TOL * z + _VIS_ABS_TOL))
    return pix, in_view, visible
