"""The study's local process pool: results, failures, Ctrl-C (groundstation.study.backends).

The toy tasks live in toy_tasks.py beside this file; this directory is put on sys.path,
which the spawned workers inherit.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import toy_tasks  # noqa: E402

from groundstation.study.backends import StudyTaskError, run_tasks  # noqa: E402

TASKS = [(a, 10 * a + 1) for a in range(7)]


def default_sigint() -> None:
    """In the child: SIGINT at its default. A suite started in the background of a
    non-interactive shell inherits SIGINT ignored, and Python then keeps ignoring it, so
    the Ctrl-C under test would never arrive (the study is a terminal's foreground job)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_every_result_matches_a_direct_computation_in_any_order() -> None:
    started = []
    got = list(run_tasks(toy_tasks.square_plus, TASKS, workers=2, on_start=started.append))
    assert sorted(i for i, _ in got) == list(range(len(TASKS)))
    # a*a + 10a + 1, by hand for a = 0..6
    assert dict(got) == {0: 1, 1: 12, 2: 25, 3: 40, 4: 57, 5: 76, 6: 97}
    assert started == ["local pool of 2 processes"]


def test_workers_run_one_blas_thread_and_leave_the_driver_env_alone() -> None:
    before = {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
    got = dict(run_tasks(toy_tasks.worker_env, list(range(4)), workers=2))
    assert all(env["OMP_NUM_THREADS"] == "1" and env["OPENBLAS_NUM_THREADS"] == "1"
               and env["MKL_NUM_THREADS"] == "1" for env in got.values())
    assert str(os.getpid()) not in {env["pid"] for env in got.values()}
    assert {k: os.environ.get(k) for k in before} == before


def test_no_tasks_yields_nothing_and_bad_workers_is_refused() -> None:
    assert list(run_tasks(toy_tasks.square_plus, [])) == []
    with pytest.raises(ValueError, match="workers must be at least 1, got 0"):
        run_tasks(toy_tasks.square_plus, TASKS, workers=0)


def test_a_raising_task_gives_one_line_naming_its_index_and_exception() -> None:
    seen = []
    with pytest.raises(StudyTaskError) as info:
        for index, _ in run_tasks(toy_tasks.fail_on, TASKS, workers=2):
            seen.append(index)
    err = info.value
    assert err.index == 3
    assert str(err) == "study task 3 failed: ValueError: toy failure for a=3"
    assert "\n" not in str(err)
    assert 3 not in seen


def _pool_workers(pid: int) -> list[int]:
    """Running children of ``pid`` that are spawned pool workers (not the resource tracker)."""
    found = []
    for child in _children(pid):
        try:
            cmd = Path("/proc", str(child), "cmdline").read_bytes()
        except OSError:
            continue
        if b"spawn_main" in cmd and _running(child):
            found.append(child)
    return found


def test_closing_the_generator_early_stops_the_pool() -> None:
    gen = run_tasks(toy_tasks.sleep_s, [0.0] + [3600.0] * 3, workers=2)
    assert next(gen) == (0, 0.0)
    workers = _pool_workers(os.getpid())
    assert len(workers) == 2, workers  # both busy with an hour's sleep
    # a close that waited for the running tasks would not return within the hour
    closer = threading.Thread(target=gen.close, daemon=True)
    closer.start()
    closer.join(120)
    assert not closer.is_alive(), "closing the generator waits for the running tasks"
    deadline = time.monotonic() + 30
    while any(_running(p) for p in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not [p for p in workers if _running(p)]  # the workers were stopped


STUDY_SCRIPT = textwrap.dedent("""
    import sys
    sys.path.insert(0, {here!r})
    import toy_tasks
    from groundstation.study.backends import run_tasks

    if __name__ == "__main__":
        for index, _ in run_tasks(toy_tasks.sleep_s, [0.0] + [60.0] * 6, workers=2):
            print("done", index, flush=True)
""")


def _children(pid: int) -> list[int]:
    """Pids whose parent is ``pid``, from /proc."""
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path("/proc", entry, "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                found.append(int(entry))
    return found


def _running(pid: int) -> bool:
    try:
        stat = Path("/proc", str(pid), "stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def test_ctrl_c_stops_the_study_and_leaves_no_worker(tmp_path: Path) -> None:
    script = tmp_path / "study_like.py"
    script.write_text(STUDY_SCRIPT.format(here=str(HERE)))
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE,
                            preexec_fn=default_sigint,  # a terminal's Ctrl-C is not ignored
                            stderr=subprocess.PIPE, start_new_session=True, text=True)
    workers: list[int] = []
    try:
        assert proc.stdout.readline() == "done 0\n"  # the pool is up, both workers busy
        deadline = time.monotonic() + 20
        while len(workers) < 2 and time.monotonic() < deadline:
            workers = [p for p in _children(proc.pid) if _running(p)]
            time.sleep(0.1)
        assert len(workers) >= 2  # the two workers (and the resource tracker)
        os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole group
        _, err = proc.communicate(timeout=30)  # not the 60 s of the running tasks
        assert proc.returncode != 0
        assert err.rstrip().endswith("KeyboardInterrupt")
        deadline = time.monotonic() + 10
        while any(_running(p) for p in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [p for p in workers if _running(p)]
    finally:
        for pid in [proc.pid, *workers]:
            if _running(pid):
                os.kill(pid, signal.SIGKILL)
        proc.wait(10)
