"""Air-bearing discretization against independent references.

References: the 1-D compressible slider bearing solved by shooting with an adaptive
stiff ODE integrator (tests/problems.py), the classical incompressible plane-slider load,
observed orders of grid convergence, and finite differences of the residual for the
analytic Jacobian.
"""

import dataclasses

import numpy as np
import pytest
from problems import check_jacobians, incompressible_plane_load, plane_slider, reynolds_1d

import physics
from physics.equilibrium import get_model
from physics.reynolds import bernoulli

PA = 101325.0


def centreline(res, slider):
    j = int(np.argmin(np.abs(res.y_m - slider.width_m / 2)))
    return res.p_pa[:, j] / PA, np.trapezoid(res.p_pa[:, j] - PA, res.x_m)


@pytest.mark.parametrize("slip", ["continuum", "first_order", "fk"])
def test_wide_slider_matches_1d_compressible_solution(slip):
    """Centreline of a slider 4 L wide vs the infinitely wide 1-D solution (shooting,
    Radau rtol 1e-10): pressure and load per unit width, and the observed order of
    convergence of the load error (expect 2)."""
    s = plane_slider(width_ratio=4, speed_m_s=5.0, slip=slip)
    h_te, pitch = 100e-9, 200e-6
    P1, load1, _ = reynolds_1d(lambda x: h_te + pitch * (s.length_m - x), s.length_m, s.conditions)
    errs = []
    for nx in (81, 161):
        r = physics.solve_pressure(s, h_te * 1e9, pitch * 1e6, 0.0, grid=physics.GridSettings(nx=nx, ny=11))
        assert r.converged, r.message
        pc, load = centreline(r, s)
        ref = P1(r.x_m / s.length_m)
        errs.append(abs(load / load1 - 1))
    assert np.max(np.abs(pc - ref)) / (ref.max() - 1) < 2e-3
    assert errs[-1] < 1e-3
    order = np.log2(errs[0] / errs[1])
    assert order > 1.8, f"observed order {order:.2f}"


def test_slip_lowers_load_in_the_expected_order():
    """Rarefaction reduces the load: continuum > first-order > FK at 100 nm / 63.5 nm."""
    loads = {}
    for slip in ("continuum", "first_order", "fk"):
        s = plane_slider(width_ratio=4, speed_m_s=5.0, slip=slip)
        loads[slip] = centreline(physics.solve_pressure(s, 100, 200, 0, grid=physics.GridSettings(61, 11)), s)[1]
    assert loads["continuum"] > loads["first_order"] > loads["fk"]


def test_small_bearing_number_matches_incompressible_plane_slider():
    """Lambda -> 0: the compressible solution tends to the incompressible plane slider
    (h_in / h_out = 2), whose load per unit width is known in closed form."""
    U, h_out, L = 1e-3, 1e-6, 1e-3
    s = plane_slider(length_m=L, width_ratio=10, speed_m_s=U, slip="continuum")
    ana = incompressible_plane_load(s.conditions.viscosity_pa_s, U, L, h_out, 2.0)
    errs = []
    for nx in (41, 81):
        r = physics.solve_pressure(s, h_out * 1e9, h_out / L * 1e6, 0.0,
                                   grid=physics.GridSettings(nx=nx, ny=41, trailing_refinement=0))
        errs.append(abs(centreline(r, s)[1] / ana - 1))
    assert errs[-1] < 5e-4
    assert np.log2(errs[0] / errs[1]) > 1.8


def test_femto_grid_convergence_order():
    """Observed order of the lift at a fixed attitude on three nested grid sizes of the
    femto slider (steps and a sharp trailing pad): the error must shrink at least linearly
    and the default grid be within 0.5 % of the Richardson-extrapolated lift."""
    s = physics.load_slider()
    base = physics.GridSettings(nx=41, ny=31)
    lifts = [physics.solve_pressure(s, 11, 50, 0, grid=base.refined(f)).lift_n for f in (1, 2, 4)]
    order = np.log2((lifts[1] - lifts[0]) / (lifts[2] - lifts[1]))
    assert order > 1.0, f"observed order {order:.2f}"
    extrap = lifts[2] + (lifts[2] - lifts[1]) / (2**order - 1)
    default = physics.solve_pressure(s, 11, 50, 0).lift_n
    assert abs(default / extrap - 1) < 5e-3


def test_bernoulli_function():
    z = np.array([-800, -50, -1, -1e-3, 0.0, 1e-3, 1, 50, 800])
    b, db = bernoulli(z)
    with np.errstate(over="ignore"):
        exact = np.where(z == 0, 1.0, z / np.expm1(np.where(z == 0, 1, z)))
    np.testing.assert_allclose(b[1:-1], exact[1:-1], rtol=1e-12)
    assert 0 <= b[-1] < 1e-290 and b[0] == pytest.approx(800)
    zz = np.linspace(-5, 5, 41) + 0.013
    fd = (bernoulli(zz + 1e-6)[0] - bernoulli(zz - 1e-6)[0]) / 2e-6
    np.testing.assert_allclose(bernoulli(zz)[1], fd, rtol=1e-7)


@pytest.mark.parametrize("slip", ["fk", "first_order", "continuum"])
def test_jacobian_matches_finite_differences(slip):
    """Analytic dR/dP, dR/dv, shear and force-balance Jacobians vs central differences,
    at a state with a protrusion pressed to the air floor and a skewed, rotating disk (both
    flux directions convective, velocities varying over the slider)."""
    s = physics.load_slider()
    cond = dataclasses.replace(s.conditions, slip=slip, skew_deg=8.0, disk_radius_m=0.02)
    m = get_model(s, cond, physics.GridSettings(nx=25, ny=21))
    v = np.array([8e-9, 60e-6, 2e-6, 8.5e-9])
    assert m.node_spacing(v).min() < 0.5e-9  # floor active
    check_jacobians(m, cond, v)


def test_pressure_newton_converges_quadratically_from_ambient():
    """Cold pressure solve of the femto slider: a handful of Newton iterations."""
    r = physics.solve_pressure(physics.load_slider(), 11, 50, 0)
    assert r.converged and r.iterations <= 8 and r.factorizations <= 7
    assert r.p_pa.min() > 0 and r.p_pa.shape == (len(r.x_m), len(r.y_m))
    # boundary nodes carry ambient pressure
    assert np.all(r.p_pa[0] == PA) and np.all(r.p_pa[:, -1] == PA)


@pytest.mark.parametrize("kwargs,match", [
    (dict(h_te_nm=0.0, pitch_urad=50, roll_urad=0), "spacing must be > 0"),
    (dict(h_te_nm=-2.0, pitch_urad=50, roll_urad=0), "h_te_nm=-2.0"),
    (dict(h_te_nm=5.0, pitch_urad=-200, roll_urad=0), "minimum spacing"),
    (dict(h_te_nm=float("nan"), pitch_urad=50, roll_urad=0), "h_te_nm must be a finite number"),
])
def test_solve_pressure_rejects_bad_spacing(kwargs, match):
    with pytest.raises(ValueError, match=match):
        physics.solve_pressure(physics.load_slider(), **kwargs)
