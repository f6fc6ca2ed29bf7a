"""scripts/vo_offline.py: the estimator alone on a sequence with known motion, and its oracle mask."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from tcstereo_cli.io.poses import Trajectory, write_tum
from tcstereo_cli.io.disparity import write_png
from test_poses_auto_run import _three_plane_sequence

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import vo_offline  # noqa: E402


def _sequence(root: Path, dynamic: bool) -> Path:
    """The three-plane scene with its exact disparities, true poses and a moving-object mask
    that covers nothing or (``dynamic``) the whole image."""
    _, _, _, disps, poses = _three_plane_sequence(root)
    for k, d in enumerate(disps):
        (root / "disp").mkdir(exist_ok=True)
        np.save(root / "disp" / f"{k:06d}.npy", d)
        write_png(root / "dynamic" / f"{k:06d}.png", np.full(d.shape, 255 if dynamic else 0, np.uint8))
    write_tum(root / "poses_tum.txt", Trajectory(poses))
    return root


def test_known_motion_scores_near_zero_and_the_mask_removes_every_track(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    seq = _sequence(tmp_path / "seq", dynamic=False)
    rpe = vo_offline.main([str(seq), "--per-frame"])
    out = capsys.readouterr().out
    assert rpe["fallbacks"] == 0 and rpe["n_pairs"] == 3
    assert rpe["trans_pct"] < 0.5  # exact disparities, rendered planes: a few tenths of a mm per 8.6 cm
    assert out.count(", pnp\n") == 3 and "seq: RPE" in out
    assert vo_offline.main([str(seq), "--mask-dynamic"])["fallbacks"] == 0  # an empty mask changes nothing

    moving = _sequence(tmp_path / "moving", dynamic=True)
    rpe = vo_offline.main([str(moving), "--mask-dynamic", "--per-frame"])
    assert rpe["fallbacks"] == 3  # no depth left to lift, direct alignment included
    assert capsys.readouterr().out.count("failed: ") == 3


def test_settings_are_parsed_as_the_field_types() -> None:
    cfg = vo_offline.vo_config(["corner_quality=0.001", "max_features=300", "stereo_refine=false", "tracker=orb"])
    assert (cfg.corner_quality, cfg.max_features, cfg.stereo_refine, cfg.tracker) == (0.001, 300, False, "orb")
    with pytest.raises(SystemExit, match="not a VOConfig field"):
        vo_offline.vo_config(["direct=1"])
