"""Fuzzing of the spectral kernel (pm.Grid, pm.quadrature) and sizes no machine can hold: any input gives a result or a ValueError (the contract, the isolation
and the profiles are described in ``fuzz_harness.py``)."""

from fuzz_harness import *  # noqa: F401,F403  (the strategies, the worker client, check, fuzz)
from fuzz_harness import _collected_violations  # noqa: F401  (the autouse fixture of PMOC_FUZZ_MODE=collect)


# --- spectral kernel ------------------------------------------------------------------------

points = st.one_of(st.lists(floats_any, max_size=5), st.lists(st.floats(-1, 1), max_size=6),
                   hnp.arrays(np.float64, hnp.array_shapes(min_dims=0, max_dims=2, min_side=0, max_side=4),
                              elements=floats_any),
                   hnp.arrays(st.sampled_from(OTHER_DTYPES), st.sampled_from([(3,), (0,), ()])), floats_any, junk)
grid_calls = st.lists(st.one_of(
    st.sampled_from([("nodes",), ("barycentric_weights",), ("differentiation_matrix",), ("quadrature_weights",),
                     ("boundary_matrix",), ("metric",), ("n_nodes",), ("has_endpoints",)]),
    st.tuples(st.just("interpolation_matrix"), points),
    st.tuples(st.just("evaluation_row"), st.one_of(floats_any, st.floats(-1, 1), junk)),
    st.tuples(st.just("metric"), st.one_of(st.sampled_from(METRICS), texts, junk)),
), min_size=1, max_size=5)


@fuzz()
@given(n=counts(2, 40), kind=st.one_of(st.sampled_from(GRIDS + (MISSING,)), texts, junk), calls=grid_calls)
def test_grid(n, kind, calls):
    check("case_grid", n, kind, calls)


@pytest.mark.parametrize("rule", ["gauss", "gauss_lobatto", "gauss_radau"])
@fuzz()
@given(n=counts(1, 60), family=st.one_of(st.sampled_from(FAMILIES + (MISSING,)), texts, junk),
       alpha=st.one_of(st.just(MISSING), st.floats(-1, 5), st.floats(-1, 1e4), floats_any, junk),
       beta=st.one_of(st.just(MISSING), st.floats(-1, 5), st.floats(-1, 1e4), floats_any, junk))
def test_quadrature(rule, n, family, alpha, beta):
    check("case_quadrature", rule, {"n": n, "family": family, "alpha": alpha, "beta": beta})


# --- huge sizes: a ValueError, quickly, never an allocation ----------------------------------

BIG_COUNTS = (10**5, 10**6, 10**9, 10**12, 2**62)
HUGE_TARGETS = ([("grid", k) for k in GRIDS] + [("grid-D", k) for k in GRIDS]
                + [(rule, fam) for rule in ("gauss", "gauss_lobatto", "gauss_radau") for fam in FAMILIES]
                + [("solve-segments", ""), ("solve-quadrature_points", ""), ("verify-n_check", "")])


@fuzz(0.5)
@given(target=st.sampled_from(HUGE_TARGETS), n=st.sampled_from(BIG_COUNTS))
def test_huge_sizes(target, n):
    """Sizes no machine can hold must be refused (ValueError) in well under the timeout; an
    answer after more than 5 s counts as a hang."""
    what, kind = target
    t = min(TIMEOUT, 5.0)
    if what.startswith("grid"):
        calls = [("differentiation_matrix",)] if what == "grid-D" else [("nodes",)]
        check("case_grid", n, kind, calls, timeout=t)
    elif what.startswith("gauss"):
        check("case_quadrature", what, {"n": n, "family": kind}, timeout=t)
    elif what == "solve-segments":
        check("case_solve", "pendulum", {"n": 4, "segments": n, "guess": "linear", "max_iter": 0}, timeout=t)
    elif what == "solve-quadrature_points":
        check("case_solve", "pendulum", {"method": "galerkin", "n": 4, "quadrature_points": n, "guess": "linear",
                                         "max_iter": 0}, timeout=t)
    else:
        check("case_load_verify", base_solution("pendulum-hp"), {"n_check": n, "replay": False}, timeout=t)
