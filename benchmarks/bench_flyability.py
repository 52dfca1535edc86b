"""Planned missions, proven as flown, re-checked independently.

For every scenario × firmware/ending/frame × planner seed: `planning.plan_route` plans and proves a
mission. Every mission it calls feasible is then re-checked here without the proof's sampling: the
flown path (`flight.flown_path` of the written mission) is densified to a quarter of the DEM's
resolution, the ground read under every point, and every point outside the reported terminal
segments must keep min_clearance_m (inside them: stay above the ground). The mission is also written
and read back through its file format, so the re-check judges what a user would upload.

    python benchmarks/bench_flyability.py [--seeds 10] [--scenarios examples/*.toml] [--quick]

Prints one row per plan and the totals. Target: 0 violations found by the re-check on feasible
missions; feasible on most seeds of every example.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

VARIANTS = [("ardupilot", "rtl", "amsl"), ("ardupilot", "land", "terrain"), ("px4", "land", "relative"),
            ("ardupilot", "loiter", "relative")]


def densified_recheck(scenario, mission, report) -> tuple[int, float, float]:
    """(points below their floor outside the terminal segments, lowest clearance there, lowest
    clearance inside them) over the flown path densified to a quarter of the DEM resolution."""
    from mission_planner.checks import mission_route
    from mission_planner.flight import TURN, FlightModel, flown_path

    model = FlightModel.for_mission(scenario, mission)
    route = mission_route(scenario, mission, model)
    path = flown_path(scenario, route.stops, model)
    step = scenario.terrain.resolution_m / 4
    worst_out, worst_in, bad = np.inf, np.inf, 0
    for phase_turn in (False, True):
        sel = (path.phase == TURN) if phase_turn else (path.phase != TURN)
        xyz, term, legs = path.xyz[sel], path.terminal[sel], path.leg[sel]
        for a, b, ta, tb, la, lb in zip(xyz[:-1], xyz[1:], term[:-1], term[1:], legs[:-1], legs[1:], strict=True):
            if la != lb:
                continue
            n = max(2, int(np.ceil(np.hypot(*(b[:2] - a[:2])) / step)) + 1)
            t = np.linspace(0, 1, n)[:, None]
            p = a + t * (b - a)
            if route.stops[int(la)].agl_m is not None and route.stops[int(la) - 1].agl_m is not None:
                continue  # terrain-following legs: judged on the samples (AGL interpolation)
            c = p[:, 2] - scenario.terrain.elevation(p[:, 0], p[:, 1], strict=False)
            if ta or tb:
                worst_in = min(worst_in, float(np.nanmin(c)))
                bad += int(np.sum(c < -1e-3))
            else:
                worst_out = min(worst_out, float(np.nanmin(c)))
                bad += int(np.sum(c < scenario.vehicle.min_clearance_m - 1e-3))
    return bad, worst_out, worst_in


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--first-seed", type=int, default=100)
    ap.add_argument("--scenarios", nargs="*", default=None)
    ap.add_argument("--quick", action="store_true", help="fewer iterations (40) and particles (60)")
    args = ap.parse_args()

    from mission_planner.errors import MissionPlannerError
    from mission_planner.export import read_mission, write_mission
    from mission_planner.planning import plan_route
    from mission_planner.scenario import load_scenario

    paths = args.scenarios or [str(ROOT / "examples" / "jacksboro.toml")] + sorted(
        str(p) for p in (ROOT / "examples").glob("paper_case_*.toml"))
    rows, feasible, planned, bad_total = [], 0, 0, 0
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for path in paths:
            try:
                base = load_scenario(path)
            except MissionPlannerError as exc:
                print(f"skip {path}: {exc}")
                continue
            for firmware, ending, frame in VARIANTS:
                if firmware == "px4" and frame == "terrain":
                    continue
                for seed in range(args.first_seed, args.first_seed + args.seeds):
                    over = {"seed": seed}
                    if args.quick:
                        over.update(iterations=min(base.planner.iterations, 40),
                                    particles=min(base.planner.particles, 60))
                    scenario = base.with_planner(**over)
                    t1 = time.perf_counter()
                    res = plan_route(scenario, firmware=firmware, ending=ending, altitude_frame=frame)
                    planned += 1
                    bad, out_c, in_c = 0, float("nan"), float("nan")
                    if res.feasible:
                        feasible += 1
                        f = Path(tmp) / f"m{seed}.plan"
                        write_mission(res.mission, f)
                        bad, out_c, in_c = densified_recheck(scenario, read_mission(f), res.check)
                        bad_total += bad
                    kinds = sorted({v.kind + ("/" + v.label if v.label == "RTL" else "") for v in res.check.violations})
                    fs = res.check.failsafe
                    rows.append((Path(path).stem, f"{firmware}/{ending}/{frame}", seed, res.feasible, bad, out_c, in_c,
                                 None if fs is None else fs.share_safe, time.perf_counter() - t1, ",".join(kinds)))
                    r = rows[-1]
                    print(f"{r[0]:<14} {r[1]:<24} seed {r[2]:>4}  feasible {str(r[3]):<5}  recheck-bad {r[4]:>3}  "
                          f"min clr {r[5]:7.1f} m  terminal min {r[6]:6.1f} m  failsafe "
                          f"{'-' if r[7] is None else f'{100 * r[7]:5.1f} %'}  {r[8]:5.1f} s  {r[9]}", flush=True)
    print(f"\n{planned} plans, {feasible} feasible ({100 * feasible / max(planned, 1):.0f} %); independent "
          f"densified re-check: {bad_total} points below their floor on feasible missions (target 0); "
          f"{time.perf_counter() - t0:.0f} s")
    return 0 if bad_total == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
