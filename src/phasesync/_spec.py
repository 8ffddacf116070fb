"""TOML network specs: loader (stdlib ``tomllib``) and writer.

Format (see ``docs/spec-format.md``)::

    [network]
    name = "example"
    clusters = [0, 0, 1]          # optional, one label per agent

    [graph]                        # exactly one of: edges, adjacency, laplacian
    edges = [[0, 1, 1.0], [1, 2, 2.0]]   # [from, to, weight]: "to" receives from "from"

    [[agents]]
    name = "P1"
    x0 = [0.1, 0.2, ...]           # optional initial state of the persistent part
    [agents.persistent]
    form = "transfer_function"     # or "state_space" or "residues"
    terms = [ { num = [[[3.4], [2.8]], [[1.1], [-0.3]]], den = [1.0, -1.0] } ]
    [agents.nonlinear]             # optional
    kind = "saturation"
    gain = 0.1
    limit = 1.0

Numbers are read exactly as written (TOML floats are IEEE doubles); a run never
modifies a spec. Errors name the file, the table and the field.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np

from ._agents import Agent, PersistentPart
from .errors import PhaseSyncError, SpecError
from ._graph import laplacian_matrix
from ._network import Network
from ._nonlinear import NONLINEARITIES, make_nonlinearity

__all__ = ["load_network", "loads_network", "dump_network", "dumps_network"]


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _check_numbers(x, where: str):
    """Recursively require numbers (not strings or booleans) in nested lists."""
    if isinstance(x, list):
        for k, v in enumerate(x):
            _check_numbers(v, f"{where}[{k}]")
    elif not _is_number(x):
        raise SpecError(f"{where}: expected a number, got {type(x).__name__} {x!r}")


def _need(tbl: dict, key: str, where: str):
    if key not in tbl:
        raise SpecError(f"{where}: missing field '{key}'")
    return tbl[key]


def _complex_matrix(entry, where):
    """A residue: real matrix, or {re = [...], im = [...]}."""
    if isinstance(entry, dict):
        re = _need(entry, "re", where)
        im = entry.get("im", None)
        _check_numbers(re, f"{where}.re")
        R = np.asarray(re, dtype=float)
        if im is None:
            return R
        _check_numbers(im, f"{where}.im")
        Im = np.asarray(im, dtype=float)
        if Im.shape != R.shape:
            raise SpecError(f"{where}: re has shape {R.shape} but im has shape {Im.shape}")
        return R + 1j * Im
    _check_numbers(entry, where)
    return np.asarray(entry, dtype=float)


def _persistent(tbl: dict, where: str, name: str) -> PersistentPart:
    form = _need(tbl, "form", where)
    try:
        if form == "state_space":
            mats = {}
            for k in ("A", "B", "C"):
                mats[k] = _need(tbl, k, where)
                _check_numbers(mats[k], f"{where}.{k}")
            D = tbl.get("D")
            if D is not None:
                _check_numbers(D, f"{where}.D")
            return PersistentPart.from_state_space(mats["A"], mats["B"], mats["C"], D, name=name)
        if form == "residues":
            modes = _need(tbl, "modes", where)
            if not isinstance(modes, list):
                raise SpecError(f"{where}.modes: expected an array of tables")
            items = []
            for k, md in enumerate(modes):
                w = f"{where}.modes[{k}]"
                om = _need(md, "omega", w)
                if not _is_number(om):
                    raise SpecError(f"{w}.omega: expected a number, got {om!r}")
                items.append((om, _complex_matrix(_need(md, "residue", w), f"{w}.residue")))
            return PersistentPart.from_residues(items, name=name)
        if form == "transfer_function":
            terms = _need(tbl, "terms", where)
            if not isinstance(terms, list) or not terms:
                raise SpecError(f"{where}.terms: expected a non-empty array of tables")
            pairs = []
            for k, t in enumerate(terms):
                w = f"{where}.terms[{k}]"
                num, den = _need(t, "num", w), _need(t, "den", w)
                _check_numbers(num, f"{w}.num")
                _check_numbers(den, f"{w}.den")
                pairs.append((num, den))
            return PersistentPart.from_transfer_function(pairs, name=name)
    except SpecError:
        raise
    except PhaseSyncError as exc:
        raise SpecError(f"{where}: {exc}") from exc
    raise SpecError(f"{where}.form: unknown form {form!r} (use state_space, transfer_function "
                    "or residues)")


def _graph(tbl: dict, n: int, where: str):
    keys = [k for k in ("edges", "adjacency", "laplacian") if k in tbl]
    if len(keys) != 1:
        raise SpecError(f"{where}: give exactly one of 'edges', 'adjacency', 'laplacian'; "
                        f"got {keys or 'none'}")
    key = keys[0]
    val = tbl[key]
    _check_numbers(val, f"{where}.{key}")
    try:
        if key == "edges":
            edges = []
            for k, e in enumerate(val):
                if len(e) not in (2, 3) or not all(isinstance(v, int) for v in e[:2]):
                    raise SpecError(f"{where}.edges[{k}]: expected [from, to] or "
                                    f"[from, to, weight] with integer agent indices; got {e}")
                edges.append(tuple(e))
            from ._graph import adjacency_from_edges
            A = adjacency_from_edges(edges, n=n)
            return laplacian_matrix(A, sparse=False), {"edges": val}
        if key == "adjacency":
            return laplacian_matrix(np.asarray(val, dtype=float)), {"adjacency": val}
        return np.asarray(val, dtype=float), {"laplacian": val}
    except SpecError:
        raise
    except PhaseSyncError as exc:
        raise SpecError(f"{where}.{key}: {exc}") from exc


def loads_network(text: str, source: str = "<string>") -> Network:
    """Parse a TOML spec string (``source`` names it in errors)."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{source}: not valid TOML: {exc}") from exc
    try:
        return _build(doc, source)
    except SpecError as exc:
        msg = str(exc)
        raise SpecError(msg if msg.startswith(source) else f"{source}: {msg}") from None


def _build(doc: dict, src: str) -> Network:
    net = doc.get("network", {})
    if not isinstance(net, dict):
        raise SpecError("[network] must be a table")
    agents_tbl = _need(doc, "agents", "top level")
    if not isinstance(agents_tbl, list) or not agents_tbl:
        raise SpecError("[[agents]]: expected a non-empty array of tables")
    agents = []
    for i, at in enumerate(agents_tbl):
        where = f"agents[{i}]"
        name = at.get("name", f"agent{i}")
        if not isinstance(name, str):
            raise SpecError(f"{where}.name: expected a string")
        pers = _persistent(_need(at, "persistent", where), f"{where}.persistent", name)
        nl = None
        if "nonlinear" in at:
            nt = dict(at["nonlinear"])
            kind = _need(nt, "kind", f"{where}.nonlinear")
            if kind not in NONLINEARITIES:
                raise SpecError(f"{where}.nonlinear.kind: unknown kind {kind!r}; known: "
                                f"{sorted(NONLINEARITIES)}")
            params = {k: v for k, v in nt.items() if k != "kind"}
            for k, v in params.items():
                if not _is_number(v):
                    raise SpecError(f"{where}.nonlinear.{k}: expected a number, got {v!r}")
            try:
                nl = make_nonlinearity(kind, **params)
            except PhaseSyncError as exc:
                raise SpecError(f"{where}.nonlinear: {exc}") from exc
        x0 = None
        if "x0" in at:
            _check_numbers(at["x0"], f"{where}.x0")
            x0 = np.asarray(at["x0"], dtype=float)
            if x0.shape != (pers.order,):
                raise SpecError(f"{where}.x0: expected {pers.order} numbers (the order of the "
                                f"persistent part); got shape {x0.shape}")
        agents.append(Agent(name, pers, nl, x0))
    L, graph_src = _graph(_need(doc, "graph", "top level"), len(agents), "graph")
    clusters = net.get("clusters")
    if clusters is not None:
        if not isinstance(clusters, list) or not all(
            isinstance(c, int) and not isinstance(c, bool) for c in clusters
        ):
            raise SpecError("network.clusters: expected an array of integers")
    try:
        return Network(agents, L, clusters, name=str(net.get("name", Path(src).stem)),
                       meta={"graph": graph_src, "source": src})
    except SpecError:
        raise
    except PhaseSyncError as exc:
        raise SpecError(f"network: {exc}") from exc


def load_network(path) -> Network:
    """Load a network spec file.

    Raises
    ------
    SpecError
        With the file, table and field in the message.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise SpecError(f"{p}: cannot read spec: {exc.strerror}") from exc
    return loads_network(text, source=str(p))


# -- writer -----------------------------------------------------------------------------
def _fmt(x) -> str:
    if isinstance(x, str):
        return '"' + x.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if isinstance(x, (float, np.floating)):
        return repr(float(x))
    if isinstance(x, dict):
        return "{ " + ", ".join(f"{k} = {_fmt(v)}" for k, v in x.items()) + " }"
    if isinstance(x, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_fmt(v) for v in list(x)) + "]"
    raise TypeError(f"cannot write {type(x).__name__} to TOML")


def _residue_value(N):
    N = np.asarray(N)
    if np.all(N.imag == 0):
        return N.real.tolist()
    return {"re": N.real.tolist(), "im": N.imag.tolist()}


def dumps_network(net: Network) -> str:
    """TOML text for ``net``; loading it gives the same network (round trip)."""
    lines = ["[network]", f"name = {_fmt(net.name)}"]
    if net.clusters is not None:
        lines.append(f"clusters = {_fmt(list(net.clusters))}")
    lines += ["", "[graph]"]
    g = net.meta.get("graph")
    if g and "edges" in g:
        lines.append(f"edges = {_fmt(g['edges'])}")
    else:
        lines.append(f"laplacian = {_fmt(net.laplacian().tolist())}")
    for a in net.agents:
        lines += ["", "[[agents]]", f"name = {_fmt(a.name)}"]
        if a.x0 is not None:
            lines.append(f"x0 = {_fmt(np.asarray(a.x0).tolist())}")
        lines.append("[agents.persistent]")
        src = a.persistent.source
        form = src.get("form", "state_space")
        lines.append(f"form = {_fmt(form)}")
        if form == "state_space":
            for k in ("A", "B", "C"):
                lines.append(f"{k} = {_fmt(src[k])}")
        elif form == "residues":
            for md in src["modes"]:
                lines.append("[[agents.persistent.modes]]")
                lines.append(f"omega = {_fmt(md['omega'])}")
                lines.append(f"residue = {_fmt(_residue_value(md['residue']))}")
        else:
            lines.append("terms = [")
            for t in src["terms"]:
                lines.append(f"  {{ num = {_fmt(t['num'])}, den = {_fmt(t['den'])} }},")
            lines.append("]")
        if a.nonlinear is not None:
            lines.append("[agents.nonlinear]")
            lines.append(f"kind = {_fmt(a.nonlinear.kind)}")
            for k, v in a.nonlinear.params().items():
                lines.append(f"{k} = {_fmt(float(v))}")
    return "\n".join(lines) + "\n"


def dump_network(net: Network, path) -> None:
    """Write ``net`` as a TOML spec to ``path``."""
    Path(path).write_text(dumps_network(net), encoding="utf-8")
