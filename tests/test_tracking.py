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
from tests.conftest import climb_onto_plateau, require_shared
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
