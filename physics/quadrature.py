"""Surface quadrature of the interfacial (adhesion, contact, friction) forces.

Interfacial pressures depend on the local spacing alone but vary on the scale of the
roughness (sigma ~ 0.65 nm), which under a protrusion tip is a few micrometres of slider
surface.  The quadrature uses the air-bearing grid's cells (midpoint rule) and subdivides
every ABS-level cell under the protrusion into sub-cells of 0.5 x 1 um, each with the
recess at its own centre (so a step edge at any angle is resolved there), so the contact
patch is resolved whatever the air-bearing grid (tests/test_stability.py checks it
against a uniform 0.25 um grid: within 0.1 %).  CML's intermolecular force uses the same
quadrature (:class:`IntermolecularForces`).
Forces depend on the attitude v = (h_te, pitch, roll, TP) only, not on the air pressure,
so they add to the force balance and its v-Jacobian.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .interface import InterfaceParams, interface_table
from .reynolds import H_REF

PARTS = ("adhesion_noncontact", "adhesion_lube", "adhesion_solid", "contact")


@dataclass
class SurfaceQuadrature:
    """Points (x_m, y_m), weights (m^2) and spacing coefficients h = h0 + c @ v (m)."""

    x_m: np.ndarray
    y_m: np.ndarray
    weight_m2: np.ndarray
    h0: np.ndarray
    c: np.ndarray

    @classmethod
    def build(cls, model, fine_m: tuple[float, float] = (0.5e-6, 1.0e-6),
              max_recess_m: float = 20e-9) -> "SurfaceQuadrature":
        """Quadrature for a :class:`ReynoldsModel`.  Cells that can come near the disk -
        at the ABS level (recess <= ``max_recess_m``) and under the protrusion (shape > 0)
        - are split into sub-cells of at most ``fine_m`` = (dx, dy); all other cells use
        the midpoint rule.  (Spacing falls fastest along x, under pitch and protrusion.)"""
        x, y = model.x, model.y
        dx, dy = np.diff(x), np.diff(y)
        xc, yc = 0.5 * (x[1:] + x[:-1]), 0.5 * (y[1:] + y[:-1])
        XC, YC = np.meshgrid(xc, yc, indexing="ij")
        DX, DY = np.meshgrid(dx, dy, indexing="ij")
        rec = model.cell_recess
        fine = np.zeros(XC.shape, bool)
        if model.protrusion is not None:
            fine = (model.protrusion(XC, YC) > 0) & (rec <= max_recess_m)
        pts_x, pts_y, w, r = [XC[~fine]], [YC[~fine]], [(DX * DY)[~fine]], [rec[~fine]]
        for i, j in zip(*np.nonzero(fine)):
            nx_ = max(1, int(np.ceil(dx[i] / fine_m[0])))
            ny_ = max(1, int(np.ceil(dy[j] / fine_m[1])))
            sx = x[i] + (np.arange(nx_) + 0.5) * dx[i] / nx_
            sy = y[j] + (np.arange(ny_) + 0.5) * dy[j] / ny_
            SX, SY = np.meshgrid(sx, sy, indexing="ij")
            pts_x.append(SX.ravel())
            pts_y.append(SY.ravel())
            w.append(np.full(SX.size, dx[i] * dy[j] / SX.size))
        px, py = np.concatenate(pts_x), np.concatenate(pts_y)
        n_coarse = len(r[0])
        r.append(model.slider.recess(px[n_coarse:], py[n_coarse:]))  # sub-cells: their own recess
        h0, c = model.spacing_coefficients(px, py, np.concatenate(r))
        return cls(px, py, np.concatenate(w), h0 * H_REF, c * H_REF)

    def spacing(self, v: np.ndarray) -> np.ndarray:
        return self.h0 + self.c @ v


class InterfaceForces:
    """Adhesion, contact and friction on a slider, as a force-balance term.

    Calling it with v returns (g, g_v, info): g (3,) = (vertical force N, pitch torque N m,
    roll torque N m) about the pivot, g_v its Jacobian (3, 4) w.r.t. v, and info the force
    components (N, magnitudes) and their torques.  Friction = mu x contact force along the
    disk velocity, acting in the ABS plane a slider thickness below the pivot (a +x drag
    lowers the pitch), like the air shear.
    """

    def __init__(self, model, params: InterfaceParams, quadrature: SurfaceQuadrature | None = None):
        self.params = params
        self.table = interface_table(params)
        self.quad = quadrature or SurfaceQuadrature.build(model)
        q = self.quad
        xp, yp = model.slider.pivot_m
        self.arm_pitch = xp - q.x_m
        self.arm_roll = yp - q.y_m
        self.thickness = model.slider.thickness_m
        ux, uy = model.conditions.velocity_field(q.x_m, q.y_m, model.L, model.B)
        speed = np.hypot(ux, uy)
        self.direction = (ux / speed, uy / speed)  # local disk motion at each point

    def pressures(self, v: np.ndarray, derivative: bool = False):
        return self.table.evaluate(self.quad.spacing(v), derivative=derivative)

    def __call__(self, v: np.ndarray):
        q = self.quad
        vals, ders = self.pressures(v, derivative=True)
        w = q.weight_m2
        adh = vals["adhesion_noncontact"] + vals["adhesion_lube"] + vals["adhesion_solid"]
        dadh = ders["adhesion_noncontact"] + ders["adhesion_lube"] + ders["adhesion_solid"]
        net = vals["contact"] - adh  # N/m^2, positive pushes the slider away from the disk
        dnet = ders["contact"] - dadh
        contact = float(w @ vals["contact"])
        mu, T = self.params.friction, self.thickness
        ex, ey = self.direction
        wc, dwc = w * vals["contact"], w * ders["contact"]
        fx, fy = mu * float(wc @ ex), mu * float(wc @ ey)  # friction along the local disk motion
        g = np.array([w @ net,
                      (w * self.arm_pitch) @ net - T * fx,
                      (w * self.arm_roll) @ net - T * fy])
        g_v = np.stack([(w * dnet) @ q.c,
                        (w * self.arm_pitch * dnet) @ q.c - T * mu * ((dwc * ex) @ q.c),
                        (w * self.arm_roll * dnet) @ q.c - T * mu * ((dwc * ey) @ q.c)])
        info = {k: float(w @ vals[k]) for k in ("adhesion_noncontact", "adhesion_lube", "adhesion_solid")}
        info["adhesion"] = float(w @ adh)
        info["contact"] = contact
        info["friction"] = float(mu * contact)
        info["interface_net"] = float(g[0])
        info["interface_pitch"] = float(g[1])
        info["interface_roll"] = float(g[2])
        return g, g_v, info

    def min_spacing(self, v: np.ndarray) -> float:
        return float(self.quad.spacing(v).min())


class IntermolecularForces:
    """CML Air's intermolecular (van der Waals) pressure p(h) = -A / (6 pi h^3) +
    B / (45 pi h^9) (positive away from the disk) over the whole slider surface, with the
    surface quadrature of :class:`SurfaceQuadrature`; h is held above the air bearing's
    floor (:data:`physics.reynolds.AIR_FLOOR_M`, smoothly) so a state in contact stays
    finite.  Calling it with v returns (g, g_v, info) like :class:`InterfaceForces`."""

    def __init__(self, model, a_j: float, b_jm6: float, quadrature: SurfaceQuadrature | None = None):
        self.a, self.b = float(a_j), float(b_jm6)
        self.quad = quadrature or SurfaceQuadrature.build(model)
        xp, yp = model.slider.pivot_m
        self.arm_pitch = xp - self.quad.x_m
        self.arm_roll = yp - self.quad.y_m
        self._floor = model.air_spacing

    def pressure(self, h_m: np.ndarray):
        """p (Pa) and dp/dh (Pa/m) at spacings ``h_m``."""
        H, dH = self._floor(h_m / H_REF)
        h = H * H_REF
        p = -self.a / (6 * np.pi * h**3) + self.b / (45 * np.pi * h**9)
        dp = (self.a / (2 * np.pi * h**4) - self.b / (5 * np.pi * h**10)) * dH
        return p, dp

    def __call__(self, v: np.ndarray):
        q = self.quad
        p, dp = self.pressure(q.spacing(v))
        w = q.weight_m2
        g = np.array([w @ p, (w * self.arm_pitch) @ p, (w * self.arm_roll) @ p])
        g_v = np.stack([(w * dp) @ q.c, (w * self.arm_pitch * dp) @ q.c, (w * self.arm_roll * dp) @ q.c])
        return g, g_v, {"intermolecular": float(g[0]), "intermolecular_pitch": float(g[1]),
                        "intermolecular_roll": float(g[2])}


# ---------------------------------------------------------------------------------------
# the tables of one model, built once and kept in ``model.derived``

def _derived(model, key, build):
    """``model.derived[key]``, built by ``build()`` the first time."""
    if key not in model.derived:
        model.derived[key] = build()
    return model.derived[key]


def surface_quadrature(model) -> SurfaceQuadrature:
    """The model's :class:`SurfaceQuadrature`, shared by its surface forces."""
    return _derived(model, "surface quadrature", lambda: SurfaceQuadrature.build(model))


def interface_forces(model, params: InterfaceParams | None) -> InterfaceForces | None:
    """The model's :class:`InterfaceForces` for ``params`` (None: none)."""
    if params is None:
        return None
    return _derived(model, ("interface", params),
                    lambda: InterfaceForces(model, params, quadrature=surface_quadrature(model)))


def intermolecular_forces(model, conditions) -> IntermolecularForces:
    """The model's :class:`IntermolecularForces` for ``conditions`` (``imf_a_j``, ``imf_b_jm6``)."""
    key = (conditions.imf_a_j, conditions.imf_b_jm6)
    return _derived(model, ("intermolecular", key),
                    lambda: IntermolecularForces(model, *key, quadrature=surface_quadrature(model)))
