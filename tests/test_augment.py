"""Stereo augmentation: colour maths, eraser, rescale/crop geometry and per-clip sharing."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tcstereo_cli.train.augment import (
    AugmentConfig,
    ColorParams,
    apply_color,
    augment_clip,
    color_jitter,
    crop_clip,
    erase_right,
    hue_rotation_matrix,
    random_rescale_crop,
    rescale_clip,
)


def _clip(T: int = 2, H: int = 12, W: int = 16, seed: int = 0) -> dict:
    g = torch.Generator().manual_seed(seed)
    frame = torch.rand(1, 3, H, W, generator=g) * 255
    K = torch.tensor([[20.0, 0.0, 7.5], [0.0, 20.0, 5.5], [0.0, 0.0, 1.0]], dtype=torch.float64)
    return {
        "left": frame.repeat(T, 1, 1, 1),
        "right": (frame.flip(-1)).repeat(T, 1, 1, 1),
        "disp": torch.full((T, 1, H, W), 4.0),
        "valid": torch.ones(T, 1, H, W, dtype=torch.bool),
        "K": K,
        "baseline": torch.tensor(0.1),
    }


def test_hue_rotation_third_turn_maps_red_to_green_and_keeps_grey() -> None:
    m = hue_rotation_matrix(1 / 3)
    assert torch.allclose(m @ torch.tensor([255.0, 0, 0]), torch.tensor([0.0, 255, 0]), atol=1e-3)
    assert torch.allclose(m @ torch.tensor([80.0, 80, 80]), torch.tensor([80.0, 80, 80]), atol=1e-4)


def test_apply_color_hand_values() -> None:
    img = torch.tensor([100.0, 200.0, 50.0]).view(1, 3, 1, 1).repeat(1, 1, 1, 2)
    assert torch.equal(apply_color(img, ColorParams()), img)
    bright = apply_color(img, ColorParams(brightness=2.0))
    assert bright[0, :, 0, 0].tolist() == [200.0, 255.0, 100.0]
    grey = 0.299 * 100 + 0.587 * 200 + 0.114 * 50
    desat = apply_color(img, ColorParams(saturation=0.0))
    assert torch.allclose(desat[0, :, 0, 0], torch.full((3,), grey), atol=1e-4)
    flat = apply_color(img, ColorParams(contrast=0.0))  # every channel -> the frame's mean grey
    assert torch.allclose(flat, torch.full_like(img, grey), atol=1e-4)


def test_color_jitter_same_for_frames_and_asymmetric_only_when_drawn() -> None:
    clip = _clip()
    clip["right"] = clip["left"].clone()
    sym = color_jitter(clip, np.random.default_rng(3), AugmentConfig(asymmetric_prob=0.0))
    assert torch.equal(sym["left"], sym["right"])
    assert torch.equal(sym["left"][0], sym["left"][1])
    assert not torch.equal(sym["left"], clip["left"])
    asym = color_jitter(clip, np.random.default_rng(3), AugmentConfig(asymmetric_prob=1.0))
    assert not torch.allclose(asym["left"], asym["right"])
    assert torch.equal(asym["right"][0], asym["right"][1])


def test_erase_right_fills_the_same_box_with_each_frames_mean() -> None:
    clip = _clip()
    clip["right"][1] = clip["right"][1] * 0.5  # frames differ: each gets its own mean
    out = erase_right(clip, [(2, 1, 3, 2)])
    for t in range(2):
        mean = clip["right"][t].mean(dim=(1, 2))
        box = out["right"][t, :, 1:3, 2:5]
        assert torch.allclose(box, mean.view(3, 1, 1).expand_as(box))
    outside = torch.ones(12, 16, dtype=torch.bool)
    outside[1:3, 2:5] = False
    assert torch.equal(out["right"][..., outside], clip["right"][..., outside])
    assert torch.equal(out["left"], clip["left"])


def test_rescale_keeps_rays_and_scales_disparity() -> None:
    # Image whose value is its own x coordinate; upsampling by 2 (no antialias effect).
    H, W = 4, 8
    clip = _clip(T=1, H=H, W=W)
    ramp = torch.arange(W, dtype=torch.float32).view(1, 1, 1, W).expand(1, 3, H, W).contiguous()
    clip["left"] = ramp
    clip["right"] = ramp.clone()
    out = rescale_clip(clip, (2 * H, 2 * W))
    K, Kn = clip["K"], out["K"]
    assert Kn[0, 0] == pytest.approx(40.0) and Kn[0, 2] == pytest.approx((7.5 + 0.5) * 2 - 0.5)
    assert Kn[1, 1] == pytest.approx(40.0) and Kn[1, 2] == pytest.approx((5.5 + 0.5) * 2 - 0.5)
    for xn in range(1, 2 * W - 1):  # interior: bilinear reproduces the source coordinate
        x_src = float(out["left"][0, 0, 0, xn])
        assert x_src == pytest.approx((xn + 0.5) / 2 - 0.5, abs=1e-5)
        ray_new = (xn - float(Kn[0, 2])) / float(Kn[0, 0])
        ray_old = (x_src - float(K[0, 2])) / float(K[0, 0])
        assert ray_new == pytest.approx(ray_old, abs=1e-6)
    assert torch.all(out["disp"] == 8.0) and out["valid"].dtype == torch.bool and bool(out["valid"].all())


def test_crop_shifts_principal_point() -> None:
    clip = _clip()
    out = crop_clip(clip, 2, 3, 8, 10)
    assert out["left"].shape == (2, 3, 8, 10)
    assert torch.equal(out["left"], clip["left"][..., 2:10, 3:13])
    assert out["K"][0, 2] == pytest.approx(4.5) and out["K"][1, 2] == pytest.approx(3.5)
    with pytest.raises(ValueError, match="does not fit"):
        crop_clip(clip, 6, 0, 8, 10)


def test_random_rescale_crop_keeps_depth_consistent_and_frames_identical() -> None:
    # Fronto-parallel plane at z: d = fx * B / z must hold after any rescale + crop.
    clip = _clip(T=3, H=40, W=48)
    z, B = 2.0, 0.1
    clip["disp"][:] = float(clip["K"][0, 0]) * B / z
    cfg = AugmentConfig(crop=(32, 32))
    for seed in range(4):
        out = random_rescale_crop(clip, np.random.default_rng(seed), cfg)
        assert out["left"].shape == (3, 3, 32, 32)
        assert torch.allclose(out["disp"], torch.full_like(out["disp"], float(out["K"][0, 0]) * B / z), atol=1e-4)
        assert torch.equal(out["left"][0], out["left"][2])
        assert torch.equal(out["right"][0], out["right"][1])


def test_augment_clip_is_reproducible_from_the_generator() -> None:
    clip = _clip(H=40, W=48)
    cfg = AugmentConfig(crop=(32, 32), eraser_prob=1.0, eraser_size=(5, 10))
    a = augment_clip(clip, np.random.default_rng(7), cfg)
    b = augment_clip(clip, np.random.default_rng(7), cfg)
    c = augment_clip(clip, np.random.default_rng(8), cfg)
    assert all(torch.equal(a[k], b[k]) for k in ("left", "right", "disp", "valid", "K"))
    assert not torch.equal(a["left"], c["left"])
    assert a["left"].shape == (2, 3, 32, 32) and torch.equal(a["baseline"], clip["baseline"])
