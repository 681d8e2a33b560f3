"""One BLAS thread in the drill and its children (groundstation.drill.blas, drill.children).

Each case runs a fresh Python process, as the drill and its children are. The thread
counts are read from the BLAS that numpy's and scipy's compiled code actually calls: its
getter is looked up through the extension modules' own handles (the dynamic linker
resolves it in the library each one links), not by scanning the process's mapped files
the way ``one_blas_thread`` finds what to set.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

from groundstation.drill.children import child_env

PROBE = textwrap.dedent("""
    import ctypes, json, sys
    import numpy._core._multiarray_umath as numpy_ext
    import scipy.linalg._fblas as scipy_ext

    NAMES = ("scipy_openblas{}_num_threads64_", "scipy_openblas{}_num_threads",
             "openblas{}_num_threads64_", "openblas{}_num_threads")

    def blas(ext, verb):
        lib = ctypes.CDLL(ext.__file__)  # dlsym searches the extension and what it links
        for name in NAMES:
            f = getattr(lib, name.format("_" + verb), None)
            if f is not None:
                return f
        return None

    def threads():
        out = {}
        for label, ext in (("numpy", numpy_ext), ("scipy", scipy_ext)):
            get = blas(ext, "get")
            out[label] = None if get is None else int(get())
        return out

    mode = sys.argv[1]
    report = {}
    if mode == "one_blas_thread":
        for ext in (numpy_ext, scipy_ext):  # start from two threads, whatever the host has
            setter = blas(ext, "set")
            if setter is not None:
                setter(ctypes.c_int(2))
        report["before"] = threads()
        from groundstation.drill.blas import one_blas_thread
        report["set"] = one_blas_thread()
    report["threads"] = threads()
    print(json.dumps(report))
""")

BLAS_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def probe(mode: str, env: dict[str, str]) -> dict:
    p = subprocess.run([sys.executable, "-c", PROBE, mode], env=env, capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout)


@pytest.fixture
def no_operator_setting() -> dict[str, str]:
    """This process's environment without any BLAS thread setting of an operator."""
    return {k: v for k, v in os.environ.items() if k not in BLAS_VARS}


def test_the_drill_process_s_blas_runs_one_thread(no_operator_setting):
    got = probe("one_blas_thread", no_operator_setting)
    # the BLAS numpy and scipy call is an OpenBLAS (one_blas_thread sets no other kind)
    assert got["before"] == {"numpy": 2, "scipy": 2}, got
    assert got["threads"] == {"numpy": 1, "scipy": 1}, got
    assert got["set"] >= 1, got


def test_a_drill_child_s_blas_runs_one_thread(no_operator_setting, monkeypatch):
    for k in BLAS_VARS:
        monkeypatch.delenv(k, raising=False)
    got = probe("read", child_env())
    assert got["threads"] == {"numpy": 1, "scipy": 1}, got


def test_an_operators_setting_is_left_alone(no_operator_setting, monkeypatch):
    operator = no_operator_setting | {"OPENBLAS_NUM_THREADS": "2"}
    got = probe("one_blas_thread", operator)
    assert got["set"] == 0 and got["threads"] == {"numpy": 2, "scipy": 2}, got
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")  # and the children get it as it is
    assert probe("read", child_env())["threads"] == {"numpy": 2, "scipy": 2}
