"""Does a pose file describe the motion the images show? A check of a run's first frames.

Two mistakes in pose files are common and silent: poses written world-to-camera
(``T_cam_world``) where camera-to-world is read, and quaternions in ``w x y z`` order where
``x y z w`` is read. Both give a smooth, plausible trajectory, and the network then warps the
previous frame by the wrong motion (an audit measured 0.2-0.8 px of extra disparity error).
A file of another recording, in other units, or of another camera (an IMU's body frame) is
as wrong.

:class:`PoseFileCheck` compares the file's motion between consecutive processed frames with
the motion the images show (:class:`~tcstereo_cli.geometry.visual_odometry.VisualOdometry`,
what ``--poses auto`` uses), before the later frame of each pair runs: the images of both frames
and the earlier frame's disparity are all it needs. A pair agrees when the file's motion fits
the images' and no other reading of the file (world-to-camera, ``w x y z``) fits them clearly
better (:meth:`PoseFileCheck._fitting`): a misread file's motion can come close to the images'
by chance (``w x y z`` quaternions keep each step's length and turn, and swing its direction and
axis by angles that depend on the world's axes), but rarely as close as the reading that is its
true motion. The check stops when two pairs agree with no disagreement between them (one pair can
agree by chance, as such a swing grows and shrinks as the camera turns; a misfit between them,
below, is no disagreement). When two pairs in a row disagree, it says
so, naming the reading that agrees with the images, if one does; once a pair has agreed, a
later one counts against the file only where another reading fits better (the file is this
recording's, so a plain misfit is the estimate's error or the file's noise). Pairs the images
cannot settle (a failed estimate, a camera that barely moved) do not count. From a disagreement
to the pair that agrees or to the verdict the file is in doubt
(:attr:`PoseFileCheck.doubted_from`), so that a caller can run those frames without its poses:
a wrong motion warps the previous frame to the wrong place, worse than no poses.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.spatial.transform import Rotation

from tcstereo_cli.geometry.camera import StereoCalibration
from tcstereo_cli.geometry.pose import (invert_pose, make_pose, matrix_to_quat, quat_to_matrix, relative_pose,
                                        rotation_angle_deg)
from tcstereo_cli.geometry.visual_odometry import VisualOdometry
from tcstereo_cli.resume_point import saved_array

__all__ = ["PoseFileCheck", "READINGS"]


def _as_wxyz(T: np.ndarray) -> np.ndarray:
    """``T`` with its rotation's quaternion taken as written ``w x y z`` where ``x y z w`` was read."""
    q = matrix_to_quat(T[:3, :3])  # (x, y, z, w) as read: in truth (w, x, y, z)
    return make_pose(quat_to_matrix(np.array([q[1], q[2], q[3], q[0]])), T[:3, 3])


#: ways to read a pose file: name -> what the pose of a frame is in truth, given the pose as read
READINGS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "as given": lambda T: T,
    "world-to-camera (T_cam_world)": invert_pose,
    "quaternions in w x y z order": _as_wxyz,
}

#: motion of less than this (metres, degrees) between two frames cannot tell readings apart
_MIN_STEP_M, _MIN_TURN_DEG = 0.002, 0.2
#: what a motion's rotation may be off by beyond its own turn and still fit the images' (:meth:`PoseFileCheck._score`)
_FIT_TURN_DEG = 0.5
#: a reading fits clearly better than another when its score is at most this share of the other's
#: and the other's is at least :data:`_CLEAR_MISS` (:meth:`PoseFileCheck._fitting`)
_CLEARLY_BETTER = 0.5
#: the score below which a reading is never outdone (file and estimate noise: 0.16 x step + 0.4 mm)
_CLEAR_MISS = 0.2


class PoseFileCheck:
    """Checks a pose file's first frames against the images (module docstring).

    For each processed frame, in order: :meth:`check` before it runs, :meth:`remember` once its
    disparity is known; until :meth:`check` returns a warning or :attr:`done` is True. What it
    carries from pair to pair is saved with :meth:`to_dict` and made again with :meth:`from_dict`
    (a run's resume point).

    Args:
        calib: calibration of the processed images.
        max_pairs: consecutive pairs of frames looked at, at most.
    """

    def __init__(self, calib: StereoCalibration, max_pairs: int = 5) -> None:
        self.calib, self.max_pairs = calib, max_pairs
        self.vo = VisualOdometry()
        self.done = False
        self._prev: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int] | None = None
        self._pairs = 0
        # the pairs that disagreed since the last that agreed:
        # (frame, next frame, the file's motion, the images', the readings that fit)
        self._disagreements: list[tuple[int, int, np.ndarray, np.ndarray, list[str]]] = []
        self._agreed = 0  # pairs that agreed since the last that disagreed
        self._agreed_once = False

    @property
    def doubted_from(self) -> int | None:
        """The later frame of the first of the pairs that disagreed in a row, while the check goes
        on or has found the file contradicting the images; None when no pair has disagreed, or one
        agreed since, or the check ran out of pairs on one disagreement."""
        if not self._disagreements or (self.done and len(self._disagreements) < 2):
            return None
        return self._disagreements[0][1]

    def check(self, index: int, left: np.ndarray, right: np.ndarray, T_world_cam: np.ndarray) -> str | None:
        """Compare the file's motion from the frame :meth:`remember` took last to frame ``index``
        (``[H, W, 3]`` uint8 processed images, its ``[4, 4]`` pose from the file) with the motion
        the images show; a one-line warning when this is the second pair in a row that disagrees, else None."""
        if self.done or self._prev is None:
            return None
        self._pairs += 1
        self.done = self._pairs >= self.max_pairs
        p_left, p_right, p_disp, p_pose, p_index = self._prev
        est = self.vo.estimate(p_left, p_disp, left, self.calib, prev_right=p_right, cur_right=right)
        seen = est.T_cur_prev
        step, turn = float(np.linalg.norm(seen[:3, 3])), rotation_angle_deg(seen[:3, :3])
        if not est.ok or est.method == "static" or (step < _MIN_STEP_M and turn < _MIN_TURN_DEG):
            return None  # the images cannot settle it
        fitting = self._fitting({name: self._score(relative_pose(read(p_pose), read(T_world_cam)), seen)
                                 for name, read in READINGS.items()})
        if "as given" in fitting:
            self._agreed += 1
            self._agreed_once = True
            self.done = self.done or self._agreed >= 2
            self._disagreements.clear()
            return None
        if self._agreed_once and not fitting:
            return None  # a file that agreed is this recording's: no reading fitting is the estimate's error
        self._agreed = 0
        self._disagreements.append((p_index, index, relative_pose(p_pose, T_world_cam), seen, fitting))
        if len(self._disagreements) < 2:
            return None
        self.done = True
        return self._message()

    def remember(self, index: int, left: np.ndarray, right: np.ndarray, disparity: np.ndarray,
                 T_world_cam: np.ndarray) -> None:
        """Keep frame ``index`` (its images, ``[H, W]`` disparity and file pose) for the next pair."""
        if not self.done:
            self._prev = (left, right, disparity, np.asarray(T_world_cam, np.float64), index)

    def to_dict(self) -> dict[str, object]:
        """What the check carries to the next pair, as plain values (the arrays by reference: they are
        never changed in place): ``{"max_pairs", "done", "pairs", "agreed": int, "agreed_once":
        bool, "previous": {"left": [H, W, 3] uint8, "right", "disparity": [H, W] float32, "pose":
        [4, 4] float64, "index": int} or None, "disagreements": [{"frame", "next": int, "motion",
        "seen": [4, 4] float64, "fitting": [str]}]}``; :meth:`from_dict` makes the check again."""
        previous = None if self._prev is None else dict(zip(("left", "right", "disparity", "pose", "index"),
                                                            self._prev))
        disagreements = [{"frame": a, "next": b, "motion": motion, "seen": seen, "fitting": list(fitting)}
                         for a, b, motion, seen, fitting in self._disagreements]
        return {"max_pairs": self.max_pairs, "done": self.done, "pairs": self._pairs, "agreed": self._agreed,
                "agreed_once": self._agreed_once, "previous": previous, "disagreements": disagreements}

    @classmethod
    def from_dict(cls, calib: StereoCalibration, data: dict[str, object]) -> "PoseFileCheck":
        """The check :meth:`to_dict` gave (its arrays as arrays or tensors), of frames of ``calib``.

        Raises:
            ValueError: ``data`` is not what :meth:`to_dict` gives.
        """
        try:
            counts = [data["max_pairs"], data["pairs"], data["agreed"]]
            flags = [data["done"], data["agreed_once"]]
            previous, disagreements = data["previous"], data["disagreements"]
        except (KeyError, TypeError):
            raise ValueError("pose check: not a saved state") from None
        if not all(type(v) is int and v >= 0 for v in counts) or not all(type(v) is bool for v in flags):
            raise ValueError("pose check: its counts or flags are of another type")
        if not isinstance(disagreements, list) or not all(isinstance(d, dict) for d in disagreements) or \
                (previous is not None and not isinstance(previous, dict)):
            raise ValueError("pose check: not a saved state")
        check = cls(calib, max_pairs=counts[0])
        check.done, check._agreed_once = flags
        check._pairs, check._agreed = counts[1], counts[2]
        try:
            if previous is not None:
                left = saved_array(previous["left"], np.uint8, (None, None, 3), "pose_check.previous.left")
                check._prev = (left, saved_array(previous["right"], np.uint8, left.shape, "pose_check.previous.right"),
                               saved_array(previous["disparity"], np.float32, left.shape[:2],
                                           "pose_check.previous.disparity"),
                               saved_array(previous["pose"], np.float64, (4, 4), "pose_check.previous.pose"),
                               int(previous["index"]))
            check._disagreements = [
                (int(d["frame"]), int(d["next"]), saved_array(d["motion"], np.float64, (4, 4), "pose_check.motion"),
                 saved_array(d["seen"], np.float64, (4, 4), "pose_check.seen"), [str(r) for r in d["fitting"]])
                for d in disagreements]
        except (KeyError, TypeError) as err:
            raise ValueError(f"pose check: {err} is missing or of another type") from None
        return check

    @staticmethod
    def _score(motion: np.ndarray, seen: np.ndarray) -> float:
        """How far a motion ``T_cur_prev`` is from the one the images show, as a share of what
        still fits: the larger of its translation error over 80 % of the images' step plus 2 mm
        (so a file that stands still while the images move does not fit) and its rotation error
        over the images' turn plus 0.5 degrees; it fits at 1 or less. Measured with the images'
        estimate on generated 160x120 sequences (8 seeds of ``hard``, 3 of ``easy``, 76 pairs with
        an estimate, exact disparity): true files misfit 2 pairs (13 under the 30 % of size and turn
        once allowed, which threw out true files of ``hard`` sequences: moving objects pull the
        estimate, by up to 0.63 times the step), inverted ones fit none (off by at least 1.49 times
        the step), rotations transposed fit 11, all of small turns, where the misreading costs
        little. A fit alone does not make a pair agree: files of ``w x y z`` quaternions fit 23 %
        of the pairs measured in :meth:`_fitting`."""
        step, turn = float(np.linalg.norm(seen[:3, 3])), rotation_angle_deg(seen[:3, :3])
        err_t = float(np.linalg.norm(motion[:3, 3] - seen[:3, 3]))
        err_r = rotation_angle_deg(motion[:3, :3].T @ seen[:3, :3])
        return max(err_t / (0.8 * step + _MIN_STEP_M), err_r / (turn + _FIT_TURN_DEG))

    @staticmethod
    def _fitting(scores: dict[str, float]) -> list[str]:
        """The readings (``{name: score}``, :meth:`_score`) that agree with the images: those that
        fit, less any that another reading fits clearly better (at most half its score, where it
        scores 0.2 or more: a score under 0.2, 0.16 x step + 0.4 mm and 0.2 x (turn + 0.5 deg), is
        the estimate's error or the file's noise). The images' estimate is the same for every
        reading, so the reading that is the camera's true motion explains it best. Measured on the
        first 6 pairs of 29 generated sequences (``easy`` and ``hard``, 10 fps, 60 fps and 100 fps,
        320x240 and 160x120; exact disparity, and the network's for 8 of them), each file in 40
        random world frames, 6720 pairs: files of ``w x y z`` quaternions fit 23 % of them, and 92 %
        of those are outdone (the best other reading scoring at most 0.35 of theirs at the 99th
        percentile); no fitting pair of a true file is (the closest other reading scored 0.63 of
        its score, where it could be outdone), and 0.03 % / 0.04 % of the pairs of files with
        noise of 1 / 2 mm and 0.1 deg per axis are. Over whole files (:meth:`check`) 51 of 1160 ``w x y z`` files
        passed, against 365 when a pair that fits agreed and one such pair cleared the file: 40 of
        them on a 100 fps sequence whose frames the estimate takes as static (nothing is checked)
        and 6 where moving objects pull the estimate 43 % of the step off; true files, noisy ones
        and KITTI files printed with 4 decimals passed alike, but for 7 of 1160 with 2 mm of noise
        on steps of 4.5 mm that misfit (rejected before too)."""
        fit = {name: s for name, s in scores.items() if s <= 1.0}
        return [name for name, s in fit.items()
                if not (s >= _CLEAR_MISS and any(o <= _CLEARLY_BETTER * s for o in fit.values()))]

    def _message(self) -> str:
        a, b, motion, seen, _ = self._disagreements[0]
        both = [name for name in READINGS if all(name in d[4] for d in self._disagreements)]
        hint = (f"read as {' or as '.join(both)}, the file agrees with them: is that how it was written?" if both
                else "is it this recording's, in metres, of the left camera (not an IMU's body)?")

        def size(T_cur_prev: np.ndarray) -> str:  # where the camera went and turned, in the earlier camera's axes
            x, y, z = -1000 * T_cur_prev[:3, :3].T @ T_cur_prev[:3, 3]
            turn = np.degrees(Rotation.from_matrix(T_cur_prev[:3, :3].T).as_rotvec())
            angle = float(np.linalg.norm(turn))
            about = "" if angle < 0.01 else " (about x {:+.2f}, y {:+.2f}, z {:+.2f})".format(
                *(round(float(v), 2) + 0.0 for v in turn))  # + 0.0: no "-0.00"
            return f"({round(x):+d}, {round(y):+d}, {round(z):+d}) mm, turning {angle:.2f} deg{about}"

        return (f"the pose file moves the camera from frame {a} to {b} by {size(motion)}, but the images show "
                f"{size(seen)} (and the next pair disagrees too); {hint}")
