"""The renderer's malloc settings: new frame-sized arrays cost no page faults.

Without them, three frame-sized arrays alive at once and then freed (a frame, its output and
a temporary) go back to the kernel from the heap's top, and the next frame faults on each page."""

import subprocess
import sys
import textwrap

import pytest

_FRAMES = textwrap.dedent("""
    import resource, sys
    import numpy as np
    if sys.argv[1] == "keep":
        from vdock.alloc import keep_freed_memory
        assert keep_freed_memory() and keep_freed_memory()  # once, then a no-op
    def frame():
        bufs = [np.empty(921_600, np.uint8) for _ in range(3)]
        for a in bufs:
            a[::4096] = 1  # touch every page
    for _ in range(3):
        frame()
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(50):
        frame()
    print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
""")


def _faults(mode: str) -> int:
    out = subprocess.run([sys.executable, "-c", _FRAMES, mode], check=True, capture_output=True, text=True)
    return int(out.stdout)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc only")
def test_frames_reuse_freed_memory():
    pages = 50 * 3 * 225
    assert _faults("default") > pages / 4  # the cost this removes is there (each process starts afresh)
    assert _faults("keep") < pages / 100
