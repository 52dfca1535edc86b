"""PX4's predicted track (`mission_planner.tracking_px4`): against a real PX4 SIH flight it was not built
on, and in the proof, where it catches what PX4's own altitude control does to a climb."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mission_planner import tracking_px4
from mission_planner.checks import check_route, mission_route
from mission_planner.export import read_mission
from mission_planner.flight import FlightModel
from mission_planner.logs import read_log
from tests.conftest import climb_onto_plateau, logged_takeoff_end, require_shared

PX4_FLIGHT = "sitl/px4-jacksboro-landing"
STOCK_RATES = {"FW_T_CLMB_R_SP": 3.0, "FW_T_SINK_R_SP": 2.0}  # PX4's defaults of the auto-mode target rates


def test_predicted_track_matches_a_real_px4_sih_flight():
    """PX4 v1.16.0 SIH airplane over the Jacksboro DEM, stock parameters (FW_AIRSPD_TRIM 15, NAV_ACC_RAD 10,
    FW_T_CLMB_R_SP 3), flown by someone else: simulated from the log's parameters and from where its takeoff
    ended, the track reaches every waypoint the aircraft reached within 5 m of the altitude it had there, and
    each cruise leg's lowest clearance over the DEM is within 5 m of the flown one."""
    from mission_planner.scenario import load_scenario

    sc = load_scenario("examples/jacksboro.toml")
    mission = read_mission(require_shared(f"{PX4_FLIGHT}/mission.waypoints"))
    log = read_log(require_shared(f"{PX4_FLIGHT}/13_06_03.ulg"))
    ap = tracking_px4.PX4Autopilot().with_params(log.params)
    assert (ap.airspeed_ms, ap.acc_rad_m, ap.climb_target_ms, ap.sink_target_ms) == (15.0, 10.0, 3.0, 2.0)
    stops = mission_route(sc, mission).stops
    reached: dict[int, float] = {}
    for seq, t in log.reached:
        reached.setdefault(seq, t)
    xyz = sc.to_local(np.column_stack([log.lat, log.lon, log.alt_amsl_m]))
    t0 = reached[0]  # PX4's seq 0 is the takeoff: the track starts where it completed, on the logged course
    i0 = int(np.searchsorted(log.t_s, t0))
    psi = math.atan2(xyz[i0 + 5, 1] - xyz[i0 - 5, 1], xyz[i0 + 5, 0] - xyz[i0 - 5, 0])
    track = tracking_px4.simulate(stops, ap, sc.terrain, start=(*xyz[i0], psi), first=2)
    seq_of = {k: s.item for k, s in enumerate(stops)}
    waypoints = [k for k, s in enumerate(stops) if s.kind == "waypoint"]
    flown_reached = [k for k in waypoints if seq_of[k] in reached]
    assert len(waypoints) == 5 and len(flown_reached) == 4  # PX4 never reports seq 4 (DO_LAND_START after it)
    for k in flown_reached:
        flown_z = xyz[int(np.searchsorted(log.t_s, reached[seq_of[k]])), 2]
        assert math.isfinite(track.reached_s[k])
        predicted_z = track.xyz[min(int(np.searchsorted(track.t_s, track.reached_s[k])), len(track.t_s) - 1), 2]
        assert abs(predicted_z - flown_z) <= 5.0, (k, predicted_z, flown_z)
    # each cruise leg: the flown samples while PX4 flew toward that item, against the prediction's leg
    current = np.zeros(len(log.t_s), int)
    # after seq 3 PX4 flies to 4; seq 4 and the DO_LAND_START (5) complete together, then it flies to 6
    for done, to in ((0, 1), (1, 2), (2, 3), (3, 4), (5, 6), (6, 7)):
        current[log.t_s > reached[done]] = to
    ground_f = sc.terrain.elevation(xyz[:, 0], xyz[:, 1], strict=False)
    ground_p = sc.terrain.elevation(track.xyz[:, 0], track.xyz[:, 1], strict=False)
    for k in waypoints:
        flown = np.nanmin((xyz[:, 2] - ground_f)[current == seq_of[k]])
        predicted = np.nanmin((track.xyz[:, 2] - ground_p)[track.target == k])
        assert abs(predicted - flown) <= 5.0, (k, predicted, flown)


def test_a_real_px4_takeoff_ends_between_the_earliest_and_latest_judged():
    """The independent PX4 v1.16 SIH flight (stock FW_T_CLMB_MAX 5 m/s, FW_AIRSPD_MIN 10, takeoff to 300 m):
    the takeoff was reached (`MissionBlock`: on altitude alone) between where the proof's steepest climb
    (FW_T_CLMB_MAX + 10 % at the takeoff airspeed) and the takeoff item (where the geometric model ends it)."""
    from pyproj import Geod

    mission = read_mission(require_shared(f"{PX4_FLIGHT}/mission.waypoints"))
    log = read_log(require_shared(f"{PX4_FLIGHT}/13_06_03.ulg"))
    dist, height = logged_takeoff_end(log, 0)
    item = next(it for it in mission.items if it.command == 22)  # NAV_TAKEOFF
    _, _, to_item = Geod(ellps="WGS84").inv(mission.home[1], mission.home[0], item.y, item.x)
    ap = tracking_px4.PX4Autopilot().with_params(log.params)
    assert ap.takeoff_airspeed_ms < 0 and ap.airspeed_min_ms == 10.0 and ap.climb_max_ms == 5.0
    predicted, earliest = ap.takeoff_angles(float(np.median(log.alt_amsl_m[:20])))
    assert 25.0 < predicted < earliest < 35.0
    assert height / math.tan(math.radians(earliest)) <= dist <= to_item, (dist, to_item)


def test_px4_stock_climb_rate_fails_a_climb_its_airframe_flies(plateau):
    """Planted fault: a 11.3° climb (3.5 m/s at 18 m/s) onto a plateau, 60 m above its edge. The geometric path
    and the predicted track with the rates `fly` sets (FW_T_CLMB_R_SP = the airframe's 5 m/s) keep the
    clearance; with PX4's stock FW_T_CLMB_R_SP 3 m/s the altitude reference falls behind, the aircraft
    arrives ~50 m low, circles the waypoint at the edge to climb (NAV_FW_ALT_RAD) and the predicted track
    goes into the plateau: the proof fails it, naming PX4 and the leg."""
    sc, edge_x, y = plateau
    route = climb_onto_plateau(edge_x, y, 60.0, run_m=1700.0)
    fly = check_route(sc, route, model=FlightModel(firmware="px4"))
    assert fly.feasible, [v.message for v in fly.violations]
    assert fly.min_clearance_m == pytest.approx(60.0, abs=0.5) and 46.0 < fly.predicted["min_clearance_m"] < 60.0
    assert fly.predicted["model"].startswith("PX4 guidance")
    stock = check_route(sc, route, model=FlightModel(firmware="px4", autopilot_params=STOCK_RATES))
    assert not [v for v in stock.violations if v.kind == "clearance"]  # the geometric path is still clear
    tracked = [v for v in stock.violations if v.kind == "tracking"]
    assert tracked and tracked[0].index == 2 and "as PX4 flies it" in tracked[0].message
    assert stock.predicted["min_clearance_m"] < 0.0  # into the plateau


def test_px4_circles_a_waypoint_it_reaches_low(plateau):
    """`handle_setpoint_type`: within the switch distance of a waypoint but more than NAV_FW_ALT_RAD below it,
    PX4 circles it (NAV_LOITER_RAD) until it is within; the waypoint is reached within 10 m of its altitude."""
    sc, edge_x, y = plateau
    route = climb_onto_plateau(edge_x, y, 60.0, run_m=1700.0)
    stops = mission_route_stops(route)
    ap = tracking_px4.PX4Autopilot.of(sc.vehicle, STOCK_RATES)
    track = tracking_px4.simulate(stops, ap, sc.terrain)
    k = 2  # the climb's end
    i = int(np.searchsorted(track.t_s, track.reached_s[k]))
    assert abs(track.xyz[i, 2] - route[2, 2]) <= ap.alt_rad_m + 0.5
    leg = track.xyz[track.target == k]
    heading = np.unwrap(np.arctan2(np.diff(leg[:, 1]), np.diff(leg[:, 0])))
    assert abs(heading[-1] - heading[0]) > 2 * math.pi * 0.9  # a full circle
    near = np.hypot(leg[:, 0] - route[2, 0], leg[:, 1] - route[2, 1])
    first_close = int(np.flatnonzero(near < 60.0)[0])
    assert near[first_close:].max() < 2 * ap.loiter_radius_m + 20.0  # circling there, not flying on
    fly = tracking_px4.simulate(stops, tracking_px4.PX4Autopilot.of(sc.vehicle), sc.terrain)
    assert fly.reached_s[k] < track.reached_s[k] - 20.0  # without the circle


def mission_route_stops(route: np.ndarray):
    from mission_planner.flight import Stop

    return [Stop("start", route[0])] + [Stop("waypoint", p) for p in route[1:]]


def test_px4_model_reads_the_parameters_fly_sets():
    """`PX4Autopilot.of` takes the vehicle's rates for both the limits and the auto-mode targets (what
    `sitl.params` sets), and a parameter dump overrides them by PX4's names."""
    from mission_planner.sitl.params import derive_params

    class V:
        airspeed_ms, max_climb_rate_ms, max_sink_rate_ms, acceptance_radius_m, max_bank_deg = 14.0, 3.0, 2.5, 30.0, 40.0
        takeoff_pitch_deg, takeoff_climb_deg = 12.0, None

    ap = tracking_px4.PX4Autopilot.of(V)
    assert (ap.climb_target_ms, ap.sink_target_ms, ap.climb_max_ms, ap.acc_rad_m) == (3.0, 2.5, 3.0, 30.0)
    fly = derive_params(V, "px4").values
    assert fly["FW_T_CLMB_R_SP"] == 3.0 and fly["FW_T_SINK_R_SP"] == 2.5
    assert tracking_px4.PX4Autopilot.of(V, fly) == ap
    odd = tracking_px4.PX4Autopilot.of(V, {"FW_T_CLMB_R_SP": "2", "NAV_FW_ALT_RAD": float("nan")})
    assert odd.climb_target_ms == 2.0 and odd.alt_rad_m == 10.0


def test_px4_refuses_a_landing_glide_steeper_than_fw_lnd_ang(plateau):
    """`FeasibilityChecker::checkFixedWindLandApproach`: PX4 rejects a mission whose glide from the waypoint
    before the NAV_LAND is steeper than FW_LND_ANG + 0.1° and never arms (seen in PX4 SIH): the proof fails it
    for PX4, names the angle and the parameter, and leaves ArduPilot's alone."""
    from mission_planner.flight import Stop

    sc, edge_x, y = plateau
    x0 = edge_x - 5000
    pts = np.array([[x0, y, 360.0], [x0 + 1500, y, 360.0], [x0 + 2500, y, 360.0], [x0 + 2900, y, 300.0]])
    stops = [Stop("start", pts[0]), Stop("waypoint", pts[1]), Stop("waypoint", pts[2]), Stop("land", pts[3])]
    px4 = check_route(sc, pts, stops=stops, model=FlightModel(firmware="px4"))
    glide = [v for v in px4.violations if v.kind == "dive" and "FW_LND_ANG" in v.message]
    assert glide and glide[0].index == 3 and glide[0].value == pytest.approx(math.degrees(math.atan(60 / 400)), abs=0.1)
    assert glide[0].limit == pytest.approx(5.1)
    ardupilot = check_route(sc, pts, stops=stops, model=FlightModel(firmware="ardupilot"))
    assert not [v for v in ardupilot.violations if "FW_LND_ANG" in v.message]
    gentle = pts.copy()
    gentle[3, 0] = x0 + 2500 + 60 / math.tan(math.radians(4.5))
    ok = check_route(sc, gentle, stops=stops, model=FlightModel(firmware="px4"))
    assert not [v for v in ok.violations if "FW_LND_ANG" in v.message]


def test_px4_sih_mission_lands_on_a_glide_px4_accepts(tmp_path):
    """The PX4 SIH example planned for PX4: its last leg is too short for the 4.5° glide, so the last waypoint
    comes down to it (PX4 would refuse the steeper one, and did in SIH)."""
    from click.testing import CliRunner

    from mission_planner.cli import main
    from mission_planner.geodesy import east_north_m
    from mission_planner.mission import NAV_LAND, NAV_WAYPOINT

    out = tmp_path / "valley.plan"
    res = CliRunner().invoke(main, ["plan", "examples/px4_sih_valley.toml", "-o", str(out), "--no-progress",
                                    "--seed", "4", "--time-limit", "0"])
    assert res.exit_code == 0, res.output
    items = read_mission(out).items
    land = next(i for i in items if i.command == NAV_LAND)
    before = [i for i in items[: items.index(land)] if i.command == NAV_WAYPOINT][-1]
    run = math.hypot(*east_north_m((before.x, before.y), (land.x, land.y)))
    assert math.degrees(math.atan2(before.z - land.z, run)) <= 5.1
    assert "the last waypoint lowered" in res.output
