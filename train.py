#!/usr/bin/env python
"""Train the neural surrogate.

    python train.py                                     # the main job: the K-member ensemble on
                                                        # datasets/femto-small, tested on held-out
                                                        # designs, saved to runs/surrogate/ with a
                                                        # report (metrics.json, plots) in runs/surrogate/report/
    python train.py --members 3 --out runs/s3           # options of the main job (python train.py --help)
    python train.py fit --config configs/default.yaml   # one member through LightningCLI
    python train.py validate|test|predict --config configs/default.yaml --ckpt_path PATH

The LightningCLI subcommands save the resolved config (config.yaml) next to each run's
logs and checkpoints (SaveConfigCallback); the checkpoint of lowest validation loss is
kept (ModelCheckpoint) and training stops when it no longer improves (EarlyStopping).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
from lightning.pytorch.callbacks import Callback
from lightning.pytorch.cli import LightningCLI

from surrogate.model import BRANCH_COLUMNS, BranchDataModule, SurrogateMLP
from surrogate.predict import Surrogate

DEFAULT_CONFIG = "configs/default.yaml"


class SurrogateCLI(LightningCLI):
    def add_arguments_to_parser(self, parser):
        # the model's inputs and targets are the DataModule's
        parser.link_arguments("data.inputs", "model.inputs")
        parser.link_arguments("data.targets", "model.targets")


def cli_main(args=None, run: bool = True, **kwargs) -> SurrogateCLI:
    torch.set_num_threads(min(2, torch.get_num_threads()))
    return SurrogateCLI(SurrogateMLP, BranchDataModule, seed_everything_default=0, args=args, run=run,
                        save_config_kwargs={"overwrite": True}, **kwargs)


class EnsembleProgress(Callback):
    """One tqdm bar over all members' epochs (the main job turns Lightning's per-epoch bar off)."""

    def __init__(self, members: int):
        self.members, self.bar, self.member, self.done_before = members, None, 0, 0

    def on_fit_start(self, trainer, pl_module):
        if self.bar is None:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=self.members * trainer.max_epochs, desc="ensemble", unit="epoch", mininterval=2.0)

    def on_train_epoch_end(self, trainer, pl_module):
        val = trainer.callback_metrics.get("val_loss")
        self.bar.set_postfix(member=self.member, val_loss=f"{float(val):.4g}" if val is not None else "-")
        self.bar.update(1)

    def on_fit_end(self, trainer, pl_module):
        # a member that stopped early: jump the bar to the next member's start
        self.done_before += trainer.max_epochs
        self.bar.n = self.done_before
        self.bar.refresh()
        self.member += 1

    def close(self):
        if self.bar is not None:
            self.bar.close()


# ---------------------------------------------------------------------------------------
# the main job


def train_ensemble(config: str = DEFAULT_CONFIG, members: int = 5, out: str = "runs/surrogate",
                   extra_args: tuple = (), plots: int = 4) -> dict:
    """Train ``members`` members (seeds 0..K-1) with ``config``, save the Surrogate to
    ``out`` and write ``out/report`` (metrics.json, plots); returns the metrics."""
    t0 = time.perf_counter()
    out = Path(out)
    progress = EnsembleProgress(members)
    ckpts, member_tests = [], []
    cli = None
    for k in range(members):
        args = ["--config", config, "--seed_everything", str(k),
                "--trainer.default_root_dir", str(out / "members" / f"member_{k}"), *extra_args]
        cli = cli_main(args, run=False, trainer_defaults={"enable_progress_bar": False, "callbacks": [progress]})
        cli.trainer.fit(cli.model, datamodule=cli.datamodule)
        ckpts.append(cli.trainer.checkpoint_callback.best_model_path)
        member_tests.append({k2: float(v) for k2, v in
                             cli.trainer.test(cli.model, datamodule=cli.datamodule, ckpt_path="best",
                                              verbose=False)[0].items()})
    progress.close()
    train_s = time.perf_counter() - t0
    dm = cli.datamodule
    loaded = [SurrogateMLP.load_from_checkpoint(p, map_location="cpu", weights_only=False) for p in ckpts]
    sur = Surrogate.from_members(loaded, _metadata(dm, config, ckpts))
    sur.save(out)
    sur = Surrogate.load(out)  # evaluate what was saved
    metrics = evaluate(sur, dm)
    metrics.update(members=members, train_seconds=round(train_s, 1), member_test=member_tests,
                   member_checkpoints=ckpts)
    report = out / "report"
    report.mkdir(parents=True, exist_ok=True)
    metrics["plots"] = plot_designs(sur, dm, report, n=plots)
    metrics["total_seconds"] = round(time.perf_counter() - t0, 1)
    metrics["targets_met"] = {
        "min_spacing_mae_le_0.05nm": metrics["test"]["mae_min_spacing_nm"] <= 0.05,
        "stability_accuracy_ge_0.98": metrics["test"]["stability_accuracy"] >= 0.98,
        "onset_tp_error_le_0.1nm": metrics["boundaries"]["onset_tp_abs_error_mean_nm"] <= 0.1,
        "predictions_per_s_ge_1e5": metrics["speed"]["sweep_predictions_per_s"] >= 1e5,
    }
    (report / "metrics.json").write_text(json.dumps(metrics, indent=2), encoding="utf-8")
    return metrics


def _metadata(dm: BranchDataModule, config: str, ckpts: list) -> dict:
    from physics.dataset import PARAMETERS

    cols = dm.columns
    fixed = {}
    for p in PARAMETERS:
        if p != "tp_nm" and p not in dm.inputs and p in cols and np.ptp(cols[p]) == 0:
            fixed[p] = float(cols[p][0])
    space = dm.meta.get("design_space", {}).get("parameters", {})
    return {"dataset": str(dm.path), "config": config, "tp_range": space.get("tp_nm"),
            "design_space": {k: v for k, v in space.items() if k != "tp_nm"}, "fixed_parameters": fixed,
            "splits": {k: v.tolist() for k, v in dm.splits.items()}, "branch_coordinate": (
                "branch_frac: arclength fraction along the flying branch (0 at TP=0) or along the whole contact "
                "branch (0 at the low-TP end of contact_down, 1 at the top of contact_up)"),
            "source_checkpoints": ckpts}


def _design_table(dm, ids) -> dict:
    cols = dm.columns
    first = [np.flatnonzero(cols["design_id"] == i)[0] for i in ids]
    return {p: cols[p][first] for p in dm.inputs if p not in BRANCH_COLUMNS}


def evaluate(sur: Surrogate, dm: BranchDataModule, split: str = "test") -> dict:
    """Held-out metrics: pointwise errors, stability accuracy, the TP inversion, boundaries, speed."""
    cols, m = dm.columns, dm.masks[split]
    x = torch.tensor(np.stack([cols[c][m] for c in sur.inputs], 1), dtype=torch.float32)
    with torch.inference_mode():
        y, logit = sur.model(x)
    mean, p = y.mean(0).numpy(), torch.sigmoid(logit).mean(0).numpy()
    res = {"designs": dm.splits[split].tolist(), "points": int(m.sum())}
    for i, t in enumerate(sur.targets):
        err = np.abs(mean[:, i] - cols[t][m])
        res[f"mae_{t}"] = float(err.mean())
        res[f"max_abs_error_{t}"] = float(err.max())
    stable = cols["stable"][m].astype(bool)
    res["stability_accuracy"] = float(((p >= 0.5) == stable).mean())
    ds_err = np.abs(mean[:, sur.targets.index("min_spacing_nm")] - cols["min_spacing_nm"][m])
    for kind in ("flying", "contact_up", "contact_down"):
        k = cols["branch_kind"][m] == kind
        res[f"mae_min_spacing_nm_{kind}"] = float(ds_err[k].mean())
    # through the TP inversion: the state on the point's branch nearest its position
    design = {c: cols[c][m] for c in sur.design_parameters}
    st = sur.predict(design, cols["tp_nm"][m])
    br = cols["branch_contact"][m].astype(int)
    cand = np.where(st["branch"] == br[:, None], np.abs(st["s"] - cols["branch_frac"][m][:, None]), np.inf)
    j = cand.argmin(1)
    found = np.isfinite(cand.min(1))
    ds_at_tp = st["min_spacing_nm"][np.arange(len(j)), j]
    res["inverted_found_fraction"] = float(found.mean())
    res["inverted_mae_min_spacing_nm"] = float(np.abs(ds_at_tp[found] - cols["min_spacing_nm"][m][found]).mean())
    out = {split: res, "boundaries": boundary_errors(sur, dm, split), "speed": speed(sur)}
    return out


def boundary_errors(sur: Surrogate, dm: BranchDataModule, split: str = "test") -> dict:
    ids = dm.splits[split]
    b = sur.boundaries(_design_table(dm, ids))
    bd = dm.boundaries
    res = {}
    for which, kind in (("onset", "flying"), ("end", "contact_down")):
        ref_tp, ref_ds = [], []
        for i in ids:
            r = np.flatnonzero((bd["design_id"] == i) & (bd["branch_kind"] == kind))
            ref_tp.append(bd["tp_nm"][r[0]] if len(r) else np.nan)
            ref_ds.append(bd["min_spacing_nm"][r[0]] if len(r) else np.nan)
        e_tp = np.abs(b[f"{which}_tp_nm"] - np.array(ref_tp))
        e_ds = np.abs(b[f"{which}_min_spacing_nm"] - np.array(ref_ds))
        res[f"{which}_tp_abs_error_mean_nm"] = float(np.nanmean(e_tp))
        res[f"{which}_tp_abs_error_max_nm"] = float(np.nanmax(e_tp))
        res[f"{which}_min_spacing_abs_error_mean_nm"] = float(np.nanmean(e_ds))
        res[f"{which}_found"] = int(np.isfinite(e_tp).sum())
        res[f"{which}_per_design"] = [
            {"design_id": int(i), "dataset_tp_nm": float(t), "predicted_tp_nm": float(pt),
             "predicted_tp_std_nm": float(ps), "dataset_min_spacing_nm": float(d),
             "predicted_min_spacing_nm": float(pd)}
            for i, t, pt, ps, d, pd in zip(ids, ref_tp, b[f"{which}_tp_nm"], b[f"{which}_tp_nm_std"], ref_ds,
                                           b[f"{which}_min_spacing_nm"])]
    fold_err = np.abs(b["fold_tp_nm"] - np.array([r["dataset_tp_nm"] for r in res["onset_per_design"]]))
    res["fold_tp_abs_error_mean_nm"] = float(np.nanmean(fold_err))
    return res


def speed(sur: Surrogate, repeats: int = 3) -> dict:
    """Predictions (one design at one TP: every state, mean and std) per second."""
    rng = np.random.default_rng(0)
    def designs(n):
        u = rng.random((n, len(sur.design_parameters)))
        return {c: (0.8 + 0.4 * u[:, i]) for i, c in enumerate(sur.design_parameters)}
    res = {}
    # a TP sweep per design: 1000 designs x 100 TPs
    d = {k: v[:, None] for k, v in designs(1000).items()}
    tp = np.linspace(0, 45, 100)
    sur.predict({k: v[:10] for k, v in d.items()}, tp)  # warm-up
    t = min(_timed(lambda: sur.predict(d, tp)) for _ in range(repeats))
    res["sweep_predictions_per_s"] = round(1000 * 100 / t)
    # one TP per design, every design different
    d1 = designs(5000)
    tp1 = rng.uniform(0, 45, 5000)
    t = min(_timed(lambda: sur.predict(d1, tp1)) for _ in range(repeats))
    res["unique_design_predictions_per_s"] = round(5000 / t)
    t = min(_timed(lambda: sur.boundaries(designs(200))) for _ in range(repeats))
    res["boundaries_designs_per_s"] = round(200 / t)
    res["threads"] = torch.get_num_threads()
    return res


def _timed(f) -> float:
    t = time.perf_counter()
    f()
    return time.perf_counter() - t


def _runs(mask):
    """(start, stop) index pairs of the runs of equal values in a boolean array."""
    edges = np.flatnonzero(np.diff(mask.astype(int))) + 1
    starts = np.r_[0, edges]
    stops = np.r_[edges, len(mask)]
    return list(zip(starts, stops))


def _plot_branch(ax, tp, ds, stable, color, label=None, lw=1.5):
    for a, b in _runs(stable):
        hi = min(b + 1, len(tp))  # overlap one point so the line is continuous
        ax.plot(tp[a:hi], ds[a:hi], ls="-" if stable[a] else "--", color=color, lw=lw, label=label)
        label = None


def plot_designs(sur: Surrogate, dm: BranchDataModule, folder: Path, n: int = 4, split: str = "test") -> list:
    """PNG per held-out design: dataset vs predicted d*(TP), solid stable / dashed unstable,
    with the dataset's and the predicted boundaries."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols, bd = dm.columns, dm.boundaries
    ids = dm.splits[split][:n]
    table = _design_table(dm, ids)
    curves = sur.branch_curves(table, n=400)
    bnd = sur.boundaries(table)
    files = []
    for j, i in enumerate(ids):
        fig, ax = plt.subplots(figsize=(6.4, 4.4))
        for bid in np.unique(cols["branch_id"][cols["design_id"] == i]):
            s = cols["branch_id"] == bid
            order = np.argsort(cols["point_index"][s])
            _plot_branch(ax, cols["tp_nm"][s][order], cols["min_spacing_nm"][s][order],
                         cols["stable"][s][order].astype(bool), "0.55", lw=3.0,
                         label="dataset (solver)" if bid % 8 == 0 else None)
        for name, color in (("flying", "C0"), ("contact", "C3")):
            c = curves[name]
            _plot_branch(ax, c["tp_nm"][j], c["min_spacing_nm"][j], c["p_stable"][j] >= 0.5, color,
                         label=f"surrogate, {name}")
            ax.fill_between(c["tp_nm"][j], c["min_spacing_nm"][j] - 2 * c["min_spacing_nm_std"][j],
                            c["min_spacing_nm"][j] + 2 * c["min_spacing_nm_std"][j], color=color, alpha=0.15, lw=0)
        r = np.flatnonzero(bd["design_id"] == i)
        ax.plot(bd["tp_nm"][r], bd["min_spacing_nm"][r], "kx", ms=9, mew=2, label="dataset boundaries")
        ax.errorbar([bnd["onset_tp_nm"][j], bnd["end_tp_nm"][j]],
                    [bnd["onset_min_spacing_nm"][j], bnd["end_min_spacing_nm"][j]],
                    xerr=[bnd["onset_tp_nm_std"][j], bnd["end_tp_nm_std"][j]], fmt="o", mfc="none", color="C2",
                    ms=9, mew=2, label="predicted onset / end")
        ax.set(xlabel="TP* (nm)", ylabel="d* (nm)",
               title=f"held-out design {i}: " + ", ".join(f"{k} = {table[k][j]:.3f}" for k in table))
        ax.text(0.01, 0.01, "solid: stable, dashed: unstable; band: ±2 ensemble std", transform=ax.transAxes,
                fontsize=8, va="bottom")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        f = folder / f"design_{i:03d}_dstar_vs_tp.png"
        fig.tight_layout()
        fig.savefig(f, dpi=120)
        plt.close(fig)
        files.append(str(f))
    return files


def main(argv=None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] in ("fit", "validate", "test", "predict") or any(a in ("--print_config",) for a in argv):
        cli_main(argv)
        return
    ap = argparse.ArgumentParser(description="Train the surrogate ensemble (the main job); see also "
                                             "`python train.py fit --help` for one member through LightningCLI.")
    ap.add_argument("--config", default=DEFAULT_CONFIG)
    ap.add_argument("--members", type=int, default=5)
    ap.add_argument("--out", default="runs/surrogate")
    ap.add_argument("--plots", type=int, default=4)
    ap.add_argument("overrides", nargs="*", help="LightningCLI overrides, e.g. --trainer.max_epochs=50 (after --)")
    a = ap.parse_args(argv)
    torch.set_num_threads(min(2, torch.get_num_threads()))
    t0 = time.perf_counter()
    metrics = train_ensemble(a.config, a.members, a.out, tuple(a.overrides), a.plots)
    te, bo, sp = metrics["test"], metrics["boundaries"], metrics["speed"]
    print(f"\nheld-out designs {te['designs']}: d* MAE {te['mae_min_spacing_nm']:.4f} nm "
          f"(through the TP inversion {te['inverted_mae_min_spacing_nm']:.4f} nm), "
          f"stability accuracy {100 * te['stability_accuracy']:.2f} %, onset TP error "
          f"{bo['onset_tp_abs_error_mean_nm']:.3f} nm (max {bo['onset_tp_abs_error_max_nm']:.3f}), end TP error "
          f"{bo['end_tp_abs_error_mean_nm']:.3f} nm; {sp['sweep_predictions_per_s']:.3g} predictions/s (TP sweeps), "
          f"{sp['unique_design_predictions_per_s']:.3g}/s (one TP per design)")
    print(f"surrogate: {a.out}/  report: {a.out}/report/  ({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
