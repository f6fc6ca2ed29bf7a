"""Multi-process training with ``torch.distributed`` (DistributedDataParallel).

Launch with torchrun, one process per GPU (or several CPU processes with gloo)::

    torchrun --nproc_per_node 2 -m tcstereo_cli train --preset fast --data synth --steps 1000 --out runs/a

torchrun sets ``RANK``, ``WORLD_SIZE``, ``LOCAL_RANK``, ``MASTER_ADDR`` and
``MASTER_PORT``; without them training runs as a single process. The backend is NCCL
when the process owns a CUDA device, gloo otherwise. ``--batch`` is per process, so
the effective batch is ``batch x world_size``; DDP averages the gradients.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import torch
import torch.distributed as dist

from tcstereo_cli.errors import InputError, TcstereoError

__all__ = [
    "DistInfo", "ReportedByRankZero", "any_true", "any_true_each", "barrier", "first_message", "init_distributed",
    "mean_over_ranks", "process_device", "raise_agreed", "reported_once", "shutdown_distributed",
]


@dataclass(frozen=True)
class DistInfo:
    """Where this process stands: ``rank`` of ``world_size``, ``local_rank`` on its node."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def enabled(self) -> bool:
        """True when more than one process trains together."""
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        """Rank 0 writes logs, checkpoints and plots and runs validation."""
        return self.rank == 0


def init_distributed(device: torch.device) -> DistInfo:
    """Join the process group described by torchrun's environment variables.

    Args:
        device: the device this process trains on (selects NCCL for CUDA, gloo otherwise).
    Returns:
        :class:`DistInfo`; ``DistInfo()`` (single process) when ``WORLD_SIZE`` is unset or 1.
    """
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistInfo()
    rank = int(os.environ["RANK"])
    local = int(os.environ.get("LOCAL_RANK", rank))
    if not dist.is_initialized():
        backend = "nccl" if device.type == "cuda" else "gloo"
        dist.init_process_group(backend=backend, rank=rank, world_size=world)
    return DistInfo(rank=rank, world_size=world, local_rank=local)


def process_device(device: torch.device, info: DistInfo) -> torch.device:
    """The device of this rank: ``cuda:local_rank`` for CUDA runs, ``device`` otherwise."""
    if device.type == "cuda" and info.enabled:
        return torch.device("cuda", info.local_rank)
    return device


def any_true(flag: bool, info: DistInfo, device: torch.device) -> bool:
    """``flag`` OR-ed over all ranks (every rank gets the same answer)."""
    return any_true_each([flag], info, device)[0]


def any_true_each(flags: Sequence[bool], info: DistInfo, device: torch.device) -> list[bool]:
    """Each of ``flags`` OR-ed over all ranks, in one all-reduce (every rank gets the same
    answer; every rank must pass as many flags, in the same order)."""
    if not info.enabled:
        return [bool(f) for f in flags]
    t = torch.tensor([1.0 if f else 0.0 for f in flags], device=device)
    dist.all_reduce(t, op=dist.ReduceOp.MAX)
    return [v > 0 for v in t.tolist()]


def mean_over_ranks(values: dict[str, float], info: DistInfo, device: torch.device) -> dict[str, float]:
    """``values`` averaged over all ranks, for logging (every rank gets the same answer).

    Every rank must pass the same keys; they are reduced in sorted order, in float64, so
    the mean of two ranks is ``(a + b) / 2`` as Python computes it. Gradients need no
    such step: DDP averages them itself.
    """
    if not info.enabled:
        return dict(values)
    keys = sorted(values)
    t = torch.tensor([float(values[k]) for k in keys], dtype=torch.float64, device=device)
    dist.all_reduce(t, op=dist.ReduceOp.SUM)
    return {k: float(v) / info.world_size for k, v in zip(keys, t.tolist())}


def first_message(
    message: str | None, info: DistInfo, device: torch.device, *, some: bool | None = None
) -> str | None:
    """The ``message`` of the lowest rank that has one, or None when no rank has (every rank
    gets the same answer; the messages travel only when one exists).

    ``some``: whether any rank has a message, when the caller has already OR-ed that over the
    ranks (e.g. with :func:`any_true_each`, together with other flags); None: find out here,
    with an all-reduce of its own.
    """
    if not info.enabled:
        return message
    if some is None:
        some = any_true(message is not None, info, device)
    if not some:
        return None
    messages: list[str | None] = [None] * info.world_size
    dist.all_gather_object(messages, message)
    return next(m for m in messages if m is not None)


class ReportedByRankZero(TcstereoError):
    """The error every rank stops with when one met it, as raised on the ranks other than 0:
    rank 0 reports it, so their command line exits 1 without repeating the line."""


def raise_agreed(error: TcstereoError | None, info: DistInfo, device: torch.device) -> None:
    """Stop every rank when any rank met an error (one all-reduce when none did).

    Rank 0 raises its own ``error``, or the lowest rank's message as :class:`InputError`; the
    other ranks raise :class:`ReportedByRankZero` with the same message. One process raises
    ``error`` itself.
    """
    if not info.enabled:
        if error is not None:
            raise error
        return
    message = first_message(None if error is None else str(error), info, device)
    if message is None:
        return
    if not info.is_main:
        raise ReportedByRankZero(message)
    raise error if error is not None else InputError(message)


@contextlib.contextmanager
def reported_once(info: DistInfo, device: torch.device) -> Iterator[None]:
    """Run a block every rank runs before any other collective, and stop every rank together
    if one of them raises a :class:`TcstereoError` in it (:func:`raise_agreed`): a rank that
    failed alone would leave the others waiting in the next collective."""
    error: TcstereoError | None = None
    try:
        yield
    except TcstereoError as err:
        error = err
    raise_agreed(error, info, device)


def barrier(info: DistInfo) -> None:
    """Wait for every rank (no-op for one process)."""
    if info.enabled:
        dist.barrier()


def shutdown_distributed() -> None:
    """Leave the process group this process joined (no-op when it joined none); ``tcstereo
    train`` calls it once training ends, as torch asks every process to."""
    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()
