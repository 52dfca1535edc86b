"""[mission] landing: the fixed-wing landing pattern (DO_LAND_START, NAV_LOITER_TO_ALT, NAV_LAND) on a
given heading, its geometry, its refusals, and the ArduPilot storage of NAV_LAND that a verify must allow."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mission_planner.errors import MissionPlannerError, ScenarioError
from mission_planner.mission import DO_LAND_START, NAV_LAND, NAV_LOITER_TO_ALT

BASE = """name = "landing"
[terrain]
dem = "builtin:jacksboro"
[start]
lat = 36.60
lon = -84.38
alt_agl_m = 80
[goal]
lat = 36.615
lon = -84.355
alt_agl_m = 120
[mission]
landing = { lat = 36.60, lon = -84.38, HEADING }
[vehicle]
airspeed_ms = 18
max_bank_deg = 45
max_turn_deg = 60
min_clearance_m = 40
[space]
z_max_m = 1500
[planner]
waypoints = 4
iterations = 40
seed = 2
"""


def _scenario(tmp_path: Path, heading: str = "heading_deg = 180", extra: str = ""):
    from mission_planner.scenario import load_scenario

    p = tmp_path / "land.toml"
    p.write_text(BASE.replace("HEADING", heading).replace("[vehicle]", extra + "[vehicle]"))
    return load_scenario(p)


def test_pattern_geometry(tmp_path):
    from mission_planner.export.builder import loiter_radius_m
    from mission_planner.flight import landing_pattern

    sc = _scenario(tmp_path, "heading_deg = 180, glide_slope_deg = 5, approach_agl_m = 70")
    r = loiter_radius_m(sc.vehicle)
    p = landing_pattern(sc, sc.mission.landing, r)
    touch = p.touchdown
    # The loiter centre lies up the approach (north of a southbound landing), the glide from the
    # circle's tangent exit has the slope asked for, and the approach altitude is 70 m over touchdown.
    d = p.centre[:2] - touch[:2]
    assert d[0] == pytest.approx(0.0, abs=1e-6) and d[1] > 0
    run = math.sqrt(float(d @ d) - r * r)
    assert math.degrees(math.atan2(p.centre[2] - touch[2], run)) == pytest.approx(5.0, abs=1e-9)
    assert p.centre[2] - touch[2] == pytest.approx(70.0)


def test_landing_mission_is_planned_and_proven(tmp_path):
    from mission_planner.planning import plan_route

    sc = _scenario(tmp_path)
    res = plan_route(sc, firmware="ardupilot", ending=None, altitude_frame="amsl")
    assert res.feasible, [v.message for v in res.check.violations]
    items = res.mission.items
    assert [i.command for i in items[-3:]] == [DO_LAND_START, NAV_LOITER_TO_ALT, NAV_LAND]
    land = items[-1]
    assert (round(land.x, 6), round(land.y, 6)) == (36.6, -84.38)
    assert land.z == pytest.approx(float(sc.terrain.elevation_latlon(np.array([36.6]), np.array([-84.38]))[0]),
                                   abs=0.01)
    assert any(t["phase"] == "landing" for t in res.check.terminal)
    assert any("RTL_AUTOLAND" in n for n in res.notes)


def test_landing_refusals(tmp_path):
    from mission_planner.planning import plan_route

    # Into rising ground: the approach loiter cannot keep min_clearance_m at 60 m over the touchdown.
    sc = _scenario(tmp_path, "heading_deg = 270")
    with pytest.raises(MissionPlannerError, match="approach loiter .* raise approach_agl_m"):
        plan_route(sc, firmware="ardupilot", ending=None, altitude_frame="amsl")
    with pytest.raises(MissionPlannerError, match="ends the mission with a landing"):
        plan_route(_scenario(tmp_path), firmware="ardupilot", ending="rtl", altitude_frame="amsl")
    for heading, message in (("glide_slope_deg = 4", "exactly one of heading_deg"),
                             ("heading_deg = 90, wind_from_deg = 90", "exactly one of heading_deg"),
                             ("heading_deg = 400", "out of range")):
        with pytest.raises(ScenarioError, match=message):
            _scenario(tmp_path, heading)
    p = tmp_path / "end.toml"
    p.write_text(BASE.replace("HEADING", "heading_deg = 180").replace("[mission]", "[mission]\nending = \"rtl\""))
    from mission_planner.scenario import load_scenario

    with pytest.raises(ScenarioError, match="ending"):
        load_scenario(p)


def test_wind_from_sets_the_heading(tmp_path):
    sc = _scenario(tmp_path, "wind_from_deg = 180")
    assert sc.mission.landing["heading_deg"] == 180.0


def test_ardupilot_stores_only_the_sign_of_a_landing_param4():
    from mission_planner.mavlink.wire import ardupilot_returned, compare_items, encode_item
    from mission_planner.mission import FRAME_GLOBAL, MissionItem

    sent = [encode_item(MissionItem(NAV_LAND, FRAME_GLOBAL, (0, 0, 0, v), 36.6, -84.38, 471.0)) for v in
            (0.0, -3.0, float("nan"))]
    assert [ardupilot_returned(w).param4 for w in sent] == [1.0, -1.0, 1.0]
    home = sent[0]
    back = [home] + [ardupilot_returned(w) for w in sent]
    assert compare_items([home] + sent, back, ardupilot=True) == []
    wrong = [home] + [ardupilot_returned(w) for w in sent[:1]] + [ardupilot_returned(sent[0])] * 2
    assert compare_items([home] + sent, wrong, ardupilot=True)  # -1 stored as 1 is a difference
