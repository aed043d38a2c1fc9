"""Pseudo-arclength continuation, generic over a problem: the engine and its contract.

A *problem* is a branch of solutions G(u) = 0 of n equations in n + 1 scaled unknowns u,
the last of which is the continuation parameter.  The engine follows the branch through
folds:

* the tangent t: the null vector of the Jacobian dG/du (supplied by the problem),
* a predictor u + ds t,
* a corrector: Newton on [G = 0, t . (u - u_pred) = 0] (supplied by the problem),

with step-size control on the corrector's iteration count and the tangent's turn.  Every
change of stability between two points is located by regula falsi (Illinois) along the
predictor line on the smallest real part of the stiffness eigenvalues, which changes sign
exactly where stability does; a change where the parameter turns back is a *fold*, one
where it goes on an *eigenvalue crossing*.

The contract is :class:`ContinuationProblem`; the slider's implementation lives in
:mod:`physics.continuation` (equilibria of the air bearing in TP), the small models whose
folds are known in closed form in ``tests/problems.py``.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, TypeVar

import numpy as np

State = TypeVar("State")


def check_positive_numbers(pairs) -> None:
    """ValueError naming the first (name, value) of ``pairs`` whose value is not a finite
    number > 0 (a bool is not a number here)."""
    for name, v in pairs:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a positive number, got {v!r}")

class ContinuationProblem(Protocol[State]):
    """What :func:`continue_branch` needs from a problem.  A *state* is whatever the
    problem uses to hold a solution (the slider: its Newton result and equilibrium)."""

    def u(self, state: State) -> np.ndarray:
        """Scaled coordinates of the solution (n + 1 values, the parameter last)."""

    def param(self, state: State) -> float:
        """The continuation parameter in user units (the slider: TP in nm)."""

    def spacing(self, state: State) -> float:
        """The quantity reported with each boundary (the slider: d*, nm)."""

    def public(self, state: State) -> Any:
        """What a :class:`Boundary` hands to the user as its ``point``."""

    def describe(self, state: State) -> str:
        """A short text for messages ("TP = 3.2 nm (d* = 1.1 nm)")."""

    def release(self, state: State) -> None:
        """The engine has moved past ``state``: drop what it no longer needs (memory)."""

    def stability(self, state: State) -> tuple[bool, float, float]:
        """(stable, det K, smallest real part of K's eigenvalues)."""

    def tangent(self, state: State, previous: np.ndarray | None) -> np.ndarray:
        """Unit tangent of the branch (n + 1), oriented along ``previous`` when given."""

    def correct(self, state: State, t: np.ndarray, u_pred: np.ndarray,
                ds: float) -> tuple[State | None, int]:
        """The solution on the hyperplane t . (u - u_pred) = 0 near ``state``, and the
        corrector's iterations; None when it does not converge."""

    def at_param(self, state: State, value: float) -> State | None:
        """The solution at parameter ``value`` (user units) near ``state``, or None."""


class Status(enum.Enum):
    """How a continuation ended (:attr:`EngineResult.status`)."""

    REACHED_END = "reached the end of the range"
    TURNED_BACK = "turned back out of the range"
    BOUNDARY_LIMIT = "stopped after the requested number of stability changes"
    MAX_POINTS = "stopped at the cap on points"
    STEP_TOO_SMALL = "the corrector failed at the minimum step"
    NO_START = "no solution to start from"

    @property
    def ok(self) -> bool:
        """The branch ended cleanly (every point converged)."""
        return self in (Status.REACHED_END, Status.TURNED_BACK, Status.BOUNDARY_LIMIT)


@dataclass(frozen=True)
class ContinuationSettings:
    """Step control in scaled units (1 = 10 nm of spacing or TP for the slider).

    ``ds`` first step, within [``ds_min``, ``ds_max``]; the step grows by 1.5 when the
    corrector takes fewer than ``target_iterations`` and shrinks by 0.6 when it takes more,
    and is halved when the corrector fails or the tangent turns by more than
    ``max_turn_deg``.  ``max_points`` caps a branch; ``boundary_tol`` is the precision of a
    located stability change in the problem's parameter (nm of TP for the slider);
    ``max_corrector_iterations`` the Newton iterations a corrector may take."""

    ds: float = 0.05
    ds_min: float = 1e-4
    ds_max: float = 0.25
    max_points: int = 2000
    target_iterations: int = 4
    max_turn_deg: float = 20.0
    boundary_tol: float = 0.01
    max_corrector_iterations: int = 12

    def __post_init__(self):
        check_positive_numbers((name, getattr(self, name)) for name in ("ds", "ds_min", "ds_max", "boundary_tol"))
        if not self.ds_min <= self.ds <= self.ds_max:
            raise ValueError(f"need ds_min <= ds <= ds_max, got ds_min={self.ds_min!r}, ds={self.ds!r}, "
                             f"ds_max={self.ds_max!r}")
        for name in ("max_points", "target_iterations", "max_corrector_iterations"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < (2 if name == "max_points" else 1):
                raise ValueError(f"{name} must be an integer >= {2 if name == 'max_points' else 1}, got {v!r}")
        v = self.max_turn_deg
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (0 < v < 180):
            raise ValueError(f"max_turn_deg must be within (0, 180) degrees, got {v!r}")


@dataclass
class Boundary:
    """A change of stability along a branch, located to ``boundary_tol`` in the parameter.

    ``index``: it lies between ``points[index - 1]`` and ``points[index]``.  ``kind`` is
    ``"fold"`` (a turning point in the parameter, where det K changes sign and the slider
    jumps) or ``"eigenvalue crossing"`` (stability changes while the branch goes on in the
    same direction, e.g. a roll mode losing stiffness)."""

    tp_nm: float
    min_spacing_nm: float
    kind: str
    index: int
    stable_before: bool
    stable_after: bool
    point: Any = field(default=None, repr=False)

    @property
    def loses_stability(self) -> bool:
        """Stable before, unstable after (in the direction the branch was followed)."""
        return self.stable_before and not self.stable_after


def first_loss(boundaries: list[Boundary]) -> Boundary | None:
    """The first boundary where the branch loses stability, or None."""
    return next((b for b in boundaries if b.loses_stability), None)


@dataclass
class EngineResult:
    """What :func:`continue_branch` found: the states in branch order, the stability
    changes, how it ended (``status``, ``message`` with where and why), the steps it
    rejected and the corrector iterations of accepted points and of rejected trials."""

    states: list
    boundaries: list[Boundary]
    status: Status
    message: str
    rejected: int = 0
    iterations: int = 0
    wasted_iterations: int = 0

    @property
    def ok(self) -> bool:
        return self.status.ok


def continue_branch(problem: ContinuationProblem, state0, stop: float, settings: ContinuationSettings,
                    progress: Callable[[float], None] | None = None,
                    max_boundaries: int | None = None) -> EngineResult:
    """Follow the branch of ``problem`` from ``state0`` until its parameter passes
    ``stop`` (landing on it exactly), it turns back out of the range, ``max_boundaries``
    stability changes were found, or it cannot go on (see :class:`Status`).
    ``progress`` receives the fraction of the range done."""
    s = settings
    p0 = problem.param(state0)
    direction = 1.0 if stop >= p0 else -1.0
    states = [state0]
    boundaries: list[Boundary] = []
    t = problem.tangent(state0, None)
    if t[-1] * direction < 0:
        t = -t
    ds = s.ds
    rejected = iterations = wasted = 0
    span = abs(stop - p0)

    def done(status: Status, message: str) -> EngineResult:
        return EngineResult(states, boundaries, status, message, rejected, iterations, wasted)

    while True:
        if len(states) >= s.max_points:
            return done(Status.MAX_POINTS, f"stopped at the cap of {s.max_points} points")
        cur = states[-1]
        u_pred = problem.u(cur) + ds * t
        new, its = problem.correct(cur, t, u_pred, ds)
        t_new = None
        if new is not None:
            t_new = problem.tangent(new, t)
            turn = math.degrees(math.acos(min(1.0, max(-1.0, float(t @ t_new)))))
            if turn > s.max_turn_deg:
                new = None
        if new is None:
            rejected += 1
            wasted += its
            ds *= 0.5
            if ds < s.ds_min:
                return done(Status.STEP_TOO_SMALL,
                            f"continuation cannot proceed past {problem.describe(cur)}: the corrector "
                            f"fails even at the minimum step {s.ds_min:g}")
            continue
        st_a = problem.stability(cur)[0]
        st_b = problem.stability(new)[0]
        if st_a != st_b:
            # a fold is a turning point in the parameter; a stability change without one is
            # an eigenvalue crossing (e.g. a symmetry-breaking roll mode: det K changes
            # sign, but the branch goes on through it)
            kind = "fold" if np.sign(t[-1]) != np.sign(t_new[-1]) else "eigenvalue crossing"
            boundaries.append(_locate(problem, cur, t, ds, kind, len(states), st_a, st_b, s))
        states.append(new)
        iterations += its
        problem.release(cur)
        t = t_new
        if max_boundaries is not None and len(boundaries) >= max_boundaries:
            return done(Status.BOUNDARY_LIMIT,
                        f"stopped after {len(boundaries)} stability change(s) at {problem.describe(new)}")
        if progress is not None:
            progress(min(1.0, abs(problem.param(new) - p0) / span) if span else 1.0)
        pn = problem.param(new)
        if (pn - stop) * direction >= 0:
            # land exactly on the end value: back from the point that passed it (the nearest,
            # and the one whose factorization the predictor can still use), else forward
            # from the one before it
            for near in (states[-1], states[-2]):
                last = problem.at_param(near, stop)
                if last is not None and problem.stability(last)[0] == problem.stability(near)[0]:
                    states[-1] = last
                    break
            return done(Status.REACHED_END, "reached the end of the range")
        if (pn - p0) * direction < -1e-9 * max(span, 1.0):
            return done(Status.TURNED_BACK, f"the branch turned back and left the range at {problem.describe(new)}")
        ds = float(np.clip(ds * (1.5 if its <= s.target_iterations - 1 else 1.0 if its <= s.target_iterations
                                 else 0.6), s.ds_min, s.ds_max))


def _locate(problem: ContinuationProblem, base, t, ds, kind, index, st_a, st_b,
            s: ContinuationSettings) -> Boundary:
    """Regula falsi (Illinois) along the predictor line from ``base`` on the smallest real
    part of K's eigenvalues, which changes sign exactly where stability does."""
    def test(state):
        return problem.stability(state)[2]

    def at(sigma):
        state, _ = problem.correct(base, t, problem.u(base) + sigma * t, sigma)
        return state

    lo, hi = 0.0, ds
    f_lo = test(base)
    s_hi = at(hi)
    f_hi = test(s_hi)
    best = s_hi
    p_lo, p_hi = problem.param(base), problem.param(s_hi)
    side = 0
    for _ in range(60):
        if abs(p_hi - p_lo) < s.boundary_tol / 4 and hi - lo < 1e-3 * ds + 1e-9:
            break
        mid = hi - f_hi * (hi - lo) / (f_hi - f_lo) if f_hi != f_lo else 0.5 * (lo + hi)
        if not (lo < mid < hi) or abs(p_hi - p_lo) > 4 * s.boundary_tol and side:
            mid = 0.5 * (lo + hi)  # fall back to bisection when the secant stalls
        state = at(mid)
        if state is None:
            mid = 0.5 * (lo + hi)
            state = at(mid)
            if state is None:
                break
        f = test(state)
        if np.sign(f) == np.sign(f_lo):
            lo, f_lo, p_lo = mid, f, problem.param(state)
            if side == -1:
                f_hi *= 0.5
            side = -1
        else:
            hi, f_hi, p_hi, best = mid, f, problem.param(state), state
            if side == 1:
                f_lo *= 0.5
            side = 1
    return Boundary(tp_nm=float(problem.param(best)), min_spacing_nm=float(problem.spacing(best)), kind=kind,
                    index=index, stable_before=st_a, stable_after=st_b, point=problem.public(best))
