"""Memoised lookups in Taichi's Python front-end (compile time only; what is compiled is unchanged).

Every solver instance is a new template instantiation of its kernels (``self`` is a template
argument), so each one runs Taichi's Python front-end (source -> AST -> Taichi IR) again, even when
the offline cache then holds the compiled code. Profiled on a repose slab (py-spy, taichi 1.7.4),
most of that front-end time went to two lookups that do not depend on the instance:

* ``ASTTransformerContext.get_pos_info``: the "File ..., line ..." source excerpt with a caret line,
  formatted by ``textwrap`` for *every* name, call and loop node (it becomes the IR's debug info), and
  again for every unrolled iteration of a ``ti.static`` loop and every inlined ``ti.func`` call:
  46 % of the front-end;
* ``getsourcelines`` of each ``ti.func`` at every inlined call: 9 %.

Both are pure functions of their inputs; :func:`install` memoises them, keyed on everything the
original reads (the file, the line offset and indent, the function's name, the node's class and
position, and the source lines it covers), so every string Taichi builds is the same, error messages
included. Measured on that slab (3 solvers built and stepped in one process, warm offline cache,
CPU time per solver): 22.6-27.5 s without, 10.5-12.2 s with.

Installed by :func:`soil_mpm.runtime.init`; ``LHD_TI_FRONTEND_MEMO=0`` leaves Taichi untouched. On a
Taichi whose internals differ (the patched names missing) it does nothing.
"""
from __future__ import annotations

import os

#: set by tests: every memo hit is checked against the original function (a key that misses an input
#: of the original would show as a mismatch)
CHECK = False
_installed = False


def _pos_key(ctx, node) -> tuple:
    body = getattr(node, "body", None)
    end = getattr(node, "end_lineno", None) or node.lineno
    first_body_line = body[0].lineno if isinstance(body, list) and body and hasattr(body[0], "lineno") else None
    return (ctx.file, ctx.lineno_offset, ctx.indent, ctx.func.func.__name__, node.__class__.__name__,
            node.lineno, node.col_offset, end, getattr(node, "end_col_offset", None), first_body_line,
            tuple(ctx.src[node.lineno - 1:end]))


def install() -> bool:
    """Memoise the two lookups (once per process). Returns whether the memo is active."""
    global _installed
    if _installed:
        return True
    if os.environ.get("LHD_TI_FRONTEND_MEMO", "1") == "0":
        return False
    try:
        from taichi.lang import kernel_impl
        from taichi.lang.ast import ast_transformer_utils
        ctx_cls = ast_transformer_utils.ASTTransformerContext
        orig_pos, orig_src = ctx_cls.get_pos_info, kernel_impl.getsourcelines
    except (ImportError, AttributeError):  # another Taichi: leave it as it is
        return False
    pos_memo: dict = {}
    src_memo: dict = {}

    def get_pos_info(self, node):
        key = _pos_key(self, node)
        s = pos_memo.get(key)
        if s is None:
            s = pos_memo[key] = orig_pos(self, node)
        elif CHECK and s != orig_pos(self, node):
            raise AssertionError(f"taichi_frontend: memoised position info differs at {key[:8]}")
        return s

    def getsourcelines(obj):
        key = getattr(obj, "__code__", None) or obj
        hit = src_memo.get(key)
        if hit is None:
            lines, start = orig_src(obj)
            hit = src_memo[key] = (tuple(lines), start)
        return list(hit[0]), hit[1]

    ctx_cls.get_pos_info = get_pos_info
    kernel_impl.getsourcelines = getsourcelines
    _installed = True
    return True
