"""Hypothesis fuzz of ``loads_network`` on mutations of the good specs.

The mutation operators live in ``benchmarks/fuzz_loader.py`` (shared with the plain
random benchmark): delete a key or element, duplicate, rename keys with typos, swap value
types (table / array / string / number / bool / date), make arrays ragged, shrink or grow
them, insert extreme numbers (1e308, 1e-320, 5e-324, 10**400, 2**64, nan, inf), nest
values deeply, add unknown keys, long strings with control characters; and on the text:
nesting thousands deep, truncation, duplicated lines. Hypothesis drives the mutator
through ``st.randoms`` so failures shrink and replay.

Contract: any exception other than ``PhaseSyncError`` is a failure; a success returns a
``Network``; a refusal is a ``SpecError`` whose message is one line starting with the
source name (and short: user strings are cut).
"""

from __future__ import annotations

import importlib.util
import random
from pathlib import Path

import pytest
from hypothesis import HealthCheck, Phase, given, note, reject, settings
from hypothesis import strategies as st

import phasesync
from phasesync.errors import PhaseSyncError, SpecError

_BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "fuzz_loader.py"
_spec = importlib.util.spec_from_file_location("_phasesync_fuzz_loader", _BENCH)
fuzz = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fuzz)

BASES = fuzz.load_bases()
SOURCE = fuzz.SOURCE
HEALTH = [HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much]
# No shrinking in the default runs (it cannot do much with a random stream and would
# take minutes on a failure); the failing mutation is printed via note() instead.
QUICK = [Phase.explicit, Phase.reuse, Phase.generate]


def _mutated(base_index: int, rnd: random.Random) -> str:
    text, log = fuzz.mutate(BASES[base_index], rnd)
    note(f"base {fuzz.GOOD_FILES[base_index].name}; mutation: {log[:500]}")
    if text is None:  # tomli_w cannot write it
        reject()
    return text


def _never_crashes(text: str):
    try:
        net = phasesync.loads_network(text, source=SOURCE)
    except PhaseSyncError as exc:
        return exc
    except Exception as exc:  # noqa: BLE001 - the point of the test
        pytest.fail(f"{type(exc).__name__} (not a PhaseSyncError): {str(exc)[:300]}")
    assert isinstance(net, phasesync.Network), type(net)
    return None


CASES = given(base_index=st.integers(0, len(BASES) - 1),
              rnd=st.randoms(use_true_random=False))


@settings(max_examples=300, deadline=None, suppress_health_check=HEALTH, phases=QUICK)
@CASES
def test_fuzz_loader_never_crashes(base_index, rnd):
    _never_crashes(_mutated(base_index, rnd))


@settings(max_examples=150, deadline=None, suppress_health_check=HEALTH, phases=QUICK)
@CASES
def test_fuzz_refusals_are_one_line_spec_errors(base_index, rnd):
    exc = _never_crashes(_mutated(base_index, rnd))
    if exc is None:
        return
    assert isinstance(exc, SpecError), f"{type(exc).__name__}, not SpecError: {exc}"
    msg = str(exc)
    assert "\n" not in msg and "\r" not in msg, repr(msg[:300])
    assert msg.startswith(SOURCE), repr(msg[:300])
    assert len(msg) <= len(SOURCE) + 400, f"{len(msg)} characters: {msg[:300]!r}"


@pytest.mark.slow
@settings(max_examples=5000, deadline=None, suppress_health_check=HEALTH)
@CASES
def test_fuzz_loader_never_crashes_long(base_index, rnd):
    _never_crashes(_mutated(base_index, rnd))


def test_good_bases_round_trip_through_tomli_w():
    # the fuzz starts from these: unmutated, they must load after tomli_w rewrites them
    import tomli_w

    for base in BASES:
        assert isinstance(phasesync.loads_network(tomli_w.dumps(base), source=SOURCE),
                          phasesync.Network)


@pytest.mark.parametrize("seed", range(3))
def test_plain_random_mutations_never_crash(seed):
    # the benchmark's own driver, a few hundred seeded mutations (fast, deterministic)
    rng = random.Random(seed)
    for _ in range(150):
        text, log = fuzz.mutate(rng.choice(BASES), rng)
        if text is None:
            continue
        outcome, exc = fuzz.classify(text, phasesync.loads_network)
        assert outcome != "crash", f"{type(exc).__name__}: {str(exc)[:200]} ({log[:200]})"
