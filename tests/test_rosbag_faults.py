"""Faults of ROS bags refused, and read right: mixed clocks, a rectified camera_info's stated size, a
left camera_info with Tx, one camera_info for two views, damaged bags and messages, faults found
only mid-run. Bags are written here (helpers of test_rosbag)."""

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
from test_rosbag import T0, _camera_info, _frames, _image, _unstamped, write_bag  # noqa: E402

from tcstereo_cli.cli.main import cli  # noqa: E402
from tcstereo_cli.errors import InputError  # noqa: E402
from tcstereo_cli.io.calib import read_calibration_file, read_calibration_or_rig  # noqa: E402
from tcstereo_cli.io.frames import open_stereo  # noqa: E402
from tcstereo_cli.io.rosbag import BagTopicSource  # noqa: E402

ROS1 = get_typestore(Stores.ROS1_NOETIC)
ROS2 = get_typestore(Stores.ROS2_HUMBLE)


def _run(*args: object):
    """``tcstereo run ARGS --method sgbm -q --no-video``."""
    return CliRunner().invoke(cli, [str(a) for a in ["run", *args, "--method", "sgbm", "-q", "--no-video"]])


def _one_line_refusal(result, message: str) -> None:
    """Exit 1, no traceback, and one line: ``Error: {message}``."""
    assert result.exit_code == 1 and "Traceback" not in result.output, result.output
    assert result.output.strip().splitlines() == [f"Error: {message}"], result.output


# 1. one view stamped, the other's stamps all 0: both are timed by record time


def test_a_stamped_view_beside_an_unstamped_one_is_timed_by_record_time_too(stereo_sequence, tmp_path: Path) -> None:
    """Both cameras recorded 70 ms after capture: paired across the two clocks (the left's stamps,
    the right's record times), left frame k+1 met right frame k; on one clock each frame meets its own."""
    left, right = _frames(stereo_sequence)
    bag = write_bag(tmp_path / "latency.bag", {
        "/cam0/image_raw": [(0.1 * k + 0.07, _image(ROS1, img, "rgb8", 0.1 * k)) for k, img in enumerate(left)],
        "/cam1/image_raw": [(0.1 * k + 0.07, _unstamped(ROS1, img)) for k, img in enumerate(right)],
    })
    lview, rview = open_stereo(bag)
    assert len(lview) == len(rview) == len(left) == 4
    got_l, got_r = dict(lview.iter_frames()), dict(rview.iter_frames())
    for k in range(4):
        np.testing.assert_array_equal(got_l[k], left[k])
        np.testing.assert_array_equal(got_r[k], right[k])
    np.testing.assert_allclose(lview.timestamps, T0 + 0.07 + 0.1 * np.arange(4), atol=1e-6)
    warning = (f"{bag}: the header stamps of /cam1/image_raw are all 0 (unset): its frames and those of "
               "/cam0/image_raw, whose stamps are set, are timed by the bag's record (receive) times instead, so "
               "that both views are paired on one clock")
    assert [w for w in lview.warnings + rview.warnings if "header stamps" in w] == [warning]


def test_a_stamped_view_whose_record_times_do_not_increase_is_refused_beside_an_unstamped_one(
        stereo_sequence, tmp_path: Path) -> None:
    left, right = _frames(stereo_sequence)
    bag = write_bag(tmp_path / "burst.bag", {
        "/cam0/image_raw": [(t, _image(ROS1, img, "rgb8", 0.1 * k)) for k, (t, img) in
                            enumerate(zip((0.0, 0.1, 0.1, 0.3), left))],
        "/cam1/image_raw": [(0.1 * k, _unstamped(ROS1, img)) for k, img in enumerate(right)],
    })
    with pytest.raises(InputError, match=re.escape(
            f"{bag}: /cam0/image_raw (timed by the bag's record times, as the header stamps of /cam1/image_raw are "
            "all 0) message 2 is recorded at 1700000000.1")):
        open_stereo(bag)


# 2. a rectified camera_info's width and height are the size the calibration is for


def _rect_bag(path: Path, seq, size: tuple[int, int], scale: float, sizes: tuple | None = None) -> Path:
    """A bag of the sequence's frames on image_rect topics, with camera_info for frames ``scale``
    times as large (``P`` scaled about pixel centres) stating ``size`` ``(W, H)`` (``sizes``: the
    left's and the right's)."""
    left, right = _frames(seq)
    fx, cx, cy = seq.fx * scale, (seq.cx + 0.5) * scale - 0.5, (seq.cy + 0.5) * scale - 0.5
    topics: dict[str, list] = {}
    for cam, tx, frames, wh in (("/cam0", 0.0, left, (sizes or (size,) * 2)[0]),
                                ("/cam1", -fx * seq.baseline_m, right, (sizes or (size,) * 2)[1])):
        P = np.array([[fx, 0, cx, tx], [0, fx, cy, 0], [0, 0, 1, 0]])
        topics[f"{cam}/camera_info"] = [(0.0, _camera_info(ROS1, P[:, :3], np.zeros(5), np.eye(3), P, "plumb_bob", wh))]
        topics[f"{cam}/image_rect"] = [(0.1 * k, _image(ROS1, img, "rgb8", 0.1 * k)) for k, img in enumerate(frames)]
    return write_bag(path, topics)


def test_a_rectified_camera_info_for_larger_frames_is_scaled_to_them(stereo_sequence, tmp_path: Path) -> None:
    """camera_info for 128x96 frames, images 64x48: fx 2x, so depth would come out 2x too far unscaled."""
    seq = stereo_sequence
    bag = _rect_bag(tmp_path / "big.bag", seq, (128, 96), 2.0)
    calib, facts = read_calibration_file(bag)
    assert facts.image_size == (96, 128) and calib.fx == pytest.approx(2 * seq.fx)
    out = tmp_path / "out"
    result = _run(bag, "--calib", bag, "--depth", "-o", out)
    assert result.exit_code == 0, result.output
    assert f"{bag.resolve()}: the calibration is for 128x96 frames; it is scaled to these 64x48 ones" in result.output
    used = json.loads((out / "run.json").read_text())["settings"]["calibration"]
    assert used["fx"] == pytest.approx(seq.fx) and used["cx"] == pytest.approx(seq.cx)
    assert used["cy"] == pytest.approx(seq.cy) and used["baseline_m"] == pytest.approx(seq.baseline_m)


def test_a_rectified_camera_info_of_another_aspect_ratio_or_two_sizes_is_refused(stereo_sequence,
                                                                                 tmp_path: Path) -> None:
    seq = stereo_sequence
    square = _rect_bag(tmp_path / "square.bag", seq, (128, 128), 2.0)
    _one_line_refusal(_run(square, "--calib", square, "-o", tmp_path / "o1"),
                      f"{square.resolve()}: the calibration is for 128x128 frames, these are 64x48 (another aspect ratio)")
    assert not (tmp_path / "o1").exists()
    two = _rect_bag(tmp_path / "two.bag", seq, (0, 0), 1.0, sizes=((64, 48), (128, 96)))
    with pytest.raises(InputError, match=re.escape(
            f"{two}: /cam0/camera_info is for 64x48 images and /cam1/camera_info for 128x96 ones; the two views of a "
            "rectified pair have one size")):
        read_calibration_file(two)
    unset = _rect_bag(tmp_path / "unset.bag", seq, (0, 0), 1.0)  # width and height 0: no size stated
    assert read_calibration_file(unset)[1].image_size is None


def test_a_raw_rig_s_camera_info_size_still_scales_the_rig_once(tmp_path: Path) -> None:
    """The rig states its own size (StereoRig.image_size), not the bag's facts: scaled once, said once."""
    from test_rosbag import _rig_bag

    small = [(np.zeros((120, 160, 3), np.uint8), np.zeros((120, 160, 3), np.uint8))] * 2
    bag, _, _ = _rig_bag(tmp_path / "raw.bag", ("image_raw", "image_raw"), frames=small)
    got, facts = read_calibration_file(bag)
    assert got.image_size == (320, 240) and facts.image_size is None
    out = tmp_path / "out"
    result = _run(bag, "--calib", bag, "-o", out, "--max-disp", "16")
    assert result.exit_code == 0, result.output
    assert result.output.count("the calibration is for 320x240 frames; it is scaled to these 160x120 ones") == 1
    from tcstereo_cli.geometry.rectify import rectify_rig

    used = json.loads((out / "run.json").read_text())["settings"]["calibration"]
    full = rectify_rig(got, (240, 320)).calibration
    assert used["fx"] == pytest.approx(full.fx / 2, rel=1e-3)  # the rig's rectification at half size
    assert used["baseline_m"] == pytest.approx(full.baseline_m)


# 3. a raw rig whose left camera_info has a non-zero Tx


def test_the_rig_s_translation_is_the_difference_of_the_two_projections(tmp_path: Path) -> None:
    """Both P offset by Tx -30 (as when given from a third camera): T is the difference of their 4th columns."""
    from test_rectify import _raw_rig

    rig, _ = _raw_rig()
    R1, R2, P1, P2, *_ = cv2.stereoRectify(rig.K1, rig.D1, rig.K2, rig.D2, (320, 240), rig.R, rig.T.reshape(3, 1),
                                           flags=cv2.CALIB_ZERO_DISPARITY, alpha=0.0)
    img = np.zeros((240, 320, 3), np.uint8)
    topics: dict[str, list] = {}
    for cam, K, D, R, P in (("/cam0", rig.K1, rig.D1, R1, P1), ("/cam1", rig.K2, rig.D2, R2, P2)):
        P = P.copy()
        P[0, 3] -= 30.0
        topics[f"{cam}/camera_info"] = [(0.0, _camera_info(ROS1, K, D, R, P, "plumb_bob", (320, 240)))]
        topics[f"{cam}/image_raw"] = [(0.0, _image(ROS1, img, "rgb8", 0.0))]
    got = read_calibration_or_rig(write_bag(tmp_path / "tx.bag", topics))
    np.testing.assert_allclose(got.T, rig.T, atol=1e-9)
    np.testing.assert_allclose(got.R, rig.R, atol=1e-9)


# 4. two image topics in one namespace share one camera_info


@pytest.mark.parametrize("images", [("/stereo/left", "/stereo/right"), ("/stereo/image_rect_left", "/stereo/image_rect_right")])
def test_two_views_with_one_camera_info_are_refused(tmp_path: Path, images: tuple[str, str]) -> None:
    img = np.zeros((8, 8, 3), np.uint8)
    P = np.array([[20.0, 0, 3.5, -2.0], [0, 20.0, 3.5, 0], [0, 0, 1, 0]])
    bag = write_bag(tmp_path / "ns.bag", {
        images[0]: [(0.0, _image(ROS1, img, "rgb8", 0.0))], images[1]: [(0.0, _image(ROS1, img, "rgb8", 0.0))],
        "/stereo/camera_info": [(0.0, _camera_info(ROS1, P[:, :3], np.zeros(5), np.eye(3), P, "plumb_bob", (8, 8)))]})
    with pytest.raises(InputError, match=re.escape(
            f"{bag}: the views {images[0]} and {images[1]} both resolve to the same camera_info topic "
            "/stereo/camera_info (a camera's is the one in its image topic's namespace), which holds one camera's "
            "calibration, not the pair's; give the calibration as a file (--calib FILE)")):
        read_calibration_or_rig(bag)


# 5. damaged bags and messages: one line naming the bag, topic and message


def _distinct_frames_bag(path: Path, ros2: bool) -> Path:
    """Two topics of four 64x48 frames, frame k of /camC filled with 10 C + k + 1 (findable in the file)."""
    ts = ROS2 if ros2 else ROS1
    return write_bag(path, {f"/cam{c}/image_raw": [(0.1 * k, _image(ts, np.full((48, 64, 3), 10 * c + k + 1, np.uint8),
                                                                     "rgb8", 0.1 * k)) for k in range(4)]
                            for c in (0, 1)}, ros2=ros2)


def test_a_damaged_ros1_record_is_one_line_naming_its_message(stereo_sequence, tmp_path: Path) -> None:
    bag = _distinct_frames_bag(tmp_path / "broken.bag", ros2=False)
    data = bytearray(bag.read_bytes())
    record = [m.start() for m in re.finditer(re.escape(b"op=\x02"), bytes(data))][2]  # /cam0 message 2's record
    data[record - 8: record - 4] = b"\xff\xff\xff\x7f"  # its header's length, past the end of the file
    bag.write_bytes(bytes(data))
    out = tmp_path / "o"
    result = _run(bag, "--calib", stereo_sequence.calib, "-o", out)
    assert result.exit_code == 1 and "Traceback" not in result.output, result.output
    assert result.output.startswith("Error: broken.bag /cam0/image_raw message 2: cannot read the bag (")
    assert len(result.output.strip().splitlines()) == 1 and not out.exists()


def test_a_damaged_ros2_database_page_is_one_line_naming_its_message(tmp_path: Path) -> None:
    bag = _distinct_frames_bag(tmp_path / "broken", ros2=True)
    db = next(bag.glob("*.db3"))
    data = bytearray(db.read_bytes())
    at = data.find(bytes([13]) * 256)  # /cam1 message 2's pixels
    page = at - at % 4096
    data[page: page + 16] = b"\xff" * 16  # the header of the sqlite page holding them
    db.write_bytes(bytes(data))
    BagTopicSource(bag, "/cam0/image_raw")  # its pages are whole
    with pytest.raises(InputError, match=r"^broken /cam1/image_raw message 2: cannot read the bag \(database disk "
                                         r"image is malformed\)$"):
        BagTopicSource(bag, "/cam1/image_raw")


def test_a_truncated_ros2_payload_is_one_line_naming_its_message(tmp_path: Path) -> None:
    """A record cut short (a damaged recording): an image's and a camera_info's."""
    from rosbags.rosbag2 import Writer

    img = np.zeros((48, 64, 3), np.uint8)
    P = np.array([[50.0, 0, 31.5, 0], [0, 50.0, 23.5, 0], [0, 0, 1, 0]])
    info = _camera_info(ROS2, P[:, :3], np.zeros(5), np.eye(3), P, "plumb_bob", (64, 48))
    bag = tmp_path / "cut"
    with Writer(bag, version=8) as w:
        for cam in ("/cam0", "/cam1"):
            conn = w.add_connection(f"{cam}/image_raw", "sensor_msgs/msg/Image", typestore=ROS2)
            for k in range(4):
                raw = ROS2.serialize_cdr(_image(ROS2, img, "rgb8", 0.1 * k), "sensor_msgs/msg/Image")
                w.write(conn, int((T0 + 0.1 * k) * 1e9), raw[:100] if (cam, k) == ("/cam1", 2) else raw)
            conn = w.add_connection(f"{cam}/camera_info", "sensor_msgs/msg/CameraInfo", typestore=ROS2)
            raw = ROS2.serialize_cdr(info, "sensor_msgs/msg/CameraInfo")
            w.write(conn, int(T0 * 1e9), raw[:60] if cam == "/cam1" else raw)
    with pytest.raises(InputError, match=r"^cut /cam1/image_raw message 2: cannot read the bag \(Invalid sequence length"):
        open_stereo(bag)
    with pytest.raises(InputError, match=r"^cut /cam1/camera_info message 0: cannot read the bag \("):
        read_calibration_or_rig(bag)


def test_an_upper_case_bag_suffix_is_refused_with_the_name_to_give_it(stereo_sequence, tmp_path: Path) -> None:
    left, right = _frames(stereo_sequence)
    bag = write_bag(tmp_path / "rec.bag", {"/cam0/image_raw": [(0.0, _image(ROS1, left[0], "rgb8", 0.0))],
                                           "/cam1/image_raw": [(0.0, _image(ROS1, right[0], "rgb8", 0.0))]})
    upper = bag.rename(tmp_path / "REC.BAG")
    message = (f"{upper}: the rosbags library reads only lower-case suffixes (.bag, .db3, .mcap), not '.BAG': rename "
               "the file to REC.bag")
    _one_line_refusal(_run(upper, "--calib", stereo_sequence.calib, "-o", tmp_path / "o"), message)
    with pytest.raises(InputError, match=f"^{re.escape(message)}$"):
        read_calibration_or_rig(upper)
    # a ROS 2 bag folder's .DB3 is read through the folder, whose metadata.yaml names it
    folder = _distinct_frames_bag(tmp_path / "r2", ros2=True)
    db = next(folder.glob("*.db3"))
    meta = folder / "metadata.yaml"
    meta.write_text(meta.read_text().replace(db.name, db.with_suffix(".DB3").name))
    assert len(BagTopicSource(db.rename(db.with_suffix(".DB3")), "/cam0/image_raw")) == 4


# 6. faults of a message past the first, found by the opening scan before anything is written


def test_an_unsupported_encoding_or_new_size_mid_topic_is_refused_before_any_frame_is_written(
        stereo_sequence, tmp_path: Path) -> None:
    left, right = _frames(stereo_sequence)

    def bag_with(name: str, bad) -> Path:
        msgs = [(0.1 * k, _image(ROS1, img, "rgb8", 0.1 * k)) for k, img in enumerate(right)]
        msgs[2] = (0.2, bad)
        return write_bag(tmp_path / name, {"/cam0/image_raw": [(0.1 * k, _image(ROS1, img, "rgb8", 0.1 * k))
                                                               for k, img in enumerate(left)],
                                           "/cam1/image_raw": msgs})

    yuv = _image(ROS1, right[2], "rgb8", 0.2)
    yuv.encoding = "yuv422"
    small = _image(ROS1, np.ascontiguousarray(right[2][:24, :32]), "rgb8", 0.2)
    for name, bad, message in (
        ("enc.bag", yuv, "enc.bag /cam1/image_raw message 2: image encoding 'yuv422' is not supported (mono8, 8UC1, "
                         "mono16, 16UC1, rgb8, bgr8, 8UC3, rgba8, bgra8, bayer_rggb8, bayer_bggr8, bayer_gbrg8, "
                         "bayer_grbg8)"),
        ("size.bag", small, "size.bag /cam1/image_raw message 2: image is 32x24 but the first is 64x48 (frame 2)"),
    ):
        bag = bag_with(name, bad)
        with pytest.raises(InputError, match=f"^{re.escape(message)}$"):
            BagTopicSource(bag, "/cam1/image_raw")  # on opening, before any frame is read
        out = tmp_path / f"out_{name}"
        _one_line_refusal(_run(bag, "--calib", stereo_sequence.calib, "-o", out), message)
        assert not out.exists()

