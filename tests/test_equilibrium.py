"""Equilibrium attitude and stiffness of the femto slider.

References: the force balance re-checked by an independent pressure solve at the
equilibrium attitude, the stiffness against central finite differences of re-solved
pressure fields (the quasi-static definition of spec §5), symmetry, and cost budgets."""

import dataclasses

import numpy as np
import pytest

import physics
from physics.equilibrium import get_model, pivot_transform

FEMTO = physics.load_slider()


@pytest.fixture(scope="module")
def eq0():
    return physics.solve_equilibrium(FEMTO)


def balance_from_pressure(slider, h_te_nm, pitch_urad, roll_urad, start=None, **kw):
    """(F, T_pitch / L, T_roll / B) in N from a pressure solve, incl. the shear moment."""
    r = physics.solve_pressure(slider, h_te_nm, pitch_urad, roll_urad, start=start, **kw)
    assert r.converged
    T = slider.thickness_m
    return np.array([r.lift_n, (r.pitch_torque_n_m - T * r.shear_n[0]) / slider.length_m,
                     (r.roll_torque_n_m - T * r.shear_n[1]) / slider.width_m]), r


def test_cold_start_converges_within_budget(eq0):
    assert eq0.converged, eq0.message
    assert eq0.factorizations <= 12
    assert 5 < eq0.fh_transducer_nm < 30 and 10 < eq0.pitch_urad < 300
    assert eq0.stable and np.all(eq0.eigenvalues.real > 0) and eq0.det_k > 0


def test_equilibrium_satisfies_force_balance(eq0):
    f, _ = balance_from_pressure(FEMTO, eq0.h_te_nm, eq0.pitch_urad, eq0.roll_urad)
    load = FEMTO.conditions.load_n
    assert f[0] == pytest.approx(load, rel=1e-7)
    assert abs(f[1]) < 1e-8 * load and abs(f[2]) < 1e-8 * load
    assert eq0.forces["air_bearing"] == pytest.approx(load, rel=1e-8)


def test_symmetric_slider_flies_without_roll(eq0):
    assert abs(eq0.roll_urad) < 1e-6
    eq = physics.solve_equilibrium(FEMTO, protrusion_nm=6.0, start=eq0)
    assert abs(eq.roll_urad) < 1e-6


def test_stiffness_matches_finite_differences_of_resolved_pressure(eq0):
    """K = -d(F, T_pitch/L, T_roll/B)/d(z, L pitch, B roll), pressure re-equilibrated at
    each perturbed attitude by a separate pressure solve (central differences)."""
    M = pivot_transform(eq0._model)  # d(h_te, pitch, roll) / d(z, L pitch, B roll)
    q0 = np.array([eq0.h_te_nm * 1e-9, eq0.pitch_urad * 1e-6, eq0.roll_urad * 1e-6])
    _, r0 = balance_from_pressure(FEMTO, *eq0.attitude)
    step = 0.02e-9  # m of spacing in each generalized coordinate
    K_fd = np.zeros((3, 3))
    for j in range(3):
        fs = []
        for sgn in (1, -1):
            q = q0 + sgn * step * M[:, j]
            fs.append(balance_from_pressure(FEMTO, q[0] * 1e9, q[1] * 1e6, q[2] * 1e6, start=r0)[0])
        K_fd[:, j] = -(fs[0] - fs[1]) / (2 * step)
    scale = np.abs(K_fd).max()
    np.testing.assert_allclose(eq0.stiffness, K_fd, rtol=2e-3, atol=2e-4 * scale)


def test_warm_start_is_cheap(eq0):
    eq = physics.solve_equilibrium(FEMTO, protrusion_nm=0.5, start=eq0)
    assert eq.converged and eq.factorizations <= 4
    # the protrusion sits under the transducer: the flying height there drops
    assert eq.fh_transducer_nm < eq0.fh_transducer_nm


def test_solver_state_is_a_read_only_warm_start(eq0):
    """An equilibrium's public state starts the next solve as the equilibrium itself does
    (same answer, same cost); its arrays cannot be written; ``moved`` shifts the height
    only; a start of another type is an error naming it."""
    st = eq0.state
    assert st.shape == eq0.pressure.p_pa.shape and st.v[0] == pytest.approx(eq0.h_te_nm * 1e-9)
    with pytest.raises(ValueError, match="read-only"):
        st.v[0] = 0.0
    a = physics.solve_equilibrium(FEMTO, protrusion_nm=0.5, start=eq0)
    b = physics.solve_equilibrium(FEMTO, protrusion_nm=0.5, start=st)
    assert (a.h_te_nm, a.pitch_urad, a.factorizations) == (b.h_te_nm, b.pitch_urad, b.factorizations)
    lower = st.moved(-2e-9)
    np.testing.assert_allclose(lower.v - st.v, [-2e-9, 0, 0, 0], rtol=1e-12, atol=1e-22)
    np.testing.assert_array_equal(lower.p, st.p)
    with pytest.raises(TypeError, match="start must be an Equilibrium, a SolverState or an AttitudeGuess, got dict"):
        physics.solve_equilibrium(FEMTO, start={"h_te_nm": 10})


def test_an_attitude_guess_lands_on_the_state_nearest_it(eq0):
    """Reference: the cold start's equilibrium (eq0).  From its fh, pitch and roll off by 0.05
    nm, 0.3 and 0.1 urad (a surrogate's prediction), with no pressure field, the solve lands
    on the same state (to 1e-6 nm) within the cold start's budget; a guess that is not a
    finite number is a ValueError naming the field."""
    guess = physics.AttitudeGuess(eq0.fh_transducer_nm + 0.05, eq0.pitch_urad + 0.3, eq0.roll_urad + 0.1)
    eq = physics.solve_equilibrium(FEMTO, start=guess)
    assert eq.converged and eq.stable, eq.message
    assert eq.fh_transducer_nm == pytest.approx(eq0.fh_transducer_nm, abs=1e-6)
    assert eq.pitch_urad == pytest.approx(eq0.pitch_urad, abs=1e-4)
    assert eq.factorizations <= 12
    with pytest.raises(ValueError, match="AttitudeGuess.pitch_urad must be a finite number, got nan"):
        physics.AttitudeGuess(10.0, float("nan"), 0.0)


def test_a_case_solves_as_the_keyword_functions_do(eq0):
    """physics.Case bundles slider, conditions, grid, profile and interface: its solve and
    sweep give the keyword functions' answers; bad parts are errors naming them;
    replace() makes a new case."""
    case = physics.Case(FEMTO)
    assert case.conditions is FEMTO.conditions and case.interface is None
    eq = case.solve()
    assert (eq.h_te_nm, eq.pitch_urad, eq.iterations) == (eq0.h_te_nm, eq0.pitch_urad, eq0.iterations)
    # the case owns its model: kept across solves, shared by a case that differs only in
    # its interface; the keyword forms keep theirs across calls
    assert case.model is case.replace(interface=physics.InterfaceParams()).model
    assert get_model(FEMTO, grid=physics.GridSettings()) is get_model(FEMTO)
    small = case.replace(grid=physics.GridSettings(nx=41, ny=31), interface=physics.InterfaceParams())
    assert small.model is not case.model
    br = small.sweep((0.0, 2.0))
    ref = physics.sweep_protrusion(FEMTO, (0.0, 2.0), interface=physics.InterfaceParams(),
                                   grid=physics.GridSettings(nx=41, ny=31))
    np.testing.assert_array_equal(br.min_spacing_nm, ref.min_spacing_nm)
    with pytest.raises(TypeError, match="grid must be physics.GridSettings, got dict"):
        physics.Case(FEMTO, grid={"nx": 41})
    with pytest.raises(TypeError, match="slider must be a physics.Slider, got str"):
        physics.Case("femto-public")


def test_warm_start_far_in_tp_solves_at_the_tp_asked_for():
    """Reference: the same equilibrium reached by pseudo-arclength continuation (small
    steps).  A warm start far away in TP has its predictor step limited; the solve must
    still be at the TP asked for (it once kept the limited TP -- 13.6 nm for 20 nm -- and
    reported the requested one).  Chained 5 nm warm starts stay on the flying branch."""
    ip = physics.InterfaceParams()
    grid = physics.GridSettings(nx=61, ny=45)
    base = physics.solve_equilibrium(FEMTO, grid=grid, interface=ip)
    far = physics.solve_equilibrium(FEMTO, grid=grid, protrusion_nm=20.0, interface=ip, start=base)
    assert far.state.v[3] == pytest.approx(20e-9, rel=1e-12) and far.protrusion_nm == 20.0
    eq = base
    for tp in (5.0, 10.0, 15.0, 20.0):
        eq = physics.solve_equilibrium(FEMTO, grid=grid, protrusion_nm=tp, interface=ip, start=eq)
        assert eq.converged and eq.stable and eq.state.v[3] == pytest.approx(tp * 1e-9, rel=1e-12)
    br = physics.sweep_protrusion(FEMTO, (0.0, 20.0), interface=ip, grid=grid)
    assert br.reached_end and br.points[-1].min_spacing_nm == pytest.approx(eq.min_spacing_nm, abs=1e-4)


@pytest.mark.parametrize("load_gf,speed", [(1.0, 5.0), (3.0, 5.0), (1.0, 30.0), (3.0, 30.0), (2.0, 15.0)])
def test_converges_from_cold_start_over_loads_and_speeds(load_gf, speed):
    cond = dataclasses.replace(FEMTO.conditions.with_load_gf(load_gf), speed_m_s=speed)
    eq = physics.solve_equilibrium(FEMTO, cond)
    assert eq.converged, eq.message
    assert eq.factorizations <= 12
    assert eq.forces["air_bearing"] == pytest.approx(cond.load_n, rel=1e-8)


def test_more_load_flies_lower():
    fh = [physics.solve_equilibrium(FEMTO, FEMTO.conditions.with_load_gf(g)).fh_transducer_nm for g in (1.5, 2.5)]
    assert fh[0] > fh[1]


def test_static_pitch_torque_raises_pitch(eq0):
    cond = dataclasses.replace(FEMTO.conditions, pitch_static_torque_n_m=0.5e-6, roll_static_torque_n_m=0.05e-6)
    eq = physics.solve_equilibrium(FEMTO, cond)
    assert eq.converged and eq.pitch_urad > eq0.pitch_urad
    # a positive roll torque rolls the slider toward positive roll (y = B side down)
    assert eq.roll_urad > 0


def test_load_that_cannot_be_carried_is_reported():
    eq = physics.solve_equilibrium(FEMTO, FEMTO.conditions.with_load_gf(60.0))
    assert not eq.converged and not eq.stable
    assert "cannot carry the load of 60 gf" in eq.message
    assert eq.iterations < 30  # detected, not run to the iteration cap


def test_slip_model_changes_flying_height(eq0):
    cont = physics.solve_equilibrium(FEMTO, dataclasses.replace(FEMTO.conditions, slip="continuum"))
    assert cont.converged
    # without slip less gas leaks by Poiseuille flow, the film carries more load at the
    # same spacing, so the slider flies higher
    assert cont.fh_transducer_nm > eq0.fh_transducer_nm


def test_rotating_disk_velocity_field_matches_cml_formula():
    """CML Air (cml-format §4): U = Omega (R cos s + dy), V = -Omega (R sin s + dx) with
    CML's skew s = -skew_deg, about the geometric centre."""
    R, skew = 0.02, 7.0
    cond = dataclasses.replace(FEMTO.conditions, disk_radius_m=R, skew_deg=skew, speed_m_s=20.0)
    L, B = FEMTO.length_m, FEMTO.width_m
    x, y = np.array([0.0, L, 0.3e-3]), np.array([0.0, B, 0.6e-3])
    U, V = cond.velocity_field(x, y, L, B)
    om, s = 20.0 / R, np.radians(-skew)
    np.testing.assert_allclose(U, om * (R * np.cos(s) + (y - B / 2)), rtol=1e-12)
    np.testing.assert_allclose(V, -om * (R * np.sin(s) + (x - L / 2)), rtol=1e-12)
    assert cond.rpm == pytest.approx(20.0 / R * 60 / (2 * np.pi))


def test_rotating_disk_rolls_the_slider_toward_its_inner_side(eq0):
    """A finite disk radius makes the outer (y = B) side faster: more lift there, the
    slider rolls to negative roll, more so at a smaller radius; a huge radius recovers the
    uniform-speed solution (reference: the uniform solve)."""
    rolls = []
    for R in (1e3, 0.03, 0.015):
        eq = physics.solve_equilibrium(FEMTO, dataclasses.replace(FEMTO.conditions, disk_radius_m=R))
        assert eq.converged, eq.message
        rolls.append(eq.roll_urad)
        if R == 1e3:
            assert eq.fh_transducer_nm == pytest.approx(eq0.fh_transducer_nm, abs=1e-4)
    assert abs(rolls[0]) < 1e-3 and rolls[1] < 0 and rolls[2] < rolls[1]
