"""The mirror stage's compile time: its callees are optimised once, in the kernel that calls them.

numba compiles an ``@njit`` function called from another one as a library of its own, runs
LLVM's full module pipeline (-O3) on it, emits its machine code, and then links that library's
IR into the caller, where the caller's module pipeline optimises it all again (and emits it
again) -- at every level of the call tree. The stage's kernels are up to five levels deep (the
detection kernels call the steps, which call the geometry, which calls the sorts and ray
tests), so most of the stage's first-run compile went into re-optimising IR already optimised
below (``benchmarks/bench_coldstart.py --per-kernel``; issue 17).

A function compiled *inside* another compilation is only ever linked into its caller: its own
machine code runs only if Python calls it with the same argument types later (tests do; the
stage's run does not: the kernels it calls from Python are compiled from Python). For such a
library of the mirror stage :func:`install` skips the module pipeline (the function-level
simplification numba runs on every function as it is added stays); the kernel called from
Python runs the full pipeline once over everything it links, as before. The machine code that
runs is therefore optimised as before (-O3 over the linked module, inlining included); LLVM
keeps IEEE semantics without fast-math flags (the stage has none), so the results are bit for
bit the same (``benchmarks/golden_mirror.py``). A helper called directly from Python after it
was compiled inside a kernel (a test) runs its function-simplified code, correct but slower.

And numba specialises a callee on the *values* of constant arguments: ``append(st, k,
INNER_HI, obs)`` with the module constant INNER_HI is typed ``Literal[int](1)``, so the same
helper was compiled once per constant it is called with and once more for a variable (its whole
call tree again each time: ``trace_ray`` three times, ``nearest_crossings`` three, ...). For the
stage's functions called from its kernels :func:`install` types such a call with the constants'
plain types first (an int64, a bool, a tuple of them), as numba does for ``@overload``
implementations, and falls back to the literal types only where the callee does not type
without them; LLVM still propagates the constant where it inlines the call.

``MIRROR_PRE_FULL_OPT=1`` in the environment turns this off (numba's behaviour, for
comparisons; read at import). Only compilations of ``mirror_pre`` functions are affected;
numba's own and mcl's kernels are compiled as numba does.
"""

from __future__ import annotations

import os

_installed = False
_stack: list[bool] = []  # per compilation in progress: is it one of this package's functions


def _ours(dispatcher) -> bool:
    mod = getattr(getattr(dispatcher, "py_func", None), "__module__", "") or ""
    return mod == __package__ or mod.startswith(__package__ + ".")


def _plain(ty):
    """``ty`` without literal types, inside named tuples too (numba's unliteral stops there)."""
    from numba.core import types

    if isinstance(ty, types.BaseNamedTuple):
        members = [_plain(t) for t in ty.types]
        if members != list(ty.types):
            return types.NamedTuple(members, ty.instance_class)
        return ty
    if isinstance(ty, types.BaseAnonymousTuple):
        return types.BaseTuple.from_types([_plain(t) for t in ty.types])
    return types.unliteral(ty)


def install() -> None:
    """Hook numba's compile events and its CPU code library (once per process)."""
    global _installed
    if _installed or os.environ.get("MIRROR_PRE_FULL_OPT", "") not in ("", "0"):
        return
    from numba.core import codegen, event

    class _Depth(event.Listener):
        def on_start(self, ev):
            _stack.append(_ours(ev.data.get("dispatcher")))

        def on_end(self, ev):
            _stack.pop()

    original = codegen.CPUCodeLibrary._optimize_final_module

    def _optimize_final_module(self):
        # a library finalized while one of our functions compiles inside another
        # compilation: it is linked into that caller, which optimises it
        if len(_stack) >= 2 and _stack[-1]:
            return None
        return original(self)

    from numba.core import dispatcher, errors

    literal_template = dispatcher.Dispatcher.get_call_template

    def get_call_template(self, args, kws):
        if _ours(self):
            plain = tuple(_plain(a) for a in args)
            plain_kws = {k: _plain(v) for k, v in kws.items()}
            if plain != tuple(args) or plain_kws != kws:
                try:
                    return literal_template(self, plain, plain_kws)
                except (errors.TypingError, errors.ForceLiteralArg):
                    pass  # the callee needs a constant (a tuple index, literally)
        return literal_template(self, args, kws)

    event.register("numba:compile", _Depth())
    codegen.CPUCodeLibrary._optimize_final_module = _optimize_final_module
    dispatcher.Dispatcher.get_call_template = get_call_template
    _installed = True


install()
