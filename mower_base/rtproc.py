"""Process set-up for the real-time loop: memory the loop frees stays in the process.

glibc serves large blocks (a scan's numpy arrays, hundreds of KiB) with mmap and returns
freed memory at the top of the heap to the kernel, so each scan's arrays land on fresh
pages and the tick that processes the scan takes tens to hundreds of page faults; on a
virtual machine a first touch can also wait for the host. Measured in a 30 s real-time
``--sim`` run on this project's CI machines: 11.7 % of the scan ticks took over 15 ms, and
those took 63 page faults on average, the others none. With every block served from the
heap and the heap never trimmed, the faults stop after the first scans (the heap settles at
its peak, tens of MiB) and 1.7 % of the scan ticks took over 15 ms, none of them with a
fault (``bench/bench_controller.py`` prints both counts). The same advice as for any
real-time Linux process (mallopt M_MMAP_MAX = 0, M_TRIM_THRESHOLD never), without mlockall:
locking all future mappings makes an allocation fail once RLIMIT_MEMLOCK is reached.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging

log = logging.getLogger(__name__)

M_TRIM_THRESHOLD = -1  # glibc's <malloc.h>
M_MMAP_MAX = -4
NEVER_TRIM_BYTES = 1 << 30  # give the heap back only when 1 GiB at its top is free


def keep_freed_memory() -> bool:
    """Serve every allocation from the heap and never trim it (glibc); False elsewhere."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        log.info("allocator: no glibc mallopt here; freed memory may go back to the kernel")
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    ok = mallopt(M_MMAP_MAX, 0) == 1 and mallopt(M_TRIM_THRESHOLD, NEVER_TRIM_BYTES) == 1
    if ok:
        log.debug("allocator: every block from the heap, the heap never trimmed")
    else:
        log.warning("allocator: mallopt refused; freed memory may go back to the kernel")
    return ok
