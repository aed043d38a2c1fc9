"""Pseudo-arclength continuation of slider equilibria in the protrusion TP, through folds.

Near lubricant contact the equilibria of a TFC slider are multi-valued in TP: the branch
folds back (a turning point, where det K changes sign and the slider jumps).  Natural
continuation in TP stops or jumps there; the generic engine of :mod:`physics.arclength`
follows the branch in the scaled coordinates u = (h_te, L pitch, B roll, TP) / 10 nm.
This module is the slider's side of its contract (:class:`BranchProblem`: the tangent
from the same bordered factorization the Newton corrector uses, pressure eliminated) and
the drivers, each on a :class:`physics.Case` with a keyword form for a slider:
:func:`sweep_case` / :func:`sweep_protrusion` (one branch), :func:`trace_case` /
:func:`trace_branches` (a design's flying branch through its fold and the contact branch
it jumps to), :func:`jump_case` / :func:`jump_to_contact` (onto that contact branch) and
:func:`locate_case` / :func:`locate_boundaries` (the onset and end near guesses).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .arclength import Boundary, ContinuationSettings, Status, continue_branch, first_loss
from .case import Case, keyword_case
from .equilibrium import (
    NM,
    Equilibrium,
    NewtonResult,
    SolverSettings,
    _var_scale,
    build_equilibrium,
    newton,
    sensitivity,
    solve_case,
)
from .singular import FoldSettings

__all__ = ["Boundary", "Branch", "BranchSet", "ContinuationSettings", "LocalBoundaries", "Status",
           "first_loss", "jump_case", "jump_to_contact", "locate_boundaries", "locate_case", "sweep_case",
           "sweep_protrusion", "trace_branches", "trace_case"]


@dataclass
class Branch:
    """Equilibria in branch order (unstable ones included) and their stability changes.

    ``converged``: every point converged and the branch ended cleanly, either at the end of
    the range (``reached_end``) or by turning back out of it through its start (after a
    fold), or after the stability changes asked for; ``status`` says which
    (:class:`physics.arclength.Status`), ``message`` where and why the continuation
    stopped or failed."""

    points: list
    boundaries: list[Boundary]
    converged: bool
    message: str
    steps_rejected: int = 0
    newton_iterations: int = 0  # corrector iterations of the accepted points
    rejected_iterations: int = 0  # iterations spent on trial steps that were rejected
    status: Status | None = None

    def _arr(self, name):
        return np.array([getattr(p, name) for p in self.points])

    @property
    def reached_end(self) -> bool:
        return self.status is Status.REACHED_END

    @property
    def first_loss(self) -> Boundary | None:
        """The first point where the branch loses stability (None: it does not)."""
        return first_loss(self.boundaries)

    @property
    def tp_nm(self):
        return self._arr("protrusion_nm")

    @property
    def min_spacing_nm(self):
        return self._arr("min_spacing_nm")

    @property
    def fh_transducer_nm(self):
        return self._arr("fh_transducer_nm")

    @property
    def stable(self):
        return self._arr("stable").astype(bool)

    @property
    def det_k(self):
        return self._arr("det_k")

    def __len__(self):
        return len(self.points)


# ---------------------------------------------------------------------------------------
# the slider


class BranchProblem:
    """Continuation of slider equilibria in TP (pressure eliminated by the bordered solve)."""

    FREE = (0, 1, 2, 3)

    def __init__(self, model, conditions, interface_forces, settings: SolverSettings, max_iter: int):
        self.model, self.conditions, self.interface_forces = model, conditions, interface_forces
        self.scale = _var_scale(model)
        self.settings = SolverSettings(tol=settings.tol, max_iter=max_iter,
                                       reuse_factorization=settings.reuse_factorization)

    # states are (NewtonResult, Equilibrium)
    def u(self, state):
        return state[0].v / self.scale

    def param(self, state):
        return state[0].v[3] / NM

    def spacing(self, state):
        return state[1].min_spacing_nm

    def public(self, state):
        return state[1]

    def release(self, state):
        """Drop the factorization of a point the continuation has left (memory)."""
        state[0].lu = state[0].ev = state[0].bal = state[0].sens = None

    def describe(self, state):
        return f"TP = {self.param(state):.4f} nm (d* = {state[1].min_spacing_nm:.4f} nm)"

    def stability(self, state):
        eq = state[1]
        return bool(eq.stable), float(eq.det_k), float(eq.eigenvalues.real.min())

    def tangent(self, state, previous):
        J = sensitivity(state[0])[0][:, list(self.FREE)] * self.scale  # (3, 4), scaled
        _, _, vt = np.linalg.svd(J)
        t = vt[-1]
        if previous is not None and t @ previous < 0:
            t = -t
        return t / np.linalg.norm(t)

    def correct(self, state, t, u_pred, ds):
        nr = state[0]
        dp = (sensitivity(nr)[1][:, list(self.FREE)] * self.scale) @ (u_pred - self.u(state))
        v0 = u_pred * self.scale
        res = newton(self.model, nr.p_int + dp, v0, self.FREE, self.conditions, self.settings, self.interface_forces,
                     constraint=(t, u_pred))
        if not res.converged:
            return None, res.iterations
        return self.wrap(res), res.iterations

    def wrap(self, res):
        return res, build_equilibrium(self.model, self.conditions, res, res.v[3] / NM, self.interface_forces)

    def at_param(self, state, tp_nm):
        """The equilibrium at TP = ``tp_nm`` near ``state``: the first-order predictor along
        the branch (dq/dTP at fixed TP from the sensitivities), then Newton at fixed TP."""
        nr = state[0]
        v0, p0 = nr.v.copy(), nr.p_int
        dtp = tp_nm * NM - v0[3]
        if dtp != 0.0 and nr.lu is not None:
            S, Z = sensitivity(nr)
            try:
                dq = np.linalg.solve(S[:, :3], -S[:, 3]) * dtp
                p0 = p0 + Z[:, :3] @ dq + Z[:, 3] * dtp
                v0[:3] += dq
            except np.linalg.LinAlgError:  # at a fold: no predictor
                pass
        v0[3] = tp_nm * NM
        res = newton(self.model, p0, v0, (0, 1, 2), self.conditions, self.settings, self.interface_forces)
        return self.wrap(res) if res.converged else None


def sweep_protrusion(slider, tp_nm=(0.0, 20.0), interface=None, profile="B", conditions=None, grid=None,
                     start: Equilibrium | None = None, settings: ContinuationSettings | None = None,
                     solver: SolverSettings | None = None, progress: bool | Callable = False,
                     max_boundaries: int | None = None) -> Branch:
    """Follow the equilibrium branch from TP = ``tp_nm[0]`` to ``tp_nm[1]`` (nm) through
    folds, by pseudo-arclength continuation.

    Returns a :class:`Branch` with every equilibrium in branch order (unstable ones
    included) and ``boundaries``: each change of stability, located to
    ``settings.boundary_tol`` (0.01 nm) in TP, with its kind (fold or eigenvalue
    crossing).  ``progress=True`` shows a progress bar (tqdm), or pass a callable taking
    the fraction done.  ``max_boundaries`` ends the sweep after that many stability
    changes.  A sweep that cannot continue says where and why (``converged`` is False,
    ``message``), keeping the points it found; one whose first point has no equilibrium
    returns a Branch holding that failed point and the reason.  Without ``start`` the first
    point is a cold start (:func:`physics.solve_equilibrium`: the flying state at
    ``tp_nm[0]`` where it exists, else the state in solid contact).
    """
    return sweep_case(keyword_case(slider, conditions, grid, profile, interface), tp_nm, start, settings, solver,
                      progress, max_boundaries)


def sweep_case(case: Case, tp_nm=(0.0, 20.0), start: Equilibrium | None = None,
               settings: ContinuationSettings | None = None, solver: SolverSettings | None = None,
               progress: bool | Callable = False, max_boundaries: int | None = None) -> Branch:
    """:func:`sweep_protrusion` on a :class:`physics.Case`."""
    settings = settings or ContinuationSettings()
    solver = solver or SolverSettings()
    t0, t1 = (float(v) for v in tp_nm)
    if not (math.isfinite(t0) and math.isfinite(t1)) or t0 == t1:
        raise ValueError(f"tp_nm must be two different finite values, got {tp_nm!r}")
    eq0 = solve_case(case, t0, start, solver)
    if not eq0.converged:
        return Branch([eq0], [], False, f"no equilibrium at the start TP = {t0} nm: {eq0.message}",
                      status=Status.NO_START)
    problem = BranchProblem(case.model, case.conditions, case.interface_forces, solver,
                             settings.max_corrector_iterations)
    # re-solve the start on the continuation's own footing (keeps its factorization)
    st0 = eq0.state
    first = problem.at_param((NewtonResult(st0.p.copy(), st0.v.copy(), True, 0, 0, ""), eq0), t0)
    if first is None:
        return Branch([eq0], [], False, f"could not restart the equilibrium at TP = {t0} nm", status=Status.NO_START)

    bar = None
    cb = progress if callable(progress) else None
    if progress is True:
        from tqdm.auto import tqdm

        bar = tqdm(total=1000, desc=f"TP sweep {t0:g}->{t1:g} nm", unit="‰", leave=False)

        def cb(frac, _bar=bar):
            _bar.n = int(1000 * frac)
            _bar.refresh()

    try:
        res = continue_branch(problem, first, t1, settings, cb, max_boundaries)
    finally:
        if bar is not None:
            bar.close()
    return Branch([st[1] for st in res.states], res.boundaries, res.ok, res.message, res.rejected,
                  res.iterations, res.wasted_iterations, res.status)


# ---------------------------------------------------------------------------------------
# the branch set of a design: flying branch through its fold, and the contact branch


def jump_to_contact(slider, fold_eq, tp_nm, interface, profile="B", conditions=None, grid=None,
                    pushes_nm=(0.5, 1.0, 0.25, 1.5)):
    """The state the slider jumps to past a fold: an equilibrium at ``tp_nm`` found by
    pushing the fold state into the disk (its spacing lowered by d* + push) and letting
    Newton settle.  Returns a stable equilibrium well below the fold's d*, or None."""
    return jump_case(keyword_case(slider, conditions, grid, profile, interface), fold_eq, tp_nm, pushes_nm)


CONTACT_DROP_NM = 0.5  # a state in solid contact lies this far below the onset's d* at least (the jump: ~3 nm)


def below_onset(eq, onset_min_spacing_nm: float) -> bool:
    """``eq`` is on the solid-contact branch of a design whose onset has d* =
    ``onset_min_spacing_nm``: its d* lies :data:`CONTACT_DROP_NM` below it or more."""
    return eq.min_spacing_nm < onset_min_spacing_nm - CONTACT_DROP_NM


def jump_case(case: Case, fold_eq, tp_nm, pushes_nm=(0.5, 1.0, 0.25, 1.5)):
    """:func:`jump_to_contact` on a :class:`physics.Case`."""
    for push in pushes_nm:
        st = fold_eq.state.moved(-(fold_eq.min_spacing_nm + push) * NM)
        eq = solve_case(case, tp_nm, st)
        if eq.converged and eq.stable and below_onset(eq, fold_eq.min_spacing_nm):
            return eq
    return None


@dataclass
class BranchSet:
    """The branches of one design over a TP range (see :func:`trace_branches`)."""

    flying: Branch
    contact_up: Branch | None = None
    contact_down: Branch | None = None
    onset: Boundary | None = None  # first loss of stability on the flying branch (A)
    end: Boundary | None = None  # where the contact branch loses stability as TP falls (C)
    jump: dict | None = None

    def branches(self) -> list[tuple[str, Branch]]:
        return [(k, b) for k in ("flying", "contact_up", "contact_down") if (b := getattr(self, k)) is not None]


def trace_branches(slider, tp_nm=(0.0, 45.0), interface=None, profile="B", conditions=None, grid=None,
                   settings: ContinuationSettings | None = None) -> BranchSet:
    """Trace a design through lubricant contact: the flying branch from TP = ``tp_nm[0]``
    through its fold (the onset A), then the solid-contact branch the slider jumps to,
    up to ``tp_nm[1]`` and down until it loses stability (the end C).

    The first branch starts at the cold start at ``tp_nm[0]`` (see
    :func:`physics.solve_equilibrium`); a range that begins past the fold, where no flying
    state exists, starts on the contact branch (its points have d* < 0) and has no onset.
    If even that first point has no equilibrium, ``flying`` is a failed Branch saying why."""
    return trace_case(keyword_case(slider, conditions, grid, profile, interface), tp_nm, settings)


JUMP_PAST_FOLD_NM = 0.02  # the jump to contact starts this far past the located onset


def trace_case(case: Case, tp_nm=(0.0, 45.0), settings: ContinuationSettings | None = None,
               boundaries_only: bool = False) -> BranchSet:
    """:func:`trace_branches` on a :class:`physics.Case`; ``boundaries_only``: only what the
    onset and the end need (the flying branch up to its first loss of stability, no
    contact branch above the jump)."""
    t0, t1 = tp_nm
    flying = sweep_case(case, (t0, t1), settings=settings, max_boundaries=1 if boundaries_only else None)
    out = BranchSet(flying)
    if flying.first_loss is None or case.interface is None:
        return out
    out.onset = flying.first_loss
    tp_jump = out.onset.tp_nm + JUMP_PAST_FOLD_NM
    jump = jump_case(case, out.onset.point, tp_jump)
    if jump is None:
        out.jump = None
        return out
    out.jump = {"tp_nm": tp_jump, "from_min_spacing_nm": out.onset.min_spacing_nm,
                "to_min_spacing_nm": jump.min_spacing_nm}
    if not boundaries_only:
        out.contact_up = sweep_case(case, (tp_jump, t1), start=jump, settings=settings)
    out.contact_down = sweep_case(case, (tp_jump, t0), start=jump, settings=settings, max_boundaries=1)
    out.end = out.contact_down.first_loss
    return out


# ---------------------------------------------------------------------------------------
# the boundaries of a design, searched only near a guess (verifying a surrogate)


@dataclass
class LocalBoundaries:
    """Result of :func:`locate_boundaries`: the verified ``onset`` and ``end`` (solver
    precision: ``ContinuationSettings.boundary_tol`` in TP, or Newton's on the augmented
    systems), the local branch pieces that were traced or chained, the cost (equilibria
    solved, each Newton iteration on an augmented system counted as one; wall seconds) and
    messages saying how each boundary was reached (or why it was not)."""

    onset: Boundary | None = None
    end: Boundary | None = None
    pieces: dict = field(default_factory=dict)  # name -> Branch
    equilibria: int = 0
    seconds: float = 0.0
    messages: list = field(default_factory=list)
    augmented_iterations: int = 0  # Newton iterations on the fold / branch-point systems


LOCATE_METHODS = ("direct", "continuation")
CONTACT_CHAIN_STEP_NM = 2.5
# The fold solved for from a state margin below the guessed onset (0.5-2 nm) takes a larger
# first step than FoldSettings' default cap (0.1 = 1 nm instead of 0.2 nm): 6-8 iterations
# instead of 9-17 on femto-small's designs 0, 5, 10 (the same folds to 1e-12 nm); the end's
# default cap is kept (its branch point takes 8-9 either way)
NEAR_FOLD = FoldSettings(radius=0.1)


def locate_boundaries(slider, onset_guess: float, end_guess: float | None = None, tp_nm=(0.0, 45.0),
                      interface=None, profile="B", conditions=None, grid=None,
                      settings: ContinuationSettings | None = None, margin_nm: float = 1.0,
                      chain_step_nm: float = 5.0, method: str = "direct",
                      starts: dict | None = None) -> LocalBoundaries:
    """Find the onset (first loss of stability of the flying branch) and the end (where the
    contact branch loses stability going down in TP) of one design, tracing only near
    guesses of them.

    Onset: warm-started solves in steps of at most ``chain_step_nm`` carry the stable
    flying state from TP = ``tp_nm[0]`` up to ``onset_guess - margin_nm`` (cheap: a few
    Newton iterations each, no continuation); from there the branch is followed by
    pseudo-arclength continuation to its first loss of stability.  End: the slider is
    jumped onto the contact branch past the onset (as :func:`trace_branches` does), carried
    down the same way to ``end_guess + margin_nm`` and followed down to its first loss of
    stability.  A chained step that does not land on a stable state of the branch (it is
    past the boundary: the guess was off) is dropped and the continuation starts from the
    last good state, so the answer is the solver's whatever the guess; only the cost
    depends on it.

    ``method="direct"`` (the default) replaces each follow-and-bisect by Newton on the
    augmented system from the chained state (:func:`physics.folds.locate_fold` for the
    onset, :func:`physics.folds.locate_end` for the end): the singular point itself, to
    Newton's precision, in ~10 factorizations.  It is accepted when it converged on the
    right side of its start (above it for the onset, below for the end, inside the range)
    and on the right branch (flying: d* > 0; contact: d* below the onset's by CONTACT_DROP_NM, 0.5 nm);
    otherwise the continuation takes over from the same state, with a message.  It finds
    the singular point nearest the start, which is the first loss of stability when no
    other fold lies between them (true of every design traced so far).
    ``"continuation"``: today's follow-and-bisect only.

    ``starts`` ({"flying": ..., "contact": ...}, :class:`physics.equilibrium.AttitudeGuess`
    each, e.g. a surrogate's predicted states at ``onset_guess - margin_nm`` and
    ``end_guess + margin_nm``): the state there is first solved for from that attitude (one
    Newton solve, ~7 iterations) instead of carried there from TP = ``tp_nm[0]`` (flying) or
    from the jump past the onset (contact); where it gives no stable state of its branch,
    the state is carried there as without it (with a message).
    """
    return locate_case(keyword_case(slider, conditions, grid, profile, interface), onset_guess, end_guess, tp_nm,
                       settings, margin_nm, chain_step_nm, method, starts)


def locate_case(case: Case, onset_guess: float, end_guess: float | None = None, tp_nm=(0.0, 45.0),
                settings: ContinuationSettings | None = None, margin_nm: float = 1.0,
                chain_step_nm: float = 5.0, method: str = "direct", starts: dict | None = None) -> LocalBoundaries:
    """:func:`locate_boundaries` on a :class:`physics.Case`."""
    import time

    if method not in LOCATE_METHODS:
        raise ValueError(f"method must be one of {LOCATE_METHODS}, got {method!r}")
    settings = settings or ContinuationSettings()
    t_start, t_stop = (float(v) for v in tp_nm)
    out = LocalBoundaries()
    t0 = time.perf_counter()

    def finish():
        out.seconds = time.perf_counter() - t0
        return out

    def chain(eq, target, on_branch, visited, step_nm=chain_step_nm):
        """Warm-started solves from eq toward TP = target; the last state on the branch."""
        n = max(1, math.ceil(abs(target - eq.protrusion_nm) / step_nm))
        for tp in np.linspace(eq.protrusion_nm, target, n + 1)[1:]:
            nxt = solve_case(case, float(tp), eq)
            out.equilibria += 1
            if not (nxt.converged and nxt.stable and on_branch(nxt)):
                out.messages.append(f"chained start stopped before TP = {tp:.3f} nm")
                break
            eq = nxt
            visited.append(eq)
        return eq

    def direct(name, eq, visited, lo, hi, on_branch):
        """The singular point from eq by the augmented system, or None (continuation next)."""
        from .folds import locate_end, locate_fold

        # (the end's start is on the contact branch, chained from the jump: on an asymmetric
        # slider the branch may be walked to its sharp fold where the fold system alone fails)
        r = locate_fold(case, eq, NEAR_FOLD) if name == "flying" else locate_end(case, eq, approach="fallback")
        out.equilibria += r.solves
        out.augmented_iterations += r.iterations
        tol = settings.boundary_tol
        ok = r.converged and lo - tol <= r.tp_nm <= hi + tol and on_branch(r.equilibrium)
        if not ok:
            why = r.message if not r.converged else f"TP = {r.tp_nm:.3f} nm, d* = {r.equilibrium.min_spacing_nm:.3f} nm"
            out.messages.append(f"{name}: the augmented system from TP = {eq.protrusion_nm:.3f} nm was not "
                                f"accepted ({why}); continuation instead")
            return None
        out.pieces[name] = Branch(visited + [r.equilibrium], [], True, f"chained solves, then the {r.kind} "
                                  f"solved for directly in {r.effort}")
        return r.boundary(len(visited))

    def follow(name, eq, stop):
        if abs(stop - eq.protrusion_nm) < 1e-9:  # the start is already at the range's end: nothing to follow
            return None, Branch([eq], [], True, f"the start is at the end of the range (TP = {stop} nm)")
        br = sweep_case(case, (eq.protrusion_nm, stop), start=eq, settings=settings, max_boundaries=1)
        out.pieces[name] = br
        out.equilibria += len(br.points)
        return br.first_loss, br

    def seeded(name, tp, on_branch):
        """The state at tp from ``starts[name]`` (an AttitudeGuess), if a stable one of the branch."""
        if name not in (starts or {}):
            return None
        eq = solve_case(case, tp, starts[name])
        out.equilibria += 1
        if eq.converged and eq.stable and on_branch(eq):
            out.messages.append(f"{name}: started from the guessed attitude at TP = {tp:.3f} nm")
            return eq
        why = eq.message if not eq.converged else ("unstable" if not eq.stable else "on the other branch")
        out.messages.append(f"{name}: the guessed attitude at TP = {tp:.3f} nm gave no stable state of the "
                            f"branch ({why}); carried there instead")
        return None

    # -- onset: the stable flying state carried up to below the guess, then the branch ----
    d_floor = 0.0  # a flying state is not in solid contact (the contact branch has d* < 0)
    flying = lambda e: e.min_spacing_nm > d_floor  # noqa: E731
    t_below = max(t_start, min(onset_guess - margin_nm, t_stop))
    start = seeded("flying", t_below, flying)
    if start is not None:
        visited = [start]
    else:
        base = solve_case(case, t_start)
        out.equilibria += 1
        if not (base.converged and base.stable):
            out.messages.append(f"no stable flying equilibrium at TP = {t_start} nm: {base.message}")
            return finish()
        visited = [base]
        start = chain(base, t_below, flying, visited)
    if method == "direct":
        out.onset = direct("flying", start, visited, start.protrusion_nm, t_stop, flying)
    if out.onset is not None:
        out.messages.append(f"onset: fold solved for directly from TP = {start.protrusion_nm:.3f} nm")
    else:
        out.onset, fly = follow("flying", start, t_stop)
        if out.onset is None:
            out.messages.append(f"no onset above TP = {start.protrusion_nm:.3f} nm: {fly.message}")
            return finish()
        out.messages.append(f"onset: flying branch followed from TP = {start.protrusion_nm:.3f} nm")
    if end_guess is None or case.interface is None:
        return finish()

    # -- end: jump to contact, carried down to above the guess, then down the branch -----
    tp_jump = out.onset.tp_nm + JUMP_PAST_FOLD_NM
    in_contact = lambda e: below_onset(e, out.onset.min_spacing_nm)  # noqa: E731
    t_above = min(tp_jump, max(end_guess + margin_nm, t_start))
    start = seeded("contact", t_above, in_contact)
    if start is not None:
        visited = [start]
    else:
        jump = jump_case(case, out.onset.point, tp_jump)
        out.equilibria += 1
        if jump is None:
            out.messages.append("no stable contact state found past the onset")
            return finish()
        visited = [jump]
        # down the contact branch in shorter steps for the direct method: a step of 4-5 nm can
        # land on an unstable state and leave the augmented Newton a start far above the end
        step = min(chain_step_nm, CONTACT_CHAIN_STEP_NM) if method == "direct" else chain_step_nm
        start = chain(jump, t_above, in_contact, visited, step)
    if method == "direct":
        out.end = direct("contact_down", start, visited, t_start, start.protrusion_nm, in_contact)
    if out.end is not None:
        out.messages.append(f"end: solved for directly from TP = {start.protrusion_nm:.3f} nm")
        return finish()
    out.end, down = follow("contact_down", start, t_start)
    if out.end is None:
        out.messages.append(f"no end below TP = {start.protrusion_nm:.3f} nm: {down.message}")
    else:
        out.messages.append(f"end: contact branch followed from TP = {start.protrusion_nm:.3f} nm")
    return finish()
