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
