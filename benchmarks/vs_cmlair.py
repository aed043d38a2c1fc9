"""Agree with CML Air on real sliders (issue 14): rerun the comparison, print the table.

    CML_AIR_BIN=/path/to/quick4 python benchmarks/vs_cmlair.py --examples /path/to/cml-examples
    python benchmarks/vs_cmlair.py --no-cml     # project side only, CML results from the last JSON

CML Air (the Quick4 static solver, a binary the user builds from CML's public source) is
given with ``--cml-bin`` or ``CML_AIR_BIN``; the example sliders (folders of rail.dat and
run.dat: tfc3, flying-td-model1, femto-public) with ``--examples`` or ``HDI_CML_EXAMPLES``.
For each slider the script

1. copies rail.dat and run.dat into a temporary work folder per CML grid, rewriting only
   the run.dat fields it must (the grid size ``nx ny``, and where asked the tolerances
   ``akmax`` / ``emax``; flying-td's ``SBL_params`` section, which only a modified CML
   solver reads, is dropped: the "noSBL" variant), checks the rewrite with the project's
   own run.dat reader (every other field unchanged), and runs CML there under a timeout;
2. reads CML's result.dat (attitude, points of interest, minimum height, forces, the
   stiffness matrix when ``istiff`` = 1), its grid (x01.dat, y01.dat: x/L, y/L), pressure
   (press01.dat: (p - p0)/p0, ny rows by nx columns) and spacing (FHSpacingGrid01.dat);
3. flies the same files with the project (``physics.load_slider(rail, run=run)``,
   ``physics.solve_equilibrium`` from a cold start) at each ``--grid``;
4. compares: h at the trailing-edge centre (CML's "nominal HM"), pitch, roll, the flying
   height at every point of interest (h_TE + pitch (L - x) - roll (y - W/2) + depth, the
   arithmetic of CML's POIs), the minimum spacing, the stiffness (CML's units and signs),
   and the pressure fields: the project's interpolated onto CML's grid, at each code's own
   equilibrium and with the project re-solved at CML's attitude (which separates the
   Reynolds solutions from the equilibrium search); the spacing at CML's attitude checks
   the imported geometry node by node;
5. times both codes: cold equilibrium, wall and CPU seconds, ``--repeats`` alternating
   CML / project pairs at the first grid of each (the other grids once);
6. writes ``comparison.md`` (tables), ``comparison.json`` and ``<slider>-pressure.png``
   (maps on CML's grid, in units of p_a) into ``--out`` (default docs/cmlair), plus CML's
   reference pressure and spacing fields (fields/*.npz) so that ``--no-cml`` can
   regenerate everything without the binary (the fields stay local, not committed: they
   rasterize the example sliders' geometry, whose files are not the project's; without
   them ``--no-cml`` rewrites the tables and skips the maps).

Honest failures: a CML run that times out, stops with an error or does not converge (its
error flag -1, or err >= emax) is reported as such, never with its last iterate as a
result; the project's ``eq.converged`` likewise.  Differences are taken against the
reference CML run: the finest CML grid that converged.

Running a subset of sliders (``--sliders``) keeps the other sliders' entries of an existing
comparison.json, so the expensive cases can be run one at a time.
"""

from __future__ import annotations

import os

# one thread each: CML is single-threaded, and the machine may be shared (set before numpy)
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import datetime  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import re  # noqa: E402
import resource  # noqa: E402
import shutil  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

SLIDERS = {"tfc3": "tfc3", "flying-td": "flying-td-model1", "femto-public": "femto-public"}
# run.dat edits the comparison needs, per slider, with the reason (printed into the doc)
SLIDER_EDITS = {
    "femto-public": ({"akmax": 1e-7}, "akmax 1e-5 -> 1e-7: with the shipped 1e-5 CML does not converge "
                                      "at emax 1e-4 (50 quasi-Newton iterations in both rounds, error flag -1)"),
}
SBL_NOTE = ("noSBL variant: the 3 SBL_params lines (lubricant/air-molecule parameters of the modified "
            "'flying-td' solver) are dropped; the standard CML solver stops with a read error on them, "
            "and the project's reader drops them too")
CML_G = 9.81  # CML's gravity (m/s^2) for its gram-force outputs
P0_FALLBACK_PA = 101325.0
FIELD_DIR = "fields"


# ---------------------------------------------------------------------------------------
# Fortran numbers

_NUM = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[EeDd][-+]?\d+|[-+]\d{3})?")


def fortran_float(token: str) -> float:
    """One Fortran-written real: ``1.0E-05``, ``-.69E-02``, ``1.0D-5``, ``0.1-100`` (the E
    dropped for a three-digit exponent)."""
    t = token.strip().replace("D", "E").replace("d", "e")
    m = re.fullmatch(r"([-+]?(?:\d+\.?\d*|\.\d+))([-+]\d{3})", t)
    if m:
        t = f"{m.group(1)}e{m.group(2)}"
    return float(t)


def numbers(text: str) -> list[float]:
    """Every number in a line of free text, in order."""
    return [fortran_float(t) for t in _NUM.findall(text)]


def read_numbers(path) -> np.ndarray:
    """All whitespace-separated numbers of a Fortran output file, in order."""
    text = Path(path).read_text(encoding="latin-1")
    return np.array([fortran_float(t) for t in text.split()], float)


# ---------------------------------------------------------------------------------------
# CML output files


def parse_result(text: str) -> dict | None:
    """The first case (SENSI. NO. 0) of a CML ``result.dat``; None when it holds none.

    Returns err, hm_nm, pitch_urad, roll_urad, poi_h_nm (the first 4 under the H(x, y)
    labels, then the REMAINING POINTS OF INTEREST), poi_labels_mm (as printed: rounded),
    hmin_nm, hmin_xy_mm, forces_g, stiffness (3x3, rows load g / P-torque / R-torque µN m,
    columns per nm / µrad / µrad; None without it) and ``flag_ok`` (the error flag is not
    -1 and no POI holds the -1e9 of a failed run)."""
    lines = text.replace("\r", "").split("\n")
    starts = [k for k, ln in enumerate(lines) if "RADIUS NO." in ln]
    start = next((k for k in starts if re.search(r"SENSI\.\s*NO\.\s*0\b", lines[k])), starts[0] if starts else None)
    if start is None:
        return None
    end = next((k for k in starts if k > start), len(lines))
    block = lines[start:end]
    out = {"case_header": block[0].strip(), "poi_h_nm": [], "poi_labels_mm": [], "forces_g": {},
           "stiffness": None}
    for k, ln in enumerate(block):
        if "NOMINAL HM" in ln:
            v = numbers(block[k + 1])
            out["err"], out["hm_nm"], out["pitch_urad"], out["roll_urad"] = v[:4]
            for j in range(k + 2, min(k + 5, len(block))):
                if "H(" in block[j]:
                    out["poi_labels_mm"] = [[float(a), float(b)] for a, b in
                                            re.findall(r"H\(\s*([-\d.]+)\s*,\s*([-\d.]+)\s*\)", block[j])]
                    out["poi_h_nm"] = numbers(block[j + 1])[:len(out["poi_labels_mm"])]
                    break
            break
    else:
        return None
    force_tags = {"POSITIVE FORCE(G)": "positive", "NEGATIVE FORCE(G)": "negative", "CONTACT  FORCE(G)": "contact",
                  "VAN DER WALLS FORCE(G)": "van_der_waals", "X-SHEAR  FORCE(G)": "shear_x",
                  "Y-SHEAR  FORCE(G)": "shear_y"}
    for k, ln in enumerate(block):
        m = re.search(r"MIN\. HEIGHT =\s*(\S+)\s*\(NM\) AT \(\s*([-\d.]+)\s*,\s*([-\d.]+)\s*\)", ln)
        if m:
            out["hmin_nm"] = fortran_float(m.group(1))
            out["hmin_xy_mm"] = [float(m.group(2)), float(m.group(3))]
        for tag, key in force_tags.items():
            if ln.strip().startswith(tag):
                out["forces_g"][key] = numbers(ln.split(":", 1)[1])[0]
        m = re.search(r"POI Height\(\s*([-\d.]+)\s*,\s*([-\d.]+)\s*\)\s*:\s*(\S+)", ln)
        if m:
            out["poi_labels_mm"].append([float(m.group(1)), float(m.group(2))])
            out["poi_h_nm"].append(fortran_float(m.group(3)))
        if "STIFFNESS MATRIX" in ln:
            rows = []
            for row in block[k + 1:k + 4]:
                label, _, rest = row.partition(")")
                rows.append(numbers(rest)[-3:])
            if len(rows) == 3 and all(len(r) == 3 for r in rows):
                out["stiffness"] = rows
    out["flag_ok"] = out["err"] >= 0 and all(h > -1e8 for h in out["poi_h_nm"])
    return out


def parse_spacing_grid(text: str, nx: int, ny: int) -> np.ndarray:
    """CML's FHSpacingGrid01.dat: nx*ny lines, x fastest, three fixed 18-character fields
    (x/L, y in m, spacing in nm) that may run together.  Returns the spacing, (ny, nx) nm."""
    rows = [ln for ln in text.replace("\r", "").split("\n") if ln.strip()]
    if len(rows) != nx * ny:
        raise ValueError(f"FHSpacingGrid: expected {nx * ny} lines ({nx} x {ny}), got {len(rows)}")
    h = np.array([fortran_float(ln[36:54]) for ln in rows])
    return h.reshape(ny, nx)


def cml_verdict(result: dict | None, returncode: int | None, timed_out: bool, emax: float,
                timeout_s: float | None = None, log: str = "") -> tuple[bool, str]:
    """(converged, status text) of one CML run: converged only with exit status 0, a
    result whose error flag is set (err >= 0, POIs not -1e9) and err < emax."""
    if timed_out:
        return False, f"timed out after {timeout_s:g} s" if timeout_s else "timed out"
    m = re.search(r"Fortran runtime error:[^\n]*", log)
    if m:
        return False, f"stopped: {m.group(0).strip()}"
    if returncode not in (0, None):
        return False, f"exit status {returncode}"
    if result is None:
        return False, "no result in result.dat"
    if not result["flag_ok"]:
        return False, "not converged (error flag -1)"
    if not result["err"] < emax:
        return False, f"not converged (err {result['err']:.3g} >= emax {emax:g})"
    return True, f"converged (err {result['err']:.2g} < {emax:g})"


def read_cml_outputs(folder, length_m: float) -> dict:
    """Grid (m), pressure (p - p0)/p0 and spacing (nm), both (ny, nx), of a CML run folder."""
    folder = Path(folder)
    xs = read_numbers(folder / "x01.dat") * length_m
    ys = read_numbers(folder / "y01.dat") * length_m  # y.dat is normalised by L too
    p = read_numbers(folder / "press01.dat")
    if p.size != xs.size * ys.size:
        raise ValueError(f"press01.dat holds {p.size} values, expected {ys.size} x {xs.size}")
    out = {"x_m": xs, "y_m": ys, "p_gauge": p.reshape(ys.size, xs.size)}
    sp = folder / "FHSpacingGrid01.dat"
    if sp.exists():
        out["spacing_nm"] = parse_spacing_grid(sp.read_text(encoding="latin-1"), xs.size, ys.size)
    return out


def integrate_gauge(x_m: np.ndarray, y_m: np.ndarray, gauge: np.ndarray) -> float:
    """Trapezoid integral over the (ny, nx) field, in (field units) m^2."""
    return float(np.trapezoid(np.trapezoid(gauge, x_m, axis=1), y_m))


# ---------------------------------------------------------------------------------------
# run.dat edits (positional, as CML reads the file)

_SPLIT = re.compile(r"[ \t]*,[ \t]*|[ \t]+")


def _tokens(line: str) -> list[str]:
    s = line.strip(" \t\r\n")
    return [t for t in _SPLIT.split(s) if t] if s else []


class _Walk:
    """Positions of list-directed values in run.dat lines (enough of Quick4's reads to
    reach the Reynolds equation line)."""

    def __init__(self, lines: list[str]):
        self.lines, self.i = lines, 0

    def skip(self, n: int = 1):
        self.i += n

    def words(self) -> int:
        if self.i >= len(self.lines):
            raise ValueError(f"run.dat ends at line {self.i}, expected a header line")
        n = sum(1 for w in self.lines[self.i][:250].split(" ") if w.strip("\r"))
        self.i += 1
        return n

    def values(self, n: int) -> list[tuple[int, int]]:
        """(line index, token index) of the next ``n`` values; reading 0 consumes a line."""
        if n <= 0:
            self.i += 1
            return []
        out = []
        while len(out) < n:
            if self.i >= len(self.lines):
                raise ValueError(f"run.dat ends at line {self.i}, expected {n} values")
            toks = _tokens(self.lines[self.i])
            if any("*" in t for t in toks):
                raise ValueError(f"run.dat line {self.i + 1}: r*value repeats are not supported by this editor")
            out += [(self.i, j) for j in range(min(len(toks), n - len(out)))]
            self.i += 1
        return out

    def ints(self, n: int) -> list[int]:
        return [int(float(_tokens(self.lines[i])[j].replace("d", "e").replace("D", "E")))
                for i, j in self.values(n)]


def drop_sbl_sections(lines: list[str]) -> tuple[list[str], int]:
    """Remove modified-solver ``SBL_params`` sections (banner, names, values). Returns the
    lines and the number of sections removed."""
    out, k, n = [], 0, 0
    while k < len(lines):
        if "sbl_params" in lines[k].lower():
            k += 3
            n += 1
            continue
        out.append(lines[k])
        k += 1
    return out, n


def run_dat_positions(lines: list[str]) -> dict[str, tuple[int, int]]:
    """(line, token) of the fields the harness edits: emax, nx, ny and akmax."""
    w = _Walk(lines)
    w.skip(4)
    w.values(5)  # istiff isolv ioldgrid iadpt isave
    w.skip(2)
    w.values(3)  # hm pitch roll
    w.skip(1)
    irad, irpm, ialt = w.ints(4 if w.words() >= 4 else 3)[:3]
    w.skip()
    w.values(irad)
    w.skip()
    w.values(irad)
    w.skip()
    w.values(irpm)
    w.skip()
    if ialt >= 1:
        w.values(ialt)
    else:
        w.skip()
    w.skip(2)
    w.values(3)  # p0 al vis
    w.skip()
    long_load = w.words() >= 4
    w.values(6 if long_load else 3)
    w.skip()
    torque = w.values(5 if long_load else 3)
    w.skip(2)
    grid = w.values(2)
    w.skip()
    nsx, nsy, _ = w.ints(3)
    for ns in (nsx, nsy):
        if ns > 1:
            w.skip()
            w.values(ns - 1)
            w.skip()
            w.values(ns - 1)
        else:
            w.skip(4)
        w.skip()
        w.values(ns)
    w.skip(2)
    w.values(4)
    w.skip()
    w.values(3)
    for _ in range(2):  # mesh refinement x, y
        w.skip(2)
        (n,) = w.ints(1)
        w.skip()
        for _ in range(n):
            w.values(3)
    w.skip()
    nw = w.words()
    rey = w.values(5 if nw < 6 else (6 if nw < 7 else 7))
    return {"emax": torque[2], "nx": grid[0], "ny": grid[1], "idisc": rey[0], "akmax": rey[2]}


def edit_run_text(text: str, nx: int | None = None, ny: int | None = None, akmax: float | None = None,
                  emax: float | None = None, idisc: int | None = None,
                  drop_sbl: bool = True) -> tuple[str, list[str]]:
    """run.dat text with the grid size, tolerances and convection scheme replaced (the rest
    untouched) and SBL_params sections dropped.  Returns (text, notes on what changed)."""
    nl = "\r\n" if "\r\n" in text else "\n"
    lines = text.replace("\r\n", "\n").split("\n")
    notes = []
    if drop_sbl:
        lines, n = drop_sbl_sections(lines)
        if n:
            notes.append(f"dropped {n} SBL_params section(s)")
    pos = run_dat_positions(lines)
    for key, value in (("nx", nx), ("ny", ny), ("idisc", idisc), ("akmax", akmax), ("emax", emax)):
        if value is None:
            continue
        i, j = pos[key]
        toks = _tokens(lines[i])
        if fortran_float(toks[j]) == value:
            continue
        new = str(int(value)) if key in ("nx", "ny", "idisc") else f"{float(value):.4E}"
        notes.append(f"{key} {toks[j]} -> {new}")
        toks[j] = new
        lines[i] = " " + "   ".join(toks)
    return nl.join(lines), notes


def check_run_edit(original: Path, edited: Path, expect: dict) -> None:
    """The project's reader sees the edited run.dat as the original but for ``expect``
    (and the dropped extra sections).  Raises AssertionError otherwise."""
    from physics.cml import read_run

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a, b = read_run(original), read_run(edited)
    skip = {"path", "extra_sections", "messages", *expect}
    bad = [f.name for f in dataclasses.fields(a) if f.name not in skip and getattr(a, f.name) != getattr(b, f.name)]
    bad += [k for k, v in expect.items() if getattr(b, k) != v]
    if bad or b.extra_sections:
        raise AssertionError(f"run.dat edit changed {bad or 'extra sections'} ({edited})")


def solver_grid(n: int) -> int:
    """CML's rounding of nx, ny: 16k + 1 within [33, 993]."""
    return max(min(int((n + 7) / 16) * 16 + 1, 993), 33)


# ---------------------------------------------------------------------------------------
# running the codes


def _unlimited_stack():  # CML keeps (nx, ny) automatic arrays on the stack
    try:
        soft, hard = resource.getrlimit(resource.RLIMIT_STACK)
        resource.setrlimit(resource.RLIMIT_STACK, (hard, hard))
    except (ValueError, OSError):
        pass


def run_cml(binary: Path, rail: Path, run_text: str, work: Path, timeout_s: float) -> dict:
    """Run CML in ``work`` (rail.dat copied, run.dat written); wall and CPU seconds."""
    work.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(rail, work / "rail.dat")
    (work / "run.dat").write_bytes(run_text.encode("latin-1"))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    timed_out, rc = False, None
    try:
        proc = subprocess.run([str(binary)], cwd=work, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              stdin=subprocess.DEVNULL, timeout=timeout_s, preexec_fn=_unlimited_stack)
        rc, log = proc.returncode, proc.stdout
    except subprocess.TimeoutExpired as exc:
        timed_out, log = True, exc.stdout or b""
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    log = log.decode("latin-1", "replace")
    (work / "stdout.txt").write_text(log, encoding="latin-1", errors="replace")
    return {"returncode": rc, "timed_out": timed_out, "wall_s": wall,
            "cpu_s": (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime),
            "qn_iterations": len(re.findall(r"^\s*Iteration\s+\d+", log, re.M)), "log": log}


def cml_case(binary, rail: Path, run_text: str, work: Path, timeout_s: float, emax: float,
             length_m: float) -> tuple[dict, dict | None]:
    """One CML run: (record for the JSON, fields or None)."""
    r = run_cml(binary, rail, run_text, work, timeout_s)
    res_path = work / "result.dat"
    result = None
    if res_path.exists() and not r["timed_out"]:
        result = parse_result(res_path.read_text(encoding="latin-1"))
    ok, status = cml_verdict(result, r["returncode"], r["timed_out"], emax, timeout_s, r["log"])
    rec = {k: v for k, v in r.items() if k != "log"}
    rec.update(converged=ok, status=status, result=result, version=_cml_version(work))
    fields = None
    if ok:
        fields = read_cml_outputs(work, length_m)
        rec["press01_integral_m2"] = integrate_gauge(fields["x_m"], fields["y_m"], fields["p_gauge"])
    return rec, fields


def _cml_version(work: Path) -> str | None:
    p = work / "result.dat"
    if not p.exists():
        return None
    m = re.search(r"CML VERSION\s+(\S+)", p.read_text(encoding="latin-1"))
    return m.group(1) if m else None


def project_case(rail: Path, run: Path, nx: int, ny: int, shear: str = "ambient"):
    """Cold equilibrium with the project: (record, equilibrium, slider, CMLWarning texts).
    ``shear``: the mean free path of the Couette shear (``Conditions.shear_mean_free_path``;
    "ambient" is CML's form)."""
    import dataclasses

    import physics

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        t0, c0 = time.perf_counter(), time.process_time()
        slider = physics.load_slider(rail, run=run)
        slider = slider.replace(conditions=dataclasses.replace(slider.conditions, shear_mean_free_path=shear))
        eq = physics.solve_equilibrium(slider, grid=physics.GridSettings(nx=nx, ny=ny))
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    shape = eq.pressure.p_pa.shape if eq.converged else None
    rec = {"grid": [nx, ny], "nodes": list(shape) if shape else None, "converged": bool(eq.converged),
           "message": eq.message, "iterations": eq.iterations, "factorizations": eq.factorizations,
           "wall_s": wall, "cpu_s": cpu, "h_te_nm": eq.h_te_nm, "pitch_urad": eq.pitch_urad,
           "roll_urad": eq.roll_urad, "min_spacing_nm": eq.min_spacing_nm,
           "fh_transducer_nm": eq.fh_transducer_nm, "forces_n": {k: float(v) for k, v in eq.forces.items()}}
    notes = sorted({str(w.message).split(": ", 1)[-1] for w in caught})
    return rec, eq, slider, notes


def poi_heights(slider, h_te_nm: float, pitch_urad: float, roll_urad: float, pois_m) -> list[float]:
    """Spacing (nm) at the points of interest (:func:`physics.cml.poi_heights_nm`)."""
    from physics.cml import poi_heights_nm

    return poi_heights_nm(slider, h_te_nm, pitch_urad, roll_urad, pois_m)


def stiffness_cml_units(K: np.ndarray, length_m: float, width_m: float) -> list[list[float]]:
    """The project's stiffness K (N/m: -d(F, T_pitch/L, T_roll/B)/d(z, L pitch, B roll), F
    the air force away from the disk, z the spacing at the pivot, torques in the sense that
    raises pitch / roll) as CML prints it: entry (i, j) = d(load, P-torque, R-torque)/d(Z,
    P, R), the load (g, toward the disk) or torque (µN m) that holds displacement j, Z a
    displacement toward the disk (nm), pitch and roll (µrad) about the pivot.  Load and Z
    both point at the disk, so the entries that mix the load row or the Z column with an
    angle change sign; the diagonal keeps it."""
    rows = np.array([1 / (CML_G * 1e-3), length_m * 1e6, width_m * 1e6])
    cols = np.array([1e-9, length_m * 1e-6, width_m * 1e-6])
    sign = np.array([-1.0, 1.0, 1.0])
    return (np.outer(sign, sign) * rows[:, None] * np.asarray(K, float) * cols[None, :]).tolist()


# ---------------------------------------------------------------------------------------
# fields


def interpolate_to(x_src, y_src, f_src, x_dst, y_dst) -> np.ndarray:
    """Bilinear interpolation of ``f_src`` (len(x_src), len(y_src)) on a tensor grid onto
    the tensor grid (x_dst, y_dst); returns (len(y_dst), len(x_dst)), CML's layout.  Points a
    rounding error outside the source grid are clamped onto it."""
    from scipy.interpolate import RegularGridInterpolator

    x_src, y_src = np.asarray(x_src, float), np.asarray(y_src, float)
    xd = np.clip(np.asarray(x_dst, float), x_src[0], x_src[-1])
    yd = np.clip(np.asarray(y_dst, float), y_src[0], y_src[-1])
    f = RegularGridInterpolator((x_src, y_src), np.asarray(f_src, float), method="linear")
    X, Y = np.meshgrid(xd, yd, indexing="xy")  # (ny, nx)
    return f(np.stack([X.ravel(), Y.ravel()], axis=1)).reshape(Y.shape)


def diff_stats(d: np.ndarray, x_m, y_m) -> dict:
    """max |d|, its place (mm) and the rms of a (ny, nx) field on CML's grid."""
    a = np.abs(d)
    j, i = np.unravel_index(int(np.nanargmax(a)), a.shape)
    return {"max_abs": float(a[j, i]), "at_mm": [float(x_m[i] * 1e3), float(y_m[j] * 1e3)],
            "rms": float(np.sqrt(np.nanmean(d**2))), "p99": float(np.nanpercentile(a, 99))}


def common_attitude(slider, nx: int, ny: int, ref: dict):
    """The project's pressure at CML's attitude: (PressureResult, imbalance record)."""
    import physics

    r = ref["result"]
    pr = physics.solve_pressure(slider, r["hm_nm"], r["pitch_urad"], r["roll_urad"],
                                grid=physics.GridSettings(nx=nx, ny=ny))
    c = slider.conditions
    T = slider.thickness_m
    pitch = pr.pitch_torque_n_m - T * pr.shear_n[0] + c.pitch_static_torque_n_m
    roll = pr.roll_torque_n_m - T * pr.shear_n[1] + c.roll_static_torque_n_m
    imb = {"converged": bool(pr.converged), "lift_minus_load_pct": 100 * (pr.lift_n - c.load_n) / c.load_n,
           "net_pitch_torque_unm": pitch * 1e6, "net_roll_torque_unm": roll * 1e6,
           "shear_x_g": pr.shear_n[0] / (CML_G * 1e-3)}
    return pr, imb


# ---------------------------------------------------------------------------------------
# comparison and formatting


def reference_cml(cml_runs: list[dict]) -> dict | None:
    """The finest converged CML run (None if none converged)."""
    ok = [r for r in cml_runs if r.get("converged")]
    return max(ok, key=lambda r: r["grid"][0] * r["grid"][1]) if ok else None


def fmt_height_diff(value: float, ref: float) -> str:
    d = value - ref
    pct = 100 * d / ref if ref else math.nan
    return f"{d:+.3f} nm / {pct:+.1f} %"


def fmt_angle_diff(value: float, ref: float) -> str:
    return f"{value - ref:+.2f} µrad"


def _cell(value, ref, kind: str, digits: int) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    text = f"{value:.{digits}f}"
    if ref is None:
        return text
    return f"{text} ({fmt_height_diff(value, ref) if kind == 'h' else fmt_angle_diff(value, ref)})"


def run_label(run: dict) -> str:
    if run["code"] == "cml":
        return f"CML {run['grid'][0]}²"
    n = run.get("nodes") or run["grid"]
    return f"project {run['grid'][0]}×{run['grid'][1]}" + (f" ({n[0]}×{n[1]} nodes)" if n != run["grid"] else "")


def run_values(run: dict) -> dict | None:
    """Attitude and heights of a converged run in one form for both codes (None otherwise)."""
    if not run.get("converged"):
        return None
    if run["code"] == "cml":
        r = run["result"]
        return {"h_te": r["hm_nm"], "pitch": r["pitch_urad"], "roll": r["roll_urad"], "pois": r["poi_h_nm"],
                "min": r.get("hmin_nm")}
    return {"h_te": run["h_te_nm"], "pitch": run["pitch_urad"], "roll": run["roll_urad"], "pois": run["poi_h_nm"],
            "min": run["min_spacing_nm"]}


def slider_table(entry: dict) -> str:
    """Markdown table for one slider: quantities down, runs across; every run but the
    reference CML run shows its difference from it."""
    runs = entry["cml"] + entry["project"]
    ref = reference_cml(entry["cml"])
    refv = run_values(ref) if ref else None
    pois = entry["pois_mm"]
    head = ["quantity"] + [run_label(r) + (" **(ref.)**" if r is ref else "") for r in runs]
    rows = [head, ["---"] * len(head)]

    def status(r):
        if r["code"] == "cml":
            return r["status"]
        return "converged" if r["converged"] else f"**NOT converged**: {r['message']}"

    rows.append(["status"] + [status(r) for r in runs])
    quantities = [("h at TE centre (nm)", "h_te", "h", 3), ("pitch (µrad)", "pitch", "a", 2),
                  ("roll (µrad)", "roll", "a", 3)]
    for label, key, kind, digits in quantities:
        row = [label]
        for r in runs:
            v = run_values(r)
            row.append(_cell(v[key] if v else None, None if (r is ref or not refv) else refv[key], kind, digits))
        rows.append(row)
    for k, (x, y) in enumerate(pois):
        where = " (in a recess)" if entry["poi_in_recess"][k] else ""
        row = [f"FH at POI {k + 1} ({x:g}, {y:g}) mm{where} (nm)"]
        for r in runs:
            v = run_values(r)
            val = v["pois"][k] if v and k < len(v["pois"]) else None
            rv = refv["pois"][k] if refv and k < len(refv["pois"]) and r is not ref else None
            row.append(_cell(val, rv, "h", 3))
        rows.append(row)
    row = ["min spacing (nm)"]
    for r in runs:
        v = run_values(r)
        row.append(_cell(v["min"] if v else None, None if (r is ref or not refv) else refv["min"], "h", 3))
    rows.append(row)
    rows.append(["wall s / CPU s"] + [f"{r['wall_s']:.1f} / {r['cpu_s']:.1f}" for r in runs])
    rows.append(["iterations"] + [str(r.get("qn_iterations", "")) + " QN" if r["code"] == "cml"
                                  else f"{r['iterations']} Newton / {r['factorizations']} LU" for r in runs])
    return "\n".join("| " + " | ".join(r) + " |" for r in rows)


def stiffness_table(entry: dict) -> str | None:
    ref = reference_cml(entry["cml"])
    if not ref or not ref["result"].get("stiffness"):
        return None
    names = ["load (g)", "P-torque (µN m)", "R-torque (µN m)"]
    cols = ["/ height (nm)", "/ pitch (µrad)", "/ roll (µrad)"]
    lines = ["| entry | " + run_label(ref) + " | " + " | ".join(run_label(p) for p in entry["project"]) + " |",
             "| --- | --- |" + " --- |" * len(entry["project"])]
    C = np.array(ref["result"]["stiffness"])
    for i in range(3):
        for j in range(3):
            cells = []
            for p in entry["project"]:
                if p.get("stiffness_cml_units") is None:
                    cells.append("–")
                    continue
                v = p["stiffness_cml_units"][i][j]
                rel = f" ({100 * (v - C[i, j]) / abs(C[i, j]):+.0f} %)" if C[i, j] else ""
                cells.append(f"{v:.4g}{rel}")
            lines.append(f"| {names[i]} {cols[j]} | {C[i, j]:.4g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def timing_pairs(entry: dict) -> list[dict]:
    """The alternating pair (first grid of each code, ``--repeats`` runs) and, once each,
    the finest converged CML run against the finest converged project run."""
    pairs = [dict(t) for t in entry.get("timing", [])[:1]]
    c = reference_cml(entry["cml"])
    done = [p for p in entry["project"] if p.get("converged")]
    if c is not None and done:
        p = max(done, key=lambda r: r["grid"][0] * r["grid"][1])
        if not pairs or (c["grid"][0], p["grid"]) != (pairs[0]["cml_grid"], list(pairs[0]["project_grid"])):
            pairs.append({"cml_grid": c["grid"][0], "project_grid": p["grid"], "cml_wall_s": [c["wall_s"]],
                          "cml_cpu_s": [c["cpu_s"]], "project_wall_s": [p["wall_s"]],
                          "project_cpu_s": [p["cpu_s"]], "all_converged": True})
    return pairs


def timing_rows(entry: dict) -> list[list[str]]:
    rows = []
    for t in timing_pairs(entry):
        cw, pw = statistics.median(t["cml_wall_s"]), statistics.median(t["project_wall_s"])
        cc, pc = statistics.median(t["cml_cpu_s"]), statistics.median(t["project_cpu_s"])
        flag = "" if t.get("all_converged", True) else " (not all runs converged)"
        rows.append([entry["name"], f"CML {t['cml_grid']}²", f"project {t['project_grid'][0]}×{t['project_grid'][1]}",
                     f"{len(t['cml_wall_s'])}{flag}", f"{cw:.1f} / {cc:.1f}", f"{pw:.2f} / {pc:.2f}",
                     f"{cw / pw:.1f}×", f"{cc / pc:.1f}×"])
    return rows


def markdown(doc: dict) -> str:
    out = ["# The project's solver against CML Air on real sliders", "",
           f"Generated by `benchmarks/vs_cmlair.py` ({doc['generated']}); CML Air {doc.get('cml_version') or '?'} "
           "(Quick4, the static solver, built by the user from CML's public source). "
           "Regenerate with `CML_AIR_BIN=... python benchmarks/vs_cmlair.py --examples DIR` "
           "(or `--no-cml` to rerun the project's side only against the CML results stored here).", "",
           "Heights in nm, angles in µrad. h at TE centre = the spacing of the ABS reference plane at the "
           "trailing-edge centre (CML's nominal HM); FH at a POI = h_TE + pitch (L - x) - roll (y - W/2) + the "
           "local depth (CML's POI arithmetic). Each run's difference from the reference CML run (the finest CML grid "
           "that converged; **(ref.)**) is given in brackets. A run that did not converge shows its status and no "
           "numbers. Project grids are the requested node counts (lines forced onto recess steps may add a few). "
           "Times: one thread each, cold equilibrium (CML: reading the files, two rounds of quasi-Newton with "
           "grid adaptation, the stiffness where `istiff` = 1, writing its outputs; project: reading the files, "
           "grid, Newton, stiffness).", ""]
    for name in doc["order"]:
        e = doc["sliders"][name]
        out += [f"## {name}", ""]
        for note in e["notes"]:
            out.append(f"- {note}")
        out += ["", slider_table(e), ""]
        st = stiffness_table(e)
        if st:
            out += ["Stiffness (CML's rows and signs; the project's from its Schur complement, converted; "
                    "% = difference from CML):", "", st, ""]
        pd = e.get("pressure")
        if pd:
            out.append(f"Pressure fields on CML's {pd['cml_grid']}² grid, project {pd['project_grid'][0]}×"
                       f"{pd['project_grid'][1]} interpolated onto it, in units of p_a "
                       f"([map]({name}-pressure.png)):")
            out.append("")
            for key, label in (("own", "each code at its own equilibrium"),
                               ("common", "project re-solved at CML's attitude")):
                s = pd.get(key)
                if s:
                    peaks = (f" (peak (p − p_a)/p_a: CML {pd['cml_peak']:.3f}, project "
                             f"{pd.get('project_peak', math.nan):.3f})") if key == "own" else ""
                    out.append(f"- {label}: max |Δp| {s['max_abs']:.3f} at ({s['at_mm'][0]:.3f}, {s['at_mm'][1]:.3f}) "
                               f"mm, 99th percentile {s['p99']:.4f}, rms {s['rms']:.4f}{peaks}")
            imb = pd.get("imbalance")
            if imb:
                out.append(f"- the project at CML's attitude: lift − load {imb['lift_minus_load_pct']:+.2f} % of the "
                           f"load, net pitch torque {imb['net_pitch_torque_unm']:+.4f} µN m, net roll torque "
                           f"{imb['net_roll_torque_unm']:+.4f} µN m (0 at the project's own equilibrium)")
            g = pd.get("geometry")
            if g:
                out.append(f"- geometry check (spacing at CML's attitude on CML's nodes, project − CML): median "
                           f"|Δ| {g['median_abs_nm']:.3g} nm, {g['frac_over_0p5nm'] * 100:.2f} % of nodes off by "
                           f"> 0.5 nm (max {g['max_abs_nm']:.3g} nm at ({g['at_mm'][0]:.3f}, {g['at_mm'][1]:.3f}) "
                           "mm; nodes beside a step fall either way)")
            ld = pd.get("cml_press01_load_g")
            if ld is not None:
                out.append(f"- check: CML's press01.dat integrates to {ld:.4f} g (load {e['load_g']:.4f} g"
                           + (f", van der Waals {e['cml_vdw_g']:+.5f} g" if e.get("cml_vdw_g") else "") + ")")
            out.append("")
    rows = [r for name in doc["order"] for r in timing_rows(doc["sliders"][name])]
    if rows:
        out += ["## Timing", "",
                "Cold equilibrium; runs of a pair alternate CML / project; medians over n. Ratio = CML / project.",
                "", "| slider | CML | project | n | CML wall / CPU s | project wall / CPU s | ratio wall | "
                "ratio CPU |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
        out += ["| " + " | ".join(r) + " |" for r in rows]
        out.append("")
    return "\n".join(out)


# ---------------------------------------------------------------------------------------
# maps


def _rail_outlines(rail_path: Path):
    from physics.cml import read_rail

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rail = read_rail(rail_path)
    return [np.array(r.vertices_m + (r.vertices_m[0],)) * 1e3 for r in rail.rails]


def plot_maps(path: Path, name: str, cml: dict, panels: list[tuple], outlines) -> None:
    """CML's pressure and the difference maps (title, field, unit, fixed colour limit or
    None for the 99.5th percentile of |field|) on CML's grid (mm), rails outlined."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x, y = cml["x_m"] * 1e3, cml["y_m"] * 1e3
    allp = [("CML (p − p_a)/p_a", cml["p_gauge"], None, None)] + panels
    ncol = 2 if len(allp) > 2 else len(allp)
    nrow = -(-len(allp) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(5.6 * ncol, 4.6 * nrow + 0.4), constrained_layout=True,
                             squeeze=False)
    for ax in axes.ravel()[len(allp):]:
        ax.set_visible(False)
    for ax, (title, field, unit, fixed) in zip(axes.ravel(), allp):
        if unit is None:
            im = ax.pcolormesh(x, y, field, shading="nearest", cmap="viridis")
            label = "(p − p_a)/p_a"
        else:
            finite = np.abs(field[np.isfinite(field)])
            lim = fixed or (float(np.percentile(finite, 99.5)) if finite.size else 1.0) or 1.0
            im = ax.pcolormesh(x, y, field, shading="nearest", cmap="RdBu_r", vmin=-lim, vmax=lim)
            j, i = np.unravel_index(int(np.nanargmax(np.abs(field))), field.shape)
            ax.plot(x[i], y[j], "kx", ms=7, mew=1.5)
            label = f"{unit}  (scale ±{lim:.3g}; max |Δ| {finite.max():.3g} at ×)"
        for o in outlines:
            ax.plot(o[:, 0], o[:, 1], color="k", lw=0.4, alpha=0.6)
        ax.set_xlim(x[0], x[-1])
        ax.set_ylim(y[0], y[-1])
        ax.set_aspect("equal")
        ax.set_xlabel("x (mm), air flows +x")
        ax.set_ylabel("y (mm)")
        ax.set_title(title, fontsize=9)
        fig.colorbar(im, ax=ax, shrink=0.8).set_label(label, fontsize=8)
    fig.suptitle(f"{name}: pressure on CML's {len(x)}×{len(y)} grid", fontsize=11)
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ---------------------------------------------------------------------------------------
# driver


def _jsonable(obj):
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return _jsonable(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def parse_grids(values: list[int]) -> list[tuple[int, int]]:
    """``--grid NX NY [NX NY ...]`` as pairs."""
    if not values or len(values) % 2:
        raise ValueError(f"--grid takes pairs NX NY, got {values}")
    return [(int(values[k]), int(values[k + 1])) for k in range(0, len(values), 2)]


def cml_grid_list(specs: list[str], example_n: int) -> list[int]:
    """``--cml-grid`` entries ("example" or N) as CML's rounded sizes, ascending, unique."""
    out = set()
    for s in specs:
        n = example_n if s == "example" else int(s)
        out.add(solver_grid(n))
    return sorted(out)


def compare_slider(name: str, args, previous: dict | None, out_dir: Path, work_root: Path) -> dict:
    import physics  # noqa: F401  (import cost outside the timings)
    from physics.cml import read_rail, read_run

    src = Path(args.examples) / SLIDERS[name] if args.examples else None
    if src is not None and not (src / "rail.dat").exists():
        raise FileNotFoundError(f"{src}: no rail.dat (is --examples the folder holding {SLIDERS[name]}/?)")
    if src is None:
        raise ValueError("the project's side needs the example files too: give --examples or HDI_CML_EXAMPLES")
    rail_path, run_src = src / "rail.dat", src / "run.dat"
    run_text0 = run_src.read_bytes().decode("latin-1")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        run0 = read_run(run_src)
        rail = read_rail(rail_path)
    edits, why = SLIDER_EDITS.get(name, ({}, None))
    edits = dict(edits)
    if args.cml_akmax is not None:
        edits["akmax"] = args.cml_akmax
    if args.cml_emax is not None:
        edits["emax"] = args.cml_emax
    if args.cml_idisc is not None:
        edits["idisc"] = args.cml_idisc
    notes = [f"inputs: `{SLIDERS[name]}/rail.dat`, `run.dat` of the CML examples"]
    if run0.extra_sections:
        notes.append(SBL_NOTE)
    if why and args.cml_akmax is None and args.cml_emax is None:
        notes.append(f"run.dat edit for CML: {why}")
    emax = edits.get("emax", run0.emax)
    p0, lam, mu = run0.air_parameters()
    scheme = {0: "upwind", 1: "hybrid", 3: "central"}.get(edits.get("idisc", run0.idisc), "power law")
    air = f"CML standard air at {run0.temperature_c:g} °C" if run0.standard_air else "the file's own air"
    imf = f"on (A {run0.ahc_j:g} J, B {run0.bhc_jm6:g} J m^6)" if run0.use_imf else "off"
    notes.append(f"air: p0 {p0:.6g} Pa, mean free path {lam * 1e9:.4g} nm, viscosity {mu:.5g} Pa s ({air}); "
                 f"slip iqpo {run0.iqpo} -> project '{run0.slip_model()}'; IMF {imf}; CML scheme idisc "
                 f"{edits.get('idisc', run0.idisc)} ({scheme}), akmax {edits.get('akmax', run0.akmax):g}, "
                 f"emax {emax:g}, istiff {run0.istiff}")
    example_n = run0.solver_grid[0]

    # the project's input: the same run.dat without modified-solver sections (its own grid)
    work_root.mkdir(parents=True, exist_ok=True)
    proj_run = work_root / f"{name}-run.dat"
    text, _ = edit_run_text(run_text0, drop_sbl=True)
    proj_run.write_bytes(text.encode("latin-1"))
    check_run_edit(run_src, proj_run, {})

    cml_runs, fields_by_n = [], {}
    if args.no_cml:
        cml_runs = list(previous["cml"]) if previous else []
        if not cml_runs:
            notes.append("no CML results stored for this slider")
    grids = parse_grids(args.grid)
    timing = []

    def one_cml(n):
        work = work_root / f"{name}-cml{n}"
        if work.exists():
            shutil.rmtree(work)
        text, changed = edit_run_text(run_text0, nx=n, ny=n, drop_sbl=True, **edits)
        work.mkdir(parents=True)
        check_run_edit(run_src, _write(work / "run.check.dat", text), {"nx": n, "ny": n, **edits})
        print(f"  CML {n}x{n} ({', '.join(changed) or 'no edits'}), timeout {args.cml_timeout:g} s ...", flush=True)
        rec, fld = cml_case(args.cml_bin, rail_path, text, work, args.cml_timeout, emax, rail.length_m)
        rec.update(code="cml", grid=[n, n], edits=changed)
        print(f"    {rec['status']}; {rec['wall_s']:.1f} s wall, {rec['cpu_s']:.1f} s CPU", flush=True)
        return rec, fld

    def one_project(nx, ny):
        print(f"  project {nx}x{ny} ...", flush=True)
        rec, eq, slider, pnotes = project_case(rail_path, proj_run, nx, ny, args.shear)
        rec["code"] = "project"
        print(f"    {'converged' if rec['converged'] else 'NOT converged: ' + rec['message']}; "
              f"{rec['wall_s']:.1f} s wall", flush=True)
        return rec, eq, slider, pnotes

    proj = []
    cml_ns = cml_grid_list(args.cml_grid, example_n) if not args.no_cml else []
    # the timing pair first: alternating runs at the first CML grid and the first project grid
    first_cml = None
    for k in range(max(1, args.repeats)):
        if cml_ns:
            rec, fld = one_cml(cml_ns[0])
            if k == 0:
                first_cml = (rec, fld)
            t_c = (rec["wall_s"], rec["cpu_s"], rec["converged"])
        p = one_project(*grids[0])
        if k == 0:
            proj.append(p)
        if cml_ns:
            if not timing:
                timing.append({"cml_grid": cml_ns[0], "project_grid": list(grids[0]), "cml_wall_s": [],
                               "cml_cpu_s": [], "project_wall_s": [], "project_cpu_s": [], "all_converged": True})
            t = timing[0]
            t["cml_wall_s"].append(t_c[0])
            t["cml_cpu_s"].append(t_c[1])
            t["project_wall_s"].append(p[0]["wall_s"])
            t["project_cpu_s"].append(p[0]["cpu_s"])
            t["all_converged"] &= bool(t_c[2] and p[0]["converged"])
        if not cml_ns:
            break
    if first_cml:
        cml_runs.append(first_cml[0])
        if first_cml[1]:
            fields_by_n[cml_ns[0]] = first_cml[1]
    for nx, ny in grids[1:]:
        proj.append(one_project(nx, ny))
    for n in cml_ns[1:]:
        rec, fld = one_cml(n)
        cml_runs.append(rec)
        if fld:
            fields_by_n[n] = fld
    if args.no_cml and previous:
        timing = previous.get("timing", [])
        for t in timing:
            t.setdefault("note", "CML and project times from the run that stored the CML results")

    slider = proj[0][2]
    pois = list(rail.pois_m)
    in_recess = [bool(v > 0.5 * slider.base_recess_m) for v in slider.recess(np.array([p[0] for p in pois]),
                                                                               np.array([p[1] for p in pois]))]
    for rec, eq, sl, _ in proj:
        if rec["converged"]:
            rec["poi_h_nm"] = poi_heights(sl, eq.h_te_nm, eq.pitch_urad, eq.roll_urad, pois)
            K = eq.stiffness
            rec["stiffness_cml_units"] = stiffness_cml_units(K, sl.length_m, sl.width_m) \
                if np.all(np.isfinite(K)) else None
        else:
            rec["poi_h_nm"], rec["stiffness_cml_units"] = None, None
    kept_aside = sorted({n for p in proj for n in p[3]})
    if kept_aside:
        notes.append("the project's reader kept aside: " + "; ".join(kept_aside))

    entry = {"name": name, "example_folder": SLIDERS[name], "notes": notes, "pois_mm": [[x * 1e3, y * 1e3]
             for x, y in pois], "poi_in_recess": in_recess, "load_g": run0.load_kg * 1e3,
             "cml": cml_runs, "project": [p[0] for p in proj], "timing": timing, "cml_edits": edits}
    ref = reference_cml(cml_runs)
    if ref is not None:
        entry["cml_vdw_g"] = ref["result"]["forces_g"].get("van_der_waals")

    # pressure maps: the reference CML field against the finest project grid that converged
    field_path = out_dir / FIELD_DIR / f"{name}-cml{ref['grid'][0]}.npz" if ref else None
    cml_field = None
    if ref is not None:
        n = ref["grid"][0]
        if n in fields_by_n:
            cml_field = fields_by_n[n]
            field_path.parent.mkdir(parents=True, exist_ok=True)
            np.savez_compressed(field_path, **{k: np.asarray(v, np.float64 if k.endswith("_m") else np.float32)
                                               for k, v in cml_field.items()})
        elif field_path.exists():
            with np.load(field_path) as z:
                cml_field = {k: np.asarray(z[k], float) for k in z.files}
    done = [p for p in proj if p[0]["converged"]]
    if cml_field is not None and done:
        rec, eq, sl, _ = done[-1]
        entry["pressure"] = pressure_comparison(name, cml_field, ref, rec, eq, sl, rail_path, out_dir)
        if "press01_integral_m2" in ref:  # (p - p0)/p0 integrated, times p0, in gram-force
            entry["pressure"]["cml_press01_load_g"] = ref["press01_integral_m2"] * sl.conditions.ambient_pressure_pa \
                / (CML_G * 1e-3)
    elif ref is not None:
        notes.append("pressure map: no CML field available (run with the CML binary)")
    return entry


def _write(path: Path, text: str) -> Path:
    path.write_bytes(text.encode("latin-1"))
    return path


def pressure_comparison(name, cml_field, ref, rec, eq, slider, rail_path, out_dir) -> dict:
    pa = slider.conditions.ambient_pressure_pa
    xc, yc = cml_field["x_m"], cml_field["y_m"]
    fld = eq.pressure
    own = interpolate_to(fld.x_m, fld.y_m, fld.p_pa / pa - 1, xc, yc) - cml_field["p_gauge"]
    panels = [("project − CML, each at its own equilibrium", own, "Δp/p_a", None)]
    out = {"cml_grid": ref["grid"][0], "project_grid": rec["grid"], "cml_peak": float(cml_field["p_gauge"].max()),
           "project_peak": float(fld.p_pa.max() / pa - 1),
           "own": diff_stats(own, xc, yc)}
    pr, imb = common_attitude(slider, rec["grid"][0], rec["grid"][1], ref)
    out["imbalance"] = imb
    if pr.converged:
        com = interpolate_to(pr.x_m, pr.y_m, pr.p_pa / pa - 1, xc, yc) - cml_field["p_gauge"]
        out["common"] = diff_stats(com, xc, yc)
        panels.append(("project − CML, project at CML's attitude", com, "Δp/p_a", None))
    if "spacing_nm" in cml_field:
        r = ref["result"]
        L, W = slider.length_m, slider.width_m
        X, Y = np.meshgrid(xc, yc, indexing="xy")
        h = (r["hm_nm"] * 1e-9 + r["pitch_urad"] * 1e-6 * (L - X) - r["roll_urad"] * 1e-6 * (Y - W / 2)
             + slider.recess(X, Y)) * 1e9
        dh = h - cml_field["spacing_nm"]
        s = diff_stats(dh, xc, yc)
        out["geometry"] = {"median_abs_nm": float(np.median(np.abs(dh))), "max_abs_nm": s["max_abs"],
                           "at_mm": s["at_mm"], "frac_over_0p5nm": float(np.mean(np.abs(dh) > 0.5))}
        panels.append(("spacing at CML's attitude, project − CML", dh, "Δh (nm)", 1.0))
    plot_maps(out_dir / f"{name}-pressure.png", name, cml_field, panels, _rail_outlines(rail_path))
    return out


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--examples", default=os.environ.get("HDI_CML_EXAMPLES"),
                    help="folder of the CML example sliders (default $HDI_CML_EXAMPLES)")
    ap.add_argument("--cml-bin", default=os.environ.get("CML_AIR_BIN"),
                    help="CML Air Quick4 binary (default $CML_AIR_BIN)")
    ap.add_argument("--no-cml", action="store_true",
                    help="do not run CML: take its results from OUT/comparison.json (and OUT/fields)")
    ap.add_argument("--out", default="docs/cmlair", help="output folder (default docs/cmlair)")
    ap.add_argument("--sliders", default=",".join(SLIDERS), help=f"comma-separated subset of {','.join(SLIDERS)}")
    ap.add_argument("--grid", type=int, nargs="+", default=[161, 121, 321, 241], metavar="N",
                    help="project grids as NX NY pairs (default: 161 121 321 241, the default grid and 2x)")
    ap.add_argument("--shear", choices=("ambient", "local"), default="ambient",
                    help="mean free path in the project's Couette shear: 'ambient' (CML's form, default: the "
                         "same physics on both sides) or 'local' (the project's default)")
    ap.add_argument("--cml-grid", nargs="+", default=["example", "257", "401"],
                    help="CML grids (n x n; 'example' = the run.dat's own), rounded as CML does to 16k+1")
    ap.add_argument("--cml-akmax", type=float, default=None, help="CML pressure tolerance for every slider")
    ap.add_argument("--cml-emax", type=float, default=None, help="CML attitude tolerance for every slider")
    ap.add_argument("--cml-idisc", type=int, default=None,
                    help="CML convection scheme for every slider (0 upwind, 1 hybrid, 2 power law, 3 central)")
    ap.add_argument("--cml-timeout", type=float, default=900.0, help="seconds per CML run (default 900)")
    ap.add_argument("--repeats", type=int, default=2,
                    help="alternating CML/project runs of the timing pair (first grid of each; default 2)")
    ap.add_argument("--table-only", action="store_true",
                    help="run nothing: rewrite comparison.md from OUT/comparison.json")
    ap.add_argument("--keep-work", default=None, help="keep the CML run folders here (default: a temp folder)")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    names = [s.strip() for s in args.sliders.split(",") if s.strip()]
    bad = [s for s in names if s not in SLIDERS]
    if bad:
        print(f"error: unknown slider(s) {bad}; choose from {list(SLIDERS)}", file=sys.stderr)
        return 2
    out_dir = Path(args.out)
    json_path = out_dir / "comparison.json"
    old = json.loads(json_path.read_text()) if json_path.exists() else {"sliders": {}, "order": []}
    if args.table_only:
        for entry in old["sliders"].values():
            entry["timing"] = entry.get("timing", [])[:1]
        text = markdown(old)
        (out_dir / "comparison.md").write_text(text + "\n")
        print(text)
        return 0
    if not args.examples:
        print("error: give --examples DIR (or set HDI_CML_EXAMPLES)", file=sys.stderr)
        return 2
    if not args.no_cml:
        if not args.cml_bin:
            print("error: give --cml-bin PATH (or set CML_AIR_BIN), or --no-cml", file=sys.stderr)
            return 2
        args.cml_bin = Path(args.cml_bin).resolve()
        if not os.access(args.cml_bin, os.X_OK):
            print(f"error: {args.cml_bin} is not an executable", file=sys.stderr)
            return 2
    out_dir.mkdir(parents=True, exist_ok=True)
    tmp = None
    if args.keep_work:
        work_root = Path(args.keep_work)
    else:
        tmp = tempfile.mkdtemp(prefix="vs_cmlair.")
        work_root = Path(tmp)
    try:
        for name in names:
            print(f"{name}:", flush=True)
            old["sliders"][name] = compare_slider(name, args, old["sliders"].get(name), out_dir, work_root)
    finally:
        if tmp:
            shutil.rmtree(tmp, ignore_errors=True)
    order = [s for s in SLIDERS if s in old["sliders"]]
    versions = {r.get("version") for e in old["sliders"].values() for r in e["cml"] if r.get("version")}
    doc = {"generated": datetime.date.today().isoformat(), "cml_version": ", ".join(sorted(versions)) or None,
           "order": order, "sliders": old["sliders"], "command": " ".join(sys.argv)}
    json_path.write_text(json.dumps(_jsonable(doc), indent=1, allow_nan=False) + "\n")
    text = markdown(doc)
    (out_dir / "comparison.md").write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
