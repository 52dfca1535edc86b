"""A real serial link: `upload --connect /dev/pts/N` through a pseudo-terminal pair whose other end is
bridged to MAVSDK's MissionRawServer (UDP on loopback). pymavlink opens the pty with pyserial, as it
opens /dev/ttyUSB0 or a telemetry radio."""

from __future__ import annotations

import os
import select
import socket
import threading
import time
import tty

import pytest
from click.testing import CliRunner
from mavlink_relay import MavsdkVehicle

from mission_planner.cli import main
from mission_planner.export import write_mission
from mission_planner.mission import Mission, MissionItem

pytestmark = pytest.mark.timeout(90)


class PtyBridge:
    """A pty pair: the slave is the "serial device"; bytes from the master go to `udp_port` on
    127.0.0.1 and the vehicle's replies come back into the master."""

    def __init__(self, udp_port: int) -> None:
        self.master, slave = os.openpty()
        tty.setraw(slave)
        self.device = os.ttyname(slave)
        self._slave = slave
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.vehicle = ("127.0.0.1", udp_port)
        self.bytes_up = self.bytes_down = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self.master, self.sock], [], [], 0.05)
            if self.master in ready:
                data = os.read(self.master, 4096)
                self.bytes_up += len(data)
                self.sock.sendto(data, self.vehicle)
            if self.sock in ready:
                data, _ = self.sock.recvfrom(65536)
                self.bytes_down += len(data)
                os.write(self.master, data)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        for fd in (self.master, self._slave):
            os.close(fd)
        self.sock.close()


def test_upload_and_download_over_a_serial_device(tmp_path) -> None:
    vehicle = MavsdkVehicle()
    bridge = PtyBridge(vehicle.port)
    try:
        time.sleep(1.2)
        items = [MissionItem(16, 6, (0.0, 0.0, 0.0, None), 47.3977 + i * 1e-3, 8.5456, 100.0 + i) for i in range(8)]
        plan = write_mission(Mission(items=items), tmp_path / "m.plan")
        runner = CliRunner()
        r = runner.invoke(main, ["upload", str(plan), "--connect", bridge.device, "--baud", "57600"])
        assert r.exit_code == 0, r.output
        assert "8 mission items" in r.output and "verified" in r.output
        assert vehicle.incoming and len(vehicle.incoming[-1][1]) == 8
        r = runner.invoke(main, ["download", "--connect", bridge.device, "-o", str(tmp_path / "back.plan")])
        assert r.exit_code == 0, r.output
        assert bridge.bytes_up > 1000 and bridge.bytes_down > 1000
    finally:
        bridge.close()
        vehicle.close()


def test_missing_serial_device_is_a_clear_error(tmp_path) -> None:
    plan = write_mission(Mission(items=[MissionItem(16, 6, (0.0, 0.0, 0.0, None), 47.3977, 8.5456, 100.0)]),
                         tmp_path / "m.plan")
    r = CliRunner().invoke(main, ["upload", str(plan), "--connect", "/dev/ttyUSB97"])
    assert r.exit_code == 2 and "/dev/ttyUSB97" in r.output and "Traceback" not in r.output, r.output
