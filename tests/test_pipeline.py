"""run_sequence: outputs, geometry of the outputs, validation, interruption and resume."""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tcstereo_cli.errors import InputError, OutputError
from tcstereo_cli.geometry.camera import StereoCalibration
from tcstereo_cli.io.calib import read_calibration
from tcstereo_cli.io.disparity import read_disparity
from tcstereo_cli.io.poses import Trajectory, read_poses
from tcstereo_cli.methods import registry
from tcstereo_cli.methods.registry import MethodOutput, register_method
from tcstereo_cli import pipeline
from tcstereo_cli.pipeline import RunConfig, run_sequence
from tcstereo_cli.preview_video import render_disparity_video


class CountingMethod:
    """A temporal test method: frame k (counted from the stream start) gets disparity
    ``k + 1`` everywhere, plus ``x``-position / 64 so frames differ spatially; raises
    KeyboardInterrupt at the ``interrupt_at``-th step when set."""

    name = "counting"
    temporal = True

    def __init__(self, interrupt_at: int | None = None) -> None:
        self.interrupt_at = interrupt_at
        self.steps = 0
        self.poses: list[Any] = []

    def init_state(self) -> int:
        return 0

    def step(self, left, right, state, calib, T_world_cam):
        if self.interrupt_at is not None and self.steps == self.interrupt_at:
            raise KeyboardInterrupt
        self.steps += 1
        self.poses.append(None if T_world_cam is None else T_world_cam.copy())
        h, w = left.shape[:2]
        disp = np.full((h, w), state + 1, np.float32) + np.arange(w, dtype=np.float32) / 64
        return MethodOutput(disp, {"state": state}), state + 1

    def describe(self) -> dict[str, Any]:
        return {"name": self.name}


class _NoPoseFileCheck:
    """A pose file check that never doubts (for :class:`CountingMethod`, whose disparities are
    not the scene's: the real check lifts them to 3-D to see the motion)."""

    done, doubted_from = True, None

    def __init__(self, calib: Any) -> None:
        pass

    def check(self, *args: Any) -> None:
        return None

    def remember(self, *args: Any) -> None:
        pass


@pytest.fixture
def counting(monkeypatch):
    """Registers ``counting`` (see :class:`CountingMethod`); yields the list of created instances.
    The pose file check is left out: it would judge the file by the counting disparities."""
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    monkeypatch.setattr(pipeline, "PoseFileCheck", _NoPoseFileCheck)
    made: list[CountingMethod] = []

    def factory(interrupt_at: int | None = None) -> CountingMethod:
        m = CountingMethod(interrupt_at)
        made.append(m)
        return m

    register_method("counting", factory, "test method", options=("interrupt_at",))
    return made


def _config(seq, out: Path, **kw) -> RunConfig:
    base = dict(left=seq.left, right=seq.right, out_dir=out, calib=read_calibration(seq.calib), method="sgbm",
                max_disp=16, video=False)
    base.update(kw)
    return RunConfig(**base)


def test_run_writes_disparity_depth_and_run_json(stereo_sequence, tmp_path):
    seq = stereo_sequence
    out = tmp_path / "out"
    result = run_sequence(_config(seq, out, formats=("png", "npy"), depth=True))
    assert result.indices == [0, 1, 2, 3] and result.written == [0, 1, 2, 3]
    for i in range(4):
        d = np.load(out / "disp" / f"{i:06d}.npy")
        assert abs(float(np.median(d[d > 0])) - seq.disparity) <= 1.0
        png = read_disparity(out / "disp" / f"{i:06d}.png")
        np.testing.assert_allclose(png, d, atol=1 / 256)
        depth = np.load(out / "depth" / f"{i:06d}.npy")
        valid = d > 0
        np.testing.assert_allclose(depth[valid], seq.fx * seq.baseline_m / d[valid], rtol=1e-6)
        assert np.all(depth[~valid] == 0)
    doc = json.loads((out / "run.json").read_text())
    assert doc["complete"] is True and doc["frames_done"] == [0, 1, 2, 3]
    left = doc["settings"]["inputs"]["left"]
    assert {k: v for k, v in left.items() if k != "fingerprint"} == {"path": str(seq.left.resolve()), "frames": 4,
                                                                     "size": [48, 64]}
    assert sorted(left["fingerprint"]) == ["files", "newest_ns", "sha256"] and left["fingerprint"]["files"] == 4
    assert doc["settings"]["method"]["options"] == {"max_disp": 16}
    assert doc["settings"]["method"]["description"]["name"] == "sgbm"
    assert [r["index"] for r in doc["per_frame"]] == [0, 1, 2, 3]
    assert [r["input"] for r in doc["per_frame"]] == [[f"{i:06d}.png"] * 2 for i in range(4)]
    assert all(r["ms"] >= 0 and "valid_fraction" in r["info"] for r in doc["per_frame"])
    assert set(doc["versions"]) >= {"tcstereo", "python", "numpy", "opencv", "torch"}


def test_scale_resizes_frames_and_calibration_and_max_disp(stereo_sequence, tmp_path, counting):
    out = tmp_path / "out"
    run_sequence(_config(stereo_sequence, out, scale=0.5, method="sgbm", max_disp=32))
    d = read_disparity(out / "disp" / "000000.png")
    assert d.shape == (24, 32)
    doc = json.loads((out / "run.json").read_text())
    # fx 50 -> 25; cx 31.5 -> (31.5 + 0.5) * 0.5 - 0.5 = 15.5; the search range halves with the frames
    assert doc["settings"]["calibration"] == {"fx": 25.0, "fy": 25.0, "cx": 15.5, "cy": 11.5, "baseline_m": 0.1}
    assert doc["settings"]["method"]["options"] == {"max_disp": 16.0}
    # half-size frames have half the disparity
    assert abs(float(np.median(d[d > 0])) - stereo_sequence.disparity / 2) <= 1.0
    # the default search range is 128 px of the input frames too: 256 at --scale 2, none given at 1
    run_sequence(_config(stereo_sequence, tmp_path / "x2", scale=2.0, method="sgbm", max_disp=None))
    assert json.loads((tmp_path / "x2" / "run.json").read_text())["settings"]["method"]["options"] == {"max_disp": 256.0}
    run_sequence(_config(stereo_sequence, tmp_path / "x1", method="sgbm", max_disp=None))
    assert json.loads((tmp_path / "x1" / "run.json").read_text())["settings"]["method"]["options"] == {}


def test_start_end_stride_keep_the_input_frame_index(stereo_sequence, tmp_path):
    out = tmp_path / "out"
    result = run_sequence(_config(stereo_sequence, out, start=1, end=4, stride=2))
    assert result.indices == [1, 3]
    assert sorted(p.name for p in (out / "disp").iterdir()) == ["000001.png", "000003.png"]


def test_poses_reach_the_method_by_frame_index(stereo_sequence, tmp_path, counting):
    traj = read_poses(stereo_sequence.poses_kitti)
    run_sequence(_config(stereo_sequence, tmp_path / "o", method="counting", max_disp=None, trajectory=traj,
                         poses_path=stereo_sequence.poses_kitti, pose_format="kitti", start=1, stride=2))
    got = counting[0].poses
    assert len(got) == 2
    np.testing.assert_allclose(got[0], traj[1])
    np.testing.assert_allclose(got[1], traj[3])
    assert got[1][0, 3] == pytest.approx(3 * 0.04)


def read_ply(path: Path) -> np.ndarray:
    """The vertices of a binary PLY as ``tcstereo run`` writes it: a record array ``x y z r g b``."""
    header, body = path.read_bytes().split(b"end_header\n", 1)
    n = int(header.split(b"element vertex ")[1].split()[0])
    rec = np.frombuffer(body, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("r", "u1"), ("g", "u1"), ("b", "u1")])
    assert len(rec) == n
    return rec


def test_ply_holds_the_valid_pixels_at_the_true_depth(stereo_sequence, tmp_path):
    out = tmp_path / "out"
    run_sequence(_config(stereo_sequence, out, ply=True, formats=("npy",)))
    d = np.load(out / "disp" / "000000.npy")
    rec = read_ply(out / "ply" / "000000.ply")
    assert len(rec) == int((d > 0).sum())  # 48x64 is below the subsampling threshold: every valid pixel
    np.testing.assert_allclose(np.median(rec["z"]), stereo_sequence.depth_m, rtol=0.2)
    # the first valid pixel in raster order: X = (x - cx) * Z / fx
    ys, xs = np.nonzero(d > 0)
    z0 = 50.0 * 0.1 / d[ys[0], xs[0]]
    assert rec["x"][0] == pytest.approx((xs[0] - stereo_sequence.cx) * z0 / 50.0, rel=1e-5)


def test_ply_step_thins_large_frames_and_says_so(stereo_sequence, tmp_path):
    """64x48 frames x 6 = 384x288, 110,592 pixels: by default one pixel of each 2x2 block, the
    even rows and columns; --ply-step 1 keeps every valid pixel. run.json and report.md say which."""
    from tcstereo_cli.pipeline import ply_grid_step

    assert [ply_grid_step(hw) for hw in ((48, 64), (288, 384), (480, 640), (720, 1280))] == [1, 2, 2, 4]
    for step, name in ((None, "auto"), (1, "all"), (3, "three")):
        out = tmp_path / name
        run_sequence(_config(stereo_sequence, out, ply=True, formats=("npy",), scale=6.0, end=1, ply_step=step))
        d = np.load(out / "disp" / "000000.npy")
        k = 2 if step is None else step
        assert len(read_ply(out / "ply" / "000000.ply")) == int((d[::k, ::k] > 0).sum())
        assert json.loads((out / "run.json").read_text())["settings"]["outputs"]["ply_step"] == k
        every = "every pixel" if k == 1 else f"one pixel of each {k}x{k} block"
        assert f"`ply/` (camera coordinates, {every})" in (out / "report.md").read_text()
    with pytest.raises(InputError, match="--ply-step 2 is for point clouds; pass --ply as well"):
        run_sequence(_config(stereo_sequence, tmp_path / "x", ply_step=2))
    with pytest.raises(InputError, match=r"--ply-step 49 is larger than the 64x48 frames: a cloud would hold one "):
        run_sequence(_config(stereo_sequence, tmp_path / "y", ply=True, ply_step=49))
    assert not (tmp_path / "y").exists()


def test_validation_errors(stereo_sequence, make_sequence, tmp_path):
    seq = stereo_sequence
    with pytest.raises(InputError, match="poses given without calibration"):
        run_sequence(_config(seq, tmp_path / "a", calib=None, trajectory=read_poses(seq.poses_tum)))
    short = Trajectory(np.tile(np.eye(4), (3, 1, 1)))
    with pytest.raises(InputError, match="3 poses for 4 frames"):
        run_sequence(_config(seq, tmp_path / "b", trajectory=short, poses_path=Path("p.txt")))
    with pytest.raises(InputError, match="--depth needs a calibration"):
        run_sequence(_config(seq, tmp_path / "c", calib=None, depth=True))
    with pytest.raises(InputError, match="--start 9 is past the last frame"):
        run_sequence(_config(seq, tmp_path / "d", start=9))
    other = make_sequence(tmp_path / "other", n_frames=3)
    with pytest.raises(InputError, match="has 4 frames but right .* has 3"):
        run_sequence(_config(seq, tmp_path / "e", right=other.right))
    with pytest.raises(InputError, match="--format"):
        run_sequence(_config(seq, tmp_path / "f", formats=("jpg",)))
    middlebury = tmp_path / "calib.txt"  # the rig of the 64x48 sequence, with a disparity offset of 10 px
    middlebury.write_text("cam0=[50 0 31.5; 0 50 23.5; 0 0 1]\ncam1=[50 0 41.5; 0 50 23.5; 0 0 1]\n"
                          "doffs=10\nbaseline=100\nwidth=64\nheight=48\n")
    for extra, flags in (({"depth": True}, "--depth"), ({"ply": True, "trajectory": read_poses(seq.poses_tum)},
                                                        "--ply, --poses")):
        with pytest.raises(InputError, match=rf"calib.txt: Middlebury doffs 10 px: .* which {flags} here would get"):
            run_sequence(_config(seq, tmp_path / "m", calib=read_calibration(middlebury), calib_source=str(middlebury),
                                 **extra))
    run_sequence(_config(seq, tmp_path / "m", calib=read_calibration(middlebury), calib_source=str(middlebury)))
    with pytest.raises(InputError, match="--ply-frame world is for point clouds; pass --ply as well"):
        run_sequence(_config(seq, tmp_path / "f", ply_frame="world", trajectory=read_poses(seq.poses_tum)))
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputError, match="cannot create output folder"):
        run_sequence(_config(seq, tmp_path / "file" / "out"))
    # 64x48 frames: a quarter is too narrow for any method, 200x too large; refused before -o is made
    with pytest.raises(InputError, match=r"frames are 16x12 px \(--scale 0.25 of 64x48; it is a factor"):
        run_sequence(_config(seq, tmp_path / "g", scale=0.25))
    with pytest.raises(InputError, match=r"frames are 12800x9600 px .* up to 8192 px a side"):
        run_sequence(_config(seq, tmp_path / "h", scale=200))
    assert not (tmp_path / "g").exists() and not (tmp_path / "h").exists()


def test_an_implausible_calibration_is_warned_about_and_recorded(stereo_sequence, tmp_path):
    seq = stereo_sequence
    good = read_calibration(seq.calib)
    heard: list[str] = []
    run_sequence(_config(seq, tmp_path / "ok"), warn=heard.append)
    assert heard == [] and json.loads((tmp_path / "ok" / "run.json").read_text())["warnings"] == []
    # millimetres read as metres, and a principal point for frames three times as large (64x48 here)
    odd = StereoCalibration(good.fx, good.fy, 3 * (good.cx + 0.5) - 0.5, good.cy, 100.0)
    run_sequence(_config(seq, tmp_path / "odd", calib=odd), warn=heard.append)
    assert len(heard) == 2
    assert heard[0].startswith("the baseline is 100 m; if the calibration is in millimetres")
    assert heard[1] == "the principal point (95.5, 23.5) lies outside the 64x48 frames; is the calibration for another image size?"
    assert json.loads((tmp_path / "odd" / "run.json").read_text())["warnings"] == heard
    heard.clear()  # metres where millimetres are read: a Middlebury baseline=0.2
    run_sequence(_config(seq, tmp_path / "short", calib=StereoCalibration(good.fx, good.fy, good.cx, good.cy, 0.0002)),
                 warn=heard.append)
    assert heard == ["the baseline is 0.0002 m; if it was given in metres where millimetres are read (Middlebury's "
                     "baseline=), depth and point clouds come out 1000x too near"]
    heard.clear()  # given as flags (--fx ... --baseline): no file to name ("flags: the baseline is ...")
    run_sequence(_config(seq, tmp_path / "flags", calib=odd, calib_source="flags"), warn=heard.append)
    assert heard[0].startswith("the baseline is 100 m; if the calibration is in millimetres") and len(heard) == 2
    heard.clear()  # the calibration of frames half as large (32x24): the point sits at the top-left quarter
    run_sequence(_config(seq, tmp_path / "half", calib=good.scaled(0.5)), warn=heard.append)
    assert heard == ["the principal point (15.5, 11.5) lies far from the centre of the 64x48 frames, where a lens's "
                     "usually is (it would be central in 32x24 frames); is the calibration for another image size?"]


def test_a_calibration_file_for_frames_of_another_size_is_scaled_to_them_or_refused(stereo_sequence, tmp_path):
    """A Middlebury file stating width=128 height=96 (the 64x48 camera at twice the size): scaled,
    so depth is right, with a warning; one for another aspect ratio is refused."""
    seq = stereo_sequence
    good = read_calibration(seq.calib)
    big = good.scaled(2.0)

    def middlebury(name: str, w: int, h: int) -> Path:
        K = f"[{big.fx} 0 {big.cx}; 0 {big.fy} {big.cy}; 0 0 1]"
        path = tmp_path / name
        path.write_text(f"cam0={K}\ncam1={K}\ndoffs=0\nbaseline={1000 * big.baseline_m}\nwidth={w}\nheight={h}\n")
        return path

    heard: list[str] = []
    twice = middlebury("twice.txt", 128, 96)
    run_sequence(_config(seq, tmp_path / "a", calib=read_calibration(twice), calib_source=str(twice), depth=True,
                         formats=("npy",)), warn=heard.append)
    assert heard == [f"{twice}: the calibration is for 128x96 frames; it is scaled to these 64x48 ones"]
    recorded = json.loads((tmp_path / "a" / "run.json").read_text())["settings"]["calibration"]
    for key in ("fx", "fy", "cx", "cy", "baseline_m"):
        assert recorded[key] == pytest.approx(getattr(good, key), abs=1e-9), key
    d, depth = (np.load(tmp_path / "a" / sub / "000000.npy") for sub in ("disp", "depth"))
    np.testing.assert_allclose(depth[d > 0] * d[d > 0], good.fx * good.baseline_m, rtol=1e-5)
    wide = middlebury("wide.txt", 128, 64)
    with pytest.raises(InputError, match=r"wide\.txt: the calibration is for 128x64 frames, these are 64x48 "
                                         r"\(another aspect ratio\)"):
        run_sequence(_config(seq, tmp_path / "b", calib=read_calibration(wide), calib_source=str(wide)))
    assert not (tmp_path / "b").exists()


def test_a_rig_that_cannot_be_rectified_is_refused_naming_its_file(stereo_sequence, tmp_path):
    from tcstereo_cli.geometry.rectify import StereoRig

    good = read_calibration(stereo_sequence.calib)
    swapped = StereoRig(good.K, np.zeros(5), good.K, np.zeros(5), np.eye(3), np.array([0.2, 0.0, 0.0]))
    with pytest.raises(InputError) as err:
        run_sequence(_config(stereo_sequence, tmp_path / "o", calib=swapped, calib_source="rig.yml"))
    # swapping LEFT and RIGHT, as it once advised, gives the same refusal: it names what to look at in the file
    assert str(err.value) == (
        "rig.yml: the stereo rig's right camera is to the left of the left one (T = [0.2, 0.0, 0.0], whose x is minus "
        "the baseline for a left-right rig: X_right = R X_left + T, as cv2.stereoCalibrate gives them): is T's sign "
        "flipped, are R and T the other way round (the left camera's pose in the right one's, as an inverted Kalibr "
        "T_cn_cnm1), or are the cameras swapped in the file? Giving LEFT and RIGHT the other way round does not "
        "change which camera the file calls the left one")


def test_rows_that_do_not_line_up_after_a_rig_s_rectification_put_its_r_and_t_in_doubt(make_sequence, tmp_path):
    """Views rectified already, run with a rig whose R turns 3 deg about x: the rectification turns
    them apart by that and the rows are 2.9 px off; the warning asked whether the calibration was that
    of these frames, never about R and T (a transposed R gave 11.9 px on 320x240 views, exit 0)."""
    from tcstereo_cli.geometry.rectify import StereoRig

    seq = make_sequence(tmp_path / "seq", n_frames=2, height=120, width=160, disparity=8)
    good = read_calibration(seq.calib)
    a = np.radians(3.0)
    turned = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(a), -np.sin(a)], [0.0, np.sin(a), np.cos(a)]])
    rig = StereoRig(good.K, np.zeros(5), good.K, np.zeros(5), turned, np.array([-good.baseline_m, 0.0, 0.0]))
    heard: list[str] = []
    run_sequence(_config(seq, tmp_path / "o", calib=rig), warn=heard.append)
    rows = json.loads((tmp_path / "o" / "run.json").read_text())["row_check"]
    assert rows["median_offset_px"] == pytest.approx(2.9, abs=0.2) and rows["matches"] >= 20
    assert heard == [f"the views' rows do not line up: median vertical offset {rows['median_offset_px']:.1f} px over "
                     f"{rows['matches']} matches in frame 0: is the rig that of these cameras (K1 and K2 swapped, R "
                     "transposed, R and T the other way round?), LEFT and RIGHT in that order?"]


def test_a_rig_s_calibration_is_checked_on_its_cameras_not_on_the_rectified_views(make_sequence, tmp_path):
    """A correct rig whose right camera is toed in by 0.3 rad: the rectified principal point moves to
    x 43.5 of 160 px with the turn, and the run said the calibration looked made "for another image
    size"; a rig in millimetres was said to be so without naming its file."""
    from tcstereo_cli.geometry.rectify import StereoRig

    seq = make_sequence(tmp_path / "seq", n_frames=2, height=120, width=160, disparity=8)
    good = read_calibration(seq.calib)
    a = 0.3
    toed = np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])
    heard: list[str] = []
    rig = StereoRig(good.K, np.zeros(5), good.K, np.zeros(5), toed, np.array([-0.2, 0.0, 0.0]))
    run_sequence(_config(seq, tmp_path / "toed", calib=rig, calib_source="rig.yml"), warn=heard.append)
    doc = json.loads((tmp_path / "toed" / "run.json").read_text())
    assert doc["settings"]["calibration"]["cx"] == pytest.approx(43.5, abs=0.5)  # the rectified views'
    assert not any("principal point" in w for w in heard), heard
    heard.clear()
    mm = StereoRig(good.K, np.zeros(5), good.K, np.zeros(5), np.eye(3), np.array([-200.0, 0.0, 0.0]))
    run_sequence(_config(seq, tmp_path / "mm", calib=mm, calib_source="rig.yml"), warn=heard.append)
    assert [w for w in heard if "baseline" in w] == [
        "rig.yml: the baseline is 200 m; if the calibration is in millimetres, depth and point clouds come out 1000x "
        "too far (give it in metres)"]
    heard.clear()
    off = StereoRig(good.scaled(0.5).K, np.zeros(5), good.scaled(0.5).K, np.zeros(5), np.eye(3),
                    np.array([-0.2, 0.0, 0.0]))  # the cameras of frames half as large: their principal point is off
    run_sequence(_config(seq, tmp_path / "off", calib=off, calib_source="rig.yml"), warn=heard.append)
    assert any(w.startswith("rig.yml: the principal point (39.5, 29.5) lies far from the centre") for w in heard), heard


def _twelve_bit_views(seq, root: Path) -> dict[str, Path]:
    """``{"left": root/left16, "right": root/right16}``: the sequence's frames x 16 as 16-bit PNGs
    (12-bit samples), with one sample of the left frame 3 beyond 12 bits."""
    import cv2

    views = {}
    for view in ("left", "right"):
        views[view] = root / f"{view}16"
        views[view].mkdir()
        for f in sorted(getattr(seq, view).glob("*.png")):
            img = cv2.imread(str(f), cv2.IMREAD_UNCHANGED).astype(np.uint16) * 16
            if f.name == "000003.png" and view == "left":
                img[0, 0] = 40000  # one sample beyond 12 bits
            assert cv2.imwrite(str(views[view] / f.name), img)
    return views


def test_twelve_bit_frames_in_16_bit_files_run_as_their_8_bit_originals(stereo_sequence, tmp_path):
    """12-bit samples (the 8-bit frames x 16) are read as 12-bit: the disparity is that of the 8-bit
    frames; run.json records the depth and why, and a brighter later frame is reported as clipped."""

    seq = stereo_sequence
    views = _twelve_bit_views(seq, tmp_path)
    heard: list[str] = []
    run_sequence(_config(seq, tmp_path / "eight", formats=("npy",)))
    run_sequence(_config(seq, tmp_path / "twelve", left=views["left"], right=views["right"], formats=("npy",)),
                 warn=heard.append)
    for i in range(4):
        a, b = (np.load(tmp_path / run / "disp" / f"{i:06d}.npy") for run in ("eight", "twelve"))
        both = (a > 0) & (b > 0)
        assert both.mean() > 0.5 and float(np.median(np.abs(a[both] - b[both]))) < 0.1
    doc = json.loads((tmp_path / "twelve" / "run.json").read_text())
    assert doc["settings"]["inputs"]["bit_depth"] == 12
    assert heard == doc["warnings"] and len(heard) == 2
    assert heard[0].startswith(f"the 16-bit frames' largest sample in {views['left'] / '000000.png'}, the frame that "
                               "set their range, is ") and "taken as 12-bit data, 4095 is white" in heard[0]
    assert heard[1].startswith("1 image, the first ") and "000003.png (frame 3), holds samples above" in heard[1]
    assert "rerun with --bit-depth 16" in heard[1]
    assert json.loads((tmp_path / "eight" / "run.json").read_text())["settings"]["inputs"]["bit_depth"] is None
    # the recorded depth is a setting: --resume with the same inputs takes the run, another depth does not
    again = _config(seq, tmp_path / "twelve", left=views["left"], right=views["right"], formats=("npy",), resume=True)
    assert run_sequence(again).written == []
    with pytest.raises(InputError, match="other options: --bit-depth 12 then 16; "):
        run_sequence(dataclasses.replace(again, bit_depth=16))


def test_an_image_clipped_is_counted_once_though_the_preview_video_reads_it_again(stereo_sequence, tmp_path):
    """The preview video reads the left frames again through the views' shared range: the one
    clipped image was counted twice ("2 images, the first ...")."""
    views = _twelve_bit_views(stereo_sequence, tmp_path)
    heard: list[str] = []
    run_sequence(_config(stereo_sequence, tmp_path / "out", left=views["left"], right=views["right"],
                         formats=("npy",), video=True), warn=heard.append)
    assert (tmp_path / "out" / "disparity.mp4").is_file()
    (clipped,) = [w for w in heard if "samples above the 12-bit range" in w]
    assert clipped.startswith(f"1 image, the first {views['left'] / '000003.png'} (frame 3), holds samples above")


def test_a_run_from_a_later_start_takes_that_frame_as_the_first(stereo_sequence, tmp_path):
    """--start 1 on folders whose frame 0 is of another size and brighter (16-bit samples): the
    run was refused ("image is 64x48 but the first frame is 80x60") and would have ranged the
    samples by frame 0; frame 1 now stands for the frames."""
    import cv2

    views = _twelve_bit_views(stereo_sequence, tmp_path)
    for folder in views.values():
        assert cv2.imwrite(str(folder / "000000.png"), np.full((60, 80), 60000, np.uint16))
    heard: list[str] = []
    result = run_sequence(_config(stereo_sequence, tmp_path / "out", left=views["left"], right=views["right"],
                                  formats=("npy",), start=1), warn=heard.append)
    assert result.written == [1, 2, 3]
    doc = json.loads((tmp_path / "out" / "run.json").read_text())
    assert doc["settings"]["inputs"]["bit_depth"] == 12
    assert any(w.startswith("the 16-bit frames' largest sample in ") and
               "/000001.png, the frame that set their range, is " in w and "taken as 12-bit data" in w
               for w in heard), heard


def test_a_grey_view_beside_a_colour_one_gives_the_disparity_of_two_grey_views(stereo_sequence, tmp_path):
    """A grey left camera beside a colour right one: SGBM matched grey against colour (EPE 6.67
    against 5.59 for grey/grey); the colour view is now read as its luma, as the grey view is."""
    import cv2

    seq = stereo_sequence
    grey = {}
    for view in ("left", "right"):
        grey[view] = tmp_path / f"{view}_grey"
        grey[view].mkdir()
        for f in sorted(getattr(seq, view).glob("*.png")):
            assert cv2.imwrite(str(grey[view] / f.name), cv2.cvtColor(cv2.imread(str(f)), cv2.COLOR_BGR2GRAY))
    heard: list[str] = []
    run_sequence(_config(seq, tmp_path / "grey", left=grey["left"], right=grey["right"], formats=("npy",)))
    run_sequence(_config(seq, tmp_path / "mixed", left=grey["left"], formats=("npy",)), warn=heard.append)
    for i in range(seq.n_frames):
        np.testing.assert_array_equal(*(np.load(tmp_path / run / "disp" / f"{i:06d}.npy") for run in ("grey", "mixed")))
    assert [w for w in heard if "grey" in w] == [
        f"left {grey['left']} holds grey frames but right {seq.right} colour ones: both views are read as grey, the "
        "right one's luma in all three channels, as a grey view matched against a colour one gives worse disparity"]
    doc = json.loads((tmp_path / "mixed" / "run.json").read_text())
    assert doc["per_frame"][0]["input"] == ["000000.png", "000000.png"]  # the files' own names


def test_messages_about_one_pose_or_one_frame_say_it_in_the_singular():
    """"1 poses for 3 frames" and "the 1 poses' times": the counts of poses and frames agree with their nouns."""
    from tcstereo_cli.run_poses import match_poses, pose_time_warnings

    one = Trajectory(np.eye(4)[None], timestamps=np.array([0.0]))
    with pytest.raises(InputError, match=r"^poses: 1 pose for 3 frames of the input \(need one pose per frame: 3, "
                                         r"or 2 for the frames processed, or 3 up to the last\)$"):
        match_poses(one, 3, [0, 2])

    class OneFrame:
        timestamps = np.array([5.0])

        def __len__(self) -> int:
            return 1

    (said,) = pose_time_warnings(one, OneFrame())  # type: ignore[arg-type]
    assert said.startswith("the times of the 1 pose (0.000 to 0.000 s) do not overlap the frames' (5.000 to 5.000 s)")


def _time_named_views(seq, root: Path, step: float = 0.1) -> float:
    """``seq``'s frames copied into ``root/left`` and ``root/right``, named by epoch nanoseconds
    ``step`` seconds apart (EuRoC's names); the first frame's time, seconds."""
    import shutil

    t0 = 1_403_636_579.0
    for view in ("left", "right"):
        (root / view).mkdir()
        for k, f in enumerate(sorted(getattr(seq, view).glob("*.png"))):
            shutil.copy(f, root / view / f"{round((t0 + step * k) * 1e9)}.png")
    return t0


def test_poses_whose_times_miss_the_frames_are_taken_in_order_with_a_warning(stereo_sequence, tmp_path, counting):
    """Frames named by epoch time, a TUM file timed from 0 with one pose per frame: pose i goes
    to frame i, and the run says the times do not overlap; overlapping times say nothing."""
    from tcstereo_cli.io.poses import read_poses

    seq = stereo_sequence
    t0 = _time_named_views(seq, tmp_path)
    traj = read_poses(seq.poses_tum)  # times 0.0 .. 0.3 s
    heard: list[str] = []
    cfg = _config(seq, tmp_path / "a", left=tmp_path / "left", right=tmp_path / "right", trajectory=traj,
                  poses_path=seq.poses_tum, method="counting", max_disp=None)
    run_sequence(cfg, warn=heard.append)
    assert heard == ["the times of the 4 poses (0.000 to 0.300 s) do not overlap the frames' (1403636579.000 to "
                     "1403636579.300 s); pose i is taken for frame i, in order: is it the pose file of this recording?"]
    np.testing.assert_allclose(np.stack(counting[-1].poses), traj.T_world_cam)
    shifted = dataclasses.replace(traj, timestamps=traj.timestamps + t0)
    heard.clear()
    run_sequence(dataclasses.replace(cfg, trajectory=shifted, out_dir=tmp_path / "b"), warn=heard.append)
    assert heard == []


def test_a_library_fault_in_a_step_names_the_frame(stereo_sequence, tmp_path, counting, monkeypatch):
    import cv2

    step = CountingMethod.step
    fault: list[BaseException] = [cv2.error("OpenCV(5.1.0) alloc.cpp:73: error: (-4:Insufficient memory) Failed")]

    def fail(self, left, right, state, calib, T_world_cam):
        if state == 2:
            raise fault[0]
        return step(self, left, right, state, calib, T_world_cam)

    monkeypatch.setattr(CountingMethod, "step", fail)
    out = tmp_path / "out"
    with pytest.raises(InputError, match=r"^frame 2: counting on 64x48 frames failed \(OpenCV.*Insufficient memory"):
        run_sequence(_config(seq := stereo_sequence, out, method="counting", max_disp=None))
    assert sorted(p.name for p in (out / "disp").iterdir()) == ["000000.png", "000001.png"]  # kept, whole
    assert read_disparity(out / "disp" / "000001.png").shape == (seq.height, seq.width)
    fault[0] = RuntimeError("CUDA out of memory. Tried to allocate 2.00 GiB")  # what torch.OutOfMemoryError says
    with pytest.raises(InputError, match=r"^frame 2: counting on 64x48 frames ran out of memory; a smaller --scale"):
        run_sequence(_config(seq, tmp_path / "oom", method="counting", max_disp=None))
    fault[0] = RuntimeError("a bug")  # any other fault is not the input's: it is not dressed up as one
    with pytest.raises(RuntimeError, match="a bug"):
        run_sequence(_config(seq, tmp_path / "bug", method="counting", max_disp=None))


def test_max_disp_is_refused_by_a_method_without_it(stereo_sequence, tmp_path, counting):
    with pytest.raises(InputError, match=r"^method 'counting' does not take --max-disp \(it takes: --interrupt-at\)$"):
        run_sequence(_config(stereo_sequence, tmp_path / "o", method="counting", max_disp=32))


def _files(out: Path) -> dict[str, bytes]:
    """Every output file but run.json and report.md, which record times."""
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file() and p.name not in ("run.json", "report.md")}


def _interrupted_sgbm_run(config: RunConfig, frames: int, monkeypatch) -> None:
    """Run ``config`` (SGBM) until Ctrl-C arrives as it starts frame ``frames`` (after that many steps)."""
    from tcstereo_cli.methods import sgbm

    real_step = sgbm.SGBMMethod.step
    calls: list[int] = []

    def failing_step(self, left, right, state, calib=None, T_world_cam=None):
        if len(calls) == frames:
            raise KeyboardInterrupt
        calls.append(1)
        return real_step(self, left, right, state, calib, T_world_cam)

    monkeypatch.setattr(sgbm.SGBMMethod, "step", failing_step)
    with pytest.raises(KeyboardInterrupt):
        run_sequence(config)
    monkeypatch.setattr(sgbm.SGBMMethod, "step", real_step)


def _without_timing(doc: dict[str, Any]) -> dict[str, Any]:
    doc = json.loads(json.dumps(doc))
    doc.pop("timing")
    for rec in doc["per_frame"]:
        rec.pop("ms")
    return doc


def test_interrupted_then_resumed_temporal_run_equals_an_uninterrupted_one(stereo_sequence, tmp_path, counting):
    seq = stereo_sequence
    ref = tmp_path / "ref"
    run_sequence(_config(seq, ref, method="counting", max_disp=None, video=True, formats=("png", "npy")))

    out = tmp_path / "out"
    cfg = _config(seq, out, method="counting", max_disp=None, video=True, formats=("png", "npy"),
                  method_options={})
    # interrupt the 3rd step (frame 2): frames 0 and 1 are finished and recorded
    registry._REGISTRY["counting"] = registry.MethodEntry(
        "counting", lambda: CountingMethod(interrupt_at=2), "test", ()
    )
    with pytest.raises(KeyboardInterrupt):
        run_sequence(cfg)
    doc = json.loads((out / "run.json").read_text())
    assert doc["complete"] is False and doc["frames_done"] == [0, 1] and doc["error"] == "interrupted"
    assert sorted(p.name for p in (out / "disp").iterdir()) == ["000000.npy", "000000.png", "000001.npy", "000001.png"]
    assert not (out / "disparity.mp4").exists()

    resumed: list[CountingMethod] = []

    def factory() -> CountingMethod:
        resumed.append(CountingMethod())
        return resumed[-1]

    registry._REGISTRY["counting"] = registry.MethodEntry("counting", factory, "test", ())
    cfg.resume = True
    result = run_sequence(cfg)
    assert result.written == [2, 3]
    assert resumed[0].steps == 4  # frames 0, 1 replayed to rebuild the state, then 2, 3
    np.testing.assert_allclose(np.load(out / "disp" / "000003.npy")[0, 0], 4.0)  # state after 3 frames + 1
    assert _files(out) == _files(ref)  # every output byte-identical, the video included
    assert _without_timing(json.loads((out / "run.json").read_text())) == _without_timing(
        json.loads((ref / "run.json").read_text())
    )


def test_resumed_sgbm_run_skips_finished_frames(stereo_sequence, tmp_path, monkeypatch):
    seq = stereo_sequence
    ref, out = tmp_path / "ref", tmp_path / "out"
    run_sequence(_config(seq, ref))
    _interrupted_sgbm_run(_config(seq, out), 3, monkeypatch)
    result = run_sequence(_config(seq, out, resume=True))
    assert result.written == [3]  # a per-frame method does not replay
    assert _files(out) == _files(ref)
    # a finished frame damaged since (outside the run) is done again, not trusted
    whole = (out / "disp" / "000001.png").read_bytes()
    (out / "disp" / "000001.png").write_bytes(whole[:100])
    (out / "run.json").write_text((out / "run.json").read_text().replace('"complete": true', '"complete": false'))
    assert run_sequence(_config(seq, out, resume=True)).written == [1]
    assert (out / "disp" / "000001.png").read_bytes() == whole


def test_resume_refuses_other_settings(stereo_sequence, tmp_path):
    out = tmp_path / "out"
    with pytest.raises(InputError, match="nothing to resume"):
        run_sequence(_config(stereo_sequence, out, resume=True))
    run_sequence(_config(stereo_sequence, out))
    with pytest.raises(InputError, match=r"other options: --max-disp 16 then 32; give the same options"):
        run_sequence(_config(stereo_sequence, out, max_disp=32, resume=True))
    with pytest.raises(InputError, match=r"other options: --stride 1 then 2; give the same options"):
        run_sequence(_config(stereo_sequence, out, stride=2, resume=True))
    good = json.loads((out / "run.json").read_text())
    for edit in ({"timing": None}, {"per_frame": [{"ms": 1.0}]}, {"per_frame": {"0": {}}}, {"settings": []}):
        (out / "run.json").write_text(json.dumps({**good, **edit}))
        with pytest.raises(InputError, match=r"run\.json is not a tcstereo run\.json \(or was edited by hand\)"):
            run_sequence(_config(stereo_sequence, out, resume=True))


def test_a_frame_one_view_lacks_is_left_out_and_the_rest_keep_their_input_index(stereo_sequence, tmp_path):
    """right/000002.png is missing: the pairs are input frames 0, 1, 3; run.json says which input
    frame the third output is, so eval scores it against that frame's ground truth."""
    seq = stereo_sequence
    (seq.right / "000002.png").unlink()
    result = run_sequence(_config(seq, tmp_path / "out"))
    assert result.indices == [0, 1, 2]
    records = json.loads((tmp_path / "out" / "run.json").read_text())["per_frame"]
    assert [r.get("left_input_index") for r in records] == [None, None, 3]
    assert records[2]["input"] == ["000003.png", "000003.png"]


def test_a_frame_the_left_view_lacks_keeps_the_file_numbers_and_takes_their_poses(stereo_sequence, tmp_path, counting):
    """left/000001.png is missing: the pairs are files 0, 2, 3. Their numbers, not their places
    in the left folder, are the input frames: run.json records them, and a pose file of the
    sequence (one pose per file number) gives each pair its pose (pose k sits at y = 10 + k)."""
    seq = stereo_sequence
    (seq.left / "000001.png").unlink()
    T = np.tile(np.eye(4), (4, 1, 1))
    T[:, 1, 3] = np.arange(4) + 10.0
    run_sequence(_config(seq, tmp_path / "out", method="counting", max_disp=None, trajectory=Trajectory(T)))
    records = json.loads((tmp_path / "out" / "run.json").read_text())["per_frame"]
    assert [r.get("left_input_index") for r in records] == [None, 2, 3]
    assert [float(pose[1, 3]) for pose in counting[0].poses] == [10.0, 12.0, 13.0]


def test_resume_refuses_inputs_that_changed_but_kept_their_count(stereo_sequence, tmp_path):
    """Frame 0 removed and a frame 4 added: still 4 frames, but every later frame is another file."""
    seq, out = stereo_sequence, tmp_path / "out"
    run_sequence(_config(seq, out))
    for view in (seq.left, seq.right):
        (view / "000000.png").rename(view / "000004.png")
    with pytest.raises(InputError, match=r"--resume: frame 0 of .*run\.json was made from 000000\.png and 000000\.png, "
                                         r"which the inputs now give as 000001\.png and 000001\.png: they changed"):
        run_sequence(_config(seq, out, resume=True))


def test_output_folder_must_hold_no_outputs_or_an_earlier_run_with_overwrite(stereo_sequence, tmp_path):
    seq = stereo_sequence
    # a dataset folder with its ground truth in disp/ and depth/
    data = tmp_path / "data"
    for sub in ("disp", "depth"):
        (data / sub).mkdir(parents=True)
        np.save(data / sub / "000000.npy", np.full((seq.height, seq.width), 7.0, np.float32))
    gt_before = (data / "disp" / "000000.npy").read_bytes()
    for overwrite in (False, True):  # --overwrite replaces runs only
        with pytest.raises(OutputError, match=r"data holds disp, depth but no tcstereo run \(no run.json\); a run would "
                           r"write over them"):
            run_sequence(_config(seq, data, overwrite=overwrite, formats=("npy",)))
    assert (data / "disp" / "000000.npy").read_bytes() == gt_before
    assert sorted(p.name for p in data.iterdir()) == ["depth", "disp"]

    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")  # a folder with other files is taken; they stay
    run_sequence(_config(seq, out, formats=("png", "npy"), depth=True))
    assert (out / "notes.txt").read_text() == "mine"
    before = (out / "disp" / "000003.png").read_bytes()
    with pytest.raises(OutputError, match=r"out holds an earlier run \(run.json\); pass --resume to continue it, "
                       r"--overwrite to replace it"):
        run_sequence(_config(seq, out, end=2))
    assert (out / "disp" / "000003.png").read_bytes() == before  # refused before anything was touched
    result = run_sequence(_config(seq, out, end=2, overwrite=True))
    # the earlier run's frames 2, 3, its depth/ and npy files are gone; a user's file stays
    assert sorted(p.name for p in (out / "disp").iterdir()) == ["000000.png", "000001.png"]
    assert not (out / "depth").exists() and (out / "notes.txt").read_text() == "mine"
    assert result.indices == [0, 1] and json.loads((out / "run.json").read_text())["settings"]["frames"]["end"] == 2
    with pytest.raises(InputError, match="pass one of them"):
        run_sequence(_config(seq, out, overwrite=True, resume=True))



def test_overwrite_removes_what_the_earlier_run_wrote_and_resume_its_temporaries(stereo_sequence, tmp_path):
    """The earlier run wrote disp/*.png of frames 0-3 only: a user's depth/, rgb/ and ply/ files,
    a disp/ file of another kind and a pose file stay; the hidden temporaries a killed run left go."""
    seq = stereo_sequence
    out = tmp_path / "out"
    run_sequence(_config(seq, out))
    mine = {"depth/000000.npy": b"d", "rgb/000000.png": b"r", "disp/000003.txt": b"t", "poses_kitti.txt": b"p",
            "disp/000009.png": b"not a frame the run was to run"}
    for name, data in mine.items():
        (out / name).parent.mkdir(exist_ok=True)
        (out / name).write_bytes(data)
    (out / "disp" / ".000002.tmp-0badc0de.png").write_bytes(b"left by a kill")
    run_sequence(_config(seq, out, end=2, overwrite=True))
    assert {name: (out / name).read_bytes() for name in mine} == mine
    assert sorted(p.name for p in (out / "disp").iterdir()) == ["000000.png", "000001.png", "000003.txt", "000009.png"]
    (out / ".run.tmp-12345678.json").write_bytes(b"{")
    (out / "disp" / ".000001.tmp-abcdef01.png").write_bytes(b"x")
    run_sequence(_config(seq, out, end=2, resume=True))
    assert not list(out.glob(".*.tmp-*")) and not list((out / "disp").glob(".*.tmp-*"))


def test_a_resume_without_locks_leaves_the_temporaries_and_says_so(stereo_sequence, tmp_path, monkeypatch):
    """On a file system that takes no locks another run may be writing the hidden temporaries: a
    --resume removed them all the same (train, eval and synth leave them there, and say so)."""
    import errno
    import fcntl

    out = tmp_path / "out"
    run_sequence(_config(stereo_sequence, out, end=3))
    (out / "disp" / "000002.png").unlink()  # a frame for the resume to do again
    left = out / "disp" / ".000001.tmp-abcdef01.png"
    left.write_bytes(b"maybe another run's")

    def no_locks(fd: int, op: int) -> None:
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(fcntl, "flock", no_locks)
    said: list[str] = []
    run_sequence(_config(stereo_sequence, out, end=3, resume=True), warn=said.append)
    assert left.read_bytes() == b"maybe another run's"
    line = (f"{out} holds hidden temporaries that a killed tcstereo run may have left (disp/{left.name}); this file "
            "system takes no locks, so whether another tcstereo run still writes them cannot be told: they are left "
            "as they are (delete them once no tcstereo run writes there)")
    assert line in said and line in json.loads((out / "run.json").read_text())["warnings"]


def test_overwrite_refuses_to_delete_its_own_input(stereo_sequence, tmp_path):
    seq = stereo_sequence
    out = tmp_path / "out"
    run_sequence(_config(seq, out, rgb=True))
    with pytest.raises(OutputError, match=r"--overwrite would delete the input .*rgb"):
        run_sequence(_config(seq, out, left=out / "rgb", overwrite=True))
    assert len(list((out / "rgb").iterdir())) == 4


def test_resume_takes_a_run_recorded_before_later_settings_existed(stereo_sequence, tmp_path):
    """A run.json without the entries added since (ply_frame, rgb) resumes as if they were off; the
    same run asked with one of them on is another run."""
    out = tmp_path / "out"
    run_sequence(_config(stereo_sequence, out))
    doc = json.loads((out / "run.json").read_text())
    for key in ("ply_frame", "rgb"):
        del doc["settings"]["outputs"][key]
    (out / "run.json").write_text(json.dumps(doc))
    assert run_sequence(_config(stereo_sequence, out, resume=True)).written == []
    with pytest.raises(InputError, match=r"other options: --rgb \(off then, on now\); give the same options"):
        run_sequence(_config(stereo_sequence, out, rgb=True, resume=True))


def test_render_video_has_one_frame_per_disparity_file(stereo_sequence, tmp_path):
    from tcstereo_cli.io.frames import open_frames
    from tcstereo_cli.io.video import probe_video

    out = tmp_path / "out"
    run_sequence(_config(stereo_sequence, out, stride=2, formats=("pfm",)))
    files = {i: out / "disp" / f"{i:06d}.pfm" for i in (0, 2)}
    video = render_disparity_video(files, tmp_path / "v.mp4", fps=5, left=open_frames(stereo_sequence.left),
                                   layout="stack", value_range=(0, 10))
    info = probe_video(tmp_path / "v.mp4")
    assert info.n_frames == 2 and video.n_frames == 2 and (video.vmin, video.vmax) == (0, 10)
    assert info.size[0] == 2 * 48  # stacked: left above disparity
    with pytest.raises(InputError, match="needs the left frames"):
        render_disparity_video(files, tmp_path / "w.mp4", layout="side")
    assert not (tmp_path / "w.mp4").exists()


def test_a_disparity_beyond_what_a_kitti_png_holds_is_warned_about(stereo_sequence, tmp_path, counting):
    """A method that says 300 px: the PNG holds 255.996, the NPY 300, and the run says so once."""
    from tcstereo_cli.io.disparity import KITTI_PNG_MAX

    class Far(CountingMethod):
        def step(self, left, right, state, calib, T_world_cam):
            out, state = super().step(left, right, state, calib, T_world_cam)
            return MethodOutput(np.full_like(out.disparity, 300.0), out.info), state

    registry._REGISTRY["counting"] = registry.MethodEntry("counting", lambda: Far(), "test", ())
    heard: list[str] = []
    out = tmp_path / "o"
    run_sequence(_config(stereo_sequence, out, method="counting", max_disp=None, formats=("png", "npy")),
                 warn=heard.append)
    assert heard == [f"the disparity reaches 300.0 px (frame 0), beyond the 255.996 px a KITTI PNG holds: the .png "
                     f"files in {out / 'disp'} hold 255.996 there (.npy and .pfm keep every value)"]
    assert read_disparity(out / "disp" / "000000.png").max() == np.float32(KITTI_PNG_MAX)
    assert np.load(out / "disp" / "000000.npy").max() == 300.0
    heard.clear()  # without PNGs nothing is lost
    run_sequence(_config(stereo_sequence, tmp_path / "n", method="counting", max_disp=None, formats=("npy",)),
                 warn=heard.append)
    assert heard == []


def test_calibration_scaled_is_what_the_method_sees(stereo_sequence, tmp_path, counting):
    seen: list[StereoCalibration] = []

    class Spy(CountingMethod):
        def step(self, left, right, state, calib, T_world_cam):
            seen.append(calib)
            return super().step(left, right, state, calib, T_world_cam)

    registry._REGISTRY["counting"] = registry.MethodEntry("counting", lambda: Spy(), "test", ())
    run_sequence(_config(stereo_sequence, tmp_path / "o", method="counting", max_disp=None, scale=2.0, end=1))
    assert seen[0] == StereoCalibration(100.0, 100.0, 63.5, 47.5, 0.1)


def test_video_frames_take_the_nearest_tum_pose_in_time(stereo_sequence, tmp_path, counting):
    """4 frames of a 10 fps video and 8 TUM poses at 20 Hz: frame t (t / 10 s) gets pose 2 t."""
    from tcstereo_cli.io.frames import open_frames
    from tcstereo_cli.io.video import VideoWriter

    for view in ("left", "right"):
        with VideoWriter(tmp_path / f"{view}.mp4", fps=10) as vw:
            for _, img in open_frames(getattr(stereo_sequence, view)).iter_frames():
                vw.write(img)
    T = np.tile(np.eye(4), (8, 1, 1))
    T[:, 1, 3] = np.arange(8)  # pose k sits at y = k
    traj = Trajectory(T, np.arange(8) * 0.05)
    cfg = _config(stereo_sequence, tmp_path / "o", left=tmp_path / "left.mp4", right=tmp_path / "right.mp4",
                  method="counting", max_disp=None, trajectory=traj)
    run_sequence(cfg)
    assert [float(p[1, 3]) for p in counting[0].poses] == [0.0, 2.0, 4.0, 6.0]


def test_a_pose_file_needs_poses_for_the_frames_processed_only(stereo_sequence, tmp_path, counting):
    """Four frames without times. Poses for frames 0-1 serve --end 2; two poses serve --start 1
    --stride 2 (frames 1 and 3, as --poses auto writes them for those flags); three do not."""
    T = np.tile(np.eye(4), (4, 1, 1))
    T[:, 1, 3] = np.arange(4) + 10.0  # pose k sits at y = 10 + k

    def ran(traj: Trajectory, **kw) -> list[float]:
        counting.clear()
        run_sequence(_config(stereo_sequence, tmp_path / f"o{len(list(tmp_path.iterdir()))}", method="counting",
                             max_disp=None, trajectory=traj, **kw))
        return [float(pose[1, 3]) for pose in counting[0].poses]

    assert ran(Trajectory(T[:2]), end=2) == [10.0, 11.0]
    assert ran(Trajectory(T[:2]), start=1, stride=2) == [10.0, 11.0]
    with pytest.raises(InputError, match=r"3 poses for 4 frames of .* \(need one pose per frame: 4, or 2 for the "
                                         r"frames processed, or 4 up to the last\)"):
        ran(Trajectory(T[:3]), start=1, stride=2)
    # times: frames 1-3 of a 10 fps video and poses from 0.1 s on; frame 0, not processed, has none
    from tcstereo_cli.io.frames import open_frames
    from tcstereo_cli.io.video import VideoWriter

    for view in ("left", "right"):
        with VideoWriter(tmp_path / f"{view}.mp4", fps=10) as vw:
            for _, img in open_frames(getattr(stereo_sequence, view)).iter_frames():
                vw.write(img)
    videos = {"left": tmp_path / "left.mp4", "right": tmp_path / "right.mp4"}
    assert ran(Trajectory(T[1:], np.array([0.1, 0.2, 0.3])), start=1, **videos) == [11.0, 12.0, 13.0]


def test_run_json_is_rewritten_when_due_not_after_every_frame(tmp_path: Path) -> None:
    from tcstereo_cli.run_folder import RunJsonUpdates

    path = tmp_path / "run.json"
    doc: dict[str, Any] = {"timing": {}}
    per_frame: dict[int, dict[str, Any]] = {0: {"index": 0}}
    updates = RunJsonUpdates(path, min_interval_s=3600.0)
    updates.frame_done(doc, per_frame)  # never written yet: due
    assert json.loads(path.read_text())["frames_done"] == [0]
    per_frame[1] = {"index": 1}
    updates.frame_done(doc, per_frame)  # written a moment ago: not due
    assert json.loads(path.read_text())["frames_done"] == [0]
    updates.write(doc, per_frame)  # the final or error write: now
    assert json.loads(path.read_text())["per_frame"] == [{"index": 0}, {"index": 1}]
    # no interval, but a rewrite that took an hour: the next waits ten hours
    updates = RunJsonUpdates(path, min_interval_s=0.0, max_share=0.1)
    updates.cost = 3600.0
    updates.last = time.perf_counter()
    per_frame[2] = {"index": 2}
    updates.frame_done(doc, per_frame)
    assert json.loads(path.read_text())["frames_done"] == [0, 1]
    updates.cost = 0.0
    updates.frame_done(doc, per_frame)
    assert json.loads(path.read_text())["frames_done"] == [0, 1, 2]


def test_a_folder_another_run_is_writing_into_is_refused(stereo_sequence, tmp_path):
    """A second --resume or --overwrite of a run still going mixed two runs' frames under one
    run.json; the folder is locked while a run writes into it (here held as another run would)."""
    import fcntl
    import os

    seq = stereo_sequence
    out = tmp_path / "o"
    run_sequence(_config(seq, out))
    before = {p.name: p.read_bytes() for p in (out / "disp").iterdir()}
    fd = os.open(out, os.O_RDONLY)
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    try:
        for how in ({"resume": True}, {"overwrite": True, "end": 2}):
            with pytest.raises(OutputError, match=r"o is in use by another tcstereo command; wait for it to finish"):
                run_sequence(_config(seq, out, **how))
        assert {p.name: p.read_bytes() for p in (out / "disp").iterdir()} == before
    finally:
        os.close(fd)
    assert run_sequence(_config(seq, out, overwrite=True, end=2)).indices == [0, 1]  # free again


def test_run_config_takes_paths_as_strings(stereo_sequence, tmp_path):
    """A library caller's str out_dir failed deep inside ('str' object has no attribute 'is_dir')."""
    seq = stereo_sequence
    config = _config(seq, tmp_path / "out", left=str(seq.left), right=str(seq.right), out_dir=str(tmp_path / "out"))
    assert isinstance(config.out_dir, Path) and isinstance(config.left, Path)
    result = run_sequence(config)
    assert result.indices == [0, 1, 2, 3] and (tmp_path / "out" / "disp" / "000003.png").is_file()


def test_run_config_keeps_a_format_given_twice_once(tmp_path):
    """RunConfig(formats=("png", "npy", "png")) keeps each format once, which the run writes and
    records (before, the PNG was written twice and recorded twice)."""
    from tcstereo_cli.pipeline import RunConfig

    config = RunConfig(left=tmp_path / "l", right=tmp_path / "r", out_dir=tmp_path / "o", formats=("png", "npy", "png"))
    assert config.formats == ("png", "npy")


def _rows_apart(seq, offset: int) -> None:
    """Move the right views of ``seq`` down by ``offset`` rows (the left pixel ``(x, y)`` is then the right
    pixel ``(x - d, y + offset)``; the rows that leave at the bottom come back at the top)."""
    import cv2

    for path in sorted(seq.right.iterdir()):
        cv2.imwrite(str(path), np.roll(cv2.imread(str(path)), offset, axis=0))


def test_the_first_frame_s_rows_are_checked_and_recorded(make_sequence, tmp_path):
    """The views of the first frame processed are matched: rows in line and a positive disparity say
    nothing; rows 3 px apart, or the views swapped, are warned about (console and run.json)."""
    seq = make_sequence(tmp_path / "seq", height=120, width=160)
    heard: list[str] = []
    run_sequence(_config(seq, tmp_path / "good", start=1), warn=heard.append)
    doc = json.loads((tmp_path / "good" / "run.json").read_text())
    assert heard == [] and doc["warnings"] == []
    check = doc["row_check"]
    assert check["frame"] == 1 and check["matches"] > 100 and check["median_offset_px"] < 0.05  # the first processed
    assert check["negative_share"] == 0.0

    swapped = dataclasses.replace(_config(seq, tmp_path / "swapped"), left=seq.right, right=seq.left)
    run_sequence(swapped, warn=heard.append)
    doc = json.loads((tmp_path / "swapped" / "run.json").read_text())
    assert doc["row_check"]["negative_share"] == 1.0 and doc["warnings"] == heard
    assert heard == [f"the views look swapped: 100 % of {doc['row_check']['matches']} matches in frame 0 have a "
                     "negative disparity (x_left - x_right below -1 px): are LEFT and RIGHT in that order, and is the "
                     "calibration that of these frames?"]

    heard.clear()
    _rows_apart(seq, 3)
    run_sequence(_config(seq, tmp_path / "apart"), warn=heard.append)
    doc = json.loads((tmp_path / "apart" / "run.json").read_text())
    assert doc["row_check"]["median_offset_px"] == pytest.approx(3.0, abs=0.05)
    assert heard == doc["warnings"] == [
        f"the views' rows do not line up: median vertical offset 3.0 px over {doc['row_check']['matches']} matches in "
        "frame 0: is the calibration that of these frames, LEFT and RIGHT in that order?"]
    assert "the views' rows do not line up" in (tmp_path / "apart" / "report.md").read_text()


def test_the_row_check_changes_no_disparity(make_sequence, tmp_path, monkeypatch):
    from tcstereo_cli.geometry.row_check import RowCheck

    seq = make_sequence(tmp_path / "seq", height=120, width=160)
    run_sequence(_config(seq, tmp_path / "checked", formats=("npy",)))
    assert json.loads((tmp_path / "checked" / "run.json").read_text())["row_check"]["matches"] > 100
    monkeypatch.setattr(pipeline, "measure_rows", lambda left, right: RowCheck(0, None, None))
    run_sequence(_config(seq, tmp_path / "unchecked", formats=("npy",)))
    assert _files(tmp_path / "checked") == _files(tmp_path / "unchecked")


def test_the_row_check_measures_views_enlarged_by_scale_as_read(make_sequence, tmp_path, monkeypatch):
    """An enlarging --scale blurs the views: the check sees the frames as read (it measured a
    rectified pair at 0.7 px at --scale 4, and found no match at --scale 10), a shrinking one as
    the method sees them."""
    seen: list[tuple[int, ...]] = []
    measure = pipeline.measure_rows

    def spy(left, right):  # noqa: ANN001, ANN202
        seen.append(left.shape)
        return measure(left, right)

    monkeypatch.setattr(pipeline, "measure_rows", spy)
    seq = make_sequence(tmp_path / "seq", height=48, width=64)
    run_sequence(_config(seq, tmp_path / "x4", scale=4.0, end=1, max_disp=64))
    run_sequence(_config(seq, tmp_path / "half", scale=0.5, end=1, max_disp=8))
    run_sequence(_config(seq, tmp_path / "x1", end=1))
    assert seen == [(48, 64, 3), (24, 32, 3), (48, 64, 3)]


def test_a_resumed_run_keeps_the_row_check_of_the_run_it_continues(make_sequence, tmp_path, monkeypatch):
    """A per-frame method resumes at the first missing frame, but the record (and its warning) stays
    the first frame's, as in a run that was not interrupted."""
    seq = make_sequence(tmp_path / "seq", height=120, width=160)
    _rows_apart(seq, 3)
    ref, out = tmp_path / "ref", tmp_path / "out"
    run_sequence(_config(seq, ref))
    _interrupted_sgbm_run(_config(seq, out), 2, monkeypatch)
    heard: list[str] = []
    assert run_sequence(_config(seq, out, resume=True), warn=heard.append).written == [2, 3]
    before, after = (json.loads((d / "run.json").read_text()) for d in (ref, out))
    assert after["row_check"] == before["row_check"] and after["row_check"]["frame"] == 0
    assert heard == after["warnings"] == before["warnings"] and len(heard) == 1


def test_one_pose_per_frame_whose_times_are_not_the_frames_is_matched_by_time(stereo_sequence, tmp_path, counting):
    """Frames named by epoch time 0.1 s apart and one pose per frame timed 0.2 s later than its
    frame (pose k at y = k): the poses are matched by time, with one warning, so frames 2 and 3
    take poses 0 and 1; frames 0 and 1 have none within 0.1 s, which the error says."""
    seq = stereo_sequence
    t0 = _time_named_views(seq, tmp_path)
    T = np.tile(np.eye(4), (4, 1, 1))
    T[:, 1, 3] = np.arange(4)
    traj = Trajectory(T, t0 + 0.2 + 0.1 * np.arange(4))
    heard: list[str] = []
    cfg = _config(seq, tmp_path / "a", left=tmp_path / "left", right=tmp_path / "right", trajectory=traj,
                  method="counting", max_disp=None, start=2)
    run_sequence(cfg, warn=heard.append)
    assert [float(p[1, 3]) for p in counting[-1].poses] == [0.0, 1.0]
    assert heard == ["the file has one pose per frame, but pose 2 is at 1403636579.400 s and frame 2 at "
                     "1403636579.200 s (times differ by more than one frame interval); each frame takes the pose "
                     "nearest its time instead of pose i for frame i"]
    with pytest.raises(InputError, match=r"2 of 4 frames have no pose within 0\.1 s .* \(the file has one pose per "
                                         r"frame, but pose i's time is not frame i's, so they are matched by time\)"):
        run_sequence(dataclasses.replace(cfg, start=0, out_dir=tmp_path / "b"))


def test_resume_refuses_a_pose_file_whose_contents_changed(stereo_sequence, tmp_path):
    """run.json records the pose file's sha256: the same file resumes, an edited one (same path,
    count and format) is refused saying so, and a run recorded without the hash resumes."""
    import hashlib

    seq = stereo_sequence
    poses = tmp_path / "poses.txt"
    poses.write_bytes(seq.poses_tum.read_bytes())
    out = tmp_path / "out"

    def config(**kw: Any) -> RunConfig:
        return _config(seq, out, trajectory=read_poses(poses), poses_path=poses, pose_format="tum", **kw)

    run_sequence(config())
    doc = json.loads((out / "run.json").read_text())
    assert doc["settings"]["poses"]["sha256"] == hashlib.sha256(poses.read_bytes()).hexdigest()
    (out / "disp" / "000003.png").unlink()
    assert run_sequence(config(resume=True)).written == [3]
    poses.write_text(poses.read_text() + "# edited\n")  # the same poses, other bytes
    with pytest.raises(InputError, match=r"^--resume: the pose file .*poses\.txt changed since .*run\.json was made "
                                         r"\(its contents' sha256 differs\); use --overwrite for a fresh run, or another -o$"):
        run_sequence(config(resume=True))
    del doc["settings"]["poses"]["sha256"]  # a run recorded before the hash was
    (out / "run.json").write_text(json.dumps(doc))
    assert run_sequence(config(resume=True)).written == []


def test_poses_given_to_a_method_that_does_not_use_them_are_named(stereo_sequence, tmp_path):
    """SGBM runs every frame on its own: --poses auto then only writes the trajectory, and a pose
    file is not used; a run said neither."""
    heard: list[str] = []
    run_sequence(_config(stereo_sequence, tmp_path / "auto", auto_poses=True, end=2), warn=heard.append)
    assert ("sgbm runs every frame on its own and does not use poses: --poses auto only estimates the camera "
            "motion, written to poses_tum.txt and poses_kitti.txt") in heard
    heard.clear()
    traj = read_poses(stereo_sequence.poses_kitti)
    run_sequence(_config(stereo_sequence, tmp_path / "file", trajectory=traj, end=2), warn=heard.append)
    assert "sgbm runs every frame on its own and does not use the poses of the pose file" in heard
    heard.clear()
    run_sequence(_config(stereo_sequence, tmp_path / "none", end=2), warn=heard.append)
    assert not any("does not use" in h for h in heard)


def test_one_pose_per_frame_on_a_clock_of_another_rate_is_taken_in_order(stereo_sequence, tmp_path, counting):
    """Frames named by epoch time 0.04 s apart (a video written at 25 fps) and one pose per frame
    0.1 s apart (recorded at 10 Hz), overlapping: matched by time, frames 0-2 would all take
    pose 0 and frame 3 pose 1 (an audit's 12 frames took 5 poses, RPE 167 % instead of 5.9 %).
    Pose i is taken for frame i, and a warning says why."""
    seq = stereo_sequence
    t0 = _time_named_views(seq, tmp_path, step=0.04)
    T = np.tile(np.eye(4), (4, 1, 1))
    T[:, 1, 3] = np.arange(4)
    traj = Trajectory(T, t0 + 0.1 * np.arange(4))
    heard: list[str] = []
    run_sequence(_config(seq, tmp_path / "a", left=tmp_path / "left", right=tmp_path / "right", trajectory=traj,
                         method="counting", max_disp=None), warn=heard.append)
    assert [float(p[1, 3]) for p in counting[-1].poses] == [0.0, 1.0, 2.0, 3.0]
    assert heard == ["the file has one pose per frame, but its times step by 0.1 s and the frames' by 0.04 s: the "
                     "clocks run at different rates (matched by time, frames would share poses), so pose i is taken "
                     "for frame i: is the video's frame rate the recording's?"]


def test_the_clock_rate_of_strided_frames_is_that_of_the_input(stereo_sequence, tmp_path, counting):
    """Frames 0.04 s apart, one pose per frame on a clock of the same rate started 0.06 s later,
    --stride 2: the processed frames are 0.08 s apart, which is no other rate than the poses'; the
    poses are matched by time (and frame 0 has none near it, which is said), not taken in order as
    for a clock of another rate."""
    seq = stereo_sequence
    t0 = _time_named_views(seq, tmp_path, step=0.04)
    T = np.tile(np.eye(4), (4, 1, 1))
    traj = Trajectory(T, t0 + 0.06 + 0.04 * np.arange(4))
    with pytest.raises(InputError, match=r"have no pose within|has no pose within"):
        run_sequence(_config(seq, tmp_path / "a", left=tmp_path / "left", right=tmp_path / "right", trajectory=traj,
                             method="counting", max_disp=None, stride=2))
