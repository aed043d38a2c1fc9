"""Rarefaction (slip) models for the generalized Reynolds equation.

The Poiseuille flow rate of a gas film between two plates, normalized as in
Fukui & Kaneko (1988), is Q_p(D), where D = (sqrt(pi)/2) h / lambda is the local
inverse Knudsen number.  The generalized Reynolds equation uses the ratio to the
continuum value, Qbar(D) = Q_p(D) / (D / 6).

Models
------
``"fk"``          Fukui–Kaneko linearized-Boltzmann (BGK) flow rate, by the
                  widely used three-piece fit (within about 0.6 % of the exact
                  solution for 0.01 <= D <= 1000).  Below D = 0.01 (a film far
                  thinner than the mean free path, which only occurs where a
                  protrusion nearly touches the disk) the fit is continued by the
                  free-molecular asymptote Q_p ~ -ln(D)/sqrt(pi), joined to the
                  fit's value at D = 0.01 so Q_p stays positive and continuous.
``"first_order"`` first-order (Maxwell) velocity slip, Qbar = 1 + 6 lambda/h.
``"continuum"``   no slip, Qbar = 1.
"""

from __future__ import annotations

import numpy as np

MODELS = ("fk", "first_order", "continuum")

SQRT_PI = float(np.sqrt(np.pi))
_D_LOW = 0.01
# Value of the lowest fit piece at D = 0.01, where the asymptotic continuation joins.
_QP_LOW = -2.22919 * _D_LOW + 2.10673 + 0.01653 / _D_LOW - 0.0000694 / _D_LOW**2


def check_model(model: str) -> str:
    if model not in MODELS:
        raise ValueError(f"unknown slip model {model!r}; choose one of {', '.join(MODELS)}")
    return model


def _fk_flow_rate(D: np.ndarray, derivative: bool):
    D = np.asarray(D, dtype=float)
    qp = np.empty_like(D)
    dq = np.empty_like(D)
    hi = D >= 5.0
    mid = (D >= 0.15) & ~hi
    lo = (D >= _D_LOW) & (D < 0.15)
    vlo = D < _D_LOW
    d = D[hi]
    qp[hi] = d / 6.0 + 1.0162 + 1.0653 / d - 2.1354 / d**2
    dq[hi] = 1.0 / 6.0 - 1.0653 / d**2 + 2 * 2.1354 / d**3
    d = D[mid]
    qp[mid] = 0.13852 * d + 1.25087 + 0.15653 / d - 0.00969 / d**2
    dq[mid] = 0.13852 - 0.15653 / d**2 + 2 * 0.00969 / d**3
    d = D[lo]
    qp[lo] = -2.22919 * d + 2.10673 + 0.01653 / d - 0.0000694 / d**2
    dq[lo] = -2.22919 - 0.01653 / d**2 + 2 * 0.0000694 / d**3
    d = D[vlo]
    qp[vlo] = _QP_LOW + np.log(_D_LOW / d) / SQRT_PI
    dq[vlo] = -1.0 / (SQRT_PI * d)
    return (qp, dq) if derivative else qp


def poiseuille_flow_rate(D, model: str = "fk"):
    """Poiseuille flow rate Q_p(D) (dimensionless, Fukui–Kaneko normalization).

    ``D`` is the inverse Knudsen number (sqrt(pi)/2) h / lambda, any array shape,
    all > 0.  For ``"continuum"`` Q_p = D/6; for ``"first_order"``
    Q_p = D/6 + sqrt(pi)/2.
    """
    check_model(model)
    D = np.asarray(D, dtype=float)
    if np.any(~(D > 0)):
        bad = D[~(D > 0)].ravel()[0]
        raise ValueError(f"inverse Knudsen number D must be > 0, got {bad}")
    if model == "fk":
        return _fk_flow_rate(D, derivative=False)
    if model == "first_order":
        return D / 6.0 + SQRT_PI / 2.0
    return D / 6.0


def flow_factor(D: np.ndarray, model: str):
    """Qbar(D) = Q_p(D) / (D/6) and its derivative dQbar/dD (no input checks: hot path)."""
    if model == "fk":
        qp, dq = _fk_flow_rate(D, derivative=True)
        qbar = 6.0 * qp / D
        dqbar = 6.0 * (dq * D - qp) / D**2
        return qbar, dqbar
    if model == "first_order":
        # Qbar = 1 + 6 lambda/h = 1 + 3 sqrt(pi) / D
        return 1.0 + 3.0 * SQRT_PI / D, -3.0 * SQRT_PI / D**2
    return np.ones_like(D), np.zeros_like(D)
