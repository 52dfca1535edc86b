"""Wall time of one run of every registered optimizer on a case IV-like configuration, one core.

    python benchmarks/bench_optimizers.py [--scenario FILE] [--waypoints 7] [--particles 100]
                                          [--iterations 200] [--seed 1] [--repeat 1] [ALGORITHM ...]

Case IV of the paper (SPEC.md §7, Table 3) is Nw = 7, m = 100, 200 iterations; the default scenario is
examples/jacksboro.toml (built-in DEM, three threats) with those settings. Every algorithm gets the
same problem and seed; the table shows the best-of-`repeat` wall time, the evaluations used (each
algorithm's documented per-iteration budget differs), the final F and whether it is feasible. The
compiled cost kernels are warmed up before timing; NUMBA_NUM_THREADS=1 keeps the run on one core.
"""

from __future__ import annotations

import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402
import tomllib  # noqa: E402
from pathlib import Path  # noqa: E402

from mission_planner.cost import Problem  # noqa: E402
from mission_planner.optimizers import REGISTRY, run_optimizer  # noqa: E402
from mission_planner.scenario import scenario_from_dict  # noqa: E402

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "jacksboro.toml"


def bench(problem: Problem, name: str, particles: int, iterations: int, seed: int, repeat: int) -> dict:
    """Best-of-`repeat` wall time of one run of `name`, with that run's result figures."""
    best = None
    for _ in range(repeat):
        t = time.perf_counter()
        res = run_optimizer(name, problem, seed, iterations, particles)
        wall = time.perf_counter() - t
        if best is None or wall < best["wall_s"]:
            best = {"algorithm": name, "wall_s": wall, "evaluations": res.evaluations, "cost": res.cost,
                    "feasible": res.feasible, "gc": res.gc}
    return best


def main(argv: list[str] | None = None) -> None:
    """Parse the command line, run every selected optimizer and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("algorithms", nargs="*", help=f"default: all of {', '.join(REGISTRY)}")
    ap.add_argument("--scenario", type=Path, default=EXAMPLE)
    ap.add_argument("--waypoints", type=int, default=7)
    ap.add_argument("--particles", type=int, default=100)
    ap.add_argument("--iterations", type=int, default=200)
    ap.add_argument("--divisions", type=int, default=6)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args(argv)
    names = args.algorithms or list(REGISTRY)
    unknown = [n for n in names if n not in REGISTRY]
    if unknown:
        ap.error(f"unknown algorithm(s) {', '.join(unknown)}; known: {', '.join(REGISTRY)}")

    scenario = scenario_from_dict(tomllib.loads(args.scenario.read_text()), args.scenario)
    problem = Problem(scenario, args.waypoints, args.divisions)
    for name in names:  # warm-up: compiled kernels loaded, caches filled
        run_optimizer(name, problem, 0, 2, min(args.particles, 12))

    print(f"{args.scenario.name}: Nw = {args.waypoints}, m = {args.particles}, {args.iterations} iterations, "
          f"Nd = {args.divisions}, seed {args.seed}, best of {args.repeat}")
    print(f"{'algorithm':<12} {'wall s':>8} {'evals':>8} {'evals/s':>10} {'F':>8} {'feasible':>9} {'Gc':>5}")
    for name in names:
        r = bench(problem, name, args.particles, args.iterations, args.seed, args.repeat)
        gc = "-" if r["gc"] is None else str(r["gc"])
        print(f"{name:<12} {r['wall_s']:>8.3f} {r['evaluations']:>8d} {r['evaluations'] / r['wall_s']:>10.0f} "
              f"{r['cost']:>8.4f} {'yes' if r['feasible'] else 'no':>9} {gc:>5}")


if __name__ == "__main__":
    main()
