"""Direct kernel launches (soil_mpm/launch.py): the same bits as Taichi's normal call, and the direct path is really
taken after the first call of a signature."""
import numpy as np
import taichi as ti

from soil_mpm import launch
from soil_mpm.launch import fast

from test_pool import _run


@ti.data_oriented
class _Toy:
    def __init__(self):
        self.b = ti.Vector.field(3, ti.f64, shape=2)

    @ti.kernel
    def k(self, dt: ti.f32, n: ti.i32, rb: ti.types.ndarray(), flag: ti.template()):
        for e in range(2):
            if ti.static(flag):
                self.b[e][0] += dt * n + rb[e, 1]
            else:
                self.b[e][1] -= dt
            rb[e, 0] = self.b[e][0]

    @ti.kernel
    def k_ret(self) -> ti.f64:
        return self.b[0][0]


class _Counting:
    """Counts the calls that go through Taichi's normal path."""

    def __init__(self, bound):
        self.bound, self.calls = bound, 0
        self._primal, self._kernel_owner = bound._primal, bound._kernel_owner

    def __call__(self, *args):
        self.calls += 1
        return self.bound(*args)


def _toy_run(call, toy):
    toy.b.fill(0)
    rb = np.arange(6, dtype=np.float64).reshape(2, 3)
    for i in range(6):
        call(0.25, i, rb, i % 2 == 0)
    return toy.b.to_numpy(), rb


def test_direct_launch_equals_the_normal_call_for_each_argument_kind(solver):
    toy = _Toy()
    want = _toy_run(toy.k, toy)
    counting = _Counting(toy.k)
    f = fast(counting)
    got = _toy_run(f, toy)
    for a, b in zip(want, got):
        assert np.array_equal(a, b)
    # one normal call per signature (flag True / False), the other four launched directly
    assert counting.calls == 2 and len(f.cache) == 2 and all(v is not None for v in f.cache.values())
    # a non-contiguous array goes through the normal call (and still works)
    rb = np.zeros((3, 2)).T
    f(0.5, 1, rb, True)
    assert counting.calls == 3
    assert rb[0, 0] == toy.b.to_numpy()[0, 0]


def test_a_kept_launch_context_follows_the_array_objects(solver):
    """The direct path keeps one launch context per signature and sets an array argument again only when another
    array object comes: two arrays passed in turn each get the kernel's writes, as with the normal call."""
    toy = _Toy()
    runs = []
    for call in (toy.k, fast(toy.k)):
        toy.b.fill(0)
        a, b = np.zeros((2, 3)), np.ones((2, 3))
        for i in range(6):
            call(0.25, i, a if i % 3 else b, True)
        runs.append((toy.b.to_numpy(), a, b))
    for x, y in zip(*runs):
        assert np.array_equal(x, y)
    assert runs[1][1][0, 0] != 0 and runs[1][2][0, 0] != 1  # both arrays were written


def test_kernels_with_a_return_value_use_the_normal_call(solver):
    toy = _Toy()
    toy.b.fill(2.0)
    f = fast(toy.k_ret)
    assert f() == 2.0 and f() == 2.0  # the first call and the later ones: Taichi's normal call, its value returned
    assert list(f.cache.values()) == [None]


def test_a_dig_with_direct_launches_gives_the_normal_calls_bits(solver, block, monkeypatch):
    s = solver
    monkeypatch.setattr(launch, "ENABLED", False)
    s.reinit()
    normal = _run(s, block)
    monkeypatch.setattr(launch, "ENABLED", True)
    s.reinit()
    direct = _run(s, block)
    for a, b in zip(normal, direct):
        assert np.array_equal(a, b)
    # the dig's kernels went the direct way (an entry per signature, none refused)
    stepping = (s._fk_step,) if s.one_launch else (s._fk_p2g, s._fk_substep, s._fk_zone_update)
    for fk in stepping + (s._fk_readback, s._fk_tool_upload):
        assert fk.cache and all(v is not None for v in fk.cache.values())
    s.reinit()


def test_a_bad_one_launch_setting_is_named(monkeypatch):
    """LHD_SOIL_ONE_LAUNCH takes 0 or 1 (soil_mpm/step.py); anything else is refused before the solver allocates."""
    import pytest
    from soil_mpm.solver import MPMSolver
    monkeypatch.setenv("LHD_SOIL_ONE_LAUNCH", "yes")
    with pytest.raises(ValueError, match="LHD_SOIL_ONE_LAUNCH"):
        MPMSolver(1, 100)


def test_a_bad_step_task_count_is_named(monkeypatch):
    import pytest
    from soil_mpm.solver import MPMSolver
    monkeypatch.setenv("LHD_SOIL_STEP_TASKS", "0")
    with pytest.raises(ValueError, match="LHD_SOIL_STEP_TASKS"):
        MPMSolver(1, 100)
