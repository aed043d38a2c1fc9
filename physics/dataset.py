"""Labeled equilibria over a design space: sampling, parallel resumable generation, and a
versioned Parquet format.

A *design space* file (YAML or JSON) gives ranges ``[min, max]`` or fixed values for the
design parameters (the names used everywhere: files, records, surrogate inputs, CLI):

    tp_nm                 protrusion peak TP* (nm), always a range: traced by continuation
    lube_nm               lubricant thickness t (nm)
    steepness             width scale of the base protrusion profile (I = 0.8, B = 1, J = 1.25)
    sigma_nm              asperity height standard deviation (nm)
    adhesion_energy_j_m2  adhesion energy (J/m^2)
    load_gf               suspension load (gf)
    speed_m_s             disk speed (m/s)

The non-TP parameters are sampled with ``scipy.stats.qmc`` (Sobol or Latin hypercube); each
sample (a *design*) is traced along TP with :func:`physics.trace_branches`, so folds,
unstable equilibria and the contact branch are all in the data.

On disk (``OUT/``): ``space.json`` (the resolved design space), ``parts/`` (one pair of
Parquet files per finished design, written atomically: a killed run loses at most the
designs in flight and the same command resumes), and after the last design the
consolidated ``points.parquet`` and ``boundaries.parquet``, whose schema metadata carries
the schema version and provenance.  Parquet was chosen over HDF5 for its columnar,
self-describing schema that pandas, polars, DuckDB and Spark read without this package.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import math
import os
import subprocess
import time
import traceback
from concurrent.futures import Executor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._io import atomic_target, atomic_write_text, run_parallel

SCHEMA_VERSION = "1.0"
PARAMETERS = ("tp_nm", "lube_nm", "steepness", "sigma_nm", "adhesion_energy_j_m2", "load_gf", "speed_m_s")
BRANCH_KINDS = ("flying", "contact_up", "contact_down")
FORCE_COLUMNS = ("air_bearing", "air_shear_x", "adhesion", "adhesion_noncontact", "adhesion_lube",
                 "adhesion_solid", "contact", "friction", "interface_net")
OUTPUT_COLUMNS = ("h_te_nm", "pitch_urad", "roll_urad", "fh_transducer_nm", "min_spacing_nm",
                  *(f"force_{k}_n" for k in FORCE_COLUMNS), "eig_real_0", "eig_real_1", "eig_real_2",
                  "eig_imag_0", "eig_imag_1", "eig_imag_2", "det_k", "min_sym_eigenvalue", "stable",
                  "converged", "newton_iterations")


@dataclass(frozen=True)
class DesignSpace:
    """A design space: ``parameters`` maps each design parameter to a (min, max) range or a
    fixed float (missing ones take the slider's / Table 1's value)."""

    name: str
    parameters: dict
    samples: int = 16
    sampler: str = "sobol"
    seed: int = 0
    slider: str = "femto-public"
    grid: dict = field(default_factory=lambda: {"nx": 81, "ny": 61})

    def __post_init__(self):
        unknown = set(self.parameters) - set(PARAMETERS)
        if unknown:
            raise ValueError(f"unknown design parameter(s) {sorted(unknown)}; known: {list(PARAMETERS)}")
        tp = self.parameters.get("tp_nm")
        if not (isinstance(tp, (list, tuple)) and len(tp) == 2):
            raise ValueError(f"tp_nm must be a range [min, max] (it is traced by continuation), got {tp!r}")
        for k, v in self.parameters.items():
            vals = v if isinstance(v, (list, tuple)) else [v]
            if len(vals) not in (1, 2) or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in vals):
                raise ValueError(f"{k} must be a number or a range [min, max] of numbers, got {v!r}")
            if len(vals) == 2 and not vals[0] < vals[1]:
                raise ValueError(f"{k} range must have min < max, got {list(vals)}")
            if k != "tp_nm" and min(vals) <= 0:
                raise ValueError(f"{k} must be > 0, got {v!r}")
        if self.sampler not in ("sobol", "lhs"):
            raise ValueError(f"sampler must be 'sobol' or 'lhs', got {self.sampler!r}")
        if not (isinstance(self.samples, int) and self.samples >= 1):
            raise ValueError(f"samples must be a positive integer, got {self.samples!r}")

    @classmethod
    def load(cls, path) -> "DesignSpace":
        path = Path(path)
        text = path.read_text(encoding="utf-8")
        if path.suffix.lower() in (".yaml", ".yml"):
            import yaml

            data = yaml.safe_load(text)
        else:
            data = json.loads(text)
        if not isinstance(data, dict) or "parameters" not in data:
            raise ValueError(f"{path}: a design space needs a 'parameters' mapping")
        known = {f.name for f in dataclasses.fields(cls)}
        extra = set(data) - known
        if extra:
            raise ValueError(f"{path}: unknown key(s) {sorted(extra)}; known: {sorted(known)}")
        try:
            return cls(**{"name": path.stem, **data})
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{path}: {exc}") from None

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @property
    def varied(self) -> list[str]:
        return [k for k in PARAMETERS if k != "tp_nm" and isinstance(self.parameters.get(k), (list, tuple))]

    def designs(self) -> list[dict]:
        """The sampled designs (non-TP parameters), each with its ``design_id``."""
        from scipy.stats import qmc

        fixed = {k: float(v) for k, v in self.parameters.items() if not isinstance(v, (list, tuple))}
        names = self.varied
        if names:
            if self.sampler == "sobol":
                eng = qmc.Sobol(len(names), scramble=True, seed=self.seed)
                u = eng.random(self.samples)
            else:
                u = qmc.LatinHypercube(len(names), seed=self.seed).random(self.samples)
            lo = np.array([self.parameters[k][0] for k in names], float)
            hi = np.array([self.parameters[k][1] for k in names], float)
            x = qmc.scale(u, lo, hi)
        else:
            x = np.zeros((1, 0))
        return [{"design_id": i, **fixed, **{k: float(x[i, j]) for j, k in enumerate(names)}}
                for i in range(len(x))]


# ---------------------------------------------------------------------------------------
# one design


def _design_inputs(space: DesignSpace, design: dict):
    """Slider, conditions, interface params, profile scale and TP range for a design."""
    from .equilibrium import NM
    from .interface import InterfaceParams
    from .slider import load_slider

    slider = load_slider(space.slider)
    cond = slider.conditions
    if "load_gf" in design:
        cond = cond.with_load_gf(design["load_gf"])
    if "speed_m_s" in design:
        cond = dataclasses.replace(cond, speed_m_s=design["speed_m_s"])
    ip = InterfaceParams()
    changes = {}
    if "lube_nm" in design:
        changes["lube_thickness_m"] = design["lube_nm"] * NM
    if "sigma_nm" in design:
        changes["sigma_m"] = design["sigma_nm"] * NM
    if "adhesion_energy_j_m2" in design:
        changes["adhesion_energy_j_m2"] = design["adhesion_energy_j_m2"]
    ip = dataclasses.replace(ip, **changes)
    steep = float(design.get("steepness", 1.0))
    return slider, cond, ip, steep, tuple(space.parameters["tp_nm"])


def full_inputs(space: DesignSpace, design: dict) -> dict:
    """Every design parameter's value for a design (fixed, sampled or default)."""
    slider, cond, ip, steep, _ = _design_inputs(space, design)
    return {"lube_nm": ip.lube_thickness_m * 1e9, "steepness": steep, "sigma_nm": ip.sigma_m * 1e9,
            "adhesion_energy_j_m2": ip.adhesion_energy_j_m2, "load_gf": cond.load_gf, "speed_m_s": cond.speed_m_s}


def _point_row(eq) -> dict:
    f = eq.forces
    er, ei = eq.eigenvalues.real, eq.eigenvalues.imag
    row = {"h_te_nm": eq.h_te_nm, "pitch_urad": eq.pitch_urad, "roll_urad": eq.roll_urad,
           "fh_transducer_nm": eq.fh_transducer_nm, "min_spacing_nm": eq.min_spacing_nm,
           **{f"force_{k}_n": float(f.get(k, 0.0)) for k in FORCE_COLUMNS},
           "det_k": eq.det_k, "min_sym_eigenvalue": eq.min_sym_eigenvalue, "stable": bool(eq.stable),
           "converged": bool(eq.converged), "newton_iterations": int(eq.iterations)}
    for k in range(3):
        row[f"eig_real_{k}"] = float(er[k]) if k < len(er) else math.nan
        row[f"eig_imag_{k}"] = float(ei[k]) if k < len(ei) else math.nan
    return {k: float(v) if isinstance(v, (np.floating,)) else v for k, v in row.items()}


def trace_design(space_dict: dict, design: dict) -> dict:
    """Trace one design (runs in a worker).  Returns {"points": [...], "boundaries": [...],
    "seconds": s}; a failure becomes one record with ``converged`` False and its message."""
    from .continuation import trace_branches
    from .grid import GridSettings

    space = DesignSpace(**space_dict)
    t0 = time.perf_counter()
    inputs = full_inputs(space, design)
    base = {"design_id": int(design["design_id"]), **inputs}
    points, bounds = [], []
    try:
        slider, cond, ip, steep, tp = _design_inputs(space, design)
        tr = trace_branches(slider, tp, interface=ip, profile=steep, conditions=cond,
                            grid=GridSettings(**space.grid))
        for b_idx, (kind, br) in enumerate(tr.branches()):
            bid = int(design["design_id"]) * 8 + b_idx
            s = 0.0
            prev = None
            for i, eq in enumerate(br.points):
                if prev is not None:
                    s += math.hypot(eq.protrusion_nm - prev.protrusion_nm, eq.min_spacing_nm - prev.min_spacing_nm)
                prev = eq
                points.append({**base, "tp_nm": eq.protrusion_nm, "branch_id": bid, "branch_kind": kind,
                               "point_index": i, "arclength_nm": s, **_point_row(eq), "message": ""})
            for b in br.boundaries:
                bounds.append({**base, "branch_id": bid, "branch_kind": kind, "tp_nm": b.tp_nm,
                               "min_spacing_nm": b.min_spacing_nm, "kind": b.kind, "point_index": b.index,
                               "stable_before": b.stable_before, "stable_after": b.stable_after})
            if not br.converged:
                points.append(_failure_row(base, bid, kind, br.message))
    except Exception as exc:  # record the failure, don't lose the design
        points.append(_failure_row(base, int(design["design_id"]) * 8, "flying",
                                   f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=3)}"))
    import resource

    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # peak of this worker so far
    return {"points": points, "boundaries": bounds, "seconds": time.perf_counter() - t0, "worker_peak_mb": rss_mb}


def verify_design(space_dict: dict, design: dict, onset_guess: float, end_guess: float | None = None,
                  margin_nm: float = 1.0) -> dict:
    """Locate one design's boundaries near guesses (runs in a worker; see
    :func:`physics.continuation.locate_boundaries`).  Returns {"onset": {...} | None,
    "end": {...} | None, "pieces": {name: {"tp_nm", "min_spacing_nm", "stable"}},
    "equilibria", "seconds", "messages", "failed"}; an exception comes back as ``failed`` and
    a message."""
    from .continuation import locate_boundaries
    from .grid import GridSettings

    space = DesignSpace(**space_dict)
    t0 = time.perf_counter()
    rec = {"design_id": design.get("design_id"), "onset": None, "end": None, "pieces": {}, "equilibria": 0,
           "seconds": 0.0, "messages": [], "failed": False}
    try:
        slider, cond, ip, steep, tp = _design_inputs(space, design)
        res = locate_boundaries(slider, onset_guess, end_guess, tp, interface=ip, profile=steep, conditions=cond,
                                grid=GridSettings(**space.grid), margin_nm=margin_nm)
    except Exception as exc:  # record the failure, don't lose the batch
        rec["failed"] = True
        rec["messages"].append(f"{type(exc).__name__}: {exc}")
        rec["seconds"] = time.perf_counter() - t0
        return rec
    for which in ("onset", "end"):
        b = getattr(res, which)
        if b is not None:
            rec[which] = {"tp_nm": b.tp_nm, "min_spacing_nm": b.min_spacing_nm, "kind": b.kind}
    rec["pieces"] = {k: {"tp_nm": br.tp_nm.tolist(), "min_spacing_nm": br.min_spacing_nm.tolist(),
                         "stable": br.stable.tolist()} for k, br in res.pieces.items()}
    rec.update(equilibria=res.equilibria, seconds=time.perf_counter() - t0, messages=res.messages)
    return rec


def _failure_row(base, bid, kind, message) -> dict:
    row = {**base, "tp_nm": math.nan, "branch_id": bid, "branch_kind": kind, "point_index": -1,
           "arclength_nm": math.nan, "message": message}
    for c in OUTPUT_COLUMNS:
        row[c] = math.nan
    row.update(stable=False, converged=False, newton_iterations=0)
    return row


# ---------------------------------------------------------------------------------------
# storage


def _schema(kind: str):
    import pyarrow as pa

    inputs = [pa.field("design_id", pa.int64()), pa.field("tp_nm", pa.float64())]
    inputs += [pa.field(k, pa.float64()) for k in PARAMETERS if k != "tp_nm"]
    branch = [pa.field("branch_id", pa.int64()), pa.field("branch_kind", pa.string()),
              pa.field("point_index", pa.int64())]
    if kind == "points":
        outs = [pa.field(c, pa.bool_() if c in ("stable", "converged") else
                         pa.int64() if c == "newton_iterations" else pa.float64()) for c in OUTPUT_COLUMNS]
        return pa.schema(inputs + branch + [pa.field("arclength_nm", pa.float64())] + outs
                         + [pa.field("message", pa.string())])
    return pa.schema(inputs + branch + [pa.field("min_spacing_nm", pa.float64()), pa.field("kind", pa.string()),
                                        pa.field("stable_before", pa.bool_()), pa.field("stable_after", pa.bool_())])


def _write_table(rows: list[dict], kind: str, path: Path, metadata: dict | None = None) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    schema = _schema(kind)
    cols = {f.name: [r.get(f.name) for r in rows] for f in schema}
    table = pa.table(cols, schema=schema)
    if metadata:
        table = table.replace_schema_metadata({k: json.dumps(v) for k, v in metadata.items()})
    with atomic_target(path) as tmp:
        pq.write_table(table, tmp, compression="zstd")


def provenance(space: DesignSpace) -> dict:
    from importlib.metadata import PackageNotFoundError, version

    from .slider import load_slider

    try:
        ver = version("hdi-toolkit")
    except PackageNotFoundError:
        ver = "unknown"
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5,
                                cwd=Path(__file__).parent).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        commit = None
    return {"schema_version": SCHEMA_VERSION, "package_version": ver, "git_commit": commit,
            "design_space": space.to_dict(), "slider": load_slider(space.slider).to_json_dict(),
            "grid": space.grid, "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}


def generate(space: DesignSpace | str | Path, out_dir, workers: int | None = None, executor: Executor | None = None,
             progress: bool = True, limit: int | None = None, on_design=None,
             extra_designs: list[dict] | None = None) -> Path:
    """Generate (or resume) the dataset of ``space`` into ``out_dir``; returns the folder.

    Designs run in parallel on a local process pool (``workers``, default all CPUs) or on
    any ``concurrent.futures.Executor`` (e.g. ``dask.distributed.Client().get_executor()``).
    Each finished design is written atomically to ``parts/``; rerunning the same command
    skips those.  ``limit`` stops after that many new designs (for trials); ``on_design``
    is called with each finished design's record (points, boundaries, seconds, worker
    peak memory).

    ``extra_designs`` (dicts of design-parameter values, e.g. an active learner's
    proposals) are appended to the sampled ones: they get the next design ids, are kept in
    ``extra_designs.json`` (so a resumed or later run knows them), and are traced and
    consolidated like the others.  A proposal equal to a design already there is skipped."""
    if not isinstance(space, DesignSpace):
        space = DesignSpace.load(space)
    out = Path(out_dir)
    parts = out / "parts"
    parts.mkdir(parents=True, exist_ok=True)
    spec = out / "space.json"
    if spec.exists():
        old = json.loads(spec.read_text())
        if old != json.loads(json.dumps(space.to_dict())):
            raise ValueError(f"{out} holds a dataset of a different design space; use another folder")
    else:
        atomic_write_text(spec, json.dumps(space.to_dict(), indent=1))
    designs = space.designs() + _extra_designs(space, out, extra_designs)
    todo = [d for d in designs if not (parts / f"points-{d['design_id']:06d}.parquet").exists()]
    if limit is not None:
        todo = todo[:limit]

    def store(job, rec):
        i = job[1]["design_id"]
        _write_table(rec["boundaries"], "boundaries", parts / f"boundaries-{i:06d}.parquet")
        _write_table(rec["points"], "points", parts / f"points-{i:06d}.parquet")  # written last: done mark
        if on_design is not None:
            on_design(rec)

    run_parallel(trace_design, [(space.to_dict(), d) for d in todo], store, executor, workers or os.cpu_count(),
                 progress, desc=f"dataset {space.name}", total=len(designs), done=len(designs) - len(todo))
    files = [parts / f"points-{d['design_id']:06d}.parquet" for d in designs]
    if all(f.exists() for f in files):
        merged = out / "points.parquet"
        newest = max((f.stat().st_mtime_ns for f in parts.glob("*.parquet")), default=0)
        if not merged.exists() or merged.stat().st_mtime_ns < newest or _merged_designs(merged) != len(designs):
            consolidate(out, space)  # only when something is new: an unchanged dataset keeps its files
    return out


def design_key(space: DesignSpace, design: dict) -> tuple:
    """A design's identity within ``space``: its varied parameters, rounded to 1e-12."""
    return tuple(round(float(design[k]), 12) for k in space.varied)


def _extra_designs(space: DesignSpace, out: Path, new: list[dict] | None) -> list[dict]:
    """The extra designs stored in ``out/extra_designs.json``, with ``new`` ones appended
    (validated, numbered after every design so far, duplicates dropped)."""
    path = out / "extra_designs.json"
    extra = json.loads(path.read_text()) if path.exists() else []
    if not new:
        return extra
    varied = space.varied
    fixed = {k: float(v) for k, v in space.parameters.items() if k != "tp_nm" and not isinstance(v, (list, tuple))}
    seen = {design_key(space, d) for d in space.designs() + extra}
    next_id = space.samples + len(extra)
    for d in new:
        unknown = set(d) - set(varied) - {"design_id"}
        if unknown:
            raise ValueError(f"extra design {d}: {sorted(unknown)} not varied in the design space ({varied})")
        missing = [k for k in varied if k not in d]
        if missing:
            raise ValueError(f"extra design {d}: missing {missing}")
        for k in varied:
            v = float(d[k])
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"extra design {d}: {k} must be finite and > 0, got {v!r}")
        key = design_key(space, d)
        if key in seen:
            continue
        seen.add(key)
        extra.append({"design_id": next_id, **fixed, **{k: float(d[k]) for k in varied}})
        next_id += 1
    atomic_write_text(path, json.dumps(extra, indent=1))
    return extra


def _merged_designs(path: Path) -> int:
    import pyarrow.parquet as pq

    return len(set(pq.read_table(path, columns=["design_id"]).column(0).to_pylist()))


def consolidate(out_dir, space: DesignSpace) -> None:
    """Merge ``parts/`` into ``points.parquet`` and ``boundaries.parquet`` (atomic)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    out = Path(out_dir)
    meta = {k: json.dumps(v) for k, v in provenance(space).items()}
    for kind in ("points", "boundaries"):
        files = sorted((out / "parts").glob(f"{kind}-*.parquet"))
        tables = [pq.read_table(f) for f in files]
        table = pa.concat_tables(tables) if tables else _schema(kind).empty_table()
        table = table.replace_schema_metadata(meta)
        with atomic_target(out / f"{kind}.parquet") as tmp:
            pq.write_table(table, tmp, compression="zstd")


def read_metadata(path) -> dict:
    """The dataset's metadata (design space, solver settings, ...), decoded, without
    reading its rows."""
    import pyarrow.parquet as pq

    path = Path(path)
    if not (path / "points.parquet").exists():
        raise FileNotFoundError(f"{path}: no dataset here (no points.parquet)")
    meta = {k.decode(): json.loads(v) for k, v in (pq.read_schema(path / "points.parquet").metadata or {}).items()}
    if meta.get("schema_version") != SCHEMA_VERSION:
        raise ValueError(f"{path}: schema version {meta.get('schema_version')!r}, this reader knows {SCHEMA_VERSION}")
    return meta


def read_dataset(path) -> tuple[dict, dict, dict]:
    """(points, boundaries, metadata): columns as numpy arrays, metadata decoded.  Needs
    only pyarrow (any Parquet reader works on the files)."""
    import pyarrow.parquet as pq

    path = Path(path)
    meta = read_metadata(path)
    pts = pq.read_table(path / "points.parquet")
    bds = pq.read_table(path / "boundaries.parquet")
    as_np = lambda t: {c: t.column(c).to_numpy(zero_copy_only=False) for c in t.column_names}  # noqa: E731
    return as_np(pts), as_np(bds), meta
