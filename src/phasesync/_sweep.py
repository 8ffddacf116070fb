"""Sweeps over many generated networks on Dask: the diversity / interaction-quality trade-off.

A sweep file (TOML, see ``docs/sweep.md``) names generator families and parameter grids;
every combination of the grid and every seed is one *point*: a network built by the
seeded generators (:func:`phasesync.random_graph`, :func:`phasesync.random_agents`, the
same draws as :func:`phasesync.random_network`), analysed and designed for
(:func:`phasesync.design` without the aligner search). Each point records the essential
phase of every component (Sec. IV-C), the diversity of every mode and controller group
(Sec. IV-B), the margins ``pi/2 - div - phi_ess`` of Theorems 1 and 2, the design, its
certified gain and radius, and the simulated outcome. For points whose condition fails,
:func:`phasesync._tightness.search_controllers` looks for synchronizing controllers
beyond the theorem: a point is *conservative* when the condition fails and a controller
of the theorem's structure (one FIR per component) synchronizes anyway.

Execution (:func:`run_sweep`): a ``distributed.LocalCluster`` (one single-threaded
process per core) or an existing scheduler, the same code path; tasks are retried; each
finished point is written by the client as one Parquet file ``store/point-<key>.parquet``
(temporary name, then an atomic rename), ``key`` a hash of the point's parameters, so an
interrupted sweep resumes where it stopped and nothing finished is lost. Results depend
only on the parameters and the seed.
"""

from __future__ import annotations

import argparse
import contextlib
import difflib
import hashlib
import itertools
import json
import logging
import math
import os
import sys
import time
import tomllib
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._machine import available_memory
from ._outputs import MARKER, SWEEP_MARKER, check_sweep_dir
from ._schema import check_name
from .errors import PhaseSyncError, SpecError

__all__ = ["SweepSpec", "load_sweep", "loads_sweep", "run_point", "run_sweep", "read_store",
           "conservatism_table", "sweep_report", "add_parser", "MAX_POINTS", "WALL_COLUMNS"]

logger = logging.getLogger("phasesync")

#: Largest grid (combinations x seeds) accepted; a larger one is refused before any work.
#: The grid's points are held in memory before the first is run (about 1.1 KB each: 10^6
#: of them took 1.1 GB and 17 s before a worker started), so 10^5: about 110 MB, 2 s.
MAX_POINTS = 10**5
#: Bumped whenever :func:`run_point` changes what it computes (it is part of every key).
STORE_VERSION = 1
#: Columns that hold wall times: they differ between runs and are left out of comparisons.
WALL_COLUMNS = ("wall_s", "wall_design_s", "wall_search_s", "cpu_s")
MAX_SPEC_BYTES = 2**20

_FAMILIES = ("ring_chords", "erdos_renyi", "small_world", "tree")
_INT = {"n": (2, 500), "components": (1, 100), "m": (1, 4), "chords": (0, 20)}
_DEFAULTS = {"family": "ring_chords", "n": 8, "components": 2, "m": 2,
             "omegas": [0.0, math.pi / 4], "weights": [0.5, 2.0], "diversity": 0.3,
             "nonlinearity": "saturation", "gain": 0.01, "chords": 2}
_SECTIONS = {
    "sweep": {"name": "", "seeds": 1, "retries": 2},
    "network": _DEFAULTS,
    "design": {"simulate_steps": 300, "tol": 1e-6},
    "tightness": {"when": "failing", "structures": ["component", "agent"], "starts": 3,
                  "iterations": 40, "method": "slp"},
}


# -- the sweep file --------------------------------------------------------------------
@dataclass(frozen=True)
class SweepSpec:
    """A checked sweep file.

    Attributes
    ----------
    name : str
    source : str
        Where it came from (for messages).
    axes : dict
        ``network`` key -> tuple of values (one value: a fixed parameter).
    seeds : tuple of int
    retries : int
        Task retries on the cluster.
    design : dict
        ``simulate_steps``, ``tol``.
    tightness : dict
        ``when`` (``failing``, ``all``, ``never``), ``structures``, ``starts``,
        ``iterations``, ``method``.
    """

    name: str
    source: str
    axes: dict
    seeds: tuple
    retries: int
    design: dict
    tightness: dict

    @property
    def size(self) -> int:
        """Number of points (combinations x seeds)."""
        return math.prod(len(v) for v in self.axes.values()) * len(self.seeds)

    def points(self) -> list[dict]:
        """Every point with its ``key``, in grid order.

        The last axis varies fastest, seeds innermost.
        """
        names = list(self.axes)
        out = []
        for combo in itertools.product(*(self.axes[k] for k in names)):
            for seed in self.seeds:
                p = dict(zip(names, combo, strict=True))
                p["seed"] = int(seed)
                p["design"] = dict(self.design)
                p["tightness"] = dict(self.tightness)
                p["key"] = point_key(p)
                p["sweep"] = self.name
                out.append(p)
        return out


def point_key(point: dict) -> str:
    """Stable hash of a point's parameters, seed and settings (hex, 16 digits)."""
    body = {k: v for k, v in point.items() if k not in ("key", "sweep")}
    body["version"] = STORE_VERSION
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


class _Checker:
    """Schema checks with one-line messages naming the file and the dotted key."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, where: str, msg: str):
        raise SpecError(f"{self.source}: {where}: {msg}")

    def keys(self, tbl, allowed, where):
        if not isinstance(tbl, dict):
            self.fail(where, f"expected a table; got {type(tbl).__name__}")
        for k in tbl:
            if k not in allowed:
                near = difflib.get_close_matches(k, list(allowed), n=1)
                hint = f" (did you mean {near[0]!r}?)" if near else \
                    f" (known: {', '.join(sorted(allowed))})"
                self.fail(f"{where}.{k}" if where else k, f"unknown key{hint}")

    def integer(self, v, where, lo, hi):
        if isinstance(v, bool) or not isinstance(v, int):
            self.fail(where, f"expected an integer; got {_show(v)}")
        if not lo <= v <= hi:
            self.fail(where, f"expected an integer in [{lo}, {hi}]; got {_show(v)}")
        return int(v)

    def number(self, v, where, lo, hi, open_hi=False):
        if isinstance(v, bool) or not isinstance(v, int | float):
            self.fail(where, f"expected a number; got {_show(v)}")
        if isinstance(v, int) and abs(v) > 10**6:
            self.fail(where, f"expected a number in [{lo}, {hi}]; got {_show(v)}")
        x = float(v)
        if not (math.isfinite(x) and lo <= x and (x < hi if open_hi else x <= hi)):
            self.fail(where, f"expected a finite number in [{lo}, {hi}{')' if open_hi else ']'}"
                             f"; got {_show(v)}")
        return x

    def choice(self, v, where, options):
        if not isinstance(v, str) or v not in options:
            near = difflib.get_close_matches(str(v), list(options), n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            self.fail(where, f"expected one of {', '.join(options)}; got {_show(v)}{hint}")
        return v


def _show(v) -> str:
    """A value as the sweep file spells it (``true``, not ``True``), cut to 40 characters."""
    if isinstance(v, bool):
        return "true" if v else "false"
    s = repr(v)
    return s if len(s) <= 40 else s[:37] + "..."


def _axis(ck: _Checker, key: str, v, where: str) -> tuple:
    """Parse the values of one ``[network]`` key (forms: see ``docs/sweep.md``)."""
    from ._nonlinear import NONLINEARITIES

    if key in _INT:
        vals = v if isinstance(v, list) else [v]
        return tuple(ck.integer(x, f"{where}[{i}]" if isinstance(v, list) else where, *_INT[key])
                     for i, x in enumerate(vals))
    if key == "family":
        vals = v if isinstance(v, list) else [v]
        return tuple(ck.choice(x, where, _FAMILIES) for x in vals)
    if key == "nonlinearity":
        vals = v if isinstance(v, list) else [v]
        kinds = ("none", "mixed", *sorted(NONLINEARITIES))
        return tuple(ck.choice(x, where, kinds) for x in vals)
    if key in ("omegas", "weights"):
        nested = isinstance(v, list) and v and all(isinstance(x, list) for x in v)
        vals = v if nested else [v]
        out = []
        for i, vec in enumerate(vals):
            w = f"{where}[{i}]" if nested else where
            if not isinstance(vec, list) or not vec:
                ck.fail(w, f"expected a non-empty list of numbers; got {_show(vec)}")
            if key == "weights":
                if len(vec) != 2:
                    ck.fail(w, f"expected [low, high]; got {_show(vec)}")
                lo, hi = (ck.number(x, w, 1e-6, 1e6) for x in vec)
                if lo > hi:
                    ck.fail(w, f"expected low <= high; got {_show(vec)}")
                out.append((lo, hi))
            else:
                if len(vec) > 6:
                    ck.fail(w, f"at most 6 modes; got {len(vec)}")
                om = sorted(ck.number(x, w, 0.0, math.pi) for x in vec)
                if np.any(np.diff(om) < 1e-6):
                    ck.fail(w, f"modes must be distinct; got {_show(vec)}")
                out.append(tuple(om))
        return tuple(out)
    if key in ("diversity", "gain"):
        hi, open_hi = (math.pi / 2, True) if key == "diversity" else (10.0, False)
        if isinstance(v, dict):
            ck.keys(v, {"start", "stop", "num"}, where)
            if set(v) != {"start", "stop", "num"}:
                ck.fail(where, "a range needs start, stop and num")
            a = ck.number(v["start"], f"{where}.start", 0.0, hi, open_hi)
            b = ck.number(v["stop"], f"{where}.stop", 0.0, hi, open_hi)
            num = ck.integer(v["num"], f"{where}.num", 1, 10**4)
            return tuple(float(x) for x in np.linspace(a, b, num))
        vals = v if isinstance(v, list) else [v]
        out = []
        for i, x in enumerate(vals):
            w = f"{where}[{i}]" if isinstance(v, list) else where
            if key == "diversity" and isinstance(x, list):
                if not x:
                    ck.fail(w, "expected one diversity per mode; got []")
                out.append(tuple(ck.number(y, w, 0.0, hi, open_hi) for y in x))
            else:
                out.append(ck.number(x, w, 0.0, hi, open_hi))
        return tuple(out)
    raise AssertionError(key)  # pragma: no cover - keys are checked first


def loads_sweep(text: str, source: str = "<string>") -> SweepSpec:
    """Parse and check a sweep file's text (see :func:`load_sweep`)."""
    ck = _Checker(source)
    try:
        doc = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, RecursionError, ValueError) as exc:
        raise SpecError(f"{source}: not valid TOML: {str(exc).splitlines()[0]}") from None
    ck.keys(doc, _SECTIONS, "")
    for sec in doc:
        ck.keys(doc[sec], _SECTIONS[sec], sec)
    sw = doc.get("sweep", {})
    name = sw.get("name", Path(source).stem)
    try:  # the spec's rules for names: not blank, nothing invisible, at most MAX_NAME
        check_name(name, "sweep.name")
    except SpecError as exc:
        raise SpecError(f"{source}: {exc}") from None
    seeds_v = sw.get("seeds", 1)
    if isinstance(seeds_v, list):
        if not seeds_v:
            ck.fail("sweep.seeds", "expected a count or a non-empty list of seeds")
        seeds = tuple(ck.integer(s, f"sweep.seeds[{i}]", 0, 2**63 - 1)
                      for i, s in enumerate(seeds_v))
        if len(set(seeds)) != len(seeds):
            ck.fail("sweep.seeds", "seeds must be distinct")
    else:
        seeds = tuple(range(ck.integer(seeds_v, "sweep.seeds", 1, MAX_POINTS)))
    retries = ck.integer(sw.get("retries", 2), "sweep.retries", 0, 100)
    net = {**_DEFAULTS, **doc.get("network", {})}
    axes = {k: _axis(ck, k, net[k], f"network.{k}") for k in _DEFAULTS}
    for k, vals in axes.items():
        if not vals:
            ck.fail(f"network.{k}", "an axis needs at least one value")
    size = math.prod(len(v) for v in axes.values()) * len(seeds)
    if size > MAX_POINTS:
        raise SpecError(f"{source}: the grid has {size} points (combinations x seeds); the "
                        f"limit is {MAX_POINTS}: split the sweep")
    _check_combinations(ck, axes)
    des = doc.get("design", {})
    design = {"simulate_steps": ck.integer(des.get("simulate_steps", 300),
                                           "design.simulate_steps", 1, 10**5),
              "tol": ck.number(des.get("tol", 1e-6), "design.tol", 1e-12, 1e-1)}
    ti = doc.get("tightness", {})
    structures = ti.get("structures", ["component", "agent"])
    if not isinstance(structures, list) or not structures:
        ck.fail("tightness.structures", f"expected a non-empty list; got {_show(structures)}")
    tight = {"when": ck.choice(ti.get("when", "failing"), "tightness.when",
                               ("failing", "all", "never")),
             "structures": sorted({ck.choice(s, "tightness.structures", ("component", "agent"))
                                   for s in structures}),
             "starts": ck.integer(ti.get("starts", 3), "tightness.starts", 1, 50),
             "iterations": ck.integer(ti.get("iterations", 40), "tightness.iterations", 0, 10**5),
             "method": ck.choice(ti.get("method", "slp"), "tightness.method",
                                 ("slp", "nelder-mead"))}
    return SweepSpec(name, source, axes, seeds, retries, design, tight)


def _check_combinations(ck: _Checker, axes: dict) -> None:
    """Constraints between axes, checked on every combination before any work."""
    from ._nonlinear import make_nonlinearity

    if "tree" in axes["family"] and len(axes["components"]) > 1:
        ck.fail("network.components", f"{len(axes['components'])} values with the family "
                                      "'tree', whose every agent is its own component: the "
                                      "grid would run each tree that many times alike (give "
                                      "one value, or sweep the tree apart)")
    for fam, n, c in itertools.product(axes["family"], axes["n"], axes["components"]):
        if fam != "tree" and c > n:
            ck.fail("network.components", f"{c} components exceed n = {n} agents (every "
                                          "combination of the grid is run)")
    for om, div in itertools.product(axes["omegas"], axes["diversity"]):
        if isinstance(div, tuple) and len(div) != len(om):
            ck.fail("network.diversity", f"{len(div)} per-mode values for {len(om)} modes "
                                         f"{list(om)}")
    for kind, g in itertools.product(axes["nonlinearity"], axes["gain"]):
        if kind in ("none", "mixed") or g == 0:
            continue
        try:
            make_nonlinearity(kind, gain=g)
        except PhaseSyncError as exc:
            ck.fail("network.gain", f"{kind} with gain {g}: {exc}")


def load_sweep(path) -> SweepSpec:
    """Read and check a sweep file (strict schema; see ``docs/sweep.md``).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    SweepSpec

    Raises
    ------
    SpecError
        One line naming the file and the key: unknown keys (with a did-you-mean), wrong
        types, values out of range, inconsistent axes, or a grid of more than
        :data:`MAX_POINTS` points (refused before any work).
    """
    p = Path(path)
    try:
        if p.stat().st_size > MAX_SPEC_BYTES:
            raise SpecError(f"{p}: larger than {MAX_SPEC_BYTES} bytes; not a sweep file")
        text = p.read_bytes().decode("utf-8")
    except UnicodeDecodeError:
        raise SpecError(f"{p}: not UTF-8 text") from None
    except OSError as exc:
        raise SpecError(f"{p}: cannot read: {exc.strerror or exc}") from None
    return loads_sweep(text.removeprefix("\ufeff"), str(p))  # a byte-order mark is no TOML


# -- one point -------------------------------------------------------------------------
def make_network(point: dict):
    """Build the network of a point.

    :func:`phasesync.random_graph` then :func:`phasesync.random_agents`, both drawing
    from ``default_rng(seed)``: the same draws as :func:`phasesync.random_network`.
    """
    from ._generate import random_agents, random_graph
    from ._graph import adjacency_from_edges, laplacian_matrix
    from ._network import Network

    rng = np.random.default_rng(point["seed"])
    n = point["n"]
    tree = point["family"] == "tree"  # every agent its own component
    edges = random_graph(n, point["family"], None if tree else point["components"], rng,
                         tuple(point["weights"]), point["chords"])
    kind, gain = point["nonlinearity"], point["gain"]
    nl = None if (kind == "none" or gain == 0) else (kind, gain)
    div = list(point["diversity"]) if isinstance(point["diversity"], list | tuple) \
        else point["diversity"]
    agents = random_agents(n, point["m"], point["omegas"], div, rng, nonlinear=nl)
    L = laplacian_matrix(adjacency_from_edges(edges, n=n))
    return Network(agents, L, name=f"sweep-{point['key']}")


def _terms(cond) -> list[dict]:
    return [{"omega": it.omega, "group": it.group,
             "agents": list(map(int, cond.groups[it.group].agents)),
             "div": float(it.diversity.value), "div_lower": float(it.diversity.lower),
             "phi_ess": float(it.phi_ess), "margin": float(it.margin), "exempt": it.exempt}
            for it in cond.items]


def _min_margin(terms) -> float:
    live = [t["margin"] for t in terms if not t["exempt"]]
    return float(min(live)) if live else float(math.pi / 2)


def _category(row: dict) -> str:
    if row["error"]:
        return "error"
    if row["holds_component"]:
        return {"certified": "certified", "not certified": "not certified"}.get(
            row["outcome"], "design failed")
    if row["search_component_sync"]:
        return "conservative"
    if row["search_agent_sync"]:
        return "agent-specific only"
    return "not searched" if row["searched"] == "" else "none found"


def run_point(point: dict) -> dict:
    """Analyse, design and (when the condition fails) search one point; a flat row.

    The design is :func:`phasesync.design` with ``search=False`` (one balanced
    candidate, coarse gain search) and ``throw=False``; the tightness search is
    :func:`phasesync._tightness.search_controllers`. Errors of the library are recorded in
    the ``error`` column (they are deterministic: retrying cannot help), as are
    linear-algebra failures (``LinAlgError``); anything else propagates, so the cluster
    retries it.

    Notes
    -----
    The condition is Theorem 1's (component-wise) ``div(N_l, P_j) + phi_ess(L_jj) <
    pi/2`` for every mode ``l`` and component ``j``; ``margin_uniform`` is Theorem 2's.
    ``worst_div`` / ``worst_phi`` are the term with the smallest component-wise margin:
    the coordinates of the point on the trade-off map.
    """
    from ._design import design, without_usefulness_log
    from ._threads import blas_single_thread
    from ._tightness import search_controllers

    t0, c0 = time.perf_counter(), time.process_time()
    row = {"key": point["key"], "sweep": point.get("sweep", ""), "family": point["family"],
           "n": int(point["n"]), "components": int(point["components"]), "m": int(point["m"]),
           "omegas": json.dumps(list(point["omegas"])),
           "weights_low": float(point["weights"][0]), "weights_high": float(point["weights"][1]),
           "diversity": json.dumps(point["diversity"]), "nonlinearity": point["nonlinearity"],
           "gain": float(point["gain"]), "chords": int(point["chords"]),
           "seed": int(point["seed"]),
           "n_components": 0, "phi_ess": "[]", "phi_ess_max": math.nan, "conditions": "{}",
           "margin_uniform": math.nan, "margin_component": math.nan,
           "holds_uniform": False, "holds_component": False, "holds_4c": "n/a",
           "worst_div": math.nan, "worst_phi": math.nan, "architecture": "",
           "eps": math.nan, "radius": math.nan, "settling": math.nan, "outcome": "",
           "verified_linear": False, "certified_nonlinear": "", "simulated_sync": False,
           "sim_disagreement": math.nan, "searched": "",
           "search_component_radius": math.nan, "search_component_start": math.nan,
           "search_component_sync": False, "search_agent_radius": math.nan,
           "search_agent_start": math.nan, "search_agent_sync": False,
           "search_evaluations": 0, "conservative": False, "category": "", "message": "",
           "error": "", "wall_s": 0.0, "wall_design_s": 0.0, "wall_search_s": 0.0,
           "cpu_s": 0.0}
    try:
        with blas_single_thread(), without_usefulness_log():  # the row records the outcome
            net = make_network(point)
            d = design(net, search=False, throw=False, seed=int(point["seed"]),
                       simulate_steps=point["design"]["simulate_steps"],
                       tol=point["design"]["tol"])
            row["wall_design_s"] = time.perf_counter() - t0
            _design_columns(row, d)
            ti = point["tightness"]
            if ti["when"] == "all" or (ti["when"] == "failing" and not row["holds_component"]):
                t1 = time.perf_counter()
                _search_columns(row, net, d, ti, search_controllers)
                row["wall_search_s"] = time.perf_counter() - t1
    except (PhaseSyncError, np.linalg.LinAlgError) as exc:
        row["error"] = f"{type(exc).__name__}: {exc}"[:500]
    row["conservative"] = bool(not row["error"] and not row["holds_component"]
                               and row["search_component_sync"])
    row["category"] = _category(row)
    row["wall_s"] = time.perf_counter() - t0
    row["cpu_s"] = time.process_time() - c0
    return row


def _holds_4c(conditions) -> str:
    """``yes``/``no`` for Theorem 3's condition, ``n/a`` where the design did not evaluate
    it (no clusters): ``False`` there read as a condition that fails."""
    four = [c.holds for c in conditions if c.architecture == "4c"]
    return "n/a" if not four else ("yes" if any(four) else "no")


def _design_columns(row: dict, d) -> None:
    phis = [float(x) for x in d.analysis.essential_phases]
    conds = {c.architecture: _terms(c) for c in d.conditions.all}
    comp = conds.get("component", [])
    live = [t for t in comp if not t["exempt"]]
    worst = min(live, key=lambda t: t["margin"]) if live else None
    row.update(n_components=len(phis), phi_ess=json.dumps(phis), phi_ess_max=max(phis),
               conditions=json.dumps(conds, sort_keys=True),
               margin_uniform=_min_margin(conds.get("uniform", [])),
               margin_component=_min_margin(comp),
               holds_uniform=any(c.holds for c in d.conditions.all
                                 if c.architecture == "uniform"),
               # Theorem 1 (uniform => component-wise: smaller groups, smaller phi_ess)
               holds_component=any(c.holds for c in d.conditions.all
                                   if c.architecture in ("uniform", "component")),
               holds_4c=_holds_4c(d.conditions.all),
               worst_div=worst["div"] if worst else 0.0,
               worst_phi=worst["phi_ess"] if worst else 0.0,
               architecture=d.architecture or "", outcome=d.outcome.label,
               message=d.message.splitlines()[0][:300])
    if d.certificate is not None:
        nl = d.certified_nonlinear
        row.update(eps=float(d.eps), radius=float(d.radius), settling=float(d.settling),
                   verified_linear=bool(d.verified_linear),
                   certified_nonlinear={True: "yes", False: "no", None: "n/a"}[nl])
    if d.simulation is not None:
        dis = np.asarray(d.simulation.disagreement, dtype=float)
        top = float(dis.max()) if dis.size else 0.0
        row.update(simulated_sync=bool(d.simulation.synchronized),
                   sim_disagreement=float(dis[-1] / top) if top > 0 else 0.0)


def _search_columns(row: dict, net, d, ti: dict, search) -> None:
    from ._loop import agent_side

    comp = next(c for c in d.conditions.all if c.architecture == "component")
    aligners = {(it.group, it.omega): it.diversity.K for it in comp.items
                if it.diversity.K is not None}
    side = agent_side(net, d.analysis.form.components)
    kw = {"starts": ti["starts"], "iterations": ti["iterations"], "method": ti["method"],
          "seed": int(row["seed"]), "side": side}
    # the component search always runs: it is the agent search's warm start
    comp_res = search(net, "component", aligners=aligners, **kw)
    evals = comp_res.evaluations
    if "component" in ti["structures"]:
        row.update(search_component_radius=comp_res.radius,
                   search_component_start=comp_res.start_radius,
                   search_component_sync=comp_res.synchronizes)
    if "agent" in ti["structures"]:
        warm = comp_res if np.isfinite(comp_res.radius) else None
        res = search(net, "agent", warm=warm, **kw)
        evals += res.evaluations
        row.update(search_agent_radius=res.radius, search_agent_start=res.start_radius,
                   search_agent_sync=res.synchronizes)
    row["searched"] = ",".join(ti["structures"])
    row["search_evaluations"] = int(evals)


# -- the store ---------------------------------------------------------------------------
def _store(out) -> Path:
    return Path(out) / "store"


def _intact(path: Path) -> bool:
    """``path`` begins and ends with Parquet's magic bytes (a truncated or emptied point
    file does not)."""
    try:
        size = path.stat().st_size
        if size < 12:
            return False
        with open(path, "rb") as fh:
            head = fh.read(4)
            fh.seek(size - 4)
            return head == b"PAR1" and fh.read(4) == b"PAR1"
    except OSError:
        return False


def _scan_store(out) -> tuple[set[str], list[Path]]:
    """Keys of the intact point files of ``out``'s store, and the damaged files."""
    st = _store(out)
    if not st.is_dir():
        return set(), []
    keys, damaged = set(), []
    for p in sorted(st.glob("point-*.parquet")):
        if _intact(p):
            keys.add(p.name[len("point-"):-len(".parquet")])
        else:
            damaged.append(p)
    return keys, damaged


def finished_keys(out) -> set[str]:
    """Keys of the points already in the store of ``out`` (a damaged point file is not
    finished: a resumed sweep computes its point again, and says so)."""
    return _scan_store(out)[0]


def write_point(out, row: dict) -> Path:
    """Write one row as ``store/point-<key>.parquet`` (temporary file, atomic rename)."""
    import pandas as pd

    st = _store(out)
    st.mkdir(parents=True, exist_ok=True)
    final = st / f"point-{row['key']}.parquet"
    tmp = st / f".tmp-{row['key']}-{os.getpid()}.parquet"
    pd.DataFrame([row]).to_parquet(tmp, index=False)
    os.replace(tmp, final)
    return final


def read_store(out, keys=None):
    """Read every finished point of ``out`` into one ``pandas.DataFrame``.

    Sorted by key; in the order of ``keys`` when given, skipping the missing ones.
    """
    import pandas as pd

    files = sorted(_store(out).glob("point-*.parquet"))
    if not files:
        return pd.DataFrame()
    df = pd.concat([_read_point(f) for f in files], ignore_index=True)
    if keys is None:
        return df.sort_values("key", kind="stable").reset_index(drop=True)
    pos = {k: i for i, k in enumerate(keys)}
    df = df[df["key"].isin(pos)]
    return df.iloc[np.argsort(df["key"].map(pos).to_numpy(), kind="stable")].reset_index(
        drop=True)


def _read_point(path: Path):
    """One point file as a ``DataFrame``; a damaged one is named (the sweep, run again,
    computes its point anew)."""
    import pandas as pd

    try:
        if not _intact(path):
            raise ValueError("not a whole Parquet file")
        return pd.read_parquet(path)
    except Exception as exc:  # noqa: BLE001 - pyarrow's errors: one line, the file named
        why = " ".join(str(exc).split()) or type(exc).__name__
        raise PhaseSyncError(f"{path}: a damaged point of the sweep's store ({why[:200]}): "
                             "run the sweep again to compute it anew") from None


# -- the cluster -------------------------------------------------------------------------
@contextlib.contextmanager
def _client(scheduler, workers):
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="30s")
        except (ValueError, TypeError, OSError) as exc:  # a bad or unreachable address
            why = " ".join(str(exc).split()) or type(exc).__name__
            raise PhaseSyncError(f"--scheduler {scheduler!r}: cannot connect ({why})"
                                 ) from None
        with _quiet_on_interrupt():  # (its handler outlives the close: see below)
            try:
                yield client
            finally:
                client.close()
        return
    from ._threads import usable_cores

    n = int(workers) if workers is not None else usable_cores()
    one = {k: "1" for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
    with _interrupts_ignored(), warnings.catch_warnings():
        # the cluster's processes inherit the ignored SIGINT, this one not; the workers'
        # warnings left out too (two "Async instruction ... cancelled" lines as the
        # cluster closes on an interrupt; the sweep reports lost points itself), and
        # another cluster's port 8787 moving this one's HTTP server elsewhere (a four-line
        # UserWarning that tells a sweep's user nothing)
        warnings.filterwarnings("ignore", message="Port .* is already in use")
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=None, env=one, silence_logs=logging.ERROR)
    # the interrupt handler set first and restored last: a second Ctrl-C during the
    # cluster's close is ignored (restored before, it interrupted the close, which then
    # waited out its timeouts: 10.6 s instead of 1.2 s)
    with _quiet_on_interrupt(), cluster, Client(cluster) as client:
        yield client


@contextlib.contextmanager
def _quiet_on_interrupt():
    """After a Ctrl-C, the client's comms close under its pending gathers, and asyncio
    logged "Task exception was never retrieved" with a 30-line ``CommClosedError``
    traceback, now and then, after the one "interrupted" line (seen in CI): on an
    interrupt the loggers of asyncio and distributed keep only critical records from
    there on (the sweep says itself what was lost, and a rerun resumes it). They are
    quieted by the SIGINT handler itself, before the interrupt unwinds: quieted where the
    interrupt reached this context, the traceback was still printed before the
    "interrupted" line now and then (the client's loop thread logs while the main thread
    unwinds; seen in CI)."""
    import signal
    import threading

    def quiet() -> None:
        for name in ("asyncio", "distributed", "tornado"):
            logging.getLogger(name).setLevel(logging.CRITICAL)

    def on_sigint(signum, frame):
        quiet()
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # the shutdown is under way
        raise KeyboardInterrupt

    main = threading.current_thread() is threading.main_thread()
    previous = signal.getsignal(signal.SIGINT) if main else None
    ours = previous is signal.default_int_handler  # an ignored SIGINT stays ignored
    if ours:
        signal.signal(signal.SIGINT, on_sigint)
    try:
        yield
    except KeyboardInterrupt:
        quiet()
        raise
    finally:
        if ours:
            signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def _interrupts_ignored():
    """SIGINT ignored while inside (on the main thread; elsewhere nothing changes), for
    starting the local cluster's processes, which inherit it: a Ctrl-C at the terminal
    reaches the whole process group, and every nanny and worker printed its own traceback
    (about 50 lines before "phasesync: interrupted"). They end when the cluster closes."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def _execute(client, todo: list[dict], out, retries: int, progress: bool) -> list:
    """Submit the points (a window at a time), write each result as it finishes; a
    point whose task comes back without its row is submitted once more (a new task key),
    lost again it is returned in the failures ``(key, error)``."""
    import uuid

    from distributed import as_completed
    from tqdm.auto import tqdm

    n_workers = max(1, len(client.scheduler_info().get("workers", {})))
    window = max(16, 4 * n_workers)
    pending = iter(todo)
    run = uuid.uuid4().hex[:8]  # task keys unique to this run: a shared scheduler may still
    # hold the tasks of an earlier run of the same points

    point_of: dict = {}  # task key -> its point
    resubmitted: set = set()

    def submit(p, again: bool = False):
        f = client.submit(run_point, p, key=f"phasesync-sweep-{p['key']}-{run}"
                          + ("-again" if again else ""), retries=retries, pure=False)
        point_of[f.key] = p
        return f

    # results travel with the completion (no later fetch from a worker that may be gone)
    ac = as_completed([submit(p) for p in itertools.islice(pending, window)],
                      with_results=True, raise_errors=False)
    failed = []
    with tqdm(total=len(todo), disable=not progress, unit="net", desc="sweep",
              file=sys.stderr) as bar:
        for fut, row in ac:
            if fut.status != "finished" or not isinstance(row, dict):
                key = point_of[fut.key]["key"]
                if key not in resubmitted:
                    # lost with its worker (killed, its connection closed while it sent
                    # the result): once more under a new task key, then it counts as
                    # failed (a rerun of the sweep resumes it)
                    resubmitted.add(key)
                    ac.add(submit(point_of[fut.key], again=True))
                    fut.release()
                    continue
                failed.append((key, f"{type(row).__name__}: {row}"[:300]))
            else:
                write_point(out, row)
            fut.release()
            bar.update()
            nxt = next(pending, None)
            if nxt is not None:
                ac.add(submit(nxt))
    return failed


#: Local workers allowed per usable core (each is a process; the points are CPU-bound).
WORKERS_PER_CORE = 4
#: Memory set aside per local worker when sizing the cluster (a worker's resident size
#: while it designs a network of tens of agents: 150-250 MB).
WORKER_MEMORY = 256 * 2**20


def check_cluster(scheduler, workers) -> None:
    """Refuse ``workers`` below 1, given with a ``scheduler``, or more than the machine
    holds (:data:`WORKERS_PER_CORE` per usable core, :data:`WORKER_MEMORY` each in the
    available memory), before any work: 100000 workers grew the client by 14 MB/s with
    no worker started."""
    if scheduler is not None and workers is not None:
        raise PhaseSyncError("--workers sizes the local cluster; with --scheduler the "
                             "cluster's own workers are used")
    if workers is not None and (isinstance(workers, bool) or not isinstance(
            workers, (int, np.integer)) or workers < 1):
        raise PhaseSyncError(f"--workers (workers of the local cluster) must be an integer "
                             f">= 1; got {workers!r}")
    if workers is None:
        return
    from ._threads import usable_cores

    cores = usable_cores()
    if workers > WORKERS_PER_CORE * cores:
        raise PhaseSyncError(f"--workers {workers} is more than {WORKERS_PER_CORE} per core "
                             f"(this machine: {cores} usable cores, at most "
                             f"{WORKERS_PER_CORE * cores} workers; each is a process)")
    avail = available_memory()
    if workers * WORKER_MEMORY > avail:
        need = workers * WORKER_MEMORY / 2**30
        raise PhaseSyncError(f"--workers {workers} needs about {need:.1f} GiB "
                             f"({WORKER_MEMORY // 2**20} MiB a worker); "
                             f"{avail / 2**30:.1f} GiB are available")


def _mark(out: Path, name: str) -> None:
    """Create the sweep's folder, its marker (:data:`SWEEP_MARKER`, with the sweep's name)
    and store."""
    _store(out).mkdir(parents=True, exist_ok=True)
    (out / SWEEP_MARKER).write_text("a phasesync sweep: its store grows run after run; "
                                    f"phasesync design does not write here\nsweep: {name}\n",
                                    encoding="utf-8")


def run_sweep(spec, out, scheduler: str | None = None, workers: int | None = None,
              progress: bool = True):
    """Run (or resume) a sweep; return its finished points.

    Parameters
    ----------
    spec : SweepSpec or path
    out : path
        Output folder; the store is ``out/store``.
    scheduler : str, optional
        Address of a running ``distributed`` scheduler (``tcp://host:8786``); default a
        ``LocalCluster`` of single-threaded worker processes.
    workers : int, optional
        Workers of the local cluster (default: every core).
    progress : bool
        A progress bar on stderr.

    Returns
    -------
    pandas.DataFrame
        One row per point of the sweep (grid order) found in the store. ``attrs``:
        ``computed`` (points run now), ``skipped`` (already finished), ``failed``
        (``(key, error)`` of tasks lost after their retries: they are not in the store,
        so a rerun resumes them), ``damaged`` (point files that were not whole Parquet
        files: their points were computed again).

    Notes
    -----
    Each point records the terms of the conditions of Theorems 1 and 2
    (``div + phi_ess < pi/2``) and the design; see :func:`run_point`.
    """
    inputs = () if isinstance(spec, SweepSpec) else (spec,)
    if not isinstance(spec, SweepSpec):
        spec = load_sweep(spec)
    out = check_sweep_dir(out, inputs, spec.name)
    check_cluster(scheduler, workers)
    points = spec.points()
    done, damaged = _scan_store(out)
    for path in damaged:
        logger.warning("sweep: %s is damaged (not a whole Parquet file): its point is "
                       "computed again", path)
    todo = [p for p in points if p["key"] not in done]
    failed = []
    if todo:
        with _client(scheduler, workers) as client:
            _mark(out, spec.name)
            failed = _execute(client, todo, out, spec.retries, progress)
    else:
        _mark(out, spec.name)
    df = read_store(out, [p["key"] for p in points])
    df.attrs.update(computed=len(todo) - len(failed), skipped=len(points) - len(todo),
                    failed=failed, damaged=[str(p) for p in damaged])
    return df


# -- report ------------------------------------------------------------------------------
_BINS = (0.0, -0.05, -0.15, -0.3, -0.6, -np.inf)


def conservatism_table(df):
    """Tabulate the failing points by condition margin.

    How often, and by how much, the condition of Theorem 1 (``div + phi_ess < pi/2``) is
    conservative.

    Returns
    -------
    pandas.DataFrame
        Per margin bin (and ``all``): failing points, searched, conservative (a
        component-wise FIR synchronizes), its fraction, agent-specific controllers that
        synchronize, median best radii.
    """
    import pandas as pd

    fail = df[(df["error"] == "") & ~df["holds_component"]]
    rows = []
    bins = list(zip(_BINS[1:], _BINS[:-1], strict=True)) + [(-np.inf, 0.0)]
    for k, (lo, hi) in enumerate(bins):
        sel = fail[(fail["margin_component"] > lo) & (fail["margin_component"] <= hi)]
        if k == len(bins) - 1:
            sel, label = fail, "all"
        else:
            label = f"({lo:g}, {hi:g}]"
        searched = sel[sel["searched"].str.contains("component")]
        cons = int(searched["search_component_sync"].sum())
        rows.append({"margin": label, "failing": len(sel), "searched": len(searched),
                     "conservative": cons,
                     "fraction": cons / len(searched) if len(searched) else math.nan,
                     "agent-specific": int(sel["search_agent_sync"].sum()),
                     "median r (component)": float(searched["search_component_radius"]
                                                   .median()) if len(searched) else math.nan,
                     "median r (agent)": float(sel["search_agent_radius"].median())
                     if len(sel) else math.nan})
    return pd.DataFrame(rows)


_COLOURS = {"certified": "tab:green", "not certified": "tab:olive",
            "design failed": "tab:red", "conservative": "tab:orange",
            "agent-specific only": "tab:purple", "none found": "black",
            "not searched": "tab:gray", "error": "tab:pink"}


def _plain(s: str) -> str:
    """Text matplotlib shows as written (no mathtext)."""
    return s.replace("$", r"\$")


def plot_tradeoff(df, ax=None):
    """Draw diversity against essential phase, one point per network (its worst term).

    Coloured by outcome, with the line ``div + phi_ess = pi/2`` of Theorem 1; failing
    conservative points (a synchronizing controller found anyway) are ringed and the
    region the condition excludes is shaded.
    """
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(7, 5.5))
    ok = df[df["error"] == ""]
    x = np.linspace(0, np.pi / 2, 50)
    ax.fill_between(x, np.pi / 2 - x, np.pi / 2, color="0.92", zorder=0,
                    label="condition fails (div + phi_ess >= pi/2)")
    ax.plot(x, np.pi / 2 - x, "k--", lw=1, label="div + phi_ess = pi/2")
    for cat, colour in _COLOURS.items():
        sel = ok[ok["category"] == cat]
        if len(sel):
            ax.scatter(sel["worst_phi"], sel["worst_div"], s=14, color=colour,
                       label=f"{cat} ({len(sel)})", zorder=2)
    cons = ok[ok["conservative"]]
    if len(cons):
        # the points only: a band up to the largest conservative div + phi_ess was
        # hatched across every phi_ess, where no network was sampled and where networks
        # that only an agent-specific controller synchronizes sat inside it
        top = float(min((cons["worst_phi"] + cons["worst_div"]).max(), np.pi))
        ax.scatter(cons["worst_phi"], cons["worst_div"], s=60, facecolors="none",
                   edgecolors="tab:orange", lw=1, zorder=3,
                   label="conservative: fails, yet a component FIR synchronizes (up to "
                         f"div + phi_ess = {top:.2f})")
    ax.set_xlim(0, np.pi / 2)
    ax.set_ylim(0, np.pi / 2)
    ax.set_xlabel("essential phase phi_ess of the worst term (rad)")
    ax.set_ylabel("diversity div of the worst term (rad)")
    name = str(df["sweep"].iloc[0]) if len(df) else ""
    ax.set_title(_plain(f"{name}: {len(df)} networks"), fontsize=10)
    ax.legend(fontsize=7, loc="upper right")
    return ax


def plot_conservatism(df, ax=None):
    """Condition margin against the best radius found (``r < 1``: synchronizes)."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(7, 4.5))
    fail = df[(df["error"] == "") & ~df["holds_component"]]
    for col, colour, label in (("search_component_radius", "tab:orange", "component FIR"),
                               ("search_agent_radius", "tab:purple", "agent-specific FIR")):
        sel = fail[np.isfinite(fail[col])]
        if len(sel):
            ax.scatter(sel["margin_component"], sel[col], s=12, color=colour, label=label)
    ax.axhline(1.0, color="k", ls="--", lw=1, label="r = 1")
    ax.set_xlabel("condition margin pi/2 - div - phi_ess (rad, Theorem 1)")
    ax.set_ylabel("best spectral radius found")
    ax.set_title("failing networks: margin vs best radius", fontsize=10)
    ax.legend(fontsize=7)
    return ax


def _markdown(table) -> str:
    cols = list(table.columns)

    def fmt(v):
        if isinstance(v, float):
            return "" if math.isnan(v) else f"{v:.4g}"
        return str(v)

    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(fmt(v) for v in r) + " |" for r in table.itertuples(index=False)]
    return "\n".join(lines)


def sweep_report(out, keys=None) -> dict:
    """Draw the figures and write ``sweep_report.md`` from the store of ``out`` (the
    points ``keys`` only, when given: a sweep re-run into its folder with fewer settings
    counted the earlier points too).

    Returns
    -------
    dict
        ``{"tradeoff": path, "conservatism": path, "report": path}``.

    Raises
    ------
    PhaseSyncError
        The store is empty or missing.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    df = read_store(out, keys)
    if df.empty:
        raise PhaseSyncError(f"{_store(out)}: no finished points (run the sweep first)")
    paths = {"tradeoff": out / "tradeoff.png", "conservatism": out / "conservatism.png",
             "report": out / "sweep_report.md"}
    for key, draw in (("tradeoff", plot_tradeoff), ("conservatism", plot_conservatism)):
        ax = draw(df)
        ax.figure.tight_layout()
        ax.figure.savefig(paths[key], dpi=120)
        plt.close(ax.figure)
    ok = df[df["error"] == ""]
    counts = df["category"].value_counts().to_dict()
    fail = ok[~ok["holds_component"]]
    table = conservatism_table(df)
    allrow = table.iloc[-1]
    certified_by = ok[ok["outcome"] == "certified"]["architecture"].value_counts().to_dict()
    lines = [f"# Sweep report: {df['sweep'].iloc[0]}", "",
             f"{len(df)} networks; the condition of Theorem 1 (div + phi_ess < pi/2 for every "
             f"mode and component) holds for {int(ok['holds_component'].sum())}, fails for "
             f"{len(fail)}; errors: {int((df['error'] != '').sum())}.", "",
             "Outcomes with respect to Theorem 1's component-wise condition (`certified`: it "
             "holds and the design is certified; the other categories are networks that fail "
             "it, by what the direct search found): " + ", ".join(
                 f"{k} {v}" for k, v in sorted(counts.items())) + ".", "",
             "Designs by architecture (`auto`: 4C with automatic clusters when Theorems 1 and 2 "
             "fail): " + ", ".join(
                 f"{k or 'none'} {v} ({certified_by.get(k, 0)} certified)"
                 for k, v in sorted(ok["architecture"].value_counts().items())) + ".", "",
             _simulated_line(ok), "",
             f"Conservatism: of {int(allrow['searched'])} failing networks searched, "
             f"{int(allrow['conservative'])} synchronize with one FIR per component anyway "
             f"(fraction {allrow['fraction']:.3g}); {int(allrow['agent-specific'])} with "
             "agent-specific FIRs.", "",
             "## Conservatism by condition margin", "", _markdown(table), "",
             "Margin: pi/2 - div - phi_ess of the worst term (certified diversity upper end). "
             "r: best spectral radius of the disagreement dynamics found by the direct search "
             "(r < 1 synchronizes the linear network).", "",
             "![trade-off](tradeoff.png)", "", "![conservatism](conservatism.png)", ""]
    paths["report"].write_text("\n".join(lines))
    return paths


def _simulated_line(ok) -> str:
    """How many certified designs the nonlinear simulation saw synchronize within its
    length (``design.simulate_steps``): shorter than a design's settling, it cannot."""
    cert = ok[ok["outcome"] == "certified"]
    synced = int(cert["simulated_sync"].sum()) if len(cert) else 0
    line = (f"Simulation: {synced} of {len(cert)} certified designs synchronized within the "
            "simulated steps (`design.simulate_steps`)")
    rest = cert[~cert["simulated_sync"].astype(bool)]
    if len(rest):
        line += (f"; the other {len(rest)} settle in {float(rest['settling'].median()):.0f} "
                 "steps (median, from their certified radius): a simulation shorter than "
                 "that cannot show it, and their certificates are unaffected")
    return line + "."


# -- command line ------------------------------------------------------------------------
def require_sweep_packages() -> None:
    """Refuse, with the install command, when the optional sweep packages are missing."""
    import importlib.util

    missing = [name for name in ("distributed", "pandas", "pyarrow")
               if importlib.util.find_spec(name) is None]
    if missing:
        raise PhaseSyncError(f"phasesync sweep needs the optional packages {', '.join(missing)}:"
                             " install them with  python -m pip install \"phasesync[sweep]\""
                             "  (from a checkout: python -m pip install \".[sweep]\")")


def _cmd_sweep(args) -> int:
    if (args.spec is None) == (args.report is None):
        raise PhaseSyncError("give a sweep file or --report DIR (one of them)")
    require_sweep_packages()
    if args.report is not None:
        rep = Path(args.report)
        if not rep.is_dir():
            raise PhaseSyncError(f"--report {str(rep)!r}: " + (
                "a file, not a sweep's folder" if rep.exists() else "no such folder"))
        if (rep / MARKER).exists():
            raise PhaseSyncError(f"--report {str(rep)!r} holds a design's outputs, not a "
                                 "sweep's (its report is report.md)")
        if not (rep / SWEEP_MARKER).exists():  # it said "no finished points (run it first)"
            raise PhaseSyncError(f"--report {str(rep)!r}: not a sweep's folder (no "
                                 f"{SWEEP_MARKER}; give the --out of a sweep)")
    if args.report is not None:
        paths = sweep_report(args.report)
        print("wrote " + ", ".join(str(p) for p in paths.values()))
        return 0
    t0 = time.perf_counter()
    spec = load_sweep(args.spec)
    check_sweep_dir(args.out, [args.spec], spec.name)
    check_cluster(args.scheduler, args.workers)
    print(f"sweep {spec.name!r}: {spec.size} point{'s' if spec.size != 1 else ''} -> "
          f"{args.out}", file=sys.stderr)
    df = run_sweep(spec, args.out, scheduler=args.scheduler, workers=args.workers,
                   progress=not args.no_progress)
    paths = sweep_report(args.out, [p["key"] for p in spec.points()])
    a = df.attrs
    print(f"{len(df)} of {spec.size} points in the store ({a['computed']} computed now, "
          f"{a['skipped']} already finished) in {time.perf_counter() - t0:.1f} s")
    for path in a["damaged"]:
        print(f"  damaged: {path} (not a whole Parquet file): its point computed again")
    for key, err in a["failed"]:
        print(f"  lost: point {key}: {err}")
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    return 0 if not a["failed"] else 1


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``phasesync sweep`` on an argparse ``subparsers`` object."""
    p = subparsers.add_parser(
        "sweep", allow_abbrev=False,
        help="run a sweep over generated networks on Dask (or redraw its report)",
        description="phasesync sweep SWEEP.toml [--scheduler ADDRESS] [--workers N] "
                    "[--out DIR] | phasesync sweep --report DIR",
        epilog="exit status: 0 done; 1 points lost after their retries (a rerun resumes "
               "them); 2 bad input or usage; 3 internal error; 130 interrupted.")
    p.add_argument("spec", nargs="?", default=None, help="sweep file (TOML)")
    p.add_argument("--scheduler", default=None,
                   help="address of a running distributed scheduler (default: a local cluster)")
    p.add_argument("--workers", type=int, default=None,
                   help=f"workers of the local cluster (default: every core; at most "
                        f"{WORKERS_PER_CORE} per core, {WORKER_MEMORY // 2**20} MiB of "
                        "available memory each)")
    p.add_argument("--out", default="phasesync-sweep",
                   help="output folder (store, figures, report; default: %(default)s)")
    p.add_argument("--report", metavar="DIR", default=None,
                   help="redraw the figures and report from the store in DIR; run nothing")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_sweep, parser=p)
    return p
