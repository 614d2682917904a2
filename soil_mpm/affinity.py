"""Taichi's CPU thread pool, one worker pinned to each core (Linux).

Why: Taichi's launcher hands every parallel loop to its pool and sleeps; the pool's workers sleep on a condition
variable between loops. When the launcher wakes them, Linux's wake-affine placement puts the woken workers on the
waker's core, and on this project's 2-core VMs the second core's worker then often never runs the loop: the first
worker takes both tasks one after the other. Measured 24 Dec (`docs/data/affinity/handoff.py`, .txt, two runs of
each): a loop of two tasks of about 210 us took 361-421 us of wall time unpinned (their CPU: 420-475 us), 231-254 us
pinned; of about 0.93 ms, 1.35-1.56 against 0.995-1.01 ms.
Pinning is the usual remedy (OpenMP's OMP_PROC_BIND); Taichi has no setting for it, so the workers are found from
outside: a short parallel burn on a pool of its own width, and the threads whose CPU time grew (the kernel's
per-thread counters in /proc/self/task/*/schedstat) are the workers. Which worker runs which task never changes a
result (the solver's loops write by task, and Taichi's tasks are the same whatever thread takes them), so the bits
are the same pinned or not (tests/soil/test_threads.py).

``LHD_TI_PIN_THREADS=0`` leaves the pool as it is. Off (a no-op) with one thread, where the solvers' loops run on the
calling thread (`runtime._serial_loops`), where the threads are not one for each allowed CPU, and off Linux.
"""
import os
import threading

#: the thread ids `pin_pool` pinned in this process, in CPU order
PINNED: list[int] = []

#: the burn's length per worker: long enough (about 1.4 ms, 4x and 16x on retries) that every worker takes part
_BURN_ITERS = 150_000


def _cpu_ns() -> dict[int, int]:
    """Each thread of this process: its time on a CPU so far, ns (Linux's schedstat)."""
    out = {}
    for t in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{t}/schedstat") as f:
                out[int(t)] = int(f.read().split()[0])
        except (OSError, ValueError, IndexError):
            continue
    return out


def enabled(threads: int) -> bool:
    """Whether `pin_pool` would pin: Linux, LHD_TI_PIN_THREADS not 0, and 2+ threads, one for each allowed CPU. With
    fewer threads than CPUs nothing is pinned: processes that each pinned to the first CPUs would leave the others
    idle."""
    env = os.environ.get("LHD_TI_PIN_THREADS", "1")
    if env not in ("0", "1"):
        raise ValueError(f"soil_mpm.affinity: LHD_TI_PIN_THREADS must be 0 or 1, got {env!r}")
    return (env == "1" and threads >= 2 and hasattr(os, "sched_setaffinity") and os.path.isdir("/proc/self/task")
            and len(os.sched_getaffinity(0)) == threads)


def burn_kernel(tasks: int):
    """A Taichi kernel burn(n) of one parallel loop of `tasks` tasks (one a worker), each n iterations of scalar
    arithmetic (about 9 ns each here): the probe of the pool's workers (and of docs/data/affinity/handoff.py)."""
    import taichi as ti
    acc = ti.field(ti.f32, shape=tasks)

    @ti.kernel
    def burn(n: ti.i32):
        ti.loop_config(block_dim=1, block_dim_adaptive=False)  # one task a worker
        for c in range(tasks):
            x = acc[c]
            for _ in range(n):
                x = ti.sin(x) * 0.5 + 0.25
            acc[c] = x

    return burn


def pin_pool(threads: int) -> list[int]:
    """Pin the running Taichi CPU runtime's `threads` pool workers one to each allowed CPU (in order). Call after
    ti.init(cpu_max_num_threads=threads). Returns the pinned thread ids ([] when `enabled` is false, or when the burn
    did not find `threads` workers: then nothing is pinned)."""
    if not enabled(threads):
        return []
    cpus = sorted(os.sched_getaffinity(0))
    burn = burn_kernel(threads)
    burn(1)
    me = threading.get_native_id()

    def grown(n: int) -> list[tuple[int, int]]:  # (CPU ns gained, thread id) over a burn of n, largest first
        t0 = _cpu_ns()
        burn(n)
        t1 = _cpu_ns()
        return sorted(((t1[t] - t0.get(t, 0), t) for t in t1 if t != me), reverse=True)

    def balanced(top: list[tuple[int, int]]) -> bool:  # each took about one task (a worker that took two, or a
        return len(top) == threads and top[-1][0] > 0.3 * top[0][0]  # thread that only woke, fails this)

    for attempt in range(4):  # a busy machine may leave a worker out of a burn: then a longer one
        n = _BURN_ITERS * 4 ** min(attempt, 2)
        top = grown(n)[:threads]
        if not balanced(top):
            continue
        workers = [t for _, t in top]
        try:
            for i, t in enumerate(workers):
                os.sched_setaffinity(t, {cpus[i % len(cpus)]})
        except OSError:  # a thread that has exited since (not a worker)
            workers = []
        # check: pinned, the same threads share a burn evenly; a thread that was busy by chance (one of Taichi's
        # own background threads) would not
        if workers and balanced([(d, t) for d, t in grown(n) if t in workers]):
            PINNED[:] = workers
            return workers
        for t in workers:  # undo and try again
            try:
                os.sched_setaffinity(t, set(cpus))
            except OSError:
                pass
    return []
