"""A drill's verdict: ``ok``, ``degraded`` or ``failed``, with every reason (pure).

A drill that did not do what it was started for never says it worked: a team that never
planned, a process that died for good, an interrupted or cut-short run are ``failed``;
updates without a plan, a planner not ready at mission time 0, a restarted planner, stale
pictures, vehicles a planner lost and problems a planner reported are ``degraded``. So is a
drill whose planners believed another network than the true one at the end, one in which a
planner blamed an honest robot, and one in which any process counted a security event (a
refused frame or payload, an implausible value): an attack that got past the defence, or
was refused, is never an ``ok``. Both exit 1; only ``ok`` exits 0.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

OK, DEGRADED, FAILED = "ok", "degraded", "failed"
#: TRUE and BELIEVED lambda_2 may differ by this many noise floors (the relative spread of
#: lambda_2 that the GNSS noise alone makes), plus how much TRUE moved over the update (a
#: plan is believed when it is made, the truth sampled at the update's end): calm drills of
#: the case study end within 1.3 floors (median of their last 3 updates, 7 runs), a team
#: dragged by a spoofer the planners did not see ended 119% apart.
DIVERGENCE_FLOORS = 3.0
#: The last updates whose median divergence is judged (one update may still be moving).
SETTLED_UPDATES = 3


@dataclass(frozen=True)
class Verdict:
    """``verdict`` (ok, degraded, failed) and one line per reason, worst first."""

    verdict: str
    reasons: tuple[str, ...]

    @property
    def exit_code(self) -> int:
        """0 for ok, 1 otherwise (130 for an interrupted drill is the caller's)."""
        return 0 if self.verdict == OK else 1

    def line(self, name: str) -> str:
        """The drill's last line: ``drill NAME: verdict V (reason; reason)``."""
        why = f" ({'; '.join(self.reasons)})" if self.reasons else ""
        return f"drill {name}: verdict {self.verdict}{why}"


def _ranges(ks: Iterable[int]) -> str:
    """``1-3, 7`` of sorted integers."""
    out: list[str] = []
    run: list[int] = []
    for k in sorted(set(ks)):
        if run and k != run[-1] + 1:
            out.append(f"{run[0]}-{run[-1]}" if len(run) > 1 else str(run[0]))
            run = []
        run.append(k)
    if run:
        out.append(f"{run[0]}-{run[-1]}" if len(run) > 1 else str(run[0]))
    return ", ".join(out)


def belief_divergence(truth: Sequence[float], believed: Sequence[float | None],
                      noise_floor: float) -> str | None:
    """A reason when the planners' BELIEVED lambda_2 and the TRUE one disagree at the end.

    Over the last :data:`SETTLED_UPDATES` updates that have both, the relative difference
    beyond its allowance (:data:`DIVERGENCE_FLOORS` times ``noise_floor`` plus TRUE's
    relative change since the update before) is judged by its median; None when they agree
    (or nothing was believed).
    """
    rows = []
    for k, (t, b) in enumerate(zip(truth, believed, strict=False)):
        if b is None or t is None or not (math.isfinite(b) and math.isfinite(t)):
            continue
        scale = max(abs(t), 1e-12)
        moved = abs(t - truth[k - 1]) / scale if k > 0 and truth[k - 1] is not None else 0.0
        rows.append((t, b, abs(t - b) / scale, DIVERGENCE_FLOORS * noise_floor + moved))
    last = rows[-SETTLED_UPDATES:]
    if not last:
        return None
    excess = sorted(apart - allowed for _, _, apart, allowed in last)
    mid = len(excess) // 2
    median = excess[mid] if len(excess) % 2 else (excess[mid - 1] + excess[mid]) / 2
    if median <= 0:
        return None
    # the last update, or where it agrees (a network gone to 0 is 0 for TRUE and BELIEVED
    # alike) the one that carries the median
    k = len(last) - 1 if last[-1][2] > last[-1][3] else min(
        range(len(last)), key=lambda i: abs(last[i][2] - last[i][3] - median))
    t, b, apart, allowed = last[k]
    return (f"TRUE and BELIEVED lambda_2 disagree at the end: believed {b:.4f}, true {t:.4f} "
            + (f"{len(last) - 1 - k} updates before the last " if k < len(last) - 1 else "")
            + f"({apart:.1%} apart, {allowed:.1%} allowed: {DIVERGENCE_FLOORS:g} noise floors "
            "and TRUE's move over the update)")


def security_reasons(events: Mapping[str, Mapping[str, int]]) -> list[str]:
    """One line per process that counted security events (non-zero counters only)."""
    lines = []
    for name, counts in sorted(events.items()):
        seen = [(k, n) for k, n in sorted(counts.items()) if n]
        if seen:
            lines.append(f"security events at {name}: "
                         + ", ".join(f"{k if ' ' in k else k.replace('_', ' ')} {n}"
                                     for k, n in seen))
    return lines


def drill_verdict(
    *,
    updates: int,
    played: Sequence[int],
    slots: Mapping[str, Sequence[int]],
    planned: Mapping[str, Sequence[int]],
    exits: Sequence[str] = (),
    late: Sequence[str] = (),
    restarts: Mapping[str, int] | None = None,
    stale: Mapping[str, Sequence[int]] | None = None,
    lost: Mapping[str, Sequence[str]] | None = None,
    problems: Mapping[str, Sequence[str]] | None = None,
    interrupted: bool = False,
    diverged: str | None = None,
    blamed: Sequence[str] = (),
    security: Mapping[str, Mapping[str, int]] | None = None,
) -> Verdict:
    """Judge a drill from what it recorded.

    Parameters
    ----------
    updates : int
        Updates the drill was started to play.
    played : sequence of int
        Updates it sampled (1..).
    slots : mapping of str to sequence of int
        Per team, the played updates that were its slots.
    planned : mapping of str to sequence of int
        Per team, the updates for which its planner published a plan record.
    exits : sequence of str
        Processes that exited for good (one line each, as the supervisor wrote them).
    late : sequence of str
        Teams whose planner was not publishing at mission time 0.
    restarts : mapping of str to int, optional
        Restarts per process (those that came back).
    stale : mapping of str to sequence of int, optional
        Per team, updates whose plan says another team's picture was stale.
    lost : mapping of str to sequence of str, optional
        Per team, own vehicles its plans treated as lost.
    problems : mapping of str to sequence of str, optional
        Per process, the problems it reported (its ``PROBLEM:`` lines).
    interrupted : bool
        The drill was stopped by a signal.
    diverged : str, optional
        :func:`belief_divergence`'s reason, when TRUE and BELIEVED disagree at the end.
    blamed : sequence of str
        One line per alert raised on a robot no attack was on (a false alarm).
    security : mapping of str to mapping of str to int, optional
        Per process, its security counters (:func:`security_reasons`).

    Returns
    -------
    Verdict
        ``failed`` reasons first, then ``degraded`` ones.
    """
    failed: list[str] = []
    degraded: list[str] = []
    if interrupted:
        failed.append("interrupted")
    if len(played) < updates:
        failed.append(f"{len(played)} of {updates} updates played")
    for team, ks in slots.items():
        mine = set(planned.get(team, ()))
        missing = [k for k in ks if k not in mine]
        if ks and len(missing) == len(ks):
            failed.append(f"the {team} planner never planned (updates {_ranges(missing)})")
        elif missing:
            degraded.append(f"{team}: updates {_ranges(missing)} got no plan")
    failed.extend(exits)
    degraded.extend(f"{t} planner not ready at mission time 0 (joined late)" for t in late)
    for name, n in sorted((restarts or {}).items()):
        if n:
            degraded.append(f"{name} restarted {n} time{'s' if n > 1 else ''}")
    for team, ks in sorted((stale or {}).items()):
        if ks:
            degraded.append(f"{team}: stale picture of another team in updates {_ranges(ks)}")
    for team, vs in sorted((lost or {}).items()):
        if vs:
            degraded.append(f"{team}: vehicles lost: {', '.join(sorted(set(vs)))}")
    for name, lines in sorted((problems or {}).items()):
        if lines:
            more = f" (+{len(lines) - 1} more)" if len(lines) > 1 else ""
            degraded.append(f"{name} reported: {lines[0]}{more}")
    if diverged:
        degraded.append(diverged)
    degraded.extend(blamed)
    degraded.extend(security_reasons(security or {}))
    verdict = FAILED if failed else DEGRADED if degraded else OK
    return Verdict(verdict, tuple(failed + degraded))
