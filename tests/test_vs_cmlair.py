"""The CML Air comparison harness (benchmarks/vs_cmlair.py): its parsing of CML's output
files, its run.dat edits, the interpolation and the table.  Every test writes its own small
files; none runs CML or reads the shared examples."""

import dataclasses
import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from physics import load_slider
from physics.cml import CMLRun, write_run

_SPEC = importlib.util.spec_from_file_location(
    "vs_cmlair", Path(__file__).resolve().parents[1] / "benchmarks" / "vs_cmlair.py")
V = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(V)

RESULT_OK = """ CML VERSION 4.032   RESULT.DAT
 NUMBER OF DISK RADII:            1

 RADIUS NO. 1   RPM    NO. 1   ALTIT. NO. 1   SENSI. NO. 0

      ERROR       NOMINAL HM(NM)   PITCH(URAD)     ROLL(URAD)
  0.12591978E-04   6.8717950       117.28074      -2.1747707

 H( 0.83, 0.35) H( 0.82, 0.35) H( 0.81, 0.35) H( 0.70, 0.04)
 2.83886        3.34731        3.87237        33.9925

 MIN. HEIGHT =  2.33257     (NM) AT ( 0.840,  0.323)
 POSITIVE FORCE(G):  3.13684
 NEGATIVE FORCE(G): -2.33684
 CONTACT  FORCE(G):  0.00000
 VAN DER WALLS FORCE(G): -.962196E-02
 X-SHEAR  FORCE(G): 0.729307E-01
 Y-SHEAR  FORCE(G): -.691945E-02
 X-CENTER OF POSITIVE FORCE(mm): 0.496305
 REMAINING POINTS OF INTEREST:            2
 POI Height( 0.850 ,0.350 ) :  1510.52
 POI Height( 0.845 ,0.410 ) :  10.7766

 STIFFNESS MATRIX
        LOAD(G)   0.403746E+00   0.131321E+00  -0.243717E-02
 P-TORQUE(uN-M)   0.114452E+01   0.433348E+00  -0.604952E-02
 R-TORQUE(uN-M)  -0.161892E-01  -0.695512E-02   0.205111E-01
                    HEIGHT(NM)    PITCH(uRAD)     ROLL(uRAD)
"""

RESULT_FAILED = """ RADIUS NO. 1   RPM    NO. 1   ALTIT. NO. 0   SENSI. NO. 0

      ERROR       NOMINAL HM(NM)   PITCH(URAD)     ROLL(URAD)
  -1.0000000       10.574875       51.856971     -0.75484389E-02

 H( 0.84, 0.35) H( 0.85, 0.35) H( 0.85, 0.29) H( 0.85, 0.41)
-.100000E+10   -.100000E+10   -.100000E+10   -.100000E+10

 MIN. HEIGHT =  10.8334     (NM) AT ( 0.845,  0.250)
"""


def test_fortran_numbers():
    assert V.fortran_float("-.691945E-02") == pytest.approx(-0.00691945)
    assert V.fortran_float("1.0D-5") == 1e-5
    assert V.fortran_float("0.25-100") == pytest.approx(0.25e-100)
    assert V.numbers("H( 0.83, 0.35) -.1E+10  7") == [0.83, 0.35, -1e9, 7.0]


def test_parse_converged_result():
    r = V.parse_result(RESULT_OK)
    assert (r["err"], r["hm_nm"], r["pitch_urad"], r["roll_urad"]) == (1.2591978e-05, 6.871795, 117.28074, -2.1747707)
    assert r["poi_h_nm"] == [2.83886, 3.34731, 3.87237, 33.9925, 1510.52, 10.7766]
    assert r["poi_labels_mm"][:4] == [[0.83, 0.35], [0.82, 0.35], [0.81, 0.35], [0.70, 0.04]]
    assert r["poi_labels_mm"][4:] == [[0.85, 0.35], [0.845, 0.41]]
    assert r["hmin_nm"] == 2.33257 and r["hmin_xy_mm"] == [0.84, 0.323]
    assert r["forces_g"] == {"positive": 3.13684, "negative": -2.33684, "contact": 0.0, "van_der_waals": -0.00962196,
                             "shear_x": 0.0729307, "shear_y": -0.00691945}
    assert r["stiffness"][0] == [0.403746, 0.131321, -0.00243717]
    assert r["stiffness"][2][2] == 0.0205111
    assert r["flag_ok"]
    assert V.cml_verdict(r, 0, False, 1e-4) == (True, "converged (err 1.3e-05 < 0.0001)")
    # a converged run without the stiffness block
    r2 = V.parse_result(RESULT_OK.split(" STIFFNESS")[0])
    assert r2["stiffness"] is None and r2["flag_ok"]


def test_failed_runs_are_not_results():
    r = V.parse_result(RESULT_FAILED)
    assert not r["flag_ok"] and r["poi_h_nm"] == [-1e9] * 4
    assert V.cml_verdict(r, 0, False, 1e-4) == (False, "not converged (error flag -1)")
    ok = V.parse_result(RESULT_OK)
    assert V.cml_verdict(ok, 0, False, 1e-5)[0] is False  # err 1.26e-5 is not below emax 1e-5
    assert V.cml_verdict(None, None, True, 1e-4, 600) == (False, "timed out after 600 s")
    log = "At line 496 of file init.f90\nFortran runtime error: Bad real number in item 1 of list input\n"
    assert V.cml_verdict(None, 2, False, 1e-4, log=log) == (
        False, "stopped: Fortran runtime error: Bad real number in item 1 of list input")
    assert V.cml_verdict(ok, 139, False, 1e-4) == (False, "exit status 139")
    assert V.parse_result("no case here\n") is None
    assert V.cml_verdict(None, 0, False, 1e-4) == (False, "no result in result.dat")


def test_output_fields(tmp_path):
    nx, ny, L = 4, 3, 1e-3
    x, y = np.linspace(0, 1, nx), np.linspace(0, 0.8, ny)
    (tmp_path / "x01.dat").write_text("  " + "  ".join(f"{v:.15E}" for v in x) + "\n")
    (tmp_path / "y01.dat").write_text("  " + "  ".join(f"{v:.15E}" for v in y) + "\n")
    p = np.arange(nx * ny, dtype=float).reshape(ny, nx) / 10  # row j = y index
    (tmp_path / "press01.dat").write_text("\n".join("  ".join(f"{v:.15E}" for v in row) for row in p) + "\n")
    # G18.12 fields that touch: a negative x/L-like value fills its field
    h = 1000 + np.arange(nx * ny, dtype=float)
    def g18(v):  # Fortran's G18.12 for a small positive value: 0.dddddddddddd E-xx, 18 characters
        e = math.floor(math.log10(v)) + 1
        return f"0.{round(v / 10**e * 1e12):012d}E{e:+03d}"

    lines = [f"{g18(0.00176470588235)}{g18(yy * L + 1e-9)}{h[j * nx + i]:18.8f}" for j, yy in enumerate(y)
             for i in range(nx)]
    assert len(lines[0]) == 54 and " " not in lines[0][:36]  # the first two fields run together
    (tmp_path / "FHSpacingGrid01.dat").write_text("\n".join(lines) + "\n")
    f = V.read_cml_outputs(tmp_path, L)
    assert f["p_gauge"].shape == (ny, nx) and f["p_gauge"][2, 1] == pytest.approx(0.9)
    assert np.allclose(f["x_m"], x * L) and np.allclose(f["y_m"], y * L)  # y is normalised by L too
    assert f["spacing_nm"].shape == (ny, nx) and f["spacing_nm"][1, 3] == pytest.approx(1007)
    with pytest.raises(ValueError, match="expected 12 lines"):
        V.parse_spacing_grid("\n".join(lines[:-1]), nx, ny)
    ones = np.ones((ny, nx))
    assert V.integrate_gauge(f["x_m"], f["y_m"], ones) == pytest.approx(L * 0.8 * L)


def _run_dat(tmp_path, **changes) -> Path:
    run = dataclasses.replace(CMLRun(), **changes)
    return write_run(run, tmp_path / "run.dat")


@pytest.mark.parametrize("changes", [
    {},
    # long runs/load headers, two grid sections each way, refinement regions, 6 Reynolds values
    {"radii_sort": 0, "suspension_pitch_rad": 0.0, "suspension_roll_rad": 0.0, "use_stiffness": 0,
     "pitch_stiffness_nm_rad": 1e-5, "roll_stiffness_nm_rad": 1e-5, "nsx": 2, "xnt_m": (5e-4,), "nxt": (100,),
     "dxr": (1.0, 1.2), "nsy": 2, "ynt_m": (3e-4,), "nyt": (60,), "dyr": (1.0, 1.0),
     "x_refinement": ((7e-4, 8e-4, 6.0), (1e-4, 2e-4, 2.0)), "y_refinement": ((3e-4, 4e-4, 5.0),),
     "max_mg_nest": None, "altitudes_m": (0.0, 100.0)},
])
def test_run_dat_edit(tmp_path, changes):
    src = _run_dat(tmp_path, **changes)
    text = src.read_text(encoding="latin-1")
    lines = text.split("\n")
    k = next(i for i, ln in enumerate(lines) if "Sensitivities" in ln)
    lines[k:k] = ["****SBL_params****", "  g_lube_thick(m)  size", "  1.0E-009   122"]
    text = "\n".join(lines)
    new, notes = V.edit_run_text(text, nx=401, ny=385, akmax=1e-8, emax=5e-4, idisc=0)
    assert notes == ["dropped 1 SBL_params section(s)", "nx 257 -> 401", "ny 257 -> 385", "idisc 2 -> 0",
                     "akmax 1e-07 -> 1.0000E-08", "emax 0.0001 -> 5.0000E-04"]
    edited = tmp_path / "edited.dat"
    edited.write_text(new, encoding="latin-1")
    V.check_run_edit(src, edited, {"nx": 401, "ny": 385, "akmax": 1e-8, "emax": 5e-4, "idisc": 0})
    # the check catches an edit that moved something else
    with pytest.raises(AssertionError, match="nx"):
        V.check_run_edit(src, edited, {"ny": 385, "akmax": 1e-8, "emax": 5e-4, "idisc": 0})
    # a value already at the asked one is not rewritten
    same, notes = V.edit_run_text(src.read_text(encoding="latin-1"), nx=257, akmax=1e-7)
    assert notes == [] and same == src.read_text(encoding="latin-1")


def test_grids():
    assert [V.solver_grid(n) for n in (193, 201, 257, 400, 401, 10, 5000)] == [193, 209, 257, 401, 401, 33, 993]
    assert V.cml_grid_list(["example", "257", "401"], 193) == [193, 257, 401]
    assert V.cml_grid_list(["example", "257", "401"], 401) == [257, 401]
    assert V.parse_grids([161, 121, 321, 241]) == [(161, 121), (321, 241)]
    with pytest.raises(ValueError, match="pairs"):
        V.parse_grids([161, 121, 321])


def test_interpolation_onto_cml_grid():
    xs, ys = np.array([0.0, 0.1, 0.5, 1.0]), np.array([0.0, 0.3, 0.7])
    f = 2 * xs[:, None] + 3 * ys[None, :]  # (nx, ny), the project's layout
    xd = np.array([0.0, 0.25, 0.75, 1.0 + 1e-12])
    yd = np.array([-1e-12, 0.2, 0.5, 0.6, 0.7])
    g = V.interpolate_to(xs, ys, f, xd, yd)
    assert g.shape == (5, 4)  # (ny, nx), CML's layout
    want = 2 * np.clip(xd, 0, 1)[None, :] + 3 * np.clip(yd, 0, 0.7)[:, None]
    assert np.allclose(g, want)
    d = np.zeros((5, 4))
    d[3, 1] = -2.0
    s = V.diff_stats(d, xd * 1e-3, yd * 1e-3)
    assert s["max_abs"] == 2.0 and s["at_mm"] == pytest.approx([0.25, 0.6])
    assert s["rms"] == pytest.approx(math.sqrt(4 / 20))


def test_stiffness_in_cml_units():
    L, W = 1e-3, 0.5e-3
    K = np.array([[1e6, 2e6, 3e6], [4e6, 5e6, 6e6], [7e6, 8e6, 9e6]])  # N/m, project convention
    M = np.array(V.stiffness_cml_units(K, L, W))
    g = V.CML_G * 1e-3
    assert M[0, 0] == pytest.approx(1e6 * 1e-9 / g)  # g per nm
    assert M[0, 1] == pytest.approx(-2e6 * L * 1e-6 / g)  # g per µrad, sign: load toward the disk
    assert M[1, 0] == pytest.approx(-4e6 * L * 1e6 * 1e-9)  # µN m per nm
    assert M[1, 1] == pytest.approx(5e6 * L * L)  # µN m per µrad
    assert M[2, 1] == pytest.approx(8e6 * W * L)
    assert M[2, 2] == pytest.approx(9e6 * W * W)


def test_poi_heights():
    s = load_slider("femto-public")  # the built-in slider; pad (0, 0) on the ABS at (0.835, 0.35) mm
    h = V.poi_heights(s, 10.0, 50.0, 2.0, [(0.835e-3, 0.35e-3), (0.8e-3, 0.6e-3), (0.85e-3, 0.35e-3)])
    assert h[0] == pytest.approx(10.0 + 50e-6 * 0.015e-3 * 1e9)
    assert h[1] == pytest.approx(10.0 + 50e-6 * 0.05e-3 * 1e9 - 2e-6 * 0.25e-3 * 1e9 + 1500.0)
    assert h[2] == pytest.approx(1510.0)  # the trailing edge lies in the base recess


def _cml_run(n, ok, hm=10.0, pitch=50.0, roll=0.5, pois=(11.0, 12.0), status=None):
    res = {"err": 1e-5 if ok else -1.0, "hm_nm": hm, "pitch_urad": pitch, "roll_urad": roll, "poi_h_nm": list(pois),
           "hmin_nm": 9.5, "stiffness": [[0.4, 0.1, 0.0], [1.0, 0.4, 0.0], [0.0, 0.0, 0.02]], "forces_g": {}}
    return {"code": "cml", "grid": [n, n], "converged": ok, "status": status or ("converged" if ok else "timed out"),
            "result": res, "wall_s": 40.0, "cpu_s": 36.0, "qn_iterations": 8}


def test_table_formatting():
    proj_ok = {"code": "project", "grid": [161, 121], "nodes": [163, 121], "converged": True, "message": "",
               "h_te_nm": 10.3, "pitch_urad": 49.5, "roll_urad": 0.25, "poi_h_nm": [11.33, 12.0],
               "min_spacing_nm": 9.4, "wall_s": 2.0, "cpu_s": 1.8, "iterations": 9, "factorizations": 8,
               "stiffness_cml_units": [[0.44, 0.1, 0.0], [1.0, 0.4, 0.0], [0.0, 0.0, 0.01]]}
    proj_bad = dict(proj_ok, grid=[321, 241], nodes=None, converged=False, message="crashed into the disk",
                    h_te_nm=99.0, poi_h_nm=None, stiffness_cml_units=None)
    entry = {"name": "demo", "notes": [], "pois_mm": [[0.8, 0.35], [0.85, 0.35]], "poi_in_recess": [False, True],
             "cml": [_cml_run(257, True), _cml_run(401, False)], "project": [proj_ok, proj_bad],
             "timing": [{"cml_grid": 257, "project_grid": [161, 121], "cml_wall_s": [40.0, 44.0, 50.0],
                         "cml_cpu_s": [36.0, 37.0, 38.0], "project_wall_s": [2.0, 2.2, 2.4],
                         "project_cpu_s": [1.8, 1.9, 2.0]}]}
    assert V.reference_cml(entry["cml"]) is entry["cml"][0]  # the finest *converged* run
    t = V.slider_table(entry)
    rows = {r.split(" | ")[0].lstrip("| "): r for r in t.split("\n")}
    assert "CML 257² **(ref.)**" in rows["quantity"] and "project 161×121 (163×121 nodes)" in rows["quantity"]
    assert "timed out" in rows["status"] and "**NOT converged**: crashed into the disk" in rows["status"]
    h = rows["h at TE centre (nm)"].split(" | ")
    assert h[1] == "10.000" and h[2] == "–" and h[3] == "10.300 (+0.300 nm / +3.0 %)" and h[4].startswith("–")
    assert "99.0" not in t  # a non-converged run shows no numbers
    assert "49.50 (-0.50 µrad)" in rows["pitch (µrad)"]
    assert "FH at POI 2 (0.85, 0.35) mm (in a recess) (nm)" in rows
    assert "11.330 (+0.330 nm / +3.0 %)" in rows["FH at POI 1 (0.8, 0.35) mm (nm)"]
    st = V.stiffness_table(entry)
    assert "| load (g) / height (nm) | 0.4 | 0.44 (+10 %) | – |" in st
    (row,) = V.timing_rows(entry)
    assert row[3] == "3" and row[4] == "44.0 / 37.0" and row[6] == "20.0×" and row[7] == f"{37 / 1.9:.1f}×"
    md = V.markdown({"generated": "today", "cml_version": "4.032", "order": ["demo"], "sliders": {"demo": entry}})
    assert md.startswith("# The project's solver against CML Air") and "## Timing" in md and "| demo |" in md
    # no converged CML run: values but no differences
    entry2 = dict(entry, cml=[_cml_run(257, False)])
    assert V.reference_cml(entry2["cml"]) is None and V.stiffness_table(entry2) is None
    assert "| h at TE centre (nm) | – | 10.300 | –" in V.slider_table(entry2)
