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


def test_the_onset_followed_by_arclength_is_the_same_curve(onset_curve):
    """Pseudo-arclength in (lube, TP) over the same range: at least as many points, each a
    fold (singular stiffness), the last at 1.1 nm itself, with the natural continuation's
    TP there to 1e-8 nm; TP falls monotonically in between (no turn); a bad method is named."""
    cases, first, nat = onset_curve
    arc = continue_boundary(cases_at(cases), "onset", [1.0, 1.05, 1.1], first.point, (0.0, 45.0),
                            method="arclength")
    assert arc.status == "complete", arc.message
    assert len(arc.mu) >= 3 and arc.mu[0] == 1.0 and arc.mu[-1] == 1.1 and np.all(np.diff(arc.mu) > 0)
    assert abs(arc.tp_nm[-1] - nat.tp_nm[-1]) < 1e-8
    assert abs(arc.min_spacing_nm[-1] - nat.min_spacing_nm[-1]) < 1e-8
    assert np.all(np.diff(arc.tp_nm) < 0) and all(k == "fold" for k in arc.kind)
    assert max(arc.iterations) <= 6
    with pytest.raises(ValueError, match="method must be 'natural' or 'arclength', got 'x'"):
        continue_boundary(cases.__getitem__, "onset", [1.0, 1.1], first.point, method="x")


def cases_at(cases):
    """case_at(mu): the fixture's case, or a new one at any other mu (the arclength steps
    land between the fixture's values, and its differences in mu sit 1e-6 away)."""
    return lambda mu: cases[mu] if mu in cases else design_case(SPACE, {"lube_nm": mu})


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
