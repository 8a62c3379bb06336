"""Every docstring example of the installed package runs (``doctest``, module by module)."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import pmoc_rs

MODULES = sorted(m.name for m in pkgutil.iter_modules(pmoc_rs.__path__, "pmoc_rs.") if not m.name.endswith("_core"))


def test_the_package_has_docstring_examples():
    finder = doctest.DocTestFinder()
    count = sum(len(t.examples) for name in MODULES for t in finder.find(importlib.import_module(name)))
    assert count >= 8


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_run(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS, report=True)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples in {name} failed"
