"""Geometry on the grid: flux segments cut at step edges at any angle.

References: exact polygon areas (shoelace formula) and exact line-edge crossings for the
segment pieces; the infinitely wide 1-D step bearing solved by shooting (tests/problems.py)
for the series flux across a step that lies inside a cell; finite differences for the
Jacobians of the cut scheme (crossing pressures, piecewise force integral).
"""

import dataclasses

import numpy as np
import pytest
from problems import check_jacobians, reynolds_1d

import physics
from physics.equilibrium import force_balance, get_model
from physics.grid import split_segments
from physics.slider import Region, Slider

MM = 1e-3
PAD = ((0.12, 0.2), (0.33, 0.15), (0.36, 0.65), (0.15, 0.6))  # mm, no edge parallel to an axis


def slanted_slider(**conditions) -> Slider:
    """A purpose-made slider: two pads with slanted edges (one over a 150 nm step region)
    on a 2 um base recess."""
    poly = lambda pts: tuple((x * MM, y * MM) for x, y in pts)  # noqa: E731
    regions = (Region("step", 150e-9, poly([(0.05, 0.1), (0.35, 0.05), (0.40, 0.75), (0.1, 0.7)])),
               Region("pad", 0.0, poly(PAD)),
               Region("tpad", 0.0, poly([(0.7, 0.3), (0.97, 0.33), (0.96, 0.47), (0.72, 0.5)])))
    return Slider(name="slanted", length_m=1 * MM, width_m=0.8 * MM, thickness_m=0.2 * MM,
                  base_recess_m=2e-6, regions=regions, conditions=physics.Conditions(**conditions))


def shoelace(pts) -> float:
    x, y = np.array(pts).T
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def test_pieces_cut_segments_at_the_exact_crossings():
    """One line y = 0.4 mm through the pad: its pieces end exactly where the pad's two
    slanted side edges cross it (analytic intersection), the recess of each piece is the
    recess there, and the fractions of every segment add up to 1."""
    s = slanted_slider()
    x = np.linspace(0, 1, 21) * MM
    n = len(x) - 1
    pc = split_segments(s.recess, s.step_edges(), np.ones(n, bool), np.full(n, 0.4 * MM), x[:-1], x[1:])
    np.testing.assert_allclose(np.bincount(pc.segment, pc.fraction, n), 1.0, rtol=0, atol=1e-14)
    ends = x[pc.segment] + pc.stop * (x[1] - x[0])
    (x1, y1), (x2, y2), (x3, y3), (x4, y4) = PAD
    left = x4 + (0.4 - y4) / (y1 - y4) * (x1 - x4)  # edge 4 -> 1
    right = x2 + (0.4 - y2) / (y3 - y2) * (x3 - x2)  # edge 2 -> 3
    for edge in (left, right):
        assert np.min(np.abs(ends / MM - edge)) < 1e-12
    np.testing.assert_array_equal(pc.recess_m, s.recess(pc.x_m, pc.y_m))


def test_pieces_give_the_exact_pad_area():
    """The x-segments' pieces tile the slider (two half-height strips per cell); the pieces
    on the pads add up to their shoelace area up to the midpoint rule across each strip,
    which converges (0.12 %, 0.024 %, 0.009 % on 41 x 31, 81 x 61, 161 x 121).  Cell-centre
    sampling (the staircase the air bearing used before) stays at ~0.2 %."""
    s = slanted_slider()
    exact = sum(shoelace(r.polygon) for r in s.regions[1:])
    errs, stair = [], []
    for grid in [(41, 31), (81, 61), (161, 121)]:
        m = get_model(s, grid=physics.GridSettings(*grid))
        pc = m.pieces
        on_x = m.seg_dir_x[pc.segment]
        area = pc.fraction * m.seg_delta[pc.segment] * m.seg_len[pc.segment] * m.L**2
        assert area[on_x].sum() == pytest.approx(m.L * m.B, rel=1e-12)  # the slider is tiled
        errs.append(abs(area[on_x & (pc.recess_m == 0.0)].sum() / exact - 1))
        cells = np.outer(np.diff(m.x), np.diff(m.y))
        stair.append(abs(cells[m.cell_recess == 0.0].sum() / exact - 1))
    assert errs[0] < 2e-3 and errs[1] < 4e-4 and errs[2] < 1.5e-4, errs
    assert errs[2] < 0.1 * stair[2], (errs, stair)


def _step_slider(step_x_m: float, nx: int, cut: bool) -> Slider:
    """A wide (4 L) step bearing: 300 nm deeper ahead of ``step_x_m``; the step edge is
    tilted by 1e-3 of a cell across the width so no grid line is forced onto it.  With
    ``cut`` False the edge is not given to the solver (the recess is only sampled)."""
    L, W, depth = 1 * MM, 4 * MM, 300e-9
    tilt = 1e-3 * L / (nx - 1)
    x0, x1 = step_x_m - tilt / 2, step_x_m + tilt / 2

    def recess(x, y):
        xs = x0 + (x1 - x0) * np.asarray(y) / W
        return np.where(np.asarray(x) < xs, depth, 0.0)

    return Slider(name="step", length_m=L, width_m=W, thickness_m=0.3 * MM, recess_fn=recess,
                  step_edges_m=((x0, 0.0, x1, W),) if cut else (),
                  conditions=physics.Conditions(speed_m_s=5.0, slip="fk"))


def test_step_inside_a_cell_matches_the_1d_step_bearing():
    """Rayleigh step bearing (compressible, FK slip; 1-D shooting reference, the slider
    4 L wide) with the step at two places inside a cell of a 41-node grid: the centreline
    pressures ahead of the trailing-edge layer (x < 0.9 L) are within 0.5 % of the peak from
    the cut segments wherever the step lies; sampling the recess at the segments instead (no
    cut: a staircase) errs by several per cent where the step falls between samples."""
    nx, L = 41, 1 * MM
    h_te, pitch = 50e-9, 50e-6
    grid = physics.GridSettings(nx=nx, ny=11, transducer_refinement=0, step_refinement=0)
    errs = {True: [], False: []}
    for offset in (0.25, 0.7):
        s_cut = _step_slider(0.0, nx, True)
        x = None
        for cut in (True, False):
            if x is None:  # the grid (no line is forced onto a tilted edge)
                x = physics.solve_pressure(s_cut, 100, 50, 0, grid=grid).x_m
                i = int(np.searchsorted(x, 0.6 * L))
                step = x[i] + offset * (x[i + 1] - x[i])
                P1 = reynolds_1d(lambda xx, xs=step: h_te + pitch * (L - xx) + np.where(xx < xs, 300e-9, 0.0), L,
                                 s_cut.conditions, breaks=(step,), rtol=1e-7)[0]  # (1e-7: ample for 0.5 %)
            s = _step_slider(step, nx, cut)
            r = physics.solve_pressure(s, h_te * 1e9, pitch * 1e6, 0.0, grid=grid)
            assert r.converged, r.message
            np.testing.assert_array_equal(r.x_m, x)
            j = int(np.argmin(np.abs(r.y_m - s.width_m / 2)))
            ref = P1(x / L)
            ahead = x < 0.9 * L
            errs[cut].append(np.abs(r.p_pa[ahead, j] / s.conditions.ambient_pressure_pa - ref[ahead]).max()
                             / (ref.max() - 1))
    assert max(errs[True]) < 5e-3, errs
    assert max(errs[False]) > 3 * max(errs[True]), errs


def test_cut_scheme_jacobian_matches_finite_differences():
    """dR/dP, dR/dv and the force-balance Jacobians (crossing pressures from the
    tridiagonal chain, piecewise force integral, CML's intermolecular force) vs central
    differences on the slanted slider with a skewed, rotating disk."""
    s = slanted_slider()
    cond = dataclasses.replace(s.conditions, skew_deg=8.0, disk_radius_m=0.02, imf_a_j=1e-19, imf_b_jm6=1e-76)
    m = get_model(s, cond, physics.GridSettings(nx=25, ny=21))
    assert m.nc > 100  # many cut segments
    check_jacobians(m, cond, np.array([8e-9, 60e-6, 2e-6, 0.0]))


def test_slanted_slider_lift_converges():
    """Lift at a fixed attitude on nested grids of the slanted slider: successive
    differences shrink (order > 1) and 81 x 61 is within 1 % of the extrapolated value."""
    s = slanted_slider()
    base = physics.GridSettings(nx=41, ny=31)
    lifts = [physics.solve_pressure(s, 10, 100, 2, grid=base.refined(f)).lift_n for f in (1, 2, 4)]
    order = np.log2(abs(lifts[1] - lifts[0]) / abs(lifts[2] - lifts[1]))
    assert order > 1.0, (order, lifts)
    extrap = lifts[2] + (lifts[2] - lifts[1]) / (2**order - 1)
    assert abs(lifts[1] / extrap - 1) < 1e-2, (lifts, extrap)


def test_intermolecular_force_on_a_flat_slider_is_area_times_pressure():
    """CML's van der Waals pressure -A/(6 pi h^3) + B/(45 pi h^9) on a flat slider flying
    parallel at h: the force is exactly the area times p(h) (no torque about the centre);
    the CML reader switches it on from run.dat's use_imf."""
    from problems import plane_slider

    s = plane_slider(width_ratio=0.8, imf_a_j=1e-19, imf_b_jm6=1e-76)
    m = get_model(s, grid=physics.GridSettings(nx=21, ny=17))
    h = 2e-9
    ev = m.evaluate(np.ones(m.n), np.array([h, 0, 0, 0]), jacobian=False)
    bal = force_balance(m, ev, np.ones(m.n), np.array([h, 0, 0, 0]), s.conditions)
    p = -1e-19 / (6 * np.pi * h**3) + 1e-76 / (45 * np.pi * h**9)
    assert bal.info["intermolecular"] == pytest.approx(p * s.length_m * s.width_m, rel=1e-9)
    assert abs(bal.info["intermolecular_pitch"]) < 1e-9 * abs(p) * s.length_m**2 * s.width_m
    with pytest.raises(ValueError, match="imf_a_j must be a number"):
        physics.Conditions(imf_a_j=-1.0)
