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
