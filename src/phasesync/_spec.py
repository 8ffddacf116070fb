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

import logging
import os
import re
import stat
import tomllib
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from ._agents import Agent, PersistentPart
from ._graph import (
    adjacency_from_edges,
    laplacian_edges,
    laplacian_matrix,
    validate_laplacian,
)
from ._network import Network
from ._nonlinear import make_nonlinearity
from ._schema import SPEC, check, derived_name, name_key, quote
from ._tolerances import SPARSE_ABOVE
from ._validate import is_path_name
from .errors import GraphError, OutputError, PhaseSyncError, SpecError

__all__ = ["load_network", "loads_network", "network_from_dict", "dump_network",
           "dumps_network"]


#: Largest spec file read (bytes); a larger one is refused before it is read.
MAX_SPEC_BYTES = 64 * 2**20


def _complex_matrix(entry) -> np.ndarray:
    """A residue: a real matrix, or ``{re = [...], im = [...]}`` (schema-checked)."""
    if isinstance(entry, dict):
        R = np.asarray(entry["re"], dtype=float)
        if "im" not in entry:
            return R
        Im = np.asarray(entry["im"], dtype=float)
        if Im.shape != R.shape:
            raise SpecError(f"re has shape {R.shape} but im has shape {Im.shape}")
        return R + 1j * Im
    return np.asarray(entry, dtype=float)


def _agent(tbl: dict, name: str, x0) -> Agent:
    """The agent of a ``persistent`` table: poles inside the unit disk in the
    state-space and transfer-function forms make a stable linear part (eq. (1))."""
    form = tbl["form"]
    if form == "state_space":
        return Agent.from_state_space("", tbl["A"], tbl["B"], tbl["C"], tbl.get("D"), x0=x0)
    if form == "transfer_function":
        return Agent.from_transfer_function("", [(t["num"], t["den"]) for t in tbl["terms"]])
    return Agent("", _residues_part(tbl, name))


def _residues_part(tbl: dict, name: str) -> PersistentPart:
    """The ``residues`` form: eq. (2), one residue per mode."""
    items = []
    for k, md in enumerate(tbl["modes"]):
        try:
            items.append((float(md["omega"]), _complex_matrix(md["residue"])))
        except SpecError as exc:
            raise SpecError(f"modes[{k}].residue: {exc}") from None
    return PersistentPart.from_residues(items, name=name)


#: Fields named at the start of a constructor's message (``"modes[1].omega: ..."``).
_FIELD = re.compile(r"^((?:modes|terms)(?:\[\d+\])?(?:\.\w+)?(?:\[\d+\])*|[ABCD]): ")


def _located(where: str, msg: str, field: re.Pattern) -> str:
    """``where.FIELD: rest`` when ``msg`` starts with a field of ``where``, else
    ``where: msg``."""
    m = field.match(msg)
    if m is None:
        return f"{where}: {msg}"
    return f"{where}.{m.group(1)}: {msg[m.end():] if field is _FIELD else msg}"


def _graph(tbl: dict, n: int):
    keys = [k for k in ("edges", "adjacency", "laplacian") if k in tbl]
    if len(keys) != 1:
        raise SpecError(f"graph: give exactly one of 'edges', 'adjacency', 'laplacian'; "
                        f"got {', '.join(keys) or 'none'}")
    key = keys[0]
    val = tbl[key]
    where = f"graph.{key}"
    try:
        if key == "edges":
            seen = set()
            for k, e in enumerate(val):
                for end in e[:2]:
                    if end >= n:
                        raise SpecError(f"{where}[{k}]: agent index {end} out of range "
                                        f"(there are {n} agents, numbered from 0)")
                if e[0] == e[1]:
                    raise SpecError(f"{where}[{k}]: self-loop at agent {e[0]}")
                if (e[0], e[1]) in seen:
                    raise SpecError(f"{where}[{k}]: edge {e[0]} -> {e[1]} is listed twice")
                if len(e) > 2 and 0 < abs(e[2]) < np.finfo(float).tiny:
                    # a subnormal weight has lost its precision (5e-324 is a single bit):
                    # the analysis failed on it with a message that named no field
                    raise SpecError(f"{where}[{k}]: weight {e[2]!r} is below the smallest "
                                    "normal double (2.2e-308) and keeps no precision: rescale "
                                    "the weights")
                seen.add((e[0], e[1]))
            A = adjacency_from_edges([tuple(e) for e in val], n=n)
            return laplacian_matrix(A, sparse=n > SPARSE_ABOVE), {"edges": val}
        M = np.asarray(val, dtype=float)
        if M.shape != (n, n):
            raise SpecError(f"{where}: expected {n} x {n} (one row per agent); got "
                            f"{M.shape[0]} x {M.shape[1]}")
        tiny = np.argwhere((M != 0) & (np.abs(M) < np.finfo(float).tiny))
        if tiny.size:
            i, j = (int(v) for v in tiny[0])
            raise SpecError(f"{where}[{i}][{j}]: {M[i, j]!r} is below the smallest normal "
                            "double (2.2e-308) and keeps no precision: rescale the weights")
        if key == "adjacency":
            return laplacian_matrix(M), {"adjacency": val}
        return validate_laplacian(M, name="L"), {"laplacian": val}
    except SpecError:
        raise
    except PhaseSyncError as exc:
        raise SpecError(f"{where}: {exc}") from exc


def loads_network(text: str, source: str = "<string>") -> Network:
    """Parse a TOML spec string (``source`` names it in errors).

    The document is checked against the schema (:data:`phasesync._schema.SPEC`) before
    any number is converted: unknown keys, wrong kinds, ragged arrays, non-finite numbers
    and out-of-range integers are refused with the dotted path of the field.

    Raises
    ------
    SpecError
        One line: ``SOURCE: PATH: what is wrong``.
    """
    if not isinstance(text, str):
        raise SpecError(f"{source}: a spec is text (str); got {type(text).__name__}"
                        + (" (decode it, or give the file to load_network)"
                           if isinstance(text, (bytes, bytearray)) else ""))
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{source}: not valid TOML: {_one_line(str(exc))}") from None
    except RecursionError:
        raise SpecError(f"{source}: not valid TOML: nested too deeply") from None
    return network_from_dict(doc, source)


def network_from_dict(doc: dict, source: str = "<dict>") -> Network:
    """A network from a parsed spec document (the dict ``tomllib`` gives), checked as a
    spec file is.

    Examples
    --------
    >>> net = network_from_dict({"graph": {"edges": [[0, 1, 1.0]]}, "agents": [
    ...     {"name": "a", "persistent": {"form": "residues",
    ...                                  "modes": [{"omega": 0.0, "residue": [[1.0]]}]}},
    ...     {"name": "b", "persistent": {"form": "residues",
    ...                                  "modes": [{"omega": 0.0, "residue": [[2.0]]}]}}]})
    >>> net.n, net.m
    (2, 1)
    """
    try:
        check(doc, SPEC)
        return _build(doc, source)
    except RecursionError:
        raise SpecError(f"{source}: nested too deeply") from None
    except SpecError as exc:
        raise SpecError(f"{source}: {_one_line(str(exc))}") from None
    except PhaseSyncError as exc:
        raise SpecError(f"{source}: {_one_line(str(exc))}") from None


def _one_line(msg: str) -> str:
    return " ".join(msg.split("\n")).replace("\r", " ")


@contextmanager
def _located_notes(where: str, who: str):
    """Notes the agent constructors log (``": terms[1]: pole ..."``, no location) say
    where in the spec they are: ``FILE: agents[i].persistent.terms[1]: ... (agent 'x')``."""
    log = logging.getLogger("phasesync")

    def locate(record: logging.LogRecord) -> bool:
        record.msg = _located(where, record.getMessage().lstrip(": "), _FIELD) + who
        record.args = ()
        return True

    log.addFilter(locate)
    try:
        yield
    finally:
        log.removeFilter(locate)


def _build(doc: dict, src: str) -> Network:
    net = doc.get("network", {})
    agents = []
    names: dict[str, int] = {}
    for i, at in enumerate(doc["agents"]):
        name = at.get("name", f"agent{i}")
        where = f"agents[{i}]"
        key = name_key(name)
        if key in names:
            raise SpecError(f"{where}.name: {quote(name)} is also the name of "
                            f"agents[{names[key]}] (names must be unique, compared in "
                            "Unicode NFC form)")
        names[key] = i
        who = f" (agent {quote(name)})"
        pt = at["persistent"]
        x0 = np.asarray(at["x0"], dtype=float) if "x0" in at else None
        full = len(pt["A"]) if pt["form"] == "state_space" else None
        try:
            with _located_notes(f"{src}: {where}.persistent", who):
                agent = _agent(pt, "", None)
        except PhaseSyncError as exc:
            raise SpecError(_located(f"{where}.persistent", str(exc).lstrip(": "), _FIELD)
                            + who) from None
        except (np.linalg.LinAlgError, FloatingPointError, OverflowError) as exc:
            raise SpecError(f"{where}.persistent: the numbers cannot be processed in double "
                            f"precision ({type(exc).__name__}: {exc}){who}") from None
        if x0 is not None and full is not None:
            if x0.size != full:
                raise SpecError(f"{where}.x0: expected {full} numbers (the order of A); got "
                                f"{x0.size}{who}")
            agent = _agent(pt, "", x0)
        pers = agent.persistent
        nl = None
        if "nonlinear" in at:
            params = {k: float(v) for k, v in at["nonlinear"].items() if k != "kind"}
            kind = at["nonlinear"]["kind"]
            try:
                nl = make_nonlinearity(kind, **params)
            except PhaseSyncError as exc:
                param = re.compile(rf"^{re.escape(kind)}: \|?(\w+)\|? ")
                raise SpecError(_located(f"{where}.nonlinear", str(exc), param) + who) from None
        if full is None and x0 is not None:
            if x0.shape != (pers.order,):
                raise SpecError(f"{where}.x0: expected {pers.order} numbers (the order of the "
                                f"persistent part); got {x0.size}{who}")
            agent = replace(agent, x0=x0)
        agents.append(replace(agent, name=name, nonlinear=nl))
    L, graph_src = _graph(doc["graph"], len(agents))
    clusters = net.get("clusters")
    if clusters is not None and len(clusters) != len(agents):
        raise SpecError(f"network.clusters: {len(clusters)} labels for {len(agents)} agents")
    try:
        return Network(agents, L, clusters, name=net.get("name", derived_name(Path(src).stem)),
                       meta={"graph": graph_src, "source": src},
                       dt=float(net["dt"]) if "dt" in net else None)
    except PhaseSyncError as exc:
        raise SpecError(f"network: {exc}") from None


def load_network(path: str | os.PathLike) -> Network:
    """Load a network spec file (UTF-8 TOML, at most :data:`MAX_SPEC_BYTES`).

    Raises
    ------
    SpecError
        With the file, table and field in the message: also for a file that cannot be
        read, is not a regular file (a FIFO, a device), is too large or is not UTF-8.
    """
    p = Path(path)
    try:
        st = p.stat()
        if not stat.S_ISREG(st.st_mode):
            raise SpecError(f"{p}: not a regular file")
        if st.st_size > MAX_SPEC_BYTES:
            raise SpecError(f"{p}: {st.st_size} bytes exceed the spec size limit of "
                            f"{MAX_SPEC_BYTES} bytes")
        with open(p, "rb") as fh:
            raw = fh.read(MAX_SPEC_BYTES + 1)
    except OSError as exc:
        raise SpecError(f"{p}: cannot read spec: {exc.strerror}") from None
    if len(raw) > MAX_SPEC_BYTES:
        raise SpecError(f"{p}: larger than the spec size limit of {MAX_SPEC_BYTES} bytes")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SpecError(f"{p}: not UTF-8 text (byte {exc.start})") from None
    # a byte-order mark is how some editors mark UTF-8, not part of the TOML
    return loads_network(text.removeprefix("\ufeff"), source=str(p))


# -- writer (tomli-w) ---------------------------------------------------------------------
def _residue_value(N):
    N = np.asarray(N)
    if np.all(N.imag == 0):
        return N.real.tolist()
    return {"re": N.real.tolist(), "im": N.imag.tolist()}


def _plain(x):
    """Nested lists of Python floats/ints (what tomli-w writes)."""
    return np.asarray(x).tolist() if isinstance(x, np.ndarray) else x


def _spec_x0(a, form: str, src: dict):
    """The ``x0`` a spec holds for agent ``a``: the persistent part's state, or for a
    state-space agent with a stable part the state of the realization as given,
    ``T [x0_stable; x0_persistent]`` (the split of :meth:`Agent.from_state_space`; the
    persistent state alone was written, which the loader refused and which lost the
    stable part's state). ``SpecError`` for a stable part no spec form carries."""
    from ._stable import split_state_space

    stable = a.stable
    if stable is not None and form == "residues":
        raise SpecError(f"agent {quote(a.name)}: a stable linear part beside a persistent part "
                        "given by residues cannot be written in a spec (give the agent as "
                        "state space or transfer-function terms)")
    if stable is None or form != "state_space":
        if stable is not None and np.any(np.asarray(stable.x0) != 0):
            raise SpecError(f"agent {quote(a.name)}: the stable part's initial state cannot be "
                            "written with transfer-function terms (they start at rest)")
        return None if a.x0 is None else np.asarray(a.x0, dtype=float)
    zs = np.zeros(stable.order) if stable.x0 is None or np.size(stable.x0) == 0 \
        else np.asarray(stable.x0, dtype=float)
    zp = np.zeros(a.persistent.order) if a.x0 is None else np.asarray(a.x0, dtype=float)
    if a.x0 is None and not np.any(zs):
        return None
    A, B, C = (np.asarray(src[k], dtype=float) for k in ("A", "B", "C"))
    T, k = split_state_space(A, B, C, a.name)
    return T @ np.concatenate([zs, zp])


def _agent_doc(a) -> dict:
    src = a.persistent.source
    if not a.persistent.from_source:
        # changed since it was built (dataclasses.replace keeps the old source): its
        # realization as it is, not the stale data (a test's helper dumped the original
        # residues of a part whose residues it had changed, without a word)
        P = a.persistent
        if a.stable is not None:  # its state space is the sum's, which the part lost
            raise SpecError(f"agent {quote(a.name)}: its persistent part was changed after "
                            "it was built, beside a stable linear part: the agent cannot be "
                            "written as it is (build it again from its data)")
        src = {"form": "state_space", "A": P.A.tolist(), "B": P.B.tolist(),
               "C": P.C.tolist()}
    form = src.get("form", "state_space")
    pers: dict = {"form": form}
    if form == "state_space":
        pers.update({k: _plain(src[k]) for k in ("A", "B", "C")})
    elif form == "residues":
        pers["modes"] = [{"omega": float(md["omega"]), "residue": _residue_value(md["residue"])}
                         for md in src["modes"]]
    else:
        pers["terms"] = [{"num": _plain(t["num"]), "den": _plain(t["den"])} for t in src["terms"]]
    doc: dict = {"name": a.name}
    x0 = _spec_x0(a, form, src)
    if x0 is not None:
        doc["x0"] = x0.tolist()
    doc["persistent"] = pers
    if a.nonlinear is not None:
        doc["nonlinear"] = {"kind": a.nonlinear.kind,
                            **{k: float(v) for k, v in a.nonlinear.params().items()}}
    return doc


def _exact_edges(L) -> list | None:
    """``L``'s edges (:func:`phasesync._graph.laplacian_edges`) as ``[from, to, weight]``
    when loading them gives ``L`` bit for bit (its diagonal the row sums the loader
    computes, no positive off-diagonal entry), else ``None``: a network built in Python
    from a sparse ``L`` is then written as its edges, not as ``n^2`` numbers (10^8 at
    10^4 agents), and any other ``L`` as it is."""
    rows, cols, w = laplacian_edges(L)
    edges = [[int(j), int(i), float(a)] for i, j, a in zip(rows, cols, w, strict=True)]
    return edges if _gives(edges, L) else None


def _gives(edges: list, L) -> bool:
    """Loading ``edges`` gives ``L`` bit for bit."""
    try:
        back = laplacian_matrix(adjacency_from_edges([tuple(e) for e in edges],
                                                     n=L.shape[0]), sparse=True)
    except GraphError:  # an index past the agents (a network with fewer agents)
        return False
    return back.shape == L.shape and (sp.csr_matrix(L, dtype=float) != back).nnz == 0


def dumps_network(net: Network) -> str:
    """TOML text for ``net`` (written by ``tomli_w``); loading it gives the same network."""
    import tomli_w

    if not isinstance(net, Network):
        raise PhaseSyncError(f"dumps_network needs a Network; got {type(net).__name__}")

    head: dict = {"name": net.name}
    if net.dt is not None:
        head["dt"] = float(net.dt)
    if net.clusters is not None:
        head["clusters"] = [int(c) for c in net.clusters]
    g = net.meta.get("graph")
    given = None
    if g and "edges" in g:  # the edges as written (their order, zero weights), while they
        # still give L: a network derived by dataclasses.replace(net, L=...) carries the
        # old ones in its meta, and was written with the old graph
        given = [[int(e[0]), int(e[1]), *(float(w) for w in e[2:])] for e in g["edges"]]
        given = given if _gives(given, net.L) else None
    if given is not None:
        graph = {"edges": given}
    else:
        edges = _exact_edges(net.L)
        graph = {"edges": edges} if edges is not None else {"laplacian": net.laplacian().tolist()}
    doc = {"network": head, "graph": graph, "agents": [_agent_doc(a) for a in net.agents]}
    return _compact_arrays(tomli_w.dumps(doc))


#: An array of numbers as ``tomli_w`` writes it: one number per line.
_NUMBER_ARRAY = re.compile(r"\[\n((?:[ ]+[-+0-9.eE]+,\n)+)[ ]*\]")


def _compact_arrays(text: str) -> str:
    """Arrays of numbers on one line each (an edge, a matrix row), for a spec to read and
    edit by hand: ``tomli_w`` puts every number on its own line."""
    def one(m: re.Match) -> str:
        return "[" + ", ".join(x.strip().rstrip(",") for x in m.group(1).splitlines()) + "]"

    return _NUMBER_ARRAY.sub(one, text)


def dump_network(net: Network, path: str | os.PathLike) -> None:
    """Write ``net`` as a TOML spec to ``path``.

    Raises
    ------
    OutputError
        ``path`` cannot be written (the folder is missing or read-only ...).
    """
    if not is_path_name(path):
        raise OutputError(f"dump_network: path must be a file name (str or os.PathLike); got "
                          f"{path!r}")
    text = dumps_network(net)
    try:
        Path(path).write_text(text, encoding="utf-8")
    except OSError as exc:
        raise OutputError(f"{os.fspath(path)!s}: cannot write the spec "
                          f"({exc.strerror or exc})") from None
