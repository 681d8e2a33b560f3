"""Where a study's independent tasks run: a local process pool, or a Ray cluster.

``run_tasks(fn, tasks)`` yields ``(index, result)`` as each task finishes. The local pool
spawns fresh interpreters (no fork: cvxpy's BLAS threads and fork do not mix), each with one
BLAS/OpenMP thread and SIGINT ignored, so that Ctrl-C reaches only the driver, which then
cancels what has not started and terminates the workers. Ray is imported only when a Ray
address is given (the ``cluster`` extra).
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import socket
import sys
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from typing import Any

#: Thread-count variables of the BLAS/OpenMP runtimes numpy, scipy and the solvers load.
THREAD_ENV = {
    name: "1"
    for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                 "BLIS_NUM_THREADS", "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS",
                 "RAYON_NUM_THREADS")
}
#: How long the Ray path waits for a TCP connection to a HOST:PORT address before giving up
#: (Ray itself retries an unreachable address for minutes).
RAY_CONNECT_TIMEOUT_S = 5.0
MISSING_RAY = "--ray needs the cluster extra: pip install '.[cluster]'"
#: Wall s a driver waits for its force-cancelled tasks before it shuts down.
CANCEL_WAIT_S = 10.0


class StudyTaskError(RuntimeError):
    """A task raised: ``index`` is its position in ``tasks``, ``message`` "Type: text"."""

    def __init__(self, index: int, message: str) -> None:
        self.index = index
        self.message = message
        super().__init__(f"study task {index} failed: {message}")


class BackendError(RuntimeError):
    """The backend could not run at all (Ray missing, cluster unreachable): one line."""


def run_tasks(fn: Callable[[Any], Any], tasks: Sequence[Any], *, workers: int | None = None,
              ray_address: str | None = None,
              on_start: Callable[[str], None] | None = None) -> Iterator[tuple[int, Any]]:
    """Run ``fn(task)`` for each task; yield ``(index, result)`` as each finishes.

    Parameters
    ----------
    fn : callable
        A module-level (picklable, importable by the workers) function of one task.
    tasks : sequence
        Picklable task objects; ``index`` in the yielded pairs is a position in it.
    workers : int, optional
        Local worker processes (default ``os.cpu_count()``, never more than the tasks);
        ignored with ``ray_address``.
    ray_address : str, optional
        None runs a local process pool; else a Ray address ("auto", "HOST:PORT",
        "ray://HOST:PORT") of a running cluster, which this driver joins and leaves.
    on_start : callable, optional
        Called once with a one-line description of the backend when it is ready (e.g.
        "local pool of 2 processes", "Ray cluster at 127.0.0.1:6379 (4 CPUs)").

    Yields
    ------
    tuple of (int, object)
        A task's index and its result, in completion order.

    Raises
    ------
    StudyTaskError
        A task raised; the tasks not started are cancelled and the running ones stopped.
    BackendError
        Ray is not installed, or the cluster cannot be reached.
    KeyboardInterrupt
        Re-raised after the pending tasks are cancelled and the workers stopped.
    """
    if workers is not None and workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    if not tasks:
        return iter(())
    if ray_address is not None:
        return _run_ray(fn, tasks, ray_address, on_start)
    return _run_local(fn, tasks, workers or os.cpu_count() or 1, on_start)


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _describe(exc: BaseException) -> str:
    """``"Type: text"`` of an exception, on one line."""
    text = _one_line(str(exc))
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


# --- local process pool --------------------------------------------------------------------


def _init_worker(sys_path: list[str]) -> None:
    """In each spawned worker: the driver's import path, one BLAS thread, no SIGINT."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ.update(THREAD_ENV)
    sys.path[:] = sys_path + [p for p in sys.path if p not in sys_path]


@contextmanager
def _thread_env() -> Iterator[None]:
    """THREAD_ENV in this process's environment while workers are spawned.

    A spawned worker loads numpy's BLAS while it unpickles its first task (or imports the
    driver's main module), before any initializer could set these; the variables must
    therefore be inherited.
    """
    saved = {k: os.environ.get(k) for k in THREAD_ENV}
    os.environ.update(THREAD_ENV)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """Cancel what has not started and terminate the worker processes now."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in processes:
        if proc.is_alive():
            proc.terminate()
    for proc in processes:
        proc.join(5)
        if proc.is_alive():
            proc.kill()
            proc.join(5)
    pool.shutdown(wait=True)


def _run_local(fn: Callable[[Any], Any], tasks: Sequence[Any], workers: int,
               on_start: Callable[[str], None] | None) -> Iterator[tuple[int, Any]]:
    workers = min(workers, len(tasks))
    pool = ProcessPoolExecutor(max_workers=workers,
                               mp_context=multiprocessing.get_context("spawn"),
                               initializer=_init_worker, initargs=(list(sys.path),))
    clean = False
    try:
        # Every submit below may spawn a worker (up to max_workers): all inside _thread_env.
        with _thread_env():
            index_of: dict[Future, int] = {pool.submit(fn, t): i for i, t in enumerate(tasks)}
        if on_start is not None:
            on_start(f"local pool of {workers} process{'es' if workers > 1 else ''}")
        pending = set(index_of)
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in sorted(done, key=index_of.__getitem__):
                exc = future.exception()
                if exc is not None:
                    raise StudyTaskError(index_of[future], _describe(exc)) from exc
                yield index_of[future], future.result()
        clean = True
    finally:
        if clean:
            pool.shutdown(wait=True)
        else:  # a task failed, Ctrl-C, or the caller closed the generator
            _stop_workers(pool)


# --- Ray ------------------------------------------------------------------------------------


def _check_reachable(address: str) -> None:
    """BackendError unless HOST:PORT in ``address`` accepts a TCP connection soon."""
    hostport = address.removeprefix("ray://")
    if address == "auto" or ":" not in hostport:
        return
    host, _, port = hostport.rpartition(":")
    try:
        port_number = int(port)
    except ValueError:
        raise BackendError(f"bad Ray address {address!r}: the port is not a number") from None
    try:
        with socket.create_connection((host.strip("[]"), port_number), RAY_CONNECT_TIMEOUT_S):
            pass
    except OSError as exc:
        raise BackendError(f"cannot reach the Ray cluster at {address}: "
                           f"{_one_line(exc.strerror or exc)}") from None


def _connect_ray(address: str) -> Any:
    """The ``ray`` module, connected to the cluster at ``address`` (BackendError if not)."""
    try:
        import ray
    except ImportError:
        raise BackendError(MISSING_RAY) from None
    if ray.is_initialized():
        raise BackendError("Ray is already initialised in this process; run_tasks connects "
                           "to the cluster itself")
    _check_reachable(address)
    try:
        ray.init(address=address, log_to_driver=False, logging_level="error",
                 include_dashboard=False)
    except Exception as exc:  # noqa: BLE001 (any failure to join is the backend's)
        ray.shutdown()
        raise BackendError(f"cannot connect to the Ray cluster at {address}: "
                           f"{_describe(exc)}") from None
    return ray


def _ray_failure(exc: BaseException) -> str:
    """A Ray task error as the task's own exception ("Type: text") where Ray kept it."""
    cause = getattr(exc, "cause", None)
    return _describe(cause) if isinstance(cause, BaseException) else _describe(exc)


def _run_ray(fn: Callable[[Any], Any], tasks: Sequence[Any], address: str,
             on_start: Callable[[str], None] | None) -> Iterator[tuple[int, Any]]:
    ray = _connect_ray(address)
    pending: list = []
    try:
        if on_start is not None:
            cpus = ray.cluster_resources().get("CPU", 0)
            on_start(f"Ray cluster at {address} ({cpus:g} CPUs)")
        remote = ray.remote(fn)
        index_of = {remote.remote(t): i for i, t in enumerate(tasks)}
        pending = list(index_of)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            if pending:  # and whatever else is ready by now, in one go
                more, pending = ray.wait(pending, num_returns=len(pending), timeout=0)
                done += more
            for ref in sorted(done, key=index_of.__getitem__):
                try:
                    result = ray.get(ref)
                except Exception as exc:  # noqa: BLE001 (a task's failure, reported)
                    raise StudyTaskError(index_of[ref], _ray_failure(exc)) from None
                yield index_of[ref], result
    finally:
        for ref in pending:
            try:
                ray.cancel(ref, force=True)
            except Exception:  # noqa: BLE001, S110 (finished meanwhile: nothing to cancel)
                pass
        if pending:  # let the cancellations land before the driver shuts down: a reply that
            try:     # comes after ray.shutdown() makes Ray quick-exit the whole process
                ray.wait(pending, num_returns=len(pending), timeout=CANCEL_WAIT_S)
            except Exception:  # noqa: BLE001, S110 (a cancelled task's error is expected)
                pass
        ray.shutdown()
