"""`groundstation drill`: start every process of a field-style drill, supervise, record, score."""

from __future__ import annotations

import json
import signal
import threading
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.live import Live
from rich.table import Table

from groundstation.drill.adversaries import (
    adversary_children,
    blamed_lines,
    predict,
    resolutions,
    score_attacks,
)
from groundstation.drill.blas import one_blas_thread
from groundstation.drill.children import (
    ADVERSARY_ROLE,
    INSIDER_ROLE,
    build_children,
    child_env,
    common_args,
    report_path,
)
from groundstation.drill.children import exe as _exe
from groundstation.drill.config import DrillConfig
from groundstation.drill.ready import (
    CLOCK_MARGIN_S,
    ClockBeacon,
    Readiness,
    ReadyBoard,
    fix_t0,
    ready_timeout_for,
    wait_ready,
)
from groundstation.drill.score import Scoreboard, drill_document, missing_plans
from groundstation.drill.security import drill_security, security_events
from groundstation.drill.supervise import Child, free_tcp_port, stop_all
from groundstation.drill.verdict import FAILED, Verdict, belief_divergence, drill_verdict
from groundstation.foxglove.hook import SceneFeed
from groundstation.mission import Mission, load_mission
from groundstation.model.game import planner_for, team_optimum
from groundstation.model.vocab import UpdateStatus
from groundstation.protocol import keys
from groundstation.protocol.clock import MissionClock
from groundstation.recording import McapRecorder
from groundstation.results import plots
from groundstation.results.document import write_results
from groundstation.simulate import compare_to_baseline, default_out, scenarios
from groundstation.transport.zenoh_link import open_session, subscribe


def _table(board: Scoreboard, k: int, t_s: float, children: list[Child]) -> Table:
    t = Table(title=f"{board.mission.name}: update {k}  mission t {t_s:6.1f} s", expand=False)
    for col in ("vehicle", "mode", "armed", "links", "healthy"):
        t.add_column(col)
    for v, mode, armed, links, ok in board.vehicle_rows():
        t.add_row(v, mode, armed, str(links), "yes" if ok else "[red]LOST[/red]")
    t.caption = (f"TRUE lambda2 {board.lambda2_truth():.4f}   BELIEVED lambda2 "
                 f"{board.lambda2_believed():.4f}   processes: "
                 + ", ".join(f"{c.name}{'' if c.poll() is None else ' (exited)'}" for c in children))
    return t


class Drill:
    """One drill run; :meth:`run` returns the exit code."""

    def __init__(self, cfg: DrillConfig, mission: Mission | None = None,
                 out: Path | None = None) -> None:
        self.cfg = cfg
        self.mission = mission or load_mission(cfg.mission_path)
        self.out = out or cfg.out_dir or default_out(self.mission)
        self.out.mkdir(parents=True, exist_ok=True)
        self.console = Console(highlight=False, soft_wrap=True)
        self.stop = threading.Event()
        self.events: list[str] = []
        self.late: list[str] = []  # teams whose planner was not publishing at mission time 0
        self.t0_wall: float | None = None  # fixed once every child is ready
        self.ready_s: dict[str, float] = {}  # wall s from launch until each child was ready

    def event(self, text: str, t_s: float) -> None:
        line = f"[t {t_s:7.1f} s] {text}"
        self.events.append(line)
        self.console.print(line)

    def run(self) -> int:
        m, cfg = self.mission, self.cfg
        updates = cfg.updates or m.game.updates
        one_blas_thread()
        security = drill_security(cfg.security_dir, cfg.insecure, self.out)
        self.security_dir = security.dir
        hub = security.hub(free_tcp_port())
        session = open_session([hub], None, security=security.session(m))
        board = Scoreboard(m)
        subs = [subscribe(session, keys.sim_channel(keys.TRUTH), board.on_truth),
                subscribe(session, keys.ALL_PICTURE, board.picture.on_sample),
                subscribe(session, keys.sim_channel(keys.ADVERSARY), board.adversary.on_sample),
                subscribe(session, keys.sim_channel(keys.GNSS), board.signals.on_gnss),
                subscribe(session, keys.sim_channel(keys.JAM), board.signals.on_jam)]
        ready = ReadyBoard(session)
        # drill.mcap records the Zenoh traffic once the children are on the drill's clock
        recorder = McapRecorder(self.out / "drill.mcap", None)
        try:  # the Foxglove scene: recorded in drill.mcap, served live with --foxglove
            scene = SceneFeed(m, session, recorder, cfg.foxglove, f"groundstation drill {m.name}",
                              (keys.ALL_PICTURE, f"{keys.SIM}/**"), say=self.console.print)
        except OSError:
            recorder.close()
            ready.close()
            session.close()
            raise
        event = self.event  # process events also go to the scene's /log
        self.event = lambda text, t_s: (event(text, t_s), scene.log(  # type: ignore[method-assign]
            f"[t {t_s:7.1f} s] {text}", "error" if "exited with code" in text else "warning"))
        children = build_children(m, cfg, self.out, hub, updates, security)
        role = INSIDER_ROLE if cfg.insider else ADVERSARY_ROLE
        adversaries = adversary_children(m, _exe, [*common_args(cfg, hub, role, security),
                                                   *(["--insider"] if cfg.insider else [])],
                                         self.out / "logs", self.cfg.spoof_strategy)
        for c in adversaries:
            c.ready_key = keys.ready_key(role, c.name)  # its --name
            c.report = report_path(self.out, c.name)
            c.argv += ["--report", str(c.report)]
        children += adversaries
        old = {s: signal.signal(s, lambda *_: self.stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
        samples: list[dict] = []
        failures: list[str] = []
        beacon = None
        launched = time.time()
        wall0 = time.monotonic()
        try:
            for c in children:
                c.start(child_env())
            self.console.print(f"drill {m.name}: {len(children)} processes, speedup {cfg.speedup}, "
                               f"{updates} updates, output {self.out}/")
            scene.log(f"drill {m.name}: started " + ", ".join(c.name for c in children))
            self._write_processes(children)
            got = wait_ready(children, ready, ready_timeout_for(len(m.vehicle_ids),
                                                                cfg.ready_timeout_s),
                             self.stop, wall0)
            if got.failure is not None or got.interrupted:
                return self._not_ready(got)
            # Unix time of mission time 0: the key from log stamps to the mission
            self.t0_wall, self.ready_s = fix_t0(time.time(), launched, cfg.warmup_s), got.ready_s
            beacon = ClockBeacon(session, self.t0_wall, cfg.speedup)
            beacon.tick()
            clock = MissionClock(cfg.speedup, self.t0_wall)
            self.console.print(
                f"drill {m.name}: every process ready in {max(got.ready_s.values()):.1f} s ("
                + ", ".join(f"{n} {s:.1f} s" for n, s in got.ready_s.items())
                + f"); mission time 0 in {self.t0_wall - time.time():.1f} s")
            live = Live(console=self.console, refresh_per_second=4, transient=True) \
                if (cfg.live if cfg.live is not None else self.console.is_terminal) else None
            if live:
                live.start()
            try:
                slot = m.game.slot_s
                k_next, alerts_shown = 1, 0
                checked_ready = recording = False
                while not self.stop.is_set() and k_next <= updates:
                    now = clock.now_s()
                    beacon.tick()
                    if not recording and now >= -CLOCK_MARGIN_S / 2 * cfg.speedup:
                        recorder.listen(session)  # halfway to t0: every child has adopted it
                        recording = True
                    self._supervise(children, failures, now)
                    if not checked_ready and now >= 0.0:
                        checked_ready = True
                        self._check_ready(board, now)
                    alerts_shown = self._show_alerts(board, alerts_shown, now)
                    if now >= k_next * slot - 0.02 * slot:  # just before the next slot starts
                        samples.append(board.sample(k_next))
                        scene.log(f"update {k_next}: TRUE lambda2 {samples[-1]['lambda2_truth']:.4f}"
                                  f" BELIEVED {samples[-1]['lambda2_believed']:.4f}")
                        if not live:
                            s = samples[-1]
                            self.console.print(f"update {k_next:>3}: TRUE lambda2 "
                                               f"{s['lambda2_truth']:.4f}  BELIEVED "
                                               f"{s['lambda2_believed']:.4f}")
                        k_next += 1
                    if live:
                        live.update(_table(board, k_next, now, children))
                    self.stop.wait(min(0.05, slot / cfg.speedup / 10))
            finally:
                if live:
                    live.stop()
            # planners finish on their own after the last update (not after Ctrl-C: stopped)
            deadline = time.monotonic() + (0.0 if self.stop.is_set() else 10.0)
            while time.monotonic() < deadline and any(
                    c.poll() is None for c in children if c.name.endswith("planner")):
                time.sleep(0.1)
            self._supervise(children, failures, clock.now_s(), restart=False)
        finally:
            stop_all(children)
            for s, h in old.items():
                signal.signal(s, h)
            scene.log(f"drill {m.name}: processes stopped")
            scene.close()
            recorder.close()
            if beacon is not None:
                beacon.close()
            ready.close()
            for s in subs:
                s.undeclare()
            session.close()
        wall_s = time.monotonic() - wall0
        return self._finish(children, samples, failures, board, wall_s, updates)

    def _not_ready(self, got: Readiness) -> int:
        """A child not ready (or Ctrl-C first): one line, the verdict; the caller stops all."""
        why = "interrupted before every process was ready" if got.interrupted else got.failure
        self.console.print(Verdict(FAILED, (str(why),)).line(self.mission.name))
        return 130 if got.interrupted else 1

    def _show_alerts(self, board: Scoreboard, shown: int, now: float) -> int:
        """Print the planners' alerts that arrived since the last call; returns how many were."""
        alerts = board.picture.alert_log()
        for a in alerts[shown:]:
            self.event(f"ALERT {a.team} planner {'raised' if a.active else 'cleared'} {a.kind} on "
                       f"{'-'.join(a.targets)} (update {a.k}): {a.text}", now)
        return len(alerts)

    def _check_ready(self, board: Scoreboard, now: float) -> None:
        """At mission time 0 every planner should be publishing its team's tracks."""
        teams = set(board.picture.snapshot()[1])
        for t in self.mission.teams:
            if t.name not in teams:
                self.late.append(t.name)
                self.event(f"WARNING: {t.name} planner not ready at mission time 0: it will join "
                           "late (machine busy? raise --warmup)", now)

    def _write_processes(self, children: list[Child]) -> None:
        """processes.json: name, pid, argv and log of every child (for operators and tests)."""
        (self.out / "processes.json").write_text(json.dumps(
            [{"name": c.name, "pid": c.pid, "argv": c.argv, "log": str(c.log),
              "restarts": c.restarts} for c in children], indent=1))

    def _supervise(self, children: list[Child], failures: list[str], now: float,
                   restart: bool = True) -> None:
        """Restart a crashed planner (``restart``) or record the exit as a failure."""
        for c in children:
            code = c.poll()
            if code is None or c.done:
                continue
            if code == 0 and c.finishes:
                c.done = True
                continue
            c.exits.append((now, code))
            if restart and c.restartable and c.restarts < c.max_restarts:
                c.restarts += 1
                self.event(f"{c.name} exited with code {code}; restarting it "
                           f"({c.restarts}/{c.max_restarts})", now)
                c.start(child_env())
                self._write_processes(children)
            else:
                c.done = True
                msg = f"{c.name} exited with code {code} at mission t {now:.1f} s (log {c.log})"
                failures.append(msg)
                self.event(msg + ("; the drill plays on" if restart else ""), now)

    def _finish(self, children: list[Child], samples: list[dict], failures: list[str],
                board: Scoreboard, wall_s: float, updates: int) -> int:
        m = self.mission
        spec = m.game_spec()
        lam0 = spec.lambda2(spec.start_m)
        extra = {"wall_s": wall_s, "speedup": self.cfg.speedup, "t0_wall": self.t0_wall,
                 "ready_s": self.ready_s,
                 "c2": self.cfg.c2,
                 "signing": self.cfg.signing and self.cfg.c2 == "pymavlink",
                 "c2_loss": self.cfg.c2_loss, "seed": self.cfg.seed,
                 "security": str(self.security_dir) if self.security_dir else None,
                 "spoof_strategy": self.cfg.spoof_strategy, "failures": failures,
                 "events": self.events,
                 "processes": [{"name": c.name, "restarts": c.restarts, "exits": c.exits}
                               for c in children],
                 "interrupted": self.stop.is_set(),
                 "dropped_payloads": board.dropped + board.picture.dropped + board.adversary.dropped,
                 "refused_payloads": board.picture.refused}
        with board.picture.lock:
            plans = dict(board.picture.plans)
        exits = list(failures)
        missing = missing_plans(spec, [s["k"] for s in samples], plans)
        if missing:
            failures.append(f"updates {', '.join(map(str, missing))} got no plan "
                            f"({UpdateStatus.NO_PLAN}): {len(missing)} of {len(samples)} not played")
        optimum = None
        if samples and self.cfg.team_optimal and not failures and not m.attacks:
            optimum = team_optimum(planner_for(spec), spec, np.array(samples[-1]["positions"]))
        doc = drill_document(m, samples, lam0, spec.start_m, plans, extra, optimum)
        _, played = resolutions(spec.attacks, [s["attacks"] for s in samples])
        predicted, reference = predict(spec, doc, played) if played else ({}, None)
        doc.update(score_attacks(doc, played, board.picture.alert_log(), predicted, reference))
        doc["security"] = security_events(board, children)
        verdict = self._verdict(spec, samples, plans, exits, children, updates, doc)
        doc["verdict"], doc["verdict_reasons"] = verdict.verdict, list(verdict.reasons)
        if any("never planned" in r for r in verdict.reasons):
            doc["converged_at"] = doc["converged_at_strict"] = None  # no game was played
        write_results(self.out / "results.json", doc)
        if samples:
            plots.configuration_figure(doc, m.links, self.out / "fig2a_configuration.png")
            plots.lambda2_figure(doc, self.out / "fig2b_lambda2.png")
            plots.truth_belief_figure(doc, self.out / "truth_vs_belief.png")
        conv = doc["converged_at"]
        self.console.print(f"drill {m.name}: {len(samples)}/{updates} updates in {wall_s:.1f} s; "
                           f"TRUE lambda2 {lam0:.4f} -> {doc['final_lambda2']:.4f}; equilibrium "
                           f"at update {conv if conv is not None else 'not reached'}")
        for f in failures:
            self.console.print(f"FAILURE: {f}")
        self.console.print(f"results, plots, tlogs (in {m.teams[0].name}/), drill.mcap and logs in "
                           f"{self.out}/")
        self.console.print(verdict.line(m.name))
        if self.stop.is_set():
            return 130
        return verdict.exit_code

    def _verdict(self, spec, samples: list[dict], plans: dict, exits: list[str],
                 children: list[Child], updates: int, doc: dict) -> Verdict:
        """The drill's verdict (:func:`~groundstation.drill.verdict.drill_verdict`) from its
        samples, the plan records, the processes and the planners' PROBLEM lines, and from
        ``doc``: TRUE against BELIEVED, false alarms, security events."""
        played = [s["k"] for s in samples]
        slots: dict[str, list[int]] = {t.name: [] for t in self.mission.teams}
        for k in played:
            i = spec.playing_team(k)
            if i is not None:
                slots[spec.team_names[i]].append(k)
        planned: dict[str, list[int]] = {}
        stale: dict[str, list[int]] = {}
        lost: dict[str, list[str]] = {}
        for (team, k), r in sorted(plans.items()):
            planned.setdefault(team, []).append(k)
            if r.stale:
                stale.setdefault(team, []).append(k)
            lost.setdefault(team, []).extend(r.lost)
        problems = {}
        for c in children:
            if c.name.endswith("planner") and c.log.exists():
                lines = c.log.read_text(errors="replace").splitlines()
                problems[c.name] = [ln.split("PROBLEM: ", 1)[1] for ln in lines
                                    if "PROBLEM: " in ln]
        return drill_verdict(
            updates=updates, played=played, slots=slots, planned=planned, exits=exits,
            late=self.late, restarts={c.name: c.restarts for c in children}, stale=stale,
            lost=lost, problems=problems, interrupted=self.stop.is_set(),
            diverged=belief_divergence(doc.get("lambda2_truth") or [],
                                       doc.get("lambda2_believed") or [],
                                       doc.get("noise_floor") or 0.0),
            blamed=blamed_lines(doc), security=doc["security"])


def run(cfg: DrillConfig) -> int:
    """Run the drill, or one drill per scenario of ``--attack`` (``all``: no attack and each
    kind, into sub-folders, with comparison.json and Fig. 3); returns the exit code."""
    mission = load_mission(cfg.mission_path)
    runs = scenarios(mission, cfg.attack, cfg.updates, cfg.attack_start, cfg.attack_duration)
    out = cfg.out_dir or default_out(mission)
    if len(runs) == 1:
        return Drill(cfg, next(iter(runs.values())), out).run()
    codes, docs = [], {}
    for i, (name, m) in enumerate(runs.items()):
        run_dir = out if i == 0 else out / name
        code = Drill(cfg, m, run_dir).run()
        codes.append(code)
        if (run_dir / "results.json").exists():
            docs[name] = json.loads((run_dir / "results.json").read_text())
        if code == 130:
            return 130
    if "none" in docs and len(docs) > 1:
        write_results(out / "comparison.json", compare_to_baseline(docs))
        plots.attacks_figure(docs, out / "fig3_attacks.png",
                             f"{mission.name}: TRUE lambda_2 of drills under attack (Fig. 3)")
    return max(codes)
