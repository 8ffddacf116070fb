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
    _report.write_outputs(d, out, figures=False)
    (out / "stale.txt").write_text("from an older run")
    (out / "stale.txt").rename(out / "old-output.png")
    paths = _report.write_outputs(d, out, figures=False)
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted([MARKER, "design.json", "report.md"])
    assert all(os.path.exists(p) for p in paths.values())


def test_symlink_inside_output_is_not_followed(tmp_path, quick_paper_design):
    out = tmp_path / "run"
    victim = tmp_path / "victim.txt"
    victim.write_text("untouched")
    with output_folder(out) as tmp:
        (tmp / "design.json").write_text("{}")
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
