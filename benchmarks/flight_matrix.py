"""Planned against flown: plan missions, fly each in SITL with `fly`, judge the log with `validate`.

    python benchmarks/flight_matrix.py [--scenario FILE ...] [--seeds 1 2 3] [--frames amsl terrain]
        [--endings rtl land] [--sitl arduplane] [--speedup 20] [--out DIR] [--markdown FILE]

One row per flight: the mission (scenario, seed, altitude frame, ending), the firmware, the minimum
clearance of the geometric path (`plan`'s proof) and of the predicted track (the autopilot's tracking
simulated, `mission_planner.tracking`), the flown minimum clearance measured over the DEM from the
autopilot's own log (`validate`, outside the terminal segments), flown − predicted, the largest
cross-track error, the items reached and the verdict.
Targets (issue "What is planned is what is flown"): every item reached, flown clearance ≥
min_clearance_m on every flight, |predicted − flown| ≤ 5 m. The prediction ends the takeoff with the SITL
airframe's climb-out measured on other flights (`SITL_TAKEOFF_CLIMB_DEG`; `--takeoff-climb modelled`: from
the autopilot's parameters alone), as `[vehicle] takeoff_climb_deg` would for a real airframe. Needs the
SITL binary (`arduplane` / `px4` on PATH, sitl/README.md); each flight runs in its own private network
namespace.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGET_DIFF_M = 5.0
# The SITL airframes' takeoff climb-out (`[vehicle] takeoff_climb_deg`, from the start of the run to the takeoff
# altitude), measured by `validate` on flights outside this matrix: ArduPlane SITL's `plane` on the two of
# ../shared/sitl flown by someone else (16.83° to 50 m, 18.44° to 100 m: their mean); PX4 SIH airframe 10041
# with the parameters `fly` sets, on the planted early-takeoff flight (`planted_early_takeoff.py --firmware px4
# --fly`, 13.54° to 200 m). Both climb out unlike their parameters say (ArduPlane SITL at full throttle far
# above TECS_CLMB_MAX; SIH at 12.5 m/s, not FW_AIRSPD_MIN): the airframe's, as the climb rate is.
SITL_TAKEOFF_CLIMB_DEG = {"ardupilot": 17.6, "px4": 13.5}
TAKEOFF_CLIMB = {"measured": SITL_TAKEOFF_CLIMB_DEG, "modelled": {}}


def _cli(*args, timeout: float) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "mission_planner", *map(str, args)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout)


def fly_one(scenario: Path, seed: int, frame: str, ending: str, sitl: str, speedup: float, out: Path,
            takeoff_heading: float | None = None, fly_timeout_s: float = 1500.0,
            time_limit_s: float | None = None, takeoff_climb: dict | None = None) -> dict:
    """Plan, fly and validate one mission; the row of the table."""
    name = f"{scenario.stem}-s{seed}-{frame}-{ending}-{sitl}"
    work = out / name
    work.mkdir(parents=True, exist_ok=True)
    firmware = "px4" if sitl == "px4" else "ardupilot"
    row = {"mission": name, "scenario": scenario.name, "seed": seed, "frame": frame, "ending": ending,
           "firmware": firmware}
    plan, report = work / "mission.plan", work / "plan.json"
    started = time.monotonic()
    heading = [] if takeoff_heading is None else ["--takeoff-heading", takeoff_heading]
    if time_limit_s is not None:
        heading += ["--time-limit", time_limit_s]
    if (takeoff_climb or {}).get(firmware) is not None:
        heading += ["--takeoff-climb", takeoff_climb[firmware]]  # planned with it, as predicted
    res = _cli("plan", scenario, "-o", plan, "--seed", seed, "--altitude-frame", frame, "--ending", ending,
               "--firmware", firmware, "--report", report, "--no-progress", *heading, timeout=600)
    rep = json.loads(report.read_text()) if report.exists() else {}
    row.update(_planned(rep))
    if res.returncode != 0:
        row["verdict"] = f"not planned (exit {res.returncode})"
        return row
    flight = work / "flight"
    res = _cli("fly", scenario, plan, "--sitl", sitl, "--out", flight, "--speedup", speedup, "--timeout",
               fly_timeout_s, "--no-progress", timeout=fly_timeout_s + 200)
    row["fly_exit"] = res.returncode
    if not (sorted(flight.glob("*.BIN")) + sorted(flight.glob("*.ulg"))):
        row["verdict"] = f"no log (fly exit {res.returncode}: {(res.stderr or '').strip().splitlines()[-1:]})"
        return row
    judge(row, scenario, plan, flight, takeoff_climb)
    row["wall_s"] = round(time.monotonic() - started, 1)
    return row


def _planned(rep: dict) -> dict:
    """What the plan report says of the mission: feasible, the geometric proof's minimum clearance, the
    predicted track's (the autopilot's tracking, `mission_planner.tracking`) and the limit."""
    check = rep.get("check") or {}
    return {"planned_feasible": bool(rep.get("feasible")), "proof_min_clearance_m": check.get("min_clearance_m"),
            "predicted_min_clearance_m": (check.get("predicted") or {}).get("min_clearance_m"),
            "min_clearance_limit_m": (check.get("limits") or {}).get("min_clearance_m")}


def judge(row: dict, scenario: Path, plan: Path, flight: Path, takeoff_climb: dict | None = None) -> dict:
    """`validate` of the flight's autopilot log against the plan over the scenario's DEM, into `row`; the
    prediction with the airframe's takeoff climb-out of `takeoff_climb` (firmware → degrees) where it has one."""
    fj = flight / "flight.json"
    info = json.loads(fj.read_text()) if fj.exists() else {}
    row["completed"] = bool(info.get("completed"))
    logs = sorted(flight.glob("*.BIN")) + sorted(flight.glob("*.ulg"))
    val = _cli("validate", "--plan", plan, "--log", logs[-1], "--scenario", scenario, "--json", timeout=600)
    try:
        v = json.loads(val.stdout)
    except json.JSONDecodeError:
        row["verdict"] = f"validate exit {val.returncode}: {val.stderr.strip()[-200:]}"
        return row
    row["flown_min_clearance_m"] = v.get("min_clearance_m")
    row["flown_min_clearance_at"] = v.get("min_clearance_at")
    legs = [leg for leg in v.get("legs", []) if leg.get("flown") and not leg.get("terminal")]
    row["max_cross_track_m"] = max((leg["cross_track_max_m"] for leg in legs if leg["cross_track_max_m"] is not None),
                                   default=None)
    # The cruise legs alone (after the first: the takeoff's climb-out, whose end validate and the proof
    # both take as where it first is min_clearance_m above the ground).
    cruise = [leg["min_clearance_m"] for leg in legs[1:] if leg.get("min_clearance_m") is not None]
    row["flown_cruise_min_clearance_m"] = min(cruise) if cruise else None
    expected = set(v.get("waypoints_expected", []))  # position items (PX4 also reports a DO_LAND_START reached)
    row["reached"] = f"{len(expected & set(v.get('waypoints_reached', [])))}/{len(expected)}"
    row["verdict"] = v.get("verdict")
    row["reasons"] = v.get("reasons", [])
    row["takeoff_climb_flown_deg"] = (v.get("takeoff") or {}).get("climb_deg")
    _predicted_legs(row, scenario, plan, legs, (takeoff_climb or {}).get(row["firmware"]))
    return row


def _predicted_legs(row: dict, scenario: Path, plan: Path, flown_legs: list[dict],
                    takeoff_climb_deg: float | None = None) -> None:
    """The predicted track of the mission as this checkout's proof makes it (`check_mission`, with the
    airframe's measured takeoff climb-out `takeoff_climb_deg` where given), leg by leg beside the flown legs
    (validate's, seq a → b against the prediction's leg ending at stop b): the minimum over the waypoint legs
    both have, their difference, and the spread of the per-leg differences."""
    import statistics

    from mission_planner.checks import check_mission
    from mission_planner.export import read_mission
    from mission_planner.flight import FlightModel
    from mission_planner.scenario import load_scenario

    scen, mission = load_scenario(scenario), read_mission(plan)
    if takeoff_climb_deg is not None and scen.vehicle.takeoff_climb_deg is None:
        scen.vehicle.takeoff_climb_deg = float(takeoff_climb_deg)
    row["takeoff_climb_deg"] = scen.vehicle.takeoff_climb_deg
    model = FlightModel.for_mission(scen, mission)
    model.autopilot_params = flown_params(plan.parent / "flight")
    report = check_mission(scen, mission, model, failsafe=False)
    if report.predicted is None:
        return
    row["predicted_min_clearance_m"] = report.predicted["min_clearance_m"]
    row["takeoff_climb_predicted_deg"] = report.predicted.get("takeoff_climb_deg")
    # validate numbers legs by the autopilot's seq: ArduPilot's seq 0 is home (item k is seq k + 1), PX4's
    # is the first item
    shift = 0 if model.firmware == "px4" else 1
    predicted = {r["item"] + shift: r["min_clearance_m"] for r in report.predicted["legs"]
                 if r["min_clearance_m"] is not None and r.get("item") is not None}
    flown = {leg["to_seq"]: leg["min_clearance_m"] for leg in flown_legs if leg.get("min_clearance_m") is not None}
    both = sorted(set(predicted) & set(flown))
    if not both:
        return
    row["predicted_legs_min_m"] = round(min(predicted[k] for k in both), 1)
    row["flown_legs_min_m"] = round(min(flown[k] for k in both), 1)
    row["diff_m"] = round(row["flown_legs_min_m"] - row["predicted_legs_min_m"], 1)
    per_leg = [abs(flown[k] - predicted[k]) for k in both]
    row["legs_compared"] = len(both)
    row["leg_abs_diff_median_m"] = round(statistics.median(per_leg), 1)
    row["leg_abs_diff_max_m"] = round(max(per_leg), 1)


def flown_params(flight: Path) -> dict[str, float] | None:
    """The parameters `fly` set on the SITL (ArduPlane's vehicle.parm `NAME VALUE` lines, PX4's
    vehicle.params `param set NAME VALUE`): the prediction flies with them."""
    for name in ("vehicle.parm", "vehicle.params"):
        path = flight / name
        if path.exists():
            out = {}
            for ln in path.read_text().splitlines():
                words = ln.split()
                if not words or words[0].startswith("#"):
                    continue
                if words[0] == "param" and len(words) >= 4:
                    words = words[2:]
                try:
                    out[words[0]] = float(words[1])
                except (IndexError, ValueError):
                    continue
            return out
    return None


def rejudge(out: Path, scenarios: dict[str, Path], takeoff_climb: dict | None = None) -> list[dict]:
    """The rows of every flight already under `out` (each folder's plan.json and flight/), validated anew."""
    rows = []
    for work in sorted(p for p in out.iterdir() if (p / "plan.json").exists()):
        rep = json.loads((work / "plan.json").read_text())
        stem = work.name.split("-s")[0]
        seed, frame, ending, sitl = work.name[len(stem) + 2:].split("-")
        row = {"mission": work.name, "scenario": f"{stem}.toml", "seed": int(seed), "frame": frame,
               "ending": ending, "firmware": "px4" if sitl == "px4" else "ardupilot",
               **_planned(rep)}
        if (work / "flight").is_dir() and (sorted((work / "flight").glob("*.BIN"))
                                           + sorted((work / "flight").glob("*.ulg"))):
            judge(row, scenarios[stem], work / "mission.plan", work / "flight", takeoff_climb)
        else:
            row["verdict"] = "not flown"
        rows.append(row)
    return rows


def _fmt(v, nd=1):
    return "—" if v is None else (f"{v:.{nd}f}" if isinstance(v, float) else str(v))


def table(rows: list[dict]) -> list[str]:
    lines = ["| mission | firmware | proof min clearance m | predicted, waypoint legs m | flown, waypoint legs m | "
             "flown − predicted m | per-leg abs diff median / max m | flown min clearance m | max cross-track m | "
             "takeoff climb-out predicted / flown ° | reached | verdict |", "|---" * 12 + "|"]
    for r in rows:
        spread = "—" if r.get("leg_abs_diff_median_m") is None else \
            f"{r['leg_abs_diff_median_m']:.1f} / {r['leg_abs_diff_max_m']:.1f}"
        lines.append(f"| {r['mission']} | {r['firmware']} | {_fmt(r.get('proof_min_clearance_m'))} | "
                     f"{_fmt(r.get('predicted_legs_min_m'))} | {_fmt(r.get('flown_legs_min_m'))} | "
                     f"{_fmt(r.get('diff_m'))} | {spread} | {_fmt(r.get('flown_min_clearance_m'))} | "
                     f"{_fmt(r.get('max_cross_track_m'), 0)} | {_fmt(r.get('takeoff_climb_predicted_deg'))} / "
                     f"{_fmt(r.get('takeoff_climb_flown_deg'))} | {r.get('reached', '—')} | {r.get('verdict')} |")
    return lines


def summary(rows: list[dict]) -> list[str]:
    flown = [r for r in rows if r.get("flown_min_clearance_m") is not None]
    limit = [r for r in flown if r["flown_min_clearance_m"] >= (r.get("min_clearance_limit_m") or 0)]
    close = [r for r in flown if r.get("diff_m") is not None and abs(r["diff_m"]) <= TARGET_DIFF_M]
    done = [r for r in flown if r.get("reached", "").split("/")[0] == r.get("reached", "").split("/")[-1]]
    diffs = sorted(r["diff_m"] for r in flown if r.get("diff_m") is not None)
    out = [f"flights: {len(rows)}, flown and validated: {len(flown)}",
           f"every item reached: {len(done)}/{len(flown)} (target: all)",
           f"flown clearance >= min_clearance_m: {len(limit)}/{len(flown)} (target: all)",
           f"|flown - predicted| <= {TARGET_DIFF_M:g} m on the waypoint legs: {len(close)}/{len(flown)} (target: all)"]
    spread = [r for r in flown if r.get("leg_abs_diff_median_m") is not None]
    if spread:
        legs = sum(r["legs_compared"] for r in spread)
        out.append(f"per leg, |flown - predicted| minimum clearance: median of the flights' medians "
                   f"{sorted(r['leg_abs_diff_median_m'] for r in spread)[len(spread) // 2]:.1f} m, largest "
                   f"{max(r['leg_abs_diff_max_m'] for r in spread):.1f} m over {legs} legs")
    if diffs:
        out.append(f"flown - predicted: min {diffs[0]:+.1f} m, median {diffs[len(diffs) // 2]:+.1f} m, "
                   f"max {diffs[-1]:+.1f} m")
    for fw in sorted({r["firmware"] for r in flown}):
        climbs = sorted(r["takeoff_climb_flown_deg"] for r in flown
                        if r["firmware"] == fw and r.get("takeoff_climb_flown_deg") is not None)
        told = sorted({r.get("takeoff_climb_predicted_deg") for r in flown if r["firmware"] == fw} - {None})
        if climbs:
            out.append(f"{fw} takeoff climb-out flown {climbs[0]:.1f}–{climbs[-1]:.1f}° "
                       f"(predicted {', '.join(f'{c:g}' for c in told) or '—'}°)")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", nargs="+", type=Path, default=[ROOT / "examples" / "jacksboro.toml"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3])
    ap.add_argument("--frames", nargs="+", default=["amsl"], choices=["amsl", "relative", "terrain"])
    ap.add_argument("--endings", nargs="+", default=["rtl"], choices=["rtl", "land", "loiter"])
    ap.add_argument("--sitl", default="arduplane", choices=["arduplane", "px4"])
    ap.add_argument("--speedup", type=float, default=20.0)
    ap.add_argument("--takeoff-heading", type=float, default=None,
                    help="plan --takeoff-heading (default with --sitl px4: 0, since PX4 SIH starts facing north)")
    ap.add_argument("--fly-timeout", type=float, default=1500.0, help="fly --timeout, wall seconds per flight")
    ap.add_argument("--time-limit", type=float, default=None,
                    help="plan --time-limit (default: plan's; a loaded machine running SITLs needs more)")
    ap.add_argument("--out", type=Path, default=Path("flight-matrix"))
    ap.add_argument("--markdown", type=Path, help="also write the table and summary here")
    ap.add_argument("--rejudge", action="store_true", help="fly nothing: validate the flights already in --out")
    ap.add_argument("--takeoff-climb", choices=sorted(TAKEOFF_CLIMB), default="measured",
                    help="the prediction's takeoff climb-out: the SITL airframes' measured on other flights "
                         "(SITL_TAKEOFF_CLIMB_DEG; a scenario's own [vehicle] takeoff_climb_deg wins), or "
                         "modelled from the autopilot's parameters")
    args = ap.parse_args()
    if args.rejudge:
        rows = rejudge(args.out, {s.stem: s.resolve() for s in args.scenario}, TAKEOFF_CLIMB[args.takeoff_climb])
        print("\n".join([*table(rows), "", *summary(rows)]))
        if args.markdown:
            args.markdown.write_text("\n".join([*table(rows), "", *(f"- {s}" for s in summary(rows))]) + "\n")
        return
    rows = []
    results = args.out / "results.jsonl"
    args.out.mkdir(parents=True, exist_ok=True)
    for scenario in args.scenario:
        for seed in args.seeds:
            for frame in args.frames:
                for ending in args.endings:
                    if args.sitl == "px4" and frame == "terrain":
                        continue  # PX4 has no terrain frame
                    heading = args.takeoff_heading if args.takeoff_heading is not None else \
                        (0.0 if args.sitl == "px4" else None)
                    row = fly_one(scenario.resolve(), seed, frame, ending, args.sitl, args.speedup, args.out, heading,
                                  args.fly_timeout, args.time_limit, TAKEOFF_CLIMB[args.takeoff_climb])
                    rows.append(row)
                    with results.open("a") as fh:
                        fh.write(json.dumps(row) + "\n")
                    print(table([row])[-1], flush=True)
    print("\n".join(["", *table(rows), "", *summary(rows)]))
    if args.markdown:
        args.markdown.write_text("\n".join([*table(rows), "", *(f"- {s}" for s in summary(rows))]) + "\n")


if __name__ == "__main__":
    main()
