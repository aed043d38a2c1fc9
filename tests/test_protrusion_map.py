"""Protrusion maps (issue 17): a gridded protrusion shape from a CSV or NPZ file, bilinear,
scaled to a peak TP*, stretched about its peak by the steepness, from a JSON slider or
with CML files.  Reference: the analytic bump of femto-public sampled on a grid -- the
map must reproduce the bump (to the bilinear interpolation error) and its equilibria."""

import dataclasses
import json

import numpy as np
import pytest

import physics
from physics import GridSettings, InterfaceParams, load_protrusion_map, load_slider
from physics.slider import ProtrusionMap, SliderFormatError

FEMTO = load_slider("femto-public")
GRID = GridSettings(nx=41, ny=31)


def _sampled(n=(241, 181), margin=1.3):
    """The femto-public bump (profile B) on an n-node grid over its support and a margin."""
    p = FEMTO.protrusion
    (cx, cy), (ax, ay) = p.center_m, p.half_width_m
    x = np.linspace(cx - margin * ax, cx + margin * ax, n[0])  # odd counts: the peak is a node
    y = np.linspace(cy - margin * ay, cy + margin * ay, n[1])
    X, Y = np.meshgrid(x, y, indexing="ij")
    return x, y, 7.5 * p.shape(X, Y)  # any unit and scale: the map is normalized to its peak


def _write_csv(path, x, y, h):
    X, Y = np.meshgrid(x, y, indexing="ij")
    rows = np.stack([X.ravel() * 1e3, Y.ravel() * 1e3, h.ravel()], 1)[::-1]  # any order
    np.savetxt(path, rows, delimiter=",", header="x_mm,y_mm,height_nm", comments="", fmt="%.12g")


def test_a_sampled_bump_is_the_bump_to_the_interpolation_error(tmp_path):
    """Reference: the analytic bump b(s) = (1 - s^2)^3 per axis; bilinear interpolation on
    a grid of spacing h errs by at most h^2 / 8 max|f''| (here ~1e-3 of the peak), at
    every width scale (the map is stretched about its peak as the bump about its centre)."""
    x, y, h = _sampled()
    np.savez(tmp_path / "bump.npz", x_mm=x * 1e3, y_mm=y * 1e3, height=h)
    _write_csv(tmp_path / "bump.csv", x, y, h)
    rng = np.random.default_rng(0)
    p = FEMTO.protrusion
    px = rng.uniform(x[0], x[-1], 2000)
    py = rng.uniform(y[0], y[-1], 2000)
    for f in ("bump.npz", "bump.csv"):
        m = load_protrusion_map(tmp_path / f)
        np.testing.assert_allclose(m.center_m, p.center_m, atol=1e-12)
        for scale in (1.0, 0.8):
            err = np.abs(m.shape(px, py, scale) - p.shape(px, py, scale))
            assert err.max() < 2e-3, (f, scale, err.max())
        assert m.shape(np.array([x[0] - 1e-6]), np.array([y[0]]))[0] == 0.0  # zero outside the map


def test_a_json_slider_with_the_map_flies_as_with_the_bump(tmp_path):
    """Reference: the same slider with its analytic bump.  Equilibria at TP = 10 nm (on air
    and with the interface) and at steepness 0.8 agree to the map's interpolation error
    (< 2e-3 nm in fh and d*); the JSON form names the map and loads again."""
    x, y, h = _sampled()
    np.savez(tmp_path / "bump.npz", x_mm=x * 1e3, y_mm=y * 1e3, height=h)
    d = FEMTO.to_json_dict()
    d["protrusion"] = {"map": "bump.npz"}
    (tmp_path / "slider.json").write_text(json.dumps(d))
    mapped = load_slider(tmp_path / "slider.json")
    assert isinstance(mapped.protrusion, ProtrusionMap)
    ip = InterfaceParams()
    for profile, interface in (("B", None), ("B", ip), (0.8, ip)):
        a = physics.solve_equilibrium(FEMTO, grid=GRID, protrusion_nm=10.0, interface=interface, profile=profile)
        b = physics.solve_equilibrium(mapped, grid=GRID, protrusion_nm=10.0, interface=interface, profile=profile)
        assert a.converged and b.converged
        assert abs(a.fh_transducer_nm - b.fh_transducer_nm) < 2e-3, (profile, a.fh_transducer_nm, b.fh_transducer_nm)
        assert abs(a.min_spacing_nm - b.min_spacing_nm) < 2e-3
    again = physics.slider.slider_from_dict(json.loads(json.dumps(mapped.to_json_dict())), str(tmp_path / "x.json"))
    assert np.array_equal(again.protrusion.height, mapped.protrusion.height)


def test_cml_files_take_a_map(tmp_path):
    """A CML slider (written by the project from femto-public) carries no protrusion; with
    ``protrusion=`` it gets the map.  Reference: femto-public with its analytic bump (the
    same rails): the same d* at TP = 0 and, with a coarse 61 x 41 map, at TP = 10 nm to
    0.02 nm (the bump lowers d* by 3.45 nm there)."""
    x, y, h = _sampled((61, 41))
    _write_csv(tmp_path / "map.csv", x, y, h)
    folder = physics.save_cml(FEMTO, tmp_path / "cml")
    plain = load_slider(folder / "rail.dat", run=folder / "run.dat")
    assert plain.protrusion is None
    s = load_slider(folder / "rail.dat", run=folder / "run.dat", protrusion=tmp_path / "map.csv")
    assert isinstance(s.protrusion, ProtrusionMap)
    for tp, tol in ((0.0, 1e-3), (10.0, 0.02)):
        a = physics.solve_equilibrium(s, grid=GRID, protrusion_nm=tp)
        ref = physics.solve_equilibrium(FEMTO, grid=GRID, protrusion_nm=tp)
        assert a.converged and abs(a.min_spacing_nm - ref.min_spacing_nm) < tol, (tp, a.min_spacing_nm,
                                                                                  ref.min_spacing_nm)


def test_bad_maps_are_clear_errors(tmp_path):
    x, y, h = _sampled((21, 17))
    bad = h.copy()
    bad[3, 4] = np.nan
    np.savez(tmp_path / "nan.npz", x_mm=x * 1e3, y_mm=y * 1e3, height=bad)
    with pytest.raises(ValueError, match="1 heights are NaN"):
        load_protrusion_map(tmp_path / "nan.npz")
    np.savez(tmp_path / "obj.npz", x_mm=np.array([object()] * 3), y_mm=y, height=h)
    with pytest.raises(ValueError, match="not a readable NumPy .npz"):  # pickle is refused
        load_protrusion_map(tmp_path / "obj.npz")
    np.savez(tmp_path / "few.npz", x_mm=x)
    with pytest.raises(ValueError, match=r"no array\(s\) \['y_mm', 'height'\]"):
        load_protrusion_map(tmp_path / "few.npz")
    _write_csv(tmp_path / "holes.csv", x, y, h)
    lines = (tmp_path / "holes.csv").read_text().splitlines()
    (tmp_path / "holes.csv").write_text("\n".join(lines[:-2]) + "\n")
    with pytest.raises(ValueError, match="2 of 21 x 17 nodes missing"):
        load_protrusion_map(tmp_path / "holes.csv")
    with pytest.raises(ValueError, match="not '.txt'"):
        (tmp_path / "m.txt").write_text("")
        load_protrusion_map(tmp_path / "m.txt")
    with pytest.raises(FileNotFoundError):
        load_protrusion_map(tmp_path / "none.csv")
    # a map beside the transducer, not over it
    far = ProtrusionMap(np.array([0.1e-3, 0.2e-3]), y[:2], np.ones((2, 2)))
    with pytest.raises(ValueError, match="does not cover the transducer"):
        dataclasses.replace(FEMTO, protrusion=far)
    d = FEMTO.to_json_dict()
    d["protrusion"] = {"map": "nan.npz", "center_mm": [1.0, 0.35]}
    (tmp_path / "both.json").write_text(json.dumps(d))
    with pytest.raises(SliderFormatError, match="a map and the analytic bump"):
        load_slider(tmp_path / "both.json")
    d["protrusion"] = {"map": "nan.npz"}
    (tmp_path / "nanmap.json").write_text(json.dumps(d))
    with pytest.raises(SliderFormatError, match="protrusion.map: .*NaN"):
        load_slider(tmp_path / "nanmap.json")
