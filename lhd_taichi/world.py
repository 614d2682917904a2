"""The coupled world: N loaders (one PyBullet client each, `vehicle.loader.Loader`) and one soil
solver with a leading environment axis (`soil_mpm.solver.MPMSolver`), stepped in lockstep.

Coupling (explicit, staggered), per physics step of `physics_dt` (default 1/128 s, 8 per
16 Hz control step), for every environment at once:

1. read the bucket link's pose and (linear, angular) velocity from PyBullet;
2. hand them to the soil as the tool state (`set_tool_state`); the soil advances its CFL
   substeps over the physics step with the tool moving rigidly along that velocity
   (the pose interpolated within the step), and returns the mean reaction force and torque
   on the tool (about the bucket link origin) over the step;
3. apply that wrench to the bucket link (`apply_bucket_wrench`) and take the PyBullet step.

So the vehicle feels, during step k, the soil's reaction to the tool motion of step k computed
from the velocity at the start of step k, while PyBullet's semi-implicit Euler moves the bucket at
the velocity of step k+1: the soil sees the tool one physics step late. On the soil's elastic
support (about 2.6e7 N/m under a held bucket) that lag pumps the bucket's 8 Hz vertical mode at
1/64 s (it grows) and not at 1/128 s (it decays); hence the default (docs/lhd_taichi.md §1).
`tests/env/test_coupled.py` checks that a bucket resting in the pile neither oscillates nor
sinks through.

Loaded mass = the mass of the particles inside the convex hull of the bucket's `hull_points`
(the paper's definition). After each loading the particles inside the hull are removed
(dumped) and the loader goes back to its start pose (`reset_vehicle`); the pile persists.

Named shortcuts: the soil surface seen by the cameras/lidar is a heightmap of the particles
outside the bucket (max particle height per 0.32 m column + half a particle spacing); the
material inside the bucket is not drawn (the bucket's boxes are).
"""
from __future__ import annotations

import hashlib
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from lhd_common import load_drift
from lhd_common.geometry import quat_to_matrix

from .config import EnvConfig
from .measurements import Measurements
from .profiling import PhaseProfiler

CACHE_DIR = Path(os.environ.get("LHD_CACHE_DIR", Path(__file__).resolve().parent.parent / ".cache" / "piles"))
HEIGHTMAP_DX = 0.32  # m, column size of the surface heightmap (the paper's terrain grid)
SoilSimulationError = RuntimeError  # replaced by soil_mpm's classes when a world is built
ToolOutsideGridError = ValueError


def hull_halfspaces(points: np.ndarray) -> np.ndarray:
    """(F, 4) outward half-spaces a.x + b <= 0 of the convex hull of points (bucket frame)."""
    from scipy.spatial import ConvexHull
    h = ConvexHull(np.asarray(points, float))
    return h.equations


def inside_hull(x_local: np.ndarray, eqs: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    return np.all(x_local @ eqs[:, :3].T + eqs[:, 3] <= tol, axis=1)


def pile_surface(shape: str, xs: np.ndarray, ys: np.ndarray, crest: float, drift, toe_x: float,
                 face_slope_deg: float, relief: float) -> np.ndarray:
    """Initial pile surface z(x, y) of the paper's four shapes (Fig. 2), before settling.

    The face rises from the toe at `face_slope_deg` to a crest height that varies across the
    drift: convex (highest on the centre line), concave (lowest on it), left/right skewed
    (highest at y = +hw / -hw). `relief` is the crest height difference as a fraction.
    """
    hw = drift.half_width
    u = np.clip(ys / hw, -1, 1)
    f = {"convex": 1.0 - relief * u ** 2, "concave": 1.0 - relief * (1.0 - u ** 2),
         "left_skewed": 1.0 - 0.5 * relief * (1.0 - u), "right_skewed": 1.0 - 0.5 * relief * (1.0 + u)}
    if shape not in f:
        raise ValueError(f"unknown pile shape '{shape}'")
    H = crest * f[shape]
    X, _ = np.meshgrid(xs, ys, indexing="ij")
    face = math.tan(math.radians(face_slope_deg)) * (X - toe_x)
    return np.clip(np.minimum(face, H[None, :]), 0.0, None)


def pile_surface_at(shape, x, y, crest, drift, toe_x, face_slope_deg, relief):
    """`pile_surface` at scattered points (x, y)."""
    hw = drift.half_width
    u = np.clip(np.asarray(y, float) / hw, -1, 1)
    f = {"convex": 1.0 - relief * u ** 2, "concave": 1.0 - relief * (1.0 - u ** 2),
         "left_skewed": 1.0 - 0.5 * relief * (1.0 - u), "right_skewed": 1.0 - 0.5 * relief * (1.0 + u)}
    if shape not in f:
        raise ValueError(f"unknown pile shape '{shape}'")
    face = math.tan(math.radians(face_slope_deg)) * (np.asarray(x, float) - toe_x)
    return np.clip(np.minimum(face, crest * f[shape]), 0.0, None)


def apply_deadband(a: np.ndarray, d: float) -> np.ndarray:
    """Joystick deadband: |a| <= d -> 0, the rest rescaled linearly so that +-1 stays +-1."""
    if d <= 0:
        return a
    return np.sign(a) * np.maximum(np.abs(a) - d, 0.0) / (1.0 - d)


class CoupledWorld:
    """N coupled environments; implements the world protocol of `lhd_taichi.core`."""

    def __init__(self, cfg: EnvConfig, n_envs: int = 1, seed: int | None = None):
        from soil_mpm.config import load_soil_config
        global SoilSimulationError, ToolOutsideGridError
        from soil_mpm import pool
        from soil_mpm.solver import SoilSimulationError as _soil_error, ToolOutsideGridError as _outside
        from vehicle.loader import Loader

        SoilSimulationError, ToolOutsideGridError = _soil_error, _outside

        if n_envs < 1:
            raise ValueError(f"CoupledWorld needs n_envs >= 1, got {n_envs}")
        self.cfg = cfg
        self.n_envs = int(n_envs)
        self.drift = load_drift()
        vo = {"dt": cfg.physics_dt, **cfg.vehicle_overrides}
        self.vehicles = [Loader(overrides=vo) for _ in range(self.n_envs)]
        v0 = self.vehicles[0]
        self.tool = v0.bucket_geometry()
        self.hull_eqs = hull_halfspaces(self.tool.hull_points)
        h = v0.cfg.hydraulics
        self._vmax = np.array([[h.lift.v_extend, h.tilt.v_extend, h.steer.v_extend],
                               [h.lift.v_retract, h.tilt.v_retract, h.steer.v_retract]])
        self.soil_cfg = load_soil_config(preset=cfg.preset, overrides=cfg.soil_overrides or None)
        self._pile_cfg = self.soil_cfg.pile
        rc = self.soil_cfg.resolution
        ppc_total = getattr(rc, "particles_per_cell", None) or float(np.prod(rc.ppc))
        p_vol = rc.dx ** 3 / ppc_total
        n_nominal = self._pile_cfg.mass / self.soil_cfg.material.density / p_vol
        max_p = self.soil_cfg.domain.max_particles or int(n_nominal * 1.25) + 1000
        # borrowed: a world built after another of the same configuration was closed compiles nothing
        # (soil_mpm.pool; the solver is reinitialised to the state of a new one)
        self.soil = pool.borrow(self.n_envs, max_p, self.soil_cfg, self.drift)
        self._soil_lent = True
        self.soil.set_tool_geometry(self.tool)
        self.soil.compile_removal()  # a loading's dump removes soil: its kernel is compiled here, not in a loading
        self.p_spacing = np.asarray(self.soil.p_spacing, float)
        self._t = np.zeros(self.n_envs)
        self._m: list[Measurements | None] = [None] * self.n_envs
        self._soil_force = np.zeros((self.n_envs, 3))
        self._fast_steps = np.zeros(self.n_envs, dtype=int)  # consecutive soil steps above MAX_SOIL_SPEED
        self._x_cache = None
        self._hm_cache: dict[int, Any] = {}
        self._mask_cache: dict[int, Any] = {}
        self._scan_cache: dict[int, Any] = {}
        self._pos_cache: dict[int, np.ndarray] = {}
        self.prof = PhaseProfiler()  # per-phase timing, off by default (lhd bench env turns it on)
        self.last_substeps = 0
        self.soil_error: list[str | None] = [None] * self.n_envs  # set when the soil failed in an env
        # set when an env's bucket left the soil grid (the loader drove far from the pile): its soil tool is off
        # and the env ends the loading as a failure (the pile is kept)
        self.left_soil_grid: list[str | None] = [None] * self.n_envs
        self.cleared_mass = np.zeros(self.n_envs)  # kg of spill cleared where a reset put the bucket
        # True from a pile (re)load until the next step: the bucket's contents then belong to the replaced pile,
        # so the next reset_vehicle must not dump "them" out of the new one (it cut a hole the old bucket's shape
        # into every pile after the first one in a world: 362 of 9066 particles in the test world)
        self._pile_just_loaded = np.zeros(self.n_envs, dtype=bool)
        self.n_hx = int(math.ceil((self.drift.length - self.soil.x_min) / HEIGHTMAP_DX))
        self.n_hy = int(math.ceil(self.drift.width / HEIGHTMAP_DX))
        self.hx0 = self.drift.length - self.n_hx * HEIGHTMAP_DX
        self.hy0 = -0.5 * self.n_hy * HEIGHTMAP_DX
        for i in range(self.n_envs):
            self.reset_vehicle(i, cfg.start_x, 0.0, 0.0)

    # ------------------------------------------------------------------ piles
    def _toe_x(self) -> float:
        return float(self.cfg.pile.toe_x) if self.cfg.pile.toe_x > 0 else float(self.drift.pile_start_x)

    def _pile_key(self, shape: str) -> str:
        """Cache name of the world's own settled pile (`pile.toe_x > 0`): soil_mpm's one key
        (`soil_mpm.piles.pile_cache_key`: the whole soil config, the drift, the soil code) plus
        the toe and the source of the builder here."""
        import inspect
        from soil_mpm.piles import pile_cache_key
        src = "".join(inspect.getsource(f) for f in (pile_surface, pile_surface_at, CoupledWorld.initial_pile_particles,
                                                     CoupledWorld._own_settled_pile, CoupledWorld.save_pile))
        extra = {"builder": "lhd_taichi.world", "toe_x": self._toe_x(),
                 "builder_source": hashlib.sha1(src.encode()).hexdigest()[:16]}
        key = pile_cache_key(self.soil.cfg, self.drift, shape, self._pile_cfg.seed, extra)
        return f"{self.cfg.preset}_{shape}_{key}"

    def initial_pile_particles(self, shape: str) -> np.ndarray:
        """Particle positions of an unsettled initial pile of `shape` on the solver's lattice
        (`MPMSolver.lattice_points`), the crest height bisected for the pile mass."""
        d, pc = self.drift, self._pile_cfg
        toe = self._toe_x()
        g = self.soil.lattice_points((toe, -d.half_width, 0.0), (d.length, d.half_width, d.height))
        g = g[self.soil.inside_domain(g)]
        n_target = pc.mass / (self.soil_cfg.material.density * self.soil.p_vol)

        def keep(crest):
            z = pile_surface_at(shape, g[:, 0], g[:, 1], crest, d, toe, pc.face_slope_deg, pc.lateral_relief)
            return g[:, 2] < z
        lo, hi = 0.2, d.wall_height - 0.2
        if keep(hi).sum() < n_target:
            raise ValueError(f"pile mass {pc.mass} kg does not fit the drift with face slope {pc.face_slope_deg} deg")
        for _ in range(30):  # bisection on the crest height for the target mass
            crest = 0.5 * (lo + hi)
            lo, hi = (crest, hi) if keep(crest).sum() < n_target else (lo, crest)
        return g[keep(hi)]

    def _settled_pile(self, i: int, shape: str) -> dict:
        """A settled generation-0 pile of `shape` as a particle state.

        Default: soil_mpm's own initial piles (`soil_mpm.piles.default_pile`: the four shapes,
        geostatic initial stress, damped settling, cached in .cache/piles by soil_mpm). With
        `pile.toe_x > 0` (the small test pile of configs/env_test.yaml) the pile is built here
        (`initial_pile_particles`, same shapes with the toe moved) and cached in .cache/piles.
        The other environments' soil is set aside while env i settles and restored afterwards.
        """
        # the others are emptied while env i settles (they would share its substeps: the same pile in any batch) and
        # put back whole, history included, so that they run on as if nothing happened (a cold pile cache must not
        # change the run: tests/env/test_coupled.py, the unrendered parts)
        others = {j: self.soil.env_snapshot(j) for j in range(self.n_envs) if j != i and self.soil.particle_count(j) > 0}
        for j in others:
            self.soil.set_particles(j, np.zeros((0, 3)))
        self.soil.disable_tool()
        if self.cfg.pile.toe_x <= 0:
            from soil_mpm.piles import default_pile
            default_pile(self.soil, i, shape, seed=self._pile_cfg.seed)
            state = self.save_pile(i)
        else:
            state = self._own_settled_pile(i, shape)
        for j, sj in others.items():
            self.soil.restore_env(j, sj)
        return state

    def _own_settled_pile(self, i: int, shape: str) -> dict:
        key = self._pile_key(shape)
        path = CACHE_DIR / f"{key}.npz"
        if path.exists():
            z = np.load(path)
            return {k: z[k] for k in z.files}
        pc = self._pile_cfg
        self.soil.set_material(i, density=self.soil_cfg.material.density, penetration_force_scaling=1.0)
        self.soil.set_particles(i, self.initial_pile_particles(shape))
        self.soil.reset_history(i)  # the same settled pile whatever the solver ran before (tests/soil/test_pile_cache.py)
        t = 0.0
        while t < pc.settle_time - 1e-9:
            self.soil.step(0.1, damping=pc.settle_damping)
            t += 0.1
        t = 0.0
        while t < pc.rest_time - 1e-9:
            self.soil.step(0.1)
            t += 0.1
        # a settled pile is at rest: all of it terrain, as soil_mpm.piles.settle leaves its piles. Particles still
        # creeping after the rest phase (136 of env_test's with sleep.v_wake 0.2) would otherwise keep moving through
        # every loading's approach, and a reset(seed) after a step would not see the same pile (Gymnasium's check_env)
        self.soil.sleep_all(i)
        state = self.save_pile(i)
        CACHE_DIR.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp.npz")  # per process (parallel workers)
        np.savez_compressed(tmp, **state)
        os.replace(tmp, path)
        return state

    def reset_pile(self, i: int, shape: str, density: float, penetration_scaling: float, state=None, seed: int = 0):
        st = self._settled_pile(i, shape) if state is None else state
        self.soil.disable_tool(i)
        # a settled state holds the stress of the density it was saved at (generation 0: the
        # config's nominal density); set_material then rescales the stress to the new density
        self.soil.set_material(i, density=float(st.get("density", self.soil_cfg.material.density)),
                               penetration_force_scaling=1.0)
        self.soil.set_particles(i, self._clamp_inside(st["x"]), st["v"], st["stress"], st["J"], st["C"], st["state"])
        self.soil.set_material(i, density=float(density), penetration_force_scaling=float(penetration_scaling))
        if np.all(np.asarray(st["state"]) == 2):  # a pile saved at rest (all of it terrain): nothing to wake
            self.soil.skip_balance_check(i)
        self.soil.reset_errors(i)
        self.soil_error[i] = None
        self._reset_soil_history(i)
        self._pile_just_loaded[i] = True
        self._invalidate()

    def _reset_soil_history(self, i: int) -> None:
        """Make env i's soil run independent of what ran before a pile (re)load: its grid-speed
        record (the CFL substep count reads it) and the phase of the solver's zone checks.
        With several envs the CFL substep count is shared (the max over envs), so a batched run
        is reproducible as a whole (same seeds, same call sequence), not env by env."""
        self.soil.reset_history(i)

    def _clamp_inside(self, x: np.ndarray) -> np.ndarray:
        """Move particles that sit on or just outside a wall (the solver tolerates up to one cell
        during a step, but `set_particles` accepts only strictly inside points) 1 mm inside."""
        x = np.array(x, dtype=np.float64, copy=True)
        eps = 1e-3
        d = self.drift
        x[:, 0] = np.clip(x[:, 0], self.soil.x_min + eps, d.length - eps)
        x[:, 1] = np.clip(x[:, 1], -d.half_width + eps, d.half_width - eps)
        x[:, 2] = np.clip(x[:, 2], eps, d.roof_z(x[:, 1]) - eps)
        return x

    def _remove_particles(self, i: int, mask: np.ndarray) -> float:
        """Remove env i's particles where mask (the bucket's contents, dumped): `MPMSolver.remove_particles`, with
        the remaining particles clamped inside the domain (the solver's full path re-checks them strictly and fails
        on wall-touching ones)."""
        removed = self.soil.remove_particles(i, mask, x=self._clamp_inside(self._positions(i)))
        self._invalidate()  # the cached positions/masks are of the particles before the removal
        return removed

    def save_pile(self, i: int) -> dict:
        st = self.soil.export(i)
        out = {k: st[k].astype(np.int32 if k == "state" else np.float32) for k in ("x", "v", "stress", "J", "C", "state")}
        out["density"] = float(self.soil.material(i).density)
        return out

    # ------------------------------------------------------------------ vehicle
    def reset_vehicle(self, i: int, x: float, y: float, yaw: float) -> None:
        """Dump the bucket's contents (remove the particles inside its hull), put the loader at
        its start pose (a fresh PyBullet world: bit-reproducible). Right after a pile (re)load there is nothing
        to dump: the bucket's contents went with the old pile."""
        if self.soil.particle_count(i) > 0 and not self._pile_just_loaded[i]:
            mask = self._in_bucket_mask(i)
            if mask.any():
                self._remove_particles(i, mask)
        self._pile_just_loaded[i] = False
        veh = self.vehicles[i]
        veh.reset(start_pose=(x, y, yaw))
        veh.set_gear(1)
        veh.pop_control_step()
        # the reset teleports the bucket: soil already lying where it lands (spill at the pile's toe) would sit
        # inside its plates and be thrown out at the first soil step (blow-ups at 0.5 s into a loading were
        # measured). Modelling shortcut: that soil is cleared with the bucket's contents (cleared_mass[i]).
        if self.soil.particle_count(i) > 0:
            local = self._bucket_local(i)
            mask = self._in_bucket_mask(i, local) | self._in_tool_mask(i, self.soil.dx, local)
            if mask.any():
                self.cleared_mass[i] += float(mask.sum()) * self.soil.particle_mass(i)
                self._remove_particles(i, mask)
        self.soil.disable_tool(i)
        self.left_soil_grid[i] = None
        self._t[i] = 0.0
        self._soil_force[i] = 0.0
        self._invalidate()
        self._m[i] = self._measure(i, {"tilt": 0.0, "lift": 0.0, "steer": 0.0, "engine": 0.0,
                                       "wheel_spin": False, "wall_contact": False})

    def seed(self, i: int, seed: int) -> None:
        """The world itself draws no randomness (piles come from the env's generator)."""

    # ------------------------------------------------------------------ stepping
    def _commands(self, a: np.ndarray) -> tuple[float, float, float, float]:
        a = np.clip(np.asarray(a, float), -1, 1)
        a[:3] = apply_deadband(a[:3], self.cfg.command_deadband)  # throttle, lift, tilt (not the steering)
        v = np.where(a[1:] >= 0, a[1:] * self._vmax[0], a[1:] * self._vmax[1])
        return float(a[0]), float(v[0]), float(v[1]), float(v[2])

    def step(self, actions: np.ndarray, active: np.ndarray) -> None:
        """One control step for the active environments (the soil of all advances together)."""
        cfg = self.cfg
        prof = self.prof
        actions = np.asarray(actions, float)
        active = np.asarray(active, bool)
        self._pile_just_loaded[active] = False  # from now on the bucket may hold soil of this pile
        with prof("pybullet"):
            for i in np.flatnonzero(active):
                self.vehicles[i].set_command(*self._commands(actions[i]))
        n_phys = cfg.physics_steps_per_control
        fsum = np.zeros((self.n_envs, 3))
        subs = 0
        has_soil = np.array([self.soil.particle_count(i) > 0 for i in range(self.n_envs)])
        for _ in range(n_phys):
            with prof("soil"):
                self._guard_soil_speed(has_soil)
            if has_soil.any():
                with prof("coupling"):
                    pos = np.zeros((self.n_envs, 3)); quat = np.zeros((self.n_envs, 4)); quat[:, 3] = 1
                    lv = np.zeros((self.n_envs, 3)); av = np.zeros((self.n_envs, 3))
                    for i, veh in enumerate(self.vehicles):
                        if active[i]:
                            pos[i], quat[i], lv[i], av[i] = veh.bucket_state()
                        else:
                            pos[i], quat[i] = veh.bucket_pose()
                    try:  # nothing is set if a tool lies outside the grid
                        self.soil.set_tool_state(pos, quat, lv, av)
                    except ToolOutsideGridError as e:  # it names the envs whose tool lies outside
                        fits = np.ones(self.n_envs, dtype=bool)
                        fits[e.envs] = False
                        self._tool_outside_grid(pos, quat, lv, av, fits)
                try:
                    with prof("soil"):
                        res = self.soil.step(cfg.physics_dt)
                    subs += res.substeps
                    force, torque = res.force, res.torque
                except SoilSimulationError as e:
                    # the solver froze the failed particles of the env(s) it names; mark them and
                    # carry on (their loading ends as a failure; the env rebuilds its pile)
                    for j in self._failed_envs(e):
                        self.soil_error[j] = str(e)
                        self.soil.reset_errors(j)
                    force = torque = np.zeros((self.n_envs, 3))
            else:
                force = torque = np.zeros((self.n_envs, 3))
            for i in np.flatnonzero(active):
                veh = self.vehicles[i]
                with prof("coupling"):
                    veh.apply_bucket_wrench(force[i], torque[i])
                    fsum[i] += force[i]
                with prof("pybullet"):
                    veh.step_physics(1)
        self.last_substeps = subs
        self._invalidate()
        for i in np.flatnonzero(active):
            self._t[i] += cfg.control_dt
            self._soil_force[i] = fsum[i] / n_phys
            with prof("pybullet"):
                ev = self.vehicles[i].pop_control_step()
            with prof("measurements"):
                self._m[i] = self._measure(i, ev)

    def _tool_outside_grid(self, pos, quat, lv, av, fits) -> None:
        """The buckets of some envs lie outside the soil grid (a loader that drove far back from the pile: the grid
        ends a few metres behind the pile's toe): their soil tool is switched off for this step (no soil reaches
        them there: soil carried that far has left the particle domain and failed the loading already) and the env
        ends its loading as a failure; the others are set as usual."""
        lo, hi = self.soil.tool_bounds
        for j in np.flatnonzero(~fits):
            if self.left_soil_grid[j] is None:
                self.left_soil_grid[j] = (f"the bucket left the soil grid at x = {pos[j, 0]:.2f} m "
                                          f"(the grid holds the tool for x in [{lo[0]:.2f}, {hi[0]:.2f}] m)")
        inside = np.clip(pos, lo, hi)  # any pose the solver accepts: the tool is switched off right after
        self.soil.set_tool_state(np.where(fits[:, None], pos, inside), quat, lv, av)
        for j in np.flatnonzero(~fits):
            self.soil.disable_tool(int(j))

    #: m/s; a soil grid faster than this for FAST_STEPS soil steps in a row has blown up, not muck (its CFL substep
    #: count would stall the step), and faster than BLOWUP_SPEED at once. One fast step is not a blow-up: a lone
    #: particle left stressed where the bucket pressed it before a reset teleported the bucket away flings a node
    #: that only it touches (a mass below 1e-4 of a particle's) to 37 m/s, and the next steps give 18, 8, 6 m/s
    #: while every particle stays below 2 m/s (ninth sitting: the soak's one "blow-up" in 200 loadings;
    #: docs/soil_mpm.md, "Blow-ups")
    MAX_SOIL_SPEED = 30.0
    FAST_STEPS = 3
    BLOWUP_SPEED = 300.0

    def _guard_soil_speed(self, has_soil: np.ndarray) -> None:
        """Before a soil step: an env whose fastest grid node moved faster than MAX_SOIL_SPEED in each of the last
        FAST_STEPS steps, or faster than BLOWUP_SPEED in the last, has blown up; its soil is emptied (so that the CFL
        substep count of the shared solver does not explode for every env) and its loading ends as a soil failure."""
        vmax = self.soil.max_grid_speed()
        fast = vmax > self.MAX_SOIL_SPEED
        if not fast.any():  # the common case, in one numpy call
            self._fast_steps[:] = 0
            return
        self._fast_steps = np.where(fast, self._fast_steps + 1, 0)
        blown = ((self._fast_steps >= self.FAST_STEPS) | (vmax > self.BLOWUP_SPEED)) & has_soil
        for j in np.flatnonzero(blown):
            self.soil_error[j] = (f"soil blow-up: grid speed {vmax[j]:.0f} m/s (> {self.MAX_SOIL_SPEED:.0f} m/s for "
                                  f"{self._fast_steps[j]} soil steps) in env {j} at soil time {self.soil.time:.3f} s; "
                                  "its pile was discarded")
            self.soil.set_particles(int(j), np.zeros((0, 3)))
            self.soil.reset_history(int(j))
            self._fast_steps[j] = 0
            has_soil[j] = False

    def _failed_envs(self, err) -> list[int]:
        nan, esc = self.soil.error_counts()
        envs = [j for j in range(self.n_envs) if nan[j] or esc[j]]
        return envs or [int(getattr(err, "env", 0))]

    # ------------------------------------------------------------------ measurements
    # Per control step, for each env: one pass of the soil solver over its particles on the device
    # (`_surface_scan` -> `MPMSolver.column_tops`, cached with the bucket pose it was computed at): the
    # heightmap of the particles outside the bucket's hull and the count inside it (the hull test on the
    # particles inside the hull's world bounding box only); no particle is read back. Equal to the numpy
    # recomputations `heightmap_full` and `loaded_mass_full` (tests/env/test_measure_incremental.py). The
    # per-particle mask (`_bucket_mask`, numpy) is for the dump and the recordings.
    HULL_AABB_MARGIN = 1e-6  # m, around the hull's world bounding box (rounding of the frame change)

    def _invalidate(self):
        """The soil or a vehicle changed: drop the per-step caches."""
        self._x_cache = None
        self._pos_cache = {}
        self._hm_cache = {}
        self._mask_cache = {}
        self._scan_cache = {}

    def _read_positions(self, i: int) -> np.ndarray:
        """Env i's particle positions (n, 3) from the solver: the one place the world reads them
        (MPMSolver.positions(env) when the solver has it, else the whole `x` field once per step)."""
        pos_fn = getattr(self.soil, "positions", None)
        if callable(pos_fn):
            return np.asarray(pos_fn(i), dtype=np.float64)
        if self._x_cache is None:  # whole-field read once per control step, shared by all envs
            self._x_cache = (self.soil.x.to_numpy(), self.soil.n_part.to_numpy())
        x, n = self._x_cache
        return x[i, :int(n[i])].astype(np.float64)

    def _positions(self, i: int) -> np.ndarray:
        """Env i's particle positions (float64, read-only by convention), cached until invalidated."""
        c = self._pos_cache.get(i)
        if c is None:
            c = self._pos_cache[i] = self._read_positions(i)
        return c

    def _bucket_local(self, i: int) -> np.ndarray:
        """Env i's particle positions in the bucket frame."""
        pos, quat = self.vehicles[i].bucket_pose()
        return (self._positions(i) - pos) @ quat_to_matrix(quat)

    def _in_bucket_mask(self, i: int, local: np.ndarray | None = None) -> np.ndarray:
        """Particles inside the bucket's hull: the full test over every particle (given `local`,
        bucket-frame positions), else the cached, prefiltered `_bucket_mask`."""
        if local is not None:
            return inside_hull(local, self.hull_eqs)
        return self._bucket_mask(i)

    def _bucket_key(self, i: int) -> tuple:
        """Env i's bucket pose as a cache key ((pos), (quat)) of the per-step measurement caches."""
        pos, quat = self.vehicles[i].bucket_pose()
        return tuple(float(v) for v in pos), tuple(float(v) for v in quat)

    def _hull_region(self, key: tuple) -> tuple:
        """The bucket hull at the pose `key` (`_bucket_key`): (bucket origin, rotation R, the hull's half-spaces in the
        bucket frame, its world bounding box lo, hi grown by HULL_AABB_MARGIN)."""
        pos, quat = np.asarray(key[0]), np.asarray(key[1])
        R = quat_to_matrix(quat)
        hw = pos + np.asarray(self.tool.hull_points, float) @ R.T
        return pos, R, self.hull_eqs, hw.min(axis=0) - self.HULL_AABB_MARGIN, hw.max(axis=0) + self.HULL_AABB_MARGIN

    def _bucket_mask(self, i: int) -> np.ndarray:
        """(n,) bool: env i's particles inside the bucket's hull. The hull test (`inside_hull`)
        runs on the particles inside the hull's world-frame bounding box only; cached with the
        bucket pose and particle state it was computed for."""
        key = self._bucket_key(i)
        c = self._mask_cache.get(i)
        if c is not None and c[0] == key:
            return c[1]
        pos, R, _, lo, hi = self._hull_region(key)
        x = self._positions(i)
        cand = np.flatnonzero((x[:, 0] >= lo[0]) & (x[:, 0] <= hi[0]))
        if len(cand):
            xc = x[cand]
            cand = cand[np.all((xc[:, 1:] >= lo[1:]) & (xc[:, 1:] <= hi[1:]), axis=1)]
        mask = np.zeros(len(x), dtype=bool)
        if len(cand):
            mask[cand[inside_hull((x[cand] - pos) @ R, self.hull_eqs)]] = True
        self._mask_cache[i] = (key, mask)
        return mask

    def _in_tool_mask(self, i: int, margin: float = 0.0, local: np.ndarray | None = None) -> np.ndarray:
        """Particles inside any of the bucket's plates (oriented boxes), each inflated by `margin` [m]."""
        local = self._bucket_local(i) if local is None else local
        mask = np.zeros(len(local), dtype=bool)
        for part in self.tool.parts:
            q = quat_to_matrix(np.asarray(part.quat, float))
            p = (local - np.asarray(part.center, float)) @ q
            mask |= np.all(np.abs(p) <= np.asarray(part.half_extents, float) + margin, axis=1)
        return mask

    def _surface_scan(self, i: int) -> tuple[np.ndarray, int]:
        """(flat heightmap (n_hx * n_hy,), particles in the bucket's hull) of env i, computed on the device by one
        pass over its particles (`MPMSolver.column_tops`: no readback of the particles); cached with the bucket
        pose and particle state it was computed for (as `_bucket_mask`)."""
        key = self._bucket_key(i)
        c = self._scan_cache.get(i)
        if c is not None and c[0] == key:
            return c[1]
        out = self.soil.column_tops(i, self.hx0, self.hy0, HEIGHTMAP_DX, self.n_hx, self.n_hy,
                                    top=0.5 * self.p_spacing[2], region=self._hull_region(key))
        self._scan_cache[i] = (key, out)
        return out

    def loaded_mass(self, i: int) -> float:
        if self.soil.particle_count(i) == 0:
            return 0.0
        return float(self._surface_scan(i)[1]) * self.soil.particle_mass(i)

    def loaded_mass_full(self, i: int) -> float:
        """`loaded_mass` by the hull test on every particle (the reference for the prefiltered one)."""
        if self.soil.particle_count(i) == 0:
            return 0.0
        return float(inside_hull(self._bucket_local(i), self.hull_eqs).sum()) * self.soil.particle_mass(i)

    def _measure(self, i: int, ev: dict) -> Measurements:
        veh = self.vehicles[i]
        st = veh.actuator_state()
        fp, _ = veh.front_frame_pose()
        slip = veh.wheel_slip()
        return Measurements(
            t=float(self._t[i]), front_pos=np.array([fp[0], fp[1], 0.0]), front_yaw=veh.front_yaw(),
            ground_speed=veh.front_speed(), articulation=float(veh.articulation_angle),
            cyl_pos=np.asarray(st["cylinder_pos"], float), cyl_vel=np.asarray(st["cylinder_vel"], float),
            cyl_force=np.asarray(st["cylinder_force"], float), lift_frac=veh.lift_fraction(),
            tilt_frac=veh.tilt_fraction(), tilt_flat_frac=veh.tilt_flat_fraction(),
            shaft_speed=veh.center_shaft_speed(), wheel_slip=float(np.max(np.abs(slip))),
            wheel_spin=bool(ev["wheel_spin"]), wall_contact=bool(ev["wall_contact"]),
            bucket_tip=np.asarray(veh.bucket_tip(), float), soil_force=self._soil_force[i].copy(),
            loaded_mass=self.loaded_mass(i),
            work={k: float(ev[k]) for k in ("tilt", "lift", "steer", "engine")})

    def measure(self, i: int) -> Measurements:
        return self._m[i]

    def heightmap(self, i: int):
        """(h (nx, ny), x0, y0, dx): top of the particles outside the bucket per 0.32 m column
        over the soil domain (x from the domain's open end to the face), 0 = floor; from the
        device scan (`_surface_scan`); a fresh array each control step."""
        if i in self._hm_cache:
            return self._hm_cache[i]
        with self.prof("surface"):
            h = self._surface_scan(i)[0].reshape(self.n_hx, self.n_hy).copy()
        # vertices at column centres
        out = (h, self.hx0 + 0.5 * HEIGHTMAP_DX, self.hy0 + 0.5 * HEIGHTMAP_DX, HEIGHTMAP_DX)
        self._hm_cache[i] = out
        return out

    def heightmap_full(self, i: int):
        """`heightmap` recomputed in numpy from every particle read back (the reference for the device scan)."""
        hf = np.zeros(self.n_hx * self.n_hy)
        if self.soil.particle_count(i) > 0:
            x = self._positions(i)
            x = x[~inside_hull(self._bucket_local(i), self.hull_eqs)]
            np.maximum.at(hf, self._columns(x), x[:, 2] + 0.5 * self.p_spacing[2])
        return (hf.reshape(self.n_hx, self.n_hy), self.hx0 + 0.5 * HEIGHTMAP_DX, self.hy0 + 0.5 * HEIGHTMAP_DX,
                HEIGHTMAP_DX)

    def _columns(self, x: np.ndarray) -> np.ndarray:
        """Flat heightmap column index of positions x (n, 3)."""
        ix = np.clip(((x[:, 0] - self.hx0) / HEIGHTMAP_DX).astype(int), 0, self.n_hx - 1)
        iy = np.clip(((x[:, 1] - self.hy0) / HEIGHTMAP_DX).astype(int), 0, self.n_hy - 1)
        return ix * self.n_hy + iy

    def vehicle_boxes(self, i: int):
        return self.vehicles[i].vehicle_boxes()

    def lidar_rays(self, i: int):
        return self.vehicles[i].lidar_rays()

    def particles(self, i: int) -> np.ndarray:
        return self._positions(i).copy()

    def close(self) -> None:
        for v in self.vehicles:
            v.close()
        if getattr(self, "_soil_lent", False):  # once; the world must not step after close()
            self._soil_lent = False
            from soil_mpm import pool
            pool.give_back(self.soil)
