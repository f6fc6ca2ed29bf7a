"""``tcstereo eval RUN`` of a run given a pose file hashed that file three times: to say up front
whether it takes it (``nothing_to_evaluate``), to take it (``_resolve``) and to look for a run that
dropped it (``_dropped_pose_file_note``); a long recording's pose file is long to read. It is hashed
once now, and a file changed since, however it was changed, is still found changed."""

from __future__ import annotations

import collections
import json
import os
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

import tcstereo_cli.evaluation as evaluation
from tcstereo_cli.cli.main import cli


def _invoke(*args: object):
    return CliRunner().invoke(cli, [str(a) for a in args])


def test_eval_of_a_run_hashes_its_pose_file_once(stereo_sequence, tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    seq = stereo_sequence
    poses = tmp_path / "traj_tum.txt"
    shutil.copy(seq.poses_tum, poses)
    run = tmp_path / "run"
    made = _invoke("run", seq.left, seq.right, "--calib", seq.calib, "--poses", poses, "--method", "sgbm",
                   "--max-disp", "16", "--no-video", "-q", "-o", run)
    assert made.exit_code == 0, made.output
    hashed: collections.Counter[Path] = collections.Counter()
    real = evaluation.file_sha256

    def counting(path: str | os.PathLike[str]) -> str:
        hashed[Path(path).resolve()] += 1
        return real(path)

    monkeypatch.setattr(evaluation, "file_sha256", counting)
    res = _invoke("eval", run, "--json")
    assert res.exit_code == 0, res.output
    assert len(json.loads(res.output)["self_consistency_pairs"]) == 3  # the run's pose file was taken
    assert hashed[poses.resolve()] == 1, hashed
    # a change that keeps the file's size and its modification time is found all the same
    stat = poses.stat()
    text = poses.read_text()
    changed = text.replace("0.0", "0.1", 1)
    assert changed != text and len(changed) == len(text)
    poses.write_text(changed)
    os.utime(poses, ns=(stat.st_atime_ns, stat.st_mtime_ns))
    res = _invoke("eval", run)
    assert res.exit_code == 2, res.output
    assert f"the run used {poses.resolve()}, which has changed since" in " ".join(res.output.split()), res.output
    assert hashed[poses.resolve()] == 2, hashed
