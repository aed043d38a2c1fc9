"""Gaussian-process regression (kriging) of a landmark's residual over the design: one of the
landmark baseline's candidate fits (:func:`surrogate.landmarks.landmark_baseline`).

A landmark y over the normalized log design z is a trend (a linear least-squares fit, or
the baseline's own robust polynomial with its kink, the process then fitting only the
inliers' residuals: :func:`surrogate.landmarks.landmark_baseline`) plus a zero-mean Gaussian
process with a squared-exponential kernel of one length scale per input (automatic relevance
determination) and a white-noise term,

    k(z, z') = a exp(-1/2 sum_d ((z_d - z'_d) / l_d)^2) + s^2 [z = z'],

its hyperparameters (l, a, s) maximizing the marginal likelihood of the trend's residuals
(:func:`fit_gp`; analytic gradient, L-BFGS-B, two starts), its prediction the posterior mean
k(z, Z) K^-1 r (:func:`gp_value`, for numpy or torch, in float64: K is ill-conditioned where
the noise is small, and its weights K^-1 r are large and of both signs).  This is universal
kriging with the trend fitted first, the textbook surrogate of smooth computer experiments
(Sacks, Welch, Mitchell & Wynn 1989; Rasmussen & Williams 2006, ch. 2 and 5).  On femto-six's
onset TP (357 training designs, 76 held out) it is 3x closer than the quartic polynomial
(0.0076 against 0.0233 nm mean, max 0.074 against 0.176): six smooth inputs want far more
than the 210 terms a quartic has, and a kernel interpolant adapts its resolution to the data.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.linalg.lapack import dpotrf, dpotri

# the hyperparameters' box (normalized inputs: unit standard deviation): length scales, and
# the amplitude and noise as fractions of the residuals' variance
LENGTH_BOUNDS = (0.05, 50.0)
AMPLITUDE_BOUNDS = (1e-4, 1e2)
NOISE_BOUNDS = (1e-10, 1.0)
_JITTER = 1e-10  # (of the amplitude) added to the diagonal
# the designs the hyperparameters are fitted to at most (fit_gp), and a kriging fit's at most
# (the landmark baseline tries none beyond: its weights cost n^3 and each evaluation n)
MAX_FIT_DESIGNS = 1000
MAX_DESIGNS = 4000
_CHUNK = 128  # rows of z per kernel evaluation in gp_value


def _nll(theta: np.ndarray, sq: np.ndarray, r: np.ndarray) -> tuple[float, np.ndarray]:
    """Negative log marginal likelihood of residuals ``r`` under the kernel with log length
    scales, log amplitude and log noise variance ``theta`` (p + 2), and its gradient;
    ``sq`` (p, n, n) holds the squared differences of the inputs per axis."""
    p, n = sq.shape[0], len(r)
    inv_l2 = np.exp(-2.0 * theta[:p])
    amp, noise = np.exp(theta[p]), np.exp(theta[p + 1])
    e = np.exp(-0.5 * np.tensordot(inv_l2, sq, 1)) * amp
    k = e + (noise + _JITTER * amp) * np.eye(n)
    with np.errstate(all="ignore"):  # (a trial step of the optimizer may make K singular)
        c, info = dpotrf(k, lower=1)
        if info:
            return 1e300, np.zeros_like(theta)
        kinv, info = dpotri(c, lower=1)  # (the lower triangle)
        if info:
            return 1e300, np.zeros_like(theta)
        kinv = np.tril(kinv) + np.tril(kinv, -1).T
        alpha = kinv @ r
        w = kinv - np.outer(alpha, alpha)
        grad = np.empty_like(theta)
        we = w * e
        grad[:p] = 0.5 * inv_l2 * np.tensordot(sq, we, ((1, 2), (0, 1)))  # dK/dlog l_d = e * sq_d / l_d^2
        grad[p] = 0.5 * np.sum(we)
        grad[p + 1] = 0.5 * noise * np.trace(w)
        f = float(0.5 * r @ alpha + np.log(np.diag(c)).sum())
    if not (np.isfinite(f) and np.all(np.isfinite(grad))):
        return 1e300, np.zeros_like(theta)
    return f, grad


def fit_gp(z: np.ndarray, r: np.ndarray) -> dict:
    """Maximum-likelihood hyperparameters of the kernel for residuals ``r`` (n,) at the
    normalized inputs ``z`` (n, p); inputs constant over ``z`` are left out of the kernel.
    Beyond :data:`MAX_FIT_DESIGNS` designs the likelihood is that of a fixed random subset
    (its cost grows as n^3 per step).  Returns {"scale": 1/l per input (0 where left out),
    "amplitude", "noise"}."""
    from scipy.optimize import minimize

    z, r = np.asarray(z, np.float64), np.asarray(r, np.float64)
    if len(r) > MAX_FIT_DESIGNS:
        pick = np.sort(np.random.default_rng(0).choice(len(r), MAX_FIT_DESIGNS, replace=False))
        z, r = z[pick], r[pick]
    vary = np.ptp(z, axis=0) > 0
    zv = z[:, vary]
    p = zv.shape[1]
    sq = (zv.T[:, :, None] - zv.T[:, None, :]) ** 2
    var = max(float(np.var(r)), 1e-300)
    bounds = ([tuple(np.log(LENGTH_BOUNDS))] * p + [tuple(np.log(np.multiply(AMPLITUDE_BOUNDS, var)))]
              + [tuple(np.log(np.multiply(NOISE_BOUNDS, var)))])
    best = None
    for length in (1.0, 0.3):  # two starts: smooth, and wiggly
        th0 = np.r_[np.full(p, np.log(length)), np.log(var), np.log(1e-2 * var)]
        res = minimize(_nll, th0, args=(sq, r), jac=True, method="L-BFGS-B", bounds=bounds,
                       options={"ftol": 1e-8})  # (the likelihood to ~1e-5 of its value: plenty)
        if best is None or res.fun < best.fun:
            best = res
    scale = np.zeros(z.shape[1])
    scale[vary] = np.exp(-best.x[:p])
    return {"scale": scale, "amplitude": float(np.exp(best.x[p])), "noise": float(np.exp(best.x[p + 1]))}


def gp_weights(z: np.ndarray, r: np.ndarray, hyp: dict) -> np.ndarray:
    """The posterior mean's weights a K^-1 r (n,) for residuals ``r`` at inputs ``z`` (the
    amplitude folded in: the mean at z' is sum_i w_i exp(-1/2 |(z' - z_i) scale|^2))."""
    z = np.asarray(z, np.float64)
    amp = hyp["amplitude"]
    k = amp * _unit_kernel(z, z, np.asarray(hyp["scale"], np.float64))
    k[np.diag_indices_from(k)] += hyp["noise"] + _JITTER * amp
    return amp * np.linalg.solve(k, np.asarray(r, np.float64))


def _unit_kernel(a: np.ndarray, b: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """exp(-1/2 |(a_i - b_j) scale|^2) (n_a, n_b) for a (n_a, p), b (n_b, p), scale (p,)."""
    xa, xb = a * scale, b * scale
    d2 = (xa * xa).sum(-1)[:, None] + (xb * xb).sum(-1)[None, :] - 2.0 * (xa @ xb.T)
    return np.exp(-0.5 * np.maximum(d2, 0.0))


def gp_value(z, gp_z, gp_scale, gp_weight):
    """The Gaussian processes' posterior means at normalized inputs z (..., N, p): per landmark
    j, sum_i gp_weight[i, j] exp(-1/2 |(z - gp_z[i]) gp_scale[:, j]|^2), for the landmarks whose
    scale is not all zero (the others: 0).  ``gp_z`` (..., n, p), ``gp_scale`` (..., p, n_l),
    ``gp_weight`` (..., n, n_l); a leading member axis K is allowed on all (stacked members;
    rows of a member with fewer designs padded with zero weights).  numpy or torch; torch is
    evaluated in float64 and returned in z's dtype."""
    is_t = isinstance(z, torch.Tensor)
    if is_t:
        dtype, zz = z.dtype, z.to(torch.float64)
        gz, gs, gw = (t.to(torch.float64) for t in (gp_z, gp_scale, gp_weight))
        nonzero = (gs != 0).reshape(-1, *gs.shape[-2:]).any(0).any(0)
        used = torch.nonzero(nonzero)[:, 0].tolist()
        out = torch.zeros((*z.shape[:-1], gs.shape[-1]), dtype=torch.float64, device=z.device)
    else:
        zz, gz, gs, gw = (np.asarray(t, np.float64) for t in (z, gp_z, gp_scale, gp_weight))
        used = np.flatnonzero((gs != 0).reshape(-1, *gs.shape[-2:]).any(0).any(0)).tolist()
        out = np.zeros((*z.shape[:-1], gs.shape[-1]))
    if not used or gz.shape[-2] == 0:
        return out.to(dtype) if is_t else out
    # the landmarks with a process on a new axis before the designs': (..., J, ., p)
    s = gs[..., used].swapaxes(-1, -2)[..., :, None, :]  # (..., J, 1, p)
    w = gw[..., used].swapaxes(-1, -2)[..., :, :, None]  # (..., J, n, 1)
    xb = gz[..., None, :, :] * s  # (..., J, n, p)
    nb = (xb * xb).sum(-1)[..., None, :]  # (..., J, 1, n)
    xbt = xb.swapaxes(-1, -2)
    n = zz.shape[-2]
    for lo in range(0, n, _CHUNK):  # (chunks small enough for the cache: the kernel is made in place)
        xa = zz[..., None, lo:lo + _CHUNK, :] * s  # (..., J, rows, p)
        k = xa @ xbt
        if is_t:  # -1/2 |a - b|^2 = a.b - |a|^2/2 - |b|^2/2
            k.sub_(0.5 * (xa * xa).sum(-1, keepdim=True)).sub_(0.5 * nb).clamp_(max=0.0).exp_()
        else:
            k = np.exp(np.minimum(k - 0.5 * (xa * xa).sum(-1, keepdims=True) - 0.5 * nb, 0.0))
        out[..., lo:lo + _CHUNK, used] = (k @ w)[..., 0].swapaxes(-1, -2)
    return out.to(dtype) if is_t else out


def gp_cv_mae(z: np.ndarray, y: np.ndarray, trend, hyp: dict, rows=None, folds: int = 5) -> float:
    """Mean absolute error of trend + process over ``folds``-fold cross-validation (the folds
    of :func:`surrogate.landmarks._cv_mae`), the trend (``trend(z, y) -> its value function``),
    the designs the process fits (``rows(residuals) -> mask``; default all) and its weights
    refitted per fold, the kernel's hyperparameters ``hyp`` kept."""
    err = np.empty(len(y))
    for k in range(folds):
        te = np.arange(len(y)) % folds == k
        value = trend(z[~te], y[~te])
        r = y[~te] - value(z[~te])
        keep = np.ones(len(r), bool) if rows is None else rows(r)
        zk = z[~te][keep]
        w = gp_weights(zk, r[keep], hyp)
        pred = value(z[te]) + gp_value(z[te], zk, np.asarray(hyp["scale"])[:, None], w[:, None])[:, 0]
        err[te] = np.abs(pred - y[te])
    return float(err.mean())
