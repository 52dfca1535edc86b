"""How the package compiles its hot loops: `hot`, numba's njit without its reference counting.

numba counts references to every array a compiled function holds (its runtime, NRT) and relies on an
LLVM pass to delete the counting it can prove useless. That pass works block by block: an array handed
to an inlined helper that has a loop or a branch inside (`cost.leg_inside` and its kind) keeps an
NRT_incref/NRT_decref pair per array per call, an atomic add and a call each (numba issues #2345 and
#2350; the maintainers' answer there is `_nrt=False`). In `cost._segment_kernel` they were ~40 ns of a
segment's ~250 ns, paid even where the helper returned at once (no threats): a loop of 20 000 early
returns took 1.0 ms with the counting and 0.003 ms without.

A function compiled by `hot` has no runtime: it may not allocate an array or return one, so each kernel
is written as a body (`hot`, every array it needs passed in, scratch included) and, where it needs
scratch, a thin njit wrapper that allocates it and calls the body once. The figures are the same, bit
for bit (the arithmetic is untouched; tested throughout the suite).

Whatever a `hot` function calls and numba does not inline is `hot` too. numba compiles a callee under the
flags of the first caller that needs it, for the options the callee leaves unset (`Flags.inherit_if_not_set`
in numba/core/cpu.py: "nrt", "error_model", "fastmath"), so a plain njit callee gets the runtime or not, and
one error model or the other, by which caller compiled it first in that cache. A plain callee that
allocated (airspace's np.sort) failed to compile in a fresh install's first plan, where `_astar_body` came
first, and compiled where a zone's plain caller had come first (tested: tests/test_cost.py, the hot
kernels' callees). `hot` sets both, so its functions compile the same whoever calls them.
"""

from __future__ import annotations

from numba import njit

# `hot`'s njit options. The error model is numba's default, set so that it is not inherited (a division by zero
# raises in the python model; a caller of the numpy model would get inf or NaN instead).
HOT = {"cache": True, "nogil": True, "_nrt": False, "error_model": "python"}


def hot(**options):
    """njit(cache=True, nogil=True, without NRT, the python error model) with `options` (e.g.
    error_model="numpy") in their place."""
    return njit(**{**HOT, **options})
