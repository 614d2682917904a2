"""Per-environment logic shared by the single and the batched environments.

`LoadingCore` owns one environment slot `i` of a (possibly batched) world: the loading
lifecycle (consecutive loadings from one persistent pile, pile reset after N loadings, the
pool of pile generations, per-pile randomisation), the observation (depth image, lidar,
stacked scalars) and the paper's reward with every term in `info`. It never steps the world
itself: the owner calls `world.step(actions)` for all slots at once, then `core.after_step()`.

World protocol (implemented by `lhd_taichi.world.CoupledWorld`):

    n_envs; drift; reset_pile(i, shape, density, penetration_scaling, state=None, seed=0);
    save_pile(i) -> picklable state; reset_vehicle(i, x, y, yaw) (the bucket is emptied:
    its contents are removed as dumped); step(actions (N, 4), active (N,) bool);
    measure(i) -> Measurements; heightmap(i) -> (h (nx, ny), x0, y0, dx);
    vehicle_boxes(i) -> [(center, R, half_extents)]; particles(i) -> (P, 3).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from .config import PILE_SHAPES, EnvConfig
from .measurements import SCALAR_NAMES, Measurements
from .profiling import profiler_of
from .rewards import ma_step_terms, mpa_reward, pile_edge_spread, r_p
from .raycast import boxes_array
from .sensors import DepthCamera, FrameStacker, Lidar, Scene, SceneCache, boxes_mesh, heightmap_mesh

N_SCALARS = len(SCALAR_NAMES)
RESET_OPTION_KEYS = ("target_y", "pile_shape", "reset_pile", "generation", "density", "penetration_scaling",
                     "evaluation", "start_pose")


@dataclass
class PileRecord:
    shape: str
    generation: int
    state: Any  # the world's opaque pile state


class PilePool:
    """Pile generations: generation 0 of each shape is the world's freshly built pile; after
    `generation_every` loadings from a pile its state is saved here as generation g+1."""

    def __init__(self, pool_dir: str = "", size: int = 8):
        self.records: dict[tuple[str, int], list[PileRecord]] = {}
        self.pool_dir = pool_dir
        self.size = int(size)
        self.saved = 0

    def add(self, rec: PileRecord) -> None:
        recs = self.records.setdefault((rec.shape, rec.generation), [])
        recs.append(rec)
        if len(recs) > self.size:  # bounded memory over long training runs: drop the oldest
            del recs[0]
        self.saved += 1
        if self.pool_dir:
            import os
            import pickle
            os.makedirs(self.pool_dir, exist_ok=True)
            with open(os.path.join(self.pool_dir, f"{rec.shape}_g{rec.generation}_{self.saved - 1}.pkl"), "wb") as f:
                pickle.dump(rec, f)

    def available(self, shape: str) -> list[int]:
        return sorted({0} | {g for (s, g) in self.records if s == shape})

    def pick(self, shape: str, generation: int, rng: np.random.Generator) -> PileRecord | None:
        if generation == 0:
            return None
        recs = self.records.get((shape, generation))
        if not recs:
            have = self.available(shape)
            raise ValueError(f"pile generation {generation} of shape '{shape}' is not in the pool yet (have {have})")
        return recs[int(rng.integers(len(recs)))]


class LoadingCore:
    def __init__(self, cfg: EnvConfig, world, index: int, drift_mesh, rng_seed: int | None = None):
        self.cfg = cfg
        self.world = world
        self.i = index
        self.drift_mesh = drift_mesh
        self.scene_cache = SceneCache(drift_mesh, getattr(world, "drift", None))  # the mesh is world.drift's (envs._drift_mesh)
        self.heightfield_scene = True  # False: the reference Open3D Scene rebuilt every frame
        self.ma_cam = DepthCamera(cfg.ma_camera, cfg.depth_dtype)
        self.mpa_cam = DepthCamera(cfg.mpa_camera, cfg.depth_dtype)
        self.lidar = Lidar(cfg.lidar)
        self.stacker = FrameStacker(cfg.frame_stack, N_SCALARS)
        self._zeros = {"depth": self.ma_cam.encode(np.zeros(self.ma_cam.shape[1:])),
                       "lidar": np.zeros(self.lidar.n, dtype=np.float32)}
        self.unrendered = set(cfg.unrendered)  # observation parts read as zeros (MuckingEnv.observe_only)
        self.scale = np.asarray(cfg.scalar_scale, dtype=np.float64)
        self.pool = PilePool(cfg.pile.pool_dir, cfg.pile.pool_size)
        self.rng = np.random.default_rng(rng_seed)
        self.pile_info: dict[str, Any] = {}
        self.loadings_on_pile = 0
        self.pile_loaded = False
        self.target_y = 0.0
        self.step_count = 0
        self.l_prev = 0.0
        self.energy = 0.0
        self.hold_steps = 0
        self.last_m: Measurements | None = None
        self.episode_open = False

    # --- lifecycle ---------------------------------------------------------------------
    def seed(self, seed: int | None) -> None:
        self.rng = np.random.default_rng(seed)

    def new_pile(self, shape: str | None = None, generation: int | None = None, density: float | None = None,
                 penetration_scaling: float | None = None, evaluation: bool | None = None) -> None:
        p = self.cfg.pile
        if shape is None:
            shape = p.shapes[int(self.rng.integers(len(p.shapes)))]
        if shape not in PILE_SHAPES:
            raise ValueError(f"unknown pile_shape '{shape}' (known: {', '.join(PILE_SHAPES)})")
        if generation is None:
            avail = [g for g in self.pool.available(shape) if g <= p.max_generation]
            generation = int(avail[int(self.rng.integers(len(avail)))])
        generation = int(generation)
        if generation < 0:
            raise ValueError(f"pile generation must be >= 0, got {generation}")
        rec = self.pool.pick(shape, generation, self.rng)
        ev = self.cfg.evaluation if evaluation is None else bool(evaluation)
        d_rand = float(self.rng.uniform(p.density - p.density_perturbation, p.density + p.density_perturbation))
        pen_rand = float(self.rng.uniform(*p.penetration_scaling))
        if density is None:
            density = p.eval_density if ev else d_rand
        if penetration_scaling is None:
            penetration_scaling = pen_rand
        density, penetration_scaling = float(density), float(penetration_scaling)
        if not (math.isfinite(density) and density > 0):
            raise ValueError(f"density must be a finite positive number in kg/m^3, got {density}")
        if not (math.isfinite(penetration_scaling) and penetration_scaling > 0):
            raise ValueError(f"penetration_scaling must be finite and > 0, got {penetration_scaling}")
        self.world.reset_pile(self.i, shape, density, penetration_scaling,
                              state=None if rec is None else rec.state, seed=int(self.rng.integers(2 ** 31)))
        self.pile_info = {"pile_shape": shape, "generation": generation, "density": density,
                          "penetration_scaling": penetration_scaling}
        self.loadings_on_pile = 0
        self.pile_loaded = True

    def reset(self, options: Mapping[str, Any] | None = None) -> None:
        opts = dict(options or {})
        unknown = set(opts) - set(RESET_OPTION_KEYS)
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; known: {list(RESET_OPTION_KEYS)}")
        pile_keys = ("pile_shape", "generation", "density", "penetration_scaling", "evaluation")
        want_new = (bool(opts.get("reset_pile", False)) or not self.pile_loaded
                    or self.loadings_on_pile >= self.cfg.pile.loadings_per_pile
                    or any(k in opts for k in pile_keys))
        if want_new:
            self.new_pile(opts.get("pile_shape"), opts.get("generation"), opts.get("density"),
                          opts.get("penetration_scaling"), opts.get("evaluation"))
        ty = opts.get("target_y")
        if ty is None:
            ty = float(self.rng.uniform(-self.cfg.target_y_range, self.cfg.target_y_range))
        ty = float(ty)
        if not math.isfinite(ty) or abs(ty) > self.cfg.target_y_range + 1e-9:
            raise ValueError(f"target_y must be finite with |target_y| <= {self.cfg.target_y_range} m, got {ty}")
        self.target_y = ty
        sp = opts.get("start_pose")
        if sp is None:
            sp = (self.cfg.start_x, 0.0, 0.0)
        sp = tuple(float(v) for v in sp)
        if len(sp) != 3 or not all(math.isfinite(v) for v in sp):
            raise ValueError(f"start_pose must be finite (x, y, yaw), got {opts.get('start_pose')!r}")
        self.world.reset_vehicle(self.i, *sp)
        m = self.world.measure(self.i)
        m.check_finite()
        self.last_m = m
        self.step_count = 0
        self.l_prev = m.loaded_mass / self.cfg.capacity
        self.energy = 0.0
        self.hold_steps = 0
        self.episode_open = True
        self.stacker.reset(self._scaled_scalars(m))

    def finish_loading(self) -> None:
        """Book-keeping after a loading ends: count it, save a generation every `generation_every`."""
        self.loadings_on_pile += 1
        self.episode_open = False
        if self.loadings_on_pile % self.cfg.pile.generation_every == 0:
            self.pool.add(PileRecord(self.pile_info["pile_shape"], self.pile_info["generation"] + 1,
                                     self.world.save_pile(self.i)))

    # --- observation -------------------------------------------------------------------
    def _scaled_scalars(self, m: Measurements) -> np.ndarray:
        return m.scalars(self.target_y) * self.scale

    def scene(self, with_vehicle: bool = True):
        """This step's ray-casting scene (drift + soil surface, + the vehicle's boxes): a `HeightfieldScene` from
        the env's `SceneCache` (the drift's BVH built once; the soil and the boxes cast on the Taichi runtime), or
        with `heightfield_scene = False` the single Open3D `Scene` rebuilt from scratch (the reference; the same
        images up to float32 rounding)."""
        hm = self.world.heightmap(self.i)
        boxes = None
        if with_vehicle:
            cam_pos, _ = self.ma_cam.pose(self.last_m.front_pos, self.last_m.front_yaw)
            boxes = self.world.vehicle_boxes(self.i)
        if not self.heightfield_scene:
            h, x0, y0, dx = hm
            veh = boxes_mesh(boxes, exclude_point=cam_pos) if with_vehicle else None
            return Scene(self.drift_mesh, heightmap_mesh(h, x0, y0, dx), veh)
        return self.scene_cache.scene(hm, boxes_array(boxes, exclude_point=cam_pos) if with_vehicle else None)

    def unrendered_zero(self, key: str) -> np.ndarray:
        """What an unrendered part (cfg.unrendered) reads: zeros of its space, a fresh copy each step."""
        return self._zeros[key].copy()

    def observation(self) -> dict[str, np.ndarray]:
        m = self.last_m
        prof = profiler_of(self.world)
        skip = self.unrendered  # parts nobody reads: zeros of their space, no surface built for them
        out = {"scalars": self.stacker.stacked().copy()}
        if "depth" in skip and "lidar" in skip:
            return {"depth": self.unrendered_zero("depth"), "lidar": self.unrendered_zero("lidar"), **out}
        with prof("surface"):
            sc = self.scene(with_vehicle=self.cfg.ma_camera.include_vehicle)
        with prof("lidar"):
            if "lidar" in skip:
                out["lidar"] = self.unrendered_zero("lidar")
            elif hasattr(self.world, "lidar_rays"):  # the vehicle's own rays, intersected with drift + pile
                out["lidar"] = self.lidar.scan_rays(sc, *self.world.lidar_rays(self.i))
            else:
                out["lidar"] = self.lidar.scan(sc, m.front_pos, m.front_yaw)
        with prof("cameras"):
            out["depth"] = (self.unrendered_zero("depth") if "depth" in skip
                            else self.ma_cam.render(sc, m.front_pos, m.front_yaw))
        return {k: out[k] for k in ("depth", "lidar", "scalars")}

    def mpa_observation(self) -> np.ndarray:
        sc = self.scene(with_vehicle=self.cfg.mpa_camera.include_vehicle)
        return self.mpa_cam.render(sc)

    # --- the step ----------------------------------------------------------------------
    def after_step(self) -> tuple[float, bool, bool, dict]:
        """Reward, terminated, truncated, info for the control step the world just took."""
        with profiler_of(self.world)("rewards"):
            return self._after_step()

    def _after_step(self) -> tuple[float, bool, bool, dict]:
        cfg = self.cfg
        m = self.world.measure(self.i)
        m.check_finite()
        self.last_m = m
        self.step_count += 1
        self.stacker.push(self._scaled_scalars(m))
        l_t = m.loaded_mass / cfg.capacity
        still = (abs(m.cyl_vel[0]) < cfg.end_still_speed and abs(m.cyl_vel[1]) < cfg.end_still_speed
                 and abs(m.ground_speed) < cfg.end_still_speed)
        self.hold_steps = self.hold_steps + 1 if (m.tilt_frac >= cfg.end_tilt_fraction and still) else 0
        end_state = self.hold_steps * cfg.control_dt >= cfg.end_hold_time - 1e-9
        dx = float(m.bucket_tip[1] - self.target_y)
        terms = ma_step_terms(cfg.reward, dx=dx, l_t=l_t, l_prev=self.l_prev, wall_contact=m.wall_contact,
                              wheel_spin=m.wheel_spin, work=m.work, end_state=end_state)
        self.l_prev = l_t
        step_energy = float(sum(m.work.values()))
        self.energy += step_energy
        soil_error = getattr(self.world, "soil_error", [None] * (self.i + 1))[self.i]
        left_grid = getattr(self.world, "left_soil_grid", [None] * (self.i + 1))[self.i]
        terminated = bool(end_state) and soil_error is None and left_grid is None
        truncated = bool(not terminated and (self.step_count >= cfg.max_steps or soil_error is not None
                                             or left_grid is not None))
        info: dict[str, Any] = dict(terms)
        info.update({"fill_fraction": l_t, "loaded_mass": m.loaded_mass, "wall_contact": bool(m.wall_contact),
                     "wheel_spin": bool(m.wheel_spin), "end_state": bool(end_state), "time": m.t,
                     "step_energy": step_energy, "target_y": self.target_y,
                     "work_tilt": m.work["tilt"], "work_lift": m.work["lift"], "work_steer": m.work["steer"],
                     "work_engine": m.work["engine"]})
        if terminated or truncated:
            info.update(self.loading_summary(m, failure=truncated))
            if left_grid is not None:
                # a failure of the controller; the pile is intact (finished as usual below)
                info["left_soil_grid"] = info["failure_reason"] = left_grid
            if soil_error is not None:
                # the soil solver failed (NaN or escaped particles, frozen by the solver): the
                # loading is a failure and the next reset builds a new pile
                info["soil_error"] = soil_error
                self.pile_loaded = False
                self.episode_open = False
            else:
                self.finish_loading()
        return float(terms["reward"]), terminated, truncated, info

    def loading_summary(self, m: Measurements, failure: bool) -> dict[str, Any]:
        d = self.pile_spread()
        return {"pile_edge_spread": d, "flatness": math.exp(-d * d / self.cfg.reward.mpa_d0 ** 2),"mass": float(m.loaded_mass), "duration": float(self.step_count * self.cfg.control_dt),
                "energy": float(self.energy), "position_error": float(m.bucket_tip[1] - self.target_y),
                "failure": bool(failure), "fill_fraction": float(m.loaded_mass / self.cfg.capacity),
                "loading_index": int(self.loadings_on_pile), **self.pile_info}

    def pile_spread(self) -> float:
        """d: longitudinal spread of the pile edge (MPA's planarity term), over the drift width."""
        h, x0, y0, dx = self.world.heightmap(self.i)
        xs = x0 + dx * np.arange(h.shape[0])
        ys = y0 + dx * np.arange(h.shape[1])
        return pile_edge_spread(h, xs, threshold=0.1, y_mask=np.abs(ys) <= self.world.drift.half_width - dx)

    def mpa_reward(self, l: float) -> tuple[float, float, float]:
        d = self.pile_spread()
        return mpa_reward(l, d, self.cfg.reward.mpa_d0), d, math.exp(-d * d / self.cfg.reward.mpa_d0 ** 2)
