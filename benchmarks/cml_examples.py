"""Fly the CML Air example sliders and print the table of docs/solver.md (issue 6).

    HDI_CML_EXAMPLES=/path/to/cml-examples python benchmarks/cml_examples.py

Each folder holds rail.dat and run.dat.  Prints, per slider: the flying height at each
point of interest, pitch, roll, the Newton cost, and what the import kept aside (CML
features the solver does not model, reported by the reader as warnings).
"""

from __future__ import annotations

import os
import sys
import time
import warnings
from pathlib import Path

import physics
from physics.cml import poi_heights_nm, read_cml


def main():
    root = os.environ.get("HDI_CML_EXAMPLES")
    if not root:
        sys.exit("set HDI_CML_EXAMPLES to a folder of CML example sliders (each with rail.dat, run.dat)")
    print("| slider | POI flying heights (nm) | pitch (µrad) | roll (µrad) | Newton it. / factorizations | time "
          "| kept aside |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for folder in sorted(p for p in Path(root).iterdir() if (p / "rail.dat").exists()):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            slider, rail, run = read_cml(folder / "rail.dat", folder / "run.dat")
        t = time.perf_counter()
        eq = physics.solve_equilibrium(slider)
        dt = time.perf_counter() - t
        h = poi_heights_nm(slider, eq.h_te_nm, eq.pitch_urad, eq.roll_urad, rail.pois_m)
        aside = "; ".join(str(w.message).split(": ", 1)[-1] for w in caught) or "nothing"
        status = "" if eq.converged else f" (NOT converged: {eq.message})"
        print(f"| {folder.name} | {', '.join(f'{v:.2f}' for v in h)} | {eq.pitch_urad:.2f} | {eq.roll_urad:.3f} | "
              f"{eq.iterations} / {eq.factorizations}{status} | {dt:.1f} s | {aside} |")


if __name__ == "__main__":
    main()
