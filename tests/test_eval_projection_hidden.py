"""`tcstereo eval` without ground-truth flow: frame t+1 is aligned by the ground-truth disparity and the
poses, and the pixels of t hidden in t+1 are left out (as the flow's mask leaves them out), so that the
ground truth scored as the prediction gets the temporal scores the flow gives."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from click.testing import CliRunner

from tcstereo_cli.cli.main import cli


def _temporal(pred: Path, gt: Path) -> dict[str, float]:
    result = CliRunner().invoke(cli, ["eval", str(pred), "--gt", str(gt), "--json"])
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)["summary"]["temporal"]["all"]


def test_the_projection_leaves_out_pixels_hidden_in_the_next_frame_as_the_flow_does(tmp_path):
    seq = tmp_path / "seq"
    made = CliRunner().invoke(cli, ["synth", str(seq), "--frames", "3", "--size", "128x96", "--preset", "easy",
                                    "--seed", "5", "--no-video", "-q"])
    assert made.exit_code == 0, made.output
    pred = tmp_path / "pred"
    shutil.copytree(seq / "disp", pred)  # the ground truth as the prediction
    unflowed = tmp_path / "unflowed"
    shutil.copytree(seq, unflowed)
    shutil.rmtree(unflowed / "flow")
    shutil.rmtree(unflowed / "flow_valid")
    by_flow, by_projection = _temporal(pred, seq), _temporal(pred, unflowed)
    # measured: flow 0.0646 px, 0.503 % over 3 px; projection 0.0601 px, 0.464 % (0.1543 px and 1.316 %
    # when the hidden pixels were scored against the surface that covers them in t+1)
    assert abs(by_projection["abs_dd"] - by_flow["abs_dd"]) < 0.02
    assert abs(by_projection["abs_dd_gt3"] - by_flow["abs_dd_gt3"]) < 0.2
    assert abs(by_projection["n_valid"] - by_flow["n_valid"]) < 0.01 * by_flow["n_valid"]
