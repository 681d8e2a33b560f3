"""Metrics of a lambda_2 series: when the game reached its equilibrium, how it took an attack."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from groundstation.model.graph import DISCONNECTED


def converged_at(before: Sequence[float], after: Sequence[float], rounds: int, tolerance: float,
                 connecting: Sequence[bool] | None = None) -> int | None:
    """First update k after which a whole round of ``rounds`` slots brings no improvement.

    Update i (1-based) improves when ``after - before > tolerance * max(before, 1e-9)``
    (a relative gain) or when it closed gaps of a disconnected network.

    Parameters
    ----------
    before, after : sequence of float
        lambda_2 before and after each update (equal lengths). A series of values after
        each update gives ``before = [initial, *after[:-1]]``.
    rounds : int
        Slots of one round (every team plays once).
    tolerance : float
        Relative gain below which an update brought nothing.
    connecting : sequence of bool, optional
        Per update, True if it was connecting a disconnected network (always a gain).

    Returns
    -------
    int or None
        k, so that updates k + 1 .. k + rounds all brought nothing; 0 means the start
        already was an equilibrium; None means no such round was seen.
    """
    if len(before) != len(after):
        raise ValueError(f"before and after differ in length ({len(before)} != {len(after)})")
    if rounds < 1:
        raise ValueError(f"rounds must be >= 1, got {rounds}")
    links = connecting if connecting is not None else [False] * len(after)
    flags = [bool(c) or (b - a) > tolerance * max(a, DISCONNECTED)
             for a, b, c in zip(before, after, links, strict=True)]
    for k in range(0, len(flags) - rounds + 1):
        if not any(flags[k:k + rounds]):
            return k
    return None


@dataclass(frozen=True)
class Resilience:
    """How a lambda_2 series took an attack.

    ``pre_attack`` is lambda_2 just before the onset, ``drop_at_onset`` its loss
    in the first attacked update, ``worst`` the lowest value from the onset on,
    ``updates_to_recover`` the updates after the onset until lambda_2 is back to
    ``recover_fraction`` of ``pre_attack`` (None: never), ``recovered_fraction``
    the last value over ``pre_attack``.
    """

    onset_update: int
    pre_attack: float
    drop_at_onset: float
    worst: float
    updates_to_recover: int | None
    recovered_fraction: float


def resilience(lambda2: np.ndarray, onset_update: int, initial: float,
               recover_fraction: float = 0.95) -> Resilience:
    """Resilience of ``lambda2`` (values after updates 1..N) to an attack at ``onset_update``.

    Parameters
    ----------
    lambda2 : numpy.ndarray
        (N,) lambda_2 after each update; entry k - 1 belongs to update k.
    onset_update : int
        First attacked update, 1-based.
    initial : float
        lambda_2 before update 1 (the pre-attack value when the onset is update 1).
    recover_fraction : float
        Share of the pre-attack value that counts as recovered.
    """
    series = np.asarray(lambda2, dtype=float)
    if not 1 <= onset_update <= len(series):
        raise ValueError(f"onset_update {onset_update} outside 1..{len(series)}")
    pre = initial if onset_update == 1 else float(series[onset_update - 2])
    after = series[onset_update - 1:]
    recover = None
    for offset, value in enumerate(after):
        if value >= recover_fraction * pre:
            recover = offset
            break
    fraction = float(after[-1] / pre) if pre > 0 else float("nan")
    return Resilience(onset_update, pre, pre - float(after[0]), float(after.min()), recover,
                      fraction)
