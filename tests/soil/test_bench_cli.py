"""`lhd bench soil`'s command line: bad input is named before any pile is built or any kernel compiled."""
import pytest

from soil_mpm.bench import main


def test_a_wrong_soil_override_is_named(capsys):
    assert main(["--set", "resolution.cfll=0.6"]) == 2
    err = capsys.readouterr().err
    assert "cfll" in err and "cfl" in err


def test_an_impossible_cfl_is_named(capsys):
    assert main(["--set", "resolution.cfl=0.95"]) == 2
    assert "'cfl' must be in (0, 0.9]" in capsys.readouterr().err


def test_an_override_without_a_value_is_refused():
    with pytest.raises(SystemExit):
        main(["--set", "resolution.cfl"])


def test_a_repeat_below_one_is_refused(capsys):
    with pytest.raises(SystemExit):
        main(["--repeat", "0"])
    assert "--repeat must be >= 1" in capsys.readouterr().err
