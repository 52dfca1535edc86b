"""The autopilot's predicted track (`mission_planner.tracking`): against a real ArduPlane SITL flight it
was not tuned on, and in the proof, where it catches what the geometric path does not."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mission_planner import tracking
from mission_planner.checks import check_route, mission_route
from mission_planner.export import read_mission
from mission_planner.logs import read_log
from tests.conftest import climb_onto_plateau, load_benchmark, logged_takeoff_end, require_shared
from tests.test_cost import make_scenario

WM = "sitl/arduplane-white-mountains"


def test_predicted_track_matches_a_real_arduplane_sitl_flight():
    """ArduPlane V4.8.0-dev SITL with plane.parm (AIRSPEED_CRUISE 22, WP_RADIUS 50, NAVL1_PERIOD 15,
    ROLL_LIMIT_DEG 65, TECS 5 m/s) over the White Mountains, flown by someone else: the track
    simulated from the log's parameters, from where the takeoff ended, reaches every waypoint within
    3 m of the altitude the aircraft had there and 6 % of its time, and its lowest clearance over the
    DEM on the waypoint legs is within 3 m of the flown one."""
    from mission_planner.scenario import scenario_from_dict

    dem = require_shared("dems/N44W072.hgt")
    sc = scenario_from_dict({"terrain": {"dem": str(dem)}, "start": {"lat": 44.395, "lon": -71.19, "alt_amsl_m": 900},
                             "goal": {"lat": 44.46, "lon": -71.245, "alt_amsl_m": 900},
                             "vehicle": {"airspeed_ms": 22, "max_bank_deg": 60, "min_clearance_m": 150}}, "wm.toml")
    mission = read_mission(require_shared(f"{WM}/mission.waypoints"))
    log = read_log(require_shared(f"{WM}/00000001.BIN"))
    ap = tracking.Autopilot().with_params(log.params)
    assert (ap.airspeed_ms, ap.wp_radius_m, ap.l1_period_s, ap.roll_limit_deg) == (22.0, 50.0, 15.0, 65.0)
    stops = mission_route(sc, mission).stops
    reached: dict[int, float] = {}
    for seq, t in log.reached:
        reached.setdefault(seq, t)
    xyz = sc.to_local(np.column_stack([log.lat, log.lon, log.alt_amsl_m]))
    t0 = reached[1]  # the takeoff (seq 1) completed: the track starts there, on the logged course
    i0 = int(np.searchsorted(log.t_s, t0))
    psi = math.atan2(xyz[i0 + 5, 1] - xyz[i0 - 5, 1], xyz[i0 + 5, 0] - xyz[i0 - 5, 0])
    track = tracking.simulate(stops, ap, sc.terrain,
                              start=(*xyz[i0], psi), first=2)
    waypoints = [k for k, s in enumerate(stops) if s.kind == "waypoint"]
    assert len(waypoints) == 6 and all(k in reached for k in waypoints)
    for k in waypoints:
        flown_z = xyz[int(np.searchsorted(log.t_s, reached[k])), 2]
        predicted_z = track.xyz[min(int(np.searchsorted(track.t_s, track.reached_s[k])), len(track.t_s) - 1), 2]
        assert abs(predicted_z - flown_z) <= 3.0, (k, predicted_z, flown_z)
        assert track.reached_s[k] == pytest.approx(reached[k] - t0, rel=0.06)
    w = (log.t_s >= t0) & (log.t_s <= reached[waypoints[-1]])
    flown_min = np.nanmin(xyz[w, 2] - sc.terrain.elevation(xyz[w, 0], xyz[w, 1], strict=False))
    on = track.target <= waypoints[-1]
    predicted_min = np.nanmin(track.xyz[on, 2] - sc.terrain.elevation(track.xyz[on, 0], track.xyz[on, 1], strict=False))
    assert abs(predicted_min - flown_min) <= 3.0, (predicted_min, flown_min)


@pytest.mark.parametrize("flight", [WM, "sitl/arduplane-cmac-box"])
def test_real_arduplane_takeoffs_end_between_the_earliest_and_latest_judged(flight):
    """Two ArduPlane SITL flights flown by someone else (NAV_TAKEOFF pitch 15°, TECS_PITCH_MAX 15°, to 100 m and
    50 m): each takeoff completed (`Plane::verify_takeoff`) between where the proof's steepest climb-out (the
    pitch maximum + TAKEOFF_STEEPER_DEG) and the geometric model's shallowest (the takeoff item) end it."""
    from mission_planner.flight import takeoff_climb_end
    from mission_planner.scenario import Vehicle

    log = read_log(require_shared(f"{flight}/00000001.BIN"))
    dist, height = logged_takeoff_end(log, 1)
    assert height > 45.0
    ap = tracking.Autopilot(takeoff_pitch_deg=15.0).with_params(log.params)
    predicted, earliest = ap.takeoff_angles(0.0)
    assert (predicted, earliest) == (15.0, 15.0 + tracking.TAKEOFF_STEEPER_DEG)
    latest = takeoff_climb_end(np.zeros(3), np.array([1.0, 0.0]), height, Vehicle(airspeed_ms=22.0))[0]
    assert height / math.tan(math.radians(earliest)) <= dist <= latest, (dist, latest)


def test_arduplane_takeoff_climb_is_tecs_clmb_max_within_its_pitch_range():
    """`takeoff_angles`: the climb TECS_CLMB_MAX makes at the cruise airspeed, held within [NAV_TAKEOFF pitch,
    max(it, TECS_PITCH_MAX or PTCH_LIM_MAX_DEG)]; the steepest judged is that maximum + TAKEOFF_STEEPER_DEG."""
    steep = tracking.TAKEOFF_STEEPER_DEG
    slow = tracking.Autopilot(airspeed_ms=14.0, climb_max_ms=3.0, takeoff_pitch_deg=8.0)  # the SIH scenarios
    climb = math.degrees(math.asin(3.0 / (14.0 * tracking.eas2tas(256.0))))
    assert slow.takeoff_angles(256.0) == pytest.approx((climb, 15.0 + steep))
    assert 8.0 < climb < 15.0
    assert tracking.Autopilot(takeoff_pitch_deg=8.0, climb_max_ms=1.0).takeoff_angles(0.0)[0] == 8.0  # the floor
    assert tracking.Autopilot(takeoff_pitch_deg=20.0).takeoff_angles(0.0) == (20.0, 20.0 + steep)  # above the max
    unset = tracking.Autopilot(climb_max_ms=9.0).with_params({"TECS_PITCH_MAX": 0, "PTCH_LIM_MAX_DEG": 25})
    assert unset.takeoff_angles(0.0) == pytest.approx((25.0, 25.0 + steep))


def test_a_measured_takeoff_climb_out_is_predicted_and_judged_around_it():
    """`[vehicle] takeoff_climb_deg` (the airframe's climb-out, as `validate` measures it): the prediction ends
    the takeoff there, for both autopilots; the steepest end judged stays at least TAKEOFF_MEASURED_SPREAD_DEG
    above it (and never below the autopilot's own steepest); the shallowest moves past the takeoff item where
    the measured climb-out, that much shallower, reaches the altitude beyond it."""
    from mission_planner import tracking_px4
    from mission_planner.flight import Stop

    steep, spread = tracking.TAKEOFF_STEEPER_DEG, tracking.TAKEOFF_MEASURED_SPREAD_DEG
    assert tracking.Autopilot(takeoff_climb_deg=17.6).takeoff_angles(0.0) == (17.6, 15.0 + steep)
    assert tracking.Autopilot(takeoff_climb_deg=25.0).takeoff_angles(0.0) == (25.0, 25.0 + spread)
    px4_own = tracking_px4.PX4Autopilot().takeoff_angles(0.0)
    assert tracking_px4.PX4Autopilot(takeoff_climb_deg=13.5).takeoff_angles(0.0) == (13.5, px4_own[1])
    assert tracking_px4.PX4Autopilot(takeoff_climb_deg=40.0).takeoff_angles(0.0) == (40.0, 40.0 + spread)
    assert tracking.Autopilot().takeoff_angles(0.0)[0] == 15.0  # none measured: the autopilot's own
    # A takeoff item where a 12° climb reaches 200 m (the geometric model's end)
    run = 200.0 / math.tan(math.radians(12.0))
    stops = [Stop("home", np.zeros(3)), Stop("takeoff", np.array([run, 0.0, 200.0])),
             Stop("waypoint", np.array([run + 3000.0, 0.0, 200.0]))]
    for measured, latest in ((17.6, None), (14.0, 14.0 - spread), (10.0, 10.0 - spread)):
        ap = tracking.Autopilot(takeoff_climb_deg=measured)
        assert tracking.takeoff_climb(ap, stops, "predicted") == measured
        assert tracking.takeoff_climb(ap, stops, "latest") == (None if latest is None else pytest.approx(latest))
        x0 = tracking.launch_state([np.asarray(s.xyz) for s in stops], True, measured)[0]
        assert x0 == pytest.approx(200.0 / math.tan(math.radians(measured)))


@pytest.mark.parametrize("measured_on, flown", [(WM, "sitl/arduplane-cmac-box"), ("sitl/arduplane-cmac-box", WM)])
def test_a_climb_out_measured_on_one_flight_brackets_another_takeoff_of_the_airframe(measured_on, flown):
    """The two ArduPlane SITL flights of ../shared/sitl (someone else's; takeoffs to 100 m and 50 m): the climb-out
    `validate` measures on one, as `[vehicle] takeoff_climb_deg`, predicts the other's takeoff end closer than
    the autopilot's parameters do (TECS_CLMB_MAX at the cruise airspeed, within the pitch range: 15°), and the
    end flown lies between the steepest and shallowest ends the proof then judges."""
    from mission_planner.logs import validate

    def measured(flight):
        names = {WM: "mission.waypoints", "sitl/arduplane-cmac-box": "mission_flown.waypoints"}
        report = validate(read_mission(require_shared(f"{flight}/{names[flight]}")),
                          read_log(require_shared(f"{flight}/00000001.BIN")))
        return report["takeoff"]["climb_deg"]

    climb = measured(measured_on)
    assert 16.5 < climb < 19.0
    log = read_log(require_shared(f"{flown}/00000001.BIN"))
    dist, height = logged_takeoff_end(log, 1)
    modelled = tracking.Autopilot(takeoff_pitch_deg=15.0).with_params(log.params)
    ap = tracking.Autopilot(takeoff_pitch_deg=15.0, takeoff_climb_deg=climb).with_params(log.params)
    predicted, earliest = ap.takeoff_angles(0.0)
    assert predicted == climb

    def end(deg):
        return height / math.tan(math.radians(deg))

    assert abs(end(predicted) - dist) < abs(end(modelled.takeoff_angles(0.0)[0]) - dist)
    assert end(earliest) <= dist <= end(climb - tracking.TAKEOFF_MEASURED_SPREAD_DEG), (dist, climb)


def test_a_descent_after_an_early_takeoff_end_into_a_ridge_fails_the_proof(tmp_path):
    """Planted fault: a takeoff to 200 m, then a 150 m descent to the first waypoint over a ridge. Climbing
    out at the takeoff pitch (15°, the prediction) or at the geometric model's 12° the aircraft crosses the
    ridge 49+ m above it; an airframe that climbs out at 22° ends the takeoff 250 m sooner, starts down
    sooner and crosses it below 46 m: the proof fails the mission on that climb-out (the old model, which
    started every track at the takeoff item, passed it); 10 m lower, the same route is feasible."""
    from pyproj import Transformer

    from mission_planner.flight import Stop, takeoff_climb_end
    from tests.test_cost import write_geotiff

    def check(ridge_top: float):
        z = np.full((200, 200), 300.0)
        z[:, 70] = ridge_top  # a north-south ridge 1,200 m east of home
        sc = make_scenario(write_geotiff(tmp_path / f"ridge{ridge_top:.0f}.tif", z), start_alt=400, goal_alt=400)
        to_lonlat = Transformer.from_crs("EPSG:32633", "EPSG:4326", always_xy=True).transform
        pts = []
        for east, alt in ((500915.0, 300.0), (503915.0, 350.0), (505415.0, 350.0)):
            lon, lat = to_lonlat(east, 4997000.0)
            pts.append(sc.to_local(np.array([[lat, lon, alt]]))[0])
        home, wp2, wp3 = pts
        item = takeoff_climb_end(home, np.array([1.0, 0.0]), 500.0, sc.vehicle)
        route = np.array([home, item, wp2, wp3])
        kinds = ("home", "takeoff", "waypoint", "waypoint")
        return check_route(sc, route, stops=[Stop(k, p) for k, p in zip(kinds, route, strict=True)])

    high = check(424.0)
    assert not [v for v in high.violations if v.kind == "clearance"]  # the geometric path is clear
    tracked = [v for v in high.violations if v.kind == "tracking"]
    assert len(tracked) == 1 and tracked[0].index == 2, high.violations
    assert "climbing out at 22.0°" in tracked[0].message and tracked[0].value < 46.0
    ends = {e["end"]: e for e in high.predicted["takeoff_ends"]}
    assert ends["earliest"]["min_clearance_m"] < 46.0 <= min(high.predicted["min_clearance_m"],
                                                             ends["latest"]["min_clearance_m"])
    assert high.predicted["takeoff_climb_deg"] == 15.0
    low = check(414.0)
    assert low.feasible, [v.message for v in low.violations]


@pytest.mark.parametrize("firmware", ["arduplane", "px4"])
def test_the_planted_dives_after_an_early_takeoff_end_fail_the_proof(firmware, tmp_path):
    """benchmarks/planted_early_takeoff.py's two missions, which ArduPlane SITL and PX4 SIH flew 28 m above the
    DEM (docs/flights.md round 5): all that the proof judged before the takeoff's end was modelled (the geometric
    path and the track from the takeoff item) keeps min_clearance_m; the proof now fails each on leg 2, at the
    place where the aircraft came lowest."""
    from mission_planner.checks import check_mission
    from mission_planner.flight import FlightModel
    from mission_planner.scenario import load_scenario

    scenario_path, plan_path = load_benchmark("planted_early_takeoff").write_case(tmp_path, firmware)
    sc, mission = load_scenario(scenario_path), read_mission(plan_path)
    report = check_mission(sc, mission, FlightModel.for_mission(sc, mission), failsafe=False)
    ends = {e["end"]: e["min_clearance_m"] for e in report.predicted["takeoff_ends"]}
    assert report.min_clearance_m >= 40.0 and ends["latest"] >= 46.0
    assert [(v.kind, v.index) for v in report.violations] == [("tracking", 2)]
    assert min(report.predicted["min_clearance_m"], ends["earliest"]) < 40.0
    flown_lowest = {"arduplane": (36.63333, -84.30404), "px4": (36.60166, -84.19787)}[firmware]
    assert abs(report.predicted["min_clearance_lat"] - flown_lowest[0]) < 0.001
    assert abs(report.predicted["min_clearance_lon"] - flown_lowest[1]) < 0.001


def test_a_climb_that_arrives_at_a_ridge_at_the_limit_fails_on_the_predicted_track(plateau):
    """Planted fault: the straight path clears the plateau edge by 45 m (limit 40), but TECS follows the
    climb a few seconds behind (TECS_HDEM_TCONST), so the aircraft crosses the edge ~5 m lower: the proof
    fails it on the predicted track (which must keep 40 m + the 6 m tolerance), and passes it with 60 m."""
    sc, edge_x, y = plateau
    low = check_route(sc, climb_onto_plateau(edge_x, y, 45.0))
    assert not [v for v in low.violations if v.kind == "clearance"]  # the geometric path is clear
    tracked = [v for v in low.violations if v.kind == "tracking"]
    assert tracked and all(v.value < 46.0 for v in tracked), low.violations  # 40 m + the 6 m tolerance
    assert tracked[0].index in (2, 3) and "predicted track" in tracked[0].message
    assert low.min_clearance_m == pytest.approx(45.0, abs=0.5) and low.predicted["min_clearance_m"] < 41.0
    high = check_route(sc, climb_onto_plateau(edge_x, y, 60.0))
    assert high.feasible, [v.message for v in high.violations]
    assert high.min_clearance_m == pytest.approx(60.0, abs=0.5)
    assert 45.0 <= high.predicted["min_clearance_m"] < 57.0  # the lag over the edge, measured
    gaps = {row["leg"]: row["diff_m"] for row in high.predicted["legs"]}
    assert gaps[2] < -2.0  # the climb's end is reached low: the gap the report states per leg


def test_the_climb_limit_is_the_rate_the_airframe_holds(plateau):
    """A slow-climbing airframe (max_climb_rate_ms 2) cannot fly the 8.9° climb at 18 m/s EAS: the climb
    limit is the angle 90 % of its rate gives at the true airspeed at the ceiling, and the message says so."""
    sc, edge_x, y = plateau
    slow = make_scenario(sc.terrain.source, start_alt=400.0, goal_alt=700.0, max_climb_rate_ms=2.0)
    v = slow.vehicle
    assert v.climb_limit_deg == pytest.approx(math.degrees(math.asin(0.9 * 2.0 / v.true_airspeed_ms)))
    assert v.climb_limit_deg < 6.0 < v.max_climb_deg
    report = check_route(slow, climb_onto_plateau(edge_x, y, 60.0))
    climbs = [x for x in report.violations if x.kind == "climb"]
    assert climbs and "max_climb_rate_ms 2" in climbs[0].message
