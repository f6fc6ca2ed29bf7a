"""Frames from the image topics of a ROS bag: ROS 1 ``.bag``, ROS 2 bag folders, ``.db3`` and ``.mcap``.

Robot recordings (EuRoC, TUM-VI, most stereo cameras' drivers) come as bags with one image topic
per camera. :class:`BagTopicSource` is one such topic as a :class:`~tcstereo_cli.io.frames.FrameSource`:
``sensor_msgs/Image`` (``mono8``, ``mono16``, ``rgb8``, ``bgr8``, ``rgba8``, ``bgra8``, ``8UC1``,
``8UC3``, ``16UC1`` and 8-bit Bayer encodings) or ``sensor_msgs/CompressedImage`` (JPEG, PNG), with
the messages' header stamps as the frame times (a topic whose stamps are all 0, unset by its driver,
is timed by the bag's record times instead, with a warning). :func:`bag_view_sources` opens two topics
(both timed by record time when either one's stamps are all 0: the two views are paired on one clock),
and :func:`~tcstereo_cli.io.frames.open_stereo` keeps the frames both cameras have
(:func:`~tcstereo_cli.io.frames.pair_views`): a message without a
partner within a third of the frame interval (a dropped frame) is left out, so that the pairs stay
in step.

Bags are read with the ``rosbags`` library (pure Python, no ROS install); it is an optional
dependency (``pip install 'tcstereo[ros]'``). What it cannot read (a damaged bag, a message whose
payload does not deserialise) is an :class:`~tcstereo_cli.errors.InputError` naming the bag, and the
topic and message where one is being read (:func:`_reading`).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from tcstereo_cli.errors import InputError
from tcstereo_cli.io.frames import FrameSource, SampleRange, _stored_channels, share_sample_range, to_rgb_uint8
from tcstereo_cli.wording import plural

__all__ = ["BAG_SUFFIXES", "BagTopicSource", "bag_view_sources", "bag_views", "first_messages", "image_topic_parts",
           "image_topics", "is_bag", "open_bag_topic", "view_topics"]

BAG_SUFFIXES = (".bag", ".db3", ".mcap")
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
_BAYER = {"bayer_rggb8": "COLOR_BayerBG2RGB", "bayer_bggr8": "COLOR_BayerRG2RGB",
          "bayer_gbrg8": "COLOR_BayerGR2RGB", "bayer_grbg8": "COLOR_BayerGB2RGB"}
_CHANNELS = {"mono8": 1, "8UC1": 1, "mono16": 1, "16UC1": 1, "rgb8": 3, "bgr8": 3, "8UC3": 3, "rgba8": 4, "bgra8": 4}
#: image_transport's names of an image's encoded sub-topic (``/cam/image_raw/compressed``)
TRANSPORTS = ("compressed", "compressedDepth", "theora")


def is_bag(path: str | Path) -> bool:
    """Whether ``path`` is a bag: a ``.bag``, ``.db3`` or ``.mcap`` file, or a ROS 2 bag folder
    (one holding ``metadata.yaml``)."""
    p = Path(path)
    return (p.is_file() and p.suffix.lower() in BAG_SUFFIXES) or (p.is_dir() and (p / "metadata.yaml").is_file())


def _read_errors() -> tuple[type[BaseException], ...]:
    """The exceptions ``rosbags`` raises for a bag it cannot read: its readers', deserialisers' and
    type store's own, the OSError of the file, the ``sqlite3`` and ``apsw`` errors of a damaged
    ``.db3``, and the ``struct.error``, UnicodeDecodeError and OverflowError of bytes that parse as
    no record, and the AssertionError of its ROS 1 reader's checks of record sizes. Not
    KeyboardInterrupt; :func:`_reading` wraps calls into rosbags alone, so that these name no
    fault of tcstereo's code."""
    import sqlite3
    import struct

    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag1 import ReaderError as Reader1Error
    from rosbags.rosbag2 import ReaderError as Reader2Error
    from rosbags.serde import SerdeError
    from rosbags.typesys import TypesysError

    errors: list[type[BaseException]] = [AnyReaderError, Reader1Error, Reader2Error, SerdeError, TypesysError,
                                         OSError, sqlite3.Error, struct.error, UnicodeDecodeError, OverflowError,
                                         AssertionError]
    try:
        import apsw  # rosbags reads ROS 2 .db3 files with it

        errors.append(apsw.Error)
    except ImportError:  # pragma: no cover - installed with rosbags
        pass
    return tuple(errors)


@contextmanager
def _reading(where: str) -> Iterator[None]:
    """Turn what ``rosbags`` raises for a bag it cannot read (:func:`_read_errors`) into one line,
    ``"{where}: cannot read the bag ({its message})"``: ``where`` names the bag, and the topic and
    message where one is being read. Wrap only calls into rosbags with it."""
    try:
        yield
    except _read_errors() as err:
        raise InputError(f"{where}: cannot read the bag ({' '.join(str(err).split()) or type(err).__name__})") from None


def _reader(path: Path) -> Any:
    """An unopened ``rosbags`` ``AnyReader`` of the bag (ROS 2 bags without message definitions
    read with the Humble type store).

    Raises:
        InputError: rosbags not installed; a bag file whose suffix is not in lower case
            (``.BAG``), which rosbags does not recognise: rename it; what :func:`_reading` turns
            into one line.
    """
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise InputError(f"{path}: reading ROS bags needs the rosbags package: pip install 'tcstereo[ros]'") from None
    bag = path.parent if path.suffix.lower() in (".db3", ".mcap") and (path.parent / "metadata.yaml").is_file() else path
    if bag.is_file() and bag.suffix != bag.suffix.lower():
        raise InputError(f"{path}: the rosbags library reads only lower-case suffixes ({', '.join(BAG_SUFFIXES)}), "
                         f"not {bag.suffix!r}: rename the file to {bag.with_suffix(bag.suffix.lower()).name}")
    with _reading(str(path)):
        return AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE))


def _open(path: Path) -> Any:
    """An opened reader, its faults as one-line :class:`InputError`s (:func:`_reading`; close it when done)."""
    reader = _reader(path)
    with _reading(str(path)):
        reader.open()
    return reader


def _message_name(path: Path, topic: str, i: int) -> str:
    """How messages name message ``i`` of ``topic``: ``rec.bag /cam0/image_raw message 3``."""
    return f"{path.name} {topic} message {i}"


def _topic_messages(reader: Any, conns: list[Any], name: Callable[[int], str]) -> Iterator[tuple[int, int, bytes, str]]:
    """``(i, record time ns, raw bytes, message type)`` of the messages of ``conns`` (an opened
    ``reader``'s connections of one topic), in recorded order; a fault in reading message ``i`` is
    :func:`_reading`'s InputError named ``name(i)``."""
    messages = iter(reader.messages(connections=conns))
    for i in itertools.count():
        with _reading(name(i)):
            item = next(messages, None)
        if item is None:
            return
        conn, t_ns, raw = item
        yield i, t_ns, raw, conn.msgtype


def _deserialize(reader: Any, raw: bytes, msgtype: str, where: str) -> Any:
    """The message of ``raw`` bytes, its faults (a truncated payload) :func:`_reading`'s InputError at
    ``where``, as is a type the bag's definitions lack (a damaged definition: rosbags' type store
    raises KeyError for it)."""
    with _reading(where):
        try:
            return reader.deserialize(raw, msgtype)
        except KeyError as err:
            raise InputError(f"{where}: cannot read the bag (it defines no message type {err})") from None


def image_topic_parts(topic: str) -> tuple[str, str]:
    """``(namespace, image name)`` of an image topic, image_transport's last part (:data:`TRANSPORTS`)
    left out: ``/cam0/image_raw`` -> ``("/cam0", "image_raw")``, ``/stereo/left/image_raw/compressed``
    -> ``("/stereo/left", "image_raw")``. A camera's ``camera_info`` is ``namespace/camera_info``."""
    above, _, last = topic.rpartition("/")
    if last in TRANSPORTS and above.rpartition("/")[2]:
        above, _, last = above.rpartition("/")
    return above, last


def image_topics(path: str | Path) -> list[str]:
    """The sorted image topics of a bag (those of :data:`IMAGE_TYPES`)."""
    reader = _open(Path(path))
    try:
        return sorted({c.topic for c in reader.connections if c.msgtype in IMAGE_TYPES})
    finally:
        reader.close()


def _channels(msg: Any, msgtype: str) -> int | None:
    """Colour channels of an image message as stored, alpha not counted: 1 (grey) or 3 (colour, Bayer
    too); an Image's by its encoding (:data:`_CHANNELS`), a CompressedImage's by decoding it; None
    when not known (an encoding not supported, data that do not decode)."""
    if msgtype.endswith("CompressedImage"):
        import cv2

        data = np.asarray(msg.data, dtype=np.uint8)
        img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
        return None if img is None else _stored_channels(img)
    enc = str(msg.encoding)
    if enc in _BAYER:
        return 3
    return None if enc not in _CHANNELS else min(_CHANNELS[enc], 3)


def _image_layout(msg: Any, where: str) -> tuple[str, int, int, int, int, int]:
    """``(encoding, H, W, step, bytes a sample, channels)`` of a ``sensor_msgs/Image``, read from its
    fields without touching its pixels.

    Raises:
        InputError: an encoding :func:`_decode` does not read; a size and step its data do not hold.
    """
    enc, h, w, step = str(msg.encoding), int(msg.height), int(msg.width), int(msg.step)
    if enc not in _CHANNELS and enc not in _BAYER:
        raise InputError(f"{where}: image encoding {enc!r} is not supported "
                         f"({', '.join(list(_CHANNELS) + list(_BAYER))})")
    depth = 2 if enc in ("mono16", "16UC1") else 1
    channels = _CHANNELS.get(enc, 1)
    size = len(msg.data)
    if h <= 0 or w <= 0 or step < w * channels * depth or size < h * step:
        raise InputError(f"{where}: {h}x{w} {enc} image with step {step} does not fit its {size} bytes")
    return enc, h, w, step, depth, channels


#: what begins a PNG file, and the type and CRC of its last chunk (IEND): a PNG without them is cut short
_PNG_SIGNATURE, _PNG_END = b"\x89PNG\r\n\x1a\n", b"IEND\xaeB`\x82"
#: the JPEG markers of a frame header (SOF0 to SOF15 but DHT, JPG and DAC), which holds the image's size
_JPEG_FRAMES = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}


class _Compressed(NamedTuple):
    """What the header of a CompressedImage's data says without decoding them (:func:`_compressed_layout`)."""

    kind: str  #: ``"PNG"`` or ``"JPEG"``
    size_hw: tuple[int, int] | None  #: ``(H, W)`` from the PNG's IHDR or the JPEG's frame header; None: cut short
    whole: bool  #: whether the data end where the image does (a PNG's IEND chunk, a JPEG's EOI after its scan)


def _jpeg_layout(data: bytes) -> _Compressed:
    """:class:`_Compressed` of a JPEG file's bytes: its segments walked to the frame header (the size)
    and the first scan, after which only its end marker (EOI) holds ``FF D9`` (the scan's bytes stuff
    every ``FF``)."""
    size, at = None, 2
    while at + 4 <= len(data) and data[at] == 0xFF:
        marker = data[at + 1]
        if marker == 0xFF:  # fill bytes
            at += 1
            continue
        if marker == 0x01 or 0xD0 <= marker <= 0xD7:  # markers without a length
            at += 2
            continue
        length = int.from_bytes(data[at + 2: at + 4], "big")
        if marker in _JPEG_FRAMES and at + 9 <= len(data):
            size = (int.from_bytes(data[at + 5: at + 7], "big"), int.from_bytes(data[at + 7: at + 9], "big"))
        if marker == 0xDA:  # the first scan: the image's end marker follows it
            return _Compressed("JPEG", size, data.find(b"\xff\xd9", at + 2 + length) >= 0)
        at += 2 + length
    return _Compressed("JPEG", size, False)


def _compressed_layout(data: bytes) -> _Compressed | None:
    """What the header of a CompressedImage's ``data`` says (:class:`_Compressed`), for PNG and JPEG
    (what image_transport's ``compressed`` writes, known by their signatures); None for data of
    another kind (which only decoding them tells)."""
    if data.startswith(_PNG_SIGNATURE):
        size = (int.from_bytes(data[20:24], "big"), int.from_bytes(data[16:20], "big")) if len(data) >= 24 else None
        return _Compressed("PNG", size, data.rfind(_PNG_END) > 8)
    if data.startswith(b"\xff\xd8\xff"):
        return _jpeg_layout(data)
    return None


def _check_compressed(msg: Any, where: str, i: int, first: _Compressed | None) -> None:
    """Refuse message ``i`` of a topic of compressed images (named ``where``) that could not be decoded
    or is not of the first message's size, as far as its data's header tells without decoding them
    (:func:`_compressed_layout`): data that are none, data neither PNG nor JPEG where the first
    message's are, an image cut short, another size than the first's. ``first``: the first message's
    (decoded), None where its header does not tell all of that (neither PNG nor JPEG), whose later
    messages decoding alone checks."""
    data = np.asarray(msg.data, dtype=np.uint8).tobytes()
    cannot = f"{where}: cannot decode the compressed image ({msg.format!r})"
    if not data:
        raise InputError(f"{cannot}: it holds no data")
    if first is None:
        return
    found = _compressed_layout(data)
    if found is None:
        raise InputError(f"{cannot}: its data begin {data[:8].hex(' ')}, as neither a PNG nor a JPEG file does "
                         f"(the first message's are {first.kind})")
    if found.size_hw is None or not found.whole:
        raise InputError(f"{cannot}: its {found.kind} data ({len(data)} bytes) end before the image does (cut short)")
    if first.size_hw is not None:
        _same_size(where, i, found.size_hw, first.size_hw)


def _same_size(where: str, i: int, size_hw: tuple[int, int], first_hw: tuple[int, int]) -> None:
    """Refuse message ``i`` of a topic (named ``where``) whose image is not of the first's ``(H, W)``."""
    if size_hw != first_hw:
        raise InputError(f"{where}: image is {size_hw[1]}x{size_hw[0]} but the first is {first_hw[1]}x{first_hw[0]} "
                         f"(frame {i})")


def _decode(msg: Any, msgtype: str, where: str, samples: SampleRange | None = None) -> np.ndarray:
    """``[H, W, 3]`` uint8 RGB of one image message; ``samples``: the range of 16-bit samples."""
    import cv2

    data = np.asarray(msg.data, dtype=np.uint8)
    if msgtype.endswith("CompressedImage"):
        img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
        if img is None:
            raise InputError(f"{where}: cannot decode the compressed image ({msg.format!r})")
        return to_rgb_uint8(img, where, samples)
    enc, h, w, step, depth, channels = _image_layout(msg, where)
    rows = data[: h * step].reshape(h, step)[:, : w * channels * depth]
    if depth == 2:
        img = rows.view(">u2" if msg.is_bigendian else "<u2").astype(np.uint16).reshape(h, w)
        return to_rgb_uint8(img, where, samples)
    img = np.ascontiguousarray(rows.reshape(h, w, channels) if channels > 1 else rows.reshape(h, w))
    if enc in _BAYER:
        return cv2.cvtColor(img, getattr(cv2, _BAYER[enc]))
    if enc in ("rgb8", "rgba8"):
        return np.ascontiguousarray(img[:, :, :3])
    return to_rgb_uint8(img, where)  # mono, bgr8 / 8UC3, bgra8


class BagTopicSource(FrameSource):
    """The frames of one image topic of a bag, in recorded order, read lazily.

    Opening reads the topic once (header stamps, the first image's size), every message
    deserialised, the first decoded, and the fields of each raw ``Image`` checked (:func:`_image_layout`:
    the encoding and size, which must be the first's), and of each ``CompressedImage`` what its data's
    header tells without decoding them (:func:`_check_compressed`: data there, PNG or JPEG where the
    first's are, not cut short, of the first's size), so that these faults are found before any frame
    is used (what only decoding finds, such as damaged pixel data, is found as its frame is read).
    The messages' header stamps must increase. A topic whose stamps are all 0 (:attr:`unstamped`:
    its driver left them unset) is timed by the bag's record times, which must increase, with a
    warning; so is the other view of the pair (:func:`bag_view_sources`).

    Attributes:
        unstamped: whether the header stamps are all 0.
        by_record_time: whether the bag's record times time the frames (:attr:`unstamped`, or the
            other view's stamps all 0).
        clock_partner: of an :attr:`unstamped` view, the other view's topic, whose stamps are set
            but which is timed by record time with it; None otherwise.

    Raises:
        InputError: a topic the bag does not hold (the message lists the image topics it does),
            a topic of another message type, no messages, stamps that do not increase, a message
            the bag cannot give or that does not deserialise (:func:`_reading`), an image encoding
            not read, an image that does not fit its data or whose size is not the first's, a
            compressed image that cannot be decoded as far as its header tells (:func:`_check_compressed`).
    """

    def __init__(self, path: str | Path, topic: str) -> None:
        self.path = Path(path)
        self.topic = topic
        reader = _open(self.path)
        try:
            conns = [c for c in reader.connections if c.topic == topic]
            if not conns:
                found = sorted({c.topic for c in reader.connections if c.msgtype in IMAGE_TYPES})
                raise InputError(f"{self.path}: no topic {topic!r}; its image topics: {', '.join(found) or 'none'}")
            self.msgtype = conns[0].msgtype
            if self.msgtype not in IMAGE_TYPES:
                raise InputError(f"{self.path}: topic {topic} holds {self.msgtype}, not images")
            stamps, recorded, first, probe = [], [], None, SampleRange()
            raw_images = not self.msgtype.endswith("CompressedImage")
            first_compressed: _Compressed | None = None  # what the first compressed image's header said
            for i, t_ns, raw, msgtype in _topic_messages(reader, conns, self.name):
                msg = _deserialize(reader, raw, msgtype, self.name(i))
                stamps.append(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
                recorded.append(1e-9 * t_ns)
                if first is None:
                    first = _decode(msg, self.msgtype, self.name(0), probe)
                    self._channels = _channels(msg, self.msgtype)
                    if not raw_images:  # what the header of one that decodes says, where it tells it all
                        found = _compressed_layout(np.asarray(msg.data, dtype=np.uint8).tobytes())
                        first_compressed = found if found and found.size_hw and found.whole else None
                elif raw_images:
                    _, h, w, *_ = _image_layout(msg, self.name(i))
                    _same_size(self.name(i), i, (h, w), first.shape[:2])
                else:
                    _check_compressed(msg, self.name(i), i, first_compressed)
        finally:
            reader.close()
        if first is None:
            raise InputError(f"{self.path}: topic {topic} has no messages")
        self._stamps = np.asarray(stamps, dtype=np.float64)
        self._recorded = np.asarray(recorded, dtype=np.float64)
        self.unstamped = not any(stamps)
        self.clock_partner: str | None = None
        self._time_by(record=self.unstamped)
        self._size = first.shape[:2]
        self._first_peak = probe.peak if probe.peak >= 0 else None
        share_sample_range([self], None)

    def _time_by(self, record: bool, because: str | None = None) -> None:
        """Time the frames by the bag's record times (``record``) or by the header stamps; ``because``:
        the other view, whose stamps are all 0, when that is why the record times are used.

        Raises:
            InputError: the times chosen do not increase (:func:`_increasing_times`).
        """
        where = f"{self.path}: {self.topic}"
        if because is not None:
            where += f" (timed by the bag's record times, as the header stamps of {because} are all 0)"
        self.by_record_time = record
        self._timestamps = _increasing_times(self._recorded if record else self._stamps, where,
                                             "recorded at" if record else "stamped")

    def __len__(self) -> int:
        return len(self._timestamps)

    @property
    def warnings(self) -> list[str]:
        """That the frames are timed by the bag's record times, the header stamps being all 0 (and,
        where the other view's are set, that its frames are timed so too: :attr:`clock_partner`)."""
        if not self.unstamped:
            return []
        if self.clock_partner is not None:
            return [f"{self.path}: the header stamps of {self.topic} are all 0 (unset): its frames and those of "
                    f"{self.clock_partner}, whose stamps are set, are timed by the bag's record (receive) times "
                    "instead, so that both views are paired on one clock"]
        return [f"{self.path}: the header stamps of {self.topic} are all 0 (unset): its frames are timed by the "
                "bag's record (receive) times instead"]

    @property
    def size(self) -> tuple[int, int]:
        return self._size

    def name(self, i: int) -> str:
        return _message_name(self.path, self.topic, i)

    @property
    def display_path(self) -> str:
        return f"{self.path} {self.topic}"

    @property
    def timestamps(self) -> np.ndarray:
        """The messages' header stamps, seconds; their record times when those time the frames
        (:attr:`by_record_time`)."""
        return self._timestamps

    def first_frame_peak(self) -> int | None:
        return self._first_peak

    def stored_channels(self) -> int | None:
        """The first message's channels (:func:`_channels`): a mono8 topic is grey, a bgr8 one colour."""
        return self._channels

    def _frames(self, start: int, stop: int, stride: int) -> Iterator[tuple[int, np.ndarray]]:
        if start >= stop:
            return
        reader = _open(self.path)
        try:
            conns = [c for c in reader.connections if c.topic == self.topic]
            for i, _, raw, msgtype in _topic_messages(reader, conns, self.name):
                if i >= stop:
                    return
                if i >= start and (i - start) % stride == 0:
                    img = _decode(_deserialize(reader, raw, msgtype, self.name(i)), self.msgtype, self.name(i),
                                  self.samples)
                    _same_size(self.name(i), i, img.shape[:2], self._size)
                    yield i, img
        finally:
            reader.close()


def _increasing_times(times: np.ndarray, where: str, timed: str) -> np.ndarray:
    """``times`` ``[N]`` (seconds) of a topic's messages when they increase.

    Raises:
        InputError: ``"{where} message {i} is {timed} ... s, not after message {i - 1}"`` for the
            first message that does not come after the one before.
    """
    bad = np.flatnonzero(np.diff(times) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise InputError(f"{where} message {i} is {timed} {times[i]:.9f} s, not after message {i - 1} "
                         f"({times[i - 1]:.9f} s)")
    return times


def _chosen_topics(path: Path, topics: tuple[str, ...] | None, count: int, pick: str, given: str) -> tuple[str, ...]:
    """``count`` image topics of a bag: ``topics`` when given (``count`` of them, else the error
    ``--topics: {given}, got N``), or the bag's own image topics, in sorted order, when it has
    exactly ``count`` (else the error asking to ``pick`` them)."""
    if topics is None:
        found = image_topics(path)
        if len(found) != count:
            raise InputError(f"{path}: holds {plural(len(found), 'image topic')} ({', '.join(found) or 'none'}); {pick}")
        return tuple(found)
    if len(topics) != count:
        raise InputError(f"--topics: {given}, got {len(topics)}")
    if len(set(topics)) != len(topics):
        raise InputError(f"--topics: {','.join(topics)} names one topic twice; the two views are two topics")
    return topics


def open_bag_topic(path: str | Path, topics: tuple[str, ...] | None = None) -> BagTopicSource:
    """The one image topic of a bag whose frames hold both views (``--stereo-layout sbs|tb``):
    ``topics`` ``(topic,)``, or the bag's only image topic."""
    p = Path(path)
    chosen = _chosen_topics(p, topics, 1, "name the one holding both views with --topics TOPIC",
                            "a bag of combined stereo frames takes one topic")
    return BagTopicSource(p, chosen[0])


def view_topics(path: str | Path, topics: tuple[str, ...] | None = None) -> tuple[str, str]:
    """The left and right image topics of a bag: ``topics`` when given (two of them), else the
    bag's two image topics in sorted order (``/cam0/...`` before ``/cam1/...``, ``left`` before
    ``right``).

    Raises:
        InputError: ``topics`` of another length; no ``topics`` and a bag with another number of
            image topics.
    """
    left, right = _chosen_topics(Path(path), topics, 2, "name the two views with --topics LEFT,RIGHT",
                                 "a bag with one topic per view takes two, LEFT,RIGHT")
    return left, right


def first_messages(path: str | Path, topics: list[str]) -> dict[str, Any]:
    """The first message of each of ``topics`` that the bag holds, deserialised (a topic the bag
    lacks is missing from the result); one that cannot be read is :func:`_reading`'s InputError."""
    p = Path(path)
    reader = _open(p)
    try:
        out: dict[str, Any] = {}
        for topic in topics:
            conns = [c for c in reader.connections if c.topic == topic]
            if not conns:  # (rosbags reads every topic when given none)
                continue
            for i, _, raw, msgtype in _topic_messages(reader, conns, lambda i: _message_name(p, topic, i)):
                out[topic] = _deserialize(reader, raw, msgtype, _message_name(p, topic, i))
                break
        return out
    finally:
        reader.close()


def bag_view_sources(path: str | Path, topics: tuple[str, ...] | None = None) -> tuple[BagTopicSource, BagTopicSource]:
    """The left and right views of a bag, from the topics of :func:`view_topics`, not yet paired
    by time (:func:`~tcstereo_cli.io.frames.pair_views` does that). Where one view's header stamps
    are all 0 (:attr:`BagTopicSource.unstamped`) and the other's are set, both are timed by the
    bag's record times: the stamps (capture times) and the record times (receive times) are two
    clocks, a transport latency apart, and paired across them the frames would be paired wrongly.

    Raises:
        InputError: what :func:`view_topics` and :class:`BagTopicSource` raise; record times of
            the stamped view that do not increase (:func:`_increasing_times`).
    """
    p = Path(path)
    topics = view_topics(p, topics)
    views = BagTopicSource(p, topics[0]), BagTopicSource(p, topics[1])
    if views[0].unstamped != views[1].unstamped:
        stamped, unstamped = views if views[1].unstamped else views[::-1]
        stamped._time_by(record=True, because=unstamped.topic)
        unstamped.clock_partner = stamped.topic
    return views


def bag_views(left: FrameSource, right: FrameSource) -> dict[str, list[Any]] | None:
    """What the two views read from a bag, for ``run.json``: ``{"topics": [left, right],
    "messages": [left, right]}`` (the same topic twice for combined frames); None when the views
    are not read from a bag."""
    found = []
    for view in (left, right):
        src: Any = view
        while not isinstance(src, BagTopicSource) and hasattr(src, "inner"):
            src = src.inner
        if not isinstance(src, BagTopicSource):
            return None
        found.append(src)
    return {"topics": [s.topic for s in found], "messages": [len(s) for s in found]}
