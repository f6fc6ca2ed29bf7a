"""Whether a calibration fits the frames it is used with: a file made for frames of another size
is scaled to these (:func:`calibration_for_size`), and what looks wrong, such as a baseline in
millimetres or a principal point far from the frames' centre, is said (:func:`calibration_warnings`).
``tcstereo run`` and ``tcstereo eval`` both check their calibration so, with what the file says
beside the calibration read with it (:func:`read_rectified_calibration` for a command that takes
no unrectified rig)."""

from __future__ import annotations

from pathlib import Path

from tcstereo_cli.errors import InputError
from tcstereo_cli.geometry.camera import StereoCalibration
from tcstereo_cli.geometry.rectify import StereoRig
from tcstereo_cli.io.calib import (
    CalibrationFacts, calibration_facts, named_note, read_calibration, read_calibration_file,
)

__all__ = [
    "PLAUSIBLE_BASELINE_M", "SHORTEST_BASELINE_M", "calibration_for_size", "calibration_warnings",
    "read_rectified_calibration",
]


#: A baseline longer than this (metres) is more likely a calibration in millimetres.
PLAUSIBLE_BASELINE_M = 5.0
#: ... and one shorter than this (metres; phones' stereo pairs are about 10 mm apart) one in metres
#: read as millimetres, such as a Middlebury ``baseline=`` (millimetres there) written in metres.
SHORTEST_BASELINE_M = 0.002


def calibration_warnings(calib: StereoCalibration, size_hw: tuple[int, int]) -> list[str]:
    """What looks wrong about ``calib`` for frames of ``size_hw`` ``(H, W)``: a baseline over
    :data:`PLAUSIBLE_BASELINE_M` (millimetres read as metres) or under :data:`SHORTEST_BASELINE_M`
    (the other way round), a principal point outside the frame or outside its middle 60 % (a
    calibration made for another image size). Empty when nothing does."""
    h, w = size_hw
    found = []
    if calib.baseline_m > PLAUSIBLE_BASELINE_M:
        found.append(f"the baseline is {calib.baseline_m:g} m; if the calibration is in millimetres, depth and "
                     "point clouds come out 1000x too far (give it in metres)")
    if calib.baseline_m < SHORTEST_BASELINE_M:
        found.append(f"the baseline is {calib.baseline_m:g} m; if it was given in metres where millimetres are "
                     "read (Middlebury's baseline=), depth and point clouds come out 1000x too near")
    if not (-0.5 <= calib.cx <= w - 0.5 and -0.5 <= calib.cy <= h - 0.5):
        found.append(f"the principal point ({calib.cx:g}, {calib.cy:g}) lies outside the {w}x{h} frames; "
                     "is the calibration for another image size?")
    elif abs(calib.cx - (w - 1) / 2) > w / 5 or abs(calib.cy - (h - 1) / 2) > h / 5:  # outside the middle 60 %
        centred = f"{round(2 * calib.cx + 1)}x{round(2 * calib.cy + 1)}"
        found.append(f"the principal point ({calib.cx:g}, {calib.cy:g}) lies far from the centre of the {w}x{h} "
                     f"frames, where a lens's usually is (it would be central in {centred} frames); is the "
                     "calibration for another image size?")
    return found


def calibration_for_size(
    calib: StereoCalibration, source: str | None, size_hw: tuple[int, int], facts: CalibrationFacts | None = None
) -> tuple[StereoCalibration, list[str]]:
    """``calib`` for frames of ``size_hw`` ``(H, W)``, with what to warn: a calibration file that
    says it is for frames of another size (:func:`~tcstereo_cli.io.calib.stated_image_size`) of
    the same aspect ratio is scaled to these, as a rig's is; an OpenCV file that also holds the
    unrectified rig is named (:func:`~tcstereo_cli.io.calib.rectified_and_rig_notes`), the notes
    naming the file by ``source`` (:func:`~tcstereo_cli.io.calib.named_note`). ``facts``:
    those of the file ``source``, read with the calibration
    (:func:`~tcstereo_cli.io.calib.read_calibration_file`); without them the file is read for them,
    once (:func:`~tcstereo_cli.io.calib.calibration_facts`).

    Raises:
        InputError: the file's frames have another aspect ratio.
    """
    if source is None or source == "flags":
        return calib, []
    if facts is None:
        facts = calibration_facts(source)
    notes, stated = [named_note(source, note) for note in facts.notes], facts.image_size
    if stated is None or stated == size_hw:
        return calib, notes
    (sh, sw), (h, w) = stated, size_hw
    if abs(sw * h - w * sh) > 0.01 * w * sh:
        raise InputError(f"{source}: the calibration is for {sw}x{sh} frames, these are {w}x{h} (another aspect ratio)")
    return calib.scaled(w / sw, h / sh), [*notes, f"{source}: the calibration is for {sw}x{sh} frames; it is "
                                                  f"scaled to these {w}x{h} ones"]


def read_rectified_calibration(
    path: str | Path, frames: str | Path | None = None
) -> tuple[StereoCalibration, CalibrationFacts]:
    """:func:`~tcstereo_cli.io.calib.read_calibration` and the
    :class:`~tcstereo_cli.io.calib.CalibrationFacts` of the file, which is opened and parsed once for
    both (:func:`~tcstereo_cli.io.calib.read_calibration_file`), for a command that takes no
    unrectified rig. ``frames``: the left view's frames, whose KITTI folder picks the pair of a
    KITTI file.

    Raises:
        InputError: as :func:`~tcstereo_cli.io.calib.read_calibration_file`, and an unrectified rig
            refused in the words of :func:`~tcstereo_cli.io.calib.read_calibration` (which reads the
            file again for that).
    """
    calib, facts = read_calibration_file(path, frames=frames)
    if isinstance(calib, StereoRig):
        read_calibration(path, frames)  # raises: its refusal of an unrectified rig
        raise AssertionError(f"{path}: read_calibration took an unrectified rig")  # pragma: no cover
    return calib, facts
