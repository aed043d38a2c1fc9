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
(1 = 10 nm), and sigma's gradient -psi^T d(S_qq) phi along each of the four free
directions (q, TP), with the pressure moving along its sensitivity, and along dp0 itself:
the sigma equation of a step is then sigma + (its change as the pressure takes dp0) +
grad . dz = 0, Newton's for the whole (p, q, TP) (without that term the step from a
pressure the previous step left unconverged was not Newton's, and the iteration went in
pairs of steps, one of them barely shrinking: femto-small's branch point from 0.5 nm above
it 8 -> 5 iterations, 4e-3, 3.4e-3, 3.6e-5, 1.6e-5, ... -> 6.9e-3, 3.5e-5, 7e-9).  All five
come from one residual/Jacobian evaluation, no factorization (the adjoint form,
``psi_dSqq_phi``: the full system's Jacobian differenced along phi's pressure-completed
null vector, contracted with psi's adjoint-completed one; one evaluation per direction
before, 0.08 -> 0.035 s per iteration on femto-small's grid, the same iterates to 1e-8 nm).
A step is the pressure and attitude moved together (dp = dp0 + Z dz), shortened by the
Newton solver's step limit.

The trust region with rejection (:class:`~physics.singular.FoldSettings`) makes starts 1-2
nm below the fold converge, on femto-public and on the same slider with a 5 degree skew
(asymmetric), from 0.1 to 2 nm below.  Converged means a full Newton step below
``FoldSettings.tol``: the force balance holds and S_qq is singular to Newton's precision.

Where the fold is sharp in the attitude that basin is small: the end of the contact branch
of a skewed slider on a rotating disk turns in TP within ~1 nm while its roll runs on by
20-40 urad (TP - TP_C ~ a (roll - roll_C)^2, a ~ 1.5e-3 nm/urad^2 on femto-six-boundaries'
designs), sigma flattens away from the fold, and the augmented Newton from 0.5 nm above it
takes full steps 10-20x too long and crawls under its trust region.  From a start on the
branch itself, :func:`locate_end` can walk to the fold first (``approach``;
:func:`approach_fold`: along the branch, each step to the vertex of the parabola in TP
through the last two points, the arclength along the new point's tangent, as the branch is
near a quadratic fold) and solve the fold system from within 0.005 nm of it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse.linalg as spla

from .arclength import Boundary, check_positive_numbers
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

__all__ = ["Approach", "FoldResult", "FoldSettings", "SliderProblem", "approach_fold", "approach_fold_in_roll",
           "locate_end", "locate_fold", "mirror_symmetric"]


@dataclass
class FoldResult:
    """The singular point found by :func:`locate_fold` / :func:`locate_end` (``kind``: a
    fold or a symmetric branch point): its ``tp_nm`` and ``equilibrium`` (the state there:
    its stiffness is singular), the cost (``iterations``, ``factorizations``:
    one each per Newton step) and ``history`` (TP nm, sigma, scaled step) per iteration.
    ``converged`` False: ``message`` says why (``tp_nm`` NaN, the last iterate in
    ``equilibrium``, None where there was none)."""

    converged: bool
    tp_nm: float
    equilibrium: Equilibrium | None
    iterations: int
    factorizations: int
    message: str
    history: list = field(default_factory=list)
    kind: str = "fold"  # or "branch point (symmetric)" (see locate_end)
    approach_points: int = 0  # equilibria of the walk to the fold before the augmented Newton
    approach: str | None = None  # that walk: "arclength" (approach_fold) or "roll" (approach_fold_in_roll)

    @property
    def solves(self) -> int:
        """Equilibria and augmented Newton iterations: the cost as the dataset counts it."""
        return self.iterations + self.approach_points

    def boundary(self, index: int) -> Boundary:
        """The located point as a continuation's :class:`~physics.arclength.Boundary` (a
        fold, or for the symmetric branch point an eigenvalue crossing: the branch goes on)
        at ``index`` of its branch's points, stable before it.  Converged results only."""
        kind = "fold" if self.kind == "fold" else "eigenvalue crossing"
        return Boundary(self.tp_nm, self.equilibrium.min_spacing_nm, kind, index, True, False, self.equilibrium)

    @property
    def effort(self) -> str:
        """The cost in words, for messages."""
        how = " in roll" if self.approach == "roll" else ""
        walk = f", after the branch was followed{how} {self.approach_points} points" if self.approach_points else ""
        return f"{self.iterations} iterations{walk}"


def locate_fold(case, start: Equilibrium | SolverState, settings: FoldSettings | None = None) -> FoldResult:
    """The fold of the equilibrium branch through ``start`` (a state near it, on the branch
    or off it: an equilibrium 1-2 nm below the onset in TP, a neighbour's fold), with TP
    free, on ``case`` (a :class:`physics.Case`).  See the module docstring."""
    return _solve(case, _start_state(case, start), settings or FoldSettings(), symmetric=False)


def locate_end(case, start: Equilibrium | SolverState, settings: FoldSettings | None = None,
               approach: str | None = None) -> FoldResult:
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
    ``FoldResult.kind`` says which was solved.

    ``approach`` (asymmetric only; for a ``start`` on the branch whose end is wanted, e.g.
    the contact state just past the onset, never a neighbour's: from a state on another
    branch the walk finds that branch's fold): "first" follows the branch from ``start`` to
    near its TP minimum (:func:`approach_fold`) and solves the fold system from there;
    "fallback" does so only where the fold system from ``start`` does not converge.
    "roll" (for a ``start`` off the branch too, e.g. a neighbour's end): where the fold
    system from ``start`` does not converge, the branch at ``start``'s roll and on in roll
    to near its TP minimum (:func:`approach_fold_in_roll`), then the fold system.
    ``approach_points`` and ``factorizations`` count the walk, ``message`` says so."""
    if approach not in (None, "first", "fallback", "roll"):
        raise ValueError(f"approach must be None, 'first', 'fallback' or 'roll', got {approach!r}")
    settings = settings or FoldSettings()
    state = _start_state(case, start)
    sym = abs(state.v[2]) < 1e-3 * 1e-6 and mirror_symmetric(case.model)
    if sym or approach is None:
        return _solve(case, state, settings, symmetric=sym)
    first = None
    if approach in ("fallback", "roll"):
        first = _solve(case, state, settings, symmetric=False)
        if first.converged:
            return first
    along = "roll" if approach == "roll" else "arclength"
    walk = approach_fold_in_roll(case, state) if along == "roll" else approach_fold(case, state, toward=-1)
    if walk.state is None:
        if first is None:
            return FoldResult(False, math.nan, None, 0, walk.factorizations, f"the branch not approached: "
                              f"{walk.message}", approach_points=walk.points, approach=along)
        first.message += f"; the branch not approached either ({walk.message})"
        first.factorizations += walk.factorizations
        first.approach_points = walk.points
        first.approach = along
        return first
    # from the walk's end the fold is within ~0.1 (scaled) in roll: a first step up to that
    r = _solve(case, walk.state, dataclasses.replace(settings, radius=max(settings.radius, 0.1)), symmetric=False)
    r.message = f"{r.message} ({walk.message})"
    r.factorizations += walk.factorizations
    r.approach_points = walk.points
    r.approach = along
    if first is not None:
        r.message += f"; from the start: {first.message} in {first.iterations} iterations"
        r.iterations += first.iterations
        r.factorizations += first.factorizations
        r.history = first.history + r.history
    return r


@dataclass
class Approach:
    """Where :func:`approach_fold` stopped: ``state`` (None: no start on the branch, or a
    loss of stability before the fold), the ``points`` solved and their ``factorizations``."""

    state: SolverState | None
    points: int
    factorizations: int
    message: str


def approach_fold(case, start: Equilibrium | SolverState, toward: int = -1, ds: float = 0.1,
                  tol_nm: float = 0.005, max_points: int = 16, max_turn: float = 0.8) -> Approach:
    """Follow the equilibrium branch through ``start`` (first solved for at its TP) to the
    extremum of TP on it (``toward`` -1: TP falling to a minimum, the contact branch's end;
    +1: rising to a maximum, the flying branch's onset): a fold.

    Each step is a pseudo-arclength corrector (:class:`physics.continuation.BranchProblem`,
    scaled units, 1 = 10 nm) of length ``ds`` along the last point's tangent; the next length
    is the distance to the vertex of the parabola in TP through the new point (its TP and
    dTP/ds along its tangent) and the point before, at most twice the last (doubling where
    the parabola has no vertex on the way).  A step whose tangent turns by more than
    acos(``max_turn``) (~37 degrees) is halved and retried: near a sharp fold a long step
    lands on another branch.  Stops when the predicted TP change to the vertex is below
    ``tol_nm`` (the start for the fold system: within its basin) or after ``max_points``
    points.  A point that turns unstable before the vertex (TP still moving ``toward``) means
    stability is lost before the fold, which this does not locate: ``state`` None."""
    from .continuation import BranchProblem
    from .equilibrium import SolverSettings, newton
    from .reynolds import H_REF

    if toward not in (-1, 1):
        raise ValueError(f"toward must be -1 (a TP minimum) or +1 (a maximum), got {toward!r}")
    check_positive_numbers((("ds", ds), ("tol_nm", tol_nm)))
    state = _start_state(case, start)
    model = case.model
    nm = H_REF / NM  # nm per scaled unit
    # a corrector that needs more than 8 iterations: the step was too long (halved)
    prob = BranchProblem(model, case.conditions, case.interface_forces, SolverSettings(), 8)
    res = newton(model, state.p, state.v, (0, 1, 2), case.conditions, SolverSettings(), case.interface_forces)
    nfac = res.factorizations
    if not res.converged:
        return Approach(None, 0, nfac, f"no equilibrium at the start's TP ({res.message})")
    st = prob.wrap(res)
    t = prob.tangent(st, None)
    if t[3] * toward < 0:
        t = -t
    points = tries = 0
    stable = bool(st[1].stable)  # (a start past the fold: unstable, nothing to check)
    while points < max_points and tries < 2 * max_points:
        tries += 1
        u0 = prob.u(st)
        with np.errstate(over="ignore", invalid="ignore"):  # a step too long may overflow: it fails, is halved
            cur, its = prob.correct(st, t, u0 + ds * t, ds)
        nfac += its
        if cur is None:
            ds /= 2
            continue
        t_new = prob.tangent(cur, t)  # oriented as the last
        if t_new @ t < max_turn:
            ds /= 2
            continue
        points += 1
        prev_u, st, t = u0, cur, t_new
        u = prob.u(cur)
        # minimize f = -toward TP: the parabola through the new point (f, slope m along its
        # tangent) and the point before (f at its coordinate along that tangent)
        s1 = float(t @ (prev_u - u))
        f1, f2, m2 = -toward * prev_u[3], -toward * u[3], -toward * t[3]
        if m2 < 0 and stable and not cur[1].stable:
            return Approach(None, points, nfac, f"stability lost at TP = {u[3] * nm:.4f} nm before the "
                            "fold (not a fold)")
        stable = bool(cur[1].stable)
        c = (f1 - f2 - m2 * s1) / s1 ** 2
        step = -m2 / (2 * c) if c > 0 else -math.copysign(2 * abs(ds), m2)
        step = float(np.clip(step, -2 * abs(ds), 2 * abs(ds)))
        if abs(m2 * step / 2) * nm < tol_nm:
            return Approach(SolverState(cur[0].p_int, cur[0].v, model.shape), points, nfac,
                            f"the branch followed to within {tol_nm} nm of its TP "
                            f"{'minimum' if toward < 0 else 'maximum'} in {points} points")
        ds = step
    return Approach(SolverState(st[0].p_int, st[0].v, model.shape), points, nfac,
                    f"the branch followed for {points} points toward its TP "
                    f"{'minimum' if toward < 0 else 'maximum'} (not within {tol_nm} nm)")


def approach_fold_in_roll(case, start: Equilibrium | SolverState, first_step_urad: float = 5.0,
                          tol_nm: float = 0.005, max_points: int = 10, max_iter: int = 15,
                          max_tp_change_nm: float = 1.5) -> Approach:
    """The equilibrium branch at ``start``'s roll, then followed in roll to the minimum of
    TP on it: the sharp fold that ends a skewed slider's contact branch, where TP turns
    within ~1 nm while the roll runs on by 20-40 urad, is a regular minimum of TP(roll).

    Each point is a Newton solve at fixed roll with TP free (h_te, pitch, TP; at most
    ``max_iter`` iterations), from the last one moved along d(state)/d(roll) (the
    sensitivities of its factorization); the first step is ``first_step_urad`` down the
    slope dTP/droll, the next ones the secant step to dTP/droll = 0 (at most 4x the last;
    doubling where the slope's secant does not curve up).  Stops when the predicted TP
    change to the minimum is below ``tol_nm`` (the start for the fold system: within its
    basin).  ``start`` need not lie on the branch (a neighbour's end): its roll is held
    and the rest solved for; a roll where there is no such equilibrium (e.g. near 0, off
    the branch) gives ``state`` None with a message, and so does a point more than
    ``max_tp_change_nm`` from ``start``'s TP: with TP free, Newton or the walk can reach
    another branch of the same roll, e.g. the mirror-image sibling of a skewed design's
    contact branch, whose fold lies 2-6 nm lower (femto-six's design 133: 5.4 nm instead of
    11.0 without this).  No check of stability on the way: the caller checks the fold it
    leads to."""
    from .equilibrium import URAD, SolverSettings, newton, sensitivity

    check_positive_numbers((("first_step_urad", first_step_urad), ("tol_nm", tol_nm),
                            ("max_tp_change_nm", max_tp_change_nm)))
    state = _start_state(case, start)
    tp0 = float(state.v[3]) / NM
    model, free = case.model, (0, 1, 3)  # roll held
    settings = SolverSettings(max_iter=max_iter)

    def solve(p, v):
        return newton(model, p, v, free, case.conditions, settings, case.interface_forces)

    def along_roll(res):
        G_v, P_v = sensitivity(res)  # SI, the pressure re-equilibrated
        dv = np.insert(-np.linalg.solve(G_v[:, [0, 1, 3]], G_v[:, 2]), 2, 1.0)  # d(h, pitch, roll, TP)/d roll
        return dv, P_v @ dv

    res = solve(state.p, state.v)
    nfac, points = res.factorizations, 1
    history = []  # (roll, dTP/droll) per point
    step = 0.0
    while res.converged:
        if abs(res.v[3] / NM - tp0) > max_tp_change_nm:
            return Approach(None, points, nfac, f"the walk in roll left the start's neighbourhood (TP "
                            f"{res.v[3] / NM:.3f} nm, the start's {tp0:.3f} nm): another branch")
        try:
            dv, dp = along_roll(res)
        except np.linalg.LinAlgError:  # the branch turns in roll here: not a minimum of TP(roll)
            return Approach(None, points, nfac, f"the branch turns in roll at {res.v[2] / URAD:.1f} urad")
        history.append((float(res.v[2]), float(dv[3])))
        if len(history) == 1:
            step = -math.copysign(first_step_urad * URAD, dv[3])
        else:
            (r0, m0), (r1, m1) = history[-2:]
            last = abs(r1 - r0)
            curv = (m1 - m0) / (r1 - r0)
            step = -m1 / curv if curv > 0 else -math.copysign(2 * last, m1)
            step = float(np.clip(step, -4 * last, 4 * last))
            if abs(m1 * step / 2) / NM < tol_nm:
                return Approach(SolverState(res.p_int, res.v, model.shape), points, nfac,
                                f"the branch followed in roll to within {tol_nm} nm of its TP minimum in "
                                f"{points} points")
        if points >= max_points:
            return Approach(SolverState(res.p_int, res.v, model.shape), points, nfac,
                            f"the branch followed in roll for {points} points (not within {tol_nm} nm)")
        res = solve(res.p_int + dp * step, res.v + dv * step)
        nfac += res.factorizations
        points += 1
    roll = res.v[2] / URAD
    return Approach(None, points, nfac, f"no equilibrium at roll {roll:.1f} urad with TP free ({res.message})")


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
    (scaled), and sigma's gradient terms psi^T d(S_qq phi) by one finite difference of the
    Jacobian (:meth:`psi_dSqq_phi`; see the module docstring)."""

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

    def psi_dSqq_phi(self, phi, psi):
        """(psi^T d(S_qq phi)/dz_k for the four z_k, psi^T of the change of S_qq phi as the
        pressure takes dp0), from one residual/Jacobian evaluation: the adjoint form of the
        directional derivatives :meth:`dSqq_phi` and :meth:`dSqq_phi_hidden`.

        With the pressure eliminated, psi^T S_qq phi = Psi^T F_x Phi for the full system
        F = (R, G) in x = (p, v): Phi = (-R_P^-1 R_q phi, phi) (phi's pressure response) and
        Psi = (-R_P^-T G_P^T psi, psi) (psi's adjoint pressure), so its derivative along any
        dx is Psi^T F_xx[dx, Phi] = Psi^T F_xx[Phi, dx] (second derivatives commute): the
        row Psi^T (F_x(x + eps Phi) - F_x(x)) / eps, one Jacobian difference along Phi, gives
        it along every direction at once (a step's dz_k with the pressure along Z_k, and
        dp0).  Requires the model's Jacobian to be the derivative of its residual (the
        equilibrium Newton converges quadratically on it; tests/test_folds.py compares the
        two forms)."""
        problem, model, scale, eps = self.problem, self.problem.model, self.problem.scale, self.problem.eps
        ev, bal, lu = self.ev, self.bal, self.lu
        phi_v = scale[:3] * phi
        phi_p = -lu.solve(ev.R_v[:, :3] @ phi_v)
        psi_p = -lu.solve(bal.G_P.T @ psi, trans="T")
        vk = self.v.copy()
        vk[:3] += eps * phi_v
        pk = self.p + eps * phi_p
        evk = model.evaluate(pk, vk)
        balk = force_balance(model, evk, pk, vk, problem.conditions, problem.forces)
        d_p = (evk.R_P.T @ psi_p - ev.R_P.T @ psi_p + (balk.G_P - bal.G_P).T @ psi) / eps
        d_v = ((evk.R_v - ev.R_v).T @ psi_p + (balk.G_v - bal.G_v).T @ psi) / eps
        return d_p @ self.Zv + d_v * scale, float(d_p @ self.dp0)

    def dSqq_phi(self, phi, k):
        """d(S_qq phi)/dz_k by a difference along z_k, the pressure along Z_k: the
        directional form (one evaluation per direction; the augmented Newton takes
        :meth:`psi_dSqq_phi`, tested against this)."""
        vk = self.v.copy()
        vk[k] += self.problem.eps * self.problem.scale[k]
        return self._directional(phi, self.p + self.problem.eps * self.Zv[:, k], vk)

    def dSqq_phi_hidden(self, phi):
        """The first-order change of S_qq phi when the pressure takes its correction dp0 at
        fixed v (so the sigma equation of a step from an unconverged pressure is Newton's:
        without it the augmented Newton converged in pairs of steps, one of them barely
        shrinking, wherever the previous step left a pressure residual)."""
        return self._directional(phi, self.p + self.problem.eps * self.dp0, self.v)

    def _directional(self, phi, pk, vk):
        """(S_qq phi at (pk, vk) - S_qq phi here) / eps, the pressure solve's Jacobian
        here corrected to first order."""
        problem, model, scale, eps = self.problem, self.problem.model, self.problem.scale, self.problem.eps
        ev, bal, lu = self.ev, self.bal, self.lu
        if self._base is None or self._base[0] is not phi:
            u0 = lu.solve((ev.R_v[:, :3] * scale[:3]) @ phi)
            self._base = (phi, (bal.G_v[:, :3] * scale[:3]) @ phi - bal.G_P @ u0)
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
