"""Slider geometry, operating conditions and the JSON slider format.

Coordinates are SI inside: x (m) from the leading edge (x = 0) to the trailing edge
(x = L), y (m) across the width (0..B).  A *recess* is the depth (m) of the slider
surface below the air-bearing-surface (ABS) plane, so positive recess means farther
from the disk.  The JSON format (see ``physics/sliders/femto-public.json``) uses mm and
nm; :func:`load_slider` converts once, here.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from .slip import check_model

GF = 9.80665e-3  # newtons per gram-force

Array = np.ndarray
RecessFn = Callable[[Array, Array], Array]


def _positive(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")


def _finite(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value)):
        raise ValueError(f"{name} must be a finite number, got {value!r}")


@dataclass(frozen=True)
class Conditions:
    """Operating conditions (SI).

    ``speed_m_s`` is the disk speed under the slider's geometric centre; with ``skew_deg``
    != 0 the disk velocity there is (U cos skew, U sin skew).  By default the disk moves
    uniformly under the slider; with ``disk_radius_m`` (the radius of the slider centre) it
    rotates, and the local velocity varies over the slider (:meth:`velocity_field`), as in
    CML Air.  Static torques (N m) are applied about the
    pivot in the sense that increases pitch and roll.  ``slip`` is one of ``"fk"``
    (Fukui–Kaneko, default), ``"first_order"`` or ``"continuum"``.
    """

    speed_m_s: float = 15.0
    skew_deg: float = 0.0
    ambient_pressure_pa: float = 101325.0
    mean_free_path_m: float = 63.5e-9
    viscosity_pa_s: float = 1.806e-5
    load_n: float = 2.0 * GF
    pitch_static_torque_nm: float = 0.0
    roll_static_torque_nm: float = 0.0
    slip: str = "fk"
    disk_radius_m: float | None = None

    def __post_init__(self):
        _positive("speed_m_s", self.speed_m_s)
        _finite("skew_deg", self.skew_deg)
        if abs(self.skew_deg) >= 90:
            raise ValueError(f"skew_deg must be within (-90, 90), got {self.skew_deg!r}")
        _positive("ambient_pressure_pa", self.ambient_pressure_pa)
        _positive("mean_free_path_m", self.mean_free_path_m)
        _positive("viscosity_pa_s", self.viscosity_pa_s)
        _positive("load_n", self.load_n)
        _finite("pitch_static_torque_nm", self.pitch_static_torque_nm)
        _finite("roll_static_torque_nm", self.roll_static_torque_nm)
        check_model(self.slip)
        if self.disk_radius_m is not None:
            _positive("disk_radius_m", self.disk_radius_m)

    @property
    def load_gf(self) -> float:
        return self.load_n / GF

    def with_load_gf(self, load_gf: float) -> "Conditions":
        _positive("load_gf", load_gf)
        return dataclasses.replace(self, load_n=load_gf * GF)

    @property
    def velocity_m_s(self) -> tuple[float, float]:
        """Disk velocity (U, V) at the slider's geometric centre (m/s)."""
        s = math.radians(self.skew_deg)
        return self.speed_m_s * math.cos(s), self.speed_m_s * math.sin(s)

    @property
    def rpm(self) -> float | None:
        if self.disk_radius_m is None:
            return None
        return self.speed_m_s / self.disk_radius_m * 60 / (2 * math.pi)

    def velocity_field(self, x_m, y_m, length_m: float, width_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Disk velocity (U, V) (m/s) at slider points (x_m, y_m).

        Uniform (``velocity_m_s``) by default.  With ``disk_radius_m`` (the radius of the
        slider's geometric centre) the disk is a rigid rotation at
        Omega = speed / radius about its centre, placed as in CML Air so that the centre
        velocity is ``velocity_m_s``: U = Omega (R cos skew + dy), V = Omega (R sin skew - dx),
        dx, dy measured from the geometric centre (the y = B side runs faster: outer side)."""
        x = np.asarray(x_m, float)
        y = np.asarray(y_m, float)
        u0, v0 = self.velocity_m_s
        if self.disk_radius_m is None:
            return np.full(np.broadcast(x, y).shape, u0), np.full(np.broadcast(x, y).shape, v0)
        om = self.speed_m_s / self.disk_radius_m
        return u0 + om * (y - width_m / 2), v0 - om * (x - length_m / 2)


@dataclass(frozen=True)
class Region:
    """A polygon painted at one recess depth (m) below the ABS plane."""

    name: str
    recess_m: float
    polygon: tuple[tuple[float, float], ...]

    def contains(self, x: Array, y: Array) -> Array:
        """Even–odd point-in-polygon test; points on an edge may fall either way."""
        inside = np.zeros(np.broadcast(x, y).shape, dtype=bool)
        pts = self.polygon
        n = len(pts)
        for k in range(n):
            x1, y1 = pts[k]
            x2, y2 = pts[(k + 1) % n]
            if y1 == y2:
                continue
            crosses = (y1 > y) != (y2 > y)
            xc = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
            inside ^= crosses & (x < xc)
        return inside


@dataclass(frozen=True)
class Protrusion:
    """Thermal protrusion shape: TP * b((x-x0)/ax) * b((y-y0)/ay), b(s) = (1-s^2)^3.

    ``center_m`` (x0, y0) and ``half_width_m`` (ax, ay) describe the base profile (case B);
    a width ``scale`` multiplies ax and ay together (case I = steepened_scale,
    J = flattened_scale), keeping the peak.  ``base_peak_m`` is informational.
    """

    center_m: tuple[float, float]
    half_width_m: tuple[float, float]
    base_peak_m: float = 0.0
    steepened_scale: float = 0.8
    flattened_scale: float = 1.25

    def shape(self, x: Array, y: Array, scale: float = 1.0) -> Array:
        """Unit-peak protrusion shape at (x, y) in m for a width scale factor."""
        _positive("protrusion width scale", scale)
        sx = (np.asarray(x) - self.center_m[0]) / (self.half_width_m[0] * scale)
        sy = (np.asarray(y) - self.center_m[1]) / (self.half_width_m[1] * scale)
        bx = np.where(np.abs(sx) < 1, (1 - sx**2) ** 3, 0.0)
        by = np.where(np.abs(sy) < 1, (1 - sy**2) ** 3, 0.0)
        return bx * by

    def scale_for(self, profile) -> float:
        """Width scale of a named profile ``"B"``, ``"I"``, ``"J"`` or a float."""
        if isinstance(profile, str):
            table = {"B": 1.0, "I": self.steepened_scale, "J": self.flattened_scale}
            if profile.upper() not in table:
                raise ValueError(f"unknown protrusion profile {profile!r}; use 'B', 'I', 'J' or a float")
            return table[profile.upper()]
        scale = float(profile)
        _positive("protrusion width scale", scale)
        return scale


@dataclass(frozen=True, eq=False)
class Slider:
    """A slider: outline, recess map, transducer, pivot, protrusion and conditions.

    The recess map is either ``regions`` painted in order (later over earlier) over
    ``base_recess_m``, or a user function ``recess_fn(x_m, y_m) -> recess_m`` (arrays).
    ``edges_x_m`` / ``edges_y_m`` list extra lines where the recess steps (the grid puts
    lines there); for region sliders they are taken from the polygon vertices.
    """

    name: str
    length_m: float
    width_m: float
    thickness_m: float
    base_recess_m: float = 0.0
    regions: tuple[Region, ...] = ()
    transducer_m: tuple[float, float] | None = None
    pivot_m: tuple[float, float] | None = None
    protrusion: Protrusion | None = None
    conditions: Conditions = field(default_factory=Conditions)
    recess_fn: RecessFn | None = None
    edges_x_m: tuple[float, ...] = ()
    edges_y_m: tuple[float, ...] = ()
    description: str = ""

    def __post_init__(self):
        _positive("length_m", self.length_m)
        _positive("width_m", self.width_m)
        _positive("thickness_m", self.thickness_m)
        _finite("base_recess_m", self.base_recess_m)
        if self.regions and self.recess_fn is not None:
            raise ValueError("give either regions or recess_fn, not both")
        if self.pivot_m is None:
            object.__setattr__(self, "pivot_m", (self.length_m / 2, self.width_m / 2))
        if self.transducer_m is None:
            object.__setattr__(self, "transducer_m", (self.length_m, self.width_m / 2))
        for label, pt in (("pivot_m", self.pivot_m), ("transducer_m", self.transducer_m)):
            if not (0 <= pt[0] <= self.length_m and 0 <= pt[1] <= self.width_m):
                raise ValueError(f"{label} {pt} lies outside the slider")

    def recess(self, x: Array, y: Array) -> Array:
        """Recess depth (m) below the ABS plane at points (x, y) in m."""
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        if self.recess_fn is not None:
            return np.broadcast_to(np.asarray(self.recess_fn(x, y), float), x.shape).copy()
        out = np.full(x.shape, float(self.base_recess_m))
        for region in self.regions:
            out[region.contains(x, y)] = region.recess_m
        return out

    def feature_lines(self) -> tuple[np.ndarray, np.ndarray]:
        """x and y lines (m) where the recess steps: region vertices and user edges."""
        xs = list(self.edges_x_m)
        ys = list(self.edges_y_m)
        for region in self.regions:
            xs += [p[0] for p in region.polygon]
            ys += [p[1] for p in region.polygon]
        xs = np.array([v for v in xs if 0 < v < self.length_m])
        ys = np.array([v for v in ys if 0 < v < self.width_m])
        return np.unique(xs), np.unique(ys)

    def protrusion_map(self, profile="B") -> Callable[[Array, Array], Array]:
        """Unit-peak protrusion shape function for ``profile`` (name, scale or callable)."""
        if callable(profile):
            return profile
        if self.protrusion is None:
            raise ValueError(f"slider {self.name!r} has no protrusion block")
        scale = self.protrusion.scale_for(profile)
        return lambda x, y: self.protrusion.shape(x, y, scale)

    def replace(self, **changes) -> "Slider":
        return dataclasses.replace(self, **changes)

    def to_json_dict(self) -> dict:
        """The JSON slider format (mm, nm) for region sliders."""
        if self.recess_fn is not None:
            raise ValueError("a slider defined by recess_fn cannot be written as regions")
        c = self.conditions
        out = {
            "name": self.name,
            "description": self.description,
            "length_mm": self.length_m * 1e3,
            "width_mm": self.width_m * 1e3,
            "thickness_mm": self.thickness_m * 1e3,
            "base_recess_nm": self.base_recess_m * 1e9,
            "regions": [
                {"name": r.name, "recess_nm": r.recess_m * 1e9,
                 "polygon": [[px * 1e3, py * 1e3] for px, py in r.polygon]}
                for r in self.regions
            ],
            "transducer_mm": [v * 1e3 for v in self.transducer_m],
            "pivot_mm": [v * 1e3 for v in self.pivot_m],
            "operating": {
                "disk_speed_m_s": c.speed_m_s,
                "skew_deg": c.skew_deg,
                "ambient_pressure_pa": c.ambient_pressure_pa,
                "mean_free_path_nm": c.mean_free_path_m * 1e9,
                "viscosity_pa_s": c.viscosity_pa_s,
                "load_gf": c.load_gf,
                "pitch_static_torque_uNm": c.pitch_static_torque_nm * 1e6,
                "roll_static_torque_uNm": c.roll_static_torque_nm * 1e6,
                "slip": c.slip,
                **({"disk_radius_mm": c.disk_radius_m * 1e3} if c.disk_radius_m is not None else {}),
            },
        }
        if self.protrusion is not None:
            p = self.protrusion
            out["protrusion"] = {
                "center_mm": [v * 1e3 for v in p.center_m],
                "half_width_mm": [v * 1e3 for v in p.half_width_m],
                "base_peak_nm": p.base_peak_m * 1e9,
                "steepened_scale": p.steepened_scale,
                "flattened_scale": p.flattened_scale,
            }
        return out


def recess_from_array(x_m: Sequence[float], y_m: Sequence[float], recess_m: Array) -> RecessFn:
    """A recess function that interpolates a tabulated map ``recess_m[i, j]`` at
    (x_m[i], y_m[j]) bilinearly (use it as ``Slider(recess_fn=...)``)."""
    from scipy.interpolate import RegularGridInterpolator

    table = np.asarray(recess_m, float)
    if table.shape != (len(x_m), len(y_m)):
        raise ValueError(f"recess_m has shape {table.shape}, expected {(len(x_m), len(y_m))}")
    interp = RegularGridInterpolator((np.asarray(x_m, float), np.asarray(y_m, float)), table,
                                     bounds_error=False, fill_value=None)
    return lambda x, y: interp(np.stack([np.ravel(x), np.ravel(y)], -1)).reshape(np.shape(x))


# ---------------------------------------------------------------------------------------
# JSON format


class SliderFormatError(ValueError):
    """A slider file is malformed; the message names the file and the field."""


class _Reader:
    def __init__(self, source: str):
        self.source = source

    def fail(self, where: str, what: str):
        raise SliderFormatError(f"{self.source}: {where}: {what}")

    def get(self, obj: dict, key: str, where: str, kind=float, required=True, default=None):
        if not isinstance(obj, dict):
            self.fail(where, "expected an object")
        if key not in obj:
            if required:
                self.fail(f"{where}.{key}" if where else key, "missing field")
            return default
        value = obj[key]
        label = f"{where}.{key}" if where else key
        if kind is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                self.fail(label, f"expected a finite number, got {value!r}")
            return float(value)
        if kind is str:
            if not isinstance(value, str):
                self.fail(label, f"expected a string, got {value!r}")
            return value
        if kind == "point":
            if (not isinstance(value, (list, tuple)) or len(value) != 2
                    or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in value)):
                self.fail(label, f"expected [x, y] numbers, got {value!r}")
            return float(value[0]), float(value[1])
        return value


def slider_from_dict(data: dict, source: str = "<dict>") -> Slider:
    """Build a Slider from the JSON slider format (mm, nm, gf, uN m)."""
    rd = _Reader(source)
    if not isinstance(data, dict):
        rd.fail("top level", "expected a JSON object")
    mm, nm = 1e-3, 1e-9
    length = rd.get(data, "length_mm", "") * mm
    width = rd.get(data, "width_mm", "") * mm
    thick = rd.get(data, "thickness_mm", "") * mm
    for key, v in (("length_mm", length), ("width_mm", width), ("thickness_mm", thick)):
        if v <= 0:
            rd.fail(key, f"must be > 0, got {v / mm}")
    raw_regions = rd.get(data, "regions", "", kind=list)
    if not isinstance(raw_regions, list):
        rd.fail("regions", "expected a list of regions")
    regions = []
    for k, reg in enumerate(raw_regions):
        where = f"regions[{k}]"
        if isinstance(reg, dict) and isinstance(reg.get("name"), str):
            where += f" ({reg['name']!r})"
        name = rd.get(reg, "name", where, kind=str, required=False, default=f"region {k}")
        depth = rd.get(reg, "recess_nm", where) * nm
        poly = rd.get(reg, "polygon", where, kind=list)
        if not isinstance(poly, list) or len(poly) < 3:
            rd.fail(f"{where}.polygon", f"expected at least 3 [x, y] vertices, got {poly!r}")
        pts = tuple(
            (x * mm, y * mm)
            for x, y in (rd.get({"v": p}, "v", f"{where}.polygon[{i}]", kind="point")
                         for i, p in enumerate(poly))
        )
        area = 0.5 * sum(pts[i][0] * pts[(i + 1) % len(pts)][1] - pts[(i + 1) % len(pts)][0] * pts[i][1]
                         for i in range(len(pts)))
        if area == 0:
            rd.fail(f"{where}.polygon", "has zero area")
        regions.append(Region(name=name, recess_m=depth, polygon=pts))

    protrusion = None
    if "protrusion" in data:
        pr = data["protrusion"]
        center = rd.get(pr, "center_mm", "protrusion", kind="point")
        half = rd.get(pr, "half_width_mm", "protrusion", kind="point")
        if half[0] <= 0 or half[1] <= 0:
            rd.fail("protrusion.half_width_mm", f"must be > 0, got {list(half)}")
        protrusion = Protrusion(
            center_m=(center[0] * mm, center[1] * mm),
            half_width_m=(half[0] * mm, half[1] * mm),
            base_peak_m=rd.get(pr, "base_peak_nm", "protrusion", required=False, default=0.0) * nm,
            steepened_scale=rd.get(pr, "steepened_scale", "protrusion", required=False, default=0.8),
            flattened_scale=rd.get(pr, "flattened_scale", "protrusion", required=False, default=1.25),
        )

    op = data.get("operating", {})
    defaults = Conditions()
    try:
        conditions = Conditions(
            speed_m_s=rd.get(op, "disk_speed_m_s", "operating", required=False, default=defaults.speed_m_s),
            skew_deg=rd.get(op, "skew_deg", "operating", required=False, default=0.0),
            ambient_pressure_pa=rd.get(op, "ambient_pressure_pa", "operating", required=False,
                                       default=defaults.ambient_pressure_pa),
            mean_free_path_m=rd.get(op, "mean_free_path_nm", "operating", required=False,
                                    default=defaults.mean_free_path_m / nm) * nm,
            viscosity_pa_s=rd.get(op, "viscosity_pa_s", "operating", required=False,
                                  default=defaults.viscosity_pa_s),
            load_n=rd.get(op, "load_gf", "operating", required=False, default=defaults.load_gf) * GF,
            pitch_static_torque_nm=rd.get(op, "pitch_static_torque_uNm", "operating", required=False,
                                          default=0.0) * 1e-6,
            roll_static_torque_nm=rd.get(op, "roll_static_torque_uNm", "operating", required=False,
                                         default=0.0) * 1e-6,
            slip=rd.get(op, "slip", "operating", kind=str, required=False, default="fk"),
            disk_radius_m=(None if "disk_radius_mm" not in op
                           else rd.get(op, "disk_radius_mm", "operating") * mm),
        )
    except SliderFormatError:
        raise
    except ValueError as exc:
        rd.fail("operating", str(exc))

    try:
        return Slider(
            name=rd.get(data, "name", "", kind=str, required=False, default=Path(source).stem),
            description=rd.get(data, "description", "", kind=str, required=False, default=""),
            length_m=length,
            width_m=width,
            thickness_m=thick,
            base_recess_m=rd.get(data, "base_recess_nm", "", required=False, default=0.0) * nm,
            regions=tuple(regions),
            transducer_m=tuple(v * mm for v in rd.get(data, "transducer_mm", "", kind="point")),
            pivot_m=tuple(v * mm for v in rd.get(data, "pivot_mm", "", kind="point")),
            protrusion=protrusion,
            conditions=conditions,
        )
    except SliderFormatError:
        raise
    except ValueError as exc:
        rd.fail("slider", str(exc))


def builtin_sliders() -> list[str]:
    """Names of the sliders shipped with the package."""
    folder = resources.files("physics") / "sliders"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".json"))


def load_slider(name_or_path: str | Path = "femto-public", run: str | Path | None = None) -> Slider:
    """Load a slider by built-in name (``"femto-public"``), from a JSON file, or from a CML
    Air ``rail.dat`` (with its ``run.dat`` as ``run`` for the operating conditions; without
    it the slider gets default conditions)."""
    path = Path(name_or_path)
    if path.suffix.lower() == ".dat" or (path.is_dir() and (path / "rail.dat").exists()):
        from .cml import slider_from_cml

        if not path.exists():
            raise FileNotFoundError(f"CML rail file {str(path)!r} does not exist")
        return slider_from_cml(path, run)
    if run is not None:
        raise ValueError("run= is for CML rail.dat sliders; a JSON slider carries its own operating block")
    if path.suffix.lower() == ".json" or path.exists():
        if not path.exists():
            raise FileNotFoundError(f"slider file {str(path)!r} does not exist")
        text, source = path.read_text(encoding="utf-8"), str(path)
    else:
        res = resources.files("physics") / "sliders" / f"{name_or_path}.json"
        if not res.is_file():
            raise ValueError(
                f"unknown slider {str(name_or_path)!r}: not a file, and not one of the built-in "
                f"sliders {builtin_sliders()}"
            )
        text, source = res.read_text(encoding="utf-8"), f"{name_or_path} (built-in)"
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SliderFormatError(f"{source}: not valid JSON: {exc}") from None
    return slider_from_dict(data, source)
