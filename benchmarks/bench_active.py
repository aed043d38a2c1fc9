"""Active versus uniform sampling of solver sweeps: onset-TP error on held-out designs
against the number of sweeps.

    python benchmarks/bench_active.py [--members 3] [--max-epochs 150] [--out runs/bench_active]

Pool-based, on the shipped dataset (datasets/femto-small, 32 designs traced by the solver
on its 81 x 61 grid): every 4th design (ids 0, 4, ..., 28) is held out for testing, the
other 24 are the pool, in their Sobol order.  *Uniform* trains on the first n of the pool
(a prefix of a scrambled Sobol sequence is itself a uniform low-discrepancy sample);
*active* starts from the same first 6 and adds 3 per round, chosen from the rest of the
pool by the straddle rule of :mod:`surrogate.active` (ensemble disagreement about the
boundaries, with batch spreading).  A "sweep" is one design traced over the whole TP
range; using precomputed sweeps keeps the benchmark to minutes, and both samplers pay the
same price per sweep.  Every training is the real one (:func:`surrogate.training.fit_ensemble`,
the default config with 3 members), resumable from ``--out``.  Uniform is trained at 6, 12,
18 and 24 sweeps, active at 6, 9 and 12 (the target: the uniform sampler's final error
with at most half its sweeps).

Writes ``docs/active/active_vs_uniform.json`` and ``.png`` (the figure in the README).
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
    ap.add_argument("--active-max", type=int, default=12, help="active: up to this many sweeps (half the pool)")
    ap.add_argument("--out", default=str(ROOT / "runs" / "bench_active"))
    ap.add_argument("--docs", default=str(ROOT / "docs" / "active"))
    a = ap.parse_args(argv)

    import torch

    from physics._io import atomic_write_text
    from physics.dataset import read_dataset
    from surrogate.active import acquisition
    from surrogate.screen import spread_selection
    from surrogate.training import DEFAULT_CONFIG, fit_ensemble

    torch.set_num_threads(min(2, torch.get_num_threads()))
    pts, bds, _ = read_dataset(a.dataset)
    ids = np.unique(pts["design_id"])
    test = ids[ids % 4 == 0]
    pool = ids[ids % 4 != 0]
    first = {int(i): np.flatnonzero(pts["design_id"] == i)[0] for i in ids}
    params = ("lube_nm", "steepness")
    design = {p: {int(i): float(pts[p][first[int(i)]]) for i in ids} for p in params}
    onset = {}
    for i in ids:
        r = np.flatnonzero((bds["design_id"] == i) & (bds["branch_kind"] == "flying"))
        onset[int(i)] = float(bds["tp_nm"][r[0]])

    def table(sel):
        return {p: np.array([design[p][int(i)] for i in sel]) for p in params}

    def train(name, sel):
        extra = (f"--data.path={a.dataset}", "--data.test_fraction=0", f"--data.designs={sorted(int(i) for i in sel)}",
                 f"--trainer.max_epochs={a.max_epochs}")
        sur, _, info = fit_ensemble(DEFAULT_CONFIG, a.members, Path(a.out) / name, extra, progress=False)
        b = sur.boundaries(table(test))
        err = np.abs(b["onset_tp_nm"] - np.array([onset[int(i)] for i in test]))
        return sur, {"sweeps": len(sel), "onset_tp_abs_error_mean_nm": float(np.nanmean(err)),
                     "onset_tp_abs_error_max_nm": float(np.nanmax(err)), "train_seconds": info["train_seconds"]}

    t0 = time.perf_counter()
    sizes = list(range(a.initial, len(pool) + 1, a.uniform_step))
    uniform = []
    for n in sizes:
        _, rec = train(f"uniform_{n:02d}", pool[:n])
        uniform.append(rec)
        print(f"uniform {n:2d} sweeps: onset-TP error {rec['onset_tp_abs_error_mean_nm']:.4f} nm "
              f"(max {rec['onset_tp_abs_error_max_nm']:.3f})", flush=True)
    active, chosen = [], list(pool[: a.initial])
    while True:
        sur, rec = train(f"active_{len(chosen):02d}", chosen)
        rec["designs"] = [int(i) for i in chosen]
        active.append(rec)
        print(f"active  {len(chosen):2d} sweeps: onset-TP error {rec['onset_tp_abs_error_mean_nm']:.4f} nm "
              f"(max {rec['onset_tp_abs_error_max_nm']:.3f})", flush=True)
        rest = np.array([i for i in pool if i not in chosen])
        if len(chosen) >= a.active_max or not len(rest):
            break
        cand = table(rest)
        score = acquisition(sur, cand)
        pick = spread_selection(np.stack([cand[p] for p in params], 1), score, min(a.batch, len(rest)))
        chosen += [int(rest[j]) for j in pick]
    final = uniform[-1]["onset_tp_abs_error_mean_nm"]
    reach = next((r["sweeps"] for r in active if r["onset_tp_abs_error_mean_nm"] <= final), None)
    res = {"test_designs": test.tolist(), "pool": pool.tolist(), "members": a.members, "max_epochs": a.max_epochs,
           "uniform": uniform, "active": active, "uniform_final_error_nm": final,
           "active_sweeps_to_reach_uniform_final": reach, "uniform_sweeps": uniform[-1]["sweeps"],
           "target_met_half_the_sweeps": reach is not None and reach <= uniform[-1]["sweeps"] / 2,
           "seconds": round(time.perf_counter() - t0, 1)}
    docs = Path(a.docs)
    docs.mkdir(parents=True, exist_ok=True)
    atomic_write_text(docs / "active_vs_uniform.json", json.dumps(res, indent=1))
    plot(res, docs / "active_vs_uniform.png")
    print(f"uniform final error {final:.4f} nm with {uniform[-1]['sweeps']} sweeps; active reaches it with "
          f"{reach} sweeps; {res['seconds']:.0f} s; docs: {docs}/active_vs_uniform.(json|png)")
    return res


def plot(res: dict, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from physics._io import save_figure

    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for key, style, label in (("uniform", "o-", "uniform (Sobol prefix)"), ("active", "s-", "active (straddle)")):
        rows = res[key]
        ax.plot([r["sweeps"] for r in rows], [r["onset_tp_abs_error_mean_nm"] for r in rows], style, label=label)
    ax.axhline(res["uniform_final_error_nm"], color="0.5", ls=":", label="uniform, final")
    ax.set(xlabel="solver sweeps (designs traced)", ylabel="onset-TP error, held-out mean (nm)", yscale="log",
           title=f"{len(res['test_designs'])} held-out designs, {res['members']}-member ensembles")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)


if __name__ == "__main__":
    main()
