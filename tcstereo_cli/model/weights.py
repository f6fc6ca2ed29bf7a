"""Weights: reference checkpoints, the test-vector initialisation, and our checkpoint format.

Reference checkpoints (``train_stereo.py`` output) are ``{'model': state_dict, ...}`` or a
bare state_dict, with or without a ``module.`` prefix. Their names are mapped onto ours by
:data:`KEY_MAP` (official prefix -> our prefix, longest prefix wins); loading is strict:
any missing, unexpected or mis-shaped key raises :class:`CheckpointError` listing them.

Our own checkpoints (:func:`save_checkpoint`) are a dict::

    {"format": "tcstereo-checkpoint", "version": 1, "preset": str, "config": dict,
     "state_dict": {our names: tensors (fp32 or fp16)}, "sha256": str, "extra": dict}

where ``sha256`` is computed over the sorted names, dtypes, shapes and raw bytes of the
stored tensors and is checked on load.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import pickle
import warnings
import zlib
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
from torch import Tensor

from tcstereo_cli.errors import CheckpointError, InputError
from tcstereo_cli.io.atomic import atomic_dump, atomic_files, make_output_folder
from tcstereo_cli.io.disparity import check_regular
from tcstereo_cli.model.config import ModelConfig

if TYPE_CHECKING:
    from tcstereo_cli.model.tcstereo import TCStereo

__all__ = [
    "KEY_MAP",
    "RELEASE_FILES",
    "check_checkpoint_file",
    "official_to_ours",
    "ours_to_official",
    "official_init_state_dict",
    "load_official_state_dict",
    "save_checkpoint",
    "export_weights",
    "recorded_steps",
    "load_checkpoint",
    "load_weights",
    "state_dict_sha256",
]

FORMAT_NAME = "tcstereo-checkpoint"
FORMAT_VERSION = 1
#: ``format`` of a training state (``RUN/checkpoints/last.pt``, :mod:`tcstereo_cli.train.loop`): not weights
TRAIN_STATE_FORMAT = "tcstereo-train-state"
#: the files :func:`export_weights` writes into its folder: fp32 weights, fp16 weights, the fp16 file's record
RELEASE_FILES = ("model.pt", "model_fp16.pt", "model_fp16.json")

#: Official name prefix -> our name prefix (applied on dot boundaries, longest first).
KEY_MAP: dict[str, str] = {
    "cnet.conv1.": "context_encoder.stem.",
    "cnet.outputs08.": "context_encoder.heads0.",
    "cnet.outputs16.": "context_encoder.heads1.",
    "cnet.outputs32.": "context_encoder.heads2.",
    "cnet.": "context_encoder.",
    "conv2.0.": "feature_head.block.",
    "conv2.1.": "feature_head.proj.",
    "update_block.encoder.": "update_block.motion_encoder.",
    "update_block.gru08.": "update_block.gru0.",
    "update_block.gru16.": "update_block.gru1.",
    "update_block.gru32.": "update_block.gru2.",
    "update_block.flow_head.": "update_block.delta_head.",
    "context_zqr_convs.": "context_gru_convs.",
    "context_zqr_convs_grad.": "context_grad_convs.",
    "previous_current_hideen_fuse.": "state_fusion.",
    "disp_completor.": "completion.",
    "disp_grad_refine.": "gradient_refiner.",
    "disp_refine.": "propagation.",
    "hiddenstate_update.": "state_updater.",
}


def _remap(name: str, table: dict[str, str]) -> str:
    best = ""
    for prefix in table:
        if name.startswith(prefix) and len(prefix) > len(best):
            best = prefix
    if not best:
        return name
    return table[best] + name[len(best) :]


def official_to_ours(name: str) -> str:
    """Map one official state_dict name to ours (names without a rule are unchanged)."""
    return _remap(name, KEY_MAP)


def ours_to_official(name: str) -> str:
    """Inverse of :func:`official_to_ours`."""
    return _remap(name, {v: k for k, v in KEY_MAP.items()})


def official_init_state_dict(model: "TCStereo") -> dict[str, Tensor]:
    """The deterministic weights of the compat test vector (SPEC section 7), in our names.

    For every official key in sorted order: ``g = Generator().manual_seed(crc32(key))``;
    ``randn(shape, g) / sqrt(prod(shape[1:]))`` for ``*weight`` tensors with ndim > 1,
    ``randn(shape, g) * 0.01`` otherwise (float32).
    """
    ours = model.state_dict()
    out: dict[str, Tensor] = {}
    for our_name in sorted(ours, key=ours_to_official):
        off = ours_to_official(our_name)
        shape = tuple(ours[our_name].shape)
        g = torch.Generator().manual_seed(zlib.crc32(off.encode()))
        t = torch.randn(shape, generator=g, dtype=torch.float32)
        if off.endswith("weight") and len(shape) > 1:
            t = t / math.sqrt(math.prod(shape[1:]))
        else:
            t = t * 0.01
        out[our_name] = t
    return out


def _check_and_load(model: torch.nn.Module, state: dict[str, Tensor], source: str) -> None:
    expected = model.state_dict()
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    misshaped = sorted(
        f"{k} {list(state[k].shape)}!={list(expected[k].shape)}"
        for k in set(expected) & set(state)
        if tuple(state[k].shape) != tuple(expected[k].shape)
    )
    if missing or unexpected or misshaped:

        def fmt(items: list[str]) -> str:
            return ", ".join(items[:8]) + (f", ... ({len(items)} in all)" if len(items) > 8 else "")

        parts = []
        if missing:
            parts.append(f"missing {len(missing)}: {fmt([ours_to_official(k) for k in missing])}")
        if unexpected:
            parts.append(f"unexpected {len(unexpected)}: {fmt(unexpected)}")
        if misshaped:
            parts.append(f"mis-shaped {len(misshaped)}: {fmt(misshaped)}")
        raise CheckpointError(f"{source}: checkpoint does not fit the model ({'; '.join(parts)})")
    model.load_state_dict({k: v.to(expected[k].dtype) for k, v in state.items()}, strict=True)


def check_checkpoint_file(path: str | Path) -> Path:
    """``path`` as a :class:`~pathlib.Path` when it is a regular file (links followed), for every
    reader of weights: a FIFO would hold ``torch.load`` until a writer came, a device never end.

    Raises:
        CheckpointError: ``w.pt: checkpoint file not found``, ``w.pt: is a FIFO, not a checkpoint
            file``, ``w.pt: cannot read checkpoint file: Permission denied`` (a folder on its path
            cannot be searched; a file that cannot be read is refused by ``torch.load``).
    """
    try:
        check_regular(path, "checkpoint file")
    except InputError as err:
        raise CheckpointError(str(err)) from None
    return Path(path)


def _read(path: str | Path) -> Any:
    """The object a checkpoint file holds, read with ``torch.load(weights_only=True)``: tensors and
    plain containers only, never a pickled object (unpickling one can run any code), and none of
    torch's warnings about the file.

    Raises:
        CheckpointError: no such file; not a PyTorch file; a pickle that holds more than tensors,
            which is not loaded, for safety (torch's own advice, ``weights_only=False``, is no
            advice for a file of unknown origin); another fault reading it; a training state.
    """
    p = check_checkpoint_file(path)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # e.g. "Detected pickle protocol 4 in the checkpoint"
            obj = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unpickling fault is a bad checkpoint
        with p.open("rb") as f:
            head = f.read(4)
        if head[:2] != b"PK" and head[:1] != b"\x80":  # neither torch's zip nor a legacy pickle
            raise CheckpointError(f"{p}: not a PyTorch checkpoint (.pt / .pth)") from exc
        if isinstance(exc, pickle.UnpicklingError):  # what torch's weights-only unpickler refuses, with its advice
            what = ("it holds other Python objects, which are not loaded, for safety (unpickling them can run code)"
                    if "Unsupported global" in str(exc) else "a pickle, but not one torch.save wrote")
            raise CheckpointError(f"{p}: not a weights file in tcstereo's format nor a state_dict of tensors: "
                                  f"{what}") from None
        raise CheckpointError(f"{p}: cannot read checkpoint ({type(exc).__name__}: {exc})".splitlines()[0]) from exc
    if isinstance(obj, dict) and obj.get("format") == TRAIN_STATE_FORMAT:
        run = p.parent.parent if p.parent.name == "checkpoints" else Path("RUN")
        raise CheckpointError(f"{p}: a training state (for tcstereo train --resume), not model weights; "
                              f"use {run / 'model_fp16.pt'} or {run / 'model.pt'}")
    return obj


def load_official_state_dict(
    model: torch.nn.Module, checkpoint: str | Path | dict[str, Any], source: str | None = None
) -> None:
    """Load a reference checkpoint (path or already-loaded object) into ``model``, strictly.

    Accepts ``{'model': sd}`` / ``{'state_dict': sd}`` / ``sd``, with or without ``module.``.
    ``source`` names the checkpoint in error messages (default: the path).
    Raises:
        CheckpointError: unreadable file, or missing / unexpected / mis-shaped keys.
    """
    if source is None:
        source = str(checkpoint) if isinstance(checkpoint, (str, Path)) else "checkpoint"
    obj = _read(checkpoint) if isinstance(checkpoint, (str, Path)) else checkpoint
    if isinstance(obj, dict) and isinstance(obj.get("model"), dict):
        obj = obj["model"]
    elif isinstance(obj, dict) and isinstance(obj.get("state_dict"), dict):
        obj = obj["state_dict"]
    if not isinstance(obj, dict) or not obj or not all(isinstance(v, Tensor) for v in obj.values()):
        raise CheckpointError(f"{source}: not a state_dict (expected a dict of tensors)")
    state = {}
    for k, v in obj.items():
        k = k[len("module.") :] if k.startswith("module.") else k
        state[official_to_ours(k)] = v
    _check_and_load(model, state, source)


def state_dict_sha256(state: dict[str, Tensor]) -> str:
    """sha256 over sorted names, dtypes, shapes and the raw bytes of each tensor.

    The bytes are those of a row-major copy, so the hash does not depend on the
    memory format (a ``channels_last`` model hashes like its contiguous twin).
    """
    h = hashlib.sha256()
    for k in sorted(state):
        # a clone with standard strides: .contiguous() keeps e.g. channels_last [O, I, 1, 1]
        # weights as they are (already "contiguous"), whose last stride is not 1
        t = state[k].detach().cpu().clone(memory_format=torch.contiguous_format)
        h.update(f"{k}|{t.dtype}|{list(t.shape)}|".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return h.hexdigest()


def _checkpoint(model: "TCStereo", preset: str, extra: dict[str, Any] | None, half: bool) -> tuple[dict[str, Any], str]:
    """The object :func:`save_checkpoint` stores for ``model`` (see the module docstring), and its sha256."""
    state = {k: (v.detach().cpu().half() if half and v.is_floating_point() else v.detach().cpu().clone())
             for k, v in model.state_dict().items()}
    digest = state_dict_sha256(state)
    obj = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "preset": preset,
        "config": model.config.to_dict(),
        "state_dict": state,
        "sha256": digest,
        "extra": dict(extra or {}),
    }
    return obj, digest


def save_checkpoint(
    path: str | Path, model: "TCStereo", preset: str, extra: dict[str, Any] | None = None, half: bool = False
) -> str:
    """Write our checkpoint format (see module docstring); returns the sha256.

    Args:
        half: store floating tensors as float16 (loaded back as float32).
    """
    obj, digest = _checkpoint(model, preset, extra, half)
    atomic_dump(path, lambda f: torch.save(obj, f))  # creates the folder; no half-written file
    return digest


def export_weights(
    out_dir: str | Path, model: "TCStereo", preset: str, extra: dict[str, Any]
) -> tuple[dict[str, Path], str]:
    """Write the release files of ``model`` (:data:`RELEASE_FILES`) into ``out_dir`` (created if missing).

    ``model.pt`` (fp32), ``model_fp16.pt`` (the copy to ship) and ``model_fp16.json``
    (``{"file", "preset", "steps", "sha256", "bytes", **extra}``), written as one
    (:func:`~tcstereo_cli.io.atomic.atomic_files`): a fault or Ctrl-C while writing leaves the three
    as they were, so that a folder never holds the fp32 weights of one model beside the fp16 of
    another. Whether files there may be replaced is the caller's to decide (``tcstereo train`` writes
    into its own run folder; :mod:`tcstereo_cli.train.average` asks for ``--overwrite``).
    The model is copied into the default memory format first (a ``channels_last``
    1x1 kernel has no unit stride).

    Returns:
        ``({"model": path, "model_fp16": path}, sha256 of the fp16 tensors)``.
    Raises:
        OutputError: ``out_dir`` is, or lies in, a file
            (:func:`~tcstereo_cli.io.atomic.make_output_folder`), or a file cannot be written.
    """
    from tcstereo_cli.model.tcstereo import TCStereo

    out = Path(out_dir)
    make_output_folder(out)
    export = TCStereo(model.config)
    export.load_state_dict({k: v.detach().cpu().clone(memory_format=torch.contiguous_format)
                            for k, v in model.state_dict().items()})
    full, half, record = (out / name for name in RELEASE_FILES)
    full_bytes, half_bytes = io.BytesIO(), io.BytesIO()
    torch.save(_checkpoint(export, preset, extra, half=False)[0], full_bytes)
    half_obj, digest = _checkpoint(export, preset, extra, half=True)
    torch.save(half_obj, half_bytes)
    meta = {"file": half.name, "preset": preset, "steps": extra.get("steps"), "sha256": digest,
            "bytes": half_bytes.getbuffer().nbytes, **extra}
    atomic_files({full: full_bytes.getvalue(), half: half_bytes.getvalue(),
                  record: (json.dumps(meta, indent=2) + "\n").encode()})
    return {"model": full, "model_fp16": half}, digest


def recorded_steps(extra: dict[str, Any] | None) -> int | None:
    """Training steps behind a checkpoint, fine-tuning included, from its ``extra``.

    ``extra['total_steps']``, else ``extra['steps']``, else None.
    """
    extra = extra or {}
    steps = extra.get("total_steps", extra.get("steps"))
    return None if steps is None else int(steps)


def load_checkpoint(path: str | Path) -> tuple["TCStereo", dict[str, Any]]:
    """Read one of our checkpoints -> ``(model in eval mode, meta)``.

    ``meta`` has ``preset``, ``config`` (:class:`ModelConfig`), ``sha256`` and ``extra``.
    Raises:
        CheckpointError: not our format, hash mismatch, or keys that do not fit.
    """
    from tcstereo_cli.model.tcstereo import TCStereo

    obj = _read(path)
    if not isinstance(obj, dict) or obj.get("format") != FORMAT_NAME:
        raise CheckpointError(f"{path}: not a tcstereo checkpoint (no 'format': '{FORMAT_NAME}')")
    if obj.get("version") != FORMAT_VERSION:
        raise CheckpointError(f"{path}: unsupported checkpoint version {obj.get('version')!r}")
    state = obj["state_dict"]
    digest = state_dict_sha256(state)
    if digest != obj.get("sha256"):
        raise CheckpointError(f"{path}: weights hash mismatch (file corrupted or edited)")
    try:
        config = ModelConfig.from_dict(obj["config"])
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{path}: bad model config ({exc})") from exc
    model = TCStereo(config)
    _check_and_load(model, state, str(path))
    model.eval()
    meta = {"preset": obj.get("preset"), "config": config, "sha256": digest, "extra": obj.get("extra", {})}
    return model, meta


def load_weights(model: "TCStereo", path: str | Path) -> dict[str, Any]:
    """Load either format into an existing ``model``; returns ``{'format', 'sha256', ...}``.

    For our format also ``preset`` and ``steps``: the training steps behind the weights,
    fine-tuning included (``extra['total_steps']``, else ``extra['steps']``, else None).
    Our format must have the same config as ``model`` (else CheckpointError).
    """
    obj = _read(path)
    if isinstance(obj, dict) and obj.get("format") == FORMAT_NAME:
        loaded, meta = load_checkpoint(path)
        if loaded.config != model.config:
            raise CheckpointError(f"{path}: checkpoint preset {meta['preset']!r} has a different model config")
        model.load_state_dict(loaded.state_dict())
        return {"format": FORMAT_NAME, "preset": meta["preset"], "sha256": meta["sha256"],
                "steps": recorded_steps(meta["extra"])}
    load_official_state_dict(model, obj, source=str(path))
    return {"format": "official", "sha256": state_dict_sha256(model.state_dict())}
