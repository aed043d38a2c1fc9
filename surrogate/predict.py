"""Predictions from a trained surrogate ensemble: every equilibrium at a TP, the stable
state on a rising-TP sweep, and the stability boundaries.

The branch network (:mod:`surrogate.model`) knows each branch as a curve in a position
``s`` in [0, 1] along it (``flying``: TP = 0 through the fold and back; ``contact``: the
whole solid-contact branch, from its low-TP end up to the top of the traced range).  At a
query TP, :meth:`Surrogate.predict` evaluates each branch on a grid in ``s`` (96 and 48
points by default, 160 and 48 with d* from the slider's surface: :data:`N_GRID`), finds
every ``s`` where the ensemble-mean TP(s) crosses the query and interpolates the
ensemble's statistics there (or, with ``refine``, takes regula-falsi steps on the model
itself) -- so a design gets 0 to 4 states at a TP (typically two flying states, stable and
unstable, below the fold, plus the contact state above the contact branch's end, and its
unstable twin just above an end that is a fold), never an average of branches.  States
exist only where a branch was traced (TP in the dataset's range).

Landmarks.  Each member's curves are pinned to its landmark head (the onset at s = 0.5 on
the flying branch: TP, d*, dTP/ds = 0 and P(stable) = 1/2; the end at s = 0.05 on the
contact branch: TP, d*, P(stable) = 1/2), so the fold, the loss of stability and
:meth:`Surrogate.boundaries` coincide, at the head's much more precise values.

d* from the attitude.  A surrogate trained by :func:`surrogate.training.fit_ensemble` carries
its slider's surface (``Surrogate.geometry``, :mod:`surrogate.geometry`): each member's d* is
the minimum spacing over the surface at the member's own TP, fh, pitch and roll -- exact
where the minimum jumps from the protrusion to a trailing-edge corner, which the network's
own d* output rounds off -- before the pins.  ``geometry = None`` gives the network's d*.

Domain.  Inputs must be finite and physical (design parameters > 0, TP >= 0): anything
else is a ValueError naming the value.  Every answer carries ``in_domain`` flags (per
design parameter, and for the query TP) against the training design space and TP range,
and a query outside it raises an :class:`OutOfDomainWarning`: there the numbers are an
extrapolation of the network and its polynomial landmark baseline, which the ensemble's
spread does not measure.

Uncertainty.  ``*_std`` is the standard deviation across ensemble members (population,
ddof = 0) of each member's output *at the state's branch position* (for boundaries, of
the members' landmarks), with the error the members share added in quadrature: a sigma
per output fitted at training so that two std cover 95 % of each member's errors on the
designs it did not train on (:attr:`Surrogate.calibration`).  ``p_stable`` is the mean of
the members' sigmoids.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import warnings
from pathlib import Path

import numpy as np
import torch

from surrogate import store
from surrogate.columns import BRANCH_COORDINATES, BRANCHES
from surrogate.landmarks import (
    FOLD_LAW_TERMS,
    PINS,
    START_ATTITUDE,
    START_PIN_STRETCH,
    check_fold_shape,
    fold_law_spec,
    fold_law_value,
    pin_curves,
)
from surrogate.networks import MemberBase, StackedEnsemble
from surrogate.roots import (
    branch_grid,
    continued_crossings,
    ensemble_stats,
    nanstd,
    pop_std,
    secant,
    unique_rows,
    wiggle_roots,
)
from surrogate.store import METADATA_FILE

GEOMETRY_FILE = "spacing_geometry.npz"
# d* from the attitude on the flying branch up to s = GEOMETRY_BLEND[0] (past the fold and its
# probes at 1/2 +- 0.01), blended linearly into the network's own d* by GEOMETRY_BLEND[1]:
# the kink is on the stable flying branch; past the fold and in contact the network's d* is
# better (femto-six's held-out designs: see docs/surrogate.md)
GEOMETRY_BLEND = (0.52, 0.62)
# The stable flying state's d* near the onset is the fold law's (Surrogate._fold_law_states)
# with weight 1 up to FOLD_LAW_BLEND[0] of the law's band below the onset, blended into the
# curve's by a smoothstep to 0 at FOLD_LAW_BLEND[1]: the whole band the law was fitted in, and
# a quarter of it beyond.  Chosen on the members' own validation designs (one member each, the
# stable state at even TPs, mean / max): femto-six (0.5, 1) 0.0198 / 0.208 nm, (0.75, 1) 0.0196
# / 0.208, (1, 1.25) 0.0192 / 0.195, (1, 1.5) 0.0192 / 0.195, (1.25, 1.75) 0.0200, (1.5, 2)
# 0.0216; femto-small 0.0535, 0.0526, 0.0506, -, 0.0483, 0.0483 (the law still holds farther
# below its onsets, the six-parameter set's not)
FOLD_LAW_BLEND = (1.0, 1.25)
# States returned per query TP by default: two flying (stable, unstable) below the onset and
# two contact ones just above the end where the contact branch ends at a fold (a skewed disk:
# femto-six; a slider whose end is a symmetry-breaking branch point has one there).  With
# three, :meth:`Surrogate.predict` dropped the unstable contact state there, and the held-out
# solver states just past the end were matched to the stable one (femto-six's test designs:
# 12 of 5,062 states of the wrong stability, 98.81 -> 99.05 % right with four).
MAX_STATES = 4
# Grid nodes per branch (flying, contact) on which the roots are bracketed and, by default,
# the states interpolated: N_GRID, and N_GRID_GEOMETRY where d* is the minimum over the
# slider's surface (Surrogate.geometry).  That d* has corners on the stable flying branch
# (the minimum moves from a trailing-edge corner to the protrusion: femto-six's S-curve
# design 25 has a d* peak 0.19 nm high and 0.013 wide in s at TP = 0.35 nm) which a coarse
# grid cuts off.  Held-out stable states of femto-six (mean / max, nm) with 96 / 128 / 144 /
# 160 / 192 / 384 flying nodes: 0.00889 / 0.00867 / 0.00859 / 0.00854 / 0.00855 / 0.00853 and
# 0.146 / 0.092 / 0.071 / 0.071 / 0.071 / 0.071; 48 / 96 / 192 contact nodes alike.  The
# network's own d* is smooth (femto-small), and 96 nodes cost a third less time than 160.
N_GRID = (96, 48)
N_GRID_GEOMETRY = (160, 48)


class OutOfDomainWarning(UserWarning):
    """A query outside the surrogate's training domain (a design parameter outside the
    training design space, or TP outside the traced range): the answer is an extrapolation."""


def _column(v, name: str) -> torch.Tensor:
    try:
        t = v if isinstance(v, torch.Tensor) else torch.as_tensor(_np(v))
        return t.detach().to(torch.float64)
    except (TypeError, ValueError, RuntimeError):
        raise ValueError(f"{name} must be numbers, got {v!r:.80}") from None


def check_physical(name: str, v) -> None:
    """ValueError naming the first non-finite or non-physical value of a query column (numpy
    or torch): a heater's TP* is >= 0, a signed parameter (``sign`` "any" in
    :data:`physics.design.PARAMETER_TABLE`: a skew angle) any finite number, and every other
    design parameter > 0 (thickness, width factor, roughness, energy, load, speed: the
    landmark head takes their logs, :func:`surrogate.landmarks.design_features`)."""
    from physics.design import BY_NAME

    v = np.asarray(v, dtype=np.float64)
    signed = name in BY_NAME and BY_NAME[name].sign == "any"
    sign = "nonnegative" if name == "tp_nm" else "any" if signed else "positive"
    bad = ~np.isfinite(v) | ((v <= 0) if sign == "positive" else (v < 0) if sign == "nonnegative" else False)
    if bad.any():
        rule = {"positive": "finite and > 0", "nonnegative": "finite and >= 0", "any": "finite"}[sign]
        raise ValueError(f"{name} must be {rule}, got {float(v[bad].reshape(-1)[0])!r} "
                         f"({int(bad.sum())} such value(s))")


def _is_torch(designs) -> bool:
    return any(isinstance(v, torch.Tensor) for v in designs.values())


def parse_designs(design_parameters, designs, tp_nm=None, need_tp: bool = True, allow_tp: bool = True,
                  fixed: dict | None = None):
    """Validate a query for a surrogate taking ``design_parameters``: ``designs`` (a dict of
    arrays or a DataFrame; numpy or torch) with every design parameter (a ``fixed``
    parameter only at its trained value; no unknown names), and TP (in ``designs`` or as
    ``tp_nm``; with ``need_tp`` it must be given; without ``allow_tp`` it is an error),
    finite and physical (:func:`check_physical`), broadcast together.  Returns (columns
    {design parameter: float64 array, flattened}, TP float64 array or None, the broadcast
    shape, whether the query was torch).  The one parser of queries: predictions,
    screening and verification all take designs through it."""
    if hasattr(designs, "columns") and hasattr(designs, "to_numpy"):  # a pandas DataFrame
        designs = {c: designs[c].to_numpy() for c in designs.columns}
    if not isinstance(designs, dict):
        raise TypeError(f"designs must be a dict of arrays (or a DataFrame), got {type(designs).__name__}")
    if not allow_tp and ("tp_nm" in designs or tp_nm is not None):
        raise ValueError("designs here are without tp_nm (the boundaries are found along TP)")
    as_torch = _is_torch(designs) or isinstance(tp_nm, torch.Tensor)
    fixed = dict(fixed or {})
    known = set(design_parameters) | {"tp_nm"} | set(fixed)
    unknown = sorted(set(designs) - known)
    if unknown:
        raise ValueError(f"unknown design parameter(s) {unknown}; this surrogate takes "
                         f"{list(design_parameters)} (+ tp_nm)")
    missing = [c for c in design_parameters if c not in designs]
    if missing:
        raise ValueError(f"missing design parameter(s) {missing}")
    for k, v in fixed.items():
        if k in designs and not np.allclose(_np(designs[k]), v, rtol=1e-6, atol=0):
            raise ValueError(f"{k}: this surrogate was trained at {k} = {v} only")
    if tp_nm is None:
        tp_nm = designs.get("tp_nm")
    elif "tp_nm" in designs:
        raise ValueError("give tp_nm either in designs or as the argument, not both")
    if need_tp and tp_nm is None:
        raise ValueError("no tp_nm: pass it in designs or as tp_nm=...")
    names = list(design_parameters)
    cols = [_column(designs[c], c) for c in names]
    if need_tp and tp_nm is not None:
        cols.append(_column(tp_nm, "tp_nm"))
        names.append("tp_nm")
    for c, v in zip(names, cols):
        check_physical(c, v)
    try:
        cols = torch.broadcast_tensors(*cols)
    except RuntimeError:
        raise ValueError("the design parameters (and tp_nm) do not broadcast together: shapes "
                         + ", ".join(f"{c} {tuple(v.shape)}" for c, v in zip(names, cols))) from None
    shape = tuple(cols[0].shape)
    flat = [c.reshape(-1).cpu().numpy().copy() for c in cols]
    columns = dict(zip(design_parameters, flat))
    tp = flat[-1] if need_tp and tp_nm is not None else None
    return columns, tp, shape, as_torch


class Surrogate:
    """A deep ensemble of members (:class:`~surrogate.model.SurrogateMLP` as trained,
    :class:`~surrogate.networks.MemberNet` as loaded) behind a design-level API.

    ``model`` maps *physical* inputs (N, n_in), columns in the order ``inputs``, to
    (targets (K, N, n_targets), stability logits (K, N)) -- a
    :class:`~surrogate.networks.StackedEnsemble`, or any callable with that contract (the
    tests use an analytic one).  ``members`` are needed only by :meth:`save`."""

    def __init__(self, model, inputs, targets, metadata: dict | None = None, members: list | None = None):
        self.model = model
        self.inputs, self.targets = tuple(inputs), tuple(targets)
        if "tp_nm" not in self.targets:
            raise ValueError("the surrogate needs tp_nm among its targets (TP is found by inverting TP(s))")
        missing = [c for c in ("branch_contact", "branch_frac") if c not in self.inputs]
        if missing:
            raise ValueError(f"inputs must include the branch coordinates branch_contact, branch_frac; "
                             f"missing {missing}")
        self.design_parameters = tuple(c for c in self.inputs if c not in BRANCH_COORDINATES)
        self.metadata = dict(metadata or {})
        self.members = members
        self.geometry = None  # a SpacingGeometry: d* from the attitude (surrogate.geometry)

    # -- construction, files -------------------------------------------------------------
    @classmethod
    def from_members(cls, members: list[MemberBase], metadata: dict | None = None) -> "Surrogate":
        for m in members:
            if m.hparams.get("normalization") is None:
                raise ValueError("every member needs its normalization (train it with a DataModule, or pass "
                                 "normalization=... to SurrogateMLP)")
            m.eval()
        ens = StackedEnsemble(members).eval()
        return cls(ens, members[0].inputs, members[0].targets, metadata, members=list(members))

    def save(self, path) -> Path:
        """Write ``path/`` in the safe folder format (:mod:`surrogate.store`): ``member_K.npz``
        (each member's weights, arrays only) and ``surrogate.json`` (inputs, targets,
        normalization, metadata and each member's hyperparameters, plain JSON)."""
        if not self.members:
            raise ValueError("only a surrogate built from members (SurrogateMLP, MemberNet) can be saved")
        from physics.files import atomic_write_text

        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        records = []
        for i, m in enumerate(self.members):
            name = f"member_{i}{store.WEIGHTS_SUFFIX}"
            store.save_member(m, path / name)
            records.append(store.member_record(m, name))
        meta = {k: v for k, v in self.metadata.items() if k != "spacing_geometry"}
        if self.geometry is not None:
            store.save_geometry(self.geometry, path / GEOMETRY_FILE)
            meta["spacing_geometry"] = {"file": GEOMETRY_FILE, **self.geometry.record()}
        meta = {**meta, "format_version": store.FORMAT_VERSION, "members": records,
                "inputs": list(self.inputs), "targets": list(self.targets),
                "normalization": dict(self.members[0].hparams["normalization"]),
                "saved": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}
        atomic_write_text(path / METADATA_FILE, json.dumps(meta, indent=2, default=_json_default))
        return path

    @classmethod
    def load(cls, path) -> "Surrogate":
        """Load a folder written by :meth:`save` (``python train.py`` writes one).  Nothing in
        the folder is executed: weights are read as arrays, hyperparameters as JSON, and a
        member file must lie inside the folder (:mod:`surrogate.store`; a refused file raises
        :class:`~surrogate.store.ModelFileError` naming it)."""
        members, meta = store.load_members(path)
        sur = cls.from_members(members, meta)
        try:
            sur.fold_shape  # noqa: B018 (checked here, not at the first prediction)
        except ValueError as exc:
            raise store.ModelFileError(f"{Path(path) / METADATA_FILE}: {exc}") from None
        if meta.get("spacing_geometry") is not None:
            sur.geometry = store.load_geometry(path, meta["spacing_geometry"])
        return sur

    @property
    def fold_shape(self) -> dict:
        """How the fold law shapes TP(s) at the onset (:func:`surrogate.landmarks.pin_curves`):
        {"mode", "half_width"}, the model's ``fold_shape`` (chosen at training on the
        members' validation designs: :func:`surrogate.training.choose_fold_shape`), or
        :data:`~surrogate.landmarks.DEFAULT_FOLD_SHAPE` for a model saved without one."""
        return check_fold_shape((self.metadata.get("fold_shape") or {}).get("used"))

    # -- uncertainty ----------------------------------------------------------------------
    @property
    def calibration(self) -> dict:
        """{output: sigma}: the error the members' spread does not see, per output (a target,
        or a boundary's ``onset_tp_nm``, ...), fitted on held-out residuals at training
        (:func:`surrogate.training.calibrate`); every ``<output>_std`` is the spread and it
        added in quadrature.  Empty (the spread alone) for a model saved without it."""
        return dict((self.metadata.get("calibration") or {}).get("sigma", {}))

    def _calibrated(self, out: dict) -> dict:
        cal = self.calibration
        for k in list(out):
            if k.endswith("_std") and k[:-4] in cal:
                out[k] = (out[k] ** 2 + float(cal[k[:-4]]) ** 2) ** 0.5
        return out

    # -- inputs ---------------------------------------------------------------------------
    def _parse(self, designs, tp_nm=None, need_tp: bool = True):
        """:func:`parse_designs` for this surrogate -> (design matrix (Q, nd) float32, tp (Q,)
        float32 or None, broadcast shape, torch?)"""
        columns, tp, shape, as_torch = parse_designs(self.design_parameters, designs, tp_nm, need_tp,
                                                     fixed=self.metadata.get("fixed_parameters", {}))
        d = torch.from_numpy(np.stack([columns[c] for c in self.design_parameters], 1)).float()
        return d, None if tp is None else torch.from_numpy(tp).float(), shape, as_torch

    # -- the training domain ------------------------------------------------------------------
    @property
    def domain(self) -> dict:
        """The training domain: {design parameter: (lo, hi)} (the training design space's
        ranges; a fixed parameter as (value, value)) and ``tp_nm``: the traced TP range.
        Empty for a surrogate whose metadata does not record it."""
        space = self.metadata.get("design_space") or {}
        out = {}
        for k in self.design_parameters:
            v = space.get(k)
            if isinstance(v, (list, tuple)) and len(v) == 2:
                out[k] = (float(v[0]), float(v[1]))
            elif isinstance(v, (int, float)):
                out[k] = (float(v), float(v))
        tp = self.metadata.get("tp_range")
        if isinstance(tp, (list, tuple)) and len(tp) == 2:
            out["tp_nm"] = (float(tp[0]), float(tp[1]))
        return out

    def _domain_flags(self, d: torch.Tensor, tp: torch.Tensor | None, shape, what: str) -> dict:
        """``in_domain_<parameter>`` per design parameter (and ``in_domain_tp_nm`` for a query
        TP) and ``in_domain`` (all of them), reshaped to ``shape``; warns
        (:class:`OutOfDomainWarning`) when a query lies outside the training domain."""
        dom = self.domain
        cols = dict(zip(self.design_parameters, d.T))
        if tp is not None:
            cols["tp_nm"] = tp
        flags, outside = {}, []
        for name, v in cols.items():
            if name in dom:
                lo, hi = dom[name]
                tol = 1e-6 * max(abs(lo), abs(hi), 1.0)  # float32 queries at the range's ends
                ok = (v >= lo - tol) & (v <= hi + tol)
                n_out = int((~ok).sum())
                if n_out:
                    outside.append(f"{name} outside [{lo:g}, {hi:g}] for {n_out} of {len(v)} "
                                   f"(e.g. {float(v[~ok][0]):g})")
            else:
                ok = torch.ones(len(v), dtype=torch.bool)
            flags[f"in_domain_{name}"] = ok.reshape(shape)
        flags["in_domain"] = (torch.stack(list(flags.values())).all(0) if flags
                              else torch.ones(shape, dtype=torch.bool))
        if outside:
            warnings.warn(OutOfDomainWarning(f"{what}: queries outside the surrogate's training domain "
                                             f"(extrapolation; see the in_domain flags): " + "; ".join(outside)),
                          stacklevel=3)
        return flags

    # -- the branch curves ------------------------------------------------------------------
    def _x(self, d: torch.Tensor, branch: int, s: torch.Tensor) -> torch.Tensor:
        """Model inputs for designs d (U, nd) at positions s (U, M) on ``branch``: (U*M, n_in)."""
        u, m = s.shape
        cols = []
        j = 0
        for name in self.inputs:
            if name == "branch_contact":
                cols.append(torch.full((u, m), float(branch)))
            elif name == "branch_frac":
                cols.append(s)
            else:
                cols.append(d[:, j, None].expand(u, m))
                j += 1
        return torch.stack(cols, -1).reshape(u * m, len(self.inputs))

    def _eval(self, d: torch.Tensor, branch: int, s: torch.Tensor, chunk_rows: int = 1 << 16):
        """Ensemble at (designs d (U, nd), positions s (U, M)): targets (K, U, M, T), logits (K, U, M).

        With a landmark head (``model.landmarks``) each member's curves are pinned to its own
        landmarks (:func:`surrogate.landmarks.pin_curves`).  Where the start's attitude is
        pinned too (a head with the ``start_*`` attitude landmarks) and the surrogate has its
        slider's surface, d* over the start pin's stretch is the surface minimum at the pinned
        TP and attitude: shifting d* by the pin's own correction instead is not the same where
        the minimum changes corners between the network's attitude and the head's (femto-six's
        S-curve design 25, 0.6-2 nm above TP = 0: 0.04-0.08 nm off that way, 0.01-0.02 this way)."""
        u, m = s.shape
        pinned = hasattr(self.model, "landmarks")
        pins = PINS[branch] if pinned else []
        names = getattr(self.model, "landmark_names", ())
        start_geometry = (self.geometry is not None and branch == 0
                          and all(f"start_{t}" in names and t in self.targets for t in START_ATTITUDE))
        probes = torch.tensor([x for p in pins for x in p["probe"]]) if pins else torch.zeros(0)
        shape = self.fold_shape
        per = max(1, chunk_rows // (m + len(probes)))
        ys, ls = [], []
        with torch.inference_mode():
            for a in range(0, u, per):
                da, sa = d[a:a + per], s[a:a + per]
                n = len(da)
                sx = torch.cat([sa, probes.expand(n, -1)], 1)
                y, logit = self.model(self._x(da, branch, sx))
                y, logit = y.reshape(y.shape[0], n, sx.shape[1], -1), logit.reshape(logit.shape[0], n, sx.shape[1])
                if self.geometry is not None and branch == 0:  # d* from the member's own TP, fh, pitch, roll
                    y = self._geometric_min_spacing(da, sx, y)
                if pinned:
                    y, logit = pin_curves(pins, sa, y, logit, self.model.landmarks(da), self.targets, shape)
                if start_geometry:
                    y = self._geometric_min_spacing(da, sa, y, (sa < START_PIN_STRETCH).to(sa.dtype))
                ys.append(y)
                ls.append(logit)
        if not ys:
            k = 1
            return torch.zeros(k, 0, m, len(self.targets)), torch.zeros(k, 0, m)
        return torch.cat(ys, 1), torch.cat(ls, 1)

    def _geometric_min_spacing(self, d: torch.Tensor, s: torch.Tensor, y: torch.Tensor,
                               w: torch.Tensor | None = None) -> torch.Tensor:
        """``y`` (K, U, M, T) of the flying branch at positions ``s`` (U, M) with its d*
        replaced, on the stable part (s <= 1/2, and the fold's probes), by the minimum spacing
        over the slider's surface at each member's TP, fh, pitch and roll
        (:mod:`surrogate.geometry`), blended back into the network's own d* by
        :data:`GEOMETRY_BLEND` past the fold (or with the weights ``w`` (U, M) given)."""
        i = {t: self.targets.index(t) for t in ("tp_nm", "min_spacing_nm", "fh_transducer_nm", "pitch_urad",
                                                  "roll_urad")}
        if w is None:
            lo, hi = GEOMETRY_BLEND
            w = torch.clamp((hi - s) / (hi - lo), 0.0, 1.0)  # (U, M): 1 up to lo, 0 from hi
        cols = torch.nonzero((w > 0).any(0))[:, 0]  # the positions it acts on (past the blend: none)
        if not len(cols):
            return y
        y = y.clone()
        at = y[:, :, cols]
        geo = self.geometry.min_spacing(self.geometry.scale_of(self.design_parameters, d), at[..., i["tp_nm"]],
                                        at[..., i["fh_transducer_nm"]], at[..., i["pitch_urad"]],
                                        at[..., i["roll_urad"]])
        wc = w[:, cols]
        y[:, :, cols, i["min_spacing_nm"]] = wc * geo + (1 - wc) * at[..., i["min_spacing_nm"]]
        return y

    def evaluate_points(self, designs: np.ndarray, branch: np.ndarray, s: np.ndarray) -> dict:
        """The ensemble at given branch positions: ``designs`` (N, n_design) physical, in the
        order ``design_parameters``; ``branch`` (N,) 0/1; ``s`` (N,) ``branch_frac``.
        Returns numpy (N,) arrays: each target's mean and ``_std``, and ``p_stable``."""
        d = torch.as_tensor(np.asarray(designs, float), dtype=torch.float32)
        s = torch.as_tensor(np.asarray(s, float), dtype=torch.float32)
        branch = np.asarray(branch).astype(int)
        out = {k: np.full(len(s), np.nan) for k in [*self.targets, *(f"{t}_std" for t in self.targets), "p_stable"]}
        for b in range(len(BRANCHES)):
            sel = np.flatnonzero(branch == b)
            if not len(sel):
                continue
            mean, std, p = ensemble_stats(*self._eval(d[sel], b, s[sel, None]))
            for i, t in enumerate(self.targets):
                out[t][sel], out[f"{t}_std"][sel] = mean[:, 0, i].numpy(), std[:, 0, i].numpy()
            out["p_stable"][sel] = p[:, 0].numpy()
        return self._calibrated(out)

    def branch_curves(self, designs, n: int = 256) -> dict:
        """Each branch evaluated on ``n`` positions s in [0, 1]: ``{"flying": {...}, "contact": {...}}``
        with ``s`` (n,), and (N, n) arrays: each target's mean and ``_std``, ``p_stable``;
        and the domain flags ``in_domain``, ``in_domain_<name>`` (N) as in :meth:`predict`.
        On the stable flying part d* is, as in :meth:`predict`, the fold law's within its band
        (:meth:`_fold_law_states`, at the curve's mean TP)."""
        d, _, shape, as_torch = self._parse(designs, need_tp=False)
        s = torch.linspace(0, 1, n)
        out = self._domain_flags(d, None, shape, "branch_curves")
        for b, name in enumerate(BRANCHES):
            mean, std, p = ensemble_stats(*self._eval(d, b, s.expand(len(d), n)))
            if b == 0 and "tp_nm" in self.targets:  # the stable flying part's d* as predict gives it: the fold law's
                st = torch.stack([mean, std], -1).reshape(-1, len(self.targets), 2)
                st = self._fold_law_states(d, torch.arange(len(d)).repeat_interleave(n),
                                           st[:, self.targets.index("tp_nm"), 0], s.repeat(len(d)), st)
                mean, std = st[..., 0].reshape(mean.shape), st[..., 1].reshape(std.shape)
            res = {"s": s}
            for i, t in enumerate(self.targets):
                res[t], res[f"{t}_std"] = mean[..., i].reshape(*shape, n), std[..., i].reshape(*shape, n)
            res["p_stable"] = p.reshape(*shape, n)
            out[name] = self._calibrated(res)
        return _convert(out, as_torch)

    # -- every equilibrium at a TP ------------------------------------------------------------
    def predict(self, designs, tp_nm=None, max_states: int = MAX_STATES, n_grid: tuple[int, int] | None = None,
                refine: int = 0) -> dict:
        """Every equilibrium the branches give at each query TP.

        ``designs`` maps the design parameters (``self.design_parameters``, e.g. lube_nm,
        steepness; fixed parameters of the training data are accepted at their value) and
        optionally ``tp_nm`` to arrays (numpy, torch, or a pandas DataFrame); ``tp_nm`` may
        instead be given as an argument.  Everything is broadcast together to a query
        shape ``B`` (e.g. lube_nm of shape (N, 1) and tp_nm of shape (T,) -> B = (N, T));
        identical designs share one evaluation of their branches.

        Returns a dict (torch tensors if any input was a tensor, else numpy arrays):

        * ``n_states`` (B): number of equilibria found (0 .. ``max_states``)
        * ``branch`` (B, S): 0 = flying, 1 = contact, -1 = padding; ``branch_names``: the labels
        * ``s`` (B, S): position along that branch (0..1; down to -0.1 at the flying branch's
          start and up to 1.1 at the contact branch's top, where the branch is continued to
          the ends of the training TP range)
        * ``tp_nm`` (B, S): the ensemble-mean TP of the state (equals the query to solver-ish accuracy)
        * each other target (``min_spacing_nm``, ``fh_transducer_nm``, ``pitch_urad``, ``roll_urad``)
          and ``<target>_std`` (B, S): ensemble mean and standard deviation
        * ``p_stable`` (B, S): mean of the members' stability probabilities; ``stable`` (B, S): p >= 0.5
        * ``query_tp_nm`` (B): the query TP
        * ``in_domain`` (B): whether the query lies in the training domain (every design
          parameter inside the training design space and TP inside the traced range), and
          ``in_domain_<name>`` (B) per design parameter and for ``tp_nm``; a query outside
          it raises an :class:`OutOfDomainWarning` (the answer is an extrapolation)

        with S = ``max_states`` (:data:`MAX_STATES`: four, as in the bistable range just
        above the end of a contact branch that ends at a fold, e.g. on a skewed disk) and
        padding NaN (``branch`` -1, ``stable`` False); states are ordered flying before
        contact and by s within a branch.  Where a TP has more states than ``max_states``
        (a network's wiggle, or a smaller ``max_states``) the stable ones are kept first,
        with a warning.  ``n_grid`` is the number of grid positions per branch (flying,
        contact) used to bracket the crossings (None: :data:`N_GRID`, or
        :data:`N_GRID_GEOMETRY` with d* from the slider's surface).  With ``refine = 0`` (the
        default, fastest) the state is interpolated linearly from the grid's ensemble
        statistics; ``refine = n`` instead takes n regula-falsi steps on the model and
        evaluates the ensemble at the root (exact to the model, ~n+1 more evaluations per
        state).  See :meth:`stable_state` for the state a
        rising-TP sweep is in."""
        d, tp, shape, as_torch = self._parse(designs, tp_nm)
        res = self._states(d, tp, max_states, n_grid, refine)
        out = {k: v.reshape(shape + tuple(v.shape[1:])) for k, v in res.items()}
        out.update(self._domain_flags(d, tp, shape, "predict"))
        out = _convert(out, as_torch)
        out["branch_names"] = BRANCHES
        return out

    def _states(self, d, tp, max_states, n_grid, refine) -> dict:
        if n_grid is None:
            n_grid = N_GRID if self.geometry is None else N_GRID_GEOMETRY
        q = len(tp)
        uniq, inv = unique_rows(d)
        found_b, found_s, found_q, found_y, found_p = [], [], [], [], []
        tp_range = self.metadata.get("tp_range")
        inside = (tp >= tp_range[0]) & (tp <= tp_range[1]) if tp_range else torch.zeros(q, dtype=torch.bool)
        for b in range(len(BRANCHES)):
            # the landmarks' positions are nodes: the roots on either side of the fold (or of
            # the end) fall in different segments, each with its own side's stability
            at = [p["s"] for p in PINS[b]] if hasattr(self.model, "landmarks") else []
            s, ext = branch_grid(b, n_grid[b], extend=tp_range is not None, nodes=at)
            m = len(s)
            y, logit = self._eval(uniq, b, s.expand(len(uniq), m))
            tp_grid = y[..., self.targets.index("tp_nm")].mean(0)  # (U, M)
            g = tp_grid[inv] - tp[:, None]  # (Q, M)
            # segment j brackets a root if the sign changes or it starts on one (or ends on the last node)
            cross = (g[:, :-1] * g[:, 1:] < 0) | (g[:, :-1] == 0)
            cross[:, -1] |= g[:, -1] == 0
            if ext.any():
                cross = continued_crossings(cross, g, ext, b, inside)
            qi, j = torch.nonzero(cross, as_tuple=True)
            if len(qi) == 0:
                continue
            lo_s, hi_s = s[j], s[j + 1]
            lo_g, hi_g = g[qi, j], g[qi, j + 1]
            if refine > 0:  # regula falsi on the model, then the ensemble at the root
                s_star = self._refine(uniq[inv[qi]], b, tp[qi], lo_s, hi_s, lo_g, hi_g, refine)
                mean, std, p = ensemble_stats(*self._eval(uniq[inv[qi]], b, s_star[:, None]))
                found_y.append(torch.stack([mean[:, 0], std[:, 0]], -1))
                found_p.append(p[:, 0])
            else:  # linear interpolation of the grid's ensemble statistics (fastest)
                s_star = secant(lo_s, hi_s, lo_g, hi_g)
                w = ((s_star - lo_s) / (hi_s - lo_s))[:, None]
                mean, std, pg = ensemble_stats(y, logit)
                stats = torch.stack([mean, std], -1)  # (U, M, T, 2)
                u = inv[qi]
                found_y.append(stats[u, j] * (1 - w[..., None]) + stats[u, j + 1] * w[..., None])
                found_p.append(pg[u, j] * (1 - w[:, 0]) + pg[u, j + 1] * w[:, 0])
            keep = ~wiggle_roots(qi, j, found_p[-1], g)
            found_y[-1], found_p[-1] = found_y[-1][keep], found_p[-1][keep]
            if b == 0:
                found_y[-1] = self._fold_law_states(uniq, inv[qi[keep]], tp[qi[keep]], s_star[keep], found_y[-1])
            found_b.append(torch.full_like(qi[keep], b))
            found_s.append(s_star[keep])
            found_q.append(qi[keep])
        out = {"n_states": torch.zeros(q, dtype=torch.long), "branch": torch.full((q, max_states), -1),
               "s": torch.full((q, max_states), math.nan), "p_stable": torch.full((q, max_states), math.nan),
               "stable": torch.zeros(q, max_states, dtype=torch.bool), "query_tp_nm": tp.clone()}
        for t in self.targets:
            out[t] = torch.full((q, max_states), math.nan)
            if t != "tp_nm":
                out[f"{t}_std"] = torch.full((q, max_states), math.nan)
        if not found_q:
            return out
        qi, b, s_star = torch.cat(found_q), torch.cat(found_b), torch.cat(found_s)
        ys, ps = torch.cat(found_y), torch.cat(found_p)
        # by query, branch, s: a stable sort on the integer key (query, branch) after one on s
        # (a float key qi * 4 + b * 2 + s lost s's order past ~4e6 queries in float32)
        order = torch.argsort(s_star, stable=True)
        order = order[torch.argsort((qi * 2 + b)[order], stable=True)]
        qi, b, s_star, ys, ps = qi[order], b[order], s_star[order], ys[order], ps[order]
        counts = torch.bincount(qi, minlength=q)
        start = torch.cumsum(counts, 0) - counts
        if int(counts.max()) > max_states:
            # keep the stable states first (a folded contact end gives four physical states in
            # the bistable range: flying stable and unstable, contact unstable and stable), then
            # the unstable ones in branch order
            warnings.warn(f"up to {int(counts.max())} equilibria at one TP; keeping {max_states}, the stable "
                          "ones first (raise max_states)", stacklevel=3)
            pri = torch.argsort(qi * 2 + (ps < 0.5).long(), stable=True)  # (already by branch, s within each)
            rank = torch.empty_like(pri)
            rank[pri] = torch.arange(len(pri)) - start[qi[pri]]
            keep = rank < max_states
            qi, b, s_star, ys, ps = qi[keep], b[keep], s_star[keep], ys[keep], ps[keep]
            counts = torch.bincount(qi, minlength=q)
            start = torch.cumsum(counts, 0) - counts
        slot = torch.arange(len(qi)) - start[qi]
        out["n_states"] = counts
        out["branch"][qi, slot] = b
        out["s"][qi, slot] = s_star
        out["p_stable"][qi, slot] = ps
        out["stable"][qi, slot] = ps >= 0.5
        for i, t in enumerate(self.targets):
            out[t][qi, slot] = ys[:, i, 0]
            if t != "tp_nm":
                out[f"{t}_std"][qi, slot] = ys[:, i, 1]
        return self._calibrated(out)

    def _fold_law_states(self, uniq, u, tp, s, stats):
        """d* of the stable flying states near the onset from the fold law: at a TP within the
        law's band below the onset (on the stable side, s <= 1/2; the model's ``fold_law``,
        :func:`~surrogate.landmarks.fold_law_spec`: :data:`~surrogate.landmarks.FOLD_LAW_BAND`
        by default) each member's d* is d*_A + sum_k a_k (TP_A - TP)^(k/2) from its landmark
        head (TP_A, d*_A and the law's coefficients :data:`~surrogate.landmarks.FOLD_LAW_TERMS`:
        c = ``onset_fold_coef``, e = ``onset_fold_lin``, ...), blended into the curve's own d*
        beyond the band (weight 1 within it, a smoothstep to 0 at ``FOLD_LAW_BLEND[1]`` of it:
        :data:`FOLD_LAW_BLEND`).  The law is what its coefficients were fitted to (the traced
        states within the band), and the curve's inversion near the fold is the weak spot: the
        fold's peak of TP(s) is steep in s, so a TP error of a few tenths of a nm moves the
        state along a branch whose d* changes fastest there (femto-six's test designs at evenly
        spaced TPs: the worst state 0.158 -> 0.098 nm with two terms within 15 % and the
        start's attitude pinned too).  With four terms over the whole stable flying branch
        (band 1, femto-small) the branch's d* is the law's throughout.  ``stats`` (n, T, 2):
        mean and spread of the states at queries ``tp`` (n,) of designs ``uniq[u]`` at ``s``;
        unchanged where a member has no law (no c: NaN, or c <= 0, which no fold has), or the
        model no landmark head or no d*."""
        names = getattr(self.model, "landmark_names", ())
        if "onset_fold_coef" not in names or "min_spacing_nm" not in self.targets or not len(u):
            return stats
        with torch.inference_mode():
            lmk = self.model.landmarks(uniq)[:, u]  # (K, n, L)
        ta, da = (lmk[..., names.index(n)] for n in ("onset_tp_nm", "onset_min_spacing_nm"))
        spec = getattr(self.model, "fold_law", None) or fold_law_spec(names)  # (a hand-made model: by its landmarks)
        band = spec["band"]
        coefs = [lmk[..., names.index(n)] for n in FOLD_LAW_TERMS[:spec["terms"]]]
        law = da + fold_law_value(torch.clamp(ta - tp, min=0.0), coefs)  # (K, n)
        ta_mean = ta.mean(0)
        x = (ta_mean - tp) / (band * ta_mean)  # 0 at the onset, 1 at the band's edge
        lo, hi = FOLD_LAW_BLEND
        r = torch.clamp((x - lo) / (hi - lo), 0.0, 1.0)
        w = 1 - r * r * (3 - 2 * r)  # smoothstep from 1 (x <= lo) to 0 (x >= hi)
        valid = torch.isfinite(law).all(0) & (coefs[0] > 0).all(0)  # (c > 0: a fold's, as the onset pin's)
        w = torch.where((s <= PINS[0][0]["s"]) & (x < hi) & valid, w, torch.zeros_like(w))
        law = torch.nan_to_num(law)
        i = self.targets.index("min_spacing_nm")
        out = stats.clone()
        out[:, i, 0] = w * law.mean(0) + (1 - w) * stats[:, i, 0]
        out[:, i, 1] = w * pop_std(law) + (1 - w) * stats[:, i, 1]
        return out

    def _refine(self, d, b, tp, lo_s, hi_s, lo_g, hi_g, steps):
        """Regula falsi (Illinois) for ensemble-mean TP(s) = tp inside each bracket."""
        i_tp = self.targets.index("tp_nm")
        s_star = secant(lo_s, hi_s, lo_g, hi_g)
        side = torch.zeros_like(lo_s)
        for _ in range(steps):
            y, _ = self._eval(d, b, s_star[:, None])
            g = y[:, :, 0, i_tp].mean(0) - tp
            left = torch.sign(g) == torch.sign(lo_g)  # root is between s_star and hi
            lo_s, lo_g = torch.where(left, s_star, lo_s), torch.where(left, g, lo_g)
            hi_s, hi_g = torch.where(left, hi_s, s_star), torch.where(left, hi_g, g)
            # Illinois: halve the stale end's residual when the same end moves twice
            hi_g = torch.where(left & (side == 1), hi_g / 2, hi_g)
            lo_g = torch.where(~left & (side == -1), lo_g / 2, lo_g)
            side = torch.where(left, torch.ones_like(side), -torch.ones_like(side))
            s_star = torch.where(g == 0, s_star, secant(lo_s, hi_s, lo_g, hi_g))
        return s_star

    # -- the sweep a designer asks about ------------------------------------------------------
    def stable_state(self, designs, tp_nm=None, **kw) -> dict:
        """The stable state the slider is in when TP rises from 0: on the flying branch
        while it is stable (before the onset), then on the contact branch (the stable
        contact state of highest s).  Same fields as :meth:`predict` without the state
        axis (``branch`` -1 and NaN where no stable state is predicted), with the domain
        flags."""
        d, tp, shape, as_torch = self._parse(designs, tp_nm)
        res = self._states(d, tp, kw.pop("max_states", MAX_STATES), kw.pop("n_grid", None), kw.pop("refine", 0))
        uniq, inv = unique_rows(d)
        onset_s = self._boundaries(uniq, kw.pop("n_boundary", 512))["onset_s"][inv]
        onset_s = torch.where(torch.isnan(onset_s), torch.full_like(onset_s, 2.0), onset_s)  # never unstable
        b, s, ok = res["branch"], res["s"], res["stable"]
        fly = (b == 0) & (s < onset_s[:, None])
        con = (b == 1) & ok
        score = torch.where(fly, 10.0 - s, torch.where(con, s, torch.full_like(s, -1.0)))  # flying first
        score = torch.nan_to_num(score, nan=-1.0)
        best = score.argmax(1)
        has = score.max(1).values >= 0 if len(score) else torch.zeros(0, dtype=torch.bool)
        out = {}
        for k, v in res.items():
            if k in ("n_states", "query_tp_nm"):
                continue
            pick = v.gather(1, best[:, None])[:, 0]
            if v.dtype == torch.bool:
                pick = pick & has
            elif k == "branch":
                pick = torch.where(has, pick, torch.full_like(pick, -1))
            else:
                pick = torch.where(has, pick, torch.full_like(pick, math.nan))
            out[k] = pick.reshape(shape)
        out["query_tp_nm"] = res["query_tp_nm"].reshape(shape)
        out.update(self._domain_flags(d, tp, shape, "stable_state"))
        out = _convert(out, as_torch)
        out["branch_names"] = BRANCHES
        return out

    # -- stability boundaries -------------------------------------------------------------
    def boundaries(self, designs, tp_range=(0.0, 45.0), n_grid: int = 512, fold: bool = False) -> dict:
        """Per design: the predicted onset (the stable flying branch's first loss of
        stability, at its fold) and end (where the contact branch, followed down in TP from
        its top, loses stability).

        Returns arrays of the designs' broadcast shape: ``onset_tp_nm``,
        ``onset_min_spacing_nm``, ``end_tp_nm``, ``end_min_spacing_nm``, each with ``_std``
        (the spread over the ensemble's members), and ``onset_s`` / ``end_s`` (branch
        positions).  With a landmark head (trained surrogates) these are the head's: no
        curve is evaluated, so 10^4 designs take milliseconds; otherwise they are where the
        ensemble-mean P(stable) crosses 0.5 on an ``n_grid`` grid along the branch (the
        std from each member's own crossing).  ``fold=True`` adds ``fold_tp_nm``, the
        maximum of the mean TP(s) on the flying branch (a consistency check: it equals the
        onset where stability is lost at the fold).  NaN where no boundary is predicted or
        it lies outside ``tp_range``.  ``in_domain`` and ``in_domain_<name>`` say whether each
        design lies in the training design space (an :class:`OutOfDomainWarning` when one
        does not)."""
        d, _, shape, as_torch = self._parse(designs, need_tp=False)
        res = self._boundaries(d, n_grid)
        if fold:
            s = torch.linspace(0, 1, n_grid)
            y, _ = self._eval(d, 0, s.expand(len(d), n_grid))
            res["fold_tp_nm"] = y[..., self.targets.index("tp_nm")].mean(0).max(-1).values
        lo, hi = tp_range
        for which in ("onset", "end"):
            t = res[f"{which}_tp_nm"]
            bad = (t < lo) | (t > hi)
            for k in list(res):
                if k.startswith(which + "_"):
                    res[k] = torch.where(bad, torch.full_like(res[k], math.nan), res[k])
        res = {k: v.reshape(shape) for k, v in res.items()}
        res.update(self._domain_flags(d, None, shape, "boundaries"))
        return _convert(res, as_torch)

    def _boundaries(self, d: torch.Tensor, n_grid: int) -> dict:
        if hasattr(self.model, "landmarks"):
            return self._calibrated(self._landmark_boundaries(d))
        return self._calibrated(self._crossing_boundaries(d, n_grid))

    def member_boundaries(self, d: torch.Tensor) -> dict:
        """Each member's boundaries from the landmark head: {``onset_tp_nm``, ...: (K, U)}
        for physical designs ``d`` (U, n_design)."""
        with torch.inference_mode():
            lmk = self.model.landmarks(d)  # (K, U, n_landmarks)
        return {f"{which}_{t}": lmk[..., j] for which, b in (("onset", 0), ("end", 1))
                for t, j in PINS[b][0]["targets"].items()}  # a branch's first pin is its boundary

    def member_points(self, d: torch.Tensor, branch: int, s: torch.Tensor) -> torch.Tensor:
        """Each member's targets (K, U, T) at designs ``d`` (U, n_design) on ``branch`` at
        positions ``s`` (U,), on the curves the predictions use (pinned to the member's
        landmarks)."""
        return self._eval(d, branch, s[:, None])[0][:, :, 0]

    def _landmark_boundaries(self, d: torch.Tensor) -> dict:
        """The landmark head's boundaries: mean and spread over the members (the curves are
        pinned to them, so P(stable) along a branch crosses 0.5 exactly there)."""
        out = {}
        for k, v in self.member_boundaries(d).items():
            out[k], out[f"{k}_std"] = v.mean(0), pop_std(v)
        for which, b in (("onset", 0), ("end", 1)):
            out[f"{which}_s"] = torch.full((len(d),), PINS[b][0]["s"])
        return out

    def _crossing_boundaries(self, d: torch.Tensor, n_grid: int) -> dict:
        """Boundaries where the mean P(stable) crosses 0.5 (models without a landmark head)."""
        u = len(d)
        s = torch.linspace(0, 1, n_grid)
        i_tp, i_ds = self.targets.index("tp_nm"), self.targets.index("min_spacing_nm")
        out = {}
        for b, which in ((0, "onset"), (1, "end")):
            y, logit = self._eval(d, b, s.expand(u, n_grid))
            p_m = torch.sigmoid(logit)  # (K, U, M)
            cands = {"mean": p_m.mean(0, keepdim=True), "members": p_m}
            cross = {}
            for key, p in cands.items():
                unstable = p < 0.5
                m = n_grid
                if b == 0:  # first fall, scanning up from s = 0
                    idx = torch.where(unstable.any(-1), unstable.float().argmax(-1), torch.full(p.shape[:2], -1))
                    j0 = idx - 1  # the segment (j0, j0 + 1) that goes from stable to unstable
                else:  # scanning down from s = 1: the highest unstable grid point
                    rev = unstable.flip(-1)
                    last = m - 1 - rev.float().argmax(-1)
                    idx = torch.where(unstable.any(-1), last, torch.full(p.shape[:2], -1))
                    j0 = idx  # segment (idx, idx + 1) from unstable to stable
                valid = (idx >= 0) & (j0 >= 0) & (j0 < m - 1)
                j0c = j0.clamp(0, m - 2)
                pa = p.gather(-1, j0c[..., None])[..., 0]
                pb = p.gather(-1, (j0c + 1)[..., None])[..., 0]
                w = ((pa - 0.5) / (pa - pb)).clamp(0, 1)
                sc = s[j0c] + w * (s[j0c + 1] - s[j0c])
                cross[key] = torch.where(valid, sc, torch.full_like(sc, math.nan))
            s_mean = cross["mean"][0]  # (U,)
            ym, _ = self._eval(d, b, torch.nan_to_num(s_mean, nan=0.0)[:, None])
            tp_mean, ds_mean = ym[:, :, 0, i_tp].mean(0), ym[:, :, 0, i_ds].mean(0)
            s_mem = cross["members"]  # (K, U)
            k = s_mem.shape[0]
            y_own = torch.full((k, u, 2), math.nan)
            for i in range(k):
                yi, _ = self._eval(d, b, torch.nan_to_num(s_mem[i], nan=0.0)[:, None])
                y_own[i, :, 0], y_own[i, :, 1] = yi[i, :, 0, i_tp], yi[i, :, 0, i_ds]
            y_own[torch.isnan(s_mem)] = math.nan
            nan = torch.isnan(s_mean)
            out[f"{which}_s"] = s_mean
            out[f"{which}_tp_nm"] = torch.where(nan, torch.full_like(tp_mean, math.nan), tp_mean)
            out[f"{which}_tp_nm_std"] = nanstd(y_own[..., 0])
            out[f"{which}_min_spacing_nm"] = torch.where(nan, torch.full_like(ds_mean, math.nan), ds_mean)
            out[f"{which}_min_spacing_nm_std"] = nanstd(y_own[..., 1])
        return out


def _np(v):
    return np.asarray(v, dtype=np.float64)


def _convert(obj, as_torch: bool):
    if isinstance(obj, dict):
        return {k: _convert(v, as_torch) for k, v in obj.items()}
    if isinstance(obj, torch.Tensor) and not as_torch:
        a = obj.numpy()
        return a.astype(np.float64) if a.dtype == np.float32 else a
    return obj


def _json_default(o):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, (np.ndarray, tuple)):
        return list(o)
    raise TypeError(f"not JSON serializable: {type(o).__name__}")
