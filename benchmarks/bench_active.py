"""Active versus uniform sampling of solver sweeps: onset-TP error on held-out designs
against the number of sweeps.

    python benchmarks/bench_active.py [--members 3] [--max-epochs 150] [--out runs/bench_active]

Pool-based, on the shipped dataset (datasets/femto-small, 32 designs traced by the solver
on its 81 x 61 grid): a seeded random quarter (8 designs) is held out for testing, the
other 24 are the pool, in their Sobol order.  *Uniform* trains on the first n of the pool
(a prefix of a scrambled Sobol sequence is itself a uniform low-discrepancy sample);
*active* starts from the same first 6 and adds 3 per round, chosen from the rest of the
pool by the straddle rule of :mod:`surrogate.active` (ensemble disagreement about the
boundaries, with batch spreading).  A "sweep" is one design traced over the whole TP
range; using precomputed sweeps keeps the benchmark to minutes, and both samplers pay the
same price per sweep.  Every training is the real one (:func:`surrogate.training.fit_ensemble`,
the default config with 3 members; one per distinct design set, resumable from ``--out``).
Uniform is trained at 6, 12, 18 and 24 sweeps, active from 6 in steps of 3 up to 24; three
choices of the held-out designs (``--seeds``), curves averaged (the target: the uniform
sampler's final error with at most half its sweeps).

Writes ``docs/active/active_vs_uniform.json`` and ``.png`` (the figure in docs/screening.md).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", default=str(ROOT / "datasets" / "femto-small"))
    ap.add_argument("--members", type=int, default=3)
    ap.add_argument("--max-epochs", type=int, default=300)
    ap.add_argument("--initial", type=int, default=6)
    ap.add_argument("--batch", type=int, default=3)
    ap.add_argument("--uniform-step", type=int, default=6, help="uniform: every this many sweeps")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="seeds of the held-out designs")
    ap.add_argument("--out", default=str(ROOT / "runs" / "bench_active"))
    ap.add_argument("--docs", default=str(ROOT / "docs" / "active"))
    a = ap.parse_args(argv)

    import torch

    from physics.files import atomic_write_text

    torch.set_num_threads(min(2, torch.get_num_threads()))
    t0 = time.perf_counter()
    runs = [run_seed(a, seed) for seed in a.seeds]
    res = {"seeds": a.seeds, "members": a.members, "max_epochs": a.max_epochs, **summarize(runs),
           "seconds": round(time.perf_counter() - t0, 1)}
    final, reach = res["uniform_final_error_nm"], res["active_sweeps_to_reach_uniform_final"]
    docs = Path(a.docs)
    docs.mkdir(parents=True, exist_ok=True)
    atomic_write_text(docs / "active_vs_uniform.json", json.dumps(res, indent=1))
    plot(res, docs / "active_vs_uniform.png")
    print("sweeps   uniform (nm)   active (nm)   [mean onset-TP error over seeds " + ", ".join(map(str, a.seeds)) + "]")
    uni = {r["sweeps"]: r["onset_tp_abs_error_mean_nm"] for r in res["uniform"]}
    act = {r["sweeps"]: r["onset_tp_abs_error_mean_nm"] for r in res["active"]}
    for n in sorted(set(uni) | set(act)):
        print(f"{n:6d}   {uni.get(n, float('nan')):12.4f}   {act.get(n, float('nan')):11.4f}")
    print(f"uniform final error {final:.4f} nm with {res['uniform_sweeps']} sweeps; active reaches it with "
          f"{reach} sweeps; {res['seconds']:.0f} s; docs: {docs}/active_vs_uniform.(json|png)")
    return res


def summarize(runs: list[dict]) -> dict:
    """Both samplers' curves averaged over runs (the mean error, and the max error where the
    runs have it), the uniform sampler's final error and the sweeps active sampling needs
    to reach it."""
    res = {"runs": runs}
    for key in ("uniform", "active"):
        sweeps = sorted({r["sweeps"] for run in runs for r in run[key]})
        res[key] = []
        for n in sweeps:
            at = [r for run in runs for r in run[key] if r["sweeps"] == n]
            res[key].append({"sweeps": n, **{k: float(np.mean([r[k] for r in at])) for k in
                                             ("onset_tp_abs_error_mean_nm", "onset_tp_abs_error_max_nm")
                                             if all(k in r for r in at)}})
    final = res["uniform"][-1]["onset_tp_abs_error_mean_nm"]
    n_final = res["uniform"][-1]["sweeps"]
    reach = next((r["sweeps"] for r in res["active"] if r["onset_tp_abs_error_mean_nm"] <= final), None)
    res.update(uniform_final_error_nm=final, uniform_sweeps=n_final, active_sweeps_to_reach_uniform_final=reach,
               target_met_half_the_sweeps=reach is not None and reach <= n_final / 2)
    return res


def run_seed(a, seed: int) -> dict:
    """Both samplers for one choice of held-out designs."""
    import hashlib

    from physics.dataset import read_dataset
    from surrogate.active import acquisition
    from surrogate.landmarks import first_loss_row
    from surrogate.screen import spread_selection
    from surrogate.training import DEFAULT_CONFIG, fit_ensemble

    pts, bds, _ = read_dataset(a.dataset)
    ids = np.unique(pts["design_id"])
    # a seeded random quarter (a residue class of a Sobol sequence, e.g. every 4th point,
    # would sit in one quadrant of the space: pure extrapolation for the pool)
    test = np.sort(np.random.default_rng(seed).choice(ids, size=len(ids) // 4, replace=False))
    pool = np.array([i for i in ids if i not in test])
    first = {int(i): np.flatnonzero(pts["design_id"] == i)[0] for i in ids}
    params = ("lube_nm", "steepness")
    design = {p: {int(i): float(pts[p][first[int(i)]]) for i in ids} for p in params}
    onset = {}
    for i in ids:
        onset[int(i)] = float(bds["tp_nm"][first_loss_row(bds, i, "flying")])

    def table(sel):
        return {p: np.array([design[p][int(i)] for i in sel]) for p in params}

    def train(sel):
        sel = sorted(int(i) for i in sel)
        name = "designs_" + hashlib.sha1(str(sel).encode()).hexdigest()[:10]  # one training per design set
        extra = (f"--data.path={a.dataset}", "--data.test_fraction=0", f"--data.designs={sel}",
                 f"--trainer.max_epochs={a.max_epochs}")
        sur, _, info = fit_ensemble(DEFAULT_CONFIG, a.members, Path(a.out) / name, extra, progress=False)
        b = sur.boundaries(table(test))
        err = np.abs(b["onset_tp_nm"] - np.array([onset[int(i)] for i in test]))
        return sur, {"sweeps": len(sel), "onset_tp_abs_error_mean_nm": float(np.nanmean(err)),
                     "onset_tp_abs_error_max_nm": float(np.nanmax(err)), "designs": sel}

    uniform = []
    for n in range(a.initial, len(pool) + 1, a.uniform_step):
        _, rec = train(pool[:n])
        uniform.append(rec)
        print(f"seed {seed} uniform {n:2d} sweeps: onset-TP error {rec['onset_tp_abs_error_mean_nm']:.4f} nm "
              f"(max {rec['onset_tp_abs_error_max_nm']:.3f})", flush=True)
    active, chosen = [], list(pool[: a.initial])
    while True:
        sur, rec = train(chosen)
        active.append(rec)
        print(f"seed {seed} active  {len(chosen):2d} sweeps: onset-TP error {rec['onset_tp_abs_error_mean_nm']:.4f} nm "
              f"(max {rec['onset_tp_abs_error_max_nm']:.3f})", flush=True)
        rest = np.array([i for i in pool if i not in chosen])
        if len(chosen) >= uniform[-1]["sweeps"] or not len(rest):
            break
        cand = table(rest)
        score = acquisition(sur, cand)
        pick = spread_selection(np.stack([cand[p] for p in params], 1), score, min(a.batch, len(rest)))
        chosen += [int(rest[j]) for j in pick]
    return {"seed": seed, "test_designs": test.tolist(), "uniform": uniform, "active": active}


def plot(res: dict, path, title: str | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from physics.files import save_figure

    fig, ax = plt.subplots(figsize=(6.6, 4.6))
    for key, style, color, label in (("uniform", "o-", "C0", "uniform (Sobol prefix)"),
                                     ("active", "s-", "C3", "active (straddle)")):
        for run in res["runs"]:  # each seed, thin
            ax.plot([r["sweeps"] for r in run[key]], [r["onset_tp_abs_error_mean_nm"] for r in run[key]], "-",
                    color=color, lw=0.7, alpha=0.4)
        rows = res[key]
        ax.plot([r["sweeps"] for r in rows], [r["onset_tp_abs_error_mean_nm"] for r in rows], style, color=color,
                lw=2, label=f"{label}, mean of {len(res['runs'])} runs")
    ax.axhline(res["uniform_final_error_nm"], color="0.5", ls=":", label="uniform, final")
    ax.set(xlabel="solver sweeps (designs traced)", ylabel="onset-TP error, held-out mean (nm)", yscale="log",
           title=title or f"8 held-out designs per test set, {res['members']}-member ensembles")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)


if __name__ == "__main__":
    main()
