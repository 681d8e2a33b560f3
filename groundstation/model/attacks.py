"""Worst-case attack targets of section VI, with the paper's bound and the exact outcome."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from groundstation.model.graph import fiedler, lambda2, laplacian
from groundstation.model.vocab import AttackKind


@dataclass(frozen=True)
class Candidate:
    """One possible attack target, scored as in the paper and checked exactly.

    ``target`` is a node index (gps, dos) or an index pair (jam). ``score`` is the
    paper's criterion (weighted degree, ``w_ij (u_i - u_j)^2`` or its sum over
    ``j``); ``bound`` is the paper's estimate of lambda_2 after the attack
    (``lambda_2 - score`` for jam and dos, unchanged for gps); ``exact_lambda2``
    is lambda_2 recomputed after the attack (for gps, immediately after it: the
    damage of a frozen robot shows only in the planners' later moves).
    """

    kind: AttackKind
    target: int | tuple[int, int]
    score: float
    bound: float
    exact_lambda2: float


def gps_candidates(adjacency: np.ndarray) -> list[Candidate]:
    """Every robot as a GPS-spoofing victim, scored by weighted degree ``sum_j w_ij``."""
    a = np.asarray(adjacency, dtype=float)
    lam = lambda2(a)
    degree = a.sum(axis=1)
    return [Candidate(AttackKind.GPS, i, float(degree[i]), lam, lam) for i in range(a.shape[0])]


def jam_candidates(adjacency: np.ndarray) -> list[Candidate]:
    """Every existing link (i < j, w_ij > 0) scored by ``w_ij (u_i - u_j)^2``.

    The bound ``lambda_2 - w_ij (u_i - u_j)^2`` is a true upper bound on the exact
    lambda_2 after cutting the link (Courant-Fischer with the old Fiedler vector).
    """
    a = np.asarray(adjacency, dtype=float)
    lam, u = fiedler(laplacian(a))
    out = []
    n = a.shape[0]
    for i in range(n):
        for j in range(i + 1, n):
            if a[i, j] > 0.0:
                score = float(a[i, j] * (u[i] - u[j]) ** 2)
                exact = lambda2(a, cut_links=[(i, j)])
                out.append(Candidate(AttackKind.JAM, (i, j), score, lam - score, exact))
    return out


def dos_candidates(adjacency: np.ndarray) -> list[Candidate]:
    """Every robot as a DoS victim, scored by ``sum_j w_ij (u_i - u_j)^2``.

    The exact value is lambda_2 of the remaining n - 1 robots. Unlike jamming,
    the paper's ``lambda_2 - score`` is then an estimate, not a bound: removing
    a node also removes its row and column from the Laplacian.
    """
    a = np.asarray(adjacency, dtype=float)
    lam, u = fiedler(laplacian(a))
    diff2 = (u[:, None] - u[None, :]) ** 2
    scores = (a * diff2).sum(axis=1)
    return [
        Candidate(AttackKind.DOS, i, float(scores[i]), lam - float(scores[i]),
                  lambda2(a, removed=[i]))
        for i in range(a.shape[0])
    ]


CANDIDATES = {AttackKind.GPS: gps_candidates, AttackKind.JAM: jam_candidates,
              AttackKind.DOS: dos_candidates}


def candidates(kind: AttackKind | str, adjacency: np.ndarray) -> list[Candidate]:
    """All candidates of attack ``kind`` (gps, jam or dos)."""
    try:
        return CANDIDATES[AttackKind(kind)](adjacency)
    except ValueError:
        raise ValueError(f"unknown attack kind {kind!r}; expected gps, jam or dos") from None


def worst_case(kind: AttackKind | str, adjacency: np.ndarray) -> Candidate:
    """The paper's worst-case target: the candidate of largest score (first on ties).

    Raises
    ------
    ValueError
        If there is nothing to attack (a jam on a network without links).
    """
    found = candidates(kind, adjacency)
    if not found:
        raise ValueError(f"no {kind} target: the network has no links")
    return max(found, key=lambda c: c.score)


def truly_worst(kind: AttackKind | str, adjacency: np.ndarray) -> Candidate:
    """The candidate with the lowest exact lambda_2 after the attack (brute force)."""
    found = candidates(kind, adjacency)
    if not found:
        raise ValueError(f"no {kind} target: the network has no links")
    return min(found, key=lambda c: c.exact_lambda2)
