"""save -> resume restores networks, optimisers, replay buffers, counters and RNG states exactly."""
import random

import numpy as np
import pytest
import torch

from hrl import checkpoint as ckpt
from hrl.cli import train_main
from hrl.config import load_train_config
from hrl.options import OptionsTrainer
from hrl.trainer import SACTrainer


def _pendulum(out, total):
    return load_train_config({
        "kind": "sac", "seed": 3, "out_dir": str(out), "env": {"id": "Pendulum-v1"}, "total_steps": total,
        "checkpoint_every": 200, "progress": False,
        "ma": {"preset": "fast", "sac": {"batch_size": 32, "learning_starts": 100, "updates_per_step": 2,
                                          "policy_frequency": 2},
               "net": {"vector_fc": [], "trunk_fc": [32, 32], "normalize_vector": True}}})


def _assert_tree_equal(a, b, path="state"):
    if isinstance(a, dict):
        assert set(a) == set(b), f"{path}: keys differ"
        for k in a:
            _assert_tree_equal(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), f"{path}: lengths differ"
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_tree_equal(x, y, f"{path}[{i}]")
    elif isinstance(a, torch.Tensor):
        assert torch.equal(a, b), f"{path}: tensors differ"
    elif isinstance(a, np.ndarray):
        assert np.array_equal(a, b), f"{path}: arrays differ"
    elif isinstance(a, float) and np.isnan(a):
        assert np.isnan(b)
    elif isinstance(a, (int, float, str, bool, type(None))):
        assert a == b, f"{path}: {a} != {b}"


def test_save_restore_is_exact(tmp_path):
    tr = SACTrainer(_pendulum(tmp_path / "a", 400))
    tr.train()
    saved = tr.agent.state_dict()
    counters = dict(tr.counters)
    rng_after_save = ckpt.rng_state()
    # a fresh trainer (other seed-state), restored from the checkpoint
    torch.manual_seed(999), np.random.seed(999), random.seed(999)
    tr2 = SACTrainer(_pendulum(tmp_path / "a", 400))
    assert tr2.restore()
    _assert_tree_equal(saved, tr2.agent.state_dict())
    b1, b2 = tr.agent.buffer, tr2.agent.buffer
    assert (b1.ptr, b1.size, b1.added) == (b2.ptr, b2.size, b2.added) and b1.size == 400
    assert b1.rng.bit_generator.state == b2.rng.bit_generator.state
    assert tr2.counters["steps"] == counters["steps"] == 400 and tr2.counters["episodes"] == 2
    assert tr2.agent.n_updates == tr.agent.n_updates > 0
    assert tr2.agent.normalizer.count == tr.agent.normalizer.count > 0
    st = ckpt.rng_state()
    assert torch.equal(st["torch"], rng_after_save["torch"])
    assert np.array_equal(st["numpy"][1], rng_after_save["numpy"][1]) and st["python"] == rng_after_save["python"]
    # optimiser moments restored
    for s1, s2 in zip(tr.agent.critic_opt.state.values(), tr2.agent.critic_opt.state.values()):
        assert torch.equal(s1["exp_avg"], s2["exp_avg"]) and torch.equal(s1["exp_avg_sq"], s2["exp_avg_sq"])


def test_interrupted_run_continues_bit_identically(tmp_path):
    full = SACTrainer(_pendulum(tmp_path / "full", 600))
    full.train()
    part = SACTrainer(_pendulum(tmp_path / "part", 400))
    part.train()  # "killed" after its checkpoint at 400 steps
    resumed = SACTrainer(_pendulum(tmp_path / "part", 600))
    resumed.train(resume=True)
    assert resumed.counters["steps"] == 600
    _assert_tree_equal(full.agent.state_dict(), resumed.agent.state_dict())
    assert list(full.returns) == list(resumed.returns)


def test_options_trainer_resume_exact_at_pile_boundaries(tmp_path, tiny):
    kw = dict(checkpoint_every=3, high_level="mpa", train_ma=True, train_mpa=True,
              curriculum=[{"until_loadings": 0, "loadings_per_pile": 3, "max_generation": 0}])
    full = OptionsTrainer(load_train_config(tiny(tmp_path / "full", total_loadings=6, **kw)))
    full.train()
    OptionsTrainer(load_train_config(tiny(tmp_path / "part", total_loadings=3, **kw))).train()
    res = OptionsTrainer(load_train_config(tiny(tmp_path / "part", total_loadings=6, **kw)))
    res.train(resume=True)
    for name in ("ma", "mpa"):
        _assert_tree_equal(full.agents[name].state_dict(), res.agents[name].state_dict(), name)
    assert res.counters["loadings"] == 6 and res.counters["steps"] == full.counters["steps"]


def test_failed_save_keeps_the_previous_checkpoint(tmp_path, monkeypatch):
    path = tmp_path / "c" / "last.pt"
    ckpt.atomic_save({"v": 1}, path)

    def boom(obj, f, *a, **k):
        f.write(b"partial")
        raise OSError("disk full")
    monkeypatch.setattr(torch, "save", boom)
    with pytest.raises(OSError, match="disk full"):
        ckpt.atomic_save({"v": 2}, path)
    monkeypatch.undo()
    assert ckpt.load(path) == {"v": 1}
    assert [p.name for p in path.parent.iterdir()] == ["last.pt"]


def test_cli_refuses_to_overwrite_and_resumes(tmp_path, capsys):
    out = tmp_path / "cli"
    args = ["train_pendulum", "--out", str(out), "--no-progress", "total_steps=200", "checkpoint_every=200",
            "ma.sac.learning_starts=100", "ma.sac.updates_per_step=1"]
    assert train_main(args) == 0
    assert (out / "checkpoints" / "last.pt").is_file() and (out / "ma_policy.pt").is_file()
    assert (out / "summary.json").is_file() and list((out / "tb").iterdir())
    assert train_main(args) == 2  # exists: refuses without --resume
    assert "pass --resume" in capsys.readouterr().err
    assert train_main(args[:-2] + ["total_steps=400", "ma.sac.learning_starts=100", "--resume"]) == 0
    state = ckpt.load(out / "checkpoints" / "last.pt")
    assert state["counters"]["steps"] == 400 and state["counters"]["cpu_s"] > 0
    assert train_main(["train_pendulum", "--out", str(tmp_path / "x"), "nosuchkey=1"]) == 2
    assert "nosuchkey" in capsys.readouterr().err


def test_resume_with_changed_networks_names_the_problem(tmp_path):
    SACTrainer(_pendulum(tmp_path / "r", 200)).train()
    cfg = _pendulum(tmp_path / "r", 400)
    cfg.ma.net.vector_fc = [64, 64]
    before = (tmp_path / "r" / "checkpoints" / "last.pt").read_bytes()
    with pytest.raises(ValueError, match="agent 'ma' does not fit"):
        SACTrainer(cfg).train(resume=True)
    assert (tmp_path / "r" / "checkpoints" / "last.pt").read_bytes() == before
