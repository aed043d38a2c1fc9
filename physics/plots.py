"""Figures (matplotlib, Agg backend): pressure and spacing maps of an equilibrium."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._io import save_figure
from .reynolds import H_REF


def _mpl():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_equilibrium(eq, out_dir: Path, title: str = "") -> list[Path]:
    """Save ``pressure.png`` (gauge pressure map, ambient-relative), ``recess.png`` (the
    slider's recess map as the solver sees it: check an imported slider at a glance) and
    ``spacing.png`` (local spacing, log colour scale) into ``out_dir``."""
    plt = _mpl()
    from matplotlib.colors import LogNorm

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    f = eq.pressure
    xm, ym = f.x_m * 1e3, f.y_m * 1e3
    tx, ty = (v * 1e3 for v in eq._model.slider.transducer_m)
    paths = []

    fig, ax = plt.subplots(figsize=(7.5, 5))
    q = (f.p_pa - eq._model.pa) / eq._model.pa
    lim = np.abs(q).max()
    im = ax.pcolormesh(xm, ym, q.T, cmap="RdBu_r", vmin=-lim, vmax=lim, shading="gouraud")
    fig.colorbar(im, ax=ax, label="(p - p_a) / p_a")
    ax.plot(tx, ty, "k+", ms=10, label="transducer")
    ax.set(xlabel="x (mm), leading edge at 0", ylabel="y (mm)", aspect="equal",
           title=f"{title} air-bearing pressure: peak {f.p_pa.max() / eq._model.pa:.1f} p_a")
    ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    paths.append(out_dir / "pressure.png")
    save_figure(fig, paths[-1])
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7.5, 5))
    rec = eq._model.node_h0.reshape(eq._model.shape) * H_REF * 1e9
    im = ax.pcolormesh(xm, ym, rec.T, cmap="cividis_r", shading="nearest")
    fig.colorbar(im, ax=ax, label="recess below the ABS plane (nm)")
    ax.plot(tx, ty, "r+", ms=10, label="transducer")
    px, py = (v * 1e3 for v in eq._model.slider.pivot_m)
    ax.plot(px, py, "wx", ms=8, label="pivot")
    ax.set(xlabel="x (mm), leading edge at 0", ylabel="y (mm)", aspect="equal",
           title=f"{title} recess map ({len(f.x_m)} x {len(f.y_m)} grid)")
    ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    paths.append(out_dir / "recess.png")
    save_figure(fig, paths[-1])
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7.5, 5))
    h = np.maximum(f.spacing_m * 1e9, 0.1)
    im = ax.pcolormesh(xm, ym, h.T, cmap="viridis", norm=LogNorm(vmin=max(h.min(), 0.1), vmax=h.max()),
                       shading="nearest")
    fig.colorbar(im, ax=ax, label="spacing (nm)")
    ax.plot(tx, ty, "r+", ms=10, label=f"transducer: {eq.fh_transducer_nm:.2f} nm")
    ax.set(xlabel="x (mm)", ylabel="y (mm)", aspect="equal",
           title=f"{title} spacing: d* = {eq.min_spacing_nm:.2f} nm, pitch {eq.pitch_urad:.1f} urad, "
                 f"roll {eq.roll_urad:.2f} urad")
    ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    paths.append(out_dir / "spacing.png")
    save_figure(fig, paths[-1])
    plt.close(fig)
    return paths
