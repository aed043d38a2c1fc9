"""Reproduce the lubricant-contact stability study (spec §6) on the femto-public slider.

For each case (lubricant thickness t and protrusion profile) three branch pieces are
traced by pseudo-arclength continuation in TP:

* ``flying``: from TP = 0 up the stable flying branch to its fold (point A, the onset of
  instability: the protrusion sinks into the lubricant and adhesion outgrows the air
  bearing's stiffening), then on along the unstable branch beyond the fold;
* ``contact_up`` / ``contact_down``: the solid-contact branch the slider jumps to at the
  fold, followed up in TP and down in TP until it loses stability (point C: below C no
  contact state is stable; above it solid contact has restored stability).

Case results are cached as JSON in ``OUT/cases`` (atomic writes), so an interrupted study
resumes without recomputing finished cases.  ``make_figures`` draws Figs. 4-12.
"""

from __future__ import annotations

import json
import time
from concurrent.futures import Executor
from dataclasses import asdict
from pathlib import Path

import numpy as np

from .continuation import trace_branches
from .equilibrium import NM
from .files import atomic_write_text, save_figure
from .interface import InterfaceParams, interface_pressures
from .jobs import run_parallel
from .loading import load_slider

CASES = {
    "t0.8_B": (0.8, "B"),
    "t1.0_B": (1.0, "B"),
    "t1.2_B": (1.2, "B"),
    "t1.0_I": (1.0, "I"),
    "t1.0_J": (1.0, "J"),
}
CASE_SCHEMA = 2  # version of the case records kept in cases/ (2: points are Equilibrium.record() rows)


def _point_record(eq) -> dict:
    return {"tp_nm": eq.protrusion_nm, **eq.record()}


def _branch_record(br) -> dict:
    return {
        "converged": br.converged, "message": br.message, "newton_iterations": br.newton_iterations,
        "steps_rejected": br.steps_rejected, "rejected_iterations": br.rejected_iterations,
        "points": [_point_record(p) for p in br.points],
        "boundaries": [{"tp_nm": b.tp_nm, "min_spacing_nm": b.min_spacing_nm, "kind": b.kind, "index": b.index,
                        "stable_before": b.stable_before, "stable_after": b.stable_after} for b in br.boundaries],
    }


def run_case(name: str, slider_name: str = "femto-public", tp_max: float = 45.0, grid=None) -> dict:
    """Trace one case; returns a JSON-able record (branches, A, B, C, disturbances)."""
    t_lube, profile = CASES[name]
    slider = load_slider(slider_name)
    ip = InterfaceParams(lube_thickness_m=t_lube * NM)
    t0 = time.perf_counter()
    out = {"name": name, "schema": CASE_SCHEMA, "lube_nm": t_lube, "profile": profile, "tp_max_nm": tp_max,
           "grid": _grid_key(grid), "end": None}
    tr = trace_branches(slider, (0.0, tp_max), interface=ip, profile=profile, grid=grid)
    flying, onset, end = tr.flying, tr.onset, tr.end
    out["flying"] = _branch_record(flying)
    out["onset"] = None if onset is None else {"tp_nm": onset.tp_nm, "min_spacing_nm": onset.min_spacing_nm,
                                                "kind": onset.kind}
    out["jump"] = tr.jump
    for key in ("contact_up", "contact_down"):
        if getattr(tr, key) is not None:
            out[key] = _branch_record(getattr(tr, key))
    if end is not None:
        out["end"] = {"tp_nm": end.tp_nm, "min_spacing_nm": end.min_spacing_nm, "kind": end.kind}
    if name == "t1.0_B" and onset is not None:
        out["disturbance"] = _disturbances(slider, ip, profile, flying, onset, end)
    out["seconds"] = time.perf_counter() - t0
    return out


def _disturbances(slider, ip, profile, flying, onset, end) -> dict:
    """Fig. 7: net force vs +-2 % spacing disturbance at A (onset), B (an unstable state on
    the branch beyond the fold, at mid TP of the instability region) and C (end)."""
    res = {}
    pts = {"A": onset.point}
    if end is not None:
        pts["C"] = end.point
        tp_b = 0.5 * (onset.tp_nm + end.tp_nm)
        unstable = [p for p in flying.points[onset.index:] if not p.stable]
        if unstable:
            pts["B"] = min(unstable, key=lambda p: abs(p.protrusion_nm - tp_b))
    for key, eq in pts.items():
        d = eq.disturbance(0.02, 21)
        res[key] = {"tp_nm": eq.protrusion_nm, "min_spacing_nm": eq.min_spacing_nm, "stable": bool(eq.stable),
                    "fraction": d.fraction.tolist(), "delta_nm": d.delta_nm.tolist(),
                    "net_force_n": d.net_force_n.tolist()}
    return res


def _grid_key(grid) -> list[int]:
    from .grid import GridSettings

    g = grid or GridSettings()
    return [g.nx, g.ny]


def _write_json(path: Path, data) -> None:
    atomic_write_text(path, json.dumps(data, indent=1))


def run_study(out_dir, slider_name: str = "femto-public", tp_max: float = 45.0, workers: int | None = None,
              executor: Executor | None = None, cases=None, progress: bool = True, grid=None) -> dict:
    """Compute (or resume) every case, write ``study.json`` and the figures into ``out_dir``.

    Finished cases are kept in ``out_dir/cases/*.json`` and reused when the TP range and
    grid match, so an interrupted study picks up where it stopped.  Cases run in parallel
    on ``workers`` processes, or on any ``concurrent.futures`` ``executor``."""
    out_dir = Path(out_dir)
    case_dir = out_dir / "cases"
    case_dir.mkdir(parents=True, exist_ok=True)
    names = list(cases or CASES)
    results = {}
    todo = []
    for n in names:
        f = case_dir / f"{n}.json"
        if f.exists():
            rec = json.loads(f.read_text())
            if (rec.get("schema") == CASE_SCHEMA and rec.get("tp_max_nm") == tp_max
                    and rec.get("grid") == _grid_key(grid)):
                results[n] = rec
                continue
        todo.append(n)
    def store(job, rec):
        _write_json(case_dir / f"{job[0]}.json", rec)
        results[job[0]] = rec

    run_parallel(run_case, [(n, slider_name, tp_max, grid) for n in todo], store, executor, workers, progress,
                 desc="study cases", total=len(names), done=len(names) - len(todo))
    summary = summarize(results, slider_name)
    _write_json(out_dir / "study.json", summary)
    make_figures(results, out_dir, slider_name)
    return summary


def summarize(results: dict, slider_name: str) -> dict:
    rows = {}
    for n, r in results.items():
        rows[n] = {"lube_nm": r["lube_nm"], "profile": r["profile"], "onset": r["onset"], "end": r["end"],
                   "jump": r.get("jump"), "seconds": r["seconds"],
                   "points": sum(len(r[k]["points"]) for k in ("flying", "contact_up", "contact_down") if k in r)}
    return {"slider": slider_name, "interface": asdict(InterfaceParams()), "cases": rows,
            "notes": ("onset = fold of the stable flying branch (A); end = where the solid-contact branch "
                      "loses stability when TP decreases (C); between them the slider has no stable state "
                      "with d* between the two branches, and the jump at the fold is recorded.")}


# ---------------------------------------------------------------------------------------
# figures


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _pieces(rec):
    for key in ("flying", "contact_up", "contact_down"):
        if rec.get(key):
            yield key, rec[key]["points"]


def _arr(points, key):
    return np.array([p[key] for p in points], float)


def _plot_branches(ax, rec, ykey="min_spacing_nm", color="C0", label=None, marks=True):
    """Stable states solid, unstable dashed; the fold's jump as an arrow."""
    first = True
    for _, pts in _pieces(rec):
        tp, y = _arr(pts, "tp_nm"), _arr(pts, ykey)
        st = np.array([p["stable"] for p in pts])
        ys = np.where(st, y, np.nan)
        yu = np.where(~st, y, np.nan)
        # keep the lines joined at stability changes
        for i in range(1, len(st)):
            if st[i] != st[i - 1]:
                ys[i - 1 if not st[i - 1] else i] = y[i - 1 if not st[i - 1] else i]
        ax.plot(tp, ys, "-", color=color, lw=1.8, label=label if first else None)
        ax.plot(tp, yu, "--", color=color, lw=1.2, alpha=0.8)
        first = False
    if marks and ykey == "min_spacing_nm" and rec.get("jump") and rec.get("onset"):
        j = rec["jump"]
        ax.annotate("", xy=(j["tp_nm"], j["to_min_spacing_nm"]), xytext=(j["tp_nm"], j["from_min_spacing_nm"]),
                    arrowprops=dict(arrowstyle="->", color=color, lw=1.0, ls=":"))


_UNSTABLE_NOTE = "solid: stable, dashed: unstable, dotted arrow: jump at the fold"
_MARKS = (("A", "o"), ("B", "s"), ("C", "^"))


def _fig04_dstar_vs_tp(plt, results, slider):
    """Fig. 4: d* vs TP of the base case with the points A, B, C."""
    base = results.get("t1.0_B")
    if not base:
        return None
    fig, ax = plt.subplots(figsize=(7, 4.5))
    _plot_branches(ax, base, label="t = 1.0 nm, profile B")
    dist = base.get("disturbance", {})
    for key, mk in _MARKS:
        if key in dist:
            ax.plot(dist[key]["tp_nm"], dist[key]["min_spacing_nm"], mk, color="k", ms=7)
            ax.annotate(key, (dist[key]["tp_nm"], dist[key]["min_spacing_nm"]), textcoords="offset points",
                        xytext=(6, 6))
    ax.axhline(1.0, color="0.6", lw=0.8, ls=":")
    ax.text(30, 1.08, "d* = t (lubricant surface)", color="0.4", fontsize=8)
    ax.axhline(0.0, color="0.6", lw=0.8)
    ax.set(xlabel="protrusion TP* (nm)", ylabel="minimum spacing d* (nm)",
           title=f"Fig. 4  d* vs TP ({_UNSTABLE_NOTE})")
    ax.title.set_fontsize(9)
    ax.legend()
    return fig


def _force_figure(keys, title):
    """Figs. 5, 6, 9: forces along the branches of the base case."""
    def draw(plt, results, slider):
        base = results.get("t1.0_B")
        if not base:
            return None
        fig, ax = plt.subplots(figsize=(7, 4.5))
        for k, (key, lab) in enumerate(keys):
            _plot_branches(ax, base, ykey=f"force_{key}_n", color=f"C{k}", label=lab, marks=False)
        ax.set(xlabel="protrusion TP* (nm)", ylabel="force (N)", title=f"{title} vs TP (t = 1.0 nm)")
        ax.legend(fontsize=8)
        ax.text(0.01, 0.01, "solid: stable, dashed: unstable", transform=ax.transAxes, fontsize=7, color="0.4")
        return fig
    return draw


def _fig07_disturbance(plt, results, slider):
    """Fig. 7: the net vertical force under spacing disturbances at A, B, C."""
    dist = (results.get("t1.0_B") or {}).get("disturbance", {})
    if not dist:
        return None
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for key, mk in _MARKS:
        if key in dist:
            d = dist[key]
            ax.plot(100 * np.array(d["fraction"]), 1e3 * np.array(d["net_force_n"]), mk + "-", ms=3,
                    label=f"{key}: TP {d['tp_nm']:.2f} nm, d* {d['min_spacing_nm']:.2f} nm"
                          f" ({'stable' if d['stable'] else 'unstable'})")
    ax.axhline(0, color="0.5", lw=0.8)
    ax.set(xlabel="spacing disturbance (% of h_te), pitch and roll fixed", ylabel="net vertical force (mN)",
           title="Fig. 7  net force under spacing disturbances (restoring: falls with spacing)")
    ax.title.set_fontsize(9)
    ax.legend(fontsize=8)
    return fig


def _fig08_adhesion_vs_spacing(plt, results, slider):
    """Fig. 8: adhesion and its parts vs the local spacing, with d* at A and C."""
    base = results.get("t1.0_B")
    if not base:
        return None
    dist = base.get("disturbance", {})
    d = np.linspace(-1.5, 5, 600) * NM
    pr = interface_pressures(d, InterfaceParams(lube_thickness_m=1.0 * NM))
    fig, ax = plt.subplots(figsize=(7, 4.5))
    tot = pr["adhesion_noncontact"] + pr["adhesion_lube"] + pr["adhesion_solid"]
    ax.plot(d / NM, tot / 1e6, "k-", lw=2, label="total adhesion")
    for k, lab in (("adhesion_noncontact", "non-contact"), ("adhesion_lube", "lubricant"),
                   ("adhesion_solid", "solid contact")):
        ax.plot(d / NM, pr[k] / 1e6, label=lab)
    ax.plot(d / NM, pr["contact"] / 1e6, ":", color="0.3", label="contact pressure")
    ax.set_ylim(0, 1.3 * tot.max() / 1e6)
    for key in ("A", "C"):
        if key in dist:
            ax.axvline(dist[key]["min_spacing_nm"], color="0.5", ls="--", lw=0.8)
            ax.text(dist[key]["min_spacing_nm"], ax.get_ylim()[1] * 0.9, f" d* at {key}", color="0.3")
    ax.set(xlabel="local spacing d (nm)", ylabel="pressure (MPa)",
           title="Fig. 8  adhesion and its parts vs spacing (t = 1.0 nm)")
    ax.legend(fontsize=8)
    return fig


def _group_figure(group, title, label):
    """Figs. 10, 12: d* vs TP of a group of cases, with their onsets and ends."""
    def draw(plt, results, slider):
        present = [g for g in group if g in results]
        if not present:
            return None
        fig, ax = plt.subplots(figsize=(7, 4.5))
        for k, g in enumerate(present):
            r = results[g]
            lab = label(r)
            if r["onset"]:
                lab += f": onset TP {r['onset']['tp_nm']:.2f}, d* {r['onset']['min_spacing_nm']:.2f} nm"
            _plot_branches(ax, r, color=f"C{k}", label=lab)
            if r["onset"]:
                ax.plot(r["onset"]["tp_nm"], r["onset"]["min_spacing_nm"], "o", color=f"C{k}")
            if r["end"]:
                ax.plot(r["end"]["tp_nm"], r["end"]["min_spacing_nm"], "^", color=f"C{k}")
        ax.axhline(0.0, color="0.6", lw=0.8)
        ax.set(xlabel="protrusion TP* (nm)", ylabel="minimum spacing d* (nm)",
               title=f"{title}\n(o onset / critical point, ^ end of instability; {_UNSTABLE_NOTE})")
        ax.title.set_fontsize(9)
        ax.legend(fontsize=8)
        return fig
    return draw


def _fig11_protrusion_profiles(plt, results, slider):
    """Fig. 11: the protrusion profiles I, B, J along and across the slider."""
    pz = slider.protrusion
    fig, axs = plt.subplots(1, 2, figsize=(9, 3.8))
    x = np.linspace(pz.center_m[0] - 1.3 * pz.half_width_m[0] * 1.25, slider.length_m, 400)
    wy = 1.3 * pz.half_width_m[1] * 1.25
    y = np.linspace(pz.center_m[1] - wy, pz.center_m[1] + wy, 400)
    for prof in ("I", "B", "J"):
        f = slider.protrusion_map(prof)
        axs[0].plot(x * 1e3, f(x, np.full_like(x, pz.center_m[1])), label=f"case {prof}")
        axs[1].plot(y * 1e3, f(np.full_like(y, pz.center_m[0]), y), label=f"case {prof}")
    axs[0].set(xlabel="x (mm), trailing edge at right", ylabel="protrusion / TP*", title="along the length")
    axs[1].set(xlabel="y (mm)", title="across the width (through the peak)")
    axs[0].legend()
    fig.suptitle("Fig. 11  protrusion profiles: I steepened (0.8x width), B base, J flattened (1.25x)", fontsize=9)
    return fig


#: The study's figures in the order they are written: (file name, drawing function
#: (plt, results, slider) -> Figure or None when its cases are missing).
FIGURES = [
    ("fig04_dstar_vs_tp.png", _fig04_dstar_vs_tp),
    ("fig05_interfacial_force.png", _force_figure((("interface_net", "net interfacial (contact - adhesion)"),
                                                   ("adhesion", "adhesion")),
                                                  "Fig. 5  interfacial force and adhesion")),
    ("fig06_contact_force.png", _force_figure((("contact", "contact"),), "Fig. 6  contact force")),
    ("fig09_adhesion_parts.png", _force_figure((("adhesion_noncontact", "non-contact"), ("adhesion_lube", "lubricant"),
                                                ("adhesion_solid", "solid contact")),
                                               "Fig. 9  adhesion parts at equilibrium")),
    ("fig07_disturbance.png", _fig07_disturbance),
    ("fig08_adhesion_vs_spacing.png", _fig08_adhesion_vs_spacing),
    ("fig10_lube_thickness.png", _group_figure(("t0.8_B", "t1.0_B", "t1.2_B"),
                                               "Fig. 10  d* vs TP for lubricant thickness t",
                                               lambda r: f"t = {r['lube_nm']} nm")),
    ("fig12_profiles.png", _group_figure(("t1.0_I", "t1.0_B", "t1.0_J"),
                                         "Fig. 12  d* vs TP for protrusion profiles (t = 1.0 nm)",
                                         lambda r: f"case {r['profile']}")),
    ("fig11_protrusion_profiles.png", _fig11_protrusion_profiles),
]


def make_figures(results: dict, out_dir, slider_name="femto-public") -> list[Path]:
    """Write the study's figures (:data:`FIGURES`) that ``results`` has the cases for;
    returns their paths."""
    plt = _plt()
    out_dir = Path(out_dir)
    slider = load_slider(slider_name)
    paths = []
    for name, draw in FIGURES:
        fig = draw(plt, results, slider)
        if fig is None:
            continue
        fig.tight_layout()
        save_figure(fig, out_dir / name)
        plt.close(fig)
        paths.append(out_dir / name)
    return paths
