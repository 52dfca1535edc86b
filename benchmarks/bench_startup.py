"""Process start to result of the short commands: `--help`, `dem info`, and the README's main job.

    python benchmarks/bench_startup.py [--repeats 5] [--root CHECKOUT] [--save-baseline] [--cold]

Each command runs in a fresh process (`python -m mission_planner ...`, as the `mission-planner` script
does), `repeats` times, after one unmeasured run that fills numba's on-disk cache; the best and the
median wall time are printed beside the issue's targets ("Speed": `--help` and `dem info` under 0.5 s,
`plan examples/jacksboro.toml` process start to file ≤ 1.0 s). Then where the plan's time goes, from
`-X importtime` and one profiled run: the imports, numba's first compiled call (its target's registries
and the cached machine code loaded), loading the scenario, the planner, the proof. The best times are
also checked against `benchmarks/baseline.json` (`guard.py`). The package's bytecode is compiled first, as an
installed package's is. `--root` times another checkout of the
project (an earlier commit, `git worktree add`) the same way, for a side-by-side comparison. `--cold` also runs
the plan once with an empty numba cache, as a fresh install's first plan (~1 min on the 2-core VM): its wall
time, exit status and the seconds it spent compiling (the report's anytime `compile_s`; no target).
"""

from __future__ import annotations

import argparse
import compileall
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

ROOT = Path(__file__).resolve().parents[1]  # the checkout timed (`--root`)


def timed(args: list[str], repeats: int) -> list[float]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    subprocess.run([sys.executable, "-m", "mission_planner", *args], cwd=ROOT, env=env, capture_output=True,
                   check=True)  # fills numba's cache where it is empty
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        subprocess.run([sys.executable, "-m", "mission_planner", *args], cwd=ROOT, env=env, capture_output=True,
                       check=True)
        out.append(time.perf_counter() - t)
    return out


def import_times(args: list[str]) -> dict[str, float]:
    """Cumulative import seconds of the heavy packages (`-X importtime`), first import of each."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    r = subprocess.run([sys.executable, "-X", "importtime", "-m", "mission_planner", *args], cwd=ROOT, env=env,
                       capture_output=True, text=True, check=True)
    seen: dict[str, float] = {}
    for line in r.stderr.splitlines():
        if not line.startswith("import time:") or "|" not in line:
            continue
        _, cumulative, name = (p.strip() for p in line[len("import time:"):].split("|"))
        if name in ("numba", "numpy", "rasterio", "pyproj", "click", "scipy", "mission_planner.cli",
                    "boto3", "scipy.linalg"):
            if int(cumulative) > 1000:  # a failed import (boto3 hidden) is listed with a few µs
                seen.setdefault(name, int(cumulative) / 1e6)
    return seen


def main() -> None:
    global ROOT
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--root", type=Path, default=ROOT, help="the checkout to time (default: this one)")
    ap.add_argument("--save-baseline", action="store_true", help="store these figures as the guard's baseline")
    ap.add_argument("--cold", action="store_true", help="also time the plan with an empty numba cache")
    args = ap.parse_args()
    import guard

    ROOT = args.root.resolve()
    print(f"timing {ROOT}")
    # An installed package has its bytecode (pip compiles it); a checkout run under PYTHONDONTWRITEBYTECODE
    # (set on some CI images) would compile ~50 modules from source in every process (~0.25 s).
    compileall.compile_dir(str(ROOT / "mission_planner"), quiet=1)

    unit = guard.calibrate()
    with tempfile.TemporaryDirectory() as tmp:
        plan = ["plan", "examples/jacksboro.toml", "-o", str(Path(tmp) / "j.plan"), "--no-progress"]
        cases = [("--help", "help", ["--help"], 0.5),
                 ("dem info builtin:jacksboro", "dem_info", ["dem", "info", "builtin:jacksboro"], 0.5),
                 ("plan examples/jacksboro.toml", "plan_jacksboro", plan, 1.0)]
        print(f"{'command':<30} {'best s':>7} {'median s':>9} {'target s':>9} met")
        guards = []
        for name, key, cmd, target in cases:
            t = timed(cmd, args.repeats)
            print(f"{name:<30} {min(t):>7.2f} {statistics.median(t):>9.2f} {target:>9.2f} "
                  f"{'yes' if min(t) <= target else 'no'}")
            guards.append(guard.check("startup_" + key, min(t), unit, args.save_baseline))
        imports = import_times(plan)
        print("\nimports of the plan (cumulative s, -X importtime): "
              + ", ".join(f"{k} {v:.2f}" for k, v in sorted(imports.items(), key=lambda kv: -kv[1])))
        print("(boto3 and scipy.linalg are absent where the command line skips them, see __main__.py)")
        profile_plan(plan)
        if args.cold:
            cold_plan(Path(tmp))
    for line in guards:
        print(line)


def cold_plan(tmp: Path) -> None:
    """The README's main job with an empty numba cache (every kernel compiled): wall time, exit status and the
    report's compile seconds (a checkout from before the report had them prints n/a)."""
    report = tmp / "cold.json"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "NUMBA_CACHE_DIR": str(tmp / "numba-cold")}
    t = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "mission_planner", "plan", "examples/jacksboro.toml", "-o",
                        str(tmp / "cold.plan"), "--no-progress", "--report", str(report)], cwd=ROOT, env=env,
                       capture_output=True, text=True)
    wall = time.perf_counter() - t
    compiled = json.loads(report.read_text()).get("anytime", {}).get("compile_s") if report.exists() else None
    print(f"\ncold cache: plan examples/jacksboro.toml {wall:.1f} s, exit {r.returncode}, compiling "
          + (f"{compiled:.1f} s" if compiled is not None else "n/a")
          + (f"\n  crashed: {_error_line(r.stderr)}" if "Traceback" in r.stderr else ""))


def _error_line(stderr: str) -> str:
    """The exception's own line of a traceback (numba's colours removed)."""
    lines = [re.sub(r"\x1b\[[0-9;]*m", "", line).strip() for line in stderr.splitlines()]
    errors = [line for line in lines if re.match(r"^[\w.]+(Error|Exception):", line)]
    return (errors or [line for line in lines if line] or ["?"])[0][:200]


def profile_plan(plan: list[str]) -> None:
    """One profiled run of the plan: the stages' cumulative seconds (cProfile adds ~10 %)."""
    import pstats

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    with tempfile.TemporaryDirectory() as tmp:
        prof = Path(tmp) / "plan.prof"
        subprocess.run([sys.executable, "-m", "cProfile", "-o", str(prof), "-m", "mission_planner", *plan], cwd=ROOT,
                       env=env, capture_output=True, check=True)
        stats = pstats.Stats(str(prof))
    stages = {"load_scenario": "scenario loaded (DEM, frame; numba's first compiled call)",
              "_compile_for_args": "  of which numba loading cached machine code",
              "run_optimizer": "DCA*PSO", "check_mission": "the proof (check_mission)",
              "make_failsafe_safe": "failsafe RTL altitude and rally points", "write_mission": "file written"}
    total = max(v[3] for v in stats.stats.values())
    print(f"\nprofiled plan: {total:.2f} s in all")
    for func, what in stages.items():
        cum = sum(v[3] for k, v in stats.stats.items() if k[2] == func)
        if cum:
            print(f"  {what:<58} {cum:>6.2f} s")


if __name__ == "__main__":
    main()
