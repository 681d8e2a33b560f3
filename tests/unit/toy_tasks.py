"""Toy study tasks for the backend tests: module-level, so spawned and Ray workers can
import them (their tests put this directory on sys.path, which the workers inherit)."""

from __future__ import annotations

import os
import time


def square_plus(task: tuple[int, int]) -> int:
    """``a * a + b`` of ``task = (a, b)``."""
    a, b = task
    return a * a + b


def fail_on(task: tuple[int, int]) -> int:
    """``square_plus``, except that a task whose ``a`` is 3 raises ValueError."""
    a, b = task
    if a == 3:
        raise ValueError(f"toy failure\nfor a={a}")
    return a * a + b


def worker_env(_task: object) -> dict[str, str | None]:
    """The thread variables and the pid of the worker that ran the task."""
    names = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
    return {"pid": str(os.getpid()), **{n: os.environ.get(n) for n in names}}


def sleep_s(seconds: float) -> float:
    """Sleep ``seconds`` and return them (a task of known duration)."""
    time.sleep(seconds)
    return seconds
