"""Random scenes of analytic primitives inside an enclosing room.

A scene is an axis-aligned room (floor, ceiling, four walls; the camera path is
inside, so every ray hits something and the ground truth is dense) plus up to
40 objects. Every object is a primitive in its own local frame, placed by a
rigid pose ``T_world_obj(time)``:

* ``SPHERE``: centre at the origin, radius ``size[0]``.
* ``BOX``: ``|x| <= size[0], |y| <= size[1], |z| <= size[2]``.
* ``QUAD``: the rectangle ``z = 0, |x| <= size[0], |y| <= size[1]`` (two-sided).
* ``CYLINDER``: ``x^2 + y^2 <= size[0]^2, |z| <= size[2]`` with caps; thin rods are
  cylinders with a radius of a few millimetres.

Independently moving objects follow ``t(time) = t0 + amp * (sin(omega time + phase) - sin(phase))``
and spin at ``spin_rate`` rad/s about ``spin_axis``; static ones have zero ``amp``
and ``spin_rate``.

Materials are per *surface slot*: slots ``0..5`` are the room faces (``-x, +x,
-y, +y, -z, +z`` walls), slot ``6 + j`` is object ``j``. A material is a texture
index of the bank, a tile size in metres, an RGB tint and a texture offset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from tcstereo_cli.synth.presets import Preset
from tcstereo_cli.synth.textures import TextureBank

__all__ = ["BOX", "CYLINDER", "NONE", "QUAD", "SPHERE", "SceneBatch", "SceneSpec", "sample_scene"]

NONE, SPHERE, BOX, QUAD, CYLINDER = 0, 1, 2, 3, 4
ROOM_SLOTS = 6


@dataclass
class SceneSpec:
    """One scene, numpy (float64 unless stated). ``N`` objects, ``S = 6 + N`` material slots.

    Attributes:
        room_min, room_max: ``[3]`` room corners, metres (world frame).
        kind: ``[N]`` int64 primitive kind.
        size: ``[N, 3]`` metres (see the module docstring).
        R0: ``[N, 3, 3]`` object-to-world rotation at time 0.
        t0: ``[N, 3]`` object origin in the world at time 0, metres.
        amp: ``[N, 3]`` oscillation amplitude, metres. omega: ``[N]`` rad/s. phase: ``[N]`` rad.
        spin_axis: ``[N, 3]`` unit vectors. spin_rate: ``[N]`` rad/s.
        tex: ``[S]`` int64 texture index. tex_scale: ``[S]`` metres per tile.
        tint: ``[S, 3]`` RGB multipliers in ``[0, 1]``. uv_offset: ``[S, 2]`` tiles.
        light_dir: ``[3]`` unit vector towards the light (world). ambient, diffuse: light intensities.
    """

    room_min: np.ndarray
    room_max: np.ndarray
    kind: np.ndarray
    size: np.ndarray
    R0: np.ndarray
    t0: np.ndarray
    amp: np.ndarray
    omega: np.ndarray
    phase: np.ndarray
    spin_axis: np.ndarray
    spin_rate: np.ndarray
    tex: np.ndarray
    tex_scale: np.ndarray
    tint: np.ndarray
    uv_offset: np.ndarray
    light_dir: np.ndarray
    ambient: float
    diffuse: float

    @property
    def num_objects(self) -> int:
        return int(self.kind.shape[0])

    @property
    def dynamic(self) -> np.ndarray:
        """``[N]`` bool: objects that move independently."""
        return (np.abs(self.amp).sum(1) > 0) | (self.spin_rate != 0)


_OBJECT_FIELDS = ("kind", "size", "R0", "t0", "amp", "omega", "phase", "spin_axis", "spin_rate")
_SLOT_FIELDS = ("tex", "tex_scale", "tint", "uv_offset")


@dataclass
class SceneBatch:
    """``B`` scenes as padded torch tensors on one device (objects padded to ``N`` with kind ``NONE``).

    Attributes have the shapes of :class:`SceneSpec` with a leading ``B``; all
    float tensors are float64 (poses are composed in float64; the renderer casts
    per-pixel work to float32).
    """

    room_min: torch.Tensor
    room_max: torch.Tensor
    kind: torch.Tensor
    size: torch.Tensor
    R0: torch.Tensor
    t0: torch.Tensor
    amp: torch.Tensor
    omega: torch.Tensor
    phase: torch.Tensor
    spin_axis: torch.Tensor
    spin_rate: torch.Tensor
    tex: torch.Tensor
    tex_scale: torch.Tensor
    tint: torch.Tensor
    uv_offset: torch.Tensor
    light_dir: torch.Tensor
    ambient: torch.Tensor
    diffuse: torch.Tensor

    @staticmethod
    def stack(specs: list[SceneSpec], device: str | torch.device = "cpu") -> "SceneBatch":
        """Pad and stack scenes (the same spec may appear several times, e.g. once per frame)."""
        if not specs:
            raise ValueError("SceneBatch.stack: need at least one scene")
        n = max(max(s.num_objects for s in specs), 1)
        out: dict[str, torch.Tensor] = {}
        for f in fields(SceneSpec):
            name = f.name
            arrays = []
            for s in specs:
                a = np.asarray(getattr(s, name))
                pad_to = n if name in _OBJECT_FIELDS else ROOM_SLOTS + n if name in _SLOT_FIELDS else None
                if pad_to is not None and a.shape[0] < pad_to:
                    fill = np.zeros((pad_to - a.shape[0],) + a.shape[1:], a.dtype)
                    if name == "R0":
                        fill[:] = np.eye(3)
                    if name == "tex_scale":
                        fill[:] = 1.0
                    a = np.concatenate([a, fill], 0)
                arrays.append(a)
            arr = np.stack(arrays, 0)
            dtype = torch.int64 if arr.dtype.kind in "iu" else torch.float64
            out[name] = torch.as_tensor(arr, dtype=dtype, device=device)
        return SceneBatch(**out)

    @property
    def device(self) -> torch.device:
        return self.size.device

    def object_poses(self, time_s: torch.Tensor) -> torch.Tensor:
        """``T_world_obj`` of every object at ``time_s``.

        Args:
            time_s: ``[B]`` float seconds.
        Returns:
            ``[B, N, 4, 4]`` float64.
        """
        tm = time_s.to(torch.float64).view(-1, 1)
        angle = self.spin_rate * tm  # [B, N]
        k = self.spin_axis
        kx = torch.zeros(k.shape[:-1] + (3, 3), dtype=k.dtype, device=k.device)
        kx[..., 0, 1], kx[..., 0, 2] = -k[..., 2], k[..., 1]
        kx[..., 1, 0], kx[..., 1, 2] = k[..., 2], -k[..., 0]
        kx[..., 2, 0], kx[..., 2, 1] = -k[..., 1], k[..., 0]
        s, c = torch.sin(angle)[..., None, None], torch.cos(angle)[..., None, None]
        eye = torch.eye(3, dtype=k.dtype, device=k.device)
        R_spin = eye + s * kx + (1 - c) * (kx @ kx)
        T = torch.zeros(self.R0.shape[:-2] + (4, 4), dtype=torch.float64, device=self.device)
        T[..., :3, :3] = R_spin @ self.R0
        wave = torch.sin(self.omega * tm + self.phase) - torch.sin(self.phase)
        T[..., :3, 3] = self.t0 + self.amp * wave[..., None]
        T[..., 3, 3] = 1.0
        return T


# ----------------------------------------------------------------------------- sampling


def _log_uniform(rng: np.random.Generator, lo: float, hi: float, size: int | tuple[int, ...] | None = None) -> np.ndarray:
    return np.exp(rng.uniform(math.log(lo), math.log(hi), size))


def _object_shape(rng: np.random.Generator) -> tuple[int, np.ndarray, bool]:
    """A random primitive: ``(kind, size [3], large)``."""
    r = rng.uniform()
    large = rng.uniform() < 0.15
    grow = 2.5 if large else 1.0
    if r < 0.22:
        rad = _log_uniform(rng, 0.08, 0.8) * grow
        return SPHERE, np.array([rad, rad, rad]), large
    if r < 0.52:
        return BOX, _log_uniform(rng, 0.04, 0.8, 3) * grow, large
    if r < 0.70:
        return QUAD, np.array([*_log_uniform(rng, 0.15, 1.5, 2) * grow, 0.0]), large
    if r < 0.84:
        rad = _log_uniform(rng, 0.04, 0.4)
        return CYLINDER, np.array([rad, rad, _log_uniform(rng, 0.1, 1.2) * grow]), large
    rad = _log_uniform(rng, 0.004, 0.025)  # thin rod / wire
    return CYLINDER, np.array([rad, rad, _log_uniform(rng, 0.3, 2.0)]), False


def _material(rng: np.random.Generator, bank: TextureBank, allowed: np.ndarray, textureless: bool) -> tuple:
    tex = bank.flat_id if textureless else int(rng.choice(allowed))
    photo = bank.names[tex].startswith("photo:")
    tint = rng.uniform(0.75, 1.0, 3) if photo else rng.uniform(0.25, 1.0, 3)
    if textureless:
        tint = rng.uniform(0.15, 0.95, 3)
    return tex, float(_log_uniform(rng, 0.3, 3.0)), tint, rng.uniform(0, 2, 2)


def sample_scene(
    rng: np.random.Generator,
    T_world_cam: np.ndarray,
    baseline_m: float,
    hfov_deg: float,
    preset: Preset,
    bank: TextureBank,
    texture_ids: np.ndarray | None = None,
) -> SceneSpec:
    """A random room and objects around a camera path.

    The room is the bounding box of the path grown by random margins (more
    ahead than behind). Objects are placed in the view frustum of random path
    frames, at least ``0.3 m`` plus their bounding radius (plus their motion
    amplitude) from every left and right camera centre, so no camera is ever
    inside or touching an object.

    Args:
        rng: random generator (consumed deterministically).
        T_world_cam: ``[F, 4, 4]`` float64 left-camera path.
        baseline_m: stereo baseline, metres (right camera at ``+x`` of the left).
        hfov_deg: horizontal field of view, degrees (used for placement only).
        preset: object count range and whether objects move.
        bank: the texture bank (for texture indices).
        texture_ids: textures that may be used (default: all).
    Returns:
        the scene.
    """
    T = np.asarray(T_world_cam, dtype=np.float64)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ValueError(f"sample_scene: T_world_cam must be [F, 4, 4], got {list(T.shape)}")
    allowed = np.arange(len(bank.names)) if texture_ids is None else np.asarray(texture_ids)
    left_c = T[:, :3, 3]
    right_c = left_c + T[:, :3, 0] * baseline_m
    centres = np.concatenate([left_c, right_c], 0)
    lo, hi = centres.min(0), centres.max(0)
    room_min = np.array([lo[0] - rng.uniform(1.5, 6.0), -rng.uniform(1.0, 3.5), lo[2] - rng.uniform(1.0, 4.0)])
    room_max = np.array([hi[0] + rng.uniform(1.5, 6.0), rng.uniform(1.1, 1.8), hi[2] + rng.uniform(4.0, 20.0)])
    room_min[1] = min(room_min[1], lo[1] - 0.5)
    room_max[1] = max(room_max[1], hi[1] + 0.5)

    n_target = int(rng.integers(preset.objects[0], preset.objects[1] + 1))
    tan_h = math.tan(math.radians(hfov_deg) / 2)
    objs: list[dict] = []
    for _ in range(n_target):
        kind, size, large = _object_shape(rng)
        radius = float(np.linalg.norm(size))
        moving = preset.dynamic and rng.uniform() < 0.4
        amp = rng.uniform(-1, 1, 3) * rng.uniform(0.1, 0.8) if moving else np.zeros(3)
        amp[1] *= 0.3
        reach = radius + float(np.abs(amp).sum()) * 2.0  # the oscillation spans 2 * amp
        placed = None
        for _try in range(30):
            k = int(rng.integers(0, T.shape[0]))
            z = float(_log_uniform(rng, 0.9, 14.0)) + (radius if large else 0.0)
            p_cam = np.array([rng.uniform(-1.1, 1.1) * tan_h * z, rng.uniform(-0.8, 0.8) * tan_h * z, z])
            p = T[k, :3, :3] @ p_cam + T[k, :3, 3]
            if np.any(p < room_min) or np.any(p > room_max):
                continue
            if np.min(np.linalg.norm(centres - p, axis=1)) < reach + 0.3:
                continue
            placed = p
            break
        if placed is None:
            continue
        upright = rng.uniform() < 0.5
        if upright:
            R0 = Rotation.from_euler("y", rng.uniform(0, 2 * math.pi)).as_matrix()
            if kind == CYLINDER:  # stand cylinders / rods up (local z -> world y)
                R0 = R0 @ Rotation.from_euler("x", math.pi / 2).as_matrix()
        else:
            R0 = Rotation.random(random_state=rng).as_matrix()
        spin_axis = rng.normal(size=3)
        spin_axis /= np.linalg.norm(spin_axis)
        objs.append(
            dict(
                kind=kind, size=size, R0=R0, t0=placed, amp=amp,
                omega=rng.uniform(0.4, 2.5) if moving else 0.0, phase=rng.uniform(0, 2 * math.pi) if moving else 0.0,
                spin_axis=spin_axis, spin_rate=rng.uniform(-1.0, 1.0) if moving else 0.0,
                material=_material(rng, bank, allowed, textureless=rng.uniform() < (0.5 if large else 0.12)),
            )
        )
    room_mats = [_material(rng, bank, allowed, textureless=rng.uniform() < 0.3) for _ in range(ROOM_SLOTS)]
    mats = room_mats + [o["material"] for o in objs]
    n = len(objs)

    def stack(key: str, shape: tuple[int, ...]) -> np.ndarray:
        return np.array([o[key] for o in objs], dtype=np.float64).reshape((n,) + shape)

    light = np.array([rng.uniform(-1, 1), -rng.uniform(0.3, 1.0), rng.uniform(-1, 1)])
    ambient = float(rng.uniform(0.25, 0.5))
    return SceneSpec(
        room_min=room_min, room_max=room_max,
        kind=np.array([o["kind"] for o in objs], dtype=np.int64),
        size=stack("size", (3,)), R0=stack("R0", (3, 3)), t0=stack("t0", (3,)), amp=stack("amp", (3,)),
        omega=stack("omega", ()), phase=stack("phase", ()), spin_axis=stack("spin_axis", (3,)),
        spin_rate=stack("spin_rate", ()),
        tex=np.array([m[0] for m in mats], dtype=np.int64),
        tex_scale=np.array([m[1] * (2.0 if i < ROOM_SLOTS else 1.0) for i, m in enumerate(mats)]),
        tint=np.array([m[2] for m in mats], dtype=np.float64).reshape(-1, 3),
        uv_offset=np.array([m[3] for m in mats], dtype=np.float64).reshape(-1, 2),
        light_dir=light / np.linalg.norm(light), ambient=ambient,
        diffuse=float(rng.uniform(0.5, 1.0 - ambient + 0.05)),
    )
