# `taichi` as Quadrants for this process (an experiment, not project code): Quadrants from /tmp/qdpkg (pip install
# --target /tmp/qdpkg --no-deps quadrants==1.3.3; then dill, cffi, colorama), the project's launcher shortcuts into
# Taichi's internals off, and loop_config's block_dim_adaptive (Taichi 1.7 only) dropped.
import functools as _ft
import importlib as _il
import os as _os
import sys as _sys
_sys.path.insert(0, "/tmp/qdpkg")
_os.environ["LHD_TI_FAST_LAUNCH"] = "0"
_os.environ["LHD_TI_FRONTEND_MEMO"] = "0"
import quadrants as _qd  # noqa: E402
for _sub in ("lang", "lang.field", "lang.impl", "lang.util", "lang.kernel_impl", "lang.misc", "types", "types.utils"):
    _il.import_module("quadrants." + _sub)
_lc = _qd.loop_config


@_ft.wraps(_lc)
def _loop_config(*, block_dim_adaptive=None, **kw):
    return _lc(**kw)


_qd.loop_config = _loop_config
_sys.modules["quadrants.lang.misc"].loop_config = _loop_config
_sys.modules["taichi"] = _qd
for _n, _m in list(_sys.modules.items()):
    if _n.startswith("quadrants."):
        _sys.modules["taichi." + _n[len("quadrants."):]] = _m
