"""Radio model at the receiver: link quality from TRUE positions, jamming, flooding, neighbours."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from groundstation.model.links import LinkModel, weight


def link_quality(rx_position_enu_m: np.ndarray, tx_position_enu_m: np.ndarray, same_team: bool,
                 links: LinkModel) -> float:
    """Quality in [0, 1] of the link tx -> rx: the paper's weight at the TRUE distance.

    Parameters
    ----------
    rx_position_enu_m, tx_position_enu_m : numpy.ndarray
        (3,) true positions of receiver and transmitter, ENU metres.
    same_team : bool
        Both in one team (``links.same_team`` law) or not (``links.cross_team``).
    links : LinkModel
        The mission's link laws.

    Returns
    -------
    float
        ``groundstation.model.links.weight(d, params)``.
    """
    d = float(np.linalg.norm(np.asarray(rx_position_enu_m, dtype=float)
                             - np.asarray(tx_position_enu_m, dtype=float)))
    return float(weight(d, links.same_team if same_team else links.cross_team))


def measured_quality(quality: np.ndarray, noise: float, rng: np.random.Generator) -> np.ndarray:
    """What receivers measure of true link ``quality``: Gaussian noise, clipped to [0, 1].

    Parameters
    ----------
    quality : numpy.ndarray
        (m,) true qualities in [0, 1]; a 0 (beyond rho2: unheard) stays 0.
    noise : float
        1-sigma of the absolute measurement noise (the mission's ``radio.quality_noise``).
    rng : numpy.random.Generator
        The seeded source of the noise (not drawn from when ``noise`` is 0).

    Returns
    -------
    numpy.ndarray
        (m,) ``clip(quality + N(0, noise^2), 0, 1)`` where ``quality > 0``, else 0.
    """
    q = np.asarray(quality, dtype=float)
    if noise < 0:
        raise ValueError(f"noise must be >= 0, got {noise}")
    if noise == 0 or q.size == 0:
        return q.copy()
    noisy = np.clip(q + rng.normal(0.0, noise, q.shape), 0.0, 1.0)
    return np.where(q > 0.0, noisy, 0.0)


def _active(until_t_s: float | None, t_s: float) -> bool:
    return until_t_s is None or t_s < until_t_s


@dataclass
class JamState:
    """Jamming noise in force: jammed links (unordered id pairs) and flooded nodes.

    Each entry carries an expiry in mission seconds (active while ``t_s <
    until_t_s``), or ``None`` for "until further notice". A later order for the
    same link or node replaces the earlier one (an expiry in the past ends it).
    """

    links: dict[frozenset[str], float | None] = field(default_factory=dict)
    nodes: dict[str, float | None] = field(default_factory=dict)

    def jam_link(self, a: str, b: str, until_t_s: float | None) -> None:
        """Cover the link a <-> b (both directions) with noise until ``until_t_s``."""
        if a == b:
            raise ValueError(f"a link needs two vehicles, got {a!r} twice")
        self.links[frozenset((a, b))] = until_t_s

    def flood(self, node: str, until_t_s: float | None) -> None:
        """Flood ``node`` (DoS) until ``until_t_s``: it hears nothing and nobody hears it."""
        self.nodes[node] = until_t_s

    def link_jammed(self, a: str, b: str, t_s: float) -> bool:
        key = frozenset((a, b))
        return key in self.links and _active(self.links[key], t_s)

    def flooded(self, node: str, t_s: float) -> bool:
        return node in self.nodes and _active(self.nodes[node], t_s)

    def heard(self, rx_id: str, tx_id: str, t_s: float) -> bool:
        """True unless jamming covers the link or either end is flooded at ``t_s``."""
        if rx_id == tx_id:
            return False
        return not (self.flooded(rx_id, t_s) or self.flooded(tx_id, t_s)
                    or self.link_jammed(rx_id, tx_id, t_s))

    def active(self, t_s: float) -> tuple[list[tuple[str, str]], list[str]]:
        """Links (sorted pairs) and nodes jammed at ``t_s``."""
        links = sorted(tuple(sorted(k)) for k, u in self.links.items() if _active(u, t_s))
        return links, sorted(n for n, u in self.nodes.items() if _active(u, t_s))


def reception(rx_id: str, rx_position_enu_m: np.ndarray, rx_team: str, tx_id: str,
              tx_position_enu_m: np.ndarray, tx_team: str, links: LinkModel, jam: JamState,
              t_s: float) -> float:
    """Quality with which ``rx_id`` hears ``tx_id``'s beacon at ``t_s``: 0 when not heard."""
    if not jam.heard(rx_id, tx_id, t_s):
        return 0.0
    return link_quality(rx_position_enu_m, tx_position_enu_m, rx_team == tx_team, links)


class NeighbourTable:
    """Neighbours one radio heard recently: the latest quality of each, within ``window_s``."""

    def __init__(self, window_s: float) -> None:
        if not window_s > 0:
            raise ValueError(f"window_s must be > 0, got {window_s}")
        self.window_s = float(window_s)
        self._last: dict[str, tuple[float, float]] = {}

    def observe(self, tx_id: str, quality: float, t_s: float) -> None:
        """Record a beacon from ``tx_id`` heard with ``quality`` at mission time ``t_s``."""
        if quality > 0.0:
            self._last[tx_id] = (float(quality), float(t_s))

    def neighbours(self, t_s: float) -> dict[str, float]:
        """``{tx_id: quality}`` of those heard within ``window_s`` before ``t_s``."""
        horizon = t_s - self.window_s
        stale = [k for k, (_, t) in self._last.items() if t < horizon]
        for k in stale:
            del self._last[k]
        return {k: q for k, (q, t) in sorted(self._last.items()) if t <= t_s}

    def clear(self) -> None:
        self._last.clear()

    def rebase(self, jump_s: float) -> None:
        """The mission clock jumped by ``jump_s`` (a drill's clock adopted): shift the times heard."""
        self._last = {k: (q, t + jump_s) for k, (q, t) in self._last.items()}


def drop(rng: np.random.Generator, p: float) -> bool:
    """True with probability ``p`` (a lost packet, e.g. ``p = 0.2`` for 20 % C2 loss)."""
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"p must be in [0, 1], got {p}")
    return bool(p > 0.0 and rng.random() < p)
