"""The onset and the end located directly (physics.folds.locate_fold / locate_end, issue 16).

References: the boundary located by the continuation's own search (pseudo-arclength
through the fold, or down the contact branch to the roll-mode crossing, the change of
sign of det K bisected to ContinuationSettings.boundary_tol = 0.01 nm), the singularity of
the stiffness there (one eigenvalue ~0, the others finite), the symmetry of the state at
the symmetric branch point (roll exactly 0), and Newton's fast convergence (few
iterations from a step of 1e-3 to 1e-10)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import physics
from physics.continuation import jump_case
from physics.folds import FoldSettings, approach_fold, locate_end, locate_fold, mirror_symmetric

GRID = physics.GridSettings(nx=41, ny=31)


@pytest.fixture(scope="module")
def onset():
    case = physics.Case(physics.load_slider(), grid=GRID, interface=physics.InterfaceParams())
    br = case.sweep((15.0, 40.0), start=case.solve(15.0), max_boundaries=1)
    assert br.first_loss is not None and br.first_loss.kind == "fold"
    return case, br.first_loss


@pytest.mark.parametrize("below_nm", [1.5])
def test_the_fold_solved_for_is_the_continuations_onset(onset, below_nm):
    case, bd = onset
    start = case.solve(bd.tp_nm - below_nm)
    assert start.converged and start.stable
    r = case.fold(start)
    assert r.converged, r.message
    assert abs(r.tp_nm - bd.tp_nm) < physics.ContinuationSettings().boundary_tol
    assert abs(r.equilibrium.min_spacing_nm - bd.min_spacing_nm) < 0.01
    eig = np.sort(np.abs(r.equilibrium.eigenvalues.real))
    assert eig[0] < 1e-6 * eig[1]  # singular stiffness: the fold
    assert r.factorizations <= 15  # today's search: ~17 equilibria, ~50 factorizations
    steps = [h[2] for h in r.history]
    first_small = next(i for i, s in enumerate(steps) if s < 1e-3)
    assert len(steps) - first_small <= 5  # quadratic: 1e-3 -> 1e-10 in a few steps


def test_no_fold_nearby_is_said_not_raised():
    """On air alone the slider has no fold near TP = 20 nm: the search ends unconverged,
    with a message and a NaN TP."""
    air = physics.Case(physics.load_slider(), grid=GRID)
    r = locate_fold(air, air.solve(20.0), FoldSettings(max_iter=6))
    assert not r.converged and np.isnan(r.tp_nm) and "no convergence in 6 iterations" in r.message
    assert r.equilibrium is not None and not r.equilibrium.converged


def test_fold_settings_and_start_are_checked(onset):
    case, _ = onset
    for bad, match in ((dict(tol=0.0), "tol must be a positive number, got 0.0"),
                       (dict(radius=float("nan")), "radius must be a positive number, got nan"),
                       (dict(max_iter=0), "max_iter must be an integer >= 1, got 0"),
                       (dict(stall_iter=2.5), "stall_iter must be an integer >= 1, got 2.5")):
        with pytest.raises(ValueError, match=match):
            FoldSettings(**bad)
    with pytest.raises(TypeError, match="start must be an Equilibrium or a SolverState, got dict"):
        locate_fold(case, {})
    other = physics.Case(physics.load_slider(), grid=physics.GridSettings(nx=21, ny=17))
    with pytest.raises(ValueError, match="grid"):
        locate_fold(case, other.solve(5.0))


@pytest.fixture(scope="module")
def end(onset):
    """The contact branch below the jump, swept down through its end from TP = 9 nm (the
    end lies near 6.7 nm on this grid)."""
    case, bd = onset
    state = jump_case(case, bd.point, bd.tp_nm + 0.02)
    for tp in np.arange(19.0, 8.9, -2.0):  # warm-started down the contact branch
        state = case.solve(tp, start=state)
        assert state.converged and state.stable and state.min_spacing_nm < 0
    br = case.sweep((9.0, 0.0), start=state, max_boundaries=1)
    assert br.first_loss is not None and br.first_loss.kind == "eigenvalue crossing"
    return case, br


def test_the_end_solved_for_is_the_continuations_end(end):
    """femto-public is mirror-symmetric: the end is a roll-mode branch point, solved in the
    symmetric subspace, from a contact state ~1.5 nm above it."""
    case, br = end
    bd = br.first_loss
    start = min(br.points, key=lambda e: abs(e.protrusion_nm - (bd.tp_nm + 1.5)))
    assert mirror_symmetric(case.model)
    r = case.end(start)
    assert r.converged, r.message
    assert r.kind == "branch point (symmetric)"
    assert abs(r.tp_nm - bd.tp_nm) < physics.ContinuationSettings().boundary_tol
    assert abs(r.equilibrium.min_spacing_nm - bd.min_spacing_nm) < 0.01
    assert r.equilibrium.roll_urad == 0.0
    eig = np.sort(np.abs(r.equilibrium.eigenvalues.real))
    assert eig[0] < 1e-6 * eig[1]  # singular stiffness
    # Newton's quadratic tail: 3 steps from the first below 1e-3 (1.5e-5, 1.3e-9, 4.7e-11);
    # before sigma's change with the pressure correction entered the step (physics.folds),
    # 5 (7.3e-4, 2.9e-5, 1.6e-7, 2.5e-10, 1.4e-14) and 9 factorizations in all
    assert r.factorizations <= 8
    steps = [h[2] for h in r.history]
    first_small = next(i for i, s in enumerate(steps) if s < 1e-3)
    assert len(steps) - first_small <= 3


def test_symmetry_is_detected_and_decides_the_kind(end):
    """A skewed disk breaks the mirror symmetry (its velocity has a y component); a start
    with roll takes the fold system even on a symmetric slider."""
    case, br = end
    skewed = case.replace(conditions=dataclasses.replace(case.conditions, skew_deg=5.0))
    assert not mirror_symmetric(skewed.model)
    state = br.points[0].state
    rolled = dataclasses.replace(state, v=state.v + np.array([0.0, 0.0, 1e-6, 0.0]))
    r = locate_end(case, rolled, FoldSettings(max_iter=1))
    assert r.kind == "fold"


def _skewed_case(skew_deg):
    s = physics.load_slider()
    return physics.Case(s, dataclasses.replace(s.conditions, skew_deg=skew_deg), grid=GRID,
                        interface=physics.InterfaceParams())


@pytest.fixture(scope="module")
def skewed():
    """femto-public on a disk skewed by 5 degrees and its onset (the continuation's)."""
    case = _skewed_case(5.0)
    bd = case.sweep((15.0, 40.0), start=case.solve(15.0), max_boundaries=1).first_loss
    assert bd is not None and bd.kind == "fold"
    return case, bd


def test_an_asymmetric_sliders_fold_from_near_and_far(skewed):
    """A 5 degree skew breaks the symmetry (roll -12 urad on the flying branch); from 0.1 nm
    below the fold a first step of 0.5 nm would leave the branch past it, and from 1.5 nm
    below Newton overshoots: the trust region with rejection converges from both."""
    case, bd = skewed
    for below in (0.1, 1.5):
        r = case.fold(case.solve(bd.tp_nm - below))
        assert r.converged, (below, r.message)
        assert abs(r.tp_nm - bd.tp_nm) < physics.ContinuationSettings().boundary_tol
        assert r.factorizations <= 16


def test_the_fold_continued_in_the_skew_converges_fast(skewed):
    """The skew changes the Reynolds equation (the disk velocity), so the fold's pressure
    moves with it: pseudo-arclength from 5 to 6 degrees (physics.singular.continue_singular
    through SliderProblem, whose linearization at mu + h follows the pressure's response)
    takes a few Newton iterations per point and ends on the fold solved for at 6 degrees
    directly (reference: locate_fold from the same start)."""
    from physics.folds import SliderProblem
    from physics.singular import continue_singular

    case, bd = skewed
    start = case.fold(case.solve(bd.tp_nm - 0.1)).equilibrium.state
    c = continue_singular(lambda mu: SliderProblem(_skewed_case(mu), 1e-6), (start.p, start.v), 5.0, 6.0, ds=0.5)
    assert c.status == "complete" and c.points[-1].mu == 6.0, c.message
    assert max(p.iterations for p in c.points[1:-1]) <= 5
    ref = _skewed_case(6.0).fold(start)
    assert ref.converged and abs(c.points[-1].t - ref.tp_nm) < 1e-8


@pytest.fixture(scope="module")
def skewed_end(skewed):
    """The skewed slider's contact branch from the jump past its onset, swept down through
    its end (the sweep's first loss: det K's sign change bisected to 0.01 nm)."""
    case, bd = skewed
    jump = jump_case(case, bd.point, bd.tp_nm + 0.02)
    down = case.sweep((jump.protrusion_nm, 0.0), start=jump, max_boundaries=1)
    assert down.first_loss is not None and down.first_loss.kind == "fold"
    return jump, down


def test_an_asymmetric_sliders_sharp_end_is_walked_to(skewed, skewed_end):
    """The contact branch of the 5 degree skewed slider turns in TP within ~0.5 nm while its
    roll runs on by ~15 urad (-52 -> -67 urad): a sharp fold whose basin for the augmented
    Newton is smaller than 0.4 nm (it does not converge from there).  Walked along the
    branch first (physics.folds.approach_fold), from 0.4 nm above and from the jump past the
    onset 7.5 nm above, the fold system converges onto the end the continuation locates
    (reference: the sweep down the contact branch, det K's sign change bisected to 0.01
    nm)."""
    case, _ = skewed
    jump, down = skewed_end
    end = down.first_loss
    start = min(down.points, key=lambda e: abs(e.protrusion_nm - (end.tp_nm + 0.4)))
    assert locate_end(case, start).converged is False  # the augmented Newton alone
    stalled = locate_end(case, start, FoldSettings(stall_iter=6))  # given up early (the dataset's WARM_END)
    assert not stalled.converged and stalled.iterations == 6 and "stalled" in stalled.message, stalled.message
    tol = physics.ContinuationSettings().boundary_tol
    for st, approach, points in ((start, "fallback", 5), (jump, "first", 9)):
        r = locate_end(case, st, approach=approach)
        assert r.converged and r.kind == "fold", r.message
        assert abs(r.tp_nm - end.tp_nm) < tol
        assert abs(r.equilibrium.roll_urad - end.point.roll_urad) < 2.0  # (the bisection's 0.01 nm in TP)
        eig = np.sort(np.abs(r.equilibrium.eigenvalues.real))
        assert eig[0] < 1e-6 * eig[1]  # singular stiffness
        first = 30 if approach == "fallback" else 0  # the augmented Newton's failed try from the start
        assert 0 < r.approach_points <= points and r.iterations - first <= 10
    with pytest.raises(ValueError, match="approach"):
        locate_end(case, start, approach="always")
    with pytest.raises(ValueError, match="toward"):
        approach_fold(case, start, toward=0)


def test_a_sharp_end_is_followed_in_roll_from_off_its_branch(skewed, skewed_end):
    """A neighbour's fitted end is off this design's branch (here the state 0.4 nm above the
    skewed slider's sharp end, moved by 0.05 nm, 0.3 and 3 urad, 0.2 nm in TP), outside the
    fold system's basin: approach="roll" holds its roll, solves h, pitch and TP there and
    follows the branch in roll to TP's minimum, then the fold system (reference: the sweep's
    end, det K bisected to 0.01 nm); a walk that strays further in TP than allowed from the
    start (another branch) is refused."""
    from physics.folds import approach_fold_in_roll

    case, _ = skewed
    _, down = skewed_end
    end = down.first_loss
    near = min(down.points, key=lambda e: abs(e.protrusion_nm - (end.tp_nm + 0.4))).state
    off = dataclasses.replace(near, v=near.v + np.array([0.05e-9, 0.3e-6, 3e-6, 0.2e-9]))
    r = locate_end(case, off, FoldSettings(stall_iter=6, radius=0.1), approach="roll")
    assert r.converged and r.kind == "fold" and r.approach == "roll", r.message
    assert 0 < r.approach_points <= 6 and "in roll" in r.effort
    assert abs(r.tp_nm - end.tp_nm) < physics.ContinuationSettings().boundary_tol
    w = approach_fold_in_roll(case, off, max_tp_change_nm=1e-3)
    assert w.state is None and "left the start's neighbourhood" in w.message, w.message


@pytest.mark.parametrize("neighbour", ["0.4 nm above", "7.5 nm above"])
def test_a_boundaries_design_reaches_the_end_its_neighbour_does_not(skewed, skewed_end, neighbour):
    """Mode "boundaries" (physics.dataset.locate_design) with a neighbour's end state the
    fold system does not converge from: from the skewed slider's contact state 0.4 nm above
    its sharp end the branch is followed in roll to the fold; from the jump's state 7.5 nm
    above, that walk strays too far in TP (physics.folds.approach_fold_in_roll's
    max_tp_change_nm) and the end is walked to from the jump past the onset along the
    branch instead.  Either way equal to the sweep's (0.01 nm), the record says how."""
    from physics.dataset import case_inputs, locate_design

    case, bd = skewed
    jump, down = skewed_end
    end = down.first_loss
    if neighbour == "0.4 nm above":
        state, how = min(down.points, key=lambda e: abs(e.protrusion_nm - (end.tp_nm + 0.4))).state, "in roll"
    else:
        state, how = jump.state, "walked from the jump"
    warm = {"design_id": 7, "start": None, "onset": bd.point.state, "end": state}
    rec = {"points": [], "boundaries": [], "solves": 0, "states": None}
    locate_design(case, (0.0, 45.0), {"design_id": 0, **case_inputs(case)}, warm, rec)
    row = next(p for p in rec["points"] if p["branch_kind"] == "contact_down")
    assert how in row["message"], row["message"]
    assert abs(row["tp_nm"] - end.tp_nm) < physics.ContinuationSettings().boundary_tol
    assert rec["states"]["end"] is not None


def test_sigmas_gradient_in_adjoint_form_is_the_directional_one(skewed):
    """The augmented Newton takes sigma's gradient from one Jacobian difference along phi's
    full-space null-vector approximation (SliderLinearization.psi_dSqq_phi: psi^T d(S_qq
    phi) in every direction at once, by the symmetry of second derivatives); reference: the
    directional differences of S_qq phi, one residual/Jacobian evaluation per direction
    (dSqq_phi, dSqq_phi_hidden). On the skewed slider (no zero roll component) near its
    onset, off the branch (an unconverged pressure: dp0 != 0): they agree only if the
    model's Jacobian is the derivative of its residual."""
    from physics.folds import SliderProblem
    from physics.singular import _bordered

    case, bd = skewed
    st = bd.point.state
    v = st.v * np.array([1.0 + 2e-3, 1.0 - 3e-3, 1.0 + 5e-3, 1.0])  # off the equilibrium
    lin = SliderProblem(case, 1e-6).linearize((st.p.copy(), v))
    assert np.abs(lin.dp0).max() > 1e-3 * np.abs(st.p).max()
    _, phi, psi, _ = _bordered(lin, 3, None)
    d, hidden = lin.psi_dSqq_phi(phi, psi)
    ref = np.array([psi @ lin.dSqq_phi(phi, k) for k in range(4)])
    assert np.allclose(d, ref, rtol=1e-4, atol=1e-5 * np.abs(ref).max()), (d, ref)
    assert hidden == pytest.approx(psi @ lin.dSqq_phi_hidden(phi), rel=1e-3, abs=1e-5 * np.abs(ref).max())
