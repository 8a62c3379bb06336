"""Fuzzing of solution files and certificates (pm.load, pm.verify): any input gives a result or a ValueError (the contract, the isolation
and the profiles are described in ``fuzz_harness.py``)."""

from fuzz_harness import *  # noqa: F401,F403  (the strategies, the worker client, check, fuzz)
from fuzz_harness import _collected_violations  # noqa: F401  (the autouse fixture of PMOC_FUZZ_MODE=collect)


# --- solution files and certificates --------------------------------------------------------


@fuzz()
@given(base=st.sampled_from(sorted(BASE_SPECS)), ops=st.lists(raw_ops, min_size=1, max_size=4))
def test_load_mutated_bytes(base, ops):
    data = apply_raw_ops(base_solution(base), ops)
    check("case_load", data, label=(base, ops))


@fuzz()
@given(base=st.sampled_from(sorted(BASE_SPECS)), ops=st.lists(struct_ops, min_size=1, max_size=3))
def test_load_wrong_arrays(base, ops):
    data = apply_struct_ops(base_solution(base), ops)
    check("case_load", data, label=(base, ops))


@fuzz(0.5)
@given(path=st.one_of(special_path_values, texts, junk,
                      st.binary(max_size=40)))
def test_load_path(path):
    check("case_load", path)


verify_kwargs = st.fixed_dictionaries({
    "n_check": st.one_of(st.integers(1, 60), st.integers(-3, 0), st.sampled_from(HUGE_COUNTS), floats_any, junk,
                         st.just(MISSING)),
    "tol": st.one_of(st.floats(1e-12, 1), floats_any, junk, st.just(MISSING)),
    "replay": st.one_of(st.booleans(), junk, st.just(MISSING)),
})


@fuzz(0.4)
@given(base=st.sampled_from(sorted(BASE_SPECS)), ops=st.lists(struct_ops, max_size=2),
       kw=st.one_of(verify_kwargs, st.just({"n_check": 40, "tol": 1e-6, "replay": True})))
def test_verify(base, ops, kw):
    """verify on real solution files, on files with wrong/odd arrays, with odd arguments."""
    data = apply_struct_ops(base_solution(base), ops) if ops else base_solution(base)
    check("case_load_verify", data, kw, label=(base, ops, kw), timeout=2 * TIMEOUT)


@fuzz(0.3)
@given(path=st.one_of(special_path_values, texts, junk))
def test_verify_path(path):
    check("case_verify_path", path)
