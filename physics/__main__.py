"""Command line: ``python -m physics solve [SLIDER] [--load-gf G] [--protrusion-nm TP] ...``."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

from .report import run_command


def _cmd_solve(args) -> int:
    from . import GridSettings, load_slider, solve_equilibrium

    if args.plot and Path(args.plot).exists() and not Path(args.plot).is_dir():
        raise ValueError(f"--plot {args.plot}: exists and is not a folder")
    slider = load_slider(args.slider, run=args.run, protrusion=args.protrusion)
    conditions = slider.conditions
    if args.load_gf is not None:
        conditions = conditions.with_load_gf(args.load_gf)
    if args.speed_m_s is not None:
        conditions = dataclasses.replace(conditions, speed_m_s=args.speed_m_s)
    if args.slip is not None:
        conditions = dataclasses.replace(conditions, slip=args.slip)
    grid = GridSettings()
    grid = dataclasses.replace(grid, nx=args.nx or grid.nx, ny=args.ny or grid.ny)
    eq = solve_equilibrium(slider, conditions, grid=grid, protrusion_nm=args.protrusion_nm)
    if args.json:
        print(json.dumps({"slider": slider.name, "load_gf": conditions.load_gf,
                          "speed_m_s": conditions.speed_m_s, "slip": conditions.slip,
                          **eq.to_dict()}, indent=2))
    else:
        print(f"slider {slider.name}: load {conditions.load_gf:g} gf, speed {conditions.speed_m_s:g} m/s, "
              f"slip {conditions.slip}")
        print(eq.summary())
    if args.plot:
        from .plots import plot_equilibrium

        paths = plot_equilibrium(eq, slider, Path(args.plot), title=slider.name)
        print("wrote " + ", ".join(str(p) for p in paths), file=sys.stderr if args.json else sys.stdout)
    return 0 if eq.converged else 1


def _cmd_study(args) -> int:
    from .study import CASES, run_study

    cases = args.cases.split(",") if args.cases else None
    if cases:
        bad = [c for c in cases if c not in CASES]
        if bad:
            raise ValueError(f"unknown study case(s) {bad}; choose from {list(CASES)}")
    from . import GridSettings

    grid = GridSettings(nx=args.nx, ny=args.ny) if (args.nx or args.ny) else None
    if grid is not None and not (args.nx and args.ny):
        raise ValueError("give both --nx and --ny")
    summary = run_study(args.out, tp_max=args.tp_max, workers=args.workers, cases=cases, grid=grid)
    print(f"{'case':<8s} {'onset TP':>9s} {'onset d*':>9s} {'end TP':>8s} {'end d*':>8s}  (nm)")
    for name, row in summary["cases"].items():
        on, end = row["onset"] or {}, row["end"] or {}
        fmt = lambda d, k: f"{d[k]:9.3f}" if k in d else f"{'-':>9s}"  # noqa: E731
        print(f"{name:<8s} {fmt(on, 'tp_nm')} {fmt(on, 'min_spacing_nm')} {fmt(end, 'tp_nm')} "
              f"{fmt(end, 'min_spacing_nm')}")
    print(f"wrote {args.out}/study.json and figures")
    return 0


def _cmd_dataset(args) -> int:
    from .dataset import DesignSpace, generate, read_dataset

    space = DesignSpace.load(args.space)
    out = Path(args.out) if args.out else Path("datasets") / space.name
    generate(space, out, workers=args.workers, limit=args.limit)
    if (out / "points.parquet").exists():
        pts, bds, _ = read_dataset(out)
        n_fail = int((~pts["converged"]).sum())
        print(f"{out}: {len(pts['design_id'])} records from {len(set(pts['design_id']))} designs, "
              f"{len(set(pts['branch_id']))} branches, {len(bds['tp_nm'])} stability boundaries, "
              f"{n_fail} failed records")
    else:
        print(f"{out}: partial dataset (run the same command again to finish)")
    return 0


def _cmd_diagram(args) -> int:
    import dataclasses

    import numpy as np

    from .dataset import DesignSpace
    from .diagram import parse_design_values, parse_vary, stability_diagram, write_diagram

    name, lo, hi = parse_vary(args.vary)
    if args.points < 2:
        raise ValueError(f"--points must be >= 2, got {args.points}")
    if args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    if args.space:
        space = DesignSpace.load(args.space)
    else:
        space = DesignSpace(name="diagram", parameters={"tp_nm": [0.0, args.tp_max]}, slider=args.slider)
    grid = dict(space.grid)
    grid.update({k: v for k, v in (("nx", args.nx), ("ny", args.ny)) if v is not None})
    space = dataclasses.replace(space, grid=grid)
    fixed = space.fixed
    fixed.update(parse_design_values(args.set))
    diagram = stability_diagram(space, name, np.linspace(lo, hi, args.points), fixed, progress=True,
                                workers=args.workers, method=args.method)
    paths = write_diagram(diagram, args.out)
    for which in ("onset", "end"):
        c = diagram[which]
        span = f"TP {min(c['tp_nm']):.3f}-{max(c['tp_nm']):.3f} nm" if c["tp_nm"] else "no points"
        print(f"{which}: {len(c['mu'])} points, {span}, {c['status']}" + (f" ({c['message']})" if c["message"] else ""))
    print(f"wrote {paths['png']}, {paths['json'].name}, {paths['csv'].name} ({diagram['seconds']:.0f} s)")
    return 0


def _cmd_convert(args) -> int:
    from . import load_slider, save_cml

    src, dst = Path(args.source), Path(args.dest)
    if dst.suffix.lower() == ".json":
        targets = [dst]
    elif dst.exists() and not dst.is_dir():
        raise ValueError(f"{dst}: exists and is not a folder (a CML destination is a folder for rail.dat and "
                         f"run.dat; a JSON destination ends in .json)")
    else:
        targets = [dst / "rail.dat", dst / "run.dat"]
    existing = [str(t) for t in targets if t.exists()]
    if existing and not args.force:
        raise ValueError(f"{', '.join(existing)} already exist(s); use --force to overwrite")
    if src.suffix.lower() == ".dat" or src.is_dir():
        from .cml import regions_slider_from_cml

        slider = regions_slider_from_cml(src, args.run)
        if dst.suffix.lower() != ".json":
            raise ValueError(f"converting a CML slider writes JSON: give a .json destination, got {str(dst)!r}")
        from .files import atomic_write_text

        atomic_write_text(dst, json.dumps(slider.to_json_dict(), indent=2))
        print(f"wrote {dst}")
    else:
        from .slider import save_protrusion_map

        slider = load_slider(src)
        folder = save_cml(slider, dst)
        print(f"wrote {folder / 'rail.dat'} and {folder / 'run.dat'}")
        if slider.protrusion is not None:  # CML files carry none: the map beside them
            tp = save_protrusion_map(slider.protrusion, folder / "protrusion.csv")
            print(f"wrote {tp} (CML files carry no thermal protrusion; load all three with "
                  f"load_slider('{folder / 'rail.dat'}', run='{folder / 'run.dat'}', protrusion='{tp}'))")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m physics", description=__doc__)
    sub = ap.add_subparsers(dest="command", required=True)
    s = sub.add_parser("solve", help="equilibrium flying attitude of a slider")
    s.add_argument("slider", nargs="?", default="femto-public",
                   help="built-in slider name, JSON slider file or CML rail.dat (default femto-public)")
    s.add_argument("--run", default=None, help="CML run.dat with the operating conditions of a rail.dat slider")
    s.add_argument("--load-gf", type=float, default=None, help="suspension load (gf); default: the slider's")
    s.add_argument("--speed-m-s", type=float, default=None, help="disk speed (m/s); default: the slider's")
    s.add_argument("--slip", choices=["fk", "first_order", "continuum"], default=None)
    s.add_argument("--protrusion-nm", type=float, default=0.0, help="thermal protrusion peak TP (nm)")
    s.add_argument("--protrusion", default=None, help="a protrusion map file (CSV or NPZ) replacing the slider's")
    s.add_argument("--nx", type=int, default=None, help="grid nodes along the length")
    s.add_argument("--ny", type=int, default=None, help="grid nodes across the width")
    s.add_argument("--json", action="store_true", help="print JSON instead of a table")
    s.add_argument("--plot", metavar="DIR", default=None, help="save recess, pressure and spacing maps (PNG) here")
    s.set_defaults(func=_cmd_solve)
    st = sub.add_parser("study", help="reproduce the lubricant-contact stability study (Figs. 4-12)")
    st.add_argument("--out", default="study", help="output folder (resumes from its cases/)")
    st.add_argument("--tp-max", type=float, default=45.0, help="upper end of the TP sweeps (nm)")
    st.add_argument("--workers", type=int, default=None, help="processes (default: one per case, up to CPUs)")
    st.add_argument("--cases", default=None, help="comma-separated subset, e.g. t1.0_B,t0.8_B")
    st.add_argument("--nx", type=int, default=None, help="grid nodes along the length (quick looks)")
    st.add_argument("--ny", type=int, default=None, help="grid nodes across the width")
    st.set_defaults(func=_cmd_study)
    ds = sub.add_parser("dataset", help="generate (or resume) a dataset of labeled equilibria over a design space")
    ds.add_argument("space", help="design-space file (YAML or JSON), e.g. datasets/femto-small.yaml")
    ds.add_argument("--out", default=None, help="output folder (default datasets/<space name>)")
    ds.add_argument("--workers", type=int, default=None, help="worker processes (default: all CPUs)")
    ds.add_argument("--limit", type=int, default=None, help="stop after this many new designs")
    ds.set_defaults(func=_cmd_dataset)
    dg = sub.add_parser("diagram", help="stability diagram: the onset and end of instability followed over one "
                        "design parameter")
    dg.add_argument("--vary", required=True, metavar="NAME=LO:HI",
                    help="the design parameter and its range, e.g. lube_nm=0.6:1.6 or steepness=0.8:1.25")
    dg.add_argument("--points", type=int, default=41, help="values of the parameter (evenly spaced)")
    dg.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="another design parameter held at a value (repeatable), e.g. sigma_nm=0.5")
    dg.add_argument("--space", default=None, help="design-space file: slider, grid, TP range and fixed values")
    dg.add_argument("--slider", default="femto-public", help="slider without --space (built-in name or JSON)")
    dg.add_argument("--tp-max", type=float, default=45.0, help="upper end of TP without --space (nm)")
    dg.add_argument("--nx", type=int, default=None, help="grid nodes along the length (default 81 or the space's)")
    dg.add_argument("--ny", type=int, default=None, help="grid nodes across the width (default 61 or the space's)")
    dg.add_argument("--workers", type=int, default=2, help="processes: the two boundaries in parallel (1: serial)")
    dg.add_argument("--method", choices=("natural", "arclength"), default="natural",
                    help="natural: the boundaries solved at each value (a turn in the parameter reads as an end); "
                         "arclength: pseudo-arclength in (parameter, TP), which locates a turn (a cusp), at 2-4x "
                         "the cost")
    dg.add_argument("--out", default="diagrams", help="output folder")
    dg.set_defaults(func=_cmd_diagram)
    cv = sub.add_parser("convert", help="convert a slider between the JSON and the CML Air (rail.dat/run.dat) forms")
    cv.add_argument("source", help="JSON slider (or built-in name), or CML rail.dat / folder")
    cv.add_argument("dest", help="folder for rail.dat + run.dat, or a .json file")
    cv.add_argument("--run", default=None, help="CML run.dat to go with a rail.dat source")
    cv.add_argument("--force", action="store_true", help="overwrite existing destination files")
    cv.set_defaults(func=_cmd_convert)
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return run_command(args.func, args)


if __name__ == "__main__":
    sys.exit(main())
