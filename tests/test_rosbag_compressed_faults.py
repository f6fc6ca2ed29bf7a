"""A ``sensor_msgs/CompressedImage`` topic whose later message cannot be decoded (no data, data that
are no image, an image cut short) or is of another size was found only as its frame was read,
mid-run, after the frames before it were written. Opening the topic now reads what each message's
header tells (the first message decoded, its format known), so that such a bag is refused at once,
in one line naming the bag, the topic and the message, before any output is made."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

pytest.importorskip("rosbags", reason="the rosbags package (pip install 'tcstereo[ros]') is not installed")

from rosbags.typesys import Stores, get_typestore  # noqa: E402
from test_rosbag import _frames, _header, write_bag  # noqa: E402

from tcstereo_cli.cli.main import cli  # noqa: E402
from tcstereo_cli.errors import InputError  # noqa: E402
from tcstereo_cli.io.rosbag import BagTopicSource  # noqa: E402

ROS1 = get_typestore(Stores.ROS1_NOETIC)
TOPIC = "/cam1/image_raw/compressed"


def _compressed(img: np.ndarray, t: float, kind: str = "png", data: bytes | None = None):
    """A CompressedImage of ``img`` (RGB) encoded as ``kind``, or holding ``data`` as they are."""
    if data is None:
        data = cv2.imencode(f".{'jpg' if kind == 'jpeg' else kind}", img[:, :, ::-1])[1].tobytes()
    return ROS1.types["sensor_msgs/msg/CompressedImage"](header=_header(ROS1, t), format=kind,
                                                         data=np.frombuffer(data, np.uint8).copy())


def _bag(path: Path, seq, kind: str, bad=None) -> Path:
    """Both views of the sequence as ``kind`` CompressedImage topics, message 2 of the right one ``bad``."""
    left, right = _frames(seq)
    rights = [(0.1 * k, _compressed(img, 0.1 * k, kind)) for k, img in enumerate(right)]
    if bad is not None:
        rights[2] = (0.2, bad)
    return write_bag(path, {"/cam0/image_raw/compressed": [(0.1 * k, _compressed(img, 0.1 * k, kind))
                                                           for k, img in enumerate(left)],
                            TOPIC: rights})


def _encoded(img: np.ndarray, kind: str) -> bytes:
    return cv2.imencode(".jpg" if kind == "jpeg" else ".png", img[:, :, ::-1])[1].tobytes()


@pytest.mark.parametrize("kind", ["png", "jpeg"])
def test_a_compressed_image_mid_topic_that_cannot_be_decoded_is_refused_on_opening(stereo_sequence, tmp_path: Path,
                                                                                   kind: str) -> None:
    right = _frames(stereo_sequence)[1]
    whole = _encoded(right[2], kind)
    name = kind.upper()
    cannot = f"{TOPIC} message 2: cannot decode the compressed image ('{kind}')"
    faults = {
        "empty": (_compressed(right[2], 0.2, kind, b""), f"{cannot}: it holds no data"),
        "garbage": (_compressed(right[2], 0.2, kind, b"not an image"),
                    f"{cannot}: its data begin 6e 6f 74 20 61 6e 20 69, as neither a PNG nor a JPEG file does (the "
                    f"first message's are {name})"),
        "cut": (_compressed(right[2], 0.2, kind, whole[: len(whole) // 2]),
                f"{cannot}: its {name} data ({len(whole) // 2} bytes) end before the image does (cut short)"),
        "small": (_compressed(np.ascontiguousarray(right[2][:24, :32]), 0.2, kind),
                  f"{TOPIC} message 2: image is 32x24 but the first is 64x48 (frame 2)"),
    }
    for fault, (bad, said) in faults.items():
        bag = _bag(tmp_path / f"{fault}.bag", stereo_sequence, kind, bad)
        message = f"{bag.name} {said}"
        with pytest.raises(InputError, match=f"^{re.escape(message)}$"):
            BagTopicSource(bag, TOPIC)  # on opening, before any frame is read
        out = tmp_path / f"out_{fault}"
        result = CliRunner().invoke(cli, [str(a) for a in ("run", bag, "--calib", stereo_sequence.calib, "-o", out,
                                                           "--method", "sgbm", "--max-disp", "16", "-q", "--no-video")])
        assert result.exit_code == 1 and "Traceback" not in result.output, result.output
        assert result.output.strip().splitlines() == [f"Error: {message}"], result.output
        assert not out.exists()  # nothing written, not even the first frames


def test_compressed_topics_that_decode_are_read_as_before(stereo_sequence, tmp_path: Path) -> None:
    """JPEG topics, and a PNG topic with a JPEG message among them, open and decode to their frames."""
    right = _frames(stereo_sequence)[1]
    for name, kind, bad in (("jpeg.bag", "jpeg", None), ("mixed.bag", "png", _compressed(right[2], 0.2, "jpeg"))):
        bag = _bag(tmp_path / name, stereo_sequence, kind, bad)
        src = BagTopicSource(bag, TOPIC)
        frames = [img for _, img in src._frames(0, len(src), 1)]
        assert len(frames) == 4 and all(f.shape == (48, 64, 3) for f in frames)
        decoded = cv2.imdecode(np.frombuffer(_encoded(right[2], "jpeg"), np.uint8), cv2.IMREAD_COLOR)[:, :, ::-1]
        assert np.array_equal(frames[2], decoded)  # message 2, a JPEG in both bags
