"""Design-space screening: predicted onset and end of instability for many designs in
seconds, with the solver checking the designs that matter.

A screen answers "which designs can fly stably in lubricant contact, and how low?": for
each design the surrogate gives the onset of instability (critical TP and the lowest
stable flying d*, reached just before the flying branch folds) and its end (where the
contact branch regains stability), with ensemble uncertainty.  Then the solver verifies
(:func:`surrogate.verify`) up to ``budget`` designs, chosen by ``select``:

* ``"threshold"`` (default when a threshold is given): the designs whose lowest stable d*
  is most likely on the other side of the user's ``threshold_nm`` than predicted, i.e. the
  smallest |mean - threshold| / std;
* ``"uncertain"``: the largest ensemble std of the onset TP;
* ``"all"``: every design (``budget`` ignored).

Outputs (:func:`write_screen`): ``screen.parquet`` and ``screen.csv`` (one row per design,
verified columns NaN where not verified), ``summary.json``, ``stability_map.png`` (two
chosen parameters, coloured by the lowest stable d*, verified designs circled, flagged
ones crossed, the threshold's contour) and ``curves/`` (the d*(TP) curves of every
verified design, surrogate against solver).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

SELECT_RULES = ("threshold", "uncertain", "all")


@dataclass
class Screen:
    """Result of :func:`screen`: ``table`` (columns, one row per design), the indices of
    the ``verified`` designs, their :class:`~surrogate.verification.Verification`, and
    ``timing`` (seconds: surrogate, solver)."""

    table: dict
    verified: np.ndarray
    verification: object = None
    timing: dict = field(default_factory=dict)
    threshold_nm: float | None = None
    select: str = "uncertain"

    def __len__(self) -> int:
        return len(next(iter(self.table.values()))) if self.table else 0


def sample_designs(ranges: dict, n: int, sampler: str = "sobol", seed: int = 0) -> dict:
    """``n`` designs over ``ranges`` ({name: (lo, hi)}): scrambled Sobol or Latin-hypercube
    samples (``scipy.stats.qmc``), or ``"grid"``: a tensor grid of about n points (n^(1/d)
    per parameter).  Returns {name: array (N,)}."""
    from scipy.stats import qmc

    from physics.dataset import sample_unit_cube

    names = list(ranges)
    if not names:
        raise ValueError("no design parameters to sample")
    lo = np.array([float(ranges[k][0]) for k in names])
    hi = np.array([float(ranges[k][1]) for k in names])
    if not np.all(hi > lo):
        raise ValueError(f"every range needs min < max, got {ranges}")
    if not (isinstance(n, (int, np.integer)) and n >= 1):
        raise ValueError(f"n must be a positive integer, got {n!r}")
    if sampler == "grid":
        m = max(2, int(round(n ** (1 / len(names)))))
        axes = [np.linspace(a, b, m) for a, b in zip(lo, hi)]
        mesh = np.meshgrid(*axes, indexing="ij")
        return {k: g.reshape(-1) for k, g in zip(names, mesh)}
    if sampler not in ("sobol", "lhs"):
        raise ValueError(f"sampler must be 'sobol', 'lhs' or 'grid', got {sampler!r}")
    x = qmc.scale(sample_unit_cube(sampler, len(names), n, seed), lo, hi)
    return {k: x[:, i] for i, k in enumerate(names)}


def spread_selection(x: np.ndarray, score: np.ndarray, k: int, min_distance: float | None = None) -> np.ndarray:
    """Up to ``k`` row indices of ``x`` (N, d) in order of decreasing ``score``, skipping a
    row closer than ``min_distance`` (in the design ranges scaled to [0, 1]; default
    0.3 / k^(1/d)) to one already picked, so a batch does not spend its solver calls on
    near-duplicates.  If too few rows are far enough apart, the rest are filled by score."""
    n = len(x)
    if k <= 0 or n == 0:
        return np.zeros(0, dtype=int)
    span = np.ptp(x, axis=0)
    u = (x - x.min(0)) / np.where(span > 0, span, 1.0)
    d_min = 0.3 / k ** (1 / max(1, x.shape[1])) if min_distance is None else min_distance
    order = np.argsort(-np.where(np.isfinite(score), score, -np.inf), kind="stable")
    picked = []
    for i in order:
        if len(picked) == k:
            break
        if not picked or np.min(np.linalg.norm(u[picked] - u[i], axis=1)) >= d_min:
            picked.append(i)
    for i in order:  # fill up by score if the spacing rule left the batch short
        if len(picked) == k:
            break
        if i not in picked:
            picked.append(i)
    return np.array(picked, dtype=int)


def screen(model, designs: dict, threshold_nm: float | None = None, budget: int = 8, select: str | None = None,
           workers: int | None = None, out_dir=None, progress: bool = True, **verify_kw) -> Screen:
    """Screen ``designs`` (dict of arrays of the surrogate's design parameters) with the
    surrogate and verify up to ``budget`` of them with the solver (see the module's
    docstring for ``select``).  ``out_dir`` keeps each verified design (a rerun reuses it).

    Table columns: the design parameters; ``predicted_onset_tp_nm`` (critical TP),
    ``predicted_onset_min_spacing_nm`` (lowest stable flying d*), ``predicted_end_tp_nm``,
    ``predicted_end_min_spacing_nm``, each with ``_std``; ``p_below_threshold`` (the
    ensemble's probability that the lowest stable d* is below ``threshold_nm``, a normal
    approximation) when a threshold is given; ``verified``, ``flagged`` and the verified
    ``onset_tp_nm``, ``onset_min_spacing_nm``, ``end_tp_nm``, ``end_min_spacing_nm`` (NaN
    where not verified); ``selection_rank`` (0 = verified first; -1 = not selected);
    ``in_domain`` and ``in_domain_<parameter>`` (the design lies in the surrogate's training
    design space: outside it the prediction is an extrapolation, and an
    :class:`~surrogate.predict.OutOfDomainWarning` is raised)."""
    from surrogate.verification import design_columns, verify

    select = select or ("threshold" if threshold_nm is not None else "uncertain")
    if select not in SELECT_RULES:
        raise ValueError(f"select must be one of {SELECT_RULES}, got {select!r}")
    if select == "threshold" and threshold_nm is None:
        raise ValueError("select='threshold' needs threshold_nm")
    if threshold_nm is not None and not math.isfinite(threshold_nm):
        raise ValueError(f"threshold_nm must be finite, got {threshold_nm!r}")
    if not (isinstance(budget, (int, np.integer)) and budget >= 0):
        raise ValueError(f"budget must be a non-negative integer, got {budget!r}")
    names = list(model.design_parameters)
    cols = design_columns(model, designs)
    n = len(next(iter(cols.values())))
    t0 = time.perf_counter()
    b = model.boundaries(cols)
    t_sur = time.perf_counter() - t0
    table = dict(cols)
    for which in ("onset", "end"):
        for q in ("tp_nm", "min_spacing_nm"):
            table[f"predicted_{which}_{q}"] = np.asarray(b[f"{which}_{q}"], float)
            table[f"predicted_{which}_{q}_std"] = np.asarray(b[f"{which}_{q}_std"], float)
    for k in ("in_domain", *(f"in_domain_{c}" for c in names)):
        table[k] = np.asarray(b[k], bool)
    mu, sd = table["predicted_onset_min_spacing_nm"], table["predicted_onset_min_spacing_nm_std"]
    if threshold_nm is not None:
        from scipy.special import ndtr

        z = (threshold_nm - mu) / np.maximum(sd, 1e-9)
        table["p_below_threshold"] = ndtr(z)
    # which designs the solver checks
    if select == "all":
        order = np.arange(n)
    else:
        if select == "threshold":
            score = -np.abs(mu - threshold_nm) / np.maximum(sd, 1e-9)  # higher: more likely misclassified
        else:
            score = table["predicted_onset_tp_nm_std"]
        order = spread_selection(np.stack([cols[k] for k in names], 1), score, budget)
    rank = np.full(n, -1)
    rank[order] = np.arange(len(order))
    table["selection_rank"] = rank
    table["verified"] = np.zeros(n, bool)
    table["flagged"] = np.zeros(n, bool)
    for which in ("onset", "end"):
        for q in ("tp_nm", "min_spacing_nm"):
            table[f"{which}_{q}"] = np.full(n, np.nan)
    ver = None
    t1 = time.perf_counter()
    if len(order):
        ver = verify(model, {k: v[order] for k, v in cols.items()}, workers=workers, progress=progress,
                     out_dir=None if out_dir is None else Path(out_dir) / "verify", **verify_kw)
        vt = ver.table()
        table["verified"][order] = True
        table["flagged"][order] = vt["flagged"]
        for which in ("onset", "end"):
            for q in ("tp_nm", "min_spacing_nm"):
                table[f"{which}_{q}"][order] = vt[f"{which}_{q}"]
    timing = {"surrogate_seconds": t_sur, "solver_seconds": time.perf_counter() - t1, "designs": n,
              "verified": int(len(order))}
    return Screen(table, order, ver, timing, threshold_nm, select)


def write_screen(result: Screen, out_dir, model=None, x: str | None = None, y: str | None = None,
                 curves: int = 12) -> dict:
    """Write the table (Parquet + CSV), ``summary.json``, the stability map and (with the
    ``model`` that screened) the d*(TP) curves of up to ``curves`` verified designs into
    ``out_dir``; returns the summary."""
    import pyarrow as pa
    import pyarrow.csv as pcsv
    import pyarrow.parquet as pq

    from physics.files import atomic_target, atomic_write_text
    from surrogate.plots import curves_figure, stability_map

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    table = pa.table({k: np.asarray(v) for k, v in result.table.items()})
    with atomic_target(out / "screen.parquet") as tmp:
        pq.write_table(table, tmp, compression="zstd")
    with atomic_target(out / "screen.csv") as tmp:
        pcsv.write_csv(table, tmp)
    names = [k for k in result.table if not k.startswith(("predicted_", "onset_", "end_", "p_below", "selection",
                                                          "verified", "flagged", "in_domain"))]
    x = x or names[0]
    y = y or (names[1] if len(names) > 1 else names[0])
    for k in (x, y):
        if k not in result.table:
            raise ValueError(f"{k!r} is not a design parameter of this screen; choose from {names}")
    t = result.table
    files = {"table": [str(out / "screen.parquet"), str(out / "screen.csv")]}
    title = f"{len(result)} designs, {int(t['verified'].sum())} verified by the solver ({result.select})"
    files["map"] = stability_map(out / "stability_map.png", t, x, y, threshold=result.threshold_nm, title=title,
                                 domain=getattr(model, "domain", None))
    files["curves"] = []
    if model is not None and result.verification is not None and curves:
        rows = result.verification.rows[:curves]
        design = {k: np.array([r[k] for r in rows]) for k in names}
        model_curves, bnd = model.branch_curves(design, n=400), model.boundaries(design)
        for j, r in enumerate(rows):
            label = ", ".join(f"{k} = {r[k]:.3f}" for k in names)
            flag = "\nFLAGGED: " + r["reason"] if r["flagged"] else ""
            files["curves"].append(curves_figure(out / "curves" / f"verified_{j:03d}.png", model_curves, bnd, j,
                                                 f"{label}{flag}", verified=r))
    summary = _summary(result, files)
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2, default=float))
    return summary


def _summary(result: Screen, files: dict) -> dict:
    t = result.table
    v = t["verified"]
    s = {"designs": len(result), "verified": int(v.sum()), "flagged": int(t["flagged"].sum()),
         "outside_domain": int(np.sum(~t["in_domain"])) if "in_domain" in t else None,
         "outside_domain_by_parameter": {k[len("in_domain_"):]: int(np.sum(~t[k])) for k in t
                                         if k.startswith("in_domain_")},
         "select": result.select, "threshold_nm": result.threshold_nm, "timing_s": result.timing, "files": files}
    mu = t["predicted_onset_min_spacing_nm"]
    s["lowest_stable_flying_min_spacing_nm"] = {"min": float(np.nanmin(mu)), "max": float(np.nanmax(mu))}
    if result.threshold_nm is not None:
        s["predicted_below_threshold"] = int(np.sum(mu <= result.threshold_nm))
        if v.any():
            ver_below = t["onset_min_spacing_nm"][v] <= result.threshold_nm
            s["verified_below_threshold"] = int(ver_below.sum())
            s["verified_classification_changed"] = int(np.sum(ver_below != (mu[v] <= result.threshold_nm)))
    if v.any():
        err = t["predicted_onset_tp_nm"][v] - t["onset_tp_nm"][v]
        s["verified_onset_tp_abs_error_mean_nm"] = float(np.nanmean(np.abs(err)))
        s["verified_onset_tp_abs_error_max_nm"] = float(np.nanmax(np.abs(err)))
    if result.verification is not None:
        s["solver_equilibria"] = result.verification.summary.get("solver_equilibria")
    return s
