"""Points per second of `Terrain.elevation` on 10 million random points, one core.

    python benchmarks/bench_terrain.py [--points N] [--repeat R] [DEM ...]

Default DEMs: ../shared/dems/N44W072.hgt (if present) and builtin:jacksboro. The numba kernel is
single-threaded; NUMBA_NUM_THREADS=1 is set anyway so nothing else in the process fans out.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

# Before numba is imported (by mission_planner.terrain, inside bench()).
os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

SHARED_HGT = Path(__file__).resolve().parents[1].parent / "shared" / "dems" / "N44W072.hgt"


def bench(source: str, n_points: int, repeat: int, seed: int = 0) -> dict:
    """Best-of-`repeat` throughput of `terrain.elevation` at `n_points` uniform points in the DEM."""
    from mission_planner.terrain import Terrain, open_dem

    terrain = Terrain.from_dem(open_dem(source))
    x0, x1, y0, y1 = terrain.bounds
    rng = np.random.default_rng(seed)
    x = rng.uniform(x0, x1, n_points)
    y = rng.uniform(y0, y1, n_points)
    terrain.elevation(x[:1000], y[:1000])  # JIT warm-up (compiles or loads the cached kernel)
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        z = terrain.elevation(x, y)
        times.append(time.perf_counter() - t)
    assert np.isfinite(z).all()
    best = min(times)
    return {"dem": source, "points": n_points, "best_s": best, "points_per_s": n_points / best,
            "median_points_per_s": n_points / float(np.median(times)), "grid": terrain.dem.shape}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dems", nargs="*", help="DEM sources (default: N44W072.hgt and builtin:jacksboro)")
    ap.add_argument("--points", type=int, default=10_000_000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    sources = args.dems or ([str(SHARED_HGT)] if SHARED_HGT.exists() else []) + ["builtin:jacksboro"]
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core
    print(f"Terrain.elevation, {args.points:,} random points, best of {args.repeat}, one core")
    for source in sources:
        r = bench(source, args.points, args.repeat)
        print(f"{Path(r['dem']).name:24s} {r['grid'][0]}x{r['grid'][1]:<6d} "
              f"{r['points_per_s'] / 1e6:8.1f} M points/s (best {r['best_s'] * 1e3:.0f} ms; "
              f"median {r['median_points_per_s'] / 1e6:.1f} M/s)")


if __name__ == "__main__":
    main()
