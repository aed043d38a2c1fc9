"""d* from a predicted attitude through the slider's geometry.

The minimum spacing d* of a state is not a smooth function of the design: it is the
minimum over the slider's surface of the spacing h0(x, y) + h_te + pitch (L - x) - roll
(y - B/2) - TP shape(x, y), and where that minimum moves from one place to another (on a
skewed disk at low TP, from the protrusion to a trailing-edge corner of the rolled slider)
d*(TP) has a kink, which a network in (design, s) rounds off.  The attitude -- the
transducer's spacing fh, pitch and roll -- is smooth there.  So the branch network's d*
can be replaced by the exact minimum over the surface at the network's own TP, fh, pitch
and roll (:meth:`SpacingGeometry.min_spacing`), with the d* pins to the landmark head
applied on top as before (:meth:`surrogate.Surrogate._eval`).

Relative to the transducer, d* = fh + min_i [dh0_i + pitch da_i + roll db_i - TP dshape_i(s)]
(nm, urad, mm), over candidate points i of the solver's own surface samples (the nodes of
the dataset's grid and the interface quadrature's sub-cells, :class:`physics.quadrature.
SurfaceQuadrature`, whose minimum is the d* of the data): a point is kept if it comes
within ``tolerance_nm`` of the minimum at any of the training states or at attitudes near
them (each component moved by up to 10 % of its range), and then wherever fresh nearby
attitudes find the minimum missing (up to four rounds).  The protrusion's shape at the
points is tabulated on a grid of width scales (``steepness``, when the design space varies
it) fine enough for linear interpolation to be exact to ``SHAPE_TOL_NM`` at the largest TP.
:meth:`SpacingGeometry.build` checks the candidates against the data's own d* and against every surface sample at fresh
nearby attitudes, and records the largest errors (``info["check"]``).
"""

from __future__ import annotations

import numpy as np
import torch

SCALE_PARAMETER = "steepness"  # the one design parameter that changes the spacing geometry (the protrusion's width)
SHAPE_TOL_NM = 1e-3  # linear interpolation of the shape in the scale: error x TP_max below this
TOLERANCE_NM = 0.005  # a surface sample within this of the minimum at a sampled attitude is a candidate
_ARRAYS = ("dh0_nm", "da_mm", "db_mm", "shape_rel", "scales")


class SpacingGeometry:
    """Candidate points of a slider's surface for d*, relative to its transducer: ``dh0_nm``
    (P,), the pitch and roll arms ``da_mm``, ``db_mm`` (P,) (nm of spacing per urad),
    ``shape_rel`` (P, S) the protrusion's shape minus the transducer's at the width
    ``scales`` (S,), ``scale_parameter`` the design parameter giving the scale (None: the
    single ``scales[0]``); ``info``: how it was built and checked (plain JSON)."""

    def __init__(self, dh0_nm, da_mm, db_mm, shape_rel, scales, scale_parameter: str | None, info: dict | None = None):
        self.dh0_nm, self.da_mm, self.db_mm = (np.asarray(a, np.float64).reshape(-1) for a in (dh0_nm, da_mm, db_mm))
        self.shape_rel = np.asarray(shape_rel, np.float64).reshape(len(self.dh0_nm), -1)
        self.scales = np.asarray(scales, np.float64).reshape(-1)
        p, s = self.shape_rel.shape
        bad = [n for n, a in (("da_mm", self.da_mm), ("db_mm", self.db_mm)) if len(a) != p]
        if bad or len(self.scales) != s or p == 0:
            raise ValueError(f"spacing geometry: inconsistent array sizes (points {p}, scales {len(self.scales)}, "
                             f"{bad or 'no points'})")
        if not all(np.isfinite(a).all() for a in (self.dh0_nm, self.da_mm, self.db_mm, self.shape_rel, self.scales)):
            raise ValueError("spacing geometry: non-finite values")
        if s > 1 and not np.all(np.diff(self.scales) > 0):
            raise ValueError("spacing geometry: the scales must increase")
        if scale_parameter is not None and not isinstance(scale_parameter, str):
            raise ValueError(f"spacing geometry: scale_parameter must be a name or None, got {scale_parameter!r}")
        self.scale_parameter = scale_parameter
        self.info = dict(info or {})
        self._torch = {n: torch.as_tensor(getattr(self, n), dtype=torch.float32) for n in _ARRAYS}

    # -- evaluation ---------------------------------------------------------------------
    def shape_at(self, scale: torch.Tensor) -> torch.Tensor:
        """The relative shape (U, P) at width scales ``scale`` (U,), linear in the table
        (held at its ends outside it)."""
        sh, sc = self._torch["shape_rel"], self._torch["scales"]
        if len(sc) == 1:
            return sh[:, 0].expand(len(scale), -1)
        t = torch.clamp(scale.to(torch.float32), sc[0], sc[-1])
        j = torch.clamp(torch.searchsorted(sc, t) - 1, 0, len(sc) - 2)
        w = ((t - sc[j]) / (sc[j + 1] - sc[j]))[:, None]
        return sh[:, j].T * (1 - w) + sh[:, j + 1].T * w

    def min_spacing(self, scale: torch.Tensor, tp, fh, pitch, roll, block: int = 1 << 23) -> torch.Tensor:
        """d* (nm) of states given by TP, fh (nm), pitch, roll (urad), each (..., U, M), of
        designs with width scales ``scale`` (U,): per design one matrix product of the
        states (pitch, roll, TP, 1) with the points' coefficients, then the minimum (in
        blocks of designs of about ``block`` gaps)."""
        t = self._torch
        u = len(scale)
        coef = torch.stack([t["da_mm"].expand(u, -1), t["db_mm"].expand(u, -1), -self.shape_at(scale),
                            t["dh0_nm"].expand(u, -1)], 1)  # (U, 4, P)
        x = torch.stack([pitch, roll, tp, torch.ones_like(tp)], -1).to(torch.float32)  # (..., U, M, 4)
        lead = x.shape[:-3]
        x = x.reshape(-1, *x.shape[-3:]).movedim(1, 0)  # (U, L, M, 4)
        rows = x.shape[1] * x.shape[2]
        x = x.reshape(u, rows, 4)
        gap = torch.empty(u, rows)
        per = max(1, block // max(1, rows * coef.shape[2]))
        for a in range(0, u, per):
            gap[a:a + per] = torch.bmm(x[a:a + per], coef[a:a + per]).amin(-1)
        gap = gap.reshape(u, -1, tp.shape[-1]).movedim(0, 1).reshape(*lead, u, tp.shape[-1])
        return fh + gap

    def min_spacing_np(self, scale, tp, fh, pitch, roll) -> np.ndarray:
        """:meth:`min_spacing` of states (N,) (numpy in and out)."""
        def col(a):
            return torch.as_tensor(np.asarray(a, np.float64), dtype=torch.float32)[:, None]

        with torch.no_grad():
            out = self.min_spacing(torch.as_tensor(np.asarray(scale, float)), col(tp), col(fh), col(pitch), col(roll))
        return out[:, 0].numpy().astype(np.float64)

    def scale_of(self, design_parameters, d: torch.Tensor) -> torch.Tensor:
        """The width scale of each design (U,) of the design matrix ``d`` (U, nd)."""
        if self.scale_parameter is None:
            return torch.full((len(d),), float(self.scales[0]))
        return d[:, list(design_parameters).index(self.scale_parameter)]

    # -- files ----------------------------------------------------------------------------
    def arrays(self) -> dict:
        """The arrays to store (:func:`surrogate.store.save_geometry`; back with :meth:`from_arrays`)."""
        return {n: getattr(self, n) for n in _ARRAYS}

    @classmethod
    def from_arrays(cls, arrays: dict, record: dict) -> "SpacingGeometry":
        missing = [n for n in _ARRAYS if n not in arrays]
        if missing:
            raise ValueError(f"spacing geometry: missing array(s) {missing}")
        return cls(*(arrays[n] for n in _ARRAYS), record.get("scale_parameter"), record.get("info"))

    def record(self) -> dict:
        return {"scale_parameter": self.scale_parameter, "info": self.info}

    # -- construction ---------------------------------------------------------------------
    @classmethod
    def build(cls, space: dict, states: dict, tolerance_nm: float = TOLERANCE_NM, n_states: int = 8000,
              n_random: int = 4000, refine_rounds: int = 4, seed: int = 0) -> "SpacingGeometry":
        """The candidates for the dataset's design ``space`` (a ``physics.dataset.DesignSpace``
        dict) from its training ``states`` ({"pitch_urad", "roll_urad", "tp_nm", "min_spacing_nm",
        "fh_transducer_nm" and the scale parameter when varied: arrays of the dataset's points})."""
        from physics.dataset import DesignSpace, design_case
        from physics.quadrature import surface_quadrature
        from physics.reynolds import H_REF

        sp = DesignSpace(**space)
        slider = sp.load_slider()
        st = {k: np.asarray(v, np.float64) for k, v in states.items()}
        varied = SCALE_PARAMETER in sp.parameters and not isinstance(sp.parameters[SCALE_PARAMETER], (int, float))
        fixed = float(sp.parameters[SCALE_PARAMETER]) if SCALE_PARAMETER in sp.parameters and not varied else 1.0
        scale_st = st[SCALE_PARAMETER] if varied else np.full(len(st["tp_nm"]), fixed)
        lo, hi = (float(scale_st.min()), float(scale_st.max())) if varied else (fixed, fixed)
        # the widest protrusion of the range: its quadrature refines every cell any scale's covers
        case = design_case(sp, {"design_id": 0, SCALE_PARAMETER: hi * 1.05 if varied else fixed}, slider)
        model = case.model
        quad = surface_quadrature(model)
        xn, yn = (a.ravel() for a in np.meshgrid(model.x, model.y, indexing="ij"))
        x = np.concatenate([xn, quad.x_m])
        y = np.concatenate([yn, quad.y_m])
        h0 = np.concatenate([model.node_h0 * H_REF, quad.h0])  # m: the recess (and a CML rail's crown) at each sample
        tx, ty = slider.transducer_m
        # relative to the transducer (nm, and nm per urad = mm), as the data's fh is defined
        # (physics.equilibrium.build_equilibrium)
        dh0 = (h0 - float(slider.recess(np.array(tx), np.array(ty)))) * 1e9
        da, db = (tx - x) * 1e3, (ty - y) * 1e3
        cache: dict = {}

        def shape(scale, idx=None):
            """The protrusion's shape minus the transducer's at every sample (or at ``idx``)."""
            key = float(scale)
            if slider.protrusion is None:
                return np.zeros(len(x) if idx is None else len(idx))
            f = slider.protrusion_map(key)
            if idx is not None:
                return f(x[idx], y[idx]) - float(f(np.array(tx), np.array(ty)))
            if key not in cache:
                if len(cache) >= 64:  # (the attitudes come sorted by scale: few distinct ones at a time)
                    cache.pop(next(iter(cache)))
                cache[key] = f(x, y) - float(f(np.array(tx), np.array(ty)))
            return cache[key]

        tp_max = float(np.nanmax(st["tp_nm"])) if len(st["tp_nm"]) else 0.0
        rng = np.random.default_rng(seed)
        box = {k: (float(np.nanmin(st[k])), float(np.nanmax(st[k]))) for k in ("pitch_urad", "roll_urad", "tp_nm")}
        levels = np.linspace(lo, hi, 33) if varied else np.array([fixed])

        def near(n):
            """Attitudes near the training states: each moved by up to 10 % of the range (the
            scale to the nearest of 33 levels, so that few shapes are evaluated)."""
            k = rng.integers(0, len(st["tp_nm"]), n)
            moved = [st[c][k] + 0.1 * (box[c][1] - box[c][0]) * rng.uniform(-1, 1, n)
                     for c in ("pitch_urad", "roll_urad", "tp_nm")]
            sc = levels[np.abs(scale_st[k, None] + 0.1 * (hi - lo) * rng.uniform(-1, 1, (n, 1)) - levels).argmin(1)]
            return (*moved, sc)

        def gaps(pitch, roll, tp, scale_v):
            """(n, every sample): each sample's spacing minus the transducer's, per attitude."""
            out = np.empty((len(tp), len(x)))
            for s in np.unique(scale_v):
                k = scale_v == s
                out[k] = dh0 + pitch[k, None] * da + roll[k, None] * db - tp[k, None] * shape(s)
            return out

        keep = np.zeros(len(x), bool)

        def add(pitch, roll, tp, sc, missed_only: bool) -> int:
            """Keep the samples within the tolerance of the minimum at each attitude (with
            ``missed_only``, at the attitudes whose minimum the kept ones miss); returns how
            many attitudes added (chunks sorted by scale: few shapes each)."""
            order = np.argsort(sc, kind="stable")
            added = 0
            for a in range(0, len(tp), 256):
                k = order[a:a + 256]
                g = gaps(pitch[k], roll[k], tp[k], sc[k])
                best = g.min(1, keepdims=True)
                sel = (np.where(keep, g, np.inf).min(1, keepdims=True) > best + tolerance_nm)[:, 0] if missed_only \
                    else np.ones(len(k), bool)
                added += int(sel.sum())
                keep[:] |= (g[sel] <= best[sel] + tolerance_nm).any(0)
            return added

        sample = rng.permutation(len(st["tp_nm"]))[:n_states]
        add(st["pitch_urad"][sample], st["roll_urad"][sample], st["tp_nm"][sample], scale_st[sample], False)
        add(*near(n_random), False)
        # then what fresh nearby attitudes find missing (the argmins of attitudes between the
        # sampled ones), until a round finds nothing
        for _ in range(refine_rounds):
            if not add(*near(2000), True):
                break
        idx = np.flatnonzero(keep)
        scales = _scale_grid(lambda v: shape(v, idx), lo, hi, tp_max) if varied else np.array([fixed])
        geo = cls(dh0[idx], da[idx], db[idx], np.stack([shape(v, idx) for v in scales], 1), scales,
                  SCALE_PARAMETER if varied else None)
        # checks: the data's own d* from its attitude; fresh nearby attitudes against every sample
        k = sample[:2000]
        d_data = geo.min_spacing_np(scale_st[k], st["tp_nm"][k], st["fh_transducer_nm"][k], st["pitch_urad"][k],
                                    st["roll_urad"][k])
        data_err = np.abs(d_data - st["min_spacing_nm"][k])
        pitch, roll, tp, sc = near(1000)
        miss = geo.min_spacing_np(sc, tp, np.zeros(len(tp)), pitch, roll) - gaps(pitch, roll, tp, sc).min(1)
        geo.info = {"points": int(keep.sum()), "surface_samples": int(len(x)), "scales": len(scales),
                    "tolerance_nm": tolerance_nm, "attitude_box": {k: list(v) for k, v in box.items()},
                    "scale_range": [lo, hi],
                    "check": {"training_states_max_abs_error_nm": float(np.nanmax(data_err)),
                              "nearby_attitudes_max_miss_nm": float(np.max(miss))}}
        return geo


def _scale_grid(shape, lo: float, hi: float, tp_max: float, start: int = 9, max_points: int = 513) -> np.ndarray:
    """Width scales on [lo / 1.05, hi * 1.05], doubled until linear interpolation of the
    shape between them is off by less than ``SHAPE_TOL_NM`` / ``tp_max`` at the midpoints."""
    a, b = lo / 1.05, hi * 1.05
    n = start
    while True:
        s = np.linspace(a, b, n)
        mid = 0.5 * (s[1:] + s[:-1])
        err = max(float(np.max(np.abs(shape(m) - 0.5 * (shape(s[i]) + shape(s[i + 1])))))
                  for i, m in enumerate(mid))
        if err * max(tp_max, 1.0) < SHAPE_TOL_NM or n >= max_points:
            return s
        n = 2 * n - 1

