"""Active versus uniform sampling with freshly traced sweeps (the real loop).

    python benchmarks/bench_active_fresh.py [--grid 41 31] [--seeds 0] [--out runs/bench_active_fresh]

Unlike ``bench_active.py`` (a pool of the shipped dataset's 24 precomputed designs), here
every sweep is traced when a sampler asks for it, on a coarser solver grid (default
41 x 31, to keep the benchmark to minutes; both samplers and the test set use the same
grid):

* test set: 16 Latin-hypercube designs of the femto-small design space, traced once;
* uniform: a scrambled Sobol sample of 24 designs; trained on its first 6, 12, 18, 24;
* active: :func:`surrogate.active.run_active` from the same first 6 Sobol designs, 3 new
  designs per round proposed from 2048 fresh Sobol candidates by the straddle rule, up to
  24 -- the loop a user runs (``python -m surrogate active``), dataset generator included.

Each training is the default config with 3 members.  Prints the onset-TP error on the test
set against the number of sweeps, and writes ``docs/active/fresh.json`` and ``.png``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--space", default=str(ROOT / "datasets" / "femto-small.yaml"))
    ap.add_argument("--grid", type=int, nargs=2, default=[41, 31])
    ap.add_argument("--members", type=int, default=3)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "runs" / "bench_active_fresh"))
    ap.add_argument("--docs", default=str(ROOT / "docs" / "active"))
    a = ap.parse_args(argv)

    import torch

    from physics._io import atomic_write_text
    from physics.dataset import DesignSpace, generate, read_dataset
    from surrogate import Surrogate
    from surrogate.active import ActiveSettings, run_active
    from surrogate.training import DEFAULT_CONFIG, fit_ensemble

    torch.set_num_threads(min(2, torch.get_num_threads()))
    t0 = time.perf_counter()
    base = DesignSpace.load(a.space)
    base = dataclasses.replace(base, grid={"nx": a.grid[0], "ny": a.grid[1]})
    out = Path(a.out)
    test_space = dataclasses.replace(base, name="test", samples=16, sampler="lhs", seed=100)
    generate(test_space, out / "test", workers=a.workers, progress=False)
    tp, tb, _ = read_dataset(out / "test")
    tid = np.unique(tp["design_id"])
    first = [np.flatnonzero(tp["design_id"] == i)[0] for i in tid]
    test = {p: tp[p][first] for p in ("lube_nm", "steepness")}
    ref = np.array([tb["tp_nm"][np.flatnonzero((tb["design_id"] == i) & (tb["branch_kind"] == "flying"))[0]]
                    for i in tid])

    def error(sur):
        e = np.abs(sur.boundaries(test)["onset_tp_nm"] - ref)
        return float(np.nanmean(e)), float(np.nanmax(e))

    runs = []
    for seed in a.seeds:
        space = dataclasses.replace(base, name=f"uniform{seed}", samples=24, seed=seed)
        data = out / f"uniform_{seed}"
        generate(space, data, workers=a.workers, progress=False)
        uniform = []
        for n in (6, 12, 18, 24):
            extra = (f"--data.path={data}", "--data.test_fraction=0", f"--data.designs={list(range(n))}")
            sur, _, _ = fit_ensemble(DEFAULT_CONFIG, a.members, out / f"uniform_{seed}_{n:02d}", extra, progress=False)
            m, mx = error(sur)
            uniform.append({"sweeps": n, "onset_tp_abs_error_mean_nm": m, "onset_tp_abs_error_max_nm": mx})
            print(f"seed {seed} uniform {n:2d} sweeps: onset-TP error {m:.4f} nm (max {mx:.3f})", flush=True)
        st = ActiveSettings(rounds=6, batch=3, candidates=2048, tol_nm=1e-6, members=a.members, seed=seed)
        act_out = out / f"active_{seed}"
        run_active(dataclasses.replace(space, name=f"active{seed}"), act_out, initial=6, settings=st,
                   workers=a.workers, progress=False)
        log = json.loads((act_out / "active.json").read_text())
        active = []
        for r in log["rounds"]:
            m, mx = error(Surrogate.load(act_out / f"round_{r['round']}"))
            active.append({"sweeps": r["designs"], "onset_tp_abs_error_mean_nm": m, "onset_tp_abs_error_max_nm": mx})
            print(f"seed {seed} active  {r['designs']:2d} sweeps: onset-TP error {m:.4f} nm (max {mx:.3f})", flush=True)
        runs.append({"seed": seed, "uniform": uniform, "active": active})
    from bench_active import plot, summarize

    res = {"grid": a.grid, "members": a.members, "seeds": a.seeds, "test_designs": len(tid), **summarize(runs),
           "seconds": round(time.perf_counter() - t0)}
    final, reach = res["uniform_final_error_nm"], res["active_sweeps_to_reach_uniform_final"]
    docs = Path(a.docs)
    docs.mkdir(parents=True, exist_ok=True)
    atomic_write_text(docs / "fresh.json", json.dumps(res, indent=1))
    plot(res, docs / "fresh.png",
         title=f"{len(tid)} held-out designs, fresh sweeps on a {a.grid[0]} x {a.grid[1]} grid")
    print(f"uniform final error {final:.4f} nm with 24 sweeps; active reaches it with {reach} sweeps; "
          f"{res['seconds']} s")
    return res


if __name__ == "__main__":
    main()
