"""Pressure solves and equilibrium flying attitude by Newton's method.

One residual/Jacobian (:class:`physics.reynolds.ReynoldsModel`) serves everything here:

* :func:`solve_pressure` - the air bearing at a fixed attitude (Newton on P).
* :func:`solve_equilibrium` - pressure and attitude (h_te, pitch, roll) together, Newton on
  the bordered system [R(P, q) = 0; G(P, q) = 0] where G is the force and torque balance
  about the pivot.  Each iteration factorizes the sparse dR/dP once and eliminates the
  three attitude unknowns through a 3x3 Schur complement.
* The stiffness is the same Schur complement at the solution: by the implicit function
  theorem dG/dq with the pressure re-equilibrated is S = G_q - G_P R_P^-1 R_q.

Sign conventions (spec §1, §5): pitch > 0 lifts the leading edge, roll > 0 lowers the
y = B side, torques about the pivot are positive in the sense that increases pitch/roll.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.sparse.linalg as spla

from .case import Case, keyword_case
from .grid import GridSettings
from .quadrature import intermolecular_forces
from .reynolds import AIR_FLOOR_M, H_REF, N_VARS, ReynoldsModel

NM, URAD = 1e-9, 1e-6

# Newton variables are scaled so that one unit is ~H_REF of spacing somewhere on the slider
def _var_scale(model: ReynoldsModel) -> np.ndarray:
    return np.array([H_REF, H_REF / model.L, H_REF / model.B, H_REF])


@dataclass(frozen=True)
class SolverSettings:
    """Newton controls.  ``tol`` bounds the final scaled step (pressure in units of p_a,
    attitude in units of 10 nm of spacing); ``max_iter`` caps the iterations."""

    tol: float = 1e-8
    max_iter: int = 60
    reuse_factorization: bool = True


@dataclass
class PressureField:
    """Nodal fields on the solver grid: ``p_pa`` (absolute pressure), ``spacing_m`` (true
    local spacing, may be <= 0 under a protrusion) and ``recess_m`` (the slider's recess
    as the solver sees it at the nodes), shapes (len(x_m), len(y_m))."""

    x_m: np.ndarray
    y_m: np.ndarray
    p_pa: np.ndarray
    spacing_m: np.ndarray
    recess_m: np.ndarray | None = None


@dataclass
class PressureResult(PressureField):
    lift_n: float = math.nan
    pitch_torque_n_m: float = math.nan
    roll_torque_n_m: float = math.nan
    shear_n: tuple[float, float] = (math.nan, math.nan)
    converged: bool = False
    iterations: int = 0
    factorizations: int = 0
    message: str = ""


# ---------------------------------------------------------------------------------------
def get_model(slider, conditions=None, grid=None, profile="B") -> ReynoldsModel:
    """The :class:`ReynoldsModel` of the keyword forms' case for this setup
    (:func:`physics.case.keyword_case`)."""
    return keyword_case(slider, conditions, grid, profile).model


def _step_limit(model: ReynoldsModel, P, dP, v, dv) -> float:
    """Largest step fraction <= 1 keeping pressures positive and spacings sane."""
    alpha = 1.0
    neg = dP < 0
    if np.any(neg):
        alpha = min(alpha, float(np.min(0.8 * P[neg] / -dP[neg])))
    if np.any(dv[:3]):
        h = model.node_h0 + model.node_c @ v
        dh = model.node_c @ dv
        guard = np.maximum(h, 0.5e-9 / H_REF)
        down = dh < 0
        if np.any(down):
            alpha = min(alpha, float(np.min(0.5 * guard[down] / -dh[down])))
        up = dh > 0
        if np.any(up):
            alpha = min(alpha, float(np.min(np.maximum(guard[up], 5e-9 / H_REF) / dh[up])))
    return alpha


@dataclass
class _Balance:
    """Force balance G (3,) nondimensional, with G_P (3, n) and G_v (3, 4)."""

    G: np.ndarray
    G_P: np.ndarray
    G_v: np.ndarray
    shear: np.ndarray
    info: dict = field(default_factory=dict)  # the terms' force components (N) and torques


def force_balance(model: ReynoldsModel, ev, p_int, v, conditions, interface_forces=None) -> _Balance:
    """Net force and torques about the pivot, nondimensional, incl. shear, static
    torques, load, CML's intermolecular force when ``conditions`` set it (``imf_a_j``,
    ``imf_b_jm6``) and the optional ``interface_forces`` (adhesion, contact and friction:
    :class:`physics.quadrature.InterfaceForces`, called as ``(v) -> (G, G_v, info)``)."""
    pa, L, B = model.pa, model.L, model.B
    T = model.slider.thickness_m
    sh, sh_P, sh_v = model.shear(p_int, v, jacobian=ev.R_P is not None)
    scale = np.array([pa * L * B, pa * L * L * B, pa * L * B * B])
    G = ev.W.copy()
    # in-plane forces on the ABS act a thickness T below the pivot: +x drag lowers pitch
    G[1] += -T * sh[0] / scale[1]
    G[2] += -T * sh[1] / scale[2]
    G[0] -= conditions.load_n / scale[0]
    G[1] += conditions.pitch_static_torque_n_m / scale[1]
    G[2] += conditions.roll_static_torque_n_m / scale[2]
    G_P = G_v = None
    if ev.R_P is not None:
        G_P = ev.W_P.copy()
        G_P[1] += -T * sh_P[0] / scale[1]
        G_P[2] += -T * sh_P[1] / scale[2]
        G_v = ev.W_v.copy()
        G_v[1] += -T * sh_v[0] / scale[1]
        G_v[2] += -T * sh_v[1] / scale[2]
    info = {}
    terms = [interface_forces] if interface_forces is not None else []
    if conditions.imf_a_j or conditions.imf_b_jm6:
        terms.append(intermolecular_forces(model, conditions))
    for term in terms:
        g, g_v, more = term(v)
        info.update(more)
        G = G + g / scale
        if G_v is not None:
            G_v = G_v + g_v / scale[:, None]
    return _Balance(G, G_P, G_v, sh, info)


def body_spacing(model: ReynoldsModel, v) -> float:
    """Minimum nodal spacing (m) of the slider body at attitude ``v``: the ABS plane and its
    recesses (raised regions included), without the thermal protrusion.  On air alone a body
    driven to the air-bearing floor has crashed; a protrusion tip that reaches the floor
    while the body flies has not (the air there sees the floor, the rest carries the load)."""
    v = np.asarray(v, float)
    return float((model.node_h0 + model.node_c[:, :3] @ v[:3]).min() * H_REF)


@dataclass
class NewtonResult:
    p_int: np.ndarray
    v: np.ndarray
    converged: bool
    iterations: int
    factorizations: int
    message: str
    lu: object = None
    ev: object = None
    bal: _Balance | None = None
    sens: tuple | None = None  # cache of :func:`sensitivity`


def newton(model: ReynoldsModel, p_int, v, free: tuple[int, ...], conditions,
           settings: SolverSettings, interface_forces=None, pressure_first: float | None = None,
           crash_spacing: float | None = None, constraint=None) -> NewtonResult:
    """Damped Newton on R(P, v) = 0 and, for the ``free`` entries of v, the force balance.

    ``free`` = () solves the pressure at fixed v; (0, 1, 2) the equilibrium.  A Jacobian
    factorization is reused for a second step when the previous step was a full one and
    contracted well (cheap chord step), which saves factorizations near convergence.

    With ``pressure_first`` (a cold start from ambient pressure, where the attitude
    sensitivities of the pressure vanish and the bordered system is singular), the first
    steps solve the pressure alone until the step is below that value.  With
    ``crash_spacing`` (m), three iterates in a row whose minimum spacing of the slider body
    (:func:`body_spacing`: the ABS and its recesses, without the thermal protrusion) is
    below it stop the iteration: the slider is being driven into the disk.
    ``constraint`` = (t, u0) adds the pseudo-arclength equation t . (u - u0) = 0 in the
    scaled free variables u (one more free variable than balance equations: continuation).
    A run that stops early, in whichever phase, returns ``converged`` False and a message;
    ``bal`` is None when it stopped before the bordered phase.
    """
    scale = _var_scale(model)
    all_free = list(free)
    free = [] if pressure_first is not None else all_free
    p = np.array(p_int, float)
    v = np.array(v, float)
    nfac = 0
    lu = None
    last_ev = last_bal = None
    prev_norm = math.inf
    reuse = False
    crashed = 0
    for it in range(1, settings.max_iter + 1):
        ev = model.evaluate(p, v, jacobian=not reuse)
        bal = force_balance(model, ev, p, v, conditions, interface_forces) if free else None
        if reuse and free and last_bal is None:
            reuse = False
            ev = model.evaluate(p, v)
            bal = force_balance(model, ev, p, v, conditions, interface_forces)
        if not reuse:
            try:
                lu = spla.splu(ev.R_P, permc_spec="COLAMD")
            except RuntimeError as exc:  # singular factor
                return NewtonResult(p, v, False, it, nfac, f"singular Jacobian: {exc}")
            nfac += 1
            last_ev, last_bal = ev, bal
        if free:
            Rv = last_ev.R_v[:, free] * scale[free]
            rhs = np.column_stack([-ev.R, -Rv])
            Z = lu.solve(rhs)
            dp0, Zq = Z[:, 0], Z[:, 1:]
            S = last_bal.G_v[:, free] * scale[free] + last_bal.G_P @ Zq
            rhs_q = -bal.G - last_bal.G_P @ dp0
            if constraint is not None:
                t, u0 = constraint
                S = np.vstack([S, t])
                rhs_q = np.append(rhs_q, -t @ (v[free] / scale[free] - u0))
            try:
                dq = np.linalg.solve(S, rhs_q)
            except np.linalg.LinAlgError:
                return NewtonResult(p, v, False, it, nfac, "singular attitude Schur complement")
            dp = dp0 + Zq @ dq
            dv = np.zeros(N_VARS)
            dv[free] = dq * scale[free]
        else:
            dp = lu.solve(-ev.R)
            dq = np.zeros(0)
            dv = np.zeros(N_VARS)
        if not (np.all(np.isfinite(dp)) and np.all(np.isfinite(dv))):
            return NewtonResult(p, v, False, it, nfac, "non-finite Newton step")
        step_norm = max(float(np.max(np.abs(dp), initial=0.0)), float(np.max(np.abs(dq), initial=0.0)))
        alpha = _step_limit(model, model.full_pressure(p)[model.interior], dp, v, dv)
        p = p + alpha * dp
        v = v + alpha * dv
        if crash_spacing is not None:
            hmin = body_spacing(model, v)
            crashed = crashed + 1 if hmin < crash_spacing else 0
            if crashed >= 3:
                return NewtonResult(p, v, False, it, nfac, f"CRASH: minimum body spacing {hmin / NM:.3g} nm",
                                    lu, last_ev, last_bal)
        if len(free) < len(all_free):
            if step_norm < pressure_first:
                free = all_free
                reuse = False
                prev_norm = math.inf
                continue
        elif alpha == 1.0 and step_norm < settings.tol:
            return NewtonResult(p, v, True, it, nfac, "converged", lu, last_ev, last_bal)
        # reuse the factorization for the next step only when Newton is clearly
        # converging (full step, strong contraction); otherwise refactorize
        reuse = (settings.reuse_factorization and not reuse and alpha == 1.0
                 and step_norm < 0.1 * prev_norm and step_norm < 1e-3)
        prev_norm = step_norm
    return NewtonResult(p, v, False, settings.max_iter, nfac,
                        f"no convergence in {settings.max_iter} Newton iterations "
                        f"(last scaled step {step_norm:.2e})", lu, last_ev, last_bal)


# ---------------------------------------------------------------------------------------
def _validate_attitude(h_te_nm, pitch_urad, roll_urad):
    for name, val in (("h_te_nm", h_te_nm), ("pitch_urad", pitch_urad), ("roll_urad", roll_urad)):
        if not (isinstance(val, (int, float, np.floating, np.integer)) and math.isfinite(val)):
            raise ValueError(f"{name} must be a finite number, got {val!r}")


def _check_profile_tp(protrusion_nm):
    if not (isinstance(protrusion_nm, (int, float, np.floating, np.integer)) and math.isfinite(protrusion_nm)):
        raise ValueError(f"protrusion_nm must be a finite number, got {protrusion_nm!r}")


def _pressure_field(model, p_int, v) -> PressureField:
    P = model.full_pressure(p_int).reshape(model.shape) * model.pa
    return PressureField(model.x.copy(), model.y.copy(), P, model.node_spacing(v),
                         model.node_h0.reshape(model.shape) * H_REF)


def solve_pressure(slider, h_te_nm: float, pitch_urad: float, roll_urad: float,
                   conditions=None, grid: GridSettings | None = None, protrusion_nm: float = 0.0,
                   profile="B", settings: SolverSettings | None = None,
                   start: PressureResult | None = None) -> PressureResult:
    """Air-bearing pressure at a fixed attitude.

    ``h_te_nm`` is the spacing of the ABS plane at the trailing-edge centre (nm),
    ``pitch_urad`` / ``roll_urad`` the attitude (µrad).  Returns absolute pressure on the
    grid, the net lift (N, pressure minus ambient), pitch and roll torques about the pivot
    (N m, pressure only) and the air shear force (N).  Raises ``ValueError`` when the
    slider surface touches or cuts the disk (spacing <= 0 anywhere), since the air bearing
    alone is meaningless there.
    """
    return pressure_case(keyword_case(slider, conditions, grid, profile), h_te_nm, pitch_urad, roll_urad,
                         protrusion_nm, settings, start)


def pressure_case(case: Case, h_te_nm: float, pitch_urad: float, roll_urad: float, protrusion_nm: float = 0.0,
                  settings: SolverSettings | None = None, start: PressureResult | None = None) -> PressureResult:
    """:func:`solve_pressure` on a :class:`physics.Case` (its interface is not used)."""
    _validate_attitude(h_te_nm, pitch_urad, roll_urad)
    _check_profile_tp(protrusion_nm)
    conditions = case.conditions
    settings = settings or SolverSettings()
    model = case.model
    v = np.array([h_te_nm * NM, pitch_urad * URAD, roll_urad * URAD, protrusion_nm * NM])
    h = model.node_spacing(v)
    if h_te_nm <= 0 or h.min() <= 0:
        raise ValueError(
            f"spacing must be > 0 everywhere for an air-bearing solve: h_te_nm={h_te_nm}, "
            f"minimum spacing {h.min() / NM:.3g} nm at pitch {pitch_urad} urad, roll {roll_urad} urad")
    if start is not None and start.p_pa.shape == model.shape:
        p0 = (start.p_pa / model.pa).ravel()[model.interior]
    else:
        p0 = np.ones(model.n)
    res = newton(model, p0, v, (), conditions, settings)
    ev = model.evaluate(res.p_int, res.v, jacobian=False)
    sh = model.shear(res.p_int, res.v, jacobian=False)[0]
    pa, L, B = model.pa, model.L, model.B
    fld = _pressure_field(model, res.p_int, res.v)
    return PressureResult(
        fld.x_m, fld.y_m, fld.p_pa, fld.spacing_m, fld.recess_m,
        lift_n=float(ev.W[0] * pa * L * B),
        pitch_torque_n_m=float(ev.W[1] * pa * L * L * B),
        roll_torque_n_m=float(ev.W[2] * pa * L * B * B),
        shear_n=(float(sh[0]), float(sh[1])),
        converged=res.converged, iterations=res.iterations,
        factorizations=res.factorizations, message=res.message)


# ---------------------------------------------------------------------------------------
#: The forces (N) in an equilibrium's flat record, as ``force_<name>_n`` (0 where absent).
RECORD_FORCES = ("air_bearing", "air_shear_x", "adhesion", "adhesion_noncontact", "adhesion_lube",
                 "adhesion_solid", "contact", "friction", "interface_net")
#: The keys of :meth:`Equilibrium.record` (the columns of a dataset's points table).
RECORD_COLUMNS = ("h_te_nm", "pitch_urad", "roll_urad", "fh_transducer_nm", "min_spacing_nm",
                  *(f"force_{k}_n" for k in RECORD_FORCES), "eig_real_0", "eig_real_1", "eig_real_2",
                  "eig_imag_0", "eig_imag_1", "eig_imag_2", "det_k", "min_sym_eigenvalue", "stable",
                  "converged", "newton_iterations")


def _jsonable(obj):
    if isinstance(obj, np.ndarray):
        if np.iscomplexobj(obj):
            return {"real": obj.real.tolist(), "imag": obj.imag.tolist()}
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    return obj


@dataclass(frozen=True)
class AttitudeGuess:
    """A start from an attitude alone (``solve_equilibrium(start=...)``), e.g. a surrogate's
    predicted state: the fly height at the transducer (nm), pitch and roll (µrad).  The
    pressure is solved from ambient at that attitude first, then the whole equilibrium by
    Newton (at most 20 iterations, with no fallback: the result, converged or not, is the
    state nearest the guess, and the caller checks its branch).  From within ~0.05 nm in fh,
    0.3 µrad in pitch and 0.1 in roll of a stable flying state 0.3-1 nm below a fold, 7-8
    Newton iterations, against 35-50 for a cold start there (femto-small's designs)."""

    fh_transducer_nm: float
    pitch_urad: float
    roll_urad: float

    def __post_init__(self):
        for name in ("fh_transducer_nm", "pitch_urad", "roll_urad"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not math.isfinite(v):
                raise ValueError(f"AttitudeGuess.{name} must be a finite number, got {v!r}")


@dataclass(frozen=True)
class SolverState:
    """Where a solution sits in the solver's unknowns, to start another solve from
    (``solve_equilibrium(start=...)``): the interior pressures ``p`` (p / p_a) on a grid of
    ``shape`` nodes and v = (h_te m, pitch rad, roll rad, TP m).  Its arrays are read-only
    copies; :meth:`moved` makes a new state."""

    p: np.ndarray
    v: np.ndarray
    shape: tuple[int, int]

    def __post_init__(self):
        for name in ("p", "v"):
            a = np.array(getattr(self, name), float)
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        if self.v.shape != (N_VARS,):
            raise ValueError(f"v must hold {N_VARS} values (h_te, pitch, roll, TP), got shape {self.v.shape}")

    def moved(self, dh_te_m: float = 0.0) -> "SolverState":
        """The same state with the slider moved by ``dh_te_m`` (m) away from the disk
        (negative: toward it) at fixed pitch, roll and TP."""
        v = self.v.copy()
        v[0] += dh_te_m
        return SolverState(self.p, v, self.shape)


@dataclass
class Equilibrium:
    """Equilibrium flying attitude and its stability.

    Attitude: ``h_te_nm`` (ABS-plane spacing at the trailing-edge centre), ``pitch_urad``,
    ``roll_urad``; ``fh_transducer_nm`` the spacing at the transducer, ``min_spacing_nm`` d*.
    ``forces`` (N): air-bearing lift, air shear, load (and interface parts when present);
    ``torques`` (N m about the pivot).  ``stiffness`` K (3x3, N/m) is
    -d(F, T_pitch/L, T_roll/B)/d(z, L pitch, B roll), z the spacing at the pivot, with the
    air pressure re-equilibrated (spec §5); ``stable`` when all eigenvalues of K have a
    positive real part.
    """

    h_te_nm: float
    pitch_urad: float
    roll_urad: float
    protrusion_nm: float
    fh_transducer_nm: float
    min_spacing_nm: float
    forces: dict
    torques: dict
    stiffness: np.ndarray
    eigenvalues: np.ndarray
    det_k: float
    min_sym_eigenvalue: float
    stable: bool
    converged: bool
    iterations: int
    factorizations: int
    message: str
    # internal state for warm starts and continuation
    _model: ReynoldsModel = field(repr=False, default=None)
    _p: np.ndarray = field(repr=False, default=None)
    _v: np.ndarray = field(repr=False, default=None)
    _conditions: object = field(repr=False, default=None)
    _interface_forces: object = field(repr=False, default=None)

    def disturbance(self, fraction: float = 0.02, n: int = 21) -> "Disturbance":
        """Net vertical force (N) versus a spacing disturbance at fixed pitch and roll
        (the study's Fig. 7): the slider is moved toward / away from the disk by
        ``fraction`` x h_te at most (n values from -fraction to +fraction), the air
        pressure re-solved at each position, interfacial forces included.  The net force is
        air + contact - adhesion - load, zero at the equilibrium; a restoring (stable)
        vertical stiffness makes it fall as the spacing grows."""
        if not (0 < fraction < 1) or n < 3:
            raise ValueError(f"need 0 < fraction < 1 and n >= 3, got fraction={fraction!r}, n={n!r}")
        model, cond = self._model, self._conditions
        eps = np.linspace(-fraction, fraction, n)
        force = np.full(n, np.nan)
        ok = np.zeros(n, bool)
        scale = model.pa * model.L * model.B
        for k, e in enumerate(eps):
            v = self._v.copy()
            v[0] *= 1 + e
            nr = newton(model, self._p, v, (), cond, SolverSettings())
            if nr.converged:
                ev = model.evaluate(nr.p_int, nr.v, jacobian=False)
                force[k] = force_balance(model, ev, nr.p_int, nr.v, cond, self._interface_forces).G[0] * scale
                ok[k] = True
        return Disturbance(fraction=eps, delta_nm=eps * self.h_te_nm, net_force_n=force, converged=ok)

    @property
    def state(self) -> SolverState | None:
        """The solver state of this equilibrium (a warm start for the next solve); None for
        an equilibrium that holds none."""
        if self._model is None or self._p is None or self._v is None:
            return None
        return SolverState(self._p, self._v, self._model.shape)

    @property
    def pressure(self) -> PressureField:
        """Pressure and spacing on the solver grid (computed on demand: branches hold
        hundreds of equilibria)."""
        return _pressure_field(self._model, self._p, self._v)

    @property
    def attitude(self) -> tuple[float, float, float]:
        return self.h_te_nm, self.pitch_urad, self.roll_urad

    def record(self) -> dict:
        """The equilibrium as one flat row of scalars (:data:`RECORD_COLUMNS`: attitude,
        spacings, forces, stiffness eigenvalues, stability, convergence), as datasets and
        the study store it."""
        f = self.forces
        er, ei = self.eigenvalues.real, self.eigenvalues.imag
        row = {"h_te_nm": self.h_te_nm, "pitch_urad": self.pitch_urad, "roll_urad": self.roll_urad,
               "fh_transducer_nm": self.fh_transducer_nm, "min_spacing_nm": self.min_spacing_nm,
               **{f"force_{k}_n": float(f.get(k, 0.0)) for k in RECORD_FORCES},
               "det_k": self.det_k, "min_sym_eigenvalue": self.min_sym_eigenvalue, "stable": bool(self.stable),
               "converged": bool(self.converged), "newton_iterations": int(self.iterations)}
        for k in range(3):
            row[f"eig_real_{k}"] = float(er[k]) if k < len(er) else math.nan
            row[f"eig_imag_{k}"] = float(ei[k]) if k < len(ei) else math.nan
        return {k: float(v) if isinstance(v, (np.floating,)) else v for k, v in row.items()}

    def to_dict(self) -> dict:
        """The whole equilibrium as JSON-ready values (forces and torques by name, the
        stiffness matrix, complex eigenvalues as real and imaginary parts, the solver's
        message and cost): what ``python -m physics solve --json`` prints."""
        keys = ["converged", "iterations", "factorizations", "message", "protrusion_nm", "fh_transducer_nm",
                "min_spacing_nm", "h_te_nm", "pitch_urad", "roll_urad", "forces", "torques", "stiffness",
                "eigenvalues", "det_k", "min_sym_eigenvalue", "stable"]
        return {k: _jsonable(getattr(self, k)) for k in keys}

    def summary(self) -> str:
        from .report import format_equilibrium

        return format_equilibrium(self)


@dataclass
class Disturbance:
    """Net vertical force (N) at spacing disturbances ``delta_nm`` (= ``fraction`` h_te)."""

    fraction: np.ndarray
    delta_nm: np.ndarray
    net_force_n: np.ndarray
    converged: np.ndarray

    @property
    def slope_n_per_m(self) -> float:
        """Least-squares slope dF/dz (N/m); negative means restoring."""
        ok = self.converged
        return float(np.polyfit(self.delta_nm[ok] * 1e-9, self.net_force_n[ok], 1)[0])


def pivot_transform(model: ReynoldsModel) -> np.ndarray:
    """d(h_te, pitch, roll)/d(z, L pitch, B roll): z is the spacing at the pivot."""
    L, B = model.L, model.B
    xp, yp = model.slider.pivot_m
    return np.array([[1.0, -(L - xp) / L, (yp - B / 2) / B],
                     [0.0, 1.0 / L, 0.0],
                     [0.0, 0.0, 1.0 / B]])


def stiffness_from_schur(model: ReynoldsModel, S_si: np.ndarray) -> np.ndarray:
    """K (N/m) from dG/d(h_te, pitch, roll) in SI (G nondimensional)."""
    pa, L, B = model.pa, model.L, model.B
    # f = (F, T_theta / L, T_phi / B) = p_a L B * G
    return -pa * L * B * S_si @ pivot_transform(model)


def sensitivity(nr: NewtonResult) -> tuple[np.ndarray, np.ndarray]:
    """(dG/dv (3, 4), dP/dv (n, 4)) in SI with the pressure re-equilibrated, from the
    factorization held by ``nr`` (implicit function theorem; computed once per point).
    dG/dv[:, :3] is the Schur complement behind the stiffness, column 3 the response to TP;
    together they give the continuation tangent and the predictors.  Raises ``ValueError``
    when ``nr`` holds no factorization of the bordered system (a Newton run that stopped in
    its pressure-only phase or on a singular factor, or a released point)."""
    if nr.sens is None:
        if nr.lu is None or nr.ev is None or nr.ev.R_v is None or nr.bal is None or nr.bal.G_v is None:
            raise ValueError("no sensitivities: the Newton result holds no factorization of the bordered "
                             f"system ({nr.message or 'released'})")
        dP = nr.lu.solve(-nr.ev.R_v)
        nr.sens = (nr.bal.G_v + nr.bal.G_P @ dP, dP)
    return nr.sens


def _stability(K: np.ndarray):
    eig = np.linalg.eigvals(K)
    eig = eig[np.argsort(eig.real)]
    sym = np.linalg.eigvalsh(0.5 * (K + K.T))
    return eig, float(np.linalg.det(K)), float(sym.min()), bool(np.all(eig.real > 0))


def _stiffness(model: ReynoldsModel, nr: NewtonResult):
    """(K, eigenvalues, det K, min symmetric eigenvalue, stable) at a converged point; NaN
    (and not stable) for a point that did not converge, whatever phase it stopped in."""
    nan = (np.full((3, 3), np.nan), np.full(3, np.nan), math.nan, math.nan, False)
    if not nr.converged:
        return nan
    try:
        K = stiffness_from_schur(model, sensitivity(nr)[0][:, :3])
        if not np.all(np.isfinite(K)):
            return nan
        return (K, *_stability(K))
    except (ValueError, RuntimeError, np.linalg.LinAlgError):
        return nan


NOMINAL_CLEARANCE_M = 15e-9  # the cold start's spacing at the trailing edge and its least spacing anywhere
_START_PITCH = 100e-6


def default_start(slider, model: ReynoldsModel | None = None, protrusion_nm: float = 0.0) -> np.ndarray:
    """Cold-start attitude (h_te, pitch, roll): 15 nm at the trailing edge, 100 µrad pitch,
    zero roll.  Given the ``model``, h_te is raised where needed so that the slider clears the
    disk by that nominal 15 nm everywhere at TP = ``protrusion_nm``: a thermal protrusion (or
    a region raised above the ABS plane) would otherwise cut into the disk at the start."""
    q = np.array([NOMINAL_CLEARANCE_M, _START_PITCH, 0.0])
    if model is not None:
        hmin = float(model.node_spacing(np.append(q, protrusion_nm * NM)).min())
        if hmin < NOMINAL_CLEARANCE_M:
            q[0] += NOMINAL_CLEARANCE_M - hmin  # the spacing is h_te + (the rest) everywhere
    return q


def _contact_start(model: ReynoldsModel, interface_forces, tp_m: float) -> np.ndarray:
    """Cold-start attitude in solid contact: the nominal pitch, the protrusion one roughness
    sigma into the asperities (the stable contact states of the study lie around there)."""
    q = np.array([NOMINAL_CLEARANCE_M, _START_PITCH, 0.0])
    d = interface_forces.min_spacing(np.append(q, tp_m))
    q[0] += -interface_forces.params.sigma_m - d
    return q


def _transducer_above_te(model, v) -> float:
    """The spacing at the transducer less h_te (m) at attitude v = (h_te, pitch, roll, TP)."""
    L, B = model.L, model.B
    tx, ty = model.slider.transducer_m
    return float(v[1] * (L - tx) - v[2] * (ty - B / 2) + float(model.slider.recess(np.array(tx), np.array(ty)))
                 - v[3] * (float(model.protrusion(np.array(tx), np.array(ty))) if model.protrusion else 0.0))


def build_equilibrium(model, conditions, nr: NewtonResult, protrusion_nm: float, interface_forces=None) -> Equilibrium:
    """The :class:`Equilibrium` of a Newton result.  Never raises for a result that did not
    converge (whatever phase it stopped in): that one comes back with ``converged`` False,
    its message, and NaN stiffness and eigenvalues."""
    pa, L, B = model.pa, model.L, model.B
    p, v = nr.p_int, nr.v
    ev = model.evaluate(p, v, jacobian=False)
    bal = force_balance(model, ev, p, v, conditions, interface_forces)
    sh = bal.shear
    T = model.slider.thickness_m
    forces = {"air_bearing": float(ev.W[0] * pa * L * B), "air_shear_x": float(sh[0]),
              "air_shear_y": float(sh[1]), "load": conditions.load_n}
    torques = {"air_bearing_pitch": float(ev.W[1] * pa * L * L * B),
               "air_bearing_roll": float(ev.W[2] * pa * L * B * B),
               "air_shear_pitch": float(-T * sh[0]), "air_shear_roll": float(-T * sh[1]),
               "static_pitch": conditions.pitch_static_torque_n_m,
               "static_roll": conditions.roll_static_torque_n_m}
    for k, val in bal.info.items():
        (torques if k.endswith(("_pitch", "_roll")) else forces)[k] = float(val)
    forces["net_vertical"] = float(bal.G[0] * pa * L * B)
    K, eig, det, smin, stable = _stiffness(model, nr)
    dmin = float(model.node_spacing(v).min())
    if interface_forces is not None:
        dmin = min(dmin, interface_forces.min_spacing(v))
    h_t = v[0] + _transducer_above_te(model, v)
    return Equilibrium(
        h_te_nm=v[0] / NM, pitch_urad=v[1] / URAD, roll_urad=v[2] / URAD, protrusion_nm=protrusion_nm,
        fh_transducer_nm=h_t / NM, min_spacing_nm=dmin / NM,
        forces=forces, torques=torques, stiffness=K, eigenvalues=eig, det_k=det,
        min_sym_eigenvalue=smin, stable=stable and nr.converged, converged=nr.converged,
        iterations=nr.iterations, factorizations=nr.factorizations, message=nr.message,
        _model=model, _p=p, _v=v, _conditions=conditions, _interface_forces=interface_forces)


def _tangent_predict(model, p, v, tp_new, conditions, interface_forces):
    """(p, v) moved to TP = ``tp_new`` along the tangent d(P, q)/dTP of the equilibrium
    branch at (p, v).  Falls back to (p, v) with the new TP if the point is singular."""
    ev = model.evaluate(p, v)
    bal = force_balance(model, ev, p, v, conditions, interface_forces)
    v_new = v.copy()
    v_new[3] = tp_new
    try:
        nr = NewtonResult(p, v, True, 0, 1, "", spla.splu(ev.R_P, permc_spec="COLAMD"), ev, bal)
        S, Z = sensitivity(nr)
        dq = np.linalg.solve(S[:, :3], -S[:, 3])  # d(h_te, pitch, roll)/dTP along the branch
    except (RuntimeError, np.linalg.LinAlgError):
        return p, v_new
    dtp = tp_new - v[3]
    dp = (Z[:, :3] @ dq + Z[:, 3]) * dtp
    dv = np.append(dq * dtp, dtp)
    alpha = _step_limit(model, p, dp, v, dv)
    v_out = v + alpha * dv
    v_out[3] = tp_new  # TP is the parameter, not a Newton unknown: always exactly the one asked for
    return p + alpha * dp, v_out


def _air_floor_verdict(model: ReynoldsModel, conditions, nr: NewtonResult, crash: float | None) -> NewtonResult:
    """On air alone (``crash`` = the air-bearing floor) a slider body driven to the floor has
    crashed: the air bearing cannot carry the load.  A protrusion tip at the floor while the
    body flies is a valid (air-only) equilibrium; its message says so."""
    if crash is None:
        return nr
    body = body_spacing(model, nr.v)
    if nr.message.startswith("CRASH") or (nr.converged and body <= crash):
        nr.converged = False
        nr.message = (f"the air bearing cannot carry the load of {conditions.load_gf:.3g} gf: the slider "
                      f"is driven into the disk (minimum spacing of the slider body {body / NM:.3g} nm); add "
                      f"interfacial forces (interface=...) or lower the load")
    elif nr.converged:
        hmin = float(model.node_spacing(nr.v).min())
        if hmin <= crash:
            nr.message = (f"converged (the protrusion reaches the {crash / NM:.2g} nm air-bearing floor, minimum "
                          f"spacing {hmin / NM:.3g} nm, while the slider body clears the disk by {body / NM:.3g} "
                          f"nm: on air alone nothing acts there but the floor; interface=... adds contact)")
    return nr


# cold start (see solve_equilibrium)
_COLD_MAX_ITER = 20  # a direct cold start converges in ~10 iterations; one that has not by 20 falls back
_CONTACT_MAX_ITER = 30  # from the start in contact: ~15
_HOMOTOPY_STEP_NM = 5.0  # largest TP step of the cold-start homotopy
_HOMOTOPY_MAX_ITER = 12  # per warm-started homotopy step (they take ~4)
_HOMOTOPY_MAX_FAILURES = 3  # failed steps (each halves the step) before the homotopy gives up


def _on_flying_branch(model, nr: NewtonResult, interface_forces) -> bool:
    """A flying state: converged, and with interfacial forces also stable and out of solid
    contact (d* > 0; the contact branch has d* < 0).  On air alone any converged state."""
    if not nr.converged:
        return False
    return interface_forces is None or (_stiffness(model, nr)[4] and interface_forces.min_spacing(nr.v) > 0)


def _equilibrium_newton(model: ReynoldsModel, p0, v0, conditions, settings: SolverSettings, interface_forces,
                        crash: float | None, pressure_first: float | None = None) -> NewtonResult:
    """Newton on the equilibrium (pressure and attitude) from (p0, v0), with the air floor's
    verdict (:func:`_air_floor_verdict`): every solve of :func:`solve_case` is one."""
    nr = newton(model, p0, v0, (0, 1, 2), conditions, settings, interface_forces, pressure_first=pressure_first,
                crash_spacing=crash)
    return _air_floor_verdict(model, conditions, nr, crash)


def _capped(settings: SolverSettings) -> SolverSettings:
    """``settings`` with at most :data:`_COLD_MAX_ITER` iterations (a start from an attitude)."""
    return replace(settings, max_iter=min(settings.max_iter, _COLD_MAX_ITER))


def _cold_solve(model: ReynoldsModel, conditions, settings: SolverSettings, interface_forces, tp_m: float,
                crash: float | None) -> NewtonResult:
    """The cold start of :func:`solve_equilibrium` at TP = ``tp_m`` (m): the NewtonResult to
    report, its iterations and factorizations summed over every attempt."""
    cost = [0, 0]
    capped = _capped(settings)

    def run(p0, v0, s, pressure_first=None):
        nr = _equilibrium_newton(model, p0, v0, conditions, s, interface_forces, crash, pressure_first)
        cost[0] += nr.iterations
        cost[1] += nr.factorizations
        return nr

    def cold(q, tp, s):
        return run(np.ones(model.n), np.append(q, tp), s, pressure_first=0.1)

    def homotopy():
        """Warm-started steps in TP from the heater-off flying state: (result, why it stopped)."""
        cur = cold(default_start(model.slider, model, 0.0), 0.0, settings)
        if not _on_flying_branch(model, cur, interface_forces):
            return cur, f"no flying state at TP = 0 to start from ({cur.message})"
        step = tp_m / max(1, math.ceil(abs(tp_m) / (_HOMOTOPY_STEP_NM * NM)))
        s = replace(settings, max_iter=min(settings.max_iter, _HOMOTOPY_MAX_ITER))
        failures = 0
        while cur.v[3] != tp_m:
            tp_next = tp_m if abs(tp_m - cur.v[3]) <= abs(step) * (1 + 1e-9) else cur.v[3] + step
            p0, v0 = _tangent_predict(model, cur.p_int, cur.v, tp_next, conditions, interface_forces)
            cost[1] += 1
            nxt = run(p0, v0, s)
            if _on_flying_branch(model, nxt, interface_forces):
                cur = nxt
                continue
            failures += 1
            step /= 2
            if failures >= _HOMOTOPY_MAX_FAILURES:
                why = nxt.message if not nxt.converged else (
                    f"it lands on an {'unstable' if not _stiffness(model, nxt)[4] else 'contact'} state")
                return nxt, (f"the flying branch was followed up to TP = {cur.v[3] / NM:.4g} nm; the step to "
                             f"{tp_next / NM:.4g} nm fails: {why}")
        return cur, ""

    def done(nr, note=""):
        nr.iterations, nr.factorizations = cost
        if note and nr.converged:
            nr.message = f"{nr.message} ({note})"
        return nr

    # 1. Newton straight from an attitude that clears the disk by the nominal clearance
    tried = []
    direct = cold(default_start(model.slider, model, tp_m / NM), tp_m, settings if tp_m == 0 else capped)
    if _on_flying_branch(model, direct, interface_forces):
        return done(direct)
    tried.append(("direct start", direct, direct.message))
    if tp_m == 0 and interface_forces is None:
        return done(direct)  # nothing else to try: TP = 0 is where the homotopy would start
    # 2. the flying branch by homotopy in TP: on air alone whenever the direct start failed;
    #    with interface forces when it landed on an equilibrium that is not a flying state
    #    (e.g. the unstable one beside the fold: the flying state then exists at this TP)
    homotopy_done = False
    if tp_m != 0 and (interface_forces is None or direct.converged):
        hom, why = homotopy()
        homotopy_done = True
        if not why:
            return done(hom, "cold start by homotopy in TP from the heater-off state")
        tried.append(("homotopy in TP", hom, why))
    if interface_forces is not None:
        # 3. past the fold of the flying branch: the state in solid contact (the direct start
        #    may have found it already), from a start with the protrusion in contact
        contact = direct
        if not (direct.converged and _stiffness(model, direct)[4]):
            contact = cold(_contact_start(model, interface_forces, tp_m), tp_m,
                           replace(settings, max_iter=min(settings.max_iter, _CONTACT_MAX_ITER)))
        if contact.converged and _stiffness(model, contact)[4]:
            if interface_forces.min_spacing(contact.v) > 0:  # it rose to the flying state
                return done(contact, "cold start from a start in contact")
            return done(contact, "in solid contact: a cold start found no flying state at this TP")
        tried.append(("start in contact", contact, contact.message))
        if not homotopy_done and tp_m != 0:
            hom, why = homotopy()
            if not why:
                return done(hom, "cold start by homotopy in TP from the heater-off state")
            tried.append(("homotopy in TP", hom, why))
    # no stable state found: an unstable equilibrium is still an answer, else say why not
    for label, nr, _ in tried:
        if nr.converged:
            return done(nr, f"unstable; found by the {label}: no stable state was found from a cold start")
    first = tried[0][1]
    if len(tried) > 1:
        crashed = [msg for _, _, msg in tried if msg.startswith("the air bearing cannot carry")]
        first.message = (f"{crashed[0]}. " if crashed else "") + "no equilibrium found from a cold start: " + "; ".join(
            f"{label}: {msg}" for label, _, msg in tried)
    return done(first)


def solve_equilibrium(slider, conditions=None, grid: GridSettings | None = None,
                      protrusion_nm: float = 0.0, profile="B", interface=None,
                      start: Equilibrium | SolverState | AttitudeGuess | None = None,
                      settings: SolverSettings | None = None) -> Equilibrium:
    """Equilibrium flying attitude under the suspension load (spec §5).

    Newton on pressure and attitude together from ``start`` (a nearby
    :class:`Equilibrium`, e.g. the previous point of a sweep: cheap; or an
    :class:`AttitudeGuess`, an attitude without its pressure field, such as a surrogate's
    predicted state: the state nearest it, whichever branch) or from a cold default start.
    ``protrusion_nm`` is the peak TP* of the ``profile`` shape (``"B"``, ``"I"``, ``"J"``, a
    width scale factor, or a unit-peak function (x_m, y_m) -> array).
    ``interface`` (:class:`physics.InterfaceParams`) adds adhesion, contact and friction;
    without it the slider flies on air alone.  The result always comes back; check
    ``converged`` and ``message``.

    A cold start (no ``start``, or one on another grid) returns the flying state, the one
    continuous in TP with the heater-off (TP = 0) flying state, where it exists:

    1. Newton from ambient pressure at :func:`default_start`: 15 nm at the trailing edge,
       100 µrad pitch, h_te raised so that the slider (protrusion and any region above the
       ABS plane included) clears the disk by 15 nm everywhere.  On air alone a converged
       state is the answer; with ``interface`` it must also be stable and out of solid
       contact (d* > 0).  At TP = 0 this is the cold start as it always was.
    2. Otherwise a homotopy in TP: the heater-off state, then warm starts (the branch
       tangent as predictor) in steps of at most 5 nm up to the TP asked for.  On air alone
       whenever step 1 failed; with ``interface`` when step 1 converged on another state
       (the unstable one just past the fold of the flying branch, or a contact state),
       which says the flying state may well exist at this TP.
    3. With ``interface``, where the flying state does not exist (past the fold of the
       flying branch, the onset of instability) or was not found: the stable state in
       solid contact (d* < 0, the one the slider jumps to at the fold), from a start with
       the protrusion one roughness sigma into the disk.

    So in the bistable TP range below the fold the flying state is returned, above it the
    contact state; within a fraction of a nm of the fold, where steps 1 and 2 can miss the
    flying state, the contact state may come instead (follow the branch with
    :func:`physics.sweep_protrusion` for the exact picture).  A state found by step 2 or 3
    says so in ``message``; ``iterations`` and ``factorizations`` count every attempt.
    With no stable state found, a converged unstable one is returned (``stable`` False);
    with none converged, ``converged`` is False and ``message`` says why each attempt
    failed (stiffness and eigenvalues NaN).

    On air alone a slider whose body (the ABS without the thermal protrusion) is driven to
    the 0.3 nm air-bearing floor has crashed: ``converged`` False, the air bearing cannot
    carry the load.  A protrusion tip at the floor with the body flying is an equilibrium
    of the air-only model (``message`` notes it).
    """
    return solve_case(keyword_case(slider, conditions, grid, profile, interface), protrusion_nm, start, settings)


def solve_case(case: Case, protrusion_nm: float = 0.0, start: Equilibrium | SolverState | AttitudeGuess | None = None,
               settings: SolverSettings | None = None) -> Equilibrium:
    """:func:`solve_equilibrium` on a :class:`physics.Case`."""
    _check_profile_tp(protrusion_nm)
    conditions = case.conditions
    settings = settings or SolverSettings()
    model = case.model
    interface_forces = case.interface_forces
    # on air alone a slider driven to the air-bearing floor has crashed: say so
    crash = AIR_FLOOR_M if interface_forces is None else None
    state = start.state if isinstance(start, Equilibrium) else start
    if state is not None and not isinstance(state, (SolverState, AttitudeGuess)):
        raise TypeError(f"start must be an Equilibrium, a SolverState or an AttitudeGuess, got {type(start).__name__}")
    if isinstance(state, AttitudeGuess):
        v0 = np.array([0.0, state.pitch_urad * URAD, state.roll_urad * URAD, protrusion_nm * NM])
        v0[0] = state.fh_transducer_nm * NM - _transducer_above_te(model, v0)
        nr = _equilibrium_newton(model, np.ones(model.n), v0, conditions, _capped(settings), interface_forces,
                                 crash, pressure_first=0.1)  # (as a cold start's direct solve: _cold_solve)
    elif state is not None and state.shape == model.shape:
        p0, v0 = state.p.copy(), state.v.copy()
        predictor_factorizations = 0
        if v0[3] != protrusion_nm * NM:
            # first-order (tangent) predictor along the branch: keeps a warm start on the
            # branch it started from instead of letting Newton fall onto a neighbour
            p0, v0 = _tangent_predict(model, p0, v0, protrusion_nm * NM, conditions, interface_forces)
            predictor_factorizations = 1
        nr = _equilibrium_newton(model, p0, v0, conditions, settings, interface_forces, crash)
        nr.factorizations += predictor_factorizations
    else:
        nr = _cold_solve(model, conditions, settings, interface_forces, protrusion_nm * NM, crash)
    return build_equilibrium(model, conditions, nr, protrusion_nm, interface_forces)
