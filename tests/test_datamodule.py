"""The LightningDataModule over a dataset: design-level splits and normalization."""

from pathlib import Path

import numpy as np
import pytest

from physics.dataset import DesignSpace, generate
from surrogate.data import EquilibriumDataModule, model_inputs, split_designs


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("dm")
    space = DesignSpace(name="dm", parameters={"tp_nm": [0.0, 12.0], "lube_nm": [0.8, 1.2], "steepness": [0.9, 1.1]},
                        samples=4, grid={"nx": 31, "ny": 25})
    generate(space, out, workers=2, progress=False)
    return out


def test_split_is_by_design_and_seeded():
    ids = np.repeat(np.arange(20), 7)
    a = split_designs(ids, 0.15, 0.15, seed=1)
    b = split_designs(ids, 0.15, 0.15, seed=1)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    allids = np.concatenate(list(a.values()))
    assert sorted(allids) == list(range(20)) and len(a["test"]) == 3 and len(a["val"]) == 3


def test_val_seed_rotates_validation_designs_but_keeps_the_test_designs():
    ids = np.repeat(np.arange(20), 7)
    members = [split_designs(ids, 0.15, 0.15, seed=1, val_seed=k) for k in range(5)]
    for m in members:
        assert np.array_equal(m["test"], members[0]["test"])
        assert sorted(np.concatenate(list(m.values()))) == list(range(20)) and len(m["val"]) == 3
    # different members hold out different designs: more designs train some member
    held_by_all = set.intersection(*(set(m["val"]) for m in members))
    assert len({tuple(m["val"]) for m in members}) > 1 and len(held_by_all) < 3
    assert np.array_equal(split_designs(ids, 0.15, 0.15, 1, val_seed=2)["val"], members[2]["val"])


def test_datamodule_holds_out_whole_designs_and_normalizes_on_train(small_dataset):
    dm = EquilibriumDataModule(str(small_dataset), batch_size=16, val_fraction=0.25, test_fraction=0.25)
    dm.setup("fit")
    cols, masks = dm.columns, dm.masks
    train_designs = set(cols["design_id"][masks["train"]])
    for other in ("val", "test"):
        held = set(cols["design_id"][masks[other]])
        assert held and not held & train_designs
        # whole branches: no branch is split between train and a held-out set
        assert not set(cols["branch_id"][masks[other]]) & set(cols["branch_id"][masks["train"]])
    x, y, s = next(iter(dm.train_dataloader()))
    assert x.shape[1] == len(dm.inputs) and y.shape[1] == len(dm.targets) and set(s.unique().tolist()) <= {0.0, 1.0}
    # training inputs are standardized with the training statistics
    X = dm._data["train"].tensors[0].numpy()
    np.testing.assert_allclose(X.mean(0), 0, atol=1e-5)
    # the statistics travel in the state dict (Lightning checkpoints it)
    dm2 = EquilibriumDataModule(str(small_dataset))
    dm2.load_state_dict(dm.state_dict())
    dm2.setup("test")
    assert dm2.normalization == dm.normalization
    assert np.array_equal(dm2.splits["test"], dm.splits["test"])


def test_unknown_column_is_a_clear_error(small_dataset):
    dm = EquilibriumDataModule(str(small_dataset), inputs=("lube_nm", "no_such"))
    with pytest.raises(ValueError, match=r"no column\(s\) \['no_such'\]"):
        dm.setup("fit")


def test_inputs_blind_to_a_varied_design_parameter_are_a_clear_error(small_dataset):
    class Varied(EquilibriumDataModule):  # the same data, as if the space also varied sigma
        def _load(self):
            pts, bds, meta = super()._load()
            space = dict(meta["design_space"])
            space["parameters"] = {**space["parameters"], "sigma_nm": [0.5, 0.8]}
            return pts, bds, {**meta, "design_space": space}

    with pytest.raises(ValueError, match=r"varies \['sigma_nm'\].*--data.inputs=\[lube_nm,steepness,sigma_nm,"
                                         r"branch_contact,branch_frac\]"):
        Varied(str(small_dataset)).setup("fit")
    Varied(str(small_dataset), inputs=model_inputs(["lube_nm", "steepness", "sigma_nm"])).setup("fit")


def test_sweep_end_landmarks_are_the_first_flying_and_last_contact_states():
    """Reference: the shipped dataset's rows.  start = the flying branch's first state (TP =
    the range's low end, 0), top = contact_up's last state (its highest TP, the range's top
    45 nm); NaN for a design without that branch."""
    from pathlib import Path

    dm = EquilibriumDataModule(str(Path(__file__).resolve().parents[1] / "datasets" / "femto-small"),
                               val_fraction=0, test_fraction=0)
    dm.setup("fit")
    lm, cols = dm.landmark_columns, dm.columns
    for j, i in enumerate(lm["design_id"]):
        fly = (cols["design_id"] == i) & (cols["branch_kind"] == "flying")
        k = np.flatnonzero(fly)[np.argmin(cols["arclength_nm"][fly])]
        assert lm["start_tp_nm"][j] == 0.0 == cols["tp_nm"][k]
        assert lm["start_min_spacing_nm"][j] == cols["min_spacing_nm"][k]
        up = (cols["design_id"] == i) & (cols["branch_kind"] == "contact_up")
        if up.any():
            assert lm["top_tp_nm"][j] == cols["tp_nm"][up].max() == 45.0
            assert lm["top_min_spacing_nm"][j] == cols["min_spacing_nm"][up][np.argmax(cols["tp_nm"][up])]
        else:
            assert np.isnan(lm["top_tp_nm"][j])
    assert np.isfinite(lm["top_tp_nm"]).sum() >= 20


def test_a_landmark_no_training_design_has_is_not_predicted(small_dataset):
    """The small dataset's sweeps stop at TP 12 nm, before any onset or contact: its
    surrogate predicts no onset, end or top (NaN, not exp(0) = 1 nm from an empty fit) and
    pins its curves to the flying start only.  Reference: the dataset's own rows."""
    from surrogate.landmarks import LANDMARKS
    from surrogate.model import SurrogateMLP
    from surrogate.predict import Surrogate

    dm = EquilibriumDataModule(str(small_dataset), val_fraction=0, test_fraction=0)
    dm.setup("fit")
    present = dict(zip(LANDMARKS, dm.normalization["l_present"]))
    assert present["start_tp_nm"] and present["start_min_spacing_nm"]
    assert not any(present[k] for k in ("onset_tp_nm", "end_tp_nm", "top_tp_nm"))
    m = SurrogateMLP(inputs=dm.inputs, targets=dm.targets, normalization=dm.normalization, hidden=8, layers=1)
    m.fit_landmark_baseline(*dm.train_landmarks)  # what training does (SurrogateMLP.setup)
    sur = Surrogate.from_members([m], {"fixed_parameters": {}, "tp_range": [0.0, 12.0]})
    design = {"lube_nm": np.array([1.0]), "steepness": np.array([1.0])}
    b = sur.boundaries(design)
    assert np.isnan(b["onset_tp_nm"][0]) and np.isnan(b["end_tp_nm"][0])
    c = sur.branch_curves(design, n=11)  # pinned at the start: TP 0 and the baseline's d* there
    assert c["flying"]["tp_nm"][0, 0] == pytest.approx(0.0, abs=1e-5)
    start = dm.landmark_columns["start_min_spacing_nm"]
    assert start.min() - 1e-3 < c["flying"]["min_spacing_nm"][0, 0] < start.max() + 1e-3
    assert np.all(np.isfinite(c["contact"]["tp_nm"]))  # the contact curve: the network's own


def test_default_inputs_are_the_parameters_the_dataset_varies(small_dataset, tmp_path):
    """A dataset whose design space also varies sigma (its metadata rewritten) trains on
    sigma too without being told; the shipped two-parameter default stays lube, steepness."""
    import json
    import shutil

    import pyarrow.parquet as pq

    assert EquilibriumDataModule(str(small_dataset)).inputs == model_inputs(["lube_nm", "steepness"])
    three = tmp_path / "three"
    shutil.copytree(small_dataset, three)
    table = pq.read_table(three / "points.parquet")
    meta = {k.decode(): json.loads(v) for k, v in table.schema.metadata.items()}
    meta["design_space"]["parameters"]["sigma_nm"] = [0.5, 0.8]
    pq.write_table(table.replace_schema_metadata({k: json.dumps(v) for k, v in meta.items()}),
                   three / "points.parquet")
    dm = EquilibriumDataModule(str(three))
    assert dm.inputs == model_inputs(["lube_nm", "steepness", "sigma_nm"])
    dm.setup("fit")  # and it trains (sigma constant in these rows: normalized to 0)
    assert dm.normalization["design_inputs"] == ["lube_nm", "steepness", "sigma_nm"]


def test_the_fold_law_is_kept_only_where_its_coefficient_is_fitted_well():
    """Reference: the shipped femto-small data, whose fold coefficient the quadratic baseline
    fits to ~2 % of its mean on the training designs (kept), and the same with 30 % noise added
    to it (dropped: the head gives NaN for it, so the law is not applied)."""
    import torch

    from surrogate.landmarks import LANDMARKS
    from surrogate.model import SurrogateMLP

    dm = EquilibriumDataModule(str(Path(__file__).resolve().parents[1] / "datasets" / "femto-small"))
    dm.setup("fit")
    dn, ln = dm.train_landmarks
    j = LANDMARKS.index("onset_fold_coef")
    for noise, kept in ((0.0, True), (0.3, False)):
        lnj = np.array(ln, dtype=float)
        scale = abs(dm.normalization["l_mean"][j]) / dm.normalization["l_std"][j]  # 100 % of c, normalized
        lnj[:, j] += noise * scale * np.random.default_rng(0).standard_normal(len(lnj))
        m = SurrogateMLP(inputs=dm.inputs, targets=dm.targets, normalization=dm.normalization, hidden=8, layers=1)
        m.fit_landmark_baseline(dn, lnj)
        c = m.landmarks_physical(torch.tensor([[1.0, 1.0]]))[0, j]
        assert bool(m.l_present[j]) is kept and bool(torch.isfinite(c)) is kept


@pytest.mark.parametrize("name", ["femto-small", "femto-six"])
def test_the_boundaries_positions_separate_the_stability_labels(name):
    """Reference: the shipped datasets' own stability labels.  The branch coordinate puts
    the flying branch's loss of stability at s = 0.5 and the contact branch's at s = 0.05
    (surrogate.landmarks.FLYING_KNOTS, CONTACT_KNOTS), where the curves are pinned to
    P(stable) = 1/2; every state must lie on its own side, none on the landmark.  (Before,
    a fold snapped the landmark onto a state: every design had a state at exactly 0.5, and
    on femto-six, whose contact branch ends at a fold at its low-TP end, 525 stable contact
    states lay below 0.05.)  No stable flying state lies beyond 0.5: where the flying trace
    regains stability at a second fold (the boundaries table says so; on femto-six at the
    contact branch's end: the trace has gone round an S onto the contact branch) the states
    from there on are left out (surrogate.data._past_the_s), and they are exactly those."""
    from pathlib import Path

    from physics.dataset import read_dataset
    from surrogate.data import _past_the_s, load_columns
    from surrogate.landmarks import CONTACT_KNOTS, FLYING_KNOTS

    path = Path(__file__).resolve().parents[1] / "datasets" / name
    pts, bds, _ = load_columns(path)
    s, stable, fly = pts["branch_frac"], pts["stable"].astype(bool), pts["branch_kind"] == "flying"
    assert not np.any(fly & np.where(stable, s >= FLYING_KNOTS[1], s <= FLYING_KNOTS[1]))
    raw, _, _ = read_dataset(path)  # what was left out: the stable flying states after a regain
    regain = set(bds["design_id"][(bds["branch_kind"] == "flying") & bds["stable_after"].astype(bool)].tolist())
    assert set(np.unique(raw["design_id"][_past_the_s(raw)]).tolist()) == regain
    assert len(raw["tp_nm"]) - len(pts["tp_nm"]) == _past_the_s(raw).sum() + (~raw["converged"].astype(bool)).sum()
    assert len(regain) == (4 if name == "femto-six" else 0)
    con, below = ~fly, s < CONTACT_KNOTS[1]
    assert not np.any(con & np.isclose(s, CONTACT_KNOTS[1], rtol=0, atol=1e-12))
    assert not np.any(con & stable & below)  # stable from the end up to the jump
    assert not np.any(con & ~stable & ~below & (s < CONTACT_KNOTS[2]))
    assert np.sum(fly & ~stable) > 100 and np.sum(con & ~stable & below) >= 32


def test_a_four_term_fold_law_over_the_whole_branch_predicts_held_out_flying_states():
    """Reference: the solver's traced states of femto-small's held-out test designs (which
    the baseline never sees).  With ``fold_law_terms=4, fold_law_band=1`` (configs/default.yaml)
    the landmark head's closed-form baseline alone -- the law d* - d*_A = sum_k a_k (TP_A -
    TP)^(k/2), its coefficients fitted as a_k TP_A^(k/2) by plain least squares of the log
    design -- gives every stable flying state of those designs, TP = 0 to the onset, to 0.03 nm
    (0.005 mean; the branch network alone: 0.023 mean, 0.12 max), at the solver's onset (TP_A,
    d*_A; the head's own, with its learned residual, is 0.002 nm off in TP).  Also: the model's
    landmarks and fold law are the data's, and bad settings are refused by name."""
    import torch

    from surrogate.landmarks import FOLD_LAW_TERMS, fold_law_value, model_landmarks
    from surrogate.model import SurrogateMLP

    for bad in ({"fold_law_terms": 5}, {"fold_law_terms": 0}, {"fold_law_band": 0.0}, {"fold_law_band": 1.5}):
        with pytest.raises(ValueError, match="fold_law_"):
            EquilibriumDataModule("datasets/femto-small", **bad)
    dm = EquilibriumDataModule(str(Path(__file__).resolve().parents[1] / "datasets" / "femto-small"),
                               fold_law_terms=4, fold_law_band=1.0)
    dm.setup("fit")
    assert dm.normalization["landmarks"] == list(model_landmarks(4))
    m = SurrogateMLP(inputs=dm.inputs, targets=dm.targets, hidden=8, layers=1)  # a new model: 13 landmarks
    m.set_normalization(dm.normalization)  # takes the data's 15
    assert m.landmark_names == model_landmarks(4) and m.fold_law == {"band": 1.0, "terms": 4}
    m.fit_landmark_baseline(*dm.train_landmarks)
    cols, errs = dm.columns, []
    for d in dm.splits["test"]:
        k = np.flatnonzero((cols["design_id"] == d) & (cols["branch_contact"] < 0.5) & cols["stable"].astype(bool))
        x = torch.tensor([[cols[c][k[0]] for c in m.design_inputs]], dtype=torch.float64).float()
        lmk = m.landmarks_physical(x)[0].double().numpy()
        row = np.flatnonzero(dm.landmark_columns["design_id"] == d)[0]  # the solver's onset: the law's own error
        ta, da = (dm.landmark_columns[c][row] for c in ("onset_tp_nm", "onset_min_spacing_nm"))
        k = k[cols["tp_nm"][k] < ta]
        coefs = [lmk[m.landmark_names.index(n)] for n in FOLD_LAW_TERMS]
        law = da + fold_law_value(np.maximum(ta - cols["tp_nm"][k], 0.0), coefs)
        errs.append(np.abs(law - cols["min_spacing_nm"][k]))
    e = np.concatenate(errs)
    print(f"law at held-out states: mean {e.mean():.4f} max {e.max():.4f} nm ({len(e)} states)")
    assert len(e) > 100 and e.max() < 0.03 and e.mean() < 0.005
