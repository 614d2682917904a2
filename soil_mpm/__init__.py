"""soil_mpm: the muck pile as a Taichi MLS-MPM soil with Mohr–Coulomb plasticity and two-way
rigid-tool coupling (no PyBullet inside). Formulation: docs/soil_mpm.md.

Public API (SI units; world frame of lhd_common.drift: z up, x towards the face, y left)
-----------------------------------------------------------------------------------------
Runtime
    soil_mpm.runtime.init(arch="cpu", threads=None, seed=0) -> dict
        ti.init exactly once per process; a later call with different settings raises
        RuntimeConfigError. Solvers call init() themselves (CPU, all cores by default;
        env vars LHD_TI_ARCH / LHD_TI_THREADS).

Configuration
    soil_mpm.config.load_soil_config(source="soil.yaml", preset=None, overrides=None) -> SoilConfig
        configs/soil.yaml with presets "train" (dx 0.32 m) and "fidelity" (dx 0.1 m);
        sections material / resolution / tool / sleep / domain / pile. Bad keys or values
        raise lhd_common.ConfigError naming the key.

Solver (create ONE per process: each instance compiles its kernels)
    s = soil_mpm.MPMSolver(n_envs=1, max_particles=60000, cfg=None, drift=None)
    s.set_material(env, density=None, youngs_modulus=None, poisson_ratio=None,
                   friction_angle_deg=None, cohesion=None, dilatancy_angle_deg=None,
                   tension_cutoff=None, model=None, penetration_force_scaling=None)
    s.set_particles(env, x, v=None, stress=None, J=None, C=None, state=None)
    s.set_tool_geometry(tool: lhd_common.geometry.ToolGeometry)      # shared by all envs
    s.set_tool_state(pos (E,3), quat_xyzw (E,4), lin_vel (E,3), ang_vel (E,3), env=None)
    s.disable_tool(env=None);  s.tool_pose(env) -> (pos, quat)
    r = s.step(duration, damping=0.0) -> StepResult(force (E,3), torque (E,3), substeps, dt)
        mean reaction of the soil ON the tool over the step, world frame, torque about the
        tool frame origin; CFL substeps; the tool pose advances with its velocities.
        Raises SoilSimulationError (.env, .kind "nan"|"escape") naming the environment.
    s.stable_dt() -> float;  s.time;  s.clock_lead (soil clock - s.time, |.| <= dt/2);  s.removed_mass (E,)
    s.max_grid_speed() -> (E,) m/s of the last step;  s.error_counts() -> (nan (E,), escaped (E,))
    s.reset_history(env): forget env's grid-speed record and the zone-check phase (pile reload)
    Queries: s.export(env) -> dict(x, v, stress, C, J, state, mass); s.positions(env) -> (n,3);
        s.total_mass(env); s.grid_mass(env) (active P2G + terrain grid, kg);
        s.kinetic_energy(env); s.particle_count(env=None); s.active_count(env=None);
        s.mass_in_hull(env, hull_points_world); s.heightmap(env, x_range, y_range, res)
        -> (h, xc, yc); s.pile_edge(env, threshold=0.3) -> (yc, x_edge);
        s.write_ply(env, path); s.remove_particles(env, mask, x=None) -> removed kg (in place; x: new
        positions of the kept active particles); s.compile_removal() (its kernel compiled now);
        s.remove_in_hull(env, hull_points_world) -> removed kg (a loaded bucket must be
        emptied this way before its material leaves the domain: escaping is an error);
        s.lattice_points(lo, hi, rng=None, jitter=0.0) -> (n,3) on the particle lattice;
        s.set_sleeping(enabled); s.reset()
    Active zone (soil_mpm/zone.py): particles at rest outside the tool's zone merge into the
        static terrain ("sleep"); s.wake_all(env=None) activates the terrain, s.sleep_all(env=None)
        merges every active particle (a settled pile)

Piles (soil_mpm.piles)
    SHAPES = ("convex", "concave", "left_skewed", "right_skewed")
    generate_pile(solver, shape, cfg=None, seed=None, density=None) -> dict(x, stress, ...)
    settle(solver, cfg=None, envs=None) -> dict;  default_pile(solver, env, shape, seed)
    save_pile(solver, env, path, shape, generation=0, seed=0, extra=None)
    load_pile(solver, env, path, density=None) -> meta

Tools and measurements
    soil_mpm.tools.make_bucket(width=3.5, depth=1.8, height=1.4, thickness=0.05) -> ToolGeometry
    soil_mpm.tools.make_plate(center, half_extents, quat); tools.hull_world(tool, pos, quat)
    soil_mpm.measure: inside_hull, heightmap, pile_edge, write_ply (numpy level)

Commands: `lhd bench soil` (soil_mpm.bench), `lhd demo` (soil_mpm.demo).
"""
from .runtime import init  # noqa: F401

__all__ = ["init", "MPMSolver", "SoilSimulationError", "StepResult", "load_soil_config"]


def __getattr__(name):  # lazy: importing soil_mpm does not import taichi
    if name in ("MPMSolver", "SoilSimulationError", "StepResult"):
        from . import solver
        return getattr(solver, name)
    if name == "load_soil_config":
        from .config import load_soil_config
        return load_soil_config
    raise AttributeError(name)
