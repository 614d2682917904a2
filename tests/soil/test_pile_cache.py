"""The one settled-pile cache key (soil_mpm.piles.pile_cache_key, used by soil_mpm.piles.default_pile
and by lhd_taichi.world for its own test pile): every setting that shapes a pile and the soil
code change it. Pure Python: no solver is built."""
import dataclasses
import shutil
from dataclasses import asdict, replace
from types import SimpleNamespace

import numpy as np
import pytest

from lhd_common.drift import DriftGeometry
from soil_mpm import piles
from soil_mpm.config import load_soil_config

# settings that do not shape a pile: left out of the key on purpose (pile_cache_key's docstring)
NOT_IN_KEY = {("domain", "max_particles")}
OTHER_STRING = {("material", "model"): "drucker_prager", ("resolution", "lattice"): "checkerboard",
                ("pile", "shape"): "concave", ("resolution", "substep_schedule"): "uniform"}


def _changed(section, key, v):
    """Another valid value of one setting."""
    if (section, key) in OTHER_STRING:
        return OTHER_STRING[(section, key)]
    if isinstance(v, bool):
        return not v
    if isinstance(v, int):
        return v + 1 if key != "max_parts" else v - 1
    if isinstance(v, float):
        return v + 0.5 if v == 0.0 else v * 1.1
    if isinstance(v, list):
        return [int(n) % 4 + 1 for n in v[:2]] + [int(v[2])]
    raise AssertionError(f"no variation for {section}.{key} = {v!r}: extend the test")


def _settings(cfg):
    for section, d in asdict(cfg).items():
        if isinstance(d, dict):
            for key, v in d.items():
                yield section, key, v


def _key(cfg, drift=None, shape="convex", seed=0, extra=None):
    return piles.pile_cache_key(cfg, drift or DriftGeometry(), shape, seed, extra)


def test_every_soil_setting_changes_the_key():
    base_cfg = load_soil_config()
    base = _key(base_cfg)
    assert base == _key(load_soil_config()), "the key is not deterministic"
    keys = {}
    for section, key, v in _settings(base_cfg):
        if (section, key) in NOT_IN_KEY or (section, key) in (("pile", "shape"), ("pile", "seed")):
            continue
        cfg = load_soil_config(overrides={section: {key: _changed(section, key, v)}})  # validated
        keys[f"{section}.{key}"] = _key(cfg)
    assert "material.dilatancy_angle_deg" in keys and "material.tension_cutoff" in keys
    assert {"resolution.cfl", "resolution.max_dt", "domain.gravity", "sleep.v_sleep", "tool.friction"} <= set(keys)
    same = [name for name, k in keys.items() if k == base]
    assert not same, f"changing {same} leaves the pile cache key unchanged"
    assert len(set(keys.values())) == len(keys)
    # what is left out on purpose
    assert _key(load_soil_config(overrides={"domain": {"max_particles": 1234}})) == base


def test_shape_seed_drift_extra_and_resolution_preset_change_the_key():
    cfg = load_soil_config()
    base = _key(cfg)
    assert _key(cfg, shape="concave") != base
    assert _key(cfg, seed=1) != base
    assert _key(cfg, drift=DriftGeometry(wall_friction=0.5)) != base
    assert _key(cfg, extra={"toe_x": 26.0}) != base
    assert _key(load_soil_config(preset="train_fast")) != base
    # the preset's name alone is not part of the key, its content is
    assert _key(replace(cfg, preset="renamed")) == base


def test_the_loop_schedule_changes_the_key(monkeypatch):
    """Serial and parallel loops round differently (soil_mpm.runtime._serial_loops): their piles are kept apart,
    whether the runtime is initialised or the schedule is read from the environment before it is."""
    from soil_mpm import runtime
    cfg = load_soil_config()
    monkeypatch.setattr(runtime, "_state", None)
    monkeypatch.setenv("LHD_TI_THREADS", "1")
    monkeypatch.setenv("LHD_TI_SERIAL_LOOPS", "1")
    serial = _key(cfg)
    monkeypatch.setenv("LHD_TI_SERIAL_LOOPS", "0")
    parallel = _key(cfg)
    assert serial != parallel
    monkeypatch.setenv("LHD_TI_SERIAL_LOOPS", "1")
    monkeypatch.setenv("LHD_TI_THREADS", "2")  # serial loops apply to one-thread processes only
    assert _key(cfg) == parallel
    monkeypatch.setattr(runtime, "_state", {"arch": "cpu", "serial_loops": True})
    assert _key(cfg) == serial


def test_a_change_to_any_soil_source_file_changes_the_key(tmp_path, monkeypatch):
    src = tmp_path / "soil_mpm"
    shutil.copytree(piles.SOURCE_DIR, src, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(piles, "SOURCE_DIR", src)

    def new_process():  # the hash a process importing the sources on disk now takes
        monkeypatch.setattr(piles, "_SOURCE_HASH", piles._source_hash())

    new_process()
    cfg = load_soil_config()
    k0 = _key(cfg)
    h0 = piles.solver_source_hash()
    names = sorted(p.name for p in src.glob("*.py"))
    assert "solver.py" in names and "piles.py" in names
    for name in ("solver.py", "config.py", "runtime.py"):
        f = src / name
        text = f.read_text()
        f.write_text(text + "\n# a change\n")
        assert piles.solver_source_hash() == h0, "a running process keeps the key of the code it imported"
        new_process()
        assert piles.solver_source_hash() != h0, name
        assert _key(cfg) != k0, f"editing soil_mpm/{name} leaves the pile cache key unchanged"
        f.write_text(text)
        new_process()
        assert _key(cfg) == k0
    (src / "active_zone.py").write_text("X = 1\n")  # a new module counts too
    new_process()
    assert _key(cfg) != k0
    (src / "active_zone.py").unlink()
    (src / "taichi_frontend.py").write_text("# compile-time only: cannot shape a pile\n")
    new_process()
    assert _key(cfg) == k0


def test_solver_cache_key_is_the_shared_key():
    cfg = load_soil_config(overrides={"material": {"dilatancy_angle_deg": 5.0}})
    drift = DriftGeometry()
    solver = SimpleNamespace(cfg=cfg, drift=drift)
    assert piles.cache_key(solver, "convex", 0) == _key(cfg, drift)
    other_pile = dataclasses.replace(cfg.pile, mass=1e5)
    assert piles.cache_key(solver, "convex", 0, other_pile) == _key(replace(cfg, pile=other_pile), drift)


def test_world_pile_key_uses_the_shared_key():
    """lhd_taichi's own test pile (toe_x > 0): the same key plus its toe and builder source."""
    from lhd_taichi.config import load_env_config
    from lhd_taichi.world import CoupledWorld

    def key(soil_over=None, toe=26.0):
        env_cfg = load_env_config("env_test", {"pile": {"toe_x": toe}})
        cfg = load_soil_config(preset=env_cfg.preset, overrides=soil_over)
        w = SimpleNamespace(cfg=env_cfg, soil=SimpleNamespace(cfg=cfg), soil_cfg=cfg, _pile_cfg=cfg.pile,
                            drift=DriftGeometry())
        w._toe_x = lambda: float(toe)
        return CoupledWorld._pile_key(w, "convex")

    base = key()
    assert base.startswith(f"{load_env_config('env_test').preset}_convex_") and key() == base
    for over in ({"material": {"dilatancy_angle_deg": 5.0}}, {"material": {"tension_cutoff": 1e3}},
                 {"resolution": {"cfl": 0.3}}, {"resolution": {"max_dt": 4e-3}}, {"sleep": {"enabled": False}},
                 {"tool": {"margin_cells": 1.0}}, {"domain": {"gravity": 9.8}}, {"pile": {"rest_time": 0.5}}):
        assert key(over) != base, over
    assert key(toe=25.0) != base


def test_a_loaded_pile_runs_the_same_whatever_the_solver_did_before(fresh, tmp_path):
    """The same cached pile, loaded into the shared solver right after settling it (a cold cache) and again
    after a dig into it, gives the same dig to the bit: a load forgets the solver's history (the grid-speed
    record that sets the next step's substeps, the zone-check phase)."""
    from soil_mpm.tools import make_bucket
    s = fresh
    s.set_tool_geometry(make_bucket(width=1.2, depth=0.8, height=0.6, thickness=0.05))

    def dig():
        _, xe = s.pile_edge(0)
        s.set_tool_state([float(np.nanmin(xe)) - 0.3, 0.0, 0.06], [0, 0, 0, 1], [1.6, 0, 0], env=0)
        out = [s.step(1.0 / 64).force[0].copy() for _ in range(24)]
        s.disable_tool(0)
        return np.array(out), s.export(0)["x"]

    piles.default_pile(s, 0, "convex", seed=3, cache_dir=tmp_path)  # settled here, then loaded
    f1, x1 = dig()
    assert np.abs(f1[:, 0]).max() > 1e3, "the bucket met no soil: the test shows nothing"
    piles.default_pile(s, 0, "convex", seed=3, cache_dir=tmp_path)  # from the cache, after that dig
    f2, x2 = dig()
    assert np.array_equal(f1, f2) and np.array_equal(x1, x2)


def test_a_pile_settles_the_same_whatever_the_solver_did_before(fresh, tmp_path):
    """Settling starts from a clean history (grid-speed record, zone-check phase, soil clock lead): the same pile
    settled in a solver that just dug another pile equals the one settled first thing. Until 18 Dec it did not
    (the evaluation's concave pile, settled after a convex sequence in one process, differed by up to 1.1 mm and
    6.6 kPa from the one settled in a fresh process), so the four initial piles of an evaluation depended on
    which process had settled them first."""
    from soil_mpm.tools import make_bucket
    s = fresh
    piles.default_pile(s, 0, "convex", seed=5, cache_dir=tmp_path / "a")  # settled first thing
    piles.default_pile(s, 0, "concave", seed=5, cache_dir=tmp_path / "a")
    s.set_tool_geometry(make_bucket(width=1.2, depth=0.8, height=0.6, thickness=0.05))
    _, xe = s.pile_edge(0)
    s.set_tool_state([float(np.nanmin(xe)) - 0.3, 0.0, 0.06], [0, 0, 0, 1], [1.6, 0, 0], env=0)
    for _ in range(13):  # a dig into the concave pile: the solver's history moves on
        s.step(1.0 / 64)
    s.disable_tool(0)
    piles.default_pile(s, 0, "convex", seed=5, cache_dir=tmp_path / "b")  # settled after the dig
    a, b = (np.load(next((tmp_path / d).glob("convex_*.npz"))) for d in ("a", "b"))
    for k in ("x", "stress", "J", "state"):
        assert np.array_equal(a[k], b[k]), k
