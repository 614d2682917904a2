"""The options trainer: the Mucking Position Agent (MPA) above the Mucking Agent (MA).

One *option* is one loading: the high level looks at the pile (`position_observation()`), picks a
normalised lateral position a in [-1, 1] (y = to_target(a)), and the MA drives the loading towards y until
its end state, a failure or the time limit. For the MPA this is one SMDP transition

    (s_pile, a, R = l * s, s_pile')    with l the final fill fraction and s the pile flatness term,

discounted once per loading (`mpa.sac.gamma` is the per-loading discount gamma_c). Replacing the pile after
N loadings truncates the MPA's episode (bootstrapped from the true final pile image), it does not
terminate it.

The paper's three stages are three configurations of this one trainer (configs/train_stage*.yaml):

    stage 1: high_level: random, train_ma: true,  train_mpa: false, curriculum 10 -> 15 -> 20 loadings per
             pile and pile generations 0 -> 2 (the MA pre-trained on random targets)
    stage 2: high_level: mpa,    train_ma: false, train_mpa: true,  init_ma: <stage 1>/ma_policy.pt
    stage 3: high_level: mpa,    train_ma: true,  train_mpa: true,  init_ma / init_mpa from stage 1 and 2
    controllers B and C of the paper: stage 1 continued (random positions), C with the energy penalty off.
"""
from __future__ import annotations

import numpy as np
from gymnasium import spaces

from hrl import checkpoint as ckpt
from hrl.config import Lesson, TrainConfig
from hrl.envs import (check_loading_env, from_target, loading_record, make_env, observe_only, position_space,
                      target_range, to_target)
from hrl.sac import SAC
from hrl.trainer import Run


class OptionsTrainer(Run):
    def __init__(self, cfg: TrainConfig):
        super().__init__(cfg)
        self.env = make_env(cfg.env)
        check_loading_env(self.env)
        self.teacher = None  # the MA's teacher (hrl/teacher.py): labels, residual, observation extras
        if cfg.teacher:
            from hrl.teacher import Teacher, TeacherWrapper
            self.teacher = Teacher(cfg.teacher, self.env.action_space, cfg.residual_beta, cfg.ma_obs_extras,
                                   device=cfg.device, exclude=cfg.ma_obs_exclude)
            t_keys = getattr(self.teacher.ctl, "observation_keys", None)
            if self.teacher.exclude and t_keys is not None:  # nobody reads the excluded parts: not rendered
                observe_only(self.env, [k for k in self.env.observation_space.spaces if k not in self.teacher.exclude]
                              + list(t_keys))
            self.env = TeacherWrapper(self.env, self.teacher)
        self.yrange = target_range(self.env, cfg.target_y_range)
        if cfg.init_mpa and cfg.high_level != "mpa":
            raise ValueError(f"init_mpa given but this run has no MPA (high_level: {cfg.high_level})")
        # an agent started from an earlier stage keeps that stage's network shapes (the file's `net`)
        init = {n: _agent_state(ckpt.load(p), n, p) for n, p in (("ma", cfg.init_ma), ("mpa", cfg.init_mpa)) if p}
        t_init = init.get("ma", {}).get("teacher")
        t_here = None if self.teacher is None else self.teacher.state()
        if "ma" in init:  # the initial MA's residual and extra inputs must be this run's
            def key(t):
                return (0.0, [], []) if t is None else (float(t["beta"]), list(t["extras"]), list(t.get("exclude", [])))
            if key(t_init) != key(t_here):
                raise ValueError(f"init_ma {cfg.init_ma} was trained with teacher {t_init}, this config has {t_here}: "
                                 "set teacher, residual_beta, ma_obs_extras and ma_obs_exclude to match")
        ma_cfg, mpa_cfg = (_with_net(c, init[n]) if n in init else c for n, c in (("ma", cfg.ma), ("mpa", cfg.mpa)))
        self.agent_cfgs = {"ma": ma_cfg, "mpa": mpa_cfg}  # (the init files' network shapes: Ray workers build these)
        self.ma = SAC(self.env.observation_space, self.env.action_space, ma_cfg, cfg.device, seed=cfg.seed)
        if self.teacher is not None:  # shipped with the policy: `lhd eval --ma sac:...` rebuilds the same MA
            self.ma.policy_extras["teacher"] = self.teacher.state()
        self.agents = {"ma": self.ma}
        self.ma_controller = None
        if cfg.ma_controller:  # the MPA over a frozen scripted loading controller (e.g. the ALC)
            from hrl.controllers import load_loading_controller
            self.ma_controller = load_loading_controller(cfg.ma_controller, cfg.device)
            del self.agents["ma"]
            keys = getattr(self.ma_controller, "observation_keys", None)
            if keys is not None:
                observe_only(self.env, keys)
        self.mpa = None
        if cfg.high_level == "mpa":
            self.mpa = SAC(position_space(self.env), spaces.Box(-1.0, 1.0, (1,), np.float32), mpa_cfg,
                           cfg.device, seed=cfg.seed + 100)
            self.agents["mpa"] = self.mpa
        for name, state in init.items():
            full = name == "ma" and cfg.init_ma_full
            if full and "critics" not in state:
                raise ValueError(f"init_ma_full: {cfg.init_ma} is a policy file; a run checkpoint is needed")
            self.agents[name].load_state_dict(state, networks_only=not full)
        # an agent started from a trained one acts with its policy at once (no random warm-up actions)
        self.pretrained = {"ma": bool(cfg.init_ma), "mpa": bool(cfg.init_mpa)}
        self.rng = np.random.default_rng(cfg.seed + 7)   # random positions and pile seeds
        self.pile_loadings = 0                           # loadings from the current pile (0: replace it)
        self.pile_lesson = 0                             # a new lesson starts on a new pile
        self.counters["last_ckpt_loading"] = 0
        self.counters["ma_updates"] = self.counters["mpa_updates"] = 0
        self.counters["mpa_prior_loadings"] = self.counters["mpa_pretrain_updates"] = 0
        self.acting = None     # a Ray rollout worker's {"ma": bool, "mpa": bool}: whether the policies act
        self.mpa_prior = None  # the scripted position rule the MPA learns from first (mpa_prior_controller)
        if cfg.mpa_prior_controller:
            from hrl.controllers import load_position_controller
            self.mpa_prior = load_position_controller(cfg.mpa_prior_controller, self.yrange, cfg.device)

    # ---- curriculum ---------------------------------------------------------------------------------------
    def lesson(self) -> tuple[int, Lesson]:
        n = self.counters["loadings"]
        for i, les in enumerate(self.cfg.curriculum):
            if les.until_loadings <= 0 or n < les.until_loadings:
                return i, les
        return len(self.cfg.curriculum) - 1, self.cfg.curriculum[-1]

    # ---- one option = one loading -------------------------------------------------------------------------
    def from_prior_rule(self) -> bool:
        return self.mpa_prior is not None and self.counters["mpa_prior_loadings"] < self.cfg.mpa_prior_loadings

    def ma_acts(self) -> bool:
        """The MA acts with its policy (not random warm-up actions). A Ray rollout worker is told (its own buffer
        is empty): `acting` holds the learner's answers."""
        if self.acting is not None:
            return self.acting["ma"]
        return self.ma.ready() or self.pretrained["ma"]

    def mpa_acts(self) -> bool:
        if self.acting is not None:
            return self.acting["mpa"]
        return not self.cfg.train_mpa or self.mpa.ready() or self.pretrained["mpa"]

    def choose(self) -> tuple[np.ndarray, dict | None]:
        if self.mpa is None:
            return self.rng.uniform(-1.0, 1.0, (1,)).astype(np.float32), None
        image = self.env.unwrapped.position_observation()
        codes = self.mpa.encode(image)
        if self.from_prior_rule():
            if hasattr(self.mpa_prior, "bind"):
                self.mpa_prior.bind(self.env)
            y = float(self.mpa_prior.choose_position(image))
            return np.array([from_target(y, self.yrange)], np.float32), codes
        if not self.mpa_acts():
            return self.mpa.random_action(), codes
        return self.mpa.act(codes, deterministic=not self.cfg.train_mpa), codes

    def run_loading(self, bar=None) -> dict:
        """One loading on this process's env, the MA's updates interleaved with its steps (the serial run)."""
        return self.finish_loading(self.collect_loading(learn=True, bar=bar), bar)

    def collect_loading(self, learn: bool = True, bar=None) -> dict:
        """The env side of one loading: the pile (replaced on the curriculum's cadence), the position, the MA's
        steps. learn=True (the serial run) also runs the MA's updates after every step; a Ray rollout worker
        collects with learn=False and the learner updates when the loading arrives (hrl.distributed)."""
        cfg, c, env, ma = self.cfg, self.counters, self.env, self.ma
        lesson_idx, les = self.lesson()
        if self.pile_loadings == 0 or self.pile_loadings >= les.loadings_per_pile or lesson_idx != self.pile_lesson:
            env.unwrapped.reset_pile(pile_shape=None, max_generation=les.max_generation, density=cfg.density,
                                     seed=int(self.rng.integers(2**31)))
            self.pile_loadings, self.pile_lesson = 0, lesson_idx
        prior_rule = self.from_prior_rule()
        a_hi, p_codes = self.choose()
        y = to_target(float(a_hi[0]), self.yrange)
        obs, _ = env.reset(seed=int(self.rng.integers(2**31)), options={"target_y": y})
        codes = ma.encode(obs)
        deterministic = (not cfg.train_ma) and cfg.ma_deterministic_when_frozen
        ctl = self.ma_controller
        if ctl is not None:
            if hasattr(ctl, "bind"):
                ctl.bind(env)
            ctl.reset(y)
        ret, done, info, upd, steps = 0.0, False, {}, {}, 0
        staged = Staged()  # this loading's transitions: into the buffers at its end, unless the simulator failed
        while not done:
            if ctl is not None:
                a = np.asarray(ctl.act(obs), np.float32)
            elif cfg.train_ma:
                staged.observe(ma, codes)
                a = ma.act(codes) if self.ma_acts() else ma.random_action()
            else:
                a = ma.act(codes, deterministic=deterministic)
            obs, r, term, trunc, info = env.step(a)
            nxt = ma.encode(obs)
            steps += 1
            ret += float(r)
            if cfg.train_ma:
                staged.add(ma.buffer, codes, a, r, nxt, term, info.get("teacher_label"))
                if learn:
                    c["steps"] += 1
                    if ma.ready():
                        for _ in range(ma.sac.updates_per_step):
                            upd = ma.update(update_actor=c["ma_updates"] >= cfg.actor_warmup_updates)
                            c["ma_updates"] += 1
                        if c["steps"] % cfg.log_every == 0:
                            self.log({f"ma/{k}": v for k, v in upd.items()}, c["steps"])
            elif learn:
                c["steps"] += 1
            codes, done = nxt, bool(term or trunc)
            if bar is not None and not cfg.total_loadings:
                bar.update(1)
        rec = loading_record(info, term, trunc)
        rec.update(target_y=y, ma_return=ret, lesson=lesson_idx, pile_index=self.pile_loadings,
                   mpa_reward=rec["fill_fraction"] * rec["flatness"])
        self.pile_loadings += 1
        nxt_p = None
        if rec["sim_error"]:
            self.pile_loadings = 0  # the env dropped its pile: the next loading starts a fresh one
        elif self.mpa is not None and cfg.train_mpa:
            nxt_p = self.mpa.encode(env.unwrapped.position_observation())
        return {"rec": rec, "ret": ret, "steps": steps, "counted": learn, "staged": staged, "p_codes": p_codes,
                "a_hi": a_hi, "nxt_p": nxt_p, "prior_rule": prior_rule, "lesson": (lesson_idx, les), "y": y}

    def finish_loading(self, lo: dict, bar=None) -> dict:
        """The learner side of one loading: counters, the MA's and the MPA's buffers and updates, the logs."""
        cfg, c, ma = self.cfg, self.counters, self.ma
        rec, ret, staged, (lesson_idx, les), y = lo["rec"], lo["ret"], lo["staged"], lo["lesson"], lo["y"]
        if not lo["counted"]:  # a rollout worker's loading: its steps and the MA's updates happen here
            c["steps"] += lo["steps"]
        c["loadings"] += 1
        c["episodes"] += 1
        self.returns.append(ret)
        if rec["sim_error"]:  # the simulator failed: nothing of this loading enters any buffer (nor the normaliser)
            c["sim_error_loadings"] = c.get("sim_error_loadings", 0) + 1
            c["sim_error_steps_discarded"] = c.get("sim_error_steps_discarded", 0) + len(staged.rows)
        else:
            if cfg.train_ma and staged.rows and ma.ready():
                self.log(q_against_returns(ma, staged.rows), c["steps"])
            staged.commit()
        if not lo["counted"] and cfg.train_ma and ma.ready():  # the updates the serial run interleaves with the steps
            upd = {}
            for _ in range(lo["steps"] * ma.sac.updates_per_step):
                upd = ma.update(update_actor=c["ma_updates"] >= cfg.actor_warmup_updates)
                c["ma_updates"] += 1
            if upd:
                self.log({f"ma/{k}": v for k, v in upd.items()}, c["steps"])
        if self.mpa is not None and cfg.train_mpa and not rec["sim_error"]:
            p_codes, a_hi, nxt_p = lo["p_codes"], lo["a_hi"], lo["nxt_p"]
            self.mpa.observe(p_codes)
            if lo["prior_rule"]:  # the scripted rule's loading: the MPA's prior (demonstration) buffer
                self.mpa.prior.add(p_codes, a_hi, rec["mpa_reward"], nxt_p, False)
                c["mpa_prior_loadings"] += 1
                if not self.from_prior_rule():
                    self.pretrain_mpa()
            else:
                self.mpa.buffer.add(p_codes, a_hi, rec["mpa_reward"], nxt_p, False)  # truncation, never terminal
            if self.mpa.ready():
                upd = {}
                for _ in range(self.mpa.sac.updates_per_step):
                    upd = self.mpa.update()
                    c["mpa_updates"] += 1
                self.log({f"mpa/{k}": v for k, v in upd.items()}, c["steps"])
        self.log({"loading/mass_t": rec["mass"] / 1000.0, "loading/fill": rec["fill_fraction"],
                  "loading/duration_s": rec["duration"], "loading/energy_MJ": rec["energy"] / 1e6,
                  "loading/position_error_m": rec["position_error"], "loading/failure": float(rec["failure"]),
                  "loading/ma_return": ret, "loading/mpa_reward": rec["mpa_reward"], "loading/target_y": y,
                  "loading/pile_index": rec["pile_index"], "loading/pile_generation": rec.get("pile_generation", -1),
                  "curriculum/lesson": lesson_idx, "curriculum/loadings_per_pile": les.loadings_per_pile,
                  "curriculum/max_generation": les.max_generation,
                  "time/wall_h": self.elapsed()[0] / 3600, "time/cpu_h": self.elapsed()[1] / 3600}, c["steps"])
        if bar is not None and cfg.total_loadings:
            bar.update(1)
            bar.set_postfix(mass=f"{rec['mass'] / 1000:.1f}t", lesson=lesson_idx)
        return rec

    # ---- RLPD: seed the MA's prior buffer with a working controller's loadings ----------------------------
    def fill_prior(self) -> int:
        ma = self.ma
        if ma.prior is None or not (self.cfg.prior_controller or self.teacher) or len(ma.prior) > 0:
            return 0
        for _ in range(self.cfg.prior_loadings):
            self.expert_loading(1.0, counter="prior")
        self.pile_loadings = 0
        return len(ma.prior)

    def pretrain(self) -> None:
        """The offline phase, once per run (resumable at round boundaries, kept in the counters): updates on
        the prior buffer (behaviour cloning + critic TD), then DAgger rounds each followed by more updates."""
        cfg, c = self.cfg, self.counters
        n = cfg.pretrain_updates
        if n <= 0:
            return
        self._pretrain_to(n)
        for r in range(c.get("dagger_round", 0), cfg.dagger_rounds):
            beta = cfg.dagger_beta * cfg.dagger_beta_decay ** r
            recs = [self.expert_loading(beta) for _ in range(cfg.dagger_loadings)]
            self.log({"dagger/mass_t": float(np.mean([x["mass"] for x in recs])) / 1000.0,
                      "dagger/failure": float(np.mean([x["failure"] for x in recs])),
                      "dagger/prior_size": len(self.ma.prior)}, r + 1)
            self._pretrain_to(n * (r + 2))
            c["dagger_round"] = r + 1
            self.save()
        self._pretrain_to(n * (cfg.dagger_rounds + 1) + cfg.pretrain_final_updates)
        if cfg.alpha_after_pretrain and not c.get("alpha_reset"):
            self.ma.set_alpha(cfg.alpha_after_pretrain)
            c["alpha_reset"] = 1
        self.switch_to_rl()

    def switch_to_rl(self) -> None:
        """Once, at the end of pre-training: a fresh actor optimiser (small lr) and the normaliser frozen."""
        cfg, c = self.cfg, self.counters
        if not c.get("switched_to_rl"):
            if cfg.actor_lr_after_pretrain:
                self.ma.reset_actor_optimizer(cfg.actor_lr_after_pretrain)
            if cfg.freeze_normalizer_after_pretrain:
                self.ma.freeze_normalizer()
            c["switched_to_rl"] = 1
        self.pretrained["ma"] = True

    def _pretrain_to(self, target: int) -> None:
        c, upd = self.counters, {}
        start = c.get("pretrain_updates", 0)
        for i in range(start, target):
            upd = self.ma.pretrain_update()
            if (i + 1) % 100 == 0 or i + 1 == target:
                self.log({f"pretrain/{k}": v for k, v in upd.items()}, i + 1)
        c["pretrain_updates"] = max(start, target)
        if target > start:
            self.save()

    def expert_loading(self, beta: float, counter: str = "dagger") -> dict:
        """One loading with the prior controller: it is stepped every control step (so its state machine follows
        the loading) and acts with probability beta, the MA's mean action otherwise. beta = 1 is a pure
        demonstration (fill_prior), beta < 1 a DAgger loading. The controller's steps go to the prior buffer,
        the MA's to the online one; `counter` names the step/loading counters."""
        from hrl.controllers import load_loading_controller
        cfg, c, env, ma = self.cfg, self.counters, self.env, self.ma
        if self.teacher is not None and cfg.prior_controller in (None, cfg.teacher):
            ctl = None  # the teacher is the expert (it is stepped by the env wrapper)
        else:
            if getattr(self, "_expert", None) is None:
                self._expert = load_loading_controller(cfg.prior_controller, cfg.device)
            ctl = self._expert
        if self.pile_loadings == 0 or self.pile_loadings >= cfg.curriculum[0].loadings_per_pile:
            env.unwrapped.reset_pile(pile_shape=None, max_generation=0, density=cfg.density,
                                     seed=int(self.rng.integers(2**31)))
            self.pile_loadings = 0
        y = to_target(float(self.rng.uniform(-1, 1)), self.yrange)
        obs, _ = env.reset(seed=int(self.rng.integers(2**31)), options={"target_y": y})
        if ctl is not None:
            if hasattr(ctl, "bind"):
                ctl.bind(env)
            ctl.reset(y)
        codes, done, info, n_exp, steps = ma.encode(obs), False, {}, 0, 0
        staged = Staged()
        while not done:
            # the expert's action at this state, in the agent's action space (a residual agent's: 0), is the label
            # of this step whoever acts; every step goes to the prior buffer with it (DAgger keeps every label)
            a_exp = self.teacher.label() if ctl is None else np.asarray(ctl.act(obs), np.float32)
            expert = beta >= 1.0 or bool(self.rng.random() < beta)
            a = a_exp if expert else ma.act(codes, deterministic=True)
            staged.observe(ma, codes)
            obs, r, term, trunc, info = env.step(a)
            nxt = ma.encode(obs)
            staged.add(ma.prior, codes, a, r, nxt, term, a_exp)
            n_exp += expert
            c[f"{counter}_steps"] = c.get(f"{counter}_steps", 0) + 1
            codes, done = nxt, bool(term or trunc)
            steps += 1
            if cfg.dagger_max_steps and steps >= cfg.dagger_max_steps and not done:
                info = {**info, "mass": float(info.get("loaded_mass", 0.0)), "duration": float(info.get("time", 0.0)),
                        "energy": 0.0, "position_error": 0.0, "failure": True, "fill_fraction": 0.0,
                        "flatness": 0.0}  # cut: recorded as a failed loading (not an env end state)
                term, trunc = False, True
                break
        self.pile_loadings += 1
        c[f"{counter}_loadings"] = c.get(f"{counter}_loadings", 0) + 1
        rec = loading_record(info, term, trunc)
        if rec["sim_error"]:  # nothing of a loading the simulator failed in enters a buffer
            c["sim_error_loadings"] = c.get("sim_error_loadings", 0) + 1
            c["sim_error_steps_discarded"] = c.get("sim_error_steps_discarded", 0) + len(staged.rows)
            self.pile_loadings = 0
        else:
            staged.commit()
        print(f"{counter} loading {c[f'{counter}_loadings']} (beta {beta:.3f}): {rec['mass'] / 1000:.2f} t, {rec['duration']:.1f} s, "
              f"failure {rec['failure']}, expert steps {n_exp}" + (f" ({rec['sim_error_message']})" if rec["sim_error"] else ""),
              flush=True)
        return rec

    def pretrain_mpa(self) -> None:
        """Offline updates of the MPA on the scripted rule's transitions (behaviour cloning + critic TD)."""
        c, upd = self.counters, {}
        for i in range(c["mpa_pretrain_updates"], self.cfg.mpa_pretrain_updates):
            upd = self.mpa.pretrain_update()
            c["mpa_pretrain_updates"] = i + 1
        if upd:
            self.log({f"mpa_pretrain/{k}": v for k, v in upd.items()}, c["steps"])
        self.pretrained["mpa"] = True

    # ---- checkpoint extras --------------------------------------------------------------------------------
    def extra_state(self) -> dict:
        return {"rng": self.rng.bit_generator.state}

    def load_extra_state(self, d: dict) -> None:
        self.rng.bit_generator.state = d["rng"]
        self.pile_loadings = 0  # the pile itself is not saved: a resumed run starts on a fresh pile

    def train(self, resume: bool = False, ray: dict | None = None) -> dict:
        """The run: resume, the RLPD prior and pre-training, then loadings until the budget. ray (hrl.distributed:
        {"address", "workers"}): the online loadings are collected by Ray rollout workers (docs/ray.md)."""
        cfg, c = self.cfg, self.counters
        if cfg.total_loadings <= 0 and cfg.total_steps <= 0:
            raise ValueError("kind 'options' needs total_loadings or total_steps > 0")
        if resume:
            self.restore()
        if self.mpa_prior is not None and not self.from_prior_rule():  # a resumed run past the MPA's prior phase
            self.pretrain_mpa()
        c["sessions"] = c.get("sessions", 0) + 1  # processes (train() calls: first start + resumes) of this run
        self.open_writer()
        self._clock_start()
        self.fill_prior()
        self.pretrain()

        def more() -> bool:
            return not ((cfg.total_loadings and c["loadings"] >= cfg.total_loadings)
                        or (cfg.total_steps and c["steps"] >= cfg.total_steps)
                        or self.cpu_budget_spent())

        total, initial = (cfg.total_loadings, c["loadings"]) if cfg.total_loadings else (cfg.total_steps, c["steps"])
        bar = self.progress_bar(total, initial, "loading" if cfg.total_loadings else "step")
        try:
            # the MPA's scripted-rule loadings (and its pre-training after them) stay in this process
            while more() and (ray is None or self.from_prior_rule()):
                self.run_loading(bar)
                self.checkpoint_if_due()
            if ray is not None and more():
                from hrl.distributed import collect_options_on_ray
                collect_options_on_ray(self, more, bar, **ray)
            c["last_ckpt_loading"] = c["loadings"]
            self.save()
        finally:
            if bar is not None:
                bar.close()
            if self.writer is not None:
                self.writer.close()
        return dict(c)

    def checkpoint_if_due(self) -> None:
        c, every = self.counters, self.cfg.policy_snapshot_every
        if c["loadings"] - c["last_ckpt_loading"] >= self.cfg.checkpoint_every:
            c["last_ckpt_loading"] = c["loadings"]
            self.save()
        if every and c["loadings"] % every == 0 and c["loadings"] > 0:
            # the policies along the run, to evaluate later (the last checkpoint is not always the best)
            for name, a in self.agents.items():
                ckpt.atomic_save({"kind": "sac_policy", "agent": name, **a.policy_state()},
                                 self.out / "snapshots" / f"{name}_policy_L{c['loadings']}.pt")


def q_against_returns(agent, rows) -> dict:
    """The critics' Q(s_t, a_t) along one finished loading against its discounted Monte-Carlo returns
    G_t = sum_k gamma^k r_(t+k) (no bootstrap at the loading's end: a truncated loading's G is short by the
    value of its last state). Q far above G is the critic's overestimation the actor would follow."""
    gamma = agent.sac.gamma * 1.0
    r = np.array([row[1][2] for row in rows], np.float64) * agent.sac.reward_scale
    g = np.zeros_like(r)
    acc = 0.0
    for t in range(len(r) - 1, -1, -1):
        acc = r[t] + gamma * acc
        g[t] = acc
    q = agent.q_values([row[1][0] for row in rows], np.stack([row[1][1] for row in rows]))
    return {"diag/q_start": float(q[0]), "diag/mc_return_start": float(g[0]),
            "diag/q_mean": float(q.mean()), "diag/mc_return_mean": float(g.mean()),
            "diag/q_minus_mc_mean": float((q - g).mean())}


class Staged:
    """One loading's buffer rows and normaliser inputs, held back until the loading ends: `commit()` adds them,
    a loading in which the simulator failed is dropped whole (its last step, e.g. a soil blow-up emptying the
    pile, is not a transition of the task)."""

    def __init__(self):
        self.rows: list[tuple] = []
        self.seen: list[tuple] = []

    def observe(self, agent, codes: dict) -> None:
        self.seen.append((agent, codes))

    def add(self, buffer, codes, a, r, nxt, term, label=None) -> None:
        self.rows.append((buffer, (codes, np.array(a, np.float32), float(r), nxt, bool(term),
                                   None if label is None else np.array(label, np.float32))))

    def commit(self) -> None:
        for agent, codes in self.seen:
            agent.observe(codes)
        for buffer, (codes, a, r, nxt, term, label) in self.rows:
            buffer.add(codes, a, r, nxt, term, label=label)
        self.rows, self.seen = [], []


def _with_net(agent_cfg, state: dict):
    import copy
    out = copy.deepcopy(agent_cfg)
    out.net = copy.deepcopy(state["cfg"].net)
    return out


def _agent_state(state: dict, name: str, path) -> dict:
    """A policy file (`ma_policy.pt`) or a full run checkpoint (`checkpoints/last.pt`) -> that agent's state."""
    if state.get("kind") == "sac_policy":
        return state
    if "agents" in state and name in state["agents"]:
        return state["agents"][name]
    raise ValueError(f"{path} holds no '{name}' agent (a *_policy.pt file or a run checkpoint is expected)")
