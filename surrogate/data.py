"""Torch side of the datasets: a LightningDataModule over a generated dataset folder.

Splits hold out whole *designs* (every branch of a held-out design is held out), so no
point of a sweep has its neighbours in another split, and the test metrics measure what a
user gets on a new design.  Normalization statistics (mean and standard deviation of each
input and continuous target, from the training split only) are part of the module's
``state_dict``, which Lightning stores in every checkpoint, and are exposed as
``normalization`` for the model to keep with its own hyperparameters.

Branch coordinate.  Near lubricant contact the equilibrium is multi-valued in TP (a fold),
so the surrogate learns each branch as a curve in a position ``branch_frac`` in [0, 1]
along it (see :func:`add_branch_frac`); the dataset stores three branches per design,
``flying``, and the solid-contact branch traced from the jump point both ways,
``contact_up`` and ``contact_down``, which ``branch_frac`` joins into one coordinate
(a per-branch arclength fraction would give two contact states the same position).

Landmarks.  Per design, the stability boundaries of the dataset (the onset: the flying
branch's fold; the end: where the contact branch loses stability going down in TP) are
also served as a small table (:func:`surrogate.landmarks.landmark_table`), which the model
learns with its own head: they are what a designer asks for first, and a smooth function of the design.
"""

from __future__ import annotations

from pathlib import Path

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, TensorDataset

from physics.dataset import read_dataset, read_metadata
from surrogate.columns import (  # noqa: F401  (re-exported: the names data users know)
    BRANCH_COORDINATES,
    BRANCH_INPUTS,
    BRANCH_POSITION,
    BRANCHES,
    DEFAULT_INPUTS,
    DEFAULT_TARGETS,
    DERIVED,
)
from surrogate.landmarks import (
    CONTACT_KNOTS,
    FLYING_KNOTS,
    FOLD_LAW_BAND,
    FOLD_LAW_DEFAULT_TERMS,
    check_fold_law,
    design_features,
    landmark_table,
    landmark_transform,
    model_landmarks,
)

# the change of stability is placed at least this fraction of the gap from either point
# around it, so that each point keeps its own side of the landmark
_CHANGE_MARGIN = 0.05


def _change_arclength(arc, tp, stable, bound_tp=None):
    """Arclength of the first change of stability along a branch, strictly between the two
    points around it: linear in TP when the boundary's TP lies between theirs, else (a fold:
    both points lie below its TP, and TP does not say where between them it is; no boundary
    known) half-way; at least :data:`_CHANGE_MARGIN` of the gap from either point.  None if
    the stability does not change.  (Snapped onto a point, as a fold always was before, the
    point sat exactly at the landmark whatever its label: on femto-six the contact branch's
    end, a fold at its low-TP end, fell on the trace's first point, so the end's position
    0.05 went to the first stable point further on and 525 stable points lay below it.)"""
    ch = np.flatnonzero(np.diff(stable.astype(int)))
    if not len(ch):
        return None
    i = ch[0]
    w = 0.5
    lo, hi = sorted((tp[i], tp[i + 1]))
    if bound_tp is not None and lo < hi and lo <= bound_tp <= hi:
        w = float((bound_tp - tp[i]) / (tp[i + 1] - tp[i]))
    w = min(max(w, _CHANGE_MARGIN), 1.0 - _CHANGE_MARGIN)
    return arc[i] + w * (arc[i + 1] - arc[i])


def _warp(a, knots_a, knots_s):
    """Piecewise-linear map of arclengths ``a`` through the landmarks (dropping any that
    are not strictly increasing)."""
    ka, ks = [knots_a[0]], [knots_s[0]]
    for x, s in zip(knots_a[1:], knots_s[1:]):
        if x is not None and x > ka[-1]:
            ka.append(x)
            ks.append(s)
    if len(ka) < 2:
        return np.zeros_like(a)
    if ks[-1] != knots_s[-1]:  # the end landmark was dropped: stretch the last one to 1
        ks[-1] = knots_s[-1]
    return np.interp(a, ka, ks)


def add_branch_frac(pts: dict, bounds: dict | None = None) -> dict:
    """Add ``branch_frac`` to dataset columns from :func:`surrogate.data.load_columns`;
    returns ``pts``.

    ``branch_frac`` is a position along the branch in [0, 1], piecewise linear in the
    arclength between landmarks that sit at the same position for every design: on the
    flying branch TP = 0 (0), the loss of stability at the fold (0.5) and the end of the
    trace (1); on the contact branch (``contact_down`` reversed, then ``contact_up``) its
    low-TP end (0), where it loses stability going down in TP (0.05), the jump point (0.5)
    and its top (1).  Aligning the landmarks makes the curves of different designs alike
    (the fold, where the flying branch turns back and loses stability, is always at 0.5),
    which is what lets a small MLP interpolate between designs.  ``bounds`` (the dataset's
    boundaries) places a change of stability between its two points by its TP; at a fold
    (where TP says nothing of the position) or without it, half-way (:func:`_change_arclength`)."""
    frac = np.zeros(len(pts["tp_nm"]))
    kind, arc, tp, stable = pts["branch_kind"], pts["arclength_nm"], pts["tp_nm"], pts["stable"].astype(bool)

    def bound_tp(bid):
        if bounds is None:
            return None
        r = np.flatnonzero(bounds["branch_id"] == bid)
        return float(bounds["tp_nm"][r[0]]) if len(r) else None

    for d in np.unique(pts["design_id"]):
        of = pts["design_id"] == d
        fly = np.flatnonzero(of & (kind == "flying"))
        if len(fly):
            fly = fly[np.argsort(arc[fly])]
            a = arc[fly]
            fold = _change_arclength(a, tp[fly], stable[fly], bound_tp(pts["branch_id"][fly[0]]))
            frac[fly] = _warp(a, (a[0], fold, a[-1]), FLYING_KNOTS)
        up = np.flatnonzero(of & (kind == "contact_up"))
        down = np.flatnonzero(of & (kind == "contact_down"))
        if not (len(up) or len(down)):
            continue
        down = down[np.argsort(-arc[down])]  # from the low-TP end up to the jump point
        up = up[np.argsort(arc[up])]
        lo = arc[down].max() if len(down) else 0.0
        idx = np.r_[down, up]
        a = np.r_[lo - arc[down], lo + arc[up]]
        bid = pts["branch_id"][down[0]] if len(down) else None
        end = _change_arclength(a, tp[idx], stable[idx], bound_tp(bid) if bid is not None else None)
        frac[idx] = _warp(a, (a[0], end, lo, a[-1]), CONTACT_KNOTS)
    pts["branch_frac"] = frac
    return pts


def _past_the_s(pts: dict) -> np.ndarray:
    """The flying states a trace reached by going round an S-curve onto the contact branch:
    those from where its stability changes a second time (unstable -> stable, at the fold
    that ends the contact branch) on, in a design that has a contact branch, which holds
    those states itself.  (femto-six: 4 of 256 designs, 234 states.  Kept on the flying
    branch they taught the network a stable flying tail, which it gave a neighbouring design:
    43 unstable states of one validation design predicted stable.)"""
    drop = np.zeros(len(pts["tp_nm"]), bool)
    kind, arc, stable = pts["branch_kind"], pts["arclength_nm"], pts["stable"].astype(bool)
    contact = set(pts["design_id"][kind != "flying"].tolist())
    for d in contact:
        fly = np.flatnonzero((pts["design_id"] == d) & (kind == "flying"))
        fly = fly[np.argsort(arc[fly])]
        ch = np.flatnonzero(np.diff(stable[fly].astype(int)))
        if len(ch) >= 2 and stable[fly[0]] and stable[fly[ch[1] + 1]]:
            drop[fly[ch[1] + 1:]] = True
    return drop


def load_columns(path, only_converged: bool = True) -> tuple[dict, dict, dict]:
    """Dataset columns with the derived ones added (numpy), boundaries and metadata.  The
    flying states past an S-curve (:func:`_past_the_s`) are left out."""
    pts, bds, meta = read_dataset(path)
    if only_converged:
        keep = pts["converged"].astype(bool)
        pts = {k: v[keep] for k, v in pts.items()}
    keep = ~_past_the_s(pts)  # (from the converged states' stability only)
    pts = {k: v[keep] for k, v in pts.items()}
    pts["branch_contact"] = np.isin(pts["branch_kind"], ("contact_up", "contact_down")).astype(float)
    frac = np.zeros(len(pts["tp_nm"]))
    for bid in np.unique(pts["branch_id"]):
        sel = pts["branch_id"] == bid
        s = pts["arclength_nm"][sel]
        frac[sel] = s / s.max() if s.max() > 0 else 0.0
    pts["arclength_frac"] = frac
    add_branch_frac(pts, bds)
    return pts, bds, meta


BOUNDARY_ID_OFFSET = 10**9  # a boundaries dataset's design ids in the landmark table: offset past the main's


def boundary_landmarks(path, parameters, main_meta: dict) -> dict:
    """The landmark rows (:func:`surrogate.landmarks.landmark_table`) of a boundaries-mode
    dataset (``python -m physics dataset`` with ``mode: boundaries``: each design's onset,
    end and start, no traced branches) at ``path``, for a surrogate of the dataset whose
    metadata is ``main_meta``: the same slider, grid and TP range, and ``parameters``
    (the main dataset's varied ones) varied or fixed in it; ``ValueError`` naming what
    differs otherwise.  Its design ids are offset by :data:`BOUNDARY_ID_OFFSET`; ``top``
    is NaN (not computed in that mode)."""
    from physics.dataset import DesignSpace, _short  # (a bounded repr for error messages)

    pts, bds, meta = read_dataset(path)
    space = DesignSpace(**meta["design_space"])
    main = DesignSpace(**main_meta["design_space"])
    off = " (boundary_data=None, --data.boundary_data=null: train without it)"
    if space.mode != "boundaries":
        raise ValueError(f"{path}: not a boundaries-mode dataset (its design space's mode is {space.mode!r}){off}")
    for what, a, b in (("slider", meta.get("slider"), main_meta.get("slider")), ("grid", space.grid, main.grid),
                       ("gas", space.gas, main.gas),
                       ("TP range", space.parameters["tp_nm"], main.parameters["tp_nm"])):
        if a != b:
            raise ValueError(f"{path}: its {what} differs from the main dataset's ({_short(a)} vs "
                             f"{_short(b)}): its boundaries are not those of the same designs{off}")
    for k in sorted((set(main.parameters) | set(space.parameters)) - {"tp_nm", *parameters}):
        if space.parameters.get(k) != main.parameters.get(k):  # the main dataset's fixed values are the surrogate's
            raise ValueError(f"{path}: {k} is {space.parameters.get(k, 'the default')!r} there, "
                             f"{main.parameters.get(k, 'the default')!r} in the main dataset{off}")
    missing = [k for k in space.varied if k not in parameters]
    if missing:
        raise ValueError(f"{path}: it varies {missing}, which the surrogate's inputs {list(parameters)} leave "
                         f"out{off}")
    keep = pts["converged"].astype(bool)
    pts = {k: v[keep] for k, v in pts.items()}
    # the start is the flying row with point index 0 (the onset has 1): its branch position
    pts["branch_frac"] = pts["point_index"].astype(float)
    lm = landmark_table(pts, bds, parameters)
    lm["design_id"] = lm["design_id"] + BOUNDARY_ID_OFFSET
    return lm


def _finite_stat(a: np.ndarray, f, default: float) -> list:
    """Column statistic over the finite entries (``default`` for a column with none, and
    a standard deviation never below 1e-6)."""
    out = []
    for col in a.T:
        col = col[np.isfinite(col)]
        v = float(f(col)) if len(col) else default
        out.append(max(v, 1e-6) if f is np.std else v)
    return out


def split_designs(design_ids, val_fraction: float, test_fraction: float, seed: int,
                  val_seed: int | None = None) -> dict[str, np.ndarray]:
    """Seeded split of the unique design ids into train / val / test (each with a positive
    fraction non-empty when there are at least three designs; a zero fraction: empty).
    ``seed`` fixes the test designs; ``val_seed`` (if given) draws the validation designs
    from the rest with another seed, so that ensemble members can hold out different
    validation designs while sharing one test set."""
    ids = np.unique(design_ids)
    rng = np.random.default_rng(seed)
    ids = ids[rng.permutation(len(ids))]
    n = len(ids)
    n_test = max(1, int(round(test_fraction * n))) if n >= 3 and test_fraction > 0 else 0
    n_val = max(1, int(round(val_fraction * n))) if n >= 3 and val_fraction > 0 else 0
    rest = ids[n_test:]
    if val_seed is not None:
        rest = np.sort(rest)
        rest = rest[np.random.default_rng([seed, val_seed]).permutation(len(rest))]
    return {"test": np.sort(ids[:n_test]), "val": np.sort(rest[:n_val]), "train": np.sort(rest[n_val:])}


def design_parameters(meta: dict) -> list[str]:
    """The design parameters a dataset varies (besides TP), from its design space."""
    from physics.dataset import DesignSpace

    space = meta.get("design_space")
    return DesignSpace(**space).varied if space else []


def model_inputs(design: list[str]) -> tuple[str, ...]:
    """The surrogate's inputs for these design parameters: the design, then where on which
    branch."""
    return (*design, *BRANCH_POSITION)


def default_inputs(path) -> tuple[str, ...]:
    """The inputs of a surrogate of the dataset at ``path``: :func:`model_inputs` of the
    design parameters its design space varies (:data:`DEFAULT_INPUTS` if it has no design
    space or there is no dataset there yet)."""
    path = Path(path)
    varied = design_parameters(read_metadata(path)) if (path / "points.parquet").exists() else []
    return model_inputs(varied) if varied else DEFAULT_INPUTS


class EquilibriumDataModule(L.LightningDataModule):
    """Batches (x, y, stable) of normalized inputs, normalized targets and the stability
    label (0/1) from a dataset folder written by ``python -m physics dataset``.
    ``max_designs`` keeps only the first designs (quick trials); ``designs`` only the
    designs with these ids (e.g. the ones an active learner has chosen so far);
    ``val_seed`` draws another set of validation designs (the test designs stay those of
    ``seed``): the ensemble gives each member its own.  The DataModule serves data and
    its statistics (``normalization``); the model fits its own landmark baseline from the
    training designs' landmarks (``train_landmarks``).
    ``inputs``: the model's inputs; by default the design parameters the dataset's design
    space varies, then where on which branch (:func:`model_inputs`).
    ``boundary_data``: a boundaries-mode dataset of the same slider and design space
    (:func:`boundary_landmarks`) whose designs' onsets and ends join the landmark head's
    data, split into train / val / test like the main designs (``boundary_splits``; its
    test designs are a second held-out set of boundaries).
    ``fold_law_terms``, ``fold_law_band``: the fold law's number of terms and the band below
    the onset (a fraction of its TP) it is fitted in and applied in
    (:func:`~surrogate.landmarks.landmark_table`; the model keeps them in its normalization,
    ``fold_law``): two terms within 15 % by default, four over the whole stable flying branch
    (band 1) where d*(TP) is smooth there (femto-small, ``configs/default.yaml``)."""

    def __init__(self, path: str = "datasets/femto-small", inputs=None, targets=DEFAULT_TARGETS,
                 batch_size: int = 256, val_fraction: float = 0.15, test_fraction: float = 0.15, seed: int = 0,
                 num_workers: int = 0, max_designs: int | None = None, designs: list[int] | None = None,
                 val_seed: int | None = None, boundary_data: str | None = None,
                 fold_law_terms: int = FOLD_LAW_DEFAULT_TERMS, fold_law_band: float = FOLD_LAW_BAND):
        super().__init__()
        check_fold_law(fold_law_terms, fold_law_band)  # (a clear error before any data is read)
        # the model's hparams record the inputs and targets (the CLI links them to these)
        self.save_hyperparameters(ignore=["inputs", "targets"])
        self.path = Path(path)
        self.inputs = tuple(default_inputs(path) if inputs is None else inputs)
        self.targets = tuple(targets)
        self.normalization: dict | None = None
        self.splits: dict | None = None
        self.boundary_splits: dict | None = None
        self._data: dict = {}

    def _load(self) -> tuple[dict, dict, dict]:
        """Columns, boundaries and metadata of the dataset (subclasses add columns here)."""
        return load_columns(self.path)

    def setup(self, stage: str | None = None) -> None:
        if self._data:
            return
        pts, bounds, meta = self._load()
        if self.hparams.designs is not None:
            keep = np.isin(pts["design_id"], np.asarray(self.hparams.designs, dtype=np.int64))
            pts = {k: v[keep] for k, v in pts.items()}
        if self.hparams.max_designs:  # a subset of designs, for quick trials
            keep = np.isin(pts["design_id"], np.unique(pts["design_id"])[: self.hparams.max_designs])
            pts = {k: v[keep] for k, v in pts.items()}
        if not len(pts["design_id"]):
            raise ValueError(f"{self.path}: no designs left (designs={self.hparams.designs}, "
                             f"max_designs={self.hparams.max_designs})")
        missing = [c for c in self.inputs + self.targets if c not in pts]
        if missing:
            raise ValueError(f"{self.path}: no column(s) {missing}; available: {sorted(pts)}")
        ignored = [c for c in design_parameters(meta) if c not in self.inputs]
        if ignored:  # a surrogate blind to a varied parameter would average over it silently
            raise ValueError(f"{self.path}: the design space varies {ignored}, which the inputs {list(self.inputs)} "
                             f"leave out; train with --data.inputs=[{','.join(model_inputs(design_parameters(meta)))}]")
        self.meta, self.boundaries = meta, bounds
        hp = self.hparams
        if self.splits is None:
            self.splits = split_designs(pts["design_id"], hp.val_fraction, hp.test_fraction, hp.seed, hp.val_seed)
        x = np.stack([pts[c] for c in self.inputs], 1).astype(np.float64)
        y = np.stack([pts[c] for c in self.targets], 1).astype(np.float64)
        stable = pts["stable"].astype(np.float64)
        masks = {k: np.isin(pts["design_id"], ids) for k, ids in self.splits.items()}
        design = [c for c in self.inputs if c not in BRANCH_COORDINATES]
        lm = landmark_table(pts, bounds, design, hp.fold_law_band, hp.fold_law_terms)
        if hp.boundary_data:
            extra = boundary_landmarks(hp.boundary_data, design, meta)
            if self.boundary_splits is None:
                self.boundary_splits = split_designs(extra["design_id"], hp.val_fraction, hp.test_fraction, hp.seed,
                                                     hp.val_seed)
            lm = {k: np.concatenate([lm[k], extra[k]]) for k in lm}
        lsplits = {k: np.concatenate([v, (self.boundary_splits or {}).get(k, np.zeros(0, np.int64))])
                   for k, v in self.splits.items()}  # the landmark table's designs per split
        dx = (design_features(design, np.stack([lm[c] for c in design], 1)) if design
              else np.zeros((len(lm["design_id"]), 0)))
        names = model_landmarks(hp.fold_law_terms)
        fold_law = {"band": float(hp.fold_law_band), "terms": int(hp.fold_law_terms)}
        ly = landmark_transform(np.stack([lm[c] for c in names], 1), names, fold_law)
        if self.normalization is None:
            tr = masks["train"]
            ltr = np.isin(lm["design_id"], lsplits["train"])
            self.normalization = {
                "inputs": list(self.inputs), "targets": list(self.targets),
                "x_mean": x[tr].mean(0).tolist(), "x_std": np.maximum(x[tr].std(0), 1e-12).tolist(),
                "y_mean": y[tr].mean(0).tolist(), "y_std": np.maximum(y[tr].std(0), 1e-12).tolist(),
                # the landmark head: log design parameters in, transformed landmarks out
                "design_inputs": design, "landmarks": list(names),
                "fold_law": fold_law,
                "d_mean": _finite_stat(dx[ltr], np.mean, 0.0), "d_std": _finite_stat(dx[ltr], np.std, 1.0),
                "l_mean": _finite_stat(ly[ltr], np.mean, 0.0), "l_std": _finite_stat(ly[ltr], np.std, 1.0),
                # a landmark no training design has (no onset in range, no contact_up) is not predicted
                "l_present": np.isfinite(ly[ltr]).any(0).tolist(),
            }
        nz = self.normalization
        xn = (x - np.array(nz["x_mean"])) / np.array(nz["x_std"])
        yn = (y - np.array(nz["y_mean"])) / np.array(nz["y_std"])
        dn = (dx - np.array(nz["d_mean"])) / np.array(nz["d_std"])
        ln = (ly - np.array(nz["l_mean"])) / np.array(nz["l_std"])
        self.columns = pts
        self.masks = masks
        self.landmark_columns = lm
        self.landmarks = {}  # split -> (normalized log design (D, nd), normalized landmarks (D, 8), NaN = none)
        # the training designs' landmarks in float64, from which the model fits its baseline
        # (SurrogateMLP.fit_landmark_baseline)
        tr = np.isin(lm["design_id"], lsplits["train"])
        self.train_landmarks = (dn[tr], ln[tr])
        for k, m in masks.items():
            self._data[k] = TensorDataset(torch.tensor(xn[m], dtype=torch.float32),
                                          torch.tensor(yn[m], dtype=torch.float32),
                                          torch.tensor(stable[m], dtype=torch.float32))
            lk = np.isin(lm["design_id"], lsplits[k])
            self.landmarks[k] = (torch.tensor(dn[lk], dtype=torch.float32), torch.tensor(ln[lk], dtype=torch.float32))

    def _loader(self, split: str, shuffle: bool) -> DataLoader:
        return DataLoader(self._data[split], batch_size=self.hparams.batch_size, shuffle=shuffle,
                          num_workers=self.hparams.num_workers)

    def train_dataloader(self):
        return self._loader("train", True)

    def val_dataloader(self):
        return self._loader("val", False)

    def test_dataloader(self):
        return self._loader("test", False)

    def predict_dataloader(self):
        return self._loader("test", False)

    def state_dict(self) -> dict:
        as_lists = lambda sp: None if sp is None else {k: v.tolist() for k, v in sp.items()}  # noqa: E731
        return {"normalization": self.normalization, "splits": as_lists(self.splits),
                "boundary_splits": as_lists(self.boundary_splits)}

    def load_state_dict(self, state: dict) -> None:
        self.normalization = state.get("normalization")
        sp = state.get("splits")
        self.splits = None if sp is None else {k: np.array(v, dtype=np.int64) for k, v in sp.items()}
        bsp = state.get("boundary_splits")
        self.boundary_splits = None if bsp is None else {k: np.array(v, dtype=np.int64) for k, v in bsp.items()}
