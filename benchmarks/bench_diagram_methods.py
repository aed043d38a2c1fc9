"""A boundary curve by natural continuation (the default) against pseudo-arclength in
(parameter, TP) (``continue_boundary(method="arclength")``, issue 16): seconds, points,
corrector iterations, and the difference of the two curves (TP at the range's end, where
both solve for the same value, and between the natural curve's points by linear
interpolation).  femto-public, both boundaries, one process.

    python benchmarks/bench_diagram_methods.py [--vary lube_nm=1.0:1.2] [--points 11] [--nx 41 --ny 31]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from physics.dataset import DesignSpace
from physics.diagram import _Cases, continue_boundary, parse_vary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vary", default="lube_nm=1.0:1.2")
    ap.add_argument("--points", type=int, default=11)
    ap.add_argument("--nx", type=int, default=41)
    ap.add_argument("--ny", type=int, default=31)
    args = ap.parse_args()
    name, lo, hi = parse_vary(args.vary)
    space = DesignSpace(name="bench", parameters={"tp_nm": [0.0, 45.0]}, grid={"nx": args.nx, "ny": args.ny})
    cases = _Cases(space, name, {})
    first = cases(lo).trace((0.0, 45.0), boundaries_only=True)
    values = np.linspace(lo, hi, args.points)
    for which, start in (("onset", first.onset), ("end", first.end)):
        curves = {}
        for method in ("natural", "arclength"):
            t0 = time.perf_counter()
            c = continue_boundary(cases, which, values, start.point.state, (0.0, 45.0), method=method, parameter=name)
            curves[method] = c
            print(f"{which:5s} {method:9s} {c.status:8s} {len(c.mu):3d} points  {time.perf_counter() - t0:6.1f} s  "
                  f"iterations per point {np.mean(c.iterations[1:]):.1f}")
        nat, arc = curves["natural"], curves["arclength"]
        if nat.mu and arc.mu:
            between = np.abs(np.interp(arc.mu, nat.mu, nat.tp_nm) - np.array(arc.tp_nm)).max()
            print(f"      TP at {name} = {hi:g}: {nat.tp_nm[-1]:.9f} / {arc.tp_nm[-1]:.9f} nm "
                  f"(difference {abs(nat.tp_nm[-1] - arc.tp_nm[-1]):.1e}); between points <= {between:.1e} nm")


if __name__ == "__main__":
    main()
