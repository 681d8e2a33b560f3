"""An oracle for the drill tests, independent of the code under test: the case study read
straight from its TOML and lambda_2 of the paper's link law written out with numpy."""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
CASE = ROOT / "missions" / "paper_case_study.toml"


@dataclass(frozen=True)
class TeamFacts:
    """What the tests need of one team, as the mission file writes it."""

    name: str
    vehicle_ids: tuple[str, ...]
    min_separation_m: float
    gnss_noise_m: float
    ground: bool  # held at one altitude (no vertical GNSS error matters)


@dataclass(frozen=True)
class CaseFacts:
    """The mission's teams (in file order: vehicle ``k`` of team ``t`` is ``t<k>``) and link laws."""

    teams: tuple[TeamFacts, ...]
    links: dict
    positions_enu_m: np.ndarray

    @property
    def vehicle_ids(self) -> list[str]:
        return [v for t in self.teams for v in t.vehicle_ids]

    @property
    def team_of(self) -> list[str]:
        return [t.name for t in self.teams for _ in t.vehicle_ids]

    def team(self, name: str) -> TeamFacts:
        return next(t for t in self.teams if t.name == name)

    def weights(self, positions_m: np.ndarray) -> np.ndarray:
        """Link weights of all vehicles by the law written out in :meth:`lambda2`."""
        x = np.asarray(positions_m, dtype=float)
        n = len(x)
        w = np.zeros((n, n))
        for i in range(n):
            for j in range(i + 1, n):
                law = self.links["same_team" if self.team_of[i] == self.team_of[j] else "cross_team"]
                r1, r2, a = law["rho1_m"], law["rho2_m"], law["alpha"]
                d = float(np.linalg.norm(x[i] - x[j]))
                w[i, j] = w[j, i] = 1.0 if d < r1 else np.exp(-a * (d - r1) / (r2 - r1)) if d <= r2 else 0.0
        return w

    def lambda2(self, positions_m: np.ndarray, removed: tuple[str, ...] = (),
                cut: tuple[tuple[str, str], ...] = (), min_weight: float = 0.0) -> float:
        """Second-smallest Laplacian eigenvalue over the vehicles not ``removed`` (clipped at 0),
        the links ``cut`` (pairs of ids) and those weaker than ``min_weight`` weighing nothing.

        Link weight (Chen & Zhu, eq. law): 1 below rho1, exp(-alpha (d - rho1) / (rho2 - rho1))
        up to rho2, 0 beyond; ``same_team`` or ``cross_team`` parameters by the two ends' teams.
        """
        keep = [i for i, v in enumerate(self.vehicle_ids) if v not in removed]
        w = self.weights(positions_m)[np.ix_(keep, keep)]
        ids = [self.vehicle_ids[i] for i in keep]
        gone = {frozenset(c) for c in cut}
        n = len(keep)
        for i in range(n):
            for j in range(i + 1, n):
                if frozenset((ids[i], ids[j])) in gone or w[i, j] < min_weight:
                    w[i, j] = w[j, i] = 0.0
        if n < 2:
            return 0.0
        lap = np.diag(w.sum(axis=1)) - w
        return max(0.0, float(np.linalg.eigvalsh(lap)[1]))

    def noise_floor(self, positions_m: np.ndarray, samples: int = 200, seed: int = 0) -> float:
        """Relative standard deviation of lambda_2 under each team's GNSS noise per axis
        (none vertically for a team held on the ground), as README defines ``noise_floor``."""
        rng = np.random.default_rng(seed)
        sigma = np.array([[t.gnss_noise_m, t.gnss_noise_m, 0.0 if t.ground else t.gnss_noise_m]
                          for t in self.teams for _ in t.vehicle_ids])
        x = np.asarray(positions_m, dtype=float)
        lam = self.lambda2(x)
        draws = [self.lambda2(x + rng.normal(0.0, 1.0, x.shape) * sigma) for _ in range(samples)]
        return float(np.std(draws) / lam) if lam > 0 else 0.0


def case_study(path: Path = CASE) -> CaseFacts:
    doc = tomllib.loads(path.read_text())
    teams = tuple(TeamFacts(t["name"], tuple(f"{t['name']}{k}" for k in range(1, len(t["positions"]) + 1)),
                            float(t["min_separation_m"]), float(t.get("gnss_noise_m", 0.02)),
                            t["altitude_m"][0] == t["altitude_m"][1])
                  for t in doc["teams"])
    positions = np.array([p for t in doc["teams"] for p in t["positions"]], dtype=float)
    return CaseFacts(teams, doc["links"], positions)
