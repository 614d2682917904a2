"""`lhd eval`: the paper's protocol on the toy stand-in with a scripted ALC stand-in and with SAC checkpoints."""
import csv
import json

import numpy as np
import pytest

from hrl.cli import eval_main
from hrl.config import load_eval_config
from hrl.evaluate import evaluate, metrics

TOY = "hrl.testing:make_toy_env"
ALC = "py:hrl.testing:make_toy_alc"


def _recs(path):
    return [json.loads(line) for line in open(path / "loadings.jsonl")]


def test_eval_writes_table_and_figures(tmp_path):
    from lhd_taichi.cli import main as lhd  # through the `lhd` command's dispatcher
    out = tmp_path / "ev"
    rc = lhd(["eval", "--env", TOY, "--ma", ALC, "--positions", "random", "--loadings", "45", "--out", str(out),
                    "--no-progress"])
    assert rc == 0
    for f in ("metrics.md", "metrics.csv", "summary.json", "mass_scatter.png", "mass_by_sequence.png",
              "positions_per_pile.png"):
        assert (out / f).is_file() and (out / f).stat().st_size > 0, f
    recs = _recs(out)
    assert len(recs) == 45
    # the protocol: sequences of 20 cycling through the four initial piles, position 1..20 in the sequence
    assert [r["pile"] for r in recs[::20]] == ["convex", "concave", "left_skewed"]
    assert [r["position_in_sequence"] for r in recs[:21]] == list(range(1, 21)) + [1]
    md = (out / "metrics.md").read_text()
    assert "| all loadings | 45 |" in md and "Productivity [t/s]" in md and "Failure" in md
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    assert [r["subset"] for r in rows] == ["all", "completed"]
    m = metrics(recs)
    mass = np.array([r["mass"] for r in recs]) / 1000
    assert float(rows[0]["mass_t_mean"]) == pytest.approx(mass.mean(), rel=1e-5)
    assert m["failure_pct"] == pytest.approx(100 * np.mean([r["failure"] for r in recs]))
    assert 0 < m["all/mass_t/mean"] < 17.5


def test_eval_resumes_and_matches_an_uninterrupted_run(tmp_path):
    cfg = dict(env={"id": TOY}, ma=ALC, positions="random", loadings=45, progress=False)
    full = tmp_path / "full"
    evaluate(load_eval_config(None, dict(cfg, out_dir=str(full))))
    cut = tmp_path / "cut"
    evaluate(load_eval_config(None, dict(cfg, out_dir=str(cut), loadings=33)))
    lines = open(cut / "loadings.jsonl").read().splitlines()
    assert len(lines) == 33
    with open(cut / "loadings.jsonl", "w") as f:  # a run killed mid-write: a torn last line
        f.write("\n".join(lines[:30]) + "\n" + lines[30][:17])
    evaluate(load_eval_config(None, dict(cfg, out_dir=str(cut))))
    a, b = _recs(full), _recs(cut)
    assert len(b) == 45
    assert a == b  # the cut sequence is rerun from its fresh pile: same records as without the interruption


def test_the_pile_image_is_rendered_only_for_a_position_controller_that_reads_it(tmp_path, monkeypatch):
    import sys
    from hrl import testing
    calls = []  # renders asked for by the evaluation itself (the toy renders its own observation too)
    real = testing.ToyLoadingEnv.position_observation

    def counted(self):
        if sys._getframe(1).f_code.co_filename.endswith("evaluate.py"):
            calls.append(1)
        return real(self)
    monkeypatch.setattr(testing.ToyLoadingEnv, "position_observation", counted)
    cfg = dict(env={"id": TOY}, ma=ALC, loadings=5, progress=False)
    evaluate(load_eval_config(None, dict(cfg, positions="random", out_dir=str(tmp_path / "r"))))
    assert not calls  # random targets: no render
    evaluate(load_eval_config(None, dict(cfg, positions="fixed:0.5", out_dir=str(tmp_path / "f"))))
    assert not calls and len(_recs(tmp_path / "r")) == len(_recs(tmp_path / "f")) == 5
    from hrl.controllers import RandomPosition
    monkeypatch.setattr(RandomPosition, "reads_image", True)  # as before 18 Dec: the image rendered for nothing
    evaluate(load_eval_config(None, dict(cfg, positions="random", out_dir=str(tmp_path / "r2"))))
    assert len(calls) == 5 and _recs(tmp_path / "r2") == _recs(tmp_path / "r")  # rendered, the same loadings


def test_eval_refuses_a_different_evaluation_in_the_same_dir(tmp_path):
    out = tmp_path / "ev"
    evaluate(load_eval_config(None, dict(env={"id": TOY}, ma=ALC, positions="random", loadings=5,
                                         out_dir=str(out), progress=False)))
    before = (out / "loadings.jsonl").read_text()
    rc = eval_main(["--env", TOY, "--ma", ALC, "--positions", "fixed:0.0", "--loadings", "5", "--out", str(out),
                    "--no-progress"])
    assert rc == 2
    assert (out / "loadings.jsonl").read_text() == before


def test_bad_controller_specs_name_the_problem(tmp_path):
    base = dict(env={"id": TOY}, loadings=2, progress=False)
    with pytest.raises(ValueError, match="unknown loading controller spec 'bogus"):
        evaluate(load_eval_config(None, dict(base, ma="bogus:x", out_dir=str(tmp_path / "a"))))
    with pytest.raises(ValueError, match="outside the target range"):
        evaluate(load_eval_config(None, dict(base, ma=ALC, positions="fixed:9.0", out_dir=str(tmp_path / "b"))))
    with pytest.raises(FileNotFoundError, match="missing.pt"):
        evaluate(load_eval_config(None, dict(base, ma="sac:" + str(tmp_path / "missing.pt"), out_dir=str(tmp_path / "c"))))


def test_eval_of_sac_checkpoints(tmp_path, tiny):
    from hrl.config import load_train_config
    from hrl.options import OptionsTrainer
    run = tmp_path / "run"
    OptionsTrainer(load_train_config(tiny(run, total_loadings=3, checkpoint_every=3, high_level="mpa",
                                          train_ma=True, train_mpa=True))).train()
    out = tmp_path / "ev"
    rc = eval_main(["--env", TOY, "--ma", f"sac:{run}", "--positions", f"mpa:{run / 'mpa_policy.pt'}",
                    "--loadings", "4", "--out", str(out), "--no-progress"])
    assert rc == 0
    recs = _recs(out)
    assert len(recs) == 4
    # the positions are the MPA's: its deterministic choice on the fresh convex pile's image
    # (the first loading of the sequence), and all inside the env's target range
    from hrl.controllers import load_sac_agent
    from hrl.testing import make_toy_env
    toy = make_toy_env()
    toy.reset_pile(pile_shape="convex", max_generation=0)
    yr = toy.target_y_range
    agent = load_sac_agent(str(run / "mpa_policy.pt"), "mpa", "cpu")
    a = float(agent.act(agent.encode(toy.position_observation()), deterministic=True)[0])
    y0 = yr[0] + (min(max(a, -1.0), 1.0) + 1.0) / 2.0 * (yr[1] - yr[0])  # action [-1, 1] -> target y [m]
    assert recs[0]["pile"] == "convex" and recs[0]["target_y"] == pytest.approx(y0, abs=1e-6)
    assert all(yr[0] <= r["target_y"] <= yr[1] for r in recs)
    assert (out / "positions_per_pile.png").is_file()


def test_compare_puts_controllers_side_by_side(tmp_path):
    """`lhd compare`: the table's means are the evaluations' own, with energy per tonne and the paper's rows."""
    from lhd_taichi.cli import main as lhd
    for name, pos in (("scripted", "fixed:0.0"), ("random", "random")):
        assert lhd(["eval", "--env", TOY, "--ma", ALC, "--positions", pos, "--loadings", "8",
                    "--out", str(tmp_path / name), "--no-progress"]) == 0
    out = tmp_path / "cmp"
    assert lhd(["compare", f"S={tmp_path / 'scripted'}", f"R={tmp_path / 'random'}", "--out", str(out)]) == 0
    md = (out / "table.md").read_text()
    for f in ("mass_scatter.png", "mass_by_sequence.png", "positions_per_pile.png"):
        assert (out / f).stat().st_size > 0
    recs = _recs(tmp_path / "random")
    mass = np.array([r["mass"] for r in recs]) / 1000
    e_per_t = sum(r["energy"] for r in recs) / 1e6 / mass.sum()
    row = next(line for line in md.splitlines() if line.startswith("| R |"))
    assert f"{mass.mean():.2f} ± {mass.std():.2f}" in row and f"{e_per_t:.3f}" in row
    assert "| A (paper) | 13.2 ± 1.8" in md
    assert "| R | convex | 8 |" in md  # per initial pile (8 loadings: the first sequence)
    assert lhd(["compare", "nonsense", "--out", str(out)]) == 2
    assert lhd(["compare", f"X={tmp_path / 'missing'}", "--out", str(out)]) == 2
    assert lhd(["compare", f"S={tmp_path / 'scripted'}", "--baseline", "Q", "--out", str(out)]) == 2


def test_compare_pairs_loadings_with_the_same_targets(tmp_path):
    """`lhd compare --baseline`: differences loading by loading, only where pile and target coincide."""
    from lhd_taichi.cli import main as lhd
    for name, pos, seed in (("r1", "random", 7), ("r2", "random", 7), ("fixed", "fixed:0.0", 7)):
        assert lhd(["eval", "--env", TOY, "--ma", ALC, "--positions", pos, "--loadings", "6", "--seed", str(seed),
                    "--out", str(tmp_path / name), "--no-progress"]) == 0
    # the same plan but every second record's mass changed: the differences are those changes
    recs = _recs(tmp_path / "r2")
    for i, r in enumerate(recs):
        r["mass"] += 1000.0 * (i % 2)
    with open(tmp_path / "r2" / "loadings.jsonl", "w") as f:
        f.write("".join(json.dumps(r) + "\n" for r in recs))
    out = tmp_path / "cmp"
    assert lhd(["compare", f"R1={tmp_path / 'r1'}", f"R2={tmp_path / 'r2'}", f"F={tmp_path / 'fixed'}",
                "--baseline", "R1", "--out", str(out), "--no-paper"]) == 0
    res = json.loads((out / "table.json").read_text())["paired"]["differences"]
    d = np.array([1.0 * (i % 2) for i in range(6)])
    assert res["R2"]["n_pairs"] == 6
    assert res["R2"]["mass_t"]["mean"] == pytest.approx(d.mean())
    assert res["R2"]["mass_t"]["se"] == pytest.approx(d.std(ddof=1) / np.sqrt(6))
    assert res["R2"]["energy_MJ"]["mean"] == pytest.approx(0.0, abs=1e-12)
    # fixed positions aim elsewhere than the random ones: no pair
    assert res["F"]["n_common"] == 6 and res["F"]["n_pairs"] == 0
    md = (out / "table.md").read_text()
    assert "| R2 | 6 of 6 | +0.500 ± 0.224" in md and "| F | 0 of 6 (other targets)" in md
