"""Typed configurations of the learning stack (read with `lhd_common.config.load_config`).

* `SACConfig`     - the algorithm's hyperparameters (presets: configs/sac_paper.yaml, configs/sac_fast.yaml)
* `NetConfig`     - encoder and head sizes of one agent's networks (MA or MPA)
* `AgentConfig`   - SACConfig + NetConfig for one agent, optionally starting from a preset file
* `EnvSpec`       - how to build an environment: a Gymnasium id or a "module:callable" factory + kwargs
* `TrainConfig`   - one `lhd train` run (kind: "sac", "options" or "ppo")
* `EvalConfig`    - one `lhd eval` run (the paper's protocol)

A train config names its agents' presets as `ma: {preset: fast, sac: {...overrides}}`; `load_train_config`
merges the preset file under the overrides before the typed check, so unknown keys are still rejected.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

from omegaconf import OmegaConf

from lhd_common.config import parse_overrides as _parse_overrides
from lhd_common.config import ConfigError, check_finite, config_path, load_config, require


@dataclass
class SACConfig:
    gamma: float = 0.995              # discount per step (per loading for the MPA: the SMDP discount)
    tau: float = 0.005                # Polyak factor of the target critics
    batch_size: int = 256
    actor_lr: float = 1e-5
    critic_lr: float = 1e-5
    alpha_lr: float = 1e-5
    init_alpha: float = 0.2
    autotune: bool = True             # automatic entropy tuning towards target_entropy
    target_entropy: Optional[float] = None  # None: -|A|
    buffer_size: int = 300_000
    learning_starts: int = 1_000      # transitions collected before the first update
    updates_per_step: int = 1         # critic updates per environment step (per loading for the MPA)
    policy_frequency: int = 1         # actor (and alpha) update every k-th critic update
    target_frequency: int = 1         # target Polyak update every k-th critic update
    critic_dropout: float = 0.0       # DroQ: dropout in the critics
    critic_layernorm: bool = False    # DroQ: LayerNorm in the critics
    grad_clip: Optional[float] = None  # max global grad norm (None: no clipping)
    reward_scale: float = 1.0         # rewards are multiplied by this in the update (SAC v1's knob vs alpha)
    prior_fraction: float = 0.0       # RLPD: fraction of each batch from the prior (controller) buffer
    prior_buffer_size: int = 100_000
    # behaviour cloning of the prior controller (RLPD + BC, TD3+BC-style): with bc_weight > 0 the actor loss is
    # (alpha*logp - Q) / mean|Q| + bc_weight * |mu(s) - a_prior|^2 on the batch's prior rows (0.4 ~ TD3+BC's 2.5)
    bc_weight: float = 0.0
    # the floor of the actor's sigma (of the Gaussian before the tanh, in normalised action units); None: the
    # CleanRL floor exp(-5) = 0.0067. Keep it above the env's joystick deadband (0.05) so that online data varies.
    sigma_min: Optional[float] = None
    # critic ensemble (RLPD, Ball et al. 2023: 10 critics, the target from the minimum of a random 2 of them,
    # LayerNorm, UTD 10 and the actor on the ensemble mean): n_critics; critic_subset 0 = the minimum of all
    n_critics: int = 2
    critic_subset: int = 0
    actor_q: str = "min"              # the actor's Q: "min" over the critics (SAC) or "mean" (RLPD)

    def __post_init__(self):
        check_finite(self)
        require(0.0 <= self.gamma <= 1.0, f"gamma must be in [0, 1], got {self.gamma}")
        require(0.0 < self.tau <= 1.0, f"tau must be in (0, 1], got {self.tau}")
        require(self.batch_size > 0, f"batch_size must be positive, got {self.batch_size}")
        for k in ("actor_lr", "critic_lr", "alpha_lr", "init_alpha"):
            require(getattr(self, k) > 0, f"{k} must be positive, got {getattr(self, k)}")
        require(self.buffer_size >= self.batch_size, "buffer_size must be at least batch_size")
        require(self.learning_starts >= 0, "learning_starts must be >= 0")
        require(self.updates_per_step >= 0, "updates_per_step must be >= 0")
        require(self.policy_frequency >= 1 and self.target_frequency >= 1, "policy/target_frequency must be >= 1")
        require(0.0 <= self.critic_dropout < 1.0, f"critic_dropout must be in [0, 1), got {self.critic_dropout}")
        require(self.reward_scale > 0, f"reward_scale must be positive, got {self.reward_scale}")
        require(0.0 <= self.prior_fraction < 1.0, f"prior_fraction must be in [0, 1), got {self.prior_fraction}")
        require(self.bc_weight >= 0.0, f"bc_weight must be >= 0, got {self.bc_weight}")
        require(self.sigma_min is None or 0.0 < self.sigma_min < 1.0, f"sigma_min must be in (0, 1), got {self.sigma_min}")
        require(self.n_critics >= 1, f"n_critics must be >= 1, got {self.n_critics}")
        require(0 <= self.critic_subset <= self.n_critics, f"critic_subset must be in [0, n_critics], got {self.critic_subset}")
        require(self.actor_q in ("min", "mean"), f"actor_q must be 'min' or 'mean', got '{self.actor_q}'")


@dataclass
class NetConfig:
    # image branch (every key with >= 2 dimensions): conv layers, then fully connected layers
    conv_channels: list[int] = field(default_factory=lambda: [16, 32])
    conv_kernels: list[int] = field(default_factory=lambda: [8, 4])
    conv_strides: list[int] = field(default_factory=lambda: [4, 2])
    image_fc: list[int] = field(default_factory=lambda: [256, 256, 256, 256])
    # vector branch (all 1-D keys concatenated)
    vector_fc: list[int] = field(default_factory=lambda: [256, 256, 256, 256])
    # layers after the branches (and, in a critic, the action) are joined: at least one
    trunk_fc: list[int] = field(default_factory=lambda: [256])
    activation: str = "relu"
    normalize_vector: bool = False    # running mean/std (rsl_rl EmpiricalNormalization) of the vector branch
    zero_init_mean: bool = False      # the policy mean's last layer starts at zero (a residual policy starts at 0)

    def __post_init__(self):
        require(len(self.conv_channels) == len(self.conv_kernels) == len(self.conv_strides),
                "conv_channels, conv_kernels and conv_strides must have the same length")
        require(len(self.trunk_fc) >= 1, "trunk_fc needs at least one layer: a critic's action joins the "
                "branches there, and with a linear head only its value would be additive in the action")
        for k in ("conv_channels", "conv_kernels", "conv_strides", "image_fc", "vector_fc", "trunk_fc"):
            require(all(int(v) > 0 for v in getattr(self, k)), f"{k} entries must be positive")


@dataclass
class AgentConfig:
    preset: Optional[str] = None      # name of a configs/sac_<preset>.yaml (merged under `sac`/`net` overrides)
    sac: SACConfig = field(default_factory=SACConfig)
    net: NetConfig = field(default_factory=NetConfig)


@dataclass
class EnvSpec:
    id: str = "Pendulum-v1"           # Gymnasium id (e.g. "lhd/Mucking-v0") or "package.module:factory"
    kwargs: dict[str, Any] = field(default_factory=dict)
    max_episode_steps: Optional[int] = None


@dataclass
class Lesson:
    until_loadings: int = 0           # lesson is active while the loading counter < until_loadings (0: forever)
    loadings_per_pile: int = 10       # consecutive loadings before the pile is replaced
    max_generation: int = 0           # new piles are drawn from pile generations 0..max_generation


@dataclass
class TrainConfig:
    kind: str = "sac"                 # "sac": plain SAC on any Gymnasium env; "options": MA + MPA; "ppo": rsl-rl PPO
    seed: int = 0
    device: str = "cpu"
    torch_threads: int = 1
    out_dir: str = "runs/default"
    env: EnvSpec = field(default_factory=EnvSpec)
    # budgets (the run stops at whichever is reached first; 0 = no limit)
    total_steps: int = 0              # environment (MA control) steps
    total_loadings: int = 0           # loadings (options kind)
    max_cpu_hours: float = 0.0        # CPU time of the training process (all its threads), summed over resumes
    checkpoint_every: int = 5_000     # steps (kind sac) or loadings (kind options) between checkpoints
    policy_snapshot_every: int = 0    # kind options: keep <agent>_policy_L<loadings>.pt every this many loadings (0: off)
    log_every: int = 1_000            # steps between scalar logs
    progress: bool = True             # tqdm progress bar
    # agents
    ma: AgentConfig = field(default_factory=AgentConfig)
    mpa: AgentConfig = field(default_factory=AgentConfig)
    # options trainer (kind "options")
    high_level: str = "random"        # "mpa": the MPA picks positions; "random": uniform positions (controllers B, C)
    train_ma: bool = True
    train_mpa: bool = False
    ma_deterministic_when_frozen: bool = True
    init_ma: Optional[str] = None     # checkpoint/policy file to start the MA from (stage 2 and 3)
    init_ma_full: bool = False        # init_ma is a run checkpoint: also take its optimisers, alpha, counters
                                      # of updates and replay buffers (the run continues that agent's training)
    ma_controller: Optional[str] = None  # a frozen loading controller spec (e.g. alc:...) in place of the SAC MA
    init_mpa: Optional[str] = None
    target_y_range: list[float] = field(default_factory=lambda: [-2.75, 2.75])  # m, used if the env has none
    curriculum: list[Lesson] = field(default_factory=lambda: [Lesson(0, 20, 0)])
    density: Optional[float] = None   # pile density for training piles (None: the env's random range)
    prior_controller: Optional[str] = None  # RLPD: controller spec whose loadings seed the MA prior buffer
    prior_loadings: int = 0
    # after the prior buffer is filled: this many offline updates on it (actor by behaviour cloning, critics
    # by SAC's TD target on the prior data); the MA then acts with its policy at once
    pretrain_updates: int = 0
    # DAgger-style rounds after pre-training (Ross et al. 2011): each round runs dagger_loadings loadings in which
    # every control step executes the prior controller's action with probability dagger_beta, else the MA's
    # deterministic one; the controller's steps (states the cloned policy leads to, the expert's action) go to
    # the prior buffer, the MA's to the online buffer; then pretrain_updates more offline updates
    dagger_rounds: int = 0
    pretrain_final_updates: int = 0   # offline updates after the last DAgger round (on top of pretrain_updates each)
    # the online phase after pre-training: alpha restarts here (the soft-Q entropy term of a near-deterministic
    # clone otherwise outweighs the task reward), and the first actor_warmup_updates online updates train the
    # critics only (the clone acts unchanged while the critics learn its values)
    alpha_after_pretrain: Optional[float] = None
    actor_warmup_updates: int = 0
    dagger_loadings: int = 0
    dagger_beta: float = 0.5
    dagger_beta_decay: float = 1.0    # round r mixes with dagger_beta * dagger_beta_decay**r (DAgger's beta_i = p^i)
    dagger_max_steps: int = 0         # >0: a DAgger loading is cut after this many control steps (a stalled clone's
                                      # hundreds of identical stuck states add little but cost minutes)
    # the MPA learning from a scripted position rule (stage 3): its first mpa_prior_loadings positions are the
    # rule's (e.g. "edge", the ALC's choice), those SMDP transitions fill the MPA's prior buffer (mpa.sac.prior_fraction
    # > 0), then mpa_pretrain_updates offline updates clone the rule (bc) before the MPA chooses itself
    mpa_prior_controller: Optional[str] = None
    mpa_prior_loadings: int = 0
    mpa_pretrain_updates: int = 0
    # the MA's teacher (hrl/teacher.py, docs/hrl.md 2.2): a loading-controller spec (e.g. alc:configs/alc_tuned.yaml)
    # stepped alongside the MA at every control step. Its action is every transition's behaviour-cloning label;
    # residual_beta > 0 makes the MA's executed action clip(a_teacher + residual_beta * pi(s)) (residual RL);
    # ma_obs_extras names teacher features added to the MA's observation ([] and no residual: the paper's
    # observation exactly): alc_action, alc_phase, alc_dig_time, alc_force, alc_ground_speed
    teacher: Optional[str] = None
    residual_beta: float = 0.0
    ma_obs_extras: list[str] = field(default_factory=list)
    ma_obs_exclude: list[str] = field(default_factory=list)  # env observation keys the MA does not see (teacher runs)
    # at the switch from pre-training to RL: a fresh actor optimiser (no Adam moments from cloning) at this
    # learning rate (None: the actor keeps its optimiser), and the vector normaliser frozen (the inputs the
    # clone was fitted on stay where they were)
    actor_lr_after_pretrain: Optional[float] = None
    freeze_normalizer_after_pretrain: bool = True
    # ppo kind: the rsl-rl OnPolicyRunner config (see configs/train_ppo.yaml)
    ppo: dict[str, Any] = field(default_factory=dict)
    ppo_iterations: int = 0

    def __post_init__(self):
        require(self.kind in ("sac", "options", "ppo"), f"kind must be 'sac', 'options' or 'ppo', got '{self.kind}'")
        require(self.high_level in ("mpa", "random"), f"high_level must be 'mpa' or 'random', got '{self.high_level}'")
        require(self.checkpoint_every > 0, "checkpoint_every must be positive")
        require(self.policy_snapshot_every >= 0, "policy_snapshot_every must be >= 0 (0: no snapshots)")
        require(self.total_steps >= 0 and self.total_loadings >= 0 and self.max_cpu_hours >= 0,
                "budgets must be >= 0")
        require(len(self.target_y_range) == 2 and self.target_y_range[0] < self.target_y_range[1],
                f"target_y_range must be [low, high] with low < high, got {self.target_y_range}")
        require(len(self.curriculum) > 0, "curriculum needs at least one lesson")
        for i, les in enumerate(self.curriculum):
            require(les.loadings_per_pile > 0, f"curriculum[{i}].loadings_per_pile must be positive")
            require(les.max_generation >= 0, f"curriculum[{i}].max_generation must be >= 0")
        if self.kind == "options":
            require(self.train_ma or self.train_mpa, "options kind: train_ma or train_mpa must be true")
            require(not (self.train_mpa and self.high_level != "mpa"), "train_mpa needs high_level: mpa")
            require(not (self.ma_controller and (self.train_ma or self.init_ma)),
                    "ma_controller (a frozen scripted MA) excludes train_ma and init_ma")
        require(not (self.init_ma_full and not self.init_ma), "init_ma_full needs init_ma (a run checkpoint)")
        require(self.mpa_prior_loadings >= 0 and self.mpa_pretrain_updates >= 0,
                "mpa_prior_loadings and mpa_pretrain_updates must be >= 0")
        require(not (self.mpa_prior_controller and not (self.train_mpa and self.mpa.sac.prior_fraction > 0
                                                         and self.mpa_prior_loadings > 0)),
                "mpa_prior_controller needs train_mpa, mpa_prior_loadings > 0 and mpa.sac.prior_fraction > 0")
        require(not (self.mpa_pretrain_updates and not self.mpa_prior_controller),
                "mpa_pretrain_updates needs mpa_prior_controller")
        require(self.pretrain_updates >= 0, "pretrain_updates must be >= 0")
        require(self.alpha_after_pretrain is None or self.alpha_after_pretrain > 0, "alpha_after_pretrain must be > 0")
        require(self.actor_warmup_updates >= 0, "actor_warmup_updates must be >= 0")
        require(self.pretrain_final_updates >= 0, "pretrain_final_updates must be >= 0")
        require(self.dagger_rounds >= 0 and self.dagger_loadings >= 0, "dagger_rounds and dagger_loadings must be >= 0")
        require(0.0 < self.dagger_beta <= 1.0, f"dagger_beta must be in (0, 1], got {self.dagger_beta}")
        require(0.0 < self.dagger_beta_decay <= 1.0, f"dagger_beta_decay must be in (0, 1], got {self.dagger_beta_decay}")
        require(self.dagger_max_steps >= 0, "dagger_max_steps must be >= 0")
        require(not (self.dagger_rounds and not (self.pretrain_updates and self.dagger_loadings)),
                "dagger_rounds needs pretrain_updates > 0 and dagger_loadings > 0")
        require(not (self.pretrain_updates and not ((self.prior_controller or self.teacher) and self.prior_loadings > 0
                                                     and self.ma.sac.prior_fraction > 0)),
                "pretrain_updates needs a prior: prior_controller, prior_loadings > 0 and ma.sac.prior_fraction > 0")
        require(self.residual_beta >= 0.0, f"residual_beta must be >= 0, got {self.residual_beta}")
        require(not ((self.residual_beta > 0 or self.ma_obs_extras or self.ma_obs_exclude) and not self.teacher),
                "residual_beta, ma_obs_extras and ma_obs_exclude need a teacher (e.g. teacher: alc:configs/alc.yaml)")
        require(not (self.teacher and self.ma_controller), "teacher (for a learning MA) excludes ma_controller")
        require(len(set(self.ma_obs_extras)) == len(self.ma_obs_extras), "ma_obs_extras has a repeated name")
        require(len(set(self.ma_obs_exclude)) == len(self.ma_obs_exclude), "ma_obs_exclude has a repeated name")
        require(not (self.residual_beta > 0 and self.prior_controller and self.prior_controller != self.teacher),
                "a residual MA's prior controller is its teacher (prior_controller: the teacher spec, or unset)")
        require(self.actor_lr_after_pretrain is None or self.actor_lr_after_pretrain > 0,
                "actor_lr_after_pretrain must be > 0")
        if self.kind == "ppo":
            require(self.ppo_iterations > 0, "ppo kind needs ppo_iterations > 0")


@dataclass
class EvalConfig:
    env: EnvSpec = field(default_factory=lambda: EnvSpec(id="lhd/Mucking-v0"))
    ma: str = "alc:configs/alc.yaml"  # controller spec of the loading (low) level
    positions: str = "random"         # controller spec of the position (high) level
    loadings: int = 953
    loadings_per_pile: int = 20
    piles: list[str] = field(default_factory=lambda: ["convex", "concave", "left_skewed", "right_skewed"])
    density: float = 2900.0           # kg/m^3, the upper limit (a full bucket is about 17.5 t)
    seed: int = 12345                 # evaluation seeds are kept apart from training seeds
    out_dir: str = "runs/eval"
    device: str = "cpu"
    target_y_range: list[float] = field(default_factory=lambda: [-2.75, 2.75])
    capacity_t: float = 17.5          # payload used for the fill fraction in the report
    progress: bool = True

    def __post_init__(self):
        require(self.loadings > 0, f"loadings must be positive, got {self.loadings}")
        require(self.loadings_per_pile > 0, "loadings_per_pile must be positive")
        require(len(self.piles) > 0, "piles must not be empty")
        require(self.density > 0, "density must be positive")


def _preset_layer(agent: dict, where: str) -> dict:
    """Merge configs/sac_<preset>.yaml under an agent block's own `sac`/`net` keys."""
    preset = agent.get("preset")
    if not preset:
        return agent
    try:
        path = config_path(f"sac_{preset}")
    except ConfigError:
        raise ConfigError(f"{where}: unknown preset '{preset}' (no configs/sac_{preset}.yaml)") from None
    base = OmegaConf.to_container(OmegaConf.load(path), resolve=True) or {}
    unknown = set(base) - {"sac", "net"}
    if unknown:
        raise ConfigError(f"{path}: a preset holds only 'sac' and 'net', found {sorted(unknown)}")
    merged = OmegaConf.merge(OmegaConf.create({k: base.get(k, {}) for k in ("sac", "net")}),
                             OmegaConf.create({k: agent.get(k, {}) or {} for k in ("sac", "net")}))
    out = dict(agent)
    out.update(OmegaConf.to_container(merged))
    return out


def _raw(source) -> tuple[dict, str]:
    if isinstance(source, dict):
        return dict(source), "mapping"
    path = config_path(source)
    return OmegaConf.to_container(OmegaConf.load(path), resolve=True) or {}, str(path)


def load_train_config(source, overrides: dict | None = None) -> TrainConfig:
    data, where = _raw(source)
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: a train config must be a mapping")
    overrides = dict(overrides or {})
    env_ov = overrides.get("env")
    if isinstance(env_ov, dict) and "id" in env_ov:  # another env: the file's env kwargs belong to its env
        data["env"] = overrides.pop("env")
    for k in ("ma", "mpa"):  # layers: dataclass defaults <- preset <- the file's block <- overrides
        block = dict(data.get(k) or {})
        ov_block = overrides.get(k)
        if isinstance(ov_block, dict) and ov_block.get("preset"):
            block["preset"] = ov_block["preset"]  # a preset named in an override replaces the file's
        if block.get("preset"):
            data[k] = _preset_layer(block, f"{where}: {k}")
    return load_config(TrainConfig, data, overrides)


def load_eval_config(source=None, overrides: dict | None = None) -> EvalConfig:
    if source is None:
        return load_config(EvalConfig, {}, overrides)
    data, _ = _raw(source)
    return load_config(EvalConfig, data, overrides)


def load_agent_preset(name: str) -> AgentConfig:
    return load_config(AgentConfig, _preset_layer({"preset": name}, f"preset {name}"))


def parse_overrides(items: list[str]) -> dict:
    """`key.sub=value` strings (YAML-typed values) -> nested dict, for `lhd train CONFIG key=value`."""
    return _parse_overrides(items)


__all__ = ["SACConfig", "NetConfig", "AgentConfig", "EnvSpec", "Lesson", "TrainConfig", "EvalConfig",
           "load_train_config", "load_eval_config", "load_agent_preset", "parse_overrides", "ConfigError", "Path"]
