import numpy as np
from lhd_taichi.raycast import Heightfield, HeightfieldCaster
from lhd_taichi.sensors import heightmap_grid, Scene, heightmap_mesh
rng = np.random.default_rng(5)
nx, ny, dx, x0, y0 = 60, 30, 0.32, 21.0, -4.5
h = rng.uniform(0.2, 4.0, (nx, ny))
xs, ys = heightmap_grid(h.shape, x0, y0, dx)
c = HeightfieldCaster()
empty = (np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint32))
bad_total = 0
for trial in range(10):
    n = 20000
    i, j = rng.integers(1, nx - 1, n), rng.integers(1, ny - 1, n)
    tx = np.where(rng.random(n) < 0.5, xs[i], xs[i] + rng.random(n) * dx)
    ty = np.where(rng.random(n) < 0.5, ys[j], ys[j] + rng.random(n) * dx)
    tgt = np.stack([tx, ty, np.zeros(n)], 1)
    scale = 10.0 ** rng.uniform(-7, 0, (n, 1))
    src = tgt + np.concatenate([rng.uniform(-1, 1, (n, 2)) * scale * 8, np.full((n, 1), 8.0)], 1)
    o = src.astype(np.float32); d = (tgt - src).astype(np.float32)
    t = c.cast(o, d, Heightfield(h, xs, ys))
    ref = Scene(empty, heightmap_mesh(h, x0, y0, dx), None).cast(o, d, with_vehicle=False)
    hit, hr = np.isfinite(t), np.isfinite(ref)
    err = np.abs(t[hit & hr] - ref[hit & hr])
    bad = np.sum(hit != hr) + np.sum(err > 2e-5 + 2e-6 * ref[hit & hr])
    bad_total += bad
    if bad: print("trial", trial, "hit mismatch", np.sum(hit != hr), "caster-only-miss", np.sum(~hit & hr), "err", err.max())
print("near-vertical rays at grid lines: mismatches", bad_total)
bad = np.flatnonzero(~np.isfinite(t) & np.isfinite(ref))[:6]
for b in bad:
    print("o", o[b], "d", d[b], "cell", (o[b,0]-xs[0])/dx, (o[b,1]-ys[0])/dx, "tgt cell", (tgt[b,0]-xs[0])/dx, (tgt[b,1]-ys[0])/dx, "ref t", ref[b])
