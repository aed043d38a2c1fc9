"""Slip models against the exact Fukui–Kaneko flow rates (spec §2) and their limits."""

import numpy as np
import pytest

from physics.slip import SQRT_PI, flow_factor, poiseuille_flow_rate

# exact linearized-Boltzmann values quoted in the spec (Fukui & Kaneko)
EXACT = {0.01: 3.0497, 0.1: 2.0327, 1.0: 1.5384, 10.0: 2.7638, 100.0: 17.685}


@pytest.mark.parametrize("D,exact", EXACT.items())
def test_fk_fit_within_0p6_percent_of_exact(D, exact):
    assert abs(poiseuille_flow_rate(D) / exact - 1) < 0.006


def test_vectorized_and_limits():
    D = np.logspace(-4, 4, 200).reshape(20, 10)
    q = poiseuille_flow_rate(D)
    assert q.shape == D.shape and np.all(q > 0)
    # continuum limit: Qbar -> 1 as D -> inf; first order: Qbar = 1 + 3 sqrt(pi) / D
    qbar, _ = flow_factor(np.array([1e6]), "fk")
    assert abs(qbar[0] - 1) < 1e-5
    np.testing.assert_allclose(poiseuille_flow_rate(D, "first_order"), D / 6 + SQRT_PI / 2)
    np.testing.assert_allclose(poiseuille_flow_rate(D, "continuum"), D / 6)


def test_fk_continuous_at_piece_joins_and_below_fit_range():
    # the three-piece fit has small jumps at D = 0.15 and 5 (it is a fit); they stay
    # within the fit's 0.6 % accuracy; the free-molecular continuation at D = 0.01 is exact
    for D in (0.15, 5.0):
        lo, hi = poiseuille_flow_rate(np.array([D * (1 - 1e-12), D]))
        assert abs(hi / lo - 1) < 0.006
    lo, hi = poiseuille_flow_rate(np.array([0.01 * (1 - 1e-12), 0.01]))
    assert abs(hi / lo - 1) < 1e-9
    # free-molecular asymptote: slope -1/sqrt(pi) in ln D
    q1, q2 = poiseuille_flow_rate(np.array([1e-4, 1e-5]))
    assert abs((q2 - q1) / np.log(10) - 1 / SQRT_PI) < 1e-12


@pytest.mark.parametrize("model", ["fk", "first_order", "continuum"])
def test_flow_factor_derivative_matches_finite_differences(model):
    D = np.logspace(-3, 3, 61) * 1.001  # avoid the fit's piece boundaries
    _, d = flow_factor(D, model)
    eps = 1e-6 * D
    fd = (flow_factor(D + eps, model)[0] - flow_factor(D - eps, model)[0]) / (2 * eps)
    np.testing.assert_allclose(d, fd, rtol=1e-5, atol=1e-10)


def test_bad_input():
    with pytest.raises(ValueError, match="unknown slip model 'bgk'"):
        poiseuille_flow_rate(1.0, "bgk")
    with pytest.raises(ValueError, match="must be > 0, got -1"):
        poiseuille_flow_rate(np.array([1.0, -1.0]))
