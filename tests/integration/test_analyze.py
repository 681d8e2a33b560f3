"""`groundstation analyze` as an operator runs it the morning after: on a drill's run folder
with a jammed link, a flooded robot and a drag spoof, on damaged logs, and on bad input.

One attacked drill (conftest.attack_sequence: the case study with three attacks once the
network has formed, shared with the detection tests) is read; its adversary processes report on
``sim/adversary/*``, which drill.mcap records: the events of the analysis are compared
with those reports, an independent record of what happened and when.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from drill_helpers import SEQUENCE, SEQUENCE_SPEEDUP, SEQUENCE_UPDATES
from proc_helpers import console_script

from groundstation.analyze.events import EVENT_KINDS

#: A drill is five or more processes on 2 cores: the tests that run one (marked, not the
#: module) share one xdist worker, one drill at a time.
pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]
CASE = ROOT / "missions" / "paper_case_study.toml"
SPEEDUP = float(SEQUENCE_SPEEDUP)
UPDATES = SEQUENCE_UPDATES
STEP_S = 0.5  # the default 2 Hz grid
#: A UAV sends its neighbour table twice per wall second: up to 0.5 x speedup mission s.
UAV_TABLE_S = 0.5 * SPEEDUP
#: A UGV's table rides on its state, 10 Hz mission.
UGV_TABLE_S = 0.1
#: A neighbour stays in a table until its last beacon (5 Hz) is 1 mission s old, so a silenced
#: radio empties the tables that far after the attack begins, plus one beacon period.
FADE_S = 1.0 + 0.2


def lag_s(vehicles) -> float:
    """Latest stamp after an attack's start at which its event is still on time: the fade of
    the tables, the slowest table among ``vehicles`` and one grid step."""
    table = UAV_TABLE_S if any(v.startswith("uav") for v in vehicles) else UGV_TABLE_S
    return FADE_S + table + STEP_S


def analyze(*argv: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([console_script("groundstation"), "analyze", *argv],
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT)


@pytest.fixture(scope="module")
def attacked(attack_sequence, tmp_path_factory):
    """The attack sequence's run folder (conftest.attack_sequence) and its analysis."""
    base = tmp_path_factory.mktemp("analyze")
    run = attack_sequence.out
    # the drag spoof of the last updates may leave the victim's team believing another
    # network than the true one at the end: the verdict then says so (and only that)
    verdict = json.loads((run / "results.json").read_text())["verdict_reasons"]
    assert attack_sequence.code == (1 if verdict else 0), attack_sequence.text
    assert all(r.startswith("TRUE and BELIEVED lambda_2 disagree") for r in verdict), verdict
    done = analyze(str(run), "--out", str(base / "analysis"), "--csv")
    assert done.returncode == 0, done.stdout + done.stderr
    results = json.loads((run / "results.json").read_text())
    doc = json.loads((base / "analysis" / "analysis.json").read_text())
    return {"run": run, "out": base / "analysis", "results": results, "doc": doc,
            "stdout": done.stdout}


def started(doc: dict, targets: list[str]) -> float:
    """When the adversary reported the attack on ``targets`` active (from the MCAP)."""
    return next(e["t_s"] for e in doc["events"] if e["kind"] == "adversary"
                and sorted(e["vehicles"]) == sorted(targets) and "started" in e["detail"])


def first(doc: dict, kind: str, targets: list[str], after: float) -> float | None:
    return next((e["t_s"] for e in doc["events"] if e["kind"] == kind
                 and sorted(e["vehicles"]) == sorted(targets) and e["t_s"] >= after), None)


def lam_at(doc: dict, key: str, k: int) -> float:
    """``doc[key]`` at the end of update ``k`` (mission time 2k s, just before)."""
    t = np.array(doc["t_s"])
    i = int(np.argmin(np.abs(t - (2.0 * k - 0.1))))
    return float(doc[key][i])


def attack(results: dict, kind: str) -> dict:
    return next(a for a in results["attacks"] if a["kind"] == kind)


@pytest.mark.xdist_group("drills")
def test_the_run_folder_gives_the_documented_document_tables_figures_and_report(attacked):
    doc, out = attacked["doc"], attacked["out"]
    assert doc["time_base"] == "mission"
    assert doc["vehicles"] == attacked["results"]["vehicles"]  # every vehicle, mission order
    n = len(doc["t_s"])
    assert n > 2 * UPDATES * 2.0  # 2 Hz over the mission (and the warm-up before it)
    for key in ("lambda2_positions", "lambda2_measured", "lambda2_gap"):
        assert len(doc[key]) == n
    assert {e["kind"] for e in doc["events"]} <= set(EVENT_KINDS)
    assert all(a["t_s"] <= b["t_s"] for a, b in zip(doc["events"], doc["events"][1:], strict=False))
    # before any attack the analysis' lambda_2 from positions follows the drill's own
    # BELIEVED lambda_2 (both from the vehicles' reports and the same law)
    k = 7
    assert lam_at(doc, "lambda2_positions", k) == pytest.approx(
        attacked["results"]["lambda2_believed"][k - 1], rel=0.25)
    tracks = pq.read_table(out / "tracks.parquet")
    assert set(tracks.column("vehicle_id").to_pylist()) == set(doc["vehicles"])
    assert tracks.num_rows == n * 12
    links = pq.read_table(out / "links.parquet")
    assert links.num_rows > 0 and set(links.column_names) == {"t_s", "rx", "tx", "quality"}
    assert (out / "tracks.csv").read_text().startswith('"t_s"')
    report = (out / "report.md").read_text()
    for name in doc["files"]["figures"]:
        assert (out / name).stat().st_size > 5000 and f"]({name})" in report
    assert "## Events" in report and "## Planners" in report
    assert len(doc["plans"]) == UPDATES and doc["truth"] is not None


@pytest.mark.xdist_group("drills")
def test_the_jammed_link_and_the_flooded_robot_are_events_when_the_adversary_struck(attacked):
    doc, res = attacked["doc"], attacked["results"]
    jam = attack(res, "jam")["target"]
    t_jam = started(doc, jam)
    lost = first(doc, "link_lost", jam, t_jam - STEP_S)
    assert lost is not None and lost - t_jam <= lag_s(jam), (t_jam, doc["events"])
    back = first(doc, "link_back", jam, lost)
    jammed = next(n for kind, _, n in SEQUENCE if kind == "jam")  # updates
    assert back is not None and back - lost >= (jammed - 0.5) * 2.0, (lost, back)
    dos = attack(res, "dos")["target"]
    t_dos = started(doc, [dos])
    iso = first(doc, "node_isolated", [dos], t_dos - STEP_S)
    # isolated once the tables of all its neighbours have faded, the UAVs' among them
    assert iso is not None and iso - t_dos <= lag_s([dos, "uav"]), (t_dos, doc["events"])
    assert first(doc, "node_back", [dos], iso) is not None
    # once isolated, the robot is one event, not a bundle of lost links (before, while the
    # tables fade at their own rates, a silent link of it is a lost link, truly)
    assert not any(e["kind"] == "link_lost" and dos in e["vehicles"]
                   and iso <= e["t_s"] <= t_dos + 4.0 for e in doc["events"])


@pytest.mark.xdist_group("drills")
def test_the_drag_spoof_shows_as_the_victim_disagreeing_with_its_radios(attacked):
    doc, res = attacked["doc"], attacked["results"]
    victim = attack(res, "gps")["target"]
    t_gps = started(doc, [victim])
    seen = first(doc, "spoof_suspected", [victim], t_gps)
    assert seen is not None and seen <= t_gps + 3 * 2.0, (t_gps, doc["events"])
    flagged = {e["vehicles"][0] for e in doc["events"] if e["kind"] == "spoof_suspected"}
    assert flagged == {victim}, doc["events"]  # never an honest neighbour
    rms = doc["truth"]["rms_error_m"]
    assert rms[victim] > max(v for k, v in rms.items() if k != victim)  # dragged off its fix
    # the radios tell the truth while the fix lies: the measured lambda_2 follows the TRUE
    # one (where the drag took the body, which may be better or worse connected than planned)
    # The tables in force describe some instant of the last table period (a UAV's: up to
    # UAV_TABLE_S old) while the drag moves the body 0.5 m/s: the measured value is held to
    # the TRUE one over that window, within the 30% the radio noise allows.
    end = UPDATES
    t = np.array(doc["t_s"])
    t_end = 2.0 * end - 0.1
    lam = np.array(doc["truth"]["lambda2_truth"], dtype=float)
    window = lam[(t >= t_end - UAV_TABLE_S - STEP_S) & (t <= t_end + STEP_S)]
    measured = lam_at(doc, "lambda2_measured", end)
    assert 0.7 * window.min() <= measured <= 1.3 * window.max(), (measured, window)


def record_start_after(tlog: bytes, offset: int) -> int:
    """Where the first .tlog record at or after ``offset`` starts: records are an 8-byte
    timestamp and a MAVLink frame (v2: 0xFD, payload length, incompat flags (1: signed, 13
    bytes more), 12 bytes of header and checksum; v1: 0xFE, length, 8 bytes)."""
    at = 0
    while at < offset:
        magic, length = tlog[at + 8], tlog[at + 9]
        if magic == 0xFD:
            at += 8 + 12 + length + (13 if tlog[at + 10] & 1 else 0)
        else:
            assert magic == 0xFE, (at, magic)
            at += 8 + 8 + length
    return at


@pytest.mark.xdist_group("drills")
def test_damaged_logs_are_read_up_to_the_damage(attacked, tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    src = attacked["run"]
    (run / "results.json").write_bytes((src / "results.json").read_bytes())
    (run / "uav").mkdir()
    tlog = (src / "uav" / "uav1.tlog").read_bytes()
    cut = record_start_after(tlog, len(tlog) * 2 // 3) + 8 + 5  # 5 bytes into a MAVLink frame
    (run / "uav" / "uav1.tlog").write_bytes(tlog[:cut])  # cut in a record
    mcap = bytearray((src / "drill.mcap").read_bytes())
    mid = len(mcap) // 2
    mcap[mid:mid + 64] = bytes(64)  # 64 bytes zeroed in the middle
    (run / "drill.mcap").write_bytes(bytes(mcap))
    done = analyze(str(run), "--out", str(tmp_path / "a"))
    assert done.returncode == 0, done.stdout + done.stderr
    doc = json.loads((tmp_path / "a" / "analysis.json").read_text())
    damaged = {Path(d["source"]).name for d in doc["damage"]}
    assert damaged == {"uav1.tlog", "drill.mcap"}, doc["damage"]
    assert "uav1" in doc["vehicles"] and doc["summary"]["uav1"]["samples"] > 0
    assert "damaged" in done.stdout and "## Damaged logs" in (tmp_path / "a" / "report.md").read_text()


@pytest.mark.parametrize(("argv", "needle"), [
    (["/nonexistent/run"], "/nonexistent/run: no such file or folder"),
    (["README.md"], "README.md: not a run folder, .tlog or .mcap file"),
    (["missions"], "missions: no .tlog or drill.mcap in this folder"),
    (["x.tlog", "--links", "same_team=3,1,5"], "--links"),
    (["x.tlog", "--links", "same_team=1,3,0"], "ALPHA must be > 0, got 0.0"),
    (["x.tlog", "--origin", "91,0,0"], "--origin out of range"),
    (["x.tlog", "--rate", "0"], "--rate must be a finite number in (0, 100] (Hz)"),
])
def test_bad_input_is_one_line_and_exit_2(argv, needle, tmp_path):
    (tmp_path / "x.tlog").write_bytes(b"")
    argv = [str(tmp_path / a) if a == "x.tlog" else a for a in argv]
    done = analyze(*argv)
    assert done.returncode == 2, done.stdout + done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], done.stderr


@pytest.mark.xdist_group("drills")
def test_a_run_folder_without_t0_wall_is_refused_with_what_to_do(attacked, tmp_path):
    run = tmp_path / "old"
    (run / "uav").mkdir(parents=True)
    doc = dict(attacked["results"])
    del doc["t0_wall"]  # a drill older than the t0_wall field
    (run / "results.json").write_text(json.dumps(doc))
    (run / "uav" / "uav1.tlog").write_bytes((attacked["run"] / "uav" / "uav1.tlog").read_bytes())
    (run / "drill.mcap").write_bytes((attacked["run"] / "drill.mcap").read_bytes())
    done = analyze(str(run), "--out", str(tmp_path / "a"))
    assert done.returncode == 2, done.stdout + done.stderr
    assert "no t0_wall joins them" in done.stderr and "separately" in done.stderr
    alone = analyze(str(run / "drill.mcap"), "--mission", str(CASE), "--out", str(tmp_path / "b"))
    assert alone.returncode == 0, alone.stdout + alone.stderr
