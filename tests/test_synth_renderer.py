"""Renderer: hand-worked ray-primitive intersections, textures, effects, trajectories."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from tcstereo_cli.synth.effects import ViewEffects, apply_effects, sample_effects
from tcstereo_cli.synth.presets import get_preset
from tcstereo_cli.synth.renderer import cast_rays, pixel_grid, render_view
from tcstereo_cli.synth.scene import BOX, CYLINDER, QUAD, SPHERE, SceneBatch, SceneSpec, sample_scene
from tcstereo_cli.synth.textures import texture_bank
from tcstereo_cli.synth.trajectory import MotionStyle, sample_trajectory

W, H, F = 33, 25, 20.0  # odd sizes: the principal point (16, 12) is a pixel centre


def _scene(objects: list[tuple[int, tuple, tuple]], room=((-10, -10, -10), (10, 10, 10))) -> SceneSpec:
    """Static scene; objects are (kind, size, centre) with identity orientation."""
    n = len(objects)
    s = 6 + n
    return SceneSpec(
        room_min=np.array(room[0], float), room_max=np.array(room[1], float),
        kind=np.array([o[0] for o in objects], np.int64), size=np.array([o[1] for o in objects], float).reshape(n, 3),
        R0=np.tile(np.eye(3), (n, 1, 1)), t0=np.array([o[2] for o in objects], float).reshape(n, 3),
        amp=np.zeros((n, 3)), omega=np.zeros(n), phase=np.zeros(n), spin_axis=np.tile([0.0, 0.0, 1.0], (n, 1)),
        spin_rate=np.zeros(n), tex=np.zeros(s, np.int64), tex_scale=np.ones(s), tint=np.ones((s, 3)),
        uv_offset=np.zeros((s, 2)), light_dir=np.array([0.0, -1.0, 0.0]), ambient=0.5, diffuse=0.5,
    )


def _cast(spec: SceneSpec, pix: list[tuple[float, float]]):
    sc = SceneBatch.stack([spec])
    K = torch.tensor([[[F, 0, (W - 1) / 2], [0, F, (H - 1) / 2], [0, 0, 1]]], dtype=torch.float64)
    p = torch.tensor(pix, dtype=torch.float32)
    return cast_rays(sc, torch.eye(4, dtype=torch.float64)[None], K, torch.zeros(1, dtype=torch.float64), H, W,
                     torch.zeros(len(pix), dtype=torch.long), p)


def test_sphere_depth_matches_the_quadratic_worked_by_hand() -> None:
    # sphere radius 1 at (0, 0, 5): along the centre ray the hit is at depth 4; off axis the ray
    # (u, 0, 1) meets it where s^2 (1 + u^2) - 10 s + 24 = 0.
    hits = _cast(_scene([(SPHERE, (1, 1, 1), (0, 0, 5))]), [(16, 12), (19, 12), (16 + 20 * 0.3, 12)])
    u = np.array([0.0, 3 / F])
    a = 1 + u * u
    expected = (10 - np.sqrt(100 - 96 * a)) / (2 * a)
    np.testing.assert_allclose(hits.depth.numpy()[:2], expected, rtol=1e-5)
    assert hits.obj.tolist() == [1, 1, 0]  # u = 0.3 misses (needs 100 >= 96 (1 + u^2) -> |u| <= 0.204)
    assert hits.depth[2].item() == pytest.approx(10.0)  # ... and reaches the far wall z = 10


def test_box_quad_cylinder_and_room_faces() -> None:
    spec = _scene(
        [
            (BOX, (0.5, 0.5, 0.5), (2, 0, 6)),  # front face z = 5.5, covers x/z in [1.5, 2.5] / 5.5
            (QUAD, (1, 1, 0), (-2, 0, 4)),  # plane z = 4, x in [-3, -1]
            (CYLINDER, (0.5, 0.5, 1), (0, -2, 6)),  # axis z, caps at z = 5 and 7
        ]
    )
    # pixel x = 16 + 20 * 2/5.5 looks at the box front face centre; x = 16 - 20 * 0.5 at the quad;
    # the cylinder cap centre (0, -2, 5) is at y = 12 - 20 * 2/5 = 4.
    hits = _cast(spec, [(16 + 20 * 2 / 5.5, 12), (6, 12), (16, 4), (16, 12)])
    np.testing.assert_allclose(hits.depth.numpy(), [5.5, 4.0, 5.0, 10.0], rtol=1e-5)
    assert hits.obj.tolist() == [1, 2, 3, 0]
    # faces: box -z side (2*2 + 0); quad 0; cylinder cap -z is face 2; room +z wall (2*2 + 1)
    assert hits.face.tolist() == [4, 0, 2, 5]
    np.testing.assert_allclose(hits.world[0].numpy(), [2.0, 0.0, 5.5], atol=1e-5)


def test_rays_outside_the_image_are_not_cast() -> None:
    hits = _cast(_scene([(SPHERE, (1, 1, 1), (0, 0, 5))]), [(-0.6, 3), (W - 0.5, 3), (-0.5, 3)])
    assert hits.obj.tolist() == [-1, -1, 0]
    assert math.isinf(hits.depth[0].item())


def _first(spec: SceneSpec, n: int) -> SceneSpec:
    one = SceneSpec(**{**spec.__dict__})
    for name in ("kind", "size", "R0", "t0", "amp", "omega", "phase", "spin_axis", "spin_rate"):
        setattr(one, name, getattr(spec, name)[:n])
    for name in ("tex", "tex_scale", "tint", "uv_offset"):
        setattr(one, name, getattr(spec, name)[: 6 + n])
    return one


def test_bounding_rectangles_do_not_drop_hits_against_a_dense_reference() -> None:
    # a random scene rendered with the culled caster equals a caster that tests each object alone
    bank = texture_bank()
    rng = np.random.default_rng(7)
    T = sample_trajectory(rng, 2, 10.0, MotionStyle())
    spec = sample_scene(rng, T, 0.2, 70.0, get_preset("easy"), bank)
    assert spec.num_objects >= 12
    sc = SceneBatch.stack([spec])
    K = torch.tensor([[[23.0, 0, 15.5], [0, 23.0, 11.5], [0, 0, 1]]], dtype=torch.float64)
    Tw = torch.as_tensor(T[:1])
    bidx, pix = pixel_grid(1, 24, 32, sc.device)
    hits = cast_rays(sc, Tw, K, torch.zeros(1, dtype=torch.float64), 24, 32, bidx, pix)
    best = torch.full((24 * 32,), math.inf, dtype=torch.float32)
    for j in range(spec.num_objects):  # one object at a time, each with the whole room
        if j >= 12:
            break
        one = SceneSpec(**{**spec.__dict__})
        keep = np.zeros(spec.num_objects, bool)
        keep[j] = True
        for name in ("kind", "size", "R0", "t0", "amp", "omega", "phase", "spin_axis", "spin_rate"):
            setattr(one, name, getattr(spec, name)[keep])
        for name in ("tex", "tex_scale", "tint", "uv_offset"):
            setattr(one, name, np.concatenate([getattr(spec, name)[:6], getattr(spec, name)[6:][keep]]))
        h1 = cast_rays(SceneBatch.stack([one]), Tw, K, torch.zeros(1, dtype=torch.float64), 24, 32, bidx, pix)
        best = torch.minimum(best, h1.depth)
    # the first 12 objects alone can only be farther than (or equal to) all objects together
    assert bool((hits.depth <= best + 1e-6).all())
    hits12 = cast_rays(SceneBatch.stack([_first(spec, 12)]), Tw, K, torch.zeros(1, dtype=torch.float64), 24, 32, bidx, pix)
    torch.testing.assert_close(hits12.depth, best)


def test_texture_lookup_is_mirrored_and_mip_levels_average() -> None:
    bank = texture_bank()
    i = bank.names.index("photo:astronaut")
    tex = torch.full((4,), i, dtype=torch.long)
    u = torch.tensor([0.3, 1.7, -0.3, 0.5])
    v = torch.tensor([0.6, 0.6, 0.6, 0.5])
    rgb = bank.sample(tex, u, v, torch.tensor([0.0, 0.0, 0.0, 8.0]))
    torch.testing.assert_close(rgb[0], rgb[1])  # 1.7 mirrors onto 0.3
    torch.testing.assert_close(rgb[0], rgb[2])  # -0.3 mirrors onto 0.3
    level0 = bank.atlas[0, :, int(bank.origin[i, 0, 1]) : int(bank.origin[i, 0, 1]) + 256,
                        int(bank.origin[i, 0, 0]) : int(bank.origin[i, 0, 0]) + 256]
    torch.testing.assert_close(rgb[3], level0.mean((1, 2)), atol=1e-5, rtol=0)  # the 1x1 level is the mean
    assert "photo:stereo_motorcycle" not in bank.names


def test_render_view_colour_is_lambertian_on_a_flat_wall() -> None:
    # flat white texture, tint 1, light straight down (-y), the far wall z = 10 has normal -z:
    # n.l = 0 -> colour = 255 * ambient = 127.5 at the centre pixel
    spec = _scene([], room=((-10, -10, -10), (10, 2, 10)))  # floor y = 2: the bottom row sees it at s = 2 / 0.6
    spec.tex[:] = texture_bank().flat_id
    sc = SceneBatch.stack([spec])
    K = torch.tensor([[[F, 0, (W - 1) / 2], [0, F, (H - 1) / 2], [0, 0, 1]]], dtype=torch.float64)
    rgb, hits = render_view(sc, torch.eye(4, dtype=torch.float64)[None], K, torch.zeros(1, dtype=torch.float64), H, W,
                            texture_bank())
    assert rgb[0, :, 12, 16].tolist() == pytest.approx([127.5] * 3, abs=1e-3)
    # the floor y = 2 has normal -y (towards the light): 255 * (0.5 + 0.5) at the bottom row
    assert rgb[0, 0, H - 1, 16].item() == pytest.approx(255.0, abs=1e-3)


def test_effects_identity_and_noise_is_seeded() -> None:
    x = torch.full((1, 3, 8, 8), 100.0)
    assert torch.equal(apply_effects(x, ViewEffects()), x)
    fx = ViewEffects(noise_sigma=3.0)
    a = apply_effects(x, fx, torch.Generator().manual_seed(1))
    b = apply_effects(x, fx, torch.Generator().manual_seed(1))
    assert torch.equal(a, b) and 1.5 < (a - x).std().item() < 4.5
    g = apply_effects(x, ViewEffects(gain=1.1, bias=2.0))
    assert g[0, 0, 0, 0].item() == pytest.approx(112.0, abs=1e-4)
    left, right = sample_effects(np.random.default_rng(0), 1.0)
    assert left != right and sample_effects(np.random.default_rng(0), 0.0) == (ViewEffects(), ViewEffects())


def test_trajectory_is_smooth_with_valid_rotations() -> None:
    T = sample_trajectory(np.random.default_rng(3), 40, 10.0, get_preset("hard").motion)
    R = T[:, :3, :3]
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.tile(np.eye(3), (40, 1, 1)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    step = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1)
    assert step.max() < 0.6  # hard: ~1.6 m/s at 10 fps
    assert T[-1, 2, 3] > 1.0  # moved forward (+z) overall
