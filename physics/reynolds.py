"""Steady compressible generalized Reynolds equation: discretization, residual, Jacobian.

Nondimensional form (spec §2), X = x/L, Y = y/L, H = h/h_ref, P = p/p_a:

    d/dX( Qbar P H^3 dP/dX - Lx P H ) + d/dY( Qbar P H^3 dP/dY - Ly P H ) = 0,
    Lx,y = 6 mu U_x,y L / (p_a h_ref^2),   P = 1 on the outer edges.

Discretization: vertex-centred control volumes on a tensor grid.  Every geometric cell
between neighbouring grid lines carries four half-face flux *segments* (two in x, two in
y), each along the middle of the quarter of the control-volume face it carries.  A
segment is cut into *pieces* at its exact crossings with the slider's step edges (any
angle; :func:`physics.grid.split_segments`), each piece with its own recess and spacing.
The flux of a piece from its left point a to its right point b is the exponential
(Scharfetter–Gummel) scheme, the exact 1-D solution of the convection–diffusion flux with
frozen coefficients:

    J = l * ( F Pa + g B(Pe) (Pa - Pb) ),   F = Lam H,  g = Qbar(D) Pm H^3 / delta,
    Pe = F / g,  B(z) = z / (exp(z) - 1),   Pm = (Pa + Pb) / 2 of the segment,  D = D0 Pm H,

with l the segment's width and delta the piece's length (both / L).  The pieces of a
segment are in series: the pressure at each crossing makes the fluxes of all its pieces
equal (a tridiagonal system per segment), which is the exact 1-D chain across a step
inside a cell.  The pressure force is integrated piecewise linearly along the x-pieces
(they tile the cells), with the crossing pressures.  All of it is smooth in its
arguments, which keeps Newton's method quadratic.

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
from scipy.linalg import solve_banded

from .grid import GridSettings, make_grid, split_segments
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
        # objects built from this model on demand and kept with it (the surface quadrature,
        # interface and intermolecular force tables: physics.equilibrium)
        self.derived: dict = {}

        x, y = self.x, self.y
        dx, dy = np.diff(x), np.diff(y)
        xc = 0.5 * (x[1:] + x[:-1])
        yc = 0.5 * (y[1:] + y[:-1])
        XC, YC = np.meshgrid(xc, yc, indexing="ij")
        self.cell_recess = slider.recess(XC, YC)
        DX, DY = np.meshgrid(dx, dy, indexing="ij")
        ci, cj = np.meshgrid(np.arange(nx - 1), np.arange(ny - 1), indexing="ij")
        node = lambda i, j: (i * ny + j).ravel()  # noqa: E731
        # four segments per cell: x-bottom, x-top, y-left, y-right, each along the middle of
        # the quarter of the control-volume face it carries
        seg_a = np.concatenate([node(ci, cj), node(ci, cj + 1), node(ci, cj), node(ci + 1, cj)])
        seg_b = np.concatenate([node(ci + 1, cj), node(ci + 1, cj + 1), node(ci, cj + 1), node(ci + 1, cj + 1)])
        ncell = XC.size
        hor = np.concatenate([np.ones(2 * ncell, bool), np.zeros(2 * ncell, bool)])
        level = np.concatenate([YC - DY / 4, YC + DY / 4, XC - DX / 4, XC + DX / 4], axis=None)
        lo = np.concatenate([XC - DX / 2, XC - DX / 2, YC - DY / 2, YC - DY / 2], axis=None)
        hi = np.concatenate([XC + DX / 2, XC + DX / 2, YC + DY / 2, YC + DY / 2], axis=None)
        delta = np.concatenate([DX, DX, DY, DY], axis=None) / L
        length = np.concatenate([DY / 2, DY / 2, DX / 2, DX / 2], axis=None) / L
        self.seg_dir_x = hor
        self.seg_a, self.seg_b = seg_a, seg_b
        self.seg_delta, self.seg_len = delta, length
        self.n_seg = len(seg_a)
        # geometry on the grid: every segment cut at its exact crossings with the step edges
        # into pieces of constant recess, chained in series (see evaluate)
        pc = split_segments(slider.recess, slider.step_edges(), hor, level, lo, hi)
        self.pieces = pc
        self.pc_seg = pc.segment
        self.pc_delta = delta[pc.segment] * pc.fraction
        self.pc_h0, self.pc_c = self.spacing_coefficients(pc.x_m, pc.y_m, pc.recess_m)
        su, sv = c.velocity_field(pc.x_m, pc.y_m, L, B)  # local disk velocity (rotating disk)
        self.pc_lam = self.lam_scale * np.where(hor[pc.segment], su, sv)

        XN, YN = np.meshgrid(x, y, indexing="ij")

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
        self._build_crossings(x, y)

        # node recess: the shallowest piece touching the node (closure of the raised
        # region), so the minimum spacing over the slider is found on the nodes of step edges
        node_rec = np.full(nx * ny, np.inf)
        np.minimum.at(node_rec, seg_a, pc.recess_m[:self.n_seg])
        np.minimum.at(node_rec, seg_b, pc.recess_m[self._pc_last])
        self.node_h0, self.node_c = self.spacing_coefficients(XN.ravel(), YN.ravel(), node_rec)

        self._build_pattern()
        self._build_shear(XC, YC, DX, DY)

    # ----------------------------------------------------------------------------------
    def _build_crossings(self, x, y):
        """The points where segments are cut (crossings), in (segment, position) order, with
        what the series chain and the force integral need (see :meth:`evaluate`).

        Along a cut segment the pressure is continuous and the flux of every piece the same;
        the crossing pressures follow from a tridiagonal system per segment.  The pressure
        force is integrated piecewise linearly along the x-segments' pieces (they tile the
        cells), so a pad edge inside a cell ends the pressure where it lies, not at the next
        node: the crossings get weights and the end nodes of cut x-segments lose theirs."""
        pc, n_seg, L, B = self.pieces, self.n_seg, self.L, self.B
        after = n_seg + np.nonzero(pc.rank[n_seg:] > 0)[0]  # the piece after each crossing
        order = np.lexsort((pc.rank[after], pc.segment[after]))
        after = after[order]
        seg = pc.segment[after]
        nc = len(after)
        first = np.ones(nc, bool)
        first[1:] = seg[1:] != seg[:-1]
        last = np.ones(nc, bool)
        last[:-1] = seg[:-1] != seg[1:]
        before = np.where(first, seg, np.roll(after, 1))
        self.nc = nc
        self._cross = (after, before, first, last, seg)
        npc = len(pc.segment)
        # each piece's end points in the extended vector [P at nodes, P at crossings]
        left = self.seg_a[pc.segment].copy()
        right = self.seg_b[pc.segment].copy()
        left[after] = self.n_nodes + np.arange(nc)
        right[before] = self.n_nodes + np.arange(nc)
        self._pc_left, self._pc_right = left, right
        # and the crossings beside it (-1: a node)
        cl = np.full(npc, -1)
        cr = np.full(npc, -1)
        cl[after] = np.arange(nc)
        cr[before] = np.arange(nc)
        self._pc_cl, self._pc_cr = cl, cr
        self._pc_last = np.arange(n_seg)  # the last piece of every segment
        self._pc_last[seg[last]] = after[last]
        # force weights of the crossings; the end nodes of cut x-segments give back the part
        # of their trapezoid weight beyond the first / last crossing
        width = self.seg_len * L  # m, strip width
        length = self.seg_delta * L  # m
        on_x = self.seg_dir_x[seg]
        frac = pc.fraction
        w_c = np.where(on_x, width[seg] * length[seg] * (frac[before] + frac[after]) / 2, 0.0)
        xa = x[self.seg_a[seg] // len(y)]
        ya = y[self.seg_a[seg] % len(y)]
        xc = xa + pc.start[after] * length[seg]
        xp, yp = self.slider.pivot_m
        self._cross_weights = np.stack([w_c, w_c * (xp - xc) / L, w_c * (yp - ya) / B]) / (L * B)
        cut_x = np.unique(seg[on_x])
        for nodes, pieces in ((self.seg_a[cut_x], cut_x), (self.seg_b[cut_x], self._pc_last[cut_x])):
            dw = width[cut_x] * length[cut_x] * (frac[pieces] - 1) / 2
            xn, yn = x[nodes // len(y)], y[nodes % len(y)]
            fw = np.stack([dw, dw * (xp - xn) / L, dw * (yp - yn) / B]) / (L * B)
            for k in range(3):
                self.force_weights[k] += np.bincount(nodes, fw[k], self.n_nodes)

    def _cross_solve(self, alpha, beta, Pa, Pb, rhs_adjoint=None):
        """Crossing pressures (flux continuity at every crossing) and, with ``rhs_adjoint``
        (nc, k), the adjoint solution of the transposed system."""
        after, before, first, last, seg = self._cross
        nc = self.nc
        ab = np.zeros((3, nc))
        ab[1] = -(beta[before] + alpha[after])
        ab[0, 1:] = beta[after][:-1] * ~last[:-1]  # (c, c+1)
        ab[2, :-1] = alpha[before][1:] * ~first[1:]  # (c, c-1)
        rhs = -(np.where(first, alpha[before] * Pa[seg], 0.0) + np.where(last, beta[after] * Pb[seg], 0.0))
        Pc = solve_banded((1, 1), ab, rhs)
        if rhs_adjoint is None:
            return Pc, None
        abt = np.zeros((3, nc))  # the transpose: super and sub diagonals swapped
        abt[1] = ab[1]
        abt[0, 1:] = ab[2, :-1]
        abt[2, :-1] = ab[0, 1:]
        return Pc, solve_banded((1, 1), abt, rhs_adjoint)

    def spacing_coefficients(self, x, y, recess):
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

    def _build_shear(self, XC, YC, DX, DY):
        """Geometry of the air shear on the ABS: the pieces of the x-segments, which tile
        every cell (two half-height strips, cut at the step edges), with the pressure and
        its gradient of their cell."""
        ny = self.shape[1]
        i, j = np.meshgrid(np.arange(self.shape[0] - 1), np.arange(ny - 1), indexing="ij")
        cell_nodes = np.stack([(i * ny + j).ravel(), ((i + 1) * ny + j).ravel(),
                               (i * ny + j + 1).ravel(), ((i + 1) * ny + j + 1).ravel()], 1)
        ncell = XC.size
        pc = self.pieces
        on_x = self.seg_dir_x[pc.segment]
        cell = pc.segment[on_x] % ncell
        self.shear_nodes = cell_nodes[cell]
        self.shear_dx, self.shear_dy = DX.ravel()[cell], DY.ravel()[cell]
        self.shear_area = pc.fraction[on_x] * self.shear_dx * self.shear_dy / 2
        self.shear_h0, self.shear_c = self.pc_h0[on_x], self.pc_c[on_x]
        self.shear_u, self.shear_v = self.conditions.velocity_field(pc.x_m[on_x], pc.y_m[on_x], self.L, self.B)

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
        seg, n_seg = self.pc_seg, self.n_seg
        h = self.pc_h0 + self.pc_c @ v
        H, dH = self.air_spacing(h)
        Pa, Pb = P[self.seg_a], P[self.seg_b]
        Pm_seg = np.maximum(0.5 * (Pa + Pb), 1e-6)
        Pm = Pm_seg[seg]
        D = self.D0 * Pm * H
        qbar, dqbar = flow_factor(D, self.slip)
        lam = self.pc_lam
        F = lam * H
        H3 = H**3
        g = qbar * Pm * H3 / self.pc_delta
        Pe = F / g
        Bz, dBz = bernoulli(Pe)
        ell = self.seg_len[seg]
        # one piece: J = alpha Pa - beta Pb with alpha = l (F + g B(Pe)), beta = l g B(Pe)
        alpha = ell * (F + g * Bz)
        beta = ell * g * Bz
        # pieces in series: the pressure is continuous at every crossing and the flux of all
        # pieces of a segment equal (the exact 1-D chain with frozen coefficients)
        first_piece, last_piece = np.arange(n_seg), self._pc_last
        Pc = None
        W_c = 0.0
        if self.nc:
            seeds = None
            if jacobian:  # adjoint seeds: dJ/dPc (at each segment's first crossing) and dW/dPc
                _, before, first, _, _ = self._cross
                seeds = np.column_stack([np.where(first, -beta[before], 0.0), self._cross_weights.T])
            Pc, adj = self._cross_solve(alpha, beta, Pa, Pb, seeds)
            W_c = self._cross_weights @ (Pc - 1.0)
        Pext = P if Pc is None else np.concatenate([P, Pc])
        flux = alpha[first_piece] * Pa - beta[first_piece] * Pext[self._pc_right[first_piece]]
        R_full = np.bincount(self.seg_a, flux, self.n_nodes) - np.bincount(self.seg_b, flux, self.n_nodes)
        R = R_full[self.interior]
        Pm1 = P - 1.0
        W = self.force_weights @ Pm1 + W_c
        if not jacobian:
            return Evaluation(R, None, None, W, None, None)

        # e_k: d(output)/d(flux of piece k) through the chain: for the segment's own flux
        # [k is its first piece] - (lambda right of k - lambda left of k); for W the same
        # without the first term.  Then d/d alpha_k = e_k P_left, d/d beta_k = -e_k P_right,
        # d/dPa = alpha_first e_first, d/dPb = -beta_last e_last.
        npc = len(seg)
        e = np.zeros((npc, 4))
        e[first_piece, 0] = 1.0
        if self.nc:
            adj = np.vstack([adj, np.zeros((1, 4))])  # index -1: a node, lambda 0
            e -= adj[self._pc_cr] - adj[self._pc_cl]
        PL, PR = Pext[self._pc_left], Pext[self._pc_right]
        g_alpha = e * PL[:, None]
        g_beta = -e * PR[:, None]
        # alpha, beta as functions of g and F (d alpha/dg = d beta/dg)
        d_dg = ell * (Bz - Pe * dBz)
        da_dF = ell * (1 + dBz)
        db_dF = ell * dBz
        dg_dPm = H3 / self.pc_delta * (qbar + Pm * dqbar * self.D0 * H)
        dg_dH = Pm / self.pc_delta * (dqbar * self.D0 * Pm * H3 + 3 * qbar * H**2)
        gsum = g_alpha + g_beta
        dPm = (gsum * (d_dg * dg_dPm)[:, None])  # (npc, 4)
        dh = (gsum * (d_dg * dg_dH)[:, None] + (g_alpha * da_dF[:, None] + g_beta * db_dF[:, None]) * lam[:, None]
              ) * dH[:, None]
        dOut_dPm = np.stack([np.bincount(seg, dPm[:, k], n_seg) for k in range(4)], 1)  # per segment
        dOut_dPa = alpha[first_piece, None] * e[first_piece] + 0.5 * dOut_dPm
        dOut_dPb = -beta[last_piece, None] * e[last_piece] + 0.5 * dOut_dPm
        dJ_dPa, dJ_dPb = dOut_dPa[:, 0], dOut_dPb[:, 0]
        # R_a += J, R_b -= J
        vals = np.concatenate([dJ_dPa, dJ_dPb, -dJ_dPa, -dJ_dPb])[self._pat_ok]
        data = np.bincount(self._slot, vals, self._nnz)
        R_P = sp.csc_matrix((data, self._indices, self._indptr), shape=(self.n, self.n))
        Jv = dh[:, :1] * self.pc_c
        pa_node, pb_node = self.seg_a[seg], self.seg_b[seg]
        R_v = np.zeros((self.n_nodes, N_VARS))
        for k in range(N_VARS):
            R_v[:, k] = (np.bincount(pa_node, Jv[:, k], self.n_nodes)
                         - np.bincount(pb_node, Jv[:, k], self.n_nodes))
        R_v = R_v[self.interior]
        W_P = self.force_weights.copy()
        W_v = np.zeros((3, N_VARS))
        if self.nc:
            for k in range(3):
                W_P[k] += (np.bincount(self.seg_a, dOut_dPa[:, 1 + k], self.n_nodes)
                           + np.bincount(self.seg_b, dOut_dPb[:, 1 + k], self.n_nodes))
            W_v = dh[:, 1:].T @ self.pc_c
        W_P = W_P[:, self.interior]
        return Evaluation(R, R_P, R_v, W, W_P, W_v)

    # ----------------------------------------------------------------------------------
    def shear(self, p_int: np.ndarray, v: np.ndarray, jacobian: bool = True):
        """Air shear force on the ABS (N) along x and y, with Jacobians w.r.t. interior P
        and v: tau = mu U / (h + 2 lambda) - (h / 2) dp/dx  (likewise in y), lambda local or
        ambient (``Conditions.shear_mean_free_path``)."""
        c = self.conditions
        P = self.full_pressure(p_int)
        Pn = P[self.shear_nodes]  # (npoint, 4): (i,j), (i+1,j), (i,j+1), (i+1,j+1) of its cell
        Pc = Pn.mean(1)
        h = (self.shear_h0 + self.shear_c @ v)
        Hc, dH = self.air_spacing(h)
        hm = Hc * H_REF
        local = c.shear_mean_free_path == "local"
        lam_m = c.mean_free_path_m / np.maximum(Pc, 1e-6) if local else np.full_like(Pc, c.mean_free_path_m)
        ux, uy = self.shear_u, self.shear_v
        mu = c.viscosity_pa_s
        pa = self.pa
        gx = pa * (Pn[:, 1] + Pn[:, 3] - Pn[:, 0] - Pn[:, 2]) / (2 * self.shear_dx)
        gy = pa * (Pn[:, 2] + Pn[:, 3] - Pn[:, 0] - Pn[:, 1]) / (2 * self.shear_dy)
        den = hm + 2 * lam_m
        A = self.shear_area
        fx = np.sum((mu * ux / den - 0.5 * hm * gx) * A)
        fy = np.sum((mu * uy / den - 0.5 * hm * gy) * A)
        if not jacobian:
            return np.array([fx, fy]), None, None
        # derivatives
        dden_dPc = -2 * c.mean_free_path_m / np.maximum(Pc, 1e-6) ** 2 if local else np.zeros_like(Pc)
        dcou_dPc = -mu / den**2 * dden_dPc  # times U
        out_P = np.zeros((2, self.n_nodes))
        sx = np.array([-1, 1, -1, 1]) / 2
        sy = np.array([-1, -1, 1, 1]) / 2
        for k in range(4):
            nodes = self.shear_nodes[:, k]
            ddx = ux * dcou_dPc * 0.25 - 0.5 * hm * pa * sx[k] / self.shear_dx
            ddy = uy * dcou_dPc * 0.25 - 0.5 * hm * pa * sy[k] / self.shear_dy
            out_P[0] += np.bincount(nodes, ddx * A, self.n_nodes)
            out_P[1] += np.bincount(nodes, ddy * A, self.n_nodes)
        dh_m = dH * H_REF  # d hm / d h (h in H_REF units) times H_REF
        dfx_dh = (-mu * ux / den**2 - 0.5 * gx) * dh_m * A
        dfy_dh = (-mu * uy / den**2 - 0.5 * gy) * dh_m * A
        out_v = np.stack([dfx_dh @ self.shear_c, dfy_dh @ self.shear_c])
        return np.array([fx, fy]), out_P[:, self.interior], out_v

    def node_spacing(self, v: np.ndarray) -> np.ndarray:
        """True spacing (m) at every node, shape (nx, ny)."""
        return ((self.node_h0 + self.node_c @ v) * H_REF).reshape(self.shape)
