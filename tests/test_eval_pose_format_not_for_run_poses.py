"""``tcstereo eval RUN --poses FILE --pose-format F --ref-poses REF``: --pose-format is FILE's; the run's own
estimate (RUN/poses_tum.txt, always TUM) is read as TUM, not in FILE's format."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from click.testing import CliRunner

from tcstereo_cli.cli.main import cli
from tcstereo_cli.io.poses import read_poses


def test_pose_format_of_poses_is_not_applied_to_the_runs_own_estimate(stereo_sequence, tmp_path: Path) -> None:  # noqa: ANN001
    seq = stereo_sequence
    out = tmp_path / "run"
    ran = CliRunner().invoke(cli, ["run", str(seq.left), str(seq.right), "-o", str(out), "--calib", str(seq.calib),
                                   "--method", "sgbm", "--max-disp", "16", "-q", "--no-video"])
    assert ran.exit_code == 0, ran.output
    shutil.copy(seq.poses_tum, out / "poses_tum.txt")  # as a --poses auto run writes it: TUM
    kitti = tmp_path / "poses_kitti.txt"
    kitti.write_text("".join(" ".join(repr(float(x)) for x in T[:3].reshape(-1)) + "\n"
                             for T in read_poses(seq.poses_tum).T_world_cam))
    res = CliRunner().invoke(cli, ["eval", str(out), "--poses", str(kitti), "--pose-format", "kitti",
                                   "--ref-poses", str(seq.poses_tum), "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.output)
    assert doc["trajectory"]["ate_se3"]["rmse"] < 1e-9
