"""Vector env over worker processes: one MuckingEnv (its own CoupledWorld, n_envs = 1) per process,
one Taichi thread each, so that N environments use N cores with no GIL or shared solver between
them. Beside `lhd_taichi.vector.MuckingVectorEnv` (N slots in one world, one solver with a
leading env axis, one process).

`ProcessVectorEnv(num_envs, config, overrides, seed=, shared_memory=True)` is Gymnasium's
`AsyncVectorEnv` (spawned workers, observations through shared memory, SAME_STEP autoreset:
the observation returned when a loading ends is the next loading's first, the ending step's
observation and info in `info["final_obs"]` / `info["final_info"]` masked by `info["_final_obs"]`,
as `MuckingVectorEnv`), so `RslRlVecEnv` wraps either. The workers get `LHD_TI_THREADS=1`
(`soil_mpm.runtime.init` reads it) and one BLAS/OpenMP thread; the spaces come from a world-less
MuckingEnv in the parent (the parent builds no world and does not initialise Taichi).

Privileged per-env access goes through `call`: `venv.call("measurements")` (a tuple of
`Measurements`), `venv.call("target_y")`, `venv.call("reset_pile", pile_shape=...)`,
`venv.call("profile", True)` / `venv.call("profile_snapshot")` (the workers' `PhaseProfiler`).
`make_vec_env(num_envs, ..., kind="process"|"batched"|"auto")` builds either.
"""
from __future__ import annotations

import contextlib
import multiprocessing
import os
import time
from typing import Any, Mapping

import numpy as np
from gymnasium.vector import AsyncVectorEnv, AutoresetMode

from .config import EnvConfig, load_env_config
from .envs import MuckingEnv
from .profiling import profiler_of

#: environment variables a worker process starts with (one thread for Taichi, BLAS and OpenMP)
WORKER_ENV = {"LHD_TI_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@contextlib.contextmanager
def worker_environment():
    """WORKER_ENV in os.environ while worker processes are spawned (they read it at their start), then as before."""
    saved = {k: os.environ.get(k) for k in WORKER_ENV}
    os.environ.update(WORKER_ENV)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def pin_workers_enabled(num_envs: int) -> bool:
    """Whether ProcessVectorEnv pins its workers, one to each allowed CPU: Linux, LHD_PIN_WORKERS not 0, and one worker
    for each CPU this process may use (with fewer, pinned workers would crowd the first CPUs; with more, they would
    share some). Measured (ninth sitting, `lhd bench env --set preset=train --modes process --repeat 3`, alternated):
    see docs/lhd_taichi.md, section 9."""
    env = os.environ.get("LHD_PIN_WORKERS", "1")
    if env not in ("0", "1"):
        raise ValueError(f"LHD_PIN_WORKERS must be 0 or 1, got {env!r}")
    return env == "1" and hasattr(os, "sched_setaffinity") and len(os.sched_getaffinity(0)) == num_envs


def pin_worker(index: int) -> None:
    """Pin this (worker) process to the index-th CPU it may use (which core a worker runs on never changes what it
    computes)."""
    cpus = sorted(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpus[index % len(cpus)]})


class _SpacesOnlyWorld:
    """Just enough of the world protocol for MuckingEnv.__init__ (spaces, metadata): no soil, no PyBullet."""
    n_envs = 1

    def __init__(self):
        from lhd_common import load_drift
        self.drift = load_drift()


class WorkerMuckingEnv(MuckingEnv):
    """MuckingEnv with the worker-side calls of ProcessVectorEnv (profiling; resets timed as "reset")."""

    def reset(self, *, seed=None, options=None):
        t0 = time.perf_counter()
        with profiler_of(self.world)("reset"):
            out = super().reset(seed=seed, options=options)
        if self._timing and self._times:  # an autoreset belongs to the vector step that ended the loading
            self._times[-1] += time.perf_counter() - t0
        return out

    _timing = False  # while profiling, each step's wall time in this worker is kept (`step_times`)

    def step(self, action):
        if not self._timing:
            return super().step(action)
        t0 = time.perf_counter()
        out = super().step(action)
        self._times.append(time.perf_counter() - t0)
        return out

    def profile(self, enabled: bool = True, reset: bool = True) -> None:
        prof = getattr(self.world, "prof", None)
        if prof is not None:
            if reset:
                prof.reset()
            prof.enabled = bool(enabled)
        if reset or not hasattr(self, "_times"):
            self._times = []
        self._timing = bool(enabled)

    def profile_snapshot(self) -> dict:
        prof = getattr(self.world, "prof", None)
        return {} if prof is None else prof.snapshot()

    def step_times(self) -> list:
        """The wall time (s) of each step this worker took while profiling (since `profile(True)`): the bench's
        measure of how long a vector step waits for its slowest worker."""
        return list(getattr(self, "_times", []))

    def cpu_affinity(self) -> list:
        """The CPUs this worker process may run on (one when ProcessVectorEnv pinned it)."""
        return sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []

    def particle_count(self) -> int:
        return int(self.world.soil.particle_count(self.index)) if hasattr(self.world, "soil") else 0


class _EnvFactory:
    """Picklable env_fn: in a worker process the real env; in the parent process (AsyncVectorEnv's
    dummy env, for the spaces) a world-less one."""

    def __init__(self, cfg: EnvConfig, seed: int | None, world_factory=None, index: int = 0, pin: bool = False):
        self.cfg, self.seed, self.world_factory, self.index, self.pin = cfg, seed, world_factory, index, pin

    def __call__(self):
        if multiprocessing.parent_process() is None:
            return MuckingEnv(self.cfg, world=_SpacesOnlyWorld())
        os.environ.update(WORKER_ENV)
        if self.pin:
            pin_worker(self.index)
        world = None if self.world_factory is None else self.world_factory(self.cfg)
        return WorkerMuckingEnv(self.cfg, world=world, seed=self.seed)


class ProcessVectorEnv(AsyncVectorEnv):
    """N MuckingEnvs in N spawned worker processes (Gymnasium AsyncVectorEnv, SAME_STEP autoreset)."""

    def __init__(self, num_envs: int, config: str | Mapping[str, Any] | EnvConfig | None = "env",
                 overrides: Mapping[str, Any] | None = None, *, seed: int | None = None,
                 shared_memory: bool = True, context: str = "spawn", world_factory=None):
        """world_factory: a picklable callable cfg -> world run in each worker (a test double);
        default: each worker's own CoupledWorld."""
        if int(num_envs) < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.cfg = load_env_config(config, overrides)
        pin = pin_workers_enabled(int(num_envs))
        fns = [_EnvFactory(self.cfg, None if seed is None else seed + i, world_factory, i, pin)
               for i in range(int(num_envs))]
        with worker_environment():
            super().__init__(fns, shared_memory=shared_memory, copy=True, context=context,
                             autoreset_mode=AutoresetMode.SAME_STEP)

    def step(self, actions):
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.num_envs, 4) or not np.all(np.isfinite(a)):
            raise ValueError(f"actions must be a finite ({self.num_envs}, 4) array, got shape {a.shape}")
        return super().step(np.clip(a, -1.0, 1.0))


def make_vec_env(num_envs: int, config: str | Mapping[str, Any] | EnvConfig | None = "env",
                 overrides: Mapping[str, Any] | None = None, *, seed: int | None = None, kind: str = "auto"):
    """A vector env of `num_envs` loaders: kind "process" (ProcessVectorEnv, one process per env),
    "batched" (MuckingVectorEnv, one world in this process) or "auto" (= DEFAULT_KIND: the one
    `lhd bench env` measured fastest in aggregate; "batched" for a single env)."""
    kind = DEFAULT_KIND if kind == "auto" else kind
    if kind == "process" and int(num_envs) > 1:
        return ProcessVectorEnv(num_envs, config, overrides, seed=seed)
    if kind in ("process", "batched"):
        from .vector import MuckingVectorEnv
        return MuckingVectorEnv(num_envs, config, overrides, seed=seed)
    raise ValueError(f"vector env kind must be 'process', 'batched' or 'auto', got {kind!r}")


#: the vector env `make_vec_env(kind="auto")` builds (see docs/lhd_taichi.md, section 9): train pile,
#: active-zone solver, 2 envs, one sitting (load 1.5-3): 2 worker processes 2.93x real time in
#: aggregate, the batched world 1.30x, one env 1.60x (a one-thread worker's soil step costs what a
#: two-thread one does; the batched world's soil costs 2.4x one env's). On the small test pile under
#: more load (another job holding about a core) batched was ahead by ~10 %; process is the default.
DEFAULT_KIND = "process"
