"""``OUT/report.md`` of a ``tcstereo run``: what ran on what, how fast, what came out; and the
reader of a run folder's recorded settings for the commands that take run folders.

The report is rendered from the run's ``run.json`` document (:func:`render_run_report`)
once the run is complete, so a resumed run's report covers every frame; and with the record, as one
set, wherever a report already stands beside it (a ``--resume``'s start, a run that stops), so that
the two say the same of the run. Per-frame disparity
statistics (:func:`disparity_stats`) are recorded in ``run.json`` as each frame is
written; the report sums them up and lists the frames that ran without a temporal
state when temporal mode was asked for.
"""

from __future__ import annotations

import copy
import functools
import json
import statistics
from collections.abc import Callable
from datetime import datetime
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from tcstereo_cli.io.disparity import DEPTH_FILES
from tcstereo_cli.wording import inflect, plural

__all__ = ["REPORT_MD", "RUN_TOOL", "disparity_stats", "fallback_summary", "read_run_frame_times", "read_run_frames_done",
           "read_run_input_indices", "read_run_left_inputs", "read_run_settings", "read_run_video_colormap", "render_run_report",
           "run_frame_indices", "unfinished_run_note"]

REPORT_MD = "report.md"
RUN_JSON = "run.json"  # the record of a run, in its folder
RUN_TOOL = "tcstereo"  # what a run's record says it is (its "tool"): another tool's run.json is no run
#: percentiles are taken over at most this many valid pixels, evenly spaced (a summary, not a metric)
MAX_SAMPLES = 65536
T = TypeVar("T")


def _run_record(run_dir: Path | None) -> dict[str, Any] | None:
    """The parsed ``run.json`` of a ``tcstereo run`` folder (not to be changed: it is shared), or
    None without a readable one that says ``"tool": "tcstereo"`` (:data:`RUN_TOOL`). Parsed once per version of the file, however many of the readers
    below a command calls: a long run's record takes a good part of a second to parse."""
    if run_dir is None:
        return None
    path = run_dir / RUN_JSON
    try:
        stat = path.stat()
    except OSError:
        return None
    return _parsed(str(path.resolve()), stat.st_ino, stat.st_mtime_ns, stat.st_size)


@functools.lru_cache(maxsize=4)
def _parsed(path: str, inode: int, mtime_ns: int, size: int) -> dict[str, Any] | None:
    """The JSON object in ``path``, as the file ``inode`` was at ``mtime_ns`` and ``size`` (the
    cache key: a run rewrites its record atomically, so each version is a new file)."""
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) and doc.get("tool") == RUN_TOOL else None


def read_run_settings(run_dir: Path | None) -> dict[str, Any] | None:
    """The ``settings`` of a ``tcstereo run`` folder's ``run.json`` (a copy); None for a folder
    without one, or with one that cannot be read (callers that take plain folders too go on without it)."""
    settings = (_run_record(run_dir) or {}).get("settings")
    return copy.deepcopy(settings) if isinstance(settings, dict) else None


def read_run_video_colormap(run_dir: Path) -> str | None:
    """The colour map of a ``tcstereo run`` folder's own preview video (``run.json`` ``video``);
    None without one."""
    video = (_run_record(run_dir) or {}).get("video")
    cmap = video.get("colormap") if isinstance(video, dict) else None
    return cmap if isinstance(cmap, str) else None


def read_run_frames_done(run_dir: Path) -> set[int] | None:
    """The input frame indices a ``tcstereo run`` folder's ``run.json`` says it finished; None
    when it cannot be read."""
    try:
        return {int(i) for i in (_run_record(run_dir) or {})["frames_done"]}
    except (KeyError, TypeError, ValueError):
        return None


def unfinished_run_note(run_dir: Path, use: str) -> str | None:
    """What to say when the ``tcstereo run`` in ``run_dir`` did not finish (its run.json says
    ``"complete": false``: interrupted, failed, or still going): ``use`` is what the caller takes
    of it (``"its finished frames are scored"``); None for a finished run or a folder without a record."""
    doc = _run_record(run_dir)
    try:
        if doc is None or doc.get("complete", True):
            return None
        done, total = len(doc.get("frames_done") or []), int(doc["settings"]["frames"]["count"])
    except (ValueError, KeyError, TypeError, AttributeError):
        return None
    why = f" ({doc['error']})" if doc.get("error") else ""
    return (f"the run in {run_dir} did not finish{why}: {done} of its {plural(total, 'frame')} "
            f"{inflect(done, 'is', 'are')} done, and {use}")


def _per_frame_field(run_dir: Path, key: str, kind: Callable[[Any], T]) -> dict[int, T]:
    """``{output frame index: kind(record[key])}`` of the ``per_frame`` records of a ``tcstereo
    run`` folder's ``run.json`` that hold ``key``; empty when none does or it cannot be read."""
    try:
        records = (_run_record(run_dir) or {})["per_frame"]
        return {int(r["index"]): kind(r[key]) for r in records if isinstance(r, dict) and key in r}
    except (ValueError, KeyError, TypeError):
        return {}


def run_frame_indices(settings: dict[str, Any]) -> range:
    """The frame indices a ``tcstereo run`` was to run, from its run.json ``settings``
    (``frames``: ``start``, ``end``, ``stride``).

    Raises:
        KeyError, TypeError, ValueError: settings that do not say them.
    """
    frames = settings["frames"]
    return range(int(frames["start"]), int(frames["end"]), int(frames["stride"]))


def read_run_input_indices(run_dir: Path) -> dict[int, int]:
    """``{output frame index: left input frame index}`` of a ``tcstereo run`` folder whose views
    were paired with frames left out (``per_frame`` ``left_input_index``); empty otherwise."""
    return _per_frame_field(run_dir, "left_input_index", int)


def read_run_left_inputs(run_dir: Path) -> dict[int, str]:
    """``{output frame index: name of its left input}`` (``per_frame`` ``input``, the left view's
    first: a file name such as ``000012_10.png``, or a label such as ``clip.mp4 frame 3``) of a
    ``tcstereo run`` folder; empty when it recorded none or cannot be read."""
    def left(names: Any) -> str:
        if not isinstance(names, list) or not names:
            raise TypeError("per_frame input is not a list of names")
        return str(names[0])

    return _per_frame_field(run_dir, "input", left)


def read_run_frame_times(run_dir: Path) -> dict[int, float]:
    """``{input frame index: time, seconds}`` of the frames a ``tcstereo run`` folder recorded with
    a time (inputs that carry times: videos, time-named images, bags); empty without them."""
    return _per_frame_field(run_dir, "t", float)


def disparity_stats(disp: np.ndarray) -> dict[str, float | None]:
    """Statistics of one disparity map over its valid pixels (finite and ``> 0``).

    Args:
        disp: ``[H, W]`` disparity, pixels.
    Returns:
        ``{"valid_pct", "median", "p1", "p99"}``: the valid share in % and the median,
        1st and 99th percentile of the valid disparities (None when no pixel is valid;
        from every ``k``-th valid pixel when there are more than :data:`MAX_SAMPLES`),
        rounded to 1e-3.
    """
    d = np.asarray(disp)
    valid = d[np.isfinite(d) & (d > 0)]
    if valid.size == 0:
        return {"valid_pct": 0.0, "median": None, "p1": None, "p99": None}
    sample = valid[:: -(-valid.size // MAX_SAMPLES)].astype(np.float64)
    p1, median, p99 = np.percentile(sample, [1, 50, 99])
    return {"valid_pct": round(100.0 * valid.size / d.size, 3), "median": round(float(median), 3),
            "p1": round(float(p1), 3), "p99": round(float(p99), 3)}


def _wh(size: list[int] | None) -> str:
    return "-" if not size else f"{size[1]}x{size[0]}"


#: hex digits of a sha256 the report shows
_SHA_SHOWN = 12


def _duration(seconds: float) -> str:
    """A time the report gives: ``"16.8 ms"`` under a second, else ``"1.7 s"``."""
    return f"{seconds * 1000.0:.1f} ms" if seconds < 1.0 else f"{seconds:.1f} s"


def _wall_seconds(timing: dict[str, Any]) -> int | None:
    """Seconds from a run's ``started`` to its ``finished`` (run.json ``timing``, ISO times to the
    second); None when either is missing or no such time."""
    try:
        return round((datetime.fromisoformat(timing["finished"]) - datetime.fromisoformat(timing["started"]))
                     .total_seconds())
    except (KeyError, TypeError, ValueError):
        return None


def _running(doc: dict[str, Any]) -> tuple[float, int] | None:
    """``(seconds, starts)``: the time a finished run ran, summed over its starts (run.json ``timing``
    ``running_s`` and ``starts``, which a ``--resume`` adds to, read by the one rule of
    :func:`~tcstereo_cli.run_folder.time_before`); None for a run not finished, or one recorded
    without them (before they were, or resumed from such a record)."""
    from tcstereo_cli.run_folder import time_before

    timing = doc.get("timing") if isinstance(doc.get("timing"), dict) else {}
    return time_before(doc) if timing.get("finished") else None


def _speed_lines(doc: dict[str, Any], frames: list[dict[str, Any]]) -> list[str]:
    """The report's speed: the method's time per frame (per_frame ``ms``: the stereo method alone), and
    the run's wall time when its run.json records both (``timing``): the time it ran, summed over its
    starts (:func:`_running`), or for a record without it, from its start to its finish."""
    ms = [float(f["ms"]) for f in frames]
    median = statistics.median(ms)
    lines = [f"Method time per frame (the stereo method alone; reading the frames, writing the files and the "
             f"video are not counted): median {median:.1f} ms ({1000.0 / median:.2f} frames/s), 90th percentile "
             f"{float(np.percentile(ms, 90)):.1f} ms, {_duration(sum(ms) / 1000.0)} in all."]
    running = _running(doc)
    if running is not None:
        seconds, starts = running
        took = "under 0.1 s" if seconds < 0.05 else f"{seconds:.1f} s ({len(frames) / seconds:.2f} frames/s)"
        if starts == 1:
            lines.append(f"Wall time of the run: {took} from its start to its finish (run.json timing running_s).")
        else:
            lines.append(f"Wall time of the run: {took} in its {starts} starts (it was resumed with --resume), the "
                         "time it ran in each summed, not the time it stood stopped between them (run.json timing "
                         "running_s).")
        return lines
    wall = _wall_seconds(doc.get("timing") or {})
    if wall is not None:
        took = "under 1 s" if wall == 0 else f"{wall} s ({len(frames) / wall:.2f} frames/s)"
        lines.append(f"Wall time of the run: {took} from its start to its finish (run.json timing, to the second; "
                     "a run resumed with --resume counts from its first start).")
    return lines


def _video_row(video: Any) -> list[tuple[str, str]]:
    """The report's row on the run's preview video (run.json ``video``: its file, colour map, range and
    frames); none without one."""
    if not isinstance(video, dict):
        return []
    from tcstereo_cli.viz import format_range

    said = [f"`{video.get('path')}`"]
    if video.get("colormap"):
        said.append(f"{video['colormap']} colour map")
    span = video.get("range")
    if isinstance(span, list) and len(span) == 2 and all(isinstance(v, (int, float)) for v in span):
        said.append(f"range {format_range(float(span[0]), float(span[1]))} px")
    if isinstance(video.get("frames"), int):
        said.append(plural(video["frames"], "frame"))
    if video.get("by"):
        said.append(f"by {video['by']}")
    return [("video", ", ".join(said))]


def _method_line(method: dict[str, Any]) -> str:
    desc = method.get("description") or {}
    parts = [str(method.get("name"))]
    weights = desc.get("weights") or {}
    if weights:
        sha = weights.get("sha256")
        named = " ".join(str(p) for p in (weights.get("preset"), "weights") if p)
        # the hash of the tensors the file records (describe_weights), a prefix to tell weights apart
        parts.append(named + (f" (tensors' sha256 {str(sha)[:_SHA_SHOWN]}…)" if sha else ""))
    if desc.get("iters") is not None:
        parts.append(plural(int(desc["iters"]), "iteration"))
    if desc.get("precision"):
        parts.append(str(desc["precision"]))
    if desc.get("device"):
        parts.append(f"on {desc['device']}")
    if desc.get("single_frame"):
        parts.append("single-frame")
    return ", ".join(parts)


#: why a frame ran without a temporal state, by its run.json record (:func:`_why_single`)
_COVERAGE = "as the warped previous frame covered too little of the view"
_RESTARTED = "restarted by a failed pose estimate"
_DROPPED = "without the pose file's poses, which contradict the images"
_DOUBTED = "from a fresh state, as the pose file's motion to it disagreed with the images (the file was kept)"
_FIRST = "the first frame"


def _why_single(record: dict[str, Any], first: int | None = None) -> str:
    """Why the frame of ``record`` (one of run.json's ``per_frame``) ran with no temporal state;
    ``first`` is the run's first frame (None: not known, none is called the first)."""
    if record.get("pose_restart"):
        return _RESTARTED
    if record.get("pose_dropped"):
        return _DROPPED
    if record.get("pose_doubted"):
        return _DOUBTED
    if (record.get("info") or {}).get("fallback"):
        return _COVERAGE
    return _FIRST if record.get("index") == first else "with no state from the frame before"


def fallback_summary(doc: dict[str, Any]) -> str | None:
    """One line on the frames of a run document (``run.json``) that fell back to single-frame
    (``info.fallback`` true), and why, e.g. ``"7 of 8 frames ran single-frame (7 as the warped
    previous frame covered too little of the view, median coverage 0.00)"``; None when none did."""
    frames = doc.get("per_frame", [])
    fell = [f for f in frames if (f.get("info") or {}).get("fallback")]
    if not fell:
        return None
    why = [_why_single(f) for f in fell]
    coverage = [float(f["info"]["coverage"]) for f, w in zip(fell, why)
                if w == _COVERAGE and f["info"].get("coverage") is not None]
    covered = f", median coverage {statistics.median(coverage):.2f}" if coverage else ""
    parts = [f"{why.count(text)} {text}{covered if text == _COVERAGE else ''}"
             for text in (_COVERAGE, _RESTARTED, _DROPPED, _DOUBTED) if text in why]
    return f"{len(fell)} of {plural(len(frames), 'frame')} ran single-frame ({'; '.join(parts)})"


def _single_frames_section(frames: list[dict[str, Any]]) -> list[str]:
    """The report's lines on the frames that ran with no temporal state, grouped by why."""
    single = [f for f in frames if (f.get("info") or {}).get("temporal") is False]
    if not single:
        return []
    first = frames[0].get("index")
    groups: dict[str, list[int]] = {}
    for f in single:
        groups.setdefault(_why_single(f, first), []).append(int(f["index"]))
    lines = ["", "## Frames without a temporal state", "", f"{len(single)} of {len(frames)}:", ""]
    for why, indices in groups.items():
        shown = ", ".join(map(str, indices[:50])) + (" ..." if len(indices) > 50 else "")
        lines.append(f"- {why}: {shown}")
    return lines


def _poses_line(doc: dict[str, Any]) -> str:
    poses = doc["settings"].get("poses")
    if not poses:
        return "none: every frame on its own"
    if poses.get("source") == "auto":
        found = doc.get("poses") or {}
        return (f"estimated from the stream (--poses auto): "
                f"{plural(len(found.get('fallbacks', [])), 'single-frame fallback')}, "
                f"{plural(len(found.get('direct', [])), 'frame')} by direct alignment")
    dropped = (doc.get("poses") or {}).get("dropped_from")
    unused = "" if dropped is None else f"; not used from frame {dropped} on, as they contradict the images"
    return f"{poses.get('path')} ({poses.get('format')}, {plural(poses.get('count'), 'pose')}){unused}"


def _images_beside_pairs(inputs: dict[str, Any], view: str) -> str | None:
    """``"8 images, 7"``: how many image files the folder (or glob) of ``view`` holds, and how many of
    them pair with the other view's, when pairing left some out (``settings.inputs.<view>.frames``
    counts the view's frames as paired, which ``--resume`` and eval compare; its ``fingerprint`` counts
    its image files); None when every file pairs, or the record does not count them (a video, a
    bag, one image, a run recorded without a fingerprint)."""
    entry = inputs.get(view)
    fingerprint = entry.get("fingerprint") if isinstance(entry, dict) else None
    files = fingerprint.get("files") if isinstance(fingerprint, dict) else None
    frames = entry.get("frames") if isinstance(entry, dict) else None
    if inputs.get("bag") or not all(isinstance(n, int) and not isinstance(n, bool) for n in (files, frames)):
        return None
    return None if files == frames else f"{plural(files, 'image')}, {frames}"


def render_run_report(doc: dict[str, Any]) -> str:
    """The Markdown report of a run document (``run.json``, see :mod:`tcstereo_cli.pipeline`)."""
    s = doc["settings"]
    frames = doc.get("per_frame", [])
    inputs = s["inputs"]
    layout = inputs.get("stereo_layout", "pair")
    right = inputs["right"]["path"] if layout == "pair" else f"the {'right' if layout == 'sbs' else 'bottom'} half of LEFT ({layout})"
    fr = s["frames"]
    network = s["method"].get("network_size")
    calib = s.get("calibration")
    state = "yes" if doc.get("complete") else f"no ({doc.get('error') or 'in progress'})"
    bits = inputs.get("bit_depth")  # of 16-bit frames; None for 8-bit ones
    if layout == "pair" and (images := _images_beside_pairs(inputs, "right")) is not None:
        right += f" ({images} paired with the left view's)"
    images = _images_beside_pairs(inputs, "left") if layout == "pair" else None
    rows = [
        ("complete", state),
        ("left", f"{inputs['left']['path']} ("
                 + (plural(inputs['left']['frames'], 'frame') if images is None else
                    f"{images} paired with the right view's")
                 + f", {_wh(inputs['left']['size'])})"),
        ("right", right),
        ("frames", f"{fr['count']} (from {fr['start']} to before {fr['end']}, every {fr['stride']})"),
        *([] if bits is None else [("samples", f"16-bit, read as {bits}-bit ({(1 << bits) - 1} is white)")]),
        ("size", _wh(s["size"]) + (f"; the network saw {_wh(network)}" if network and network != s["size"] else "")),
        ("calibration", "none" if not calib else
         f"fx {calib['fx']:.3f}, fy {calib['fy']:.3f}, cx {calib['cx']:.3f}, cy {calib['cy']:.3f}, "
         f"baseline {calib['baseline_m']:.4f} ({s.get('calibration_source')}"
         + ("; the frames were rectified with this unrectified rig" if s.get("rectification") else "") + ")"),
        ("method", _method_line(s["method"])),
        ("poses", _poses_line(doc)),
        ("started / finished", f"{doc['timing'].get('started')} / {doc['timing'].get('finished') or '-'}"),
        *_video_row(doc.get("video")),
    ]
    lines = [f"# tcstereo run, {len(frames)} of {plural(fr['count'], 'frame')}", "", "| | |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in rows]
    if doc.get("warnings"):
        lines += ["", "## Warnings", "", *(f"- {w}" for w in doc["warnings"])]
    if frames:
        lines += ["", "## Speed", "", *_speed_lines(doc, frames)]
        pose_ms = [float(f["pose_ms"]) for f in frames[1:] if "pose_ms" in f]
        if pose_ms:
            lines.append(f"Pose estimate per frame: median {statistics.median(pose_ms):.1f} ms.")
        stats = [f["disparity"] for f in frames if f.get("disparity")]
        if stats:
            medians = [d["median"] for d in stats if d["median"] is not None]
            lines += ["", "## Disparity", "",
                      f"Valid pixels: {statistics.mean(d['valid_pct'] for d in stats):.2f} % on average, "
                      f"{min(d['valid_pct'] for d in stats):.2f} % in the frame with fewest."]
            if medians:
                lo = min(d["p1"] for d in stats if d["p1"] is not None)
                hi = max(d["p99"] for d in stats if d["p99"] is not None)
                lines.append(f"Median disparity of the frames: {min(medians):.2f} to {max(medians):.2f} px "
                             f"(median {statistics.median(medians):.2f}); the lowest 1st percentile of a frame "
                             f"{lo:.2f} px, the highest 99th {hi:.2f} px.")
        per_frame_method = s["method"].get("options", {}).get("single_frame") or s["method"].get("temporal") is False
        if s.get("poses") and not per_frame_method:  # a network without the temporal path runs each frame alone
            lines += _single_frames_section(frames)
    outputs = s["outputs"]
    files = [f"`disp/` ({', '.join(outputs['formats'])})"]
    if outputs.get("depth"):
        files.append(f"`depth/` ({DEPTH_FILES})")
    if outputs.get("rgb"):
        files.append("`rgb/` (the processed left frames)")
    if outputs.get("ply"):
        step = outputs.get("ply_step") or 1
        every = "every pixel" if step == 1 else f"one pixel of each {step}x{step} block"
        files.append(f"`ply/` ({outputs.get('ply_frame', 'camera')} coordinates, {every})")
    if doc.get("video"):
        files.append("`disparity.mp4`")
    if (doc.get("poses") or {}).get("files"):
        files.append("`poses_tum.txt`, `poses_kitti.txt`")
    files.append("`run.json` (everything above, per frame)")
    lines += ["", "## Outputs", "", ", ".join(files) + ".", ""]
    return "\n".join(lines)

