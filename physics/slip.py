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
                  The fit's pieces do not meet at D = 0.15 and D = 5 (jumps of
                  0.27 % and 0.14 %); a jump in the residual makes Newton's method
                  cycle between its two sides once a flux segment sits at one
                  (seen on fine grids of real sliders), so there the pieces are
                  blended over |ln D - ln D_j| < 0.05 by a C1 smoothstep.
``"first_order"`` first-order (Maxwell) velocity slip, Qbar = 1 + 6 lambda/h.
``"continuum"``   no slip, Qbar = 1.
"""

from __future__ import annotations

import numpy as np

MODELS = ("fk", "first_order", "continuum")

SQRT_PI = float(np.sqrt(np.pi))
_D_LOW = 0.01


def check_model(model: str) -> str:
    if model not in MODELS:
        raise ValueError(f"unknown slip model {model!r}; choose one of {', '.join(MODELS)}")
    return model


_JOINTS = (0.15, 5.0)  # where the fit's pieces meet (with small jumps): blended
_BLEND = 0.05  # half-width of the blend in ln D


def _fk_piece(k: int, d: np.ndarray):
    """Piece k (0: D < 0.15, 1: 0.15 <= D < 5, 2: D >= 5) of the three-piece fit, and its
    derivative."""
    if k == 2:
        return d / 6.0 + 1.0162 + 1.0653 / d - 2.1354 / d**2, 1.0 / 6.0 - 1.0653 / d**2 + 2 * 2.1354 / d**3
    if k == 1:
        return 0.13852 * d + 1.25087 + 0.15653 / d - 0.00969 / d**2, 0.13852 - 0.15653 / d**2 + 2 * 0.00969 / d**3
    return -2.22919 * d + 2.10673 + 0.01653 / d - 0.0000694 / d**2, -2.22919 - 0.01653 / d**2 + 2 * 0.0000694 / d**3


# Value of the lowest fit piece at D = 0.01, where the asymptotic continuation joins.
_QP_LOW = float(_fk_piece(0, _D_LOW)[0])


def _fk_flow_rate(D: np.ndarray, derivative: bool):
    D = np.asarray(D, dtype=float)
    qp = np.empty_like(D)
    dq = np.empty_like(D)
    piece = np.where(D >= _JOINTS[1], 2, np.where(D >= _JOINTS[0], 1, 0))
    for k in range(3):
        m = (piece == k) & (D >= _D_LOW)
        qp[m], dq[m] = _fk_piece(k, D[m])
    for k, dj in enumerate(_JOINTS):  # blend piece k (below) into piece k + 1 (above)
        u = (np.log(np.maximum(D, 1e-300) / dj) + _BLEND) / (2 * _BLEND)
        m = (u > 0) & (u < 1)
        if m.any():
            d, um = D[m], u[m]
            q0, d0 = _fk_piece(k, d)
            q1, d1 = _fk_piece(k + 1, d)
            w = um * um * (3 - 2 * um)
            dw = 6 * um * (1 - um) / (2 * _BLEND * d)
            qp[m] = q0 + w * (q1 - q0)
            dq[m] = d0 + w * (d1 - d0) + dw * (q1 - q0)
    vlo = D < _D_LOW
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
