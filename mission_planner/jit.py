"""How the package compiles its loops: `njit` (numba's, with the package's cache stamps) and `hot`, numba's njit
without its reference counting. Every module with compiled functions takes `njit` from here.

numba's on-disk cache is keyed, for each function, by the content of the file that defines it only
(`_SourceFileBackedLocatorMixin.get_source_stamp`, numba/core/caching.py). A compiled function holds the
machine code of whatever it inlines (`inline="always"`) or calls from other files, so after an edit of
`cost.leg_under` alone (a `git pull` into the editable install the README sets up) the A* scan of
`optimizers/dcastar_pso.py` kept the old terrain test from its cache while `cost.py`'s kernels had the new
one: seen in a copy of the package, the A* route unchanged with every dividing point counted under. So the
package's functions are cached under locators (`package_locators`) whose stamp is their own file's and, with
it, a digest of every file of the package that defines compiled code (`package_digest`): a change in any
recompiles them all, once.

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

import functools
import hashlib
from pathlib import Path

import numba
from numba.core import caching

PACKAGE = Path(__file__).resolve().parent


@functools.cache
def package_digest(root: Path = PACKAGE) -> str:
    """SHA-256 over the path and content of every .py file under `root` that defines compiled code (it names
    `njit` or `hot(`): what any cached function of the package may hold."""
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        data = path.read_bytes()
        if b"njit" in data or b"hot(" in data:
            h.update(path.relative_to(root).as_posix().encode() + b"\0" + hashlib.sha256(data).digest())
    return h.hexdigest()


def package_locators(root: Path) -> list[type]:
    """numba's file-backed cache locators (a NUMBA_CACHE_DIR, the __pycache__ beside the file, the user's cache
    directory), each for the files under `root` only and with `package_digest(root)` in its source stamp."""
    root = Path(root).resolve()

    def stamped(base: type) -> type:
        class Locator(base):
            package_root = root

            @classmethod
            def from_function(cls, py_func, py_file):
                try:
                    Path(py_file).resolve().relative_to(root)
                except (ValueError, OSError):
                    return None  # not this package's: numba's own locators
                return super().from_function(py_func, py_file)

            def get_source_stamp(self):
                return super().get_source_stamp(), package_digest(root)

        Locator.__name__ = Locator.__qualname__ = f"Package{base.__name__}"
        return Locator

    return [stamped(_numba_name(name)) for name in ("UserProvidedCacheLocator", "InTreeCacheLocator",
                                                    "UserWideCacheLocator")]


def _numba_name(name: str):
    """A class of numba.core.caching by its name (numba 0.68) or its older private one (a leading underscore)."""
    return getattr(caching, name, None) or getattr(caching, "_" + name)


def _install_package_locators() -> None:
    """Put the package's locators first in numba's list (`CacheImpl._locator_classes`, read when a function
    decorated with cache=True is created: so before any module of the package compiles, as each takes `njit`
    from here). Other packages' functions fall through to numba's own locators."""
    classes = _numba_name("CacheImpl")._locator_classes
    if not any(getattr(c, "package_root", None) == PACKAGE for c in classes):
        classes[:0] = package_locators(PACKAGE)


_install_package_locators()
njit = numba.njit

# `hot`'s njit options. The error model is numba's default, set so that it is not inherited (a division by zero
# raises in the python model; a caller of the numpy model would get inf or NaN instead).
HOT = {"cache": True, "nogil": True, "_nrt": False, "error_model": "python"}


def hot(**options):
    """njit(cache=True, nogil=True, without NRT, the python error model) with `options` (e.g.
    error_model="numpy") in their place."""
    return njit(**{**HOT, **options})
