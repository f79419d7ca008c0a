"""Calling a compiled kernel from a hot Python loop without numba's per-call type dispatch.

numba resolves the types of a call's arguments on every call.  For arrays and scalars it has a fast path;
NamedTuples (the named structures the kernels take instead of flat parameter vectors) go through the
generic, slow one, which costs more than the kernel itself.  ``entry_point`` resolves the types once and
returns the compiled function's own entry, which unboxes the same arguments natively.  It performs no type
check, so it is only for call sites that pass arguments of exactly the types it was made for (the plants'
loops and the controller's ``compute_into``, whose arrays they own).
"""

from __future__ import annotations

import numba


def entry_point(dispatcher, *args):
    """The compiled entry of ``dispatcher`` for the types of ``args`` (compiled, or loaded from the on-disk
    cache, if needed)."""
    sig = tuple(numba.typeof(a) for a in args)
    if sig not in dispatcher.overloads:
        dispatcher.compile(sig)
    return dispatcher.overloads[sig].entry_point
