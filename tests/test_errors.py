"""Errors by type: one package base, one class per variant of the Rust core's error, and every
check of the Python package raising the same bad-input class (a ValueError)."""

import ast
from pathlib import Path

import numpy as np
import pytest

import pmoc_rs as pm
from pmoc_rs import errors


def test_the_hierarchy():
    assert issubclass(pm.InvalidInput, pm.PmocError) and issubclass(pm.InvalidInput, ValueError)
    assert issubclass(pm.ConvergenceError, pm.PmocError) and issubclass(pm.ConvergenceError, RuntimeError)
    assert issubclass(pm.SingularMatrixError, pm.ConvergenceError)
    assert not issubclass(pm.ConvergenceError, ValueError)
    assert errors.__all__ == ["PmocError", "InvalidInput", "ConvergenceError", "SingularMatrixError"]
    for name in errors.__all__:
        assert getattr(pm, name) is getattr(errors, name) is getattr(pm._core, name)
        assert getattr(pm, name).__module__ == "pmoc_rs._core"


def test_each_rust_variant_has_its_class():
    # InvalidArgument
    with pytest.raises(pm.InvalidInput, match="n = -1"):
        pm.Grid(-1)
    # Singular: a point mass at the pivot of the last link with no inertia
    c = pm.Chain([1.0, 1.0], [1.0, 1.0], [0.5, 0.0], [0.1, 0.0], "RR")
    with pytest.raises(pm.SingularMatrixError, match="mass matrix"):
        c.forward_dynamics([0.1, 0.2], [0.0, 0.0], [0.0, 0.0])


def test_python_checks_raise_the_bad_input_class():
    with pytest.raises(pm.InvalidInput, match="method"):
        pm.solve("acrobot", method="rk4", n=8)
    with pytest.raises(pm.InvalidInput, match="kind"):
        pm.PathConstraint("box", 0)
    with pytest.raises(pm.InvalidInput):
        pm.Problem(name="x", chain=pm.Chain.uniform_rods([1.0]), q0=np.zeros(2), v0=np.zeros(1),
                   qf=np.zeros(1), vf=np.zeros(1), tf_bounds=(1.0, 1.0))


def test_no_module_raises_a_bare_value_error():
    """The package's own checks raise ``InvalidInput`` (a ValueError subclass under PmocError),
    never a bare ValueError."""
    root = Path(pm.__file__).parent
    bare = []
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Raise) and isinstance(node.exc, ast.Call) and \
                    isinstance(node.exc.func, ast.Name) and node.exc.func.id == "ValueError":
                bare.append(f"{path.name}:{node.lineno}")
    assert not bare, bare
