"""Labeled equilibria over a design space: sampling, parallel resumable generation, and a
versioned Parquet format.

A *design space* file (YAML or JSON) gives ranges ``[min, max]``, fixed values or tables
(in another parameter) for any design parameter of :data:`physics.design.PARAMETERS` --
``tp_nm`` (the protrusion peak TP*, always a range: traced by continuation), the interface
(``lube_nm``, ``sigma_nm``, ``adhesion_energy_j_m2``, the asperities, ...), the protrusion's
``steepness``, the operating point (``load_gf``, ``speed_m_s`` or ``rpm`` with ``radius_mm``,
``skew_deg``, ``ambient_pressure_kpa``, the gas's mean free path and viscosity) -- and names
its slider (a built-in name, a file, or CML files with a protrusion map) and ``gas``.

The non-TP parameters are sampled with ``scipy.stats.qmc`` (Sobol or Latin hypercube); each
sample (a *design*) is traced along TP with :func:`physics.trace_branches`, so folds,
unstable equilibria and the contact branch are all in the data.  With ``mode: boundaries``
a design gets only its onset, its end and the flying state at the low end of the TP range
(:func:`locate_design`), solved for from the nearest design finished before it
(:func:`warm_start`; designs run along a nearest-neighbour path, :func:`path_order`): three
rows of the points table and the two rows of the boundaries table a trace would have, at
about an eighth of a trace's solves.

On disk (``OUT/``): ``space.json`` (the resolved design space), ``parts/`` (one pair of
Parquet files per finished design), and after the last design the consolidated
``points.parquet`` and ``boundaries.parquet``, whose schema metadata carries the schema
version and provenance.  Parquet was chosen over HDF5 for its columnar, self-describing
schema that pandas, polars, DuckDB and Spark read without this package.

A Sobol dataset grows in place: the same space with a larger ``samples`` keeps the designs
already traced (their ids and parts) and adds the rest
(``test_sobol_dataset_grows_keeping_its_designs``); any other change of the space is refused.

Guarantees (and the tests that show them, in ``tests/test_dataset.py`` and
``tests/test_dataset_faults.py``):

* Loading: :meth:`DesignSpace.load` either returns a valid design space or raises
  ``ValueError`` naming the file and the field (syntax errors, duplicate keys, wrong types
  or values; an unknown key names the nearest known one).  ``grid`` is checked at load by
  constructing :class:`physics.grid.GridSettings` (at most ``MAX_GRID_NODES`` per
  direction) (``test_grid_is_validated_at_load``, ``test_malformed_files_name_the_file_and_the_field``,
  ``tests/test_fuzz_design_space.py``).
* Atomic parts: each part is written to a temporary name unique to the writer (pid and a
  random part), flushed and renamed into place, so a killed run or a full disk never
  publishes a partial file; the points part is written last and marks the design done;
  temporary files of dead writers are removed (``test_killed_run_resumes_without_recomputing``,
  ``test_disk_full_write_publishes_nothing_partial``, ``test_disk_full_while_merging_keeps_the_parts``,
  ``test_temporary_names_are_unique_per_writer``).
* Resume validates every part: readable Parquet, the expected schema, the design id in the
  file name (and in its rows, metadata and branch ids) and the design's parameter values.
  A bad part is moved aside to ``*.bad`` with a warning naming the file and why, and its
  design is traced again; it is never merged (``test_corrupted_parts_are_recomputed`` with
  the solver, ``test_bad_part_is_moved_aside_and_recomputed``, ``test_part_of_another_design_is_recomputed``).
* Consolidation publishes ``points.parquet``/``boundaries.parquet`` only when every design
  (sampled and extra) is present exactly once; otherwise :class:`DatasetError` names the
  missing and duplicated design ids and nothing is written (``test_consolidate_refuses_missing_or_duplicated_designs``).
  The merged tables record a digest of the parts they were built from; a merged table that
  is unreadable, truncated or does not match the parts is rebuilt from them by the next run
  (``test_truncated_merged_table_is_rebuilt``, ``test_stale_merged_table_is_rebuilt``);
  an unchanged dataset keeps its files.
* One writer per folder: :func:`generate` and :func:`consolidate` hold an ``flock`` on
  ``parts/.lock``; a second writer gets :class:`DatasetLockedError` naming the folder and
  the holder's pid.  The kernel drops the lock when its holder dies, so a stale lock never
  blocks the next run (``test_second_writer_gets_a_clear_error``).
* Workers exit with their parent: the local pool's workers die when the generating
  process does, even by SIGKILL (``test_workers_exit_with_their_parent``); a worker that
  dies mid-design loses only that design (``test_worker_dying_mid_design_loses_nothing_finished``).

Failures.  A branch that stops converging at some TP is data: its points are kept and a
record with ``converged`` False and the solver's message ends the branch.  A *failed
design* is one whose trace raised (recorded as one failure record and kept in the data, so
a resume does not repeat it; delete its ``parts/*-NNNNNN.parquet`` to retry it) or that
could not be stored (its worker died, its part could not be written; a rerun retries it).
:func:`generate` stores and consolidates everything it can, then raises
:class:`GenerationError` (a ``ValueError``: the CLI exits with status 2 and prints it)
listing the failed design ids and why, on every run over a dataset with failed designs;
``allow_failures=True`` turns that into a warning.  A design space that cannot run at all
(its slider does not load) raises ``ValueError`` before any design is traced
(``test_every_design_failing_is_an_error``, ``test_branch_failures_are_data_not_errors``).
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import hashlib
import json
import math
import os
import subprocess
import time
import traceback
import warnings
from concurrent.futures import Executor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .design import BY_NAME, DESIGN_PARAMETERS, PARAMETERS, check_gas, check_table, table_value
from .design import short as _short
from .design import unknown_message as _unknown
from .equilibrium import RECORD_COLUMNS
from .files import (
    FolderLockedError,
    atomic_target,
    atomic_write_text,
    folder_lock,
    json_loads_unique,
    remove_stale_temps,
)
from .folds import FoldSettings
from .jobs import run_parallel

SCHEMA_VERSION = "1.1"  # 1.1: a column for every design parameter of physics.design (1.0: the first seven)
READABLE_VERSIONS = ("1.0", "1.1")
V10_PARAMETERS = PARAMETERS[:7]  # the parameter columns of schema 1.0
BRANCH_KINDS = ("flying", "contact_up", "contact_down")
OUTPUT_COLUMNS = RECORD_COLUMNS  # the points table's solver columns
MODES = ("trace", "boundaries")  # what each design computes (see the module docstring)
MAX_GRID_NODES = 10001  # per direction: a design space asking for more would not fit in memory


class DatasetError(ValueError):
    """A dataset folder is inconsistent or incomplete (missing, duplicated or bad parts, a
    different design space), or cannot be written."""


class DatasetLockedError(DatasetError, FolderLockedError):
    """Another process is writing this dataset folder."""


class GenerationError(DatasetError):
    """Designs of a dataset failed.  ``failed`` maps each failed design id to why,
    ``out`` is the folder and ``complete`` says whether the merged tables are up to date
    (every design stored, failed ones as failure records)."""

    def __init__(self, message: str, out: Path, failed: dict, designs: int, complete: bool):
        super().__init__(message)
        self.out, self.failed, self.designs, self.complete = out, failed, designs, complete


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _is_finite(x) -> bool:
    try:
        return _is_number(x) and math.isfinite(x)
    except OverflowError:  # an integer too large for a float
        return False


def _is_int(x) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_))


def _check_grid(grid) -> None:
    """``grid`` must be a mapping of :class:`physics.grid.GridSettings` fields with valid
    values (checked by constructing it)."""
    from .grid import GridSettings

    known = [f.name for f in dataclasses.fields(GridSettings)]
    if not isinstance(grid, dict):
        raise ValueError(f"grid must be a mapping of solver grid settings ({', '.join(known)}), got {_short(grid)}")
    unknown = [k for k in grid if not (isinstance(k, str) and k in known)]
    if unknown:
        raise ValueError(f"grid: {_unknown('setting(s)', unknown, known)}")
    for f in dataclasses.fields(GridSettings):
        if f.name not in grid:
            continue
        v = grid[f.name]
        if f.type in ("int", int):
            if not _is_int(v):
                raise ValueError(f"grid.{f.name} must be an integer, got {_short(v)}")
            if v > MAX_GRID_NODES:
                raise ValueError(f"grid.{f.name} must be at most {MAX_GRID_NODES}, got {v}")
        elif not _is_finite(v):
            raise ValueError(f"grid.{f.name} must be a finite number, got {_short(v)}")
    try:
        GridSettings(**grid)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"grid.{exc}") from None


SLIDER_KEYS = ("file", "run", "protrusion")


def _check_slider_spec(spec) -> None:
    if isinstance(spec, str) and spec.strip():
        return
    if isinstance(spec, dict):
        bad = [k for k in spec if k not in SLIDER_KEYS]
        if bad:
            raise ValueError(f"slider: {_unknown('key(s)', bad, SLIDER_KEYS)}")
        if not (isinstance(spec.get("file"), str) and spec["file"].strip()):
            raise ValueError(f"slider.file must name a built-in slider, a JSON slider or a CML rail.dat, "
                             f"got {_short(spec.get('file'))}")
        for k in ("run", "protrusion"):
            if k in spec and not (isinstance(spec[k], str) and spec[k].strip()):
                raise ValueError(f"slider.{k} must be a file name, got {_short(spec[k])}")
        return
    raise ValueError(f"slider must be a built-in slider name, a slider file or a mapping "
                     f"{{file, run, protrusion}}, got {_short(spec)}")


def _resolve_slider_paths(spec, base: Path):
    """``spec`` with its file names relative to ``base`` (the design-space file's folder)
    made absolute, where such a file exists (a built-in name stays a name)."""
    def fix(name):
        return str((base / name).resolve()) if isinstance(name, str) and (base / name).exists() else name

    if isinstance(spec, dict):
        return {k: fix(v) for k, v in spec.items()}
    return fix(spec)


@dataclass(frozen=True)
class DesignSpace:
    """A design space: ``parameters`` maps design parameters (:data:`physics.design.PARAMETERS`)
    to a (min, max) range, a fixed float, or a table in another parameter (missing ones
    take the slider's / Table 1's value).  ``slider``: a built-in name, a JSON or CML
    ``rail.dat`` file, or a mapping ``{file: rail.dat, run: run.dat, protrusion: map.csv}``
    (:func:`physics.load_slider`'s arguments).  ``gas``: None (the slider's), ``"air"`` or
    ``"helium"``.  ``grid`` holds :class:`physics.grid.GridSettings` fields.  Every field is
    validated on construction (``ValueError`` naming the field)."""

    name: str
    parameters: dict
    samples: int = 16
    sampler: str = "sobol"
    seed: int = 0
    slider: str | dict = "femto-public"
    grid: dict = field(default_factory=lambda: {"nx": 81, "ny": 61})
    mode: str = "trace"
    gas: str | None = None

    def __post_init__(self):
        if not (isinstance(self.name, str) and self.name.strip()):
            raise ValueError(f"name must be a non-empty string, got {_short(self.name)}")
        params = self.parameters
        if not isinstance(params, dict):
            raise ValueError(f"parameters must be a mapping of design parameter to a value or a range [min, max], "
                             f"got {_short(params)}")
        unknown = [k for k in params if not (isinstance(k, str) and k in PARAMETERS)]
        if unknown:
            raise ValueError(f"parameters: {_unknown('design parameter(s)', unknown, PARAMETERS)}")
        tp = params.get("tp_nm")
        if not (isinstance(tp, (list, tuple)) and len(tp) == 2):
            raise ValueError(f"parameters.tp_nm must be a range [min, max] (it is traced by continuation), "
                             f"got {_short(tp)}")
        for k, v in params.items():
            if isinstance(v, dict) and k != "tp_nm":
                arg = check_table(k, v)
                if arg not in params or isinstance(params[arg], dict):
                    raise ValueError(f"parameters.{k} is a table in {arg}, which the design space must vary or fix "
                                     f"(not a table itself)")
                continue
            vals = v if isinstance(v, (list, tuple)) else [v]
            if isinstance(v, (list, tuple)) and len(v) != 2:
                raise ValueError(f"parameters.{k} must be a number, a range [min, max] of two numbers or a table, "
                                 f"got {_short(v)}")
            if not all(_is_finite(x) for x in vals):
                raise ValueError(f"parameters.{k} must be a finite number or a range [min, max] of finite numbers, "
                                 f"got {_short(v)}")
            if len(vals) == 2 and not vals[0] < vals[1]:
                raise ValueError(f"parameters.{k} range must have min < max, got {list(vals)}")
            bad = [BY_NAME[k].problem(float(x)) for x in vals]
            if k != "tp_nm" and any(bad):  # TP: any range (the heater's TP* >= 0 is the solver's to check)
                raise ValueError(f"parameters.{[b for b in bad if b][0]}")
        if "rpm" in params and "speed_m_s" in params:
            raise ValueError("parameters: give rpm (with radius_mm) or speed_m_s, not both: the speed is "
                             "2 pi r rpm / 60")
        if not (isinstance(self.sampler, str) and self.sampler in ("sobol", "lhs")):
            raise ValueError(f"sampler must be 'sobol' or 'lhs', got {_short(self.sampler)}")
        if not (_is_int(self.samples) and self.samples >= 1):
            raise ValueError(f"samples must be a positive integer, got {_short(self.samples)}")
        if not (_is_int(self.seed) and self.seed >= 0):
            raise ValueError(f"seed must be a non-negative integer, got {_short(self.seed)}")
        _check_slider_spec(self.slider)
        _check_grid(self.grid)
        if not (isinstance(self.mode, str) and self.mode in MODES):
            raise ValueError(f"mode must be one of {list(MODES)}, got {_short(self.mode)}")
        if self.gas is not None:
            check_gas(self.gas)

    def load_slider(self):
        """The space's slider (:func:`physics.load_slider` of its ``slider`` field)."""
        from .loading import load_slider

        spec = self.slider
        if isinstance(spec, str):
            return load_slider(spec)
        return load_slider(spec["file"], run=spec.get("run"), protrusion=spec.get("protrusion"))

    @classmethod
    def load(cls, path) -> "DesignSpace":
        """Read a design-space file (``.yaml``/``.yml``: YAML, else JSON).  Raises
        ``ValueError`` naming the file and the field for anything malformed (syntax,
        duplicate or unknown keys, wrong types or values); ``FileNotFoundError`` if the
        file does not exist."""
        path = Path(path)
        raw = path.read_bytes()
        is_yaml = path.suffix.lower() in (".yaml", ".yml")
        fmt = "YAML" if is_yaml else "JSON"
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ValueError(f"{path}: not UTF-8 text ({exc})") from None
        try:
            data = _load_yaml(text) if is_yaml else json_loads_unique(text)
        except RecursionError:
            raise ValueError(f"{path}: not valid {fmt}: nested too deeply") from None
        except Exception as exc:  # noqa: BLE001 - yaml.YAMLError, json's ValueError, an over-long integer
            if is_yaml or isinstance(exc, ValueError):
                msg = " ".join(str(exc).split())
                raise ValueError(f"{path}: not valid {fmt}: {msg[:400]}") from None
            raise
        if not isinstance(data, dict) or "parameters" not in data:
            raise ValueError(f"{path}: a design space needs a 'parameters' mapping at the top level, "
                             f"got {_short(data)}")
        known = [f.name for f in dataclasses.fields(cls)]
        extra = [k for k in data if not (isinstance(k, str) and k in known)]
        if extra:
            raise ValueError(f"{path}: {_unknown('key(s)', extra, sorted(known))}")
        if "slider" in data:
            data["slider"] = _resolve_slider_paths(data["slider"], path.parent)
        try:
            return cls(**{"name": path.stem, **data})
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{path}: {exc}") from None

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        for key, default in (("mode", "trace"), ("gas", None)):  # datasets made before these keep their space.json
            if d[key] == default:
                del d[key]
        return d

    @property
    def varied(self) -> list[str]:
        return [k for k in PARAMETERS if k != "tp_nm" and isinstance(self.parameters.get(k), (list, tuple))]

    @property
    def fixed(self) -> dict:
        """The parameters held at one value (TP excluded: always a range)."""
        return {k: float(v) for k, v in self.parameters.items() if not isinstance(v, (list, tuple, dict))}

    @property
    def tables(self) -> dict:
        """The parameters given as a table in another one."""
        return {k: v for k, v in self.parameters.items() if isinstance(v, dict)}

    def designs(self) -> list[dict]:
        """The sampled designs (non-TP parameters), each with its ``design_id``."""
        from scipy.stats import qmc

        fixed = self.fixed
        names = self.varied
        if names:
            u = sample_unit_cube(self.sampler, len(names), self.samples, self.seed)
            lo = np.array([self.parameters[k][0] for k in names], float)
            hi = np.array([self.parameters[k][1] for k in names], float)
            x = qmc.scale(u, lo, hi)
        else:
            x = np.zeros((1, 0))
        return [self.complete({"design_id": i, **fixed, **{k: float(x[i, j]) for j, k in enumerate(names)}})
                for i in range(len(x))]

    def complete(self, design: dict) -> dict:
        """``design`` with the space's table parameters evaluated at it."""
        return {**design, **{k: table_value(k, t, design) for k, t in self.tables.items()}}


def sample_unit_cube(sampler: str, dims: int, n: int, seed) -> np.ndarray:
    """``n`` points (n, dims) in [0, 1)^dims: a scrambled Sobol sequence (``"sobol"``) or a
    Latin hypercube (``"lhs"``), reproducible from ``seed`` (scipy.stats.qmc)."""
    import warnings

    from scipy.stats import qmc

    if sampler == "sobol":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # balance warning for n not a power of 2
            return qmc.Sobol(dims, scramble=True, seed=seed).random(n)
    if sampler == "lhs":
        return qmc.LatinHypercube(dims, seed=seed).random(n)
    raise ValueError(f"sampler must be 'sobol' or 'lhs', got {sampler!r}")


_MAX_FLOW_DEPTH = 100


def _load_yaml(text: str):
    """``yaml.safe_load`` that refuses duplicate mapping keys, and deeply nested flow
    collections before parsing (PyYAML takes seconds on a few thousand nested ``[``)."""
    import re

    import yaml

    depth = 0
    for m in re.finditer(r"[\[\]{}]", text):  # roughly: brackets in strings count too
        depth = depth + 1 if m.group() in "[{" else max(depth - 1, 0)
        if depth > _MAX_FLOW_DEPTH:
            raise RecursionError

    class Loader(yaml.SafeLoader):
        def construct_mapping(self, node, deep=False):
            if isinstance(node, yaml.MappingNode):
                self.flatten_mapping(node)
                seen = set()
                for key_node, _ in node.value:
                    key = self.construct_object(key_node, deep=deep)
                    try:
                        dup = key in seen
                        seen.add(key)
                    except TypeError:
                        raise yaml.constructor.ConstructorError(None, None, f"unhashable key {_short(key)}",
                                                                key_node.start_mark) from None
                    if dup:
                        raise yaml.constructor.ConstructorError(None, None, f"duplicate key {_short(key)}",
                                                                key_node.start_mark)
            return super().construct_mapping(node, deep=deep)

    # YAML 1.2 floats: PyYAML (YAML 1.1) reads 1e-3, without a dot, as a string
    Loader.add_implicit_resolver("tag:yaml.org,2002:float",
                                 re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
                                 list("-+0123456789"))
    return yaml.load(text, Loader=Loader)  # noqa: S506 - a SafeLoader


# ---------------------------------------------------------------------------------------
# one design


def design_case(space: DesignSpace, design: dict, slider=None):
    """The solver case (:class:`physics.case.Case`) of one design of ``space``: its slider
    (``slider``: the space's, already loaded), conditions, grid, profile and interface
    (:func:`physics.design.design_setup`)."""
    from .case import Case
    from .design import design_setup
    from .grid import GridSettings

    slider = space.load_slider() if slider is None else slider
    cond, ip, profile = design_setup(slider, design, space.gas)
    return Case(slider, cond, GridSettings(**space.grid), profile, ip)


def full_inputs(space: DesignSpace, design: dict, slider=None) -> dict:
    """Every design parameter's value for a design (fixed, sampled, from a table or
    default); ``slider``: the space's slider, already loaded."""
    return case_inputs(design_case(space, design, slider))


def case_inputs(case) -> dict:
    """Every design parameter's value of a design's case (:func:`physics.design.resolved_values`)."""
    from .design import resolved_values

    return resolved_values(case)


def trace_design(space_dict: dict, design: dict, warm: dict | None = None) -> dict:
    """Compute one design (runs in a worker): its traced branches (``mode`` "trace") or its
    boundaries alone ("boundaries", :func:`locate_design`, warm-started from ``warm``: a
    finished neighbour's ``states``).  Returns {"points": [...], "boundaries": [...],
    "seconds": s, "solves": equilibria and augmented Newton iterations, "worker_peak_mb":
    m, "states": warm starts for neighbours (boundaries mode)}; a design that raises becomes
    one record with ``converged`` False and its message, and the result's ``failed`` holds
    the message."""
    space = DesignSpace(**space_dict)
    t0 = time.perf_counter()
    case = design_case(space, design)  # one slider load and one model per design
    did = int(design["design_id"])
    base = {"design_id": did, **case_inputs(case)}
    rec = {"points": [], "boundaries": [], "solves": 0, "states": None}
    failed = ""
    try:
        if space.mode == "boundaries":
            locate_design(case, tuple(space.parameters["tp_nm"]), base, warm, rec)
        else:
            _trace_rows(case, tuple(space.parameters["tp_nm"]), base, rec)
    except Exception as exc:  # record the failure, don't lose the design
        failed = f"{type(exc).__name__}: {exc}"
        rec["points"].append(_failure_row(base, did * 8, "flying", f"{failed}\n{traceback.format_exc(limit=3)}"))
    if not rec["points"]:  # every design has a record in the points table
        rec["points"].append(_failure_row(base, did * 8, "flying", "no equilibrium traced"))
    import resource

    rec.pop("pieces", None)  # (branch pieces of a search: not sent back)
    rec["seconds"] = time.perf_counter() - t0
    rec["worker_peak_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # peak of this worker so far
    if failed:
        rec["failed"] = failed
    return rec


def _branch_id(design_id: int, kind: str) -> int:
    return design_id * 8 + BRANCH_KINDS.index(kind)


def _point_row(base, kind, i, eq, arclength=math.nan, message="") -> dict:
    return {**base, "tp_nm": eq.protrusion_nm, "branch_id": _branch_id(base["design_id"], kind), "branch_kind": kind,
            "point_index": i, "arclength_nm": arclength, **eq.record(), "message": message}


def _boundary_row(base, kind, b) -> dict:
    return {**base, "branch_id": _branch_id(base["design_id"], kind), "branch_kind": kind, "tp_nm": b.tp_nm,
            "min_spacing_nm": b.min_spacing_nm, "kind": b.kind, "point_index": b.index,
            "stable_before": b.stable_before, "stable_after": b.stable_after}


def _trace_rows(case, tp_range, base, rec) -> None:
    """Mode "trace": every point and boundary of the design's branches."""
    tr = case.trace(tp_range)
    for kind, br in tr.branches():
        s, prev = 0.0, None
        for i, eq in enumerate(br.points):
            if prev is not None:
                s += math.hypot(eq.protrusion_nm - prev.protrusion_nm, eq.min_spacing_nm - prev.min_spacing_nm)
            prev = eq
            rec["points"].append(_point_row(base, kind, i, eq, s))
        rec["boundaries"] += [_boundary_row(base, kind, b) for b in br.boundaries]
        rec["solves"] += len(br.points)
        if not br.converged:
            rec["points"].append(_failure_row(base, _branch_id(base["design_id"], kind), kind, br.message))


# the augmented Newton from a neighbour's singular point: a start on a fold of a nearby
# problem takes a larger first step than FoldSettings' default (0.1 = 1 nm instead of 0.2 nm:
# 6 iterations instead of 14 from a neighbour 1.5 nm off in TP), and converges in 5-9; one
# that has not by 20 is too far
WARM_FOLD = FoldSettings(max_iter=20, radius=0.1)
# the end from the neighbours': a skewed design's sharp fold from 0.3-3 nm off crawls under
# the trust region (its full step flat for all 20 iterations); one whose full step has not
# halved in 6 iterations is given up then, for the branch followed in roll from the same
# state (locate_end's approach "roll") or else walked from the jump (on femto-six's first 64
# designs, each end from the designs before it on the path, the stall alone: 1,131 -> 846
# solves and 10 % of the seconds for the 60 ends; 2 of the 28 slow ones, converging in 14
# and 18, go the other way instead)
WARM_END = dataclasses.replace(WARM_FOLD, stall_iter=6)


def locate_design(case, tp_range, base: dict, warm: dict | None, rec: dict, guesses=None,
                  starts: dict | None = None) -> None:
    """Mode "boundaries": the design's onset and end and the flying state at the low end of
    the TP range, no full trace, into ``rec`` (points: the start, the onset and the end
    equilibria, each with a message saying how it was found; boundaries: the onset and the
    end rows of a trace).

    With ``warm`` (a finished neighbour's ``states``: its start, onset and end solver
    states, and its ``design_id``) each is solved for from the neighbour's: the start by a
    warm Newton solve, the onset by the fold system (:func:`physics.folds.locate_fold`),
    the end by :func:`physics.folds.locate_end` (on an asymmetric slider, where that stalls,
    the branch followed in roll from there: its ``approach`` "roll"); a fold is accepted on the flying branch
    (d* > 0) inside the TP range, an end in solid contact (:func:`physics.continuation.below_onset`,
    as :func:`physics.locate_boundaries` asks) between the range's start and the onset,
    each with the settings :data:`WARM_FOLD` (the end :data:`WARM_END`).  Where the neighbours' ends roll both ways
    (:func:`warm_start`'s ``end_mirror``), the jump past the onset says which way this
    design's contact branch rolls: the end is solved for from the fit on that side, and
    accepted only if it rolls that way too (not the fold of the mirror-image sibling).  An onset not accepted is
    searched near the neighbour's (:meth:`physics.Case.locate`: chained solves up to 1 nm
    below it, the augmented system, the continuation if that fails), an end not accepted
    from the jump past the onset: on an asymmetric slider the contact branch walked to its
    fold and the fold solved for (:func:`physics.folds.locate_end` with ``approach``
    "first"; the sharp folds of skewed designs are often not reached from a neighbour's), else
    (or if that fails) the trace's way, the branch followed down to its first loss.
    Without ``warm``: the trace's own path (:meth:`physics.Case.trace` with
    ``boundaries_only``).  ``guesses`` (onset TP, end TP, margin nm: a surrogate's
    prediction) replace the neighbour's TP as the place to search near, and with them the
    search near them replaces the cold trace; ``starts``, the attitudes to start that search
    from (a dict of :class:`physics.equilibrium.AttitudeGuess` as
    :meth:`physics.Case.locate` takes it).  ``rec["states"]`` gets this design's
    states for its neighbours, ``rec["pieces"]`` the branch pieces a search near the guesses
    followed (name -> :class:`physics.arclength.Branch`)."""
    from .continuation import JUMP_PAST_FOLD_NM, below_onset, jump_case, sweep_case
    from .equilibrium import NM
    from .folds import locate_end, locate_fold, mirror_symmetric

    t0, t1 = tp_range
    warm = warm or {}
    src = warm.get("design_id")
    tol = 1e-6
    start = onset = end = None  # (equilibrium or boundary, how it was found)

    def direct(fn, state, ok, settings=WARM_FOLD):
        r = fn(case, state, settings)
        rec["solves"] += r.solves
        if r.converged and ok(r.equilibrium):
            return r
        return None

    if warm.get("start") is not None:
        eq = case.solve(t0, start=warm["start"])
        rec["solves"] += 1
        if eq.converged and eq.stable and eq.min_spacing_nm > 0:
            start = (eq, f"warm-started from design {src}'s")
    if warm.get("onset") is not None:
        r = direct(locate_fold, warm["onset"],
                   lambda e: t0 - tol <= e.protrusion_nm <= t1 + tol and e.min_spacing_nm > 0)
        if r is not None:
            onset = (r.boundary(1),
                     f"fold solved for directly from design {src}'s in {r.effort}")
    jump, jumped = None, False  # the contact state just past the onset, where the trace goes down from

    def jump_past(on):
        nonlocal jump, jumped
        if not jumped:
            jump, jumped = jump_case(case, on.point, on.tp_nm + JUMP_PAST_FOLD_NM), True
            rec["solves"] += 1
        return jump

    if onset is not None and warm.get("end") is not None:
        d_on = onset[0].min_spacing_nm
        st, side, which = warm["end"], None, ""
        if warm.get("end_mirror") is not None and jump_past(onset[0]) is not None:
            # neighbours' ends of both signs of roll (warm_start): this design's contact branch is
            # on the jump's side; its mirror-image sibling has a fold too, 2-4 nm lower
            side = np.sign(jump.roll_urad)
            if np.sign(st.v[2]) != side:
                st, which = warm["end_mirror"], " (from the neighbours whose end rolls as its jump does)"
        # (on an asymmetric slider, where the fold system does not converge from there, the
        # branch at that roll followed in roll to its fold: a sharp end's basin is small)
        r = direct(lambda c, state, settings: locate_end(c, state, settings, approach="roll"), st,
                   lambda e: t0 - tol <= e.protrusion_nm <= onset[0].tp_nm and below_onset(e, d_on)
                   and (side is None or np.sign(e.roll_urad) == side), WARM_END)
        if r is not None:
            end = (r.boundary(0),
                   f"{r.kind} solved for directly from design {src}'s neighbourhood{which} in {r.effort}")
    searched_end = False  # the contact branch was followed down already
    if onset is None and (warm.get("onset") is not None or guesses is not None):  # chained, then solved for
        if guesses is not None:
            on_guess, end_guess, margin = guesses
            near = "the guesses"
        else:
            on_guess = float(warm["onset"].v[3]) / NM
            end_guess = float(warm["end"].v[3]) / NM if warm.get("end") is not None else t0
            margin, near, starts = 1.0, f"design {src}'s", None
        lb = case.locate(on_guess, end_guess, tp_range, margin_nm=margin, starts=starts)
        rec["solves"] += lb.equilibria
        rec["pieces"] = lb.pieces
        how = f"located near {near} ({lb.equilibria} solves: {'; '.join(lb.messages)})"
        searched_end = True
        if lb.onset is not None:
            onset = (lb.onset, how)
            if lb.end is not None:
                end = (lb.end, how)
        elif start is not None:
            start = (start[0], f"{start[1]}; {how}")
    elif onset is None:  # the trace's path from a cold start
        tr = case.trace(tp_range, boundaries_only=True)
        rec["solves"] += sum(len(b.points) for _, b in tr.branches()) + (tr.jump is not None)
        searched_end = True
        fly = tr.flying
        if fly.points:
            start = (fly.points[0], "cold start")
        if tr.onset is None:
            if not fly.converged:
                rec["points"].append(_failure_row(base, _branch_id(base["design_id"], "flying"), "flying", fly.message))
            elif start is not None:
                start = (start[0], f"cold start; no onset in TP {t0:g}..{t1:g} nm")
        else:
            onset = (tr.onset, f"flying branch followed to its fold ({len(fly.points)} equilibria)")
            if tr.end is not None:
                end = (tr.end, f"contact branch followed down to its first loss ({len(tr.contact_down.points)} "
                       "equilibria)")
            elif tr.contact_down is not None and not tr.contact_down.converged:
                rec["points"].append(_failure_row(base, _branch_id(base["design_id"], "contact_down"), "contact_down",
                                                  tr.contact_down.message))
    if onset is not None and end is None and not searched_end:  # the trace's way: jump, down the contact branch
        jump_past(onset[0])
        # walked to its fold, then solved for (a symmetric slider's end is a branch point: followed as before)
        if jump is not None and not mirror_symmetric(case.model):
            d_on = onset[0].min_spacing_nm
            r = direct(lambda c, st, s: locate_end(c, st, s, approach="first"), jump,
                       lambda e: t0 - tol <= e.protrusion_nm <= onset[0].tp_nm and below_onset(e, d_on))
            if r is not None:
                end = (r.boundary(0),
                       f"contact branch walked from the jump past the onset to near its fold, the fold solved "
                       f"for ({r.effort})")
        if jump is not None and end is None:
            down = sweep_case(case, (jump.protrusion_nm, t0), start=jump, max_boundaries=1)
            rec["solves"] += len(down.points)
            if down.first_loss is not None:
                end = (down.first_loss, f"contact branch followed down to its first loss ({len(down.points)} "
                       "equilibria)")
            elif not down.converged:
                rec["points"].append(_failure_row(base, _branch_id(base["design_id"], "contact_down"), "contact_down",
                                                  down.message))
    fly = rec.get("pieces", {}).get("flying")
    if start is None and fly is not None and fly.points and fly.points[0].protrusion_nm == t0:
        start = (fly.points[0], "cold start")  # the search's own
    if start is None:
        eq = case.solve(t0)
        rec["solves"] += 1
        start = (eq, "cold start")
    rec["points"].insert(0, _point_row(base, "flying", 0, start[0], message=start[1]))
    states = {"design_id": base["design_id"], "start": start[0].state, "onset": None, "end": None}
    for kind, found, key in (("flying", onset, "onset"), ("contact_down", end, "end")):
        if found is None:
            continue
        b, how = found
        b = dataclasses.replace(b, index=1 if key == "onset" else 0)  # its row in this design's points
        rec["points"].append(_point_row(base, kind, b.index, b.point, message=how))
        rec["boundaries"].append(_boundary_row(base, kind, b))
        states[key] = b.point.state
    rec["states"] = states


def _failure_row(base, bid, kind, message) -> dict:
    row = {**base, "tp_nm": math.nan, "branch_id": bid, "branch_kind": kind, "point_index": -1,
           "arclength_nm": math.nan, "message": message}
    for c in OUTPUT_COLUMNS:
        row[c] = math.nan
    row.update(stable=False, converged=False, newton_iterations=0)
    return row


# ---------------------------------------------------------------------------------------
# storage


def _schema(kind: str, version: str = SCHEMA_VERSION):
    import pyarrow as pa

    inputs = [pa.field("design_id", pa.int64()), pa.field("tp_nm", pa.float64())]
    names = DESIGN_PARAMETERS if version == SCHEMA_VERSION else V10_PARAMETERS[1:]
    inputs += [pa.field(k, pa.float64()) for k in names]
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
            "design_space": space.to_dict(), "slider": _slider_record(space),
            "grid": space.grid, "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}


def _slider_record(space: DesignSpace) -> dict:
    """The slider in a dataset's metadata: its JSON form, or for a slider that has none (a
    CML rail.dat's recess map) its name and the files it was read from with their sha256."""
    slider = space.load_slider()
    try:
        return slider.to_json_dict()
    except ValueError:
        spec = space.slider if isinstance(space.slider, dict) else {"file": space.slider}
        return {"name": slider.name, "files": {k: {"path": str(v), "sha256": hashlib.sha256(Path(v).read_bytes())
                                                   .hexdigest()} for k, v in spec.items()}}


def _part(parts: Path, kind: str, design_id: int) -> Path:
    return parts / f"{kind}-{design_id:06d}.parquet"


class _BadPart(Exception):
    def __init__(self, reason: str, ids=()):
        super().__init__(reason)
        self.ids = list(ids)  # the design ids found inside, when readable


def _read_part(path: Path, kind: str, design_id: int, expected: dict):
    """(table, sha256 of the file, failure message) of a part, after checking that it is
    readable Parquet of the ``kind`` schema holding design ``design_id`` alone, with the
    design's parameter values ``expected``; raises :class:`_BadPart` saying why not."""
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    data = path.read_bytes()
    try:
        table = pq.read_table(pa.BufferReader(data))
    except Exception as exc:  # noqa: BLE001 - any reader failure: a truncated or foreign file
        raise _BadPart(f"not readable Parquet ({type(exc).__name__}: {' '.join(str(exc).split())[:200]})") from None
    want = _schema(kind)
    if table.schema.equals(_schema(kind, "1.0"), check_metadata=False):
        table = _upgrade(table, kind, expected)
    if not table.schema.equals(want, check_metadata=False):
        got = {f.name: f.type for f in table.schema}
        missing = [f.name for f in want if f.name not in got]
        extra = [n for n in got if want.get_field_index(n) < 0]
        wrong = [f.name for f in want if f.name in got and got[f.name] != f.type]
        what = "; ".join(f"{k} {v}" for k, v in (("missing", missing), ("unexpected", extra),
                                                  ("other types", wrong)) if v) or "column order"
        raise _BadPart(f"not the {kind} schema {SCHEMA_VERSION} ({what})")
    ids = [x for x in pc.unique(table.column("design_id")).to_pylist()]
    if None in ids:
        raise _BadPart("rows without a design id", [x for x in ids if x is not None])
    if ids and ids != [design_id]:
        raise _BadPart(f"holds design(s) {sorted(ids)}, not design {design_id}", ids)
    meta = table.schema.metadata or {}
    try:
        meta_id = json.loads(meta[b"design_id"]) if b"design_id" in meta else design_id
        failed = json.loads(meta.get(b"design_failed", b'""')) or ""
    except ValueError:
        raise _BadPart("unreadable metadata", ids) from None
    if meta_id != design_id:
        raise _BadPart(f"its metadata names design {meta_id!r}, not design {design_id}", ids)
    if kind == "points" and table.num_rows == 0:
        raise _BadPart("no rows (every design has at least one points record)", ids)
    bid = table.column("branch_id").to_numpy(zero_copy_only=False)
    if len(bid) and not np.all((bid >= 8 * design_id) & (bid < 8 * design_id + 8)):
        raise _BadPart(f"branch ids {sorted(set(bid.tolist()))[:4]} are not design {design_id}'s", ids)
    for k, v in expected.items():
        col = table.column(k).to_numpy(zero_copy_only=False).astype(float)
        ok = np.isclose(col, v, rtol=1e-12, atol=0.0, equal_nan=True)
        if not ok.all():
            raise _BadPart(f"its {k} is {float(col[~ok][0])!r}, design {design_id}'s is {float(v)!r}", ids)
    return table, hashlib.sha256(data).hexdigest(), failed


def _upgrade(table, kind: str, values: dict):
    """A schema-1.0 table in the current schema: the parameter columns 1.0 did not have
    get the design's ``values`` (schema 1.0 had no way to set them: they are the defaults
    the design ran at)."""
    import pyarrow as pa

    n = table.num_rows
    cols = {f.name: (table.column(f.name) if f.name in table.column_names else pa.array([values[f.name]] * n, f.type))
            for f in _schema(kind)}
    return pa.table(cols, schema=_schema(kind)).replace_schema_metadata(table.schema.metadata)


def _move_aside(path: Path, reason: str) -> None:
    bad = path.with_name(path.name + ".bad")
    k = 1
    while bad.exists():
        bad = path.with_name(f"{path.name}.{k}.bad")
        k += 1
    os.replace(path, bad)
    warnings.warn(f"{path}: {reason}; moved to {bad.name}, the design is traced again", RuntimeWarning, stacklevel=4)


def _scan_design(parts: Path, design: dict, expected: dict):
    """The stored state of one design: None (not done), or its ``info`` (file digests and
    row counts, failure message).  A bad pair is moved aside with a warning (None)."""
    i = int(design["design_id"])
    pts, bds = _part(parts, "points", i), _part(parts, "boundaries", i)
    if not pts.exists():
        return None
    info = {}
    for kind, path in (("points", pts), ("boundaries", bds)):
        try:
            if not path.exists():
                raise _BadPart(f"its {kind} part {path.name} is missing")
            table, sha, failed = _read_part(path, kind, i, expected)
        except _BadPart as exc:
            missing = not path.exists()
            for p in (pts, bds):
                if p.exists():
                    _move_aside(p, str(exc) if p == path or missing else f"its {kind} part {path.name} is bad ({exc})")
            return None
        info[kind] = (sha, table.num_rows)
        if kind == "points":
            info["failed"] = failed
    return info


def _digest(designs: list[dict], info: dict) -> str:
    h = hashlib.sha256()
    for d in designs:
        i = int(d["design_id"])
        h.update(f"{i}:{info[i]['points'][0]}:{info[i]['boundaries'][0]}\n".encode())
    return h.hexdigest()


def _merged_problem(out: Path, designs: list[dict], info: dict, digest: str) -> str | None:
    """Why the merged tables of ``out`` are not those of its current parts (None when
    they are)."""
    import pyarrow.parquet as pq

    for kind in ("boundaries", "points"):
        path = out / f"{kind}.parquet"
        if not path.exists():
            return f"{path.name} is missing"
        try:
            pf = pq.ParquetFile(path)
            schema = pf.schema_arrow
            if not schema.equals(_schema(kind), check_metadata=False):
                return f"{path.name} has another schema"
            meta = schema.metadata or {}
            if json.loads(meta.get(b"schema_version", b"null")) != SCHEMA_VERSION:
                return f"{path.name} has another schema version"
            if json.loads(meta.get(b"parts_sha256", b"null")) != digest:
                return f"{path.name} was not built from the current parts"
            ids = pq.read_table(path, columns=["design_id"]).column(0).to_numpy(zero_copy_only=False)
        except Exception as exc:  # noqa: BLE001 - unreadable, truncated
            return f"{path.name} is unreadable ({type(exc).__name__}: {' '.join(str(exc).split())[:200]})"
        uniq, counts = np.unique(ids, return_counts=True)
        have = dict(zip(uniq.tolist(), counts.tolist()))
        want = {int(d["design_id"]): info[int(d["design_id"])][kind][1] for d in designs}
        if have != {k: n for k, n in want.items() if n}:
            return f"{path.name} does not hold the parts' rows"
    return None


def _preflight(space: DesignSpace, designs: list[dict]):
    """(slider, each design's parameter values): a design space whose slider does not load
    or whose designs have no valid inputs cannot run at all."""
    try:
        slider = space.load_slider()
    except (ValueError, OSError) as exc:
        raise ValueError(f"design space {space.name!r}: slider {space.slider!r} does not load: {exc}") from None
    expected = {}
    for d in designs:
        try:
            expected[int(d["design_id"])] = full_inputs(space, d, slider)
        except (ValueError, TypeError) as exc:
            raise ValueError(f"design space {space.name!r}: design {d['design_id']} ({_short(d)}) has invalid "
                             f"inputs: {exc}") from None
    return slider, expected


def _all_designs(space: DesignSpace, out: Path, extra: list[dict] | None = None) -> list[dict]:
    designs = space.designs() + stored_extra_designs(space, out, extra)
    ids = [int(d["design_id"]) for d in designs]
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise DatasetError(f"{out}: design id(s) {dup} are used twice (is {out / 'extra_designs.json'} edited?)")
    return designs


def _lock(out: Path):
    parts = out / "parts"
    parts.mkdir(parents=True, exist_ok=True)
    return folder_lock(parts, label=out, what="this dataset", error=DatasetLockedError)


def _check_space_file(out: Path, space: DesignSpace) -> None:
    spec = out / "space.json"
    want = json.loads(json.dumps(space.to_dict()))
    if spec.exists():
        try:
            old = json.loads(spec.read_text(encoding="utf-8"))
        except ValueError as exc:
            raise DatasetError(f"{spec}: unreadable ({exc}); it records the dataset's design space") from None
        if old == want:
            return
        diff = sorted(k for k in set(old) | set(want) if old.get(k) != want.get(k))
        grows = (diff == ["samples"] and want.get("sampler") == "sobol" and isinstance(old.get("samples"), int)
                 and want["samples"] > old["samples"])
        if grows and (out / "extra_designs.json").exists():
            raise DatasetError(f"{out} holds extra designs numbered from {old['samples']}: its Sobol sample "
                               f"cannot grow to {want['samples']} (generate the larger space into another folder)")
        if not grows:
            why = (" (a Sobol dataset can grow: more samples, everything else the same)"
                   if diff == ["samples"] else "")
            raise DatasetError(f"{out} holds a dataset of a different design space (differs in {diff}){why}; "
                               "use another folder")
    # a Sobol sequence's first n points do not depend on how many are drawn: the designs
    # already traced keep their ids and are skipped, the new ones are added
    atomic_write_text(spec, json.dumps(want, indent=1))


def _fmt_failures(failed: dict, limit: int = 8) -> str:
    items = [f"{i} ({' '.join(str(why).split())[:160]})" for i, why in sorted(failed.items())]
    more = f", and {len(items) - limit} more" if len(items) > limit else ""
    return ", ".join(items[:limit]) + more


def generate(space: DesignSpace | str | Path, out_dir, workers: int | None = None, executor: Executor | None = None,
             progress: bool = True, limit: int | None = None, on_design=None,
             extra_designs: list[dict] | None = None, allow_failures: bool = False) -> Path:
    """Generate (or resume) the dataset of ``space`` into ``out_dir``; returns the folder.

    Designs run in parallel on a local process pool (``workers``, default all CPUs) or on
    any ``concurrent.futures.Executor`` (e.g. ``dask.distributed.Client().get_executor()``).
    Each finished design is written atomically to ``parts/``; rerunning the same command
    checks those (a bad one is moved aside and traced again) and skips them.  ``limit``
    stops after that many new designs (for trials); ``on_design`` is called with each
    finished design's record (points, boundaries, seconds, worker peak memory).

    ``extra_designs`` (dicts of design-parameter values, e.g. an active learner's
    proposals) are appended to the sampled ones: they get the next design ids, are kept in
    ``extra_designs.json`` (so a resumed or later run knows them), and are traced and
    consolidated like the others.  A proposal equal to a design already there is skipped.

    Raises :class:`DatasetLockedError` if another process is writing ``out_dir``, and
    :class:`GenerationError` after storing everything else if any design of the dataset
    failed (see the module docstring; ``allow_failures=True`` warns instead)."""
    if not isinstance(space, DesignSpace):
        space = DesignSpace.load(space)
    out = Path(out_dir)
    parts = out / "parts"
    with _lock(out):
        for folder in (parts, out):
            remove_stale_temps(folder)  # left by a killed writer: no other writer runs now
        _check_space_file(out, space)
        designs = _all_designs(space, out, extra_designs)
        _, expected = _preflight(space, designs)
        info = {}
        for d in designs:
            rec = _scan_design(parts, d, expected[int(d["design_id"])])
            if rec is not None:
                info[int(d["design_id"])] = rec
        known = {_part(parts, k, int(d["design_id"])).name for d in designs for k in ("points", "boundaries")}
        strays = sorted(p.name for p in parts.glob("*.parquet") if p.name not in known)
        if strays:
            warnings.warn(f"{parts}: {strays[:5]}{'...' if len(strays) > 5 else ''} are no design of this dataset; "
                          "ignored", RuntimeWarning, stacklevel=2)
        todo = [d for d in designs if int(d["design_id"]) not in info]
        if limit is not None:
            todo = todo[:limit]
        errors = {}
        states = {}  # boundaries mode: design id -> (unit coordinates, solver states) of this run's designs

        def store(job, rec):
            i = int(job[1]["design_id"])
            pts, bds = _part(parts, "points", i), _part(parts, "boundaries", i)
            meta = {"schema_version": SCHEMA_VERSION, "design_id": i}
            try:
                _write_table(rec["boundaries"], "boundaries", bds, meta)
                # written last: its presence marks the design done
                _write_table(rec["points"], "points", pts, {**meta, "design_failed": rec.get("failed", "")})
            except Exception as exc:  # noqa: BLE001 - a full disk, an I/O error: report, go on with the others
                if not pts.exists():
                    bds.unlink(missing_ok=True)
                errors[i] = f"its part could not be written: {type(exc).__name__}: {exc}"
                return
            sha = lambda p: hashlib.sha256(p.read_bytes()).hexdigest()  # noqa: E731
            info[i] = {"points": (sha(pts), len(rec["points"])), "boundaries": (sha(bds), len(rec["boundaries"])),
                       "failed": rec.get("failed", "")}
            if rec.get("states") is not None and not rec.get("failed"):
                states[i] = (design_units(space, [job[1]])[0], rec["states"])
            if on_design is not None:
                on_design(rec)

        def on_error(job, exc):
            errors[int(job[1]["design_id"])] = f"{type(exc).__name__}: {exc}"

        prepare = None
        if space.mode == "boundaries":  # each design warm-started from its nearest finished neighbour
            todo = [todo[k] for k in path_order(design_units(space, todo))]

            def prepare(job):
                warm = warm_start(states, design_units(space, [job[1]])[0])
                return job if warm is None else (*job, warm)

        run_parallel(trace_design, [(space.to_dict(), d) for d in todo], store, executor, workers or os.cpu_count(),
                     progress, desc=f"dataset {space.name}", total=len(designs), done=len(designs) - len(todo),
                     on_error=on_error, prepare=prepare)
        complete = all(int(d["design_id"]) in info for d in designs)
        if complete:
            problem = _merged_problem(out, designs, info, _digest(designs, info))
            if problem is not None:  # an unchanged dataset keeps its files
                # (new designs traced in this run are a reason to rebuild, not news)
                if not todo and ((out / "points.parquet").exists() or (out / "boundaries.parquet").exists()):
                    warnings.warn(f"{out}: {problem}; rebuilding the merged tables from the parts", RuntimeWarning,
                                  stacklevel=2)
                try:
                    consolidate(out, space)
                except OSError as exc:
                    raise DatasetError(f"{out}: the merged tables could not be written ({type(exc).__name__}: "
                                       f"{exc}); the parts are intact, rerun to consolidate") from exc
        failed = {i: f"traced with an error, kept as a failure record: {r['failed']}"
                  for i, r in info.items() if r["failed"]}
        failed.update({i: f"not stored: {why}" for i, why in errors.items()})
    if failed:
        n_stored = sum(1 for why in failed.values() if not why.startswith("not stored"))
        msg = (f"{out}: {len(failed)} of {len(designs)} designs failed: {_fmt_failures(failed)}."
               + (" Rerun the same command to retry the designs not stored." if errors else "")
               + (f" The {n_stored} traced with an error stay in the dataset as failure records (delete their "
                  "parts/*-NNNNNN.parquet to retry them)." if n_stored else ""))
        if not allow_failures:
            raise GenerationError(msg, out, failed, len(designs), complete)
        warnings.warn(msg, RuntimeWarning, stacklevel=2)
    return out


# a roll below this (rad) counts as none: the end of a mirror-symmetric design (warm_start)
MIRROR_ROLL_RAD = 1e-8


def warm_start(finished: dict, u: np.ndarray) -> dict | None:
    """A warm start (:func:`locate_design`'s ``warm``) for the design at unit coordinates
    ``u`` from ``finished`` designs (design id -> (unit coordinates, states)): for each of the
    start, onset and end, the nearest finished design's solver state with its (h_te, pitch,
    roll, TP) predicted by a linear least-squares fit over the 2 (dims + 1) nearest designs
    that have it (the nearest's own when fewer than dims + 2 have it).  None without
    finished designs.

    The end is fitted on each side of roll = 0 apart, and where the nearest designs hold
    ends of both signs the other side's is ``end_mirror``: on a nearly mirror-symmetric
    slider the contact branch's end is one of two mirror-image folds (roll of either sign),
    the one met first going down in TP, and which one it is changes where the asymmetry (the
    skew) changes sign, with a jump in roll -- a fit across it predicts a roll near 0, from
    which the fold system finds neither."""
    if not finished:
        return None
    from .equilibrium import SolverState

    ids = list(finished)
    units = np.array([finished[i][0] for i in ids]).reshape(len(ids), len(u))
    order = np.argsort(np.sum((units - u) ** 2, axis=1), kind="stable")
    warm = {"design_id": ids[order[0]]}
    dims = len(u)

    def predicted(key, have):
        near = finished[ids[have[0]]][1][key]
        use = have[: 2 * (dims + 1)]
        if dims and len(use) >= dims + 2:
            A = np.hstack([np.ones((len(use), 1)), units[use] - u])
            V = np.array([finished[ids[k]][1][key].v for k in use])
            coef, *_ = np.linalg.lstsq(A, V, rcond=None)
            near = SolverState(near.p, coef[0], near.shape)
        return near

    for key in ("start", "onset", "end"):
        have = [k for k in order if finished[ids[k]][1].get(key) is not None]
        if not have:
            warm[key] = None
            continue
        warm[key] = predicted(key, have)
        if key == "end":
            roll = np.array([finished[ids[k]][1][key].v[2] for k in have])
            side = np.where(np.abs(roll) > MIRROR_ROLL_RAD, np.sign(roll), 0.0)  # 0: a symmetric slider's end
            nearest = side[: 2 * (dims + 1)]
            if np.any(nearest > 0) and np.any(nearest < 0):  # both signs among the nearest: a fit on each side
                first = nearest[nearest != 0][0]
                warm["end"] = predicted(key, [k for k, sd in zip(have, side) if sd == first])
                warm["end_mirror"] = predicted(key, [k for k, sd in zip(have, side) if sd == -first])
    return warm


def design_units(space: DesignSpace, designs: list[dict]) -> np.ndarray:
    """(n, n_varied) coordinates of ``designs`` in the unit cube of the space's varied ranges."""
    names = space.varied
    lo = np.array([space.parameters[k][0] for k in names], float)
    hi = np.array([space.parameters[k][1] for k in names], float)
    x = np.array([[float(d[k]) for k in names] for d in designs], float).reshape(len(designs), len(names))
    return (x - lo) / (hi - lo)


def path_order(u: np.ndarray) -> list[int]:
    """A greedy nearest-neighbour path through the points ``u`` (n, dims), from the first:
    designs run in this order start near one just finished."""
    n = len(u)
    if n == 0:
        return []
    left = np.ones(n, bool)
    order = [0]
    left[0] = False
    for _ in range(n - 1):
        d = np.sum((u - u[order[-1]]) ** 2, axis=1)
        d[~left] = np.inf
        k = int(np.argmin(d))
        order.append(k)
        left[k] = False
    return order


def design_key(space: DesignSpace, design: dict) -> tuple:
    """A design's identity within ``space``: its varied parameters, rounded to 1e-12."""
    return tuple(round(float(design[k]), 12) for k in space.varied)


def stored_extra_designs(space: DesignSpace, out: Path, new: list[dict] | None) -> list[dict]:
    """The extra designs stored in ``out/extra_designs.json``, with ``new`` ones appended
    (validated, numbered after every design so far, duplicates dropped)."""
    path = out / "extra_designs.json"
    extra = json.loads(path.read_text()) if path.exists() else []
    if not new:
        return extra
    varied = space.varied
    fixed = space.fixed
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
            if BY_NAME[k].problem(v):
                raise ValueError(f"extra design {d}: {BY_NAME[k].problem(v)}")
        key = design_key(space, d)
        if key in seen:
            continue
        seen.add(key)
        extra.append(space.complete({"design_id": next_id, **fixed, **{k: float(d[k]) for k in varied}}))
        next_id += 1
    atomic_write_text(path, json.dumps(extra, indent=1))
    return extra


def consolidate(out_dir, space: DesignSpace) -> None:
    """Merge ``parts/`` into ``points.parquet`` and ``boundaries.parquet`` (each atomic).

    Every design of the dataset (sampled and extra) must have one valid pair of parts;
    otherwise :class:`DatasetError` names the missing, duplicated and bad ones and nothing
    is written.  Holds the dataset's lock (re-entrant: :func:`generate` calls it)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    out = Path(out_dir)
    parts = out / "parts"
    if not parts.is_dir():
        raise DatasetError(f"{out}: no parts/ to consolidate")
    with _lock(out):
        designs = _all_designs(space, out)
        _, expected = _preflight(space, designs)
        tables = {"points": [], "boundaries": []}
        info, bad, holders = {}, [], {}
        for d in designs:
            i = int(d["design_id"])
            rec = {}
            for kind in ("points", "boundaries"):
                path = _part(parts, kind, i)
                if not path.exists():
                    bad.append(f"{path.name} is missing")
                    continue
                try:
                    table, sha, failed = _read_part(path, kind, i, expected[i])
                except _BadPart as exc:
                    bad.append(f"{path.name}: {exc}")
                    if kind == "points":
                        for j in exc.ids:
                            holders.setdefault(j, []).append(path.name)
                    continue
                if kind == "points":
                    holders.setdefault(i, []).append(path.name)
                tables[kind].append(table.replace_schema_metadata(None))
                rec[kind] = (sha, table.num_rows)
            if len(rec) == 2:
                info[i] = rec
        ids = [int(d["design_id"]) for d in designs]
        missing = [i for i in ids if i not in holders]
        duplicated = {i: names for i, names in sorted(holders.items()) if len(names) > 1}
        if bad or missing or duplicated:
            what = []
            if missing:
                what.append(f"missing design(s) {missing}")
            if duplicated:
                what.append("duplicated design(s) " + ", ".join(f"{i} (in {', '.join(n)})"
                                                               for i, n in duplicated.items()))
            if bad:
                what.append(f"bad or missing parts: {'; '.join(bad[:10])}{'; ...' if len(bad) > 10 else ''}")
            raise DatasetError(f"{out}: cannot consolidate: {'; '.join(what)}. Nothing was written; rerun "
                               "generate to trace the missing and bad designs")
        merged = {k: pa.concat_tables(v) if v else _schema(k).empty_table() for k, v in tables.items()}
        got = merged["points"].column("design_id").to_numpy(zero_copy_only=False)
        if sorted(set(got.tolist())) != sorted(ids):  # every part holds its own design alone: a safeguard
            raise DatasetError(f"{out}: cannot consolidate: the parts hold designs {sorted(set(got.tolist()))}, "
                               f"the dataset has {sorted(ids)}")
        meta = {**provenance(space), "parts_sha256": _digest(designs, info)}
        meta = {k: json.dumps(v) for k, v in meta.items()}
        for kind in ("boundaries", "points"):  # points last: read_metadata looks for it
            with atomic_target(out / f"{kind}.parquet") as tmp:
                pq.write_table(merged[kind].replace_schema_metadata(meta), tmp, compression="zstd")


def read_metadata(path) -> dict:
    """The dataset's metadata (design space, solver settings, ...), decoded, without
    reading its rows."""
    import pyarrow.parquet as pq

    path = Path(path)
    if not (path / "points.parquet").exists():
        raise FileNotFoundError(f"{path}: no dataset here (no points.parquet)")
    meta = {k.decode(): json.loads(v) for k, v in (pq.read_schema(path / "points.parquet").metadata or {}).items()}
    if meta.get("schema_version") not in READABLE_VERSIONS:
        raise ValueError(f"{path}: schema version {meta.get('schema_version')!r}, this reader knows "
                         f"{', '.join(READABLE_VERSIONS)}")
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
