"""Boundaries-only datasets against traced ones (issue 16).

    python benchmarks/bench_boundaries.py [--dataset datasets/femto-small] [--traces 2] [--workers 2] [--samples N]

1. Regenerates the design space of ``--dataset`` (a traced dataset: femto-small's 32
   designs) in ``mode: boundaries`` into a temporary folder and compares every design's
   onset and end with the traced dataset's (the sweeps locate them to 0.01 nm): the
   largest differences in TP and d*, and how each boundary was found (solved for from a
   neighbour's, located near it, or the trace's path from a cold start).
2. Seconds and solves (equilibria plus augmented Newton iterations) per design in that
   mode, and per traced design (``--traces`` designs of the same space traced again here,
   on the same machine), and the ratio: how many boundaries-only designs one traced
   design's solver time buys.

Run it on an idle machine (the per-design seconds are wall times of the workers).
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

from physics.dataset import DesignSpace, generate, read_dataset, read_metadata
from surrogate.landmarks import first_loss_row


def first_losses(bd) -> dict:
    """(design id, "flying" | "contact_down") -> (TP, d*) of the onset / the end."""
    out = {}
    for i in np.unique(bd["design_id"]):
        for kind in ("flying", "contact_down"):
            r = first_loss_row(bd, i, kind)
            if r is not None:
                out[(int(i), kind)] = (float(bd["tp_nm"][r]), float(bd["min_spacing_nm"][r]))
    return out


def how(message: str) -> str:
    for key, label in (("followed in roll", "from a neighbour's, followed in roll"),
                       ("solved for directly", "solved for from a neighbour's"), ("located near", "located near a "
                       "neighbour's"), ("walked", "walked from the jump to its fold"),
                       ("followed", "the trace's path (cold)")):
        if key in message:
            return label
    return "other"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dataset", default="datasets/femto-small")
    ap.add_argument("--traces", type=int, default=2, help="designs traced again for the per-design trace cost")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--samples", type=int, default=None,
                    help="N designs only (a Sobol sample: the dataset's first N)")
    args = ap.parse_args()
    space = DesignSpace(**read_metadata(args.dataset)["design_space"])
    bspace = dataclasses.replace(space, mode="boundaries")
    _, ref_bd, _ = read_dataset(args.dataset)
    ref = first_losses(ref_bd)
    if args.samples is not None:  # (the ids are the sample's order)
        bspace = dataclasses.replace(bspace, samples=args.samples)
        ref = {k: v for k, v in ref.items() if k[0] < args.samples}
    recs = []
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        generate(bspace, Path(tmp) / "b", workers=args.workers, progress=True, on_design=recs.append)
        wall = time.perf_counter() - t
        pts, bd, _ = read_dataset(Path(tmp) / "b")
        got = first_losses(bd)
        print(f"\n1. {len(recs)} designs of {args.dataset} in mode boundaries ({wall:.0f} s wall, "
              f"{args.workers} workers)")
        for kind, name in (("flying", "onset"), ("contact_down", "end")):
            keys = sorted(k for k in ref if k[1] == kind)
            missing = [k[0] for k in keys if k not in got]
            d_tp = [abs(got[k][0] - ref[k][0]) for k in keys if k in got]
            d_ds = [abs(got[k][1] - ref[k][1]) for k in keys if k in got]
            extra = [k[0] for k in got if k[1] == kind and k not in ref]
            print(f"   {name}: {len(d_tp)} of {len(keys)} designs, max |dTP| {max(d_tp):.2e} nm, max |d d*| "
                  f"{max(d_ds):.2e} nm (the sweeps' precision: 1e-2 nm); missing {missing}, not in the traces {extra}")
            found = Counter(how(m) for m, k, i in zip(pts["message"], pts["branch_kind"], pts["point_index"])
                            if k == kind and (kind == "contact_down" or i == 1))
            print(f"      found by: {dict(found)}")
            msg = {int(i): m for i, m, k, j in zip(pts["design_id"], pts["message"], pts["branch_kind"],
                                                   pts["point_index"])
                   if k == kind and (kind == "contact_down" or j == 1)}
            for k in keys:  # every design off the trace by more than the sweep's precision
                if k in got and abs(got[k][0] - ref[k][0]) > 1e-2:
                    print(f"      design {k[0]}: TP {got[k][0]:.3f} nm, traced {ref[k][0]:.3f} nm "
                          f"({msg.get(k[0], '')})")
        sec = np.array([r["seconds"] for r in recs])
        sol = np.array([r["solves"] for r in recs])
        print(f"2. boundaries mode: {sec.mean():.1f} s and {sol.mean():.1f} solves per design "
              f"(median {np.median(sec):.1f} s, {np.median(sol):.0f} solves)")
        if args.traces:
            trecs = []
            sub = dataclasses.replace(space, name="traces")
            generate(sub, Path(tmp) / "t", workers=args.workers, progress=True, limit=args.traces,
                     on_design=trecs.append)
            tsec = np.array([r["seconds"] for r in trecs])
            tsol = np.array([r["solves"] for r in trecs])
            print(f"   trace mode ({len(trecs)} designs): {tsec.mean():.1f} s and {tsol.mean():.0f} solves per design")
            print(f"   ratio: one traced design's seconds = {tsec.mean() / sec.mean():.1f} boundaries-only designs "
                  f"({tsol.mean() / sol.mean():.1f} by solves)")


if __name__ == "__main__":
    main()
