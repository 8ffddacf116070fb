"""The malformed-spec corpus: every file is refused with one clear ``SpecError``.

``tests/specs/malformed/*.toml`` (written by ``_make.py`` there, not at test time) are
each a valid spec broken in exactly one way. Each starts with ``# expect: <substring>``
lines (the first one is the dotted location, e.g. ``agents[1].persistent.modes[0].residue``;
further ones e.g. ``did you mean 'nonlinear'``): all must be in the message. The valid
``_good_*.toml`` files next to them must load.

The contract checked for every refused input:

* the exception is ``SpecError`` (no other type, no crash, no silent acceptance);
* the message is one line, starts with the file (or ``source``) name and contains the
  expected substrings;
* user strings are cut: the message stays short even for megabyte-long names/values.
"""

from __future__ import annotations

from pathlib import Path

import pytest

import phasesync
from phasesync import errors
from phasesync._cli import main

HERE = Path(__file__).parent / "specs" / "malformed"
CORPUS = sorted(p for p in HERE.glob("*.toml") if not p.name.startswith("_"))
GOOD = sorted(HERE.glob("_good_*.toml")) + [
    Path(__file__).parent / "specs" / "good_two_forms.toml",
    Path(phasesync.__file__).parent / "data" / "paper_network.toml",
]
# The message may quote a (cut) user string and list allowed keys/kinds, never more.
MAX_EXTRA = 400


def _expectations(path: Path) -> list[str]:
    out = []
    for line in path.read_text(encoding="utf-8").splitlines():
        if not line.startswith("# expect: "):
            break
        out.append(line.removeprefix("# expect: "))
    return out


def _check_message(msg: str, source: str, expect: list[str] = ()):
    assert "\n" not in msg and "\r" not in msg, f"message is not one line: {msg!r}"
    assert msg.startswith(source), f"message does not start with {source!r}: {msg[:300]!r}"
    for e in expect:
        assert e in msg, f"expected {e!r} in: {msg[:500]!r}"
    assert len(msg) <= len(source) + MAX_EXTRA, f"message too long ({len(msg)}): {msg[:300]!r}"


def _refused(path: Path) -> str:
    try:
        net = phasesync.load_network(path)
    except errors.SpecError as exc:
        return str(exc)
    except Exception as exc:  # noqa: BLE001 - the point: nothing but SpecError
        pytest.fail(f"{type(exc).__name__} instead of SpecError: {str(exc)[:300]}")
    pytest.fail(f"accepted silently (network {net.name!r:.60}, {net.n} agents)")


def test_corpus_is_large_and_headed():
    assert len(CORPUS) >= 170
    for p in CORPUS:
        assert p.read_text(encoding="utf-8").startswith("# expect: "), p.name
        assert _expectations(p), p.name


@pytest.mark.parametrize("path", GOOD, ids=[p.name for p in GOOD])
def test_good_specs_still_load(path):
    net = phasesync.load_network(path)
    assert isinstance(net, phasesync.Network) and net.n >= 2


@pytest.mark.parametrize("path", CORPUS, ids=[p.stem for p in CORPUS])
def test_malformed_spec_is_refused_with_one_clear_line(path):
    msg = _refused(path)
    _check_message(msg, str(path), _expectations(path))


@pytest.mark.parametrize("path", CORPUS[:40:8], ids=[p.stem for p in CORPUS[:40:8]])
def test_loads_network_names_the_source(path):
    text = path.read_text(encoding="utf-8")
    with pytest.raises(errors.SpecError) as info:
        phasesync.loads_network(text, source="my-spec")
    _check_message(str(info.value), "my-spec", _expectations(path))


# -- inputs that cannot be static files ------------------------------------------------
GOOD_TEXT = (HERE / "_good_full.toml").read_text(encoding="utf-8")


def _deep_array(depth: int) -> str:
    return "[" * depth + "0.0" + "]" * depth


def _deep_table(depth: int) -> str:
    return "{ a = " * depth + "0.0" + " }" * depth


BYTES_CASES = {
    "latin1-name": GOOD_TEXT.replace('name = "full"', 'name = "f\u00fcll"').encode("latin-1"),
    "invalid-utf8-byte": GOOD_TEXT.encode().replace(b'name = "R"', b'name = "\xff\xfe"'),
    "utf8-truncated-sequence": GOOD_TEXT.encode().replace(b'"full"', b'"full\xe2\x82"'),
    "utf16": GOOD_TEXT.encode("utf-16"),
    "nul-byte": GOOD_TEXT.encode().replace(b'name = "R"', b'name = "R\x00"'),
    "control-char-in-string": GOOD_TEXT.encode().replace(b'"full"', b'"fu\x01ll"'),
    "lone-surrogate-bytes": GOOD_TEXT.encode().replace(b'"full"', b'"\xed\xa0\x80"'),
    "deep-array-5000-x0": GOOD_TEXT.replace(
        "x0 = [0.1, 0.0, 0.2, 0.0, 0.0, 0.0]", "x0 = " + _deep_array(5000), 1).encode(),
    "deep-array-5000-unknown-key": ("a = " + _deep_array(5000) + "\n" + GOOD_TEXT).encode(),
    "deep-array-100000": GOOD_TEXT.replace(
        "limit = 1.0", "limit = " + _deep_array(100_000), 1).encode(),
    "deep-inline-table-5000": GOOD_TEXT.replace(
        "residue = [[1.0, 0.2], [0.0, 1.0]]", "residue = " + _deep_table(5000), 1).encode(),
    "deep-unclosed-array": GOOD_TEXT.replace("limit = 1.0", "limit = " + "[" * 50_000, 1)
    .encode(),
    "empty-file": b"",
    "only-comments": b"# nothing here\n",
    "binary-garbage": bytes(range(256)) * 4,
}


@pytest.mark.parametrize("name", sorted(BYTES_CASES))
def test_bytes_that_are_not_a_spec(tmp_path, name):
    path = tmp_path / f"{name}.toml"
    path.write_bytes(BYTES_CASES[name])
    msg = _refused(path)
    _check_message(msg, str(path))


def test_missing_file_is_a_spec_error(tmp_path):
    path = tmp_path / "nope.toml"
    msg = _refused(path)
    _check_message(msg, str(path))


def test_directory_is_a_spec_error(tmp_path):
    msg = _refused(tmp_path)
    _check_message(msg, str(tmp_path))


@pytest.mark.parametrize("n", [10**6, 5 * 10**6])
def test_enormous_value_is_refused_with_a_short_message(n):
    # a 1 MB / 5 MB agent name and an equally long form (user strings are cut)
    text = GOOD_TEXT.replace('name = "R"', 'name = "' + "R" * n + '"', 1)
    with pytest.raises(errors.SpecError) as info:
        phasesync.loads_network(text, source="big")
    _check_message(str(info.value), "big", ["agents[0].name"])


def test_enormous_array_is_refused(tmp_path):
    # x0 with 10**6 numbers (the order is 6)
    text = GOOD_TEXT.replace("x0 = [0.1, 0.0, 0.2, 0.0, 0.0, 0.0]",
                             "x0 = [" + "0.5, " * 10**6 + "0.5]", 1)
    with pytest.raises(errors.SpecError) as info:
        phasesync.loads_network(text, source="big")
    _check_message(str(info.value), "big", ["agents[0].x0"])


# -- the CLI: exit 2, one line on stderr, no traceback ---------------------------------
CLI_SAMPLE = [
    "unknown-agent-nonlinaer", "nonfinite-residue-entry-nan", "graph-edge-negative-from",
    "name-agent-duplicate", "toml-duplicate-key",
]


@pytest.mark.parametrize("stem", CLI_SAMPLE)
def test_cli_design_reports_one_error_line(stem, tmp_path, capsys):
    path = HERE / f"{stem}.toml"
    try:
        rc = main(["design", str(path), "--out", str(tmp_path / "out"), "--no-figures"])
    except BaseException as exc:  # noqa: BLE001
        pytest.fail(f"CLI raised {type(exc).__name__}: {str(exc)[:300]}")
    out, err = capsys.readouterr()
    assert rc == 2, (rc, out[-500:], err[-500:])
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err[-1000:]
    assert lines[0].startswith("phasesync: error: ")
    assert "Traceback" not in err
    assert str(path) in lines[0]
    assert not (tmp_path / "out").exists()  # refused before writing anything
