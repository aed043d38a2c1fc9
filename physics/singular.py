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

from .arclength import check_positive_numbers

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
    slider's; a problem with exact derivatives ignores it).  ``stall_iter`` (None: off):
    give up after that many iterations when no full Newton step has yet come out below
    half the first (the iteration crawls under its trust region: the start is outside the
    point's basin, e.g. a neighbour's sharp fold; a caller with another way to the point
    saves the rest of ``max_iter``)."""

    tol: float = 1e-10
    max_iter: int = 30
    radius: float = 0.02
    fd_step: float = 1e-6
    max_radius: float = 0.2
    branch_radius: float = 0.05
    branch_max_radius: float = 0.4
    stall_iter: int | None = None

    def __post_init__(self):
        check_positive_numbers((name, getattr(self, name)) for name in ("tol", "radius", "fd_step", "max_radius",
                                                                          "branch_radius", "branch_max_radius"))
        for name, value in (("max_iter", self.max_iter), ("stall_iter", self.stall_iter)):
            if value is None and name == "stall_iter":  # off
                continue
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")


class Linearization(Protocol):
    """A problem linearized at a state z = (q, t): the residual ``g`` (n,) and its
    Jacobian ``S`` = dg/dz (n, n + 1; the Newton step solves S dz = -g), and the
    derivative of g_q phi along the unknown z_k.  Optional: ``dSqq_phi_hidden(phi)``, for a
    problem with unknowns of its own that its step corrects besides z (the slider's
    pressure, by dp0): the first-order change of g_q phi under that correction, which
    enters the sigma equation (without it a step from an unconverged hidden state is not
    Newton's).  Optional: ``psi_dSqq_phi(phi, psi)``, (psi^T d(g_q phi)/dz_k for every k,
    psi^T of the hidden change) at once, which then replaces both (the slider's adjoint
    form: one evaluation instead of one per direction)."""

    g: np.ndarray
    S: np.ndarray

    def dSqq_phi(self, phi: np.ndarray, k: int) -> np.ndarray:
        ...


class SingularProblem(Protocol[State]):
    """What :func:`solve_singular` needs of a problem: ``n`` unknowns q (then the
    parameter t: z has n + 1 entries); ``linearize`` a state (one factorization; raise
    RuntimeError with a message if the state cannot be linearized); ``step`` from a state
    along dz (in z's units; the problem may shorten it: it returns the new state and the
    fraction alpha of dz taken); ``param``: t of a state, for the history.  Optional, for
    :func:`continue_singular`: ``step_with_param(state, lin, lin_h, h, dz, dmu)``, the step
    when the second parameter moves by dmu too (in the continuation's scaled units, lin_h the
    linearization at mu + h there), for a problem whose state responds to it (the slider's
    pressure); without it ``step``.  And ``linearize_shifted(state, lin, h)`` (on the problem
    at mu + h, ``lin`` the linearization at mu): the linearization at mu + h at the state
    moved along its response to mu (the slider's pressure, which the skew moves), so the mu
    column of the Jacobian is the reduced system's; without it ``linearize(state)``.  The two
    go together (the slider's step reads the response its shifted linearization keeps)."""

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
    kind, free, rows = _subspace(n, mode)
    history = []
    message = f"no convergence in {settings.max_iter} iterations"
    radius = prev_radius = settings.branch_radius if symmetric else settings.radius
    max_radius = settings.branch_max_radius if symmetric else settings.max_radius
    prev = None  # the previous iterate, its linearization and full step: (state, lin, dz, step)
    lin = None
    first_step, smallest = None, math.inf
    it = 0
    for it in range(1, settings.max_iter + 1):
        try:
            lin = problem.linearize(state)
        except RuntimeError as exc:
            message = str(exc)
            break
        try:
            sigma, phi, psi, _ = _bordered(lin, n, mode)
        except np.linalg.LinAlgError:
            message = f"singular bordered system (the start is not near a regular {kind})"
            break
        S = lin.S
        grad, residual = _sigma_terms(lin, sigma, phi, psi, free, n)
        dz = np.zeros(n + 1)
        try:
            A = np.vstack([S[np.ix_(rows, free)], grad[free]])
            dz[free] = np.linalg.solve(A, np.append(-lin.g[rows], -residual))
        except np.linalg.LinAlgError:
            message = f"singular augmented system (a degenerate {kind}, e.g. a cusp)"
            break
        if not np.all(np.isfinite(dz)):
            message = "non-finite Newton step"
            break
        step = float(np.abs(dz).max())
        first_step = step if first_step is None else first_step
        smallest = min(smallest, step)
        if settings.stall_iter is not None and it >= settings.stall_iter and smallest > 0.5 * first_step:
            message = (f"stalled: no full Newton step below half the first ({first_step:.3g}) in "
                       f"{it} iterations (the start is outside the {kind}'s basin)")
            break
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


def _subspace(n: int, mode: int | None) -> tuple[str, np.ndarray, np.ndarray]:
    """The kind of singular point, the unknowns among z and the equations solved: all, or
    (``mode``: the symmetric subspace) all but q_mode and its equation."""
    if mode is not None and not (isinstance(mode, int) and not isinstance(mode, bool) and 0 <= mode < n):
        raise ValueError(f"mode must be an index of q in [0, {n}), got {mode!r}")
    kind = "branch point (symmetric)" if mode is not None else "fold"
    return kind, np.array([k for k in range(n + 1) if k != mode]), np.array([k for k in range(n) if k != mode])


def _bordering(lin, n: int, mode: int | None) -> tuple[np.ndarray, np.ndarray]:
    """The bordering vectors (b, c) at ``lin`` (see the module docstring)."""
    if mode is not None:
        b = c = np.eye(n)[mode]
        return b, c
    Sqq = lin.S[:, :n]
    try:
        c = np.linalg.solve(Sqq, lin.S[:, n])
        c /= np.linalg.norm(c)
        b = np.linalg.solve(Sqq.T, c)
        b /= np.linalg.norm(b)
    except np.linalg.LinAlgError:  # exactly at a singular point: its null vectors
        u_, _, vt = np.linalg.svd(Sqq)
        b, c = u_[:, -1], vt[-1]
    return b, c


def _bordered(lin, n: int, mode: int | None, bc=None):
    """sigma, phi, psi of the bordered g_q at ``lin`` and the bordering (b, c) used (``bc``
    given: those).  Raises LinAlgError where the bordered matrix is singular."""
    b, c = _bordering(lin, n, mode) if bc is None else bc
    M = np.block([[lin.S[:, :n], b[:, None]], [c[None, :], np.zeros((1, 1))]])
    unit = np.eye(n + 1)[n]
    sol = np.linalg.solve(M, unit)
    return sol[n], sol[:n], np.linalg.solve(M.T, unit)[:n], (b, c)


def _sigma_residual(lin, sigma: float, phi, psi) -> float:
    """sigma with its first-order change as the problem's own hidden unknowns take the
    correction its step gives them (the slider's pressure; a problem without such unknowns:
    sigma itself), the sigma equation's residual for Newton."""
    if hasattr(lin, "psi_dSqq_phi"):
        return float(sigma - lin.psi_dSqq_phi(phi, psi)[1])
    hidden = getattr(lin, "dSqq_phi_hidden", None)
    return float(sigma - psi @ hidden(phi)) if hidden is not None else float(sigma)


def _sigma_terms(lin, sigma: float, phi, psi, free, n: int) -> tuple[np.ndarray, float]:
    """d sigma / dz_k = -psi^T (d g_q / dz_k) phi for the ``free`` k (0 elsewhere), and the
    sigma equation's residual (:func:`_sigma_residual`): from one ``psi_dSqq_phi`` where
    the linearization offers it, else one ``dSqq_phi`` per direction."""
    grad = np.zeros(n + 1)
    if hasattr(lin, "psi_dSqq_phi"):
        d, hidden = lin.psi_dSqq_phi(phi, psi)
        grad[free] = -d[free]
        return grad, float(sigma - hidden)
    for k in free:
        grad[k] = -psi @ lin.dSqq_phi(phi, int(k))
    return grad, _sigma_residual(lin, sigma, phi, psi)


@dataclass
class CurvePoint:
    """A singular point on a curve of :func:`continue_singular`: the second parameter
    ``mu``, the ``state``, its parameter ``t`` and the corrector's ``iterations``."""

    mu: float
    state: Any
    t: float
    iterations: int


@dataclass
class SingularCurve:
    """A singular point followed in a second parameter by :func:`continue_singular`:
    ``points`` in the order found; ``status`` "complete" (reached ``mu_end``), "left the
    range" (t left ``t_range``, or mu went back past its start after a turn), "turned"
    (``stop_at_turn``: at the first turn), "ended" (no
    step could be continued, down to the smallest step: a degenerate point) or "max points";
    ``turns``: (mu, t) where the curve turns back in mu (d mu / ds changes sign: a cusp
    of the boundary in (mu, t), where the fold meets another fold, or a fold of the
    boundary curve itself); ``linearizations``: the cost (two per corrector iteration and
    two per point: at mu and mu + h)."""

    kind: str
    points: list = field(default_factory=list)
    status: str = "complete"
    message: str = ""
    turns: list = field(default_factory=list)
    linearizations: int = 0


def continue_singular(problem_at, state, mu0: float, mu_end: float, ds: float = 0.05, mode: int | None = None,
                      settings: FoldSettings | None = None, mu_scale: float = 1.0, h: float = 1e-6,
                      ds_min: float | None = None, ds_max: float | None = None, t_range=None,
                      max_points: int = 400, max_iter: int = 8, stop_at_turn: bool = False) -> SingularCurve:
    """Pseudo-arclength continuation of a singular point -- the fold or (``mode``) the
    symmetric branch point -- in a second parameter mu, from ``state`` (that point of
    ``problem_at(mu0)``, e.g. :func:`solve_singular`'s) toward ``mu_end``.

    Unknowns w = (z, mu / ``mu_scale``) (z without q_mode in the symmetric subspace),
    equations g = 0 and sigma = 0 with the bordering fixed within each linearization, and
    the arclength condition tau . (w - w_k) = ds along the tangent tau at the last point
    w_k (the null vector of the augmented Jacobian, oriented like the one before; the
    first toward ``mu_end``).  The derivatives in mu are finite differences: the problem
    linearized at mu + h * ``mu_scale`` (for the slider: another factorization, at the
    pressure moved along its response to mu -- without that, a parameter that changes the
    Reynolds equation, e.g. the skew, left Newton linear at a rate ~0.1), at every
    iteration (a column kept from the first iteration failed near the cusp, where it is what
    keeps the system regular).  Because mu is an unknown, the curve is followed through
    turns in mu: where the boundary has a cusp (the fold meets the branch's other fold and
    both disappear) it passes on to that other fold, and the turn is reported
    (``SingularCurve.turns``).  Step control: ``ds`` grows by
    1.5 (to ``ds_max``, 8 ds) after a corrector that converged in at most 3 iterations and
    halves after one that failed (to ``ds_min``, ds / 64: then the curve has "ended").  The
    last point is solved at ``mu_end`` itself (:func:`solve_singular` from the point just
    past it).  Corrector convergence: a step below ``settings.tol`` within ``max_iter``.
    ``stop_at_turn``: stop at the first turn (status "turned"; e.g. a stability diagram's
    onset, which is no longer an onset past its cusp)."""
    settings = settings or FoldSettings()
    n = problem_at(mu0).n
    kind, free, rows = _subspace(n, mode)
    check_positive_numbers((("ds", ds), ("mu_scale", mu_scale), ("h", h)))
    if not (math.isfinite(mu0) and math.isfinite(mu_end)) or mu0 == mu_end:
        raise ValueError(f"mu0 and mu_end must be finite and differ, got {mu0!r}, {mu_end!r}")
    ds_min = ds / 64 if ds_min is None else ds_min
    ds_max = 8 * ds if ds_max is None else ds_max
    direction = 1.0 if mu_end > mu0 else -1.0
    curve = SingularCurve(kind)

    def system(st, mu):
        """At (st, mu): the problem, its linearizations at mu and mu + h (mu_scale units),
        the residual F and the Jacobian J in w (its mu column a difference)."""
        prob = problem_at(mu)
        lin = prob.linearize(st)
        sigma, phi, psi, bc = _bordered(lin, n, mode)
        grad, residual = _sigma_terms(lin, sigma, phi, psi, free, n)
        F = np.append(lin.g[rows], residual)
        J = np.zeros((len(rows) + 1, len(free) + 1))
        J[:-1, :-1] = lin.S[np.ix_(rows, free)]
        J[-1, :-1] = grad[free]
        prob_h = problem_at(mu + h * mu_scale)
        lin_h = prob_h.linearize_shifted(st, lin, h) if hasattr(prob_h, "linearize_shifted") else prob_h.linearize(st)
        curve.linearizations += 2
        sigma_h, phi_h, psi_h, _ = _bordered(lin_h, n, mode, bc)
        J[:, -1] = (np.append(lin_h.g[rows], _sigma_residual(lin_h, sigma_h, phi_h, psi_h)) - F) / h
        return prob, lin, lin_h, F, J

    def move(at, st, mu, dw):
        """The step dw from st (linearized in ``at``): the problem's own state moves with mu
        where it offers ``step_with_param`` (the slider's pressure)."""
        prob, lin, lin_h = at[:3]
        dz = np.zeros(n + 1)
        dz[free] = dw[:-1]
        if hasattr(prob, "step_with_param"):
            st, alpha = prob.step_with_param(st, lin, lin_h, h, dz, dw[-1])
        else:
            st, alpha = prob.step(st, lin, dz)
        return st, mu + dw[-1] * mu_scale, np.append(alpha * dw[:-1], dw[-1]), alpha

    def tangent(J, previous):
        tau = np.linalg.svd(J)[2][-1]
        if previous is None:
            return tau if tau[-1] * direction > 0 else -tau
        return tau if tau @ previous > 0 else -tau

    try:
        base = system(state, mu0)
    except (RuntimeError, np.linalg.LinAlgError) as exc:
        curve.status, curve.message = "ended", f"the start cannot be linearized: {exc}"
        return curve
    F, J = base[3], base[4]
    if np.abs(F).max() > 1e3 * settings.tol * max(1.0, np.abs(J).max()):
        curve.status, curve.message = "ended", (f"the start is not a {kind} of the problem at mu = {mu0:g} "
                                                f"(residual {np.abs(F).max():.3g}): locate it first")
        return curve
    tau = tangent(J, None)
    point = CurvePoint(float(mu0), state, float(base[0].param(state)), 0)
    curve.points.append(point)
    while len(curve.points) < max_points:
        ok = False
        while not ok:
            try:
                st, mu, disp, alpha = move(base, point.state, point.mu, ds * tau)  # the predictor
                for it in range(1, max_iter + 1):
                    at = system(st, mu)
                    dw = np.linalg.solve(np.vstack([at[4], tau]), -np.append(at[3], tau @ disp - ds))
                    if not np.all(np.isfinite(dw)):
                        break
                    st, mu, d, alpha = move(at, st, mu, dw)
                    disp = disp + d
                    if alpha == 1.0 and np.abs(dw).max() < settings.tol:
                        ok, iterations = True, it
                        break
            except (RuntimeError, np.linalg.LinAlgError):
                pass
            if not ok:
                ds /= 2
                if ds < ds_min:
                    curve.status = "ended"
                    curve.message = (f"the {kind} could not be continued past mu = {point.mu:g} (t = {point.t:g}) "
                                     f"with a step down to {ds_min:g}: a degenerate point")
                    return curve
        new = CurvePoint(float(mu), st, float(at[0].param(st)), iterations)
        try:
            base_new = system(st, mu)  # at the new point: its tangent and the next predictor
        except (RuntimeError, np.linalg.LinAlgError) as exc:
            curve.points.append(new)
            curve.status, curve.message = "ended", f"the point at mu = {new.mu:g} cannot be linearized: {exc}"
            return curve
        tau_new = tangent(base_new[4], tau)
        if tau_new[-1] * tau[-1] < 0:  # d mu / ds changed sign between the two points: a turn
            f = abs(tau[-1]) / (abs(tau[-1]) + abs(tau_new[-1]))
            curve.turns.append((point.mu + f * (new.mu - point.mu), point.t + f * (new.t - point.t)))
            if stop_at_turn:
                curve.points.append(new)
                curve.status = "turned"
                curve.message = (f"the {kind} turns back in mu near mu = {curve.turns[-1][0]:g}, t = "
                                 f"{curve.turns[-1][1]:g} (a cusp, where it meets another fold, or a fold of the "
                                 "curve)")
                return curve
        if (new.mu - mu_end) * direction >= 0:  # past the end: the last point at mu_end itself
            r = solve_singular(problem_at(mu_end), new.state, settings, mode)
            curve.linearizations += r.iterations
            if r.converged:
                curve.points.append(CurvePoint(float(mu_end), r.state, float(problem_at(mu_end).param(r.state)),
                                               r.iterations))
                curve.status = "complete"
            else:
                curve.points.append(new)
                curve.status, curve.message = "complete", f"the last point lies past mu_end ({r.message} at mu_end)"
            return curve
        if (new.mu - mu0) * direction < 0:
            curve.points.append(new)
            curve.status, curve.message = "left the range", f"turned back past mu0 = {mu0:g}"
            return curve
        if t_range is not None and not (t_range[0] <= new.t <= t_range[1]):
            curve.points.append(new)
            curve.status = "left the range"
            curve.message = f"t = {new.t:g} left {list(t_range)} at mu = {new.mu:g}"
            return curve
        curve.points.append(new)
        point, tau, base = new, tau_new, base_new
        if iterations <= 3:
            ds = min(1.5 * ds, ds_max)
    curve.status, curve.message = "max points", f"stopped after {max_points} points"
    return curve
