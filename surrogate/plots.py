"""Figures of surrogate predictions against the solver: d*(TP) curves with stability and
boundaries, and the stability map of a screen."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _runs(mask):
    """(start, stop) index pairs of the runs of equal values in a boolean array."""
    mask = np.asarray(mask, bool)
    edges = np.flatnonzero(np.diff(mask.astype(int))) + 1
    return list(zip(np.r_[0, edges], np.r_[edges, len(mask)]))


def plot_branch(ax, tp, ds, stable, color, label=None, lw=1.5, marker=None):
    """One branch: solid where stable, dashed where unstable (the legend entry on a stable
    run, solid, where there is one); ``marker`` marks its points."""
    tp, ds, stable = np.asarray(tp), np.asarray(ds), np.asarray(stable, bool)
    if not len(tp):
        return
    runs = _runs(stable)
    labelled = next((r for r in runs if stable[r[0]]), runs[0])
    for a, b in runs:
        hi = min(b + 1, len(tp))  # overlap one point so the line is continuous
        ax.plot(tp[a:hi], ds[a:hi], ls="-" if stable[a] else "--", color=color, lw=lw, marker=marker, ms=4,
                label=label if (a, b) == labelled else None)


def design_curves(ax, curves: dict, bnd: dict, j: int, verified: dict | None = None, solver_branches=None) -> None:
    """d*(TP) of design ``j`` of ``curves`` (:meth:`Surrogate.branch_curves`) and ``bnd``
    (:meth:`Surrogate.boundaries`): the surrogate's branches with a +-2 std band and its
    onset / end; optionally the solver's full branches (``solver_branches``: a list of
    (tp, d*, stable) arrays, e.g. a dataset's) and a verification row (its local traces
    and verified boundaries)."""
    for k, (tp, ds, st) in enumerate(solver_branches or []):
        plot_branch(ax, tp, ds, st, "0.55", lw=3.0, label="solver (full trace)" if k == 0 else None)
    for name, color in (("flying", "C0"), ("contact", "C3")):
        c = curves[name]
        plot_branch(ax, c["tp_nm"][j], c["min_spacing_nm"][j], c["p_stable"][j] >= 0.5, color,
                    label=f"surrogate, {name}")
        ax.fill_between(c["tp_nm"][j], c["min_spacing_nm"][j] - 2 * c["min_spacing_nm_std"][j],
                        c["min_spacing_nm"][j] + 2 * c["min_spacing_nm_std"][j], color=color, alpha=0.15, lw=0)
    ax.errorbar([bnd["onset_tp_nm"][j], bnd["end_tp_nm"][j]], [bnd["onset_min_spacing_nm"][j],
                                                                bnd["end_min_spacing_nm"][j]],
                xerr=[bnd["onset_tp_nm_std"][j], bnd["end_tp_nm_std"][j]], fmt="o", mfc="none", color="C2", ms=9,
                mew=2, label="predicted onset / end")
    if verified is not None:
        for k, pc in enumerate(verified.get("pieces", {}).values()):
            # (marked: started from the surrogate's attitudes, a piece may be two states long)
            plot_branch(ax, pc["tp_nm"], pc["min_spacing_nm"], pc["stable"], "k", lw=0.9, marker="o",
                        label="solver, near the prediction" if k == 0 else None)
        ax.plot([verified["onset_tp_nm"], verified["end_tp_nm"]],
                [verified["onset_min_spacing_nm"], verified["end_min_spacing_nm"]], "*", color="gold", mec="k",
                ms=14, label="verified onset / end")
    ax.set(xlabel="TP* (nm)", ylabel="d* (nm)")
    ax.text(0.01, 0.01, "solid: stable, dashed: unstable; band: ±2 ensemble std", transform=ax.transAxes,
            fontsize=8, va="bottom")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)


def curves_figure(path, curves, bnd, j, title, verified=None, solver_branches=None) -> str:
    """One design's :func:`design_curves` as a PNG (written atomically)."""
    from physics.files import save_figure

    plt = _pyplot()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6.6, 4.6))
    design_curves(ax, curves, bnd, j, verified, solver_branches)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    save_figure(fig, Path(path))
    plt.close(fig)
    return str(path)


def stability_map(path, table: dict, x: str, y: str, color: str = "predicted_onset_min_spacing_nm",
                  threshold: float | None = None, title: str = "", domain: dict | None = None) -> str:
    """Scatter of a screen over two design parameters, coloured by ``color`` (default the
    lowest stable flying d*: the predicted onset's), verified designs circled, flagged ones
    crossed, designs outside the training domain (``table["in_domain"]``) grey, the
    threshold's contour drawn where the designs allow one; ``domain`` ({name: (lo, hi)},
    :attr:`Surrogate.domain`) outlines the training ranges."""
    from physics.files import save_figure

    plt = _pyplot()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7.0, 5.2))
    xs, ys, c = np.asarray(table[x]), np.asarray(table[y]), np.asarray(table[color])
    n = len(xs)
    sc = ax.scatter(xs, ys, c=c, s=max(2.0, min(30.0, 6e4 / max(n, 1))), cmap="viridis", lw=0, rasterized=n > 2000)
    fig.colorbar(sc, ax=ax, label=_LABELS.get(color, color))
    handles = []
    if threshold is not None and n >= 10 and np.isfinite(c).sum() >= 10:
        try:
            ok = np.isfinite(c)
            cs = ax.tricontour(xs[ok], ys[ok], c[ok], levels=[threshold], colors="k", linewidths=1.8,
                               linestyles="--")
            ax.clabel(cs, fmt={threshold: f"d* = {threshold:g} nm"}, fontsize=8)
        except (ValueError, RuntimeError):  # degenerate triangulation: no contour
            pass
    v = np.asarray(table.get("verified", np.zeros(n, bool)), bool)
    fl = np.asarray(table.get("flagged", np.zeros(n, bool)), bool)
    out = ~np.asarray(table.get("in_domain", np.ones(n, bool)), bool)
    if out.any():  # extrapolated designs greyed out
        handles.append(ax.scatter(xs[out], ys[out], s=max(4.0, min(40.0, 8e4 / max(n, 1))), c="0.75", lw=0,
                                  rasterized=n > 2000, label=f"outside the training domain ({int(out.sum())})"))
    if domain and x in domain and y in domain:
        (x0, x1), (y0, y1) = domain[x], domain[y]
        handles.append(ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ec="0.3", lw=1.2,
                                                  ls=":", label="training domain")))
    if v.any():
        handles.append(ax.scatter(xs[v], ys[v], s=110, facecolors="none", edgecolors="k", lw=1.8,
                                  label="verified by the solver"))
    if fl.any():
        handles.append(ax.scatter(xs[fl], ys[fl], s=130, marker="x", c="r", lw=2.2,
                                  label="flagged: surrogate wrong beyond its std"))
    if handles:
        ax.legend(handles=handles, fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2, frameon=False)
    ax.set(xlabel=_LABELS.get(x, x), ylabel=_LABELS.get(y, y), title=title)
    fig.tight_layout()
    save_figure(fig, Path(path))
    plt.close(fig)
    return str(path)


_LABELS = {"lube_nm": "lubricant thickness t (nm)", "steepness": "protrusion steepness (width scale)",
           "predicted_onset_min_spacing_nm": "lowest stable flying d* (nm, predicted onset)",
           "predicted_onset_tp_nm": "critical TP* (nm, predicted onset)",
           "sigma_nm": "asperity height std σ (nm)", "load_gf": "load (gf)", "speed_m_s": "disk speed (m/s)",
           "adhesion_energy_j_m2": "adhesion energy Δγ (J/m²)"}
