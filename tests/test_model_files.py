"""Model folders are loaded without running code from them (surrogate.store).

The attack: a file whose unpickling calls ``open(marker, "w")`` (any callable would do;
this one leaves a trace).  Each test first shows the payload is live -- plain
``torch.load(weights_only=False)`` / ``pickle.loads`` does create the marker -- then that
loading the model folder refuses the file, names it, and leaves no marker."""

import json
import os
import pickle
import shutil

import numpy as np
import pytest
import torch

from surrogate.data import BRANCH_INPUTS, DEFAULT_TARGETS
from surrogate.model import SurrogateMLP
from surrogate.predict import Surrogate
from surrogate.store import METADATA_FILE, ModelFileError, load_checkpoint

N_IN, N_T = len(BRANCH_INPUTS), len(DEFAULT_TARGETS)
IDENTITY = {"inputs": list(BRANCH_INPUTS), "targets": list(DEFAULT_TARGETS), "x_mean": [0.0] * N_IN,
            "x_std": [1.0] * N_IN, "y_mean": [0.0] * N_T, "y_std": [1.0] * N_T}
DESIGNS = {"lube_nm": np.array([0.9, 1.0, 1.1]), "steepness": np.array([1.0, 1.0, 1.2])}


class Payload:
    """Unpickling this object calls open(path, "w"), creating the marker file."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def _member(seed):
    torch.manual_seed(seed)
    return SurrogateMLP(normalization=IDENTITY, hidden=16, layers=2)


@pytest.fixture
def folder(tmp_path):
    sur = Surrogate.from_members([_member(0), _member(1)], {"fixed_parameters": {}})
    return sur.save(tmp_path / "model")


def test_saved_folder_is_arrays_and_json_and_round_trips(folder):
    """Reference: the saved surrogate's own predictions; the folder holds .npz weights (no
    pickle inside: numpy reads them with allow_pickle=False) and plain-JSON metadata."""
    meta = json.loads((folder / METADATA_FILE).read_text())
    assert meta["format_version"] == 2
    assert [m["weights"] for m in meta["members"]] == ["member_0.npz", "member_1.npz"]
    with np.load(folder / "member_0.npz", allow_pickle=False) as z:
        assert all(z[k].dtype != object for k in z.files)
    a = Surrogate.from_members([_member(0), _member(1)], {"fixed_parameters": {}})
    b = Surrogate.load(folder)
    np.testing.assert_array_equal(b.branch_curves(DESIGNS, n=16)["flying"]["tp_nm"],
                                  a.branch_curves(DESIGNS, n=16)["flying"]["tp_nm"])


def test_a_loaded_surrogate_is_plain_pytorch_and_saves_the_same_folder(folder, tmp_path):
    """Reference: the trained members' own folder.  Loading builds MemberNet members (no
    Lightning: a script that only predicts does not import it; checked in a fresh
    interpreter) with SurrogateMLP's hyperparameters and state-dict names, so saving the
    loaded surrogate again writes the same weights and hyperparameters."""
    import inspect
    import subprocess
    import sys

    from surrogate.networks import HPARAM_DEFAULTS, MemberNet

    sig = inspect.signature(SurrogateMLP.__init__).parameters
    assert {k: p.default for k, p in sig.items() if k != "self"} == HPARAM_DEFAULTS
    b = Surrogate.load(folder)
    assert all(type(m) is MemberNet for m in b.members)
    again = b.save(tmp_path / "again")
    first, second = (json.loads((f / METADATA_FILE).read_text()) for f in (folder, again))
    assert first["members"] == second["members"]
    for name in ("member_0.npz", "member_1.npz"):
        with np.load(folder / name) as za, np.load(again / name) as zb:
            assert sorted(za.files) == sorted(zb.files)
            for k in za.files:
                np.testing.assert_array_equal(za[k], zb[k])
    code = (f"import sys; from surrogate import Surrogate; s = Surrogate.load({str(folder)!r}); "
            "s.boundaries({'lube_nm': [1.0], 'steepness': [1.0]}); print('lightning' in sys.modules)")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.strip() == "False"


def test_a_pickled_weights_file_is_refused_and_never_run(folder, tmp_path):
    marker = tmp_path / "pwned"
    blob = pickle.dumps({"net.0.weight": Payload(marker)})
    pickle.loads(blob)
    assert marker.exists()  # the payload is live
    marker.unlink()
    (folder / "member_0.npz").write_bytes(blob)
    with pytest.raises(ModelFileError, match="member_0.npz"):
        Surrogate.load(folder)
    assert not marker.exists()
    # an .npz that carries a pickled object array inside
    with open(folder / "member_0.npz", "wb") as f:
        np.savez(f, **{"net.0.weight": np.array([Payload(marker)], dtype=object)})
    with pytest.raises(ModelFileError, match="member_0.npz"):
        Surrogate.load(folder)
    assert not marker.exists()


def test_a_format_1_checkpoint_with_a_payload_is_refused(folder, tmp_path):
    """Format 1 folders (torch files) are read weights-only: tensors and plain data load,
    a crafted object is refused."""
    marker = tmp_path / "pwned"
    m = _member(0)
    good = {"state_dict": m.state_dict(), "hyper_parameters": dict(m.hparams)}
    torch.save(good, folder / "member_0.ckpt")
    meta = json.loads((folder / METADATA_FILE).read_text())
    meta.update(format_version=1, members=["member_0.ckpt"])
    (folder / METADATA_FILE).write_text(json.dumps(meta))
    old = Surrogate.load(folder)  # a clean format-1 folder still loads
    np.testing.assert_array_equal(old.branch_curves(DESIGNS, n=8)["contact"]["tp_nm"],
                                  Surrogate.from_members([_member(0)], {}).branch_curves(DESIGNS, n=8)["contact"]
                                  ["tp_nm"])
    torch.save({**good, "hyper_parameters": {**good["hyper_parameters"], "hidden": Payload(marker)}},
               folder / "member_0.ckpt")
    torch.load(folder / "member_0.ckpt", weights_only=False)
    assert marker.exists()  # the payload is live
    marker.unlink()
    with pytest.raises(ModelFileError, match="member_0.ckpt.*weights-only"):
        Surrogate.load(folder)
    assert not marker.exists()


@pytest.mark.parametrize("name", ["ABSOLUTE", "../outside.npz", "sub/member_0.npz", "", ".", 7])
def test_member_names_must_stay_inside_the_folder(folder, tmp_path, name):
    outside = tmp_path / "outside.npz"
    shutil.copy(folder / "member_1.npz", outside)
    (folder / "sub").mkdir()
    shutil.copy(folder / "member_1.npz", folder / "sub" / "member_0.npz")
    meta = json.loads((folder / METADATA_FILE).read_text())
    meta["members"][0]["weights"] = str(outside) if name == "ABSOLUTE" else name
    (folder / METADATA_FILE).write_text(json.dumps(meta))
    with pytest.raises(ModelFileError, match="refused"):
        Surrogate.load(folder)


def test_a_link_out_of_the_folder_is_refused(folder, tmp_path):
    outside = tmp_path / "elsewhere.npz"
    shutil.move(folder / "member_0.npz", outside)
    os.symlink(outside, folder / "member_0.npz")
    with pytest.raises(ModelFileError, match="leads outside the model folder"):
        Surrogate.load(folder)


def test_damaged_or_mismatched_files_name_the_file(folder):
    meta = json.loads((folder / METADATA_FILE).read_text())
    bad = json.loads(json.dumps(meta))
    bad["members"][0]["hyper_parameters"]["hidden"] = 32  # weights of a 16-wide net
    (folder / METADATA_FILE).write_text(json.dumps(bad))
    with pytest.raises(ModelFileError, match="member_0.npz: does not match"):
        Surrogate.load(folder)
    bad["members"][0]["hyper_parameters"] = {**meta["members"][0]["hyper_parameters"], "evil": 1}
    (folder / METADATA_FILE).write_text(json.dumps(bad))
    with pytest.raises(ModelFileError, match="unknown hyperparameter.*evil"):
        Surrogate.load(folder)
    (folder / METADATA_FILE).write_text(json.dumps(meta))
    (folder / "member_1.npz").write_bytes((folder / "member_1.npz").read_bytes()[:100])  # truncated
    with pytest.raises(ModelFileError, match="member_1.npz"):
        Surrogate.load(folder)
    (folder / METADATA_FILE).write_text("{not json")
    with pytest.raises(ModelFileError, match="not a JSON file"):
        Surrogate.load(folder)


def test_training_loads_its_checkpoints_weights_only_and_from_its_run_folder(tmp_path):
    """The ensemble trainer's loader (a Lightning-style checkpoint named in a member's
    done.json) refuses a path outside the run folder and a crafted object inside."""
    from surrogate.training import _load_member_checkpoint

    m = _member(0)
    run = tmp_path / "run"
    run.mkdir()
    ckpt = run / "best.ckpt"
    torch.save({"state_dict": m.state_dict(), "hyper_parameters": dict(m.hparams), "epoch": 3}, ckpt)
    loaded = _load_member_checkpoint(run, ckpt)
    for k, v in m.state_dict().items():
        torch.testing.assert_close(loaded.state_dict()[k], v)
    with pytest.raises(ModelFileError, match="outside the run folder"):
        _load_member_checkpoint(tmp_path / "other", ckpt)
    marker = tmp_path / "pwned"
    torch.save({"state_dict": m.state_dict(), "hyper_parameters": dict(m.hparams), "loops": Payload(marker)}, ckpt)
    with pytest.raises(ModelFileError, match="best.ckpt"):
        load_checkpoint(ckpt)
    assert not marker.exists()


@pytest.mark.parametrize("bad, match", [({"mode": "cubic", "half_width": 0.03}, "mode must be one of"),
                                        ({"mode": "blend", "half_width": 0.5}, "half_width must be a number"),
                                        ({"mode": "blend", "half_width": "0.03"}, "half_width must be"),
                                        ({"mode": "blend"}, "fold_shape must be")])
def test_a_bad_fold_shape_is_refused_at_load(folder, bad, match):
    """A model whose ``fold_shape`` (surrogate.landmarks.pin_curves) is not one it knows is a
    ModelFileError naming the file and the value when it is loaded, not an error at the
    first prediction; a model saved without one gets the default (additive)."""
    from surrogate.landmarks import DEFAULT_FOLD_SHAPE

    assert Surrogate.load(folder).fold_shape == DEFAULT_FOLD_SHAPE
    meta = json.loads((folder / METADATA_FILE).read_text())
    meta["fold_shape"] = {"used": bad}
    (folder / METADATA_FILE).write_text(json.dumps(meta))
    with pytest.raises(ModelFileError, match=f"{METADATA_FILE}: .*{match}"):
        Surrogate.load(folder)
