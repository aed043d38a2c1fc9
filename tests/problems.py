"""Reference problems with independently computed answers (the role of torchdiffeq's
``tests/problems.py``): each function here solves its problem by a method that shares
nothing with the production discretization except the model's equations."""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from physics import Conditions, Slider
from physics.slip import SQRT_PI, poiseuille_flow_rate


def plane_slider(length_m=1e-3, width_ratio=10.0, **conditions) -> Slider:
    """A flat (recess-free) slider; with a large ``width_ratio`` its centreline behaves
    like the infinitely wide slider bearing."""
    return Slider(name="plane", length_m=length_m, width_m=width_ratio * length_m, thickness_m=0.3e-3,
                  conditions=Conditions(**conditions))


def qbar(D, model):
    return 6.0 * poiseuille_flow_rate(D, model) / D


def reynolds_1d(h_of_x, length_m: float, conditions: Conditions, h_ref: float = 10e-9):
    """Infinitely wide slider bearing: solve the 1-D generalized Reynolds equation
    d/dX(Qbar P H^3 P' - Lam P H) = 0, P(0) = P(1) = 1, by shooting on the constant mass
    flux C with an adaptive stiff ODE integrator (Radau, rtol 1e-10), integrating from the
    trailing edge back to the leading edge (the stable direction).

    Returns (X -> P callable, load per unit width in N/m, C)."""
    c = conditions
    lam = 6 * c.viscosity_pa_s * c.speed_m_s * length_m / (c.ambient_pressure_pa * h_ref**2)
    d0 = SQRT_PI / 2 * h_ref / c.mean_free_path_m

    def H(X):
        return h_of_x(X * length_m) / h_ref

    def rhs(X, P, C):
        h = H(X)
        return (lam * P * h - C) / (qbar(d0 * P * h, c.slip) * P * h**3)

    def shoot(C):
        sol = solve_ivp(rhs, (1.0, 0.0), [1.0], args=(C,), method="Radau", rtol=1e-10, atol=1e-12,
                        dense_output=True)
        return sol

    lo, hi = lam * H(1.0), lam * H(0.0)
    C = brentq(lambda C: shoot(C).y[0, -1] - 1.0, lo * (1 + 1e-12), hi * (1 - 1e-12), xtol=1e-14 * hi,
               rtol=1e-13)
    sol = shoot(C)

    def P(X):
        return sol.sol(np.asarray(X, float))[0]

    xs = np.linspace(0, 1, 20001)
    load = np.trapezoid(P(xs) - 1.0, xs) * length_m * c.ambient_pressure_pa
    return P, load, C


def incompressible_plane_load(mu, U, L, h_out, ratio):
    """Load per unit width (N/m) of the infinitely wide, incompressible, no-slip plane
    slider with inlet/outlet spacing ``ratio`` = h_in / h_out (classical result, e.g.
    Hamrock, Fundamentals of Fluid Film Lubrication, eq. 8.35)."""
    a = ratio
    return 6 * mu * U * L**2 / (h_out**2 * (a - 1) ** 2) * (np.log(a) - 2 * (a - 1) / (a + 1))
