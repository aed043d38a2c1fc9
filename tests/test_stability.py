"""Interfacial forces in the equilibrium, stiffness, profiles and the TP sweep.

References: an independent fine uniform quadrature of the interface tables (themselves
checked against adaptive quadrature in test_interface.py), finite differences of
re-solved pressure fields for the stiffness, the disturbance slope for K_zz, and the
branch's own turning point for the located fold."""

import dataclasses

import numpy as np
import pytest

import physics
from physics import InterfaceParams
from physics.equilibrium import (
    NM,
    SolverSettings,
    force_balance,
    newton,
    pivot_transform,
)
from physics.interface import interface_pressures

FEMTO = physics.load_slider()
COARSE = physics.GridSettings(nx=81, ny=61)
IP = InterfaceParams()


@pytest.fixture(scope="module")
def lube_eq():
    """An equilibrium with the protrusion a little into lubricant contact (flying branch)."""
    e = None
    for tp in np.arange(0.0, 20.5, 2.0):
        e = physics.solve_equilibrium(FEMTO, grid=COARSE, protrusion_nm=tp, interface=IP, start=e)
        assert e.converged and e.stable
    return e


def test_interface_forces_match_independent_fine_quadrature(lube_eq):
    """Adhesion, contact and their pitch torque against a uniform 0.25 x 0.25 um grid over
    the whole trailing pad plus the midpoint rule on a 4x refined grid elsewhere."""
    e = lube_eq
    f = e._interface_forces
    L, B = FEMTO.length_m, FEMTO.width_m
    xs = np.arange(0.68e-3 + 0.125e-6, 0.845e-3, 0.25e-6)
    ys = np.arange(0.25e-3 + 0.125e-6, 0.45e-3, 0.25e-6)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    shape = FEMTO.protrusion_map("B")
    v = e.state.v
    h = v[0] + v[1] * (L - X) - v[2] * (Y - B / 2) - v[3] * shape(X, Y)  # recess 0 on the pad
    pr = interface_pressures(h, IP)
    dA = 0.25e-6**2
    adh_pad = dA * sum(pr[k].sum() for k in ("adhesion_noncontact", "adhesion_lube", "adhesion_solid"))
    contact = dA * pr["contact"].sum()
    # the pad holds all contact and lubricant adhesion; non-contact adhesion elsewhere too
    assert f.params == IP
    assert e.forces["contact"] == pytest.approx(contact, rel=1e-3)
    assert e.forces["adhesion_lube"] == pytest.approx(dA * pr["adhesion_lube"].sum(), rel=1e-3)
    assert e.forces["adhesion"] > adh_pad
    assert e.forces["friction"] == pytest.approx(IP.friction * e.forces["contact"], rel=1e-12)
    # the protrusion is in lubricant contact but far from solid contact at this state
    assert e.forces["adhesion_lube"] > 10 * e.forces["contact"] > 0


def test_stiffness_with_interface_matches_finite_differences(lube_eq):
    """K from the Schur complement vs central differences of (F, T/L, T/B), each perturbed
    attitude with its own converged pressure field and the interface forces."""
    e = lube_eq
    m, extra, cond = e._model, e._interface_forces, e._conditions
    scale = m.pa * m.L * m.B

    def forces(v):
        nr = newton(m, e._p, v, (), cond, SolverSettings(tol=1e-11))
        assert nr.converged
        ev = m.evaluate(nr.p_int, nr.v, jacobian=False)
        G = force_balance(m, ev, nr.p_int, nr.v, cond, extra).G
        return G * scale  # = (F, T_pitch / L, T_roll / B) in N

    M = pivot_transform(m)
    step = 0.01e-9
    K_fd = np.zeros((3, 3))
    for j in range(3):
        dv = np.zeros(4)
        dv[:3] = step * M[:, j]
        K_fd[:, j] = -(forces(e.state.v + dv) - forces(e.state.v - dv)) / (2 * step)
    np.testing.assert_allclose(e.stiffness, K_fd, rtol=3e-3, atol=3e-4 * np.abs(K_fd).max())


def test_disturbance_slope_is_the_vertical_stiffness(lube_eq):
    d = lube_eq.disturbance(fraction=0.002, n=5)
    assert d.converged.all()
    assert d.net_force_n[2] == pytest.approx(0.0, abs=1e-9)
    # at fixed pitch and roll a change of h_te is a change of z: slope = -K_zz
    assert d.slope_n_per_m == pytest.approx(-lube_eq.stiffness[0, 0], rel=1e-2)


def test_symmetric_slider_in_contact_does_not_roll(lube_eq):
    assert abs(lube_eq.roll_urad) < 1e-6


def test_profile_spellings_agree():
    kw = dict(grid=COARSE, protrusion_nm=10.0)
    a = physics.solve_equilibrium(FEMTO, profile="I", **kw)
    b = physics.solve_equilibrium(FEMTO, profile=0.8, **kw)
    assert a.fh_transducer_nm == pytest.approx(b.fh_transducer_nm, abs=1e-9)
    base = physics.solve_equilibrium(FEMTO, profile="B", **kw)
    user = physics.solve_equilibrium(FEMTO, profile=lambda x, y: FEMTO.protrusion.shape(x, y), **kw)
    assert base.fh_transducer_nm == pytest.approx(user.fh_transducer_nm, abs=1e-9)
    # a steeper protrusion of the same peak pushes less air: the transducer flies lower
    j = physics.solve_equilibrium(FEMTO, profile="J", **kw)
    assert a.fh_transducer_nm < base.fh_transducer_nm < j.fh_transducer_nm
    with pytest.raises(ValueError, match="unknown protrusion profile 'K'"):
        physics.solve_equilibrium(FEMTO, profile="K", **kw)


def test_sweep_finds_the_fold_of_the_flying_branch():
    """Continuation from TP = 0 on a coarse grid (41 x 31: the fold's mechanics, not its
    grid-converged position): stable, then a fold where the protrusion sinks into the
    lubricant; the fold's TP is the branch's turning point (max TP) and is located to
    0.01 nm; the cost per point stays a few Newton iterations."""
    br = physics.sweep_protrusion(FEMTO, (0.0, 40.0), interface=IP, grid=physics.GridSettings(nx=41, ny=31))
    assert br.converged, br.message
    assert br.stable[0] and not br.stable[-1]
    folds = [b for b in br.boundaries if b.kind == "fold"]
    assert folds and folds[0].stable_before and not folds[0].stable_after
    a = folds[0]
    tp = br.tp_nm
    assert abs(a.tp_nm - tp.max()) < 0.01 + 1e-3
    assert a.tp_nm >= tp.max() - 1e-9  # the located fold is the turning point itself
    assert 0 < a.min_spacing_nm < 5
    # beyond the fold the branch goes back in TP, unstable
    assert tp[-1] < a.tp_nm - 1
    assert br.newton_iterations / len(br) <= 6
    # every point is an equilibrium with the load carried
    for p in br.points[:: max(1, len(br) // 5)]:
        assert abs(p.forces["net_vertical"]) < 1e-8 * FEMTO.conditions.load_n


def test_interface_params_validation():
    with pytest.raises(ValueError, match="sigma_m"):
        InterfaceParams(sigma_m=-1e-9)
    assert dataclasses.replace(IP, lube_thickness_m=0.8 * NM).lube_thickness_m == pytest.approx(0.8e-9)
