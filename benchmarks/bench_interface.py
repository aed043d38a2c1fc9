"""Cost and accuracy of the interfacial-pressure tables (physics/interface.py).

Run ``python benchmarks/bench_interface.py [--samples N]``.  Prints the cold table build
time (default parameters and three lubricant thicknesses), the cost of evaluating 10⁶
spacings with and without derivatives, and the largest relative error against direct
adaptive quadrature over a sample of spacings.  Prints numbers; asserts nothing.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from physics.interface import (
    PART_NAMES,
    InterfaceParams,
    InterfaceTable,
    interface_pressures_quadrature,
)

NM = 1e-9


def best_of(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=24,
                        help="spacings per lubricant thickness for the quadrature check")
    args = parser.parse_args()

    print("table build (cold, uncached InterfaceTable.build)")
    InterfaceTable.build(InterfaceParams())  # first call pays for imports and rule setup
    cases = [("default (t = 1.0 nm)", InterfaceParams())]
    cases += [(f"t = {t:.1f} nm", InterfaceParams(lube_thickness_m=t * NM))
              for t in (0.8, 1.2, 2.0)]
    tables = {}
    for label, params in cases:
        elapsed = best_of(lambda p=params: tables.__setitem__(p, InterfaceTable.build(p)), 3)
        table = tables[params]
        print(f"  {label:22s} {elapsed * 1e3:8.1f} ms   "
              f"{table.log_values.shape[1]} nodes, d {table.d_min_m / NM:+.1f} .. "
              f"{table.d_max_m / NM:.1f} nm, step {table.step_m / NM:.3f} nm")

    table = tables[InterfaceParams()]
    rng = np.random.default_rng(0)
    print("evaluate 10^6 spacings (best of 5)")
    for label, lo, hi in (("d in [-3, 100] nm", -3.0, 100.0), ("d in [0, 20] nm", 0.0, 20.0),
                          ("d in [-5, 120] nm", -5.0, 120.0)):
        d = rng.uniform(lo, hi, 10 ** 6) * NM
        plain = best_of(lambda d=d: table.evaluate(d), 5)
        deriv = best_of(lambda d=d: table.evaluate(d, derivative=True), 5)
        print(f"  {label:20s} values {plain * 1e3:7.1f} ms   "
              f"values + derivatives {deriv * 1e3:7.1f} ms")
    d = rng.uniform(-3.0, 100.0, 10 ** 6) * NM
    grid = table.d_min_m + table.step_m * np.arange(table.log_values.shape[1])
    ref = best_of(lambda: [np.interp(d, grid, row) for row in table.log_values], 3)
    print(f"  (np.interp of the four log tables alone: {ref * 1e3:.1f} ms)")

    print(f"max relative error vs direct quadrature ({args.samples} spacings per t, "
          "parts above 1e-12 x eta 2 pi R dgamma)")
    for t_nm in (0.0, 0.5, 0.8, 1.0, 1.2, 2.0):
        params = InterfaceParams(lube_thickness_m=t_nm * NM)
        table = tables.get(params) or InterfaceTable.build(params)
        d_nm = np.concatenate([rng.uniform(-3.0, t_nm + 4.0, args.samples - 4),
                               rng.uniform([5.0, 10.0, 30.0, 60.0], [10.0, 30.0, 60.0, 100.0])])
        values = table.evaluate(d_nm * NM)
        floor = 1e-12 * params.adhesion_scale_pa
        worst = dict.fromkeys(PART_NAMES, 0.0)
        start = time.perf_counter()
        for i, dn in enumerate(d_nm):
            quad = interface_pressures_quadrature(dn * NM, params)
            for name in PART_NAMES:
                if quad[name] > floor:
                    err = abs(values[name][i] / quad[name] - 1.0)
                    worst[name] = max(worst[name], err)
        row = "  ".join(f"{name} {err:.1e}" for name, err in worst.items())
        print(f"  t = {t_nm:.1f} nm: {row}   ({time.perf_counter() - start:.1f} s of quadrature)")


if __name__ == "__main__":
    main()
