"""A run's output folder: the names a run writes, who may write into the folder, and ``run.json``.

:func:`claim_out_dir` decides whether a run may start in a folder (and what an
``--overwrite`` removes, with :func:`remove_earlier_run`), :class:`FolderLock` keeps a second
run out while one writes (naming what holds the folder when it refuses one), :class:`RunJsonUpdates`
rewrites the run's record as frames finish, :class:`FirstFrameCleanup` takes back what a stopped run
wrote that its record does not hold (the frame it was writing; before its first frame, everything), and
:func:`read_run_json`, :func:`differences` and :func:`frame_is_whole` are what
``--resume`` checks an earlier run with. :func:`runs_holding` names the runs a path lies in.
:func:`run_record` tells a run's ``run.json`` (its ``"tool"`` is :data:`RUN_TOOL`) from another
tool's file of that name, which is no earlier run.
"""

from __future__ import annotations

import errno
import json
import math
import os
import tempfile
import time
from collections.abc import Callable, Collection, Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from tcstereo_cli.errors import InputError, OutputError
from tcstereo_cli.io.atomic import atomic_files, atomic_write, folder_emptied, is_temporary
from tcstereo_cli.io.disparity import DISPARITY_FORMATS, read_disparity
from tcstereo_cli.io.frames import is_glob
from tcstereo_cli.run_report import REPORT_MD, RUN_JSON, RUN_TOOL, render_run_report, run_frame_indices

__all__ = ["HOLDER_ATTRIBUTE", "POSE_FILES", "RESUME_POINT", "RUN_FILES", "RUN_SUBFOLDERS", "RUN_TOOL", "VIDEO_FILE",
           "FirstFrameCleanup", "FolderLock", "ReportNotRendered", "RunJsonUpdates", "claim_out_dir", "differences",
           "disp_file", "frame_is_whole", "frame_stem", "others_left", "prepare_out_dir", "read_run_json",
           "remove_earlier_run", "remove_stale_temporaries", "run_folder_of", "run_record", "runs_holding", "setting_at", "temporaries", "utc_now"]

#: the preview video's name in the run's folder
VIDEO_FILE = "disparity.mp4"
#: What a run writes: ``NNNNNN.*`` files in these subfolders, and these files.
RUN_SUBFOLDERS = ("disp", "depth", "ply", "rgb")
#: the trajectory a ``--poses auto`` run writes
POSE_FILES = ("poses_tum.txt", "poses_kitti.txt")
RUN_FILES = (RUN_JSON, REPORT_MD, VIDEO_FILE, *POSE_FILES)
#: the resume point of an unfinished run (:mod:`~tcstereo_cli.resume_point`): hidden, and the run's only
#: beside its ``run.json`` (a folder holding it alone holds no run, so it is none of :data:`RUN_FILES`,
#: which a new run refuses to start among); ``--overwrite`` removes it with the earlier run's files
RESUME_POINT = ".resume_state.pt"


#: the extended attribute of a folder a :class:`FolderLock` holds that names the command holding it
HOLDER_ATTRIBUTE = "user.tcstereo.holder"


class FolderLock:
    """An exclusive ``flock`` on a folder, so that two runs cannot write into one at once (a second
    ``--resume`` or ``--overwrite`` of a run still going would mix their frames). The kernel
    drops it when the process ends, however it ends; no lock file is left. Where ``fcntl`` is
    missing (Windows), or the file system takes no locks (``ENOLCK``, ``EOPNOTSUPP``), there is no lock.

    While it holds the folder, the command that took it is recorded in the folder's extended
    attribute :data:`HOLDER_ATTRIBUTE` (removed again before the lock is let go; a process killed
    outright leaves it, and the next lock on the folder replaces or removes it), so that a command
    refused names what holds the folder: ``runs/a is in use by another tcstereo train`` to a
    ``tcstereo run``, not ``... another tcstereo run``. Where it cannot be read (a holder that records
    none, a file system without extended attributes, a platform without them) the refusal says
    ``holder``.

    Raises:
        OutputError: another process holds the folder; the folder cannot be opened.
    """

    def __init__(self, folder: Path, holder: str = "tcstereo command", option: str = "-o",
                 command: str | None = None) -> None:
        """Lock ``folder`` for ``command`` (``"tcstereo run"``; None: a holder that does not say); a
        refusal names the holder the folder records, or else ``holder``, and ``option``, the option
        that names the folder (``tcstereo train`` names ``--out``)."""
        self.fd: int | None = None
        #: ``(st_dev, st_ino)`` of the folder locked (where there is no lock, of the folder now), so that a
        #: run can tell it from a folder made anew at its path (:func:`~tcstereo_cli.io.atomic.kept_folder`)
        self.identity: tuple[int, int] | None = None
        self.recorded = False  # whether this lock named its command in the folder
        try:
            import fcntl
        except ImportError:
            self.identity = _identity(folder)
            return
        try:
            self.fd = os.open(folder, os.O_RDONLY)
        except OSError as err:
            raise OutputError(f"cannot open the folder {folder}: {err.strerror or err}") from None
        found = os.fstat(self.fd)
        self.identity = (found.st_dev, found.st_ino)
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            if err.errno not in (errno.EWOULDBLOCK, errno.EAGAIN):  # a file system without locks: none, as on Windows
                self.close()
                return
            held_by = _recorded_holder(self.fd) or holder
            self.close()
            raise OutputError(f"{folder} is in use by another {held_by}; wait for it to finish, "
                              f"or choose another {option}") from None
        self._record(command)

    def _record(self, command: str | None) -> None:
        """Name ``command`` as the folder's holder (:data:`HOLDER_ATTRIBUTE`), or, for None, remove a
        name a holder killed outright left there; best effort (the name only words a refusal)."""
        if self.fd is None:
            return
        try:
            if command is not None:
                os.setxattr(self.fd, HOLDER_ATTRIBUTE, command.encode("utf-8"))
                self.recorded = True
            else:
                os.removexattr(self.fd, HOLDER_ATTRIBUTE)
        except (AttributeError, OSError):  # none recorded, no extended attributes here (or on this platform)
            pass

    def close(self) -> None:
        if self.fd is not None:
            if self.recorded:  # before the lock is let go: the next holder's name is its own
                self._record(None)
                self.recorded = False
            os.close(self.fd)
            self.fd = None

    def __enter__(self) -> "FolderLock":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _recorded_holder(fd: int) -> str | None:
    """The command the folder open as ``fd`` records as its holder (:class:`FolderLock`), when it
    records one that reads as a name (one line of printable text, a short one); None otherwise."""
    try:
        name = os.getxattr(fd, HOLDER_ATTRIBUTE).decode("utf-8")
    except (AttributeError, OSError, UnicodeDecodeError):
        return None
    return name if name and name.isprintable() and len(name) <= 64 else None


def prepare_out_dir(out_dir: Path) -> bool:
    """Create ``out_dir`` and make sure a file can be created in it; returns whether this call
    created it (for :class:`FirstFrameCleanup`)."""
    try:
        out_dir.mkdir(parents=True)
        created = True
    except FileExistsError:
        created = False
    except OSError as err:
        raise OutputError(f"cannot create output folder {out_dir}: {err.strerror or err}") from None
    if out_dir.is_symlink() and not out_dir.exists():
        raise OutputError(f"{out_dir}: output path is a broken symbolic link (to {os.readlink(out_dir)}, which does "
                          "not exist); create that folder, or choose another -o")
    if not out_dir.is_dir():
        raise OutputError(f"{out_dir}: output path exists and is not a folder")
    try:
        with tempfile.TemporaryFile(dir=out_dir):
            pass
    except OSError as err:
        raise OutputError(f"output folder {out_dir} is not writable: {err.strerror or err}") from None
    return created


def run_record(path: Path) -> tuple[dict[str, Any] | None, str]:
    """The ``run.json`` at ``path`` if it is a tcstereo run's record: a JSON object whose ``"tool"``
    is :data:`RUN_TOOL`, as every run writes it (another tool's ``run.json`` is no run of ours).

    Returns:
        ``(record, "")``; or ``(None, why)`` for anything else, ``why`` saying what it is instead
        (``"no run.json"``, ``"out/run.json is a folder, not a run's record"``, ``"out/run.json is not
        JSON: ..."``, ...).
    """
    if not os.path.lexists(path):
        return None, f"no {path.name}"
    if path.is_dir():
        return None, f"{path} is a folder, not a run's record"
    if not path.is_file():
        broken = path.is_symlink() and not path.exists()
        return None, f"{path} is {'a broken symbolic link' if broken else 'not a file'}"
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except OSError as err:
        return None, f"{path} cannot be read: {err.strerror or err}"
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        return None, f"{path} is not JSON: {err}"
    if not isinstance(doc, dict) or doc.get("tool") != RUN_TOOL:
        said = f"it says \"tool\": {json.dumps(doc['tool'])}" if isinstance(doc, dict) and "tool" in doc \
            else f"it does not say \"tool\": \"{RUN_TOOL}\""
        return None, f"{path} is not a tcstereo run's record: {said}"
    return doc, ""


def _earlier_outputs(out_dir: Path, doc: dict[str, Any]) -> list[Path]:
    """The files of the run whose record (``out_dir/run.json``) is ``doc``: what its settings had it
    write, for the frames it was to run, its :data:`RESUME_POINT`, and the temporaries a killed run
    left, each once (a record may name a file twice: a format listed twice, a pose file named as
    another of its files); other files stay, and so do names a record edited by hand gives outside
    :data:`RUN_FILES` and the formats a run writes.

    Raises:
        OutputError: the record does not say what its run wrote (its settings cannot be read): no
            file is taken by its name alone, as it may be a dataset's.
    """
    try:
        indices, outputs = run_frame_indices(doc["settings"]), doc["settings"]["outputs"]
        formats = [str(f) for f in outputs["formats"]]
        if not formats or any(f not in DISPARITY_FORMATS for f in formats):
            raise ValueError(f"formats {formats}")
        named = [str(name) for name in (doc.get("poses") or {}).get("files") or []]
        if (doc["settings"].get("poses") or {}).get("source") == "auto":  # written before the record names them
            named += list(POSE_FILES)
        files = [RUN_JSON, REPORT_MD, *([VIDEO_FILE] if doc.get("video") or _wrote_a_video(doc) else []),
                 *(name for name in named if name in RUN_FILES), RESUME_POINT]
        found = [out_dir / name for name in files if (out_dir / name).is_file()]
        found += [path for i in indices for path in frame_files(out_dir, i, formats, bool(outputs.get("depth")),
                                                                bool(outputs.get("ply")), bool(outputs.get("rgb")))
                  if path.is_file()]
    except (ValueError, KeyError, TypeError, AttributeError) as err:
        raise OutputError(f"{out_dir / RUN_JSON} does not say which files its run wrote (its settings cannot be "
                          f"read: {type(err).__name__} {err}); --overwrite removes nothing by name alone: remove "
                          "them yourself, or choose another -o") from None
    return list(dict.fromkeys([*found, *temporaries(out_dir)]))


def _wrote_a_video(doc: dict[str, Any]) -> bool:
    """Whether the run of the record ``doc`` may have written its :data:`VIDEO_FILE` though the
    record does not say so (a video is renamed into place before its record is rewritten): its
    ``settings.outputs.video`` (it, or the run it continued, rendered one) is true; for a record
    made before that was recorded, an incomplete one (a complete record names its video)."""
    said = ((doc.get("settings") or {}).get("outputs") or {}).get("video")
    return bool(said) if isinstance(said, bool) else doc.get("complete") is not True


def others_left(out_dir: Path) -> list[str]:
    """The names in ``out_dir`` and in its run's frame folders (:data:`RUN_SUBFOLDERS`, as
    ``disp/extra.txt``) that are none of a run's (:data:`RUN_FILES`, :data:`RUN_SUBFOLDERS`, hidden
    names, temporaries): what ``--overwrite`` leaves beside the new run once it removed the earlier
    run's files (a ``fuse`` cloud of the earlier run, an exported video, notes, a frame its record does
    not name), sorted."""
    if not out_dir.is_dir():
        return []
    ours = {*RUN_FILES, *RUN_SUBFOLDERS}
    names = [p.name for p in out_dir.iterdir() if p.name not in ours and not p.name.startswith(".")]
    for sub in RUN_SUBFOLDERS:
        if (out_dir / sub).is_dir():
            names += [f"{sub}/{p.name}" for p in (out_dir / sub).iterdir() if not p.name.startswith(".")]
    return sorted(names)


def remove_earlier_run(out_dir: Path, files: Sequence[Path]) -> None:
    """Remove the earlier run's ``files`` (what :func:`claim_out_dir` returned), its ``run.json``
    last whatever their order (a folder an interruption leaves half cleared still holds a run,
    which ``--overwrite`` replaces, rather than its files without their record, which every run
    refuses), then the run subfolders left empty."""
    record = out_dir / RUN_JSON
    for path in [*(p for p in files if p != record), *(p for p in files if p == record)]:
        path.unlink(missing_ok=True)
    for sub in RUN_SUBFOLDERS if files else ():
        if (out_dir / sub).is_dir() and not any((out_dir / sub).iterdir()):
            (out_dir / sub).rmdir()


def temporaries(out_dir: Path) -> list[Path]:
    """The hidden temporaries of atomic writes (:func:`~tcstereo_cli.io.atomic.is_temporary`) in
    ``out_dir`` and its run's subfolders: what a run killed mid-write (SIGKILL, a power cut) left."""
    folders = [out_dir, *(out_dir / sub for sub in RUN_SUBFOLDERS)]
    return sorted(p for d in folders if d.is_dir() for p in d.iterdir() if p.is_file() and is_temporary(p.name))


def remove_stale_temporaries(folder: Path, found: Sequence[Path], lock: FolderLock,
                             warn: Callable[[str], None] | None, writer: str) -> None:
    """Remove ``found``, hidden temporaries of atomic writes in or under ``folder`` (:func:`temporaries`),
    whose ``lock`` this process holds: no other ``writer`` (``"tcstereo train"``) writes there, so they
    are what one killed outright (SIGKILL, the OOM killer, a power cut) left. Where the file system
    took no lock (``lock.fd`` None) another may be writing them: they stay, and ``warn`` says so in
    one line."""
    if not found:
        return
    if lock.fd is None:
        if warn is not None:
            shown = ", ".join(str(p.relative_to(folder)) for p in found[:3]) + (", ..." if len(found) > 3 else "")
            warn(f"{folder} holds hidden temporaries that a killed {writer} may have left ({shown}); this file system "
                 f"takes no locks, so whether another {writer} still writes them cannot be told: they are left as "
                 f"they are (delete them once no {writer} writes there)")
        return
    for path in found:
        path.unlink(missing_ok=True)


def run_folder_of(folder: Path, names: Collection[str] = ("disp",), itself: bool = True) -> Path | None:
    """The ``tcstereo run`` folder that ``folder`` is, or whose frame folder named one of ``names``
    (:data:`RUN_SUBFOLDERS`) it is; None for another folder. The run's record says which input
    frames its outputs are (it may have left frames out).

    Args:
        folder: a folder named on the command line (it may be a link, or hold ``.`` or ``..``).
        names: the frame folders asked for (``disp`` for the maps, ``ply`` for the clouds).
        itself: ``folder`` may be the run itself: one holding ``run.json`` and a folder of ``names``.
    Returns:
        ``folder`` itself; else the run whose frame folder ``folder`` is after resolving links,
        given as ``folder.parent`` where that is the run (the path the user wrote), else resolved.
    """
    if itself and (folder / RUN_JSON).is_file() and any((folder / name).is_dir() for name in names):
        return folder
    real = folder.resolve()
    if real.name not in names or not (real.parent / RUN_JSON).is_file():
        return None
    return folder.parent if folder.parent.resolve() == real.parent else real.parent


def runs_holding(path: Path) -> list[Path]:
    """The runs whose folder ``path`` lies in, innermost first, each once: of each folder above
    ``path``, the run whose frame folder it is (:func:`run_folder_of`), or the folder itself when it
    is a tcstereo run (its ``run.json`` a run's record, :func:`run_record`, beside a frame folder).
    ``export-video A -o B/disparity.mp4`` lies in the run ``B``, whose own video that is, though
    ``B`` is not the run rendered."""
    found: list[Path] = []
    for folder in path.parents:
        run = run_folder_of(folder, RUN_SUBFOLDERS, itself=False)
        if run is None and run_folder_of(folder, RUN_SUBFOLDERS) == folder and run_record(folder / RUN_JSON)[0]:
            run = folder
        if run is not None and all(run.resolve() != other.resolve() for other in found):
            found.append(run)
    return found


def claim_out_dir(out: Path, inputs: Sequence[Path | str | None], resume: bool, overwrite: bool) -> list[Path]:
    """Check that a run may write into ``out``; returns the earlier run's files to remove.

    A folder without any of the names a run writes (:data:`RUN_FILES`, :data:`RUN_SUBFOLDERS`)
    is taken as it is (its other files are left alone), and ``resume`` continues the run there.
    A folder that holds an earlier run (a tcstereo run's ``run.json``, :func:`run_record`) needs
    ``overwrite``; that run's outputs are then replaced, unless one of ``inputs`` is among them. A
    folder that holds those names but no run (a dataset's ``disp/``, another tool's ``run.json``)
    is refused, and so is an input folder itself, or a glob's (``-o`` the left frames' folder: the
    run's record and folders would lie among its frames), and a folder that is, or lies in, another
    run's frame folder (``-o OTHER/disp``, :func:`run_folder_of`), as ``export-video`` and ``fuse``
    refuse it.
    """
    for item in inputs:
        if item is None or str(item) == "-":
            continue
        folder = Path(item) if Path(item).is_dir() else Path(item).parent if is_glob(item) else None
        if folder is not None and folder.is_dir() and folder.resolve() == out.resolve():  # a folder, a glob's folder
            raise OutputError(f"-o {out} is the input folder {folder}: the run's files would lie among its frames; "
                              "choose another -o")
    real = out.resolve()
    for folder in [real, *real.parents]:  # -o OTHER/disp: the run's files would lie among the other run's frames
        other = run_folder_of(folder, RUN_SUBFOLDERS, itself=False)
        if other is not None and run_record(other / RUN_JSON)[0] is not None:
            where = "" if folder == real else "in "
            shown = next((p for p in out.parents if p.resolve() == other), other)  # as -o spells it, where it does
            raise OutputError(f"-o {out} is {where}the {folder.name}/ folder of the run {shown}: the run's files would "
                              "lie among that run's frames; choose another -o")
    taken = [name for name in (*RUN_FILES, *RUN_SUBFOLDERS) if os.path.lexists(out / name)] if out.is_dir() else []
    if resume or not taken:
        return []
    doc, why = run_record(out / RUN_JSON)
    if doc is None:
        raise OutputError(f"{out} holds {', '.join(taken)} but no tcstereo run ({why}); "
                          "a run would write over them: choose another -o")
    if not overwrite:
        raise OutputError(f"{out} holds an earlier run ({RUN_JSON}); pass --resume to continue it, "
                          "--overwrite to replace it, or choose another -o")
    earlier = _earlier_outputs(out, doc)
    doomed = {p.resolve() for p in earlier} | {(out / sub).resolve() for sub in RUN_SUBFOLDERS}
    for item in inputs:
        if item is not None and str(item) != "-":
            path = Path(item).resolve()
            if path in doomed or path.parent in doomed:
                raise OutputError(f"--overwrite would delete the input {item} (it is an output of the run in {out})")
    return earlier


class FirstFrameCleanup:
    """Takes back what a run wrote that its record does not hold when it ends (an error, Ctrl-C):
    the files of the frame it was writing, and, before it finished a frame, the rest too, so that
    the same command, corrected, runs again in the folder (a record of no frames would have every
    later run refused without ``--overwrite``, or ``--resume`` redo nothing).

    It removes the files given to :meth:`wrote` since the last frame finished (the files of the
    frame the run was writing, which its record does not list, so that no frame is left half
    written: ``disp/`` without ``depth/``); and before the first frame finished also the run's
    ``run.json``, the folders it named as about to be made that are left empty (``disp/``, ...),
    and ``out_dir`` itself when ``created`` (the run made it) and it is left empty. A file that was
    there before :meth:`wrote` named it is not the run's and stays; nothing else is touched. A run
    that finished a frame (:meth:`frame_finished`) keeps its record and the frames it finished, for
    ``--resume``, and so does a run with ``keep`` (a ``--resume`` itself, which still takes back the
    files of the frame it did not finish). Nothing at all is removed when ``out_dir`` is no longer
    the folder it was on entry (removed, or replaced by another run's: its files are not this
    run's). Used as a context manager around the run, inside its :class:`FolderLock`; exceptions pass on.
    The run's :data:`RESUME_POINT` is never among the files taken back: it is saved only after a frame
    is finished and recorded, and names that frame, whose files stay (those of the frame being written
    when the run stops are not in it).
    """

    def __init__(self, out_dir: Path, created: bool, keep: bool = False) -> None:
        self.out_dir, self.created, self.keep = out_dir, created, keep
        self.files: list[Path] = []  # the run's own files, kept once a frame is finished
        self.frame: list[Path] = []  # the files of the frame being written, kept once it is finished
        self.folders: list[Path] = []
        self.finished = False
        self.identity = _identity(out_dir)

    def wrote(self, *paths: Path) -> None:
        """The run is about to write ``paths`` (its record, or a frame's files): those already there
        are not its own and stay; the folders that do not exist yet are its own once it writes into them."""
        for path in paths:
            if not path.exists():
                self.frame.append(path)
                if not path.parent.exists() and path.parent not in self.folders:
                    self.folders.append(path.parent)

    def frame_finished(self) -> None:
        """A frame is written and recorded: from now on the run keeps its files, and its record."""
        if not self.finished:  # the first frame's files: taken back only if none finishes; later ones never
            self.files += self.frame
        self.frame = []
        self.finished = True

    def __enter__(self) -> "FirstFrameCleanup":
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *exc: object) -> None:
        if exc_type is None or self.identity is None or _identity(self.out_dir) != self.identity:
            return
        whole = not (self.keep or self.finished)  # the run's record and folders go too
        for path in [*self.frame, *(self.files if whole else [])]:
            try:
                path.unlink(missing_ok=True)
            except OSError:
                pass  # the run's own fault matters more
        for folder in [*self.folders, *([self.out_dir] if self.created else [])] if whole else ():
            try:
                folder.rmdir()  # only when empty
            except OSError:
                pass


def _identity(path: Path) -> tuple[int, int] | None:
    """``(st_dev, st_ino)`` of ``path`` (a folder, a file); None when it cannot be read."""
    try:
        found = os.stat(path)
    except OSError:
        return None
    return found.st_dev, found.st_ino


def read_run_json(path: Path) -> dict[str, Any]:
    """The ``run.json`` at ``path`` of the run ``--resume`` continues.

    Raises:
        InputError: missing, unreadable, or not a run's record (:func:`run_record`, or edited by hand).
    """
    if not os.path.lexists(path):
        raise InputError(f"--resume: {path} not found (nothing to resume)")
    doc, why = run_record(path)
    if doc is None:
        raise InputError(f"--resume: {why}; nothing to resume")
    records = doc.get("per_frame", [])
    if (
        not isinstance(doc.get("settings"), dict)
        or not isinstance(doc.get("timing", {}), dict)
        or not isinstance(records, list)
        or not all(isinstance(r, dict) and isinstance(r.get("index"), int) for r in records)
    ):
        raise InputError(f"--resume: {path} is not a tcstereo run.json (or was edited by hand)")
    return doc


#: settings added after runs were first recorded, with the value every run recorded before had
#: (a missing entry reads as None otherwise), so that ``--resume`` takes those runs; the two
#: estimator checks added later change only frames repeated or flat, which earlier runs rarely met
_ADDED_SETTINGS = {"outputs.ply_frame": "camera", "outputs.rgb": False, "outputs.ply_step": None,
                   "calibration_input.lens_model": "pinhole",
                   "poses.estimator.static_max_diff": 0.5, "poses.estimator.direct.max_static_residual": 10.0,
                   "poses.estimator.direct.min_correlation": 0.3,
                   "inputs.bit_depth": None}


def differences(old: Any, new: Any, prefix: str = "") -> list[str]:
    """Dotted names of the differing entries of two JSON values (settings), in the order ``new``'s are
    built (then those only ``old`` has), each at its deepest (``outputs.depth``, not ``outputs``); an
    entry of :data:`_ADDED_SETTINGS` that ``old`` lacks counts as its value there."""
    if isinstance(old, dict) and isinstance(new, dict):
        found: list[str] = []
        for key in [*new, *(k for k in old if k not in new)]:
            before = old[key] if key in old else _ADDED_SETTINGS.get(f"{prefix}{key}")
            found += differences(before, new.get(key), f"{prefix}{key}.")
        return found
    return [] if old == new else [prefix.rstrip(".") or "settings"]


def setting_at(settings: Any, dotted: str, missing: Any = None) -> Any:
    """The entry ``dotted`` (``"outputs.formats"``) of ``settings`` as :func:`differences` reads it: one
    of :data:`_ADDED_SETTINGS` that they lack as its value there, another absent one as ``missing``."""
    value = settings
    for part in dotted.split("."):
        if not (isinstance(value, dict) and part in value):
            return _ADDED_SETTINGS.get(dotted, missing)
        value = value[part]
    return value


def utc_now() -> str:
    """The time now, UTC, to the second, as run.json records it."""
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def _write_run_json(path: Path, doc: dict[str, Any]) -> None:
    doc["timing"]["updated"] = utc_now()
    with atomic_write(path, "w") as f:
        json.dump(doc, f, indent=2, allow_nan=False)
        f.write("\n")


class ReportNotRendered(OutputError):
    """``report.md`` cannot be rendered from the run's record (:func:`~tcstereo_cli.run_report.render_run_report`
    raised on it); nothing was written."""


def _write_run_json_and_report(path: Path, doc: dict[str, Any]) -> Path:
    """Write the record ``path`` (run.json) and the report beside it (report.md) as one set
    (:func:`~tcstereo_cli.io.atomic.atomic_files`: both or neither, each keeping the permissions of
    the file it replaces), so that a fault (a full disk) never leaves a report that says the run is
    complete beside a record that does not, or the other way round; returns the report's path.

    Raises:
        ReportNotRendered: the report cannot be rendered from ``doc``; nothing is written.
        OutputError: either cannot be written; both are then as they were.
    """
    doc["timing"]["updated"] = utc_now()
    report = path.parent / REPORT_MD
    record = json.dumps(doc, indent=2, allow_nan=False) + "\n"
    try:
        text = render_run_report(doc)
    except Exception as err:  # noqa: BLE001 - whatever the renderer met in the record: said in one line
        raise ReportNotRendered(" ".join(f"cannot render {report}: {type(err).__name__}: {err}".split())) from err
    # the report renamed first: a kill between the two renames leaves a record that does not yet say
    # the run is complete, which --resume completes (never a complete record beside an old report)
    atomic_files({report: text.encode("utf-8"), path: record.encode("utf-8")})
    return report


def record_run_video(run_dir: Path, video: dict[str, Any]) -> None:
    """Record ``video`` (run.json's ``video`` entry: ``{"path", "frames", "range", "colormap", ...}``)
    as the preview video of the run in ``run_dir``, and rewrite its report when it has one.

    ``tcstereo export-video`` writing the run's own ``disparity.mp4`` makes that video the run's:
    unrecorded, ``--overwrite`` left it beside another run's frames and a ``--resume`` that wrote
    frames left it showing the frames done before. The caller holds the folder's
    :class:`FolderLock`, so no run writes the record meanwhile.

    Raises:
        OutputError: ``run_dir/run.json`` is no longer a run's record.
    """
    path = run_dir / RUN_JSON
    doc, why = run_record(path)
    if doc is None or not isinstance(doc.get("timing"), dict):
        raise OutputError(f"{run_dir / VIDEO_FILE} was written, but {why or 'its run.json has no timing'}: the video "
                          "is not recorded as the run's")
    doc["video"] = video
    if (run_dir / REPORT_MD).is_file():  # both or neither: a full disk never leaves the report behind the record
        _write_run_json_and_report(path, doc)
    else:
        _write_run_json(path, doc)


class RunJsonUpdates:
    """Rewrites run.json after a frame when it is due, not after every frame.

    The file holds a record per finished frame, so rewriting it after each one costs time
    quadratic in the length of the run (at 10 000 frames a rewrite took 0.4 s here). A
    rewrite is due ``min_interval_s`` after the last one, and never sooner than
    ``1 / max_share`` times as long as the last one took, which keeps the share of the run
    spent on it under ``max_share``. The frames finished since the last rewrite are
    recorded by the next one, or by the final one (also on an error or Ctrl-C); a run
    killed outright loses their records, and ``--resume`` does them again.
    """

    def __init__(self, path: Path, min_interval_s: float = 2.0, max_share: float = 0.1,
                 before: tuple[float, int] | None = (0.0, 0)) -> None:
        self.path, self.min_interval_s, self.max_share = path, min_interval_s, max_share
        self.last = -math.inf
        self.cost = 0.0
        self.written: tuple[int, int] | None = None  # (st_dev, st_ino) of the file as last written
        self.before = before
        self.began = time.monotonic()
        self.ended: float | None = None  # when the record first said the run finished

    def _stamp(self, doc: dict[str, Any]) -> None:
        """Put the seconds the run has run so far, summed over its starts, into ``doc["timing"]``
        (``running_s``) with its starts (``starts``): :attr:`before` is ``(seconds, starts)`` of the
        starts before this one, ``(0.0, 0)`` for a new run (:func:`time_before`), so that a resumed run's
        report leaves out the time it stood stopped; None (a record made before ``running_s`` was)
        records neither. The time stops when the record first says the run finished, so that the report
        rendered then and the last rewrite give one time."""
        if self.before is None:
            return
        if doc["timing"].get("finished") is None:
            self.ended = None
        elif self.ended is None:
            self.ended = time.monotonic()
        seconds, starts = self.before
        now = self.ended if self.ended is not None else time.monotonic()
        doc["timing"]["running_s"] = round(seconds + now - self.began, 3)
        doc["timing"]["starts"] = starts + 1

    def record(self, doc: dict[str, Any], per_frame: dict[int, dict[str, Any]]) -> None:
        """Put ``per_frame`` into ``doc`` (``frames_done`` and ``per_frame``, in frame order), and the
        time run so far (:meth:`_stamp`)."""
        doc["frames_done"] = sorted(per_frame)
        doc["per_frame"] = [per_frame[k] for k in doc["frames_done"]]
        self._stamp(doc)

    def write(self, doc: dict[str, Any], per_frame: dict[int, dict[str, Any]], report: bool = False) -> Path | None:
        """Put ``per_frame`` into ``doc`` and rewrite the file now; with ``report``, the report beside
        it (report.md) too, both as one set (:func:`_write_run_json_and_report`: a fault leaves both as
        they were), returning the report's path (else None).

        Raises:
            OutputError: the file as last written is gone or replaced: the folder was emptied (``rm -rf
                OUT`` that could not remove the folders the run kept filling), which
                :func:`~tcstereo_cli.io.atomic.folder_emptied` says, and no later write goes there;
                the file cannot be written.
        """
        self._check_still_there()
        return self._rewrite(doc, per_frame, report)

    def _check_still_there(self) -> None:
        """Raise (:func:`~tcstereo_cli.io.atomic.folder_emptied`) when the file as last written is gone
        or replaced (one ``stat``)."""
        if self.written is not None and _identity(self.path) != self.written:
            folder_emptied(self.path, f"its {self.path.name} is gone")

    def _rewrite(self, doc: dict[str, Any], per_frame: dict[int, dict[str, Any]],
                 report: bool = False) -> Path | None:
        """Put ``per_frame`` into ``doc`` and rewrite the file (with ``report``, and the report, as
        :meth:`write`), timing it for :meth:`frame_done`."""
        self.record(doc, per_frame)
        start = time.perf_counter()
        written = None
        try:
            if report:
                written = _write_run_json_and_report(self.path, doc)
            else:
                _write_run_json(self.path, doc)
        except BaseException:
            if self._holds(doc):  # a Ctrl-C that atomic_files held until its renames were done: written
                self.written = _identity(self.path)
            raise
        self.last = time.perf_counter()
        self.cost = self.last - start
        self.written = _identity(self.path)  # a new file (written atomically): its own inode
        return written

    def _holds(self, doc: dict[str, Any]) -> bool:
        """Whether the file holds ``doc`` as a rewrite writes it (a rewrite interrupted after its
        rename, so that the next one does not take the new file for a stranger's)."""
        try:
            return self.path.read_bytes() == (json.dumps(doc, indent=2, allow_nan=False) + "\n").encode("utf-8")
        except (OSError, ValueError):
            return False

    def frame_done(self, doc: dict[str, Any], per_frame: dict[int, dict[str, Any]]) -> bool:
        """Rewrite the file if a rewrite is due; returns whether it did (the frames of ``per_frame``
        are then on record, which a resume point saved next may name). Whether the file as last written
        is still there is checked after every frame (one ``stat``), due or not: the folder emptied, no
        frame is written into it after the one that found it out.

        Raises:
            OutputError: as :meth:`write`.
        """
        self._check_still_there()
        if time.perf_counter() - self.last >= max(self.min_interval_s, self.cost / self.max_share):
            self._rewrite(doc, per_frame)
            return True
        return False


def time_before(previous: dict[str, Any] | None) -> tuple[float, int] | None:
    """``(seconds, starts)`` the run a ``--resume`` continues ran (its run.json ``timing``: ``running_s``,
    ``starts``; :meth:`RunJsonUpdates._stamp`), ``(0.0, 0)`` for a new run (``previous`` None); None for a
    record that does not say (a run recorded before ``running_s`` was, or one edited by hand)."""
    if previous is None:
        return 0.0, 0
    timing = previous.get("timing")
    seconds = timing.get("running_s") if isinstance(timing, dict) else None
    starts = timing.get("starts", 1) if isinstance(timing, dict) else None
    if isinstance(seconds, bool) or not isinstance(seconds, (int, float)) or not math.isfinite(seconds) or seconds < 0:
        return None
    if isinstance(starts, bool) or not isinstance(starts, int) or starts < 1:
        return None
    return float(seconds), starts


def frame_files(out_dir: Path, index: int, formats: Sequence[str], depth: bool = False, ply: bool = False,
                rgb: bool = False) -> list[Path]:
    """The files a run writes for frame ``index`` (:data:`RUN_SUBFOLDERS`): its disparity in each of
    ``formats``, and with ``depth`` its ``.npy`` and ``.png`` depth, with ``ply`` its cloud, with
    ``rgb`` its left frame; the one list of them, for writing, --overwrite and the first-frame cleanup."""
    files = [frame_stem(out_dir, "disp", index).with_suffix("." + fmt) for fmt in formats]
    files += [frame_stem(out_dir, "depth", index).with_suffix(ext) for ext in (".npy", ".png")] if depth else []
    files += [frame_stem(out_dir, "ply", index).with_suffix(".ply")] if ply else []
    files += [frame_stem(out_dir, "rgb", index).with_suffix(".png")] if rgb else []
    return files


def frame_stem(out_dir: Path, sub: str, index: int) -> Path:
    """``out_dir/sub/NNNNNN``, the name of a frame's file without its suffix."""
    return out_dir / sub / f"{index:06d}"


def disp_file(out_dir: Path, index: int, formats: Sequence[str]) -> Path:
    """The most precise disparity file written for a frame (npy > pfm > png)."""
    for fmt in ("npy", "pfm", "png"):
        if fmt in formats:
            return frame_stem(out_dir, "disp", index).with_suffix("." + fmt)
    raise ValueError(f"no disparity format in {formats}")


def frame_is_whole(out_dir: Path, index: int, formats: Sequence[str], size_hw: tuple[int, int], depth: bool = False,
                   ply: bool = False, rgb: bool = False) -> bool:
    """Whether a frame that ``run.json`` records as finished has every file its settings call for
    (:func:`frame_files`), each whole (a file damaged or removed since, outside the run, makes the
    frame redone, so that ``--resume`` gives the files an uninterrupted run gives): its disparity in
    each of ``formats`` and, with ``depth``, its depth ``.npy`` of the run's ``size_hw`` ``(H, W)``
    and as long as its header says, its depth ``.png`` and, with ``rgb``, its left frame as PNGs of
    that size (the frame a 3-channel one) that end as a whole PNG does, and with ``ply`` a cloud
    whose file holds as many bytes as its header announces: the depth, left-frame and cloud files
    are checked by their headers and lengths, not decoded, so that a resume's start stays cheap."""
    size = tuple(size_hw)
    for fmt in formats:
        try:
            if read_disparity(frame_stem(out_dir, "disp", index).with_suffix("." + fmt)).shape != size:
                return False
        except (InputError, OSError, ValueError):
            return False
    if depth:
        stem = frame_stem(out_dir, "depth", index)
        if _npy_shape(stem.with_suffix(".npy")) != size or _png_shape(stem.with_suffix(".png")) != size:
            return False
    if rgb and _png_shape(frame_stem(out_dir, "rgb", index).with_suffix(".png")) != (*size, 3):
        return False
    return not ply or _ply_is_whole(frame_stem(out_dir, "ply", index).with_suffix(".ply"))


def _npy_shape(path: Path) -> tuple[int, ...] | None:
    """The shape of the array in the ``.npy`` file ``path``, from its header, mapped rather than read
    (a file shorter than its header says does not map); None when it cannot be read."""
    try:
        return tuple(np.load(path, mmap_mode="r", allow_pickle=False).shape)
    except (OSError, ValueError, EOFError):
        return None


#: a PNG file's first 8 bytes, and its last 12: the empty IEND chunk and that chunk's CRC
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_END = b"\x00\x00\x00\x00IEND\xaeB`\x82"
#: the channels of each PNG colour type (IHDR): grey, RGB, palette, grey and alpha, RGBA
_PNG_CHANNELS = {0: 1, 2: 3, 3: 3, 4: 2, 6: 4}


def _png_shape(path: Path) -> tuple[int, ...] | None:
    """The shape of the image the PNG file ``path`` holds (``(H, W)``, ``(H, W, 3)``), from its header,
    when the file ends with the chunk every whole PNG ends with (its header and end alone are read:
    decoding each frame's files made a resume's start grow with the run); None when it is missing,
    empty, cut short or no PNG."""
    try:
        with open(path, "rb") as f:
            head = f.read(26)
            f.seek(max(0, os.fstat(f.fileno()).st_size - len(_PNG_END)))
            tail = f.read()
    except OSError:
        return None
    if len(head) < 26 or not head.startswith(_PNG_SIGNATURE) or head[12:16] != b"IHDR" or tail != _PNG_END:
        return None
    w, h = int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    channels = _PNG_CHANNELS.get(head[25])
    if channels is None:
        return None
    return (h, w) if channels == 1 else (h, w, channels)


#: the bytes of each PLY property type :func:`~tcstereo_cli.io.disparity.write_ply` writes, or may
_PLY_BYTES = {"float": 4, "float32": 4, "double": 8, "float64": 8, "uchar": 1, "uint8": 1}


def _ply_is_whole(path: Path) -> bool:
    """Whether the PLY file ``path`` holds, after its header, the bytes of the vertices the header
    announces (its header alone is read)."""
    try:
        with open(path, "rb") as f:
            head = f.read(4096)
            size = os.fstat(f.fileno()).st_size
    except OSError:
        return False
    end = head.find(b"end_header\n")
    if not head.startswith(b"ply\n") or end < 0:
        return False
    count, stride = None, 0
    for line in head[:end].decode("ascii", errors="replace").splitlines():
        words = line.split()
        if words[:2] == ["element", "vertex"] and len(words) == 3 and words[2].isdigit():
            count = int(words[2])
        elif words[:1] == ["property"] and len(words) == 3 and words[1] in _PLY_BYTES:
            stride += _PLY_BYTES[words[1]]
        elif words[:1] in (["element"], ["property"]):
            return False  # not as a run writes it
    return count is not None and size >= end + len(b"end_header\n") + count * stride
