"""Interfacial pressures (physics/interface.py) against independent references.

References used (each test names its own):
* direct adaptive quadrature of the spec §3 integrals, ``interface_pressures_quadrature``
  (nested ``scipy.integrate.quad`` for the solid part, whose inner r-integral is
  ``asperity_adhesion_solid_quadrature``, written from the spec's Hertz-gap formula and
  sharing no code with the tables);
* closed forms: the normal CDF for the lubricant part, the Greenwood–Williamson integral via
  the parabolic cylinder function D_{-5/2} (``scipy.special.pbdv``) for contact, the
  single-sphere Lennard-Jones law for the far field;
* the spec's statements: seams at 2πRΔγ per asperity, η 2πRΔγ ≈ 6e7 Pa, contact
  independent of t;
* finite differences of ``evaluate`` itself for the derivatives.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import special

from physics.interface import (
    PART_NAMES,
    InterfaceParams,
    InterfaceTable,
    asperity_adhesion_noncontact,
    asperity_adhesion_solid,
    asperity_adhesion_solid_quadrature,
    interface_pressures,
    interface_pressures_quadrature,
    interface_table,
)

NM = 1e-9
LUBE_THICKNESSES_NM = (0.0, 0.5, 0.8, 1.0, 1.2, 2.0)
RTOL = 1e-3  # the accuracy the module promises against quadrature
# A part is "not negligible" above this fraction of η 2πRΔγ (≈ 6e-5 Pa for Table 1).
FLOOR = 1e-12


def params_t(t_nm: float, **kw) -> InterfaceParams:
    return InterfaceParams(lube_thickness_m=t_nm * NM, **kw)


def per_asperity_scale(p: InterfaceParams) -> float:
    return 2.0 * math.pi * p.asperity_radius_m * p.adhesion_energy_j_m2


def assert_matches_quadrature(d_nm, params, parts):
    """Table vs direct adaptive quadrature, relative RTOL above the documented floor."""
    table = interface_table(params)
    values = table.evaluate(np.array(d_nm) * NM)
    floor = FLOOR * params.adhesion_scale_pa
    for i, d in enumerate(d_nm):
        ref = interface_pressures_quadrature(d * NM, params, parts=parts)
        for name in parts:
            got = float(values[name][i])
            assert abs(got - ref[name]) <= RTOL * ref[name] + floor, (name, d, got, ref[name])


# ------------------------------------------------------------------------ parameters

def test_defaults_are_table_1_and_scale_is_6e7_pa():
    """Reference: the spec's Table 1 values and its scale check η 2πRΔγ ≈ 6e7 Pa."""
    p = InterfaceParams()
    assert (p.asperity_radius_m, p.asperity_density_m2, p.sigma_m, p.epsilon_m) == (
        6.384e-6, 9.871e12, 0.654e-9, 0.3e-9)
    assert (p.modulus_pa, p.friction, p.adhesion_energy_j_m2, p.lube_thickness_m) == (
        111.59e9, 0.2, 0.151, 1.0e-9)
    eta_2pi_r_dgamma = p.asperity_density_m2 * 2 * math.pi * p.asperity_radius_m * 0.151
    assert p.adhesion_scale_pa == pytest.approx(eta_2pi_r_dgamma, rel=1e-15)
    assert 5.5e7 < p.adhesion_scale_pa < 6.5e7


@pytest.mark.parametrize("field, bad", [
    ("asperity_radius_m", 0.0), ("asperity_radius_m", math.inf),
    ("asperity_density_m2", -1.0), ("sigma_m", -1e-9), ("sigma_m", math.nan),
    ("epsilon_m", 0.0), ("modulus_pa", -5.0), ("friction", -0.1),
    ("adhesion_energy_j_m2", -0.01), ("lube_thickness_m", -1e-10),
    ("lube_thickness_m", math.inf), ("friction", "high"),
])
def test_invalid_params_raise_naming_the_field(field, bad):
    """Reference: the validation rules of the brief (> 0 and finite, or ≥ 0)."""
    with pytest.raises(ValueError, match=field):
        InterfaceParams(**{field: bad})


def test_invalid_params_message_shows_the_value():
    with pytest.raises(ValueError, match=r"sigma_m must be > 0, got -1e-09"):
        InterfaceParams(sigma_m=-1e-9)


@pytest.mark.parametrize("field, value, hint", [
    ("lube_thickness_m", 1.0, r"1 is outside the physical range 0 or \[1e-12, 1e-06\] m "
                              r"\(lubricant thickness\); did you pass nanometres \(nm\)\? use 1e-09"),
    ("sigma_m", 0.654, r"did you pass nanometres \(nm\)\? use 6.54e-10"),
    ("epsilon_m", 0.3, r"did you pass nanometres \(nm\)\? use 3e-10"),
    ("asperity_radius_m", 6.384, r"did you pass micrometres \(µm\)\? use 6.384e-06"),
    ("asperity_density_m2", 9.871, r"did you pass per square micrometre \(1/µm²\)\? use 9.871e\+12"),
    ("modulus_pa", 111.59, r"did you pass gigapascals \(GPa\)\? use 1.1159e\+11"),
    ("adhesion_energy_j_m2", 151.0, r"did you pass millijoules per square metre \(mJ/m²\)\? use 0.151"),
    ("friction", 20.0, r"did you pass a percentage \(%\)\? use 0.2"),
])
def test_params_off_by_orders_of_magnitude_suggest_the_unit(field, value, hint):
    """The issue: a lubricant thickness of 1 m was accepted."""
    with pytest.raises(ValueError, match=f"^{field} = .*{hint}"):
        InterfaceParams(**{field: value})


def test_params_ranges_keep_the_realistic_and_swept_values():
    for t_nm in (0.0, 0.1, 0.5, 0.8, 1.2, 2.0, 5.0):
        InterfaceParams(lube_thickness_m=t_nm * NM)
    InterfaceParams(sigma_m=0.05 * NM, adhesion_energy_j_m2=0.0, friction=0.0)
    InterfaceParams(sigma_m=5 * NM, adhesion_energy_j_m2=0.3, modulus_pa=1e9, asperity_radius_m=50e-9)


def test_nan_spacing_is_an_error_naming_the_index():
    """The issue: interface_pressures(nan) returned NaN."""
    with pytest.raises(ValueError, match=r"^spacing d_m is NaN \(1 of 1 values\)"):
        interface_pressures(math.nan)
    with pytest.raises(ValueError, match=r"spacing d_m is NaN at index 1, 3 \(2 of 4 values\)"):
        interface_pressures(np.array([1.0, np.nan, 2.0, np.nan]) * NM)
    with pytest.raises(ValueError, match=r"at index \(1, 0\) \(1 of 4 values\)"):
        interface_table(InterfaceParams()).evaluate(np.array([[1.0, 2.0], [np.nan, 3.0]]) * NM, derivative=True)
    for fn, arg in ((asperity_adhesion_noncontact, np.nan), (asperity_adhesion_solid, [0.0, np.nan])):
        with pytest.raises(ValueError, match="is NaN"):
            fn(arg)
    with pytest.raises(ValueError, match="omega_m must be finite"):
        asperity_adhesion_solid(np.inf)
    with pytest.raises(ValueError, match="omega_m must be a finite number >= 0, got nan"):
        asperity_adhesion_solid_quadrature(math.nan)
    with pytest.raises(ValueError, match="d_m must be a finite number"):
        interface_pressures_quadrature(math.inf)
    # infinite spacings remain the limits (no force far away, finite deep in contact)
    far = interface_pressures(np.array([np.inf, -np.inf]))
    assert all(np.isfinite(far[name]).all() for name in PART_NAMES)


def test_zero_friction_adhesion_and_lube_are_allowed():
    p = InterfaceParams(friction=0.0, adhesion_energy_j_m2=0.0, lube_thickness_m=0.0)
    values = interface_pressures(np.array([-1.0, 0.5, 3.0]) * NM, p)
    for name in ("adhesion_noncontact", "adhesion_lube", "adhesion_solid"):
        assert np.all(values[name] == 0.0)
    assert np.all(values["contact"] > 0.0)


def test_params_are_frozen_and_hashable():
    p = InterfaceParams()
    assert hash(p) == hash(InterfaceParams(sigma_m=0.654e-9))
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.sigma_m = 1e-9


# ------------------------------------------------------------ agreement with quadrature

# Spacings (nm) spread over the validity range, different for each t so that the grid
# nodes are not always hit the same way.
def sample_spacings_nm(t_nm: float, n: int) -> np.ndarray:
    rng = np.random.default_rng(int(t_nm * 10) + 7)
    near = rng.uniform(-3.0, t_nm + 4.0, n - 3)
    far = rng.uniform([8.0, 20.0, 60.0], [20.0, 60.0, 100.0])
    return np.concatenate([near, far])


@pytest.mark.parametrize("t_nm", LUBE_THICKNESSES_NM)
def test_cheap_parts_match_quadrature(t_nm):
    """Reference: direct adaptive quadrature (interface_pressures_quadrature) of the
    non-contact, lubricant and contact integrals at 14 spacings per t, to 0.1 %."""
    assert_matches_quadrature(sample_spacings_nm(t_nm, 14), params_t(t_nm),
                              ("adhesion_noncontact", "adhesion_lube", "contact"))


@pytest.mark.parametrize("t_nm", LUBE_THICKNESSES_NM)
def test_solid_part_matches_nested_quadrature(t_nm):
    """Reference: nested adaptive quadrature (interface_pressures_quadrature, outer quad
    over heights, inner asperity_adhesion_solid_quadrature over r) at 4 spacings per t
    where the solid part is not negligible, to 0.1 %."""
    rng = np.random.default_rng(int(t_nm * 10) + 1)
    d_nm = np.concatenate([rng.uniform(-3.0, 0.0, 2), rng.uniform(0.0, 4.0, 2)])
    assert_matches_quadrature(d_nm, params_t(t_nm), ("adhesion_solid",))


@pytest.mark.slow
@pytest.mark.parametrize("t_nm", LUBE_THICKNESSES_NM)
def test_all_parts_match_quadrature_dense(t_nm):
    """Reference: direct adaptive quadrature of all four parts at 40 spacings per t."""
    assert_matches_quadrature(sample_spacings_nm(t_nm, 40), params_t(t_nm), PART_NAMES)


@pytest.mark.parametrize("t_nm", (0.0, 0.01, 0.5, 1.0, 2.0))
def test_solid_asperity_law_matches_r_integral(t_nm):
    """Reference: adaptive quadrature of the spec's r-integral with the Hertz gap and
    Brent's root for r_t (asperity_adhesion_solid_quadrature)."""
    p = params_t(t_nm)
    omega = np.array([1e-6, 1e-3, 0.05, 0.3, 1.0, 3.0, 10.0, 40.0]) * NM
    ref = np.array([asperity_adhesion_solid_quadrature(w, p) for w in omega])
    np.testing.assert_allclose(asperity_adhesion_solid(omega, p), ref, rtol=1e-9)


# ------------------------------------------------------------------------------ seams

@pytest.mark.parametrize("t_nm", (0.0, 1.0, 2.0))
def test_per_asperity_laws_join_at_2_pi_r_dgamma(t_nm):
    """Reference: spec §3, "each equals 2πRΔγ per asperity at its seam": the non-contact
    law at zero gap, the lubricant law (constant), and the solid law as ω → 0⁺."""
    p = params_t(t_nm)
    seam = per_asperity_scale(p)
    assert float(asperity_adhesion_noncontact(0.0, p)) == pytest.approx(seam, rel=1e-15)
    assert float(asperity_adhesion_solid(0.0, p)) == seam
    tiny = asperity_adhesion_solid(np.array([1e-18, 1e-16, 1e-14]), p)
    np.testing.assert_allclose(tiny, seam, rtol=1e-6)
    # and the quadrature reference agrees that the solid law starts at the seam value
    assert asperity_adhesion_solid_quadrature(1e-18, p) == pytest.approx(seam, rel=1e-6)


@pytest.mark.parametrize("t_nm", LUBE_THICKNESSES_NM)
def test_parts_and_total_adhesion_are_continuous_in_d(t_nm):
    """Reference: a Lipschitz bound from the returned derivatives: on a 1e-13 m grid
    through both seams (d = 0 and d = t) no part, nor the adhesion sum, jumps by more than
    the step times its largest slope."""
    table = interface_table(params_t(t_nm))
    step = 1e-13
    d = np.arange(-1.0 * NM, (t_nm + 1.0) * NM, step)
    values, slopes = table.evaluate(d, derivative=True)
    values["adhesion_total"] = sum(values[n] for n in PART_NAMES[:3])
    slopes["adhesion_total"] = sum(slopes[n] for n in PART_NAMES[:3])
    for name, v in values.items():
        bound = step * np.abs(slopes[name]).max() * 1.01 + 1e-12 * np.abs(v).max()
        assert np.abs(np.diff(v)).max() <= bound, name


def test_lube_part_plateaus_at_full_adhesion_for_small_sigma():
    """Reference: spec §3 with σ ≪ t: every asperity with d − t ≤ u < d is bridged, so for
    d many σ inside (0, t) the lubricant part is η 2πRΔγ and the others are negligible;
    beyond d = t + many σ the non-contact part is the single-sphere LJ law η f₁(d − t)."""
    p = params_t(1.0, sigma_m=0.05 * NM)
    scale = p.adhesion_scale_pa
    v = interface_pressures(np.array([0.4, 0.5, 0.6]) * NM, p)  # ≥ 8σ from both seams
    np.testing.assert_allclose(v["adhesion_lube"], scale, rtol=1e-12)
    assert np.all(v["adhesion_noncontact"] < 1e-15 * scale)
    assert np.all(v["adhesion_solid"] < 1e-15 * scale)
    assert np.all(v["contact"] < 1e-15 * scale)
    outside = np.array([1.6, 2.0, 3.0]) * NM  # ≥ 12σ above t
    lj = p.asperity_density_m2 * asperity_adhesion_noncontact(outside - p.lube_thickness_m, p)
    np.testing.assert_allclose(interface_pressures(outside, p)["adhesion_noncontact"], lj,
                               rtol=1e-2)


# --------------------------------------------------------------------- closed forms

def test_lube_part_matches_normal_cdf_closed_form():
    """Reference: η 2πRΔγ [Φ(d/σ) − Φ((d − t)/σ)] via scipy.special.ndtr."""
    for t_nm in (0.5, 1.0, 2.0):
        p = params_t(t_nm)
        d = np.linspace(-3.0, 8.0, 1101) * NM
        ref = p.adhesion_scale_pa * (special.ndtr(d / p.sigma_m)
                                     - special.ndtr((d - p.lube_thickness_m) / p.sigma_m))
        got = interface_pressures(d, p)["adhesion_lube"]
        mask = ref > 1e-6 * p.adhesion_scale_pa  # ndtr differences lose digits below that
        np.testing.assert_allclose(got[mask], ref[mask], rtol=1e-7)


def gw_contact_closed_form(d, p):
    """(4/3) η E √R σ^{3/2} Γ(5/2)/√(2π) e^{-v²/4} D_{-5/2}(v), v = d/σ: the standard
    ∫₀^∞ x^ν e^{-x²/2 - vx} dx = Γ(ν+1) e^{v²/4} D_{-ν-1}(v) with ν = 3/2."""
    v = np.asarray(d) / p.sigma_m
    dv, _ = special.pbdv(-2.5, v)
    return p.contact_scale_pa * special.gamma(2.5) / math.sqrt(2 * math.pi) * np.exp(
        -v * v / 4) * dv


def test_gw_closed_form_is_right():
    """Reference: direct adaptive quadrature; checks the closed form used below."""
    p = InterfaceParams()
    for d in (-2.0 * NM, 0.0, 1.5 * NM):
        ref = interface_pressures_quadrature(d, p, parts=("contact",))["contact"]
        assert gw_contact_closed_form(d, p) == pytest.approx(ref, rel=1e-10)


def test_contact_matches_gw_closed_form():
    """Reference: the parabolic-cylinder closed form of the Greenwood–Williamson integral."""
    p = InterfaceParams()
    d = np.linspace(-3.0, 20.0, 2301) * NM
    ref = gw_contact_closed_form(d, p)
    got = interface_pressures(d, p)["contact"]
    mask = ref > FLOOR * p.adhesion_scale_pa
    np.testing.assert_allclose(got[mask], ref[mask], rtol=1e-7)


def test_contact_does_not_depend_on_lube_thickness():
    """Reference: spec §3, "the contact force does not depend on t"."""
    d = np.linspace(-3.0, 10.0, 501) * NM
    base = interface_pressures(d, params_t(0.0))["contact"]
    for t_nm in LUBE_THICKNESSES_NM[1:]:
        np.testing.assert_allclose(interface_pressures(d, params_t(t_nm))["contact"], base,
                                   rtol=1e-12)


def test_lube_part_is_zero_without_lubricant():
    values, slopes = interface_table(params_t(0.0)).evaluate(
        np.linspace(-5.0, 120.0, 77) * NM, derivative=True)
    assert np.all(values["adhesion_lube"] == 0.0)
    assert np.all(slopes["adhesion_lube"] == 0.0)


# ------------------------------------------------------------------------------ tails

def test_far_field_is_single_sphere_lj_and_others_vanish():
    """Reference: spec §3 far field: for d ≫ σ the non-contact part tends to η f₁(d − t)
    (→ (8/3)πRΔγ η ε²/(d − t)²); the Gaussian parts are 0 to double precision."""
    p = InterfaceParams()
    d = np.array([99.0, 100.0, 101.0, 150.0, 1e3, 1e5]) * NM
    values, slopes = interface_table(p).evaluate(d, derivative=True)
    lj = p.asperity_density_m2 * asperity_adhesion_noncontact(d - p.lube_thickness_m, p)
    np.testing.assert_allclose(values["adhesion_noncontact"], lj, rtol=1e-3)
    inverse_square = (8 / 3 * math.pi * p.asperity_radius_m * p.adhesion_energy_j_m2
                      * p.asperity_density_m2 * p.epsilon_m ** 2 / (d[-1] - 1 * NM) ** 2)
    assert values["adhesion_noncontact"][-1] == pytest.approx(inverse_square, rel=1e-4)
    for name in PART_NAMES[1:]:
        assert np.all(values[name] == 0.0) and np.all(slopes[name] == 0.0)
    assert np.all(slopes["adhesion_noncontact"] < 0.0)


def test_tails_are_finite_non_negative_and_zero_safe():
    """Reference: the brief's contract (finite, ≥ 0, exact zeros rather than NaN)."""
    d = np.concatenate([-np.logspace(-12, 300, 60), np.logspace(-12, 300, 60),
                        [0.0, np.inf, -np.inf]])
    for t_nm in (0.0, 1.0):
        values, slopes = interface_table(params_t(t_nm)).evaluate(d, derivative=True)
        for name in PART_NAMES:
            assert np.all(np.isfinite(values[name])) and np.all(values[name] >= 0.0), name
            assert np.all(np.isfinite(slopes[name])), name
    far_below = interface_pressures(np.array([-1e-6, -1.0, -np.inf]))
    assert np.all(far_below["adhesion_noncontact"] == 0.0)
    assert np.all(far_below["adhesion_lube"] == 0.0)
    far_above = interface_pressures(np.array([1e-6, 1.0, np.inf]))
    for name in PART_NAMES[1:]:
        assert np.all(far_above[name] == 0.0)
    with pytest.raises(ValueError, match="NaN"):  # an error, not a NaN result (the issue)
        interface_pressures(np.nan)


@pytest.mark.parametrize("t_nm", (0.0, 1.0, 2.0))
def test_continuous_and_c1_at_table_edges(t_nm):
    """Reference: the values and derivatives just inside each table edge; outside, the
    extrapolation (below) and the analytic tail (above) must join them."""
    table = interface_table(params_t(t_nm))
    for edge in (table.d_min_m, table.d_max_m):
        # log-slopes reach ~1e10 /m at the bottom, so over 2e-18 m a smooth part changes
        # by ~2e-8 relative; a seam in the extrapolation would show far above 1e-7.
        h = 1e-18
        values, slopes = table.evaluate(np.array([edge - h, edge + h]), derivative=True)
        for name in PART_NAMES:
            v, s = values[name], slopes[name]
            assert abs(v[1] - v[0]) <= 1e-7 * abs(v).max(), (name, edge)
            assert abs(s[1] - s[0]) <= 1e-7 * abs(s).max(), (name, edge)


def test_extrapolation_below_the_table_is_sensible():
    """Below the table the solid and contact parts keep growing as d falls, the
    non-contact and lubricant parts keep decaying."""
    table = interface_table()
    d = table.d_min_m - np.array([0.0, 0.5, 1.0, 3.0, 10.0]) * NM
    v = table.evaluate(d)
    assert np.all(np.diff(v["adhesion_solid"]) > 0) and np.all(np.diff(v["contact"]) > 0)
    assert np.all(np.diff(v["adhesion_noncontact"]) < 0)
    assert np.all(np.diff(v["adhesion_lube"]) < 0)


def test_solid_asperity_law_at_large_interference():
    """Reference: the Hertz contact edge: f₃ grows monotonically and, for ω ≫ t, ε, like
    the edge perimeter times an edge-strip force, a · a^{-1/3} ∝ ω^{1/3}."""
    p = InterfaceParams()
    omega = np.logspace(-3, 3, 61) * NM
    f3 = asperity_adhesion_solid(omega, p)
    assert np.all(np.diff(f3) > 0) and np.all(np.isfinite(f3))
    slope = np.diff(np.log(f3)) / np.diff(np.log(omega))
    assert np.all((slope > 0) & (slope < 0.5))
    assert slope[-1] == pytest.approx(1 / 3, abs=0.02)


# ------------------------------------------------------------------------ derivatives

@pytest.mark.parametrize("t_nm", (0.0, 1.0, 2.0))
def test_derivatives_match_finite_differences(t_nm):
    """Reference: central differences (h = 1e-14 m) of evaluate itself, inside and
    outside the table range."""
    table = interface_table(params_t(t_nm))
    rng = np.random.default_rng(3)
    d = np.concatenate([rng.uniform(-3.0, t_nm + 5.0, 300), rng.uniform(-8.0, -3.0, 20),
                        rng.uniform(5.0, 150.0, 40)]) * NM
    h = 1e-14
    _, slopes = table.evaluate(d, derivative=True)
    plus, minus = table.evaluate(d + h), table.evaluate(d - h)
    for name in PART_NAMES:
        fd = (plus[name] - minus[name]) / (2 * h)
        scale = np.abs(table.evaluate(d)[name]) / (0.05 * NM)  # value over a 0.05 nm scale
        assert np.all(np.abs(slopes[name] - fd) <= 1e-5 * np.abs(fd) + 1e-7 * scale), name


# --------------------------------------------------------------------- API and cache

def test_shapes_and_scalars():
    table = interface_table()
    scalar = table.evaluate(1e-9)
    assert all(np.ndim(v) == 0 for v in scalar.values())
    grid = np.linspace(-2, 10, 12).reshape(3, 4) * NM
    values, slopes = table.evaluate(grid, derivative=True)
    assert set(values) == set(PART_NAMES) == set(slopes)
    assert all(v.shape == (3, 4) for v in values.values())
    assert all(s.shape == (3, 4) for s in slopes.values())
    same = interface_pressures(grid)
    for name in PART_NAMES:
        np.testing.assert_array_equal(same[name], values[name])
        assert float(values[name][1, 1]) == float(table.evaluate(grid[1, 1])[name])


def test_table_is_cached_per_parameter_set():
    first = interface_table(params_t(1.2))
    assert interface_table(params_t(1.2)) is first
    assert interface_table() is interface_table(InterfaceParams())
    assert interface_table(params_t(0.8)) is not first
    assert isinstance(first, InterfaceTable)
    with pytest.raises(ValueError):
        first.log_values[0, 0] = 1.0  # cached tables are read-only


def test_default_table_geometry():
    """The documented table: −3 nm … 100 nm in 0.01 nm steps for Table 1."""
    table = interface_table()
    assert table.d_min_m == pytest.approx(-3 * NM)
    assert table.d_max_m == pytest.approx(100 * NM)
    assert table.step_m == pytest.approx(0.01 * NM)
    assert table.log_values.shape == (4, 10301)


def test_a_million_spacings():
    d = np.random.default_rng(0).uniform(-5.0, 120.0, 10 ** 6) * NM
    values, slopes = interface_table().evaluate(d, derivative=True)
    for name in PART_NAMES:
        assert values[name].shape == d.shape
        assert np.all(np.isfinite(values[name])) and np.all(values[name] >= 0.0)
        assert np.all(np.isfinite(slopes[name]))
