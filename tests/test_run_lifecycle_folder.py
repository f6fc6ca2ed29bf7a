"""What a run does to keep its output folder whole: a folder removed or replaced while it runs stops
it (it never rebuilds the folder, nor writes into another run's), a stop at any point is recorded and
leaves no frame half written, ``--overwrite`` removes the files the earlier run may have written
unrecorded, ``--resume`` redoes a recorded frame that lost any of its files, and ``-o`` inside another
run's frame folder is refused."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner

from tcstereo_cli import pipeline, run_folder
from tcstereo_cli.cli.main import cli
from tcstereo_cli.errors import InputError, OutputError
from tcstereo_cli.geometry import visual_odometry
from tcstereo_cli.io.poses import read_poses
from tcstereo_cli.pipeline import run_sequence
from test_run_lifecycle import _config, _tree  # the same run settings and folder listing


def _record(out: Path) -> dict[str, Any]:
    return json.loads((out / "run.json").read_text())


def _at_frame(monkeypatch, name: str, frame: int, action) -> None:
    """``pipeline.<name>`` (a frame writer called with the frame's stem or path first) runs ``action()``
    first when it writes input frame ``frame``."""
    real = getattr(pipeline, name)

    def writer(path, *args, **kwargs):
        if Path(path).name.startswith(f"{frame:06d}"):
            action()
        return real(path, *args, **kwargs)

    monkeypatch.setattr(pipeline, name, writer)


def _interrupt() -> None:
    raise KeyboardInterrupt


# ---------------------------------------------------------------- the folder removed or replaced (1)


def test_a_run_whose_folder_is_removed_stops_and_does_not_make_it_again(stereo_sequence, tmp_path, monkeypatch):
    """``rm -rf OUT`` after frame 1: the run rebuilt OUT with each write and said complete, 4 frames
    done, with frames 0 and 1 gone."""
    out = tmp_path / "o"
    _at_frame(monkeypatch, "write_disparity", 2, lambda: shutil.rmtree(out))
    with pytest.raises(OutputError) as caught:
        run_sequence(_config(stereo_sequence, out))
    assert str(caught.value) == (f"the output folder {out} was removed while the run wrote into it; the run stopped, "
                                 "and writes nothing more there")
    assert not out.exists()


def test_a_run_whose_folder_is_replaced_writes_nothing_into_the_new_one(stereo_sequence, tmp_path, monkeypatch):
    """Another run (``--overwrite``) made OUT anew after this one's folder was removed: this run's
    writes, record and clean-up went into the other run's folder, mixing their frames."""
    out = tmp_path / "o"
    theirs = {"run.json": b"theirs", "disp/000002.png": b"their frame 2"}

    def replace() -> None:
        shutil.rmtree(out)
        for name, data in theirs.items():
            (out / name).parent.mkdir(parents=True, exist_ok=True)
            (out / name).write_bytes(data)

    _at_frame(monkeypatch, "write_disparity", 2, replace)
    with pytest.raises(OutputError, match=rf"^the output folder {out} was replaced by another file or folder while "
                                          "the run wrote into it; the run stopped, and writes nothing more there$"):
        run_sequence(_config(stereo_sequence, out))
    assert {str(p.relative_to(out)): p.read_bytes() for p in out.rglob("*") if p.is_file()} == theirs


def test_tcstereo_run_says_in_one_line_that_its_folder_was_removed(stereo_sequence, tmp_path, monkeypatch):
    seq, out = stereo_sequence, tmp_path / "o"
    _at_frame(monkeypatch, "write_disparity", 1, lambda: shutil.rmtree(out))
    result = CliRunner().invoke(cli, ["run", str(seq.left), str(seq.right), "-o", str(out), "--method", "sgbm",
                                      "--max-disp", "16", "--no-video", "-q"])
    assert result.exit_code == 1
    assert result.output == (f"Error: the output folder {out} was removed while the run wrote into it; the run "
                             "stopped, and writes nothing more there\n")
    assert not out.exists()


def _empty(out: Path) -> None:
    """What ``rm -rf OUT`` does before it fails on a folder the run keeps filling: every file goes, the
    folders stay."""
    for f in out.rglob("*"):
        if f.is_file():
            f.unlink()


def test_a_run_whose_folder_is_emptied_stops_and_writes_nothing_more(stereo_sequence, tmp_path, monkeypatch):
    """``rm -rf OUT`` that removed the files but not the folders, which the run kept writing into: the run
    said complete, its run.json written anew with every frame, most of their files gone."""
    seq, out = stereo_sequence, tmp_path / "o"
    _at_frame(monkeypatch, "write_disparity", 2, lambda: _empty(out))
    result = CliRunner().invoke(cli, ["run", str(seq.left), str(seq.right), "-o", str(out), "--method", "sgbm",
                                      "--max-disp", "16", "--no-video", "-q"])
    assert result.exit_code == 1
    assert result.output == (f"Error: the output folder {out} was emptied while the run wrote into it (its run.json "
                             "is gone); the run stopped, and writes nothing more there\n")
    assert sorted(str(f.relative_to(out)) for f in out.rglob("*") if f.is_file()) == ["disp/000002.png"]


# ---------------------------------------------------------------- stopped in the last record (2)


def test_ctrl_c_in_the_last_record_rewrite_records_every_frame_and_the_video(stereo_sequence, tmp_path,
                                                                            monkeypatch):
    """The last run.json rewrite was outside the run's try: stopped there, the record stayed the first
    one (no frame done, no video) while report.md said complete, and --resume redid every frame."""
    seq, out = stereo_sequence, tmp_path / "o"
    real = run_folder._write_run_json_and_report
    hit: list[bool] = []

    def write(path: Path, doc: dict[str, Any]) -> Any:
        if doc["complete"] is True and not hit:  # the final write of the record with report.md
            hit.append(True)
            raise KeyboardInterrupt
        return real(path, doc)

    monkeypatch.setattr(run_folder, "_write_run_json_and_report", write)
    with pytest.raises(KeyboardInterrupt):
        run_sequence(_config(seq, out, video=True))
    assert hit
    doc = _record(out)
    assert (doc["complete"], doc["error"], doc["frames_done"]) == (False, "interrupted", [0, 1, 2, 3])
    assert doc["video"]["path"] == "disparity.mp4" and doc["video"]["frames"] == 4
    assert "| complete | no (interrupted) |" in (out / "report.md").read_text()
    monkeypatch.undo()
    result = run_sequence(_config(seq, out, video=True, resume=True))
    assert result.written == [] and result.video_kept
    assert _record(out)["complete"] is True


# ---------------------------------------------------------------- --overwrite and unrecorded files (3)


def test_overwrite_removes_the_video_an_interrupted_run_did_not_record(stereo_sequence, tmp_path, monkeypatch):
    """Ctrl-C between the video's rename and its record: --overwrite kept the old run's video beside
    the new run's frames."""
    seq, out = stereo_sequence, tmp_path / "o"
    real = pipeline.render_disparity_video

    def render_then_stop(*args: Any, **kwargs: Any):
        real(*args, **kwargs)
        raise KeyboardInterrupt

    monkeypatch.setattr(pipeline, "render_disparity_video", render_then_stop)
    with pytest.raises(KeyboardInterrupt):
        run_sequence(_config(seq, out, video=True))
    assert _record(out)["video"] is None and (out / "disparity.mp4").is_file()
    monkeypatch.undo()
    run_sequence(_config(seq, out, end=2, overwrite=True))  # --no-video
    assert sorted(p.name for p in out.iterdir()) == ["disp", "report.md", "run.json"]


def test_overwrite_keeps_a_video_a_run_without_one_cannot_have_written(stereo_sequence, tmp_path):
    seq, out = stereo_sequence, tmp_path / "o"
    run_sequence(_config(seq, out, end=2))  # --no-video
    (out / "disparity.mp4").write_bytes(b"mine")
    run_sequence(_config(seq, out, end=3, overwrite=True))
    assert (out / "disparity.mp4").read_bytes() == b"mine"


def test_overwrite_removes_the_pose_files_a_killed_auto_poses_run_did_not_record(stereo_sequence, tmp_path,
                                                                              monkeypatch):
    """Stopped once poses_tum.txt and poses_kitti.txt were written, before run.json named them:
    --overwrite with a pose file kept the old estimated trajectory beside the new run."""
    seq, out = stereo_sequence, tmp_path / "o"
    real = visual_odometry.OnlineTrajectory.write

    def write_then_stop(self, *args: Any, **kwargs: Any):
        real(self, *args, **kwargs)
        raise KeyboardInterrupt

    monkeypatch.setattr(visual_odometry.OnlineTrajectory, "write", write_then_stop)
    with pytest.raises(KeyboardInterrupt):
        run_sequence(_config(seq, out, auto_poses=True))
    assert _record(out)["poses"]["files"] is None and (out / "poses_tum.txt").is_file()
    monkeypatch.undo()
    run_sequence(_config(seq, out, end=2, trajectory=read_poses(seq.poses_tum, "tum"), poses_path=seq.poses_tum,
                         pose_format="tum", overwrite=True))
    assert sorted(p.name for p in out.iterdir()) == ["disp", "report.md", "run.json"]


# ---------------------------------------------------------------- -o in another run's frame folder (5)


def test_a_run_inside_another_run_s_frame_folder_is_refused(stereo_sequence, tmp_path):
    seq, other = stereo_sequence, tmp_path / "other"
    run_sequence(_config(seq, other, end=2))
    before = _tree(other)
    for out, where in ((other / "disp", "is the"), (other / "disp" / "sub", "is in the")):
        with pytest.raises(OutputError) as caught:
            run_sequence(_config(seq, out))
        assert str(caught.value) == (f"-o {out} {where} disp/ folder of the run {other}: the run's files would lie "
                                     "among that run's frames; choose another -o")
    assert _tree(other) == before and not (other / "disp" / "run.json").exists()


def test_runs_holding_names_the_run_a_path_lies_in(stereo_sequence, tmp_path):
    """export-video A -o B/disparity.mp4 replaced B's own video: B is the run that path lies in."""
    from tcstereo_cli.run_folder import runs_holding

    seq = stereo_sequence
    a, b = tmp_path / "A", tmp_path / "B"
    run_sequence(_config(seq, a, end=2))
    run_sequence(_config(seq, b, end=2))
    assert runs_holding(b / "disparity.mp4") == [b]
    assert runs_holding(b / "disp" / "x.mp4") == [b]
    assert runs_holding(tmp_path / "elsewhere.mp4") == []
    (tmp_path / "data" / "disp").mkdir(parents=True)
    (tmp_path / "data" / "run.json").write_text('{"experiment": 1}')  # another tool's: no run
    assert runs_holding(tmp_path / "data" / "disparity.mp4") == []


# ---------------------------------------------------------------- --resume checks every file of a frame (6)


def test_resume_redoes_a_recorded_frame_that_lost_its_depth_cloud_or_left_frame(stereo_sequence, tmp_path):
    seq, out = stereo_sequence, tmp_path / "o"
    options = dict(formats=("png", "npy"), depth=True, ply=True, rgb=True)
    run_sequence(_config(seq, out, **options))
    whole = _tree(out)
    (out / "depth" / "000001.npy").unlink()
    (out / "ply" / "000001.ply").unlink()
    (out / "rgb" / "000002.png").write_bytes(b"")
    cloud = out / "ply" / "000003.ply"
    cloud.write_bytes(cloud.read_bytes()[: len(cloud.read_bytes()) // 2])
    result = run_sequence(_config(seq, out, resume=True, **options))
    assert result.written == [1, 2, 3]
    assert _tree(out) == whole and _record(out)["complete"] is True


# ---------------------------------------------------------------- a later frame stopped half written (7)


def test_ctrl_c_while_a_later_frame_is_written_leaves_none_of_its_files(stereo_sequence, tmp_path, monkeypatch):
    seq, out = stereo_sequence, tmp_path / "o"
    options = dict(formats=("png", "npy"), depth=True, rgb=True)
    run_sequence(_config(seq, tmp_path / "whole", **options))
    _at_frame(monkeypatch, "write_depth", 2, _interrupt)  # disp/000002.png and .npy are written, not depth
    with pytest.raises(KeyboardInterrupt):
        run_sequence(_config(seq, out, **options))
    assert _record(out)["frames_done"] == [0, 1]
    assert sorted(_tree(out)) == sorted(f"{sub}/{i:06d}.{ext}" for sub, ext in (("depth", "npy"), ("depth", "png"),
                                                                                 ("disp", "npy"), ("disp", "png"),
                                                                                 ("rgb", "png")) for i in (0, 1))
    monkeypatch.undo()
    assert run_sequence(_config(seq, out, resume=True, **options)).written == [2, 3]
    assert _tree(out) == _tree(tmp_path / "whole")


def test_ctrl_c_while_a_resumed_frame_is_written_leaves_none_of_its_files(stereo_sequence, tmp_path, monkeypatch):
    seq, out = stereo_sequence, tmp_path / "o"
    options = dict(formats=("png", "npy"), depth=True)
    _at_frame(monkeypatch, "write_depth", 1, _interrupt)
    with pytest.raises(KeyboardInterrupt):
        run_sequence(_config(seq, out, **options))
    monkeypatch.undo()
    _at_frame(monkeypatch, "write_depth", 2, _interrupt)
    with pytest.raises(KeyboardInterrupt):
        run_sequence(_config(seq, out, resume=True, **options))
    assert _record(out)["frames_done"] == [0, 1]
    assert not any(p.name.startswith("000002") for p in out.rglob("*"))


# ---------------------------------------------------------------- formats in another order (9)


def test_resume_takes_the_formats_in_another_order_and_names_other_ones(stereo_sequence, tmp_path):
    seq, out = stereo_sequence, tmp_path / "o"
    run_sequence(_config(seq, out, formats=("png", "npy")))
    result = run_sequence(_config(seq, out, formats=("npy", "png"), resume=True))
    assert result.written == [] and result.unchanged
    assert _record(out)["settings"]["outputs"]["formats"] == ["png", "npy"]
    with pytest.raises(InputError) as caught:
        run_sequence(_config(seq, out, formats=("pfm", "png"), resume=True))
    assert str(caught.value) == (f"--resume: {out / 'run.json'} was made with other options: --format png,npy then "
                                 "pfm,png; give the same options, or use --overwrite for a fresh run, or another -o")


# ---------------------------------------------------------------- files made from the earlier run (10)


def test_overwrite_warns_of_the_files_it_leaves_beside_the_new_run(stereo_sequence, tmp_path):
    """``tcstereo fuse RUN -o RUN/scene.ply`` then ``run ... --overwrite``: the old fused cloud stayed
    beside the new run without a word."""
    seq, out = stereo_sequence, tmp_path / "o"
    run_sequence(_config(seq, out))
    (out / "scene.ply").write_bytes(b"fused from the earlier run")
    said: list[str] = []
    run_sequence(_config(seq, out, end=2, overwrite=True), warn=said.append)
    expected = (f"--overwrite removed the earlier run's files from {out}, and left 1 other name there that it did not "
                "write (scene.ply): remove any made from that run (a fused cloud, an exported video, an eval "
                "report), which the new run's files do not match")
    assert expected in said and expected in _record(out)["warnings"]
    assert (out / "scene.ply").read_bytes() == b"fused from the earlier run"


def test_an_output_folder_named_through_a_link_and_dot_dot_is_not_taken_for_removed(tmp_path):
    """``-o dd/lnk/../out2``, ``lnk`` a link to ``elsewhere/d``: the kernel makes ``elsewhere/out2``,
    while the folder check looked at ``dd/out2`` (the path normalised as text) and stopped the run:
    'the output folder ... was removed while the run wrote into it'."""
    from tcstereo_cli.io.atomic import atomic_write, kept_folder

    (tmp_path / "elsewhere" / "d").mkdir(parents=True)
    (tmp_path / "dd").mkdir()
    (tmp_path / "dd" / "lnk").symlink_to(tmp_path / "elsewhere" / "d")
    out = tmp_path / "dd" / "lnk" / ".." / "out2"
    out.mkdir()
    with kept_folder(out, "the run"):
        with atomic_write(out / "disp" / "000000.txt", "w") as f:
            f.write("x")
    assert (tmp_path / "elsewhere" / "out2" / "disp" / "000000.txt").read_text() == "x"
    assert not (tmp_path / "dd" / "out2").exists()


def test_the_cleanup_keeps_no_path_of_the_frames_after_the_first(tmp_path):
    """Every finished frame's paths were appended to a list only a run stopped before its first frame
    reads: 120,000 Path objects (2 KB a frame) for 20,000 frames of six files."""
    from tcstereo_cli.run_folder import FirstFrameCleanup

    cleanup = FirstFrameCleanup(tmp_path, created=False)
    for i in range(100):
        cleanup.wrote(*(tmp_path / f"sub{k}" / f"{i:06d}.x" for k in range(6)))
        cleanup.frame_finished()
    assert len(cleanup.files) == 6 and cleanup.frame == []


def test_the_overwrite_warning_leaves_out_the_run_s_own_inputs(stereo_sequence, tmp_path):
    """A run of ``left right`` into ``-o .`` then ``--overwrite`` warned of 'left, right' as files
    left beside the new run: they are its inputs."""
    import shutil

    seq, out = stereo_sequence, tmp_path / "d"
    out.mkdir()
    shutil.copytree(seq.left, out / "left")
    shutil.copytree(seq.right, out / "right")
    run_sequence(_config(seq, out, left=out / "left", right=out / "right"))
    said: list[str] = []
    run_sequence(_config(seq, out, left=out / "left", right=out / "right", overwrite=True), warn=said.append)
    assert not [w for w in said if "--overwrite removed" in w]


def test_depth_and_left_frame_pngs_are_checked_by_header_and_end_not_decoded(tmp_path, monkeypatch):
    """frame_is_whole decoded every recorded frame's depth and left-frame PNGs at a resume's start."""
    import cv2

    from tcstereo_cli import run_folder

    img = np.zeros((6, 9, 3), np.uint8)
    assert cv2.imwrite(str(tmp_path / "a.png"), img)
    whole = (tmp_path / "a.png").read_bytes()
    (tmp_path / "cut.png").write_bytes(whole[:-3])
    monkeypatch.setattr(cv2, "imread", lambda *a: pytest.fail("decoded"))
    assert run_folder._png_shape(tmp_path / "a.png") == (6, 9, 3)
    assert run_folder._png_shape(tmp_path / "cut.png") is None
    np.save(tmp_path / "d.npy", np.zeros((6, 9), np.float32))
    (tmp_path / "dcut.npy").write_bytes((tmp_path / "d.npy").read_bytes()[:-8])
    assert run_folder._npy_shape(tmp_path / "d.npy") == (6, 9) and run_folder._npy_shape(tmp_path / "dcut.npy") is None
