"""The camera poses of a run's frames: from a pose file (:func:`frame_poses`), or estimated
online from the stream (:class:`OnlinePoses`, ``--poses auto``), and what to warn about them."""

from __future__ import annotations

import re
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from tcstereo_cli.errors import InputError
from tcstereo_cli.geometry.camera import StereoCalibration
from tcstereo_cli.geometry.visual_odometry import OnlineTrajectory, TrajectoryMark, VisualOdometry
from tcstereo_cli.io.frames import FrameSource
from tcstereo_cli.io.json_values import jsonable
from tcstereo_cli.io.poses import Trajectory, clock_rates, select_poses, time_tolerance
from tcstereo_cli.resume_point import saved_array
from tcstereo_cli.wording import inflect, plural

__all__ = ["OnlinePoses", "OnlinePosesMark", "direct_pose_warnings", "frame_poses", "match_poses",
           "pose_time_warnings"]


def _spans_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether the time spans of ``a`` and ``b`` (seconds, any order) overlap."""
    return bool(a.min() <= b.max() and b.min() <= a.max())


def _processed_frames(indices: Sequence[int] | np.ndarray, n: int, what: str, frames: str) -> np.ndarray:
    """``[M]`` int64 ``indices``, checked to be frames processed of ``n`` input frames (``frames``
    names them): each one of them (0 to ``n - 1``), increasing, each once, as the rows of
    :func:`match_poses` are matched to them in order. ``what`` names the argument in a message.

    Raises:
        ValueError: ``indices`` is not ``[M]``.
        InputError: an index that is no frame, or one not after the one before, naming it.
    """
    used = np.asarray(indices, dtype=np.int64)
    if used.ndim != 1:
        raise ValueError(f"{what} must be [M] frame indices, got shape {list(used.shape)}")
    outside = used[(used < 0) | (used >= n)]
    if outside.size:
        listed = ", ".join(str(int(i)) for i in outside[:5]) + (", ..." if outside.size > 5 else "")
        raise InputError(f"{what} hold {listed}: not {inflect(outside.size, 'a frame', 'frames')} of {frames}, "
                         f"whose {plural(n, 'frame')} are 0 to {n - 1}")
    back = np.flatnonzero(np.diff(used) <= 0)
    if back.size:
        k = int(back[0]) + 1
        raise InputError(f"{what} must increase, each frame once: entry {k} ({int(used[k])}) is not after entry "
                         f"{k - 1} ({int(used[k - 1])})")
    return used


def frame_poses(traj: Trajectory | None, where: str, left: FrameSource, indices: Sequence[int]) -> np.ndarray | None:
    """``[N, 4, 4]`` pose of the input frames of ``left`` (index = frame index) from the poses of
    ``traj`` (read from ``where``) by :func:`match_poses`, or ``None`` without. Only the rows of
    ``indices`` (``[M]`` increasing: the frames the run processes) are needed; the others are NaN,
    except where the file has one pose per input frame matched by index (rule 1 of
    :func:`match_poses`), which fills every row. The array is a new one, never ``traj``'s own.

    Raises:
        TypeError: ``left`` is not a :class:`~tcstereo_cli.io.frames.FrameSource` (a path, say).
        InputError: an index that is no frame of ``left``, or not after the one before; the poses
            cannot be matched to the frames.
    """
    if not isinstance(left, FrameSource):
        raise TypeError(f"frame_poses: left must be a FrameSource (what tcstereo_cli.io.frames.open_frames or "
                        f"open_stereo gives), got {type(left).__name__} {left!r:.80}")
    if traj is None:
        return None
    used = _processed_frames(indices, len(left), "frame_poses: indices", str(left.path))
    times = None if left.timestamps is None else left.timestamps[used]
    recorded = np.array([left.input_index(int(i)) for i in used])  # the frames' own numbers or positions
    max_dt = None if left.timestamps is None or traj.timestamps is None else \
        time_tolerance(left.timestamps, traj.timestamps)  # one input frame's interval, whatever --stride
    return match_poses(traj, len(left), used, times, recorded, where, str(left.path), max_dt)


def match_poses(traj: Trajectory, n: int, used: Sequence[int] | np.ndarray, times: np.ndarray | None = None,
                recorded: Sequence[int] | np.ndarray | None = None, where: str = "poses",
                frames: str = "the input", max_dt: float | None = None) -> np.ndarray:
    """``[n, 4, 4]`` pose of ``n`` input frames, of which those of ``used`` (``[M]`` indices,
    increasing) were processed, from ``traj``: a new array, never ``traj``'s own. The rows of ``used``
    always hold their poses; the other rows are NaN (no pose), except under rule 1 taken by index,
    which returns every pose of the file, one a frame, processed or not. The one rule of ``tcstereo
    run`` and ``tcstereo eval`` (of a run folder), in order:

    1. exactly one pose per input frame: pose ``i`` belongs to frame ``i``, unless both carry times
       that overlap and some processed frame's time is farther than the tolerance of rule 2 from
       its pose's (:func:`pose_time_warnings` says so): then rule 2 matches them by time, unless
       that would give two frames one pose (:func:`~tcstereo_cli.io.poses.clock_rates`: the two clocks run at different
       rates, as a video written at another frame rate than it was recorded at), which keeps pose ``i``
       for frame ``i``;
    2. the processed frames' ``times`` (``[M]`` seconds: a video's, time-named images') and the
       poses' (TUM, EuRoC) overlap: each processed frame takes the nearest pose in time, at most
       ``max_dt`` seconds away (default: the larger median interval of the frames and the poses;
       give the input's frame interval when ``times`` are those of every ``--stride``-th frame);
    3. the frames' ``recorded`` numbers (``[M]``, the input index or file number of each; views
       paired leaving frames out) differ from their indices: pose ``k`` belongs to the frame
       numbered ``k``;
    4. one pose per processed frame (what ``--poses auto`` wrote for the same ``--start/--end/--stride``)
       gives them in order, and one pose for each frame up to the last processed pose ``i`` to frame ``i``.

    Raises:
        InputError: none of these fits (``where`` names the poses, ``frames`` the input); an index of
            ``used`` that is no frame, or not after the one before.
    """
    used = _processed_frames(used, n, "match_poses: used", frames)
    ft, pt = times, traj.timestamps
    by_time = (len(traj) == n and _index_times_disagree(traj, used, ft, max_dt) is not None
               and (ft is None or pt is None or clock_rates(ft, pt, used) is None))
    if len(traj) == n and not by_time:
        return traj.T_world_cam.copy()  # the caller's to change: the Trajectory's poses stay as checked
    poses = np.full((n, 4, 4), np.nan)
    if ft is not None and pt is not None and len(ft) and len(pt) > 1 and _spans_overlap(ft, pt):
        tol = time_tolerance(ft, pt) if max_dt is None else max_dt
        try:
            poses[used] = select_poses(traj, len(used), ft, max_dt=tol, where=where, frame_numbers=used).T_world_cam
        except InputError as err:
            if not by_time:
                raise
            raise InputError(f"{err} (the file has one pose per frame, but pose i's time is not frame i's, so "
                             "they are matched by time)") from None
        return poses
    recorded = used if recorded is None else np.asarray(recorded, dtype=np.int64)
    if (recorded != used).any() and len(traj) > recorded.max():  # views paired leaving frames out
        poses[used] = traj.T_world_cam[recorded]
        return poses
    if len(traj) in (len(used), used[-1] + 1):
        poses[used] = traj.T_world_cam[np.arange(len(used)) if len(traj) == len(used) else used]
        return poses
    spans = ""
    if ft is not None and pt is not None and len(ft) and len(pt):
        spans = (f", or poses whose times overlap the frames': the poses span {pt.min():.3f} to {pt.max():.3f} s, "
                 f"the frames {ft.min():.3f} to {ft.max():.3f} s")
    counts = f"{n}" if len(used) == n else f"{n}, or {len(used)} for the frames processed, or {used[-1] + 1} up to the last"
    raise InputError(f"{where}: {plural(len(traj), 'pose')} for {plural(n, 'frame')} of {frames} (need one pose per "
                     f"frame: {counts}{spans})")


def _index_times_disagree(traj: Trajectory, used: np.ndarray, times: np.ndarray | None,
                          max_dt: float | None) -> tuple[int, float, float] | None:
    """With one pose per input frame, ``(k, frame time, pose time)`` of the first processed frame
    ``used[k]`` whose time (``times[k]``, seconds) is farther than ``max_dt`` (default
    :func:`~tcstereo_cli.io.poses.time_tolerance` of both) from the time of pose ``used[k]``, when
    the frames' and the poses' times overlap; None when they agree, do not overlap, or either has
    none."""
    pt = traj.timestamps
    if times is None or pt is None or len(times) == 0 or len(pt) < 2 or not _spans_overlap(times, pt):
        return None
    tol = time_tolerance(times, pt) if max_dt is None else max_dt
    if tol is None:
        return None
    far = np.flatnonzero(np.abs(pt[used] - times) > tol * (1 + 1e-9))  # decimals are not exact in binary
    return None if far.size == 0 else (int(far[0]), float(times[far[0]]), float(pt[used[far[0]]]))


def pose_time_warnings(traj: Trajectory | None, frames: FrameSource,
                       indices: Sequence[int] | None = None) -> list[str]:
    """What to say about poses one per frame (as many as ``frames``) whose times do not fit the
    frames' times: when they do not overlap, the poses are taken in order (a pose file of another
    recording, or of a clock started elsewhere); when they overlap but pose ``i``'s time is not
    frame ``i``'s for some processed frame (``indices``, default all), they are matched by time
    (:func:`match_poses`)."""
    ft = frames.timestamps
    pt = None if traj is None else traj.timestamps
    if traj is None or pt is None or ft is None or len(pt) != len(frames) or len(ft) == 0:
        return []
    if _spans_overlap(ft, pt):
        used = np.arange(len(frames)) if indices is None else np.asarray(indices, dtype=np.int64)
        far = _index_times_disagree(traj, used, ft[used], time_tolerance(ft, pt))
        if far is None:
            return []
        k, frame_t, pose_t = far
        rates = clock_rates(ft[used], pt, used)
        if rates is not None:
            return [f"the file has one pose per frame, but its times step by {rates.other_step:.3g} s and the frames' "
                    f"by {rates.step:.3g} s: the clocks run at different rates (matched by time, frames would share poses), "
                    "so pose i is taken for frame i: is the video's frame rate the recording's?"]
        return [f"the file has one pose per frame, but pose {int(used[k])} is at {pose_t:.3f} s and frame "
                f"{int(used[k])} at {frame_t:.3f} s (times differ by more than one frame interval); each frame "
                "takes the pose nearest its time instead of pose i for frame i"]
    return [f"the times of the {plural(len(pt), 'pose')} ({pt.min():.3f} to {pt.max():.3f} s) do not overlap the "
            f"frames' ({ft.min():.3f} to {ft.max():.3f} s); pose i is taken for frame i, in order: is it the pose "
            "file of this recording?"]


@dataclass(frozen=True)
class OnlinePosesMark:
    """Where an :class:`OnlinePoses` stood after a frame (:meth:`OnlinePoses.mark`), taken without a
    copy: its trajectory's :class:`~tcstereo_cli.geometry.visual_odometry.TrajectoryMark`, the frame it
    observed last (``(left [H, W, 3] uint8, right, disparity [H, W] float32)``, arrays never changed in
    place) and how many frames' direct-alignment context it held (that dict only grows)."""

    trajectory: TrajectoryMark
    previous: tuple[np.ndarray, np.ndarray, np.ndarray] | None
    direct: int


class OnlinePoses:
    """``--poses auto`` inside the frame loop: one visual-odometry estimate per frame, chained.

    Call :meth:`pose` before the method's step of a frame and :meth:`observe`
    with the method's disparity after it; the next :meth:`pose` measures the
    motion from that frame. What it carries from frame to frame (the trajectory, the frame observed
    last) is saved with :meth:`to_dict` and made again with :meth:`from_dict` (a run's resume point).
    """

    def __init__(self, calib: StereoCalibration) -> None:
        self.calib = calib
        self.vo = VisualOdometry()
        self.trajectory = OnlineTrajectory()
        self._prev: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        #: of each frame whose motion came from the direct alignment: its frame size and how much of
        #: the previous disparity was valid, for :func:`direct_pose_warnings` to say why PnP failed
        self._direct_context: dict[int, dict[str, Any]] = {}

    def pose(self, index: int, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, bool, float]:
        """``(T_world_cam [4, 4] float64, restart, milliseconds spent)`` of frame ``index``.

        ``left`` and ``right`` are the ``[H, W, 3]`` uint8 processed images. ``restart`` is True when
        the estimate failed: the caller runs this frame from a fresh method state (the
        single-frame fallback, nothing is warped from the previous frame) and gives it the
        pose written to the trajectory for it, so the next frame, whose motion is measured
        from this one, can be temporal again.
        """
        t0 = time.perf_counter()
        if self._prev is None:
            pose = self.trajectory.update(None, index)
        else:
            prev_left, prev_right, prev_disp = self._prev
            estimate = self.vo.estimate(prev_left, prev_disp, left, self.calib, prev_right=prev_right, cur_right=right)
            pose = self.trajectory.update(estimate, index)
            if estimate.ok and estimate.method == "direct":
                self._direct_context[index] = {
                    "frame_size": [int(left.shape[1]), int(left.shape[0])],
                    "disparity_valid": round(float(np.mean(np.asarray(prev_disp) > 0)), 4)}
        ms = (time.perf_counter() - t0) * 1000.0
        if pose is None:
            return self.trajectory.poses[-1].copy(), True, ms
        return pose, False, ms

    def observe(self, left: np.ndarray, right: np.ndarray, disparity: np.ndarray) -> None:
        """The processed ``[H, W, 3]`` uint8 left and right images and ``[H, W]`` float32 disparity
        of the frame just run."""
        self._prev = (left, right, disparity)

    def mark(self) -> OnlinePosesMark:
        """Where this stands now, for :meth:`to_dict` later (a frame after, which changed it)."""
        return OnlinePosesMark(self.trajectory.mark(), self._prev, len(self._direct_context))

    def to_dict(self, mark: OnlinePosesMark | None = None) -> dict[str, Any]:
        """What this carries to the next frame, as it stood at ``mark`` (default: now), as plain
        values: ``{"trajectory": OnlineTrajectory.to_dict(), "previous": {"left": [H, W, 3] uint8,
        "right": [H, W, 3] uint8, "disparity": [H, W] float32} or None, "direct_context": {frame:
        {"frame_size", "disparity_valid"}}}``. The estimator holds only its options, which the run's
        settings record."""
        at = self.mark() if mark is None else mark
        previous = None if at.previous is None else dict(zip(("left", "right", "disparity"), at.previous))
        return {"trajectory": self.trajectory.to_dict(at.trajectory), "previous": previous,
                "direct_context": dict(list(self._direct_context.items())[: at.direct])}

    @classmethod
    def from_dict(cls, calib: StereoCalibration, data: dict[str, Any]) -> "OnlinePoses":
        """The online poses :meth:`to_dict` gave (its arrays as arrays or tensors), estimating with
        ``calib`` (the processed frames' calibration, as the run that saved them).

        Raises:
            ValueError: ``data`` is not what :meth:`to_dict` gives.
        """
        try:
            trajectory, previous, context = data["trajectory"], data["previous"], data["direct_context"]
        except (KeyError, TypeError):
            raise ValueError("online poses: not a saved state") from None
        if not isinstance(trajectory, dict) or not isinstance(context, dict) or \
                (previous is not None and not isinstance(previous, dict)):
            raise ValueError("online poses: not a saved state")
        poses = cls(calib)
        poses.trajectory = OnlineTrajectory.from_dict(trajectory)
        if previous is not None:
            left = saved_array(previous.get("left"), np.uint8, (None, None, 3), "online.previous.left")
            right = saved_array(previous.get("right"), np.uint8, left.shape, "online.previous.right")
            disp = saved_array(previous.get("disparity"), np.float32, left.shape[:2], "online.previous.disparity")
            poses._prev = (left, right, disp)
        if not all(type(k) is int and isinstance(v, dict) for k, v in context.items()):
            raise ValueError("online poses: direct_context must map frames to dicts")
        poses._direct_context = {k: dict(v) for k, v in context.items()}
        return poses

    def fallbacks(self) -> list[dict[str, Any]]:
        """The failed estimates so far, JSON-ready, without the redundant ``"ok": false``."""
        return [jsonable({k: v for k, v in f.items() if k != "ok"}) for f in self.trajectory.failures]

    def direct_frames(self) -> list[dict[str, Any]]:
        """The frames whose motion came from the direct alignment (PnP failed), JSON-ready:
        ``{"frame", "pnp_reason", "frame_size" ([W, H] px), "disparity_valid" (the share of the
        previous frame's pixels with a disparity)}``."""
        return [jsonable({**f, **self._direct_context.get(int(f["frame"]), {})}) for f in self.trajectory.direct_frames]


#: below this share of pixels with a disparity, sparse disparity is why PnP lifted too few corners
_SPARSE_DISPARITY = 0.5
#: frames narrower than this (px) hold few corners for the tracker (VOConfig's defaults suit 320-1280 px)
_SMALL_FRAME_PX = 320


def _direct_causes(direct: Sequence[Mapping[str, Any]]) -> list[str]:
    """What made PnP fail on the frames of ``direct`` (entries of :meth:`OnlinePoses.direct_frames`),
    as sentences: frames too small for the tracker, sparse disparity (SGBM's, mostly), both or
    neither (then the PnP reason the warning quotes says it: a bare wall, moving objects). Entries
    that do not say their frame size and disparity (a run recorded before they did) give none."""
    sizes = [d["frame_size"] for d in direct if isinstance(d.get("frame_size"), list) and len(d["frame_size"]) == 2]
    valid = [float(d["disparity_valid"]) for d in direct
             if isinstance(d.get("disparity_valid"), (int, float)) and not isinstance(d.get("disparity_valid"), bool)]
    causes = []
    if sizes and int(sizes[0][0]) < _SMALL_FRAME_PX:
        w, h = (int(v) for v in sizes[0])
        causes.append(f"The frames ({w}x{h} px) are too small to track enough corners (the estimate suits frames "
                      f"{_SMALL_FRAME_PX}-1280 px wide; a --scale below 1 makes them smaller)")
    if valid and float(np.median(valid)) < _SPARSE_DISPARITY:
        causes.append(f"The disparity is sparse (valid on {100 * float(np.median(valid)):.0f} % of the pixels of those "
                      "frames, the median): with --method sgbm, a --max-disp that fits the scene gives more")
    return causes


def direct_pose_warnings(direct: Sequence[Mapping[str, Any]], n_frames: int) -> list[str]:
    """``--poses auto``: when the direct alignment gave the motion of most frames (PnP failed on
    them), say so and why (:func:`_direct_causes`), as those poses are the less accurate ones; else
    nothing."""
    estimated = n_frames - 1
    if estimated < 2 or len(direct) * 2 <= estimated:
        return []
    reasons = [re.sub(r"\d+(\.\d+)?", "N", str(d.get("pnp_reason", ""))) for d in direct]
    common = max(set(reasons), key=reasons.count)
    example = next(str(d.get("pnp_reason", "")) for d, r in zip(direct, reasons) if r == common)
    return [f"--poses auto: the motion of {len(direct)} of {estimated} frames came from the direct alignment, as "
            f"tracked features failed (most often: {example}); such poses are less accurate"
            + "".join(f". {cause}" for cause in _direct_causes(direct))]
