"""SITL parameter files derived from a scenario's vehicle (pure: no SITL needed)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from mission_planner.errors import MissionPlannerError
from mission_planner.mission import Mission, MissionItem
from mission_planner.scenario import Vehicle, load_scenario
from mission_planner.sitl.params import derive_params
from mission_planner.sitl.runner import bearing_deg, find_binary, home_for

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_arduplane_params_from_vehicle():
    v = Vehicle(airspeed_ms=18, max_bank_deg=45, max_climb_deg=12, max_dive_deg=10, acceptance_radius_m=40,
                max_climb_rate_ms=3.742, max_sink_rate_ms=3.126)
    p = derive_params(v, "arduplane")
    assert p.values == {
        "ROLL_LIMIT_DEG": 45.0,
        "TECS_CLMB_MAX": 3.742,  # the airframe's rates, not an angle: TECS limits a rate
        "TECS_SINK_MAX": 3.126,
        "AIRSPEED_CRUISE": 18.0,
        "WP_RADIUS": 40.0,
    }
    assert p.notes == []
    lines = [ln for ln in p.text().splitlines() if not ln.startswith("#")]
    assert lines[0] == "ROLL_LIMIT_DEG 45"
    assert "TECS_CLMB_MAX 3.742" in lines
    assert "TECS_SINK_MAX 3.126" in lines


def test_px4_params_from_vehicle(tmp_path):
    v = Vehicle(airspeed_ms=15, max_bank_deg=40, max_climb_deg=12, max_dive_deg=12)
    p = derive_params(v, "px4")
    assert p.values["FW_R_LIM"] == 40.0
    assert p.values["FW_T_CLMB_MAX"] == 5.0  # the defaults of max_climb_rate_ms / max_sink_rate_ms
    assert p.values["FW_T_SINK_MAX"] == 5.0
    # the auto-mode target rates PX4's altitude reference moves at (defaults 3 / 2 m/s): the airframe's
    assert (p.values["FW_T_CLMB_R_SP"], p.values["FW_T_SINK_R_SP"]) == (5.0, 5.0)
    assert p.values["FW_AIRSPD_TRIM"] == 15.0
    assert p.values["NAV_ACC_RAD"] == v.acceptance_radius_m
    path = p.write(tmp_path / "vehicle.params")
    body = [ln for ln in path.read_text().splitlines() if not ln.startswith("#")]
    assert body[0] == "param set FW_R_LIM 40"
    assert p.env()["PX4_PARAM_FW_AIRSPD_TRIM"] == "15"


def test_out_of_range_values_are_clamped_with_a_note():
    v = Vehicle(airspeed_ms=30, max_bank_deg=20, max_climb_deg=40, max_dive_deg=3, max_climb_rate_ms=19.3,
                max_sink_rate_ms=1.6)
    p = derive_params(v, "px4")
    assert p.values["FW_R_LIM"] == 35.0  # PX4's minimum
    assert p.values["FW_T_CLMB_MAX"] == 15.0  # 19.3 → PX4's maximum
    assert p.values["FW_T_SINK_MAX"] == 2.0  # 1.6 → PX4's minimum
    assert (p.values["FW_T_CLMB_R_SP"], p.values["FW_T_SINK_R_SP"]) == (15.0, 1.6)
    assert p.values["FW_AIRSPD_MAX"] == 37.5  # trim above SIH's 20 m/s maximum
    assert p.values["NAV_ACC_RAD"] == 200.0  # the turn radius at 20° bank, 252 m → PX4's maximum
    assert len(p.notes) == 6
    assert any("FW_R_LIM" in n and "35" in n for n in p.notes)
    assert all(f"# note: {n}" in p.text() for n in p.notes)


def test_unknown_firmware_is_a_user_error():
    with pytest.raises(MissionPlannerError, match="arduplane, px4"):
        derive_params(Vehicle(), "inav")


def test_jacksboro_example_params():
    scenario = load_scenario(EXAMPLES / "jacksboro.toml")
    p = derive_params(scenario.vehicle, "arduplane")
    assert p.values["AIRSPEED_CRUISE"] == scenario.vehicle.airspeed_ms
    assert p.values["WP_RADIUS"] == pytest.approx(scenario.vehicle.acceptance_radius_m)
    assert p.values["ROLL_LIMIT_DEG"] == scenario.vehicle.max_bank_deg


def test_home_on_the_dem_facing_the_first_waypoint():
    scenario = load_scenario(EXAMPLES / "jacksboro.toml")
    lat, lon = float(scenario.start_lla[0]), float(scenario.start_lla[1])
    mission = Mission(items=[MissionItem(22, 3, (15, 0, 0, None), lat, lon, 80),  # takeoff at home itself
                             MissionItem(16, 0, (0, 0, 0, None), lat + 0.01, lon, 600)])
    home = home_for(scenario, mission)
    assert (home.lat, home.lon) == (lat, lon)
    assert home.alt == pytest.approx(float(scenario.terrain.elevation_latlon(lat, lon)), abs=0.01)
    assert home.heading == pytest.approx(0.0, abs=0.1)  # due north
    assert home.arg().count(",") == 3
    assert bearing_deg(0, 0, 0, 1) == pytest.approx(90.0)
    assert bearing_deg(0, 0, -1, 0) == pytest.approx(180.0)


def test_binary_from_environment(tmp_path, monkeypatch):
    fake = tmp_path / "build" / "sitl" / "bin" / "arduplane"
    fake.parent.mkdir(parents=True)
    fake.write_text("#!/bin/sh\n")
    fake.chmod(0o755)
    monkeypatch.setenv("ARDUPILOT_SITL", str(tmp_path))
    assert find_binary("arduplane") == fake.resolve()
    monkeypatch.setenv("ARDUPILOT_SITL", str(tmp_path / "nothing"))
    assert find_binary("arduplane") is None


def test_fly_warns_where_a_leg_climbs_faster_than_the_aircraft_holds():
    """In ArduPlane SITL a climb asking for its full TECS_CLMB_MAX ended tens of metres below the planned
    line (docs/flights.md): fly says which legs ask for more than ~93 % of the vehicle's climb limit."""
    from mission_planner.mission import Mission, MissionItem
    from mission_planner.sitl.sortie import climb_warnings

    home = (36.60, -84.38, 471.0)
    # 2,048 m at 0.2049 (11.58°, the README scenario's seed-3 climb to its waypoint 6) and a gentle leg.
    from mission_planner.geodesy import offset_latlon

    dlat = offset_latlon(36.61, -84.38, 0.0, 2048.0)[0] - 36.61
    items = [MissionItem(22, 0, (12.0, 0, 0, 0), 36.60, -84.38, 551.0),
             MissionItem(16, 0, (0, 0, 0, 0), 36.60 + 0.01, -84.38, 513.3),
             MissionItem(16, 0, (0, 0, 0, 0), 36.60 + 0.01 + dlat, -84.38, 513.3 + 419.4),
             MissionItem(16, 0, (0, 0, 0, 0), 36.60 + 0.02 + dlat, -84.38, 513.3 + 419.4 + 20.0)]
    mission = Mission(items=items, home=home, firmware="ardupilot")
    warnings = climb_warnings(mission, climb_limit_ms=3.742, airspeed_ms=18.0)
    assert len(warnings) == 1 and warnings[0].startswith("item 2 → 3 climbs 419 m over 2048 m: 3.69 m/s"), warnings
    assert climb_warnings(mission, climb_limit_ms=5.0, airspeed_ms=18.0) == []  # headroom: nothing to say


def test_px4_logs_what_validate_reads_without_touching_the_build(tmp_path):
    """fly gives PX4 its own etc (the build's entries linked) with logging/logger_topics.txt: every topic the
    ULog reader uses is listed, at most at 10 Hz, and the build's etc is not written."""
    import inspect

    from mission_planner.logs import readers
    from mission_planner.sitl.runner import PX4_LOGGED_TOPICS, Home, SitlProcess

    build = tmp_path / "build"
    (build / "bin").mkdir(parents=True)
    (build / "bin" / "px4").write_text("")
    for d in ("init.d-posix", "init.d", "extras"):
        (build / "etc" / d).mkdir(parents=True)
    before = sorted(p.name for p in (build / "etc").iterdir())
    work = tmp_path / "run"
    work.mkdir()
    proc = SitlProcess("px4", build / "bin" / "px4", Home(36.6, -84.38, 471.0, 44.0), work,
                       derive_params(Vehicle(), "px4"))
    cmd, _ = proc.command()
    etc = Path(cmd[cmd.index("-d") + 1])
    assert etc == work / "etc" and (etc / "init.d-posix").resolve() == (build / "etc" / "init.d-posix").resolve()
    listed = {line.split()[0]: int(line.split()[1])
              for line in (etc / "logging" / "logger_topics.txt").read_text().splitlines() if not line.startswith("#")}
    assert listed == PX4_LOGGED_TOPICS
    source = inspect.getsource(readers._read_ulg)
    used = {t for t in ("vehicle_global_position", "vehicle_gps_position", "vehicle_attitude", "vehicle_status",
                        "mission_result") if f'"{t}"' in source}
    assert used and used <= set(listed)
    assert all(interval == 0 or interval >= 100 for interval in listed.values())
    assert sorted(p.name for p in (build / "etc").iterdir()) == before


def test_fly_warns_where_px4_sih_would_launch_off_the_planned_heading():
    """PX4 SIH starts facing north: a takeoff placed toward 232° is warned about, one toward 5° is not."""
    from mission_planner.geodesy import offset_latlon
    from mission_planner.mission import NAV_TAKEOFF
    from mission_planner.sitl.sortie import sih_heading_warning

    def with_takeoff(bearing: float) -> Mission:
        lat, lon = offset_latlon(36.6, -84.38, 400 * math.sin(math.radians(bearing)),
                                 400 * math.cos(math.radians(bearing)))
        return Mission(items=[MissionItem(NAV_TAKEOFF, 3, (15.0, 0, 0, 0), lat, lon, 80.0)], home=(36.6, -84.38, 471.0))

    warning = sih_heading_warning(with_takeoff(232.0), 36.6, -84.38)
    assert warning and "toward 232°" in warning and "takeoff_heading_deg = 0" in warning
    assert sih_heading_warning(with_takeoff(5.0), 36.6, -84.38) is None
    assert sih_heading_warning(with_takeoff(352.0), 36.6, -84.38) is None


def test_fly_warns_where_px4_sih_would_meet_its_flat_ground():
    """PX4 SIH's ground is flat at home: a waypoint below home's altitude (a valley on the DEM) is warned about,
    naming it; a mission above it is not."""
    from mission_planner.mission import NAV_TAKEOFF, NAV_WAYPOINT
    from mission_planner.sitl.sortie import sih_ground_warning

    def mission(alt: float) -> Mission:
        return Mission(items=[MissionItem(NAV_TAKEOFF, 0, (0, 0, 0, 0), 36.601, -84.38, 551.0),
                              MissionItem(NAV_WAYPOINT, 0, (0, 0, 0, 0), 36.61, -84.37, 600.0),
                              MissionItem(NAV_WAYPOINT, 0, (0, 0, 0, 0), 36.62, -84.36, alt)],
                       home=(36.6, -84.38, 471.0))

    warning = sih_ground_warning(mission(436.0), 471.0)
    assert warning and "item 2" in warning and "436 m AMSL" in warning and "471 m" in warning
    assert sih_ground_warning(mission(520.0), 471.0) is None
