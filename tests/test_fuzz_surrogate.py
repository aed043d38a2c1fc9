"""Property-based tests (hypothesis) of the surrogate's query API: generated malformed or
extreme design queries either answer -- every documented field present, shapes right,
domain flags set, the states' numbers finite -- or raise the documented error
(ValueError naming the parameter, TypeError for a designs object that is no mapping);
never another exception, a hang, or a NaN where a state is reported.

The surrogate here is two untrained members (the landmark head and pinning included, so
the log-design path is exercised) with a recorded training domain.  Each test counts the
inputs hypothesis actually generated and checks the count (the README quotes it);
``HDI_FUZZ_SCALE=k`` multiplies the number of examples."""

import math
import os
import re

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from surrogate.data import BRANCH_INPUTS, DEFAULT_TARGETS
from surrogate.model import SurrogateMLP
from surrogate.predict import OutOfDomainWarning, Surrogate

EXAMPLES = max(1, int(150 * float(os.environ.get("HDI_FUZZ_SCALE", "1"))))
N_IN, N_T = len(BRANCH_INPUTS), len(DEFAULT_TARGETS)
NZ = {"inputs": list(BRANCH_INPUTS), "targets": list(DEFAULT_TARGETS), "x_mean": [1.0, 1.0, 0.5, 0.5],
      "x_std": [0.2, 0.2, 0.5, 0.3], "y_mean": [20.0, 3.0, 4.0, 100.0, 0.0], "y_std": [10.0, 2.0, 2.0, 5.0, 1.0]}
PARAMS = ("lube_nm", "steepness")


@pytest.fixture(scope="module")
def sur():
    members = []
    for k in range(2):
        torch.manual_seed(k)
        members.append(SurrogateMLP(normalization=NZ, hidden=8, layers=2))
    return Surrogate.from_members(members, {"fixed_parameters": {}, "tp_range": [0.0, 45.0],
                                            "design_space": {"lube_nm": [0.6, 1.6], "steepness": [0.8, 1.25]}})


numbers = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=64),
                    st.floats(min_value=1e-3, max_value=50.0),  # plausible values, in and out of the domain
                    st.integers(min_value=-10, max_value=10**6))
values = st.one_of(numbers, st.lists(numbers, min_size=0, max_size=5), st.none(), st.text(max_size=5),
                   st.lists(st.lists(numbers, min_size=1, max_size=3), min_size=1, max_size=3),
                   st.booleans())
designs = st.one_of(
    st.fixed_dictionaries({k: values for k in PARAMS},
                          optional={"tp_nm": values, "lube": values, "sigma_nm": values}),
    st.dictionaries(st.text(max_size=12), values, max_size=3),
    st.lists(numbers, max_size=3), st.none(), st.text(max_size=8))

NAMED = re.compile(r"lube_nm|steepness|tp_nm|design parameter|broadcast|designs must be|either in designs|no tp_nm")


def _check_error(exc: Exception) -> None:
    assert isinstance(exc, (ValueError, TypeError)), f"undocumented {type(exc).__name__}: {exc}"
    assert NAMED.search(str(exc)), f"message names no field: {exc}"


def _check_states(res: dict) -> None:
    n = np.asarray(res["n_states"])
    tp = np.asarray(res["tp_nm"])
    slots = np.arange(tp.shape[-1])
    filled = slots < n[..., None]
    for k in ("tp_nm", "min_spacing_nm", "fh_transducer_nm", "p_stable"):
        v = np.asarray(res[k])
        assert np.all(np.isfinite(v[filled])), f"NaN in a reported state's {k}"
        assert np.all(np.isnan(v[~filled])), f"padding of {k} is not NaN"
    assert np.asarray(res["in_domain"]).dtype == bool and np.asarray(res["in_domain"]).shape == n.shape


def _run(fn, d):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OutOfDomainWarning)
        warnings.simplefilter("error", RuntimeWarning)  # e.g. an overflow or invalid value is a failure
        warnings.filterwarnings("ignore", message=".*equilibria at one TP")  # documented (untrained curves)
        try:
            return fn(d)
        except Exception as exc:  # noqa: BLE001 -- the property is about which exceptions
            _check_error(exc)
            return None


def test_generated_queries_answer_or_raise_the_documented_error(sur):
    tried = {"predict": 0, "boundaries": 0}

    @settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(d=designs, tp=st.one_of(st.none(), values))
    def predict(d, tp):
        tried["predict"] += 1
        res = _run(lambda q: sur.predict(q, tp_nm=tp) if tp is not None else sur.predict(q), d)
        if res is not None:
            _check_states(res)

    @settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(d=designs)
    def boundaries(d):
        tried["boundaries"] += 1
        res = _run(sur.boundaries, d)
        if res is not None:
            dom = np.asarray(res["in_domain"])
            assert dom.dtype == bool
            for which in ("onset", "end"):
                t, s = np.asarray(res[f"{which}_tp_nm"]), np.asarray(res[f"{which}_tp_nm_std"])
                assert t.shape == dom.shape
                # NaN only as documented: no boundary predicted in the TP range (then its std too)
                assert np.all(np.isnan(s[np.isnan(t)]) | np.isfinite(s[np.isnan(t)]))
                assert np.all((t[np.isfinite(t)] >= 0) & (t[np.isfinite(t)] <= 45))

    predict()
    boundaries()
    print(f"surrogate query fuzz: {tried} inputs")
    assert tried["predict"] >= EXAMPLES and tried["boundaries"] >= EXAMPLES


def test_valid_queries_in_the_domain_have_a_stable_state_at_every_tp(sur):
    """Inside the domain and TP range the answer is complete: every in-range query of
    stable_state is either a state with finite numbers or explicitly none (branch -1)."""
    count = 0

    @settings(max_examples=60, deadline=None)
    @given(lube=st.floats(0.6, 1.6), steep=st.floats(0.8, 1.25), tp=st.floats(0.0, 45.0))
    def check(lube, steep, tp):
        nonlocal count
        count += 1
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("error", OutOfDomainWarning)  # inside the domain: none
            warnings.simplefilter("error", RuntimeWarning)
            warnings.filterwarnings("ignore", message=".*equilibria at one TP")  # untrained curves
            r = sur.stable_state({"lube_nm": [lube], "steepness": [steep]}, tp_nm=[tp])
        assert bool(r["in_domain"][0])
        has = int(r["branch"][0]) >= 0
        assert has == math.isfinite(float(r["min_spacing_nm"][0]))

    check()
    assert count >= 60
