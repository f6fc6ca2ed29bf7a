"""Training data: --data parsing, TartanAir NED poses, folder sources, deterministic mixing."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from tcstereo_cli.errors import InputError
from tcstereo_cli.geometry.pose import relative_pose, transform_points
from tcstereo_cli.io.poses import ned_to_camera_pose, read_tartanair_poses
from tcstereo_cli.train.augment import AugmentConfig
from tcstereo_cli.train.data import (
    ClipSource,
    ClipStream,
    DataSpec,
    SequenceFolderSource,
    TartanAirSource,
    parse_data_spec,
)

NO_AUG = AugmentConfig(crop=(32, 48), rescale_prob=0.0, brightness=0.0, contrast=0.0, saturation=(1.0, 1.0),
                       hue=0.0, eraser_prob=0.0)


def test_parse_data_spec() -> None:
    specs = parse_data_spec("synth:3, /data/seqs ,tartanair:/d/tartan:0.5,/x:y/z")
    assert specs == [
        DataSpec("synth", None, 3.0),
        DataSpec("folder", Path("/data/seqs"), 1.0),
        DataSpec("tartanair", Path("/d/tartan"), 0.5),
        DataSpec("folder", Path("/x:y/z"), 1.0),
    ]
    with pytest.raises(ValueError, match="positive"):
        parse_data_spec("synth:0")
    with pytest.raises(ValueError, match="empty"):
        parse_data_spec("synth,,x")
    with pytest.raises(ValueError, match=r"'synth:abc': the weight of synth must be a number"):
        parse_data_spec("synth:abc")
    for kind in ("tartanair", "pool"):
        for text in (kind, f"{kind}:", f"{kind}::2"):
            with pytest.raises(ValueError, match=rf"'{kind}' needs a folder"):
                parse_data_spec(text)
    assert parse_data_spec("pool:runs/p:2") == [DataSpec("pool", Path("runs/p"), 2.0)]


def test_ned_pose_identity_and_forward_motion() -> None:
    # Camera at the origin looking north (body x): a point 5 m north is 5 m ahead (camera z);
    # a point 3 m up (NED z = -3) is 3 m up in the camera (y = -3, y points down).
    T0 = ned_to_camera_pose(np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))
    assert np.allclose(transform_points(np.linalg.inv(T0), np.array([5.0, 0.0, 0.0])), [0, 0, 5])
    assert np.allclose(transform_points(np.linalg.inv(T0), np.array([0.0, 0.0, -3.0])), [0, -3, 0])
    assert np.allclose(transform_points(np.linalg.inv(T0), np.array([0.0, 2.0, 0.0])), [2, 0, 0])  # east = right
    # Move 1 m north: a point 5 m ahead of camera 0 is 4 m ahead of camera 1.
    T1 = ned_to_camera_pose(np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 0.0, 1.0]))
    assert np.allclose(transform_points(relative_pose(T0, T1), np.array([0.0, 0.0, 5.0])), [0, 0, 4])


def test_ned_pose_yaw_turns_the_camera_east() -> None:
    s = np.sqrt(0.5)
    T = ned_to_camera_pose(np.zeros(3), np.array([0.0, 0.0, s, s]))  # +90 deg about NED z (down): north -> east
    assert np.allclose(transform_points(np.linalg.inv(T), np.array([0.0, 5.0, 0.0])), [0, 0, 5])  # east is ahead
    assert np.allclose(transform_points(np.linalg.inv(T), np.array([5.0, 0.0, 0.0])), [-5, 0, 0])  # north is left


def test_read_tartanair_poses_names_the_bad_line(tmp_path: Path) -> None:
    f = tmp_path / "pose_left.txt"
    f.write_text("0 0 0 0 0 0 1\n1 0 0 0 0 0 1 9\n")
    with pytest.raises(InputError, match="pose_left.txt line 2: expected 7"):
        read_tartanair_poses(f)
    f.write_text("0 0 0 0 0 0 1\n1 0 0 0 0 0 1\n")
    poses = read_tartanair_poses(f)
    assert poses.shape == (2, 4, 4) and np.allclose(poses[1][:3, 3], [1, 0, 0])


def _write_rgb(path: Path, img: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))


def _fake_tartanair(
    root: Path, name: str, n: int, depth_m: float, first: int = 0,
    sizes: dict[tuple[str, int], tuple[int, int]] | None = None,
) -> Path:
    """A TartanAir trajectory ``root/name`` of frames ``first .. first+n-1``, 640x480 unless
    ``sizes[(view, frame)]`` (view ``left``, ``right`` or ``depth``) gives another ``(H, W)``."""
    d = root / name
    rng = np.random.default_rng(0)
    size = lambda view, i: (sizes or {}).get((view, i), (480, 640))  # noqa: E731
    for i in range(first, first + n):
        for view, folder in (("left", "image_left"), ("right", "image_right")):
            img = rng.integers(0, 255, (*size(view, i), 3), dtype=np.uint8)
            _write_rgb(d / folder / f"{i:06d}_{view}.png", img)
        (d / "depth_left").mkdir(parents=True, exist_ok=True)
        np.save(d / "depth_left" / f"{i:06d}_left_depth.npy", np.full(size("depth", i), depth_m, dtype=np.float32))
    (d / "pose_left.txt").write_text("".join(f"{0.5 * i} 0 0 0 0 0 1\n" for i in range(n)))
    return d


def test_tartanair_source_disparity_poses_and_test_split(tmp_path: Path) -> None:
    _fake_tartanair(tmp_path, "office/Easy/P001", 3, depth_m=4.0)
    _fake_tartanair(tmp_path, "office/Easy/P006", 3, depth_m=8.0)  # test split: excluded
    src = TartanAirSource(tmp_path, frames=2, augment=NO_AUG)
    assert len(src.sequences) == 1
    batch = src.sample(2, np.random.default_rng(0))
    assert batch["left"].shape == (2, 2, 3, 32, 48)
    assert torch.allclose(batch["disp"], torch.full_like(batch["disp"], 80.0 / 4.0))  # 320 * 0.25 / 4 m
    assert bool(batch["valid"].all())
    T01 = relative_pose(batch["T_world_cam"][0, 0].numpy(), batch["T_world_cam"][0, 1].numpy())
    assert np.allclose(T01[:3, 3], [0, 0, -0.5])  # moved 0.5 m forward: points come 0.5 m closer
    assert batch["K"][0, 0, 0] == 320.0 and batch["baseline"].tolist() == [0.25, 0.25]
    with pytest.raises(InputError, match="no TartanAir trajectory"):
        TartanAirSource(tmp_path / "office" / "Easy" / "P006", frames=2, augment=NO_AUG)


def test_tartanair_refuses_a_first_frame_that_is_not_640x480_when_scanning(tmp_path: Path) -> None:
    # K (fx = 320, cx = 320, cy = 240) and disparity 80 / depth hold for 640x480 only: no silent rescaling.
    for view, name in (("left", "image_left/000000_left.png"), ("right", "image_right/000000_right.png"),
                       ("depth", "depth_left/000000_left_depth.npy")):
        root = tmp_path / view
        _fake_tartanair(root, "office/Easy/P001", 3, depth_m=4.0, sizes={(view, 0): (240, 320)})
        with pytest.raises(InputError, match=rf"P001/{name}: TartanAir frames are 640x480 \(width x height\), "
                                             r"this one is 320x240 \(frame 000000\)$"):
            TartanAirSource(root, frames=2, augment=NO_AUG)


def test_tartanair_size_change_mid_trajectory_is_an_input_error_naming_file_and_frame(tmp_path: Path) -> None:
    # frames 000005..000007; 000007 is 320x240 in every view (formerly a np.stack ValueError when drawn)
    small_all = {(view, 7): (240, 320) for view in ("left", "right", "depth")}
    _fake_tartanair(tmp_path / "a", "office/Easy/P001", 3, depth_m=4.0, first=5, sizes=small_all)
    src = TartanAirSource(tmp_path / "a", frames=3, augment=NO_AUG)  # only the first frame is checked up front
    with pytest.raises(InputError, match=r"P001/image_left/000007_left.png: TartanAir frames are 640x480 "
                                         r"\(width x height\), this one is 320x240 \(frame 000007\)$"):
        src.sample(1, np.random.default_rng(0))
    # only the right image of one frame differs: it is the one named
    _fake_tartanair(tmp_path / "b", "office/Easy/P001", 3, depth_m=4.0, sizes={("right", 1): (240, 320)})
    src = TartanAirSource(tmp_path / "b", frames=3, augment=NO_AUG)
    with pytest.raises(InputError, match=r"image_right/000001_right.png: TartanAir frames are 640x480 "
                                         r".*\(frame 000001\)$"):
        src.sample(1, np.random.default_rng(0))


def test_tartanair_names_the_frame_that_lacks_a_file(tmp_path: Path) -> None:
    def fresh(case: str) -> Path:
        return _fake_tartanair(tmp_path / case, "office/Easy/P001", 4, depth_m=4.0)

    d = fresh("depth")
    (d / "depth_left" / "000002_left_depth.npy").unlink()
    with pytest.raises(InputError, match=r"P001: frame 000002 has no depth "
                                         r"\(depth_left/000002_left_depth.npy not found\)$"):
        TartanAirSource(tmp_path / "depth", frames=2, augment=NO_AUG)
    d = fresh("right")
    (d / "image_right" / "000001_right.png").unlink()
    with pytest.raises(InputError, match=r"P001: frame 000001 has no right image \(image_right/000001_right.png not"):
        TartanAirSource(tmp_path / "right", frames=2, augment=NO_AUG)
    d = fresh("left")
    (d / "image_left" / "000003_left.png").unlink()
    with pytest.raises(InputError, match=r"P001: frame 000003 has no left image \(image_left/000003_left.png not"):
        TartanAirSource(tmp_path / "left", frames=2, augment=NO_AUG)
    # frame 000002 gone from every folder and from the poses: the counts agree, but clips would jump
    d = fresh("gap")
    for f in ("image_left/000002_left.png", "image_right/000002_right.png", "depth_left/000002_left_depth.npy"):
        (d / f).unlink()
    (d / "pose_left.txt").write_text("0 0 0 0 0 0 1\n0.5 0 0 0 0 0 1\n1.5 0 0 0 0 0 1\n")
    with pytest.raises(InputError, match=r"P001: frame 000002 is missing "
                                         r"\(the frame numbers jump from 000001 to 000003\)"):
        TartanAirSource(tmp_path / "gap", frames=2, augment=NO_AUG)
    d = fresh("poses")
    (d / "pose_left.txt").write_text("0 0 0 0 0 0 1\n0.5 0 0 0 0 0 1\n1 0 0 0 0 0 1\n")
    with pytest.raises(InputError, match=r"P001/pose_left.txt: 3 poses for 4 frames \(000000 to 000003\)"):
        TartanAirSource(tmp_path / "poses", frames=2, augment=NO_AUG)
    d = fresh("name")
    _write_rgb(d / "image_left" / "extra.png", np.zeros((480, 640, 3), dtype=np.uint8))
    with pytest.raises(InputError, match=r"image_left/extra.png: not a TartanAir frame file name "
                                         r"\(expected NNNNNN_left.png\)"):
        TartanAirSource(tmp_path / "name", frames=2, augment=NO_AUG)


#: ``(H, W)`` of the frames of :func:`_fake_sequence`: at least the tests' 32x64 crop
SEQ_SIZE = (36, 66)


def _fake_sequence(d: Path, n: int) -> None:
    """A sequence in our layout of ``n`` frames of :data:`SEQ_SIZE`, disparity ``3 + i`` in frame ``i``."""
    from tcstereo_cli.geometry.camera import StereoCalibration
    from tcstereo_cli.io.calib import write_calibration_json
    from tcstereo_cli.io.poses import Trajectory, write_tum

    rng = np.random.default_rng(1)
    for i in range(n):
        img = rng.integers(0, 255, (*SEQ_SIZE, 3), dtype=np.uint8)
        _write_rgb(d / "left" / f"{i:06d}.png", img)
        _write_rgb(d / "right" / f"{i:06d}.png", img)
        (d / "disp").mkdir(parents=True, exist_ok=True)
        np.save(d / "disp" / f"{i:06d}.npy", np.full(SEQ_SIZE, 3.0 + i, dtype=np.float32))
    write_calibration_json(d / "calib.json", StereoCalibration(40.0, 40.0, 32.5, 17.5, 0.1))
    T = np.repeat(np.eye(4)[None], n, axis=0)
    T[:, 2, 3] = np.arange(n) * 0.1
    write_tum(d / "poses_tum.txt", Trajectory(T))


def test_sequence_folder_source_reads_clips_and_shifts_k(tmp_path: Path) -> None:
    _fake_sequence(tmp_path / "a", 4)
    src = SequenceFolderSource(tmp_path, frames=3, augment=NO_AUG)
    batch = src.sample(3, np.random.default_rng(5))
    assert batch["left"].shape == (3, 3, 3, 32, 48)
    for b in range(3):  # consecutive frames: disparity 3+i for frame i, poses follow
        d = batch["disp"][b, :, 0, 0, 0]
        start = int(d[0]) - 3
        assert d.tolist() == [3.0 + start, 4.0 + start, 5.0 + start]
        assert np.allclose(batch["T_world_cam"][b, :, 2, 3].numpy(), 0.1 * np.arange(start, start + 3))
        K = batch["K"][b]
        # the 32x48 crop of a 36x66 image: cx, cy shifted by the crop offset (at most 18 and 4)
        assert 32.5 - 18 <= float(K[0, 2]) <= 32.5 and 17.5 - 4 <= float(K[1, 2]) <= 17.5
    with pytest.raises(InputError, match="at least 5 frames"):
        SequenceFolderSource(tmp_path / "a", frames=5, augment=NO_AUG)


def test_short_sequences_are_left_out_with_a_note_and_none_left_is_refused(tmp_path: Path) -> None:
    for name, n in (("a", 4), ("b", 1), ("c", 2)):
        _fake_sequence(tmp_path / name, n)
    with pytest.raises(InputError, match=rf"^{tmp_path}: no sequence has at least 5 frames \(--frames\); "
                                         rf"the longest of its 3, {tmp_path / 'a'}, has 4$"):
        SequenceFolderSource(tmp_path, frames=5, augment=NO_AUG)
    src = SequenceFolderSource(tmp_path, frames=3, augment=NO_AUG)
    assert len(src.sequences) == 1
    assert getattr(src, "notes", None) == (f"{tmp_path}: 2 of 3 sequences have fewer than 3 frames (--frames) and "
                                           f"are left out, the first {tmp_path / 'b'} (1 frame)",)
    assert SequenceFolderSource(tmp_path, frames=1, augment=NO_AUG).notes == ()
    # TartanAir trajectories follow the same rule
    _fake_tartanair(tmp_path / "t", "office/Easy/P001", 3, depth_m=4.0)
    _fake_tartanair(tmp_path / "t", "office/Easy/P002", 1, depth_m=4.0)
    tartan = TartanAirSource(tmp_path / "t", frames=2, augment=NO_AUG)
    assert getattr(tartan, "notes", None) == (
        f"tartanair:{tmp_path / 't'}: 1 of 2 sequences has fewer than 2 frames (--frames) and is left out, "
        f"the first {tmp_path / 't' / 'office/Easy/P002'} (1 frame)",
    )


def test_every_source_of_stored_frames_refuses_a_crop_larger_than_its_frames(tmp_path: Path) -> None:
    from tcstereo_cli.train.data import build_sources

    _fake_sequence(tmp_path / "seq", 2)  # 36x66 frames
    with pytest.raises(InputError, match=rf"^{tmp_path / 'seq'}: frames of 36x66 \(HxW\) are smaller than --crop "
                                         r"64x64 \(HxW\); the largest --crop that fits them is 32x64 \(HxW\)$"):
        build_sources(parse_data_spec(str(tmp_path / "seq")), 2, (64, 64))
    traj = _fake_tartanair(tmp_path / "t", "office/Easy/P001", 2, depth_m=4.0)
    with pytest.raises(InputError, match=rf"^{traj}: frames of 480x640 \(HxW\) are smaller than --crop 512x640 "
                                         r"\(HxW\); the largest --crop that fits them is 480x640 \(HxW\)$"):
        build_sources(parse_data_spec(f"tartanair:{tmp_path / 't'}"), 2, (512, 640))
    # frames of the crop's size or larger are taken; generated clips are rendered at the crop
    assert build_sources(parse_data_spec(f"tartanair:{tmp_path / 't'}"), 2, (480, 640))[0].sample(
        1, np.random.default_rng(0))["left"].shape[-2:] == (480, 640)
    assert build_sources(parse_data_spec("synth"), 1, (64, 96))[0].sample(
        1, np.random.default_rng(0))["left"].shape[-2:] == (64, 96)
    from tcstereo_cli.train.data import check_crop_fits

    with pytest.raises(InputError, match=r"^x: frames of 20x40 \(HxW\) are smaller than --crop 32x32 \(HxW\); no "
                                         r"--crop fits them: --crop takes multiples of 32$"):
        check_crop_fits("x", (20, 40), (32, 32))


def test_sequence_folder_source_size_change_is_an_input_error(tmp_path: Path) -> None:
    _fake_sequence(tmp_path / "a", 3)
    for view in ("left", "right"):  # frame 1 smaller in both views (formerly a np.stack ValueError)
        _write_rgb(tmp_path / "a" / view / "000001.png", np.zeros((34, 48, 3), dtype=np.uint8))
    np.save(tmp_path / "a" / "disp" / "000001.npy", np.ones((34, 48), dtype=np.float32))
    src = SequenceFolderSource(tmp_path, frames=3, augment=NO_AUG)
    with pytest.raises(InputError, match=r"left/000001.png: 48x34 \(width x height\), but the clip's first left "
                                         r"image is 66x36 \(frame 1\)$"):
        src.sample(1, np.random.default_rng(0))


class _ConstSource(ClipSource):
    def __init__(self, value: float) -> None:
        self.name = f"const{value}"
        self.value = value

    def sample(self, n: int, rng: np.random.Generator) -> dict:
        noise = float(rng.random())
        return {
            "left": torch.full((n, 2, 3, 4, 4), self.value + noise),
            "right": torch.zeros(n, 2, 3, 4, 4),
            "disp": torch.ones(n, 2, 1, 4, 4),
            "valid": torch.ones(n, 2, 1, 4, 4, dtype=torch.bool),
            "T_world_cam": torch.eye(4, dtype=torch.float64).repeat(n, 2, 1, 1),
            "K": torch.eye(3, dtype=torch.float64).repeat(n, 1, 1),
            "baseline": torch.ones(n, dtype=torch.float64),
        }


def test_clip_stream_is_a_function_of_step_and_mixes_by_weight() -> None:
    stream = ClipStream([_ConstSource(0.0), _ConstSource(100.0)], [1.0, 3.0], batch=8, seed=11)
    a, b, c = stream.batch_at(5), stream.batch_at(5), stream.batch_at(6)
    assert torch.equal(a["left"], b["left"]) and not torch.equal(a["left"], c["left"])
    other_rank = ClipStream([_ConstSource(0.0), _ConstSource(100.0)], [1.0, 3.0], batch=8, seed=11, rank=1)
    assert not torch.equal(other_rank.batch_at(5)["left"], a["left"])
    from_second = sum(int((stream.batch_at(s)["left"][:, 0, 0, 0, 0] >= 100).sum()) for s in range(50))
    assert 0.65 < from_second / 400 < 0.85  # weight 3 of 4
    with pytest.raises(ValueError, match="positive"):
        ClipStream([_ConstSource(0.0)], [0.0], batch=1, seed=0)


def test_synth_source_renders_clips_at_the_crop_size() -> None:
    from tcstereo_cli.train.data import SynthSource

    batch = SynthSource(frames=2, crop=(32, 48), preset="easy").sample(1, np.random.default_rng(0))
    assert batch["left"].shape == (1, 2, 3, 32, 48) and batch["left"].dtype == torch.float32
    assert batch["K"].dtype == torch.float64 and batch["T_world_cam"].shape == (1, 2, 4, 4)
    assert float(batch["left"].min()) >= 0 and float(batch["left"].max()) <= 255
    assert bool(batch["valid"].any()) and bool((batch["disp"][batch["valid"]] > 0).all())


def _global_rng_states() -> dict:
    """Every global RNG state a training state file stores (Python, numpy, torch, CUDA)."""
    import random

    out = {"python": random.getstate(), "numpy": np.random.get_state(legacy=False), "torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        out["cuda"] = torch.cuda.get_rng_state_all()
    return out


def _same_states(a: dict, b: dict) -> bool:
    if a.keys() != b.keys() or a["python"] != b["python"] or not torch.equal(a["torch"], b["torch"]):
        return False
    na, nb = a["numpy"], b["numpy"]
    if na["bit_generator"] != nb["bit_generator"] or na["has_gauss"] != nb["has_gauss"] or na["gauss"] != nb["gauss"]:
        return False
    if not all(np.array_equal(na["state"][k], nb["state"][k]) for k in na["state"]):
        return False
    return all(torch.equal(x, y) for x, y in zip(a.get("cuda", []), b.get("cuda", [])))


def test_making_a_batch_leaves_the_global_rngs_alone(tmp_path: Path) -> None:
    """The training loop saves the *current* RNG states when a batch cannot be made (for the
    exact resume of the last completed step); that holds only while ``ClipStream.batch_at``
    draws from generators of its own and never from Python's, numpy's, torch's or CUDA's."""
    import random

    from tcstereo_cli.train.data import SynthSource

    _fake_sequence(tmp_path / "s", 4)
    folder = SequenceFolderSource(tmp_path / "s", frames=2, augment=AugmentConfig(crop=(32, 48)))  # all augmentation
    synth = SynthSource(frames=2, crop=(32, 48), preset="mix", augment=AugmentConfig())
    random.seed(1)
    np.random.seed(2)
    torch.manual_seed(3)
    for sources, weights in (([folder], [1.0]), ([synth], [1.0]), ([folder, synth], [1.0, 1.0])):
        stream = ClipStream(sources, weights, batch=2, seed=5)
        for step in range(3):
            before = _global_rng_states()
            stream.batch_at(step)
            assert _same_states(before, _global_rng_states()), f"batch_at({step}) moved a global RNG ({sources})"
    # the check itself sees a draw from any of them
    for draw in (random.random, np.random.random, lambda: torch.rand(1)):
        before = _global_rng_states()
        draw()
        assert not _same_states(before, _global_rng_states())
