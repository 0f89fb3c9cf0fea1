"""How a GroundGazer process runs its numerical libraries: ``tune_process()``, called where a
process that localizes or renders starts (the command line, a run's localizer process, the
renderer and ``localize`` workers, the benchmarks, the tests).

- **One BLAS thread.**  GroundGazer works in parallel with processes (one localizer per run,
  one per drive given to ``localize``, the renderer beside them), never with a library's
  threads.  numpy's OpenBLAS starts a thread per core for its larger products; after each one
  those threads spin, waiting for more work, and the localizer's next product comes before
  they give up.  A localizing process kept a second core busy for nothing: on the 2-core
  development machine a frame's decode took 21 ms of CPU for 10.9 ms of wall time and its
  localization 32 ms for 16.4, so two runs took four cores' worth.
- **Frame buffers reused, not returned to the kernel.**  glibc takes allocations above its
  mmap threshold (128 kB, raised as such blocks are freed, which a run's threaded localizer
  process did not get) straight from the kernel and gives them back when they are freed, so
  every decoded 7 MB frame was fresh pages: 1,800-2,300 page faults and ~10 ms of CPU a frame
  (36 ms a frame against 25.5 with the buffers reused).  The threshold is set to 32 MB
  (glibc's largest; the simulator's supersampled float images stay above it) and up to
  256 MB freed at the heap's top is kept.  Other C libraries: nothing is changed.

Numbers: docs/benchmarks.md ("Process tuning").
"""

from __future__ import annotations

import ctypes
import logging
import os
import platform
import threading

log = logging.getLogger(__name__)

_lock = threading.Lock()
_tuned = False
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters (malloc.h)
MMAP_THRESHOLD_BYTES = 32 * 1024 * 1024
TRIM_THRESHOLD_BYTES = 256 * 1024 * 1024


def tune_process() -> None:
    """One BLAS thread in this process and the processes it starts (a thread count the user
    set in ``OPENBLAS_NUM_THREADS``, ``OMP_NUM_THREADS`` or ``MKL_NUM_THREADS`` is left as it
    is); with glibc, large buffers reused.  Idempotent."""
    global _tuned
    with _lock:
        if _tuned:
            return
        _tuned = True
        _keep_large_buffers()
        if any(name in os.environ for name in BLAS_THREAD_VARIABLES):
            return
        os.environ["OPENBLAS_NUM_THREADS"] = "1"  # read when a BLAS loads: numpy here or later,
        os.environ["MKL_NUM_THREADS"] = "1"  # and in every child process
        import numpy  # noqa: F401  (loads OpenBLAS if nothing did yet, now with one thread)
        from threadpoolctl import threadpool_limits

        threadpool_limits(limits=1, user_api="blas")  # a BLAS loaded before the variables


def _keep_large_buffers() -> None:
    if platform.libc_ver()[0] != "glibc":
        return
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (AttributeError, OSError):
        return
    if not (
        mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)
        and mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES)
    ):
        log.debug("mallopt refused the thresholds: large buffers come from the kernel each time")
