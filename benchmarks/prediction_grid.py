"""How many grid nodes `Surrogate.predict` needs along a branch: the held-out stable state's
d* error and the prediction speed against the flying branch's node count (issue 17).

    python benchmarks/prediction_grid.py --model runs/six [--config configs/six.yaml]
                                         [--nodes 96,128,144,160,192,384] [--contact 48]

``predict`` brackets each root on a grid in s and interpolates the state linearly between
the nodes.  Where d* is the minimum over the slider's surface (``Surrogate.geometry``) it has
corners on the stable flying branch that a coarse grid cuts off; this prints, per node count,
the mean and maximum d* error of the held-out stable states where the predicted branch is
the solver's, at the solver's states and at evenly spaced TPs (``surrogate.training.evaluate``'s
own ``stable_state_*`` scores, with the grid set by node count), and the predictions per
second (``surrogate.training.speed``, 2 threads, one repeat), from which
``surrogate.predict.N_GRID_GEOMETRY`` was chosen.  Needs a trained model (``python train.py
--config configs/six.yaml --out runs/six``); no solver; about 2 minutes per node count on
femto-six.
"""

from __future__ import annotations

import argparse
import warnings

import torch

from surrogate import predict, training
from surrogate.predict import Surrogate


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
    geometric = sur.geometry is not None
    name = "N_GRID_GEOMETRY" if geometric else "N_GRID"
    print(f"{a.model}: d* from the {'surface' if geometric else 'network'} ({name}); held-out stable states "
          f"on the right branch, at the solver's states and at evenly spaced TPs")
    print(f"{'flying nodes':>12} {'mean (nm)':>10} {'max (nm)':>9} {'even: mean':>10} {'max':>7} {'sweeps/s':>9} "
          f"{'1 TP/s':>7}")
    default = getattr(predict, name)
    try:
        for n in map(int, a.nodes.split(",")):
            setattr(predict, name, (n, a.contact))  # (predict and stable_state read it at each call)
            e = training._stable_state_errors(sur, dm, dm.masks["test"])
            sp = training.speed(sur, repeats=1)
            print(f"{n:>12} {e['stable_state_mae_min_spacing_nm_same_branch']:>10.5f} "
                  f"{e['stable_state_max_abs_error_min_spacing_nm_same_branch']:>9.4f} "
                  f"{e['stable_state_uniform_tp_mae_min_spacing_nm']:>10.5f} "
                  f"{e['stable_state_uniform_tp_max_abs_error_min_spacing_nm_same_branch']:>7.4f} "
                  f"{sp['sweep_predictions_per_s']:>9.3g} {sp['unique_design_predictions_per_s']:>7.3g}")
    finally:
        setattr(predict, name, default)


if __name__ == "__main__":
    main()
