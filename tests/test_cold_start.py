"""Cold starts (no ``start``) of the equilibrium solve over the protrusion range, with and
without interfacial forces, and the drivers built on them.

References: the force balance re-checked at each solved attitude with the air pressure
re-solved from ambient (an independent pressure solve), warm-started solves from the
previous TP (the tangent-predicted continuation the sweeps use), and the old nominal start
where it already cleared the disk.

Cost: a grid of 61 x 45 nodes, and for the interface tests a 4x coarser interface
quadrature (2 x 4 um sub-cells instead of 0.5 x 1 um: 7.6k points instead of 73k; d* moves
by < 0.001 nm), keep the file to well under a minute on two cores; the interfacial forces
on the production quadrature dominate every iteration at any grid (~0.27 s).  The same TP
scan on the production quadrature is ``-m slow``."""

import dataclasses
import json
import math

import numpy as np
import pytest

import physics
import physics.equilibrium
from physics.__main__ import main
from physics.equilibrium import (
    NM,
    SolverSettings,
    body_spacing,
    build_equilibrium,
    default_start,
    force_balance,
    get_model,
    newton,
    sensitivity,
)
from physics.quadrature import InterfaceForces, SurfaceQuadrature
from physics.reynolds import AIR_FLOOR_M

FEMTO = physics.load_slider()
GRID = physics.GridSettings(nx=61, ny=45)
IP = physics.InterfaceParams()  # the study's Table-1 defaults
TPS = [float(tp) for tp in range(0, 50, 5)]
CAPPED = SolverSettings(max_iter=10)  # a warm step converges in ~4; one past a fold need not run to 60


def _coarse_interface(case):
    """physics.Case.interface_forces with the coarser test quadrature (cached per model)."""
    model, params = case.model, case.interface
    if params is None:
        return None
    cache = model.derived.setdefault("test: coarse interface", {})
    if params not in cache:
        cache[params] = InterfaceForces(model, params, SurfaceQuadrature.build(model, fine_m=(2e-6, 4e-6)))
    return cache[params]


@pytest.fixture
def coarse_quadrature(monkeypatch):
    monkeypatch.setattr(physics.Case, "interface_forces", property(_coarse_interface))


def residual_over_load(eq) -> np.ndarray:
    """|(F, T_pitch / L, T_roll / B)| / load at the attitude of ``eq``: net force and torques
    (air bearing, shear, static torques, interfacial forces, load) with the pressure
    re-solved from ambient at that fixed attitude, independently of eq's own pressure."""
    m, cond = eq._model, eq._conditions
    nr = newton(m, np.ones(m.n), eq.state.v.copy(), (), cond, SolverSettings(tol=1e-11))
    assert nr.converged, nr.message
    ev = m.evaluate(nr.p_int, nr.v, jacobian=False)
    G = force_balance(m, ev, nr.p_int, nr.v, cond, eq._interface_forces).G
    return np.abs(G * m.pa * m.L * m.B) / cond.load_n


def flying(eq, interface) -> bool:
    return eq.converged and (interface is None or (eq.stable and eq.min_spacing_nm > 0))


def same_state(a, b):
    assert a.h_te_nm == pytest.approx(b.h_te_nm, abs=1e-6)
    assert a.pitch_urad == pytest.approx(b.pitch_urad, abs=1e-6)
    assert a.roll_urad == pytest.approx(b.roll_urad, abs=1e-6)
    assert a.min_spacing_nm == pytest.approx(b.min_spacing_nm, abs=1e-6)


def check_cold_starts_over_the_tp_range(interface):
    prev = None
    compared = 0
    states = {}
    for tp in TPS:
        eq = physics.solve_equilibrium(FEMTO, grid=GRID, protrusion_nm=tp, interface=interface)
        assert isinstance(eq, physics.Equilibrium) and eq.protrusion_nm == tp
        assert eq.converged, f"TP = {tp}: {eq.message}"
        assert eq.stable, f"TP = {tp}: {eq.message}"
        res = residual_over_load(eq)
        assert res.max() < 1e-9, f"TP = {tp}: {res}"
        assert abs(eq.forces["net_vertical"]) < 1e-8 * FEMTO.conditions.load_n
        if interface is None:
            assert eq.message == "converged" and eq.min_spacing_nm > AIR_FLOOR_M / NM
        if prev is not None:
            warm = physics.solve_equilibrium(FEMTO, grid=GRID, protrusion_nm=tp, interface=interface, start=prev,
                                             settings=CAPPED)
            if warm.converged and warm.stable and (warm.min_spacing_nm > 0) == (eq.min_spacing_nm > 0):
                same_state(eq, warm)
                compared += 1
            else:
                # only across the fold: the warm start from the flying state leaves the
                # flying branch (it ends there), and the cold start is not on it either
                assert flying(prev, interface) and not flying(warm, interface) and not flying(eq, interface), \
                    f"TP = {tp}: cold {eq.message}; warm {warm.message}"
        prev = states[tp] = eq
    if interface is None:
        assert compared == len(TPS) - 1
    else:
        # the flying state up to the fold (22.58 nm on this grid, see the next test), then
        # the contact state: every warm start but the one across the fold agrees
        assert compared == len(TPS) - 2
        assert all(flying(states[tp], interface) == (tp < 22.58) for tp in TPS)


def test_cold_starts_over_the_tp_range_on_air():
    """Cold starts at TP = 0, 5, ..., 45 nm on the default slider, air alone: no exception
    (TP >= 20 crashed with an AttributeError), each converged, stable, a true equilibrium
    (reference: the force balance with the pressure re-solved from ambient at its attitude,
    to 1e-9 of the load) and the state the warm start from the cold state 5 nm below
    reaches (reference: the tangent-predicted continuation the sweeps use), to solver
    precision."""
    check_cold_starts_over_the_tp_range(None)


def test_cold_starts_over_the_tp_range_with_interface(coarse_quadrature):
    """The same with the interfacial forces (Table-1 defaults): the flying state below the
    fold of the flying branch (22.58 nm on this grid), the stable contact state above it.
    References as on air; the cold start never returns another state where the warm start
    from the flying state 5 nm below stays on the flying branch, and agrees with the warm
    start wherever both are on the same branch (all but the step across the fold)."""
    check_cold_starts_over_the_tp_range(IP)


@pytest.mark.slow
def test_cold_starts_over_the_tp_range_with_interface_production_quadrature():
    """As above on the production interface quadrature (~1 minute alone, 73k quadrature points)."""
    check_cold_starts_over_the_tp_range(IP)


def test_cold_start_lands_on_the_flying_state_next_to_the_fold(coarse_quadrature):
    """Within a nm below the fold of the flying branch (22.58 nm on this grid, located by
    pseudo-arclength continuation) the direct cold start lands on the unstable state beyond
    the fold; the homotopy in TP must still return the flying state (reference: the warm
    start from the flying state at 20 nm) and, past the fold, the contact state (reference:
    the warm start from the contact state at 25 nm)."""
    base = physics.solve_equilibrium(FEMTO, grid=GRID, protrusion_nm=20.0, interface=IP)
    eq = physics.solve_equilibrium(FEMTO, grid=GRID, protrusion_nm=22.0, interface=IP)
    assert eq.converged and eq.stable and eq.min_spacing_nm > 0, eq.message
    assert "homotopy" in eq.message
    same_state(eq, physics.solve_equilibrium(FEMTO, grid=GRID, protrusion_nm=22.0, interface=IP, start=base))
    past = physics.solve_equilibrium(FEMTO, grid=GRID, protrusion_nm=23.0, interface=IP)
    assert past.converged and past.stable and past.min_spacing_nm < 0 and "solid contact" in past.message
    contact = physics.solve_equilibrium(FEMTO, grid=GRID, protrusion_nm=25.0, interface=IP)
    same_state(past, physics.solve_equilibrium(FEMTO, grid=GRID, protrusion_nm=23.0, interface=IP, start=contact))


def test_default_start_clears_the_disk():
    """Reference: the nominal start (15 nm at the trailing edge, 100 urad), kept unchanged
    where it already clears the disk by 15 nm (TP = 0: heater-off cold starts and sweeps
    from TP = 0 are bit for bit what they were); elsewhere h_te is raised until the least
    spacing is that 15 nm.  A slider with a region raised above the ABS plane now solves
    from cold too (it crashed the same way), checked by the re-solved force balance."""
    m = get_model(FEMTO, None, GRID)
    assert np.array_equal(default_start(FEMTO), [15e-9, 100e-6, 0.0])
    assert np.array_equal(default_start(FEMTO, m, 0.0), default_start(FEMTO))
    for tp in TPS[1:]:
        q = default_start(FEMTO, m, tp)
        assert q[1:] == pytest.approx([100e-6, 0.0]) and q[0] > 15e-9 + 0.5 * tp * NM
        assert m.node_spacing(np.append(q, tp * NM)).min() == pytest.approx(15e-9, rel=1e-9)
    bump = physics.Region("raised bump", -20e-9, ((0.80e-3, 0.30e-3), (0.84e-3, 0.30e-3), (0.84e-3, 0.40e-3),
                                                   (0.80e-3, 0.40e-3)))
    raised = FEMTO.replace(regions=FEMTO.regions + (bump,))
    eq = physics.solve_equilibrium(raised, grid=GRID)
    assert eq.converged and eq.stable, eq.message
    assert residual_over_load(eq).max() < 1e-9
    assert eq.min_spacing_nm < eq.h_te_nm - 15  # the bump flies 20 nm below the ABS plane


def test_cli_solve_with_protrusion(capsys):
    """``python -m physics solve --protrusion-nm 20`` (the command of the issue, default
    grid) exits 0 with the equilibrium that the warm start from the 15 nm state reaches
    (reference), to solver precision."""
    assert main(["solve", "--protrusion-nm", "20", "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert rec["converged"] and rec["stable"] and rec["message"] == "converged"
    e15 = physics.solve_equilibrium(FEMTO, protrusion_nm=15.0)
    warm = physics.solve_equilibrium(FEMTO, protrusion_nm=20.0, start=e15)
    assert rec["h_te_nm"] == pytest.approx(warm.h_te_nm, abs=1e-6)
    assert rec["pitch_urad"] == pytest.approx(warm.pitch_urad, abs=1e-6)
    assert rec["min_spacing_nm"] == pytest.approx(warm.min_spacing_nm, abs=1e-6)


def test_sweep_from_a_cold_start_at_25_nm():
    """``sweep_protrusion(slider, (25, 30))`` without a start (it crashed): reaches the end;
    its first point is the cold start at 25 nm and its last the warm start from there to
    30 nm (references), to solver precision; every point carries the load."""
    br = physics.sweep_protrusion(FEMTO, (25.0, 30.0), grid=GRID)
    assert br.reached_end, br.message
    cold = physics.solve_equilibrium(FEMTO, grid=GRID, protrusion_nm=25.0)
    same_state(br.points[0], cold)
    same_state(br.points[-1], physics.solve_equilibrium(FEMTO, grid=GRID, protrusion_nm=30.0, start=cold))
    assert br.tp_nm[-1] == pytest.approx(30.0) and br.stable.all()
    assert max(abs(p.forces["net_vertical"]) for p in br.points) < 1e-8 * FEMTO.conditions.load_n


def test_protrusion_at_the_air_floor_is_not_a_crash():
    """On air alone at 3 gf and 5 m/s a steep (I) 30 nm protrusion flies with its tip below
    the 0.3 nm air-bearing floor while the slider body flies ~30 nm above the disk: an
    equilibrium, not "the air bearing cannot carry the load" (which the warm start from
    25 nm used to report).  References: the warm start from 25 nm, the re-solved force
    balance; a load that truly cannot be carried is still reported (test_equilibrium)."""
    cond = dataclasses.replace(FEMTO.conditions.with_load_gf(3.0), speed_m_s=5.0)
    kw = dict(conditions=cond, grid=GRID, profile="I")
    e25 = physics.solve_equilibrium(FEMTO, protrusion_nm=25.0, **kw)
    warm = physics.solve_equilibrium(FEMTO, protrusion_nm=30.0, start=e25, **kw)
    cold = physics.solve_equilibrium(FEMTO, protrusion_nm=30.0, **kw)
    for eq in (warm, cold):
        assert eq.converged and eq.stable, eq.message
        assert eq.min_spacing_nm < AIR_FLOOR_M / NM and "air-bearing floor" in eq.message
        assert body_spacing(eq._model, eq.state.v) > 20e-9
        assert residual_over_load(eq).max() < 1e-9
    same_state(cold, warm)


def test_failures_come_back_as_unconverged_results_not_exceptions():
    """Any Newton run that stops early - in its pressure-only first phase (the CRASH exit of
    the issue's traceback, or the iteration cap), or later - gives an Equilibrium with
    converged False, a message and NaN stiffness; the drivers return a Branch / BranchSet /
    LocalBoundaries saying why.  Reference: the documented contract."""
    m = get_model(FEMTO, None, GRID)
    cond = FEMTO.conditions
    body_in_disk = np.array([-1e-9, 100e-6, 0.0, 0.0])
    for nr in (newton(m, np.ones(m.n), body_in_disk, (0, 1, 2), cond, SolverSettings(), pressure_first=0.1,
                      crash_spacing=AIR_FLOOR_M),
               newton(m, np.ones(m.n), np.array([25e-9, 100e-6, 0.0, 20e-9]), (0, 1, 2), cond,
                      SolverSettings(max_iter=2), pressure_first=0.1)):
        assert not nr.converged and nr.bal is None  # stopped before the bordered phase
        eq = build_equilibrium(m, cond, nr, nr.v[3] / NM)
        assert not eq.converged and not eq.stable and eq.message
        assert np.isnan(eq.stiffness).all() and np.isnan(eq.eigenvalues).all() and math.isnan(eq.det_k)
        with pytest.raises(ValueError, match="no sensitivities"):
            sensitivity(nr)
    assert "CRASH" in newton(m, np.ones(m.n), body_in_disk, (0, 1, 2), cond, SolverSettings(), pressure_first=0.1,
                             crash_spacing=AIR_FLOOR_M).message
    for interface in (None, IP):
        eq = physics.solve_equilibrium(FEMTO, grid=GRID, protrusion_nm=20.0, interface=interface,
                                       settings=SolverSettings(max_iter=2))
        assert not eq.converged and "no equilibrium found from a cold start" in eq.message
        assert np.isnan(eq.stiffness).all() and not eq.stable
    br = physics.sweep_protrusion(FEMTO, (25.0, 30.0), grid=GRID, solver=SolverSettings(max_iter=2))
    assert not br.converged and len(br) == 1 and "no equilibrium at the start TP = 25.0 nm" in br.message
    heavy = cond.with_load_gf(60.0)
    tr = physics.trace_branches(FEMTO, (0.0, 10.0), conditions=heavy, grid=GRID)
    assert not tr.flying.converged and "cannot carry the load of 60 gf" in tr.flying.message
    loc = physics.locate_boundaries(FEMTO, 10.0, conditions=heavy, grid=GRID)
    assert loc.onset is None and "cannot carry the load of 60 gf" in loc.messages[0]
