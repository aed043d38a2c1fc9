"""Stability boundaries continued in a second design parameter, and stability diagrams
(issue 16).

The onset A (fold of the flying branch) and the end C (where the contact branch loses
stability as TP falls) of one design are singular points that :mod:`physics.folds`
solves for directly.  :func:`continue_boundary` follows one of them as a design
parameter mu changes (lubricant thickness, steepness, roughness, adhesion energy, load,
speed: any numeric design parameter of :data:`physics.dataset.PARAMETERS`), giving the
curves TP_A(mu), d*_A(mu) and TP_C(mu), d*_C(mu): at each new mu the augmented system is
solved from the secant predictor of the last two points (the whole state extrapolated
linearly).  This is natural-parameter continuation of the augmented system: it follows a
boundary as long as the boundary is a graph over mu.  A step that does not converge is
halved (up to ``max_halvings`` times); a boundary that still cannot be continued has
*ended* there (a cusp, where the instability disappears, or a turn in mu), and one whose
TP leaves the design space's range is reported so.  ``method="arclength"`` follows the
augmented system by pseudo-arclength in (mu, TP) instead
(:func:`physics.singular.continue_singular`), which passes turns in mu and locates them
(a cusp: the boundary meets the branch's other fold), at 2-4x the cost (two
factorizations per Newton iteration: the derivative in mu is a difference); none of the
femto diagrams has a turn, and there both methods give the same curves (to 1e-8 nm where
they share a value of mu).

:func:`stability_diagram` locates both boundaries of the first design by the
continuation's own search (``Case.trace(..., boundaries_only=True)``), continues both
curves across the range and splits the (mu, TP) plane into "flying only" (TP below the
end), "bistable: flying and contact both stable" (between the end and the onset: a TP
sweep up and down shows hysteresis) and "contact only" (above the onset).
``python -m physics diagram --vary lube_nm=0.6:1.6`` writes the plot (PNG), the curves
(JSON and CSV).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .equilibrium import SolverState
from .files import atomic_write_text, save_figure
from .folds import FoldSettings, locate_end, locate_fold
from .singular import continue_singular

BOUNDARIES = ("onset", "end")


@dataclass
class BoundaryCurve:
    """One boundary followed in ``parameter``: per point its value ``mu``, ``tp_nm``,
    ``min_spacing_nm``, ``kind`` (fold / branch point) and Newton ``iterations``;
    ``status`` "complete" (the whole range), "left the TP range" or "ended" (no singular
    point could be continued past ``mu[-1]``), with a ``message``."""

    boundary: str
    parameter: str
    mu: list = field(default_factory=list)
    tp_nm: list = field(default_factory=list)
    min_spacing_nm: list = field(default_factory=list)
    kind: list = field(default_factory=list)
    iterations: list = field(default_factory=list)
    status: str = "complete"
    message: str = ""
    seconds: float = 0.0

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)

    def add(self, mu: float, r, iterations: int, progress=None) -> None:
        """Append the located point ``r`` (a :class:`~physics.folds.FoldResult`) at ``mu``,
        found in ``iterations``; ``progress`` (if given) is told (mu, TP)."""
        self.mu.append(mu)
        self.tp_nm.append(r.tp_nm)
        self.min_spacing_nm.append(r.equilibrium.min_spacing_nm)
        self.kind.append(r.kind)
        self.iterations.append(iterations)
        if progress is not None:
            progress(mu, r.tp_nm)


def _on_branch(which: str, eq) -> bool:
    """A flying onset has d* > 0, a contact end d* < 0 (solid contact)."""
    return eq.min_spacing_nm > 0 if which == "onset" else eq.min_spacing_nm < 0


def _extrapolate(a, b, f):
    """b + f (b - a): two solver states (pressures and attitude together) or arrays."""
    if isinstance(b, SolverState):
        return SolverState(b.p + f * (b.p - a.p), b.v + f * (b.v - a.v), b.shape)
    return b + f * (b - a)


def continue_boundary(case_at, which: str, mu_values, start, tp_range=(0.0, 45.0),
                      settings: FoldSettings | None = None, max_halvings: int = 3,
                      progress=None, parameter: str = "", locate=None, method: str = "natural") -> BoundaryCurve:
    """Follow the onset (``which="onset"``) or the end (``"end"``) over ``mu_values``
    (increasing or decreasing, the first one ``start``'s).  ``case_at(mu)`` is the
    :class:`physics.Case` at mu; ``start`` the singular point's equilibrium there (e.g. a
    :class:`physics.folds.FoldResult`'s, or a located boundary's point).  Between two
    values the step is halved after a failure down to 1 / 2**``max_halvings`` of their
    spacing.  ``progress``: called with (mu, tp_nm) after each point; ``parameter``: mu's
    name, for the record; ``locate``: the singular-point solver (case, start, settings) ->
    :class:`~physics.folds.FoldResult` (default :func:`~physics.folds.locate_fold` for the
    onset, :func:`~physics.folds.locate_end` for the end).

    ``method="arclength"``: pseudo-arclength continuation of the augmented system in (mu,
    TP) instead (:func:`_continue_arclength`; the slider's cases only): the points are
    where its steps land, at least ``len(mu_values)`` of them over the range, and a turn
    in mu (a cusp, where the boundary meets the branch's other fold) is located and
    reported instead of read as the boundary's end."""
    if which not in BOUNDARIES:
        raise ValueError(f"which must be one of {BOUNDARIES}, got {which!r}")
    if method not in ("natural", "arclength"):
        raise ValueError(f"method must be 'natural' or 'arclength', got {method!r}")
    mu_values = [float(m) for m in mu_values]
    if len(mu_values) < 2:
        raise ValueError(f"mu_values needs at least 2 values, got {len(mu_values)}")
    if locate is None:
        locate = locate_fold if which == "onset" else locate_end
    t0 = time.perf_counter()
    curve = BoundaryCurve(which, parameter)
    r0 = locate(case_at(mu_values[0]), start, settings)  # the start refined (a located point: 1-2 iterations)
    if not (r0.converged and _on_branch(which, r0.equilibrium)):
        curve.status, curve.message = "ended", f"no {which} at the first value: {r0.message}"
        return curve
    points = [(mu_values[0], r0)]
    if method == "arclength":
        return _continue_arclength(case_at, curve, mu_values, r0, tp_range, settings or FoldSettings(), progress, t0,
                                   locate)
    curve.add(mu_values[0], r0, r0.iterations, progress)
    lo, hi = tp_range
    k = 1
    target = mu_values[1]
    min_step = abs(mu_values[1] - mu_values[0]) / 2**max_halvings
    while True:
        mu_prev, r_prev = points[-1]
        # secant predictor from the last two points: the whole state (pressures, attitude,
        # TP) extrapolated linearly in mu (moving TP alone at a fixed attitude would push
        # the protrusion into the adhesion's steep range)
        guess = r_prev.equilibrium.state
        if len(points) >= 2:
            (mu_a, ra), (mu_b, _) = points[-2], points[-1]
            guess = _extrapolate(ra.equilibrium.state, guess, (target - mu_b) / (mu_b - mu_a))
        r = locate(case_at(target), guess, settings)
        if r.converged and _on_branch(which, r.equilibrium):
            if not (lo <= r.tp_nm <= hi):
                curve.status = "left the TP range"
                curve.message = (f"the {which} leaves TP [{lo}, {hi}] nm between mu = {mu_prev:g} and {target:g} "
                                 f"(TP = {r.tp_nm:.3f} nm there)")
                break
            points.append((target, r))
            curve.add(target, r, r.iterations, progress)
            if target == mu_values[k]:
                k += 1
                if k == len(mu_values):
                    break
                min_step = abs(mu_values[k] - mu_values[k - 1]) / 2**max_halvings
            target = mu_values[k]
            continue
        if abs(target - mu_prev) < 1.5 * min_step:  # the step has been halved max_halvings times
            curve.status = "ended"
            curve.message = (f"the {which} could not be continued past mu = {mu_prev:g} toward {target:g} "
                             f"({r.message if not r.converged else 'off its branch'}): it ends there (a cusp, "
                             "where the instability disappears) or turns back in mu")
            break
        target = 0.5 * (mu_prev + target)
    curve.seconds = time.perf_counter() - t0
    return curve


def _continue_arclength(case_at, curve: BoundaryCurve, mu_values, r0, tp_range, settings: FoldSettings, progress,
                        t0: float, locate) -> BoundaryCurve:
    """``continue_boundary(method="arclength")`` from the located ``r0``: the slider's
    augmented system followed by :func:`physics.singular.continue_singular` in mu scaled by
    the range (so a step of 1 / (len(mu_values) - 1) moves mu by at most that fraction of
    it), each point's equilibrium from ``locate`` at it (one augmented Newton iteration)."""
    from .folds import SliderProblem

    mu0, mu_end = mu_values[0], mu_values[-1]
    symmetric = r0.kind == "branch point (symmetric)"
    shape = r0.equilibrium.state.shape
    span = abs(mu_end - mu0)
    ds = 1.0 / (len(mu_values) - 1)
    st = r0.equilibrium.state
    c = continue_singular(lambda mu: SliderProblem(case_at(mu), settings.fd_step), (st.p.copy(), st.v.copy()), mu0,
                          mu_end, ds=ds, mode=2 if symmetric else None, settings=settings, mu_scale=span,
                          ds_max=ds, t_range=tuple(tp_range), stop_at_turn=True)
    for pt in c.points:
        r = r0 if pt.iterations == 0 else locate(case_at(pt.mu), SolverState(*pt.state, shape), settings)
        if not (r.converged and _on_branch(curve.boundary, r.equilibrium) and tp_range[0] <= r.tp_nm <= tp_range[1]):
            break
        curve.add(pt.mu, r, pt.iterations, progress)
    status = {"complete": "complete", "left the range": "left the TP range"}.get(c.status, "ended")
    curve.status, curve.message = status, c.message
    if c.status == "left the range" and "t = " in c.message:
        curve.message = f"the {curve.boundary} leaves TP {list(tp_range)} nm ({c.message})"
    curve.seconds = time.perf_counter() - t0
    return curve


def parse_vary(text: str, option: str = "--vary", allowed=None) -> tuple[str, float, float]:
    """"name=lo:hi" -> (name, lo, hi); the name must be one of ``allowed`` (default: a design
    parameter other than TP).  Errors name the command-line ``option``."""
    from .dataset import PARAMETERS

    name, sep, rng = str(text).partition("=")
    lo_s, sep2, hi_s = rng.partition(":")
    if not (sep and sep2):
        raise ValueError(f"{option} must be name=lo:hi (e.g. lube_nm=0.6:1.6), got {text!r}")
    name = name.strip()
    allowed = [p for p in PARAMETERS if p != "tp_nm"] if allowed is None else list(allowed)
    if name not in allowed:
        raise ValueError(f"{option}: unknown design parameter {name!r}; choose one of {', '.join(allowed)}")
    try:
        lo, hi = float(lo_s), float(hi_s)
    except ValueError:
        raise ValueError(f"{option}: the range of {name} must be two numbers lo:hi, got {rng!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo != hi):
        raise ValueError(f"{option}: the range of {name} must be two different finite numbers, got {rng!r}")
    return name, lo, hi


def parse_design_values(items) -> dict:
    """["name=value", ...] -> {name: float}: design parameters held fixed (not TP)."""
    from .dataset import PARAMETERS

    allowed = [p for p in PARAMETERS if p != "tp_nm"]
    out = {}
    for text in items:
        name, sep, val = str(text).partition("=")
        name = name.strip()
        if not sep:
            raise ValueError(f"--set must be name=value (e.g. sigma_nm=0.5), got {text!r}")
        if name not in allowed:
            raise ValueError(f"--set: unknown design parameter {name!r}; choose one of {', '.join(allowed)}")
        try:
            out[name] = float(val)
        except ValueError:
            raise ValueError(f"--set: {name} must be a number, got {val!r}") from None
        if not math.isfinite(out[name]):
            raise ValueError(f"--set: {name} must be finite, got {val!r}")
    return out


class _Cases:
    """case_at(mu) for one design of a space, one model at a time (a steepness change
    builds a new one)."""

    def __init__(self, space, parameter, design):

        self.space, self.parameter, self.design = space, parameter, design
        self.slider = space.load_slider()
        self.cases = {}

    def __call__(self, mu):
        from .dataset import design_case

        if mu not in self.cases:
            self.cases.clear()
            design = self.space.complete({**self.design, self.parameter: mu})  # a table in mu, e.g. skew(radius)
            self.cases[mu] = design_case(self.space, design, self.slider)
        return self.cases[mu]


def _curve_job(space, parameter, design, which, values, start, tp_range, progress=False, method="natural") -> dict:
    """One boundary curve (runs in a worker: its progress bar on a line of its own)."""
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(values), desc=f"{which:>5s} vs {parameter}", unit="point",
                   position=BOUNDARIES.index(which))
    curve = continue_boundary(_Cases(space, parameter, design), which, values, start, tp_range,
                              progress=None if bar is None else (lambda mu, tp: bar.update(1)), parameter=parameter,
                              method=method)
    if bar is not None:
        bar.close()
    return curve.as_dict()


def stability_diagram(space, parameter: str, values, design: dict | None = None, progress: bool = False,
                      workers: int = 1, method: str = "natural") -> dict:
    """Both boundaries of ``design`` (a dict of fixed design parameters; missing ones take
    the slider's / Table 1's values) followed over ``values`` of ``parameter`` in the
    design space ``space`` (:class:`physics.dataset.DesignSpace`: slider, grid, TP range),
    the two curves in parallel with ``workers`` > 1, by ``method`` (:func:`continue_boundary`'s).
    Returns {"parameter", "values", "method",
    "design", "tp_range", "grid", "slider", "onset", "end" (curve dicts), "seconds"}."""
    t0 = time.perf_counter()
    design = dict(design or {})
    design.pop(parameter, None)
    values = [float(v) for v in values]
    tp_range = tuple(float(v) for v in space.parameters["tp_nm"])
    out = {"parameter": parameter, "values": values, "method": method, "design": design, "tp_range": list(tp_range),
           "grid": dict(space.grid), "slider": space.slider}
    first = _Cases(space, parameter, design)(values[0]).trace(tp_range, boundaries_only=True)
    starts = {"onset": first.onset, "end": first.end}
    jobs = []
    for which in BOUNDARIES:
        if starts[which] is None:
            out[which] = BoundaryCurve(which, parameter, status="ended",
                                       message=f"no {which} in TP {list(tp_range)} nm at {parameter} = "
                                               f"{values[0]:g}").as_dict()
        else:
            jobs.append((space, parameter, design, which, values, starts[which].point.state, tp_range, progress,
                         method))
    if workers > 1 and len(jobs) > 1:
        from .jobs import run_parallel

        run_parallel(_curve_job, jobs, lambda job, res: out.__setitem__(job[3], res), workers=min(workers, len(jobs)),
                     progress=False)
    else:
        for job in jobs:
            out[job[3]] = _curve_job(*job)
    out["seconds"] = time.perf_counter() - t0
    return out


LABELS = {"lube_nm": "lubricant thickness t (nm)", "steepness": "protrusion steepness (width scale)",
          "sigma_nm": "roughness sigma (nm)", "adhesion_energy_j_m2": "adhesion energy (J/m^2)",
          "load_gf": "suspension load (gf)", "speed_m_s": "disk speed (m/s)"}

REGIONS = (("flying only", "#9ecae1"), ("bistable: flying and contact both stable", "#fdd0a2"),
           ("contact only", "#fc9272"))


def plot_diagram(diagram: dict, path) -> Path:
    """The (mu, TP) plane split by the two boundaries, with d* along both (PNG)."""
    from .plots import _mpl

    plt = _mpl()
    par = diagram["parameter"]
    lo, hi = diagram["tp_range"]
    on, en = diagram["onset"], diagram["end"]
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(6.4, 7.2), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    mus = np.array(diagram["values"], float)
    grid = np.linspace(mus.min(), mus.max(), 400)

    def interp(curve, default):
        if len(curve["mu"]) < 2:
            return np.full_like(grid, default), np.zeros_like(grid, bool)
        m, t = np.array(curve["mu"]), np.array(curve["tp_nm"])
        order = np.argsort(m)
        m, t = m[order], t[order]
        inside = (grid >= m[0]) & (grid <= m[-1])
        return np.where(inside, np.interp(grid, m, t), default), inside

    t_on, in_on = interp(on, hi)
    t_en, in_en = interp(en, lo)
    both = in_on & in_en
    (n1, c1), (n2, c2), (n3, c3) = REGIONS
    ax.fill_between(grid, lo, np.minimum(t_en, t_on), where=both, color=c1, label=n1, step=None)
    ax.fill_between(grid, t_en, t_on, where=both & (t_on > t_en), color=c2, label=n2)
    ax.fill_between(grid, t_on, hi, where=both, color=c3, label=n3)
    for curve, style, label in ((on, "-", "onset A (fold of the flying branch)"),
                                (en, "--", "end C (contact branch loses stability)")):
        if curve["mu"]:
            ax.plot(curve["mu"], curve["tp_nm"], "k" + style, lw=1.6, label=label)
            ax2.plot(curve["mu"], curve["min_spacing_nm"], "k" + style, lw=1.6, label=label.split(" (")[0])
    ax.set_ylim(lo, hi)
    ax.set_ylabel("thermal protrusion TP (nm)")
    label = LABELS.get(par, par)
    ax.set_title(f"{diagram['slider']}: stability over {label.split(' (')[0]}")
    ax.legend(loc="upper left", fontsize=8, framealpha=0.9)
    ax2.axhline(0.0, color="0.6", lw=0.8)
    ax2.set_xlabel(label)
    ax2.set_ylabel("least spacing d* (nm)")
    if on["mu"] or en["mu"]:
        ax2.legend(fontsize=8)
    notes = [f"{c['boundary']}: {c['message']}" for c in (on, en) if c["status"] != "complete"]
    if notes:
        ax2.text(0.01, -0.45, "\n".join(notes), transform=ax2.transAxes, fontsize=6.5, va="top", wrap=True)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, path, bbox_inches="tight")  # the notes below the axes stay in
    plt.close(fig)
    return path


def write_diagram(diagram: dict, out_dir) -> dict:
    """diagram_<parameter>.json / .csv / .png in ``out_dir`` (atomic); returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stem = f"diagram_{diagram['parameter']}"
    paths = {"json": out / f"{stem}.json", "csv": out / f"{stem}.csv", "png": out / f"{stem}.png"}
    atomic_write_text(paths["json"], json.dumps(diagram, indent=2))
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["boundary", diagram["parameter"], "tp_nm", "min_spacing_nm", "kind", "iterations"])
    for which in BOUNDARIES:
        c = diagram[which]
        for row in zip(c["mu"], c["tp_nm"], c["min_spacing_nm"], c["kind"], c["iterations"]):
            w.writerow([which, *row])
    atomic_write_text(paths["csv"], buf.getvalue())
    plot_diagram(diagram, paths["png"])
    return paths
