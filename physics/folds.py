"""Stability boundaries located directly: the onset (a fold) and the end (a fold, or a
symmetric branch point: :func:`locate_end`) (issue 16).

The onset of instability of a TFC slider is the fold of its flying branch in the
protrusion TP: there the attitude Jacobian of the force balance with the pressure
eliminated, S_qq = dG/dq (the 3 x 3 Schur complement the Newton solver and the stiffness
use), is singular and the branch turns back.  Instead of walking along the branch and
bisecting det K, :func:`locate_fold` solves for the fold point itself with the minimally
augmented system (Govaerts; as in MatCont and BifurcationKit.jl)

    R(p, q, TP) = 0,   G(p, q, TP) = 0,   sigma(p, q, TP) = 0,

where sigma is the scalar of the bordered system [[S_qq, b], [c^T, 0]] [phi; sigma] =
[0; 1] (with the transposed system giving psi).  sigma vanishes exactly where S_qq is
singular, and its gradient is -psi^T (dS_qq) phi: the derivative of S_qq along each of
the four free directions (q, TP), with the pressure moving along its sensitivity, is a
finite difference of the Jacobians (one residual/Jacobian evaluation per direction, no
factorization: the perturbed Schur complement reuses the point's own LU to first order).
Newton on (p, q, TP) then takes one sparse factorization per iteration and converges
quadratically to a regular fold.

The bordering vectors follow the fold's mode: c is the branch tangent S_qq^-1 S_tp (the
direction that becomes the null vector at the fold) and b one inverse iteration from it,
recomputed at every iteration.  The smallest singular vector of S_qq, or updating b, c to
psi, phi (an inverse iteration that drifts to the softest mode), can pick the roll mode
of a symmetric slider instead and lead Newton to another singular point.  Far from the
fold (a start 1-2 nm below it in TP) the linearized sigma overshoots, and a step past the
fold leaves the branch; a trust region on the step with rejection
(:class:`FoldSettings`, in the solver's scaled units, 1 = 10 nm) makes those starts
converge too, on femto-public and on the same slider with a 5 degree skew (asymmetric),
from 0.1 to 2 nm below.  Converged means a full Newton step below ``FoldSettings.tol``: the
force balance holds and S_qq is singular to Newton's precision.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse.linalg as spla

from .equilibrium import (
    N_VARS,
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


@dataclass(frozen=True)
class FoldSettings:
    """Newton on the augmented system: stop when the scaled step (1 = 10 nm) is below
    ``tol`` after at most ``max_iter`` iterations.  The step is capped (scaled, max norm):
    at a fold from ``radius`` (0.02 = 0.2 nm), doubling after each iteration whose full
    Newton step came out less than half the one before (converging), up to ``max_radius``;
    when the full step grows (diverging) the iterate is dropped: back to the previous one,
    along its own step with the cap / 2.5 (down to ``radius`` / 16).  At a symmetric branch
    point from ``branch_radius``, doubling the same way up to ``branch_max_radius`` and back
    to ``branch_radius`` when the full step grows, without going back: far from it the full
    step stays large and grows slowly for many iterations, which a rejection or a shrinking
    cap would take for divergence.  Tuned on
    femto-public (folds and branch point) and on it with a 5 degree skew (folds).
    ``fd_step`` is the finite-difference step of the Jacobians (scaled)."""

    tol: float = 1e-10
    max_iter: int = 30
    radius: float = 0.02
    fd_step: float = 1e-6
    max_radius: float = 0.2
    branch_radius: float = 0.05
    branch_max_radius: float = 0.4

    def __post_init__(self):
        for name in ("tol", "radius", "fd_step", "max_radius", "branch_radius", "branch_max_radius"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        if isinstance(self.max_iter, bool) or not isinstance(self.max_iter, int) or self.max_iter < 1:
            raise ValueError(f"max_iter must be an integer >= 1, got {self.max_iter!r}")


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
    return _augmented_newton(case, _start_state(case, start), settings or FoldSettings(), symmetric=False)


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
    return _augmented_newton(case, state, settings, symmetric=sym)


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


def _augmented_newton(case, state: SolverState, settings: FoldSettings, symmetric: bool) -> FoldResult:
    """Newton on the minimally augmented system from ``state`` (checked by
    :func:`_start_state`): the fold (all of q free, bordering from the branch tangent) or,
    ``symmetric``, the branch point in the symmetric subspace (roll 0, bordering with the
    roll direction)."""
    model, cond, forces = case.model, case.conditions, case.interface_forces
    kind = "branch point (symmetric)" if symmetric else "fold"
    free = np.array([0, 1, 3]) if symmetric else np.arange(N_VARS)  # unknowns among v
    rows = np.array([0, 1]) if symmetric else np.arange(3)  # balances solved
    scale = _var_scale(model)
    eps = settings.fd_step
    p, v = state.p.copy(), state.v.copy()
    if symmetric:
        v[2] = 0.0
    history = []
    message = f"no convergence in {settings.max_iter} iterations"
    # the trust region (FoldSettings): at a fold a step past it leaves the branch (no
    # equilibrium there) and Newton may not come back, so the cap starts small and a
    # diverging step is taken back
    radius = prev_radius = settings.branch_radius if symmetric else settings.radius
    max_radius = settings.branch_max_radius if symmetric else settings.max_radius
    prev = None  # the previous iterate and its full step: (p, v, dp0, Zv, dz, step)
    it = 0
    for it in range(1, settings.max_iter + 1):
        ev = model.evaluate(p, v)
        bal = force_balance(model, ev, p, v, cond, forces)
        try:
            lu = spla.splu(ev.R_P, permc_spec="COLAMD")
        except RuntimeError as exc:
            message = f"singular pressure Jacobian: {exc}"
            break
        nr = NewtonResult(p, v, True, it, it, "", lu, ev, bal)
        G_v, P_v = sensitivity(nr)  # the Schur complement and pressure sensitivities, SI
        S, Zv = G_v * scale, P_v * scale  # scaled: the reduced Jacobian [S_qq, S_tp] (3, 4)
        dp0 = lu.solve(-ev.R)  # the pressure correction
        Rv = ev.R_v * scale
        Sqq = S[:, :3]
        try:
            if symmetric:  # the roll mode
                b = c = np.array([0.0, 0.0, 1.0])
            else:
                # the fold's mode: the branch tangent (it becomes the null vector at the
                # fold), and one inverse iteration for the left vector
                c = np.linalg.solve(Sqq, S[:, 3])
                c /= np.linalg.norm(c)
                b = np.linalg.solve(Sqq.T, c)
                b /= np.linalg.norm(b)
            M = np.block([[Sqq, b[:, None]], [c[None, :], np.zeros((1, 1))]])
            unit = np.array([0.0, 0.0, 0.0, 1.0])
            sol = np.linalg.solve(M, unit)
            phi, sigma = sol[:3], sol[3]
            psi = np.linalg.solve(M.T, unit)[:3]
        except np.linalg.LinAlgError:
            message = f"singular bordered system (the start is not near a regular {kind})"
            break
        # d sigma / d z_k = -psi^T (d S_qq / d z_k) phi along (pressure sensitivity, e_k)
        u0 = lu.solve(Rv[:, :3] @ phi)
        s_phi = (bal.G_v[:, :3] * scale[:3]) @ phi - bal.G_P @ u0
        grad = np.zeros(N_VARS)
        for k in free:
            vk = v.copy()
            vk[k] += eps * scale[k]
            pk = p + eps * Zv[:, k]
            evk = model.evaluate(pk, vk)
            balk = force_balance(model, evk, pk, vk, cond, forces)
            u = lu.solve((evk.R_v[:, :3] * scale[:3]) @ phi)
            u -= lu.solve((evk.R_P - ev.R_P) @ u)  # (R_P + dR_P)^-1 to first order
            grad[k] = -psi @ ((balk.G_v[:, :3] * scale[:3]) @ phi - balk.G_P @ u - s_phi) / eps
        dz = np.zeros(N_VARS)
        try:
            A = np.vstack([S[np.ix_(rows, free)], grad[free]])
            rhs = np.append((-bal.G - bal.G_P @ dp0)[rows], -sigma)
            dz[free] = np.linalg.solve(A, rhs)
        except np.linalg.LinAlgError:
            message = f"singular augmented system (a degenerate {kind}, e.g. a cusp)"
            break
        if not np.all(np.isfinite(dz)):
            message = "non-finite Newton step"
            break
        step = float(np.abs(dz).max())
        if prev is not None and step > prev[-1]:  # diverging: the full Newton step grew
            if symmetric:
                radius = settings.branch_radius  # back to the first cap, no lower
            elif prev_radius > settings.radius / 16:
                # back to the previous iterate, along its own step with a smaller cap (its
                # evaluation is reused: no extra cost)
                p, v, dp0, Zv, dz, step = prev
                radius = prev_radius = prev_radius / 2.5
        elif prev is not None and step < 0.5 * prev[-1]:
            radius = min(2 * radius, max_radius)  # converging
        full = (p, v, dp0, Zv, dz.copy(), step)
        prev_radius = radius
        if step > radius:  # trust region: far from the point the linearized sigma overshoots
            dz = dz * (radius / step)
        dp = dp0 + Zv @ dz
        dv = dz * scale
        alpha = _step_limit(model, model.full_pressure(p)[model.interior], dp, v, dv)
        prev = full
        p, v = p + alpha * dp, v + alpha * dv
        history.append((float(v[3] / NM), float(sigma), step))
        if alpha == 1.0 and step < settings.tol:  # (the stiffness from the last factorization, < tol away)
            done = f"converged: {kind}"
            nr = NewtonResult(p, v, True, it, it, done, lu, ev, bal, nr.sens)
            eq = build_equilibrium(model, cond, nr, float(v[3] / NM), forces)
            return FoldResult(True, float(v[3] / NM), eq, it, it, done, history, kind)
    nr = NewtonResult(p, v, False, it, it, message)
    return FoldResult(False, math.nan, build_equilibrium(model, cond, nr, float(v[3] / NM), forces), it, it,
                      message, history, kind)
