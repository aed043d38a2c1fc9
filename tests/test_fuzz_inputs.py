"""Property-based fuzzing of the slider loaders (hypothesis): malformed slider JSON and CML
rail.dat / run.dat files either load into a slider whose numbers are all finite, or raise
the documented error -- :class:`physics.SliderFormatError` naming the file and the field
(JSON) or the file and the line (CML), or ``NotImplementedError`` naming the file for a CML
feature the project does not support -- never another exception, a hang, a NaN or a
warning other than the geometry and CML warnings.  A misspelled key anywhere in a slider
JSON is always reported.  Two small properties cover the numeric entry points too:
``InterfaceParams`` accepts a value or raises ValueError naming the field, and
``interface_pressures`` returns finite, non-negative pressures or (for a NaN spacing)
raises ValueError.

Only loading is exercised (no solver), so the module runs in seconds.  The inputs tried are
counted per loader and reported at the end of the module (a line in the terminal output;
``HDI_FUZZ_COUNTS=path.json`` also writes them to a file).  ``HDI_FUZZ_SCALE=k`` multiplies
the number of examples per test (default: 300 for each test, 100 for JSON text corruption).
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import json
import math
import os
import re
import signal
import warnings
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from physics import SliderFormatError, load_slider
from physics.cml import CMLPolygon, CMLRail, CMLRun, CMLWall, CMLWarning, read_cml, save_cml, write_rail, write_run
from physics.interface import PART_NAMES, InterfaceParams, interface_pressures
from physics.slider import SliderGeometryWarning, slider_from_dict

EXAMPLES = max(1, int(300 * float(os.environ.get("HDI_FUZZ_SCALE", "1"))))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much,
                                       HealthCheck.function_scoped_fixture])
TIME_LIMIT_S = 10  # per example: a loader that takes longer than this hangs

# inputs tried / loaded / rejected, per loader (module level, reported at the end)
COUNTS: dict[str, Counter] = {}
ALLOWED_WARNINGS = (SliderGeometryWarning, CMLWarning)
MM = 1e-3


def count(target: str, outcome: str) -> None:
    c = COUNTS.setdefault(target, Counter())
    c["tried"] += 1
    c[outcome] += 1


@pytest.fixture(scope="module", autouse=True)
def report_counts(request):
    yield
    total = sum(c["tried"] for c in COUNTS.values())
    parts = [f"{name}: {c['tried']} tried ({c['loaded']} loaded, {c['rejected']} rejected, "
             f"{c['warned']} warned)" for name, c in sorted(COUNTS.items())]
    line = f"fuzz inputs: {total} in all; " + "; ".join(parts)
    capture = request.config.pluginmanager.getplugin("capturemanager")
    with capture.global_and_fixture_disabled() if capture is not None else contextlib.nullcontext():
        print("\n" + line)
    if os.environ.get("HDI_FUZZ_COUNTS"):
        Path(os.environ["HDI_FUZZ_COUNTS"]).write_text(
            json.dumps({"total": total, **{k: dict(v) for k, v in COUNTS.items()}}, indent=1))


@contextlib.contextmanager
def time_guard(seconds: int = TIME_LIMIT_S):
    """Fail an example that runs longer than ``seconds`` (a hang) where SIGALRM exists."""
    if not hasattr(signal, "SIGALRM"):
        yield
        return

    def on_alarm(signum, frame):
        raise TimeoutError(f"a loader ran longer than {seconds} s on one input")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def finite(value, what: str) -> None:
    if isinstance(value, (tuple, list)):
        for i, v in enumerate(value):
            finite(v, f"{what}[{i}]")
        return
    assert isinstance(value, (int, float)) and math.isfinite(value), f"{what} = {value!r} is not finite"


def check_slider(s) -> None:
    """Every number of a loaded slider, and its recess map on a coarse grid, is finite."""
    for name in ("length_m", "width_m", "thickness_m", "base_recess_m", "pivot_m", "transducer_m", "edges_x_m",
                 "edges_y_m", "step_edges_m"):
        finite(getattr(s, name), name)
    for f in dataclasses.fields(s.conditions):
        v = getattr(s.conditions, f.name)
        if not isinstance(v, str) and v is not None:
            finite(v, f"conditions.{f.name}")
    for k, r in enumerate(s.regions):
        finite(r.recess_m, f"regions[{k}].recess_m")
        finite(r.polygon, f"regions[{k}].polygon")
    if s.protrusion is not None:
        for f in dataclasses.fields(s.protrusion):
            finite(getattr(s.protrusion, f.name), f"protrusion.{f.name}")
    X, Y = np.meshgrid(np.linspace(0, s.length_m, 9), np.linspace(0, s.width_m, 7))
    assert np.isfinite(s.recess(X, Y)).all(), "the recess map has non-finite values"


def load_and_check(target: str, load, source: str, field_pattern: str):
    """Run ``load()``; a returned slider must be finite, an error must be documented and
    name ``source`` and match ``field_pattern``; only geometry/CML warnings may appear."""
    with warnings.catch_warnings(record=True) as caught, time_guard():
        warnings.simplefilter("always")
        try:
            slider = load()
        except SliderFormatError as exc:
            msg = str(exc)
            assert source in msg, f"the error does not name the file: {msg}"
            assert re.search(field_pattern, msg), f"the error does not name the field or line: {msg}"
            count(target, "rejected")
            slider = None
        except NotImplementedError as exc:  # documented for unsupported CML features
            assert target.startswith("cml"), f"NotImplementedError from the JSON loader: {exc}"
            assert source in str(exc), f"the error does not name the file: {exc}"
            count(target, "rejected")
            slider = None
        if slider is not None:
            check_slider(slider)
            count(target, "loaded")
    bad = [w for w in caught if not issubclass(w.category, ALLOWED_WARNINGS)]
    assert not bad, f"unexpected warnings: {[f'{w.category.__name__}: {w.message}' for w in bad]}"
    if caught:
        COUNTS[target]["warned"] += 1
    return slider


# ---------------------------------------------------------------------------------------
# slider JSON

BASE_JSON = load_slider("femto-public").to_json_dict()
JSON_KEYS = sorted({"top level", "slider", "JSON", "regions", "operating", "protrusion", "polygon", "length_mm",
                    "width_mm", "thickness_mm", "base_recess_nm", "transducer_mm", "pivot_mm", "recess_nm",
                    "center_mm", "half_width_mm", "base_peak_nm", "steepened_scale", "flattened_scale", "name",
                    "description", "disk_speed_m_s", "skew_deg", "ambient_pressure_pa", "mean_free_path_nm",
                    "viscosity_pa_s", "load_gf", "pitch_static_torque_uNm", "roll_static_torque_uNm", "slip",
                    "disk_radius_mm", "shear_mean_free_path", "imf_a_j", "imf_b_jm6", "unknown key",
                    "appears twice"})
JSON_FIELD = "|".join(re.escape(k) for k in JSON_KEYS)


def paths(obj, prefix=()):
    """Every (container path, key) in a JSON document."""
    out = []
    if isinstance(obj, dict):
        for k, v in obj.items():
            out.append(prefix + (k,))
            out += paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out.append(prefix + (i,))
            out += paths(v, prefix + (i,))
    return out


def at(doc, path):
    for k in path:
        doc = doc[k]
    return doc


BAD_VALUES = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, 0, 0.0, -1, -1e-9, 1e300, -1e300, 1e-300, 10**400, -(10**30),
                     True, False, None, "", "1.0", "nan", [], {}, [1.0], [math.nan, 1.0], [[0, 0]], {"x": 1}]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**20), max_value=10**20),
    st.text(max_size=5),
).map(copy.deepcopy)  # sampled lists and dicts must not be shared between examples


def misspell(key: str, draw) -> str:
    how = draw(st.sampled_from(["drop", "add", "swap", "case", "suffix"]))
    i = draw(st.integers(0, max(len(key) - 1, 0)))
    if how == "drop" and len(key) > 1:
        return key[:i] + key[i + 1:]
    if how == "add":
        return key[:i] + draw(st.sampled_from("abxs_")) + key[i:]
    if how == "swap" and len(key) > 2 and i < len(key) - 1 and key[i] != key[i + 1]:
        return key[:i] + key[i + 1] + key[i] + key[i + 2:]
    if how == "case" and key.upper() != key:
        return key.upper()
    return key + "_x"


def polygon_mutation(poly: list, draw) -> list:
    how = draw(st.sampled_from(["empty", "one", "two", "reverse", "bowtie", "non_numeric", "three_coords",
                                "far", "outside", "overhang", "nested", "duplicate", "collinear"]))
    p = copy.deepcopy(poly)
    numeric = all(isinstance(v, list) and len(v) == 2 and all(isinstance(c, (int, float)) for c in v) for v in p)
    if how in ("bowtie", "non_numeric", "three_coords", "far", "outside", "overhang") and not (numeric and p):
        how = "empty"
    if how == "empty":
        return []
    if how == "one":
        return p[:1]
    if how == "two":
        return p[:2]
    if how == "reverse":
        return p[::-1]
    if how == "bowtie" and len(p) >= 4:
        p[1], p[2] = p[2], p[1]
        return p
    if how == "non_numeric":
        p[draw(st.integers(0, len(p) - 1))] = [draw(BAD_VALUES), 0.1]
        return p
    if how == "three_coords":
        p[0] = p[0] + [0.0]
        return p
    if how == "far":
        return [[x * 1e6, y * 1e6] for x, y in p]
    if how == "outside":
        return [[x + 2.0, y] for x, y in p]
    if how == "overhang":
        return [[x + 0.3, y - 0.2] for x, y in p]
    if how == "nested":
        return [p]
    if how == "duplicate":
        return [p[0]] * len(p)
    return [[0.1, 0.1], [0.2, 0.2], [0.3, 0.3]]


@st.composite
def mutated_json(draw):
    doc = copy.deepcopy(BASE_JSON)
    doc["protrusion"]["description"] = "a comment"
    for _ in range(draw(st.integers(1, 4))):
        all_paths = [p for p in paths(doc) if p]
        how = draw(st.sampled_from(["drop", "misspell", "value", "scale", "polygon", "unknown", "operating"]))
        if how == "polygon" and isinstance(doc.get("regions"), list) and doc["regions"]:
            k = draw(st.integers(0, len(doc["regions"]) - 1))
            reg = doc["regions"][k]
            if isinstance(reg, dict) and isinstance(reg.get("polygon"), list):
                reg["polygon"] = polygon_mutation(reg["polygon"], draw)
            continue
        if how == "operating":
            op = doc.get("operating")
            if isinstance(op, dict):
                key = draw(st.sampled_from(sorted(op) + ["disk_radius_mm", "shear_mean_free_path", "imf_a_j",
                                                         "imf_b_jm6"]))
                op[key] = draw(st.one_of(BAD_VALUES, st.floats(1e-12, 1e12)))
            continue
        if how == "unknown":
            dicts = [()] + [p for p in all_paths if isinstance(at(doc, p), dict)]
            target = at(doc, draw(st.sampled_from(dicts)))
            target[draw(st.sampled_from(["notes", "_comment", "colour", "load_g", "Length_mm", "source"]))] = 1
            continue
        if not all_paths:
            continue
        path = draw(st.sampled_from(all_paths))
        parent, key = at(doc, path[:-1]), path[-1]
        if how == "drop":
            del parent[key]
        elif how == "misspell" and isinstance(key, str):
            parent[misspell(key, draw)] = parent.pop(key)
        elif (how == "scale" and isinstance(parent[key], (int, float)) and not isinstance(parent[key], bool)
              and abs(parent[key]) <= 1e300):  # (an int past the float range, e.g. 10**400, cannot be scaled)
            parent[key] = parent[key] * 10.0 ** draw(st.integers(-12, 12))
        else:
            parent[key] = draw(BAD_VALUES)
    return doc


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


@FUZZ
@given(doc=mutated_json())
def test_fuzz_slider_json(doc, scratch):
    path = scratch / "slider.json"
    path.write_text(json.dumps(doc, allow_nan=True), encoding="utf-8")
    load_and_check("json", lambda: load_slider(path), str(path), JSON_FIELD)


@FUZZ
@given(data=st.data())
def test_fuzz_misspelled_key_is_always_reported(data):
    """A misspelled key anywhere in the file is an error naming it (never silently a default)."""
    doc = copy.deepcopy(BASE_JSON)
    doc["protrusion"]["description"] = "a comment"
    dict_paths = [()] + [p for p in paths(doc) if isinstance(at(doc, p), dict)]
    path = data.draw(st.sampled_from(dict_paths))
    obj = at(doc, path)
    key = data.draw(st.sampled_from(sorted(obj)))
    wrong = misspell(key, data.draw)
    if wrong in obj or wrong == "description":
        wrong = key + "_x"
    obj[wrong] = obj.pop(key)
    with time_guard():
        try:
            slider_from_dict(doc, "fuzz.json")
        except SliderFormatError as exc:
            msg = str(exc)
            count("json-misspelled", "rejected")
            assert "fuzz.json" in msg and "unknown key" in msg and wrong in msg, msg
            return
    count("json-misspelled", "loaded")
    raise AssertionError(f"the misspelled key {wrong!r} (for {key!r}) was accepted")


TEXT = json.dumps(BASE_JSON, indent=1)


@st.composite
def corrupted_json_text(draw):
    text = TEXT
    for _ in range(draw(st.integers(1, 3))):
        how = draw(st.sampled_from(["truncate", "insert", "delete", "duplicate_key", "nest", "number"]))
        i = draw(st.integers(0, len(text)))
        if how == "truncate":
            text = text[:i]
        elif how == "insert":
            text = text[:i] + draw(st.sampled_from([",", "}", "]", "{", "[", ":", '"', "NaN", "Infinity", "-",
                                                    "1e999", "9" * 5000, "\x00", "null", "true"])) + text[i:]
        elif how == "delete":
            text = text[:i] + text[i + draw(st.integers(1, 20)):]
        elif how == "duplicate_key":
            text = text.replace('"width_mm": 0.7', '"width_mm": 0.7, "width_mm": 7', 1)
        elif how == "nest":
            text = text.replace('"regions": [', '"regions": ' + "[" * 100_000, 1)
        else:
            text = re.sub(r"\d+\.\d+", lambda m: draw(st.sampled_from(["NaN", "-Infinity", "1e400", "0",
                                                                       m.group(0)])), text, count=5)
    return text


@settings(FUZZ, max_examples=max(EXAMPLES // 3, 1))
@given(text=corrupted_json_text())
def test_fuzz_slider_json_text(text, scratch):
    path = scratch / "text.json"
    path.write_text(text, encoding="utf-8")
    load_and_check("json-text", lambda: load_slider(path), str(path), JSON_FIELD)


# ---------------------------------------------------------------------------------------
# CML rail.dat / run.dat (valid files from the project's own writer, then corrupted)

def _valid_cml(folder: Path) -> tuple[str, str]:
    """rail.dat with flat, ramp and walled rails, taper and crown, and a run.dat, written by
    physics.cml's writers."""
    save_cml(load_slider("femto-public"), folder)
    rail = CMLRail(
        length_m=1.0 * MM, width_m=0.8 * MM, thickness_m=0.3 * MM, base_recess_m=2e-6,
        rails=(CMLPolygon(((0.1 * MM, 0.1 * MM), (0.9 * MM, 0.1 * MM), (0.9 * MM, 0.7 * MM), (0.1 * MM, 0.7 * MM)),
                          (0, 1, 0, 2), 1, (1e-7,)),
               CMLPolygon(((0.0, 0.0), (0.1 * MM, 0.0), (0.1 * MM, 0.8 * MM), (0.0, 0.8 * MM)), (0, 0, 0, 0), 0,
                          (3e-7, 1e-7, 1e-7)),
               CMLPolygon(((0.7 * MM, 0.3 * MM), (0.95 * MM, 0.3 * MM), (0.95 * MM, 0.5 * MM), (0.7 * MM, 0.5 * MM)),
                          (1, 1, 1, 1), 1, (0.0,))),
        walls=(CMLWall((0.0, 2e-6, 5e-6), (0.0, 5e-7, 2e-6)), CMLWall((0.0, 1e-6), (1e-7, 2e-6))),
        taper_length_m=0.05 * MM, taper_angle_rad=5e-3, crown_m=10e-9, camber_m=2e-9, twist_m=-1e-9,
        poi_x_m=(0.9 * MM, 0.95 * MM, 0.95 * MM, 0.95 * MM), poi_y_m=(0.4 * MM, 0.4 * MM, 0.1 * MM, 0.7 * MM),
        title="fuzz base rail")
    write_rail(rail, folder / "rail.dat")
    run = CMLRun(title="fuzz base run", radii_m=(0.03,), skews_deg=(5.0,), rpms=(7200.0,), altitudes_m=(0.0,),
                 load_kg=2.5e-3, pivot_offset_x_m=1e-5, pitch_torque_unm=0.3, roll_torque_unm=-0.05,
                 nsx=2, nsy=1, xnt_m=(0.5 * MM,), nxt=(100,), dxr=(1.0, 1.0), x_refinement=((0.8 * MM, 1.0 * MM, 2.0),),
                 standard_air=False)
    write_run(run, folder / "run.dat")
    return (folder / "rail.dat").read_text(encoding="latin-1"), (folder / "run.dat").read_text(encoding="latin-1")


@pytest.fixture(scope="module")
def cml_base(tmp_path_factory):
    folder = tmp_path_factory.mktemp("cml-base")
    rail, run = _valid_cml(folder)
    # the base files load cleanly
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_slider(read_cml(folder)[0])
    return rail, run


GARBAGE = ["nan", "NaN", "inf", "-Infinity", "1e999", "1d400", "1.0-400", "abc", "µ", ",,", "3*", "5*0.0",
           "999999999999*1", "9" * 30, "9" * 5000, "-1", "0", "0.0", "1e300", "-1e300", "1e-300", "1/2", "1,2",
           "\t", "2.5", "100000000", "-7", "0x10", "1e", "--1", "+", "."]


@st.composite
def corrupted_cml(draw, text: str):
    lines = text.split("\n")
    for _ in range(draw(st.integers(1, 4))):
        how = draw(st.sampled_from(["truncate", "cut_line", "delete", "duplicate", "swap", "token", "count",
                                    "scale", "insert", "append", "crlf"]))
        if not lines:
            lines = [""]
        i = draw(st.integers(0, len(lines) - 1))
        words = lines[i].split()
        if how == "truncate":
            lines = lines[:i]
        elif how == "cut_line":
            lines[i] = lines[i][:draw(st.integers(0, len(lines[i])))]
        elif how == "delete":
            del lines[i]
        elif how == "duplicate":
            lines.insert(i, lines[i])
        elif how == "swap":
            j = draw(st.integers(0, len(lines) - 1))
            lines[i], lines[j] = lines[j], lines[i]
        elif how in ("token", "count", "scale") and words:
            k = draw(st.integers(0, len(words) - 1))
            if how == "token":
                words[k] = draw(st.sampled_from(GARBAGE))
            elif how == "count":
                words[k] = str(draw(st.integers(-5, 10**13)))
            else:
                try:
                    words[k] = repr(float(words[k].replace("d", "e").replace("D", "e"))
                                    * 10.0 ** draw(st.integers(-15, 15)))
                except ValueError:
                    words[k] = draw(st.sampled_from(GARBAGE))
            lines[i] = " ".join(words)
        elif how == "insert":
            lines.insert(i, " ".join(draw(st.lists(st.sampled_from(GARBAGE + ["1", "2", "x"]), max_size=6))))
        elif how == "append":
            lines.append(draw(st.text(max_size=20)))
        else:
            lines = [ln + "\r" for ln in lines]
    return "\n".join(lines)


CML_FIELD = r"line \d+|rail \d+|pivot|radius|physics\.Slider|slip model|usestiff|humidity|user-defined"


def _cml_case(folder: Path, rail: str, run: str, target: str):
    folder.mkdir(exist_ok=True)
    (folder / "rail.dat").write_bytes(rail.encode("latin-1", "replace"))
    (folder / "run.dat").write_bytes(run.encode("latin-1", "replace"))
    # an error names one of the two files (the pivot, say, depends on both)
    load_and_check(target, lambda: read_cml(folder)[0], str(folder), CML_FIELD)


@FUZZ
@given(data=st.data())
def test_fuzz_cml_rail_dat(data, cml_base, scratch):
    rail, run = cml_base
    _cml_case(scratch / "rail-case", data.draw(corrupted_cml(rail)), run, "cml-rail")


@FUZZ
@given(data=st.data())
def test_fuzz_cml_run_dat(data, cml_base, scratch):
    rail, run = cml_base
    _cml_case(scratch / "run-case", rail, data.draw(corrupted_cml(run)), "cml-run")


# ---------------------------------------------------------------------------------------
# InterfaceParams and interface_pressures (numbers, not files)

PARAM_FIELDS = ("asperity_radius_m", "asperity_density_m2", "sigma_m", "epsilon_m", "modulus_pa", "friction",
                "adhesion_energy_j_m2", "lube_thickness_m")


@FUZZ
@given(field=st.sampled_from(PARAM_FIELDS),
       value=st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-(10**30), 10**30),
                       st.sampled_from([None, "x", "1e-9", True, [1e-9], 10**400])))
def test_fuzz_interface_params(field, value):
    with time_guard():
        try:
            p = InterfaceParams(**{field: value})
        except ValueError as exc:
            assert str(exc).startswith(field), exc
            count("interface-params", "rejected")
            return
    assert all(math.isfinite(getattr(p, f)) for f in PARAM_FIELDS)
    count("interface-params", "loaded")


@FUZZ
@given(d=st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=0, max_size=8))
def test_fuzz_interface_pressures(d):
    d = np.array(d, float) * 1e-9
    with warnings.catch_warnings(), time_guard():
        warnings.simplefilter("error")  # no RuntimeWarning (overflow, invalid value) either
        try:
            out = interface_pressures(d)
        except ValueError as exc:
            assert np.isnan(d).any() and "NaN" in str(exc), exc
            count("interface-pressures", "rejected")
            return
    assert not np.isnan(d).any()
    for name in PART_NAMES:
        assert out[name].shape == d.shape and np.isfinite(out[name]).all() and (out[name] >= 0).all(), name
    count("interface-pressures", "loaded")
