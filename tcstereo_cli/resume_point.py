"""A run's resume point: what its frame loop carries from one frame to the next, saved so that
``tcstereo run --resume`` goes on from there instead of replaying every finished frame.

A temporal method's state after a frame depends on every frame before it, and so do the ``--poses
auto`` trajectory and the pose file's check (:mod:`~tcstereo_cli.geometry.pose_check`).
:func:`~tcstereo_cli.pipeline.run_sequence` therefore saves, now and then, everything its frame loop
carries (:class:`ResumePoint`) to ``OUT/.resume_state.pt``
(:data:`~tcstereo_cli.run_folder.RESUME_POINT`), and a ``--resume`` that finds one that fits the run
(:meth:`ResumePoint.fits`) restores it and continues at the frame after the one it names: that frame
and those before it are neither run nor replayed. The state restored is the one the loop held, bit for
bit, so the resumed run writes the files an uninterrupted one writes. Without a point that fits (none
saved yet, a run of an earlier version, a frame before it redone because a file of it was lost, a
damaged file) the run replays from its first frame, as before resume points were saved.

The file (:data:`FORMAT`, version :data:`VERSION`) is written by ``torch.save`` into a buffer and then
onto its name atomically (:func:`~tcstereo_cli.io.atomic.atomic_dump`: never half written), and read
with ``torch.load(weights_only=True)``, which loads tensors, numbers, strings, None and lists, tuples
and dicts of them, never a class: a file in an output folder is not trusted to run code. It holds::

    format, version, tcstereo   FORMAT, VERSION and the tcstereo version that saved it
    settings_sha256             sha256 of the run's settings as run.json records them (settings_sha256())
    frame, position             the input frame the state is after, and its place among the run's frames
    record_sha256               sha256 of that frame's run.json record, its timing left out (record_sha256())
    content_sha256              sha256 of every other entry, tensors' bytes included (content_sha256())
    method                      the method's save_state(state) (StereoMethod); None for a per-frame method
    online                      OnlinePoses.to_dict() with --poses auto, else None
    pose_check                  PoseFileCheck.to_dict() with a pose file being checked, else None
    dropped                     run.json's "poses" record once the pose file was found wrong, else None
    png_peak                    [the largest disparity written to PNG so far, its frame]
    samples                     SampleRange.seen_at() of 16-bit frames (images clipped so far), else None

numpy arrays are saved as tensors; the objects' ``from_dict`` take them back with :func:`saved_array`.

:class:`ResumePointSaves` says when a run saves one (after a rewrite of ``run.json``, so that the frame
it names is on record, at most every 10 s and with the time saving takes under 2 % of the run's), and a
run that stops early (Ctrl-C, SIGTERM, an error) saves the state after the last frame it finished,
held as a :class:`FrameMark` (the frame it stopped in had already changed some of it). A run that
completes removes the file: nothing is left to resume.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tcstereo_cli import __version__
from tcstereo_cli.errors import OutputError
from tcstereo_cli.io.atomic import atomic_dump, check_kept_folders

if TYPE_CHECKING:
    from tcstereo_cli.run_poses import OnlinePosesMark

__all__ = ["FORMAT", "VERSION", "FrameMark", "ResumePoint", "ResumePointSaves", "content_sha256", "read_resume_point",
           "record_sha256", "remove_resume_point", "save_resume_point", "saved_array", "settings_sha256"]

#: what a resume point's ``"format"`` says, and the version of its layout this code reads and writes
FORMAT = "tcstereo-resume-point"
VERSION = 2
#: the entries of a frame's run.json record that are its timing, which a replay or a resume does not repeat
_TIMING = ("ms", "pose_ms")


def _sha256_of(value: Any) -> str:
    """sha256 of ``value`` (JSON-ready) written as JSON with sorted keys."""
    text = json.dumps(value, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def settings_sha256(settings: dict[str, Any]) -> str:
    """What a resume point records of the run's settings (run.json ``"settings"``): their sha256."""
    return _sha256_of(settings)


def record_sha256(record: dict[str, Any]) -> str:
    """What a resume point records of its frame's run.json record: its sha256 without its timing
    (``ms``, ``pose_ms``)."""
    return _sha256_of({key: value for key, value in record.items() if key not in _TIMING})


def saved_array(value: Any, dtype: Any, shape: tuple[int | None, ...], name: str) -> np.ndarray:
    """An array of a saved object's dict (a tensor read back from a resume point, or an array) as
    a numpy array, checked to be of ``dtype`` and ``shape`` (None: any length on that axis).

    Raises:
        ValueError: ``"online.previous.left: expected a uint8 array of shape [*, *, 3], got float32 [4, 4]"``.
    """
    try:
        array = np.asarray(value)
    except (TypeError, ValueError, RuntimeError):
        array = np.asarray(None)
    fits = array.ndim == len(shape) and all(s is None or s == d for s, d in zip(shape, array.shape))
    if array.dtype != np.dtype(dtype) or not fits:
        want = "[" + ", ".join("*" if s is None else str(s) for s in shape) + "]"
        raise ValueError(f"{name}: expected a {np.dtype(dtype)} array of shape {want}, got {array.dtype} "
                         f"{list(array.shape)}")
    return array


def _saveable(value: Any) -> Any:
    """``value`` with each numpy array a tensor (a copy of it) and each numpy number a Python one, in
    the dicts, lists and tuples it is made of: what ``torch.load(weights_only=True)`` reads back."""
    import torch

    if isinstance(value, np.ndarray):
        return torch.from_numpy(np.array(value, order="C"))
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {key: _saveable(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(_saveable(item) for item in value)
    return value


def _feed(digest: Any, value: Any) -> None:
    """Feed ``value`` (a resume point's dict as :meth:`ResumePoint.to_dict` makes it or ``torch.load``
    reads it back) into the hash ``digest``, canonically: a tensor by its dtype, shape and bytes in
    order (whatever its memory format), a dict by its entries in the order of their keys' ``repr``, a
    list or tuple item by item, anything else by its type and ``repr`` (exact for floats)."""
    import torch

    if isinstance(value, torch.Tensor):
        t = value.detach().cpu().contiguous()
        digest.update(f"T{t.dtype}{list(t.shape)}:".encode())
        digest.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    elif isinstance(value, dict):
        digest.update(b"{")
        for key, item in sorted(value.items(), key=lambda entry: repr(entry[0])):
            _feed(digest, key)
            _feed(digest, item)
        digest.update(b"}")
    elif isinstance(value, (list, tuple)):
        digest.update(b"[")
        for item in value:
            _feed(digest, item)
        digest.update(b"]")
    else:
        digest.update(repr((type(value).__name__, value)).encode("utf-8", "surrogateescape"))


def content_sha256(data: dict[str, Any]) -> str:
    """The checksum a resume point's file records of its contents (``content_sha256``), over every
    other entry (:func:`_feed`): ``torch.load`` checks no checksum of a file's tensors, so without it a
    byte damaged on disk would be restored as part of the state, and every later frame differ."""
    digest = hashlib.sha256()
    _feed(digest, {key: value for key, value in data.items() if key != "content_sha256"})
    return digest.hexdigest()


def _count(value: Any, name: str) -> int:
    """``value``, a whole number >= 0 (not a bool), or ValueError naming it."""
    if type(value) is not int or value < 0:
        raise ValueError(f"{name} is not a whole number >= 0")
    return value


def _entry(data: dict[str, Any], name: str) -> dict[str, Any] | None:
    """``data[name]``, a dict or None, or ValueError naming it."""
    value = data.get(name)
    if value is not None and not isinstance(value, dict):
        raise ValueError(f"its {name} is not a dict")
    return value


@dataclass(frozen=True)
class FrameMark:
    """What the frame loop carried after one frame, held until it is saved: references, copied
    nothing (the arrays and states it holds are never changed in place; the online trajectory's
    lists, which only grow, by their lengths: :meth:`~tcstereo_cli.run_poses.OnlinePoses.mark`).
    The pipeline makes the :class:`ResumePoint` of the frame from it.

    Attributes:
        frame, position: the input frame, and its place among the run's frames.
        record_sha256: :func:`record_sha256` of its run.json record.
        state: the method's state after it.
        online: :meth:`OnlinePoses.mark() <tcstereo_cli.run_poses.OnlinePoses.mark>` after it, or None.
        pose_check: :meth:`PoseFileCheck.to_dict() <tcstereo_cli.geometry.pose_check.PoseFileCheck.to_dict>`
            after it, or None.
        dropped: run.json's ``poses`` record of a pose file found wrong by then, or None.
        png_peak: ``(largest disparity written to PNG up to it, its frame)``.
        samples: :meth:`SampleRange.mark() <tcstereo_cli.io.frames.SampleRange.mark>` after it (16-bit
            frames), or None.
    """

    frame: int
    position: int
    record_sha256: str
    state: Any
    online: OnlinePosesMark | None
    pose_check: dict[str, Any] | None
    dropped: dict[str, Any] | None
    png_peak: tuple[float, int]
    samples: tuple[int, int] | None = None


@dataclass(frozen=True)
class ResumePoint:
    """The state of a run's frame loop after one of its frames (the module docstring says each
    entry). ``method``, ``online`` and ``pose_check`` are the dicts of the objects' own
    ``save_state`` / ``to_dict``; as read back from a file their arrays are tensors."""

    frame: int
    position: int
    settings_sha256: str
    record_sha256: str
    method: dict[str, Any] | None
    online: dict[str, Any] | None
    pose_check: dict[str, Any] | None
    dropped: dict[str, Any] | None
    png_peak: tuple[float, int]
    samples: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        """What the file holds (numpy arrays as tensors), with the checksum of it (:func:`content_sha256`)."""
        data = _saveable({
            "format": FORMAT, "version": VERSION, "tcstereo": __version__,
            "settings_sha256": self.settings_sha256, "frame": self.frame, "position": self.position,
            "record_sha256": self.record_sha256, "method": self.method, "online": self.online,
            "pose_check": self.pose_check, "dropped": self.dropped, "png_peak": [self.png_peak[0], self.png_peak[1]],
            "samples": self.samples,
        })
        data["content_sha256"] = content_sha256(data)
        return data

    @classmethod
    def from_dict(cls, data: Any) -> "ResumePoint":
        """The point :meth:`to_dict` gave.

        Raises:
            ValueError: not a resume point, one of another format version or tcstereo version,
                or an entry of another type; the message says which, in a few words.
        """
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise ValueError("it is not a tcstereo resume point")
        if data.get("version") != VERSION:
            raise ValueError(f"it is of format version {data.get('version')!r}; this tcstereo reads {VERSION}")
        if data.get("tcstereo") != __version__:
            raise ValueError(f"tcstereo {data.get('tcstereo')} saved it; this is tcstereo {__version__}")
        if data.get("content_sha256") != content_sha256(data):
            raise ValueError("its contents do not match the checksum it records: damaged")
        digests = data.get("settings_sha256"), data.get("record_sha256")
        if not all(isinstance(d, str) for d in digests):
            raise ValueError("its digests are not strings")
        peak = data.get("png_peak")
        if not (isinstance(peak, (list, tuple)) and len(peak) == 2 and isinstance(peak[0], float)
                and math.isfinite(peak[0]) and type(peak[1]) is int):
            raise ValueError("its png_peak is not [a number, a frame]")
        return cls(frame=_count(data.get("frame"), "its frame"), position=_count(data.get("position"), "its position"),
                   settings_sha256=digests[0], record_sha256=digests[1], method=_entry(data, "method"),
                   online=_entry(data, "online"), pose_check=_entry(data, "pose_check"),
                   dropped=_entry(data, "dropped"), png_peak=(peak[0], peak[1]), samples=_entry(data, "samples"))

    def fits(self, indices: list[int], per_frame: dict[int, dict[str, Any]]) -> bool:
        """Whether this point (of the run's settings: compare :attr:`settings_sha256` first) is the
        state after a frame the run has on record: its frame is the run's frame at its position, every
        frame up to it is recorded and whole (``per_frame``: the records of the frames whose files are
        all there; a frame lost since is redone, and needs the state before it), and its record is
        the one the point was saved with."""
        if self.position >= len(indices) or indices[self.position] != self.frame:
            return False
        if any(i not in per_frame for i in indices[: self.position + 1]):
            return False
        return record_sha256(per_frame[self.frame]) == self.record_sha256


def save_resume_point(path: Path, point: ResumePoint) -> None:
    """Write ``point`` to ``path`` atomically (``torch.save``).

    Raises:
        OutputError: the file cannot be written (a full disk, the folder removed).
    """
    import torch

    data = point.to_dict()
    atomic_dump(path, lambda f: torch.save(data, f))


def read_resume_point(path: Path) -> tuple[ResumePoint | None, str]:
    """The resume point saved at ``path``: ``(point, "")``; ``(None, "")`` when there is none;
    ``(None, why)`` when the file is no point this tcstereo reads (cut short, damaged, of another
    format version or tcstereo version, contents that do not match their checksum or that cannot be
    read, such as a sparse tensor), ``why`` saying so in a few words."""
    if not path.is_file():
        return None, ""
    import torch

    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception:  # noqa: BLE001 - torch raises many kinds for a damaged file; each says it cannot be read
        # (torch's own words advise loading it without weights_only, which a file found in a folder must never be)
        return None, "it cannot be read: cut short or damaged"
    try:
        return ResumePoint.from_dict(data), ""
    except ValueError as err:
        return None, str(err)
    except Exception as err:  # noqa: BLE001 - torch's on odd tensors (a sparse one has no bytes to checksum)
        return None, f"its contents cannot be read ({type(err).__name__}: {' '.join(str(err).split())})"


def remove_resume_point(path: Path) -> None:
    """Remove the resume point at ``path`` (a run that completed needs none), quietly: a file that
    cannot be removed is only never used (a complete run resumes without it)."""
    try:
        path.unlink(missing_ok=True)
    except OSError:
        pass


class ResumePointSaves:
    """When a run saves its resume point, and the saving.

    A point of a frame that ``run.json`` does not record yet is of no use (``--resume`` takes a point
    only of a recorded frame), so the run asks :meth:`due` right after a rewrite of ``run.json``
    (:meth:`~tcstereo_cli.run_folder.RunJsonUpdates.frame_done`, every 2 s at most). A save is due
    ``min_interval_s`` after the last one (the first, that long after the run started) and never
    sooner than ``1 / max_share`` times as long as the last one took, so that saving takes less than
    ``max_share`` of the run's time. Measured with ``scripts/resume_bench.py`` (a loaded 2-core CPU):
    the shipped ``fast`` network's state at 640x480 is 4 MB (8.4 MB with that of ``--poses auto`` after
    10,000 frames) and took 65-70 ms to save, most of it writing the file to disk, against 7.7 s for a
    frame on that CPU: a point every frame would cost 1 % of such a run, and more than a GPU's frame of
    tens of ms; one every 10 s costs 0.7 % at most, and a run killed outright (SIGKILL, a power cut)
    replays at most the 10 s before it. Ctrl-C, SIGTERM and errors save the point at once (:meth:`save`).

    A point only spares a ``--resume`` the replay, so a save that fails as the run goes (a full disk, no
    permission: :meth:`try_save`) does not stop the run: the run says so once, and saves no more as it
    goes (:meth:`due` is False from then on; a run that stops still tries once, quietly). The file keeps
    the point it held, whole (written atomically), which a ``--resume`` goes on from.

    Attributes:
        saved: the frame of the point in the file, when this run saved it or resumed from it; None.
        failed: the fault of the save that failed as the run went (:meth:`try_save`); None.
    """

    def __init__(self, path: Path, min_interval_s: float = 10.0, max_share: float = 0.02) -> None:
        self.path, self.min_interval_s, self.max_share = path, min_interval_s, max_share
        self.last = time.perf_counter()
        self.cost = 0.0
        self.saved: int | None = None
        self.failed: OutputError | None = None

    def due(self) -> bool:
        """Whether a save is due now: never after one failed (:attr:`failed`)."""
        return self.failed is None and \
            time.perf_counter() - self.last >= max(self.min_interval_s, self.cost / self.max_share)

    def save(self, point: ResumePoint) -> None:
        """Save ``point`` now (:func:`save_resume_point`), timing it for :meth:`due`.

        Raises:
            OutputError: as :func:`save_resume_point`.
        """
        start = time.perf_counter()
        save_resume_point(self.path, point)
        self.last = time.perf_counter()
        self.cost = self.last - start
        self.saved = point.frame

    def try_save(self, point: ResumePoint) -> OutputError | None:
        """Save ``point`` as the run goes (:meth:`save`); the fault when the file cannot be written (a
        full disk, no permission), which stops the saving (:attr:`failed`), else None. The file keeps
        the point it held.

        Raises:
            OutputError: the run's output folder was removed or replaced meanwhile (what stops the run).
        """
        try:
            self.save(point)
        except OutputError as err:
            check_kept_folders(self.path)  # the folder gone is no save's fault: the run stops on it
            self.failed = err
            return err
        return None
