"""Cost of a Taichi CPU launch with one parallel loop of two trivial tasks (par), two such loops (par2), and a
serialised loop (ser): python dispatch.py THREADS (eighth sitting, 24 Dec)."""
import time, taichi as ti, sys
ti.init(arch=ti.cpu, cpu_max_num_threads=int(sys.argv[1]), offline_cache=False, log_level=ti.WARN)
a = ti.field(ti.f32, 64)
@ti.kernel
def par():
    ti.loop_config(block_dim=1, block_dim_adaptive=False)
    for i in range(2):
        a[i] += 1.0
@ti.kernel
def par2():
    ti.loop_config(block_dim=1, block_dim_adaptive=False)
    for i in range(2):
        a[i] += 1.0
    ti.loop_config(block_dim=1, block_dim_adaptive=False)
    for i in range(2):
        a[i+2] += 1.0
@ti.kernel
def ser():
    ti.loop_config(serialize=True)
    for i in range(2):
        a[i] += 1.0
for f in (par, par2, ser):
    f(); ti.sync()
    for rep in range(3):
        t = time.perf_counter()
        for _ in range(2000): f()
        ti.sync()
        print(f.__name__, round((time.perf_counter() - t) / 2000 * 1e6, 1), "us")
