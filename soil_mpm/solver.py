"""The MLS-MPM muck solver: N independent soils (environments) stepped in one kernel launch.

See the package docstring (``soil_mpm/__init__.py``) for the public API and
``docs/soil_mpm.md`` for the formulation. Internals, in brief:

* MLS-MPM / APIC with quadratic B-splines on a dense grid covering the drift's end
  (x in [domain.x_min, drift.length], the full drift cross-section). All fields carry a
  leading environment axis.
* Particles store position, velocity, the APIC affine matrix C (= velocity gradient
  estimate), the Cauchy stress (hypoelastic, Jaumann rate) and J = det F.
* Mohr–Coulomb return mapping in principal stresses (closed form, plane / edge / apex),
  non-associated with a dilatancy angle, tension cut-off. Drucker–Prager as an option.
* Particle-to-grid transfer without float atomics: each environment's particles are
  scattered serially by one thread (plain load/add/store), environments in parallel.
  This is deterministic (fixed summation order) and avoids Taichi's CPU CAS loops.
* Sleeping particles: at rest and away from the tool their constant grid contribution
  (mass and stress force) lives on a static grid; they skip P2G, G2P and stress update.
"""


import math
from dataclasses import dataclass

import numpy as np
import taichi as ti

from lhd_common.drift import DriftGeometry, load_drift
from lhd_common.geometry import ToolGeometry, quat_to_matrix

from . import runtime
from .config import SoilConfig, load_soil_config

ACTIVE, WANT_SLEEP, ASLEEP, FAILED = 0, 1, 2, 3
MODEL_MC, MODEL_DP = 0, 1
PAD = 3  # grid cells beyond the domain on every side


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
    from scipy.spatial.transform import Rotation
    return Rotation.from_matrix(R).as_quat()  # (x, y, z, w)


@ti.data_oriented
class MPMSolver:
    """N soils in one drift-end domain. Create ONE per process (each instance compiles).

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
        runtime.init()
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
        if not (d.pile_start_x - 1.0 >= c.domain.x_min >= 0.0):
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
        self.sleep_on = bool(s.enabled)
        self.v_sleep, self.t_sleep, self.v_wake, self.a_wake = float(s.v_sleep), float(s.t_sleep), float(s.v_wake), float(s.a_wake)
        self.check_every, self.rebuild_every = int(s.check_every), int(s.rebuild_every)
        self.sleep_margin = float(s.tool_margin_cells) * dx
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
        # --- grid
        # active grid: (momentum x, y, z, mass) packed, one address per node
        self.g4 = ti.Vector.field(4, ti.f32, shape=G3)
        self.slice_hit = ti.field(ti.i32, shape=(E, self.NX))
        # slab colouring of the scatter
        self.SLAB = 4
        self.NS = (self.NX + self.SLAB - 1) // self.SLAB
        self.NS2 = (self.NS + 1) // 2
        self.slab_count = ti.field(ti.i32, shape=(E, self.NS))
        self.slab_start = ti.field(ti.i32, shape=(E, self.NS))
        self.slab_fill = ti.field(ti.i32, shape=(E, self.NS))
        self.plist = ti.field(ti.i32, shape=(E, P))
        self.gv = ti.Vector.field(3, ti.f32, shape=G3)
        self.sm = ti.field(ti.f32, shape=G3)        # static (sleepers) mass
        self.sf = ti.Vector.field(3, ti.f32, shape=G3)  # static stress force
        self.gwake = ti.field(ti.i32, shape=G3)
        # --- per environment parameters
        self.rho = ti.field(ti.f32, shape=E)
        self.lam = ti.field(ti.f32, shape=E)
        self.mu = ti.field(ti.f32, shape=E)
        self.model = ti.field(ti.i32, shape=E)
        self.sinphi = ti.field(ti.f32, shape=E)
        self.sinpsi = ti.field(ti.f32, shape=E)
        self.coh = ti.field(ti.f32, shape=E)
        self.tcut = ti.field(ti.f32, shape=E)   # < 0: at apex
        self.pen_scale = ti.field(ti.f32, shape=E)
        self.damping = ti.field(ti.f32, shape=E)
        # --- tool
        self.n_parts = ti.field(ti.i32, shape=())
        self.part_c = ti.Vector.field(3, ti.f32, shape=self.MAXP)
        self.part_R = ti.Matrix.field(3, 3, ti.f32, shape=self.MAXP)
        self.part_h = ti.Vector.field(3, ti.f32, shape=self.MAXP)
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
        self.edge_w = ti.Vector.field(3, ti.f32, shape=(E, 2))
        self.f_slice = ti.Vector.field(3, ti.f32, shape=(E, self.NX))
        self.t_slice = ti.Vector.field(3, ti.f32, shape=(E, self.NX))
        self.v_slice = ti.field(ti.f32, shape=(E, self.NX))
        self.imp_f = ti.Vector.field(3, ti.f64, shape=E)
        self.imp_t = ti.Vector.field(3, ti.f64, shape=E)
        # --- errors
        self.err_nan = ti.field(ti.i32, shape=E)
        self.err_esc = ti.field(ti.i32, shape=E)
        self.err_first = ti.field(ti.i32, shape=E)

        self.tool_geometry: ToolGeometry | None = None
        self._n_host = [0] * E
        self._nmax = 0
        self._substep_count = 0
        self.time = 0.0
        self.removed_mass = np.zeros(E)
        self.err_first.fill(2 ** 30)
        for e in range(E):
            self.set_material(e)
        self.tR.from_numpy(np.tile(np.eye(3, dtype=np.float32), (E, 1, 1)))

    # ================================================================= host API: setup
    def _check_env(self, env) -> int:
        if not isinstance(env, (int, np.integer)) or not (0 <= env < self.E):
            raise IndexError(f"environment index {env!r} out of range [0, {self.E})")
        return int(env)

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
        if old_rho > 0 and self.n_part[env] > 0 and mat.density != old_rho:
            self._scale_stress(env, mat.density / old_rho)
            self._rebuild_static()
        self.rho[env] = mat.density
        self.lam[env] = mat.lame_lambda
        self.mu[env] = mat.shear_modulus
        self.model[env] = MODEL_MC if mat.model == "mohr_coulomb" else MODEL_DP
        self.sinphi[env] = math.sin(math.radians(mat.friction_angle_deg))
        self.sinpsi[env] = math.sin(math.radians(mat.dilatancy_angle_deg))
        self.coh[env] = mat.cohesion
        self.tcut[env] = mat.tension_cutoff
        self.pen_scale[env] = s
        self._mat = getattr(self, "_mat", {})
        self._mat[env] = mat

    def material(self, env: int):
        """The MaterialConfig of an environment."""
        return self._mat[self._check_env(env)]

    def particle_mass(self, env: int) -> float:
        return float(self.rho[self._check_env(env)]) * self.p_vol

    def set_particles(self, env: int, x: np.ndarray, v: np.ndarray | None = None,
                      stress: np.ndarray | None = None, J: np.ndarray | None = None,
                      C: np.ndarray | None = None, state: np.ndarray | None = None) -> None:
        """Replace env's particles. x (n,3) m; v (n,3); stress (n,3,3) Pa (tension +);
        J (n,); C (n,3,3); state (n,) (0 active, 2 asleep). All particles have the volume
        dx^3/ppc and the env's density."""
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

        def full(a, shape, fill):
            out = np.zeros((self.P,) + shape, dtype=np.float32)
            if fill is not None:
                out[:] = fill
            if a is not None:
                a = np.asarray(a, dtype=np.float32)
                if a.shape != (n,) + shape:
                    raise ValueError(f"set_particles(env={env}): expected shape {(n,) + shape}, got {a.shape}")
                out[:n] = a
            return out
        self._set_env_rows(env, full(x, (3,), None), full(v, (3,), None), full(C, (3, 3), None),
                           full(stress, (3, 3), None), full(J, (), 1.0),
                           np.concatenate([np.asarray(state if state is not None else np.zeros(n), dtype=np.int32),
                                           np.zeros(self.P - n, dtype=np.int32)]))
        self.n_part[env] = n
        self._n_host[env] = n
        self._nmax = max(self._n_host)
        self.removed_mass[env] = 0.0
        self.err_nan[env] = 0
        self.err_esc[env] = 0
        self.err_first[env] = 2 ** 30
        self._rebuild_static()

    def reset(self) -> None:
        """Empty every environment and reset all solver-global state (grids, substep
        counter, time, CFL history): the same calls after reset() give the same results.
        (Environments share the CFL substep, so a run of one env is reproducible given the
        whole batch's inputs.)"""
        for f in (self.g4, self.slice_hit, self.gv, self.sm, self.sf, self.gwake, self.v_slice, self.f_slice,
                  self.t_slice, self.imp_f, self.imp_t, self.n_part, self.err_nan, self.err_esc, self.state,
                  self.calm, self.x, self.v, self.C, self.sig, self.tool_on):
            f.fill(0)
        self.J.fill(1.0)
        self.err_first.fill(2 ** 30)
        self._substep_count = 0
        self.time = 0.0
        self.removed_mass[:] = 0.0
        self._n_host = [0] * self.E
        self._nmax = 0

    def _set_env_rows(self, env, x, v, C, sig, J, state):
        for fld, a in ((self.x, x), (self.v, v), (self.C, C), (self.sig, sig), (self.J, J), (self.state, state)):
            full = fld.to_numpy()
            full[env] = a
            fld.from_numpy(full)
        cm = self.calm.to_numpy()
        cm[env] = 0
        self.calm.from_numpy(cm)
        vs = self.v_slice.to_numpy()
        vs[env] = 0
        self.v_slice.from_numpy(vs)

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
        for i, p in enumerate(tool.parts):
            c[i], R[i], h[i] = p.center, quat_to_matrix(p.quat), p.half_extents
        self.part_c.from_numpy(c)
        self.part_R.from_numpy(R)
        self.part_h.from_numpy(h)
        self.n_parts[None] = len(tool.parts)
        if tool.cutting_edge is not None:
            self.edge_local.from_numpy(np.asarray(tool.cutting_edge, np.float32).reshape(2, 3))
            self.has_edge[None] = 1
        else:
            self.has_edge[None] = 0
        self.tool_geometry = tool

    def set_tool_state(self, pos, quat, lin_vel=None, ang_vel=None, env: int | None = None) -> None:
        """Tool pose (position m, quaternion xyzw) and world-frame linear (m/s) and angular
        (rad/s) velocity; arrays (E, ...) for all envs, or single values with env=i. Within a
        step the pose is advanced kinematically with these velocities every substep."""
        if self.tool_geometry is None:
            raise RuntimeError("set_tool_state: call set_tool_geometry first")
        envs = list(range(self.E)) if env is None else [self._check_env(env)]
        k = len(envs)
        pos = np.asarray(pos, dtype=np.float64).reshape(k, 3)
        quat = np.asarray(quat, dtype=np.float64).reshape(k, 4)
        lv = np.zeros((k, 3)) if lin_vel is None else np.asarray(lin_vel, dtype=np.float64).reshape(k, 3)
        av = np.zeros((k, 3)) if ang_vel is None else np.asarray(ang_vel, dtype=np.float64).reshape(k, 3)
        for name, a in (("pos", pos), ("quat", quat), ("lin_vel", lv), ("ang_vel", av)):
            if not np.all(np.isfinite(a)):
                raise ValueError(f"set_tool_state: '{name}' has NaN/inf")
        if np.any(np.linalg.norm(quat, axis=1) < 1e-9):
            raise ValueError("set_tool_state: zero quaternion")
        for i, e in enumerate(envs):
            self.tpos[e] = pos[i].tolist()
            self.tR[e] = quat_to_matrix(quat[i]).tolist()
            self.tvel[e] = lv[i].tolist()
            self.tomg[e] = av[i].tolist()
            self.tool_on[e] = 1
        self.k_tool_prepare()

    def disable_tool(self, env: int | None = None) -> None:
        for e in (range(self.E) if env is None else [self._check_env(env)]):
            self.tool_on[e] = 0

    def tool_pose(self, env: int) -> tuple[np.ndarray, np.ndarray]:
        """Current tool (position, quaternion xyzw) of env (advanced by the last step)."""
        env = self._check_env(env)
        return self.tpos[env].to_numpy().astype(float), _quat_from_matrix(self.tR[env].to_numpy().astype(float))

    # ================================================================= host API: stepping
    def stable_dt(self, extra_speed: float = 0.0) -> float:
        """CFL substep: cfl*dx/(c_p + |v|max(grid) + tool speed + extra_speed), capped by
        resolution.max_dt."""
        rho = self.rho.to_numpy()
        cp = np.sqrt((self.lam.to_numpy() + 2 * self.mu.to_numpy()) / rho).max()
        vmax = float(self.v_slice.to_numpy().max())
        vt = 0.0
        if self.tool_geometry is not None and self.tool_on.to_numpy().any():
            r = max(np.linalg.norm(np.asarray(p.center)) + np.linalg.norm(p.half_extents) for p in self.tool_geometry.parts)
            vt = float(np.max(np.linalg.norm(self.tvel.to_numpy(), axis=1) + np.linalg.norm(self.tomg.to_numpy(), axis=1) * r))
        return min(self.cfg.resolution.cfl * self.dx / (cp + vmax + vt + extra_speed), self.cfg.resolution.max_dt)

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
        # the grid speed may grow by up to g*duration within the step
        dt_c = self.stable_dt(self.gravity * duration)
        n = max(1, int(math.ceil(duration / dt_c - 1e-9)))
        dt = duration / n
        self.imp_f.fill(0)
        self.imp_t.fill(0)
        for _ in range(n):
            self._substep(dt, damping)
        self._check_errors()
        self.time += duration
        f = self.imp_f.to_numpy() / duration
        t = self.imp_t.to_numpy() / duration
        return StepResult(force=f, torque=t, substeps=n, dt=dt)

    def _substep(self, dt: float, damping: float) -> None:
        self._substep_count += 1
        k = self._substep_count
        check = self.sleep_on and (k % self.check_every == 0)
        self.k_substep(dt, damping, 1 if check else 0, 1 if self.sleep_on else 0, self._nmax)
        if check:
            self.k_sleep_manage()
        if self.sleep_on and k % self.rebuild_every == 0:
            self._rebuild_static()

    def _check_errors(self) -> None:
        nan = self.err_nan.to_numpy()
        esc = self.err_esc.to_numpy()
        if not (nan.any() or esc.any()):
            return
        first = self.err_first.to_numpy()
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

    # ================================================================= host API: queries
    def export(self, env: int) -> dict:
        """Particle arrays of env: x (n,3), v (n,3), stress (n,3,3) Pa, J (n,), state (n,),
        mass (n,) kg."""
        env = self._check_env(env)
        n = int(self.n_part[env])
        out = {
            "x": self.x.to_numpy()[env, :n].astype(np.float64),
            "v": self.v.to_numpy()[env, :n].astype(np.float64),
            "stress": self.sig.to_numpy()[env, :n].astype(np.float64),
            "C": self.C.to_numpy()[env, :n].astype(np.float64),
            "J": self.J.to_numpy()[env, :n].astype(np.float64),
            "state": self.state.to_numpy()[env, :n].copy(),
        }
        out["mass"] = np.full(n, self.particle_mass(env))
        return out

    def total_mass(self, env: int) -> float:
        """Mass of env's particles, kg (exact: particle count x particle mass)."""
        return int(self.n_part[self._check_env(env)]) * self.particle_mass(env)

    def kinetic_energy(self, env: int) -> float:
        d = self.export(env)
        return float(0.5 * np.sum(d["mass"] * np.sum(d["v"] ** 2, axis=1)))

    def active_count(self, env: int | None = None) -> int:
        st = self.state.to_numpy()
        n = self.n_part.to_numpy()
        envs = range(self.E) if env is None else [self._check_env(env)]
        return int(sum(np.sum(st[e, :n[e]] <= WANT_SLEEP) for e in envs))

    def particle_count(self, env: int | None = None) -> int:
        n = self.n_part.to_numpy()
        return int(n.sum() if env is None else n[self._check_env(env)])

    def remove_particles(self, env: int, mask: np.ndarray) -> float:
        """Explicitly remove env's particles where mask (n,) is True (e.g. the material dumped
        from a bucket). Returns the removed mass (kg), also added to ``removed_mass[env]``."""
        env = self._check_env(env)
        d = self.export(env)
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (len(d["x"]),):
            raise ValueError(f"remove_particles: mask must have shape ({len(d['x'])},), got {mask.shape}")
        keep = ~mask
        removed = float(mask.sum()) * self.particle_mass(env)
        rm = self.removed_mass.copy()
        self.set_particles(env, d["x"][keep], d["v"][keep], d["stress"][keep], d["J"][keep], d["C"][keep],
                           d["state"][keep])
        self.removed_mass = rm
        self.removed_mass[env] += removed
        return removed

    # ---------------------------------------------------------------- measurements
    def mass_in_hull(self, env: int, hull_points_world: np.ndarray) -> float:
        """Mass (kg) of env's particles inside the convex hull of the given world points."""
        from .measure import inside_hull
        x = self.export(env)["x"]
        return float(inside_hull(x, hull_points_world).sum()) * self.particle_mass(env)

    def remove_in_hull(self, env: int, hull_points_world: np.ndarray) -> float:
        """Explicitly remove env's particles inside the convex hull (e.g. the load of a bucket
        that is about to leave the soil domain); returns the removed mass, kg."""
        from .measure import inside_hull
        return self.remove_particles(env, inside_hull(self.export(env)["x"], hull_points_world))

    def heightmap(self, env: int, x_range=None, y_range=None, res: float | None = None):
        """Surface height on a grid (default: the domain at cell size dx):
        (h (nx, ny), x_centers, y_centers); empty cells are 0 (the floor)."""
        from .measure import heightmap
        x = self.export(env)["x"]
        return heightmap(x, x_range or (self.x_min, self.L), y_range or (-self.hw, self.hw), res or self.dx,
                         particle_radius=0.5 * float(self.p_spacing[2]))

    def pile_edge(self, env: int, threshold: float = 0.3, res: float | None = None, x_range=None, y_range=None):
        """The pile's toe line along the drift: (y_centers, x_edge) (see measure.pile_edge)."""
        from .measure import pile_edge
        x = self.export(env)["x"]
        return pile_edge(x, x_range or (self.x_min, self.L), y_range or (-self.hw, self.hw), res or self.dx,
                         threshold, particle_radius=0.5 * float(self.p_spacing[2]))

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

    # ================================================================= kernels
    @ti.func
    def _node_pos(self, I):
        return ti.Vector([self.ox, self.oy, self.oz]) + I.cast(ti.f32) * self.dx

    @ti.func
    def _tool_sd(self, e, xn):
        """Signed distance of xn to the tool (min over parts) and the outward normal."""
        best = 1e9
        nrm = ti.Vector([0.0, 0.0, 1.0])
        for k in range(self.n_parts[None]):
            R = self.pw_R[e, k]
            q = R.transpose() @ (xn - self.pw_c[e, k])
            h = self.part_h[k]
            d = ti.abs(q) - h
            dout = ti.max(d, 0.0)
            dmax = ti.max(d[0], ti.max(d[1], d[2]))
            sd = dout.norm() + ti.min(dmax, 0.0)
            if sd < best:
                best = sd
                nl = ti.Vector([0.0, 0.0, 0.0])
                if dmax > 0:
                    for a in ti.static(range(3)):
                        nl[a] = dout[a] * (1.0 if q[a] >= 0 else -1.0)
                    nl = nl / ti.max(nl.norm(), 1e-12)
                else:
                    ax = 0
                    if d[1] > d[ax]:
                        ax = 1
                    if d[2] > d[ax]:
                        ax = 2
                    nl[ax] = 1.0 if q[ax] >= 0 else -1.0
                nrm = R @ nl
        return best, nrm

    @ti.func
    def _tool_prepare(self, e):
        """World transforms and bounding box of env e's tool parts at its current pose."""
        lo = ti.Vector([1e9, 1e9, 1e9])
        hi = ti.Vector([-1e9, -1e9, -1e9])
        for k in range(self.n_parts[None]):
            R = self.tR[e] @ self.part_R[k]
            c = self.tpos[e] + self.tR[e] @ self.part_c[k]
            self.pw_R[e, k] = R
            self.pw_c[e, k] = c
            ext = ti.abs(R) @ self.part_h[k]
            lo = ti.min(lo, c - ext)
            hi = ti.max(hi, c + ext)
        self.t_lo[e] = lo
        self.t_hi[e] = hi
        for s in ti.static(range(2)):
            self.edge_w[e, s] = self.tpos[e] + self.tR[e] @ self.edge_local[s]


    @ti.kernel
    def k_tool_prepare(self):
        for e in range(self.E):
            if self.tool_on[e]:
                self._tool_prepare(e)

    @ti.func
    def _weights(self, xp):
        Xp = (xp - ti.Vector([self.ox, self.oy, self.oz])) * self.inv_dx
        base = ti.cast(Xp - 0.5, ti.i32)
        fx = Xp - base.cast(ti.f32)
        w = [0.5 * (1.5 - fx) ** 2, 0.75 - (fx - 1.0) ** 2, 0.5 * (fx - 0.5) ** 2]
        return base, fx, w

    @ti.func
    def _scatter(self, e, p, dt, pm):
        xp = self.x[e, p]
        base, fx, w = self._weights(xp)
        stress = (-dt * self.p_vol * self.J[e, p] * 4.0 * self.inv_dx * self.inv_dx) * self.sig[e, p]
        affine = stress + pm * self.C[e, p]
        mv = pm * self.v[e, p]
        for ii in ti.static(range(3)):
            self.slice_hit[e, base[0] + ii] = 1
        for i, j, k in ti.static(ti.ndrange(3, 3, 3)):
            offs = ti.Vector([i, j, k])
            dpos = (offs.cast(ti.f32) - fx) * self.dx
            wt = w[i][0] * w[j][1] * w[k][2]
            I = base + offs
            mom = wt * (mv + affine @ dpos)
            # plain load/add/store: no other thread writes this node in this pass
            self.g4[e, I] = self.g4[e, I] + ti.Vector([mom[0], mom[1], mom[2], wt * pm])

    @ti.kernel
    def k_bin(self):
        self._f_bin()

    @ti.func
    def _f_bin(self):
        """Bin active particles by x-slab (SLAB cells wide), serially per environment so the
        order inside a slab is the particle order (deterministic)."""
        ti.loop_config(block_dim=1)
        for e in range(self.E):
            for sl in range(self.NS):
                self.slab_count[e, sl] = 0
            for p in range(self.n_part[e]):
                if self.state[e, p] <= WANT_SLEEP:
                    b = ti.cast((self.x[e, p][0] - self.ox) * self.inv_dx - 0.5, ti.i32)
                    sl = b // self.SLAB
                    self.slab_count[e, sl] = self.slab_count[e, sl] + 1
            acc = 0
            for sl in range(self.NS):
                self.slab_start[e, sl] = acc
                self.slab_fill[e, sl] = acc
                acc += self.slab_count[e, sl]
            for p in range(self.n_part[e]):
                if self.state[e, p] <= WANT_SLEEP:
                    b = ti.cast((self.x[e, p][0] - self.ox) * self.inv_dx - 0.5, ti.i32)
                    sl = b // self.SLAB
                    self.plist[e, self.slab_fill[e, sl]] = p
                    self.slab_fill[e, sl] = self.slab_fill[e, sl] + 1

    @ti.kernel
    def k_p2g_color(self, dt: ti.f32, color: ti.i32):
        self._f_p2g_color(dt, color)

    @ti.func
    def _f_p2g_color(self, dt, color):
        """Scatter the slabs of one colour (even or odd) in parallel: a particle in slab s
        touches nodes of slabs s and s+1 only, so slabs two apart never share a node."""
        ti.loop_config(block_dim=1)
        for e, q in ti.ndrange(self.E, self.NS2):
            sl = 2 * q + color
            if sl < self.NS:
                pm = self.rho[e] * self.p_vol
                st = self.slab_start[e, sl]
                for t in range(self.slab_count[e, sl]):
                    self._scatter(e, self.plist[e, st + t], dt, pm)

    @ti.kernel
    def k_substep(self, dt: ti.f32, damping: ti.f32, full: ti.i32, sleep_on: ti.i32, nmax: ti.i32):
        """One substep in one launch: bin, scatter (two colours), grid update with tool and
        boundaries, tool reduction and kinematics, gather and stress update. The phases are
        top-level loops, which Taichi runs one after the other."""
        self._f_bin()
        self._f_p2g_color(dt, 0)
        self._f_p2g_color(dt, 1)
        self._f_grid(dt, damping, full)
        self._f_tool_reduce(dt)
        self._f_g2p(dt, sleep_on, nmax)

    def k_p2g(self, dt: float) -> None:
        """Particle-to-grid transfer of the active particles (no float atomics)."""
        self.k_bin()
        self.k_p2g_color(dt, 0)
        self.k_p2g_color(dt, 1)

    @ti.func
    def _wall_bc(self, v, n, mu):
        vn = v.dot(n)
        out = v
        if vn < 0:
            vt = v - vn * n
            vtn = vt.norm()
            scale = 0.0
            if vtn > 1e-12:
                scale = ti.max(0.0, 1.0 - mu * (-vn) / vtn)
            out = vt * scale
        return out

    @ti.kernel
    def k_grid(self, dt: ti.f32, damping: ti.f32, full: ti.i32):
        self._f_grid(dt, damping, full)

    @ti.func
    def _f_grid(self, dt, damping, full):
        for e, i in ti.ndrange(self.E, self.NX):
            fsum = ti.Vector([0.0, 0.0, 0.0])
            tsum = ti.Vector([0.0, 0.0, 0.0])
            vmax = 0.0
            pm = self.rho[e] * self.p_vol
            meps = 1e-4 * pm
            tool = self.tool_on[e]
            lo = self.t_lo[e] - self.tool_margin
            hi = self.t_hi[e] + self.tool_margin
            ny = self.NY
            if full == 0 and self.slice_hit[e, i] == 0:
                ny = 0  # no active particle touched this x-slice: nothing to do
            self.slice_hit[e, i] = 0
            for j, k in ti.ndrange(ny, self.NZ):
                g4 = self.g4[e, i, j, k]
                ma = g4[3]
                if ma == 0.0 and full == 0:
                    self.gv[e, i, j, k] = ti.Vector([0.0, 0.0, 0.0])
                    self.gwake[e, i, j, k] = 0
                    continue
                ms = self.sm[e, i, j, k]
                m = ma + ms
                wake = 0
                v = ti.Vector([0.0, 0.0, 0.0])
                if m > meps:
                    v = (ti.Vector([g4[0], g4[1], g4[2]]) + dt * self.sf[e, i, j, k]) / m
                    v[2] -= dt * self.gravity
                    if True:
                        if damping > 0:
                            v *= ti.max(0.0, 1.0 - damping * dt)
                        I = ti.Vector([i, j, k])
                        xn = self._node_pos(I)
                        # Nodes on or below the drift floor obey the floor alone: the tool does not
                        # drive them. Soil trapped there between the bucket's floor plate and the
                        # drift floor was otherwise squeezed elastically (no compression cap, soft E)
                        # and thrown out at ~10 m/s when the bucket lifted (docs: blow-ups).
                        if tool and ma > 0.0 and xn[2] > 0.0:
                            if self._in_box(xn, lo, hi):
                                sd, n = self._tool_sd(e, xn)
                                if sd < self.tool_margin:
                                    r = xn - self.tpos[e]
                                    vt = self.tvel[e] + self.tomg[e].cross(r)
                                    rel = v - vt
                                    rel2 = self._wall_bc(rel, n, self.tool_mu)
                                    vnew = vt + rel2
                                    f = -m * (vnew - v) / dt  # reaction on the tool
                                    fsum += f
                                    tsum += r.cross(f)
                                    v = vnew
                        # drift boundaries (separating contact, Coulomb friction)
                        if xn[2] <= 0.0:
                            v = self._wall_bc(v, ti.Vector([0.0, 0.0, 1.0]), self.mu_floor)
                        if xn[1] >= self.hw:
                            v = self._wall_bc(v, ti.Vector([0.0, -1.0, 0.0]), self.mu_wall)
                        if xn[1] <= -self.hw:
                            v = self._wall_bc(v, ti.Vector([0.0, 1.0, 0.0]), self.mu_wall)
                        if xn[0] >= self.L:
                            v = self._wall_bc(v, ti.Vector([-1.0, 0.0, 0.0]), self.mu_wall)
                        if xn[2] > self.wall_h:
                            ry = xn[1]
                            rz = xn[2] - self.roof_zc
                            rr = ti.sqrt(ry * ry + rz * rz)
                            if rr >= self.roof_R:
                                v = self._wall_bc(v, -ti.Vector([0.0, ry, rz]) / rr, self.mu_wall)
                        vn = v.norm()
                        if ma == 0.0:
                            # static-only node (visited on wake-check substeps): its sleepers
                            # wake if it is out of balance; it does not move itself
                            if vn > self.a_wake * dt:
                                wake = 1
                            v = ti.Vector([0.0, 0.0, 0.0])
                        else:
                            vmax = ti.max(vmax, vn)
                            if vn > self.v_wake:
                                wake = 1
                self.gv[e, i, j, k] = v
                self.gwake[e, i, j, k] = wake
                self.g4[e, i, j, k] = ti.Vector([0.0, 0.0, 0.0, 0.0])
            self.f_slice[e, i] = fsum
            self.t_slice[e, i] = tsum
            self.v_slice[e, i] = vmax

    @ti.kernel
    def k_tool_reduce(self, dt: ti.f32):
        self._f_tool_reduce(dt)

    @ti.func
    def _f_tool_reduce(self, dt):
        for e in range(self.E):
            if self.tool_on[e]:
                fs = ti.Vector([0.0, 0.0, 0.0], ti.f64)
                ts = ti.Vector([0.0, 0.0, 0.0], ti.f64)
                for i in range(self.NX):
                    fs += self.f_slice[e, i].cast(ti.f64)
                    ts += self.t_slice[e, i].cast(ti.f64)
                self.imp_f[e] += fs * dt
                self.imp_t[e] += ts * dt
                # advance the tool kinematically
                self.tpos[e] += self.tvel[e] * dt
                w = self.tomg[e]
                th = w.norm() * dt
                if th > 0:
                    a = w / w.norm()
                    K = ti.Matrix([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
                    Rot = ti.Matrix.identity(ti.f32, 3) + ti.sin(th) * K + (1.0 - ti.cos(th)) * (K @ K)
                    R = Rot @ self.tR[e]
                    # re-orthonormalise (Gram-Schmidt on columns)
                    c0 = ti.Vector([R[0, 0], R[1, 0], R[2, 0]]).normalized()
                    c1 = ti.Vector([R[0, 1], R[1, 1], R[2, 1]])
                    c1 = (c1 - c0.dot(c1) * c0).normalized()
                    c2 = c0.cross(c1)
                    self.tR[e] = ti.Matrix.cols([c0, c1, c2])
                self._tool_prepare(e)  # for the next substep

    @ti.func
    def _sym_eig(self, A, sweeps: ti.template() = 8):
        """Eigen-decomposition of a symmetric 3x3 matrix by cyclic Jacobi rotations (robust for
        repeated eigenvalues, where taichi's analytic sym_eig loses orthogonality in f32).
        Returns (eigenvalues, eigenvectors as columns)."""
        V = ti.Matrix.identity(ti.f32, 3)
        for _sweep in range(sweeps):
            off = A[0, 1] * A[0, 1] + A[0, 2] * A[0, 2] + A[1, 2] * A[1, 2]
            dia = A[0, 0] * A[0, 0] + A[1, 1] * A[1, 1] + A[2, 2] * A[2, 2]
            if off <= 1e-12 * dia + 1e-30:
                break
            for pqr in ti.static([(0, 1, 2), (0, 2, 1), (1, 2, 0)]):
                p, q, r = pqr
                apq = A[p, q]
                if ti.abs(apq) > 1e-30:
                    th = (A[q, q] - A[p, p]) / (2.0 * apq)
                    t = 1.0 / (ti.abs(th) + ti.sqrt(th * th + 1.0))
                    if th < 0:
                        t = -t
                    c = 1.0 / ti.sqrt(t * t + 1.0)
                    sn = t * c
                    arp = c * A[r, p] - sn * A[r, q]
                    arq = sn * A[r, p] + c * A[r, q]
                    A[p, p] = A[p, p] - t * apq
                    A[q, q] = A[q, q] + t * apq
                    A[p, q] = 0.0
                    A[q, p] = 0.0
                    A[r, p] = arp
                    A[p, r] = arp
                    A[r, q] = arq
                    A[q, r] = arq
                    for k in ti.static(range(3)):
                        vkp = V[k, p]
                        vkq = V[k, q]
                        V[k, p] = c * vkp - sn * vkq
                        V[k, q] = sn * vkp + c * vkq
        return ti.Vector([A[0, 0], A[1, 1], A[2, 2]]), V

    @ti.func
    def _null_vec(self, M):
        """Unit vector spanning the null space of a rank-2 symmetric 3x3 matrix (the
        largest cross product of two of its rows)."""
        r0 = ti.Vector([M[0, 0], M[0, 1], M[0, 2]])
        r1 = ti.Vector([M[1, 0], M[1, 1], M[1, 2]])
        r2 = ti.Vector([M[2, 0], M[2, 1], M[2, 2]])
        c = r0.cross(r1)
        n = c.norm_sqr()
        c2 = r0.cross(r2)
        n2 = c2.norm_sqr()
        if n2 > n:
            c = c2
            n = n2
        c3 = r1.cross(r2)
        n3 = c3.norm_sqr()
        if n3 > n:
            c = c3
            n = n3
        return c / ti.sqrt(ti.max(n, 1e-37))

    @ti.func
    def _eigvecs(self, A, ev):
        """Eigenvectors (columns, matching the descending eigenvalues ev) of a symmetric 3x3
        matrix in closed form: the most isolated eigenvalue's vector first (null space of
        A - ev I by cross products of rows), the second orthogonalised against it, the third
        their cross product. Where two eigenvalues nearly coincide, any orthonormal pair in
        their plane is an eigenbasis up to an error of the size of their gap, so the spectral
        reconstruction stays accurate to f32 round-off."""
        I3 = ti.Matrix.identity(ti.f32, 3)
        g01 = ev[0] - ev[1]
        g12 = ev[1] - ev[2]
        Q = I3
        if ti.max(g01, g12) > 1e-7 * (ti.abs(ev[0]) + ti.abs(ev[2])) + 1e-30:
            ia = 0
            ib = 2
            if g01 < g12:
                ia = 2
                ib = 0
            va = self._null_vec(A - ev[ia] * I3)
            vb = self._null_vec(A - ev[ib] * I3)
            vb = vb - vb.dot(va) * va
            nb = vb.norm()
            if nb < 1e-3:
                # degenerate pair: any unit vector orthogonal to va
                t = ti.Vector([1.0, 0.0, 0.0])
                if ti.abs(va[0]) > 0.6:
                    t = ti.Vector([0.0, 1.0, 0.0])
                vb = t - t.dot(va) * va
                nb = vb.norm()
            vb = vb / nb
            v0 = va
            v2 = vb
            if ia == 2:
                v0 = vb
                v2 = va
            v1 = v2.cross(v0)
            Q = ti.Matrix.cols([v0, v1, v2])
        return Q

    @ti.func
    def _eigvals(self, A):
        """Eigenvalues of a symmetric 3x3 matrix, descending (trigonometric closed form; used
        for the yield test only; accurate to f32 round-off of the stress)."""
        q = A.trace() / 3.0
        p1 = A[0, 1] * A[0, 1] + A[0, 2] * A[0, 2] + A[1, 2] * A[1, 2]
        p2 = (A[0, 0] - q) ** 2 + (A[1, 1] - q) ** 2 + (A[2, 2] - q) ** 2 + 2.0 * p1
        out = ti.Vector([q, q, q])
        if p2 > 1e-20 * (q * q) + 1e-30:
            pp = ti.sqrt(p2 / 6.0)
            B = (A - q * ti.Matrix.identity(ti.f32, 3)) / pp
            r = ti.min(1.0, ti.max(-1.0, 0.5 * B.determinant()))
            phi = ti.acos(r) / 3.0
            e1 = q + 2.0 * pp * ti.cos(phi)
            e3 = q + 2.0 * pp * ti.cos(phi + 2.0943951023931953)
            out = ti.Vector([e1, 3.0 * q - e1 - e3, e3])
        return out

    @ti.func
    def _sort3(self, w, Q):
        # sort eigenpairs descending (w[0] >= w[1] >= w[2])
        for _ in ti.static(range(2)):
            for a in ti.static(range(2)):
                if w[a] < w[a + 1]:
                    t = w[a]
                    w[a] = w[a + 1]
                    w[a + 1] = t
                    for r in ti.static(range(3)):
                        tq = Q[r, a]
                        Q[r, a] = Q[r, a + 1]
                        Q[r, a + 1] = tq
        return w, Q

    @ti.func
    def _mc_return(self, s, lam, G, sinphi, sinpsi, coh):
        """Mohr–Coulomb return of sorted principal stresses s (s0 >= s1 >= s2, tension +),
        closed form after Clausen et al. (2006), non-associated (potential angle psi)."""
        k = (1.0 + sinphi) / (1.0 - sinphi)
        mm = (1.0 + sinpsi) / (1.0 - sinpsi)
        sc = 2.0 * coh * ti.sqrt(k)
        apex = sc / (k - 1.0)
        f = k * s[0] - s[2] - sc
        out = s
        if f > 0:
            l2g = lam + 2.0 * G
            D = ti.Matrix([[l2g, lam, lam], [lam, l2g, lam], [lam, lam, l2g]])
            a1 = ti.Vector([k, 0.0, -1.0])
            b1 = ti.Vector([mm, 0.0, -1.0])
            rp1 = D @ b1 / a1.dot(D @ b1)
            sp = s - f * rp1
            if sp[0] >= sp[1] and sp[1] >= sp[2]:
                out = sp
            else:
                sa = ti.Vector([apex, apex, apex])
                t = 0.0
                ldir = ti.Vector([1.0, 1.0, k])
                if sp[1] > sp[0]:
                    # edge s0 = s1 (triaxial compression)
                    a2 = ti.Vector([0.0, k, -1.0])
                    b2 = ti.Vector([0.0, mm, -1.0])
                    rp2 = D @ b2 / a2.dot(D @ b2)
                    nn = rp1.cross(rp2)
                    ldir = ti.Vector([1.0, 1.0, k])
                    t = nn.dot(s - sa) / nn.dot(ldir)
                else:
                    # edge s1 = s2 (triaxial extension)
                    a3 = ti.Vector([k, -1.0, 0.0])
                    b3 = ti.Vector([mm, -1.0, 0.0])
                    rp3 = D @ b3 / a3.dot(D @ b3)
                    nn = rp1.cross(rp3)
                    ldir = ti.Vector([1.0, k, k])
                    t = nn.dot(s - sa) / nn.dot(ldir)
                if t < 0:
                    out = sa + t * ldir
                else:
                    out = sa
        return out

    @ti.func
    def _dp_return_tensor(self, sg, lam, G, sinphi, sinpsi, coh):
        """Drucker–Prager cone through the Mohr–Coulomb compression meridian (tension +),
        non-associated (cone angle from psi), radial return on the full tensor."""
        K = lam + 2.0 * G / 3.0
        al = 2.0 * sinphi / (ti.sqrt(3.0) * (3.0 - sinphi))
        alp = 2.0 * sinpsi / (ti.sqrt(3.0) * (3.0 - sinpsi))
        cosphi = ti.sqrt(1.0 - sinphi * sinphi)
        kc = 6.0 * coh * cosphi / (ti.sqrt(3.0) * (3.0 - sinphi))
        I3 = ti.Matrix.identity(ti.f32, 3)
        I1 = sg.trace()
        dev = sg - I1 / 3.0 * I3
        sj = ti.sqrt(0.5 * (dev * dev).sum())
        f = sj + al * I1 - kc
        out = sg
        if f > 0:
            dl = f / (G + 9.0 * K * al * alp)
            sj_new = sj - G * dl
            I1_new = I1 - 9.0 * K * alp * dl
            if sj_new <= 0 or sj < 1e-12:
                out = kc / (3.0 * al) * I3
            else:
                out = dev * (sj_new / sj) + I1_new / 3.0 * I3
        return out

    @ti.func
    def _edge_dist(self, e, xp):
        a = self.edge_w[e, 0]
        b = self.edge_w[e, 1]
        ab = b - a
        t = ti.min(1.0, ti.max(0.0, (xp - a).dot(ab) / ti.max(ab.dot(ab), 1e-12)))
        return (xp - (a + t * ab)).norm()

    @ti.func
    def _in_box(self, xp, lo, hi):
        r = 0
        if xp[0] >= lo[0] and xp[1] >= lo[1] and xp[2] >= lo[2] and xp[0] <= hi[0] and xp[1] <= hi[1] and xp[2] <= hi[2]:
            r = 1
        return r

    @ti.func
    def _nonfinite3(self, v):
        # bit test of the exponent: robust under fast-math (a float compare may be folded)
        r = 0
        for a in ti.static(range(3)):
            if (ti.bit_cast(v[a], ti.i32) & 0x7F800000) == 0x7F800000:
                r = 1
        return r

    @ti.func
    def _outside(self, xp):
        out = 0
        if xp[0] < self.x_min or xp[0] > self.L + self.tol or xp[2] < -self.tol or ti.abs(xp[1]) > self.hw + self.tol:
            out = 1
        elif xp[2] > self.wall_h:
            rz = xp[2] - self.roof_zc
            if ti.sqrt(xp[1] * xp[1] + rz * rz) > self.roof_R + self.tol:
                out = 1
        return out

    @ti.kernel
    def k_g2p(self, dt: ti.f32, sleep_on: ti.i32, nmax: ti.i32):
        self._f_g2p(dt, sleep_on, nmax)

    @ti.func
    def _f_g2p(self, dt, sleep_on, nmax):
        for e, p in ti.ndrange(self.E, nmax):
            if p < self.n_part[e] and self.state[e, p] <= WANT_SLEEP:
                xp = self.x[e, p]
                base, fx, w = self._weights(xp)
                nv = ti.Vector([0.0, 0.0, 0.0])
                nC = ti.Matrix.zero(ti.f32, 3, 3)
                for i, j, k in ti.static(ti.ndrange(3, 3, 3)):
                    offs = ti.Vector([i, j, k])
                    dpos = offs.cast(ti.f32) - fx
                    wt = w[i][0] * w[j][1] * w[k][2]
                    gvv = self.gv[e, base + offs]
                    nv += wt * gvv
                    nC += 4.0 * self.inv_dx * wt * gvv.outer_product(dpos)
                # --- stress: hypoelastic, Jaumann rate, then plastic return
                lam = self.lam[e]
                G = self.mu[e]
                Dm = 0.5 * (nC + nC.transpose())
                Wm = 0.5 * (nC - nC.transpose())
                sg = self.sig[e, p]
                sg += dt * (lam * Dm.trace() * ti.Matrix.identity(ti.f32, 3) + 2.0 * G * Dm + Wm @ sg - sg @ Wm)
                sg = 0.5 * (sg + sg.transpose())
                coh = self.coh[e]
                tool = self.tool_on[e]
                if tool and self.has_edge[None]:
                    if self._edge_dist(e, xp) < self.edge_band:
                        coh *= self.pen_scale[e]
                sinphi = self.sinphi[e]
                tc = self.tcut[e]
                # cheap pre-test: inside the Drucker-Prager cone inscribed in Mohr-Coulomb
                # (and below the cut-off) means elastic; only the rest pays for eigenvalues
                tanphi = sinphi / ti.sqrt(1.0 - sinphi * sinphi)
                den = ti.sqrt(9.0 + 12.0 * tanphi * tanphi)
                I1 = sg.trace()
                dev = sg - I1 / 3.0 * ti.Matrix.identity(ti.f32, 3)
                sj = ti.sqrt(0.5 * (dev * dev).sum())
                surely_elastic = sj + tanphi / den * I1 - 3.0 * coh / den < 0.0
                if tc >= 0 and I1 / 3.0 + 2.0 * sj / ti.sqrt(3.0) > tc:
                    surely_elastic = False
                if surely_elastic:
                    pass
                elif self.model[e] == MODEL_MC:
                    # exact yield test on closed-form principal stresses; only plastic
                    # particles pay for the eigenvectors (Jacobi) and the return
                    ev = self._eigvals(sg)
                    kk = (1.0 + sinphi) / (1.0 - sinphi)
                    fy = kk * ev[0] - ev[2] - 2.0 * coh * ti.sqrt(kk)
                    if fy > 1e-6 * (ti.abs(ev[0]) + ti.abs(ev[2]) + coh) or (tc >= 0 and ev[0] > tc):
                        r0 = self._mc_return(ev, lam, G, sinphi, self.sinpsi[e], coh)
                        if r0[0] == r0[2]:
                            # apex return: isotropic result, no eigenvectors needed
                            sg = ti.min(r0[0], tc if tc >= 0 else r0[0]) * ti.Matrix.identity(ti.f32, 3)
                        else:
                            # closed-form eigenvectors, polished by one Jacobi sweep on
                            # Q^T sigma Q (already nearly diagonal)
                            Q0 = self._eigvecs(sg, ev)
                            wv, V = self._sym_eig(Q0.transpose() @ sg @ Q0, 1)
                            Q = Q0 @ V
                            wv, Q = self._sort3(wv, Q)
                            wv = self._mc_return(wv, lam, G, sinphi, self.sinpsi[e], coh)
                            if tc >= 0:
                                wv = ti.min(wv, tc)
                            sg = Q @ ti.Matrix([[wv[0], 0.0, 0.0], [0.0, wv[1], 0.0], [0.0, 0.0, wv[2]]]) @ Q.transpose()
                else:
                    sg = self._dp_return_tensor(sg, lam, G, sinphi, self.sinpsi[e], coh)
                    if tc >= 0:
                        ev = self._eigvals(sg)
                        if ev[0] > tc:
                            wv, Q = self._sym_eig(sg)
                            wv = ti.min(wv, tc)
                            sg = Q @ ti.Matrix([[wv[0], 0.0, 0.0], [0.0, wv[1], 0.0], [0.0, 0.0, wv[2]]]) @ Q.transpose()
                self.sig[e, p] = sg
                self.J[e, p] *= (ti.Matrix.identity(ti.f32, 3) + dt * nC).determinant()
                xn = xp + dt * nv
                self.v[e, p] = nv
                self.C[e, p] = nC
                self.x[e, p] = xn
                bad_nan = self._nonfinite3(xn) + self._nonfinite3(nv) + self._nonfinite3(sg @ ti.Vector([1.0, 1.0, 1.0]))
                if bad_nan > 0:
                    self.state[e, p] = FAILED
                    ti.atomic_add(self.err_nan[e], 1)
                    ti.atomic_min(self.err_first[e], p)
                elif self._outside(xn):
                    self.state[e, p] = FAILED
                    ti.atomic_add(self.err_esc[e], 1)
                    ti.atomic_min(self.err_first[e], p)
                elif sleep_on:
                    near = tool and self._in_box(xn, self.t_lo[e] - self.sleep_margin, self.t_hi[e] + self.sleep_margin)
                    if (not near) and nv.norm() < self.v_sleep and nC.norm() * self.dx < self.v_sleep:
                        self.calm[e, p] += dt
                        if self.calm[e, p] >= self.t_sleep:
                            self.state[e, p] = WANT_SLEEP
                    else:
                        self.calm[e, p] = 0.0
                        self.state[e, p] = ACTIVE

    @ti.func
    def _static_add(self, e, p, sign):
        pm = self.rho[e] * self.p_vol
        xp = self.x[e, p]
        base, fx, w = self._weights(xp)
        stress = (-self.p_vol * self.J[e, p] * 4.0 * self.inv_dx * self.inv_dx) * self.sig[e, p]
        for i, j, k in ti.static(ti.ndrange(3, 3, 3)):
            offs = ti.Vector([i, j, k])
            dpos = (offs.cast(ti.f32) - fx) * self.dx
            wt = w[i][0] * w[j][1] * w[k][2]
            I = base + offs
            self.sm[e, I] = self.sm[e, I] + sign * wt * pm
            self.sf[e, I] = self.sf[e, I] + sign * wt * (stress @ dpos)

    @ti.kernel
    def k_sleep_manage(self):
        ti.loop_config(block_dim=1)
        for e in range(self.E):
            tool = self.tool_on[e]
            lo = self.t_lo[e] - self.sleep_margin
            hi = self.t_hi[e] + self.sleep_margin
            for p in range(self.n_part[e]):
                st = self.state[e, p]
                if st == WANT_SLEEP:
                    self.v[e, p] = ti.Vector([0.0, 0.0, 0.0])
                    self.C[e, p] = ti.Matrix.zero(ti.f32, 3, 3)
                    self.state[e, p] = ASLEEP
                    self._static_add(e, p, 1.0)
                elif st == ASLEEP:
                    xp = self.x[e, p]
                    wake = 0
                    if tool and self._in_box(xp, lo, hi):
                        wake = 1
                    else:
                        # any of the 8 nodes around the particle
                        Ib = ti.cast((xp - ti.Vector([self.ox, self.oy, self.oz])) * self.inv_dx, ti.i32)
                        for a, b, c in ti.static(ti.ndrange(2, 2, 2)):
                            if self.gwake[e, Ib + ti.Vector([a, b, c])]:
                                wake = 1
                    if wake:
                        self._static_add(e, p, -1.0)
                        self.state[e, p] = ACTIVE
                        self.calm[e, p] = 0.0

    @ti.kernel
    def k_static_rebuild(self):
        for e, i, j, k in self.sm:
            self.sm[e, i, j, k] = 0.0
            self.sf[e, i, j, k] = ti.Vector([0.0, 0.0, 0.0])
        ti.loop_config(block_dim=1)
        for e in range(self.E):
            for p in range(self.n_part[e]):
                if self.state[e, p] == ASLEEP:
                    self._static_add(e, p, 1.0)

    def _rebuild_static(self):
        self.k_static_rebuild()

    @ti.kernel
    def k_scale_stress(self, e: ti.i32, s: ti.f32):
        for p in range(self.n_part[e]):
            self.sig[e, p] *= s

    def _scale_stress(self, env, s):
        self.k_scale_stress(env, s)

    @ti.kernel
    def k_wake_all(self, e: ti.i32):
        for p in range(self.n_part[e]):
            if self.state[e, p] == ASLEEP or self.state[e, p] == WANT_SLEEP:
                self.state[e, p] = ACTIVE
                self.calm[e, p] = 0.0

    def set_sleeping(self, enabled: bool) -> None:
        """Switch sleeping particles on or off at run time (off wakes everyone)."""
        if not enabled:
            self.wake_all()
        self.sleep_on = bool(enabled)

    def wake_all(self, env: int | None = None) -> None:
        """Wake every sleeping particle (of env, or all)."""
        for e in (range(self.E) if env is None else [self._check_env(env)]):
            self.k_wake_all(e)
        self._rebuild_static()

    @ti.kernel
    def k_sleep_all(self, e: ti.i32):
        for p in range(self.n_part[e]):
            if self.state[e, p] <= WANT_SLEEP:
                self.state[e, p] = ASLEEP
                self.v[e, p] = ti.Vector([0.0, 0.0, 0.0])
                self.C[e, p] = ti.Matrix.zero(ti.f32, 3, 3)

    def sleep_all(self, env: int | None = None) -> None:
        """Put every active particle of env (or all) to sleep (velocities zeroed): for a pile
        known to be settled (after piles.settle)."""
        if not self.sleep_on:
            return
        for e in (range(self.E) if env is None else [self._check_env(env)]):
            self.k_sleep_all(e)
        self._rebuild_static()
