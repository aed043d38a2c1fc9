"""Non-uniform tensor grids for the air-bearing solver, and the step edges on them.

Grid lines are forced onto the axis-parallel step edges of the slider and onto its
transducer and protrusion centre; between those lines nodes follow a density that
clusters them where the pressure varies fastest: at the trailing edge, at the steps (on
sliders with few step lines) and around the transducer.  Edges at other angles get no
line: :func:`split_segments` cuts the solver's flux segments at their exact crossings
with every step edge, so the geometry enters the discretization exactly wherever the
grid lines are.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class GridSettings:
    """Grid sizes and clustering (all dimensionless).

    ``nx``, ``ny`` are the target node counts along the length and width (the generated
    grid has about this many; forced lines may add a few).  Node density is
    ``1 + sum_f a_f exp(-|s - s_f| / w_f)`` in the normalized coordinate s, with features
    f at recess steps (``step_refinement`` a, ``step_width`` w), the trailing edge
    (``trailing_refinement``, ``trailing_width``) and the transducer/protrusion centre
    (``transducer_refinement``, ``transducer_width``).  The steps are the grid lines of
    the axis-parallel step edges; with more than ``step_lines`` of them in a direction
    their amplitude is scaled by ``(step_lines / count)**4``.  A slider with a few long
    steps (femto-public: 7 x and 10 y lines) needs the clustering (without it its default
    grid is 3.5 % off in flying height); on real CML rails with dozens of lines, mostly
    short edges, it pulls the nodes away from the pads and the nearly even grid converges
    much faster (flying-td model 1 at 161 x 121: 9.87 nm against 9.87 nm at 641 x 481,
    while full clustering gave 9.76 nm; docs/cmlair/comparison.md).
    """

    nx: int = 161
    ny: int = 121
    step_refinement: float = 10.0
    step_width: float = 0.01
    step_lines: int = 12
    trailing_refinement: float = 12.0
    trailing_width: float = 0.02
    transducer_refinement: float = 4.0
    transducer_width: float = 0.03

    def __post_init__(self):
        for name in ("nx", "ny"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < 5:
                raise ValueError(f"{name} must be an integer >= 5, got {v!r}")
        if not isinstance(self.step_lines, (int, np.integer)) or self.step_lines < 1:
            raise ValueError(f"step_lines must be an integer >= 1, got {self.step_lines!r}")
        for name in ("step_refinement", "trailing_refinement", "transducer_refinement"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be >= 0, got {v!r}")
        for name in ("step_width", "trailing_width", "transducer_width"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be > 0, got {v!r}")

    def refined(self, factor: float = 2.0) -> "GridSettings":
        """The same clustering with about ``factor`` times as many cells each way."""
        from dataclasses import replace

        return replace(self, nx=int(round((self.nx - 1) * factor)) + 1,
                       ny=int(round((self.ny - 1) * factor)) + 1)


def graded_lines(n: int, fixed: np.ndarray, features: list[tuple[float, float, float]]) -> np.ndarray:
    """About ``n`` points on [0, 1] containing 0, 1 and every point of ``fixed``.

    ``features`` are (position, amplitude, width) of the density bumps.  Cells are
    shared between the intervals of ``fixed`` in proportion to the integrated density,
    and placed inside each interval at equal increments of that integral.
    """
    s = np.linspace(0.0, 1.0, 20001)
    rho = np.ones_like(s)
    for pos, amp, width in features:
        rho += amp * np.exp(-np.abs(s - pos) / width)
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (rho[1:] + rho[:-1]) * np.diff(s))])
    breaks = np.unique(np.concatenate([[0.0, 1.0], np.clip(fixed, 0.0, 1.0)]))
    # merge breakpoints closer than 2 % of a mean cell (they would make degenerate cells;
    # the edge a dropped line was on is still exact: the flux segments are cut there)
    keep = np.concatenate([[True], np.diff(breaks) > 0.02 / max(n - 1, 1)])
    breaks = breaks[keep]
    breaks[-1] = 1.0
    cb = np.interp(breaks, s, cum)
    share = np.diff(cb)
    target = n - 1

    def counts(c):
        return np.maximum(1, np.round(share / c)).astype(int)

    lo, hi = 1e-9 * cum[-1], 2 * cum[-1]
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if counts(mid).sum() > target:
            lo = mid
        else:
            hi = mid
    k = counts(hi)
    pts = [np.array([0.0])]
    for i, m in enumerate(k):
        levels = np.linspace(cb[i], cb[i + 1], m + 1)[1:]
        seg = np.interp(levels, cum, s)
        seg[-1] = breaks[i + 1]
        pts.append(seg)
    return np.concatenate(pts)


def make_grid(slider, settings: GridSettings | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Node coordinates (x_m, y_m) for ``slider``: 1-D increasing arrays including the
    slider edges, all recess steps, the transducer and the protrusion centre."""
    settings = settings or GridSettings()
    L, B = slider.length_m, slider.width_m
    ex, ey = slider.feature_lines()
    tx, ty = slider.transducer_m
    fx = [tx / L]
    fy = [ty / B]
    if slider.protrusion is not None:
        fx.append(slider.protrusion.center_m[0] / L)
        fy.append(slider.protrusion.center_m[1] / B)
    fx = np.array([v for v in fx if 0 < v < 1])
    fy = np.array([v for v in fy if 0 < v < 1])
    g = settings
    # the pressure peak sits at the trailing edge of the last pad, which may end a few
    # micrometres before the slider's edge: cluster there
    edges = slider.step_edges()
    ends_x = np.concatenate([edges[:, 0], edges[:, 2]])
    ends_x = ends_x[(ends_x > 0.9 * L) & (ends_x < L)]
    te = ends_x.max() / L if ends_x.size else 1.0
    amp_x = g.step_refinement * min(1.0, g.step_lines / max(len(ex), 1)) ** 4
    amp_y = g.step_refinement * min(1.0, g.step_lines / max(len(ey), 1)) ** 4
    feat_x = [(te, g.trailing_refinement, g.trailing_width)]
    feat_x += [(v, amp_x, g.step_width) for v in ex / L]
    feat_x += [(v, g.transducer_refinement, g.transducer_width) for v in fx]
    # y lengths are normalized by B; widths are given relative to L, so rescale
    r = L / B
    feat_y = [(v, amp_y, g.step_width * r) for v in ey / B]
    feat_y += [(v, g.transducer_refinement, g.transducer_width * r) for v in fy]
    x = graded_lines(g.nx, np.concatenate([ex / L, fx]), feat_x) * L
    y = graded_lines(g.ny, np.concatenate([ey / B, fy]), feat_y) * B
    return x, y


# ---------------------------------------------------------------------------------------
# geometry on the grid: flux segments cut at the step edges

def _line_crossings(edges: np.ndarray, levels: np.ndarray, horizontal: bool) -> tuple[np.ndarray, np.ndarray]:
    """Where straight ``edges`` (k, 4) = (x1, y1, x2, y2) cross the lines y = level
    (``horizontal``) or x = level: (line index, coordinate along the line).  Edges lying
    along a line do not cross it."""
    if not len(edges) or not len(levels):
        return np.zeros(0, int), np.zeros(0)
    if horizontal:
        u1, v1, u2, v2 = edges[:, 0], edges[:, 1], edges[:, 2], edges[:, 3]
    else:
        v1, u1, v2, u2 = edges[:, 0], edges[:, 1], edges[:, 2], edges[:, 3]
    lo, hi = np.minimum(v1, v2), np.maximum(v1, v2)
    slanted = hi > lo
    u1, v1, u2, v2, lo, hi = (a[slanted] for a in (u1, v1, u2, v2, lo, hi))
    order = np.argsort(levels)
    sorted_levels = levels[order]
    first = np.searchsorted(sorted_levels, lo, "left")
    last = np.searchsorted(sorted_levels, hi, "right")
    counts = last - first
    if counts.sum() == 0:
        return np.zeros(0, int), np.zeros(0)
    edge = np.repeat(np.arange(len(lo)), counts)
    offset = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    line = order[first[edge] + offset]
    s = (levels[line] - v1[edge]) / (v2[edge] - v1[edge])
    return line, u1[edge] + s * (u2[edge] - u1[edge])


@dataclass(frozen=True)
class Pieces:
    """Flux segments cut into pieces at the step edges (see :func:`split_segments`).

    Ordered by ``rank`` (the piece's place along its segment) then segment: the first n
    pieces are the first piece of every one of the n segments in order, then every
    segment's second piece, and so on.  ``start`` and ``stop`` are fractions of the
    segment, (``x_m``, ``y_m``) the piece midpoints and ``recess_m`` the recess there."""

    segment: np.ndarray
    rank: np.ndarray
    start: np.ndarray
    stop: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    recess_m: np.ndarray

    @property
    def fraction(self) -> np.ndarray:
        return self.stop - self.start


def _crossings(edges, horizontal, level, start, stop, min_fraction):
    """(segment, fraction) of the crossings of ``edges`` with the segments, sorted."""
    seg_all, t_all = [], []
    for hor in (True, False):
        idx = np.nonzero(horizontal == hor)[0]
        if not idx.size:
            continue
        levels, line_of = np.unique(level[idx], return_inverse=True)
        line, pos = _line_crossings(edges, levels, hor)
        if not line.size:
            continue
        # the segment holding each crossing: the last one of its line starting before it
        # (one sorted key: line number + start mapped into [0, 0.5])
        scale = 0.25 / (np.abs(np.concatenate([start[idx], stop[idx], pos])).max() + 1e-300)
        order = np.lexsort((start[idx], line_of))
        keys = line_of[order] + (start[idx][order] * scale + 0.25)
        j = np.searchsorted(keys, line + (pos * scale + 0.25), "right") - 1
        ok = j >= np.searchsorted(line_of[order], line, "left")
        seg = idx[order[np.clip(j, 0, len(order) - 1)]]
        t = (pos - start[seg]) / (stop[seg] - start[seg])
        ok &= (t > min_fraction) & (t < 1 - min_fraction)
        seg_all.append(seg[ok])
        t_all.append(t[ok])
    seg = np.concatenate(seg_all) if seg_all else np.zeros(0, int)
    t = np.concatenate(t_all) if t_all else np.zeros(0)
    k = np.lexsort((t, seg))
    seg, t = seg[k], t[k]
    keep = np.ones(seg.size, bool)  # merge crossings closer than min_fraction
    keep[1:] = (seg[1:] != seg[:-1]) | (t[1:] - t[:-1] > min_fraction)
    return seg[keep], t[keep]


def _pieces_from(seg, t, n):
    """The pieces between sorted crossings (segment, fraction) of n segments, in rank order:
    (segment, rank, start, stop, piece starting at each crossing, piece ending there)."""
    count = np.bincount(seg, minlength=n)
    begin = np.cumsum(count) - count
    rank = np.arange(seg.size) - np.repeat(begin, count)
    order = np.lexsort((seg, rank))
    starts_at = np.empty(seg.size, int)
    starts_at[order] = n + np.arange(seg.size)
    ends_at = np.where(rank == 0, seg, np.roll(starts_at, 1))
    stop = np.ones(n + seg.size)
    stop[ends_at] = t
    return (np.concatenate([np.arange(n), seg[order]]), np.concatenate([np.zeros(n, int), rank[order] + 1]),
            np.concatenate([np.zeros(n), t[order]]), stop, starts_at, ends_at)


def split_segments(recess, edges: np.ndarray, horizontal: np.ndarray, level: np.ndarray, start: np.ndarray,
                   stop: np.ndarray, min_fraction: float = 1e-6) -> Pieces:
    """Cut axis-parallel flux segments at their exact crossings with straight step edges.

    Segment k runs along y = ``level[k]`` from x = ``start[k]`` to ``stop[k]`` when
    ``horizontal[k]``, else along x = ``level[k]`` in y (m); segments on one line must not
    overlap.  ``recess(x_m, y_m)`` is sampled at every piece's midpoint; a crossing with
    the same recess on both sides (an edge painted over by a later region) is dropped and
    its two pieces joined.  Crossings closer than ``min_fraction`` of a segment's length to
    one of its ends or to each other are merged.
    """
    n = len(level)
    seg, t = _crossings(np.asarray(edges, float).reshape(-1, 4), horizontal, level, start, stop, min_fraction)

    def build(seg, t):
        ps, rank, t0, t1, starts_at, ends_at = _pieces_from(seg, t, n)
        along = start[ps] + 0.5 * (t0 + t1) * (stop[ps] - start[ps])
        hor = horizontal[ps]
        return ps, rank, t0, t1, np.where(hor, along, level[ps]), np.where(hor, level[ps], along), starts_at, ends_at

    ps, rank, t0, t1, px, py, starts_at, ends_at = build(seg, t)
    rec = np.asarray(recess(px, py), float)
    same = rec[starts_at] == rec[ends_at]
    if same.any():  # join them: a joined piece keeps the recess its halves had
        old, kept = rec, starts_at[~same]
        ps, rank, t0, t1, px, py, starts_at, _ = build(seg[~same], t[~same])
        rec = np.empty(len(ps))
        rec[:n] = old[:n]
        rec[starts_at] = old[kept]
    return Pieces(ps, rank, t0, t1, px, py, rec)
