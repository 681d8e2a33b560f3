"""The paper's link-weight law (eq. `law`), its derivative and weight matrices."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LinkParams:
    """Parameters of one link law: full strength below ``rho1_m``, none beyond ``rho2_m``."""

    rho1_m: float
    rho2_m: float
    alpha: float

    def __post_init__(self) -> None:
        if not (0.0 <= self.rho1_m < self.rho2_m):
            raise ValueError(f"need 0 <= rho1_m < rho2_m, got {self.rho1_m}, {self.rho2_m}")
        if self.alpha < 0.0:
            raise ValueError(f"alpha must be >= 0, got {self.alpha}")


@dataclass(frozen=True)
class LinkModel:
    """Link laws of a two-layer network: inside a team and across teams."""

    same_team: LinkParams
    cross_team: LinkParams


def _law(d: np.ndarray | float, rho1: np.ndarray | float, rho2: np.ndarray | float,
         alpha: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """The link law and its slope, elementwise: the one place eq. `law` is written."""
    d = np.asarray(d, dtype=float)
    span = rho2 - rho1
    mid = np.exp(-alpha * (d - rho1) / span)
    w = np.where(d < rho1, 1.0, np.where(d <= rho2, mid, 0.0))
    slope = np.where((d >= rho1) & (d <= rho2), -alpha / span * mid, 0.0)
    return w, slope


def weight(distance_m: np.ndarray | float, params: LinkParams) -> np.ndarray:
    """Link weight of eq. `law`.

    Parameters
    ----------
    distance_m : array_like
        Distances ``||x_i - x_j||`` in metres, any shape.
    params : LinkParams
        The law's ``rho1_m``, ``rho2_m`` and ``alpha``.

    Returns
    -------
    numpy.ndarray
        Weights in [0, 1], same shape as ``distance_m``: 1 below rho1,
        ``exp(-alpha (d - rho1) / (rho2 - rho1))`` on [rho1, rho2], 0 beyond rho2.
    """
    return _law(distance_m, params.rho1_m, params.rho2_m, params.alpha)[0]


def weight_derivative(distance_m: np.ndarray | float, params: LinkParams) -> np.ndarray:
    """Derivative ``dw/dd`` of :func:`weight` with respect to distance (1/m).

    Zero below rho1 and beyond rho2, ``-alpha / (rho2 - rho1) * w`` on [rho1, rho2]
    (the right derivative at rho1, as the paper's linearisation uses it).

    Parameters
    ----------
    distance_m : array_like
        Distances in metres, any shape.
    params : LinkParams
        The link law.

    Returns
    -------
    numpy.ndarray
        Same shape as ``distance_m``.
    """
    return _law(distance_m, params.rho1_m, params.rho2_m, params.alpha)[1]


def pair_law(distance_m: np.ndarray, same_team: np.ndarray,
             model: LinkModel) -> tuple[np.ndarray, np.ndarray]:
    """Weights and slopes ``dw/dd`` of a list of pairs in one pass of the law.

    Parameters
    ----------
    distance_m : numpy.ndarray
        (pairs,) distances in metres.
    same_team : numpy.ndarray
        (pairs,) True for a pair inside one team (``model.same_team``'s law), else the
        cross-team law.
    model : LinkModel
        The two laws.

    Returns
    -------
    weight, slope : numpy.ndarray
        (pairs,) each, as :func:`weight` and :func:`weight_derivative`.
    """
    a, b = model.same_team, model.cross_team
    return _law(distance_m, np.where(same_team, a.rho1_m, b.rho1_m),
                np.where(same_team, a.rho2_m, b.rho2_m), np.where(same_team, a.alpha, b.alpha))


def pair_params(team_index: np.ndarray, model: LinkModel) -> tuple[np.ndarray, ...]:
    """Per-pair ``(rho1, rho2, alpha)`` matrices, each (n, n), from team membership."""
    t = np.asarray(team_index)
    same = t[:, None] == t[None, :]
    s, c = model.same_team, model.cross_team
    return (
        np.where(same, s.rho1_m, c.rho1_m),
        np.where(same, s.rho2_m, c.rho2_m),
        np.where(same, s.alpha, c.alpha),
    )


def weights_at(distance_m: np.ndarray, team_index: np.ndarray, model: LinkModel) -> np.ndarray:
    """Weights (n, n) of every pair at the given pair distances (n, n), e.g. distances with a
    slack added; the diagonal is the law at its distance (0 m: 1)."""
    return _law(distance_m, *pair_params(team_index, model))[0]


def distance_matrix(positions_m: np.ndarray) -> np.ndarray:
    """Euclidean distances (n, n) between the rows of ``positions_m`` (n, 3)."""
    x = np.asarray(positions_m, dtype=float)
    diff = x[:, None, :] - x[None, :, :]
    return np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))


def weight_matrix(
    positions_m: np.ndarray, team_index: np.ndarray, model: LinkModel
) -> np.ndarray:
    """Weighted adjacency (n, n) of the whole network, zero diagonal.

    Parameters
    ----------
    positions_m : numpy.ndarray
        (n, 3) ENU positions in metres.
    team_index : numpy.ndarray
        (n,) team label of each robot; equal labels use ``model.same_team``.
    model : LinkModel
        Same-team and cross-team link laws.
    """
    w, _ = weights_and_slopes(positions_m, team_index, model)
    return w


def weights_and_slopes(
    positions_m: np.ndarray, team_index: np.ndarray, model: LinkModel
) -> tuple[np.ndarray, np.ndarray]:
    """Weights (n, n) and their distance derivatives ``dw/dd`` (n, n), zero diagonal."""
    d = distance_matrix(positions_m)
    rho1, rho2, alpha = pair_params(team_index, model)
    w, slope = _law(d, rho1, rho2, alpha)
    np.fill_diagonal(w, 0.0)
    np.fill_diagonal(slope, 0.0)
    return w, slope
