"""The package loads lazily, and the console script's entry point turns an interrupt while
the CLI loads into the CLI's one line and exit status 130 (no traceback)."""

import ast
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

import phasesync as ps
from phasesync import _cli, _entry

HEAVY = ("numpy", "scipy", "cvxpy", "matplotlib", "networkx", "control")


def _run(code, **kw):
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, **kw)


def test_importing_the_package_loads_none_of_the_numerical_stack():
    code = ("import sys, phasesync\n"
            f"print(sorted(m for m in sys.modules if m.split('.')[0] in {HEAVY!r}))")
    r = _run(code)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"


def test_every_name_of_the_stub_is_public_and_resolves():
    stub = Path(ps.__file__).with_suffix(".pyi")
    tree = ast.parse(stub.read_text())
    names = {a.asname or a.name for node in tree.body if isinstance(node, ast.ImportFrom)
             for a in node.names}
    assert len(names) > 50
    assert names == set(ps.__all__)
    for name in sorted(names):
        assert getattr(ps, name) is not None, name
    assert ps.design.__module__ == "phasesync._design"
    assert issubclass(ps.errors.SpecError, ps.errors.PhaseSyncError)
    assert set(names) <= set(dir(ps))


def test_an_unknown_public_name_is_an_attribute_error():
    try:
        ps.desing  # noqa: B018 - the typo is the point
    except AttributeError as exc:
        assert "desing" in str(exc)
    else:
        raise AssertionError("phasesync.desing resolved")


def test_an_interrupt_while_the_cli_loads_is_one_line_and_130():
    # the first import of numpy (by the CLI module) is interrupted, as a Ctrl-C would be
    code = ("import builtins, sys\n"
            "real = builtins.__import__\n"
            "def interrupting(name, *a, **k):\n"
            "    if name == 'numpy':\n"
            "        raise KeyboardInterrupt\n"
            "    return real(name, *a, **k)\n"
            "builtins.__import__ = interrupting\n"
            "sys.argv = ['phasesync', '--help']\n"
            "from phasesync._entry import entry_point\n"
            "entry_point()\n")
    r = _run(code)
    assert r.returncode == _entry.EXIT_INTERRUPTED == _cli.EXIT_INTERRUPTED == 130
    assert r.stderr == "phasesync: interrupted\n"
    assert r.stdout == ""


def test_a_real_sigint_from_the_start_of_the_cli_is_one_line(tmp_path):
    # the child says it is ready as the entry point starts to import the CLI (an audit
    # hook on that import: printing before entry_point() left a window outside it, where
    # a signal gave the test's own traceback on a loaded machine); the signal lands while
    # numpy, scipy, ... load or later, in the design: one line and 130 either way
    code = ("import sys\n"
            f"sys.argv = ['phasesync', 'design', '--out', {str(tmp_path / 'out')!r}]\n"
            "from phasesync._entry import entry_point\n"
            "def hook(event, args):\n"
            "    if event == 'import' and args[0] == 'phasesync._cli':\n"
            "        print('ready', flush=True)\n"
            "sys.addaudithook(hook)\n"
            "entry_point()\n")
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=env)
    assert p.stdout is not None
    assert p.stdout.readline() == "ready\n"
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1] == "phasesync: interrupted"


def test_the_console_script_and_python_m_use_the_entry_point():
    pyproject = Path(__file__).parents[1] / "pyproject.toml"
    assert 'phasesync = "phasesync._entry:entry_point"' in pyproject.read_text()
    r = subprocess.run([sys.executable, "-m", "phasesync", "--version"], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert ps.__version__ in r.stdout + r.stderr


def test_a_misspelled_name_says_what_was_meant():
    # lazy_loader's message was "No phasesync attribute desing", without a candidate
    with pytest.raises(AttributeError, match=r"no attribute 'desing'; did you mean 'design'"):
        ps.desing  # noqa: B018
    with pytest.raises(AttributeError, match=r"no attribute 'zzzzzz'$"):
        ps.zzzzzz  # noqa: B018
    assert {"__version__", "design"} <= set(dir(ps)) and hasattr(ps, "__version__")


def test_the_library_prints_nothing_without_a_logging_configuration():
    """design() warnings reached stderr through Python's last-resort handler: the
    "phasesync" logger has a NullHandler, as the README says (logs, never prints)."""
    code = ("import logging, phasesync; "
            "logging.getLogger('phasesync').warning('design of x: too slow')")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0 and run.stderr == "" and run.stdout == ""
