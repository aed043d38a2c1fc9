"""Steady compressible generalized Reynolds equation: discretization, residual, Jacobian.

Nondimensional form (spec §2), X = x/L, Y = y/L, H = h/h_ref, P = p/p_a:

    d/dX( Qbar P H^3 dP/dX - Lx P H ) + d/dY( Qbar P H^3 dP/dY - Ly P H ) = 0,
    Lx,y = 6 mu U_x,y L / (p_a h_ref^2),   P = 1 on the outer edges.

Discretization: vertex-centred control volumes on a tensor grid.  Every geometric cell
between neighbouring grid lines carries four half-face flux *segments* (two in x, two in
y), each evaluated at a point inside the cell, so a face never straddles a recess step
when the grid has lines on the steps.  The flux of a segment from node a to node b is the
exponential (Scharfetter–Gummel) scheme, the exact 1-D solution of the
convection–diffusion flux with frozen coefficients:

    J = l * ( F Pa + g B(Pe) (Pa - Pb) ),   F = Lam H,  g = Qbar(D) Pm H^3 / delta,
    Pe = F / g,  B(z) = z / (exp(z) - 1),   Pm = (Pa + Pb) / 2,  D = D0 Pm H,

with l the segment length and delta the node distance (both / L).  It is smooth in all
its arguments, which keeps Newton's method quadratic.

The local spacing is affine in a vector of *attitude-like* variables
v = (h_te, theta, phi, TP):  h = h0(x, y) + sum_k c_k(x, y) v_k with
c = (1, L - x, -(y - B/2), -protrusion_shape).  One residual/Jacobian with respect to P
and v therefore serves the pressure solve, the equilibrium (bordered Newton), the
stiffness (Schur complement) and continuation in TP.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .grid import GridSettings, make_grid
from .slip import SQRT_PI, flow_factor

H_REF = 10e-9  # m, reference spacing of the nondimensionalization (any value works)
AIR_FLOOR_M = 0.3e-9  # m: the air bearing sees max(h, floor), smoothed over AIR_FLOOR_SMOOTH_M
AIR_FLOOR_SMOOTH_M = 0.05e-9
N_VARS = 4  # h_te, pitch, roll, TP


def bernoulli(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """B(z) = z / (e^z - 1) and B'(z), stable for all real z."""
    z = np.asarray(z, float)
    b = np.empty_like(z)
    db = np.empty_like(z)
    small = np.abs(z) < 1e-2
    pos = (z > 0) & ~small
    neg = (z < 0) & ~small
    zs = z[small]
    b[small] = 1 - zs / 2 + zs**2 / 12 - zs**4 / 720
    db[small] = -0.5 + zs / 6 - zs**3 / 180
    zp = np.minimum(z[pos], 700.0)
    ep = np.exp(-zp)
    b[pos] = zp * ep / (-np.expm1(-zp))
    zn = z[neg]
    b[neg] = zn / np.expm1(zn)
    big = ~small
    zb, bb = z[big], b[big]
    db[big] = bb * (1 - bb) / zb - bb
    return b, db


def smooth_floor(h: np.ndarray, floor: float, width: float) -> tuple[np.ndarray, np.ndarray]:
    """floor + width * softplus((h - floor) / width) and its derivative (both in h units)."""
    s = (h - floor) / width
    sp_ = np.where(s > 30, s, np.log1p(np.exp(np.minimum(s, 30))))
    d = 0.5 * (1 + np.tanh(0.5 * s))  # logistic(s), overflow-free
    return floor + width * sp_, d


@dataclass
class Evaluation:
    """Residual and Jacobian of the discrete Reynolds equation at (P, v).

    ``R`` (n_int,), ``R_P`` sparse (n_int, n_int) CSC, ``R_v`` (n_int, 4) and the
    nondimensional air forces ``W`` (3,) = (lift / (p_a L B), pitch torque / (p_a L^2 B),
    roll torque / (p_a L B^2)) with ``W_P`` (3, n_int) and ``W_v`` (3, 4).
    """

    R: np.ndarray
    R_P: sp.csc_matrix | None
    R_v: np.ndarray | None
    W: np.ndarray
    W_P: np.ndarray | None
    W_v: np.ndarray | None


class ReynoldsModel:
    """Discretized air bearing of one slider on one grid under one set of conditions.

    Building it costs a few tenths of a second (geometry sampling, sparsity pattern);
    evaluations are vectorized numpy.  ``protrusion`` is a unit-peak shape function
    (x_m, y_m) -> array, or None.
    """

    def __init__(self, slider, conditions=None, grid: GridSettings | None = None,
                 protrusion=None):
        self.slider = slider
        self.conditions = c = conditions or slider.conditions
        self.grid_settings = grid or GridSettings()
        self.x, self.y = make_grid(slider, self.grid_settings)
        L, B = slider.length_m, slider.width_m
        self.L, self.B = L, B
        nx, ny = len(self.x), len(self.y)
        self.shape = (nx, ny)
        self.pa = c.ambient_pressure_pa
        self.lam_scale = 6 * c.viscosity_pa_s * L / (self.pa * H_REF**2)  # bearing number per m/s
        self.D0 = SQRT_PI / 2 * H_REF / c.mean_free_path_m
        self.slip = c.slip
        self.protrusion = protrusion

        x, y = self.x, self.y
        dx, dy = np.diff(x), np.diff(y)
        xc = 0.5 * (x[1:] + x[:-1])
        yc = 0.5 * (y[1:] + y[:-1])
        XC, YC = np.meshgrid(xc, yc, indexing="ij")
        cell_recess = slider.recess(XC, YC)
        self.cell_recess = cell_recess
        DX, DY = np.meshgrid(dx, dy, indexing="ij")
        ci, cj = np.meshgrid(np.arange(nx - 1), np.arange(ny - 1), indexing="ij")
        node = lambda i, j: (i * ny + j).ravel()  # noqa: E731
        # four segments per cell: x-bottom, x-top, y-left, y-right
        seg_a = np.concatenate([node(ci, cj), node(ci, cj + 1), node(ci, cj), node(ci + 1, cj)])
        seg_b = np.concatenate([node(ci + 1, cj), node(ci + 1, cj + 1), node(ci, cj + 1), node(ci + 1, cj + 1)])
        seg_x = np.concatenate([XC, XC, XC - DX / 4, XC + DX / 4], axis=None)
        seg_y = np.concatenate([YC - DY / 4, YC + DY / 4, YC, YC], axis=None)
        delta = np.concatenate([DX, DX, DY, DY], axis=None) / L
        length = np.concatenate([DY / 2, DY / 2, DX / 2, DX / 2], axis=None) / L
        rec = np.tile(cell_recess.ravel(), 4)
        ncell = XC.size
        self.seg_dir_x = np.concatenate([np.ones(2 * ncell, bool), np.zeros(2 * ncell, bool)])
        self.seg_a, self.seg_b = seg_a, seg_b
        self.seg_delta, self.seg_len = delta, length
        self.seg_xy = (seg_x, seg_y)
        self.seg_h0, self.seg_c = self._spacing_coefficients(seg_x, seg_y, rec)
        su, sv = c.velocity_field(seg_x, seg_y, L, B)  # local disk velocity (rotating disk)
        self.seg_lam = self.lam_scale * np.where(self.seg_dir_x, su, sv)

        # node recess: the shallowest adjacent cell (closure of the raised region), so the
        # minimum spacing over the slider is found on the nodes of step edges
        pad = np.full((nx + 1, ny + 1), np.inf)
        pad[1:-1, 1:-1] = cell_recess
        node_rec = np.minimum.reduce([pad[:-1, :-1], pad[1:, :-1], pad[:-1, 1:], pad[1:, 1:]])
        XN, YN = np.meshgrid(x, y, indexing="ij")
        self.node_h0, self.node_c = self._spacing_coefficients(XN.ravel(), YN.ravel(), node_rec.ravel())

        # unknowns: interior nodes
        interior = np.zeros((nx, ny), bool)
        interior[1:-1, 1:-1] = True
        self.interior = interior.ravel()
        self.n_nodes = nx * ny
        self.index = np.full(self.n_nodes, -1)
        self.index[self.interior] = np.arange(self.interior.sum())
        self.n = int(self.interior.sum())

        # trapezoid (= control-volume) area weights, m^2
        wx = np.zeros(nx)
        wx[:-1] += dx / 2
        wx[1:] += dx / 2
        wy = np.zeros(ny)
        wy[:-1] += dy / 2
        wy[1:] += dy / 2
        self.area = np.outer(wx, wy).ravel()
        xp, yp = slider.pivot_m
        arm_t = (xp - XN.ravel()) / L  # torque arms, normalized
        arm_r = (yp - YN.ravel()) / B
        # nondimensional force weights: W = sum_k M[:, k] (P_k - 1)
        self.force_weights = np.stack([self.area / (L * B), self.area * arm_t / (L * B),
                                       self.area * arm_r / (L * B)])

        self._build_pattern()
        self._build_shear(XC, YC, DX, DY, cell_recess)

    # ----------------------------------------------------------------------------------
    def _spacing_coefficients(self, x, y, recess):
        """Spacing h = h0 + c @ v (v = h_te, theta, phi, TP) at points, in H_REF units."""
        L, B = self.L, self.B
        prot = np.zeros_like(x) if self.protrusion is None else self.protrusion(x, y)
        c = np.stack([np.ones_like(x), (L - x), -(y - B / 2), -prot], axis=1) / H_REF
        return recess / H_REF, c

    def _build_pattern(self):
        a, b = self.seg_a, self.seg_b
        rows = np.concatenate([a, a, b, b])
        cols = np.concatenate([a, b, a, b])
        ok = self.interior[rows] & self.interior[cols]
        r, c = self.index[rows[ok]], self.index[cols[ok]]
        self._pat_ok = ok
        key = r.astype(np.int64) * self.n + c
        uniq, slot = np.unique(key, return_inverse=True)
        self._slot = slot
        self._nnz = len(uniq)
        rr, cc = uniq // self.n, uniq % self.n
        # CSC: sort by column then row; np.unique sorted by row-major key, re-sort
        order = np.lexsort((rr, cc))
        inv = np.empty_like(order)
        inv[order] = np.arange(len(order))
        self._slot = inv[slot]
        rr, cc = rr[order], cc[order]
        self._indices = rr.astype(np.int32)
        self._indptr = np.concatenate([[0], np.cumsum(np.bincount(cc, minlength=self.n))]).astype(np.int32)

    def _build_shear(self, XC, YC, DX, DY, cell_recess):
        """Geometry for the air shear force on the ABS (cell-centred)."""
        ny = self.shape[1]
        i, j = np.meshgrid(np.arange(self.shape[0] - 1), np.arange(ny - 1), indexing="ij")
        self.cell_nodes = np.stack([(i * ny + j).ravel(), ((i + 1) * ny + j).ravel(),
                                    (i * ny + j + 1).ravel(), ((i + 1) * ny + j + 1).ravel()], 1)
        self.cell_area = (DX * DY).ravel()
        self.cell_dx, self.cell_dy = DX.ravel(), DY.ravel()
        self.cell_h0, self.cell_c = self._spacing_coefficients(XC.ravel(), YC.ravel(), cell_recess.ravel())
        self.cell_u, self.cell_v = self.conditions.velocity_field(XC.ravel(), YC.ravel(), self.L, self.B)

    # ----------------------------------------------------------------------------------
    def full_pressure(self, p_int: np.ndarray) -> np.ndarray:
        P = np.ones(self.n_nodes)
        P[self.interior] = p_int
        return P

    def air_spacing(self, h):
        return smooth_floor(h, AIR_FLOOR_M / H_REF, AIR_FLOOR_SMOOTH_M / H_REF)

    def evaluate(self, p_int: np.ndarray, v: np.ndarray, jacobian: bool = True) -> Evaluation:
        """Residual, air forces and (optionally) their Jacobians at interior pressures
        ``p_int`` (p / p_a) and v = (h_te m, pitch rad, roll rad, TP m)."""
        P = self.full_pressure(p_int)
        h = self.seg_h0 + self.seg_c @ v
        H, dH = self.air_spacing(h)
        Pa, Pb = P[self.seg_a], P[self.seg_b]
        Pm = 0.5 * (Pa + Pb)
        Pm_safe = np.maximum(Pm, 1e-6)
        D = self.D0 * Pm_safe * H
        qbar, dqbar = flow_factor(D, self.slip)
        lam = self.seg_lam
        F = lam * H
        H3 = H**3
        g = qbar * Pm_safe * H3 / self.seg_delta
        Pe = F / g
        Bz, dBz = bernoulli(Pe)
        ell = self.seg_len
        dP = Pa - Pb
        flux = ell * (F * Pa + g * Bz * dP)
        R_full = np.bincount(self.seg_a, flux, self.n_nodes) - np.bincount(self.seg_b, flux, self.n_nodes)
        R = R_full[self.interior]
        Pm1 = P - 1.0
        W = self.force_weights @ Pm1
        if not jacobian:
            return Evaluation(R, None, None, W, None, None)

        dJ_dg = ell * (Bz - Pe * dBz) * dP
        dJ_dF = ell * (Pa + dBz * dP)
        dg_dPm = H3 / self.seg_delta * (qbar + Pm_safe * dqbar * self.D0 * H)
        dg_dH = Pm_safe / self.seg_delta * (dqbar * self.D0 * Pm_safe * H3 + 3 * qbar * H**2)
        dJ_dPa = ell * (F + g * Bz) + 0.5 * dJ_dg * dg_dPm
        dJ_dPb = -ell * g * Bz + 0.5 * dJ_dg * dg_dPm
        dJ_dh = (dJ_dF * lam + dJ_dg * dg_dH) * dH
        # R_a += J, R_b -= J
        vals = np.concatenate([dJ_dPa, dJ_dPb, -dJ_dPa, -dJ_dPb])[self._pat_ok]
        data = np.bincount(self._slot, vals, self._nnz)
        R_P = sp.csc_matrix((data, self._indices, self._indptr), shape=(self.n, self.n))
        Jv = dJ_dh[:, None] * self.seg_c
        R_v = np.zeros((self.n_nodes, N_VARS))
        for k in range(N_VARS):
            R_v[:, k] = (np.bincount(self.seg_a, Jv[:, k], self.n_nodes)
                         - np.bincount(self.seg_b, Jv[:, k], self.n_nodes))
        R_v = R_v[self.interior]
        W_P = self.force_weights[:, self.interior]
        W_v = np.zeros((3, N_VARS))
        return Evaluation(R, R_P, R_v, W, W_P, W_v)

    # ----------------------------------------------------------------------------------
    def shear(self, p_int: np.ndarray, v: np.ndarray, jacobian: bool = True):
        """Air shear force on the ABS (N) along x and y, with Jacobians w.r.t. interior P
        and v: tau = mu U / (h + 2 lambda) - (h / 2) dp/dx  (likewise in y)."""
        c = self.conditions
        P = self.full_pressure(p_int)
        Pn = P[self.cell_nodes]  # (ncell, 4): (i,j), (i+1,j), (i,j+1), (i+1,j+1)
        Pc = Pn.mean(1)
        h = (self.cell_h0 + self.cell_c @ v)
        Hc, dH = self.air_spacing(h)
        hm = Hc * H_REF
        lam_m = c.mean_free_path_m / np.maximum(Pc, 1e-6)
        ux, uy = self.cell_u, self.cell_v
        mu = c.viscosity_pa_s
        pa = self.pa
        gx = pa * (Pn[:, 1] + Pn[:, 3] - Pn[:, 0] - Pn[:, 2]) / (2 * self.cell_dx)
        gy = pa * (Pn[:, 2] + Pn[:, 3] - Pn[:, 0] - Pn[:, 1]) / (2 * self.cell_dy)
        den = hm + 2 * lam_m
        A = self.cell_area
        fx = np.sum((mu * ux / den - 0.5 * hm * gx) * A)
        fy = np.sum((mu * uy / den - 0.5 * hm * gy) * A)
        if not jacobian:
            return np.array([fx, fy]), None, None
        # derivatives
        dden_dPc = 2 * c.mean_free_path_m / np.maximum(Pc, 1e-6) ** 2 * -1.0
        dcou_dPc = -mu / den**2 * dden_dPc  # times U
        out_P = np.zeros((2, self.n_nodes))
        sx = np.array([-1, 1, -1, 1]) / 2
        sy = np.array([-1, -1, 1, 1]) / 2
        for k in range(4):
            nodes = self.cell_nodes[:, k]
            ddx = ux * dcou_dPc * 0.25 - 0.5 * hm * pa * sx[k] / self.cell_dx
            ddy = uy * dcou_dPc * 0.25 - 0.5 * hm * pa * sy[k] / self.cell_dy
            out_P[0] += np.bincount(nodes, ddx * A, self.n_nodes)
            out_P[1] += np.bincount(nodes, ddy * A, self.n_nodes)
        dh_m = dH * H_REF  # d hm / d h (h in H_REF units) times H_REF
        dfx_dh = (-mu * ux / den**2 - 0.5 * gx) * dh_m * A
        dfy_dh = (-mu * uy / den**2 - 0.5 * gy) * dh_m * A
        out_v = np.stack([dfx_dh @ self.cell_c, dfy_dh @ self.cell_c])
        return np.array([fx, fy]), out_P[:, self.interior], out_v

    def node_spacing(self, v: np.ndarray) -> np.ndarray:
        """True spacing (m) at every node, shape (nx, ny)."""
        return ((self.node_h0 + self.node_c @ v) * H_REF).reshape(self.shape)
