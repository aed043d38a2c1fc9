"""Pseudo-arclength continuation: on small models with folds known in closed form, then
on the slider."""

import numpy as np
import pytest
from problems import roll_mode_problem, spring_adhesion_problem
from scipy.optimize import brentq

from physics.arclength import ContinuationSettings, Status, continue_branch


def test_folds_of_spring_adhesion_model_match_closed_form():
    """S-curve p(d) = h0 - d - (A/d^2 - C/d^9)/k: folds at the roots of p'(d) = 0
    (brentq on the closed-form derivative); the branch must pass both and report each to
    0.01 in p, stable -> unstable at the upper fold, unstable -> stable at the lower."""
    prob, p_of_d, dp_dd = spring_adhesion_problem()
    d_a = brentq(dp_dd, 1.0, 3.0)  # upper fold (loss of stability)
    d_c = brentq(dp_dd, 0.3, 1.0)  # lower fold (stability restored)
    d0 = 9.0
    u0 = np.array([d0 + p_of_d(d0), p_of_d(d0)])
    res = continue_branch(prob, u0, 9.0, ContinuationSettings(ds=0.1, ds_max=0.5))
    states, bounds, ok, msg = res.states, res.boundaries, res.ok, res.message
    assert ok, msg
    assert res.status is Status.REACHED_END
    assert [b.kind for b in bounds] == ["fold", "fold"]
    a, c = bounds
    assert (a.stable_before, a.stable_after, c.stable_before, c.stable_after) == (True, False, False, True)
    assert abs(a.tp_nm - p_of_d(d_a)) < 0.01 and abs(c.tp_nm - p_of_d(d_c)) < 0.01
    assert abs(a.min_spacing_nm - d_a) < 0.05 and abs(c.min_spacing_nm - d_c) < 0.05
    # the branch really is multi-valued in p: it goes back between the folds
    p = np.array([s[1] for s in states])
    assert np.any(np.diff(p) < 0) and p[-1] == pytest.approx(9.0)
    # every point is an equilibrium
    assert max(abs(prob.G(s)[0]) for s in states) < 1e-10


@pytest.mark.parametrize("bad, match", [
    (dict(ds=0.0), r"ds must be a positive number, got 0.0"),
    (dict(ds_min=float("nan")), r"ds_min must be a positive number, got nan"),
    (dict(ds=1.0), r"need ds_min <= ds <= ds_max, got ds_min=0.0001, ds=1.0, ds_max=0.25"),
    (dict(max_points=1), r"max_points must be an integer >= 2, got 1"),
    (dict(target_iterations=2.5), r"target_iterations must be an integer >= 1, got 2.5"),
    (dict(max_turn_deg=180), r"max_turn_deg must be within \(0, 180\) degrees, got 180"),
    (dict(boundary_tol=True), r"boundary_tol must be a positive number, got True"),
])
def test_continuation_settings_name_the_bad_value(bad, match):
    with pytest.raises(ValueError, match=match):
        ContinuationSettings(**bad)


def test_model_problems_and_the_slider_problem_implement_the_contract():
    """Every method of the engine's contract (physics.arclength.ContinuationProblem) is
    there, on the closed-form model problems and on the slider's adapter."""
    from physics.arclength import ContinuationProblem
    from physics.continuation import BranchProblem

    names = [n for n in vars(ContinuationProblem) if not n.startswith("_")]
    assert len(names) == 10
    for impl in (type(spring_adhesion_problem()[0]), type(roll_mode_problem()), BranchProblem):
        missing = [n for n in names if not callable(getattr(impl, n, None))]
        assert not missing, (impl.__name__, missing)


def test_roll_mode_crossing_is_not_a_fold():
    """The roll stiffness kappa0 - beta/d^3 vanishes at d = 3 on the symmetric branch: a
    stability change with the parameter still increasing (eigenvalue crossing)."""
    prob = roll_mode_problem()
    _, p_of_d, _ = spring_adhesion_problem()
    d0 = 8.0
    u0 = np.array([d0 + p_of_d(d0), 0.0, p_of_d(d0)])
    res = continue_branch(prob, u0, p_of_d(2.0), ContinuationSettings(ds=0.1))
    bounds, ok, msg = res.boundaries, res.ok, res.message
    assert ok, msg
    assert len(bounds) == 1 and bounds[0].kind == "eigenvalue crossing"
    assert abs(bounds[0].tp_nm - p_of_d(3.0)) < 0.01
    assert abs(bounds[0].min_spacing_nm - 3.0) < 0.01


def test_branch_that_leaves_the_range_says_so():
    """Without the contact term the branch has a single fold and then runs off to
    p -> -inf as d -> 0: the sweep must stop and say where, with the fold reported."""
    prob, p_of_d, dp_dd = spring_adhesion_problem(C=0.0)
    d_a = brentq(dp_dd, 1.0, 3.0)
    d0 = 9.0
    u0 = np.array([d0 + p_of_d(d0), p_of_d(d0)])
    res = continue_branch(prob, u0, p_of_d(d_a) + 1.0, ContinuationSettings(ds=0.1))
    states, bounds, ok, msg = res.states, res.boundaries, res.ok, res.message
    assert ok and "turned back and left the range" in msg and res.status is Status.TURNED_BACK
    assert len(bounds) == 1 and bounds[0].kind == "fold"
    assert abs(bounds[0].tp_nm - p_of_d(d_a)) < 0.01
    assert states[-1][1] < p_of_d(d0)
