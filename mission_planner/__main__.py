"""`python -m mission_planner` (and the `mission-planner` script): the CLI, with Ctrl-C at any moment, the
imports at start-up included, ending as `interrupted` on stderr and exit status 130, never a traceback.

Four things make a plain `except KeyboardInterrupt` around the CLI not enough, each seen under load:
- a KeyboardInterrupt raised inside a class body's `__set_name__` (numpy's `finfo` while numpy is
  imported) reaches us as a RuntimeError;
- after a KeyboardInterrupt was handled and `sys.exit(130)` called, CPython can still end the process
  by re-raising SIGINT at exit (status -2 instead of 130): `Py_RunMain` checks its "unhandled keyboard
  interrupt" flag after finalisation;
- nothing can be cleaned up wrongly while the modules are still being imported: no file is open yet;
- a KeyboardInterrupt raised where Python cannot propagate it (a weakref callback, `__del__`: e.g. the
  module-lock callback `_get_module_lock.<locals>.cb` in `importlib/_bootstrap.py` during a command's lazy
  import, seen in CI) is swallowed and handed to `sys.unraisablehook` (CPython `PyErr_WriteUnraisable`),
  which prints "Exception ignored" and lets the command run on to exit 0.
So while importing, the SIGINT handler ends the process itself; afterwards a handler records that the
signal came and raises KeyboardInterrupt as Python's own does (the commands' `finally` blocks remove
their temporary files as it propagates), and an unraisable hook delivers a swallowed one again, to the
code that runs next; whatever exception then arrives here ends the process with `os._exit(130)`, after
stdout and stderr are flushed, which leaves CPython no say in the status. Once the command has ended
(`_command_done`), SIGINT is ignored: a Ctrl-C during the interpreter's shutdown finds the work done, and
would otherwise kill the process (status -2) after the mission was written.

The command line also starts faster than a plain import would (each with the library source it relies on):
boto3 hidden from rasterio, numba's BLAS probe skipped, and cached kernels loaded without numba's
compile-only registries (`_without_boto3`, `_without_blas_probe`, `_then_cached_kernels_without_registries`)."""

import importlib.abc
import importlib.machinery
import os
import signal
import sys
import threading

_INTERRUPTED = 130
_sigint_seen = False
_AGAIN_S = 0.001  # a swallowed interrupt comes again this much later (`_redeliver_swallowed_interrupt`)


def _exit_interrupted(say: bool = True) -> None:
    for stream in (sys.stdout, sys.stderr):
        try:
            if say and stream is sys.stderr:
                stream.write("interrupted\n")
            stream.flush()
        except Exception:  # a closed or full stream: the status still says it
            pass
    os._exit(_INTERRUPTED)


def _on_sigint_while_importing(signum, frame) -> None:
    _exit_interrupted()


def _on_sigint(signum, frame) -> None:
    """SIGINT (and the SIGALRM that delivers a swallowed one again) raises KeyboardInterrupt, except inside
    the unraisable hook itself, where a raise would be lost too: then it comes again 1 ms later."""
    global _sigint_seen
    _sigint_seen = True
    if frame is not None and frame.f_code is _redeliver_swallowed_interrupt.__code__:
        signal.setitimer(signal.ITIMER_REAL, _AGAIN_S)
        return
    raise KeyboardInterrupt


def _redeliver_swallowed_interrupt(unraisable) -> None:
    """`sys.unraisablehook` while `_on_sigint` is the handler: a KeyboardInterrupt that could not propagate
    (raised inside a weakref callback or `__del__`) comes again 1 ms later as SIGALRM, whose handler is
    `_on_sigint`, in the code that runs then, where it can propagate (or, if again in such a place, once
    more). `_thread.interrupt_main` cannot do this: its SIGINT is handled before it returns, here
    (CPython checks pending signals after a call). Anything else goes to Python's own hook."""
    if (issubclass(unraisable.exc_type, KeyboardInterrupt)
            and threading.current_thread() is threading.main_thread()):
        signal.signal(signal.SIGALRM, _on_sigint)
        signal.setitimer(signal.ITIMER_REAL, _AGAIN_S)
        return
    sys.__unraisablehook__(unraisable)


def _handle_interrupts() -> None:
    """From here on SIGINT raises KeyboardInterrupt, and is never lost in a place that swallows it."""
    signal.signal(signal.SIGINT, _on_sigint)
    sys.unraisablehook = _redeliver_swallowed_interrupt


def _without_boto3() -> None:
    """rasterio imports boto3 when it is installed (`rasterio/session.py`, at import: ~0.16 s, a third of
    `dem info`), only to hand AWS credentials to GDAL for s3:// datasets (`Session.cls_from_path` picks
    `AWSSession` for an s3 path, `DummySession` for a local one). Every raster this tool opens is a local
    file (`terrain.dem._check_path`; `dem fetch` downloads with urllib), so the command line hides boto3
    from rasterio: its import of boto3 fails fast and it keeps its DummySession, as without boto3."""
    if "boto3" not in sys.modules:
        sys.modules["boto3"] = None  # `import boto3` raises ImportError (importlib: None in sys.modules)


class _OnFirstImport(importlib.abc.MetaPathFinder):
    """A one-shot finder: when module `name` is first imported, its code runs as `around(exec_module, module)`
    (the loader's own `exec_module`, to call inside whatever `around` sets up); then it leaves `sys.meta_path`
    and the other finders find the module itself."""

    def __init__(self, name: str, around) -> None:
        self.name, self.around = name, around

    @classmethod
    def install(cls, name: str, around) -> None:
        if name not in sys.modules:
            sys.meta_path.insert(0, cls(name, around))

    def find_spec(self, name, path, target=None):
        if name != self.name:
            return None
        sys.meta_path.remove(self)
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        exec_module = spec.loader.exec_module
        spec.loader.exec_module = lambda module: self.around(exec_module, module)
        return spec


_BLAS = "scipy.linalg.cython_blas"


def _without_blas_probe(exec_module, module) -> None:
    """numba probes for BLAS when `numba.np.arraymath` is imported (`_HAVE_BLAS = _check_blas()`, at the first
    compiled call, cached or not: `numba/np/arraymath.py`, `numba/np/linalg.py` `ensure_blas`) by importing
    `scipy.linalg.cython_blas`, i.e. all of scipy.linalg: ~0.2 s of every command that plans or checks. The
    answer only picks np.correlate's / np.convolve's inner product (`_HAVE_BLAS`), which no kernel here calls;
    np.dot and np.linalg ask `ensure_blas` again when they are compiled. So while that one module runs, the
    command line makes the probe fail fast; scipy.linalg stays importable before and after."""
    hide = _BLAS not in sys.modules
    if hide:
        sys.modules[_BLAS] = None  # `import` of it raises ImportError at once (None in sys.modules)
    try:
        exec_module(module)
    finally:
        if hide and sys.modules.get(_BLAS, 0) is None:
            del sys.modules[_BLAS]


def _then_cached_kernels_without_registries(exec_module, caching) -> None:
    """numba's `Cache.load_overload` (`numba/core/caching.py`) refreshes the target context before it loads a
    cached kernel: `BaseContext.refresh` (`numba/core/base.py`) imports and installs every lowering registry
    (`CPUContext.load_additional_registries`, `numba/core/cpu.py`: numba.np.arraymath, npyimpl, the typed
    containers, ...) and the typing context's, ~0.15-0.3 s at a command's first kernel. Only compiling
    needs them, and compiling refreshes both contexts itself (`CompilerBase.__init__`,
    `numba/core/compiler.py`). Rebuilding a cached kernel (`CompileResult._rebuild`: unserialise the
    library, `get_executable`, its `reload_init`s) needs only NRT initialised (`rtsys.initialize`, the first
    line of `load_additional_registries`). So once `numba.core.caching` has run, the command line's
    `Cache.load_overload` initialises NRT and loads; a kernel not in the cache compiles as before, and the first
    such miss says so on a terminal (`_say_compiling`). Where numba's `Cache` is not shaped so (another numba),
    it is left as it is."""
    exec_module(caching)
    cache = getattr(caching, "Cache", None)
    if cache is None or not all(hasattr(cache, a) for a in ("load_overload", "_load_overload",
                                                             "_guard_against_spurious_io_errors")):
        return
    from numba.core.runtime import rtsys

    def load_overload(self, sig, target_context):
        rtsys.initialize(target_context)  # what loading needs of `target_context.refresh()`
        loaded = None  # stays None where the `with` swallows an I/O error: the kernel compiles (numba's fallback)
        with self._guard_against_spurious_io_errors():
            loaded = self._load_overload(sig, target_context)
        if loaded is None:
            _say_compiling()
        return loaded

    cache.load_overload = load_overload


COMPILING_NOTE = ("note: compiling the planner's kernels for this machine: once after an install or an upgrade, "
                  "a minute or two; later runs load them from numba's cache")
_compiling_said = False


def _say_compiling() -> None:
    """A kernel is not in numba's cache and compiles now (a fresh install's first plan: ~80 s of silence on a 2-core
    VM otherwise): said once, on stderr when it is a terminal (as the progress bars; a pipe's reader gets the
    command's own lines only)."""
    global _compiling_said
    if _compiling_said:
        return
    _compiling_said = True
    try:
        if sys.stderr.isatty():
            sys.stderr.write(COMPILING_NOTE + "\n")
            sys.stderr.flush()
    except Exception:  # a closed stream: nothing to tell
        pass


def _command_done() -> None:
    """The command has ended (its files written or not, its status set): a Ctrl-C from here on, while the
    interpreter shuts down (joining the swarm's threads, finalising modules), finds nothing to interrupt.
    Left to Python it would raise KeyboardInterrupt into the shutdown or, once finalisation has put
    SIGINT back to its default (`_PySignal_Fini`, CPython `Modules/signalmodule.c`), kill the process
    (status -2, nothing said) with the mission already written. SIG_IGN is the one handler finalisation
    leaves in place, and a signal already pending is dropped under it (`_PyErr_CheckSignalsTstate`)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if signal.getsignal(signal.SIGALRM) is _on_sigint:  # a swallowed interrupt's second delivery
        signal.signal(signal.SIGALRM, signal.SIG_IGN)


def run() -> None:
    """Import the CLI (click, numpy, the commands' modules: most of a short command's time) and run it."""
    _without_boto3()
    _OnFirstImport.install("numba.np.arraymath", _without_blas_probe)
    _OnFirstImport.install("numba.core.caching", _then_cached_kernels_without_registries)
    ours = signal.getsignal(signal.SIGINT) is signal.default_int_handler  # SIG_IGN (a background job) is kept
    if ours:
        signal.signal(signal.SIGINT, _on_sigint_while_importing)
    from mission_planner.cli import main
    if ours:
        _handle_interrupts()
    try:
        _run_main(main, ours)
    except KeyboardInterrupt:  # one that came while the command was ending (`_run_main`'s handlers)
        _exit_interrupted()


def _run_main(main, ours: bool) -> None:
    try:
        try:
            main()
        finally:  # a swallowed interrupt's second delivery (`_redeliver_swallowed_interrupt`) not yet due
            signal.setitimer(signal.ITIMER_REAL, 0)
    except KeyboardInterrupt:  # before or after the root group's own handler (parsing, click's exit)
        _exit_interrupted()
    except SystemExit as exc:
        if exc.code == _INTERRUPTED:  # the root group said `interrupted` already
            _exit_interrupted(say=False)
        if _sigint_seen and exc.code not in (0, None):
            _exit_interrupted()
        raise
    except BaseException:
        if _sigint_seen:  # a KeyboardInterrupt that came out as another exception
            _exit_interrupted()
        raise
    finally:  # reached only where the command ended with its own status (`_exit_interrupted` never returns)
        if ours:
            _command_done()


if __name__ == "__main__":
    run()
