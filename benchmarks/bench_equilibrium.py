"""Air-bearing equilibrium benchmark (issue 2): prints counts, times and ratios.

    python benchmarks/bench_equilibrium.py [--slider femto-public] [--no-refined]

Reports, on the default grid: wall time, Newton iterations and sparse factorizations for
a cold-start equilibrium and for a warm start after a 0.5 nm protrusion change, peak
resident memory, and the grid-convergence error of the transducer flying height (default
grid vs a 2x refined grid).  Targets: cold <= 12 factorizations, warm <= 4, grid error
<= 0.05 nm, a cold equilibrium in a few seconds, < 1 GB.
"""

from __future__ import annotations

import argparse
import resource
import time

import physics


def timed(fn, repeat=3):
    best, out = float("inf"), None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--slider", default="femto-public")
    ap.add_argument("--no-refined", action="store_true", help="skip the 2x refined grid")
    args = ap.parse_args()
    slider = physics.load_slider(args.slider)
    grid = physics.GridSettings()
    physics.solve_equilibrium(slider)  # builds and caches the discretization
    t_build = time.perf_counter()
    from physics.equilibrium import ReynoldsModel

    ReynoldsModel(slider, slider.conditions, grid, slider.protrusion_map("B"))
    t_build = time.perf_counter() - t_build
    t_cold, cold = timed(lambda: physics.solve_equilibrium(slider))
    t_warm, warm = timed(lambda: physics.solve_equilibrium(slider, protrusion_nm=0.5, start=cold))
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"slider {slider.name}, grid {grid.nx} x {grid.ny} nodes")
    print(f"discretization build        {t_build:8.3f} s (once per slider/grid)")
    print(f"cold-start equilibrium      {t_cold:8.3f} s  iterations {cold.iterations:3d}  "
          f"factorizations {cold.factorizations:3d}  (target <= 12)  converged {cold.converged}")
    print(f"warm start, TP +0.5 nm      {t_warm:8.3f} s  iterations {warm.iterations:3d}  "
          f"factorizations {warm.factorizations:3d}  (target <= 4)   converged {warm.converged}")
    print(f"warm / cold time ratio      {t_warm / t_cold:8.3f}")
    print(f"peak resident memory        {rss_mb:8.1f} MB (whole process, target < 1024)")
    print(f"fh_transducer (default)     {cold.fh_transducer_nm:10.4f} nm   pitch {cold.pitch_urad:.4f} urad")
    if not args.no_refined:
        fine_grid = grid.refined(2)
        t_fine, fine = timed(lambda: physics.solve_equilibrium(slider, grid=fine_grid), repeat=1)
        err = cold.fh_transducer_nm - fine.fh_transducer_nm
        print(f"fh_transducer (2x refined)  {fine.fh_transducer_nm:10.4f} nm   ({fine_grid.nx} x {fine_grid.ny}, "
              f"{t_fine:.2f} s, {fine.factorizations} factorizations)")
        print(f"grid error of fh            {err:+10.4f} nm   (target |err| <= 0.05)")
        print(f"grid error of pitch         {cold.pitch_urad - fine.pitch_urad:+10.4f} urad")
        print(f"refined / default time      {t_fine / t_cold:8.2f}")


if __name__ == "__main__":
    main()
