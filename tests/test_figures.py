"""The figures drawn on a worker process (phasesync._figures): the same files as drawn
here, from the small arguments the jobs send; what cannot be sent is drawn here."""

import logging
import os
from pathlib import Path

import numpy as np
import pytest

from phasesync import _figures, _plots, _report
from phasesync._simulate import SimulationResult


def _logs_a_line(path=None):
    """A figure job that logs (module level: the worker imports it by name)."""
    logging.getLogger("phasesync").info("drawn by process %d", os.getpid())
    Path(path).write_text("x")


def _ends_the_worker(path=None):
    """Ends a worker process abruptly; in the test's own process, draws."""
    if os.getpid() != int(os.environ["PHASESYNC_TEST_PARENT"]):
        os._exit(3)
    Path(path).write_text("here")


@pytest.fixture(scope="module")
def worker():
    w = _figures.FigureWorker()
    if w.pool is None:
        pytest.skip("one core: no worker process")
    yield w
    w.close()


def test_the_worker_draws_the_same_files(quick_paper_design, worker, tmp_path):
    """Byte for byte what this process draws (the trajectories from the 20 agents shown,
    the decay from no outputs at all)."""
    d = quick_paper_design
    here, there = tmp_path / "here", tmp_path / "there"
    a = _report.write_outputs(d, here)
    b = _report.write_outputs(d, there, worker=worker)
    assert [p.name for p in a.values()] == [p.name for p in b.values()]
    pngs = [k for k, p in a.items() if p.suffix == ".png"]
    assert len(pngs) == 5
    for k in a:
        assert a[k].read_bytes() == b[k].read_bytes(), k


def test_trajectories_of_the_shown_agents_draw_as_of_all():
    """The job sends the first SHOWN_AGENTS agents and the count: the same figure as the
    whole simulation of 27 agents, titled "first 20 of 27"."""
    rng = np.random.default_rng(4)
    T, n, m = 300, 27, 2
    y = rng.standard_normal((T, n, m)).cumsum(axis=0)
    ybar = y.mean(axis=1)
    full = SimulationResult(np.arange(T), y, np.linalg.norm(y - ybar[:, None], axis=(1, 2)),
                            ybar, False, None)
    from dataclasses import replace

    comps = [list(range(10)), list(range(10, 27))]
    f1 = _plots.plot_outputs(full, 1, comps)
    f2 = _plots.plot_outputs(replace(full, y=y[:, :_plots.SHOWN_AGENTS]), 1, comps, agents=n)
    assert "first 20 of 27 agents" in f1.axes[0].get_title() == f2.axes[0].get_title()
    for a1, a2 in zip(f1.axes, f2.axes, strict=True):
        lines1, lines2 = a1.get_lines(), a2.get_lines()
        assert len(lines1) == len(lines2) == 20
        for l1, l2 in zip(lines1, lines2, strict=True):
            assert np.array_equal(l1.get_xydata(), l2.get_xydata())
            assert l1.get_label() == l2.get_label()
    _plots._plt().close("all")


def test_what_cannot_be_sent_is_drawn_here_and_logs_come_back(worker, tmp_path, caplog):
    drawn = []
    jobs = [_figures.FigureJob("local", tmp_path / "a.png",
                               lambda path=None: drawn.append(path)),   # no pickle
            _figures.FigureJob("sent", tmp_path / "b.txt", _logs_a_line)]
    with caplog.at_level(logging.INFO, logger="phasesync"):
        _figures.draw(jobs, worker)
    assert drawn == [tmp_path / "a.png"]
    assert (tmp_path / "b.txt").read_text() == "x"
    pids = [int(r.getMessage().split()[-1]) for r in caplog.records
            if "drawn by process" in r.getMessage()]
    assert pids and pids[0] != os.getpid()   # logged there, replayed here


def test_a_worker_that_ends_leaves_the_figures_to_this_process(tmp_path, monkeypatch):
    monkeypatch.setenv("PHASESYNC_TEST_PARENT", str(os.getpid()))
    w = _figures.FigureWorker()
    if w.pool is None:
        pytest.skip("one core: no worker process")
    with w:
        jobs = [_figures.FigureJob("ends", tmp_path / "a.txt", _ends_the_worker),
                _figures.FigureJob("after", tmp_path / "b.txt", _logs_a_line)]
        _figures.draw(jobs, w)
    assert (tmp_path / "a.txt").read_text() == "here"     # drawn again, here
    assert (tmp_path / "b.txt").read_text() == "x"


def _made_here_only():
    """Unpickles in the test's process only (as a user's class the worker cannot import)."""
    if os.getpid() != int(os.environ["PHASESYNC_TEST_PARENT"]):
        raise ModuleNotFoundError("No module named 'users_own'")
    return _FailsThere()


class _FailsThere:
    def __reduce__(self):
        return (_made_here_only, ())


def _writes(thing, path=None):
    Path(path).write_text(type(thing).__name__)


def test_a_job_that_fails_on_a_worker_is_drawn_here(worker, tmp_path, monkeypatch):
    monkeypatch.setenv("PHASESYNC_TEST_PARENT", str(os.getpid()))
    _figures.draw([_figures.FigureJob("x", tmp_path / "x.txt", _writes, (_FailsThere(),))],
                  worker)
    assert (tmp_path / "x.txt").read_text() == "_FailsThere"
