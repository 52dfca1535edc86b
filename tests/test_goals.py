"""Several goals ([[goals]]) visited in order: each leg planned with the same optimiser, the joins
flown as the autopilot flies them (a loiter where a join is sharper than the turn limit), the whole
mission checked as one."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from mission_planner.cli import main
from mission_planner.errors import ScenarioError
from mission_planner.export import read_mission
from mission_planner.mission import NAV_LOITER_TURNS, NAV_RETURN_TO_LAUNCH, NAV_WAYPOINT

GOALS = """name = "jacksboro_goals"
[terrain]
dem = "builtin:jacksboro"
[start]
lat = 36.60
lon = -84.38
alt_agl_m = 80
[[goals]]
name = "survey A"
lat = 36.66
lon = -84.20
alt_agl_m = 120
[[goals]]
name = "drop B"
lat = 36.52
lon = -84.11
alt_agl_m = 80
loiter_turns = 2
[[goals]]
name = "back"
lat = 36.56
lon = -84.33
alt_agl_m = 100
[vehicle]
airspeed_ms = 18
max_bank_deg = 45
max_turn_deg = 60
min_clearance_m = 40
[space]
z_max_m = 1500
[planner]
waypoints = 8
"""


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "goals.toml"
    p.write_text(text)
    return p


def test_goals_parse_in_order(tmp_path):
    from mission_planner.scenario import load_scenario

    sc = load_scenario(_write(tmp_path, GOALS))
    assert sc.goal_names == ["survey A", "drop B", "back"] and sc.goal_loiter_turns == [0, 2, 0]
    assert sc.via.shape == (2, 3)
    lat, lon, _ = sc.to_geodetic(sc.via)[1]
    assert (round(lat, 6), round(lon, 6)) == (36.52, -84.11)
    lat, lon, _ = sc.goal_lla
    assert (round(lat, 6), round(lon, 6)) == (36.56, -84.33)
    for text, message in ((GOALS.replace("[start]", "[goal]\nlat = 36.5\nlon = -84.2\nalt_agl_m = 50\n[start]"),
                           "not both"),
                          (GOALS.replace("loiter_turns = 2", "loiter_turns = -1"), "loiter_turns"),
                          (GOALS.replace("lat = 36.66", "lat = 38.66"), "outside the flight space")):
        with pytest.raises(ScenarioError) as exc:
            load_scenario(_write(tmp_path, text))
        assert message in str(exc.value), str(exc.value)


def test_goals_planned_in_order_and_checked_as_one(tmp_path):
    scenario = _write(tmp_path, GOALS)
    out = tmp_path / "g.plan"
    r = CliRunner().invoke(main, ["plan", str(scenario), "-o", str(out), "--report", str(tmp_path / "r.json")])
    assert r.exit_code == 0, r.output
    mission = read_mission(out)
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["feasible"] and report["params"]["legs"] == 4  # three goals, then the planned way home
    pos = [(i.command, round(i.x, 5), round(i.y, 5)) for i in mission.items if i.command in (16, 18)]
    index = {g: next(k for k, p in enumerate(pos) if p[1:] == g) for g in ((36.66, -84.2), (36.52, -84.11),
                                                                           (36.56, -84.33))}
    assert index[(36.66, -84.2)] < index[(36.52, -84.11)] < index[(36.56, -84.33)]  # visited in order
    drop = pos[index[(36.52, -84.11)]]
    assert drop[0] == NAV_LOITER_TURNS
    loiter = next(i for i in mission.items if i.command == NAV_LOITER_TURNS and round(i.x, 5) == 36.52)
    assert loiter.params[0] == 2.0 and loiter.params[2] >= 60
    # The way home is planned, not the whole route flown back: it ends over the start, then RTL.
    assert mission.items[-1].command == NAV_RETURN_TO_LAUNCH
    last = [i for i in mission.items if i.command == NAV_WAYPOINT][-1]
    assert (round(last.x, 5), round(last.y, 5)) == (36.6, -84.38)
    # The whole mission passes check, as written.
    assert CliRunner().invoke(main, ["check", str(scenario), str(out)]).exit_code == 0


def test_a_sharp_join_gets_a_loiter(tmp_path):
    """An out-and-back: the second goal lies behind the first, so the join turns ~180°: flown on a
    loiter circle (one turn), never as a corner beyond max_turn_deg."""
    from mission_planner.planning import plan_route
    from mission_planner.scenario import load_scenario

    back = "[[goals]]\nname = \"back\"\nlat = 36.56\nlon = -84.33\nalt_agl_m = 100\n"
    text = GOALS.replace("lat = 36.52\nlon = -84.11", "lat = 36.61\nlon = -84.34").replace(
        "loiter_turns = 2\n", "").replace(back, "")
    sc = load_scenario(_write(tmp_path, text))
    res = plan_route(sc, firmware="ardupilot", ending="loiter", altitude_frame="amsl")
    assert res.feasible, [v.message for v in res.check.violations]
    turns = [i for i in res.mission.items if i.command == NAV_LOITER_TURNS]
    assert len(turns) == 1 and (round(turns[0].x, 5), round(turns[0].y, 5)) == (36.66, -84.2)
    assert res.check.max_turn_deg <= sc.vehicle.max_turn_deg
    pts = res.points
    assert np.isclose(pts[:, :2], sc.via[0, :2]).all(axis=1).any()  # the goal is a route point, never dropped


def test_close_waypoints_never_drop_a_goal():
    from mission_planner.planning import drop_close_waypoints

    pts = np.array([[0, 0, 0], [100, 0, 0], [105, 0, 0], [110, 0, 0], [400, 0, 0], [800, 0, 0.0]])
    kept, dropped, goals = drop_close_waypoints(pts, 50.0, [2])
    assert goals == [1] and kept[1, 0] == 105 and dropped == 2
