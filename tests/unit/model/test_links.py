"""Link-weight law of eq. `law` and its derivative."""

import numpy as np
import pytest

from groundstation.model.links import (
    LinkModel,
    LinkParams,
    weight,
    weight_derivative,
    weight_matrix,
    weights_and_slopes,
)

SAME = LinkParams(1.0, 3.0, 5.0)
CROSS = LinkParams(1.5, 5.0, 4.0)


def test_weight_is_one_below_rho1_and_zero_beyond_rho2():
    assert weight(0.0, SAME) == 1.0
    assert weight(0.999, SAME) == 1.0
    assert weight(3.0001, SAME) == 0.0
    assert weight(10.0, SAME) == 0.0


def test_weight_at_the_band_edges_and_between():
    assert weight(1.0, SAME) == pytest.approx(1.0)
    assert weight(3.0, SAME) == pytest.approx(np.exp(-5.0))
    assert weight(2.0, SAME) == pytest.approx(np.exp(-2.5))
    assert weight(3.25, CROSS) == pytest.approx(np.exp(-4.0 * 1.75 / 3.5))


def test_derivative_matches_finite_differences_inside_the_band():
    d = np.linspace(1.05, 2.95, 25)
    h = 1e-6
    numeric = (weight(d + h, SAME) - weight(d - h, SAME)) / (2 * h)
    np.testing.assert_allclose(weight_derivative(d, SAME), numeric, rtol=1e-5)


def test_derivative_is_zero_outside_the_band():
    assert weight_derivative(0.5, SAME) == 0.0
    assert weight_derivative(3.5, SAME) == 0.0


def test_invalid_parameters_are_refused():
    with pytest.raises(ValueError, match="rho1_m < rho2_m"):
        LinkParams(3.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="alpha"):
        LinkParams(1.0, 3.0, -1.0)


def test_weight_matrix_uses_same_and_cross_team_laws():
    model = LinkModel(SAME, CROSS)
    x = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 4.0, 0.0]])
    w = weight_matrix(x, np.array([0, 0, 1]), model)
    assert w[0, 1] == pytest.approx(np.exp(-2.5))          # same team at 2 m
    assert w[0, 2] == pytest.approx(np.exp(-4.0 * 2.5 / 3.5))  # cross team at 4 m
    assert w[1, 2] == pytest.approx(np.exp(-4.0 * (np.sqrt(20.0) - 1.5) / 3.5))  # sqrt(20) m
    np.testing.assert_allclose(w, w.T)
    assert np.all(np.diag(w) == 0)


def test_cross_team_link_reaches_further_than_same_team():
    model = LinkModel(SAME, CROSS)
    x = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 0.0]])
    assert weight_matrix(x, np.array([0, 0]), model)[0, 1] == 0.0
    assert weight_matrix(x, np.array([0, 1]), model)[0, 1] > 0.0


def test_slopes_are_the_law_derivative():
    model = LinkModel(SAME, CROSS)
    x = np.array([[0.0, 0.0, 0.0], [1.7, 0.0, 0.0], [0.0, 2.5, 1.0]])
    t = np.array([0, 0, 1])
    _, s = weights_and_slopes(x, t, model)
    assert s[0, 1] == pytest.approx(float(weight_derivative(1.7, SAME)))
    assert s[0, 2] == pytest.approx(float(weight_derivative(np.hypot(2.5, 1.0), CROSS)))
