"""The landmark baseline's kriging candidate (surrogate.kriging): its likelihood's gradient,
its choice over polynomials where a landmark is smooth in many inputs, and its evaluation in
torch and stacked across members as in numpy."""

import numpy as np
import pytest
import torch

from surrogate import landmarks
from surrogate.kriging import LENGTH_BOUNDS, _nll, fit_gp, gp_value, gp_weights
from surrogate.landmarks import baseline_value, landmark_baseline


def _smooth(z):
    """A smooth function of five inputs that no low-degree polynomial is (closed form)."""
    return np.exp(0.4 * z[:, 0]) * np.sin(1.3 * z[:, 1]) + 0.3 * z[:, 2] * z[:, 3] / (1 + z[:, 4] ** 2) + 0.2 * z[:, 4]


def _value(b, z):
    return baseline_value(z, *(np.array(b[k]) if k != "l_poly_degree" else b[k]
                               for k in ("l_poly", "l_poly_degree", "l_kink_axis", "l_kink_at", "l_kink_w")),
                          tuple(np.array(b[k]) for k in ("l_gp_z", "l_gp_scale", "l_gp_weight")))


def test_the_likelihood_gradient_is_the_finite_difference_one():
    """Reference: central differences of the negative log marginal likelihood itself."""
    rng = np.random.default_rng(0)
    z = rng.normal(size=(30, 3))
    r = np.sin(z[:, 0]) + 0.1 * z[:, 1] ** 2
    sq = (z.T[:, :, None] - z.T[:, None, :]) ** 2
    theta = np.array([0.1, -0.3, 0.5, -0.2, -3.0])
    _, grad = _nll(theta, sq, r)
    h = 1e-6
    num = [(_nll(theta + h * e, sq, r)[0] - _nll(theta - h * e, sq, r)[0]) / (2 * h) for e in np.eye(5)]
    np.testing.assert_allclose(grad, num, rtol=1e-5, atol=1e-6)


def test_kriging_is_chosen_for_a_smooth_landmark_of_five_inputs_and_beats_every_polynomial(monkeypatch):
    """Reference: the closed form :func:`_smooth` at new designs.  From 250 designs of five
    inputs, the baseline's cross-validated choice is kriging, 3x closer at new designs than the
    choice among polynomials up to quartic (and kinks) it makes without the kriging candidate;
    a landmark that is a quadratic keeps its exact polynomial; an inert input gets a length
    scale at the box's top (automatic relevance determination)."""
    rng = np.random.default_rng(1)
    z, zt = rng.uniform(-1.7, 1.7, (250, 6)), rng.uniform(-1.5, 1.5, (300, 6))  # input 5 is inert

    def quad(z):
        return 0.2 + 0.5 * z[:, 0] - 0.3 * z[:, 1] * z[:, 2] + 0.1 * z[:, 3] ** 2

    ln = np.stack([_smooth(z), quad(z)], 1)
    b = landmark_baseline(z, ln, max_degree=4)
    assert b["l_fit"][0].startswith("kriging") and not b["l_fit"][1].startswith("kriging"), b["l_fit"]
    scale = np.array(b["l_gp_scale"])
    assert scale[5, 0] == pytest.approx(1 / LENGTH_BOUNDS[1], rel=1e-3)
    assert not scale[:, 1].any()
    err = np.abs(_value(b, zt) - np.stack([_smooth(zt), quad(zt)], 1)).mean(0)
    assert err[1] < 1e-3
    monkeypatch.setattr(landmarks, "GP_MIN_DESIGNS", 10**9)
    poly = landmark_baseline(z, ln, max_degree=4)
    assert not any(f.startswith("kriging") for f in poly["l_fit"]) and not np.array(poly["l_gp_z"]).size
    err_poly = np.abs(_value(poly, zt)[:, 0] - _smooth(zt)).mean()
    assert err[0] < err_poly / 3, (err[0], err_poly)


def test_the_process_in_torch_and_stacked_over_members_is_the_numpy_one():
    """Reference: the numpy evaluation.  float32 torch inputs give the float64 value (the
    weights are large and of both signs: the sum is done in float64); two members with
    different numbers of designs stacked (the shorter padded with zero weights) give each
    member's own value; rows beyond one chunk are evaluated like the first."""
    rng = np.random.default_rng(2)
    z = rng.uniform(-1.5, 1.5, (60, 3))
    r = np.sin(2 * z[:, 0]) * z[:, 1]
    hyp = fit_gp(z, r)
    w = gp_weights(z, r, hyp)
    zq = rng.uniform(-1.5, 1.5, (9000, 3))  # more than one chunk
    ref = gp_value(zq, z, hyp["scale"][:, None], w[:, None])[:, 0]
    np.testing.assert_allclose(ref[:50], np.sin(2 * zq[:50, 0]) * zq[:50, 1], atol=0.05)
    t = gp_value(torch.tensor(zq, dtype=torch.float32), torch.tensor(z), torch.tensor(hyp["scale"])[:, None],
                 torch.tensor(w)[:, None])
    assert t.dtype == torch.float32
    np.testing.assert_allclose(t[:, 0].numpy(), ref, atol=1e-5)
    hyp2 = fit_gp(z[:40], r[:40])
    w2 = gp_weights(z[:40], r[:40], hyp2)
    ref2 = gp_value(zq, z[:40], hyp2["scale"][:, None], w2[:, None])[:, 0]
    gz = np.stack([z, np.concatenate([z[:40], np.zeros((20, 3))])])
    gw = np.stack([w, np.concatenate([w2, np.zeros(20)])])[..., None]
    gs = np.stack([hyp["scale"], hyp2["scale"]])[..., None]
    stacked = gp_value(torch.tensor(zq, dtype=torch.float32).expand(2, -1, -1), torch.tensor(gz),
                       torch.tensor(gs), torch.tensor(gw))
    np.testing.assert_allclose(stacked[0, :, 0].numpy(), ref, atol=1e-5)
    np.testing.assert_allclose(stacked[1, :, 0].numpy(), ref2, atol=1e-5)
