"""Run the docstring examples of every module (of the installed package)."""

import doctest
import importlib

import pytest

MODULES = ["phase", "graph", "essential", "analysis", "alignment", "agents", "nonlinear",
           "network", "spec", "controllers", "simulate", "verify", "conditions", "design"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    mod = importlib.import_module(f"phasesync.{name}")
    result = doctest.testmod(mod, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0
