"""Wall time of one full DCA*PSO run on the paper's case III and case IV configurations (one core).

    python benchmarks/bench_planner.py [--repeats 3]

Case III: Nw = 100, m = 200, 100 iterations, Nd = 5, 32 threats (examples/paper_case_iii.toml, the
N44W072 SRTM tile). Case IV: Nw = 7, m = 100, 200 iterations (examples/paper_case_iv.toml). Targets
(issue "Speed"): case III ≤ 1.0 s and feasible, case IV ≤ 0.15 s. The numba kernels are compiled
(warmed up) first. The best time is also checked against `benchmarks/baseline.json` (`guard.py`;
`--save-baseline` stores the current figures).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

from mission_planner.cost import Problem  # noqa: E402
from mission_planner.optimizers import run_optimizer  # noqa: E402
from mission_planner.scenario import load_scenario  # noqa: E402

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
CONFIGS = [("III", "paper_case_iii.toml", 100, 200, 100, 5, 1.0), ("IV", "paper_case_iv.toml", 7, 100, 200, 6, 0.15)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--save-baseline", action="store_true", help="store these figures as the guard's baseline")
    args = ap.parse_args()
    import guard

    unit = guard.calibrate()
    print(f"{'case':<5} {'Nw':>4} {'m':>4} {'iters':>5} {'Nd':>3} {'best s':>8} {'median s':>9} {'cpu s':>7} "
          f"{'target s':>9} {'F (seed 0)':>10} feasible")
    guards = []
    for case, name, nw, m, iters, nd, target in CONFIGS:
        sc = load_scenario(EXAMPLES / name)
        problem = Problem(sc, n_waypoints=nw, divisions=nd)
        run_optimizer("dcastar-pso", problem, seed=0, iterations=2, particles=m)  # compile
        times, cpu = [], []
        result = None
        for k in range(args.repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            r = run_optimizer("dcastar-pso", problem, seed=k, iterations=iters, particles=m)
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
            result = result or r
        print(f"{case:<5} {nw:>4} {m:>4} {iters:>5} {nd:>3} {min(times):>8.3f} {statistics.median(times):>9.3f} "
              f"{min(cpu):>7.3f} {target:>9.2f} {result.cost:>10.4f} {result.feasible}")
        guards.append(guard.check(f"dcastar_run_case_{case}", min(times), unit, args.save_baseline))
    for line in guards:
        print(line)


if __name__ == "__main__":
    main()
