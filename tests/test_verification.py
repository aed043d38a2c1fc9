"""Physics verification of predicted boundaries (surrogate.verify).

Reference: the shipped dataset's full traces (``physics.trace_branches`` over the whole
TP range, every branch) of the same designs on the same grid.  The verification traces
only near the predictions, from wherever they are, so it must land on the same
boundaries to the solver's precision (0.01 nm in TP) and cost far fewer equilibria."""

import numpy as np
import pytest

from physics.dataset import read_dataset
from surrogate import verify

DATASET = "datasets/femto-small"
PTS, BDS, META = read_dataset(DATASET)


def reference(design_id):
    def one(kind):
        r = np.flatnonzero((BDS["design_id"] == design_id) & (BDS["branch_kind"] == kind))[0]
        return BDS["tp_nm"][r], BDS["min_spacing_nm"][r]

    row = np.flatnonzero(PTS["design_id"] == design_id)[0]
    return {"lube_nm": PTS["lube_nm"][row], "steepness": PTS["steepness"][row]}, one("flying"), one("contact_down")


class FakeSurrogate:
    """Stands in for a trained surrogate: boundaries given per design (the dataset's,
    shifted by ``offsets``), with a stated std."""

    design_parameters = ("lube_nm", "steepness")

    def __init__(self, ids, offsets, std=0.05):
        self.refs = [reference(i) for i in ids]
        self.offsets, self.std = offsets, std
        self.metadata = {"solver_space": META["design_space"]}

    def boundaries(self, designs, tp_range=(0.0, 45.0)):
        out = {}
        for which, k in (("onset", 1), ("end", 2)):
            out[f"{which}_tp_nm"] = np.array([r[k][0] + o for r, o in zip(self.refs, self.offsets)])
            out[f"{which}_min_spacing_nm"] = np.array([r[k][1] for r in self.refs])
            out[f"{which}_tp_nm_std"] = np.full(len(self.refs), self.std)
            out[f"{which}_min_spacing_nm_std"] = np.full(len(self.refs), 0.01)
        return out


@pytest.fixture(scope="module")
def verified(tmp_path_factory):
    # two neighbours (0.13 apart in the unit square of the design space, onsets 1.5 nm
    # apart), one after the other: the second starts from the first's solver states
    ids = [2, 22]
    fake = FakeSurrogate(ids, offsets=[0.0, 0.8])  # design 22's prediction is 0.8 nm too high
    designs = {k: np.array([reference(i)[0][k] for i in ids]) for k in ("lube_nm", "steepness")}
    out = tmp_path_factory.mktemp("verify")
    return ids, fake, designs, out, verify(fake, designs, workers=1, progress=False, out_dir=out)


def test_verified_boundaries_are_the_full_traces_to_solver_precision(verified):
    ids, _, _, _, ver = verified
    t = ver.table()
    for j, i in enumerate(ids):
        _, (on_tp, on_ds), (end_tp, end_ds) = reference(i)
        assert t["onset_tp_nm"][j] == pytest.approx(on_tp, abs=0.01)
        assert t["onset_min_spacing_nm"][j] == pytest.approx(on_ds, abs=0.01)
        assert t["end_tp_nm"][j] == pytest.approx(end_tp, abs=0.01)
        assert t["onset_kind"][j] == "fold" and t["end_kind"][j] == "eigenvalue crossing"
    np.testing.assert_allclose(t["onset_tp_error_nm"], [0.0, 0.8], atol=0.01)


def test_wrong_prediction_is_flagged_and_the_cost_is_a_fraction_of_a_full_trace(verified):
    ids, _, _, _, ver = verified
    t = ver.table()
    assert t["flagged"].tolist() == [False, True] and "onset: off by +0.80" in t["reason"][1]
    assert t["onset_wrong_from_nm"][1] == pytest.approx(t["onset_tp_nm"][1])
    assert t["onset_wrong_to_nm"][1] == pytest.approx(t["predicted_onset_tp_nm"][1])
    full = [int((PTS["design_id"] == i).sum()) for i in ids]
    assert np.all(t["solver_equilibria"] < 0.5 * np.array(full)), (t["solver_equilibria"], full)
    # the second design: its fold and end solved for from the first's states (no chained
    # solves), at half the first's cost or less
    msgs = ver.rows[1]["messages"]
    assert any("fold solved for directly from design 0's" in m for m in msgs), msgs
    assert any("branch point (symmetric) solved for directly from design 0's" in m for m in msgs), msgs
    assert t["solver_equilibria"][1] <= 0.5 * t["solver_equilibria"][0], t["solver_equilibria"]
    assert ver.summary["flagged"] == 1 and ver.summary["solver_seconds"] > 0


def test_rerun_reuses_the_stored_designs(verified):
    _, fake, designs, out, ver = verified
    again = verify(fake, designs, progress=False, out_dir=out)
    np.testing.assert_array_equal(again.table()["onset_tp_nm"], ver.table()["onset_tp_nm"])
    assert len(list(out.glob("verify-*.json"))) == 2


def test_bad_design_is_a_clear_error():
    fake = FakeSurrogate([2], [0.0])
    with pytest.raises(ValueError, match="steepness must be finite and > 0"):
        verify(fake, {"lube_nm": [1.0], "steepness": [-1.0]}, progress=False)
    with pytest.raises(ValueError, match="missing design parameter"):
        verify(fake, {"lube_nm": [1.0]}, progress=False)


def test_far_off_guesses_still_give_the_solver_boundaries():
    """Reference: the dataset's full trace of design 2.  Guesses far past the boundaries
    (onset 50 nm: beyond the range; end -3 nm: below it) make the chained starts stop
    where the branch ends and the trace begin there; the boundaries are the same."""
    from surrogate.verification import verify_design

    design, (on_tp, _), (end_tp, _) = reference(2)
    rec = verify_design(META["design_space"], {"design_id": 2, **design}, 50.0, -3.0, 0.0)
    assert rec["onset"]["tp_nm"] == pytest.approx(on_tp, abs=0.01)
    assert rec["end"]["tp_nm"] == pytest.approx(end_tp, abs=0.01)
    assert any("chained start stopped" in m for m in rec["messages"])


def test_solver_failure_is_flagged_not_reported_as_no_boundary(tmp_path):
    """Reference: a design space naming a slider that does not exist -- every solve fails;
    the row must say so (not "the solver finds none") and nothing is cached."""
    fake = FakeSurrogate([2], [0.0])
    space = {**META["design_space"], "slider": "no-such-slider"}
    design = {k: np.array([reference(2)[0][k]]) for k in ("lube_nm", "steepness")}
    ver = verify(fake, design, space=space, workers=1, progress=False, out_dir=tmp_path)
    row = ver.rows[0]
    assert row["solver_failed"] and row["flagged"] and row["reason"].startswith("solver failed")
    assert "finds none" not in row["reason"] and not list(tmp_path.glob("verify-*.json"))


class AttitudeFake(FakeSurrogate):
    """FakeSurrogate that also predicts states: at a query TP, the dataset's stable flying
    and stable contact states of the design (interpolated in TP along its traced branches),
    their fh, pitch and roll off by ``att_error`` (nm, urad, urad): a surrogate's attitude."""

    targets = ("tp_nm", "min_spacing_nm", "fh_transducer_nm", "pitch_urad", "roll_urad")

    def __init__(self, ids, offsets, att_error=(0.05, 0.3, 0.1)):
        super().__init__(ids, offsets)
        self.ids, self.att_error = ids, att_error

    def predict(self, designs, tp_nm):
        q = len(tp_nm)
        out = {"branch": np.tile([0, 1], (q, 1)), "stable": np.ones((q, 2), bool), "s": np.tile([0.2, 0.8], (q, 1))}
        for t in ("fh_transducer_nm", "pitch_urad", "roll_urad"):
            out[t] = np.full((q, 2), np.nan)
        for k in range(q):
            d = int(np.argmin([abs(r[0]["lube_nm"] - designs["lube_nm"][k])
                               + abs(r[0]["steepness"] - designs["steepness"][k]) for r in self.refs]))
            for slot, kinds in enumerate((["flying"], ["contact_down", "contact_up"])):
                m = (PTS["design_id"] == self.ids[d]) & np.isin(PTS["branch_kind"], kinds) & (PTS["stable"] > 0.5)
                o = np.argsort(PTS["tp_nm"][m])
                for t, e in zip(("fh_transducer_nm", "pitch_urad", "roll_urad"), self.att_error):
                    out[t][k, slot] = np.interp(tp_nm[k], PTS["tp_nm"][m][o], PTS[t][m][o]) + e
        return out


def test_verification_starts_from_the_surrogates_attitudes_at_a_fraction_of_the_carried_cost(verified):
    """Reference: the same design (2) verified without attitudes (the module's fixture: its
    state carried from TP = 0 in 5 nm steps and from the jump past the onset down the contact
    branch).  Started instead from predicted attitudes off by 0.05 nm, 0.3 and 0.1 urad, the
    solver lands on the same stable states near the guesses, solves the same fold and end for
    (to 1e-6 nm), with a third fewer solves; an attitude far off (fh 20 nm high) falls back
    to the carried state, with a message, and the same boundaries."""
    ids, _, _, _, ver = verified
    design = {k: np.array([reference(2)[0][k]]) for k in ("lube_nm", "steepness")}
    seeded = verify(AttitudeFake([2], [0.0]), design, workers=1, progress=False)
    far = verify(AttitudeFake([2], [0.0], att_error=(20.0, 0.0, 0.0)), design, workers=1, progress=False)
    carried = ver.table()
    for v in (seeded, far):
        t = v.table()
        assert t["onset_tp_nm"][0] == pytest.approx(carried["onset_tp_nm"][0], abs=1e-6)
        assert t["end_tp_nm"][0] == pytest.approx(carried["end_tp_nm"][0], abs=1e-6)
    msgs = " ".join(seeded.rows[0]["messages"])
    assert "flying: started from the guessed attitude" in msgs and "contact: started from the guessed attitude" in msgs
    assert seeded.table()["solver_equilibria"][0] <= 0.7 * carried["solver_equilibria"][0], (
        seeded.table()["solver_equilibria"], carried["solver_equilibria"])
    assert "gave no stable state of the branch" in " ".join(far.rows[0]["messages"])
