"""Process-wide Taichi runtime guard.

Taichi must be initialised exactly once per process: a second ``ti.init`` silently
invalidates every existing field. :func:`init` calls ``ti.init`` the first time and, on later
calls, checks that the requested settings match the running ones (raising
:class:`RuntimeConfigError` otherwise). Every solver calls ``init()`` with no arguments, which
accepts whatever is running (CPU, all cores, seed 0 by default).
"""
from __future__ import annotations

import os
import threading

from . import affinity

_lock = threading.Lock()
_state: dict | None = None


class RuntimeConfigError(RuntimeError):
    """ti.init was already called with different settings."""


#: sub-folder of the offline cache for the compile settings below that Taichi's cache key omits
CACHE_TAG = "no-mt-loop"


def init(arch: str | None = None, threads: int | None = None, seed: int | None = None,
         debug: bool = False, advanced_optimization: bool | None = None) -> dict:
    """Initialise Taichi once. ``arch``: "cpu" (default), "cuda", "vulkan", "gpu".

    ``threads``: CPU threads (default: all cores). ``seed``: ti.random seed (the solver does not
    use ti.random; all randomness comes from numpy). ``advanced_optimization``: Taichi's extra IR
    passes (default: the environment's ``LHD_TI_ADVANCED_OPT``, else off): on this machine they cost
    5x the compile time of a solver and gave no speed (docs/soil_mpm.md, "Compile time").
    Returns the running settings. Passing ``None`` for a setting accepts the running value.
    """
    global _state
    with _lock:
        if _state is not None:
            req = {"arch": arch, "threads": threads, "seed": seed, "debug": debug if debug else None,
                   "advanced_optimization": advanced_optimization}
            for k, v in req.items():
                if v is not None and _state[k] != v:
                    raise RuntimeConfigError(
                        f"soil_mpm.runtime.init: taichi already initialised with {k}={_state[k]!r}; "
                        f"cannot change it to {v!r} in this process (ti.init runs once per process)")
            return dict(_state)
        import taichi as ti
        os.environ.setdefault("TI_OFFLINE_CACHE_FILE_PATH",
                              os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), ".cache", "taichi"))
        arch = arch or os.environ.get("LHD_TI_ARCH", "cpu")
        archs = {"cpu": ti.cpu, "cuda": ti.cuda, "vulkan": ti.vulkan, "gpu": ti.gpu, "metal": ti.metal}
        if arch not in archs:
            raise RuntimeConfigError(f"soil_mpm.runtime.init: unknown arch '{arch}' (choose from {sorted(archs)})")
        if threads is None:
            threads = _default_threads()
        if threads < 1:
            raise RuntimeConfigError(f"soil_mpm.runtime.init: threads must be >= 1, got {threads}")
        seed = 0 if seed is None else int(seed)
        if advanced_optimization is None:
            env_o = os.environ.get("LHD_TI_ADVANCED_OPT", "0")
            if env_o not in ("0", "1"):
                raise RuntimeConfigError(f"soil_mpm.runtime.init: LHD_TI_ADVANCED_OPT must be 0 or 1, got {env_o!r}")
            advanced_optimization = env_o == "1"
        # the offline cache's cap: Taichi's default 100 MB is about what the suite and the benches compile, and past
        # it an LRU clean-up evicts a quarter of the kernels at every exit (ninth sitting: the dump's kernel compiled
        # again, 1.5-1.9 s, in consecutive processes with the same field layout, the cache at 91-105 MB)
        kw = dict(arch=archs[arch], random_seed=seed, debug=debug, default_fp=ti.f32,
                  offline_cache=True, log_level=ti.WARN, advanced_optimization=bool(advanced_optimization),
                  offline_cache_max_size_of_files=1 << 30)
        if arch == "cpu":
            kw["cpu_max_num_threads"] = threads
            # Taichi's CPU pass make_cpu_multithreading_loop cuts every range-for into contiguous chunks
            # of at least 512 iterations, so a loop over a few P2G partitions (E * K iterations, each a
            # whole chunk of the active list) ran as one chunk on one thread: the partitioned P2G and the
            # fused G2P + P2G never used the second core (measured 18 Dec: cpu/wall 1.0 for 2-256
            # iterations, 1.9 without the pass). Without it the runtime hands out block_dim tasks.
            kw["make_cpu_multithreading_loop"] = False
            # Taichi's offline-cache key leaves that setting out: kernels cached with it on would be
            # reused, so this setting's kernels live in a folder of their own (set through the variable
            # itself: Taichi warns when an argument overrides it; child processes inherit the folder)
            base = os.environ["TI_OFFLINE_CACHE_FILE_PATH"].rstrip(os.sep)
            if os.path.basename(base) != CACHE_TAG:
                os.environ["TI_OFFLINE_CACHE_FILE_PATH"] = os.path.join(base, CACHE_TAG)
        serial = _serial_loops(arch, threads)
        try:  # checked before ti.init, which runs once
            want_pin = arch == "cpu" and not serial and affinity.enabled(threads)
        except ValueError as e:  # a bad LHD_TI_PIN_THREADS
            raise RuntimeConfigError(f"soil_mpm.runtime.init: {e}") from None
        from .taichi_frontend import install
        install()  # memoised front-end lookups: about half of a solver's compile time (docs/soil_mpm.md)
        ti.init(**kw)
        # one pool worker per core: unpinned, the woken workers often share one core (soil_mpm/affinity.py)
        pinned = affinity.pin_pool(threads) if want_pin else []
        _state = {"arch": arch, "threads": threads, "seed": seed, "debug": debug,
                  "advanced_optimization": bool(advanced_optimization),
                  "serial_loops": serial, "pinned_workers": len(pinned)}
        return dict(_state)


def _serial_loops(arch: str, threads: int) -> bool:
    """Whether the solvers' kernels run their loops on the calling thread (``ti.loop_config(serialize=True)``): on by
    default in one-thread CPU processes (training and evaluation workers, the process vector env's workers, the test
    suite); ``LHD_TI_SERIAL_LOOPS=0`` keeps the parallel schedule there too.

    On the CPU Taichi's launching thread runs no parallel loop itself: it hands each one to the thread pool and sleeps
    until the pool is done, even with one pool thread, so a one-thread run pays two thread switches per parallel
    loop (about 90 a control step). On this project's 2-core VMs that cost 19 % of a one-thread env step's CPU
    (median of 7 alternated pairs, 23 Dec; docs/soil_mpm.md, "Speed design"). Serial code is compiled separately; the
    soil step in one launch (soil_mpm/step.py, the CPU's default since 24 Dec) gives the same bits either way, the
    launch-a-phase path (LHD_SOIL_ONE_LAUNCH=0) and other kernels may round a few operations differently; each is
    reproducible, and the pile cache keeps the two schedules' piles apart (`piles.pile_cache_key`). It applies only
    with one CPU thread."""
    env = os.environ.get("LHD_TI_SERIAL_LOOPS", "1")
    if env not in ("0", "1"):
        raise RuntimeConfigError(f"soil_mpm.runtime.init: LHD_TI_SERIAL_LOOPS must be 0 or 1, got {env!r}")
    return env == "1" and arch == "cpu" and threads == 1


def _default_threads() -> int:
    """The CPU thread count init() takes when given none: LHD_TI_THREADS, else every core."""
    env_t = os.environ.get("LHD_TI_THREADS")
    return int(env_t) if env_t else (os.cpu_count() or 1)


def loop_schedule() -> str:
    """"serial" or "parallel": this process's loop schedule (`_serial_loops`), the running one after init(), else the
    one init() would choose from the environment. The two round differently (the pile cache keeps them apart)."""
    if _state is not None:
        serial = _state["serial_loops"]
    else:
        serial = _serial_loops(os.environ.get("LHD_TI_ARCH", "cpu"), _default_threads())
    return "serial" if serial else "parallel"


def settings() -> dict | None:
    """The running settings, or None before init()."""
    return None if _state is None else dict(_state)
