"""Interfacial pressures below the lubricant's boundary layer: improved DMT adhesion and
Greenwood–Williamson contact, per unit nominal area (spec §3).

Model
-----
The disk carries spherical asperities of radius R at areal density η whose heights u are
Gaussian, u ~ N(0, σ²), about their mean plane; a mobile lubricant film of uniform
thickness t covers them.  At a local spacing d between the slider surface and that mean
plane (d may be negative) every asperity falls in exactly one of three adhesion regimes,
φ_σ being the N(0, σ²) density:

* ``adhesion_noncontact`` (u < d − t; the lubricant does not reach the slider): the
  Lennard-Jones attraction of a sphere across the gap s = d − u − t,
  p₁ = η ∫_{−∞}^{d−t} f₁(s) φ_σ(u) du,  f₁(s) = (8/3) π R Δγ [(ε/(s+ε))² − ¼ (ε/(s+ε))⁸];
* ``adhesion_lube`` (d − t ≤ u < d; lubricant bridges to the slider, solid apart):
  p₂ = η 2πRΔγ [Φ(d/σ) − Φ((d − t)/σ)];
* ``adhesion_solid`` (u ≥ d; interference ω = u − d, Hertz contact radius a = √(ωR)):
  p₃ = η ∫_d^∞ f₃(u − d) φ_σ(u) du,
  f₃(ω) = ∫_{r_t}^∞ (8/3)(Δγ/ε) [(ε/(z − t + ε))³ − (ε/(z − t + ε))⁹] 2πr dr, with z(r) the
  Hertz gap outside the contact, z(r) = [a√(r² − a²) − (2a² − r²) arctan√(r²/a² − 1)]/(πR),
  and z(r_t) = t;
* ``contact`` (elastic Greenwood–Williamson): p_c = (4/3) η E R^½ ∫_d^∞ (u − d)^{3/2} φ_σ(u) du.

Per asperity the three adhesion laws join at 2πRΔγ (f₁(0) = f₃(0⁺) = 2πRΔγ), so the
parts are continuous in d, and the contact part does not depend on t.  Friction is
``friction`` × ``contact``; the caller applies it.

Units and signs
---------------
SI throughout: d in m, pressures in Pa (N per m² of nominal area), derivatives in Pa/m.
All four parts are returned as non-negative magnitudes: the adhesion parts pull the
slider toward the disk, the contact part pushes it away; the caller applies the signs.

Tables and accuracy
-------------------
f₃ is a double integral, so each parameter set is tabulated once
(:func:`interface_table`, cached on the frozen :class:`InterfaceParams`):

* f₃(ω)/(2πRΔγ) is computed on a grid uniform in √ω by a fixed Gauss–Legendre rule in the
  variable x = ε/(z − t + ε) (the r-integral's slowly decaying r⁻⁵ tail becomes a finite,
  smooth interval), with the Hertz gap inverted by Newton's method; it is then splined.
* Each part, divided by its scale (η 2πRΔγ, or (4/3) η E R^½ σ^{3/2} for contact), is
  convolved with the Gaussian by a Gauss–Legendre rule fitted to the integrand at each
  table node, and its logarithm and the logarithm's exact d-derivative are tabulated on a
  uniform d grid; the lubricant part uses the normal-CDF closed form.  ``evaluate``
  interpolates log(pressure) with cubic Hermite polynomials (C¹; the returned derivatives
  are the exact derivatives of the returned values) and exponentiates, so decaying tails
  keep their relative accuracy and underflow to exactly 0.
* Table range: d from −max(3 nm, 4σ) to max(100 nm, t + 40σ), step min(0.01 nm, σ/16,
  ε/30) (for Table 1: −3 nm … 100 nm, 0.01 nm, 10 301 nodes); building takes ~0.13 s.
* Accuracy: in the table range every part agrees with direct adaptive quadrature of the
  integrals above (:func:`interface_pressures_quadrature`) to ~1e-10 relative (measured
  for t = 0 … 2 nm; the tests require 1e-3) wherever it exceeds the floor
  1e-12 × η 2πRΔγ (≈ 6e-5 Pa for Table 1).  Below the floor the log-form table keeps its
  relative accuracy, but quadrature is not checked there; pressures below e⁻⁷⁰⁰ Pa
  (~1e-304 Pa) are returned as exactly 0.
* Beyond the top of the table the lubricant, solid and contact parts are exactly 0
  (their Gaussian weight is below e⁻⁸⁰⁰) and the non-contact part follows the single-sphere
  LJ law across the lubricant gap, η f₁(d − t), with its σ² and σ⁴ Gaussian-moment
  corrections (it meets the table to ~1e-11 relative in value and slope).  Below the
  bottom the non-contact and lubricant parts are extrapolated linearly in log(pressure)
  (they decay), the solid and contact parts linearly in pressure (they keep growing); both
  are C¹ at the edge.  d is clipped at −1 mm, so the result is finite for any d, ±∞
  included (±∞ are the limits: no interfacial force far away, the clipped value deep in
  contact); a NaN spacing is an error (``ValueError`` naming its index), never a NaN result.

Parameter ranges
----------------
:class:`InterfaceParams` rejects non-finite values and values outside the physical ranges
of :data:`physics.slider.PHYSICAL_RANGES` (rows ``asperity_radius``, ``asperity_density``,
``roughness``, ``lj_length``, ``modulus``, ``friction``, ``adhesion_energy``,
``lube_thickness``; about a factor 100 beyond realistic head-disk values), with a hint at
the unit that was probably meant: ``InterfaceParams(lube_thickness_m=1.0)`` says "did you
pass nanometres (nm)? use 1e-09".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cache, lru_cache

import numpy as np
from scipy import integrate, optimize, special
from scipy.interpolate import CubicSpline

from .slider import check_range

__all__ = [
    "PART_NAMES",
    "InterfaceParams",
    "InterfaceTable",
    "asperity_adhesion_noncontact",
    "asperity_adhesion_solid",
    "asperity_adhesion_solid_quadrature",
    "interface_pressures",
    "interface_pressures_quadrature",
    "interface_table",
]

PART_NAMES = ("adhesion_noncontact", "adhesion_lube", "adhesion_solid", "contact")

# Table geometry (see the module docstring).  The bounds widen with σ and t so that the
# Gaussian parts have vanished at the top for any parameter set.
_D_MIN_M = -3e-9
_D_MAX_M = 100e-9
_STEP_M = 1e-11
_MAX_NODES = 200_001
# Spacings below this are clipped: the linear extrapolation stays finite for any input.
_D_CLIP_M = -1e-3

# Gaussian convolution: the kernel is truncated where it has fallen by e^-_KERNEL_EXP.
_KERNEL_EXP = 50.0
_N_CONV = 64
# f3: Gauss–Legendre nodes per panel in x, and spline nodes (uniform in sqrt(omega)).
_N_X = 64
_N_SOLID_SPLINE = 401

_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)
# Parts smaller than e^-_LOG_FLOOR Pa are returned as exactly 0.
_LOG_FLOOR = 700.0
# evaluate() works through its input in chunks that keep the temporaries in cache.
_CHUNK = 1 << 15


def _positive(name: str, value: float) -> None:
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if not value > 0.0:
        raise ValueError(f"{name} must be > 0, got {value!r}")


def _non_negative(name: str, value: float) -> None:
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if not value >= 0.0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")


# InterfaceParams field -> row of physics.slider.PHYSICAL_RANGES
_PARAM_RANGES = {
    "asperity_radius_m": "asperity_radius", "asperity_density_m2": "asperity_density", "sigma_m": "roughness",
    "epsilon_m": "lj_length", "modulus_pa": "modulus", "friction": "friction",
    "adhesion_energy_j_m2": "adhesion_energy", "lube_thickness_m": "lube_thickness",
}


def _no_nan(name: str, values: np.ndarray, note: str = " (±inf are accepted: the limits)") -> None:
    """ValueError naming the first NaN entries of ``values`` (a spacing, interference ...)."""
    bad = np.flatnonzero(np.isnan(values))
    if bad.size:
        shown = ", ".join(str(tuple(int(j) for j in np.unravel_index(int(i), values.shape))) if values.ndim > 1
                          else str(int(i)) for i in bad[:5])
        where = "" if values.ndim == 0 else f" at index {shown}{', ...' if bad.size > 5 else ''}"
        raise ValueError(f"{name} is NaN{where} ({bad.size} of {values.size} values); a NaN has no interfacial "
                         f"force{note}")


@dataclass(frozen=True)
class InterfaceParams:
    """Disk roughness, lubricant and surface-energy parameters (SI; defaults = Table 1).

    Attributes
    ----------
    asperity_radius_m : asperity tip radius R (m).
    asperity_density_m2 : areal asperity density η (1/m²).
    sigma_m : standard deviation σ of the asperity heights about their mean plane (m).
    epsilon_m : Lennard-Jones length ε, the equilibrium separation of the surfaces (m).
    modulus_pa : combined elastic modulus E of slider and disk (Pa).
    friction : Coulomb friction coefficient μ (dimensionless); friction = μ × contact.
    adhesion_energy_j_m2 : work of adhesion Δγ (J/m² = N/m).
    lube_thickness_m : mobile lubricant thickness t on the disk (m).

    Frozen and hashable, so it keys the table cache of :func:`interface_table`.
    """

    asperity_radius_m: float = 6.384e-6
    asperity_density_m2: float = 9.871e12
    sigma_m: float = 0.654e-9
    epsilon_m: float = 0.3e-9
    modulus_pa: float = 111.59e9
    friction: float = 0.2
    adhesion_energy_j_m2: float = 0.151
    lube_thickness_m: float = 1.0e-9

    def __post_init__(self) -> None:
        for name in ("asperity_radius_m", "asperity_density_m2", "sigma_m", "epsilon_m",
                     "modulus_pa", "friction", "adhesion_energy_j_m2", "lube_thickness_m"):
            value = getattr(self, name)
            try:
                if isinstance(value, (bool, np.bool_)):
                    raise TypeError
                value = float(value)
            except (TypeError, ValueError, OverflowError):
                raise ValueError(f"{name} must be a real number, got {value!r}") from None
            # Store plain floats so that equal parameter sets hash (and cache) alike.
            object.__setattr__(self, name, value)
        for name in ("asperity_radius_m", "asperity_density_m2", "sigma_m", "epsilon_m",
                     "modulus_pa"):
            _positive(name, getattr(self, name))
        for name in ("friction", "adhesion_energy_j_m2", "lube_thickness_m"):
            _non_negative(name, getattr(self, name))
        for name, quantity in _PARAM_RANGES.items():
            check_range(name, getattr(self, name), quantity)

    @property
    def adhesion_scale_pa(self) -> float:
        """η 2πRΔγ (Pa): the adhesive pressure if every asperity's lubricant touched the
        slider; each adhesion part is this times a dimensionless shape."""
        return (self.asperity_density_m2 * 2.0 * math.pi * self.asperity_radius_m
                * self.adhesion_energy_j_m2)

    @property
    def contact_scale_pa(self) -> float:
        """(4/3) η E R^½ σ^{3/2} (Pa): the scale of the Greenwood–Williamson pressure."""
        return (4.0 / 3.0 * self.asperity_density_m2 * self.modulus_pa
                * math.sqrt(self.asperity_radius_m) * self.sigma_m ** 1.5)


# --------------------------------------------------------------------------------------
# Per-asperity adhesion laws
# --------------------------------------------------------------------------------------

def _noncontact_shape(s, eps):
    """f₁(s)/(2πRΔγ) = (4/3)[(ε/(s+ε))² − ¼(ε/(s+ε))⁸] for gaps s ≥ 0 (m)."""
    x = eps / (s + eps)
    x2 = x * x
    return 4.0 / 3.0 * x2 * (1.0 - 0.25 * x2 * x2 * x2)


def asperity_adhesion_noncontact(s_m, params: InterfaceParams = InterfaceParams()):
    """Lennard-Jones force (N, attractive, ≥ 0) of one asperity across a gap s ≥ 0 (m)
    between its lubricant and the slider; equals 2πRΔγ at s = 0."""
    s = np.asarray(s_m, dtype=float)
    _no_nan("s_m", s)
    if np.any(s < 0):
        raise ValueError("s_m must be >= 0")
    scale = 2.0 * math.pi * params.asperity_radius_m * params.adhesion_energy_j_m2
    return scale * _noncontact_shape(s, params.epsilon_m)


def _hertz_gap_g(y):
    """g(y) = πz/ω of the Hertz gap at r = a√(1 + y²): y − arctan y + y² arctan y.

    Returns (g, arctan y).  For small y the leading y − arctan y cancels, so its series
    (≈ y³/3) is used; g ≈ (4/3)y³ there and ≈ (π/2)(y² − 1) for large y."""
    at = np.arctan(y)
    y2 = y * y
    series = np.zeros_like(y)
    term = y * y2
    for k in range(1, 8):
        series += (-1.0) ** (k + 1) * term / (2 * k + 1)
        term = term * y2
    return np.where(y < 0.1, series, y - at) + y2 * at, at


def _hertz_gap_inverse(G):
    """Solve g(y) = G ≥ 0 for y ≥ 0 by Newton's method.

    g is increasing and convex and g(y) ≥ (π/2)(y² − 1), so the start
    √((2/π)(G + π/2)) lies right of the root and the iterates decrease monotonically; a
    closer start from the small-y form g ≈ (4/3)y³ is taken where it is also right of it."""
    y = np.sqrt((2.0 / np.pi) * (G + 0.5 * np.pi))
    y_small = 1.3 * np.cbrt(0.75 * G)
    g_small, _ = _hertz_gap_g(y_small)
    y = np.where((g_small >= G) & (y_small < y), y_small, y)
    for _ in range(60):
        g, at = _hertz_gap_g(y)
        slope = 2.0 * y * (y / (1.0 + y * y) + at)
        step = np.divide(g - G, slope, out=np.zeros_like(y), where=slope > 0)
        y = y - step
        if np.all(np.abs(step) <= 1e-13 * y):
            break
    return y


def _hertz_weight_minus_one(y):
    """w − 1 with w = π/(2θ + sin 2θ), θ = arctan y: on the Hertz gap r dr = R w dz
    (w = 1 for the rigid sphere z = r²/2R − ω).  Written with δ = π/2 − θ so that the
    small numerator 2δ − sin 2δ of large y has no cancellation."""
    theta = np.arctan(y)
    u = 2.0 * np.arctan2(1.0, y)
    u2 = u * u
    series = u * u2 / 6.0 * (1.0 - u2 / 20.0 * (1.0 - u2 / 42.0 * (1.0 - u2 / 72.0
                                                                    * (1.0 - u2 / 110.0))))
    numerator = np.where(u < 0.1, series, u - np.sin(u))
    return numerator / (2.0 * theta + np.sin(2.0 * theta))


@cache
def _x_rule(n: int):
    """Quadrature on x ∈ (0, 1) for ∫(x − x⁷)(w − 1) dx.

    The integrand behaves like x^{5/2} at x → 0 (far gap) and, for t = 0, like
    (1 − x)^{2/3} at x → 1 (contact edge), so [0, ½] is mapped by x = v²/2 and [½, 1] by
    1 − x = (1 − v)³/2, which makes both ends smooth for Gauss–Legendre."""
    v, wv = np.polynomial.legendre.leggauss(n)
    v = 0.5 * (v + 1.0)
    wv = 0.5 * wv
    x1 = 0.5 * v * v
    w1 = wv * v
    x2 = 1.0 - 0.5 * (1.0 - v) ** 3
    w2 = wv * 1.5 * (1.0 - v) ** 2
    return np.concatenate([x1, x2]), np.concatenate([w1, w2])


def _solid_shape(omega, t, eps):
    """f₃(ω)/(2πRΔγ) for interferences ω ≥ 0 (m), lubricant t (m), LJ length ε (m).

    With s = z − t the LJ gap and x = ε/(s + ε), r dr = R w dz on the Hertz gap, so
    f₃ = 2πRΔγ (8/3) ∫₀¹ (x − x⁷) w dx and ∫₀¹ (x − x⁷) dx = 3/8 gives the rigid-sphere
    (DMT) value 2πRΔγ; only w − 1 is integrated.  R drops out of the shape."""
    omega = np.asarray(omega, dtype=float)
    flat = omega.ravel()
    out = np.ones_like(flat)
    pos = flat > 0
    if np.any(pos):
        x, w = _x_rule(_N_X)
        s = eps * (1.0 / x - 1.0)
        G = np.pi * (s + t) / flat[pos, None]
        y = _hertz_gap_inverse(G)
        out[pos] = 1.0 + 8.0 / 3.0 * ((w * (x - x ** 7)) * _hertz_weight_minus_one(y)).sum(1)
    return out.reshape(omega.shape)


def asperity_adhesion_solid(omega_m, params: InterfaceParams = InterfaceParams()):
    """Adhesive force f₃ (N, ≥ 0) of one asperity in solid contact at interference
    ω ≥ 0 (m): the LJ traction outside the lubricant meniscus over the Hertz gap.

    Computed by the fixed quadrature used to build the tables (accurate to ~1e-14
    relative); :func:`asperity_adhesion_solid_quadrature` is the independent check.
    Equals 2πRΔγ at ω = 0 and grows slowly (≈ ω^{1/3} for ω ≫ t, ε)."""
    omega = np.asarray(omega_m, dtype=float)
    _no_nan("omega_m", omega, "")
    if np.any(omega < 0) or np.any(np.isinf(omega)):
        raise ValueError("omega_m must be finite and >= 0")
    scale = 2.0 * math.pi * params.asperity_radius_m * params.adhesion_energy_j_m2
    return scale * _solid_shape(omega, params.lube_thickness_m, params.epsilon_m)


def asperity_adhesion_solid_quadrature(omega_m: float,
                                       params: InterfaceParams = InterfaceParams()) -> float:
    """f₃(ω) (N) by adaptive quadrature of the spec's r-integral, for scalar ω ≥ 0 (m).

    r_t is found by Brent's method on the Hertz gap as written in the spec; the range is
    split where the LJ gap is 3ε and 100ε, and the tail beyond is mapped by r = r₂/τ."""
    omega = float(omega_m)
    if not math.isfinite(omega) or omega < 0:
        raise ValueError(f"omega_m must be a finite number >= 0, got {omega!r}")
    R = params.asperity_radius_m
    eps = params.epsilon_m
    t = params.lube_thickness_m
    dgam = params.adhesion_energy_j_m2
    a = math.sqrt(omega * R)

    def gap(r: float) -> float:
        if a == 0.0:
            return r * r / (2.0 * R)
        ratio = max(r * r / (a * a) - 1.0, 0.0)
        return (a * math.sqrt(max(r * r - a * a, 0.0))
                - (2.0 * a * a - r * r) * math.atan(math.sqrt(ratio))) / (math.pi * R)

    def integrand(r: float) -> float:
        x = eps / (gap(r) - t + eps)
        x3 = x * x * x
        return 8.0 / 3.0 * dgam / eps * (x3 - x3 * x3 * x3) * 2.0 * math.pi * r

    # The Hertz gap exceeds the rigid gap r²/2R − ω, which brackets r_t.
    r_t = a
    if t > 0:
        r_hi = math.sqrt(2.0 * R * (t + omega)) * (1.0 + 1e-9)
        r_t = optimize.brentq(lambda r: gap(r) - t, a, r_hi, xtol=1e-16 * r_hi, rtol=1e-15)
    r1 = max(math.sqrt(2.0 * R * (t + omega + 3.0 * eps)), r_t)
    r2 = max(math.sqrt(2.0 * R * (t + omega + 100.0 * eps)), r1)
    opts = {"epsabs": 0.0, "epsrel": 1e-11, "limit": 200}
    total = integrate.quad(integrand, r_t, r1, **opts)[0]
    total += integrate.quad(integrand, r1, r2, **opts)[0]
    total += integrate.quad(lambda tau: integrand(r2 / tau) * r2 / (tau * tau) if tau > 0
                            else 0.0, 0.0, 1.0, **opts)[0]
    return total


# --------------------------------------------------------------------------------------
# Gaussian convolutions on the table grid
# --------------------------------------------------------------------------------------

@cache
def _unit_rule(n: int):
    v, w = np.polynomial.legendre.leggauss(n)
    return 0.5 * (v + 1.0), 0.5 * w


def _log_gauss_convolution(shape, c, chunk: int = 2048):
    """log I(c) and dlog I/dc for I(c) = ∫₀^∞ shape(v) φ(v + c) dv, φ the standard normal
    density, vectorised over c (all in units of σ).  ``shape`` must be positive and smooth
    in v (or in √v near 0).

    For c ≥ 0 the kernel decays from v = 0 like exp(−cv − v²/2); for c < 0 it peaks at
    v = −c.  Each c gets a Gauss–Legendre rule on the interval where the kernel exceeds
    e^-50 of its maximum, mapped by v = hi ξ² when it starts at 0 (which also smooths the
    √v behaviour of the shapes there), and the exponent is shifted by its maximum so that
    log I stays accurate where I itself underflows."""
    xi, wxi = _unit_rule(_N_CONV)
    c = np.asarray(c, dtype=float)
    log_i = np.empty_like(c)
    dlog_i = np.empty_like(c)
    half_width = math.sqrt(2.0 * _KERNEL_EXP)
    for start in range(0, c.size, chunk):
        cc = c[start:start + chunk, None]
        pos = cc >= 0
        ca = np.abs(cc)
        reach = 2.0 * _KERNEL_EXP / (ca + np.sqrt(ca * ca + 2.0 * _KERNEL_EXP))
        lo = np.where(pos, 0.0, np.maximum(0.0, -cc - half_width))
        hi = np.where(pos, reach, -cc + half_width)
        from_zero = lo == 0.0
        v = np.where(from_zero, hi * xi * xi, lo + (hi - lo) * xi)
        dv = np.where(from_zero, 2.0 * hi * xi, hi - lo) * wxi
        expo = np.where(pos, -(v * v + 2.0 * v * cc) / 2.0, -0.5 * (v + cc) ** 2)
        weights = dv * shape(v) * np.exp(expo)
        total = weights.sum(1)
        first = -(weights * (v + cc)).sum(1)
        shift = np.where(pos[:, 0], 0.5 * cc[:, 0] ** 2, 0.0)
        log_i[start:start + chunk] = np.log(total) - shift - _LOG_SQRT_2PI
        dlog_i[start:start + chunk] = first / total
    return log_i, dlog_i


def _log_lube_shape(d, t, sigma):
    """log[Φ(d/σ) − Φ((d − t)/σ)] and its d-derivative, for t > 0.

    The difference is symmetric about d = t/2, so it is evaluated as Q(a) − Q(b) with Q
    the upper normal tail, a = (|d − t/2| − t/2)/σ < b = a + t/σ, in log form (no
    cancellation when both tails are tiny or when t ≪ σ)."""
    x = np.abs(d - 0.5 * t)
    a = (x - 0.5 * t) / sigma
    b = (x + 0.5 * t) / sigma
    log_qa = special.log_ndtr(-a)
    log_qb = special.log_ndtr(-b)
    log_p = log_qa + np.log(-np.expm1(log_qb - log_qa))
    # d/dx [Q(a) − Q(b)] = (φ(b) − φ(a))/σ = −φ(a)(1 − e^{−(b² − a²)/2})/σ
    dlog_dx = -(np.exp(-0.5 * a * a - _LOG_SQRT_2PI - log_p)
                * -np.expm1(-0.5 * (b - a) * (b + a)) / sigma)
    return log_p, np.where(d >= 0.5 * t, dlog_dx, -dlog_dx)


def _noncontact_tail(gap, sigma, eps):
    """p₁/(η 2πRΔγ) for lubricant gaps D = d − t ≫ σ, and its D-derivative (1/m).

    E[f̂₁(D − u)] with u ~ N(0, σ²), expanded in the Gaussian moments
    E[u^k]/k! = 1, σ²/2, σ⁴/8 (k = 0, 2, 4) with f̂₁ = (4/3)(x² − x⁸/4), x = ε/(D + ε);
    the next term is ~1e-11 relative at D = 40σ.  Finite, and 0 at D = ∞."""
    # d^k/dD^k (D + ε)^-n = (n)_k (D + ε)^-(n+k) for even k, (n)_k the rising factorial,
    # so the series is a polynomial in x: value = Σ a_j x^(2j), slope = Σ b_j x^(2j+1).
    powers = {}
    for k, moment in ((0, 1.0), (2, 0.5), (4, 0.125)):
        rel = moment * (sigma / eps) ** k
        for n, weight in ((2, 1.0), (8, -0.25)):
            powers[n + k] = powers.get(n + k, 0.0) + weight * rel * math.prod(range(n, n + k))
    x = eps / (gap + eps)
    x2 = x * x
    value = np.zeros_like(x)
    slope = np.zeros_like(x)
    for p in sorted(powers, reverse=True):  # Horner in x²
        value = value * x2 + powers[p]
        slope = slope * x2 - p * powers[p] / eps
    return 4.0 / 3.0 * value * x2, 4.0 / 3.0 * slope * x2 * x


# --------------------------------------------------------------------------------------
# Table
# --------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class InterfaceTable:
    """Tabulated interfacial pressures for one :class:`InterfaceParams` (build with
    :func:`interface_table`, which caches, or :meth:`build`).

    Attributes
    ----------
    params : the parameters tabulated.
    d_min_m, d_max_m, step_m : the uniform spacing grid (m).
    log_values : (4, N) log(part / scale) at the nodes, rows in :data:`PART_NAMES` order
        (0 for a part whose scale is 0).
    log_slopes : (4, N) d log(part / scale)/dd at the nodes (1/m).
    scales : (4,) the scales (Pa): η 2πRΔγ for the adhesion parts (0 for the lubricant part
        when t = 0), :attr:`InterfaceParams.contact_scale_pa` for contact.

    All arrays are read-only, since tables are shared through the cache.
    """

    params: InterfaceParams
    d_min_m: float
    d_max_m: float
    step_m: float
    log_values: np.ndarray = field(repr=False)
    log_slopes: np.ndarray = field(repr=False)
    scales: np.ndarray
    # Cubic Hermite coefficients of log(part / Pa), shape (part, power, interval).
    _coef: np.ndarray = field(repr=False)

    @classmethod
    def build(cls, params: InterfaceParams = InterfaceParams()) -> InterfaceTable:
        """Tabulate all four parts for ``params`` (uncached; ~0.13 s for Table 1)."""
        sigma = params.sigma_m
        eps = params.epsilon_m
        t = params.lube_thickness_m
        d_min = -max(-_D_MIN_M, 4.0 * sigma)
        d_max = max(_D_MAX_M, t + 40.0 * sigma)
        step = min(_STEP_M, sigma / 16.0, eps / 30.0)
        n_nodes = min(math.ceil((d_max - d_min) / step) + 1, _MAX_NODES)
        d = np.linspace(d_min, d_max, n_nodes)
        step = (d_max - d_min) / (n_nodes - 1)

        log_values = np.zeros((4, n_nodes))
        log_slopes = np.zeros((4, n_nodes))

        # Non-contact: p₁ = η2πRΔγ ∫₀^∞ f̂₁(s) φ_σ(s − (d − t)) ds, i.e. c = (t − d)/σ.
        lv, ls = _log_gauss_convolution(lambda v: _noncontact_shape(sigma * v, eps),
                                        (t - d) / sigma)
        log_values[0], log_slopes[0] = lv, -ls / sigma

        if t > 0:
            log_values[1], log_slopes[1] = _log_lube_shape(d, t, sigma)

        # Solid: f̂₃ splined in √(ω/σ) up to the widest kernel reach of the table.
        v_max = -d_min / sigma + math.sqrt(2.0 * _KERNEL_EXP) + 1.0
        q = np.linspace(0.0, math.sqrt(v_max), _N_SOLID_SPLINE)
        spline = CubicSpline(q, _solid_shape(sigma * q * q, t, eps))
        lv, ls = _log_gauss_convolution(lambda v: spline(np.sqrt(v)), d / sigma)
        log_values[2], log_slopes[2] = lv, ls / sigma

        lv, ls = _log_gauss_convolution(lambda v: v ** 1.5, d / sigma)
        log_values[3], log_slopes[3] = lv, ls / sigma

        adhesion = params.adhesion_scale_pa
        scales = np.array([adhesion, adhesion if t > 0 else 0.0, adhesion,
                           params.contact_scale_pa])

        # Cubic Hermite coefficients of log(part / Pa) per interval in τ = (d − d_i)/h ∈
        # [0, 1], laid out (part, power, interval) so that evaluation gathers contiguous
        # rows.  Parts with a zero scale are never evaluated.
        with np.errstate(divide="ignore"):
            log_pa = log_values + np.log(scales)[:, None]
        log_pa[scales == 0.0] = 0.0
        y0, y1 = log_pa[:, :-1], log_pa[:, 1:]
        m0, m1 = step * log_slopes[:, :-1], step * log_slopes[:, 1:]
        coef = np.stack([y0, m0, 3.0 * (y1 - y0) - 2.0 * m0 - m1, 2.0 * (y0 - y1) + m0 + m1],
                        axis=1)
        for arr in (log_values, log_slopes, scales, coef):
            arr.setflags(write=False)
        return cls(params, float(d_min), float(d_max), float(step), log_values, log_slopes,
                   scales, np.ascontiguousarray(coef))

    def evaluate(self, d_m, derivative: bool = False):
        """Interfacial pressures (Pa, all ≥ 0) at spacings ``d_m`` (m, any shape).

        Returns a dict keyed by :data:`PART_NAMES` of arrays shaped like ``d_m`` (0-d for a
        scalar); with ``derivative=True`` returns ``(values, derivatives)``, the
        derivatives being the exact d-derivatives (Pa/m) of the returned values (the
        interpolant is C¹, so they suit an analytic Newton Jacobian).  A NaN spacing raises
        ValueError naming its index."""
        d = np.asarray(d_m, dtype=float)
        _no_nan("spacing d_m", d)
        shape = d.shape
        flat = np.maximum(d.ravel(), _D_CLIP_M)
        n = flat.size
        values = np.empty((4, n))
        slopes = np.empty((4, n)) if derivative else None
        for start in range(0, n, _CHUNK):
            stop = min(start + _CHUNK, n)
            self._evaluate_chunk(flat[start:stop], values[:, start:stop],
                                 None if slopes is None else slopes[:, start:stop])
        out = {name: values[k].reshape(shape) for k, name in enumerate(PART_NAMES)}
        if not derivative:
            return out
        return out, {name: slopes[k].reshape(shape) for k, name in enumerate(PART_NAMES)}

    def _evaluate_chunk(self, d, values, slopes) -> None:
        coef = self._coef
        n_int = coef.shape[2]
        # Out-of-range points interpolate harmlessly at the table ends and are
        # overwritten below.
        xi = (np.clip(d, self.d_min_m, self.d_max_m) - self.d_min_m) / self.step_m
        idx = np.minimum(xi.astype(np.intp), n_int - 1)
        tau = xi - idx
        for k in range(4):
            if self.scales[k] == 0.0:
                values[k] = 0.0
                if slopes is not None:
                    slopes[k] = 0.0
                continue
            c0, c1, c2, c3 = (np.take(coef[k, j], idx) for j in range(4))
            log_p = ((c3 * tau + c2) * tau + c1) * tau + c0  # log(pressure / Pa)
            # Pressures below e^-700 Pa are returned as exactly 0: exp() is several times
            # slower where it underflows, and such values mean nothing.
            values[k] = 0.0
            np.exp(log_p, out=values[k], where=log_p > -_LOG_FLOOR)
            if slopes is not None:
                dlog = ((3.0 * c3 * tau + 2.0 * c2) * tau + c1) / self.step_m
                np.multiply(values[k], dlog, out=slopes[k])

        below = d < self.d_min_m
        if np.any(below):
            self._extrapolate_below(d[below], below, values, slopes)
        above = d > self.d_max_m
        if np.any(above):
            self._tail_above(d[above], above, values, slopes)

    def _extrapolate_below(self, d, mask, values, slopes) -> None:
        dd = d - self.d_min_m
        for k in range(4):
            p0 = self.scales[k] * math.exp(self.log_values[k, 0])
            s0 = self.log_slopes[k, 0]
            if k < 2:
                # Non-contact and lubricant parts vanish as d → −∞: linear in log p.
                # (Their log-slope is positive there; the guard only keeps exp finite.)
                s0 = max(s0, 0.0)
                p = p0 * np.exp(s0 * dd)
                dp = p * s0
            else:
                # Solid and contact parts keep growing: linear in p (slope p0·s0 < 0).
                p = p0 + p0 * s0 * dd
                dp = np.full_like(dd, p0 * s0)
            values[k, mask] = p
            if slopes is not None:
                slopes[k, mask] = dp

    def _tail_above(self, d, mask, values, slopes) -> None:
        prm = self.params
        shape, shape_slope = _noncontact_tail(d - prm.lube_thickness_m, prm.sigma_m,
                                              prm.epsilon_m)
        values[0, mask] = self.scales[0] * shape
        values[1:, mask] = 0.0
        if slopes is not None:
            slopes[0, mask] = self.scales[0] * shape_slope
            slopes[1:, mask] = 0.0


def interface_table(params: InterfaceParams = InterfaceParams()) -> InterfaceTable:
    """The :class:`InterfaceTable` for ``params``, built once per parameter set and cached
    (equal parameter sets share one table)."""
    if not isinstance(params, InterfaceParams):
        raise TypeError(f"params must be InterfaceParams, got {type(params).__name__}")
    return _cached_table(params)


@lru_cache(maxsize=32)
def _cached_table(params: InterfaceParams) -> InterfaceTable:
    return InterfaceTable.build(params)


def interface_pressures(d_m, params: InterfaceParams = InterfaceParams()):
    """Interfacial pressures (Pa, ≥ 0) at spacings ``d_m`` (m, any shape): a dict keyed by
    :data:`PART_NAMES`; same as ``interface_table(params).evaluate(d_m)``.  A NaN in ``d_m``
    raises ValueError naming its index; ±∞ give the limits (see the module docstring)."""
    return interface_table(params).evaluate(d_m)


# --------------------------------------------------------------------------------------
# Reference: direct adaptive quadrature
# --------------------------------------------------------------------------------------

def interface_pressures_quadrature(d_m: float,
                                   params: InterfaceParams = InterfaceParams(),
                                   parts: tuple[str, ...] = PART_NAMES) -> dict[str, float]:
    """The parts (Pa) named in ``parts`` at one spacing d (m) by direct adaptive quadrature
    of the integrals in the module docstring (``scipy.integrate.quad``; nested for the
    solid part, whose inner integral is :func:`asperity_adhesion_solid_quadrature`).

    An independent check of the tables, not for production use: the solid part takes
    ~0.1–0.3 s, the others milliseconds.  Heights are integrated in units of σ and
    truncated where the Gaussian weight is below ~e⁻⁷² of its peak; values that underflow
    there (far tails, < 1e-300 Pa) come out as 0."""
    unknown = set(parts) - set(PART_NAMES)
    if unknown:
        raise ValueError(f"unknown parts {sorted(unknown)}; expected some of {PART_NAMES}")
    d = float(d_m)
    if not math.isfinite(d):
        raise ValueError(f"d_m must be a finite number for the reference quadrature, got {d!r}")
    R = params.asperity_radius_m
    sigma = params.sigma_m
    eps = params.epsilon_m
    t = params.lube_thickness_m
    dgam = params.adhesion_energy_j_m2
    eta = params.asperity_density_m2

    def phi(v: float) -> float:
        return math.exp(-0.5 * v * v - _LOG_SQRT_2PI)

    opts = {"epsabs": 0.0, "epsrel": 1e-10, "limit": 400}

    out = {}

    if "adhesion_noncontact" in parts:  # u = σv < d − t
        top = (d - t) / sigma
        bottom = min(top, 0.0) - 40.0
        points = [p for p in (0.0, top - 1.0, top - 0.1, top - 0.01) if bottom < p < top]

        def f1(v: float) -> float:
            x = eps / (d - t - sigma * v + eps)
            x2 = x * x
            return 8.0 / 3.0 * math.pi * R * dgam * (x2 - 0.25 * x2 ** 4) * phi(v)

        out["adhesion_noncontact"] = eta * integrate.quad(f1, bottom, top,
                                                          points=points or None, **opts)[0]

    if "adhesion_lube" in parts:  # d − t ≤ u < d
        lube = 0.0
        if t > 0:
            lube = eta * 2.0 * math.pi * R * dgam * integrate.quad(
                phi, (d - t) / sigma, d / sigma, **opts)[0]
        out["adhesion_lube"] = lube

    # Solid and contact: ω = u − d = σv > 0, weight φ(d/σ + v).
    c = d / sigma
    upper = max(0.0, -c) + 12.0 if c <= 0 else min(12.0, 80.0 / c)
    if "adhesion_solid" in parts:
        points = [p for p in (-c, 1.0 / c if c > 0 else -1.0, 10.0 / c if c > 0 else -1.0)
                  if 0.0 < p < upper]
        out["adhesion_solid"] = eta * integrate.quad(
            lambda v: asperity_adhesion_solid_quadrature(sigma * v, params) * phi(c + v),
            0.0, upper, points=points or None, epsabs=0.0, epsrel=1e-8, limit=200)[0]
    if "contact" in parts:
        # weight="alg" integrates the (u − d)^{3/2} endpoint behaviour exactly.
        out["contact"] = params.contact_scale_pa * integrate.quad(
            lambda v: phi(c + v), 0.0, upper, weight="alg", wvar=(1.5, 0.0),
            epsabs=0.0, epsrel=1e-10, limit=400)[0]
    return {name: out[name] for name in PART_NAMES if name in out}
