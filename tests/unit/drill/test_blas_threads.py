"""groundstation.drill.blas: the drill process's own OpenBLAS set to one thread, read back from OpenBLAS."""

from __future__ import annotations

import ctypes

import numpy as np
import pytest

from groundstation.drill.blas import one_blas_thread

_GETTERS = ("scipy_openblas_get_num_threads64_", "scipy_openblas_get_num_threads",
            "openblas_get_num_threads64_", "openblas_get_num_threads")


def _openblas_threads() -> list[int]:
    """Thread count of every OpenBLAS loaded in this process, asked through its own getter."""
    with open("/proc/self/maps") as f:
        paths = sorted({line.split()[-1] for line in f if "openblas" in line.lower()})
    out = []
    for path in paths:
        lib = ctypes.CDLL(path)
        getter = next((getattr(lib, n) for n in _GETTERS if hasattr(lib, n)), None)
        if getter is not None:
            out.append(int(getter()))
    return out


def test_every_loaded_openblas_gets_one_thread(monkeypatch):
    np.linalg.eigh(np.eye(3))  # numpy's OpenBLAS is loaded
    if not _openblas_threads():
        pytest.skip("no OpenBLAS loaded (another BLAS)")
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    assert one_blas_thread() == len(_openblas_threads())
    assert set(_openblas_threads()) == {1}


def test_an_operators_setting_is_left_alone(monkeypatch):
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")
    assert one_blas_thread() == 0
