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

import phasesync as ps  # noqa: E402
from phasesync import _report  # noqa: E402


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
    odd = ["$\\alpha$|x", "new\nline", "*bold*", "<b>", "`tick`"]
    agents = [ps.Agent(nm, a.persistent, a.nonlinear, a.x0) for nm, a in zip(odd, net.agents,
                                                                               strict=True)]
    d = ps.design(ps.Network(agents, net.L, name="paper-section-vi"), search=False,
                  throw=False)
    assert d.reference is None  # a name never decides behaviour
    paths = _report.write_outputs(d, tmp_path / "o")
    text = (tmp_path / "o" / "report.md").read_text()
    row = next(ln for ln in text.splitlines() if ln.startswith("| 1 | new"))
    assert row.startswith("| 1 | new line | 6 |")  # the newline did not break the table row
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
    slow = _report.usefulness_warning(d)
    assert slow is None or "slowly" in slow
    from dataclasses import replace
    cert = d.certificate
    fake = replace(d, certificate=replace(cert, radius=replace(cert.radius, radius=0.999997)),
                   search=False)
    w = _report.usefulness_warning(fake)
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
