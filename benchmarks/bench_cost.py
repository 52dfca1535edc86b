"""Full-swarm cost evaluations per second: the paper's case III size on one core.

    python benchmarks/bench_cost.py [--particles 200] [--waypoints 100] [--divisions 5] [--threats 32]
                                    [--repeat 20] [DEM]

Default DEM: ../shared/dems/N44W072.hgt (the 1° × 1° SRTM tile, ~80 × 110 km), with 32 threat
spheres spread over the tile on a jittered grid. One evaluation is `Problem.evaluate` on the whole
swarm (m routes of Nw waypoints: all six terms of F). The JIT is warmed up first; the figure is the
best of `repeat` timed rounds. Targets (issue "Speed"): ≥ 300 evaluations per second with the paper's
full-width initial swarm, ≥ 600 with the swarm spread 0.2 around the route. Each figure is also
checked against `benchmarks/baseline.json` (`guard.py`; `--save-baseline` stores the current ones).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

# Before numba is imported (by mission_planner, inside bench()).
os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

sys.path.insert(0, str(Path(__file__).resolve().parent))
SHARED_HGT = Path(__file__).resolve().parents[1].parent / "shared" / "dems" / "N44W072.hgt"
TARGETS = {1.0: 300.0, 0.2: 600.0}  # evaluations/s by swarm spread


def case_iii_scenario(dem: str, n_threats: int, n_waypoints: int, divisions: int, seed: int = 3):
    """A case III-sized scenario on `dem`: SW → NE corner crossing, `n_threats` spheres on a jittered grid."""
    from mission_planner.scenario import scenario_from_dict
    from mission_planner.terrain import open_dem

    west, south, east, north = open_dem(dem).lonlat_bounds()
    rng = np.random.default_rng(seed)
    cols = max(1, int(np.ceil(np.sqrt(n_threats))))
    rows = max(1, int(np.ceil(n_threats / cols)))
    threats = []
    for k in range(n_threats):
        i, j = k % cols, k // cols
        fx = (i + 0.5 + rng.uniform(-0.25, 0.25)) / cols
        fy = (j + 0.5 + rng.uniform(-0.25, 0.25)) / rows
        threats.append({"lat": south + 0.1 + fy * (north - south - 0.2),
                        "lon": west + 0.1 + fx * (east - west - 0.2),
                        "alt_amsl_m": float(rng.uniform(600, 1400)),
                        "radius_m": float(rng.uniform(2000, 4000))})
    data = {
        "terrain": {"dem": dem},
        "start": {"lat": south + 0.03, "lon": west + 0.03, "alt_agl_m": 100},
        "goal": {"lat": north - 0.03, "lon": east - 0.03, "alt_agl_m": 100},
        "threats": threats,
        "space": {"z_max_m": 2500},
        "planner": {"waypoints": n_waypoints, "divisions": divisions},
    }
    try:
        return scenario_from_dict(data, Path(dem).with_suffix(".bench.toml"))
    except Exception as exc:  # a threat landing on start or goal: move the layout
        if seed > 20:
            raise
        print(f"(layout {seed} refused: {exc}; trying another)")
        return case_iii_scenario(dem, n_threats, n_waypoints, divisions, seed + 1)


def bench(dem: str, particles: int, waypoints: int, divisions: int, threats: int, repeat: int,
          spread: float = 1.0) -> dict:
    """Best-of-`repeat` full-swarm evaluations per second on a random swarm in the flight space:
    the paper's initialisation (37) with cross-track offsets over `spread` of the available width
    (1 = the whole width, the initial swarm; smaller = a swarm gathered around the route, as it is
    after the first iterations)."""
    from mission_planner.cost import Problem

    scenario = case_iii_scenario(dem, threats, waypoints, divisions)
    problem = Problem(scenario, waypoints, divisions)
    rng = np.random.default_rng(0)
    swarm = problem.initial_swarm(particles, rng, spread=spread)
    swarm[..., 2] += rng.uniform(-200, 400, swarm.shape[:2])
    swarm = problem.clip(swarm)
    problem.evaluate(swarm)  # JIT warm-up (compiles or loads the cached kernels)
    wall, cpu = [], []
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        rounds = 0
        while True:
            problem.evaluate(swarm)
            rounds += 1
            elapsed = time.perf_counter() - t
            if elapsed > 0.25:
                break
        wall.append(elapsed / rounds)
        cpu.append((time.process_time() - c) / rounds)
    best = min(wall)
    # On a shared machine the process's CPU time is the steadier figure; both are printed.
    return {"dem": dem, "particles": particles, "waypoints": waypoints, "divisions": divisions,
            "threats": len(scenario.threats), "seconds_per_eval": best, "evals_per_s": 1.0 / best,
            "cpu_seconds_per_eval": min(cpu), "segments_per_s": particles * (waypoints + 1) / best}


def main() -> None:
    """Parse arguments, run the benchmark, print the figure."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dem", nargs="?", default=str(SHARED_HGT))
    ap.add_argument("--particles", type=int, default=200)
    ap.add_argument("--waypoints", type=int, default=100)
    ap.add_argument("--divisions", type=int, default=5)
    ap.add_argument("--threats", type=int, default=32)
    ap.add_argument("--repeat", type=int, default=10)
    ap.add_argument("--spreads", default="1,0.2,0.05",
                    help="cross-track spreads of the swarm to time (1 = the paper's full-width initial swarm)")
    ap.add_argument("--save-baseline", action="store_true", help="store these figures as the guard's baseline")
    args = ap.parse_args()
    import guard

    unit = guard.calibrate()
    for spread in (float(v) for v in args.spreads.split(",")):
        r = bench(args.dem, args.particles, args.waypoints, args.divisions, args.threats, args.repeat, spread)
        print(f"{Path(r['dem']).name}: m={r['particles']} Nw={r['waypoints']} Nd={r['divisions']} "
              f"threats={r['threats']}, swarm spread {spread:g}, NUMBA_NUM_THREADS={os.environ['NUMBA_NUM_THREADS']}")
        print(f"  {r['seconds_per_eval'] * 1e3:.3f} ms per swarm evaluation, {r['segments_per_s']:.3g} segments/s")
        target = TARGETS.get(spread)
        verdict = ("" if target is None else
                   f" ({'meets' if r['evals_per_s'] >= target else 'below'} the {target:.0f}/s target)")
        print(f"  {r['evals_per_s']:.0f} full-swarm evaluations/s wall clock{verdict}; "
              f"{1.0 / r['cpu_seconds_per_eval']:.0f}/s by process CPU time")
        if (args.particles, args.waypoints, args.divisions, args.threats) == (200, 100, 5, 32):
            print("  " + guard.check(f"cost_eval_spread_{spread:g}", r["seconds_per_eval"], unit, args.save_baseline))


if __name__ == "__main__":
    main()
