"""`keep_freed_memory`: freed memory is reused instead of being mapped afresh (glibc only).

Each case runs in a child process, since the setting is process-wide.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys

import pytest

pytestmark = pytest.mark.skipif(
    platform.system() != "Linux" or platform.libc_ver()[0] != "glibc", reason="glibc malloc only"
)

# Allocate and free a 48 MiB buffer (above glibc's largest mmap threshold, 32 MiB) ten
# times, touching every page; print whether the tuning was applied and the minor page
# faults of the last nine rounds (the first one maps the memory in any case).
CHILD = r"""
import ctypes, resource, sys
from tcstereo_cli.allocator import keep_freed_memory
applied = keep_freed_memory() if sys.argv[1] == "tuned" else False
libc = ctypes.CDLL(None)
libc.malloc.restype = ctypes.c_void_p
libc.malloc.argtypes = [ctypes.c_size_t]
libc.free.argtypes = [ctypes.c_void_p]
size = 48 << 20
faults = []
for _ in range(10):
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    buf = libc.malloc(size)
    ctypes.memset(buf, 1, size)
    libc.free(buf)
    faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
print(int(applied), sum(faults[1:]))
"""


def _child(mode: str, **env: str) -> tuple[bool, int]:
    full_env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_") and k != "TCSTEREO_MALLOC"}
    full_env.update(env)
    out = subprocess.run([sys.executable, "-c", CHILD, mode], capture_output=True, text=True, env=full_env,
                         check=True).stdout.split()
    return bool(int(out[0])), int(out[1])


def test_tuned_process_reuses_freed_memory() -> None:
    applied, faults = _child("tuned")
    assert applied
    pages = (48 << 20) // 4096
    assert faults < pages // 10, f"{faults} page faults over nine rounds of {pages} pages: memory was not reused"


def test_untuned_process_maps_the_buffer_every_time() -> None:
    """The control: without the setting every round faults in the whole buffer again."""
    applied, faults = _child("system")
    assert not applied
    assert faults > 9 * (48 << 20) // 4096 * 0.9


@pytest.mark.parametrize("env", [{"TCSTEREO_MALLOC": "system"}, {"MALLOC_TRIM_THRESHOLD_": "131072"}])
def test_opt_out_and_user_settings_are_left_alone(env: dict[str, str]) -> None:
    applied, _ = _child("tuned", **env)
    assert not applied
