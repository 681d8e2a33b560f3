"""A one-node Ray cluster on loopback for tests: ``with ray_cluster(tmp_path) as address``.

The head is ``ray start --head --block`` in a session (process group) of its own, every port
it opens chosen free on 127.0.0.1. While the cluster lives, this process's environment makes
drivers (this process and the subprocesses it starts) stay on loopback and match the
cluster's authentication:

- ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``: Ray otherwise rewrites 127.0.0.1 in an address
  to the machine's outward address before it connects;
- ``RAY_AUTH_MODE=disabled``: Ray 2.61 defaults to token authentication, whose token lives
  in ~/.ray; a loopback test cluster needs none;
- ``RAY_USAGE_STATS_ENABLED=0``.

Ray reads the first two when it is imported, so a test process must not import ray before
the cluster starts (``groundstation.study.backends`` imports it only when it runs a task).

On exit the head's process group is terminated (then killed), and any process whose command
line names the cluster's temp dir is killed and reported: the test fails if one was left.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

RAY_ENV = {
    "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",
    "RAY_AUTH_MODE": "disabled",
    "RAY_USAGE_STATS_ENABLED": "0",
}
START_TIMEOUT_S = 60.0
TERM_GRACE_S = 3.0  # gcs_server and `ray start` itself may ignore SIGTERM for long
KILL_WAIT_S = 10.0
ATTEMPTS = 2  # a loaded host can miss the raylet's fixed 30 s registration window


def _free_ports(count: int) -> list[int]:
    """``count`` distinct ports that were free on 127.0.0.1 a moment ago."""
    socks = []
    try:
        for _ in range(count):
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            s.bind(("127.0.0.1", 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def _pids_with(marker: str) -> dict[int, str]:
    """Running (not zombie) processes whose command line contains ``marker``: pid -> line."""
    pids = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit() or int(entry) == os.getpid():
            continue
        try:
            cmd = Path("/proc", entry, "cmdline").read_bytes().replace(b"\0", b" ").decode()
            state = Path("/proc", entry, "stat").read_text().rsplit(")", 1)[1].split()[0]
        except (OSError, IndexError):
            continue
        if marker in cmd and state != "Z":
            pids[int(entry)] = cmd
    return pids


def _accepts_driver(address: str, env: dict[str, str]) -> bool:
    """Whether a fresh driver process can connect to ``address`` and run a task."""
    probe = (
        "import ray, sys\n"
        "ray.init(address=sys.argv[1], log_to_driver=False, logging_level='error')\n"
        "assert ray.get(ray.remote(lambda: 7).remote()) == 7\n"
        "ray.shutdown()\n"
    )
    try:
        done = subprocess.run([sys.executable, "-c", probe, address], env=env, timeout=30,
                              capture_output=True, start_new_session=True)
    except subprocess.TimeoutExpired:
        return False
    return done.returncode == 0


def _head_command(temp_dir: str, num_cpus: int) -> tuple[list[str], str]:
    """The ``ray start`` command of a loopback head in ``temp_dir``, and its address."""
    gcs, node_mgr, obj_mgr, agent_http, agent_grpc, metrics, env_agent, *workers = (
        _free_ports(7 + 12))
    command = [
        str(Path(sys.executable).parent / "ray"), "start", "--head", "--block",
        "--node-ip-address=127.0.0.1", f"--port={gcs}", f"--num-cpus={num_cpus}",
        "--include-dashboard=false", "--disable-usage-stats", f"--temp-dir={temp_dir}",
        f"--node-manager-port={node_mgr}", f"--object-manager-port={obj_mgr}",
        f"--dashboard-agent-listen-port={agent_http}",
        f"--dashboard-agent-grpc-port={agent_grpc}", f"--metrics-export-port={metrics}",
        f"--runtime-env-agent-port={env_agent}",
        "--worker-port-list=" + ",".join(str(p) for p in workers),
        "--object-store-memory=100000000",
    ]
    return command, f"127.0.0.1:{gcs}"


@contextmanager
def ray_cluster(tmp_path: Path, num_cpus: int = 2,
                pythonpath: Sequence[Path] = ()) -> Iterator[str]:
    """Start a loopback Ray head; yield its address ``"127.0.0.1:PORT"``; stop it.

    Parameters
    ----------
    tmp_path : Path
        Where the head's stdout/stderr go (``ray_head_<attempt>.log``).
    num_cpus : int
        CPUs the head offers (tasks run at most this many at once).
    pythonpath : sequence of Path
        Directories put before PYTHONPATH of the head, hence of its workers: where modules
        of task functions that are not installed (test helpers) are found.

    Raises
    ------
    RuntimeError
        The head did not accept a driver in ``ATTEMPTS`` tries.
    AssertionError
        On exit, when a process of the cluster outlived SIGKILL.
    """
    saved = {k: os.environ.get(k) for k in RAY_ENV}
    os.environ.update(RAY_ENV)
    head_env = dict(os.environ)
    head_env["PYTHONPATH"] = os.pathsep.join(
        [str(p) for p in pythonpath] + [p for p in [os.environ.get("PYTHONPATH")] if p])
    leftovers: list[str] = []
    try:
        for attempt in range(1, ATTEMPTS + 1):
            # Unix socket paths must stay short: the temp dir is in /tmp, not in tmp_path.
            temp_dir = tempfile.mkdtemp(prefix="rt", dir="/tmp")
            command, address = _head_command(temp_dir, num_cpus)
            log_path = tmp_path / f"ray_head_{attempt}.log"
            with open(log_path, "wb") as log:
                head = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT,
                                        stdin=subprocess.DEVNULL, start_new_session=True,
                                        env=head_env)
            watchdog = _watchdog(head.pid, temp_dir)
            try:
                deadline = time.monotonic() + START_TIMEOUT_S
                while not (up := _accepts_driver(address, dict(os.environ))):
                    if head.poll() is not None or time.monotonic() > deadline:
                        break
                    time.sleep(0.5)
                if up:
                    yield address
                    return
            finally:
                watchdog.kill()  # before _stop's check: its command line names temp_dir
                watchdog.wait(10)
                leftovers += _stop(head, temp_dir)
        raise RuntimeError(f"the Ray head did not start in {ATTEMPTS} tries (exit "
                           f"{head.returncode}): " + log_path.read_text(errors="replace")[-2000:])
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        if leftovers:
            raise AssertionError(f"Ray processes left after the cluster stopped: {leftovers}")


def _descendants(root: int) -> set[int]:
    """Pids of the running processes below ``root`` (Ray workers leave the head's group)."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                ppid = int(Path("/proc", entry, "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(entry))
    found, todo = set(), [root]
    while todo:
        for child in children.get(todo.pop(), []):
            if child not in found:
                found.add(child)
                todo.append(child)
    return found


def _running(pids: set[int], marker: str) -> dict[int, str]:
    """Those of ``pids`` still running (not zombies), and anything naming ``marker``."""
    alive = _pids_with(marker)
    for pid in pids:
        try:
            cmd = Path("/proc", str(pid), "cmdline").read_bytes().replace(b"\0", b" ").decode()
            state = Path("/proc", str(pid), "stat").read_text().rsplit(")", 1)[1].split()[0]
        except (OSError, IndexError):
            continue
        if state != "Z":
            alive[pid] = cmd
    return alive


def _watchdog(head_pid: int, temp_dir: str) -> subprocess.Popen:
    """A shell that kills the head's group and every process of ``temp_dir`` when this
    process dies without its teardown (a crashed xdist worker left a whole cluster
    running in a fresh-clone run)."""
    script = (f"while kill -0 {os.getpid()} 2>/dev/null; do sleep 1; done; "
              f"kill -KILL -{head_pid} 2>/dev/null; pkill -KILL -f {temp_dir}")
    return subprocess.Popen(["sh", "-c", script], start_new_session=True,
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)


def _stop(head: subprocess.Popen, temp_dir: str) -> list[str]:
    """Stop the head, its descendants and whatever names ``temp_dir``; the leftovers."""
    ours = _descendants(head.pid)
    for sig in (signal.SIGTERM, signal.SIGKILL):
        for pid in [head.pid, *ours]:
            try:
                os.kill(pid, sig)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + (TERM_GRACE_S if sig == signal.SIGTERM else KILL_WAIT_S)
        while (head.poll() is None or _running(ours, temp_dir)) and time.monotonic() < deadline:
            time.sleep(0.1)
        if head.poll() is not None and not _running(ours, temp_dir):
            break
    left = _running(ours, temp_dir)
    for pid in left:  # still there after SIGKILL: report them
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    shutil.rmtree(temp_dir, ignore_errors=True)
    return [cmd[:200] for cmd in left.values()]
