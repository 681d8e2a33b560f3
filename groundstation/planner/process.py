"""`groundstation plan`: one operator's planner process, playing its team's slots for real."""

from __future__ import annotations

import json
import logging
import math
import re
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from groundstation.believed import Observed, PictureFeed, alerted
from groundstation.mission import Mission
from groundstation.model.game import planner_for
from groundstation.model.silence_detection import silent_weight
from groundstation.planner.alerts import alert_message
from groundstation.planner.config import PlanConfig
from groundstation.planner.defence import Watch, defend, detect_attacks, in_fix_frame, own_spoofs
from groundstation.planner.plausible import Bounds
from groundstation.planner.untrusted import Untrusted
from groundstation.protocol import keys, picture
from groundstation.protocol.clock import MissionClock
from groundstation.protocol.payload import encode
from groundstation.protocol.vocab import Mode
from groundstation.transport.team_link import TeamLink, Track
from groundstation.transport.zenoh_link import subscribe

if TYPE_CHECKING:
    from groundstation.planner.alerts import Finding
    from groundstation.planner.defence import Detector
    from groundstation.transport.drill_link import DrillLink

log = logging.getLogger(__name__)
#: Share of a slot's wall time a first-order response may climb for (then: its best iterate).
PLAN_BUDGET_SHARE = 0.3
STREAM_HZ = 5.0  # setpoints and picture, per mission second
#: Re-engage (arm, OFFBOARD) a vehicle out of OFFBOARD this often, mission s (<= 0.5 wall s).
ENGAGE_S = 0.5
#: A vehicle slower than this (m/s) is at rest: its GNSS fixes are averaged over the last
#: FILTER_S mission s (chasing 2 cm RTK noise moves the game to another equilibrium).
REST_M_S = 0.05
FILTER_S = 1.5
#: Scans for attacks between the slots, per mission second and at most per wall second; at
#: most SCAN_MAX_SHARE of wall time by their CPU cost: the stream and the plan come first.
SCAN_HZ = 4.0
SCAN_MAX_WALL_HZ = 20.0
SCAN_MAX_SHARE = 0.25
#: A slot's plan scans its own snapshot only while a scan is this cheap (CPU s; 6 + 6: 1.3 ms,
#: 25 + 25: 3.5 ms); a dearer one defends against the streamer's latest scan instead.
INLINE_SCAN_MAX_S = 0.01
#: A problem whose text only counts up is said again at most this often (wall s).
PROBLEM_REPEAT_S = 10.0


class PlannerProcess:
    """The planner's loop; I/O comes in through ``link`` and ``session`` (both injected).

    ``detector`` finds spoofing, jamming and flooding in the observed network (default
    :func:`groundstation.planner.defence.detect_attacks`), also between the slots, so that what
    lasts is raised before the next plan. ``cpu`` times the scans (their thread's CPU s).
    ``drill`` (started by a drill, ``--t0-from-drill``): the planner announces itself ready
    once every own vehicle is heard and plays on the drill's clock (:meth:`join_drill`).
    """

    def __init__(self, mission: Mission, cfg: PlanConfig, link: TeamLink, session,
                 clock: MissionClock, wall: Callable[[], float] = time.monotonic,
                 say: Callable[[str], None] = print, detector: Detector | None = None,
                 cpu: Callable[[], float] = time.thread_time,
                 drill: DrillLink | None = None) -> None:
        self.mission, self.cfg, self.link, self.session = mission, cfg, link, session
        self.drill = drill
        self.clock_pending = drill is not None  # until the drill's clock is adopted
        self.clock, self.wall, self.say, self.cpu = clock, wall, say, cpu
        self.detector = detector or detect_attacks
        radio = getattr(mission, "radio", None)
        self.quality_noise = float(getattr(radio, "quality_noise", 0.02))
        self.spoofed: dict[str, tuple[float, float, float]] = {}  # own, frozen: radio estimate
        self.shift: dict[str, tuple[float, float, float]] = {}  # own, team spoofed: its offset
        self.team = mission.team(cfg.team)
        self.own = self.team.vehicle_ids
        self.spec = mission.game_spec()
        self.planner = planner_for(self.spec, PLAN_BUDGET_SHARE * mission.game.slot_s / self.clock.speedup)
        self.watch = Watch(self.spec, self.detector, self.quality_noise, self.clock.speedup)
        self.targets: dict[str, tuple[float, float, float]] = {}
        self.lock = threading.Lock()
        self.picture = PictureFeed(wall, ignore_team=cfg.team, box=mission.box())
        self.stop = threading.Event()
        self.reported: set[str] = set()
        self.implausible = 0  # tracks refused or cleaned; a fix no position or a jump: untrusted
        self.untrusted = Untrusted(Bounds.of(mission, cfg.team), self.team.max_accel_m_s2, self.clock.speedup)
        self.raised_at: dict[tuple, int] = {}  # alert key -> the update it was raised for
        self._problem_said: dict[str, float] = {}  # problem text, digits masked -> wall s
        self.records: list[dict] = []
        self.history: dict[str, deque] = {v: deque() for v in self.own}
        self.scan_wall_s: float | None = None  # CPU s of the latest scan (not inflated by load)
        self.scan_took_s = 0.0  # wall s the latest scan took (inflated by load: GIL, CPU)
        self.planning = threading.Event()  # set while a slot's plan is being made
        self._subs = [subscribe(session, keys.ALL_PICTURE, self.picture.on_sample,
                                remote_only=True)]
        self._pub_plan = session.declare_publisher(keys.plan_key(cfg.team))
        self._pub_alert = session.declare_publisher(keys.alert_key(cfg.team))
        self._pub_track = {v: session.declare_publisher(keys.track_key(cfg.team, v))
                           for v in self.own}

    # -- inputs ---------------------------------------------------------------------
    def _own_tracks(self) -> dict[str, Track]:
        """The link's believable tracks (planner.untrusted); each refusal counted, said once."""
        tracks, refused = self.untrusted.screen(self.link.tracks(), self.clock.now_s())
        self.implausible += len(refused)
        list(map(self._problem, refused))
        return tracks

    def _alive(self, tr: Track | None) -> bool:
        return tr is not None and self.wall() - tr.received_s <= self.cfg.stale_s

    def _estimate(self, v: str, tr: Track) -> tuple[float, float, float]:
        """Position estimate of own vehicle ``v``: the mean fix while at rest, else the latest."""
        h = self.history[v]
        with self.lock:
            if float(np.linalg.norm(tr.velocity_enu_m_s)) > REST_M_S:
                h.clear()
                return tuple(tr.position_enu_m)
            if not h or h[-1][0] != tr.received_s:
                h.append((tr.received_s, tuple(tr.position_enu_m)))
            horizon = FILTER_S / self.clock.speedup
            while h and h[-1][0] - h[0][0] > horizon:
                h.popleft()
            return tuple(float(c) for c in np.mean([p for _, p in h], axis=0))

    def observe(self) -> tuple[dict[str, Observed], list[str], list[str], dict[str, Track]]:
        """Snapshot: observations of every vehicle, own lost ids, stale teams, own tracks."""
        tracks = self._own_tracks()
        obs: dict[str, Observed] = {}
        lost = []
        for v in self.own:
            tr = tracks.get(v)
            if tr is None:
                lost.append(v)
                continue
            alive = self._alive(tr)
            if not alive:
                lost.append(v)
            age_s = (self.wall() - tr.received_s) * self.clock.speedup
            obs[v] = Observed(self._estimate(v, tr), dict(tr.neighbours), alive, age_s, tr.velocity_enu_m_s)
        others, seen = self.picture.snapshot()
        stale = [t.name for t in self.mission.teams if t.name != self.cfg.team
                 and self.wall() - seen.get(t.name, -1e9) > self.cfg.stale_s]
        for v, (p, arrived) in others.items():
            age_s = p.age_s + (self.wall() - arrived) * self.clock.speedup
            obs[v] = Observed(p.position_enu_m, p.neighbours, p.healthy, age_s)
        return obs, lost, stale, tracks

    # -- outputs --------------------------------------------------------------------
    def _stream_once(self, t_s: float, tracks: dict[str, Track], lost: list[str]) -> None:
        with self.lock:
            targets, spoofed, shift = dict(self.targets), dict(self.spoofed), dict(self.shift)
        for v, target in targets.items():  # a lost or spoofed vehicle gets none
            if v not in lost and v not in spoofed:
                self.link.send_setpoint(v, in_fix_frame(target, shift.get(v)))
        for v in self.own:
            tr = tracks.get(v)
            if tr is None:
                continue
            age = (self.wall() - tr.received_s) * self.clock.speedup
            where = spoofed[v] if v in spoofed else in_fix_frame(self._estimate(v, tr), shift.get(v), -1.0)
            msg = picture.PictureTrack(self.cfg.team, v, t_s, where,
                                       dict(tr.neighbours), tr.mode, tr.armed, v not in lost, age)
            self._pub_track[v].put(encode(msg))

    def _streamer(self) -> None:
        period_wall = 1.0 / (STREAM_HZ * self.clock.speedup)
        last_engage = last_scan = 0.0
        engage_wall = min(0.5, ENGAGE_S / self.clock.speedup)
        scan_wall = max(1.0 / (SCAN_HZ * self.clock.speedup), 1.0 / SCAN_MAX_WALL_HZ)
        scan_gap = scan_wall
        slot = self.mission.game.slot_s
        while not self.stop.is_set():
            obs, lost, _, tracks = self.observe()
            # the watch starts with the game (no attack before update 1): before it, tables
            # and the other team's picture are still filling, and an unheard link is no attack
            if (not self.clock_pending and self.clock.now_s() >= 0.0
                    and self.wall() - last_scan >= scan_gap
                    and not self._plan_near()):  # for the next plan
                last_scan = self.wall()
                try:
                    self.detect(int(np.floor(self.clock.now_s() / slot)) + 2, obs)
                except Exception as exc:  # noqa: BLE001 - the setpoint stream must go on
                    self._problem(f"attack detection failed: {type(exc).__name__}: {exc}")
                scan_gap = max(scan_wall, (self.scan_wall_s or 0.0) / SCAN_MAX_SHARE)
            for v in self.own:  # hold where it is until the first plan: offboard needs setpoints
                tr = tracks.get(v)
                with self.lock:
                    if tr is not None and v not in self.spoofed:
                        self.targets.setdefault(v, tuple(tr.position_enu_m))
            self._stream_once(self.clock.now_s(), tracks, lost)
            if self.wall() - last_engage > engage_wall:
                last_engage = self.wall()
                for v, tr in tracks.items():
                    if (v in self.targets and v not in lost
                            and not (tr.armed and tr.mode == Mode.OFFBOARD)):
                        self.link.engage(v)
            self._report_problems()
            self.stop.wait(period_wall)

    def _report_problems(self) -> None:
        for p in self.link.problems() + self.picture.problems():  # refused picture payloads too
            self._problem(p)

    def _problem(self, p: str) -> None:
        """Log a problem once; a count-only change again at most every PROBLEM_REPEAT_S."""
        if p in self.reported:
            return
        self.reported.add(p)
        shape, now = re.sub(r"(?<![A-Za-z_])\d+", "#", p), self.wall()  # counts, not ids
        if now - self._problem_said.get(shape, -math.inf) >= PROBLEM_REPEAT_S:
            self._problem_said[shape] = now
            log.warning("%s planner: PROBLEM: %s", self.cfg.team, p)

    # -- detection ------------------------------------------------------------------
    def detect(self, k: int, obs: dict[str, Observed]) -> list[Finding]:
        """Scan the observed network (defence.Watch; alerts now are for update ``k``): alert
        what is newly confirmed on own vehicles or links, clear what is gone, freeze spoofed
        own vehicles. Returns the findings in force, for defence.defend."""
        started, began = self.cpu(), self.wall()
        ids = self.spec.vehicle_ids  # spoofed vehicles (and no position): their links no cue
        lying = {ids[i] for i in alerted(self.picture.alert_log(), self.spec).frozen}
        judged = {v: o for v, o in obs.items() if (v in self.own or v not in lying)
                  and v not in self.untrusted.lying}
        raised, cleared = self.watch.scan(judged, self.wall() * self.clock.speedup, k)
        self.scan_wall_s = self.cpu() - started
        self.scan_took_s = self.wall() - began
        own = set(self.own)
        findings, raised, cleared = self.untrusted.merged(
            self.spec, obs, self.watch.active, [f for f in raised if set(f.targets) & own],
            [f for f in cleared if set(f.targets) & own], self.clock.now_s())
        mine = [f for f in findings if set(f.targets) & own]
        with self.lock:
            self.spoofed, self.shift = own_spoofs(mine, obs)
            for v in self.spoofed:
                self.targets.pop(v, None)  # no more setpoints until the fix agrees again
        for f, active in [(f, True) for f in raised] + [(f, False) for f in cleared]:
            self._alert(k, f, active)
        return findings

    def _alert(self, k: int, f: Finding, active: bool) -> None:
        what = "-".join(f.targets)
        # a clearance names the update it was raised for, whoever found it (the Watch forgets)
        since = k if active else self.raised_at.pop(f.key, self.watch.raised_for(f, default=k))
        self.raised_at.update({f.key: k} if active else {})
        msg = alert_message(self.cfg.team, self.clock.now_s(), k, f, active, since)
        self._pub_alert.put(encode(msg))
        numbers = " ".join(f"{n}={x:.3g}" for n, x in sorted(msg.evidence.items()))
        self.say(f"t={msg.t_s:.1f} s k={k:>3} {self.cfg.team} ALERT "
                 f"{'raised' if active else 'cleared'} {f.kind} {what}: {msg.text} [{numbers}]")
        if self.cfg.out_dir:
            with open(self.cfg.out_dir / f"alerts_{self.cfg.team}.jsonl", "a") as fh:
                fh.write(encode(msg).decode() + "\n")

    # -- the game -------------------------------------------------------------------
    def play_update(self, k: int) -> dict:
        """Solve and upload this team's move of update ``k``; returns the plan record."""
        t_snap = self.wall()
        obs, lost, stale, _ = self.observe()
        t_obs = self.wall()
        findings = self.detect(k, obs) if self.scan_inline() else self.watch.active + self.untrusted.held
        view = defend(self.spec, obs, findings, silent_weight(self.quality_noise))
        movers = [i for i, v in enumerate(self.mission.vehicle_ids) if v in self.own]
        before = self.spec.lambda2(view.positions_m, view.faults)
        t_view = self.wall()
        r = self.planner.best_response(view.positions_m, movers, view.faults)
        setpoints = {}
        for i in movers:
            v = self.mission.vehicle_ids[i]
            if v in lost or v in self.spoofed:
                continue
            setpoints[v] = tuple(float(c) for c in r.positions_m[i])
        t_plan = self.wall()
        with self.lock:
            self.targets.update(setpoints)
        for v, p in setpoints.items():
            self.link.send_setpoint(v, in_fix_frame(p, self.shift.get(v)))
        latency_ms = (self.wall() - t_snap) * 1e3
        phases = (f"observe {(t_obs - t_snap) * 1e3:.0f}, view {(t_view - t_obs) * 1e3:.0f}, "
                  f"plan {(t_plan - t_view) * 1e3:.0f}, send {(self.wall() - t_plan) * 1e3:.0f}")
        rec = picture.PlanRecord(self.cfg.team, k, self.clock.now_s(), before, r.lambda2_after,
                                 None if np.isnan(r.sdp_alpha) else r.sdp_alpha, r.status,
                                 r.reason, r.solve_ms, r.solver_ms, latency_ms, setpoints,
                                 tuple(lost), tuple(stale))
        self._pub_plan.put(encode(rec))
        note = ""
        if lost:
            note += f"; lost: {', '.join(lost)}"
        if stale:
            note += f"; picture of {', '.join(stale)} stale, playing on with the last one"
        if self.spoofed:
            note += f"; frozen (spoofed): {', '.join(sorted(self.spoofed))}"
        self.say(f"k={k:>3} {self.cfg.team} {r.status:>10} lambda2 {before:.4f} -> "
                 f"{r.lambda2_after:.4f} solve {r.solve_ms:.0f} ms latency {latency_ms:.0f} ms "
                 f"({phases}){note}")
        doc = json.loads(encode(rec))
        self.records.append(doc)
        if self.cfg.out_dir:  # one line per update, so a killed planner keeps what it played
            with open(self.cfg.out_dir / f"plan_{self.cfg.team}.jsonl", "a") as f:
                f.write(json.dumps(doc) + "\n")
        return doc

    def _plan_near(self) -> bool:
        """No dear scan (not :meth:`scan_inline`) while a plan is made or due within 1.5 scans
        (by the latest scan's wall time, which a busy host inflates, or its CPU time if more):
        it would hold the GIL for most of the plan."""
        if self.scan_inline() or self.planning.is_set():
            return self.planning.is_set() and not self.scan_inline()
        slot = self.mission.game.slot_s
        k = int(np.floor(self.clock.now_s() / slot)) + 1
        if not self.team.plays_in(k):
            return False
        took = max(self.scan_wall_s or 0.0, self.scan_took_s)  # on a busy host, its wall time
        return self.clock.wall_at(k * slot) - time.time() < 1.5 * took

    def scan_inline(self) -> bool:
        """Whether a slot scans its own snapshot: while scans cost <= INLINE_SCAN_MAX_S."""
        return self.scan_wall_s is None or self.scan_wall_s <= INLINE_SCAN_MAX_S

    def _wait_until(self, mission_t_s: float) -> bool:
        """Wait for mission time ``mission_t_s``; True if asked to stop meanwhile."""
        delay = self.clock.wall_at(mission_t_s) - time.time()
        return self.stop.wait(delay) if delay > 0 else self.stop.is_set()

    def warm_up(self) -> None:
        """Compile the full network's SDP before the first slot (a first solve costs ~0.1 s more)."""
        movers = [i for i, v in enumerate(self.mission.vehicle_ids) if v in self.own]
        self.planner.best_response(self.mission.positions_enu_m, movers)

    def join_drill(self) -> None:
        """Announce readiness once every own vehicle was heard (the SDP is compiled by then),
        then adopt the drill's clock (a restarted planner: at once, the drill repeats it)."""
        assert self.drill is not None
        team = self.cfg.team
        self.say(f"{team} planner: solver compiled, waiting for its vehicles and the drill's clock")
        while not self.stop.is_set():
            if not self.drill.announced:
                tracks = self._own_tracks()
                if all(self._alive(tracks.get(v)) for v in self.own):
                    self.drill.announce_ready()
                    self.say(f"{team} planner: ready ({len(self.own)} vehicles heard), "
                             f"announced on {self.drill.key}")
            t0 = self.drill.wait(0.05)
            if t0 is not None:
                self.clock.adopt(t0)
                self.clock_pending = False
                self.say(f"{team} planner: mission clock from the drill: t0 {t0:.3f} "
                         f"(mission t = {self.clock.now_s():.2f} s)")
                return

    def run(self, updates: int) -> int:
        streamer = threading.Thread(target=self._streamer, name="streamer", daemon=True)
        streamer.start()
        self.warm_up()
        slot = self.mission.game.slot_s
        try:
            if self.drill is not None:
                self.join_drill()
            first = max(1, int(np.floor(self.clock.now_s() / slot)) + 1)
            if first > updates:
                self.say(f"{self.cfg.team} planner: nothing to play: the game's {updates} updates "
                         f"ended at mission time {updates * slot:.1f} s (check --t0-wall)")
                return 1
            if first > 1:
                self.say(f"{self.cfg.team} planner: joining the game at update {first} "
                         "(positions from telemetry)")
            for k in range(first, updates + 1):
                if self.stop.is_set():
                    break
                if self._wait_until((k - 1) * slot):
                    break
                if self.team.plays_in(k - 1):
                    self.planning.set()
                    try:
                        self.play_update(k)
                    finally:
                        self.planning.clear()
                elif self.scan_inline():  # another team's move: watch for attacks all the same
                    self.detect(k, self.observe()[0])
            self._wait_until(updates * slot)
            interrupted = self.stop.is_set()
        finally:
            self.stop.set()
            streamer.join(timeout=5)
        self._report_problems()
        return 130 if interrupted else 0

    def close(self) -> None:
        self.stop.set()
        for s in self._subs:
            s.undeclare()
