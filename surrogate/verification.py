"""Physics-checked boundaries: the solver verifies the surrogate's predicted onset and end
of instability, tracing only near them.

:func:`verify` takes a trained :class:`~surrogate.predict.Surrogate` and designs, asks the
surrogate for each design's onset and end (with their ensemble spread), and runs the
solver only near them (:func:`physics.continuation.locate_boundaries`: the stable states
``margin`` below the predicted onset and above the predicted end are solved for from the
surrogate's predicted attitudes there (:func:`start_attitudes`; where that gives no stable
state of the branch, a few warm-started solves carry the state there from TP = 0 and from
the jump past the onset), then the fold and the end are solved for directly with the augmented systems of
:mod:`physics.folds`, to Newton's precision; where that is not accepted, pseudo-arclength
continuation finds the stability change to ``ContinuationSettings.boundary_tol`` = 0.01 nm
in TP).  Designs are verified along a nearest-neighbour path, each warm-started from the
nearest design verified before it (:func:`physics.dataset.warm_start`) when that
neighbour's boundaries lie within :data:`WARM_MAX_NM` in TP of the design's predicted
ones: its fold and end are then solved for directly from the neighbour's solver states
(no chained solves), as the dataset's boundaries mode does, and searched near the
prediction where they are farther or the result is not accepted.  The answer is the
solver's whatever the prediction; a good prediction (and close neighbours) only make it
cheap.  Designs run in parallel (process pool or any ``concurrent.futures.Executor``);
with ``out_dir`` every finished design is stored atomically and a rerun (after an
interruption, or with another surrogate) reuses it.

A design is *flagged* when the surrogate was wrong about stability beyond its own stated
uncertainty: a verified boundary outside the predicted one +- (``flag_sigma`` x std +
0.01 nm), or a boundary one side finds and the other does not; or when the solver itself
failed on it (``solver_failed``, with the message; not stored, so a rerun tries again).  Between the predicted and
the verified onset, a rising-TP sweep is on a state whose stability the surrogate
misjudged; ``onset_wrong_from_nm`` / ``onset_wrong_to_nm`` give that interval.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

SOLVER_TOL_NM = 0.01  # physics.ContinuationSettings().boundary_tol
# a verified neighbour's onset (end) starts a design's only when it lies this close in TP to
# the design's predicted onset (end): farther, the augmented Newton from it takes more
# iterations than the chained solves to the prediction and the Newton from there
WARM_MAX_NM = 2.0


@dataclass
class Verification:
    """Per-design results of :func:`verify` (``rows``: one dict per design, in input order)
    and a ``summary`` (errors before verification, flags, solver cost)."""

    rows: list[dict]
    summary: dict = field(default_factory=dict)

    def table(self) -> dict:
        """Columns (numpy arrays) of the scalar fields of ``rows``."""
        keys = [k for k, v in self.rows[0].items() if not isinstance(v, (list, dict))] if self.rows else []
        return {k: np.array([r[k] for r in self.rows]) for k in keys}

    def __len__(self) -> int:
        return len(self.rows)


def verify_design(space_dict: dict, design: dict, onset_guess: float, end_guess: float | None = None,
                  margin_nm: float = 1.0, warm: dict | None = None, starts: dict | None = None) -> dict:
    """Locate one design's boundaries near guesses (runs in a worker;
    :func:`physics.dataset.locate_design` with the guesses: from ``warm``, a verified
    neighbour's solver states, the augmented systems directly; else, or where that is not
    accepted, :meth:`physics.case.Case.locate` near the guesses, from the attitudes
    ``starts`` there if given: {"flying" | "contact": {"fh_transducer_nm", "pitch_urad",
    "roll_urad"}}, the surrogate's predicted states at ``onset_guess - margin_nm`` and
    ``end_guess + margin_nm``).  Returns {"onset": {...} |
    None, "end": {...} | None, "pieces": {name: {"tp_nm", "min_spacing_nm", "stable"}},
    "equilibria", "seconds", "messages", "failed", "states"}; an exception comes back as
    ``failed`` and a message."""
    import time

    from physics.dataset import DesignSpace, case_inputs, design_case, locate_design
    from physics.equilibrium import AttitudeGuess

    space = DesignSpace(**space_dict)
    t0 = time.perf_counter()
    rec = {"design_id": design.get("design_id"), "onset": None, "end": None, "pieces": {}, "equilibria": 0,
           "seconds": 0.0, "messages": [], "failed": False, "states": None}
    found = {"points": [], "boundaries": [], "solves": 0, "states": None, "pieces": {}}
    try:
        case = design_case(space, design)
        seeds = {k: AttitudeGuess(**v) for k, v in (starts or {}).items()}
        locate_design(case, tuple(space.parameters["tp_nm"]), {"design_id": 0, **case_inputs(case)}, warm, found,
                      guesses=(onset_guess, end_guess, margin_nm), starts=seeds)
    except Exception as exc:  # record the failure, don't lose the batch
        rec["failed"] = True
        rec["messages"].append(f"{type(exc).__name__}: {exc}")
        rec["seconds"] = time.perf_counter() - t0
        return rec
    for which, kind in (("onset", "flying"), ("end", "contact_down")):
        b = next((b for b in found["boundaries"] if b["branch_kind"] == kind), None)
        if b is not None:
            rec[which] = {"tp_nm": b["tp_nm"], "min_spacing_nm": b["min_spacing_nm"], "kind": b["kind"]}
    rec["pieces"] = {k: {"tp_nm": br.tp_nm.tolist(), "min_spacing_nm": br.min_spacing_nm.tolist(),
                         "stable": br.stable.tolist()} for k, br in found["pieces"].items()}
    rec.update(equilibria=found["solves"], seconds=time.perf_counter() - t0, states=found["states"],
               messages=list(dict.fromkeys(p["message"] for p in found["points"] if p["message"])))
    return rec


def solver_space(model) -> dict:
    """The design space (``physics.dataset.DesignSpace`` dict: slider, grid, fixed values,
    TP range) the surrogate's training data came from, to solve its designs the same way."""
    space = model.metadata.get("solver_space")
    if space is None:
        path = model.metadata.get("dataset")
        if path is None or not Path(path).exists():
            raise ValueError("the surrogate's metadata has no solver_space (and its dataset is not at hand); "
                             "pass space=... (a physics.dataset.DesignSpace or its dict)")
        from physics.dataset import read_dataset

        space = read_dataset(path)[2]["design_space"]
    return dict(space)


def design_columns(model, designs) -> dict:
    """The design parameters of ``model`` (a :class:`surrogate.predict.Surrogate`, or
    anything with its ``design_parameters`` and ``metadata``) from ``designs``, validated
    and flattened (:func:`surrogate.predict.parse_designs`; no TP here)."""
    from surrogate.predict import parse_designs

    fixed = (getattr(model, "metadata", None) or {}).get("fixed_parameters", {})
    return parse_designs(model.design_parameters, designs, need_tp=False, allow_tp=False, fixed=fixed)[0]


def _design_rows(model, designs) -> list[dict]:
    """One dict per design of ``designs`` (validated by the one query parser,
    :func:`surrogate.predict.parse_designs`; no TP here)."""
    cols = design_columns(model, designs)
    n = len(next(iter(cols.values()))) if cols else 0
    return [{c: float(v[i]) for c, v in cols.items()} for i in range(n)]


def _key(space: dict, design: dict) -> str:
    blob = json.dumps({"space": space, "design": {k: round(v, 12) for k, v in sorted(design.items())}},
                      sort_keys=True, default=str)
    return hashlib.sha1(blob.encode()).hexdigest()[:16]


def verify(model, designs, space=None, margin_sigma: float = 3.0, min_margin_nm: float = 0.5,
           flag_sigma: float = 2.0, workers: int | None = None, executor=None, progress: bool = True,
           out_dir=None) -> Verification:
    """Verify the surrogate's onset and end of instability for ``designs`` with the solver.

    ``designs``: the design parameters (``model.design_parameters``) as a dict of arrays or
    a DataFrame (broadcast together; one row per design).  The continuation starts
    ``max(min_margin_nm, margin_sigma x std)`` before each predicted boundary.  ``space``
    (default: the surrogate's training design space) says how a design is solved (slider,
    grid, fixed parameters, TP range).  Returns a :class:`Verification`: per design the
    predicted boundaries (``predicted_onset_tp_nm``, ``..._std``, ...), the verified ones
    (``onset_tp_nm``, ``onset_min_spacing_nm``, ``end_...``; NaN where the solver finds
    none), the surrogate's errors (``onset_tp_error_nm`` = predicted - verified), the
    ``flagged`` verdict with its ``reason``, and the solver cost (``solver_equilibria``,
    ``solver_seconds``).
    """
    from physics.dataset import DesignSpace, path_order, warm_start
    from physics.files import atomic_write_text
    from physics.jobs import run_parallel

    if space is None:
        space = solver_space(model)
    elif isinstance(space, DesignSpace):
        space = space.to_dict()
    sp = DesignSpace(**space)  # validated
    space = sp.to_dict()
    fixed = sp.fixed
    tp_lo, tp_hi = (float(v) for v in space["parameters"]["tp_nm"])
    rows = _design_rows(model, designs)
    if not rows:
        return Verification([], {"designs": 0})
    pred = model.boundaries({c: np.array([r[c] for r in rows]) for c in model.design_parameters},
                            tp_range=(tp_lo, tp_hi))
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    sd = np.nanmax(np.stack([pred["onset_tp_nm_std"], pred["end_tp_nm_std"], np.zeros(len(rows))]), 0)
    margins = np.maximum(min_margin_nm, margin_sigma * sd)
    starts = start_attitudes(model, rows, pred, margins, (tp_lo, tp_hi))

    jobs, results = [], {}
    for i, r in enumerate(rows):
        on, en, margin = float(pred["onset_tp_nm"][i]), float(pred["end_tp_nm"][i]), float(margins[i])
        design = sp.complete({**fixed, **r, "design_id": i})  # with its table parameters (skew at its radius)
        key = _key(space, {**fixed, **r})
        cached = out / f"verify-{key}.json" if out is not None else None
        if cached is not None and cached.exists():
            results[i] = json.loads(cached.read_text(encoding="utf-8"))
            continue
        # no predicted onset in range: search the whole range (the solver decides)
        jobs.append((space, design, on if math.isfinite(on) else tp_hi, en if math.isfinite(en) else tp_lo, margin,
                     starts[i]))

    # each design warm-started from the nearest one verified so far (in the designs' own
    # span: coordinates scaled to the batch's range of each parameter)
    params = list(model.design_parameters)
    x = np.array([[r[c] for c in params] for r in rows], float).reshape(len(rows), len(params))
    lo, span = x.min(0), np.where(np.ptp(x, 0) > 0, np.ptp(x, 0), 1.0)
    units = (x - lo) / span
    order = path_order(units[[j[1]["design_id"] for j in jobs]]) if jobs else []
    jobs = [jobs[k] for k in order]
    states = {}

    def store(job, rec):
        i = int(job[1]["design_id"])
        st = rec.pop("states", None)
        if st is not None and not rec.get("failed"):
            states[i] = (units[i], st)
        results[i] = rec
        if out is not None and not rec.get("failed"):  # a failure is retried by a rerun
            key = _key(space, {k: v for k, v in job[1].items() if k != "design_id"})
            atomic_write_text(out / f"verify-{key}.json", json.dumps(rec))

    def prepare(job):
        warm = warm_start(states, units[int(job[1]["design_id"])])
        if warm is not None:  # a neighbour's boundary far from this design's prediction: search near the prediction
            for key, guess in (("onset", job[2]), ("end", job[3])):
                if warm[key] is not None and not abs(warm[key].v[3] * 1e9 - guess) <= WARM_MAX_NM:
                    warm[key] = None
        return (*job[:5], warm, job[5])

    run_parallel(verify_design, jobs, store, executor, workers or min(len(jobs), os.cpu_count() or 1), progress,
                 desc="verify", total=len(rows), done=len(rows) - len(jobs), prepare=prepare)

    table = []
    for i, r in enumerate(rows):
        rec = results[i]
        row = dict(r)
        flags = [f"solver failed: {'; '.join(rec.get('messages', []))}"] if rec.get("failed") else []
        for which in ("onset", "end"):
            p, ps = float(pred[f"{which}_tp_nm"][i]), float(pred[f"{which}_tp_nm_std"][i])
            row[f"predicted_{which}_tp_nm"], row[f"predicted_{which}_tp_std_nm"] = p, ps
            row[f"predicted_{which}_min_spacing_nm"] = float(pred[f"{which}_min_spacing_nm"][i])
            row[f"predicted_{which}_min_spacing_std_nm"] = float(pred[f"{which}_min_spacing_nm_std"][i])
            v = rec.get(which)
            vt = float(v["tp_nm"]) if v else math.nan
            vd = float(v["min_spacing_nm"]) if v else math.nan
            row[f"{which}_tp_nm"], row[f"{which}_min_spacing_nm"] = vt, vd
            row[f"{which}_kind"] = v["kind"] if v else ""
            row[f"{which}_tp_error_nm"] = p - vt
            row[f"{which}_min_spacing_error_nm"] = float(pred[f"{which}_min_spacing_nm"][i]) - vd
            if rec.get("failed"):
                continue
            if math.isfinite(p) != math.isfinite(vt):
                flags.append(f"{which}: " + ("predicted, the solver finds none" if math.isfinite(p)
                                             else "the solver finds one, none predicted"))
            elif math.isfinite(p) and abs(p - vt) > flag_sigma * (ps if math.isfinite(ps) else 0.0) + SOLVER_TOL_NM:
                flags.append(f"{which}: off by {p - vt:+.3f} nm (predicted std {ps:.3f} nm)")
        row["onset_wrong_from_nm"] = float(np.nanmin([row["predicted_onset_tp_nm"], row["onset_tp_nm"]]))
        row["onset_wrong_to_nm"] = float(np.nanmax([row["predicted_onset_tp_nm"], row["onset_tp_nm"]]))
        row["solver_failed"] = bool(rec.get("failed"))
        row["flagged"] = bool(flags)
        row["reason"] = "; ".join(flags)
        row["solver_equilibria"] = int(rec.get("equilibria", 0))
        row["solver_seconds"] = float(rec.get("seconds", 0.0))
        row["messages"] = list(rec.get("messages", []))
        row["pieces"] = rec.get("pieces", {})
        table.append(row)
    return Verification(table, _summary(table))


def start_attitudes(model, rows: list[dict], pred: dict, margins: np.ndarray, tp_range) -> list[dict]:
    """Per design, the surrogate's predicted attitudes where :func:`verify` starts the solver:
    {"flying": the stable flying state at TP = onset - margin, "contact": the stable contact
    state (of highest s) at end + margin} (``pred``: the model's boundaries, ``margins`` per
    design, both clipped to the TP range), each {"fh_transducer_nm", "pitch_urad",
    "roll_urad"}; a state the surrogate does not predict there (or a model without the
    attitude among its targets) is left out, and the solver carries its state there instead.
    (From the predicted attitude one Newton solve, ~7 iterations, lands on the state; carried
    from TP = 0 in 5 nm steps it takes a cold start and 3-7 solves.)"""
    import dataclasses

    from physics.equilibrium import AttitudeGuess

    attitude = [f.name for f in dataclasses.fields(AttitudeGuess)]  # what verify_design passes it
    out = [{} for _ in rows]
    if not rows or not all(t in getattr(model, "targets", ()) for t in attitude) or not hasattr(model, "predict"):
        return out
    lo, hi = tp_range
    at = {"flying": np.clip(pred["onset_tp_nm"] - margins, lo, hi),
          "contact": np.clip(pred["end_tp_nm"] + margins, lo, hi)}
    designs = {c: np.array([r[c] for r in rows]) for c in model.design_parameters}
    for name, branch in (("flying", 0), ("contact", 1)):
        ok = np.isfinite(at[name])
        if not ok.any():
            continue
        st = model.predict({c: v[ok] for c, v in designs.items()}, np.asarray(at[name][ok], float))
        pick = (st["branch"] == branch) & st["stable"] & np.isfinite(st["fh_transducer_nm"])
        for q, i in enumerate(np.flatnonzero(ok)):
            slots = np.flatnonzero(pick[q])
            if len(slots):
                j = slots[0] if name == "flying" else slots[np.argmax(st["s"][q, slots])]
                out[i][name] = {t: float(st[t][q, j]) for t in attitude}
    return out


def _summary(rows: list[dict]) -> dict:
    def stat(key, f):
        v = np.array([r[key] for r in rows], float)
        v = v[np.isfinite(v)]
        return float(f(v)) if len(v) else math.nan

    s = {"designs": len(rows), "flagged": int(sum(r["flagged"] for r in rows)),
         "solver_failed": int(sum(r["solver_failed"] for r in rows)),
         "onset_verified": int(sum(math.isfinite(r["onset_tp_nm"]) for r in rows)),
         "end_verified": int(sum(math.isfinite(r["end_tp_nm"]) for r in rows)),
         "solver_precision_tp_nm": SOLVER_TOL_NM,
         "solver_equilibria": int(sum(r["solver_equilibria"] for r in rows)),
         "solver_seconds": float(sum(r["solver_seconds"] for r in rows))}
    for which in ("onset", "end"):
        s[f"{which}_tp_abs_error_mean_nm"] = stat(f"{which}_tp_error_nm", lambda v: np.mean(np.abs(v)))
        s[f"{which}_tp_abs_error_max_nm"] = stat(f"{which}_tp_error_nm", lambda v: np.max(np.abs(v)))
        s[f"{which}_min_spacing_abs_error_mean_nm"] = stat(f"{which}_min_spacing_error_nm",
                                                          lambda v: np.mean(np.abs(v)))
    s["solver_seconds_per_design"] = s["solver_seconds"] / max(1, len(rows))
    s["solver_equilibria_per_design"] = s["solver_equilibria"] / max(1, len(rows))
    return s
