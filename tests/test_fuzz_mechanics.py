"""Fuzzing of the mechanics entry points (pm.Chain, its constructors and methods): any input gives a result or a ValueError (the contract, the isolation
and the profiles are described in ``fuzz_harness.py``)."""

from fuzz_harness import *  # noqa: F401,F403  (the strategies, the worker client, check, fuzz)
from fuzz_harness import _collected_violations  # noqa: F401  (the autouse fixture of PMOC_FUZZ_MODE=collect)


# --- mechanics ------------------------------------------------------------------------------


@fuzz()
@given(data=st.data())
def test_chain_init(data):
    n = data.draw(st.integers(0, 3), "n_links")
    kw = {k: data.draw(vectors(n), k) for k in ("lengths", "masses", "com", "inertia")}  # required arguments
    kw["joint_types"] = data.draw(st.one_of(st.none(), st.text("RPrpX\x00", max_size=n + 1), st.text(max_size=3),
                                            st.lists(st.sampled_from(["R", "P", 1, None]), max_size=n + 1), junk,
                                            st.just(MISSING)), "joint_types")
    kw["actuated"] = data.draw(st.one_of(actuated_specs(max(n, 1)), st.just(MISSING)), "actuated")
    kw["gravity"] = data.draw(st.one_of(numberish, st.just(MISSING)), "gravity")
    check("case_chain_init", kw)


@fuzz()
@given(data=st.data())
def test_chain_uniform_rods(data):
    n = data.draw(st.integers(0, 4), "n_links")
    kw = {"lengths": data.draw(vectors(n, st.one_of(POSITIVE, floats_any)), "lengths"),
          "actuated": data.draw(st.one_of(actuated_specs(max(n, 1)), st.just(MISSING)), "actuated"),
          "density": data.draw(st.one_of(POSITIVE, numberish, st.just(MISSING)), "density"),
          "gravity": data.draw(st.one_of(numberish, st.just(MISSING)), "gravity")}
    check("case_uniform_rods", kw)


@pytest.mark.parametrize("method", ["lagrangian", "mass_matrix", "energy", "momentum", "forward_dynamics"])
@fuzz()
@given(data=st.data())
def test_chain_methods(method, data):
    spec = data.draw(chain_specs(max_links=4), "chain")
    n = n_links_of(spec)
    q = data.draw(states(n), "q")
    same = np.zeros(q.shape) if isinstance(q, np.ndarray) else q  # v, u shaped like q, often
    v = data.draw(st.one_of(states(n), st.just(same)), "v")
    u = data.draw(st.one_of(states(n), st.just(same)), "u")
    check("case_chain_method", spec, method, q, v, u)
