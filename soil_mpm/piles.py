"""Muck piles: the paper's four initial shapes, settling, save/load, a cache of settled piles.

Shapes (lateral profile of the crest across the drift, y > 0 is the left side looking at the
face, frame of lhd_common.drift): ``convex`` (crest highest on the centre line), ``concave``
(lowest on the centre line), ``left_skewed`` / ``right_skewed`` (highest at the left / right
wall). Along the drift each pile rises from its toe at the face slope to the crest height and
stays at the crest up to the face wall; a lower crest puts the toe closer to the face, so the
edge line varies with the shape. The crest height is solved so that the pile holds the
requested mass (particle count x particle mass, exact).
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .config import PileConfig

SHAPES = ("convex", "concave", "left_skewed", "right_skewed")
CACHE_DIR = Path(__file__).resolve().parent.parent / ".cache" / "piles"
FORMAT_VERSION = 1


def crest_profile(shape: str, y: np.ndarray, half_width: float, relief: float) -> np.ndarray:
    """Relative crest height in (0, 1] across the drift for a shape."""
    u = np.clip(np.asarray(y, dtype=float) / half_width, -1.0, 1.0)
    if shape == "convex":
        return 1.0 - relief * u ** 2
    if shape == "concave":
        return 1.0 - relief * (1.0 - u ** 2)
    if shape == "left_skewed":
        return 1.0 - relief * 0.5 * (1.0 - u)
    if shape == "right_skewed":
        return 1.0 - relief * 0.5 * (1.0 + u)
    raise ValueError(f"unknown pile shape '{shape}' (choose from {SHAPES})")


def pile_height(shape: str, x, y, crest: float, drift, face_slope_deg: float, relief: float) -> np.ndarray:
    """Height of the initial (unsettled) pile surface at (x, y)."""
    hc = crest * crest_profile(shape, y, drift.half_width, relief)
    ta = math.tan(math.radians(face_slope_deg))
    x_toe = drift.pile_start_x + (crest - hc) / ta
    h = np.minimum(hc, np.maximum(0.0, (np.asarray(x) - x_toe) * ta))
    return np.minimum(h, drift.roof_z(y) - 0.4)


def _lattice(solver, rng) -> np.ndarray:
    """Jittered particle lattice (spacing dx/ppc) filling the pile region of the drift."""
    sp = solver.p_spacing
    d = solver.drift
    xs = np.arange(d.pile_start_x + sp[0] / 2, d.length - 0.25 * sp[0], sp[0])
    ys = np.arange(-d.half_width + sp[1] / 2, d.half_width - 0.25 * sp[1], sp[1])
    zs = np.arange(sp[2] / 2, d.height, sp[2])
    g = np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), axis=-1).reshape(-1, 3)
    if solver.lattice == "checkerboard":
        ijk = np.stack(np.meshgrid(np.arange(len(xs)), np.arange(len(ys)), np.arange(len(zs)), indexing="ij"), axis=-1).reshape(-1, 3)
        g = g[ijk.sum(axis=1) % 2 == 0]
    g += (rng.random(g.shape) - 0.5) * 0.5 * sp  # +-1/4 spacing jitter
    return g


def generate_pile(solver, shape: str = "convex", cfg: PileConfig | None = None, seed: int | None = None,
                  density: float | None = None) -> dict:
    """Particles of an unsettled pile (positions and the geostatic initial stress) for
    ``solver``'s resolution. Returns dict(x, stress, density, crest)."""
    cfg = cfg or solver.cfg.pile
    if shape not in SHAPES:
        raise ValueError(f"unknown pile shape '{shape}' (choose from {SHAPES})")
    seed = cfg.seed if seed is None else int(seed)
    rho = solver.cfg.material.density if density is None else float(density)
    if not (rho > 0):
        raise ValueError(f"pile density must be > 0, got {rho}")
    rng = np.random.default_rng(seed)
    g = _lattice(solver, rng)
    pm = rho * solver.p_vol
    target_n = cfg.mass / pm
    lo, hi = 0.05, solver.drift.height
    for _ in range(40):  # bisection on the crest height for the mass
        mid = 0.5 * (lo + hi)
        n = np.count_nonzero(g[:, 2] < pile_height(shape, g[:, 0], g[:, 1], mid, solver.drift, cfg.face_slope_deg, cfg.lateral_relief))
        lo, hi = (mid, hi) if n < target_n else (lo, mid)
    crest = hi
    h = pile_height(shape, g[:, 0], g[:, 1], crest, solver.drift, cfg.face_slope_deg, cfg.lateral_relief)
    keep = (g[:, 2] < h) & solver.inside_domain(g)
    x = g[keep]
    if len(x) * pm < 0.9 * cfg.mass:
        raise ValueError(f"pile '{shape}' of {cfg.mass / 1e3:.0f} t does not fit the drift end "
                         f"({len(x) * pm / 1e3:.0f} t at most); lower pile.mass")
    # geostatic initial stress: sigma_zz = -rho g (h - z), sigma_h = K0 sigma_zz
    nu = solver.cfg.material.poisson_ratio
    k0 = nu / (1.0 - nu)
    szz = -rho * solver.gravity * np.maximum(h[keep] - x[:, 2], 0.0)
    stress = np.zeros((len(x), 3, 3))
    stress[:, 0, 0] = stress[:, 1, 1] = k0 * szz
    stress[:, 2, 2] = szz
    return {"x": x, "stress": stress, "density": rho, "crest": crest}


def settle(solver, cfg: PileConfig | None = None, envs=None, verbose: bool = False) -> dict:
    """Bring the piles of ``envs`` (default all) to rest: ``settle_time`` s with grid
    velocity damping, then ``rest_time`` s undamped; then every particle is put to sleep.
    (All environments are stepped; pass envs to choose which are put to sleep.)
    Returns dict(kinetic_energy per env, seconds of wall time)."""
    cfg = cfg or solver.cfg.pile
    envs = list(range(solver.E)) if envs is None else list(envs)
    t0 = time.time()
    solver.disable_tool()
    solver.wake_all()
    # from a clean history (the grid-speed record that sets the substeps, the zone-check phase, the soil
    # clock's lead), so that a pile settles the same whatever the solver ran before (environments that hold
    # other soil keep theirs: they share the substep)
    for e in range(solver.E):
        if e in envs or solver.particle_count(e) == 0:
            solver.reset_history(e)
    step = 0.05
    for phase, T, damp in (("damped", cfg.settle_time, cfg.settle_damping), ("rest", cfg.rest_time, 0.0)):
        n = int(round(T / step))
        for i in range(n):
            solver.step(step, damping=damp)
            if verbose and i % 10 == 0:
                print(f"settle {phase} t={i * step:.2f} KE={[round(solver.kinetic_energy(e), 1) for e in envs]}", flush=True)
    ke = {e: solver.kinetic_energy(e) for e in envs}
    for e in envs:
        solver.sleep_all(e)
    return {"kinetic_energy": ke, "wall_s": time.time() - t0}


def pile_state(solver, env: int) -> dict:
    """The full particle state of env (for save_pile)."""
    d = solver.export(env)
    return {k: d[k] for k in ("x", "v", "stress", "C", "J", "state")}


def save_pile(solver, env: int, path, shape: str, generation: int = 0, seed: int = 0, extra: dict | None = None) -> Path:
    """Save env's full particle state and metadata (npz)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = {"format": FORMAT_VERSION, "shape": shape, "generation": int(generation), "seed": int(seed),
            "density": float(solver.rho[env]), "dx": solver.dx, "ppc": list(solver.ppc), "lattice": solver.lattice,
            "p_vol": solver.p_vol, "mass": solver.total_mass(env), "n": solver.particle_count(env),
            "drift": asdict(solver.drift), "x_min": solver.x_min, "time": solver.time}
    if extra:
        meta.update(extra)
    st = pile_state(solver, env)
    tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp.npz")  # per process: parallel settlers do not collide
    np.savez_compressed(tmp, meta=json.dumps(meta), **{k: v.astype(np.float32 if k != "state" else np.int32) for k, v in st.items()})
    tmp.replace(path)
    return path


def load_pile(solver, env: int, path, density: float | None = None) -> dict:
    """Load a saved pile into env. The pile must match the solver's resolution (dx, ppc) and
    drift. ``density`` (default: the saved one) rescales the stress so that the pile stays
    at rest (the geostatic stress scales with the density). Returns the metadata."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"pile file not found: {path}")
    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(str(z["meta"]))
        arrs = {k: z[k] for k in ("x", "v", "stress", "C", "J", "state")}
    if meta.get("format") != FORMAT_VERSION:
        raise ValueError(f"{path}: pile format {meta.get('format')} != {FORMAT_VERSION}")
    if abs(meta["dx"] - solver.dx) > 1e-9 or list(meta["ppc"]) != list(solver.ppc) or meta.get("lattice", "full") != solver.lattice:
        raise ValueError(f"{path}: pile saved at dx={meta['dx']}, ppc={meta['ppc']}; solver has dx={solver.dx}, ppc={solver.ppc}")
    if meta["drift"] != asdict(solver.drift):
        raise ValueError(f"{path}: pile saved for another drift geometry")
    solver.set_material(env, density=meta["density"])
    state = arrs["state"].copy()
    if not solver.sleep_on:
        state[state == 2] = 0
    solver.set_particles(env, arrs["x"], arrs["v"], arrs["stress"], arrs["J"], arrs["C"], state)
    # the solver's grid-speed record and zone-check phase are not the pile's: without this a pile settled in
    # this solver (a cold cache) ran differently from the same pile loaded from the cache (lhd bench soil:
    # 21,764.5 against 21,786.6 kg in the bucket, 16 Dec)
    solver.reset_history(env)
    if density is not None:
        solver.set_material(env, density=density)
    meta["density_loaded"] = float(solver.rho[env])
    return meta


SOURCE_DIR = Path(__file__).resolve().parent


#: soil_mpm modules that cannot shape a settled pile (commands, benchmarks, validation
#: scenarios, docs): editing them keeps the cached piles; every other module, new ones included,
#: is hashed
NOT_PILE_SOURCES = frozenset({"__init__.py", "bench.py", "demo.py", "cli.py", "scenarios.py", "earthmoving.py", "pool.py",
                              "taichi_frontend.py", "launch.py"})


def _source_hash() -> str:
    h = hashlib.sha1()
    for p in sorted(SOURCE_DIR.rglob("*.py")):
        if "__pycache__" in p.parts or p.name in NOT_PILE_SOURCES:
            continue
        h.update(p.relative_to(SOURCE_DIR).as_posix().encode())
        h.update(b"\0")
        h.update(p.read_bytes())
        h.update(b"\0")
    return h.hexdigest()[:16]


#: taken when the package is imported, i.e. of the code this process runs: a file edited on disk while a
#: long run goes on must not make that run store piles settled by its old code under the new code's key
_SOURCE_HASH = _source_hash()


def solver_source_hash() -> str:
    """sha1 (16 hex) of every .py file under soil_mpm/ that can shape a settled pile (relative
    path and bytes; all but NOT_PILE_SOURCES) as imported by this process: any change to the
    solver's code gives new pile-cache keys (settling anew is cheap next to loading a pile
    settled by other code)."""
    return _SOURCE_HASH


def _taichi_arch() -> str:
    from . import runtime
    st = runtime._state
    return str(st["arch"]) if st else os.environ.get("LHD_TI_ARCH", "cpu")


def pile_cache_key(cfg, drift, shape: str, seed: int, extra: Mapping[str, Any] | None = None) -> str:
    """The one cache key of a settled pile (soil_mpm.piles.default_pile and lhd_taichi's world).

    Hashes the whole resolved soil configuration ``cfg`` (a SoilConfig: material, resolution,
    tool, sleep, domain incl. gravity, pile settings, and any section added later), the drift
    geometry, the shape and seed, the Taichi arch and loop schedule (`runtime.loop_schedule`), the pile file format
    and :func:`solver_source_hash`; ``extra`` (JSON-able) adds what a caller's own pile builder
    depends on. Left out: the preset's name (its content is in ``resolution``) and
    ``domain.max_particles`` (buffer capacity, it does not shape a pile).
    Returns 16 hex digits.
    """
    from . import runtime
    c = asdict(cfg)
    c.pop("preset", None)
    c.get("domain", {}).pop("max_particles", None)
    if "pile" in c:
        c["pile"]["shape"], c["pile"]["seed"] = str(shape), int(seed)
    blob = json.dumps({"cfg": c, "drift": asdict(drift), "shape": str(shape), "seed": int(seed),
                       "format": FORMAT_VERSION, "code": solver_source_hash(), "arch": _taichi_arch(),
                       "loops": runtime.loop_schedule(), "extra": extra or {}}, sort_keys=True, default=repr)
    return hashlib.sha1(blob.encode()).hexdigest()[:16]


def cache_key(solver, shape: str, seed: int, cfg: PileConfig | None = None) -> str:
    """:func:`pile_cache_key` of ``solver``'s configuration and drift, with ``cfg`` (default the
    solver's) as the pile settings."""
    c = solver.cfg if cfg is None else replace(solver.cfg, pile=cfg)
    return pile_cache_key(c, solver.drift, shape, seed)


def default_pile(solver, env: int = 0, shape: str | None = None, seed: int | None = None,
                 cache_dir: Path | None = None, verbose: bool = False) -> dict:
    """Load a settled default pile into env, generating and settling it (and caching it under
    .cache/piles, keyed by :func:`cache_key`: the whole config and the soil code) when absent. Returns the metadata."""
    cfg = solver.cfg.pile
    shape = shape or cfg.shape
    seed = cfg.seed if seed is None else int(seed)
    cache_dir = Path(cache_dir) if cache_dir is not None else CACHE_DIR
    path = cache_dir / f"{shape}_{cache_key(solver, shape, seed, cfg)}.npz"
    if path.exists():
        return load_pile(solver, env, path)
    p = generate_pile(solver, shape, cfg, seed)
    solver.set_material(env, density=p["density"])
    solver.set_particles(env, p["x"], stress=p["stress"])
    # settle only this env: empty the others temporarily is not needed, they are stepped too
    info = settle(solver, cfg, envs=[env], verbose=verbose)
    save_pile(solver, env, path, shape, 0, seed, {"settle_wall_s": info["wall_s"],
                                                   "settle_kinetic_energy": info["kinetic_energy"][env]})
    return load_pile(solver, env, path)
