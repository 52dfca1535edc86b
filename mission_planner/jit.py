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
"""

from __future__ import annotations

from numba import njit

HOT = {"cache": True, "nogil": True, "_nrt": False}  # `hot`'s njit options


def hot(**options):
    """njit(cache=True, nogil=True, without NRT) with `options` (e.g. error_model) on top."""
    return njit(**HOT, **options)
