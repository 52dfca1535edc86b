"""Mission Planner / ArduPilot `QGC WPL 110` files (.waypoints, .txt).

One header line, then one tab-separated row per item: seq, current, frame, command, param1..4,
x (lat), y (lon), z (alt), autocontinue. In a mission file row 0 is the home position (frame 0,
AMSL), as ArduPilot, MAVProxy and Mission Planner write it; fence and rally lists (pymavlink's
fence/rally files) have no home row.
"""

from __future__ import annotations

import math

from mission_planner.errors import MissionFileError
from mission_planner.export.qgc_plan import describe_passthrough, is_item_passthrough
from mission_planner.mission import (
    FRAME_GLOBAL,
    FRAME_GLOBAL_INT,
    NAV_LAND,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    Mission,
    MissionItem,
)

HEADER = "QGC WPL 110"
# ArduPilot accepts NaN only in param4 (yaw) of these; a plane ignores that yaw, and ArduPilot's
# own mission files write it as 0.
NAN_PARAM4_COMMANDS = frozenset({NAV_WAYPOINT, NAV_TAKEOFF, NAV_LAND})
FENCE_COMMANDS = frozenset({5000, 5001, 5002, 5003, 5004})
RALLY_COMMANDS = frozenset({5100})


def _number(value: float | None, where: str) -> float:
    if value is None or not math.isfinite(value):
        raise MissionFileError(f"{where}: {value} cannot be written to a QGC WPL 110 file "
                               f"(ArduPilot refuses NaN/inf there)")
    return float(value)


def _row(seq: int, item: MissionItem, where: str) -> str:
    params = list(item.params)
    if item.command in NAN_PARAM4_COMMANDS and (params[3] is None or math.isnan(params[3])):
        params[3] = 0.0
    p = [_number(v, f"{where} param{k + 1}") for k, v in enumerate(params)]
    x = _number(item.x, f"{where} x (latitude)")
    y = _number(item.y, f"{where} y (longitude)")
    z = _number(item.z, f"{where} z (altitude)")
    # Mission Planner's precision: 8 decimals for lat/lon (≈1 mm), 6 for the rest.
    return (f"{seq}\t0\t{int(item.frame)}\t{int(item.command)}\t{p[0]:.6f}\t{p[1]:.6f}\t{p[2]:.6f}\t"
            f"{p[3]:.6f}\t{x:.8f}\t{y:.8f}\t{z:.6f}\t{1 if item.autocontinue else 0}")


def waypoints_text(mission: Mission) -> str:
    """The QGC WPL 110 text of a mission (home row 0), or of a fence-only or rally-only mission."""
    for entry in mission.passthrough:
        if is_item_passthrough(entry):
            raise MissionFileError(f"{describe_passthrough(entry)} cannot be written to a QGC WPL 110 file; "
                                   f"keep it as a .plan")
    lists = [(name, items) for name, items in (("mission", mission.items), ("fence", mission.fence),
                                              ("rally", mission.rally)) if items]
    if len(lists) > 1:
        name, items = lists[1]
        raise MissionFileError(f"{name} item 0 (command {items[0].command}): a QGC WPL 110 file holds one "
                               f"list; write the {name} list to a file of its own")
    lines = [HEADER]
    if not lists or lists[0][0] == "mission":
        lat, lon, alt = mission.home if mission.home is not None else (0.0, 0.0, 0.0)
        home = MissionItem(NAV_WAYPOINT, FRAME_GLOBAL, (0.0, 0.0, 0.0, 0.0), lat, lon, alt)
        lines.append(_row(0, home, "home"))
        for k, item in enumerate(mission.items):
            lines.append(_row(k + 1, item, f"mission item {k} (command {item.command})"))
    else:
        name, items = lists[0]
        for k, item in enumerate(items):
            lines.append(_row(k, item, f"{name} item {k} (command {item.command})"))
    return "\n".join(lines) + "\n"


def parse_waypoints(text: str, path: str = "<waypoints>") -> Mission:
    """Parse QGC WPL 110 text; raises MissionFileError naming the file and line at fault."""
    lines = text.splitlines()
    if not lines or lines[0].strip() != HEADER:
        first = lines[0].strip()[:40] if lines else ""
        raise MissionFileError(f"{path}: line 1: expected the header {HEADER!r}, found {first!r}")
    rows: list[tuple[int, int, MissionItem]] = []
    for number, raw in enumerate(lines[1:], start=2):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        fields = line.split()
        where = f"{path}: line {number}"
        if len(fields) != 12:
            raise MissionFileError(f"{where}: {len(fields)} fields, expected 12 "
                                   f"(seq current frame command p1 p2 p3 p4 x y z autocontinue)")
        try:
            seq, current, frame, command = (int(f) for f in fields[:4])
            autocontinue = int(fields[11])
        except ValueError:
            raise MissionFileError(f"{where}: seq, current, frame, command and autocontinue must be "
                                   f"integers: {fields[:4] + fields[11:]}") from None
        try:
            values = [float(f) for f in fields[4:11]]
        except ValueError:
            raise MissionFileError(f"{where}: param1..4, x, y, z must be numbers: {fields[4:11]}") from None
        if seq != len(rows):
            raise MissionFileError(f"{where}: seq {seq}, expected {len(rows)}")
        if current not in (0, 1) or autocontinue not in (0, 1):
            raise MissionFileError(f"{where}: current {current} and autocontinue {autocontinue} must be 0 or 1")
        if not 0 <= frame <= 255 or not 0 <= command <= 65535:
            raise MissionFileError(f"{where}: frame {frame} or command {command} out of range")
        if any(math.isinf(v) for v in values):
            raise MissionFileError(f"{where}: infinite value in {fields[4:11]}")
        p = [None if math.isnan(v) else v for v in values[:4]]
        item = MissionItem(command, frame, (p[0], p[1], p[2], p[3]), values[4], values[5], values[6],
                           bool(autocontinue))
        rows.append((number, seq, item))
    commands = {item.command for _, _, item in rows}
    if rows and commands <= FENCE_COMMANDS:
        return Mission(fence=[item for _, _, item in rows])
    if rows and commands <= RALLY_COMMANDS:
        return Mission(rally=[item for _, _, item in rows])
    home = None
    if rows and rows[0][2].command == NAV_WAYPOINT and rows[0][2].frame in (FRAME_GLOBAL, FRAME_GLOBAL_INT):
        first = rows.pop(0)[2]
        if not (-90 <= first.x <= 90 and -180 <= first.y <= 180 and math.isfinite(first.z)):
            raise MissionFileError(f"{path}: line 2: home {first.x}, {first.y}, {first.z} is not a position")
        home = (first.x, first.y, first.z)
    for number, _, item in rows:
        if item.command in FENCE_COMMANDS | RALLY_COMMANDS:
            raise MissionFileError(f"{path}: line {number}: fence/rally command {item.command} in a mission "
                                   f"file")
    return Mission(items=[item for _, _, item in rows], home=home,
                   firmware="ardupilot" if home is not None else None)

