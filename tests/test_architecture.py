"""The architecture contract (docs/design.md), enforced: the layers of pyproject.toml's
[tool.importlinter] (import-linter, PyPI), no import cycle between any two modules, and no package
attribute that shadows one of its own submodules (`mission_planner.sitl.fly` was once a function until
`mission_planner/sitl/fly.py` was imported, then the module)."""

from __future__ import annotations

import importlib
import os
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _need(module: str) -> None:
    if not os.environ.get("CI"):  # under CI a missing test extra is a failure, not a skip
        pytest.importorskip(module, reason=f"{module} is not installed (pip install -e '.[test]')")


def test_layers_hold() -> None:
    _need("importlinter")
    r = subprocess.run([sys.executable, "-c", "from importlinter.cli import lint_imports_command; "
                        "lint_imports_command()"], cwd=ROOT, capture_output=True, text=True, timeout=120,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert r.returncode == 0 and "1 kept, 0 broken" in r.stdout, r.stdout + r.stderr


def test_no_import_cycle_between_modules() -> None:
    _need("grimp")
    import grimp

    graph = grimp.build_graph("mission_planner")
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph.find_modules_directly_imported_by(v):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for module in sorted(graph.modules):
        if module not in index:
            visit(module)
    assert cycles == []


def test_no_package_attribute_shadows_a_submodule() -> None:
    import mission_planner

    clashes = []
    for info in pkgutil.walk_packages(mission_planner.__path__, "mission_planner."):
        if not info.ispkg:
            continue
        package = importlib.import_module(info.name)
        for sub in pkgutil.iter_modules(package.__path__):
            attr = getattr(package, sub.name, None)
            if attr is not None and attr is not sys.modules.get(f"{info.name}.{sub.name}"):
                clashes.append(f"{info.name}.{sub.name} is a {type(attr).__name__}, not the submodule")
    assert clashes == []


def test_every_public_exception_lives_in_errors_with_a_status_and_a_reason() -> None:
    import inspect

    import mission_planner
    from mission_planner import errors

    elsewhere = []
    for info in pkgutil.walk_packages(mission_planner.__path__, "mission_planner."):
        module = importlib.import_module(info.name)
        for name, obj in vars(module).items():
            if inspect.isclass(obj) and issubclass(obj, BaseException) and obj.__module__ == info.name \
                    and not name.startswith("_") and info.name != "mission_planner.errors":
                elsewhere.append(f"{info.name}.{name}")
    assert elsewhere == []
    classes = [c for c in vars(errors).values() if inspect.isclass(c) and issubclass(c, errors.MissionPlannerError)]
    assert len(classes) >= 10
    for cls in classes:
        assert cls.exit_code in errors.EXIT_STATUSES and cls.reason and cls.__doc__, cls
    assert {c.exit_code for c in classes} == {1, 2, 3, 130}


def test_the_exit_status_table_is_in_help_and_readme() -> None:
    from click.testing import CliRunner

    from mission_planner.cli import main
    from mission_planner.errors import EXIT_STATUSES

    shown = CliRunner().invoke(main, ["--help"]).output
    readme = (ROOT / "README.md").read_text()
    assert "Exit status:" in shown and "## Exit status" in readme
    for code, text in EXIT_STATUSES.items():
        assert f"{code:>3}  {text}" in shown
        assert f"| {code} |" in readme


def test_help_loads_neither_numba_nor_rasterio_nor_pymavlink() -> None:
    """`mission-planner --help` stays light (the heavy imports happen inside the commands)."""
    code = ("import sys\nfrom click.testing import CliRunner\nfrom mission_planner.cli import main\n"
            "assert CliRunner().invoke(main, ['--help']).exit_code == 0\n"
            "print(sorted(m for m in ('numba', 'rasterio', 'pymavlink', 'matplotlib', 'scipy') if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert r.returncode == 0 and r.stdout.strip() == "[]", r.stdout + r.stderr


def test_the_command_line_opens_rasters_without_importing_boto3(tmp_path) -> None:
    """rasterio imports boto3 at import when installed (~0.16 s of `dem info`) only for s3:// datasets;
    the command line hides it (`__main__._without_boto3`) and still reads a GeoTIFF and the built-in DEM."""
    pytest.importorskip("boto3", reason="boto3 is not installed: rasterio would not import it anyway")
    import numpy as np
    import rasterio
    from rasterio.transform import from_origin

    tif = tmp_path / "t.tif"
    with rasterio.open(tif, "w", driver="GTiff", width=8, height=8, count=1, dtype="float32", crs="EPSG:4326",
                       transform=from_origin(10.0, 50.0, 0.001, 0.001)) as ds:
        ds.write(np.full((1, 8, 8), 321.0, dtype=np.float32))
    code = ("import sys\nfrom mission_planner.__main__ import run\nsys.argv = ['mission-planner', 'dem', 'info', "
            f"{str(tif)!r}]\ntry:\n    run()\nfinally:\n"
            "    print('boto3 loaded:', sys.modules.get('boto3') is not None)")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert r.returncode == 0, r.stdout + r.stderr
    assert "321.0 .. 321.0 m" in r.stdout and r.stdout.strip().endswith("boto3 loaded: False"), r.stdout


def _plan_on_the_command_line(out, flags: list[str], then: str) -> subprocess.CompletedProcess:
    """`mission-planner plan examples/jacksboro.toml -o out flags...` through `__main__.run` in a fresh
    Python (its exit status 0 or 1 asserted there), then the code `then` in the same process; asserts
    the process ended 0."""
    code = ("import sys\nfrom mission_planner.__main__ import run\n"
            f"sys.argv = ['mission-planner', 'plan', {str(ROOT / 'examples' / 'jacksboro.toml')!r}, '-o', "
            f"{str(out)!r}, *{flags!r}]\n"
            "try:\n    run()\nexcept SystemExit as exc:\n    assert exc.code in (0, 1), exc.code\n" + then)
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=600,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert r.returncode == 0, r.stdout + r.stderr
    return r


def test_the_command_line_skips_numbas_blas_probe_and_keeps_scipy_and_np_dot(tmp_path) -> None:
    """numba imports all of scipy.linalg to probe for BLAS when its array functions load (~0.2 s); the command
    line makes that one probe fail (`__main__._without_blas_probe`): a plan is written without scipy.linalg
    loaded, and afterwards scipy.linalg imports and numba still compiles np.dot (it asks for BLAS itself)."""
    out = tmp_path / "j.plan"
    r = _plan_on_the_command_line(out, ["--iterations", "3", "--allow-infeasible"], then=(
        "print('linalg loaded:', 'scipy.linalg' in sys.modules)\n"
        "import numba.np.arraymath\nprint('probe:', numba.np.arraymath._HAVE_BLAS)\n"
        "import numpy as np, scipy.linalg\nfrom numba import njit\n"
        "print('dot:', njit(lambda a, b: np.dot(a, b))(np.ones(3), np.ones(3)))\n"))
    assert out.exists()
    tail = r.stdout.strip().splitlines()[-3:]
    assert tail == ["linalg loaded: False", "probe: False", "dot: 3.0"], r.stdout + r.stderr


def _kernels_on_the_command_line(module_dir, cache_dir, tty: bool) -> tuple[str, str]:
    """`mission-planner --help` through `__main__.run` in a fresh Python (which installs its numba hooks), then two
    cached kernels of `module_dir`/kern_mod.py called, with NUMBA_CACHE_DIR `cache_dir` and stderr a terminal
    (`tty`) or a pipe: (stdout, stderr)."""
    import pty

    from mission_planner.__main__ import COMPILING_NOTE

    assert COMPILING_NOTE.startswith("note: compiling")
    code = ("import sys\nfrom mission_planner.__main__ import run\nsys.argv = ['mission-planner', '--help']\n"
            "try:\n    run()\nexcept SystemExit as exc:\n    assert exc.code in (0, None), exc.code\n"
            f"sys.path.insert(0, {str(module_dir)!r})\nimport kern_mod\n"
            "print('kernels:', kern_mod.f(1), kern_mod.g(2))\n")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "NUMBA_CACHE_DIR": str(cache_dir)}
    if not tty:
        r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300, env=env)
        assert r.returncode == 0, r.stdout + r.stderr
        return r.stdout, r.stderr
    master, slave = pty.openpty()
    p = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.PIPE, stderr=slave, env=env)
    os.close(slave)
    err = b""
    while True:
        try:
            chunk = os.read(master, 4096)
        except OSError:  # EIO: the child has closed the terminal
            break
        if not chunk:
            break
        err += chunk
    out = p.communicate(timeout=300)[0]
    os.close(master)
    assert p.returncode == 0, out + err
    return out.decode(), err.decode().replace("\r\n", "\n")


def test_a_kernel_compiled_on_the_command_line_says_so_once_on_a_terminal(tmp_path) -> None:
    """A fresh install's first plan compiles its kernels (~80 s on the 2-core VM) before any line of its own: the
    command line says so on a terminal, once however many kernels compile (`__main__._say_compiling`), not when
    they load from numba's cache, and not to a pipe (a script reads the command's own lines only)."""
    from mission_planner.__main__ import COMPILING_NOTE

    (tmp_path / "kern_mod.py").write_text("from numba import njit\n\n\n@njit(cache=True)\ndef f(x):\n"
                                          "    return x + 1\n\n\n@njit(cache=True)\ndef g(x):\n    return x * 2\n")
    cache = tmp_path / "numba"
    out, err = _kernels_on_the_command_line(tmp_path, cache, tty=True)  # compiles both
    assert "kernels: 2 4" in out and err.count(COMPILING_NOTE) == 1, err
    out, err = _kernels_on_the_command_line(tmp_path, cache, tty=True)  # loads both
    assert "kernels: 2 4" in out and COMPILING_NOTE not in err, err
    out, err = _kernels_on_the_command_line(tmp_path, tmp_path / "numba2", tty=False)  # compiles, to a pipe
    assert "kernels: 2 4" in out and COMPILING_NOTE not in err, err


def test_the_command_line_loads_cached_kernels_without_numbas_registries_and_still_compiles(tmp_path) -> None:
    """numba refreshes its target context (importing every lowering registry) before loading a cached
    kernel, which only compiling needs; the command line loads cached kernels with NRT initialised only
    (`__main__._then_cached_kernels_without_registries`). The plan it writes is the one written in-process
    without that (same bytes), numba's array registries were never imported, and a kernel compiled
    afterwards (arrays, a reduction, a typed list: registries numba must then load itself) is right."""
    from click.testing import CliRunner

    from mission_planner.cli import main

    flags = ["--iterations", "6", "--restarts", "0", "--jobs", "1", "--allow-infeasible"]
    here, there = tmp_path / "in_process.plan", tmp_path / "command_line.plan"
    res = CliRunner().invoke(main, ["plan", str(ROOT / "examples" / "jacksboro.toml"), "-o", str(here), *flags])
    assert res.exit_code in (0, 1) and here.exists(), res.output
    r = _plan_on_the_command_line(there, flags, then=(
        "from numba.core import caching\n"
        "print('patched:', caching.Cache.load_overload.__module__ == 'mission_planner.__main__')\n"
        "print('registries loaded:', 'numba.np.arraymath' in sys.modules)\n"
        "import numpy as np\nfrom numba import njit, typed\n"
        "@njit\ndef f(n):\n    a = np.arange(n) * 2.0\n    lst = typed.List()\n"
        "    for v in a:\n        lst.append(v)\n    return a.sum() + len(lst)\n"
        "print('compiled:', f(5))\n"))
    assert r.stdout.strip().splitlines()[-3:] == ["patched: True", "registries loaded: False", "compiled: 25.0"], (
        r.stdout + r.stderr)
    assert there.read_bytes() == here.read_bytes()
