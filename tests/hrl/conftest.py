import copy

import pytest
import torch

TINY_MA = {"preset": "fast",
           "sac": {"batch_size": 32, "learning_starts": 50, "buffer_size": 3000, "updates_per_step": 1,
                   "policy_frequency": 1},
           "net": {"image_fc": [32], "vector_fc": [32], "trunk_fc": [32]}}
TINY_MPA = {"preset": "fast",
            "sac": {"batch_size": 4, "learning_starts": 4, "buffer_size": 200, "updates_per_step": 2},
            "net": {"image_fc": [16], "vector_fc": [], "trunk_fc": [16]}}
TOY_ENV = {"id": "hrl.testing:make_toy_env", "kwargs": {"max_steps": 30}}


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)
    yield


@pytest.fixture
def tiny():
    """Factory of tiny options-trainer config mappings (the toy stand-in loading env)."""
    def make(out_dir, **kw):
        cfg = {"kind": "options", "seed": 0, "out_dir": str(out_dir), "env": copy.deepcopy(TOY_ENV),
               "progress": False, "log_every": 50, "ma": copy.deepcopy(TINY_MA), "mpa": copy.deepcopy(TINY_MPA)}
        cfg.update(kw)
        return cfg
    return make
