"""A cheap per-phase wall-clock profiler for the control step (off by default).

`CoupledWorld.prof` is a `PhaseProfiler`; the world, `LoadingCore` and the vector envs wrap their
phases in `with prof("soil"): ...`. Disabled (the default) a phase costs one attribute test and a
shared no-op context manager (well under a microsecond); enabled, two `time.perf_counter` calls.
Times are exclusive: a phase opened inside another is subtracted from the outer one, so the
phases add up to the time spent inside any of them. `lhd bench env` enables it and reports
`ms_per_step()` next to the wall time per control step ("rest" = wall - the named phases).

Phases used by lhd_taichi (ms per control step in the bench's "phases_ms"):
  soil         MPMSolver.step (the CFL substeps), the soil speed guard
  pybullet     Loader.set_command, step_physics, pop_control_step
  coupling     the bucket's pose/velocity read from PyBullet, the tool-state transfer to the solver
               (set_tool_state), the wrench applied to the bucket link
  measurements the particle read, the bucket's hull mass and the rest of `Measurements`
  surface      the heightmap, its triangle mesh and the ray-casting scene builds (soil + boxes)
  cameras      the depth images' ray casts
  lidar        the lidar's ray casts
  rewards      the reward terms, the end-state check, info
  reset        an (auto)reset inside the timed loop: the dump, the vehicle's fresh PyBullet world
"""
from __future__ import annotations

import time
from contextlib import nullcontext

_NULL = nullcontext()

PHASES = ("soil", "pybullet", "coupling", "measurements", "surface", "cameras", "lidar", "rewards", "reset")


class _Phase:
    __slots__ = ("p", "name", "t0", "inner")

    def __init__(self, p: "PhaseProfiler", name: str):
        self.p, self.name = p, name

    def __enter__(self):
        self.inner = 0.0
        self.p._stack.append(self)
        self.t0 = time.perf_counter()
        return self

    def __exit__(self, *exc):
        dt = time.perf_counter() - self.t0
        st = self.p._stack
        st.pop()
        if st:
            st[-1].inner += dt
        tot = self.p.totals
        tot[self.name] = tot.get(self.name, 0.0) + dt - self.inner
        return False


class PhaseProfiler:
    """Accumulates exclusive wall time per named phase while `enabled`."""

    def __init__(self, enabled: bool = False):
        self.enabled = bool(enabled)
        self.totals: dict[str, float] = {}
        self._stack: list[_Phase] = []

    def __call__(self, name: str):
        if not self.enabled:
            return _NULL
        return _Phase(self, name)

    def reset(self) -> None:
        self.totals = {}
        self._stack = []

    def snapshot(self) -> dict[str, float]:
        """Accumulated seconds per phase."""
        return dict(self.totals)

    @staticmethod
    def ms_per_step(totals: dict[str, float], steps: int, wall_s: float | None = None) -> dict[str, float]:
        """{phase: ms per step} over `steps`, every PHASES key present, plus "rest" (wall - phases)
        and "total" when the wall time is given."""
        out = {k: 1e3 * totals.get(k, 0.0) / max(steps, 1) for k in PHASES}
        for k, v in totals.items():
            if k not in out:
                out[k] = 1e3 * v / max(steps, 1)
        if wall_s is not None:
            tot = 1e3 * wall_s / max(steps, 1)
            out["rest"] = tot - sum(out.values())
            out["total"] = tot
        return {k: round(v, 3) for k, v in out.items()}


NULL_PROFILER = PhaseProfiler(False)


def profiler_of(world) -> PhaseProfiler:
    """The world's profiler, or a disabled one (test doubles have none)."""
    return getattr(world, "prof", None) or NULL_PROFILER
