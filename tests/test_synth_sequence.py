"""Ground-truth checks of generated sequences (64x48, 2-3 frames) and the written layout."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from scipy.ndimage import maximum_filter, minimum_filter
from scipy.spatial.transform import Rotation

from tcstereo_cli.geometry.camera import project, unproject
from tcstereo_cli.io.calib import read_calibration
from tcstereo_cli.io.disparity import read_disparity
from tcstereo_cli.io.poses import read_poses
from tcstereo_cli.synth.renderer import cast_rays
from tcstereo_cli.synth.scene import SceneBatch
from tcstereo_cli.synth.sequence import SequenceConfig, SyntheticSequence, write_sequence
from tcstereo_cli.synth.textures import texture_bank

W, H = 64, 48


def _smooth_ids() -> tuple[int, ...]:
    return tuple(int(i) for i in np.nonzero(texture_bank().smooth)[0])


def _edges(code: np.ndarray) -> np.ndarray:
    return maximum_filter(code, 3) != minimum_filter(code, 3)


def _sample_rows(img: np.ndarray, xs: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``img [H, W, C]`` at ``(xs [H, W], row)``."""
    x0 = np.floor(xs).astype(int)
    a = (xs - x0)[..., None]
    rows = np.arange(img.shape[0])[:, None]
    x0c, x1c = np.clip(x0, 0, img.shape[1] - 1), np.clip(x0 + 1, 0, img.shape[1] - 1)
    return img[rows, x0c] * (1 - a) + img[rows, x1c] * a


@pytest.fixture(scope="module")
def static_seq(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, SyntheticSequence, list]:
    out = tmp_path_factory.mktemp("synth") / "seq"
    cfg = SequenceConfig(frames=3, width=W, height=H, seed=11, preset="easy")
    seq = write_sequence(out, cfg, video=False)
    return out, seq, list(SyntheticSequence(cfg).frames())


def test_photometric_right_view_at_x_minus_d_reproduces_left() -> None:
    # smooth textures (no detail at the filter scale), shading on, no sensor effects.
    # Pixels compared: not occluded, in view, and not within one pixel of a surface edge
    # in either view (there colour is a supersampled mix of two surfaces).
    seq = SyntheticSequence(SequenceConfig(frames=1, width=W, height=H, seed=5, texture_ids=_smooth_ids()))
    fr = next(seq.frames())
    xs = np.arange(W)[None, :] - fr.disp
    rows = np.arange(H)[:, None]
    x0 = np.clip(np.floor(xs).astype(int), 0, W - 1)
    redge = _edges(fr.right_obj)
    m = ~fr.occ & ~fr.oov & ~_edges(fr.obj) & ~redge[rows, x0] & ~redge[rows, np.clip(x0 + 1, 0, W - 1)]
    assert m.mean() > 0.3
    err_float = np.abs(_sample_rows(fr.right_linear, xs) - fr.left_linear).mean(-1)[m].mean()
    err_png = np.abs(_sample_rows(fr.right.astype(np.float32), xs) - fr.left.astype(np.float32)).mean(-1)[m].mean()
    assert err_float < 0.3  # grey levels, before quantisation
    assert err_png < 0.6  # the written uint8 images (quantisation adds ~1/3 grey level)
    # and the check can fail: a one-pixel shift of the match is far off
    err_shift = np.abs(_sample_rows(fr.right_linear, xs + 1.0) - fr.left_linear).mean(-1)[m].mean()
    assert err_shift > 2 * err_float


def test_layout_files_and_calibration(static_seq) -> None:
    out, seq, _ = static_seq
    for sub, count in [("left", 3), ("right", 3), ("depth", 3), ("occ", 3), ("oov", 3), ("dynamic", 3),
                       ("flow", 2), ("flow_valid", 2)]:
        assert len(list((out / sub).iterdir())) == count, sub
    assert sorted(p.name for p in (out / "disp").iterdir())[:2] == ["000000.npy", "000000.png"]
    calib = json.loads((out / "calib.json").read_text())
    assert set(calib) == {"fx", "fy", "cx", "cy", "baseline"}
    c = read_calibration(out / "calib.json")
    assert c.fx == pytest.approx(32.0 / np.tan(np.radians(35.0)), rel=1e-12)
    assert (c.cx, c.cy, c.baseline_m) == (31.5, 23.5, 0.2)


def test_pose_files_read_back_exactly(static_seq) -> None:
    out, seq, _ = static_seq
    for name in ("poses_tum.txt", "poses_kitti.txt"):
        traj = read_poses(out / name)
        np.testing.assert_allclose(traj.T_world_cam, seq.T_world_cam, atol=1e-9, rtol=0)
    np.testing.assert_allclose(read_poses(out / "poses_tum.txt").timestamps, [0.0, 0.1, 0.2], atol=1e-12)


def test_kitti_disparity_png_decodes_to_the_float_disparity(static_seq) -> None:
    out, _, frames = static_seq
    png = read_disparity(out / "disp" / "000001.png")
    npy = read_disparity(out / "disp" / "000001.npy")
    np.testing.assert_array_equal(npy, frames[1].disp)
    assert np.abs(png - npy).max() <= 1 / 256
    # depth file = fx * baseline / disparity
    depth = np.load(out / "depth" / "000001.npy")
    c = read_calibration(out / "calib.json")
    np.testing.assert_allclose(depth * npy, c.fx * c.baseline_m, rtol=1e-5)


def test_geometric_flow_and_next_depth_from_written_files(static_seq) -> None:
    # static scene: unproject depth_t, move with the written poses, project into t+1.
    out, seq, frames = static_seq
    c = read_calibration(out / "calib.json")
    T = read_poses(out / "poses_kitti.txt").T_world_cam
    for t in range(2):
        depth = np.load(out / "depth" / f"{t:06d}.npy")
        flow = np.load(out / "flow" / f"{t:06d}.npy")
        valid = cv2.imread(str(out / "flow_valid" / f"{t:06d}.png"), cv2.IMREAD_UNCHANGED) == 255
        assert valid.mean() > 0.5
        pts = unproject(depth, c.K).reshape(-1, 3)
        T_next_t = np.linalg.inv(T[t + 1]) @ T[t]
        moved = pts @ T_next_t[:3, :3].T + T_next_t[:3, 3]
        xy, z = project(moved, c.K)
        grid = np.stack(np.meshgrid(np.arange(W), np.arange(H)), -1).reshape(-1, 2)
        expected = (xy - grid).reshape(H, W, 2)
        assert np.abs(flow - expected)[valid].max() < 0.01  # pixels
        # t+1's depth along the same rays, exactly (ray cast at the flow target: not an interpolation)
        sc = SceneBatch.stack([seq.scene])
        pix = torch.as_tensor(xy[valid.reshape(-1)], dtype=torch.float32)
        hits = cast_rays(sc, torch.as_tensor(T[t + 1 : t + 2]), torch.as_tensor(c.K)[None],
                         torch.tensor([0.1 * (t + 1)], dtype=torch.float64), H, W,
                         torch.zeros(pix.shape[0], dtype=torch.long), pix)
        rel = np.abs(hits.depth.numpy() - z[valid.reshape(-1)]) / z[valid.reshape(-1)]
        assert rel.max() < 1e-4
        # at pixel centres landing exactly on t+1 pixels, the written depth agrees as well
        d_next = np.load(out / "depth" / f"{t + 1:06d}.npy")
        ij = np.round(xy[valid.reshape(-1)]).astype(int)
        near_centre = np.abs(xy[valid.reshape(-1)] - ij).max(1) < 0.02
        if near_centre.any():
            rel_c = np.abs(d_next[ij[near_centre, 1], ij[near_centre, 0]] - z[valid.reshape(-1)][near_centre])
            assert (rel_c / z[valid.reshape(-1)][near_centre]).max() < 0.05


def _object_pose_numpy(spec, j: int, time_s: float) -> np.ndarray:
    """Independent re-derivation of an object's pose (scipy rotation vector)."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(spec.spin_axis[j] * spec.spin_rate[j] * time_s).as_matrix() @ spec.R0[j]
    T[:3, 3] = spec.t0[j] + spec.amp[j] * (np.sin(spec.omega[j] * time_s + spec.phase[j]) - np.sin(spec.phase[j]))
    return T


def test_geometric_flow_with_moving_objects() -> None:
    seq = SyntheticSequence(SequenceConfig(frames=2, width=W, height=H, seed=4, preset="hard"))
    assert seq.scene.dynamic.any()
    fr = next(seq.frames())
    assert fr.dynamic.any()
    c = seq.calibration
    pts = unproject(fr.depth, c.K).reshape(-1, 3)
    world = pts @ seq.T_world_cam[0, :3, :3].T + seq.T_world_cam[0, :3, 3]
    obj = fr.obj.reshape(-1)
    for j in np.unique(obj[obj > 0]):
        sel = obj == j
        M = _object_pose_numpy(seq.scene, j - 1, 0.1) @ np.linalg.inv(_object_pose_numpy(seq.scene, j - 1, 0.0))
        world[sel] = world[sel] @ M[:3, :3].T + M[:3, 3]
    T1 = np.linalg.inv(seq.T_world_cam[1])
    xy, _ = project(world @ T1[:3, :3].T + T1[:3, 3], c.K)
    grid = np.stack(np.meshgrid(np.arange(W), np.arange(H)), -1).reshape(-1, 2)
    expected = (xy - grid).reshape(H, W, 2)
    v = fr.flow_valid
    assert (v & fr.dynamic).sum() > 20
    assert np.abs(fr.flow - expected)[v].max() < 0.01
    # the moving pixels really move differently from the camera-only prediction
    cam_only = seq.T_world_cam
    static_world = pts @ cam_only[0, :3, :3].T + cam_only[0, :3, 3]
    xy_s, _ = project(static_world @ T1[:3, :3].T + T1[:3, 3], c.K)
    diff = np.abs(xy_s - xy).reshape(H, W, 2).max(-1)
    assert diff[v & fr.dynamic].max() > 0.05


def test_occlusion_agrees_with_left_right_consistency_of_ground_truth() -> None:
    # LR check with the right view's own ground-truth disparity (same renderer, right camera):
    # a left pixel is occluded when the right view sees something nearer at x - d.
    # Bound: at 64x48 at most 4 % of in-view pixels disagree, and at most 0.5 % lie more than a
    # pixel away from a surface edge of the right view (rounding x - d moves across edges).
    bad_total, bad_far, n_total = 0, 0, 0
    for seed in (1, 2, 3):
        fr = next(SyntheticSequence(SequenceConfig(frames=1, width=W, height=H, seed=seed)).frames())
        xs = np.clip(np.round(np.arange(W)[None, :] - fr.disp).astype(int), 0, W - 1)
        rows = np.arange(H)[:, None]
        lr_occ = fr.right_disp[rows, xs] > fr.disp + 0.5
        inview = ~fr.oov
        dis = inview & (lr_occ != fr.occ)
        bad_total += dis.sum()
        bad_far += (dis & ~_edges(fr.right_obj)[rows, xs]).sum()
        n_total += inview.sum()
        assert fr.occ.any()
        assert not (fr.occ & fr.oov).any()
    assert bad_total / n_total < 0.04
    assert bad_far / n_total < 0.005


def test_same_seed_same_bytes_and_different_seeds_differ(tmp_path: Path, static_seq) -> None:
    out, seq, frames = static_seq
    again = tmp_path / "again"
    write_sequence(again, SequenceConfig(frames=3, width=W, height=H, seed=11, preset="easy"), video=False)
    files = sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(again) for p in again.rglob("*") if p.is_file())
    for f in files:
        assert (out / f).read_bytes() == (again / f).read_bytes(), f
    other = next(SyntheticSequence(SequenceConfig(frames=1, width=W, height=H, seed=12)).frames())
    assert np.abs(other.disp - frames[0].disp).mean() > 0.5
    assert np.abs(other.left.astype(int) - frames[0].left).mean() > 10


def test_sequence_config_refuses_a_device_it_cannot_render_on() -> None:
    """A library caller's device='gpu' failed at render time with a long torch error."""
    from tcstereo_cli.synth.sequence import SequenceConfig

    with pytest.raises(ValueError, match=r"^unknown torch device 'gpu'$"):
        SequenceConfig(device="gpu")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match=r"^CUDA is not available on this machine$"):
            SequenceConfig(device="cuda")
