"""Every example in the docs works: TOML specs load, code runs."""

import re
from pathlib import Path

import pytest

import phasesync as ps
from phasesync._nonlinear import NONLINEARITIES
from phasesync._sweep import load_sweep

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def blocks(path, lang):
    return re.findall(rf"```{lang}\n(.*?)```", path.read_text(), re.S)


SPECS = [(p.name, k, b) for p in DOCS if p.name != "sweep.md"
         for k, b in enumerate(blocks(p, "toml"))]


def test_docs_have_spec_examples():
    assert len([s for s in SPECS if s[0] == "spec-format.md"]) >= 2


@pytest.mark.parametrize("doc,k,text", SPECS, ids=[f"{d}-{k}" for d, k, _ in SPECS])
def test_spec_example_loads(doc, k, text):
    net = ps.loads_network(text, source=f"{doc} block {k}")
    assert net.n >= 1
    assert ps.loads_network(ps.dumps_network(net)) == net


def test_sweep_examples_load():
    assert load_sweep(ROOT / "examples" / "sweep.toml").points
    for k, text in enumerate(blocks(ROOT / "docs" / "sweep.md", "toml")):
        from phasesync._sweep import loads_sweep

        assert loads_sweep(text, source=f"sweep.md block {k}")


def test_nonlinear_example_of_the_spec_docs_runs():
    code = next(b for b in blocks(ROOT / "docs" / "spec-format.md", "python")
                if "register_nonlinearity" in b)
    try:
        scope: dict = {}
        exec(compile(code, "spec-format.md", "exec"), scope)
        nl = ps.make_nonlinearity("cubic_sat", gain=0.2)
        assert nl.gain_bound() == 0.2
    finally:
        NONLINEARITIES.pop("cubic_sat", None)
