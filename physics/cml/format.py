"""The CML Air file contents as data: :class:`CMLRail`, :class:`CMLRun` (with the
conditions it sets), their parts, CML's standard air and tolerances."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..slider import GF, Conditions, SliderFormatError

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
