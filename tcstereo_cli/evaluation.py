"""Evaluate a folder of predicted disparity maps: accuracy, temporal consistency, trajectory.

Inputs are matched by frame index (the integer at the end of each file stem,
see :func:`tcstereo_cli.io.disparity.list_frame_files`):

* ``pred_dir``: a folder of ``.png`` (KITTI), ``.npy`` or ``.pfm`` disparity
  maps, or a ``tcstereo run`` output folder or its ``disp/`` (its ``disp/`` is used, its
  ``poses_tum.txt`` as the estimated trajectory when a reference is given, and only
  the frames its run.json says it ran are scored: ``--start/--end/--stride``);
  every scored ground-truth frame needs a prediction. Without poses given or a sequence's, a run's
  are those of the pose file it was given (run.json ``settings.poses``), unless it changed since
  (its sha256) or is gone, with ground truth or without (the self-consistency); a ``--poses auto``
  run's own estimate only when given (:func:`nothing_to_evaluate`). A run's frame is scored against
  the ground-truth file named as its left input file (run.json ``per_frame`` ``input``:
  KITTI's ``000001_10.png`` for the input ``000001_10.png``, not the ``000001_11.png``
  its frame number cannot tell apart) when the ground truth carries such names; else
  against the ground truth of its left input's frame number;
* ``gt``: a sequence root as written by ``tcstereo synth`` (its ``disp/``;
  ``occ/``, ``flow/``, ``flow_valid/``, ``calib.json`` and ``poses_tum.txt``
  are picked up when not given, and ``oov/`` with ``occ/``: the occluded pixels are
  those the right view does not see, hidden or out of its frame, as KITTI's non-occluded
  maps leave both out); a KITTI training folder (its ``disp_occ_0/``, the occluded
  pixels those valid there but not in ``disp_noc_0/``; KITTI 2012's ``disp_occ/`` and
  ``disp_noc/`` alike, and the same split for ``disp_occ_0/`` given itself); a Middlebury /
  ETH3D scene folder, one frame (0) whose ground truth is ``disp0GT.pfm`` (or Middlebury
  2014's ``disp0.pfm``; ``disp1*`` is the right view's) and whose ``mask0nocc.png`` splits
  the non-occluded and occluded pixels; or directly a folder of disparity maps.

Per frame it computes :func:`tcstereo_cli.metrics.region_metrics` (all /
non-occluded / occluded pixels); per consecutive pair of frames, with poses and
calibration, :func:`tcstereo_cli.metrics.temporal_metrics` (aligned with the
ground-truth flow when the pair is adjacent and a flow file exists, else by
static-scene projection with a z-buffer test against frame t+1's ground truth) and :func:`tcstereo_cli.metrics.self_consistency`.
The pooling rule is that of :func:`tcstereo_cli.metrics.aggregate`. Only two
frames are held in memory at a time. The poses are checked against the ground truth of the
first pairs (:class:`_PosesAgainstTruth`: a note when they do not fit it, naming the reading of the
file that does), a note says when they leave (almost) no pixel of frame t in view in frame t+1 (:class:`_InView`:
poses in millimetres read as metres), and a run that dropped the same pose file is named (:func:`_dropped_pose_file_note`).

:func:`tcstereo_cli.eval_report.write_report` writes ``metrics.json``, ``report.md`` and PNG plots, all or none.
"""

from __future__ import annotations

import functools
import math
import numbers
import os
import re
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from tcstereo_cli.calibration_fit import (
    calibration_for_size, calibration_warnings, doffs_fault, read_rectified_calibration,
)
from tcstereo_cli.errors import InputError
from tcstereo_cli.geometry.camera import StereoCalibration
from tcstereo_cli.geometry.pose import make_pose, relative_pose
from tcstereo_cli.geometry.pose_check import READINGS
from tcstereo_cli.geometry.rectify import rectified_poses
from tcstereo_cli.io.calib import CalibrationFacts
from tcstereo_cli.io.disparity import (
    DISPARITY_FORMATS, depth_folder_refusal, disparity_of, file_kind, frame_number, list_frame_files, no_frame_files,
    read_disparity, read_npy, read_stored_disparity, sequence_disparity_folder,
)
from tcstereo_cli.io.file_hash import file_sha256
from tcstereo_cli.io.frames import IMAGE_SUFFIXES
from tcstereo_cli.io.json_values import jsonable
from tcstereo_cli.io.poses import (
    Trajectory, clock_rates, frames_without_pose, read_poses, select_poses, time_tolerance,
)
from tcstereo_cli.metrics import (
    aggregate,
    disparity_metrics,
    ground_truth_consistency,
    pixels_in_view,
    region_metrics,
    self_consistency,
    temporal_metrics,
    valid_disparity,
)
from tcstereo_cli.run_folder import run_folder_of, run_record
from tcstereo_cli.run_poses import match_poses
from tcstereo_cli.run_report import (
    RUN_JSON,
    read_run_frame_times,
    read_run_frames_done,
    read_run_input_indices,
    read_run_left_inputs,
    read_run_settings,
    run_frame_indices,
    unfinished_run_note,
)
from tcstereo_cli.trajectory_metrics import absolute_trajectory_error, centres_coincide, relative_pose_error
from tcstereo_cli.wording import inflect, plural

__all__ = ["EvalResult", "check_prediction_path", "evaluate", "frame_files", "nothing_to_evaluate"]

#: what ``tcstereo eval`` says when given nothing to score the predictions against
#: (:func:`nothing_to_evaluate`)
NOTHING_TO_EVALUATE = "nothing to evaluate: give --gt, or --poses with a calibration, or --ref-poses"

#: error histogram bin edges, px (errors beyond the last edge are counted in ``overflow``)
HIST_EDGES = np.linspace(0.0, 20.0, 81)

PoseInput = str | Path | Trajectory | np.ndarray
#: what :func:`evaluate` takes for poses: a :data:`PoseInput`, or a list of 4x4 arrays (:func:`_pose_argument`)
PoseArgument = PoseInput | Sequence[np.ndarray]
CalibInput = str | Path | StereoCalibration

#: a Middlebury / ETH3D scene folder's left-view ground truth, preferred first: ETH3D's and
#: MiddEval3's ``disp0GT.pfm``, Middlebury 2014's ``disp0.pfm`` (``disp1.pfm`` is the right view's)
SCENE_GT = ("disp0GT.pfm", "disp0.pfm")
#: a scene's non-occlusion mask (255 = non-occluded, 128 = occluded, 0 = no ground truth or,
#: in ETH3D's, occluded); a mask file named so is read with that meaning
SCENE_MASK = "mask0nocc.png"
#: a Middlebury / ETH3D scene's stereo pair, left and right
SCENE_IMAGES = ("im0.png", "im1.png")
#: files beside which ``disp0.pfm`` is a Middlebury 2014 scene's (alone, it is frame 0 of a folder)
_SCENE_FILES = (SCENE_IMAGES[0], "calib.txt", SCENE_MASK)
#: the right view's ground truth of a Middlebury scene: beside ``disp0.pfm`` with no ``disp2.pfm``, a
#: scene's, which frame 1 of a folder of maps would score in frame 1's place
_SCENE_RIGHT_GT = ("disp1.pfm", "disp2.pfm")
#: a KITTI training folder's ``(ground truth, non-occluded ground truth)`` folders: 2015, 2012
KITTI_GT = (("disp_occ_0", "disp_noc_0"), ("disp_occ", "disp_noc"))
#: the folder of a Sintel training tree that holds its disparity, a folder per scene:
#: ``training/disparities/alley_1/frame_0001.png`` (RGB-encoded PNGs, which eval does not read)
SINTEL_GT = "disparities"
#: TartanAir's flow files: ``000012_000013_flow.npy``, the flow from frame 12 to frame 13
_TARTANAIR_FLOW = re.compile(r"^(\d+)_(\d+)_flow$")
#: the flow file names eval reads, for messages
FLOW_NAMES = ("flow from frame t to t+1 as .npy [H, W, 2] named by t (000012.npy) or as TartanAir names it "
              "(000012_000013_flow.npy)")
#: how Sintel encodes disparity in the R, G and B channels of its PNGs, and how to turn one into a .npy eval reads
SINTEL_DECODING = ("disparity = R * 4 + G / 2**6 + B / 2**14 px: save it as .npy, named as the PNG "
                   "(b, g, r = cv2.imread(png).astype(float).transpose(2, 0, 1); "
                   "numpy.save(npy, r * 4 + g / 2**6 + b / 2**14)), and pass their folder")
#: frame pairs whose ground truth checks the poses (:class:`_PosesAgainstTruth`), the first ones
POSE_CHECK_PAIRS = 3
#: a pair's median |Δd| (px) of the ground truth against itself aligned with the poses, above which
#: the poses do not fit it. Measured on a 160x120 sequence (disparities 10 to 60 px), aligned by flow
#: or by projection: poses that fit give about 1e-6 px (bilinear sampling errs at depth edges only,
#: which the mean of 0.16 to 0.3 px feels), those of a camera 6 cm off 0.007 to 0.01 px; the same
#: poses written world-to-camera give 0.9 to 2.1 px, TartanAir's NED poses taken as a camera's 0.4
#: to 1.3 px (quaternions read in the wrong order: 0.07 to 0.27 px, whose harm to the metrics is as small)
GT_CONSISTENT_PX = 0.1
#: the share of the pixels of frame t that the temporal metrics (or the self-consistency) could count
#: below which the poses are said to leave (almost) none of them in view in frame t+1 (:class:`_InView`).
#: Consecutive frames share most of their view (the 160x120 sequence above counts 90 % of its pixels),
#: while poses in millimetres read as metres move the camera a thousand times too far, leaving none
IN_VIEW_MIN_SHARE = 0.01
#: :class:`_InView` projects one pixel in ``IN_VIEW_STRIDE`` x ``IN_VIEW_STRIDE``: 40 ms a 640x480 pair
#: in full, against 137 ms for its self-consistency
IN_VIEW_STRIDE = 4
#: how eval scores a pixel without a prediction, stated once in report.md
HOLE_RULE = ("Holes: a pixel without a prediction (0, negative or non-finite) is scored as disparity 0, with its full "
             "error, in the accuracy and the temporal metrics (their density is the share of pixels with a "
             "prediction); the self-consistency leaves holes out.")
#: what ``gt`` may be, for messages
GT_LAYOUTS = ("a folder of disparity maps numbered by frame (KITTI 16-bit .png holding d * 256, .npy, .pfm: "
              "000012.npy, 000012_10.png), a tcstereo synth sequence (its disp/), a KITTI training folder "
              "(disp_occ_0/ with disp_noc_0/) or a Middlebury / ETH3D scene folder (disp0GT.pfm or disp0.pfm)")


@dataclass
class EvalResult:
    """Everything :func:`evaluate` measured.

    Attributes:
        frames: one row per evaluated frame: ``{"frame", "pred", "gt", "all", ["noc", "occ"]}``
            with :func:`~tcstereo_cli.metrics.disparity_metrics` dicts per region.
        pairs: one row per consecutive frame pair with temporal metrics:
            ``{"frame", "next", "alignment" ("flow" | "projection"), "all", ["occ"]}``.
        self_pairs: one row per pair with self-consistency: ``{"frame", "next", **stats}``.
        summary: pooled ``{"accuracy": {region: ...}, "temporal": {region: ...} | None,
            "self_consistency": {...} | None}``.
        trajectory: ``{"ate_se3", "ate_sim3", "rpe", "est", "ref", "pairs", "associated_by_time"}``
            or ``None``. Trajectories of different length, or of the same length whose timestamps
            disagree (by more than a pose interval), are paired by time (TUM / EuRoC timestamps; a note says how),
            unless as many poses are on clocks of other rates, which pairing by time would pair several to one
            (a note says so). ``"ate_sim3"`` is None where the camera centres of either trajectory all
            coincide (a camera turning in place): no scale fits, and a note says which.
        histogram: ``{"edges", "counts", "overflow"}`` of ``|d - g|`` over all valid pixels, or ``None``.
        inputs: the paths and settings used (``flow_unused``: why a flow folder given or found was
            not used, its ``flow`` then None).
        notes: why a part was skipped, in words.
    """

    frames: list[dict[str, Any]] = field(default_factory=list)
    pairs: list[dict[str, Any]] = field(default_factory=list)
    self_pairs: list[dict[str, Any]] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)
    trajectory: dict[str, Any] | None = None
    histogram: dict[str, Any] | None = None
    inputs: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def sections(self) -> dict[str, Any]:
        """The document :meth:`to_dict` makes JSON-ready, in its key order, with the values as held
        (paths, numpy scalars and NaN as they are), for a writer that converts it a part at a time."""
        return {
            "inputs": self.inputs,
            "summary": self.summary,
            "trajectory": self.trajectory,
            "frames": self.frames,
            "pairs": self.pairs,
            "self_consistency_pairs": self.self_pairs,
            "histogram": self.histogram,
            "notes": self.notes,
        }

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (NaN -> ``None``)."""
        return jsonable(self.sections())


# ----------------------------------------------------------------------------- inputs

@dataclass(frozen=True)
class _Inputs:
    pred_dir: Path
    pred_root: Path | None
    run_settings: dict[str, Any] | None  # of pred_root's run.json, when it is a run folder
    gt_dir: Path | None
    occ_dir: Path | None
    oov_dir: Path | None  # a sequence's out-of-view mask, occluded with occ_dir's
    flow_dir: Path | None
    flow_valid_dir: Path | None
    #: as read (a rectified run's turned into its rectified camera's); a run's matched to its frames
    #: by :func:`evaluate` once the first frame's sizes are checked (:func:`_poses_of_run_frames`)
    poses: Trajectory | None
    poses_src: str | None
    calib: StereoCalibration | None
    calib_src: str | None
    #: a run whose left inputs carry frame numbers other than its frames' (views paired leaving
    #: frames out, files numbered from 6): {its frame: the left input's frame number}, by which
    #: ground truth, masks, flow and a sequence's poses are numbered; empty otherwise
    input_index: dict[int, int] = field(default_factory=dict)
    #: {a run's frame: its left input's name} (run.json per_frame input); empty for other folders
    input_names: dict[int, str] = field(default_factory=dict)
    #: a Middlebury / ETH3D scene's ground-truth file (:data:`SCENE_GT`) in gt_dir: its one frame, 0
    gt_scene: Path | None = None
    #: a scene's mask0nocc.png, frame 0's occlusion (instead of occ_dir's files)
    occ_scene: Path | None = None
    #: KITTI's disp_noc_0 beside gt_dir's disp_occ_0: occluded = valid in gt_dir, not here
    noc_dir: Path | None = None
    #: the calibration file ``calib`` was read from (given, or a sequence's), which is fitted to the
    #: predictions' size and checked; None for a run's recorded calibration (at its outputs' size) or
    #: a :class:`StereoCalibration` given
    calib_file: Path | None = None
    #: what ``calib_file`` says beside the calibration, read with it (its disparity offset, the frame
    #: size it is for, what to warn); None where the calibration was not read from it
    calib_facts: CalibrationFacts | None = None
    #: what eval says of poses taken from the pose file the run recorded (:func:`_run_pose_file`);
    #: None where the poses were given, a sequence's, or none
    poses_note: str | None = None


def _by_truth_frame(files: dict[int, Path] | None, truth: dict[int, int], flow: bool = False) -> dict[int, Path] | None:
    """``files`` numbered as the ground truth, renumbered by the run's frames: ``{run frame: file of
    its ground-truth frame}`` (``truth`` from :func:`_truth_frames`); a flow file (frame to the next)
    only where the run's next frame is the ground truth's next too."""
    if files is None:
        return None
    return {i: files[k] for i, k in truth.items()
            if k in files and (not flow or truth.get(i + 1) == k + 1)}


def _image_stem(name: str) -> str | None:
    """The stem of an input's name when it is an image file's (``000012_10.png`` -> ``000012_10``); None
    for a video frame's or a bag's label."""
    p = Path(name)
    return p.stem if p.suffix.lower() in IMAGE_SUFFIXES else None


def _truth_frames(inp: _Inputs, gt_files: dict[int, Path] | None, run_frames: list[int],
                  predicted: Collection[int] = ()) -> tuple[dict[int, int], bool]:
    """Which ground-truth frame each frame a run ran is scored against: ``({run frame: frame number
    of its ground truth, masks and flow}, by name)``.

    By name when the run recorded the left input's name of each of its ``predicted`` frames and
    some ground-truth files carry the stems of those names: each frame then gets the file of its
    input's stem (KITTI's ``disp_occ_0/000001_10.png`` for ``image_2/000001_10.png``, which frame
    numbers cannot tell from ``000001_11.png``) or none; stems are compared with their numbers'
    padding left out (``0.png`` is ``000000.npy``'s). None matching, but the inputs named as the
    ground truth is with two numbers or more (``000000_11`` and ``000001_10`` are both ``#_#``),
    whose frame number alone does not say which image it is: none has its ground truth, a KITTI run
    of the ``_11`` images alone (``{}``; by number it was scored against other scenes' truth). Else
    by number: the left input's frame number (:attr:`_Inputs.input_index`), else the run's frame.
    """
    ran = set(run_frames)
    if gt_files and inp.input_names and all(i in inp.input_names for i in ran.intersection(predicted)):
        by_stem = {_unpadded(path.stem): k for k, path in gt_files.items()}
        stems = {i: _unpadded(s) for i, name in sorted(inp.input_names.items())
                 if i in ran and (s := _image_stem(name)) is not None}
        named = {i: by_stem[s] for i, s in stems.items() if s in by_stem}
        if named:
            return named, True
        shapes = {_name_shape(s) for s in stems.values()} & {_name_shape(s) for s in by_stem}
        if any(shape.count("#") > 1 for shape in shapes):
            return {}, True
    return {i: inp.input_index.get(i, i) for i in run_frames}, False


def _unpadded(stem: str) -> str:
    """A file stem with the zeros that pad its numbers left out (``000012_10`` -> ``12_10``)."""
    return re.sub(r"\d+", lambda m: str(int(m.group())), stem)


def _name_shape(stem: str) -> str:
    """A file stem with its numbers taken out (``000012_10`` -> ``#_#``): how a dataset names its files."""
    return re.sub(r"\d+", "#", stem)


def _frame_label(inp: _Inputs, idx: int, pred: Path | None = None, gt: Path | None = None) -> str:
    """How a message names frame ``idx``: its number with the files it involves, its prediction, the
    run's left input it was made from (run.json per_frame input) and the ground truth it is scored
    against: ``frame 2 (prediction out/disp/000002.npy, input 000001_10.png, ground truth
    training/disp_occ_0/000001_10.png)``; each part only when known."""
    name = inp.input_names.get(idx)
    parts = [f"prediction {pred}" if pred is not None else "", f"input {name}" if name is not None else "",
             f"ground truth {gt}" if gt is not None else ""]
    files = ", ".join(p for p in parts if p)
    return f"frame {idx} ({files})" if files else f"frame {idx}"


def _first_skip(input_index: dict[int, int], frames: list[int]) -> tuple[int, int] | None:
    """The first two successive frames of a run's ``frames`` (sorted) whose left inputs' frame numbers
    step otherwise than the frames do: frames left out when two views were paired, or numbers the
    input folders skip, not a numbering from 6 or 1 and not the run's ``--stride``; None when none do."""
    number = {i: input_index.get(i, i) for i in frames}
    return next(((i0, i1) for i0, i1 in zip(frames, frames[1:]) if number[i1] - number[i0] != i1 - i0), None)


def _views_kept_whole(settings: dict[str, Any] | None) -> bool:
    """Whether a run made a frame of every image file of both views (run.json ``settings.inputs``:
    each view's ``frames`` is its fingerprint's ``files``), so that pairing its views left none out;
    False when a view was cut to the frames the other has, and where the record does not say
    (no fingerprint, or a video's or a bag's, which counts no files)."""
    inputs = (settings or {}).get("inputs") or {}
    views = [inputs.get(name) for name in ("left", "right")]
    return all(isinstance(v, dict) and isinstance(v.get("fingerprint"), dict)
               and isinstance(v["fingerprint"].get("files"), int) and v["fingerprint"]["files"] == v.get("frames")
               for v in views)


def _frames_left_out(inp: _Inputs, frames: list[int]) -> str | None:
    """Why the left inputs of a run's ``frames`` (sorted) are not numbered as the frames step
    (:func:`_first_skip`): its views were paired leaving input frames out, or, where pairing kept
    every file (:func:`_views_kept_whole`), the input folders skip frame numbers, the first gap
    named; None when they are so numbered."""
    skip = _first_skip(inp.input_index, frames)
    if skip is None:
        return None
    if not _views_kept_whole(inp.run_settings):
        return "the run paired its views leaving input frames out"
    a, b = (inp.input_names.get(i) or f"input frame {inp.input_index.get(i, i)}" for i in skip)
    return f"the input folders skip frame numbers, the first gap between {a} and {b}"


def _name_pairing_note(inp: _Inputs, gt_files: dict[int, Path], truth: dict[int, int], frames: list[int],
                       pred_files: dict[int, Path]) -> str | None:
    """What eval says when pairing a run's frames with the ground truth by name (``truth``) differs
    from pairing them by frame number, naming the files of a frame it moved; None when both agree."""
    number = {i: inp.input_index.get(i, i) for i in frames}
    moved = [i for i in frames if truth.get(i) != (number[i] if number[i] in gt_files else None)]
    if not moved:
        return None
    i = next((j for j in moved if j in truth), moved[0])
    what = f"is scored against {gt_files[truth[i]]}" if i in truth else "has no ground truth of its name"
    return (f"the run's frames are paired with the ground truth named as their left input files (run.json per_frame "
            f"input), not by frame number: {_frame_label(inp, i, pred_files.get(i))} {what}")


def _existing(path: Path) -> Path | None:
    return path if path.exists() else None


#: how many entries a message names before ``...``
_MOST_NAMED = 3


def _not_a_file(path: Path) -> str | None:
    """What an entry is that is no regular file (:func:`~tcstereo_cli.io.disparity.file_kind`: ``"a
    broken symbolic link (to x.npy)"``, ``"a folder"``, ``"a FIFO"``); None for a regular file (or a
    link to one)."""
    kind = file_kind(path)
    return None if kind == "file" else kind


def frame_files(folder: str | Path, suffixes: Sequence[str] = (".png", ".npy", ".pfm")) -> dict[int, Path]:
    """``{frame: file}`` of a folder of frame files (:func:`~tcstereo_cli.io.disparity.list_frame_files`),
    refusing first, all in one line, the entries named as a frame's file that are none (a broken link,
    a FIFO, a folder), which would otherwise be passed over (a frame gone missing without a word) or
    refused one at a time.

    Raises:
        InputError: as ``list_frame_files``; or naming such entries: ``"pred: 1 entry named as a frame's
            file is not a file: 000002.npy (a broken link to gone.npy); put the frame's file in its place,
            or remove it"``.
    """
    d = Path(folder)
    wanted = {s.lower() for s in suffixes}
    odd = [(p.name, what) for p in (sorted(d.iterdir()) if d.is_dir() else [])
           if p.suffix.lower() in wanted and not p.name.startswith(".") and frame_number(p) is not None
           and (what := _not_a_file(p)) is not None]
    if not odd:
        return list_frame_files(d, suffixes)
    n = len(odd)
    named = ", ".join(f"{name} ({what})" for name, what in odd[:_MOST_NAMED]) + (", ..." if n > _MOST_NAMED else "")
    files_of = inflect(n, "the frame's file", "the frames' files")
    raise InputError(f"{folder}: {plural(n, 'entry', 'entries')} named as a frame's file "
                     f"{inflect(n, 'is not a file', 'are not files')}: {named}; put {files_of} in "
                     f"{inflect(n, 'its', 'their')} place, or remove {inflect(n, 'it', 'them')}")


def check_prediction_path(pred: Path) -> None:
    """Refuse a ``PRED`` that is no folder: a file (a disparity map, whose folder is meant; a depth
    map of a run's or a sequence's ``depth/``, refused as that folder is,
    :func:`~tcstereo_cli.io.disparity.depth_folder_refusal`; a calibration or pose file), or nothing.

    Raises:
        InputError: e.g. ``"seq/calib.json: a file; PRED must be a folder of disparity maps ... or a tcstereo
            run folder"``.
    """
    if pred.is_dir():
        return
    what = "PRED must be a folder of disparity maps numbered by frame (.png, .npy, .pfm) or a tcstereo run folder"
    if pred.is_file() and pred.suffix.lower() in {"." + f for f in DISPARITY_FORMATS}:
        if (depth := depth_folder_refusal(pred.parent)) is not None:  # a depth map: refused as its folder is
            raise InputError(depth)
        raise InputError(f"{pred}: a file; {what} (such as {pred.parent}, which holds it)")
    if pred.exists() or pred.is_symlink():
        raise InputError(f"{pred}: {_not_a_file(pred) or 'a file'}; {what}")
    raise InputError(f"{pred}: prediction folder not found")


def _scene_disparity(folder: Path) -> Path | None:
    """A Middlebury / ETH3D scene folder's left-view ground truth (:data:`SCENE_GT`; ``disp0.pfm``
    beside one of im0.png, calib.txt, mask0nocc.png, or beside disp1.pfm without a disp2.pfm); None
    for another folder (``disp0.pfm, disp1.pfm, disp2.pfm, ...``: frames)."""
    if (folder / SCENE_GT[0]).is_file():
        return folder / SCENE_GT[0]
    right, third = (folder / name for name in _SCENE_RIGHT_GT)
    if (folder / SCENE_GT[1]).is_file() and (any((folder / n).is_file() for n in _SCENE_FILES)
                                             or right.is_file() and not third.exists()):
        return folder / SCENE_GT[1]
    return None


def _scene_truth_elsewhere(scene: Path) -> Path | None:
    """The ground-truth folder of a Middlebury / ETH3D scene whose folder holds its images
    (:data:`SCENE_IMAGES`) but no ground truth, as ETH3D keeps it in a tree of its own
    (``two_view_training/delivery_area_1l`` -> ``two_view_training_gt/delivery_area_1l``): the scene of
    that name in a ``*_gt`` folder beside its tree (the tree's own name's first) that holds its ground
    truth; None without one."""
    tree = scene.parent
    own = tree.parent / f"{tree.name}_gt"
    trees = [own, *sorted(p for p in tree.parent.glob("*_gt") if p != own)]
    return next((t / scene.name for t in trees if _scene_disparity(t / scene.name) is not None), None)


def _scene_images_error(scene: Path) -> InputError:
    """The one-line refusal of ``--gt`` given a stereo pair's folder without its ground truth (ETH3D's
    ``two_view_training/<scene>``), naming the folder that holds it when there is one."""
    held = (f"{scene}: a stereo pair's images ({', '.join(SCENE_IMAGES)}) without its ground truth "
            f"({' or '.join(SCENE_GT)})")
    truth = _scene_truth_elsewhere(scene)
    found = _scene_disparity(truth) if truth is not None else None
    if truth is not None and found is not None:
        return InputError(f"{held}: pass --gt {truth}, which holds it ({found.name})")
    return InputError(f"{held}: pass --gt the folder that holds the scene's ground truth (ETH3D's is "
                      f"two_view_training_gt/{scene.name})")


def _kitti_noc(gt_dir: Path) -> Path | None:
    """KITTI's non-occluded ground-truth folder beside ``gt_dir`` when that is a ``disp_occ_0`` (or
    KITTI 2012's ``disp_occ``); None otherwise."""
    for occ_name, noc_name in KITTI_GT:
        if gt_dir.name == occ_name and (gt_dir.parent / noc_name).is_dir():
            return gt_dir.parent / noc_name
    return None


def _ground_truth_files(inp: _Inputs) -> dict[int, Path] | None:
    """``{frame: ground-truth file}`` of :attr:`_Inputs.gt_dir`: a scene's one frame, or its numbered files."""
    if inp.gt_dir is None:
        return None
    if inp.gt_scene is not None:
        return {0: inp.gt_scene}
    return frame_files(inp.gt_dir)


def _sintel_scene_png(folder: Path) -> Path | None:
    """The first disparity PNG of the first scene of a Sintel training tree (:data:`SINTEL_GT`) when
    ``folder`` is the tree (``training/``) or its ``disparities/``; None otherwise."""
    tree = folder / SINTEL_GT if (folder / SINTEL_GT).is_dir() else folder if folder.name == SINTEL_GT else None
    if tree is None:
        return None
    for scene in sorted(p for p in tree.iterdir() if p.is_dir() and not p.name.startswith(".")):
        if files := list_frame_files(scene, (".png",)):
            return files[min(files)]
    return None


def _check_ground_truth_format(folder: Path, gt_files: dict[int, Path]) -> None:
    """Refuse PNG ground truth eval does not read (:func:`_read_map`: Sintel's RGB-encoded disparity)
    before it is paired with the predictions, wherever a user points ``--gt`` in a Sintel training
    tree: at a scene folder (its first file), or at ``training/`` or ``training/disparities/``,
    which hold no files of their own (the first file of their first scene)."""
    first = gt_files[min(gt_files)] if gt_files else _sintel_scene_png(folder)
    if first is not None and first.suffix.lower() == ".png":
        _read_map(first)


def _ground_truth_file_error(path: Path) -> InputError:
    """The refusal of ``--gt`` given a file: eval takes the folder holding ground truth, and a PNG
    it does not read (a Sintel frame's, ``frame_0001.png``) is refused for what it is (raised)."""
    if path.suffix.lower() == ".png":
        _read_map(path)
    return InputError(f"{path}: a file; --gt takes the folder of the ground truth (such as {path.parent}, which holds it)")


def _no_ground_truth(folder: Path) -> str:
    """The one-line refusal of a ground-truth folder without a usable file: what it holds that was
    not taken, and the layouts eval reads."""
    entries = sorted(p for p in folder.iterdir() if not p.name.startswith("."))
    maps = {"." + f for f in DISPARITY_FORMATS}
    unnumbered = [p for p in entries if p.is_file() and p.suffix.lower() in maps and frame_number(p) is None]
    folders = [p for p in entries if p.is_dir()]
    others = [p for p in entries if p.is_file() and p not in unnumbered]
    found = []
    if unnumbered:
        what = (f"{plural(len(unnumbered), '.png/.npy/.pfm file')} without a frame number ending the name "
                f"(e.g. {unnumbered[0].name})")
        if any("depth" in p.stem.lower() for p in unnumbered):
            what += (", depth maps by their names (TartanAir's *_left_depth.npy hold depth in metres): eval wants "
                     "disparity in px, d = fx * baseline / depth")
        found.append(what)
    if folders:
        shown = ", ".join(p.name + "/" for p in folders[:4]) + (", ..." if len(folders) > 4 else "")
        what = f"{plural(len(folders), 'folder')} ({shown})"
        scenes = [p for p in folders if _scene_disparity(p) is not None]
        truths = [t for p in folders if all((p / n).is_file() for n in SCENE_IMAGES)
                  and (t := _scene_truth_elsewhere(p)) is not None][:1]
        if scenes:
            what += f", Middlebury / ETH3D scenes: give one scene folder (such as {scenes[0]})"
        elif truths:
            what += (f", the images of Middlebury / ETH3D scenes whose ground truth is in {truths[0].parent}: give "
                     f"one scene folder there (such as {truths[0]})")
        found.append(what)
    if others:
        found.append(f"{plural(len(others), 'other file')} (e.g. {others[0].name})")
    held = "; ".join(found) if found else "nothing"
    return f"{folder}: no ground-truth disparity files: it holds {held}; eval reads {GT_LAYOUTS}"


class _RunFrames(NamedTuple):
    """What a ``tcstereo run`` ran, as its run.json settings record it (:func:`_run_frames`)."""

    #: the indices of the frames it ran, ``range(start, end, stride)`` of ``settings.frames``; in
    #: :func:`evaluate`, once its predictions are listed, those it finished (run.json frames_done)
    frames: list[int]
    input_frames: int  #: how many frames its left input has (``settings.inputs.left.frames``)


def _run_frames(settings: dict[str, Any] | None) -> _RunFrames | None:
    """What a ``tcstereo run`` folder's run.json settings say it ran (:class:`_RunFrames`); None for a
    folder without such a record."""
    if settings is None:
        return None
    try:
        return _RunFrames(frames=list(run_frame_indices(settings)),
                          input_frames=int(settings["inputs"]["left"]["frames"]))
    except (ValueError, KeyError, TypeError):
        return None


def _run_rectification(settings: dict[str, Any] | None) -> tuple[StereoCalibration, np.ndarray] | None:
    """``(rectified calibration at the output size, R1 [3, 3])`` of a ``tcstereo run`` (its run.json
    settings) whose frames were rectified from an unrectified rig; None otherwise."""
    if settings is None or settings.get("rectification") is None:
        return None
    try:
        return StereoCalibration(**settings["calibration"]), np.asarray(settings["rectification"]["R1"], dtype=np.float64)
    except InputError:  # a ValueError too: a calibration that is no calibration is said, not passed over
        raise
    except (ValueError, KeyError, TypeError):
        return None


def _load_poses(poses: PoseInput, pose_format: str | None) -> tuple[Trajectory, str]:
    """The poses given, with where they came from. Given as an array or a Trajectory, each is rigid
    as a pose file's are (:class:`Trajectory` checks that); a pose it keeps as a frame without one
    (NaN throughout) is refused here, as eval scores every frame it pairs with a pose.

    Raises:
        InputError: ``<array> pose 3: pose contains NaN or infinite values``; a pose file's errors.
    """
    if isinstance(poses, (Trajectory, np.ndarray)):
        traj, name = (poses, "<Trajectory>") if isinstance(poses, Trajectory) else (Trajectory(poses), "<array>")
        missing = np.flatnonzero(frames_without_pose(traj.T_world_cam))
        if missing.size:
            raise InputError(f"{name} pose {missing[0]}: pose contains NaN or infinite values")
        return traj, name
    return read_poses(poses, pose_format), str(poses)  # type: ignore[arg-type]


class _RunPoseFile(NamedTuple):
    """The pose file a run was given (run.json ``settings.poses``), as :func:`_run_pose_file` finds it."""

    path: Path  #: as recorded (resolved when the run was made)
    format: str | None  #: as the run read it (None: detected)
    unusable: str | None  #: why eval does not take it (gone, changed since), None where it does
    checked: bool  #: whether run.json records its contents' sha256, which the file's matches


def _pose_file_sha256(path: str | Path) -> str:
    """The sha256 of a pose file's contents (:func:`file_sha256`), hashed once per version of the
    file (its device, inode, size and modification and change times) however often one eval asks:
    ``tcstereo eval RUN`` asks for that of the run's pose file up front (:func:`nothing_to_evaluate`),
    to take it (:func:`_resolve`) and to name a run that dropped it (:func:`_dropped_pose_file_note`),
    and a long recording's pose file is long to read. Any write to the file changes its change time,
    so a file changed since is hashed anew."""
    found = os.stat(path)
    return _hashed(str(Path(path).resolve()), found.st_dev, found.st_ino, found.st_size, found.st_mtime_ns,
                   found.st_ctime_ns)


@functools.lru_cache(maxsize=4)
def _hashed(path: str, device: int, inode: int, size: int, mtime_ns: int, ctime_ns: int) -> str:
    """:func:`file_sha256` of ``path``, cached by the version of the file (the other arguments:
    :func:`_pose_file_sha256`)."""
    return file_sha256(path)


def _run_pose_file(settings: dict[str, Any] | None) -> _RunPoseFile | None:
    """The pose file a run was given (run.json ``settings.poses``: its ``path``, ``format`` and the
    ``sha256`` of its contents), which eval takes when given no poses, as it takes the run's calibration,
    where it is the file the run read: its contents' sha256 is the one recorded (or none was recorded).
    Where not, :attr:`_RunPoseFile.unusable` says why (gone, changed since). None for a run given no
    pose file (``--poses auto``, none) and another folder."""
    poses = (settings or {}).get("poses")
    path = poses.get("path") if isinstance(poses, dict) else None
    if not isinstance(path, str):
        return None
    assert isinstance(poses, dict)
    fmt = poses.get("format") if isinstance(poses.get("format"), str) else None
    recorded = poses.get("sha256") if isinstance(poses.get("sha256"), str) else None
    unusable = None
    if not Path(path).is_file():
        unusable = f"the run used {path}, which is gone"
    elif recorded is not None and _pose_file_sha256(path) != recorded:
        unusable = (f"the run used {path}, which has changed since, its sha256 not the one run.json settings.poses "
                    "records; give it to use it as it is now")
    return _RunPoseFile(Path(path), fmt, unusable, recorded is not None)


def _run_root(pred: Path) -> Path | None:
    """The ``tcstereo run`` folder that ``pred`` is, or whose ``disp/`` it is (a run's own ``disp/`` is
    scored as the run: its record says which frames it holds); ``pred`` itself where it holds a
    ``disp/``; None for a plain folder of predictions."""
    root = run_folder_of(pred)
    if root is None and (pred / "disp").is_dir():
        root = pred
    return root


def _run_poses_not_taken(root: Path | None, settings: dict[str, Any] | None) -> str | None:
    """Why eval, given no poses, takes none from the run in ``root`` (its run.json ``settings``): the
    pose file it was given is gone or changed since (:func:`_run_pose_file`), it estimated its own
    (``--poses auto``, which eval takes only when given: they were estimated from the predictions
    it scores), or it was given none. None where it takes the run's pose file, and for a folder that
    is no run."""
    if root is None or settings is None:
        return None
    recorded = _run_pose_file(settings)
    if recorded is not None:
        return recorded.unusable
    poses = settings.get("poses")
    if isinstance(poses, dict) and poses.get("source") == "auto":
        own = root / "poses_tum.txt"
        if not own.is_file():
            return f"the run in {root} estimated its poses (--poses auto) and wrote no poses_tum.txt"
        return (f"the run in {root} estimated its poses (--poses auto) from these same predictions, which eval does "
                f"not take unasked: give --poses {own} for their self-consistency under that estimate")
    return f"the run in {root} was given no pose file: its run.json settings.poses records none"


def nothing_to_evaluate(pred: str | Path) -> str | None:
    """What ``tcstereo eval PRED`` given neither ground truth, nor poses, nor a reference trajectory
    says (:data:`NOTHING_TO_EVALUATE`, and for a run why it takes no poses of it:
    :func:`_run_poses_not_taken`); None where ``PRED`` is a run whose pose file eval takes
    (:func:`_run_pose_file`: its run.json ``settings.poses``, unchanged since by its sha256), which
    with the run's calibration gives the self-consistency of the predictions."""
    root = _run_root(Path(pred))
    settings = read_run_settings(root)
    if root is None or settings is None:  # no run: nothing of it to take
        return NOTHING_TO_EVALUATE
    why = _run_poses_not_taken(root, settings)  # None: its pose file is taken
    return None if why is None else f"{NOTHING_TO_EVALUATE} ({why})"


def _resolve(
    pred_dir: str | Path,
    gt: str | Path | None,
    occ_dir: str | Path | None,
    flow_dir: str | Path | None,
    poses: PoseInput | None,
    pose_format: str | None,
    calib: CalibInput | None,
) -> _Inputs:
    """What :func:`evaluate` is given, found and read: the predictions (a run folder's ``disp/``, with
    its run.json settings, input frame numbers and names), what ``gt`` is (a sequence, whose occlusion,
    out-of-view and flow folders, calibration and poses are taken where not given; a Middlebury / ETH3D
    scene, with its mask0nocc.png; a KITTI training folder, with its non-occluded ground truth; a
    folder of disparity maps), the flow validity masks beside the flow, the poses (given, a
    sequence's, or the pose file the run used: :func:`_run_pose_file`) and the calibration (given, a
    sequence's, or the run's), a rectified run's poses turned into its rectified camera's.

    Returns:
        :class:`_Inputs`, its calibration not yet fitted to the predictions' size nor a run's poses
        matched to its frames: :func:`evaluate` does both once the first frame's sizes are checked.
    Raises:
        InputError: a prediction path eval does not read (:func:`check_prediction_path`); ``gt`` a
            file, not found, or a scene's images whose ground truth is elsewhere; an occlusion or flow
            folder not found; poses or a calibration that cannot be read (a run's recorded one
            included); poses given without a calibration; poses with a calibration whose disparity
            offset is not 0.
    """
    pred = Path(pred_dir)
    check_prediction_path(pred)
    pred_root = _run_root(pred)
    if pred_root is not None:
        pred = pred_root / "disp"

    gt_dir = gt_scene = occ_scene = noc_dir = None
    auto_poses = auto_calib = None
    occ = Path(occ_dir) if occ_dir is not None else None
    oov = None
    flow = Path(flow_dir) if flow_dir is not None else None
    if occ is not None and (occ / SCENE_MASK).is_file():  # --occ a scene folder: its mask, not its images
        occ_scene = occ / SCENE_MASK
    if gt is not None:
        gt_path = Path(gt)
        if gt_path.is_file():
            raise _ground_truth_file_error(gt_path)
        if not gt_path.is_dir():
            raise InputError(f"{gt_path}: ground-truth folder not found")
        if (seq_disp := sequence_disparity_folder(gt_path)) is not None:  # a sequence root
            gt_dir = seq_disp
            if occ is None:  # both of a sequence's masks of pixels the right view does not see
                occ, oov = _existing(gt_path / "occ"), _existing(gt_path / "oov")
            flow = flow if flow is not None else _existing(gt_path / "flow")
            auto_calib = _existing(gt_path / "calib.json")
            auto_poses = _existing(gt_path / "poses_tum.txt") or _existing(gt_path / "poses_kitti.txt")
        elif (gt_scene := _scene_disparity(gt_path)) is not None:  # one frame; disp1*, im0/im1 are not truth
            gt_dir = gt_path
            if occ is None and (gt_path / SCENE_MASK).is_file():
                occ, occ_scene = gt_path, gt_path / SCENE_MASK
        elif all((gt_path / name).is_file() for name in SCENE_IMAGES):  # a scene's images, its truth elsewhere
            raise _scene_images_error(gt_path)
        else:  # a KITTI training folder, or a folder of disparity maps
            gt_dir = next((gt_path / d for d, _ in KITTI_GT if (gt_path / d).is_dir()), gt_path)
            if occ is None:
                noc_dir = _kitti_noc(gt_dir)
    for name, d in (("occlusion", occ), ("flow", flow)):
        if d is not None and not d.is_dir():
            raise InputError(f"{d}: {name} folder not found")
    flow_valid = _existing(flow.parent / "flow_valid") if flow is not None else None

    run_settings = read_run_settings(pred_root)
    traj = poses_src = poses_note = None
    if poses is not None:
        traj, poses_src = _load_poses(poses, pose_format)
    elif auto_poses is not None:
        traj, poses_src = _load_poses(auto_poses, None)
    elif (recorded := _run_pose_file(run_settings)) is not None and recorded.unusable is None:
        traj, poses_src = _load_poses(recorded.path, recorded.format)  # the run's, as its calibration is taken
        checked = ("unchanged since, by the sha256 it records" if recorded.checked
                   else "which records no sha256 of it: whether it changed since is not known")
        poses_note = (f"the poses are {recorded.path}, the pose file the run used (run.json settings.poses, {checked}); "
                      "pass --poses FILE for others")

    # a run's left input: its KITTI folder picks a KITTI file's camera pair, as it did for the run
    frames = (((run_settings or {}).get("inputs") or {}).get("left") or {}).get("path")
    cal = calib_src = calib_facts = None
    calib_file = None if isinstance(calib, StereoCalibration) else Path(calib) if calib is not None else auto_calib
    if isinstance(calib, StereoCalibration):
        cal, calib_src = calib, "<StereoCalibration>"
    elif calib_file is not None:
        (cal, calib_facts), calib_src = read_rectified_calibration(calib_file, frames), str(calib_file)
    rectified = _run_rectification(run_settings)
    if rectified is not None:  # the predictions are in the rectified left view, the poses the physical camera's
        if cal is None:
            cal, calib_src = rectified[0], f"{pred_root / 'run.json'} (rectified)"
        if traj is not None:
            traj = Trajectory(rectified_poses(traj.T_world_cam, rectified[1]), traj.timestamps)
    elif cal is None and run_settings is not None and isinstance(run_settings.get("calibration"), dict):
        try:  # the calibration the run used, at the size of its outputs
            cal, calib_src = StereoCalibration(**run_settings["calibration"]), str(pred_root / RUN_JSON)
        except InputError as err:  # a ValueError too: a calibration that is no calibration is said
            raise InputError(f"{pred_root / RUN_JSON}: {err}") from None
        except (TypeError, ValueError):
            cal = None
    if poses is not None and cal is None:
        raise InputError(f"poses {poses_src} given without a calibration: add --calib FILE")
    offset = calib_facts.disparity_offset if traj is not None and calib_facts is not None else 0.0
    if offset:
        raise InputError(doffs_fault(calib_src, offset,
                                     "the temporal metrics here would get wrong; evaluate without poses"))
    input_index = read_run_input_indices(pred_root) if pred_root is not None else {}
    input_names = read_run_left_inputs(pred_root) if pred_root is not None else {}
    return _Inputs(
        pred_dir=pred, pred_root=pred_root, run_settings=run_settings, gt_dir=gt_dir, occ_dir=occ,
        oov_dir=oov if occ is not None else None, flow_dir=flow, flow_valid_dir=flow_valid, poses=traj,
        poses_src=poses_src, calib=cal, calib_src=calib_src, input_index=input_index, input_names=input_names,
        gt_scene=gt_scene, occ_scene=occ_scene, noc_dir=noc_dir, calib_file=calib_file, calib_facts=calib_facts,
        poses_note=poses_note,
    )


def _poses_of_run_frames(inp: _Inputs, run: _RunFrames) -> Trajectory:
    """The poses of :attr:`_Inputs.poses` matched to the frames of the run in :attr:`_Inputs.pred_root`
    as the run matched them (:func:`~tcstereo_cli.run_poses.match_poses`): by its frames' times
    (run.json per_frame), their left inputs' frame numbers, or one a frame. ``run``: what it ran
    (:func:`_run_frames`), its frames those it finished. Called once the predictions and the ground
    truth are known to be of one size (:func:`_check_first_pair_size`): ground truth of another
    sequence is said as such, not as its pose file failing to fit the run.

    Raises:
        InputError: poses that fit none of match_poses' rules, naming the file and the run.
    """
    assert inp.poses is not None and inp.pred_root is not None
    used = run.frames
    recorded = [inp.input_index.get(i, i) for i in used]
    times = read_run_frame_times(inp.pred_root)
    ft = np.array([times[i] for i in used]) if all(i in times for i in used) else None
    stride = int(inp.run_settings["frames"]["stride"]) if inp.run_settings else 1
    max_dt = None  # one input frame's interval (the times are every stride-th frame's), or the poses'
    if ft is not None and len(ft) > 1 and inp.poses.timestamps is not None:
        max_dt = max(float(np.median(np.diff(ft))) / stride, time_tolerance(inp.poses.timestamps) or 0.0)
    left = ((inp.run_settings or {}).get("inputs") or {}).get("left") or {}
    return Trajectory(match_poses(inp.poses, run.input_frames, used, ft, recorded, str(inp.poses_src),
                                  f"the run in {inp.pred_root} ({left.get('path', 'its input')})", max_dt))


def _check_first_pair_size(inp: _Inputs, idx: int, pred_path: Path, gt_path: Path) -> None:
    """Refuse a prediction and its ground truth of different frame sizes by the first frame scored
    (``idx``, its files read once more), before anything else is fitted to either: the calibration to
    the predictions' size, a pose file to the run's frames. Ground truth of another sequence (or a run
    at another ``--scale``) is then said as such, naming both files, not as the pose file or
    calibration it comes with failing to fit.

    Raises:
        InputError: e.g. ``"frame 0 (prediction out/disp/000000.png, ground truth seq/disp/000000.npy):
            the prediction is 320x240, the ground truth 160x120"``; a file that cannot be read.
    """
    try:
        _check_same_size(_read_map(pred_path).shape, _read_map(gt_path).shape)
    except InputError as err:  # named by the files paired, as the frame loop names them
        raise InputError(f"{_frame_label(inp, idx, pred_path, gt_path)}: {err}") from None


def _check_same_size(pred_hw: tuple[int, ...], gt_hw: tuple[int, ...]) -> None:
    """Refuse a prediction ``[H, W]`` and its ground truth of different sizes (the caller names the files).

    Raises:
        InputError: ``"the prediction is 320x240, the ground truth 160x120"``.
    """
    if pred_hw != gt_hw:
        raise InputError(f"the prediction is {pred_hw[1]}x{pred_hw[0]}, the ground truth {gt_hw[1]}x{gt_hw[0]}")


def _mask_values(path: Path, shape: tuple[int, int], what: str) -> np.ndarray:
    """A PNG mask's values ``[H, W]`` (the first channel of a colour one)."""
    import cv2

    m = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if m is None:
        raise InputError(f"{path}: cannot read {what} mask")
    if m.ndim == 3:
        m = m[..., 0]
    if m.shape != shape:
        raise InputError(f"{path}: {what} mask is {m.shape[1]}x{m.shape[0]}, the disparity maps are {shape[1]}x{shape[0]}")
    return m


def _read_mask(path: Path, shape: tuple[int, int], what: str) -> np.ndarray:
    """A uint8 PNG mask (255 = set) as bool ``[H, W]``."""
    return _mask_values(path, shape, what) > 127


def _read_occlusion(path: Path, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray | None]:
    """An occlusion mask as ``(occluded, non-occluded)``, bool ``[H, W]``; non-occluded None when it
    is every other pixel.

    A file named ``mask0nocc*`` (Middlebury, ETH3D) means 255 = non-occluded, 128 = occluded and 0
    no ground truth (Middlebury: in neither region) or, in a mask without 128 (ETH3D's), occluded.
    Any other mask: 255 (above 127) = occluded, below = not.

    Raises:
        InputError: unreadable, of another size than the disparity, or, not named ``mask0nocc*``,
            holding only the values 0, 128 and 255 with 128 among them (a renamed Middlebury mask,
            which would be read inverted).
    """
    m = _mask_values(path, shape, "occlusion")
    if path.name.lower().startswith("mask0nocc"):
        if (m == 128).any():
            return m == 128, m == 255
        return m <= 127, None
    values = np.unique(m)
    if 128 in values and set(values.tolist()) <= {0, 128, 255}:
        listed = [str(v) for v in values.tolist()]
        held = " and ".join([", ".join(listed[:-1]), listed[-1]] if len(listed) > 1 else listed)
        raise InputError(f"{path}: occlusion mask with the values {held}, those of a "
                         "Middlebury mask0nocc.png (255 = non-occluded, 128 = occluded, 0 = no ground truth); eval reads "
                         "a mask so only when named mask0nocc*.png (mask0nocc_000012.png for frame 12), any other as "
                         "255 (above 127) = occluded, below = not")
    return m > 127, None


def _read_map(path: Path, stored: bool = False) -> np.ndarray:
    """:func:`~tcstereo_cli.io.disparity.read_disparity` (with ``stored``: the values as stored,
    :func:`~tcstereo_cli.io.disparity.read_stored_disparity`), refusing a PNG that is not a KITTI
    disparity map (Sintel's RGB-encoded one) by the formats eval reads."""
    try:
        return read_stored_disparity(path) if stored else read_disparity(path)
    except InputError:
        if path.suffix.lower() != ".png" or not path.is_file():
            raise
        import cv2

        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if img is None or (img.dtype == np.uint16 and img.ndim == 2):
            raise
        channels = 1 if img.ndim == 2 else img.shape[2]
        sintel = img.dtype == np.uint8 and channels >= 3
        like = " (as Sintel's RGB-encoded disparity)" if sintel else ""
        how = f"; a Sintel disparity PNG holds {SINTEL_DECODING}" if sintel else ""
        bits = {np.dtype(np.uint8): "an 8-bit", np.dtype(np.uint16): "a 16-bit"}.get(img.dtype, f"a {img.dtype}")
        raise InputError(f"{path}: {bits} PNG of {plural(channels, 'channel')}{like} is not a disparity map eval reads: "
                         f"KITTI 16-bit single-channel PNG (value / 256 px), .npy or .pfm (float px){how}") from None


def _frame_occlusion(inp: _Inputs, idx: int, number: int, g: np.ndarray, occ_files: dict[int, Path] | None,
                     noc_files: dict[int, Path] | None) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Frame ``idx``'s ``(occluded, non-occluded or None: the rest)`` bool ``[H, W]``: from its
    occlusion mask (:func:`_read_occlusion`), or the pixels of ``g`` without a KITTI non-occluded
    ground truth; ``(None, None)`` without either. ``number``: its ground truth's frame number, by
    which the files are named (for messages)."""
    if occ_files is not None:
        if idx not in occ_files:
            raise InputError(f"no occlusion mask numbered {number} in {inp.occ_dir}")
        return _read_occlusion(occ_files[idx], g.shape)
    if noc_files is None:
        return None, None
    if idx not in noc_files:
        raise InputError(f"no non-occluded ground truth numbered {number} in {inp.noc_dir}")
    noc = _read_map(noc_files[idx])
    if noc.shape != g.shape:
        raise InputError(f"{noc_files[idx]}: non-occluded ground truth is {noc.shape[1]}x{noc.shape[0]}, "
                         f"the ground truth {g.shape[1]}x{g.shape[0]}")
    return valid_disparity(g) & ~valid_disparity(noc), None


def _mostly_occluded_note(accuracy: dict[str, dict[str, Any]], occ_files: dict[int, Path] | None,
                          occ_dir: Path | None) -> str | None:
    """A warning when occlusion masks not named ``mask0nocc*`` leave most scored pixels occluded,
    as an ETH3D mask0nocc.png (255 = non-occluded) under another name would; None otherwise."""
    if not occ_files or "occ" not in accuracy:
        return None
    if all(p.name.lower().startswith("mask0nocc") for p in occ_files.values()):
        return None
    n_all, n_occ = accuracy["all"]["n_valid"], accuracy["occ"]["n_valid"]
    if not n_all or n_occ <= 0.5 * n_all:
        return None
    return (f"the masks in {occ_dir} mark {100.0 * n_occ / n_all:.1f} % of the scored pixels occluded (255 = occluded): "
            "if they are ETH3D's or Middlebury's mask0nocc.png (255 = non-occluded) under other names, name them "
            "mask0nocc*.png (mask0nocc_000012.png for frame 12) to have them read so")


def _regions(pred: np.ndarray, g: np.ndarray, occ: np.ndarray | None, noc: np.ndarray | None,
             max_disp: float | None) -> dict[str, dict[str, float]]:
    """:func:`~tcstereo_cli.metrics.region_metrics`, with a non-occluded region ``noc`` other than ``~occ``."""
    if noc is None:
        return region_metrics(pred, g, occ=occ, max_disp=max_disp)
    return {"all": disparity_metrics(pred, g, max_disp=max_disp),
            "noc": disparity_metrics(pred, g, mask=noc, max_disp=max_disp),
            "occ": disparity_metrics(pred, g, mask=occ, max_disp=max_disp)}


def _tartanair_flows(folder: Path) -> tuple[list[Path], list[tuple[Path, int, int]]]:
    """A flow folder's ``.npy`` files, and those named as TartanAir's with the frames they name:
    ``(files, [(file, from frame, to frame)])``."""
    npy = sorted(p for p in folder.iterdir() if not p.name.startswith(".") and p.suffix.lower() == ".npy")
    return npy, [(p, int(m[1]), int(m[2])) for p in npy if (m := _TARTANAIR_FLOW.match(p.stem)) is not None]


def _flow_files(folder: Path) -> dict[int, Path]:
    """``{frame t: its flow file to t+1}`` in a flow folder: ``.npy`` files numbered by frame
    (``000012.npy``), else TartanAir's ``000012_000013_flow.npy`` when each pairs a frame with the
    next; empty when it holds neither (:func:`_no_flow_files` says what it holds)."""
    files = frame_files(folder, (".npy",))
    if files:
        return files
    named = _tartanair_flows(folder)[1]
    if not named or any(j != i + 1 for _, i, j in named):
        return {}
    return {i: p for p, i, _ in sorted(named, key=lambda n: n[1])}


def _no_flow_files(folder: Path) -> str:
    """The one-line refusal of a ``--flow`` folder :func:`_flow_files` found no flow in: what it holds
    and the names eval reads."""
    npy, named = _tartanair_flows(folder)
    apart = next(((p, i, j) for p, i, j in named if j != i + 1), None)
    if apart is not None:
        held = f"TartanAir-named flow of frames not one apart ({apart[0].name}: frame {apart[1]} to {apart[2]})"
    elif npy:
        held = f"{plural(len(npy), '.npy file')} without a frame number ending the name (e.g. {npy[0].name})"
    else:
        held = "no .npy file"
    return f"{folder}: no flow files (.npy): it holds {held}; eval reads {FLOW_NAMES}"


def _read_flow(path: Path, shape: tuple[int, int]) -> np.ndarray:
    """Ground-truth flow ``[H, W, 2]`` of ``shape`` from ``path`` (its header checked first,
    :func:`~tcstereo_cli.io.disparity.read_npy`)."""
    f = read_npy(path, "flow")
    if f.shape != (*shape, 2):
        raise InputError(f"{path}: flow must be [{shape[0]}, {shape[1]}, 2], got {list(f.shape)}")
    return f.astype(np.float64)


def _frame_mask(files: dict[int, Path] | None, idx: int, number: int, shape: tuple[int, int], what: str,
                folder: Path | None) -> np.ndarray | None:
    """Frame ``idx``'s mask of ``files`` (``number``: its ground truth's frame number, for messages)."""
    if files is None:
        return None
    if idx not in files:
        raise InputError(f"no {what} mask numbered {number} in {folder}")
    return _read_mask(files[idx], shape, what)


def _score_frame(inp: _Inputs, idx: int, number: int, pred: np.ndarray, gpath: Path,
                 occ_files: dict[int, Path] | None, noc_files: dict[int, Path] | None,
                 oov_files: dict[int, Path] | None, max_disp: float | None,
                 ) -> tuple[np.ndarray, np.ndarray | None, dict[str, dict[str, float]], int]:
    """Read frame ``idx``'s ground truth ``gpath`` (whose frame number, ``number``, names its masks)
    and masks, and score its prediction ``pred`` (``[H, W]``, holes 0): ``(ground truth, occluded
    pixels or None, metrics per region, how many ground-truth values are negative)``; those, as NaN
    and infinite ones, are no ground truth (0).

    Raises:
        InputError: a file that cannot be read, is missing or is of another size; the caller names
            the frame and its files.
    """
    stored = _read_map(gpath, stored=True)
    with np.errstate(invalid="ignore"):
        negative = int(np.count_nonzero(stored < 0))
    g = disparity_of(stored)
    _check_same_size(pred.shape, g.shape)
    occ, noc = _frame_occlusion(inp, idx, number, g, occ_files, noc_files)
    out_of_view = _frame_mask(oov_files, idx, number, g.shape, "out-of-view", inp.oov_dir)
    if occ is not None and out_of_view is not None:
        occ |= out_of_view
        noc = None if noc is None else noc & ~out_of_view
    return g, occ, _regions(pred, g, occ, noc, max_disp), negative


# ----------------------------------------------------------------------------- evaluation

@dataclass
class _Frame:
    index: int
    pred: np.ndarray
    gt: np.ndarray | None
    occ: np.ndarray | None
    pred_path: Path


def _pose_read_as(inp: _Inputs, idx: int, reading: Callable[[np.ndarray], np.ndarray] | None = None) -> np.ndarray:
    """Frame ``idx``'s pose (:func:`_pose_of`), or what it would be with the pose file read as
    ``reading`` (one of :data:`~tcstereo_cli.geometry.pose_check.READINGS`) says: applied to the pose of
    the physical camera, from which a rectified run's poses are the rectified camera's."""
    T = _pose_of(inp.poses, idx, inp.poses_src)
    if reading is None:
        return T
    rectified = _run_rectification(inp.run_settings)
    if rectified is None:
        return reading(T)
    R1 = rectified[1]
    return rectified_poses(reading(T @ make_pose(R1, np.zeros(3)))[None], R1)[0]


@dataclass
class _PosesAgainstTruth:
    """Do the poses fit the ground truth? Checked on the first :data:`POSE_CHECK_PAIRS` pairs of frames
    with ground truth, without images: frame t+1's ground truth aligned to frame t as the predictions
    are (:func:`~tcstereo_cli.metrics.ground_truth_consistency`) matches frame t's (a median |Δd| of
    about 0) with poses that fit, and not with poses written otherwise than they are read (world-to-camera,
    other axes), which make the temporal metrics of a perfect prediction those of the poses.
    A pair whose poses do not fit is tried with the other :data:`~tcstereo_cli.geometry.pose_check.READINGS`."""

    #: ``(frame, next, median |Δd| as given, {other reading: its median}, tried only for a pair that does not fit)``
    pairs: list[tuple[int, int, float, dict[str, float]]] = field(default_factory=list)

    def add(self, inp: _Inputs, prev: _Frame, cur: _Frame, flow: np.ndarray | None, flow_valid: np.ndarray | None,
            max_disp: float | None) -> None:
        """Check the pair ``prev -> cur`` (aligned with ``flow`` and ``flow_valid`` when given, as its
        temporal metrics are), while fewer than :data:`POSE_CHECK_PAIRS` pairs with a pixel to judge by are."""
        if len(self.pairs) >= POSE_CHECK_PAIRS or prev.gt is None or cur.gt is None or prev.gt.shape != cur.gt.shape:
            return
        assert inp.calib is not None

        def median(reading: Callable[[np.ndarray], np.ndarray] | None) -> float:
            T_t, T_n = _pose_read_as(inp, prev.index, reading), _pose_read_as(inp, cur.index, reading)
            return ground_truth_consistency(prev.gt, cur.gt, T_t, T_n, inp.calib, flow_t_to_next=flow,
                                            flow_valid=flow_valid, max_disp=max_disp)["median_abs_dd"]

        given = median(None)
        if not math.isfinite(given):  # no pixel with ground truth in both frames
            return
        others = {} if given <= GT_CONSISTENT_PX else {
            name: median(read) for name, read in READINGS.items() if name != "as given"}
        self.pairs.append((prev.index, cur.index, given, others))

    def note(self, inp: _Inputs) -> str | None:
        """What eval says when the poses do not fit the ground truth on most pairs checked, naming the
        reading of the file under which they do, if one does; None when they fit (or nothing was checked)."""
        wrong = [p for p in self.pairs if p[2] > GT_CONSISTENT_PX]
        if 2 * len(wrong) <= len(self.pairs):
            return None
        figure = float(np.median([p[2] for p in wrong]))
        fitting = sorted((float(np.median([p[3][name] for p in wrong])), name) for name in wrong[0][3]
                         if all(p[3][name] <= GT_CONSISTENT_PX for p in wrong))
        if fitting:
            hint = (f"read as {' or as '.join(name for _, name in fitting)}, the ground truth is consistent "
                    f"(median {fitting[0][0]:.3f} px): is that how it was written?")
        else:
            hint = ("no other reading of it (world-to-camera, quaternions in w x y z order) fits either: are they this "
                    "sequence's camera-to-world poses (T_world_cam) of the left camera, in metres, in its axes "
                    "(x right, y down, z forward; TartanAir's NED poses are not)?")
        return (f"the poses {inp.poses_src} do not fit the ground truth: aligned with them as the predictions are, "
                f"frame t+1's ground truth differs from frame t's by a median |Δd| of {figure:.2f} px in "
                f"{len(wrong)} of {plural(len(self.pairs), 'pair')} checked (frames {self.pairs[0][0]} to "
                f"{self.pairs[-1][1]}; about 0 with poses that fit), so the temporal metrics measure the poses as "
                f"much as the predictions; {hint}")


@dataclass
class _InView:
    """How many pixels of frame t the poses keep in view in frame t+1, over the pairs
    (:func:`~tcstereo_cli.metrics.pixels_in_view`, on a grid of one pixel in :data:`IN_VIEW_STRIDE`
    squared): of those with ground truth, else of those with a prediction. Poses in other units (millimetres read as metres) or of another sequence move the
    camera so far that none is, and the metrics aligned with them are NaN as if nothing were valid."""

    kept: int = 0  #: sampled pixels of frame t in view in frame t+1, over the pairs
    could: int = 0  #: sampled pixels of frame t with a disparity (ground truth, else prediction), over the pairs
    truth: bool = False  #: whether they are the pixels with ground truth
    medians: list[float] = field(default_factory=list)  #: frame t's median disparity per pair, px
    steps: list[float] = field(default_factory=list)  #: the camera's move per pair, in the poses' units

    def add(self, inp: _Inputs, prev: _Frame, T_t: np.ndarray, T_n: np.ndarray, max_disp: float | None) -> None:
        """Count the pair from ``prev`` (its ground truth, else its prediction) with the poses ``T_t``
        and ``T_n`` (``[4, 4]`` camera-to-world)."""
        assert inp.calib is not None
        disp = prev.gt if prev.gt is not None else prev.pred
        # every IN_VIEW_STRIDE-th pixel of every IN_VIEW_STRIDE-th row, the calibration, disparities and
        # bound divided alike (pixel x is x / s there): a share, at 1/16 of the projection's time
        s, c = IN_VIEW_STRIDE, inp.calib
        grid = StereoCalibration(c.fx / s, c.fy / s, c.cx / s, c.cy / s, c.baseline_m)
        sampled = disp[::s, ::s] / s
        bound = None if max_disp is None else max_disp / s
        valid = valid_disparity(sampled, bound)
        if not valid.any():
            return
        self.kept += int(np.count_nonzero(pixels_in_view(sampled, T_t, T_n, grid, bound)))
        self.could += int(np.count_nonzero(valid))
        self.truth = prev.gt is not None
        self.medians.append(float(np.median(sampled[valid])) * s)
        self.steps.append(float(np.linalg.norm(relative_pose(T_t, T_n)[:3, 3])))

    def note(self, inp: _Inputs, result: EvalResult) -> str | None:
        """What eval says when the poses keep fewer than :data:`IN_VIEW_MIN_SHARE` of the pixels in view,
        with what the metrics of ``result`` counted, the camera's median step and the scene's median
        depth, and the likely cause; None otherwise (or where no pixel had a disparity)."""
        if not self.could or self.kept >= IN_VIEW_MIN_SHARE * self.could:
            return None
        assert inp.calib is not None
        n_self = sum(int(p["n_valid"]) for p in result.self_pairs)
        if result.pairs:
            counted = (f"the temporal metrics count {sum(int(p['all']['n_valid']) for p in result.pairs)} pixels, "
                       f"the self-consistency {n_self}")
        else:
            counted = f"the self-consistency counts {plural(n_self, 'pixel')}"
        share = "" if not self.kept else f" ({100.0 * self.kept / self.could:.2g} %)"
        depth = inp.calib.fx * inp.calib.baseline_m / float(np.median(self.medians))
        return (f"the poses {inp.poses_src} leave {'almost no' if self.kept else 'no'} pixel of frame t in view in "
                f"frame t+1: projected with them, {self.kept} of the {self.could} sampled pixels "
                f"{'with ground truth' if self.truth else 'with a prediction'}{share} in "
                f"{plural(len(self.steps), 'pair')} land in front of camera t+1 and within its frame ({counted}); "
                f"the camera moves a median {float(np.median(self.steps)):.3g} (the poses' units) from frame to frame, "
                f"the scene is a median {depth:.3g} m away (fx * baseline / disparity): are the poses in millimetres "
                "(or another unit) rather than metres, or of another sequence?")


def _dropped_pose_file_note(inp: _Inputs) -> str | None:
    """What eval says when PRED is a run that stopped using this same pose file (its contents' sha256
    as run.json ``settings.poses`` records it) as contradicting the images (run.json
    ``poses.dropped_from``); None otherwise."""
    recorded = ((inp.run_settings or {}).get("poses") or {}).get("sha256")
    path = Path(inp.poses_src) if inp.poses_src is not None else None
    if inp.pred_root is None or not isinstance(recorded, str) or path is None or not path.is_file():
        return None
    if _pose_file_sha256(path) != recorded:
        return None
    poses = (run_record(inp.pred_root / RUN_JSON)[0] or {}).get("poses")
    dropped = poses.get("dropped_from") if isinstance(poses, dict) else None
    if dropped is None:
        return None
    return (f"the run in {inp.pred_root} found this pose file ({path}) contradicting its images and ran without it "
            f"from input frame {dropped} on (run.json poses.dropped_from); eval aligns the frames with it all the same")


def _check_one_pose_per_frame(traj: Trajectory, src: str | None, pred_dir: Path, frames: Collection[int],
                              gt_frames: Collection[int] | None) -> None:
    """Refuse poses that a folder of predictions without frame times (no run.json) cannot pair with its
    frames: pose ``i`` is frame ``i``'s, so the file must hold a pose for each frame number up to the
    last prediction's (or the last ground truth's); one of another length (a pose file at another
    rate) would need the frames' times to be matched.

    Raises:
        InputError: e.g. ``"p.txt: 29 poses for 8 frames, and pred has no frame times (no run.json) ..."``.
    """
    n_frames = max(frames) + 1
    if len(traj) == n_frames or (gt_frames and len(traj) == max(gt_frames) + 1):
        return
    raise InputError(
        f"{src}: {plural(len(traj), 'pose')} for {plural(n_frames, 'frame')}, and {pred_dir} has no frame times "
        "(no run.json) to match them by time; pass the tcstereo run folder, whose run.json has them, or a file of "
        "one pose per frame (pose i for frame i)"
    )


def _pose_of(traj: Trajectory, idx: int, src: str | None) -> np.ndarray:
    if idx >= len(traj):
        raise InputError(f"{src}: {plural(len(traj), 'pose')}, but frame {idx} needs pose {idx} (one pose per frame, by index)")
    return traj[idx]


def _times_disagree(est: Trajectory, ref: Trajectory) -> bool:
    """Whether trajectories of the same length both carry times and some pose ``i`` of one is
    farther in time from pose ``i`` of the other than :func:`time_tolerance` (so pairing them by
    index would pair poses of different times)."""
    if est.timestamps is None or ref.timestamps is None or len(est) != len(ref):
        return False
    tol = time_tolerance(est.timestamps, ref.timestamps) or 0.0
    # times written as decimals are not exact in binary: allow that much, as select_poses does
    return bool(np.any(np.abs(est.timestamps - ref.timestamps) > tol * (1 + 1e-9)))


def _times_overlap(est: Trajectory, ref: Trajectory) -> bool:
    """Whether two timed trajectories' time spans overlap, within :func:`time_tolerance` (times of
    different clocks, such as a made-up 10 Hz one against a recording's, do not)."""
    assert est.timestamps is not None and ref.timestamps is not None
    tol = (time_tolerance(est.timestamps, ref.timestamps) or 0.0) * (1 + 1e-9)
    return bool(est.timestamps.min() <= ref.timestamps.max() + tol and ref.timestamps.min() <= est.timestamps.max() + tol)


def _associate(est: Trajectory, est_name: str, ref: Trajectory, ref_name: str) -> tuple[Trajectory, Trajectory, str]:
    """Trajectories paired by time: each pose of the shorter one (the estimate when they are as
    long) with the nearest pose of the other, at most one pose interval of either away; poses of
    the shorter one outside the other's time span by more than half an interval (which would be
    paired with the other's first or last pose, of another time) are left out. Returns the pairs
    and a note saying how they were paired."""
    if est.timestamps is None or ref.timestamps is None:
        raise InputError(
            f"trajectory: {est_name} has {plural(len(est), 'pose')}, {ref_name} has {len(ref)}; they must match frame by "
            "frame, or both carry timestamps (TUM) to be paired by time"
        )
    max_dt = time_tolerance(est.timestamps, ref.timestamps) or 0.0
    swap = len(ref) < len(est)
    (short, short_name), (other, other_name) = ((ref, ref_name), (est, est_name)) if swap else \
        ((est, est_name), (ref, ref_name))
    assert short.timestamps is not None and other.timestamps is not None
    slack = max_dt / 2
    inside = (short.timestamps >= other.timestamps.min() - slack) & (short.timestamps <= other.timestamps.max() + slack)
    if inside.any():  # with none, select_poses says how far apart they are
        short = Trajectory(short.T_world_cam[inside], short.timestamps[inside])
    matched = select_poses(other, len(short), short.timestamps, max_dt=max_dt, where=other_name)
    note = (f"trajectory: {plural(len(short), 'pose')} of {short_name} paired by time with the nearest of {other_name} "
            f"(at most {max_dt:.4g} s apart)")
    if not inside.all():
        n_out = int((~inside).sum())
        note += (f"; {plural(n_out, 'pose')} of {short_name} outside {other_name}'s times "
                 f"({other.timestamps.min():.6f}-{other.timestamps.max():.6f} s) left out")
    return (matched, short, note) if swap else (short, matched, note)


def _other_rates_note(est: Trajectory, est_name: str, ref: Trajectory, ref_name: str) -> str | None:
    """What eval says when trajectories of as many poses, whose times disagree, are on clocks of other
    rates (a run's 0.04 s frame times, a 25 fps video's, against a reference's 0.1 s steps), so that
    pairing by time would pair several poses of one with one pose of the other: they are then
    paired by index, pose i with pose i. None when pairing by time is one-to-one (a reference
    shifted in time) or their steps are alike."""
    assert est.timestamps is not None and ref.timestamps is not None
    rates = clock_rates(est.timestamps, ref.timestamps)
    if rates is None:
        return None
    (a_name, b_name) = (est_name, ref_name) if rates.from_first else (ref_name, est_name)
    return (f"trajectory: {est_name} and {ref_name} hold {plural(len(est), 'pose')} each, but their clocks "
            f"run at different rates ({rates.step:.4g} s against {rates.other_step:.4g} s steps): paired "
            f"by time, {rates.times} poses of {a_name} would meet only {rates.met} of {b_name}; they are paired by "
            "index (pose i with pose i)")


def _trajectory_section(est_src: PoseInput, ref_src: PoseInput, pose_format: str | None,
                        run: _RunFrames | None = None) -> tuple[dict[str, Any], list[str]]:
    """ATE and RPE of ``est`` against ``ref``, and notes on how their poses were paired and on a Sim3
    ATE left undefined (:func:`_sim3_undefined_note`: ``"ate_sim3": None``). ``run``:
    the frames of the ``tcstereo run`` whose poses ``est`` are (:func:`_run_frames`); a reference
    with one pose per input frame is then cut to those frames. Poses are paired by index, or by
    time (:func:`_associate`) when the lengths differ or both carry times that disagree, but not
    when as many poses are on clocks of other rates (:func:`_other_rates_note`)."""
    est, est_name = _load_poses(est_src, pose_format)
    ref, ref_name = _load_poses(ref_src, None)
    cut = run is not None and len(ref) == run.input_frames and len(est) == len(run.frames) != len(ref)
    if cut:  # the run's frames are the reference's by index: paired so, whatever their clocks
        assert run is not None
        ts = None if ref.timestamps is None else ref.timestamps[run.frames]
        ref = Trajectory(ref.T_world_cam[run.frames], ts)
    disagree = not cut and _times_disagree(est, ref)
    notes = []
    if disagree and not _times_overlap(est, ref):
        disagree = False
        assert est.timestamps is not None and ref.timestamps is not None
        notes.append(f"trajectory: the times of {est_name} ({est.timestamps[0]:.6f}-{est.timestamps[-1]:.6f} s) and "
                     f"{ref_name} ({ref.timestamps[0]:.6f}-{ref.timestamps[-1]:.6f} s) do not overlap (other clocks): "
                     f"their {plural(len(est), 'pose')} are paired by index")
    associated = len(est) != len(ref) or disagree
    shorter = (est_name, len(est)) if len(est) <= len(ref) else (ref_name, len(ref))
    if associated and len(est) == len(ref) and (note := _other_rates_note(est, est_name, ref, ref_name)):
        associated = False  # pose i is frame i's, whatever rate each clock runs at
        notes.append(note)
    if associated:
        est, ref, note = _associate(est, est_name, ref, ref_name)
        notes.append(note)
    if len(est) < 2:
        what = (f"{shorter[0]} has {plural(shorter[1], 'pose')}" if shorter[1] < 2
                else f"only {plural(len(est), 'pose')} of {est_name} and {ref_name} pair up in time")
        raise InputError(f"trajectory: {what}; need at least 2")
    out: dict[str, Any] = {"est": est_name, "ref": ref_name, "pairs": len(est), "associated_by_time": associated}
    out["ate_se3"] = absolute_trajectory_error(est.T_world_cam, ref.T_world_cam, "se3")
    still = [name for name, T in (("reference", ref), ("estimate", est)) if centres_coincide(T.T_world_cam)]
    if still:  # no scale relates a point to a path (against a still reference the fit shrinks the estimate to it)
        out["ate_sim3"] = None
        notes.append(_sim3_undefined_note(still))
    else:
        out["ate_sim3"] = absolute_trajectory_error(est.T_world_cam, ref.T_world_cam, "sim3")
    out["rpe"] = relative_pose_error(est.T_world_cam, ref.T_world_cam)
    return out, notes


def _sim3_undefined_note(still: list[str]) -> str:
    """The note that the Sim3 ATE is undefined as the camera centres of the trajectories ``still``
    (``"reference"``, ``"estimate"`` or both) all coincide
    (:func:`~tcstereo_cli.trajectory_metrics.centres_coincide`)."""
    which = "both trajectories" if len(still) == 2 else f"the {still[0]}"
    return (f"trajectory: ATE Sim3 is undefined, as the camera centres of {which} all coincide (a camera that turns in "
            "place or stands still): no scale relates a point to a path (ATE SE3 still applies)")


@dataclass
class _NonDisparity:
    """The prediction values that are no disparity, counted over the frames read: NaN, infinite and
    negative values of a .npy or .pfm file, which :func:`~tcstereo_cli.io.disparity.read_disparity`
    turns into holes (0) and eval scores so."""

    nan: int = 0
    inf: int = 0
    negative: int = 0
    unscored: int = 0  # of them, those where there is no ground truth to score them against
    frames: int = 0
    first: tuple[int, Path] | None = None  # the first frame holding one, and its prediction file

    def count(self, idx: int, path: Path, stored: np.ndarray, scored: np.ndarray | None = None) -> None:
        """Add frame ``idx``'s prediction, read from ``path``: ``stored``, its values as stored
        (:func:`~tcstereo_cli.io.disparity.read_stored_disparity`; a PNG holds none of these).
        ``scored``: the pixels with ground truth scored (``[H, W]`` bool), None without ground truth."""
        if path.suffix.lower() not in (".npy", ".pfm"):
            return
        d = np.asarray(stored, dtype=np.float64)
        inf = np.isinf(d)
        with np.errstate(invalid="ignore"):
            negative = (d < 0) & ~inf
        none = np.isnan(d) | inf | negative
        counts = (int(np.count_nonzero(np.isnan(d))), int(np.count_nonzero(inf)), int(np.count_nonzero(negative)))
        if any(counts):
            self.nan, self.inf, self.negative = (a + b for a, b in zip((self.nan, self.inf, self.negative), counts))
            if scored is not None and scored.shape == d.shape:
                self.unscored += int(np.count_nonzero(none & ~scored))
            self.frames += 1
            self.first = self.first or (idx, path)

    def note(self, inp: _Inputs, scored: bool) -> str | None:
        """What eval says of them (``scored``: against ground truth, else only in the self-consistency);
        None when there were none."""
        if self.first is None:
            return None
        kinds = ", ".join(f"{n} {what}" for n, what in ((self.nan, "NaN"), (self.inf, "infinite"),
                                                        (self.negative, "negative")) if n)
        total = self.nan + self.inf + self.negative
        held = total - self.unscored  # where there is ground truth
        how = "they are taken as holes (left out of the self-consistency)"
        if scored and not self.unscored:
            how = "they are scored as holes (disparity 0, with their full error)"
        elif scored and not held:
            how = "they lie where there is no ground truth, which the accuracy does not score"
        elif scored:
            how = (f"the {held} with ground truth {inflect(held, 'is', 'are')} scored as "
                   f"{inflect(held, 'a hole', 'holes')} (disparity 0, with the full error), the other {self.unscored} "
                   f"{inflect(self.unscored, 'lies', 'lie')} where there is none, which the accuracy does not score")
        return (f"{plural(total, 'prediction pixel')} in {plural(self.frames, 'frame')} hold no disparity ({kinds}), "
                f"the first in {_frame_label(inp, self.first[0], self.first[1])}: {how}")


def _consecutive(truth: dict[int, int], i: int, j: int) -> bool:
    """Whether frames ``i`` and ``j`` are consecutive, in the ground truth too (``truth``: a run's
    :func:`_truth_frames`, empty otherwise), so that the flow from ``i`` to ``i+1`` is ``i``'s to ``j``."""
    return j == i + 1 and truth.get(j, j) == truth.get(i, i) + 1


def _flow_use(inp: _Inputs, pairs: list[dict[str, Any]], flow_files: dict[int, Path] | None,
              fvalid_files: dict[int, Path] | None, truth: dict[int, int],
              label: Callable[[int], str]) -> tuple[list[str], str | None]:
    """What eval says of the ground-truth flow in the temporal ``pairs``: ``(notes, why it was not used)``.

    Notes on pairs aligned by the poses instead (frames not consecutive, as a ``--stride 2`` run's;
    adjacent frames without a flow file) and on flow taken without a validity mask; the reason is the
    first such note when no pair used the flow, None when one did (or there is no flow or pair).
    ``label``: frame -> how a message names it (:func:`_frame_label`).
    """
    if flow_files is None or not pairs:
        return [], None
    assert inp.flow_dir is not None
    notes = []
    apart = [p for p in pairs if not _consecutive(truth, p["frame"], p["next"])]
    if apart:
        frames = (inp.run_settings or {}).get("frames")
        stride = frames.get("stride") if isinstance(frames, dict) else None
        frames_of = sorted({i for p in pairs for i in (p["frame"], p["next"])})
        left_out = _frames_left_out(inp, frames_of) if truth and inp.input_index else None
        why = (f"the run's --stride {stride}" if isinstance(stride, int) and stride > 1
               else left_out or "frames left out between them")
        if len(apart) == len(pairs):
            notes.append(f"the scored frames are not consecutive ({why}): the flow in {inp.flow_dir}, from each frame "
                         "to the next, is not used; each pair is aligned with the ground-truth disparity and the poses")
        else:
            notes.append(f"{plural(len(apart), 'pair')} of frames not consecutive ({why}), the first from frame "
                         f"{apart[0]['frame']} to {apart[0]['next']}, aligned with the ground-truth disparity and the poses, not the flow "
                         f"in {inp.flow_dir}")
    unflowed = [p["frame"] for p in pairs if p["alignment"] == "projection"
                and _consecutive(truth, p["frame"], p["next"])]
    if unflowed:
        notes.append(f"{plural(len(unflowed), 'pair')} of adjacent frames without a flow file in {inp.flow_dir}, "
                     f"aligned by the poses instead; the first from {label(unflowed[0])}")
    flowed = [p["frame"] for p in pairs if p["alignment"] == "flow"]
    unmasked = [i for i in flowed if fvalid_files is None or i not in fvalid_files]
    if unmasked and inp.flow_valid_dir is None:
        tartanair = ", and TartanAir's *_mask.npy beside it are not read" if any(inp.flow_dir.glob("*_mask.npy")) else ""
        notes.append(f"no flow validity masks beside the flow (looked for {inp.flow_dir.parent / 'flow_valid'}): every "
                     f"flow vector in {inp.flow_dir} is taken as valid{tartanair}")
    elif unmasked:
        notes.append(f"{plural(len(unmasked), 'pair')} aligned by flow without a validity mask in {inp.flow_valid_dir}, "
                     f"the first from {label(unmasked[0])}: every flow vector of those is taken as valid")
    return notes, (notes[0] if notes and not flowed else None)


def _check_path_argument(name: str, value: object, optional: bool = True) -> None:
    """Refuse a value of :func:`evaluate`'s folder parameter ``name`` that is no path (``str`` or
    ``os.PathLike``; ``None`` where ``optional``), which would fail deep inside as a TypeError.

    Raises:
        InputError: e.g. ``"gt: expected a folder path, got dict"``.
    """
    if (value is not None or not optional) and not isinstance(value, (str, os.PathLike)):
        raise InputError(f"{name}: expected a folder path, got {type(value).__name__}")


def _pose_argument(name: str, value: PoseArgument | None) -> PoseInput | None:
    """:func:`evaluate`'s pose parameter ``name`` (``poses``, ``est_poses``, ``ref_poses``) as
    :func:`_load_poses` takes it: a path or a :class:`Trajectory` as given, an array or a list of
    ``4x4`` arrays as one ``[N, 4, 4]`` float64 array; ``None`` as given.

    Raises:
        InputError: another type (``"poses: expected a pose file path, a Trajectory or an [N, 4, 4] array
            of T_world_cam poses, got dict"``), or an array of another shape or of no numbers.
    """
    if value is None or isinstance(value, (str, Trajectory)):
        return value
    if isinstance(value, os.PathLike):
        return Path(value)
    what = "a pose file path, a Trajectory or an [N, 4, 4] array of T_world_cam poses"
    if not isinstance(value, (np.ndarray, list, tuple)):
        raise InputError(f"{name}: expected {what}, got {type(value).__name__}")
    try:
        T = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected {what}, got {type(value).__name__}, which is no array of numbers") from None
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise InputError(f"{name}: expected {what}, got {type(value).__name__} of shape {list(T.shape)}")
    return T


def _check_calib_argument(calib: object) -> None:
    """Refuse a ``calib`` of :func:`evaluate` that is neither a path nor a :class:`StereoCalibration`
    (a dict of its values is told how to make one).

    Raises:
        InputError: e.g. ``"calib: expected a calibration file path or a StereoCalibration, got dict ..."``.
    """
    if calib is None or isinstance(calib, (str, os.PathLike, StereoCalibration)):
        return
    hint = (" (make one of its values: StereoCalibration(fx=..., fy=..., cx=..., cy=..., baseline_m=...))"
            if isinstance(calib, dict) else "")
    raise InputError(f"calib: expected a calibration file path or a StereoCalibration, "
                     f"got {type(calib).__name__}{hint}")


def _temporal_skipped_note(inp: _Inputs) -> str:
    """Why the temporal metrics were skipped, naming what is missing (poses, a calibration) and what
    to pass: ``--gt`` a sequence folder, whose poses and calibration are taken, or ``--poses`` (a
    run's own estimate, ``RUN/poses_tum.txt``, where it has one; the pose file the run used, where it
    was not taken: :func:`_run_pose_file`) and ``--calib``."""
    missing = [what for what, absent in (("poses", inp.poses is None), ("a calibration", inp.calib is None)) if absent]
    held = "" if len(missing) == 2 else (f" (the calibration is {inp.calib_src})" if inp.poses is None
                                         else f" (the poses are {inp.poses_src})")
    own = inp.pred_root / "poses_tum.txt" if inp.pred_root is not None else None
    recorded = _run_pose_file(inp.run_settings) if inp.poses is None else None
    given = []
    if recorded is not None and recorded.unusable is not None:  # the run's pose file, not taken
        given.append(f"--poses FILE ({recorded.unusable})")
    elif inp.poses is None:
        given.append("--poses FILE" + (f" (such as {own}, the run's estimated poses)" if own and own.is_file() else ""))
    if inp.calib is None:
        given.append("--calib FILE")
    to_pass = " and ".join(given) + (" for the self-consistency of the predictions" if inp.gt_dir is None else "")
    if inp.gt_dir is None:  # a sequence folder brings the poses and the calibration the ground truth is of
        to_pass = (f"--gt a sequence folder (its poses_tum.txt and calib.json are used) for the consistency "
                   f"against the ground truth, or {to_pass}")
    return f"temporal metrics skipped: they need {' and '.join(missing)}{held}: pass {to_pass}"


def _check_max_disp_argument(max_disp: object) -> None:
    """Refuse a ``max_disp`` of :func:`evaluate` that is no number of pixels, or not positive.

    Raises:
        InputError: no number (a bool is none), e.g. ``"max_disp: expected a number of pixels, got str '4'"``.
        ValueError: a number that is not positive.
    """
    if max_disp is None:
        return
    if isinstance(max_disp, bool) or not isinstance(max_disp, numbers.Real):
        raise InputError(f"max_disp: expected a number of pixels, got {type(max_disp).__name__} {max_disp!r}")
    if not max_disp > 0:
        raise ValueError(f"evaluate: max_disp must be positive, got {max_disp}")


def _trajectory_estimate(inp: _Inputs, est_poses: PoseInput | None, ref_poses: PoseInput | None,
                         pose_format: str | None) -> tuple[PoseInput | None, str | None]:
    """The estimated trajectory the trajectory metrics compare with ``ref_poses``, and the format to
    read it in: ``est_poses`` as given, in ``pose_format``; given only ``ref_poses``, a run folder's
    own ``poses_tum.txt``, which is TUM whatever format ``pose_format`` says. ``(None, pose_format)``
    given neither.

    Raises:
        InputError: a run without a ``poses_tum.txt`` given only ``ref_poses``; one of the two
            trajectories without the other.
    """
    run_poses = ref_poses is not None and est_poses is None and inp.pred_root is not None
    if run_poses:
        assert inp.pred_root is not None
        est_poses = _existing(inp.pred_root / "poses_tum.txt")
    if run_poses and est_poses is None:
        raise InputError(f"trajectory metrics need the estimated poses: {inp.pred_root} has no poses_tum.txt (written by "
                         "tcstereo run --poses auto); give them with --est-poses")
    if (est_poses is None) != (ref_poses is None):
        raise InputError("trajectory metrics need both the estimated and the reference poses (--est-poses and --ref-poses)")
    return est_poses, None if run_poses else pose_format


def _finished_predictions(inp: _Inputs, run: _RunFrames | None,
                          notes: list[str]) -> tuple[dict[int, Path], _RunFrames | None]:
    """The predictions to score, ``{frame: file}`` of :attr:`_Inputs.pred_dir`, and ``run`` (what the run
    in :attr:`_Inputs.pred_root` ran, None for another folder) with its frames those it finished: a run's
    frames are those its run.json frames_done records, as a file written after its last record may be
    partial. Appends to ``notes`` what :func:`unfinished_run_note` says of a run that did not finish.

    Raises:
        InputError: a folder without prediction files; a run that finished no frame.
    """
    pred_files = frame_files(inp.pred_dir)
    if not pred_files:
        raise InputError(no_frame_files(inp.pred_dir))
    done = read_run_frames_done(inp.pred_root) if run is not None and inp.pred_root is not None else None
    if done is None:
        return pred_files, run
    assert run is not None and inp.pred_root is not None
    if (note := unfinished_run_note(inp.pred_root, "only those are scored")) is not None:
        notes.append(note)
    pred_files = {i: f for i, f in pred_files.items() if i in done}
    run = run._replace(frames=[i for i in run.frames if i in done])
    if not pred_files:
        raise InputError(f"{inp.pred_root}: the run finished no frame (run.json frames_done is empty)")
    return pred_files, run


def _checked_ground_truth_files(inp: _Inputs) -> dict[int, Path] | None:
    """:func:`_ground_truth_files`, refused where eval does not read them (:func:`_check_ground_truth_format`)
    or there are none; None without ground truth.

    Raises:
        InputError: PNG ground truth eval does not read; a ground-truth folder without a usable file
            (:func:`_no_ground_truth` says what it holds).
    """
    gt_files = _ground_truth_files(inp)
    if gt_files is not None:
        assert inp.gt_dir is not None
        _check_ground_truth_format(inp.gt_dir, gt_files)
        if not gt_files:
            raise InputError(_no_ground_truth(inp.gt_dir))
    return gt_files


def _pair_run_with_ground_truth(inp: _Inputs, numbered: dict[int, Path], frames: list[int],
                                pred_files: dict[int, Path],
                                notes: list[str]) -> tuple[dict[int, Path], dict[int, int]]:
    """The ground truth of a run's ``frames`` (those it finished), by name or by number
    (:func:`_truth_frames`): ``({run frame: its ground-truth file}, {run frame: the frame number of its
    ground truth})``; ``numbered``: the ground-truth files by their own frame numbers
    (:func:`_ground_truth_files`), of which those of no frame of the run are left out. Appends to
    ``notes`` how pairing by name moved a frame (:func:`_name_pairing_note`), why the left inputs are
    not numbered as the frames step (:func:`_frames_left_out`) and how many ground-truth frames were
    left out.

    Raises:
        InputError: ground truth paired by name of which none is named as the run's left inputs.
    """
    truth, by_name = _truth_frames(inp, numbered, frames, pred_files)
    if by_name and not truth:
        first = inp.input_names[min(i for i in frames if i in inp.input_names)]
        raise InputError(f"{inp.gt_dir}: no ground truth is named as the run's left inputs (the first "
                         f"{first}; the ground truth's first {next(iter(numbered.values())).name}): none of "
                         "its frames has ground truth to be scored against")
    gt_files = _by_truth_frame(numbered, truth) or {}
    if by_name and (note := _name_pairing_note(inp, numbered, truth, frames, pred_files)) is not None:
        notes.append(note)
    left_out = _frames_left_out(inp, [i for i in frames if i in pred_files]) if inp.input_index else None
    if left_out is not None:
        notes.append(f"{left_out}: each of the run's frames is scored against the ground truth of its "
                     "left input frame (run.json per_frame left_input_index)")
    if skipped := len(numbered) - len(gt_files):
        notes.append(f"{plural(skipped, 'ground-truth frame')} outside the run's frames ignored")
    return gt_files, truth


def _check_ground_truth_pairs(inp: _Inputs, gt_files: dict[int, Path], pred_files: dict[int, Path],
                              notes: list[str]) -> None:
    """Check the predictions against the ground truth each frame is scored against (``gt_files``,
    ``{frame: file}``): the sizes of the first pair (:func:`_check_first_pair_size`) and a prediction
    for every ground-truth frame. Appends to ``notes`` how many predictions without ground truth are
    ignored, naming the first.

    Raises:
        InputError: a first pair of different sizes; a ground-truth frame without a prediction.
    """
    if (first := next((i for i in gt_files if i in pred_files), None)) is not None:
        _check_first_pair_size(inp, first, pred_files[first], gt_files[first])
    for idx, gpath in gt_files.items():
        if idx not in pred_files:
            raise InputError(f"{_frame_label(inp, idx)}: no prediction in {inp.pred_dir} for ground truth {gpath}")
    extra = sorted(set(pred_files) - set(gt_files))
    if extra:
        first_extra = _frame_label(inp, extra[0], pred_files[extra[0]])
        notes.append(f"{plural(len(extra), 'prediction')} without ground truth ignored, the first: {first_extra}")


def _fit_calibration(inp: _Inputs, pred_files: dict[int, Path], result: EvalResult) -> _Inputs:
    """``inp`` with a calibration read from a file (:attr:`_Inputs.calib_file`), whatever its name,
    fitted to the size of the predictions (:func:`calibration_for_size`), ``result`` told: its notes
    how it was fitted and what to warn of (:func:`calibration_warnings`), its ``inputs["calibration"]``
    the fitted one. ``inp`` as it is for a calibration of no file, or none.

    Raises:
        InputError: a calibration for frames of another aspect ratio; a first prediction that cannot be read.
    """
    if inp.calib is None or inp.calib_file is None or not inp.calib_file.is_file():
        return inp
    size = _read_map(pred_files[min(pred_files)]).shape
    fitted, fit = calibration_for_size(inp.calib, str(inp.calib_file), size, inp.calib_facts)
    result.notes += fit + calibration_warnings(fitted, size)
    result.inputs["calibration"] = fitted.to_dict()
    return replace(inp, calib=fitted)


class _FrameFiles(NamedTuple):
    """The masks and the flow of the frames scored, ``{frame: file}`` each (:func:`_mask_and_flow_files`);
    None where there are none."""

    occ: dict[int, Path] | None  #: occlusion masks (a scene's mask0nocc.png as frame 0's)
    noc: dict[int, Path] | None  #: KITTI's non-occluded ground truth, where there are no occlusion masks
    oov: dict[int, Path] | None  #: a sequence's out-of-view masks, with its occlusion masks
    flow: dict[int, Path] | None  #: the ground-truth flow from each frame to the next (:func:`_flow_files`)
    flow_valid: dict[int, Path] | None  #: the flow's validity masks


def _mask_and_flow_files(inp: _Inputs, scored: bool, flow_given: bool,
                         truth: dict[int, int] | None) -> _FrameFiles:
    """The mask and flow files of ``inp``'s folders (:class:`_FrameFiles`), the masks only where there
    is ground truth (``scored``); ``truth``: a run's ``{frame: the frame number of its ground truth}``
    (:func:`_truth_frames`), by which the files are numbered and which renumbers them by the run's
    frames (:func:`_by_truth_frame`); None for another folder.

    Raises:
        InputError: a flow folder given (``flow_given``) that holds no flow (:func:`_no_flow_files`).
    """
    occ_files = noc_files = None
    if scored and inp.occ_scene is not None:
        occ_files = {0: inp.occ_scene}
    elif scored and inp.occ_dir is not None:
        occ_files = frame_files(inp.occ_dir, (".png",))
    elif scored and inp.noc_dir is not None:
        noc_files = frame_files(inp.noc_dir)
    oov_files = frame_files(inp.oov_dir, (".png",)) if inp.oov_dir is not None and occ_files is not None else None
    flow_files = _flow_files(inp.flow_dir) if inp.flow_dir is not None else None
    if flow_given and not flow_files:
        assert inp.flow_dir is not None
        raise InputError(_no_flow_files(inp.flow_dir))
    fvalid_files = frame_files(inp.flow_valid_dir, (".png",)) if inp.flow_valid_dir is not None else None
    if truth is None:
        return _FrameFiles(occ=occ_files, noc=noc_files, oov=oov_files, flow=flow_files, flow_valid=fvalid_files)
    return _FrameFiles(occ=_by_truth_frame(occ_files, truth), noc=_by_truth_frame(noc_files, truth),
                       oov=_by_truth_frame(oov_files, truth), flow=_by_truth_frame(flow_files, truth, flow=True),
                       flow_valid=_by_truth_frame(fvalid_files, truth))


def _score_frames(result: EvalResult, inp: _Inputs, indices: list[int], pred_files: dict[int, Path],
                  gt_files: dict[int, Path] | None, truth: dict[int, int], files: _FrameFiles, temporal_ok: bool,
                  max_disp: float | None) -> dict[str, Any]:
    """Read and score the frames ``indices`` in order, two held in memory at a time: each frame's
    accuracy against its ground truth (``gt_files``; None: none) into ``result.frames``, and with
    poses and a calibration (``temporal_ok``) each pair of successive frames' temporal metrics and
    self-consistency (:func:`_pair_metrics`) into ``result.pairs`` and ``result.self_pairs``; then
    the notes on what was met on the way into ``result.notes``: prediction values that are no
    disparity (:class:`_NonDisparity`), negative ground truth (:func:`_negative_truth_note`), poses
    that do not fit the ground truth (:class:`_PosesAgainstTruth`) or keep no pixel in view
    (:class:`_InView`). ``truth``: a run's frames' ground-truth frame numbers (:func:`_truth_frames`),
    by which its masks are named; ``files``: the masks and the flow.

    Returns:
        The histogram of ``|d - g|`` over the valid ground-truth pixels, as :attr:`EvalResult.histogram`.
    Raises:
        InputError: a file that cannot be read, is missing or is of another size, naming the frame and
            its files; successive predictions of different sizes; too few poses.
    """
    hist = np.zeros(len(HIST_EDGES) - 1, dtype=np.int64)
    overflow = 0
    negative_truth: list[tuple[int, Path, int]] = []  # (frame, ground-truth file, its negative pixels)
    no_disparity = _NonDisparity()
    truth_check = _PosesAgainstTruth()
    in_view = _InView()
    prev: _Frame | None = None
    for idx in indices:
        ppath = pred_files[idx]
        g = occ = valid = None
        if gt_files is None:
            stored = _read_map(ppath, stored=True)
            pred = disparity_of(stored)
        else:
            gpath = gt_files[idx]
            try:
                stored = _read_map(ppath, stored=True)
                pred = disparity_of(stored)
                g, occ, regions, negative = _score_frame(inp, idx, truth.get(idx, idx), pred, gpath, files.occ,
                                                         files.noc, files.oov, max_disp)
            except InputError as err:  # named by the files paired, which a run's frame number does not tell
                raise InputError(f"{_frame_label(inp, idx, ppath, gpath)}: {err}") from None
            result.frames.append({"frame": idx, "pred": ppath, "gt": gpath, **regions})
            valid = valid_disparity(g, max_disp)
            if negative:
                negative_truth.append((idx, gpath, negative))
            err = np.abs(pred[valid].astype(np.float64) - g[valid])
            hist += np.histogram(err, bins=HIST_EDGES)[0]
            overflow += int(np.count_nonzero(err > HIST_EDGES[-1]))
        no_disparity.count(idx, ppath, stored, valid)
        cur = _Frame(idx, pred, g, occ, ppath)
        if prev is not None and temporal_ok:
            _pair_metrics(result, prev, cur, inp, files.flow, files.flow_valid, max_disp, truth_check, in_view)
        prev = cur

    for note in (no_disparity.note(inp, gt_files is not None), _negative_truth_note(inp, negative_truth),
                 truth_check.note(inp), in_view.note(inp, result)):
        if note is not None:
            result.notes.append(note)
    return {"edges": HIST_EDGES.tolist(), "counts": hist.tolist(), "overflow": overflow}


def _negative_truth_note(inp: _Inputs, negative_truth: list[tuple[int, Path, int]]) -> str | None:
    """What eval says of negative ground-truth values, which it does not score: ``negative_truth``,
    ``(frame, ground-truth file, how many of its pixels are negative)`` of each frame holding some,
    the first named; None where there are none."""
    if not negative_truth:
        return None
    n = sum(k for _, _, k in negative_truth)
    idx, gpath, _ = negative_truth[0]
    return (f"{plural(n, 'ground-truth pixel')} in {plural(len(negative_truth), 'frame')} "
            f"{inflect(n, 'is', 'are')} negative, the first in {_frame_label(inp, idx, gt=gpath)}: "
            "not scored, as a disparity is positive (x_left - x_right): negate a map stored with the "
            "other sign to score it (a dataset's -1 for no ground truth is rightly left out)")


def _summary(result: EvalResult, n_frames: int, max_disp: float | None, occ_files: dict[int, Path] | None,
             occ_dir: Path | None) -> dict[str, Any]:
    """The pooled metrics of ``result``'s frames and pairs (:attr:`EvalResult.summary`, with
    ``"n_frames"``: how many were evaluated, ``n_frames``), by :func:`~tcstereo_cli.metrics.aggregate`.
    Appends to ``result.notes`` when no ground-truth pixel was valid and when the occlusion masks
    (``occ_files``, of ``occ_dir``) leave most pixels occluded (:func:`_mostly_occluded_note`)."""
    summary: dict[str, Any] = {"n_frames": n_frames, "accuracy": None, "temporal": None, "self_consistency": None}
    if result.frames:
        regions = [r for r in ("all", "noc", "occ") if r in result.frames[0]]
        summary["accuracy"] = {r: aggregate([f[r] for f in result.frames], "disparity") for r in regions}
        if summary["accuracy"]["all"]["n_valid"] == 0:
            limit = "" if max_disp is None else f" or at least --max-disp {max_disp:g}"
            result.notes.append(f"no frame has a valid ground-truth pixel (0, negative or non-finite{limit} everywhere): "
                                "nothing was scored")
        if (note := _mostly_occluded_note(summary["accuracy"], occ_files, occ_dir)) is not None:
            result.notes.append(note)
    if result.pairs:
        regions = [r for r in ("all", "occ") if r in result.pairs[0]]
        summary["temporal"] = {r: aggregate([p[r] for p in result.pairs], "temporal") for r in regions}
    if result.self_pairs:
        summary["self_consistency"] = aggregate(
            [{k: v for k, v in p.items() if k not in ("frame", "next")} for p in result.self_pairs], "temporal"
        )
    return summary


def evaluate(
    pred_dir: str | Path,
    gt: str | Path | None = None,
    occ_dir: str | Path | None = None,
    poses: PoseArgument | None = None,
    calib: CalibInput | None = None,
    max_disp: float | None = None,
    flow_dir: str | Path | None = None,
    pose_format: str | None = None,
    est_poses: PoseArgument | None = None,
    ref_poses: PoseArgument | None = None,
) -> EvalResult:
    """Evaluate predicted disparity maps (see the module docstring for the inputs).

    Args:
        pred_dir: folder of predictions, or a ``tcstereo run`` output folder.
        gt: sequence root or ground-truth disparity folder; ``None`` for
            self-consistency / trajectory only.
        occ_dir: folder of occlusion PNGs (255 = occluded), by frame index; files named ``mask0nocc*``
            as Middlebury / ETH3D mean them (:func:`_read_occlusion`); a scene folder: its mask0nocc.png.
        poses: ``T_world_cam`` of the left camera, one per frame by index (file, :class:`Trajectory`,
            ``[N, 4, 4]`` array or list of ``4x4`` arrays). ``None``: a sequence root's (``gt``), else
            those of the pose file a run folder was given, as its run.json records it, where that is
            unchanged (:func:`_run_pose_file`; a note names it, and the temporal metrics skipped
            note says why it was not taken).
        calib: calibration file or :class:`StereoCalibration`.
        max_disp: exclusive upper bound on valid ground truth, px (a positive number).
        flow_dir: folder of ground-truth flow ``.npy`` ``[H, W, 2]`` from frame ``t`` to ``t+1``, named
            by ``t`` or as TartanAir's (:func:`_flow_files`); a sibling ``flow_valid/`` folder of PNG masks
            is used when present (a note says when not). Where no pair could use it (frames not
            consecutive), ``inputs["flow"]`` is None and ``inputs["flow_unused"]`` says why.
        pose_format: the format of ``poses`` and ``est_poses`` (one of :data:`~tcstereo_cli.io.poses.PoseFormat`;
            ``None``: detect); not of a run's own ``poses_tum.txt``, taken when ``est_poses`` is not given.
        est_poses, ref_poses: trajectories to compare (ATE, RPE), given as ``poses``. With only
            ``ref_poses``, ``PRED/poses_tum.txt`` of a run folder is the estimate.
    Returns:
        :class:`EvalResult`.
    Raises:
        InputError: an argument of another type than the above (naming it), missing folders or files,
            a ground-truth frame without a prediction, mismatched shapes (naming both files), too few
            poses, poses without calibration, or nothing to evaluate.
    """
    for name, value in (("pred_dir", pred_dir), ("gt", gt), ("occ_dir", occ_dir), ("flow_dir", flow_dir)):
        _check_path_argument(name, value, optional=name != "pred_dir")
    poses, est_poses, ref_poses = (_pose_argument(name, value) for name, value in
                                   (("poses", poses), ("est_poses", est_poses), ("ref_poses", ref_poses)))
    _check_calib_argument(calib)
    _check_max_disp_argument(max_disp)
    inp = _resolve(pred_dir, gt, occ_dir, flow_dir, poses, pose_format, calib)
    result = EvalResult()
    result.inputs = {
        "pred": inp.pred_dir, "gt": inp.gt_scene or inp.gt_dir, "occ": inp.occ_scene or inp.occ_dir,
        "noc": inp.noc_dir, "oov": inp.oov_dir, "flow": inp.flow_dir,
        "flow_valid": inp.flow_valid_dir, "flow_unused": None, "poses": inp.poses_src, "calib": inp.calib_src,
        "calibration": inp.calib.to_dict() if inp.calib is not None else None, "max_disp": max_disp,
    }
    est_poses, est_format = _trajectory_estimate(inp, est_poses, ref_poses, pose_format)
    pred_files, run = _finished_predictions(inp, _run_frames(inp.run_settings), result.notes)
    gt_files = _checked_ground_truth_files(inp)

    # the frames paired with their ground truth, and the first pair checked for size, before the
    # calibration and the poses are fitted to them: ground truth of another sequence is said as such
    truth: dict[int, int] = {}  # a run's {frame: the frame number of its ground truth}
    if gt_files is not None:
        if run is not None:  # a run of part of the sequence answers for its own frames only
            gt_files, truth = _pair_run_with_ground_truth(inp, gt_files, run.frames, pred_files, result.notes)
        _check_ground_truth_pairs(inp, gt_files, pred_files, result.notes)
    indices = list(gt_files) if gt_files is not None else list(pred_files)
    inp = _fit_calibration(inp, pred_files, result)

    temporal_ok = inp.poses is not None and inp.calib is not None
    if temporal_ok and inp.poses_note is not None:
        result.notes.append(inp.poses_note)
    if temporal_ok and (note := _dropped_pose_file_note(inp)) is not None:
        result.notes.append(note)
    if gt_files is None and not temporal_ok and est_poses is None:
        why = _run_poses_not_taken(inp.pred_root, inp.run_settings) if inp.poses is None else None
        raise InputError("nothing to evaluate: give ground truth (--gt), or poses and calibration (--poses, --calib), "
                         "or trajectories (--est-poses, --ref-poses)" + (f" ({why})" if why is not None else ""))
    if poses is not None and inp.poses is not None and run is None:  # no run.json: no frame times to match by
        _check_one_pose_per_frame(inp.poses, inp.poses_src, inp.pred_dir, pred_files, gt_files)
    if inp.poses is not None and run is not None:  # matched to the frames as the run did
        inp = replace(inp, poses=_poses_of_run_frames(inp, run))
    if run is not None and not truth:  # not paired with ground truth: by its left inputs' frame numbers
        truth = _truth_frames(inp, None, run.frames)[0]
    files = _mask_and_flow_files(inp, gt_files is not None, flow_dir is not None, truth if run is not None else None)

    if not temporal_ok:
        result.notes.append(_temporal_skipped_note(inp))
    elif len(indices) < 2:
        result.notes.append("temporal metrics skipped: they need at least two frames")
    histogram = _score_frames(result, inp, indices, pred_files, gt_files, truth, files, temporal_ok, max_disp)
    result.summary = _summary(result, len(indices), max_disp, files.occ, inp.occ_dir)
    if result.frames:
        result.histogram = histogram
    notes, unused = _flow_use(inp, result.pairs, files.flow, files.flow_valid, truth,
                              lambda i: _frame_label(inp, i, pred_files[i], gt_files[i] if gt_files else None))
    result.notes += notes
    if unused is not None:  # named as the reason, not as an input the metrics used
        result.inputs.update(flow=None, flow_valid=None, flow_unused=unused)
    if est_poses is not None and ref_poses is not None:
        result.trajectory, notes = _trajectory_section(est_poses, ref_poses, est_format, run)
        result.notes += notes
    return result


def _pair_metrics(
    result: EvalResult,
    prev: _Frame,
    cur: _Frame,
    inp: _Inputs,
    flow_files: dict[int, Path] | None,
    fvalid_files: dict[int, Path] | None,
    max_disp: float | None,
    truth_check: _PosesAgainstTruth,
    in_view: _InView,
) -> None:
    """Temporal metrics (with ground truth) and self-consistency of the pair ``prev -> cur``, the
    check of the poses against its ground truth (``truth_check``, aligned as its temporal metrics are),
    and the count of the pixels they leave in view (``in_view``)."""
    assert inp.poses is not None and inp.calib is not None
    if prev.pred.shape != cur.pred.shape:
        raise InputError(f"frames {prev.index} and {cur.index}: predictions {prev.pred_path} and {cur.pred_path} "
                         f"differ in size ({prev.pred.shape[1]}x{prev.pred.shape[0]} vs {cur.pred.shape[1]}x{cur.pred.shape[0]})")
    T_t = _pose_of(inp.poses, prev.index, inp.poses_src)
    T_n = _pose_of(inp.poses, cur.index, inp.poses_src)
    shape = prev.pred.shape
    if prev.gt is not None:
        flow = flow_valid = None
        if flow_files is not None and cur.index == prev.index + 1 and prev.index in flow_files:
            flow = _read_flow(flow_files[prev.index], shape)
            if fvalid_files is not None and prev.index in fvalid_files:
                flow_valid = _read_mask(fvalid_files[prev.index], shape, "flow validity")
        t = temporal_metrics(
            prev.pred, cur.pred, prev.gt, T_t, T_n, inp.calib,
            flow_t_to_next=flow, flow_valid=flow_valid, occ=prev.occ, max_disp=max_disp,
            gt_disp_next=cur.gt,  # without flow: the pixels of t hidden in t+1 are left out, as the flow's mask does
        )
        result.pairs.append({"frame": prev.index, "next": cur.index,
                             "alignment": "flow" if flow is not None else "projection", **t})
        truth_check.add(inp, prev, cur, flow, flow_valid, max_disp)
    s = self_consistency(prev.pred, cur.pred, T_t, T_n, inp.calib, max_disp=max_disp)
    result.self_pairs.append({"frame": prev.index, "next": cur.index, **s})
    in_view.add(inp, prev, T_t, T_n, max_disp)
