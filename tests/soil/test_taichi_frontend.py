"""soil_mpm/taichi_frontend.py: the memoised front-end lookups give Taichi the strings it would have built
(every memo hit checked against the original while a solver compiles), and compile errors still name the
kernel's file and line."""
import pytest
import taichi as ti

from soil_mpm import runtime, taichi_frontend


@pytest.fixture
def checked(monkeypatch):
    runtime.init()
    if not taichi_frontend.install():
        pytest.skip("LHD_TI_FRONTEND_MEMO=0 or a Taichi without the patched internals")
    monkeypatch.setattr(taichi_frontend, "CHECK", True)


def test_memo_hits_equal_the_original_strings_across_instances(checked):
    from taichi.lang.ast import ast_transformer_utils as u
    calls = []
    orig = u.ASTTransformerContext.get_pos_info

    def counting(self, node):
        calls.append(1)
        return orig(self, node)
    u.ASTTransformerContext.get_pos_info = counting
    try:
        @ti.func
        def twice(v):
            return 2.0 * v

        @ti.data_oriented
        class Probe:
            def __init__(self):
                self.x = ti.field(ti.f32, shape=(4, 3))

            @ti.kernel
            def fill(self):
                for i in range(4):
                    for k in ti.static(range(3)):  # unrolled: the same nodes three times
                        self.x[i, k] = twice(ti.cast(i + k, ti.f32))

        for _ in range(2):  # two instances: two front-end passes over the same source
            p = Probe()
            p.fill()
            assert p.x.to_numpy()[3].tolist() == [6.0, 8.0, 10.0]
    finally:
        u.ASTTransformerContext.get_pos_info = orig
    assert calls  # the patched lookup ran (and CHECK compared each hit with the original)


def test_a_compile_error_still_names_the_file_and_line(checked):
    @ti.kernel
    def broken() -> ti.f32:
        return undefined_name_here  # noqa: F821

    with pytest.raises(ti.TaichiCompilationError) as e:
        broken()
    assert "test_taichi_frontend.py" in str(e.value) and "undefined_name_here" in str(e.value)
