"""TP sweep benchmark (issue 3): one pseudo-arclength sweep of femto-public (t = 1.0 nm,
profile B) from TP = 0 through the fold of the flying branch.

    python benchmarks/bench_sweep.py [--tp-max 30] [--nx 161 --ny 121]

Prints points, mean Newton iterations per point (target <= 4), rejected steps, wall time
per point and in all, and the located fold.  The whole study (``python -m physics study``)
reports its own time per case in ``study.json``.
"""

from __future__ import annotations

import argparse
import time

import physics


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--tp-max", type=float, default=30.0)
    ap.add_argument("--nx", type=int, default=physics.GridSettings().nx)
    ap.add_argument("--ny", type=int, default=physics.GridSettings().ny)
    args = ap.parse_args()
    slider = physics.load_slider()
    grid = physics.GridSettings(nx=args.nx, ny=args.ny)
    ip = physics.InterfaceParams()
    t = time.perf_counter()
    physics.solve_equilibrium(slider, grid=grid, interface=ip)
    t_setup = time.perf_counter() - t
    t = time.perf_counter()
    br = physics.sweep_protrusion(slider, (0.0, args.tp_max), interface=ip, grid=grid)
    wall = time.perf_counter() - t
    n = len(br)
    print(f"grid {grid.nx} x {grid.ny}; first equilibrium incl. setup {t_setup:.2f} s")
    fac = sum(p.factorizations for p in br.points)
    print(f"sweep TP 0 -> {args.tp_max:g} nm: {n} points, {br.newton_iterations / n:.2f} Newton iterations "
          f"and {fac / n:.2f} factorizations per point (target <= 4 iterations)")
    print(f"rejected trial steps {br.steps_rejected} ({br.rejected_iterations} iterations, "
          f"{(br.newton_iterations + br.rejected_iterations) / n:.2f} per point all told)")
    print(f"wall time {wall:.1f} s, {wall / n:.3f} s per point")
    print(f"ended: {br.message}")
    for b in br.boundaries:
        print(f"boundary: {b.kind} at TP {b.tp_nm:.4f} nm, d* {b.min_spacing_nm:.4f} nm "
              f"({'stable' if b.stable_before else 'unstable'} -> {'stable' if b.stable_after else 'unstable'})")


if __name__ == "__main__":
    main()
