"""A planted fault: a dive right after the takeoff, which only an early takeoff end flies into the hillside.

    python benchmarks/planted_early_takeoff.py [--out DIR] [--fly] [--speedup 20]

On the built-in Jacksboro DEM: home on a hilltop (36.64128, -84.30509, 793.6 m), a takeoff to 160 m on
174° true, then a 9.4° descent to a waypoint 2.1 km out and a level leg to a final loiter. The geometric
path keeps 41.5 m outside the terminal segments, and the autopilot's track started where the geometric
model ends the climb (the takeoff item, 753 m out at 12°) keeps 60.5 m: the proof as it was before the
takeoff's end was modelled passed it. ArduPlane ends a takeoff on altitude alone (`Plane::verify_takeoff`)
and climbs out steeper than 12°, so it starts the descent sooner: the proof now judges the first legs from
the predicted end (its pitch, 15°) and the steepest one (22°) and must fail it (exit 1, "tracking" on leg
2). With `--fly` the mission is flown anyway in ArduPlane SITL (`fly --sitl arduplane`, the SITL binary
needed) and `validate` measures what the aircraft really kept over the DEM. Prints each figure.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
HOME_LAT, HOME_LON = 36.64127607, -84.30508989
HEADING_DEG = 174.0  # true; the frame angle 276° from east
TAKEOFF_M, OUT_M, DIVE_DEG = 160.0, 2105.9, 9.4


def write_case(out: Path) -> tuple[Path, Path]:
    """The scenario (the Jacksboro example with its start moved to the hilltop) and the mission (.plan)."""
    from mission_planner.export.qgc_plan import plan_text
    from mission_planner.flight import takeoff_climb_end
    from mission_planner.mission import (
        FRAME_GLOBAL,
        NAV_LOITER_UNLIM,
        NAV_TAKEOFF,
        NAV_WAYPOINT,
        Mission,
        MissionItem,
    )
    from mission_planner.scenario import load_scenario

    text = (ROOT / "examples" / "jacksboro.toml").read_text()
    text = text.replace("[start]\nlat = 36.60\nlon = -84.38\n", f"[start]\nlat = {HOME_LAT}\nlon = {HOME_LON}\n")
    text = text.replace('[mission]\nfirmware = "ardupilot"\n',
                        f'[mission]\nfirmware = "ardupilot"\ntakeoff_heading_deg = {HEADING_DEG:g}\n')
    out.mkdir(parents=True, exist_ok=True)
    scenario_path = out / "planted_early_takeoff.toml"
    scenario_path.write_text(text)
    sc = load_scenario(scenario_path)
    home = sc.to_local(np.array([[HOME_LAT, HOME_LON, 0.0]]))[0]
    home[2] = float(sc.terrain.elevation(home[:1], home[1:2], strict=False)[0])
    psi = math.radians(90.0 - HEADING_DEG)
    u = np.array([math.cos(psi), math.sin(psi)])
    item = takeoff_climb_end(home, u, home[2] + TAKEOFF_M, sc.vehicle)
    run = float(np.hypot(*(item[:2] - home[:2])))
    z2 = home[2] + TAKEOFF_M - (OUT_M - run) * math.tan(math.radians(DIVE_DEG))
    wp2 = np.array([*(home[:2] + u * OUT_M), z2])
    wp3 = np.array([*(home[:2] + u * (OUT_M + 1200.0)), z2])
    lla = sc.to_geodetic(np.array([home, item, wp2, wp3]))
    nan = float("nan")

    def item_at(cmd, k, params):
        return MissionItem(cmd, FRAME_GLOBAL, params, float(lla[k][0]), float(lla[k][1]),
                           round(float([home, item, wp2, wp3][k][2]), 2))

    items = [item_at(NAV_TAKEOFF, 1, (15.0, 0, 0, nan)), item_at(NAV_WAYPOINT, 2, (0, 0, 0, nan)),
             item_at(NAV_WAYPOINT, 3, (0, 0, 0, nan)), item_at(NAV_LOITER_UNLIM, 3, (0, 0, 60.0, nan))]
    mission = Mission(items=items, home=(float(lla[0][0]), float(lla[0][1]), round(float(home[2]), 2)),
                      firmware="ardupilot", cruise_speed_ms=sc.vehicle.airspeed_ms)
    plan_path = out / "planted_early_takeoff.plan"
    plan_path.write_text(plan_text(mission))
    return scenario_path, plan_path


def _cli(*args, timeout: float = 900) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mission_planner", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("planted-early-takeoff"))
    ap.add_argument("--fly", action="store_true", help="fly it in ArduPlane SITL and validate the log")
    ap.add_argument("--speedup", type=float, default=20.0)
    args = ap.parse_args()
    scenario, plan = write_case(args.out)
    res = _cli("check", scenario, plan, "--json")
    rep = json.loads(res.stdout)
    pred = rep["predicted"]
    ends = {e["end"]: e["min_clearance_m"] for e in pred["takeoff_ends"]}
    print(f"wrote {scenario} and {plan}")
    print(f"check exit {res.returncode} (target 1): geometric path {rep['min_clearance_m']:.1f} m; predicted track "
          f"from the takeoff item (the proof before round 5) {ends['latest']:.1f} m, climbing out at "
          f"{pred['takeoff_climb_deg']:g}° {pred['min_clearance_m']:.1f} m, at the steepest judged "
          f"{ends['earliest']:.1f} m; limit {rep['limits']['min_clearance_m']:g} m + 6 m")
    for v in rep["violations"]:
        print(f"  {v['kind']} leg {v['index']}: {v['message']}")
    if not args.fly:
        return
    flight = args.out / "flight"
    fly = _cli("fly", scenario, plan, "--sitl", "arduplane", "--out", flight, "--speedup", args.speedup,
               "--timeout", 600, "--no-progress")
    print(f"fly exit {fly.returncode}")
    logs = sorted(flight.glob("*.BIN"))
    if not logs:
        print((fly.stderr or fly.stdout).strip()[-400:])
        return
    val = json.loads(_cli("validate", "--plan", plan, "--log", logs[-1], "--scenario", scenario, "--json").stdout)
    print(f"flown: min clearance {val['min_clearance_m']:.1f} m at {val['min_clearance_at']}, verdict "
          f"{val['verdict']} ({'; '.join(val.get('reasons', []))})")


if __name__ == "__main__":
    main()
