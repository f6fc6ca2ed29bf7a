"""Stereo methods by name: the :class:`StereoMethod` protocol and the method registry.

A *method* turns a rectified stereo pair into a disparity map, one frame at a
time. Temporal methods carry a state from frame to frame; the state is a value
returned by :meth:`StereoMethod.step` (the method object itself is not
mutated), so a stream can be replayed or two streams can share one method.

Methods are registered by name with a factory. A factory may be a callable or
a ``"module:attribute"`` string that is imported only when the method is
created, so e.g. torch is imported only when ``--method tcstereo`` is used::

    register_method("sgbm", "tcstereo_cli.methods.sgbm:create", "OpenCV semi-global matching",
                    options=("max_disp", "fill"), default_max_disp=128.0)
    method = create_method("sgbm", max_disp=64)
    state = method.init_state()
    out, state = method.step(left, right, state, calib, None)
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from tcstereo_cli.errors import InputError
from tcstereo_cli.geometry.camera import StereoCalibration

__all__ = [
    "MethodEntry",
    "MethodOutput",
    "StereoMethod",
    "available_methods",
    "check_option",
    "check_pose_has_calib",
    "check_state",
    "check_step_inputs",
    "check_stereo_images",
    "create_method",
    "default_max_disp",
    "default_method",
    "get_method_entry",
    "method_available",
    "pose_matrix",
    "register_method",
]


@dataclass
class MethodOutput:
    """What a method returns for one frame.

    Attributes:
        disparity: ``[H, W]`` float32 disparity of the left view in pixels
            (left ``x`` matches right ``x - d``); ``0`` = invalid.
        info: JSON-serialisable per-frame facts, recorded in ``run.json``; their keys are the
            method's (``tcstereo``: ``temporal``, ``fallback``, ``coverage``, see
            :meth:`TCStereoMethod.step <tcstereo_cli.methods.tcstereo.TCStereoMethod.step>`;
            ``sgbm``: ``valid_fraction``, ``num_disparities``, see
            :meth:`SGBMMethod.step <tcstereo_cli.methods.sgbm.SGBMMethod.step>`).
    """

    disparity: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)


@runtime_checkable
class StereoMethod(Protocol):
    """A stereo matcher driven frame by frame.

    Attributes:
        name: the registry name (``"sgbm"``, ``"tcstereo"``).
        temporal: ``True`` when the state carries information from one frame
            to the next (on ``--resume`` the pipeline then continues from the state its
            resume point saved, or else replays the earlier frames); ``False`` for per-frame
            methods, whose state is never saved (a resume starts them at :meth:`init_state`).
            A method without this attribute is treated as temporal.

    Optional: ``network_size(size_hw) -> (H, W)``, the size a method resizes frames of
    ``size_hw`` to before matching (``tcstereo``'s ``--net-scale``); the pipeline records it
    in ``run.json`` and the run summary. A method without it matches at the frame size.

    Optional, for temporal methods: ``save_state(state) -> dict`` and ``load_state(data) -> state``,
    the state as plain values and back, for the run's resume point
    (:mod:`~tcstereo_cli.resume_point`): ``save_state`` gives torch tensors, numbers, strings,
    None and lists, tuples and dicts of them (the file is read with ``torch.load(weights_only=True)``,
    which loads nothing else; a numpy array is saved as a tensor and given back as one), and
    ``load_state`` makes from them a state this method object takes, in this process or another,
    raising :class:`~tcstereo_cli.errors.InputError` for data of another network or that is no
    saved state (the pipeline then replays). The pipeline calls ``load_state`` only once
    ``--resume`` found the run's settings (method options, weights' hash) those the state was
    saved with. A temporal method without them is replayed on every resume
    (:meth:`TCStereoMethod.save_state <tcstereo_cli.methods.tcstereo.TCStereoMethod.save_state>`).
    """

    name: str

    def init_state(self) -> Any:
        """The state before the first frame of a stream."""

    def step(
        self,
        left: np.ndarray,
        right: np.ndarray,
        state: Any,
        calib: StereoCalibration | None,
        T_world_cam: np.ndarray | None,
    ) -> tuple[MethodOutput, Any]:
        """Disparity of one frame.

        Args:
            left, right: ``[H, W, 3]`` uint8 RGB rectified images of the same size.
            state: the state returned by the previous call (or :meth:`init_state`;
                ``None`` starts a stream too).
            calib: calibration of these images (already rescaled), a
                :class:`StereoCalibration`, or ``None`` when the user gave none.
            T_world_cam: ``[4, 4]`` float64 camera-to-world pose of the left
                camera at this frame, or ``None`` without poses. A pose needs ``calib``
                (:func:`check_pose_has_calib`): without one it is refused, as ``tcstereo run``
                refuses poses without ``--calib``. The built-in methods check these arguments alike,
                those they do not use too (:func:`check_step_inputs`, which a registered method
                should call so that it behaves the same).
        Returns:
            ``(output, new_state)``; ``output.disparity`` is ``[H, W]`` float32.
        Raises:
            InputError: images, a calibration, a pose (one without ``calib`` too) or a state the
                method cannot take.
        """

    def describe(self) -> dict[str, Any]:
        """JSON-serialisable description for ``run.json`` / ``tcstereo info``:
        method name, settings, weights path and hash, preset, ..."""


def check_option(who: str, name: str, value: Any, kind: str) -> None:
    """Refuse a method option of the wrong type, as a library caller may pass one (``"false"`` for
    a flag read ``True``; ``2.7`` iterations cut to 2): ``kind`` is ``"flag"`` (a bool), ``"count"``
    (an int >= 1) or ``"positive"`` (a number > 0); None passes (the default).

    Raises:
        InputError: ``"sgbm: max_disp must be a number > 0, got '64'"``.
    """
    if value is None:
        return
    number = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
    fits = {"flag": isinstance(value, (bool, np.bool_)),
            "count": number and float(value).is_integer() and value >= 1,
            "positive": number and math.isfinite(float(value)) and value > 0}[kind]
    if not fits:
        what = {"flag": "True or False", "count": "a whole number >= 1", "positive": "a number > 0"}[kind]
        raise InputError(f"{who}: {name} must be {what}, got {value!r}")


def check_stereo_images(left: Any, right: Any, who: str) -> None:
    """Raise :class:`InputError` (prefixed ``who``) unless ``left`` and ``right`` are what
    :meth:`StereoMethod.step` takes: numpy ``[H, W, 3]`` uint8 RGB arrays of one shape, not
    empty. Float images in [0, 1] or 16-bit ones would otherwise be matched as if they were
    0..255, and empty ones fail deep in OpenCV."""
    for label, img in (("left", left), ("right", right)):
        if not isinstance(img, np.ndarray):
            raise InputError(f"{who}: {label} must be a numpy [H, W, 3] uint8 array, got {type(img).__name__}")
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise InputError(f"{who}: {label} must be [H, W, 3] uint8 RGB (0..255), got {list(img.shape)} {img.dtype}")
        if img.size == 0:
            raise InputError(f"{who}: {label} is empty ({img.shape[1]}x{img.shape[0]} px)")
    if left.shape != right.shape:
        raise InputError(f"{who}: left {list(left.shape)} and right {list(right.shape)} differ in size")


def check_pose_has_calib(calib: StereoCalibration | None, T_world_cam: Any, who: str) -> None:
    """The rule of :meth:`StereoMethod.step` for every method: a pose is only given with the
    calibration that relates it to the pixels (``tcstereo run`` refuses poses without ``--calib``
    too); a method that ignores poses refuses one without a calibration all the same, so that
    code written for one method behaves the same with another.

    Raises:
        InputError: ``"tcstereo: a pose (T_world_cam) needs a calibration (calib); pass one, or no pose"``.
    """
    if T_world_cam is not None and calib is None:
        raise InputError(f"{who}: a pose (T_world_cam) needs a calibration (calib); pass one, or no pose")


def check_state(state: Any, state_type: type | None, who: str) -> None:
    """Raise :class:`InputError` (prefixed ``who``) unless ``state`` is one a method of
    :meth:`StereoMethod.step` takes: ``None`` (a new stream) or, for a method whose states are
    values of ``state_type`` (``StreamState`` for ``tcstereo``), one of those; a method whose
    state is always ``None`` (``sgbm``) passes ``state_type=None``.

    Raises:
        InputError: ``"tcstereo: state must be what init_state() or step() returned, or None; got str"``.
    """
    if state is None or (state_type is not None and isinstance(state, state_type)):
        return
    raise InputError(f"{who}: state must be what init_state() or step() returned, or None; got {type(state).__name__}")


def pose_matrix(T_world_cam: Any, who: str) -> np.ndarray:
    """``T_world_cam`` as a ``[4, 4]`` float64 array, checked to be a rigid motion
    (:func:`~tcstereo_cli.geometry.pose.check_pose`, as a pose file's are).

    Raises:
        InputError: ``"tcstereo: T_world_cam must be [4, 4], got [3, 4]"``; not numbers; not rigid
            (``"tcstereo: T_world_cam: pose contains NaN or infinite values"``).
    """
    from tcstereo_cli.geometry.pose import check_pose  # here: it imports scipy, which the commands start without

    try:
        T = np.asarray(T_world_cam, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{who}: T_world_cam must be a [4, 4] array of numbers, got "
                         f"{type(T_world_cam).__name__}") from None
    if T.shape != (4, 4):
        raise InputError(f"{who}: T_world_cam must be [4, 4], got {list(T.shape)}")
    check_pose(T, f"{who}: T_world_cam")
    return T


def check_step_inputs(left: Any, right: Any, state: Any, calib: Any, T_world_cam: Any, who: str,
                      state_type: type | None = None) -> np.ndarray | None:
    """The checks of the arguments of :meth:`StereoMethod.step` that every method makes, those it does
    not use too, so that a method refuses what another refuses, in the same words (prefixed ``who``):
    the images (:func:`check_stereo_images`), the state (:func:`check_state`), a ``calib`` that is
    no :class:`StereoCalibration`, a pose that is not a ``[4, 4]`` rigid motion (:func:`pose_matrix`)
    and a pose without a calibration (:func:`check_pose_has_calib`), in that order.

    Args:
        left, right: the frames given to ``step``.
        state: the state given to ``step``.
        calib: a :class:`StereoCalibration` or None.
        T_world_cam: a ``[4, 4]`` camera-to-world pose or None.
        who: the message prefix (``"tcstereo"``, ``"SGBMMethod.step"``).
        state_type: the type of the method's states, None for a method whose state is always None.
    Returns:
        the pose as a ``[4, 4]`` float64 array, or None without one.
    Raises:
        InputError: ``"SGBMMethod.step: calib must be a StereoCalibration (as read_calibration returns) or
            None, got dict"``, and the messages of the checks above.
    """
    check_stereo_images(left, right, who)
    check_state(state, state_type, who)
    if calib is not None and not isinstance(calib, StereoCalibration):
        raise InputError(f"{who}: calib must be a StereoCalibration (as read_calibration returns) or None, "
                         f"got {type(calib).__name__}")
    T = None if T_world_cam is None else pose_matrix(T_world_cam, who)
    check_pose_has_calib(calib, T, who)
    return T


Factory = Callable[..., StereoMethod]


@dataclass(frozen=True)
class MethodEntry:
    """A registered method.

    Attributes:
        name: registry name.
        factory: callable ``factory(**options) -> StereoMethod`` or a
            ``"module:attribute"`` string naming one (imported on first use).
        help: one-line description for ``--help`` and ``tcstereo info``.
        options: names of the keyword options the factory accepts; others are
            refused with a one-line message.
        default_max_disp: for a method that takes the option ``max_disp``, the largest disparity it
            searches without one, pixels of the frames it is given (its factory's default): a run scales
            it with ``--scale`` and compares it on ``--resume`` (``sgbm``: 128). None: the method takes no
            ``max_disp``, or does not say what it searches without one (a run then passes it only when
            ``--max-disp`` is given).

    Raises:
        ValueError: ``default_max_disp`` not a number > 0, or given for a method without the option.
    """

    name: str
    factory: Factory | str
    help: str
    options: tuple[str, ...] = ()
    default_max_disp: float | None = None

    def __post_init__(self) -> None:
        if self.default_max_disp is None:
            return
        if "max_disp" not in self.options:
            raise ValueError(f"method {self.name!r}: default_max_disp is given, but max_disp is not one of its options")
        try:
            check_option(f"method {self.name!r}", "default_max_disp", self.default_max_disp, "positive")
        except InputError as err:  # the registering code's fault, as a name registered twice is
            raise ValueError(str(err)) from None

    def load_factory(self) -> Factory:
        """The factory callable (imports its module if given as a string).

        Raises:
            InputError: the module cannot be imported (e.g. a missing dependency).
        """
        if callable(self.factory):
            return self.factory
        module_name, _, attr = self.factory.partition(":")
        try:
            module = importlib.import_module(module_name)
        except ImportError as err:
            raise InputError(f"method {self.name!r} is not available: {err}") from err
        try:
            return getattr(module, attr or "create")
        except AttributeError:
            raise InputError(f"method {self.name!r} is not available: {module_name} has no {attr!r}") from None


_REGISTRY: dict[str, MethodEntry] = {}


def register_method(
    name: str,
    factory: Factory | str,
    help: str,
    options: tuple[str, ...] | list[str] = (),
    replace: bool = False,
    default_max_disp: float | None = None,
) -> None:
    """Register a method under ``name``.

    Args:
        name: registry name, used by ``--method``.
        factory: ``factory(**options) -> StereoMethod`` or ``"module:attribute"``.
        help: one-line description.
        options: keyword options the factory accepts.
        replace: allow replacing an existing entry (tests, plug-ins).
        default_max_disp: what a method taking ``max_disp`` searches without one
            (:attr:`MethodEntry.default_max_disp`).
    Raises:
        ValueError: ``name`` is already registered and ``replace`` is false; a ``default_max_disp``
            :class:`MethodEntry` refuses.
    """
    if name in _REGISTRY and not replace:
        raise ValueError(f"register_method: method {name!r} is already registered")
    _REGISTRY[name] = MethodEntry(name, factory, help, tuple(options), default_max_disp)


def available_methods() -> dict[str, str]:
    """Registered method names (sorted) with their one-line help."""
    return {name: _REGISTRY[name].help for name in sorted(_REGISTRY)}


def get_method_entry(name: str) -> MethodEntry:
    """The registry entry of ``name``.

    Raises:
        InputError: no method of that name.
    """
    try:
        return _REGISTRY[name]
    except KeyError:
        raise InputError(f"unknown method {name!r}; available: {', '.join(sorted(_REGISTRY))}") from None


def default_max_disp(name: str) -> float | None:
    """The largest disparity method ``name`` searches when given no ``max_disp``, pixels of the frames it
    is given (:attr:`MethodEntry.default_max_disp`); None for a method that takes none or does not say,
    or one not registered (a run.json's method since removed)."""
    entry = _REGISTRY.get(name)
    return None if entry is None else entry.default_max_disp


def method_available(name: str) -> bool:
    """True when ``name`` is registered and its factory can be imported."""
    try:
        get_method_entry(name).load_factory()
    except InputError:
        return False
    return True


def create_method(name: str, **options: Any) -> StereoMethod:
    """Build the method ``name`` with keyword ``options``.

    The options are those of ``tcstereo run``, a keyword for each flag (``single_frame`` is
    ``--single-frame``, ``itr`` is named ``--itr`` in the message that refuses it).

    Raises:
        InputError: unknown method, an option the method does not take, or a
            method whose module cannot be imported.
    """
    entry = get_method_entry(name)
    unknown = sorted(set(options) - set(entry.options))
    if unknown:
        flags = ", ".join("--" + k.replace("_", "-") for k in unknown)
        accepted = ", ".join("--" + k.replace("_", "-") for k in entry.options) or "none"
        raise InputError(f"method {name!r} does not take {flags} (it takes: {accepted})")
    return entry.load_factory()(**options)


def default_method() -> str:
    """``"tcstereo"`` when the network and its default weights are installed, else ``"sgbm"``."""
    try:
        from tcstereo_cli.methods import tcstereo
    except ImportError:
        return "sgbm"
    try:
        return "tcstereo" if tcstereo.has_default_weights() else "sgbm"
    except (NotImplementedError, OSError, ImportError):
        return "sgbm"


register_method(
    "sgbm",
    "tcstereo_cli.methods.sgbm:create",
    "OpenCV semi-global block matching (classical, CPU, per frame)",
    options=("max_disp", "fill", "block_size"),
    default_max_disp=128.0,
)
register_method(
    "tcstereo",
    "tcstereo_cli.methods.tcstereo:create",
    "TC-Stereo network (temporally consistent, uses poses when given)",
    options=("weights", "preset", "iters", "single_frame", "precision", "device", "compile", "net_scale"),
)
