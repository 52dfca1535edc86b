"""`plan` on fresh generated scenarios (mission_planner.bench.generate): how often it finds a flyable route.

Each seed draws a scenario the planner was never tuned on — start and goal 20–60 km apart on a real DEM,
8–14 large ground-based threats blocking the direct line, a ceiling just above the terrain — together with
a constructed witness route that the checker passes (so a flyable route exists). `mission-planner plan`
runs on it as a user would (a fresh process, one core: NUMBA_NUM_THREADS=1, --jobs 1), here with
`--ending loiter` by default (the benchmark is about the route; an RTL ending adds the return leg);
flyable means `plan` exited 0: its proof (clearance on the flown and the predicted path, turn and climb
limits, threats) passed.

    python benchmarks/bench_generated.py --seeds 50            # seeds 1000..1049
    python benchmarks/bench_generated.py --seeds 200 --out generated.csv

Prints one line per scenario and the summary against the targets of the issue "Find a flyable route
wherever one exists": flyable in >= 98 % of scenarios; route length <= 1.10 x the straight distance. The
witness's own figures are printed beside the planner's (the witness is built for existence, not quality).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mission_planner.bench.generate import available_dems, generate, to_toml  # noqa: E402

TARGET_FLYABLE = 0.98
TARGET_LENGTH_RATIO = 1.10


def mean_agl(scenario, points_xyz: np.ndarray, step_m: float = 100.0) -> float:
    """Mean height above the ground along a polyline (frame x, y, z AMSL), sampled every `step_m`."""
    heights = []
    for a, b in zip(points_xyz[:-1], points_xyz[1:], strict=True):
        n = max(2, int(np.hypot(*(b[:2] - a[:2])) / step_m) + 1)
        t = np.linspace(0, 1, n)[:-1]
        p = a + t[:, None] * (b - a)
        heights.append(p[:, 2] - scenario.terrain.elevation(p[:, 0], p[:, 1], strict=False))
    return float(np.nanmean(np.concatenate(heights)))


def length(points_xyz: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(points_xyz, axis=0), axis=1).sum())


def run_one(seed: int, workdir: Path, ending: str, time_limit: float, restarts: int | None = None,
            jobs: int = 1) -> dict:
    gen = generate(seed)
    path = workdir / f"generated-{seed}.toml"
    path.write_text(to_toml(gen))
    report = workdir / f"generated-{seed}.json"
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "mission_planner", "plan", str(path), "-o", str(workdir / f"generated-{seed}.plan"),
           "--ending", ending, "--report", str(report), "--jobs", str(jobs),
           *([] if restarts is None else ["--restarts", str(restarts)])]
    t = time.monotonic()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=time_limit)
    seconds = time.monotonic() - t
    sc = gen.scenario
    row = {"seed": seed, "dem": Path(gen.table["terrain"]["dem"]).name, "straight_km": round(gen.straight_m / 1e3, 2),
           "threats": len(gen.table["threats"]), "exit": proc.returncode, "seconds": round(seconds, 2),
           "witness_agl_m": round(mean_agl(sc, gen.witness), 1),
           "witness_length_ratio": round(length(gen.witness) / gen.straight_m, 3),
           "plan_agl_m": "", "plan_length_ratio": "", "min_clearance_m": "", "runs": "", "why": ""}
    if report.exists():
        r = json.loads(report.read_text())
        lla = np.array([[w["lat"], w["lon"], w["alt_amsl_m"]] for w in r["waypoints"]])
        xyz = sc.to_local(lla)
        row.update(plan_agl_m=round(mean_agl(sc, xyz), 1), plan_length_ratio=round(length(xyz) / gen.straight_m, 3),
                   min_clearance_m=round(r["check"]["min_clearance_m"], 1), runs=len(r["anytime"]["runs"]))
    if proc.returncode != 0:
        lines = [x for x in (proc.stderr or proc.stdout).splitlines() if x.strip()]
        row["why"] = (lines[-1] if lines else "")[:160]
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=24, help="scenarios (default 24)")
    parser.add_argument("--first-seed", type=int, default=1000, help="first scenario seed (default 1000)")
    parser.add_argument("--seed-list", help="comma-separated seeds instead of --first-seed / --seeds")
    parser.add_argument("--ending", choices=["loiter", "rtl", "land"], default="loiter")
    parser.add_argument("--time-limit", type=float, default=300.0,
                        help="per plan, s (a plan past it counts as not flyable)")
    parser.add_argument("--restarts", type=int, default=None,
                        help="plan --restarts (default: plan's own, anytime planning on; 0: one run)")
    parser.add_argument("--jobs", type=int, default=1,
                        help="plan --jobs (default 1: one core; N: N threads, restarts N at a time)")
    parser.add_argument("--out", type=Path, help="CSV, one row per scenario")
    args = parser.parse_args()
    print(f"DEMs: {', '.join(Path(d).name for d in available_dems())}", flush=True)
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-generated-") as tmp:
        seeds = ([int(v) for v in args.seed_list.split(",")] if args.seed_list
                 else range(args.first_seed, args.first_seed + args.seeds))
        for seed in seeds:
            try:
                row = run_one(seed, Path(tmp), args.ending, args.time_limit, args.restarts, args.jobs)
            except subprocess.TimeoutExpired:
                row = {"seed": seed, "exit": "timeout", "seconds": args.time_limit}
            rows.append(row)
            print(f"seed {seed}: {row.get('dem', '')} {row.get('straight_km', '')} km, {row.get('threats', '')} "
                  "threats: "
                  f"exit {row['exit']} in {row['seconds']} s; mean AGL {row.get('plan_agl_m', '')} m (witness "
                  f"{row.get('witness_agl_m', '')}), length {row.get('plan_length_ratio', '')} x straight (witness "
                  f"{row.get('witness_length_ratio', '')}) {row.get('why', '')}", flush=True)
    if args.out:
        with open(args.out, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(max(rows, key=len)))
            writer.writeheader()
            writer.writerows(rows)
    ok = [r for r in rows if r["exit"] == 0]
    rate = len(ok) / len(rows)
    print(f"\nflyable: {len(ok)} / {len(rows)} = {100 * rate:.0f} % (target >= {100 * TARGET_FLYABLE:.0f} %)")
    if ok:
        print(f"median mean height above ground: {statistics.median(r['plan_agl_m'] for r in ok):.0f} m "
              f"(witnesses {statistics.median(r['witness_agl_m'] for r in rows if 'witness_agl_m' in r):.0f} m)")
        print(f"median length / straight distance: {statistics.median(r['plan_length_ratio'] for r in ok):.3f} "
              f"(target <= {TARGET_LENGTH_RATIO}); within the target: "
              f"{sum(r['plan_length_ratio'] <= TARGET_LENGTH_RATIO for r in ok)} / {len(ok)}")
    print(f"median time: {statistics.median(r['seconds'] for r in rows):.1f} s per plan (process start to file), "
          f"longest {max(r['seconds'] for r in rows):.1f} s")
    runs = [r["runs"] for r in rows if r.get("runs") != ""]
    if runs:
        print(f"planner runs per scenario (anytime planning): {dict(sorted(Counter(runs).items()))}")


if __name__ == "__main__":
    main()
