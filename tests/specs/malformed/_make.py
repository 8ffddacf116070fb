"""Generate the malformed-spec corpus next to this file (run by hand, never at test time).

    python tests/specs/malformed/_make.py          # (re)writes every *.toml but _good_*.toml

Each case starts from ``_good_full.toml`` (or its adjacency / Laplacian variants, which
this script also writes) and breaks exactly one thing. Every file starts with one or more
``# expect: <substring>`` lines (all must appear in the error message; the first one is
the location path) and a ``# defect:`` line saying what was broken.

Cases that cannot be static text files (non-UTF-8 bytes, control characters, nesting
thousands deep) are generated at test time by ``tests/test_spec_corpus.py``.
"""

from __future__ import annotations

import copy
import datetime as dt
import difflib
import math
import re
import sys
import tomllib
from pathlib import Path

HERE = Path(__file__).parent
BASE_TEXT = (HERE / "_good_full.toml").read_text(encoding="utf-8")
BASE = tomllib.loads(BASE_TEXT)
N = len(BASE["agents"])
HUGE = 10**400  # an integer literal beyond the float range
LONG = "x" * 300  # > 200 characters


# -- a small TOML writer that keeps the layout of the base file ---------------------
_BARE = re.compile(r"^[A-Za-z0-9_-]+$")
INLINE_KEYS = {"residue", "terms"}


def _key(k: str) -> str:
    return k if _BARE.match(k) else _str(k)


def _str(s: str) -> str:
    out = []
    for ch in s:
        if ch == "\\":
            out.append("\\\\")
        elif ch == '"':
            out.append('\\"')
        elif ch == "\n":
            out.append("\\n")
        elif ch == "\t":
            out.append("\\t")
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _inline(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _str(v)
    if isinstance(v, (dt.datetime, dt.date, dt.time)):
        return v.isoformat()
    if isinstance(v, dict):
        if not v:
            return "{}"
        return "{ " + ", ".join(f"{_key(k)} = {_inline(x)}" for k, x in v.items()) + " }"
    if isinstance(v, list):
        return "[" + ", ".join(_inline(x) for x in v) + "]"
    raise TypeError(type(v))


def _is_aot(v) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def dumps(doc: dict) -> str:
    lines: list[str] = []

    def table(d: dict, path: list[str]):
        for k, v in d.items():
            if k in INLINE_KEYS or not (isinstance(v, dict) or _is_aot(v)):
                lines.append(f"{_key(k)} = {_inline(v)}")
        for k, v in d.items():
            if k in INLINE_KEYS:
                continue
            p = path + [_key(k)]
            if isinstance(v, dict):
                lines.append("")
                lines.append("[" + ".".join(p) + "]")
                table(v, p)
            elif _is_aot(v):
                for item in v:
                    lines.append("")
                    lines.append("[[" + ".".join(p) + "]]")
                    table(item, p)

    table(doc, [])
    while lines and lines[0] == "":
        lines.pop(0)
    return "\n".join(lines) + "\n"


# -- paths -----------------------------------------------------------------------------
_TOK = re.compile(r"([^.\[\]]+)|\[(\d+)\]")


def _tokens(path: str):
    return [int(i) if i else k for k, i in _TOK.findall(path)]


def _parent(doc, path):
    toks = _tokens(path)
    obj = doc
    for t in toks[:-1]:
        obj = obj[t]
    return obj, toks[-1]


def get(doc, path):
    obj, last = _parent(doc, path)
    return obj[last]


def put(doc, path, value):
    obj, last = _parent(doc, path)
    obj[last] = value


def delete(doc, path):
    obj, last = _parent(doc, path)
    del obj[last]


def rename(doc, path, new):
    """Rename the key at ``path`` to ``new`` keeping its position in the table."""
    obj, last = _parent(doc, path)
    items = [(new if k == last else k, v) for k, v in obj.items()]
    obj.clear()
    obj.update(items)


def insert_after(doc, path, key, value):
    """Add ``key = value`` to the table holding ``path``, right after it."""
    obj, last = _parent(doc, path)
    items = []
    for k, v in obj.items():
        items.append((k, v))
        if k == last:
            items.append((key, value))
    obj.clear()
    obj.update(items)


# -- variants of the good base ---------------------------------------------------------
def _adjacency(doc):
    A = [[0.0] * N for _ in range(N)]
    for f, t, w in doc["graph"]["edges"]:
        A[t][f] = float(w)
    return A


def _laplacian(doc):
    A = _adjacency(doc)
    return [[(sum(A[i]) if i == j else 0.0) - A[i][j] for j in range(N)] for i in range(N)]


def variant(kind: str) -> dict:
    doc = copy.deepcopy(BASE)
    if kind == "full":
        return doc
    val = _adjacency(doc) if kind == "adjacency" else _laplacian(doc)
    doc["graph"] = {kind: val}
    return doc


CASES: list[tuple[str, list[str], str, object]] = []


def case(name, expect, defect, fn=None, base="full", text=None):
    """Register one case. ``fn(doc)`` mutates a copy of the base; ``text(s)`` edits text."""
    expect = [expect] if isinstance(expect, str) else list(expect)
    CASES.append((name, expect, defect, (fn, base, text)))


def typo(name, path, new, defect=None, suggest=True):
    parent = path.rsplit(".", 1)[0] if "." in path else ""
    loc = f"{parent}.{new}" if parent else new
    old = _tokens(path)[-1]
    exp = [loc]
    if suggest:
        exp.append(f"did you mean '{old}'")
    case(name, exp, defect or f"key '{old}' misspelt as '{new}'",
         lambda d, p=path, n=new: rename(d, p, n))


def extra(name, path, key, value, defect=None, suggest=None):
    parent = path.rsplit(".", 1)[0] if "." in path else ""
    loc = f"{parent}.{key}" if parent else key
    exp = [loc] + ([f"did you mean '{suggest}'"] if suggest else [])
    case(name, exp, defect or f"unknown key '{key}' added next to '{path}'",
         lambda d, p=path, k=key, v=value: insert_after(d, p, k, v))


def setv(name, path, value, defect, expect=None, base="full"):
    case(name, expect or path, defect, lambda d, p=path, v=value: put(d, p, v), base=base)


def setentry(name, path, index_path, value, defect, expect=None, base="full"):
    """Replace one entry ``path + index_path`` (e.g. '[1][0]') of an array field."""
    full = path + index_path
    case(name, expect or path, defect, lambda d, p=full, v=value: put(d, p, v), base=base)


# =====================================================================================
# unknown keys and tables (did-you-mean where close)
# =====================================================================================
typo("unknown-top-netwrok", "network", "netwrok")
typo("unknown-top-grpah-table", "graph", "grpah", suggest=True)
extra("unknown-top-version", "network", "version", 1,
      defect="unknown top-level key 'version'")
case("unknown-top-table-metadata", ["metadata"], "unknown top-level table [metadata]",
     lambda d: d.update(metadata={"author": "x"}))
extra("unknown-network-nmae", "network.name", "nmae", "x", suggest="name")
typo("unknown-network-cluster", "network.clusters", "cluster")
extra("unknown-network-description", "network.name", "description", "a network")
extra("unknown-graph-weigths", "graph.edges", "weigths", [1.0, 2.0])
typo("unknown-graph-egdes", "graph.edges", "egdes")
case("unknown-graph-laplacien", ["graph.laplacien", "did you mean 'laplacian'"],
     "key 'laplacian' misspelt as 'laplacien'",
     lambda d: rename(d, "graph.laplacian", "laplacien"), base="laplacian")
case("unknown-graph-adjacancy", ["graph.adjacancy", "did you mean 'adjacency'"],
     "key 'adjacency' misspelt as 'adjacancy'",
     lambda d: rename(d, "graph.adjacency", "adjacancy"), base="adjacency")
typo("unknown-agent-nonlinaer", "agents[0].nonlinear", "nonlinaer")
typo("unknown-agent-x_0", "agents[0].x0", "x_0")
typo("unknown-agent-persistant", "agents[1].persistent", "persistant")
extra("unknown-agent-nmae", "agents[2].name", "nmae", "T2", suggest="name")
extra("unknown-agent-comment", "agents[3].name", "comment", "follower")
typo("unknown-ss-lowercase-d", "agents[1].persistent.D", "d", suggest=False,
     defect="state-space 'D' written as lowercase 'd'")
extra("unknown-ss-E", "agents[1].persistent.C", "E", [[0.0, 0.0], [0.0, 0.0]])
typo("unknown-ss-fomr", "agents[1].persistent.form", "fomr")
extra("unknown-ss-terms-in-state-space", "agents[1].persistent.D", "terms",
      [{"num": [[[1.0]]], "den": [1.0, -1.0]}],
      defect="'terms' (a transfer-function key) in a state_space form")
extra("unknown-res-A-in-residues", "agents[0].persistent.form", "A", [[1.0]],
      defect="'A' (a state-space key) in a residues form")
extra("unknown-tf-modes-in-tf", "agents[2].persistent.form", "modes",
      [{"omega": 0.0, "residue": [[1.0, 0.0], [0.0, 1.0]]}],
      defect="'modes' (a residues key) in a transfer_function form")
typo("unknown-res-mode", "agents[0].persistent.modes", "mode")
typo("unknown-res-omgea", "agents[0].persistent.modes[1].omega", "omgea")
typo("unknown-res-residu", "agents[0].persistent.modes[0].residue", "residu")
extra("unknown-res-mode-weight", "agents[0].persistent.modes[0].residue", "weight", 1.0)
typo("unknown-res-img", "agents[0].persistent.modes[1].residue.im", "img")
extra("unknown-res-residue-real", "agents[0].persistent.modes[1].residue.im", "real",
      [[1.0, 0.0], [0.0, 1.0]])
typo("unknown-tf-termz", "agents[2].persistent.terms", "termz")
typo("unknown-tf-dne", "agents[2].persistent.terms[1].den", "dne")
typo("unknown-tf-nu", "agents[2].persistent.terms[0].num", "nu")
extra("unknown-tf-term-gain", "agents[2].persistent.terms[0].den", "gain", 1.0)
typo("unknown-nl-kidn", "agents[0].nonlinear.kind", "kidn")
typo("unknown-nl-gian", "agents[0].nonlinear.gain", "gian")
typo("unknown-nl-limt", "agents[0].nonlinear.limit", "limt")
typo("unknown-nl-widht", "agents[2].nonlinear.width", "widht")
typo("unknown-nl-rhoo", "agents[1].nonlinear.rho", "rhoo")
typo("unknown-nl-thetaa", "agents[1].nonlinear.theta", "thetaa")
extra("unknown-nl-width-on-saturation", "agents[0].nonlinear.limit", "width", 0.5,
      defect="dead_zone's 'width' given to a saturation")
typo("unknown-nl-uppercase-R", "agents[4].nonlinear.r", "R", suggest=False)
typo("unknown-nl-ac", "agents[3].nonlinear.c", "cc")
case("unknown-agent-long-key", ["agents[0]"], "a 500-character unknown key (message cut)",
    lambda d: insert_after(d, "agents[0].name", "k" * 500, 1))

# =====================================================================================
# structure: tables where arrays are expected and vice versa, wrong value types
# =====================================================================================
setv("type-network-array-of-tables", "network", [{"name": "full"}],
     "[[network]] instead of [network]")
setv("type-network-string", "network", "full", "network = \"full\" instead of a table")
setv("type-graph-array-of-tables", "graph", [BASE["graph"]], "[[graph]] instead of [graph]")
setv("type-graph-string", "graph", "edges", "graph = \"edges\" instead of a table")
setv("missing-graph-empty-table", "graph", {}, "[graph] with none of edges/adjacency/laplacian")
setv("type-agents-table", "agents", BASE["agents"][0], "[agents] (one table) instead of [[agents]]")
setv("empty-agents", "agents", [], "agents = [] (no agents)")
setv("type-agents-string", "agents", "R", "agents = \"R\"")
case("type-agents-element-number", "agents[1]", "the second agent is the number 5",
     lambda d: d["agents"].insert(1, 5))
setv("type-persistent-string", "agents[1].persistent", "state_space", "persistent as a string")
case("type-persistent-array-of-tables", "agents[1].persistent", "[[agents.persistent]]",
     lambda d: put(d, "agents[1].persistent", [get(d, "agents[1].persistent")]))
setv("type-persistent-number", "agents[3].persistent", 1.0, "persistent as a number")
setv("missing-persistent-empty-table", "agents[1].persistent", {}, "[agents.persistent] empty")
case("type-nonlinear-array", "agents[0].nonlinear", "[[agents.nonlinear]] (an array)",
     lambda d: put(d, "agents[0].nonlinear", [get(d, "agents[0].nonlinear")]))
setv("type-nonlinear-string", "agents[0].nonlinear", "saturation", "nonlinear as a string")
setv("type-nonlinear-number", "agents[2].nonlinear", 0.02, "nonlinear as a number")
setv("type-nonlinear-bool", "agents[3].nonlinear", False, "nonlinear = false")
setv("missing-nonlinear-empty-table", "agents[0].nonlinear", {},
     "[agents.nonlinear] empty (no kind)")
case("type-modes-table", "agents[0].persistent.modes", "modes as one table, not an array",
     lambda d: put(d, "agents[0].persistent.modes", get(d, "agents[0].persistent.modes")[0]))
setv("empty-modes", "agents[0].persistent.modes", [], "modes = []")
setv("type-modes-string", "agents[0].persistent.modes", "0.0", "modes as a string")
case("type-modes-element-number", "agents[0].persistent.modes[1]", "a mode that is a number",
     lambda d: put(d, "agents[0].persistent.modes[1]", 0.7853981633974483))
case("type-modes-element-array", "agents[0].persistent.modes[1]",
     "a mode written as [omega, residue]",
     lambda d: put(d, "agents[0].persistent.modes[1]",
                   [0.7853981633974483, [[1.0, 0.0], [0.0, 1.0]]]))
case("type-terms-table", "agents[2].persistent.terms", "terms as one table, not an array",
     lambda d: put(d, "agents[2].persistent.terms", get(d, "agents[2].persistent.terms")[0]))
setv("empty-terms", "agents[2].persistent.terms", [], "terms = []")
setv("type-terms-string", "agents[3].persistent.terms", "1/(z-1)", "terms as a string")
case("type-terms-element-array", "agents[2].persistent.terms[1]",
     "a term written as [num, den]",
     lambda d: put(d, "agents[2].persistent.terms[1]",
                   [get(d, "agents[2].persistent.terms[1].num"),
                    get(d, "agents[2].persistent.terms[1].den")]))
setv("type-residue-string", "agents[0].persistent.modes[0].residue", "I", "residue as a string")
setv("type-residue-bool", "agents[0].persistent.modes[0].residue", True, "residue = true")
setv("missing-residue-re", "agents[0].persistent.modes[1].residue",
     {"im": [[0.5, 0.0], [0.0, 0.5]]}, "residue table with im but no re")
setv("missing-residue-empty-table", "agents[0].persistent.modes[1].residue", {},
     "residue = {}")
setv("type-residue-re-string", "agents[0].persistent.modes[1].residue.re", "I",
     "residue.re a string")
setv("type-residue-im-table", "agents[0].persistent.modes[1].residue.im", {"re": 0.5},
     "residue.im a table")
setv("type-form-int", "agents[1].persistent.form", 3, "form = 3")
setv("type-form-array", "agents[1].persistent.form", ["state_space"], "form as an array")
setv("value-form-unknown", "agents[1].persistent.form", "state-space",
     "form = \"state-space\" (unknown form)",
     expect=["agents[1].persistent.form", "'state-space'"])
setv("value-form-empty", "agents[2].persistent.form", "", "form = \"\"")
setv("value-form-long-multiline", "agents[1].persistent.form", "state_space\n" * 400,
     "a 4800-character form with newlines (message one line, value cut)")
setv("type-kind-int", "agents[0].nonlinear.kind", 1, "kind = 1")
setv("type-kind-bool", "agents[0].nonlinear.kind", True, "kind = true")
setv("type-kind-array", "agents[1].nonlinear.kind", ["oscillator"], "kind as an array")
setv("value-kind-unknown", "agents[0].nonlinear.kind", "saturaton",
     "kind = \"saturaton\" (unknown kind)", expect=["agents[0].nonlinear.kind", "'saturaton'"])
setv("value-kind-long", "agents[0].nonlinear.kind", "s" * 5000,
     "a 5000-character kind (message cut)")

# =====================================================================================
# missing required fields
# =====================================================================================
case("missing-form", "agents[1].persistent", "no 'form'",
     lambda d: delete(d, "agents[1].persistent.form"))
case("missing-persistent", "agents[3]", "agent without [agents.persistent]",
     lambda d: delete(d, "agents[3].persistent"))
case("missing-kind", "agents[1].nonlinear", "nonlinear table without 'kind'",
     lambda d: delete(d, "agents[1].nonlinear.kind"))
case("missing-omega", "agents[0].persistent.modes[1]", "mode without 'omega'",
     lambda d: delete(d, "agents[0].persistent.modes[1].omega"))
case("missing-modes", "agents[0].persistent", "residues form without 'modes'",
     lambda d: delete(d, "agents[0].persistent.modes"))
case("missing-ss-A", "agents[1].persistent", "state_space without 'A'",
     lambda d: delete(d, "agents[1].persistent.A"))
case("missing-ss-C", "agents[1].persistent", "state_space without 'C'",
     lambda d: delete(d, "agents[1].persistent.C"))
case("missing-tf-terms", "agents[4].persistent", "transfer_function without 'terms'",
     lambda d: delete(d, "agents[4].persistent.terms"))
case("missing-tf-num", "agents[2].persistent.terms[0]", "term without 'num'",
     lambda d: delete(d, "agents[2].persistent.terms[0].num"))
case("missing-tf-den", "agents[3].persistent.terms[1]", "term without 'den'",
     lambda d: delete(d, "agents[3].persistent.terms[1].den"))

# =====================================================================================
# names
# =====================================================================================
setv("name-network-int", "network.name", 5, "network name = 5")
setv("name-network-bool", "network.name", True, "network name = true")
setv("name-network-array", "network.name", ["full"], "network name as an array")
setv("name-network-table", "network.name", {"en": "full"}, "network name as a table")
setv("name-network-datetime", "network.name", dt.datetime(1979, 5, 27, 7, 32),
     "network name a TOML datetime")
setv("name-network-too-long", "network.name", LONG, "a 300-character network name")
setv("name-agent-int", "agents[1].name", 2, "agent name = 2")
setv("name-agent-float", "agents[2].name", 2.5, "agent name = 2.5")
setv("name-agent-array", "agents[3].name", ["U"], "agent name as an array")
setv("name-agent-too-long", "agents[1].name", "S" * 201, "a 201-character agent name")
setv("name-agent-huge", "agents[1].name", "S" * 100_000,
     "a 100000-character agent name (message cut)")
setv("name-agent-duplicate", "agents[1].name", "R", "agents 0 and 1 both named 'R'")
case("name-agent-duplicate-quoted", "agents[2].name",
     "agents 0 and 2 both named 'R \"\u00fc\" \\' (quotes, a backslash, non-ASCII)",
     lambda d: (put(d, "agents[0].name", 'R "\u00fc" \\'),
                put(d, "agents[2].name", 'R "\u00fc" \\')))

# =====================================================================================
# scalar numeric fields: omega and every nonlinear parameter
# =====================================================================================
SCALARS = {
    "omega": "agents[0].persistent.modes[1].omega",
    "sat-gain": "agents[0].nonlinear.gain",
    "sat-limit": "agents[0].nonlinear.limit",
    "osc-gain": "agents[1].nonlinear.gain",
    "osc-rho": "agents[1].nonlinear.rho",
    "osc-theta": "agents[1].nonlinear.theta",
    "dz-gain": "agents[2].nonlinear.gain",
    "dz-width": "agents[2].nonlinear.width",
    "damp-gain": "agents[3].nonlinear.gain",
    "damp-a": "agents[3].nonlinear.a",
    "damp-c": "agents[3].nonlinear.c",
    "log-gain": "agents[4].nonlinear.gain",
    "log-r": "agents[4].nonlinear.r",
}
SCALAR_DEFECTS = [
    ("nan", "nonfinite", math.nan, "nan"),
    ("inf", "nonfinite", math.inf, "inf"),
    ("neginf", "nonfinite", -math.inf, "-inf"),
    ("hugeint", "hugeint", HUGE, "an integer literal 10**400"),
    ("string", "type", "0.5", "a string \"0.5\""),
    ("bool", "type", True, "true"),
    ("array", "type", [0.5], "an array [0.5]"),
    ("table", "type", {"value": 0.5}, "a table { value = 0.5 }"),
]
# Every defect for omega and the parameters of the paper's most-used kinds; a
# representative subset for the rest so that each field sees each category.
SUBSETS = {
    "omega": None, "sat-gain": None, "osc-theta": None,
    "sat-limit": ["nan", "neginf", "hugeint", "string", "bool", "array"],
    "osc-gain": ["inf", "hugeint", "table", "bool"],
    "osc-rho": ["nan", "neginf", "hugeint", "string", "array"],
    "dz-gain": ["nan", "inf", "hugeint", "string"],
    "dz-width": ["nan", "inf", "hugeint", "bool", "table"],
    "damp-gain": ["neginf", "hugeint", "array"],
    "damp-a": ["nan", "inf", "hugeint", "string", "bool"],
    "damp-c": ["nan", "inf", "hugeint", "table"],
    "log-gain": ["nan", "hugeint", "string"],
    "log-r": ["nan", "inf", "hugeint", "bool", "array"],
}
for label, path in SCALARS.items():
    keep = SUBSETS[label]
    for tag, cat, value, words in SCALAR_DEFECTS:
        if keep is None or tag in keep:
            nm = f"{cat}-{label}" + ("" if cat == tag else f"-{tag}")
            setv(nm, path, value, f"{path} = {words}")
setv("type-omega-datetime", SCALARS["omega"], dt.datetime(1979, 5, 27, 7, 32, 0),
     "omega a TOML datetime")
setv("type-sat-gain-date", SCALARS["sat-gain"], dt.date(2024, 1, 1), "gain a TOML date")
setv("type-osc-rho-time", SCALARS["osc-rho"], dt.time(7, 32), "rho a TOML time")

# parameter values out of their range (location must be the parameter, not the table)
setv("value-omega-negative", SCALARS["omega"], -0.5, "omega = -0.5 (outside [0, pi])")
setv("value-sat-limit-zero", SCALARS["sat-limit"], 0.0, "saturation limit = 0")
setv("value-sat-gain-negative", SCALARS["sat-gain"], -0.1, "saturation gain < 0")
setv("value-dz-width-negative", SCALARS["dz-width"], -0.5, "dead_zone width < 0")
setv("value-osc-rho-one", SCALARS["osc-rho"], 1.0, "oscillator rho = 1 (not stable)")
setv("value-damp-a-big", SCALARS["damp-a"], -1.5, "nonlinear_damping |a| > 1")
setv("value-damp-c-negative", SCALARS["damp-c"], -1.0, "nonlinear_damping c < 0")
setv("value-log-r-one", SCALARS["log-r"], 1.0, "logistic r = 1 (not finite gain)")

# =====================================================================================
# array fields: entries of the wrong type, non-finite, huge, ragged, empty, wrong shape
# =====================================================================================
ARRAYS = {
    # label: (path, an entry index, a wrong shape, a ragged version)
    "x0": ("agents[0].x0", "[2]", [[0.1, 0.0, 0.2], [0.0, 0.0, 0.0]], None),
    "residue": ("agents[0].persistent.modes[0].residue", "[1][0]",
                [[1.0, 0.2, 0.0], [0.0, 1.0, 0.0]], [[1.0, 0.2], [0.0]]),
    "residue-re": ("agents[0].persistent.modes[1].residue.re", "[0][0]",
                   [1.0, 0.0, 0.0, 1.0], [[1.0, 0.0], [0.0, 1.0, 0.0]]),
    "residue-im": ("agents[0].persistent.modes[1].residue.im", "[1][1]",
                   [[0.5, 0.0, 0.0], [0.0, 0.5, 0.0]], [[0.5], [0.0, 0.5]]),
    "A": ("agents[1].persistent.A", "[2][3]",
          [r[:5] for r in BASE["agents"][1]["persistent"]["A"]],
          [r if i != 4 else r[:5] for i, r in enumerate(BASE["agents"][1]["persistent"]["A"])]),
    "B": ("agents[1].persistent.B", "[4][1]", [[1.0, 0.0, 0.0]] * 6,
          [[1.0, 0.0], [0.0, 1.0], [1.0], [0.0, 0.0], [0.0, 1.0], [0.0, 0.0]]),
    "C": ("agents[1].persistent.C", "[0][0]", [[2.0, 0.0, 1.0, 0.0, 0.0, 0.0]] * 3,
          [[2.0, 0.0, 1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0, 1.0]]),
    "D": ("agents[1].persistent.D", "[0][1]", [[0.0]], [[0.0, 0.0], [0.0]]),
    "num": ("agents[2].persistent.terms[1].num", "[0][1][0]",
            [[3.4, 2.8], [1.1, -0.3]], [[[-8.0, -23.5], [-3.8, -7.1]], [[-21.0, -4.8]]]),
    "den": ("agents[2].persistent.terms[1].den", "[1]", [[1.0, -1.4142135623730951, 1.0]],
            None),
}
# where a wrong shape is only wrong relative to another field, expect the enclosing table
WRONG_AT = {
    "residue-re": "agents[0].persistent.modes[1].residue",
    "residue-im": "agents[0].persistent.modes[1].residue",
    "A": "agents[1].persistent", "B": "agents[1].persistent", "C": "agents[1].persistent",
}
ARRAY_DEFECTS = [
    ("nan", "nonfinite", math.nan, "entry nan"),
    ("inf", "nonfinite", math.inf, "entry inf"),
    ("neginf", "nonfinite", -math.inf, "entry -inf"),
    ("hugeint", "hugeint", HUGE, "entry 10**400 (integer literal)"),
    ("string", "type", "1.0", "entry a string"),
    ("bool", "type", False, "entry false"),
    ("table", "type", {"re": 1.0}, "entry a table"),
    ("datetime", "type", dt.time(12, 0), "entry a TOML time"),
]
ARRAY_SUBSETS = {
    "x0": None,
    "residue": None,
    "residue-re": ["nan", "inf", "hugeint", "string"],
    "residue-im": ["nan", "neginf", "hugeint", "bool"],
    "A": ["nan", "inf", "hugeint", "string", "bool"],
    "B": ["nan", "neginf", "hugeint", "table"],
    "C": ["nan", "inf", "hugeint", "string"],
    "D": ["nan", "inf", "string"],
    "num": ["nan", "inf", "neginf", "hugeint", "string", "bool", "datetime"],
    "den": ["nan", "inf", "hugeint", "string", "bool"],
}
for label, (path, idx, wrong, ragged) in ARRAYS.items():
    keep = ARRAY_SUBSETS[label]
    for tag, cat, value, words in ARRAY_DEFECTS:
        if keep is None or tag in keep:
            nm = f"{cat}-{label}-entry" + ("" if cat == tag else f"-{tag}")
            setentry(nm, path, idx, value, f"{path}{idx}: {words}")
    setv(f"shape-{label}-wrong", path, wrong, f"{path} has the wrong shape",
         expect=WRONG_AT.get(label, path))
    if ragged is not None:
        setv(f"shape-{label}-ragged", path, ragged, f"{path} is a ragged array")
    setv(f"empty-{label}", path, [], f"{path} = []")
    setv(f"type-{label}-as-number", path, 1.0, f"{path} = 1.0 (a number, not an array)")
    setv(f"type-{label}-as-table", path, {"data": get(BASE, path) if "re" not in path else 1.0},
         f"{path} a table")

setv("shape-x0-short", "agents[0].x0", [0.1, 0.0, 0.2, 0.0, 0.0], "x0 with 5 of 6 numbers")
case("shape-x0-on-tf-agent", "agents[3].x0", "x0 with 3 numbers for an order-6 agent",
    lambda d: insert_after(d, "agents[3].name", "x0", [0.0, 0.0, 0.0]))
setv("shape-residue-3d", "agents[0].persistent.modes[0].residue", [[[1.0, 0.2], [0.0, 1.0]]],
     "residue with three dimensions")
setv("shape-A-not-square", "agents[1].persistent.A",
     [r for r in BASE["agents"][1]["persistent"]["A"][:5]], "A is 5x6",
     expect="agents[1].persistent")
setv("shape-B-rows", "agents[1].persistent.B", BASE["agents"][1]["persistent"]["B"][:5],
     "B has 5 rows, A has 6", expect="agents[1].persistent")
setv("shape-num-wrong-m", "agents[2].persistent.terms[0].num", [[[3.4], [2.8]]],
     "num of term 0 is 1x2, term 1 is 2x2", expect="agents[2].persistent.terms")
setv("shape-num-4d", "agents[2].persistent.terms[0].num", [[[[3.4], [2.8]], [[1.1], [-0.3]]]],
     "num with four dimensions", expect="agents[2].persistent.terms[0].num")
setv("shape-num-empty-poly", "agents[2].persistent.terms[0].num", [[[], [2.8]], [[1.1], [-0.3]]],
     "one num polynomial is []", expect="agents[2].persistent.terms[0].num")
setv("value-D-nonzero", "agents[1].persistent.D", [[0.0, 0.1], [0.0, 0.0]],
     "D is not zero (the persistent part must be strictly proper)")
setv("value-den-subnormal-leading", "agents[2].persistent.terms[0].den", [5e-324, -1.0],
     "leading denominator coefficient 5e-324", expect="agents[2].persistent.terms[0]")
setv("value-den-all-zero", "agents[4].persistent.terms[0].den", [0.0, 0.0],
     "denominator identically 0", expect="agents[4].persistent.terms[0]")
setv("value-den-huge-float", "agents[2].persistent.terms[0].den", [1e-308, -1e308],
     "den = [1e-308, -1e308] (normalising overflows)", expect="agents[2].persistent.terms[0]")
case("value-modes-repeated", "agents[0].persistent.modes",
     "the mode at pi/4 given twice in one agent",
     lambda d: get(d, "agents[0].persistent.modes").append(
         copy.deepcopy(get(d, "agents[0].persistent.modes[1]"))))

# =====================================================================================
# graph
# =====================================================================================
E = "graph.edges"
for name, edge, words in [
    ("graph-edge-negative-from", [-1, 3, 1.0], "from = -1"),
    ("graph-edge-negative-to", [2, -3, 1.0], "to = -3"),
    ("graph-edge-float-index", [2.0, 3, 1.0], "from = 2.0 (a float)"),
    ("graph-edge-fractional-index", [2, 3.5, 1.0], "to = 3.5"),
    ("graph-edge-bool-index", [True, 3, 1.0], "from = true"),
    ("graph-edge-string-index", ["2", 3, 1.0], "from = \"2\""),
    ("graph-edge-index-out-of-range", [2, 5, 1.0], "to = 5 with 5 agents"),
    ("graph-edge-index-int64-overflow", [2, 2**63, 1.0], "to = 2**63 (beyond int64)"),
    ("graph-edge-index-hugeint", [HUGE, 3, 1.0], "from = 10**400"),
    ("graph-edge-weight-string", [2, 3, "1.0"], "weight a string"),
    ("graph-edge-weight-bool", [2, 3, True], "weight = true"),
    ("graph-edge-weight-nan", [2, 3, math.nan], "weight nan"),
    ("graph-edge-weight-inf", [2, 3, math.inf], "weight inf"),
    ("graph-edge-weight-hugeint", [2, 3, HUGE], "weight 10**400 (integer literal)"),
    ("graph-edge-weight-table", [2, 3, {"w": 1.0}], "weight a table"),
    ("graph-edge-too-short", [2], "edge with one entry"),
    ("graph-edge-too-long", [2, 3, 1.0, 0.5], "edge with four entries"),
    ("graph-edge-empty", [], "edge []"),
    ("graph-edge-nested", [[2, 3], 1.0], "edge [[from, to], weight]"),
    ("graph-edge-table", {"from": 2, "to": 3, "weight": 1.0}, "edge as an inline table"),
    ("graph-edge-number", 2, "edge as a number"),
    ("graph-edge-string", "2->3", "edge as a string"),
]:
    setentry(name, E, "[3]", edge, f"graph.edges[3]: {words}", expect="graph.edges[3]")
setv("graph-edges-table", E, {"0": [1, 1.0]}, "edges as a table")
setv("graph-edges-string", E, "0->1", "edges as a string")
setv("graph-edges-number", E, 1, "edges = 1")
setv("graph-edges-flat", E, [0, 1, 1.0, 1, 0, 2.0], "edges flattened into one array")
setv("graph-edges-self-loop", E, BASE["graph"]["edges"] + [[3, 3, 1.0]],
     "self-loop [3, 3, 1.0] added", expect="graph.edges[6]")
setv("graph-edges-negative-weight", E, BASE["graph"]["edges"][:5] + [[4, 2, -1.0]],
     "weight -1.0", expect="graph.edges[5]")
case("graph-two-forms", "graph", "both edges and laplacian given",
     lambda d: d["graph"].update(laplacian=_laplacian(d)))

# adjacency / Laplacian variants
for kind, short in (("adjacency", "adj"), ("laplacian", "lap")):
    P = f"graph.{kind}"
    good = _adjacency(BASE) if kind == "adjacency" else _laplacian(BASE)
    for tag, cat, value in [("nan", "nonfinite", math.nan), ("inf", "nonfinite", math.inf),
                            ("neginf", "nonfinite", -math.inf), ("hugeint", "hugeint", HUGE),
                            ("string", "type", "1"), ("bool", "type", True)]:
        if kind == "adjacency" and tag == "neginf":
            continue
        setentry(f"{cat}-{short}-{tag}", P, "[1][0]", value, f"{P}[1][0]: {tag}",
                 base=kind)
    setv(f"shape-{short}-ragged", P, good[:4] + [good[4][:4]], f"{P} ragged", base=kind)
    setv(f"shape-{short}-not-square", P, [r[:4] for r in good], f"{P} is 5x4", base=kind)
    setv(f"shape-{short}-wrong-size", P, [r[:4] for r in good[:4]], f"{P} is 4x4 for 5 agents",
         base=kind)
    setv(f"shape-{short}-1d", P, good[0], f"{P} one-dimensional", base=kind)
    setv(f"shape-{short}-3d", P, [good], f"{P} three-dimensional", base=kind)
    setv(f"empty-{short}", P, [], f"{P} = []", base=kind)
    setv(f"empty-{short}-rows", P, [[] for _ in good], f"{P} = [[], [], ...]", base=kind)
    setv(f"type-{short}-table", P, {"rows": good}, f"{P} as a table", base=kind)
    setv(f"type-{short}-scalar", P, 0.0, f"{P} = 0.0", base=kind)
setentry("value-adj-negative", "graph.adjacency", "[2][1]", -1.5, "negative adjacency weight",
         base="adjacency")
case("value-lap-positive-offdiag", "graph.laplacian",
     "positive off-diagonal Laplacian entry (row 0 = [-1, 1, 0, 0, 0])",
     lambda d: (put(d, "graph.laplacian[0][1]", 1.0), put(d, "graph.laplacian[0][0]", -1.0)),
     base="laplacian")

# =====================================================================================
# clusters
# =====================================================================================
C = "network.clusters"
setv("clusters-float-labels", C, [0.0, 0.0, 1.0, 1.0, 1.0], "float labels")
setv("clusters-one-float-label", C, [0, 0, 1, 1, 1.5], "one label 1.5")
setv("clusters-bool-labels", C, [False, False, True, True, True], "bool labels")
setv("clusters-string-labels", C, ["a", "a", "b", "b", "b"], "string labels")
setv("clusters-too-few", C, [0, 0, 1], "3 labels for 5 agents")
setv("clusters-too-many", C, [0, 0, 1, 1, 1, 1], "6 labels for 5 agents")
setv("clusters-empty", C, [], "clusters = []")
setv("clusters-scalar", C, 0, "clusters = 0")
setv("clusters-table", C, {"R": 0, "S": 0}, "clusters as a table")
setv("clusters-nested", C, [[0], [0], [1], [1], [1]], "clusters nested arrays")
setv("clusters-hugeint-label", C, [0, 0, 1, 1, HUGE], "label 10**400")
setv("clusters-nan-label", C, [0, 0, 1, 1, math.nan], "label nan")

# =====================================================================================
# not TOML (edits of the text of the base)
# =====================================================================================
def sub(old, new, count=1):
    def f(s):
        assert old in s, old
        return s.replace(old, new, count)
    return f


TOML_CASES = [
    ("duplicate-key", sub("gain = 0.02\nlimit = 1.0", "gain = 0.02\ngain = 0.03\nlimit = 1.0"),
     "the key 'gain' twice in one table"),
    ("duplicate-table", sub("[graph]\n", "[graph]\nedges = [[0, 1]]\n\n[graph]\n"),
     "[graph] defined twice"),
    ("table-then-array", sub('[[agents]]\nname = "S"', '[agents]\nname = "S"'),
     "[agents] after [[agents]]"),
    ("unterminated-string", sub('name = "full"', 'name = "full'), "unterminated string"),
    ("missing-value", sub("gain = 0.02", "gain ="), "key without a value"),
    ("unclosed-array", sub("x0 = [0.1, 0.0, 0.2, 0.0, 0.0, 0.0]", "x0 = [0.1, 0.0, 0.2,"),
     "unclosed array"),
    ("bad-escape", sub('name = "full"', 'name = "f\\qull"'), "invalid escape \\q"),
    ("bare-word-value", sub("limit = 1.0", "limit = high"), "bare word as a value"),
    ("leading-zero", sub("limit = 1.0", "limit = 01"), "integer with a leading zero"),
    ("trailing-dot-float", sub("limit = 1.0", "limit = 1."), "float '1.'"),
    ("inline-table-trailing-comma", sub("den = [1.0, -1.0] }", "den = [1.0, -1.0], }"),
     "trailing comma in an inline table"),
    ("inline-table-newline", sub("den = [1.0, -1.0] }", "den = [1.0, -1.0]\n }"),
     "newline inside an inline table"),
    ("surrogate-escape", sub('name = "full"', 'name = "\\uD800"'), "escape of a surrogate"),
    ("key-only", sub("[graph]\n", "[graph]\nedges\n"), "a key with no '='"),
    ("header-unclosed", sub("[graph]", "[graph"), "unclosed table header"),
    ("json-style", lambda s: '{"network": {"name": "full"}}\n', "a JSON document"),
]


def _exp(suggest_key: str, names: list[str]) -> bool:
    return bool(difflib.get_close_matches(suggest_key, names, n=1))


def main():
    for p in HERE.glob("*.toml"):
        if not p.name.startswith("_"):
            p.unlink()
    for kind in ("adjacency", "laplacian"):
        doc = variant(kind)
        doc_text = dumps(doc)
        (HERE / f"_good_{kind}.toml").write_text(
            f"# A valid spec: _good_full.toml with its graph given as {kind}.\n" + doc_text,
            encoding="utf-8")
    seen = set()
    for name, expect, defect, (fn, base, _text) in CASES:
        assert name not in seen, name
        seen.add(name)
        doc = variant(base)
        fn(doc)
        body = dumps(doc)
        head = "".join(f"# expect: {e}\n" for e in expect) + f"# defect: {defect}\n"
        (HERE / f"{name}.toml").write_text(head + body, encoding="utf-8")
    for name, fn, defect in TOML_CASES:
        assert name not in seen
        (HERE / f"toml-{name}.toml").write_text(
            f"# expect: TOML\n# defect: {defect}\n" + fn(dumps(variant("full"))),
            encoding="utf-8")
    # sanity: every suggestion a did-you-mean line promises is close by difflib's measure
    for name, expect, _, _ in CASES:
        for e in expect:
            if e.startswith("did you mean"):
                wrong = expect[0].rsplit(".", 1)[-1]
                right = e.split("'")[1]
                assert _exp(wrong, [right]), (name, wrong, right)
    print(f"wrote {len(CASES) + len(TOML_CASES)} malformed specs to {HERE}", file=sys.stderr)


if __name__ == "__main__":
    main()
