"""Slider files, geometry and conditions."""

import dataclasses
import json

import numpy as np
import pytest

import physics
from physics import GF, Conditions, Slider, SliderFormatError, load_slider
from physics.grid import make_grid


def femto_dict():
    return load_slider("femto-public").to_json_dict()


def test_builtin_slider_by_name():
    s = load_slider("femto-public")
    assert s.length_m == pytest.approx(0.85e-3) and s.width_m == pytest.approx(0.70e-3)
    assert s.conditions.load_gf == pytest.approx(2.0)
    assert s.conditions.slip == "fk"
    assert s.pivot_m == pytest.approx((0.425e-3, 0.35e-3))
    # regions are painted in order: the trailing pad (0 nm) over its step (150 nm)
    x = np.array([0.05, 0.15, 0.30, 0.65, 0.70, 0.80, 0.848]) * 1e-3
    y = np.full_like(x, 0.35e-3)
    np.testing.assert_allclose(s.recess(x, y) * 1e9, [150, 0, 1500, 150, 0, 0, 1500])
    assert np.isclose(s.recess(np.array(0.4e-3), np.array(0.1e-3)) * 1e9, 150)  # left side rail


def test_json_round_trip(tmp_path):
    path = tmp_path / "copy.json"
    path.write_text(json.dumps(femto_dict()))
    a, b = load_slider("femto-public"), load_slider(path)
    # sample points off the polygon edges (mm -> m -> mm may move an edge by 1 ulp)
    X, Y = np.meshgrid(np.linspace(0, a.length_m, 57) + 1.37e-7, np.linspace(0, a.width_m, 43) + 0.91e-7)
    np.testing.assert_allclose(a.recess(X, Y), b.recess(X, Y), rtol=1e-12, atol=0)
    for f in dataclasses.fields(a.conditions):
        va, vb = getattr(a.conditions, f.name), getattr(b.conditions, f.name)
        assert va == (pytest.approx(vb, rel=1e-12) if isinstance(vb, float) else vb), f.name
    assert a.protrusion.center_m == pytest.approx(b.protrusion.center_m, rel=1e-12)


def test_conditions_replace_and_validation():
    c = load_slider().conditions
    assert dataclasses.replace(c, slip="continuum").slip == "continuum"
    assert c.with_load_gf(3).load_n == pytest.approx(3 * GF)
    with pytest.raises(ValueError, match="unknown slip model 'maxwell'"):
        dataclasses.replace(c, slip="maxwell")
    with pytest.raises(ValueError, match="load_n must be a finite number > 0, got -0.01"):
        Conditions(load_n=-0.01)
    with pytest.raises(ValueError, match="speed_m_s"):
        Conditions(speed_m_s=0.0)


@pytest.mark.parametrize("mutate,match", [
    (lambda d: d.pop("length_mm"), r"length_mm: missing field"),
    (lambda d: d["regions"][2].pop("recess_nm"), r"regions\[2\] \('left side rail'\)\.recess_nm: missing field"),
    (lambda d: d["regions"][4].__setitem__("polygon", [[0, 0], [1, 1]]),
     r"regions\[4\] \('trailing pad step'\)\.polygon: expected at least 3"),
    (lambda d: d["regions"][1]["polygon"].__setitem__(1, [0.2, "a"]),
     r"regions\[1\] \('front cross rail'\)\.polygon\[1\]"),
    (lambda d: d["operating"].__setitem__("slip", "bgk"), r"operating: unknown slip model 'bgk'"),
    (lambda d: d.__setitem__("width_mm", -1), r"width_mm: must be > 0"),
    (lambda d: d.__setitem__("pivot_mm", [2.0, 0.3]), r"pivot_m .* outside the slider"),
])
def test_malformed_file_names_the_field(tmp_path, mutate, match):
    d = femto_dict()
    mutate(d)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(d))
    with pytest.raises(SliderFormatError, match=match):
        load_slider(path)


def test_not_json_and_unknown_name(tmp_path):
    path = tmp_path / "broken.json"
    path.write_text("{not json")
    with pytest.raises(SliderFormatError, match="not valid JSON"):
        load_slider(path)
    with pytest.raises(ValueError, match="unknown slider 'pico-x'"):
        load_slider("pico-x")


def test_programmatic_slider_matches_region_slider():
    """A slider given as a recess function (with its step lines) flies like the same
    geometry given as regions (same grid, same recess everywhere)."""
    ref = load_slider()
    ex, ey = ref.feature_lines()
    prog = Slider(name="scripted", length_m=ref.length_m, width_m=ref.width_m, thickness_m=ref.thickness_m,
                  recess_fn=ref.recess, edges_x_m=tuple(ex), edges_y_m=tuple(ey),
                  transducer_m=ref.transducer_m, pivot_m=ref.pivot_m, protrusion=ref.protrusion,
                  conditions=ref.conditions)
    g = physics.GridSettings(nx=61, ny=41)
    for a, b in zip(make_grid(ref, g), make_grid(prog, g)):
        np.testing.assert_array_equal(a, b)
    ra = physics.solve_pressure(ref, 12, 60, 1, grid=g)
    rb = physics.solve_pressure(prog, 12, 60, 1, grid=g)
    assert ra.lift_n == pytest.approx(rb.lift_n, rel=1e-12)


def test_recess_from_array():
    x = np.linspace(0, 1e-3, 11)
    y = np.linspace(0, 1e-3, 5)
    depth = np.outer(x, np.ones_like(y)) * 1e-3  # 0 .. 1 um, linear in x
    fn = physics.recess_from_array(x, y, depth)
    np.testing.assert_allclose(fn(np.array([0.25e-3]), np.array([0.3e-3])), [0.25e-6])
    with pytest.raises(ValueError, match="shape"):
        physics.recess_from_array(x, y, depth.T)


def test_grid_has_lines_on_steps_and_features():
    s = load_slider()
    x, y = make_grid(s)
    ex, ey = s.feature_lines()
    for v in list(ex) + [s.transducer_m[0], 0.0, s.length_m]:
        assert np.min(np.abs(x - v)) < 1e-15
    for v in list(ey) + [s.transducer_m[1]]:
        assert np.min(np.abs(y - v)) < 1e-15
    assert np.all(np.diff(x) > 0) and np.all(np.diff(y) > 0)
    with pytest.raises(ValueError, match="nx must be an integer >= 5, got 3"):
        physics.GridSettings(nx=3)


def test_load_slider_reads_cml_files(tmp_path):
    """load_slider on a rail.dat (+ run.dat) written by save_cml: same recess map and
    conditions as the JSON slider (reference: the JSON femto-public)."""
    ref = load_slider()
    folder = physics.save_cml(ref, tmp_path)
    s = load_slider(folder / "rail.dat", run=folder / "run.dat")
    X, Y = np.meshgrid(np.linspace(0, ref.length_m, 37) + 1.1e-7, np.linspace(0, ref.width_m, 29) + 0.7e-7)
    np.testing.assert_allclose(s.recess(X, Y), ref.recess(X, Y), rtol=1e-12, atol=1e-15)
    assert s.conditions.load_gf == pytest.approx(2.0) and s.conditions.speed_m_s == pytest.approx(15.0)
    with pytest.raises(ValueError, match="run= is for CML"):
        load_slider("femto-public", run=folder / "run.dat")
