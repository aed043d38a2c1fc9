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
``method="direct"`` (the default: the fold and the end solved for from the chained states),
and ``direct`` with ``starts``: the states near the guesses solved for from attitudes (the
dataset's there, off by ATTITUDE_ERROR: what ``verify`` passes from the surrogate's
prediction) instead of carried there: equilibria (an augmented Newton iteration counted as
one), seconds, and both boundaries.
Last, a design verified after its nearest neighbour in the dataset (what ``verify`` does
for every design after the first of a batch: ``verify_design`` with the neighbour's solver
states, :func:`physics.dataset.warm_start`) against follow-and-bisect on the same design,
timed in alternation.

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
        on_guess, end_guess = onset - args.offset, end + args.offset
        starts = {"flying": dataset_attitude(pts, i, ["flying"], on_guess - 1.0),  # (locate's margin: 1 nm)
                  "contact": dataset_attitude(pts, i, ["contact_down", "contact_up"], end_guess + 1.0)}
        for method in ("continuation", "direct", "direct, from attitudes"):
            t = time.perf_counter()
            res[method] = r = case.locate(on_guess, end_guess, tuple(space.parameters["tp_nm"]),
                                          method=method.split(",")[0], starts=starts if "," in method else None)
            dt = time.perf_counter() - t
            fmt = lambda b: f"{b.tp_nm:.4f}" if b is not None else "none"  # noqa: E731
            diff = ""
            if method != "continuation" and all(x.onset and x.end for x in res.values()):
                c = res["continuation"]
                diff = f"{r.onset.tp_nm - c.onset.tp_nm:+.1e} / {r.end.tp_nm - c.end.tp_nm:+.1e} nm"
            print(f"| {i} | {method} | {r.equilibria} ({r.augmented_iterations}) | {dt:.1f} | {fmt(r.onset)} "
                  f"| {fmt(r.end)} | {diff} |", flush=True)
    neighbour_verification(pts, bds, space, params, [v[0] for v in verified], args.offset)


ATTITUDE_ERROR = (0.05, 0.3, 0.1)  # nm, urad, urad: a surrogate's attitude error (femto-small's held out: 0.01-0.03 nm)


def dataset_attitude(pts, design_id, kinds, tp):
    """The stable state of the dataset's branches ``kinds`` of a design at ``tp``, interpolated
    in TP, its fh, pitch and roll off by ATTITUDE_ERROR (a surrogate's predicted attitude)."""
    from physics.equilibrium import AttitudeGuess

    m = (pts["design_id"] == design_id) & np.isin(pts["branch_kind"], kinds) & (pts["stable"] > 0.5)
    o = np.argsort(pts["tp_nm"][m])
    return AttitudeGuess(*(float(np.interp(tp, pts["tp_nm"][m][o], pts[t][m][o])) + e
                           for t, e in zip(("fh_transducer_nm", "pitch_urad", "roll_urad"), ATTITUDE_ERROR)))


def neighbour_verification(pts, bds, space, params, ids, offset) -> None:
    from physics.dataset import warm_start
    from surrogate.verification import verify_design

    all_ids = np.unique(pts["design_id"])
    first = {int(i): int(np.flatnonzero(pts["design_id"] == i)[0]) for i in all_ids}
    lo = np.array([space.parameters[k][0] for k in params])
    hi = np.array([space.parameters[k][1] for k in params])
    unit = {i: (np.array([pts[k][r] for k in params]) - lo) / (hi - lo) for i, r in first.items()}
    print("\n| design | after design (distance) | follow-and-bisect: equilibria, s | from the neighbour's states: "
          "equilibria, s | ratio of s | onset, end difference |")
    print("| --- | --- | --- | --- | --- | --- |")
    for i in ids:
        j = min((k for k in unit if k != i), key=lambda k: float(np.sum((unit[k] - unit[i]) ** 2)))
        guesses = {}
        for d in (i, j):
            on, en = first_loss_row(bds, d, "flying"), first_loss_row(bds, d, "contact_down")
            guesses[d] = (float(bds["tp_nm"][on]) - offset, float(bds["tp_nm"][en]) + offset)
        design = lambda d: {"design_id": d, **{k: float(pts[k][first[d]]) for k in params}}  # noqa: E731
        rec_j = verify_design(space.to_dict(), design(j), *guesses[j])
        warm = warm_start({j: (unit[j], rec_j["states"])}, unit[i])
        t = time.perf_counter()
        today = design_case(space, design(i)).locate(*guesses[i], tuple(space.parameters["tp_nm"]),
                                                     method="continuation")
        t_today = time.perf_counter() - t
        rec = verify_design(space.to_dict(), design(i), *guesses[i], warm=warm)
        d_on = rec["onset"]["tp_nm"] - today.onset.tp_nm
        d_end = rec["end"]["tp_nm"] - today.end.tp_nm
        print(f"| {i} | {j} ({np.sqrt(np.sum((unit[j] - unit[i]) ** 2)):.2f}) | {today.equilibria}, {t_today:.1f} "
              f"| {rec['equilibria']}, {rec['seconds']:.1f} | {rec['seconds'] / t_today:.2f} "
              f"| {d_on:+.1e} / {d_end:+.1e} nm |", flush=True)


if __name__ == "__main__":
    main()
