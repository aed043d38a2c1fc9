"""The singular-point engine (physics.singular.solve_singular) and the boundary continuation
(physics.diagram.continue_boundary) on closed-form problems (issue 16).

References, all closed form: the spring-adhesion model's fold d_f = (2A/k)^(1/3) (no
contact term; with it, the root of p'(d) = 0 by bracketing), its roll mode's pitchfork
d_r = (beta/kappa0)^(1/3) on the symmetric branch, and the cusp's normal form t + lam x -
x^3, whose folds t = -+(2 lam/3) sqrt(lam/3) meet at lam = 0.  Convergence is checked as
Newton's: quadratic (the error squared from one iteration to the next)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from problems import cusp_singular, mixed, roll_mode_singular, spring_adhesion_problem
from scipy.optimize import brentq

from physics.diagram import continue_boundary
from physics.folds import FoldResult
from physics.singular import FoldSettings, continue_singular, solve_singular

K, H0, A = 1.0, 10.0, 2.0


def _on_branch_start(d, p_of_d, r=0.0):
    """The state (z, r, p) on the r = 0 branch at spacing d."""
    p = p_of_d(d)
    return np.array([d + p, r, p])


def _quadratic(errors):
    """Each error at most ~ C e^2 of the one before, once below 1e-2 (Newton's rate)."""
    e = [x for x in errors if x > 1e-13]
    pairs = [(a, b) for a, b in zip(e, e[1:]) if a < 1e-2]
    return len(pairs) > 0 and all(b <= 10 * a * a for a, b in pairs)


def test_a_fold_along_a_mixed_mode_to_machine_precision():
    """The spring-adhesion fold with a stable roll mode (beta = 1: roll stiffness 0.75 there),
    in mixed unknowns and equations so the null vector is not an axis: from a start 0.3
    below the fold in t, to 1e-12, quadratically."""
    _, p_of_d, _ = spring_adhesion_problem(K, H0, A, C=0.0)
    d_f = (2 * A / K) ** (1 / 3)
    p_f = p_of_d(d_f)
    Q = np.array([[1.0, 0.6], [-0.4, 1.2]])
    M = np.array([[0.7, 0.5], [-0.3, 1.1]])
    prob = mixed(roll_mode_singular(K, H0, A, C=0.0, kappa0=1.0, beta=1.0), Q, M)
    x0 = _on_branch_start(2.3, p_of_d)  # p(2.3) is 0.3 below p_f
    assert 0.25 < p_f - x0[2] < 0.35
    T = np.eye(3)
    T[:2, :2] = Q
    y0 = np.linalg.solve(T, x0)
    r = solve_singular(prob, y0, FoldSettings(radius=0.1, max_radius=1.0))
    assert r.converged and r.kind == "fold", r.message
    x = T @ r.state
    assert abs(x[2] - p_f) < 1e-12 and abs(x[0] - x[2] - d_f) < 1e-10 and abs(x[1]) < 1e-12
    assert r.iterations <= 10
    y_f = np.linalg.solve(T, np.array([d_f + p_f, 0.0, p_f]))
    errors = [np.abs(h - y_f).max() for h in _iterates(prob, y0, FoldSettings(radius=0.1, max_radius=1.0))]
    assert _quadratic(errors), errors


def _iterates(prob, z0, settings):
    """The engine's iterates, one per iteration (max_iter = 1, 2, ...: each run repeats the
    one before, the engine being deterministic)."""
    out = []
    for m in range(1, 12):
        r = solve_singular(prob, z0, FoldSettings(**{**settings.__dict__, "max_iter": m}))
        out.append(r.state)
        if r.converged:
            break
    return out


def test_the_fold_system_follows_the_folds_mode_not_a_softer_one():
    """With the contact term (C = 0.01) and a roll mode that turns unstable first (beta =
    27: the pitchfork at d_r = 3 lies above the fold at d_f ~ 1.58 on the branch), the fold
    system started beside the pitchfork (d = 3.1, where the roll mode is the softer: the
    smallest singular vector would border with it) still converges to the fold (bordering
    from the branch tangent), while the symmetric system (mode = roll) converges to the
    pitchfork."""
    _, p_of_d, dp_dd = spring_adhesion_problem(K, H0, A, C=0.01)
    d_f = brentq(dp_dd, 1.2, 2.5)
    prob = roll_mode_singular(K, H0, A, C=0.01, kappa0=1.0, beta=27.0)
    start = _on_branch_start(3.1, p_of_d)  # roll stiffness 0.09 there, the lift's 0.87
    fold = solve_singular(prob, start, FoldSettings(radius=0.1, max_radius=1.0))
    assert fold.converged and fold.kind == "fold", fold.message
    assert abs(fold.state[2] - p_of_d(d_f)) < 1e-12 and abs(fold.state[1]) < 1e-12
    start = _on_branch_start(3.4, p_of_d)
    bp = solve_singular(prob, start, FoldSettings(), mode=1)
    assert bp.converged and bp.kind == "branch point (symmetric)", bp.message
    d_r = 27.0 ** (1 / 3)
    assert abs(bp.state[2] - p_of_d(d_r)) < 1e-12 and abs(bp.state[0] - bp.state[2] - d_r) < 1e-12
    assert bp.state[1] == 0.0  # the symmetric subspace: roll held at 0
    assert bp.iterations <= 12


def test_no_singular_point_is_said_not_raised():
    """The cusp's normal form past the cusp (lam < 0) has no fold: unconverged, a message;
    a mode index out of range is an error naming it."""
    r = solve_singular(cusp_singular(-0.5), np.array([0.1, 0.0]), FoldSettings(max_iter=8))
    assert not r.converged and r.message
    with pytest.raises(ValueError, match="mode must be an index of q in \\[0, 1\\), got 1"):
        solve_singular(cusp_singular(1.0), np.array([0.1, 0.0]), mode=1)


def _locate(problem, start, settings):
    """physics.singular on a closed-form problem as continue_boundary's ``locate``."""
    r = solve_singular(problem, np.asarray(start, float), settings or FoldSettings(radius=0.1, max_radius=1.0))
    z = r.state
    eq = type("Point", (), {"state": z, "min_spacing_nm": problem.spacing(z)})()
    return FoldResult(r.converged, float(z[-1]) if r.converged else math.nan, eq, r.iterations, r.iterations,
                      r.message, r.history, r.kind)


def _cusp_fold(lam):
    x = math.sqrt(lam / 3)
    return x, -2 * lam / 3 * x


def test_a_fold_continued_in_a_second_parameter_ends_at_the_cusp():
    """The fold x = sqrt(lam/3) of t + lam x - x^3 followed from lam = 1 down to -0.5: every
    point on the closed-form curve, and the curve reported as ended at lam = 0 or just above
    (the cusp: no fold below it; at lam = 0 itself the fold is degenerate, t = -x^3, and
    Newton converges only linearly), not continued into lam < 0."""
    lams = np.round(np.arange(1.0, -0.51, -0.1), 10)
    x1, t1 = _cusp_fold(1.0)
    curve = continue_boundary(cusp_singular, "onset", lams, np.array([x1 + 0.01, t1]), tp_range=(-5, 5),
                              locate=_locate, parameter="lam")
    assert curve.status == "ended" and "cusp" in curve.message
    assert 0 <= curve.mu[-1] < 0.1 and set(np.round(np.arange(1.0, 0.05, -0.1), 10)) <= set(curve.mu)
    for lam, t in zip(curve.mu, curve.tp_nm):
        assert abs(t - _cusp_fold(lam)[1]) < 1e-10


def test_a_fold_leaving_the_tp_range_is_reported():
    """Going up in lam the fold's t = -(2 lam/3) sqrt(lam/3) falls through -1 at lam =
    3 / 2^(2/3) = 1.89: the curve stops there with the status that says so."""
    lams = np.linspace(1.0, 3.0, 11)
    x1, t1 = _cusp_fold(1.0)
    curve = continue_boundary(cusp_singular, "onset", lams, np.array([x1, t1]), tp_range=(-1.0, 1.0),
                              locate=_locate)
    assert curve.status == "left the TP range", curve.message
    lam_out = 3 / 2 ** (2 / 3)
    assert curve.mu[-1] < lam_out < curve.mu[-1] + 0.2 + 1e-12


def test_a_pitchfork_continued_in_a_second_parameter():
    """The roll mode's branch point d_r = (beta/kappa0)^(1/3) followed in beta from 27 to 40:
    t = p(d_r(beta)) at every point, each from the one before in a few iterations."""
    _, p_of_d, _ = spring_adhesion_problem(K, H0, A, C=0.01)

    def locate(problem, start, settings):
        r = solve_singular(problem, np.asarray(start, float), settings, mode=1)
        eq = type("Point", (), {"state": r.state, "min_spacing_nm": problem.spacing(r.state)})()
        return FoldResult(r.converged, float(r.state[-1]), eq, r.iterations, r.iterations, r.message, r.history,
                          r.kind)

    betas = np.linspace(27.0, 40.0, 14)
    start = _on_branch_start(27.0 ** (1 / 3), p_of_d)
    curve = continue_boundary(lambda b: roll_mode_singular(K, H0, A, C=0.01, kappa0=1.0, beta=b), "onset", betas,
                              start, tp_range=(0, 10), locate=locate)
    assert curve.status == "complete", curve.message
    assert set(curve.kind) == {"branch point (symmetric)"}
    for b, t in zip(curve.mu, curve.tp_nm):
        assert abs(t - p_of_d(b ** (1 / 3))) < 1e-12
    assert max(curve.iterations[1:]) <= 6


def test_the_fold_followed_by_arclength_through_the_cusp():
    """Pseudo-arclength in (x, t, lam): the fold curve lam = 3 x^2, t = -2 x^3 is smooth
    through the cusp (the augmented system stays regular there: its null vector is along
    x), so the continuation passes it onto the other fold (x < 0, t > 0), reports the turn
    in lam at the cusp, and stops once lam goes back past its start.  Every point on the
    closed-form curve to 1e-14."""
    x1, t1 = _cusp_fold(1.0)
    c = continue_singular(cusp_singular, np.array([x1, t1]), 1.0, -0.5, ds=0.1)
    assert c.status == "left the range" and "turned back" in c.message
    assert len(c.turns) == 1
    lam_turn, t_turn = c.turns[0]
    assert abs(lam_turn) < 0.01 and abs(t_turn) < 1e-3  # within one step of the cusp (0, 0)
    xs = np.array([p.state[0] for p in c.points])
    assert xs[0] > 0 and xs[-1] < 0 and np.all(np.diff(xs) < 0)  # through x = 0, one way
    for p in c.points:
        assert abs(p.mu - 3 * p.state[0] ** 2) < 1e-14 and abs(p.t + 2 * p.state[0] ** 3) < 1e-14
    assert max(p.iterations for p in c.points) <= 5
    stop = continue_singular(cusp_singular, np.array([x1, t1]), 1.0, -0.5, ds=0.1, stop_at_turn=True)
    assert stop.status == "turned" and len(stop.turns) == 1 and stop.points[-1].state[0] > -0.2


def test_arclength_continuation_lands_on_mu_end_and_checks_its_start():
    """The roll mode's branch point followed in beta by pseudo-arclength (symmetric
    subspace) ends exactly at beta = 40, on p(d_r(beta)); a start that is not a singular
    point of the problem is refused with a message, and bad settings name themselves."""
    _, p_of_d, _ = spring_adhesion_problem(K, H0, A, C=0.01)
    at = lambda b: roll_mode_singular(K, H0, A, C=0.01, kappa0=1.0, beta=b)  # noqa: E731
    start = _on_branch_start(27.0 ** (1 / 3), p_of_d)
    c = continue_singular(at, start, 27.0, 40.0, ds=0.05, mode=1, mu_scale=13.0)
    assert c.status == "complete", c.message
    assert c.points[-1].mu == 40.0 and not c.turns
    for p in c.points:
        assert abs(p.t - p_of_d(p.mu ** (1 / 3))) < 1e-12 and p.state[1] == 0.0
    off = continue_singular(at, _on_branch_start(3.5, p_of_d), 27.0, 40.0, mode=1)
    assert off.status == "ended" and "not a branch point (symmetric)" in off.message and len(off.points) == 0
    with pytest.raises(ValueError, match="ds must be a positive number, got -0.1"):
        continue_singular(at, start, 27.0, 40.0, ds=-0.1, mode=1)
    with pytest.raises(ValueError, match="mu0 and mu_end must be finite and differ"):
        continue_singular(at, start, 27.0, 27.0, mode=1)
