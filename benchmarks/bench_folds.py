"""The onset located directly against today's search (issue 16): counts and seconds.

For designs of the shipped dataset (datasets/femto-small, its 81 x 61 grid), from an
equilibrium ``--offset`` nm below the dataset's onset (a surrogate's guess that far off):

* today: ``Case.locate(onset_guess, None)`` -- warm-started solves up to the guess minus
  its 1 nm margin, then pseudo-arclength continuation through the fold, det K bisected
  (equilibria solved, seconds);
* directly: :func:`physics.folds.locate_fold` from the equilibrium at the guess
  (factorizations = Newton iterations, seconds; the start's own solve is counted apart);

and the difference of the two onsets in TP (the continuation's is located to 0.01 nm).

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
        today = case.locate(guess, None, tuple(space.parameters["tp_nm"]))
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


if __name__ == "__main__":
    main()
