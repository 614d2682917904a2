"""Kernel launches without Taichi's per-call Python overhead (the same compiled kernel, the same arguments, the same
bits).

A call of a ``@ti.kernel`` method of a ``ti.data_oriented`` object costs about 40–70 µs of Python on the project's
2-core machines (Taichi 1.7.4, measured 18 Dec: the template mapper extracts a key from every argument,
``Kernel.launch_kernel`` walks the arguments through a generic setter and asks the program for the compiled kernel
again), against about 4 µs for the launch itself. The solver launches 5–6 kernels a soil step, 8 soil steps a
control step, so that overhead was about 2 ms of a control step. ``FastKernel`` does the generic work once per
call signature (the template arguments' values, the other arguments' kinds) and then launches the compiled kernel
directly, as Taichi's own ``Kernel.launch_kernel`` does after its look-ups: ``t_kernel.make_launch_context()``,
one setter per argument, ``prog.launch_kernel``. Anything it does not handle (keyword arguments, return values,
``print`` in a kernel, vector-element or non-contiguous arrays) goes through Taichi's normal call, and so does
every first call of a signature (compilation, Taichi's argument checks). A new Taichi program (``ti.init``
again) empties the cache. ``LHD_TI_FAST_LAUNCH=0`` turns it off.

Built against Taichi 1.7.x internals (``Kernel.launch_kernel``, ``Kernel.ensure_compiled``); the soil tests run
with it on, and ``tests/soil/test_launch.py`` compares it with the normal call kernel by kernel.
"""
from __future__ import annotations

import os

import numpy as np

ENABLED = os.environ.get("LHD_TI_FAST_LAUNCH", "1") != "0"


class FastKernel:
    """A bound kernel of a data-oriented object (``obj.k_name``), called with positional arguments as the kernel
    itself; after the first call of each signature it launches the compiled kernel directly."""

    __slots__ = ("bound", "kernel", "owner", "templates", "cache", "prog")

    def __init__(self, bound):
        self.bound = bound
        self.kernel = getattr(bound, "_primal", None)
        self.owner = getattr(bound, "_kernel_owner", None)
        self.cache = {}
        self.prog = None
        self.templates = None
        if self.kernel is not None and self.owner is not None:
            from taichi.types import template
            # positions in the call's argument tuple (the owner excluded) of the template arguments
            self.templates = tuple(i - 1 for i, a in enumerate(self.kernel.arguments)
                                   if i > 0 and isinstance(a.annotation, template))

    def _prepare(self, args):
        """Taichi's normal call (it compiles if need be and launches), then the direct launch for args' signature:
        ((t_kernel, compiled kernel, [(setter kind, argument index, position in args)]) or None, the call's value)."""
        from taichi.lang import impl
        from taichi.types import ndarray_type, primitive_types, template
        from taichi.types.utils import is_signed
        from taichi.lang.util import cook_dtype

        ret = self.bound(*args)
        k = self.kernel
        full = (self.owner,) + args
        if k.return_type is not None or k.has_print or len(full) != len(k.arguments):
            return None, ret
        setters = []
        slot = 0
        for pos, (a, v) in enumerate(zip(k.arguments[1:], args)):
            ann = a.annotation
            if isinstance(ann, template):
                continue
            idx = (slot,)
            slot += 1
            if id(ann) in primitive_types.real_type_ids and isinstance(v, (float, int, np.floating, np.integer)):
                setters.append(("f", idx, pos))
            elif id(ann) in primitive_types.integer_type_ids and isinstance(v, (int, np.integer)):
                setters.append(("i" if is_signed(cook_dtype(ann)) else "u", idx, pos))
            elif (isinstance(ann, ndarray_type.NdarrayType) and isinstance(v, np.ndarray)
                  and (ann.dtype is None or id(ann.dtype) in primitive_types.type_ids)):
                setters.append(("a", idx, pos))  # scalar elements: Taichi passes the whole shape
            else:
                return None, ret
        key = k.ensure_compiled(*full)
        t_kernel = k.compiled_kernels[key]
        prog = impl.get_runtime().prog
        return (t_kernel, prog.compile_kernel(prog.config(), prog.get_device_caps(), t_kernel), tuple(setters),
                [None, {}]), ret

    def _signature(self, args):
        sig = []
        for i, v in enumerate(args):
            if i in self.templates:
                sig.append(v if isinstance(v, (bool, int, float, str)) else id(v))
            elif isinstance(v, np.ndarray):
                sig.append((v.dtype.str, v.ndim))
            else:
                sig.append(type(v))
        return tuple(sig)

    def __call__(self, *args):
        if not ENABLED or self.templates is None:
            return self.bound(*args)
        prog = _runtime().prog
        if prog is not self.prog:  # a new Taichi program: what was compiled before is gone
            self.cache.clear()
            self.prog = prog
        sig = self._signature(args)
        entry = self.cache.get(sig, False)
        if entry is False:
            self.cache[sig], ret = self._prepare(args)  # this call has launched the kernel
            return ret
        if entry is None:
            return self.bound(*args)
        # One launch context per signature, kept: making one costs about 2 us, and setting an array argument
        # about 10 us (`v.ctypes.data` 5 of them), so an array already set in it is not set again when the same
        # array object (of the same shape) comes back: a numpy array's buffer never moves while it lives, and
        # `held` keeps it alive. Scalars are set every call.
        t_kernel, ckd, setters, held = entry
        ctx, arrays = held
        if ctx is None:
            ctx = held[0] = t_kernel.make_launch_context()
        for kind, idx, pos in setters:
            v = args[pos]
            if kind == "f":
                ctx.set_arg_float(idx, float(v))
            elif kind == "i":
                ctx.set_arg_int(idx, int(v))
            elif kind == "u":
                ctx.set_arg_uint(idx, int(v))
            else:
                last = arrays.get(pos)
                if last is not None and last[0] is v and last[1] == v.shape:
                    continue
                if not v.flags.c_contiguous:
                    return self.bound(*args)
                ctx.set_arg_external_array_with_shape(idx, int(v.ctypes.data), v.nbytes, v.shape, 0)
                arrays[pos] = (v, v.shape)
        prog.launch_kernel(ckd, ctx)
        return None


_get_runtime = None


def _runtime():
    """Taichi's runtime (``taichi.lang.impl.get_runtime()``), imported once."""
    global _get_runtime
    if _get_runtime is None:
        from taichi.lang import impl
        _get_runtime = impl.get_runtime
    return _get_runtime()


def fast(bound) -> FastKernel:
    """``FastKernel`` of a bound data-oriented kernel: ``fast(solver.k_readback)``."""
    return FastKernel(bound)
