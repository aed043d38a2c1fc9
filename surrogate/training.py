"""Training, evaluation and the report of the surrogate ensemble (the engine behind
``python train.py``; see that script for the command line).

* :func:`cli_main` -- LightningCLI over :class:`~surrogate.model.SurrogateMLP` and
  :class:`~surrogate.data.EquilibriumDataModule` (``fit``/``validate``/``test``/``predict``);
* :func:`train_ensemble` -- K seeded members, saved as a :class:`~surrogate.predict.Surrogate`,
  tested on held-out designs, verified with the solver, reported (metrics.json, plots);
  resumable member by member;
* :func:`evaluate`, :func:`boundary_errors`, :func:`speed` -- the held-out metrics.
"""

from __future__ import annotations

import json
import math
import time
import warnings
from pathlib import Path

import numpy as np
import torch
from lightning.pytorch.callbacks import Callback
from lightning.pytorch.cli import LightningCLI

from physics.files import atomic_write_text
from surrogate.data import BRANCH_COORDINATES, EquilibriumDataModule
from surrogate.landmarks import DEFAULT_FOLD_SHAPE, FOLD_SHAPE_CANDIDATES, LANDMARK_RESIDUAL, first_loss_row
from surrogate.model import SurrogateMLP
from surrogate.plots import curves_figure
from surrogate.predict import Surrogate
from surrogate.store import ModelFileError, load_checkpoint
from surrogate.verification import SOLVER_TOL_NM, verify

DEFAULT_CONFIG = "configs/default.yaml"


class SurrogateCLI(LightningCLI):
    def add_arguments_to_parser(self, parser):
        # the model's inputs and targets are the DataModule's (its default inputs come from
        # the dataset, so the link is made once the DataModule exists)
        for k in ("inputs", "targets"):
            parser.link_arguments(f"data.{k}", f"model.{k}", compute_fn=list, apply_on="instantiate")


def cli_main(args=None, run: bool = True, **kwargs) -> SurrogateCLI:
    torch.set_num_threads(min(2, torch.get_num_threads()))
    return SurrogateCLI(SurrogateMLP, EquilibriumDataModule, seed_everything_default=0, args=args, run=run,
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
        self.bar.set_postfix(member=self.member, val_loss=f"{float(val):.4g}" if val is not None else "-",
                             refresh=False)
        self.bar.update(1)

    def on_fit_end(self, trainer, pl_module):
        # a member that stopped early: jump the bar to the next member's start
        self.done_before += trainer.max_epochs
        self.bar.n = self.done_before
        self.bar.refresh()
        self.member += 1

    def skip(self, epochs: int):
        """A member already trained (resumed run): advance the bar past it."""
        if self.bar is None:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=self.members * epochs, desc="ensemble", unit="epoch", mininterval=2.0)
        self.done_before += epochs
        self.bar.n = self.done_before
        self.bar.refresh()
        self.member += 1

    def close(self):
        if self.bar is not None:
            self.bar.close()


# ---------------------------------------------------------------------------------------
# the main job


def _stamp(dm: EquilibriumDataModule, config) -> str:
    """What a finished member depends on besides its arguments: the training data it sees
    (the DataModule's columns, after any design subset; so a dataset that grew by designs
    outside the subset does not retrain it), the config's text and the source of the model
    and its DataModule (a changed model is retrained)."""
    import hashlib

    from surrogate import data, model

    dm.setup()
    h = hashlib.sha1()
    for mod in (data, model):
        h.update(Path(mod.__file__).read_bytes())
    for c in (*dm.inputs, *dm.targets, "design_id", "stable"):
        h.update(np.ascontiguousarray(dm.columns[c]).tobytes())
    for v in dm.landmark_columns.values():  # (with a boundaries dataset's designs, if any)
        h.update(np.ascontiguousarray(v).tobytes())
    cfg = Path(config)
    h.update(cfg.read_bytes() if cfg.exists() else b"")
    return h.hexdigest()[:16]


def fit_ensemble(config: str = DEFAULT_CONFIG, members: int = 5, out: str = "runs/surrogate",
                 extra_args: tuple = (), progress: bool = True,
                 geometry: str | bool = "auto") -> tuple[Surrogate, EquilibriumDataModule, dict]:
    """Train ``members`` members (seeds 0..K-1) with ``config`` (plus LightningCLI
    ``extra_args`` such as ``--data.path=...``) and save them as a Surrogate in ``out``.
    ``geometry``: d* on the stable flying branch from the predicted attitude through the
    slider's surface (:func:`spacing_geometry`) -- ``"auto"``: where that is the better on
    the members' validation designs (:func:`geometry_choice`), ``"geometry"``: always,
    ``"network"`` or False: never (the branch network's own d*); True is ``"auto"``.
    A member whose training finished (``out/members/member_K/done.json``, same arguments,
    config text and training data) is not trained again when the same call is repeated.  Returns
    (the saved-and-reloaded Surrogate, the DataModule, {"train_seconds", "member_test",
    "member_checkpoints"})."""
    import logging

    if geometry not in ("auto", "geometry", "network", True, False):
        raise ValueError(f"geometry must be 'auto', 'geometry' or 'network', got {geometry!r}")
    t0 = time.perf_counter()
    out = Path(out)
    bar = EnsembleProgress(members) if progress else None
    # Lightning's per-trainer INFO lines (accelerators, seeds, tips) x K members drown the
    # progress bar; warnings still show
    quiet = {n: logging.getLogger(n).level for n in ("lightning.pytorch", "lightning.fabric")}
    for n in quiet:
        logging.getLogger(n).setLevel(logging.WARNING)
    # two notices about Lightning's own dependencies, not about this run; that the arguments
    # given here take precedence over the calling script's command line (they do, by design);
    # and that a small training set has fewer batches than the logging interval
    for message in (r".*tensorboardX.*", r".*LeafSpec.*", r".*LightningCLI's args parameter is intended.*",
                    r".*number of training batches .* is smaller than the logging interval.*"):
        warnings.filterwarnings("ignore", message=message)
    ckpts, member_tests, val_designs = [], [], []
    cli = None
    for k in range(members):
        root = out / "members" / f"member_{k}"
        # each member its own seed and its own validation designs (the test designs are shared):
        # every non-test design trains most members, and the spread of the ensemble includes
        # the choice of training designs
        args = ["--config", config, "--seed_everything", str(k), f"--data.val_seed={k}",
                "--trainer.default_root_dir", str(root), *extra_args]
        cli = cli_main(args, run=False, trainer_defaults={"enable_progress_bar": False,
                                                          "callbacks": [bar] if bar else []})
        stamp = _stamp(cli.datamodule, config)
        done = root / "done.json"
        rec = json.loads(done.read_text()) if done.exists() else None
        if rec is not None and rec["args"] == args and rec.get("dataset_stamp") == stamp:
            if bar:
                bar.skip(cli.trainer.max_epochs)
        else:
            cli.trainer.fit(cli.model, datamodule=cli.datamodule)
            best = cli.trainer.checkpoint_callback.best_model_path
            if not best:  # no validation ran (max_epochs < check_val_every_n_epoch): keep the final weights
                best = str(root / "final.ckpt")
                cli.trainer.save_checkpoint(best)
            test = {}
            if len(cli.datamodule.splits["test"]):
                test = cli.trainer.test(cli.model, datamodule=cli.datamodule, ckpt_path=best, verbose=False)[0]
            rec = {"args": args, "dataset_stamp": stamp, "checkpoint": best,
                   "test": {k2: float(v) for k2, v in test.items()}}
            atomic_write_text(done, json.dumps(rec, indent=1))
        ckpts.append(rec["checkpoint"])
        member_tests.append(rec["test"])
        val_designs.append(cli.datamodule.splits["val"].tolist())
    if bar:
        bar.close()
    for n, level in quiet.items():
        logging.getLogger(n).setLevel(level)
    dm = cli.datamodule
    dm.setup()
    loaded = [_load_member_checkpoint(out, p) for p in ckpts]
    residuals = choose_landmark_residuals(loaded, dm)
    sur = Surrogate.from_members(loaded, {**_metadata(dm, config, ckpts), "val_designs_by_member": val_designs,
                                          "landmark_residual_kept": residuals})
    if geometry in ("auto", "geometry", True):
        geo = spacing_geometry(dm)
        if geo is not None:
            choice = geometry_choice(sur, dm, geo)
            sur.metadata["min_spacing_choice"] = choice
            sur.geometry = geo if (geometry == "geometry" or choice["geometry_better"]) else None
            choice["used"] = sur.geometry is not None
    if hasattr(sur.model, "landmarks"):
        sur.metadata["fold_shape"] = choose_fold_shape(sur, dm)
    sur.metadata["calibration"] = calibrate(sur, dm)  # (with d* and TP(s) as they will be predicted)
    sur.save(out)
    info = {"train_seconds": round(time.perf_counter() - t0, 1), "member_test": member_tests,
            "member_checkpoints": ckpts}
    return Surrogate.load(out), dm, info  # what was saved


GEOMETRY_TARGETS = ("tp_nm", "min_spacing_nm", "fh_transducer_nm", "pitch_urad", "roll_urad")


def spacing_geometry(dm: EquilibriumDataModule, rows: np.ndarray | None = None, warn: bool = True):
    """The :class:`~surrogate.geometry.SpacingGeometry` of the DataModule's slider, its
    candidates chosen at the attitudes of the points ``rows`` (a mask; default: every design
    but the test designs, for d* from the predicted attitude: the targets must have it).
    None, with a warning (``warn``), when the attitude is missing or the slider cannot be
    loaded: then d* is the network's."""
    from surrogate.geometry import SCALE_PARAMETER, SpacingGeometry

    missing = [t for t in GEOMETRY_TARGETS if t not in (dm.targets if rows is None else dm.columns)]
    if missing:
        if warn:
            warnings.warn(f"d* from the network: the targets lack {missing} for d* from the attitude", stacklevel=2)
        return None
    space = dm.meta.get("design_space")
    cols = dm.columns
    keep = ~dm.masks["test"] if rows is None else rows
    names = [*GEOMETRY_TARGETS, SCALE_PARAMETER]
    try:
        return SpacingGeometry.build(space, {k: cols[k][keep] for k in names if k in cols})
    except (OSError, ValueError, KeyError, TypeError) as exc:  # the slider's files gone, an old dataset
        if warn:
            warnings.warn(f"d* from the network: the slider's surface could not be built "
                          f"({type(exc).__name__}: {exc})", stacklevel=2)
        return None


def geometry_choice(sur: Surrogate, dm: EquilibriumDataModule, geo) -> dict:
    """Each member's d* error on its own validation designs (which it did not train on),
    at the dataset's flying points where the geometry acts (s below the blend's end), with
    the network's own d* and with d* from the attitude through ``geo``: {"points",
    "network_mae_nm", "geometry_mae_nm", "geometry_better"}.  (femto-six, skewed disk: the
    geometry is better; femto-small, unskewed, whose minimum never leaves the protrusion:
    the network.)"""
    from surrogate.predict import GEOMETRY_BLEND

    cols = dm.columns
    err = {"network": [], "geometry": []}
    keep = sur.geometry
    try:
        for k, val in enumerate(sur.metadata["val_designs_by_member"]):
            m = (np.isin(cols["design_id"], val) & (cols["branch_contact"] < 0.5)
                 & (cols["branch_frac"] < GEOMETRY_BLEND[1]))
            if not m.any():
                continue
            design = torch.as_tensor(np.stack([cols[c][m] for c in sur.design_parameters], 1), dtype=torch.float32)
            s = torch.as_tensor(cols["branch_frac"][m], dtype=torch.float32)
            i = sur.targets.index("min_spacing_nm")
            for name, g in (("network", None), ("geometry", geo)):
                sur.geometry = g
                y = sur.member_points(design, 0, s).numpy().astype(np.float64)
                err[name].append(np.abs(y[k, :, i] - cols["min_spacing_nm"][m]))
    finally:
        sur.geometry = keep
    e = {k: np.concatenate(v) if v else np.zeros(0) for k, v in err.items()}
    out = {"points": int(len(e["network"])),
           **{f"{k}_mae_nm": float(v.mean()) if len(v) else math.nan for k, v in e.items()}}
    out["geometry_better"] = bool(len(e["network"]) and out["geometry_mae_nm"] < out["network_mae_nm"])
    return out


COVERAGE = 0.95  # the calibrated 2 std cover this fraction of the members' held-out errors


def member_val_designs(dm: EquilibriumDataModule, k: int) -> np.ndarray:
    """The validation designs of ensemble member ``k`` (``--data.val_seed=k``): of the main
    dataset and of its boundaries dataset, if any."""
    from surrogate.data import split_designs

    hp, lm = dm.hparams, dm.landmark_columns
    main_ids = np.unique(dm.columns["design_id"])
    extra_ids = np.setdiff1d(lm["design_id"], main_ids)
    val = split_designs(main_ids, hp.val_fraction, hp.test_fraction, hp.seed, k)["val"]
    if len(extra_ids):
        val = np.concatenate([val, split_designs(extra_ids, hp.val_fraction, hp.test_fraction, hp.seed, k)["val"]])
    return val


def choose_landmark_residuals(members: list, dm: EquilibriumDataModule) -> dict:
    """Keep each member's learned landmark residual (the landmark head's MLP,
    :data:`~surrogate.landmarks.LANDMARK_RESIDUAL`) only for the landmarks where it lowers
    the mean absolute error on the member's own validation designs (in the fitted space:
    log TP, d*); elsewhere the member's landmark is its baseline alone (its
    ``landmark_residual`` flag is cleared, in place).  The MLP learns the residual by least
    squares, where the baseline's robust fit set a few designs of another regime aside: on
    femto-six the S-curve ends pulled the end TP's MLP off (held out, baseline alone 0.19 nm,
    with the MLP 0.32).  Returns {landmark: [kept, per member]} for the residual landmarks."""
    from surrogate.landmarks import design_features, landmark_transform

    lm = dm.landmark_columns
    out = {}
    for k, m in enumerate(members):
        rows = np.isin(lm["design_id"], member_val_designs(dm, k))
        d = np.stack([lm[c][rows] for c in m.design_inputs], 1)
        target = torch.as_tensor(landmark_transform(np.stack([lm[c][rows] for c in m.landmark_names], 1),
                                                    m.landmark_names, m.fold_law),
                                 dtype=torch.float32)
        with torch.no_grad():
            zn = (torch.as_tensor(design_features(m.design_inputs, d), dtype=torch.float32) - m.d_mean) / m.d_std
            base = m.landmark_baseline(zn)
            full = base + m.landmark_net(zn) * m.l_res  # (the residual whether or not it is kept yet)
            tn = (target - m.l_mean) / m.l_std
        for j, name in enumerate(m.landmark_names):
            if not bool(m.landmark_residual[j]):
                continue
            ok = torch.isfinite(tn[:, j])
            err_full, err_base = ((v[ok, j] - tn[ok, j]).abs().mean() for v in (full, base))
            keep = bool(ok.any()) and bool(err_full < err_base)
            m.landmark_residual[j] = keep
            out.setdefault(name, []).append(keep)
    return out


FOLD_SHAPE_WINDOW = 0.1  # the flying states within this of the fold (in branch_frac) score a fold shape


def fold_shape_scores(sur: Surrogate, dm: EquilibriumDataModule, shapes=FOLD_SHAPE_CANDIDATES) -> list[dict]:
    """Each fold shape (:data:`~surrogate.landmarks.FOLD_SHAPE_CANDIDATES`) scored by the
    members, each alone on its own validation designs, at the dataset's flying states within
    :data:`FOLD_SHAPE_WINDOW` of the fold (TP >= 0) through the TP inversion (as
    :func:`evaluate` queries them): [{"shape", "states", "found", "stability_misses",
    "inverted_mae_min_spacing_nm"}] in the order of ``shapes``."""
    cols = dm.columns
    near = ((cols["branch_contact"] < 0.5) & (np.abs(cols["branch_frac"] - 0.5) <= FOLD_SHAPE_WINDOW)
            & (cols["tp_nm"] >= 0))
    tally = [{"shape": dict(sh), "states": 0, "found": 0, "stability_misses": 0, "err": 0.0} for sh in shapes]
    for k, m in enumerate(sur.members):
        rows = np.flatnonzero(near & np.isin(cols["design_id"], member_val_designs(dm, k)))
        if not len(rows):
            continue
        one = Surrogate.from_members([m], dict(sur.metadata))
        one.geometry = sur.geometry
        for t, sh in zip(tally, shapes):
            one.metadata["fold_shape"] = {"used": dict(sh)}
            found, right, err = _inverted_states(one, cols, rows)
            t["states"] += len(rows)
            t["found"] += int(found.sum())
            t["stability_misses"] += int((~right & found).sum())
            t["err"] += float(err[found].sum())
    for t in tally:
        t["inverted_mae_min_spacing_nm"] = t.pop("err") / t["found"] if t["found"] else math.nan
    return tally


def choose_fold_shape(sur: Surrogate, dm: EquilibriumDataModule) -> dict:
    """The fold shape (:func:`surrogate.landmarks.pin_curves`) that gets the most of the
    members' validation states near the fold right (:func:`fold_shape_scores`: the fewest
    states missed or of the wrong stability; then the lower d* error; then the earlier
    candidate, the additive correction first).  Returns {"used", "scores"} (the model's
    ``fold_shape`` metadata; without validation states near a fold: the default).
    (femto-six: the network's TP(s) dips either side of its fold and the additive correction
    leaves two spurious maxima there; blending over 0.02 takes the members' states missed or
    wrong from 483 to 450 of 6,595 -- of the wrong stability 223 to 7 -- and their d* error
    from 0.033 to 0.020 nm.  femto-small: a tie, broken by d*, 0.0166 -> 0.0161 nm.)"""
    scores = fold_shape_scores(sur, dm)
    usable = [t for t in scores if t["found"]]
    best = min(usable, key=lambda t: (t["states"] - t["found"] + t["stability_misses"],
                                      t["inverted_mae_min_spacing_nm"]), default=None)
    return {"used": best["shape"] if best else dict(DEFAULT_FOLD_SHAPE), "scores": scores}


def calibrate(sur: Surrogate, dm: EquilibriumDataModule, coverage: float = COVERAGE) -> dict:
    """The error the ensemble's spread does not see, per output, from held-out residuals.

    Member k validates on designs it did not train on (``--data.val_seed=k``); on those, its
    error r and the ensemble's spread s give the extra sigma c of the output: the smallest c
    with |r| <= 2 sqrt(s^2 + c^2) for ``coverage`` of the residuals (a split-conformal
    quantile).  Outputs: every target at the dataset's points, and each boundary's TP and
    d* (main and boundaries datasets).  The test designs are not used: their coverage is
    the check (:func:`evaluate`).  A single member's error is at least the ensemble mean's,
    so the calibration errs on the wide side.  Returns {"coverage", "residuals", "sigma"}."""
    cols, lm = dm.columns, dm.landmark_columns
    members = len(sur.metadata.get("val_designs_by_member") or []) or 1
    res = {}

    def add(name, r, sd):
        ok = np.isfinite(r) & np.isfinite(sd)
        a, b = res.setdefault(name, ([], []))
        a.append(r[ok])
        b.append(sd[ok])

    for k in range(members):
        val = member_val_designs(dm, k)
        m = np.isin(cols["design_id"], val)
        design = torch.as_tensor(np.stack([cols[c][m] for c in sur.design_parameters], 1), dtype=torch.float32)
        br, s = cols["branch_contact"][m].astype(int), torch.as_tensor(cols["branch_frac"][m], dtype=torch.float32)
        for b in np.unique(br):
            sel = np.flatnonzero(br == b)
            y = sur.member_points(design[sel], int(b), s[sel]).numpy().astype(np.float64)  # (K, n, T)
            for i, t in enumerate(sur.targets):
                add(t, y[k, :, i] - cols[t][m][sel], y[..., i].std(0))
        if hasattr(sur.model, "landmarks"):
            ml = np.isin(lm["design_id"], val)
            d = torch.as_tensor(np.stack([lm[c][ml] for c in sur.design_parameters], 1), dtype=torch.float32)
            for name, v in sur.member_boundaries(d).items():
                v = v.numpy().astype(np.float64)
                add(name, v[k] - lm[name][ml], v.std(0))
    sigma, counts = {}, {}
    for name, (r, sd) in res.items():
        r, sd = np.concatenate(r), np.concatenate(sd)
        counts[name] = int(len(r))
        if len(r):
            q = np.maximum((r / 2) ** 2 - sd ** 2, 0.0)
            sigma[name] = float(np.sqrt(np.quantile(q, coverage, method="higher")))
    return {"coverage": coverage, "residuals": counts, "sigma": sigma}


def coverage_2std(err, std) -> float:
    """The fraction of finite errors within two std."""
    ok = np.isfinite(err) & np.isfinite(std)
    return float(np.mean(np.abs(err[ok]) <= 2 * std[ok])) if ok.any() else float("nan")


def _load_member_checkpoint(out: Path, ckpt) -> SurrogateMLP:
    """A member's checkpoint named in its ``done.json``: it must lie inside the run folder
    ``out`` and is read weights-only (:func:`surrogate.store.load_checkpoint`)."""
    path = Path(ckpt)
    if not path.resolve().is_relative_to(out.resolve()):
        raise ModelFileError(f"{path}: member checkpoint refused: it lies outside the run folder {out}")
    return load_checkpoint(path)


def train_ensemble(config: str = DEFAULT_CONFIG, members: int = 5, out: str = "runs/surrogate",
                   extra_args: tuple = (), plots: int = 4, verify_designs: int = 5, workers: int | None = None,
                   geometry: str | bool = "auto") -> dict:
    """The main job: :func:`fit_ensemble`, then the held-out metrics (:func:`evaluate`),
    the solver's verification of up to ``verify_designs`` held-out designs (stored in
    ``out/verify/``, reused by a rerun) and ``out/report`` (metrics.json, plots); returns
    the metrics."""
    t0 = time.perf_counter()
    out = Path(out)
    sur, dm, info = fit_ensemble(config, members, out, extra_args, geometry=geometry)
    if not len(dm.splits["test"]):
        raise ValueError("the main job reports on held-out designs: test_fraction must be > 0")
    metrics = evaluate(sur, dm)
    metrics.update(members=members, **info)
    metrics["landmark_kinks"] = kink_summary(sur.members)
    metrics["landmark_baselines"] = baseline_summary(sur.members)
    metrics["min_spacing_source"] = {"source": "geometry" if sur.geometry is not None else "network",
                                     "choice": sur.metadata.get("min_spacing_choice"),
                                     **(sur.geometry.info if sur.geometry is not None else {})}
    metrics["fold_shape"] = sur.metadata.get("fold_shape") or {"used": sur.fold_shape}
    ver = None
    if verify_designs:
        ids = dm.splits["test"][:verify_designs]
        t1 = time.perf_counter()
        ver = verify(sur, _design_table(dm, ids), workers=workers, out_dir=out / "verify")
        metrics["verification"] = verification_metrics(ver, dm, ids, sur, time.perf_counter() - t1)
    report = out / "report"
    report.mkdir(parents=True, exist_ok=True)
    metrics["plots"] = plot_designs(sur, dm, report, n=plots, verification=ver)
    metrics["total_seconds"] = round(time.perf_counter() - t0, 1)
    metrics["targets_met"] = {
        "min_spacing_mae_le_0.05nm": metrics["test"]["mae_min_spacing_nm"] <= 0.05,
        "stability_accuracy_ge_0.98": metrics["test"]["stability_accuracy"] >= 0.98,
        "onset_tp_error_le_0.1nm": metrics["boundaries"]["onset_tp_abs_error_mean_nm"] <= 0.1,
        "predictions_per_s_ge_1e5": metrics["speed"]["sweep_predictions_per_s"] >= 1e5,
    }
    if ver is not None:
        metrics["targets_met"]["verified_onset_at_solver_precision"] = (
            metrics["verification"]["verified_vs_dataset_onset_tp_max_nm"] <= 2 * SOLVER_TOL_NM)
    atomic_write_text(report / "metrics.json", json.dumps(metrics, indent=2))
    return metrics


def kink_summary(members) -> dict:
    """Where the members' landmark baselines have a kink (:meth:`MemberBase.baseline_kinks`):
    {landmark: {"parameter": name, "at": [value per member that has one], "members": count}}
    (a landmark whose members put it along different parameters lists the most common)."""
    per = [m.baseline_kinks() for m in members]
    out = {}
    for name in dict.fromkeys(k for kinks in per for k in kinks):
        params = [kinks[name][0] for kinks in per if name in kinks]
        p = max(set(params), key=params.count)
        at = [kinks[name][1] for kinks in per if name in kinks and kinks[name][0] == p]
        out[name] = {"parameter": p, "at": at, "members": len(at)}
    return out


def baseline_summary(members) -> dict:
    """How the members' landmark heads are made, per landmark: {"fits": {fit: members} (the
    baseline's choice, :func:`~surrogate.landmarks.landmark_baseline`'s ``l_fit`` without the
    kink's place), "residual": members that keep the learned residual
    (:func:`choose_landmark_residuals`), or None for a landmark without one}."""
    out = {}
    for m in members:
        fits = m.hparams["normalization"].get("l_fit") or ["none"] * len(m.landmark_names)
        for j, name in enumerate(m.landmark_names):
            rec = out.setdefault(name, {"fits": {}, "residual": None})
            kind = fits[j].split(":")[0]
            rec["fits"][kind] = rec["fits"].get(kind, 0) + 1
            if name in LANDMARK_RESIDUAL:
                rec["residual"] = (rec["residual"] or 0) + int(bool(m.landmark_residual[j]))
    return out


def verification_metrics(ver, dm: EquilibriumDataModule, ids, sur: Surrogate, seconds: float) -> dict:
    """The verification's summary, its agreement with the dataset's full traces of the same
    designs (the reference: both are the solver, the dataset tracing every branch), and the
    cost against those full traces."""
    bd, cols = dm.boundaries, dm.columns
    diffs, full = {"onset": [], "end": []}, []
    for row, i in zip(ver.rows, ids):
        for which, kind in (("onset", "flying"), ("end", "contact_down")):
            r = first_loss_row(bd, i, kind)
            diffs[which].append(abs(row[f"{which}_tp_nm"] - bd["tp_nm"][r]) if r is not None else np.nan)
        full.append(int((cols["design_id"] == i).sum()))
    s = dict(ver.summary)
    for which in ("onset", "end"):
        s[f"verified_vs_dataset_{which}_tp_max_nm"] = float(np.nanmax(diffs[which]))
    s["full_trace_equilibria_per_design"] = float(np.mean(full))
    s["equilibria_saved_fraction"] = 1 - s["solver_equilibria_per_design"] / s["full_trace_equilibria_per_design"]
    t = min(_timed(lambda: sur.boundaries(_design_table(dm, ids))) for _ in range(3))
    s["surrogate_seconds_per_design"] = t / len(ids)
    s["verify_wall_seconds"] = round(seconds, 1)
    s["rows"] = [{k: v for k, v in r.items() if k != "pieces"} for r in ver.rows]
    return s


def _metadata(dm: EquilibriumDataModule, config: str, ckpts: list) -> dict:
    from physics.dataset import PARAMETERS

    cols = dm.columns
    fixed = {}
    for p in PARAMETERS:
        if p != "tp_nm" and p not in dm.inputs and p in cols and np.ptp(cols[p]) == 0:
            fixed[p] = float(cols[p][0])
    space = dm.meta.get("design_space", {}).get("parameters", {})
    return {"dataset": str(dm.path), "boundary_data": dm.hparams.boundary_data, "config": config,
            "tp_range": space.get("tp_nm"),
            "design_space": {k: v for k, v in space.items() if k != "tp_nm"}, "fixed_parameters": fixed,
            "splits": {"test": dm.splits["test"].tolist()}, "branch_coordinate": (
                "branch_frac: arclength fraction along the flying branch (0 at TP=0) or along the whole contact "
                "branch (0 at the low-TP end of contact_down, 1 at the top of contact_up)"),
            "source_checkpoints": ckpts, "solver_space": dm.meta.get("design_space")}


def _design_table(dm, ids) -> dict:
    cols = dm.columns
    first = [np.flatnonzero(cols["design_id"] == i)[0] for i in ids]
    return {p: cols[p][first] for p in dm.inputs if p not in BRANCH_COORDINATES}


STATE_MATCH_TOL = 0.1  # in branch_frac: a predicted state this close to a dataset point is that point's


def evaluate(sur: Surrogate, dm: EquilibriumDataModule, split: str = "test") -> dict:
    """Held-out metrics: pointwise errors at the dataset's branch positions, the same
    through the TP inversion (what a user querying a design at a TP gets), stability
    accuracy both ways, boundaries, speed."""
    cols, m = dm.columns, dm.masks[split]
    design = np.stack([cols[c][m] for c in sur.design_parameters], 1)
    br = cols["branch_contact"][m].astype(int)
    at = sur.evaluate_points(design, br, cols["branch_frac"][m])
    res = {"designs": dm.splits[split].tolist(), "points": int(m.sum())}
    for t in sur.targets:
        err = np.abs(at[t] - cols[t][m])
        res[f"mae_{t}"] = float(err.mean())
        res[f"max_abs_error_{t}"] = float(err.max())
        res[f"within_2std_{t}"] = coverage_2std(err, at[f"{t}_std"])
    stable = cols["stable"][m].astype(bool)
    res["stability_accuracy"] = float(((at["p_stable"] >= 0.5) == stable).mean())
    ds_err = np.abs(at["min_spacing_nm"] - cols["min_spacing_nm"][m])
    for kind in ("flying", "contact_up", "contact_down"):
        k = cols["branch_kind"][m] == kind
        res[f"mae_min_spacing_nm_{kind}"] = float(ds_err[k].mean())
    # through the TP inversion: of the predicted states at the point's TP on its branch,
    # the one nearest its position, if within STATE_MATCH_TOL of it (a state the surrogate does not
    # find counts as missed -- not as the error of another state on the same branch at that
    # TP, e.g. the flying branch's start for a point on its unstable tail).  Over the solver
    # states a user can ask about: those at TP >= 0 (the unstable tail can dip below 0).
    q = cols["tp_nm"][m] >= 0
    found, right, ds_err = _inverted_states(sur, cols, np.flatnonzero(m)[q])
    res["inverted_points"] = int(q.sum())  # (the held-out solver states at TP < 0 are not queried)
    res["inverted_found_fraction"] = float(found.mean())
    res["inverted_mae_min_spacing_nm"] = float(ds_err[found].mean())
    res["inverted_stability_accuracy"] = float(right[found].mean())
    # the same over the states farther from both of their design's boundaries than the traces
    # locate a boundary (SOLVER_TOL_NM: they bisect each change of stability to within it; the states they
    # leave on both sides of one are nearer, a toss-up for a boundary predicted that far off)
    tp_q, ids_q = cols["tp_nm"][m][q], cols["design_id"][m][q]
    near = np.zeros(len(tp_q), bool)
    for c in ("onset_tp_nm", "end_tp_nm"):
        near |= np.abs(tp_q - _landmark_of(dm.landmark_columns, c, ids_q)) <= SOLVER_TOL_NM
    far = found & ~near
    res["inverted_stability_accuracy_beyond_boundary_tol"] = float(right[far].mean()) if far.any() else math.nan
    res["inverted_points_within_boundary_tol"] = int((found & near).sum())
    res.update(_stable_state_errors(sur, dm, m))
    res.update(_uniform_tp_stability(sur, cols, m))
    out = {split: res, "boundaries": boundary_errors(sur, dm, split), "speed": speed(sur)}
    if dm.boundary_splits is not None and len(dm.boundary_splits[split]):
        out["boundary_data"] = boundary_data_errors(sur, dm, split)
    return out


def _landmark_of(lm: dict, name: str, ids) -> np.ndarray:
    """The landmark ``name`` of each design of ``ids`` from the landmark table ``lm`` (NaN
    where the table has none for it)."""
    value = dict(zip(lm["design_id"].tolist(), np.asarray(lm[name], float).tolist()))
    return np.array([value.get(int(i), np.nan) for i in ids], float)


def _inverted_states(sur: Surrogate, cols: dict, rows: np.ndarray):
    """The dataset's states ``rows`` through the TP inversion: of the predicted states at a
    state's TP on its branch, the one nearest its position, if within
    :data:`STATE_MATCH_TOL` of it.  Returns (found, stability right, |d* error|), each
    (len(rows),) (the last two meaningful where found)."""
    st = sur.predict({c: cols[c][rows] for c in sur.design_parameters}, cols["tp_nm"][rows])
    ds = np.abs(st["s"] - cols["branch_frac"][rows][:, None])
    cand = np.where((st["branch"] == cols["branch_contact"][rows].astype(int)[:, None]) & (ds <= STATE_MATCH_TOL),
                    ds, np.inf)
    j = cand.argmin(1)
    pick = lambda k: st[k][np.arange(len(j)), j]  # noqa: E731
    right = (pick("p_stable") >= 0.5) == cols["stable"][rows].astype(bool)
    return np.isfinite(cand.min(1)), right, np.abs(pick("min_spacing_nm") - cols["min_spacing_nm"][rows])


def _stable_state_errors(sur: Surrogate, dm: EquilibriumDataModule, m: np.ndarray) -> dict:
    """The state a user gets at a TP (:meth:`Surrogate.stable_state`: flying up to the onset,
    then in contact) against the solver's stable state there, at every held-out stable
    point that is that state (flying below the design's onset, contact above it).  Also
    the error on the points where the predicted branch is the solver's
    (``..._same_branch``), and how far from the design's onset in TP the farthest point
    on the other branch lies (``stable_state_other_branch_max_tp_from_onset_nm``: an onset
    predicted that far off puts the state between the two on the other branch)."""
    cols = dm.columns
    on = _landmark_of(dm.landmark_columns, "onset_tp_nm", cols["design_id"][m])
    on = np.where(np.isfinite(on), on, np.inf)  # no onset in the range: flying throughout
    tp, contact = cols["tp_nm"][m], cols["branch_contact"][m] > 0.5
    sel = cols["stable"][m].astype(bool) & (tp >= 0) & np.where(contact, tp > on, tp < on)
    if not sel.any():
        return {}
    st = sur.stable_state({c: cols[c][m][sel] for c in sur.design_parameters}, tp[sel])
    err = np.abs(st["min_spacing_nm"] - cols["min_spacing_nm"][m][sel])
    same = st["branch"] == contact[sel].astype(int)
    far = np.abs(tp[sel] - on[sel])[~same & np.isfinite(on[sel])]
    return {"stable_state_points": int(sel.sum()), "stable_state_branch_agreement": float(same.mean()),
            "stable_state_mae_min_spacing_nm": float(np.nanmean(err)),
            "stable_state_max_abs_error_min_spacing_nm": float(np.nanmax(err)),
            "stable_state_mae_min_spacing_nm_same_branch": float(np.nanmean(err[same])) if same.any() else np.nan,
            "stable_state_max_abs_error_min_spacing_nm_same_branch":
                float(np.nanmax(err[same])) if same.any() else np.nan,
            "stable_state_other_branch_max_tp_from_onset_nm": float(far.max()) if len(far) else 0.0,
            "stable_state_missing": int(np.isnan(err).sum()),
            **_uniform_stable_state_errors(sur, cols, m, sel, on, contact, spacing_geometry(dm, m, warn=False))}


UNIFORM_TP_POINTS = 101


def _uniform_tp_stability(sur: Surrogate, cols: dict, m: np.ndarray) -> dict:
    """Stability as a user reads it at a TP: at :data:`UNIFORM_TP_POINTS` evenly spaced TPs
    per held-out design (0 to its highest traced TP), whether the surrogate has a stable
    flying state, and a stable contact state, where the solver does (a stable state of that
    kind between two consecutive stable states of one traced branch).  Unlike the accuracy
    at the data's states, which crowd at the boundaries where the traces bisect, this counts
    each TP once: an onset or end off by dTP costs dTP / (the TP range)."""
    rows, grid, truth = [], [], {"flying": [], "contact": []}
    for d in np.unique(cols["design_id"][m]):
        k = np.flatnonzero(m & (cols["design_id"] == d) & (cols["tp_nm"] >= 0))
        if not len(k):
            continue
        tp = np.linspace(0.0, float(cols["tp_nm"][k].max()), UNIFORM_TP_POINTS)
        covered = {"flying": np.zeros(len(tp), bool), "contact": np.zeros(len(tp), bool)}
        for b in np.unique(cols["branch_id"][k]):
            kb = k[cols["branch_id"][k] == b]
            kb = kb[np.argsort(cols["branch_frac"][kb])]
            st = cols["stable"][kb].astype(bool)
            both = np.flatnonzero(st[:-1] & st[1:])  # stable between these two states
            lo = np.minimum(cols["tp_nm"][kb][both], cols["tp_nm"][kb][both + 1])
            hi = np.maximum(cols["tp_nm"][kb][both], cols["tp_nm"][kb][both + 1])
            kind = "contact" if cols["branch_contact"][kb[0]] > 0.5 else "flying"
            covered[kind] |= np.any((tp[:, None] >= lo) & (tp[:, None] <= hi), 1)
        rows.append(np.full(len(tp), k[0]))
        grid.append(tp)
        for kind in truth:
            truth[kind].append(covered[kind])
    if not rows:
        return {}
    rows, grid = np.concatenate(rows), np.concatenate(grid)
    pred = sur.predict({c: cols[c][rows] for c in sur.design_parameters}, grid)  # every design at once
    stable = pred["p_stable"] >= 0.5
    n = len(grid)
    right = {kind: int((np.any((pred["branch"] == b) & stable, 1) == np.concatenate(truth[kind])).sum())
             for kind, b in (("flying", 0), ("contact", 1))}
    return {"uniform_tp_points": n, "uniform_tp_flying_stability_accuracy": right["flying"] / n,
            "uniform_tp_contact_stability_accuracy": right["contact"] / n,
            "uniform_tp_stability_accuracy": (right["flying"] + right["contact"]) / (2 * n)}


def interpolated_min_spacing(tp_query, tp, ds, attitude=None) -> np.ndarray:
    """d* of a solver branch at ``tp_query`` from its states at ``tp`` (increasing) with d*
    ``ds``: linear in TP, or with ``attitude`` = (geometry, width scale, fh, pitch, roll at
    ``tp``), the attitude interpolated linearly and d* the minimum over the slider's surface
    there (:meth:`~surrogate.geometry.SpacingGeometry.min_spacing_np`), which keeps the kinks
    of d*(TP) where its place moves."""
    if attitude is None:
        return np.interp(tp_query, tp, ds)
    geo, scale, *att = attitude
    return geo.min_spacing_np(np.full(len(tp_query), scale), tp_query, *(np.interp(tp_query, tp, a) for a in att))


def _uniform_stable_state_errors(sur: Surrogate, cols: dict, m: np.ndarray, sel: np.ndarray, on: np.ndarray,
                                 contact: np.ndarray, geo=None, n: int = UNIFORM_TP_POINTS) -> dict:
    """The stable state's d* error at ``n`` evenly spaced TPs per design, from 0 to its last
    stable solver state (``stable_state_uniform_tp_*``): the "at any TP" a user asks about.
    The continuation crowds its points near the folds (where d* is steep in TP, and where an
    onset predicted a little off puts a point on the other branch), so the pointwise mean
    weighs those more.  The solver's state at a grid TP is interpolated linearly between its
    stable points on that TP's branch (flying below the onset, contact above); a TP that
    neither covers is skipped.  With the slider's spacing geometry ``geo`` (its candidates
    chosen at these states' attitudes) the attitude -- fh, pitch and roll, smooth in TP -- is
    interpolated and d* is the minimum over the surface there: d* itself has a kink where
    its place moves (a trailing-edge corner of the skewed slider -> the protrusion), which
    the trace's points, ~1 nm of TP apart at low TP, straddle: femto-six's design 39 at TP =
    2 nm, solver 7.092 nm, d* interpolated 6.881, from the attitude 7.091.  The reference's
    error at the trace's own points is ``stable_state_uniform_tp_reference_check_nm``."""
    ids, tp, ds = cols["design_id"][m][sel], cols["tp_nm"][m][sel], cols["min_spacing_nm"][m][sel]
    br, onset = contact[sel], on[sel]
    if geo is not None:
        att = {t: cols[t][m][sel] for t in ("fh_transducer_nm", "pitch_urad", "roll_urad")}
        scale = geo.scale_of(sur.design_parameters, torch.as_tensor(
            np.stack([cols[c][m][sel] for c in sur.design_parameters], 1))).numpy()
        check = float(np.max(np.abs(geo.min_spacing_np(scale, tp, *att.values()) - ds)))
    rows, grid, ref, ref_br = [], [], [], []
    for d in np.unique(ids):
        k = np.flatnonzero(ids == d)
        t = np.linspace(0.0, tp[k].max(), n)
        for b, side in ((False, t < onset[k[0]]), (True, t > onset[k[0]])):
            kb = k[br[k] == b]
            if len(kb) < 2:
                continue
            kb = kb[np.argsort(tp[kb])]
            g = t[side & (t >= tp[kb[0]]) & (t <= tp[kb[-1]])]
            rows.append(np.full(len(g), kb[0]))
            grid.append(g)
            ref.append(interpolated_min_spacing(g, tp[kb], ds[kb], None if geo is None else (
                geo, scale[kb[0]], *(a[kb] for a in att.values()))))
            ref_br.append(np.full(len(g), int(b)))
    if not rows:
        return {}
    rows, grid, ref, ref_br = map(np.concatenate, (rows, grid, ref, ref_br))
    st = sur.stable_state({c: cols[c][m][sel][rows] for c in sur.design_parameters}, grid)
    err = np.abs(st["min_spacing_nm"] - ref)
    same = st["branch"] == ref_br
    return {"stable_state_uniform_tp_points": int(len(grid)),
            "stable_state_uniform_tp_reference": "d* interpolated" if geo is None else "attitude interpolated",
            "stable_state_uniform_tp_reference_check_nm": None if geo is None else check,
            "stable_state_uniform_tp_mae_min_spacing_nm": float(np.nanmean(err)),
            "stable_state_uniform_tp_max_abs_error_min_spacing_nm": float(np.nanmax(err)),
            "stable_state_uniform_tp_max_abs_error_min_spacing_nm_same_branch":
                float(np.nanmax(err[same])) if same.any() else np.nan,
            "stable_state_uniform_tp_branch_agreement": float(same.mean())}


def boundary_errors(sur: Surrogate, dm: EquilibriumDataModule, split: str = "test") -> dict:
    ids = dm.splits[split]
    b = sur.boundaries(_design_table(dm, ids), fold=True)
    bd = dm.boundaries
    res = {}
    for which, kind in (("onset", "flying"), ("end", "contact_down")):
        ref_tp, ref_ds = [], []
        for i in ids:
            r = first_loss_row(bd, i, kind)
            ref_tp.append(bd["tp_nm"][r] if r is not None else np.nan)
            ref_ds.append(bd["min_spacing_nm"][r] if r is not None else np.nan)
        res.update(_error_stats(which, b, np.array(ref_tp), np.array(ref_ds)))
        res[f"{which}_per_design"] = [
            {"design_id": int(i), "dataset_tp_nm": float(t), "predicted_tp_nm": float(pt),
             "predicted_tp_std_nm": float(ps), "dataset_min_spacing_nm": float(d),
             "predicted_min_spacing_nm": float(pd)}
            for i, t, pt, ps, d, pd in zip(ids, ref_tp, b[f"{which}_tp_nm"], b[f"{which}_tp_nm_std"], ref_ds,
                                           b[f"{which}_min_spacing_nm"])]
    fold_err = np.abs(b["fold_tp_nm"] - np.array([r["dataset_tp_nm"] for r in res["onset_per_design"]]))
    res["fold_tp_abs_error_mean_nm"] = float(np.nanmean(fold_err))
    return res


def boundary_data_errors(sur: Surrogate, dm: EquilibriumDataModule, split: str = "test") -> dict:
    """The onset and end errors on the held-out designs of the DataModule's boundaries
    dataset (``boundary_data``; its ``split`` designs)."""
    lm = dm.landmark_columns
    sel = np.isin(lm["design_id"], dm.boundary_splits[split])
    b = sur.boundaries({p: lm[p][sel] for p in sur.design_parameters}, fold=True)
    res = {"dataset": dm.hparams.boundary_data, "designs": int(sel.sum())}
    for which in ("onset", "end"):
        res.update(_error_stats(which, b, lm[f"{which}_tp_nm"][sel], lm[f"{which}_min_spacing_nm"][sel]))
    return res


def _error_stats(which: str, pred: dict, ref_tp, ref_ds) -> dict:
    """Mean and max |error| of the predicted ``which`` boundary's TP, mean |error| of its
    d*, and how many designs have it on both sides (NaN: none)."""
    e_tp = np.abs(pred[f"{which}_tp_nm"] - ref_tp)
    e_ds = np.abs(pred[f"{which}_min_spacing_nm"] - ref_ds)
    return {f"{which}_tp_abs_error_mean_nm": float(np.nanmean(e_tp)),
            f"{which}_tp_abs_error_max_nm": float(np.nanmax(e_tp)),
            f"{which}_min_spacing_abs_error_mean_nm": float(np.nanmean(e_ds)),
            f"{which}_found": int(np.isfinite(e_tp).sum()),
            f"{which}_tp_within_2std": coverage_2std(e_tp, pred[f"{which}_tp_nm_std"]),
            f"{which}_min_spacing_within_2std": coverage_2std(e_ds, pred[f"{which}_min_spacing_nm_std"])}


def speed(sur: Surrogate, repeats: int = 3) -> dict:
    """Predictions (one design at one TP: every state, mean and std) per second."""
    rng = np.random.default_rng(0)
    space = sur.metadata.get("design_space", {})

    def designs(n):  # uniform over the design space (0.8 - 1.2 for a parameter it does not list)
        u = rng.random((n, len(sur.design_parameters)))
        lo_hi = [space.get(c, (0.8, 1.2)) for c in sur.design_parameters]
        return {c: lo + (hi - lo) * u[:, i] for i, (c, (lo, hi)) in enumerate(zip(sur.design_parameters, lo_hi))}
    res = {}
    lo, hi = sur.metadata.get("tp_range") or (0.0, 45.0)
    with warnings.catch_warnings():  # (timing only: "up to N equilibria at one TP" on random designs is noise here)
        warnings.simplefilter("ignore")
        # a TP sweep per design: 1000 designs x 100 TPs
        d = {k: v[:, None] for k, v in designs(1000).items()}
        tp = np.linspace(lo, hi, 100)
        sur.predict({k: v[:10] for k, v in d.items()}, tp)  # warm-up
        t = min(_timed(lambda: sur.predict(d, tp)) for _ in range(repeats))
        res["sweep_predictions_per_s"] = round(1000 * 100 / t)
        # one TP per design, every design different
        d1 = designs(5000)
        tp1 = rng.uniform(lo, hi, 5000)
        t = min(_timed(lambda: sur.predict(d1, tp1)) for _ in range(repeats))
        res["unique_design_predictions_per_s"] = round(5000 / t)
        d10k = designs(10000)
        t = min(_timed(lambda: sur.boundaries(d10k)) for _ in range(repeats))
        res["boundaries_designs_per_s"] = round(10000 / t)
    res["threads"] = torch.get_num_threads()
    return res


def _timed(f) -> float:
    t = time.perf_counter()
    f()
    return time.perf_counter() - t


def plot_designs(sur: Surrogate, dm: EquilibriumDataModule, folder: Path, n: int = 4, split: str = "test",
                 verification=None) -> list:
    """PNG per held-out design: dataset (solver) vs predicted d*(TP), solid stable / dashed
    unstable, with the dataset's, the predicted and (``verification`` of the same first
    designs of the split) the verified boundaries and the solver's local traces."""
    cols = dm.columns
    ids = dm.splits[split][:n]
    table = _design_table(dm, ids)
    curves = sur.branch_curves(table, n=400)
    bnd = sur.boundaries(table)
    files = []
    for j, i in enumerate(ids):
        branches = []
        for bid in np.unique(cols["branch_id"][cols["design_id"] == i]):
            s = np.flatnonzero(cols["branch_id"] == bid)
            s = s[np.argsort(cols["point_index"][s])]
            branches.append((cols["tp_nm"][s], cols["min_spacing_nm"][s], cols["stable"][s].astype(bool)))
        row = verification.rows[j] if verification is not None and j < len(verification.rows) else None
        title = f"held-out design {i}: " + ", ".join(f"{k} = {table[k][j]:.3f}" for k in table)
        files.append(curves_figure(folder / f"design_{i:03d}_dstar_vs_tp.png", curves, bnd, j, title, row, branches))
    return files
