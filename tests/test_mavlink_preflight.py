"""Before an upload: the vehicle's home altitude, its terrain data and its RTL altitude.

The vehicle side is MAVSDK's servers on loopback: MissionRawServer, TelemetryServer publishing
HOME_POSITION, ParamServer holding RTL_ALTITUDE. MAVSDK answers no TERRAIN_CHECK, like any vehicle
without terrain support: a terrain-frame mission is refused there unless the user allows it.
ArduPlane SITL (where installed) answers TERRAIN_CHECK for real: see test_mavlink_sitl.py.
"""

from __future__ import annotations

import threading
import time

import pytest
from click.testing import CliRunner
from mavlink_relay import MavsdkVehicle

from mission_planner.cli import main
from mission_planner.export import write_mission
from mission_planner.mavlink import upload
from mission_planner.mavlink.preflight import PreflightRefused
from mission_planner.mission import Mission, MissionItem

pytestmark = pytest.mark.timeout(90)
HOME = (47.397742, 8.545594, 488.0)


class HomeVehicle(MavsdkVehicle):
    """MissionRawServer plus a TelemetryServer that publishes HOME_POSITION every 0.2 s, and a
    ParamServer with RTL_ALTITUDE."""

    def __init__(self, home_alt_m: float) -> None:
        super().__init__()
        from mavsdk.plugins.param_server import ParamServer
        from mavsdk.plugins.telemetry_server import Position, TelemetryServer

        self.telemetry = TelemetryServer(self.mavsdk.server_component())
        self.params = ParamServer(self.mavsdk.server_component())
        self.params.provide_param_float("RTL_ALTITUDE", 100.0)
        # MAVSDK 4.1's TelemetryServer::publish_home packs HOME_POSITION.altitude as
        # absolute_altitude_m × 1e-3 where MAVLink wants millimetres (seen on the wire: 491000 → 491):
        # publish a million times the altitude so that the vehicle sends it in mm, as autopilots do.
        self._home = Position(HOME[0], HOME[1], home_alt_m * 1e6, 0.0)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._publish, daemon=True)
        self._thread.start()

    def _publish(self) -> None:
        while not self._stop.is_set():
            try:
                self.telemetry.publish_home(self._home)
            except Exception:  # noqa: BLE001 - MAVSDK may be shutting down
                return
            self._stop.wait(0.2)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        super().close()


def mission(frame: int = 6) -> Mission:
    items = [MissionItem(16, frame, (0.0, 0.0, 0.0, None), HOME[0] + i * 1e-3, HOME[1], 100.0 + i) for i in range(4)]
    return Mission(items=items, home=HOME)


@pytest.fixture(scope="module")
def vehicle():
    v = HomeVehicle(HOME[2] + 3.0)  # within the default 10 m
    time.sleep(1.2)
    yield v
    v.close()


def test_home_within_tolerance_uploads_and_says_so(vehicle) -> None:
    result = upload(mission(), vehicle.url)
    assert result.verified
    assert any("home altitude: vehicle 491.0 m AMSL, planned 488.0 m" in n for n in result.notes)


def test_home_beyond_tolerance_is_refused_with_both_numbers(vehicle) -> None:
    with pytest.raises(PreflightRefused, match=r"491\.0 m AMSL.*488\.0 m \(\+3\.0 m"):
        upload(mission(), vehicle.url, home_tolerance_m=2.0)
    runner = CliRunner()
    with runner.isolated_filesystem():
        write_mission(mission(), "m.plan")
        r = runner.invoke(main, ["upload", "m.plan", "--connect", vehicle.url, "--home-tolerance", "2"])
        assert r.exit_code == 1 and "491.0 m AMSL" in r.output and "488.0 m" in r.output, r.output


def test_terrain_frame_without_terrain_reports_is_refused(vehicle) -> None:
    before = len(vehicle.incoming)
    with pytest.raises(PreflightRefused, match=r"sent no TERRAIN_REPORT.*item\(s\) 0, 1, 2, 3"):
        upload(mission(frame=10), vehicle.url)
    assert len(vehicle.incoming) == before  # nothing was sent
    result = upload(mission(frame=10), vehicle.url, allow_missing_terrain=True)
    assert result.verified and any("not asked" in n for n in result.notes)


def test_set_rtl_altitude_is_read_back(vehicle) -> None:
    result = upload(mission(), vehicle.url, rtl_altitude_m=563.0)
    assert any("RTL_ALTITUDE = 563" in n and "read back" in n for n in result.notes)
    assert vehicle.params.retrieve_param_float("RTL_ALTITUDE") == pytest.approx(563.0)


def test_vehicle_without_home_is_compared_with_nothing_and_said() -> None:
    v = MavsdkVehicle()
    try:
        time.sleep(1.2)
        result = upload(mission(), v.url)
        assert any("home altitude not compared" in n for n in result.notes)
    finally:
        v.close()
