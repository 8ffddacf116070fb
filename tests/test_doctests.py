"""Run the docstring examples of every module of the installed package."""

import doctest
import importlib
import pkgutil

import pytest

import phasesync

MODULES = sorted(m.name for m in pkgutil.iter_modules(phasesync.__path__))


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    mod = importlib.import_module(f"phasesync.{name}")
    result = doctest.testmod(mod, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0


def test_examples_exist():
    """The examples above are not vacuous: the public entry points carry some."""
    total = sum(doctest.testmod(importlib.import_module(f"phasesync.{n}")).attempted
                for n in MODULES)
    assert total >= 20
