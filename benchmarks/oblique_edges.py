"""Order of the air-bearing discretization at an oblique step edge (issue 14).

The project's Reynolds scheme (``physics.reynolds.ReynoldsModel.evaluate``: quarter-face
flux segments cut at the step edges, pieces chained in series) is run in its diffusive
limit, where it has an exact solution to compare with: continuum flow (Q = 1), a disk
speed of 1e-5 m/s (Couette / Poiseuille ratio ~1e-6) and a slider whose recess steps
from ``--deep`` to ``--shallow`` across one straight edge at an angle to the grid.  The
steady equation is then div(H^3 grad u) = 0 for u = P^2, whose solution with the boundary
values of a piecewise-linear u (continuous, its tangential derivative continuous, the
normal flux H^3 du/dn continuous across the edge) is that same piecewise-linear u.  The
discrete scheme is exact in u along any line across a step at right angles (the series
chain), so any error here comes from the edge's obliqueness.

A second case keeps the Couette term: a Rayleigh step (deep upstream, shallow
downstream, continuum flow) whose edge is tilted against the disk velocity, with the
boundary values of the 1-D solution across the edge, which then solves the 2-D problem
(it depends on the normal coordinate only; the velocity's component along the edge does
not enter the divergence).  Inside each region the 1-D flux q = Lam_n H P - H^3 P dP/dxi is
constant, which integrates in closed form to xi(P) = H^3 [(P - P0)/a + q/a^2 ln((a P - q)/
(a P0 - q))], a = Lam_n H; P(xi) is found by root finding to 1e-15.

Printed: the largest node error in P and the error of the lift integral (sum of the
model's own force weights) against the exact integral, with the observed order between
successive grids; for the Rayleigh step the largest and rms node errors.  An edge on a
grid line (0 degrees) is exact (second order with the Couette term); at 20 and 45 degrees
the error falls at first order: the two-point flux of each segment cannot represent the
pressure gradient along an edge that crosses its strip at an angle (the tangential flux
of the strip's two sides differs, and the strip's half-face is sampled at one level).

    python benchmarks/oblique_edges.py > docs/cmlair/oblique-edges.md  # then the notes
"""

from __future__ import annotations

import argparse
import math

import numpy as np
from scipy.optimize import brentq

import physics
from physics.reynolds import H_REF, ReynoldsModel

MM = 1e-3


class _Dirichlet(ReynoldsModel):
    """The model with given pressures on its boundary nodes instead of ambient."""

    boundary_p: np.ndarray

    def full_pressure(self, p_int):
        P = self.boundary_p.copy()
        P[self.interior] = p_int
        return P


def case(angle_deg: float, shallow_m: float, deep_m: float, x0_mm=(0.5123, 0.5)):
    """Slider (1 mm square), exact u = P^2 and its integral of P - 1 over the slider."""
    a = math.radians(angle_deg)
    n = np.array([math.cos(a), math.sin(a)])  # unit normal from the shallow to the deep side
    t = np.array([-n[1], n[0]])
    xb = x0_mm[0] + math.tan(a) * x0_mm[1]  # where the edge (along t) meets y = 0 and y = 1 mm
    xt = x0_mm[0] - math.tan(a) * (1 - x0_mm[1])
    ratio = (shallow_m / deep_m) ** 3  # K_shallow / K_deep: jump of the normal gradient

    def u_exact(x_mm, y_mm):
        s = (x_mm - x0_mm[0]) * n[0] + (y_mm - x0_mm[1]) * n[1]
        tt = (x_mm - x0_mm[0]) * t[0] + (y_mm - x0_mm[1]) * t[1]
        return 4.0 + 0.5 * (tt + np.where(s > 0, ratio * s, s))

    pad = physics.Region("shallow", shallow_m, ((0.0, 0.0), (xb * MM, 0.0), (xt * MM, MM), (0.0, MM)))
    cond = physics.Conditions(speed_m_s=1e-5, slip="continuum")
    slider = physics.Slider(name="oblique", length_m=MM, width_m=MM, thickness_m=0.2 * MM,
                            base_recess_m=deep_m, regions=(pad,), conditions=cond)
    m = 4000  # midpoint rule for the exact integral of P - 1 (P = sqrt(u))
    c = (np.arange(m) + 0.5) / m
    X, Y = np.meshgrid(c, c, indexing="ij")
    lift = float(np.mean(np.sqrt(u_exact(X, Y)) - 1.0))  # / (p_a L B)
    return slider, u_exact, lift


def rayleigh_case(angle_deg: float, lam_n: float = 50.0, h_deep: float = 3.0, h_shallow: float = 1.0,
                  p_edge: float = 3.0, x0_mm=(0.5123, 0.5)):
    """Slider (1 mm square, recess ``h_deep`` x 10 nm upstream of an edge tilted by
    ``angle_deg``, ``h_shallow`` x 10 nm downstream) and its exact P(x_mm, y_mm): the 1-D
    solution across the edge with normal bearing number ``lam_n`` and P = ``p_edge`` on it,
    its flux chosen so that P stays positive to 1 mm downstream."""
    a = math.radians(angle_deg)
    n = np.array([math.cos(a), math.sin(a)])  # unit normal, deep -> shallow
    lam_scale = 6 * 1.8e-5 * MM / (101325 * H_REF**2)
    a1, a2 = lam_n * h_deep, lam_n * h_shallow
    pc = p_edge

    def reach(q):  # distance downstream at which P would fall to 0
        r = a2 * pc / q
        return h_shallow**3 * (pc / a2) * (-1 + math.log(1 / (1 - r)) / r)

    q = brentq(lambda q: reach(q) - 1.0, a2 * pc * (1 + 1e-12), a1 * pc * (1 - 1e-12))

    def xi_of(P, a_, h):
        return h**3 * ((P - pc) / a_ + q / a_**2 * np.log(np.abs((a_ * P - q) / (a_ * pc - q))))

    def p_of(xi):
        out = np.empty(xi.size)
        for k, s in enumerate(xi.ravel()):
            if s == 0:
                out[k] = pc
            elif s < 0:  # upstream: P rises towards the edge from its asymptote q / a1
                out[k] = brentq(lambda P, s=s: xi_of(P, a1, h_deep) - s, q / a1 * (1 + 1e-15), pc,
                                xtol=1e-15, rtol=1e-15)
            else:  # downstream: P falls
                out[k] = brentq(lambda P, s=s: xi_of(P, a2, h_shallow) - s, 1e-9, pc, xtol=1e-15, rtol=1e-15)
        return out.reshape(xi.shape)

    def p_exact(x_mm, y_mm):
        return p_of((x_mm - x0_mm[0]) * n[0] + (y_mm - x0_mm[1]) * n[1])

    xb = x0_mm[0] + math.tan(a) * x0_mm[1]
    xt = x0_mm[0] - math.tan(a) * (1 - x0_mm[1])
    pad = physics.Region("shallow", h_shallow * H_REF, ((xb * MM, 0.0), (MM, 0.0), (MM, MM), (xt * MM, MM)))
    cond = physics.Conditions(speed_m_s=lam_n / (lam_scale * math.cos(a)), slip="continuum", viscosity_pa_s=1.8e-5,
                              ambient_pressure_pa=101325.0)
    slider = physics.Slider(name="rayleigh", length_m=MM, width_m=MM, thickness_m=0.2 * MM,
                            base_recess_m=h_deep * H_REF, regions=(pad,), conditions=cond)
    return slider, p_exact


EVEN = dict(step_refinement=0.0, trailing_refinement=0.0, transducer_refinement=0.0)


def solve(slider, u_exact, n: int, exact_is_p: bool = False, grid_options=None):
    model = _Dirichlet(slider, grid=physics.GridSettings(nx=n, ny=n, **(grid_options or {})))
    XN, YN = np.meshgrid(model.x / MM, model.y / MM, indexing="ij")
    p_exact = (u_exact(XN, YN) if exact_is_p else np.sqrt(u_exact(XN, YN))).ravel()
    model.boundary_p = p_exact.copy()
    v = np.zeros(4)
    p = np.full(model.n, 2.0)
    import scipy.sparse.linalg as spl

    for _ in range(30):  # Newton
        ev = model.evaluate(p, v)
        dp = spl.spsolve(ev.R_P, -ev.R)
        p += dp
        if np.abs(dp).max() < 1e-13:
            break
    ev = model.evaluate(p, v, jacobian=False)
    err = model.full_pressure(p) - p_exact
    return float(np.abs(err).max()), float(ev.W[0]), len(model.x), len(model.y), float(np.sqrt(np.mean(err**2)))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grids", type=int, nargs="+", default=[21, 41, 81, 161])
    ap.add_argument("--angles", type=float, nargs="+", default=[0.0, 20.0, 45.0])
    ap.add_argument("--shallow", type=float, nargs="+", default=[1e-6, 0.2e-6], help="shallow side (m)")
    ap.add_argument("--deep", type=float, default=2e-6, help="deep side (m)")
    ap.add_argument("--case", choices=("diffusive", "rayleigh", "both"), default="both")
    args = ap.parse_args(argv)
    print("# Order of the scheme at an oblique step edge (`benchmarks/oblique_edges.py`)")
    if args.case in ("diffusive", "both"):
        diffusive_table(args)
    if args.case in ("rayleigh", "both"):
        rayleigh_table(args)


def rayleigh_table(args) -> None:
    print("\n## Rayleigh step with the Couette term\n")
    print("Continuum flow, recess 30 nm upstream of the edge and 10 nm downstream, bearing number "
          "50 across the edge (disk velocity along x), P = 3 on the edge; an evenly spaced grid "
          "(no clustering).  Node errors in P (units of p_a).\n")
    print("| edge angle | grid | max node error | order | rms node error | order |")
    print("| --- | --- | --- | --- | --- | --- |")
    for angle in args.angles:
        slider, p_exact = rayleigh_case(angle)
        prev = None
        for n in args.grids:
            emax, _, nx, ny, erms = solve(slider, p_exact, n, exact_is_p=True, grid_options=EVEN)
            o1 = o2 = ""
            if prev is not None:
                o1, o2 = f"{math.log2(prev[0] / emax):.2f}", f"{math.log2(prev[1] / erms):.2f}"
            prev = (emax, erms)
            print(f"| {angle:g}° | {nx}×{ny} | {emax:.2e} | {o1} | {erms:.2e} | {o2} |", flush=True)


def diffusive_table(args) -> None:
    print("\n## Diffusive limit\n")
    print("Exact piecewise-linear u = P^2; errors in P (units of p_a) and in "
          "the lift integral (units of p_a L B).  order = log2 of the ratio of successive errors.\n")
    print("| edge angle | spacing ratio | grid | max node error | order | lift error | order |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for angle in args.angles:
        for shallow in args.shallow:
            slider, u_exact, lift = case(angle, shallow, args.deep)
            prev = None
            for n in args.grids:
                emax, w, nx, ny, _ = solve(slider, u_exact, n)
                el = w - lift
                if prev is None:
                    o1 = o2 = ""
                else:
                    o1 = f"{math.log2(prev[0] / emax):.2f}" if emax > 1e-12 else ""
                    o2 = f"{math.log2(abs(prev[1] / el)):.2f}" if abs(el) > 1e-9 else ""
                prev = (emax, el)
                print(f"| {angle:g}° | {shallow / args.deep:g} | {nx}×{ny} | {emax:.2e} | {o1} | {el:+.2e} | {o2} |")


if __name__ == "__main__":
    main()
