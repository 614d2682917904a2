"""`lhd soil`: each study runs at a small size and writes its summary, plots and rendering;
bad parameters are refused with a message naming them."""
import json

import pytest

from soil_mpm.cli import main

SMALL = {
    "collapse": ["--dx", "0.1", "--base-length", "0.4", "--t-max", "0.6"],
    "repose": ["--dx", "0.1", "--height", "0.4", "--t-max", "0.6"],
    "hydrostatic": ["--dx", "0.1", "--height", "0.6", "--t-max", "0.8"],
    "blade": ["--dx", "0.1", "--depth", "0.2", "--speed", "0.4"],
}
PLOT = {"collapse": "profile.png", "repose": "profile.png", "hydrostatic": "stress.png", "blade": "force.png"}


@pytest.mark.parametrize("study", list(SMALL))
def test_study_writes_summary_plots_and_rendering(study, tmp_path, capsys):
    out = tmp_path / study
    assert main([study, *SMALL[study], "--out", str(out), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "measured" in printed and "reference" in printed
    s = json.loads((out / "summary.json").read_text())
    assert s["study"] == study and s["dx"] == pytest.approx(0.1)
    assert s["figures"] and all(isinstance(f["measured"], (int, float)) or f["measured"] is None for f in s["figures"])
    for name in (PLOT[study], "particles.png", "particles.ply"):
        assert (out / name).stat().st_size > 1000, name
    if study == "blade":
        assert s["figures"][0]["reference"] > 0  # the FEE's horizontal force
        assert len(s["result"]["travel_m"]) == len(s["result"]["force_history_n"]) > 3
    if study == "hydrostatic":
        assert len(s["result"]["sigma_zz_pa"]) >= 1


@pytest.mark.parametrize("args, name", [
    (["collapse", "--friction", "95"], "--friction"),
    (["blade", "--rake", "10"], "--rake"),
    (["hydrostatic", "--cohesion", "-5"], "--cohesion"),
    (["repose", "--dx", "0.0"], "--dx"),
    (["collapse", "--dx", "0.5", "--base-length", "0.4"], "--dx"),
    (["collapse", "--preset", "nosuchpreset"], "--preset"),
])
def test_bad_parameters_are_refused_naming_them(args, name, tmp_path, capsys):
    assert main([*args, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert name in err, err
    assert not (tmp_path / "summary.json").exists()


def test_unknown_study_is_an_argparse_error(capsys):
    with pytest.raises(SystemExit) as e:
        main(["avalanche"])
    assert e.value.code == 2
    assert "avalanche" in capsys.readouterr().err
