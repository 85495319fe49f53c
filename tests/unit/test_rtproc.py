"""The real-time process set-up: freed memory stays in the process (mower_base/rtproc.py)."""

import json
import platform
import subprocess
import sys

import pytest

from mower_base.rtproc import keep_freed_memory

# A fresh interpreter allocates, writes and frees a 48 MiB array (larger than glibc's
# largest dynamic mmap threshold, 32 MiB, so by default it is mmapped and unmapped every
# time) ten times, and reports the minor page faults of each round after the first.
PROBE = """
import json, resource, sys
import numpy as np
if sys.argv[1] == "tuned":
    from mower_base.rtproc import keep_freed_memory
    assert keep_freed_memory()
faults = []
for _ in range(10):
    f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    a = np.empty(6 * 1024 * 1024)  # 48 MiB
    a[:] = 1.0  # touch every page
    del a
    faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)
print(json.dumps(faults[1:]))
"""


def _faults(mode: str) -> list[int]:
    out = subprocess.run(
        [sys.executable, "-c", PROBE, mode], capture_output=True, text=True, check=True
    )
    return json.loads(out.stdout)


GLIBC = platform.libc_ver()[0] == "glibc"


@pytest.mark.skipif(not GLIBC, reason="glibc's allocator")
def test_freed_blocks_stay_in_the_process_so_the_loop_takes_no_page_faults():
    pages = 48 * 1024 * 1024 // 4096
    default = _faults("default")
    tuned = _faults("tuned")
    # by default every round maps fresh pages: a fault per page, or per 2 MiB huge page at
    # the least (536 a round here)
    assert min(default) >= pages // 512, default
    # kept on the heap: the pages are reused, nothing faults after the first round
    assert max(tuned) <= 16, tuned


def test_the_set_up_reports_success_on_glibc():
    assert keep_freed_memory() is GLIBC


class _Refusing:
    """A C library whose mallopt refuses every option (returns 0)."""

    def __init__(self, *_a, **_k):
        self.mallopt = lambda _opt, _value: 0


def test_no_glibc_or_a_refused_option_leaves_the_process_as_it_was(monkeypatch, caplog):
    import mower_base.rtproc as rt

    def missing(*_a, **_k):
        raise OSError("no libc here")

    monkeypatch.setattr(rt.ctypes, "CDLL", missing)
    assert rt.keep_freed_memory() is False
    monkeypatch.setattr(rt.ctypes, "CDLL", _Refusing)
    with caplog.at_level("WARNING", logger="mower_base.rtproc"):
        assert rt.keep_freed_memory() is False
    assert "mallopt refused" in caplog.text
