"""The MLS-MPM muck solver: N independent soils (environments) stepped together (on the CPU a whole
step in one kernel launch, soil_mpm/step.py), with an active zone around each tool (soil_mpm/zone.py).

Module map: `constitutive` (elasticity and the Mohr–Coulomb / Drucker–Prager return maps),
`linalg3` (3x3 eigen-decompositions), `boundary` (drift walls and the tool), `zone` (the active
list, the static terrain, merging and activation), `transfers` (P2G, the grid pass, G2P), `step`
(the step's substeps in one launch: persistent tasks at a spin barrier), this module
(fields, the substep schedule, the host API); `pool` lends solvers for reuse (each instance compiles). Formulation: docs/soil_mpm.md. In brief:

* MLS-MPM / APIC with quadratic B-splines on a dense grid covering the drift's end; all fields
  carry a leading environment axis.
* Only active particles are simulated; they are listed in particle order in `alist`. The
  terrain (particles at rest outside the zone) costs nothing per substep: its mass and stress
  divergence sit on a static fixed-point grid.
* P2G without float atomics: the active list of each env is cut into `p2g_partitions`
  contiguous chunks, each scattered serially into its own grid copy; the grid pass sums the
  copies in a fixed order (deterministic, and work for every thread however small the zone).
* The grid pass visits only the grid columns (x, y) touched by an active particle's stencil
  (plus a one-column ring on the substeps that check the terrain's balance).
* One packed upload of the tools' states and one packed readback (reaction, tool pose, grid
  speed, error counters) per `step`.
"""


import math
import os
from dataclasses import dataclass

import numpy as np
import taichi as ti
from taichi.lang.field import Field as TiField

from lhd_common.drift import DriftGeometry, load_drift
from lhd_common.geometry import ToolGeometry, quat_to_matrix

from . import runtime
from .launch import fast
from .boundary import BoundaryMixin
from .config import SoilConfig, load_soil_config
from .constitutive import MODEL_DP, MODEL_MC, N_MC, material_constants
from .transfers import TransferMixin
from .step import StepMixin
from .zone import ACTIVE, ASLEEP, BLOCK, EMPTY, FAILED, MASS_SCALE, WANT_SLEEP, ZoneMixin

PAD = 3  # grid cells beyond the domain on every side
# packed readback per env: force(3) torque(3) tool pos(3) tool R(9) vmax n_nan n_esc first n_act
RB_F, RB_T, RB_POS, RB_R, RB_VMAX, RB_NAN, RB_ESC, RB_FIRST, RB_NACT, RB_N = 0, 3, 6, 9, 18, 19, 20, 21, 22, 23
#: default of MPMSolver.serial_p2g_below (active particles; 24 Dec, 2 threads: the env's dig with 1 635 active, the
#: P2G 0.15-0.17 ms a call on the calling thread against 0.17-0.20 on the pool; `lhd bench soil`'s push with 4 400
#: active, 0.31-0.35 against 0.24-0.34: about even)
SERIAL_P2G_BELOW = 3000
# packed tool upload per env: pos(3) quat xyzw(4) lin vel(3) ang vel(3) on(1)
TU_N = 14


class ToolOutsideGridError(ValueError):
    """set_tool_state: a tool lies outside the soil grid; ``envs`` names the environments (nothing was changed)."""

    def __init__(self, msg: str, envs: list[int]):
        super().__init__(msg)
        self.envs = envs


class SoilSimulationError(RuntimeError):
    """The soil state became invalid (NaN/inf or particles left the domain). The message
    names the environment(s), the particle count and where; ``env`` holds the first one."""

    def __init__(self, msg: str, env: int, kind: str):
        super().__init__(msg)
        self.env = env
        self.kind = kind


@dataclass
class StepResult:
    """Mean reaction on the tool over a step (world frame): force (E,3) N and torque (E,3) N*m
    about the tool frame origin; the number of substeps and their length."""
    force: np.ndarray
    torque: np.ndarray
    substeps: int
    dt: float


def _quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """Rotation matrix -> unit quaternion (x, y, z, w) (Shepperd's method)."""
    R = np.asarray(R, float)
    t = np.trace(R)
    if t > 0:
        s = 2.0 * math.sqrt(t + 1.0)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(1.0 + R[i, i] - R[j, j] - R[k, k], 1e-300))
        q = [0.0, 0.0, 0.0, (R[k, j] - R[j, k]) / s]
        q[i] = 0.25 * s
        q[j] = (R[j, i] + R[i, j]) / s
        q[k] = (R[k, i] + R[i, k]) / s
    q = np.array(q)
    return q / np.linalg.norm(q)


@ti.data_oriented
class MPMSolver(BoundaryMixin, ZoneMixin, TransferMixin, StepMixin):
    """N soils in one drift-end domain. Each instance compiles its kernels: build one per shape and process, or
    borrow them from `soil_mpm.pool` (reinit() makes a used solver as new).

    n_envs: number of independent environments; max_particles: per-environment capacity;
    cfg: SoilConfig (default: configs/soil.yaml, preset "train"); drift: DriftGeometry
    (default: configs/drift.yaml).
    """

    def __init__(self, n_envs: int = 1, max_particles: int = 60000, cfg: SoilConfig | None = None,
                 drift: DriftGeometry | None = None):
        if not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
            raise ValueError(f"MPMSolver: n_envs must be an integer >= 1, got {n_envs!r}")
        if not isinstance(max_particles, (int, np.integer)) or max_particles < 1:
            raise ValueError(f"MPMSolver: max_particles must be an integer >= 1, got {max_particles!r}")
        rt = runtime.init()
        #: loops serialised on the calling thread (one-thread CPU runs: runtime._serial_loops); a compile-time constant
        self.serial = bool(rt["serial_loops"])
        #: the launch-a-phase path on a thread pool: the P2G of fewer active particles (the most of any env) runs on
        #: the calling thread instead: waking the pool costs more than half of its work (docs/soil_mpm.md, "Speed
        #: design"); the same partitions in the same order either way, so the same bits (tests/soil/test_threads.py)
        self.serial_p2g_below = SERIAL_P2G_BELOW
        #: the whole step in one launch (k_step, step.py) on the CPU; LHD_SOIL_ONE_LAUNCH=0: a launch a phase
        ol = os.environ.get("LHD_SOIL_ONE_LAUNCH", "1")
        if ol not in ("0", "1"):
            raise ValueError(f"LHD_SOIL_ONE_LAUNCH must be 0 or 1, got {ol!r}")
        self.one_launch = ol == "1" and rt["arch"] == "cpu"
        self.cfg = cfg if cfg is not None else load_soil_config()
        self.drift = drift if drift is not None else load_drift()
        c, d = self.cfg, self.drift
        self.E, self.P = int(n_envs), int(max_particles)
        self.dx = float(c.resolution.dx)
        self.inv_dx = 1.0 / self.dx
        ppc = [int(n) for n in c.resolution.ppc]
        self.ppc = ppc
        self.p_spacing = np.array([self.dx / n for n in ppc])
        self.lattice = c.resolution.lattice
        self.p_vol = float(self.dx ** 3 / c.resolution.particles_per_cell)
        if not (0.0 <= c.domain.x_min < d.length - 4 * self.dx):
            raise ValueError(f"domain x_min={c.domain.x_min} must lie in [0, drift.length - 4 dx)")
        self.x_min = float(c.domain.x_min)
        self.L = float(d.length)
        self.hw = float(d.half_width)
        self.H = float(d.height)
        self.wall_h = float(d.wall_height)
        self.roof_R = float(d.roof_radius)
        self.roof_zc = float(d.roof_center_z)
        self.mu_floor = float(d.floor_friction)
        self.mu_wall = float(d.wall_friction)
        dx = self.dx
        nxi = int(math.ceil((self.L - self.x_min) / dx))
        nyh = int(math.ceil(self.hw / dx))
        nzi = int(math.ceil(self.H / dx))
        self.origin = np.array([self.L - (nxi + PAD) * dx, -(nyh + PAD) * dx, -PAD * dx])
        self.NX, self.NY, self.NZ = nxi + 2 * PAD + 1, 2 * (nyh + PAD) + 1, nzi + 2 * PAD + 1
        self.ox, self.oy, self.oz = (float(v) for v in self.origin)
        self.tol = float(c.domain.escape_tolerance_cells) * dx
        self.gravity = float(c.domain.gravity)
        self.tool_margin = float(c.tool.margin_cells) * dx
        self.tool_mu = float(c.tool.friction)
        self.edge_band = float(c.tool.edge_band_cells) * dx
        self.MAXP = int(c.tool.max_parts)
        s = c.sleep
        self.v_sleep, self.t_sleep, self.v_wake, self.a_wake = float(s.v_sleep), float(s.t_sleep), float(s.v_wake), float(s.a_wake)
        self.check_every = int(s.check_every)
        self.zone_margin = float(s.zone_margin)
        if self.zone_margin < dx:
            raise ValueError(f"sleep.zone_margin = {self.zone_margin} m is smaller than one grid cell ({dx} m): "
                             "the zone must hold the tool's contact shell and the soil around it")
        self.K = int(c.resolution.p2g_partitions)
        #: k_step's tasks (step.py): one a pool thread, at most one a P2G partition; 1 where the loops are serialised.
        #: LHD_SOIL_STEP_TASKS=N caps it (the bits do not depend on it: 1 on a machine whose cores are busy)
        self.step_tasks = 1 if self.serial else max(1, min(int(rt["threads"]), self.K))
        st = os.environ.get("LHD_SOIL_STEP_TASKS")
        if st is not None:
            if not (st.isdigit() and int(st) >= 1):
                raise ValueError(f"LHD_SOIL_STEP_TASKS must be a count >= 1, got {st!r}")
            self.step_tasks = min(self.step_tasks, int(st))
        self.j_loose = float(c.material.loose_volume_ratio)
        self.loose_soft = bool(c.material.loose_softening)
        E, P, G3 = self.E, self.P, (self.E, self.NX, self.NY, self.NZ)

        # --- particles
        self.x = ti.Vector.field(3, ti.f32, shape=(E, P))
        self.v = ti.Vector.field(3, ti.f32, shape=(E, P))
        self.C = ti.Matrix.field(3, 3, ti.f32, shape=(E, P))
        self.sig = ti.Matrix.field(3, 3, ti.f32, shape=(E, P))
        self.J = ti.field(ti.f32, shape=(E, P))
        self.state = ti.field(ti.i32, shape=(E, P))
        self.calm = ti.field(ti.f32, shape=(E, P))
        self.n_part = ti.field(ti.i32, shape=E)
        self.nmax_part = ti.field(ti.i32, shape=())
        # --- the active zone: compact list of active particles (particle order)
        self.alist = ti.field(ti.i32, shape=(E, P))
        self.n_act = ti.field(ti.i32, shape=E)
        self.nmax_act = ti.field(ti.i32, shape=())
        self.changed = ti.field(ti.i32, shape=E)
        self.full_check = ti.field(ti.i32, shape=E)  # terrain edited: check its balance everywhere once
        # the activation scan's bounding boxes of the terrain, per block of BLOCK particles, and the zone's world box
        self.blo = ti.Vector.field(3, ti.f32, shape=(E, (P + BLOCK - 1) // BLOCK))
        self.bhi = ti.Vector.field(3, ti.f32, shape=(E, (P + BLOCK - 1) // BLOCK))
        self.zlo = ti.Vector.field(3, ti.f32, shape=E)
        self.zhi = ti.Vector.field(3, ti.f32, shape=E)
        # --- grid: K private (momentum x, y, z, mass) copies for the P2G partitions
        self.g4 = ti.Vector.field(4, ti.f32, shape=(self.K,) + G3)
        self.gv = ti.Vector.field(3, ti.f32, shape=G3)
        self.gwake = ti.field(ti.i8, shape=G3)
        self.chit = ti.field(ti.i32, shape=(E, self.NX, self.NY))     # column visited this substep
        self.zr = ti.field(ti.i32, shape=(self.K, E, 2))  # per P2G partition: lowest and highest stencil base z
        self.cbox = ti.field(ti.i32, shape=(E, 4))  # the check substep's visited columns: i0, i1, j0, j1
        self.col_f = ti.Vector.field(3, ti.f32, shape=(E, self.NX, self.NY))
        self.col_t = ti.Vector.field(3, ti.f32, shape=(E, self.NX, self.NY))
        self.col_v = ti.field(ti.f32, shape=(E, self.NX, self.NY))
        # --- static terrain grid, fixed point (zone.py)
        self.sm = ti.field(ti.i64, shape=G3)
        self.sf = ti.Vector.field(3, ti.i64, shape=G3)
        # --- per environment parameters
        self.rho = ti.field(ti.f32, shape=E)
        self.lam = ti.field(ti.f32, shape=E)
        self.mu = ti.field(ti.f32, shape=E)
        self.model = ti.field(ti.i32, shape=E)
        self.sinphi = ti.field(ti.f32, shape=E)
        self.sinpsi = ti.field(ti.f32, shape=E)
        self.coh = ti.field(ti.f32, shape=E)
        self.tcut = ti.field(ti.f32, shape=E)   # < 0: at apex
        self.mcc = ti.Vector.field(N_MC, ti.f32, shape=E)  # the return maps' constants (constitutive.material_constants)
        self.pen_scale = ti.field(ti.f32, shape=E)
        # --- tool
        self.n_parts = ti.field(ti.i32, shape=())
        self.part_c = ti.Vector.field(3, ti.f32, shape=self.MAXP)
        self.part_R = ti.Matrix.field(3, 3, ti.f32, shape=self.MAXP)
        self.part_h = ti.Vector.field(3, ti.f32, shape=self.MAXP)
        self.part_clip = ti.Vector.field(4, ti.f32, shape=self.MAXP)  # bevel plane (n, offset); offset 1e9: none
        self.edge_local = ti.Vector.field(3, ti.f32, shape=2)
        self.has_edge = ti.field(ti.i32, shape=())
        self.tool_on = ti.field(ti.i32, shape=E)
        self.tpos = ti.Vector.field(3, ti.f32, shape=E)
        self.tR = ti.Matrix.field(3, 3, ti.f32, shape=E)
        self.tvel = ti.Vector.field(3, ti.f32, shape=E)
        self.tomg = ti.Vector.field(3, ti.f32, shape=E)
        self.pw_c = ti.Vector.field(3, ti.f32, shape=(E, self.MAXP))
        self.pw_R = ti.Matrix.field(3, 3, ti.f32, shape=(E, self.MAXP))
        self.t_lo = ti.Vector.field(3, ti.f32, shape=E)
        self.t_hi = ti.Vector.field(3, ti.f32, shape=E)
        self.t_llo = ti.Vector.field(3, ti.f32, shape=E)  # the tool's box in its own frame (zone test)
        self.t_lhi = ti.Vector.field(3, ti.f32, shape=E)
        self.edge_w = ti.Vector.field(3, ti.f32, shape=(E, 2))
        self.imp_f = ti.Vector.field(3, ti.f64, shape=E)
        self.imp_t = ti.Vector.field(3, ti.f64, shape=E)
        self.vmax_step = ti.field(ti.f32, shape=E)
        # --- errors
        self.err_nan = ti.field(ti.i32, shape=E)
        self.err_esc = ti.field(ti.i32, shape=E)
        self.err_first = ti.field(ti.i32, shape=E)
        # --- k_step's spin barrier (step.py): arrivals, sense
        self.bar = ti.field(ti.i32, shape=2)
        # the kernels launched every soil step, without Taichi's per-call Python (soil_mpm/launch.py)
        self._fk_p2g, self._fk_substep, self._fk_zone_update = fast(self.k_p2g), fast(self.k_substep), \
            fast(self.k_zone_update)
        self._fk_readback, self._fk_tool_upload, self._fk_get_x = fast(self.k_readback), fast(self.k_tool_upload), \
            fast(self.k_get_x)
        self._fk_column_tops = fast(self.k_column_tops)
        self._fk_step = fast(self.k_step)

        self._init_state()

    def _init_state(self) -> None:
        """The state of a new solver, on fields that are all zero: no particles, no tool, the config's
        materials and sleeping, no history (shared by __init__ and reinit)."""
        E = self.E
        self.sleep_on = bool(self.cfg.sleep.enabled)
        self.tool_geometry: ToolGeometry | None = None
        self._tool_r = 0.0
        self._tool_host = np.zeros((E, TU_N), np.float32)
        self._tool_host[:, 6] = 1.0
        self._vt: float | None = None      # cached tool speed for stable_dt (None: recompute)
        self._rb = np.zeros((E, RB_N), np.float64)
        self._rb[:, RB_R:RB_R + 9] = np.eye(3).reshape(-1)
        self._vmax = np.zeros(E)           # fastest grid node of the last step, per env
        self._cp = np.zeros(E)             # p-wave speed per env
        self._n_host = [0] * E
        self._substep_count = 0
        self._lead = 0.0                   # soil clock minus caller clock (substep_schedule "carry")
        self._stamp = 0                    # substep stamp of the visited grid columns (chit)
        self.time = 0.0
        self.removed_mass = np.zeros(E)
        self._mat = {}
        self.err_first.fill(2 ** 30)
        for e in range(E):
            self.set_material(e)
        self.tR.from_numpy(np.tile(np.eye(3, dtype=np.float32), (E, 1, 1)))

    def reinit(self) -> None:
        """Return to the state of a solver just built with the same arguments, without building (compiling)
        one: every field zeroed, then the constructor's state (no particles, no tool geometry, the
        config's materials and sleeping, no history). The same calls then give the same results, bit for bit, as
        on a new instance (tests/soil/test_pool.py); `soil_mpm.pool` lends solvers this way."""
        for f in vars(self).values():
            if isinstance(f, TiField):
                f.fill(0)
        self._init_state()

    # ================================================================= host API: setup
    def _check_env(self, env) -> int:
        if not isinstance(env, (int, np.integer)) or not (0 <= env < self.E):
            raise IndexError(f"environment index {env!r} out of range [0, {self.E})")
        return int(env)

    def _envs(self, env) -> list[int]:
        return list(range(self.E)) if env is None else [self._check_env(env)]

    def set_material(self, env: int, density: float | None = None, youngs_modulus: float | None = None,
                     poisson_ratio: float | None = None, friction_angle_deg: float | None = None,
                     cohesion: float | None = None, dilatancy_angle_deg: float | None = None,
                     tension_cutoff: float | None = None, model: str | None = None,
                     penetration_force_scaling: float | None = None) -> None:
        """Per-environment material parameters (None: the config's value). Changing the
        density of an environment holding particles rescales their stress by the density
        ratio (the geostatic state scales with rho), keeping a settled pile settled."""
        env = self._check_env(env)
        m = self.cfg.material
        from dataclasses import replace
        try:
            mat = replace(m, **{k: v for k, v in dict(
                density=density, youngs_modulus=youngs_modulus, poisson_ratio=poisson_ratio,
                friction_angle_deg=friction_angle_deg, cohesion=cohesion, dilatancy_angle_deg=dilatancy_angle_deg,
                tension_cutoff=tension_cutoff, model=model).items() if v is not None}, density_spread=0.0)
        except ValueError as e:
            raise ValueError(f"set_material(env={env}): {e}") from None
        s = self.cfg.tool.penetration_force_scaling if penetration_force_scaling is None else float(penetration_force_scaling)
        if not (math.isfinite(s) and s >= 1.0):
            raise ValueError(f"set_material(env={env}): penetration_force_scaling must be >= 1, got {s}")
        old_rho = float(self.rho[env])
        self.rho[env] = mat.density
        if old_rho > 0 and self._n_host[env] > 0 and mat.density != old_rho:
            self.k_scale_stress(env, mat.density / old_rho)
            self.k_terrain_rebuild(env)
        self.lam[env] = mat.lame_lambda
        self.mu[env] = mat.shear_modulus
        self.model[env] = MODEL_MC if mat.model == "mohr_coulomb" else MODEL_DP
        self.sinphi[env] = math.sin(math.radians(mat.friction_angle_deg))
        self.sinpsi[env] = math.sin(math.radians(mat.dilatancy_angle_deg))
        self.coh[env] = mat.cohesion
        self.tcut[env] = mat.tension_cutoff
        self.mcc[env] = material_constants(mat.lame_lambda, mat.shear_modulus, float(self.sinphi[env]),
                                           float(self.sinpsi[env]))
        self.pen_scale[env] = s
        self._cp[env] = math.sqrt((mat.lame_lambda + 2 * mat.shear_modulus) / mat.density)
        self._mat = getattr(self, "_mat", {})
        self._mat[env] = mat

    def material(self, env: int):
        """The MaterialConfig of an environment."""
        return self._mat[self._check_env(env)]

    def particle_mass(self, env: int) -> float:
        return float(self._mat[self._check_env(env)].density) * self.p_vol

    def set_particles(self, env: int, x: np.ndarray, v: np.ndarray | None = None,
                      stress: np.ndarray | None = None, J: np.ndarray | None = None,
                      C: np.ndarray | None = None, state: np.ndarray | None = None) -> None:
        """Replace env's particles. x (n,3) m; v (n,3); stress (n,3,3) Pa (tension +);
        J (n,); C (n,3,3); state (n,) (0 active, 2 terrain; an export's 1 and 3 become active).
        All particles have the volume
        dx^3/ppc and the env's density. With the zone off every particle is made active."""
        env = self._check_env(env)
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != 3:
            raise ValueError(f"set_particles(env={env}): x must be (n, 3), got {x.shape}")
        n = len(x)
        if n > self.P:
            raise ValueError(f"set_particles(env={env}): {n} particles exceed max_particles={self.P}")
        arrs = {"x": x, "v": v, "stress": stress, "J": J, "C": C}
        for k, a in arrs.items():
            if a is not None and not np.all(np.isfinite(a)):
                raise ValueError(f"set_particles(env={env}): '{k}' has NaN/inf")
        bad = ~self.inside_domain(x)
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(f"set_particles(env={env}): {int(bad.sum())} particles outside the soil domain "
                             f"(first: #{i} at {x[i].round(3).tolist()})")

        def rows(a, shape, fill):
            out = np.full((max(n, 1),) + shape, fill, dtype=np.float32)
            if a is not None:
                a = np.asarray(a, dtype=np.float32)
                if a.shape != (n,) + shape:
                    raise ValueError(f"set_particles(env={env}): expected shape {(n,) + shape}, got {a.shape}")
                out[:n] = a
            return out
        st = np.zeros(max(n, 1), np.int32)
        if state is not None:
            st[:n] = np.asarray(state, dtype=np.int32).reshape(n)
            if np.any((st[:n] < ACTIVE) | (st[:n] > FAILED)):
                raise ValueError(f"set_particles(env={env}): state must be 0 (active), 1 (active, about to "
                                 f"merge), 2 (terrain) or 3 (failed), got {sorted(set(st[:n].tolist()) - {0, 1, 2, 3})}")
            # an export's states: about-to-merge and failed (frozen) particles are made active
            st[(st == WANT_SLEEP) | (st == FAILED)] = ACTIVE
        if not self.sleep_on:
            st[:] = ACTIVE
        self.k_set_rows(env, n, rows(x, (3,), 0.0), rows(v, (3,), 0.0), rows(C, (3, 3), 0.0),
                        rows(stress, (3, 3), 0.0), rows(J, (), 1.0), st)
        self._n_host[env] = n
        self.nmax_part[None] = max(self._n_host)
        self.removed_mass[env] = 0.0
        # the grid-speed record was the replaced particles': left, it would shorten the next step's shared substep
        # (an env emptied by its caller changed the other envs' first step: tests/env/test_coupled.py, unrendered)
        self._vmax[env] = 0.0
        self.reset_errors(env)
        self.k_terrain_rebuild(env)

    @ti.kernel
    def k_set_rows(self, e: ti.i32, n: ti.i32, x: ti.types.ndarray(), v: ti.types.ndarray(), C: ti.types.ndarray(),
                   sig: ti.types.ndarray(), J: ti.types.ndarray(), st: ti.types.ndarray()):
        self.n_part[e] = n
        for p in range(n):
            for a in ti.static(range(3)):
                self.x[e, p][a] = x[p, a]
                self.v[e, p][a] = v[p, a]
                for b in ti.static(range(3)):
                    self.C[e, p][a, b] = C[p, a, b]
                    self.sig[e, p][a, b] = sig[p, a, b]
            self.J[e, p] = J[p]
            self.state[e, p] = st[p]
            self.calm[e, p] = 0.0

    @ti.kernel
    def k_get_rows(self, e: ti.i32, n: ti.i32, x: ti.types.ndarray(), v: ti.types.ndarray(), C: ti.types.ndarray(),
                   sig: ti.types.ndarray(), J: ti.types.ndarray(), st: ti.types.ndarray()):
        for p in range(n):
            for a in ti.static(range(3)):
                x[p, a] = self.x[e, p][a]
                v[p, a] = self.v[e, p][a]
                for b in ti.static(range(3)):
                    C[p, a, b] = self.C[e, p][a, b]
                    sig[p, a, b] = self.sig[e, p][a, b]
            J[p] = self.J[e, p]
            st[p] = self.state[e, p]

    @ti.kernel
    def k_get_x(self, e: ti.i32, n: ti.i32, x: ti.types.ndarray()):
        ti.loop_config(serialize=self.serial)
        for p in range(n):
            for a in ti.static(range(3)):
                x[p, a] = self.x[e, p][a]

    @ti.kernel
    def k_column_tops(self, e: ti.i32, n: ti.i32, prm: ti.types.ndarray(), eqs: ti.types.ndarray(), nf: ti.i32,
                      h: ti.types.ndarray(), cnt: ti.types.ndarray()):
        """`column_tops` on the device: prm (f64) = region origin (3), rotation (9, row-major), world box lo (3) and
        hi (3), column grid x0, y0, dx, nx, ny, top offset, tolerance; eqs (nf, 4) the region's half-spaces in its
        own frame. h (nx * ny, f64) and cnt (1, i32) start at 0. In float64, in the operations' numpy order.
        On the calling thread with plain updates, thread pool or not: on the pool the float64 atomic maximum made it
        slower (24 Dec, 2 threads, the env's dig, 15.8 k particles: 0.18 ms serial against 0.27-0.33 ms)."""
        ti.loop_config(serialize=True)
        for p in range(n):
            xp = self.x[e, p].cast(ti.f64)
            inside = 0
            if (prm[12] <= xp[0] <= prm[15] and prm[13] <= xp[1] <= prm[16] and prm[14] <= xp[2] <= prm[17]):
                d = xp - ti.Vector([prm[0], prm[1], prm[2]], ti.f64)
                loc = ti.Vector([d[0] * prm[3 + j] + d[1] * prm[6 + j] + d[2] * prm[9 + j] for j in ti.static(range(3))],
                                ti.f64)  # (x - origin) @ R
                inside = 1
                for f in range(nf):
                    if loc[0] * eqs[f, 0] + loc[1] * eqs[f, 1] + loc[2] * eqs[f, 2] + eqs[f, 3] > prm[24]:
                        inside = 0
            if inside == 1:
                cnt[0] += 1  # plain updates: a serial loop needs no atomics
            else:
                nx = ti.cast(prm[21], ti.i32)
                ny = ti.cast(prm[22], ti.i32)
                ix = ti.min(ti.max(ti.cast((xp[0] - prm[18]) / prm[20], ti.i32), 0), nx - 1)
                iy = ti.min(ti.max(ti.cast((xp[1] - prm[19]) / prm[20], ti.i32), 0), ny - 1)
                z = xp[2] + prm[23]
                if z > h[ix * ny + iy]:
                    h[ix * ny + iy] = z

    def reset(self) -> None:
        """Empty every environment and reset all solver-global state (grids, substep
        counter, time, grid-speed history): the same calls after reset() give the same results.
        (Environments share the CFL substep, so a run of one env is reproducible given the
        whole batch's inputs.)"""
        for f in (self.g4, self.gv, self.gwake, self.chit, self.cbox, self.zr, self.col_f, self.col_t, self.col_v, self.sm, self.sf,
                  self.imp_f, self.imp_t, self.vmax_step, self.n_part, self.n_act, self.nmax_act, self.nmax_part,
                  self.changed, self.full_check, self.err_nan, self.err_esc, self.state, self.calm, self.x, self.v, self.C, self.sig,
                  self.tool_on):
            f.fill(0)
        self.J.fill(1.0)
        self.blo.fill(EMPTY)
        self.bhi.fill(-EMPTY)
        self.err_first.fill(2 ** 30)
        self._tool_host[:, 13] = 0.0
        self._vt = None
        self._substep_count = 0
        self._stamp = 0
        self._lead = 0.0
        self.time = 0.0
        self.removed_mass[:] = 0.0
        self._vmax[:] = 0.0
        self._n_host = [0] * self.E

    def reset_history(self, env: int) -> None:
        """Forget env's grid-speed record (the CFL substep count reads it) and restart the phase
        of the merge/activation checks: a pile (re)loaded into env then runs as in a fresh solver."""
        self._vmax[self._check_env(env)] = 0.0
        self._substep_count = 0
        self._lead = 0.0

    #: the Taichi fields indexed by environment first: an env's particles, active list, terrain, grid record, tool,
    #: material and error counters (the grid copies g4 and the partitions' z ranges zr lead with the partition and
    #: hold nothing between substeps; the max-counts nmax_* are recomputed on restore)
    ENV_FIELDS = ("x", "v", "C", "sig", "J", "state", "calm", "n_part", "alist", "n_act", "changed", "full_check",
                  "blo", "bhi", "zlo", "zhi", "gv", "gwake", "chit", "cbox", "col_f", "col_t", "col_v", "sm", "sf",
                  "rho", "lam", "mu", "model", "sinphi", "sinpsi", "mcc", "coh", "tcut", "pen_scale", "tool_on", "tpos", "tR",
                  "tvel", "tomg", "pw_c", "pw_R", "t_lo", "t_hi", "t_llo", "t_lhi", "edge_w", "imp_f", "imp_t",
                  "vmax_step", "err_nan", "err_esc", "err_first")

    def env_snapshot(self, env: int) -> dict:
        """Everything of env that a later step reads (the ENV_FIELDS slices and the host's records of env: grid
        speed, wave speed, particle count, removed mass, tool upload and readback rows, material), for
        :meth:`restore_env`. Environments share the substep, so a caller that must empty one env for a while (the
        coupled world settling another env's pile) puts it back with its whole history, not only its particles:
        a particle restore (`set_particles`) forgets the grid-speed record and the merge timers, and the next steps'
        substeps then differ from those of a run that never set it aside."""
        env = self._check_env(env)
        snap = {name: getattr(self, name).to_numpy()[env].copy() for name in self.ENV_FIELDS}
        snap["_host"] = {"vmax": float(self._vmax[env]), "cp": float(self._cp[env]), "n": int(self._n_host[env]),
                         "removed_mass": float(self.removed_mass[env]), "tool_host": self._tool_host[env].copy(),
                         "rb": self._rb[env].copy(), "mat": self._mat[env]}
        return snap

    def restore_env(self, env: int, snap: dict) -> None:
        """Put back env as :meth:`env_snapshot` saw it (the other envs and the solver's clock are left as they are)."""
        env = self._check_env(env)
        missing = [k for k in self.ENV_FIELDS + ("_host",) if k not in snap]
        if missing:
            raise ValueError(f"restore_env(env={env}): not a snapshot of this solver (missing {missing[:3]})")
        for name in self.ENV_FIELDS:
            f = getattr(self, name)
            a = f.to_numpy()
            if a[env].shape != np.shape(snap[name]):
                raise ValueError(f"restore_env(env={env}): '{name}' has shape {np.shape(snap[name])}, "
                                 f"this solver {a[env].shape}")
            a[env] = snap[name]
            f.from_numpy(a)
        h = snap["_host"]
        self._vmax[env], self._cp[env], self._n_host[env] = h["vmax"], h["cp"], h["n"]
        self.removed_mass[env] = h["removed_mass"]
        self._tool_host[env], self._rb[env] = h["tool_host"], h["rb"]
        self._mat[env] = h["mat"]
        self._vt = None
        self.nmax_part[None] = max(self._n_host)
        self.nmax_act[None] = int(self.n_act.to_numpy().max())

    def lattice_points(self, lo, hi, rng: np.random.Generator | None = None, jitter: float = 0.0) -> np.ndarray:
        """Particle positions filling the box [lo, hi] on this solver's particle lattice
        (spacing dx/ppc aligned with the grid; every other point when resolution.lattice is
        "checkerboard"), so that each particle's volume is p_vol. jitter: uniform random
        offset as a fraction of the spacing (needs rng)."""
        sp = self.p_spacing
        axes, idx = [], []
        for a in range(3):
            o = self.origin[a]
            k0 = math.ceil((lo[a] - o) / sp[a] - 0.5 + 1e-9)
            k1 = math.floor((hi[a] - o) / sp[a] - 0.5 - 1e-9)
            k = np.arange(k0, k1 + 1)
            idx.append(k)
            axes.append(o + (k + 0.5) * sp[a])
        g = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        if self.lattice == "checkerboard":
            K = np.stack(np.meshgrid(*idx, indexing="ij"), axis=-1).reshape(-1, 3)
            g = g[K.sum(axis=1) % 2 == 0]
        if jitter:
            if rng is None:
                raise ValueError("lattice_points: jitter needs an rng")
            g = g + (rng.random(g.shape) - 0.5) * jitter * sp
        return g

    def inside_domain(self, x: np.ndarray) -> np.ndarray:
        """Boolean mask: points inside the soil domain (the drift volume with x >= x_min)."""
        x = np.asarray(x, dtype=float)
        return (x[:, 0] >= self.x_min) & self.drift.contains(x[:, 0], x[:, 1], x[:, 2])

    def set_tool_geometry(self, tool: ToolGeometry) -> None:
        """The rigid tool (shared by all environments): its oriented boxes in the tool frame."""
        if not isinstance(tool, ToolGeometry):
            raise TypeError(f"set_tool_geometry needs a ToolGeometry, got {type(tool).__name__}")
        if len(tool.parts) > self.MAXP:
            raise ValueError(f"tool has {len(tool.parts)} parts; tool.max_parts is {self.MAXP}")
        c = np.zeros((self.MAXP, 3), np.float32)
        R = np.tile(np.eye(3, dtype=np.float32), (self.MAXP, 1, 1))
        h = np.zeros((self.MAXP, 3), np.float32)
        clip = np.tile(np.array([0.0, 0.0, 1.0, 1e9], np.float32), (self.MAXP, 1))
        for i, p in enumerate(tool.parts):
            c[i], R[i], h[i] = p.center, quat_to_matrix(p.quat), p.half_extents
            if p.clip is not None:
                clip[i] = p.clip
        self.part_clip.from_numpy(clip)
        self.part_c.from_numpy(c)
        self.part_R.from_numpy(R)
        self.part_h.from_numpy(h)
        self.n_parts[None] = len(tool.parts)
        if tool.cutting_edge is not None:
            self.edge_local.from_numpy(np.asarray(tool.cutting_edge, np.float32).reshape(2, 3))
            self.has_edge[None] = 1
        else:
            self.has_edge[None] = 0
        self._tool_r = max(float(np.linalg.norm(np.asarray(p.center)) + np.linalg.norm(p.half_extents)) for p in tool.parts)
        self._vt = None
        # where the tool's reference point may be: its parts inside the grid's padded interior
        self._tool_bounds = (self.origin + (PAD - 1) * self.dx - self._tool_r,
                             self.origin + np.array([self.NX, self.NY, self.NZ]) * self.dx - (PAD - 1) * self.dx
                             + self._tool_r)
        self._tool_bounds_lo, self._tool_bounds_hi = (b.tolist() for b in self._tool_bounds)  # for set_tool_state
        self.tool_geometry = tool

    @property
    def tool_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) of the tool reference point that set_tool_state accepts (m, world frame)."""
        if self.tool_geometry is None:
            raise RuntimeError("tool_bounds: call set_tool_geometry first")
        return self._tool_bounds[0].copy(), self._tool_bounds[1].copy()

    def tool_fits(self, pos) -> np.ndarray:
        """(k,) bool: whether tool reference points `pos` (k, 3) lie where `set_tool_state` accepts them (every
        part of the tool inside the grid's padded interior). Requires set_tool_geometry."""
        d = self.__dict__  # see set_tool_state
        if d["tool_geometry"] is None:
            raise RuntimeError("tool_fits: call set_tool_geometry first")
        p = np.reshape(np.asarray(pos, np.float64), (-1, 3))
        lo, hi = d["_tool_bounds"]
        return ~((p < lo) | (p > hi)).any(axis=1)

    def set_tool_state(self, pos, quat, lin_vel=None, ang_vel=None, env: int | None = None) -> None:
        """Tool pose (position m, quaternion xyzw) and world-frame linear (m/s) and angular
        (rad/s) velocity; arrays (E, ...) for all envs, or single values with env=i. Within a
        step the pose is advanced kinematically with these velocities every substep. The tool
        must lie inside the soil domain's grid (else ToolOutsideGridError, a ValueError, naming
        the env; nothing is changed)."""
        # This runs every physics step: attributes are read from the instance dict (each read through a
        # ti.data_oriented object's __getattribute__ costs about 1-2 us) and numpy calls are few (their
        # per-call cost dominated it: 150 us of checks around a 64 us upload, measured 18 Dec).
        d = self.__dict__
        if d["tool_geometry"] is None:
            raise RuntimeError("set_tool_state: call set_tool_geometry first")
        E = d["E"]
        envs = range(E) if env is None else [self._check_env(env)]
        k = len(envs)
        # one (k, 13) array, then the tests and the quaternion's normalisation in plain Python on its rows (a
        # numpy call costs 4-12 us on arrays this small; the same float64 operations in the same order)
        st = np.zeros((k, 13))
        st[:, 0:3] = np.reshape(pos, (k, 3))
        st[:, 3:7] = np.reshape(quat, (k, 4))
        if lin_vel is not None:
            st[:, 7:10] = np.reshape(lin_vel, (k, 3))
        if ang_vel is not None:
            st[:, 10:13] = np.reshape(ang_vel, (k, 3))
        rows = st.tolist()
        isfinite = math.isfinite
        for r in rows:
            if not all(map(isfinite, r)):
                for name, sl in (("pos", slice(0, 3)), ("quat", slice(3, 7)), ("lin_vel", slice(7, 10)),
                                 ("ang_vel", slice(10, 13))):
                    if not all(map(isfinite, r[sl])):
                        raise ValueError(f"set_tool_state: '{name}' has NaN/inf")
        qns = [math.sqrt(r[3] * r[3] + r[4] * r[4] + r[5] * r[5] + r[6] * r[6]) for r in rows]
        if min(qns) < 1e-9:
            raise ValueError("set_tool_state: zero quaternion")
        lo, hi = d["_tool_bounds"]
        lx, ly, lz = d["_tool_bounds_lo"]
        hx, hy, hz = d["_tool_bounds_hi"]
        out = []
        for i, (r, qn) in enumerate(zip(rows, qns)):
            r[3] /= qn
            r[4] /= qn
            r[5] /= qn
            r[6] /= qn
            if r[0] < lx or r[0] > hx or r[1] < ly or r[1] > hy or r[2] < lz or r[2] > hz:
                out.append(i)
        if out:
            i = out[0]
            raise ToolOutsideGridError(
                f"set_tool_state: the tool of env {envs[i]} at {np.round(rows[i][0:3], 3).tolist()} lies outside the "
                f"soil grid ({lo.round(2).tolist()} .. {hi.round(2).tolist()})", envs=[envs[j] for j in out])
        st = rows
        h = d["_tool_host"]
        if k == E:
            h[:, 0:13] = st
            h[:, 13] = 1.0
        else:
            h[envs, 0:13] = st
            h[envs, 13] = 1.0
        d["_vt"] = None
        d["_fk_tool_upload"](h)

    @ti.kernel
    def k_tool_upload(self, h: ti.types.ndarray()):
        ti.loop_config(serialize=True)
        for e in range(self.E):
            on = ti.cast(h[e, 13], ti.i32)
            self.tool_on[e] = on
            if on:
                self.tpos[e] = ti.Vector([h[e, 0], h[e, 1], h[e, 2]])
                qx, qy, qz, qw = h[e, 3], h[e, 4], h[e, 5], h[e, 6]
                self.tR[e] = ti.Matrix([
                    [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
                    [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
                    [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)]])
                self.tvel[e] = ti.Vector([h[e, 7], h[e, 8], h[e, 9]])
                self.tomg[e] = ti.Vector([h[e, 10], h[e, 11], h[e, 12]])
                self._tool_prepare(e)

    def disable_tool(self, env: int | None = None) -> None:
        self._tool_host[self._envs(env), 13] = 0.0
        self._vt = None
        self._fk_tool_upload(self._tool_host)

    def tool_pose(self, env: int) -> tuple[np.ndarray, np.ndarray]:
        """Current tool (position, quaternion xyzw) of env (advanced by the last step)."""
        env = self._check_env(env)
        return self._rb[env, RB_POS:RB_POS + 3].copy(), _quat_from_matrix(self._rb[env, RB_R:RB_R + 9].reshape(3, 3))

    # ================================================================= host API: stepping
    def _tool_speed(self) -> float:
        """The fastest enabled tool's |v| + |omega| r (m/s), cached until the tool state changes. In float64 from
        the uploaded (float32) state; plain Python arithmetic: the same operations in the same order as numpy's
        norm, at a tenth of its per-call cost."""
        d = self.__dict__
        vt = d["_vt"]
        if vt is None:
            vt = 0.0
            r = d["_tool_r"]
            for row in d["_tool_host"].tolist():
                if row[13] > 0:
                    v = (math.sqrt(row[7] * row[7] + row[8] * row[8] + row[9] * row[9])
                         + math.sqrt(row[10] * row[10] + row[11] * row[11] + row[12] * row[12]) * r)
                    vt = v if v > vt else vt
            d["_vt"] = vt
        return vt

    def stable_dt(self, extra_speed: float = 0.0) -> float:
        """CFL substep: cfl*dx/(c_p + |v|max(grid, last step) + tool speed + extra_speed),
        capped by resolution.max_dt (environments share it: the largest speeds decide)."""
        d = self.__dict__
        res = d["cfg"].resolution
        speed = max(d["_cp"].tolist()) + float(d["_vmax"].max()) + self._tool_speed() + extra_speed  # c_p: never NaN
        return min(res.cfl * d["dx"] / speed, res.max_dt)

    def step(self, duration: float, damping: float = 0.0) -> StepResult:
        """Advance every environment by `duration` seconds (CFL substeps; the substep count is
        chosen at the start from the elastic wave speed, the largest grid speed, the tool's
        speed and g*duration). ``damping`` (1/s) damps grid velocities: for settling only, it
        breaks momentum conservation. Returns the mean reaction on the tool over the step.
        Raises SoilSimulationError on NaN or escaped particles."""
        try:
            duration, damping = float(duration), float(damping)
        except (TypeError, ValueError):
            raise ValueError(f"step: duration and damping must be numbers, got {duration!r}, {damping!r}") from None
        if not (math.isfinite(duration) and duration > 0):
            raise ValueError(f"step: duration must be a finite number > 0, got {duration!r}")
        if not (math.isfinite(damping) and damping >= 0):
            raise ValueError(f"step: damping must be >= 0, got {damping}")
        # locals and the instance dict: every attribute read of a ti.data_oriented instance goes through
        # Taichi's Python __getattribute__ (1-2 us each; this runs every physics step)
        d = self.__dict__
        # the grid speed may grow by up to g*duration within the step
        dt_c = self.stable_dt(d["gravity"] * duration)
        lead = d["_lead"]
        if d["cfg"].resolution.substep_schedule == "carry" and duration >= dt_c:
            # CFL substeps; the soil's clock leads the caller's by self._lead, |lead| <= dt/2
            target = duration - lead
            n = max(1, int(math.floor(target / dt_c + 0.5)))
            dt = dt_c
            d["_lead"] = n * dt - target
        else:
            n = max(1, int(math.ceil(duration / dt_c - 1e-9)))
            dt = duration / n
        # the step's impulses and grid speed start at zero (reset by the last step's k_readback)
        zone_on = 1 if d["sleep_on"] else 0
        count, stamp = d["_substep_count"], d["_stamp"]
        # stamps (of the visited grid columns) only grow, but for reset() which clears them
        d["_substep_count"], d["_stamp"] = count + n, stamp + n
        if d["one_launch"]:
            d["_fk_step"](n, dt, damping, count, stamp, d["check_every"], zone_on, d["step_tasks"])
        else:
            self._substeps_launched(n, dt, damping, count, stamp, zone_on)
        rb = d["_rb"]
        d["_fk_readback"](rb)
        d["time"] += duration
        d["_vmax"] = rb[:, RB_VMAX].copy()
        if rb[:, RB_NAN:RB_ESC + 1].any():  # NaN or escaped particles: raise, naming them
            self._check_errors()
        # mean reaction over the soil's own interval (n dt; = duration up to the carried lead)
        f = rb[:, RB_F:RB_F + 3] / (n * dt)
        t = rb[:, RB_T:RB_T + 3] / (n * dt)
        return StepResult(force=f, torque=t, substeps=n, dt=dt)

    def _substeps_launched(self, n: int, dt: float, damping: float, count: int, stamp: int, zone_on: int) -> None:
        """The step's n substeps as separate launches (off the CPU, where k_step's spin barrier is not safe: GPU
        threads of one launch need not run at the same time; on the CPU with LHD_SOIL_ONE_LAUNCH=0): the P2G, a
        substep (its grid pass and G2P, fused with the next P2G where the active set cannot change) and, on check
        substeps, the zone update (merge, activation, the lists)."""
        d = self.__dict__
        p2g, substep, zone_update = d["_fk_p2g"], d["_fk_substep"], d["_fk_zone_update"]
        # the active count at the last step's end (this step's start but for the host's own edits: a schedule only)
        serial_p2g = d["serial"] or int(d["_rb"][:, RB_NACT].max()) < d["serial_p2g_below"]
        every = d["check_every"]
        for k in range(n):
            count += 1
            stamp += 1
            check = count % every == 0
            if k == 0:
                p2g(dt, stamp, serial_p2g)
            # the next substep's P2G is fused into this one's G2P unless the active set may
            # change (check substeps) or the step ends (the next dt is not known yet)
            substep(dt, damping, 1 if check else 0, zone_on, stamp, not (check or k == n - 1))
            if check:
                zone_update(zone_on, stamp)
                if k < n - 1:
                    p2g(dt, stamp + 1, serial_p2g)

    @ti.kernel
    def k_readback(self, rb: ti.types.ndarray()):
        ti.loop_config(serialize=True)
        for e in range(self.E):
            for a in ti.static(range(3)):
                rb[e, RB_F + a] = self.imp_f[e][a]
                rb[e, RB_T + a] = self.imp_t[e][a]
                rb[e, RB_POS + a] = self.tpos[e][a]
                for b in ti.static(range(3)):
                    rb[e, RB_R + 3 * a + b] = self.tR[e][a, b]
            rb[e, RB_VMAX] = self.vmax_step[e]
            rb[e, RB_NAN] = self.err_nan[e]
            rb[e, RB_ESC] = self.err_esc[e]
            rb[e, RB_FIRST] = self.err_first[e]
            rb[e, RB_NACT] = self.n_act[e]
            # zero the step's accumulators for the next step (one launch fewer a step)
            self.imp_f[e] = ti.Vector([0.0, 0.0, 0.0], ti.f64)
            self.imp_t[e] = ti.Vector([0.0, 0.0, 0.0], ti.f64)
            self.vmax_step[e] = 0.0

    @property
    def clock_lead(self) -> float:
        """Soil clock minus the caller's (s): with substep_schedule "carry" the soil runs whole
        CFL substeps and stays within half a substep of the sum of the step durations."""
        return float(self._lead)

    def max_grid_speed(self) -> np.ndarray:
        """(E,) fastest grid node of each env during the last step, m/s."""
        return self._vmax.copy()

    def error_counts(self) -> tuple[np.ndarray, np.ndarray]:
        """(E,) particles that went NaN, (E,) particles that escaped (since the last reset)."""
        return self._rb[:, RB_NAN].astype(int), self._rb[:, RB_ESC].astype(int)

    def _check_errors(self) -> None:
        nan, esc = self.error_counts()
        if not (nan.any() or esc.any()):
            return
        first = self._rb[:, RB_FIRST].astype(np.int64)
        msgs = []
        e0, kind0 = None, None
        for e in range(self.E):
            if nan[e] or esc[e]:
                i = int(first[e])
                where = self.x[e, i].to_numpy().round(3).tolist() if 0 <= i < self.P else "?"
                parts = []
                if nan[e]:
                    parts.append(f"{nan[e]} particle(s) with NaN/inf state")
                if esc[e]:
                    parts.append(f"{esc[e]} particle(s) left the soil domain (x >= {self.x_min:g} inside the drift, "
                                 f"tolerance {self.tol:.3g} m)")
                msgs.append(f"environment {e}: " + " and ".join(parts) + f"; first: particle #{i} at {where}")
                if e0 is None:
                    e0, kind0 = e, ("nan" if nan[e] else "escape")
        raise SoilSimulationError(f"soil simulation failed at t = {self.time:.4f} s: " + "; ".join(msgs)
                                  + ". The failed particles are frozen; reset the environment.", e0, kind0)

    def reset_errors(self, env: int) -> None:
        env = self._check_env(env)
        self.err_nan[env] = 0
        self.err_esc[env] = 0
        self.err_first[env] = 2 ** 30
        self._rb[env, RB_NAN] = self._rb[env, RB_ESC] = 0

    # ================================================================= host API: queries
    def export(self, env: int) -> dict:
        """Particle arrays of env: x (n,3), v (n,3), stress (n,3,3) Pa, C (n,3,3), J (n,),
        state (n,) (0 active, 2 terrain), mass (n,) kg."""
        env = self._check_env(env)
        n = self._n_host[env]
        m = max(n, 1)
        x, v = np.zeros((m, 3), np.float32), np.zeros((m, 3), np.float32)
        C, sig = np.zeros((m, 3, 3), np.float32), np.zeros((m, 3, 3), np.float32)
        J, st = np.zeros(m, np.float32), np.zeros(m, np.int32)
        if n:
            self.k_get_rows(env, n, x, v, C, sig, J, st)
        out = {"x": x[:n].astype(np.float64), "v": v[:n].astype(np.float64), "stress": sig[:n].astype(np.float64),
               "C": C[:n].astype(np.float64), "J": J[:n].astype(np.float64), "state": st[:n].copy()}
        out["mass"] = np.full(n, self.particle_mass(env))
        return out

    def column_tops(self, env: int, x0: float, y0: float, dx: float, nx: int, ny: int, top: float = 0.0,
                    region: tuple | None = None, tol: float = 1e-9) -> tuple[np.ndarray, int]:
        """The soil's surface and a region's content on the device, without reading the particles back.

        Returns (h, k): h (nx * ny,) float64, column (ix, iy) at ix * ny + iy, the highest particle z + `top` over
        the particles in the column of size dx from (x0, y0) (particles beyond the grid count in its edge columns;
        0 where none), leaving out the particles inside `region`; k the number of particles inside it. `region` =
        (origin (3,), R (3, 3), eqs (F, 4), lo (3,), hi (3,)): a convex region whose half-spaces a.u + b <= tol hold
        in its own frame, u = (x - origin) @ R, with a world box lo..hi around it (the particles outside the box
        are not tested). Every particle counts, terrain and active. Float64, in numpy's order of operations."""
        env = self._check_env(env)
        nx, ny = int(nx), int(ny)
        if not (dx > 0 and nx >= 1 and ny >= 1):
            raise ValueError(f"column_tops: need dx > 0 and nx, ny >= 1, got dx={dx}, nx={nx}, ny={ny}")
        h = np.zeros(nx * ny, np.float64)
        cnt = np.zeros(1, np.int32)
        n = self._n_host[env]
        if n == 0:
            return h, 0
        prm = np.zeros(25, np.float64)
        if region is None:
            eqs = np.zeros((1, 4), np.float64)
            prm[12:15], prm[15:18] = np.inf, -np.inf  # an empty box: no particle is tested
        else:
            origin, R, eqs, lo, hi = region
            eqs = np.ascontiguousarray(eqs, np.float64)
            if eqs.ndim != 2 or eqs.shape[1] != 4 or len(eqs) == 0:
                raise ValueError(f"column_tops: region half-spaces must be (F >= 1, 4), got {eqs.shape}")
            prm[0:3] = np.asarray(origin, np.float64)
            prm[3:12] = np.asarray(R, np.float64).reshape(9)
            prm[12:15], prm[15:18] = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
        prm[18:25] = (x0, y0, dx, nx, ny, top, tol)
        if not np.all(np.isfinite(prm[18:25])) or not np.all(np.isfinite(eqs)):
            raise ValueError("column_tops: NaN or inf in the grid, offset, tolerance or half-spaces")
        self._fk_column_tops(env, n, prm, eqs, len(eqs), h, cnt)
        return h, int(cnt[0])

    def positions(self, env: int) -> np.ndarray:
        """(n, 3) positions of env's particles (float64), the cheap query for measurements."""
        env = self._check_env(env)
        n = self._n_host[env]
        x = np.zeros((max(n, 1), 3), np.float32)
        if n:
            self._fk_get_x(env, n, x)
        return x[:n].astype(np.float64)

    def total_mass(self, env: int) -> float:
        """Mass of env's particles, kg (particle count x particle mass; see grid_mass for the
        mass the grid actually carries)."""
        return self._n_host[self._check_env(env)] * self.particle_mass(env)

    def grid_mass(self, env: int) -> float:
        """Mass (kg) on env's grid: a particle-to-grid transfer of the active particles plus
        the terrain's static grid. Equals total_mass up to f32 round-off of the B-spline
        weights when no particle is lost or double counted between zone and terrain."""
        env = self._check_env(env)
        out = np.zeros(2, np.float64)
        self.k_grid_mass(env, out)
        return float(out[0] + out[1] / MASS_SCALE)

    @ti.kernel
    def k_grid_mass(self, e: ti.i32, out: ti.types.ndarray()):
        pm = self.rho[e] * self.p_vol
        for k in range(self.n_act[e]):
            p = self.alist[e, k]
            base, fx, w = self._weights(self.x[e, p])
            s = 0.0
            for i, j, l in ti.static(ti.ndrange(3, 3, 3)):
                s += w[i][0] * w[j][1] * w[l][2]
            out[0] += ti.cast(s * pm, ti.f64)
        for i, j, k in ti.ndrange(self.NX, self.NY, self.NZ):
            out[1] += ti.cast(self.sm[e, i, j, k], ti.f64)

    def kinetic_energy(self, env: int) -> float:
        d = self.export(env)
        return float(0.5 * np.sum(d["mass"] * np.sum(d["v"] ** 2, axis=1)))

    def active_count(self, env: int | None = None) -> int:
        """Active (simulated) particles of env, or of all envs."""
        n = self.n_act.to_numpy()
        return int(n.sum() if env is None else n[self._check_env(env)])

    def particle_count(self, env: int | None = None) -> int:
        return int(sum(self._n_host) if env is None else self._n_host[self._check_env(env)])

    def compile_removal(self) -> None:
        """Compile (or load from Taichi's offline cache) `remove_particles`' kernel now, with no effect: a caller that
        dumps soil in the middle of timed work (the coupled world) calls it at setup, since the kernel's first call
        otherwise compiles there (1.5 s for a new field layout, ninth sitting)."""
        self.k_remove_rows(0, -1, np.zeros(1, np.int32), np.zeros((1, 3), np.float32))
        self._fk_get_x(0, 0, np.zeros((1, 3), np.float32))  # and the reads it makes (of no particle here)
        self.state.to_numpy()

    def remove_particles(self, env: int, mask: np.ndarray, x: np.ndarray | None = None) -> float:
        """Explicitly remove env's particles where mask (n,) is True (e.g. the material dumped
        from a bucket). Returns the removed mass (kg), also added to ``removed_mass[env]``.

        ``x`` (n, 3), optional: new positions for the particles kept (the coupled world clamps the ones touching a
        wall inside the domain); a terrain particle's must be its own, or the call falls back to ``set_particles``.
        The state left is the one ``set_particles`` with the kept particles' arrays would leave, to the bit (its
        static grid, active list, merge timers, grid-speed record; the next check substep visits every column), but
        it is built in place: the removed terrain particles take back the fixed-point integers they added to the
        static grid and the kept ones move down their rows, instead of a rebuild of the static grid from every
        terrain particle (a dump at a loading's end: 22 ms of 42 on the train pile, ninth sitting)."""
        env = self._check_env(env)
        n = self._n_host[env]
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (n,):
            raise ValueError(f"remove_particles: mask must have shape ({n},), got {mask.shape}")
        removed = float(mask.sum()) * self.particle_mass(env)
        rm = self.removed_mass.copy()
        x_old = self.positions(env)
        if x is None:
            x_new = x_old
        else:
            x_new = np.asarray(x, dtype=np.float64)
            if x_new.shape != (n, 3) or not np.all(np.isfinite(x_new)):
                raise ValueError(f"remove_particles: x must be a finite ({n}, 3) array, got shape {x_new.shape}")
        moved = np.any(x_new.astype(np.float32) != x_old.astype(np.float32), axis=1) & ~mask
        state = self.state.to_numpy()[env, :n]
        if np.any(moved & (state == ASLEEP)) or np.any(~self.inside_domain(x_new[moved])):
            d = self.export(env)  # a terrain particle moved, or a move leaves the domain: the full path checks it
            keep = ~mask
            self.set_particles(env, x_new[keep], d["v"][keep], d["stress"][keep], d["J"][keep], d["C"][keep],
                               d["state"][keep])
        else:
            keep = np.ascontiguousarray(~mask, dtype=np.int32)
            self.k_remove_rows(env, n, keep, np.ascontiguousarray(x_new, dtype=np.float32))
            m = int(keep.sum())
            self._n_host[env] = m
            self.nmax_part[None] = max(self._n_host)
            self._vmax[env] = 0.0
            self.reset_errors(env)
        self.removed_mass = rm
        self.removed_mass[env] += removed
        return removed

    # ---------------------------------------------------------------- measurements
    def mass_in_hull(self, env: int, hull_points_world: np.ndarray) -> float:
        """Mass (kg) of env's particles inside the convex hull of the given world points."""
        from .measure import inside_hull
        return float(inside_hull(self.positions(env), hull_points_world).sum()) * self.particle_mass(env)

    def remove_in_hull(self, env: int, hull_points_world: np.ndarray) -> float:
        """Explicitly remove env's particles inside the convex hull (e.g. the load of a bucket
        that is about to leave the soil domain); returns the removed mass, kg."""
        from .measure import inside_hull
        return self.remove_particles(env, inside_hull(self.positions(env), hull_points_world))

    def heightmap(self, env: int, x_range=None, y_range=None, res: float | None = None):
        """Surface height on a grid (default: the domain at cell size dx), terrain and active
        particles alike: (h (nx, ny), x_centers, y_centers); empty cells are 0 (the floor)."""
        from .measure import heightmap
        return heightmap(self.positions(env), x_range or (self.x_min, self.L), y_range or (-self.hw, self.hw),
                         res or self.dx, particle_radius=0.5 * float(self.p_spacing[2]))

    def pile_edge(self, env: int, threshold: float = 0.3, res: float | None = None, x_range=None, y_range=None):
        """The pile's toe line along the drift: (y_centers, x_edge) (see measure.pile_edge)."""
        from .measure import pile_edge
        return pile_edge(self.positions(env), x_range or (self.x_min, self.L), y_range or (-self.hw, self.hw),
                         res or self.dx, threshold, particle_radius=0.5 * float(self.p_spacing[2]))

    def write_ply(self, env: int, path, color_by: str = "height"):
        """Write env's particles as a binary PLY point cloud (positions, colours, velocity,
        stress); color_by "height" or "speed"."""
        from .measure import write_ply
        d = self.export(env)
        if color_by == "speed":
            t = np.clip(np.linalg.norm(d["v"], axis=1) / 2.0, 0, 1)
        elif color_by == "height":
            t = np.clip(d["x"][:, 2] / max(self.H, 1e-9), 0, 1)
        else:
            raise ValueError(f"write_ply: color_by must be 'height' or 'speed', got '{color_by}'")
        colors = np.stack([0.35 + 0.6 * t, 0.3 + 0.35 * t, 0.25 + 0.1 * (1 - t)], axis=1)
        return write_ply(path, d["x"], d["v"], d["stress"], colors)

    # ---------------------------------------------------------------- zone on/off
    @ti.kernel
    def k_scale_stress(self, e: ti.i32, s: ti.f32):
        for p in range(self.n_part[e]):
            self.sig[e, p] *= s

    def set_sleeping(self, enabled: bool) -> None:
        """Switch the active zone on or off at run time (off activates the whole terrain)."""
        if not enabled:
            self.wake_all()
        self.sleep_on = bool(enabled)

    def wake_all(self, env: int | None = None) -> None:
        """Activate env's (or every env's) terrain."""
        for e in self._envs(env):
            self.k_set_state(e, ASLEEP, ACTIVE)
            self.k_terrain_rebuild(e)

    def skip_balance_check(self, env: int) -> None:
        """The terrain of env is known to be at rest (a settled pile just loaded, all of it terrain): drop the
        balance check of every column that the load scheduled. (Left to it, the check woke the few surface
        particles whose static nodes are not exactly in balance, 14-136 of env_test's pile, which slumped by
        millimetres for two control steps: the pile then changed under a loader 8 m away.)"""
        self.full_check[self._check_env(env)] = 0

    def sleep_all(self, env: int | None = None) -> None:
        """Merge every active particle of env (or all) into the terrain (velocities zeroed): for
        a pile known to be settled (after piles.settle). No-op with the zone off."""
        if not self.sleep_on:
            return
        for e in self._envs(env):
            self.k_set_state(e, ACTIVE, ASLEEP)
            self.k_terrain_rebuild(e)
