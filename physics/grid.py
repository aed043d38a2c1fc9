"""Non-uniform tensor grids for the air-bearing solver.

Grid lines are forced onto every recess step of the slider (so no control-volume face
straddles a step) and onto the slider's transducer and protrusion centre; between those
lines nodes follow a density that clusters them where the pressure varies fastest: at
the trailing edge, at recess steps and around the transducer.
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
    (``transducer_refinement``, ``transducer_width``).
    """

    nx: int = 161
    ny: int = 121
    step_refinement: float = 10.0
    step_width: float = 0.01
    trailing_refinement: float = 12.0
    trailing_width: float = 0.02
    transducer_refinement: float = 4.0
    transducer_width: float = 0.03

    def __post_init__(self):
        for name in ("nx", "ny"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < 5:
                raise ValueError(f"{name} must be an integer >= 5, got {v!r}")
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
    # merge breakpoints closer than a tiny tolerance (they would make degenerate cells)
    keep = np.concatenate([[True], np.diff(breaks) > 1e-9])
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
    te = ex.max() / L if len(ex) and ex.max() > 0.9 * L else 1.0
    feat_x = [(te, g.trailing_refinement, g.trailing_width)]
    feat_x += [(v, g.step_refinement, g.step_width) for v in ex / L]
    feat_x += [(v, g.transducer_refinement, g.transducer_width) for v in fx]
    # y lengths are normalized by B; widths are given relative to L, so rescale
    r = L / B
    feat_y = [(v, g.step_refinement, g.step_width * r) for v in ey / B]
    feat_y += [(v, g.transducer_refinement, g.transducer_width * r) for v in fy]
    x = graded_lines(g.nx, np.concatenate([ex / L, fx]), feat_x) * L
    y = graded_lines(g.ny, np.concatenate([ey / B, fy]), feat_y) * B
    return x, y
