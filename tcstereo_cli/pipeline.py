"""Run a stereo method over a whole sequence: frames in, disparity/depth/point clouds/video out.

:func:`run_sequence` streams the two views frame by frame (memory does not grow
with the sequence length), optionally resizes them (``scale``; the calibration
is rescaled with :meth:`StereoCalibration.scaled`), calls the method once per
frame with that frame's pose, and writes into ``out_dir``::

    disp/000012.png (.npy, .pfm)   disparity of input frame 12 at the processed size
    depth/000012.npy, .png         depth in metres / uint16 millimetres   (depth=True)
    ply/000012.ply                 coloured points of the valid pixels    (ply=True; in the camera's
                                   frame, or with ply_frame="world" in the poses' world)
    rgb/000012.png                 the left frame the outputs belong to, as processed (rgb=True:
                                   rectified and resized), so that depth/ and rgb/ pair up
    disparity.mp4                  left frame beside the colourised disparity (video=True)
    run.json                       what was run, on what, with which versions; per frame its input images and time
    report.md                      the same for people: inputs, method, speed, disparity range

Before the method sees the first frame a run processes, the check of
:mod:`~tcstereo_cli.geometry.row_check` matches features between its two views as the method sees
them (rectified, resized; they are only read, so no disparity changes): rows that do not line up (a
calibration of other cameras, a transposed ``R``) or views that look swapped are warned about, and
``run.json`` records the figures as ``"row_check": {"frame", "matches", "median_offset_px",
"negative_share"}`` (:class:`~tcstereo_cli.geometry.row_check.RowCheck`: the input frame, the matches,
the median ``|y_right - y_left|`` in processed pixels, the share of matches with ``x_left - x_right``
below -1 px; ``null`` figures without matches). A resumed run keeps the record (and its warnings) of
the run it continues. An unrectified rig whose rectified views lie partly outside its cameras' images
(:func:`~tcstereo_cli.geometry.rectify.coverage_warnings`), or that was calibrated at another frame size
and is scaled to these frames, is warned about before the first frame.

Robustness: every file is written atomically, and ``run.json`` is rewritten
(atomically) as frames finish, with the list of finished frames and
``"complete": false`` (every 2 s at most, and less often once the file is large; see
:class:`~tcstereo_cli.run_folder.RunJsonUpdates`), and on an error or Ctrl-C, wherever it lands (in the
last rewrite of the record too: the frames, the video and the interruption are recorded, and a
``report.md`` there is rewritten to say the run is incomplete); it becomes ``true`` only after
the video and ``report.md``. A ``report.md`` that stands beside the record (a ``--resume``'s) is rewritten
with it, as one set, as the run starts and as its files change (an earlier video removed, the pose files
written), so that a report never says the run is complete, or lists a file, where its record does not (a
killed run's included); a report that cannot be rendered on the error path leaves the record alone to say
why the run stopped, with a warning that says so. An interrupted run therefore leaves whole files only
and says how far it got.
The files of the frame it was writing, which its record does not list, are taken back (no frame is left
half written, ``disp/`` without ``depth/``); a run (not a ``--resume``) that ends before it finished a
frame takes back the rest of what it wrote too (its ``run.json``, the subfolders and the ``out_dir`` it
made, once empty: :class:`~tcstereo_cli.run_folder.FirstFrameCleanup`), so that the command, corrected,
runs again. While the run holds ``out_dir`` (its :class:`~tcstereo_cli.run_folder.FolderLock`), the
folder is kept (:func:`~tcstereo_cli.io.atomic.kept_folder`): every write into it checks first that it is
still the folder locked (its device and inode), and none makes it again, so that a folder removed or
replaced while the run goes on (``rm -rf OUT``; another run's new ``OUT``) stops the run with
:class:`OutputError` (``the output folder OUT was removed while the run wrote into it; ...``), writing
and taking back nothing more there.

Resume (``resume=True``): the settings recorded in ``run.json`` must match the
new ones (inputs, frame range, scale, calibration, poses, method, options,
output formats), else :class:`InputError` naming every option that differs as it is typed, with both
values where they are short (``--resume: OUT/run.json was made with other options: --block-size 5
then 7, --depth (off then, on now); ...``: :func:`~tcstereo_cli.resume_settings.option_differences`); an
option spelled otherwise but resolved alike is the same (:func:`~tcstereo_cli.resume_settings.as_recorded`): ``max_disp`` given at
the default it takes anyway, a method option given at its default (``--iters 5``), or at what ``auto``
chose (``--device cpu`` where ``auto`` chose the CPU: the method's description records each resolved
value), ``--net-scale`` at a factor that gives the run's frames the network input ``auto`` gave them
(``settings.method.network_size``), the disparity formats in another order (``npy,png`` continues a
``png,npy`` run). The resumed run keeps the settings as the run it continues records them (its options
as its first run gave them), so that a complete run resumed so writes nothing. ``settings.outputs.video``
records whether a video was asked for (by this call or the run it continues); a resume may change it.
The inputs' files must be those the run started on:
``settings.inputs.<view>.fingerprint`` (:func:`~tcstereo_cli.resume_settings.input_fingerprint`: a video's or bag's size and
modification time, an image sequence's digest of its frame files' names, sizes and modification
times) refuses an input replaced since, naming the first frame file modified since where one was
(a run recorded without it is not compared on it). But a run that stops on a frame not done whose file it
cannot read (one that does not decode: the fault names it) records that frame's files as they are then,
``"unread_frame": {"frame", "left": {"file", "size", "mtime_ns"}, "right": ...}``
(:func:`~tcstereo_cli.resume_settings.unread_frame`), and its error says to repair or replace the file
and resume: the method saw neither view of that frame, so a ``--resume`` takes those files changed where
nothing else did (:func:`~tcstereo_cli.resume_settings.repaired_frame`: with their size and modification
time then in place of their own, the fingerprint is the one on record), records the fingerprint now and
says so to ``warn``. Finished frames are not written
again, if each of their files is whole (:func:`~tcstereo_cli.run_folder.frame_is_whole`: the disparity
in every format, depth, cloud and left frame the settings call for): a frame that lost one since is
redone. For a *temporal* method the state after a frame depends on every earlier frame, so the run
saves what its frame loop carries from frame to frame as its *resume point*, ``.resume_state.pt``
(:mod:`~tcstereo_cli.resume_point`): the method's state (through its ``save_state``, the network's
tensors), with ``--poses auto`` the trajectory and the previous frame's images and disparity, the
pose file's check and its verdict, the largest disparity written to PNG. It is saved after a rewrite
of ``run.json`` (so that its frame is on record) at most every 10 s and for under 2 % of the run's time
(:class:`~tcstereo_cli.resume_point.ResumePointSaves`), and whenever the run stops (Ctrl-C, SIGTERM, an
error), of the last frame it finished; a run that completes removes it, and so does ``--overwrite``. A
save that fails as the run goes (a full disk, no permission) does not stop the run: it is warned of once
(in ``run.json``'s warnings too), no save is tried again until the run stops, and the file keeps the
point it held (written atomically). A resume whose point fits the run (of its settings, the same
tcstereo and format version, after a frame on record whose frames before it are all whole:
:meth:`~tcstereo_cli.resume_point.ResumePoint.fits`) restores it, binding the network's state to the
network built now (its ``load_state``, which checks the weights' hash and options the state records,
then the state's shapes and values) only then, and goes on at the frame after it,
replaying only the frames recorded after it: the resumed outputs are the files an uninterrupted run
writes. Without one (none saved yet, a frame before it redone, a method that cannot save its state)
the method is **replayed from the first frame** without writing anything, which is exact for a
deterministic method at the cost of one method step per finished frame; a point that is damaged, of
another version or of other settings, or whose contents do not restore (a network state of other
shapes than the network makes on the run's frames, NaN values: a file made by hand) is said so to
``warn`` (not recorded in ``run.json``: the run's files do not depend on it). A per-frame method
(``temporal = False``, e.g. SGBM) skips the finished frames.

Poses estimated online (``auto_poses=True``, ``--poses auto``): for every
frame after the first, :class:`~tcstereo_cli.geometry.visual_odometry.VisualOdometry`
estimates ``T_cur_prev`` from the previous processed left image, the method's
own disparity for it and the current left image (all at the processed size,
with the rescaled calibration; the current right image serves the direct
alignment tried when feature tracking fails, and the frames it rescued are listed
in ``run.json`` as ``"poses": {"direct": [...]}``); :class:`~tcstereo_cli.geometry.visual_odometry.OnlineTrajectory`
chains it into ``T_world_cam``, which the method gets exactly like a pose read
from a file. A failed estimate restarts the method's stream at that frame
(a fresh state: single-frame mode, nothing warped from the frame before) with
the pose the trajectory writes for it (the last motion repeated); the next
frame's motion is measured from this one, so it is temporal again. Each
fallback is recorded in ``run.json`` (``"poses": {"source": "auto",
"fallbacks": [...]}``), and in its frame's record as for a frame the method fell back on
itself (``"info": {"fallback": true, "temporal": false, ...}``, temporal methods), with
``"pose_restart": true`` saying why; the time of each estimate is the per-frame
``"pose_ms"``, and the trajectory (one pose per processed frame) is written
at the end to ``poses_tum.txt`` and ``poses_kitti.txt`` (atomically, as one set: neither is written
when either is refused; TUM timestamps are the frames' own: a video's index / frame rate, the times in
the names of images named by time or a bag's stamps, else index / 10). The estimate needs every
earlier disparity, so with auto poses *every* method, temporal or not, goes on from the resume
point (which holds the trajectory and the previous frame) or, without one, is replayed from the
first frame on resume; the resumed trajectory and outputs are those of an uninterrupted run.

Without ``resume`` the run needs an ``out_dir`` that holds none of the names above. A
folder that holds an earlier run (its ``run.json``, which says ``"tool": "tcstereo"``) is refused
unless ``overwrite``, which first removes that run's outputs (the files its record says it wrote, and
the video and pose files its settings say it may have written before recording them:
``settings.outputs.video``, ``--poses auto``; nothing else; a record that does not say is refused), and
warns of the other files it leaves there, in its frame folders too (the first six named, all counted:
:func:`~tcstereo_cli.run_folder.others_left`; a cloud ``tcstereo fuse`` made of the earlier run no longer
matches); a folder that holds
those names without a run (a dataset's ground truth ``disp/``, another tool's ``run.json``) is refused, so a run never
writes over a dataset or mixes its frames with another run's; so is a folder that is, or lies in, another
run's frame folder (``-o OTHER/disp``). Other files are left alone. The folder is
checked before the method is built (a refused folder is left as it is) and again once the run holds its
:class:`~tcstereo_cli.run_folder.FolderLock`: a run started beside this one may have claimed it meanwhile.
``--overwrite`` removes the earlier ``run.json`` last, so that an interrupted removal leaves a run it
takes again.

A pose file that :class:`~tcstereo_cli.geometry.pose_check.PoseFileCheck` finds contradicting the
images (read world-to-camera, of another recording, in other units) is not used from its first
disagreeing frame on: those frames run single-frame, as without poses (a fresh method state and no pose
each frame; their records say ``"pose_dropped": true`` and, for temporal methods, ``"info": {"fallback":
true, "temporal": false}``). A frame whose motion disagrees while the check goes on runs from a fresh
state with its pose (``"pose_doubted": true``, the same ``info``), so that when a later pair agrees and
clears the file (the first pose alone was wrong) the frame after it is temporal again; when the file is
dropped, the doubted frames' records become ``pose_dropped``. ``run.json`` records ``"poses": {"source": "file", "dropped_from": N, "warning":
...}`` (a resumed run keeps that decision), and the warning says so. The point clouds of
``ply_frame="world"`` still take the file's poses, the only world the run has, and the warning says
that too. ``settings.poses`` holds the file's ``sha256``, so ``--resume`` refuses a file that changed
(a run recorded without it is not compared on it).

The preview video gets one colour range for the whole sequence (robust
percentiles of all disparities), so it is rendered at the end from the written
disparity files; a resumed run renders the same video. A resumed run that writes a frame removes
the earlier video first, as it no longer shows every frame: with ``video=False`` (``--no-video``)
none replaces it, and a warning says so. One that writes none keeps the earlier video on record
(``run.json`` ``video``, which ``tcstereo export-video`` writing the run's own ``disparity.mp4``
also records) and its record, as it still shows every frame; it renders one where none is on
record, or where ``colormap`` names another colour map than the kept video's. A resume of a
complete run that has nothing to do (no frame, pose file or video to write, ``report.md`` there)
writes nothing: ``run.json`` (its times and versions) and ``report.md`` stay as they are.
"""

from __future__ import annotations

import json
import math
import platform
import statistics
import time
from collections.abc import Callable, Collection, Iterator, Sequence
from dataclasses import asdict, dataclass, field, replace
from importlib import metadata
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from tcstereo_cli import __version__
from tcstereo_cli.errors import InputError, OutputError
from tcstereo_cli.geometry.camera import StereoCalibration, depth_from_disparity, unproject
from tcstereo_cli.geometry.pose import invert_pose, make_pose, transform_points
from tcstereo_cli.geometry.rectify import Rectification, StereoRig, coverage_warnings, rectify_rig
from tcstereo_cli.geometry.row_check import RowCheck, measure_rows, row_warnings
from tcstereo_cli.geometry.pose_check import PoseFileCheck
from tcstereo_cli.geometry.visual_odometry import VisualOdometry
from tcstereo_cli.calibration_fit import calibration_for_size, calibration_warnings, doffs_fault
from tcstereo_cli.io.atomic import check_kept_folders, kept_folder
from tcstereo_cli.io.calib import CalibrationFacts, calibration_facts, named_note
from tcstereo_cli.io.disparity import (
    DISPARITY_FORMATS, kitti_png_clip_warning, write_depth, write_disparity, write_ply, write_png,
)
from tcstereo_cli.io.file_hash import file_sha256
from tcstereo_cli.io.frames import (
    FrameSource, MixedPairs, SampleRange, holds_both_views, iter_pairs, open_stereo, rectified_source,
)
from tcstereo_cli.io.json_values import jsonable
from tcstereo_cli.io.poses import Trajectory
from tcstereo_cli.io.rosbag import bag_views, is_bag
from tcstereo_cli.io.video import ffmpeg_exe
from tcstereo_cli.methods.registry import StereoMethod, create_method
from tcstereo_cli.preview_video import ProgressCallback, VideoResult, render_disparity_video, source_fps
from tcstereo_cli.resize import FRAME_SIDE_PX, resize_image, scaled_size
from tcstereo_cli.resume_point import (
    FrameMark, ResumePoint, ResumePointSaves, read_resume_point, record_sha256, remove_resume_point, settings_sha256,
)
from tcstereo_cli.resume_settings import (
    FRESH, as_recorded, changed_input_message, comparable_settings, input_fingerprint, max_disp_of, option_differences,
    repaired_frame, unread_frame,
)
from tcstereo_cli.run_folder import (
    RESUME_POINT, RUN_TOOL, VIDEO_FILE, FirstFrameCleanup, FolderLock, ReportNotRendered, RunJsonUpdates,
    claim_out_dir, differences, disp_file, frame_files, frame_is_whole, frame_stem, others_left, prepare_out_dir,
    read_run_json, remove_earlier_run, remove_stale_temporaries, temporaries, time_before, utc_now,
)
from tcstereo_cli.run_poses import (
    OnlinePoses, direct_pose_warnings, frame_poses, pose_time_warnings,
)
from tcstereo_cli.run_report import REPORT_MD, RUN_JSON, disparity_stats
from tcstereo_cli.wording import inflect, plural

__all__ = ["PLY_FRAMES", "RunConfig", "RunResult", "empty_frame_warnings", "input_fingerprint", "ply_grid_step",
           "run_sequence", "sample_warnings", "software_versions"]


PLY_MAX_POINTS = 100_000  # by default a regular pixel grid keeps a point cloud about this small
PLY_FRAMES = ("camera", "world")


@dataclass
class RunConfig:
    """Everything :func:`run_sequence` needs.

    Attributes:
        left, right: video file, image folder or glob of each view; with ``stereo_layout``
            ``sbs`` or ``tb``, ``left`` holds both views and ``right`` is None.
        stereo_layout: ``pair`` (two sources), ``sbs`` (both views side by side in each
            frame, left view on the left) or ``tb`` (left view on top).
        topics: the image topics of a ROS bag ``left`` (``(left, right)``, or one with ``sbs`` /
            ``tb``); None: the bag's own (:func:`~tcstereo_cli.io.frames.open_stereo`). The topics
            read and their message counts are recorded as ``settings.inputs.bag``.
        bit_depth: the depth of 16-bit samples (``--bit-depth``); None: read off frame 0
            (:func:`~tcstereo_cli.io.frames.share_sample_range`). Recorded as
            ``settings.inputs.bit_depth`` (None for 8-bit frames).
        out_dir: output folder (created).
        calib: calibration of the *input* frames, or ``None`` (then no poses,
            depth or point clouds). A :class:`StereoRig` (unrectified cameras) has the
            frames rectified first (``geometry/rectify.py``): the outputs are then in the
            rectified left view, and poses in and out stay the physical left camera's.
        calib_source: where ``calib`` came from (file path or ``"flags"``), for run.json.
        calib_facts: what that file says beside the calibration (its disparity offset, the frame
            size it was made for, notes), as read with it
            (:func:`~tcstereo_cli.io.calib.read_calibration_file`, so that the run reads the file
            once); None: the run reads them from ``calib_source``.
        trajectory: poses (``T_world_cam``) read from ``poses_path``
            (:func:`~tcstereo_cli.io.poses.read_poses`, as ``tcstereo run --poses FILE`` reads them), or
            ``None``: the poses the run uses.
        poses_path, pose_format: the pose file ``trajectory`` was read from and its format, recorded in
            run.json (``settings.poses``, whose ``sha256`` a ``resume`` checks); the run does not read
            the file, so a ``poses_path`` without ``trajectory`` is refused (it would run single-frame).
        auto_poses: estimate the poses online from the stream (``--poses auto``);
            needs ``calib``, excludes ``trajectory``.
        method: registry name (default ``sgbm``, which needs no weights; ``tcstereo run`` takes
            :func:`~tcstereo_cli.methods.registry.default_method`, the network when its weights
            are installed); method_options: its keyword options.
        start, end, stride: frames ``range(start, end, stride)`` of the input
            (``end`` exclusive, ``None`` = all).
        scale: resize factor of the frames (``> 0``).
        max_disp: largest disparity, pixels of the *input* frames (scaled with
            ``scale``); passed to methods that take ``max_disp``.
        formats: disparity files to write, subset of ``("png", "npy", "pfm")``.
        depth, ply, video: optional outputs; rgb: also the processed left frames (``rgb/``).
        ply_frame: ``camera`` (each point cloud in its frame's left camera coordinates) or
            ``world`` (in the world frame of the poses, as written to or read from the pose
            files, so the clouds of all frames overlay; needs poses).
        ply_step: a point cloud holds every ``ply_step``-th row and column's valid pixels
            (1: all); None: the smallest step that keeps it near :data:`PLY_MAX_POINTS` pixels
            (:func:`ply_grid_step`).
        colormap: colour map of the preview video; None: ``turbo`` for a video rendered, and a
            resume keeps an earlier video of any colour map (a name other than the kept video's
            renders it again in that one).
        resume: continue the run recorded in ``out_dir/run.json``.
        overwrite: replace the run recorded in ``out_dir/run.json`` (its outputs are
            removed first); without it (or ``resume``) ``out_dir`` must hold no run outputs.
    """

    left: Path
    right: Path | None
    out_dir: Path
    stereo_layout: str = "pair"
    topics: tuple[str, ...] | None = None
    bit_depth: int | None = None
    calib: StereoCalibration | StereoRig | None = None
    calib_source: str | None = None
    calib_facts: CalibrationFacts | None = None
    trajectory: Trajectory | None = None
    poses_path: Path | None = None
    pose_format: str | None = None
    auto_poses: bool = False
    method: str = "sgbm"
    method_options: dict[str, Any] = field(default_factory=dict)
    start: int = 0
    end: int | None = None
    stride: int = 1
    scale: float = 1.0
    max_disp: float | None = None
    formats: tuple[str, ...] = ("png",)
    depth: bool = False
    ply: bool = False
    ply_frame: str = "camera"
    ply_step: int | None = None
    rgb: bool = False
    video: bool = True
    colormap: str | None = None
    resume: bool = False
    overwrite: bool = False

    def __post_init__(self) -> None:
        # paths may be given as strings, as everywhere else in the library
        for name in ("left", "right", "out_dir", "poses_path"):
            value = getattr(self, name)
            if isinstance(value, str):
                setattr(self, name, Path(value))
        if self.poses_path is not None and self.trajectory is None:
            raise ValueError(f"RunConfig.poses_path {self.poses_path} is only recorded in run.json, and trajectory is "
                             f"None: the run would use no poses; pass trajectory=read_poses({str(self.poses_path)!r}) "
                             "too (tcstereo_cli.io.poses.read_poses)")
        self.formats = tuple(dict.fromkeys(self.formats))  # a format given twice is written once


@dataclass
class RunResult:
    """Outcome of :func:`run_sequence`.

    Attributes:
        out_dir, run_json, report: output folder, its run.json and its report.md.
        indices: input frame indices of the run (all of them, resumed or not).
        written: indices whose outputs this call wrote (fewer on resume).
        ms_per_frame: method time per frame of the run, milliseconds, index order.
        video: the preview, or ``None``.
        video_kept: ``video`` is the earlier one, kept (a resume that wrote no frame), not rendered now.
        unchanged: a resume of a complete run with nothing to do: no file was written (``run.json``
            and ``report.md`` are the earlier run's).
        pose_ms_per_frame: with auto poses, the pose-estimation time per frame,
            milliseconds, index order (the first frame's is ~0: nothing to estimate);
            empty otherwise.
        pose_fallbacks: with auto poses, the frames whose estimate failed and that restarted
            the stream (``{"frame", "reason", "n_matches", "n_lifted", "n_inliers",
            "reprojection_rmse_px", "pose"}``, ``"pose"`` saying how the written pose was made).
        pose_direct: with auto poses, the frames whose motion came from the direct alignment
            because PnP failed (``{"frame", "pnp_reason"}``); they stayed temporal.
        pose_files: with auto poses, the written ``poses_tum.txt`` and ``poses_kitti.txt``.
        size: ``(H, W)`` of the processed frames and the outputs (after ``scale``).
        network_size: ``(H, W)`` the method resizes the frames to for its network
            (``TCStereoMethod.network_size``), or ``None`` for a method without one.
        rectified: the calibration of the outputs when the run rectified its frames (an
            unrectified rig was given), else ``None``.
        bag: for a ROS bag input, the topics read and their message counts
            (:func:`~tcstereo_cli.io.rosbag.bag_views`), else ``None``.
    """

    out_dir: Path
    run_json: Path
    report: Path
    indices: list[int]
    written: list[int]
    ms_per_frame: list[float]
    video: VideoResult | None
    pose_ms_per_frame: list[float] = field(default_factory=list)
    pose_fallbacks: list[dict[str, Any]] = field(default_factory=list)
    pose_direct: list[dict[str, Any]] = field(default_factory=list)
    pose_files: tuple[Path, Path] | None = None
    size: tuple[int, int] | None = None
    network_size: tuple[int, int] | None = None
    rectified: StereoCalibration | None = None
    bag: dict[str, list[Any]] | None = None
    video_kept: bool = False
    unchanged: bool = False

    @property
    def median_ms(self) -> float:
        return float(statistics.median(self.ms_per_frame)) if self.ms_per_frame else 0.0


def software_versions() -> dict[str, str | None]:
    """Versions of Python, tcstereo, numpy, OpenCV, torch and rosbags (the optional ROS bag reader;
    None when not installed). Neither torch nor rosbags is imported."""

    def installed(name: str) -> str | None:
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return None

    return {
        "tcstereo": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "opencv": cv2.__version__,
        "torch": installed("torch"),
        "rosbags": installed("rosbags"),
    }


def sample_warnings(samples: SampleRange | None, after: bool = False) -> list[str]:
    """What to say about how 16-bit frames are scaled: before the run, a depth under 16 bits that
    the first frame used chose (or the first after it that shows the scene, when it is black), or 16 bits
    chosen so for a frame whose samples all fit in 14 (a 14-bit camera's, which ``auto`` does not
    tell from a dim 16-bit frame: ``--bit-depth 14`` is suggested); ``after`` it, the images that held
    samples above the range (each counted once, though the preview video reads the left frames again)."""
    if samples is None:
        return []
    if not after:
        if not samples.auto:
            return []
        if samples.bits == 16:  # auto does not pick 14 bits: a dim 16-bit frame would pass for 14-bit data
            if samples.peak >= 1 << 14:
                return []
            return [f"the 16-bit frames' largest sample in {samples.reference}, the frame that set their range, is "
                    f"{samples.peak}, which fits in 14 bits: taken as 16-bit data (65535 is white), they come out "
                    "4 times darker than as 14-bit data; if the camera stores 14-bit samples, rerun with --bit-depth "
                    "14 (--bit-depth auto picks 8, 10, 12 or 16 bits)"]
        return [f"the 16-bit frames' largest sample in {samples.reference}, the frame that set their range, is "
                f"{samples.peak}: "
                f"taken as {samples.bits}-bit data, {samples.white} is white (--bit-depth 16 keeps the full range)"]
    if not samples.clipped:
        return []
    return [f"{plural(samples.clipped, 'image')}, the first {samples.first_clipped}, "
            f"{inflect(samples.clipped, 'holds', 'hold')} samples above the {samples.bits}-bit range (white "
            f"{samples.white}), set to white; rerun with --bit-depth 16"]


def _calibration_warnings(config: RunConfig, calib: StereoCalibration | None, in_size: tuple[int, int]) -> list[str]:
    """:func:`~tcstereo_cli.calibration_fit.calibration_warnings` of the run's calibration for frames
    of ``in_size`` (``(H, W)``), naming its file: of a rig, its left camera's raw intrinsics and the
    length of ``T`` (the rectified principal point moves with the rectification's turn: a correct
    rig turned 10 deg was said to be "for another image size"), else ``calib``."""
    if isinstance(config.calib, StereoRig):
        rig = config.calib.scaled_to(in_size)
        K = rig.K1
        calib = StereoCalibration(fx=float(K[0, 0]), fy=float(K[1, 1]), cx=float(K[0, 2]), cy=float(K[1, 2]),
                                  baseline_m=float(np.linalg.norm(rig.T)))
    return [] if calib is None else [_from_file(config.calib_source, t) for t in calibration_warnings(calib, in_size)]


def _from_file(source: str | None, text: str) -> str:
    """``text`` (a message about the calibration) prefixed with the file it came from, when known (a
    calibration given as ``--fx ... --baseline``, source ``"flags"``, came from none)."""
    return f"{source}: {text}" if source and source != "flags" else text


def _rig_file_notes(source: str | None, facts: CalibrationFacts) -> list[str]:
    """The notes of the rig's file (``facts.notes``), naming it by ``source`` as :func:`_from_file`
    names it in the rig's other messages (:func:`~tcstereo_cli.io.calib.named_note`), so that one
    file reads as one in a run's warnings; "the calibration file" where no source is known."""
    return [named_note(source or "the calibration file", note) for note in facts.notes]


def _rig_size_notes(rig: StereoRig, size_hw: tuple[int, int]) -> list[str]:
    """What to say when ``rig`` was calibrated at another frame size than ``size_hw`` ``(H, W)`` and is
    scaled to it (:meth:`~tcstereo_cli.geometry.rectify.StereoRig.scaled_to`), worded as
    :func:`~tcstereo_cli.calibration_fit.calibration_for_size` words it for a rectified calibration."""
    if rig.image_size is None or rig.scaled_to(size_hw) is rig:
        return []
    (cw, ch), (h, w) = rig.image_size, size_hw
    return [f"the calibration is for {cw}x{ch} frames; it is scaled to these {w}x{h} ones"]


def _input_calibration(config: RunConfig, facts: CalibrationFacts, size_hw: tuple[int, int]
                       ) -> tuple[Rectification | None, StereoCalibration | None, list[str]]:
    """The calibration of the input frames, of ``size_hw`` ``(H, W)`` before ``--scale``:
    ``(rectification, calibration, notes)``. A rig (:class:`~tcstereo_cli.geometry.rectify.StereoRig`)
    is rectified for them, and the calibration is the rectified one; a calibration of rectified views
    is fitted to them (:func:`~tcstereo_cli.calibration_fit.calibration_for_size`: one for frames of
    another size is scaled), without a rectification; no calibration gives ``(None, None, [])``.
    ``notes``: what to warn of, naming the calibration file (``config.calib_source``): the rig's file,
    scaling and coverage, or the fit's.

    Raises:
        InputError: a rig that cannot be rectified for these frames (swapped cameras, another aspect
            ratio), or a calibration file of frames of another aspect ratio, naming the file.
    """
    rect = None
    size_notes: list[str] = []
    if isinstance(config.calib, StereoRig):
        try:
            rect = rectify_rig(config.calib, size_hw)
        except InputError as err:  # the rig's faults (swapped cameras, another aspect ratio) name its file
            raise InputError(_from_file(config.calib_source, str(err))) from None
        rig_notes = (*_rig_size_notes(config.calib, size_hw), *coverage_warnings(rect))
        size_notes = [*_rig_file_notes(config.calib_source, facts),
                      *(_from_file(config.calib_source, text) for text in rig_notes)]
    calib_in = config.calib if rect is None else rect.calibration
    if rect is None and calib_in is not None:
        calib_in, size_notes = calibration_for_size(calib_in, config.calib_source, size_hw, facts)
    return rect, calib_in, size_notes


def _row_check(index: int, left: np.ndarray, right: np.ndarray) -> dict[str, Any]:
    """run.json's ``row_check`` of input frame ``index`` (its ``[H, W, 3]`` views as the method sees
    them, or as read where ``--scale`` enlarges them, in whose pixels the offsets then are):
    ``{"frame": index, **figures}``, the figures of
    :func:`~tcstereo_cli.geometry.row_check.measure_rows`."""
    return {"frame": index, **measure_rows(left, right).to_dict()}


def _row_check_warnings(record: dict[str, Any] | None, rectified: bool) -> list[str]:
    """:func:`~tcstereo_cli.geometry.row_check.row_warnings` of a ``row_check`` record (:func:`_row_check`;
    none for None) of views rectified with a rig (``rectified``) or read as they are."""
    return [] if record is None else row_warnings(RowCheck.from_dict(record), int(record["frame"]), rectified)


def _say(doc: dict[str, Any], warn: Callable[[str], None] | None, messages: list[str]) -> None:
    """Record ``messages`` in run.json's warnings (``doc["warnings"]``) and pass each to ``warn``."""
    for message in messages:
        doc["warnings"].append(message)
        if warn is not None:
            warn(message)


def _check_frame_size(size: tuple[int, int], in_size: tuple[int, int], scale: float) -> None:
    """Refuse processed frames outside :data:`FRAME_SIDE_PX` (``size``, ``in_size``: ``(H, W)``)."""
    (h, w), (lo_w, lo_h), hi = size, FRAME_SIDE_PX[0], FRAME_SIDE_PX[1]
    if w < lo_w or h < lo_h or max(h, w) > hi:
        given = "" if scale == 1 else (f" (--scale {scale:g} of {in_size[1]}x{in_size[0]}; "
                                       "it is a factor, 0.5 = half size)")
        raise InputError(f"frames are {w}x{h} px{given}; the methods take {lo_w}x{lo_h} px up to {hi} px a side")


#: what the RuntimeErrors of a failed allocation say: torch's on a GPU ("CUDA out of memory"), and
#: its CPU allocator's on Linux and on Windows
_OUT_OF_MEMORY = ("out of memory", "can't allocate memory", "not enough memory")


def _method_step(method: StereoMethod, name: str, index: int, size: tuple[int, int], args: tuple[Any, ...]) -> Any:
    """``method.step(*args)`` for input frame ``index``, with the faults of the libraries under it
    (OpenCV's, memory) as one-line :class:`InputError` naming the frame."""
    where = f"frame {index}: {name} on {size[1]}x{size[0]} frames"
    try:
        return method.step(*args)
    except cv2.error as err:
        raise InputError(f"{where} failed ({str(err).strip().splitlines()[-1]})") from None
    except (MemoryError, RuntimeError) as err:  # torch.OutOfMemoryError is a RuntimeError
        if isinstance(err, RuntimeError) and not any(text in str(err) for text in _OUT_OF_MEMORY):
            raise
        knob = "--net-scale" if hasattr(method, "net_scale") else "--scale"  # the network's input size, or the frames'
        raise InputError(f"{where} ran out of memory; a smaller {knob} needs less") from None


def _pose_use_warnings(method: StereoMethod, config: RunConfig) -> list[str]:
    """What to say when poses are given to a method that runs every frame on its own (SGBM,
    ``--single-frame``): it does not use them; what they are still for."""
    if getattr(method, "temporal", True) or not (config.auto_poses or config.trajectory is not None):
        return []
    if config.method != "tcstereo":
        how = config.method
    elif config.method_options.get("single_frame"):
        how = "--single-frame"
    else:  # a network built without the temporal path (the RAFT-Stereo baseline, an ablation)
        preset = (method.describe().get("weights") or {}).get("preset") if hasattr(method, "describe") else None
        how = f"the {preset} network" if preset else "this network"
    if config.auto_poses:
        return [f"{how} runs every frame on its own and does not use poses: --poses auto only estimates the camera "
                "motion, written to poses_tum.txt and poses_kitti.txt"]
    worlds = " (they place the point clouds of --ply-frame world)" if config.ply and config.ply_frame == "world" else ""
    return [f"{how} runs every frame on its own and does not use the poses of the pose file{worlds}"]


def _search_warnings(method: StereoMethod, config: RunConfig, size: tuple[int, int]) -> list[str]:
    """What the method says about the disparities it searches on frames of ``size`` ``(H, W)``
    when they are not those of ``--max-disp`` (an optional ``search_warnings(size_hw, asked)``
    of the method, :meth:`~tcstereo_cli.methods.sgbm.SGBMMethod.search_warnings`)."""
    if not hasattr(method, "search_warnings"):
        return []
    asked = "the default --max-disp" if config.max_disp is None else f"--max-disp {config.max_disp:g}"
    asked += "" if config.scale == 1 else f" at --scale {config.scale:g}"
    return list(method.search_warnings(size, asked))


def _calibration_facts(config: RunConfig) -> CalibrationFacts:
    """What the calibration file says beside the calibration: ``config.calib_facts``, or, for a caller
    that gave none, what ``config.calib_source`` says (nothing for flags)."""
    if config.calib_facts is not None:
        return config.calib_facts
    if config.calib_source is None or config.calib_source == "flags":
        return CalibrationFacts()
    return calibration_facts(config.calib_source, config.left)  # the frames' KITTI folder picks the pair


def conflicting_options(resume: bool, overwrite: bool, ply: bool, ply_frame: str, ply_step: int | None,
                        has_poses: bool) -> str | None:
    """What to say of the first of a run's options that contradict each other or would do nothing
    (``--resume`` with ``--overwrite``; ``--ply-frame world`` or ``--ply-step`` without ``--ply``; world
    clouds without poses), in one line; None when none do. ``tcstereo run`` refuses it as a usage error
    before reading any input, :func:`run_sequence` as an :class:`InputError`."""
    if resume and overwrite:
        return "--resume continues the run in -o and --overwrite replaces it; pass one of them"
    if ply_frame != "camera" and not ply:
        return f"--ply-frame {ply_frame} is for point clouds; pass --ply as well"
    if ply_step is not None and not ply:
        return f"--ply-step {ply_step} is for point clouds; pass --ply as well"
    if ply and ply_frame == "world" and not has_poses:
        return "--ply-frame world needs poses; pass --poses FILE or --poses auto"
    return None


def _check_config(config: RunConfig, facts: CalibrationFacts) -> None:
    """Refuse options that contradict each other or the calibration (``facts``, its file's)."""
    if config.video:  # found missing or too old before any frame is run, not when the video is written
        ffmpeg_exe()
    if config.ply_frame not in PLY_FRAMES:
        raise InputError(f"--ply-frame: expected one of {', '.join(PLY_FRAMES)}, got {config.ply_frame!r}")
    conflict = conflicting_options(config.resume, config.overwrite, config.ply, config.ply_frame, config.ply_step,
                                   config.trajectory is not None or config.auto_poses)
    if conflict is not None:
        raise InputError(conflict)
    if config.start < 0:
        raise InputError(f"--start must be >= 0, got {config.start}")
    if config.stride < 1:
        raise InputError(f"--stride must be >= 1, got {config.stride}")
    if config.end is not None and config.end <= config.start:
        raise InputError(f"--end ({config.end}) must be greater than --start ({config.start})")
    if not (math.isfinite(config.scale) and config.scale > 0):
        raise InputError(f"--scale must be a positive number, got {config.scale}")
    if config.max_disp is not None and not config.max_disp > 0:
        raise InputError(f"--max-disp must be positive, got {config.max_disp}")
    unknown = [f for f in config.formats if f not in DISPARITY_FORMATS]
    if unknown or not config.formats:
        raise InputError(f"--format: expected some of {','.join(DISPARITY_FORMATS)}, got {','.join(config.formats) or 'nothing'}")
    if config.auto_poses and config.trajectory is not None:
        raise InputError("--poses auto estimates the poses; it cannot be combined with a pose file")
    if config.trajectory is not None and config.calib is None:
        raise InputError(f"{config.poses_path or 'poses'}: poses given without calibration; pass --calib or "
                         "--fx/--fy/--cx/--cy/--baseline")
    if config.calib is None and (config.auto_poses or config.depth or config.ply):
        flag = "--poses auto" if config.auto_poses else "--depth" if config.depth else "--ply"
        bag = f" (the bag's camera_info: --calib {config.left})" if is_bag(config.left) else ""
        raise InputError(f"{flag} needs a calibration; pass --calib{bag} or --fx/--fy/--cx/--cy/--baseline")
    if config.ply_step is not None and config.ply_step < 1:
        raise ValueError(f"RunConfig.ply_step must be at least 1, got {config.ply_step}")
    offset = facts.disparity_offset
    needs_depth = [flag for flag, used in (("--depth", config.depth), ("--ply", config.ply),
                                           ("--poses", config.trajectory is not None or config.auto_poses)) if used]
    if offset and needs_depth:
        raise InputError(doffs_fault(config.calib_source, offset, f"{', '.join(needs_depth)} here would get wrong; "
                                     "the disparity alone comes out right without them"))


def _pose_settings(config: RunConfig, from_file: bool) -> dict[str, Any] | None:
    """The ``settings.poses`` entry of run.json: the pose file, or the online estimator's options."""
    if config.auto_poses:
        return {"source": "auto", "estimator": asdict(VisualOdometry().config)}
    if not from_file:
        return None
    return {
        "path": None if config.poses_path is None else str(Path(config.poses_path).resolve()),
        "format": config.pose_format,
        "count": len(config.trajectory) if config.trajectory is not None else None,
        "sha256": None if config.poses_path is None or not Path(config.poses_path).is_file()
        else file_sha256(config.poses_path),
    }




def _source_settings(source: FrameSource) -> dict[str, Any]:
    """run.json's ``settings.inputs.left`` or ``.right``: the view's path, frame count, size and
    fingerprint (:func:`~tcstereo_cli.resume_settings.input_fingerprint`)."""
    return {"path": str(Path(source.path).resolve()), "frames": len(source), "size": list(source.size),
            "fingerprint": input_fingerprint(source)}


def _run_settings(config: RunConfig, left: FrameSource, right: FrameSource, bag: dict[str, list[Any]] | None,
                  both_views: bool, samples: SampleRange | None, stop: int, indices: list[int], size: tuple[int, int],
                  calib: StereoCalibration | None, rect: Rectification | None, has_poses: bool,
                  options: dict[str, Any], method: StereoMethod, network_size: tuple[int, int] | None) -> dict[str, Any]:
    """run.json's ``settings`` of this call, which a ``--resume`` compares with those on record: the
    views (``left``, ``right``, read from a ``bag``, or both from ``config.left`` where ``both_views``;
    16-bit ``samples``), the frames (``indices``, up to ``stop``), the processed ``size``, the
    calibration (``calib``, as scaled; ``rect``, a rig's rectification), the poses (a pose file where
    ``has_poses``), the method (its ``options``, its description, whether it is temporal, its
    ``network_size``) and the outputs."""
    settings: dict[str, Any] = {
        "inputs": {"left": _source_settings(left), "right": _source_settings(right),
                   "stereo_layout": config.stereo_layout, "bag": bag,
                   "both_views_from": str(Path(config.left).resolve()) if both_views else None,
                   "bit_depth": None if samples is None else samples.bits},
        "frames": {"start": config.start, "end": stop, "stride": config.stride, "count": len(indices)},
        "scale": config.scale,
        "size": list(size),
        "calibration": None if calib is None else calib.to_dict(),
        "calibration_input": None if config.calib is None else config.calib.to_dict(),
        "calibration_source": jsonable(config.calib_source, resolve_paths=True),
        "rectification": None if rect is None else rect.to_dict(),
        "poses": _pose_settings(config, has_poses),
        "max_disp": config.max_disp,
        "method": {"name": config.method, "options": jsonable(options, resolve_paths=True)},
        "outputs": {"formats": list(config.formats), "depth": config.depth, "ply": config.ply,
                    "ply_frame": config.ply_frame, "rgb": config.rgb,
                    "ply_step": ply_grid_step(size, config.ply_step) if config.ply else None,
                    "video": config.video},
    }
    settings["method"]["description"] = jsonable(method.describe(), resolve_paths=True)
    settings["method"]["temporal"] = bool(getattr(method, "temporal", True))  # report.md reads it
    settings["method"]["network_size"] = None if network_size is None else list(network_size)
    return settings


def _method_options(config: RunConfig) -> dict[str, Any]:
    """The method's options with ``max_disp`` converted to processed pixels (the default the method
    declares, :func:`~tcstereo_cli.resume_settings.max_disp_of`, too when ``scale`` is not 1)."""
    options = dict(config.method_options)
    # given to a method that takes none, create_method refuses it as every option the method does not take
    max_disp = max_disp_of(config.method, config.max_disp)
    if max_disp is not None and (config.max_disp is not None or config.scale != 1):
        options["max_disp"] = max_disp * config.scale
    return options


def ply_grid_step(size_hw: tuple[int, int], step: int | None = None) -> int:
    """The pixel step of a frame's point cloud: ``step`` when given, else the smallest that keeps
    a frame of ``size_hw`` ``(H, W)`` to about :data:`PLY_MAX_POINTS` pixels (1 up to 100,000
    pixels, 2 at 640x480 and up to 400,000, 4 at 1280x720)."""
    h, w = size_hw
    return step if step is not None else max(1, math.ceil(math.sqrt(h * w / PLY_MAX_POINTS)))


def _ply_points(
    disp: np.ndarray, rgb: np.ndarray, calib: StereoCalibration, step: int
) -> tuple[np.ndarray, np.ndarray]:
    """``(points [N, 3] float32 metres, colours [N, 3] uint8)`` of the valid pixels of every
    ``step``-th row and column."""
    depth = depth_from_disparity(disp, calib)
    pts = unproject(depth, calib.K)[::step, ::step]
    cols = rgb[::step, ::step]
    valid = depth[::step, ::step] > 0
    return pts[valid].astype(np.float32), np.ascontiguousarray(cols[valid])


def _write_frame(config: RunConfig, calib: StereoCalibration | None, index: int, disp: np.ndarray, rgb: np.ndarray,
                 T_world_points: np.ndarray | None = None) -> None:
    """Write one frame's outputs; ``T_world_points`` ``[4, 4]`` moves its point cloud out of the
    camera's coordinates (``ply_frame="world"``)."""
    out = config.out_dir
    write_disparity(frame_stem(out, "disp", index), disp, config.formats)
    if config.depth and calib is not None:
        write_depth(frame_stem(out, "depth", index), depth_from_disparity(disp, calib))
    if config.rgb:
        write_png(frame_stem(out, "rgb", index).with_suffix(".png"), rgb)
    if config.ply and calib is not None:
        pts, cols = _ply_points(disp, rgb, calib, ply_grid_step(disp.shape, config.ply_step))
        if T_world_points is not None:
            pts = transform_points(T_world_points, pts).astype(np.float32)
        write_ply(frame_stem(out, "ply", index).with_suffix(".ply"), pts, cols)


def _frame_files(config: RunConfig, calib: StereoCalibration | None, index: int) -> list[Path]:
    """The files :func:`_write_frame` writes for frame ``index`` (depth and clouds need ``calib``)."""
    has_calib = calib is not None
    return frame_files(config.out_dir, index, config.formats, config.depth and has_calib, config.ply and has_calib,
                       config.rgb)


def _frame_list(indices: list[int], chosen: list[int], most: int = 6) -> str:
    """``chosen`` (a subset of ``indices``, in order) as runs of consecutive processed frames:
    ``"0-3"``, ``"2, 5-7"``; past ``most`` runs the rest is ``...``."""
    where = {i: k for k, i in enumerate(indices)}
    runs: list[list[int]] = []
    for i in chosen:
        if runs and where[i] == where[runs[-1][-1]] + 1:
            runs[-1].append(i)
        else:
            runs.append([i])
    text = [str(r[0]) if len(r) == 1 else f"{r[0]}-{r[-1]}" for r in runs[:most]]
    return ", ".join(text + (["..."] if len(runs) > most else []))


def empty_frame_warnings(indices: list[int], per_frame: dict[int, dict[str, Any]]) -> list[str]:
    """What to say after a run whose frames (``per_frame`` records of ``indices``) include some
    without a valid disparity at all (``valid_pct`` 0 in their ``disparity`` statistics)."""
    empty = [i for i in indices if (per_frame.get(i, {}).get("disparity") or {}).get("valid_pct") == 0]
    if not empty:
        return []
    which = (f"{inflect(len(empty), 'frame')} {_frame_list(indices, empty)} of {len(indices)} "
             f"{inflect(len(empty), 'has', 'have')}")
    return [f"{which} no valid disparity: the method matched no pixel (are the views swapped, or the frames too "
            "narrow for the disparities searched?)"]


def _drop_pose_file(doubt: str, first: int, world_clouds: bool) -> dict[str, Any]:
    """run.json's ``poses`` record once the pose file's check (``doubt``, its warning) found the file
    contradicting the images, from its first disagreeing pair on, whose later frame is input frame
    ``first``: ``{"source": "file", "dropped_from": first, "warning": doubt and what follows}``."""
    clouds = (" (the point clouds of --ply-frame world still take the file's poses, the only world the run "
              "has: they may not overlay)") if world_clouds else ""
    return {"source": "file", "dropped_from": first,
            "warning": f"{doubt} The file's poses are not used from frame {first} on: they would warp the "
                       f"previous frame by the wrong motion, so these frames run single-frame, as without "
                       f"poses{clouds}"}


def _record_drop(doc: dict[str, Any], per_frame: dict[int, dict[str, Any]], dropped: dict[str, Any],
                 warn: Callable[[str], None] | None) -> None:
    """Record in run.json (``doc``) that the pose file is not used from ``dropped["dropped_from"]`` on
    (``dropped``, :func:`_drop_pose_file`, becomes its ``poses``), say its warning, and mark the frames
    on record from then on (``per_frame``: those the check doubted) ``pose_dropped``, as a ``--resume``
    takes them: without the file's poses."""
    doc["poses"] = dropped
    _say(doc, warn, [dropped["warning"]])
    for k, record in per_frame.items():
        if k >= int(dropped["dropped_from"]):
            record.pop("pose_doubted", None)
            record["pose_dropped"] = True


def _pose_file_use(index: int, record: dict[str, Any], dropped: dict[str, Any] | None,
                   pose_check: PoseFileCheck | None, temporal: bool) -> tuple[bool, bool]:
    """How input frame ``index`` (``record``, its run.json record, or ``{}``) takes the pose file's pose:
    ``(pose_dropped, pose_doubted)``. Dropped: without it, once the file is found wrong (``dropped``,
    :func:`_drop_pose_file`) or where its record says so. Doubted (a ``temporal`` method only: a
    per-frame one has no state to lose): while the check is in doubt (``pose_check.doubted_from``),
    from a fresh state (nothing warped by the doubted motion) but with its pose, which the next frame
    warps from if the check then clears the file (pose 0 alone wrong: frame 2 temporal)."""
    pose_dropped = (dropped is not None and index >= int(dropped["dropped_from"])
                    or bool(record.get("pose_dropped")))
    pose_doubted = temporal and not pose_dropped and (
        pose_check is not None and pose_check.doubted_from is not None
        or bool(record.get("pose_doubted")))
    return pose_dropped, pose_doubted


def _new_record(out_dir: Path, settings: dict[str, Any], previous: dict[str, Any] | None,
                row_check: dict[str, Any] | None, warnings: list[str]) -> dict[str, Any]:
    """run.json as the run into ``out_dir`` starts (``"complete": false``), of ``settings``, with the
    ``warnings`` said so far. A resumed run's (``previous``, the record it continues) keeps its start
    time, its ``row_check`` (else measured on the first frame processed) and its video while that shows
    the frames on record (:func:`_earlier_video`)."""
    return {
        "tool": RUN_TOOL,
        "complete": False,
        "settings": settings,
        "row_check": row_check,
        "versions": software_versions(),
        "timing": {
            "started": (previous or {}).get("timing", {}).get("started") or utc_now(),
            "updated": None,
            "finished": None,
        },
        "frames_done": [],  # both filled by RunJsonUpdates.write
        "per_frame": [],
        "video": _earlier_video(out_dir, previous),
        "error": None,
        "warnings": warnings,
    }


def _earlier_video(out_dir: Path, previous: dict[str, Any] | None) -> dict[str, Any] | None:
    """The ``video`` record of the run a ``--resume`` continues (``previous``, its run.json), while its
    file is there: it stays the run's until a frame is written anew (:func:`_remove_stale_video`) or
    the video is rendered again. None for a new run."""
    video = (previous or {}).get("video")
    return video if isinstance(video, dict) and (out_dir / VIDEO_FILE).is_file() else None


def _kept_video(config: RunConfig, record: dict[str, Any] | None) -> VideoResult | None:
    """The earlier video of a resumed run that writes no frame (``record``, its ``run.json`` ``video``,
    from :func:`_earlier_video`; ``tcstereo export-video`` records one too) as a :class:`VideoResult`,
    when it stays the run's video: no frame is written anew, so it still shows them all, and
    ``config.colormap`` is None or its own colour map. None: no video on record, a record that does
    not say its frames and range (one edited by hand), or another colour map asked for, so that the
    run renders its video."""
    if record is None or config.colormap not in (None, record.get("colormap")):
        return None
    frames, span = record.get("frames"), record.get("range")
    if not isinstance(frames, int) or isinstance(frames, bool) or not isinstance(span, list) or len(span) != 2:
        return None
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in span):
        return None
    return VideoResult(config.out_dir / VIDEO_FILE, frames, float(span[0]), float(span[1]))


def _left_beside_warnings(out_dir: Path, inputs: Sequence[str | Path | None]) -> list[str]:
    """What to say when ``--overwrite`` removed the earlier run in ``out_dir`` and other files stay
    there or in its frame folders (:func:`~tcstereo_cli.run_folder.others_left`, less the run's
    ``inputs``, which may lie in its folder), the first six named and all counted, so that a folder of
    thousands says it in one line: one made from that run (``tcstereo fuse RUN -o RUN/scene.ply``, an
    exported video, an eval report) no longer matches the run now written."""
    given = {Path(item).resolve() for item in inputs if item is not None and str(item) != "-"}
    names = [name for name in others_left(out_dir) if (out_dir / name).resolve() not in given]
    if not names:
        return []
    shown = ", ".join(names[:6]) + (", ..." if len(names) > 6 else "")
    return [f"--overwrite removed the earlier run's files from {out_dir}, and left {plural(len(names), 'other name')} "
            f"there that it did not write ({shown}): remove any made from that run (a fused cloud, an exported "
            "video, an eval report), which the new run's files do not match"]


def _rewrite_record(updates: RunJsonUpdates, doc: dict[str, Any], per_frame: dict[int, dict[str, Any]]) -> None:
    """Rewrite the run's record now (``updates.write``), and with it, as one set, the ``report.md``
    beside it where there is one: at the run's start and when the run's files change (an earlier
    video removed, the pose files written), so that a report never says other than its record (a
    ``--resume`` of a complete run said complete beside a record saying incomplete until the run's
    end, and a killed one kept it so)."""
    updates.write(doc, per_frame, report=(updates.path.parent / REPORT_MD).is_file())


def _remove_stale_video(config: RunConfig, doc: dict[str, Any], warn: Callable[[str], None] | None) -> None:
    """Remove the earlier video of a resumed run (``doc["video"]``), as the frame about to be written
    makes it stale; without ``config.video`` (``--no-video``) no new one replaces it, and a warning says so."""
    frames = doc["video"].get("frames")
    (config.out_dir / VIDEO_FILE).unlink(missing_ok=True)
    doc["video"] = None
    if not config.video:
        shown = f" of {plural(frames, 'frame')}" if isinstance(frames, int) else ""
        _say(doc, warn, [f"removed the earlier {config.out_dir / VIDEO_FILE}{shown}: the frames written now are not "
                         "in it (--no-video); a --resume without --no-video renders it again"])


def _frame_info(info: dict[str, Any], restarted: bool) -> dict[str, Any]:
    """A frame's ``info`` in run.json: the method's own, JSON-ready. A frame of a temporal method that
    ran from a fresh state because its pose estimate failed (``--poses auto``) or because the pose
    file was found contradicting the images, or was in doubt (``restarted`` for all three), is marked
    as one the method fell back on itself (TC-Stereo's warped state covering too little):
    ``"fallback": true, "temporal": false``; its record's ``pose_restart``, ``pose_dropped`` or
    ``pose_doubted`` says why."""
    found = jsonable(info, resolve_paths=True)
    return {**found, "temporal": False, "fallback": True} if restarted else found


def _saves_its_state(method: StereoMethod) -> bool:
    """Whether a resume point can hold what ``method`` carries from frame to frame: a per-frame
    method carries nothing, a temporal one needs ``save_state`` and ``load_state``
    (:class:`~tcstereo_cli.methods.registry.StereoMethod`)."""
    return not getattr(method, "temporal", True) or (hasattr(method, "save_state") and hasattr(method, "load_state"))


def _frame_mark(index: int, position: int, record: dict[str, Any], state: Any, online: OnlinePoses | None,
                pose_check: PoseFileCheck | None, dropped: dict[str, Any] | None,
                png_peak: tuple[float, int], samples: SampleRange | None) -> FrameMark:
    """What the frame loop carries after input frame ``index`` (at ``position`` among the run's frames,
    recorded as ``record``), held without a copy until a resume point is saved of it."""
    return FrameMark(frame=index, position=position, record_sha256=record_sha256(record), state=state,
                     online=None if online is None else online.mark(),
                     pose_check=None if pose_check is None else pose_check.to_dict(), dropped=dropped,
                     png_peak=png_peak, samples=None if samples is None else samples.mark())


def _resume_point(mark: FrameMark, method: StereoMethod, online: OnlinePoses | None,
                  settings_digest: str, samples: SampleRange | None) -> ResumePoint:
    """The resume point of the frame of ``mark``, of a run of settings ``settings_digest``
    (:func:`~tcstereo_cli.resume_point.settings_sha256`): the method's state as its ``save_state``
    gives it (none for a per-frame method), ``online`` (the run's, whose mark ``mark`` holds) as it
    stood then, and the 16-bit ``samples`` range's images clipped by then."""
    temporal = getattr(method, "temporal", True)
    return ResumePoint(frame=mark.frame, position=mark.position, settings_sha256=settings_digest,
                       record_sha256=mark.record_sha256,
                       method=method.save_state(mark.state) if temporal else None,  # type: ignore[attr-defined]
                       online=None if online is None or mark.online is None else online.to_dict(mark.online),
                       pose_check=mark.pose_check, dropped=mark.dropped, png_peak=mark.png_peak,
                       samples=None if samples is None or mark.samples is None else samples.seen_at(mark.samples))


@dataclass(frozen=True)
class _Restored:
    """The frame loop's state as a resume point restored it: the point, the method's state, the online
    poses (``--poses auto``) and the pose file's check (None where the run has none)."""

    point: ResumePoint
    state: Any
    online: OnlinePoses | None
    pose_check: PoseFileCheck | None


def _restored(path: Path, settings_digests: Collection[str], method: StereoMethod, calib: StereoCalibration | None,
              online_used: bool, check_used: bool, dropped: dict[str, Any] | None, indices: list[int],
              per_frame: dict[int, dict[str, Any]], warn: Callable[[str], None] | None,
              samples: SampleRange | None, network_size: tuple[int, int] | None = None) -> _Restored | None:
    """The loop's state from the resume point at ``path`` when it continues this run: of its settings
    (one of ``settings_digests``, :func:`~tcstereo_cli.resume_point.settings_sha256` of the settings
    on record and of this call's, which ``--resume`` found the same), after a frame on record whose
    frames before are all whole (:meth:`~tcstereo_cli.resume_point.ResumePoint.fits`), with the pose
    file's fate (``dropped``, as the run's record says) decided alike. Only then is the method's state
    bound to ``method``'s network (its ``load_state``, which checks the network the state records and,
    for the network, its tensors' shapes and values), and a state of a network that saw images of
    another size than ``network_size`` (``StreamState.image_size``; the run's network input) refused.
    None otherwise: the run replays from its first frame. A file that is no point of this run
    (damaged, cut short, of another version or other settings, a state the method refuses, contents that
    fail to restore in any other way: the TypeError, KeyError, IndexError, OverflowError or torch's
    RuntimeError of values a hand-made file holds) is said so to ``warn``; a point that a frame lost before it makes stale, or none
    at all, is not worth a word. KeyboardInterrupt and SystemExit pass."""
    point, why = read_resume_point(path)
    if point is not None and point.settings_sha256 not in settings_digests:
        point, why = None, "it was saved by a run of other settings"
    if point is not None and point.fits(indices, per_frame) and point.dropped == dropped:
        try:
            temporal = getattr(method, "temporal", True)
            state = method.load_state(point.method) if temporal else method.init_state()  # type: ignore[attr-defined]
            seen = getattr(state, "image_size", None)  # the network's input on the frames before (StreamState)
            if network_size is not None and seen is not None and tuple(seen) != tuple(network_size):
                raise InputError(f"its state is of a network that saw {seen[1]}x{seen[0]} images; this run's sees "
                                 f"{network_size[1]}x{network_size[0]}")
            online = OnlinePoses.from_dict(calib, point.online) if online_used and calib is not None else None
            check = PoseFileCheck.from_dict(calib, point.pose_check) if check_used and calib is not None else None
            if samples is not None and point.samples is not None:  # last: nothing after it can fail
                samples.add_seen(point.samples)  # the frames before the point are not read again
            return _Restored(point, state, online, check)
        except ValueError as err:  # InputError too: a state the method refuses
            why = str(err)
        except Exception as err:  # noqa: BLE001 - whatever restoring odd values raised: the replay is exact
            why = f"it cannot be restored: {type(err).__name__}: {' '.join(str(err).split())}"
    if why and warn is not None:
        warn(f"the resume point {path} is not used ({why}): the finished frames are replayed from frame "
             f"{indices[0]} to rebuild the state the run carries")
    return None


def _save_resume_point(points: ResumePointSaves, mark: FrameMark, method: StereoMethod, online: OnlinePoses | None,
                       settings_digest: str, samples: SampleRange | None, doc: dict[str, Any],
                       warn: Callable[[str], None] | None, *, at_stop: bool = False) -> None:
    """Save the resume point of the frame of ``mark`` (:func:`_resume_point`) into ``points``' file.

    As the run goes, only when a save is due (:meth:`~tcstereo_cli.resume_point.ResumePointSaves.due`).
    A save that fails then (a full disk, no permission) does not stop the run, as a frame's files would:
    the point only spares a ``--resume`` the replay. It is said once (``warn`` and run.json's warnings),
    and no save is tried again as the run goes; the file keeps the point it held.

    When the run stops (``at_stop``), at once unless the file holds that frame's point already, and
    quietly: the fault that stopped the run matters more than one saving the point.

    Raises:
        OutputError: as the run goes, the output folder was removed or replaced meanwhile.
    """
    if at_stop:
        if points.saved != mark.frame:
            try:
                points.save(_resume_point(mark, method, online, settings_digest, samples))
            except Exception:  # noqa: BLE001 - the original fault (a full disk, a GPU lost) matters more
                pass
        return
    if not points.due():
        return
    fault = points.try_save(_resume_point(mark, method, online, settings_digest, samples))
    if fault is not None:
        _say(doc, warn, [f"the resume point was not saved ({fault}); the run goes on without saving one again: a "
                         "--resume after it stops goes on from the last point saved, if any, or replays the "
                         "finished frames"])


def _record_frame(doc: dict[str, Any], per_frame: dict[int, dict[str, Any]], index: int,
                  raw_views: tuple[FrameSource, FrameSource], frame_times: np.ndarray | None,
                  online: OnlinePoses | None, *, ms: float, info: dict[str, Any], disp: np.ndarray, restarted: bool,
                  pose_dropped: bool, pose_doubted: bool, pose_ms: float, pose_restart: bool) -> None:
    """Record input frame ``index``, just written, in ``per_frame`` (its run.json record: its input
    files as ``raw_views`` name them, the method's time ``ms`` and ``info`` (:func:`_frame_info`, with
    ``restarted``), the statistics of ``disp``, and how its pose was used), and with ``online`` poses
    (``--poses auto``, whose estimate took ``pose_ms`` and failed where ``pose_restart``) the run's
    fallbacks and direct frames in ``doc`` (:func:`_note_online_poses`)."""
    per_frame[index] = record = {"index": index, "input": [v.name(index) for v in raw_views], "ms": round(ms, 3),
                                 "info": _frame_info(info, restarted), "disparity": disparity_stats(disp)}
    if pose_dropped:  # the pose file contradicts the images: this frame ran without its pose
        record["pose_dropped"] = True
    elif pose_doubted:  # the file's motion to this frame disagreed: it ran from a fresh state
        record["pose_doubted"] = True
    if frame_times is not None:  # for poses matched by time, in eval as here
        record["t"] = round(float(frame_times[index]), 6)
    if (source_index := raw_views[0].input_index(index)) != index:  # views paired, frames left out
        record["left_input_index"] = source_index  # eval numbers ground truth by it
    if online is not None:
        record["pose_ms"] = round(pose_ms, 3)
        if pose_restart:  # the estimate failed: this frame ran from a fresh state
            record["pose_restart"] = True
        _note_online_poses(doc, online)


def _note_online_poses(doc: dict[str, Any], online: OnlinePoses) -> None:
    """Record in run.json's ``poses`` (``doc``) the frames whose pose estimate failed (``fallbacks``) and
    those the direct alignment rescued (``direct``), as ``online`` holds them now."""
    doc["poses"]["fallbacks"] = online.fallbacks()
    doc["poses"]["direct"] = online.direct_frames()


def _record_stop(err: BaseException, config: RunConfig, doc: dict[str, Any], per_frame: dict[int, dict[str, Any]],
                 updates: RunJsonUpdates, raw_views: tuple[FrameSource, FrameSource], unread: dict[str, Any],
                 warn: Callable[[str], None] | None) -> InputError | None:
    """Record in run.json (``doc``, with the frames done, ``per_frame``) that the run stopped on ``err``:
    ``"complete": false``, its ``error`` (``"interrupted"`` for Ctrl-C), and for a frame not done whose
    files could not be read (``unread``, :func:`_noting_unread`) those files as they are now
    (``"unread_frame"``), so that a ``--resume`` takes them repaired or replaced. Written with its
    report as one set where the record holds a frame or a report stands beside it, else, or where the
    report cannot be rendered (said to ``warn``), the record alone; a record that cannot be written
    stays as it was: the fault that stopped the run matters more.

    Returns:
        the :class:`InputError` to raise in place of ``err``, which says to repair the unread file and
        resume; None: ``err`` stands.
    """
    stopped: InputError | None = None
    if unread.get("fault") is err and unread["frame"] not in per_frame and (per_frame or config.resume):
        # a frame not done that could not be read, with the record kept: its files as they are now, so
        # that a --resume takes them repaired or replaced (resume_settings.repaired_frame)
        unread_files = unread_frame(raw_views, unread["frame"], str(err))
        if unread_files is not None:
            doc["unread_frame"] = unread_files
            resume = "--resume in place of --overwrite" if config.overwrite else "--resume"
            stopped = InputError(f"{err}; repair or replace the file, then the same command with {resume} "
                                 f"goes on from frame {unread['frame']}")
    doc["complete"], doc["timing"]["finished"] = False, None
    fault = stopped or err
    doc["error"] = "interrupted" if isinstance(err, KeyboardInterrupt) else " ".join(f"{type(fault).__name__}: {fault}".split())
    # the record stays once it holds a frame (and an earlier run's report said complete): the
    # report says what is done and why the run stopped, written with the record as one set (a
    # fault leaves both as they were); that failing, the record alone, smaller, keeps the frames
    # done for --resume (the report is then the one before the run, never one saying it is complete)
    with_report = bool(per_frame) or (config.out_dir / REPORT_MD).is_file()
    for report_too in dict.fromkeys((with_report, False)):
        try:
            updates.write(doc, per_frame, report=report_too)
            break
        except ReportNotRendered as unrendered:  # the record alone then, saying so
            if not isinstance(err, ReportNotRendered):  # else the fault that stopped the run says it
                _say(doc, warn, [f"{unrendered}; {RUN_JSON} alone records why the run stopped"])
        except OutputError:
            pass  # the original fault (e.g. a full disk) matters more
    return stopped


def _render_video(config: RunConfig, doc: dict[str, Any], left: FrameSource, indices: list[int],
                  progress: ProgressCallback | None) -> VideoResult:
    """Render the run's preview video (``disparity.mp4``: ``left``'s frames beside the disparities of
    ``indices`` as written, in one colour range) and record it as run.json's ``video`` (``doc``)."""
    files = {i: disp_file(config.out_dir, i, config.formats) for i in indices}
    video = render_disparity_video(
        files,
        config.out_dir / VIDEO_FILE,
        fps=source_fps(left, config.stride),
        left=left,
        colormap=config.colormap or "turbo",
        layout="side",
        progress=progress,
    )
    doc["video"] = {"path": VIDEO_FILE, "frames": video.n_frames, "range": [video.vmin, video.vmax],
                    "colormap": config.colormap or "turbo"}
    return video


def _closing_warnings(config: RunConfig, samples: SampleRange | None, mixed: MixedPairs, png_peak: tuple[float, int],
                      direct: list[dict[str, Any]] | None, indices: list[int],
                      per_frame: dict[int, dict[str, Any]]) -> list[str]:
    """What to say once the frames are done: 16-bit ``samples`` clipped (:func:`sample_warnings`), pairs
    of a grey and a colour frame (``mixed``), disparities past what a KITTI PNG holds (``png_peak``),
    the frames the direct alignment rescued (``direct``, with ``--poses auto``; None without), and
    frames without any valid disparity (:func:`empty_frame_warnings`)."""
    after = sample_warnings(samples, after=True)
    after += mixed.warnings()  # pairs of a grey and a colour frame the first one did not show
    clipped = kitti_png_clip_warning(*png_peak, config.out_dir / "disp")
    after += [clipped] if clipped is not None else []
    if direct is not None:
        after += direct_pose_warnings(direct, len(indices))
    after += empty_frame_warnings(indices, per_frame)
    return after


def _noting_unread(pairs: Iterator[tuple[int, np.ndarray, np.ndarray]], frames: range,
                   unread: dict[str, Any]) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
    """The ``pairs`` of the input ``frames`` (:func:`~tcstereo_cli.io.frames.iter_pairs`, in their order),
    noting in ``unread`` the frame being read and the fault (``{"frame": i, "fault": err}``) when reading
    it raises :class:`InputError` (a file that cannot be decoded): a frame the method never saw, whose
    files a ``--resume`` may take repaired (:func:`~tcstereo_cli.resume_settings.unread_frame`)."""
    for i in frames:
        try:
            pair = next(pairs)
        except StopIteration:
            return
        except InputError as err:
            unread.update(frame=i, fault=err)
            raise
        yield pair


def _checked_disparity(disp: Any, size_hw: tuple[int, int], method: str, index: int) -> np.ndarray:
    d = np.asarray(disp)
    if d.shape != size_hw:
        raise ValueError(f"method {method!r} returned disparity of shape {list(d.shape)} for frame {index}, expected {list(size_hw)}")
    d = d.astype(np.float32, copy=False)
    return np.where(np.isfinite(d) & (d > 0), d, np.float32(0))


def _check_resume(previous: dict[str, Any], settings: dict[str, Any], raw_views: tuple[FrameSource, FrameSource],
                  run_json: Path, warn: Callable[[str], None] | None) -> None:
    """Refuse a ``--resume`` that does not continue ``previous`` (the record at ``run_json``): settings
    other than this call's ``settings`` (as recorded), or inputs that changed since, by their
    fingerprints or by a frame on record now read from other files (``raw_views``, the views before
    rectification, name them). The file of the frame the run stopped on, unread, repaired since is
    taken, and said to ``warn``.

    Raises:
        InputError: the options that differ, or the input that changed.
    """
    diffs = differences(previous["settings"], comparable_settings(previous["settings"], settings))
    # the file of the frame the run stopped on, unread, repaired since: no finished frame used it
    diffs, repaired = repaired_frame(diffs, previous, raw_views, run_json)
    # an input that changed is named as one wherever its difference lies (a frame added to a folder
    # differs in the frame count, and the frame range, before the folder's fingerprint)
    changed = changed_input_message(diffs, settings, previous["settings"], raw_views, run_json,
                                    previous.get("unread_frame"))
    if diffs and changed is None:
        raise InputError(f"--resume: {run_json} was made with other options: "
                         f"{', '.join(option_differences(previous['settings'], settings, diffs))}; give the "
                         f"same options, or {FRESH}")
    for rec in previous.get("per_frame", []):  # frames that are other files say more than the inputs' fingerprints
        i = int(rec["index"])
        now = [v.name(i) for v in raw_views] if i < len(raw_views[0]) else None
        if "input" in rec and rec["input"] != now:  # the same count of frames, but other files
            raise InputError(f"--resume: frame {i} of {run_json} was made from {' and '.join(rec['input'])}, "
                             f"which the inputs now give as {' and '.join(now or ['nothing'])}: they "
                             f"changed; {FRESH}")
    if changed is not None:
        raise InputError(changed)
    if repaired is not None and warn is not None:  # not recorded: the run's files do not depend on it
        warn(repaired)


def _frames_that_stand(config: RunConfig, records: list[dict[str, Any]], indices: list[int], size: tuple[int, int],
                       has_calib: bool) -> dict[int, dict[str, Any]]:
    """The frames on record (``records``, the resumed run's ``per_frame``) that a ``--resume`` keeps,
    by input frame: those among this run's ``indices`` whose files are all there and whole
    (:func:`~tcstereo_cli.run_folder.frame_is_whole`, at the processed ``size``; depth and clouds only
    with a calibration, ``has_calib``, as :func:`_frame_files`). The others are run again."""
    wanted = set(indices)  # each record found in constant time, not by a search of the list: resumes stay linear
    standing: dict[int, dict[str, Any]] = {}
    for rec in records:
        i = int(rec["index"])
        if i in wanted and frame_is_whole(config.out_dir, i, config.formats, size, config.depth and has_calib,
                                           config.ply and has_calib, config.rgb):
            standing[i] = rec
    return standing


def run_sequence(
    config: RunConfig, progress: ProgressCallback | None = None, warn: Callable[[str], None] | None = None
) -> RunResult:
    """Run ``config.method`` over the sequence and write the outputs (see the module docstring).

    Args:
        config: what to run.
        progress: called as ``progress(phase, done, total)`` after each frame.
        warn: called with each warning (the views' own, such as a video's decoding errors;
            :func:`sample_warnings`, :func:`~tcstereo_cli.run_poses.pose_time_warnings`,
            :func:`~tcstereo_cli.calibration_fit.calibration_warnings`, a rig's scaling and
            :func:`~tcstereo_cli.geometry.rectify.coverage_warnings`, the method's on the
            disparities it searches, e.g. :meth:`~tcstereo_cli.methods.sgbm.SGBMMethod.search_warnings`)
            before the first frame, with the rows of the first frame's views
            (:func:`~tcstereo_cli.geometry.row_check.row_warnings`) before the method sees it, with a pose
            file's doubts as they arise, and with frames clipped by the range of 16-bit samples and
            frames without any valid disparity (:func:`empty_frame_warnings`) after the last; the
            warnings are also recorded in ``run.json["warnings"]``, but for that of a resume point a
            ``--resume`` cannot use (damaged, of another version or other settings), said as it starts.
    Returns:
        :class:`RunResult`.
    Raises:
        InputError: inconsistent inputs (frame counts or sizes, poses, calibration,
            options, a ``--resume`` that does not match the recorded run).
        OutputError: the output folder or a file cannot be written.
        KeyboardInterrupt: passed on after run.json records the interruption.
    """
    facts = _calibration_facts(config)
    _check_config(config, facts)
    left, right = open_stereo(config.left, config.right, config.stereo_layout, config.end, config.topics,
                              config.bit_depth, config.start, scale=config.scale)
    samples = left.samples or right.samples  # one range for both views, None for 8-bit frames
    bag = bag_views(left, right)
    container = config.right is None and holds_both_views(config.left)  # views paired by time from LEFT
    raw_views = left, right  # frame names of the inputs, before rectification
    frame_times = left.timestamps  # [N] seconds, or None
    rect, calib_in, size_notes = _input_calibration(config, facts, left.size)
    if rect is not None:
        left, right = rectified_source(left, rect, "left"), rectified_source(right, rect, "right")
    n_input = min(len(left), len(right))
    if config.start >= n_input:
        raise InputError(f"--start {config.start} is past the last frame ({n_input - 1}) of {left.path}")
    stop = n_input if config.end is None else min(config.end, n_input)
    indices = list(range(config.start, stop, config.stride))
    poses = frame_poses(config.trajectory, str(config.poses_path or "poses"), left, indices)
    if poses is not None and rect is not None:
        poses = rect.rectified_poses(poses)  # the network's camera is the rectified one
    in_size = left.size
    size = scaled_size(in_size, config.scale)
    _check_frame_size(size, in_size, config.scale)
    if config.ply_step is not None and config.ply_step > min(size):
        raise InputError(f"--ply-step {config.ply_step} is larger than the {size[1]}x{size[0]} frames: a cloud "
                         "would hold one pixel or none")
    calib = None
    if calib_in is not None:
        calib = calib_in.scaled(size[1] / in_size[1], size[0] / in_size[0])
    options = _method_options(config)
    inputs = (config.left, config.right, config.poses_path, config.calib_source)
    claim_out_dir(config.out_dir, inputs, config.resume, config.overwrite)  # a folder refused is left as it is
    if config.resume:  # nothing to resume: refused before a folder is made (read again under the lock)
        read_run_json(config.out_dir / RUN_JSON)
    # Built before the output folder is made: bad method options or weights leave nothing behind, nor
    # does a frame size the method cannot take (network_size raises for those).
    method: StereoMethod = create_method(config.method, **options)
    network_size = method.network_size(size) if hasattr(method, "network_size") else None
    created = prepare_out_dir(config.out_dir)
    # The lock is held while this run writes into the folder, and the folder is kept (every write into it
    # checks first that it is the folder locked, not one removed or made anew meanwhile, and no write makes
    # it again); the cleanup takes back what the run wrote that its record does not hold when it ends:
    # the frame it was writing, and before it finished a frame everything (a --resume keeps the record)
    # (the lock names this run as the folder's holder, so that a command refused says what holds it)
    with FolderLock(config.out_dir, command="tcstereo run") as lock, \
            kept_folder(config.out_dir, identity=lock.identity), \
            FirstFrameCleanup(config.out_dir, created, keep=config.resume) as cleanup:
        # Claimed again now that no other run can write here: a run started with this one may have
        # taken the folder (and finished) while the method was built.
        earlier = claim_out_dir(config.out_dir, inputs, config.resume, config.overwrite)
        # --overwrite: the earlier run's files go only once the new run can start; --resume: its temporaries
        left_beside: list[str] = []
        if earlier:
            remove_earlier_run(config.out_dir, earlier)
            left_beside = _left_beside_warnings(config.out_dir, inputs)
        if config.resume:
            remove_stale_temporaries(config.out_dir, temporaries(config.out_dir), lock, left_beside.append,
                                     "tcstereo run")
        settings = _run_settings(config, left, right, bag, container, samples, stop, indices, size, calib, rect,
                                 poses is not None, options, method, network_size)
        run_json = config.out_dir / RUN_JSON
        previous = read_run_json(run_json) if config.resume else None
        if previous is not None:  # what resolves as the run's record is kept as it spells it
            settings = as_recorded(previous["settings"], settings)

        per_frame: dict[int, dict[str, Any]] = {}  # the frames on record, by input frame
        if previous is not None:
            _check_resume(previous, settings, raw_views, run_json, warn)
            per_frame = _frames_that_stand(config, previous.get("per_frame", []), indices, size, calib is not None)
        rows_before = (previous or {}).get("row_check")  # a resumed run's, kept with its warnings
        doc = _new_record(config.out_dir, settings, previous, rows_before, [
            *dict.fromkeys([*left.warnings, *right.warnings]), *size_notes, *sample_warnings(samples),
            *pose_time_warnings(config.trajectory, left, indices), *_calibration_warnings(config, calib_in, in_size),
            *_search_warnings(method, config, size), *_pose_use_warnings(method, config),
            *_row_check_warnings(rows_before, rect is not None), *left_beside])
        for message in doc["warnings"] if warn is not None else ():
            warn(message)
        online = OnlinePoses(calib) if config.auto_poses and calib is not None else None
        # a pose file's first frames against the images: world-to-camera or w x y z poses are silent mistakes
        pose_check = PoseFileCheck(calib) if poses is not None and calib is not None else None
        # once the check finds the file contradicting the images, the later frames run without its poses
        dropped = (previous or {}).get("poses") if poses is not None else None  # a resumed run's decision
        if dropped is not None and pose_check is not None:
            pose_check.done = True
            _say(doc, warn, [dropped["warning"]])
            doc["poses"] = dropped
        png_peak = (0.0, -1)  # the largest disparity written to PNG, and its frame
        if online is not None:
            before = (previous or {}).get("poses") or {}
            doc["poses"] = {"source": "auto", "files": before.get("files"), "fallbacks": before.get("fallbacks", []),
                            "direct": before.get("direct", [])}
        updates = RunJsonUpdates(run_json, before=time_before(previous))  # with the time the run ran before
        todo = [i for i in indices if i not in per_frame]
        need_poses = online is not None and not doc["poses"]["files"]  # a resumed run had not written them yet
        # a resume that writes no frame keeps the earlier video on record (export-video's too): it shows them all
        kept = _kept_video(config, doc["video"]) if config.video and not todo else None
        # a complete run resumed with nothing to do: every file is right as it is, and none is written (the
        # settings are as recorded, options spelled otherwise but resolved alike too; a record made before
        # some settings existed is written anew, with them)
        unchanged = (previous is not None and previous.get("complete") is True and not todo and not need_poses
                     and (kept is not None or not config.video) and doc["video"] == previous.get("video")
                     and json.loads(json.dumps(settings)) == previous["settings"]
                     and (config.out_dir / REPORT_MD).is_file())
        if not unchanged:
            cleanup.wrote(run_json)
            _rewrite_record(updates, doc, per_frame)  # a resumed run's report says no more that it is complete

        # The poses' world for point clouds: that of the pose files. The method's poses are the
        # (rectified) camera's in that world, except auto poses of a rectified run, whose world is the
        # first rectified camera and whose files the first physical one (Rectification.camera_poses).
        cloud_world = None
        if config.ply and config.ply_frame == "world":
            turn = rect is not None and online is not None
            cloud_world = invert_pose(make_pose(rect.R1, np.zeros(3))) if turn else np.eye(4)
        temporal = bool(getattr(method, "temporal", True))
        # auto poses need every earlier disparity, so every method then replays from the first frame, or
        # goes on from the resume point that saved what the loop carries (the method's state, the poses')
        replay_all = temporal or online is not None
        points = ResumePointSaves(config.out_dir / RESUME_POINT) if replay_all and _saves_its_state(method) else None
        settings_digest = settings_sha256(settings)
        mark: FrameMark | None = None  # what the loop carried after the last frame it finished
        mixed = MixedPairs(*raw_views)  # the pairs of a grey and a colour frame read as two grey ones
        written: list[int] = []
        replayed = 0
        pose_files: tuple[Path, Path] | None = None
        writing: int | None = None  # the frame whose files are being written
        unread: dict[str, Any] = {}  # the frame whose files could not be read, and the fault (_noting_unread)
        try:
            if todo or need_poses:
                # replaying methods start at the first frame (rebuilding their state); others at the first missing one
                first = indices[0] if replay_all else todo[0]
                state = method.init_state()
                restored = None if points is None or previous is None else _restored(
                    config.out_dir / RESUME_POINT, {settings_sha256(previous["settings"]), settings_digest}, method,
                    calib, online is not None, pose_check is not None, dropped, indices, per_frame, warn, samples,
                    network_size)
                if restored is not None:  # the frames up to its frame are neither run nor replayed
                    state, online, pose_check = restored.state, restored.online, restored.pose_check
                    png_peak, points.saved = restored.point.png_peak, restored.point.frame  # type: ignore[union-attr]
                    # what the loop carries after the point's frame, as after a frame run: a pose file dropped
                    # at the next frame makes it anew (its record and the pose file's fate change)
                    mark = _frame_mark(restored.point.frame, restored.point.position, per_frame[restored.point.frame],
                                       state, online, pose_check, dropped, png_peak, samples)
                    after = restored.point.position + 1
                    first = indices[after] if after < len(indices) else stop
                to_replay = sum(1 for k in per_frame if k >= first) if replay_all else 0
                pairs = iter_pairs(left, right, first, stop, config.stride, mixed)  # each pair matched alike
                pairs = _noting_unread(pairs, range(first, stop, config.stride), unread)
                for position, (i, img_l, img_r) in enumerate(pairs, (first - indices[0]) // config.stride):
                    if not replay_all and i in per_frame:
                        continue
                    views = (img_l, img_r)
                    img_l, img_r = resize_image(img_l, size), resize_image(img_r, size)
                    if doc["row_check"] is None:  # the first frame processed: do the views' rows line up?
                        # measured before an enlarging --scale: the enlarged views hold no more detail, and
                        # their blur hides the corners (at --scale 4 a rectified pair measured 0.7 px)
                        doc["row_check"] = _row_check(i, *(views if size[0] > views[0].shape[0] else (img_l, img_r)))
                        _say(doc, warn, _row_check_warnings(doc["row_check"], rect is not None))
                    pose_ms, restart = 0.0, False
                    if online is not None:
                        pose, restart, pose_ms = online.pose(i, img_l, img_r)
                        if restart:
                            state = method.init_state()
                    else:
                        pose = None if poses is None else poses[i]
                    # the pose file's motion to this frame against the images': world-to-camera or w x y z
                    # poses are silent mistakes (checked in a replay too, so that the decision is rebuilt)
                    doubt = None if pose_check is None or pose is None else pose_check.check(i, img_l, img_r, pose)
                    if doubt is not None:
                        dropped = _drop_pose_file(doubt, int(pose_check.doubted_from), cloud_world is not None)
                        _record_drop(doc, per_frame, dropped, warn)
                        if points is not None and mark is not None:
                            # the point of the frame before, saved when the run stops in this frame, as run.json
                            # records it then: its record rewritten, the file dropped, the check done (a --resume
                            # knows the drop from run.json and checks no more); the one in the file is stale
                            mark = replace(mark, record_sha256=record_sha256(per_frame[mark.frame]), dropped=dropped,
                                           pose_check=pose_check.to_dict())
                            points.saved = None
                    pose_dropped, pose_doubted = _pose_file_use(i, per_frame.get(i, {}), dropped, pose_check, temporal)
                    if pose_dropped or pose_doubted:  # single-frame: a fresh state
                        state = method.init_state()
                    t0 = time.perf_counter()
                    out, state = _method_step(method, config.method, i, size,
                                              (img_l, img_r, state, calib, None if pose_dropped else pose))
                    ms = (time.perf_counter() - t0) * 1000.0
                    disp = _checked_disparity(out.disparity, size, config.method, i)
                    if "png" in config.formats and (top := float(np.nanmax(disp, initial=0.0))) > png_peak[0]:
                        png_peak = (top, i)
                    if online is not None:
                        online.observe(img_l, img_r, disp)
                    if pose_check is not None and pose is not None:
                        pose_check.remember(i, img_l, img_r, disp, pose)
                    replaying = i in per_frame  # a frame on record, run only to rebuild the state
                    if replaying:
                        replayed += 1
                    else:
                        if doc["video"] is not None:  # a resumed run's earlier video no longer shows every frame
                            _remove_stale_video(config, doc, warn)
                            _rewrite_record(updates, doc, per_frame)
                        # the files of a frame not recorded go when the run stops (before its first frame,
                        # with the run's record): no frame is left half written
                        writing = i
                        cleanup.wrote(*_frame_files(config, calib, i))
                        _write_frame(config, calib, i, disp, img_l, None if cloud_world is None else cloud_world @ pose)
                        _record_frame(doc, per_frame, i, raw_views, frame_times, online, ms=ms, info=out.info,
                                      disp=disp, restarted=(restart or pose_dropped or pose_doubted) and temporal,
                                      pose_dropped=pose_dropped, pose_doubted=pose_doubted, pose_ms=pose_ms,
                                      pose_restart=restart)
                        written.append(i)
                        cleanup.frame_finished()
                        writing = None
                    if points is not None:  # its point spares a later resume the frames up to it
                        mark = _frame_mark(i, position, per_frame[i], state, online, pose_check, dropped, png_peak,
                                           samples)
                    # a resume point names a frame run.json records: saved (when due) as a replay goes, and as
                    # the record is rewritten
                    if (replaying or updates.frame_done(doc, per_frame)) and points is not None and mark is not None:
                        _save_resume_point(points, mark, method, online, settings_digest, samples, doc, warn)
                    if progress is not None and replaying:
                        progress("replay", replayed, to_replay)
                    elif progress is not None:
                        progress("frames", len(per_frame), len(indices))
                if online is not None:
                    _note_online_poses(doc, online)
                    pose_files = online.trajectory.write(
                        config.out_dir, fps=source_fps(left, 1), timestamps=left.timestamps,
                        to_camera=None if rect is None else rect.camera_poses,  # the physical camera's poses
                    )
                    doc["poses"]["files"] = [p.name for p in pose_files]
                    _rewrite_record(updates, doc, per_frame)
            elif online is not None:
                tum, kitti = doc["poses"]["files"]
                pose_files = (config.out_dir / tum, config.out_dir / kitti)
            video = kept
            if config.video and kept is None:
                video = _render_video(config, doc, left, indices, progress)
            direct = doc["poses"]["direct"] if online is not None else None
            _say(doc, warn, _closing_warnings(config, samples, mixed, png_peak, direct, indices, per_frame))
            if previous is not None and not (written or replayed or (config.video and kept is None)):
                # no frame was read now (by the method, or a video rendered): what the run said reading them stands
                earlier = previous.get("warnings")
                doc["warnings"] += [w for w in earlier if isinstance(w, str) and w not in doc["warnings"]] \
                    if isinstance(earlier, list) else []
            if unchanged:  # the earlier run's report and record stay, its finishing time and versions too
                report = config.out_dir / REPORT_MD
            else:
                # the record that says the run is complete and its report, as one set: a fault (a full
                # disk) leaves both as they were, saying the run is incomplete, and --resume writes them
                doc["complete"] = True
                doc["timing"]["finished"] = utc_now()
                report = updates.write(doc, per_frame, report=True)  # within the try: stopped, both say what is done
                remove_resume_point(config.out_dir / RESUME_POINT)  # complete: nothing is left to resume
        except BaseException as err:
            if unchanged:  # nothing was written: the complete run's record stays right
                raise
            if writing is not None and writing in per_frame:  # recorded just as it stopped: its files stay
                cleanup.frame_finished()
            if not isinstance(err, KeyboardInterrupt):
                try:  # the folder removed or replaced: that is what stopped the run (a write into it, ffmpeg)
                    check_kept_folders(run_json)
                except OutputError as gone:  # nothing is written into a folder that is not the run's
                    if str(gone) == str(err):
                        raise
                    raise gone from err
            stopped = _record_stop(err, config, doc, per_frame, updates, raw_views, unread, warn)
            # the state after the last frame finished (and now on record), for --resume to go on from
            if points is not None and mark is not None:
                _save_resume_point(points, mark, method, online, settings_digest, samples, doc, warn, at_stop=True)
            if stopped is not None:
                raise stopped from err
            raise
        return RunResult(
            out_dir=config.out_dir,
            run_json=run_json,
            report=report,
            indices=indices,
            written=written,
            ms_per_frame=[float(per_frame[i]["ms"]) for i in indices],
            video=video,
            pose_ms_per_frame=[float(per_frame[i].get("pose_ms", 0.0)) for i in indices] if online is not None else [],
            pose_fallbacks=list(doc["poses"]["fallbacks"]) if online is not None else [],
            pose_direct=list(doc["poses"]["direct"]) if online is not None else [],
            pose_files=pose_files,
            size=size,
            network_size=network_size,
            rectified=calib if rect is not None else None,
            bag=bag,
            video_kept=kept is not None,
            unchanged=unchanged,
        )
