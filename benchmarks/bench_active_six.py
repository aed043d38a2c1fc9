"""Active versus Sobol sampling of boundaries-only solves in the six-parameter space: the
screen's misclassification rate at a threshold and the worst onset-TP error on held-out
designs, against the number of solves.

    python benchmarks/bench_active_six.py                 # the d* screen: docs/active/six.(json|png)
    python benchmarks/bench_active_six.py --screen tp     # a TP* screen: docs/active/six-tp.(json|png)

Pool-based, on the shipped six-parameter data (no solver runs, ~15 s on one core):
the pool is ``datasets/femto-six-boundaries`` (256 designs, Sobol seed 2, each one
boundaries-only solve), the test set per seed is a seeded random quarter of it (64, left
out of the pool) plus all 256 designs of ``datasets/femto-six`` (an independent Sobol
sample, seed 3, onsets from full traces): 320 held-out designs.  Three samplers choose
which pool designs to "solve" (reveal), from the same first 32 of the pool in its Sobol
order, 16 per round, up to 160 (``--max-solves``):

* *sobol*: the next designs of the pool in its Sobol order (a prefix of a scrambled Sobol
  sequence is itself a low-discrepancy sample);
* *variance*: the candidates where the ensemble disagrees most about the onset TP (its
  std; :mod:`surrogate.active`'s rule without a threshold, aimed at the worst-case error);
* *straddle*: the largest ``1.96 sigma - |mu - T|`` of the lowest stable d* (the onset's;
  Bryan et al. 2005, the rule :mod:`surrogate.active` takes over TP, here at a threshold) for the screen's
  own question, "does the design fly stably down to d* = T?" (``python -m surrogate screen
  --threshold-nm T``); aimed at the misclassification rate at T.  With ``--screen tp`` the
  question is "is the design still flying stably at TP = T?" (a heater-power budget) and the
  straddle is on the onset TP.

The active samplers pick with :func:`surrogate.screen.spread_selection` (no near-duplicates
in a batch).  The learner is the landmark head's closed-form part, the one that carries
the six-parameter onset (:func:`surrogate.landmarks.landmark_baseline`: the polynomial
in the log design of the highest degree the designs support, up to cubic: configs/six.yaml's
baseline of session 17, least squares) of the onset's log TP and d*, as an ensemble of 5
fits, each on a random 85 % of the chosen designs (as each member of the surrogate's
ensemble holds out its validation designs); mu and sigma are their mean and spread.  (The
trained surrogate adds a small MLP residual and a branch network; retraining it per round
would cost 5 minutes per point.)  A design whose
flying branch is still stable at 50 nm (3 of the pool's 256) is "solved" like any other
(its solve says so) but gives the fit no onset; such held-out designs are left out of the
d* screen (their lowest stable d* lies beyond the TP range).

Writes ``docs/active/six.json`` and ``.png`` (``six-tp.*`` with ``--screen tp``).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PARAMETERS = ("lube_nm", "steepness", "sigma_nm", "adhesion_energy_j_m2", "load_gf", "radius_mm")
SAMPLERS = ("sobol", "variance", "straddle")
MEMBERS, KEEP = 5, 0.85
# the screen's question, on the onset's TP (column 0) or d* (column 1, the lowest stable d*):
# its default threshold, the ones reported, the band of held-out designs that decide it
# ("near"), and the thresholds of the "any threshold" misclassification
SCREENS = {"min_spacing": {"column": 1, "label": "lowest stable d*", "threshold": 2.5, "report": [2.3, 2.5, 2.7],
                           "near": 0.25, "sweep": (2.1, 3.0, 0.02), "files": "six"},
           "tp": {"column": 0, "label": "onset TP", "threshold": 30.0, "report": [20.0, 30.0, 40.0],
                  "near": 3.0, "sweep": (15.0, 45.5, 0.5), "files": "six-tp"}}


def onset_table(path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(design ids, designs (N, 6), onsets (N, 2): TP and d*, NaN where the flying branch is
    stable over the whole TP range) of a shipped dataset."""
    from physics.dataset import read_dataset
    from surrogate.landmarks import first_loss_row

    pts, bds, _ = read_dataset(path)
    ids = np.unique(pts["design_id"])
    first = [int(np.flatnonzero(pts["design_id"] == i)[0]) for i in ids]
    x = np.stack([np.asarray(pts[p], float)[first] for p in PARAMETERS], 1)
    rows = [first_loss_row(bds, i, "flying") for i in ids]
    onset = np.array([(float(bds["tp_nm"][r]), float(bds["min_spacing_nm"][r])) if r is not None
                      else (np.nan, np.nan) for r in rows])
    return ids, x, onset


class PolyEnsemble:
    """Members fitted on random subsets of the designs; mean and spread of the onset TP (fitted
    in log) and d*."""

    def __init__(self, x: np.ndarray, onset: np.ndarray, seed: int, max_degree: int = 3):
        from surrogate.landmarks import design_features, landmark_baseline

        self.features = lambda x_: design_features(PARAMETERS, x_)
        z = self.features(x)
        self.mean, self.std = z.mean(0), np.where(z.std(0) > 0, z.std(0), 1.0)
        y = np.c_[np.log(onset[:, :1]), onset[:, 1:]]
        self.y_mean, self.y_std = np.nanmean(y, 0), np.nanstd(y, 0)
        y = (y - self.y_mean) / self.y_std
        rng = np.random.default_rng(seed)
        self.fits = []
        for _ in range(MEMBERS):
            keep = rng.permutation(len(x))[: max(2, int(round(KEEP * len(x))))]
            fit = landmark_baseline((z[keep] - self.mean) / self.std, y[keep], max_degree, select=False)  # (plain LSQ)
            self.fits.append(np.asarray(fit["l_poly"]))
        self.degree = max_degree

    def predict(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(mean, std) over the members, (N, 2): onset TP and d* in nm."""
        from surrogate.landmarks import poly_features

        f = poly_features((self.features(x) - self.mean) / self.std, self.degree)
        y = np.stack([f @ w for w in self.fits]) * self.y_std + self.y_mean  # (members, N, 2)
        y[..., 0] = np.exp(y[..., 0])
        return y.mean(0), y.std(0)


def score(sampler: str, mu: np.ndarray, sigma: np.ndarray, threshold: float, column: int) -> np.ndarray:
    """The acquisition on (N, 2) onsets (TP, d*): the ensemble's disagreement about the onset
    TP, or the straddle of the screened quantity (``column``) at ``threshold``."""
    if sampler == "variance":
        return 1.96 * sigma[:, 0]
    if sampler == "straddle":
        return 1.96 * sigma[:, column] - np.abs(mu[:, column] - threshold)
    raise ValueError(f"sampler {sampler!r} has no score")


def evaluate(model: PolyEnsemble, x: np.ndarray, onset: np.ndarray, screen: dict, thresholds) -> dict:
    """Onset errors and the screen's misclassification on held-out designs (those with an
    onset in the TP range)."""
    has = np.isfinite(onset[:, 0])
    mu, _ = model.predict(x[has])
    err = np.abs(mu - onset[has])
    out = {"onset_tp_abs_error_mean_nm": float(err[:, 0].mean()), "onset_tp_abs_error_max_nm": float(err[:, 0].max()),
           "onset_min_spacing_abs_error_mean_nm": float(err[:, 1].mean())}
    pred, true = mu[:, screen["column"]], onset[has, screen["column"]]
    for t in thresholds:  # the screen's answer: the quantity below t or not
        out[f"misclassified_at_{t:g}nm"] = float(np.mean((pred <= t) != (true <= t)))
        near = np.abs(true - t) <= screen["near"]  # the designs that decide the screen at t
        out[f"error_near_{t:g}nm"] = float(np.mean(np.abs(pred[near] - true[near]))) if near.any() else float("nan")
    sweep = np.arange(*screen["sweep"])  # a screen at any threshold: the misclassification averaged over them
    out["misclassified_any_threshold"] = float(np.mean([(pred <= t) != (true <= t) for t in sweep]))
    return out


def run_seed(seed: int, a) -> dict:
    from surrogate.screen import spread_selection

    ids, x, onset = onset_table(a.pool)
    _, x_ind, onset_ind = onset_table(a.independent)
    test = np.sort(np.random.default_rng(seed).choice(len(ids), size=len(ids) // 4, replace=False))
    pool = np.array([i for i in range(len(ids)) if i not in set(test)])  # Sobol order (design ids ascending)
    x_test, onset_test = np.r_[x[test], x_ind], np.r_[onset[test], onset_ind]
    thresholds, screen = tuple(a.thresholds), SCREENS[a.screen]
    out = {"seed": seed, "test_designs": int(len(x_test)), "curves": {}}
    for sampler in SAMPLERS:
        chosen, curve, r = list(pool[: a.initial]), [], 0
        while True:
            model = PolyEnsemble(x[chosen], onset[chosen], seed=1000 * seed + r)
            curve.append({"solves": len(chosen), **evaluate(model, x_test, onset_test, screen, thresholds)})
            if len(chosen) >= a.max_solves:
                break
            rest = np.array([i for i in pool if i not in set(chosen)])
            if sampler == "sobol":
                pick = rest[: a.batch]
            else:
                mu, sigma = model.predict(x[rest])
                pick = rest[spread_selection(x[rest], score(sampler, mu, sigma, a.threshold, screen["column"]),
                                                   a.batch)]
            chosen += [int(i) for i in pick]
            r += 1
        out["curves"][sampler] = curve
    return out


def summarize(runs: list[dict], keys) -> dict:
    res = {}
    for sampler in SAMPLERS:
        rows = []
        for j, first in enumerate(runs[0]["curves"][sampler]):
            at = [run["curves"][sampler][j] for run in runs]
            rows.append({"solves": first["solves"], **{k: float(np.mean([r[k] for r in at])) for k in keys}})
        res[sampler] = rows
    return res


def plot(res: dict, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from physics.files import save_figure

    t, sc = res["threshold_nm"], SCREENS[res["screen"]]
    panels = ((f"error_near_{t:g}nm", f"{sc['label']} error, within {sc['near']:g} nm of {t:g} (nm)"),
              ("misclassified_any_threshold",
               f"misclassified, mean over targets {sc['sweep'][0]:g}-{sc['sweep'][1]:g} nm"),
              ("onset_tp_abs_error_max_nm", "onset-TP error, worst held-out (nm)"),
              ("onset_tp_abs_error_mean_nm", "onset-TP error, held-out mean (nm)"))
    fig, axes = plt.subplots(1, 4, figsize=(17, 4.4))
    for ax, (key, label) in zip(axes, panels):
        for sampler, color, marker in zip(SAMPLERS, ("C0", "C2", "C3"), "osd"):
            for run in res["runs"]:
                c = run["curves"][sampler]
                ax.plot([r["solves"] for r in c], [r[key] for r in c], "-", color=color, lw=0.6, alpha=0.35)
            rows = res["mean"][sampler]
            ax.plot([r["solves"] for r in rows], [r[key] for r in rows], marker + "-", color=color, lw=2,
                    label=f"{sampler}, mean of {len(res['runs'])}")
        ax.set(xlabel="boundaries-only solves (designs)", ylabel=label, yscale="log")
        ax.grid(alpha=0.3, which="both")
    axes[0].legend(fontsize=8)
    fig.suptitle(f"Six parameters: active vs Sobol, {res['test_designs']} held-out designs per run "
                 f"(screen: {sc['label']} <= {t:g} nm?)", fontsize=10)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pool", default=str(ROOT / "datasets" / "femto-six-boundaries"))
    ap.add_argument("--independent", default=str(ROOT / "datasets" / "femto-six"))
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(10)))
    ap.add_argument("--initial", type=int, default=32)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--max-solves", type=int, default=160)
    ap.add_argument("--screen", choices=sorted(SCREENS), default="min_spacing",
                    help="the screen's question: the lowest stable d* (default) or the onset TP below a threshold")
    ap.add_argument("--threshold", type=float, default=None, help="the straddle's threshold (nm; default per screen)")
    ap.add_argument("--thresholds", type=float, nargs="+", default=None,
                    help="thresholds the misclassification is reported at (nm; default per screen)")
    ap.add_argument("--docs", default=str(ROOT / "docs" / "active"))
    a = ap.parse_args(argv)
    sc = SCREENS[a.screen]
    a.threshold = sc["threshold"] if a.threshold is None else a.threshold
    a.thresholds = list(sc["report"] if a.thresholds is None else a.thresholds)
    if a.threshold not in a.thresholds:
        a.thresholds.append(a.threshold)

    from physics.files import atomic_write_text

    t0 = time.perf_counter()
    runs = [run_seed(s, a) for s in a.seeds]
    keys = [k for k in runs[0]["curves"]["sobol"][0] if k != "solves"]
    res = {"screen": a.screen, "threshold_nm": a.threshold, "thresholds_nm": a.thresholds, "seeds": a.seeds,
           "test_designs": runs[0]["test_designs"], "learner": f"cubic-capped polynomial, {MEMBERS} members",
           "mean": summarize(runs, keys), "runs": runs, "seconds": round(time.perf_counter() - t0, 1)}
    docs = Path(a.docs)
    docs.mkdir(parents=True, exist_ok=True)
    atomic_write_text(docs / f"{sc['files']}.json", json.dumps(res, indent=1))
    plot(res, docs / f"{sc['files']}.png")
    cols = ((f"misclassified_at_{a.threshold:g}nm", "miscl@T", 7, 4), ("misclassified_any_threshold", "miscl", 7, 4),
            (f"error_near_{a.threshold:g}nm", "near T", 6, 4), ("onset_tp_abs_error_max_nm", "worst", 6, 3),
            ("onset_tp_abs_error_mean_nm", "mean", 6, 3))
    print(f"mean over seeds {a.seeds}; {res['test_designs']} held-out designs each; screen: {sc['label']} <= "
          f"T = {a.threshold:g} nm?; errors in nm (near T: the {sc['label']} of designs within {sc['near']:g} nm of T; "
          f"worst, mean: onset TP), misclassification as a fraction")
    width = sum(w + 1 for *_, w, _ in cols) - 1
    print("solves  " + "  ".join(f"{s:^{width}s}" for s in SAMPLERS))
    print("        " + "  ".join(" ".join(f"{h:>{w}s}" for _, h, w, _ in cols) for _ in SAMPLERS))
    for j, row in enumerate(res["mean"]["sobol"]):
        cells = [" ".join(f"{res['mean'][s][j][k]:{w}.{p}f}" for k, _, w, p in cols) for s in SAMPLERS]
        print(f"{row['solves']:6d}  " + "  ".join(cells))
    print(f"{res['seconds']:.0f} s; docs: {docs}/{sc['files']}.(json|png)")
    return res


if __name__ == "__main__":
    main()
