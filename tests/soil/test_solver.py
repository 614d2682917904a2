"""soil_mpm solver checks (issue 2, section 4): mass conservation, rest, tool weight,
clear errors, determinism, measurements, pile save/load. Small domain (dx = 0.2 m)."""
import math

import numpy as np
import pytest

from soil_mpm.measure import heightmap, inside_hull, pile_edge
from soil_mpm.solver import SoilSimulationError
from soil_mpm.tools import make_bucket, make_plate, hull_world


G = 9.81


def test_mass_conservation_and_grid_transfer(fresh, block):
    """Particles keep their count and mass exactly through a violent collapse, and the grid
    carries exactly the particles' mass (active particles plus the sleepers' static grid)."""
    s = fresh
    x = block(s, (2.6, -0.8, 0.0), (3.6, 0.8, 1.4), np.random.default_rng(1))
    s.set_material(0, cohesion=0.0, friction_angle_deg=30.0)
    s.set_particles(0, x)
    m0, n0 = s.total_mass(0), s.particle_count(0)
    for _ in range(10):
        s.step(0.05)
    assert s.particle_count(0) == n0
    assert s.total_mass(0) == m0
    assert math.isclose(float(s.export(0)["mass"].sum()), m0, rel_tol=1e-12)
    # the grid carries the particles' mass: a P2G of the active particles plus the terrain's
    # static grid, with half the particles merged into the terrain (f32 B-spline weights)
    assert s.grid_mass(0) == pytest.approx(m0, rel=1e-5)
    s.sleep_all(0)
    x = s.export(0)
    st = x["state"].copy()
    st[: n0 // 2] = 0
    s.set_particles(0, x["x"], x["v"], x["stress"], x["J"], x["C"], st)
    assert s.active_count(0) == n0 // 2
    assert s.grid_mass(0) == pytest.approx(m0, rel=1e-5)


def _heap(s, block, rng):
    # a low heap whose flanks (about 21 deg) are below the friction angle (30 deg)
    x = block(s, (1.0, -1.4, 0.0), (4.0, 1.4, 0.6), rng)
    top = 0.6 - 0.6 * np.abs(x[:, 0] - 2.6) / 1.6
    return x[x[:, 2] < top]


def test_settled_cohesionless_pile_is_at_rest(fresh, block):
    """Cohesionless heap, sleeping OFF (pure physics): after settling, over 3 s undamped the
    kinetic energy stays near zero and the surface creeps less than 1 cm."""
    s = fresh
    s.set_sleeping(False)
    s.set_material(0, cohesion=0.0, friction_angle_deg=30.0)
    x = _heap(s, block, np.random.default_rng(2))
    s.set_particles(0, x)
    for _ in range(30):
        s.step(0.05, damping=4.0)
    for _ in range(6):
        s.step(0.05)
    h0, _, _ = s.heightmap(0, (1.0, 4.0), (-1.4, 1.4), 0.2)
    ke_per_kg = []
    for _ in range(20):
        s.step(0.15)
        ke_per_kg.append(s.kinetic_energy(0) / s.total_mass(0))
    h1, _, _ = s.heightmap(0, (1.0, 4.0), (-1.4, 1.4), 0.2)
    v_rms = math.sqrt(2 * max(ke_per_kg))
    creep = np.abs(h1 - h0)[(h0 > 0.1) | (h1 > 0.1)].max()
    print(f"rest: max rms speed {v_rms * 1000:.2f} mm/s, max surface change {creep * 1000:.1f} mm over 3 s")
    assert v_rms < 0.01, f"rms speed {v_rms:.4f} m/s after settling"
    assert creep < 0.01, f"surface moved {creep:.4f} m over 3 s"


def test_tool_resting_under_a_bed_carries_its_weight(fresh, block):
    """A horizontal plate (the tool, held still) under a cohesive bed: the reaction on the
    tool equals the bed's weight within 3 %, horizontal force and torque about the bed's
    centre near zero. Sleeping ON (the sleepers' static grid must transmit the load)."""
    s = fresh
    plate = make_plate((0.0, 0.0, 0.0), (1.1, 1.3, 0.05))
    s.set_tool_geometry(plate)
    s.set_tool_state([2.2, 0.0, 0.5], [0, 0, 0, 1], [0, 0, 0], [0, 0, 0], env=0)
    s.set_material(0, cohesion=20e3, friction_angle_deg=40.0)
    x = block(s, (1.5, -0.8, 0.62), (2.9, 0.8, 1.02))
    s.set_particles(0, x)
    W = s.total_mass(0) * G
    for _ in range(16):
        r = s.step(0.05, damping=4.0)
    fz, fx, ty = [], [], []
    for _ in range(12):
        r = s.step(0.05)
        fz.append(r.force[0, 2])
        fx.append(np.abs(r.force[0, :2]).max())
        ty.append(r.torque[0])
    fz, tq = float(np.mean(fz)), np.mean(ty, axis=0)
    print(f"tool weight: Fz = {fz:.0f} N, bed weight {W:.0f} N, ratio {-fz / W:.4f}; torque {tq.round(0)}")
    assert -fz == pytest.approx(W, rel=0.03)
    assert max(fx) < 0.02 * W
    # bed centred at x = 2.2 over the tool origin: torque about the tool origin is small
    assert np.abs(tq[:2]).max() < 0.05 * W * 0.7


def test_bucket_pushed_into_bed_meets_resistance_and_wakes_soil(fresh, block):
    s = fresh
    s.set_material(0, cohesion=0.0, friction_angle_deg=35.0)
    x = block(s, (2.0, -1.4, 0.0), (4.0, 1.4, 0.6))
    s.set_particles(0, x)
    for _ in range(10):
        s.step(0.05, damping=4.0)
    s.sleep_all(0)
    assert s.active_count(0) == 0
    b = make_bucket(width=1.2, depth=0.8, height=0.6, thickness=0.05)
    s.set_tool_geometry(b)
    s.set_tool_state([1.2, 0.0, 0.06], [0, 0, 0, 1], [1.6, 0, 0], env=0)
    lead0 = s.clock_lead
    fx = []
    for _ in range(40):
        fx.append(s.step(0.02).force[0, 0])
    assert s.active_count(0) > 0
    # resistance over the last 0.2 s: at most the earthmoving equation's for a blade of the bucket's
    # width through the whole bed above its floor (0.54 m; phi 35, tool friction 0.5), and in the
    # band around the measured 16.5 kN (active-zone solver 4cf9296: 0.6x .. 1.6x)
    from soil_mpm.earthmoving import fee
    f_fee = fee(1.2, 0.54, 90.0, 35.0, float(s.rho[0]), tool_friction_deg=math.degrees(math.atan(0.5))).horizontal_force_n
    f = -float(np.mean(fx[-10:]))
    print(f"bucket push: {f / 1e3:.1f} kN resisting (FEE bound {f_fee / 1e3:.1f} kN)")
    assert 9.9e3 < f < 26.4e3 and f < f_fee, f"soil resistance {f:.0f} N (FEE {f_fee:.0f} N)"
    pos, q = s.tool_pose(0)
    # the tool advanced with the soil's clock (within half a substep of the 0.8 s stepped)
    assert abs(s.clock_lead) <= 0.5 * s.stable_dt() + 1e-9
    assert pos[0] == pytest.approx(1.2 + 1.6 * (0.8 + s.clock_lead - lead0), abs=1e-4)
    m_in = s.mass_in_hull(0, hull_world(b, pos, q))
    # measured 718 kg; at most the bucket's inner volume (1.1 x 0.8 x 0.6 m) of soil
    assert 400.0 < m_in < float(s.rho[0]) * 1.1 * 0.8 * 0.6, m_in
    assert s.total_mass(0) == len(x) * s.particle_mass(0)
    # emptying the bucket explicitly
    removed = s.remove_in_hull(0, hull_world(b, pos, q))
    assert removed == pytest.approx(m_in)
    assert s.total_mass(0) + s.removed_mass[0] == pytest.approx(len(x) * s.particle_mass(0))


def test_nan_raises_clear_error_naming_env(fresh, block):
    s = fresh
    x = block(s, (2.5, -0.5, 0.0), (3.1, 0.5, 0.4))
    s.set_particles(0, x)
    s.set_particles(1, x)
    v = np.zeros_like(x)
    s.set_particles(1, x, v)
    vv = s.v.to_numpy()
    vv[1, 7] = [np.nan, 0, 0]
    s.v.from_numpy(vv)
    with pytest.raises(SoilSimulationError) as ei:
        s.step(0.02)
    msg = str(ei.value)
    assert ei.value.env == 1 and ei.value.kind == "nan"
    assert "environment 1" in msg and "NaN" in msg and "environment 0" not in msg


def test_escape_raises_clear_error_naming_env(fresh, block):
    s = fresh
    x = block(s, (2.5, -0.5, 0.0), (3.1, 0.5, 0.4))
    s.set_particles(0, x)
    v = np.zeros_like(x)
    v[3] = [-200.0, 0.0, 0.0]  # thrown out of the open end of the domain (x < x_min)
    s.set_particles(0, x, v)
    s.set_particles(1, x)
    with pytest.raises(SoilSimulationError) as ei:
        for _ in range(5):
            s.step(0.02)
    assert ei.value.env == 0 and ei.value.kind == "escape"
    assert "environment 0" in str(ei.value) and "left the soil domain" in str(ei.value)
    assert s.particle_count(0) == len(x), "no particle is dropped"


def test_bad_input_is_rejected(fresh):
    s = fresh
    with pytest.raises(ValueError, match="outside the soil domain"):
        s.set_particles(0, np.array([[2.0, 0.0, -0.5]]))
    with pytest.raises(ValueError, match="NaN"):
        s.set_particles(0, np.array([[2.0, np.nan, 0.5]]))
    with pytest.raises(ValueError, match="duration"):
        s.step(-1.0)
    with pytest.raises(IndexError):
        s.export(5)
    with pytest.raises(ValueError, match="friction_angle_deg"):
        s.set_material(0, friction_angle_deg=95.0)
    from lhd_common.config import ConfigError
    from soil_mpm.config import load_soil_config
    with pytest.raises(ConfigError, match="youngs_modulus"):
        load_soil_config(overrides={"material": {"youngs_modulus": -1.0}})
    with pytest.raises(ConfigError, match="preset"):
        load_soil_config(preset="nope")


def test_same_setup_same_result(fresh, block):
    s = fresh
    rng = np.random.default_rng(5)
    x = block(s, (2.4, -0.8, 0.0), (3.6, 0.8, 1.2), rng)
    s.set_material(0, cohesion=0.0, friction_angle_deg=30.0)
    s.set_material(1, cohesion=0.0, friction_angle_deg=30.0)
    outs = []
    for _ in range(2):
        s.reset()
        s.set_particles(0, x)
        s.set_particles(1, x)
        for _ in range(5):
            s.step(0.04)
        outs.append(s.export(0)["x"])
        assert np.array_equal(s.export(1)["x"], outs[-1]), "two envs with the same input differ"
    assert np.array_equal(outs[0], outs[1])


def test_measurements_on_a_known_particle_set():
    rng = np.random.default_rng(0)
    x = rng.uniform([0, -1, 0], [2, 1, 1], size=(20000, 3))
    box = np.array([[a, b, c] for a in (0.5, 1.5) for b in (-0.5, 0.5) for c in (0.0, 0.5)])
    m = inside_hull(x, box)
    expect = (x[:, 0] >= 0.5) & (x[:, 0] <= 1.5) & (np.abs(x[:, 1]) <= 0.5) & (x[:, 2] <= 0.5)
    assert np.array_equal(m, expect)
    # a tetrahedron: volume fraction 1/6 of its bounding unit cube
    u = rng.uniform(0, 1, size=(60000, 3))
    tet = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    assert inside_hull(u, tet).mean() == pytest.approx(1 / 6, abs=0.01)
    with pytest.raises(ValueError, match="degenerate"):
        inside_hull(u, np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.0]]))
    # heightmap and edge of a ramp z <= (x - 1) for x in [1, 2]
    pts = rng.uniform([1, -1, 0], [2, 1, 1], size=(400000, 3))
    pts = pts[pts[:, 2] <= pts[:, 0] - 1.0]
    h, xc, yc = heightmap(pts, (0, 2), (-1, 1), 0.1)
    assert np.all(h[xc < 1.0] == 0.0)
    assert np.allclose(h[xc > 1.0], xc[xc > 1.0, None] + 0.05 - 1.0, atol=0.03)
    yb, xe = pile_edge(pts, (0, 2), (-1, 1), 0.1, threshold=0.3)
    assert np.allclose(xe, 1.3, atol=0.1)


def test_pile_generate_save_load_roundtrip(fresh, tmp_path):
    from soil_mpm import piles
    s = fresh
    for shape in piles.SHAPES:
        p = piles.generate_pile(s, shape, seed=3)
        assert abs(len(p["x"]) * s.p_vol * p["density"] - s.cfg.pile.mass) < 0.02 * s.cfg.pile.mass
    p = piles.generate_pile(s, "left_skewed", seed=3)
    left, right = p["x"][:, 1] > 0.5, p["x"][:, 1] < -0.5
    assert left.sum() > 1.2 * right.sum(), "left-skewed pile holds more material on the left (y > 0)"
    s.set_material(0, density=2800.0)
    s.set_particles(0, p["x"], stress=p["stress"])
    s.step(0.05)
    path = piles.save_pile(s, 0, tmp_path / "p.npz", "left_skewed", generation=2, seed=3)
    before = piles.pile_state(s, 0)
    meta = piles.load_pile(s, 1, path)
    after = piles.pile_state(s, 1)
    assert meta["shape"] == "left_skewed" and meta["generation"] == 2 and meta["density"] == pytest.approx(2800.0)
    for k in before:
        assert np.array_equal(before[k].astype(np.float32), after[k].astype(np.float32)), k
    assert s.total_mass(1) == pytest.approx(s.total_mass(0))
    piles.load_pile(s, 1, path, density=2600.0)
    assert np.allclose(piles.pile_state(s, 1)["stress"], before["stress"] * 2600 / 2800, rtol=1e-5, atol=1e-3)


def test_sleepers_wake_when_their_support_is_removed(fresh, block):
    """A settled, sleeping bed is undercut (particles removed explicitly): the unsupported
    material above the cavity must wake and fall, not float (sleeping ON)."""
    s = fresh
    s.set_material(0, cohesion=0.0, friction_angle_deg=30.0)
    s.set_particles(0, block(s, (2.0, -1.4, 0.0), (4.0, 1.4, 0.6)))
    for _ in range(12):
        s.step(0.05, damping=4.0)
    s.sleep_all(0)
    d = s.export(0)
    x = d["x"]
    cavity = (x[:, 0] < 2.8) & (x[:, 2] < 0.3)
    removed = s.remove_particles(0, cavity)
    assert removed == pytest.approx(cavity.sum() * s.particle_mass(0))
    assert s.removed_mass[0] == pytest.approx(removed)
    keep = x[~cavity]
    above = (keep[:, 0] < 2.6) & (keep[:, 2] > 0.3)
    assert above.sum() > 50
    assert s.active_count(0) == 0
    for _ in range(10):
        s.step(0.05)
    x1 = s.export(0)["x"]
    drop = keep[above, 2] - x1[above, 2]
    print(f"undercut: {above.sum()} particles above the cavity fell {drop.mean() * 100:.1f} cm on average")
    assert drop.mean() > 0.08, "unsupported sleepers must fall"


def test_mohr_coulomb_return_mapping_lands_on_the_yield_surface(solver):
    """The closed-form principal-stress return: yielding trial states end on the MC surface
    (f = 0), ordered, no higher than the apex; with psi = 0 the mean stress changes only
    through the elastic coupling (plastic volume change zero); elastic states are untouched."""
    import taichi as ti
    from soil_mpm.constitutive import material_constants, mc_return
    from soil_mpm.linalg3 import eigvals
    N = 4000
    rng = np.random.default_rng(7)
    M = rng.normal(size=(N, 3, 3)) * 2e4
    M = 0.5 * (M + M.transpose(0, 2, 1)) - 1e4 * np.eye(3)
    A = ti.Matrix.field(3, 3, ti.f32, shape=N)
    out = ti.Vector.field(3, ti.f32, shape=N)
    ev_f = ti.Vector.field(3, ti.f32, shape=N)
    A.from_numpy(M.astype(np.float32))
    lam, G, phi, c = 1.7e6, 1.15e6, math.radians(50.0), 6e3
    mc = ti.Vector.field(len(material_constants(lam, G, math.sin(phi), 0.0)), ti.f32, shape=())
    mc[None] = material_constants(lam, G, math.sin(phi), 0.0)

    @ti.kernel
    def run():
        for i in range(N):
            ev = eigvals(A[i])
            ev_f[i] = ev
            out[i] = mc_return(ev, mc[None], c)

    run()
    ev = ev_f.to_numpy().astype(float)
    assert np.allclose(ev, np.sort(np.linalg.eigvalsh(M), axis=1)[:, ::-1], atol=2.0)
    o = out.to_numpy().astype(float)
    k = (1 + math.sin(phi)) / (1 - math.sin(phi))
    f_trial = k * ev[:, 0] - ev[:, 2] - 2 * c * math.sqrt(k)
    f_out = k * o[:, 0] - o[:, 2] - 2 * c * math.sqrt(k)
    yielding = f_trial > 0
    assert 100 < yielding.sum() < N
    assert np.abs(f_out[yielding]).max() < 1e-4 * np.abs(o).max() + 1.0
    assert np.all(np.diff(o[yielding], axis=1) <= 1e-2 * np.abs(o[yielding]).max(axis=1, keepdims=True))
    assert np.all(o.max(axis=1) <= c / math.tan(phi) + 1.0)
    assert np.array_equal(o[~yielding], ev[~yielding])
    # plane returns (not edge/apex) with psi = 0: the plastic strain is deviatoric,
    # so the mean stress is unchanged
    plane = yielding & (np.abs(o[:, 0] - o[:, 1]) > 100) & (np.abs(o[:, 1] - o[:, 2]) > 100)
    assert plane.sum() > 50
    assert np.allclose(o[plane].sum(axis=1), ev[plane].sum(axis=1), rtol=1e-4, atol=5.0)


def test_principal_stresses_without_libm_are_as_accurate_as_with_it(solver):
    """`linalg3.eigvals` (inline acos / cos / sin polynomials since the ninth sitting) against float64 LAPACK:
    random symmetric stresses, a third with two principal stresses 1e-7..1e-1 apart (where the cubic's f32 rounding
    dominates), and the inline acos itself on [-1, 1]. The bounds are libm's version's errors on these matrices
    (max 2.52e-4, mean 9.66e-6 of the largest principal stress; the inline one gave the same) with a margin."""
    import taichi as ti
    from soil_mpm.linalg3 import acos_poly, eigvals
    rng = np.random.default_rng(3)
    N = 30000
    R = np.linalg.qr(rng.normal(size=(N, 3, 3)))[0]
    ev = rng.uniform(-1e5, 1e4, size=(N, 3))
    k = np.arange(N) % 3
    g = 10.0 ** rng.uniform(-7, -1, N)
    ev[k == 1, 1] = ev[k == 1, 0] * (1 + g[k == 1])
    ev[k == 2, 2] = ev[k == 2, 1] * (1 + g[k == 2])
    M = np.einsum("nij,nj,nkj->nik", R, ev, R).astype(np.float32)
    A = ti.Matrix.field(3, 3, ti.f32, shape=N)
    out = ti.Vector.field(3, ti.f32, shape=N)
    xs, ya = ti.field(ti.f32, shape=N), ti.field(ti.f32, shape=N)
    A.from_numpy(M)
    x = np.linspace(-1.0, 1.0, N).astype(np.float32)
    xs.from_numpy(x)

    @ti.kernel
    def run():
        for i in range(N):
            out[i] = eigvals(A[i])
            ya[i] = acos_poly(xs[i])

    run()
    ref = np.sort(np.linalg.eigvalsh(M.astype(np.float64)), axis=1)[:, ::-1]
    scale = np.abs(ref).max(axis=1, keepdims=True)
    err = np.abs(out.to_numpy() - ref) / scale
    print(f"max relative error {err.max():.3g}, mean {err.mean():.3g}")
    assert err.max() < 3e-4 and err.mean() < 1.1e-5
    assert np.all(np.diff(out.to_numpy(), axis=1) <= 1e-6 * scale)  # descending
    assert np.abs(ya.to_numpy() - np.arccos(x.astype(np.float64))).max() < 1e-6


def test_drucker_prager_option_runs(fresh, block):
    s = fresh
    x = block(s, (2.6, -0.8, 0.0), (3.6, 0.8, 1.2))
    s.set_material(0, model="drucker_prager", cohesion=2e3, friction_angle_deg=35.0)
    s.set_particles(0, x)
    z0 = x[:, 2].max()
    for _ in range(8):
        s.step(0.05)
    d = s.export(0)
    assert np.all(np.isfinite(d["stress"]))
    assert d["x"][:, 2].max() < z0 + 0.05


@pytest.mark.parametrize("model", ["mohr_coulomb", "drucker_prager"])
def test_tension_cutoff_caps_the_tension_of_a_stretched_block(fresh, block, model):
    """A strongly cohesive block (E = 3 MPa, set here: the stress rate must not depend on the
    config's default) pulled apart (initial velocity v_x = a (x - x_c), 0.5 %/step):
    without a cut-off (env 0, tension limited only by the apex c / tan(phi) = 87 kPa) its
    principal tension grows well past 1 kPa; with a 1 kPa cut-off (env 1) none exceeds it."""
    s = fresh
    s.set_sleeping(False)
    x = block(s, (2.0, -0.6, 0.2), (3.4, 0.6, 0.8))
    xc = x[:, 0].mean()
    a = 0.5  # 1/s stretching rate along x
    v = np.zeros_like(x)
    v[:, 0] = a * (x[:, 0] - xc)
    C = np.zeros((len(x), 3, 3))
    C[:, 0, 0] = a  # the affine (APIC) part of the same velocity field
    tc = 1e3
    for e, cut in ((0, -1.0), (1, tc)):
        s.set_material(e, model=model, youngs_modulus=3e6, cohesion=50e3, friction_angle_deg=30.0, tension_cutoff=cut)
        s.set_particles(e, x, v, C=C)
    top = []
    for _ in range(3):
        s.step(0.01)
        top.append([np.linalg.eigvalsh(s.export(e)["stress"]).max() for e in (0, 1)])
    top = np.array(top)
    print(f"max principal stress, no cut-off: {top[:, 0].round(0)} Pa; cut-off {tc:.0f} Pa: {top[:, 1].round(0)} Pa")
    assert top[:, 0].max() > 10 * tc, "the stretched block never reached tension: the case shows nothing"
    assert top[:, 1].max() <= tc * 1.01 + 1.0, "principal stress above the tension cut-off"


def test_stress_update_returns_onto_the_surface_coaxially(solver):
    """The whole return of `update_stress` (eigenvectors, return, reconstruction), with dt = 0:
    yielding trial stresses end on the Mohr–Coulomb surface (f ~ 0) and keep their principal
    directions (the result commutes with the trial), for well separated principal stresses
    (closed-form eigenvectors) and for nearly repeated ones (Jacobi polish)."""
    import taichi as ti
    from soil_mpm.constitutive import MODEL_MC, update_stress
    N = 3000
    rng = np.random.default_rng(11)
    R = np.linalg.qr(rng.normal(size=(N, 3, 3)))[0]
    lo, hi = -rng.uniform(0.0, 5e3, N), -rng.uniform(3e4, 1e5, N)
    ev = np.stack([lo, lo + rng.uniform(0, 1, N) * (hi - lo), hi], axis=1)  # s0 >= s1 >= s2
    near = np.arange(N) % 3 != 2  # two thirds with two principal stresses 1e-4 apart
    ev[np.arange(N) % 3 == 0, 1] = ev[np.arange(N) % 3 == 0, 0] - 1e-4 * np.abs(ev[np.arange(N) % 3 == 0, 2])
    ev[np.arange(N) % 3 == 1, 1] = ev[np.arange(N) % 3 == 1, 2] + 1e-4 * np.abs(ev[np.arange(N) % 3 == 1, 2])
    M = np.einsum("nij,nj,nkj->nik", R, ev, R)
    A = ti.Matrix.field(3, 3, ti.f32, shape=N)
    out = ti.Matrix.field(3, 3, ti.f32, shape=N)
    A.from_numpy(M.astype(np.float32))
    lam, G, phi, c = 1.7e6, 1.15e6, math.radians(50.0), 6e3
    from soil_mpm.constitutive import material_constants
    mc = ti.Vector.field(len(material_constants(lam, G, math.sin(phi), 0.0)), ti.f32, shape=())
    mc[None] = material_constants(lam, G, math.sin(phi), 0.0)

    @ti.kernel
    def run():
        for i in range(N):
            out[i] = update_stress(A[i], ti.Matrix.zero(ti.f32, 3, 3), 0.0, lam, G, MODEL_MC, mc[None], c, -1.0)

    run()
    o = out.to_numpy().astype(np.float64)
    k = (1 + math.sin(phi)) / (1 - math.sin(phi))
    s = np.linalg.eigvalsh(M)[:, ::-1]
    yielding = k * s[:, 0] - s[:, 2] - 2 * c * math.sqrt(k) > 1e-3 * np.abs(s).max(axis=1)
    assert yielding.sum() > 500 and (yielding & near).sum() > 100
    so = np.linalg.eigvalsh(o)[:, ::-1]
    f = k * so[:, 0] - so[:, 2] - 2 * c * math.sqrt(k)
    scale = np.abs(s).max(axis=1)
    assert np.all(np.abs(f[yielding]) < 2e-4 * scale[yielding] + 1.0), "returned stress off the yield surface"
    comm = np.linalg.norm(o @ M - M @ o, axis=(1, 2)) / (np.linalg.norm(M, axis=(1, 2)) * np.linalg.norm(o, axis=(1, 2)))
    assert comm[yielding].max() < 1e-4, "the return rotated the principal directions"


def test_dilating_rock_past_the_loose_ratio_carries_no_stress_and_its_volume_is_held(fresh, block):
    """The start-of-loading blow-ups (docs/soil_mpm.md): grains separating at the tension apex
    grew J without bound and their p_vol*J-weighted stress threw the nodes they touched. A block
    at the apex stress (J = 2.5), expanding at 8/s in every direction (J would pass 25 within
    0.1 s), must stop at J = material.loose_volume_ratio with zero stress there."""
    s = fresh
    s.set_sleeping(False)
    s.set_material(0, cohesion=6000.0, friction_angle_deg=50.0)
    x = block(s, (1.4, -0.5, 0.6), (2.6, 0.5, 1.4))
    c = x.mean(axis=0)
    v = 8.0 * (x - c)
    apex = 6000.0 / math.tan(math.radians(50.0))  # tension +
    stress = np.tile(np.eye(3) * apex, (len(x), 1, 1))
    s.set_particles(0, x, v, stress, np.full(len(x), 2.5))
    j_loose = s.cfg.material.loose_volume_ratio
    for _ in range(2):
        s.step(0.05)
    d = s.export(0)
    assert np.all(np.isfinite(d["x"])) and np.all(np.isfinite(d["stress"]))
    assert d["J"].max() <= j_loose * (1 + 1e-6)
    loose = d["J"] >= j_loose * (1 - 1e-6)
    assert loose.mean() > 0.5  # most of the block did dilate to the cap (the test exercises it)
    assert np.abs(d["stress"][loose]).max() == 0.0


def test_a_dilated_block_at_the_train_cfl_rests_quietly(fresh, block):
    """The CFL 0.7 blow-up of 23 Dec (docs/soil_mpm.md, "Loose rock is softer"): a particle dilated to J carries
    p_vol*J of stress on the nodes of a particle's mass, so its elastic wave speed is sqrt(J) times the settled
    pile's, from which the substep is chosen; past J = 1/CFL^2 (2.04 at 0.7) the explicit update is unstable. An
    elastic block at J = 2.6 (no yield: cohesion 1 GPa) dropped from rest onto the floor must stay quiet. Measured
    with `material.loose_softening` (the moduli / J): the grid speed stays at 0.10-0.27 m/s and falls, at CFL 0.7
    and 0.8; without it, at 0.7 it swings between 0.4 and 5.0 m/s for the whole second, at 0.8 it reaches 77 m/s in
    the second step (the guard's error)."""
    s = fresh
    assert s.cfg.resolution.cfl >= 0.7  # the train preset's CFL number, the one that is unstable without the fix
    s.set_sleeping(False)
    s.set_material(0, cohesion=1e9, friction_angle_deg=50.0)
    x = block(s, (1.4, -0.6, 0.0), (2.6, 0.6, 0.8), np.random.default_rng(0))
    v = 0.01 * np.random.default_rng(1).standard_normal(x.shape)
    s.set_particles(0, x, v, np.zeros((len(x), 3, 3)), np.full(len(x), 2.6))
    speeds = []
    for _ in range(40):
        s.step(0.025)
        speeds.append(float(s.max_grid_speed()[0]))
    assert max(speeds) < 0.5, f"grid speed of a resting dilated block reached {max(speeds):.2f} m/s"
    assert speeds[-1] < speeds[0]


def test_an_env_set_aside_and_restored_runs_on_as_if_never_touched(fresh, block):
    """`env_snapshot` / `restore_env`: env 1 emptied and put back (what the coupled world does while it settles another
    env's pile) steps on to the same bits as the run that never set it aside, its merge timers and grid-speed record
    included (which a particle restore, `set_particles` of its export, forgets: that run differs)."""
    s = fresh
    b = make_bucket(width=1.2, depth=0.8, height=0.6, thickness=0.05)
    s.set_tool_geometry(b)
    for e in (0, 1):
        s.set_material(e, cohesion=0.0, friction_angle_deg=35.0)
        s.set_particles(e, block(s, (2.0, -1.4, 0.0), (4.0, 1.4, 0.6), np.random.default_rng(e)))
    s.set_tool_state([[1.7, 0.0, 0.06], [1.8, 0.3, 0.06]], [[0, 0, 0, 1]] * 2, [[1.6, 0, 0], [1.2, 0, 0]])
    for _ in range(12):  # both envs digging: active soil, calm timers running, a grid-speed record
        s.step(0.02)
    start = {e: s.env_snapshot(e) for e in (0, 1)}
    clock = (s._substep_count, s._lead, s._stamp, s.time)

    def run(set_aside):
        for e in (0, 1):
            s.restore_env(e, start[e])
        s._substep_count, s._lead, s._stamp, s.time = clock
        if set_aside == "snapshot":
            snap = s.env_snapshot(1)
            s.set_particles(1, np.zeros((0, 3)))
            s.restore_env(1, snap)
        elif set_aside == "particles":
            d = s.export(1)
            s.set_particles(1, np.zeros((0, 3)))
            s.set_particles(1, d["x"], d["v"], d["stress"], d["J"], d["C"], d["state"])
        for _ in range(10):
            s.step(0.02)
        return [s.export(e)["x"] for e in (0, 1)]

    ref = run(None)
    assert start[1]["calm"].any() and start[1]["_host"]["vmax"] > 0  # there is a history to lose
    assert all(np.array_equal(a, r) for a, r in zip(run("snapshot"), ref))
    assert not all(np.array_equal(a, r) for a, r in zip(run("particles"), ref))
    with pytest.raises(ValueError, match="not a snapshot"):
        s.restore_env(0, {"x": start[0]["x"]})
