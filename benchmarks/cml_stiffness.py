"""Why the stiffness CML Air prints differs from the project's (issue 14).

CML Air's ``stiffness`` (Quick4 ``misc.f90`` and ``calc_deriv`` in ``inverse.f90``) is a
**one-sided finite difference**: from the converged attitude it steps the trailing-edge
height, the pitch about the trailing edge and the roll about the centre line by 0.05 in
its units of ``hm`` (the run.dat's initial height, at least 5 nm): 0.05 hm in height and
0.05 hm / L in pitch and roll, each step toward the side the force residual points to,
re-solves the pressure, takes the secant and moves it to the pivot.  The project's
stiffness is the exact derivative (the Schur complement at the solution).

This script takes CML's attitude at its reference grid (``comparison.json``: the finest
converged CML run), computes on one project grid (CML's shear form, as in
``vs_cmlair.py``)

* the exact derivative, by central differences with steps 1e-3 of CML's (the same as the
  Schur complement to 1e-8 at an equilibrium),
* CML's secant with both step signs,

and prints them beside CML's stiffness at every grid it was run on, in CML's units
(``vs_cmlair.stiffness_cml_units``).  If CML's entries follow the project's secants, the
difference from the exact stiffness is CML's finite-difference step, not the air bearing.

    HDI_CML_EXAMPLES=../shared/cml-examples python benchmarks/cml_stiffness.py > docs/cmlair/stiffness.md
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from vs_cmlair import SLIDERS, stiffness_cml_units  # noqa: E402

# the entries that carry the stiffness: the height-pitch block and the roll diagonal (the
# cross terms with roll are a few % of their rows, set by the asymmetry)
MAIN = [(0, 0), (0, 1), (1, 0), (1, 1), (2, 2)]
ENTRIES = [f"{r} / {c}" for r in ("load (g)", "P-torque (µN m)", "R-torque (µN m)")
           for c in ("height (nm)", "pitch (µrad)", "roll (µrad)")]


def forces(slider, grid, v):
    """(F, T_pitch / L, T_roll / B) (N) at v = (h_te m, pitch rad, roll rad): the air
    pressure and the shear torque, as the project's force balance takes them."""
    import physics

    pr = physics.solve_pressure(slider, v[0] * 1e9, v[1] * 1e6, v[2] * 1e6, grid=grid)
    if not pr.converged:
        raise RuntimeError(f"pressure solve did not converge at {v}: {pr.message}")
    T, L, B = slider.thickness_m, slider.length_m, slider.width_m
    return np.array([pr.lift_n, (pr.pitch_torque_n_m - T * pr.shear_n[0]) / L,
                     (pr.roll_torque_n_m - T * pr.shear_n[1]) / B])


def stiffness_variants(slider, grid, v0, hm_ref: float) -> dict:
    """Exact (central, small steps) and CML's one-sided secants (both signs) in CML units."""
    from physics.equilibrium import get_model, pivot_transform

    L, B = slider.length_m, slider.width_m
    P = pivot_transform(get_model(slider, slider.conditions, grid, "B"))
    steps = np.array([0.05 * hm_ref, 0.05 * hm_ref / L, 0.05 * hm_ref / L])
    f0 = forces(slider, grid, v0)
    out = {}
    for label, scale, sign in (("exact", 1e-3, 0), ("secant +", 1.0, 1), ("secant -", 1.0, -1)):
        J = np.zeros((3, 3))
        for j in range(3):
            d = np.zeros(3)
            d[j] = scale * steps[j] * (sign or 1)
            if sign == 0:
                J[:, j] = (forces(slider, grid, v0 + d) - forces(slider, grid, v0 - d)) / (2 * d[j])
            else:
                J[:, j] = (forces(slider, grid, v0 + d) - f0) / d[j]
        out[label] = np.array(stiffness_cml_units(-J @ P, L, B))
    return out, steps


def slider_section(name: str, examples: Path, doc: dict, nx: int, ny: int) -> str:
    import physics

    folder = SLIDERS[name]
    entry = doc["sliders"].get(name)
    runs = [r for r in (entry or {}).get("cml", []) if r.get("converged") and r["result"].get("stiffness")]
    if not runs:
        return f"### {name}\n\nNo converged CML run with a stiffness in comparison.json.\n"
    ref = runs[-1]["result"]
    rail, run = examples / folder / "rail.dat", examples / folder / "run.dat"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from physics.cml import read_run

        hm_ref = max(read_run(run).hm_m, 5e-9)  # CML: hm below 5 nm is scaled to 5 nm
        slider = physics.load_slider(rail, run=run)
    slider = slider.replace(conditions=dataclasses.replace(slider.conditions, shear_mean_free_path="ambient"))
    v0 = np.array([ref["hm_nm"] * 1e-9, ref["pitch_urad"] * 1e-6, ref["roll_urad"] * 1e-6])
    var, steps = stiffness_variants(slider, physics.GridSettings(nx=nx, ny=ny), v0, hm_ref)
    head = ["entry"] + [f"CML {r['grid'][0]}²" for r in runs] + \
        [f"project {nx}×{ny}: {k}" for k in ("exact", "secant +", "secant -")]
    lines = [f"### {name}", "",
             f"At CML's attitude on its {runs[-1]['grid'][0]}² grid (h {ref['hm_nm']:.3f} nm, pitch "
             f"{ref['pitch_urad']:.2f} µrad, roll {ref['roll_urad']:.3f} µrad); CML's steps: "
             f"{steps[0] * 1e9:.3g} nm in height, {steps[1] * 1e6:.3g} µrad in pitch and roll "
             f"(hm = {hm_ref * 1e9:g} nm).", "",
             "| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for k, label in enumerate(ENTRIES):
        i, j = divmod(k, 3)
        cells = [f"{np.asarray(r['result']['stiffness'])[i, j]:.4g}" for r in runs]
        cells += [f"{var[v][i, j]:.4g}" for v in ("exact", "secant +", "secant -")]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    near = []
    for r in runs:
        C = np.asarray(r["result"]["stiffness"])
        d = {v: [abs(C[i, j] / var[v][i, j] - 1) for i, j in MAIN] for v in var}
        v = min(("secant +", "secant -"), key=lambda k: max(d[k]))
        near.append(f"CML {r['grid'][0]}²: the project's {v} within {100 * np.median(d[v]):.1f} % (median) / "
                    f"{100 * max(d[v]):.1f} % (largest); the exact within {100 * np.median(d['exact']):.1f} % / "
                    f"{100 * max(d['exact']):.1f} %")
    lines += ["", "Differences over load/height, load/pitch, P-torque/height, P-torque/pitch and "
              "R-torque/roll (the cross terms with roll are a few % of their rows):", "",
              *[f"- {s}" for s in near], ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--examples", default=os.environ.get("HDI_CML_EXAMPLES"),
                    help="folder of the CML example sliders (default $HDI_CML_EXAMPLES)")
    ap.add_argument("--comparison", default=str(HERE.parent / "docs" / "cmlair" / "comparison.json"))
    ap.add_argument("--sliders", default="tfc3,femto-public")
    ap.add_argument("--grid", type=int, nargs=2, default=(321, 241), metavar=("NX", "NY"))
    args = ap.parse_args(argv)
    if not args.examples or not Path(args.examples).is_dir():
        ap.error(f"--examples must name the folder of the CML example sliders, got {args.examples!r}")
    doc = json.loads(Path(args.comparison).read_text())
    unknown = [s for s in args.sliders.split(",") if s not in SLIDERS]
    if unknown:
        ap.error(f"unknown sliders {unknown}; known: {sorted(SLIDERS)}")
    print("# CML Air's stiffness against the project's (issue 14)\n")
    print("Generated by `benchmarks/cml_stiffness.py` (its docstring says what is computed). "
          "CML's rows and signs: entry (i, j) = d(load, P-torque, R-torque)/d(Z, P, R) about the pivot.\n")
    for name in args.sliders.split(","):
        print(slider_section(name, Path(args.examples), doc, *args.grid), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
