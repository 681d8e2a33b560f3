"""Silent links from telemetry alone (pure): which links the reported positions say must be
heard, a link neither end hears (jamming), a robot that hears no one and no one hears
(flooding). ``Q[i, j]`` is the quality receiver ``i`` measures from transmitter ``j`` (0 = not
heard). Spoofing, the other detector: :mod:`groundstation.model.spoof_detection`.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from groundstation.model.links import LinkModel, distance_matrix, weights_at

DEFAULT_MIN_WEIGHT = 0.1  # model weight from which an unheard link is jamming (5 sigma of 0.02)
SILENT_SIGMA = 3.0  # a link this many noise sigmas strong is heard by one end or the other
MIN_SILENT_WEIGHT = 0.01  # and never weaker than this (a noise-free radio hears any w > 0)


def _pairs(slack_m: np.ndarray | None, n: int) -> np.ndarray:
    """(n, n) non-negative per-pair slack, zeros by default."""
    if slack_m is None:
        return np.zeros((n, n))
    s = np.asarray(slack_m, dtype=float)
    if s.shape != (n, n) or np.any(s < 0):
        raise ValueError(f"slack_m must be ({n}, {n}) and non-negative")
    return s



def silent_weight(noise: float) -> float:
    """Model weight from which a link unheard by both ends is no fade: ``SILENT_SIGMA``
    standard deviations of the quality noise (both ends miss it with probability below
    ``Phi(-3)^2 = 2e-6``), at least ``MIN_SILENT_WEIGHT``."""
    return max(SILENT_SIGMA * float(noise), MIN_SILENT_WEIGHT)


def expected_links(
    positions_m: np.ndarray, team_index: np.ndarray, links: LinkModel,
    min_weight: float = DEFAULT_MIN_WEIGHT, slack_m: np.ndarray | None = None,
) -> np.ndarray:
    """Links the model says are clearly up, (n, n) bool: weight >= ``min_weight``.

    ``positions_m`` (n, 3) ENU metres, ``team_index`` (n,); the diagonal is False. With
    ``slack_m`` (n, n) the weight is taken ``slack_m`` farther apart (the pair may have
    moved that much since the table that is checked against it).
    """
    x = np.asarray(positions_m, dtype=float)
    d = distance_matrix(x) + _pairs(slack_m, x.shape[0])
    up = weights_at(d, np.asarray(team_index), links) >= min_weight
    np.fill_diagonal(up, False)
    return up


#: Share of a robot's predicted links silent from which it is going quiet, not jammed.
QUIET_SHARE = 0.5


def detect_jamming(
    positions_m: np.ndarray,
    quality: np.ndarray,
    team_index: np.ndarray,
    links: LinkModel,
    min_weight: float = DEFAULT_MIN_WEIGHT,
    ignore: Iterable[int] = (),
    slack_m: np.ndarray | None = None,
) -> list[tuple[int, int]]:
    """Links clearly inside range at the reported positions that neither end hears.

    A link whose model weight is at least ``min_weight`` (default 0.1, five standard
    deviations of 0.02 quality noise above "not heard") and for which ``Q[i, j]``
    and ``Q[j, i]`` are both 0. A weak edge link that fades out is not jamming.
    Pass flooded and spoofed robots in ``ignore``: a flooded robot silences all its
    links, and a spoofed fix predicts links that are not there. A robot with at least 2
    and at least :data:`QUIET_SHARE` of its predicted links silent is going quiet (a flood
    while the tables fade, before :func:`detect_flooding` sees it silent both ways): its
    links are not judged either. A jammer silences one link, the others of both ends heard.

    Parameters
    ----------
    positions_m : numpy.ndarray
        (n, 3) reported ENU fixes, metres.
    quality : numpy.ndarray
        (n, n) measured qualities, 0 = not heard.
    team_index : numpy.ndarray
        (n,) team labels; ``links`` their laws.
    min_weight : float
        Smallest model weight of a link that must be heard.
    ignore : iterable of int
        Robots whose links are not judged.
    slack_m : numpy.ndarray, optional
        (n, n) metres the pair may have moved apart since the tables (see
        :func:`expected_links`).

    Returns
    -------
    list of tuple of int
        ``(i, j)`` with ``i < j``, sorted.
    """
    q = np.asarray(quality, dtype=float)
    up = expected_links(positions_m, team_index, links, min_weight, slack_m)
    silent = (q <= 0.0) & (q.T <= 0.0)
    skip = set(int(k) for k in ignore)
    quiet = (up & silent).sum(axis=1)  # a robot going quiet: flooded (or its radio down)
    skip |= set(np.flatnonzero((quiet >= 2) & (quiet >= QUIET_SHARE * up.sum(axis=1))).tolist())
    return [(int(i), int(j)) for i, j in zip(*np.nonzero(np.triu(up & silent, 1)), strict=True)
            if int(i) not in skip and int(j) not in skip]


def detect_flooding(
    quality: np.ndarray, alive: np.ndarray, expected: np.ndarray
) -> list[int]:
    """Robots whose C2 answers but whose mesh radio is silent both ways.

    Robot ``i`` is flooded when ``alive[i]``, it hears no one (row ``i`` of ``Q`` all
    0), no one hears it (column ``i`` all 0) and the model predicts at least one link
    for it (``expected[i, j]`` for some ``j != i``, e.g. from :func:`expected_links`).
    A robot with no predicted link is silent for a reason and not flooded; a robot
    whose C2 is gone is lost, not flooded.

    Parameters
    ----------
    quality : numpy.ndarray
        (n, n) measured qualities, 0 = not heard.
    alive : numpy.ndarray
        (n,) bool, whether each robot's C2 still answers.
    expected : numpy.ndarray
        (n, n) bool, links the model predicts at the reported positions.

    Returns
    -------
    list of int
        Indices, ascending.
    """
    q = np.asarray(quality, dtype=float).copy()
    e = np.asarray(expected, dtype=bool).copy()
    live = np.asarray(alive, dtype=bool).reshape(-1)
    n = live.shape[0]
    if q.shape != (n, n) or e.shape != (n, n):
        raise ValueError(f"quality and expected must be ({n}, {n})")
    np.fill_diagonal(q, 0.0)
    np.fill_diagonal(e, False)
    silent = ~(q > 0).any(axis=1) & ~(q > 0).any(axis=0)
    return [int(i) for i in np.nonzero(live & silent & (e | e.T).any(axis=1))[0]]
