"""Resilience metrics of a lambda_2 series under attack."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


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
