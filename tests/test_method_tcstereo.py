"""The full compat test vector through our predictor and through ``tcstereo run``.

The official network (preset ``official``, weights by SPEC section 7's rule) runs the
vector's three frames as a stream. Frame 0 is compared with the reference at SPEC section
7's tolerances. Frames 1 and 2 are compared with the same network called directly, frame
after frame with its own state handed on as the reference hands it on: how close that
chain is to the reference's chain depends on the CPU's rounding, amplified by the warp
(see ``test_tcstereo_vector.py``, which checks each frame against the reference from the
reference's state), while any difference from it here is the stream plumbing's (state,
poses, padding, files). The vector's poses are world->camera; our code takes
camera->world, so they are inverted. The vector was made with 2 intra-op threads, so the
comparisons run with 2 threads.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
import torch


@pytest.fixture()
def two_threads():
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    yield
    torch.set_num_threads(before)


def _poses_T_world_cam(vector: dict) -> torch.Tensor:
    """``[3, 1, 4, 4]`` float64 camera->world from the vector's world->camera poses."""
    return torch.linalg.inv(vector["input/T_world_to_cam"].double())


@pytest.fixture(scope="module")
def chained(compat_vector, official_model) -> list[torch.Tensor]:
    """``[1, 1, 96, 160]`` disparity of each frame: the network called directly, frame
    ``k > 0`` with its own outputs of frame ``k - 1`` (as a stream runs it), 2 threads."""
    from tcstereo_cli.geometry.warp import invert_rigid
    from tcstereo_cli.model.tcstereo import TemporalInput

    before = torch.get_num_threads()
    torch.set_num_threads(2)
    T_world_cam = _poses_T_world_cam(compat_vector)
    disps, prev = [], None
    try:
        for k in range(compat_vector["n_frames"]):
            temporal = None
            if prev is not None:  # the relative pose as the predictor makes it (float64, then float32)
                T_cur_prev = (invert_rigid(T_world_cam[k]) @ T_world_cam[k - 1]).float()
                temporal = TemporalInput(prev.disp_q, prev.net_list, prev.fmap1, T_cur_prev,
                                         compat_vector["input/K"], compat_vector["input/baseline"])
            left, right = compat_vector["input/left"][k], compat_vector["input/right"][k]
            with torch.no_grad():
                prev = official_model(left, right, temporal, iters=5)
            disps.append(prev.disp)
    finally:
        torch.set_num_threads(before)
    return disps


def _check_frame(k: int, disp: torch.Tensor, vector: dict, chained: list[torch.Tensor]) -> None:
    if k == 0:
        err = (disp - vector["frame0/disp"].reshape(disp.shape)).abs().max().item()
        assert err <= 1e-3, f"frame 0: disp max |d| from the reference {err:.3g}"
    err = (disp - chained[k].reshape(disp.shape)).abs().max().item()
    assert err <= 1e-4, f"frame {k}: disp max |d| from the chained network {err:.3g}"


def test_vector_through_predictor(compat_vector, official_state, chained, two_threads):
    from tcstereo_cli.model.predictor import Predictor
    from tcstereo_cli.model.registry import get_config
    from tcstereo_cli.model.tcstereo import TCStereo

    model = TCStereo(get_config("official"))
    model.load_state_dict(official_state)
    model.eval()
    predictor = Predictor(model, iters=5, precision="fp32", device="cpu")
    poses = _poses_T_world_cam(compat_vector)
    state = predictor.init_state()
    for k in range(compat_vector["n_frames"]):
        pred, state = predictor.step(
            compat_vector["input/left"][k], compat_vector["input/right"][k], state,
            compat_vector["input/K"], compat_vector["input/baseline"], poses[k],
        )
        ref = f"frame{k}/"
        assert pred.disparity.shape == (1, 1, 96, 160)
        assert pred.temporal == (k > 0) and not pred.fell_back
        _check_frame(k, pred.disparity, compat_vector, chained)
        if k == 0:
            assert (pred.disp_q + compat_vector[ref + "flow_q"]).abs().max().item() <= 5e-4
            assert (state.fmap1 - compat_vector[ref + "fmap1"]).abs().max().item() <= 1e-4
            for level in range(3):
                diff = (state.net_list[level] - compat_vector[f"{ref}net_list/{level}"]).abs().max().item()
                assert diff <= 2e-4, f"frame {k} hidden state {level}: {diff:.3g}"
        if k > 0:
            assert pred.coverage == pytest.approx(compat_vector[ref + "warped_mask"].mean().item(), abs=1e-6)
    assert state.frame_index == 3 and state.fallbacks == 0


def test_vector_through_the_cli(compat_vector, official_state, chained, tmp_path, two_threads):
    import imageio.v3 as iio
    from click.testing import CliRunner

    from tcstereo_cli.cli.main import cli
    from tcstereo_cli.io.poses import Trajectory, write_kitti
    from tcstereo_cli.model.weights import ours_to_official

    n = compat_vector["n_frames"]
    for side in ("left", "right"):
        folder = tmp_path / side
        folder.mkdir()
        for k in range(n):
            img = compat_vector[f"input/{side}"][k, 0].permute(1, 2, 0).numpy()
            assert np.array_equal(img, np.round(img)) and img.min() >= 0 and img.max() <= 255
            iio.imwrite(folder / f"{k:06d}.png", img.astype(np.uint8))
    write_kitti(tmp_path / "poses.txt", Trajectory(_poses_T_world_cam(compat_vector)[:, 0].numpy()))
    K = compat_vector["input/K"][0].double()
    calib = {"fx": K[0, 0].item(), "fy": K[1, 1].item(), "cx": K[0, 2].item(), "cy": K[1, 2].item(),
             "baseline": compat_vector["input/baseline"][0].item()}
    (tmp_path / "calib.json").write_text(json.dumps(calib))
    weights = tmp_path / "tcstereo_official.pth"
    torch.save({"model": {ours_to_official(k): v for k, v in official_state.items()}}, weights)

    out = tmp_path / "out"
    result = CliRunner().invoke(cli, [
        "run", str(tmp_path / "left"), str(tmp_path / "right"), "-o", str(out),
        "--calib", str(tmp_path / "calib.json"), "--poses", str(tmp_path / "poses.txt"),
        "--method", "tcstereo", "--weights", str(weights), "--preset", "official",
        "--precision", "fp32", "--format", "npy", "--no-video", "--quiet",
        "--net-scale", "1",  # the reference runs at the input size (auto does too for official)
    ])
    assert result.exit_code == 0, result.output
    for k in range(n):
        disp = torch.from_numpy(np.load(out / "disp" / f"{k:06d}.npy"))
        assert disp.shape == (96, 160) and disp.dtype == torch.float32
        _check_frame(k, disp, compat_vector, chained)
    run = json.loads((out / "run.json").read_text())
    assert run["complete"] is True
    assert [rec["info"]["temporal"] for rec in run["per_frame"]] == [False, True, True]


def test_create_without_weights_says_what_to_do(monkeypatch, tmp_path):
    from tcstereo_cli.errors import CheckpointError
    from tcstereo_cli.methods import tcstereo

    monkeypatch.setattr(tcstereo, "DEFAULT_WEIGHTS", tmp_path / "absent.pt")
    assert tcstereo.has_default_weights() is False
    assert tcstereo.describe_default_weights() is None
    with pytest.raises(CheckpointError, match="--weights.*--method sgbm"):
        tcstereo.create()
    with pytest.raises(CheckpointError, match="not found"):
        tcstereo.create(weights=tmp_path / "missing.pth")
    (tmp_path / "notes.pt").write_text("hello")
    with pytest.raises(CheckpointError, match=r"notes\.pt: not a PyTorch checkpoint \(\.pt / \.pth\)$"):
        tcstereo.create(weights=tmp_path / "notes.pt")


# ---------------------------------------------------------------- adapter on a tiny network

TINY_CONFIG = dict(
    hidden_dims=(16, 16, 16), encoder_dims=(16, 16, 16), feature_dim=32,
    motion_dim=16, grad_context_dim=8, completion_dim=8,
)


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory) -> tuple[Path, str]:
    from tcstereo_cli.model.config import ModelConfig
    from tcstereo_cli.model.tcstereo import TCStereo
    from tcstereo_cli.model.weights import save_checkpoint

    torch.manual_seed(0)
    model = TCStereo(ModelConfig(**TINY_CONFIG))
    path = tmp_path_factory.mktemp("ckpt") / "tiny.pt"
    extra = {"steps": 7, "recipe": {"command": "tcstereo train --preset tiny-test --steps 7"}}
    digest = save_checkpoint(path, model, preset="tiny-test", extra=extra)
    return path, digest


def _frames(n: int = 2) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(0)
    base = rng.integers(0, 256, size=(32, 48 + 2 * n, 3), dtype=np.uint8)
    out = []
    for k in range(n):
        left = np.ascontiguousarray(base[:, 2 * k : 2 * k + 48])
        right = np.roll(left, -3, axis=1)
        T = np.eye(4)
        T[0, 3] = 0.01 * k
        out.append((left, right, T))
    return out


def test_adapter_steps_numpy_frames_like_the_predictor(tiny_checkpoint):
    from tcstereo_cli.geometry.camera import StereoCalibration
    from tcstereo_cli.methods.registry import MethodOutput
    from tcstereo_cli.methods.tcstereo import create

    path, digest = tiny_checkpoint
    method = create(weights=path, iters=1, precision="fp32", device="cpu", net_scale=1)
    desc = method.describe()
    assert desc["name"] == "tcstereo" and desc["weights"]["sha256"] == digest
    assert desc["weights"]["preset"] == "tiny-test" and desc["iters"] == 1 and desc["precision"] == "fp32"
    assert method.temporal is True
    calib = StereoCalibration(40.0, 40.0, 23.5, 15.5, 0.2)

    state = method.init_state()
    p_state = method.predictor.init_state()
    for k, (left, right, T) in enumerate(_frames()):
        out, state = method.step(left, right, state, calib, T)
        assert isinstance(out, MethodOutput)
        assert out.disparity.shape == (32, 48) and out.disparity.dtype == np.float32
        assert out.info["temporal"] == (k > 0) and out.info["fallback"] is False
        # Same numbers as the predictor driven with tensors directly.
        to_t = lambda a: torch.from_numpy(a).permute(2, 0, 1)[None].float()  # noqa: E731
        pred, p_state = method.predictor.step(
            to_t(left), to_t(right), p_state, torch.from_numpy(calib.K).float()[None],
            torch.tensor([0.2]), torch.from_numpy(T)[None],
        )
        assert np.array_equal(out.disparity, pred.disparity[0, 0].numpy())


def test_our_checkpoint_in_torchs_legacy_format_is_read_as_ours(tiny_checkpoint, tmp_path):
    """A checkpoint of ours that torch.save wrote in its legacy (non-zip) format cannot be memory-
    mapped: it was taken for the authors' weights (preset official) and refused as not fitting."""
    from tcstereo_cli.methods.tcstereo import describe_weights, create

    path, digest = tiny_checkpoint
    legacy = tmp_path / "legacy.pt"
    torch.save(torch.load(path, weights_only=True), legacy, _use_new_zipfile_serialization=False)
    method = create(weights=legacy, iters=1, precision="fp32", device="cpu", net_scale=1)
    assert method.describe()["weights"]["preset"] == "tiny-test" and method.describe()["weights"]["sha256"] == digest
    assert describe_weights(legacy)["preset"] == "tiny-test"


def test_a_fresh_state_makes_the_same_disparity_with_or_without_the_pose(tiny_checkpoint):
    """A frame run from a fresh state while the pose file is in doubt gets its pose (for the next
    frame to warp from) and a resumed run's replay gives it none: both must give the same disparity,
    and only the frame with the pose lets the next one be temporal."""
    from tcstereo_cli.geometry.camera import StereoCalibration
    from tcstereo_cli.methods.tcstereo import create

    method = create(weights=tiny_checkpoint[0], iters=1, precision="fp32", device="cpu", net_scale=1)
    calib = StereoCalibration(40.0, 40.0, 23.5, 15.5, 0.2)
    (l0, r0, T0), (l1, r1, T1) = _frames(2)
    with_pose, state = method.step(l0, r0, method.init_state(), calib, T0)
    without, bare = method.step(l0, r0, method.init_state(), calib, None)
    assert np.array_equal(with_pose.disparity, without.disparity)
    assert method.step(l1, r1, state, calib, T1)[0].info["temporal"] is True
    assert method.step(l1, r1, bare, calib, T1)[0].info["temporal"] is False


def test_adapter_refuses_images_it_would_misread_and_a_size_change_mid_stream(tiny_checkpoint):
    """Float images in [0, 1], 16-bit ones, lists and tensors were matched as if 0..255 (or failed
    deep in OpenCV); a new frame size mid-stream is named in the frames' own pixels."""
    from tcstereo_cli.methods.tcstereo import create

    method = create(weights=tiny_checkpoint[0], iters=1, precision="fp32", device="cpu", net_scale=2)
    (left, right, _), = _frames(1)
    for bad, what in ((left.astype(np.float32) / 255, r"\[32, 48, 3\] float32"),
                      (left.astype(np.uint16) * 257, "uint16"), (left.tolist(), "got list"),
                      (torch.from_numpy(left), "got Tensor")):
        with pytest.raises(ValueError, match=f"tcstereo: left must be .*{what}"):
            method.step(bad, right, method.init_state(), None, None)
    _, state = method.step(left, right, method.init_state(), None, None)
    with pytest.raises(ValueError, match=r"tcstereo: frames of 40x32 \(the network sees 80x64\) after frames the "
                                         r"network saw at 96x64; start a new stream"):
        method.step(left[:, :40].copy(), right[:, :40].copy(), state, None, None)


def test_adapter_runs_the_network_at_net_scale_and_returns_frame_pixels(tiny_checkpoint):
    from tcstereo_cli.geometry.camera import StereoCalibration
    from tcstereo_cli.methods.tcstereo import create
    from tcstereo_cli.resize import resize_disparity, resize_image

    method = create(weights=tiny_checkpoint[0], iters=1, precision="fp32", device="cpu", net_scale=2)
    assert method.describe()["net_scale"] == 2.0
    calib = StereoCalibration(40.0, 40.0, 23.5, 15.5, 0.2)
    # Images doubled to 96x64; pixel centres map x -> 2x + 0.5, so cx -> 47.5, fx -> 80.
    big = StereoCalibration(80.0, 80.0, 47.5, 31.5, 0.2)
    assert calib.scaled(2.0) == big
    state, p_state = method.init_state(), method.predictor.init_state()
    to_t = lambda a: torch.from_numpy(a).permute(2, 0, 1)[None].float()  # noqa: E731
    for k, (left, right, T) in enumerate(_frames()):
        out, state = method.step(left, right, state, calib, T)
        assert out.disparity.shape == (32, 48) and out.info["temporal"] == (k > 0)
        pred, p_state = method.predictor.step(
            to_t(resize_image(left, (64, 96))), to_t(resize_image(right, (64, 96))), p_state,
            torch.from_numpy(big.K).float()[None], torch.tensor([0.2]), torch.from_numpy(T)[None],
        )
        assert pred.disparity.shape == (1, 1, 64, 96)
        # Back at the frame size, in its pixels: the 2x2 mean of the network's map, halved.
        d = pred.disparity[0, 0].numpy()
        assert np.allclose(out.disparity, resize_disparity(d, (32, 48)), atol=1e-5)
        assert np.allclose(out.disparity, d.reshape(32, 2, 48, 2).mean(axis=(1, 3)) / 2, atol=1e-5)


def test_auto_net_scale_resizes_towards_the_presets_width():
    from tcstereo_cli.methods import tcstereo
    from tcstereo_cli.methods.tcstereo import network_scale

    assert network_scale("auto", 320, 640) == 2.0  # fast at 320 px: 40 grid cells -> 80
    assert network_scale("auto", 480, 640) == pytest.approx(4 / 3)
    assert network_scale("auto", 640, 640) == 1.0
    assert network_scale("auto", 1280, 640) == 0.5 and network_scale("auto", 960, 640) == pytest.approx(2 / 3)
    assert network_scale("auto", 64, 640) == 2.0 and network_scale("auto", 1920, 640) == 0.5  # clipped
    # wider than 1920 px: at most 960 px for the network
    assert network_scale("auto", 2560, 640) == 0.375 and network_scale("auto", 3840, 640) == 0.25
    assert network_scale("auto", 320, None) == 1.0  # a preset without a measured width runs as it is
    assert network_scale(0.5, 320, 640) == 0.5 and network_scale(3.0, 320, None) == 3.0  # explicit: as given
    assert tcstereo._preset_net_width("fast") == 640
    assert tcstereo._preset_net_width("official") is None and tcstereo._preset_net_width("tiny-test") is None


def test_bad_net_scale_is_a_one_line_error(tiny_checkpoint, stereo_sequence, tmp_path):
    from click.testing import CliRunner

    from tcstereo_cli.cli.main import cli
    from tcstereo_cli.errors import InputError
    from tcstereo_cli.methods.tcstereo import create

    for bad in (0, -1, "x", float("inf"), float("nan")):
        with pytest.raises(InputError, match="--net-scale: expected 'auto' or a factor > 0"):
            create(weights=tiny_checkpoint[0], net_scale=bad)
    out = tmp_path / "out"
    result = CliRunner().invoke(cli, [
        "run", str(stereo_sequence.left), str(stereo_sequence.right), "-o", str(out),
        "--method", "tcstereo", "--weights", str(tiny_checkpoint[0]), "--net-scale", "zero", "--quiet",
    ])
    assert result.exit_code == 2  # a bad option value, found when the option is parsed
    assert result.output.strip() == ("Error: Invalid value for '--net-scale': expected 'auto' or a factor > 0, "
                                     "got 'zero' (see 'cli run --help')")  # CliRunner names the program 'cli'
    assert not out.exists()


def test_run_reports_the_network_size(tiny_checkpoint, stereo_sequence, tmp_path):
    from click.testing import CliRunner

    from tcstereo_cli.cli.main import cli

    seq = stereo_sequence  # 64x48 frames
    for factor, size, line in (("2", [96, 128], "network:   128x96 (frames 64x48 resized by --net-scale"),
                               ("1", [48, 64], None)):
        out = tmp_path / f"out{factor}"
        result = CliRunner().invoke(cli, [
            "run", str(seq.left), str(seq.right), "-o", str(out), "--calib", str(seq.calib), "--poses",
            str(seq.poses_tum), "--method", "tcstereo", "--weights", str(tiny_checkpoint[0]), "--iters", "1",
            "--net-scale", factor, "--format", "npy", "--no-video", "--quiet",
        ])
        assert result.exit_code == 0, result.output
        run = json.loads((out / "run.json").read_text())
        assert run["settings"]["method"]["network_size"] == size
        assert np.load(out / "disp" / "000000.npy").shape == (48, 64)  # outputs stay at the frame size
        if line is None:
            assert "network:" not in result.output
        else:
            assert line in result.output


def test_a_network_without_the_temporal_path_is_run_and_resumed_as_per_frame(stereo_sequence, tmp_path,
                                                                           monkeypatch):
    """Weights of a config with ``temporal=False`` (as the RAFT-Stereo baseline and the ablations):
    every frame is recorded as run on its own, the poses given are said to be unused (naming the
    network, not a --single-frame nobody passed), and a resume redoes only the missing frame."""
    from click.testing import CliRunner

    from tcstereo_cli.cli.main import cli
    from tcstereo_cli.model.config import ModelConfig
    from tcstereo_cli.model.tcstereo import TCStereo
    from tcstereo_cli.model.weights import save_checkpoint

    torch.manual_seed(0)
    weights = tmp_path / "plain.pt"
    save_checkpoint(weights, TCStereo(ModelConfig(**TINY_CONFIG, temporal=False)), preset="tiny-plain")
    seq, out = stereo_sequence, tmp_path / "out"
    args = ["run", str(seq.left), str(seq.right), "-o", str(out), "--calib", str(seq.calib), "--poses",
            str(seq.poses_tum), "--method", "tcstereo", "--weights", str(weights), "--iters", "1", "--net-scale", "1",
            "--format", "npy", "--no-video"]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    assert ("warning: the tiny-plain network runs every frame on its own and does not use the poses of the pose file"
            in result.output)
    doc = json.loads((out / "run.json").read_text())
    assert [r["info"]["temporal"] for r in doc["per_frame"]] == [False] * 4
    assert doc["settings"]["method"]["temporal"] is False
    # no section on frames that lost a temporal state: it never had one ("with no state from the frame before: 1, 2, 3")
    assert "Frames without a temporal state" not in (out / "report.md").read_text()
    (out / "disp" / "000002.npy").unlink()
    from tcstereo_cli.methods.tcstereo import TCStereoMethod

    stepped: list[int] = []
    step = TCStereoMethod.step
    monkeypatch.setattr(TCStereoMethod, "step", lambda self, *a: stepped.append(1) or step(self, *a))
    result = CliRunner().invoke(cli, [*args, "--resume", "-q"])
    assert result.exit_code == 0, result.output
    assert (out / "disp" / "000002.npy").is_file() and len(stepped) == 1  # a temporal run replays frames 0-1 too


def test_adapter_without_calibration_runs_single_frame_and_refuses_poses(tiny_checkpoint):
    """A pose without a calibration was run single-frame without a word; it is refused, as the CLI
    refuses poses without --calib."""
    from tcstereo_cli.errors import InputError
    from tcstereo_cli.methods.tcstereo import create

    method = create(weights=tiny_checkpoint[0], iters=1, precision="fp32", device="cpu", single_frame=False)
    state = method.init_state()
    for left, right, T in _frames():
        with pytest.raises(InputError, match=re.escape("tcstereo: a pose (T_world_cam) needs a calibration (calib)")):
            method.step(left, right, state, None, T)
        out, state = method.step(left, right, state, None, None)
        assert out.info == {"temporal": False, "fallback": False, "coverage": None}
    single = create(weights=tiny_checkpoint[0], iters=1, precision="fp32", device="cpu", single_frame=True)
    assert single.temporal is False


def test_default_weights_are_found_and_described(tiny_checkpoint, monkeypatch):
    from tcstereo_cli.methods import tcstereo

    path, digest = tiny_checkpoint
    monkeypatch.setattr(tcstereo, "DEFAULT_WEIGHTS", path)
    assert tcstereo.has_default_weights() is True
    info = tcstereo.describe_default_weights()
    assert info["preset"] == "tiny-test" and info["sha256"] == digest and info["size_bytes"] > 0
    assert info["net_width"] is None  # not a registered preset: --net-scale auto leaves frames as they are
    assert info["steps"] == 7 and info["recipe"] == "tcstereo train --preset tiny-test --steps 7"
    method = tcstereo.create(iters=1, precision="fp32", device="cpu")
    assert method.describe()["weights"]["path"] == str(path)


def test_bad_options_are_one_line_errors(tiny_checkpoint, tmp_path):
    from tcstereo_cli.errors import CheckpointError, InputError
    from tcstereo_cli.methods.tcstereo import create

    with pytest.raises(InputError, match="precision"):
        create(weights=tiny_checkpoint[0], precision="fp8")
    with pytest.raises(InputError, match="unknown preset 'nope'"):
        create(weights=tiny_checkpoint[0], preset="nope")
    with pytest.raises(CheckpointError, match="differs from --preset 'official'"):
        create(weights=tiny_checkpoint[0], preset="official")
    partial = tmp_path / "partial.pth"
    torch.save({"model": {"cnet.conv1.weight": torch.zeros(64, 3, 7, 7)}}, partial)
    with pytest.raises(CheckpointError, match="missing"):
        create(weights=partial, preset="official")
    garbage = tmp_path / "garbage.pth"
    garbage.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError) as err:
        create(weights=garbage, preset="official")
    assert "garbage.pth" in str(err.value) and "\n" not in str(err.value)


def test_library_callers_get_one_line_errors_for_poses_and_options_of_the_wrong_kind(tiny_checkpoint, tmp_path):
    """A non-rigid or NaN pose was used silently (temporal, a meaningless |Δd|); 'false' for a flag
    read True, 2.7 iterations ran 2, and SGBM's max_disp '64' failed deep inside."""
    from tcstereo_cli.errors import InputError
    from tcstereo_cli.evaluation import evaluate
    from tcstereo_cli.methods.registry import create_method
    from tcstereo_cli.methods.tcstereo import create

    from tcstereo_cli.geometry.camera import StereoCalibration

    method = create(weights=tiny_checkpoint[0], iters=1, precision="fp32", device="cpu", net_scale=1)
    (left, right, _), = _frames(1)
    calib = StereoCalibration(40.0, 40.0, 23.5, 15.5, 0.1)
    scaled = np.eye(4)
    scaled[:3, :3] *= 2
    with pytest.raises(InputError, match=r"tcstereo: T_world_cam: rotation is not orthonormal"):
        method.step(left, right, method.init_state(), calib, scaled)
    with pytest.raises(InputError, match=r"tcstereo: T_world_cam: pose contains NaN"):
        method.step(left, right, method.init_state(), calib, np.full((4, 4), np.nan))
    with pytest.raises(InputError, match=r"Trajectory: T_world_cam\[1\]: last row of the pose must be \[0, 0, 0, 1\]"):
        bad = np.tile(np.eye(4), (2, 1, 1))
        bad[1, 3, 3] = 2.0
        (tmp_path / "pred").mkdir()
        for k in range(2):
            np.save(tmp_path / "pred" / f"{k:06d}.npy", np.full((32, 48), 3.0, np.float32))
        evaluate(tmp_path / "pred", poses=bad, calib=calib)
    for kwargs, message in (({"single_frame": "false"}, "tcstereo: single_frame must be True or False, got 'false'"),
                            ({"iters": 2.7}, "tcstereo: iters must be a whole number >= 1, got 2.7")):
        with pytest.raises(InputError, match=re.escape(message)):
            create(weights=tiny_checkpoint[0], **kwargs)
    for kwargs, message in (({"max_disp": "64"}, "sgbm: max_disp must be a number > 0, got '64'"),
                            ({"max_disp": 0}, "sgbm: max_disp must be a number > 0, got 0"),
                            ({"fill": "no"}, "sgbm: fill must be True or False, got 'no'")):
        with pytest.raises(InputError, match=re.escape(message)):
            create_method("sgbm", **kwargs)
    assert create_method("sgbm", max_disp=np.float32(64), fill=np.bool_(True)).max_disp == 64.0
