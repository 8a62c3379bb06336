"""Fuzzing of problems and guesses (pm.Problem, pm.problems.get, initial guesses): any input gives a result or a ValueError (the contract, the isolation
and the profiles are described in ``fuzz_harness.py``)."""

from fuzz_harness import *  # noqa: F401,F403  (the strategies, the worker client, check, fuzz)
from fuzz_harness import _collected_violations  # noqa: F401  (the autouse fixture of PMOC_FUZZ_MODE=collect)


# --- problems -------------------------------------------------------------------------------


@fuzz()
@given(spec=problem_specs(corrupt=3))
def test_problem(spec):
    check("case_problem", spec)


@fuzz(0.5)
@given(name=st.one_of(st.sampled_from(ALL_PRESETS), st.sampled_from(["chain-1", "chain-11", "ACROBOT", "acrobot "]),
                      texts, junk))
def test_problems_get(name):
    check("case_problems_get", name)


@fuzz(0.5)
@given(problem=st.one_of(st.sampled_from(PRESETS).map(lambda n: {MARK: "preset", "name": n}),
                         problem_specs(corrupt=0), junk),
       spec=guess_values(), times=st.lists(st.floats(0, 1), min_size=1, max_size=3))
def test_initial_guess(problem, spec, times):
    check("case_initial_guess", problem, spec, times, timeout=2 * TIMEOUT)
