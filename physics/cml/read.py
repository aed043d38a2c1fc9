"""Reading ``rail.dat`` and ``run.dat`` by position, the way the Fortran code does
(:func:`read_rail`, :func:`read_run`; the rules are in :mod:`physics.cml`)."""

from __future__ import annotations

import math
import re
import warnings
from collections.abc import Sequence
from pathlib import Path

from ..slider import SliderFormatError, SliderGeometryWarning, outline_problem, range_problem
from .format import _ALTITUDE_RANGE_M, _TEMPERATURE_RANGE_C, MAX_POIS, MIN_POIS, CMLPolygon, CMLRail, CMLRun, CMLWall

_NUMBER = re.compile(r"(?P<m>[+-]?(?:\d+\.?\d*|\.\d+))(?:[eEdDqQ](?P<e>[+-]?\d+)|(?P<s>[+-]\d+))?")
_INTEGER = re.compile(r"[+-]?\d+")
_SEPARATOR = re.compile(r"[ \t]*,[ \t]*|[ \t]+")
_REPEAT = re.compile(r"(\d+)\*(.*)")


def _real(token: str) -> float | None:
    m = _NUMBER.fullmatch(token)
    if not m:
        return None
    exponent = m["e"] or m["s"]  # Fortran also reads "1.0-5" as 1.0e-5
    value = float(m["m"] + (f"e{exponent}" if exponent else ""))
    return value if math.isfinite(value) else None


def _split_blanks(text: str) -> list[str]:
    """Words separated by spaces and tabs (CML's ``Split`` of the additional block)."""
    return [w for w in re.split(r"[ \t]+", text) if w]


def _words(text: str, width: int) -> int:
    """Number of words of a header line as CML's ``parse`` counts them: split on spaces
    only (a tab is part of a word), after reading the first ``width`` characters."""
    return sum(1 for w in text[:width].split(" ") if w)


class _Records:
    """A file as Fortran records, consumed the way Quick4 reads them."""

    def __init__(self, path: str, lines: list[str], index: int = 0):
        self.path = path
        self.lines = lines
        self.i = index  # 0-based index of the next record

    @classmethod
    def open(cls, path) -> "_Records":
        path = Path(path)
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise FileNotFoundError(f"cannot read CML file {str(path)!r}: {exc}") from None
        lines = data.decode("latin-1").split("\n")
        if lines[-1] == "":
            lines.pop()
        return cls(str(path), [ln[:-1] if ln.endswith("\r") else ln for ln in lines])

    def fail(self, line_no: int, what: str):
        raise SliderFormatError(f"{self.path}: line {line_no}: {what}")

    def _next(self, what: str) -> tuple[int, str]:
        if self.i >= len(self.lines):
            self.fail(self.i + 1, f"end of file, expected {what}")
        self.i += 1
        return self.i, self.lines[self.i - 1]

    @property
    def next_line_no(self) -> int:
        return self.i + 1

    def peek(self) -> str | None:
        return self.lines[self.i] if self.i < len(self.lines) else None

    def skip(self, what: str) -> str:
        return self._next(what)[1]

    def words(self, what: str, width: int = 250) -> int:
        return _words(self._next(f"the {what} header line")[1], width)

    def read(self, what: str, names: Sequence[str], kinds: str) -> list:
        """A list-directed read of ``len(names)`` items (``kinds``: 'i' integer, 'r' real).
        The line number of each value is left in ``last_lines``."""
        self.last_lines = []
        if not names:
            self._next(f"the {what} line (no values)")
            return []
        out = []
        n = len(names)
        while len(out) < n:
            line_no, text = self._next(f"{what}: {n} values ({_names_text(names)}), got {len(out)}")
            for token, count in self._tokens(line_no, text, what):
                if len(out) == n:
                    break
                for _ in range(min(count, n - len(out))):  # an r*value repeat gives r values
                    k = len(out)
                    if kinds[k] == "i":
                        is_int = _INTEGER.fullmatch(token) is not None
                        value = int(token) if is_int and len(token.lstrip("+-")) <= 18 else None
                        expected = "an integer of at most 18 digits" if is_int else "an integer"
                    else:
                        value = _real(token)
                        expected = "a finite number"
                    if value is None:
                        self.fail(line_no, f"{what}: {names[k]!r} expected {expected}, got {token!r}")
                    out.append(value)
                    self.last_lines.append(line_no)
        return out

    def read_list(self, what: str, name: str, n: int, kind: str) -> list:
        n = max(n, 0)
        if n > 64:  # a corrupt count must not build a huge list: check what the file still holds
            left = self._values_left()
            if n > left:
                self.fail(self.next_line_no, f"{what}: expected {n} values ({name}[1..{n}]), but the rest of the "
                                             f"file holds only {left}")
        return self.read(what, _IndexedNames(name, n), kind * n)

    def _values_left(self) -> int:
        total = 0
        for text in self.lines[self.i:]:
            stripped = text.strip(" \t")
            for part in _SEPARATOR.split(stripped) if stripped else ():
                m = _REPEAT.fullmatch(part)
                total += (int(m.group(1)) if len(m.group(1)) <= 9 else 10**9) if m else 1
        return total

    def check(self, line_no: int, name: str, value, quantity: str, unit: str | None = None) -> None:
        """Fail unless ``value`` is within the physical range of ``quantity``."""
        problem = range_problem(name, value, quantity, unit)
        if problem:
            self.fail(line_no, problem)

    def _tokens(self, line_no: int, text: str, what: str) -> list[tuple[str, int]]:
        """(token, repeat count) pairs of a record."""
        stripped = text.strip(" \t")
        if not stripped:
            return []
        parts = _SEPARATOR.split(stripped)
        if parts[-1] == "":  # a comma ending the record separates, it is no null value
            parts.pop()
        out = []
        for part in parts:
            m = _REPEAT.fullmatch(part)
            if part == "" or (m and m.group(2) == ""):
                self.fail(line_no, f"{what}: null values (empty fields between commas, or 'r*') are not "
                                   f"supported, got {text.strip()!r}")
            if "/" in part:
                self.fail(line_no, f"{what}: a '/' ends a Fortran read early; not supported, got {part!r}")
            if m:  # a count beyond any record's length only has to be "enough"
                out.append((m.group(2), int(m.group(1)) if len(m.group(1)) <= 9 else 10**9))
            else:
                out.append((part, 1))
        return out


class _IndexedNames(Sequence):
    """``name[1]``, ..., ``name[n]``, made on demand."""

    def __init__(self, name: str, n: int):
        self.name, self.n = name, n

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, k):
        if isinstance(k, slice):
            return [self[i] for i in range(*k.indices(self.n))]
        if not -self.n <= k < self.n:
            raise IndexError(k)
        return f"{self.name}[{k % self.n + 1}]"


def _names_text(names: Sequence[str]) -> str:
    return " ".join(names) if len(names) <= 12 else f"{names[0]} ... {names[-1]}"


# ---------------------------------------------------------------------------------------
# rail.dat


def _count_pois(rec: _Records) -> tuple[int, int]:
    """CML's first pass over rail.dat (GetMaxRailPts): one line per vertex, depth line and
    wall line, then the POI x line's words.  Returns (its line number, its word count)."""
    where = "CML's first pass over rail.dat (it counts one line per vertex, depth and wall line)"
    for what in ("title", "second", "xl yl zl"):
        rec.skip(f"the {what} line")
    n_rails, n_walls = rec.read(f"{where}: numRails numWalls", ["numRails", "numWalls"], "ii")
    for k in range(max(n_rails, 0)):
        n_pts, _ = rec.read(f"{where}: rail {k + 1} (npoints istep)", ["npoints", "istep"], "ii")
        for j in range(max(n_pts, 0)):
            rec.skip(f"rail {k + 1} vertex {j + 1}")
        rec.skip(f"rail {k + 1} depth line")
    counts = rec.read_list(f"{where}: wall point counts", "n", n_walls, "i") if n_walls > 0 else []
    for k in range(len(counts)):
        rec.skip(f"wall {k + 1} distances")
        rec.skip(f"wall {k + 1} depths")
    rec.skip("the taper/base recess line")
    rec.skip("the crown/camber/twist line")
    line_no = rec.next_line_no
    return line_no, rec.words("POI x", width=4000)


def read_rail(path) -> CMLRail:
    """Read a CML ``rail.dat`` (see the module docstring for the parsing rules)."""
    rec = _Records.open(path)
    title = rec.skip("the title line").strip()
    rec.skip("the second line")
    length, width, thick = rec.read("slider size (xl yl zl)", ["xl", "yl", "zl"], "rrr")
    size_line = rec.i
    if length <= 0 or width <= 0 or thick < 0:
        rec.fail(size_line, f"slider size: expected xl > 0, yl > 0, zl >= 0, got {length}, {width}, {thick}")
    lines = rec.last_lines
    rec.check(lines[0], "slider size: xl (m)", length, "slider_size")
    rec.check(lines[1], "slider size: yl (m)", width, "slider_size")
    if thick != 0:
        rec.check(lines[2], "slider size: zl (m)", thick, "slider_thickness")
    counts_line = rec.next_line_no
    n_rails, n_walls = rec.read("rail and wall counts", ["numRails", "numWalls"], "ii")
    if n_rails < 0 or n_walls < 0:
        rec.fail(counts_line, f"numRails and numWalls must be >= 0, got {n_rails}, {n_walls}")
    rails = []
    for k in range(n_rails):
        head_line = rec.next_line_no
        n_pts, istep = rec.read(f"rail {k + 1} (npoints istep)", ["npoints", "istep"], "ii")
        if n_pts < 3:
            rec.fail(head_line, f"rail {k + 1}: expected npoints >= 3, got {n_pts}")
        verts, walls_idx = [], []
        for j in range(n_pts):
            vline = rec.next_line_no
            x, y, iw = rec.read(f"rail {k + 1} vertex {j + 1} (x y iw)", ["x", "y", "iw"], "rri")
            if iw < 0:
                rec.fail(vline, f"rail {k + 1} vertex {j + 1}: wall index iw must be >= 0, got {iw}")
            verts.append((x, y))
            walls_idx.append(iw)
        problem = outline_problem(verts, length, width)
        if problem is not None:
            if problem[0] == "error":
                rec.fail(head_line, f"rail {k + 1}: {problem[1]}")
            warnings.warn(f"{rec.path}: line {head_line}: rail {k + 1} {problem[1]}", SliderGeometryWarning,
                          stacklevel=2)
        if istep == 0:
            depths = rec.read(f"rail {k + 1} ramp depths (d1 d2 d3)", ["d1", "d2", "d3"], "rrr")
            (x1, y1), (x2, y2), (x3, y3) = verts[:3]
            if (x2 - x1) * (y3 - y1) - (y2 - y1) * (x3 - x1) == 0:
                rec.fail(head_line, f"rail {k + 1} is a ramp (istep 0) but its vertices 1-3 are colinear")
        else:
            depths = rec.read(f"rail {k + 1} depth", ["depth"], "r")
        for j, d in enumerate(depths):
            rec.check(rec.last_lines[j], f"rail {k + 1} depth (m)", d, "depth")
        rails.append(CMLPolygon(tuple(verts), tuple(walls_idx), istep, tuple(depths)))
    wall_counts = []
    if n_walls > 0:
        wc_line = rec.next_line_no
        wall_counts = rec.read_list("wall point counts", "n", n_walls, "i")
        if min(wall_counts) < 0:
            rec.fail(wc_line, f"wall point counts must be >= 0, got {wall_counts}")
    walls = []
    for k, n in enumerate(wall_counts):
        s = rec.read_list(f"wall {k + 1} distances", "s", n, "r")
        for j, v in enumerate(s):
            rec.check(rec.last_lines[j], f"wall {k + 1} distance s[{j + 1}] (m)", v, "wall_distance")
        r = rec.read_list(f"wall {k + 1} depths", "r", n, "r")
        for j, v in enumerate(r):
            rec.check(rec.last_lines[j], f"wall {k + 1} depth r[{j + 1}] (m)", v, "depth")
        walls.append(CMLWall(tuple(s), tuple(r)))
    xt, ht, rebase = rec.read("taper and base recess (xt ht rebase)", ["xt", "ht", "rebase"], "rrr")
    rec.check(rec.last_lines[0], "taper length xt (m)", xt, "wall_distance")
    if abs(ht) >= math.pi / 2:
        rec.fail(rec.last_lines[1], f"taper angle ht must be within (-pi/2, pi/2) rad, got {ht:g}")
    rec.check(rec.last_lines[2], "base recess rebase (m)", rebase, "depth")
    rec.check(rec.last_lines[2], "taper depth xt * ht (m)", xt * ht, "depth")
    crown, camber, twist = rec.read("crown camber twist", ["crown", "camber", "twist"], "rrr")
    for j, (label, v) in enumerate((("crown", crown), ("camber", camber), ("twist", twist))):
        rec.check(rec.last_lines[j], f"{label} (m)", v, "depth")

    messages = []
    poi_line = rec.next_line_no
    count_line, n_words = _count_pois(_Records(rec.path, rec.lines))
    if count_line != poi_line:
        messages.append(
            f"values wrap across lines before the POIs: CML counts the POIs on line {count_line} "
            f"({n_words} words), not on the POI x line {poi_line}")
    if n_words > MAX_POIS:
        messages.append(f"{n_words} POIs on line {count_line}: CML keeps the first {MAX_POIS}")
    n_poi = max(min(n_words, MAX_POIS), MIN_POIS)
    poi_x = rec.read_list(f"POI x list ({n_poi} values; CML reads at least {MIN_POIS})", "x", n_poi, "r")
    poi_y = rec.read_list(f"POI y list ({n_poi} values)", "y", n_poi, "r")

    folder = Path(path).parent
    user_geom = tuple(sorted(p.name for p in folder.iterdir() if p.name.lower() == "usergeom01.dat")) \
        if folder.is_dir() else ()
    return CMLRail(
        length_m=length, width_m=width, thickness_m=thick, rails=tuple(rails), walls=tuple(walls),
        taper_length_m=xt, taper_angle_rad=ht, base_recess_m=rebase, crown_m=crown, camber_m=camber,
        twist_m=twist, poi_x_m=tuple(poi_x), poi_y_m=tuple(poi_y), title=title, path=rec.path,
        user_geometry_files=user_geom, messages=tuple(messages))


# ---------------------------------------------------------------------------------------
# run.dat


def _process_additional(values: dict, name: str, value: float, messages: list) -> None:
    """CML's ProcessParameter: names matched by substring, in this order."""
    if "output_shear" in name:
        values["output_shear"] = int(value)
    elif "use_imf" in name:
        values["use_imf"] = int(value)
        if values["use_imf"] == 1 and values["icmod"] != 0:
            values["bhc_jm6"] = 0.0
    elif "do_humidity" in name:
        values["do_humidity"] = value != 0
    elif "humidity" in name:
        values["humidity_pct"] = value
    elif "temperature" in name:
        values["temperature_c"] = value
    elif "standard_air" in name:
        values["standard_air"] = value != 0
    else:
        messages.append(f"unknown additional parameter {name!r} = {value} (ignored)")


def read_run(path) -> CMLRun:
    """Read a CML ``run.dat`` (see the module docstring for the parsing rules)."""
    rec = _Records.open(path)
    v: dict = {"path": rec.path}
    messages: list[str] = []
    _run_header(rec, v)
    _run_cases(rec, v)
    air_lines = _run_air(rec, v)
    _run_load(rec, v)
    _run_grid(rec, v)
    _run_models(rec, v, messages)
    _run_sensitivities(rec, v)
    _run_additional(rec, v, messages)
    _run_check_air(rec, v, air_lines, messages)
    v["messages"] = tuple(messages)
    return CMLRun(**v)


def _run_header(rec: _Records, v: dict) -> None:
    """Title, solution control and the initial attitude."""
    v["title"] = rec.skip("the title line").strip()
    for what in ("second", "Solution Control banner", "Solution Control header"):
        rec.skip(f"the {what} line")
    names = ["istiff", "isolv", "ioldgrid", "iadpt", "isave"]
    v.update(zip(names, rec.read("solution control", names, "iiiii")))
    rec.skip("the Initial Attitude banner")
    rec.skip("the Initial Attitude header")
    v["hm_m"], v["pitch_rad"], v["roll_rad"] = rec.read("initial attitude", ["hm", "pitch", "roll"], "rrr")


def _run_cases(rec: _Records, v: dict) -> None:
    """The Runs block: radii, skews, rpms and altitudes."""
    rec.skip("the Runs banner")
    long_runs = rec.words("Runs") >= 4
    runs_line = rec.next_line_no
    if long_runs:
        irad, irpm, ialt, v["radii_sort"] = rec.read("runs", ["irad", "irpm", "ialt", "sort"], "iiii")
    else:
        irad, irpm, ialt = rec.read("runs", ["irad", "irpm", "ialt"], "iii")
    for label, n, lo in (("irad", irad, 1), ("irpm", irpm, 1), ("ialt", ialt, 0)):
        if not lo <= n <= 100:
            rec.fail(runs_line, f"runs: {label} must be within {lo}..100, got {n}")
    rec.skip("the radii header")
    v["radii_m"] = tuple(rec.read_list("radii", "radius", irad, "r"))
    for j, r in enumerate(v["radii_m"]):
        rec.check(rec.last_lines[j], f"radius[{j + 1}] (m)", r, "disk_radius")
    rec.skip("the skews header")
    v["skews_deg"] = tuple(rec.read_list("skews", "skew", irad, "r"))
    for j, skew in enumerate(v["skews_deg"]):
        if abs(skew) >= 90:
            rec.fail(rec.last_lines[j], f"skew[{j + 1}] must be within (-90, 90) degrees, got {skew:g}")
    rec.skip("the rpm header")
    v["rpms"] = tuple(rec.read_list("rpms", "rpm", irpm, "r"))
    for j, rpm in enumerate(v["rpms"]):
        rec.check(rec.last_lines[j], f"rpm[{j + 1}]", rpm, "disk_rpm", "rpm")
    rec.skip("the altitudes header")
    if ialt >= 1:
        v["altitudes_m"] = tuple(rec.read_list("altitudes", "altitude", ialt, "r"))
        for j, alt in enumerate(v["altitudes_m"]):
            if not _ALTITUDE_RANGE_M[0] <= alt <= _ALTITUDE_RANGE_M[1]:
                rec.fail(rec.last_lines[j], f"altitude[{j + 1}] = {alt:g} m is outside the range "
                                            f"[{_ALTITUDE_RANGE_M[0]:g}, {_ALTITUDE_RANGE_M[1]:g}] m of CML's "
                                            "standard atmosphere")
    else:
        rec.skip("the (ignored) altitudes line")


def _run_air(rec: _Records, v: dict) -> list[int]:
    """The file's air parameters; returns their line numbers (checked once the additional
    parameters say whether the file's air or standard air is used)."""
    rec.skip("the Air Parameters banner")
    rec.skip("the Air Parameters header")
    v["p0_pa"], v["mean_free_path_m"], v["viscosity_pa_s"] = rec.read(
        "air parameters", ["p0", "mfp", "vis"], "rrr")
    return rec.last_lines


def _run_load(rec: _Records, v: dict) -> None:
    """Load, pivot offsets, static torques (and suspension stiffness in the long form)."""
    rec.skip("the Load Parameters banner")
    if rec.words("Load") >= 4:
        (v["load_kg"], v["pivot_offset_x_m"], v["pivot_offset_y_m"], v["suspension_pitch_rad"],
         v["suspension_roll_rad"], v["use_stiffness"]) = rec.read(
            "load", ["f0", "xf0", "yf0", "psa", "rsa", "usestiff"], "rrrrri")
        load_line = rec.last_lines[0]
        rec.skip("the torque header")
        (v["pitch_torque_unm"], v["roll_torque_unm"], v["emax"], v["pitch_stiffness_nm_rad"],
         v["roll_stiffness_nm_rad"]) = rec.read("static torques", ["xfs", "yfs", "emax", "skp", "skr"], "rrrrr")
    else:
        v["load_kg"], v["pivot_offset_x_m"], v["pivot_offset_y_m"] = rec.read("load", ["f0", "xf0", "yf0"], "rrr")
        load_line = rec.last_lines[0]
        rec.skip("the torque header")
        v["pitch_torque_unm"], v["roll_torque_unm"], v["emax"] = rec.read(
            "static torques", ["xfs", "yfs", "emax"], "rrr")
    rec.check(load_line, "load f0 (kg-force)", v["load_kg"], "load", "kgf")
    rec.check(rec.last_lines[0], "pitch static torque xfs (µN m)", v["pitch_torque_unm"], "static_torque", "µN m")
    rec.check(rec.last_lines[1], "roll static torque yfs (µN m)", v["roll_torque_unm"], "static_torque", "µN m")


def _run_grid(rec: _Records, v: dict) -> None:
    """Grid size, sections, adaptation and mesh refinement regions."""
    rec.skip("the Grid Control banner")
    rec.skip("the grid size header")
    v["nx"], v["ny"] = rec.read("grid size", ["nx", "ny"], "ii")
    rec.skip("the grid sections header")
    v["nsx"], v["nsy"], v["isymmetry"] = rec.read("grid sections", ["nsx", "nsy", "isymmetry"], "iii")
    for axis in "xy":
        ns = v[f"ns{axis}"]
        if ns > 1:
            rec.skip(f"the {axis}nt header")
            v[f"{axis}nt_m"] = tuple(rec.read_list(f"{axis} section ends", f"{axis}nt", ns - 1, "r"))
            rec.skip(f"the n{axis}t header")
            v[f"n{axis}t"] = tuple(rec.read_list(f"{axis} section end indices", f"n{axis}t", ns - 1, "i"))
        else:
            for what in (f"{axis}nt header", f"{axis}nt", f"n{axis}t header", f"n{axis}t"):
                rec.skip(f"the (unused) {what} line")
        rec.skip(f"the d{axis}r header")
        v[f"d{axis}r"] = tuple(rec.read_list(f"{axis} expansion ratios", f"d{axis}r", ns, "r"))
    rec.skip("the Adaptive Grid banner")
    rec.skip("the x adaptation header")
    v["difmax_x"], v["decay_x"], v["ipmax_x"], v["iadapt_mode_x"] = rec.read(
        "x adaptation", ["difmax_x", "decay_x", "ipmax_x", "iadaptMode_x"], "rrii")
    rec.skip("the y adaptation header")
    v["difmax_y"], v["decay_y"], v["ipmax_y"] = rec.read("y adaptation", ["difmax_y", "decay_y", "ipmax_y"], "rri")
    for axis in "xy":
        rec.skip(f"the Mesh Refinement {axis} banner")
        rec.skip(f"the n{axis}mr header")
        n_line = rec.next_line_no
        (n,) = rec.read(f"{axis} refinement region count", [f"n{axis}mr"], "i")
        if not 0 <= n <= 12:
            rec.fail(n_line, f"n{axis}mr must be within 0..12 (CML's array size), got {n}")
        rec.skip(f"the {axis} refinement header")
        v[f"{axis}_refinement"] = tuple(
            tuple(rec.read(f"{axis} refinement region {i + 1}", ["lower", "upper", "level"], "rrr"))
            for i in range(n))


def _run_models(rec: _Records, v: dict, messages: list[str]) -> None:
    """The Reynolds equation's settings, partial contact, material, friction and any
    SBL_params sections."""
    rec.skip("the Reynolds Equation banner")
    nw = rec.words("Reynolds")
    names = ["idisc", "iqpo", "akmax", "slip_beta", "slip_gamma", "accom", "max_mg_nest"]
    n = 5 if nw < 6 else (6 if nw < 7 else 7)
    v.update(zip(names, rec.read("Reynolds equation", names[:n], "iirrrri"[:n])))
    if n < 7:
        v["max_mg_nest"] = None
        messages.append("no max_mg_nest: the multigrid nesting depth is undefined in this CML version")
    if v.get("accom", 1.0) < 0.99:
        messages.append(f"accommodation coefficient {v['accom']} < 0.99")

    rec.skip("the Partial Contact banner")
    if rec.words("contact") < 4:
        v["icmod"], v["rsik_m"], v["cta_m2"] = rec.read("contact", ["icmod", "rsik", "cta"], "irr")
        v["ahc_j"] = v["bhc_jm6"] = None
    else:
        v["icmod"], v["rsik_m"], v["cta_m2"], v["ahc_j"], v["bhc_jm6"] = rec.read(
            "contact", ["icmod", "rsik", "cta", "ahc", "bhc"], "irrrr")
    if v["icmod"] == 3:  # legacy switch for intermolecular forces
        v["use_imf"], v["icmod"] = 1, 0
    if rec.words("material") < 4:
        v["rasp_m"], v["eyoung_pa"], v["ydst_pa"] = rec.read("material", ["rasp", "eyoung", "ydst"], "rrr")
    else:
        v["rasp_m"], v["eyoung_pa"], v["ydst_pa"], v["elecpot_v"] = rec.read(
            "material", ["rasp", "eyoung", "ydst", "elecpot"], "rrrr")
    rec.skip("the friction header")
    v["frcoe"], v["pratio"] = rec.read("friction", ["frcoe", "pratio"], "rr")

    sections = []
    while (nxt := rec.peek()) is not None and "sbl_params" in nxt.lower():
        banner = rec.skip("the SBL_params banner")
        names_sbl = [w for w in rec.skip("the SBL_params header")[:250].split(" ") if w]
        vals = rec.read("SBL_params", names_sbl, "r" * len(names_sbl))
        sections.append((banner, tuple(zip(names_sbl, vals))))
    v["extra_sections"] = tuple(sections)


def _run_sensitivities(rec: _Records, v: dict) -> None:
    """The sensitivity increments and iwscale."""
    rec.skip("the Sensitivities banner")
    rec.skip("the crown/camber/twist increments header")
    v["crown_inc_m"], v["camber_inc_m"], v["twist_inc_m"] = rec.read(
        "crown/camber/twist increments", ["crninc", "cbrinc", "twstinc"], "rrr")
    rec.skip("the taper/load increments header")
    v["taper_length_inc_m"], v["taper_angle_inc_rad"], v["load_inc_kg"] = rec.read(
        "taper/load increments", ["tlnginc", "tanginc", "sldinc"], "rrr")
    rec.skip("the torque/recess increments header")
    v["pitch_torque_inc_unm"], v["roll_torque_inc_unm"], v["recess_inc_m"] = rec.read(
        "torque/recess increments", ["ptqinc", "rtqinc", "rcsinc"], "rrr")
    rec.skip("the iwscale header")
    (v["iwscale"],) = rec.read("iwscale", ["iwscale"], "i")


def _run_additional(rec: _Records, v: dict, messages: list[str]) -> None:
    """The optional Additional Parameters block, matched by keyword."""
    # the optional "Additional Parameters" block, matched by keyword
    pairs = []
    first = rec.peek()
    if first is not None:
        rec.skip("the Additional Parameters banner")
        present = ("End of Input Data" not in first and "omments" not in first
                   and ("dditional" in first or "arameters" in first))
        while present and (names_line := rec.peek()) is not None and "****" not in names_line:
            rec.skip("a parameter names line")
            line_no = rec.next_line_no
            values_line = rec.skip("the parameter values line")
            pnames, pvals = _split_blanks(names_line), _split_blanks(values_line)
            if len(pnames) != len(pvals):
                messages.append(f"line {line_no}: {len(pnames)} parameter names but {len(pvals)} values: "
                                "CML ignores the rest of the block")
                break
            if len(pnames) > 10:
                rec.fail(line_no, f"more than 10 additional parameters on one line ({len(pnames)})")
            for name, text in zip(pnames, pvals):
                value = _real(text)
                if value is None:
                    rec.fail(line_no, f"additional parameter {name!r}: expected a number, got {text!r}")
                pairs.append((name, value))
                _process_additional(v, name, value, messages)
                lo, hi = _TEMPERATURE_RANGE_C
                if "temperature_c" in v and not lo < v["temperature_c"] <= hi:
                    rec.fail(line_no, f"additional parameter {name!r} = {value:g}: the temperature must be "
                                      f"within ({lo:g}, {hi:g}] degrees C")
    v["additional"] = tuple(pairs)


def _run_check_air(rec: _Records, v: dict, air_lines: list[int], messages: list[str]) -> None:
    """With the file's own air (standard_air 0): its air must be physical, and altitudes
    (which need standard air) are dropped with a message."""
    if not v.get("standard_air", True):  # the file's own air is used: it must be physical
        for j, (label, key, quantity) in enumerate((("p0 (Pa)", "p0_pa", "ambient_pressure"),
                                                    ("mfp (m)", "mean_free_path_m", "mean_free_path"),
                                                    ("vis (Pa s)", "viscosity_pa_s", "viscosity"))):
            rec.check(air_lines[j], f"air parameters: {label}", v[key], quantity)
    if not v.get("standard_air", True) and len(v.get("altitudes_m", ())) > 0:
        alts = v["altitudes_m"]
        if len(alts) > 1 or abs(alts[0]) > 0.01:
            messages.append("altitudes need standard air: CML ignores them with standard_air 0")
            v["altitudes_m"] = ()
