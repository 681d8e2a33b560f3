"""One BLAS thread for the calling process, after numpy is loaded (thin: reads /proc, ctypes)."""

from __future__ import annotations

import ctypes
import os

#: OpenBLAS's thread-count setters, by the names numpy's and scipy's bundled copies export.
_BLAS_SETTERS = ("scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads",
                 "openblas_set_num_threads64_", "openblas_set_num_threads")


def one_blas_thread() -> int:
    """Set every loaded OpenBLAS of this process to one thread; returns how many were set.

    The drill gives its children one BLAS thread by their environment (``CHILD_ENV``), but
    numpy is loaded before the drill's own code runs, too late for the variables. Its
    recorder and subscribers hold the GIL while the main thread scores each update, and a
    two-thread OpenBLAS eigh of 200 robots took 260 ms instead of 7 ms on a busy 2-core
    host. Nothing is changed when the operator set ``OPENBLAS_NUM_THREADS``.
    """
    if "OPENBLAS_NUM_THREADS" in os.environ:
        return 0
    try:
        with open("/proc/self/maps") as f:
            paths = {line.split()[-1] for line in f if "openblas" in line.lower()}
    except OSError:  # not Linux: nothing to do
        return 0
    done = 0
    for path in sorted(paths):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for name in _BLAS_SETTERS:
            setter = getattr(lib, name, None)
            if setter is not None:
                setter(ctypes.c_int(1))
                done += 1
                break
    return done
