"""Two checkouts side by side: one DCA*PSO run of case III and of case IV, alternating, in two warm processes.

    python benchmarks/bench_ab.py OLD_CHECKOUT [NEW_CHECKOUT] [--rounds 10]

A shared machine drifts by tens of percent within minutes, so a before / after measured in two separate
sittings says little. Here each checkout (an earlier commit: `git worktree add /tmp/old <commit>`; the new
one defaults to this checkout) gets a worker process that loads the paper's case III and IV scenarios and
compiles its kernels once; then the two run the same seed one after the other, the order swapped every
round, for `rounds` rounds (seeds 0, 1, 2 in turn). Printed: best and median seconds per checkout and case,
and their ratio, beside the issue's targets (case III ≤ 1.0 s, case IV ≤ 0.15 s); and whether the two give
the same F for every run (they must, where a change keeps the routes).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_planner import CONFIGS  # noqa: E402  the configurations and targets bench_planner times

ROOT = Path(__file__).resolve().parents[1]
CASES = {case: tuple(cfg) for case, *cfg in CONFIGS}  # case: (scenario file, Nw, m, iterations, Nd, target s)

WORKER = r"""
import os, sys, time
sys.path.insert(0, sys.argv[1])
os.environ.setdefault("NUMBA_NUM_THREADS", "1")
from mission_planner.cost import Problem
from mission_planner.optimizers import run_optimizer
from mission_planner.scenario import load_scenario
CASES = {cases!r}
problems = {{}}
for case, (name, nw, m, it, nd, _) in CASES.items():
    problems[case] = Problem(load_scenario(sys.argv[2] + "/" + name), n_waypoints=nw, divisions=nd)
    run_optimizer("dcastar-pso", problems[case], seed=0, iterations=2, particles=m)
print("ready", flush=True)
for line in sys.stdin:
    case, seed = line.split()
    name, nw, m, it, nd, _ = CASES[case]
    t = time.perf_counter()
    r = run_optimizer("dcastar-pso", problems[case], seed=int(seed), iterations=it, particles=m)
    print(f"{{time.perf_counter() - t:.5f}} {{r.cost!r}}", flush=True)
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old", type=Path, help="the checkout to compare against (e.g. a git worktree of an earlier commit)")
    ap.add_argument("new", type=Path, nargs="?", default=ROOT, help="default: this checkout")
    ap.add_argument("--rounds", type=int, default=10)
    args = ap.parse_args()
    trees = [args.old.resolve(), args.new.resolve()]
    env = {**os.environ, "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    code = WORKER.format(cases=CASES)
    workers = [subprocess.Popen([sys.executable, "-c", code, str(t), str(ROOT / "examples")], stdin=subprocess.PIPE,
                                stdout=subprocess.PIPE, text=True, env=env) for t in trees]
    for w in workers:
        if w.stdout.readline().strip() != "ready":
            sys.exit("a worker did not start (does the checkout import?)")
    times = {(k, c): [] for k in range(2) for c in CASES}
    same = True
    for r in range(args.rounds):
        for case in CASES:
            order = (0, 1) if r % 2 == 0 else (1, 0)
            costs = {}
            for k in order:
                workers[k].stdin.write(f"{case} {r % 3}\n")
                workers[k].stdin.flush()
                secs, cost = workers[k].stdout.readline().split()
                times[(k, case)].append(float(secs))
                costs[k] = cost
            same &= costs[0] == costs[1]
    for w in workers:
        w.stdin.close()
        w.wait()
    print(f"{'case':<5} {'checkout':<40} {'best s':>7} {'median s':>9} {'target s':>9}")
    for case, cfg in CASES.items():
        for k, tree in enumerate(trees):
            t = times[(k, case)]
            print(f"{case:<5} {str(tree)[-40:]:<40} {min(t):>7.3f} {statistics.median(t):>9.3f} {cfg[5]:>9.2f}")
        old, new = times[(0, case)], times[(1, case)]
        ratio_best, ratio_median = min(old) / min(new), statistics.median(old) / statistics.median(new)
        print(f"{case:<5} {'old / new':<40} {ratio_best:>6.2f}x {ratio_median:>8.2f}x")
    print(f"same F for every run: {'yes' if same else 'NO'} ({args.rounds} rounds, seeds 0-2)")


if __name__ == "__main__":
    main()
