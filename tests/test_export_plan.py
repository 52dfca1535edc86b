"""QGroundControl .plan: writing as QGC writes, strict reading, fixtures, pass-through, round trips."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import pytest
from conftest import require_shared

from mission_planner.errors import MissionFileError
from mission_planner.export import mission_text, read_mission, write_mission
from mission_planner.export.qgc_plan import parse_plan, plan_dict
from mission_planner.mission import (
    DO_CHANGE_SPEED,
    FRAME_GLOBAL,
    FRAME_GLOBAL_RELATIVE_ALT,
    FRAME_MISSION,
    NAV_LAND,
    NAV_RETURN_TO_LAUNCH,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    Mission,
    MissionItem,
)

GOOD_PLANS = ["mavsdk__qgroundcontrol_sample.plan", "mavsdk__qgroundcontrol_sample_with_digicam_control.plan",
              "mavsdk__qgroundcontrol_sample_with_survey.plan", "qgc__ArduPilotSITL-ArduPlane.plan",
              "qgc__PX4SITL-ArduPlane.plan", "qgc__TerrainTest-ArduPlane.plan", "qgc__simple_square.plan"]
NEGATIVE_PLANS = {
    "mavsdk__qgroundcontrol_sample_with_survey_missing_items.plan": "TransectStyleComplexItem.Items",
    "mavsdk__qgroundcontrol_sample_without_mission.plan": "missing key 'mission'",
    "mavsdk__qgroundcontrol_sample_wrong_mission_version.plan": "mission.version: is 7",
    "mavsdk__qgroundcontrol_sample_wrong_overall_version.plan": "plan.version: is 42",
}


def plans_dir() -> Path:
    return require_shared("fixtures/plans")


def small_mission() -> Mission:
    """Home, takeoff, two waypoints, a DO_ command, land, RTL: what the project writes."""
    home = (47.3977507, 8.5456075, 488.5)
    items = [
        MissionItem(NAV_TAKEOFF, FRAME_GLOBAL_RELATIVE_ALT, (15.0, 0.0, 0.0, None), 47.3977507, 8.5456075, 50.0),
        MissionItem(NAV_WAYPOINT, FRAME_GLOBAL, (0.0, 30.0, 0.0, None), 47.39777106, 8.5466122, 560.25),
        MissionItem(DO_CHANGE_SPEED, FRAME_MISSION, (0.0, 18.0, -1.0, 0.0), 0.0, 0.0, 0.0),
        MissionItem(NAV_WAYPOINT, FRAME_GLOBAL_RELATIVE_ALT, (0.0, 30.0, 0.0, None), 47.3982738, 8.5466053, 70.0),
        MissionItem(NAV_LAND, FRAME_GLOBAL_RELATIVE_ALT, (0.0, 0.0, 0.0, None), 47.3982784, 8.5456082, 0.0),
        MissionItem(NAV_RETURN_TO_LAUNCH, FRAME_MISSION, (0.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0),
    ]
    return Mission(items=items, home=home, firmware="ardupilot", cruise_speed_ms=18.0)


# ------------------------------------------------------------------------------------------- writing
def test_written_plan_has_the_qgc_layout() -> None:
    plan = json.loads(mission_text(small_mission(), "plan"))
    assert plan["fileType"] == "Plan" and plan["version"] == 1 and isinstance(plan["groundStation"], str)
    assert plan["geoFence"] == {"circles": [], "polygons": [], "version": 2}
    assert plan["rallyPoints"] == {"points": [], "version": 2}
    m = plan["mission"]
    assert (m["version"], m["firmwareType"], m["vehicleType"]) == (2, 3, 1)
    assert m["cruiseSpeed"] == 18 and m["hoverSpeed"] == 5
    assert m["plannedHomePosition"] == [47.3977507, 8.5456075, 488.5]
    assert m["globalPlanAltitudeMode"] == 0  # frames 0 and 3 mixed
    assert len(m["items"]) == 6  # home is not an item in a .plan
    for k, item in enumerate(m["items"]):
        assert item["type"] == "SimpleItem" and item["autoContinue"] is True
        assert item["doJumpId"] == k + 1 and len(item["params"]) == 7


def test_written_items_carry_real_altitude_keys_and_null_only_in_param4() -> None:
    items = json.loads(mission_text(small_mission(), "plan"))["mission"]["items"]
    takeoff, wp_amsl, speed, wp_rel, land, rtl = items
    assert (takeoff["AltitudeMode"], takeoff["Altitude"], takeoff["AMSLAltAboveTerrain"]) == (1, 50, 538.5)
    assert (wp_amsl["AltitudeMode"], wp_amsl["Altitude"], wp_amsl["AMSLAltAboveTerrain"]) == (2, 560.25, 560.25)
    assert wp_rel["AMSLAltAboveTerrain"] == 558.5
    assert not any(k in speed for k in ("AltitudeMode", "Altitude", "AMSLAltAboveTerrain"))
    assert not any(k in rtl for k in ("AltitudeMode", "Altitude", "AMSLAltAboveTerrain"))
    for item in items:
        nulls = [k for k, v in enumerate(item["params"]) if v is None]
        assert nulls == ([3] if item["command"] in (16, 21, 22) else [])
    assert takeoff["params"] == [15, 0, 0, None, 47.3977507, 8.5456075, 50]


def test_text_is_qt_style_json() -> None:
    text = mission_text(small_mission(), "plan")
    assert text.endswith("}\n") and "NaN" not in text and "Infinity" not in text
    assert '    "fileType": "Plan",' in text.splitlines()  # 4-space indent, sorted keys
    assert '"version": 1' in text and '"version": 1.0' not in text  # MAVSDK wants an integer


def test_infinite_values_are_refused() -> None:
    mission = small_mission()
    mission.items[1].z = math.inf
    with pytest.raises(MissionFileError, match=r"mission item 1 \(command 16\) params\[6\]"):
        mission_text(mission, "plan")


def test_round_trip_is_identical(tmp_path: Path) -> None:
    first = tmp_path / "a.plan"
    second = tmp_path / "b.plan"
    write_mission(small_mission(), first)
    mission = read_mission(first)
    write_mission(mission, second)
    assert first.read_bytes() == second.read_bytes()
    assert [i.params7() for i in mission.items] == [i.params7() for i in small_mission().items]
    assert mission.home == small_mission().home and mission.firmware == "ardupilot"


def test_fence_and_rally_round_trip() -> None:
    mission = small_mission()
    mission.fence = [MissionItem(5001, FRAME_GLOBAL, (3.0, 0, 0, 0), 47.39, 8.54, 0),
                     MissionItem(5001, FRAME_GLOBAL, (3.0, 0, 0, 0), 47.40, 8.54, 0),
                     MissionItem(5001, FRAME_GLOBAL, (3.0, 0, 0, 0), 47.40, 8.55, 0),
                     MissionItem(5004, FRAME_GLOBAL, (120.0, 0, 0, 0), 47.395, 8.545, 0)]
    mission.rally = [MissionItem(5100, FRAME_GLOBAL_RELATIVE_ALT, (0, 0, 0, 0), 47.396, 8.546, 60.0)]
    plan = plan_dict(mission)
    assert plan["geoFence"]["polygons"] == [{"inclusion": True, "version": 1,
                                             "polygon": [[47.39, 8.54], [47.40, 8.54], [47.40, 8.55]]}]
    assert plan["geoFence"]["circles"] == [{"circle": {"center": [47.395, 8.545], "radius": 120},
                                            "inclusion": False, "version": 1}]
    assert plan["rallyPoints"]["points"] == [[47.396, 8.546, 60]]
    back = parse_plan(json.dumps(plan))
    assert back.fence == mission.fence and back.rally == mission.rally


# ------------------------------------------------------------------------------------------- fixtures
@pytest.mark.parametrize("name", GOOD_PLANS)
def test_fixture_reads_every_simple_item(name: str) -> None:
    path = plans_dir() / name
    raw = json.loads(path.read_text())
    mission = read_mission(path)
    simple = [o for o in raw["mission"]["items"] if o["type"] == "SimpleItem"]
    assert len(mission.items) == len(simple)
    for item, obj in zip(mission.items, simple, strict=True):
        assert (item.command, item.frame, item.autocontinue) == (obj["command"], obj["frame"], obj["autoContinue"])
        expected = [None if v is None else float(v) for v in obj["params"]]
        got = [None if (v is None or (k >= 4 and math.isnan(v))) else v for k, v in enumerate(item.params7())]
        assert got == expected
    assert mission.home == tuple(raw["mission"]["plannedHomePosition"])
    assert mission.firmware == {3: "ardupilot", 12: "px4"}[raw["mission"]["firmwareType"]]


@pytest.mark.parametrize("name", GOOD_PLANS)
def test_fixture_re_exports_the_same_plan(name: str, tmp_path: Path) -> None:
    """Everything but groundStation (now this project) comes back as QGC wrote it, ComplexItems too."""
    path = plans_dir() / name
    raw = json.loads(path.read_text())
    out = tmp_path / "out.plan"
    write_mission(read_mission(path), out)
    again = json.loads(out.read_text())
    assert again.pop("groundStation") == "mission_planner"
    raw.pop("groundStation")
    assert again == raw
    second = tmp_path / "second.plan"
    write_mission(read_mission(out), second)
    assert second.read_bytes() == out.read_bytes()


def test_complex_item_is_kept_in_passthrough_and_refused_elsewhere(tmp_path: Path) -> None:
    path = plans_dir() / "mavsdk__qgroundcontrol_sample_with_survey.plan"
    mission = read_mission(path)
    complex_items = [(k, o) for k, o in mission.passthrough if k >= 0]
    assert [(k, o["complexItemType"]) for k, o in complex_items] == [(1, "survey")]
    for fmt in ("waypoints", "geojson", "kml"):
        with pytest.raises(MissionFileError, match=r"mission item 1 \(ComplexItem 'survey'\)"):
            write_mission(mission, tmp_path / "out", fmt)
        assert not (tmp_path / "out").exists()


def test_digicam_fixture_keeps_its_unknown_keys() -> None:
    mission = read_mission(plans_dir() / "mavsdk__qgroundcontrol_sample_with_digicam_control.plan")
    (item,) = mission.items
    assert item.command == 203 and item.extra["doJumpId"] == 7
    assert {"altitudeMode", "altitude", "amslaltAboveTerrain"} <= set(item.extra)


@pytest.mark.parametrize("name,message", sorted(NEGATIVE_PLANS.items()))
def test_negative_fixture_fails_clearly(name: str, message: str) -> None:
    path = plans_dir() / name
    with pytest.raises(MissionFileError) as info:
        read_mission(path)
    assert str(path) in str(info.value) and message in str(info.value)


# ------------------------------------------------------------------------------------------- bad input
def _plan() -> dict:
    return plan_dict(small_mission())


def _mutated(change) -> str:
    plan = copy.deepcopy(_plan())
    change(plan)
    return json.dumps(plan)


@pytest.mark.parametrize("change,message", [
    (lambda p: p.pop("rallyPoints"), "missing key 'rallyPoints'"),
    (lambda p: p.pop("geoFence"), "missing key 'geoFence'"),
    (lambda p: p.update(version=1.0), "plan.version: is 1.0"),
    (lambda p: p.update(fileType="Mission"), "fileType: is 'Mission'"),
    (lambda p: p["geoFence"].update(version=1), "geoFence.version: is 1"),
    (lambda p: p["rallyPoints"].update(version="2"), "rallyPoints.version: is '2'"),
    (lambda p: p["mission"].pop("plannedHomePosition"), "missing key 'plannedHomePosition'"),
    (lambda p: p["mission"].update(plannedHomePosition=[47.0, 8.0]), r"plannedHomePosition: is \[47.0, 8.0\]"),
    (lambda p: p["mission"]["items"][1].update(autoContinue=1), r"mission item 1 \(command 16\) autoContinue"),
    (lambda p: p["mission"]["items"][2]["params"].pop(), r"mission item 2 \(command 178\) params: has 6"),
    (lambda p: p["mission"]["items"][0]["params"].__setitem__(0, "15"), r"params\[0\]: is '15'"),
    (lambda p: p["mission"]["items"][3].pop("Altitude"), "QGC needs the three together"),
    (lambda p: p["mission"]["items"][4].pop("command"), "mission item 4: missing key 'command'"),
    (lambda p: p["mission"]["items"][4].update(type="Simple"), "mission item 4: type 'Simple'"),
    (lambda p: p["mission"]["items"].append({"type": "ComplexItem"}), "without a complexItemType"),
    (lambda p: p["mission"].update(items={}), "mission.items: must be a JSON array"),
])
def test_bad_plan_names_file_and_item(change, message: str) -> None:
    with pytest.raises(MissionFileError, match=message) as info:
        parse_plan(_mutated(change), "bad.plan")
    assert str(info.value).startswith("bad.plan: ")


@pytest.mark.parametrize("text,message", [
    ('{"fileType": "Plan",', "malformed JSON at line 1"),
    ('{"fileType": "Plan", "version": NaN}', "NaN is not a JSON number"),
    ("[1, 2]", "top level must be a JSON object"),
    ("", "neither a QGroundControl .plan"),
])
def test_malformed_files(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.plan"
    path.write_text(text)
    with pytest.raises(MissionFileError, match=message):
        read_mission(path)


def test_missing_and_binary_files(tmp_path: Path) -> None:
    with pytest.raises(MissionFileError, match="cannot read"):
        read_mission(tmp_path / "absent.plan")
    (tmp_path / "bin.plan").write_bytes(b"\xff\xfe\x00{")
    with pytest.raises(MissionFileError, match="not UTF-8"):
        read_mission(tmp_path / "bin.plan")
    with pytest.raises(MissionFileError, match="is a folder"):
        read_mission(tmp_path)


def test_passthrough_items_go_back_to_their_index_and_unknown_keys_survive() -> None:
    mission = small_mission()
    mission.items = mission.items[:2]
    first = {"type": "ComplexItem", "complexItemType": "fwLandingPattern", "version": 2}
    last = {"type": "ComplexItem", "complexItemType": "CorridorScan", "version": 3}
    mission.passthrough = [(9, last), (0, first),
                           (-1, {"section": "geoFence", "key": "breachReturn", "value": [47.0, 8.0, 100]})]
    plan = plan_dict(mission)
    items = plan["mission"]["items"]
    assert [o.get("complexItemType") or o["command"] for o in items] == ["fwLandingPattern", 22, 16, "CorridorScan"]
    assert plan["geoFence"]["breachReturn"] == [47.0, 8.0, 100]
    back = parse_plan(json.dumps(plan))
    assert [e for e in back.passthrough if e[0] >= 0] == [(0, first), (3, last)]
    assert mission.passthrough[2] in back.passthrough
    assert plan_dict(back) == plan
