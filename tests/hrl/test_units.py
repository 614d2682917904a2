"""Presets, observation coding, the replay buffer and the SAC update on its own."""
import numpy as np
import pytest
import torch
from gymnasium import spaces

from hrl.buffer import ReplayBuffer
from hrl.config import load_agent_preset, ConfigError
from hrl.sac import SAC
from hrl.spaces import ObsCodec


def test_paper_preset_is_the_papers():
    p = load_agent_preset("paper")
    s = p.sac
    assert (s.batch_size, s.actor_lr, s.critic_lr, s.gamma, s.updates_per_step, s.init_alpha, s.buffer_size) == \
        (256, 1e-5, 1e-5, 0.995, 1, 0.2, 300_000)
    assert (p.net.conv_channels, p.net.image_fc, p.net.vector_fc) == ([16, 32], [256] * 4, [256] * 4)
    f = load_agent_preset("fast")
    assert f.sac.actor_lr == 3e-4 and f.sac.critic_layernorm and f.sac.critic_dropout > 0 and f.sac.updates_per_step > 1
    with pytest.raises(ConfigError):
        load_agent_preset("nope")


def _dict_space():
    return spaces.Dict({"depth": spaces.Box(0.0, 20.0, (1, 36, 64), np.float32),
                        "lidar": spaces.Box(0.0, 40.0, (5,), np.float32),
                        "scalars": spaces.Box(-np.inf, np.inf, (44,), np.float32)})


def test_codec_images_uint8_vectors_concatenated():
    sp = _dict_space()
    c = ObsCodec(sp)
    obs = sp.sample()
    codes = c.encode(obs)
    assert codes["img:depth"].dtype == np.uint8 and codes["img:depth"].shape == (1, 36, 64)
    assert codes["vec"].shape == (49,)
    assert np.allclose(codes["vec"][:5], obs["lidar"])  # sorted keys: lidar then scalars
    back = c.to_torch({k: v[None] for k, v in codes.items()}, "cpu")["images"][0].numpy() * 20.0
    assert np.abs(back - obs["depth"][None]).max() <= 20.0 / 255 / 2 + 1e-5  # half a quantisation step
    with pytest.raises(ValueError, match="finite low < high"):
        ObsCodec(spaces.Dict({"img": spaces.Box(-np.inf, np.inf, (8, 8), np.float32)}))
    with pytest.raises(KeyError, match="lacks key 'lidar'"):
        c.encode({"depth": obs["depth"], "scalars": obs["scalars"]})


def test_buffer_keeps_true_final_obs_and_terminal_flags():
    sp = spaces.Dict({"img": spaces.Box(0, 255, (4, 4), np.uint8), "v": spaces.Box(-1, 1, (2,), np.float32)})
    c = ObsCodec(sp)
    buf = ReplayBuffer(c, 1, capacity=3, seed=0)
    o = [c.encode({"img": np.full((4, 4), i, np.uint8), "v": np.array([i, -i], np.float32) / 10}) for i in range(5)]
    buf.add(o[0], [0.1], 1.0, o[1], False)
    buf.add(o[1], [0.2], 2.0, o[2], False)   # truncated here: next_obs is the true final obs o[2]
    buf.add(o[3], [0.3], 3.0, o[4], True)    # terminated
    assert buf.size == 3 and buf.ptr == 0 and buf.obs["img:img"].dtype == np.uint8
    assert np.array_equal(buf.next_obs["img:img"][1], o[2]["img:img"])
    assert buf.terminated[:, 0].tolist() == [0.0, 0.0, 1.0]
    buf.add(o[4], [0.4], 4.0, o[0], False)  # ring: overwrites slot 0
    assert buf.size == 3 and buf.ptr == 1 and buf.rewards[0, 0] == 4.0
    b = buf.sample(8)
    assert b["obs"]["img:img"].shape == (8, 1, 4, 4) and b["actions"].shape == (8, 1)


def test_sac_update_moves_q_towards_reward_and_targets_lag():
    """A one-state bandit with reward 1 and gamma 0: Q -> 1; the targets follow by Polyak averaging."""
    from hrl.config import AgentConfig, SACConfig, NetConfig
    torch.manual_seed(0)
    cfg = AgentConfig(sac=SACConfig(gamma=0.0, batch_size=16, buffer_size=64, learning_starts=1, actor_lr=1e-3,
                                    critic_lr=3e-3, alpha_lr=1e-3, tau=0.1),
                      net=NetConfig(vector_fc=[16], image_fc=[], trunk_fc=[16]))
    sp = spaces.Box(-1, 1, (3,), np.float32)
    agent = SAC(sp, spaces.Box(-1, 1, (2,), np.float32), cfg)
    c = agent.encode(np.zeros(3, np.float32))
    for _ in range(64):
        agent.buffer.add(c, agent.random_action(), 1.0, c, True)
    t0 = [p.clone() for p in agent.critic_targets.parameters()]
    for _ in range(300):
        info = agent.update()
    assert abs(info["q/mean"] - 1.0) < 0.1
    assert all(not torch.equal(a, b) for a, b in zip(t0, agent.critic_targets.parameters()))
    a = agent.act(c)
    assert a.shape == (2,) and np.all(np.abs(a) <= 1)


def test_preset_layering_defaults_preset_file_overrides():
    from hrl.config import load_train_config
    cfg = load_train_config("train_pendulum")                       # file: preset fast + its own keys
    assert cfg.ma.sac.actor_lr == 3e-4 and cfg.ma.sac.batch_size == 128 and cfg.ma.sac.critic_layernorm
    cfg = load_train_config("train_pendulum", {"ma": {"preset": "paper", "sac": {"batch_size": 64}}})
    assert cfg.ma.sac.actor_lr == 1e-5 and not cfg.ma.sac.critic_layernorm   # the override's preset
    assert cfg.ma.sac.gamma == 0.99 and cfg.ma.sac.batch_size == 64           # file, then override


def test_sac_learns_an_image_conditioned_bandit():
    """The image must change which action is best (best a = -0.6 on a dark image, +0.6 on a bright one).
    This fails for a critic that is additive in image and action (the action joining at a linear head)."""
    from hrl.config import AgentConfig, SACConfig, NetConfig
    sp = spaces.Box(0, 255, (12, 16), np.uint8)
    cfg = AgentConfig(sac=SACConfig(gamma=0.0, batch_size=32, buffer_size=1000, learning_starts=32, actor_lr=3e-3,
                                    critic_lr=3e-3, alpha_lr=3e-3, init_alpha=0.05),
                      net=NetConfig(conv_channels=[8, 8], conv_kernels=[3, 3], conv_strides=[2, 2], image_fc=[32],
                                    vector_fc=[], trunk_fc=[32]))
    agent = SAC(sp, spaces.Box(-1, 1, (1,), np.float32), cfg, seed=0)
    rng = np.random.default_rng(0)
    imgs, best = [np.zeros((12, 16), np.uint8), np.full((12, 16), 200, np.uint8)], [-0.6, 0.6]
    for _ in range(300):
        k = int(rng.integers(2))
        c = agent.encode(imgs[k])
        a = agent.act(c) if agent.ready() else agent.random_action()
        agent.buffer.add(c, a, 1.0 - abs(float(a[0]) - best[k]), c, True)
        if agent.ready():
            for _ in range(2):
                agent.update()
    greedy = [float(agent.act(agent.encode(im), deterministic=True)[0]) for im in imgs]
    assert abs(greedy[0] - best[0]) < 0.2 and abs(greedy[1] - best[1]) < 0.2, greedy
    with pytest.raises(ValueError, match="trunk_fc needs at least one layer"):
        NetConfig(trunk_fc=[])
