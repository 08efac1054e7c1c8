"""Keep freed frame-sized memory in the process (glibc malloc), so a new frame costs no page faults.

A 640x480 frame (921,600 bytes), and the detector's 230 KB coarse images, are above glibc's
threshold for memory mapped blocks, and a freed block at the heap's top beyond the trim
threshold goes back to the kernel: each new frame then page-faults on every page it touches
(0.5 ms a rendered frame here, measured with ``benchmarks/renderer.py``).  The renderer and
the detector set this when they are made.  Fixed thresholds keep such blocks on the heap for
reuse; the process's memory then stays at its peak instead of shrinking, which a robot's or a
sim's one long loop can afford.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

_M_TRIM_THRESHOLD = -1  # glibc's mallopt parameters (malloc.h)
_M_MMAP_THRESHOLD = -3
_done = False


def keep_freed_memory(mmap_threshold: int = 32 << 20, trim_threshold: int = 256 << 20) -> bool:
    """Raise glibc's mmap and trim thresholds once per process; False where there is no glibc."""
    global _done
    if _done:
        return True
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        ok = libc.mallopt(_M_MMAP_THRESHOLD, int(mmap_threshold)) == 1
        ok = libc.mallopt(_M_TRIM_THRESHOLD, int(trim_threshold)) == 1 and ok
    except (OSError, AttributeError):  # not glibc (musl has no mallopt)
        return False
    _done = ok
    return ok
