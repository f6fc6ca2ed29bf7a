"""``tcstereo info``: versions, compute device, stereo methods and weights available.

``--weights PATH`` describes a weights file in our checkpoint format (what ``tcstereo train``
exports, ``RUN/model_fp16.pt``) in place of the shipped ones, with the same fields and the
same check of the tensor hash.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import click

from tcstereo_cli.cli.errors import handle_errors
from tcstereo_cli.cli.options import NonEmptyPath
from tcstereo_cli.errors import CheckpointError
from tcstereo_cli.wording import plural


def _device_info() -> dict[str, Any]:
    """Torch version and devices; ``{"torch": None}`` when torch is not installed."""
    try:
        import torch
    except ImportError:
        return {"torch": None, "cuda": False}
    info: dict[str, Any] = {"torch": torch.__version__, "cuda": bool(torch.cuda.is_available())}
    if info["cuda"]:
        info["cuda_version"] = torch.version.cuda
        info["gpus"] = [torch.cuda.get_device_name(i) for i in range(torch.cuda.device_count())]
        info["bf16"] = bool(torch.cuda.is_bf16_supported())
    info["device"] = "cuda" if info["cuda"] else "cpu"
    info["cpu_threads"] = torch.get_num_threads()
    from tcstereo_cli.model.predictor import cpu_has_fast_bf16, resolve_precision

    info["cpu_fast_bf16"] = cpu_has_fast_bf16()
    info["auto_precision"] = resolve_precision("auto", torch.device(info["device"]))
    return info


def _weights_info() -> dict[str, Any] | None:
    """The shipped default weights, or ``None`` when none are shipped or the network is absent."""
    try:
        from tcstereo_cli.methods import tcstereo
    except ImportError:
        return None
    try:
        return tcstereo.describe_default_weights()
    except (NotImplementedError, OSError, ImportError):
        return None


#: what ``--weights`` takes, for the refusals of anything else
_PASS_WEIGHTS = "pass the model_fp16.pt (or model.pt) of a tcstereo train run, or no --weights for the shipped ones"


def _check_weights_file(path: Path) -> None:
    """Raise a one-line :class:`CheckpointError` saying what ``path`` is and what to pass when
    it is no weights file in our checkpoint format: missing, a folder, a training state, not a
    checkpoint."""
    from tcstereo_cli.methods import tcstereo
    from tcstereo_cli.model.weights import FORMAT_NAME, TRAIN_STATE_FORMAT, check_checkpoint_file, load_checkpoint

    if not path.exists():
        raise CheckpointError(f"{path}: no such file; {_PASS_WEIGHTS}")
    if path.is_dir():
        inside = path / "model_fp16.pt"
        what = f"pass {inside}" if inside.is_file() else _PASS_WEIGHTS
        raise CheckpointError(f"{path}: a folder, not a weights file; {what}")
    check_checkpoint_file(path)  # a FIFO, a device: refused before torch would wait on it
    obj = tcstereo._peek(path)
    kind = obj.get("format") if isinstance(obj, dict) else None
    if kind == FORMAT_NAME:
        return
    if kind == TRAIN_STATE_FORMAT:
        load_checkpoint(path)  # refuses it in one line: a training state, and the weights beside it to pass
    beside = path.with_suffix(".pt")
    what = f"pass {beside}" if beside != path and beside.is_file() else _PASS_WEIGHTS
    if obj is None:
        raise CheckpointError(f"{path}: not a checkpoint (torch cannot read it); {what}")
    raise CheckpointError(f"{path}: a PyTorch file, not a tcstereo checkpoint (it records no preset, recipe or "
                          f"hash; tcstereo run --weights still takes the authors' weights); {what}")


def gather_info(weights: Path | None = None) -> dict[str, Any]:
    """Everything ``tcstereo info`` reports, as JSON-serialisable values: with ``weights``
    (``--weights``) that file's description under ``"weights"``, else the shipped weights'
    under ``"default_weights"``.

    Raises:
        CheckpointError: ``weights`` is no weights file in our checkpoint format.
    """
    if weights is not None:
        _check_weights_file(weights)
    from tcstereo_cli.methods.registry import available_methods, default_method, method_available
    from tcstereo_cli.pipeline import software_versions

    versions = software_versions()
    device = _device_info()
    versions["torch"] = device.pop("torch")
    methods = {
        name: {"help": help_text, "available": method_available(name)} for name, help_text in available_methods().items()
    }
    if weights is not None:
        from tcstereo_cli.methods.tcstereo import describe_weights

        described = {"weights": describe_weights(weights)}
    else:
        described = {"default_weights": _weights_info()}
    return {
        "versions": versions,
        "device": device,
        "methods": methods,
        "default_method": default_method(),
        **described,
    }


#: how the text output names a field of the weights description (others by their key)
_WEIGHTS_LABELS = {"sha256": "tensor sha256", "file_sha256": "file sha256", "dtype": "storage dtype"}


def _weights_field(key: str, value: Any, averaged: bool = False) -> Any:
    """One field of the weights description as text; lineage entries by hash prefix and steps
    (and the file a fine-tuning started from, where recorded).
    ``averaged``: the weights are a mean of others (so zero steps of their own)."""
    if key == "init" and isinstance(value, dict):
        steps = value.get("steps")
        counted = plural(steps, "step") if isinstance(steps, int) else "steps not recorded"
        origin = f" from {value['path']}" if value.get("path") else ""
        return f"{str(value.get('sha256'))[:8]} ({counted}){origin}"
    if key == "averaged" and isinstance(value, list):
        return " + ".join(f"{e.get('weight')} x {str(e.get('sha256'))[:8]} ({e.get('total_steps')} steps)" for e in value)
    if key == "steps" and value == 0 and averaged:
        return "0 (no training of its own: an average of trained weights)"
    return value


def _weights_details(w: dict[str, Any]) -> str:
    """The weights description as ``label=value`` items: fields it does not record are left out,
    and the tensor hash says whether the tensors hash to it (``sha256_ok``)."""
    checked = {True: " (verified)", False: " (MISMATCH: the tensors do not hash to it)", None: " (not checked)"}
    items = []
    for key, value in w.items():
        if value is None or key == "sha256_ok":
            continue
        text = _weights_field(key, value, bool(w.get("averaged")))
        items.append(f"{_WEIGHTS_LABELS.get(key, key)}={text}{checked[w.get('sha256_ok')] if key == 'sha256' else ''}")
    return ", ".join(items)


def _refuse_mismatched_weights(w: dict[str, Any] | None, shipped: bool = True) -> None:
    """Raise a :class:`CheckpointError` when the tensors of the weights ``w`` describes (the
    shipped ones, or a ``--weights`` file) do not hash to what they record, as ``tcstereo run``
    refuses them."""
    if w is not None and w.get("sha256_ok") is False:
        remedy = " (pass --weights, or reinstall)" if shipped else ""
        raise CheckpointError(f"{w['path']}: weights hash mismatch (file corrupted or edited); "
                              f"tcstereo run refuses them{remedy}")


@click.command("info")
@click.option("--weights", "weights_path", type=NonEmptyPath(path_type=Path), default=None,
              help="Describe this weights file (our checkpoint format, e.g. RUN/model_fp16.pt) "
                   "in place of the shipped ones.")
@click.option("--json", "as_json", is_flag=True, help="Print the information as JSON.")
@handle_errors
def command(weights_path: Path | None, as_json: bool) -> None:
    """Show versions, the compute device, stereo methods and the default weights, or with
    --weights the weights file given (preset, steps, recipe, tensor hash, storage dtype, the
    weights it was fine-tuned from). The tensor hash is checked: weights that fail the check
    are an error after the report."""
    info = gather_info(weights_path)
    key, label = ("weights", "weights") if weights_path is not None else ("default_weights", "default weights")
    w = info[key]
    if as_json:
        click.echo(json.dumps(info, indent=2))
        _refuse_mismatched_weights(w, shipped=weights_path is None)
        return
    v, d = info["versions"], info["device"]
    click.echo(f"tcstereo {v['tcstereo']} (python {v['python']})")
    click.echo(f"numpy {v['numpy']}, opencv {v['opencv']}, torch {v['torch'] or 'not installed'}")
    bags = f"readable (rosbags {v['rosbags']})" if v.get("rosbags") else "not readable: pip install 'tcstereo[ros]'"
    click.echo(f"ROS bags: {bags}")
    if d.get("cuda"):
        bf16 = "yes" if d.get("bf16") else "no"
        click.echo(f"device: cuda {d.get('cuda_version')} ({', '.join(d['gpus'])}; bf16: {bf16})")
    else:
        threads = f", {d['cpu_threads']} threads" if "cpu_threads" in d else ""
        click.echo(f"device: cpu{threads} (no CUDA device)")
    if "auto_precision" in d:
        why = ""
        if d["device"] == "cpu":
            why = (" (this CPU has bf16 matrix units: AMX or AVX-512-BF16)" if d["cpu_fast_bf16"] else
                   " (this CPU has no bf16 matrix units, AMX or AVX-512-BF16, so bf16 would be slower)")
        click.echo(f"--precision auto: {d['auto_precision']}{why}")
    click.echo("methods:")
    for name, m in info["methods"].items():
        mark = "" if m["available"] else " [not available]"
        default = " (default)" if name == info["default_method"] else ""
        click.echo(f"  {name}{default}: {m['help']}{mark}")
    if w:
        click.echo(f"{label}: {_weights_details(w)}")
    else:
        click.echo("default weights: none shipped (the tcstereo method needs --weights)")
    _refuse_mismatched_weights(w, shipped=weights_path is None)
