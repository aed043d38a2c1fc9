"""Boundaries continued in a design parameter and stability diagrams (physics.diagram, issue 16).

References: at every value the continued onset is the fold of that design as the
continuation's own search locates it (pseudo-arclength through the fold, det K bisected to
0.01 nm); a warm neighbour costs few Newton iterations (issue 16's target: <= 8 per
boundary); the diagram's command writes its files and rejects bad arguments by name."""

from __future__ import annotations

import json

import numpy as np
import pytest

import physics
from physics.dataset import DesignSpace, design_case
from physics.diagram import BoundaryCurve, continue_boundary, parse_design_values, parse_vary, write_diagram

SPACE = DesignSpace(name="t", parameters={"tp_nm": [0.0, 45.0]}, grid={"nx": 41, "ny": 31})


def _onset(case):
    br = case.sweep((15.0, 40.0), start=case.solve(15.0), max_boundaries=1)
    assert br.first_loss is not None and br.first_loss.kind == "fold"
    return br.first_loss


@pytest.fixture(scope="module")
def onset_curve():
    lubes = [1.0, 1.05, 1.1]
    cases = {mu: design_case(SPACE, {"lube_nm": mu}) for mu in (*lubes, 0.8)}
    first = _onset(cases[1.0])
    curve = continue_boundary(cases.__getitem__, "onset", lubes, first.point, (0.0, 45.0))
    return cases, first, curve


def test_the_continued_onset_is_each_designs_fold(onset_curve):
    cases, _, curve = onset_curve
    assert curve.status == "complete", curve.message
    assert curve.mu == [1.0, 1.05, 1.1]
    ref = _onset(cases[1.1])
    assert abs(curve.tp_nm[-1] - ref.tp_nm) < physics.ContinuationSettings().boundary_tol
    assert abs(curve.min_spacing_nm[-1] - ref.min_spacing_nm) < 0.01
    assert curve.tp_nm[0] > curve.tp_nm[1] > curve.tp_nm[2]  # thicker lubricant: contact sooner
    assert max(curve.iterations[2:]) <= 8  # warm neighbour with the secant predictor
    assert all(k == "fold" for k in curve.kind)


def test_a_boundary_that_leaves_the_range_is_reported(onset_curve):
    """Thinner lubricant raises the onset: continued from 1.0 to 0.8 nm with a TP range
    ending 0.1 nm above the first onset, it leaves the range."""
    cases, first, _ = onset_curve
    curve = continue_boundary(cases.__getitem__, "onset", [1.0, 0.8], first.point, (0.0, first.tp_nm + 0.1))
    assert curve.status == "left the TP range" and "leaves TP" in curve.message
    assert curve.mu == [1.0]


def test_diagram_files_from_a_curve(onset_curve, tmp_path):
    """write_diagram: JSON round trip, one CSV row per point, a plot; an ended boundary's
    message is kept."""
    _, _, curve = onset_curve
    ended = BoundaryCurve("end", "lube_nm", status="ended", message="no end in TP [0.0, 45.0] nm")
    d = {"parameter": "lube_nm", "values": curve.mu, "design": {}, "tp_range": [0.0, 45.0],
         "grid": SPACE.grid, "slider": "femto-public", "onset": curve.as_dict(), "end": ended.as_dict()}
    paths = write_diagram(d, tmp_path)
    assert json.loads(paths["json"].read_text()) == json.loads(json.dumps(d))
    rows = paths["csv"].read_text().splitlines()
    assert rows[0] == "boundary,lube_nm,tp_nm,min_spacing_nm,kind,iterations" and len(rows) == 1 + 3
    assert paths["png"].stat().st_size > 10_000


@pytest.mark.slow
def test_diagram_command_writes_plot_and_curves(tmp_path):
    """End to end on a coarse grid (~40 s): both boundaries found, continued, written."""
    from physics.__main__ import main

    rc = main(["diagram", "--vary", "lube_nm=0.9:1.1", "--points", "3", "--nx", "25", "--ny", "19",
               "--out", str(tmp_path)])
    assert rc == 0
    d = json.loads((tmp_path / "diagram_lube_nm.json").read_text())
    assert d["parameter"] == "lube_nm" and d["grid"] == {"nx": 25, "ny": 19}
    on, end = d["onset"], d["end"]
    assert on["status"] == "complete" and end["status"] == "complete", (on["message"], end["message"])
    assert np.all(np.array(end["tp_nm"]) < np.array(on["tp_nm"]))  # the bistable band between them
    assert np.all(np.array(on["min_spacing_nm"]) > 0) and np.all(np.array(end["min_spacing_nm"]) < 0)
    assert (tmp_path / "diagram_lube_nm.png").stat().st_size > 10_000


@pytest.mark.parametrize("text, match", [
    ("lube_nm=0.6", "must be name=lo:hi"),
    ("tp_nm=0:10", "unknown design parameter 'tp_nm'"),
    ("lube_nm=a:1", "must be two numbers"),
    ("lube_nm=1:1", "two different finite numbers"),
])
def test_bad_vary_is_named(text, match):
    with pytest.raises(ValueError, match=match):
        parse_vary(text)


def test_bad_set_is_named():
    assert parse_design_values(["sigma_nm=0.5"]) == {"sigma_nm": 0.5}
    for bad, match in ((["x=1"], "unknown design parameter 'x'"), (["sigma_nm"], "must be name=value"),
                       (["sigma_nm=nan"], "must be finite"), (["load_gf=two"], "must be a number")):
        with pytest.raises(ValueError, match=match):
            parse_design_values(bad)


def _cusp_fold(mu, start, settings=None):
    """The fold of x^3 - mu x + lam = 0 in lam (f = f_x = 0), by Newton on (x, lam) from
    ``start`` (x in its pressure slot, lam in its TP): a closed-form stand-in for the
    augmented system, returning what continue_boundary reads.  x plays the role of d*:
    the branch followed has x > 0."""
    from types import SimpleNamespace

    from physics.equilibrium import NM, SolverState

    x, lam = float(start.p[0]), float(start.v[3] / NM)
    ok, it = False, 0
    while it < 30 and not ok:
        it += 1
        F = np.array([x**3 - mu * x + lam, 3 * x**2 - mu])
        J = np.array([[3 * x**2 - mu, 1.0], [6 * x, 0.0]])
        try:
            dx, dlam = np.linalg.solve(J, -F)
        except np.linalg.LinAlgError:
            break
        x, lam = x + dx, lam + dlam
        ok = max(abs(dx), abs(dlam)) < 1e-13
    state = SolverState(np.array([x]), np.array([0.0, 0.0, 0.0, lam * NM]), (1, 1))
    eq = SimpleNamespace(min_spacing_nm=x, state=state)
    return SimpleNamespace(converged=ok, tp_nm=lam if ok else float("nan"), equilibrium=eq, kind="fold",
                           iterations=it, message="" if ok else f"no convergence in {it} iterations")


def test_a_fold_curve_ends_at_the_cusp():
    """x^3 - mu x + lam = 0 (closed form): for mu > 0 its folds lie at x = +-sqrt(mu / 3),
    lam = +-2 (mu / 3)^1.5; they meet at the cusp mu = 0 and there is none for mu < 0.  The
    x > 0 fold followed from mu = 1 down matches the closed form at every value and is
    reported ended within one smallest step (0.1 / 2^3) above the cusp, without hopping to
    the x < 0 fold."""
    from physics.equilibrium import NM, SolverState

    mus = np.linspace(1.0, -0.5, 16)
    x0 = np.sqrt(1 / 3)
    start = SolverState(np.array([x0 + 0.01]), np.array([0.0, 0.0, 0.0, (2 * (1 / 3) ** 1.5 + 0.01) * NM]), (1, 1))
    curve = continue_boundary(lambda mu: mu, "onset", mus, start, (-10.0, 10.0), locate=_cusp_fold)
    assert curve.status == "ended" and "could not be continued" in curve.message
    mu = np.array(curve.mu)
    np.testing.assert_allclose(curve.tp_nm, 2 * (mu / 3) ** 1.5, rtol=1e-9, atol=1e-12)
    assert np.all(np.array(curve.min_spacing_nm) > 0)
    assert 0 < mu[-1] <= 0.1 / 8 + 1e-12
    assert np.all(np.isin(np.round(mus[:10], 12), np.round(mu, 12)))  # every requested value down to 0.1
