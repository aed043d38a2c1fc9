"""Surrogate benchmark (issues 5 and 7): prediction throughput, the speed-up over the
solver per design, the cost of verification, and a 10,000-design screen.

    python train.py                                  # first: the surrogate (runs/surrogate)
    python benchmarks/bench_surrogate.py [--model runs/surrogate] [--budget 4]

Prints, on this machine's CPU threads (2 here):

* predictions per second: TP sweeps (1,000 designs x 100 TPs, every state with mean and
  std), one TP per design (5,000 different designs), boundaries (10,000 designs);
* the solver per design: one full trace of a held-out design (``trace_design``, every
  branch over the whole TP range) against the surrogate's boundaries and a 100-TP sweep
  for one design, and against the verification of that design (continuation only near
  the predicted boundaries);
* a 10,000-design screen: surrogate part, and total with ``--budget`` solver
  verifications (``surrogate.screen``).
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default="runs/surrogate")
    ap.add_argument("--budget", type=int, default=4)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)

    import torch

    from physics.dataset import DesignSpace, trace_design
    from surrogate import Surrogate, verify
    from surrogate.screen import sample_designs, screen
    from surrogate.training import speed

    torch.set_num_threads(min(2, torch.get_num_threads()))
    sur = Surrogate.load(a.model)
    sp = speed(sur)
    print(f"predictions/s: {sp['sweep_predictions_per_s']:.3g} (TP sweeps; target 1e5), "
          f"{sp['unique_design_predictions_per_s']:.3g} (one TP per design), boundaries "
          f"{sp['boundaries_designs_per_s']:.3g} designs/s  [{sp['threads']} threads]")

    space = sur.metadata["solver_space"]
    test = sur.metadata["splits"]["test"][0]
    from physics.dataset import read_dataset

    pts = read_dataset(sur.metadata["dataset"])[0]
    row = np.flatnonzero(pts["design_id"] == test)[0]
    design = {p: float(pts[p][row]) for p in sur.design_parameters}
    t = time.perf_counter()
    rec = trace_design(DesignSpace(**space).to_dict(), {"design_id": test, **design})
    t_trace = time.perf_counter() - t
    one = {k: np.array([v]) for k, v in design.items()}
    t_sur = min(_timed(lambda: (sur.boundaries(one), sur.predict(one, np.linspace(0, 45, 100)))) for _ in range(5))
    t = time.perf_counter()
    ver = verify(sur, one, workers=1, progress=False)
    t_ver = time.perf_counter() - t
    print(f"solver, full trace of held-out design {test}: {t_trace:.1f} s, {len(rec['points'])} equilibria; "
          f"surrogate (boundaries + 100-TP sweep): {1e3 * t_sur:.2f} ms -> speed-up {t_trace / t_sur:.3g}x")
    print(f"verification of that design: {t_ver:.1f} s, {ver.summary['solver_equilibria']} equilibria "
          f"({t_trace / t_ver:.1f}x cheaper than the full trace); onset error before "
          f"{ver.rows[0]['onset_tp_error_nm']:+.4f} nm")

    ranges = {k: tuple(v) for k, v in sur.metadata["design_space"].items() if k in sur.design_parameters}
    designs = sample_designs(ranges, 10000, "sobol", seed=0)
    t = time.perf_counter()
    res0 = screen(sur, designs, threshold_nm=2.45, budget=0, progress=False)
    t0 = time.perf_counter() - t
    t = time.perf_counter()
    res = screen(sur, designs, threshold_nm=2.45, budget=a.budget, workers=a.workers, progress=False)
    t1 = time.perf_counter() - t
    print(f"10,000-design screen: surrogate {1e3 * res0.timing['surrogate_seconds']:.0f} ms "
          f"({1e3 * t0:.0f} ms with the table), with {a.budget} solver verifications {t1:.1f} s "
          f"(target < 60 s); flagged {int(res.table['flagged'].sum())}")


def _timed(f) -> float:
    t = time.perf_counter()
    f()
    return time.perf_counter() - t


if __name__ == "__main__":
    main()
