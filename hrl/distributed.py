"""Ray executors (`--ray [ADDRESS]` of `lhd eval`, `lhd tune-alc`, `lhd train`): docs/ray.md.

The work plans are the serial runs' own (`hrl.evaluate.protocol_plan` and its `Ledger`, the tuning generation's
jobs of `lhd_taichi.alc_tuning`); only the executor differs. Every Ray worker is an actor that builds its own
world once (its own Taichi runtime with one thread, `LHD_TI_THREADS=1`, one torch thread, the pile cache of the
machine it runs on) and then runs plan items one after another; the driver hands out the items in plan order and
writes the results as they come back (hrl.evaluate.Ledger puts them in plan order).

Faults: the actors are created with `max_restarts` and `max_task_retries` (Ray's documented actor fault
tolerance): a worker process that dies mid-item is restarted (by Ray, on any node with a free CPU), rebuilds its
world and runs the item again from its start. Should an actor run out of restarts, the driver starts a new one
and requeues the item (at most `max_item_attempts` times per item). A killed driver loses no completed item: the
ledger has it on disk, and the same command started again runs only what is missing.
"""
from __future__ import annotations

import os
import socket
import sys
import time
from collections import deque

#: environment of every worker process: one Taichi thread, one torch/BLAS thread (the workers share the cores);
#: TI_ENABLE_PYBUF=0: Ray replaces a worker's sys.stdout, and Taichi then takes it for a notebook and pops its
#: print buffer after every kernel call (taichi/lang/shell.py; measured +8 us on a 34 us launch)
WORKER_ENV = {"LHD_TI_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "TI_ENABLE_PYBUF": "0"}


#: a Ray started here (--ray without an address) on a busy machine: the raylet waits up to 15 s by default for its
#: dashboard agent (a Python process) to start, and a loaded 2-core machine takes longer (measured: 60 s to start)
#: A Ray started here: a longer agent timeout (slow machines), and its workers at the driver's priority. Ray starts its
#: worker processes at nice 15 by default, so beside any nice-0 job (a training run) they got almost no CPU: a
#: 2-loading `lhd eval --ray` beside two one-thread jobs made no progress in 15 minutes (its worker at 6.7 % of a
#: core, 18 Dec). An environment value set by the user wins.
SLOW_MACHINE_ENV = {"RAY_agent_register_timeout_ms": "180000", "RAY_worker_niceness": "0"}


class RayUnavailable(RuntimeError):
    """--ray was given but no Ray cluster could be used (not installed, or nothing reachable at the address)."""


def _check_reachable(address: str, timeout: float = 5.0) -> None:
    """A plain TCP connect to HOST:PORT first: ray.init on an unreachable address retries for a long time."""
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit():
        raise RayUnavailable(f"--ray {address}: expected HOST:PORT of a Ray head node (e.g. 10.0.0.1:6379), "
                             f"'auto' (the cluster this machine belongs to) or nothing (a local Ray)")
    host = host.removeprefix("ray://").strip("[]") or "127.0.0.1"
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as e:
        raise RayUnavailable(f"--ray {address}: no Ray head node reachable at {host}:{port} ({e}); start one with "
                             f"`ray start --head --port={port}` there, or check the address") from None


def connect(address: str | None = None, num_cpus: int | None = None) -> dict:
    """Connect to (or start) Ray. address None/"" or "local": a Ray started here (num_cpus: default all cores);
    "auto": the cluster this machine was joined to with `ray start`; HOST:PORT: that head node. Returns the
    cluster's resources. Raises RayUnavailable naming the problem."""
    try:
        import ray
    except ImportError:
        raise RayUnavailable("--ray needs the ray package: pip install -e '.[ray]' (make installs it)") from None
    if address not in (None, "", "local", "auto"):
        _check_reachable(address)
    if ray.is_initialized():  # (a test's, or an earlier command's in this process)
        return ray.cluster_resources()
    kw = dict(include_dashboard=False, log_to_driver=True, logging_level="warning")
    if address in (None, "", "local"):
        for k, v in SLOW_MACHINE_ENV.items():
            os.environ.setdefault(k, v)
        ray.init(num_cpus=num_cpus or (os.cpu_count() or 1), **kw)
    else:
        try:
            ray.init(address=address, **kw)
        except (ConnectionError, RuntimeError, ValueError) as e:
            raise RayUnavailable(f"--ray {address}: could not join the Ray cluster ({e})") from None
    return ray.cluster_resources()


def add_ray_arguments(p) -> None:
    """--ray [ADDRESS] and --ray-workers N on an argparse parser."""
    p.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                   help="run on Ray: no ADDRESS starts a local Ray on this machine's cores; 'auto' or HOST:PORT joins "
                        "a cluster (`ray start --head` / `ray start --address=...`, docs/ray.md)")
    p.add_argument("--ray-workers", type=int, default=None, metavar="N",
                   help="Ray workers (one CPU and one world each; default: the cluster's CPUs)")


def ray_options(a) -> dict | None:
    if a.ray is None:
        if a.ray_workers is not None:
            raise RayUnavailable("--ray-workers needs --ray")
        return None
    if a.ray_workers is not None and a.ray_workers < 1:
        raise RayUnavailable(f"--ray-workers must be >= 1, got {a.ray_workers}")
    return {"address": a.ray, "workers": a.ray_workers}


def default_workers(workers: int | None) -> int:
    import ray
    if workers:
        return int(workers)
    return max(1, int(ray.cluster_resources().get("CPU", 1)))


def _worker_setup() -> None:
    os.environ.update(WORKER_ENV)
    try:
        import torch
        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover
        pass


def where() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


class ItemPool:
    """Runs items on a set of actors: `make_actor()` builds one, `call(actor, item)` submits an item and returns
    an ObjectRef. `results(items)` yields (item, result) as they arrive (any order); a worker's next item is
    submitted before its result is yielded, so the worker never waits for the caller (a learner's updates). An
    actor that died for good (its restarts spent) is replaced and its item requeued (max_item_attempts per item)."""

    def __init__(self, make_actor, call, workers: int, max_item_attempts: int = 3):
        self.make_actor, self.call, self.workers, self.max_item_attempts = make_actor, call, workers, max_item_attempts
        self.actors: list = []

    def results(self, items):
        import ray
        from ray.exceptions import RayActorError
        queue = items if hasattr(items, "popleft") else deque(items)  # a deque-like feed, or a list
        attempts: dict[int, int] = {}
        inflight: dict = {}
        while len(self.actors) < min(self.workers, len(queue)):
            self.actors.append(self.make_actor())
        idle = list(self.actors)

        def submit(actor):
            item = queue.popleft()
            attempts[id(item)] = attempts.get(id(item), 0) + 1
            inflight[self.call(actor, item)] = (actor, item)

        while queue and idle:
            submit(idle.pop())
        while inflight:
            ready, _ = ray.wait(list(inflight), num_returns=1)
            actor, item = inflight.pop(ready[0])
            try:
                result = ray.get(ready[0])
            except RayActorError as e:
                if attempts[id(item)] >= self.max_item_attempts:
                    raise RuntimeError(f"{item}: its worker died {attempts[id(item)]} times ({e}); the completed "
                                       f"items are kept, run the same command again to resume") from None
                print(f"ray: a worker died running {item} and is out of restarts; a new worker reruns it",
                      file=sys.stderr, flush=True)
                self.actors.remove(actor)
                actor = self.make_actor()
                self.actors.append(actor)
                queue.appendleft(item)
                submit(actor)
                continue
            if queue:  # the worker's next item first: it runs while the caller handles this result
                submit(actor)
            yield item, result

    def close(self) -> None:
        import ray
        for a in self.actors:
            try:
                ray.kill(a)
            except Exception:  # pragma: no cover - already gone
                pass
        self.actors = []


class RolloutTask:
    """One rollout (an episode or a loading) numbered in the run's order."""

    def __init__(self, index: int, label: str):
        self.index, self.label = index, label

    def __repr__(self):
        return f"{self.label} {self.index}"


class RolloutFeed:
    """An endless queue for ItemPool (the training rollouts): numbered tasks from `start` on, one whenever a worker
    is free and `wanted()` holds; a requeued task (its worker died) runs first."""

    def __init__(self, start: int, label: str, wanted, workers: int):
        self.next, self.label, self.wanted, self.workers = start, label, wanted, workers
        self.first: deque = deque()

    def __len__(self):
        return self.workers if self.wanted() else 0

    def popleft(self) -> RolloutTask:
        if self.first:
            return self.first.popleft()
        task = RolloutTask(self.next, self.label)
        self.next += 1
        return task

    def appendleft(self, task: RolloutTask) -> None:
        self.first.appendleft(task)

    def __bool__(self):
        return bool(self.first) or self.wanted()


# ---- lhd eval ------------------------------------------------------------------------------------------------
class _EvalWorker:
    """One evaluation world (hrl.evaluate.EvalSession), built on the first item and kept."""

    def __init__(self, cfg, recorder=None):
        _worker_setup()
        self.cfg, self.recorder, self.session = cfg, recorder, None

    def pid(self) -> int:
        return os.getpid()

    def run(self, item) -> dict:
        from hrl.evaluate import EvalSession
        t0 = time.perf_counter()
        if self.session is None:
            self.session = EvalSession(self.cfg, self.recorder)
        t1, c1 = time.perf_counter(), time.process_time()
        recs = list(self.session.run(item))
        return {"records": recs, "worker": where(), "build_s": round(t1 - t0, 3),
                "wall_s": round(time.perf_counter() - t1, 3), "cpu_s": round(time.process_time() - c1, 3)}


def actor_class(cls, max_restarts: int = 3, max_task_retries: int = 3):
    import ray
    return ray.remote(num_cpus=1, max_restarts=max_restarts, max_task_retries=max_task_retries)(cls)


def run_eval_on_ray(cfg, ledger, recorder=None, address: str | None = None, workers: int | None = None,
                    num_cpus: int | None = None, max_restarts: int = 3, max_task_retries: int = 3) -> None:
    """Run the ledger's remaining plan items on Ray workers; each finished sequence is committed at once."""
    connect(address, num_cpus)
    items = ledger.todo()
    n = min(default_workers(workers), len(items))
    Worker = actor_class(_EvalWorker, max_restarts, max_task_retries)
    bar = None
    if cfg.progress:
        from tqdm import tqdm
        bar = tqdm(total=cfg.loadings, initial=len(ledger.recs) + sum(map(len, ledger.ahead.values())),
                   unit="loading", dynamic_ncols=True, leave=False)
    print(f"ray: {len(items)} sequences ({sum(len(it.indices) for it in items)} loadings) on {n} workers",
          file=sys.stderr, flush=True)

    def on_result(item, res):
        ledger.commit(item, res["records"])
        ledger.log(item, executor="ray", worker=res["worker"], wall_s=res["wall_s"], build_s=res["build_s"],
                   cpu_s=res["cpu_s"])
        if bar is not None:
            bar.update(len(res["records"]))
    # a worker keeps its world across sequences: every sequence starts from reset_pile with the plan's seeds, and a
    # world carries nothing across it (tests/hrl/test_ray.py::test_a_world_carries_no_history_across_piles)
    pool = ItemPool(lambda: Worker.remote(cfg, recorder), lambda a, it: a.run.remote(it), n)
    try:
        for item, res in pool.results(items):
            on_result(item, res)
    finally:
        pool.close()
        if bar is not None:
            bar.close()


# ---- lhd tune-alc ----------------------------------------------------------------------------------------------
class _TuneWorker:
    """lhd_taichi.alc_tuning's worker (its `_worker_init` once, `_evaluate` per job) in a Ray actor."""

    def __init__(self, env_config: str, env_overrides: dict):
        _worker_setup()
        from lhd_taichi import alc_tuning
        alc_tuning._worker_init(env_config, env_overrides)

    def pid(self) -> int:
        return os.getpid()

    def run(self, job) -> tuple:
        from lhd_taichi import alc_tuning
        return alc_tuning._evaluate(job)


class RayJobs:
    """The tuning jobs on Ray workers, with the part of multiprocessing.Pool's interface that tune-alc uses."""

    def __init__(self, env_config: str, env_overrides: dict, address: str | None = None, workers: int | None = None,
                 num_cpus: int | None = None, max_restarts: int = 3, max_task_retries: int = 3):
        connect(address, num_cpus)
        Worker = actor_class(_TuneWorker, max_restarts, max_task_retries)
        self.pool = ItemPool(lambda: Worker.remote(env_config, env_overrides), lambda a, job: a.run.remote(job),
                             default_workers(workers))

    def imap_unordered(self, fn, jobs):
        for _job, result in self.pool.results(list(jobs)):
            yield result

    def terminate(self) -> None:
        self.pool.close()

    def join(self) -> None:
        pass


# ---- lhd train (kind sac): rollout workers, one learner -------------------------------------------------------
class _RolloutWorker:
    """Runs whole episodes (loadings) with the policy weights it is sent and returns their transitions."""

    def __init__(self, cfg):
        _worker_setup()
        import dataclasses

        from hrl.envs import make_env
        from hrl.sac import SAC
        self.cfg = cfg
        self.env = make_env(cfg.env)
        small = dataclasses.replace(cfg.ma, sac=dataclasses.replace(cfg.ma.sac, buffer_size=cfg.ma.sac.batch_size,
                                                                         prior_fraction=0.0))  # acting only
        self.agent = SAC(self.env.observation_space, self.env.action_space, small, "cpu", seed=cfg.seed)
        self.version = -1

    def pid(self) -> int:
        return os.getpid()

    def rollout(self, episode: int, seed: int, version: int, weights, random_actions: bool) -> dict:
        import numpy as np
        import torch
        agent = self.agent
        if version != self.version:  # fresh weights from the learner (policy_state: actor + normaliser)
            agent.load_state_dict(weights, networks_only=True)
            self.version = version
        torch.manual_seed(seed)  # the policy's sampling noise: one stream per episode
        agent.rng = np.random.default_rng(seed)
        t0 = time.perf_counter()
        obs, _ = self.env.reset(seed=seed)
        codes = agent.encode(obs)
        first, rows, ret, done, info = codes, [], 0.0, False, {}
        while not done:
            a = agent.random_action() if random_actions else agent.act(codes)
            obs, r, term, trunc, info = self.env.step(a)
            nxt = agent.encode(obs)
            rows.append((a, float(r), nxt, bool(term)))
            ret += float(r)
            codes, done = nxt, bool(term or trunc)
        keep = {k: info[k] for k in ("mass", "duration", "energy", "failure") if k in info}
        return {"episode": episode, "version": version, "first": first, "rows": rows, "return": ret,
                "info": keep, "worker": where(), "wall_s": time.perf_counter() - t0}


def train_sac_on_ray(trainer, resume: bool = False, address: str | None = None, workers: int | None = None,
                     num_cpus: int | None = None, max_restarts: int = 3, max_task_retries: int = 3) -> dict:
    """hrl.trainer.SACTrainer's run with its episodes collected by Ray rollout workers.

    The learner (this process) keeps the replay buffer, the networks and the checkpoints. Each worker runs one
    whole episode (loading) at a time with the policy of the moment it was handed out; the learner adds the
    episode's transitions to the buffer when it returns and runs `updates_per_step` updates per transition; that
    worker was handed its next episode just before, with the weights of that moment (so it does not wait for the
    updates). The policy version counts the learner's insertions (one per episode), so an episode's *staleness*
    is the number of episodes inserted between its weights and its return: with W workers about W. It is logged
    per episode (TensorBoard `ray/staleness`) and counted
    (counters `ray_episodes`, `ray_staleness_sum`, `ray_staleness_max`; `ray_staleness_mean` in the result).
    Episode seeds follow the episode counter as in the serial run, but the policies acting differ (they lag), so
    a Ray run is not bit-identical to a serial one."""
    import numpy as np
    import ray
    cfg, agent, c = trainer.cfg, trainer.agent, trainer.counters
    if resume:
        trainer.restore()
    for k in ("ray_episodes", "ray_staleness_sum", "ray_staleness_max"):
        c.setdefault(k, 0)
    total = cfg.total_steps
    if total <= 0:
        raise ValueError("kind 'sac' needs total_steps > 0")
    connect(address, num_cpus)
    n = default_workers(workers)
    Worker = actor_class(_RolloutWorker, max_restarts, max_task_retries)
    trainer.open_writer()
    trainer._clock_start()
    version = 0
    weights = {"v": -1, "ref": None}

    def current():
        if weights["v"] != version:
            weights["ref"], weights["v"] = ray.put(agent.policy_state()), version
        return weights["ref"]

    def call(actor, task):  # episode seeds follow the episode counter as in the serial run
        seed = (cfg.seed * 1_000_003 + task.index) % 2**31
        return actor.rollout.remote(task.index, seed, version, current(), not agent.ready())

    bar = trainer.progress_bar(total, c["steps"], "step")
    pool = ItemPool(lambda: Worker.remote(cfg), call, n)
    feed = RolloutFeed(c["episodes"], "episode", lambda: c["steps"] < total, n)
    info: dict = {}
    try:
        for _task, res in pool.results(feed):
            res = _writable(res)  # (Ray's zero-copy arrays are read-only)
            codes = res["first"]
            agent.observe(codes)
            for a, r, nxt, term in res["rows"]:
                agent.observe(nxt)
                agent.buffer.add(codes, a, r, nxt, term)
                codes = nxt
                c["steps"] += 1
                if agent.ready():
                    for _ in range(agent.sac.updates_per_step):
                        info = agent.update()
                    if c["steps"] % cfg.log_every == 0:
                        trainer.log(info, c["steps"])
            stale = version - res["version"]
            version += 1
            c["episodes"] += 1
            c["ray_episodes"] += 1
            c["ray_staleness_sum"] += stale
            c["ray_staleness_max"] = max(c["ray_staleness_max"], stale)
            trainer.returns.append(res["return"])
            wall, cpu = trainer.elapsed()
            trainer.log({"episode/return": res["return"], "ray/staleness": stale, "ray/policy_version": version,
                         "ray/episode_wall_s": res["wall_s"], "time/wall_h": wall / 3600, "time/cpu_h": cpu / 3600},
                        c["steps"])
            if bar is not None:
                bar.update(len(res["rows"]))
            if c["steps"] - c["last_ckpt"] >= cfg.checkpoint_every:
                trainer.save()
        trainer.save()
    finally:
        pool.close()
        if bar is not None:
            bar.close()
        if trainer.writer is not None:
            trainer.writer.close()
    return dict(c, mean_return_last5=float(np.mean(list(trainer.returns)[-5:])),
                ray_staleness_mean=c["ray_staleness_sum"] / max(1, c["ray_episodes"]), ray_workers=n)


# ---- lhd train (kind options): rollout workers over whole loadings, the OptionsTrainer as the learner ------------
class _OptionsWorker:
    """An OptionsTrainer of its own (env, teacher, acting copies of the MA and the MPA with tiny buffers) that
    collects whole loadings (`OptionsTrainer.collect_loading(learn=False)`) with the weights it is sent. It keeps
    its own pile across loadings, replaced on the curriculum's cadence of the learner's loading count."""

    def __init__(self, cfg):
        _worker_setup()
        from hrl.options import OptionsTrainer
        self.tr = OptionsTrainer(cfg)
        self.versions = {"ma": -1, "mpa": -1}

    def pid(self) -> int:
        return os.getpid()

    def rollout(self, task: dict, weights: dict) -> dict:
        import numpy as np
        import torch
        tr, c0, t0 = self.tr, time.process_time(), time.perf_counter()
        for name, agent in (("ma", tr.ma), ("mpa", tr.mpa)):
            if agent is not None and weights.get(name) is not None and self.versions[name] != task["version"]:
                agent.load_state_dict(weights[name], networks_only=True)
                self.versions[name] = task["version"]
        torch.manual_seed(task["seed"])  # the policies' sampling noise: one stream per loading
        tr.rng = np.random.default_rng(task["seed"])  # piles, positions, reset seeds
        for agent in (tr.ma, tr.mpa):
            if agent is not None:
                agent.rng = np.random.default_rng(task["seed"] + 1)
        tr.counters["loadings"] = task["loadings"]  # the curriculum's lesson is the learner's
        tr.acting = task["acting"]
        lo = tr.collect_loading(learn=False)
        st = lo.pop("staged")
        lo["staged"] = {"seen": [codes for _agent, codes in st.seen], "rows": [row for _buf, row in st.rows]}
        return {"loading": lo, "version": task["version"], "index": task["index"], "worker": where(),
                "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0}


def worker_config(cfg, agent_cfgs: dict):
    """The rollout worker's config: the learner's, with the agents' network shapes as built (init files
    included) and buffers only as large as acting needs; no init files (the weights come from the learner), no
    RLPD prior, no scripted MPA phase (it runs in the learner)."""
    import dataclasses

    def acting(a):
        return dataclasses.replace(a, sac=dataclasses.replace(a.sac, buffer_size=a.sac.batch_size, prior_fraction=0.0))
    return dataclasses.replace(cfg, init_ma=None, init_mpa=None, init_ma_full=False, mpa_prior_controller=None,
                               mpa_prior_loadings=0, mpa_pretrain_updates=0, pretrain_updates=0, dagger_rounds=0,
                               pretrain_final_updates=0, ma=acting(agent_cfgs["ma"]),
                               mpa=acting(agent_cfgs["mpa"]), prior_loadings=0,
                               progress=False)


def collect_options_on_ray(trainer, more, bar=None, address: str | None = None, workers: int | None = None,
                           num_cpus: int | None = None, max_restarts: int = 3, max_task_retries: int = 3) -> None:
    """hrl.options.OptionsTrainer's online loadings collected by Ray rollout workers, until `more()` is false.

    The learner (this process) keeps the buffers, the networks, the updates and the checkpoints: a loading that
    comes back enters the buffers and is followed by the updates the serial run interleaves with its steps
    (steps x updates_per_step for the MA; the MPA's per loading); that worker was handed its next loading just
    before, with the weights of that moment, so the loadings and the updates overlap. Staleness as in kind sac:
    the loadings inserted between a loading's weights and its return (about W with W workers), logged
    (`ray/staleness`) and counted (`ray_episodes`, `ray_staleness_sum`, `ray_staleness_max`).
    The workers' CPU time is counted in the run's CPU hours (`ray_worker_cpu_s`). Default workers: the
    cluster's CPUs less one (the learner's updates take a core). Not bit-identical to the serial run: the
    policies act with lag, each worker has its own pile, the updates follow a loading instead of each step."""
    import ray

    from hrl.options import Staged
    cfg, c = trainer.cfg, trainer.counters
    for k in ("ray_episodes", "ray_staleness_sum", "ray_staleness_max"):
        c.setdefault(k, 0)
    c.setdefault("ray_worker_cpu_s", 0.0)
    connect(address, num_cpus)
    n = int(workers) if workers else max(1, int(ray.cluster_resources().get("CPU", 2)) - 1)
    Worker = actor_class(_OptionsWorker, max_restarts, max_task_retries)
    wcfg = worker_config(cfg, trainer.agent_cfgs)
    version = [0]
    cache = {"v": -1, "ref": None}

    def weights():
        if cache["v"] != version[0]:
            w = {"ma": trainer.ma.policy_state(), "mpa": None if trainer.mpa is None else trainer.mpa.policy_state()}
            cache["ref"], cache["v"] = ray.put(w), version[0]
        return cache["ref"]

    def call(actor, task):
        t = {"index": task.index, "seed": (cfg.seed * 1_000_003 + 7919 + task.index) % 2**31,
             "loadings": c["loadings"], "version": version[0],
             "acting": {"ma": trainer.ma_acts(), "mpa": True if trainer.mpa is None else trainer.mpa_acts()}}
        return actor.rollout.remote(t, weights())

    def wanted() -> bool:  # a loading budget is met exactly; a CPU budget may be passed by the loadings in flight
        return more() and (not cfg.total_loadings or feed.next < cfg.total_loadings)

    feed = RolloutFeed(c["loadings"], "loading", wanted, n)
    print(f"ray: loadings on {n} rollout workers, the learner here", file=sys.stderr, flush=True)
    pool = ItemPool(lambda: Worker.remote(wcfg), call, n)
    try:
        for _task, res in pool.results(feed):
            lo = _writable(res["loading"])  # (Ray's zero-copy arrays are read-only)
            st = Staged()
            st.seen = [(trainer.ma, codes) for codes in lo["staged"]["seen"]]
            st.rows = [(trainer.ma.buffer, row) for row in lo["staged"]["rows"]]
            lo["staged"] = st
            trainer.finish_loading(lo, bar)
            stale = version[0] - res["version"]
            version[0] += 1
            c["ray_episodes"] += 1
            c["ray_staleness_sum"] += stale
            c["ray_staleness_max"] = max(c["ray_staleness_max"], stale)
            c["ray_worker_cpu_s"] += res["cpu_s"]
            trainer.log({"ray/staleness": stale, "ray/policy_version": version[0], "ray/loading_wall_s": res["wall_s"],
                         "ray/loading_cpu_s": res["cpu_s"]}, c["steps"])
            trainer.checkpoint_if_due()
    finally:
        pool.close()


def _writable(x):
    import numpy as np
    if isinstance(x, np.ndarray):
        return np.array(x)
    if isinstance(x, dict):
        return {k: _writable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)) and not hasattr(x, "_fields"):
        return type(x)(_writable(v) for v in x)
    return x


