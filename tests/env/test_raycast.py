"""The Taichi heightfield and box caster (lhd_taichi.raycast) against Open3D on the same triangles.

Both intersect in float32, by different formulas (Moller-Trumbore here, Embree there), so hits agree up to
rounding: within 2e-5 m + 2e-6 of the distance (float32 carries 6e-8 relative; the two formulas' errors grow with
the triangles' size against the distance). A ray that one of them hits and the other misses would show as inf
against a number and fail.
"""
import numpy as np
import pytest

from lhd_taichi.raycast import Heightfield, HeightfieldCaster, boxes_array
from lhd_taichi.sensors import Scene, boxes_mesh, heightmap_grid, heightmap_mesh


def _open3d(soil, origins, dirs, vehicle=None):
    empty = (np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint32))
    return Scene(empty, soil, vehicle).cast(origins, dirs, with_vehicle=vehicle is not None)


def _agree(t, ref):
    hit, hit_ref = np.isfinite(t), np.isfinite(ref)
    assert np.array_equal(hit, hit_ref), f"{np.sum(hit != hit_ref)} rays hit in one caster only"
    err = np.abs(t[hit] - ref[hit])
    assert np.all(err <= 2e-5 + 2e-6 * ref[hit]), f"max error {err.max()} m"
    return int(hit.sum())


@pytest.fixture(scope="module")
def caster():
    return HeightfieldCaster()


def _pile(rng, nx=40, ny=28, dx=0.32):
    """A rough pile on a floor: zero heights (a floor at z = 0) in front, a slope with bumps behind."""
    x = np.arange(nx)[:, None] * dx
    h = np.clip((x - 3.0) * 0.6, 0, 4.0) + 0.15 * rng.standard_normal((nx, ny))
    return np.maximum(h, 0.0) * (x > 3.0), 21.0, -4.5, dx


def _rays(rng, n, centre):
    o = centre + rng.uniform([-12, -6, -1], [2, 6, 6], size=(n, 3))
    d = rng.standard_normal((n, 3))
    d[: n // 4, 2] = 0.0  # horizontal rays (the lidar's)
    d[n // 4: n // 2, :2] *= 0.01  # nearly vertical ones
    return o, d / np.linalg.norm(d, axis=1, keepdims=True) * _lengths(rng, n)


def _lengths(rng, n):
    """Ray direction lengths: unit and not (a camera's rays have a unit forward component, not a unit length)."""
    return np.where(rng.random(n) < 0.5, 1.0, rng.uniform(0.3, 3.0, n))[:, None]


def test_heightfield_hits_equal_open3d_on_the_same_mesh(caster):
    rng = np.random.default_rng(3)
    h, x0, y0, dx = _pile(rng)
    xs, ys = heightmap_grid(h.shape, x0, y0, dx)
    o, d = _rays(rng, 6000, np.array([x0 + 8.0, 0.0, 1.0]))
    # aimed rays: from above and from the side at random points of the surface (most must hit)
    tgt = np.stack([rng.uniform(xs[0], xs[-1], 3000), rng.uniform(ys[0], ys[-1], 3000), np.zeros(3000)], 1)
    src = tgt + rng.uniform([-6, -3, 1], [2, 3, 6], size=(3000, 3))
    da = (tgt - src) / np.linalg.norm(tgt - src, axis=1, keepdims=True) * _lengths(rng, 3000)
    o, d = np.concatenate([o, src]), np.concatenate([d, da])
    t = caster.cast(o, d, Heightfield(h, xs, ys))
    ref = _open3d(heightmap_mesh(h, x0, y0, dx), o, d)
    assert _agree(t, ref) > 3000


def test_boxes_equal_open3d_and_the_camera_box_is_left_out(caster):
    rng = np.random.default_rng(4)
    boxes = []
    for _ in range(12):
        q = rng.standard_normal(4)
        q /= np.linalg.norm(q)
        w, x, y, z = q
        R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                      [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                      [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        boxes.append((rng.uniform(-3, 3, 3), R, rng.uniform(0.1, 1.5, 3)))
    cam = boxes[0][0]  # a camera inside box 0: it is left out by both
    h = np.full((3, 3), -50.0)  # a small heightfield far below
    xs, ys = heightmap_grid(h.shape, -1.0, -1.0, 1.0)
    soil = heightmap_mesh(h, -1.0, -1.0, 1.0)
    o = np.concatenate([rng.uniform(-8, 8, (3000, 3)), np.broadcast_to(cam, (1000, 3))])
    d = rng.standard_normal((4000, 3))
    d *= _lengths(rng, 4000) / np.linalg.norm(d, axis=1, keepdims=True)
    ba = boxes_array(boxes, exclude_point=cam)
    assert len(ba) == 11
    t = caster.cast(o, d, Heightfield(h, xs, ys), ba)
    ref = _open3d(soil, o, d, boxes_mesh(boxes, exclude_point=cam))
    assert _agree(t, ref) > 300
    # without the boxes
    t, ref = caster.cast(o, d, Heightfield(h, xs, ys)), _open3d(soil, o, d)
    assert 0 < _agree(t, ref) < 10


def test_the_caster_refuses_bad_heightfields(caster):
    xs, ys = heightmap_grid((4, 3), 0.0, 0.0, 0.5)
    o, d = np.zeros((2, 3)), np.tile([0.0, 0.0, -1.0], (2, 1))
    with pytest.raises(ValueError, match="NaN"):
        Heightfield(np.full((4, 3), np.nan), xs, ys)
    with pytest.raises(ValueError, match="heights must be"):
        Heightfield(np.zeros((3, 4)), xs, ys)
    surface = Heightfield(np.zeros((4, 3)), xs, ys)
    with pytest.raises(ValueError, match="boxes must be"):
        caster.cast(o, d, surface, np.zeros((2, 15)))
    assert caster.cast(np.zeros((0, 3)), np.zeros((0, 3)), surface).shape == (0,)
    # a ray straight down onto the flat field: t = its height above it
    assert caster.cast(np.array([[0.7, 0.4, 2.5]]), np.array([[0.0, 0.0, -1.0]]), surface)[0] == pytest.approx(2.5)


def test_drift_prism_from_inside_equals_open3d_on_the_drift_mesh(caster):
    from lhd_common.drift import load_drift
    from lhd_taichi.raycast import DriftPrism
    drift = load_drift()
    prism = DriftPrism(drift)
    v, t = drift.mesh(n_arc=16)
    mesh = (v.astype(np.float32), t.astype(np.uint32))
    rng = np.random.default_rng(5)
    n = 4000
    o = np.column_stack([rng.uniform(0.5, drift.length - 0.5, n), rng.uniform(-4.0, 4.0, n), rng.uniform(0.2, 4.0, n)])
    o = o[prism.inside(o)]
    assert len(o) > 3000
    d = rng.standard_normal(o.shape)
    d[::5, 0] = 0.0  # across the drift
    d *= _lengths(rng, len(d)) / np.linalg.norm(d, axis=1, keepdims=True)
    assert prism.contains(o) and not prism.contains([[1.0, 0.0, 5.0]]) and not prism.contains([[-1.0, 0.0, 1.0]])
    far = Heightfield(np.full((2, 2), -100.0), *heightmap_grid((2, 2), 0.0, 0.0, 0.1))  # out of the way
    tp = caster.cast(o, d, far, prism=prism)
    ref = Scene(mesh, None).cast(o, d, with_vehicle=False)
    # rays leaving through the open end (x = 0) hit nothing in both
    assert 0 < int(np.sum(np.isinf(ref))) < len(o) // 4
    assert _agree(tp, ref) > len(o) // 2


def test_heightfield_scene_equals_the_reference_scene_from_inside_and_outside_the_drift():
    """SceneCache's scene against the single Open3D Scene of the same meshes: rays from inside the drift (the prism)
    and from outside it (behind its open end: the drift's Open3D layer)."""
    from lhd_common.drift import load_drift
    from lhd_taichi.sensors import DRIFT_N_ARC, SceneCache
    drift = load_drift()
    v, t = drift.mesh(n_arc=DRIFT_N_ARC)
    mesh = (v.astype(np.float32), t.astype(np.uint32))
    rng = np.random.default_rng(6)
    h, x0, y0, dx = _pile(rng, nx=47, ny=29)
    boxes = [(np.array([12.0, 0.5, 1.5]), np.eye(3), np.array([1.5, 1.2, 1.0]))]
    cache = SceneCache(mesh, drift)
    ref_boxes = boxes_mesh(boxes)
    for origin in ([9.0, 0.0, 3.0], [-3.0, 0.5, 2.0]):
        d = rng.standard_normal((2000, 3))
        d[:, 0] = np.abs(d[:, 0]) + 0.2  # towards the face
        o = np.broadcast_to(np.asarray(origin), d.shape)
        assert cache.prism.contains(o) == (origin[0] > 0)
        sc = cache.scene((h, x0, y0, dx), boxes_array(boxes))
        ref = Scene(mesh, heightmap_mesh(h, x0, y0, dx), ref_boxes)
        for veh in (True, False):
            t = sc.cast(o, d, with_vehicle=veh)
            assert _agree(t, ref.cast(o, d, with_vehicle=veh)) > 500
            # one origin read from the broadcast view's first row: the same hits as from every row of a copy
            assert np.array_equal(t, sc.cast(np.ascontiguousarray(o), d, with_vehicle=veh))


def test_steep_rays_at_grid_lines_hit_like_open3d(caster):
    """Rays straight down (the walk never leaves its first cell) at points one float32 step either side of the
    grid lines and at the grid points: the first cell comes from the grid's coordinates, not from a rounded division
    (before, a point just below a line could be put in the next cell and its ray fell through a crack)."""
    rng = np.random.default_rng(11)
    nx, ny, dx, x0, y0 = 60, 30, 0.32, 21.0, -4.5
    h = rng.uniform(0.2, 4.0, (nx, ny))
    xs, ys = heightmap_grid(h.shape, x0, y0, dx)
    n = 6000
    i, j = rng.integers(1, nx - 1, n), rng.integers(1, ny - 1, n)
    side = rng.integers(0, 3, (n, 2))  # one step below the line, on it, one step above
    px = np.where(side[:, 0] == 0, np.nextafter(xs[i], np.float32(-np.inf)),
                  np.where(side[:, 0] == 2, np.nextafter(xs[i], np.float32(np.inf)), xs[i]))
    py = np.where(side[:, 1] == 0, np.nextafter(ys[j], np.float32(-np.inf)),
                  np.where(side[:, 1] == 2, np.nextafter(ys[j], np.float32(np.inf)), ys[j]))
    inside = rng.random(n) < 0.5  # half of them on a line in x only, anywhere along the cell in y
    py = np.where(inside, ys[j] + rng.random(n).astype(np.float32) * np.float32(dx), py)
    o = np.stack([px, py, np.full(n, 8.0)], 1).astype(np.float32)
    d = np.tile(np.float32([0.0, 0.0, -1.0]), (n, 1))
    t = caster.cast(o, d, Heightfield(h, xs, ys))
    assert np.all(np.isfinite(t)), f"{np.sum(~np.isfinite(t))} of {n} vertical rays fell through the surface"
    _agree(t, _open3d(heightmap_mesh(h, x0, y0, dx), o, d))
    # steep rays a few um to a few cm off the vertical, aimed at grid lines: in float32 their entry point rounds onto
    # the line the ray passes beside (about 0.3 % of them fell through before the entry point was float64)
    tgt = np.stack([np.where(rng.random(n) < 0.5, xs[i], xs[i] + rng.random(n) * dx),
                    np.where(rng.random(n) < 0.5, ys[j], ys[j] + rng.random(n) * dx), np.zeros(n)], 1)
    off = rng.uniform(-8, 8, (n, 2)) * 10.0 ** rng.uniform(-7, -2, (n, 1))
    src = tgt + np.concatenate([off, np.full((n, 1), 8.0)], 1)
    o, d = src.astype(np.float32), (tgt - src).astype(np.float32)
    _agree(caster.cast(o, d, Heightfield(h, xs, ys)), _open3d(heightmap_mesh(h, x0, y0, dx), o, d))
