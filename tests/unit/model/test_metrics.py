"""Resilience metrics of a lambda_2 series."""

import numpy as np
import pytest

from groundstation.model.metrics import resilience


def test_drop_worst_and_recovery():
    series = np.array([1.0, 2.0, 3.0, 1.5, 2.0, 2.9, 3.0])
    r = resilience(series, onset_update=4, initial=0.5)
    assert r.pre_attack == 3.0
    assert r.drop_at_onset == pytest.approx(1.5)
    assert r.worst == 1.5
    assert r.updates_to_recover == 2      # 2.9 >= 0.95 * 3
    assert r.recovered_fraction == pytest.approx(1.0)


def test_never_recovers():
    r = resilience(np.array([4.0, 4.0, 1.0, 1.0]), onset_update=3, initial=3.0)
    assert r.updates_to_recover is None
    assert r.recovered_fraction == pytest.approx(0.25)


def test_onset_at_first_update_uses_the_initial_value():
    r = resilience(np.array([1.0, 2.0]), onset_update=1, initial=2.0)
    assert r.pre_attack == 2.0 and r.drop_at_onset == pytest.approx(1.0)


def test_onset_outside_series_is_an_error():
    with pytest.raises(ValueError, match="onset_update"):
        resilience(np.array([1.0]), onset_update=3, initial=1.0)
