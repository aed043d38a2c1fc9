"""Boundaries-only datasets (design-space ``mode: boundaries``): each design's onset and end
solved for from a finished neighbour's, checked against the sweeps that locate them in
a trace; the warm-start bookkeeping; the surrogate's landmark head trained on them."""

import json
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from physics.dataset import DesignSpace, design_case, generate, path_order, read_dataset, warm_start
from physics.equilibrium import SolverState
from physics.jobs import run_parallel
from surrogate.landmarks import first_loss_row

SPACE = {"name": "bnd", "parameters": {"tp_nm": [0.0, 30.0], "lube_nm": [0.95, 1.05], "steepness": 1.0},
         "samples": 3, "grid": {"nx": 31, "ny": 25}, "mode": "boundaries"}


@pytest.fixture(scope="module")
def boundaries_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("bnd")
    generate(DesignSpace(**SPACE), out, workers=1, progress=False)
    return out


def test_boundaries_are_the_sweeps_to_their_precision(boundaries_dataset):
    """Reference: follow-and-bisect (``Case.locate(method="continuation")``: the flying
    branch followed by pseudo-arclength continuation from 1 nm below the onset to its first
    loss of stability, bisected to boundary_tol = 0.01 nm; the jump; the contact branch
    followed down from 1 nm above the end), run here on the last design.  The designs after
    the first are solved for directly (augmented systems from the neighbour's states), so
    this compares two methods."""
    space = DesignSpace(**SPACE)
    pts, bd, meta = read_dataset(boundaries_dataset)
    assert meta["design_space"]["mode"] == "boundaries"
    msgs = {i: pts["message"][pts["design_id"] == i].tolist() for i in range(3)}
    direct = [i for i, m in msgs.items() if any("fold solved for directly" in s for s in m)
              and any("branch point (symmetric) solved for directly" in s for s in m)]
    assert len(direct) == 2, msgs  # all but the first design: from a neighbour's states
    for i in range(3):  # one row per point: start, onset and end; the start: the flying state at TP = 0
        rows = pts["design_id"] == i
        assert sorted(pts["branch_kind"][rows].tolist()) == ["contact_down", "flying", "flying"]
        start = rows & (pts["point_index"] == 0) & (pts["branch_kind"] == "flying")
        assert pts["tp_nm"][start][0] == 0.0 and pts["stable"][start][0]
    i = direct[-1]
    on, end = first_loss_row(bd, i, "flying"), first_loss_row(bd, i, "contact_down")
    ref = design_case(space, space.designs()[i]).locate(bd["tp_nm"][on], bd["tp_nm"][end], (0.0, 30.0),
                                                        method="continuation")
    for r, b in ((on, ref.onset), (end, ref.end)):
        assert b is not None, ref.messages
        assert abs(bd["tp_nm"][r] - b.tp_nm) <= 0.01, (i, bd["tp_nm"][r], b.tp_nm)
        assert abs(bd["min_spacing_nm"][r] - b.min_spacing_nm) <= 0.01
    assert bd["kind"][on] == "fold" and bd["kind"][end] == "eigenvalue crossing"  # a symmetric slider


def test_warm_start_is_the_linear_fit_of_the_neighbours():
    """Reference: states whose (h, pitch, roll, TP) are linear in the design are predicted
    exactly by the fit (2 (dims + 1) nearest); with fewer than dims + 2 designs the nearest's
    state is used as is; the pressures are always the nearest design's."""
    rng = np.random.default_rng(0)
    a, B = np.array([1e-8, 1e-4, 0.0, 2e-8]), rng.normal(size=(2, 4)) * 1e-9
    finished = {}
    for i in range(7):
        u = rng.random(2)
        st = SolverState(np.full(5, 1.0 + i), a + u @ B, (3, 3))
        finished[i] = (u, {"design_id": i, "start": st, "onset": st if i < 2 else None, "end": None})
    u = np.array([0.5, 0.5])
    w = warm_start(finished, u)
    near = min(finished, key=lambda i: np.sum((finished[i][0] - u) ** 2))
    assert w["design_id"] == near
    np.testing.assert_allclose(w["start"].v, a + u @ B, rtol=1e-10, atol=1e-22)
    assert np.all(w["start"].p == 1.0 + near)
    with_onset = min((0, 1), key=lambda i: np.sum((finished[i][0] - u) ** 2))
    assert np.array_equal(w["onset"].v, finished[with_onset][1]["onset"].v)  # two designs: the nearest's
    assert w["end"] is None and warm_start({}, u) is None


def test_warm_start_fits_the_end_on_each_side_of_roll_zero():
    """Reference: ends whose state is linear in the design on each side of u_0 = 0.5, with
    roll jumping from +30 to -30 urad there (the mirror-image folds of a nearly symmetric
    slider, as on femto-six's disk where the skew changes sign).  Near the jump the end is
    fitted on the nearest's side alone and ``end_mirror`` on the other, each exact for its
    side; a fit across the jump would predict a roll near 0.  Away from it (all the nearest on
    one side) and for a symmetric slider's ends (roll 0) there is no ``end_mirror``."""
    rng = np.random.default_rng(1)
    a, B = np.array([1e-8, 1e-4, 3e-5, 8e-9]), rng.normal(size=(2, 4)) * 1e-9

    def end_v(u, symmetric=False):
        v = a + u @ B
        if symmetric:
            return np.r_[v[:2], 0.0, v[3]]
        return v if u[0] < 0.5 else np.r_[v[:2], -v[2], v[3]]

    for symmetric in (False, True):
        finished = {}
        for i, u in enumerate(np.c_[np.linspace(0.02, 0.98, 30), rng.random(30)]):
            st = SolverState(np.ones(5), end_v(u, symmetric), (3, 3))
            finished[i] = (u, {"design_id": i, "start": st, "onset": st, "end": st})
        u = np.array([0.53, 0.5])
        w = warm_start(finished, u)
        if symmetric:
            assert "end_mirror" not in w and w["end"].v[2] == 0.0
            continue
        positive = a + u @ B  # each side's linear law, extended to u
        negative = np.r_[positive[:2], -positive[2], positive[3]]
        nearest_side, other = (positive, negative) if finished[w["design_id"]][0][0] < 0.5 else (negative, positive)
        np.testing.assert_allclose(w["end"].v, nearest_side, rtol=1e-9)
        np.testing.assert_allclose(w["end_mirror"].v, other, rtol=1e-9)
        far = warm_start(finished, np.array([0.95, 0.5]))
        assert "end_mirror" not in far
        np.testing.assert_allclose(far["end"].v, end_v(np.array([0.95, 0.5])), rtol=1e-9)


def test_path_order_visits_every_design_once_nearest_first():
    u = np.array([[0.0], [0.9], [0.1], [0.5], [0.45]])
    assert path_order(u) == [0, 2, 4, 3, 1]
    assert sorted(path_order(np.random.default_rng(1).random((50, 3)))) == list(range(50)) and path_order(
        np.zeros((0, 2))) == []


def test_prepare_sees_the_results_before_it():
    """Reference: with one job in flight, the job submitted k-th is prepared after k - 1
    results (on an executor and on the local pool)."""
    for kw in ({"executor": ThreadPoolExecutor(2)}, {}):
        seen = []
        run_parallel(_echo, [(k,) for k in range(4)], lambda job, res, s=seen: s.append(res), workers=1, progress=False,
                     prepare=lambda job, s=seen: (*job, len(s)), **kw)
        assert seen == [(k, k) for k in range(4)]


def _echo(k, n_before):
    return (k, n_before)


def test_mode_is_validated_and_old_space_files_still_match(tmp_path):
    with pytest.raises(ValueError, match="mode must be one of"):
        DesignSpace(name="x", parameters={"tp_nm": [0, 1]}, mode="boundary")
    trace = DesignSpace(name="x", parameters={"tp_nm": [0, 1]})
    assert "mode" not in trace.to_dict()  # the space.json of datasets made before modes is unchanged
    assert DesignSpace(**{**trace.to_dict(), "mode": "boundaries"}).to_dict()["mode"] == "boundaries"
    f = tmp_path / "s.yaml"
    f.write_text("parameters:\n  tp_nm: [0, 10]\nmode: boundaries\n")
    assert DesignSpace.load(f).mode == "boundaries"


def test_datamodule_trains_the_landmark_head_on_a_boundaries_dataset(boundaries_dataset, tmp_path):
    """The boundaries dataset's designs join the landmark table (ids offset, split of their
    own, every onset and end kept); a dataset of another grid or mode is refused by name."""
    from surrogate.data import BOUNDARY_ID_OFFSET, EquilibriumDataModule

    main = tmp_path / "main"
    generate(DesignSpace(**{**SPACE, "mode": "trace", "samples": 1, "seed": 5}), main, workers=1, progress=False)
    dm = EquilibriumDataModule(str(main), boundary_data=str(boundaries_dataset), val_fraction=0.0,
                               test_fraction=0.0)
    dm.setup()
    lm = dm.landmark_columns
    extra = lm["design_id"] >= BOUNDARY_ID_OFFSET
    assert extra.sum() == 3 and (~extra).sum() == 1
    assert np.isfinite(lm["onset_tp_nm"][extra]).all() and np.isfinite(lm["end_tp_nm"][extra]).all()
    assert np.isnan(lm["top_tp_nm"][extra]).all()
    assert len(dm.train_landmarks[0]) == 4  # every design trains the landmark head (no held-out fraction)
    _, bd, _ = read_dataset(boundaries_dataset)
    r = first_loss_row(bd, 2, "flying")
    assert lm["onset_tp_nm"][lm["design_id"] == BOUNDARY_ID_OFFSET + 2][0] == bd["tp_nm"][r]
    assert json.loads(json.dumps(dm.state_dict()))["boundary_splits"]["train"]
    with pytest.raises(ValueError, match="not a boundaries-mode dataset"):
        EquilibriumDataModule(str(main), boundary_data=str(main)).setup()
