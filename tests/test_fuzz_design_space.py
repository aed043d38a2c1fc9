"""Property-based tests of the design-space loader (``physics.dataset.DesignSpace.load``).

Generated malformed design-space files, YAML and JSON (a valid space with one to three
fields replaced, removed or added, arbitrary documents, arbitrary bytes), each either load
into a usable design space (finite values, a valid grid, designs inside the ranges) or
raise ``ValueError`` naming the file and a field that was broken: never another
exception, a hang (each input has a 10 s alarm) or a NaN.  ``test_report_inputs_tried``
prints how many inputs were tried (``HDI_FUZZ_SCALE=k`` multiplies the number of examples)."""

import atexit
import collections
import dataclasses
import json
import math
import os
import shutil
import signal
import tempfile
import warnings
from contextlib import contextmanager
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from physics import dataset as ds
from physics.dataset import DesignSpace
from physics.design import short
from physics.grid import GridSettings

SCALE = float(os.environ.get("HDI_FUZZ_SCALE", "1"))
TRIED = collections.Counter()
FOLDER = Path(tempfile.mkdtemp(prefix="fuzz-design-space-"))
atexit.register(shutil.rmtree, FOLDER, True)

BASE = {"name": "fuzz", "parameters": {"tp_nm": [0.0, 20.0], "lube_nm": [0.8, 1.2], "steepness": 1.0,
                                       "load_gf": [2.0, 3.0]},
        "samples": 4, "sampler": "sobol", "seed": 0, "slider": "femto-public", "grid": {"nx": 41, "ny": 31}}
FIELDS = [f.name for f in dataclasses.fields(DesignSpace)]
GRID_FIELDS = [f.name for f in dataclasses.fields(GridSettings)]
INT_GRID_FIELDS = [f.name for f in dataclasses.fields(GridSettings) if f.type in ("int", int)]
PARAMS = list(ds.PARAMETERS)


def fuzz_settings(n: int):
    return settings(max_examples=max(1, int(n * SCALE)), deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


# values: JSON/YAML-representable, from plausible to absurd
numbers = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-100, 100), st.integers(-10, 300),
                    st.integers(), st.sampled_from([0, -0.0, 1e-320, 1e308, -1e308, 10**400, 2**63, True, False]))
scalars = st.one_of(st.none(), numbers, st.text(max_size=12), st.sampled_from(["sobol", "lhs", "femto-public", ""]))
values = st.recursive(scalars, lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=10), c, max_size=4),
                      max_leaves=8)
pairs = st.lists(numbers, min_size=0, max_size=3)
any_value = st.one_of(values, numbers, pairs)
key_names = st.one_of(st.text(max_size=12), st.sampled_from(FIELDS + GRID_FIELDS + PARAMS + ["lube", "nz", "Samples"]))


@st.composite
def mutation(draw):
    """(apply(data), names a message may name)."""
    op = draw(st.sampled_from(["set", "drop", "add", "param", "drop_param", "grid", "drop_grid"]))
    if op == "set":
        f, v = draw(st.sampled_from(FIELDS)), draw(any_value)
        return ("set", f, v), [f]
    if op == "drop":
        f = draw(st.sampled_from(FIELDS))
        return ("drop", f, None), [f]
    if op == "add":
        k = draw(st.one_of(st.text(min_size=1, max_size=12), st.integers(-5, 5)).filter(lambda k: k not in FIELDS))
        return ("add", k, draw(any_value)), [k]
    if op == "param":
        k = draw(key_names)
        return ("param", k, draw(any_value)), [k, "parameters"]
    if op == "drop_param":
        k = draw(st.sampled_from(PARAMS))
        return ("drop_param", k, None), [k, "parameters"]
    k = draw(key_names) if op == "grid" else draw(st.sampled_from(GRID_FIELDS))
    return (op, k, draw(any_value) if op == "grid" else None), [k, "grid"]


def apply(data: dict, mut) -> None:
    op, k, v = mut
    if op == "set":
        data[k] = v
    elif op == "drop":
        data.pop(k, None)
    elif op == "add":
        data[k] = v
    elif op in ("param", "drop_param", "grid", "drop_grid"):
        sub = data.get("parameters" if "param" in op else "grid")
        if isinstance(sub, dict):
            if op.startswith("drop"):
                sub.pop(k, None)
            else:
                sub[k] = v


def dump(data, fmt: str) -> bytes:
    if fmt == "json":
        return json.dumps(data, allow_nan=True).encode()
    return yaml.safe_dump(data, sort_keys=False, allow_unicode=True).encode()


class Hang(Exception):
    pass


@contextmanager
def alarm(seconds: float = 10.0):
    def on_alarm(signum, frame):
        raise Hang(f"no answer within {seconds} s")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def load(content: bytes, suffix: str):
    """(space or None, error message or None) for a file holding ``content``."""
    path = FOLDER / f"fuzz-space{suffix}"
    path.write_bytes(content)
    TRIED["inputs"] += 1
    TRIED[suffix] += 1
    try:
        with alarm():
            space = DesignSpace.load(path)
    except ValueError as exc:  # the documented error; anything else fails the test
        msg = str(exc)
        assert str(path) in msg, f"the message does not name the file: {msg}"
        TRIED["rejected"] += 1
        return None, msg
    TRIED["loaded"] += 1
    check_usable(space)
    return space, None


def check_usable(space: DesignSpace) -> None:
    """A loaded space is one the generator can use: finite values, a valid grid, the same
    space after the JSON round trip workers do, and designs inside the ranges."""
    for k, v in space.parameters.items():
        vals = v if isinstance(v, (list, tuple)) else [v]
        assert k in PARAMS and all(math.isfinite(x) for x in vals)
        assert len(vals) == 1 or vals[0] < vals[1]
    GridSettings(**space.grid)
    assert DesignSpace(**json.loads(json.dumps(space.to_dict()))) == space
    if space.samples <= 64:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # Sobol: balance properties need powers of two
            designs = space.designs()
        assert len(designs) == (space.samples if space.varied else 1)  # nothing varied: one design
        for d in designs:
            for k, v in d.items():
                if k == "design_id":
                    continue
                assert math.isfinite(v)
                rng = space.parameters[k]
                if isinstance(rng, (list, tuple)):
                    assert rng[0] <= v <= rng[1]


def names_a_field(msg: str, names) -> bool:
    """The message names one of the fields: as it is, by its repr, or by the bounded repr
    of a long or escape-heavy name (physics.design.short: a malformed file may hold anything)."""
    body = msg.split(": ", 1)[1] if ": " in msg else msg
    return any(str(n) in body or repr(n) in body or short(n) in body for n in names)


@fuzz_settings(300)
@given(muts=st.lists(mutation(), min_size=1, max_size=3), fmt=st.sampled_from(["yaml", "json"]))
@example(muts=[(("add", "000\x1f\x1f\x1f\x1f\U0001342f\U00018cd6\U00018d09\U0001da8c", 0.0),
                ["000\x1f\x1f\x1f\x1f\U0001342f\U00018cd6\U00018d09\U0001da8c"])],
         fmt="yaml")  # found by the fuzzer: a short name whose repr is long (escapes) is shown bounded
def test_mutated_design_spaces_load_or_name_the_field(muts, fmt):
    data = json.loads(json.dumps(BASE))
    names = []
    for mut, fields in muts:
        apply(data, mut)
        names += fields
    space, msg = load(dump(data, fmt), ".yaml" if fmt == "yaml" else ".json")
    if msg is not None:
        assert names_a_field(msg, names), f"{msg!r} names none of {names}"


@fuzz_settings(200)
@given(doc=st.one_of(values, st.dictionaries(key_names, any_value, max_size=6)), fmt=st.sampled_from(["yaml", "json"]))
def test_any_document_loads_or_is_rejected(doc, fmt):
    space, msg = load(dump(doc, fmt), ".yaml" if fmt == "yaml" else ".json")
    if msg is not None and isinstance(doc, dict):
        assert names_a_field(msg, ["parameters", *doc]), msg


# aliases that expand to 9**8 strings: must be rejected without expanding them
BOMB = ("parameters: {tp_nm: [0, 1], lube_nm: [&a [x, x, x, x, x, x, x, x, x], "
        + ", ".join(f"&{c} [{', '.join([f'*{p}'] * 9)}]" for p, c in zip("abcdefg", "bcdefgh")) + "]}").encode()


@fuzz_settings(200)
@given(content=st.one_of(st.binary(max_size=200), st.text(max_size=200).map(str.encode),
                         st.sampled_from([b"[" * 3000, b"{" * 3000, b"a: " * 5000, b"9" * 5000,
                                          b"parameters: !!python/object/apply:os.system [ls]",
                                          b"parameters: &a [*a]", b"--- 1\n--- 2\n", b"\xef\xbb\xbf{}",
                                          b'{"parameters": {"tp_nm": [0, 1e999]}}'])),
       suffix=st.sampled_from([".yaml", ".yml", ".json", ".txt"]))
@example(content=b"[" * 100000, suffix=".json")
@example(content=b"- " * 20000 + b"x", suffix=".yaml")
@example(content=BOMB, suffix=".yaml")
def test_arbitrary_bytes_load_or_are_rejected(content, suffix):
    load(content, suffix)


finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
positive = st.floats(1e-6, 1e6, allow_nan=False, allow_infinity=False)


@st.composite
def valid_space(draw):
    params = {"tp_nm": sorted(draw(st.lists(finite, min_size=2, max_size=2, unique=True)))}
    names = st.lists(st.sampled_from(PARAMS[1:]), unique=True, max_size=6)
    for k in draw(names.filter(lambda ks: not {"rpm", "speed_m_s"} <= set(ks))):  # both: over-specified
        params[k] = sorted(draw(st.lists(positive, min_size=2, max_size=2, unique=True))) if draw(st.booleans()) \
            else draw(positive)
    grid = {k: draw(st.integers(5, 400)) if k in INT_GRID_FIELDS else draw(positive)
            for k in draw(st.lists(st.sampled_from(GRID_FIELDS), unique=True, max_size=4))}
    return {"parameters": params, "samples": draw(st.integers(1, 64)),
            "sampler": draw(st.sampled_from(["sobol", "lhs"])), "seed": draw(st.integers(0, 2**64)), "grid": grid}


@fuzz_settings(150)
@given(data=valid_space(), fmt=st.sampled_from(["yaml", "json"]))
def test_valid_design_spaces_load_and_sample(data, fmt):
    space, msg = load(dump(data, fmt), ".yaml" if fmt == "yaml" else ".json")
    assert msg is None, msg
    assert space.samples == data["samples"] and space.grid == data["grid"]


def test_report_inputs_tried(capsys):
    """Run last (file order): how many generated inputs the loader saw."""
    if not TRIED["inputs"]:
        pytest.skip("the property tests did not run")
    with capsys.disabled():
        print(f"\ndesign-space fuzz: {TRIED['inputs']} inputs tried ({TRIED['.yaml'] + TRIED['.yml']} YAML, "
              f"{TRIED['.json']} JSON, {TRIED['.txt']} other; {TRIED['loaded']} loaded, {TRIED['rejected']} "
              "rejected with a ValueError naming the file and field)")
    assert TRIED["loaded"] and TRIED["rejected"]
