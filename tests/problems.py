"""Reference problems with independently computed answers (the role of torchdiffeq's
``tests/problems.py``): each function here solves its problem by a method that shares
nothing with the production discretization except the model's equations."""

from __future__ import annotations

from types import SimpleNamespace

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


def reynolds_1d(h_of_x, length_m: float, conditions: Conditions, h_ref: float = 10e-9, breaks=(),
                rtol: float = 1e-10):
    """Infinitely wide slider bearing: solve the 1-D generalized Reynolds equation
    d/dX(Qbar P H^3 P' - Lam P H) = 0, P(0) = P(1) = 1, by shooting on the constant mass
    flux C with an adaptive stiff ODE integrator (Radau, ``rtol`` 1e-10 unless a test needs
    less), integrating from the trailing edge back to the leading edge (the stable
    direction).  ``breaks`` (x in m): where h jumps; the integration restarts there (P is
    continuous, P' jumps).

    Returns (X -> P callable, load per unit width in N/m, C)."""
    c = conditions
    lam = 6 * c.viscosity_pa_s * c.speed_m_s * length_m / (c.ambient_pressure_pa * h_ref**2)
    d0 = SQRT_PI / 2 * h_ref / c.mean_free_path_m

    def H(X):
        return h_of_x(X * length_m) / h_ref

    def rhs(X, P, C):
        h = H(X)
        return (lam * P * h - C) / (qbar(d0 * P * h, c.slip) * P * h**3)

    knots = [1.0] + sorted((b / length_m for b in breaks if 0 < b < length_m), reverse=True) + [0.0]

    def shoot(C):
        parts, p = [], 1.0
        for a, b in zip(knots[:-1], knots[1:]):
            eps = 1e-13 * (a - b)  # stay on the side of the interval being integrated
            sol = solve_ivp(rhs, (a - eps, b + eps), [p], args=(C,), method="Radau", rtol=rtol, atol=1e-2 * rtol,
                            dense_output=True)
            parts.append((b, a, sol))
            p = sol.y[0, -1]
        return p, parts

    lo, hi = lam * H(1.0 - 1e-12), lam * H(0.0)
    C = brentq(lambda C: shoot(C)[0] - 1.0, lo * (1 + 1e-12), hi * (1 - 1e-12), xtol=1e-14 * hi,
               rtol=1e-13)
    _, parts = shoot(C)

    def P(X):
        X = np.asarray(X, float)
        out = np.empty(X.shape)
        for b, a, sol in parts:
            m = (X >= b) & (X <= a)
            out[m] = sol.sol(X[m])[0]
        return out

    xs = np.linspace(0, 1, 20001)
    load = np.trapezoid(P(xs) - 1.0, xs) * length_m * c.ambient_pressure_pa
    return P, load, C


def incompressible_plane_load(mu, U, L, h_out, ratio):
    """Load per unit width (N/m) of the infinitely wide, incompressible, no-slip plane
    slider with inlet/outlet spacing ``ratio`` = h_in / h_out (classical result, e.g.
    Hamrock, Fundamentals of Fluid Film Lubrication, eq. 8.35)."""
    a = ratio
    return 6 * mu * U * L**2 / (h_out**2 * (a - 1) ** 2) * (np.log(a) - 2 * (a - 1) / (a + 1))


def check_jacobians(model, conditions, v, seed: int = 0) -> None:
    """Assert that the analytic dR/dP, dR/dv and force-balance Jacobians of ``model`` at
    random interior pressures and attitude ``v`` match central differences (the
    independent reference for every Jacobian the solver uses)."""
    from physics.equilibrium import force_balance

    rng = np.random.default_rng(seed)
    p = 1 + 2 * rng.random(model.n)
    ev = model.evaluate(p, v)
    bal = force_balance(model, ev, p, v, conditions)
    d = rng.standard_normal(model.n)
    eps = 1e-6

    def state(pp, vv):
        e = model.evaluate(pp, vv, jacobian=False)
        return e.R, force_balance(model, e, pp, vv, conditions).G

    Rp, Gp = state(p + eps * d, v)
    Rm, Gm = state(p - eps * d, v)
    np.testing.assert_allclose(ev.R_P @ d, (Rp - Rm) / (2 * eps), rtol=1e-6, atol=1e-8 * np.abs(ev.R_P @ d).max())
    np.testing.assert_allclose(bal.G_P @ d, (Gp - Gm) / (2 * eps), rtol=1e-6, atol=1e-12)
    steps = np.array([1e-12, 1e-9, 1e-9, 1e-12])
    for k in range(4):
        dv = np.zeros(4)
        dv[k] = steps[k]
        Rp, Gp = state(p, v + dv)
        Rm, Gm = state(p, v - dv)
        fd_R = (Rp - Rm) / (2 * steps[k])
        np.testing.assert_allclose(ev.R_v[:, k], fd_R, rtol=1e-5, atol=1e-6 * np.abs(fd_R).max() + 1e-300)
        np.testing.assert_allclose(bal.G_v[:, k], (Gp - Gm) / (2 * steps[k]), rtol=1e-5,
                                   atol=1e-6 * np.abs(bal.G_v[:, k]).max() + 1e-12)


# ---------------------------------------------------------------------------------------
# small algebraic equilibrium problems for the continuation engine


class AlgebraicProblem:
    """Equilibria G(x, p) = 0 of a few degrees of freedom x under a parameter p, with
    stiffness K = -dG/dx, in the problem interface of ``physics.continuation``.  States
    are arrays u = (x, p)."""

    def __init__(self, G, G_u, spacing=lambda u: u[0] - u[-1]):
        self.G, self.G_u, self._spacing = G, G_u, spacing

    def u(self, st):
        return st

    def param(self, st):
        return float(st[-1])

    def spacing(self, st):
        return float(self._spacing(st))

    def public(self, st):
        return st

    def describe(self, st):
        return f"p = {st[-1]:.4f}"

    def release(self, st):
        pass

    def stability(self, st):
        K = -self.G_u(st)[:, :-1]
        eig = np.linalg.eigvals(np.atleast_2d(K))
        return bool(np.all(eig.real > 0)), float(np.linalg.det(np.atleast_2d(K))), float(eig.real.min())

    def tangent(self, st, previous):
        _, _, vt = np.linalg.svd(np.atleast_2d(self.G_u(st)))
        t = vt[-1]
        if previous is not None and t @ previous < 0:
            t = -t
        return t / np.linalg.norm(t)

    def correct(self, st, t, u_pred, ds):
        u = np.array(u_pred, float)
        for it in range(1, 30):
            F = np.append(self.G(u), t @ (u - u_pred))
            J = np.vstack([self.G_u(u), t])
            du = np.linalg.solve(J, -F)
            u = u + du
            if np.max(np.abs(du)) < 1e-13:
                return u, it
        return None, 30

    def at_param(self, st, value):
        u = np.array(st, float)
        u[-1] = value
        for _ in range(30):
            du = np.linalg.solve(np.atleast_2d(self.G_u(u)[:, :-1]), -self.G(u))
            u[:-1] += du
            if np.max(np.abs(du)) < 1e-13:
                return u
        return None


def spring_adhesion_problem(k=1.0, h0=10.0, A=2.0, C=0.01):
    """One DOF: slider height z on a linear air-bearing spring, adhesion A/d^2 and a
    contact repulsion C/d^9 at spacing d = z - p (p plays TP).  Along the branch
    p(d) = h0 - d - (A/d^2 - C/d^9)/k in closed form, so the folds are the roots of
    p'(d) = -1 + (2A/d^3 - 9C/d^10)/k = 0 and K = k p'(d) ... = -k p'(d)."""
    def G(u):
        d = u[0] - u[1]
        return np.array([k * (h0 - u[0]) - A / d**2 + C / d**9])

    def G_u(u):
        d = u[0] - u[1]
        gd = 2 * A / d**3 - 9 * C / d**10
        return np.array([[-k + gd, -gd]])

    def p_of_d(d):
        return h0 - d - (A / d**2 - C / d**9) / k

    def dp_dd(d):
        return -1 + (2 * A / d**3 - 9 * C / d**10) / k

    return AlgebraicProblem(G, G_u), p_of_d, dp_dd


def roll_mode_problem(k=1.0, h0=10.0, A=2.0, C=0.01, kappa0=1.0, beta=27.0):
    """Two DOF (z, roll r): the spring-adhesion model plus a roll mode whose stiffness
    kappa0 - beta/d^3 changes sign at d_r = (beta/kappa0)^(1/3) on the symmetric branch
    r = 0 (a symmetry-breaking pitchfork, G_r = -(kappa0 - beta/d^3) r - r^3): stability
    changes there without a fold in p."""
    def G(u):
        z, r, p = u
        d = z - p
        return np.array([k * (h0 - z) - A / d**2 + C / d**9, -(kappa0 - beta / d**3) * r - r**3])

    def G_u(u):
        z, r, p = u
        d = z - p
        gd = 2 * A / d**3 - 9 * C / d**10
        kr = -3 * beta / d**4 * r  # d(beta/d^3 r)/dd
        return np.array([[-k + gd, 0.0, -gd],
                         [kr, -(kappa0 - beta / d**3) - 3 * r**2, -kr]])

    return AlgebraicProblem(G, G_u, spacing=lambda u: u[0] - u[2])


# ---------------------------------------------------------------------------------------
# closed-form problems for the singular-point engine (physics.singular)


class AlgebraicSingular:
    """g(z) = 0 with z = (q_1..q_n, t) as a :class:`physics.singular.SingularProblem`:
    states are arrays z, a step is taken whole, the Jacobian is exact (``jac``: n x (n+1))
    and d(g_q phi)/dz_k its central difference (step 1e-6: its O(1e-12) error perturbs
    Newton's matrix only, not the equations, so the converged point is exact).
    ``spacing``: the d* that the diagram's continuation asks of a point."""

    def __init__(self, n, g, jac, spacing=lambda z: 1.0):
        self.n, self.g, self.jac, self.spacing = n, g, jac, spacing

    def linearize(self, z):
        n, jac = self.n, self.jac

        def dSqq_phi(phi, k, h=1e-6):
            e = np.zeros(n + 1)
            e[k] = h
            return (jac(z + e)[:, :n] - jac(z - e)[:, :n]) @ phi / (2 * h)

        return SimpleNamespace(g=self.g(z), S=jac(z), dSqq_phi=dSqq_phi)

    def step(self, z, lin, dz):
        return z + dz, 1.0

    def param(self, z):
        return float(z[-1])


def mixed(problem: AlgebraicSingular, Q, M) -> AlgebraicSingular:
    """The same equilibria in other unknowns and equations: q = Q y, M g(Q y, t) = 0 (Q, M
    invertible), so a fold's null vector is not along an axis.  Its singular points are the
    original ones at y = Q^-1 q."""
    n = problem.n
    T = np.eye(n + 1)
    T[:n, :n] = Q

    def g(y):
        return M @ problem.g(T @ y)

    def jac(y):
        return M @ problem.jac(T @ y) @ T

    return AlgebraicSingular(n, g, jac, lambda y: problem.spacing(T @ y))


def roll_mode_singular(k=1.0, h0=10.0, A=2.0, C=0.01, kappa0=1.0, beta=27.0) -> AlgebraicSingular:
    """:func:`roll_mode_problem` (z, roll r, p) for the singular-point engine: its branch
    r = 0 has folds where p'(d) = 0 (d = z - p; :func:`spring_adhesion_problem`) and a
    pitchfork where the roll stiffness kappa0 - beta/d^3 vanishes, d_r = (beta/kappa0)^(1/3)."""
    prob = roll_mode_problem(k, h0, A, C, kappa0, beta)
    return AlgebraicSingular(2, prob.G, lambda z: prob.G_u(z), lambda z: z[0] - z[2])


def cusp_singular(lam: float) -> AlgebraicSingular:
    """The cusp's normal form g(x, t; lam) = t + lam x - x^3 (t plays TP, lam the second
    parameter): for lam > 0 two folds, at x = +-sqrt(lam/3), t = -+(2 lam/3) sqrt(lam/3),
    which meet at the cusp lam = 0 and vanish for lam < 0 (where the instability
    disappears).  Spacing x + 2 (positive near the cusp: a flying onset)."""
    return AlgebraicSingular(1, lambda z: np.array([z[1] + lam * z[0] - z[0] ** 3]),
                             lambda z: np.array([[lam - 3 * z[0] ** 2, 1.0]]), lambda z: z[0] + 2.0)
