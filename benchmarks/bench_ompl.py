"""OMPL's sampling planners beside `plan` on the generated scenarios, judged by the same checker.

    pip install -e '.[compare]'          # OMPL's Python bindings (PyPI `ompl`), never needed otherwise
    python benchmarks/bench_ompl.py --seeds 100 --first-seed 2000 [--time 5] [--planners rrtstar,informed,bitstar]
                                    [--jobs 2] [--plan-csv generated.csv] [--out ompl.csv]

For each seed, the scenario of `mission_planner.bench.generate` (as `bench_generated.py` draws it) is
solved by OMPL's RRT*, Informed RRT* and BIT* (path-length objective, `--time` s each, then OMPL's
PathSimplifier) in the scenario's flight space over the same validity model the product uses: a state
is valid where it is at least `min_clearance_m` above the DEM (`raster.ground_at`, the bilinear ground
of the proof), below the ceiling and outside every threat sphere; a motion is checked by OMPL's discrete
validator at the DEM's resolution. OMPL knows no turn or climb limit. Each path (start → goal) is then
judged by the project's checker (`checks.check_route`, the proof `plan` runs on its own routes: clearance
on the flown path with turn arcs, threats, turn and climb limits):

- **clear**: no clearance, threat, nodata or outside violation (what OMPL was asked for);
- **flyable**: no violation at all (also within the turn and climb limits, and the autopilot's predicted
  track — `tracking` — keeps the clearance).

`--plan-csv` (a `bench_generated.py --out` file of the same seeds) puts `plan`'s figures beside them:
flyable rate, and on the scenarios both solve, mean height above ground and length / straight distance.
"""

from __future__ import annotations

import argparse
import csv
import math
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from numba import njit

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from mission_planner.raster import ground_at  # noqa: E402

PLANNERS = {"rrtstar": "RRTstar", "informed": "InformedRRTstar", "bitstar": "BITstar"}
CLEAR_KINDS = {"clearance", "threat", "no_fly", "nodata", "outside"}


@njit(cache=True)
def _state_valid(x, y, z, floor_m, z_max, threats, cmap, rmap, mx0, my0, mstep, zgrid):  # pragma: no cover
    """At least `floor_m` above the bilinear ground (NaN outside the DEM: invalid), below the ceiling,
    outside every threat sphere."""
    if z > z_max:
        return False
    g = ground_at(x, y, cmap, rmap, mx0, my0, mstep, zgrid)
    if not (z >= g + floor_m):
        return False
    for k in range(threats.shape[0]):
        dx, dy, dz = x - threats[k, 0], y - threats[k, 1], z - threats[k, 2]
        if dx * dx + dy * dy + dz * dz <= threats[k, 3] * threats[k, 3]:
            return False
    return True


def solve(scenario, planner: str, seconds: float) -> tuple[np.ndarray | None, float]:
    """OMPL `planner` on the scenario: the simplified path (n, 3) from start to goal, or None; wall time."""
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    ou.setLogLevel(ou.LOG_NONE) if hasattr(ou, "setLogLevel") and hasattr(ou, "LOG_NONE") else None
    sp = scenario.space
    space = ob.RealVectorStateSpace(3)
    bounds = ob.RealVectorBounds(3)
    for i, (lo, hi) in enumerate(((sp.x_min, sp.x_max), (sp.y_min, sp.y_max), (sp.z_min_m, sp.z_max_m))):
        bounds.setLow(i, float(lo))
        bounds.setHigh(i, float(hi))
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)
    si = ss.getSpaceInformation()
    args = (float(scenario.vehicle.min_clearance_m), float(sp.z_max_m),
            np.ascontiguousarray(scenario.threats, dtype=np.float64).reshape(-1, 4), *scenario.terrain.kernel_args)

    def valid(state) -> bool:
        return bool(_state_valid(state[0], state[1], state[2], *args))

    ss.setStateValidityChecker(valid)
    extent = math.dist((sp.x_min, sp.y_min, sp.z_min_m), (sp.x_max, sp.y_max, sp.z_max_m))
    si.setStateValidityCheckingResolution(min(0.5, scenario.terrain.resolution_m / extent))
    start, goal = si.allocState(), si.allocState()
    for i in range(3):
        start[i] = float(scenario.start[i])
        goal[i] = float(scenario.goal[i])
    ss.setStartAndGoalStates(start, goal)
    ss.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))
    ss.setPlanner(getattr(og, PLANNERS[planner])(si))
    t = time.monotonic()
    solved = ss.solve(seconds)
    if not solved or not ss.haveExactSolutionPath():
        return None, time.monotonic() - t
    ss.simplifySolution()
    path = ss.getSolutionPath()
    pts = np.array([[path.getState(k)[i] for i in range(3)] for k in range(path.getStateCount())])
    return pts, time.monotonic() - t


def judge(scenario, pts: np.ndarray) -> dict:
    from bench_generated import length, mean_agl

    from mission_planner.checks import check_route

    report = check_route(scenario, pts)
    kinds = {v.kind for v in report.violations}
    return {"clear": not (kinds & CLEAR_KINDS), "flyable": bool(report.feasible),
            "limits_broken": ",".join(sorted(kinds - CLEAR_KINDS)), "agl_m": round(mean_agl(scenario, pts), 1),
            "length_ratio": round(length(pts) / float(np.linalg.norm(scenario.goal - scenario.start)), 3)}


def run_seed(job: tuple[int, list[str], float]) -> list[dict]:
    from mission_planner.bench.generate import generate

    seed, planners, seconds = job
    gen = generate(seed)
    rows = []
    for name in planners:
        pts, wall = solve(gen.scenario, name, seconds)
        row = {"seed": seed, "planner": name, "found": pts is not None, "seconds": round(wall, 2),
               "clear": False, "flyable": False, "limits_broken": "", "agl_m": "", "length_ratio": ""}
        if pts is not None:
            row.update(judge(gen.scenario, pts))
        rows.append(row)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=24)
    ap.add_argument("--first-seed", type=int, default=1000)
    ap.add_argument("--time", type=float, default=5.0, help="seconds per planner per scenario (default 5)")
    ap.add_argument("--planners", default=",".join(PLANNERS))
    ap.add_argument("--jobs", type=int, default=1, help="scenarios at once (each planner on one core)")
    ap.add_argument("--plan-csv", type=Path, help="bench_generated.py --out of the same seeds: plan's figures")
    ap.add_argument("--out", type=Path)
    ap.add_argument("--from-csv", type=Path, nargs="+",
                    help="run no OMPL: summarise these earlier --out files (OMPL's rows do not depend on plan) "
                         "beside --plan-csv")
    args = ap.parse_args()
    if args.from_csv:
        rows = [_typed(r) for path in args.from_csv for r in csv.DictReader(open(path))]
        seeds = {r["seed"] for r in rows}
        summarise(rows, [p for p in PLANNERS if any(r["planner"] == p for r in rows)], len(seeds), args.plan_csv,
                  seeds)
        return
    try:
        import ompl  # noqa: F401
    except ImportError:
        sys.exit("OMPL is not installed: pip install -e '.[compare]'")
    planners = args.planners.split(",")
    jobs = [(s, planners, args.time) for s in range(args.first_seed, args.first_seed + args.seeds)]
    rows: list[dict] = []
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        for got in pool.map(run_seed, jobs):
            rows.extend(got)
            for r in got:
                print(f"seed {r['seed']} {r['planner']:>8}: found {r['found']}, clear {r['clear']}, flyable "
                      f"{r['flyable']} ({r['limits_broken'] or '-'}), AGL {r['agl_m']} m, length "
                      f"{r['length_ratio']} x, {r['seconds']} s", flush=True)
    if args.out:
        with open(args.out, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    summarise(rows, planners, args.seeds, args.plan_csv, {s for s, _, _ in jobs})


def _typed(row: dict) -> dict:
    """A row read back from an --out CSV with its numbers and flags typed as `run_seed` makes them."""
    out = dict(row, seed=int(row["seed"]), seconds=float(row["seconds"]))
    for k in ("found", "clear", "flyable"):
        out[k] = row[k] == "True"
    for k in ("agl_m", "length_ratio"):
        out[k] = float(row[k]) if row[k] not in ("", "None", "nan") else float("nan")
    return out


def summarise(rows: list[dict], planners: list[str], n: int, plan_csv: Path | None, seeds: set[int]) -> None:
    plan = {}
    if plan_csv:
        with open(plan_csv) as f:
            plan = {int(r["seed"]): r for r in csv.DictReader(f) if int(r["seed"]) in seeds}
    print("\n| planner | found | clear | flyable (checker, limits too) | median s | "
          "median AGL m (both solve) | plan's AGL m (same) | median length ratio (both) | plan's (same) |")
    print("|---|---|---|---|---|---|---|---|---|")
    if plan:
        ok = [r for r in plan.values() if str(r["exit"]) == "0"]
        print(f"| plan (DCA*PSO, anytime) | {len(ok)} / {len(plan)} | — | {len(ok)} / {len(plan)} | "
              f"{statistics.median(float(r['seconds']) for r in plan.values()):.1f} | | | | |")
    for name in planners:
        mine = [r for r in rows if r["planner"] == name]
        both = [r for r in mine if r["clear"] and str(plan.get(r["seed"], {}).get("exit")) == "0"]
        agl = statistics.median(r["agl_m"] for r in both) if both else float("nan")
        p_agl = statistics.median(float(plan[r["seed"]]["plan_agl_m"]) for r in both) if both else float("nan")
        lr = statistics.median(r["length_ratio"] for r in both) if both else float("nan")
        p_lr = statistics.median(float(plan[r["seed"]]["plan_length_ratio"]) for r in both) if both else float("nan")
        print(f"| OMPL {PLANNERS[name]} + PathSimplifier | {sum(r['found'] for r in mine)} / {n} | "
              f"{sum(r['clear'] for r in mine)} / {n} | {sum(r['flyable'] for r in mine)} / {n} | "
              f"{statistics.median(r['seconds'] for r in mine):.1f} | {agl:.0f} ({len(both)}) | {p_agl:.0f} | "
              f"{lr:.3f} | {p_lr:.3f} |")


if __name__ == "__main__":
    main()
