"""Shared test fixtures: a tiny synthetic stereo sequence with exactly known disparity.

Fixtures:

* ``make_sequence(root, n_frames=4, height=48, width=64, disparity=5, seed=0)``
  -- a factory: writes a sequence under ``root`` and returns a
  :class:`StereoSequence`. Use it for variants (other sizes, counts).
* ``stereo_sequence`` -- the default sequence in ``tmp_path / "seq"``.

The scene is a fronto-parallel textured plane (random RGB noise) at depth
``fx * baseline / disparity`` = 1 m, seen by a rig that translates along its
``+x`` axis by 2 px worth (0.04 m) per frame:

* ``left_t(y, x)  = T(y, x + 2 t)`` and ``right_t(y, x) = T(y, x + 2 t + d)``,
  so the left pixel ``x`` matches the right pixel ``x - d`` (``d`` = disparity)
  everywhere (the texture is ``d + 2 (n - 1)`` columns wider than the frames);
* calibration ``fx = fy = 50``, ``cx = (W - 1) / 2``, ``cy = (H - 1) / 2``,
  baseline 0.1 m;
* poses ``T_world_cam(t)`` = identity rotation, translation ``(0.04 t, 0, 0)``
  (TUM with timestamps ``0.1 t``, and KITTI).

Files (the layout of docs/architecture.md): ``left/000000.png ...``,
``right/...``, ``calib.json``, ``poses_tum.txt``, ``poses_kitti.txt``.

Compat data (``../shared/compat`` relative to the repo root, SPEC section 7):

* ``compat_file(name)`` -- the path of a compat file; skips the calling test with a
  message naming the path when it is absent.
* ``compat_vector`` -- the reference test vector ``tcstereo_vector.pt`` (a dict of
  tensors), loaded once per session.
* ``official_state`` -- our-named state_dict of the ``official`` preset initialised by
  SPEC section 7's rule (built once per session; do not modify its tensors).
* ``official_model`` -- a :class:`TCStereo` (``official`` preset) holding those weights,
  in eval mode, shared by the whole session: use it read-only under ``torch.no_grad()``.
"""

from __future__ import annotations

import signal
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest

COMPAT_DIR = Path(__file__).resolve().parents[2] / "shared" / "compat"

FX = 50.0
BASELINE_M = 0.1
SHIFT_PER_FRAME_PX = 2


@dataclass(frozen=True)
class StereoSequence:
    """A written synthetic sequence (see the module docstring).

    Attributes:
        root: its folder; left, right: the image folders.
        calib: ``calib.json``; poses_tum, poses_kitti: pose files.
        n_frames, height, width: frames and their size.
        disparity: the true disparity of every pixel, pixels.
        depth_m: the true depth of every pixel, metres.
        fx, cx, cy, baseline_m: the calibration.
    """

    root: Path
    left: Path
    right: Path
    calib: Path
    poses_tum: Path
    poses_kitti: Path
    n_frames: int
    height: int
    width: int
    disparity: int
    depth_m: float
    fx: float
    cx: float
    cy: float
    baseline_m: float


def _write_sequence(root: Path, n_frames: int = 4, height: int = 48, width: int = 64, disparity: int = 5,
                    seed: int = 0) -> StereoSequence:
    from tcstereo_cli.geometry.camera import StereoCalibration
    from tcstereo_cli.io.calib import write_calibration_json
    from tcstereo_cli.io.poses import Trajectory, write_kitti, write_tum

    rng = np.random.default_rng(seed)
    texture = rng.integers(0, 256, (height, width + disparity + SHIFT_PER_FRAME_PX * (n_frames - 1), 3), dtype=np.uint8)
    left_dir, right_dir = root / "left", root / "right"
    left_dir.mkdir(parents=True)
    right_dir.mkdir(parents=True)
    for t in range(n_frames):
        o = SHIFT_PER_FRAME_PX * t
        left = texture[:, o : o + width]
        right = texture[:, o + disparity : o + disparity + width]
        cv2.imwrite(str(left_dir / f"{t:06d}.png"), cv2.cvtColor(np.ascontiguousarray(left), cv2.COLOR_RGB2BGR))
        cv2.imwrite(str(right_dir / f"{t:06d}.png"), cv2.cvtColor(np.ascontiguousarray(right), cv2.COLOR_RGB2BGR))
    cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
    calib = StereoCalibration(FX, FX, cx, cy, BASELINE_M)
    write_calibration_json(root / "calib.json", calib)
    depth = FX * BASELINE_M / disparity
    T = np.tile(np.eye(4), (n_frames, 1, 1))
    T[:, 0, 3] = np.arange(n_frames) * SHIFT_PER_FRAME_PX * depth / FX
    traj = Trajectory(T, np.arange(n_frames) * 0.1)
    write_tum(root / "poses_tum.txt", traj)
    write_kitti(root / "poses_kitti.txt", traj)
    return StereoSequence(
        root=root,
        left=left_dir,
        right=right_dir,
        calib=root / "calib.json",
        poses_tum=root / "poses_tum.txt",
        poses_kitti=root / "poses_kitti.txt",
        n_frames=n_frames,
        height=height,
        width=width,
        disparity=disparity,
        depth_m=depth,
        fx=FX,
        cx=cx,
        cy=cy,
        baseline_m=BASELINE_M,
    )


@pytest.fixture
def make_sequence() -> Callable[..., StereoSequence]:
    """Factory ``make_sequence(root, n_frames=4, height=48, width=64, disparity=5, seed=0)``."""
    return _write_sequence


@pytest.fixture
def stereo_sequence(tmp_path: Path) -> StereoSequence:
    """The default 4-frame 48x64 sequence (disparity 5 px, depth 1 m) in ``tmp_path / "seq"``."""
    return _write_sequence(tmp_path / "seq")


def compat_file(name: str) -> Path:
    """``COMPAT_DIR / name``; skips the calling test (with the path) when that file is absent."""
    path = COMPAT_DIR / name
    if not path.is_file():
        pytest.skip(f"compat file not found at {path}")
    return path


@pytest.fixture(scope="session")
def compat_vector() -> dict:
    """The compat test vector (``name -> tensor``), loaded once; skips when it is absent."""
    import torch

    return torch.load(compat_file("tcstereo_vector.pt"), weights_only=True)


@pytest.fixture(scope="session")
def official_state() -> dict:
    """Our-named state_dict of the ``official`` preset with SPEC section 7's initial weights."""
    from tcstereo_cli.model.registry import get_config
    from tcstereo_cli.model.tcstereo import TCStereo
    from tcstereo_cli.model.weights import official_init_state_dict

    return official_init_state_dict(TCStereo(get_config("official")))


@pytest.fixture(scope="session")
def official_model(official_state: dict):
    """The ``official`` :class:`TCStereo` holding ``official_state``, in eval mode (read-only)."""
    from tcstereo_cli.model.registry import get_config
    from tcstereo_cli.model.tcstereo import TCStereo

    model = TCStereo(get_config("official"))
    model.load_state_dict(official_state)
    return model.eval()


@pytest.fixture
def one_torch_thread() -> Iterator[None]:
    """torch on one thread for the test, as the tiny training runs need no more (two would only
    contend with the other process of a 2-core machine); restored after."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(autouse=True, scope="session")
def ctrl_c_as_from_a_terminal() -> Iterator[None]:
    """SIGINT handled as Python handles it from a terminal (``KeyboardInterrupt``) for the whole
    suite, however it was started: a suite run in the background of a script (CI under nohup, a
    job with ``&``) starts with SIGINT ignored, which tcstereo keeps ignored, as a background job
    should; the tests that send themselves a Ctrl-C need it delivered."""
    old = signal.getsignal(signal.SIGINT)
    if old == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
