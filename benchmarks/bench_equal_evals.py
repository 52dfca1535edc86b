"""Every algorithm on the same number of cost evaluations (the paper's cases IV and V).

    python benchmarks/bench_equal_evals.py [--seeds 10] [--budgets 20100,60300] [--cases IV,V]
                                           [--algorithms dcastar-pso,pso,...] [--markdown]

The paper's Table 3 gives every algorithm m = 100 particles and t_max = 200 iterations, which is 20,100
evaluations for PSO but several times that for DCA*PSO (its group passes, gbest_DC and the A* particle
measure routes too; `evaluations` counts them as the share of segments measured anew). Here each run
stops once `budget` full-route evaluations are spent (`base.Termination`), the same budget for every
algorithm; the iteration count that drives an algorithm's schedule (inertia, learning rates) is the
budget over that algorithm's evaluations per iteration (measured by a 2- and a 3-iteration probe: CSO
evaluates half its swarm an iteration, DCA*PSO several swarms' worth), so that a schedule runs to its
end at the budget (DCA*PSO and CCPSO2, which have no such schedule, get 1.5 × as many iterations, so
that the budget stops them). `--baseline-modes paper,ff` runs the baselines as the paper describes them (pbest
and selection by F; only gbest feasibility first) and with every comparison feasibility first
(`feasibility_first=true`, `base.rank`). The paper's problem (clearance 0), Nd 6,
seeds 0…n−1. Prints, per case × budget × algorithm: feasible runs, min / mean F, mean evaluations used.
DCA*PSO runs with its defaults (the enhanced planner); the baselines as the paper describes them.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mission_planner.cost import Problem  # noqa: E402
from mission_planner.optimizers import REGISTRY, run_optimizer  # noqa: E402
from mission_planner.scenario import load_scenario  # noqa: E402

CASES = {"IV": ("paper_case_iv.toml", 7), "V": ("paper_case_v.toml", 10)}
# No schedule of theirs runs on t_max, and their evaluations per iteration vary (DCA*PSO measures less as
# its screening skips more; CCPSO2's group size is drawn each iteration): 1.5 × the probe's iterations,
# so that the evaluation budget is what stops them.
UNSCHEDULED = {"dcastar-pso", "ccpso2"}
PARTICLES = 100


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--budgets", default="20100,60300", help="evaluations per run, comma-separated")
    ap.add_argument("--cases", default="IV,V")
    ap.add_argument("--algorithms", default=",".join(REGISTRY))
    ap.add_argument("--baseline-modes", default="paper,ff",
                    help="paper: the baselines as published; ff: with feasibility_first=true (comma-separated)")
    ap.add_argument("--markdown", action="store_true", help="print the table as markdown")
    args = ap.parse_args()
    budgets = [int(b) for b in args.budgets.split(",")]
    rows = []
    for case in args.cases.split(","):
        name, nw = CASES[case]
        problem = Problem(load_scenario(ROOT / "examples" / name), n_waypoints=nw, divisions=6)
        for budget in budgets:
            for algo in args.algorithms.split(","):
                modes = ["enhanced"] if algo == "dcastar-pso" else args.baseline_modes.split(",")
                for mode in modes:
                    params = {"feasibility_first": True} if mode == "ff" else {}
                    iterations = _iterations_for(problem, algo, budget, params)
                    runs = [run_optimizer(algo, problem, seed=s, iterations=iterations, particles=PARTICLES,
                                          max_evaluations=budget, **params) for s in range(args.seeds)]
                    feas = [r for r in runs if r.feasible]
                    row = {"case": case, "budget": budget, "algorithm": algo, "mode": mode, "iterations": iterations,
                           "feasible": len(feas), "runs": len(runs), "min_F": min(r.cost for r in runs),
                           "mean_F": statistics.fmean(r.cost for r in runs),
                           "mean_F_feasible": statistics.fmean(r.cost for r in feas) if feas else float("nan"),
                           "evaluations": statistics.fmean(r.evaluations for r in runs)}
                    rows.append(row)
                    if not args.markdown:
                        print(f"case {case} budget {budget:>6} {algo:>11} {mode:>8}: feasible {row['feasible']}/"
                              f"{row['runs']}, min F {row['min_F']:.4f}, mean F {row['mean_F']:.4f} (feasible runs "
                              f"{row['mean_F_feasible']:.4f}), {iterations} iterations, evaluations "
                              f"{row['evaluations']:.0f}", flush=True)
    if args.markdown:
        print("| case | budget (evaluations) | algorithm | comparisons | iterations | feasible | min F | mean F | "
              "mean F, feasible runs | evaluations used |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        for r in rows:
            print(f"| {r['case']} | {r['budget']:,} | {r['algorithm']} | {r['mode']} | {r['iterations']} | "
                  f"{r['feasible']} / {r['runs']} | {r['min_F']:.4f} | {r['mean_F']:.4f} | "
                  f"{r['mean_F_feasible']:.4f} | {r['evaluations']:,.0f} |")


def _iterations_for(problem, algo: str, budget: int, params: dict) -> int:
    """Iterations whose evaluations reach `budget`: (budget − the start's) / evaluations per iteration."""
    two = run_optimizer(algo, problem, seed=0, iterations=2, particles=PARTICLES, **params).evaluations
    three = run_optimizer(algo, problem, seed=0, iterations=3, particles=PARTICLES, **params).evaluations
    per = max(three - two, 1)
    start = two - 2 * per
    n = max(1, int(round((budget - start) / per)))
    return int(n * 1.5) if algo in UNSCHEDULED else n


if __name__ == "__main__":
    main()
