"""Datasets: design spaces, sampling, generation, the Parquet format, resume after a kill,
recorded failures, and other executors (threads, a local Dask cluster)."""

import json
import os
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pyarrow.parquet as pq
import pytest

from physics import dataset as ds
from physics.dataset import DesignSpace, generate, read_dataset

TINY = {"name": "tiny", "parameters": {"tp_nm": [0.0, 25.0], "lube_nm": [0.8, 1.2], "steepness": 1.0},
        "samples": 2, "grid": {"nx": 41, "ny": 31}}


def test_design_space_validation(tmp_path):
    with pytest.raises(ValueError, match="unknown design parameter"):
        DesignSpace(name="x", parameters={"tp_nm": [0, 1], "lube": [1, 2]})
    with pytest.raises(ValueError, match="tp_nm must be a range"):
        DesignSpace(name="x", parameters={"tp_nm": 5.0})
    with pytest.raises(ValueError, match="lube_nm range must have min < max"):
        DesignSpace(name="x", parameters={"tp_nm": [0, 1], "lube_nm": [1.2, 0.8]})
    with pytest.raises(ValueError, match="sampler"):
        DesignSpace(name="x", parameters={"tp_nm": [0, 1]}, sampler="grid")
    f = tmp_path / "bad.yaml"
    f.write_text("parameters: {tp_nm: [0, 10]}\nsamplez: 4\n")
    with pytest.raises(ValueError, match=r"bad.yaml: unknown key\(s\) \['samplez'\]"):
        DesignSpace.load(f)


@pytest.mark.parametrize("sampler", ["sobol", "lhs"])
def test_sampling_covers_the_ranges(sampler):
    space = DesignSpace(name="s", parameters={"tp_nm": [0, 40], "lube_nm": [0.8, 1.2], "steepness": [0.8, 1.25],
                                              "load_gf": 2.5}, samples=64, sampler=sampler, seed=3)
    d = space.designs()
    assert len(d) == 64 and [x["design_id"] for x in d] == list(range(64))
    lube = np.array([x["lube_nm"] for x in d])
    assert lube.min() >= 0.8 and lube.max() <= 1.2 and lube.max() - lube.min() > 0.35
    assert all(x["load_gf"] == 2.5 for x in d)
    # space filling: every quarter of the range holds samples
    assert np.all(np.histogram(lube, bins=4, range=(0.8, 1.2))[0] >= 8)
    assert space.designs() == d  # seeded


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny")
    generate(DesignSpace(**TINY), out, workers=2, progress=False)
    return out


def test_generated_dataset_format(tiny_dataset):
    pts, bds, meta = read_dataset(tiny_dataset)
    assert meta["schema_version"] == ds.SCHEMA_VERSION
    assert meta["design_space"]["parameters"]["lube_nm"] == [0.8, 1.2]
    assert meta["slider"]["name"] == "femto-public" and meta["grid"] == {"nx": 41, "ny": 31}
    assert set(ds.PARAMETERS) <= set(pts) and set(ds.OUTPUT_COLUMNS) <= set(pts)
    assert set(pts["design_id"]) == {0, 1}
    ok = pts["converged"]
    assert ok.all()
    # both kinds of state are in the data, and the branches fold (multi-valued in TP)
    assert pts["stable"].any() and (~pts["stable"]).any()
    assert set(pts["branch_kind"]) >= {"flying", "contact_up"}
    for bid in set(pts["branch_id"]):
        sel = pts["branch_id"] == bid
        assert np.all(np.diff(pts["point_index"][sel]) == 1)
        assert np.all(np.diff(pts["arclength_nm"][sel]) > 0)
    assert len(bds["tp_nm"]) >= 2 and set(bds["kind"]) <= {"fold", "eigenvalue crossing"}
    # readable by plain pyarrow, without the solver
    assert pq.read_table(tiny_dataset / "points.parquet").num_rows == len(pts["tp_nm"])


def test_other_executor_gives_the_same_records(tiny_dataset, tmp_path):
    """Any concurrent.futures Executor works (threads here): same records as the pool."""
    with ThreadPoolExecutor(2) as ex:
        generate(DesignSpace(**TINY), tmp_path, executor=ex, progress=False)
    a, _, _ = read_dataset(tiny_dataset)
    b, _, _ = read_dataset(tmp_path)
    order_a = np.lexsort((a["point_index"], a["branch_id"]))
    order_b = np.lexsort((b["point_index"], b["branch_id"]))
    np.testing.assert_allclose(a["min_spacing_nm"][order_a], b["min_spacing_nm"][order_b], rtol=1e-10)


def test_dask_local_cluster(tmp_path):
    distributed = pytest.importorskip("distributed")
    space = DesignSpace(**{**TINY, "samples": 1, "parameters": {"tp_nm": [0.0, 10.0], "lube_nm": 1.0}})
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cl:
        with distributed.Client(cl) as client:
            generate(space, tmp_path, executor=client.get_executor(), progress=False)
    pts, _, _ = read_dataset(tmp_path)
    assert pts["converged"].all() and len(pts["tp_nm"]) > 3


def test_failures_are_recorded_not_dropped(monkeypatch):
    def boom(*a, **k):
        raise RuntimeError("solver exploded")

    monkeypatch.setattr("physics.continuation.trace_branches", boom)
    rec = ds.trace_design(DesignSpace(**TINY).to_dict(), {"design_id": 7, "lube_nm": 1.0})
    (row,) = rec["points"]
    assert not row["converged"] and "solver exploded" in row["message"] and row["design_id"] == 7


def test_killed_run_resumes_without_recomputing(tmp_path):
    """Kill the generator after its first finished design; the same command then finishes
    the rest and leaves the finished design's file untouched."""
    space = {**TINY, "samples": 2}
    spec = tmp_path / "space.json"
    spec.write_text(json.dumps(space))
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "physics", "dataset", str(spec), "--out", str(out), "--workers", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    parts = out / "parts"
    t0 = time.time()
    while time.time() - t0 < 240 and not list(parts.glob("points-*.parquet")):
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    done = sorted(parts.glob("points-*.parquet"))
    assert len(done) == 1 and not (out / "points.parquet").exists()
    stamps = {p.name: p.stat().st_mtime_ns for p in done}
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    for p in done:
        assert p.stat().st_mtime_ns == stamps[p.name]
    pts, _, _ = read_dataset(out)
    assert set(pts["design_id"]) == {0, 1}
