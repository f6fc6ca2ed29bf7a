"""Keep freed memory in the process for reuse (glibc malloc), so frames stop page-faulting.

glibc serves every request above its mmap threshold (128 KiB, raised on the fly up to
32 MiB) with a fresh ``mmap`` and unmaps it on ``free``. A network frame allocates and
frees the same large activations every time (a 640x480 frame of the ``fast`` preset:
about 17 600 fresh 4 KiB pages, i.e. ~70 MiB that the kernel must fault in and zero),
so part of each frame is spent in the kernel. :func:`keep_freed_memory` switches
``mmap`` off for the heap and lets freed memory stay (``mallopt``), so later frames reuse
what the first one touched; the process's peak memory is unchanged, it is just not
handed back between frames. The same idea as preloading jemalloc or tcmalloc for CPU
inference, without a second library.

The commands call it at start-up; library users may call it themselves. It does nothing
(and returns False) on other C libraries, when ``TCSTEREO_MALLOC=system`` is set, or when
the user tuned glibc already through its ``MALLOC_*_`` variables.
"""

from __future__ import annotations

import ctypes
import os
import sys

__all__ = ["keep_freed_memory", "OPT_OUT_ENV"]

OPT_OUT_ENV = "TCSTEREO_MALLOC"

# mallopt parameters of glibc's <malloc.h>
_M_TRIM_THRESHOLD = -1
_M_TOP_PAD = -2
_M_MMAP_MAX = -4

_USER_TUNABLES = ("MALLOC_MMAP_MAX_", "MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "MALLOC_TOP_PAD_")
_TRIM_THRESHOLD = 1 << 30  # hand memory back only when more than 1 GiB at the top of the heap is free
_TOP_PAD = 64 << 20  # grow the heap in steps of at least 64 MiB


def keep_freed_memory() -> bool:
    """Tune glibc malloc for frame-after-frame inference; ``True`` if it was applied.

    Process-wide and idempotent. See the module docstring for what it changes and when
    it does nothing.
    """
    if os.environ.get(OPT_OUT_ENV, "").strip().lower() == "system":
        return False
    if any(name in os.environ for name in _USER_TUNABLES):
        return False
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None)  # the symbols the process already has, libc's among them
        mallopt = libc.mallopt
        libc.gnu_get_libc_version  # noqa: B018 - only glibc has it; musl raises here
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    ok = mallopt(_M_MMAP_MAX, 0) == 1
    ok = mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD) == 1 and ok
    ok = mallopt(_M_TOP_PAD, _TOP_PAD) == 1 and ok
    return ok
