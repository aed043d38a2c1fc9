"""Fault tests of dataset generation beyond ``kill -9``: a worker that dies mid-design, a
full disk, corrupted or swapped parts, a corrupted merged table, a second writer, and a
parent killed by SIGKILL.  In every case nothing finished is lost and nothing wrong is
merged.  The bookkeeping tests trace with a cheap stand-in (``fake_trace``, same record
format); ``test_corrupted_parts_are_recomputed`` runs the real solver."""

import errno
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from physics import dataset as ds
from physics import files
from physics.dataset import DatasetError, DatasetLockedError, DesignSpace, GenerationError, generate, read_dataset

SPACE = {"name": "faults", "parameters": {"tp_nm": [0.0, 6.0], "lube_nm": [0.8, 1.2], "steepness": 1.0},
         "samples": 3, "grid": {"nx": 25, "ny": 21}}
CRASH: set = set()  # design ids whose worker dies (read in the forked worker)
SLEEP = 0.0  # seconds each fake design takes
FAKE_ROWS = 4


def fake_trace(space_dict, design):
    """A cheap stand-in for ``trace_design``: the same record format, made-up outputs."""
    space = DesignSpace(**space_dict)
    i = int(design["design_id"])
    if i in CRASH:
        os._exit(3)  # the worker dies mid-design
    time.sleep(SLEEP)
    base = {"design_id": i, **ds.full_inputs(space, design)}
    points = []
    for k in range(FAKE_ROWS):
        row = {**base, "tp_nm": float(k), "branch_id": 8 * i, "branch_kind": "flying", "point_index": k,
               "arclength_nm": float(k), "message": "", **{c: float(i + k) for c in ds.OUTPUT_COLUMNS}}
        row.update(stable=k < 2, converged=True, newton_iterations=3)
        points.append(row)
    bounds = [{**base, "branch_id": 8 * i, "branch_kind": "flying", "tp_nm": 1.5, "min_spacing_nm": 2.0,
               "kind": "fold", "point_index": 1, "stable_before": True, "stable_after": False}]
    return {"points": points, "boundaries": bounds, "seconds": SLEEP, "worker_peak_mb": 0.0}


@pytest.fixture
def fake(monkeypatch):
    monkeypatch.setattr(ds, "trace_design", fake_trace)


def space(**kw) -> DesignSpace:
    return DesignSpace(**{**SPACE, **kw})


def stamps(out: Path) -> dict:
    return {p.name: p.stat().st_mtime_ns for p in sorted((out / "parts").glob("*.parquet"))}


def temps(out: Path) -> list:
    return [p.name for folder in (out, out / "parts") for p in folder.iterdir() if ".tmp" in p.name]


def check_complete(out: Path, sp: DesignSpace, rows: int | None = FAKE_ROWS) -> dict:
    """The merged tables hold every design once, with the design's own parameters."""
    pts, bds, meta = read_dataset(out)
    designs = sp.designs()
    ids, counts = np.unique(pts["design_id"], return_counts=True)
    assert ids.tolist() == [d["design_id"] for d in designs]
    if rows is not None:
        assert counts.tolist() == [rows] * len(designs)
    for d in designs:
        sel = pts["design_id"] == d["design_id"]
        np.testing.assert_allclose(pts["lube_nm"][sel], d["lube_nm"], rtol=1e-12)
    assert set(bds["design_id"]) <= set(ids.tolist())
    return pts


@pytest.mark.parametrize("workers", [1, 2])
def test_worker_dying_mid_design_loses_nothing_finished(tmp_path, fake, monkeypatch, workers):
    """Design 1's worker exits mid-design: designs 0 and 2 (with 2 workers design 0 is in
    flight beside it, and is rerun alone to tell it from the culprit) are stored, design 1
    is reported and nothing is merged; the rerun traces design 1 alone."""
    monkeypatch.setattr(sys.modules[__name__], "CRASH", {1})
    monkeypatch.setattr(sys.modules[__name__], "SLEEP", 0.5)  # design 0 is in flight when 1 dies
    sp = space()
    with pytest.raises(GenerationError, match=r"1 of 3 designs failed: 1 \(not stored: WorkerDied: .*exit code 3") \
            as err:
        generate(sp, tmp_path, workers=workers, progress=False)
    assert set(err.value.failed) == {1} and not err.value.complete
    before = stamps(tmp_path)
    assert sorted(before) == ["boundaries-000000.parquet", "boundaries-000002.parquet", "points-000000.parquet",
                              "points-000002.parquet"]
    assert not (tmp_path / "points.parquet").exists() and not temps(tmp_path)
    monkeypatch.setattr(sys.modules[__name__], "CRASH", set())
    generate(sp, tmp_path, workers=2, progress=False)
    after = stamps(tmp_path)
    assert all(after[k] == v for k, v in before.items()) and "points-000001.parquet" in after
    check_complete(tmp_path, sp)


def test_disk_full_write_publishes_nothing_partial(tmp_path, fake, monkeypatch):
    """Writing design 1's points part fails with ENOSPC after some bytes reached the disk:
    the run reports it, no partial (or orphaned) file of design 1 is left, the finished
    parts are intact, and the resumed run completes."""
    real = pq.write_table

    def full_disk(table, where, *a, **k):
        if "points-000001" in Path(where).name:
            Path(where).write_bytes(b"PAR1" + b"\0" * 64)  # part of the file got out
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(where))
        return real(table, where, *a, **k)

    monkeypatch.setattr(pq, "write_table", full_disk)
    sp = space()
    with pytest.raises(GenerationError, match=r"1 \(not stored: its part could not be written: OSError: .*No space") \
            as err:
        generate(sp, tmp_path, workers=2, progress=False)
    assert set(err.value.failed) == {1}
    before = stamps(tmp_path)
    assert sorted(before) == ["boundaries-000000.parquet", "boundaries-000002.parquet", "points-000000.parquet",
                              "points-000002.parquet"]
    for name in before:
        pq.read_table(tmp_path / "parts" / name)  # intact
    assert not temps(tmp_path) and not (tmp_path / "points.parquet").exists()
    monkeypatch.setattr(pq, "write_table", real)
    generate(sp, tmp_path, workers=2, progress=False)
    assert all(stamps(tmp_path)[k] == v for k, v in before.items())
    check_complete(tmp_path, sp)


def test_disk_full_while_merging_keeps_the_parts(tmp_path, fake, monkeypatch):
    real = pq.write_table

    def full_disk(table, where, *a, **k):
        if Path(where).name.startswith(".points.") and Path(where).parent == tmp_path:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(where))
        return real(table, where, *a, **k)

    monkeypatch.setattr(pq, "write_table", full_disk)
    sp = space()
    with pytest.raises(DatasetError, match="merged tables could not be written.*No space left"):
        generate(sp, tmp_path, workers=2, progress=False)
    assert not (tmp_path / "points.parquet").exists() and not temps(tmp_path)
    before = stamps(tmp_path)
    assert len(before) == 6
    monkeypatch.setattr(pq, "write_table", real)
    generate(sp, tmp_path, workers=2, progress=False)
    assert stamps(tmp_path) == before  # nothing traced again
    check_complete(tmp_path, sp)


def test_temporary_names_are_unique_per_writer(tmp_path):
    """Two writers of one file never share a temporary file: each publishes its own bytes,
    and one that fails removes only its own."""
    target = tmp_path / "points.parquet"
    with files.atomic_target(target) as a, files.atomic_target(target) as b:
        assert a != b and a.parent == b.parent == tmp_path and str(os.getpid()) in a.name
        assert files.TEMP_NAME.match(a.name) and files.TEMP_NAME.match(b.name)
        a.write_bytes(b"A")
        with pytest.raises(OSError):
            with files.atomic_target(target) as c:
                c.write_bytes(b"C")
                raise OSError(errno.ENOSPC, "No space left on device")
        b.write_bytes(b"B")
    assert target.read_bytes() == b"A"  # b published first (inner block), then a
    assert sorted(p.name for p in tmp_path.iterdir()) == ["points.parquet"]
    stale = tmp_path / f".points.{os.getpid() + 1}.{'0' * 32}.tmp.parquet"
    stale.write_bytes(b"half")  # a dead writer's
    assert files.remove_stale_temps(tmp_path) == [stale] and target.exists()


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _corrupt(kind: str, parts: Path) -> str:
    """Damage design 1's parts; returns the warning expected on resume."""
    p1, b1 = parts / "points-000001.parquet", parts / "boundaries-000001.parquet"
    if kind == "truncated":
        _truncate(p1)
        return r"points-000001.parquet: not readable Parquet"
    if kind == "garbage":
        p1.write_bytes(os.urandom(3000))
        return r"points-000001.parquet: not readable Parquet"
    if kind == "another design's part":
        shutil.copy(parts / "points-000000.parquet", p1)
        shutil.copy(parts / "boundaries-000000.parquet", b1)
        return r"points-000001.parquet: holds design\(s\) \[0\], not design 1"
    table = pq.read_table(p1)
    if kind == "other parameters":  # design 1's id, another design's lube
        col = table.schema.get_field_index("lube_nm")
        table = table.set_column(col, "lube_nm", pq.read_table(parts / "points-000000.parquet").column("lube_nm"))
        pq.write_table(table, p1)
        return r"points-000001.parquet: its lube_nm is .*, design 1's is"
    if kind == "other schema":
        pq.write_table(table.drop_columns(["det_k"]), p1)
        return rf"points-000001.parquet: not the points schema {ds.SCHEMA_VERSION} \(missing \['det_k'\]\)"
    if kind == "bad boundaries":
        _truncate(b1)
        return r"boundaries-000001.parquet: not readable Parquet"
    if kind == "boundaries missing":
        b1.unlink()
        return r"points-000001.parquet: its boundaries part boundaries-000001.parquet is missing"
    raise AssertionError(kind)


def test_schema_1_0_parts_are_upgraded_not_recomputed(tmp_path, fake, monkeypatch):
    """A dataset written before schema 1.1 (parts without the newer parameter columns)
    resumes without tracing anything again: its parts are read as 1.1 with the columns
    filled by the values the designs ran at (1.0 could not set them), and the merged
    tables are rebuilt in 1.1."""
    sp = space()
    generate(sp, tmp_path, workers=1, progress=False)
    parts = tmp_path / "parts"
    new_cols = [c for c in ds.DESIGN_PARAMETERS if c not in ds.V10_PARAMETERS]
    for p in parts.glob("*.parquet"):
        t = pq.read_table(p)
        pq.write_table(t.drop_columns(new_cols), p)
    (tmp_path / "points.parquet").unlink()
    calls = []
    monkeypatch.setattr(ds, "trace_design", lambda *a, **k: calls.append(a) or fake_trace(*a))
    generate(sp, tmp_path, workers=1, progress=False)
    assert calls == []
    pts, _, meta = read_dataset(tmp_path)
    assert meta["schema_version"] == ds.SCHEMA_VERSION
    assert np.all(pts["asperity_radius_um"] == 6.384) and np.all(np.isnan(pts["radius_mm"]))
    assert np.all(pts["mean_free_path_nm"] == 63.5)


@pytest.mark.parametrize("kind", ["truncated", "garbage", "another design's part", "other parameters",
                                  "other schema", "bad boundaries", "boundaries missing"])
def test_bad_part_is_moved_aside_and_recomputed(tmp_path, fake, kind):
    sp = space()
    generate(sp, tmp_path, workers=2, progress=False)
    parts = tmp_path / "parts"
    keep = {k: v for k, v in stamps(tmp_path).items() if "000001" not in k}
    expect = _corrupt(kind, parts)
    with pytest.warns(RuntimeWarning, match=expect):
        generate(sp, tmp_path, workers=2, progress=False)
    assert list(parts.glob("*-000001.parquet.bad"))  # kept for a look, never merged
    after = stamps(tmp_path)
    assert all(after[k] == v for k, v in keep.items())  # the good designs are not traced again
    check_complete(tmp_path, sp)


def test_part_of_another_design_is_recomputed(tmp_path, fake):
    """The issue's case: design 0's part copied over design 1's consolidated as one design
    twice and one gone; now the resume moves it aside, traces design 1 and merges each once."""
    sp = space()
    generate(sp, tmp_path, workers=2, progress=False)
    _corrupt("another design's part", tmp_path / "parts")
    (tmp_path / "points.parquet").unlink()
    with pytest.warns(RuntimeWarning, match=r"holds design\(s\) \[0\], not design 1"):
        generate(sp, tmp_path, workers=2, progress=False)
    check_complete(tmp_path, sp)


def test_corrupted_parts_are_recomputed(tmp_path):
    """The real solver: a truncated part and a part replaced by another design's are both
    traced again on resume, and the merged table equals the undamaged one."""
    sp = space(samples=2)
    generate(sp, tmp_path, workers=2, progress=False)
    ref = check_complete(tmp_path, sp, rows=None)
    parts = tmp_path / "parts"
    good0 = (parts / "points-000000.parquet").read_bytes()
    _truncate(parts / "points-000000.parquet")
    (parts / "points-000001.parquet").write_bytes(good0)
    with pytest.warns(RuntimeWarning) as rec:
        generate(sp, tmp_path, workers=2, progress=False)
    msgs = "\n".join(str(w.message) for w in rec)
    assert "points-000000.parquet: not readable Parquet" in msgs
    assert "points-000001.parquet: holds design(s) [0], not design 1" in msgs
    got = check_complete(tmp_path, sp, rows=None)
    order = lambda t: np.lexsort((t["point_index"], t["branch_id"]))  # noqa: E731
    assert len(got["design_id"]) == len(ref["design_id"]) and got["converged"].sum() > 4
    for c in ("design_id", "branch_id", "tp_nm", "min_spacing_nm", "stable"):
        np.testing.assert_allclose(got[c][order(got)].astype(float), ref[c][order(ref)].astype(float), rtol=1e-9)


def test_consolidate_refuses_missing_or_duplicated_designs(tmp_path, fake):
    sp = space()
    generate(sp, tmp_path, workers=2, progress=False)
    merged = {k: (tmp_path / f"{k}.parquet").stat().st_mtime_ns for k in ("points", "boundaries")}
    parts = tmp_path / "parts"
    _corrupt("another design's part", parts)
    (parts / "points-000002.parquet").unlink()
    with pytest.raises(DatasetError, match=r"missing design\(s\) \[1, 2\]; duplicated design\(s\) 0 \(in "
                                           r"points-000000.parquet, points-000001.parquet\)") as err:
        ds.consolidate(tmp_path, sp)
    assert "points-000002.parquet is missing" in str(err.value) and "Nothing was written" in str(err.value)
    assert {k: (tmp_path / f"{k}.parquet").stat().st_mtime_ns for k in merged} == merged
    assert not temps(tmp_path)


def test_truncated_merged_table_is_rebuilt(tmp_path, fake):
    sp = space()
    generate(sp, tmp_path, workers=2, progress=False)
    before = stamps(tmp_path)
    _truncate(tmp_path / "points.parquet")
    with pytest.warns(RuntimeWarning, match="points.parquet is unreadable.*rebuilding"):
        generate(sp, tmp_path, workers=2, progress=False)
    assert stamps(tmp_path) == before  # from the parts, nothing traced again
    check_complete(tmp_path, sp)


def test_stale_merged_table_is_rebuilt(tmp_path, fake):
    sp = space()
    generate(sp, tmp_path, workers=2, progress=False)
    merged = tmp_path / "points.parquet"
    stamp = merged.stat().st_mtime_ns
    generate(sp, tmp_path, workers=2, progress=False)
    assert merged.stat().st_mtime_ns == stamp  # unchanged dataset, unchanged files
    t = pq.read_table(merged)
    pq.write_table(t.filter(t.column("design_id").to_numpy() != 2), merged)  # rows lost, metadata kept
    with pytest.warns(RuntimeWarning, match="points.parquet does not hold the parts' rows"):
        generate(sp, tmp_path, workers=2, progress=False)
    check_complete(tmp_path, sp)
    other = tmp_path / "other"
    generate(space(seed=5), other, workers=2, progress=False)
    shutil.copy(other / "points.parquet", merged)  # another dataset's merged table
    with pytest.warns(RuntimeWarning, match="points.parquet was not built from the current parts"):
        generate(sp, tmp_path, workers=2, progress=False)
    check_complete(tmp_path, sp)


# a generation that takes its time, in another process (forked workers find slow_trace in __main__)
SLOW_RUN = """
import sys, time
from physics import dataset as ds, jobs

def slow_trace(space_dict, design):
    time.sleep(300)

ds.trace_design = slow_trace
jobs._USE_PDEATHSIG = sys.argv[3] == "1"
ds.generate(ds.DesignSpace.load(sys.argv[1]), sys.argv[2], workers=2, progress=False)
"""


def _children(pid: int) -> list[int]:
    kids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(fields[1]) == pid:
            kids.append(int(stat.parent.name))
    return kids


def _running(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


def _start_slow_run(tmp_path, pdeathsig: bool = True):
    spec = tmp_path / "space.json"
    spec.write_text(json.dumps(SPACE))
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-c", SLOW_RUN, str(spec), str(out), "1" if pdeathsig else "0"],
                            start_new_session=True, stderr=subprocess.PIPE)
    lock = out / "parts" / ".lock"
    t0 = time.time()
    while time.time() - t0 < 60:
        if proc.poll() is not None:
            raise AssertionError(f"the generator exited: {proc.stderr.read().decode()[-2000:]}")
        held = lock.exists() and lock.read_text().strip() == str(proc.pid)
        if held and len(_children(proc.pid)) >= 2:
            return proc, out
        time.sleep(0.1)
    raise AssertionError("the generator did not start its workers")


def _kill_group(proc) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait()


def test_second_writer_gets_a_clear_error(tmp_path, fake):
    proc, out = _start_slow_run(tmp_path)
    try:
        msg = rf"{re.escape(str(out))}: this dataset is being written by another process \(pid {proc.pid}\b"
        with pytest.raises(DatasetLockedError, match=msg):
            generate(space(), out, workers=2, progress=False)
        with pytest.raises(DatasetLockedError, match=msg):
            ds.consolidate(out, space())
    finally:
        _kill_group(proc)
    assert (out / "parts" / ".lock").exists()  # the dead writer's lock file stays: it blocks nothing
    generate(space(), out, workers=2, progress=False)
    check_complete(out, space())


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
@pytest.mark.parametrize("pdeathsig", [True, False], ids=["pdeathsig", "watchdog"])
def test_workers_exit_with_their_parent(tmp_path, pdeathsig):
    """SIGKILL the generating process alone (not its group): its pool workers, busy with a
    design, exit too (by the kernel's parent-death signal, or by the watchdog thread)."""
    proc, _ = _start_slow_run(tmp_path, pdeathsig)
    try:
        kids = _children(proc.pid)
        assert len(kids) >= 2
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        t0 = time.time()
        while time.time() - t0 < 15 and any(_running(k) for k in kids):
            time.sleep(0.1)
        assert not [k for k in kids if _running(k)], "orphaned workers survived their parent"
    finally:
        _kill_group(proc)


def test_a_dataset_of_a_cml_slider_records_its_files(tmp_path, fake):
    """A CML rail.dat slider has no JSON form: the dataset's metadata records its files with
    their sha256 instead (it used to fail at consolidation, after every design was done)."""
    import hashlib

    from physics import load_slider, save_cml

    folder = save_cml(load_slider("femto-public"), tmp_path / "cml")
    sp = space(slider={"file": str(folder / "rail.dat"), "run": str(folder / "run.dat")})
    generate(sp, tmp_path / "out", workers=1, progress=False)
    _, _, meta = read_dataset(tmp_path / "out")
    rail = meta["slider"]["files"]["file"]
    assert rail["sha256"] == hashlib.sha256((folder / "rail.dat").read_bytes()).hexdigest()


def test_sobol_dataset_grows_keeping_its_designs(tmp_path, fake):
    """More samples of the same Sobol space: scipy's scrambled Sobol sequence gives the same
    first points however many are drawn, so the traced designs keep their ids and parts
    (not traced again) and only the new ones run.  Anything else that differs is refused,
    naming what differs; so is growing a Latin hypercube (its points depend on n) or a
    dataset with extra designs (numbered from the old sample count)."""
    small, big = space(samples=2), space(samples=3)
    assert [d["lube_nm"] for d in big.designs()[:2]] == [d["lube_nm"] for d in small.designs()]
    generate(small, tmp_path, workers=1, progress=False)
    before = stamps(tmp_path)
    generate(big, tmp_path, workers=1, progress=False)
    after = stamps(tmp_path)
    assert {k: after[k] for k in before} == before and len(after) == len(before) + 2
    check_complete(tmp_path, big)
    assert json.loads((tmp_path / "space.json").read_text())["samples"] == 3
    with pytest.raises(DatasetError, match=r"different design space \(differs in \['seed'\]\); use another"):
        generate(space(samples=3, seed=9), tmp_path, workers=1, progress=False)
    with pytest.raises(DatasetError, match=r"differs in \['samples'\]\) \(a Sobol dataset can grow"):
        generate(small, tmp_path, workers=1, progress=False)  # fewer samples
    lhs = tmp_path / "lhs"
    generate(space(samples=2, sampler="lhs"), lhs, workers=1, progress=False)
    with pytest.raises(DatasetError, match=r"differs in \['samples'\]"):
        generate(space(samples=3, sampler="lhs"), lhs, workers=1, progress=False)
    extra = tmp_path / "extra"
    generate(small, extra, workers=1, progress=False, extra_designs=[{"lube_nm": 1.0}])
    with pytest.raises(DatasetError, match="holds extra designs numbered from 2: its Sobol sample cannot grow to 3"):
        generate(big, extra, workers=1, progress=False)
