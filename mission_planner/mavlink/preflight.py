"""What the vehicle must agree with before a mission is sent: its home altitude, its terrain data,
and (on request) its RTL altitude.

- **Home altitude.** A mission's relative-frame altitudes, its takeoff and its RTL are flown above
  the home the *vehicle* has; the plan's clearances were proven above the planned home (the DEM at
  the start). HOME_POSITION (requested with MAV_CMD_REQUEST_MESSAGE, and MAV_CMD_GET_HOME_POSITION
  for older firmware) is compared with the plan's home; a difference over the tolerance refuses the
  upload with both numbers.
- **Terrain data.** ArduPlane flies a terrain-frame waypoint as a height above *home* where it has
  no terrain data there. A TERRAIN_CHECK at every terrain-frame item asks it; ArduPilot answers with
  TERRAIN_REPORT, whose `spacing` is non-zero only where it has the data (`AP_Terrain::
  send_terrain_report`: "non-zero spacing indicates we have data"). Items without data (or a
  vehicle that sends no TERRAIN_REPORT at all) refuse the upload unless the user allows it.
- **RTL altitude.** `set_rtl_altitude` sets ArduPlane's RTL_ALTITUDE (metres; ALT_HOLD_RTL in cm on
  firmware before 4.5) or PX4's RTL_RETURN_ALT with PARAM_SET and reads it back.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from mission_planner.errors import PreflightRefused
from mission_planner.mavlink.mav2 import mavutil
from mission_planner.mission import FRAME_FROM_INT, FRAME_GLOBAL_TERRAIN_ALT, Mission

MAV = mavutil.mavlink
HOME_POSITION_ID = 242
DEFAULT_HOME_TOLERANCE_M = 10.0  # a quarter of the default 40 m min_clearance_m


@dataclass
class HomeReport:
    vehicle_alt_m: float | None
    planned_alt_m: float | None

    @property
    def difference_m(self) -> float | None:
        if self.vehicle_alt_m is None or self.planned_alt_m is None:
            return None
        return self.vehicle_alt_m - self.planned_alt_m


def _wait(link, kind: str, deadline: float, accept=lambda msg: True):
    while time.monotonic() < deadline:
        msg = link.recv(min(0.2, max(0.0, deadline - time.monotonic())))
        if msg is not None and msg.get_type() == kind and accept(msg):
            return msg
    return None


def vehicle_home(link, timeout_s: float = 1.5) -> float | None:
    """The altitude AMSL (m) of the vehicle's HOME_POSITION, or None if it reports none in time (or
    refuses the request, as a vehicle without a home yet does)."""
    deadline = time.monotonic() + timeout_s
    next_ask = 0.0
    while time.monotonic() < deadline:
        if time.monotonic() >= next_ask:
            link.conn.mav.command_long_send(link.target_system, link.target_component,
                                            MAV.MAV_CMD_REQUEST_MESSAGE, 0, HOME_POSITION_ID, 0, 0, 0, 0, 0, 0)
            link.conn.mav.command_long_send(link.target_system, link.target_component,
                                            MAV.MAV_CMD_GET_HOME_POSITION, 0, 0, 0, 0, 0, 0, 0, 0)
            next_ask = time.monotonic() + 0.5
        msg = link.recv(min(0.1, max(0.0, deadline - time.monotonic())))
        if msg is None:
            continue
        if msg.get_type() == "HOME_POSITION":
            return msg.altitude / 1000.0
        if msg.get_type() == "COMMAND_ACK" and msg.command == MAV.MAV_CMD_REQUEST_MESSAGE and \
                msg.result not in (MAV.MAV_RESULT_ACCEPTED, MAV.MAV_RESULT_IN_PROGRESS):
            return None
    return None


def check_home(link, mission: Mission, tolerance_m: float, timeout_s: float = 3.0) -> HomeReport:
    """Compare the vehicle's home altitude with the mission's planned home; PreflightRefused when
    they differ by more than `tolerance_m`."""
    planned = None if mission.home is None or not math.isfinite(float(mission.home[2])) else float(mission.home[2])
    report = HomeReport(vehicle_home(link, timeout_s) if planned is not None else None, planned)
    diff = report.difference_m
    if diff is not None and abs(diff) > tolerance_m:
        raise PreflightRefused(
            f"home altitude: the vehicle's home is at {report.vehicle_alt_m:.1f} m AMSL, the mission was planned "
            f"and proven for {planned:.1f} m ({diff:+.1f} m, more than --home-tolerance {tolerance_m:g} m): every "
            "relative altitude, the takeoff and the RTL would fly that much off; move home or re-plan")
    return report


def terrain_items(mission: Mission) -> list[tuple[int, float, float]]:
    """(item index, lat, lon) of the mission's terrain-frame items that carry a position."""
    out = []
    for k, item in enumerate(mission.items):
        if FRAME_FROM_INT.get(item.frame, item.frame) == FRAME_GLOBAL_TERRAIN_ALT and item.is_position \
                and math.isfinite(item.x) and math.isfinite(item.y) and not (item.x == 0 and item.y == 0):
            out.append((k, float(item.x), float(item.y)))
    return out


def check_terrain(link, mission: Mission, timeout_s: float = 5.0) -> list[str]:
    """TERRAIN_CHECK at every terrain-frame item until each TERRAIN_REPORT shows data (spacing ≠ 0);
    PreflightRefused naming the items without data when `timeout_s` runs out. Returns notes."""
    wanted = terrain_items(mission)
    if not wanted:
        return []
    have: dict[int, bool] = {}
    heard = False
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and len(have) < len(wanted):
        for k, lat, lon in wanted:
            if k not in have:
                link.conn.mav.terrain_check_send(int(round(lat * 1e7)), int(round(lon * 1e7)))
        until = min(deadline, time.monotonic() + 1.0)
        while time.monotonic() < until:
            msg = _wait(link, "TERRAIN_REPORT", until)
            if msg is None:
                break
            heard = True
            for k, lat, lon in wanted:
                if msg.spacing and abs(msg.lat - round(lat * 1e7)) <= 1 and abs(msg.lon - round(lon * 1e7)) <= 1:
                    have[k] = True
    missing = [k for k, _, _ in wanted if k not in have]
    if missing:
        why = "reported no terrain data there (TERRAIN_REPORT spacing 0)" if heard else \
            "sent no TERRAIN_REPORT at all (no terrain support, or no data)"
        raise PreflightRefused(
            f"terrain frame: the vehicle {why} for item(s) {', '.join(str(k) for k in missing)}: ArduPlane would fly "
            "them as heights above home; load terrain on the vehicle (a GCS that serves TERRAIN_DATA), use "
            "--allow-missing-terrain to upload anyway, or plan with --altitude-frame amsl")
    return [f"terrain frame: the vehicle has terrain data at all {len(wanted)} terrain-frame item(s)"]


RTL_PARAMS = {"ardupilot": (("RTL_ALTITUDE", 1.0), ("ALT_HOLD_RTL", 100.0)), "px4": (("RTL_RETURN_ALT", 1.0),)}


def _param(link, name: str, value: float | None, timeout_s: float) -> float | None:
    """PARAM_SET (value given) or PARAM_REQUEST_READ, and the PARAM_VALUE echoed for `name`."""
    for _ in range(3):
        if value is None:
            link.conn.mav.param_request_read_send(link.target_system, link.target_component, name.encode(), -1)
        else:
            link.conn.mav.param_set_send(link.target_system, link.target_component, name.encode(), float(value),
                                         MAV.MAV_PARAM_TYPE_REAL32)
        msg = _wait(link, "PARAM_VALUE", time.monotonic() + timeout_s / 3,
                    lambda m: m.param_id.rstrip("\x00") == name)
        if msg is not None:
            return float(msg.param_value)
    return None


def set_rtl_altitude(link, altitude_m: float, timeout_s: float = 6.0) -> str:
    """Set the vehicle's RTL altitude above home and read it back; PreflightRefused if it does not
    hold the value afterwards. Returns what was set."""
    firmware = link.firmware_name
    names = RTL_PARAMS.get(firmware) or RTL_PARAMS["ardupilot"] + RTL_PARAMS["px4"]  # unknown: ask for each
    for name, scale in names:
        if _param(link, name, None, timeout_s / 2) is None:
            continue  # not this firmware version's parameter
        _param(link, name, altitude_m * scale, timeout_s / 2)
        back = _param(link, name, None, timeout_s / 2)
        if back is None or abs(back / scale - altitude_m) > 0.01 * max(1.0, altitude_m):
            raise PreflightRefused(f"RTL altitude: set {name} = {altitude_m * scale:g}, the vehicle reads back "
                                   f"{back!r}")
        return f"RTL altitude: {name} = {back:g} ({altitude_m:g} m above home), read back"
    raise PreflightRefused(f"RTL altitude: the vehicle ({firmware}) has none of {', '.join(n for n, _ in names)}")
