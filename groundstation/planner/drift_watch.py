"""A planner's slow-drift detection: the CUSUM of :mod:`groundstation.model.drift_detection`
fed with each scan's observations, its alarms as spoofing findings (no I/O).

A table counts once: a robot adds to its sum only when its neighbour table changed since its
last step (a UAV's table arrives twice per wall second, a UGV's with its state; the scans
come faster). An alarmed robot is found where its ranges put it (multilaterated from its
links on the law's slope), and frozen there like any spoofed robot
(:func:`groundstation.planner.defence.frozen_at`).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Mapping

import numpy as np

from groundstation.believed import Observed
from groundstation.model.drift_detection import DriftCusum, normalised_residuals
from groundstation.model.multilateration import multilaterate
from groundstation.model.spec import GameSpec
from groundstation.planner.alerts import Finding
from groundstation.protocol.vocab import AlertKind

log = logging.getLogger(__name__)

#: An alarmed robot is named only if its ranges put it this many expected errors of their
#: estimate away from its fix: a sum raised by its neighbours' lies (a liar whose links
#: count for both ends) or by stale tables on a loaded host leaves its fix where its ranges
#: are (measured: an honest neighbour of a held robot alarmed 0.08 m from them).
CONFIRM_SPREADS = 2.0


def _spread_m(estimate: np.ndarray, anchors: np.ndarray, weights: np.ndarray) -> float:
    """``sqrt(trace((J^T W J)^-1))`` of the ranges at ``estimate``: its expected error (inf
    when the ranges leave a direction undetermined)."""
    u = estimate[None, :] - anchors
    u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-9)
    info = (u * weights[:, None]).T @ u
    if np.linalg.cond(info) > 1e8:
        return float("inf")
    return float(np.sqrt(np.trace(np.linalg.inv(info))))


class DriftWatch:
    """Per-robot CUSUMs over a planner's scans; :meth:`scan` gives the alarms as findings."""

    def __init__(self, spec: GameSpec, quality_noise: float) -> None:
        self.spec, self.noise = spec, float(quality_noise)
        self.cusum = DriftCusum(len(spec.vehicle_ids))
        self.tables: dict[str, dict[str, float]] = {}
        self.fix_noise_m = max(spec.gnss_noise_m, default=0.02)

    def scan(self, observed: Mapping[str, Observed], positions_m: np.ndarray,
             quality: np.ndarray, known: np.ndarray, slack_m: np.ndarray,
             gone: Iterable[int], skip: Iterable[str] = ()) -> list[Finding]:
        """One step on the network as observed (``positions_m`` and ``quality`` as the
        scan's detector gets them, ``known`` which table is evidence about which pair,
        ``slack_m`` how far each pair may have moved); ``gone`` robots are neither judged
        nor used, and no finding is made on ``skip`` (found by another detector already).
        Without radio noise there is nothing to normalise by: no findings."""
        if self.noise <= 0.0:
            return []
        ids = self.spec.vehicle_ids
        n = len(ids)
        k = np.asarray(known, dtype=bool)
        evidence = k | k.T
        q = np.where(evidence, quality, 0.0)
        z2, ranges, weights = normalised_residuals(positions_m, q, self.spec.team_array,
                                                   self.spec.links, self.noise, self.fix_noise_m,
                                                   slack_m)
        ignore = np.zeros(n, dtype=bool)
        ignore[list(gone)] = True
        fresh = np.zeros(n, dtype=bool)
        for i, v in enumerate(ids):
            o = observed.get(v)
            if o is None:
                continue
            table = dict(o.neighbours)
            fresh[i] = self.tables.get(v) != table
            self.tables[v] = table
        skip = set(skip)
        liars = np.array([v in skip for v in ids], dtype=bool)
        # a robot another detector found lying lends no link, as an alarmed one does: its
        # false fix would put its honest neighbours in excess
        state = self.cusum.step(z2, fresh, ignore | liars)
        out = []
        for i in np.flatnonzero(self.cusum.alarmed & ~ignore & ~liars):
            v = ids[i]
            if v not in observed:
                continue
            nb = np.flatnonzero((weights[i] > 0) & ~ignore & ~liars & ~self.cusum.alarmed)
            fix = np.asarray(positions_m[i], dtype=float)
            est, spread = fix, float("inf")
            if nb.size >= 3:
                est = multilaterate(positions_m[nb], ranges[i, nb], fix, weights[i, nb])
                spread = _spread_m(est, positions_m[nb], weights[i, nb])
            err = float(np.linalg.norm(fix - est))
            if np.isfinite(spread) and err <= CONFIRM_SPREADS * spread:
                continue  # its ranges put it where its fix is: the excess was not its lie
            ev = {"drift_cusum": float(state.cusum[i]), "drift_threshold": self.cusum.h,
                  "ranges": float(nb.size), "fix_error_m": err}
            if np.isfinite(state.mean_z2[i]):
                ev["mean_z2"] = float(state.mean_z2[i])
            if np.isfinite(spread):
                ev["estimate_spread_m"] = spread
            out.append(Finding(
                AlertKind.SPOOFING, (v,), ev,
                f"{v}'s fix drifts from its radio ranges: accumulated {state.cusum[i]:.1f} "
                f"> {self.cusum.h:.0f} over its tables ({nb.size} ranges; {err:.2f} m from "
                "where they put it): frozen", tuple(float(c) for c in est), spread))
        log.debug("drift mean z2 %s cusum %s%s",
                  {ids[i]: round(float(m), 2) for i, m in enumerate(state.mean_z2) if np.isfinite(m)},
                  {ids[i]: round(float(s), 2) for i, s in enumerate(state.cusum) if s > 0},
                  " (crowded: no step)" if state.crowded else "")
        return out
