"""The mission model every exporter, reader, uploader and validator shares.

A `Mission` is what a ground station holds: a planned home and three lists of MAVLink items
(mission, geofence, rally), each item in the MAVLink MISSION_ITEM layout (command, frame,
param1..4, x = latitude deg, y = longitude deg, z = altitude m in the item's frame).
Latitude/longitude are kept as float degrees; the MAVLink INT encoding (degE7) happens on the wire.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

# MAV_CMD numbers used by name throughout the project.
NAV_WAYPOINT = 16
NAV_LOITER_UNLIM = 17
NAV_LOITER_TURNS = 18
NAV_LOITER_TIME = 19
NAV_RETURN_TO_LAUNCH = 20
NAV_LAND = 21
NAV_TAKEOFF = 22
NAV_LOITER_TO_ALT = 31
DO_JUMP = 177
DO_CHANGE_SPEED = 178
DO_LAND_START = 189
NAV_RALLY_POINT = 5100

# Commands whose x/y/z are a position (lat, lon, alt).
NAV_POSITION_COMMANDS = frozenset(
    {NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TURNS, NAV_LOITER_TIME, NAV_LAND, NAV_TAKEOFF,
     NAV_LOITER_TO_ALT, 82, 84, 85, 5001, 5002, 5003, 5004, 5100}
)

# MAV_FRAME numbers.
FRAME_GLOBAL = 0  # AMSL
FRAME_MISSION = 2  # no position (DO_ commands)
FRAME_GLOBAL_RELATIVE_ALT = 3  # relative to home
FRAME_GLOBAL_INT = 5
FRAME_GLOBAL_RELATIVE_ALT_INT = 6
FRAME_GLOBAL_TERRAIN_ALT = 10  # above terrain (AGL)
FRAME_GLOBAL_TERRAIN_ALT_INT = 11

# The INT frames mean the same as their float twins; normalise to the float numbers.
FRAME_FROM_INT = {FRAME_GLOBAL_INT: FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT_INT: FRAME_GLOBAL_RELATIVE_ALT,
                  FRAME_GLOBAL_TERRAIN_ALT_INT: FRAME_GLOBAL_TERRAIN_ALT}

# MAV_MISSION_TYPE
MISSION_TYPE_MISSION = 0
MISSION_TYPE_FENCE = 1
MISSION_TYPE_RALLY = 2

# QGC firmwareType (MAV_AUTOPILOT) and vehicleType (MAV_TYPE)
AUTOPILOT_ARDUPILOT = 3
AUTOPILOT_PX4 = 12
MAV_TYPE_FIXED_WING = 1

FIRMWARES = {"ardupilot": AUTOPILOT_ARDUPILOT, "px4": AUTOPILOT_PX4}


@dataclass
class MissionItem:
    """One MAVLink mission item. `params` is param1..param4 (None = NaN/unset); x, y, z the position."""

    command: int
    frame: int = FRAME_GLOBAL
    params: tuple[float | None, float | None, float | None, float | None] = (0.0, 0.0, 0.0, 0.0)
    x: float = 0.0  # latitude, degrees (or a raw x for non-position commands)
    y: float = 0.0  # longitude, degrees
    z: float = 0.0  # altitude, metres in `frame`
    autocontinue: bool = True
    # What a reader saw that the MAVLink item does not carry (QGC's AltitudeMode, Altitude,
    # AMSLAltAboveTerrain, doJumpId...) so that a re-export keeps it.
    extra: dict[str, Any] = field(default_factory=dict, compare=False)

    @property
    def is_position(self) -> bool:
        """True when x/y/z are a geographic position."""
        return self.command in NAV_POSITION_COMMANDS and self.frame != FRAME_MISSION

    def params7(self) -> list[float | None]:
        """The seven MAVLink parameters in order (param1..4, x, y, z)."""
        return [*self.params, self.x, self.y, self.z]

    def normalised(self) -> MissionItem:
        """The same item with INT frames mapped to their float twins (what a download compares)."""
        return MissionItem(self.command, FRAME_FROM_INT.get(self.frame, self.frame), self.params,
                           self.x, self.y, self.z, self.autocontinue, dict(self.extra))


@dataclass
class Mission:
    """A ground-station mission: planned home (lat, lon, alt AMSL) and the three item lists."""

    items: list[MissionItem] = field(default_factory=list)
    home: tuple[float, float, float] | None = None
    firmware: str | None = None  # "ardupilot", "px4" or None (generic)
    vehicle_type: int = MAV_TYPE_FIXED_WING
    cruise_speed_ms: float | None = None
    hover_speed_ms: float | None = None
    fence: list[MissionItem] = field(default_factory=list)
    rally: list[MissionItem] = field(default_factory=list)
    # Raw QGC JSON objects this project does not model (ComplexItems, fence polygons), kept for a
    # pass-through re-export; each entry is (index in the QGC items list, object).
    passthrough: list[tuple[int, dict[str, Any]]] = field(default_factory=list)

    def of_type(self, mission_type: int) -> list[MissionItem]:
        """Items of a MAV_MISSION_TYPE (0 mission, 1 fence, 2 rally)."""
        return {MISSION_TYPE_MISSION: self.items, MISSION_TYPE_FENCE: self.fence,
                MISSION_TYPE_RALLY: self.rally}[mission_type]


def float_or_nan(value: float | None) -> float:
    """MAVLink float for a parameter (None → NaN)."""
    return math.nan if value is None else float(value)


def position_problem(item: MissionItem, altitude: bool = False, qgc_altitude: bool = False) -> str | None:
    """What makes position item `item` unwritable, or None: a latitude or longitude that is not a real number
    or lies outside ±90 / ±180 degrees (0, 0 on a takeoff or land is "here" and fine), or, with `altitude`,
    an altitude that is not a real number (null / NaN: unknown). With `qgc_altitude` (a .plan), QGC's own
    "Altitude" stands in for a null z (AltitudeMode 3: QGC computes the AMSL altitude from its terrain)."""
    if not item.is_position:
        return None
    try:
        lat, lon, z = float(item.x), float(item.y), float(item.z)
    except (TypeError, ValueError):
        return f"position {item.x}, {item.y}, {item.z} is not numbers"
    if not (math.isfinite(lat) and math.isfinite(lon)):
        here = " (0, 0 means \"here\" on a takeoff or land)" if item.command in (NAV_TAKEOFF, NAV_LAND) else ""
        return f"latitude/longitude {lat}, {lon} are not real numbers{here}"
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        return f"latitude/longitude {lat}, {lon} out of range (±90, ±180 degrees)"
    if altitude and math.isnan(z):  # (±inf: refused by each writer as not a JSON / WPL number)
        qgc = item.extra.get("Altitude")
        if not (qgc_altitude and isinstance(qgc, (int, float)) and not isinstance(qgc, bool) and math.isfinite(qgc)):
            return f"altitude {item.z} is not a real number (unknown)"
    return None


def check_positions(mission: Mission, where: str, altitude: bool = False, qgc_altitude: bool = False) -> None:
    """MissionFileError naming `where` and the first item (mission, fence or rally) whose position
    `position_problem` refuses; the planned home too (a real latitude/longitude within range; a real
    altitude with `altitude`)."""
    from mission_planner.errors import MissionFileError

    where = f"{where}: " if where else ""
    if mission.home is not None:
        try:
            h = [float(v) for v in mission.home]
        except (TypeError, ValueError):
            h = [math.nan] * 3
        if not (all(math.isfinite(v) for v in h[:2]) and -90 <= h[0] <= 90 and -180 <= h[1] <= 180) or (
                altitude and not math.isfinite(h[2])):
            raise MissionFileError(f"{where}planned home {tuple(mission.home)} is not a position")
    for label, items in (("mission item", mission.items), ("fence item", mission.fence),
                         ("rally point", mission.rally)):
        for k, item in enumerate(items):
            problem = position_problem(item, altitude, qgc_altitude)
            if problem:
                raise MissionFileError(f"{where}{label} {k} (command {item.command}): {problem}")


def position_items(mission: Mission) -> list[tuple[int, MissionItem]]:
    """(index, item) of the mission items that are positions (takeoff, waypoints, loiters, land)."""
    return [(i, it) for i, it in enumerate(mission.items) if it.is_position]


def positions_amsl(mission: Mission, ground_at=None) -> list[tuple[int, float, float, float]]:
    """(item index, lat, lon, alt AMSL) of every position item, frames converted to AMSL.

    Frame 0/5 is AMSL; 3/6 is relative to the mission's home altitude; 10/11 is above the terrain,
    which needs `ground_at(lat, lon) -> ground AMSL`. A takeoff or land with lat/lon 0/0 means "here":
    it is placed at home. Raises ValueError when a frame cannot be converted.
    """
    out = []
    home = mission.home
    for i, it in position_items(mission):
        lat, lon = it.x, it.y
        if lat == 0.0 and lon == 0.0 and home is not None:
            lat, lon = home[0], home[1]
        frame = FRAME_FROM_INT.get(it.frame, it.frame)
        if frame == FRAME_GLOBAL:
            alt = it.z
        elif frame == FRAME_GLOBAL_RELATIVE_ALT:
            if home is None:
                raise ValueError(f"item {i}: altitude relative to home, but the mission has no home")
            alt = home[2] + it.z
        elif frame == FRAME_GLOBAL_TERRAIN_ALT:
            if ground_at is None:
                raise ValueError(f"item {i}: altitude above terrain needs a DEM")
            alt = float(ground_at(lat, lon)) + it.z
        else:
            raise ValueError(f"item {i}: frame {it.frame} is not a geographic altitude frame")
        out.append((i, float(lat), float(lon), float(alt)))
    return out
