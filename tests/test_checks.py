"""The fixed-wing checker (SPEC.md §6) on the real SRTM tile N44W072 (White Mountains, NH).

Routes run west → east at 2200 m AMSL across the Presidential Range; Mt Washington (1917 m) is at
44.2706 N, 71.3033 W. Each planted violation (a leg through the ridge, a 120° turn, a 30° climb, a
leg through a threat) must be found with its index, value and limit; a route that clears everything
must pass. The CLI is run on .plan files written here in QGroundControl's format.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from mission_planner.checks import check_mission, check_route, mission_route
from mission_planner.cli import main
from mission_planner.mission import Mission, MissionItem
from tests.conftest import require_shared

MT_WASHINGTON = (44.2706, -71.3033)
CRUISE_M = 2200.0
THREAT = {"name": "radar", "lat": 44.34, "lon": -71.30, "alt_amsl_m": 2200.0, "radius_m": 2500.0}


def scenario_text(dem: str) -> str:
    t = THREAT
    return f"""
name = "presidential"
[terrain]
dem = "{dem}"
[start]
lat = 44.27
lon = -71.50
alt_amsl_m = {CRUISE_M}
[goal]
lat = 44.27
lon = -71.10
alt_amsl_m = {CRUISE_M}
[[threats]]
name = "{t['name']}"
lat = {t['lat']}
lon = {t['lon']}
alt_amsl_m = {t['alt_amsl_m']}
radius_m = {t['radius_m']}
[vehicle]
airspeed_ms = 18
max_bank_deg = 45
max_turn_deg = 60
max_climb_deg = 12
max_dive_deg = 12
min_clearance_m = 40
[space]
z_max_m = 3500
"""


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory):
    dem = require_shared("dems/N44W072.hgt")
    path = tmp_path_factory.mktemp("checks") / "presidential.toml"
    path.write_text(scenario_text(str(dem)))
    return path


@pytest.fixture(scope="module")
def scenario(scenario_file):
    from mission_planner.scenario import load_scenario

    return load_scenario(scenario_file)


def lla_route(scenario, lla) -> np.ndarray:
    return scenario.to_local(np.array(lla, dtype=float))


def clean_lla() -> list[list[float]]:
    """Over the range at 2200 m (≥ 280 m above Mt Washington) with gentle turns, south of the threat."""
    return [[44.27, -71.50, CRUISE_M], [44.25, -71.40, CRUISE_M], [44.27, -71.30, CRUISE_M],
            [44.25, -71.20, CRUISE_M], [44.27, -71.10, CRUISE_M]]


def kinds(report) -> list[tuple[str, int]]:
    return [(v.kind, v.index) for v in report.violations]


def test_clean_route_passes(scenario) -> None:
    report = check_route(scenario, lla_route(scenario, clean_lla()))
    assert report.feasible, kinds(report)
    assert report.min_clearance_m > 250  # over Mt Washington's summit
    lat, lon = report.min_clearance_where
    assert abs(lat - MT_WASHINGTON[0]) < 0.01 and abs(lon - MT_WASHINGTON[1]) < 0.01
    assert 0 < report.max_turn_deg < 60
    assert report.max_climb_deg == 0.0 and report.max_dive_deg == 0.0
    direct = np.linalg.norm(np.diff(lla_route(scenario, clean_lla()), axis=0), axis=1).sum()
    assert report.length_m == pytest.approx(direct)


def test_leg_through_the_ridge(scenario) -> None:
    lla = [[44.27, -71.50, CRUISE_M], [44.27, -71.38, 1700.0], [44.27, -71.22, 1700.0],
           [44.27, -71.10, CRUISE_M]]
    report = check_route(scenario, lla_route(scenario, lla))
    hits = [v for v in report.violations if v.kind == "clearance" and v.index == 2]
    assert hits, kinds(report)
    v = hits[0]
    assert v.limit == 40 and v.value < -150  # ~1700 − 1900 m
    assert abs(v.where[0] - MT_WASHINGTON[0]) < 0.01 and abs(v.where[1] - MT_WASHINGTON[1]) < 0.01
    assert report.min_clearance_m == pytest.approx(v.value)
    assert not report.feasible


def test_clearance_is_checked_at_dem_resolution_not_at_waypoints(scenario) -> None:
    """Both waypoints far above ground, the ridge between them: only dense sampling finds it."""
    lla = [[44.27, -71.50, CRUISE_M], [44.2706, -71.40, 1850.0], [44.2706, -71.20, 1850.0],
           [44.27, -71.10, CRUISE_M]]
    pts = lla_route(scenario, lla)
    ground = scenario.terrain.elevation(pts[1:3, 0], pts[1:3, 1])
    assert (pts[1:3, 2] - ground > 300).all()
    report = check_route(scenario, pts)
    assert ("clearance", 2) in kinds(report)


def test_120_degree_turn(scenario) -> None:
    s, g = scenario.start, scenario.goal
    w1 = s + [8000.0, 0.0, 0.0]
    heading = math.radians(120.0)  # from east (0°) to 120°: a 120° heading change at W1
    w2 = w1 + 4000.0 * np.array([math.cos(heading), math.sin(heading), 0.0])
    report = check_route(scenario, np.array([s, w1, w2, g]))
    turns = {v.index: v for v in report.violations if v.kind == "turn"}
    assert 1 in turns, kinds(report)
    assert turns[1].value == pytest.approx(120.0, abs=0.01) and turns[1].limit == 60
    assert report.max_turn_deg >= 120.0 - 0.01


def test_turn_needs_straight_leg(scenario) -> None:
    """A 50° turn (under θ_max) whose R·tan(θ/2) does not fit in half of a short leg."""
    s, g = scenario.start, scenario.goal
    r = scenario.vehicle.turn_radius_m
    w1 = s + [8000.0, 0.0, 0.0]
    w2 = w1 + 0.5 * r * np.array([math.cos(math.radians(50)), math.sin(math.radians(50)), 0.0])
    report = check_route(scenario, np.array([s, w1, w2, g]))
    legs = {v.index: v for v in report.violations if v.kind == "turn_leg"}
    assert 1 in legs, kinds(report)
    assert legs[1].value == pytest.approx(r * math.tan(math.radians(25)), rel=1e-6)
    assert legs[1].limit == pytest.approx(0.25 * r, rel=1e-6)  # half of the 0.5 R leg
    assert ("turn", 1) not in kinds(report)


def test_30_degree_climb(scenario) -> None:
    s = scenario.start
    w1 = s + [3000.0, 0.0, 3000.0 * math.tan(math.radians(30))]
    w2 = w1 + [12000.0, 0.0, 0.0]
    w3 = w2 + [12000.0, 0.0, -(w2[2] - CRUISE_M)]  # back down at ~8°
    report = check_route(scenario, np.array([s, w1, w2, w3, scenario.goal]))
    climbs = [v for v in report.violations if v.kind == "climb"]
    assert [v.index for v in climbs] == [1], kinds(report)
    assert climbs[0].value == pytest.approx(30.0, abs=1e-6) and climbs[0].limit == 12
    assert report.max_climb_deg == pytest.approx(30.0, abs=1e-6)
    assert not [v for v in report.violations if v.kind == "dive"]


def test_steep_dive(scenario) -> None:
    s = scenario.start
    w1 = s + [3000.0, 0.0, 0.0]
    w2 = w1 + [1000.0, 0.0, -1000.0 * math.tan(math.radians(20))]
    report = check_route(scenario, np.array([s, w1, w2, scenario.goal]))
    dives = [v for v in report.violations if v.kind == "dive"]
    assert dives and dives[0].index == 2 and dives[0].value == pytest.approx(20.0, abs=1e-6)


def test_leg_through_a_threat(scenario) -> None:
    centre = lla_route(scenario, [[THREAT["lat"], THREAT["lon"], THREAT["alt_amsl_m"]]])[0]
    s, g = scenario.start, scenario.goal
    a = centre + [-9000.0, 0.0, 0.0]
    b = centre + [9000.0, 0.0, 0.0]
    report = check_route(scenario, np.array([s, a, b, g]))
    threats = [v for v in report.violations if v.kind == "threat"]
    assert [v.index for v in threats] == [2], kinds(report)
    assert threats[0].value == pytest.approx(2 * THREAT["radius_m"], rel=1e-9)  # through the centre
    assert "radar" in threats[0].message
    assert abs(threats[0].where[0] - THREAT["lat"]) < 0.005


def test_turn_arc_cuts_the_corner(scenario) -> None:
    """A waypoint just beyond a summit with a tight turn: the legs clear it, the turn arc does not."""
    from mission_planner.scenario import Vehicle

    peak = lla_route(scenario, [[*MT_WASHINGTON, 0.0]])[0]
    ground_peak = float(scenario.terrain.elevation(peak[0], peak[1]))
    z = ground_peak + 25.0
    wide = Vehicle(airspeed_ms=40.0, max_bank_deg=20.0, max_turn_deg=120.0, min_clearance_m=40.0)
    sc = _with_vehicle(scenario, wide)
    r = sc.vehicle.turn_radius_m  # ~450 m
    # A 90° corner whose arc passes over the summit: the corner point is offset from the peak
    # along the bisector by the distance between a corner and its arc's midpoint.
    cut = r * (1 / math.cos(math.radians(45)) - 1)
    corner = peak[:2] + cut * np.array([1.0, 1.0]) / math.sqrt(2)  # the arc bulges south-west
    a = np.array([corner[0] - 6000.0, corner[1], z])
    c = np.array([corner[0], corner[1], z])
    b = np.array([corner[0], corner[1] - 6000.0, z])
    report = check_route(sc, np.array([a, c, b]))
    arcs = [v for v in report.violations if v.kind == "clearance" and v.element == "waypoint"]
    assert [v.index for v in arcs] == [1], kinds(report)
    assert arcs[0].value < 40 and abs(arcs[0].where[0] - MT_WASHINGTON[0]) < 0.003
    assert not [v for v in report.violations if v.kind == "clearance" and v.element == "leg"], kinds(report)


def _with_vehicle(scenario, vehicle):
    import dataclasses

    return dataclasses.replace(scenario, vehicle=vehicle)


def test_waypoint_outside_the_dem(scenario) -> None:
    s, g = scenario.start, scenario.goal
    far = s + [0.0, -200_000.0, 0.0]
    report = check_route(scenario, np.array([s, far, g]))
    assert ("outside", 1) in kinds(report)


# --- missions and the CLI --------------------------------------------------------------------------
def plan_json(home, items) -> dict:
    """A QGroundControl .plan (as QGC writes it) with SimpleItems (command, frame, lat, lon, alt)."""
    out = []
    for k, (command, frame, lat, lon, alt) in enumerate(items):
        mode = {0: 2, 3: 1, 10: 4}[frame]
        out.append({"AMSLAltAboveTerrain": None, "Altitude": alt, "AltitudeMode": mode, "autoContinue": True,
                    "command": command, "doJumpId": k + 1, "frame": frame,
                    "params": [0, 0, 0, None, lat, lon, alt], "type": "SimpleItem"})
    return {"fileType": "Plan", "groundStation": "QGroundControl", "version": 1,
            "geoFence": {"circles": [], "polygons": [], "version": 2},
            "rallyPoints": {"points": [], "version": 2},
            "mission": {"cruiseSpeed": 18, "firmwareType": 3, "hoverSpeed": 5, "vehicleType": 1, "version": 2,
                        "plannedHomePosition": list(home), "items": out}}


def write_plan(path, lla, home=None) -> str:
    home = home or (lla[0][0], lla[0][1], 500.0)
    path.write_text(json.dumps(plan_json(home, [(16, 0, la, lo, al) for la, lo, al in lla]), indent=2))
    return str(path)


def test_mission_frames_and_takeoff(scenario) -> None:
    home_ground = float(scenario.terrain.elevation_latlon(44.27, -71.50))
    home = (44.27, -71.50, home_ground)
    w = clean_lla()
    lat, lon = w[1][0], w[1][1]
    ground_w1 = float(scenario.terrain.elevation_latlon(lat, lon))
    items = [MissionItem(22, 3, x=0.0, y=0.0, z=100.0),  # takeoff at home, 100 m above it
             MissionItem(16, 3, x=lat, y=lon, z=CRUISE_M - home_ground),
             MissionItem(16, 10, x=w[2][0], y=w[2][1], z=500.0),
             MissionItem(178, 2, params=(0.0, 20.0, -1.0, 0.0)),  # DO_CHANGE_SPEED: no position
             MissionItem(16, 0, x=w[3][0], y=w[3][1], z=CRUISE_M),
             MissionItem(16, 6, x=w[4][0], y=w[4][1], z=CRUISE_M - home_ground)]
    route = mission_route(scenario, Mission(items=items, home=home))
    assert route.labels[0] == "home" and route.items[0] is None
    assert route.items[1:] == [0, 1, 2, 4, 5]
    assert [s.kind for s in route.stops] == ["home", "takeoff", "waypoint", "waypoint", "waypoint", "waypoint"]
    # The takeoff ends where its climb from home, toward the first waypoint, reaches 100 m above home.
    climb = math.radians(min(scenario.vehicle.takeoff_pitch_deg, scenario.vehicle.max_climb_deg))
    run = float(np.hypot(*(route.points[1, :2] - route.points[0, :2])))
    assert route.points[1, 2] == pytest.approx(home_ground + 100.0)
    assert run == pytest.approx(100.0 / math.tan(climb), rel=1e-6)
    assert route.points[2, 2] == pytest.approx(CRUISE_M)  # relative to home
    ground_w2 = float(scenario.terrain.elevation_latlon(w[2][0], w[2][1]))
    assert route.points[3, 2] == pytest.approx(ground_w2 + 500.0)  # above terrain
    assert route.stops[3].agl_m == 500.0
    assert route.points[4, 2] == pytest.approx(CRUISE_M) and route.points[5, 2] == pytest.approx(CRUISE_M)
    assert ground_w1 < CRUISE_M
    report = check_mission(scenario, Mission(items=items, home=home))
    assert any("DO" in n or "command 178" in n for n in report.notes)
    # Only the climb-out near the ground is terminal, and it is short: the rest of leg 1 is judged.
    (takeoff,) = [t for t in report.terminal if t["phase"] == "takeoff"]
    assert takeoff["leg"] == 1 and 0 < takeoff["length_m"] <= run + 1
    judged = ~report.flown.terminal & (report.flown.leg == 1)
    assert judged.any()


def test_cli_check_clean_and_violating(scenario_file, tmp_path) -> None:
    runner = CliRunner()
    clean = write_plan(tmp_path / "clean.plan", clean_lla())
    r = runner.invoke(main, ["check", str(scenario_file), clean])
    assert r.exit_code == 0, r.output
    assert "summary: feasible" in r.output and "min clearance" in r.output

    bad = clean_lla()
    bad[2][2] = 1700.0  # the middle waypoint down into the range: legs 2 and 3 hit the ridge
    ridge = write_plan(tmp_path / "ridge.plan", bad)
    r = runner.invoke(main, ["check", str(scenario_file), ridge])
    assert r.exit_code == 1, r.output
    first = r.output.splitlines()[0].split()
    assert first[0] in ("clearance", "dive", "climb") and first[1] in ("leg", "wp")
    assert "NOT feasible" in r.output

    r = runner.invoke(main, ["check", str(scenario_file), ridge, "--json"])
    assert r.exit_code == 1
    data = json.loads(r.output)
    assert {"feasible", "violations", "min_clearance_m", "length_m", "max_turn_deg", "max_climb_deg",
            "max_dive_deg"} <= set(data)
    assert data["feasible"] is False and data["min_clearance_m"] < 0
    assert all({"kind", "index", "value", "limit"} <= set(v) for v in data["violations"])
    assert {"clearance", "tracking", "dive", "climb"} >= {v["kind"] for v in data["violations"]}
    assert any(v["kind"] == "clearance" for v in data["violations"])

    r = runner.invoke(main, ["check", str(scenario_file), clean, "--json"])
    data = json.loads(r.output)
    assert r.exit_code == 0 and data["feasible"] is True and data["violations"] == []
    assert data["length_m"] > 30000


def test_cli_check_bad_input(scenario_file, tmp_path) -> None:
    runner = CliRunner()
    broken = tmp_path / "broken.plan"
    broken.write_text("{ not json")
    for args in (["check", str(scenario_file), str(broken)],
                 ["check", str(scenario_file), str(tmp_path / "missing.plan")],
                 ["check", str(tmp_path / "missing.toml"), str(broken)]):
        r = runner.invoke(main, args)
        assert r.exit_code == 2, (args, r.output)
        assert "error:" in r.output and "Traceback" not in r.output
    one = write_plan(tmp_path / "one.plan", clean_lla()[:1])
    r = runner.invoke(main, ["check", str(scenario_file), one])
    assert r.exit_code == 2 and "at least two" in r.output


def test_cli_profile(scenario_file, tmp_path) -> None:
    bad = clean_lla()
    bad[2][2] = 1700.0
    plan = write_plan(tmp_path / "ridge.plan", bad)
    out = tmp_path / "profile.png"
    r = CliRunner().invoke(main, ["profile", str(scenario_file), plan, "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000
    r = CliRunner().invoke(main, ["profile", str(scenario_file), plan, "-o", str(tmp_path / "p.xyz")])
    assert r.exit_code == 2 and "error:" in r.output
