"""``--method tcstereo``: the TC-Stereo network as a :class:`StereoMethod` of the run pipeline.

The adapter only converts at the boundary -- numpy ``[H, W, 3]`` uint8 RGB frames,
:class:`StereoCalibration` and ``T_world_cam [4, 4]`` (camera-to-world, float64) in;
``[H, W]`` float32 disparity out -- and delegates everything else to
:class:`~tcstereo_cli.model.predictor.Predictor`. The stream state is the predictor's
immutable :class:`~tcstereo_cli.model.predictor.StreamState`.

Weights (``--weights PATH``):

* our checkpoint format (``model/weights.py: save_checkpoint``): the preset stored in the
  file is used (``--preset``, if given, must describe the same network);
* anything else is read as a reference ``.pth`` (``{'model': state_dict}`` or a bare
  state_dict, ``module.`` prefix optional) into the ``--preset`` network (default
  ``official``); keys are mapped and checked strictly.
* no ``--weights``: the shipped default, :data:`DEFAULT_WEIGHTS`
  (``tcstereo_cli/weights/default.pt``, our format), when present.

A frame without a pose runs in single-frame mode; a pose without a calibration is refused
(:class:`InputError`, as ``tcstereo run`` refuses poses without ``--calib``): it cannot be used to
warp. :meth:`TCStereoMethod.step` takes the calibration as a :class:`StereoCalibration` (what
``io.calib.read_calibration`` returns) and the pose as a ``[4, 4]`` rigid motion
(:func:`~tcstereo_cli.geometry.pose.check_pose`), checked as ``sgbm`` checks them
(:func:`~tcstereo_cli.methods.registry.check_step_inputs`); a ``state`` of None starts a new stream, as
:meth:`TCStereoMethod.init_state` does, and a state is only taken by the method (its network)
that made it. :meth:`TCStereoMethod.save_state` and :meth:`TCStereoMethod.load_state` carry a state
to another method object of the same network, in this process or another (a resumed run's, from its
resume point): ``load_state`` takes it only when the weights' hash, preset and predictor settings it
records are the method's own (a network scale that gives other frames sizes is refused by the step).

Network scale (``--net-scale``): the network sees the frames resized by a factor ``s``
(with the calibration scaled to match) and its disparity is resized back to the frame
size and divided by ``s``. ``"auto"`` (the default) resizes frames towards the width
the weights' preset works best at (:attr:`Preset.net_width`: 640 px for ``fast``), by
a factor between :data:`AUTO_MIN_SCALE` and :data:`AUTO_MAX_SCALE` that never makes
them wider than :data:`AUTO_MAX_WIDTH` times that width, and leaves the frames
as they are for presets without one (``official``, whose reference weights run at the
input size). The ``fast`` grid is 1/8 of the input: at 320x240 it is 40x30 cells, too
coarse for thin structures and depth edges, while at 1280x960 disparities reach twice
the range the weights were trained on. Measured on generated validation sequences
(``docs/training.md``, "Network scale"): 320 and 480 px frames gain 20-30 % at 2x and
1.33x, 960 to 1920 px frames 20-80 % at 0.67x and 0.5x, 2560 px frames 18-65 % at
0.375x rather than 0.5x, and 640 px frames lose when enlarged.

The network input must be more than :data:`NET_MIN_LONG_SIDE_PX` on its longer side (the
``fast`` network's coarsest grid, 1/32 of its padded input, is a single cell below that, where
its instance norm fails) and at most the frames' limit, ``resize.FRAME_SIDE_PX``, a side;
:meth:`TCStereoMethod.network_size` refuses other sizes, and ``run_sequence`` asks it before it
makes the output folder.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np

from tcstereo_cli.errors import CheckpointError, InputError
from tcstereo_cli.geometry.camera import StereoCalibration
from tcstereo_cli.io.file_hash import file_sha256
from tcstereo_cli.methods.registry import MethodOutput, check_option, check_state, check_step_inputs
from tcstereo_cli.resize import FRAME_SIDE_PX, resize_disparity, resize_image, scaled_size

__all__ = [
    "AUTO_MAX_SCALE",
    "AUTO_MAX_WIDTH",
    "AUTO_MIN_SCALE",
    "DEFAULT_WEIGHTS",
    "NET_MIN_LONG_SIDE_PX",
    "TCStereoMethod",
    "create",
    "describe_default_weights",
    "has_default_weights",
    "network_scale",
]

#: Where shipped weights live (our checkpoint format).
DEFAULT_WEIGHTS = Path(__file__).resolve().parents[1] / "weights" / "default.pt"
_CHECKPOINT_FORMAT = "tcstereo-checkpoint"
#: ``net_scale="auto"`` resizes frames towards the preset's ``net_width`` by a factor of at
#: least this ...
AUTO_MIN_SCALE = 0.5
#: ... and at most this ...
AUTO_MAX_SCALE = 2.0
#: ... and the frames the network sees are at most this many times ``net_width`` wide (960 px
#: for ``fast``): past 1920 px, half the width still leaves disparities the weights never saw.
AUTO_MAX_WIDTH = 1.5
#: The network's input must be longer than this on its longer side: at 32x32 px and below, the
#: coarsest grid of the ``fast`` network is 1x1 and its instance norm raises (33x17 runs).
NET_MIN_LONG_SIDE_PX = 32


def network_scale(net_scale: float | str, width: int, net_width: int | None) -> float:
    """The factor frames ``width`` pixels wide are resized by for the network.

    Args:
        net_scale: ``"auto"`` or a factor ``> 0`` (returned as it is).
        width: frame width, pixels.
        net_width: the width the weights work best at (:attr:`Preset.net_width`), or None.
    Returns:
        for ``"auto"``: ``net_width / width`` clipped to ``[0.5, 2]``, and to at most
        ``1.5 * net_width / width``; 1 without ``net_width``.
    """
    if net_scale != "auto":
        return float(net_scale)
    if net_width is None:
        return 1.0
    return min(max(net_width / width, AUTO_MIN_SCALE), AUTO_MAX_SCALE, AUTO_MAX_WIDTH * net_width / width)


def _check_net_scale(net_scale: float | str) -> float | str:
    """``"auto"`` or the factor as a float; anything else is an :class:`InputError`."""
    if isinstance(net_scale, str) and net_scale.strip().lower() == "auto":
        return "auto"
    try:
        value = float(net_scale)
    except (TypeError, ValueError):
        value = float("nan")
    if not value > 0 or value == float("inf"):
        raise InputError(f"--net-scale: expected 'auto' or a factor > 0, got {net_scale!r}")
    return value


def has_default_weights() -> bool:
    """True when shipped weights exist at :data:`DEFAULT_WEIGHTS`."""
    return DEFAULT_WEIGHTS.is_file()


def _peek(path: Path) -> Any:
    """The checkpoint object, memory-mapped where torch can (cheap), or None when it cannot be read:
    a file ``torch.save`` wrote in its legacy (non-zip) format cannot be memory-mapped and is read
    whole, so that one of ours in it is not taken for the authors' weights."""
    import torch

    for mmap in (True, False):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                return torch.load(path, map_location="cpu", weights_only=True, mmap=mmap)
        except Exception:  # noqa: BLE001, PERF203 - the strict loader reports the fault in one line
            continue
    return None


def describe_weights(path: str | Path) -> dict[str, Any]:
    """What the weights file ``path`` is (the fields of a file not in our checkpoint format are None).

    Returns:
        ``{"path", "preset", "net_width", "sha256", "sha256_ok", "file_sha256", "dtype",
        "size_bytes", "steps", "total_steps", "init", "averaged", "recipe"}``; ``net_width`` is
        the width ``--net-scale auto`` aims at (None: frames run at their size); ``sha256`` is the
        hash of the tensors the file records (:func:`~tcstereo_cli.model.weights.state_dict_sha256`,
        not the hash of the file, which is ``file_sha256``), and ``sha256_ok`` whether the tensors
        hash to it, as loading them checks (None: the file holds no tensors of our format);
        ``dtype`` is how the floating tensors are stored (``"float16"``); ``steps`` (of the last
        training run, 0 for an average of trained weights), ``total_steps`` (fine-tuning
        included), ``init`` (the weights that run started from), ``averaged`` (for a weight
        average: its sources' sha256, steps and weights, see :mod:`tcstereo_cli.train.average`)
        and ``recipe`` (the command that made them) come from the checkpoint's ``extra`` and are
        None when it does not record them.
    """
    from tcstereo_cli.model.weights import recorded_steps

    path = Path(path)
    obj = _peek(path)
    meta = obj if isinstance(obj, dict) and obj.get("format") == _CHECKPOINT_FORMAT else {}
    extra = meta.get("extra") or {}
    state = meta.get("state_dict")
    return {
        "path": str(path),
        "preset": meta.get("preset"),
        "net_width": _preset_net_width(meta.get("preset")),
        "sha256": meta.get("sha256"),
        "sha256_ok": _tensors_hash_to(state, meta.get("sha256")),
        "file_sha256": file_sha256(path),
        "dtype": _storage_dtype(state),
        "size_bytes": path.stat().st_size,
        "steps": extra.get("steps"),
        "total_steps": recorded_steps(extra),
        "init": extra.get("init"),
        "averaged": extra.get("averaged"),
        "recipe": (extra.get("recipe") or {}).get("command"),
    }


def describe_default_weights() -> dict[str, Any] | None:
    """:func:`describe_weights` of the shipped weights, or None when absent."""
    return describe_weights(DEFAULT_WEIGHTS) if has_default_weights() else None


def _is_state_dict(state: Any) -> bool:
    """Whether ``state`` is a non-empty dict of tensors."""
    import torch

    return isinstance(state, dict) and bool(state) and all(isinstance(t, torch.Tensor) for t in state.values())


def _tensors_hash_to(state: Any, recorded: Any) -> bool | None:
    """Whether the tensors of ``state`` hash to ``recorded`` as :func:`~tcstereo_cli.model.weights.load_checkpoint`
    checks it; None when ``state`` holds no tensors."""
    from tcstereo_cli.model.weights import state_dict_sha256

    return state_dict_sha256(state) == recorded if _is_state_dict(state) else None


def _storage_dtype(state: Any) -> str | None:
    """The dtypes the floating tensors of ``state`` are stored in (``"float16"``; several joined
    by ``+``); None when it holds none."""
    if not _is_state_dict(state):
        return None
    dtypes = sorted({str(t.dtype).removeprefix("torch.") for t in state.values() if t.is_floating_point()})
    return "+".join(dtypes) or None


def _preset_net_width(preset: str | None) -> int | None:
    """:attr:`Preset.net_width` of a registered preset; None for others (e.g. test presets)."""
    from tcstereo_cli.model.registry import PRESETS

    return PRESETS[preset].net_width if preset in PRESETS else None


def _config_for(preset: str) -> Any:
    from tcstereo_cli.model.registry import available_presets, get_config

    try:
        return get_config(preset)
    except (KeyError, ValueError):
        raise InputError(f"--preset: unknown preset {preset!r}; available: {', '.join(available_presets())}") from None


def _load_model(weights: Path, preset: str | None) -> tuple[Any, dict[str, Any]]:
    """``(model in eval mode, weights description)`` from a checkpoint of either format."""
    from tcstereo_cli.model.tcstereo import TCStereo
    from tcstereo_cli.model.weights import check_checkpoint_file, load_checkpoint, load_weights

    weights = check_checkpoint_file(weights)
    obj = _peek(weights)
    ours = isinstance(obj, dict) and obj.get("format") == _CHECKPOINT_FORMAT
    if ours:
        model, meta = load_checkpoint(weights)
        if preset is not None and _config_for(preset) != model.config:
            raise CheckpointError(
                f"{weights}: checkpoint holds preset {meta['preset']!r}, which differs from --preset {preset!r}"
            )
        info = {"format": _CHECKPOINT_FORMAT, "preset": meta["preset"], "sha256": meta["sha256"]}
    else:
        preset = preset or "official"
        model = TCStereo(_config_for(preset))
        info = load_weights(model, weights)
        info["preset"] = preset
    info["path"] = str(weights)
    model.eval()
    return model, info


class TCStereoMethod:
    """StereoMethod over a :class:`~tcstereo_cli.model.predictor.Predictor`.

    Args:
        predictor: the configured predictor (holds the network).
        weights_info: description of the loaded weights (path, format, preset, sha256).
        net_scale: ``"auto"`` or the factor the frames are resized by for the network
            (see the module docstring and :func:`network_scale`).
    """

    name = "tcstereo"

    def __init__(self, predictor: Any, weights_info: dict[str, Any], net_scale: float | str = "auto") -> None:
        self.predictor = predictor
        self.weights_info = dict(weights_info)
        self.temporal = predictor.uses_past
        self.net_scale = _check_net_scale(net_scale)
        self.net_width = _preset_net_width(self.weights_info.get("preset"))

    def init_state(self) -> Any:
        return self.predictor.init_state()

    def _network_facts(self) -> dict[str, Any]:
        """What a saved state records of the network that made it, and :meth:`load_state` compares:
        the weights' hash and preset and the predictor's settings. Not the network scale as given:
        ``auto`` and the factor it chose make one network input, which the state itself records
        (``StreamState.image_size``; :meth:`~tcstereo_cli.model.predictor.Predictor.step` refuses a
        state of another input size)."""
        return {"weights_sha256": self.weights_info.get("sha256"), "preset": self.weights_info.get("preset"),
                **self.predictor.describe()}

    def save_state(self, state: Any) -> dict[str, Any]:
        """``state`` (a :class:`~tcstereo_cli.model.predictor.StreamState` of this method, or None: a
        new stream, saved as :meth:`init_state`, which :meth:`load_state` gives back and :meth:`step`
        takes as it takes None) as plain values, for a resume point: ``{"network": what identifies
        this network (its weights' sha256, preset and predictor settings), "stream":
        StreamState.to_dict()}``.

        Raises:
            InputError: a state :meth:`step` refuses for not being a state
                (:func:`~tcstereo_cli.methods.registry.check_state`).
        """
        from tcstereo_cli.model.predictor import StreamState

        check_state(state, StreamState, "tcstereo")
        state = self.init_state() if state is None else state
        return {"network": self._network_facts(), "stream": state.to_dict()}

    def load_state(self, data: dict[str, Any]) -> Any:
        """The state :meth:`save_state` gave (in this or another process), bound to this method's
        network (:meth:`~tcstereo_cli.model.predictor.Predictor.bind_state`) when the network it
        records is this one: the same weights (sha256), preset and predictor settings.

        Raises:
            InputError: a state of another network (``"tcstereo: the saved state is of another
                network (its iters is 2, this one's 1)"``), or not one :meth:`save_state` gave.
        """
        from tcstereo_cli.model.predictor import StreamState

        recorded, facts = data.get("network") if isinstance(data, dict) else None, self._network_facts()
        if not isinstance(recorded, dict):
            raise InputError("tcstereo: not a saved state (it records no network)")
        for key, value in facts.items():
            if recorded.get(key) != value:
                raise InputError(f"tcstereo: the saved state is of another network (its {key} is "
                                 f"{recorded.get(key)!r}, this one's {value!r})")
        try:
            stream = StreamState.from_dict(data["stream"])
        except (KeyError, ValueError) as err:
            raise InputError(f"tcstereo: not a saved state ({err})") from None
        return self.predictor.bind_state(stream)

    def network_size(self, size_hw: tuple[int, int]) -> tuple[int, int]:
        """``(H, W)`` of what the network sees for frames of ``size_hw`` (see ``net_scale``).

        Raises:
            InputError: a size the network cannot take: at most :data:`NET_MIN_LONG_SIDE_PX` on
                its longer side, or a side over the frames' limit (``resize.FRAME_SIDE_PX``); empty
                frames.
        """
        if min(size_hw) < 1:
            raise InputError(f"tcstereo: the frames are empty ({size_hw[1]}x{size_hw[0]} px)")
        factor = network_scale(self.net_scale, size_hw[1], self.net_width)
        net = scaled_size(size_hw, factor)
        if max(net) <= NET_MIN_LONG_SIDE_PX or max(net) > FRAME_SIDE_PX[1]:
            given = f"{factor:g}" if self.net_scale != "auto" else f"auto ({factor:g})"
            raise InputError(f"--net-scale {given} makes the network input {net[1]}x{net[0]} px for the "
                             f"{size_hw[1]}x{size_hw[0]} frames; it must be longer than {NET_MIN_LONG_SIDE_PX} px "
                             f"on its longer side and at most {FRAME_SIDE_PX[1]} px a side")
        return net

    def step(
        self,
        left: np.ndarray,
        right: np.ndarray,
        state: Any,
        calib: StereoCalibration | None,
        T_world_cam: np.ndarray | None,
    ) -> tuple[MethodOutput, Any]:
        """One frame: ``left, right [H, W, 3] uint8`` RGB, ``T_world_cam [4, 4]`` or None ->
        ``MethodOutput(disparity [H, W] float32 pixels, info)``.

        Args:
            left, right: ``[H, W, 3]`` uint8 RGB rectified frames of one size (the stream's).
            state: what :meth:`init_state` or the previous step of this method returned, or None
                (a new stream). A state of another method's network is refused, even one of the
                same network size.
            calib: the frames' :class:`StereoCalibration`, or None (then single-frame mode).
            T_world_cam: ``[4, 4]`` float64 camera-to-world pose of the left camera (a rigid
                motion), or None (single-frame mode for this frame). A pose needs ``calib``: given
                without one it is refused, as it cannot be used to warp.
        Returns:
            ``(MethodOutput, new_state)``; ``MethodOutput.info`` is
            ``{"temporal": bool, "fallback": bool, "coverage": float | None}``:

            * ``temporal``: the previous frame's state was warped into this frame (this frame and
              the previous one had a pose and a calibration, and the warp covered enough of it);
            * ``fallback``: a warp was made but covered less than the predictor's
              ``min_coverage`` (scene cut, pose jump), so the frame started afresh like a first
              frame;
            * ``coverage``: the fraction of the network's feature grid the warp covered, rounded to
              4 decimals, or None when no warp was made (first frame, no pose, single-frame).

        Raises:
            InputError: images :func:`check_stereo_images` refuses; frames of another network size
                than the stream's; a ``calib`` that is no :class:`StereoCalibration`; a pose that is
                not a ``[4, 4]`` rigid motion, or one without ``calib``
                (``"tcstereo: a pose (T_world_cam) needs a calibration (calib); pass one, or no
                pose"``); a ``state`` that is not this method's (``"tcstereo: state is from another
                network; start a new stream with init_state()"``).
        """
        import torch

        from tcstereo_cli.model.predictor import StreamState

        T = check_step_inputs(left, right, state, calib, T_world_cam, "tcstereo", StreamState)
        state = self.init_state() if state is None else state
        if state.network is not None and state.network != self.predictor.network_id:
            raise InputError("tcstereo: state is from another network; start a new stream with init_state()")

        def to_tensor(img: np.ndarray) -> torch.Tensor:
            # converted to float32 in numpy, the one copy the tensor needs: a new, writable array, so
            # that torch does not warn of a read-only frame (one the caller locked, a memory map)
            return torch.from_numpy(np.ascontiguousarray(img, dtype=np.float32)).permute(2, 0, 1)[None]

        size = left.shape[:2]
        net_size = self.network_size(size)
        stream = state.image_size  # (H, W) the network saw on this stream's frames
        if stream is not None and stream != net_size:
            raise InputError(f"tcstereo: frames of {size[1]}x{size[0]} (the network sees {net_size[1]}x{net_size[0]}) "
                             f"after frames the network saw at {stream[1]}x{stream[0]}; start a new stream "
                             "with init_state()")
        if net_size != size:
            left, right = resize_image(left, net_size), resize_image(right, net_size)
            if calib is not None:
                calib = calib.scaled(net_size[1] / size[1], net_size[0] / size[0])
        K = baseline = pose = None
        if calib is not None:
            K = torch.from_numpy(calib.K).float()[None]
            baseline = torch.tensor([calib.baseline_m], dtype=torch.float32)
        if T is not None:
            pose = torch.from_numpy(T)[None]
        prediction, state = self.predictor.step(to_tensor(left), to_tensor(right), state, K, baseline, pose)
        disparity = resize_disparity(prediction.disparity[0, 0].float().cpu().numpy().astype(np.float32), size)
        info = {
            "temporal": bool(prediction.temporal),
            "fallback": bool(prediction.fell_back),
            "coverage": None if prediction.coverage is None else round(float(prediction.coverage), 4),
        }
        return MethodOutput(disparity=disparity, info=info), state

    def describe(self) -> dict[str, Any]:
        n_params = sum(p.numel() for p in self.predictor.model.parameters())
        return {
            "name": self.name,
            "weights": self.weights_info,
            "parameters": int(n_params),
            "net_scale": self.net_scale,
            "net_width": self.net_width,
            **self.predictor.describe(),
        }


def create(
    weights: str | Path | None = None,
    preset: str | None = None,
    iters: int | None = None,
    single_frame: bool | None = None,
    precision: str | None = None,
    device: str | None = None,
    compile: bool | None = None,
    net_scale: float | str | None = None,
) -> TCStereoMethod:
    """Build the TC-Stereo method from the options ``tcstereo run`` has (the registry's; each is the
    flag of the same name, ``net_scale`` is ``--net-scale``).

    Args:
        weights: checkpoint path (official ``.pth`` or ours); default the shipped weights.
        preset: model preset for official checkpoints (default ``official``).
        iters: refinement iterations (default 5).
        single_frame: ignore the previous frame.
        precision: ``auto`` (default), ``fp32``, ``bf16`` or ``fp16``.
        device: ``auto`` (default), ``cpu``, ``cuda`` or ``cuda:N``
            (:func:`~tcstereo_cli.model.predictor.resolve_device`).
        compile: run the network through ``torch.compile`` (slow first frame, faster after).
        net_scale: ``"auto"`` (default) or the factor frames are resized by for the network.

    The warp coverage below which a frame falls back to frame-0 initialisation is the
    predictor's default (``Predictor(min_coverage=0.2)``); to set it, build the method from a
    predictor: ``TCStereoMethod(Predictor(model, min_coverage=...), info)``.

    Raises:
        CheckpointError: no weights given and none shipped, or a checkpoint that does not fit.
        InputError: unknown preset, precision or device; an option of the wrong type.
    """
    from tcstereo_cli.model.predictor import Predictor

    for name, value, kind in (("iters", iters, "count"), ("single_frame", single_frame, "flag"),
                              ("compile", compile, "flag")):
        check_option("tcstereo", name, value, kind)
    if weights is None:
        if not has_default_weights():
            raise CheckpointError(
                "tcstereo: no weights installed; pass --weights PATH (official .pth or tcstereo checkpoint) or use --method sgbm"
            )
        weights = DEFAULT_WEIGHTS
    model, info = _load_model(Path(weights), preset)
    try:
        predictor = Predictor(
            model,
            iters=5 if iters is None else int(iters),
            precision=precision or "auto",
            device=device or "auto",
            single_frame=bool(single_frame),
            compile=bool(compile),
        )
    except ValueError as err:
        raise InputError(f"tcstereo: {err}") from None
    return TCStereoMethod(predictor, info, "auto" if net_scale is None else net_scale)
