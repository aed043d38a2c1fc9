#!/usr/bin/env python
"""Train the neural surrogate.

    python train.py                                     # the main job: the K-member ensemble on
                                                        # datasets/femto-small, tested on held-out
                                                        # designs, their boundaries verified with the
                                                        # solver, saved to runs/surrogate/ with a report
                                                        # (metrics.json, plots) in runs/surrogate/report/
    python train.py --members 3 --out runs/s3           # options of the main job (python train.py --help);
                                                        # rerunning resumes (finished members, verified designs)
    python train.py fit --config configs/default.yaml   # one member through LightningCLI
    python train.py validate|test|predict --config configs/default.yaml --ckpt_path PATH

The LightningCLI subcommands save the resolved config (config.yaml) next to each run's
logs and checkpoints (SaveConfigCallback); the checkpoint of lowest validation loss is
kept (ModelCheckpoint) and training stops when it no longer improves (EarlyStopping).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

DEFAULT_CONFIG = "configs/default.yaml"  # = surrogate.training.DEFAULT_CONFIG (imported below, after the checks)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] in ("fit", "validate", "test", "predict") or any(a in ("--print_config",) for a in argv):
        from surrogate.training import cli_main

        cli_main(argv)
        return 0
    ap = argparse.ArgumentParser(description="Train the surrogate ensemble (the main job); see also "
                                             "`python train.py fit --help` for one member through LightningCLI.")
    ap.add_argument("--config", default=DEFAULT_CONFIG)
    ap.add_argument("--members", type=int, default=5)
    ap.add_argument("--out", default="runs/surrogate")
    ap.add_argument("--plots", type=int, default=4)
    ap.add_argument("--verify", type=int, default=5, help="held-out designs to verify with the solver (0: none)")
    ap.add_argument("--workers", type=int, default=None, help="solver processes for the verification")
    ap.add_argument("--min-spacing", choices=("auto", "geometry", "network"), default="auto",
                    help="d* on the stable flying branch from the predicted attitude through the slider's surface "
                         "(geometry), the network's own (network), or the better of the two on the validation "
                         "designs (auto, the default)")
    ap.add_argument("overrides", nargs="*", help="LightningCLI overrides, e.g. --trainer.max_epochs=50 (after --)")
    a = ap.parse_args(argv)
    from physics.report import cli_error

    try:
        _check_args(a)  # before the heavy imports: a bad option answers at once
        import torch

        from surrogate.training import train_ensemble
        from surrogate.verification import SOLVER_TOL_NM

        torch.set_num_threads(min(2, torch.get_num_threads()))
        t0 = time.perf_counter()
        metrics = train_ensemble(a.config, a.members, a.out, tuple(a.overrides), a.plots, a.verify, a.workers,
                                 geometry=a.min_spacing)
    except (ValueError, OSError) as exc:  # bad options or data, a file that cannot be read or written
        return cli_error(exc)
    except KeyboardInterrupt:
        print("interrupted (finished members are kept: the same command resumes)", file=sys.stderr)
        return 130
    te, bo, sp = metrics["test"], metrics["boundaries"], metrics["speed"]
    print(f"\nheld-out designs {te['designs']}: d* MAE {te['mae_min_spacing_nm']:.4f} nm "
          f"(through the TP inversion {te['inverted_mae_min_spacing_nm']:.4f} nm), "
          f"stability accuracy {100 * te['stability_accuracy']:.2f} % (at the query TP "
          f"{100 * te['inverted_stability_accuracy']:.2f} %, "
          f"{100 * te.get('inverted_stability_accuracy_beyond_boundary_tol', float('nan')):.2f} % beyond "
          f"{SOLVER_TOL_NM} nm of a boundary, at evenly spaced TPs "
          f"{100 * te.get('uniform_tp_stability_accuracy', float('nan')):.2f} %), onset TP error "
          f"{bo['onset_tp_abs_error_mean_nm']:.3f} nm (max {bo['onset_tp_abs_error_max_nm']:.3f}), end TP error "
          f"{bo['end_tp_abs_error_mean_nm']:.3f} nm; {sp['sweep_predictions_per_s']:.3g} predictions/s (TP sweeps), "
          f"{sp['unique_design_predictions_per_s']:.3g}/s (one TP per design)")
    if "boundary_data" in metrics:
        bd = metrics["boundary_data"]
        print(f"held-out designs of {bd['dataset']} ({bd['designs']}): onset TP error "
              f"{bd['onset_tp_abs_error_mean_nm']:.3f} nm (max {bd['onset_tp_abs_error_max_nm']:.3f}), onset d* "
              f"{bd['onset_min_spacing_abs_error_mean_nm']:.4f} nm, end TP error "
              f"{bd['end_tp_abs_error_mean_nm']:.3f} nm")
    if metrics.get("landmark_kinks"):
        print("landmark baselines with a kink: " + "; ".join(
            f"{k} along {v['parameter']} at {min(v['at']):.4g}-{max(v['at']):.4g} "
            f"({v['members']} of {a.members} members)"
            for k, v in metrics["landmark_kinks"].items()))
    if metrics.get("landmark_baselines"):
        print("landmark heads: " + "; ".join(
            f"{k} {', '.join(f'{f} ({n})' for f, n in v['fits'].items())}"
            + (f", learned residual kept by {v['residual']} of {a.members}" if v["residual"] is not None else "")
            for k, v in metrics["landmark_baselines"].items()))
    if "verification" in metrics:
        v = metrics["verification"]
        print(f"verified with the solver: {v['designs']} designs, {v['flagged']} flagged; onset TP error before "
              f"verification {v['onset_tp_abs_error_mean_nm']:.3f} nm (max {v['onset_tp_abs_error_max_nm']:.3f}), "
              f"after: solver precision ({v['solver_precision_tp_nm']} nm; max difference to the dataset's full "
              f"traces {v['verified_vs_dataset_onset_tp_max_nm']:.4f} nm); {v['solver_equilibria_per_design']:.0f} "
              f"equilibria per design instead of {v['full_trace_equilibria_per_design']:.0f}")
    print(f"surrogate: {a.out}/  report: {a.out}/report/  ({time.perf_counter() - t0:.0f} s)")
    return 0


def _check_args(a) -> None:
    for name, low in (("members", 1), ("plots", 0), ("verify", 0)):
        if getattr(a, name) < low:
            raise ValueError(f"--{name} must be >= {low}, got {getattr(a, name)}")
    if a.workers is not None and a.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {a.workers}")
    if not Path(a.config).is_file():
        raise FileNotFoundError(2, "config file not found", a.config)


if __name__ == "__main__":
    sys.exit(main())
