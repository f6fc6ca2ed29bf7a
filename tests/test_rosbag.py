"""io/rosbag.py and ``tcstereo run`` on ROS bags: bags written here from known frames, read back."""

from __future__ import annotations

import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

pytest.importorskip("rosbags", reason="the rosbags package (pip install 'tcstereo[ros]') is not installed")

from rosbags.typesys import Stores, get_typestore  # noqa: E402

from tcstereo_cli.cli.main import cli  # noqa: E402
from tcstereo_cli.errors import InputError  # noqa: E402
from tcstereo_cli.io.disparity import read_disparity  # noqa: E402
from tcstereo_cli.io.frames import open_stereo, read_rgb  # noqa: E402
from tcstereo_cli.io.poses import read_poses  # noqa: E402
from tcstereo_cli.io.frames import pair_by_time  # noqa: E402
from tcstereo_cli.io.rosbag import BagTopicSource  # noqa: E402

T0 = 1_700_000_000  # header stamps: seconds of the epoch, plus 0.1 s a frame


def _image(ts, rgb: np.ndarray, encoding: str, t: float):
    """A sensor_msgs/Image of ``rgb`` [H, W, 3] in ``encoding``, stamped ``T0 + t``."""
    msg_type = ts.types["sensor_msgs/msg/Image"]
    if encoding == "rgb8":
        data, step = rgb, 3 * rgb.shape[1]
    elif encoding == "bgr8":
        data, step = rgb[:, :, ::-1], 3 * rgb.shape[1]
    elif encoding == "mono8":
        data, step = rgb[:, :, 0], rgb.shape[1]
    elif encoding == "mono16":
        data, step = (rgb[:, :, 0].astype("<u2") * 257).view(np.uint8), 2 * rgb.shape[1]
    else:
        raise ValueError(encoding)
    return msg_type(header=_header(ts, t), height=rgb.shape[0], width=rgb.shape[1], encoding=encoding,
                    is_bigendian=0, step=step, data=np.ascontiguousarray(data).reshape(-1))


def _header(ts, t: float):
    stamp = ts.types["builtin_interfaces/msg/Time"](sec=T0 + int(t), nanosec=int(round((t % 1) * 1e9)))
    fields = ts.types["std_msgs/msg/Header"].__dataclass_fields__
    extra = {"seq": 0} if "seq" in fields else {}
    return ts.types["std_msgs/msg/Header"](stamp=stamp, frame_id="cam", **extra)


def write_bag(path: Path, topics: dict[str, list[tuple[float, object]]], ros2: bool = False) -> Path:
    """A ROS 1 ``.bag`` (or a ROS 2 bag folder) with ``topic -> [(t, message)]``."""
    ts = get_typestore(Stores.ROS2_HUMBLE if ros2 else Stores.ROS1_NOETIC)
    if ros2:
        from rosbags.rosbag2 import Writer

        writer = Writer(path, version=8)
    else:
        from rosbags.rosbag1 import Writer

        writer = Writer(path)
    with writer as w:
        for topic, messages in topics.items():
            msgtype = messages[0][1].__msgtype__
            conn = w.add_connection(topic, msgtype, typestore=ts)
            for t, msg in messages:
                raw = ts.serialize_cdr(msg, msgtype) if ros2 else ts.serialize_ros1(msg, msgtype)
                w.write(conn, int((T0 + t) * 1e9), raw)
    return path


def _frames(seq) -> tuple[list[np.ndarray], list[np.ndarray]]:
    left = [read_rgb(p) for p in sorted(seq.left.glob("*.png"))]
    right = [read_rgb(p) for p in sorted(seq.right.glob("*.png"))]
    return left, right


def test_topics_decode_to_the_images_written(stereo_sequence, tmp_path: Path) -> None:
    ts = get_typestore(Stores.ROS1_NOETIC)
    left, _ = _frames(stereo_sequence)
    encodings = ("rgb8", "bgr8", "mono8", "mono16")
    bag = write_bag(tmp_path / "enc.bag", {f"/{e}": [(0.1 * k, _image(ts, img, e, 0.1 * k)) for k, img in enumerate(left)]
                                            for e in encodings})
    for e in encodings:
        src = BagTopicSource(bag, f"/{e}")
        assert len(src) == 4 and src.size == left[0].shape[:2]
        np.testing.assert_allclose(src.timestamps, T0 + 0.1 * np.arange(4), atol=1e-6)
        frames = dict(src.iter_frames(1, 4, 2))
        assert sorted(frames) == [1, 3]
        want = left[3] if e in ("rgb8", "bgr8") else np.repeat(left[3][:, :, :1], 3, axis=2)
        np.testing.assert_array_equal(frames[3], want)
    with pytest.raises(InputError, match=r"enc\.bag: no topic '/nope'; its image topics: /bgr8, /mono16, /mono8, /rgb8"):
        BagTopicSource(bag, "/nope")
    with pytest.raises(InputError, match=r"enc\.bag: holds 4 image topics .*name the two views with --topics"):
        open_stereo(bag)


def test_twelve_bit_mono16_topics_share_one_range(stereo_sequence, tmp_path: Path) -> None:
    """A 12-bit camera's mono16 messages (samples 0..4080 here) are scaled by 255 / 4095, not 255 / 65535."""
    ts = get_typestore(Stores.ROS1_NOETIC)
    left, right = _frames(stereo_sequence)

    def mono12(rgb: np.ndarray, t: float):
        data = (rgb[:, :, 0].astype("<u2") * 16).view(np.uint8)
        return ts.types["sensor_msgs/msg/Image"](header=_header(ts, t), height=rgb.shape[0], width=rgb.shape[1],
                                                 encoding="mono16", is_bigendian=0, step=2 * rgb.shape[1],
                                                 data=np.ascontiguousarray(data).reshape(-1))

    bag = write_bag(tmp_path / "mono12.bag", {
        "/cam0/image_raw": [(0.1 * k, mono12(img, 0.1 * k)) for k, img in enumerate(left)],
        "/cam1/image_raw": [(0.1 * k, mono12(img, 0.1 * k)) for k, img in enumerate(right)],
    })
    lview, rview = open_stereo(bag)
    assert lview.samples is rview.samples and lview.samples.bits == 12
    want = np.round(left[2][:, :, 0].astype(np.float64) * 16 * 255 / 4095).astype(np.uint8)
    np.testing.assert_array_equal(dict(lview.iter_frames())[2][:, :, 0], want)
    assert int(want.max()) >= 250  # not the 16 or so grey levels of a 16-bit reading


def test_a_ros2_bag_of_compressed_images_and_dropped_frames(stereo_sequence, tmp_path: Path) -> None:
    """The right camera drops frame 2: the pair keeps frames 0, 1 and 3 of both, in step."""
    ts = get_typestore(Stores.ROS2_HUMBLE)
    compressed = ts.types["sensor_msgs/msg/CompressedImage"]
    left, right = _frames(stereo_sequence)

    def png(img: np.ndarray, t: float):
        ok, buf = cv2.imencode(".png", cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        return compressed(header=_header(ts, t), format="png", data=buf.reshape(-1))

    bag = write_bag(tmp_path / "ros2bag", {
        "/left/image/compressed": [(0.1 * k, png(img, 0.1 * k)) for k, img in enumerate(left)],
        "/right/image/compressed": [(0.1 * k, png(img, 0.1 * k)) for k, img in enumerate(right) if k != 2],
    }, ros2=True)
    lview, rview = open_stereo(bag)
    assert len(lview) == len(rview) == 3
    np.testing.assert_allclose(lview.timestamps, T0 + np.array([0.0, 0.1, 0.3]), atol=1e-6)
    for ((i, l_img), (j, r_img)), k in zip(zip(lview.iter_frames(), rview.iter_frames()), (0, 1, 3)):
        assert i == j
        np.testing.assert_array_equal(l_img, left[k])
        np.testing.assert_array_equal(r_img, right[k])
    assert [i for i, _ in rview.iter_frames(1)] == [1, 2]
    # the note names each view by its topic (it named the bag twice)
    assert f"of {bag} /left/image/compressed and 0 of 3 of {bag} /right/image/compressed have no frame" in lview.warnings[-1]


def test_a_topic_of_side_by_side_frames(stereo_sequence, tmp_path: Path) -> None:
    ts = get_typestore(Stores.ROS1_NOETIC)
    left, right = _frames(stereo_sequence)
    sbs = [np.concatenate([a, b], axis=1) for a, b in zip(left, right)]
    bag = write_bag(tmp_path / "sbs.bag", {"/stereo": [(0.1 * k, _image(ts, img, "rgb8", 0.1 * k)) for k, img in enumerate(sbs)]})
    lview, rview = open_stereo(bag, layout="sbs")
    np.testing.assert_array_equal(dict(lview.iter_frames())[2], left[2])
    np.testing.assert_array_equal(dict(rview.iter_frames())[2], right[2])
    with pytest.raises(InputError, match="a bag of combined stereo frames takes one topic, got 2"):
        open_stereo(bag, layout="sbs", topics=("/stereo", "/other"))


def test_pairing_by_time_by_hand() -> None:
    t_left = np.array([0.0, 0.1, 0.2, 0.3, 0.4])
    t_right = np.array([0.001, 0.099, 0.25, 0.302])  # 0.25 is 0.05 from both 0.2 and 0.3: more than 0.1 / 3
    left, right = pair_by_time(t_left, t_right)
    assert left.tolist() == [0, 1, 3] and right.tolist() == [0, 1, 3]


def test_run_on_a_bag_with_poses_by_time_and_export_video(stereo_sequence, tmp_path: Path) -> None:
    seq = stereo_sequence
    ts = get_typestore(Stores.ROS1_NOETIC)
    left, right = _frames(seq)
    bag = write_bag(tmp_path / "cam.bag", {
        "/cam0/image_raw": [(0.1 * k, _image(ts, img, "rgb8", 0.1 * k)) for k, img in enumerate(left)],
        "/cam1/image_raw": [(0.1 * k, _image(ts, img, "bgr8", 0.1 * k)) for k, img in enumerate(right) if k != 2],
    })
    # the sequence's poses, stamped like the bag (TUM: seconds of the epoch)
    poses = read_poses(seq.poses_tum)
    tum = tmp_path / "poses.txt"
    tum.write_text("".join(f"{T0 + 0.1 * k:.6f} {p[0, 3]:.9f} {p[1, 3]:.9f} {p[2, 3]:.9f} 0 0 0 1\n"
                           for k, p in enumerate(poses.T_world_cam)))
    out = tmp_path / "out"
    args = ["run", bag, "-o", out, "--calib", seq.calib, "--poses", tum, "--method", "sgbm", "--max-disp", "16",
            "--format", "npy", "-q"]
    result = CliRunner().invoke(cli, [str(a) for a in args])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in (out / "disp").iterdir()) == ["000000.npy", "000001.npy", "000002.npy"]
    d = read_disparity(out / "disp" / "000002.npy")
    assert abs(float(np.median(d[d > 0])) - seq.disparity) <= 1.0
    doc = json.loads((out / "run.json").read_text())
    assert doc["settings"]["inputs"]["left"]["frames"] == 3
    assert doc["settings"]["inputs"]["bag"] == {"topics": ["/cam0/image_raw", "/cam1/image_raw"], "messages": [4, 3]}
    # each output frame names the messages it came from: cam1 dropped message 2, so output 2 is 3 and 2
    assert [r["input"] for r in doc["per_frame"]][2] == ["cam.bag /cam0/image_raw message 3", "cam.bag /cam1/image_raw message 2"]
    assert "views:     /cam0/image_raw | /cam1/image_raw (3 frames; 4 and 3 messages)" in result.output
    export = CliRunner().invoke(cli, ["export-video", str(out), "-o", str(tmp_path / "v.mp4"), "-q"])
    assert export.exit_code == 0 and "3 frames" in export.output, export.output
    # auto poses carry the bag's stamps
    auto = CliRunner().invoke(cli, [str(a) for a in ["run", bag, "-o", tmp_path / "auto", "--calib", seq.calib,
                                                     "--poses", "auto", "--method", "sgbm", "--max-disp", "16",
                                                     "--no-video", "-q", "--topics", "/cam0/image_raw,/cam1/image_raw"]])
    assert auto.exit_code == 0, auto.output
    np.testing.assert_allclose(read_poses(tmp_path / "auto" / "poses_tum.txt").timestamps,
                               T0 + np.array([0.0, 0.1, 0.3]), atol=1e-6)


def test_bag_errors_are_one_line(stereo_sequence, tmp_path: Path) -> None:
    seq = stereo_sequence
    ts = get_typestore(Stores.ROS1_NOETIC)
    left, _ = _frames(seq)
    msg = _image(ts, left[0], "rgb8", 0.0)
    msg.encoding = "yuv422"
    bag = write_bag(tmp_path / "odd.bag", {"/a": [(0.0, msg)], "/b": [(0.0, _image(ts, left[0], "rgb8", 0.0))]})

    def run(*extra: object):
        return CliRunner().invoke(cli, [str(a) for a in ["run", *extra, "-o", tmp_path / "o", "--calib", seq.calib,
                                                         "--method", "sgbm", "-q"]])

    for args, message in (
        ((bag,), "odd.bag /a message 0: image encoding 'yuv422' is not supported"),
        ((bag, "--topics", "/a,/b,/c"), "--topics: a bag with one topic per view takes two, LEFT,RIGHT, got 3"),
        ((bag, "--topics", "/b,/b"), "--topics: /b,/b names one topic twice; the two views are two topics"),
        ((bag, seq.right), "is a ROS bag, which holds both views; give no RIGHT"),
        ((seq.left, seq.right, "--topics", "/a,/b"), "is not a ROS bag"),
    ):
        result = run(*args)
        assert result.exit_code == 1 and "Traceback" not in result.output, result.output
        assert message in result.output, result.output


def test_without_rosbags_the_error_says_how_to_install(stereo_sequence, tmp_path: Path, monkeypatch) -> None:
    import sys

    ts = get_typestore(Stores.ROS1_NOETIC)
    left, _ = _frames(stereo_sequence)
    bag = write_bag(tmp_path / "a.bag", {"/a": [(0.0, _image(ts, left[0], "rgb8", 0.0))]})
    monkeypatch.setitem(sys.modules, "rosbags.highlevel", None)  # import fails as if not installed
    with pytest.raises(InputError, match=r"a\.bag: reading ROS bags needs the rosbags package: pip install 'tcstereo\[ros\]'"):
        BagTopicSource(bag, "/a")


def _camera_info(ts, K: np.ndarray, D: np.ndarray, R: np.ndarray, P: np.ndarray, model: str, size: tuple[int, int]):
    info = ts.types["sensor_msgs/msg/CameraInfo"]
    roi = ts.types["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    names = list(info.__dataclass_fields__)
    upper = "K" in names  # ROS 1 names the matrices in capitals, ROS 2 in lower case
    mats = {("D" if upper else "d"): np.asarray(D, float).ravel(), ("K" if upper else "k"): K.ravel().astype(float),
            ("R" if upper else "r"): R.ravel().astype(float), ("P" if upper else "p"): P.ravel().astype(float)}
    return info(header=_header(ts, 0.0), height=size[1], width=size[0], distortion_model=model, binning_x=0,
                binning_y=0, roi=roi, **mats)


def _rig_bag(path: Path, image_names: tuple[str, str], ros2: bool = False, frames=None):
    """A bag of the rendered raw rig of test_rectify: camera_info of both cameras as ROS's stereo
    calibration writes it (``R``, ``P`` of cv2.stereoRectify), and their images."""
    from test_rectify import _raw_rig

    ts = get_typestore(Stores.ROS2_HUMBLE if ros2 else Stores.ROS1_NOETIC)
    rig, _ = _raw_rig()
    R1, R2, P1, P2, *_ = cv2.stereoRectify(rig.K1, rig.D1, rig.K2, rig.D2, (320, 240), rig.R, rig.T.reshape(3, 1),
                                           flags=cv2.CALIB_ZERO_DISPARITY, alpha=0.0)
    frames = frames or [(np.zeros((240, 320, 3), np.uint8), np.zeros((240, 320, 3), np.uint8))]
    topics: dict[str, list] = {}
    for cam, image_name, K, D, R, P, view in (("/cam0", image_names[0], rig.K1, rig.D1, R1, P1, 0),
                                              ("/cam1", image_names[1], rig.K2, rig.D2, R2, P2, 1)):
        topics[f"{cam}/camera_info"] = [(0.0, _camera_info(ts, K, D, R, P, "plumb_bob", (320, 240)))]
        topics[f"{cam}/{image_name}"] = [(0.1 * k, _image(ts, pair[view], "rgb8", 0.1 * k)) for k, pair in enumerate(frames)]
    return write_bag(path, topics, ros2=ros2), rig, (R1, R2, P1, P2)


def test_camera_info_gives_the_rig_of_raw_images_and_the_calibration_of_rectified_ones(tmp_path: Path) -> None:
    from tcstereo_cli.geometry.camera import StereoCalibration
    from tcstereo_cli.geometry.rectify import StereoRig
    from tcstereo_cli.io.calib import read_calibration, read_calibration_or_rig

    bag, rig, (R1, R2, P1, P2) = _rig_bag(tmp_path / "raw.bag", ("image_raw", "image_raw"))
    got = read_calibration_or_rig(bag)
    assert isinstance(got, StereoRig) and got.image_size == (320, 240) and got.lens_model == "pinhole"
    # the pose between the raw cameras, recovered from their rectification alone (R = R2^T R1, T = R2^T t)
    np.testing.assert_allclose(got.R, rig.R, atol=1e-9)
    np.testing.assert_allclose(got.T, rig.T, atol=1e-9)
    np.testing.assert_allclose(got.K2, rig.K2)
    np.testing.assert_allclose(got.D1, rig.D1)
    with pytest.raises(InputError, match="an unrectified calibration"):
        read_calibration(bag)
    # images already rectified (image_rect...): the calibration is the two P, here of a ROS 2 bag
    rect_bag, *_ = _rig_bag(tmp_path / "rect", ("image_rect_color", "image_rect_color"), ros2=True)
    calib = read_calibration(rect_bag)
    assert calib == StereoCalibration(P1[0, 0], P1[1, 1], P1[0, 2], P1[1, 2], -P2[0, 3] / P2[0, 0])
    assert calib.baseline_m == pytest.approx(np.linalg.norm(rig.T), rel=1e-9)
    # without camera_info beside the image topics
    ts = get_typestore(Stores.ROS1_NOETIC)
    img = np.zeros((8, 8, 3), np.uint8)
    bare = write_bag(tmp_path / "bare.bag", {"/l/image": [(0.0, _image(ts, img, "rgb8", 0.0))],
                                             "/r/image": [(0.0, _image(ts, img, "rgb8", 0.0))]})
    with pytest.raises(InputError, match=r"bare\.bag: no /l/camera_info, /r/camera_info beside the image topics"):
        read_calibration_or_rig(bare)
    odd = write_bag(tmp_path / "odd.bag", {"/l/image": [(0.0, _image(ts, img, "rgb8", 0.0))],
                                           "/l/camera_info": [(0.0, _image(ts, img, "rgb8", 0.0))],
                                           "/r/image": [(0.0, _image(ts, img, "rgb8", 0.0))],
                                           "/r/camera_info": [(0.0, _image(ts, img, "rgb8", 0.0))]})
    with pytest.raises(InputError, match=r"odd\.bag /l/camera_info: holds sensor_msgs/msg/Image, not sensor_msgs/CameraInfo"):
        read_calibration_or_rig(odd, ("/l/image", "/r/image"))


def test_run_rectifies_a_bag_s_raw_images_with_its_camera_info(tmp_path: Path) -> None:
    from test_cli_rectify import STEPS
    from test_rectify import _raw_rig, _render, _texture

    rig, z0 = _raw_rig()
    tex = _texture()
    frames = [(_render(rig.K1, rig.D1, np.eye(3), -c, z0, tex), _render(rig.K2, rig.D2, rig.R, rig.T - rig.R @ c, z0, tex))
              for c in STEPS[:2]]
    frames = [tuple(np.repeat(v[:, :, None], 3, axis=2) for v in pair) for pair in frames]
    bag, *_ = _rig_bag(tmp_path / "rec.bag", ("image_raw", "image_raw"), frames=frames)
    out = tmp_path / "out"
    result = CliRunner().invoke(cli, [str(a) for a in ["run", bag, "--calib", bag, "-o", out, "--method", "sgbm",
                                                       "--max-disp", "48", "--format", "npy", "--no-video", "-q"]])
    assert result.exit_code == 0, result.output
    assert "rectified: the views, before matching" in result.output
    from tcstereo_cli.geometry.rectify import rectify_rig

    rect = rectify_rig(rig, (240, 320))
    c = rect.calibration
    ray = rect.R1.T @ np.linalg.inv(rect.P1[:, :3]) @ np.array([160.0, 120.0, 1.0])
    d_true = c.fx * c.baseline_m / (rect.R1 @ (ray * z0 / ray[2]))[2]
    d = read_disparity(out / "disp" / "000000.npy")[100:140, 130:190]
    assert abs(float(np.median(d)) - d_true) < 0.25, (np.median(d), d_true)


def test_a_bag_run_without_calibration_is_told_it_can_be_its_own(stereo_sequence, tmp_path: Path) -> None:
    ts = get_typestore(Stores.ROS1_NOETIC)
    left, right = _frames(stereo_sequence)
    bag = write_bag(tmp_path / "c.bag", {"/l/image": [(0.0, _image(ts, left[0], "rgb8", 0.0))],
                                         "/r/image": [(0.0, _image(ts, right[0], "rgb8", 0.0))]})
    result = CliRunner().invoke(cli, ["run", str(bag), "-o", str(tmp_path / "o"), "--poses", "auto", "-q"])
    assert result.exit_code == 1 and "Traceback" not in result.output
    assert f"--poses auto needs a calibration; pass --calib (the bag's camera_info: --calib {bag}) or" in result.output


@pytest.mark.parametrize("pattern", ["rggb", "bggr", "gbrg", "grbg"])
def test_bayer_images_are_demosaiced_to_their_colours(tmp_path: Path, pattern: str) -> None:
    """A flat orange image mosaiced by hand in each Bayer order decodes back to orange."""
    ts = get_typestore(Stores.ROS1_NOETIC)
    colour = {"r": 200, "g": 120, "b": 20}
    h, w = 16, 20
    mosaic = np.zeros((h, w), np.uint8)
    for dy in range(2):
        for dx in range(2):
            mosaic[dy::2, dx::2] = colour[pattern[2 * dy + dx]]
    msg = ts.types["sensor_msgs/msg/Image"](header=_header(ts, 0.0), height=h, width=w, encoding=f"bayer_{pattern}8",
                                            is_bigendian=0, step=w, data=mosaic.reshape(-1))
    bag = write_bag(tmp_path / "bayer.bag", {"/raw": [(0.0, msg)]})
    (_, img), = BagTopicSource(bag, "/raw").iter_frames()
    np.testing.assert_allclose(img[4:-4, 4:-4].reshape(-1, 3).mean(axis=0), [200, 120, 20], atol=2)


def test_compressed_topics_find_the_camera_info_of_their_namespace(tmp_path: Path) -> None:
    """image_transport publishes ``/cam0/image_raw`` encoded on ``/cam0/image_raw/compressed``; the
    camera's info is ``/cam0/camera_info``, and the image's name (not ``compressed``) says rectified.
    (Reading the calibration reads no image, so plain Image messages stand in for compressed ones.)"""
    from tcstereo_cli.geometry.camera import StereoCalibration
    from tcstereo_cli.geometry.rectify import StereoRig
    from tcstereo_cli.io.calib import read_calibration_or_rig

    raw, rig, _ = _rig_bag(tmp_path / "raw.bag", ("image_raw/compressed", "image_raw/compressed"))
    got = read_calibration_or_rig(raw)
    assert isinstance(got, StereoRig)
    np.testing.assert_allclose(got.T, rig.T, atol=1e-9)
    rect, _, (_, _, P1, P2) = _rig_bag(tmp_path / "rect.bag", ("image_rect_color/compressed",) * 2)
    assert read_calibration_or_rig(rect) == StereoCalibration(P1[0, 0], P1[1, 1], P1[0, 2], P1[1, 2],
                                                              -P2[0, 3] / P2[0, 0])
    from tcstereo_cli.io.rosbag import image_topic_parts

    assert image_topic_parts("/stereo/left/image_raw/compressed") == ("/stereo/left", "image_raw")
    assert image_topic_parts("/cam0/image_rect/theora") == ("/cam0", "image_rect")
    assert image_topic_parts("/cam0/depth/compressedDepth") == ("/cam0", "depth")
    assert image_topic_parts("/cam0/image_raw") == ("/cam0", "image_raw")
    assert image_topic_parts("/image_raw/compressed") == ("", "image_raw")


def test_a_bag_s_rectified_principal_points_must_agree(tmp_path: Path) -> None:
    """As for OpenCV's P1 P2: principal points 8 px apart put disparity 0 off infinity."""
    from tcstereo_cli.io.calib import read_calibration_or_rig

    ts = get_typestore(Stores.ROS1_NOETIC)
    img = np.zeros((8, 8, 3), np.uint8)
    topics: dict[str, list] = {}
    for cam, cx, tx in (("/cam0", 160.0, 0.0), ("/cam1", 168.0, -46.0)):
        P = np.array([[230.0, 0, cx, tx], [0, 230.0, 120.0, 0], [0, 0, 1, 0]])
        topics[f"{cam}/camera_info"] = [(0.0, _camera_info(ts, P[:, :3], np.zeros(5), np.eye(3), P, "plumb_bob",
                                                           (320, 240)))]
        topics[f"{cam}/image_rect"] = [(0.0, _image(ts, img, "rgb8", 0.0))]
    bag = write_bag(tmp_path / "cx.bag", topics)
    with pytest.raises(InputError, match=r"cx\.bag: the rectified principal points differ \(cx 160 and 168\), so "
                                         r"disparity 0 is not at infinity"):
        read_calibration_or_rig(bag)


def test_swapped_topics_are_named_by_the_tx_of_their_camera_info(tmp_path: Path) -> None:
    """The right view's camera_info with Tx = 0, the left's not: the views are the other way round."""
    from tcstereo_cli.io.calib import read_calibration_or_rig

    for name, image in (("raw.bag", "image_raw"), ("rect.bag", "image_rect")):
        bag, *_ = _rig_bag(tmp_path / name, (image, image))
        left, right = f"/cam1/{image}", f"/cam0/{image}"
        message = (rf"{re.escape(name)}: the right view's /cam0/camera_info has Tx = 0 \(P\[0,3\]\), as a left camera's "
                   rf"has, and the left view's /cam1/camera_info has Tx = -[0-9.]+: the topics {left} \(left\) and "
                   rf"{right} \(right\) look swapped; give --topics {right},{left}$")
        with pytest.raises(InputError, match=message):
            read_calibration_or_rig(bag, (left, right))


def _unstamped(ts, rgb: np.ndarray):
    """A sensor_msgs/Image of ``rgb`` whose header stamp is 0, as drivers that leave it unset write it."""
    msg = _image(ts, rgb, "rgb8", 0.0)
    msg.header.stamp = ts.types["builtin_interfaces/msg/Time"](sec=0, nanosec=0)
    return msg


def test_header_stamps_all_zero_are_replaced_by_the_record_times(stereo_sequence, tmp_path: Path) -> None:
    """Unset stamps (all 0) time the frames by when the bag recorded them, with a warning; stamps that
    go back are refused still."""
    ts = get_typestore(Stores.ROS1_NOETIC)
    left, right = _frames(stereo_sequence)
    bag = write_bag(tmp_path / "zero.bag", {
        "/cam0/image_raw": [(0.1 * k, _unstamped(ts, img)) for k, img in enumerate(left)],
        "/cam1/image_raw": [(0.1 * k + 0.002, _unstamped(ts, img)) for k, img in enumerate(right) if k != 2],
    })
    lview, rview = open_stereo(bag)
    assert len(lview) == len(rview) == 3  # paired by record time: the right camera dropped frame 2
    np.testing.assert_allclose(lview.timestamps, T0 + np.array([0.0, 0.1, 0.3]), atol=1e-6)
    assert (f"{bag}: the header stamps of /cam0/image_raw are all 0 (unset): its frames are timed by the bag's "
            "record (receive) times instead") in lview.warnings
    assert BagTopicSource(bag, "/cam1/image_raw").unstamped
    backwards = write_bag(tmp_path / "back.bag", {
        "/cam0/image_raw": [(0.1 * k, _image(ts, img, "rgb8", (0.0, 0.2, 0.1, 0.3)[k])) for k, img in enumerate(left)]})
    with pytest.raises(InputError, match=r"back\.bag: /cam0/image_raw message 2 is stamped 1700000000\.(0999|1000)\d* s, "
                                         r"not after message 1 \(1700000000\.(1999|2000)\d* s\)$"):
        BagTopicSource(backwards, "/cam0/image_raw")


def test_a_mono8_topic_beside_a_bgr8_one_is_matched_as_grey(stereo_sequence, tmp_path: Path) -> None:
    """A grey view beside a colour one is matched as grey (the README's promise; bag topics had no
    stored channels, so a bag's never were), and the note names each view by its topic."""
    ts = get_typestore(Stores.ROS1_NOETIC)
    left, right = _frames(stereo_sequence)
    bag = write_bag(tmp_path / "mixed.bag", {
        "/cam0/image_raw": [(0.1 * k, _image(ts, img, "mono8", 0.1 * k)) for k, img in enumerate(left)],
        "/cam1/image_raw": [(0.1 * k, _image(ts, img, "bgr8", 0.1 * k)) for k, img in enumerate(right)],
    })
    assert BagTopicSource(bag, "/cam0/image_raw").stored_channels() == 1
    assert BagTopicSource(bag, "/cam1/image_raw").stored_channels() == 3
    lview, rview = open_stereo(bag)
    assert rview.stored_channels() == 1
    luma = cv2.cvtColor(right[2], cv2.COLOR_RGB2GRAY)
    np.testing.assert_array_equal(dict(rview.iter_frames())[2], np.repeat(luma[:, :, None], 3, axis=2))
    assert any(f"left {bag} /cam0/image_raw holds grey frames but right {bag} /cam1/image_raw colour ones" in w
               for w in rview.warnings), rview.warnings


def test_compressed_topics_know_their_channels_by_decoding(tmp_path: Path) -> None:
    ts = get_typestore(Stores.ROS1_NOETIC)
    compressed = ts.types["sensor_msgs/msg/CompressedImage"]
    grey, colour = np.full((8, 10), 90, np.uint8), np.full((8, 10, 3), (10, 90, 200), np.uint8)
    bag = write_bag(tmp_path / "c.bag", {
        f"/{name}/compressed": [(0.1 * k, compressed(header=_header(ts, 0.1 * k), format="png",
                                                       data=cv2.imencode(".png", img)[1].reshape(-1))) for k in range(2)]
        for name, img in (("grey", grey), ("colour", colour))})
    assert BagTopicSource(bag, "/grey/compressed").stored_channels() == 1
    assert BagTopicSource(bag, "/colour/compressed").stored_channels() == 3


def test_a_size_mismatch_names_each_topic_of_a_bag(stereo_sequence, tmp_path: Path) -> None:
    ts = get_typestore(Stores.ROS1_NOETIC)
    left, right = _frames(stereo_sequence)
    bag = write_bag(tmp_path / "sizes.bag", {
        "/cam0/image_raw": [(0.1 * k, _image(ts, img, "rgb8", 0.1 * k)) for k, img in enumerate(left)],
        "/cam1/image_raw": [(0.1 * k, _image(ts, np.ascontiguousarray(img[:, :32]), "rgb8", 0.1 * k))
                            for k, img in enumerate(right)],
    })
    with pytest.raises(InputError, match=re.escape(f"left {bag} /cam0/image_raw frames are 64x48 but right {bag} "
                                                   "/cam1/image_raw frames are 32x48")):
        open_stereo(bag)
