"""Weight averaging: one model whose parameters are the weighted mean of several checkpoints.

Checkpoints fine-tuned from a common ancestor lie close together in weight space, and
the mean of two of them is often better than either (a "model soup", as in stochastic
weight averaging). Only our own checkpoint format is accepted, every input must have
the same preset and model config, and every floating tensor is averaged in float64
before it is cast back to its own dtype; integer tensors (counters) must agree.

The result is written like a training run's release files
(:func:`tcstereo_cli.model.weights.export_weights`); its ``extra`` records the sources::

    {"recipe": {"command": ...}, "steps": 0, "total_steps": max of the sources',
     "averaged": [{"path", "sha256", "total_steps", "weight"}, ...], "init": None,
     "trained_with": "average"}

``total_steps`` is the largest of the sources' counts: the sources are meant to share
their history (later stages of one run), so their steps are not added.

The release files in ``OUT_DIR`` are never replaced without being asked for: a folder that
holds any of them (a training run's, an earlier average's) needs ``--overwrite``, and one whose
files would replace an input checkpoint (``OUT_DIR`` = the folder of ``A.pt``, named
``model.pt``, or a link to it) is refused even with it. Both are said before any checkpoint is read.

Average two checkpoints::

    python -m tcstereo_cli.train.average OUT_DIR A.pt B.pt [--weights 0.5,0.5] [--overwrite]
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from tcstereo_cli.errors import CheckpointError, OutputError, TcstereoError

__all__ = ["average_state_dicts", "average_checkpoints", "check_average_output"]


def average_state_dicts(states: Sequence[dict[str, Tensor]], weights: Sequence[float]) -> dict[str, Tensor]:
    """``sum_i weights[i] * states[i]`` per floating tensor; other tensors must be equal.

    Args:
        states: state dicts with the same keys and shapes.
        weights: one non-negative weight per state, summing to 1 (within 1e-9).
    Raises:
        CheckpointError: different keys or shapes, unequal integer tensors, bad weights.
    """
    if len(states) < 2 or len(states) != len(weights):
        raise CheckpointError(f"need two or more state dicts and one weight each (got {len(states)}, {len(weights)})")
    if min(weights) < 0 or abs(sum(weights) - 1.0) > 1e-9:
        raise CheckpointError(f"averaging weights must be >= 0 and sum to 1, got {list(weights)}")
    keys = set(states[0])
    for i, s in enumerate(states[1:], 1):
        if set(s) != keys:
            raise CheckpointError(f"checkpoint {i} has other tensors: {sorted(set(s) ^ keys)[:5]}")
    out: dict[str, Tensor] = {}
    for k in states[0]:
        ref = states[0][k]
        if any(s[k].shape != ref.shape for s in states):
            raise CheckpointError(f"{k}: shapes differ ({[tuple(s[k].shape) for s in states]})")
        if ref.is_floating_point():
            acc = sum(w * s[k].detach().cpu().double() for w, s in zip(weights, states))
            out[k] = acc.to(ref.dtype)
        else:
            if any(not torch.equal(s[k].cpu(), ref.cpu()) for s in states):
                raise CheckpointError(f"{k}: non-floating tensor differs between checkpoints")
            out[k] = ref.detach().cpu().clone()
    return out


def _name_written(path: Path) -> Path:
    """``path`` with its folder's links and ``..`` resolved but not its own name: the name that a
    rename onto ``path`` replaces."""
    return path.parent.resolve() / path.name


def check_average_output(out_dir: str | Path, paths: Sequence[str | Path], overwrite: bool) -> None:
    """Make sure the release files of an average may be written into ``out_dir``, before any
    checkpoint is read: ``out_dir`` is no file and lies in none, none of its release files
    (:data:`~tcstereo_cli.model.weights.RELEASE_FILES`) would replace one of the checkpoints at
    ``paths`` (through a link or ``..`` too: the average would destroy what it is made of, so
    ``overwrite`` does not allow it), and it holds none of them unless ``overwrite``.

    Raises:
        OutputError: ``cannot write afile/model.pt: afile is a file, not a folder``
            (:func:`~tcstereo_cli.io.atomic.refuse_a_file_in_the_way`); ``runs/a/model.pt would
            replace the input checkpoint runs/a/model.pt; write the average to another folder``;
            ``runs/a holds model.pt, model_fp16.pt; pass --overwrite to replace them, or choose
            another folder``.
    """
    from tcstereo_cli.io.atomic import refuse_a_file_in_the_way
    from tcstereo_cli.model.weights import RELEASE_FILES

    out = Path(out_dir)
    targets = [out / name for name in RELEASE_FILES]
    refuse_a_file_in_the_way(targets[0])  # out itself, or a folder above it
    # an atomic write replaces the name itself (a link there, not the file it names): an input is
    # replaced when its name, or the file its links name, is the name written
    inputs = {where: p for p in paths for where in (Path(p).resolve(), _name_written(Path(p)))}
    for target in targets:
        if _name_written(target) in inputs:
            raise OutputError(f"{target} would replace the input checkpoint {inputs[_name_written(target)]}; "
                              "write the average to another folder")
    held = [target.name for target in targets if os.path.lexists(target)]
    if held and not overwrite:
        raise OutputError(f"{out} holds {', '.join(held)}; pass --overwrite to replace "
                          f"{'it' if len(held) == 1 else 'them'}, or choose another folder")


def average_checkpoints(
    paths: Sequence[str | Path], out_dir: str | Path, weights: Sequence[float] | None = None,
    command: str | None = None, overwrite: bool = False,
) -> dict[str, Any]:
    """Average our checkpoints at ``paths`` and write the release files to ``out_dir``.

    Args:
        weights: one per path (default: equal).
        command: the command line to record as the recipe.
        overwrite: replace the release files ``out_dir`` holds (never an input checkpoint:
            :func:`check_average_output`).
    Returns:
        ``{"files": {"model", "model_fp16"}, "sha256": fp16 state hash, "extra": ...}``.
    Raises:
        CheckpointError: unreadable checkpoint, different presets or model configs.
        OutputError: ``out_dir`` refused (:func:`check_average_output`, checked before anything
            is read) or not writable.
    """
    from tcstereo_cli.model.weights import export_weights, load_checkpoint, recorded_steps

    check_average_output(out_dir, paths, overwrite)
    if weights is None:
        weights = [1.0 / len(paths)] * len(paths)
    loaded = [load_checkpoint(p) for p in paths]
    model0, meta0 = loaded[0]
    for p, (_, meta) in zip(paths[1:], loaded[1:]):
        if meta["preset"] != meta0["preset"] or meta["config"] != meta0["config"]:
            raise CheckpointError(f"{p}: preset {meta['preset']!r} / config differ from {paths[0]}")
    state = average_state_dicts([m.state_dict() for m, _ in loaded], weights)
    model0.load_state_dict(state)

    def steps(meta: dict[str, Any]) -> int:
        return recorded_steps(meta["extra"]) or 0

    extra = {
        "recipe": {"command": command},
        "steps": 0,
        "total_steps": max(steps(meta) for _, meta in loaded),
        "averaged": [{"path": str(p), "sha256": meta["sha256"], "total_steps": steps(meta), "weight": float(w)}
                     for p, (_, meta), w in zip(paths, loaded, weights)],
        "init": None,
        "trained_with": "average",
    }
    files, digest = export_weights(out_dir, model0, meta0["preset"], extra)
    return {"files": files, "sha256": digest, "extra": extra}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Average tcstereo checkpoints into one (a model soup).")
    parser.add_argument("out", type=Path, metavar="OUT",
                        help="output folder (model.pt, model_fp16.pt, model_fp16.json; replaced only with --overwrite)")
    parser.add_argument("checkpoints", nargs="+", type=Path)
    parser.add_argument("--weights", default=None, help="comma-separated, one per checkpoint, summing to 1")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace the weights files OUT holds (never an input checkpoint)")
    args = parser.parse_args(argv)
    try:
        weights = [float(w) for w in args.weights.split(",")] if args.weights else None
    except ValueError:
        print(f"error: --weights: not a list of numbers: {args.weights!r}", file=sys.stderr)
        return 2
    argv_used = list(sys.argv[1:] if argv is None else argv)
    command = shlex.join(["python", "-m", "tcstereo_cli.train.average", *argv_used])
    try:
        result = average_checkpoints(args.checkpoints, args.out, weights, command, overwrite=args.overwrite)
    except TcstereoError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"{result['files']['model_fp16']}: sha256 {result['sha256']}, {result['extra']['total_steps']} steps")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
