"""Stability boundaries of the slider located directly: the onset (a fold) and the end (a
fold, or a symmetric branch point: :func:`locate_end`) (issue 16).

The onset of instability of a TFC slider is the fold of its flying branch in the
protrusion TP: there the attitude Jacobian of the force balance with the pressure
eliminated, S_qq = dG/dq (the 3 x 3 Schur complement the Newton solver and the stiffness
use), is singular and the branch turns back.  :func:`locate_fold` solves for the fold point
itself with the minimally augmented system of :mod:`physics.singular` (Newton on (p, q,
TP) with sigma of the bordered S_qq), through this module's :class:`SliderProblem`: the
reduced residual G + G_P dp0 and Jacobian [S_qq, S_tp] with the pressure correction dp0
and sensitivities of one sparse factorization per iteration, in the solver's scaled units
(1 = 10 nm), and the derivative of S_qq phi along each of the four free directions (q, TP),
with the pressure moving along its sensitivity, as a finite difference of the Jacobians
(one residual/Jacobian evaluation per direction, no factorization: the perturbed Schur
complement reuses the point's own LU to first order).  A step is the pressure and
attitude moved together (dp = dp0 + Z dz), shortened by the Newton solver's step limit.

The trust region with rejection (:class:`~physics.singular.FoldSettings`) makes starts 1-2
nm below the fold converge, on femto-public and on the same slider with a 5 degree skew
(asymmetric), from 0.1 to 2 nm below.  Converged means a full Newton step below
``FoldSettings.tol``: the force balance holds and S_qq is singular to Newton's precision.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse.linalg as spla

from .equilibrium import (
    NM,
    Equilibrium,
    NewtonResult,
    SolverState,
    _step_limit,
    _var_scale,
    build_equilibrium,
    force_balance,
    sensitivity,
)
from .singular import FoldSettings, solve_singular

__all__ = ["FoldResult", "FoldSettings", "SliderProblem", "locate_end", "locate_fold", "mirror_symmetric"]


@dataclass
class FoldResult:
    """The singular point found by :func:`locate_fold` / :func:`locate_end` (``kind``: a
    fold or a symmetric branch point): its ``tp_nm`` and ``equilibrium`` (the state there:
    its stiffness is singular), the cost (``iterations``, ``factorizations``:
    one each per Newton step) and ``history`` (TP nm, sigma, scaled step) per iteration.
    ``converged`` False: ``message`` says why (``tp_nm`` NaN, the last iterate in
    ``equilibrium``)."""

    converged: bool
    tp_nm: float
    equilibrium: Equilibrium | None
    iterations: int
    factorizations: int
    message: str
    history: list = field(default_factory=list)
    kind: str = "fold"  # or "branch point (symmetric)" (see locate_end)


def locate_fold(case, start: Equilibrium | SolverState, settings: FoldSettings | None = None) -> FoldResult:
    """The fold of the equilibrium branch through ``start`` (a state near it, on the branch
    or off it: an equilibrium 1-2 nm below the onset in TP, a neighbour's fold), with TP
    free, on ``case`` (a :class:`physics.Case`).  See the module docstring."""
    return _solve(case, _start_state(case, start), settings or FoldSettings(), symmetric=False)


def locate_end(case, start: Equilibrium | SolverState, settings: FoldSettings | None = None) -> FoldResult:
    """The end of the contact branch (point C: where it loses stability as TP falls) near
    ``start`` (a state on the contact branch above it, a neighbour's end), TP free.

    On a mirror-symmetric slider (:func:`mirror_symmetric`: geometry, grid, protrusion and
    disk velocity symmetric about y = B/2) starting from a symmetric state (roll below
    1e-3 urad), the contact branch keeps zero roll and loses stability where the roll
    mode's stiffness crosses zero: a symmetry-breaking branch point, not a fold, where the
    fold system is singular.  It is solved in the symmetric subspace instead: roll held at
    0, unknowns (p, h_te, pitch, TP), equations R = 0, the lift and pitch balances and
    sigma of S_qq bordered with the roll direction (b = c = e_roll), regular at the branch
    point.  Otherwise (an asymmetric slider: the crossing is a fold) the fold system.
    ``FoldResult.kind`` says which was solved."""
    settings = settings or FoldSettings()
    state = _start_state(case, start)
    sym = abs(state.v[2]) < 1e-3 * 1e-6 and mirror_symmetric(case.model)
    return _solve(case, state, settings, symmetric=sym)


def mirror_symmetric(model, rtol: float = 1e-9) -> bool:
    """Whether the discretized slider is symmetric about y = B/2: grid lines, spacing and
    protrusion coefficients at the nodes and the disk velocity (no skew, no rotating disk)."""
    y, B = model.y, model.B
    if not np.allclose(y, B - y[::-1], rtol=0, atol=rtol * B):
        return False
    shape = model.shape
    h0 = model.node_h0.reshape(shape)
    prot = model.node_c[:, 3].reshape(shape)
    XN, YN = np.meshgrid(model.x, model.y, indexing="ij")
    u, w = model.conditions.velocity_field(XN, YN, model.L, B)
    scale = max(float(np.abs(u).max()), 1e-300)
    return (np.allclose(h0, h0[:, ::-1], rtol=rtol, atol=rtol * float(np.abs(h0).max()))
            and np.allclose(prot, prot[:, ::-1], rtol=rtol, atol=rtol * max(float(np.abs(prot).max()), 1e-300))
            and np.allclose(u, u[:, ::-1], rtol=0, atol=rtol * scale) and bool(np.all(np.abs(w) <= rtol * scale)))


def _start_state(case, start) -> SolverState:
    state = start.state if isinstance(start, Equilibrium) else start
    if not isinstance(state, SolverState):
        raise TypeError(f"start must be an Equilibrium or a SolverState, got {type(start).__name__}")
    if state.shape != case.model.shape:
        raise ValueError(f"start is on a {state.shape} grid, the case's model on {case.model.shape}")
    return state


class _SliderLinearization:
    """The slider at (p, v): one sparse factorization of the pressure Jacobian, the pressure
    correction dp0 and sensitivities Z, the reduced residual g = G + G_P dp0 and Jacobian S
    (scaled), and d(S_qq phi)/dz_k by finite differences (see the module docstring)."""

    def __init__(self, problem: SliderProblem, p, v):
        model = problem.model
        self.problem, self.p, self.v = problem, p, v
        self.ev = ev = model.evaluate(p, v)
        self.bal = bal = force_balance(model, ev, p, v, problem.conditions, problem.forces)
        try:
            self.lu = lu = spla.splu(ev.R_P, permc_spec="COLAMD")
        except RuntimeError as exc:
            raise RuntimeError(f"singular pressure Jacobian: {exc}") from None
        self.nr = NewtonResult(p, v, True, 0, 0, "", lu, ev, bal)
        G_v, P_v = sensitivity(self.nr)  # the Schur complement and pressure sensitivities, SI
        scale = problem.scale
        self.S, self.Zv = G_v * scale, P_v * scale  # scaled: [S_qq, S_tp] (3, 4)
        self.dp0 = lu.solve(-ev.R)  # the pressure correction
        self.g = bal.G + bal.G_P @ self.dp0
        self._base = None  # (phi, S_qq phi at the point) for dSqq_phi

    def dSqq_phi(self, phi, k):
        problem, model, scale, eps = self.problem, self.problem.model, self.problem.scale, self.problem.eps
        ev, bal, lu = self.ev, self.bal, self.lu
        if self._base is None or self._base[0] is not phi:
            u0 = lu.solve((ev.R_v[:, :3] * scale[:3]) @ phi)
            self._base = (phi, (bal.G_v[:, :3] * scale[:3]) @ phi - bal.G_P @ u0)
        vk = self.v.copy()
        vk[k] += eps * scale[k]
        pk = self.p + eps * self.Zv[:, k]
        evk = model.evaluate(pk, vk)
        balk = force_balance(model, evk, pk, vk, problem.conditions, problem.forces)
        u = lu.solve((evk.R_v[:, :3] * scale[:3]) @ phi)
        u -= lu.solve((evk.R_P - ev.R_P) @ u)  # (R_P + dR_P)^-1 to first order
        return ((balk.G_v[:, :3] * scale[:3]) @ phi - balk.G_P @ u - self._base[1]) / eps


class SliderProblem:
    """The slider's equilibrium in (p, q, TP) as a :class:`physics.singular.SingularProblem`:
    states are (p, v) pairs, z = v in the solver's scaled units, q = (h_te, pitch, roll)."""

    n = 3

    def __init__(self, case, fd_step: float):
        self.model, self.conditions, self.forces = case.model, case.conditions, case.interface_forces
        self.scale = _var_scale(self.model)
        self.eps = fd_step

    def linearize(self, state):
        return _SliderLinearization(self, *state)

    def step(self, state, lin, dz):
        return self._move(state, lin.dp0 + lin.Zv @ dz, dz)

    def _move(self, state, dp, dz):
        """The pressure by dp and the attitude by dz (scaled) together, shortened by the
        Newton solver's step limit; returns the new state and the fraction taken."""
        p, v = state
        dv = dz * self.scale
        alpha = _step_limit(self.model, self.model.full_pressure(p)[self.model.interior], dp, v, dv)
        return (p + alpha * dp, v + alpha * dv), alpha

    def linearize_shifted(self, state, lin, h):
        """The linearization here (the problem at mu + h) at ``state`` with the pressure
        moved by h dp/dmu, its response to the second parameter (dp/dmu = -R_P^-1 dR/dmu,
        with ``lin``'s factorization at mu: one residual evaluation more), kept as
        ``dp_dparam`` for :meth:`step_with_param`."""
        p, v = state
        R_h = self.model.evaluate(p, v, jacobian=False).R
        dp_dparam = lin.lu.solve(-(R_h - lin.ev.R)) / h
        lin_h = self.linearize((p + h * dp_dparam, v))
        lin_h.dp_dparam = dp_dparam
        return lin_h

    def step_with_param(self, state, lin, lin_h, h, dz, dmu):
        """:meth:`step` with the pressure following a second parameter's change dmu too,
        along ``lin_h.dp_dparam`` (:meth:`linearize_shifted`)."""
        return self._move(state, lin.dp0 + lin.Zv @ dz + lin_h.dp_dparam * dmu, dz)

    def param(self, state):
        return state[1][3] / NM


def _solve(case, state: SolverState, settings: FoldSettings, symmetric: bool) -> FoldResult:
    """The fold or, ``symmetric``, the branch point in the symmetric subspace (roll 0),
    from ``state`` (checked by :func:`_start_state`), as a :class:`FoldResult`."""
    model, cond, forces = case.model, case.conditions, case.interface_forces
    v = state.v.copy()
    if symmetric:
        v[2] = 0.0
    r = solve_singular(SliderProblem(case, settings.fd_step), (state.p.copy(), v), settings,
                       mode=2 if symmetric else None)
    p, v = r.state
    if r.converged:  # the stiffness from the last factorization, < tol away
        lin = r.lin
        nr = NewtonResult(p, v, True, r.iterations, r.iterations, r.message, lin.lu, lin.ev, lin.bal, lin.nr.sens)
        eq = build_equilibrium(model, cond, nr, float(v[3] / NM), forces)
        return FoldResult(True, float(v[3] / NM), eq, r.iterations, r.iterations, r.message, r.history, r.kind)
    nr = NewtonResult(p, v, False, r.iterations, r.iterations, r.message)
    return FoldResult(False, math.nan, build_equilibrium(model, cond, nr, float(v[3] / NM), forces),
                      r.iterations, r.iterations, r.message, r.history, r.kind)
