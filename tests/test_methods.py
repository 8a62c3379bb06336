"""The methods as classes in one registry (pmoc_rs.methods): names, options, capabilities, the
memory estimate, and the same NLP whether a method is named or given as an instance."""

import numpy as np
import pytest

import pmoc_rs as pm
from pmoc_rs.methods import METHODS, Dae, Dmoc, Galerkin, Method, Ode, Pmoc, as_method
from pmoc_rs.solve import build_core


def test_registry_names_and_classes():
    assert list(METHODS) == ["pmoc", "dae", "ode", "galerkin", "dmoc"]
    for name, cls in METHODS.items():
        assert issubclass(cls, Method) and cls.name == name
        assert as_method(name).name == name
    assert as_method("pmoc", metric="quadrature") == Pmoc("quadrature")
    assert as_method("galerkin", quadrature_points=11) == Galerkin(11)
    assert as_method("dae", metric="lobatto") == Dae()  # metric: pmoc's only, ignored elsewhere
    m = Ode()
    assert as_method(m) is m
    assert {Pmoc(), Pmoc("gauss")} == {Pmoc()}  # frozen, compared by value


def test_capabilities():
    assert [c.has_velocity for c in METHODS.values()] == [False, False, True, False, False]
    assert [c().supports_segments for c in METHODS.values()] == [True, True, True, True, False]
    assert not Dmoc.supports_path and not Dmoc.supports_free_boundary and not Dmoc.supports_general_cost
    assert Pmoc("lobatto").metric == "lobatto" and Dae().metric == "-" and Galerkin(9).quadrature_points == 9


def test_bad_options_name_the_value():
    with pytest.raises(pm.InvalidInput, match="unknown method 'rk4'"):
        as_method("rk4")
    with pytest.raises(pm.InvalidInput, match="unknown metric 'l2'"):
        Pmoc("l2")
    with pytest.raises(pm.InvalidInput, match="quadrature_points must be an integer, got 2.5"):
        Galerkin(2.5)
    with pytest.raises(pm.InvalidInput, match="only applies to method 'galerkin'"):
        as_method("ode", quadrature_points=8)
    with pytest.raises(pm.InvalidInput, match="only applies to method 'galerkin'"):
        as_method(Ode(), quadrature_points=8)


def test_memory_estimate_grows_with_the_unknowns_per_node():
    p = pm.problems.get("acrobot")
    assert Ode().width(p) == 5 and Pmoc().width(p) == 3  # d = 2, one actuated joint
    assert Ode().estimate_memory(p, 32, 4) > Pmoc().estimate_memory(p, 32, 4)
    e = [Pmoc().estimate_memory(p, 32, k) for k in (4, 8, 12)]
    assert e[2] - e[1] == pytest.approx(e[1] - e[0]) and e[1] > e[0]  # linear in the segments
    assert Dmoc().estimate_memory(p, 200, 1) < Pmoc().estimate_memory(p, 200, 1)  # banded


@pytest.mark.parametrize("by_name,instance", [(("pmoc", "lobatto", None), Pmoc("lobatto")),
                                              (("galerkin", "gauss", 10), Galerkin(10)),
                                              (("ode", "gauss", None), Ode())])
def test_a_named_method_and_its_instance_are_the_same_solve(by_name, instance):
    name, metric, points = by_name
    a = pm.solve("acrobot", method=name, metric=metric, quadrature_points=points, n=10, segments=2, guess="linear",
                 max_iter=30)
    b = pm.solve("acrobot", method=instance, n=10, segments=2, guess="linear", max_iter=30)
    assert (a.method, a.metric, a.iterations) == (b.method, b.metric, b.iterations)
    assert a.cost == b.cost and np.array_equal(a.q, b.q)
    core = build_core(pm.problems.get("acrobot"), instance, 10, segments=2)
    assert core.method == name
