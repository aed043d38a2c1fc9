"""The depth map of a CML rail: polygons, wall profiles, ramps, taper, crown, camber
and twist on the slider (:func:`cml_recess`), and its step edges for the grid."""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..slider import SliderFormatError
from .format import (
    _COLINEAR_TOL,
    _PARALLEL_TOL,
    _QUAD_FLAT_TOL,
    _WALL_OUTSIDE_TOL,
    CMLPolygon,
    CMLRail,
    CMLWall,
    CMLWarning,
)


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
