"""Active versus uniform sampling with freshly traced sweeps (the real loop).

    python benchmarks/bench_active_fresh.py [--grid 41 31] [--seeds 0 1 2] [--vary NAME=LO,HI ...]
                                            [--name fresh] [--out runs/bench_active_fresh]

Unlike ``bench_active.py`` (a pool of the shipped dataset's 24 precomputed designs), here
every sweep is traced when a sampler asks for it, on a coarser solver grid (default
41 x 31, to keep the benchmark to minutes; both samplers and the test set use the same
grid), over the femto-small design space, optionally with more parameters varied
(``--vary adhesion_energy_j_m2=0.10,0.20`` makes it three-dimensional):

* test set: ``--test`` Latin-hypercube designs, traced once;
* uniform: a scrambled Sobol sample of ``--budget`` designs, one per seed; trained on its
  first ``initial``, ``2 initial``, ... (up to ``--budget``) designs;
* active: :func:`surrogate.active.run_active` from the same first ``--initial`` Sobol
  designs, ``--batch`` new designs per round proposed from 2048 fresh Sobol candidates by
  the straddle rule, up to ``--budget`` -- the loop a user runs (``python -m surrogate
  active``), dataset generator included.

Each training is the default config with 3 members.  The error of a test design is
|predicted - solver onset TP|; a test design whose onset the surrogate does not predict
in the TP range counts with the distance from its onset to the nearer end of the range,
and test designs without an onset in the range are left out (their number is reported).
Prints the onset-TP error on the test set against the number of sweeps per seed and
averaged over the seeds, and writes ``docs/active/<name>.json`` and ``.png``.  Every
sweep and training is kept in ``--out``: a rerun continues where it stopped.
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
    ap.add_argument("--seeds", type=int, nargs="+", default=[0], help="seeds of the Sobol samples")
    ap.add_argument("--vary", nargs="*", default=[], metavar="NAME=LO,HI",
                    help="vary another design parameter over [LO, HI]")
    ap.add_argument("--test", type=int, default=16, help="held-out Latin-hypercube designs")
    ap.add_argument("--initial", type=int, default=6)
    ap.add_argument("--batch", type=int, default=3)
    ap.add_argument("--budget", type=int, default=24, help="sweeps per sampler")
    ap.add_argument("--name", default="fresh", help="docs/active/<name>.json and .png")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "runs" / "bench_active_fresh"))
    ap.add_argument("--docs", default=str(ROOT / "docs" / "active"))
    a = ap.parse_args(argv)

    import torch

    from physics.dataset import DesignSpace, generate, read_dataset
    from physics.files import atomic_write_text
    from surrogate import Surrogate
    from surrogate.active import ActiveSettings, run_active
    from surrogate.landmarks import first_loss_row
    from surrogate.training import DEFAULT_CONFIG, fit_ensemble

    torch.set_num_threads(min(2, torch.get_num_threads()))
    t0 = time.perf_counter()
    base = DesignSpace.load(a.space)
    params = dict(base.parameters)
    for v in a.vary:
        name, _, rng = v.partition("=")
        try:
            lo, hi = (float(x) for x in rng.split(","))
        except ValueError:
            ap.error(f"--vary takes NAME=LO,HI, got {v!r}")
        params[name] = [lo, hi]
    base = dataclasses.replace(base, parameters=params, grid={"nx": a.grid[0], "ny": a.grid[1]})
    out = Path(a.out)
    test_space = dataclasses.replace(base, name="test", samples=a.test, sampler="lhs", seed=100)
    print(f"test set: {a.test} designs of {base.varied}", flush=True)
    generate(test_space, out / "test", workers=a.workers, progress=True)
    tp, tb, _ = read_dataset(out / "test")
    tid = np.unique(tp["design_id"])
    first = [np.flatnonzero(tp["design_id"] == i)[0] for i in tid]
    test = {p: tp[p][first] for p in base.varied}
    ref = np.full(len(tid), np.nan)
    for j, i in enumerate(tid):
        r = first_loss_row(tb, i, "flying")
        if r is not None:
            ref[j] = tb["tp_nm"][r]
    has = np.isfinite(ref)
    lo_tp, hi_tp = base.parameters["tp_nm"]

    def error(sur):
        pred = np.asarray(sur.boundaries(test)["onset_tp_nm"], float)[has]
        miss = ~np.isfinite(pred)
        e = np.where(miss, np.minimum(ref[has] - lo_tp, hi_tp - ref[has]), np.abs(pred - ref[has]))
        return {"onset_tp_abs_error_mean_nm": float(e.mean()), "onset_tp_abs_error_max_nm": float(e.max()),
                "onset_missed": int(miss.sum())}

    def row(n, sur):
        return {"sweeps": n, **error(sur)}

    runs = []
    steps = list(range(a.initial, a.budget + 1, a.initial))
    for seed in a.seeds:
        space = dataclasses.replace(base, name=f"uniform{seed}", samples=a.budget, seed=seed)
        data = out / f"uniform_{seed}"
        print(f"seed {seed}: uniform sample of {a.budget} designs", flush=True)
        generate(space, data, workers=a.workers, progress=True)
        uniform = []
        for n in steps:
            extra = (f"--data.path={data}", "--data.test_fraction=0", f"--data.designs={list(range(n))}")
            sur, _, _ = fit_ensemble(DEFAULT_CONFIG, a.members, out / f"uniform_{seed}_{n:02d}", extra, progress=False)
            uniform.append(row(n, sur))
            print(f"seed {seed} uniform {n:2d} sweeps: {_fmt(uniform[-1])}", flush=True)
        rounds = -(-(a.budget - a.initial) // a.batch)
        st = ActiveSettings(rounds=rounds, batch=a.batch, candidates=2048, tol_nm=1e-6, members=a.members, seed=seed)
        act_out = out / f"active_{seed}"
        print(f"seed {seed}: active learning, {rounds} rounds of {a.batch}", flush=True)
        run_active(dataclasses.replace(space, name=f"active{seed}"), act_out, initial=a.initial, settings=st,
                   workers=a.workers, progress=True)
        log = json.loads((act_out / "active.json").read_text())
        active = []
        for r in log["rounds"]:
            active.append(row(r["designs"], Surrogate.load(act_out / f"round_{r['round']}")))
            print(f"seed {seed} active  {r['designs']:2d} sweeps: {_fmt(active[-1])}", flush=True)
        runs.append({"seed": seed, "uniform": uniform, "active": active})
    from bench_active import plot, summarize

    res = {"design_space": base.to_dict()["parameters"], "grid": a.grid, "members": a.members, "seeds": a.seeds,
           "test_designs": len(tid), "test_designs_with_onset": int(has.sum()), **summarize(runs),
           "seconds": round(time.perf_counter() - t0)}
    final, reach = res["uniform_final_error_nm"], res["active_sweeps_to_reach_uniform_final"]
    docs = Path(a.docs)
    docs.mkdir(parents=True, exist_ok=True)
    atomic_write_text(docs / f"{a.name}.json", json.dumps(res, indent=1))
    plot(res, docs / f"{a.name}.png", title=_title(res))
    for key in ("uniform", "active"):
        print(f"{key:8s} mean over seeds: " + "  ".join(f"{r['sweeps']}: {r['onset_tp_abs_error_mean_nm']:.4f}"
                                                       for r in res[key]))
    print(f"uniform final error {final:.4f} nm with {a.budget} sweeps; active reaches it with {reach} sweeps; "
          f"{res['seconds']} s")
    return res


def _title(res: dict) -> str:
    dims = ", ".join(k.split("_")[0] for k, v in res["design_space"].items() if k != "tp_nm" and isinstance(v, list))
    return (f"{dims}: {res['test_designs_with_onset']} held-out designs\n"
            f"fresh sweeps on a {res['grid'][0]} x {res['grid'][1]} grid, {res['members']}-member ensembles")


def _fmt(r: dict) -> str:
    return (f"onset-TP error {r['onset_tp_abs_error_mean_nm']:.4f} nm (max {r['onset_tp_abs_error_max_nm']:.3f}"
            f", {r['onset_missed']} missed)")


if __name__ == "__main__":
    main()
