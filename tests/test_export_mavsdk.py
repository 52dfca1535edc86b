"""MAVSDK's own importers read what this project writes: same items, coordinates (1e-7°) and altitudes (1 cm).

MAVSDK 4.1's native binding has no System until a vehicle is heard, so a stand-in vehicle (pymavlink
heartbeats over loopback UDP) announces an ArduPilot or a PX4 autopilot. MAVSDK then behaves as it
does for that firmware: for ArduPilot it puts `plannedHomePosition` in front of the .plan items, and it
also puts a copy of row 0 in front of .waypoints items, although row 0 already is home (a MAVSDK bug
this test accounts for rather than copies).
"""

from __future__ import annotations

import math
import socket
import threading
from pathlib import Path

import pytest
from test_export_builder import ROUTE, stand_in
from test_export_plan import small_mission

from mission_planner.export import build_mission, write_mission
from mission_planner.mission import FRAME_FROM_INT, FRAME_GLOBAL, FRAME_MISSION, NAV_WAYPOINT, Mission, MissionItem

mavsdk = pytest.importorskip("mavsdk", reason="the mavsdk package is not installed")
pytest.importorskip("mavsdk.plugins.mission_raw.mission_raw", reason="mavsdk without the native MissionRaw")
from mavsdk.plugins.mission_raw.mission_raw import MissionRaw  # noqa: E402
from pymavlink import mavutil  # noqa: E402

ARDUPILOT, PX4 = 3, 12


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class StandInVehicle:
    """MAVSDK on a loopback port and a heartbeat-only vehicle of one autopilot type talking to it."""

    def __init__(self, autopilot: int):
        self.autopilot = autopilot
        self.port = _free_udp_port()
        self._stop = threading.Event()

    def __enter__(self) -> MissionRaw:
        config = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
        self.mavsdk = mavsdk.Mavsdk(config)
        assert self.mavsdk.add_any_connection(f"udpin://127.0.0.1:{self.port}") == mavsdk.ConnectionResult.SUCCESS
        self._thread = threading.Thread(target=self._beat, daemon=True)
        self._thread.start()
        system = self.mavsdk.first_autopilot(10.0)
        if system is None:
            self.__exit__()
            pytest.fail(f"MAVSDK heard no stand-in vehicle on udp 127.0.0.1:{self.port}")
        self.mission_raw = MissionRaw(system)
        return self.mission_raw

    def _beat(self) -> None:
        link = mavutil.mavlink_connection(f"udpout:127.0.0.1:{self.port}", source_system=1, source_component=1)
        try:
            while not self._stop.is_set():
                link.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_FIXED_WING, self.autopilot, 0, 0, 0)
                self._stop.wait(0.05)
        finally:
            link.close()

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        if getattr(self, "mission_raw", None) is not None:
            self.mission_raw.destroy()
        self.mavsdk.destroy()


@pytest.fixture(scope="module", params=[ARDUPILOT, PX4], ids=["ardupilot", "px4"])
def importer(request):
    with StandInVehicle(request.param) as mission_raw:
        yield request.param, mission_raw


def _home_item(mission: Mission) -> MissionItem:
    return MissionItem(NAV_WAYPOINT, FRAME_GLOBAL, (0.0, 0.0, 0.0, 0.0), *mission.home)


def assert_same(got, expected: list[MissionItem], nan_param4_as_zero: bool) -> None:
    assert [g.command for g in got] == [e.command for e in expected]
    for k, (g, e) in enumerate(zip(got, expected, strict=True)):
        where = f"item {k} (command {e.command})"
        assert FRAME_FROM_INT.get(g.frame, g.frame) == FRAME_FROM_INT.get(e.frame, e.frame), where
        assert g.autocontinue == int(e.autocontinue), where
        if e.frame == FRAME_MISSION:
            assert (g.x, g.y) == (int(e.x), int(e.y)), where
        else:
            assert abs(g.x / 1e7 - e.x) <= 1e-7 and abs(g.y / 1e7 - e.y) <= 1e-7, where
        assert abs(g.z - e.z) <= 0.01, where
        for n, (value, want) in enumerate(zip((g.param1, g.param2, g.param3, g.param4), e.params, strict=True)):
            if want is None:
                assert math.isnan(value) or (nan_param4_as_zero and value == 0.0), f"{where} param{n + 1}"
            else:
                assert value == pytest.approx(want, rel=1e-6, abs=1e-6), f"{where} param{n + 1}"


def _missions() -> dict[str, Mission]:
    return {
        "mixed frames": small_mission(),
        "ardupilot amsl rtl": build_mission(stand_in(), ROUTE)[0],
        "ardupilot relative land": build_mission(stand_in(), ROUTE, altitude_frame="relative", ending="land")[0],
        "px4 relative land": build_mission(stand_in(), ROUTE, firmware="px4", altitude_frame="relative")[0],
        "ardupilot terrain loiter": build_mission(stand_in(), ROUTE, altitude_frame="terrain", ending="loiter")[0],
    }


@pytest.mark.parametrize("name", list(_missions()))
def test_mavsdk_reads_our_plan(importer, name: str, tmp_path: Path) -> None:
    autopilot, mission_raw = importer
    mission = _missions()[name]
    path = write_mission(mission, tmp_path / "m.plan")
    data = mission_raw.import_qgroundcontrol_mission(str(path))
    expected = ([_home_item(mission)] if autopilot == ARDUPILOT else []) + mission.items
    assert_same(data.mission_items, expected, nan_param4_as_zero=False)
    assert [i.seq for i in data.mission_items] == list(range(len(expected)))
    assert data.geofence_items == [] and data.rally_items == []


@pytest.mark.parametrize("name", list(_missions()))
def test_mavsdk_reads_our_waypoints(importer, name: str, tmp_path: Path) -> None:
    autopilot, mission_raw = importer
    mission = _missions()[name]
    path = write_mission(mission, tmp_path / "m.waypoints")
    got = mission_raw.import_mission_planner_mission(str(path)).mission_items
    if autopilot == ARDUPILOT:  # MAVSDK's own home item in front of our row 0 (which is home)
        inserted, got = got[0], got[1:]
        assert (inserted.x, inserted.y, inserted.z, inserted.command) == (got[0].x, got[0].y, got[0].z, 16)
    assert_same(got, [_home_item(mission)] + mission.items, nan_param4_as_zero=True)
    # Both importers agree once MAVSDK's extra item is accounted for (for PX4 the .plan has no home item).
    plan = mission_raw.import_qgroundcontrol_mission(str(write_mission(mission, tmp_path / "m.plan"))).mission_items
    from_rows = got if autopilot == ARDUPILOT else got[1:]
    assert len(from_rows) == len(plan)
    for a, b in zip(from_rows, plan, strict=True):
        assert (a.command, a.x, a.y) == (b.command, b.x, b.y) and abs(a.z - b.z) <= 0.01


def test_mavsdk_refuses_the_negative_fixtures_we_refuse(importer) -> None:
    from conftest import require_shared

    from mission_planner.errors import MissionFileError
    from mission_planner.export import read_mission

    _, mission_raw = importer
    for name in ("mavsdk__qgroundcontrol_sample_wrong_mission_version.plan",
                 "mavsdk__qgroundcontrol_sample_wrong_overall_version.plan",
                 "mavsdk__qgroundcontrol_sample_without_mission.plan"):
        path = require_shared(f"fixtures/plans/{name}")
        with pytest.raises(MissionFileError):
            read_mission(path)
        with pytest.raises(mavsdk.MavsdkError):
            mission_raw.import_qgroundcontrol_mission(str(path))
