"""The paper's cases as `plan` runs DCA*PSO: anytime restarts on the paper's problem, 30 runs per table row.

    python benchmarks/bench_paper_anytime.py [--runs 30] [--tables 1,3,5] [--time-limit 60] [--jobs 2]
                                             [--out anytime.csv]

Every DCA*PSO row of the paper's Tables 1, 3 and 5 (`bench.suite.suite_configs("paper")`: the same problems,
`planning.build_problem(paper_collision=True)`, the paper's F, the table's m, t_max and Nd). Run k starts as
the table's run k does (seed k, t_max iterations: its first attempt *is* that run, so the "one run" column
repeats the table's FR) and, while no attempt has ended feasible, attempts again as `plan`'s anytime
planning does (`planning.plan_anytime`: seed k + j × ANYTIME_SEED_STEP, t_max × ANYTIME_GROWTH^j iterations,
at most 4 ×), within `--time-limit` seconds (started only when the time left is expected to cover the
attempt) and at most `--restarts` attempts after the first. Each row: feasible runs with one attempt and with
anytime restarts, the attempts per run (mean, largest), the cost evaluations and seconds per run (mean,
largest) and the mean final F of the feasible runs. Target (issue "Find a flyable route wherever one
exists"): the enhanced planner feasible in 30 / 30 runs on every case and table.
"""

from __future__ import annotations

import argparse
import csv
import os
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mission_planner.bench.suite import DCASTAR, EXAMPLES_DIR, _problem, suite_configs  # noqa: E402
from mission_planner.planning import ANYTIME_GROWTH, ANYTIME_SEED_STEP  # noqa: E402

TARGET_RUNS = 30
_WARM: set[int] = set()


def anytime_run(job: tuple) -> dict:
    """Run k of configuration `config` with anytime restarts: the row of the CSV."""
    from mission_planner.optimizers import run_optimizer

    config, k, limit, most = job
    problem = _problem(str(EXAMPLES_DIR), config.case, config.nw, config.divisions)
    if id(problem) not in _WARM:  # compile the kernels outside the timed run (a `plan` process caches them)
        run_optimizer(DCASTAR, problem, 0, 1, min(config.particles, 8), **config.params)
        _WARM.add(id(problem))
    t0 = time.monotonic()
    attempts, evaluations, per_iteration = [], 0, []
    result = None
    j = 0
    while True:
        iterations = int(round(config.iterations * min(4.0, ANYTIME_GROWTH ** j)))
        t = time.monotonic()
        result = run_optimizer(DCASTAR, problem, k + j * ANYTIME_SEED_STEP, iterations, config.particles,
                               **config.params)
        seconds = time.monotonic() - t
        per_iteration.append(seconds / iterations)
        evaluations += result.evaluations
        attempts.append(bool(result.feasible))
        j += 1
        if result.feasible or j > most:
            break
        nxt = min(per_iteration) * config.iterations * min(4.0, ANYTIME_GROWTH ** j)
        if time.monotonic() - t0 + nxt > limit:
            break
    return {"table": config.table, "case": config.case, "Nw": config.nw, "particles": config.particles,
            "iterations": config.iterations, "divisions": config.divisions, "seed": k,
            "first_feasible": attempts[0], "feasible": attempts[-1], "attempts": len(attempts),
            "evaluations": evaluations, "seconds": round(time.monotonic() - t0, 2), "F": result.cost}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=TARGET_RUNS)
    ap.add_argument("--tables", default="1,3,5")
    ap.add_argument("--time-limit", type=float, default=60.0, help="seconds per run (plan's default 60)")
    ap.add_argument("--restarts", type=int, default=20, help="attempts after the first (plan's default 20)")
    ap.add_argument("--jobs", type=int, default=1, help="runs at once, one core each")
    ap.add_argument("--out", type=Path, help="CSV, one row per run")
    args = ap.parse_args()
    tables = set(args.tables.split(","))
    configs = [c for c in suite_configs("paper", [DCASTAR]) if c.table in tables]
    jobs = [(c, k, args.time_limit, args.restarts) for c in configs for k in range(args.runs)]
    jobs.sort(key=lambda j: -j[0].particles * j[0].iterations * j[0].nw)  # the longest first
    rows = []
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        for row in pool.map(anytime_run, jobs):
            rows.append(row)
            print(f"table {row['table']} case {row['case']} Nw {row['Nw']} seed {row['seed']}: one attempt "
                  f"{'feasible' if row['first_feasible'] else 'infeasible'}; {row['attempts']} attempt(s), "
                  f"{'feasible' if row['feasible'] else 'INFEASIBLE'}, {row['evaluations']} evaluations, "
                  f"{row['seconds']} s", flush=True)
    if args.out:
        with open(args.out, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    print(f"\nDCA*PSO (enhanced, the defaults) on the paper's problem; anytime: up to {args.restarts} restarts "
          f"within {args.time_limit:g} s per run, as `plan`")
    print("| Table | Case | Nw | m | t_max | Nd | runs | feasible, one run | feasible, anytime | attempts mean / max "
          "| evaluations mean / max | seconds mean / max | mean F (feasible) |")
    print("|---" * 13 + "|")
    for c in configs:
        mine = [r for r in rows if (r["table"], r["case"], r["Nw"]) == (c.table, c.case, c.nw)]
        ok = [r for r in mine if r["feasible"]]
        print(f"| {c.table} | {c.case} | {c.nw} | {c.particles} | {c.iterations} | {c.divisions} | {len(mine)} | "
              f"{sum(r['first_feasible'] for r in mine)} | **{len(ok)}** | "
              f"{statistics.mean(r['attempts'] for r in mine):.2f} / {max(r['attempts'] for r in mine)} | "
              f"{statistics.mean(r['evaluations'] for r in mine):.0f} / {max(r['evaluations'] for r in mine)} | "
              f"{statistics.mean(r['seconds'] for r in mine):.1f} / {max(r['seconds'] for r in mine):.1f} | "
              f"{statistics.mean(r['F'] for r in ok) if ok else float('nan'):.4f} |")
    total = sum(r["feasible"] for r in rows)
    print(f"\nfeasible: {total} / {len(rows)} runs with anytime restarts "
          f"({sum(r['first_feasible'] for r in rows)} / {len(rows)} with one attempt); target: every row "
          f"{args.runs} / {args.runs}")


if __name__ == "__main__":
    main()
