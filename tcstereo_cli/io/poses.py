"""Camera trajectories: TUM, KITTI, EuRoC and TartanAir pose files, and matching poses to frames.

Every format holds ``T_world_cam`` (camera-to-world: a point ``x_cam`` in the camera's axes, x right,
y down, z forward, is ``T_world_cam @ x_cam`` in the world's) of the *left* camera of the stereo
pair, translations in **metres** (a file in millimetres gives motions 1000 times too large).
Nothing here converts between cameras: KITTI odometry ground truth (``poses/NN.txt``) is that of
camera 0 (the left grey camera, ``image_0/``), about 6 cm from colour camera 2 (``image_2/``); it is
taken as the left camera's as written, exact for a run on ``image_0/`` + ``image_1/``, and for one on
``image_2/`` + ``image_3/`` off by that 6 cm lever arm (the rotations are the same, each motion's
translation differs by the rotation times 6 cm: small for temporal metrics, visible in an ATE /
RPE against camera 2's own poses).

* **TUM**: ``timestamp tx ty tz qx qy qz qw`` per line (8 numbers; quaternion scalar last).
* **KITTI**: 12 numbers per line, the row-major top 3x4 block of ``T_world_cam``;
  no timestamps (one line per frame).
* **EuRoC / ASL** ground truth (``mav0/state_groundtruth_estimate0/data.csv``): comma-separated
  ``timestamp [ns], p x y z, q w x y z`` and more columns (velocities, biases) that are not
  read. These are the *body*'s poses; they become cam0's with its pose in the body frame,
  ``T_world_cam = T_world_body T_BS``, ``T_BS`` from ``mav0/cam0/sensor.yaml`` beside the
  file (refused when it is missing).
* **TartanAir** ``pose_left.txt``: ``tx ty tz qx qy qz qw`` per line (7 numbers; quaternion scalar
  last), one line per frame and no timestamps, the *body*'s pose in NED axes (x north / forward, y
  east / right, z down). The camera axes are a permutation of the body's (camera x = body y,
  camera y = body z, camera z = body x), so ``T_world_cam = [R Pᵀ | t]`` (:func:`ned_to_camera_pose`);
  the world stays NED. ``pose_right.txt`` is the right camera's, 0.25 m to the side. A file of 7
  numbers a line is read so when it has one of those names (or ``--pose-format tartanair``); any
  other is refused, naming the format.

Lines that are blank or start with ``#`` are skipped. Every pose read is
validated with :func:`tcstereo_cli.geometry.pose.check_pose`.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from tcstereo_cli.errors import InputError
from tcstereo_cli.geometry.pose import POSE_TOL, check_pose, make_pose, matrix_to_quat, nearest_rotation, quat_to_matrix
from tcstereo_cli.io.atomic import atomic_files, atomic_write
from tcstereo_cli.io.text_number import DECIMAL, text_number
from tcstereo_cli.wording import inflect, plural

__all__ = ["POSE_FORMATS", "ClockRates", "Trajectory", "clock_rates", "detect_pose_format", "frames_without_pose",
           "ned_to_camera_pose", "read_poses", "read_tartanair_poses", "select_poses", "time_tolerance", "write_kitti",
           "write_pose_files", "write_tum"]

#: a pose file format's name, as ``--pose-format`` and ``read_poses(fmt=...)`` take it: the names of
#: :data:`_FORMATS`, spelt out for type checkers (tests/test_pose_formats_table.py checks they agree)
PoseFormat = Literal["tum", "kitti", "euroc", "tartanair"]
#: the names of TartanAir's pose files: a file of 7 numbers a line is read as TartanAir's when named so
_TARTANAIR_FILES = ("pose_left.txt", "pose_right.txt")
#: camera axes in NED body axes: camera x = body y (right), y = body z (down), z = body x (forward)
_NED_TO_CAM = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
#: numbers on a line of EuRoC / ASL ground truth (state_groundtruth_estimate0/data.csv)
_EUROC_COLUMNS = 17
#: a line of decimal numbers as :func:`~tcstereo_cli.io.text_number.text_number` reads each, one space apart
_DECIMAL_LINE = re.compile(f"(?:{DECIMAL.pattern})(?: (?:{DECIMAL.pattern}))*", DECIMAL.flags)
_QUAT_NORM_TOL = 1e-2  # files with 4-5 decimals give |q| a few 1e-5 off 1; far off means garbage
#: |R^T R - I| a KITTI matrix may have: printed with 4 decimals it is up to a few 1e-4 off (then
#: made orthonormal); far off means garbage
_MATRIX_TOL = 1e-3
#: a matrix this close to orthonormal is taken as written (poses from float32 are some 1e-7 off,
#: and the compat vector's outputs change by 0.07 px if they are made orthonormal); one farther
#: off (4 decimals: some 1e-5 to 1e-4) is replaced by the nearest rotation
_ORTHONORMAL_TOL = 1e-5


@dataclass(frozen=True)
class _FileFormat:
    """One pose file format: what tells it and how its lines are read (:data:`_FORMATS`).

    Attributes:
        name: its :data:`PoseFormat` name.
        title: its name in messages (``"TUM"``).
        numbers: the numbers on each line, which tell the format (:func:`_count_format`); None for
            EuRoC, whose comma-separated lines hold more columns than are read (:func:`_read_euroc`).
        named: the names a file needs for its ``numbers`` a line to tell this format, or None for
            any name (TartanAir's: 7 numbers is also a TUM line without its time).
        suffix: the file name suffix that tells the format, or None.
        timed: whether each line starts with its pose's time (TUM: seconds; EuRoC: integer
            nanoseconds), by which poses can be matched to frames; else line ``k`` is frame ``k``'s.
        at_once: whether :func:`read_poses` parses all its lines at once (:func:`_read_at_once`).
    """

    name: PoseFormat
    title: str
    numbers: int | None
    timed: bool
    named: tuple[str, ...] | None = None
    suffix: str | None = None
    at_once: bool = False


#: every pose file format, by name; messages list them in this order
_FORMATS: dict[str, _FileFormat] = {f.name: f for f in (
    _FileFormat("tum", "TUM", numbers=8, timed=True, at_once=True),
    _FileFormat("kitti", "KITTI", numbers=12, timed=False, at_once=True),
    _FileFormat("euroc", "EuRoC", numbers=None, timed=True, suffix=".csv"),
    _FileFormat("tartanair", "TartanAir", numbers=7, timed=False, named=_TARTANAIR_FILES),
)}
#: the names of the pose file formats (``--pose-format``'s choices)
POSE_FORMATS: tuple[PoseFormat, ...] = tuple(f.name for f in _FORMATS.values())


def _listed(words: Sequence[str]) -> str:
    """``words`` as a message lists them: ``"a"``, ``"a or b"``, ``"a, b or c"``."""
    return " or ".join(filter(None, (", ".join(words[:-1]), words[-1])))


def _check_rigid(T: np.ndarray, where: str) -> None:
    """Each ``[4, 4]`` pose of ``T [N, 4, 4]`` is a rigid motion by
    :func:`~tcstereo_cli.geometry.pose.check_pose` (message ``"{where}[k]: ..."``), except poses that are
    NaN throughout (frames without a pose). The poses are screened at once with half its tolerance;
    only those the screen does not pass go through ``check_pose`` (about 0.1 ms a pose), which decides.

    Raises:
        InputError: the first pose that is not rigid, naming its index.
    """
    finite = np.isfinite(T).all(axis=(1, 2))
    missing = frames_without_pose(T)
    Tf = np.where(finite[:, None, None], T, np.eye(4))  # the screen's numbers stay finite
    last = np.abs(Tf[:, 3] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=1, initial=0.0)
    passed = finite & _rotations_pass(Tf[:, :3, :3], POSE_TOL / 2) & (last <= POSE_TOL / 2)
    for k in np.flatnonzero(~passed & ~missing):
        check_pose(T[k], f"{where}[{k}]")


def frames_without_pose(T: np.ndarray) -> np.ndarray:
    """``[N]`` bool: which of the poses ``T [N, 4, 4]`` are NaN throughout, marking frames without a
    pose (:class:`Trajectory`)."""
    return np.isnan(T).all(axis=(1, 2))


def _rotations_pass(R: np.ndarray, tol: float) -> np.ndarray:
    """``[N]`` bool: which of the ``[N, 3, 3]`` finite matrices ``R`` are rotations within ``tol``
    (``max |R^T R - I| <= tol``, determinant positive): the screen before the per-pose check."""
    ortho = np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max(axis=(1, 2), initial=0.0)
    return (ortho <= tol) & (np.linalg.det(R) > 0)


@dataclass(frozen=True)
class Trajectory:
    """A sequence of camera poses.

    Each pose is checked to be a rigid motion (:func:`~tcstereo_cli.geometry.pose.check_pose`, as a
    pose file's are), so that a scaled or sheared matrix is refused here, naming its index, rather
    than written as another pose (a TUM file holds a rotation as a quaternion). A pose that is NaN
    throughout marks a frame without a pose (what :func:`~tcstereo_cli.run_poses.match_poses` gives
    the frames a run did not process); it is kept as it is.

    Attributes:
        T_world_cam: ``[N, 4, 4]`` float64 camera-to-world poses.
        timestamps: ``[N]`` float64 seconds, or ``None`` (KITTI and TartanAir files have none).
    Raises:
        ValueError: arrays of the wrong shape.
        InputError: a pose that is not a rigid motion (``"Trajectory: T_world_cam[3]: rotation is not
            orthonormal (...)"``), also a ``ValueError``.
    """

    T_world_cam: np.ndarray
    timestamps: np.ndarray | None = None

    def __post_init__(self) -> None:
        T = np.asarray(self.T_world_cam, dtype=np.float64)
        if T.ndim != 3 or T.shape[1:] != (4, 4):
            raise ValueError(f"Trajectory: T_world_cam must be [N, 4, 4], got {list(T.shape)}")
        _check_rigid(T, "Trajectory: T_world_cam")
        object.__setattr__(self, "T_world_cam", T)
        if self.timestamps is not None:
            ts = np.asarray(self.timestamps, dtype=np.float64)
            if ts.shape != (T.shape[0],):
                raise ValueError(f"Trajectory: timestamps must be [{T.shape[0]}], got {list(ts.shape)}")
            object.__setattr__(self, "timestamps", ts)

    def __len__(self) -> int:
        return int(self.T_world_cam.shape[0])

    def __getitem__(self, i: int) -> np.ndarray:
        """The ``[4, 4]`` pose of frame ``i``."""
        return self.T_world_cam[i]


def _data_lines(path: Path) -> list[tuple[int, list[str]]]:
    """``(line number, tokens)`` of every non-blank, non-comment line (tokens split at spaces and,
    for EuRoC's CSV, commas)."""
    if not path.exists():
        raise InputError(f"{path}: pose file not found")
    if not path.is_file():
        raise InputError(f"{path}: pose path is not a file")
    try:
        text = path.read_text(encoding="utf-8-sig")  # a BOM (Windows editors) is no text
    except UnicodeDecodeError:
        raise InputError(f"{path}: pose file is not text") from None
    except OSError as err:
        raise InputError(f"{path}: cannot read pose file ({err.strerror or err})") from err
    lines = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if stripped and not stripped.startswith("#"):
            lines.append((lineno, stripped.replace(",", " ").split()))
    if not lines:
        raise InputError(f"{path}: pose file contains no poses")
    return lines


def _suffix_format(path: Path) -> PoseFormat | None:
    """The format a file's name says (:attr:`_FileFormat.suffix`: ``"euroc"`` for a ``.csv``), else
    None (told by its lines)."""
    return next((f.name for f in _FORMATS.values() if f.suffix == path.suffix.lower()), None)


def _count_format(count: int, path: Path) -> PoseFormat | None:
    """The format whose lines hold ``count`` numbers (:attr:`_FileFormat.numbers`: TUM 8, KITTI 12,
    TartanAir 7 in a file named as TartanAir's, :data:`_TARTANAIR_FILES`), or None."""
    spec = next((f for f in _FORMATS.values() if f.numbers == count), None)
    if spec is None or (spec.named is not None and path.name not in spec.named):
        return None  # 7 numbers is also a TUM line without its time: not NED poses by count alone
    return spec.name


def _maybe_tartanair(path: Path) -> bool:
    """Whether ``path`` could be TartanAir's pose file: named as one (:data:`_TARTANAIR_FILES`) or
    beside a TartanAir trajectory's ``image_left/`` folder."""
    return path.name in _TARTANAIR_FILES or (path.parent / "image_left").is_dir()


def _count_hint(count: int, path: Path, first: bool = True) -> str:
    """A hint for a line of ``count`` numbers of ``path`` that is not the expected format's: EuRoC
    ground truth's 17 columns (timestamp, p xyz, q wxyz, velocities, biases) name ``--pose-format
    euroc``; 7 on the ``first`` pose line (on a later one they are more likely a number lost) name
    ``--pose-format tartanair`` where the file could be TartanAir's (:func:`_maybe_tartanair`: that
    format reads the 7 as the body's pose in NED axes), else say that they are a TUM line without its
    time (the same ``tx ty tz qx qy qz qw``, in the camera's axes)."""
    if count == _EUROC_COLUMNS:
        return (f"; {count} numbers is EuRoC ground truth's layout (timestamp, p xyz, q wxyz, velocities, biases): "
                "--pose-format euroc reads it")
    if count == _FORMATS["tartanair"].numbers and first:
        if _maybe_tartanair(path):
            return (f"; {count} numbers is TartanAir's layout (tx ty tz qx qy qz qw, the body's pose in NED, one per "
                    "frame): --pose-format tartanair reads it")
        return (f"; {count} numbers is a TUM line without its time (TUM: timestamp tx ty tz qx qy qz qw): each line "
                "needs its pose's time in seconds first")
    return ""


def detect_pose_format(path: str | Path) -> PoseFormat:
    """``"tum"`` if the first pose line has 8 numbers, ``"kitti"`` if it has 12, ``"euroc"`` for
    a comma-separated file (``.csv``), ``"tartanair"`` for 7 in a file named ``pose_left.txt`` or
    ``pose_right.txt``.

    Raises:
        InputError: another count, naming the line (and ``--pose-format euroc`` for EuRoC's 17
            columns; for 7, ``--pose-format tartanair`` in a file beside TartanAir's ``image_left/``,
            else that a TUM line needs its time).
    """
    p = Path(path)
    lineno, tokens = _data_lines(p)[0]
    fmt = _suffix_format(p) or _count_format(len(tokens), p)
    if fmt is None:
        first, *rest = (f for f in _FORMATS.values() if f.numbers is not None and f.named is None)
        expected = _listed([f"{first.numbers} numbers ({first.title})", *(f"{f.numbers} ({f.title})" for f in rest)])
        raise InputError(f"{p} line {lineno}: expected {expected}, got {len(tokens)}{_count_hint(len(tokens), p)}")
    return fmt


def _guessed_format_hint(path: Path, guessed: PoseFormat) -> str:
    """What to say when a file taken for the ``guessed`` format by its name (EuRoC's ``.csv``) cannot
    be read so: that the format was guessed, and the option for what its first pose line looks like."""
    looks = _count_format(len(_data_lines(path)[0][1]), path)
    if looks is not None:
        return (f"the format was guessed from the name {path.suffix}; its lines hold {_FORMATS[looks].numbers} "
                f"numbers, as {_FORMATS[looks].title}'s: --pose-format {looks} reads it so")
    others = _listed([name for name in _FORMATS if name != guessed])
    return f"the format was guessed from the name {path.suffix}; --pose-format {others} reads another format"


def read_poses(path: str | Path, fmt: PoseFormat | None = None) -> Trajectory:
    """Read a TUM, KITTI, EuRoC or TartanAir pose file (see the module docstring).

    Args:
        path: the pose file.
        fmt: ``"tum"``, ``"kitti"``, ``"euroc"``, ``"tartanair"`` or ``None`` to detect
            (:func:`detect_pose_format`).
    Returns:
        :class:`Trajectory` with ``T_world_cam [N, 4, 4]`` and timestamps (TUM, EuRoC) or ``None``
        (KITTI, TartanAir: one pose per frame).
    Raises:
        InputError: e.g. ``"poses.txt line 7: expected 8 numbers (TUM), got 5"``,
            a malformed number, a zero quaternion or an invalid rotation.
    """
    p = Path(path)
    guessed = fmt is None and _suffix_format(p) is not None
    if fmt is None:
        fmt = detect_pose_format(p)
    if fmt not in _FORMATS:
        raise ValueError(f"read_poses: fmt must be {_listed([*map(repr, _FORMATS), 'None'])}, got {fmt!r}")
    if fmt == "euroc":
        try:
            return _read_euroc(p)
        except InputError as err:
            if not guessed or "--pose-format" in str(err):  # given so, or already saying what to pass
                raise
            raise InputError(f"{err} ({_guessed_format_hint(p, fmt)})") from None
    lines = _data_lines(p)
    if _FORMATS[fmt].at_once:
        fast = _read_at_once(p, lines, fmt)
        if fast is not None:
            return fast
    return _read_lines(p, lines, fmt)


def _read_at_once(p: Path, lines: list[tuple[int, list[str]]], fmt: PoseFormat) -> Trajectory | None:
    """:func:`_read_lines` for TUM and KITTI (:attr:`_FileFormat.at_once`), all lines at once: the
    numbers parsed together, the quaternions converted together and the poses screened together; a
    pose the screen does not pass goes through :func:`_line_pose`, which decides (and names its
    line). None when a line does not hold the format's count of numbers, all finite:
    :func:`_read_lines` then reads the file and names the line.

    Raises:
        ValueError: ``fmt`` has no code here.
    """
    spec = _FORMATS[fmt]
    count = spec.numbers
    if any(len(tokens) != count for _, tokens in lines):
        return None
    flat = [tok for _, tokens in lines for tok in tokens]
    if not all(map(_DECIMAL_LINE.fullmatch, map(" ".join, (tokens for _, tokens in lines)))):
        return None
    v = np.array(list(map(float, flat)), dtype=np.float64).reshape(len(lines), count)  # text_number's floats
    if not np.isfinite(v).all():
        return None
    n = len(lines)
    T = np.zeros((n, 4, 4))
    T[:, 3, 3] = 1.0
    if fmt == "tum":
        from scipy.spatial.transform import Rotation

        q = v[:, 4:8]
        norm = np.sqrt(np.einsum("ni,ni->n", q, q))
        # a margin on the screen: the line-by-line norm may differ from this one in its last bit
        doubtful = np.abs(norm - 1.0) > _QUAT_NORM_TOL * (1 - 1e-6)
        T[:, :3, :3] = Rotation.from_quat(np.where(doubtful[:, None], [0.0, 0.0, 0.0, 1.0], q)).as_matrix()
        T[:, :3, 3] = v[:, 1:4]
        tol_screen = POSE_TOL / 2
    elif fmt == "kitti":
        T[:, :3] = v.reshape(n, 3, 4)
        doubtful = np.zeros(n, dtype=bool)
        tol_screen = _ORTHONORMAL_TOL / 2  # taken as written: nearer than this, no check_pose can refuse it
    else:
        raise ValueError(f"_read_at_once: no code to read {spec.title} poses at once")
    doubtful |= ~_rotations_pass(T[:, :3, :3], tol_screen)
    for k in np.flatnonzero(doubtful):  # in line order, so the error is that of the first line that fails
        lineno = lines[k][0]
        T[k] = _line_pose(v[k], f"{p} line {lineno}", fmt)
    linenos = [lineno for lineno, _ in lines]
    return Trajectory(T, _in_time_order(list(v[:, 0]), linenos, p) if spec.timed else None)


def _line_pose(v: np.ndarray, where: str, fmt: PoseFormat) -> np.ndarray:
    """The ``[4, 4]`` pose of one line's numbers ``v`` of a ``fmt`` file (checked; errors name ``where``).

    Raises:
        InputError: the numbers are no pose (a quaternion far from unit length, a matrix far from a
            rotation), naming ``where``.
        ValueError: ``fmt`` has no lines of numbers read here (EuRoC's are read by :func:`_read_euroc`).
    """
    if fmt == "tum":
        T = make_pose(_rotation(v[4:8], where, "qx qy qz qw"), v[1:4])
    elif fmt == "tartanair":
        T = ned_to_camera_pose(v[:3], v[3:7], where)
    elif fmt == "kitti":
        T = np.vstack([v.reshape(3, 4), [0.0, 0.0, 0.0, 1.0]])
        check_pose(T, where, tol=_MATRIX_TOL)
        if np.abs(T[:3, :3].T @ T[:3, :3] - np.eye(3)).max() > _ORTHONORMAL_TOL:  # printed with few decimals
            T[:3, :3] = nearest_rotation(T[:3, :3])
    else:
        raise ValueError(f"_line_pose: no code to read a pose from a line of a {fmt!r} file")
    check_pose(T, where)
    return T


def _read_lines(p: Path, lines: list[tuple[int, list[str]]], fmt: PoseFormat) -> Trajectory:
    """The poses of a TUM, KITTI or TartanAir file's ``lines``, one line at a time; with the times
    of a format whose lines start with one (:attr:`_FileFormat.timed`)."""
    spec = _FORMATS[fmt]
    poses, stamps, linenos = [], [], []
    for lineno, tokens in lines:
        where = f"{p} line {lineno}"
        linenos.append(lineno)
        if len(tokens) != spec.numbers:
            hint = _count_hint(len(tokens), p, first=len(linenos) == 1)
            raise InputError(f"{where}: expected {spec.numbers} numbers ({spec.title}), got {len(tokens)}{hint}")
        v = _numbers(tokens, where)
        if spec.timed:
            stamps.append(v[0])
        poses.append(_line_pose(v, where, fmt))
    return Trajectory(np.stack(poses), _in_time_order(stamps, linenos, p) if spec.timed else None)


def ned_to_camera_pose(t_xyz: np.ndarray, q_xyzw: np.ndarray, where: str = "TartanAir pose") -> np.ndarray:
    """Our ``T_world_cam`` from one TartanAir pose (a ``pose_left.txt`` line).

    TartanAir gives the body-to-world pose in NED axes (body x forward, y right, z down):
    ``p_world = R p_body + t``. The camera axes are a permutation of the body axes
    (camera x = body y, camera y = body z, camera z = body x: the matrix ``P`` with
    ``p_cam = P p_body``), so ``T_world_cam = [R Pᵀ | t]``; the world frame stays NED
    (only relative motion matters). The reference builds the inverse of the same thing
    (``P · [Rᵀ | −Rᵀ t]``, SPEC 3.10).

    Args:
        t_xyz: ``[3]`` position, metres. q_xyzw: ``[4]`` quaternion, scalar last.
        where: how an error names the pose (the file and line).
    Returns:
        ``[4, 4]`` float64 camera-to-world pose.
    Raises:
        InputError: a quaternion far from unit length, naming ``where``.
    """
    R = _rotation(np.asarray(q_xyzw, dtype=np.float64), where, "qx qy qz qw")
    return make_pose(R @ _NED_TO_CAM.T, np.asarray(t_xyz, dtype=np.float64))


def read_tartanair_poses(path: str | Path) -> np.ndarray:
    """``[N, 4, 4]`` float64 ``T_world_cam`` of a TartanAir ``pose_left.txt``, one per frame:
    :func:`read_poses` with ``fmt="tartanair"``.

    Raises:
        InputError: as :func:`read_poses` (a line without 7 numbers names its line).
    """
    return read_poses(path, "tartanair").T_world_cam


def _in_time_order(stamps: list[float], linenos: list[int], path: Path) -> np.ndarray | None:
    """``[N]`` times read from ``path`` (``linenos`` their lines), checked to increase; None when
    they are all the same (a file that carries no real times, such as all zeros).

    Raises:
        InputError: a time not after the one before, naming its line.
    """
    t = np.asarray(stamps, dtype=np.float64)
    if len(t) > 1 and np.all(t == t[0]):
        return None
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        k = int(back[0]) + 1
        raise InputError(f"{path} line {linenos[k]}: time {t[k]:.9g} s is not after the line before's {t[k - 1]:.9g} s; "
                         "poses must be in time order, one per time")
    return t


def _rotation(q_xyzw: np.ndarray, where: str, order: str) -> np.ndarray:
    """``[3, 3]`` rotation of a unit quaternion (``x y z w``) read from a file whose lines hold it
    in ``order``; a quaternion far from unit length is an error naming the line."""
    norm = float(np.linalg.norm(q_xyzw))
    if abs(norm - 1.0) > _QUAT_NORM_TOL:
        raise InputError(f"{where}: quaternion ({order}) has norm {norm:.4g}, expected 1")
    return quat_to_matrix(q_xyzw)


def _read_euroc(p: Path) -> Trajectory:
    """EuRoC / ASL ground truth as cam0's poses (module docstring); timestamps in seconds."""
    from tcstereo_cli.io.calib import asl_sensor_pose

    sensor = p.parent.parent / "cam0" / "sensor.yaml"
    if not sensor.is_file():
        raise InputError(
            f"{p}: EuRoC ground truth holds the body's poses; cam0's pose in the body frame is read from "
            f"{sensor}, which does not exist"
        )
    T_BS = asl_sensor_pose(sensor)
    check_pose(T_BS, f"{sensor} T_BS")
    poses, stamps, linenos = [], [], []
    for lineno, tokens in _data_lines(p):
        where = f"{p} line {lineno}"
        linenos.append(lineno)
        if len(tokens) < 8:
            raise InputError(f"{where}: expected at least 8 numbers (EuRoC: timestamp, p xyz, q wxyz), got {len(tokens)}")
        if not tokens[0].isdecimal():
            what = "a time in seconds" if _is_float(tokens[0]) else "not a number"
            raise InputError(f"{where}: the timestamp {tokens[0]!r} is {what}; EuRoC times are integer nanoseconds "
                             "(a TUM file is read with --pose-format tum)")
        stamp_ns = int(tokens[0])
        v = _numbers(tokens[1:8], where)
        T = make_pose(_rotation(v[[4, 5, 6, 3]], where, "qw qx qy qz"), v[:3]) @ T_BS
        check_pose(T, where)
        poses.append(T)
        stamps.append(stamp_ns * 1e-9)
    return Trajectory(np.stack(poses), _in_time_order(stamps, linenos, p))


def _numbers(tokens: Sequence[str], where: str) -> np.ndarray:
    """``[len(tokens)]`` float64 of the number tokens of a pose file's line, all finite.

    Raises:
        InputError: ``malformed number`` naming the first token that is not a number, or a NaN or
            infinite value; the message starts with ``where`` (the file and line).
    """
    try:
        v = np.array([text_number(tok) for tok in tokens], dtype=np.float64)
    except ValueError:
        bad = next(tok for tok in tokens if not _is_float(tok))
        raise InputError(f"{where}: malformed number {bad!r}") from None
    if not np.all(np.isfinite(v)):
        raise InputError(f"{where}: pose contains NaN or infinite values")
    return v


def _is_float(token: str) -> bool:
    try:
        text_number(token)
    except ValueError:
        return False
    return True


def _fmt(x: float) -> str:
    return "%.17g" % x


def _posed_frames(path: str | Path, traj: Trajectory) -> np.ndarray:
    """``[N]`` bool: which frames of ``traj`` have a pose (are not NaN throughout), for writing
    ``path``.

    Raises:
        InputError: none has (a pose file without poses is not read back), naming ``path``.
    """
    posed = ~frames_without_pose(traj.T_world_cam)
    if not posed.any():
        what = "the trajectory is empty" if len(traj) == 0 else \
            f"none of the trajectory's {plural(len(traj), 'frame')} has one (NaN throughout)"
        raise InputError(f"{path}: no pose to write: {what}")
    return posed


def write_tum(path: str | Path, traj: Trajectory) -> None:
    """Write ``timestamp tx ty tz qx qy qz qw`` lines atomically, full float64 precision.

    A trajectory without timestamps gets the frame index as its timestamp. A TUM file lists poses
    by time, so frames without a pose (NaN throughout, :class:`Trajectory`) are left out: each line
    is a frame's that has one, at that frame's time (or index).

    Args:
        path: the file to write.
        traj: ``[N, 4, 4]`` poses and ``[N]`` timestamps (seconds) or None.
    Raises:
        InputError: no frame has a pose; nothing is written.
    """
    text = _tum_text(path, traj)
    with atomic_write(path, "w") as f:
        f.write(text)


def write_kitti(path: str | Path, traj: Trajectory) -> None:
    """Write the row-major 3x4 block of each ``T_world_cam``, one line per frame, atomically.

    Args:
        path: the file to write.
        traj: ``[N, 4, 4]`` poses, every frame's (its timestamps are not written).
    Raises:
        InputError: a frame without a pose (NaN throughout, :class:`Trajectory`), naming the first:
            a KITTI file has no times, so its line ``k`` is frame ``k``'s and none can be left out
            (:func:`write_tum` can); nothing is written.
    """
    text = _kitti_text(path, traj)
    with atomic_write(path, "w") as f:
        f.write(text)


def write_pose_files(tum_path: str | Path, kitti_path: str | Path, traj: Trajectory) -> tuple[Path, Path]:
    """Write ``traj`` as a TUM file (:func:`write_tum`) and a KITTI file (:func:`write_kitti`) as one
    set (:func:`~tcstereo_cli.io.atomic.atomic_files`): both are made, and either refused, before
    either is written, so that a refusal (a frame without a pose, which only the KITTI file refuses)
    or a fault (a full disk) leaves neither written, and never a new TUM file beside an older KITTI
    one, or beside none.

    Returns:
        ``(tum_path, kitti_path)``.
    Raises:
        InputError: as :func:`write_tum` or :func:`write_kitti`; nothing is written.
        OutputError: either cannot be written; both are then as they were.
    """
    tum, kitti = Path(tum_path), Path(kitti_path)
    atomic_files({tum: _tum_text(tum, traj).encode("utf-8"), kitti: _kitti_text(kitti, traj).encode("utf-8")})
    return tum, kitti


def _tum_text(path: str | Path, traj: Trajectory) -> str:
    """The text of the TUM file ``path`` of ``traj`` (:func:`write_tum`).

    Raises:
        InputError: no frame has a pose.
    """
    posed = _posed_frames(path, traj)
    stamps = traj.timestamps if traj.timestamps is not None else np.arange(len(traj), dtype=np.float64)
    lines = ["# timestamp tx ty tz qx qy qz qw  (T_world_cam)\n"]
    for t, T in zip(stamps[posed], traj.T_world_cam[posed]):
        values = [t, *T[:3, 3], *matrix_to_quat(T[:3, :3])]
        lines.append(" ".join(_fmt(x) for x in values) + "\n")
    return "".join(lines)


def _kitti_text(path: str | Path, traj: Trajectory) -> str:
    """The text of the KITTI file ``path`` of ``traj`` (:func:`write_kitti`).

    Raises:
        InputError: a frame without a pose, naming the first.
    """
    posed = _posed_frames(path, traj)
    if not posed.all():
        missing = np.flatnonzero(~posed)
        raise InputError(f"{path}: frame {int(missing[0])} has no pose (NaN throughout; {len(missing)} of "
                         f"{plural(len(traj), 'frame')} {inflect(len(missing), 'has', 'have')} none), and a KITTI "
                         "file holds one pose a line for every frame: a TUM file (write_tum) leaves such frames out")
    return "".join(" ".join(_fmt(x) for x in T[:3].reshape(-1)) + "\n" for T in traj.T_world_cam)


def time_tolerance(*times: np.ndarray) -> float | None:
    """How far apart in time two things matched by time may be: the larger median interval of
    ``times`` (each ``[N]`` seconds, any order; those with fewer than two are skipped), so a
    30 Hz pose file matches 10 Hz frames; None when none has an interval."""
    intervals = [float(np.median(np.diff(np.sort(t)))) for t in times if len(t) > 1]
    return max(intervals) if intervals else None


@dataclass(frozen=True)
class ClockRates:
    """Two clocks found to run at different rates (:func:`clock_rates`).

    Attributes:
        step, other_step: their median steps, seconds (``step`` per unit of the first's index).
        from_first: whether the matching that meets a time twice goes from the first's times to
            the other's (else from the other's to the first's).
        times: how many times of that side lie within the other's span; met: how many distinct
            times of the other they meet.
    """

    step: float
    other_step: float
    from_first: bool
    times: int
    met: int


def _nearest(sorted_times: np.ndarray, query: np.ndarray) -> np.ndarray:
    """Index into ``sorted_times`` (``[N]``, increasing, N >= 2) of the time nearest each of ``query``."""
    right = np.clip(np.searchsorted(sorted_times, query), 1, len(sorted_times) - 1)
    return np.where(np.abs(sorted_times[right - 1] - query) <= np.abs(sorted_times[right] - query), right - 1, right)


def clock_rates(times: np.ndarray, other: np.ndarray, index: np.ndarray | None = None) -> ClockRates | None:
    """Whether two series of times (seconds) run on clocks of different rates, as a video written at
    another frame rate than it was recorded at against the recording's poses (12 frames 0.04 s apart,
    12 poses 0.1 s apart): their median steps differ by more than 5 % (``times``' step per unit of
    ``index``, ``[M]`` increasing, e.g. the input frames a ``--stride`` run processed), and matching each
    time of one, within the other's span, to the nearest of the other meets some time twice. Then
    pairing by time would give several of one the same of the other; None when it would not (a
    clock started elsewhere but at the same rate, a shifted file)."""
    a, b = np.asarray(times, dtype=np.float64), np.asarray(other, dtype=np.float64)
    if len(a) < 2 or len(b) < 2:
        return None
    idx = np.arange(len(a)) if index is None else np.asarray(index, dtype=np.float64)
    order = np.argsort(a)
    step = float(np.median(np.diff(a[order]) / np.maximum(np.abs(np.diff(idx[order])), 1)))
    b_sorted, a_sorted = np.sort(b), a[order]
    other_step = float(np.median(np.diff(b_sorted)))
    if abs(step - other_step) <= 0.05 * max(step, other_step):
        return None
    for from_first, query, ref in ((True, a_sorted, b_sorted), (False, b_sorted, a_sorted)):
        query = query[(query >= ref[0]) & (query <= ref[-1])]
        met = len(np.unique(_nearest(ref, query))) if len(query) else 0
        if met < len(query):
            return ClockRates(step, other_step, from_first, len(query), met)
    return None


def select_poses(
    traj: Trajectory,
    n_frames: int,
    frame_timestamps: np.ndarray | None = None,
    max_dt: float | None = None,
    where: str = "poses",
    frame_numbers: Sequence[int] | None = None,
) -> Trajectory:
    """The pose of each of ``n_frames`` frames.

    Without ``frame_timestamps`` pose ``i`` belongs to frame ``i`` (extra poses
    at the end are dropped). With ``frame_timestamps`` (``[n_frames]`` seconds)
    each frame gets the pose with the nearest timestamp; ``max_dt`` (seconds)
    bounds the allowed gap. ``where`` (the pose file) starts each error message, which
    names a frame by its ``frame_numbers`` entry (``[n_frames]``; default its position).

    Returns:
        :class:`Trajectory` of length ``n_frames`` (timestamps: those of the chosen poses).
    Raises:
        InputError: fewer poses than frames; timestamps needed but absent (a TUM or EuRoC file's
            poses carry them, a KITTI or TartanAir file's do not); a frame farther than ``max_dt``
            from every pose.
    """
    if frame_timestamps is None:
        if len(traj) < n_frames:
            raise InputError(f"{where}: {len(traj)} poses for {n_frames} frames (need one pose per frame)")
        ts = None if traj.timestamps is None else traj.timestamps[:n_frames]
        return Trajectory(traj.T_world_cam[:n_frames], ts)
    ft = np.asarray(frame_timestamps, dtype=np.float64)
    if ft.shape != (n_frames,):
        raise ValueError(f"select_poses: frame_timestamps must be [{n_frames}], got {list(ft.shape)}")
    if traj.timestamps is None:
        timed = _listed([f.title for f in _FORMATS.values() if f.timed])
        raise InputError(f"{where}: matching poses to frames by time needs timestamps ({timed} poses); these have none")
    order = np.argsort(traj.timestamps, kind="stable")
    sorted_ts = traj.timestamps[order]
    # the nearest pose is one of the two sorted neighbours of each frame time
    after = np.clip(np.searchsorted(sorted_ts, ft), 0, len(sorted_ts) - 1)
    before = np.clip(after - 1, 0, len(sorted_ts) - 1)
    idx = order[np.where(np.abs(ft - sorted_ts[before]) <= np.abs(sorted_ts[after] - ft), before, after)]
    dt = np.abs(traj.timestamps[idx] - ft)
    # times written as decimals are not exact in binary (0.4 - 0.3 > 0.1): allow that much
    far = np.flatnonzero(dt > max_dt * (1 + 1e-9)) if max_dt is not None else np.zeros(0, dtype=np.int64)
    if far.size:
        i = int(far[0])
        frame = i if frame_numbers is None else int(frame_numbers[i])
        raise InputError(
            f"{where}: {far.size} of {n_frames} frames have no pose within {max_dt:.4g} s (the first: frame {frame}, "
            f"t={ft[i]:.6f} s, {dt[i]:.6f} s from the nearest pose); the poses span "
            f"t={sorted_ts[0]:.6f}-{sorted_ts[-1]:.6f} s"
        )
    return Trajectory(traj.T_world_cam[idx], traj.timestamps[idx])
