"""The spec schema: one table of allowed fields, checked before any number is converted.

A schema is a tree of small nodes (:class:`Table`, :class:`Array`, :class:`Number`,
:class:`Integer`, :class:`String`, :class:`Either`). :func:`check` walks a parsed TOML
document along the schema (never deeper than the schema, so the data's nesting cannot
exhaust the stack) and raises :class:`~phasesync.errors.SpecError` with the dotted path of
the first defect: ``agents[1].persistent.modes[0].residue: expected a number, got 'x'``.
Unknown keys are refused with a did-you-mean.

The format itself is documented in ``docs/spec-format.md``; :data:`SPEC` is its schema.
"""

from __future__ import annotations

import difflib
import math
import unicodedata
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from .errors import SpecError

__all__ = ["quote", "check", "check_name", "SPEC", "MAX_NAME", "MAX_AGENTS", "MAX_ORDER",
           "MAX_ITEMS"]

#: Longest agent or network name (characters).
MAX_NAME = 200
#: Unicode categories a name may not hold: controls (``Cc``), format characters (``Cf``:
#: zero-width spaces and joiners, bidirectional overrides, byte-order marks), line and
#: paragraph separators and surrogates. Two names that print alike must be the same
#: name, and a report must show what it says. (Unassigned code points are allowed: which
#: are assigned depends on the Python version's Unicode tables.)
INVISIBLE = frozenset({"Cc", "Cf", "Zl", "Zp", "Cs"})
#: Most agents a spec may hold.
MAX_AGENTS = 100_000
#: Largest dimension of a state-space matrix or a residue.
MAX_ORDER = 2_000
#: Most entries of any one array.
MAX_ITEMS = 5_000_000
#: Largest magnitude of a number (beyond it no double-precision design is meaningful).
MAX_ABS = 1e300


_ZWJ = "\u200d"


def _invisible_at(x: str) -> int | None:
    """Index of the first invisible character of ``x`` (:data:`INVISIBLE`), or ``None``.
    A zero-width joiner inside an emoji sequence (between a symbol, its modifier or
    variation selector, and a symbol: a family, a profession) is part of what prints."""
    for k, c in enumerate(x):
        if unicodedata.category(c) not in INVISIBLE:
            continue
        if (c == _ZWJ and 0 < k < len(x) - 1
                and unicodedata.category(x[k - 1]) in ("So", "Sk", "Mn")
                and unicodedata.category(x[k + 1]) == "So"):
            continue
        return k
    return None


def quote(s, limit: int = 60) -> str:
    """``repr`` of a user string, cut to ``limit`` characters (one line, always)."""
    r = repr(s)
    return r if len(r) <= limit else r[: limit - 4] + "...'"


def _kind(x) -> str:
    if isinstance(x, bool):
        return "a boolean"
    if isinstance(x, (int, float)):
        return "a number"
    if isinstance(x, str):
        return "a string"
    if isinstance(x, dict):
        return "a table"
    if isinstance(x, list):
        return "an array"
    return type(x).__name__  # dates and times


def _fail(path: str, msg: str):
    raise SpecError(f"{path or 'top level'}: {msg}")


class Node:
    """A schema node: ``check(value, path)`` raises on a defect."""

    def check(self, x, path: str) -> None:  # pragma: no cover - interface
        raise NotImplementedError


@dataclass(frozen=True)
class Number(Node):
    """A finite real number (TOML integer or float), ``|x| <= MAX_ABS``."""

    positive: bool = False
    nonnegative: bool = False

    def check(self, x, path):
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            _fail(path, f"expected a number, got {_kind(x)}"
                  + (f" {quote(x)}" if isinstance(x, str) else ""))
        try:
            v = float(x)
        except OverflowError:
            _fail(path, f"the integer with {len(str(abs(x)))} digits is beyond float range")
        if not math.isfinite(v):
            _fail(path, f"expected a finite number, got {v}")
        if abs(v) > MAX_ABS:
            _fail(path, f"{v:.3g} exceeds the largest magnitude accepted ({MAX_ABS:.0e})")
        if self.positive and not v > 0:
            _fail(path, f"expected a positive number, got {v:g}")
        if self.nonnegative and v < 0:
            _fail(path, f"expected a nonnegative number, got {v:g}")


@dataclass(frozen=True)
class Integer(Node):
    """An integer (not a boolean, not a float) in ``[low, high]``."""

    low: int = 0
    high: int = MAX_ITEMS

    def check(self, x, path):
        if isinstance(x, bool) or not isinstance(x, int):
            _fail(path, f"expected an integer, got {_kind(x)}"
                  + (f" {x!r}" if isinstance(x, float) else ""))
        if not self.low <= x <= self.high:
            shown = x if abs(x) < 10**12 else f"{len(str(abs(x)))}-digit integer"
            _fail(path, f"{shown} is out of range [{self.low}, {self.high}]")


@dataclass(frozen=True)
class String(Node):
    """A string of at most ``max_len`` characters: one of ``choices``, or else a name,
    not blank and without invisible characters (:data:`INVISIBLE`)."""

    max_len: int = MAX_NAME
    choices: tuple | None = None

    def check(self, x, path):
        if not isinstance(x, str):
            _fail(path, f"expected a string, got {_kind(x)}")
        if len(x) > self.max_len:
            _fail(path, f"{quote(x)} is {len(x)} characters long (at most {self.max_len})")
        if self.choices is not None:
            if x not in self.choices:
                near = difflib.get_close_matches(x, self.choices, n=1)
                hint = f"; did you mean {near[0]!r}?" if near else ""
                _fail(path, f"unknown value {quote(x)} (one of {', '.join(self.choices)})"
                      f"{hint}")
            return
        if not x.strip():
            _fail(path, f"{quote(x)} is empty or blank")
        if x != x.strip():
            # "P1 " beside "P1" passed as another name and read as a duplicate in reports
            _fail(path, f"{quote(x)} begins or ends with whitespace")
        k = _invisible_at(x)
        if k is not None:
            c = x[k]
            kind = ("control characters" if unicodedata.category(c) == "Cc" else
                    f"an invisible character U+{ord(c):04X} ({unicodedata.name(c, 'unnamed')})")
            _fail(path, f"{quote(x)} contains {kind}")


def name_key(name: str) -> str:
    """The key under which two names count as the same: their Unicode NFC form ("é"
    written as one character or as "e" and a combining accent look the same)."""
    return unicodedata.normalize("NFC", name)


def derived_name(text: str, fallback: str = "network") -> str:
    """A valid name made from ``text`` that the user did not give as a name (a spec's
    file name, when it has no ``network.name``): whitespace runs as one space, invisible
    characters dropped, cut to :data:`MAX_NAME`; ``fallback`` when nothing is left (a
    file named " lead space.toml" or with a tab was refused for a ``network.name`` the
    spec did not have)."""
    s = " ".join(str(text).split())
    s = "".join(c for c in s if unicodedata.category(c) not in INVISIBLE)
    s = " ".join(s[:MAX_NAME].split())
    return s or fallback


def check_name(x, path: str) -> None:
    """The spec's rules for a name (:class:`String`: a string of at most
    :data:`MAX_NAME` characters, not blank, nothing invisible), for names given from
    Python; ``SpecError`` naming ``path``."""
    String().check(x, path)


@dataclass(frozen=True)
class Array(Node):
    """An array of ``item`` with ``min_len <= len <= max_len``.

    ``rectangular`` requires every item (itself an array) to have the same length.
    """

    item: Node
    min_len: int = 1
    max_len: int = MAX_ITEMS
    rectangular: bool = False

    def check(self, x, path):
        if not isinstance(x, list):
            _fail(path, f"expected an array, got {_kind(x)}")
        if not self.min_len <= len(x) <= self.max_len:
            if len(x) < self.min_len:
                _fail(path, f"expected at least {self.min_len} item(s), got {len(x)}")
            _fail(path, f"{len(x)} items exceed the limit of {self.max_len}")
        for k, v in enumerate(x):
            self.item.check(v, f"{path}[{k}]")
        if self.rectangular and x:
            lens = {len(v) for v in x}
            if len(lens) > 1:
                _fail(path, f"ragged array: rows of lengths {sorted(lens)[:6]}")


@dataclass(frozen=True)
class Either(Node):
    """An array (``array``) or a table (``table``), by the value's kind."""

    array: Node
    table: Node
    what: str

    def check(self, x, path):
        if isinstance(x, list):
            self.array.check(x, path)
        elif isinstance(x, dict):
            self.table.check(x, path)
        else:
            _fail(path, f"expected {self.what}, got {_kind(x)}")


@dataclass(frozen=True)
class Table(Node):
    """A table with known ``fields``; ``required`` must be present, nothing else may be.

    ``variant`` (a field name) and ``variants`` (value -> extra fields) let the allowed
    fields depend on a discriminator (``form``, ``kind``); ``variants`` may be a callable
    returning the mapping, so registered nonlinear parts are known when the check runs.
    """

    fields: Mapping[str, Node]
    required: tuple = ()
    variant: str | None = None
    variants: Mapping[str, Mapping[str, Node]] | Callable | None = None
    variant_required: Mapping[str, tuple] = field(default_factory=dict)

    def check(self, x, path):
        if not isinstance(x, dict):
            _fail(path, f"expected a table, got {_kind(x)}")
        allowed = dict(self.fields)
        required = list(self.required)
        if self.variant is not None:
            variants = self.variants() if callable(self.variants) else self.variants
            if self.variant not in x:
                for key in x:  # a misspelt discriminator is an unknown key, not a missing one
                    if key not in allowed and difflib.get_close_matches(key, [self.variant]):
                        _unknown(key, {**allowed, self.variant: None}, path, None)
                _fail(path, f"missing field {self.variant!r}")
            allowed[self.variant] = String(choices=tuple(variants))
            allowed[self.variant].check(x[self.variant], f"{path}.{self.variant}")
            allowed.update(variants[x[self.variant]])
            required += list(self.variant_required.get(x[self.variant], ()))
        for key in x:
            if key not in allowed:
                _unknown(key, allowed, path, x.get(self.variant) if self.variant else None)
        for key in required:
            if key not in x:
                _fail(path, f"missing field {key!r}")
        for key, v in x.items():
            allowed[key].check(v, f"{path}.{key}" if path else key)


def _unknown(key: str, allowed, path: str, variant) -> None:
    shown = key if len(key) <= 40 else key[:37] + "..."
    where = f"{path}.{shown}" if path else shown
    lower = {k.lower(): k for k in allowed}
    near = ([lower[key.lower()]] if key.lower() in lower else
            difflib.get_close_matches(key, list(allowed), n=1, cutoff=0.6))
    hint = f"; did you mean {near[0]!r}?" if near else f"; allowed: {', '.join(sorted(allowed))}"
    ctx = f" for {variant!r}" if variant else ""
    _fail(where, f"unknown key {quote(key)}{ctx}{hint}")


def check(doc: dict, schema: Table) -> None:
    """Check a parsed document against ``schema`` (raises ``SpecError``)."""
    schema.check(doc, "")


# -- the spec format (docs/spec-format.md) ----------------------------------------------
_NUM = Number()
_VECTOR = Array(_NUM, max_len=MAX_ORDER * 10)
_MATRIX = Array(Array(_NUM, max_len=MAX_AGENTS), max_len=MAX_AGENTS, rectangular=True)
_SMALL_MATRIX = Array(Array(_NUM, max_len=MAX_ORDER), max_len=MAX_ORDER, rectangular=True)
_COEFFS = Array(_NUM, max_len=1000)
_RESIDUE = Either(_SMALL_MATRIX, Table({"re": _SMALL_MATRIX, "im": _SMALL_MATRIX}, ("re",)),
                  "a matrix or a table {re, im}")
_POLY_MATRIX = Array(Array(_COEFFS, max_len=MAX_ORDER), max_len=MAX_ORDER, rectangular=True)


class _Den(Node):
    """A coefficient list, or an m x m array of coefficient lists."""

    def check(self, x, path):
        if isinstance(x, list) and x and isinstance(x[0], list):
            _POLY_MATRIX.check(x, path)
        else:
            _COEFFS.check(x, path)


_MODE = Table({"omega": _NUM, "residue": _RESIDUE}, ("omega", "residue"))
_TERM = Table({"num": _POLY_MATRIX, "den": _Den()}, ("num", "den"))
_PERSISTENT = Table(
    {}, variant="form",
    variants={
        "state_space": {"A": _SMALL_MATRIX, "B": _SMALL_MATRIX, "C": _SMALL_MATRIX,
                        "D": _SMALL_MATRIX},
        "residues": {"modes": Array(_MODE, max_len=MAX_ORDER)},
        "transfer_function": {"terms": Array(_TERM, max_len=MAX_ORDER)},
    },
    variant_required={"state_space": ("A", "B", "C"), "residues": ("modes",),
                      "transfer_function": ("terms",)},
)


def _nonlinear_kinds() -> dict:
    from dataclasses import fields as dc_fields

    from ._nonlinear import NONLINEARITIES

    return {kind: {f.name: _NUM for f in dc_fields(cls)} for kind, cls in NONLINEARITIES.items()}


_NONLINEAR = Table({}, variant="kind", variants=_nonlinear_kinds)
_AGENT = Table({"name": String(), "x0": _VECTOR, "persistent": _PERSISTENT,
                "nonlinear": _NONLINEAR}, ("persistent",))


class _Edge(Node):
    """``[from, to]`` or ``[from, to, weight]``: integer agent indices, weight >= 0."""

    def check(self, x, path):
        if isinstance(x, list) and len(x) in (2, 3):  # the ends first: integers, not numbers
            Integer(0, MAX_AGENTS - 1).check(x[0], f"{path}[0]")
            Integer(0, MAX_AGENTS - 1).check(x[1], f"{path}[1]")
        Array(_NUM, min_len=2, max_len=3).check(x, path)
        if len(x) == 3:
            Number(nonnegative=True).check(x[2], f"{path}[2]")


_EDGE = _Edge()
_GRAPH = Table({"edges": Array(_EDGE, min_len=0, max_len=MAX_ITEMS), "adjacency": _MATRIX,
                "laplacian": _MATRIX})
_NETWORK = Table({"name": String(), "dt": Number(positive=True),
                  "clusters": Array(Integer(0, MAX_AGENTS), max_len=MAX_AGENTS)})

#: Schema of a network spec.
SPEC = Table({"network": _NETWORK, "graph": _GRAPH,
              "agents": Array(_AGENT, max_len=MAX_AGENTS)}, ("graph", "agents"))
