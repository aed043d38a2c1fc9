"""How many grid nodes `Surrogate.predict` needs along a branch: the held-out stable state's
d* error and the prediction speed against the flying branch's node count (issue 17).

    python benchmarks/prediction_grid.py --model runs/six [--config configs/six.yaml]
                                         [--nodes 96,128,144,160,192,384] [--contact 48]

``predict`` brackets each root on a grid in s and interpolates the state linearly between
the nodes.  Where d* is the minimum over the slider's surface (``Surrogate.geometry``) it has
corners on the stable flying branch that a coarse grid cuts off; this prints, per node count,
the mean and maximum d* error of the held-out solver stable states where the predicted branch
is the solver's (as ``surrogate.training.evaluate`` scores them, ``stable_state_*_same_branch``)
and the predictions per second (``surrogate.training.speed``, 2 threads, one repeat), from which
``surrogate.predict.N_GRID_GEOMETRY`` was chosen.  Needs a trained model (``python train.py
--config configs/six.yaml --out runs/six``); no solver; about 2 minutes per node count on femto-six.
"""

from __future__ import annotations

import argparse
import functools
import warnings

import numpy as np
import torch

from surrogate import training
from surrogate.predict import Surrogate


def stable_state_errors(sur: Surrogate, dm, n_grid) -> tuple[float, float, int]:
    """(mean, max, the design at the max) of the held-out stable states' d* error where the
    branch is right, with ``n_grid`` nodes (as training's _stable_state_errors selects them)."""
    cols, lm, m = dm.columns, dm.landmark_columns, dm.masks["test"]
    onset = dict(zip(lm["design_id"].tolist(), lm["onset_tp_nm"].tolist()))
    on = np.array([onset.get(int(i), np.nan) for i in cols["design_id"][m]])
    on = np.where(np.isfinite(on), on, np.inf)
    tp, contact = cols["tp_nm"][m], cols["branch_contact"][m] > 0.5
    sel = cols["stable"][m].astype(bool) & (tp >= 0) & np.where(contact, tp > on, tp < on)
    st = sur.stable_state({c: cols[c][m][sel] for c in sur.design_parameters}, tp[sel], n_grid=n_grid)
    err = np.abs(st["min_spacing_nm"] - cols["min_spacing_nm"][m][sel])
    same = st["branch"] == contact[sel].astype(int)
    i = np.flatnonzero(same)[np.argmax(err[same])]
    return float(err[same].mean()), float(err[i]), int(cols["design_id"][m][sel][i])


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", required=True)
    ap.add_argument("--config", default="configs/six.yaml")
    ap.add_argument("--nodes", default="96,128,144,160,192,384")
    ap.add_argument("--contact", type=int, default=48)
    a = ap.parse_args(argv)
    torch.set_num_threads(2)
    warnings.filterwarnings("ignore", message=r".*LightningCLI's args parameter is intended.*")  # (this script's own)
    dm = training.cli_main(["--config", a.config], run=False).datamodule
    dm.setup()
    sur = Surrogate.load(a.model)
    print(f"{a.model}: d* from the {'surface' if sur.geometry is not None else 'network'}; "
          f"held-out stable states, right branch")
    print(f"{'flying nodes':>12} {'mean (nm)':>10} {'max (nm)':>9} {'at design':>9} {'sweeps/s':>9} {'1 TP/s':>7}")
    plain = Surrogate.predict
    try:
        for n in map(int, a.nodes.split(",")):
            grid = (n, a.contact)
            mean, worst, at = stable_state_errors(sur, dm, grid)
            Surrogate.predict = functools.partialmethod(plain, n_grid=grid)  # (speed() calls predict)
            sp = training.speed(sur, repeats=1)
            Surrogate.predict = plain
            print(f"{n:>12} {mean:>10.5f} {worst:>9.4f} {at:>9} {sp['sweep_predictions_per_s']:>9.3g} "
                  f"{sp['unique_design_predictions_per_s']:>7.3g}")
    finally:
        Surrogate.predict = plain


if __name__ == "__main__":
    main()
