"""Swarm evaluation on several cores: `Problem.jobs` threads over particles (`plan --jobs N`).

    python benchmarks/bench_jobs.py [--jobs 1 2 4 8 16] [--particles 200] [--waypoints 100] [--repeat 10]
                                    [--runs 1] [DEM]

The case III-sized problem of bench_cost.py (default DEM ../shared/dems/N44W072.hgt, 32 threats).
For each thread count: full-swarm evaluations per second (best of `repeat`, the swarm spread 0.2 around
the route) and its speed-up over one thread, then one DCA*PSO run (100 iterations) and whether its
route is identical to the one-thread route (it must be: each particle is measured on its own). Target
(issue "Speed"): near-linear speed-up on 2–16 cores, identical routes for a seed whatever N. Counts
above the machine's cores are skipped.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_cost import SHARED_HGT, case_iii_scenario  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dem", nargs="?", default=str(SHARED_HGT))
    ap.add_argument("--jobs", type=int, nargs="+", default=[1, 2, 4, 8, 16])
    ap.add_argument("--particles", type=int, default=200)
    ap.add_argument("--waypoints", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=10)
    ap.add_argument("--iterations", type=int, default=100)
    args = ap.parse_args()
    from mission_planner.cost import Problem
    from mission_planner.optimizers import run_optimizer

    cores = os.cpu_count() or 1
    scenario = case_iii_scenario(args.dem, 32, args.waypoints, 5)
    problem = Problem(scenario, args.waypoints, 5)
    rng = np.random.default_rng(0)
    swarm = problem.clip(problem.initial_swarm(args.particles, rng, spread=0.2))
    problem.evaluate(swarm)  # JIT warm-up
    print(f"{cores} core(s); case III size: m {args.particles}, Nw {args.waypoints}, Nd 5, 32 threats, {args.dem}")
    base_rate = base_route = None
    for jobs in args.jobs:
        if jobs > cores:
            print(f"jobs {jobs:3d}: skipped (this machine has {cores} cores)")
            continue
        problem.jobs = jobs
        best = min(_timed(lambda: problem.evaluate(swarm)) for _ in range(args.repeat))
        rate = 1.0 / best
        base_rate = base_rate or rate
        t0 = time.perf_counter()
        run = run_optimizer("dcastar-pso", problem, seed=0, iterations=args.iterations, particles=args.particles)
        run_s = time.perf_counter() - t0
        if base_route is None:
            base_route = run.route
        same = bool(np.array_equal(run.route, base_route))
        print(f"jobs {jobs:3d}: {rate:7.1f} evaluations/s, speed-up {rate / base_rate:4.2f} (target ~{jobs}); "
              f"DCA*PSO run {run_s:5.2f} s, route {'identical' if same else 'DIFFERENT'} to 1 thread")


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
