"""cloud_fusion.py and ``tcstereo fuse``: voxel averages worked by hand, and a run's world clouds fused."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from tcstereo_cli.cli.main import cli
from tcstereo_cli.cloud_fusion import VoxelFusion
from tcstereo_cli.errors import InputError
from tcstereo_cli.io.disparity import read_ply, write_ply
from tcstereo_cli.io.poses import read_poses


def _two_clouds() -> list[tuple[np.ndarray, np.ndarray]]:
    """By hand, 1 cm voxels: A's two points and B's first share the voxel [0, 0.01)^3; B's second
    is alone in another; A's third sits just below 0 on x, so in the voxel of x index -1."""
    a = (np.array([[0.001, 0.001, 0.001], [0.003, 0.002, 0.001], [-0.001, 0.005, 0.005]]),
         np.array([[10, 20, 30], [30, 40, 50], [0, 0, 0]], dtype=np.uint8))
    b = (np.array([[0.005, 0.006, 0.004], [0.5, 0.5, 0.5]]), np.array([[50, 60, 70], [255, 255, 255]], dtype=np.uint8))
    return [a, b]


@pytest.mark.parametrize("merge_rows", [2_000_000, 1])  # merged once at the end, or after every cloud
def test_voxels_average_their_points_and_count_the_clouds(merge_rows: int) -> None:
    fusion = VoxelFusion(0.01, merge_rows=merge_rows)
    for points, colors in _two_clouds():
        fusion.add(points, colors)
    everything = fusion.result(min_frames=1)
    assert len(everything.points) == 3 and sorted(everything.n_points.tolist()) == [1, 1, 3]
    shared = fusion.result(min_frames=2)
    assert shared.n_frames.tolist() == [2] and shared.n_points.tolist() == [3]
    np.testing.assert_allclose(shared.points[0], [0.003, 0.003, 0.002], atol=1e-7)  # (0.001+0.003+0.005)/3, ...
    assert shared.colors.tolist() == [[30, 40, 50]]


def test_a_cloud_without_colour_and_bad_points() -> None:
    fusion = VoxelFusion(0.01)
    fusion.add(np.array([[0.001, 0.001, 0.001], [np.nan, 0.0, 0.0]]), np.array([[9, 9, 9], [1, 1, 1]], dtype=np.uint8))
    fusion.add(np.array([[0.002, 0.002, 0.002]]))
    fused = fusion.result(min_frames=2)
    assert fused.colors is None and fused.n_points.tolist() == [2]  # the NaN point was skipped
    with pytest.raises(ValueError, match="voxel_m must be positive"):
        VoxelFusion(0.0)


def test_read_ply_reads_what_write_ply_writes_and_names_bad_files(tmp_path: Path) -> None:
    points = np.array([[0.5, -1.25, 2.0], [3.0, 4.0, 5.5]], dtype=np.float32)
    colors = np.array([[1, 2, 3], [250, 251, 252]], dtype=np.uint8)
    got_p, got_c = read_ply(write_ply(tmp_path / "a.ply", points, colors))
    np.testing.assert_array_equal(got_p, points)
    np.testing.assert_array_equal(got_c, colors)
    assert read_ply(write_ply(tmp_path / "b.ply", points))[1] is None
    # another tool's cloud: a comment, float64 coordinates, an alpha channel
    rec = np.zeros(2, dtype=[("x", "<f8"), ("y", "<f8"), ("z", "<f8"), ("red", "u1"), ("green", "u1"), ("blue", "u1"),
                             ("alpha", "u1")])
    for k, axis in enumerate("xyz"):
        rec[axis] = points[:, k]
    rec["red"], rec["green"], rec["blue"] = colors.T
    header = ("ply\nformat binary_little_endian 1.0\ncomment written elsewhere\nelement vertex 2\n"
              + "".join(f"property double {a}\n" for a in "xyz")
              + "".join(f"property uchar {c}\n" for c in ("red", "green", "blue", "alpha")) + "end_header\n")
    (tmp_path / "other.ply").write_bytes(header.encode() + rec.tobytes())
    got_p, got_c = read_ply(tmp_path / "other.ply")
    np.testing.assert_array_equal(got_p, points)
    np.testing.assert_array_equal(got_c, colors)
    (tmp_path / "ascii.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n")
    with pytest.raises(InputError, match="ascii.ply: only binary little-endian PLY"):
        read_ply(tmp_path / "ascii.ply")
    short = (tmp_path / "a.ply").read_bytes()[:-5]
    (tmp_path / "short.ply").write_bytes(short)
    with pytest.raises(InputError, match="short.ply: 2 vertices of 15 bytes announced, 25 bytes follow"):
        read_ply(tmp_path / "short.ply")
    with pytest.raises(InputError, match="missing.ply: point cloud not found"):
        read_ply(tmp_path / "missing.ply")


def _run(*args: object):
    return CliRunner().invoke(cli, [str(a) for a in args])


def test_fuse_a_run_s_world_clouds_of_a_plane(stereo_sequence, tmp_path: Path) -> None:
    """The generated sequence's fronto-parallel plane, seen from four poses 4 cm apart along x
    (2 px of image shift a frame at 1 m):
    in world coordinates the four clouds overlap, so fused they give one layer at the plane's
    depth, the overlap seen by all four frames and each strip at the sides by fewer."""
    seq = stereo_sequence
    out = tmp_path / "run"
    result = _run("run", seq.left, seq.right, "-o", out, "--calib", seq.calib, "--poses", seq.poses_tum,
                  "--method", "sgbm", "--max-disp", "16", "--fill", "--no-video", "-q", "--ply", "--ply-frame", "world")
    assert result.exit_code == 0, result.output
    clouds = [read_ply(out / "ply" / f"{k:06d}.ply")[0] for k in range(4)]
    camera_x = read_poses(seq.poses_tum).T_world_cam[:, 0, 3]
    assert camera_x[1] == pytest.approx(0.04)
    # the clouds move with the camera (world coordinates), each by its pose, within a pixel's width (2 cm)
    np.testing.assert_allclose([np.median(c[:, 0]) for c in clouds], np.median(clouds[0][:, 0]) + camera_x, atol=0.02)
    voxel = 0.05
    fused_path = tmp_path / "fused.ply"
    result = _run("fuse", out, "-o", fused_path, "--voxel", voxel, "--min-frames", 1)
    assert result.exit_code == 0, result.output
    assert "clouds/s" in result.output and "frames/s" not in result.output  # the progress counts clouds
    points, colors = read_ply(fused_path)
    assert colors is not None
    assert np.abs(points[:, 2] - seq.depth_m).max() < 0.1 * seq.depth_m
    # one point per occupied voxel: as many as the cells of the union of the four clouds
    union = np.unique(np.floor(np.concatenate(clouds).astype(np.float64) / voxel).astype(np.int64), axis=0)
    assert len(points) == len(union)
    assert _run("fuse", out, "-o", tmp_path / "four.ply", "--voxel", voxel, "--min-frames", 4).exit_code == 0
    all_four = read_ply(tmp_path / "four.ply")[0]
    assert 0 < len(all_four) < len(points)
    # the part seen by every frame lies inside every cloud's x range
    assert all_four[:, 0].min() >= max(c[:, 0].min() for c in clouds) - voxel
    assert all_four[:, 0].max() <= min(c[:, 0].max() for c in clouds) + voxel
    # a fused cloud is not written among the frames' clouds, and one put there is not a frame
    for inside in (out / "ply" / "fused.ply", out / "ply" / "sub" / "fused.ply"):
        result = _run("fuse", out, "-o", inside, "--voxel", voxel)
        assert result.exit_code == 2 and f"is in the ply/ folder of the run {out}" in result.output
    (out / "ply" / "fused.ply").write_bytes(fused_path.read_bytes())
    result = _run("fuse", out, "-o", tmp_path / "again.ply", "--voxel", voxel, "--min-frames", 1, "-q")
    assert result.exit_code == 0 and result.output.startswith("4 clouds,"), result.output
    assert _run("fuse", out / "ply", "-o", tmp_path / "again.ply", "--voxel", voxel, "-q",
                "--overwrite").output.startswith("4 clouds,")


def test_fuse_refuses_camera_clouds_and_impossible_options(stereo_sequence, tmp_path: Path) -> None:
    seq = stereo_sequence
    out = tmp_path / "run"
    assert _run("run", seq.left, seq.right, "-o", out, "--calib", seq.calib, "--method", "sgbm", "--max-disp", "16",
                "--no-video", "-q", "--ply").exit_code == 0
    assert json.loads((out / "run.json").read_text())["settings"]["outputs"]["ply_frame"] == "camera"
    result = _run("fuse", out, "-o", tmp_path / "x.ply")
    assert result.exit_code == 1 and "its point clouds are in camera coordinates" in result.output
    assert "Traceback" not in result.output and not (tmp_path / "x.ply").exists()
    # the same clouds outside the run: files like any other's (a run's ply/ is held to the run's rule)
    loose = tmp_path / "loose"
    shutil.copytree(out / "ply", loose)
    result = _run("fuse", loose / "000000.ply", "-o", tmp_path / "x.ply", "--min-frames", 2)
    assert result.exit_code == 1 and "--min-frames 2 but only 1 point cloud given\n" in result.output
    result = _run("fuse", tmp_path / "nothing", "-o", tmp_path / "x.ply")
    assert result.exit_code == 1 and "nothing: no such file or folder" in result.output
    first = loose / "000000.ply"
    before = first.read_bytes()
    result = _run("fuse", first, loose / "000001.ply", "-o", first)
    assert result.exit_code == 2 and "is one of the inputs; write the result elsewhere" in result.output
    assert first.read_bytes() == before


@pytest.mark.parametrize("voxel", ["inf", "nan", "1e400"])  # 1e400 reads as inf
def test_fuse_refuses_a_voxel_that_is_not_finite(voxel: str, tmp_path: Path) -> None:
    """click's FloatRange(min=0, min_open=True) lets inf and nan through; they reached VoxelFusion
    and ended in a traceback."""
    cloud = write_ply(tmp_path / "a.ply", np.array([[0.0, 0.0, 1.0]], dtype=np.float32))
    result = _run("fuse", cloud, "-o", tmp_path / "x.ply", "--voxel", voxel, "--min-frames", 1)
    assert result.exit_code == 2, result.output
    assert "Invalid value for '--voxel'" in result.output and "is not a finite number" in result.output
    assert "Traceback" not in result.output and len(result.output.strip().splitlines()) == 1
    assert not (tmp_path / "x.ply").exists()
    with pytest.raises(ValueError, match="voxel_m must be positive and finite"):
        VoxelFusion(float(voxel))


def test_fuse_refuses_a_cloud_given_twice(stereo_sequence, tmp_path: Path) -> None:
    """The same file twice counted as two clouds: it passed --min-frames 2 alone, and a run given
    twice weighed every frame double. Compared after resolving links; the refusal names the file."""
    seq = stereo_sequence
    out = tmp_path / "run"
    assert _run("run", seq.left, seq.right, "-o", out, "--calib", seq.calib, "--poses", seq.poses_tum,
                "--method", "sgbm", "--max-disp", "16", "--no-video", "-q", "--ply", "--ply-frame", "world").exit_code == 0
    ply = out / "ply"
    one = ply / "000001.ply"
    link = tmp_path / "link.ply"
    link.symlink_to(one)
    hard = tmp_path / "hard.ply"
    hard.hardlink_to(one)  # another name of the same file, which resolving links does not reveal
    refusals = {
        (one, one): f"{one}: given twice",
        (one, link): f"{link}: given twice (by {one} and by {link})",
        (one, hard): f"{hard}: given twice (by {one} and by {hard})",
        (ply, hard): f"{hard}: given twice (by {ply} and by {hard})",
        (out, out): f"{out}: given twice",
        (out, ply): f"{ply / '000000.ply'}: given twice (by {out} and by {ply})",
        (ply, one): f"{one}: given twice (by {ply} and by {one})",
    }
    for inputs, message in refusals.items():
        result = _run("fuse", *inputs, "-o", tmp_path / "x.ply", "-q")
        assert result.exit_code == 1, (inputs, result.output)
        assert message in result.output and "each cloud can be fused only once" in result.output, result.output
        assert "Traceback" not in result.output and not (tmp_path / "x.ply").exists()
    # distinct clouds still fuse, the run's ply/ folder of world clouds included
    result = _run("fuse", ply, "-o", tmp_path / "x.ply", "--voxel", 0.05, "-q")
    assert result.exit_code == 0 and result.output.startswith("4 clouds,"), result.output


def test_fuse_refuses_a_camera_run_s_ply_folder_and_files(stereo_sequence, tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    """A run with camera-coordinate clouds was refused, but its ply/ folder, or files in it, were
    taken and the frames' clouds overlaid as if they shared a world."""
    seq = stereo_sequence
    out = tmp_path / "run"
    assert _run("run", seq.left, seq.right, "-o", out, "--calib", seq.calib, "--method", "sgbm", "--max-disp", "16",
                "--no-video", "-q", "--ply").exit_code == 0
    ply = out / "ply"
    (tmp_path / "link").symlink_to(ply, target_is_directory=True)
    cases = [(ply,), (ply / "000000.ply", ply / "000001.ply"), (tmp_path / "link",), (tmp_path / "link" / "000002.ply",)]
    for inputs in cases:
        result = _run("fuse", *inputs, "-o", tmp_path / "x.ply", "--min-frames", 1)
        assert result.exit_code == 1, (inputs, result.output)
        assert f"{inputs[0]}: the point clouds of the run " in result.output, result.output
        assert "are in camera coordinates, one frame each" in result.output and "Traceback" not in result.output
        assert not (tmp_path / "x.ply").exists()
    monkeypatch.chdir(ply)  # `tcstereo fuse .` from inside the ply folder
    result = _run("fuse", ".", "-o", tmp_path / "x.ply", "--min-frames", 1)
    assert result.exit_code == 1 and f"the point clouds of the run {out.resolve()} are in camera" in result.output


def _interrupted_after(run_dir: Path, done: list[int]) -> None:
    """Make run_dir's record what a run stopped by Ctrl-C after the frames ``done`` leaves: its
    later files may still be on disk (written after its last record), but frames_done lists ``done``."""
    doc = json.loads((run_dir / "run.json").read_text())
    doc.update(complete=False, error="interrupted", frames_done=done,
               per_frame=[r for r in doc["per_frame"] if r["index"] in done])
    (run_dir / "run.json").write_text(json.dumps(doc))


def test_an_unfinished_run_is_fused_and_scored_on_its_finished_frames_with_a_word(stereo_sequence, tmp_path: Path) -> None:
    """fuse took the clouds of the frames run.json lists without a word that the run stopped, and
    eval scored every disparity file on disk, frame 2 (written after the last record) included."""
    seq = stereo_sequence
    out = tmp_path / "run"
    assert _run("run", seq.left, seq.right, "-o", out, "--calib", seq.calib, "--poses", seq.poses_tum,
                "--method", "sgbm", "--max-disp", "16", "--no-video", "-q", "--ply", "--ply-frame", "world").exit_code == 0
    _interrupted_after(out, [0, 1])
    said = f"the run in {out} did not finish (interrupted): 2 of its 4 frames are done, and "
    result = CliRunner().invoke(cli, ["fuse", str(out), "-o", str(tmp_path / "x.ply"), "--voxel", "0.05", "-q"])
    assert result.exit_code == 0 and "\n2 clouds," in "\n" + result.output, result.output
    assert f"warning: {said}the clouds of those are fused\n" in result.output
    result = CliRunner().invoke(cli, ["eval", str(out), "--poses", str(seq.poses_tum), "--json"])
    assert result.exit_code == 0, result.output
    doc = json.loads(result.output)
    assert [(p["frame"], p["next"]) for p in doc["self_consistency_pairs"]] == [(0, 1)]  # not (1, 2), (2, 3)
    assert f"{said}only those are scored" in doc["notes"]


def test_voxel_fusion_leaves_out_and_counts_points_beyond_its_grid() -> None:
    """A point beyond 2^20 voxels of the origin raised, so one far point refused every cloud; the
    grid holds cube indices -2^20 .. 2^20 - 1 (so x = -2^20 voxels exactly is on it)."""
    fusion = VoxelFusion(1.0)
    assert fusion.reach_m == 2.0**20
    fusion.add(np.array([[0.5, 0.5, 0.5], [2.0**20, 0.0, 0.0], [0.0, -(2.0**20) - 1, 0.0], [-(2.0**20), 0.0, 0.0]]))
    fusion.add(np.array([[0.25, 0.25, 0.25], [np.inf, 0.0, 0.0]]))
    assert (fusion.n_kept, fusion.n_beyond) == (3, 2)  # the inf point is neither
    fused = fusion.result(min_frames=1)
    assert sorted(fused.n_points.tolist()) == [1, 2]
    np.testing.assert_allclose(sorted(fused.points[:, 0].tolist()), [-(2.0**20), 0.375])


def test_fuse_says_how_many_far_points_it_left_out_and_which_option_reaches_them(tmp_path: Path) -> None:
    """One far point made fuse refuse everything, with "2^20 voxels (20971.5)": no unit, no way out."""
    near = np.array([[0.001, 0.001, 1.0], [0.002, 0.001, 1.0]], dtype=np.float32)
    far = np.array([[0.0, 0.0, 25000.0], [-30000.0, 0.0, 5.0]], dtype=np.float32)
    clouds = [write_ply(tmp_path / f"{k}.ply", np.concatenate([near, far])) for k in range(2)]
    beyond = ("farther than 20,971.5 m from the origin along an axis, beyond the voxel grid (2^20 voxels of "
              "0.02 m); a larger --voxel reaches farther")
    result = _run("fuse", *clouds, "-o", tmp_path / "x.ply", "-q")
    assert result.exit_code == 0, result.output
    assert f"warning: 4 points left out: they lie {beyond}\n" in result.output
    assert "2 clouds, 8 points -> 1 point (voxels of 0.02 m reached by at least 2 clouds), without colour" in result.output
    assert len(read_ply(tmp_path / "x.ply")[0]) == 1
    result = _run("fuse", *clouds, "-o", tmp_path / "wide.ply", "--voxel", 0.05, "-q")  # reaches 52,428.8 m
    assert result.exit_code == 0 and "left out" not in result.output, result.output
    only_far = [write_ply(tmp_path / f"far{k}.ply", far) for k in range(2)]
    result = _run("fuse", *only_far, "-o", tmp_path / "y.ply", "-q")
    assert result.exit_code == 1 and f"Error: every point of the 2 clouds lies {beyond}\n" in result.output
    assert not (tmp_path / "y.ply").exists()


def test_fuse_writes_singulars_for_one_cloud_and_one_point(tmp_path: Path) -> None:
    """"1 clouds, 1 points -> 1 points (... at least 1 clouds)"."""
    cloud = write_ply(tmp_path / "a.ply", np.array([[0.0, 0.0, 1.0]], dtype=np.float32))
    result = _run("fuse", cloud, "-o", tmp_path / "x.ply", "--min-frames", 1, "-q")
    assert result.exit_code == 0, result.output
    assert result.output.startswith("1 cloud, 1 point -> 1 point (voxels of 0.02 m reached by at least 1 cloud)")


def _world_run(seq, out: Path) -> Path:
    """``out``: a sgbm run of the generated sequence with world point clouds."""
    result = _run("run", seq.left, seq.right, "-o", out, "--calib", seq.calib, "--poses", seq.poses_tum, "--method",
                  "sgbm", "--max-disp", "16", "--no-video", "-q", "--ply", "--ply-frame", "world")
    assert result.exit_code == 0, result.output
    return out


def test_fuse_writes_only_a_ply_and_nothing_a_run_recorded(stereo_sequence, tmp_path: Path) -> None:
    """-o run/run.json replaced the run's record with a cloud, -o run/disp/000000.png a
    disparity map, and -o x.txt was taken (exit 0 each)."""
    seq = stereo_sequence
    out = _world_run(seq, tmp_path / "run")
    record = (out / "run.json").read_bytes()
    for name in (out / "run.json", out / "disp" / "000000.png", tmp_path / "x.txt"):
        result = _run("fuse", out, "-o", name, "-q")
        assert result.exit_code == 2, (name, result.output)
        assert f"{name}: the fused cloud is a PLY file; name it .ply" in result.output
    link = tmp_path / "record.ply"
    link.symlink_to(out / "run.json")
    refusals = {
        out / "disp" / "x.ply": f"{out / 'disp' / 'x.ply'} is in the disp/ folder of the run {out}; write the result "
                                f"elsewhere (such as {out / 'fused.ply'})",
        seq.left / "x.ply": f"{seq.left / 'x.ply'} is in {seq.left.resolve()}, an input of the run {out}",
        link: f"{link} is the run.json of the run {out}",
    }
    for name, message in refusals.items():
        result = _run("fuse", out, "-o", name, "-q")
        assert result.exit_code == 2 and message in " ".join(result.output.split()), (name, result.output)
    assert (out / "run.json").read_bytes() == record and not (out / "disp" / "x.ply").exists()
    assert not (seq.left / "x.ply").exists() and link.is_symlink()
    assert _run("fuse", out, "-o", out / "fused.ply", "--voxel", 0.05, "-q").exit_code == 0  # beside the run's files


def test_fuse_replaces_an_existing_output_only_with_overwrite(stereo_sequence, tmp_path: Path) -> None:
    """An existing -o was replaced without a word."""
    out = _world_run(stereo_sequence, tmp_path / "run")
    target = tmp_path / "scene.ply"
    target.write_bytes(b"keep")
    result = _run("fuse", out, "-o", target, "--voxel", 0.05, "-q")
    assert result.exit_code == 1 and result.output == f"Error: {target} exists; pass --overwrite to replace it\n"
    assert target.read_bytes() == b"keep"
    result = _run("fuse", out, "-o", target, "--voxel", 0.05, "-q", "--overwrite")
    assert result.exit_code == 0, result.output
    assert len(read_ply(target)[0]) > 0


def test_fuse_finds_an_output_it_cannot_write_before_reading_a_cloud(stereo_sequence, tmp_path: Path,
                                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """The unwritable output was found after all the clouds were read and fused (26.7 s for 16)."""
    import errno
    import os

    from tcstereo_cli.io import disparity

    out = _world_run(stereo_sequence, tmp_path / "run")
    reads: list[Path] = []
    real_read = disparity.read_ply
    monkeypatch.setattr(disparity, "read_ply", lambda path: reads.append(path) or real_read(path))
    (tmp_path / "v2.mp4").write_bytes(b"")
    result = _run("fuse", out, "-o", tmp_path / "v2.mp4" / "x.ply", "-q")
    assert result.exit_code == 1 and reads == [], result.output
    assert f"Error: cannot write {tmp_path / 'v2.mp4' / 'x.ply'}: {tmp_path / 'v2.mp4'} is a file, not a folder\n" \
        in result.output
    real_open = os.open

    def read_only(path, flags, *args):
        if flags & os.O_CREAT:
            raise OSError(errno.EROFS, os.strerror(errno.EROFS))
        return real_open(path, flags, *args)

    monkeypatch.setattr(os, "open", read_only)
    result = _run("fuse", out, "-o", tmp_path / "new" / "x.ply", "-q")
    assert result.exit_code == 1 and reads == [], result.output
    assert f"Error: cannot write {tmp_path / 'new' / 'x.ply'}: Read-only file system\n" in result.output
    assert not (tmp_path / "new").exists()  # no temporary left, nor the folder made for the check


def test_fuse_names_the_frames_of_a_run_whose_cloud_is_gone(stereo_sequence, tmp_path: Path) -> None:
    """A cloud of a frame run.json lists as done, deleted since, was skipped without a word."""
    out = _world_run(stereo_sequence, tmp_path / "run")
    (out / "ply" / "000002.ply").unlink()
    result = _run("fuse", out, "-o", tmp_path / "x.ply", "--voxel", 0.05, "-q")
    assert result.exit_code == 0, result.output
    assert (f"warning: {out / 'ply'}: 1 frame the run finished has no cloud here (frame 2); "
            "the other 3 clouds are fused\n") in result.output
    assert "\n3 clouds," in "\n" + result.output
    for k in (0, 1, 3):
        (out / "ply" / f"{k:06d}.ply").unlink()
    result = _run("fuse", out, "-o", tmp_path / "y.ply", "-q")
    assert result.exit_code == 1
    assert f"Error: {out / 'ply'}: none of the 4 frames the run finished has its cloud here\n" in result.output


def test_fuse_of_a_run_that_finished_no_frame_says_so(stereo_sequence, tmp_path: Path) -> None:
    """A run whose run.json lists no frame done was refused as a folder of "no .ply files", though its
    clouds were there: export-video said the run finished no frame (one check for both now)."""
    out = _world_run(stereo_sequence, tmp_path / "run")
    record = json.loads((out / "run.json").read_text())
    record["frames_done"] = []
    (out / "run.json").write_text(json.dumps(record))
    result = _run("fuse", out, "-o", tmp_path / "x.ply", "-q")
    assert result.exit_code == 1
    assert f"Error: {out}: the run finished no frame (run.json frames_done is empty)\n" in result.output


def test_fuse_names_both_names_of_a_cloud_in_one_folder(tmp_path: Path) -> None:
    """A link beside its target in one folder said "FOLDER: given twice", naming neither file."""
    folder = tmp_path / "clouds"
    folder.mkdir()
    for k in range(2):
        write_ply(folder / f"00000{k}.ply", np.array([[0.0, 0.0, 1.0 + k]], dtype=np.float32))
    (folder / "zlink.ply").symlink_to("000000.ply")
    result = _run("fuse", folder, "-o", tmp_path / "x.ply", "--min-frames", 1)
    assert result.exit_code == 1, result.output
    assert result.output == (f"Error: {folder / 'zlink.ply'}: the same file as {folder / '000000.ply'} (both in "
                             f"{folder}); each cloud can be fused only once\n")
    assert not (tmp_path / "x.ply").exists()


def test_fuse_takes_ply_files_of_any_case_from_a_folder(tmp_path: Path) -> None:
    """A folder of A.PLY, B.Ply was "no .ply files", although tcstereo run takes .PNG frames."""
    folder = tmp_path / "clouds"
    folder.mkdir()
    for name in ("A.PLY", "B.Ply", "c.ply"):
        write_ply(folder / name, np.array([[0.001, 0.001, 1.0]], dtype=np.float32))
    result = _run("fuse", folder, "-o", tmp_path / "x.ply", "-q")
    assert result.exit_code == 0, result.output
    assert result.output.startswith("3 clouds, 3 points -> 1 point"), result.output


def test_fuse_says_how_many_points_without_finite_coordinates_it_left_out(tmp_path: Path) -> None:
    """NaN points were left out without a word, while far points got a note."""
    near = np.array([[0.001, 0.001, 1.0], [np.nan, 0.0, 1.0], [0.0, np.inf, 1.0]], dtype=np.float32)
    clouds = [write_ply(tmp_path / f"{k}.ply", near[: 3 - k]) for k in range(2)]
    result = _run("fuse", *clouds, "-o", tmp_path / "x.ply", "-q")
    assert result.exit_code == 0, result.output
    not_finite = "a coordinate that is not a finite number (NaN or inf)"
    assert f"warning: 3 points left out: they have {not_finite}\n" in result.output
    assert "2 clouds, 5 points -> 1 point" in result.output
    one = write_ply(tmp_path / "one.ply", near[:2])
    result = _run("fuse", one, "-o", tmp_path / "y.ply", "-q", "--min-frames", 1)
    assert f"warning: 1 point left out: it has {not_finite}\n" in result.output
    fusion = VoxelFusion(0.02)
    fusion.add(near)
    assert (fusion.n_kept, fusion.n_beyond, fusion.n_not_finite) == (1, 0, 2)
