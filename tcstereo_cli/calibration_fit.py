"""Whether a calibration fits the frames it is used with: a file made for frames of another size
is scaled to these (:func:`calibration_for_size`), and what looks wrong, such as a baseline in
millimetres or a principal point far from the frames' centre, is said (:func:`calibration_warnings`).
``tcstereo run`` and ``tcstereo eval`` both check their calibration so, with what the file says
beside the calibration read with it (:func:`read_rectified_calibration` for a command that takes
no unrectified rig). :func:`calibration_for_frames` does all three for a library caller: the file's
calibration for the frames it is used with, and what ``tcstereo run`` warns of it
(:func:`~tcstereo_cli.io.calib.read_calibration` returns it as written, right only for frames of the
size it was made for)."""

from __future__ import annotations

from numbers import Integral
from pathlib import Path

from tcstereo_cli.errors import InputError
from tcstereo_cli.geometry.camera import StereoCalibration
from tcstereo_cli.geometry.rectify import StereoRig
from tcstereo_cli.io.calib import (
    CalibrationFacts, calibration_facts, named_note, read_calibration, read_calibration_file,
)

__all__ = [
    "PLAUSIBLE_BASELINE_M", "SHORTEST_BASELINE_M", "calibration_for_frames", "calibration_for_size",
    "calibration_warnings", "doffs_fault", "read_rectified_calibration",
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
    says it is for frames of another size (:attr:`~tcstereo_cli.io.calib.CalibrationFacts.image_size`) of
    the same aspect ratio is scaled to these, as a rig's is; an OpenCV file that also holds the
    unrectified rig is named (:attr:`~tcstereo_cli.io.calib.CalibrationFacts.notes`), the notes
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


def doffs_fault(source: str | Path, offset: float, harmed: str) -> str:
    """What a Middlebury file's disparity offset does to ``harmed`` (what the caller would compute
    from depth): ``"calib.txt: Middlebury doffs 124.3 px: depth is fx * baseline / (d + doffs), which
    --depth here would get wrong; ..."``, one wording for ``tcstereo run``, ``tcstereo eval`` and
    :func:`calibration_for_frames`."""
    return f"{source}: Middlebury doffs {offset:g} px: depth is fx * baseline / (d + doffs), which {harmed}"


def calibration_for_frames(
    path: str | Path, size_hw: tuple[int, int], frames: str | Path | None = None
) -> tuple[StereoCalibration, list[str]]:
    """The rectified calibration of the file ``path`` for frames of ``size_hw`` ``(H, W)``, and what
    to warn of it, as ``tcstereo run --calib path`` takes it: read (:func:`read_rectified_calibration`),
    scaled to these frames when the file says it is for frames of another size of the same aspect
    ratio (:func:`calibration_for_size`), and checked (:func:`calibration_warnings`: a baseline in
    millimetres, a principal point far from the frames' centre). A Middlebury file's ``doffs``, which
    ``tcstereo run`` refuses with depth, point clouds and poses, is warned of: depth is
    ``fx * baseline / (d + doffs)``, which :class:`StereoCalibration` does not hold. Each warning is one
    line naming the file by ``path``.

    Args:
        path: the calibration file, in any format :func:`~tcstereo_cli.io.calib.read_calibration` reads.
        size_hw: ``(H, W)`` of the frames as read (``open_stereo(...)[0].size``); frames you resize
            yourself take the result's :meth:`~tcstereo_cli.geometry.camera.StereoCalibration.scaled`.
        frames: the left view's frames, whose KITTI folder picks the camera pair of a KITTI file.
    Returns:
        ``(calibration, warnings)``: the calibration for the frames (the file's own where it states no
        frame size or these frames'), and the warnings, empty when nothing looks wrong.
    Raises:
        ValueError: ``size_hw`` is not two positive integers.
        InputError: as :func:`read_rectified_calibration`; a file made for frames of another aspect
            ratio (:func:`calibration_for_size`).

    Example::

        left, right = open_stereo("seq/left", "seq/right")
        calib, notes = calibration_for_frames("seq/calib.json", left.size, frames="seq/left")
    """
    if len(size_hw) != 2 or not all(isinstance(v, Integral) and v > 0 for v in size_hw):
        raise ValueError(f"calibration_for_frames: size_hw must be the frames' (H, W), two positive integers, "
                         f"got {size_hw!r}")
    size = (int(size_hw[0]), int(size_hw[1]))
    calib, facts = read_rectified_calibration(path, frames)
    fitted, notes = calibration_for_size(calib, str(path), size, facts)
    notes += [f"{path}: {text}" for text in calibration_warnings(fitted, size)]
    if facts.disparity_offset:
        notes.append(doffs_fault(path, facts.disparity_offset, "depth_from_disparity, point clouds and a method given "
                                 "poses get wrong with this calibration; the disparity alone comes out right"))
    return fitted, notes
