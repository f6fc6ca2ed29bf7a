"""Online TC-Stereo predictor: one stereo frame in, one disparity out, state as a value.

The predictor wraps a :class:`~tcstereo_cli.model.tcstereo.TCStereo` network and does
what the reference's evaluation loop does around it:

* pads the images to a multiple of ``divis_by`` (replicate, :class:`InputPadder`) and
  shifts the principal point by the padding; crops the disparity back;
* turns the two camera-to-world poses into the relative motion the network wants,
  ``T_cur_prev = inv(T_world_cur) @ T_world_prev`` (maps previous-camera points to the
  current camera; computed in float64 with :func:`~tcstereo_cli.geometry.warp.invert_rigid`,
  the project's one torch pose inverse);
* carries the previous refined disparity, hidden states, left features and pose in an
  immutable :class:`StreamState` that :meth:`Predictor.step` returns (the predictor
  itself is never mutated, so several streams can share one predictor);
* runs in ``torch.inference_mode`` (or with autograd when ``grad=True``, for training),
  channels_last where it pays (autocast, CUDA), under autocast for the chosen precision;
* optionally (``compile=True``) runs each part of the network through ``torch.compile``
  (inductor, weights frozen into the graph so convolutions fuse with their activations
  and residual sums): the first frame of each image size pays the compilation (about a
  minute on 2 CPU cores), later frames are faster. Inference only; it needs the C++
  compiler inductor uses, and a failure to compile is a one-line
  :class:`~tcstereo_cli.errors.TcstereoError`.

Modes per frame:

* **temporal** -- the previous frame had a pose and this one has one: the network
  forward-warps the previous state;
* **single-frame** -- no pose now or before (or ``single_frame=True``): frame-0
  initialisation (WTA), like the first frame of a stream;
* **fallback** -- temporal, but the forward-warped mask covers less than
  ``min_coverage`` of the feature-resolution frame (scene cut, pose jump, very large
  motion): the network re-initialises from WTA and ``Prediction.fell_back`` is True.
  In a batch this is decided per item (:attr:`Prediction.item_fell_back`): the items
  below ``min_coverage`` start from WTA, the others stay temporal (the network decides
  for the whole batch, so such a batch runs it a second time, on the temporal items).

Poses are checked to be rigid motions (:func:`~tcstereo_cli.geometry.pose.check_pose`, as a
pose file's are); faults in the inputs raise :class:`~tcstereo_cli.errors.InputError` (a
``ValueError``).

The predictor runs the network at the size of the images it is given: it does not apply
the ``tcstereo`` method's network scale (``--net-scale``, :meth:`TCStereoMethod.network_size
<tcstereo_cli.methods.tcstereo.TCStereoMethod.network_size>`); resize the frames and scale
``K`` first, or drive the network through the method.

Precision: ``"fp32"``, ``"bf16"``, ``"fp16"`` or ``"auto"`` (CUDA: bf16 where supported,
else fp16; CPU: bf16 when the CPU has AMX or AVX-512-BF16 units, else fp32). Autocast
covers the network's convolutions; the cost volume, its lookup, WTA, the warps,
gradient-space candidates and convex upsampling switch autocast off and run in fp32
(see ``model/cost_volume.py``, ``geometry/warp.py``, ``model/disparity_gradients.py``,
``model/upsample.py``), as in the reference.

Example:
    >>> predictor = Predictor(model, iters=5, precision="fp32", device="cpu")  # doctest: +SKIP
    >>> state = predictor.init_state()                                       # doctest: +SKIP
    >>> for left, right, T in frames:                                        # doctest: +SKIP
    ...     pred, state = predictor.step(left, right, state, K, baseline, T)
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import secrets
import warnings
import weakref
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from tcstereo_cli.errors import InputError, TcstereoError
from tcstereo_cli.geometry.pose import check_pose
from tcstereo_cli.geometry.warp import invert_rigid
from tcstereo_cli.model.padding import InputPadder

__all__ = [
    "DEVICE_TYPES",
    "PRECISIONS",
    "FrameInput",
    "Prediction",
    "Predictor",
    "StreamState",
    "compile_parts",
    "cpu_has_fast_bf16",
    "resolve_device",
    "resolve_precision",
]

PRECISIONS = ("auto", "fp32", "bf16", "fp16")
#: the device types the network runs on (:func:`resolve_device`; ``"auto"`` picks one of them)
DEVICE_TYPES = ("cpu", "cuda")
_AUTOCAST_DTYPES = {"bf16": torch.bfloat16, "fp16": torch.float16}
#: a random 63-bit number for each network (model object) a predictor was made over
#: (:attr:`Predictor.network_id`): random, not counted, so that a state saved by one process
#: (``torch.save``) is not taken for another process's network that got the same count
_MODEL_IDS: weakref.WeakKeyDictionary[nn.Module, int] = weakref.WeakKeyDictionary()


def _model_id(model: nn.Module) -> int:
    """The number of ``model`` in :data:`_MODEL_IDS`, given it on first use."""
    found = _MODEL_IDS.get(model)
    return found if found is not None else _MODEL_IDS.setdefault(model, secrets.randbits(63))


@dataclass(frozen=True)
class StreamState:
    """What one stream carries from frame to frame (immutable; tensors are detached fp32).

    Attributes:
        frame_index: number of frames this stream has seen.
        disp_q: ``[B, 1, h, w]`` previous refined disparity, positive pixels at feature
            resolution, padded-image coordinates; ``None`` before the first frame.
        net_list: previous hidden states, one ``[B, C_l, h_l, w_l]`` per GRU level.
        fmap1: ``[B, C, h, w]`` previous left matching features.
        T_world_cam: ``[B, 4, 4]`` float64 camera-to-world pose of the previous frame, or
            ``None`` when that frame had no pose.
        fallbacks: how many frames of this stream fell back to frame-0 initialisation
            (in a batch: in how many frames any item did).
        image_size: ``(H, W)`` of the unpadded images given to :meth:`Predictor.step` on this
            stream: through the ``tcstereo`` method, the network's size (the frames resized by
            its network scale, :meth:`~tcstereo_cli.methods.tcstereo.TCStereoMethod.network_size`),
            not the frames' own.
        network: :attr:`Predictor.network_id` of the predictor that made this state, ``None``
            before the first frame: the disparity, hidden states and features only mean something
            to that network (another one, even of the same input size, has other shapes or
            weights), so :meth:`Predictor.step` refuses a state of another network.
    """

    frame_index: int = 0
    disp_q: Tensor | None = None
    net_list: tuple[Tensor, ...] | None = None
    fmap1: Tensor | None = None
    T_world_cam: Tensor | None = None
    fallbacks: int = 0
    image_size: tuple[int, int] | None = None
    network: tuple[int, int] | None = None

    def to_dict(self) -> dict[str, Any]:
        """This state as plain values, for ``torch.save`` (read back with ``weights_only=True``):
        ``{"frame_index": int, "disp_q": [B, 1, h, w] float32, "net_list": [[B, C_l, h_l, w_l]
        float32, ...], "fmap1": [B, C, h, w] float32, "T_world_cam": [B, 4, 4] float64,
        "fallbacks": int, "image_size": [H, W], "network": [number, divis_by]}`` (None where the
        state holds none). Each tensor is a compact copy on the CPU in its own memory format (a
        channels_last state stays channels_last, as the network made it): a view saved as it is
        takes the storage it lies in along (``fmap1`` is half of the features of both views)."""
        def cpu(t: Tensor | None) -> Tensor | None:
            return None if t is None else t.detach().to("cpu").clone(memory_format=torch.preserve_format)

        return {
            "frame_index": self.frame_index,
            "disp_q": cpu(self.disp_q),
            "net_list": None if self.net_list is None else [cpu(t) for t in self.net_list],
            "fmap1": cpu(self.fmap1),
            "T_world_cam": cpu(self.T_world_cam),
            "fallbacks": self.fallbacks,
            "image_size": None if self.image_size is None else list(self.image_size),
            "network": None if self.network is None else list(self.network),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "StreamState":
        """The state :meth:`to_dict` gave (tensors on the CPU). Its ``network`` stays the one
        recorded: the number of the network of the process that saved it, which no predictor of
        another process has, so that :meth:`Predictor.step` refuses the state until
        :meth:`Predictor.bind_state` makes it a state of a predictor proved to run that network.

        Raises:
            ValueError: ``data`` is not what :meth:`to_dict` gives (a key missing, a value of
                another type, a tensor of another rank or dtype).
        """
        def tensor(value: Any, name: str, dim: int, dtype: torch.dtype) -> Tensor | None:
            if value is None:
                return None
            if not isinstance(value, Tensor) or value.dim() != dim or value.dtype != dtype:
                raise ValueError(f"StreamState.from_dict: {name} must be a {dim}-d {dtype} tensor or None")
            return value

        def pair(value: Any, name: str) -> tuple[int, int] | None:
            if value is None:
                return None
            if not (isinstance(value, (list, tuple)) and len(value) == 2 and all(type(v) is int for v in value)):
                raise ValueError(f"StreamState.from_dict: {name} must be two whole numbers or None")
            return (value[0], value[1])

        try:
            net_list = data["net_list"]
            if net_list is not None and not isinstance(net_list, (list, tuple)):
                raise ValueError("StreamState.from_dict: net_list must be a list of tensors or None")
            counts = (data["frame_index"], data["fallbacks"])
            if not all(type(v) is int and v >= 0 for v in counts):
                raise ValueError("StreamState.from_dict: frame_index and fallbacks must be whole numbers >= 0")
            return cls(
                frame_index=counts[0],
                disp_q=tensor(data["disp_q"], "disp_q", 4, torch.float32),
                net_list=None if net_list is None else tuple(
                    tensor(t, f"net_list[{k}]", 4, torch.float32) for k, t in enumerate(net_list)),
                fmap1=tensor(data["fmap1"], "fmap1", 4, torch.float32),
                T_world_cam=tensor(data["T_world_cam"], "T_world_cam", 3, torch.float64),
                fallbacks=counts[1],
                image_size=pair(data["image_size"], "image_size"),
                network=pair(data["network"], "network"),
            )
        except (KeyError, TypeError) as err:
            raise ValueError(f"StreamState.from_dict: not a saved state ({type(err).__name__} {err})") from None


@dataclass
class Prediction:
    """Output of one :meth:`Predictor.step`.

    Attributes:
        disparity: ``[B, 1, H, W]`` float32 disparity of the left view, positive
            full-resolution pixels, unpadded.
        disp_q: ``[B, 1, h, w]`` refined feature-resolution disparity (padded coordinates).
        fell_back: True when a pose was given but the warp covered less than
            ``min_coverage``, so the frame was initialised from scratch (WTA); in a batch,
            when any item fell back.
        coverage: fraction of the feature-resolution frame covered by the forward warp
            (in a batch, the mean of :attr:`item_coverage`), or None when no warp was made.
        temporal: True when the previous frame's state was used (and did not fall back);
            in a batch, when it was for every item.
        aux: the network's intermediates (``ModelOutput.aux``), for tests and losses. In a
            batch where only some items fell back, the entries of both runs of the network,
            merged per item (the warp's, ``warped_*`` and ``backward_grid``, are left out).
        item_fell_back: ``[B]`` :attr:`fell_back` of each batch item.
        item_coverage: ``[B]`` coverage of each batch item, or None when no warp was made.
        item_temporal: ``[B]`` :attr:`temporal` of each batch item.
    """

    disparity: Tensor
    disp_q: Tensor
    fell_back: bool
    coverage: float | None
    temporal: bool = False
    aux: dict[str, Any] = field(default_factory=dict)
    item_fell_back: tuple[bool, ...] = ()
    item_coverage: tuple[float, ...] | None = None
    item_temporal: tuple[bool, ...] = ()


@dataclass(frozen=True)
class FrameInput:
    """One frame for :meth:`Predictor.run` (the arguments of :meth:`Predictor.step`)."""

    left: Tensor
    right: Tensor
    K: Tensor | None = None
    baseline: Tensor | None = None
    T_world_cam: Tensor | None = None


def cpu_has_fast_bf16() -> bool:
    """True when this CPU has AMX tiles or AVX-512-BF16 (where bf16 autocast pays off)."""
    probes = ("_is_amx_tile_supported", "_is_avx512_bf16_supported")
    for name in probes:
        probe = getattr(torch.cpu, name, None)
        if probe is not None:
            try:
                if probe():
                    return True
            except RuntimeError:
                pass
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    flags = set(text.split())
    return bool(flags & {"amx_bf16", "avx512_bf16"})


def resolve_device(device: str | torch.device = "auto") -> torch.device:
    """The device the network runs on: ``"auto"`` -> CUDA when available, else CPU; ``"cpu"``,
    ``"cuda"`` or ``"cuda:N"`` (or a :class:`torch.device` of those) as given.

    These (:data:`DEVICE_TYPES`) are the only devices supported: the network is not run on any
    other device torch may name (``"mps"``, ``"xpu"``, ``"vulkan"``, ``"meta"``, ...), which
    failed with torch's own errors, at the first frame for ``"meta"``.

    Raises:
        InputError: another or an unknown device; CUDA where torch sees no GPU; ``cuda:N`` for a
            GPU torch does not see. One line:
            ``"device mps: the network runs on cpu or cuda[:N] only; use --device cpu or auto"``.
    """
    if str(device) == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError, ValueError):
        dev = None
    if dev is None or dev.type not in DEVICE_TYPES:
        raise InputError(f"device {device}: the network runs on cpu or cuda[:N] only; use --device cpu or auto")
    if dev.type == "cuda" and not torch.cuda.is_available():
        build = "a CPU build" if torch.version.cuda is None else f"built for CUDA {torch.version.cuda}"
        raise InputError(f"device {device}: CUDA is not available (torch {torch.__version__} is {build}, "
                         "or no GPU is visible); use --device cpu or auto")
    if dev.type == "cuda" and dev.index is not None and dev.index >= torch.cuda.device_count():
        n = torch.cuda.device_count()
        seen = "cuda:0" if n == 1 else f"cuda:0 to cuda:{n - 1}"
        raise InputError(f"device {device}: torch sees {n} GPU{'s' if n != 1 else ''} ({seen}); "
                         "use --device cuda, cpu or auto")
    return dev


def resolve_precision(precision: str, device: torch.device) -> str:
    """Concrete precision (``"fp32"``, ``"bf16"`` or ``"fp16"``) for ``device``.

    ``"auto"``: CUDA -> bf16 if supported, else fp16; CPU -> bf16 if
    :func:`cpu_has_fast_bf16`, else fp32. Explicit values are returned unchanged. The
    reference runs fp16 autocast on CUDA (SPEC section 1); ``"fp16"`` is that, with 10
    stored mantissa bits to bf16's 7 and bf16's range traded for them.
    """
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}")
    if precision != "auto":
        return precision
    if device.type == "cuda":
        return "bf16" if torch.cuda.is_bf16_supported() else "fp16"
    if device.type == "cpu":
        return "bf16" if cpu_has_fast_bf16() else "fp32"
    return "fp32"


def _check(name: str, x: Any, shape: tuple[int | None, ...]) -> None:
    ok = isinstance(x, Tensor) and x.dim() == len(shape) and all(s is None or s == d for s, d in zip(shape, x.shape))
    if not ok:
        want = "[" + ", ".join("*" if s is None else str(s) for s in shape) + "]"
        got = tuple(x.shape) if isinstance(x, Tensor) else type(x).__name__
        raise InputError(f"{name}: expected a tensor of shape {want}, got {got}")


def _check_poses(T_world_cam: Tensor, name: str = "step: T_world_cam") -> None:
    """Each ``[4, 4]`` pose of ``T_world_cam [B, 4, 4]`` is a rigid motion
    (:func:`~tcstereo_cli.geometry.pose.check_pose`); raises :class:`InputError` naming the item
    (``name``, with ``[i]`` in a batch)."""
    poses = T_world_cam.detach().to("cpu", torch.float64).numpy()
    for i, T in enumerate(poses):
        check_pose(T, name if len(poses) == 1 else f"{name}[{i}]")


def _items(x: Any, idx: Tensor) -> Any:
    """The batch items ``idx`` of a tensor ``[B, ...]``, or of each tensor in a list, tuple
    or :class:`TemporalInput` (its fields)."""
    if isinstance(x, Tensor):
        return x.index_select(0, idx)
    if isinstance(x, (list, tuple)):
        return type(x)(_items(v, idx) for v in x)
    return dataclasses.replace(x, **{f.name: _items(getattr(x, f.name), idx) for f in dataclasses.fields(x)})


def _merge_items(full: Any, part: Any, idx: Tensor) -> Any:
    """``full`` (batch ``[B, ...]``) with its items ``idx`` replaced by ``part`` (``[len(idx), ...]``),
    recursing into lists, tuples and dicts; None where the two do not hold the same structure
    (a dict keeps the keys both have)."""
    if isinstance(full, Tensor) and isinstance(part, Tensor):
        fits = full.shape[1:] == part.shape[1:] and part.shape[0] == len(idx) and full.dtype == part.dtype
        return full.index_copy(0, idx, part) if fits else None
    if isinstance(full, (list, tuple)) and isinstance(part, (list, tuple)) and len(full) == len(part):
        return type(full)(_merge_items(a, b, idx) for a, b in zip(full, part))
    if isinstance(full, dict) and isinstance(part, dict):
        merged = {k: _merge_items(full[k], part[k], idx) for k in full if k in part}
        return {k: v for k, v in merged.items() if v is not None}
    return None


def _check_pixels(name: str, x: Tensor) -> None:
    """``x`` holds RGB values in ``[0, 255]``: raise for a bool image (a mask: its 0/1 read as black),
    NaN, inf or values outside, warn for an image no brighter than 1 (one scaled to ``[0, 1]``, or
    an integer one of 0/1, reads as black here)."""
    if x.dtype == torch.bool:
        raise InputError(f"{name}: the image is a bool tensor (a mask?); step takes RGB in [0, 255]")
    lo, hi = (float(v) for v in torch.aminmax(x.detach()))
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise InputError(f"{name}: the image holds NaN or infinite values")
    if lo < 0 or hi > 255:
        raise InputError(f"{name}: RGB values must be in [0, 255], got {lo:g}..{hi:g}")
    if 0 < hi <= 1:
        warnings.warn(f"{name}: the image's values are at most {hi:g}; step takes RGB in [0, 255], not [0, 1]",
                      stacklevel=3)


def compile_parts(model: nn.Module) -> None:
    """``torch.compile`` each top-level part of ``model`` in place (its forward is replaced,
    parameter names and ``state_dict`` keys stay as they are). Compilation happens at the
    first call for each input shape; run the calls inside :func:`_compiled_calls`.
    """
    for part in model.children():
        part.compile(dynamic=False)


@contextlib.contextmanager
def _compiled_calls(enabled: bool) -> Iterator[None]:
    """Context of the calls into a compiled network.

    Inductor's freezing is switched on for them (its ``options=`` argument does not reach
    that setting, so it is patched here, not process-wide): under ``inference_mode`` the
    weights become constants of the graph, so convolutions are pre-packed and fused with
    the activations and sums that follow them (measured on the fast encoder at 640x480:
    62 ms fused against 73 ms with the same graph unfrozen). A failed compilation (no C++
    compiler, an unsupported op, ...) becomes one line.
    """
    if not enabled:
        yield
        return
    import torch._dynamo.exc as dynamo_exc
    import torch._inductor.config as inductor_config

    try:
        with inductor_config.patch(freezing=True):
            yield
    except dynamo_exc.TorchDynamoException as err:
        first = next((line.strip() for line in str(err).splitlines() if line.strip()), type(err).__name__)
        raise TcstereoError(f"tcstereo: --compile failed ({first[:200]}); run without --compile") from None


class Predictor:
    """Runs a TC-Stereo network frame by frame with explicit stream state.

    Args:
        model: a ``TCStereo``, which the predictor then owns: it is moved to ``device``, its
            memory format set and (``compile``) its parts compiled, in place, so two predictors
            with other settings need a model each (``copy.deepcopy``); its train/eval mode is
            left to the caller.
        iters: refinement iterations per frame.
        precision: ``"auto"``, ``"fp32"``, ``"bf16"`` or ``"fp16"`` (see the module).
        device: ``"auto"``, ``"cpu"``, ``"cuda"``, ``"cuda:1"``, ...
        min_coverage: fall back to frame-0 initialisation when the forward-warped mask
            covers less than this fraction of the feature-resolution frame.
        single_frame: never use the previous frame (every frame like frame 0).
        divis_by: padding multiple (32 as the reference).
        channels_last: run convolutions in channels_last memory format; ``None`` (default)
            means on for autocast (bf16 / fp16, where oneDNN / cuDNN are much faster with
            it) and on CUDA, off for fp32 on CPU, whose contiguous kernels reproduce the
            reference numbers (in the badly conditioned frame 2 of the compat vector
            channels_last alone moves p99 from 0.023 to 0.061 px). The model's memory
            format is set accordingly here.
        compile: compile the network's parts with ``torch.compile`` (see the module);
            inference only.

    A state is only taken by a predictor over the same model object (not a copy, not the same
    weights loaded again, not another process's) padding to the same multiple (:attr:`network_id`).
    """

    def __init__(
        self,
        model: nn.Module,
        iters: int = 5,
        precision: str = "auto",
        device: str | torch.device = "auto",
        min_coverage: float = 0.2,
        single_frame: bool = False,
        divis_by: int = 32,
        channels_last: bool | None = None,
        compile: bool = False,
    ) -> None:
        if iters < 1:
            raise ValueError(f"iters must be >= 1, got {iters}")
        if not 0.0 <= min_coverage <= 1.0:
            raise ValueError(f"min_coverage must be in [0, 1], got {min_coverage}")
        self.device = resolve_device(device)
        self.precision = resolve_precision(precision, self.device)
        self.iters = int(iters)
        self.min_coverage = float(min_coverage)
        self.single_frame = bool(single_frame)
        # a network built without the temporal path (``ModelConfig.temporal`` False: the RAFT-Stereo
        # baseline, ablations) ignores the previous frame, so its frames are not temporal either
        self.uses_past = not self.single_frame and bool(getattr(getattr(model, "config", None), "temporal", True))
        self.divis_by = int(divis_by)
        if channels_last is None:
            channels_last = self.precision != "fp32" or self.device.type == "cuda"
        self.channels_last = bool(channels_last)
        memory_format = torch.channels_last if self.channels_last else torch.contiguous_format
        self.model = model.to(self.device).to(memory_format=memory_format)
        self.compile = bool(compile)
        if self.compile:
            compile_parts(self.model)

    @property
    def network_id(self) -> tuple[int, int]:
        """What identifies this predictor's network in the states it returns (:attr:`StreamState.network`):
        ``(number of the model object, divis_by)``; a copy of the model (``copy.deepcopy``, also of the
        method or predictor) is another network."""
        return (_model_id(self.model), self.divis_by)

    def describe(self) -> dict[str, Any]:
        """JSON-serialisable settings."""
        return {
            "iters": self.iters,
            "precision": self.precision,
            "device": str(self.device),
            "min_coverage": self.min_coverage,
            "single_frame": self.single_frame,
            "divis_by": self.divis_by,
            "channels_last": self.channels_last,
            "compile": self.compile,
        }

    def init_state(self) -> StreamState:
        """State of a stream that has seen no frame."""
        return StreamState()

    def state_shapes(self, image_size: tuple[int, int], batch: int) -> dict[str, tuple[int, ...]] | None:
        """The shapes of the tensors of a state this predictor's network makes on ``batch`` images of
        ``image_size`` ``(H, W)`` (unpadded, :attr:`StreamState.image_size`): the one rule of them, which
        :meth:`bind_state` checks a saved state against. The images are padded to a multiple of
        :attr:`divis_by` (``(H_pad, W_pad)``, :class:`InputPadder`), the features are at
        ``1 / 2**n_downsample`` of that (``(h, w)``) and GRU level ``k`` at ``1 / 2**k`` of those::

            disp_q        [B, 1, h, w]
            fmap1         [B, feature_dim, h, w]
            net_list[k]   [B, hidden_dims[k], h / 2**k, w / 2**k]
            T_world_cam   [B, 4, 4]

        (as :meth:`step` makes them: ``tests/test_resume_robustness.py`` runs states through it).
        None for a network that does not say its configuration (``model.config``)."""
        config = getattr(self.model, "config", None)
        if config is None:
            return None
        padded_h, padded_w = InputPadder(image_size, self.divis_by).padded_size
        h, w = padded_h // config.factor, padded_w // config.factor
        shapes: dict[str, tuple[int, ...]] = {"disp_q": (batch, 1, h, w), "fmap1": (batch, config.feature_dim, h, w)}
        for k, channels in enumerate(config.hidden_dims):
            shapes[f"net_list[{k}]"] = (batch, channels, h // 2**k, w // 2**k)
        shapes["T_world_cam"] = (batch, 4, 4)
        return shapes

    def bind_state(self, state: StreamState) -> StreamState:
        """``state``, saved from a predictor over this same network (:meth:`StreamState.to_dict`, in
        this or another process), as a state of this predictor: its tensors on :attr:`device` and its
        ``network`` this predictor's :attr:`network_id`, so that :meth:`step` takes it.

        Binding is the caller's word that the state came from this network: the same weights,
        preset and settings (:meth:`~tcstereo_cli.methods.tcstereo.TCStereoMethod.load_state`
        checks what the state records of them first, and ``tcstereo run --resume`` the run's
        settings before that). What the state itself says is checked here, so that a state that
        does not fit (a file made by hand, with a checksum to match) is refused now, not at the next
        frame: that it was made padding to this predictor's multiple; that it holds a disparity,
        hidden states and features with its image size, or none of them (a stream before its first
        frame); that every tensor has the shape this network makes on images of that size
        (:meth:`state_shapes`: its levels, channels and feature grid) and one batch size; that every
        value is finite, the disparity ``>= 0`` (the network clamps it so) and the pose a rigid motion.

        Raises:
            InputError: a state made with another padding multiple, or whose tensors do not fit
                this network or hold NaN, infinite or negative values; the message names the tensor.
        """
        if state.network is not None and state.network[1] != self.divis_by:
            raise InputError(f"bind_state: the state was made padding to a multiple of {state.network[1]}, this "
                             f"predictor pads to {self.divis_by}")
        tensors: dict[str, Tensor] = {name: t for name, t in (("disp_q", state.disp_q), ("fmap1", state.fmap1),
                                                             ("T_world_cam", state.T_world_cam)) if t is not None}
        tensors.update({f"net_list[{k}]": t for k, t in enumerate(state.net_list or ())})
        stream = (state.disp_q, state.net_list, state.fmap1)
        if state.image_size is None:
            if tensors or state.net_list is not None:
                raise InputError(f"bind_state: the state holds {', '.join(tensors) or 'net_list'} but no image size; "
                                 "a stream before its first frame holds no tensors")
        elif any(t is None for t in stream):
            missing = [name for name, t in zip(("disp_q", "net_list", "fmap1"), stream) if t is None]
            raise InputError(f"bind_state: the state of {state.image_size[1]}x{state.image_size[0]} images holds no "
                             f"{' and no '.join(missing)}")
        elif min(state.image_size) < 1:
            raise InputError(f"bind_state: the state's image size {state.image_size[1]}x{state.image_size[0]} is empty")
        config = getattr(self.model, "config", None)
        if config is not None and state.net_list is not None:
            levels = [int(t.shape[1]) for t in state.net_list]
            if levels != list(config.hidden_dims):
                raise InputError(f"bind_state: the state's hidden states have {levels} channels, this network's "
                                 f"{list(config.hidden_dims)}")
        if config is not None and state.fmap1 is not None and int(state.fmap1.shape[1]) != config.feature_dim:
            raise InputError(f"bind_state: the state's features have {int(state.fmap1.shape[1])} channels, this "
                             f"network's {config.feature_dim}")
        if state.disp_q is not None and state.image_size is not None:  # else it holds no tensor (refused above)
            batches = {name: int(t.shape[0]) for name, t in tensors.items()}
            batch = batches["disp_q"]
            if batch < 1 or any(b != batch for b in batches.values()):
                raise InputError("bind_state: the state's tensors are of other batch sizes ("
                                 + ", ".join(f"{name} {b}" for name, b in batches.items()) + ")")
            shapes = self.state_shapes(state.image_size, batch)
            for name, t in tensors.items():
                want = None if shapes is None else shapes[name]
                if want is not None and tuple(t.shape) != want:
                    h, w = state.image_size
                    raise InputError(f"bind_state: the state's {name} is {list(t.shape)}; this network makes "
                                     f"{list(want)} on {w}x{h} images, {batch} at a time")
                if not bool(torch.isfinite(t).all()):
                    raise InputError(f"bind_state: the state's {name} holds NaN or infinite values")
            if bool((state.disp_q < 0).any()):
                raise InputError(f"bind_state: the state's disp_q holds negative disparities (down to "
                                 f"{float(state.disp_q.min()):g}); the network makes none")
            if state.T_world_cam is not None:
                _check_poses(state.T_world_cam, "bind_state: the state's T_world_cam")

        def here(t: Tensor | None) -> Tensor | None:
            return None if t is None else t.to(self.device)

        return dataclasses.replace(
            state, disp_q=here(state.disp_q), fmap1=here(state.fmap1), T_world_cam=here(state.T_world_cam),
            net_list=None if state.net_list is None else tuple(here(t) for t in state.net_list),
            network=None if state.network is None else self.network_id,
        )

    # ------------------------------------------------------------------ helpers

    def _autocast(self) -> contextlib.AbstractContextManager:
        if self.precision == "fp32":
            return contextlib.nullcontext()
        return torch.autocast(device_type=self.device.type, dtype=_AUTOCAST_DTYPES[self.precision])

    def _image(self, x: Tensor) -> Tensor:
        # The network brings the stacked pair into its weights' memory format itself.
        return x.to(self.device, torch.float32)

    def _temporal_input(
        self, state: StreamState, K: Tensor | None, baseline: Tensor | None, T_world_cam: Tensor | None,
        padder: InputPadder,
    ) -> Any:
        if not self.uses_past or T_world_cam is None or state.T_world_cam is None or state.disp_q is None:
            return None
        assert K is not None and baseline is not None  # step refuses a pose without them, checks their shapes
        from tcstereo_cli.model.tcstereo import TemporalInput

        K_pad = K.to(self.device, torch.float32).clone()
        left, top = padder.shift
        K_pad[:, 0, 2] += left
        K_pad[:, 1, 2] += top
        T_cur = T_world_cam.to(self.device, torch.float64)
        T_cur_prev = invert_rigid(T_cur) @ state.T_world_cam.to(self.device, torch.float64)
        return TemporalInput(
            disp_q=state.disp_q,
            net_list=list(state.net_list or ()),
            fmap1=state.fmap1,
            T_cur_prev=T_cur_prev.to(torch.float32),
            K=K_pad,
            baseline=baseline.to(self.device, torch.float32),
        )

    # ------------------------------------------------------------------ API

    def step(
        self,
        left: Tensor,
        right: Tensor,
        state: StreamState | None,
        K: Tensor | None = None,
        baseline: Tensor | None = None,
        T_world_cam: Tensor | None = None,
        grad: bool = False,
    ) -> tuple[Prediction, StreamState]:
        """Predict one frame of a stream.

        Args:
            left, right: ``[B, 3, H, W]`` RGB in ``[0, 255]`` (unpadded), a float or integer tensor
                (not bool; an image no brighter than 1 is warned of, as one scaled to ``[0, 1]``).
            state: the state a predictor over this network returned for the previous frame, or
                :meth:`init_state` or ``None`` (a new stream).
            K: ``[B, 3, 3]`` tensor, intrinsics of these (unpadded) images, pixels; needed with a pose.
            baseline: ``[B]`` tensor, stereo baseline, metres; needed with a pose (a pose without
                both is refused on every frame, the first of a stream too, and so are a ``K`` or
                ``baseline`` given of another type or shape, with a pose or without).
            T_world_cam: ``[B, 4, 4]`` camera-to-world pose of the left camera (any float
                dtype; used in float64; each a rigid motion), or ``None`` (single-frame mode for
                this frame, and the next frame cannot use this one).
            grad: run with autograd (training); default ``torch.inference_mode``.

        Returns:
            ``(prediction, new_state)``; ``state`` is not modified. Items whose warp covers less
            than ``min_coverage`` fall back, each on its own (:attr:`Prediction.item_fell_back`).

        Raises:
            InputError: bad shapes (of ``K`` and ``baseline`` too, whenever given), bool images,
                values outside ``[0, 255]`` (or NaN), a pose that is not a
                rigid motion (NaN, a scaled rotation, ...) or comes without ``K`` and ``baseline``,
                a ``state`` that is no :class:`StreamState` or one of another network,
                or an image size different from the stream's.
        """
        state = self.init_state() if state is None else state
        if not isinstance(state, StreamState):
            raise InputError(f"step: state must be a StreamState (what init_state() or step() returned) or None; "
                             f"got {type(state).__name__}")
        if state.network is not None and state.network != self.network_id:
            raise InputError("step: state is from another network; start a new stream with init_state()")
        _check("left", left, (None, 3, None, None))
        b, _, h, w = left.shape
        _check("right", right, (b, 3, h, w))
        _check_pixels("left", left)
        _check_pixels("right", right)
        if state.image_size is not None and state.image_size != (h, w):
            raise InputError(
                f"step: image size {(h, w)} differs from this stream's {state.image_size}; start a new stream"
            )
        if K is not None:  # on every frame, not only when a warp uses them
            _check("K", K, (b, 3, 3))
        if baseline is not None:
            _check("baseline", baseline, (b,))
        if T_world_cam is not None:
            _check("T_world_cam", T_world_cam, (b, 4, 4))
            _check_poses(T_world_cam)
            if K is None or baseline is None:
                raise InputError("step: a pose needs K and baseline (pass them, or no pose)")
        padder = InputPadder(left.shape, self.divis_by)
        left_p, right_p = padder.pad(self._image(left), self._image(right))
        temporal = self._temporal_input(state, K, baseline, T_world_cam, padder)

        if grad and self.compile:
            raise ValueError("step: a compiled predictor is for inference; build one with compile=False to train")
        grad_mode = contextlib.nullcontext() if grad else torch.inference_mode()
        with grad_mode, self._autocast(), _compiled_calls(self.compile):
            out = self.model(
                left_p, right_p, temporal=temporal, iters=self.iters,
                min_coverage=self.min_coverage if temporal is not None else 0.0,
            )
            # the network falls back for the whole batch when one item is below min_coverage
            item_coverage = None if out.coverage is None else tuple(out.coverage.float().tolist())
            item_fell_back = (False,) * b if temporal is None or item_coverage is None else \
                tuple(c < self.min_coverage for c in item_coverage)
            kept = [i for i, fell in enumerate(item_fell_back) if not fell]
            if out.fell_back and kept:  # the others run temporally, on their own
                idx = torch.tensor(kept, device=self.device)
                again = self.model(
                    left_p.index_select(0, idx), right_p.index_select(0, idx), temporal=_items(temporal, idx),
                    iters=self.iters, min_coverage=0.0,
                )
                out = dataclasses.replace(out, **{name: _merge_items(getattr(out, name), getattr(again, name), idx)
                                                  for name in ("disp", "disp_q", "net_list", "fmap1", "aux")})
        disparity = padder.unpad(out.disp).float()
        item_temporal = tuple(temporal is not None and not fell for fell in item_fell_back)
        prediction = Prediction(
            disparity=disparity.contiguous(),
            disp_q=out.disp_q.float().clone(),  # its own storage: changing it must not change the state's
            fell_back=any(item_fell_back),
            coverage=None if out.coverage is None else float(out.coverage.float().mean()),
            temporal=all(item_temporal),
            aux=out.aux,
            item_fell_back=item_fell_back,
            item_coverage=item_coverage,
            item_temporal=item_temporal,
        )
        new_state = StreamState(
            frame_index=state.frame_index + 1,
            disp_q=out.disp_q.detach().float(),
            net_list=tuple(n.detach().float() for n in out.net_list),
            fmap1=out.fmap1.detach().float(),
            T_world_cam=None if T_world_cam is None else T_world_cam.detach().to(self.device, torch.float64).clone(),
            fallbacks=state.fallbacks + int(any(item_fell_back)),
            image_size=(h, w),
            network=self.network_id,
        )
        return prediction, new_state

    def run(
        self, frames: Iterable[FrameInput], state: StreamState | None = None, grad: bool = False
    ) -> Iterator[tuple[Prediction, StreamState]]:
        """:meth:`step` over ``frames`` in order, starting from ``state`` (default a new stream);
        yields ``(prediction, state_after_this_frame)``."""
        state = self.init_state() if state is None else state
        for frame in frames:
            prediction, state = self.step(
                frame.left, frame.right, state, frame.K, frame.baseline, frame.T_world_cam, grad=grad
            )
            yield prediction, state
