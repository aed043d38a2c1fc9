"""Command line of the surrogate:

    python -m surrogate screen [--model runs/surrogate] [--samples 10000 | --grid 100]
                               [--threshold-nm 2.45] [--budget 8] [--select threshold|uncertain|all]
                               [--x lube_nm --y steepness] [--out runs/screen]
    python -m surrogate sensitivity [--model runs/surrogate] [--x lube_nm --y steepness --set NAME=V]
                               [--threshold-nm 2.45] [--samples 4096] [--out runs/sensitivity]
                                                               (maps, threshold fractions, Sobol indices)
    python -m surrogate active [--out runs/active] ...         (active learning of the boundaries)
"""

from __future__ import annotations

import argparse
import sys
import time


def _ranges(model, overrides: list[str]) -> dict:
    """The surrogate's training ranges, with NAME=LO:HI overrides."""
    from physics.diagram import parse_vary

    space = model.metadata.get("design_space") or {}
    ranges = {k: tuple(v) for k, v in space.items() if isinstance(v, (list, tuple)) and k in model.design_parameters}
    for item in overrides or []:
        name, lo, hi = parse_vary(item, "--range", model.design_parameters)
        ranges[name] = (min(lo, hi), max(lo, hi))
    missing = [k for k in model.design_parameters if k not in ranges]
    if missing:
        raise ValueError(f"no range for {missing}: give --range NAME=LO:HI")
    return ranges


def _cmd_screen(a) -> int:
    import torch

    from surrogate.predict import Surrogate
    from surrogate.screen import sample_designs, screen, write_screen

    torch.set_num_threads(min(2, torch.get_num_threads()))
    t0 = time.perf_counter()
    model = Surrogate.load(a.model)
    if a.designs:
        import pyarrow.csv as pcsv
        import pyarrow.parquet as pq

        tab = pq.read_table(a.designs) if a.designs.endswith(".parquet") else pcsv.read_csv(a.designs)
        designs = {c: tab.column(c).to_numpy() for c in tab.column_names if c in model.design_parameters}
    else:
        ranges = _ranges(model, a.range)
        designs = sample_designs(ranges, a.grid ** len(ranges) if a.grid else a.samples,
                                 "grid" if a.grid else a.sampler, a.seed)
    res = screen(model, designs, threshold_nm=a.threshold_nm, budget=a.budget, select=a.select, workers=a.workers,
                 out_dir=a.out)
    s = write_screen(res, a.out, model, a.x, a.y, curves=a.curves)
    tm = s["timing_s"]
    print(f"{s['designs']} designs screened: surrogate {tm['surrogate_seconds']:.3f} s, solver "
          f"{tm['solver_seconds']:.1f} s for {s['verified']} verified ({s['flagged']} flagged); "
          f"lowest stable flying d* {s['lowest_stable_flying_min_spacing_nm']['min']:.3f}.."
          f"{s['lowest_stable_flying_min_spacing_nm']['max']:.3f} nm")
    if s["outside_domain"]:
        print(f"warning: {s['outside_domain']} of {s['designs']} designs lie outside the surrogate's training domain "
              f"(by parameter: {s['outside_domain_by_parameter']}): their predictions are extrapolations "
              f"(column in_domain of the table)")
    if a.threshold_nm is not None:
        print(f"predicted to fly stably at d* <= {a.threshold_nm} nm: {s['predicted_below_threshold']} designs"
              + (f"; verified: {s.get('verified_below_threshold')} of {s['verified']} "
                 f"({s.get('verified_classification_changed')} changed by the solver)" if s["verified"] else ""))
    print(f"table: {a.out}/screen.parquet (.csv)  map: {a.out}/stability_map.png  ({time.perf_counter() - t0:.1f} s)")
    return 0


def _cmd_sensitivity(a) -> int:
    import torch

    from physics.diagram import parse_design_values
    from surrogate.predict import Surrogate
    from surrogate.sensitivity import boundary_sensitivities, slice_map, threshold_fractions, write_sensitivity

    torch.set_num_threads(min(2, torch.get_num_threads()))
    t0 = time.perf_counter()
    model = Surrogate.load(a.model)
    ranges = _ranges(model, a.range)
    names = list(ranges)
    x = a.x or names[0]
    y = a.y or (names[1] if len(names) > 1 else None)
    maps = slice_map(model, ranges, x, y, parse_design_values(a.set or []), n=a.map_points) if y else None
    fractions = threshold_fractions(model, ranges, a.threshold_nm, n=a.samples) if a.threshold_nm is not None else None
    indices = boundary_sensitivities(model, ranges, n=a.samples, seed=a.seed)
    files = write_sensitivity(a.out, maps, fractions, indices)
    for k, r in indices.items():
        order = sorted(range(len(r["total"])), key=lambda i: -r["total"][i])
        print(f"{k}: total Sobol index " + ", ".join(f"{r['parameters'][i]} {r['total'][i]:.2f}" for i in order))
    if fractions is not None:
        print(f"fraction flying stably to d* <= {a.threshold_nm:g} nm: {fractions['fraction']:.3f} "
              f"(expected {fractions['expected_fraction']:.3f})")
    print(f"{a.out}: {', '.join(sorted(files))}  ({time.perf_counter() - t0:.1f} s)")
    return 0


def _cmd_active(a) -> int:
    from surrogate.active import ActiveSettings, run_active

    settings = ActiveSettings(rounds=a.rounds, batch=a.batch, candidates=a.candidates, tol_nm=a.tol_nm,
                              members=a.members, max_epochs=a.max_epochs, seed=a.seed)
    res = run_active(a.space, a.out, a.initial, settings, workers=a.workers)
    print(f"active learning: {res['rounds_done']} rounds, {res['designs']} designs traced; stopped: {res['stopped']}")
    print(f"dataset: {res['dataset']}  surrogate: {res['surrogate']}  log: {a.out}/active.json")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m surrogate", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("screen", help="screen designs with the surrogate, verify the ones that matter")
    s.add_argument("--model", default="runs/surrogate", help="a folder written by train.py / Surrogate.save")
    g = s.add_mutually_exclusive_group()
    g.add_argument("--samples", type=int, default=10000, help="qmc samples of the design space (default 10000)")
    g.add_argument("--grid", type=int, default=None, help="a tensor grid with this many values per parameter")
    g.add_argument("--designs", default=None, help="a CSV or Parquet file of designs (one column per parameter)")
    s.add_argument("--sampler", default="sobol", choices=("sobol", "lhs"))
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--range", action="append", help="NAME=LO:HI (default: the surrogate's training ranges)")
    s.add_argument("--threshold-nm", type=float, default=None,
                   help="target d*: verify the designs most likely misclassified against it")
    s.add_argument("--budget", type=int, default=8, help="designs the solver verifies (default 8)")
    s.add_argument("--select", default=None, choices=("threshold", "uncertain", "all"))
    s.add_argument("--x", default=None, help="map's x parameter")
    s.add_argument("--y", default=None, help="map's y parameter")
    s.add_argument("--curves", type=int, default=12, help="d*(TP) plots of verified designs (default 12)")
    s.add_argument("--workers", type=int, default=None, help="solver processes (default: all CPUs)")
    s.add_argument("--out", default="runs/screen")
    s.set_defaults(func=_cmd_screen)

    se = sub.add_parser("sensitivity", help="maps in two parameters, threshold fractions, Sobol sensitivities")
    se.add_argument("--model", default="runs/surrogate", help="a folder written by train.py / Surrogate.save")
    se.add_argument("--range", action="append", help="NAME=LO:HI (default: the surrogate's training ranges)")
    se.add_argument("--x", default=None, help="map's x parameter (default: the first)")
    se.add_argument("--y", default=None, help="map's y parameter (default: the second)")
    se.add_argument("--set", action="append", help="NAME=VALUE: a held parameter of the map (default: mid-range)")
    se.add_argument("--map-points", type=int, default=81, help="map grid points per axis")
    se.add_argument("--threshold-nm", type=float, default=None, help="target d* of the threshold fractions")
    se.add_argument("--samples", type=int, default=4096, help="Sobol base sample (n (d + 2) evaluations)")
    se.add_argument("--seed", type=int, default=0)
    se.add_argument("--out", default="runs/sensitivity")
    se.set_defaults(func=_cmd_sensitivity)

    act = sub.add_parser("active", help="active learning of the instability boundaries")
    act.add_argument("--space", default="datasets/femto-small.yaml", help="design space (YAML/JSON)")
    act.add_argument("--out", default="runs/active")
    act.add_argument("--initial", type=int, default=8,
                     help="designs of the initial (Sobol) sample (default 8; in six parameters start from 64: below "
                          "that the rule did worse than Sobol, its fit too coarse, docs/screening.md)")
    act.add_argument("--rounds", type=int, default=4)
    act.add_argument("--batch", type=int, default=4, help="new designs per round")
    act.add_argument("--candidates", type=int, default=2048, help="candidate designs scored per round")
    act.add_argument("--tol-nm", type=float, default=0.05,
                     help="stop when the largest onset-TP std over the candidates is below this")
    act.add_argument("--members", type=int, default=5)
    act.add_argument("--max-epochs", type=int, default=300)
    act.add_argument("--seed", type=int, default=0)
    act.add_argument("--workers", type=int, default=None)
    act.set_defaults(func=_cmd_active)
    a = ap.parse_args(argv)
    from physics.report import run_command

    return run_command(a.func, a)


if __name__ == "__main__":
    sys.exit(main())
