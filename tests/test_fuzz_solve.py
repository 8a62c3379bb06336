"""Fuzzing of pm.solve: its arguments and the problems it is given: any input gives a result or a ValueError (the contract, the isolation
and the profiles are described in ``fuzz_harness.py``)."""

from fuzz_harness import *  # noqa: F401,F403  (the strategies, the worker client, check, fuzz)
from fuzz_harness import _collected_violations  # noqa: F401  (the autouse fixture of PMOC_FUZZ_MODE=collect)


# --- solve ----------------------------------------------------------------------------------

segments_values = st.one_of(
    st.none(), st.integers(-2, 3), st.sampled_from([10**9, 2**40, 2**63, 10**6]), floats_any,
    st.lists(floats_any, max_size=4), st.lists(st.floats(0, 1), max_size=4).map(lambda xs: [0.0] + sorted(xs) + [1.0]),
    st.sampled_from([[0.0, 1e-300, 1.0], [0.0, 5e-324, 1.0], [0.0, 1 - 1e-16, 1.0], [0, 0.5, 1], [1.0, 0.0]]),
    hnp.arrays(np.float64, st.sampled_from([(2,), (3,), (0,), (), (2, 2)]), elements=floats_any),
    st.lists(st.one_of(st.floats(0, 1), junk), max_size=3), junk)
junk_guesses = st.builds(lambda tf, params, junk_kind, where: {MARK: "guess", "tf": tf, "params": params,
                                                               "junk": junk_kind, "where": where},
                         st.one_of(st.floats(0.5, 5), floats_any), st.sampled_from([[], [0.5], [nan]]),
                         st.sampled_from(["nan", "wrong-shape", "scalar", "none", "strings", "ragged", "complex",
                                          "huge", "objects"]),
                         st.sampled_from(["q", "u", "v", "qu", "quv"]))


@st.composite
def solve_kwargs(draw, weird: bool):
    """Arguments of solve: valid and small, or (weird=True) anything in each slot. max_iter <= 5."""
    def pick(valid, odd):
        return draw(st.one_of(valid, valid, odd) if weird else valid)

    kw = {
        "method": pick(st.sampled_from(METHODS), st.one_of(texts, junk)),
        "n": pick(st.integers(4, 8), st.one_of(counts(4, 8), st.integers(-3, 3))),
        "grid": pick(st.sampled_from(GRIDS + (MISSING,)), st.one_of(texts, junk)),
        "metric": pick(st.sampled_from(METRICS + (MISSING,)), st.one_of(texts, junk)),
        "guess": pick(st.sampled_from(["linear", "random:0", "random:3", MISSING]),
                      st.one_of(guess_values(), junk_guesses)),
        "segments": pick(st.one_of(st.none(), st.integers(1, 3), st.just(MISSING)), segments_values),
        "max_iter": draw(st.integers(0, 5)),
    }
    if (weird or kw["method"] == "galerkin") and draw(st.booleans()):
        kw["quadrature_points"] = pick(st.integers(1, 12), st.one_of(counts(1, 12), floats_any))
    if weird and draw(st.booleans()):
        kw["hessian"] = draw(st.one_of(st.sampled_from(["exact", "limited-memory"]), texts, junk))
    if weird and draw(st.booleans()):
        kw["memory_limit"] = draw(st.one_of(floats_any, st.integers(-5, 10**10), junk))
    if draw(st.integers(0, 5)) == 0:
        kw.update(refine=True, max_rounds=draw(st.integers(1, 2)), max_nodes=draw(st.sampled_from([8, 16])),
                  time_budget=5.0, certify_tol=draw(st.one_of(st.floats(1e-12, 1), floats_any) if weird
                                                     else st.floats(1e-12, 1)))
    if weird and draw(st.booleans()):
        kw["tol"] = draw(st.one_of(st.floats(1e-12, 1), floats_any, junk))
    return kw


@fuzz(0.4)
@given(problem=st.one_of(st.sampled_from(PRESETS).map(lambda n: {MARK: "preset", "name": n}),
                         st.sampled_from(PRESETS + ("nope", "")), junk),
       kw=solve_kwargs(weird=True))
def test_solve_arguments(problem, kw):
    """Weird values in every argument of solve (n, grid, metric, method, guess, segments, ...)."""
    check("case_solve", problem, kw, timeout=1.5 * TIMEOUT)


@fuzz(0.4)
@given(problem=problem_specs(corrupt=0, max_links=3), kw=solve_kwargs(weird=False))
def test_solve_problems(problem, kw):
    """Valid but extreme problems (huge boundary values, tiny/huge tf and lengths, degenerate design
    equalities, infinite bounds, zero weights) through every method with small valid settings."""
    check("case_solve", problem, kw, timeout=1.5 * TIMEOUT)
