"""What ``tcstereo run --resume`` compares between a run's record and the settings it is resumed
with: the inputs' fingerprints (:func:`input_fingerprint`: an input replaced since is refused), the
settings as the record spells them where they resolve alike (:func:`as_recorded`: ``--iters 5``,
``--max-disp 128``, ``--net-scale 2`` where ``auto`` gave that network input, ``--format npy,png``
for ``png,npy``), and the one-line refusal naming every option that differs as typed
(:func:`option_differences`), or the input that changed (:func:`changed_input_message`: a view's
files, the pose file, the calibration file), wherever its difference lies among those found; but the
file of the frame a run stopped on, unread (:func:`unread_frame`), may be repaired or replaced since
(:func:`repaired_frame`).
:func:`~tcstereo_cli.pipeline.run_sequence` uses them; the settings' layout is run.json's
(:mod:`~tcstereo_cli.run_folder`).
"""

from __future__ import annotations

import copy
import hashlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from tcstereo_cli.io.frames import FrameSource
from tcstereo_cli.methods.registry import default_max_disp
from tcstereo_cli.run_folder import setting_at

__all__ = ["FRESH", "as_recorded", "changed_input_message", "comparable_settings", "content_message",
           "input_fingerprint", "max_disp_of", "option_differences", "repaired_frame", "unread_frame"]


#: what a ``--resume`` refused for a changed input or other settings suggests instead
FRESH = "use --overwrite for a fresh run, or another -o"
#: settings recorded since a run first was, which say what an input holds (``--resume`` refuses a
#: changed file) or what the method is (``method.temporal``: whether its frames use the frame
#: before): ``--resume`` compares each with a run that recorded it, and takes a run recorded without it
_CONTENT_SETTINGS = ("poses.sha256", "inputs.left.fingerprint", "inputs.right.fingerprint", "method.temporal")


def _image_files(view: FrameSource) -> list[Path] | None:
    """The image files the frames of ``view`` are read from, one a frame, under what it is made of
    (rectified, paired, a half of combined frames); None for a video or a bag, whose every frame is
    read from its one file (a ROS 2 bag folder's files)."""
    while isinstance(getattr(view, "inner", None), FrameSource):
        view = view.inner  # type: ignore[attr-defined]
    files = getattr(view, "files", None)
    return None if files is None else list(files)


def _input_files(view: FrameSource) -> list[Path]:
    """The files the frames of ``view`` are read from: an image sequence's frame files
    (:func:`_image_files`), else its video or bag file (a ROS 2 bag folder's files)."""
    files = _image_files(view)
    if files is not None:
        return files
    path = Path(view.path)
    return sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]


def _stat(path: Path) -> tuple[int, int]:
    """``(size, mtime_ns)`` of ``path``, ``(-1, -1)`` when it cannot be read (a broken link: reading
    the frame names it)."""
    try:
        st = path.stat()
    except OSError:
        return -1, -1
    return st.st_size, st.st_mtime_ns


def input_fingerprint(view: FrameSource, stand_in: dict[str, Any] | None = None) -> dict[str, Any]:
    """``settings.inputs.<view>.fingerprint``: what the files of ``view`` (:func:`_input_files`) are
    now, cheaply (no byte is read), so that ``--resume`` refuses an input replaced since its run
    started. One file (a video, a bag): ``{"size", "mtime_ns"}``; several (an image sequence):
    ``{"files", "sha256", "newest_ns"}``, the sha256 of every file's ``(name, size, mtime_ns)`` and
    the latest of their modification times (a file modified later is one that changed). ``stand_in``
    (``{"file", "size", "mtime_ns"}``, a view's entry of :func:`unread_frame`): the size and
    modification time taken for the file of that name in place of its own (:func:`repaired_frame`)."""
    files = _input_files(view)
    stats = [_stat(f) for f in files]
    if stand_in is not None:
        stats = [(stand_in["size"], stand_in["mtime_ns"]) if f.name == stand_in["file"] else stat
                 for f, stat in zip(files, stats)]
    if len(files) == 1:
        return {"size": stats[0][0], "mtime_ns": stats[0][1]}
    digest = hashlib.sha256()
    for f, (size, mtime) in zip(files, stats):
        digest.update(f"{f.name}\0{size}\0{mtime}\n".encode("utf-8", "surrogateescape"))
    return {"files": len(files), "sha256": digest.hexdigest(), "newest_ns": max(m for _, m in stats)}


def _changed_input(view: FrameSource, recorded: Any, unread_file: str | None = None) -> str:
    """What changed in the files of ``view`` since its ``recorded`` fingerprint (:func:`input_fingerprint`):
    the first frame file modified since, when one was; the file named ``unread_file`` (of the frame the run
    stopped on unread, which may be repaired since: :func:`repaired_frame`) only where no other was."""
    newest = recorded.get("newest_ns") if isinstance(recorded, dict) else None
    if isinstance(newest, int):
        later = sorted((f for f in _input_files(view) if _stat(f)[1] > newest), key=lambda f: f.name == unread_file)
        if later:
            return f"{later[0].name} was modified since"
        return "its frame files' names, sizes or modification times differ"
    return "its size or modification time differs"


def _within(dotted: str, setting: str) -> bool:
    """Whether the setting ``dotted`` (a difference, :func:`~tcstereo_cli.run_folder.differences`) is
    ``setting`` or an entry within it."""
    return dotted == setting or dotted.startswith(setting + ".")


def unread_frame(views: tuple[FrameSource, ...], frame: int, fault: str) -> dict[str, Any] | None:
    """run.json's ``unread_frame`` of a run that stopped reading input ``frame``, one no finished frame is,
    on ``fault`` (the message of the :class:`~tcstereo_cli.errors.InputError`: ``left/000003.png: cannot
    decode image (frame 3): ...``): for each view of image files (:func:`_image_files`) the file that
    ``fault`` names, else its file of ``frame``, with its size and modification time now: ``{"frame": 3,
    "left": {"file": "000003.png", "size": 3000, "mtime_ns": ...}, "right": {...}}``. The method saw
    neither view of the frame, so a ``--resume`` takes those files repaired or replaced
    (:func:`repaired_frame`). None where ``fault`` names no file of an image view (a video's or a bag's
    fault: every frame is read from its one file), or where a file of the frame is gone (removed while
    the run went: the fingerprint on record holds the stat it had then, which is not known)."""
    record: dict[str, Any] = {"frame": frame}
    named = False  # whether the fault is of a file of a view
    for view, name in zip(views, ("left", "right")):
        files = _image_files(view)
        if files is None or len(files) < 2:  # one file: its fingerprint is of the file every frame is read from
            continue
        faulty = next((f for f in files if fault.startswith(f"{f}: ")), None)
        file = faulty or next((f for f in files if f.name == view.name(frame)), None)
        named = named or faulty is not None
        if file is not None:
            size, mtime = _stat(file)
            if size < 0:  # gone since the run started (removed): its stat then is not known, nor a stand-in
                return None
            record[name] = {"file": file.name, "size": size, "mtime_ns": mtime}
    return record if named else None


def _unread_entry(unread: Any, name: str) -> dict[str, Any] | None:
    """View ``name``'s entry (``left``, ``right``) of a run.json's ``unread_frame`` (:func:`unread_frame`),
    ``{"file", "size", "mtime_ns"}``; None where it has none (or one edited by hand)."""
    entry = unread.get(name) if isinstance(unread, dict) else None
    if isinstance(entry, dict) and isinstance(entry.get("file"), str) \
            and all(type(entry.get(k)) is int for k in ("size", "mtime_ns")):
        return entry
    return None


def repaired_frame(diffs: Sequence[str], previous: dict[str, Any], views: tuple[FrameSource, ...],
                   run_json: Path) -> tuple[list[str], str | None]:
    """``diffs`` (:func:`~tcstereo_cli.run_folder.differences` of a ``--resume``) less those of a view's
    fingerprint (:func:`input_fingerprint`) that the file of the frame its run stopped on, unread, explains:
    with that file's size and modification time then (``previous``, the run's ``run_json``, records them as
    ``unread_frame``: :func:`unread_frame`) in place of its own, the fingerprint now is the one on record,
    so only that file changed. No finished frame used it (a frame the record lists as done is no such
    frame), so the run goes on with the file repaired or replaced. Also the note that says so, None where
    no file was taken: any other change is still refused."""
    unread = previous.get("unread_frame")
    done = {rec["index"] for rec in previous.get("per_frame", [])}  # read_run_json checked them
    if not isinstance(unread, dict) or type(unread.get("frame")) is not int or unread["frame"] in done:  # edited by hand
        return list(diffs), None
    kept, taken = list(diffs), []
    for view, name in zip(views, ("left", "right")):
        entry, files, setting = _unread_entry(unread, name), _image_files(view), f"inputs.{name}.fingerprint"
        if entry is None or files is None or not any(_within(d, setting) for d in kept):
            continue
        if input_fingerprint(view, entry) == setting_at(previous["settings"], setting):
            kept = [d for d in kept if not _within(d, setting)]
            taken += [str(f) for f in files if f.name == entry["file"]]
    if not taken:
        return kept, None
    taken = list(dict.fromkeys(taken))  # both views' halves of one file of combined frames: named once
    them, are = ("it", "it is") if len(taken) == 1 else ("them", "they are")
    return kept, (f"--resume: {' and '.join(taken)} changed since {run_json} was made; the run stopped on frame "
                  f"{unread['frame']}, which it could not read, so no finished frame used {them}: frame "
                  f"{unread['frame']} is read from {them} as {are} now")


#: what the entries of a calibration (``settings.calibration_input``) are called, with their unit, in a
#: refusal (:func:`_calibration_changes`); another entry (a rig's ``K1``, ``T``) by its own name
_CALIBRATION_ENTRIES = {"fx": ("fx", " px"), "fy": ("fy", " px"), "cx": ("cx", " px"), "cy": ("cy", " px"),
                        "baseline_m": ("baseline", " m")}


def _calibration_changes(diffs: Sequence[str], settings: dict[str, Any], previous: dict[str, Any]) -> str:
    """What differs between the calibration a run read from its file (``previous``) and the one it gives
    now (``settings``), by the entries ``diffs`` names: ``baseline 0.2 then 0.5 m``; the entries whose
    values are not short (a rig's matrices) by name (``K1, T differ``), the first few of many."""
    pairs: list[str] = []
    names: list[str] = []
    for dotted in diffs:
        if not dotted.startswith("calibration_input."):
            continue
        key = dotted.removeprefix("calibration_input.")
        name, unit = _CALIBRATION_ENTRIES.get(key, (key, ""))
        was, now = _shown(previous, dotted), _shown(settings, dotted)
        if _short(was) and _short(now) and was is not None and now is not None:
            pairs.append(f"{name} {_value_text(was)} then {_value_text(now)}{unit}")
        else:
            names.append(name)
    if len(names) > 4:
        names = [*names[:4], "..."]
    if names:
        pairs.append(f"{', '.join(names)} {'differs' if len(names) == 1 else 'differ'}")
    return "; ".join(pairs) or "the calibration it gives differs"


def content_message(diff: str, settings: dict[str, Any], previous: dict[str, Any], views: tuple[FrameSource, ...],
                     run_json: Path, diffs: Sequence[str] = (), unread: Any = None) -> str | None:
    """The ``--resume`` refusal for ``diff`` (one of :func:`~tcstereo_cli.run_folder.differences`, which are
    ``diffs``) in one of :data:`_CONTENT_SETTINGS`, or in the calibration read from a file
    (``calibration_input``): an input whose files changed since ``run_json`` was made (naming the file of
    the frame the run stopped on unread, ``unread``: its ``unread_frame``, only where no other changed);
    None for another (a calibration given as ``--fx ... --baseline`` flags is an option)."""
    if diff == "calibration_input" or diff.startswith("calibration_input."):
        source = settings.get("calibration_source")
        if not isinstance(source, str) or source == "flags" or source != previous.get("calibration_source"):
            return None
        return (f"--resume: the calibration file {source} changed since {run_json} was made "
                f"({_calibration_changes(diffs or [diff], settings, previous)}); {FRESH}")
    if diff == "poses.sha256":
        return (f"--resume: the pose file {settings['poses']['path']} changed since {run_json} was made (its "
                f"contents' sha256 differs); {FRESH}")
    for view, name in zip(views, ("left", "right")):
        if _within(diff, f"inputs.{name}.fingerprint"):
            entry = _unread_entry(unread, name)
            what = _changed_input(view, previous["inputs"][name]["fingerprint"],
                                  None if entry is None else entry["file"])
            return (f"--resume: the input {settings['inputs'][name]['path']} changed since {run_json} was made "
                    f"({what}); {FRESH}")
    return None


#: the settings that say which file each content setting (:data:`_CONTENT_SETTINGS`, and the
#: calibration read from a file) is of: where one differs, the content is another file's (or, for the
#: calibration, may be another camera pair of the file, which LEFT's folder or the bag's topics pick),
#: not a file that changed
_CONTENT_PATHS = {"poses.sha256": ("poses.path",), "inputs.left.fingerprint": ("inputs.left.path",),
                  "inputs.right.fingerprint": ("inputs.right.path",),
                  "calibration_input": ("calibration_source", "inputs.left.path", "inputs.both_views_from",
                                        "inputs.bag")}


def changed_input_message(diffs: Sequence[str], settings: dict[str, Any], previous: dict[str, Any],
                          views: tuple[FrameSource, ...], run_json: Path, unread: Any = None) -> str | None:
    """The ``--resume`` refusal of an input (a view's files, the pose file) that changed since ``run_json``
    was made, wherever its difference lies among ``diffs`` (:func:`~tcstereo_cli.run_folder.differences` of
    ``previous`` and ``settings``, which may list what follows from it first: a frame folder with a
    frame added differs in ``inputs.left.frames``, ``inputs.right.frames`` and ``frames.end`` before its
    fingerprint): :func:`content_message` of the first such difference. None when no input changed: an input
    given by another path (its ``path`` differs too; a calibration file: ``calibration_source``, or LEFT or
    the topics that pick its camera pair) is another option (:func:`option_differences` names it), not a
    file that changed; so is a calibration given as flags. ``unread``: the run's ``unread_frame``
    (:func:`content_message`)."""
    for diff in diffs:
        owner = next((key for key in _CONTENT_PATHS if _within(diff, key)), None)
        if owner is None or any(_within(d, path) for path in _CONTENT_PATHS[owner] for d in diffs):
            continue
        message = content_message(diff, settings, previous, views, run_json, diffs, unread)
        if message is not None:
            return message
    return None


_UNSAID = object()  # an entry the settings (a method's description) do not record


def max_disp_of(method: str, max_disp: float | None) -> float | None:
    """The largest disparity, pixels of the input frames, that a run of ``method`` searches given
    ``max_disp`` (``--max-disp``, None when not given): ``max_disp``, else the default the method's
    registration declares (:func:`~tcstereo_cli.methods.registry.default_max_disp`, SGBM's 128); None for
    a method that declares none (it takes no ``max_disp``, or does not say) or is no longer registered."""
    return max_disp if max_disp is not None else default_max_disp(method)


def _described(method: Any, key: str) -> Any:
    """What the description of a run's method (``settings.method``, its ``description``: what each
    option resolved to) records for its option ``key``, under the option's name (the preset: under
    its weights'), or :data:`_UNSAID`."""
    described = method.get("description") if isinstance(method, dict) else None
    described = described if isinstance(described, dict) else {}
    if key == "preset" and isinstance(described.get("weights"), dict):
        described = described["weights"]
    return described.get(key, _UNSAID)


def _resolved(method: Any, key: str) -> Any:
    """What the option ``key`` of a run's method (``settings.method``) resolved to: for ``net_scale``,
    the network input it makes of the run's frames (``network_size``: ``auto`` and the factor it chose
    give one network input, and one disparity); for the others what the description records
    (:func:`_described`); :data:`_UNSAID` where the record does not say."""
    if key == "net_scale":
        size = method.get("network_size") if isinstance(method, dict) else None
        return _UNSAID if size is None else size
    return _described(method, key)


def as_recorded(old: dict[str, Any], new: dict[str, Any]) -> dict[str, Any]:
    """The settings of a ``--resume`` (``new``) as the run it continues records them (``old``): each
    entry that ``new`` spells otherwise but that resolves alike is taken as ``old`` spells it, so that
    the record keeps the options as its first run gave them (and a complete run resumed so is left as
    it is). Alike: ``max_disp`` left out and given at the method's default (:func:`max_disp_of`); a
    method option left out, given at its default (``--iters 5``) or at what ``auto`` chose (``--device
    cpu``), where what it resolved to (:func:`_resolved`) is recorded and the same in both, the
    description's entry of it (``net_scale``, which it records as given) then taken as ``old``'s too;
    the disparity formats in another order (``npy,png`` is the ``png,npy`` recorded). ``outputs.video``
    becomes whether a video was asked for by this call or by the run it continues."""
    settings = copy.deepcopy(new)
    was, now = old.get("method"), settings.get("method")
    if isinstance(was, dict) and isinstance(now, dict) and was.get("name") == now.get("name"):
        name = str(now.get("name"))
        if "max_disp" in old and max_disp_of(name, old["max_disp"]) == max_disp_of(name, settings.get("max_disp")):
            settings["max_disp"] = old["max_disp"]
        before, options = was.get("options") or {}, now.get("options")
        described_then, described_now = was.get("description"), now.get("description")
        for key in [*options, *(k for k in before if k not in options)] if isinstance(options, dict) else []:
            if before.get(key) == options.get(key) or _resolved(was, key) is _UNSAID \
                    or _resolved(was, key) != _resolved(now, key):
                continue
            if key in before:
                options[key] = copy.deepcopy(before[key])
            else:
                del options[key]
            if isinstance(described_then, dict) and isinstance(described_now, dict) and key in described_then \
                    and key in described_now:
                described_now[key] = copy.deepcopy(described_then[key])
    was, now = old.get("outputs"), settings.get("outputs")
    if isinstance(was, dict) and isinstance(now, dict):
        if _same_formats(was.get("formats"), now.get("formats")):  # a set: png,npy is npy,png
            now["formats"] = copy.deepcopy(was["formats"])
        if "video" in now:  # asked for now or by the run continued, which --overwrite then knows may be there
            now["video"] = now["video"] is True or was.get("video") is True
    return settings


def comparable_settings(old: dict[str, Any], new: dict[str, Any]) -> dict[str, Any]:
    """The settings of a ``--resume`` as :func:`as_recorded` gives them (``new``), as ``--resume``
    compares them with the ``old`` ones: without the entries of :data:`_CONTENT_SETTINGS` that ``old``
    (a run recorded before they were) lacks, and with ``outputs.video`` as ``old`` records it (a resume
    may change ``--no-video``)."""
    comparable = copy.deepcopy(new)
    for dotted in _CONTENT_SETTINGS:
        *parents, key = dotted.split(".")
        was, now = old, comparable
        for part in parents:
            was = was.get(part) if isinstance(was, dict) else None
            now = now.get(part) if isinstance(now, dict) else None
        if isinstance(now, dict) and key in now and not (isinstance(was, dict) and key in was):
            del now[key]
    was, now = old.get("outputs"), comparable.get("outputs")
    if isinstance(was, dict) and isinstance(now, dict) and "video" in now:
        if "video" in was:
            now["video"] = was["video"]
        else:
            del now["video"]
    return comparable


def _same_formats(old: Any, new: Any) -> bool:
    """Whether two recorded ``outputs.formats`` lists name the same formats, in any order (each
    format is written once, whatever the order: :class:`RunConfig` drops one given twice)."""
    return isinstance(old, list) and isinstance(new, list) and all(isinstance(f, str) for f in [*old, *new]) \
        and set(old) == set(new)


#: The option (or argument) of ``tcstereo run`` that each setting comes from, as the ``--resume``
#: refusal names it (:func:`option_differences`), by the setting's dotted name or the nearest entry
#: above it; ``method.options.KEY`` is the method's ``--KEY`` (``block_size``: ``--block-size``, as
#: :func:`~tcstereo_cli.methods.registry.create_method` names them). None: a setting made of others
#: (the frame count of ``--start``, ``--end`` and ``--stride``; the processed size and calibration, of
#: ``--scale``; what the method's options resolved to) or an input's content, named (by its dotted name)
#: only where no option differs.
_SETTING_OPTIONS: dict[str, str | None] = {
    "inputs.left.path": "LEFT", "inputs.left.frames": "LEFT's frame count", "inputs.left.size": "LEFT's frame size",
    "inputs.right.path": "RIGHT", "inputs.right.frames": "RIGHT's frame count",
    "inputs.right.size": "RIGHT's frame size", "inputs.stereo_layout": "--stereo-layout", "inputs.bag": "--topics",
    "inputs.both_views_from": "LEFT", "inputs.bit_depth": "--bit-depth",
    "frames.start": "--start", "frames.end": "--end", "frames.stride": "--stride", "scale": "--scale",
    "calibration_input": "--calib", "calibration_source": "--calib", "poses": "--poses", "poses.path": "--poses",
    "poses.format": "--pose-format", "max_disp": "--max-disp", "method.name": "--method",
    "outputs.formats": "--format", "outputs.depth": "--depth", "outputs.ply": "--ply",
    "outputs.ply_frame": "--ply-frame", "outputs.rgb": "--rgb", "outputs.ply_step": "--ply-step",
    "inputs.left.fingerprint": None, "inputs.right.fingerprint": None, "poses.sha256": None, "frames.count": None,
    "size": None, "calibration": None, "rectification": None, "method.options.max_disp": None,
    "method.description": None, "method.temporal": None, "method.network_size": None,
}
#: settings recorded only with another (the clouds' pixel step, None without ``--ply``): named only where
#: that one is the same, as it is what differs
_SETTING_WITH = {"outputs.ply_step": "outputs.ply"}


def _option_of(dotted: str) -> tuple[str | None, bool]:
    """``(option, exact)``: the option the setting ``dotted`` comes from (:data:`_SETTING_OPTIONS`; the
    dotted name itself for one it does not know), and whether the setting is the option's value itself
    (``outputs.depth``), not an entry within what the option gave (``method.description.weights.sha256``)."""
    parts = dotted.split(".")
    for n in range(len(parts), 0, -1):
        key = ".".join(parts[:n])
        if key in _SETTING_OPTIONS:
            return _SETTING_OPTIONS[key], n == len(parts)
    if len(parts) >= 3 and parts[:2] == ["method", "options"]:
        return "--" + parts[2].replace("_", "-"), len(parts) == 3
    return dotted, True


def _shown(settings: dict[str, Any], dotted: str) -> Any:
    """The value of the setting ``dotted`` as the option's user reads it: ``max_disp`` left out as
    the default it resolves to (:func:`max_disp_of`), a method option left out as the method's
    description records it (the default 5 of ``--block-size``), else as recorded (an entry recorded
    since that the settings lack as :func:`~tcstereo_cli.run_folder.setting_at` reads it);
    :data:`_UNSAID` where they do not say."""
    value = setting_at(settings, dotted, _UNSAID)
    method = settings.get("method")
    if dotted == "max_disp" and value is None and isinstance(method, dict):
        return max_disp_of(str(method.get("name")), None)
    if dotted.startswith("method.options.") and value is _UNSAID:
        described = _described(method, dotted.removeprefix("method.options."))
        if isinstance(described, dict) and isinstance(described.get("path"), str):
            return described["path"]  # a file the method took by default (the shipped weights), by its path
        return described
    return value


def _short(value: Any) -> bool:
    """Whether a message gives ``value``: a single value (a path, a number, a name) or a list of them
    (``outputs.formats``), when short."""
    def single(item: Any) -> bool:
        return isinstance(item, (str, int, float, bool)) or item is None

    return (single(value) or isinstance(value, list) and all(single(v) for v in value)) and len(repr(value)) <= 160


def _value_text(value: Any) -> str:
    """A setting's value as typed: ``on``/``off`` for a flag, ``128`` for 128.0 (a number in full where
    six digits would not give it: ``45.70073621574767``, which typed again is the same), ``png,npy`` for
    a list."""
    if isinstance(value, bool):
        return "on" if value else "off"
    if isinstance(value, float):
        return f"{value:g}" if float(f"{value:g}") == value else repr(value)
    if isinstance(value, list):
        return ",".join(_value_text(v) for v in value)
    return "none" if value is None else str(value)


def option_differences(old: dict[str, Any], new: dict[str, Any], diffs: Sequence[str]) -> list[str]:
    """The options that the settings ``diffs`` (dotted names, :func:`~tcstereo_cli.run_folder.differences`)
    of a run's ``old`` and a ``--resume``'s ``new`` settings come from, each once, in the settings' order,
    as typed (:func:`_option_of`), with both values where short (:func:`_short`): ``--depth (off then,
    on now)``, ``--block-size 5 then 7``, ``--poses /data/poses.txt then none``; ``--poses`` and the
    calibration as the whole of what was given (:func:`_given_text`: ``--calib /data/a.json then
    /data/b.json``, ``--baseline 0.2 then 0.5``, ``--fx 50 --fy 50 --cx 31.5 --cy 23.5 --baseline 0.1 then
    --calib /data/calib.json``), a pose file's ``--pose-format`` only beside another one; the settings made
    of others (and what a file given alike holds) are named only where none of them is an option
    (``method.description.opencv 4.9.0 then 5.1.0``)."""
    named: dict[str, str] = {}
    others: list[str] = []
    for dotted in diffs:
        option, exact = _option_of(dotted)
        if dotted in _SETTING_WITH and _SETTING_WITH[dotted] in diffs:
            continue
        if dotted == "poses.format" and _UNSAID in (_shown(old, dotted), _shown(new, dotted)):
            continue  # a pose file's format beside --poses auto (or poses of no file): --poses says it
        if option in _GIVEN_AS_A_WHOLE and option not in named:
            text = _given_text(option, old, new)
            if text is None:  # given alike: what differs is what the file holds, or follows from it
                others.append(dotted)
                continue
            named[option] = text
        elif option is None:
            others.append(dotted)
        elif option not in named:
            named[option] = _difference_text(option, _shown(old, dotted), _shown(new, dotted), exact)
    if not named:
        named = {dotted: _difference_text(dotted, _shown(old, dotted), _shown(new, dotted), True) for dotted in others}
    return list(named.values())


def _difference_text(option: str, was: Any, now: Any, exact: bool) -> str:
    """``option`` with its values ``was`` (the run's) and ``now`` (the resume's) where ``exact`` (they are
    the option's own) and both short: ``--depth (off then, on now)``, ``--end 4 then 2``."""
    if not exact or not (_short(was) and _short(now)):
        return option
    if isinstance(was, bool) and isinstance(now, bool):
        return f"{option} ({_value_text(was)} then, {_value_text(now)} now)"
    return f"{option} {_value_text(was)} then {_value_text(now)}"


#: the options whose settings a refusal gives as what was given in all (:func:`_given_text`)
_GIVEN_AS_A_WHOLE = ("--poses", "--calib")
#: the calibration flags of ``tcstereo run``, by the entry of the calibration each gives
_CALIBRATION_FLAGS = {"fx": "--fx", "fy": "--fy", "cx": "--cx", "cy": "--cy", "baseline_m": "--baseline"}


def _poses_given(settings: dict[str, Any]) -> Any:
    """``--poses`` as a run's ``settings`` record it: None (not given), ``auto``, or the pose file's
    path; :data:`_UNSAID` for poses of no file (a trajectory handed to :func:`run_sequence`)."""
    poses = settings.get("poses")
    if poses is None:
        return None
    if isinstance(poses, dict) and poses.get("source") == "auto":
        return "auto"
    path = poses.get("path") if isinstance(poses, dict) else None
    return path if isinstance(path, str) else _UNSAID


def _calibration_given(settings: dict[str, Any]) -> str:
    """The calibration of a run's ``settings`` as given: ``--calib FILE``, the five flags with their
    values (``--fx 50 --fy 50 --cx 31.5 --cy 23.5 --baseline 0.1``), or ``no calibration``."""
    source = settings.get("calibration_source")
    if source is None:
        return "no calibration"
    values = settings.get("calibration_input")
    if source == "flags" and isinstance(values, dict) and all(isinstance(values.get(k), (int, float))
                                                                 for k in _CALIBRATION_FLAGS):
        return " ".join(f"{flag} {_value_text(float(values[k]))}" for k, flag in _CALIBRATION_FLAGS.items())
    if source == "flags":
        return " ".join(_CALIBRATION_FLAGS.values())
    return f"--calib {source}" if _short(source) else "--calib"


def _given_text(option: str, old: dict[str, Any], new: dict[str, Any]) -> str | None:
    """``option`` (of :data:`_GIVEN_AS_A_WHOLE`) as a run (``old``) and its ``--resume`` (``new``) gave it,
    for the refusal: ``--poses /data/poses.txt then none``, ``--poses auto then /data/poses.txt``;
    ``--calib /data/a.json then no calibration``, each calibration flag that differs (``--baseline 0.2 then
    0.5``), the flags then a file (``--fx 50 ... --baseline 0.1 then --calib /data/calib.json``) or the
    other way; None where it was given alike (the same file: what differs is what it holds, or what
    LEFT's folder picks of it)."""
    if option == "--poses":
        was, now = _poses_given(old), _poses_given(new)
        if was == now and was is not _UNSAID:
            return None
        return _difference_text(option, was, now, True)
    was, now = old.get("calibration_source"), new.get("calibration_source")
    if was == now == "flags":
        before, after = old.get("calibration_input"), new.get("calibration_input")
        before, after = (v if isinstance(v, dict) else {} for v in (before, after))
        texts = [_difference_text(flag, before.get(k), after.get(k), True) for k, flag in _CALIBRATION_FLAGS.items()
                 if before.get(k) != after.get(k)]
        return ", ".join(texts) or option
    if was == now:
        return None
    if "flags" not in (was, now) and None not in (was, now):  # two files
        return _difference_text(option, was, now, True)
    return f"{_calibration_given(old)} then {_calibration_given(new)}"  # "no calibration" on a side without one
