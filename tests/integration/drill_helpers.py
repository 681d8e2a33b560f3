"""The drill as a test starts it: ``groundstation drill`` of the case study as a process
group, its output read back, and everything of it stopped afterwards."""

from __future__ import annotations

import json
import os
import re
import shlex
import signal
import subprocess
import threading
import time
from pathlib import Path

from proc_helpers import console_script, processes_with

ROOT = Path(__file__).resolve().parents[2]
CASE = ROOT / "missions" / "paper_case_study.toml"
SPEEDUP = "10"  # the default; tests that need slower clocks pass --speedup
NO_PLAN = "no plan received"  # the status results.json gives an update nobody played
#: The attack sequence (conftest.attack_sequence), read by the tests of the planners'
#: detection, of analyze and of the adversary's credentials: the case study with three
#: worst-case attacks one after another once the network has formed (every update before 8
#: is calm): a jammed link for 3 updates, a flooded robot for 3, then a drag spoof to the
#: end, 7 updates, so that its alert stands while the victim's team plans twice more after a
#: detection within 4 updates. (kind, start update, updates; 0: to the end.) Speedup 3: at 5,
#: a whole suite on a slow host made the 6+6 solves take 200-770 ms of 0.4 s slots and the
#: drag went unseen while the network fell apart.
SEQUENCE = (("jam", 8, 3), ("dos", 12, 3), ("gps", 16, 0))
SEQUENCE_UPDATES, SEQUENCE_SPEEDUP = 22, "3"


def sequence_mission(base: str) -> str:
    """The case study's mission text with :data:`SEQUENCE` as its ``[[attacks]]``."""
    rows = [f'\n[[attacks]]\nkind = "{kind}"\nstart_update = {start}\n'
            + (f"duration_updates = {n}\n" if n else "") + 'target = "worst"\n'
            for kind, start, n in SEQUENCE]
    return base + "".join(rows)


def sequence_row(doc: dict, kind: str) -> dict:
    """The attack row of ``kind`` in a drill of :data:`SEQUENCE`, checked against its window."""
    (row,) = [a for a in doc["attacks"] if a["kind"] == kind]
    _, start, n = next(a for a in SEQUENCE if a[0] == kind)
    assert (row["start_update"], row["end_update"]) == (start, start + n - 1 if n else None), row
    return row


def demo_command(out: Path) -> list[str]:
    """The Makefile's demo recipe (the README's ``make demo``), its output folder moved to
    ``out``."""
    text = (ROOT / "Makefile").read_text()
    recipe = re.search(r"^demo:.*\n\t(.+)$", text, re.M).group(1)
    argv = shlex.split(recipe.replace("$(BIN)", str(ROOT / ".venv" / "bin")))
    if "--out" in argv:
        argv[argv.index("--out") + 1] = str(out)
    return argv


def drill_argv(out: Path, updates: int, *extra: str) -> list[str]:
    return [console_script("groundstation"), "drill", str(CASE), "--out", str(out), "--updates",
            str(updates), "--speedup", SPEEDUP, "--no-team-optimal", *extra]


def missing_updates(doc: dict) -> list[int]:
    """Updates of results.json for which no planner published a plan."""
    return [u["k"] for u in doc["updates"] if u["status"] == NO_PLAN]


def assert_missing_updates_reported(code: int, out: str, doc: dict) -> None:
    """The drill's contract for updates nobody played: exit 1 and a FAILURE naming them."""
    assert missing_updates(doc), doc["updates"]
    assert code == 1, out
    assert re.search(r"^FAILURE: .*no plan", out, re.M), out
    assert any("no plan" in f for f in doc["failures"]), doc["failures"]


def descendants_alive(out: Path) -> list[str]:
    """Processes whose command line names this drill's output folder (its children)."""
    return processes_with(str(out), exclude=("pytest", "groundstation drill"))


class Drill:
    """A drill process started by a test; always stopped with its group."""

    def __init__(self, out: Path, updates: int, *extra: str, argv: list[str] | None = None) -> None:
        """``argv``: the whole command line instead of :func:`drill_argv`'s."""
        self.out = out
        argv = argv if argv is not None else drill_argv(out, updates, *extra)
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, start_new_session=True, text=True)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line)

    def wait_for_update(self, k: int, timeout: float = 90) -> None:
        """Block until the drill has sampled update ``k``."""
        deadline = time.monotonic() + timeout
        mark = f"update {k:>3}:"
        while not any(line.startswith(mark) for line in self.lines):
            assert self.proc.poll() is None, "".join(self.lines)
            assert time.monotonic() < deadline, "".join(self.lines)
            time.sleep(0.05)

    def children(self) -> dict[str, dict]:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            try:
                procs = json.loads((self.out / "processes.json").read_text())
                if all(p.get("pid") for p in procs):
                    return {p["name"]: p for p in procs}
            except (OSError, ValueError):
                pass
            time.sleep(0.2)
        raise AssertionError("drill never wrote processes.json")

    def wait(self, timeout: float = 180) -> tuple[int, str]:
        self.proc.wait(timeout=timeout)
        self._reader.join(timeout=10)
        return self.proc.returncode, "".join(self.lines)

    def results(self) -> dict:
        return json.loads((self.out / "results.json").read_text())

    def kill(self) -> None:
        """Stop the drill (SIGTERM lets it stop its children), then anything left of it."""
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(10)
        try:  # children left behind (the drill itself was killed): their groups, by pid
            procs = json.loads((self.out / "processes.json").read_text())
        except (OSError, ValueError):
            procs = []
        for p in procs:
            if p.get("pid"):
                try:
                    os.killpg(p["pid"], signal.SIGKILL)
                except (ProcessLookupError, PermissionError):
                    pass


