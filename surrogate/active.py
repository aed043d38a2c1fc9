"""Active learning of the instability boundaries: new solver sweeps where the ensemble
disagrees about them.

Acquisition: a *straddle* rule (Bryan et al., NeurIPS 2005) for the stability boundary.
In (design, TP) space the rising-TP state is stable where ``f = onset_TP(design) - TP > 0``;
the straddle score ``1.96 sigma_f - |mu_f|`` is largest, over TP, at the predicted onset,
where it is ``1.96 sigma_onset(design)``: the ensemble's disagreement about where the
boundary is.  The end of instability is a second boundary, so a design scores
``1.96 max(sigma_onset, sigma_end)``.  A batch takes the best-scoring candidates (a Sobol
sample of the design space) that are not near-duplicates of each other
(:func:`surrogate.screen.spread_selection`).

Loop (:func:`run_active`): trace an initial Sobol sample with the dataset generator, train
the ensemble, propose a batch, trace it (``physics.dataset.generate(extra_designs=...)``:
parallel, atomic per design, resumable), retrain, ...; stop after ``rounds`` rounds or
when the largest score over the candidates falls below ``1.96 tol_nm``.  Everything is
resumable: the same command continues where it stopped (finished designs, trained members
and the log are on disk).
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from surrogate.screen import sample_designs, spread_selection
from surrogate.training import DEFAULT_CONFIG, fit_ensemble

Z = 1.96


@dataclass(frozen=True)
class ActiveSettings:
    rounds: int = 4  # proposal rounds (each traces ``batch`` new designs)
    batch: int = 4
    candidates: int = 2048  # Sobol candidates scored per round
    tol_nm: float = 0.05  # stop when every candidate's boundary std is below this
    members: int = 5
    max_epochs: int = 300
    seed: int = 0
    config: str = DEFAULT_CONFIG

    def __post_init__(self):
        for k in ("rounds", "batch", "candidates", "members", "max_epochs"):
            v = getattr(self, k)
            if not (isinstance(v, int) and v >= (0 if k == "rounds" else 1)):
                raise ValueError(f"{k} must be a positive integer, got {v!r}")
        if not self.tol_nm > 0:
            raise ValueError(f"tol_nm must be > 0, got {self.tol_nm!r}")


def acquisition(model, designs: dict) -> np.ndarray:
    """Straddle score of each design: 1.96 x the larger ensemble std of its onset and end
    TP (NaN std -- no boundary predicted in range -- counts as 0)."""
    b = model.boundaries(designs)
    s_on = np.nan_to_num(np.asarray(b["onset_tp_nm_std"], float), nan=0.0)
    s_end = np.nan_to_num(np.asarray(b["end_tp_nm_std"], float), nan=0.0)
    return Z * np.maximum(s_on, s_end)


def propose(model, candidates: dict, batch: int) -> tuple[list[dict], dict]:
    """The ``batch`` candidates to trace next, and statistics of the scores."""
    names = list(model.design_parameters)
    score = acquisition(model, candidates)
    x = np.stack([np.asarray(candidates[k], float) for k in names], 1)
    pick = spread_selection(x, score, batch)
    props = [{k: float(candidates[k][i]) for k in names} for i in pick]
    stats = {"max_score_nm": float(score.max()), "mean_score_nm": float(score.mean()),
             "picked_scores_nm": [float(score[i]) for i in pick]}
    return props, stats


def run_active(space, out, initial: int = 8, settings: ActiveSettings | None = None, workers: int | None = None,
               progress: bool = True) -> dict:
    """Active learning over ``space`` (a design-space file or ``DesignSpace``) in ``out``:
    ``out/dataset`` (the growing dataset), ``out/round_K`` (the surrogate trained in round
    K), ``out/active.json`` (the log).  Returns the log's summary."""
    from physics.dataset import DesignSpace, generate
    from physics.files import atomic_write_text

    settings = settings or ActiveSettings()
    if not isinstance(space, DesignSpace):
        space = DesignSpace.load(space)
    space = dataclasses.replace(space, samples=int(initial))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    data = out / "dataset"
    log_path = out / "active.json"
    fresh = {"settings": dataclasses.asdict(settings), "space": space.to_dict(), "rounds": []}
    log = json.loads(log_path.read_text()) if log_path.exists() else fresh
    if {k: log.get(k) for k in ("settings", "space")} != json.loads(json.dumps({k: fresh[k] for k in
                                                                              ("settings", "space")})):
        raise ValueError(f"{out} holds an active-learning run with other settings or design space; "
                         "use another folder")
    done_rounds = {e["round"]: e for e in log["rounds"]}
    log["rounds"] = []
    ranges = {k: tuple(space.parameters[k]) for k in space.varied}
    generate(space, data, workers=workers, progress=progress, allow_failures=True)
    ids = [d["design_id"] for d in space.designs()]
    stopped = "rounds"
    for r in range(settings.rounds + 1):
        t0 = time.perf_counter()
        sur, dm, info = fit_ensemble(settings.config, settings.members, out / f"round_{r}",
                                     (f"--data.path={data}", "--data.boundary_data=null", "--data.test_fraction=0",
                                      f"--data.designs={ids}",
                                      f"--trainer.max_epochs={settings.max_epochs}"), progress=progress)
        prev = done_rounds.get(r)
        if prev is not None and "max_score_nm" in prev:  # resumed: the same proposals as before
            props = prev.get("proposed", [])
            stats = {k: prev[k] for k in ("max_score_nm", "mean_score_nm", "picked_scores_nm")}
        else:
            cand = sample_designs(ranges, settings.candidates, "sobol", seed=settings.seed + 1000 + r)
            props, stats = propose(sur, cand, settings.batch)
        entry = {"round": r, "designs": len(ids), "design_ids": list(ids), "train_seconds": info["train_seconds"],
                 **stats}
        log["rounds"].append(entry)
        if stats["max_score_nm"] < Z * settings.tol_nm:
            stopped = f"every candidate's boundary std below {settings.tol_nm} nm"
            break
        if r == settings.rounds:
            break
        entry["proposed"] = props
        atomic_write_text(log_path, json.dumps(log, indent=1))  # the proposals before the solver runs
        generate(space, data, workers=workers, progress=progress, extra_designs=props, allow_failures=True)
        ids = ids + [i for i in _ids_of(space, data, props) if i not in ids]
        entry["seconds"] = round(time.perf_counter() - t0, 1)
        atomic_write_text(log_path, json.dumps(log, indent=1))
    summary = {"rounds_done": len(log["rounds"]) - 1, "designs": log["rounds"][-1]["designs"], "stopped": stopped,
               "dataset": str(data), "surrogate": str(out / f"round_{log['rounds'][-1]['round']}")}
    log["summary"] = summary
    atomic_write_text(log_path, json.dumps(log, indent=1))
    return summary


def _ids_of(space, data: Path, props: list[dict]) -> list[int]:
    """Design ids (in the dataset at ``data``) of the proposed designs."""
    from physics.dataset import design_key, stored_extra_designs

    index = {design_key(space, d): d["design_id"] for d in space.designs() + stored_extra_designs(space, data, None)}
    return [index[design_key(space, p)] for p in props]
