"""The landmarks: the points of each design the surrogate learns with its own head, and
how the branch curves are pinned to them.

A design's landmarks are its stability boundaries (the onset: the flying branch's fold;
the end: where the contact branch, followed down in TP, loses stability) and the sweep's
two ends (start: the flying state at the low end of the TP range; top: the contact state
at its top), each as TP and d*, the attitude at the start (fh, pitch, roll: on a skewed
disk d* there is the minimum over trailing-edge corners, which the attitude gives exactly
through the slider's surface) and the fold law's coefficients c and e (d* - d*_A = c
sqrt(TP_A - TP) + e (TP_A - TP) near the onset: :func:`fold_law_coefficients`).  This module
holds all that is said about them: their
names, which are fitted in log and which get a learned residual (:data:`LANDMARKS`,
:data:`LANDMARK_LOG`, :data:`LANDMARK_RESIDUAL`), where they sit along the branch
coordinate (:data:`FLYING_KNOTS`, :data:`CONTACT_KNOTS`), the table of them read from a
dataset (:func:`landmark_table`, with :func:`first_loss_row`), the baseline the head starts
from (polynomials, kinks and kriging, chosen by cross-validation: :func:`landmark_baseline`)
and the pins that make each member's curves pass through its landmarks (:func:`pin_curves`).
"""

from __future__ import annotations

import itertools

import numpy as np
import torch

from surrogate import kriging

# the points learned per design, and which are fitted in log (TP > 0 at onset and end): the
# boundaries (onset: the flying branch's fold; end: where the contact branch, followed down
# in TP, loses stability) and the sweep's two ends (start: the flying state at the low end
# of the TP range, e.g. the fly height with the heater off; top: the contact state at the
# top of the range), to which the branch curves are pinned; the fold's own law: near
# the onset the stable flying state has d* - d*_A = c sqrt(TP_A - TP) + e (TP_A - TP) (a
# regular fold, to second order), c = ``onset_fold_coef`` (nm^1/2) and e = ``onset_fold_lin``,
# fitted per design to the traced points within FOLD_LAW_BAND of the onset's TP
# (:func:`fold_law_coefficients`); and the start's attitude (fh at the transducer, pitch,
# roll), to which the flying branch is pinned too (and from which, with the slider's
# surface, d* there follows: ``surrogate.Surrogate._eval``)
LANDMARKS = ("onset_tp_nm", "onset_min_spacing_nm", "end_tp_nm", "end_min_spacing_nm",
             "start_tp_nm", "start_min_spacing_nm", "top_tp_nm", "top_min_spacing_nm", "onset_fold_coef",
             "onset_fold_lin", "start_fh_transducer_nm", "start_pitch_urad", "start_roll_urad",
             "onset_fold_3", "onset_fold_4")
LANDMARK_LOG = (True, False, True, False, False, False, False, False, False, False, False, False, False, False,
                False)
START_ATTITUDE = ("fh_transducer_nm", "pitch_urad", "roll_urad")  # the start_* landmarks' targets
# The fold law's coefficients, of (TP_A - TP)^(k/2), k = 1, 2, ...: a law of n terms has the
# first n (a model has the landmarks :func:`model_landmarks` of its number of terms)
FOLD_LAW_TERMS = ("onset_fold_coef", "onset_fold_lin", "onset_fold_3", "onset_fold_4")
# The band below the onset (a fraction of its TP) the fold law is fitted in and applied in,
# and its number of terms, unless the data say otherwise (``--data.fold_law_band``,
# ``--data.fold_law_terms``).  The two-term law fits femto-six's traced states within 15 % of
# the onset to 0.016 nm (max), the one-term law (e = 0) only within 2.5 % (0.02 nm; 0.13-0.35
# nm 5-15 % below it); four terms fit femto-small's whole stable flying branch (band 1) to
# 0.009 nm, but not femto-six's, whose d* has kinks at low TP where the minimum changes corners
FOLD_LAW_BAND = 0.15
FOLD_LAW_DEFAULT_TERMS = 2
# the band of a model from before the law's second term (its c is the one-term fit within it)
FOLD_LAW_BAND_ONE_TERM = 0.05
# the law is applied only where the head's baseline fits c to this fraction of its mean (rms)
FOLD_LAW_MAX_RESIDUAL = 0.05
# the baseline's robust fit (:func:`landmark_baseline`): residuals beyond this many robust
# standard deviations count linearly (Huber), and its candidates are tried only with at least
# this many designs per coefficient
HUBER_THRESHOLD = 2.0
KINK_MIN_DESIGNS_PER_TERM = 2
SELECT_MARGIN = 0.05  # the cross-validated error a richer candidate must save
# the kriging candidate (a linear trend and a Gaussian process, :mod:`surrogate.kriging`) is
# tried with at least this many designs (below, the polynomial's few terms are the safer fit)
GP_MIN_DESIGNS = 40
# and it must save the margin and this much of the cross-validated error (normalized units: an
# exact polynomial's error is its ridge's, whose few percent a process would save to no purpose)
GP_MIN_GAIN = 1e-3
# and a process on a robust trend fits only the residuals within this many robust standard deviations
GP_OUTLIER_CUT = 3.0
# the landmarks whose residual the landmark head's MLP learns; the sweep's ends are the
# polynomial baseline alone (a quadratic in the log design misses the shipped designs'
# start d* by 1e-4 nm and top d* by 3e-3 nm, leave-one-out), so the MLP and its loss are
# the boundaries' only
LANDMARK_RESIDUAL = ("onset_tp_nm", "onset_min_spacing_nm", "end_tp_nm", "end_min_spacing_nm")


# where the landmarks of a branch sit in ``branch_frac``: flying (TP = 0, fold, end of the
# trace); contact (low-TP end of the trace, loss of stability going down, jump point, top)
FLYING_KNOTS = (0.0, 0.5, 1.0)
CONTACT_KNOTS = (0.0, 0.05, 0.5, 1.0)


def first_loss_row(bounds: dict, design_id, kind: str) -> int | None:
    """The row of a dataset's boundaries table where branch ``kind`` (``"flying"``,
    ``"contact_down"``, ...) of design ``design_id`` first loses stability (stable before,
    unstable after, in the direction it was traced), or None: the onset on ``"flying"``,
    the end on ``"contact_down"``."""
    r = np.flatnonzero((bounds["design_id"] == design_id) & (bounds["branch_kind"] == kind)
                       & bounds["stable_before"].astype(bool) & ~bounds["stable_after"].astype(bool))
    return int(r[0]) if len(r) else None


def check_fold_law(terms: int, band: float) -> None:
    """ValueError naming a bad fold-law setting: ``terms`` 1..4, ``band`` in (0, 1]."""
    model_landmarks(terms)
    if not (isinstance(band, (int, float)) and 0.0 < band <= 1.0):
        raise ValueError(f"fold_law_band must be in (0, 1] (a fraction of the onset's TP), got {band!r}")


def model_landmarks(fold_law_terms: int = FOLD_LAW_DEFAULT_TERMS) -> tuple[str, ...]:
    """The landmarks of a model whose fold law has ``fold_law_terms`` terms (1-4): the
    :data:`LANDMARKS` up to the start's attitude, and the law's coefficients past the second."""
    if not isinstance(fold_law_terms, int) or fold_law_terms not in range(1, len(FOLD_LAW_TERMS) + 1):
        raise ValueError(f"fold_law_terms must be 1..{len(FOLD_LAW_TERMS)}, got {fold_law_terms!r}")
    base = LANDMARKS[:LANDMARKS.index("start_roll_urad") + 1]
    return base + FOLD_LAW_TERMS[2:fold_law_terms]


def landmark_table(pts: dict, bounds: dict, parameters, fold_law_band: float = FOLD_LAW_BAND,
                   fold_law_terms: int = FOLD_LAW_DEFAULT_TERMS) -> dict:
    """One row per design of ``pts`` (with ``branch_frac``): ``design_id``, the design
    ``parameters`` and the :data:`LANDMARKS`: from the dataset's boundaries the first loss
    of stability on the flying branch (onset) and on ``contact_down`` (end); from its points
    the flying branch's first (start, ``branch_frac`` 0) and ``contact_up``'s last (top,
    ``branch_frac`` 1) with the start's attitude (:data:`START_ATTITUDE`, where ``pts`` has
    those columns), and the fold law's ``fold_law_terms`` coefficients
    (:func:`fold_law_coefficients`, from the stable flying points within ``fold_law_band`` of
    the onset's TP, at least two more than the terms; the other :data:`FOLD_LAW_TERMS` NaN).
    NaN where a design has none."""
    ids = np.unique(pts["design_id"])
    first = np.array([np.flatnonzero(pts["design_id"] == i)[0] for i in ids], dtype=int)
    out = {"design_id": ids, **{p: np.asarray(pts[p][first], float) for p in parameters}}
    for which, kind in (("onset", "flying"), ("end", "contact_down")):
        tp, ds = np.full(len(ids), np.nan), np.full(len(ids), np.nan)
        for j, i in enumerate(ids):
            r = first_loss_row(bounds, i, kind)
            if r is not None:
                tp[j], ds[j] = bounds["tp_nm"][r], bounds["min_spacing_nm"][r]
        out[f"{which}_tp_nm"], out[f"{which}_min_spacing_nm"] = tp, ds
    att = {a: np.full(len(ids), np.nan) for a in START_ATTITUDE}
    for which, kind, pick in (("start", "flying", np.argmin), ("top", "contact_up", np.argmax)):
        tp, ds = np.full(len(ids), np.nan), np.full(len(ids), np.nan)
        for j, i in enumerate(ids):
            r = np.flatnonzero((pts["design_id"] == i) & (pts["branch_kind"] == kind))
            if len(r):
                k = r[pick(pts["branch_frac"][r])]
                tp[j], ds[j] = pts["tp_nm"][k], pts["min_spacing_nm"][k]
                if which == "start":
                    for a in START_ATTITUDE:
                        if a in pts:
                            att[a][j] = pts[a][k]
        out[f"{which}_tp_nm"], out[f"{which}_min_spacing_nm"] = tp, ds
    for a in START_ATTITUDE:
        out[f"start_{a}"] = att[a]
    check_fold_law(fold_law_terms, fold_law_band)
    n = fold_law_terms
    coef = np.full((len(ids), len(FOLD_LAW_TERMS)), np.nan)
    for j, i in enumerate(ids):
        ta, da = out["onset_tp_nm"][j], out["onset_min_spacing_nm"][j]
        if not np.isfinite(ta):
            continue
        r = np.flatnonzero((pts["design_id"] == i) & (pts["branch_kind"] == "flying") & pts["stable"].astype(bool)
                           & (pts["tp_nm"] < ta) & (pts["tp_nm"] >= (1 - fold_law_band) * ta))
        if len(r) >= n + 2:
            coef[j, :n] = fold_law_coefficients(pts["tp_nm"][r], pts["min_spacing_nm"][r], ta, da, n)
    for k, name in enumerate(FOLD_LAW_TERMS):
        out[name] = coef[:, k]
    return out


def fold_law_coefficients(tp, ds, onset_tp: float, onset_ds: float, terms: int = 2) -> tuple[float, ...]:
    """Least-squares coefficients a_1..a_n (n = ``terms``) of d* - d*_A = sum_k a_k (TP_A -
    TP)^(k/2) over stable flying states (TP < TP_A) below a fold at (TP_A, d*_A): c = a_1 and
    e = a_2 of the two-term law; NaN where the states do not determine them all."""
    u = np.maximum(onset_tp - np.asarray(tp, float), 0.0)
    a = np.stack([u ** (k / 2) for k in range(1, terms + 1)], 1)
    if np.linalg.matrix_rank(a) < terms:
        return (float("nan"),) * terms
    return tuple(float(v) for v in np.linalg.lstsq(a, np.asarray(ds, float) - onset_ds, rcond=None)[0])


def fold_law_spec(names, record: dict | None = None) -> dict:
    """{"band", "terms"} of a model's fold law: its ``record`` (the normalization's
    ``fold_law``), or for a model from before it was recorded, by its landmark ``names``: two
    terms within :data:`FOLD_LAW_BAND` where it has ``onset_fold_lin``, else one within
    :data:`FOLD_LAW_BAND_ONE_TERM` (the band its c was fitted in)."""
    if record is not None:
        return {"band": float(record["band"]), "terms": int(record["terms"])}
    if "onset_fold_lin" in names:
        return {"band": FOLD_LAW_BAND, "terms": 2}
    return {"band": FOLD_LAW_BAND_ONE_TERM, "terms": 1}


def fold_law_value(gap, coefs):
    """sum_k coefs[k-1] gap^(k/2): the fold law's d* - d*_A at ``gap`` = TP_A - TP >= 0 (numpy
    or torch, coefficients broadcast against ``gap``)."""
    return sum(c * gap ** ((k + 1) / 2) for k, c in enumerate(coefs))


def _signed(name: str) -> bool:
    """Whether design parameter ``name`` may take either sign (a skew angle: its feature is itself, not its log)."""
    from physics.design import BY_NAME

    return name in BY_NAME and BY_NAME[name].sign == "any"


def design_value(name: str, feature: float) -> float:
    """The value of design parameter ``name`` whose :func:`design_features` feature is ``feature``."""
    return float(feature) if _signed(name) else float(np.exp(feature))


def kink_places(names, kink_axis, kink_at, d_mean, d_std) -> dict:
    """Where the baseline's kinks (:func:`landmark_baseline`'s ``l_kink_axis`` (n_design,
    n_landmarks) and ``l_kink_at``, in the normalized features ``(feature - d_mean) / d_std``
    of the design parameters ``names``) lie in physical units: {landmark column: (design
    parameter, value)}, for the columns that have one."""
    axis, at = np.asarray(kink_axis, float), np.asarray(kink_at, float)
    out = {}
    for j in np.flatnonzero(np.any(axis != 0, axis=0)):
        i = int(np.argmax(np.abs(axis[:, j])))
        out[int(j)] = (names[i], design_value(names[i], at[j] / axis[i, j] * d_std[i] + d_mean[i]))
    return out


def design_features(names, d):
    """The landmark head's design features (numpy or torch, (..., len(names))): the log of
    each parameter, but a signed one (``sign`` "any" in :data:`physics.design.PARAMETER_TABLE`:
    a skew angle) as it is."""
    signed = [_signed(n) for n in names]
    if isinstance(d, torch.Tensor):
        if not any(signed):
            return torch.log(d)
        mask = torch.tensor(signed)
        return torch.where(mask, d, torch.log(torch.where(mask, torch.ones_like(d), d)))
    d = np.asarray(d, dtype=np.float64)
    if not any(signed):
        return np.log(d)
    mask = np.array(signed)
    return np.where(mask, d, np.log(np.where(mask, 1.0, d)))


def fold_law_powers(names, spec: dict | None = None) -> np.ndarray:
    """Per landmark of ``names``: the power p of the onset's TP that the fold law's coefficient
    is fitted times (a_k TP_A^(k/2): its term's d* at TP = 0, in nm), 0 for the others.  Only a
    law of more than two terms (``spec``, :func:`fold_law_spec`) over a wide band is fitted so:
    its coefficients are of powers up to (TP_A - TP)^2, and a small error in a_4 at TP_A = 38
    nm is 1444 times as much d* at TP = 0 (femto-small's test design 10: 0.25 nm off fitted
    as a_k, leave-one-out over the traced designs 0.002 nm mean fitted as a_k TP_A^(k/2))."""
    spec = spec or fold_law_spec(names)
    on = FOLD_LAW_TERMS[:spec["terms"]] if spec["terms"] > 2 else ()
    return np.array([(FOLD_LAW_TERMS.index(n) + 1) / 2 if n in on else 0.0 for n in names])


def landmark_transform(values: np.ndarray, names=None, fold_law: dict | None = None) -> np.ndarray:
    """(..., n_landmarks) landmarks ``names`` (default: the :data:`LANDMARKS` in order) -> the
    space they are fitted in: log TP at onset and end, and a wide fold law's coefficients
    times TP_A^p (:func:`fold_law_powers`; the model undoes it with its own TP_A)."""
    v = np.array(values, dtype=np.float64, copy=True)
    names = LANDMARKS[:v.shape[-1]] if names is None else tuple(names)
    power = fold_law_powers(names, fold_law)
    if power.any():
        ta = v[..., names.index("onset_tp_nm")]
        v[..., power > 0] *= ta[..., None] ** power[power > 0]
    for i, name in enumerate(names):
        if LANDMARK_LOG[LANDMARKS.index(name)]:
            v[..., i] = np.log(np.maximum(v[..., i], 1e-6))
    return v


def poly_terms(n: int, degree: int) -> list[tuple[int, ...]]:
    """Monomials of ``n`` variables up to ``degree``, as index tuples (``()`` = 1)."""
    return [c for d in range(degree + 1) for c in itertools.combinations_with_replacement(range(n), d)]


def poly_features(z, degree: int):
    """(..., n) -> (..., n_terms) monomials of :func:`poly_terms` (numpy or torch)."""
    xp = torch if isinstance(z, torch.Tensor) else np
    one = xp.ones_like(z[..., 0]) if z.shape[-1] else xp.ones(z.shape[:-1], dtype=z.dtype)
    cols = []
    for c in poly_terms(z.shape[-1], degree):
        col = one
        for i in c:
            col = col * z[..., i]
        cols.append(col)
    return xp.stack(cols, -1)


def _lsq(f: np.ndarray, y: np.ndarray, ridge: float, wt: np.ndarray | None = None) -> np.ndarray:
    """(Weighted) ridge least squares, no penalty on the first column (the constant)."""
    fw = f if wt is None else f * wt[:, None]
    pen = ridge * np.eye(f.shape[1])
    pen[0, 0] = 0.0
    return np.linalg.solve(fw.T @ f + pen, fw.T @ y)


def _huber_fit(f: np.ndarray, y: np.ndarray, ridge: float, iterations: int = 15) -> tuple[np.ndarray, float]:
    """Huber regression by iteratively reweighted least squares (threshold
    :data:`HUBER_THRESHOLD` robust standard deviations of the residuals, from their median
    absolute deviation): the coefficients and the Huber loss at them."""
    wt = np.ones(len(y))
    for _ in range(iterations):
        w = _lsq(f, y, ridge, wt)
        r = np.abs(f @ w - y)
        k = HUBER_THRESHOLD * max(1.4826 * float(np.median(r)), 1e-9)
        wt = np.minimum(1.0, k / np.maximum(r, 1e-300))
    return w, float(np.sum(np.where(r < k, 0.5 * r**2, k * r - 0.5 * k * k)))


def _kink_features(f: np.ndarray, dn: np.ndarray, axis: int, at: float) -> np.ndarray:
    """The polynomial features ``f`` and the kink's: (1, z) |z_axis - at|."""
    return np.concatenate([f, poly_features(dn, 1) * np.abs(dn[:, axis] - at)[:, None]], 1)


def _find_kink(f: np.ndarray, dn: np.ndarray, y: np.ndarray, ridge: float) -> tuple[int, float]:
    """The input axis and the place along it of the kink that fits ``y`` best (Huber loss,
    :func:`_huber_fit`): 25 places from the 5th to the 95th percentile of each varying input,
    refined by a bounded scalar search around the best."""
    from scipy.optimize import minimize_scalar

    best = (np.inf, 0, 0.0)
    for j in np.flatnonzero(np.ptp(dn, axis=0) > 0):
        grid = np.linspace(*np.quantile(dn[:, j], [0.05, 0.95]), 25)
        loss = [_huber_fit(_kink_features(f, dn, j, c), y, ridge)[1] for c in grid]
        i = int(np.argmin(loss))
        r = minimize_scalar(lambda c: _huber_fit(_kink_features(f, dn, j, c), y, ridge)[1],  # noqa: B023
                            bounds=(grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]), method="bounded",
                            options={"xatol": 1e-3})
        if r.fun < best[0]:
            best = (float(r.fun), int(j), float(r.x))
    return best[1], best[2]


def _cv_mae(f: np.ndarray, y: np.ndarray, robust: bool, ridge: float, folds: int = 5) -> float:
    """Mean absolute error of the fit of ``y`` on the features ``f`` over ``folds``-fold cross-validation."""
    err = np.empty(len(y))
    for k in range(folds):
        te = np.arange(len(y)) % folds == k
        w = _huber_fit(f[~te], y[~te], ridge)[0] if robust else _lsq(f[~te], y[~te], ridge)
        err[te] = np.abs(f[te] @ w - y[te])
    return float(err.mean())


# a cross-validated candidate fit may have at most this many terms per design
_MAX_TERMS_PER_DESIGN = 0.8


def _select_smooth(z: np.ndarray, y: np.ndarray, n_var: int, max_degree: int,
                   ridge: float) -> tuple[int, bool, np.ndarray, float]:
    """The smooth fit of :func:`landmark_baseline`'s selection: over the degrees 1 ..
    ``max_degree`` that keep below :data:`_MAX_TERMS_PER_DESIGN` terms per design, least
    squares then Huber at each, simplest first, a candidate replacing the one kept only if
    its 5-fold cross-validated mean absolute error is lower by :data:`SELECT_MARGIN`.
    Returns (degree, robust, its features, its error)."""
    best = None
    for d in range(1, max_degree + 1):
        if d > 1 and not len(poly_terms(n_var, d)) < _MAX_TERMS_PER_DESIGN * len(y):
            break
        f = poly_features(z, d)
        for robust in (False, True):
            score = _cv_mae(f, y, robust, ridge)
            if best is None or score < (1 - SELECT_MARGIN) * best[3]:
                best = (d, robust, f, score)
    return best


def landmark_baseline(dn: np.ndarray, ln: np.ndarray, max_degree: int, ridge: float = 1e-4,
                      select: bool = True, plain=(), kriging_candidates: bool = True) -> dict:
    """The landmark head's baseline: per normalized landmark (columns of ``ln``, NaN = none)
    a fit over the normalized log design ``dn``, in closed form.

    * A polynomial of the highest degree <= ``max_degree`` with no more terms (in the inputs
      that vary) than designs having that landmark (so 5 designs of three parameters get a
      linear fit, 10 a full quadratic), with a small ridge on all but the constant (which
      also zeroes the terms of a constant input): ordinary least squares.
    * With ``select`` and enough designs (:data:`KINK_MIN_DESIGNS_PER_TERM` per coefficient of
      a linear fit with a kink), the fit is chosen by 5-fold cross-validated mean absolute
      error instead (:func:`_select_smooth`): the **degree** (1 .. ``max_degree``, below
      :data:`_MAX_TERMS_PER_DESIGN` terms per design) and least squares or Huber regression
      (a few designs of another regime -- the S-curve ends of femto-six -- no longer pull
      the rest), simplest first, a richer candidate kept only if it saves
      :data:`SELECT_MARGIN` of the error (femto-six's onset TP: quartic, held out 0.046 ->
      0.023 nm against the cubic Huber fit; with ``max_degree`` the cap).  Then, where the
      designs allow (:data:`KINK_MIN_DESIGNS_PER_TERM` per coefficient), that plus a
      **kink**, (a + b . z) |z_j - c| for the input j and place c that fit best
      (:func:`_find_kink`): the baseline is then the larger (or smaller) of two smooth fits
      that meet along z_j = c.  A kink must beat (by the margin) the smooth fit chosen and
      the Huber fits of one and two degrees more, where the designs allow them: a bend that
      more curvature fits as well is no kink (femto-small's onset, smooth in the lubricant
      and the steepness, keeps its smooth fit: a quintic predicts it 7x better than the
      kink).  That is the shape of a landmark
      decided by the higher of two mirror-image folds, or by the lower of two corners: on a
      mirror-symmetric slider whose skew changes sign across the disk (femto-six's radius),
      the contact end's TP is V-shaped in the skew, and the flying state's minimum spacing
      at TP = 0 switches trailing-edge corners (held out: end TP 0.69 -> 0.21 nm, start d*
      0.131 -> 0.014 nm; ``benchmarks/landmark_kinks.py``).

    * With ``kriging_candidates``, where there are :data:`GP_MIN_DESIGNS` (up to :data:`surrogate.kriging.MAX_DESIGNS`),
      **kriging** (:mod:`surrogate.kriging`, a trend and a Gaussian process of its residuals)
      replaces the fit chosen so far if it saves the margin of the cross-validated error and
      :data:`GP_MIN_GAIN`: of two candidates, a linear trend and a process of all its
      residuals (a landmark smooth in many inputs wants more resolution than a polynomial's
      few terms: femto-six's onset TP, held out, 0.023 -> 0.008 nm against the quartic), or
      the fit chosen (kink and Huber weights included) and a process of its inliers'
      residuals only, within :data:`GP_OUTLIER_CUT` robust standard deviations (the end TP
      keeps its V and its S-curve designs stay set aside: median 0.056 -> 0.020 nm).

    The landmarks ``plain`` (column indices) get the plain fit, without the choice: the
    coefficients of a fold law of more than two terms, collinear in their powers of TP_A - TP,
    whose sum is the physical quantity, not each alone (least squares with the same terms and
    ridge for each is least squares of the sum; a Huber fit or a kink of each is not).

    Returns ``l_poly`` (n_terms(max_degree), n_landmarks), the kink's ``l_kink_axis`` (one-hot
    (n_design, n_landmarks), zero where none), ``l_kink_at`` (n_landmarks) and ``l_kink_w``
    ((1 + n_design, n_landmarks)), the kriging fits' ``l_gp_z`` (the designs, (n, n_design);
    none if no landmark has a process), ``l_gp_scale`` ((n_design, n_landmarks), zero where
    none) and ``l_gp_weight`` ((n, n_landmarks)) for :func:`baseline_value`, ``l_fit`` (per landmark "ls"
    (the plain fit), "ls degree <d>", "huber degree <d>" or "huber degree <d>+kink: input
    <index> at <c>", "kriging on <the trend's fit>[, inliers]: length scales ...") and ``l_res`` (the residuals' RMS per
    landmark, the scale of the head's correction, at least 1e-3)."""
    n_d = dn.shape[1]
    terms = poly_terms(n_d, max_degree)
    n_l = ln.shape[1]
    w = np.zeros((len(terms), n_l))
    axis, at, kink_w = np.zeros((n_d, n_l)), np.zeros(n_l), np.zeros((n_d + 1, n_l))
    gp_z = np.where(np.isfinite(dn), dn, 0.0)  # the kriging fits' designs, weights, inverse length scales
    gp_weight, gp_scale = np.zeros((len(dn), n_l)), np.zeros((n_d, n_l))
    res, fits = np.ones(n_l), ["none"] * n_l
    for j in range(n_l):
        ok = np.isfinite(ln[:, j]) & np.all(np.isfinite(dn), 1)
        if not ok.any():
            continue
        z, y = dn[ok], ln[ok, j]
        n_var = int(np.sum(np.ptp(z, axis=0) > 0))  # a constant input adds no information
        enough = ok.sum() >= KINK_MIN_DESIGNS_PER_TERM * (len(poly_terms(n_var, 1)) + n_var + 1)
        if j in plain or not (select and enough):
            deg = max(d for d in range(max_degree + 1) if len(poly_terms(n_var, d)) <= ok.sum())
            f = poly_features(z, deg)
            coef, fits[j] = _lsq(f, y, ridge), "ls"
        else:
            deg, robust, f, score = _select_smooth(z, y, n_var, max_degree, ridge)
            coef = _huber_fit(f, y, ridge)[0] if robust else _lsq(f, y, ridge)
            fits[j] = f"{'huber' if robust else 'ls'} degree {deg}"
            kink = None
            if ok.sum() >= KINK_MIN_DESIGNS_PER_TERM * (len(poly_terms(n_var, deg)) + n_var + 1):
                ax, c = _find_kink(f, z, y, ridge)
                kinked = _cv_mae(_kink_features(f, z, ax, c), y, True, ridge)
                # a kink, not curvature: it must beat the smooth fit chosen and the smooth fits of
                # up to two degrees more where the designs allow them (those are not used)
                smooth = [score] + [_cv_mae(poly_features(z, d), y, True, ridge) for d in (deg + 1, deg + 2)
                                    if len(poly_terms(n_var, d)) < _MAX_TERMS_PER_DESIGN * ok.sum()]
                if kinked < (1 - SELECT_MARGIN) * min(smooth):
                    full = _huber_fit(_kink_features(f, z, ax, c), y, ridge)[0]
                    coef, kink_w[:, j], axis[ax, j], at[j] = full[:f.shape[1]], full[f.shape[1]:], 1.0, c
                    fits[j] = f"huber degree {deg}+kink: input {ax} at {c:+.3f}"
                    score, robust, kink = kinked, True, (ax, c)
            if kriging_candidates and GP_MIN_DESIGNS <= ok.sum() <= kriging.MAX_DESIGNS:
                def chosen(q, deg=deg, kink=kink):
                    fq = poly_features(q, deg)
                    return fq if kink is None else _kink_features(fq, q, *kink)

                gp = min((_kriging_candidate(z, y, ridge, lambda q: poly_features(q, 1), False, False),
                          _kriging_candidate(z, y, ridge, chosen, robust, True)), key=lambda g: g["score"])
                if gp["score"] < min((1 - SELECT_MARGIN) * score, score - GP_MIN_GAIN):
                    lengths = "length scales " + " ".join(f"{1 / s:.2g}" if s > 0 else "-" for s in gp["scale"])
                    if not gp["inliers"]:  # the linear trend
                        coef, axis[:, j], at[j], kink_w[:, j] = gp["trend"], 0.0, 0.0, 0.0
                        fits[j] = f"kriging on ls degree 1: {lengths}"
                    else:  # the fit chosen (the same coefficients) and a process of its inliers' residuals
                        kind, _, place = fits[j].partition(": ")
                        fits[j] = f"kriging on {kind}, inliers: {lengths}" + (f"; {place}" if place else "")
                    gp_scale[:, j], gp_weight[np.flatnonzero(ok)[gp["rows"]], j] = gp["scale"], gp["weight"]
        w[:len(coef), j] = coef  # (poly_terms lists lower degrees first)
        r = y - baseline_value(z, w[:, [j]], max_degree, axis[:, [j]], at[[j]], kink_w[:, [j]],
                               (gp_z[ok], gp_scale[:, [j]], gp_weight[ok][:, [j]]))[:, 0]
        res[j] = max(float(np.sqrt(np.mean(r**2))), 1e-3)
    if not gp_scale.any():  # (no process: no table of designs to keep)
        gp_z, gp_weight = gp_z[:0], gp_weight[:0]
    return {"l_poly_degree": int(max_degree), "l_poly": w.tolist(), "l_res": res.tolist(),
            "l_kink_axis": axis.tolist(), "l_kink_at": at.tolist(), "l_kink_w": kink_w.tolist(), "l_fit": fits,
            "l_gp_z": gp_z.tolist(), "l_gp_scale": gp_scale.tolist(), "l_gp_weight": gp_weight.tolist()}


def _kriging_candidate(z: np.ndarray, y: np.ndarray, ridge: float, features, robust: bool,
                       inliers: bool) -> dict:
    """A kriging fit of :func:`landmark_baseline`: a trend (least squares, or Huber with
    ``robust``, on ``features(z)``) and a Gaussian process of its residuals
    (:mod:`surrogate.kriging`) -- of all of them, or with ``inliers`` only of those within
    :data:`GP_OUTLIER_CUT` robust standard deviations (the designs of another regime the
    Huber trend set aside stay aside: femto-six's S-curve ends) -- with its 5-fold
    cross-validated mean absolute error (the hyperparameters fitted once, to all designs).
    Returns {"trend": its coefficients, "scale", "weight" (of the designs ``rows``), "rows",
    "inliers", "score"}."""
    def fit(zt, yt):
        ft = features(zt)
        return _huber_fit(ft, yt, ridge)[0] if robust else _lsq(ft, yt, ridge)

    def trend(zt, yt):  # (the value function of the trend fitted to zt, yt: for the cross-validation)
        c = fit(zt, yt)
        return lambda q: features(q) @ c

    def rows(r):
        return (np.abs(r) <= GP_OUTLIER_CUT * 1.4826 * np.median(np.abs(r))) if inliers else np.ones(len(r), bool)

    coef = fit(z, y)
    r = y - features(z) @ coef
    keep = rows(r)
    if keep.sum() < GP_MIN_DESIGNS or not np.ptp(r[keep]) > 0:  # (an exact trend: nothing to add)
        return {"score": np.inf}
    hyp = kriging.fit_gp(z[keep], r[keep])
    return {"trend": coef, "scale": hyp["scale"], "weight": kriging.gp_weights(z[keep], r[keep], hyp),
            "rows": np.flatnonzero(keep), "inliers": inliers, "score": kriging.gp_cv_mae(z, y, trend, hyp, rows)}


def baseline_value(z, l_poly, degree: int, kink_axis, kink_at, kink_w, gp=None):
    """The baseline of :func:`landmark_baseline` at normalized log designs z (..., n_design)
    (numpy or torch; the coefficients as arrays of the same kind, or stacked per member:
    (K, ...) with z (K, N, n_design)): poly(z) l_poly + ((1, z) kink_w) |z kink_axis - kink_at|
    + the kriging fits' processes, ``gp`` = (l_gp_z, l_gp_scale, l_gp_weight)
    (:func:`surrogate.kriging.gp_value`; None: none)."""
    out = poly_features(z, degree) @ l_poly + (poly_features(z, 1) @ kink_w) * abs(z @ kink_axis - kink_at)
    if gp is not None and np.prod(gp[0].shape):  # (none: an empty table)
        out = out + kriging.gp_value(z, *gp)
    return out


# How each branch is pinned to the landmark head: per branch a list of pins, the boundary
# first (onset: the flying branch's fold; end: the contact branch's loss of stability), then
# the sweep's end on that branch (start: the flying state at the low end of the TP range,
# s = 0; top: the contact state at its top, s = 1).  Each pin: the landmark's position
# ``s`` and the knots around it (the bump's support), target -> column of LANDMARKS,
# whether TP is stationary there (the onset is the fold of the flying branch: dTP/ds = 0)
# and whether P(stable) = 1/2 there (the boundaries).
_H = 0.01  # half-step of the central difference for dTP/ds at the fold


def _pin_spec(at, knots, which, stationary, boundary, fold_law=False, attitude=()):
    """A pin at ``at`` to the landmarks ``which``_tp_nm and ``which``_min_spacing_nm (and
    ``which``_<t> for the targets t in ``attitude``; and, ``fold_law``, the fold's
    coefficient ``onset_fold_coef``: a stationary pin's, the law uses its slope correction)."""
    if fold_law and not stationary:
        raise ValueError("the fold law needs a stationary pin (the fold)")
    return {"s": at, "knots": knots, "stationary": stationary, "boundary": boundary,
            "fold_law": LANDMARKS.index("onset_fold_coef") if fold_law else None,
            "targets": {t: LANDMARKS.index(f"{which}_{t}") for t in ("tp_nm", "min_spacing_nm", *attitude)},
            "probe": [at, at - _H, at + _H] if stationary else [at]}  # where the network is also evaluated


# The end pins act over a short stretch of the branch coordinate only: the network's error
# at the ends is local, and the width keeps TP(s) monotone at the top, where the raw curve
# can miss the end value by ~1 nm.
_END_PIN_WIDTH = 0.1
START_PIN_STRETCH = _END_PIN_WIDTH  # where the start pin acts on the flying branch (s below it)
# The onset pin likewise acts within this distance of the fold only: the network rounds the
# fold's peak off (its TP there is 0.1-0.4 nm below the head's onset on femto-small's test
# designs) while the branch below is not off by as much, and a bump reaching down to TP = 0
# carried that peak correction onto the whole stable flying branch (chosen on the
# validation designs: the stable state's d* error 0.033 -> 0.031 nm on femto-small's,
# 0.144 -> 0.119 on the six-parameter set's; 0.10 is a little better still there but
# moves the six-parameter fold of the mean curve from 0.060 to 0.074 nm off the onset)
_ONSET_PIN_WIDTH = 0.15
# The fold law acts within this distance of the fold (the network rounds the peak of TP(s)
# off, so just below the onset its state lies too far from the fold; chosen on femto-small's
# validation designs: 0.04 / 0.05 / 0.08 gave stable-state errors 0.0226 / 0.0219 / 0.0238 nm)
_FOLD_LAW_HALF_WIDTH = 0.05
# How the fold law shapes TP(s) at the fold (a model's ``fold_shape``, chosen per model on
# its members' validation designs at training: surrogate.training.choose_fold_shape):
# "additive" corrects the curvature at the fold only, "blend" replaces the curve near it by
# the law's parabola (see pin_curves).  A model saved without the choice gets the first.
FOLD_SHAPE_MODES = ("additive", "blend")
DEFAULT_FOLD_SHAPE = {"mode": "additive", "half_width": _FOLD_LAW_HALF_WIDTH}
FOLD_SHAPE_CANDIDATES = (DEFAULT_FOLD_SHAPE, {"mode": "blend", "half_width": 0.02},
                         {"mode": "blend", "half_width": 0.03}, {"mode": "blend", "half_width": 0.05})


def check_fold_shape(shape) -> dict:
    """``shape`` as {"mode", "half_width"} (None: :data:`DEFAULT_FOLD_SHAPE`), or a
    ValueError naming the bad value (a model file's ``fold_shape`` is read through this)."""
    if shape is None:
        return dict(DEFAULT_FOLD_SHAPE)
    if not isinstance(shape, dict) or set(shape) != {"mode", "half_width"}:
        raise ValueError(f"fold_shape must be {{'mode': ..., 'half_width': ...}}, got {shape!r}")
    if shape["mode"] not in FOLD_SHAPE_MODES:
        raise ValueError(f"fold_shape mode must be one of {FOLD_SHAPE_MODES}, got {shape['mode']!r}")
    hw = shape["half_width"]
    if isinstance(hw, bool) or not isinstance(hw, (int, float)) or not 0 < hw <= _ONSET_PIN_WIDTH:
        raise ValueError(f"fold_shape half_width must be a number in (0, {_ONSET_PIN_WIDTH}] "
                         f"(the onset pin's reach), got {hw!r}")
    return {"mode": shape["mode"], "half_width": float(hw)}


PINS = {0: [_pin_spec(FLYING_KNOTS[1], (FLYING_KNOTS[1] - _ONSET_PIN_WIDTH, FLYING_KNOTS[1],
                                        FLYING_KNOTS[1] + _ONSET_PIN_WIDTH), "onset", True, True, fold_law=True),
             _pin_spec(0.0, (0.0, _END_PIN_WIDTH), "start", False, False, attitude=START_ATTITUDE)],
         1: [_pin_spec(CONTACT_KNOTS[1], CONTACT_KNOTS, "end", False, True),
             _pin_spec(1.0, (1.0 - _END_PIN_WIDTH, 1.0), "top", False, False)]}


_SLOPE_HALF_WIDTH = 0.05  # support of the slope correction around the fold (in branch_frac)


def _bump(s: torch.Tensor, knots, at: float) -> tuple[torch.Tensor, torch.Tensor]:
    """(w, v): w = (1 - x^2)^2 with x the distance from ``at`` scaled by the gap to the
    neighbouring knot on that side (w(at) = 1, w'(at) = 0, w = w' = 0 at the neighbours),
    and v = (s - at) (1 - y^2)^2 with y = (s - at) / ``_SLOPE_HALF_WIDTH`` (v(at) = 0,
    v'(at) = 1, zero outside a narrow window, so the slope correction stays local)."""
    k = list(knots)
    i = k.index(at)
    lo = k[i - 1] if i > 0 else at - 1.0
    hi = k[i + 1] if i < len(k) - 1 else at + 1.0
    x = torch.where(s < at, (s - at) / (at - lo), (s - at) / (hi - at))
    w = torch.where(x.abs() < 1, (1 - x**2) ** 2, torch.zeros_like(x))
    y = (s - at) / _SLOPE_HALF_WIDTH
    v = torch.where(y.abs() < 1, (s - at) * (1 - y**2) ** 2, torch.zeros_like(y))
    return w, v


def pin_curves(pins: list, s, y, logit, lmk, targets, fold_shape: dict | None = None):
    """Pin the members' curves (y (K, U, M + P, T), logit (K, U, M + P); the last P columns
    are the network at the pins' probes, in order) to their landmarks lmk (K, U, L): at each
    landmark's position TP and d* take the head's values; at a boundary the stability logit
    is 0 (P(stable) = 1/2), and at the onset dTP/ds = 0 (so the fold is there too).  The
    corrections are smooth bumps (:func:`_bump`) that vanish, with zero slope, at the
    neighbouring knots of the pin (the onset's: ``_ONSET_PIN_WIDTH`` either side; the end's:
    the contact branch's landmark positions, where the other pins sit; a sweep end's:
    ``_END_PIN_WIDTH`` away), so each pin holds exactly and the
    curves away from the landmarks are the network's.  The start pin also holds the
    attitude (:data:`START_ATTITUDE`) at the head's start values.  A pin whose landmark the
    head does not have (a model of an earlier version: L = 4), or gives as NaN (none of the
    training designs had it), is skipped, and so is a pinned target the model or its head
    lacks (a model without the attitude among its targets, or from before the start's attitude).
    The onset pin also imposes the fold law (its ``fold_law`` landmark c, where the head has
    it and c > 0): with b = d*'(1/2) and a = -TP''(1/2) / 2 of the corrected curve (central
    differences at the probes) and y = (s - 1/2) / h, h the ``fold_shape``'s half-width
    (:func:`check_fold_shape`; None: :data:`DEFAULT_FOLD_SHAPE`), its mode "additive" adds
    -(b^2 / c^2 - a) (s - 1/2)^2 (1 - y^2)^2 to TP: the value and slope at the fold stay,
    the curvature becomes b^2 / c^2, so d* - d*_A = c sqrt(TP_A - TP) near it; "blend"
    moves TP toward the law's parabola TP_A - (b / c)^2 (s - 1/2)^2 with weight (1 - y^2)^2
    (the same value, slope and curvature at the fold, and the parabola's shape across the
    window: where the network's curve dips either side of its fold, the additive correction
    leaves two maxima beside the pinned one -- femto-six's designs 65 and 83, 0.13-0.15 nm
    above the onset at s = 1/2 +- 0.003 -- and the blend does not).
    (Only TP and d* together are moved: pinning TP alone at a branch end was tried and made
    d* at a given TP worse -- it slides the curve along itself.)"""
    m = s.shape[1]
    out, logit_out = y[:, :, :m].clone(), logit[:, :, :m].clone()
    col = m
    for pin in pins:
        n = len(pin["probe"])
        probe, logit_at = y[:, :, col:col + n], logit[:, :, col]
        col += n
        if max(pin["targets"]["tp_nm"], pin["targets"]["min_spacing_nm"]) >= lmk.shape[-1]:
            continue
        w, v = _bump(s, pin["knots"], pin["s"])  # (U, M)
        has = torch.isfinite(lmk[..., pin["targets"]["tp_nm"]])[..., None]  # (K, U, 1): NaN = no such landmark
        if pin["boundary"]:
            logit_out -= torch.where(has, logit_at[..., None] * w, 0.0)
        shift, slope = {}, None
        for t, j in pin["targets"].items():
            if t not in targets or j >= lmk.shape[-1]:
                continue
            i = targets.index(t)
            shift[t] = lmk[..., j] - probe[:, :, 0, i]  # (K, U)
            ok = has & torch.isfinite(shift[t])[..., None]
            out[..., i] += torch.where(ok, torch.nan_to_num(shift[t])[..., None] * w, 0.0)
            if pin["stationary"] and t == "tp_nm":
                slope = (probe[:, :, 2, i] - probe[:, :, 1, i]) / (2 * _H)
                out[..., i] -= torch.where(has, slope[..., None] * v, 0.0)
        if pin["fold_law"] is not None and pin["fold_law"] < lmk.shape[-1]:  # (the onset pin: stationary)
            _fold_law(out, s, probe, pin, shift, slope, lmk[..., pin["fold_law"]], has[..., 0], targets,
                      check_fold_shape(fold_shape))
    return out, logit_out


def _fold_law(out, s, probe, pin, shift, slope, c, has, targets, shape: dict) -> None:
    """The fold law of :func:`pin_curves`, in place on ``out``: probe (K, U, 3, T) is the
    network at the fold and H either side, ``shift`` and ``slope`` the pin's corrections
    there, c (K, U) the head's coefficient, ``shape`` the checked fold shape."""
    ti, di = targets.index("tp_nm"), targets.index("min_spacing_nm")
    wp, vp = _bump(torch.tensor(pin["probe"], dtype=s.dtype), pin["knots"], pin["s"])  # (3,)
    tp = probe[..., ti] + shift["tp_nm"][..., None] * wp - slope[..., None] * vp  # the corrected curve (K, U, 3)
    ds = probe[..., di] + shift["min_spacing_nm"][..., None] * wp
    a = -(tp[..., 2] - 2 * tp[..., 0] + tp[..., 1]) / (2 * _H**2)
    b = (ds[..., 2] - ds[..., 1]) / (2 * _H)
    ok = has & torch.isfinite(c) & (c > 0)
    curv = torch.where(ok, (b / torch.where(ok, c, 1.0)) ** 2, 0.0)  # the law's -TP''(1/2) / 2
    y = (s - pin["s"]) / shape["half_width"]
    w = torch.where(y.abs() < 1, (1 - y**2) ** 2, torch.zeros_like(y))  # (U, M)
    if shape["mode"] == "additive":
        out[..., ti] -= torch.where(ok, curv - a, 0.0)[..., None] * (s - pin["s"]) ** 2 * w
    else:  # blend toward TP_A - curv (s - 1/2)^2
        law = tp[..., :1] - curv[..., None] * (s - pin["s"]) ** 2  # (K, U, M)
        out[..., ti] = torch.where(ok[..., None], (1 - w) * out[..., ti] + w * law, out[..., ti])
