"""The Python API says what a library caller did wrong in one line, in the caller's words, and keeps
the rules the command line keeps: a pose needs a calibration, the devices the network runs on, a
state only for the network that made it, ``None`` as a new stream for the predictor too, rigid
poses in a :class:`Trajectory`, and one list of method options."""

from __future__ import annotations

import inspect
import re
from pathlib import Path

import numpy as np
import pytest
import torch

from tcstereo_cli.geometry.camera import StereoCalibration
from test_methods_api import _pair, _refused  # a textured pair; a one-line InputError, exactly

TINY = dict(hidden_dims=(16, 16, 16), encoder_dims=(16, 16, 16), feature_dim=32, motion_dim=16,
            grad_context_dim=8, completion_dim=8)
CALIB = StereoCalibration(40.0, 40.0, 23.5, 15.5, 0.2)


def _method(seed: int = 0, **config):
    """The tcstereo method over a tiny random network, at the frames' size."""
    from tcstereo_cli.methods.tcstereo import TCStereoMethod
    from tcstereo_cli.model.config import ModelConfig
    from tcstereo_cli.model.predictor import Predictor
    from tcstereo_cli.model.tcstereo import TCStereo

    torch.manual_seed(seed)
    model = TCStereo(ModelConfig(**{**TINY, **config})).eval()
    return TCStereoMethod(Predictor(model, iters=1, precision="fp32", device="cpu"), {"preset": "tiny-test"}, 1)


@pytest.fixture(scope="module")
def method():
    return _method()


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory) -> Path:
    from tcstereo_cli.model.config import ModelConfig
    from tcstereo_cli.model.tcstereo import TCStereo
    from tcstereo_cli.model.weights import save_checkpoint

    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("ckpt") / "tiny.pt"
    save_checkpoint(path, TCStereo(ModelConfig(**TINY)), preset="tiny-test")
    return path




# -- 1. a pose needs a calibration -------------------------------------------------------------------


def test_a_pose_without_a_calibration_is_refused_by_both_methods(method):
    """tcstereo ran such a frame single-frame without a word (info temporal False), while the CLI
    refuses poses without --calib and the predictor said 'a pose needs K and baseline'."""
    from tcstereo_cli.methods.sgbm import SGBMMethod

    left, right = _pair()
    _refused(lambda: method.step(left, right, None, None, np.eye(4)),
             "tcstereo: a pose (T_world_cam) needs a calibration (calib); pass one, or no pose")
    _refused(lambda: SGBMMethod(max_disp=16).step(left, right, None, None, np.eye(4)),
             "SGBMMethod.step: a pose (T_world_cam) needs a calibration (calib); pass one, or no pose")
    out, _ = method.step(left, right, None, None, None)  # neither: single-frame, as before
    assert out.info == {"temporal": False, "fallback": False, "coverage": None}
    _, state = method.step(left, right, None, CALIB, np.eye(4))
    out, _ = method.step(left, right, state, CALIB, np.eye(4))  # both, after a frame with both: temporal
    assert out.info["temporal"] is True and 0.0 <= out.info["coverage"] <= 1.0


def test_the_predictor_refuses_a_pose_without_K_on_the_first_frame_too(method):
    """It refused one only on a frame it would have warped, so a stream's first frame took it."""
    predictor = method.predictor
    x = torch.rand(1, 3, 32, 48) * 255
    _refused(lambda: predictor.step(x, x, None, None, None, torch.eye(4, dtype=torch.float64)[None]),
             "step: a pose needs K and baseline (pass them, or no pose)")


# -- 2. the devices the network runs on ----------------------------------------------------------------


@pytest.mark.parametrize("device", ["mps", "xpu", "vulkan", "meta", "gpu"])
def test_a_device_the_network_does_not_run_on_is_one_line(device, tiny_checkpoint):
    """mps, xpu and vulkan failed with torch's RuntimeError or AssertionError, meta at the first frame."""
    from tcstereo_cli.methods.registry import create_method
    from tcstereo_cli.model.predictor import resolve_device

    message = f"device {device}: the network runs on cpu or cuda[:N] only; use --device cpu or auto"
    _refused(lambda: resolve_device(device), message)
    _refused(lambda: create_method("tcstereo", weights=tiny_checkpoint, device=device), f"tcstereo: {message}")


def test_cpu_auto_and_visible_gpus_are_the_devices(monkeypatch):
    from tcstereo_cli.model.predictor import DEVICE_TYPES, resolve_device

    assert DEVICE_TYPES == ("cpu", "cuda")
    assert resolve_device("cpu") == torch.device("cpu") and resolve_device(torch.device("cpu")).type == "cpu"
    assert resolve_device("auto").type in DEVICE_TYPES
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    assert resolve_device("cuda") == torch.device("cuda") and resolve_device("cuda:0") == torch.device("cuda:0")
    _refused(lambda: resolve_device("cuda:1"),
             "device cuda:1: torch sees 1 GPU (cuda:0); use --device cuda, cpu or auto")


# -- 3. None starts a stream of the predictor ------------------------------------------------------


def test_predictor_step_takes_state_none_as_a_new_stream(method):
    """AttributeError: 'NoneType' object has no attribute 'image_size' before."""
    predictor = method.predictor
    x = torch.rand(1, 3, 32, 48) * 255
    fresh, s_fresh = predictor.step(x, x, predictor.init_state())
    none, s_none = predictor.step(x, x, None)
    assert torch.equal(fresh.disparity, none.disparity) and s_none.frame_index == s_fresh.frame_index == 1
    _refused(lambda: predictor.step(x, x, {"frame_index": 0}),
             "step: state must be a StreamState (what init_state() or step() returned) or None; got dict")


# -- 4. method options: one list, for Python and the command line ------------------------------


def test_each_factory_takes_exactly_the_options_registered_for_it():
    """tcstereo.create documented and took min_coverage, which create_method refused and the CLI has no
    flag for: the registry's list is the one list."""
    from tcstereo_cli.methods import sgbm, tcstereo
    from tcstereo_cli.methods.registry import get_method_entry

    from tcstereo_cli.cli.main import cli

    run = cli.get_command(None, "run")  # type: ignore[arg-type]
    flags = {opt for param in run.params for opt in getattr(param, "opts", ())}
    for name, factory in (("tcstereo", tcstereo.create), ("sgbm", sgbm.create)):
        options = get_method_entry(name).options
        assert set(options) == set(inspect.signature(factory).parameters)
        assert {"--" + k.replace("_", "-") for k in options} <= flags  # and each is a flag of tcstereo run


# -- 5. a state from another network ----------------------------------------------------------------


def test_a_state_from_another_network_of_the_same_size_is_one_line(method):
    """A state of a 1/8-grid network given to a 1/4-grid one at the same network size failed in
    model/tcstereo.py with 'ValueError: temporal.disp_q must be (1, 1, 8, 16), got (1, 1, 4, 8)';
    one of another network of the same grid was warped in silently."""
    left, right = _pair()
    x = torch.from_numpy(left).permute(2, 0, 1)[None].float()
    message = "tcstereo: state is from another network; start a new stream with init_state()"
    for other in (_method(n_downsample=3), _method(seed=1)):
        _, state = other.step(left, right, None, CALIB, np.eye(4))
        _refused(lambda: method.step(left, right, state, CALIB, np.eye(4)), message)  # noqa: B023
        _refused(lambda: method.predictor.step(x, x, state),  # noqa: B023
                 "step: state is from another network; start a new stream with init_state()")
    _, own = method.step(left, right, None, CALIB, np.eye(4))
    out, _ = method.step(left, right, own, CALIB, np.eye(4))  # its own state goes on
    assert out.info["temporal"] is True
    from tcstereo_cli.model.predictor import Predictor

    same = Predictor(method.predictor.model, iters=2, precision="fp32", device="cpu")  # the same network
    K, baseline, T = torch.from_numpy(CALIB.K).float()[None], torch.tensor([0.2]), torch.eye(4, dtype=torch.float64)[None]
    assert same.step(x, x, own, K, baseline, T)[0].temporal is True
    padded = Predictor(method.predictor.model, iters=1, precision="fp32", device="cpu", divis_by=64)
    _refused(lambda: padded.step(x, x, own), "step: state is from another network; start a new stream with init_state()")


# -- 6. a Trajectory holds rigid poses ----------------------------------------------------------------


def test_a_trajectory_refuses_a_pose_that_is_not_rigid(tmp_path):
    """Trajectory(np.diag([2., 2, 2, 1])[None]) was taken and write_tum wrote the identity."""
    from tcstereo_cli.io.poses import Trajectory, read_poses, write_tum

    _refused(lambda: Trajectory(np.diag([2.0, 2, 2, 1])[None]),
             "Trajectory: T_world_cam[0]: rotation is not orthonormal (max |R^T R - I| = 3 > 0.0001)")
    reflected = np.stack([np.eye(4), np.eye(4), np.diag([1.0, 1, -1, 1])])
    _refused(lambda: Trajectory(reflected), "Trajectory: T_world_cam[2]: rotation has determinant -1 (a reflection, "
                                            "not a rotation)")
    half_nan = np.stack([np.eye(4), np.eye(4)])
    half_nan[1, 0, 3] = np.nan
    _refused(lambda: Trajectory(half_nan), "Trajectory: T_world_cam[1]: pose contains NaN or infinite values")
    # within check_pose's tolerance (float32 poses), and NaN throughout (a frame without a pose): kept
    near = np.eye(4)
    near[:3, :3] += 3e-5
    kept = Trajectory(np.stack([near, np.full((4, 4), np.nan), np.eye(4)]))
    assert np.isnan(kept.T_world_cam[1]).all() and np.array_equal(kept.T_world_cam[0], near)
    rot = np.eye(4)
    rot[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    rot[:3, 3] = [1.0, 2.0, 3.0]
    write_tum(tmp_path / "p.txt", Trajectory(np.stack([np.eye(4), rot]), np.array([0.0, 1.0])))
    assert np.allclose(read_poses(tmp_path / "p.txt").T_world_cam[1], rot)


# -- 7. docstrings that say what is true --------------------------------------------------------------


def test_match_poses_fills_every_row_for_one_pose_per_frame_and_only_the_processed_ones_else():
    """Its docstring said the rows outside ``used`` are NaN; with one pose per frame all are filled."""
    from tcstereo_cli.io.poses import Trajectory
    from tcstereo_cli.run_poses import frame_poses, match_poses

    T = np.tile(np.eye(4), (4, 1, 1))
    T[:, 0, 3] = np.arange(4)
    assert np.array_equal(match_poses(Trajectory(T), 4, [1, 3]), T)  # one a frame: every row
    some = match_poses(Trajectory(T[:2]), 4, [1, 3])  # one per processed frame: their rows only
    assert np.array_equal(some[[1, 3]], T[:2]) and np.isnan(some[[0, 2]]).all()
    for doc in (match_poses.__doc__, frame_poses.__doc__):
        assert re.search(r"NaN[^.]*except", " ".join((doc or "").split()))


def test_the_info_keys_of_each_method_are_documented(method):
    from tcstereo_cli.methods.sgbm import SGBMMethod

    left, right = _pair()
    for m in (method, SGBMMethod(max_disp=16)):
        out, _ = m.step(left, right, None, None, None)
        doc = " ".join((type(m).step.__doc__ or "").split())
        assert out.info and all(f"``{key}``" in doc for key in out.info), (type(m).__name__, out.info)


def test_a_state_names_its_network_with_a_number_no_other_process_gives_its_first_network():
    """Network numbers were counted 1, 2, ... per process, so a state saved with torch.save by one
    process passed the check of another process's first network, whatever its preset; and a deep
    copy of a method kept the number of the network it was copied from."""
    import copy

    from tcstereo_cli.model.config import ModelConfig
    from tcstereo_cli.model.predictor import Predictor
    from tcstereo_cli.model.tcstereo import TCStereo

    script = ("from tcstereo_cli.model.predictor import Predictor; from tcstereo_cli.model.tcstereo import TCStereo; "
              "from tcstereo_cli.model.config import ModelConfig; "
              "print(Predictor(TCStereo(ModelConfig()), precision='fp32', device='cpu').network_id[0])")
    import subprocess
    import sys

    firsts = {subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True).stdout.strip()
              for _ in range(2)}
    assert len(firsts) == 2  # each process numbers its first network otherwise
    p = Predictor(TCStereo(ModelConfig()), precision="fp32", device="cpu")
    assert copy.deepcopy(p).network_id != p.network_id and Predictor(p.model).network_id == p.network_id
