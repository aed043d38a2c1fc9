"""Singular points of an equilibrium branch solved for directly: the minimally augmented
system (issue 16), for any problem that gives its linearization (:class:`SingularProblem`).

An equilibrium branch g(q, t) = 0 (n unknowns q, one parameter t) has a fold where the
Jacobian g_q is singular and the branch turns back in t.  Instead of walking along the
branch and bisecting det g_q, :func:`solve_singular` solves for the point itself with the
minimally augmented system (Govaerts; as in MatCont and BifurcationKit.jl)

    g(q, t) = 0,   sigma(q, t) = 0,

where sigma is the scalar of the bordered system [[g_q, b], [c^T, 0]] [phi; sigma] =
[0; 1] (the transposed system gives psi).  sigma vanishes exactly where g_q is singular
and its gradient is -psi^T (d g_q) phi, so Newton on (q, t) converges quadratically to a
regular fold.  The bordering vectors follow the fold's mode: c is the branch tangent
g_q^-1 g_t (the direction that becomes the null vector at the fold), b one inverse
iteration from it, recomputed at every iteration (the smallest singular vector of g_q, or
b, c updated to psi, phi, can drift to another soft mode, e.g. a symmetric slider's roll
mode, and lead Newton to another singular point; only a start exactly at a singular point,
where g_q^-1 does not exist, takes the singular vectors).

A symmetry-breaking branch point (a pitchfork: a mode whose stiffness crosses zero on a
branch that keeps the symmetry, here one unknown q_m held at 0) is a singular point of the
fold system; it is solved in the symmetric subspace instead (``mode=m``): unknowns q
without q_m and t, equations g without its m-th row, and sigma of g_q bordered with e_m
(b = c = e_m), regular at the branch point.

Far from the point the linearized sigma overshoots, and a step past a fold leaves the
branch (no equilibrium there): a trust region on the step with rejection
(:class:`FoldSettings`) makes such starts converge.  Converged means a full Newton step
below ``FoldSettings.tol``.  The slider's problem (the pressure eliminated, the 3 x 3
attitude Jacobian) is :mod:`physics.folds`; closed-form problems with known folds, a
pitchfork and a cusp test this engine in ``tests/problems.py``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol, TypeVar

import numpy as np

State = TypeVar("State")


@dataclass(frozen=True)
class FoldSettings:
    """Newton on the augmented system: stop when the step (max norm, in the problem's
    units: for the slider scaled, 1 = 10 nm) is below ``tol`` after at most ``max_iter``
    iterations.  The step is capped: at a fold from ``radius`` (0.02), doubling after each
    iteration whose full Newton step came out less than half the one before (converging),
    up to ``max_radius``; when the full step grows (diverging) the iterate is dropped: back
    to the previous one, along its own step with the cap / 2.5 (down to ``radius`` / 16).
    At a symmetric branch point from ``branch_radius``, doubling the same way up to
    ``branch_max_radius`` and back to ``branch_radius`` when the full step grows, without
    going back: far from it the full step stays large and grows slowly for many
    iterations, which a rejection or a shrinking cap would take for divergence.  Tuned on
    femto-public (folds and branch point) and on it with a 5 degree skew (folds).
    ``fd_step`` is the finite-difference step of a problem's Jacobian derivatives (the
    slider's; a problem with exact derivatives ignores it)."""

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


class Linearization(Protocol):
    """A problem linearized at a state z = (q, t): the residual ``g`` (n,) and its
    Jacobian ``S`` = dg/dz (n, n + 1; the Newton step solves S dz = -g), and the
    derivative of g_q phi along the unknown z_k."""

    g: np.ndarray
    S: np.ndarray

    def dSqq_phi(self, phi: np.ndarray, k: int) -> np.ndarray:
        ...


class SingularProblem(Protocol[State]):
    """What :func:`solve_singular` needs of a problem: ``n`` unknowns q (then the
    parameter t: z has n + 1 entries); ``linearize`` a state (one factorization; raise
    RuntimeError with a message if the state cannot be linearized); ``step`` from a state
    along dz (in z's units; the problem may shorten it: it returns the new state and the
    fraction alpha of dz taken); ``param``: t of a state, for the history."""

    n: int

    def linearize(self, state: State) -> Linearization:
        ...

    def step(self, state: State, lin: Linearization, dz: np.ndarray) -> tuple[State, float]:
        ...

    def param(self, state: State) -> float:
        ...


@dataclass
class SingularPoint:
    """What :func:`solve_singular` found: the last ``state`` (the singular point when
    ``converged``), the linearization ``lin`` it was reached from (< tol away),
    ``iterations`` (one linearization each), ``message``, ``history`` (t, sigma, full
    step) per iteration and ``kind`` ("fold" or "branch point (symmetric)")."""

    converged: bool
    state: Any
    lin: Any
    iterations: int
    message: str
    history: list = field(default_factory=list)
    kind: str = "fold"


def solve_singular(problem: SingularProblem, state, settings: FoldSettings | None = None,
                   mode: int | None = None) -> SingularPoint:
    """Newton on the minimally augmented system from ``state``: the fold (``mode`` None:
    all of q free, bordering from the branch tangent) or the symmetry-breaking branch point
    of the mode q_``mode`` (held at 0 in ``state``: the symmetric subspace, bordering with
    e_mode).  See the module docstring."""
    settings = settings or FoldSettings()
    n = problem.n
    symmetric = mode is not None
    if symmetric and not (isinstance(mode, int) and 0 <= mode < n):
        raise ValueError(f"mode must be an index of q in [0, {n}), got {mode!r}")
    kind = "branch point (symmetric)" if symmetric else "fold"
    free = np.array([k for k in range(n + 1) if k != mode])  # unknowns among z
    rows = np.array([k for k in range(n) if k != mode])  # equations solved
    history = []
    message = f"no convergence in {settings.max_iter} iterations"
    radius = prev_radius = settings.branch_radius if symmetric else settings.radius
    max_radius = settings.branch_max_radius if symmetric else settings.max_radius
    prev = None  # the previous iterate, its linearization and full step: (state, lin, dz, step)
    lin = None
    it = 0
    for it in range(1, settings.max_iter + 1):
        try:
            lin = problem.linearize(state)
        except RuntimeError as exc:
            message = str(exc)
            break
        S = lin.S
        Sqq = S[:, :n]
        try:
            if symmetric:
                b = c = np.eye(n)[mode]
            else:
                try:
                    c = np.linalg.solve(Sqq, S[:, n])
                    c /= np.linalg.norm(c)
                    b = np.linalg.solve(Sqq.T, c)
                    b /= np.linalg.norm(b)
                except np.linalg.LinAlgError:  # exactly at a singular point: its null vectors
                    u_, _, vt = np.linalg.svd(Sqq)
                    b, c = u_[:, -1], vt[-1]
            M = np.block([[Sqq, b[:, None]], [c[None, :], np.zeros((1, 1))]])
            unit = np.eye(n + 1)[n]
            sol = np.linalg.solve(M, unit)
            phi, sigma = sol[:n], sol[n]
            psi = np.linalg.solve(M.T, unit)[:n]
        except np.linalg.LinAlgError:
            message = f"singular bordered system (the start is not near a regular {kind})"
            break
        grad = np.zeros(n + 1)
        for k in free:
            grad[k] = -psi @ lin.dSqq_phi(phi, int(k))
        dz = np.zeros(n + 1)
        try:
            A = np.vstack([S[np.ix_(rows, free)], grad[free]])
            dz[free] = np.linalg.solve(A, np.append(-lin.g[rows], -sigma))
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
                # linearization is reused: no extra cost)
                state, lin, dz, step = prev
                radius = prev_radius = prev_radius / 2.5
        elif prev is not None and step < 0.5 * prev[-1]:
            radius = min(2 * radius, max_radius)  # converging
        full = (state, lin, dz.copy(), step)
        prev_radius = radius
        if step > radius:  # trust region: far from the point the linearized sigma overshoots
            dz = dz * (radius / step)
        prev = full
        state, alpha = problem.step(state, lin, dz)
        history.append((float(problem.param(state)), float(sigma), step))
        if alpha == 1.0 and step < settings.tol:
            return SingularPoint(True, state, lin, it, f"converged: {kind}", history, kind)
    return SingularPoint(False, state, lin, it, message, history, kind)
