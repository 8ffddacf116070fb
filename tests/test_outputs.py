"""Output folders: checked before any work, written whole or not at all, nothing lost."""

import os
import shutil

import pytest

from phasesync import _cli, _report
from phasesync._examples import paper_spec_path
from phasesync._outputs import MARKER, OutputError, check_out_dir, output_folder


@pytest.fixture()
def no_design(monkeypatch):
    """Fail loudly if a run starts the design (the output check must come first)."""
    def boom(*a, **k):
        raise AssertionError("design started before the output folder was checked")
    monkeypatch.setattr("phasesync._design.design", boom)


def run(argv, capsys):
    code = _cli.main(argv)
    err = capsys.readouterr().err
    return code, err


def test_spec_inside_out_is_refused(tmp_path, capsys, no_design):
    out = tmp_path / "out"
    out.mkdir()
    spec = out / "report.md"
    shutil.copy(paper_spec_path(), spec)
    (out / MARKER).write_text("")
    code, err = run(["design", str(spec), "--out", str(out)], capsys)
    assert code == 2 and "holds the input" in err
    assert spec.read_text() == paper_spec_path().read_text()


def test_existing_file_symlink_empty_name_refused(tmp_path, capsys, no_design):
    f = tmp_path / "afile"
    f.write_text("keep me")
    for target, words in [(str(f), "existing file"), ("", "empty")]:
        code, err = run(["design", "--out", target], capsys)
        assert code == 2 and words in err and err.count("\n") == 1
    real = tmp_path / "real"
    real.mkdir()
    link = tmp_path / "link"
    link.symlink_to(real)
    code, err = run(["design", "--out", str(link)], capsys)
    assert code == 2 and "symlink" in err
    assert f.read_text() == "keep me"


def test_foreign_folder_is_not_overwritten(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("precious")
    with pytest.raises(OutputError, match=r"did not write \('notes.txt'\)"):
        check_out_dir(out)
    assert (out / "notes.txt").read_text() == "precious"
    (out / "a.txt").write_text("")
    with pytest.raises(OutputError, match=r"\('a.txt' and 1 more\)"):
        check_out_dir(out)


def test_failure_mid_write_keeps_previous_folder(tmp_path):
    out = tmp_path / "run"
    with output_folder(out) as tmp:
        (tmp / "design.json").write_text("first")
    with pytest.raises(RuntimeError), output_folder(out) as tmp:
        (tmp / "design.json").write_text("second")
        raise RuntimeError("crash while writing")
    assert (out / "design.json").read_text() == "first"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # no temp folder left


def test_second_run_replaces_its_own_folder(tmp_path, quick_paper_design):
    out = tmp_path / "run"
    d = quick_paper_design
    first = _report.write_outputs(d, out, figures=True)
    assert any(p.name.endswith(".png") for p in first.values())
    paths = _report.write_outputs(d, out, figures=False)  # the figures of the first go
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted([MARKER, "design.json", "report.md"])
    assert all(os.path.exists(p) for p in paths.values())


def test_a_rerun_refuses_files_the_user_added(tmp_path, quick_paper_design, capsys):
    """An independent user's notes.txt and sub/y, added to an output folder after a run,
    were deleted by the next run (exit 0, no word): the folder is replaced as a whole, so
    a file phasesync did not write there is refused, as in a foreign folder."""
    out = tmp_path / "run"
    d = quick_paper_design
    _report.write_outputs(d, out, figures=False)
    assert "design.json" in (out / MARKER).read_text()  # the marker lists what it wrote
    (out / "notes.txt").write_text("precious")
    (out / "sub").mkdir()
    (out / "sub" / "y").write_text("mine")
    with pytest.raises(OutputError, match=r"holds 'notes.txt' and 1 more, which phasesync "
                                          "did not write"):
        _report.write_outputs(d, out, figures=False)
    code, err = run(["design", "--out", str(out), "--no-figures"], capsys)
    assert code == 2 and err.count("\n") == 1 and "notes.txt" in err
    assert (out / "notes.txt").read_text() == "precious" and (out / "sub" / "y").exists()
    # a marker of an earlier version lists nothing: its design files may go, others not
    (out / "notes.txt").unlink()
    shutil.rmtree(out / "sub")
    (out / MARKER).write_text("written by phasesync; a later run replaces this folder\n")
    (out / "graph.png").write_bytes(b"")
    _report.write_outputs(d, out, figures=False)
    (out / MARKER).write_text("written by phasesync; a later run replaces this folder\n")
    (out / "keep.csv").write_text("1")
    with pytest.raises(OutputError, match="'keep.csv'"):
        check_out_dir(out)


def test_the_current_folder_is_refused(tmp_path, quick_paper_design, capsys, monkeypatch,
                                       no_design):
    """``--out .`` replaced the folder the user stood in (the shell left in a deleted
    folder), then failed with a bare "[Errno 2] No such file or directory", exit 2."""
    here = tmp_path / "work" / "here"
    here.mkdir(parents=True)
    monkeypatch.chdir(here)
    for target in (".", str(here), "..", str(tmp_path)):
        code, err = run(["design", "--out", target], capsys)
        assert code == 2 and err.count("\n") == 1 and "current folder" in err, err
        with pytest.raises(OutputError, match="current folder"):
            _report.write_outputs(quick_paper_design, target, figures=False)
    assert here.is_dir() and os.path.samefile(os.getcwd(), here)
    assert check_out_dir("sub") == here / "sub"  # a folder inside it is fine


def test_symlink_inside_output_is_not_followed(tmp_path, quick_paper_design):
    out = tmp_path / "run"
    victim = tmp_path / "victim.txt"
    victim.write_text("untouched")
    with output_folder(out) as tmp:
        (tmp / "design.json").write_text("{}")
        (tmp / "report.md").write_text("")
    (out / "report.md").unlink()
    (out / "report.md").symlink_to(victim)   # planted between runs
    d = quick_paper_design
    _report.write_outputs(d, out, figures=False)
    assert victim.read_text() == "untouched"
    assert not (out / "report.md").is_symlink()


def test_the_output_folder_gets_the_umask_mode(tmp_path):
    import os
    import stat

    old = os.umask(0o022)
    try:
        with output_folder(tmp_path / "run") as tmp:
            (tmp / "a.txt").write_text("x")
        assert stat.S_IMODE((tmp_path / "run").stat().st_mode) == 0o755  # not mkdtemp's 0700
        os.umask(0o077)
        with output_folder(tmp_path / "run2"):
            pass
        assert stat.S_IMODE((tmp_path / "run2").stat().st_mode) == 0o700
    finally:
        os.umask(old)


def test_os_errors_name_the_flag_and_the_path(tmp_path, capsys, no_design):
    """An independent user's "[Errno 36] File name too long", "--out '.' exists" for an
    empty name, and "the folder does not exist" for a folder that is a file."""
    afile = tmp_path / "afile"
    afile.write_text("")
    long = str(tmp_path / ("a" * 300))
    cases = [(["generate", "5", "--out", ""], "--out is empty"),
             (["generate", "5", "--out", str(afile / "x.toml")], "is a file, not a folder"),
             (["generate", "5", "--out", long + ".toml"], "File name too long"),
             (["design", "--out", str(afile / "sub")], "is a file, not a folder"),
             (["design", "--out", long], "File name too long")]
    for argv, words in cases:
        code, err = run(argv, capsys)
        assert code == 2 and err.count("\n") == 1 and words in err, (argv, err)
        assert "[Errno" not in err and "--out" in err
    assert afile.read_text() == ""


def test_library_writers_raise_the_projects_errors(tmp_path, quick_paper_design):
    """write_outputs(network, dir) raised AttributeError, write_outputs(d, 5) TypeError,
    dump_network into a missing folder FileNotFoundError, a figure with an unknown
    extension ValueError; OutputError lived in a private module only."""
    import matplotlib.pyplot as plt

    import phasesync as ps
    from phasesync import errors
    from phasesync._plots import save_figure

    assert errors.OutputError is OutputError and issubclass(OutputError, errors.PhaseSyncError)
    d = quick_paper_design
    with pytest.raises(errors.PhaseSyncError, match="needs a Design"):
        _report.write_outputs(d.network, tmp_path / "a")
    with pytest.raises(OutputError, match="must be a path"):
        _report.write_outputs(d, 5)
    with pytest.raises(OutputError, match="cannot write the spec"):
        ps.dump_network(d.network, tmp_path / "missing" / "x.toml")
    fig = plt.figure()
    try:
        for bad in (tmp_path / "missing" / "f.png", tmp_path / "f.nosuchformat"):
            with pytest.raises(OutputError, match="cannot save the figure"):
                save_figure(fig, bad)
    finally:
        plt.close(fig)
    assert not (tmp_path / "a").exists()


def test_a_failed_design_has_no_taps_to_apply(infeasible_design):
    """taps_as_applied(0) on a design whose conditions fail raised IndexError."""
    from phasesync.errors import DesignError

    d = infeasible_design
    assert d.controllers == () and d.outcome.label == "infeasible"
    with pytest.raises(DesignError, match="has no controllers"):
        d.taps_as_applied(0)


def test_a_path_through_the_folder_itself_keeps_the_previous_output(tmp_path,
                                                                     quick_paper_design):
    """``--out r/../r`` passed the checks, then the run moved ``r`` aside, found no
    ``r/..`` any more, and failed: the previous output sat in a hidden folder."""
    d = quick_paper_design
    out = tmp_path / "r"
    _report.write_outputs(d, out, figures=False)
    paths = _report.write_outputs(d, str(out) + "/../r", figures=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]  # nothing hidden left
    assert all(p.exists() and p.parent == out for p in paths.values())


@pytest.mark.parametrize("case", ["empty marker", "old marker", "binary marker",
                                  "folder of a listed name", "marker is a folder"])
def test_a_rerun_refuses_what_a_marker_does_not_vouch_for(tmp_path, quick_paper_design,
                                                          case):
    """A tester's user files deleted by a rerun: a user's .png beside an empty, old or
    unreadable marker (any .png counted as phasesync's), a folder named report.md, and a
    marker that was a folder."""
    d = quick_paper_design
    out = tmp_path / "m"
    _report.write_outputs(d, out, figures=False)
    mine = out / "my_plot.png"
    if case == "empty marker":
        (out / MARKER).write_text("")
    elif case == "old marker":
        (out / MARKER).write_text("written by phasesync; a later run replaces this folder\n")
    elif case == "binary marker":
        (out / MARKER).write_bytes(b"\xff\xfe")
    elif case == "folder of a listed name":
        (out / "report.md").unlink()
        (out / "report.md").mkdir()
        mine = out / "report.md" / "mine.txt"
    else:
        (out / MARKER).unlink()
        (out / MARKER).mkdir()
        mine = out / MARKER / "x"
    mine.write_text("mine")
    with pytest.raises(OutputError):
        _report.write_outputs(d, out, figures=False)
    assert mine.read_text() == "mine"


def test_bad_arguments_of_the_writers_are_the_projects_errors(tmp_path, quick_paper_design):
    """A tester's: inputs="t.toml" read as its characters ("holds the input 't'"),
    inputs=None or [3] a TypeError, dump_network(net, None or 3 or "") a TypeError or
    ": cannot write the spec (Is a directory)", dumps_network of a non-Network an
    AttributeError, a figure with path=5 an AttributeError."""
    import matplotlib.pyplot as plt

    import phasesync as ps
    from phasesync._plots import save_figure
    from phasesync.errors import PhaseSyncError

    d = quick_paper_design
    spec = tmp_path / "t.toml"
    spec.write_text("")
    _report.write_outputs(d, tmp_path / "out", figures=False, inputs=str(spec))  # one path
    for bad in (None, [3]):
        with pytest.raises(PhaseSyncError, match="inputs must be paths"):
            _report.write_outputs(d, tmp_path / "out2", figures=False, inputs=bad)
    for bad in (None, 3, "", "  "):
        with pytest.raises(OutputError, match="path must be a file name"):
            ps.dump_network(d.network, bad)
    with pytest.raises(PhaseSyncError, match="needs a Network"):
        ps.dumps_network("not a network")
    fig = plt.figure()
    try:
        with pytest.raises(OutputError, match="must be a file name"):
            save_figure(fig, 5)
    finally:
        plt.close(fig)
