"""Grid convergence of the project's equilibrium on real sliders (issue 14).

    HDI_CML_EXAMPLES=/path/to/cml-examples python benchmarks/grid_convergence.py \
        [--sliders femto-public,tfc3,flying-td-model1] [--grids 161x121,321x241,641x481] [--shear local]

Cold equilibrium of each slider (the CML examples' rail.dat/run.dat; femto-public is the
built-in JSON slider) on each grid, from the default grid (the first) to the finest (the
reference: the last); prints a Markdown table of h at the trailing-edge centre, pitch, roll
and the first points of interest, each with its difference from the finest grid, and the
CPU time.  The grid settings other than the node counts are the defaults (so the first
row is what a user gets).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
import warnings

import physics
from physics.cml import poi_heights_nm, read_cml


def load(name: str, examples: str | None):
    if name == "femto-public" and not examples:
        return physics.load_slider("femto-public"), []
    if not examples:
        sys.exit("set HDI_CML_EXAMPLES (or --examples) to the folder of CML example sliders")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s, rail, _ = read_cml(os.path.join(examples, name, "rail.dat"), os.path.join(examples, name, "run.dat"))
    return s, list(rail.pois_m)


def solve(slider, pois, nx: int, ny: int) -> dict:
    t = time.process_time()
    eq = physics.solve_equilibrium(slider, grid=physics.GridSettings(nx=nx, ny=ny))
    cpu = time.process_time() - t
    fh = poi_heights_nm(slider, eq.h_te_nm, eq.pitch_urad, eq.roll_urad, pois[:3])
    return dict(grid=f"{nx}×{ny}", converged=eq.converged, message=eq.message, h=eq.h_te_nm, pitch=eq.pitch_urad,
                roll=eq.roll_urad, fh=fh, cpu=cpu, it=eq.iterations)


def table(name: str, rows: list[dict]) -> str:
    ref = rows[-1]
    out = [f"### {name}", "", "| grid | h at TE centre (nm) | pitch (µrad) | roll (µrad) | "
           + " | ".join(f"FH POI {k + 1} (nm)" for k in range(len(ref["fh"]))) + " | Newton it. | CPU s |",
           "| --- " * (6 + len(ref["fh"])) + "|"]
    for r in rows:
        if not r["converged"]:
            out.append(f"| {r['grid']} | not converged: {r['message']} |")
            continue
        last = r is ref

        def pct(v, w, last=last):
            return f"{v:.3f}" + ("" if last else f" ({100 * (v / w - 1):+.2f} %)")

        def ang(v, w, last=last):
            return f"{v:.2f}" + ("" if last else f" ({v - w:+.2f})")

        cells = [r["grid"] + (" (ref.)" if last else ""), pct(r["h"], ref["h"]), ang(r["pitch"], ref["pitch"])
                 + ("" if last else f" [{100 * (r['pitch'] / ref['pitch'] - 1):+.1f} %]"), ang(r["roll"], ref["roll"])]
        cells += [pct(v, w) for v, w in zip(r["fh"], ref["fh"])]
        cells += [str(r["it"]), f"{r['cpu']:.1f}"]
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--examples", default=os.environ.get("HDI_CML_EXAMPLES"))
    ap.add_argument("--sliders", default="femto-public,tfc3,flying-td-model1")
    ap.add_argument("--grids", default="161x121,321x241,641x481")
    ap.add_argument("--shear", choices=("local", "ambient"), default="local")
    args = ap.parse_args(argv)
    grids = [tuple(int(v) for v in g.split("x")) for g in args.grids.split(",")]
    for name in args.sliders.split(","):
        slider, pois = load(name, args.examples)
        slider = slider.replace(conditions=dataclasses.replace(slider.conditions, shear_mean_free_path=args.shear))
        rows = []
        for nx, ny in grids:
            rows.append(solve(slider, pois, nx, ny))
            print(f"  {name} {nx}x{ny}: h {rows[-1]['h']:.4f} nm, pitch {rows[-1]['pitch']:.3f}, roll "
                  f"{rows[-1]['roll']:.3f} µrad, {rows[-1]['cpu']:.1f} s", file=sys.stderr, flush=True)
        print(table(name, rows) + "\n", flush=True)


if __name__ == "__main__":
    main()
