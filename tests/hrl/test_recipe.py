"""The learning-from-a-teacher recipe (docs/hrl.md 2.1-2.3): residual RL, the sigma floor, DAgger labels,
simulator-error loadings kept out of the buffers, pre-training without the entropy term, the switch to RL,
RLPD's critic ensemble, the MPA image without the loader. Each test checks a property that the code before
issue 12 did not have (and fails without it)."""
import copy
import os
import sys

import numpy as np
import pytest
import torch
from gymnasium import spaces

from hrl.config import AgentConfig, ConfigError, load_agent_preset, load_train_config
from hrl.options import OptionsTrainer
from hrl.sac import SAC
from hrl.teacher import Teacher, TeacherWrapper
from hrl.testing import ToyAlc, ToyLoadingEnv

TOY_TEACHER = "py:hrl.testing:make_toy_alc"
ENV_TESTS = os.path.join(os.path.dirname(os.path.dirname(__file__)), "env")


def _fake_env(**over):
    """The real MuckingEnv on the kinematic test double of the world (tests/env/fake_world.py)."""
    if ENV_TESTS not in sys.path:
        sys.path.insert(0, ENV_TESTS)
    from fake_world import FakeWorld
    from lhd_taichi.config import load_env_config
    from lhd_taichi.envs import MuckingEnv
    cfg = load_env_config("env", over)
    return MuckingEnv(cfg, world=FakeWorld(cfg), seed=0)


def _residual_agent(obs_space, act_space, zero=True):
    cfg = load_agent_preset("fast")
    cfg.net = copy.deepcopy(cfg.net)
    cfg.net.image_fc, cfg.net.vector_fc, cfg.net.trunk_fc = [16], [16], [16]
    cfg.net.zero_init_mean = zero
    cfg.sac.buffer_size = cfg.sac.batch_size
    return SAC(obs_space, act_space, cfg, seed=3)


# ---- residual RL ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("extras", [[], ["alc_action", "alc_phase", "alc_dig_time", "alc_force", "alc_ground_speed"]])
def test_zero_residual_reproduces_the_alc_exactly(extras):
    from lhd_taichi.alc import ALC
    # the ALC alone
    env = _fake_env(max_duration=6.0)
    alc = ALC().bind(env)
    obs, _ = env.reset(seed=5, options={"target_y": 0.7, "reset_pile": True, "pile_shape": "convex"})
    alc.reset(0.7)
    ref, done = [], False
    while not done:
        a = alc.act(obs)
        ref.append(a)
        obs, _, te, tr, _ = env.step(a)
        done = te or tr
    # the residual MA at the start of training (zero-initialised mean), deterministic
    env2 = _fake_env(max_duration=6.0)
    w = TeacherWrapper(env2, Teacher("alc", env2.action_space, beta=0.5, extras=extras))
    agent = _residual_agent(w.observation_space, w.action_space)
    obs, _ = w.reset(seed=5, options={"target_y": 0.7, "reset_pile": True, "pile_shape": "convex"})
    got, done = [], False
    while not done:
        res = agent.act(agent.encode(obs), deterministic=True)
        assert np.all(res == 0.0)
        obs, _, te, tr, info = w.step(res)
        got.append(info["executed_action"])
        done = te or tr
    assert len(got) == len(ref) > 10
    assert np.array_equal(np.array(got), np.array(ref))
    # the phase the ALC was in is observed; and a non-zero residual does change the action
    if extras:
        assert set(extras) <= set(w.observation_space.spaces) and obs["alc_phase"].sum() == 1.0
    assert not np.array_equal(w.teacher.compose(np.ones(4, np.float32)), w.teacher.a)


def test_a_shipped_residual_ma_brings_its_teacher(tmp_path, tiny):
    """`lhd eval --ma sac:RUN` of a residual MA acts as the teacher plus its (here zero) residual."""
    from hrl.controllers import load_loading_controller
    raw = tiny(tmp_path / "r", total_loadings=1, teacher=TOY_TEACHER, residual_beta=0.3, ma_obs_extras=["alc_action"])
    raw["ma"]["net"]["zero_init_mean"] = True
    raw["ma"]["sac"]["learning_starts"] = 10**9
    tr = OptionsTrainer(load_train_config(raw))
    tr.pretrained["ma"] = True  # act with the policy (the zero residual), not random warm-up actions
    tr.train()
    ctl = load_loading_controller(f"sac:{tmp_path / 'r'}")
    alc = ToyAlc()
    for who in (ctl, alc):
        env = ToyLoadingEnv(max_steps=30)  # the same pile for both
        obs, _ = env.reset(seed=9, options={"target_y": -1.0})
        if hasattr(who, "bind"):
            who.bind(env)
        who.reset(-1.0)
        acts, done = [], False
        while not done:
            a = who.act(obs)
            acts.append(np.asarray(a, np.float32))
            obs, _, te, trn, _ = env.step(a)
            done = te or trn
        if who is ctl:
            first = acts
    assert np.array_equal(np.array(first), np.array(acts))


def test_paper_observation_is_untouched_without_extras(tmp_path, tiny):
    plain = OptionsTrainer(load_train_config(tiny(tmp_path / "p", total_loadings=1)))
    assert set(plain.ma.obs_space.spaces) == {"depth", "lidar", "scalars"} and plain.teacher is None
    labelled = OptionsTrainer(load_train_config(tiny(tmp_path / "l", total_loadings=1, teacher=TOY_TEACHER)))
    assert set(labelled.ma.obs_space.spaces) == {"depth", "lidar", "scalars"}
    extra = OptionsTrainer(load_train_config(tiny(tmp_path / "e", total_loadings=1, teacher=TOY_TEACHER,
                                                  ma_obs_extras=["alc_action"])))
    assert set(extra.ma.obs_space.spaces) == {"depth", "lidar", "scalars", "alc_action"}
    with pytest.raises(ValueError, match="alc_phase"):  # the toy teacher has no phase feature
        OptionsTrainer(load_train_config(tiny(tmp_path / "x", total_loadings=1, teacher=TOY_TEACHER,
                                              ma_obs_extras=["alc_phase"])))


def test_excluded_keys_leave_the_ma_observation_and_ship_with_the_policy(tmp_path, tiny):
    """ma_obs_exclude: the MA sees no image (its networks have no image encoder), a shipped residual MA applies
    the same exclusion and acts as its teacher, and an unknown key is named."""
    from hrl.controllers import load_loading_controller
    raw = tiny(tmp_path / "nx", total_loadings=1, teacher=TOY_TEACHER, residual_beta=0.3,
               ma_obs_extras=["alc_action"], ma_obs_exclude=["depth"])
    raw["ma"]["net"]["zero_init_mean"] = True
    raw["ma"]["sac"]["learning_starts"] = 10**9
    tr = OptionsTrainer(load_train_config(raw))
    assert set(tr.ma.obs_space.spaces) == {"lidar", "scalars", "alc_action"} and not tr.ma.codec.images
    tr.pretrained["ma"] = True
    tr.train()
    ctl = load_loading_controller(f"sac:{tmp_path / 'nx'}")
    assert ctl.teacher.exclude == ["depth"]
    # what the env must render for it (observe_only): unknown while the teacher may read anything
    assert getattr(ctl.teacher.ctl, "observation_keys", None) is None and ctl.observation_keys is None
    ctl.teacher.ctl.observation_keys = ()  # a teacher that reads no observation (lhd's ALC)
    assert ctl.observation_keys == ("lidar", "scalars")
    env = ToyLoadingEnv(max_steps=20)
    obs, _ = env.reset(seed=3, options={"target_y": 0.5})
    ctl.bind(env)
    ctl.reset(0.5)
    alc = ToyAlc()
    alc.reset(0.5)
    for _ in range(20):
        a = ctl.act(obs)
        assert np.array_equal(a, np.asarray(alc.act(obs), np.float32))  # a zero residual: the teacher's action
        obs, _, te, trn, _ = env.step(a)
        if te or trn:
            break
    with pytest.raises(ValueError, match=r"ma_obs_exclude \['camera'\]"):
        OptionsTrainer(load_train_config(tiny(tmp_path / "bad", total_loadings=1, teacher=TOY_TEACHER,
                                              ma_obs_exclude=["camera"])))
    with pytest.raises(ConfigError, match="need a teacher"):
        load_train_config(tiny(tmp_path / "nt", total_loadings=1, ma_obs_exclude=["depth"]))


# ---- sigma floor ---------------------------------------------------------------------------------------------
def _bc_sigma(sigma_min):
    env = ToyLoadingEnv()
    cfg = load_agent_preset("fast")
    cfg.net.image_fc, cfg.net.vector_fc, cfg.net.trunk_fc = [16], [16], [16]
    cfg.sac.prior_fraction, cfg.sac.batch_size, cfg.sac.buffer_size = 0.5, 64, 64
    cfg.sac.sigma_min = sigma_min
    agent = SAC(env.observation_space, env.action_space, cfg, seed=0)
    alc = ToyAlc()
    obs, _ = env.reset(seed=0, options={"target_y": 0.0})
    alc.reset(0.0)
    codes = []
    for _ in range(200):
        a = alc.act(obs)
        nxt, r, te, tr, _ = env.step(a)
        agent.prior.add(agent.encode(obs), a, r, agent.encode(nxt), te)
        codes.append(agent.encode(obs))
        obs = nxt
        if te or tr:
            obs, _ = env.reset(options={"target_y": 0.0})
            alc.reset(0.0)
    for _ in range(200):  # behaviour cloning of mean and sampled action: it drives sigma down
        agent.pretrain_update()
    for _ in range(50):   # and online updates
        agent.buffer.add(codes[0], np.zeros(4, np.float32), 0.0, codes[1], False)
    for _ in range(50):
        agent.update()
    return min(float(agent.sigma(c).min()) for c in codes)


def test_sigma_never_falls_below_its_floor():
    assert _bc_sigma(0.1) >= 0.1
    assert _bc_sigma(None) < 0.1  # the pressure is real: without the floor cloning pushes sigma below it


# ---- DAgger keeps every label; the switch to RL ----------------------------------------------------------------
def test_dagger_keeps_every_label_and_switch_to_rl(tmp_path, tiny):
    raw = tiny(tmp_path / "d", total_loadings=1, prior_controller=TOY_TEACHER, prior_loadings=1,
               pretrain_updates=5, dagger_rounds=2, dagger_loadings=2, dagger_beta=0.5,
               actor_lr_after_pretrain=1e-5)
    raw["ma"]["sac"].update(prior_fraction=0.5, bc_weight=0.4)
    raw["ma"]["net"]["normalize_vector"] = True
    tr = OptionsTrainer(load_train_config(raw))
    labels = []
    real = ToyAlc.act

    def spy(self, obs):
        a = real(self, obs)
        labels.append(np.array(a, np.float32))
        return a
    ToyAlc.act = spy
    try:
        tr.fill_prior()
        tr.pretrain()
    finally:
        ToyAlc.act = real
    c, prior = tr.counters, tr.ma.prior
    n = len(prior)
    assert n == c["prior_steps"] + c["dagger_steps"] == len(labels)
    assert prior.has_label[:n].all()
    assert np.array_equal(prior.labels[:n], np.array(labels))
    mine = ~np.all(prior.actions[:n] == prior.labels[:n], axis=1)
    assert mine.sum() > 0  # the MA's own steps are in it, with the expert's label
    # the switch: a fresh actor optimiser at the small lr, the normaliser frozen
    assert tr.ma.actor_opt.param_groups[0]["lr"] == 1e-5 and not tr.ma.actor_opt.state
    count = float(tr.ma.normalizer.count)
    tr.run_loading()
    assert tr.ma.normalizer_frozen and float(tr.ma.normalizer.count) == count


# ---- a simulator error adds nothing ---------------------------------------------------------------------------
def test_a_loading_with_a_simulator_error_adds_nothing_to_any_buffer(tmp_path, tiny):
    raw = tiny(tmp_path / "s", total_loadings=3, high_level="mpa", train_mpa=True,
               prior_controller=TOY_TEACHER, prior_loadings=2)
    raw["env"]["kwargs"]["sim_error_loadings"] = [1, 3]  # prior loading 1, online loading 1 (env loading 3)
    raw["ma"]["sac"].update(prior_fraction=0.5)
    raw["ma"]["net"]["normalize_vector"] = True
    tr = OptionsTrainer(load_train_config(raw))
    steps = []
    real_step = tr.env.step

    def count_step(a):
        out = real_step(a)
        steps.append(bool(out[4].get("sim_error")))
        return out
    tr.env.step = count_step
    tr.train()
    c = tr.counters
    assert c["sim_error_loadings"] == 2 and c["sim_error_steps_discarded"] == 10  # 5 steps each
    assert len(tr.ma.prior) + len(tr.ma.buffer) == len(steps) - 10
    assert len(tr.ma.prior) == c["prior_steps"] - 5 and len(tr.ma.buffer) == c["steps"] - 5
    for buf in (tr.ma.prior, tr.ma.buffer):
        assert not np.any(buf.rewards[:len(buf)] <= -40.0)
    assert len(tr.mpa.buffer) == 2  # 3 online loadings, one failed in the simulator
    assert float(tr.ma.normalizer.count) == len(steps) - 10


# ---- pre-training targets without the entropy term ------------------------------------------------------------
def test_pretraining_critic_targets_have_no_entropy_term():
    out = []
    for alpha in (0.2, 50.0):
        env = ToyLoadingEnv()
        env.action_space.seed(4)
        cfg = load_agent_preset("fast")
        cfg.net.image_fc, cfg.net.vector_fc, cfg.net.trunk_fc = [16], [16], [16]
        cfg.sac.prior_fraction, cfg.sac.batch_size, cfg.sac.init_alpha = 0.5, 16, alpha
        cfg.sac.critic_dropout = 0.0
        agent = SAC(env.observation_space, env.action_space, cfg, seed=0)
        obs, _ = env.reset(seed=0)
        for _ in range(20):
            a = env.action_space.sample()
            nxt, r, te, tr, _ = env.step(a)
            agent.prior.add(agent.encode(obs), a, r, agent.encode(nxt), te)
            obs = nxt if not (te or tr) else env.reset()[0]
        torch.manual_seed(1)
        agent.pretrain_update()
        out.append([p.detach().clone() for p in agent.critics.parameters()])
    assert all(torch.equal(a, b) for a, b in zip(*out))


# ---- RLPD ------------------------------------------------------------------------------------------------------
def test_rlpd_preset_is_as_published():
    cfg = load_agent_preset("rlpd")
    s = cfg.sac
    assert s.n_critics >= 10 and s.critic_subset == 2 and s.critic_layernorm and s.prior_fraction == 0.5
    assert s.updates_per_step >= 10 and s.updates_per_step // s.policy_frequency == 1 and s.actor_q == "mean"
    env = ToyLoadingEnv()
    cfg.net.image_fc, cfg.net.vector_fc, cfg.net.trunk_fc = [8], [8], [8]
    cfg.sac.batch_size = 8
    agent = SAC(env.observation_space, env.action_space, cfg, seed=0)
    assert len(agent.critics) == s.n_critics
    assert any(isinstance(m, torch.nn.LayerNorm) for m in agent.critics[0].modules())
    obs, _ = env.reset(seed=0)
    for _ in range(10):
        a = env.action_space.sample()
        nxt, r, te, tr, _ = env.step(a)
        agent.buffer.add(agent.encode(obs), a, r, agent.encode(nxt), te)
        agent.prior.add(agent.encode(obs), a, r, agent.encode(nxt), te)
        obs = nxt
    used = []
    for q in agent.critic_targets:
        q.register_forward_hook(lambda m, i, o, q=q: used.append(id(q)))
    info = agent.update()
    assert len(set(used)) == 2 and np.isfinite(info["loss/critic"])


# ---- the MPA's image ------------------------------------------------------------------------------------------
def test_mpa_image_holds_no_part_of_the_loader():
    from lhd_taichi.alc import ALC
    env = _fake_env(max_duration=8.0)
    core = env.core
    obs, _ = env.reset(seed=1, options={"target_y": 0.0, "reset_pile": True, "pile_shape": "convex"})
    alc = ALC().bind(env)
    alc.reset(0.0)
    done = False
    while not done:
        obs, _, te, tr, _ = env.step(alc.act(obs))
        done = te or tr
    # the loading ended with the loader at the pile, in the drift camera's view
    assert core.last_m.front_pos[0] > env.cfg.start_x + 2.0
    seen = core.mpa_cam.render(core.scene(with_vehicle=True))
    bare = core.mpa_cam.render(core.scene(with_vehicle=False))
    assert not np.array_equal(seen, bare)
    img = env.position_observation()
    assert np.array_equal(img, bare)  # drift and pile only
    assert abs(core.last_m.front_pos[0] - env.cfg.start_x) < 0.5  # parked at its start pose
    # and at the start pose the camera still sees no part of it
    assert np.array_equal(env.position_observation(), core.mpa_cam.render(core.scene(with_vehicle=False)))


def test_residual_run_end_to_end(tmp_path, tiny):
    raw = tiny(tmp_path / "rr", total_loadings=2, teacher=TOY_TEACHER, residual_beta=0.5, ma_obs_extras=["alc_action"],
               prior_loadings=1, pretrain_updates=10, actor_lr_after_pretrain=1e-5, alpha_after_pretrain=0.005)
    raw["ma"]["sac"].update(prior_fraction=0.5, bc_weight=0.1, sigma_min=0.15, learning_starts=10)
    raw["ma"]["net"]["zero_init_mean"] = True
    tr = OptionsTrainer(load_train_config(raw))
    r = tr.train()
    n = len(tr.ma.prior)
    assert n == r["prior_steps"] and np.all(tr.ma.prior.labels[:n] == 0.0) and np.all(tr.ma.prior.actions[:n] == 0.0)
    assert r["ma_updates"] > 0 and len(tr.ma.buffer) == r["steps"]
    assert tr.ma.buffer.has_label[:len(tr.ma.buffer)].all()  # online rows carry the teacher's label (0) too


# ---- lhd tune-alc ------------------------------------------------------------------------------------------------
def _fake_loadings(cfg, params, plan, loadings, env=None):
    """A stand-in for the simulator: mass peaks at f_ref = 1.0e5 N, seeded by the pile seed."""
    out = []
    for shape, seed in plan:
        rng = np.random.default_rng(seed)
        for k in range(loadings):
            m = 12e3 - 4e3 * np.log(params["f_ref"] / 1.0e5) ** 2 + rng.normal(0, 200)
            out.append({"mass": m, "duration": 12.0, "energy": 1.5e6, "failure": bool(params["dig_throttle"] < 0.45)})
    return out


def test_tune_alc_cma_improves_and_resumes(tmp_path, monkeypatch):
    from lhd_taichi import alc_tuning as t
    monkeypatch.setattr(t, "run_loadings", _fake_loadings)
    monkeypatch.setattr(t, "_worker_env", lambda: None)
    st, out = tmp_path / "state.pkl", tmp_path / "tuned.yaml"
    args = ["--generations", "2", "--popsize", "8", "--piles", "2", "--loadings", "1", "--workers", "1",
            "--state", str(st), "--out", str(out)]
    assert t.main(args) == 0
    import pickle
    s1 = pickle.load(open(st, "rb"))
    assert s1["gen"] == 2 and len(s1["history"]) == 2
    assert len(s1["incumbent"]["scores"]) >= 1
    with pytest.raises(SystemExit, match="--resume"):
        t.main(args)  # an existing state is never overwritten without --resume
    assert t.main(["--resume", "--generations", "6", "--state", str(st)]) == 0
    s2 = pickle.load(open(st, "rb"))
    assert s2["gen"] == 6 and s2["history"][:2] == s1["history"]
    inc = s2["incumbent"]
    assert inc["from_gen"] >= 0 and abs(np.log(inc["params"]["f_ref"] / 1.0e5)) < abs(np.log(1.5))
    logged = [l for l in open(tmp_path / "evaluations.jsonl")]
    assert len(logged) == 6 * 9  # 8 candidates + the re-evaluated incumbent per generation
    assert "f_ref" in open(out).read()
    with pytest.raises(SystemExit):
        t.parse_args(["--popsize", "4"])


def test_tune_alc_unit_mapping_round_trips():
    from lhd_taichi.alc import ALCConfig
    from lhd_taichi import alc_tuning as t
    from dataclasses import asdict
    base = asdict(ALCConfig())
    back = t.from_unit(t.to_unit(base), base)
    for name, *_ in t.SPACE:
        assert back[name] == pytest.approx(base[name], rel=1e-9)
    recs = [{"mass": 10e3, "duration": 10.0, "energy": 1e6, "failure": False},
            {"mass": 6e3, "duration": 48.0, "energy": 1e6, "failure": True}]
    assert t.score(recs, "mass", 5.0) == pytest.approx(5.0 - 2.5)
    assert t.score(recs, "productivity", 0.0) == pytest.approx(0.5)
