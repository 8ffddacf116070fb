"""Fuzz the spec loader with a plain seeded random mutator (no hypothesis).

    python benchmarks/fuzz_loader.py [N] [--seed S] [--no-peak]

Runs ``N`` (default 100000) mutations of the good specs through
``phasesync.loads_network`` and prints the crash rate (exceptions that are not
``PhaseSyncError``), counts per outcome and exception type, the first few crashes, the
contract violations that are not crashes (a ``PhaseSyncError`` that is not a
``SpecError``, or a message that is not one line starting with the source), and the time.
Then, each in a fresh subprocess, the peak memory (``resource.getrusage``) and time of
loading the largest refused inputs (a 50 MB spec, an enormous array, an enormous string,
a file over any sane size limit).

The mutation operators (:func:`mutate`) are shared with ``tests/test_spec_fuzz.py``,
which drives them from hypothesis.
"""

from __future__ import annotations

import argparse
import copy
import datetime as dt
import math
import random
import re
import resource
import subprocess
import sys
import time
import tomllib
import traceback
from collections import Counter
from pathlib import Path

import tomli_w

ROOT = Path(__file__).resolve().parents[1]
GOOD_FILES = [
    ROOT / "tests" / "specs" / "malformed" / "_good_full.toml",
    ROOT / "tests" / "specs" / "malformed" / "_good_adjacency.toml",
    ROOT / "tests" / "specs" / "malformed" / "_good_laplacian.toml",
    ROOT / "tests" / "specs" / "good_two_forms.toml",
    ROOT / "src" / "phasesync" / "data" / "paper_network.toml",
]
SOURCE = "fuzz.toml"

EXTREME = [1e308, -1e308, 1.7976931348623157e308, 1e-320, 5e-324, -5e-324, 10**400,
           -(10**400), 2**63, 2**64, -(2**63) - 1, 2**53 + 1, math.nan, math.inf, -math.inf,
           0, -0.0, 0.0, 1e16, -1, 1e300, 1e301]
KEYS = ["network", "graph", "agents", "name", "clusters", "edges", "adjacency", "laplacian",
        "x0", "persistent", "nonlinear", "form", "A", "B", "C", "D", "modes", "omega",
        "residue", "re", "im", "terms", "num", "den", "kind", "gain", "limit", "width",
        "rho", "theta", "a", "c", "r"]
WEIRD_CHARS = "\n\r\t\"'\\\x00\x7f\u00e9\u2028\ud7ff\U0001f600 ]}[{=#"


def load_bases() -> list[dict]:
    return [tomllib.loads(p.read_text(encoding="utf-8")) for p in GOOD_FILES]


# -- tree helpers ----------------------------------------------------------------------
def nodes(obj, path=()):
    """Every (path, value) below ``obj`` (not ``obj`` itself)."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield path + (k,), v
            yield from nodes(v, path + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield path + (i,), v
            yield from nodes(v, path + (i,))


def _parent(doc, path):
    obj = doc
    for t in path[:-1]:
        obj = obj[t]
    return obj


def _set(doc, path, value):
    _parent(doc, path)[path[-1]] = value


def _typo(key: str, rng: random.Random) -> str:
    if not key:
        return "x"
    i = rng.randrange(len(key))
    op = rng.randrange(6)
    if op == 0 and len(key) > 1:  # swap two neighbours
        j = min(i + 1, len(key) - 1)
        s = list(key)
        s[i], s[j] = s[j], s[i]
        out = "".join(s)
    elif op == 1 and len(key) > 1:  # drop one
        out = key[:i] + key[i + 1:]
    elif op == 2:  # double one
        out = key[:i] + key[i] + key[i:]
    elif op == 3:  # change case
        out = key.swapcase() if rng.random() < 0.5 else key[:i] + key[i].swapcase() + key[i + 1:]
    elif op == 4:  # another key of the format
        out = rng.choice(KEYS)
    else:  # an underscore or a weird character
        out = key[:i] + rng.choice("_-. 0\u00e9\"") + key[i:]
    return out if out != key else key + "_"


def _type_swap(value, rng: random.Random):
    choices = [
        {}, {"x": 1.0}, {"re": [[1.0]]}, [], [1.0, 2.0], [[1.0], [2.0, 3.0]], [{}], "abc", "",
        "1.0", 1.0, 0, -3, True, False, dt.date(2024, 1, 1), dt.time(12, 0),
        dt.datetime(1979, 5, 27, 7, 32),
    ]
    if isinstance(value, list):
        choices += [value[0] if value else 0, {"0": value}]
    if isinstance(value, dict):
        choices += [list(value.values()), [value]]
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        choices += [str(value), [value], {"value": value}]
    return copy.deepcopy(rng.choice(choices))


def _long_string(rng: random.Random) -> str:
    n = rng.choice([61, 201, 1000, 20_000, 200_000])
    pool = WEIRD_CHARS + "abcxyz"
    return "".join(rng.choice(pool) for _ in range(min(n, 2000))) * max(1, n // 2000)


def _nest(value, depth):
    for _ in range(depth):
        value = [value]
    return value


def _mutate_tree(doc: dict, rng: random.Random) -> str:
    """One in-place mutation of the parsed document; returns its description."""
    all_nodes = list(nodes(doc))
    if not all_nodes:
        doc["network"] = {"name": "x"}
        return "empty doc refilled"
    path, value = rng.choice(all_nodes)
    parent = _parent(doc, path)
    key = path[-1]
    where = ".".join(str(p) for p in path)
    op = rng.choice(["delete", "duplicate", "rename", "swap_type", "swap_type", "ragged",
                     "extreme", "extreme", "wrap", "unwrap", "deep", "add_key", "long_string",
                     "shrink", "grow"])
    if op == "delete":
        del parent[key]
    elif op == "duplicate":
        if isinstance(parent, list):
            parent.insert(rng.randrange(len(parent) + 1), copy.deepcopy(value))
        else:
            parent[f"{key}{rng.choice(['', '_', '2'])}_copy"] = copy.deepcopy(value)
    elif op == "rename":
        if isinstance(parent, dict):
            new = _typo(str(key), rng)
            items = [(new if k == key else k, v) for k, v in parent.items()]
            parent.clear()
            parent.update(items)
            return f"rename {where} -> {new!r}"
        parent[key] = _type_swap(value, rng)
        op = "swap_type"
    elif op == "swap_type":
        parent[key] = _type_swap(value, rng)
    elif op == "ragged":
        lists = [(p, v) for p, v in all_nodes
                 if isinstance(v, list) and v and all(isinstance(x, list) for x in v)]
        if lists:
            p, v = rng.choice(lists)
            row = rng.choice(v)
            if row and rng.random() < 0.5:
                row.pop()
            else:
                row.append(copy.deepcopy(row[0]) if row else 1.0)
            where = ".".join(str(x) for x in p)
        else:
            parent[key] = [[1.0, 2.0], [3.0]]
    elif op == "extreme":
        leaves = [(p, v) for p, v in all_nodes
                  if isinstance(v, (int, float)) and not isinstance(v, bool)]
        leading = [(p, v) for p, v in leaves if p[-1] == 0]  # leading coefficients etc.
        if leading and rng.random() < 0.3:
            leaves = leading
        p, _ = rng.choice(leaves) if leaves and rng.random() < 0.9 else (path, value)
        _set(doc, p, rng.choice(EXTREME))
        where = ".".join(str(x) for x in p)
    elif op == "wrap":
        parent[key] = [value]
    elif op == "unwrap":
        if isinstance(value, list) and value:
            parent[key] = value[0]
        elif isinstance(value, dict) and value:
            parent[key] = next(iter(value.values()))
        else:
            parent[key] = [value]
    elif op == "deep":
        parent[key] = _nest(value if rng.random() < 0.5 else 1.0, rng.randrange(20, 120))
    elif op == "add_key":
        tables = [(p, v) for p, v in all_nodes if isinstance(v, dict)] + [((), doc)]
        p, t = rng.choice(tables)
        k = rng.choice([_typo(rng.choice(KEYS), rng), rng.choice(KEYS), "k" * 300])
        t[k] = _type_swap(1.0, rng)
        where = ".".join(str(x) for x in p + (k,))
    elif op == "long_string":
        strings = [(p, v) for p, v in all_nodes if isinstance(v, str)]
        p, _ = rng.choice(strings) if strings and rng.random() < 0.8 else (path, value)
        _set(doc, p, _long_string(rng))
        where = ".".join(str(x) for x in p)
    elif op == "shrink":
        if isinstance(value, list) and value:
            del value[rng.randrange(len(value)):]
        else:
            parent[key] = []
    elif op == "grow":
        if isinstance(value, list):
            fill = copy.deepcopy(value[-1]) if value else 0.0
            value.extend(copy.deepcopy(fill) for _ in range(rng.choice([1, 2, 10, 1000])))
        else:
            parent[key] = [value] * rng.choice([2, 1000])
    return f"{op} {where}"


_SCALAR_LINE = re.compile(r'^([A-Za-z0-9_"\-]+) = ([^\[{\n][^\n]*)$', re.M)


def _mutate_text(text: str, rng: random.Random) -> tuple[str, str]:
    op = rng.choice(["deep_array", "deep_array", "deep_table", "truncate", "dup_line",
                     "drop_char", "unclosed"])
    lines = _SCALAR_LINE.findall(text)
    if op in ("deep_array", "deep_table", "unclosed") and lines:
        k, v = rng.choice(lines)
        depth = rng.choice([200, 1000, 5000, 20_000])
        if op == "deep_array":
            new = "[" * depth + v + "]" * depth
        elif op == "deep_table":
            new = "{ a = " * depth + v + " }" * depth
        else:
            new = "[" * depth
        return text.replace(f"{k} = {v}", f"{k} = {new}", 1), f"{op} {depth} at {k}"
    if op == "truncate" and text:
        i = rng.randrange(len(text))
        return text[:i], f"truncate at {i}"
    if op == "dup_line":
        tl = text.splitlines(keepends=True)
        i = rng.randrange(len(tl))
        tl.insert(i, tl[i])
        return "".join(tl), f"duplicate line {i}"
    if text:
        i = rng.randrange(len(text))
        return text[:i] + text[i + 1:], f"drop char {i}"
    return text, "none"


def mutate(base: dict, rng: random.Random) -> tuple[str | None, str]:
    """A mutated TOML text of ``base`` (``None`` if tomli_w cannot write it) and a log."""
    doc = copy.deepcopy(base)
    log = [_mutate_tree(doc, rng) for _ in range(rng.choice([1, 1, 1, 2, 3]))]
    try:
        text = tomli_w.dumps(doc)
    except (TypeError, ValueError, RecursionError):  # e.g. nan keys, too deep for tomli_w
        return None, "; ".join(log)
    if rng.random() < 0.15:
        text, what = _mutate_text(text, rng)
        log.append(what)
    return text, "; ".join(log)


def classify(text: str, loads) -> tuple[str, BaseException | None]:
    """``ok`` / ``spec_error`` / ``bad_message`` / ``other_phasesync`` / ``crash``."""
    from phasesync import Network
    from phasesync.errors import PhaseSyncError, SpecError

    try:
        net = loads(text, source=SOURCE)
    except SpecError as exc:
        msg = str(exc)
        if "\n" in msg or not msg.startswith(SOURCE) or len(msg) > len(SOURCE) + 400:
            return "bad_message", exc
        return "spec_error", None
    except PhaseSyncError as exc:
        return "other_phasesync", exc
    except RecursionError as exc:
        return "crash", exc
    except Exception as exc:  # noqa: BLE001
        return "crash", exc
    if not isinstance(net, Network):
        return "crash", TypeError(f"returned {type(net).__name__}, not a Network")
    return "ok", None


# -- peak memory of the largest refused inputs (one subprocess each) -------------------
def _big_input(kind: str) -> tuple[str, bool]:
    """(text or path, is_path) of one large malformed input."""
    base = GOOD_FILES[0].read_text(encoding="utf-8")
    x0 = "x0 = [0.1, 0.0, 0.2, 0.0, 0.0, 0.0]"
    if kind == "50MB-x0":  # 50 MB: x0 with 10 million numbers (order is 6)
        return base.replace(x0, "x0 = [" + "0.5, " * 10_000_000 + "0.5]", 1), False
    if kind == "50MB-name":  # a 50 MB agent name
        return base.replace('name = "R"', 'name = "' + "R" * 50_000_000 + '"', 1), False
    if kind == "edges-2M":  # 2 million edges for 5 agents (the first is a self-loop)
        edges = ", ".join(f"[{i % 7}, {(i * 3) % 7}, 1.0]" for i in range(2_000_000))
        return re.sub(r"edges = \[.*\]", "edges = [" + edges + "]", base, count=1), False
    if kind == "laplacian-3000":  # a 3000 x 3000 Laplacian for 5 agents
        row = "[" + ", ".join(["0.0"] * 3000) + "]"
        lap = "laplacian = [" + ", ".join([row] * 3000) + "]"
        return re.sub(r"edges = \[.*\]", lap, base, count=1), False
    if kind == "80MB-file":  # a file over any sane spec size limit
        p = Path("/tmp") / "phasesync-fuzz-80MB.toml"
        p.write_text(base + "\n# " + "z" * 80_000_000 + "\n", encoding="utf-8")
        return str(p), True
    raise ValueError(kind)


PEAK_KINDS = ["50MB-x0", "50MB-name", "edges-2M", "laplacian-3000", "80MB-file"]


def _hwm_mib() -> float | None:
    """VmHWM (peak resident set) of this process in MiB, from /proc (Linux)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return None


def _reset_hwm() -> bool:
    try:
        Path("/proc/self/clear_refs").write_text("5")  # resets VmHWM to the current RSS
        return True
    except OSError:
        return False


def _peak_child(kind: str) -> None:
    import phasesync

    data, is_path = _big_input(kind)
    size = Path(data).stat().st_size if is_path else len(data.encode())
    reset = _reset_hwm()
    before = _hwm_mib() if reset else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t0 = time.perf_counter()
    try:
        if is_path:
            phasesync.load_network(data)
        else:
            phasesync.loads_network(data, source=SOURCE)
        outcome = "ACCEPTED"
    except phasesync.errors.SpecError as exc:
        outcome = "SpecError: " + str(exc)[:110]
    except Exception as exc:  # noqa: BLE001
        outcome = f"CRASH {type(exc).__name__}: {str(exc)[:100]}"
    dt_s = time.perf_counter() - t0
    after = _hwm_mib() if reset else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    maxrss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    if is_path:
        Path(data).unlink(missing_ok=True)
    print(f"  {kind:15s} {size / 2**20:6.1f} MiB input: peak RSS {after:6.0f} MiB, "
          f"+{after - before:5.0f} MiB while loading (ru_maxrss {maxrss:.0f} MiB), "
          f"{dt_s:6.2f} s -> {outcome}", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("n", nargs="?", type=int, default=100_000, help="mutations (100000)")
    ap.add_argument("--seed", type=int, default=20261214)
    ap.add_argument("--no-peak", action="store_true", help="skip the peak-memory part")
    ap.add_argument("--examples", type=int, default=5, help="crashes to show (5)")
    ap.add_argument("--peak-child", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.peak_child:
        _peak_child(args.peak_child)
        return 0

    if not args.no_peak:
        print("peak memory of the largest refused inputs (fresh process each; VmHWM reset "
              "before the load where /proc allows):", flush=True)
        for kind in PEAK_KINDS:
            subprocess.run([sys.executable, __file__, "--peak-child", kind], check=False,
                           timeout=600)

    import phasesync

    bases = load_bases()
    rng = random.Random(args.seed)
    counts: Counter = Counter()
    crash_types: Counter = Counter()
    other_types: Counter = Counter()
    examples: list[str] = []
    bad_messages: list[str] = []
    t0 = time.perf_counter()
    for _ in range(args.n):
        text, log = mutate(rng.choice(bases), rng)
        if text is None:
            counts["unwritable"] += 1
            continue
        outcome, exc = classify(text, phasesync.loads_network)
        counts[outcome] += 1
        if outcome == "crash":
            name = type(exc).__name__
            crash_types[name] += 1
            if len(examples) < args.examples or crash_types[name] == 1:
                tb = traceback.extract_tb(exc.__traceback__)
                last = f"{Path(tb[-1].filename).name}:{tb[-1].lineno}" if tb else "?"
                examples.append(f"{name} at {last}: {str(exc)[:150]!r}\n      mutation: "
                                f"{log[:200]}")
        elif outcome == "other_phasesync":
            other_types[type(exc).__name__] += 1
        elif outcome == "bad_message" and len(bad_messages) < 3:
            bad_messages.append(f"{str(exc)[:150]!r}  (mutation: {log[:120]})")
    elapsed = time.perf_counter() - t0
    ran = args.n - counts["unwritable"]
    print(f"fuzzed loads_network with {args.n} mutations (seed {args.seed}) in {elapsed:.1f} s "
          f"({args.n / elapsed:.0f}/s); {counts['unwritable']} not writable by tomli_w")
    print(f"crash rate: {counts['crash']}/{ran} = {counts['crash'] / max(ran, 1):.4%} "
          "(exceptions that are not PhaseSyncError)")
    for k in ("ok", "spec_error", "bad_message", "other_phasesync", "crash"):
        print(f"  {k:16s} {counts[k]}")
    if crash_types:
        print("crashes by type: " + ", ".join(f"{k} {v}" for k, v in crash_types.most_common()))
    if other_types:
        print("PhaseSyncError but not SpecError: "
              + ", ".join(f"{k} {v}" for k, v in other_types.most_common()))
    for e in examples:
        print("  crash: " + e)
    for b in bad_messages:
        print("  message not one line / not starting with the source / too long: " + b)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS of the fuzzing process itself: {peak:.0f} MiB")
    return 1 if counts["crash"] else 0


if __name__ == "__main__":
    sys.exit(main())
