"""Measurement utilities: matrix-multiply rate, floating-point work, peak memory, efficiency.

Units, everywhere in this module:

* floating-point work in **FLOP**, counting one multiply-add as 2 FLOP (the
  convention of :class:`torch.utils.flop_counter.FlopCounterMode`, so a
  ``[m, k] @ [k, n]`` product is ``2 m k n``); rates in FLOP/s;
* time in seconds; memory in bytes.

The *compute efficiency* of a method is its counted work per frame divided by
its time per frame, as a fraction of the sustained GEMM rate measured on the
same device in the same run (:func:`matmul_rate`): a physical-limit yardstick,
``1.0`` meaning "as fast as large dense matrix products run here". The rate is
the fastest of the arithmetic the method's operators may run in
(:func:`yardstick_rate`): its own precision, fp32 (autocast keeps some operators
in fp32, and a device without units for a half precision computes it in fp32)
and, on CUDA, TF32 (cuDNN's default for fp32 convolutions).
:class:`FlopCounterMode` counts the matrix-like operators (matmul, convolution,
attention) as their direct algorithm does (2 FLOP per multiply-add);
element-wise work, sampling and scatters are not counted. A convolution
algorithm that does fewer multiplications (Winograd, FFT) can therefore reach a
counted rate above the GEMM rate: a fraction above 1 is that counting
convention (or a busier machine while the yardstick ran), not a faster device.

Peak memory of a method is measured in a process of its own so that peaks of
different methods do not mix: :func:`run_measured` starts a child, samples the
kernel's high-water mark ``VmHWM`` of that child from ``/proc/<pid>/status``
while it runs and reaps it with ``os.wait4`` (whose ``ru_maxrss`` is kept as a
second figure); inside a process :func:`peak_rss_bytes` reads ``VmHWM`` from
``/proc/self/status``.
"""

from __future__ import annotations

import math
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

if TYPE_CHECKING:
    import torch

__all__ = [
    "ChildRun",
    "FlopCount",
    "MatmulRate",
    "compute_efficiency",
    "count_flops",
    "cuda_peak_bytes",
    "machine_info",
    "matmul_rate",
    "peak_rss_bytes",
    "run_measured",
    "yardstick_rate",
]

R = TypeVar("R")


# ----------------------------------------------------------------------------- GEMM rate

@dataclass(frozen=True)
class MatmulRate:
    """Sustained rate of square GEMMs on one device.

    Attributes:
        device: ``"cpu"``, ``"cuda:0"``, ...
        dtype: ``"fp32"``, ``"tf32"`` (fp32 operands on CUDA tensor cores), ``"bf16"`` or ``"fp16"``.
        n: matrix side (the products are ``[n, n] @ [n, n]``, ``2 n^3`` FLOP each).
        flop_per_s: median rate over the timed repeats, FLOP/s.
        samples: the rate of each repeat, FLOP/s.
        products_per_sample: GEMMs timed together in one repeat.
    """

    device: str
    dtype: str
    n: int
    flop_per_s: float
    samples: tuple[float, ...]
    products_per_sample: int

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["samples"] = list(self.samples)
        return d


_DTYPES = {"fp32": "float32", "tf32": "float32", "bf16": "bfloat16", "fp16": "float16"}
#: the float32 matmul precision torch.mm runs a dtype's products at (``"highest"``: IEEE fp32)
_FP32_MATMUL = {"tf32": "high"}


def _sync(device: "torch.device") -> None:
    import torch

    if device.type == "cuda":
        torch.cuda.synchronize(device)


#: the side of an automatically sized product doubles while one product takes under this
#: fraction of a sample: on a 2-core CPU a product of a tenth of a sample (n = 512) ran at half
#: the rate of larger ones, which halved the yardstick and doubled every efficiency
SIDE_PRODUCT_FRACTION = 0.5


def matmul_rate(
    device: "str | torch.device" = "cpu",
    dtype: str = "fp32",
    n: int | None = None,
    repeats: int = 5,
    sample_s: float = 0.2,
    seed: int = 0,
    max_n: int | None = None,
) -> MatmulRate:
    """Measure the sustained rate of large square matrix products.

    One warm-up product sets how many products one timed sample holds (so a
    sample lasts about ``sample_s``); the result is the median over ``repeats``
    samples. The products write into a preallocated output (no allocation in
    the timed loop) and the device is synchronised around each sample.

    Args:
        device: where to measure (``"cpu"``, ``"cuda"``, a ``torch.device``).
        dtype: ``"fp32"``, ``"tf32"`` (fp32 operands on CUDA tensor cores), ``"bf16"`` or ``"fp16"``.
        n: matrix side; ``None`` (default) picks it: starting at 256 the side doubles
            while one product takes under :data:`SIDE_PRODUCT_FRACTION` of ``sample_s``,
            up to ``max_n``. So a device without fast kernels for ``dtype`` is measured in
            about a second, not minutes (bf16 on a CPU without AVX-512-BF16 or AMX:
            1-2 GFLOP/s, where one 2048-side product takes 10-30 s).
        repeats: timed samples (>= 1).
        sample_s: target duration of one sample, seconds (> 0).
        seed: seed of the random operands.
        max_n: largest side ``n=None`` may pick; default 2048 on CPU, 8192 on CUDA.
    Returns:
        :class:`MatmulRate`.
    Raises:
        ValueError: unknown ``dtype``, ``tf32`` off CUDA, ``n < 1``, ``max_n < 1``,
            ``repeats < 1`` or ``sample_s <= 0``.
    """
    import torch

    if dtype not in _DTYPES:
        raise ValueError(f"matmul_rate: dtype must be one of {', '.join(_DTYPES)}, got {dtype!r}")
    if repeats < 1 or not sample_s > 0:
        raise ValueError(f"matmul_rate: need repeats >= 1 and sample_s > 0, got {repeats} and {sample_s}")
    dev = torch.device(device)
    if dtype == "tf32" and dev.type != "cuda":
        raise ValueError(f"matmul_rate: tf32 is a CUDA tensor-core mode, not available on {dev}")
    if max_n is None:
        max_n = 8192 if dev.type == "cuda" else 2048
    if (n is not None and n < 1) or max_n < 1:
        raise ValueError(f"matmul_rate: n and max_n must be >= 1, got {n} and {max_n}")
    tdtype = getattr(torch, _DTYPES[dtype])
    side = n if n is not None else min(256, max_n)
    before = torch.get_float32_matmul_precision()
    torch.set_float32_matmul_precision(_FP32_MATMUL.get(dtype, "highest"))
    try:
        with torch.inference_mode():
            while True:
                gen = torch.Generator(device="cpu").manual_seed(seed)
                a = torch.randn(side, side, generator=gen).to(device=dev, dtype=tdtype)
                b = torch.randn(side, side, generator=gen).to(device=dev, dtype=tdtype)
                out = torch.empty(side, side, device=dev, dtype=tdtype)
                torch.mm(a, b, out=out)  # warm-up: kernels selected, caches and clocks settled
                _sync(dev)
                t0 = time.perf_counter()
                torch.mm(a, b, out=out)
                _sync(dev)
                one = max(time.perf_counter() - t0, 1e-9)
                if n is not None or one >= SIDE_PRODUCT_FRACTION * sample_s or 2 * side > max_n:
                    break
                side *= 2
            flop = 2.0 * side**3
            inner = max(1, int(math.ceil(sample_s / one)))
            samples = []
            for _ in range(repeats):
                _sync(dev)
                t0 = time.perf_counter()
                for _ in range(inner):
                    torch.mm(a, b, out=out)
                _sync(dev)
                samples.append(flop * inner / max(time.perf_counter() - t0, 1e-12))
    finally:
        torch.set_float32_matmul_precision(before)
    return MatmulRate(str(dev), dtype, side, float(statistics.median(samples)), tuple(samples), inner)


def yardstick_rate(precision: str, rates: Mapping[str, float]) -> tuple[str, float] | None:
    """The GEMM rate a method that ran in ``precision`` is measured against: the fastest of the
    measured ``rates`` (dtype -> FLOP/s) among the arithmetic its counted operators may run in:
    ``precision`` itself, ``fp32`` (autocast keeps some operators in fp32, and a device without
    bf16 or fp16 units, such as an AVX2 CPU, computes those in fp32: its bf16 GEMM at 1-2
    GFLOP/s is no limit for them) and ``tf32`` where measured (cuDNN's fp32 convolutions).

    Returns:
        ``(dtype, FLOP/s)``, or ``None`` when none of them was measured.

    Example:
        >>> yardstick_rate("bf16", {"fp32": 21e9, "bf16": 1.2e9})
        ('fp32', 21000000000.0)
    """
    candidates = [d for d in dict.fromkeys((precision, "fp32", "tf32")) if d in rates]
    if not candidates:
        return None
    dtype = max(candidates, key=lambda d: float(rates[d]))  # the first, the method's own, on a tie
    return dtype, float(rates[dtype])


# ----------------------------------------------------------------------------- FLOP counting

@dataclass(frozen=True)
class FlopCount:
    """Counted floating-point work of one call.

    Attributes:
        total: FLOP (a multiply-add counts 2).
        by_operator: FLOP per ATen operator name (e.g. ``"aten.convolution"``), largest first.
    """

    total: int
    by_operator: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"total": self.total, "by_operator": dict(self.by_operator)}


def count_flops(fn: Callable[..., R], *args: Any, **kwargs: Any) -> tuple[R, FlopCount]:
    """Run ``fn(*args, **kwargs)`` under :class:`torch.utils.flop_counter.FlopCounterMode`.

    Every matrix-like torch operator dispatched during the call is counted
    (matmul/bmm/addmm/baddbmm, convolution and its transposes, scaled dot-product
    attention), whatever module issued it; other operators count 0.

    Returns:
        ``(fn's result, FlopCount)``.

    Example:
        >>> import torch
        >>> lin = torch.nn.Linear(3, 4, bias=False)
        >>> _, f = count_flops(lin, torch.zeros(5, 3))
        >>> f.total  # 2 * in * out * batch
        120
    """
    from torch.utils.flop_counter import FlopCounterMode

    counter = FlopCounterMode(display=False)
    with counter:
        result = fn(*args, **kwargs)
    per_op = counter.get_flop_counts().get("Global", {})
    by_op = {str(op): int(v) for op, v in sorted(per_op.items(), key=lambda kv: -int(kv[1]))}
    return result, FlopCount(int(counter.get_total_flops()), by_op)


def compute_efficiency(flop_per_frame: float | None, s_per_frame: float | None, rate_flop_per_s: float | None) -> float | None:
    """``(flop_per_frame / s_per_frame) / rate_flop_per_s``, or ``None`` when any input is
    missing or not positive (e.g. a method that does no counted torch work).

    Example:
        >>> compute_efficiency(1.21e12, 1.0, 1.8e12)  # 1.21 TFLOP in 1 s on a 1.8 TFLOP/s device
        0.6722222222222223
    """
    values = (flop_per_frame, s_per_frame, rate_flop_per_s)
    if any(v is None or not math.isfinite(float(v)) or float(v) <= 0 for v in values):
        return None
    return float(flop_per_frame) / float(s_per_frame) / float(rate_flop_per_s)  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- memory

def _maxrss_bytes(ru_maxrss: int) -> int:
    """``ru_maxrss`` in bytes (Linux reports KiB, macOS bytes)."""
    return int(ru_maxrss) if sys.platform == "darwin" else int(ru_maxrss) * 1024


def peak_rss_bytes() -> int:
    """Peak resident set size of this process so far, bytes.

    Reads ``VmHWM`` from ``/proc/self/status`` (Linux); elsewhere falls back to
    ``getrusage(RUSAGE_SELF).ru_maxrss``.
    """
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return _maxrss_bytes(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)


def cuda_peak_bytes(device: "str | torch.device | None" = None) -> int | None:
    """``torch.cuda.max_memory_allocated`` of ``device`` in bytes, or ``None`` when the device is
    not CUDA (or torch was never imported / CUDA never initialised)."""
    torch = sys.modules.get("torch")
    if torch is None or not torch.cuda.is_available() or not torch.cuda.is_initialized():
        return None
    dev = torch.device(device) if device is not None else torch.device("cuda")
    if dev.type != "cuda":
        return None
    return int(torch.cuda.max_memory_allocated(dev))


def _vm_hwm_bytes(pid: int) -> int | None:
    """``VmHWM`` (peak resident set) of a live process from ``/proc/<pid>/status``, bytes; ``None``
    when unreadable (not Linux, process gone, or a zombie whose memory is already released)."""
    try:
        with open(f"/proc/{pid}/status", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


@dataclass(frozen=True)
class ChildRun:
    """A finished child process.

    Attributes:
        returncode: exit status (negative: killed by that signal).
        peak_rss_bytes: the child's peak resident set size, bytes: the largest
            ``VmHWM`` read from ``/proc/<pid>/status`` while it ran (the kernel's
            high-water mark of the executed program, sampled every ``poll_s``;
            being a running maximum, only growth in the last ``poll_s`` before
            exit can be missed), or ``ru_maxrss_bytes`` where ``/proc`` is unavailable.
        ru_maxrss_bytes: ``ru_maxrss`` from ``wait4`` for this child alone. Caveat:
            it also counts the moment between ``fork`` and ``exec``, when the child
            is a copy of this (possibly large) process, so it is never below this
            process's own resident size.
        wall_s: wall time from start to exit, seconds.
        stdout, stderr: what it printed (decoded, errors replaced).
        timed_out: killed after ``timeout_s``.
    """

    returncode: int
    peak_rss_bytes: int
    ru_maxrss_bytes: int
    wall_s: float
    stdout: str
    stderr: str
    timed_out: bool = False


def run_measured(
    cmd: Sequence[str],
    timeout_s: float | None = None,
    env: Mapping[str, str] | None = None,
    cwd: str | Path | None = None,
    poll_s: float = 0.01,
) -> ChildRun:
    """Run ``cmd`` in a fresh process and measure that process's peak memory.

    While the child runs, its ``VmHWM`` is sampled; the child is reaped with
    ``os.wait4`` on its own pid (its ``ru_maxrss`` belongs to this child alone,
    unlike ``RUSAGE_CHILDREN``). Output goes to temporary files, so no pipe can
    fill up and block the child.

    Args:
        cmd: program and arguments (no shell).
        timeout_s: kill the child (SIGKILL) after this many seconds; ``None`` = wait.
        env: environment of the child (default: this process's).
        cwd: working directory of the child.
        poll_s: sampling interval of the memory high-water mark, seconds.
    Returns:
        :class:`ChildRun`.
    """
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen(list(cmd), stdout=out, stderr=err, env=None if env is None else dict(env), cwd=cwd)
        timed_out = False
        hwm: int | None = None
        try:
            while True:
                sample = _vm_hwm_bytes(proc.pid)
                if sample is not None:
                    hwm = sample if hwm is None else max(hwm, sample)
                pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
                if pid == proc.pid:
                    break
                if timeout_s is not None and time.perf_counter() - t0 > timeout_s:
                    proc.kill()
                    timed_out = True
                    pid, status, usage = os.wait4(proc.pid, 0)
                    break
                time.sleep(poll_s)
        except BaseException:  # Ctrl-C, or a SIGTERM taken as one: the child must not outlive this process
            proc.kill()
            os.wait4(proc.pid, 0)
            raise
        wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)  # reaped here; tell Popen
        out.seek(0)
        err.seek(0)
        ru = _maxrss_bytes(usage.ru_maxrss)
        return ChildRun(
            returncode=proc.returncode,
            peak_rss_bytes=hwm if hwm is not None else ru,
            ru_maxrss_bytes=ru,
            wall_s=wall,
            stdout=out.read().decode("utf-8", "replace"),
            stderr=err.read().decode("utf-8", "replace"),
            timed_out=timed_out,
        )


# ----------------------------------------------------------------------------- machine

def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _mem_total_bytes() -> int | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def machine_info(device: "str | torch.device | None" = None) -> dict[str, Any]:
    """What the numbers were measured on: CPU model, usable cores, memory, torch threads,
    torch version and (for a CUDA ``device``) the GPU name and memory."""
    import torch

    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:
        cores = os.cpu_count() or 1
    info: dict[str, Any] = {
        "cpu": _cpu_model(),
        "cpu_cores": cores,
        "memory_bytes": _mem_total_bytes(),
        "torch_threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "platform": platform.platform(),
        "gpu": None,
    }
    dev = torch.device(device) if device is not None else None
    if dev is not None and dev.type == "cuda":
        props = torch.cuda.get_device_properties(dev)
        info["gpu"] = {"name": props.name, "memory_bytes": int(props.total_memory)}
    return info
