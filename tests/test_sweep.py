"""Sweeps on Dask: the sweep file's schema, one point, the store, resume, worker loss."""

import argparse
import json
import os
import signal
import threading
import time

import numpy as np
import pytest

import phasesync as ps

distributed = pytest.importorskip("distributed")
pd = pytest.importorskip("pandas")
pytest.importorskip("pyarrow")

from phasesync import _sweep as sw  # noqa: E402
from phasesync._cli import main  # noqa: E402
from phasesync._outputs import SWEEP_MARKER  # noqa: E402
from phasesync._tightness import search_controllers  # noqa: E402

TINY = """
[sweep]
name = "tiny"
seeds = {seeds}
[network]
n = 5
components = [1, 2]
diversity = [0.3, 1.3]
[design]
simulate_steps = 50
[tightness]
starts = 2
iterations = 5
"""


def tiny(tmp_path, seeds=1, name="tiny.toml"):
    p = tmp_path / name
    p.write_text(TINY.format(seeds=seeds))
    return p


def same_store(a, b):
    pd.testing.assert_frame_equal(a.drop(columns=list(sw.WALL_COLUMNS)),
                                  b.drop(columns=list(sw.WALL_COLUMNS)))


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as c:
        yield c


# -- the sweep file ------------------------------------------------------------------------
def test_sweep_file_with_a_byte_order_mark_loads(tmp_path):
    """As for network specs: the mark some editors write is not part of the TOML."""
    src = os.path.join(os.path.dirname(__file__), "..", "examples", "sweep.toml")
    bom = tmp_path / "bom.toml"
    bom.write_bytes(b"\xef\xbb\xbf" + open(src, "rb").read())
    assert [p["key"] for p in sw.load_sweep(bom).points()] == \
        [p["key"] for p in sw.load_sweep(src).points()]


def test_example_sweep_file_loads():
    spec = sw.load_sweep(os.path.join(os.path.dirname(__file__), "..", "examples",
                                      "sweep.toml"))
    assert spec.size == 2 * 2 * 2 * 2 * 4 * 4
    keys = [p["key"] for p in spec.points()]
    assert len(set(keys)) == spec.size
    assert keys == [p["key"] for p in spec.points()]  # stable


@pytest.mark.parametrize("text, match", [
    ("[network]\nfamilly = 'tree'\n", r"x\.toml: network\.familly: unknown key \(did you "
                                      r"mean 'family'\?\)"),
    ("[netwrk]\nn = 5\n", r"netwrk: unknown key \(did you mean 'network'\?\)"),
    ("[network]\nn = 1\n", r"network\.n: expected an integer in \[2, 500\]; got 1"),
    ("[network]\nn = true\n", r"network\.n: expected an integer; got true$"),  # as TOML
    ("[sweep]\nname = ''\n", r"x\.toml: sweep\.name: '' is empty or blank"),
    ("[sweep]\nname = 'a\u202eb'\n", r"sweep\.name: .* invisible character U\+202E"),
    ("[network]\nn = [5, 'a']\n", r"network\.n\[1\]: expected an integer"),
    ("[network]\ndiversity = 1.6\n", r"network\.diversity: expected a finite number"),
    ("[network]\nweights = [2.0, 1.0]\n", r"network\.weights: expected low <= high"),
    ("[network]\nfamily = 'ring_chord'\n", r"did you mean 'ring_chords'\?"),
    ("[network]\nn = 4\ncomponents = 5\n", r"5 components exceed n = 4"),
    ("[network]\ndiversity = [[0.1, 0.2, 0.3]]\n", r"3 per-mode values for 2 modes"),
    ("[sweep]\nseeds = 60000\n[network]\nn = [5, 6]\n", r"120000 points .* limit is 100000"),
    ("[sweep]\nseeds = 10000000000\n", r"sweep\.seeds: expected an integer in"),
    ("[tightness]\nmethod = 'bfgs'\n", r"tightness\.method: expected one of slp, nelder-mead"),
    ("[network\n", r"x\.toml: not valid TOML"),
    # a tree is every agent its own component: three values ran each tree three times
    ("[network]\nfamily = 'tree'\ncomponents = [1, 2, 3]\n",
     r"network\.components: 3 values with the family 'tree'"),
])
def test_bad_sweep_files_are_refused_in_one_line(text, match):
    with pytest.raises(ps.errors.SpecError, match=match) as info:
        sw.loads_sweep(text, "x.toml")
    assert "\n" not in str(info.value)
    assert isinstance(info.value, ps.errors.PhaseSyncError)


def test_ranges_and_per_mode_diversity():
    spec = sw.loads_sweep("[network]\ndiversity = [[0.1, 0.2], 0.5]\n"
                          "gain = {start = 0.0, stop = 0.02, num = 3}\n")
    assert spec.axes["diversity"] == ((0.1, 0.2), 0.5)
    np.testing.assert_allclose(spec.axes["gain"], [0.0, 0.01, 0.02])
    assert spec.size == 6


# -- one point and the tightness search ------------------------------------------------------
def test_search_result_is_a_checked_closed_loop():
    """A failing network: the radius of the controllers found, recomputed on the whole
    reduced loop (persistent modes removed in closed form), is the one reported."""
    from phasesync._loop import agent_side, small_gain_system

    net = ps.random_network(5, components=2, diversity=1.4, seed=2, nonlinear=None)
    d = ps.design(net, search=False, throw=False, simulate_steps=20)
    # Theorems 1 and 2 fail (a 4C design with automatic clusters may still exist)
    assert not any(c.holds for c in d.conditions.all
                   if c.architecture in ("uniform", "component"))
    side = agent_side(net)
    res = search_controllers(net, "component", starts=2, iterations=10, side=side)
    index = np.zeros(net.n, dtype=int)
    for j, J in enumerate(side.components):
        index[J] = j
    residues = [np.stack(net.residues(w)) for w in net.omegas]
    A, *_ , leak = small_gain_system(side, [ps.FIRController(t) for t in res.taps], index,
                                     residues)
    assert leak < 1e-8
    np.testing.assert_allclose(np.abs(np.linalg.eigvals(A)).max(), res.radius, atol=1e-8)
    assert res.radius <= res.start_radius + 1e-12
    agent = search_controllers(net, "agent", starts=1, iterations=5, side=side, warm=res)
    assert agent.radius <= res.radius + 1e-9  # component FIRs are agent FIRs too


def test_point_is_deterministic(tmp_path):
    p = next(q for q in sw.load_sweep(tiny(tmp_path)).points() if q["diversity"] == 1.3)
    a, b = sw.run_point(p), sw.run_point(p)
    same_store(pd.DataFrame([a]), pd.DataFrame([b]))
    assert a["error"] == "" and a["searched"] == "agent,component"
    assert a["holds_component"] == (a["margin_component"] > 0)
    # Theorem 3 is evaluated only with clusters: not evaluated is "n/a", not False (which
    # read as a condition that fails)
    four = [c for c in json.loads(a["conditions"]) if c == "4c"]
    assert a["holds_4c"] == "n/a" if not four else a["holds_4c"] in ("yes", "no")


def test_holds_4c_says_when_theorem_3_was_not_evaluated():
    from types import SimpleNamespace as C

    assert sw._holds_4c([C(architecture="uniform", holds=False)]) == "n/a"
    assert sw._holds_4c([C(architecture="4c", holds=False)]) == "no"
    assert sw._holds_4c([C(architecture="4c", holds=False),
                         C(architecture="4c", holds=True)]) == "yes"


def test_point_network_is_random_network():
    """A point can be rebuilt outside the sweep with phasesync.random_network."""
    p = sw.loads_sweep("[sweep]\nseeds = [7]\n[network]\nn = 6\ncomponents = 2\n"
                       "diversity = 0.4\n").points()[0]
    a = sw.make_network(p)
    b = ps.random_network(6, components=2, diversity=0.4, seed=7)
    np.testing.assert_array_equal(a.laplacian(), b.laplacian())
    for w in a.omegas:
        np.testing.assert_array_equal(np.stack(a.residues(w)), np.stack(b.residues(w)))


# -- the cluster -----------------------------------------------------------------------------
def test_sweep_on_local_cluster_same_seed_same_store(tmp_path):
    """scheduler=None: a LocalCluster of its own; the same file gives the same store."""
    spec = tiny(tmp_path)
    df = sw.run_sweep(spec, tmp_path / "a", workers=1, progress=False)
    assert len(df) == 4 and df.attrs["computed"] == 4 and not df.attrs["failed"]
    assert (df["error"] == "").all()
    assert set(df["category"]) <= {"certified", "not certified", "conservative",
                                   "agent-specific only", "none found"}
    assert (~df["holds_component"]).any()  # some condition fails: the search ran
    assert (tmp_path / "a" / SWEEP_MARKER).is_file()  # a design refuses this folder now
    df.to_pickle(tmp_path / "a.pkl")
    paths = sw.sweep_report(tmp_path / "a")
    assert all(p.stat().st_size > 0 for p in paths.values())
    assert "Conservatism by condition margin" in paths["report"].read_text()


def test_a_damaged_point_file_is_named_and_computed_again(tmp_path, cluster, capsys):
    """An emptied or truncated point file gave "internal error: ArrowInvalid ..." (exit 3)
    from the report and from a resumed sweep, which counted it as finished."""
    spec = tiny(tmp_path)
    addr = cluster.scheduler_address
    first = sw.run_sweep(spec, tmp_path / "out", scheduler=addr, progress=False)
    files = sorted((tmp_path / "out" / "store").glob("point-*.parquet"))
    files[0].write_bytes(files[0].read_bytes()[:100])  # truncated
    files[1].write_bytes(b"")  # emptied
    assert main(["sweep", "--report", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(files[0]) in err and "damaged point" in err
    again = sw.run_sweep(spec, tmp_path / "out", scheduler=addr, progress=False)
    assert again.attrs["computed"] == 2 and again.attrs["damaged"] == [str(f) for f in
                                                                        files[:2]]
    same_store(first, again)


def test_a_tree_takes_no_component_count():
    with pytest.raises(ps.errors.PhaseSyncError, match="a tree of 5 agents has 5 comp"):
        ps.random_network(5, components=3, graph="tree")
    with pytest.raises(ps.errors.PhaseSyncError, match="a tree of 5 agents has 5 comp"):
        ps.random_graph(5, "tree", 2)
    assert ps.random_network(5, components=5, graph="tree").name == \
        ps.random_network(5, graph="tree").name == "random-tree-n5-c5-s0"


def test_resume_does_not_recompute_and_same_store(tmp_path, cluster):
    spec = tiny(tmp_path)
    addr = cluster.scheduler_address
    first = sw.run_sweep(spec, tmp_path / "out", scheduler=addr, progress=False)
    assert len(first) == 4
    files = sorted((tmp_path / "out" / "store").glob("point-*.parquet"))
    files[0].unlink()
    stamps = {f: f.stat().st_mtime_ns for f in files[1:]}
    again = sw.run_sweep(spec, tmp_path / "out", scheduler=addr, progress=False)
    assert again.attrs["computed"] == 1 and again.attrs["skipped"] == 3
    assert {f: f.stat().st_mtime_ns for f in files[1:]} == stamps
    same_store(first, again)
    # a second store from the same file on the other code path (two workers, shared
    # cluster) is identical
    other = sw.run_sweep(spec, tmp_path / "other", scheduler=addr, progress=False)
    same_store(first, other)


def test_killing_a_worker_loses_nothing(tmp_path, cluster):
    spec = tiny(tmp_path, seeds=3)  # 12 points
    out = tmp_path / "out"
    store = out / "store"
    result = {}
    t = threading.Thread(target=lambda: result.update(
        df=sw.run_sweep(spec, out, scheduler=cluster.scheduler_address, progress=False)),
        daemon=True)  # a failing assertion below must not leave pytest waiting on it
    t.start()
    with distributed.Client(cluster.scheduler_address) as client:
        deadline = time.time() + 60
        while time.time() < deadline and len(list(store.glob("point-*.parquet"))) < 2:
            time.sleep(0.05)
        before = {f.name: f.read_bytes() for f in store.glob("point-*.parquet")}
        assert 2 <= len(before) < 12
        busy = [w for w, keys in client.processing().items() if keys] or \
            list(client.scheduler_info()["workers"])
        pids = client.run(os.getpid, workers=busy[:1])
        os.kill(next(iter(pids.values())), signal.SIGKILL)
    t.join(400)  # returns as soon as the sweep ends; generous for a loaded machine
    assert not t.is_alive()
    df = result["df"]
    assert len(df) == 12 and not df.attrs["failed"], (len(df), df.attrs["failed"])
    assert sw.finished_keys(out) == {p["key"] for p in sw.load_sweep(spec).points()}
    for name, data in before.items():
        assert (store / name).read_bytes() == data


# -- the command line ------------------------------------------------------------------------
def test_cli_sweep_and_report(tmp_path, cluster, capsys):
    parser = argparse.ArgumentParser(prog="phasesync")
    sub = parser.add_subparsers(dest="command", required=True)
    sw.add_parser(sub)
    spec = tiny(tmp_path)
    out = tmp_path / "cli"
    args = parser.parse_args(["sweep", str(spec), "--out", str(out), "--scheduler",
                              cluster.scheduler_address, "--no-progress"])
    assert args.func(args) == 0
    assert "4 of 4 points in the store" in capsys.readouterr().out
    (out / "tradeoff.png").unlink()
    args = parser.parse_args(["sweep", "--report", str(out)])
    assert args.func(args) == 0
    assert (out / "tradeoff.png").exists()
    with pytest.raises(ps.errors.PhaseSyncError, match="one of them"):
        args = parser.parse_args(["sweep"])
        args.func(args)
    with pytest.raises(ps.errors.PhaseSyncError, match="no finished points"):
        sw.sweep_report(tmp_path / "empty")
    # a folder that is not a sweep's said "no finished points (run the sweep first)"
    (tmp_path / "plain").mkdir()
    args = parser.parse_args(["sweep", "--report", str(tmp_path / "plain")])
    with pytest.raises(ps.errors.PhaseSyncError, match="not a sweep's folder"):
        args.func(args)


def test_sweep_and_design_folders_are_kept_apart(tmp_path):
    # a tester's case: a sweep was accepted in a design's folder, and the next design
    # there deleted the sweep's store; a sweep also wrote into any non-empty folder
    from phasesync._outputs import MARKER, OutputError, check_out_dir

    spec = tiny(tmp_path)
    design_dir = tmp_path / "design"
    design_dir.mkdir()
    (design_dir / MARKER).write_text("")
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep")
    for out, says in ((design_dir, "holds a design's outputs"),
                      (foreign, "already holds files that phasesync did not write"),
                      (spec, "is an existing file, not a folder"),
                      (tmp_path, "holds the input")):
        with pytest.raises(OutputError, match=says):
            sw.run_sweep(spec, out, workers=1, progress=False)
    assert not (design_dir / "store").exists() and not (foreign / "store").exists()
    marked = tmp_path / "sweep"
    (marked / "store").mkdir(parents=True)
    (marked / SWEEP_MARKER).write_text("")
    old = tmp_path / "old-sweep"  # written before the marker: its files only
    (old / "store").mkdir(parents=True)
    (old / "store" / "point-0.parquet").write_bytes(b"")
    (old / "sweep_report.md").write_text("")
    for folder in (marked, old):
        assert sw.check_sweep_dir(folder) == folder  # resumed
        with pytest.raises(OutputError, match="holds a sweep's store"):
            check_out_dir(folder)


def test_cluster_options_are_checked_before_any_work(tmp_path):
    # --workers 0 named no option, a bad --scheduler was an internal error (exit 3),
    # and both left an empty store behind
    spec = tiny(tmp_path)
    out = tmp_path / "out"
    for kw, says in ((dict(workers=0), "--workers .* must be an integer >= 1; got 0"),
                     (dict(workers=True), "--workers"),
                     (dict(workers=1, scheduler="tcp://127.0.0.1:1"), "with --scheduler"),
                     (dict(scheduler="notanaddress"), "--scheduler 'notanaddress': cannot "
                      "connect"),
                     # 100000 workers grew the client by 14 MB/s, no worker started
                     (dict(workers=100000), r"--workers 100000 is more than 4 per core "
                      r"\(this machine: \d+ usable cores, at most \d+ workers")):
        with pytest.raises(ps.errors.PhaseSyncError, match=says):
            sw.run_sweep(spec, out, progress=False, **kw)
        assert not out.exists()


def test_workers_beyond_the_available_memory_are_refused(monkeypatch):
    """Within 4 per core, but more than the memory holds at 256 MiB a worker."""
    monkeypatch.setattr(sw, "available_memory", lambda: 300 * 2**20)
    monkeypatch.setattr("phasesync._threads.usable_cores", lambda: 8)
    with pytest.raises(ps.errors.PhaseSyncError,
                       match=r"--workers 2 needs about 0\.5 GiB \(256 MiB a worker\); 0\.3 GiB"):
        sw.check_cluster(None, 2)
    sw.check_cluster(None, 1)


def test_missing_optional_packages_give_the_install_command(monkeypatch):
    import importlib.util

    from phasesync._sweep import require_sweep_packages

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "pandas" else real(name, *a))
    with pytest.raises(ps.errors.PhaseSyncError, match=r"phasesync\[sweep\]") as info:
        require_sweep_packages()
    assert "pandas" in str(info.value) and "\n" not in str(info.value)


def test_a_point_lost_once_is_run_again_and_a_point_lost_twice_is_reported(tmp_path,
                                                                           monkeypatch):
    """A point whose task comes back without its row (its worker died as it sent the
    result, or dask's own retries ran out) is submitted once more under a new task key;
    lost again, it is reported in ``failed`` and left out of the store (a rerun resumes
    it). An in-process cluster runs a stand-in ``run_point``."""
    log = tmp_path / "calls.txt"  # the task is pickled: count its calls in a file

    def flaky(p):
        with open(log, "a") as f:
            f.write(p["key"] + "\n")
        if p["key"] == "b" or (p["key"] == "a" and log.read_text().split().count("a") == 1):
            raise OSError("connection to the worker closed")
        return {"key": p["key"], "value": 1.0}

    monkeypatch.setattr(sw, "run_point", flaky)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=":0") as c, \
            distributed.Client(c) as client:
        failed = sw._execute(client, [{"key": k} for k in ("a", "b", "c")], tmp_path / "o",
                             0, False)
    calls = log.read_text().split()
    assert {k: calls.count(k) for k in "abc"} == {"a": 2, "b": 2, "c": 1}
    assert [k for k, _ in failed] == ["b"] and "connection to the worker closed" in failed[0][1]
    assert sw.finished_keys(tmp_path / "o") == {"a", "c"}


def test_a_sweep_folder_is_recognised_by_its_points_and_name(tmp_path, capsys):
    # a second tester's cases: a folder holding only a foreign store/ (a note in it, or
    # empty) was adopted as an old sweep; a different sweep file merged into a sweep's
    # folder; --report on a file said "no such folder", on a design folder "no points"
    from phasesync._outputs import MARKER, OutputError

    spec = tiny(tmp_path)
    for name, files in (("notes", ["notes.txt"]), ("empty", [])):
        d = tmp_path / name
        (d / "store").mkdir(parents=True)
        for f in files:
            (d / "store" / f).write_text("hello")
        with pytest.raises(OutputError, match="already holds files"):
            sw.run_sweep(spec, d, workers=1, progress=False)
    old = tmp_path / "old"  # a sweep before the marker: its points only
    (old / "store").mkdir(parents=True)
    (old / "store" / "point-abc.parquet").write_bytes(b"")
    assert sw.check_sweep_dir(old, name="tiny") == old
    mine = tmp_path / "mine"
    sw._mark(mine, "tiny")
    assert sw.check_sweep_dir(mine, name="tiny") == mine
    with pytest.raises(OutputError, match="holds the sweep 'tiny', not 'other'"):
        sw.check_sweep_dir(mine, name="other")
    parser = argparse.ArgumentParser(prog="phasesync")
    sw.add_parser(parser.add_subparsers(dest="command", required=True))
    design_dir = tmp_path / "design"
    design_dir.mkdir()
    (design_dir / MARKER).write_text("")
    for target, says in ((spec, "a file, not a sweep's folder"),
                         (design_dir, "holds a design's outputs, not a sweep's")):
        args = parser.parse_args(["sweep", "--report", str(target)])
        with pytest.raises(ps.errors.PhaseSyncError, match=says):
            args.func(args)


def test_points_do_not_log_the_usefulness_warning(tmp_path, caplog):
    """Each sweep point (a search-free design with a short simulation) logged 'did not
    synchronize ... run it with the search' to stderr, mixed into the progress bar (an
    independent user's report); the row records the outcome instead. Outside a sweep
    the design still warns."""
    import logging

    pts = list(sw.load_sweep(tiny(tmp_path)).points())
    with caplog.at_level(logging.WARNING, logger="phasesync"):
        for p in pts[:4]:
            sw.run_point(p)
    assert not [r for r in caplog.records if getattr(r, "usefulness", False)]
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="phasesync"):
        d = ps.design(ps.paper_network(), search=False, simulate_steps=50)
    assert d.warning and [r for r in caplog.records if getattr(r, "usefulness", False)]


def test_report_counts_the_points_of_the_sweep_run(tmp_path, cluster, capsys):
    """A sweep re-run into its folder with one diversity instead of two said '2 of 2
    points in the store' while its report counted all 4 (an independent user's report)."""
    parser = argparse.ArgumentParser(prog="phasesync")
    sw.add_parser(parser.add_subparsers(dest="command", required=True))
    out = tmp_path / "out"
    wide = tiny(tmp_path)
    narrow = tmp_path / "v2" / "tiny.toml"
    narrow.parent.mkdir()
    narrow.write_text(wide.read_text().replace("diversity = [0.3, 1.3]", "diversity = [0.3]"))
    for spec, count in ((wide, 4), (narrow, 2)):
        args = parser.parse_args(["sweep", str(spec), "--out", str(out), "--scheduler",
                                  cluster.scheduler_address, "--no-progress"])
        assert args.func(args) == 0
        assert f"{count} of {count} points in the store" in capsys.readouterr().out
        assert f"{count} networks;" in (out / "sweep_report.md").read_text()


MID = """
[sweep]
seeds = 5
[network]
family = ["ring_chords", "erdos_renyi"]
n = [6, 8]
components = [1, 2]
diversity = 0.8
[tightness]
starts = 2
iterations = 20
"""


@pytest.mark.parametrize("twice", [False, True])
def test_ctrl_c_on_a_two_worker_sweep_is_one_line(tmp_path, twice):
    """A Ctrl-C (SIGINT to the process group) printed two tracebacks of the workers and
    two of their nannies, about 50 lines, before 'phasesync: interrupted' (an independent
    user's report): the cluster's processes now start with SIGINT ignored and end when it
    closes. A second Ctrl-C 0.3 s later interrupted the cluster's close, which then waited
    out its timeouts (10.6 s to exit, against 1.2 s for one; a tester, 4 of 4 runs)."""
    import subprocess
    import sys

    spec = tmp_path / "mid.toml"
    spec.write_text(MID)
    out = tmp_path / "out"
    # SIGINT back to its default in the child: a job started in the background by a
    # non-interactive shell (a CI runner's) inherits it ignored, and Python then installs
    # no KeyboardInterrupt handler (the sweep ran to its end, exit 0)
    p = subprocess.Popen([sys.executable, "-m", "phasesync", "sweep", str(spec), "--workers",
                          "2", "--out", str(out), "--no-progress"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, start_new_session=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 120
    while time.time() < deadline and p.poll() is None and not list(
            (out / "store").glob("point-*.parquet")):
        time.sleep(0.1)
    if p.poll() is not None:
        pytest.skip("the sweep ended before it could be interrupted")
    t0 = time.time()
    os.killpg(p.pid, signal.SIGINT)
    if twice:
        time.sleep(0.3)
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGINT)
    try:
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 130
    assert time.time() - t0 < 8.0
    lines = [x for x in err.splitlines() if x.strip()]
    assert lines[-1] == "phasesync: interrupted"
    assert "Traceback" not in err and len(lines) <= 2, err[-2000:]


def test_the_loggers_are_quiet_as_soon_as_sigint_arrives():
    """The CommClosedError traceback of the client's loop thread was still printed before
    "interrupted" now and then (CI): the loggers were quieted only where the interrupt
    reached the context. The SIGINT handler quiets them first: code unwinding inside the
    context already sees them at CRITICAL; the previous handler is restored."""
    import logging
    import os
    import signal

    names = ("asyncio", "distributed", "tornado")
    before = {n: logging.getLogger(n).level for n in names}
    handler = signal.getsignal(signal.SIGINT)
    seen = {}
    try:
        with pytest.raises(KeyboardInterrupt), sw._quiet_on_interrupt():
            try:
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(5)  # interrupted here
            finally:
                seen = {n: logging.getLogger(n).level for n in names}
        assert seen == {n: logging.CRITICAL for n in names}
        assert signal.getsignal(signal.SIGINT) is handler
    finally:
        for n, lv in before.items():
            logging.getLogger(n).setLevel(lv)


def test_the_tradeoff_figure_claims_no_region_it_did_not_sample():
    """A band up to the largest conservative div + phi_ess was hatched across every
    phi_ess (0 to pi/2) while the networks sampled had phi_ess <= 0.64, and networks that
    only an agent-specific controller synchronizes sat inside it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    df = pd.DataFrame({"error": [""] * 3, "sweep": ["s"] * 3,
                       "category": ["conservative", "agent-specific only", "certified"],
                       "worst_phi": [0.3, 0.35, 0.1], "worst_div": [1.5, 1.4, 0.5],
                       "conservative": [True, False, False]})
    ax = sw.plot_tradeoff(df)
    assert not [c for c in ax.collections if c.get_hatch()]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any("up to div + phi_ess = 1.80" in t for t in labels), labels
    plt.close(ax.figure)


def test_the_report_says_how_many_certified_designs_the_simulation_saw_synchronize():
    """Rows read "the nonlinear simulation did not synchronize within its length" for
    certified designs whose settling exceeds the simulated steps, and the report never
    said so."""
    ok = pd.DataFrame({"outcome": ["certified", "certified", "certified", "failed"],
                       "simulated_sync": [True, False, False, False],
                       "settling": [80.0, 500.0, 700.0, np.inf]})
    line = sw._simulated_line(ok)
    assert line.startswith("Simulation: 1 of 3 certified designs synchronized")
    assert "the other 2 settle in 600 steps (median" in line
    assert sw._simulated_line(ok.iloc[:1]).endswith("(`design.simulate_steps`).")
