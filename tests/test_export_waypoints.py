"""QGC WPL 110 (.waypoints): home in row 0, fixtures, pymavlink's loader, errors naming the line."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from conftest import require_shared
from pymavlink import mavwp
from test_export_plan import small_mission

from mission_planner.errors import MissionFileError
from mission_planner.export import mission_text, read_mission, write_mission
from mission_planner.export.waypoints import parse_waypoints
from mission_planner.mission import FRAME_GLOBAL, Mission, MissionItem

FIXTURES = ["ardupilot__AltitudeSlopeMaxHeight__rapid-descent-then-climb.txt",
            "ardupilot__KalaupapaCanyonRun__mission.txt", "ardupilot__TerrainMission__ap-terrain.txt",
            "mavproxy__cmac-foamy-mission-ccw.txt", "mavsdk__mission_planner_sample.txt"]


def waypoints_dir() -> Path:
    return require_shared("fixtures/waypoints")


def _rows(path: Path) -> list[list[str]]:
    return [line.split() for line in path.read_text().splitlines()[1:] if line.strip()]


def test_row_zero_is_home_and_values_keep_their_precision(tmp_path: Path) -> None:
    path = write_mission(small_mission(), tmp_path / "m.waypoints")
    lines = path.read_text().splitlines()
    assert lines[0] == "QGC WPL 110" and len(lines) == 1 + 1 + 6
    assert lines[1].split("\t") == ["0", "0", "0", "16", "0.000000", "0.000000", "0.000000", "0.000000",
                                    "47.39775070", "8.54560750", "488.500000", "1"]
    takeoff = lines[2].split("\t")
    assert takeoff[:4] == ["1", "0", "3", "22"] and takeoff[4] == "15.000000"
    assert takeoff[7] == "0.000000"  # NaN yaw of TAKEOFF written as 0, as ArduPilot's own files do
    assert all(len(line.split("\t")) == 12 for line in lines[1:])
    back = read_mission(path)
    assert back.home == small_mission().home
    for got, want in zip(back.items, small_mission().items, strict=True):
        assert (got.command, got.frame) == (want.command, want.frame)
        assert got.x == pytest.approx(want.x, abs=5e-9) and got.y == pytest.approx(want.y, abs=5e-9)
        assert got.z == pytest.approx(want.z, abs=5e-7)


def test_round_trip_is_identical(tmp_path: Path) -> None:
    first = write_mission(small_mission(), tmp_path / "a.waypoints")
    second = write_mission(read_mission(first), tmp_path / "b.txt")
    assert first.read_bytes() == second.read_bytes()


def test_nan_outside_param4_of_nav_commands_is_refused() -> None:
    mission = small_mission()
    mission.items[2].params = (0.0, 18.0, None, 0.0)
    with pytest.raises(MissionFileError, match=r"mission item 2 \(command 178\) param3"):
        mission_text(mission, "waypoints")


def test_pymavlink_loads_what_we_write(tmp_path: Path) -> None:
    path = write_mission(small_mission(), tmp_path / "m.waypoints")
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(path)) == 7
    home = loader.wp(0)
    assert (home.command, home.frame, home.x, home.y, home.z) == (16, 0, 47.3977507, 8.5456075, 488.5)
    for k, item in enumerate(small_mission().items, start=1):
        wp = loader.wp(k)
        assert (wp.command, wp.frame, wp.seq) == (item.command, item.frame, k)
        assert wp.x == pytest.approx(item.x, abs=1e-7) and wp.z == pytest.approx(item.z, abs=0.01)
        assert wp.autocontinue == 1


@pytest.mark.parametrize("name", FIXTURES)
def test_fixture_reads_without_loss(name: str, tmp_path: Path) -> None:
    path = waypoints_dir() / name
    rows = _rows(path)
    mission = read_mission(path)
    has_home = rows[0][3] == "16"
    assert (mission.home is not None) == has_home
    item_rows = rows[1:] if has_home else rows
    assert len(mission.items) == len(item_rows)
    for item, row in zip(mission.items, item_rows, strict=True):
        assert (item.frame, item.command, item.autocontinue) == (int(row[2]), int(row[3]), row[11] == "1")
        assert [item.x, item.y, item.z] == [float(v) for v in row[8:11]]
        assert [0.0 if p is None else p for p in item.params] == [float(v) for v in row[4:8]]
    out = write_mission(mission, tmp_path / "out.waypoints")
    assert write_mission(read_mission(out), tmp_path / "again.waypoints").read_bytes() == out.read_bytes()


def test_home_row_of_ardupilot_fixture() -> None:
    mission = read_mission(waypoints_dir() / "mavproxy__cmac-foamy-mission-ccw.txt")
    assert mission.home == (-35.363262, 149.165237, 583.429993) and mission.firmware == "ardupilot"
    assert [i.command for i in mission.items][:2] == [22, 16] and mission.items[5].command == 177


def test_fence_and_rally_fixtures_read_into_their_lists(tmp_path: Path) -> None:
    fence = read_mission(waypoints_dir() / "pymavlink__fence-110.txt")
    assert fence.items == [] and fence.home is None
    assert [i.command for i in fence.fence] == [5001] * 8 + [5004] * 2
    out = write_mission(fence, tmp_path / "fence.txt")  # no home row in a fence list
    assert [[float(v) for v in r] for r in _rows(out)] == \
        [[float(v) for v in r] for r in _rows(waypoints_dir() / "pymavlink__fence-110.txt")]
    rally = read_mission(waypoints_dir() / "pymavlink__rally-110.txt")
    assert [i.command for i in rally.rally] == [5100, 5100]


def test_two_lists_in_one_file_are_refused() -> None:
    mission = small_mission()
    mission.fence = [MissionItem(5004, FRAME_GLOBAL, (50.0, 0, 0, 0), 47.0, 8.0, 0.0)]
    with pytest.raises(MissionFileError, match=r"fence item 0 \(command 5004\): a QGC WPL 110 file holds one"):
        mission_text(mission, "waypoints")


def test_no_home_writes_a_zero_home_row() -> None:
    text = mission_text(Mission(items=small_mission().items[:1]), "waypoints")
    assert text.splitlines()[1].split("\t")[8:11] == ["0.00000000", "0.00000000", "0.000000"]


@pytest.mark.parametrize("text,message", [
    ("QGC WPL 120\n", r"line 1: expected the header 'QGC WPL 110'"),
    ("QGC WPL 110\n0\t0\t0\t16\t0\t0\t0\t0\t1\t2\n", r"line 2: 10 fields, expected 12"),
    ("QGC WPL 110\n0\t0\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n2\t0\t3\t16\t0\t0\t0\t0\t1\t2\t3\t1\n",
     r"line 3: seq 2, expected 1"),
    ("QGC WPL 110\n0\t0\t0\tsixteen\t0\t0\t0\t0\t1\t2\t3\t1\n", r"line 2: seq, current, frame, command"),
    ("QGC WPL 110\n0\t0\t0\t16\t0\t0\t0\t0\tlat\t2\t3\t1\n", r"line 2: param1..4, x, y, z must be numbers"),
    ("QGC WPL 110\n0\t0\t0\t16\t0\t0\t0\t0\t1\t2\tinf\t1\n", r"line 2: infinite value"),
    ("QGC WPL 110\n0\t0\t0\t16\t0\t0\t0\t0\t1\t2\t3\t7\n", r"line 2: current 0 and autocontinue 7"),
    ("QGC WPL 110\n0\t0\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n1\t0\t0\t5001\t0\t0\t0\t0\t1\t2\t3\t1\n",
     r"line 3: fence/rally command 5001 in a mission file"),
])
def test_bad_rows_name_the_line(text: str, message: str) -> None:
    with pytest.raises(MissionFileError, match=message) as info:
        parse_waypoints(text, "bad.waypoints")
    assert str(info.value).startswith("bad.waypoints: ")


def test_crlf_and_nan_are_read() -> None:
    text = "QGC WPL 110\r\n0\t0\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\r\n1\t0\t3\t16\t0\t0\t0\tnan\t1.5\t2.5\t30\t1\r\n"
    mission = parse_waypoints(text)
    assert mission.home == (1.0, 2.0, 3.0) and mission.items[0].params[3] is None
    assert not math.isnan(mission.items[0].z)
