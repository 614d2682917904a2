"""The contract of docs/hrl.md against lhd_taichi's real MuckingEnv class, on its kinematic test double
(tests/env/fake_world.py, not physics): options trainer, ALC and edge-position evaluation, SAC eval."""
import os
import sys

import pytest

FAKE_DIR = os.path.join(os.path.dirname(__file__), "..", "env")
if not os.path.exists(os.path.join(FAKE_DIR, "fake_world.py")):
    pytest.skip("lhd_taichi's test double (tests/env/fake_world.py) is not there", allow_module_level=True)


def make_fake_mucking_env(config="env", overrides=None):
    sys.path.insert(0, FAKE_DIR)
    from fake_world import FakeWorld
    from lhd_taichi.config import load_env_config
    from lhd_taichi.envs import MuckingEnv
    cfg = load_env_config(config, overrides)
    return MuckingEnv(cfg, world=FakeWorld(cfg))


ENV = {"id": "test_contract_lhd:make_fake_mucking_env",
       "kwargs": {"overrides": {"max_duration": 1.5, "pile": {"loadings_per_pile": 1000000}}}}


@pytest.fixture(autouse=True)
def _importable():
    sys.path.insert(0, os.path.dirname(__file__))
    yield


def test_options_and_eval_on_lhd_taichi_env(tmp_path, tiny):
    from hrl.config import load_eval_config, load_train_config
    from hrl.evaluate import evaluate
    from hrl.options import OptionsTrainer
    run = tmp_path / "run"
    tr = OptionsTrainer(load_train_config(tiny(run, env=ENV, total_loadings=3, checkpoint_every=3,
                                               high_level="mpa", train_ma=True, train_mpa=True,
                                               curriculum=[{"loadings_per_pile": 2, "max_generation": 1}])))
    r = tr.train()
    assert r["loadings"] == 3 and len(tr.mpa.buffer) == 3
    assert tr.yrange == (-2.5, 2.5)  # the env's target_y_range
    assert [k.name for k in tr.ma.codec.images] == ["depth"] and tr.ma.codec.vector_dim > 0
    for ma, pos in (("alc", "edge"), (f"sac:{run}", f"mpa:{run}")):
        out = tmp_path / f"ev_{pos.split(':')[0]}"
        m = evaluate(load_eval_config(None, {"env": ENV, "ma": ma, "positions": pos, "loadings": 2,
                                             "out_dir": str(out), "progress": False}))
        assert m["n_all"] == 2 and (out / "metrics.md").is_file() and (out / "mass_scatter.png").is_file()


def test_eval_set_overrides_the_env_config(tmp_path, capsys):
    """`lhd eval CONFIG --set KEY=VALUE`: merged into the config's env overrides (the rest kept), recorded in the
    evaluation's meta, and a key EnvConfig does not have is refused by name."""
    import json

    import yaml

    from hrl.cli import eval_main
    cfg = tmp_path / "ev.yaml"
    cfg.write_text(yaml.safe_dump({"env": ENV, "ma": "alc", "positions": "random", "loadings": 2}))
    out = tmp_path / "ev"
    assert eval_main([str(cfg), "--set", "max_duration=1.0", "--out", str(out), "--no-progress"]) == 0
    over = json.loads((out / "eval_meta.json").read_text())["env"]["kwargs"]["overrides"]
    assert over == {"max_duration": 1.0, "pile": {"loadings_per_pile": 1000000}}
    recs = [json.loads(line) for line in open(out / "loadings.jsonl")]
    assert len(recs) == 2 and all(r["duration"] <= 1.0 + 1e-9 for r in recs)
    rc = eval_main([str(cfg), "--set", "max_durration=1.0", "--out", str(tmp_path / "bad"), "--no-progress"])
    assert rc == 2 and "max_durration" in capsys.readouterr().err
