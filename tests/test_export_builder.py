"""build_mission: takeoff, route waypoints, endings, altitude frames and the notes, on a known terrain."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from mission_planner.errors import MissionFileError
from mission_planner.export import build_mission, mission_text, read_mission, write_mission
from mission_planner.mission import (
    DO_LAND_START,
    FRAME_GLOBAL,
    FRAME_GLOBAL_RELATIVE_ALT,
    FRAME_GLOBAL_TERRAIN_ALT,
    NAV_LAND,
    NAV_LOITER_TO_ALT,
    NAV_LOITER_UNLIM,
    NAV_RETURN_TO_LAUNCH,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
)

ROOT = Path(__file__).resolve().parents[1]
R_EARTH = 6371008.8


class SlopeTerrain:
    """Ground = 300 m + 2 m per km northwards, plus an optional Gaussian hill; vectorised."""

    resolution_m = 25.0

    def __init__(self, hill_m: float = 0.0, hill_at=(47.05, 8.55), hill_sigma_m: float = 400.0):
        self.hill_m, self.hill_at, self.sigma = hill_m, hill_at, hill_sigma_m

    def elevation_latlon(self, lat, lon):
        lat, lon = np.asarray(lat, float), np.asarray(lon, float)
        north = np.radians(lat - 47.0) * R_EARTH
        dn = np.radians(lat - self.hill_at[0]) * R_EARTH
        de = np.radians(lon - self.hill_at[1]) * R_EARTH * math.cos(math.radians(47.0))
        return 300.0 + 0.002 * north + self.hill_m * np.exp(-(dn**2 + de**2) / (2 * self.sigma**2))


def stand_in(terrain=None) -> SimpleNamespace:
    """The attributes of a Scenario that build_mission documents."""
    vehicle = SimpleNamespace(airspeed_ms=18.0, turn_radius_m=33.0, takeoff_pitch_deg=12.0,
                              acceptance_radius_m=35.0, max_climb_deg=12.0, climb_limit_deg=12.0,
                              min_clearance_m=40.0, takeoff_climb_deg=None)
    return SimpleNamespace(terrain=terrain or SlopeTerrain(), vehicle=vehicle,
                           start_lla=np.array([47.0, 8.50, 380.0]), goal_lla=np.array([47.08, 8.60, 520.0]))


ROUTE = np.array([[47.0, 8.50, 380.0], [47.03, 8.53, 450.0], [47.05, 8.55, 480.0], [47.08, 8.60, 520.0]])


def ground(lat, lon) -> float:
    return float(SlopeTerrain().elevation_latlon(lat, lon))


def _en(a, b) -> tuple[float, float]:
    """East, north metres from a to b (lat, lon)."""
    return (math.radians(b[1] - a[1]) * R_EARTH * math.cos(math.radians(0.5 * (a[0] + b[0]))),
            math.radians(b[0] - a[0]) * R_EARTH)


def test_ardupilot_default_mission() -> None:
    mission, notes = build_mission(stand_in(), ROUTE)
    assert mission.firmware == "ardupilot" and mission.cruise_speed_ms == 18.0
    assert mission.home == pytest.approx((47.0, 8.5, ground(47.0, 8.5)))
    # The RTL ending is a planned return: a turn on a loiter beyond the goal, the route flown back.
    assert [i.command for i in mission.items] == [NAV_TAKEOFF, NAV_WAYPOINT, NAV_WAYPOINT, NAV_WAYPOINT,
                                                  NAV_LOITER_TO_ALT, NAV_WAYPOINT, NAV_WAYPOINT, NAV_WAYPOINT,
                                                  NAV_RETURN_TO_LAUNCH]
    takeoff = mission.items[0]
    # ArduPilot returns a NaN yaw as 0 (a plane ignores it): written as 0 so that a download verifies.
    assert takeoff.params == (12.0, 0.0, 0.0, 0.0)
    assert (takeoff.z, takeoff.frame) == (380.0, FRAME_GLOBAL)
    # The takeoff sits where the 12° climb from home toward the first waypoint reaches 380 m.
    east, north = _en((47.0, 8.5), (takeoff.x, takeoff.y))
    to_w1 = _en((47.0, 8.5), ROUTE[1][:2])
    assert math.hypot(east, north) == pytest.approx((380.0 - ground(47.0, 8.5)) / math.tan(math.radians(12.0)),
                                                    rel=1e-3)
    assert math.degrees(math.atan2(east, north)) == pytest.approx(math.degrees(math.atan2(*to_w1)), abs=0.01)
    loiter, home_wp = mission.items[4], mission.items[7]
    # One loiter radius (≥ 60 m, ≥ 1.5 R) beyond the goal on the last leg's course: ArduPlane ends a
    # LOITER_TO_ALT at the previous waypoint's own position at once (its glide-slope target).
    beyond = _en(ROUTE[-1][:2], (loiter.x, loiter.y))
    leg = _en(ROUTE[-2][:2], ROUTE[-1][:2])
    assert loiter.params[1] >= 60.0 and math.hypot(*beyond) == pytest.approx(loiter.params[1], rel=1e-3)
    assert np.dot(beyond, leg) / (np.linalg.norm(beyond) * np.linalg.norm(leg)) == pytest.approx(1.0, abs=1e-6)
    assert (home_wp.x, home_wp.y, home_wp.z) == tuple(ROUTE[0]) and loiter.z == ROUTE[-1][2]
    for item, point in zip(mission.items[5:8], ROUTE[-2::-1], strict=True):  # back at the same altitudes
        assert (item.x, item.y, item.z) == tuple(point)
    for item, point in zip(mission.items[1:4], ROUTE[1:], strict=True):
        assert item.params == (0.0, 35.0, 0.0, 0.0) and item.frame == FRAME_GLOBAL
        assert (item.x, item.y, item.z) == tuple(point)
        assert item.extra["AMSLAltAboveTerrain"] == point[2]
    assert not any("MIS_TKO_LAND_REQ" in n for n in notes)
    assert any("item 0" in n for n in notes)  # ArduPilot's home-as-item-0 is said


@pytest.mark.parametrize("measured, angle", [(8.0, 8.0), (17.6, 12.0)])
def test_the_takeoff_sits_where_a_shallower_measured_climb_out_reaches_its_altitude(measured, angle) -> None:
    """`[vehicle] takeoff_climb_deg`: an airframe measured climbing out shallower than the takeoff pitch and
    climb limit (12°) reaches the takeoff altitude further out, and the takeoff item (where the geometric model
    ends the climb it judges) goes there; a steeper one leaves it where the 12° climb ends."""
    sc = stand_in()
    sc.vehicle.takeoff_climb_deg = measured
    takeoff = build_mission(sc, ROUTE)[0].items[0]
    east, north = _en((47.0, 8.5), (takeoff.x, takeoff.y))
    assert math.hypot(east, north) == pytest.approx((380.0 - ground(47.0, 8.5)) / math.tan(math.radians(angle)),
                                                    rel=1e-3)


def test_relative_and_terrain_frames_convert_with_the_dem() -> None:
    home_ground = ground(47.0, 8.5)
    rel, _ = build_mission(stand_in(), ROUTE, altitude_frame="relative")
    agl, notes = build_mission(stand_in(), ROUTE, altitude_frame="terrain")
    # The takeoff of a terrain-frame mission stays relative to home (ArduPlane completes a terrain-frame
    # NAV_TAKEOFF at once, on the ground); the waypoints are above the terrain.
    assert agl.items[0].frame == FRAME_GLOBAL_RELATIVE_ALT
    assert agl.items[0].z == pytest.approx(ROUTE[0][2] - home_ground, abs=5e-3)
    for r, a, point in zip(rel.items[1:4], agl.items[1:4], ROUTE[1:], strict=True):
        assert r.frame == FRAME_GLOBAL_RELATIVE_ALT and a.frame == FRAME_GLOBAL_TERRAIN_ALT
        assert r.z == pytest.approx(point[2] - home_ground, abs=5e-3)  # centimetres, as ArduPilot stores them
        assert a.z == pytest.approx(point[2] - ground(point[0], point[1]), abs=5e-3)
        assert r.extra["AltitudeMode"] == 1 and a.extra["AltitudeMode"] == 4
    # A linear slope: straight AGL flight is the planned AMSL line exactly.
    assert any(re.search(r"by up to 0\.0 m", n) for n in notes)


def test_terrain_note_measures_a_hill_between_waypoints() -> None:
    hill = SlopeTerrain(hill_m=60.0, hill_at=(47.04, 8.54))  # mid-leg between route points 1 and 2
    _, notes = build_mission(stand_in(hill), ROUTE, altitude_frame="terrain")
    (note,) = [n for n in notes if n.startswith("terrain frame")]
    worst = float(re.search(r"by up to ([0-9.]+) m", note).group(1))
    assert 45.0 < worst <= 60.0 and "above plan" in note and "leg 1" in note


def test_px4_lands_by_default_on_a_gentle_glide() -> None:
    mission, notes = build_mission(stand_in(), ROUTE, firmware="px4")
    assert [i.command for i in mission.items][-4:] == [NAV_WAYPOINT, DO_LAND_START, NAV_WAYPOINT, NAV_LAND]
    goal = ROUTE[-1]
    approach, land = mission.items[-2], mission.items[-1]
    assert (land.x, land.y) == (goal[0], goal[1]) and land.z == pytest.approx(ground(goal[0], goal[1]), abs=5e-3)
    # The approach waypoint is on the last leg, at the leg's altitude there (no turn, no change of slope).
    leg_len = math.hypot(*_en(ROUTE[-2][:2], goal[:2]))
    back = math.hypot(*_en(goal[:2], (approach.x, approach.y)))
    assert land.params[3] is None
    assert approach.z == pytest.approx(goal[2] - (goal[2] - ROUTE[-2][2]) * back / leg_len, abs=0.02)
    assert mission.items[-4].x == ROUTE[-2][0]  # the goal waypoint itself is replaced by the glide
    # PX4 1.16 refuses a DO_LAND_START with a position ("Invalid item"): frame 2, zeros, as QGC writes it.
    land_start = mission.items[-3]
    assert land_start.frame == 2 and (land_start.x, land_start.y, land_start.z) == (0.0, 0.0, 0.0)
    east = math.radians(approach.y - goal[1]) * R_EARTH * math.cos(math.radians(goal[0]))
    north = math.radians(approach.x - goal[0]) * R_EARTH
    glide = math.degrees(math.atan2(approach.z - land.z, math.hypot(east, north)))
    assert 4.0 <= glide <= 5.0
    # Back along the last leg: the approach lies on the incoming side of the goal.
    leg = ROUTE[-1] - ROUTE[-2]
    leg_en = np.array([math.radians(leg[1]) * R_EARTH * math.cos(math.radians(goal[0])),
                       math.radians(leg[0]) * R_EARTH])
    cos = np.dot(leg_en, [east, north]) / (np.linalg.norm(leg_en) * math.hypot(east, north))
    assert cos == pytest.approx(-1.0, abs=1e-6)
    assert not any("MIS_TKO_LAND_REQ" in n for n in notes)
    assert any("glide 4.5°" in n for n in notes)


@pytest.mark.parametrize("ending", ["rtl", "loiter"])
def test_px4_without_landing_names_the_parameter(ending: str) -> None:
    mission, notes = build_mission(stand_in(), ROUTE, firmware="px4", ending=ending)
    assert any("MIS_TKO_LAND_REQ" in n for n in notes)
    assert mission.items[-1].command == {"rtl": NAV_RETURN_TO_LAUNCH, "loiter": NAV_LOITER_UNLIM}[ending]


def test_loiter_at_the_goal() -> None:
    mission, _ = build_mission(stand_in(), ROUTE, ending="loiter")
    loiter = mission.items[-1]
    assert (loiter.x, loiter.y, loiter.z) == tuple(ROUTE[-1]) and loiter.params[2] >= 33.0
    assert loiter.params[3] == 0.0  # NaN only where ArduPilot allows it


def test_px4_terrain_frame_is_a_clear_error() -> None:
    with pytest.raises(MissionFileError, match="PX4 accepts no terrain frame"):
        build_mission(stand_in(), ROUTE, firmware="px4", altitude_frame="terrain")


@pytest.mark.parametrize("kwargs,message", [
    ({"firmware": "inav"}, "firmware 'inav'"),
    ({"ending": "crash"}, "ending 'crash'"),
    ({"altitude_frame": "agl"}, "altitude frame 'agl'"),
])
def test_bad_choices(kwargs, message: str) -> None:
    with pytest.raises(MissionFileError, match=message):
        build_mission(stand_in(), ROUTE, **kwargs)


def test_bad_routes() -> None:
    with pytest.raises(MissionFileError, match="route must be"):
        build_mission(stand_in(), ROUTE[:1])
    low = ROUTE.copy()
    low[2, 2] = 200.0
    with pytest.raises(MissionFileError, match="route point 2 at 200.0 m AMSL is not above the ground"):
        build_mission(stand_in(), low)


@pytest.mark.parametrize("firmware,frame,ending", [("ardupilot", "terrain", "land"), ("px4", "relative", None)])
def test_built_missions_write_and_read_back(tmp_path: Path, firmware: str, frame: str, ending) -> None:
    mission, _ = build_mission(stand_in(), ROUTE, firmware=firmware, altitude_frame=frame, ending=ending)
    plan = json.loads(mission_text(mission, "plan"))
    assert plan["mission"]["firmwareType"] == {"ardupilot": 3, "px4": 12}[firmware]
    for obj in plan["mission"]["items"]:
        if "AltitudeMode" in obj:
            assert isinstance(obj["Altitude"], (int, float)) and isinstance(obj["AMSLAltAboveTerrain"], (int, float))
    for fmt in ("plan", "waypoints", "geojson", "kml"):
        write_mission(mission, tmp_path / f"m.{fmt}", fmt)
    back = read_mission(tmp_path / "m.plan")
    assert back.items == mission.items and back.home == mission.home


@pytest.fixture(scope="module")
def jacksboro():
    from mission_planner.scenario import load_scenario

    return load_scenario(ROOT / "examples" / "jacksboro.toml")


def _jacksboro_route(scenario) -> np.ndarray:
    return np.vstack([scenario.start_lla, [36.56, -84.30, 1000.0], [36.54, -84.18, 900.0], scenario.goal_lla])


def test_with_the_real_jacksboro_scenario(jacksboro, tmp_path: Path) -> None:
    scenario = jacksboro
    start = scenario.start_lla
    mission, notes = build_mission(scenario, _jacksboro_route(scenario), ending="land", altitude_frame="terrain")
    home_ground = float(scenario.terrain.elevation_latlon(start[0], start[1]))
    assert mission.home == pytest.approx((start[0], start[1], home_ground), abs=1e-3)
    assert mission.items[0].z == pytest.approx(start[2] - home_ground, abs=5e-3)
    assert mission.items[0].params[0] == scenario.vehicle.takeoff_pitch_deg
    assert mission.items[1].params[1] == scenario.vehicle.acceptance_radius_m
    for item in mission.items:
        if item.frame == FRAME_GLOBAL_TERRAIN_ALT:
            ground_here = float(scenario.terrain.elevation_latlon(item.x, item.y))
            assert item.z == pytest.approx(item.extra["AMSLAltAboveTerrain"] - ground_here, abs=1e-2)
    assert any(n.startswith("terrain frame") for n in notes)
    out = write_mission(mission, tmp_path / "jacksboro.plan")
    assert read_mission(out).items == mission.items
    kml = write_mission(mission, tmp_path / "jacksboro.kml", threats_lla=scenario.threats_lla)
    assert kml.read_text().count("threat ") == len(scenario.threats_lla)


def test_px4_landing_on_the_real_dem(jacksboro) -> None:
    mission, notes = build_mission(jacksboro, _jacksboro_route(jacksboro), firmware="px4")
    approach, land = mission.items[-2], mission.items[-1]
    ground_goal = float(jacksboro.terrain.elevation_latlon(land.x, land.y))
    assert land.command == NAV_LAND and land.z == pytest.approx(ground_goal, abs=1e-3)
    east = math.radians(approach.y - land.y) * R_EARTH * math.cos(math.radians(land.x))
    north = math.radians(approach.x - land.x) * R_EARTH
    assert math.degrees(math.atan2(approach.z - land.z, math.hypot(east, north))) <= 5.0
    assert any(n.startswith("ending: landing under the goal") for n in notes)
    # The glide is judged as flown: its part near the ground is terminal, the rest against min_clearance_m.
    from mission_planner.checks import check_mission

    report = check_mission(jacksboro, mission)
    landing = [t for t in report.terminal if t["phase"] == "landing"]
    assert landing and 0 < landing[0]["length_m"] < 2000


@pytest.mark.parametrize("firmware", ["ardupilot", "px4"])
def test_landing_from_a_short_last_leg_starts_the_glide_at_the_last_waypoint(firmware: str) -> None:
    route = np.array([[47.0, 8.50, 380.0], [47.03, 8.53, 450.0], [47.0805, 8.5995, 520.0], [47.08, 8.60, 520.0]])
    mission, notes = build_mission(stand_in(), route, firmware=firmware, ending="land")
    assert [i.command for i in mission.items] == [NAV_TAKEOFF, NAV_WAYPOINT, DO_LAND_START, NAV_WAYPOINT, NAV_LAND]
    assert [i.extra["doJumpId"] for i in mission.items] == [1, 2, 3, 4, 5]
    assert (mission.items[3].x, mission.items[3].y) == tuple(route[2][:2])  # the route's last waypoint
    assert any("too short" in n for n in notes)
