"""`groundstation study` as a researcher runs it: a tiny study on the local pool, checked
against a direct count of its own table and against `groundstation simulate` replaying one
of its missions; Ctrl-C keeps what finished and --resume completes it; bad input is one line."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from proc_helpers import console_script, kill_group

pytestmark = [pytest.mark.integration, pytest.mark.timeout(300)]

#: One worker: the suite's other worker runs the drills, which need a core of their own.
TINY = ["--size", "3+3", "--missions", "4", "--seed", "5", "--updates", "12", "--workers", "1"]
Z95 = 1.959964


def default_sigint() -> None:
    """In the child: SIGINT at its default. A suite started in the background of a
    non-interactive shell inherits SIGINT ignored, and Python then keeps ignoring it, so
    the Ctrl-C under test would never arrive (the study is a terminal's foreground job)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def study(*argv: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([console_script("groundstation"), "study", *argv], capture_output=True,
                          text=True, timeout=timeout)


def group_members(pgid: int) -> list[int]:
    """Processes still in the process group ``pgid`` (a study's pool workers inherit it)."""
    out = []
    for pid in os.listdir("/proc"):
        if pid.isdigit():
            try:
                fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[2]) == pgid and fields[0] != "Z":
                out.append(int(pid))
    return out


def wilson(hits: int, n: int) -> tuple[float, float]:
    p, z2 = hits / n, Z95 ** 2
    c = (p + z2 / (2 * n)) / (1 + z2 / n)
    h = Z95 * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    return max(0.0, c - h), min(1.0, c + h)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("study") / "tiny"
    done = study(*TINY, "--out", str(out))
    assert done.returncode == 0, done.stdout + done.stderr
    return out, done.stdout


def test_a_tiny_study_tells_what_its_table_says(tiny):
    out, stdout = tiny
    doc = json.loads((out / "study.json").read_text())
    rows = pq.read_table(out / "study.parquet").to_pylist()
    assert doc["complete"] is True and doc["missions"] == 4
    # one row per mission and run: none, then gps, jam, dos each transient and persistent
    assert len(rows) == 4 * 7
    assert sorted({(r["attack"], r["mode"]) for r in rows}) == sorted(
        [("none", "none")] + [(k, m) for k in ("gps", "jam", "dos")
                              for m in ("transient", "persistent")])
    for mode in ("transient", "persistent"):
        worst: dict[str, int] = {"gps": 0, "jam": 0, "dos": 0}
        for m in range(4):
            loss = {r["attack"]: r["max_loss"] for r in rows
                    if r["mission"] == m and r["mode"] == mode}
            for k, v in loss.items():
                worst[k] += v >= max(loss.values()) - 1e-12
        ranked = doc["ranking"][mode]["max_loss"]
        for k, hits in worst.items():
            assert ranked[k]["hits"] == hits and ranked[k]["n"] == 4
            low, high = wilson(hits, 4)
            assert ranked[k]["low"] == pytest.approx(low, abs=1e-6)
            assert ranked[k]["high"] == pytest.approx(high, abs=1e-6)
    base = [r for r in rows if r["attack"] == "none"]
    poa = [r["final_lambda2"] / r["team_optimal_lambda2"] for r in base]
    assert doc["price_of_anarchy"]["mean"] == pytest.approx(sum(poa) / 4)
    assert all(0.5 < p <= 1.0 + 1e-6 for p in poa), poa  # an equilibrium, not above the optimum
    for r in rows:  # the untouched network: the game raised lambda_2 far above the start
        assert r["attack"] != "none" or r["final_lambda2"] > 3 * r["initial_lambda2"]
    assert {p.name for p in out.iterdir()} >= {"study.json", "study.parquet", "missions.jsonl",
                                               "study_config.json", "missions", "ranking.png",
                                               "losses.png", "lambda2.png"}
    assert "hurts most" in stdout and "paper: DoS hurts most" in stdout
    speed = doc["throughput"]  # one worker played the 4 missions, each timed by its CPU
    assert speed["missions_played"] == 4 and speed["workers"] == 1
    assert speed["missions_timed"] == 4 and 0 < speed["cpu_s_per_mission"] < doc["wall_s"]
    assert "per core" in stdout


def test_simulate_replays_a_study_mission_to_the_same_numbers(tiny, tmp_path):
    out, _ = tiny
    rows = pq.read_table(out / "study.parquet").to_pylist()
    name = rows[0]["name"]
    mission = out / "missions" / f"{name}.toml"
    for attack, mode, extra in (("none", "none", []),
                                ("dos", "transient", ["--attack-start", "6",
                                                      "--attack-duration", "2"])):
        res = subprocess.run([console_script("groundstation"), "simulate", str(mission),
                              "--attack", attack, "--updates", "12", "--no-team-optimal",
                              "--quiet", "--out", str(tmp_path / attack), *extra],
                             capture_output=True, text=True, timeout=120)
        assert res.returncode == 0, res.stderr
        played = json.loads((tmp_path / attack / "results.json").read_text())
        (row,) = [r for r in rows if r["name"] == name and r["attack"] == attack
                  and r["mode"] == mode]
        # the same game to the interior-point solver's accuracy (the study's workers run one
        # BLAS thread, simulate several: sums in another order move an SDP's optimum ~1e-5)
        assert [u["lambda2"] for u in played["updates"]] == pytest.approx(row["lambda2"],
                                                                          rel=1e-3)


def test_ctrl_c_keeps_the_finished_missions_and_resume_completes_them(tmp_path):
    out = tmp_path / "cut"
    argv = [console_script("groundstation"), "study", "--size", "3+3", "--missions", "6",
            "--seed", "9", "--updates", "12", "--workers", "1", "--attacks", "dos",
            "--no-team-optimal", "--out", str(out)]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            preexec_fn=default_sigint,  # a terminal's Ctrl-C is not ignored
                            start_new_session=True)
    try:
        sink = out / "missions.jsonl"
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline and not (
                sink.exists() and sink.read_text().count("\n") >= 2):
            assert proc.poll() is None, proc.stdout.read()
            time.sleep(0.2)
        os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C reaches the whole foreground group
        text, _ = proc.communicate(timeout=60)
    finally:
        kill_group(proc)
    assert proc.returncode == 130, text
    assert f"--resume {out}" in text
    deadline = time.monotonic() + 20
    while group_members(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert group_members(proc.pid) == []  # no pool worker left behind
    kept = [json.loads(line)["index"] for line in (out / "missions.jsonl").read_text().splitlines()]
    part = json.loads((out / "study.json").read_text())
    assert part["complete"] is False and 2 <= part["missions"] == len(kept) < 6
    again = study("--resume", str(out), "--workers", "1")
    assert again.returncode == 0, again.stdout + again.stderr
    assert f"{len(kept)} finished" in again.stdout
    final = [json.loads(line)["index"] for line in (out / "missions.jsonl").read_text().splitlines()]
    assert sorted(final) == list(range(6)) and final[:len(kept)] == kept  # each mission once
    doc = json.loads((out / "study.json").read_text())
    assert doc["complete"] is True and doc["missions"] == 6


@pytest.mark.parametrize("argv,needle", [
    (["--size", "6x6"], "--size"),
    (["--missions", "0"], "--missions"),
    (["--attacks", "gps,emp"], "--attacks"),
    (["--links", "same_team=1,2"], "--links"),
    (["--workers", "0"], "--workers"),
    (["--resume", "/nonexistent/study"], "not a study folder"),
])
def test_bad_input_is_one_line_exit_2(argv, needle, tmp_path):
    res = study(*argv, "--out", str(tmp_path / "x"), timeout=60)
    assert res.returncode == 2, res.stdout + res.stderr
    assert needle in res.stderr and res.stderr.count("\n") == 1, res.stderr
    assert "Traceback" not in res.stderr
