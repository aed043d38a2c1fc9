"""Figures (matplotlib, Agg backend): pressure and spacing maps of an equilibrium."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .files import save_figure


def _mpl():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_equilibrium(eq, slider, out_dir: Path, title: str = "") -> list[Path]:
    """Save ``pressure.png`` (gauge pressure map, ambient-relative), ``recess.png`` (the
    slider's recess map as the solver sees it: check an imported slider at a glance) and
    ``spacing.png`` (local spacing, log colour scale) into ``out_dir``."""
    plt = _mpl()
    from matplotlib.colors import LogNorm

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    f, pa = eq.pressure, slider.conditions.ambient_pressure_pa
    xm, ym = f.x_m * 1e3, f.y_m * 1e3
    tx, ty = (v * 1e3 for v in slider.transducer_m)
    px, py = (v * 1e3 for v in slider.pivot_m)
    q = (f.p_pa - pa) / pa
    lim = np.abs(q).max()
    h = np.maximum(f.spacing_m * 1e9, 0.1)
    maps = [
        ("pressure.png", q, dict(cmap="RdBu_r", vmin=-lim, vmax=lim, shading="gouraud"), "(p - p_a) / p_a",
         f"air-bearing pressure: peak {f.p_pa.max() / pa:.1f} p_a", "transducer"),
        ("recess.png", f.recess_m * 1e9, dict(cmap="cividis_r", shading="nearest"),
         "recess below the ABS plane (nm)", f"recess map ({len(f.x_m)} x {len(f.y_m)} grid)", "transducer"),
        ("spacing.png", h, dict(cmap="viridis", norm=LogNorm(vmin=max(h.min(), 0.1), vmax=h.max()),
                                shading="nearest"), "spacing (nm)",
         f"spacing: d* = {eq.min_spacing_nm:.2f} nm, pitch {eq.pitch_urad:.1f} urad, roll {eq.roll_urad:.2f} urad",
         f"transducer: {eq.fh_transducer_nm:.2f} nm"),
    ]
    paths = []
    for name, field_, style, cbar, what, tlabel in maps:
        fig, ax = plt.subplots(figsize=(7.5, 5))
        im = ax.pcolormesh(xm, ym, field_.T, **style)
        fig.colorbar(im, ax=ax, label=cbar)
        ax.plot(tx, ty, "r+", ms=10, label=tlabel)
        ax.plot(px, py, "x", color="0.5", ms=7, label="pivot")
        ax.set(xlabel="x (mm), leading edge at 0", ylabel="y (mm)", aspect="equal", title=f"{title} {what}")
        ax.title.set_fontsize(10)
        ax.legend(loc="lower left", fontsize=8)
        fig.tight_layout()
        paths.append(out_dir / name)
        save_figure(fig, paths[-1])
        plt.close(fig)
    return paths
