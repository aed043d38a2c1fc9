"""The neural surrogate: the model, the ensemble, the TP inversion and boundaries, the CLI.

The inversion and boundary tests use an analytic two-member "ensemble" whose branch
curves are known in closed form, so every expected state is computed by hand."""

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from surrogate.data import BRANCH_INPUTS, DEFAULT_TARGETS, EquilibriumDataModule, add_branch_frac
from surrogate.landmarks import LANDMARKS, model_landmarks
from surrogate.model import SurrogateMLP
from surrogate.predict import MAX_STATES, Surrogate
from surrogate.store import load_checkpoint

ROOT = Path(__file__).resolve().parents[1]
DATASET = ROOT / "datasets" / "femto-small"
N_IN, N_T = len(BRANCH_INPUTS), len(DEFAULT_TARGETS)
IDENTITY = {"inputs": list(BRANCH_INPUTS), "targets": list(DEFAULT_TARGETS), "x_mean": [0.0] * N_IN,
            "x_std": [1.0] * N_IN, "y_mean": [0.0] * N_T, "y_std": [1.0] * N_T}
DELTA = 0.1  # the analytic members' d* offsets: +DELTA and -DELTA, so the ensemble std is DELTA


class ParabolaEnsemble:
    """Analytic 2-member ensemble (physical inputs lube_nm, steepness, branch_contact, s).

    flying:  TP = 40 lube (1 - 4 (s - 1/2)^2)  (fold at s = 1/2, TP = 40 lube), d* = 10 - 8 s,
             stability logit 50 (1/2 - s)    (stability lost at the fold)
    contact: TP = 5 + 40 s, d* = -1 - s, logit 50 (s - 0.1)  (end at s = 0.1: TP = 9, d* = -1.1)
    member k adds (+DELTA, -DELTA)[k] to d*; fh = d* + 1, pitch = 100, roll = 0."""

    def __call__(self, x):
        lube, contact, s = x[:, 0], x[:, 2], x[:, 3]
        fly = contact < 0.5
        tp = torch.where(fly, 40 * lube * (1 - 4 * (s - 0.5) ** 2), 5 + 40 * s)
        ds = torch.where(fly, 10 - 8 * s, -1 - s)
        logit = torch.where(fly, 50 * (0.5 - s), 50 * (s - 0.1))
        ys = []
        for off in (DELTA, -DELTA):
            d = ds + off
            ys.append(torch.stack([tp, d, d + 1, torch.full_like(d, 100.0), torch.zeros_like(d)], -1))
        return torch.stack(ys), torch.stack([logit, logit])


@pytest.fixture
def parabola():
    return Surrogate(ParabolaEnsemble(), BRANCH_INPUTS, DEFAULT_TARGETS, metadata={"fixed_parameters": {}})


def _member(seed, normalization=IDENTITY, **kw):
    torch.manual_seed(seed)
    return SurrogateMLP(normalization=normalization, hidden=16, layers=2, **kw)


def test_model_forward_backward_shapes():
    """Reference: the model's contract, one output per target plus a stability logit, a
    landmark head of one output per landmark, and a loss (points + landmarks, a missing
    landmark left out) whose gradient reaches every parameter."""
    import warnings

    m = _member(0)
    x, y, st = torch.randn(8, N_IN), torch.randn(8, N_T), torch.randint(0, 2, (8,)).float()
    out = m(x)
    assert out.shape == (8, N_T + 1)
    lm = torch.randn(5, len(m.landmark_names))
    lm[0, 2] = float("nan")  # a design without an end
    m._landmark_data = {"train": (torch.randn(5, 2), lm)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # self.log without a trainer
        loss = m._common_step((x, y, st), "train")
    assert torch.isfinite(loss)
    loss.backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in m.parameters())
    targets, p = m.predict_physical(x)
    assert targets.shape == (8, N_T) and p.shape == (8,) and ((p >= 0) & (p <= 1)).all()
    assert m.landmarks_physical(torch.ones(3, 2)).shape == (3, len(m.landmark_names))


def test_landmark_baseline_recovers_polynomials_and_picks_the_degree_by_count():
    """Reference: closed-form polynomials.  A quadratic of three variables (10 terms) is
    recovered exactly from 12 designs; from 6 designs the fit is linear (4 terms), which
    recovers a linear function exactly; a design without the landmark (NaN) is left out."""
    from surrogate.landmarks import landmark_baseline, poly_features

    rng = np.random.default_rng(0)
    z = rng.uniform(-1.5, 1.5, (12, 3))

    def quad(z):
        return 0.3 + z[:, 0] - 0.5 * z[:, 1] + 0.2 * z[:, 2] + 0.4 * z[:, 0] * z[:, 1] - 0.3 * z[:, 2] ** 2

    def lin(z):
        return -0.1 + 0.7 * z[:, 0] + 0.2 * z[:, 1] - 0.4 * z[:, 2]

    ln = np.stack([quad(z), lin(z), quad(z), lin(z)], 1)
    ln[6:, 1] = np.nan  # landmark 1 exists for 6 designs only
    b = landmark_baseline(z, ln, max_degree=2)
    assert np.asarray(b["l_poly"]).shape == (10, 4)
    zt = rng.uniform(-1.5, 1.5, (50, 3))
    fit = poly_features(zt, 2) @ np.asarray(b["l_poly"])
    np.testing.assert_allclose(fit[:, 0], quad(zt), atol=1e-3)  # (the tiny ridge)
    np.testing.assert_allclose(fit[:, 1], lin(zt), atol=1e-3)
    assert np.all(np.asarray(b["l_poly"])[4:, 1] == 0)  # linear: no quadratic terms from 6 designs
    assert b["l_res"][0] == pytest.approx(1e-3)  # an exact fit: the floor of the residual scale
    six = landmark_baseline(z[:6], ln[:6], max_degree=2)  # a quadratic from 6 designs: its linear LSQ fit
    f6 = poly_features(z[:6], 1)
    lsq = np.linalg.lstsq(f6, quad(z[:6]), rcond=None)[0]
    np.testing.assert_allclose(np.asarray(six["l_poly"])[:4, 0], lsq, atol=1e-3)
    assert six["l_res"][0] == pytest.approx(np.sqrt(np.mean((quad(z[:6]) - f6 @ lsq) ** 2)), rel=1e-3)
    # a constant third input (a fixed parameter listed as an input) does not count: 8 designs
    # of two varying parameters get the full quadratic (6 terms; counting the constant input's
    # terms too, 10 > 8, would make it linear), exact at new points
    z2 = np.concatenate([z[:8, :2], np.zeros((8, 1))], 1)
    q2 = quad(z2)[:, None].repeat(4, 1)
    c = landmark_baseline(z2, q2, max_degree=2)
    zt2 = np.concatenate([zt[:, :2], np.zeros((50, 1))], 1)
    np.testing.assert_allclose(poly_features(zt2, 2) @ np.asarray(c["l_poly"])[:, 0], quad(zt2), atol=1e-3)


def test_landmark_baseline_finds_a_kink_and_sets_outliers_aside_but_keeps_a_smooth_fit_plain():
    """Reference: closed forms.  A landmark that is the larger of two planes meeting along
    z_2 = 0.3 (the contact end's TP on a mirror-symmetric slider, V-shaped in the skew), with
    small noise and 4 % of the designs shifted far off (another regime, as femto-six's S-curve
    ends), is fitted with its kink: the input and the place are found, and at new designs the
    fit is within the noise, 10x better than the plain quadratic least squares.  A smooth
    quadratic with the same noise keeps the plain fit, and so does a landmark with too few
    designs to try the candidates on."""
    from surrogate.landmarks import baseline_value, landmark_baseline

    rng = np.random.default_rng(3)
    z = rng.uniform(-1.7, 1.7, (300, 3))

    def v_shape(z):
        return 0.3 + 0.5 * z[:, 0] - 0.2 * z[:, 1] + 0.1 * z[:, 0] ** 2 + (0.8 + 0.1 * z[:, 1]) * np.abs(z[:, 2] - 0.3)

    def smooth(z):
        return 0.1 - 0.3 * z[:, 0] + 0.4 * z[:, 1] * z[:, 2] + 0.2 * z[:, 2] ** 2

    ln = np.stack([v_shape(z), smooth(z)], 1) + rng.normal(0.0, 0.01, (300, 2))
    ln[:12, 0] += 2.0  # the other regime
    b = landmark_baseline(z, ln, max_degree=2)
    assert b["l_fit"][0].startswith("huber degree 2+kink: input 2 at")
    assert np.argmax(np.abs(b["l_kink_axis"])[:, 0]) == 2 and b["l_kink_at"][0] == pytest.approx(0.3, abs=0.02)
    assert b["l_fit"][1] == "ls degree 2" and not np.any(np.array(b["l_kink_w"])[:, 1])
    zt = rng.uniform(-1.5, 1.5, (200, 3))

    def value(b):
        return baseline_value(zt, *(np.array(b[k]) if k != "l_poly_degree" else b[k]
                                    for k in ("l_poly", "l_poly_degree", "l_kink_axis", "l_kink_at", "l_kink_w")))

    fit = value(b)
    err_kink = np.abs(fit[:, 0] - v_shape(zt)).mean()
    assert err_kink < 0.01
    plain = landmark_baseline(z, ln, max_degree=2, select=False)
    assert plain["l_fit"] == ["ls", "ls"] and not np.any(plain["l_kink_w"])
    err_plain = np.abs(value(plain)[:, 0] - v_shape(zt)).mean()
    assert err_plain > 10 * err_kink
    np.testing.assert_allclose(fit[:, 1], smooth(zt), atol=0.01)
    few = landmark_baseline(z[:12], ln[:12], max_degree=2)  # 12 designs < 2 x (4 + 4) coefficients
    assert few["l_fit"] == ["ls", "ls"]


def test_landmark_baseline_chooses_the_degree_by_cross_validation():
    """Reference: closed forms.  With ``max_degree`` 4 as the cap, a landmark that is a
    quartic in two inputs (plus small noise) gets the quartic, and at new designs it is within
    the noise, 10x better than the best fit of degree <= 3; a quadratic with the same noise
    keeps degree 2 (the quartic's extra terms save it nothing)."""
    from surrogate.landmarks import baseline_value, landmark_baseline

    rng = np.random.default_rng(5)
    z, zt = rng.uniform(-1.7, 1.7, (200, 2)), rng.uniform(-1.5, 1.5, (200, 2))

    def quartic(z):
        return 0.2 + 0.3 * z[:, 0] - 0.1 * z[:, 1] ** 2 + 0.05 * z[:, 0] ** 3 * z[:, 1] + 0.04 * z[:, 1] ** 4

    def quadratic(z):
        return 0.1 - 0.3 * z[:, 0] + 0.4 * z[:, 0] * z[:, 1]

    ln = np.stack([quartic(z), quadratic(z)], 1) + rng.normal(0.0, 0.01, (200, 2))
    fits = {d: landmark_baseline(z, ln, max_degree=d) for d in (3, 4)}
    assert fits[4]["l_fit"][0].endswith("degree 4") and fits[4]["l_fit"][1] == "ls degree 2"

    def err(b):
        p = baseline_value(zt, *(np.array(b[k]) if k != "l_poly_degree" else b[k]
                                 for k in ("l_poly", "l_poly_degree", "l_kink_axis", "l_kink_at", "l_kink_w")))
        return np.abs(p - np.stack([quartic(zt), quadratic(zt)], 1)).mean(0)

    e3, e4 = err(fits[3]), err(fits[4])
    assert e4[0] < 0.005 and e3[0] > 10 * e4[0]
    assert e4[1] < 0.005


def test_landmark_head_is_baseline_plus_residual_in_members_and_stack():
    """Reference: the formula landmark = l_mean + l_std (poly(z) W + ((1, z) W_k) |z_j - c|
    + l_res MLP(z)), z the normalized log design, log TP.  A fresh member's MLP outputs zero,
    so it is the baseline alone (with and without kinks); the stacked ensemble (members of
    different baseline degree, one with kinks) equals its members one by one.  (Four
    landmarks, the boundaries only, as a checkpoint of the
    version before the start and top landmarks has: such a member is built to fit.)"""
    from surrogate.landmarks import LANDMARK_LOG, poly_features
    from surrogate.model import StackedEnsemble

    rng = np.random.default_rng(1)
    nz = {**IDENTITY, "design_inputs": ["lube_nm", "steepness"], "landmarks": list(LANDMARKS[:4]),
          "d_mean": [0.1, -0.2], "d_std": [0.5, 2.0], "l_mean": [3.0, 2.5, 2.0, -1.0], "l_std": [0.2, 0.3, 0.1, 0.2]}
    lin = {**nz, "l_poly_degree": 1, "l_poly": rng.normal(size=(3, 4)).tolist(), "l_res": [0.01] * 4}
    quad = {**nz, "l_poly_degree": 2, "l_poly": rng.normal(size=(6, 4)).tolist(), "l_res": [0.02] * 4}
    d = torch.tensor([[0.9, 1.0], [1.1, 0.85], [1.0, 1.2]])
    m = _member(0, normalization=quad)
    zn = (np.log(d.numpy()) - np.array(nz["d_mean"])) / np.array(nz["d_std"])
    expect = (poly_features(zn, 2) @ np.array(quad["l_poly"])) * np.array(nz["l_std"]) + np.array(nz["l_mean"])
    expect[:, list(LANDMARK_LOG[:4])] = np.exp(expect[:, list(LANDMARK_LOG[:4])])
    np.testing.assert_allclose(m.landmarks_physical(d).numpy(), expect, rtol=1e-5)
    kink = {**lin, "l_kink_axis": [[0.0] * 4, [1.0, 0.0, 1.0, 0.0]], "l_kink_at": [0.0, 0.0, 0.3, 0.0],
            "l_kink_w": rng.normal(size=(3, 4)).tolist()}  # kinks along the second input for landmarks 0 and 2
    mk = _member(2, normalization=kink)
    expect = (poly_features(zn, 1) @ np.array(lin["l_poly"]) + (poly_features(zn, 1) @ np.array(kink["l_kink_w"]))
              * np.abs(zn[:, 1:2] * np.array([1.0, 0.0, 1.0, 0.0]) - np.array(kink["l_kink_at"])))
    expect = expect * np.array(nz["l_std"]) + np.array(nz["l_mean"])
    expect[:, list(LANDMARK_LOG[:4])] = np.exp(expect[:, list(LANDMARK_LOG[:4])])
    np.testing.assert_allclose(mk.landmarks_physical(d).numpy(), expect, rtol=1e-5)
    members = [_member(1, normalization=lin), m, mk]
    with torch.no_grad():  # a non-zero residual, so the MLP's share is checked too
        for mem in members:
            mem.landmark_net[-1].weight.normal_()
    stacked = StackedEnsemble(members).landmarks(d)
    for k, mem in enumerate(members):
        torch.testing.assert_close(stacked[k], mem.landmarks_physical(d), rtol=1e-5, atol=1e-6)


def test_a_members_learned_landmark_residual_is_kept_only_where_it_helps_on_its_validation_designs():
    """Reference: hand-set heads.  Every design's landmarks are 0.3 in the fitted space (log
    TP, d*); each member's baseline is 0 and its MLP adds a constant: +0.3 to the onset TP
    (exact: kept), 0 to the onset d* (no better: dropped), -0.5 to the end TP (worse:
    dropped), +0.2 to the end d* (closer: kept).  The heads then predict with the kept
    residuals only, and the ensemble's stacked head the same."""
    from types import SimpleNamespace

    from surrogate.model import StackedEnsemble
    from surrogate.training import choose_landmark_residuals

    nz = {**IDENTITY, "design_inputs": ["lube_nm", "steepness"], "landmarks": list(LANDMARKS[:4]),
          "d_mean": [0.0, 0.0], "d_std": [1.0, 1.0], "l_mean": [0.0] * 4, "l_std": [1.0] * 4,
          "l_poly_degree": 0, "l_poly": [[0.0] * 4], "l_res": [0.1] * 4}
    members = [_member(k, normalization=nz) for k in range(2)]
    for m in members:
        with torch.no_grad():
            m.landmark_net[-1].bias.copy_(torch.tensor([3.0, 0.0, -5.0, 2.0]))  # x l_res 0.1
    ids = np.arange(40)
    rng = np.random.default_rng(0)
    lm = {"design_id": ids, "lube_nm": rng.uniform(0.8, 1.2, 40), "steepness": rng.uniform(0.8, 1.2, 40),
          "onset_tp_nm": np.full(40, np.exp(0.3)), "onset_min_spacing_nm": np.full(40, 0.3),
          "end_tp_nm": np.full(40, np.exp(0.3)), "end_min_spacing_nm": np.full(40, 0.3)}
    dm = SimpleNamespace(hparams=SimpleNamespace(val_fraction=0.25, test_fraction=0.25, seed=0),
                         columns={"design_id": ids}, landmark_columns=lm)
    kept = choose_landmark_residuals(members, dm)
    assert kept == {"onset_tp_nm": [True, True], "onset_min_spacing_nm": [False, False],
                    "end_tp_nm": [False, False], "end_min_spacing_nm": [True, True]}
    d = torch.tensor([[1.0, 1.0]])
    expect = torch.tensor([np.exp(0.3), 0.0, 1.0, 0.2], dtype=torch.float32)
    for m in members:
        torch.testing.assert_close(m.landmarks_physical(d)[0], expect, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(StackedEnsemble(members).landmarks(d)[:, 0], expect.expand(2, -1), rtol=1e-5, atol=1e-6)


def test_a_checkpoint_with_the_four_boundary_landmarks_still_loads_and_predicts():
    """A member saved before the sweep-end landmarks (its normalization names four, its
    state dict has no ``landmark_residual``) loads and predicts; its curves are pinned at
    the boundaries only.  Reference: the members' own landmark head."""
    from surrogate.landmarks import LANDMARK_LOG

    nz = {**IDENTITY, "design_inputs": ["lube_nm", "steepness"], "landmarks": list(LANDMARKS[:4]),
          "d_mean": [0.0, 0.0], "d_std": [0.2, 0.2], "l_mean": [3.0, 2.5, 2.0, -1.0], "l_std": [0.1] * 4,
          "l_poly_degree": 0, "l_poly": [[0.0] * 4], "l_res": [0.01] * 4}
    old = _member(0, normalization=nz)
    sd = {k: v for k, v in old.state_dict().items() if k != "landmark_residual"}
    new = _member(1, normalization=nz)
    ckpt = {"state_dict": sd}
    new.on_load_checkpoint(ckpt)
    new.load_state_dict(ckpt["state_dict"])
    assert new.landmark_residual.all() and new.landmark_log.tolist() == list(LANDMARK_LOG[:4])
    sur = Surrogate.from_members([old, new], {"fixed_parameters": {}, "tp_range": [0.0, 45.0]})
    design = {"lube_nm": np.array([1.0]), "steepness": np.ones(1)}
    b = sur.boundaries(design)
    assert b["onset_tp_nm"][0] == pytest.approx(math.exp(3.0), rel=1e-5)  # log TP: exp(l_mean)
    out = sur.predict(design, np.array([5.0, 15.0]))
    assert out["n_states"].shape == (2,)
    with pytest.raises(ValueError, match="unknown landmark"):
        _member(0, normalization={**nz, "landmarks": ["onset_tp_nm", "a", "b", "c"]})


def test_branch_frac_is_one_coordinate_per_branch_with_aligned_landmarks():
    """Reference: the shipped dataset's labels -- along the flying branch stability is lost
    at the fold, which branch_frac puts at 0.5 for every design; on the contact branch
    (contact_down reversed, then contact_up) branch_frac rises monotonically, with the jump
    point at 0.5, so no two contact states of a design share a position."""
    from surrogate.data import load_columns

    pts, bds, _ = load_columns(DATASET)
    assert "branch_frac" in pts  # a standard derived column
    again = add_branch_frac(dict(pts), bds)["branch_frac"]
    np.testing.assert_array_equal(again, pts["branch_frac"])
    f, kind, stable = pts["branch_frac"], pts["branch_kind"], pts["stable"].astype(bool)
    fly = kind == "flying"
    assert np.all(f[fly & stable] <= 0.5) and np.all(f[fly & ~stable] >= 0.5)
    for d in np.unique(pts["design_id"])[:5]:
        up = (pts["design_id"] == d) & (kind == "contact_up")
        down = (pts["design_id"] == d) & (kind == "contact_down")
        assert f[up].min() == pytest.approx(0.5) and f[down].max() == pytest.approx(0.5)
        assert np.all(f[up][f[up] > 0.5] > 0.5) and np.all(f[down][f[down] < 0.5] < 0.5)
        assert len(np.unique(np.r_[f[up], f[down]])) == up.sum() + down.sum() - 1  # the jump point twice


def test_normalization_is_in_the_checkpoint_and_used_on_load(tmp_path):
    """Reference: the DataModule's train-split statistics; a model loaded from the checkpoint
    alone must un-normalize with exactly those."""
    import lightning as L

    dm = EquilibriumDataModule(str(DATASET), max_designs=6, batch_size=64)
    model = SurrogateMLP(hidden=16, layers=2)
    trainer = L.Trainer(max_epochs=1, limit_train_batches=2, limit_val_batches=1, accelerator="cpu", logger=False,
                        enable_progress_bar=False, enable_model_summary=False, default_root_dir=tmp_path)
    trainer.fit(model, datamodule=dm)
    ckpt = tmp_path / "m.ckpt"
    trainer.save_checkpoint(ckpt)
    loaded = load_checkpoint(ckpt)  # weights-only (surrogate.store)
    # the DataModule's statistics, and the baseline the model fitted to its training designs
    assert {k: loaded.hparams.normalization[k] for k in dm.normalization} == dm.normalization
    assert {"l_poly", "l_poly_degree", "l_res"} <= set(loaded.hparams.normalization)
    np.testing.assert_allclose(loaded.y_std.numpy(), dm.normalization["y_std"], rtol=1e-6)
    x = torch.tensor([[1.0, 1.0, 0.0, 0.3]])
    y, _ = loaded.predict_physical(x)
    raw = loaded((x - torch.tensor(dm.normalization["x_mean"])) / torch.tensor(dm.normalization["x_std"]))
    expect = raw[0, :-1] * torch.tensor(dm.normalization["y_std"]) + torch.tensor(dm.normalization["y_mean"])
    torch.testing.assert_close(y[0], expect.float())


def test_ensemble_mean_std_shapes_and_types(tmp_path):
    """Reference: three members with different seeds disagree along the branches (std > 0),
    except where the curves are pinned to the landmark head (the flying branch's start s = 0
    and onset s = 1/2, the contact branch's top s = 1): untrained heads are their (zero)
    baseline, the same in every member, so there the spread is exactly 0.  Numpy in gives
    numpy out, torch in gives torch out, with the documented shapes; save/load round trips."""
    sur = Surrogate.from_members([_member(k) for k in range(3)], {"fixed_parameters": {}})
    designs = {"lube_nm": np.array([0.9, 1.0, 1.1]), "steepness": np.array([1.0, 1.0, 1.2])}
    c = sur.branch_curves(designs, n=33)  # s = k / 32: the pins at 0, 1/2 and 1 are nodes
    assert c["flying"]["min_spacing_nm"].shape == (3, 33) and c["contact"]["p_stable"].shape == (3, 33)
    s = np.asarray(c["flying"]["s"])
    for branch, pinned in (("flying", (0.0, 0.5)), ("contact", (1.0,))):
        at = np.isin(s, pinned)
        for t in ("tp_nm", "min_spacing_nm"):
            std = c[branch][f"{t}_std"]
            np.testing.assert_allclose(std[:, at], 0.0, atol=1e-5)
            assert np.all(std[:, ~at] > 0), (branch, t)
    res = sur.predict(designs, tp_nm=np.array([1.0, 5.0, 9.0]))
    assert isinstance(res["min_spacing_nm"], np.ndarray) and res["min_spacing_nm"].shape == (3, MAX_STATES)
    assert res["n_states"].shape == (3,) and res["min_spacing_nm_std"].shape == (3, MAX_STATES)
    rt = sur.predict({k: torch.tensor(v) for k, v in designs.items()}, tp_nm=torch.tensor([1.0, 5.0, 9.0]))
    assert isinstance(rt["min_spacing_nm"], torch.Tensor) and isinstance(rt["n_states"], torch.Tensor)
    np.testing.assert_allclose(rt["min_spacing_nm"].numpy(), res["min_spacing_nm"], rtol=1e-6, equal_nan=True)
    b = sur.boundaries({k: torch.tensor(v) for k, v in designs.items()})
    assert isinstance(b["onset_tp_nm"], torch.Tensor) and b["onset_tp_nm"].shape == (3,)
    sur.save(tmp_path / "sur")
    again = Surrogate.load(tmp_path / "sur")
    np.testing.assert_allclose(again.branch_curves(designs, n=33)["contact"]["tp_nm"], c["contact"]["tp_nm"],
                               rtol=1e-6)


def test_tp_inversion_finds_every_branch_state(parabola):
    """Reference: ParabolaEnsemble in closed form.  lube = 1, TP = 30: flying s = 1/2 -+ 1/4
    (d* = 8 stable, d* = 4 unstable) and contact s = 25/40 (d* = -1.625); TP = 42 is above
    the fold (40): the contact state only; TP = 2: the two flying states s = 1/2 -+
    sqrt(0.95/4), no contact state (its branch starts at TP = 5); lube = 0.5 (fold at 20),
    TP = 30: contact only."""
    designs = {"lube_nm": np.array([1.0, 1.0, 1.0, 0.5]), "steepness": np.ones(4)}
    r = parabola.predict(designs, tp_nm=np.array([30.0, 42.0, 2.0, 30.0]), refine=3)
    np.testing.assert_array_equal(r["n_states"], [3, 1, 2, 1])
    assert r["branch"].shape == (4, MAX_STATES) and (r["branch"][:, 3:] == -1).all()  # (padding)
    np.testing.assert_array_equal(r["branch"][:, :3], [[0, 0, 1], [1, -1, -1], [0, 0, -1], [1, -1, -1]])
    h = math.sqrt(0.95 / 4)
    s_exp = [[0.25, 0.75, 0.625], [0.925, np.nan, np.nan], [0.5 - h, 0.5 + h, np.nan], [0.625, np.nan, np.nan]]
    np.testing.assert_allclose(r["s"][:, :3], s_exp, atol=1e-5)
    ds_exp = [[8.0, 4.0, -1.625], [-1.925, np.nan, np.nan], [10 - 8 * (0.5 - h), 10 - 8 * (0.5 + h), np.nan],
              [-1.625, np.nan, np.nan]]
    np.testing.assert_allclose(r["min_spacing_nm"][:, :3], ds_exp, atol=1e-4)
    assert np.isnan(r["min_spacing_nm"][:, 3:]).all()
    np.testing.assert_allclose(r["tp_nm"][0, :3], [30.0, 30.0, 30.0], atol=1e-3)
    np.testing.assert_allclose(r["min_spacing_nm_std"][0, :3], [DELTA] * 3, atol=1e-6)
    np.testing.assert_array_equal(r["stable"][0], [True, False, True, False])
    # the default, grid interpolation without model refinement: same states, close values
    fast = parabola.predict(designs, tp_nm=np.array([30.0, 42.0, 2.0, 30.0]))
    np.testing.assert_array_equal(fast["branch"], r["branch"])
    np.testing.assert_allclose(fast["min_spacing_nm"], r["min_spacing_nm"], atol=2e-3)
    # broadcasting: designs (2, 1) x TPs (3,) -> (2, 3)
    g = parabola.predict({"lube_nm": np.array([[1.0], [0.5]]), "steepness": np.ones((2, 1))},
                         tp_nm=np.array([2.0, 30.0, 42.0]))
    np.testing.assert_array_equal(g["n_states"], [[2, 3, 1], [2, 1, 1]])
    # tp_nm inside designs, torch in -> torch out
    t = parabola.predict({"lube_nm": torch.tensor([1.0]), "steepness": torch.tensor([1.0]),
                          "tp_nm": torch.tensor([30.0])})
    assert isinstance(t["s"], torch.Tensor) and t["n_states"].tolist() == [3]


def test_more_states_than_max_states_keep_the_stable_ones(parabola):
    """Reference: ParabolaEnsemble in closed form (lube = 1, TP = 30: flying s = 1/4 stable,
    s = 3/4 unstable, contact s = 5/8 stable).  With room for two states the two stable ones
    are kept (a user's bistable pair), in branch order, with a warning; before, the first two
    in branch order were kept and the stable contact state was lost."""
    design = {"lube_nm": np.ones(1), "steepness": np.ones(1)}
    with pytest.warns(UserWarning, match="3 equilibria at one TP; keeping 2, the stable ones first"):
        r = parabola.predict(design, tp_nm=np.array([30.0]), max_states=2, refine=3)
    np.testing.assert_array_equal(r["n_states"], [2])
    np.testing.assert_array_equal(r["branch"][0], [0, 1])
    np.testing.assert_allclose(r["s"][0], [0.25, 0.625], atol=1e-5)
    assert r["stable"][0].all()


class FoldEndEnsemble(ParabolaEnsemble):
    """ParabolaEnsemble whose contact branch ends at a fold (as on a skewed disk): contact TP =
    9 + 400 (s - 0.1)^2, its minimum TP = 9 at the end s = 0.1, where the logit 50 (s - 0.1)
    changes sign."""

    def __call__(self, x):
        y, logit = super().__call__(x)
        contact, s = x[:, 2] > 0.5, x[:, 3]
        y[..., 0] = torch.where(contact, 9 + 400 * (s - 0.1) ** 2, y[..., 0])
        return y, logit


def test_a_tp_just_above_a_fold_end_has_four_states_and_predict_returns_them():
    """Reference: FoldEndEnsemble in closed form.  lube = 1, TP = 10: flying s = 1/2 -+ sqrt(0.75)/2
    (stable, unstable) and contact s = 0.1 -+ 0.05 (unstable past the end, stable): four
    equilibria, all returned by default (MAX_STATES) without a warning, in branch order."""
    import warnings

    sur = Surrogate(FoldEndEnsemble(), BRANCH_INPUTS, DEFAULT_TARGETS, metadata={"fixed_parameters": {}})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = sur.predict({"lube_nm": np.ones(1), "steepness": np.ones(1)}, tp_nm=np.array([10.0]), refine=3)
    h = math.sqrt(0.75) / 2
    np.testing.assert_array_equal(r["n_states"], [4])
    np.testing.assert_array_equal(r["branch"][0], [0, 0, 1, 1])
    np.testing.assert_allclose(r["s"][0], [0.5 - h, 0.5 + h, 0.05, 0.15], atol=1e-5)
    np.testing.assert_array_equal(r["stable"][0], [True, False, False, True])


def test_stable_state_follows_flying_then_contact(parabola):
    """Reference: ParabolaEnsemble; rising from TP = 0 the slider stays on the flying branch
    (s < 1/2) up to the fold at TP = 40, then is on the contact branch (TP = 5 + 40 s)."""
    r = parabola.stable_state({"lube_nm": np.ones(3), "steepness": np.ones(3)}, np.array([2.0, 30.0, 42.0]))
    np.testing.assert_array_equal(r["branch"], [0, 0, 1])
    np.testing.assert_allclose(r["min_spacing_nm"], [10 - 8 * (0.5 - math.sqrt(0.95 / 4)), 8.0, -1.925], atol=2e-3)
    assert r["stable"].all()


def test_stable_state_metrics_separate_the_branch_from_the_error_on_it():
    """Reference: hand-set states.  One design with its onset at TP = 10: the solver's
    stable states at TP 5 and 9.95 (flying) and 12 (contact); the predictions are 0.01 nm
    off on the right branch, and at 9.95 on the contact branch (an onset predicted below
    9.95): the error on the right branch is 0.01 nm, the other branch's point 0.05 nm from
    the onset, the mean over all three (0.01 + 2.4 + 0.01) / 3."""
    from types import SimpleNamespace

    from surrogate.training import _stable_state_errors

    tp = np.array([5.0, 9.95, 12.0])
    cols = {"design_id": np.zeros(3, int), "lube_nm": np.ones(3), "tp_nm": tp, "stable": np.ones(3, bool),
            "branch_contact": np.array([0.0, 0.0, 1.0]), "min_spacing_nm": np.array([5.0, 3.0, 0.5])}
    dm = SimpleNamespace(columns=cols, landmark_columns={"design_id": np.array([0]), "onset_tp_nm": np.array([10.0])})

    class Fixed:
        design_parameters = ("lube_nm",)

        def stable_state(self, designs, tp_nm):
            if len(tp_nm) != 3:  # the uniform-TP grid: see the next test
                return {"min_spacing_nm": np.zeros(len(tp_nm)), "branch": np.zeros(len(tp_nm), int)}
            assert np.array_equal(tp_nm, tp)
            return {"min_spacing_nm": np.array([5.01, 0.6, 0.51]), "branch": np.array([0, 1, 1])}

    r = _stable_state_errors(Fixed(), dm, np.ones(3, bool))
    assert r["stable_state_points"] == 3 and r["stable_state_branch_agreement"] == pytest.approx(2 / 3)
    assert r["stable_state_mae_min_spacing_nm"] == pytest.approx((0.01 + 2.4 + 0.01) / 3)
    assert r["stable_state_max_abs_error_min_spacing_nm"] == pytest.approx(2.4)
    assert r["stable_state_mae_min_spacing_nm_same_branch"] == pytest.approx(0.01)
    assert r["stable_state_max_abs_error_min_spacing_nm_same_branch"] == pytest.approx(0.01)
    assert r["stable_state_other_branch_max_tp_from_onset_nm"] == pytest.approx(0.05)


def test_the_stable_state_on_an_even_tp_grid():
    """Reference: hand-set linear branches.  One design, onset at TP = 10: solver states on
    the flying branch d* = 10 - 0.5 TP at TP 0, 5, 9.95 and on the contact branch d* = -1 -
    0.1 TP at 12, 20; a surrogate off by +0.02 nm (flying) and +0.03 nm (contact).  On 101
    TPs from 0 to 20 the grid points at TP <= 9.95 take the flying reference, 12 <= TP <= 20
    the contact one (the linear interpolation is exact here), those in between none."""
    from types import SimpleNamespace

    from surrogate.training import UNIFORM_TP_POINTS, _stable_state_errors

    tp = np.array([0.0, 5.0, 9.95, 12.0, 20.0])
    contact = np.array([0.0, 0.0, 0.0, 1.0, 1.0])
    ds = np.where(contact > 0, -1 - 0.1 * tp, 10 - 0.5 * tp)
    cols = {"design_id": np.zeros(5, int), "lube_nm": np.ones(5), "tp_nm": tp, "stable": np.ones(5, bool),
            "branch_contact": contact, "min_spacing_nm": ds}
    dm = SimpleNamespace(columns=cols, landmark_columns={"design_id": np.array([0]), "onset_tp_nm": np.array([10.0])})

    class Exact:
        design_parameters = ("lube_nm",)

        def stable_state(self, designs, tp_nm):
            c = tp_nm > 10
            return {"min_spacing_nm": np.where(c, -1 - 0.1 * tp_nm + 0.03, 10 - 0.5 * tp_nm + 0.02),
                    "branch": c.astype(int)}

    r = _stable_state_errors(Exact(), dm, np.ones(5, bool))
    grid = np.linspace(0, 20, UNIFORM_TP_POINTS)
    n_fly, n_con = int((grid <= 9.95).sum()), int(((grid >= 12) & (grid <= 20)).sum())
    assert r["stable_state_uniform_tp_points"] == n_fly + n_con
    assert r["stable_state_uniform_tp_mae_min_spacing_nm"] == pytest.approx((0.02 * n_fly + 0.03 * n_con)
                                                                            / (n_fly + n_con))
    assert r["stable_state_uniform_tp_max_abs_error_min_spacing_nm"] == pytest.approx(0.03)
    assert r["stable_state_uniform_tp_branch_agreement"] == 1.0


def test_boundaries_on_the_analytic_branches(parabola):
    """Reference: ParabolaEnsemble: onset at the fold s = 1/2 (TP = 40 lube, d* = 6), end
    where the contact logit changes sign, s = 0.1 (TP = 9, d* = -1.1); the members share
    their logits, so the TP std is 0 and the d* std is DELTA."""
    b = parabola.boundaries({"lube_nm": np.array([1.0, 0.5]), "steepness": np.ones(2)}, fold=True)
    np.testing.assert_allclose(b["onset_tp_nm"], [40.0, 20.0], atol=1e-3)
    np.testing.assert_allclose(b["onset_min_spacing_nm"], [6.0, 6.0], atol=1e-3)
    np.testing.assert_allclose(b["end_tp_nm"], [9.0, 9.0], atol=1e-2)
    np.testing.assert_allclose(b["end_min_spacing_nm"], [-1.1, -1.1], atol=1e-3)
    np.testing.assert_allclose(b["onset_tp_nm_std"], [0.0, 0.0], atol=1e-5)
    np.testing.assert_allclose(b["onset_min_spacing_nm_std"], [DELTA, DELTA], atol=1e-5)
    np.testing.assert_allclose(b["fold_tp_nm"], [40.0, 20.0], atol=1e-3)
    # outside tp_range: NaN
    c = parabola.boundaries({"lube_nm": np.array([1.0]), "steepness": np.ones(1)}, tp_range=(0.0, 30.0))
    assert np.isnan(c["onset_tp_nm"][0]) and c["end_tp_nm"][0] == pytest.approx(9.0, abs=1e-2)


class PinnedParabola(ParabolaEnsemble):
    """ParabolaEnsemble with a landmark head whose values differ from the curves': onset
    TP 40 lube + 0.5 +- 0.1 (members), d* 6.2; end TP 9.3 +- 0.1, d* -1.15."""

    def landmarks(self, d):
        lube = d[:, 0]
        rows = [torch.stack([40 * lube + 0.5 + off, torch.full_like(lube, 6.2), torch.full_like(lube, 9.3 + off),
                             torch.full_like(lube, -1.15)], -1) for off in (0.1, -0.1)]
        return torch.stack(rows)


def test_curves_are_pinned_to_the_landmark_head():
    """Reference: PinnedParabola in closed form.  At the onset's position (s = 1/2) each
    member's TP and d* equal its landmark, dTP/ds = 0 there (the fold moves with the
    onset), P(stable) = 1/2; at s = 0 and 1 (the bump's zeros) the curves are the network's;
    the boundaries are the landmarks' mean and spread; the end is pinned at s = 0.05."""
    sur = Surrogate(PinnedParabola(), BRANCH_INPUTS, DEFAULT_TARGETS, metadata={"fixed_parameters": {}})
    design = {"lube_nm": np.array([1.0]), "steepness": np.ones(1)}
    c = sur.branch_curves(design, n=401)
    fly, con = c["flying"], c["contact"]
    assert fly["tp_nm"][0, 200] == pytest.approx(40.5, abs=1e-4) and fly["min_spacing_nm"][0, 200] == pytest.approx(6.2)
    assert fly["tp_nm"][0].argmax() == 200 and fly["p_stable"][0, 200] == pytest.approx(0.5, abs=1e-6)
    assert fly["tp_nm"][0, 0] == pytest.approx(0.0, abs=1e-5) and fly["tp_nm"][0, -1] == pytest.approx(0.0, abs=1e-5)
    i05 = 20  # s = 0.05 on the 401-point grid
    assert con["tp_nm"][0, i05] == pytest.approx(9.3, abs=1e-4) and con["p_stable"][0, i05] == pytest.approx(0.5)
    # beyond the bump: the network's own curve
    assert con["tp_nm"][0, 300] == pytest.approx(5 + 40 * 0.75, abs=1e-4)
    b = sur.boundaries(design, fold=True)
    assert b["onset_tp_nm"][0] == pytest.approx(40.5, abs=1e-5)
    assert b["onset_tp_nm_std"][0] == pytest.approx(0.1, abs=1e-5)
    assert b["end_tp_nm"][0] == pytest.approx(9.3, abs=1e-5)
    assert b["end_min_spacing_nm"][0] == pytest.approx(-1.15)
    assert b["fold_tp_nm"][0] == pytest.approx(40.5, abs=1e-3)
    # a rising sweep is on the flying branch up to the pinned onset, then in contact
    r = sur.stable_state(design, np.array([40.3, 40.7]))
    np.testing.assert_array_equal(r["branch"], [0, 1])


class PinnedEnds(PinnedParabola):
    """PinnedParabola with the sweep's ends too: start (flying, s = 0) TP ``start_tp``,
    d* 9.5 (the network: 10 +- DELTA); top (contact, s = 1) TP ``top_tp``, d* -1.9 (the
    network: -2 +- DELTA)."""

    def __init__(self, start_tp=0.0, top_tp=45.0):
        self.start_tp, self.top_tp = start_tp, top_tp

    def landmarks(self, d):
        b = super().landmarks(d)
        one = torch.ones_like(b[..., 0])
        ends = torch.stack([self.start_tp * one, 9.5 * one, self.top_tp * one, -1.9 * one], -1)
        return torch.cat([b, ends], -1)


def test_sweep_ends_are_pinned_to_the_start_and_top_landmarks():
    """Reference: PinnedEnds in closed form.  At s = 0 (flying) and s = 1 (contact) every
    member's TP and d* are the landmarks' (so the ensemble std is 0 there); the boundary pins
    still hold (onset TP, d*, fold at s = 1/2; end at s = 0.05); P(stable) at the ends is
    the network's; between pins the curve moves by the bumps' weights (an end's reaching
    0.1 into the branch)."""
    sur = Surrogate(PinnedEnds(), BRANCH_INPUTS, DEFAULT_TARGETS, metadata={"fixed_parameters": {}})
    design = {"lube_nm": np.array([1.0]), "steepness": np.ones(1)}
    c = sur.branch_curves(design, n=401)
    fly, con = c["flying"], c["contact"]
    assert fly["tp_nm"][0, 0] == pytest.approx(0.0, abs=1e-5) and fly["min_spacing_nm"][0, 0] == pytest.approx(9.5)
    assert fly["min_spacing_nm_std"][0, 0] == pytest.approx(0.0, abs=1e-6)
    assert fly["p_stable"][0, 0] == pytest.approx(1.0, abs=1e-6)
    assert fly["tp_nm"][0, 200] == pytest.approx(40.5, abs=1e-4) and fly["min_spacing_nm"][0, 200] == pytest.approx(6.2)
    assert fly["tp_nm"][0].argmax() == 200
    # s = 0.025, inside the start pin's stretch (w = 0.1): its bump (1 - (0.025 / w)^2)^2 of
    # -0.5 on the network's d* 9.8 (the onset pin acts within 0.15 of s = 1/2 only)
    w = 0.1
    assert fly["min_spacing_nm"][0, 10] == pytest.approx(9.8 - 0.5 * (1 - (0.025 / w) ** 2) ** 2, abs=1e-5)
    # s = 1/4: beyond both pins, the network's d* = 8; s = 0.4: the onset's bump
    # (1 - (0.1 / 0.15)^2)^2 of (6.2 - 6) on the network's 6.8
    assert fly["min_spacing_nm"][0, 100] == pytest.approx(8.0, abs=1e-5)
    assert fly["min_spacing_nm"][0, 160] == pytest.approx(6.8 + 0.2 * (1 - (0.1 / 0.15) ** 2) ** 2, abs=1e-5)
    assert con["tp_nm"][0, -1] == pytest.approx(45.0, abs=1e-4) and con["min_spacing_nm"][0, -1] == pytest.approx(-1.9)
    assert con["tp_nm"][0, 20] == pytest.approx(9.3, abs=1e-4) and con["p_stable"][0, 20] == pytest.approx(0.5)
    assert sur.boundaries(design)["onset_tp_nm"][0] == pytest.approx(40.5, abs=1e-5)


class PinnedStartAttitude(PinnedEnds):
    """PinnedEnds with named landmarks and the start's attitude: fh 9, pitch 90, roll 2 (the
    network: fh = d* + 1 = 11 +- DELTA, pitch 100, roll 0), no fold law (c, e NaN)."""

    landmark_names = model_landmarks()

    def landmarks(self, d):
        b = super().landmarks(d)
        one = torch.ones_like(b[..., :1])
        return torch.cat([b, math.nan * one, math.nan * one, 9.0 * one, 90.0 * one, 2.0 * one], -1)


def test_the_start_is_pinned_to_the_heads_attitude_and_its_d_star_follows_from_the_surface():
    """Reference: PinnedStartAttitude in closed form and a two-point surface (d* = fh +
    min(0.5 pitch + 0.3 roll, 1 - 0.3 roll): 9.4 at the head's start attitude).  At s = 0 each
    member's fh, pitch and roll are the head's; within the start pin's stretch (0.1) the
    correction is its bump on the network's, beyond it the network's own.  d* over the stretch
    is the surface's minimum at the pinned attitude where the surrogate has the surface; the
    head's own d* (9.5) at s = 0 without it, or for a head without the start's attitude (PinnedEnds)."""
    from surrogate.geometry import SpacingGeometry

    geo = SpacingGeometry([0.0, 1.0], [0.5, 0.0], [0.3, -0.3], [[0.0], [0.0]], [1.0], None)
    design = {"lube_nm": np.array([1.0]), "steepness": np.ones(1)}
    meta = {"fixed_parameters": {}}
    out = {}
    for name, model, g in (("att", PinnedStartAttitude(), None), ("att+geo", PinnedStartAttitude(), geo),
                           ("ends+geo", PinnedEnds(), geo)):
        sur = Surrogate(model, BRANCH_INPUTS, DEFAULT_TARGETS, metadata=meta)
        sur.geometry = g
        out[name] = sur.branch_curves(design, n=401)["flying"]
    fly = out["att"]
    for t, v in (("fh_transducer_nm", 9.0), ("pitch_urad", 90.0), ("roll_urad", 2.0), ("min_spacing_nm", 9.5)):
        assert fly[t][0, 0] == pytest.approx(v, abs=1e-5) and fly[f"{t}_std"][0, 0] == pytest.approx(0.0, abs=1e-5)
    w = (1 - (0.025 / 0.1) ** 2) ** 2  # s = 0.025
    assert fly["roll_urad"][0, 10] == pytest.approx(2.0 * w, abs=1e-5)
    assert fly["pitch_urad"][0, 10] == pytest.approx(100 - 10 * w, abs=1e-4)
    assert fly["roll_urad"][0, 100] == pytest.approx(0.0, abs=1e-6)  # s = 1/4: the network's
    assert fly["pitch_urad"][0, 100] == pytest.approx(100.0)
    g = out["att+geo"]
    assert g["min_spacing_nm"][0, 0] == pytest.approx(9.4, abs=1e-5)
    for i in (10, 30):  # within the stretch: the surface's minimum at the pinned attitude itself
        surface = g["fh_transducer_nm"][0, i] + min(0.5 * g["pitch_urad"][0, i] + 0.3 * g["roll_urad"][0, i],
                                                     1 - 0.3 * g["roll_urad"][0, i])
        assert g["min_spacing_nm"][0, i] == pytest.approx(surface, abs=1e-4)
    assert out["ends+geo"]["min_spacing_nm"][0, 0] == pytest.approx(9.5, abs=1e-5)
    assert out["ends+geo"]["roll_urad"][0, 0] == pytest.approx(0.0, abs=1e-6)  # (no attitude to pin to)


class PinnedFoldLaw(PinnedEnds):
    """PinnedEnds with the fold law's coefficient ``c`` (NaN: none)."""

    def __init__(self, c):
        super().__init__()
        self.c = c

    def landmarks(self, d):
        b = super().landmarks(d)
        return torch.cat([b, torch.full_like(b[..., :1], self.c)], -1)


@pytest.mark.parametrize("shape", [None, {"mode": "blend", "half_width": 0.03}])
def test_the_fold_law_sets_the_curvature_at_the_fold(shape):
    """Reference: PinnedFoldLaw in closed form.  With the fold law's c the flying curve keeps
    its fold (TP 40.5 and d* 6.2 at s = 1/2, the maximum of TP there) and its slope
    d*'(1/2) = -8, and its curvature there becomes -TP''(1/2) / 2 = 8^2 / c^2, so d* - 6.2 =
    c sqrt(40.5 - TP) near the fold; farther than the fold shape's half-width (the default,
    additive: 0.05) from it (and without a c) the curve is PinnedEnds'.  The blend (a
    model's ``fold_shape``): within the window TP is (1 - w) PinnedEnds' + w (40.5 - 64 / c^2
    (s - 1/2)^2), w = (1 - y^2)^2, y = (s - 1/2) / half-width."""
    design = {"lube_nm": np.array([1.0]), "steepness": np.ones(1)}
    n = 20001  # s step 5e-5
    meta = {"fixed_parameters": {}, **({"fold_shape": {"used": shape}} if shape else {})}
    hw = shape["half_width"] if shape else 0.05
    plain = Surrogate(PinnedFoldLaw(math.nan), BRANCH_INPUTS, DEFAULT_TARGETS, metadata=meta).branch_curves(design, n=n)
    ref = Surrogate(PinnedEnds(), BRANCH_INPUTS, DEFAULT_TARGETS, metadata=meta).branch_curves(design, n=n)
    np.testing.assert_array_equal(plain["flying"]["tp_nm"], ref["flying"]["tp_nm"])
    for c in (0.4, 0.6):
        sur = Surrogate(PinnedFoldLaw(c), BRANCH_INPUTS, DEFAULT_TARGETS, metadata=meta)
        fly = sur.branch_curves(design, n=n)["flying"]
        tp, ds, i, h = fly["tp_nm"][0].astype(float), fly["min_spacing_nm"][0].astype(float), n // 2, 20  # h: 1e-3 in s
        assert tp[i] == pytest.approx(40.5, abs=1e-4) and ds[i] == pytest.approx(6.2, abs=1e-5)
        assert tp.max() <= tp[i] + 1e-5  # (float32: the neighbours of the peak round to it)
        step = 1.0 / (n - 1)
        assert (ds[i + h] - ds[i - h]) / (2 * h * step) == pytest.approx(-8.0, rel=1e-3)
        curv = -(tp[i + h] - 2 * tp[i] + tp[i - h]) / (2 * (h * step) ** 2)
        assert curv == pytest.approx(64 / c**2, rel=2e-2)  # (float32 differences of 2e-4 nm)
        j = i - 2 * h  # s = 0.498: d* from the fold law (the window's (1 - y^2)^2 is 0.997 there)
        assert ds[j] - 6.2 == pytest.approx(c * math.sqrt(40.5 - tp[j]), rel=1e-2)
        grid = np.linspace(0, 1, n)
        far = np.abs(grid - 0.5) >= hw
        np.testing.assert_allclose(fly["tp_nm"][0][far], ref["flying"]["tp_nm"][0][far], atol=1e-4)
        if shape:
            y = (grid[~far] - 0.5) / hw
            w = (1 - y**2) ** 2
            law = 40.5 - 64 / c**2 * (grid[~far] - 0.5) ** 2
            np.testing.assert_allclose(fly["tp_nm"][0][~far], (1 - w) * ref["flying"]["tp_nm"][0][~far] + w * law,
                                       atol=2e-4)


class NamedFoldLaw(PinnedFoldLaw):
    """PinnedFoldLaw whose landmarks are named (as a trained head's are), with the law's second
    coefficient ``e`` (None: a model from before it, nine landmarks): its stable flying states
    near the onset then take d* from the fold law."""

    def __init__(self, c, e=None, more=None):
        super().__init__(c)
        self.e, self.more = e, more
        self.landmark_names = LANDMARKS[:9] if e is None else LANDMARKS[:10]
        if more is not None:  # a law of four terms (a_3, a_4 = more) within half the onset's TP
            self.landmark_names, self.fold_law = model_landmarks(4), {"band": 0.5, "terms": 4}

    def landmarks(self, d):
        b = super().landmarks(d)
        if self.e is None:
            return b
        one = torch.ones_like(b[..., :1])
        b = torch.cat([b, self.e * one], -1)
        if self.more is not None:  # (the start's attitude NaN: not pinned)
            b = torch.cat([b, math.nan * one, math.nan * one, math.nan * one, self.more[0] * one,
                           self.more[1] * one], -1)
        return b


@pytest.mark.parametrize("e, more", [(0.1, None), (None, None), (0.1, (-0.01, 2e-4))])
def test_the_stable_flying_state_near_the_onset_takes_d_star_from_the_fold_law(e, more):
    """Reference: the fold law in closed form, d* = 6.2 + c sqrt(TP_A - TP) + e (TP_A - TP)
    (+ a_3 (TP_A - TP)^1.5 + a_4 (TP_A - TP)^2, ``more``: a law of four terms, its band the
    model's own, 0.5)
    per member (PinnedFoldLaw's two members: onsets TP_A 40.6 and 40.4, d* 6.2 there, c, e).
    Within FOLD_LAW_BLEND[0] of the band (FOLD_LAW_BAND of the onset's TP; a model from
    before the second term: e = 0 within FOLD_LAW_BAND_ONE_TERM) below the onset the stable
    flying state's d* is the members' mean of the law, its std their spread; from there to
    FOLD_LAW_BLEND[1] of the band it is blended into the curve's (smoothstep weight, 1/2
    half-way); farther below, and on the unstable side of the fold, it is the curve's (the
    same model without landmark names, where the law is not applied)."""
    from surrogate.landmarks import FOLD_LAW_BAND, FOLD_LAW_BAND_ONE_TERM, fold_law_value
    from surrogate.predict import FOLD_LAW_BLEND

    c = 0.5
    meta = {"fixed_parameters": {}}
    law, plain = (Surrogate(m, BRANCH_INPUTS, DEFAULT_TARGETS, metadata=meta)
                  for m in (NamedFoldLaw(c, e, more), PinnedFoldLaw(c)))
    band = (0.5 if more else FOLD_LAW_BAND if e is not None else FOLD_LAW_BAND_ONE_TERM) * 40.5
    lo, hi = FOLD_LAW_BLEND
    tp = 40.5 - band * np.array([0.4 * lo, (lo + hi) / 2, 1.2 * hi])
    d = {"lube_nm": np.ones(3), "steepness": np.ones(3)}
    a, b = law.predict(d, tp), plain.predict(d, tp)
    fly = (a["branch"] == 0) & (a["s"] <= 0.5)
    assert fly.sum(1).tolist() == [1, 1, 1]
    got, curve = a["min_spacing_nm"][fly], b["min_spacing_nm"][fly]
    gap = np.array([40.6, 40.4])[:, None] - tp
    members = 6.2 + fold_law_value(gap, (c, e or 0.0, *(more or ())))
    exact = members.mean(0)
    assert got[0] == pytest.approx(exact[0], abs=1e-4)
    assert a["min_spacing_nm_std"][fly][0] == pytest.approx(members[:, 0].std(), abs=1e-5)
    assert got[1] == pytest.approx(0.5 * exact[1] + 0.5 * curve[1], abs=1e-4)
    assert got[2] == pytest.approx(curve[2], abs=1e-6)
    assert abs(curve[0] - exact[0]) > 1e-3  # (the law changes something there)
    other = ~fly & np.isfinite(a["min_spacing_nm"])  # the unstable side and the contact branch: the curve's
    np.testing.assert_allclose(a["min_spacing_nm"][other], b["min_spacing_nm"][other], atol=1e-6)
    st = law.stable_state(d, tp)
    np.testing.assert_allclose(st["min_spacing_nm"], got, atol=1e-6)
    # the curves a plot shows: the same law on the stable flying part, at the curve's own TP
    fly_c, ref_c = (m.branch_curves({"lube_nm": np.ones(1), "steepness": np.ones(1)}, n=401)["flying"]
                    for m in (law, plain))
    j = 200 - 8  # s = 0.48, near the fold: within the band
    gap_c = np.maximum(np.array([40.6, 40.4]) - fly_c["tp_nm"][0, j], 0.0)  # (clamped, as the law is)
    assert fly_c["min_spacing_nm"][0, j] == pytest.approx(
        (6.2 + fold_law_value(gap_c, (c, e or 0.0, *(more or ())))).mean(), abs=1e-4)
    assert fly_c["min_spacing_nm"][0, 300] == pytest.approx(ref_c["min_spacing_nm"][0, 300], abs=1e-6)  # unstable side


def test_a_landmark_table_fits_the_fold_law():
    """Reference: states placed on d* = 6 + 0.5 sqrt(30 - TP) + 0.1 (30 - TP) near an onset
    at TP 30, d* 6 (and farther ones, below the band, that must not count): the table's
    coefficients are c = 0.5 and e = 0.1; with three states in the band (too few to tell a
    fit from noise), none.  Its start attitude is the first flying state's."""
    from surrogate.landmarks import FOLD_LAW_BAND, landmark_table

    tp = np.array([0.0, 20.0, 26.0, 28.6, 29.5, 29.9])
    pts = {"design_id": np.zeros(6, int), "lube_nm": np.ones(6), "branch_kind": np.array(["flying"] * 6),
           "stable": np.ones(6, bool), "tp_nm": tp,
           "min_spacing_nm": 6 + 0.5 * np.sqrt(30 - tp) + 0.1 * (30 - tp) + (tp < 25) * 1.0,
           "branch_frac": tp / 60, "fh_transducer_nm": 9 - tp / 10, "pitch_urad": 50 + tp, "roll_urad": tp - 3}
    bounds = {"design_id": np.array([0]), "branch_kind": np.array(["flying"]), "stable_before": np.array([True]),
              "stable_after": np.array([False]), "tp_nm": np.array([30.0]), "min_spacing_nm": np.array([6.0])}
    assert (1 - FOLD_LAW_BAND) * 30 < 26.0 and (1 - FOLD_LAW_BAND) * 30 > 20.0
    t = landmark_table(pts, bounds, ["lube_nm"])
    assert t["onset_fold_coef"][0] == pytest.approx(0.5, rel=1e-9)
    assert t["onset_fold_lin"][0] == pytest.approx(0.1, rel=1e-9)
    assert (t["start_fh_transducer_nm"][0], t["start_pitch_urad"][0], t["start_roll_urad"][0]) == (9.0, 50.0, -3.0)
    few = {k: v[[0, 1, 3, 4, 5]] if isinstance(v, np.ndarray) and len(v) == 6 else v for k, v in pts.items()}
    t = landmark_table(few, bounds, ["lube_nm"])
    assert np.isnan(t["onset_fold_coef"][0]) and np.isnan(t["onset_fold_lin"][0])


def test_a_landmark_table_fits_a_fold_law_of_four_terms_over_the_whole_branch():
    """Reference: states placed exactly on d* = 6 + sum_k a_k (30 - TP)^(k/2), a = (0.5, 0.1,
    -0.01, 2e-4), from TP = 0 to just below an onset at TP 30, d* 6: with ``fold_law_terms=4``
    and ``fold_law_band=1`` the table recovers a (to rounding); with five states in the band (too
    few for four coefficients and a check), none; a band outside (0, 1], refused."""
    from surrogate.landmarks import FOLD_LAW_TERMS, fold_law_value, landmark_table

    a = (0.5, 0.1, -0.01, 2e-4)
    tp = np.array([0.0, 4.0, 9.0, 15.0, 21.0, 26.0, 29.0, 29.9])
    n = len(tp)
    pts = {"design_id": np.zeros(n, int), "lube_nm": np.ones(n), "branch_kind": np.array(["flying"] * n),
           "stable": np.ones(n, bool), "tp_nm": tp, "min_spacing_nm": 6 + fold_law_value(30 - tp, a),
           "branch_frac": tp / 60}
    bounds = {"design_id": np.array([0]), "branch_kind": np.array(["flying"]), "stable_before": np.array([True]),
              "stable_after": np.array([False]), "tp_nm": np.array([30.0]), "min_spacing_nm": np.array([6.0])}
    t = landmark_table(pts, bounds, ["lube_nm"], fold_law_band=1.0, fold_law_terms=4)
    np.testing.assert_allclose([t[k][0] for k in FOLD_LAW_TERMS], a, rtol=1e-6, atol=1e-12)
    two = landmark_table(pts, bounds, ["lube_nm"], fold_law_band=1.0)  # (two terms: a least-squares fit, no e of 0.1)
    assert np.isnan(two["onset_fold_3"][0]) and abs(two["onset_fold_lin"][0] - 0.1) > 1e-3
    few = {k: v[3:] if isinstance(v, np.ndarray) and len(v) == n else v for k, v in pts.items()}
    t = landmark_table(few, bounds, ["lube_nm"], fold_law_band=1.0, fold_law_terms=4)
    assert all(np.isnan(t[k][0]) for k in FOLD_LAW_TERMS)
    with pytest.raises(ValueError, match="fold_law_band"):
        landmark_table(pts, bounds, ["lube_nm"], fold_law_band=0.0)


def test_a_wide_fold_laws_coefficients_are_fitted_times_the_onsets_tp_and_back():
    """Reference: the transform's definition.  A law of more than two terms has its
    coefficients a_k in the fitted space as a_k TP_A^(k/2) (TP_A the same row's onset, whose
    own fitted value is its log); a two-term law and the other landmarks are as before; the
    model's head undoes it with its own TP_A (a baseline that is exactly the table: the
    identity round trip)."""
    import torch

    from surrogate.landmarks import fold_law_powers, landmark_transform, model_landmarks
    from surrogate.networks import _landmarks_physical

    names = model_landmarks(4)
    spec = {"band": 1.0, "terms": 4}
    p = fold_law_powers(names, spec)
    assert [p[names.index(n)] for n in ("onset_fold_coef", "onset_fold_lin", "onset_fold_3", "onset_fold_4")] == \
        [0.5, 1.0, 1.5, 2.0] and p.sum() == 5.0
    assert not fold_law_powers(model_landmarks(2), {"band": 0.15, "terms": 2}).any()
    rng = np.random.default_rng(1)
    v = rng.uniform(0.5, 3.0, (4, len(names)))
    v[:, 0] = [10.0, 20.0, 30.0, 40.0]
    z = landmark_transform(v, names, spec)
    np.testing.assert_allclose(z[:, 0], np.log(v[:, 0]))
    np.testing.assert_allclose(z[:, names.index("onset_fold_4")], v[:, names.index("onset_fold_4")] * v[:, 0] ** 2)
    np.testing.assert_allclose(z[:, 1], v[:, 1])
    np.testing.assert_allclose(landmark_transform(v[:, :13], model_landmarks(2), None), landmark_transform(v[:, :13]))

    class Head:  # a head whose output is the fitted values themselves
        landmark_names = names
        d_mean, d_std = torch.zeros(1), torch.ones(1)
        l_mean, l_std = torch.zeros(len(names)), torch.ones(len(names))
        landmark_log = torch.tensor([i in (0, 2) for i in range(len(names))])
        l_present = torch.ones(len(names), dtype=torch.bool)
        fold_power = torch.as_tensor(p, dtype=torch.float32)

    import surrogate.networks as nets

    keep = nets._landmark_head
    nets._landmark_head = lambda m, zn: torch.as_tensor(z, dtype=torch.float32)
    try:
        back = _landmarks_physical(Head(), torch.zeros(4, 1)).double().numpy()
    finally:
        nets._landmark_head = keep
    np.testing.assert_allclose(back, v, rtol=1e-5)


def test_branch_ends_are_continued_to_the_ends_of_the_tp_range():
    """A curve whose start misses the TP range's low end (here pinned at TP 0.6) still gives
    the flying state at TP = 0, just before s = 0 (the network continued: TP ~ 160 s + 0.6,
    so s ~ -0.6 / 160, d* ~ 9.5 - 8 s); likewise the contact top (TP 44.5) at TP = 45.
    Reference: PinnedEnds in closed form.  Outside the training TP range, or without one in
    the metadata, nothing is continued."""
    design = {"lube_nm": np.array([1.0]), "steepness": np.ones(1)}
    meta = {"fixed_parameters": {}, "tp_range": [0.0, 45.0]}
    sur = Surrogate(PinnedEnds(start_tp=0.6, top_tp=44.5), BRANCH_INPUTS, DEFAULT_TARGETS, metadata=meta)
    r = sur.stable_state(design, np.array([0.0]), refine=8)
    assert r["branch"][0] == 0 and r["s"][0] == pytest.approx(-0.6 / 160, rel=0.02)
    assert r["min_spacing_nm"][0] == pytest.approx(9.5 + 8 * 0.6 / 160, abs=2e-3)
    top = sur.predict(design, np.array([45.0]))
    assert top["n_states"][0] == 1 and top["branch"][0, 0] == 1 and 1.0 < top["s"][0, 0] < 1.1
    with pytest.warns(UserWarning, match="outside the surrogate's training domain"):
        assert sur.predict(design, np.array([45.5]))["n_states"].tolist() == [0]  # beyond the range: none
    with pytest.raises(ValueError, match="tp_nm must be finite and >= 0"):  # a heater's TP* is not negative
        sur.predict(design, np.array([-0.5]))
    bare = Surrogate(PinnedEnds(start_tp=0.6, top_tp=44.5), BRANCH_INPUTS, DEFAULT_TARGETS,
                     metadata={"fixed_parameters": {}})
    assert bare.stable_state(design, np.array([0.0, 45.0]))["branch"].tolist() == [-1, -1]


def test_the_two_states_beside_a_fold_keep_their_own_stability():
    """Reference: PinnedParabola (fold at s = 1/2, onset TP 40.5).  Just below the onset
    the flying branch has a stable state before the fold and an unstable one past it; with
    the fold a node of the inversion grid they lie in different segments, so the default
    (interpolating) inversion finds both, each with its own side's stability (without the
    node, 0.001 nm below the onset both fell in one segment and neither was found)."""
    sur = Surrogate(PinnedParabola(), BRANCH_INPUTS, DEFAULT_TARGETS, metadata={"fixed_parameters": {}})
    design = {"lube_nm": np.array([1.0]), "steepness": np.ones(1)}
    for tp in (40.499, 40.49, 40.45, 40.3):
        out = sur.predict(design, np.array([tp]))
        fly = out["branch"][0] == 0
        assert fly.sum() == 2, tp
        s, p = out["s"][0][fly], out["p_stable"][0][fly]
        assert s[0] < 0.5 < s[1] and p[0] > 0.5 > p[1], (tp, s, p)


def test_a_wiggle_of_the_curve_is_not_a_second_state():
    """Reference: hand-made roots.  Of two consecutive roots of one query with the same
    stability, the later is dropped when the curve between them stays within 0.1 nm of the
    query TP (g = TP - query at the nodes); not when it strays further, nor when the
    stabilities differ (the two sides of a fold)."""
    from surrogate.roots import wiggle_roots

    g = torch.tensor([[-1.0, 0.5, -0.02, 0.03, 1.0, 2.0]])
    qi, j = torch.tensor([0, 0, 0]), torch.tensor([0, 1, 2])
    assert wiggle_roots(qi, j, torch.tensor([0.9, 0.9, 0.9]), g).tolist() == [False, False, True]
    assert wiggle_roots(qi, j, torch.tensor([0.9, 0.9, 0.1]), g).tolist() == [False, False, False]
    g2 = torch.tensor([[-1.0, 0.5, -0.02, 0.03, 1.0, 2.0], [-1.0, -0.05, 0.04, -0.5, 1.0, 2.0]])
    qi2, j2 = torch.tensor([0, 1, 1, 1]), torch.tensor([2, 1, 2, 3])  # query 1: a wiggle, then a real excursion
    assert wiggle_roots(qi2, j2, torch.full((4,), 0.9), g2).tolist() == [False, False, True, False]


def test_unknown_or_missing_design_parameter_is_a_clear_error(parabola):
    """Reference: the surrogate's own list of design parameters."""
    with pytest.raises(ValueError, match="unknown design parameter"):
        parabola.predict({"lube_nm": [1.0], "steepness": [1.0], "speed": [3.0]}, tp_nm=[1.0])
    with pytest.raises(ValueError, match="missing design parameter"):
        parabola.predict({"lube_nm": [1.0]}, tp_nm=[1.0])


def test_train_py_fit_through_lightning_cli(tmp_path):
    """Reference: LightningCLI's contract -- `train.py fit --config` writes the resolved
    config.yaml (SaveConfigCallback) and a ModelCheckpoint checkpoint under default_root_dir."""
    cmd = [sys.executable, "train.py", "fit", "--config", "configs/default.yaml", "--trainer.max_epochs=2",
           "--trainer.check_val_every_n_epoch=1", "--trainer.enable_progress_bar=false",
           f"--trainer.default_root_dir={tmp_path}", "--data.max_designs=8", "--model.hidden=16"]
    run = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-3000:]
    configs = list(tmp_path.rglob("config.yaml"))
    ckpts = list(tmp_path.rglob("*.ckpt"))
    assert configs and ckpts, sorted(str(p) for p in tmp_path.rglob("*"))
    assert "max_designs: 8" in configs[0].read_text()
    m = load_checkpoint(ckpts[0])
    assert m.hparams.normalization is not None and m.hparams.hidden == 16


def _in_domain_model():
    return Surrogate(ParabolaEnsemble(), BRANCH_INPUTS, DEFAULT_TARGETS,
                     metadata={"fixed_parameters": {}, "tp_range": [0.0, 45.0],
                               "design_space": {"lube_nm": [0.5, 1.5], "steepness": [0.8, 1.25]}})


def test_non_finite_or_non_physical_queries_are_errors_naming_the_value():
    """Design parameters are positive physical quantities, TP* >= 0: anything else (NaN,
    inf, lube -1 -- which used to give a 'stable' state) is a ValueError naming the value."""
    sur = _in_domain_model()
    one = {"lube_nm": np.array([1.0]), "steepness": np.array([1.0])}
    for bad, match in ((np.nan, r"lube_nm must be finite and > 0, got nan"), (-1.0, r"lube_nm .* got -1.0"),
                       (np.inf, r"lube_nm .* got inf"), (0.0, r"lube_nm .* got 0.0")):
        for call in (lambda d: sur.predict(d, tp_nm=[10.0]), sur.boundaries, lambda d: sur.stable_state(d, [5.0]),
                     sur.branch_curves):
            with pytest.raises(ValueError, match=match):
                call({**one, "lube_nm": np.array([1.0, bad])})
    with pytest.raises(ValueError, match=r"tp_nm must be finite and >= 0, got -2.0"):
        sur.predict(one, tp_nm=[1.0, -2.0])
    with pytest.raises(ValueError, match=r"tp_nm .* got nan"):
        sur.predict(one, tp_nm=torch.tensor([float("nan")]))
    with pytest.raises(ValueError, match="steepness must be numbers"):
        sur.boundaries({**one, "steepness": ["steep"]})
    with pytest.raises(ValueError, match="do not broadcast"):
        sur.boundaries({"lube_nm": np.ones(3), "steepness": np.ones(2)})


def test_every_answer_says_whether_it_lies_in_the_training_domain():
    """Reference: the training design space in the metadata (lube 0.5..1.5, steepness
    0.8..1.25, TP 0..45): the flags per parameter, the warning naming the parameter and
    its range, and no warning inside (the range's ends are inside)."""
    import warnings

    from surrogate.predict import OutOfDomainWarning

    sur = _in_domain_model()
    inside = {"lube_nm": np.array([0.5, 1.5]), "steepness": np.array([0.8, 1.25])}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        b = sur.boundaries(inside)
        r = sur.predict(inside, tp_nm=np.array([0.0, 45.0]))
    assert b["in_domain"].tolist() == [True, True] and r["in_domain"].tolist() == [True, True]
    out = {"lube_nm": np.array([1.0, 5.0, 1.0]), "steepness": np.array([1.0, 1.0, 0.5])}
    with pytest.warns(OutOfDomainWarning, match=r"lube_nm outside \[0.5, 1.5\] for 1 of 3 \(e.g. 5\)"):
        b = sur.boundaries(out)
    assert b["in_domain"].tolist() == [True, False, False]
    assert b["in_domain_lube_nm"].tolist() == [True, False, True]
    assert b["in_domain_steepness"].tolist() == [True, True, False]
    with pytest.warns(OutOfDomainWarning, match=r"tp_nm outside \[0, 45\]"):
        r = sur.predict({"lube_nm": np.array([[1.0]]), "steepness": np.ones((1, 1))}, tp_nm=np.array([10.0, 50.0]))
    assert r["in_domain"].shape == (1, 2) and r["in_domain_tp_nm"].tolist() == [[True, False]]
    with pytest.warns(OutOfDomainWarning):
        st = sur.stable_state({k: torch.tensor(v) for k, v in out.items()}, tp_nm=torch.tensor([5.0]))
    assert isinstance(st["in_domain"], torch.Tensor) and st["in_domain"].tolist() == [True, False, False]
    with pytest.warns(OutOfDomainWarning):
        c = sur.branch_curves(out, n=8)
    assert c["in_domain"].tolist() == [True, False, False]
    assert sur.domain == {"lube_nm": (0.5, 1.5), "steepness": (0.8, 1.25), "tp_nm": (0.0, 45.0)}


def test_calibration_adds_the_shared_error_the_spread_misses(parabola):
    """Reference: closed form.  The parabola ensemble's members are d* +/- DELTA; against
    data whose d* lies BIAS above their mean, each member's held-out error is DELTA - BIAS or
    -DELTA - BIAS, so two std of the spread (DELTA) cover half of them.  The calibration's
    sigma is the smallest c with |r| <= 2 sqrt(DELTA^2 + c^2) for all of them:
    c = sqrt(((DELTA + BIAS) / 2)^2 - DELTA^2); TP, unbiased, gets c = 0 (its error is 0)."""
    from types import SimpleNamespace

    from surrogate.training import calibrate, coverage_2std

    bias = 0.3
    rng = np.random.default_rng(0)
    n = 400
    ids = np.repeat(np.arange(40), n // 40)
    lube, steep = 0.8 + 0.4 * rng.random(40)[ids], np.ones(n)
    br, s = rng.integers(0, 2, n), rng.random(n)
    x = torch.tensor(np.stack([lube, steep, br, s], 1), dtype=torch.float32)
    y, _ = parabola.model(x)
    truth = y.mean(0).numpy().astype(np.float64)
    cols = {"design_id": ids, "lube_nm": lube, "steepness": steep, "branch_contact": br, "branch_frac": s,
            **{t: truth[:, i] for i, t in enumerate(DEFAULT_TARGETS)}}
    cols["min_spacing_nm"] = cols["min_spacing_nm"] + bias
    dm = SimpleNamespace(hparams=SimpleNamespace(val_fraction=0.2, test_fraction=0.2, seed=0), columns=cols,
                         landmark_columns={"design_id": np.arange(40)})
    parabola.metadata["val_designs_by_member"] = [[], []]  # two members
    cal = calibrate(parabola, dm)
    assert cal["sigma"]["min_spacing_nm"] == pytest.approx(math.sqrt(((DELTA + bias) / 2) ** 2 - DELTA ** 2), rel=1e-5)
    assert cal["sigma"]["tp_nm"] == pytest.approx(0.0, abs=1e-6)
    before = parabola.evaluate_points(x[:, :2].numpy(), br, s)
    assert coverage_2std(before["min_spacing_nm"] - cols["min_spacing_nm"], before["min_spacing_nm_std"]) < 0.01
    parabola.metadata["calibration"] = cal
    after = parabola.evaluate_points(x[:, :2].numpy(), br, s)
    np.testing.assert_allclose(after["min_spacing_nm_std"], math.sqrt(DELTA ** 2 + cal["sigma"]["min_spacing_nm"] ** 2),
                               rtol=1e-5)
    np.testing.assert_allclose(after["tp_nm_std"], before["tp_nm_std"], atol=1e-6)
    assert coverage_2std(after["min_spacing_nm"] - cols["min_spacing_nm"], after["min_spacing_nm_std"]) == 1.0


def test_the_landmark_head_takes_logs_of_positive_parameters_and_a_skew_as_it_is():
    """A skew angle (signed) cannot be logged: the landmark head's design features are
    log(positive parameter) and the skew itself, for numpy and torch alike."""
    from surrogate.landmarks import design_features

    d = np.array([[1.0, -5.0, 2.0], [math.e, 0.0, 1.0]])
    want = np.array([[0.0, -5.0, math.log(2.0)], [1.0, 0.0, 0.0]])
    names = ["lube_nm", "skew_deg", "load_gf"]
    np.testing.assert_allclose(design_features(names, d), want, atol=1e-12)
    np.testing.assert_allclose(design_features(names, torch.tensor(d)).numpy(), want, atol=1e-12)


def test_the_fold_shape_is_the_one_that_gets_the_most_validation_states_right(monkeypatch):
    """Reference: hand-set scores.  choose_fold_shape takes the fewest states missed (not
    found) or of the wrong stability, then the lower d* error, then the earlier candidate;
    without a state near a fold the default (additive)."""
    from surrogate import training
    from surrogate.landmarks import DEFAULT_FOLD_SHAPE, FOLD_SHAPE_CANDIDATES

    def scores(rows):
        return lambda sur, dm: [{"shape": dict(sh), "states": n, "found": f, "stability_misses": w,
                                 "inverted_mae_min_spacing_nm": e}
                                for sh, (n, f, w, e) in zip(FOLD_SHAPE_CANDIDATES, rows)]

    cases = [  # (states, found, wrong stability, d* MAE) per candidate -> the index chosen
        ([(100, 90, 8, 0.03), (100, 88, 1, 0.05), (100, 89, 1, 0.02), (100, 90, 9, 0.01)], 2),  # femto-six-like
        ([(100, 99, 0, 0.017), (100, 99, 0, 0.032), (100, 99, 0, 0.025), (100, 99, 0, 0.016)], 3),  # a tie: d*
        ([(100, 99, 0, 0.02)] * 4, 0),  # all alike: the first
    ]
    for rows, want in cases:
        monkeypatch.setattr(training, "fold_shape_scores", scores(rows))
        got = training.choose_fold_shape(None, None)
        assert got["used"] == FOLD_SHAPE_CANDIDATES[want] and len(got["scores"]) == 4
    monkeypatch.setattr(training, "fold_shape_scores", scores([(0, 0, 0, math.nan)] * 4))
    assert training.choose_fold_shape(None, None)["used"] == DEFAULT_FOLD_SHAPE
