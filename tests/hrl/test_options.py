"""The options trainer end to end on the toy stand-in: the paper's three stages and the curriculum."""
import numpy as np
import pytest

from hrl.config import load_train_config, ConfigError
from hrl.options import OptionsTrainer


def test_curriculum_lessons_and_pile_cadence(tmp_path, tiny):
    raw = tiny(tmp_path / "s1", total_loadings=14, checkpoint_every=100, curriculum=[
        {"until_loadings": 6, "loadings_per_pile": 3, "max_generation": 0},
        {"until_loadings": 10, "loadings_per_pile": 2, "max_generation": 1},
        {"until_loadings": 0, "loadings_per_pile": 4, "max_generation": 2}])
    raw["ma"]["sac"]["learning_starts"] = 10**9  # no updates: this test is about the pile schedule
    tr = OptionsTrainer(load_train_config(raw))
    calls = []
    orig = tr.env.unwrapped.reset_pile

    def spy(**kw):
        calls.append((tr.counters["loadings"], kw["max_generation"]))
        return orig(**kw)
    tr.env.unwrapped.reset_pile = spy
    tr.train()
    # pile replaced at loadings 0, 3 (lesson 0: 3 per pile), 6, 8 (lesson 1: 2 per pile), 10 (lesson 2: 4)
    assert calls == [(0, 0), (3, 0), (6, 1), (8, 1), (10, 2)]
    assert tr.lesson()[0] == 2
    # generations: piles of generation 1 exist only after 10 loadings from one pile; none here
    assert set(tr.env.unwrapped.pool) == {0}


def test_three_stages_end_to_end(tmp_path, tiny):
    curriculum = [{"until_loadings": 4, "loadings_per_pile": 2, "max_generation": 0},
                  {"until_loadings": 0, "loadings_per_pile": 3, "max_generation": 1}]
    # stage 1: MA alone, random targets
    s1 = OptionsTrainer(load_train_config(tiny(tmp_path / "s1", total_loadings=8, checkpoint_every=4,
                                               high_level="random", train_ma=True, train_mpa=False,
                                               curriculum=curriculum)))
    r1 = s1.train()
    assert r1["loadings"] == 8 and r1["ma_updates"] > 0 and len(s1.ma.buffer) == r1["steps"]
    assert (tmp_path / "s1" / "ma_policy.pt").is_file() and (tmp_path / "s1" / "checkpoints" / "last.pt").is_file()
    assert list((tmp_path / "s1" / "tb").iterdir())
    # stage 2: MPA with the MA frozen
    raw2 = tiny(tmp_path / "s2", total_loadings=10, checkpoint_every=5, high_level="mpa", train_ma=False,
                train_mpa=True, init_ma=str(tmp_path / "s1" / "ma_policy.pt"))
    raw2["ma"]["net"]["image_fc"] = [64, 64]  # ignored: an initialised agent keeps its file's network shapes
    s2 = OptionsTrainer(load_train_config(raw2))
    for k, v in s1.ma.actor.state_dict().items():
        assert np.array_equal(v.numpy(), s2.ma.actor.state_dict()[k].numpy()), k
    frozen = {k: v.clone() for k, v in s2.ma.actor.state_dict().items()}
    r2 = s2.train()
    assert r2["ma_updates"] == 0 and len(s2.ma.buffer) == 0 and r2["mpa_updates"] > 0
    for k, v in frozen.items():
        assert np.array_equal(v.numpy(), s2.ma.actor.state_dict()[k].numpy()), f"frozen MA changed: {k}"
    # one SMDP transition per loading, reward l*s, never terminal (pile replacement truncates)
    buf = s2.mpa.buffer
    assert len(buf) == 10 and buf.terminated[:10].sum() == 0
    assert np.all(buf.rewards[:10] >= 0) and np.all(buf.rewards[:10] <= 1)
    assert buf.obs["img:obs"].dtype == np.uint8
    # stage 3: both together, from stage 1's full checkpoint and stage 2's MPA
    s3 = OptionsTrainer(load_train_config(tiny(tmp_path / "s3", total_loadings=6, checkpoint_every=3,
                                               high_level="mpa", train_ma=True, train_mpa=True,
                                               init_ma=str(tmp_path / "s1" / "checkpoints" / "last.pt"),
                                               init_mpa=str(tmp_path / "s2" / "mpa_policy.pt"))))
    for k, v in s1.ma.critics.state_dict().items():
        assert np.array_equal(v.numpy(), s3.ma.critics.state_dict()[k].numpy()), k
    r3 = s3.train()
    assert r3["ma_updates"] > 0 and r3["mpa_updates"] > 0 and r3["loadings"] == 6


def test_bad_configs_name_the_problem(tmp_path, tiny):
    with pytest.raises(ConfigError, match="train_mpa needs high_level"):
        load_train_config(tiny(tmp_path, total_loadings=1, high_level="random", train_mpa=True))
    with pytest.raises(ConfigError, match="bogus"):
        load_train_config(tiny(tmp_path, total_loadings=1, bogus=3))
    with pytest.raises(ConfigError, match="unknown preset 'nope'"):
        load_train_config(tiny(tmp_path, total_loadings=1, ma={"preset": "nope"}))
    with pytest.raises(ConfigError, match="batch_sz"):
        load_train_config(tiny(tmp_path, total_loadings=1, ma={"preset": "fast", "sac": {"batch_sz": 3}}))


def test_rlpd_prior_buffer_from_a_controller(tmp_path, tiny):
    cfg = tiny(tmp_path / "rlpd", total_loadings=3, checkpoint_every=10, prior_controller="py:hrl.testing:make_toy_alc",
               prior_loadings=3)
    cfg["ma"]["sac"]["prior_fraction"] = 0.5
    cfg["ma"]["sac"]["prior_buffer_size"] = 500
    tr = OptionsTrainer(load_train_config(cfg))
    tr.train()
    assert len(tr.ma.prior) > 0
    b = tr.ma.sample_batch()
    assert b["actions"].shape[0] == tr.ma.sac.batch_size


def test_mpa_over_a_frozen_scripted_loading_controller(tmp_path, tiny):
    """ma_controller: the MPA trained above a scripted MA (e.g. the ALC) instead of a SAC MA."""
    tr = OptionsTrainer(load_train_config(tiny(tmp_path / "alc", total_loadings=6, checkpoint_every=6,
                                               high_level="mpa", train_ma=False, train_mpa=True,
                                               ma_controller="py:hrl.testing:make_toy_alc")))
    r = tr.train()
    assert "ma" not in tr.agents and r["mpa_updates"] > 0 and len(tr.mpa.buffer) == 6
    with pytest.raises(ConfigError, match="ma_controller"):
        load_train_config(tiny(tmp_path, total_loadings=1, ma_controller="alc", train_ma=True))


def test_bc_pretraining_imitates_the_prior_controller(tmp_path, tiny):
    """pretrain_updates: behaviour cloning on the prior buffer brings the deterministic actor close to the
    scripted controller's actions (an untrained actor is far from them), and a resumed run does not repeat it."""
    import numpy as np
    import torch
    cfg = tiny(tmp_path / "bc", total_loadings=1, checkpoint_every=10, prior_controller="py:hrl.testing:make_toy_alc",
               prior_loadings=6, pretrain_updates=0)
    cfg["ma"]["sac"].update(prior_fraction=0.5, prior_buffer_size=1000, bc_weight=0.4)
    untrained = OptionsTrainer(load_train_config(cfg))
    untrained.fill_prior()

    def bc_error(tr):
        b = untrained.ma.prior.sample(256)
        with torch.no_grad():
            _, _, det = tr.ma.actor.sample(tr.ma._inputs(b["obs"]))
        return float(((det.numpy() - b["actions"]) ** 2).sum(-1).mean())

    cfg["pretrain_updates"] = 600
    cfg["out_dir"] = str(tmp_path / "bc2")
    tr = OptionsTrainer(load_train_config(cfg))
    tr.train()
    assert tr.counters["pretrain_updates"] == 600 and tr.pretrained["ma"]
    before, after = bc_error(untrained), bc_error(tr)
    assert after < 0.25 * before, (before, after)
    # the clone's spread fits its error: its sampled actions stay near the controller's (an entropy bonus in
    # pre-training once drove sigma to a near-uniform spread, and the first online loadings failed on it)
    b = untrained.ma.prior.sample(256)
    with torch.no_grad():
        sampled, _, _ = tr.ma.actor.sample(tr.ma._inputs(b["obs"]))
    assert float(((sampled.numpy() - b["actions"]) ** 2).sum(-1).mean()) < 0.5 * before
    # resume: the offline phase is not run again
    cfg["total_loadings"] = 2
    tr2 = OptionsTrainer(load_train_config(cfg))
    n_updates = None
    tr2.restore()
    n_updates = tr2.ma.n_updates
    tr2.pretrain()
    assert tr2.ma.n_updates == n_updates and tr2.pretrained["ma"]
    assert np.isfinite(after)


def test_pretrain_without_a_prior_is_refused(tmp_path, tiny):
    with pytest.raises(ConfigError, match="pretrain_updates needs a prior"):
        load_train_config(tiny(tmp_path / "x", total_loadings=1, pretrain_updates=10))
    cfg = tiny(tmp_path / "y", total_loadings=1)
    cfg["ma"]["sac"]["bc_weight"] = -1.0
    with pytest.raises(ConfigError, match="bc_weight"):
        load_train_config(cfg)


def test_init_ma_full_continues_an_agent_with_its_buffers(tmp_path, tiny):
    """Controller A's start: the MA takes the earlier run's whole state (buffers, optimisers), the MPA is new."""
    first = OptionsTrainer(load_train_config(tiny(tmp_path / "b", total_loadings=3, checkpoint_every=3)))
    first.train()
    n = len(first.ma.buffer)
    cfg = tiny(tmp_path / "a", total_loadings=1, checkpoint_every=5, high_level="mpa", train_mpa=True,
               init_ma=str(tmp_path / "b" / "checkpoints" / "last.pt"), init_ma_full=True)
    a = OptionsTrainer(load_train_config(cfg))
    assert len(a.ma.buffer) == n > 0 and a.ma.n_updates == first.ma.n_updates and a.pretrained["ma"]
    a.train()
    assert len(a.ma.buffer) > n and len(a.mpa.buffer) == 1
    with pytest.raises(ConfigError, match="init_ma_full needs init_ma"):
        load_train_config(tiny(tmp_path / "c", total_loadings=1, init_ma_full=True))


def test_mpa_learns_first_from_a_scripted_position_rule(tmp_path, tiny):
    """mpa_prior_controller: the first loadings' positions are the rule's and go to the MPA's prior buffer; then
    behaviour cloning pulls the MPA's choice towards the rule's (a fixed position here)."""
    import torch
    cfg = tiny(tmp_path / "a", total_loadings=6, checkpoint_every=10, high_level="mpa", train_mpa=True,
               mpa_prior_controller="fixed:1.5", mpa_prior_loadings=4, mpa_pretrain_updates=600)
    cfg["mpa"]["sac"].update(prior_fraction=0.5, prior_buffer_size=50, bc_weight=0.4)
    tr = OptionsTrainer(load_train_config(cfg))
    ys = []
    orig = tr.run_loading

    def spy(bar=None):
        rec = orig(bar)
        ys.append(rec["target_y"])
        return rec
    tr.run_loading = spy
    tr.train()
    assert ys[:4] == pytest.approx([1.5] * 4, abs=1e-5)
    assert len(tr.mpa.prior) == 4 and len(tr.mpa.buffer) == 2
    assert tr.counters["mpa_pretrain_updates"] == 600 and tr.pretrained["mpa"]
    img = tr.mpa.encode(tr.env.unwrapped.position_observation())
    a = float(tr.mpa.act(img, deterministic=True)[0])
    from hrl.envs import to_target
    assert abs(to_target(a, tr.yrange) - 1.5) < 0.5, to_target(a, tr.yrange)
    with pytest.raises(ConfigError, match="mpa_prior_controller needs"):
        load_train_config(tiny(tmp_path / "b", total_loadings=1, high_level="mpa", train_mpa=True,
                               mpa_prior_controller="edge", mpa_prior_loadings=2))


def test_dagger_rounds_put_every_step_with_its_label_in_the_prior_buffer(tmp_path, tiny):
    cfg = tiny(tmp_path / "d", total_loadings=1, checkpoint_every=10, prior_controller="py:hrl.testing:make_toy_alc",
               prior_loadings=2, pretrain_updates=20, dagger_rounds=2, dagger_loadings=2, dagger_beta=0.5)
    cfg["ma"]["sac"].update(prior_fraction=0.5, prior_buffer_size=1000, learning_starts=10_000)
    tr = OptionsTrainer(load_train_config(cfg))
    tr.fill_prior()
    n_prior = len(tr.ma.prior)
    tr.pretrain()
    c = tr.counters
    assert c["dagger_round"] == 2 and c["dagger_loadings"] == 4 and c["pretrain_updates"] == 60
    assert len(tr.ma.prior) - n_prior == c["dagger_steps"] and len(tr.ma.buffer) == 0
    n = len(tr.ma.prior)
    acted = np.all(tr.ma.prior.actions[:n] == tr.ma.prior.labels[:n], axis=1)
    assert acted.sum() > 0 and (~acted).sum() > 0  # both the expert and the MA acted; every row keeps its label
    with pytest.raises(ConfigError, match="dagger_beta"):
        load_train_config({**cfg, "dagger_beta": 0.0})


def test_a_cpu_hour_budget_stops_the_run_and_holds_across_resumes(tmp_path, tiny):
    raw = tiny(tmp_path / "cpu", total_loadings=50, checkpoint_every=1, max_cpu_hours=1e-9)
    raw["ma"]["sac"]["learning_starts"] = 10**9
    r = OptionsTrainer(load_train_config(raw)).train()
    # the budget is checked before every loading; the set-up alone spent more than 3.6 us
    assert r["loadings"] == 0 and r["cpu_s"] > 3600 * 1e-9
    raw["max_cpu_hours"] = r["cpu_s"] / 3600 + 1e-9  # what was spent: a resume adds no loading (CPU summed)
    assert OptionsTrainer(load_train_config(raw)).train(resume=True)["loadings"] == 0
    raw["max_cpu_hours"] = 0.0  # no limit: the loadings budget decides
    raw["total_loadings"] = 3
    assert OptionsTrainer(load_train_config(raw)).train(resume=True)["loadings"] == 3
    with pytest.raises(ConfigError, match="budgets must be >= 0"):
        load_train_config(tiny(tmp_path, total_loadings=1, max_cpu_hours=-1.0))


def test_policy_snapshots_along_the_run(tmp_path, tiny):
    """policy_snapshot_every: the policies at every N loadings are kept (snapshots/ma_policy_L<n>.pt) and load as
    controllers; they differ along a learning run (the last checkpoint is not always the one to ship)."""
    from hrl.controllers import load_loading_controller
    tr = OptionsTrainer(load_train_config(tiny(tmp_path / "s", total_loadings=6, checkpoint_every=3,
                                               policy_snapshot_every=2)))
    tr.train()
    snaps = sorted((tmp_path / "s" / "snapshots").glob("ma_policy_L*.pt"))
    assert [p.name for p in snaps] == ["ma_policy_L2.pt", "ma_policy_L4.pt", "ma_policy_L6.pt"]
    import torch
    a2, a6 = (torch.load(p, weights_only=False)["actor"] for p in (snaps[0], snaps[-1]))
    assert any(not torch.equal(a2[k], a6[k]) for k in a2), "the policy did not change between loadings 2 and 6"
    ctl = load_loading_controller(f"sac:{snaps[-1]}")
    assert callable(ctl.act)
    with pytest.raises(ConfigError, match="policy_snapshot_every"):
        load_train_config(tiny(tmp_path / "b", total_loadings=1, policy_snapshot_every=-1))
