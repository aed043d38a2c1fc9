"""CML Air slider files (``rail.dat``, ``run.dat``): read them into a :class:`Slider`, write them back.

The layout and semantics follow the CML Air static solver ("Quick4", version 4.032), as
described in the project's ``cml-format.md``:

* Both files are read *by position*, record by record, the way the Fortran code reads
  them.  Label lines are skipped whatever they say, except the few header lines whose
  **number of words** (split on spaces only) selects how many values the next line holds,
  and the ``Additional Parameters`` block, which is matched by keyword.
* Value lines are read list-directed: tokens separated by blanks, tabs or commas; only the
  first N are used; a short line continues onto the next one(s); ``d``/``D`` exponents and
  ``r*value`` repeats are accepted; a zero-item read consumes one line.
* Files are decoded as Latin-1 (CML writes a ``µ`` byte, 0xB5, in run.dat labels);
  LF and CRLF line ends are accepted.
* A malformed file raises :class:`physics.slider.SliderFormatError` naming the file, the
  line and the field; so does a value outside the physical ranges of
  :data:`physics.slider.PHYSICAL_RANGES` (checked in the file's units: m, kg-force, µN m,
  rpm; the message suggests the unit that was probably meant), a rail that lies entirely
  outside the slider outline [0, xl] x [0, yl] or has a vertex more than 10 slider sizes
  away, and a geometry :func:`cml_recess` cannot build.  A rail that reaches past the
  outline by more than 1 % of the slider's length (in x) or width (in y) gives a
  :class:`physics.slider.SliderGeometryWarning` (CML rails often overshoot an edge a
  little; the overhang is clipped, as CML evaluates the depth on the slider only).
  Features the project does not support raise ``NotImplementedError`` (see :func:`read_cml`).

Units are SI throughout (m, rad, N; CML's own units -- kg-force loads, µN m torques,
degrees of skew -- appear only in the ``CMLRun`` fields named for them).

Public API: :func:`read_rail`, :func:`read_run` (dataclasses :class:`CMLRail`,
:class:`CMLRun`), :func:`cml_recess` (the depth map), :func:`slider_from_cml` /
:func:`read_cml` (a :class:`Slider`), :func:`save_cml`, :func:`write_rail`,
:func:`write_run`.
"""

from __future__ import annotations

import math
import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .slider import (
    GF,
    Conditions,
    Slider,
    SliderFormatError,
    SliderGeometryWarning,
    outline_problem,
    range_problem,
)

__all__ = [
    "CMLPolygon", "CMLRail", "CMLRun", "CMLWall", "CMLWarning", "cml_recess", "read_cml", "read_rail",
    "read_run", "save_cml", "slider_from_cml", "write_rail", "write_run",
]

MAX_POIS = 250  # CML reads at most 250 points of interest ...
MIN_POIS = 4  # ... and always at least 4 x (and 4 y) values
SAVE_DISK_RADIUS_M = 10.0  # save_cml: a disk radius large enough for a nearly uniform velocity

# CML's "standard air" (Quick4 setAlt): barometric pressure at altitude, Sutherland viscosity
# and the kinetic-theory mean free path at the run temperature.
_STD_P0_PA = 1.01325e5
_STD_T0_K = 288.16
_STD_LAPSE_K_M = 0.0065
_STD_BARO_EXP = 5.256
_SUTHERLAND_B = 1.458e-6  # Pa s K^-1/2
_SUTHERLAND_S_K = 110.4
_GAS_R = 8.31432  # J/(mol K)
_AVOGADRO = 6.02213e23
_AIR_MOLECULE_DIAMETER_M = 3.65e-10

# geometric tolerances of the CML code, in coordinates normalised by the slider length L
_COLINEAR_TOL = 1e-8  # |cross product| below which a rail vertex is removed (times L^2)
_QUAD_FLAT_TOL = 1e-10  # a wall-band quad edge this flat counts as horizontal (times L)
_WALL_OUTSIDE_TOL = 1e-12  # a wall distance above this is "outside the polygon" (times L)
_PARALLEL_TOL = 1e-30  # determinant of two adjacent edges treated as parallel (times L^2)
# ranges of the standard-air inputs (CML's barometric formula needs p > 0: below 44 km)
_ALTITUDE_RANGE_M = (-1e4, 4e4)
_TEMPERATURE_RANGE_C = (-273.15, 1000.0)


class CMLWarning(UserWarning):
    """A CML file uses something the returned Slider/Conditions do not carry, or CML itself
    would print a warning while reading it."""


# ---------------------------------------------------------------------------------------
# data


@dataclass(frozen=True)
class CMLPolygon:
    """One "rail" of rail.dat: a polygon at one depth (``istep`` != 0) or a planar ramp
    (``istep`` == 0, depths at vertices 1-3).

    ``wall_indices[j]`` is the wall profile (1-based, 0 = none) of the edge that starts at
    vertex j, exactly as in the file (an index above the number of walls means none).
    """

    vertices_m: tuple[tuple[float, float], ...]
    wall_indices: tuple[int, ...]
    istep: int = 1
    depths_m: tuple[float, ...] = (0.0,)

    def __post_init__(self):
        if len(self.wall_indices) != len(self.vertices_m):
            raise ValueError(f"{len(self.vertices_m)} vertices but {len(self.wall_indices)} wall indices")
        want = 3 if self.istep == 0 else 1
        if len(self.depths_m) != want:
            raise ValueError(f"a rail with istep={self.istep} has {want} depth(s), got {len(self.depths_m)}")

    @property
    def is_ramp(self) -> bool:
        return self.istep == 0

    @property
    def depth_m(self) -> float:
        """Depth of a flat rail (for a ramp: the depth at vertex 1)."""
        return self.depths_m[0]


@dataclass(frozen=True)
class CMLWall:
    """A wall profile: depth ``depths_m[i]`` at perpendicular distance ``distances_m[i]``
    from the rail edge, positive outward."""

    distances_m: tuple[float, ...]
    depths_m: tuple[float, ...]

    def __post_init__(self):
        if len(self.distances_m) != len(self.depths_m):
            raise ValueError(f"{len(self.distances_m)} wall distances but {len(self.depths_m)} depths")


@dataclass(frozen=True)
class CMLRail:
    """Everything rail.dat says (SI units).  ``taper_angle_rad`` is the file's angle; the
    leading-edge taper depth is ``taper_length_m * taper_angle_rad``."""

    length_m: float
    width_m: float
    thickness_m: float
    rails: tuple[CMLPolygon, ...] = ()
    walls: tuple[CMLWall, ...] = ()
    taper_length_m: float = 0.0
    taper_angle_rad: float = 0.0
    base_recess_m: float = 0.0
    crown_m: float = 0.0
    camber_m: float = 0.0
    twist_m: float = 0.0
    poi_x_m: tuple[float, ...] = ()
    poi_y_m: tuple[float, ...] = ()
    title: str = "CML rail.dat"
    path: str | None = None
    # ``Usergeom01.dat`` ... found next to the file (CML subtracts them from the depth)
    user_geometry_files: tuple[str, ...] = ()
    # what CML itself would print while reading (ignored POIs, recounted POI line, ...)
    messages: tuple[str, ...] = ()

    @property
    def pois_m(self) -> tuple[tuple[float, float], ...]:
        return tuple(zip(self.poi_x_m, self.poi_y_m))

    @property
    def taper_depth_m(self) -> float:
        return self.taper_length_m * self.taper_angle_rad


def _standard_air(temperature_c: float, altitude_m: float) -> tuple[float, float, float]:
    """(p0 [Pa], mean free path [m], viscosity [Pa s]) of CML's standard air."""
    p0 = _STD_P0_PA * ((_STD_T0_K - _STD_LAPSE_K_M * altitude_m) / _STD_T0_K) ** _STD_BARO_EXP
    t = 273.15 + temperature_c
    mu = _SUTHERLAND_B * t**1.5 / (t + _SUTHERLAND_S_K)
    lam = _GAS_R * t / (math.sqrt(2.0) * math.pi * _AIR_MOLECULE_DIAMETER_M**2 * _AVOGADRO * p0)
    return p0, lam, mu


_SLIP_NAMES = {0: "continuum", 1: "first-order slip", 2: "second-order slip", 3: "Fukui-Kaneko (table)",
               4: "Fukui-Kaneko (exact)", 5: "Fukui-Kaneko (table)", 6: "pressure-gradient slip",
               8: "user-defined slip", 11: "first-order slip with coefficient 4", 15: "1.5-order slip",
               22: "second-order slip 4/3"}


@dataclass(frozen=True)
class CMLRun:
    """Everything run.dat says, field by field, in the file's units (named in the field).

    Optional forms absent from the file are ``None`` (``radii_sort``, the suspension
    fields, ``max_mg_nest``, ``ahc``/``bhc``).  ``icmod``, ``use_imf`` and ``bhc`` hold
    the values the solver uses: ``icmod`` 3 is CML's legacy switch for intermolecular
    forces (converted to ``use_imf`` 1, ``icmod`` 0), and B is set to 0 when IMF and
    contact are both on.  The defaults describe a plain flying-attitude run like
    femto-public's.
    """

    title: str = "CML run.dat"
    path: str | None = None
    # solution control
    istiff: int = 0
    isolv: int = 1
    ioldgrid: int = 0
    iadpt: int = 1
    isave: int = 1
    # initial attitude (hm at the trailing-edge centre)
    hm_m: float = 10e-9
    pitch_rad: float = 100e-6
    roll_rad: float = 0.0
    # runs
    radii_m: tuple[float, ...] = (SAVE_DISK_RADIUS_M,)
    skews_deg: tuple[float, ...] = (0.0,)
    rpms: tuple[float, ...] = (15.0 * 60 / (2 * math.pi * SAVE_DISK_RADIUS_M),)
    altitudes_m: tuple[float, ...] = ()
    radii_sort: int | None = None
    # air (the file's values; see air_parameters() for what the solver uses)
    p0_pa: float = 101325.0
    mean_free_path_m: float = 63.5e-9
    viscosity_pa_s: float = 1.806e-5
    # load
    load_kg: float = 2e-3
    pivot_offset_x_m: float = 0.0
    pivot_offset_y_m: float = 0.0
    suspension_pitch_rad: float | None = None
    suspension_roll_rad: float | None = None
    use_stiffness: int | None = None
    pitch_torque_unm: float = 0.0
    roll_torque_unm: float = 0.0
    emax: float = 1e-4
    pitch_stiffness_nm_rad: float | None = None
    roll_stiffness_nm_rad: float | None = None
    # grid
    nx: int = 257
    ny: int = 257
    nsx: int = 1
    nsy: int = 1
    isymmetry: int = 0
    xnt_m: tuple[float, ...] = ()
    nxt: tuple[int, ...] = ()
    dxr: tuple[float, ...] = (1.0,)
    ynt_m: tuple[float, ...] = ()
    nyt: tuple[int, ...] = ()
    dyr: tuple[float, ...] = (1.0,)
    difmax_x: float = 100.0
    decay_x: float = 40.0
    ipmax_x: int = 0
    iadapt_mode_x: int = 1
    difmax_y: float = 100.0
    decay_y: float = 40.0
    ipmax_y: int = 0
    x_refinement: tuple[tuple[float, float, float], ...] = ()  # (lower m, upper m, level)
    y_refinement: tuple[tuple[float, float, float], ...] = ()
    # Reynolds equation
    idisc: int = 2
    iqpo: int = 3
    akmax: float = 1e-7
    slip_beta: float = 6.0
    slip_gamma: float = 6.0
    accom: float = 1.0
    max_mg_nest: int | None = 4
    # contact and intermolecular forces
    icmod: int = 0
    rsik_m: float = 0.0
    cta_m2: float = 0.0
    ahc_j: float | None = 0.0
    bhc_jm6: float | None = 0.0
    rasp_m: float = 0.0
    eyoung_pa: float = 0.0
    ydst_pa: float = 0.0
    elecpot_v: float = 0.0
    frcoe: float = 0.0
    pratio: float = 0.0
    # sections of modified solvers (e.g. flying-td's SBL_params): (banner, {name: value})
    extra_sections: tuple[tuple[str, tuple[tuple[str, float], ...]], ...] = ()
    # sensitivities
    crown_inc_m: float = 0.0
    camber_inc_m: float = 0.0
    twist_inc_m: float = 0.0
    taper_length_inc_m: float = 0.0
    taper_angle_inc_rad: float = 0.0
    load_inc_kg: float = 0.0
    pitch_torque_inc_unm: float = 0.0
    roll_torque_inc_unm: float = 0.0
    recess_inc_m: float = 0.0
    iwscale: int = 0
    # additional parameters (defaults as in CML when the block is absent)
    output_shear: int = 0
    use_imf: int = 0
    do_humidity: bool = False
    humidity_pct: float = 50.0
    temperature_c: float = 25.0
    standard_air: bool = True
    additional: tuple[tuple[str, float], ...] = ()  # the block's (name, value) pairs as read
    messages: tuple[str, ...] = ()  # what CML itself would print while reading

    # -- what the solver makes of it -------------------------------------------------

    def first_case(self) -> tuple[float, float, float, float]:
        """(radius m, skew deg, rpm, altitude m) of the first case CML solves: radii in
        order of |skew| (or of radius with ``sort`` = 1), rpms and altitudes ascending."""
        cases = list(zip(self.radii_m, self.skews_deg))
        key = (lambda c: c[0]) if self.radii_sort == 1 else (lambda c: abs(c[1]))
        radius, skew = sorted(cases, key=key)[0]
        altitude = min(self.altitudes_m) if self.altitudes_m else 0.0
        return radius, skew, min(self.rpms), altitude

    @property
    def omega_rad_s(self) -> float:
        return 2 * math.pi * self.first_case()[2] / 60.0

    @property
    def disk_speed_m_s(self) -> float:
        """Disk speed at the slider's geometric centre, 2 pi R rpm / 60."""
        return self.omega_rad_s * self.first_case()[0]

    def disk_velocity_m_s(self, x_m, y_m, length_m: float, width_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Disk surface velocity (U, V) at slider points for the first case: a rigid
        rotation about the disk centre (L/2 - R sin s, W/2 - R cos s)."""
        radius, skew, _, _ = self.first_case()
        s = math.radians(skew)
        om = self.omega_rad_s
        dx = np.asarray(x_m, float) - length_m / 2
        dy = np.asarray(y_m, float) - width_m / 2
        return om * (radius * math.cos(s) + dy), -om * (radius * math.sin(s) + dx)

    def air_parameters(self) -> tuple[float, float, float]:
        """(p0 Pa, mean free path m, viscosity Pa s) the solver uses: the file's values
        with ``standard_air 0``, otherwise CML's standard air at ``temperature_c`` and the
        lowest altitude."""
        if not self.standard_air:
            return self.p0_pa, self.mean_free_path_m, self.viscosity_pa_s
        return _standard_air(self.temperature_c, self.first_case()[3])

    @property
    def suspension_stiffness_on(self) -> bool:
        return self.use_stiffness == 1

    @property
    def contact_on(self) -> bool:
        return self.icmod != 0 and 0.0 not in (self.eyoung_pa, self.rsik_m, self.cta_m2, self.rasp_m)

    @property
    def solver_grid(self) -> tuple[int, int]:
        """(nx, ny) after CML's rounding to 16k + 1 within [33, 993]."""
        def r(n):
            return max(min(int((n + 7) / 16) * 16 + 1, 993), 33)
        return r(self.nx), r(self.ny)

    @property
    def sensitivity_cases(self) -> int:
        incs = (self.crown_inc_m, self.camber_inc_m, self.twist_inc_m, self.taper_length_inc_m,
                self.taper_angle_inc_rad, self.load_inc_kg, self.pitch_torque_inc_unm,
                self.roll_torque_inc_unm, self.recess_inc_m)
        return 2 * sum(1 for v in incs if v != 0)

    def slip_model(self) -> str:
        """The project's slip model for ``iqpo``; raises NotImplementedError for CML models
        physics.slip does not have."""
        if self.iqpo in (3, 4, 5):
            return "fk"
        if self.iqpo == 1 or (self.iqpo == 8 and self.slip_beta == 6.0 and self.slip_gamma == 0.0):
            return "first_order"
        if self.iqpo == 0 or (self.iqpo == 8 and self.slip_beta == 0.0 and self.slip_gamma == 0.0):
            return "continuum"
        name = _SLIP_NAMES.get(self.iqpo, "unknown model")
        raise NotImplementedError(
            f"{self.path or 'run.dat'}: slip model iqpo={self.iqpo} ({name}, beta={self.slip_beta}, "
            f"gamma={self.slip_gamma}) has no equivalent in physics.slip (fk, first_order, continuum)")

    def dropped_features(self) -> list[str]:
        """What this run asks of the solver that :class:`Conditions` does not carry
        (besides the rotating disk's velocity field, see :meth:`disk_velocity_m_s`)."""
        out = []
        if self.contact_on:
            out.append(f"asperity contact (icmod {self.icmod})")
        if self.elecpot_v != 0:
            out.append(f"electrostatic potential {self.elecpot_v} V")
        if self.accom != 1.0:
            out.append(f"accommodation coefficient {self.accom} (shear only)")
        if len(self.radii_m) > 1 or len(self.rpms) > 1 or len(self.altitudes_m) > 1:
            out.append(f"{len(self.radii_m)} radii x {len(self.rpms)} rpms x "
                       f"{max(1, len(self.altitudes_m))} altitudes (only the first case is kept)")
        if self.sensitivity_cases:
            out.append(f"{self.sensitivity_cases} sensitivity cases")
        for banner, _ in self.extra_sections:
            out.append(f"non-standard section {banner.strip()!r}")
        if self.isolv not in (1,):
            out.append(f"isolv {self.isolv} (CML solves a fixed attitude/geometry only, not the flying attitude)")
        return out

    def conditions(self) -> Conditions:
        """The project's :class:`Conditions` for the first case.

        speed = 2 pi R rpm / 60 at the geometric centre.  CML's disk velocity there is
        (u cos s, -u sin s); Conditions' is (u cos skew, u sin skew), so skew_deg = -s.
        Load: f0 kg-force = 1000 f0 gram-force (CML's own g is 9.81, the project's GF uses
        9.80665: 0.03 % apart).  CML's static torques (µN m) have the sense of the
        project's static torques (both balance integral (p - p0)(x - x_pivot) dA plus the
        shear moment), so they map with a factor 1e-6.
        """
        where = self.path or "run.dat"
        if self.suspension_stiffness_on:
            raise NotImplementedError(
                f"{where}: usestiff 1 (static torques recomputed from the suspension stiffness every "
                "iteration) cannot be expressed by Conditions' constant static torques")
        if self.do_humidity:
            raise NotImplementedError(f"{where}: the humidity model (do_humidity 1) is not supported")
        radius, skew, rpm, _ = self.first_case()
        p0, lam, mu = self.air_parameters()
        try:
            return Conditions(
                speed_m_s=self.disk_speed_m_s, skew_deg=-skew if skew else 0.0, ambient_pressure_pa=p0,
                mean_free_path_m=lam, viscosity_pa_s=mu, load_n=self.load_kg * 1e3 * GF,
                pitch_static_torque_n_m=self.pitch_torque_unm * 1e-6,
                roll_static_torque_n_m=self.roll_torque_unm * 1e-6, slip=self.slip_model(),
                disk_radius_m=radius, imf_a_j=(self.ahc_j or 0.0) if self.use_imf == 1 else 0.0,
                imf_b_jm6=(self.bhc_jm6 or 0.0) if self.use_imf == 1 else 0.0)
        except NotImplementedError:
            raise
        except ValueError as exc:
            raise SliderFormatError(f"{where}: radius {radius} m, rpm {rpm}: {exc}") from None


# ---------------------------------------------------------------------------------------
# Fortran list-directed records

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


# ---------------------------------------------------------------------------------------
# depth map


def _inside_closed(xs: np.ndarray, ys: np.ndarray, px: np.ndarray, py: np.ndarray) -> np.ndarray:
    """Even-odd point-in-polygon test with points on the boundary counted inside."""
    inside = np.zeros(px.shape, bool)
    on_edge = np.zeros(px.shape, bool)
    n = len(xs)
    for k in range(n):
        x1, y1, x2, y2 = xs[k], ys[k], xs[(k + 1) % n], ys[(k + 1) % n]
        if y1 != y2:
            crosses = (y1 > py) != (y2 > py)
            xc = x1 + (py - y1) * (x2 - x1) / (y2 - y1)
            inside ^= crosses & (px < xc)
        on_edge |= (((x2 - x1) * (py - y1) - (y2 - y1) * (px - x1)) == 0) & (
            np.minimum(x1, x2) <= px) & (px <= np.maximum(x1, x2)) & (
            np.minimum(y1, y2) <= py) & (py <= np.maximum(y1, y2))
    return inside | on_edge


def _inside_quad(q: np.ndarray, px: np.ndarray, py: np.ndarray, flat_tol: float) -> np.ndarray:
    """CML's IsPointInQuad: exactly one edge crossed to the left of the point, or the
    point on a (nearly) horizontal edge."""
    count = np.zeros(px.shape, int)
    on_flat = np.zeros(px.shape, bool)
    for i in range(4):
        (x1, y1), (x2, y2) = q[i], q[(i + 1) % 4]
        y3 = q[(i + 2) % 4][1]
        if abs(y2 - y1) > flat_tol:
            straddle = ((y1 > py) & (y2 < py)) | ((y1 < py) & (y2 > py))
            xc = x1 + (x2 - x1) / (y2 - y1) * (py - y1)
            count += straddle & (px > xc)
            count += (y2 == py) & ((y2 - y3) * (y2 - y1) < 0) & (px > x2)
        else:
            on_flat |= (np.minimum(x1, x2) <= px) & (px <= np.maximum(x1, x2)) & (np.abs(py - y1) < flat_tol)
    return on_flat | (count == 1)


def _table(v: np.ndarray, s: np.ndarray, r: np.ndarray, default: np.ndarray) -> np.ndarray:
    """Linear interpolation in the first interval s[j] <= v < s[j+1]; ``default`` where none."""
    out = np.array(default, float, copy=True)
    found = np.zeros(v.shape, bool)
    for j in range(len(s) - 1):
        m = ~found & (v >= s[j]) & (v < s[j + 1])
        if m.any():
            out[m] = r[j] + (v[m] - s[j]) / (s[j + 1] - s[j]) * (r[j + 1] - r[j])
            found |= m
    return out


def _cml_vertices(poly: CMLPolygon, length: float) -> tuple[np.ndarray, list[int], list[int]]:
    """Vertices after CML's colinear-vertex removal (Quick4 ``colinear``), with the wall
    indices kept by position (CML does not shift them).  Returns (points, wall indices,
    removed original vertex numbers)."""
    pts = [list(p) for p in poly.vertices_m]
    ids = list(range(1, len(pts) + 1))
    tol = _COLINEAR_TOL * length * length
    removed = []
    j = 3  # 1-based, as in CML: triplets (j, j+1, j+2) from j = 3, restarting at 4 after a removal
    while j <= len(pts):
        n = len(pts)
        n1, n2, n3 = j, j + 1, j + 2
        if n2 > n:
            n2, n3 = 1, 2
        if n3 > n:
            n3 = 1
        a1 = pts[n2 - 1][1] - pts[n1 - 1][1]
        a2 = pts[n3 - 1][1] - pts[n2 - 1][1]
        b1 = pts[n1 - 1][0] - pts[n2 - 1][0]
        b2 = pts[n2 - 1][0] - pts[n3 - 1][0]
        if abs(a1 * b2 - a2 * b1) < tol:
            removed.append(ids.pop(n2 - 1))
            pts.pop(n2 - 1)
            j = 3
        j += 1
    return np.array(pts, float), list(poly.wall_indices[: len(pts)]), removed


@dataclass
class _WallEdge:
    rail: int
    edge: int
    s: np.ndarray
    r: np.ndarray
    inner: np.ndarray  # (2, 2): inner (s_1) line points at the edge's two vertices
    outer: np.ndarray  # (2, 2): outer (s_n) line points
    flush: np.ndarray  # (2, 2): the inner points moved outward by s_n - s_1
    bbox: tuple[float, float, float, float]


def _wall_edges(k: int, pts: np.ndarray, ids: list[int], walls: Sequence[CMLWall], length: float,
                where: str) -> list[_WallEdge]:
    """Wall bands of one rail (Quick4 ``wallprofile``): mitred inner/outer offset lines."""
    n = len(pts)
    ids = [i if i <= len(walls) else 0 for i in ids]
    if not any(ids):
        return []
    for i in ids:
        if i and not walls[i - 1].distances_m:
            raise SliderFormatError(f"{where}: rail {k} uses wall {i}, which has no points")
    iy_max = int(np.argmax(pts[:, 1]))
    im = int(np.argmin(pts[:, 1])) if iy_max == 0 else iy_max
    if im == 0:
        raise SliderFormatError(f"{where}: rail {k} has all vertices at one y; CML cannot orient its walls")
    p0, p1, p2 = pts[im - 1], pts[im], pts[(im + 1) % n]
    clock = -1.0 if (p1[0] - p0[0]) * (p2[1] - p1[1]) > (p2[0] - p1[0]) * (p1[1] - p0[1]) else 1.0

    def offsets(i):
        return (0.0, 0.0) if ids[i] == 0 else (walls[ids[i] - 1].distances_m[0], walls[ids[i] - 1].distances_m[-1])

    inner = np.empty((n, 2))
    outer = np.empty((n, 2))
    for i in range(n):  # vertex i joins edge i-1 (ending here) and edge i (starting here)
        (x1, y1), (x2, y2), (x3, y3) = pts[i - 1], pts[i], pts[(i + 1) % n]
        di1, do1 = offsets(i - 1)
        di2, do2 = offsets(i)
        a1, a2, b1, b2 = y2 - y1, y3 - y2, x1 - x2, x2 - x3
        c1, c2 = x1 * y2 - x2 * y1, x2 * y3 - x3 * y2
        coe1, coe2 = math.hypot(a1, b1), math.hypot(a2, b2)
        det = a1 * b2 - a2 * b1
        if det == 0 or abs(det) < _PARALLEL_TOL * length * length:
            if ids[i - 1] or ids[i]:
                raise SliderFormatError(f"{where}: rail {k}: the edges at vertex {i + 1} are parallel; CML "
                                        "cannot place a wall there (colinear vertex)")
            inner[i] = outer[i] = pts[i]
            continue
        for out, d1, d2 in ((inner, di1, di2), (outer, do1, do2)):
            e1, e2 = c1 - coe1 * d1 * clock, c2 - coe2 * d2 * clock
            out[i] = ((e1 * b2 - e2 * b1) / det, (a1 * e2 - a2 * e1) / det)
    edges = []
    for i in range(n):
        if ids[i] == 0:
            continue
        w = walls[ids[i] - 1]
        s = np.array(w.distances_m, float)
        w1, w2 = inner[i], inner[(i + 1) % n]
        o1, o2 = outer[i], outer[(i + 1) % n]
        d = w2 - w1
        mag = math.hypot(d[0], d[1])
        share = (s[-1] - s[0]) / mag if mag > 0 else 0.0
        normal = np.array([-d[1], d[0]]) * share * clock
        corners = np.array([w1, w2, o1, o2])
        edges.append(_WallEdge(k, i + 1, s, np.array(w.depths_m, float), np.array([w1, w2]), np.array([o1, o2]),
                               np.array([w1 + normal, w2 + normal]),
                               (corners[:, 0].min(), corners[:, 0].max(), corners[:, 1].min(), corners[:, 1].max())))
    return edges


class _CMLSurface:
    """The depth map of a :class:`CMLRail` (callable, vectorized); see :func:`cml_recess`."""

    def __init__(self, rail: CMLRail):
        where = rail.path or "rail.dat"
        if rail.user_geometry_files:
            raise NotImplementedError(
                f"{where}: user-defined geometry {', '.join(rail.user_geometry_files)} (heights interpolated "
                "quadratically and subtracted from the depth) is not supported")
        self.rail = rail
        L = rail.length_m
        self.paint = []  # (xs, ys, depth or plane (a, b, c), is_ramp)
        self.wall_edges: list[_WallEdge] = []
        self.removed: dict[int, list[int]] = {}
        for k, poly in enumerate(rail.rails, 1):
            pts, ids, removed = _cml_vertices(poly, L)
            if removed:
                self.removed[k] = removed
            if len(pts) < 3:
                raise SliderFormatError(f"{where}: rail {k} has fewer than 3 vertices after CML removes colinear ones")
            if poly.is_ramp:
                a = np.column_stack([pts[:3], np.ones(3)])
                if abs(np.linalg.det(a / np.array([L, L, 1.0]))) < 1e-14:
                    raise SliderFormatError(f"{where}: ramp rail {k}: vertices 1-3 are (nearly) colinear")
                value = tuple(np.linalg.solve(a, np.array(poly.depths_m, float)))
            else:
                value = poly.depth_m
            self.paint.append((pts[:, 0].copy(), pts[:, 1].copy(), value, poly.is_ramp))
            if not poly.is_ramp and poly.depth_m < rail.base_recess_m:
                self.wall_edges += _wall_edges(k, pts, ids, rail.walls, L, where)
        # CML applies the walls of the last-listed rail first
        self.wall_edges.sort(key=lambda e: (-e.rail, e.edge))
        touched = {e.rail for e in self.wall_edges}
        for k, removed in self.removed.items():
            if k in touched:
                warnings.warn(f"{where}: rail {k}: CML removes colinear vertices {removed} but keeps the wall "
                              "indices by position, so later edges get shifted walls (reproduced here)",
                              CMLWarning, stacklevel=3)

    def step_edges(self) -> np.ndarray:
        """Straight edges (k, 4) = (x1, y1, x2, y2) in m where the depth may step or kink:
        the rails' edges (after CML's colinear-vertex removal), the wall bands' offset lines
        at every point of their depth tables (inner to outer) and flush lines, and the end of
        the leading-edge taper.  (The rounded wall
        corners are not straight; there the flux segments are not cut.)"""
        out = []
        for xs, ys, _, _ in self.paint:
            out += [(xs[k - 1], ys[k - 1], xs[k], ys[k]) for k in range(len(xs))]
        for e in self.wall_edges:  # the band's offset lines at every point of its depth table
            span = e.s[-1] - e.s[0]
            for sk in e.s:
                lam = (sk - e.s[0]) / span if span else 0.0
                a, b = e.inner + lam * (e.outer - e.inner)
                out.append((*a, *b))
            out.append((*e.flush[0], *e.flush[1]))
        if self.rail.taper_length_m != 0:
            out.append((self.rail.taper_length_m, 0.0, self.rail.taper_length_m, self.rail.width_m))
        return np.array(out, float).reshape(-1, 4)

    def __call__(self, x_m, y_m) -> np.ndarray:
        rail = self.rail
        L, W = rail.length_m, rail.width_m
        x, y = np.broadcast_arrays(np.asarray(x_m, float), np.asarray(y_m, float))
        shape = x.shape
        px, py = x.ravel(), y.ravel()
        base = rail.base_recess_m
        d = np.full(px.shape, float(base))
        for xs, ys, value, ramp in self.paint:  # painted in file order: the last listed wins
            m = (px >= xs.min()) & (px <= xs.max()) & (py >= ys.min()) & (py <= ys.max())
            sub = np.nonzero(m)[0]
            if sub.size:
                hit = sub[_inside_closed(xs, ys, px[sub], py[sub])]
                d[hit] = value[0] * px[hit] + value[1] * py[hit] + value[2] if ramp else value
        with np.errstate(invalid="ignore", divide="ignore"):
            for e in self.wall_edges:
                self._apply_wall(e, px, py, d, base, L)
        if rail.taper_length_m != 0:
            xt = rail.taper_length_m
            lead = px < xt
            d[lead] = np.maximum(rail.taper_depth_m * (1 - px[lead] / xt), d[lead])
        xi, eta, ell = px / L, py / L, W / L
        d -= 4 * rail.crown_m * xi * (1 - xi)
        d -= 4 * rail.camber_m * eta * (ell - eta) / ell**2
        d -= 4 * rail.twist_m * (xi - 0.5) * (eta - 0.5 * ell) / ell
        return d.reshape(shape)

    @staticmethod
    def _apply_wall(e: _WallEdge, px, py, d, base, L):
        x0, x1, y0, y1 = e.bbox
        sub = np.nonzero((px >= x0) & (px <= x1) & (py >= y0) & (py <= y1))[0]
        if not sub.size:
            return
        qx, qy = px[sub], py[sub]
        (w1, w2), (o1, o2), (f1, f2) = e.inner, e.outer, e.flush
        in_flush = _inside_quad(np.array([w1, w2, f2, f1]), qx, qy, _QUAD_FLAT_TOL * L)
        in_band = _inside_quad(np.array([w1, w2, o2, o1]), qx, qy, _QUAD_FLAT_TOL * L)
        if not in_band.any():  # flush-only points (concave corners) belong to the next edge
            return
        sub, qx, qy, in_flush = sub[in_band], qx[in_band], qy[in_band], in_flush[in_band]
        t = w2 - w1
        lam = (t[1] * (qx - w1[0]) - t[0] * (qy - w1[1])) / (t[1] * (o2[0] - w1[0]) - t[0] * (o2[1] - w1[1]))
        ew = lam * e.s[-1] + (1 - lam) * e.s[0]  # signed distance from the edge, + outward
        cur = d[sub]
        regular = _table(ew, e.s, e.r, cur)
        # convex corner, beyond the flush band: round the wall about the nearer end vertex.
        # Past the rounding CML starts from the base recess (then the min rule), so a point
        # painted deeper than the base there is raised to it; this is Quick4's behaviour.
        rho = np.minimum(np.hypot(qx - w1[0], qy - w1[1]), np.hypot(qx - w2[0], qy - w2[1]))
        corner = _table(rho, e.s - e.s[0], e.r, np.full(cur.shape, float(base)))
        val = np.where(in_flush, regular, corner)
        d[sub] = np.where(ew > _WALL_OUTSIDE_TOL * L, np.minimum(val, cur), val)


def cml_recess(rail: CMLRail) -> _CMLSurface:
    """The surface depth map d(x_m, y_m) [m] of ``rail`` as CML Air computes it (vectorized).

    Base recess; rails painted in file order (the last listed wins; even-odd test, boundary
    inside; ramps are the plane through their vertices 1-3); wall profiles of flat rails
    shallower than the base recess, last rail first (mitred band, wall value replaces the
    depth inside the polygon and can only raise it outside, convex corners rounded about the
    edge's end vertices); the leading-edge taper (only deepens); then crown, camber and twist
    subtracted.  CML's removal of colinear rail vertices is reproduced.  User-defined
    geometry files raise NotImplementedError.
    """
    return _CMLSurface(rail)


# ---------------------------------------------------------------------------------------
# Slider


def _resolve(rail_path, run_path):
    rail_path = Path(rail_path)
    if rail_path.is_dir():
        folder = rail_path
        found = {p.name.lower(): p for p in folder.iterdir()}
        if "rail.dat" not in found:
            raise FileNotFoundError(f"no rail.dat in {str(folder)!r}")
        rail_path = found["rail.dat"]
        if run_path is None and "run.dat" in found:
            run_path = found["run.dat"]
    return rail_path, (Path(run_path) if run_path is not None else None)


def read_cml(rail_path, run_path=None) -> tuple[Slider, CMLRail, CMLRun | None]:
    """Read CML Air files into a :class:`Slider`, and return the parsed files too.

    ``rail_path`` may be a folder: then its ``rail.dat`` and, if ``run_path`` is not given,
    its ``run.dat`` (when present) are read.  Without run.dat the conditions are
    ``Conditions()``.  The slider is named after the folder (for a file called rail.dat)
    or the file.  Its ``transducer_m`` is the first POI (CML's "H(1)") when it lies on the
    slider, else the trailing-edge centre; ``pivot_m`` is the geometric centre plus the
    pivot offsets.  POIs and the disk's radius/rpm/skew stay on the returned
    :class:`CMLRail` / :class:`CMLRun`.  Features Conditions does not carry (contact,
    extra cases, ...) are listed in a :class:`CMLWarning`; ones that would change what it
    does carry (unsupported slip model, suspension stiffness, humidity) raise
    NotImplementedError.
    """
    rail_path, run_path = _resolve(rail_path, run_path)
    rail = read_rail(rail_path)
    run = read_run(run_path) if run_path is not None else None
    surface = cml_recess(rail)
    L, W = rail.length_m, rail.width_m
    conditions = Conditions()
    pivot = (L / 2, W / 2)
    notes = []
    if run is not None:
        conditions = run.conditions()
        pivot = (L / 2 + run.pivot_offset_x_m, W / 2 + run.pivot_offset_y_m)
        if not (0 <= pivot[0] <= L and 0 <= pivot[1] <= W):
            raise SliderFormatError(f"{run.path}: the pivot {pivot} m (centre + offsets) lies outside the "
                                    "slider; physics.Slider cannot represent it")
        dropped = run.dropped_features()
        if dropped:
            warnings.warn(f"{run.path}: not carried by physics.Conditions: {'; '.join(dropped)}",
                          CMLWarning, stacklevel=2)
        radius, skew, rpm, _ = run.first_case()
        notes.append(f"disk R = {radius * 1e3:g} mm, skew {skew:g} deg, {rpm:g} rpm")
    for source, messages in ((rail.path, rail.messages), (run and run.path, run.messages if run else ())):
        for msg in messages:
            warnings.warn(f"{source}: CML: {msg}", CMLWarning, stacklevel=2)
    pois = rail.pois_m
    transducer = pois[0] if pois and 0 <= pois[0][0] <= L and 0 <= pois[0][1] <= W else (L, W / 2)
    notes.append("POIs (mm): " + ", ".join(f"({x * 1e3:g}, {y * 1e3:g})" for x, y in pois))
    name = rail_path.parent.resolve().name if rail_path.name.lower() == "rail.dat" else rail_path.stem
    sources = str(rail_path) + (f" + {run_path}" if run_path is not None else "")
    try:
        slider = Slider(
            name=name, length_m=L, width_m=W, thickness_m=rail.thickness_m, base_recess_m=rail.base_recess_m,
            transducer_m=transducer, pivot_m=pivot, conditions=conditions, recess_fn=surface,
            step_edges_m=tuple(map(tuple, surface.step_edges().tolist())),
            description=f"CML Air {sources}: {rail.title}; " + "; ".join(notes))
    except ValueError as exc:
        raise SliderFormatError(f"{sources}: physics.Slider cannot represent this slider: {exc}") from None
    return slider, rail, run


def poi_heights_nm(slider: Slider, h_te_nm: float, pitch_urad: float, roll_urad: float, pois_m) -> list[float]:
    """Spacing (nm) at points of interest (x, y) in m, by CML's POI arithmetic: the ABS
    reference plane at the attitude (h at the trailing-edge centre, pitch, roll) plus the
    local depth of ``slider`` (no thermal protrusion)."""
    L, W = slider.length_m, slider.width_m
    x = np.array([p[0] for p in pois_m], float)
    y = np.array([p[1] for p in pois_m], float)
    h = h_te_nm * 1e-9 + pitch_urad * 1e-6 * (L - x) - roll_urad * 1e-6 * (y - W / 2) + slider.recess(x, y)
    return [float(v) for v in h * 1e9]


def slider_from_cml(rail_path, run_path=None) -> Slider:
    """A :class:`Slider` from CML Air files (see :func:`read_cml`)."""
    return read_cml(rail_path, run_path)[0]


# ---------------------------------------------------------------------------------------
# writing


def _num(v) -> str:
    return str(v) if isinstance(v, (int, np.integer)) and not isinstance(v, bool) else repr(float(v))


def _line(*values) -> str:
    return " ".join(_num(v) for v in values)


def _ascii(text: str) -> str:
    return " ".join(text.split()).encode("ascii", "replace").decode("ascii")


def write_rail(rail: CMLRail, path) -> Path:
    """Write ``rail`` as a CML rail.dat (ASCII, one value line per record)."""
    n_poi = len(rail.poi_x_m)
    if len(rail.poi_y_m) != n_poi or not MIN_POIS <= n_poi <= MAX_POIS:
        raise ValueError(f"CML needs {MIN_POIS}..{MAX_POIS} POIs with x and y, got {n_poi} x and "
                         f"{len(rail.poi_y_m)} y")
    out = [_ascii(rail.title) or "CML rail.dat", "xl(m) yl(m) zl(m)",
           _line(rail.length_m, rail.width_m, rail.thickness_m), _line(len(rail.rails), len(rail.walls))]
    for poly in rail.rails:
        out.append(_line(len(poly.vertices_m), int(poly.istep)))
        out += [_line(x, y, int(iw)) for (x, y), iw in zip(poly.vertices_m, poly.wall_indices)]
        out.append(_line(*poly.depths_m))
    if rail.walls:
        out.append(_line(*(len(w.distances_m) for w in rail.walls)))
        for w in rail.walls:
            out += [_line(*w.distances_m), _line(*w.depths_m)]
    out += [_line(rail.taper_length_m, rail.taper_angle_rad, rail.base_recess_m),
            _line(rail.crown_m, rail.camber_m, rail.twist_m), _line(*rail.poi_x_m), _line(*rail.poi_y_m)]
    path = Path(path)
    path.write_text("\n".join(out) + "\n", encoding="ascii", newline="\n")
    return path


def write_run(run: CMLRun, path) -> Path:
    """Write ``run`` as a CML run.dat in the standard Quick4 layout (ASCII).  Sections of
    modified solvers (``extra_sections``) are not written: the standard solver rejects them."""
    r = run
    ialt = len(r.altitudes_m)
    out = [_ascii(r.title) or "CML run.dat", "written by physics.cml", "*****Solution Control*****",
           "istiff isolv ioldgrid iadpt isave", _line(r.istiff, r.isolv, r.ioldgrid, r.iadpt, r.isave),
           "*****Initial Attitude*****", "hm(m) pitch(rad) roll(rad)", _line(r.hm_m, r.pitch_rad, r.roll_rad),
           "*****Runs*****"]
    if r.radii_sort is None:
        out += ["irad irpm ialt", _line(len(r.radii_m), len(r.rpms), ialt)]
    else:
        out += ["irad irpm ialt sort", _line(len(r.radii_m), len(r.rpms), ialt, r.radii_sort)]
    out += ["radii(m)", _line(*r.radii_m), "skews(deg)", _line(*r.skews_deg), "rpm", _line(*r.rpms),
            "altitudes(m)", _line(*r.altitudes_m) if ialt else "0.0",
            "*****Air Parameters*****", "p0(Pa) mfp(m) vis(Pa.s)",
            _line(r.p0_pa, r.mean_free_path_m, r.viscosity_pa_s), "*****Load Parameters*****"]
    susp = (r.suspension_pitch_rad, r.suspension_roll_rad, r.use_stiffness, r.pitch_stiffness_nm_rad,
            r.roll_stiffness_nm_rad)
    if all(s is None for s in susp):
        out += ["f0(kg) xf0(m) yf0(m)", _line(r.load_kg, r.pivot_offset_x_m, r.pivot_offset_y_m),
                "xfs(uNm) yfs(uNm) emax", _line(r.pitch_torque_unm, r.roll_torque_unm, r.emax)]
    else:
        psa, rsa, use, skp, skr = (0 if s is None else s for s in susp)
        out += ["f0(kg) xf0(m) yf0(m) psa(rad) rsa(rad) usestiff",
                _line(r.load_kg, r.pivot_offset_x_m, r.pivot_offset_y_m, float(psa), float(rsa), int(use)),
                "xfs(uNm) yfs(uNm) emax skp skr",
                _line(r.pitch_torque_unm, r.roll_torque_unm, r.emax, float(skp), float(skr))]
    out += ["*****Grid Control*****", "nx ny", _line(r.nx, r.ny), "nsx nsy isymmetry",
            _line(r.nsx, r.nsy, r.isymmetry)]
    for axis, ns, ends, idx, ratios in (("x", r.nsx, r.xnt_m, r.nxt, r.dxr), ("y", r.nsy, r.ynt_m, r.nyt, r.dyr)):
        out += [f"{axis}nt(2..ns{axis})", _line(*ends) if ns > 1 else "",
                f"n{axis}t(2..ns{axis})", _line(*idx) if ns > 1 else "", f"d{axis}r", _line(*ratios)]
    out += ["*****Adaptive Grid*****", "difmax_x decay_x ipmax_x iadaptMode_x",
            _line(r.difmax_x, r.decay_x, r.ipmax_x, r.iadapt_mode_x), "difmax_y decay_y ipmax_y",
            _line(r.difmax_y, r.decay_y, r.ipmax_y)]
    for axis, regions in (("X", r.x_refinement), ("Y", r.y_refinement)):
        a = axis.lower()
        out += [f"*****Mesh Refinement {axis}*****", f"n{a}mr", _line(len(regions)),
                f"{a}ginit {a}gend rlevel{a}"] + [_line(*reg) for reg in regions]
    out.append("*****Reynolds Equation*****")
    rey = [r.idisc, r.iqpo, r.akmax, r.slip_beta, r.slip_gamma, r.accom]
    names = "idisc iqpo akmax slip_beta slip_gamma accom"
    if r.max_mg_nest is not None:
        rey.append(r.max_mg_nest)
        names += " max_mg_nest"
    out += [names, _line(*rey), "*****Partial Contact*****"]
    if r.ahc_j is None and r.bhc_jm6 is None:
        out += ["icmod rsik cta", _line(r.icmod, r.rsik_m, r.cta_m2)]
    else:
        out += ["icmod rsik cta ahc bhc",
                _line(r.icmod, r.rsik_m, r.cta_m2, r.ahc_j or 0.0, r.bhc_jm6 or 0.0)]
    out += ["rasp eyoung ydst elecpot", _line(r.rasp_m, r.eyoung_pa, r.ydst_pa, r.elecpot_v),
            "frcoe pratio", _line(r.frcoe, r.pratio), "*****Sensitivities*****", "crninc cbrinc twstinc",
            _line(r.crown_inc_m, r.camber_inc_m, r.twist_inc_m), "tlnginc tanginc sldinc",
            _line(r.taper_length_inc_m, r.taper_angle_inc_rad, r.load_inc_kg), "ptqinc(uNm) rtqinc(uNm) rcsinc",
            _line(r.pitch_torque_inc_unm, r.roll_torque_inc_unm, r.recess_inc_m), "iwscale", _line(r.iwscale),
            "*****Additional Parameters*****", "output_shear use_imf do_humidity humidity temperature standard_air",
            _line(r.output_shear, r.use_imf, int(r.do_humidity), r.humidity_pct, r.temperature_c,
                  int(r.standard_air)),
            "*****End of Input Data*****"]
    path = Path(path)
    path.write_text("\n".join(out) + "\n", encoding="ascii", newline="\n")
    return path


def _save_pois(slider: Slider) -> list[tuple[float, float]]:
    """The four POIs :func:`save_cml` writes: the transducer, then the trailing edge of the
    pad it sits on (the last region containing it) at the transducer's y and at the pad's
    two trailing corners, nudged 1e-8 L inside (CML's POI heights include the local depth:
    points at x = L would read the recess behind the pad).  A transducer on no region:
    the trailing-edge centre and the slider's two trailing corners."""
    L, W = slider.length_m, slider.width_m
    tx, ty = slider.transducer_m
    eps = 1e-8 * L
    pads = [r for r in slider.regions if bool(r.contains(np.array(tx), np.array(ty)))]
    if pads:
        poly = np.asarray(pads[-1].polygon, float)
        x_te, y_lo, y_hi = poly[:, 0].max() - eps, poly[:, 1].min() + eps, poly[:, 1].max() - eps
        pts = [(x_te, ty), (x_te, y_lo), (x_te, y_hi)]
        depth = float(slider.recess(np.array(tx), np.array(ty)))
        xs, ys = np.array([p[0] for p in pts]), np.array([p[1] for p in pts])
        if np.allclose(slider.recess(xs, ys), depth, rtol=0, atol=1e-12):
            return [(tx, ty), *pts]
    return [(tx, ty), (L, W / 2), (L, 0.0), (L, W)]


def save_cml(slider: Slider, directory) -> Path:
    """Write ``slider`` (a region slider) as ``rail.dat`` and ``run.dat`` in ``directory``.

    Regions become flat rails (istep 1, no walls) in painting order, with the base recess,
    no taper, crown, camber or twist.  POIs: the transducer, then three points on the
    trailing edge of its pad (:func:`_save_pois`; CML reads at least 4).  The disk: the conditions'
    ``disk_radius_m``, or for a uniform-speed slider ``SAVE_DISK_RADIUS_M`` (10 m), with
    the rpm that gives the slider's speed there (at 10 m the velocity varies by ~1e-5
    across the slider) and CML skew = -skew_deg (see
    :meth:`CMLRun.conditions`); the file's own air (``standard_air 0``), load in kg-force
    (gf / 1000), pivot offsets from the centre, static torques in µN m.  Returns the folder.
    """
    if slider.recess_fn is not None:
        raise ValueError(f"slider {slider.name!r} is defined by recess_fn; only region sliders can be "
                         "written as CML rails (write its CMLRail with write_rail instead)")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    L, W = slider.length_m, slider.width_m
    c = slider.conditions
    # a rotating-disk slider keeps its radius; a uniform-speed one goes far out on the disk
    radius = c.disk_radius_m if c.disk_radius_m is not None else SAVE_DISK_RADIUS_M
    pois = _save_pois(slider)
    rail = CMLRail(
        length_m=L, width_m=W, thickness_m=slider.thickness_m, base_recess_m=slider.base_recess_m,
        rails=tuple(CMLPolygon(tuple(map(tuple, reg.polygon)), (0,) * len(reg.polygon), 1, (reg.recess_m,))
                    for reg in slider.regions),
        poi_x_m=tuple(p[0] for p in pois), poi_y_m=tuple(p[1] for p in pois),
        title=f"CML Version 4.032 rail.dat ({slider.name}, written by physics.cml)")
    slip = {"fk": 3, "first_order": 1, "continuum": 0}[c.slip]
    run = CMLRun(
        title=f"CML Version 4.032 run.dat ({slider.name}, written by physics.cml)",
        radii_m=(radius,), skews_deg=(-c.skew_deg if c.skew_deg else 0.0,),
        rpms=(c.speed_m_s * 60 / (2 * math.pi * radius),),
        p0_pa=c.ambient_pressure_pa, mean_free_path_m=c.mean_free_path_m, viscosity_pa_s=c.viscosity_pa_s,
        load_kg=c.load_gf / 1e3, pivot_offset_x_m=slider.pivot_m[0] - L / 2,
        pivot_offset_y_m=slider.pivot_m[1] - W / 2, pitch_torque_unm=c.pitch_static_torque_n_m * 1e6,
        roll_torque_unm=c.roll_static_torque_n_m * 1e6, iqpo=slip, standard_air=False,
        use_imf=int(bool(c.imf_a_j or c.imf_b_jm6)), ahc_j=c.imf_a_j, bhc_jm6=c.imf_b_jm6)
    write_rail(rail, directory / "rail.dat")
    write_run(run, directory / "run.dat")
    return directory


def regions_slider_from_cml(rail_path, run_path=None) -> Slider:
    """The CML slider as a *region* slider (the JSON form), for ``python -m physics convert``.

    Only flat rails over a base recess translate into regions exactly; ramp rails, wall
    profiles, taper, crown, camber, twist and user geometry do not, and raise
    ``ValueError`` naming them (use :func:`slider_from_cml`, which honours them all)."""
    from .slider import Region

    slider, rail, _ = read_cml(rail_path, run_path)
    bad = []
    if any(r.is_ramp for r in rail.rails):
        bad.append("ramp rails")
    if rail.walls and any(i and i <= len(rail.walls) for r in rail.rails for i in r.wall_indices):
        bad.append("wall profiles")
    for name, v in (("taper", rail.taper_depth_m), ("crown", rail.crown_m), ("camber", rail.camber_m),
                    ("twist", rail.twist_m)):
        if v:
            bad.append(name)
    if rail.user_geometry_files:
        bad.append("user geometry files")
    if bad:
        raise ValueError(f"{rail.path or 'rail.dat'}: cannot be written as JSON regions: it has {', '.join(bad)}")
    regions = tuple(Region(name=f"rail {k + 1}", recess_m=r.depth_m, polygon=tuple(r.vertices_m))
                    for k, r in enumerate(rail.rails))
    return Slider(name=slider.name, length_m=slider.length_m, width_m=slider.width_m,
                  thickness_m=slider.thickness_m, base_recess_m=rail.base_recess_m, regions=regions,
                  transducer_m=slider.transducer_m, pivot_m=slider.pivot_m, conditions=slider.conditions,
                  description=f"converted from {rail.path or 'rail.dat'}")
