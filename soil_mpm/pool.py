"""Solvers lent and reused across studies of one shape, in one process.

Every `MPMSolver` instance compiles its kernels anew: its fields are compile-time constants of its kernels and
Taichi's offline cache tells instances apart, so a second solver of the same shape costs as much as the first
(about 20 CPU-s on the 2-core machine with the front-end memo, 40 with an empty cache; docs/soil_mpm.md,
"Compile time"). Studies that build many solvers of one shape in one process (the validation scenarios, a
parameter sweep, the test suite, one world after another) borrow them here instead::

    with pool.borrowed(n_envs=1, max_particles=50000, cfg=cfg, drift=drift) as solver:
        ...

An idle solver built with equal arguments (the whole `SoilConfig` and `DriftGeometry`, compared by value) is
returned after `MPMSolver.reinit()`, which puts it in the state of a new instance (the same calls then give
the same results, bit for bit: tests/soil/test_pool.py); otherwise a new one is built. A solver is lent to one
borrower at a time; a borrower that never gives it back only costs the next borrower a new build (the pool
holds lent solvers, as Taichi holds their fields until the process ends anyway). The pool
keeps at most `MAX_IDLE` idle solvers (the least recently returned go first; their memory is Taichi's until the
process ends).
"""
from __future__ import annotations

import threading
from contextlib import contextmanager
from dataclasses import asdict

from lhd_common.drift import DriftGeometry, load_drift

from .config import SoilConfig, load_soil_config
from .solver import MPMSolver

MAX_IDLE = 4

_lock = threading.Lock()
_idle: list[tuple[str, MPMSolver]] = []   # oldest first
_lent: dict[int, tuple[str, MPMSolver]] = {}  # id(solver) -> (key, solver): held, so an id is never reused


def _key(n_envs: int, max_particles: int, cfg: SoilConfig, drift: DriftGeometry) -> str:
    # repr of floats round-trips exactly: equal keys mean equal constructor arguments
    return repr((int(n_envs), int(max_particles), asdict(cfg), asdict(drift)))


def borrow(n_envs: int = 1, max_particles: int = 60000, cfg: SoilConfig | None = None,
           drift: DriftGeometry | None = None, cls: type = MPMSolver) -> MPMSolver:
    """A solver as `cls(n_envs, max_particles, cfg, drift)` would build it: an idle one of the same class and
    arguments, reinitialised, or a new one. Give it back with `give_back` (or use `borrowed`)."""
    cfg = cfg if cfg is not None else load_soil_config()
    drift = drift if drift is not None else load_drift()
    key = _key(n_envs, max_particles, cfg, drift)
    with _lock:
        for i in range(len(_idle) - 1, -1, -1):
            if _idle[i][0] == key and type(_idle[i][1]) is cls:
                solver = _idle.pop(i)[1]
                break
        else:
            solver = None
    if solver is None:
        solver = cls(n_envs=n_envs, max_particles=max_particles, cfg=cfg, drift=drift)
    else:
        solver.reinit()
    with _lock:
        _lent[id(solver)] = (key, solver)
    return solver


def give_back(solver: MPMSolver) -> None:
    """Return a borrowed solver; the caller must not use it afterwards. A solver this pool did not lend, or
    one given back twice, is refused (ValueError), so two borrowers can never hold one solver."""
    with _lock:
        entry = _lent.pop(id(solver), None)
        if entry is None:
            raise ValueError("soil_mpm.pool.give_back: this solver was not lent by the pool (or was given back already)")
        _idle.append((entry[0], solver))
        del _idle[:-MAX_IDLE]


@contextmanager
def borrowed(n_envs: int = 1, max_particles: int = 60000, cfg: SoilConfig | None = None,
             drift: DriftGeometry | None = None, cls: type = MPMSolver):
    """`borrow` for the body of a with-block, given back at its end (also on an exception: `reinit` clears
    whatever state the failure left)."""
    solver = borrow(n_envs, max_particles, cfg, drift, cls)
    try:
        yield solver
    finally:
        give_back(solver)


def idle_count() -> int:
    """Idle solvers held (for tests and diagnostics)."""
    with _lock:
        return len(_idle)
