"""The shipped default weights: what they claim to be, and that they are trained."""

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from tcstereo_cli.methods import tcstereo
from tcstereo_cli.methods.registry import create_method, default_method

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_data"

pytestmark = pytest.mark.skipif(not tcstereo.has_default_weights(), reason="no default weights shipped")


def test_weights_are_described_by_their_json_and_verified_on_load() -> None:
    from tcstereo_cli.model.weights import load_checkpoint

    sidecar = json.loads(tcstereo.DEFAULT_WEIGHTS.with_suffix(".json").read_text())
    info = tcstereo.describe_default_weights()
    assert info["preset"] == sidecar["preset"] == "fast"
    assert info["sha256"] == sidecar["sha256"] and info["sha256_ok"] is True  # the tensors' hash, checked
    assert info["file_sha256"] == hashlib.sha256(tcstereo.DEFAULT_WEIGHTS.read_bytes()).hexdigest() != info["sha256"]
    assert info["dtype"] == "float16"
    # stage 8: the parameter mean of stages 6 and 7 (no training steps of its own)
    assert info["steps"] == sidecar["steps"] == 0 and sidecar["trained_with"] == "average"
    assert info["total_steps"] == sidecar["total_steps"] == 13500  # stage 7's count; it contains stage 6's
    assert info["averaged"] == sidecar["averaged"]
    sources = {e["sha256"][:8]: (e["total_steps"], e["weight"]) for e in sidecar["averaged"]}
    assert sources == {"0d67963b": (12400, 0.5), "fc07f511": (13500, 0.5)}  # stage 6, stage 7 (fp32 files)
    model, meta = load_checkpoint(tcstereo.DEFAULT_WEIGHTS)  # raises on a hash mismatch
    assert meta["sha256"] == info["sha256"] and meta["preset"] == "fast"
    assert default_method() == "tcstereo"
    assert create_method("tcstereo").describe()["net_width"] == 640  # what --net-scale auto aims at


def test_the_json_names_the_shipped_file() -> None:
    """default.json said "file": "model_fp16.pt", the name export_weights gives, beside default.pt."""
    sidecar = json.loads(tcstereo.DEFAULT_WEIGHTS.with_suffix(".json").read_text())
    assert sidecar["file"] == tcstereo.DEFAULT_WEIGHTS.name == "default.pt"
    assert sidecar["bytes"] == tcstereo.DEFAULT_WEIGHTS.stat().st_size


def _sample_epe(method_name: str, frames: int = 3, **options) -> list[float]:
    from tcstereo_cli.io.calib import read_calibration
    from tcstereo_cli.io.disparity import read_disparity
    from tcstereo_cli.io.frames import open_frames
    from tcstereo_cli.io.poses import read_poses
    from tcstereo_cli.metrics import disparity_metrics

    calib = read_calibration(SAMPLE / "calib.json")
    poses = read_poses(SAMPLE / "poses_tum.txt")
    method = create_method(method_name, **options)
    state = method.init_state()
    left, right = open_frames(SAMPLE / "left"), open_frames(SAMPLE / "right")
    epes = []
    for (i, l), (_, r) in zip(left.iter_frames(0, frames), right.iter_frames(0, frames)):
        out, state = method.step(l, r, state, calib, poses[i])
        gt = read_disparity(SAMPLE / "disp" / f"{i:06d}.png")
        epes.append(disparity_metrics(out.disparity, gt)["epe"])
    return epes


def test_default_weights_beat_sgbm_on_the_sample_sequence() -> None:
    # First 3 frames, fp32, temporal, the default --net-scale auto (2x at 320x240): EPE
    # 1.64, 1.74, 1.87 px (1.77, 1.74, 1.76 at net scale 1, as measured when the weights were
    # shipped); SGBM with holes filled: 3.68, 3.77, 3.84 px (ratio 0.46).
    net = _sample_epe("tcstereo", precision="fp32", device="cpu")
    sgbm = _sample_epe("sgbm", fill=True)
    assert max(net) < 3.0, net
    assert np.mean(net) < 0.75 * np.mean(sgbm), (net, sgbm)
