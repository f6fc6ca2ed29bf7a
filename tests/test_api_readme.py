"""The README's "Python API" example: it runs on sample_data, and it hands the method the frames,
calibration and poses that ``tcstereo run`` hands it (the views read as one pair: one range of
16-bit samples, a colour view beside a grey one read as grey)."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from tcstereo_cli.io.calib import read_calibration
from tcstereo_cli.io.disparity import read_disparity
from tcstereo_cli.io.poses import read_poses
from tcstereo_cli.methods import registry
from tcstereo_cli.methods.registry import MethodOutput, register_method
from tcstereo_cli.methods.tcstereo import has_default_weights
from tcstereo_cli.pipeline import RunConfig, run_sequence

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_data"


def _example() -> str:
    readme = (ROOT / "README.md").read_text()
    section = readme.split("## Python API", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    assert len(blocks) == 1, blocks
    return blocks[0]


def _sample_copy(root: Path, n: int) -> Path:
    """The first ``n`` frames of sample_data (views, calibration, TUM poses) in ``root/sample_data``."""
    data = root / "sample_data"
    for view in ("left", "right"):
        (data / view).mkdir(parents=True)
        for i in range(n):
            shutil.copy(SAMPLE / view / f"{i:06d}.png", data / view / f"{i:06d}.png")
    shutil.copy(SAMPLE / "calib.json", data / "calib.json")
    lines = (SAMPLE / "poses_tum.txt").read_text().splitlines()
    poses = [line for line in lines if line.strip() and not line.startswith("#")][:n]
    (data / "poses_tum.txt").write_text("\n".join([*(line for line in lines if line.startswith("#")), *poses]) + "\n")
    return data


class _Recorder:
    """A method that keeps what :meth:`step` is given and returns a flat disparity."""

    name = "recorder"
    temporal = False

    def __init__(self) -> None:
        self.calls: list[tuple[np.ndarray, np.ndarray, object, np.ndarray | None]] = []

    def init_state(self) -> None:
        return None

    def step(self, left, right, state, calib, T_world_cam):
        pose = None if T_world_cam is None else np.array(T_world_cam, dtype=np.float64)
        self.calls.append((left.copy(), right.copy(), calib, pose))
        return MethodOutput(np.ones(left.shape[:2], np.float32)), None

    def describe(self) -> dict:
        return {"name": self.name}


def test_the_example_gives_the_method_what_tcstereo_run_gives_it(tmp_path, monkeypatch, capsys):
    """16-bit frames, a colour left view at 10 bits and a grey right one at 11 (the views' own
    ranges scaled the right view 2x darker than the left, and a grey right beside a colour left
    was matched in colour): the example's frames and poses are the run's, bit for bit."""
    data = _sample_copy(tmp_path, 3)
    for view, peak in (("left", 1010), ("right", 1040)):
        first_max = int(cv2.imread(str(data / view / "000000.png")).max())
        for i in range(3):
            path = data / view / f"{i:06d}.png"
            img = cv2.imread(str(path)).astype(np.float64)
            img = img if view == "left" else cv2.cvtColor(img.astype(np.float32), cv2.COLOR_BGR2GRAY)
            cv2.imwrite(str(path), np.round(img * peak / first_max).astype(np.uint16))
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    run = _Recorder()
    register_method("recorder", lambda: run, "records its input")
    run_sequence(RunConfig(left=data / "left", right=data / "right", out_dir=tmp_path / "out",
                           calib=read_calibration(data / "calib.json"), trajectory=read_poses(data / "poses_tum.txt"),
                           poses_path=data / "poses_tum.txt", method="recorder", video=False))

    example = _Recorder()
    monkeypatch.setattr(registry, "create_method", lambda name, **options: example)
    monkeypatch.chdir(tmp_path)
    exec(compile(_example(), "README.md (Python API)", "exec"), {})
    assert capsys.readouterr().out.splitlines() == ["0 1.0", "1 1.0", "2 1.0"]

    assert len(example.calls) == len(run.calls) == 3
    for (l, r, calib, pose), (l_run, r_run, calib_run, pose_run) in zip(example.calls, run.calls):
        assert np.array_equal(l, l_run) and np.array_equal(r, r_run)
        assert calib == calib_run and np.array_equal(pose, pose_run)
    left, right = example.calls[0][:2]
    assert (left[..., 0] == left[..., 2]).all()  # the colour view read as grey, as its grey partner
    assert 0.8 < float(left.mean()) / float(right.mean()) < 1.1  # one range (each its own: 1.85, right 2x darker)


@pytest.mark.skipif(not has_default_weights(), reason="no shipped weights")
def test_the_example_runs_on_sample_data(tmp_path, monkeypatch, capsys):
    """The example as written (the shipped weights), on the first 2 frames of sample_data: one line
    per frame, the median disparity within 0.5 px of the ground truth's."""
    _sample_copy(tmp_path, 2)
    monkeypatch.chdir(tmp_path)
    exec(compile(_example(), "README.md (Python API)", "exec"), {})
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == ["0", "1"]
    for i, line in enumerate(lines):
        truth = read_disparity(SAMPLE / "disp" / f"{i:06d}.png")
        assert abs(float(line.split()[1]) - float(np.median(truth[truth > 0]))) < 0.5, line
