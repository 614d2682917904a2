"""The active zone (soil_mpm/zone.py): exact mass through activation and merging, determinism,
an undisturbed region that goes through the zone keeps its surface, bad input. Small world of
tests/soil/conftest.py (dx = 0.2 m)."""
import numpy as np
import pytest

from soil_mpm.tools import make_bucket, make_plate
from soil_mpm.zone import ASLEEP


def _settled_bed(s, block, top=0.6):
    s.set_material(0, cohesion=0.0, friction_angle_deg=35.0)
    x = block(s, (1.4, -1.4, 0.0), (4.0, 1.4, top))
    s.set_particles(0, x)
    for _ in range(10):
        s.step(0.05, damping=4.0)
    s.sleep_all(0)
    assert s.active_count(0) == 0
    return x


def _dig(s, steps=40, speed=1.2):
    """A small bucket driven into the bed and lifted out: many particles are activated; the
    bucket is then removed (its load falls back) and the disturbed soil merges back."""
    b = make_bucket(width=1.2, depth=0.8, height=0.6, thickness=0.05)
    s.set_tool_geometry(b)
    s.set_tool_state([0.9, 0.0, 0.06], [0, 0, 0, 1], [speed, 0, 0], env=0)
    act, f = [], []
    for _ in range(steps):
        f.append(s.step(1.0 / 64).force[0].copy())
        act.append(s.active_count(0))
    s.set_tool_state(s.tool_pose(0)[0], [0, 0, 0, 1], [0, 0, 1.0], env=0)
    for _ in range(steps // 2):
        f.append(s.step(1.0 / 64).force[0].copy())
        act.append(s.active_count(0))
    s.disable_tool(0)
    for _ in range(40):  # the disturbed soil comes to rest and merges back
        s.step(1.0 / 32)
        act.append(s.active_count(0))
    return np.array(act), np.array(f)


def small_dig_state(steps: int = 24) -> tuple:
    """A fresh one-env solver (dx 0.2 m) with the settled bed, dug through the zone for `steps` steps: (active
    counts, forces, the particles' export). The same run for tests/soil/test_threads.py (one and two threads)
    and docs/data/soil_probe/state_hash.py (bit checks of solver changes)."""
    from conftest import _block, small_drift
    from soil_mpm.config import load_soil_config
    from soil_mpm.solver import MPMSolver
    cfg = load_soil_config(overrides={"resolution": {"dx": 0.2, "ppc": [2, 2, 2]}, "domain": {"x_min": 0.4},
                                      "pile": {"mass": 6000.0, "settle_time": 1.0, "rest_time": 0.3}})
    s = MPMSolver(n_envs=1, max_particles=8000, cfg=cfg, drift=small_drift())
    _settled_bed(s, _block)
    act, f = _dig(s, steps=steps)
    return act, f, s.export(0)


def test_mass_is_exact_through_activation_and_merging(fresh, block):
    """Over a dig that activates terrain and merges it back: the particle count never changes,
    the terrain's fixed-point grid equals (to the bit) the grid rebuilt from scratch from the
    particles that are terrain at the end, and the grid carries the particles' mass."""
    s = fresh
    x = _settled_bed(s, block)
    n0, m0 = len(x), s.total_mass(0)
    act, _ = _dig(s)
    assert act.max() > 200, "the dig activated almost nothing: the test shows nothing"
    assert act[-1] < 0.5 * act.max(), "the disturbed soil did not merge back into the terrain"
    assert s.particle_count(0) == n0 and s.total_mass(0) == m0
    sm_inc, sf_inc = s.sm.to_numpy()[0].copy(), s.sf.to_numpy()[0].copy()
    s.k_terrain_rebuild(0)
    assert np.array_equal(s.sm.to_numpy()[0], sm_inc), "terrain mass drifted from its particles"
    assert np.array_equal(s.sf.to_numpy()[0], sf_inc), "terrain stress force drifted from its particles"
    assert int((s.export(0)["state"] == ASLEEP).sum()) > 0
    assert s.grid_mass(0) == pytest.approx(m0, rel=1e-5)


def test_a_dig_through_the_zone_is_bit_for_bit_repeatable(fresh, block):
    s = fresh
    runs = []
    for _ in range(2):
        s.reset()
        for e in range(s.E):
            s.set_material(e)
        _settled_bed(s, block)
        act, f = _dig(s, steps=24)
        d = s.export(0)
        runs.append((act, f, d["x"], d["stress"], d["state"]))
    for a, b in zip(*runs):
        assert np.array_equal(a, b)


def test_undisturbed_soil_through_the_zone_keeps_its_surface(fresh, block):
    """A plate sweeps across the drift above the bed without touching it (its zone reaches
    0.3 m into the soil, away from the bed's free face): the soil it activates stays put and
    merges back; the surface moves less than one particle spacing."""
    s = fresh
    x0 = _settled_bed(s, block)
    h0, xc, _ = s.heightmap(0, res=0.2)
    s.set_tool_geometry(make_plate([0, 0, 0], [0.3, 0.3, 0.05]))
    s.set_tool_state([3.25, -1.2, 0.95], [0, 0, 0, 1], [0.0, 1.0, 0], env=0)
    act = []
    for _ in range(154):
        s.step(1.0 / 64)
        act.append(s.active_count(0))
    s.disable_tool(0)
    for _ in range(40):
        s.step(1.0 / 32)
        act.append(s.active_count(0))
    assert max(act) > 100, "the zone never reached the soil: the test shows nothing"
    assert act[-1] < 0.2 * max(act), "the activated soil did not merge back"
    h1, _, _ = s.heightmap(0, res=0.2)
    sp = float(s.p_spacing[2])
    zone_x = xc >= 2.3  # the columns the zone swept (x in [2.31, 4.19])
    dh = np.abs(h1 - h0)[zone_x].max()
    assert dh < sp, f"surface moved {dh:.3f} m (spacing {sp} m)"
    assert s.particle_count(0) == len(x0)


def test_zone_smaller_than_a_cell_and_tool_outside_the_grid_are_named(fresh):
    from soil_mpm.config import load_soil_config
    from soil_mpm.solver import MPMSolver
    from tests.soil.conftest import small_drift
    cfg = load_soil_config(overrides={"resolution": {"dx": 0.2}, "domain": {"x_min": 0.4},
                                      "sleep": {"zone_margin": 0.1}})
    with pytest.raises(ValueError, match="zone_margin"):
        MPMSolver(n_envs=1, max_particles=10, cfg=cfg, drift=small_drift())
    s = fresh
    s.set_tool_geometry(make_plate([0, 0, 0], [0.3, 0.3, 0.05]))
    with pytest.raises(ValueError, match="outside the soil grid"):
        s.set_tool_state([40.0, 0.0, 0.5], [0, 0, 0, 1], env=0)


def test_the_activation_scan_skips_no_terrain_in_the_zone(fresh, block):
    """The activation scan tests only the blocks of particles whose bounding box meets the zone's world box:
    through a dig with a tilted bucket (its zone is not axis-aligned), every terrain particle stays inside its
    block's box, the zone's world box holds the zone, and after every step no terrain is left well inside the zone
    (the scan missed nothing)."""
    from scipy.spatial.transform import Rotation
    from soil_mpm.zone import BLOCK
    s = fresh
    _settled_bed(s, block)
    s.set_tool_geometry(make_bucket(width=1.2, depth=0.8, height=0.6, thickness=0.05))
    q = Rotation.from_euler("yz", [25.0, 20.0], degrees=True).as_quat()
    s.set_tool_state([1.8, 0.0, 0.3], q, [1.2, 0.0, 0.0], env=0)  # placed in the bed
    inside_seen, checks, last_zlo = 0, 0, s.zlo.to_numpy()[0]
    for _ in range(30):
        s.step(1.0 / 128)
        d = s.export(0)
        x, st = d["x"], d["state"]
        terrain = st == ASLEEP
        b = np.arange(len(x)) // BLOCK
        lo, hi = s.blo.to_numpy()[0][b], s.bhi.to_numpy()[0][b]
        assert np.all((x[terrain] >= lo[terrain]) & (x[terrain] <= hi[terrain])), "terrain outside its block's box"
        zlo, zhi = s.zlo.to_numpy()[0], s.zhi.to_numpy()[0]  # the zone's world box of the last check substep
        if np.array_equal(zlo, last_zlo):
            continue  # no check substep in this step (they come every few substeps): nothing was activated
        last_zlo, checks = zlo, checks + 1
        R, t = s.tR.to_numpy()[0].astype(float), s.tpos.to_numpy()[0].astype(float)
        llo, lhi = s.t_llo.to_numpy()[0] - s.zone_margin, s.t_lhi.to_numpy()[0] + s.zone_margin
        ql = (x - t) @ R  # R^T (x - t), row-wise
        deep = np.all((ql > llo + 0.05) & (ql < lhi - 0.05), axis=1)  # 5 cm inside: the tool moves in a step
        inside_seen += int(deep.sum())
        assert not np.any(deep & terrain), f"step {_}: {int((deep & terrain).sum())} terrain particles in the zone"
        corners = llo + (lhi - llo) * np.array(np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij")).reshape(3, -1).T
        world = corners @ R.T + t  # the zone's eight corners: its world box holds them all (up to a step's travel)
        slack = 1.2 / 128 + 0.005
        assert np.all(world >= zlo - slack) and np.all(world <= zhi + slack), \
            f"step {_}: the zone's world box {zlo}..{zhi} misses a corner of {world.min(0)}..{world.max(0)}"
    assert checks >= 5, f"only {checks} steps held a check substep"
    assert inside_seen > 1000, "the zone held almost no soil: the test shows nothing"


def _part_of_a_dig(s, block):
    """The settled bed with a small bucket driven into it for 16 steps (terrain and active particles); its export."""
    _settled_bed(s, block)
    s.set_tool_geometry(make_bucket(width=1.2, depth=0.8, height=0.6, thickness=0.05))
    s.set_tool_state([0.9, 0.0, 0.06], [0, 0, 0, 1], [1.2, 0, 0], env=0)
    for _ in range(16):
        s.step(1.0 / 64)
    return s.export(0)


def test_column_tops_on_the_device_equal_numpy_over_terrain_and_active_soil(fresh, block):
    """MPMSolver.column_tops (the coupled world's per-step heightmap and hull count): after part of a dig, with
    terrain and active particles, the count inside a rotated box region and the column tops of the particles outside
    it equal the numpy computation on the exported positions, to the bit; a region that holds nothing and no region
    give the plain column tops; bad grids are refused."""
    from soil_mpm.measure import hull_halfspaces
    from lhd_common.geometry import quat_to_matrix
    s = fresh
    d = _part_of_a_dig(s, block)
    x = d["x"]
    assert 0 < int((d["state"] == ASLEEP).sum()) < len(x)  # both terrain and active particles
    half = np.array([0.5, 0.35, 0.3])
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
    eqs = hull_halfspaces(corners)
    q = np.array([0.0, np.sin(0.2), 0.0, np.cos(0.2)])  # 23 deg about y
    R = quat_to_matrix(q)
    origin = np.array([1.6, 0.05, 0.3])
    world = origin + corners @ R.T
    region = (origin, R, eqs, world.min(axis=0) - 1e-6, world.max(axis=0) + 1e-6)
    x0, y0, dxc, nx, ny, top = 0.3, -0.7, 0.32, 12, 5, 0.05
    h, k = s.column_tops(0, x0, y0, dxc, nx, ny, top=top, region=region)
    inside = np.all(((x - origin) @ R) @ eqs[:, :3].T + eqs[:, 3] <= 1e-9, axis=1)
    assert 20 < k == int(inside.sum()) < len(x)
    ix = np.clip(((x[:, 0] - x0) / dxc).astype(int), 0, nx - 1)
    iy = np.clip(((x[:, 1] - y0) / dxc).astype(int), 0, ny - 1)
    ref = np.zeros(nx * ny)
    np.maximum.at(ref, (ix * ny + iy)[~inside], x[~inside, 2] + top)
    assert np.array_equal(h, ref)
    full = np.zeros(nx * ny)
    np.maximum.at(full, ix * ny + iy, x[:, 2] + top)
    h0, k0 = s.column_tops(0, x0, y0, dxc, nx, ny, top=top)
    assert k0 == 0 and np.array_equal(h0, full) and not np.array_equal(h, full)
    far = (origin + 50.0, R, eqs, world.min(axis=0) + 50.0, world.max(axis=0) + 50.0)
    assert np.array_equal(s.column_tops(0, x0, y0, dxc, nx, ny, top=top, region=far)[0], full)
    with pytest.raises(ValueError, match="column_tops"):
        s.column_tops(0, x0, y0, 0.0, nx, ny)
    with pytest.raises(ValueError, match="NaN"):
        s.column_tops(0, np.nan, y0, dxc, nx, ny)


def _full_path_remove(s, e, mask, x):
    """remove_particles' reference: the kept particles' arrays back through set_particles (the path before 24 Dec)."""
    d = s.export(e)
    keep = ~mask
    rm = s.removed_mass.copy()
    s.set_particles(e, x[keep], d["v"][keep], d["stress"][keep], d["J"][keep], d["C"][keep], d["state"][keep])
    rm[e] += float(mask.sum()) * s.particle_mass(e)
    s.removed_mass = rm


STATE_FIELDS = ("x", "v", "C", "sig", "J", "state", "calm", "n_part", "alist", "n_act", "changed", "full_check",
                "blo", "bhi", "sm", "sf")


@pytest.mark.parametrize("move_terrain", [False, True])
def test_removal_in_place_leaves_the_state_set_particles_leaves(fresh, block, move_terrain):
    """`remove_particles` in place (the removed terrain's integers taken back from the static grid, the kept rows
    moved down) against the kept particles put back through `set_particles` (a full rebuild of the static grid): the
    same state to the bit, active and terrain particles removed, an active particle moved by `x`; and again 20 steps
    later. Moving a terrain particle takes the full path (the same state either way)."""
    s = fresh
    d = _part_of_a_dig(s, block)
    st, x = d["state"], d["x"]
    box = (x[:, 0] > 1.5) & (x[:, 0] < 2.2) & (x[:, 1] > -0.4) & (x[:, 1] < 0.4)
    mask = box & (x[:, 2] > 0.25)
    assert (mask & (st == 0)).sum() > 20 and (mask & (st == ASLEEP)).sum() > 20, "the cut takes no active or terrain"
    x_new = x.copy()
    mover = np.flatnonzero(~mask & (st == (ASLEEP if move_terrain else 0)))[0]
    x_new[mover, 2] += 0.01
    snap = s.env_snapshot(0)
    clock = {k: s.__dict__[k] for k in ("_lead", "_substep_count", "_stamp", "time")}  # the solver's own, shared
    results = []
    for fn in (lambda: s.remove_particles(0, mask, x=x_new), lambda: _full_path_remove(s, 0, mask, x_new)):
        s.restore_env(0, snap)
        s.__dict__.update(clock)
        fn()
        after = {k: getattr(s, k).to_numpy()[0].copy() for k in STATE_FIELDS}
        for _ in range(20):
            s.step(1.0 / 64)
        later = s.export(0)
        results.append((after, later, float(s.removed_mass[0])))
    (a1, l1, r1), (a2, l2, r2) = results
    for k in STATE_FIELDS:
        assert np.array_equal(a1[k], a2[k]), f"'{k}' differs right after the removal"
    for k in ("x", "stress", "state", "J"):
        assert np.array_equal(l1[k], l2[k]), f"'{k}' differs 20 steps later"
    assert r1 == r2 > 0
