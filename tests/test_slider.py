"""Slider files, geometry and conditions."""

import dataclasses
import json
import warnings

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


def test_json_carries_the_cml_air_options(tmp_path):
    """The intermolecular force and the shear form survive a JSON round trip (written only
    when set, so the default slider's file is unchanged); a bad value names its field."""
    s = load_slider("femto-public")
    assert not {"imf_a_j", "imf_b_jm6", "shear_mean_free_path"} & set(s.to_json_dict()["operating"])
    c = dataclasses.replace(s.conditions, imf_a_j=8.9e-20, imf_b_jm6=1e-76, shear_mean_free_path="ambient")
    d = s.replace(conditions=c).to_json_dict()
    b = load_slider(write(tmp_path, d)).conditions
    assert (b.imf_a_j, b.imf_b_jm6, b.shear_mean_free_path) == (8.9e-20, 1e-76, "ambient")
    d["operating"]["shear_mean_free_path"] = "global"
    with pytest.raises(SliderFormatError, match="shear_mean_free_path must be 'local' or 'ambient', got 'global'"):
        load_slider(write(tmp_path, d))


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
    (lambda d: d.__setitem__("width_mm", -1), r"width_mm must be a finite number > 0, got -1"),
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


# ---------------------------------------------------------------------------------------
# strict keys, physical ranges, geometry against the outline (the holes)

def write(tmp_path, d, name="femto.json"):
    path = tmp_path / name
    path.write_text(json.dumps(d))
    return path


def test_misspelled_operating_key_is_an_error_naming_the_nearest_key(tmp_path):
    """The issue: `operating.load_g: 20` flew at the default 2 gf without a word."""
    d = femto_dict()
    del d["operating"]["load_gf"]
    d["operating"]["load_g"] = 20
    path = write(tmp_path, d)
    with pytest.raises(SliderFormatError, match=r"femto\.json: unknown key 'operating\.load_g'; did you mean "
                                                r"'load_gf'\?"):
        load_slider(path)


@pytest.mark.parametrize("mutate, match", [
    (lambda d: d.__setitem__("lenght_mm", 0.85), r"unknown key 'lenght_mm'; did you mean 'length_mm'\?"),
    (lambda d: d.__setitem__("colour", "red"), r"unknown key 'colour'; known keys: base_recess_nm, description"),
    (lambda d: d.__setitem__("Pivot_MM", [0.4, 0.3]), r"unknown key 'Pivot_MM'; did you mean 'pivot_mm'\?"),
    (lambda d: d["regions"][2].__setitem__("recess", 10), r"unknown key \"regions\[2\] \('left side rail'\)\.recess\"; "
                                                          r"did you mean 'recess_nm'\?"),
    (lambda d: d["protrusion"].__setitem__("centre_mm", [0.8, 0.3]),
     r"unknown key 'protrusion\.centre_mm'; did you mean 'center_mm'\?"),
    (lambda d: d["operating"].update(slipp="fk", disk_rpm=7200),
     r"unknown key 'operating\.slipp'; did you mean 'slip'\?; unknown key 'operating\.disk_rpm'"),
    (lambda d: d.__setitem__("_comment", "x"), r"unknown key '_comment'"),  # no free-form keys but description
    (lambda d: d["regions"][0].__setitem__("description", 3), r"regions\[0\] \('leading step'\)\.description: "
                                                               r"expected a string \(a comment\)"),
])
def test_unknown_keys_are_errors_at_every_level(tmp_path, mutate, match):
    d = femto_dict()
    mutate(d)
    with pytest.raises(SliderFormatError, match=match):
        load_slider(write(tmp_path, d))


def test_description_is_the_comment_key_of_every_object(tmp_path):
    d = femto_dict()
    for obj in (d, d["regions"][0], d["operating"]):
        obj["description"] = "a comment"
    d["protrusion"]["description"] = "the shipped file has one here too"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        s = load_slider(write(tmp_path, d))
    assert s.description == "a comment"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the shipped file loads as before: no warning, no error
        shipped = load_slider("femto-public")
    assert shipped.conditions.load_gf == 2.0 and len(shipped.regions) == 6


def test_duplicate_keys_and_json_edge_cases_are_format_errors(tmp_path):
    text = json.dumps(femto_dict()).replace('"width_mm": 0.7', '"width_mm": 0.7, "width_mm": 7', 1)
    with pytest.raises(SliderFormatError, match="key 'width_mm' appears twice"):
        load_slider(write_text(tmp_path, text))
    with pytest.raises(SliderFormatError, match="not valid JSON"):  # deep nesting: RecursionError inside json
        load_slider(write_text(tmp_path, "[" * 100_000))
    with pytest.raises(SliderFormatError, match="not valid JSON"):  # an integer beyond Python's digit limit
        load_slider(write_text(tmp_path, '{"length_mm": ' + "9" * 5000 + "}"))
    d = femto_dict()
    d["length_mm"] = 10**400  # valid JSON, too large for a float
    with pytest.raises(SliderFormatError, match="length_mm: expected a finite number"):
        load_slider(write(tmp_path, d))
    d = femto_dict()
    d["operating"]["load_gf"] = float("nan")
    with pytest.raises(SliderFormatError, match=r"operating\.load_gf: expected a finite number, got nan"):
        load_slider(write(tmp_path, d))
    d = femto_dict()
    d["pivot_mm"] = [True, 0.3]
    with pytest.raises(SliderFormatError, match=r"pivot_mm: expected \[x, y\] numbers"):
        load_slider(write(tmp_path, d))


def write_text(tmp_path, text):
    path = tmp_path / "text.json"
    path.write_text(text)
    return path


def test_region_entirely_outside_the_outline_is_an_error(tmp_path):
    d = femto_dict()
    d["regions"][3]["polygon"] = [[0.9, 0.1], [1.2, 0.1], [1.2, 0.3], [0.9, 0.3]]
    with pytest.raises(SliderFormatError, match=r"regions\[3\] \('right side rail'\)\.polygon: lies entirely outside "
                                                r"the slider outline \[0, 0.85\] x \[0, 0.7\] mm"):
        load_slider(write(tmp_path, d))
    # along an edge only (no area on the slider) counts as outside; a polygon around the slider does not
    d["regions"][3]["polygon"] = [[0.85, 0.1], [0.95, 0.1], [0.95, 0.3], [0.85, 0.3]]
    with pytest.raises(SliderFormatError, match="entirely outside"):
        load_slider(write(tmp_path, d))
    d["regions"][3]["polygon"] = [[-0.001, -0.001], [0.851, -0.001], [0.851, 0.701], [-0.001, 0.701]]
    load_slider(write(tmp_path, d))
    # mm given as um: a vertex hundreds of slider lengths away
    d["regions"][3]["polygon"] = [[200, 570], [620, 570], [620, 650], [200, 650]]
    with pytest.raises(SliderFormatError, match=r"polygon: has a vertex at \(200, 570\) mm, more than 10 slider "
                                                r"lengths/widths outside the slider .*wrong units"):
        load_slider(write(tmp_path, d))


def test_region_partly_outside_warns_with_the_share_outside(tmp_path):
    d = femto_dict()
    d["regions"][5]["polygon"] = [[0.68, 0.25], [0.95, 0.25], [0.95, 0.45], [0.68, 0.45]]  # 0.1 mm past the TE
    with pytest.warns(physics.slider.SliderGeometryWarning,
                      match=r"regions\[5\] \('trailing pad'\)\.polygon reaches 0\.1 mm past the trailing edge x = 0\.85"
                            r" mm: 37\s*% of its area lies outside"):
        s = load_slider(write(tmp_path, d))
    assert s.recess(np.array(0.84e-3), np.array(0.35e-3)) == 0.0  # the part on the slider is painted
    # an overshoot within 1 % of the length is what CML files do to reach an edge: no warning
    d["regions"][5]["polygon"] = [[0.68, 0.25], [0.855, 0.25], [0.855, 0.45], [0.68, 0.45]]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_slider(write(tmp_path, d))


@pytest.mark.parametrize("where, key, value, match", [
    ("", "length_mm", 0.00085, r"length_mm = 0.00085 is outside the physical range \[0.01, 100\] mm \(slider "
                               r"length/width\); did you pass metres \(m\)\? use 0.85"),
    ("", "thickness_mm", 230, r"did you pass micrometres \(µm\)\? use 0.23"),
    ("", "base_recess_nm", 1.5e-6, None),  # tiny but physical (|depth| may be anything up to 1 mm)
    ("", "base_recess_nm", 1.5e9, r"base_recess_nm = 1.5e\+09 is outside the physical range \[-1e\+06, 1e\+06\] nm"),
    ("operating", "load_gf", 2000, r"operating\.load_gf = 2000 is outside the physical range \[0.01, 100\] gf "
                                   r"\(suspension load\); did you pass milligram-force \(mgf\)\? use 2"),
    ("operating", "load_gf", 0.002, r"did you pass kilogram-force \(kgf\)\? use 2"),
    ("operating", "mean_free_path_nm", 63.5e-9, r"did you pass metres \(m\)\? use 63.5"),
    ("operating", "viscosity_pa_s", 18.06, r"did you pass micropascal seconds \(µPa s\)\? use 1.806e-05"),
    ("operating", "ambient_pressure_pa", 101.325, r"did you pass kilopascals \(kPa\)\? use 101325"),
    ("operating", "ambient_pressure_pa", 1.0, r"did you pass atmospheres \(atm\)\? use 101325"),
    ("operating", "disk_speed_m_s", 15000, r"did you pass millimetres per second \(mm/s\)\? use 15"),
    ("operating", "pitch_static_torque_uNm", 3e-7, None),
    ("operating", "disk_radius_mm", 3e-5, r"disk_radius_mm = 3e-05 is outside the physical range \[0.1, 1e\+07\] mm"),
    ("protrusion", "base_peak_nm", 17.3e6, r"protrusion\.base_peak_nm = 1.73e\+07 is outside"),
    ("protrusion", "flattened_scale", 125, r"protrusion\.flattened_scale = 125 is outside .*did you pass a "
                                           r"percentage \(%\)\? use 1.25"),
])
def test_values_off_by_orders_of_magnitude_suggest_the_unit(tmp_path, where, key, value, match):
    d = femto_dict()
    (d[where] if where else d)[key] = value
    if match is None:
        load_slider(write(tmp_path, d))
        return
    with pytest.raises(SliderFormatError, match=match):
        load_slider(write(tmp_path, d))


def test_conditions_and_slider_check_the_same_ranges():
    with pytest.raises(ValueError, match=r"load_n = 2 is outside the physical range \[9.80665e-05, 0.980665\] N "
                                         r"\(suspension load\); did you pass gram-force \(gf\)\? use 0.0196133"):
        Conditions(load_n=2.0)
    with pytest.raises(ValueError, match=r"mean_free_path_m = 63.5 .*nanometres \(nm\)\? use 6.35e-08"):
        Conditions(mean_free_path_m=63.5)
    with pytest.raises(ValueError, match=r"load_gf = 0.002 .*kilogram-force"):
        Conditions().with_load_gf(0.002)
    with pytest.raises(ValueError, match=r"speed_m_s must be a finite number, got inf"):
        Conditions(speed_m_s=float("inf"))
    with pytest.raises(ValueError, match=r"length_m = 0.85 is outside .*millimetres \(mm\)\? use 0.00085"):
        Slider(name="x", length_m=0.85, width_m=0.7e-3, thickness_m=0.23e-3)
    with pytest.raises(ValueError, match="protrusion .* lies entirely outside the slider"):
        load_slider().replace(protrusion=physics.Protrusion(center_m=(2e-3, 0.35e-3), half_width_m=(0.1e-3, 0.1e-3)))
    # the study's sweeps and the tests' extreme cases stay inside the ranges
    Conditions(speed_m_s=1e-3, disk_radius_m=1e3).with_load_gf(60.0)


def test_documented_range_table_matches_physical_ranges():
    """The table in physics.slider's docstring is PHYSICAL_RANGES, row by row."""
    import re

    from physics.slider import PHYSICAL_RANGES

    lines = physics.slider.__doc__.splitlines()
    rules = [i for i, line in enumerate(lines) if line.startswith("=================  ")]
    assert len(rules) == 3
    rows = {line[:19].strip(): line[63:].strip() for line in lines[rules[1] + 1:rules[2]]}
    assert set(rows) == set(PHYSICAL_RANGES)
    for name, accepted in rows.items():
        r = PHYSICAL_RANGES[name]
        scale = GF if name == "load" else 1.0
        found = re.findall(r"\d+(?:\.\d+)?(?:e[-+]?\d+)?", accepted.replace("0 or", ""))
        numbers = [float(v) * scale for v in found[:2]]
        if r.kind == "signed":
            assert accepted.startswith("abs <=") and numbers[0] == pytest.approx(r.hi), name
        else:
            assert numbers == [pytest.approx(r.lo), pytest.approx(r.hi)], (name, numbers)
            assert accepted.startswith("0 or") == (r.kind == "nonneg" and r.lo > 0), name
