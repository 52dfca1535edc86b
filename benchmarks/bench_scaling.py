"""How run time and peak memory grow: one DCA*PSO run per point, each in a fresh process, one core.

    python benchmarks/bench_scaling.py [--axes waypoints,particles,threats,dem,length] [--iterations 30]
                                       [--out docs/performance] [--work DIR]

Axes (the others held at the middle value: Nw 30, m 100, 32 threats, the N44W072 SRTM tile, the
tile's SW→NE crossing):

- waypoints Nw 7 → 200; particles m 50 → 1,000; threats 0 → 512 (spheres of 1.5–3 km on a jittered grid);
- DEM size: the 3″ tile (1201²), the same terrain resampled to 1″ posts (3601², the size of a 1″ SRTM
  tile, not its detail), and four such tiles read as one mosaic (7201², the `[terrain] dem` list);
- route length 5 → 200 km on the 4-tile mosaic (start and goal on its diagonal, about its centre).

Each point runs `python -c` in `--repeats` child processes (the best run time, the largest peak): load
the scenario (DEM read, frame→pixel map, the cost's DEM copy), build the `Problem`, run DCA*PSO for
`iterations` with seed 0 (the numba kernels load from their cache first), and report the run's wall
time and the process's peak resident memory (`ru_maxrss`). The resampled DEMs are written under
`--work` (default: a temporary directory), never in the repository. Prints a table per axis and, with
matplotlib, draws one PNG per axis into `--out`.
Target (issue "Speed"): peak memory for the 4-tile 1″ mosaic ≤ 1 GB.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED_HGT = ROOT.parent / "shared" / "dems" / "N44W072.hgt"
MEMORY_TARGET_MB = 1024.0

CHILD = r"""
import json, os, resource, sys, time
os.environ.setdefault("NUMBA_NUM_THREADS", "1")
import numpy as np
spec = json.loads(sys.argv[1])
t0 = time.perf_counter()
from mission_planner.scenario import scenario_from_dict
from mission_planner.cost import Problem
from mission_planner.optimizers import run_optimizer
sc = scenario_from_dict(spec["scenario"], spec["path"])
problem = Problem(sc, spec["waypoints"], 5)
load_s = time.perf_counter() - t0
run_optimizer("dcastar-pso", problem, seed=0, iterations=1, particles=min(spec["particles"], 20))  # warm-up
t1 = time.perf_counter()
r = run_optimizer("dcastar-pso", problem, seed=0, iterations=spec["iterations"], particles=spec["particles"])
run_s = time.perf_counter() - t1
peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps({"load_s": load_s, "run_s": run_s, "peak_mb": peak_mb,
                  "feasible": bool(r.feasible), "evaluations": r.evaluations,
                  "direct_km": problem.direct_m / 1000, "dem": list(sc.terrain.dem.elevation.shape)}))
"""


def resampled_tiles(work: Path) -> tuple[Path, list[Path]]:
    """The N44W072 terrain at 1″ posts (3601², bilinear), and four copies as the adjoining 1° tiles
    N44W072, N44W071, N45W072, N45W071 (the same terrain repeated: a mosaic of that size)."""
    import numpy as np
    import rasterio
    from rasterio.transform import from_origin
    from rasterio.warp import Resampling, reproject

    one = work / "N44W072_1s.tif"
    tiles = [work / f"mosaic_{k}.tif" for k in range(4)]
    if one.exists() and all(t.exists() for t in tiles):
        return one, tiles
    with rasterio.open(SHARED_HGT) as src:
        n = 3601
        step = 1.0 / 3600
        dst = np.empty((n, n), dtype=np.float32)
        transform = from_origin(-72.0 - step / 2, 45.0 + step / 2, step, step)
        reproject(rasterio.band(src, 1), dst, dst_transform=transform, dst_crs=src.crs, resampling=Resampling.bilinear)
        profile = {"driver": "GTiff", "height": n, "width": n, "count": 1, "dtype": "float32", "crs": src.crs,
                   "nodata": -32768, "tiled": True}
        with rasterio.open(one, "w", transform=transform, **profile) as out:
            out.write(dst, 1)
        for k, (dlon, dlat) in enumerate(((0, 0), (1, 0), (0, 1), (1, 1))):
            t = from_origin(-72.0 + dlon - step / 2, 45.0 + dlat + step / 2, step, step)
            # Adjoining tiles share their edge posts: the copy's edge is the neighbour's.
            with rasterio.open(tiles[k], "w", transform=t, **profile) as out:
                out.write(dst, 1)
    return one, tiles


def scenario(dem, lonlat_bounds, n_threats: int, waypoints: int, length_km: float | None = None, seed: int = 3):
    """The bench_cost layout: SW → NE crossing (or a `length_km` route on the diagonal about the centre),
    `n_threats` spheres on a jittered grid off the endpoints."""
    import numpy as np

    west, south, east, north = lonlat_bounds
    rng = np.random.default_rng(seed)
    if length_km is None:  # corner to corner, 3 % of the extent in (inside a mosaic's frame too)
        mlat, mlon = 0.03 * (north - south), 0.03 * (east - west)
        start = (south + mlat, west + mlon)
        goal = (north - mlat, east - mlon)
    else:
        lat_c, lon_c = 0.5 * (south + north), 0.5 * (west + east)
        # Half the length along the diagonal each way (degrees of latitude / of longitude at lat_c).
        k = length_km / 2 / np.sqrt(2)
        dlat = k / 111.2
        dlon = k / (111.2 * np.cos(np.radians(lat_c)))
        start, goal = (lat_c - dlat, lon_c - dlon), (lat_c + dlat, lon_c + dlon)
    threats = []
    if n_threats:
        cols = int(np.ceil(np.sqrt(n_threats)))
        rows = int(np.ceil(n_threats / cols))
        lat0, lat1 = sorted((start[0], goal[0]))
        lon0, lon1 = sorted((start[1], goal[1]))
        for k in range(n_threats):
            i, j = k % cols, k // cols
            fx = (i + 0.5 + rng.uniform(-0.25, 0.25)) / cols
            fy = (j + 0.5 + rng.uniform(-0.25, 0.25)) / rows
            lat, lon = lat0 + fy * (lat1 - lat0), lon0 + fx * (lon1 - lon0)
            # Keep the endpoints clear of every sphere (their footprint is at most 3 km).
            if min(abs(lat - p[0]) * 111.2 + abs(lon - p[1]) * 80 for p in (start, goal)) < 4.0:
                continue
            threats.append({"lat": float(lat), "lon": float(lon), "alt_amsl_m": float(rng.uniform(600, 1400)),
                            "radius_m": float(rng.uniform(1500, 3000) * min(1.0, 6.0 / np.sqrt(n_threats)) ** 0.5)})
    return {
        "terrain": {"dem": dem},
        "start": {"lat": start[0], "lon": start[1], "alt_agl_m": 100},
        "goal": {"lat": goal[0], "lon": goal[1], "alt_agl_m": 100},
        "threats": threats,
        "space": {"z_max_m": 2500},
        "planner": {"waypoints": waypoints, "divisions": 5},
    }


def run_point(spec: dict) -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD, json.dumps(spec)], capture_output=True, text=True,
                         env={**os.environ, "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}, cwd=ROOT)
    if out.returncode != 0:
        return {"error": (out.stderr.strip().splitlines() or ["?"])[-1]}
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--axes", default="waypoints,particles,threats,dem,length")
    ap.add_argument("--iterations", type=int, default=30)
    ap.add_argument("--repeats", type=int, default=3, help="processes per point: the best run time, the largest peak")
    ap.add_argument("--out", default=str(ROOT / "docs" / "performance"))
    ap.add_argument("--work", default=None, help="where the resampled 1″ DEMs are written (default: a temp dir)")
    ap.add_argument("--json", default=None, help="also write every point here")
    args = ap.parse_args()
    from mission_planner.terrain import open_dem

    work = Path(args.work or tempfile.mkdtemp(prefix="mp-scaling-"))
    work.mkdir(parents=True, exist_ok=True)
    tile = str(SHARED_HGT)
    tile_bounds = open_dem(tile).lonlat_bounds()
    mid = {"waypoints": 30, "particles": 100, "threats": 32}
    axes = {
        "waypoints": ("waypoints Nw", [7, 15, 30, 60, 100, 200]),
        "particles": ("particles m", [50, 100, 200, 500, 1000]),
        "threats": ("threat spheres", [0, 8, 32, 128, 512]),
        "dem": ("DEM posts", ["3″ tile 1201²", "1″-sized tile 3601²", "4 × 1″-sized tiles 7201²"]),
        "length": ("route length km", [5, 20, 50, 100, 200]),
    }
    results: dict[str, list] = {}
    for axis in args.axes.split(","):
        label, values = axes[axis]
        rows = []
        print(f"\n{label} (others: Nw {mid['waypoints']}, m {mid['particles']}, {mid['threats']} threats, "
              f"{args.iterations} iterations)")
        print(f"{'value':>26} {'DEM':>11} {'route km':>9} {'load s':>7} {'run s':>7} {'peak MB':>8} feasible")
        for value in values:
            cfg = dict(mid)
            dem, bounds, length = tile, tile_bounds, None
            if axis in ("waypoints", "particles", "threats"):
                cfg[axis] = value
            elif axis == "dem":
                one, tiles = resampled_tiles(work)
                dem = {0: tile, 1: str(one), 2: [str(t) for t in tiles]}[values.index(value)]
                bounds = open_dem(dem).lonlat_bounds()
            else:
                _, tiles = resampled_tiles(work)
                dem = [str(t) for t in tiles]
                bounds = open_dem(dem).lonlat_bounds()
                length = float(value)
            spec = {"scenario": scenario(dem, bounds, cfg["threats"], cfg["waypoints"], length),
                    "path": str(work / "scaling.toml"), "waypoints": cfg["waypoints"], "particles": cfg["particles"],
                    "iterations": args.iterations}
            runs = [run_point(spec) for _ in range(args.repeats)]
            r = next((x for x in runs if "error" in x), None) or dict(
                min(runs, key=lambda x: x["run_s"]), peak_mb=max(x["peak_mb"] for x in runs),
                load_s=min(x["load_s"] for x in runs))
            r["value"] = value
            rows.append(r)
            if "error" in r:
                print(f"{value!s:>26} error: {r['error']}")
                continue
            dem_s = "×".join(str(v) for v in r["dem"])
            print(f"{value!s:>26} {dem_s:>11} {r['direct_km']:>9.1f} {r['load_s']:>7.2f} {r['run_s']:>7.2f} "
                  f"{r['peak_mb']:>8.0f} {r['feasible']}")
        results[axis] = rows
        if axis == "dem" and "error" not in rows[-1]:
            verdict = "meets" if rows[-1]["peak_mb"] <= MEMORY_TARGET_MB else "above"
            print(f"4-tile mosaic peak memory {rows[-1]['peak_mb']:.0f} MB "
                  f"({verdict} the {MEMORY_TARGET_MB:.0f} MB target)")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    draw(results, axes, Path(args.out), args.iterations)


def draw(results: dict, axes: dict, out: Path, iterations: int) -> None:
    """One PNG per axis: run time (left) and peak memory (right) against the axis."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("(matplotlib not installed: no plots)")
        return
    out.mkdir(parents=True, exist_ok=True)
    for axis, rows in results.items():
        ok = [r for r in rows if "error" not in r]
        if not ok:
            continue
        label = axes[axis][0]
        labels = [str(r["value"]) for r in ok]
        xs = list(range(len(ok))) if axis == "dem" else [float(r["value"]) for r in ok]
        fig, ax = plt.subplots(figsize=(5.2, 3.4), dpi=110)
        ax.plot(xs, [r["run_s"] for r in ok], "o-", color="tab:blue", label=f"DCA*PSO run, {iterations} iterations")
        ax.set_xlabel(label)
        ax.set_ylabel("run time s", color="tab:blue")
        if axis == "dem":
            ax.set_xticks(xs, [lb.split(" ")[-1] for lb in labels])
        ax2 = ax.twinx()
        ax2.plot(xs, [r["peak_mb"] for r in ok], "s--", color="tab:red", label="peak memory")
        ax2.set_ylabel("peak resident memory MB", color="tab:red")
        ax.set_ylim(bottom=0)
        ax2.set_ylim(bottom=0)
        ax.set_title(f"scaling with {label}", fontsize=10)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(out / f"scaling_{axis}.png")
        plt.close(fig)
    print(f"plots in {out}")


if __name__ == "__main__":
    main()
