from phasesync._cli import main


def test_analyze_prints_components_and_discrepancy(capsys):
    assert main(["analyze"]) == 0
    out = capsys.readouterr().out
    assert "agents [0, 1, 2]" in out and "agents [3]" in out and "agents [4]" in out
    assert "0.420534" in out and "0.3614" in out and "lower bound" in out


def test_analyze_spec(capsys):
    from pathlib import Path

    spec = Path(__file__).parent / "specs" / "good_two_forms.toml"
    assert main(["analyze", str(spec)]) == 0
    assert "agents [0, 1]" in capsys.readouterr().out


def test_analyze_missing_file(capsys):
    assert main(["analyze", "/nonexistent/x.toml"]) == 2
    assert "cannot read spec" in capsys.readouterr().err


# -- design: exit codes, one-line errors, the report a user reads ---------------------------
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import scipy.sparse as sp  # noqa: E402

import phasesync as ps  # noqa: E402
from phasesync import _design, _report  # noqa: E402


def test_version_and_module_entry(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0 and ps.__version__ in capsys.readouterr().out
    res = subprocess.run([sys.executable, "-m", "phasesync", "--version"], capture_output=True,
                         text=True, check=False)
    assert res.returncode == 0 and ps.__version__ in res.stdout


def test_bad_option_shows_design_usage(capsys):
    with pytest.raises(SystemExit) as info:
        main(["design", "--bogus"])
    err = capsys.readouterr().err
    assert info.value.code == 2 and err.count("\n") == 1
    assert err.startswith("phasesync: error: unrecognized arguments: --bogus")
    assert "phasesync design --help" in err


def test_help_explains_architectures_and_exit_codes(capsys):
    with pytest.raises(SystemExit):
        main(["design", "--help"])
    out = capsys.readouterr().out
    assert "component-cluster" in out and "auto" in out and "exit status" in out
    assert ":func:" not in out and "``" not in out


def _write(net, path):
    ps.dump_network(net, path)
    return str(path)


def test_exit_codes_certified_infeasible_bad_input_internal(tmp_path, capsys, monkeypatch):
    assert main(["design", "--out", str(tmp_path / "ok"), "--no-figures"]) == 0
    # conditions fail (agents that no controller can align): exit 1, report still written
    A = np.array([[1.0, 0.3], [0.2, 1.0]])
    part = [ps.PersistentPart.from_residues({0.0: M}) for M in (A, -A)]
    L = ps.laplacian_matrix([(0, 1, 1.0), (1, 0, 1.0)])
    net = ps.Network([ps.Agent("left", part[0]), ps.Agent("right", part[1])], L, name="opp")
    spec = _write(net, tmp_path / "opp.toml")
    out = tmp_path / "opp-out"
    assert main(["design", spec, "--out", str(out), "--architecture", "component"]) == 1
    report = (out / "report.md").read_text()
    assert "## No design" in report and "'left'" in report and "'right'" in report
    # bad input: exit 2, one line
    bad = tmp_path / "bad.toml"
    bad.write_text(open(spec).read().replace("[network]", "[netwrok]"))
    capsys.readouterr()
    assert main(["design", str(bad), "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "did you mean 'network'" in err
    # a defect inside phasesync: exit 3, one line, no traceback

    def broken(*a, **k):
        raise ZeroDivisionError("boom\nforged line")
    monkeypatch.setattr("phasesync._design.design", broken)
    assert main(["design", "--out", str(tmp_path / "c")]) == 3
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("phasesync:")]
    assert len(lines) == 1 and lines[0].startswith("phasesync: internal error: ZeroDivision")
    assert "Traceback" not in err and "forged line" in lines[0]


def test_names_are_data_in_report_and_figures(tmp_path):
    net = ps.paper_network()
    odd = ["$\\alpha$|x", "new line", "*bold*", "<b>", "`tick`"]
    agents = [ps.Agent(nm, a.persistent, a.nonlinear, a.x0) for nm, a in zip(odd, net.agents,
                                                                               strict=True)]
    d = ps.design(ps.Network(agents, net.L, name="paper-section-vi"), search=False,
                  throw=False)
    assert d.reference is None  # a name never decides behaviour
    paths = _report.write_outputs(d, tmp_path / "o")
    text = (tmp_path / "o" / "report.md").read_text()
    row = next(ln for ln in text.splitlines() if ln.startswith("| 1 | new"))
    assert row.startswith("| 1 | new line | 6 |")
    assert "\\$\\\\alpha\\$\\|x" in text and "\\*bold\\*" in text and "\\<b\\>" in text
    assert all(p.exists() for p in paths.values())
    data = json.loads((tmp_path / "o" / "design.json").read_text())
    assert data["agents"] == odd  # names kept exactly in the data


def test_figures_claim_only_what_is_true(tmp_path):
    net = ps.paper_network()
    r = ps.simulate(net, np.zeros((1, 2, 2)), 300, seed=1)   # no control: no sync
    assert not r.synchronized
    fig = r.plot_outputs(names=[a.name for a in net.agents])
    titles = [ax.get_title() for ax in fig.axes]
    assert any("not synchronized" in t for t in titles)
    assert not any("(synchronized)" in t for t in titles)


def test_useless_design_is_warned(quick_paper_design):
    d = quick_paper_design
    slow = _design.usefulness_warning(d)
    assert slow is None or "slowly" in slow
    from dataclasses import replace
    cert = d.certificate
    fake = replace(d, certificate=replace(cert, radius=replace(cert.radius, radius=0.999997)),
                   search=False)
    w = _design.usefulness_warning(fake)
    assert "very slowly" in w and "--no-search" in w
    assert "little practical use" in _report.report_markdown(fake, {})


def test_generate_writes_a_loadable_reproducible_spec(tmp_path, capsys):
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    assert main(["generate", "12", "--out", str(a), "--components", "2", "--seed", "5"]) == 0
    assert main(["generate", "12", "--out", str(b), "--components", "2", "--seed", "5"]) == 0
    assert a.read_text() == b.read_text()
    net = ps.load_network(a)
    assert net.n == 12 and len(ps.analyze_graph(net.L).components) == 2
    before = a.read_text()
    assert main(["generate", "12", "--out", str(a)]) == 2          # never overwrites
    assert a.read_text() == before
    assert main(["generate", "12", "--out", str(tmp_path / "c.toml"), "--family", "x"]) == 2
    assert main(["generate", "12", "--out", str(tmp_path / "d.toml"),
                 "--nonlinear", "saturation:abc"]) == 2


def test_design_progress_logs_stages(capsys):
    import logging

    log = logging.getLogger("phasesync")
    before = (list(log.handlers), log.level)
    d = ps.design(ps.paper_network(), search=False, throw=False, progress=True)
    err = capsys.readouterr().err
    assert d.outcome is ps.Outcome.CERTIFIED
    assert "analysing the graph" in err and "certifying" in err and "s]" in err
    assert (list(log.handlers), log.level) == before   # silent again afterwards


def test_every_numerical_range_is_drawn_segments_included(quick_paper_design):
    """Each agent's aligned range is a drawn line (a real segment too: P5 at mode 1), and
    each panel states the decisive comparison."""
    from phasesync import _plots

    d = quick_paper_design
    names = [a.name for a in d.network.agents]
    panels = []
    seg = np.diag([1.0, 3.0])  # Hermitian positive: its range is a real segment
    for w in d.network.omegas:
        K = d.aligner_as_applied(w, 0)
        mats = [(names[i], d.network.agents[i].persistent.residue(w) @ K) for i in range(5)]
        panels.append({"title": "t", "matrices": mats + [("segment", seg)], "beta": 1.15,
                       "max_phase": d.aligners.max_phase[(w, 0)]})
    fig = _plots.plot_aligned_ranges(panels)
    for ax in fig.axes[:2]:
        labels = [ln.get_label() for ln in ax.get_lines()]
        assert set(names) | {"segment"} <= set(labels)
        seg_line = next(ln for ln in ax.get_lines() if ln.get_label() == "segment")
        ys = seg_line.get_ydata()
        assert np.ptp(seg_line.get_xdata()) > 1.9 and np.ptp(ys) < 1e-9   # visible segment
        texts = " ".join(t.get_text() for t in ax.texts)
        assert "max |phase|" in texts and "allowed" in texts
    assert "\u03c0/4" in _plots.mode_text(np.pi / 4)


def test_a_large_graph_is_drawn_as_its_condensation_and_pattern():
    """Above GRAPH_NODES agents the graph figure is the component graph and the pattern of
    L in Frobenius order, built from the sparse entries: the image is L's pattern
    permuted, the arrows count the edges between components, and 10^4 agents draw with
    no dense copy of L (800 MB)."""
    import tracemalloc

    import networkx as nx

    from phasesync import _plots

    def graph(n, **kw):
        edges = ps.random_graph(n, seed=3, **kw)
        return ps.laplacian_matrix(ps._graph.adjacency_from_edges(edges, n=n), sparse=True)

    L = graph(_plots.GRAPH_NODES + 50, components=4)
    comps = ps.decompose(L).components
    fig = _plots.plot_graph(L, comps)
    assert len(fig.axes) == 2                       # not the node-by-node drawing
    order = np.concatenate(comps)
    pattern = (abs(sp.csr_matrix(L)[order][:, order]).toarray() > 0)
    assert np.array_equal(fig.axes[1].images[0].get_array(), pattern)
    rows, cols, _ = ps._graph.laplacian_edges(L)
    comp_of = _plots._component_of(L.shape[0], comps)
    G = nx.DiGraph((int(j), int(i)) for i, j in zip(rows, cols, strict=True))
    expect: dict = {}
    for u, v in G.edges:
        if comp_of[u] != comp_of[v]:
            key = (int(comp_of[u]), int(comp_of[v]))
            expect[key] = expect.get(key, 0) + 1
    assert _plots._between(rows, cols, comp_of, len(comps)) == expect and expect
    assert all(a < b for a, b in expect)             # Frobenius order: from earlier ones
    small = graph(_plots.GRAPH_NODES, components=2).toarray()    # dense input too
    assert len(_plots.plot_graph(small, ps.decompose(small).components).axes) == 1
    big = graph(10_000, components=3)
    big_comps = ps.decompose(big).components
    tracemalloc.start()
    fig = _plots.plot_graph(big, big_comps)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 100e6, peak
    assert fig.axes[1].images[0].get_array().shape == (_plots.PATTERN_CELLS,) * 2
    tree = graph(300, family="tree")
    fig = _plots.plot_graph(tree, ps.decompose(tree).components)
    assert "300 components" in fig.axes[0].get_title()     # their sizes, not 300 nodes
    _plots._plt().close("all")


def test_the_graph_summary_says_what_it_leaves_out():
    """A tester's findings on the summary view: repeated COO entries are one edge (they
    were counted twice), components that are not a partition of the agents are a
    one-line GraphError (they gave numpy's index errors), over LABELLED_PAIRS linked
    pairs the title says the counts are not labelled (they vanished without a word), the
    sizes histogram is linear and says how many components are single agents."""
    from phasesync import _plots
    from phasesync.errors import GraphError

    # a ring of 150 agents in COO form, the edge 0 -> 1 stored as two entries of -0.5
    n = 150
    ring = np.arange(n)
    rows = np.r_[ring, (ring + 1) % n, 1]
    cols = np.r_[ring, ring, 0]
    vals = np.r_[np.ones(n), -np.ones(n), 0.0]
    vals[n] = vals[-1] = -0.5                      # the edge 0 -> 1 (row 1, column 0)
    L = sp.coo_matrix((vals, (rows, cols)), shape=(n, n))
    r, c, w = ps._graph.laplacian_edges(L)
    assert r.size == n and np.all(w == 1.0)          # one edge of weight 1, not two of 0.5
    fig = _plots.plot_graph(L, [list(range(n))])
    assert f"{n} edges" in fig.axes[1].get_title()
    assert "in Frobenius order" in fig.axes[0].get_title()
    assert _plots.plot_graph(L, [set(range(n))]).axes[1].images   # a set is a component
    last = list(range(n - 1))
    for comps, says in (([last], "agent 149 is in none"),
                        ([list(range(n)), [3]], "agent 3 is in more than one"),
                        ([last + [n]], r"agent 150 is out of range \(0 to 149\)"),
                        ([last + [-1]], "agent -1 is out of range"),
                        ([last + [149.0]], "agent 149.0 is not an integer"),
                        ([list(range(n)), []], r"components\[1\] is empty"),
                        (list(range(n)), r"components\[0\]: a component is a list of "
                                         "agent indices, got 0"),
                        ([list(range(n)), None], "got None")):
        with pytest.raises(GraphError, match=says) as err:
            _plots.plot_graph(L, comps)
        assert "\n" not in str(err.value) and "np." not in str(err.value)
    with pytest.raises(GraphError, match="off-diagonal"):            # not a Laplacian
        _plots.plot_graph(-L, [list(range(n))])
    with pytest.raises(GraphError, match="square"):
        _plots.plot_graph(sp.coo_matrix((n + 1, n)), [list(range(n + 1))])
    # a split of the ring into halves is not its strongly connected components: drawn as
    # given, and said so (it was titled "in Frobenius order", with a root)
    halves = [list(range(75)), list(range(75, n))]
    title = _plots.plot_graph(L, halves).axes[0].get_title()
    assert "as given (not the strongly connected components" in title
    assert "root" not in title
    # 40 components of 4 agents (rings), each linked to every later one: 780 pairs
    k, m = 40, 4
    n = k * m
    rows, cols = [], []
    for a in range(k):
        for i in range(m):
            rows.append(a * m + (i + 1) % m)
            cols.append(a * m + i)
        for b in range(a + 1, k):
            rows.append(b * m)
            cols.append(a * m)
    A = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    L = sp.diags(np.asarray(A.sum(axis=1)).ravel()) - A
    comps = ps.decompose(L).components
    assert len(comps) == k
    fig = _plots.plot_graph(L, comps)
    title = fig.axes[0].get_title()
    assert "780 linked pairs" in title and "not labelled" in title
    labels = {t.get_text() for t in fig.axes[0].texts}
    assert {str(j) for j in range(k)} <= labels          # the indices, no counts to overlap
    assert "4 agents each" in title
    tree = ps.laplacian_matrix(ps._graph.adjacency_from_edges(
        ps.random_graph(300, seed=3, family="tree"), n=300), sparse=True)
    fig = _plots.plot_graph(tree, ps.decompose(tree).components)
    assert fig.axes[0].get_yscale() == "linear"
    assert "300 of a single agent" in fig.axes[0].get_title()
    assert list(fig.axes[0].get_xticks()) == [1]         # agent counts are whole numbers
    _plots._plt().close("all")


# -- a tester's untuned inputs (generate options, names, encodings, graph errors) -----------
@pytest.mark.parametrize("opts, says", [
    (["--m", "0"], "--m = 0 is out of range"),
    (["--m", "-2"], "--m = -2 is out of range"),
    (["--seed", "-1"], "--seed = -1 is out of range"),
    (["--m", "400"], "beyond the 64 MiB a spec may hold"),
    (["--m", "1"], None),  # a size the estimate allows
    (["--diversity", "nan"], "--diversity 'nan'"),
    (["--diversity", "-1"], "--diversity '-1'"),
    (["--diversity", "0.1,0.2,0.3"], "one per mode"),
    (["--nonlinear", "saturation:inf"], "--nonlinear 'saturation:inf': saturation: gain "
     "must be a finite number >= 0; got inf"),
    (["--nonlinear", "foo:0.1"], "--nonlinear 'foo:0.1': unknown nonlinearity kind 'foo'"),
    (["--family", "tree", "--components", "3"], "a tree of 37 agents has 37 components"),
    # a spec the loader refuses was written (exit 0), and a 250-digit seed was refused
    # for the network.name the user never gave
    (["--nonlinear", "mixed:1e308"], "--nonlinear 'mixed:1e308': the gain is beyond 1e+300"),
    (["--nonlinear", "saturation:nan"], "got nan"),
    (["--seed", str(10 ** 250)], "--seed = 1000"),
    (["--seed", str(2 ** 64 - 1)], None),
])
def test_generate_refuses_bad_options_as_bad_input(tmp_path, capsys, opts, says):
    """Bad option values are input errors (exit 2, one line), never internal errors (exit
    3: --m 0, --m -2 and --seed -1 were), and no spec is written; a size whose spec
    the loader would refuse (--m 200 wrote 129 MB in 59 s) is refused before drawing."""
    out = tmp_path / "g.toml"
    if says is None:
        assert main(["generate", "37", "--out", str(out)] + opts) == 0
        return
    assert main(["generate", "37", "--out", str(out)] + opts) == 2
    err = capsys.readouterr().err
    assert says in err and err.count("\n") == 1 and "internal" not in err
    assert not out.exists()


def test_generate_size_estimate_covers_the_written_spec(tmp_path):
    """The estimate that refuses sizes before drawing must not be below the spec written
    (44 bytes per residue entry was 2.6-7x low for small m: the per-agent part)."""
    from phasesync import _cli

    for n, m in ((200, 1), (200, 2), (30, 6)):
        out = tmp_path / f"g{n}-{m}.toml"
        assert main(["generate", str(n), "--m", str(m), "--out", str(out)]) == 0
        assert out.stat().st_size <= _cli._spec_estimate(n, m)


def test_generate_reports_the_components_it_made(tmp_path, capsys):
    """A tree has one component per agent (it said 3 and named itself c3); a network of
    fewer agents than the default 3 components gets one per agent instead of an error
    about an option the user never gave."""
    t = tmp_path / "t.toml"
    assert main(["generate", "37", "--family", "tree", "--seed", "3", "--out", str(t)]) == 0
    said = capsys.readouterr().out
    net = ps.load_network(t)
    n_comp = len(ps.analyze_graph(net.L).components)
    assert n_comp == 37 and "37 component(s)" in said and net.name.endswith("-c37-s3")
    one = tmp_path / "one.toml"
    assert main(["generate", "1", "--out", str(one)]) == 0
    assert ps.load_network(one).n == 1


def test_names_must_be_visible_and_nonempty(tmp_path, capsys):
    """An empty name showed as a blank in the report; 'P1' and 'P1' + U+200B passed as
    distinct names that print alike; U+202E reversed the report's text."""
    src = tmp_path / "s.toml"
    assert main(["generate", "4", "--components", "1", "--out", str(src)]) == 0
    text = src.read_text()
    assert 'name = "P1"' in text
    for bad, says in (("", "is empty or blank"), ("   ", "is empty or blank"),
                      ("P1 ", "begins or ends with whitespace"),
                      ("P1\u200b", "U+200B (ZERO WIDTH SPACE)"),
                      ("a\u202eb", "U+202E (RIGHT-TO-LEFT OVERRIDE)"),
                      ("x\u2028y", "U+2028")):
        spec = tmp_path / "bad.toml"
        spec.write_text(text.replace('name = "P1"', f'name = "{bad}"', 1), encoding="utf-8")
        capsys.readouterr()
        assert main(["analyze", str(spec)]) == 2
        err = capsys.readouterr().err
        assert "agents[0].name" in err and says in err and err.count("\n") == 1
    for good in ("Über P1 \U0001F680",  # visible unicode stays allowed, also
                 "\U0001F468\u200d\U0001F469\u200d\U0001F467",  # joined emoji,
                 "\U0001F468\U0001F3FB\u200d\u2695\ufe0f",  # with modifiers,
                 "P \U0001FAE8"):  # and code points newer than this Python's tables
        ok = tmp_path / "ok.toml"
        ok.write_text(text.replace('name = "P1"', f'name = "{good}"', 1), encoding="utf-8")
        assert ps.load_network(ok).agents[0].name == good
    for bad in ("a\u200db", "P1\u200d"):  # a joiner between letters or at the end hides
        spec = tmp_path / "bad.toml"
        spec.write_text(text.replace('name = "P1"', f'name = "{bad}"', 1), encoding="utf-8")
        with pytest.raises(ps.errors.SpecError, match="U\\+200D"):
            ps.load_network(spec)
    twin = tmp_path / "twin.toml"  # the same name, composed and decomposed (NFC): refused
    twin.write_text(text.replace('name = "P1"', 'name = "\u00e9"', 1)
                    .replace('name = "P2"', 'name = "e\u0301"', 1), encoding="utf-8")
    with pytest.raises(ps.errors.SpecError, match="is also the name of agents\\[0\\]"):
        ps.load_network(twin)
    form = tmp_path / "form.toml"  # an empty choice still lists the valid ones
    form.write_text(text.replace('form = "residues"', 'form = ""', 1), encoding="utf-8")
    with pytest.raises(ps.errors.SpecError, match="unknown value '' \\(one of"):
        ps.load_network(form)


def test_byte_order_mark_is_not_part_of_the_toml(tmp_path):
    """A spec saved with a UTF-8 byte-order mark failed as 'Invalid statement (at line 1,
    column 1)', the mark being invisible to its author."""
    src = tmp_path / "s.toml"
    assert main(["generate", "4", "--components", "1", "--out", str(src)]) == 0
    bom = tmp_path / "bom.toml"
    bom.write_bytes(b"\xef\xbb\xbf" + src.read_bytes())
    a, b = ps.load_network(src), ps.load_network(bom)
    assert a.name == b.name and np.array_equal(a.L, b.L)


def test_graph_errors_name_the_spec_file(tmp_path, capsys):
    """A graph without a spanning tree, or weights spanning 1e30, is found by the analysis
    and said without the file; now the spec's path leads the line (analyze and design)."""
    import tomllib

    src = tmp_path / "s.toml"
    assert main(["generate", "6", "--components", "2", "--seed", "4", "--out", str(src)]) == 0
    doc = tomllib.loads(src.read_text())
    nospan = dict(doc, graph={"edges": [e for e in doc["graph"]["edges"]
                                        if not (e[0] < 3 <= e[1])]})
    huge = dict(doc, graph={"edges": [[*doc["graph"]["edges"][0][:2], 1e30]]
                            + doc["graph"]["edges"][1:]})
    for d, says, cmds in ((nospan, "graph has no spanning tree", ("analyze", "design")),
                          (huge, "the edge weights span", ("design",))):
        spec = tmp_path / "bad.toml"
        ps.dump_network(ps.network_from_dict(d), spec)
        for cmd in ([c, str(spec)] + (["--no-figures", "--out", str(tmp_path / "o")]
                                      if c == "design" else []) for c in cmds):
            capsys.readouterr()
            assert main(cmd) == 2
            err = capsys.readouterr().err.splitlines()[-1]  # after the progress lines
            assert err.startswith(f"phasesync: error: {spec}: ") and says in err


def test_chosen_architecture_named_when_its_condition_fails(tmp_path, capsys):
    """--architecture uniform on a set too diverse for it said 'no architecture's
    condition holds' though only uniform was tried."""
    src = tmp_path / "s.toml"
    assert main(["generate", "8", "--components", "1", "--diversity", "3.1",
                 "--out", str(src)]) == 0
    capsys.readouterr()
    rc = main(["design", str(src), "--architecture", "uniform", "--no-figures",
               "--no-search", "--out", str(tmp_path / "o")])
    out = capsys.readouterr().out
    assert rc == 1 and "outcome: infeasible: the uniform condition does not hold" in out


def test_design_help_cites_the_right_theorems(capsys):
    """uniform is Theorem 2 and component-wise Theorem 1 (the help said 1/2 and 2)."""
    with pytest.raises(SystemExit):
        main(["design", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "all agents (Theorem 2)" in out and "strongly connected component (Theorem 1)" in out


def test_missing_glyphs_are_logged_not_warned(tmp_path, caplog):
    """An emoji in a name printed matplotlib's 'Glyph ... missing from font' warning with
    a source line on stderr; the figure is still written and the log says it once."""
    import logging
    import warnings

    from phasesync import _plots

    plt = _plots._plt()
    fig, ax = plt.subplots()
    ax.set_title("P1 \U0001F680")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any warning left would fail here
        with caplog.at_level(logging.INFO, logger="phasesync"):
            _plots._save(fig, tmp_path / "f.png")
    plt.close(fig)
    assert (tmp_path / "f.png").stat().st_size > 0
    assert any("no glyph in the font" in r.getMessage() and "f.png" in r.getMessage()
               for r in caplog.records)


def test_progress_bars_stay_out_of_a_log(tmp_path, monkeypatch, capsys):
    """stderr that is not a terminal (a log file, a pipe) gets the stage log lines but no
    tqdm bar: its carriage returns put a failure's line after the bar's text (a tester's
    ``grep -v it/s`` hid the error)."""
    import phasesync._design as D
    from phasesync.errors import PhaseSyncError

    def fail(*args, **kwargs):
        raise PhaseSyncError("planted failure in the gain search")

    monkeypatch.setattr(D, "_mode_scales", fail)
    assert main(["design", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "tuning the controllers and the gain" in err  # the log is there
    assert "\r" not in err and "it/s" not in err
    assert err.splitlines()[-1] == "phasesync: error: planted failure in the gain search"


def test_disagreement_legend_leaves_the_decay_visible():
    """The disagreement's legend lies below the axes, clear of every curve: inside,
    in the lower left, it covered the last third of the decay (the paper's network, a
    110-agent one), and "best" put it among the reference lines; a flat disagreement
    too."""
    from types import SimpleNamespace

    import matplotlib.pyplot as plt

    from phasesync._plots import plot_disagreement

    t = np.arange(400)
    decaying = SimpleNamespace(steps=t, disagreement=0.98 ** t, sync_step=342)
    flat = SimpleNamespace(steps=t, disagreement=1.0 + 0.1 * np.sin(t), sync_step=None)
    for res, entries in ((decaying, 4), (flat, 3)):  # curve, r^t, threshold (, settled)
        fig = plot_disagreement(res, labels=["nonlinear"], radius=0.98, level=1e-3)
        fig.canvas.draw()
        assert fig.axes[0].get_legend() is None and len(fig.legends) == 1
        box = fig.legends[0].get_window_extent()
        axes = fig.axes[0].get_tightbbox(fig.canvas.get_renderer())  # with its labels
        assert box.y1 <= axes.y0 and box.y0 >= 0, (box, axes)
        assert len(fig.legends[0].get_texts()) == entries
        plt.close(fig)


@pytest.mark.parametrize("names, where", [
    (["P1", "P1", "P3", "P4", "P5"], "agents[1].name: 'P1' is also the name of agents[0]"),
    (["\u00e9", "e\u0301", "P3", "P4", "P5"], "agents[1].name: 'e\u0301' is also the name "
     "of agents[0]"),  # the same letter, composed and decomposed (NFC)
    (["P1", "new\nline", "P3", "P4", "P5"], "agents[1].name: 'new\\nline' contains control"),
    (["P1", "P2", "  ", "P4", "P5"], "agents[2].name: '  ' is empty or blank"),
    (["P1", "P2", " P3", "P4", "P5"], "agents[2].name: ' P3' begins or ends with whitespace"),
    (["P1", "P2", "P3", "P\u200b4", "P5"], "agents[3].name: 'P\\u200b4' contains an invisible"),
    (["P1", "P2", "P3", "P4", "x" * 300], "agents[4].name: 'xxx"),
])
def test_python_networks_take_the_names_a_spec_takes(names, where):
    """A network built from Python refuses the names a spec refuses (a tester dumped such
    networks, and their specs did not load again): one line naming the agent."""
    net = ps.paper_network()
    agents = [ps.Agent(nm, a.persistent, a.nonlinear, a.x0) for nm, a in zip(names, net.agents,
                                                                             strict=True)]
    with pytest.raises(ps.errors.AgentError) as exc:
        ps.Network(agents, net.L)
    assert str(exc.value).startswith(where) and "\n" not in str(exc.value)


def test_a_state_space_agent_with_a_stable_part_round_trips_its_initial_state():
    """``x0`` of a state-space agent with a stable part is written in the coordinates of
    the realization as given (the persistent state alone was written: the spec did not
    load, and the stable part's state was lost); a stable part no spec form carries is
    refused rather than dropped."""
    a = ps.Agent.from_state_space("s", np.diag([1.0, 0.3]), [[1.0], [1.0]], [[2.0, 1.0]],
                                  x0=[0.5, 0.2])
    b = ps.Agent("r", ps.PersistentPart.from_residues({0.0: [[1.0]]}))
    net = ps.Network([a, b], [[1.0, -1.0], [-1.0, 1.0]])
    back = ps.loads_network(ps.dumps_network(net)).agents[0]
    assert np.allclose(back.x0, a.x0, rtol=0, atol=1e-15)
    assert np.allclose(back.stable.x0, a.stable.x0, rtol=0, atol=1e-15)
    odd = ps.Agent("odd", b.persistent, stable=a.stable)
    with pytest.raises(ps.errors.SpecError, match="'odd': a stable linear part beside"):
        ps.dumps_network(ps.Network([odd, b], net.L))


def _ring_with_weight(src, spec, w: str):
    """``src`` (a generated 4-agent spec) with its graph replaced by a directed ring of
    unit weights but edge 2's, ``w``, written to ``spec``."""
    edges = ", ".join(f"[{i}, {(i + 1) % 4}, {w if i == 2 else 1.0}]" for i in range(4))
    text = src.read_text()
    start = text.index("[graph]")
    end = text.index("\n[", start + 1)
    spec.write_text(text[:start] + f"[graph]\nedges = [{edges}]\n" + text[end:])
    return spec


def test_subnormal_weights_are_refused_where_they_are_given(tmp_path, capsys):
    # 5e-324 (one bit) made the analysis fail with 'left null vector is not positive',
    # naming no field; 1e-310 passed analyze and design then said 'weights span inf'
    src = tmp_path / "s.toml"
    assert main(["generate", "4", "--components", "1", "--out", str(src)]) == 0
    for w in ("5e-324", "1e-310"):
        spec = _ring_with_weight(src, tmp_path / f"w{w}.toml", w)
        capsys.readouterr()
        assert main(["analyze", str(spec)]) == 2
        err = capsys.readouterr().err
        assert "graph.edges[2]" in err and "smallest normal double" in err
        assert err.count("\n") == 1


def test_design_summary_line_shortens_long_lists(tmp_path, capsys):
    # a 15-agent tree has 15 components: the summary shows ten sizes and phases and the
    # count, not every one (a 300-agent tree printed 600 numbers on one line)
    spec = tmp_path / "tree.toml"
    assert main(["generate", "15", "--family", "tree", "--seed", "2", "--out", str(spec)]) == 0
    capsys.readouterr()
    assert main(["design", str(spec), "--out", str(tmp_path / "o"), "--no-figures",
                 "--no-search"]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("network"))
    assert line.count("... 15 in all]") == 2
    assert "[1, 1, 1, 1, 1, 1, 1, 1, 1, 1, ... 15 in all]" in line


def test_generate_refuses_an_empty_nonlinear_gain(tmp_path, capsys):
    """``--nonlinear saturation:`` (the gain left out after the colon) was taken as
    the default gain 0.01 without a word."""
    assert main(["generate", "5", "--nonlinear", "saturation:", "--out",
                 str(tmp_path / "s.toml")]) == 2
    err = capsys.readouterr().err
    assert "--nonlinear 'saturation:'" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "s.toml").exists()


def test_simulate_names_a_method_passed_uncalled():
    """``controllers_as_applied`` passed without calling it gave 'FIR taps must be a
    numeric array'."""
    net = ps.paper_network()
    d = ps.design(net, search=False, simulate_steps=20)
    with pytest.raises(ps.errors.ControllerError, match=r"call it: controllers_as_applied\(\)"):
        ps.simulate(net, d.controllers_as_applied, 10, groups=d.group_index)


def test_analyze_names_an_unresolved_bracket_and_why(capsys, tmp_path, monkeypatch):
    """An unresolved essential phase (a follower block above the LMI's size: Lemma 9's
    Perron bound, a wide bracket) was printed with its method and bracket only; a user
    could not tell it was unresolved. (An independent user's report.)"""
    import phasesync._essential as E

    spec = tmp_path / "net.toml"
    assert main(["generate", "30", "--components", "3", "--m", "1", "--family",
                 "small_world", "--seed", "3", "--out", str(spec)]) == 0
    capsys.readouterr()
    monkeypatch.setattr(E, "LMI_LIMIT", 1)
    assert main(["analyze", str(spec)]) == 0
    out = capsys.readouterr().out
    assert "perron-bound" in out
    assert "unresolved: Lemma 9's Perron-vector bound; the exact LMI infimum is computed " \
           "up to 1 agents" in out
    monkeypatch.setattr(E, "LMI_LIMIT", 500)
    assert main(["analyze", str(spec)]) == 0
    assert "unresolved" not in capsys.readouterr().out


def test_radius_near_one_is_written_as_one_minus_its_gap():
    """A certified design was printed as 'spectral radius 1.000000' (r = 1 - 5.2e-12)."""
    from phasesync._design import radius_text

    assert radius_text(1 - 5.2e-12) == "1 - 5.2e-12"
    assert radius_text(0.986176) == "0.986176"


def test_analyze_notes_what_design_refuses(tmp_path, capsys):
    """Weights spanning 1e20 were analysed without a word, and only ``design`` refused
    them (an independent user's report); ``analyze`` now says so."""
    src = tmp_path / "s.toml"
    assert main(["generate", "4", "--components", "1", "--out", str(src)]) == 0
    spec = _ring_with_weight(src, tmp_path / "wide.toml", "1e-20")
    capsys.readouterr()
    assert main(["analyze", str(spec)]) == 0
    out = capsys.readouterr().out
    assert "note: `phasesync design` refuses this network" in out
    assert "edge weights span 1.0e+20" in out
    assert main(["design", str(spec), "--out", str(tmp_path / "o"), "--no-figures"]) == 2
    assert "edge weights span 1.0e+20" in capsys.readouterr().err
    assert main(["analyze", str(src)]) == 0
    assert "refuses" not in capsys.readouterr().out


def test_report_table_rows_keep_their_cells_with_a_stable_part():
    """An agent with a stable linear part printed ``||.||_inf <= 0.6`` in its row: the
    unescaped bars split it into 10 cells under 6 headers (the H-inf and gain bounds
    vanished when rendered)."""
    import re

    import phasesync as ps
    from phasesync._report import report_markdown

    net = ps.loads_network('''
[network]
name = "stable part"
[graph]
edges = [[0, 1, 1.0], [1, 2, 2.0], [2, 0, 0.5]]
[[agents]]
name = "a|b"
[agents.persistent]
form = "residues"
modes = [{ omega = 0.0, residue = [[1.0]] }]
[[agents]]
name = "tf"
[agents.persistent]
form = "transfer_function"
terms = [{ num = [[[0.5]]], den = [1.0, -1.0] }, { num = [[[0.3]]], den = [1.0, -0.5] }]
[[agents]]
name = "c"
[agents.persistent]
form = "residues"
modes = [{ omega = 0.0, residue = [[2.0]] }]
[agents.nonlinear]
kind = "saturation"
gain = 0.05
''')
    assert net.agents[1].stable is not None
    d = ps.design(net, search=False, throw=False)
    text = report_markdown(d, {})
    lines = text.splitlines()
    head = next(k for k, s in enumerate(lines) if s.startswith("| # | agent |"))
    cells = lambda s: len(re.split(r"(?<!\\)\|", s)) - 2  # noqa: E731 - unescaped bars
    assert cells(lines[head]) == 6
    rows = lines[head + 2: head + 2 + net.n]
    assert [cells(r) for r in rows] == [6] * net.n, rows
    assert "H-inf norm <=" in rows[1]
