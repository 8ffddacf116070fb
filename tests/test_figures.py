"""The figures of a design get what they show only (phasesync._report's jobs): the
trajectories of the first agents draw as from the whole simulation."""

from dataclasses import replace
from pathlib import Path

import numpy as np

from phasesync import _plots
from phasesync._simulate import SimulationResult


def test_trajectories_of_the_shown_agents_draw_as_of_all():
    """The job sends the shown agents (20, in turn from each component) with their
    indices and the count: the same figure as the whole simulation of 27 agents, titled
    "20 of 27 agents", with agents of both components (the first 20 were all but one of
    the first component's, and of 110 agents only the root's)."""
    rng = np.random.default_rng(4)
    T, n, m = 300, 27, 2
    y = rng.standard_normal((T, n, m)).cumsum(axis=0)
    ybar = y.mean(axis=1)
    full = SimulationResult(np.arange(T), y, np.linalg.norm(y - ybar[:, None], axis=(1, 2)),
                            ybar, False, None)
    from dataclasses import replace

    comps = [list(range(10, 27)), list(range(10))]  # the root holds the later agents
    shown = _plots.shown_agents(n, comps)
    assert shown == list(range(10, 20)) + list(range(10))
    f1 = _plots.plot_outputs(full, 1, comps)
    f2 = _plots.plot_outputs(replace(full, y=y[:, shown]), 1, comps, agents=n, indices=shown)
    assert "20 of 27 agents, in turn from each component" in f1.axes[0].get_title()
    assert f1.axes[0].get_title() == f2.axes[0].get_title()
    for a1, a2 in zip(f1.axes, f2.axes, strict=True):
        lines1, lines2 = a1.get_lines(), a2.get_lines()
        assert len(lines1) == len(lines2) == 20
        for l1, l2 in zip(lines1, lines2, strict=True):
            assert np.array_equal(l1.get_xydata(), l2.get_xydata())
            assert l1.get_label() == l2.get_label()
    labels = [ln.get_label() for ln in f1.axes[0].get_lines()]
    assert labels[0] == "agent 10 (component 0)" and labels[-1] == "agent 9 (component 1)"
    _plots._plt().close("all")


def test_each_figure_is_closed_once_written(quick_paper_design, tmp_path, monkeypatch):
    """A design with m = 40 draws one trajectory figure per output: all 40 stayed open
    until the end, and matplotlib warned ("More than 20 figures have been opened") on
    the user's terminal. Each is closed once saved (here 24 trajectory figures)."""
    import warnings

    import matplotlib.pyplot as plt

    import phasesync._report as R

    real = R._figure_jobs

    def many(d, out):
        jobs = real(d, out)
        traj = next(j for j in jobs if j.key.startswith("trajectories"))
        return jobs + [replace(traj, key=f"extra {k}", path=out / f"extra{k}.png")
                       for k in range(22)]

    monkeypatch.setattr(R, "_figure_jobs", many)
    plt.close("all")
    keep = plt.figure()  # a user's own figure stays open
    open_at = []
    real_close = plt.close
    monkeypatch.setattr(plt, "close", lambda f=None: open_at.append(
        len(plt.get_fignums())) or real_close(f))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        paths = R.write_outputs(quick_paper_design, tmp_path / "out")
    assert len([k for k in paths if k.startswith("extra")]) == 22
    assert open_at and max(open_at) <= 2  # the user's figure and the one just drawn
    assert plt.get_fignums() == [keep.number]
    real_close(keep)


def test_an_exempt_root_is_not_shown_as_a_violation():
    """A certified 12-agent tree (12 components, the root a single agent) drew its root's
    panels first among "those of least margin", reading "max |phase| 3.1416 >= allowed
    1.5708": an unaligned single leader needs no condition. Exempt panels come last and
    say so."""
    import phasesync as ps
    import phasesync._report as R

    net = ps.random_network(12, components=12, m=1, graph="tree", seed=1)
    d = ps.design(net, architecture="component", search=False, throw=False)
    assert d.groups[0].exempt and len(d.groups) * len(net.omegas) > R.MAX_RANGE_PANELS
    job = next(j for j in R._figure_jobs(d, Path("unused"))
               if j.key == "aligned numerical ranges")
    shown = job.args[0]
    assert len(shown) == R.MAX_RANGE_PANELS and not any(p["exempt"] for p in shown)
    fig = _plots.plot_aligned_ranges([{**shown[0], "exempt": True}])
    texts = [t.get_text() for ax in fig.axes for t in ax.texts]
    assert any("exempt" in t for t in texts) and not any(">=" in t for t in texts)


def test_a_design_without_controllers_still_draws_its_graph(tmp_path, infeasible_design):
    """A design whose conditions fail wrote no figure at all, not even graph.png."""
    import phasesync._report as R

    bad = infeasible_design
    assert bad.gain is None
    paths = R.write_outputs(bad, tmp_path / "out")
    assert (tmp_path / "out" / "graph.png").is_file() and "graph" in paths
    assert "graph.png" in (tmp_path / "out" / "report.md").read_text()


def test_the_disagreement_figure_has_no_empty_legend():
    """plot_disagreement(result) without labels, radius or level drew an empty legend
    box, with matplotlib's "No artists with labels found" warning."""
    import warnings

    import matplotlib.pyplot as plt

    r = SimulationResult(np.arange(5), np.zeros((5, 2, 1)),
                         np.array([1.0, 0.5, 0.2, 0.1, 0.05]), np.zeros((5, 1)), False, None)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fig = _plots.plot_disagreement(r)
    assert fig.axes[0].get_legend() is None
    plt.close(fig)


def test_a_one_panel_range_figure_keeps_its_title_inside():
    """One panel (a one-agent design) clipped the figure's title on both sides: it is
    wrapped to the figure's width."""
    M = np.array([[1.0, 0.2], [0.0, 1.0]])
    fig = _plots.plot_aligned_ranges([{"title": "mode 1, all agents", "matrices": [("a", M)],
                                       "beta": 1.2, "max_phase": 0.3}])
    fig.canvas.draw()
    box = fig._suptitle.get_window_extent()
    width = fig.get_window_extent().width
    assert box.x0 >= 0 and box.x1 <= width, (box, width)
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_a_disagreement_that_is_zero_throughout_says_so():
    """A one-agent design drew empty log axes, with legend entries for curves that
    cannot be drawn."""
    import matplotlib.pyplot as plt

    r = SimulationResult(np.arange(4), np.zeros((4, 1, 1)), np.zeros(4), np.zeros((4, 1)),
                         True, 0)
    fig = _plots.plot_disagreement([r, r], ["nonlinear", "linear"], radius=0.5, level=1e-3)
    texts = [t.get_text() for t in fig.axes[0].texts]
    assert any("no disagreement" in t for t in texts) and fig.axes[0].get_legend() is None
    plt.close(fig)


def test_more_components_than_shown_agents_are_named_in_the_title():
    # 30 components of 2 agents: one agent from each of the first 20, and the title
    # says so (it said "in turn from each component")
    import matplotlib.pyplot as plt

    T, n = 50, 60
    y = np.random.default_rng(5).standard_normal((T, n, 1)).cumsum(axis=0)
    ybar = y.mean(axis=1)
    r = SimulationResult(np.arange(T), y, np.linalg.norm(y - ybar[:, None], axis=(1, 2)),
                         ybar, False, None)
    comps = [[2 * i, 2 * i + 1] for i in range(30)]
    assert _plots.shown_agents(n, comps) == [2 * i for i in range(20)]
    fig = _plots.plot_outputs(r, 0, comps)
    assert "20 of 60 agents, one from each of the first 20 components" in \
        fig.axes[0].get_title()
    plt.close(fig)
