"""The surrogate's boundaries with and without a boundaries-only dataset (issue 16).

    python benchmarks/bench_boundary_data.py [--members 5] [--out runs/bench_boundary_data]

Trains the main job's ensemble (``configs/default.yaml``) twice: on the traced dataset
alone (``--data.boundary_data=null``) and with the boundaries-only dataset
(``--data.boundary_data=datasets/femto-boundaries``, whose designs join the landmark
head's data), and prints, for both, the onset and end errors (TP and d*, mean and max) on
two held-out sets: the traced dataset's test designs and the boundaries dataset's test
designs (the same designs for both ensembles).  Rerunning reuses the trained members.
"""

from __future__ import annotations

import argparse

import numpy as np

from surrogate.data import EquilibriumDataModule
from surrogate.training import DEFAULT_CONFIG, boundary_data_errors, boundary_errors, fit_ensemble


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--members", type=int, default=5)
    ap.add_argument("--boundary-data", default="datasets/femto-boundaries")
    ap.add_argument("--out", default="runs/bench_boundary_data")
    a = ap.parse_args(argv)
    # the held-out boundaries designs, for both ensembles: the boundaries dataset's test split
    ref = EquilibriumDataModule(boundary_data=a.boundary_data)
    ref.setup()
    rows = []
    for name, extra in (("traced dataset only", "null"), ("with the boundaries dataset", a.boundary_data)):
        sur, dm, info = fit_ensemble(DEFAULT_CONFIG, a.members, f"{a.out}/{'with' if extra != 'null' else 'without'}",
                                     (f"--data.boundary_data={extra}",), progress=False)
        main_err = boundary_errors(sur, dm)
        held = boundary_data_errors(sur, ref)
        n_lm = int(np.isfinite(dm.train_landmarks[1][:, 0]).sum())
        rows.append((name, n_lm, info["train_seconds"], main_err, held))
    print(f"| ensemble ({a.members} members) | designs with an onset training the landmark head | train s "
          f"| traced test designs: onset TP mean / max, onset d*, end TP | boundaries test designs "
          f"({rows[0][4]['designs']}): onset TP mean / max, onset d*, end TP |")
    print("| --- | --- | --- | --- | --- |")
    for name, n_lm, secs, m, h in rows:
        fmt = lambda e: (f"{e['onset_tp_abs_error_mean_nm']:.3f} / {e['onset_tp_abs_error_max_nm']:.3f} nm, "  # noqa: E731
                         f"{e['onset_min_spacing_abs_error_mean_nm']:.4f} nm, {e['end_tp_abs_error_mean_nm']:.3f} nm")
        print(f"| {name} | {n_lm} | {secs:.0f} | {fmt(m)} | {fmt(h)} |")


if __name__ == "__main__":
    main()
