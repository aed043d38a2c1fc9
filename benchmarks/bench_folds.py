"""The onset located directly against today's search (issue 16): counts and seconds.

For designs of the shipped dataset (datasets/femto-small, its 81 x 61 grid), from an
equilibrium ``--offset`` nm below the dataset's onset (a surrogate's guess that far off):

* today: ``Case.locate(onset_guess, None, method="continuation")`` -- warm-started solves
  up to the guess minus its 1 nm margin, then pseudo-arclength continuation through the
  fold, det K bisected (equilibria solved, seconds);
* directly: :func:`physics.folds.locate_fold` from the equilibrium at the guess
  (factorizations = Newton iterations, seconds; the start's own solve is counted apart);

and the difference of the two onsets in TP (the continuation's is located to 0.01 nm).
Then one design's verification (what ``surrogate.verify`` runs per design:
``Case.locate(onset_guess, end_guess)`` from guesses ``--offset`` nm below the onset and
above the end) with ``method="continuation"`` (follow and bisect) against
``method="direct"`` (the default: the fold and the end solved for from the chained states):
equilibria (an augmented Newton iteration counted as one), seconds, and both boundaries.

    python benchmarks/bench_folds.py [--designs 0 5 10] [--offset 1.0]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from physics.dataset import DesignSpace, design_case, read_dataset
from surrogate.landmarks import first_loss_row


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="datasets/femto-small")
    ap.add_argument("--designs", type=int, nargs="+", default=[0, 5, 10])
    ap.add_argument("--offset", type=float, default=1.0, help="how far below the onset the guess is (nm)")
    args = ap.parse_args(argv)
    pts, bds, meta = read_dataset(args.data)
    space = DesignSpace(**meta["design_space"])
    params = [k for k, v in space.parameters.items() if isinstance(v, (list, tuple)) and k != "tp_nm"]
    print("| design | onset (dataset) | today: equilibria | today: s | direct: factorizations | direct: s "
          "| start solve: s | TP direct - today |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    verified = []
    for i in args.designs:
        r = first_loss_row(bds, i, "flying")
        if r is None:
            print(f"| {i} | none in range | | | | | | |")
            continue
        row = int(np.flatnonzero(pts["design_id"] == i)[0])
        design = {"design_id": i, **{k: float(pts[k][row]) for k in params}}
        case = design_case(space, design)
        onset = float(bds["tp_nm"][r])
        guess = onset - args.offset
        t = time.perf_counter()
        today = case.locate(guess, None, tuple(space.parameters["tp_nm"]), method="continuation")
        t_today = time.perf_counter() - t
        t = time.perf_counter()
        start = case.solve(guess)
        t_start = time.perf_counter() - t
        t = time.perf_counter()
        fold = case.fold(start)
        t_fold = time.perf_counter() - t
        diff = fold.tp_nm - today.onset.tp_nm if (fold.converged and today.onset) else float("nan")
        print(f"| {i} | {onset:.3f} | {today.equilibria} | {t_today:.1f} | {fold.factorizations}"
              f"{'' if fold.converged else ' (failed: ' + fold.message + ')'} | {t_fold:.1f} | {t_start:.1f} "
              f"| {diff:+.1e} nm |")
        verified.append((i, case, onset, first_loss_row(bds, i, "contact_down")))
    print("\n| design | method | equilibria (augmented iterations) | s | onset | end | boundaries direct - "
          "continuation |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for i, case, onset, r_end in verified:
        if r_end is None:
            continue
        end = float(bds["tp_nm"][r_end])
        res = {}
        for method in ("continuation", "direct"):
            t = time.perf_counter()
            res[method] = r = case.locate(onset - args.offset, end + args.offset, tuple(space.parameters["tp_nm"]),
                                          method=method)
            dt = time.perf_counter() - t
            fmt = lambda b: f"{b.tp_nm:.4f}" if b is not None else "none"  # noqa: E731
            diff = ""
            if method == "direct" and all(x.onset and x.end for x in res.values()):
                c = res["continuation"]
                diff = f"{r.onset.tp_nm - c.onset.tp_nm:+.1e} / {r.end.tp_nm - c.end.tp_nm:+.1e} nm"
            print(f"| {i} | {method} | {r.equilibria} ({r.augmented_iterations}) | {dt:.1f} | {fmt(r.onset)} "
                  f"| {fmt(r.end)} | {diff} |", flush=True)


if __name__ == "__main__":
    main()
