"""A folder of depth maps given where disparity maps are read (export-video, eval) is refused in one
line naming what it holds and the disparity folder beside it: read as disparity, its metres were
drawn as "disp [px]" and scored as pixels."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from tcstereo_cli.cli.main import cli
from tcstereo_cli.errors import InputError
from tcstereo_cli.io.disparity import list_frame_files


def _invoke(*args: object):
    return CliRunner().invoke(cli, [str(a) for a in args])


@pytest.fixture
def depth_run(make_sequence, tmp_path: Path) -> Path:
    """A 2-frame 32x24 SGBM run with --depth (its depth/ holds .npy metres and .png millimetres)."""
    seq = make_sequence(tmp_path / "seq", n_frames=2, height=24, width=32, disparity=3)
    out = tmp_path / "run"
    result = _invoke("run", seq.left, seq.right, "--calib", seq.calib, "--method", "sgbm", "--max-disp", "16",
                     "--format", "npy", "--depth", "--no-video", "-o", out, "-q")
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in (out / "depth").iterdir()) == ["000000.npy", "000000.png", "000001.npy",
                                                                 "000001.png"]
    return out


def test_a_run_s_depth_folder_is_refused_by_export_video_and_eval(depth_run: Path, tmp_path: Path) -> None:
    said = (f"{depth_run / 'depth'}: the depth maps of the run {depth_run} (.npy metres, .png millimetres), not "
            f"disparity; its disparity maps are in {depth_run / 'disp'} (or give the run folder {depth_run})")
    result = _invoke("export-video", depth_run / "depth", "-o", tmp_path / "v.mp4", "-q")
    assert result.exit_code == 1 and result.output == f"Error: {said}\n"
    assert not (tmp_path / "v.mp4").exists()
    result = _invoke("eval", depth_run / "depth", "--gt", depth_run / "disp")
    assert result.exit_code == 1 and f"Error: {said}\n" in result.output
    # through a link to it too, and the run's own disparity is still read
    (tmp_path / "link").symlink_to(depth_run / "depth")
    with pytest.raises(InputError, match="the depth maps of the run"):
        list_frame_files(tmp_path / "link")
    assert sorted(list_frame_files(depth_run / "disp")) == [0, 1]
    from tcstereo_cli.io.disparity import depth_folder_refusal

    assert depth_folder_refusal(depth_run / "depth") == said and depth_folder_refusal(depth_run / "disp") is None


def test_a_synth_sequence_s_depth_folder_is_refused_as_prediction_and_as_ground_truth(tmp_path: Path) -> None:
    seq = tmp_path / "seq"
    result = _invoke("synth", seq, "--frames", "2", "--size", "32x24", "--static", "--seed", "1", "-q")
    assert result.exit_code == 0, result.output
    said = (f"{seq / 'depth'}: the depth maps (metres) of the sequence {seq}, not disparity; its disparity maps "
            f"are in {seq / 'disp'}")
    result = _invoke("export-video", seq / "depth", "-o", tmp_path / "v.mp4", "-q")
    assert result.exit_code == 1 and result.output == f"Error: {said}\n"
    result = _invoke("eval", seq / "depth", "--gt", seq)
    assert result.exit_code == 1 and f"Error: {said}\n" in result.output
    result = _invoke("eval", seq / "disp", "--gt", seq / "depth")  # as ground truth, metres would be pixels too
    assert result.exit_code == 1 and f"Error: {said}\n" in result.output
    from tcstereo_cli.io.disparity import sequence_disparity_folder

    assert sequence_disparity_folder(seq) == seq / "disp" and sequence_disparity_folder(seq / "disp") is None


def test_a_folder_named_depth_of_no_run_or_sequence_is_read(tmp_path: Path) -> None:
    """Only a run's or a sequence's depth/ is known to hold depth: another folder of that name is read."""
    folder = tmp_path / "depth"
    folder.mkdir()
    np.save(folder / "000003.npy", np.ones((4, 5), np.float32))
    from tcstereo_cli.io.disparity import depth_folder_refusal

    assert depth_folder_refusal(folder) is None and list(list_frame_files(folder)) == [3]
