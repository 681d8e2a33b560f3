"""Random missions for a study: connected two-team starts as strips or clusters (pure).

Every mission is a TOML text that ``groundstation simulate`` reads as it is, so any mission
of a study can be replayed alone. Mission ``i`` of seed ``S`` is drawn from its own
generator (``numpy.random.default_rng([S, i])``), so a study's missions do not depend on how
many workers played them or in which order.

Layouts, both scaled by the link laws (so ``--links`` changes the geometry with them):

- ``strip``: the case study's shape. Each team a row along x, spaced 0.55-0.8 of the
  same-team ``rho2`` (weak same-team links), the UGV row 0.45-0.7 of the cross-team
  ``rho2`` beside the UAVs' (weak cross links).
- ``cluster``: each robot placed near an earlier robot of its team (0.35-0.8 of the
  same-team ``rho2`` away), the UGVs' first robot near a UAV: a few irregular groups.

A draw is kept when the whole network is connected (lambda_2 > ``MIN_LAMBDA2``) and every
team keeps its minimum separation; else it is drawn again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from groundstation.mission import Mission, parse_mission
from groundstation.model.links import LinkModel, LinkParams

LAYOUTS = ("strip", "cluster", "mixed")
#: A start below this lambda_2 counts as disconnected.
MIN_LAMBDA2 = 1e-4
#: Draws tried per mission before giving up.
MAX_DRAWS = 500
PAPER_LINKS = LinkModel(LinkParams(1.0, 3.0, 5.0), LinkParams(1.5, 5.0, 4.0))
ORIGIN = "{ lat_deg = 47.397742, lon_deg = 8.545594, alt_m = 488.0 }"


class GenerateError(ValueError):
    """A mission shape cannot be drawn (one line naming why)."""


@dataclass(frozen=True)
class MissionShape:
    """What every mission of a study shares.

    ``uavs``/``ugvs`` robots per team, ``layout`` one of :data:`LAYOUTS` (``mixed``: strip
    or cluster, drawn per mission), the link laws, ``updates`` per game, ``min_separation_m``
    in each team, the UAVs' ``altitude_m`` band, ``max_step_m`` per update and the planner
    ``method`` (``sdp``, ``first_order`` or ``auto``).
    """

    uavs: int = 6
    ugvs: int = 6
    layout: str = "mixed"
    links: LinkModel = PAPER_LINKS
    updates: int = 20
    min_separation_m: float = 0.6325
    altitude_m: tuple[float, float] = (2.0, 4.0)
    max_step_m: float = 1.0
    method: str = "auto"

    def __post_init__(self) -> None:
        if self.uavs < 1 or self.ugvs < 1:
            raise GenerateError(f"--size needs at least one robot per team, got "
                                f"{self.uavs}+{self.ugvs}")
        if self.layout not in LAYOUTS:
            raise GenerateError(f"--layout must be one of {', '.join(LAYOUTS)}, got "
                                f"{self.layout!r}")
        if self.updates < 2:
            raise GenerateError(f"--updates must be >= 2, got {self.updates}")


def parse_size(text: str) -> tuple[int, int]:
    """``"6+6"`` -> (6, 6); one line naming the flag otherwise."""
    parts = text.split("+")
    try:
        a, b = (int(p) for p in parts)
    except ValueError:
        raise GenerateError(f"--size must be UAVS+UGVS such as 6+6, got {text!r}") from None
    if a < 1 or b < 1:
        raise GenerateError(f"--size needs at least one robot per team, got {text!r}")
    return a, b


def _strip(rng: np.random.Generator, shape: MissionShape) -> tuple[np.ndarray, np.ndarray]:
    same, cross = shape.links.same_team, shape.links.cross_team
    lo, hi = shape.altitude_m
    step = rng.uniform(0.55, 0.8) * same.rho2_m
    a = np.column_stack([np.arange(shape.uavs) * step + rng.uniform(-0.1, 0.1, shape.uavs) * step,
                         rng.uniform(-0.15, 0.15, shape.uavs) * step,
                         rng.uniform(lo, hi, shape.uavs)])
    side = rng.uniform(0.45, 0.7) * cross.rho2_m
    shift = rng.uniform(0.0, 1.0) * step
    b = np.column_stack([np.arange(shape.ugvs) * step + shift
                         + rng.uniform(-0.1, 0.1, shape.ugvs) * step,
                         side + rng.uniform(-0.15, 0.15, shape.ugvs) * step,
                         np.zeros(shape.ugvs)])
    return a, b


def _grow(rng: np.random.Generator, n: int, first: np.ndarray, reach: tuple[float, float],
          z: tuple[float, float]) -> np.ndarray:
    """``n`` points, each at a random distance in ``reach`` (horizontal) from an earlier one."""
    pts = [first]
    while len(pts) < n:
        base = pts[rng.integers(len(pts))]
        r, t = rng.uniform(*reach), rng.uniform(0.0, 2.0 * math.pi)
        pts.append(np.array([base[0] + r * math.cos(t), base[1] + r * math.sin(t),
                             rng.uniform(*z)]))
    return np.array(pts)


def _cluster(rng: np.random.Generator, shape: MissionShape) -> tuple[np.ndarray, np.ndarray]:
    same = shape.links.same_team
    reach = (0.35 * same.rho2_m, 0.8 * same.rho2_m)
    a = _grow(rng, shape.uavs, np.array([0.0, 0.0, rng.uniform(*shape.altitude_m)]), reach,
              shape.altitude_m)
    anchor = a[rng.integers(len(a))]
    r, t = rng.uniform(*reach), rng.uniform(0.0, 2.0 * math.pi)
    first = np.array([anchor[0] + r * math.cos(t), anchor[1] + r * math.sin(t), 0.0])
    return a, _grow(rng, shape.ugvs, first, reach, (0.0, 0.0))


def _separated(x: np.ndarray, d_m: float) -> bool:
    diff = x[:, None, :] - x[None, :, :]
    dist = np.sqrt((diff ** 2).sum(axis=2))
    np.fill_diagonal(dist, np.inf)
    return bool(dist.min() >= d_m) if len(x) > 1 else True


def _vec(rows: np.ndarray) -> str:
    return ", ".join(f"[{p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}]" for p in rows)


def _law(name: str, p: LinkParams) -> str:
    return f"[links.{name}]\nrho1_m = {p.rho1_m!r}\nrho2_m = {p.rho2_m!r}\nalpha = {p.alpha!r}\n"


def mission_toml(shape: MissionShape, a: np.ndarray, b: np.ndarray, name: str,
                 layout: str) -> str:
    """The mission file of one draw (UAV positions ``a``, UGV positions ``b``, ENU m)."""
    lo, hi = shape.altitude_m
    d = shape.min_separation_m
    return (
        f"# A study mission: {layout} layout, {shape.uavs}+{shape.ugvs} robots "
        "(groundstation study).\n"
        f'name = "{name}"\norigin = {ORIGIN}\n\n'
        + _law("same_team", shape.links.same_team) + "\n"
        + _law("cross_team", shape.links.cross_team) + "\n"
        f"[game]\nupdates = {shape.updates}\nmax_step_m = {shape.max_step_m!r}\nslot_s = 2.0\n"
        f'tolerance = 1e-3\nmethod = "{shape.method}"\n\n'
        f'[[teams]]\nname = "uav"\ntransport = "mavlink"\nperiod = 2\noffset = 0\n'
        f"min_separation_m = {d!r}\naltitude_m = [{lo!r}, {hi!r}]\npositions = [{_vec(a)}]\n\n"
        f'[[teams]]\nname = "ugv"\ntransport = "zenoh"\nperiod = 2\noffset = 1\n'
        f"min_separation_m = {d!r}\naltitude_m = [0.0, 0.0]\npositions = [{_vec(b)}]\n")


def generate(shape: MissionShape, seed: int, index: int) -> tuple[str, Mission]:
    """Mission ``index`` of the study with ``seed``: its TOML text and the parsed mission.

    Raises
    ------
    GenerateError
        If no connected, separated start was drawn in :data:`MAX_DRAWS` tries.
    """
    rng = np.random.default_rng([seed, index])
    name = f"study-{seed}-{index:05d}"
    for _ in range(MAX_DRAWS):
        layout = shape.layout if shape.layout != "mixed" else ("strip", "cluster")[
            int(rng.integers(2))]
        a, b = (_strip if layout == "strip" else _cluster)(rng, shape)
        if not (_separated(a, shape.min_separation_m) and _separated(b, shape.min_separation_m)):
            continue
        text = mission_toml(shape, a, b, name, layout)
        mission = parse_mission(text, f"<{name}>")
        spec = mission.game_spec()
        if spec.lambda2(spec.start_m) > MIN_LAMBDA2:
            return text, mission
    raise GenerateError(f"no connected {shape.layout} start of {shape.uavs}+{shape.ugvs} robots "
                        f"in {MAX_DRAWS} draws (mission {index}): the link laws reach too "
                        "little for the separation")
