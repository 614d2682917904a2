"""Ray casts against the soil surface (a heightfield) and the loader's boxes, on the Taichi runtime.

Why not Open3D here: the soil surface changes every control step of a dig, and an Open3D `RaycastingScene`
cannot be updated, so the layered scene rebuilt the soil's BVH (2 576 triangles) and the vehicle's (13 boxes)
every frame: 1.0 + 0.24 ms, more than the casts themselves (docs/lhd_taichi.md §9). A heightfield needs no BVH:
each ray walks the heightfield's cells in order along its path (a 2D DDA, Amanatides & Woo 1987) and tests the
two triangles of a cell only where the ray comes down to the cell's highest corner; the first cell with a hit
holds the nearest hit. The boxes and the drift are cast first, so the walk stops at their nearest hit (a ray that
meets a wall or the roof first walks only the cells before it).

The surface is the same triangle mesh as `sensors.heightmap_mesh` (vertices at the column centres, quad (i, j)
split into (a, b, c) and (a, c, d) with a = (i, j), b = (i+1, j), c = (i+1, j+1), d = (i, j+1)); its triangles are
intersected in float64 from the float32 vertices, Open3D's (Embree) in float32: the same hits up to Embree's
rounding, at most 5.7e-6 of the distance in an ALC loading's frames (`tests/env/test_raycast.py`,
`tests/env/test_measure_incremental.py`). The drift is cast as a convex prism from inside (`DriftPrism`; rays from
elsewhere go to its Open3D layer), the loader's boxes by slab tests behind a bounding-sphere test.
"""
# no `from __future__ import annotations` here: Taichi reads the kernels' annotations as objects
import numpy as np

NO_HIT = 3.0e38  # the kernels' "nothing hit" (inf on the host)
SMALL = 64       # casts of at most this many rays run serially
_KERNELS: dict = {}


def _cast_kernel(serial: bool):
    """The cast kernel for a loop schedule, launched through `soil_mpm.launch.fast`; one per process and schedule
    (a data-oriented instance compiles its kernels for itself, so every caster shares it). Defined on first use:
    `import lhd_taichi` stays free of Taichi."""
    k = _KERNELS.get(serial)
    if k is not None:
        return k
    import taichi as ti
    from soil_mpm.launch import fast

    @ti.func
    def tri_hit(o, d, a, b, c):
        """Moller-Trumbore in float64, both faces; NO_HIT if missed (barycentric slack 1e-6: no cracks on shared
        edges)."""
        t = NO_HIT
        # new names: an argument reassigned with a float64 value would keep its float32 type
        o64 = o.cast(ti.f64)
        d64 = d.cast(ti.f64)
        a64 = a.cast(ti.f64)
        e1 = b.cast(ti.f64) - a64
        e2 = c.cast(ti.f64) - a64
        pv = d64.cross(e2)
        det = e1.dot(pv)
        if ti.abs(det) > 1e-12:
            inv = 1.0 / det
            tv = o64 - a64
            u = tv.dot(pv) * inv
            qv = tv.cross(e1)
            v = d64.dot(qv) * inv
            if u >= -1e-6 and v >= -1e-6 and u + v <= 1.0 + 1e-6:
                tt = e2.dot(qv) * inv
                if tt > 0.0:
                    t = ti.cast(tt, ti.f32)
        return t

    @ti.func
    def cell_of(v, gs: ti.template(), n):
        """The cell [gs[k], gs[k + 1]] (k in [0, n - 2]) holding coordinate v: the division's guess, corrected
        against the grid's own coordinates (the division rounds)."""
        k = ti.min(ti.max(ti.cast(ti.floor((v - gs[0]) / (gs[1] - gs[0])), ti.i32), 0), n - 2)
        if k > 0 and v < gs[k]:
            k -= 1
        elif k < n - 2 and v > gs[k + 1]:
            k += 1
        return k

    @ti.func
    def slab(o, d, lo, hi):
        """Entry and exit t of the ray in the axis-aligned box [lo, hi] (t_in > t_out: missed)."""
        t_in = -NO_HIT
        t_out = NO_HIT
        for a in ti.static(range(3)):
            if ti.abs(d[a]) > 1e-20:
                t1 = (lo[a] - o[a]) / d[a]
                t2 = (hi[a] - o[a]) / d[a]
                t_in = ti.max(t_in, ti.min(t1, t2))
                t_out = ti.min(t_out, ti.max(t1, t2))
            elif o[a] < lo[a] or o[a] > hi[a]:
                t_in = NO_HIT
                t_out = -NO_HIT
        return t_in, t_out

    @ti.data_oriented
    class _Caster:
        def __init__(self, serial: bool):
            self.serial = serial  # a compile-time constant: soil_mpm.runtime's serial loops (one-thread processes)

        @ti.kernel
        def k_cast(self, rays: ti.types.ndarray(dtype=ti.f32, ndim=2), h: ti.types.ndarray(dtype=ti.f32, ndim=2),
                   hc: ti.types.ndarray(dtype=ti.f32, ndim=2), xs: ti.types.ndarray(dtype=ti.f32, ndim=1),
                   ys: ti.types.ndarray(dtype=ti.f32, ndim=1), boxes: ti.types.ndarray(dtype=ti.f32, ndim=2),
                   nb: ti.i32, hmax: ti.f32, prism: ti.types.ndarray(dtype=ti.f32, ndim=2), n_edges: ti.i32,
                   px0: ti.f32, px1: ti.f32, out: ti.types.ndarray(dtype=ti.f32, ndim=1)):
            """t_hit of each ray (origin, direction) against the heightfield h (grid points xs, ys; hc: each
            cell's highest corner, hmax the highest of all), the nb boxes and, with n_edges > 0, the inside of a
            convex prism along x (rays from inside it: edges n . (y, z) <= c as rows (n_y, n_z, c), an end wall at
            x = px1, open at x = px0); NO_HIT where nothing is hit."""
            nx = h.shape[0]
            ny = h.shape[1]
            ti.loop_config(serialize=self.serial)
            for r in range(rays.shape[0]):
                o = ti.Vector([rays[r, 0], rays[r, 1], rays[r, 2]])
                d = ti.Vector([rays[r, 3], rays[r, 4], rays[r, 5]])
                best = NO_HIT
                # -- the boxes (centre, rotation rows, half extents, circumradius): the bounding sphere first,
                #    then the slab test in the box's frame
                d2 = d.dot(d)  # the directions need not be unit (a camera's have a unit forward component)
                for k in range(nb):
                    c = ti.Vector([boxes[k, 0], boxes[k, 1], boxes[k, 2]])
                    w = c - o
                    wd = w.dot(d)
                    rad = boxes[k, 15]
                    # the sphere: distance of the centre from the line, and its span in t (tc +- rad / |d|)
                    if (w.dot(w) - wd * wd / d2 <= rad * rad and wd + rad * ti.sqrt(d2) > 0.0
                            and wd - rad * ti.sqrt(d2) < best * d2):
                        R = ti.Matrix([[boxes[k, 3 + 3 * m + n] for n in ti.static(range(3))]
                                       for m in ti.static(range(3))])
                        he = ti.Vector([boxes[k, 12], boxes[k, 13], boxes[k, 14]])
                        tin, tout = slab(R.transpose() @ (-w), R.transpose() @ d, -he, he)
                        if tin <= tout and tout > 0.0:
                            best = ti.min(best, tin if tin > 0.0 else tout)
                # -- the prism seen from inside: the nearest side face or the end wall it leaves through,
                #    nothing if it leaves through the open end first
                if n_edges > 0:
                    tp = NO_HIT
                    for k in range(n_edges):
                        den = prism[k, 0] * d[1] + prism[k, 1] * d[2]
                        if den > 0.0:
                            tp = ti.min(tp, (prism[k, 2] - prism[k, 0] * o[1] - prism[k, 1] * o[2]) / den)
                    if d[0] > 0.0:
                        tp = ti.min(tp, (px1 - o[0]) / d[0])
                    elif d[0] < 0.0 and (px0 - o[0]) / d[0] < tp:
                        tp = NO_HIT
                    best = ti.min(best, tp)
                # -- the heightfield last: the ray's span over its footprint, below the surface's highest point
                t0, t1 = slab(o, d, ti.Vector([xs[0], ys[0], -1.0e6]), ti.Vector([xs[nx - 1], ys[ny - 1], hmax]))
                t0 = ti.max(t0, 0.0)
                t1 = ti.min(t1, best)  # cells beyond the nearest box or drift hit cannot hold a nearer hit
                if t0 <= t1:
                    # the entry point in float64 (in float32 it rounds onto a grid line a steep ray is a few um
                    # beside, and the walk starts in the wrong cell); the cell from the grid's own coordinates
                    # (the division rounds too): a (near-)vertical ray never leaves its first cell
                    p = o.cast(ti.f64) + ti.cast(t0, ti.f64) * d.cast(ti.f64)
                    i = cell_of(p[0], xs, nx)
                    j = cell_of(p[1], ys, ny)
                    si = 1 if d[0] > 0.0 else -1
                    sj = 1 if d[1] > 0.0 else -1
                    ix = 0.0
                    if ti.abs(d[0]) > 1e-20:
                        ix = 1.0 / d[0]
                    iy = 0.0
                    if ti.abs(d[1]) > 1e-20:
                        iy = 1.0 / d[1]
                    ta = t0
                    for _ in range(nx + ny):
                        # where the ray leaves cell (i, j) through an x or a y face
                        tx = NO_HIT
                        if ix != 0.0:
                            tx = (xs[i + 1 if si > 0 else i] - o[0]) * ix
                        ty = NO_HIT
                        if iy != 0.0:
                            ty = (ys[j + 1 if sj > 0 else j] - o[1]) * iy
                        tb = ti.min(ti.min(tx, ty), t1)
                        # the two triangles only where the ray comes down to the cell's highest corner
                        if ti.min(o[2] + ta * d[2], o[2] + tb * d[2]) <= hc[i, j] + 1e-4:
                            a = ti.Vector([xs[i], ys[j], h[i, j]])
                            c = ti.Vector([xs[i + 1], ys[j + 1], h[i + 1, j + 1]])
                            t = ti.min(tri_hit(o, d, a, ti.Vector([xs[i + 1], ys[j], h[i + 1, j]]), c),
                                       tri_hit(o, d, a, c, ti.Vector([xs[i], ys[j + 1], h[i, j + 1]])))
                            if t < NO_HIT:
                                best = ti.min(best, t)  # the hit may lie past t1 (the cell's far part)
                                break
                        if tb >= t1:
                            break
                        if tx <= ty:
                            i += si
                        else:
                            j += sj
                        if i < 0 or i > nx - 2 or j < 0 or j > ny - 2:
                            break
                        ta = tb
                out[r] = best

    owner = _Caster(serial)
    _KERNELS[serial] = k = (owner, fast(owner.k_cast))  # the owner kept alive with its kernel
    return k


def boxes_array(boxes, exclude_point=None) -> np.ndarray:
    """(nb, 16) float32 rows [centre (3), rotation (3x3, row-major), half extents (3), circumradius] of oriented boxes
    given as (centre, R, half_extents) in world; a box that contains `exclude_point` (a camera inside the cab) is
    left out, as in `sensors.boxes_mesh`."""
    boxes = list(boxes)
    if not boxes:
        return np.zeros((0, 16), np.float32)
    c = np.array([b[0] for b in boxes], float)
    R = np.array([b[1] for b in boxes], float)
    he = np.array([b[2] for b in boxes], float)
    keep = np.ones(len(boxes), bool)
    if exclude_point is not None:
        local = np.einsum("kji,kj->ki", R, np.asarray(exclude_point, float) - c)  # R^T (point - c) per box
        keep = ~np.all(np.abs(local) <= he, axis=1)
    # the radius padded for float32 rounding: the sphere test only skips boxes a ray surely misses
    rad = np.linalg.norm(he, axis=1) * (1 + 1e-4) + 1e-4
    return np.column_stack([c, R.reshape(-1, 9), he, rad])[keep].astype(np.float32)


class Heightfield:
    """A heightfield surface checked and prepared once for any number of casts: heights h (nx, ny) at the grid
    points xs (nx,), ys (ny,) (float32, `sensors.heightmap_grid`), each cell's highest corner and the highest point."""

    __slots__ = ("h", "hc", "hmax", "xs", "ys")

    def __init__(self, heights, xs, ys):
        h = np.ascontiguousarray(heights, dtype=np.float32)
        if h.ndim != 2 or min(h.shape) < 2 or h.shape != (len(xs), len(ys)):
            raise ValueError(f"Heightfield: heights must be (len(xs), len(ys)) with both >= 2, got {h.shape} "
                             f"for {len(xs)} x {len(ys)} grid points")
        if not np.isfinite(h.sum()):  # one reduction: a NaN or inf anywhere makes the sum non-finite
            raise ValueError("Heightfield: heights contain NaN/inf")
        self.h, self.xs, self.ys = h, np.ascontiguousarray(xs, dtype=np.float32), np.ascontiguousarray(ys, dtype=np.float32)
        self.hc = np.maximum(np.maximum(h[:-1, :-1], h[1:, :-1]), np.maximum(h[1:, 1:], h[:-1, 1:]))
        self.hmax = float(self.hc.max())


class DriftPrism:
    """The drift's inner surface as a convex prism along x, for casts from inside it: the half-planes
    n . (y, z) <= c of its cross-section's edges (rows (n_y, n_z, c), float32), the end wall at x1, open at x0.
    Built from the triangle mesh's own float32 vertices (`lhd_common.drift.DriftGeometry.mesh`), so it is the
    surface Open3D casts against, up to rounding."""

    __slots__ = ("planes", "x0", "x1", "_planes64")

    def __init__(self, drift, n_arc: int = 16):
        v, _ = drift.mesh(n_arc=n_arc, include_face=True)
        v = v.astype(np.float32).astype(np.float64)
        m = len(drift.cross_section(n_arc))
        ring = v[:m, 1:3]  # the ring at x0, counter-clockwise seen from +x
        e = np.roll(ring, -1, axis=0) - ring
        n = np.stack([e[:, 1], -e[:, 0]], axis=1)  # outward for a counter-clockwise ring
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        c = np.sum(n * ring, axis=1)
        self._planes64 = np.column_stack([n, c])
        self.planes = self._planes64.astype(np.float32)
        self.x0, self.x1 = float(v[0, 0]), float(v[m, 0])

    def inside(self, points) -> np.ndarray:
        """(k,) bool: which points (k, 3) lie inside the prism (the roof's chords lie inside the drift's arc)."""
        p = np.reshape(np.asarray(points, float), (-1, 3))
        inside = (p[:, 1:] @ self._planes64[:, :2].T <= self._planes64[:, 2]).all(axis=1)
        return inside & (p[:, 0] >= self.x0) & (p[:, 0] <= self.x1)

    def contains(self, points) -> bool:
        """Whether every point (k, 3) lies inside the prism (the casts' precondition)."""
        p = _one_origin(points)
        if p is None:
            p = np.reshape(points, (-1, 3))
            if len(p) > 1 and (p == p[0]).all():  # the rays share one origin
                p = p[:1]
        return bool(np.all(self.inside(p)))


def _one_origin(origins):
    """The (1, 3) origin of rays that share one by broadcasting (a camera's `np.broadcast_to`: zero strides on the
    leading axes), else None; no pass over the broadcast array."""
    o = np.asarray(origins)
    if o.ndim >= 2 and o.size and o.shape[-1] == 3 and not any(o.strides[:-1]):
        return o[(0,) * (o.ndim - 1)][None]
    return None


class HeightfieldCaster:
    """Casts rays against a `Heightfield` and oriented boxes (`boxes_array`): `cast(origins, dirs, surface, boxes)`
    returns t_hit (inf where nothing is hit). The ray and result buffers are kept between calls of one size (an
    array the launcher has seen is not set again: `soil_mpm.launch`)."""

    def __init__(self):
        from soil_mpm import runtime
        rt = runtime.init()  # the running Taichi (the soil's), or a new one with the environment's settings
        self._k = _cast_kernel(bool(rt["serial_loops"]))[1]
        # a few rays (the lidar's) on the calling thread: waking the thread pool costs more than they do
        self._k_small = _cast_kernel(True)[1]
        self._no_boxes = np.zeros((1, 16), np.float32)
        self._no_prism = np.zeros((1, 3), np.float32)
        self._buf: dict = {}

    def cast(self, origins, dirs, surface, boxes=None, prism=None) -> np.ndarray:
        """t_hit of the rays against the surface, the boxes and, given, the inside of the prism (every origin must
        lie inside it: `DriftPrism.contains`)."""
        shape = np.shape(origins)[:-1]
        n = int(np.prod(shape))
        buf = self._buf.get(n)
        if buf is None:
            buf = self._buf[n] = (np.empty((n, 6), np.float32), np.empty(n, np.float32))
        rays, out = buf
        one = _one_origin(origins)
        rays[:, :3] = np.reshape(origins, (n, 3)) if one is None else one
        rays[:, 3:] = np.reshape(dirs, (n, 3))
        nb = 0 if boxes is None else len(boxes)
        bx = self._no_boxes if nb == 0 else np.ascontiguousarray(boxes, dtype=np.float32)
        if bx.ndim != 2 or bx.shape[1] != 16:
            raise ValueError(f"HeightfieldCaster: boxes must be (n, 16) rows of `boxes_array`, got {bx.shape}")
        if n:
            pl = self._no_prism if prism is None else prism.planes
            (self._k if n > SMALL else self._k_small)(rays, surface.h, surface.hc, surface.xs, surface.ys, bx, nb,
                                                     surface.hmax, pl, 0 if prism is None else len(pl),
                                                     0.0 if prism is None else prism.x0,
                                                     0.0 if prism is None else prism.x1, out)
        return np.where(out >= NO_HIT, np.float32(np.inf), out).reshape(shape)
