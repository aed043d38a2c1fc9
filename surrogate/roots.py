"""Root finding along the surrogate's branch curves: the grid in the branch coordinate
``s`` (with the continuation past the traced ends), which segments of TP(s) - query
bracket a root (and which roots are only a wiggle), the secant point of a bracket, and the
ensemble statistics at the roots.  Pure functions on tensors, used by
:class:`surrogate.predict.Surrogate`.
"""

from __future__ import annotations

import math

import torch

# The dataset's sweeps start at the low end of the TP range (the flying branch at s = 0)
# and end at its top (the contact branch at s = 1); the network's TP there misses the
# range's ends by up to ~1 nm, which left e.g. TP = 0 (heater off) without a flying state
# for a quarter of the designs.  The end pins bring the curves to the range's ends; what
# is left (the head's own error, models without end landmarks) the continuation covers:
# those two branch ends are continued by the network a little beyond s = 0 / s = 1, for
# queries inside the training TP range only.
END_EXTENSION = 0.1  # in branch_frac (the raw network's gap is <= 0.05 on the shipped surrogate)


def branch_grid(branch: int, m: int, extend: bool, nodes=()) -> tuple[torch.Tensor, torch.Tensor]:
    """(s nodes, whether each segment lies in the continuation): ``m`` nodes on [0, 1] and
    ``nodes``, plus with ``extend`` nodes of the same spacing down to -END_EXTENSION
    (flying) or up to 1 + END_EXTENSION (contact)."""
    s = torch.linspace(0, 1, m)
    if extend:
        more = torch.arange(1, math.ceil(END_EXTENSION * (m - 1)) + 1) / (m - 1)
        s = torch.cat([-more.flip(0), s]) if branch == 0 else torch.cat([s, 1 + more])
    s = torch.unique(torch.cat([s, torch.tensor(list(nodes), dtype=s.dtype)]))  # sorted
    ext = s[1:] <= 0 if branch == 0 else s[:-1] >= 1
    return s, ext & extend


WIGGLE_NM = 0.1  # a curve that stays this close to the query TP between two roots only wiggles


def wiggle_roots(qi, j, p, g) -> torch.Tensor:
    """Which roots (query qi, segment j, sorted by query then segment; P(stable) p) to drop:
    the later of two consecutive roots of a query on one branch with the same predicted
    stability, where the curve between them (g = TP(s) - query at the nodes) stays within
    WIGGLE_NM of the query -- a wiggle of the network well inside its TP error (~0.2 nm),
    not a second equilibrium (the shipped dataset's branches have none such: a branch gives
    two states at one TP only on either side of a fold, which differ in stability)."""
    drop = torch.zeros(len(qi), dtype=torch.bool)
    same = torch.nonzero((qi[1:] == qi[:-1]) & ((p[1:] >= 0.5) == (p[:-1] >= 0.5))).flatten()
    for r in same.tolist():
        between = g[qi[r], int(j[r]) + 1:int(j[r + 1]) + 1]  # the nodes between the two roots
        if between.abs().max() < WIGGLE_NM:
            drop[r + 1] = True
    return drop


def continued_crossings(cross, g, ext, branch, inside):
    """Crossings (Q, segments) with the continuation's kept only where it belongs: for a
    query inside the TP range beyond the curve's end (g = TP(s) - query at the end node
    > 0 before the flying branch's start, < 0 past the contact branch's top), the one
    nearest the end (the continued curve may bend back: no second state from that).  A
    root exactly at the end node is the last in-range segment's."""
    n_seg = ext.numel()
    k = int(ext.sum())
    idx = torch.arange(n_seg)
    if branch == 0:  # continuation before s = 0: segments 0 .. k-1, the end node k
        end = g[:, k]
        beyond = inside & (end > 0)
        ce = cross & ext & beyond[:, None]
        keep = torch.where(ce, idx, -1).max(1).values
    else:  # continuation past s = 1: segments n_seg-k .. n_seg-1, the end node n_seg-k
        end = g[:, n_seg - k]
        beyond = inside & (end < 0)
        ce = cross & ext & beyond[:, None]
        keep = torch.where(ce, idx, n_seg).min(1).values
    out = (cross & ~ext) | (ce & (idx[None] == keep[:, None]))
    if branch == 1:
        out[:, n_seg - k - 1] |= end == 0  # the top's own root (its segment is the continuation's)
    return out


def ensemble_stats(y: torch.Tensor, logit: torch.Tensor):
    """Over the members (dim 0): target means, population stds, mean P(stable)."""
    return y.mean(0), pop_std(y), torch.sigmoid(logit).mean(0)


def pop_std(x: torch.Tensor) -> torch.Tensor:
    """Population std over the members (dim 0); 0 for a one-member ensemble (torch's own
    warns there)."""
    return (x - x.mean(0)).square().mean(0).sqrt()


def unique_rows(d: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(unique rows, inverse) of a float32 design matrix; for up to two columns through one
    int64 key per row (a 1-D sort: several times faster than ``torch.unique(dim=0)``)."""
    if not len(d):
        return d, torch.zeros(0, dtype=torch.long)
    if d.shape[1] > 2:
        return torch.unique(d, dim=0, return_inverse=True)
    bits = d.contiguous().view(torch.int32).to(torch.int64) & 0xFFFFFFFF
    key = bits[:, 0] if d.shape[1] == 1 else (bits[:, 0] << 32) | bits[:, 1]
    uk, inv = torch.unique(key, return_inverse=True)
    first = torch.full((len(uk),), len(d), dtype=torch.long).scatter_reduce(
        0, inv, torch.arange(len(d)), reduce="amin")
    return d[first], inv


def secant(lo_s, hi_s, lo_g, hi_g):
    den = lo_g - hi_g
    w = torch.where(den != 0, lo_g / torch.where(den != 0, den, torch.ones_like(den)), torch.full_like(den, 0.5))
    return lo_s + w.clamp(0, 1) * (hi_s - lo_s)


def nanstd(x: torch.Tensor) -> torch.Tensor:
    """Population std over dim 0 ignoring NaN (NaN where fewer than one value)."""
    ok = ~torch.isnan(x)
    n = ok.sum(0)
    mean = torch.where(ok, x, torch.zeros_like(x)).sum(0) / n.clamp(min=1)
    var = torch.where(ok, (x - mean) ** 2, torch.zeros_like(x)).sum(0) / n.clamp(min=1)
    return torch.where(n > 0, var.sqrt(), torch.full_like(mean, math.nan))
