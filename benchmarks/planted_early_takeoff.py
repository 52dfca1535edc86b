"""A planted fault: a dive right after the takeoff, which only an early takeoff end flies into the hillside.

    python benchmarks/planted_early_takeoff.py [--firmware arduplane|px4] [--out DIR] [--fly] [--speedup S]

Two cases on the built-in Jacksboro DEM, each a takeoff, a descent to a waypoint and a level leg to a final
loiter, straight ahead:

- **arduplane** (examples/jacksboro.toml's vehicle): home on a hilltop (36.64128, -84.30509, 793.6 m), a
  takeoff to 160 m on 174° true, then a 9.4° descent to 2.1 km out.
- **px4** (examples/px4_sih_valley.toml's vehicle, SIH's north launch): home at 36.58913, -84.19788 (314.8 m),
  a takeoff to 200 m, then a 7.3° descent to 2.1 km out over rising ground (never below home: SIH's ground).

Both keep `min_clearance_m` on the geometric path, and the autopilot's track started where the geometric
model ends the climb (the takeoff item) keeps 60–72 m: the proof as it was before the takeoff's end was
modelled passed them. Both autopilots end a takeoff on altitude alone (`Plane::verify_takeoff`, PX4
`MissionBlock`), sooner than that, and start down at once: the proof now judges the first legs from the
predicted and the steepest takeoff end and must fail both (exit 1, "tracking" on leg 2). With `--fly` the
mission is flown anyway in SITL (`fly --sitl arduplane` at --speedup 20, `--sitl px4` at 10; the SITL binary
needed) and `validate` measures what the aircraft really kept over the DEM. Prints each figure.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
# scenario, home lat/lon, launch heading (true), takeoff height, waypoint distance from home, dive, NAV_TAKEOFF
# param 1, final loiter radius, SITL speed-up
CASES = {
    "arduplane": ("jacksboro.toml", 36.64127607, -84.30508989, 174.0, 160.0, 2105.9, 9.4, 15.0, 60.0, 20.0),
    "px4": ("px4_sih_valley.toml", 36.58913213, -84.19788070, 0.0, 200.0, 2122.7, 7.3, 8.0, 80.0, 10.0),
}


def write_case(out: Path, firmware: str = "arduplane") -> tuple[Path, Path]:
    """The scenario (the example with its start moved to the case's home and its launch heading set) and the
    mission (.plan) of one case."""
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

    example, lat, lon, heading, takeoff_m, out_m, dive_deg, pitch, loiter_m, _ = CASES[firmware]
    text = (ROOT / "examples" / example).read_text()
    text = re.sub(r"\[start\]\nlat = [-0-9.]+\nlon = [-0-9.]+\n", f"[start]\nlat = {lat}\nlon = {lon}\n", text)
    text = re.sub(r"\ntakeoff_heading_deg = [-0-9.]+\n", "\n", text)
    text = text.replace(f'[mission]\nfirmware = "{_firmware_key(firmware)}"\n',
                        f'[mission]\nfirmware = "{_firmware_key(firmware)}"\ntakeoff_heading_deg = {heading:g}\n')
    assert f"lat = {lat}" in text and "takeoff_heading_deg" in text, "the example's layout changed"
    out.mkdir(parents=True, exist_ok=True)
    scenario_path = out / f"planted_early_takeoff_{firmware}.toml"
    scenario_path.write_text(text)
    sc = load_scenario(scenario_path)
    home = sc.to_local(np.array([[lat, lon, 0.0]]))[0]
    home[2] = float(sc.terrain.elevation(home[:1], home[1:2], strict=False)[0])
    psi = math.radians(90.0 - heading)
    u = np.array([math.cos(psi), math.sin(psi)])
    item = takeoff_climb_end(home, u, home[2] + takeoff_m, sc.vehicle)
    run = float(np.hypot(*(item[:2] - home[:2])))
    z2 = home[2] + takeoff_m - (out_m - run) * math.tan(math.radians(dive_deg))
    pts = [home, item, np.array([*(home[:2] + u * out_m), z2]), np.array([*(home[:2] + u * (out_m + 1200.0)), z2])]
    lla = sc.to_geodetic(np.array(pts))
    nan = float("nan")

    def item_at(cmd, k, params):
        return MissionItem(cmd, FRAME_GLOBAL, params, float(lla[k][0]), float(lla[k][1]), round(float(pts[k][2]), 2))

    items = [item_at(NAV_TAKEOFF, 1, (pitch, 0, 0, nan)), item_at(NAV_WAYPOINT, 2, (0, 0, 0, nan)),
             item_at(NAV_WAYPOINT, 3, (0, 0, 0, nan)), item_at(NAV_LOITER_UNLIM, 3, (0, 0, loiter_m, nan))]
    mission = Mission(items=items, home=(float(lla[0][0]), float(lla[0][1]), round(float(home[2]), 2)),
                      firmware=_firmware_key(firmware), cruise_speed_ms=sc.vehicle.airspeed_ms)
    plan_path = out / f"planted_early_takeoff_{firmware}.plan"
    plan_path.write_text(plan_text(mission))
    return scenario_path, plan_path


def _firmware_key(firmware: str) -> str:
    return "ardupilot" if firmware == "arduplane" else "px4"


def _cli(*args, timeout: float = 900) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mission_planner", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--firmware", choices=sorted(CASES), default="arduplane")
    ap.add_argument("--out", type=Path, default=Path("planted-early-takeoff"))
    ap.add_argument("--fly", action="store_true", help="fly it in SITL and validate the log")
    ap.add_argument("--speedup", type=float, default=None, help="SITL speed-up (default 20 ArduPlane, 10 PX4)")
    args = ap.parse_args()
    scenario, plan = write_case(args.out, args.firmware)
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
    flight = args.out / f"flight-{args.firmware}"
    fly = _cli("fly", scenario, plan, "--sitl", args.firmware, "--out", flight, "--speedup",
               args.speedup or CASES[args.firmware][-1], "--timeout", 600, "--no-progress")
    print(f"fly exit {fly.returncode}")
    logs = sorted(flight.glob("*.BIN")) + sorted(flight.glob("*.ulg"))
    if not logs:
        print((fly.stderr or fly.stdout).strip()[-400:])
        return
    val = json.loads(_cli("validate", "--plan", plan, "--log", logs[-1], "--scenario", scenario, "--json").stdout)
    print(f"flown: min clearance {val['min_clearance_m']:.1f} m at {val['min_clearance_at']}, verdict "
          f"{val['verdict']} ({'; '.join(val.get('reasons', []))})")


if __name__ == "__main__":
    main()
