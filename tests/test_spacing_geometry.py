"""d* from the attitude through the slider's surface (surrogate.geometry).

Reference: the solver's own d* -- the minimum of the spacing over the nodes of the dataset's
grid and the interface quadrature's sub-cells (physics.equilibrium.build_equilibrium) --
stored with every state of the shipped six-parameter dataset (a skewed disk: the slider
rolls, and at low TP the minimum sits at a trailing-edge corner, not at the protrusion)."""

import json

import numpy as np
import pytest
import torch

from surrogate.data import BRANCH_INPUTS, DEFAULT_TARGETS, load_columns
from surrogate.geometry import SpacingGeometry
from surrogate.model import SurrogateMLP
from surrogate.predict import GEOMETRY_FILE, Surrogate
from surrogate.store import METADATA_FILE, ModelFileError

STATES = ("tp_nm", "min_spacing_nm", "fh_transducer_nm", "pitch_urad", "roll_urad", "steepness")


@pytest.fixture(scope="module")
def six():
    pts, _, meta = load_columns("datasets/femto-six")
    geo = SpacingGeometry.build(meta["design_space"], {k: pts[k] for k in STATES})  # (as training builds it)
    return geo, pts


def test_the_surface_minimum_at_the_datas_attitude_is_the_datas_d_star(six):
    """Every state of femto-six (35,184; the candidates were chosen at 8,000 of them, 4,000
    nearby attitudes and the refinement's): d* from its TP, fh, pitch, roll and steepness equals the solver's to
    the shape table's 1e-3 nm (float32), including the states whose minimum is off the
    protrusion (d* more than 0.5 nm below the transducer's spacing: the kink)."""
    geo, pts = six
    d = geo.min_spacing_np(pts["steepness"], pts["tp_nm"], pts["fh_transducer_nm"], pts["pitch_urad"],
                           pts["roll_urad"])
    err = np.abs(d - pts["min_spacing_nm"])
    assert err.max() < 2e-3, (err.max(), int(np.argmax(err)))
    off = pts["min_spacing_nm"] < pts["fh_transducer_nm"] - 0.5
    assert off.sum() > 500 and err[off].max() < 2e-3
    # the build's own checks, and its cost: a small fraction of the surface samples kept
    assert geo.info["check"]["training_states_max_abs_error_nm"] < 2e-3
    assert geo.info["check"]["nearby_attitudes_max_miss_nm"] < 0.02
    assert geo.info["points"] < 0.05 * geo.info["surface_samples"]
    assert geo.scale_parameter == "steepness" and len(geo.scales) >= 9


def _surrogate(geo):
    n_in, n_t = len(BRANCH_INPUTS), len(DEFAULT_TARGETS)
    norm = {"inputs": list(BRANCH_INPUTS), "targets": list(DEFAULT_TARGETS), "x_mean": [0.0] * n_in,
            "x_std": [1.0] * n_in, "y_mean": [10.0, 5.0, 6.0, 50.0, 0.0], "y_std": [5.0, 1.0, 1.0, 5.0, 3.0][:n_t]}
    torch.manual_seed(0)
    sur = Surrogate.from_members([SurrogateMLP(normalization=norm, hidden=16, layers=2)], {"fixed_parameters": {}})
    sur.geometry = geo
    return sur


def test_a_surrogate_with_a_geometry_predicts_d_star_from_its_attitude_and_saves_it(six, tmp_path):
    """Reference: the geometry applied to the member's own TP, fh, pitch and roll, at branch
    positions outside every pin's support (flying s = 0.25: the start pin ends at 0.1, the
    onset's starts at 0.35), where d* is nothing else; and the network's d* differs there.
    Past the fold (s >= 0.62) and on the contact branch d* is the network's own.
    Saved and loaded, the geometry comes back (arrays file inside the folder) with the same
    predictions; a geometry file named outside the folder is refused."""
    geo, _ = six
    sur = _surrogate(geo)
    designs = np.array([[1.0, 0.85], [0.9, 1.2]])
    out = sur.evaluate_points(designs, np.zeros(2, int), np.full(2, 0.25))
    want = geo.min_spacing_np(designs[:, 1], out["tp_nm"], out["fh_transducer_nm"], out["pitch_urad"],
                              out["roll_urad"])
    np.testing.assert_allclose(out["min_spacing_nm"], want, atol=1e-5)
    # past the fold (beyond the blend) and on the contact branch d* stays the network's
    far = {"branch": np.array([0, 0, 1, 1]), "s": np.array([0.8, 0.9, 0.2, 0.7])}
    with_geo = sur.evaluate_points(np.repeat(designs, 2, 0), far["branch"], far["s"])
    sur.geometry = None
    plain = sur.evaluate_points(designs, np.zeros(2, int), np.full(2, 0.25))
    assert np.all(np.abs(plain["min_spacing_nm"] - want) > 1e-3)
    without = sur.evaluate_points(np.repeat(designs, 2, 0), far["branch"], far["s"])
    np.testing.assert_array_equal(with_geo["min_spacing_nm"], without["min_spacing_nm"])
    sur.geometry = geo
    folder = sur.save(tmp_path / "model")
    assert (folder / GEOMETRY_FILE).is_file()
    back = Surrogate.load(folder)
    assert back.geometry is not None and back.geometry.info == geo.info
    again = back.evaluate_points(designs, np.zeros(2, int), np.full(2, 0.25))
    np.testing.assert_allclose(again["min_spacing_nm"], out["min_spacing_nm"], atol=1e-6)
    meta = json.loads((folder / METADATA_FILE).read_text())
    meta["spacing_geometry"]["file"] = "../outside.npz"
    (folder / METADATA_FILE).write_text(json.dumps(meta))
    with pytest.raises(ModelFileError, match="spacing geometry file '../outside.npz' refused"):
        Surrogate.load(folder)


def test_the_even_tp_reference_keeps_the_kink_where_d_star_changes_place(six):
    """Reference: the solver at TP = 2 nm.  femto-six's design 39 flies with its minimum at a
    trailing-edge corner of the rolled slider up to TP ~2.1 nm and at the protrusion above;
    its trace has states at TP 1.63 and 2.81 nm only, so d* interpolated linearly between
    them (6.88 nm) misses the peak between, while the attitude interpolated and d* taken as
    the surface minimum there (the held-out metric's reference,
    :func:`surrogate.training.interpolated_min_spacing`) is the solver's to 0.005 nm."""
    from physics.dataset import DesignSpace, design_case
    from physics.equilibrium import solve_case
    from surrogate.data import load_columns
    from surrogate.training import interpolated_min_spacing

    geo, pts = six
    meta = load_columns("datasets/femto-six")[2]
    k = np.flatnonzero((pts["design_id"] == 39) & (pts["branch_kind"] == "flying") & pts["stable"].astype(bool))
    k = k[np.argsort(pts["tp_nm"][k])]
    tp = pts["tp_nm"][k]
    assert np.any((tp > 1.5) & (tp < 1.7)) and not np.any((tp > 1.7) & (tp < 2.7))  # the gap straddling the kink
    design = {c: float(pts[c][k[0]]) for c in ("lube_nm", "steepness", "sigma_nm", "adhesion_energy_j_m2",
                                                "load_gf", "radius_mm", "skew_deg", "rpm")}
    eq = solve_case(design_case(DesignSpace(**meta["design_space"]), design), 2.0)
    assert eq.converged
    q = np.array([2.0])
    linear = interpolated_min_spacing(q, tp, pts["min_spacing_nm"][k])[0]
    attitude = interpolated_min_spacing(q, tp, pts["min_spacing_nm"][k], (
        geo, pts["steepness"][k[0]], *(pts[c][k] for c in ("fh_transducer_nm", "pitch_urad", "roll_urad"))))[0]
    assert abs(attitude - eq.min_spacing_nm) < 0.005
    assert eq.min_spacing_nm - linear > 0.15
