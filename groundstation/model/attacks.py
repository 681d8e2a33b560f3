"""The attack kinds, one row each: what they aim at, their worst-case candidates (section VI,
with the paper's bound and the exact outcome) and what they do to the network."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from groundstation.model.faults import Faults
from groundstation.model.graph import fiedler, lambda2, laplacian


class AttackKind(StrEnum):
    """The paper's three attacks: GPS spoofing (frozen robot), jamming (cut link), DoS (removed robot)."""

    GPS = "gps"
    JAM = "jam"
    DOS = "dos"


class TargetShape(StrEnum):
    """What one attack aims at: a vehicle, or a link (two vehicles)."""

    VEHICLE = "vehicle"
    LINK = "link"

    @property
    def size(self) -> int:
        """How many vehicles name a target of this shape."""
        return 2 if self is TargetShape.LINK else 1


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


Target = int | tuple[int, int]


@dataclass(frozen=True)
class AttackModel:
    """One attack kind as the model knows it: the shape of its ``target``, its worst-case
    ``candidates`` (adjacency in, every :class:`Candidate` out) and its ``effect`` on the
    network (a resolved target in, the :class:`~groundstation.model.faults.Faults` it
    causes out)."""

    kind: AttackKind
    target: TargetShape
    candidates: Callable[[np.ndarray], list[Candidate]]
    effect: Callable[[Target], Faults]


#: Every attack kind, one row each: the one table the model reads.
ATTACKS: dict[AttackKind, AttackModel] = {m.kind: m for m in (
    AttackModel(AttackKind.GPS, TargetShape.VEHICLE, gps_candidates,
                lambda i: Faults(frozen=(i,))),
    AttackModel(AttackKind.JAM, TargetShape.LINK, jam_candidates,
                lambda ij: Faults(cut_links=(ij,))),
    AttackModel(AttackKind.DOS, TargetShape.VEHICLE, dos_candidates,
                lambda i: Faults(removed=(i,))),
)}


def attack_model(kind: AttackKind | str) -> AttackModel:
    """The row of ``kind``.

    Raises
    ------
    ValueError
        For a kind that is not in :data:`ATTACKS`, naming the known ones.
    """
    try:
        return ATTACKS[AttackKind(kind)]
    except ValueError:
        raise ValueError(f"unknown attack kind {kind!r}; expected "
                         f"{', '.join(ATTACKS)}") from None


def candidates(kind: AttackKind | str, adjacency: np.ndarray) -> list[Candidate]:
    """All candidates of attack ``kind`` (a key of :data:`ATTACKS`)."""
    return attack_model(kind).candidates(adjacency)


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
