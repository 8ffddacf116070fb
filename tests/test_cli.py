from phasesync.cli import main


def test_analyze_prints_components_and_discrepancy(capsys):
    assert main(["analyze"]) == 0
    out = capsys.readouterr().out
    assert "agents [0, 1, 2]" in out and "agents [3]" in out and "agents [4]" in out
    assert "0.420534" in out and "0.3614" in out and "lower bound" in out
