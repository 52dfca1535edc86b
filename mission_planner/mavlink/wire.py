"""Mission items as they travel (MISSION_ITEM_INT), how autopilots return them, and how to compare.

Comparison is done on the wire encoding (float32 params, degE7 integers) so that "equal" means the
vehicle holds exactly the bytes that were sent, after ArduPilot's documented rewrites and nothing else.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, replace
from typing import Any

from mission_planner.mission import (
    FRAME_FROM_INT,
    FRAME_GLOBAL,
    FRAME_GLOBAL_INT,
    FRAME_GLOBAL_RELATIVE_ALT,
    FRAME_GLOBAL_RELATIVE_ALT_INT,
    FRAME_GLOBAL_TERRAIN_ALT,
    FRAME_GLOBAL_TERRAIN_ALT_INT,
    MISSION_TYPE_FENCE,
    MISSION_TYPE_MISSION,
    MISSION_TYPE_RALLY,
    NAV_LAND,
    NAV_RETURN_TO_LAUNCH,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    MissionItem,
    float_or_nan,
)

# Frames whose x/y are latitude/longitude (sent as degE7 in MISSION_ITEM_INT).
GLOBAL_FRAMES = frozenset({FRAME_GLOBAL, FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_RELATIVE_ALT_INT,
                           FRAME_GLOBAL_TERRAIN_ALT, FRAME_GLOBAL_TERRAIN_ALT_INT})

MISSION_RESULT_NAMES = {
    0: "MAV_MISSION_ACCEPTED", 1: "MAV_MISSION_ERROR", 2: "MAV_MISSION_UNSUPPORTED_FRAME",
    3: "MAV_MISSION_UNSUPPORTED", 4: "MAV_MISSION_NO_SPACE", 5: "MAV_MISSION_INVALID",
    6: "MAV_MISSION_INVALID_PARAM1", 7: "MAV_MISSION_INVALID_PARAM2", 8: "MAV_MISSION_INVALID_PARAM3",
    9: "MAV_MISSION_INVALID_PARAM4", 10: "MAV_MISSION_INVALID_PARAM5_X", 11: "MAV_MISSION_INVALID_PARAM6_Y",
    12: "MAV_MISSION_INVALID_PARAM7", 13: "MAV_MISSION_INVALID_SEQUENCE", 14: "MAV_MISSION_DENIED",
    15: "MAV_MISSION_OPERATION_CANCELLED",
}
MISSION_TYPE_NAMES = {0: "mission", 1: "geofence", 2: "rally"}


def result_name(code: int) -> str:
    """MAV_MISSION_RESULT name of an ACK code."""
    return MISSION_RESULT_NAMES.get(code, f"MAV_MISSION_RESULT {code}")


def _f32(value: float | None) -> float:
    """A parameter as float32 on the wire (None → NaN)."""
    return struct.unpack("<f", struct.pack("<f", float_or_nan(value)))[0]


@dataclass(frozen=True)
class WireItem:
    """One MISSION_ITEM_INT's content (seq excluded): what is sent and what comes back."""

    frame: int
    command: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float

    def fields(self) -> dict[str, Any]:
        """Field name → value, in MISSION_ITEM_INT order."""
        return {name: getattr(self, name) for name in self.__dataclass_fields__}


def _int_field(value, scale: float) -> int:
    """x / y of MISSION_ITEM_INT (int32): a command without a position (QGroundControl writes null, read as
    NaN: DO_ and camera commands, a survey's SET_CAMERA_MODE) sends 0, which is also what ArduPilot's
    AP_Mission stores for it."""
    if value is None or not math.isfinite(value):
        return 0
    return int(round(value * scale))


def encode_item(item: MissionItem) -> WireItem:
    """A MissionItem as MISSION_ITEM_INT fields (lat/lon → degE7 for global frames)."""
    scale = 1e7 if item.frame in GLOBAL_FRAMES else 1.0
    x, y = _int_field(item.x, scale), _int_field(item.y, scale)
    p = item.params
    return WireItem(item.frame, item.command, int(bool(item.autocontinue)), _f32(p[0]), _f32(p[1]), _f32(p[2]),
                    _f32(p[3]), x, y, _f32(item.z))


def decode_message(msg: Any) -> WireItem:
    """A received MISSION_ITEM_INT (or legacy float MISSION_ITEM) as a WireItem."""
    if msg.get_type() == "MISSION_ITEM":
        scale = 1e7 if msg.frame in GLOBAL_FRAMES else 1.0
        x, y = int(round(msg.x * scale)), int(round(msg.y * scale))
    else:
        x, y = int(msg.x), int(msg.y)
    return WireItem(msg.frame, msg.command, int(msg.autocontinue), _f32(msg.param1), _f32(msg.param2),
                    _f32(msg.param3), _f32(msg.param4), x, y, _f32(msg.z))


def wire_to_item(wire: WireItem) -> MissionItem:
    """A WireItem back into the shared model (NaN params → None, degE7 → degrees)."""
    params = tuple(None if math.isnan(v) else float(v) for v in (wire.param1, wire.param2, wire.param3, wire.param4))
    if wire.frame in GLOBAL_FRAMES:
        x, y = wire.x / 1e7, wire.y / 1e7
    else:
        x, y = float(wire.x), float(wire.y)
    return MissionItem(wire.command, wire.frame, params, x, y, float(wire.z), bool(wire.autocontinue))  # type: ignore[arg-type]


def home_item(home: tuple[float, float, float] | None) -> MissionItem:
    """ArduPilot's item 0: the planned home as a NAV_WAYPOINT in AMSL (the vehicle overwrites it)."""
    lat, lon, alt = home if home is not None else (0.0, 0.0, 0.0)
    return MissionItem(NAV_WAYPOINT, FRAME_GLOBAL_INT, (0.0, 0.0, 0.0, 0.0), lat, lon, alt, True)


def ardupilot_returned(wire: WireItem) -> WireItem:
    """What ArduPilot sends back for an item it stored: INT frames as their float numbers, RTL in frame 0,
    and a NAV_LAND's param4 as ±1: `AP_Mission::mavlink_int_to_mission_cmd` keeps only its sign (the
    deepstall yaw direction, `loiter_ccw = is_negative(param4)`, unchanged for NaN) and
    `mission_cmd_to_mavlink_int` writes `loiter_ccw ? -1 : 1` (seen in ArduPlane SITL: 0 came back 1)."""
    frame = FRAME_FROM_INT.get(wire.frame, wire.frame)
    if wire.command == NAV_RETURN_TO_LAUNCH or wire.command not in _AP_STORED_IN_LOCATION:
        # `mission_cmd_to_mavlink_int` starts from a zeroed packet and sets a frame only for the commands
        # `stored_in_location` lists: every other one (RTL, DO_ and camera commands) comes back in frame 0
        # (seen in ArduPlane SITL: a DO_DIGICAM_CONTROL sent in frame 2 came back 0).
        frame = FRAME_GLOBAL
    out = replace(wire, frame=frame)
    if wire.command == NAV_WAYPOINT:
        # ArduPlane keeps a waypoint's acceptance radius (param2) and pass-by distance (param3) as one byte each
        # of cmd.p1 (`mavlink_int_to_mission_cmd`: uint16 from the float, truncated, MIN(0xFF, ...)) and no
        # delay (param1): 49.4 m comes back 49 (seen on ArduPlane SITL, a false verify failure)
        out = replace(out, param1=0.0, param2=_ap_byte(wire.param2), param3=_ap_byte(wire.param3))
    if wire.command == NAV_LAND:
        out = replace(out, param4=-1.0 if (not math.isnan(wire.param4) and wire.param4 < 0) else 1.0)
    return out


def _ap_byte(value: float) -> float:
    """A float parameter as ArduPlane's one-byte field keeps it: truncated to a whole number, at most 255."""
    if not math.isfinite(value) or value < 0:
        return value
    return float(min(255, math.trunc(value)))


FRAME_TO_INT = {v: k for k, v in FRAME_FROM_INT.items()}


def px4_returned(wire: WireItem) -> WireItem:
    """What PX4 1.16 sends back in MISSION_ITEM_INT: positions in the INT frames (0→5, 3→6, 10→11),
    which mean the same (seen in SITL: frame 3 items came back as 6); a NAV_TAKEOFF with its yaw only
    (`mavlink_mission.cpp`: `parse_mavlink_mission_item` keeps param4 of MAV_CMD_NAV_TAKEOFF,
    `format_mavlink_mission_item` writes nothing else), so a QGroundControl plan's takeoff pitch comes back 0."""
    out = replace(wire, frame=FRAME_TO_INT.get(wire.frame, wire.frame))
    if wire.command == NAV_TAKEOFF:
        out = replace(out, param1=0.0, param2=0.0, param3=0.0)
    return out


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def compare_items(sent: list[WireItem], received: list[WireItem], ardupilot: bool = False,
                  mission_type: int = MISSION_TYPE_MISSION, px4: bool = False) -> list[str]:
    """Differences between what was sent and what came back, one line each (empty = identical).

    With `ardupilot`, exactly ArduPilot's rewrites are allowed: INT frames returned as float frames
    (6→3, 5→0, 11→10), RTL returned with frame 0, mission item 0 replaced by the vehicle's home,
    fence/rally points returned with autocontinue 0, and what its storage does (`_ardupilot_stored`:
    altitudes in whole centimetres, a NaN param it does not store returned as 0). With `px4`, exactly
    PX4's: position frames returned as their INT twins (0→5, 3→6), fence points with autocontinue 0.
    """
    problems: list[str] = []
    if len(sent) != len(received):
        problems.append(f"vehicle holds {len(received)} items, {len(sent)} were sent")
    for seq, (a, b) in enumerate(zip(sent, received, strict=False)):
        if ardupilot and mission_type == MISSION_TYPE_MISSION and seq == 0:
            continue  # the vehicle's own home
        expected = ardupilot_returned(a) if ardupilot else px4_returned(a) if px4 else a
        if ardupilot and mission_type != MISSION_TYPE_MISSION:
            # ArduPilot stores no autocontinue for fence/rally points and returns 0 (seen on ArduPlane 4.8 SITL)
            expected = replace(expected, autocontinue=0)
        if px4 and mission_type == MISSION_TYPE_FENCE:
            # PX4 keeps a fence point as mission_fence_point_s (command, frame, position, vertex count or radius),
            # which has no autocontinue: it comes back 0 (MavlinkMissionManager::send_mission_item fills a
            # zeroed mission_item_s from it; seen on PX4 SITL). Its rally points keep it (stored whole).
            expected = replace(expected, autocontinue=0)
        if ardupilot and mission_type == MISSION_TYPE_RALLY:
            expected = replace(expected, z=ardupilot_rally_z(expected.z))
        for name, want in expected.fields().items():
            got = getattr(b, name)
            if ardupilot and _ardupilot_stored(name, want, got):
                continue
            if not _same(want, got):
                problems.append(f"item {seq}: {name} is {got!r}, sent {getattr(a, name)!r}")
    return problems


ARDUPILOT_ALT_QUANTUM_M = 0.01


def ardupilot_rally_z(z: float) -> float:
    """The altitude ArduPilot stores for a rally point sent at `z`: whole metres, truncated. RallyLocation::alt
    is an int16 set from the float z (MissionItemProtocol_Rally::convert_MISSION_ITEM_INT_to_RallyLocation) and
    sent back as float(alt) (get_item_as_mission_item); 60.11 m comes back as 60.0 (seen on ArduPlane SITL)."""
    return float(math.trunc(z)) if math.isfinite(z) else z


def _ardupilot_stored(name: str, sent: Any, got: Any) -> bool:
    """True where `got` is what ArduPilot's storage makes of `sent`: AP_Mission keeps a location's
    altitude as whole centimetres (`Location::alt`, int32 cm) and sends back `alt * 0.01f`
    (`AP_Mission::mission_cmd_to_mavlink_int`), one float step or a centimetre from what was sent; a
    param it does not store (a plane's yaw, param4), or the altitude of a command without a location,
    comes back as 0 for the NaN that was sent."""
    if name == "z" and isinstance(sent, float) and isinstance(got, float) and math.isfinite(sent):
        return abs(sent - got) <= ARDUPILOT_ALT_QUANTUM_M + 1e-4
    if (name.startswith("param") or name == "z") and isinstance(sent, float) and math.isnan(sent):
        return got == 0.0  # (a NaN altitude only ever reaches here for a command without a location)
    return False


def raw_payload(msg: Any, length: int) -> bytes:
    """A message's payload bytes as sent, zero-extended to `length` (MAVLink 2 trims trailing zeros).

    pymavlink 2.4.50 does not know the `opaque_id` extensions, so they are read from here.
    """
    buf = bytes(msg.get_msgbuf())
    if buf[:1] == b"\xfd":
        payload = buf[10:10 + buf[1]]
    else:
        payload = buf[6:6 + buf[1]]
    return payload[:length].ljust(length, b"\0")


def opaque_id(msg: Any) -> int:
    """The opaque_id extension of MISSION_ACK or MISSION_COUNT (0 if absent)."""
    kind = msg.get_type()
    if kind == "MISSION_ACK":
        return struct.unpack_from("<I", raw_payload(msg, 8), 4)[0]
    if kind == "MISSION_COUNT":
        return struct.unpack_from("<I", raw_payload(msg, 9), 5)[0]
    return 0


# PX4 events (message 410, EVENT): id = 1 << 24 | FNV-1a(name) & 0xFFFFFF. Navigator's refusals of a
# mission or fence, by name, with the text PX4 gives them: every event of PX4 (UM-iRaL/PX4-Autopilot-2026
# 02e73e3b) `src/modules/navigator/MissionFeasibility/FeasibilityChecker.cpp` and
# `mission_feasibility_checker.cpp` (mission), `geofence.cpp` (fence), as its events metadata
# (build/.../events/all_events.json) lists them. Each makes the mission invalid (the check returns
# false); tests/test_mavlink_units.py compares this table with the PX4 source where one is installed.
PX4_MISSION_REFUSALS = {
    "feasibility_mis_in_air_landing_req": 'Mission rejected: Landing waypoint/pattern required',
    "navigator_geofence_invalid_against_cur_pos": "Geofence invalid, doesn't contain current vehicle position",
    "navigator_geofence_invalid_against_home": "Geofence invalid, doesn't contain Home position",
    "navigator_mis_add_land_or_rm_to": 'Mission rejected: Add Landing item or remove Takeoff',
    "navigator_mis_add_to_or_rm_land": 'Mission rejected: Add Takeoff item or remove Landing',
    "navigator_mis_approach_wp_below_land": 'Mission rejected: the approach waypoint must be above the landing point',
    "navigator_mis_correct_glide_slope":
        'Reduce the glide slope, lower the entrance altitude {1} meters, or increase the landing approach distance '
        '{2} meters',
    "navigator_mis_first_wp_far": 'First waypoint far away from Home: {1m} Correct mission loaded?',
    "navigator_mis_geofence_no_home": 'Geofence requires a valid home position',
    "navigator_mis_geofence_no_home2": 'Geofence requires a valid home position',
    "navigator_mis_geofence_violation": 'Geofence violation for waypoint {1}',
    "navigator_mis_glide_slope_too_steep":
        'Mission rejected: the landing glide slope is steeper than the vehicle setting of {1}.{2} degrees',
    "navigator_mis_invalid_land": 'Mission rejected: invalid land start',
    "navigator_mis_land_before_rtl": 'Mission rejected: land start item before RTL item is not possible',
    "navigator_mis_land_missing": 'Mission rejected: Landing waypoint/pattern required',
    "navigator_mis_land_wp_inside_orbit_radius": 'Mission rejected: the landing point must be outside the orbit radius',
    "navigator_mis_multiple_land": 'Mission rejected: more than one land start commands',
    "navigator_mis_no_home_rel_alt": 'Mission rejected: No home position, waypoint {1} uses relative altitude',
    "navigator_mis_no_pos_lock": 'Not yet ready for mission, no position lock',
    "navigator_mis_starts_w_landing": 'Mission rejected: starts with landing',
    "navigator_mis_starts_w_landing2": 'Mission rejected: starts with landing',
    "navigator_mis_takeoff_missing": 'Mission rejected: Takeoff waypoint required',
    "navigator_mis_takeoff_not_first": 'Mission rejected: takeoff is not the first waypoint item',
    "navigator_mis_takeoff_or_land_missing": 'Mission rejected: Takeoff or Landing item missing',
    "navigator_mis_takeoff_too_low": 'Mission rejected: takeoff altitude too low! Minimum: {1:.1m_v}',
    "navigator_mis_unsup_cmd": 'Mission rejected: item {1}: unsupported command: {2}',
    "navigator_mis_unsupported_landing_approach_wp":
        'Mission rejected: unsupported landing approach entrance waypoint type. Only ORBIT_TO_ALT or WAYPOINT allowed',
    "navigator_mis_vtol_items": 'Mission rejected: Mission contains VTOL items but vehicle is not a VTOL',
    "navigator_mis_wp_gate_too_close": 'Distance between waypoint and gate too close: {1:.3m} (minimum: {2:.3m})',
}


def px4_event_id(name: str) -> int:
    """PX4's events::ID(name) for the autopilot component."""
    h = 0x811C9DC5
    for byte in name.encode():
        h = ((h ^ byte) * 0x01000193) & 0xFFFFFFFF
    return (1 << 24) | (h & 0xFFFFFF)


PX4_REFUSAL_BY_ID = {px4_event_id(name): (name, text) for name, text in PX4_MISSION_REFUSALS.items()}
EVENT_LOG_LEVELS = ("emergency", "alert", "critical", "error", "warning", "notice", "info", "debug")


@dataclass(frozen=True)
class Px4Event:
    """A decoded EVENT (410): id, sequence and the external log level."""

    event_id: int
    sequence: int
    level: int

    @property
    def level_name(self) -> str:
        """The log level's name."""
        return EVENT_LOG_LEVELS[self.level] if self.level < len(EVENT_LOG_LEVELS) else f"level {self.level}"

    def describe(self) -> str:
        """A line naming the event, with PX4's text where this module knows it."""
        known = PX4_REFUSAL_BY_ID.get(self.event_id)
        if known:
            return f"PX4 event {known[0]} ({self.level_name}): {known[1]}"
        return f"PX4 event 0x{self.event_id:08x} ({self.level_name})"


def decode_event(msg: Any) -> Px4Event | None:
    """An EVENT message (id 410, unknown to pymavlink 2.4.50) decoded from its raw payload."""
    if msg.get_msgId() != 410:
        return None
    payload = raw_payload(msg, 53)
    event_id, _time_ms, sequence = struct.unpack_from("<IIH", payload, 0)
    return Px4Event(event_id, sequence, payload[12] & 0x0F)


# ArduPilot's AP_Mission::sanity_check_params: a NaN is refused in every param of every command except
# param4 of these (and params 3–4 of NAV_VTOL_LAND); AP_Mission::mavlink_int_to_mission_cmd refuses a NaN
# altitude (z) for the commands AP_Mission::stored_in_location lists (MAV_MISSION_INVALID_PARAM7).
_AP_NAN_PARAM4_OK = frozenset({16, 17, 21, 22, 84})  # NAV_WAYPOINT, LOITER_UNLIM, LAND, TAKEOFF, VTOL_TAKEOFF
_AP_VTOL_LAND = 85
_AP_STORED_IN_LOCATION = frozenset({16, 17, 18, 19, 21, 22, 30, 31, 82, 84, 85, 92, 94, 179, 188, 189, 191, 195, 201,
                                    5000, 5001, 5002, 5003, 5004, 5100})


def ardupilot_refusal(wire: WireItem) -> str | None:
    """Why ArduPilot would refuse this item (its MAV_MISSION_RESULT and the field), or None: the NaN
    rules of AP_Mission (see above), so that such a plan is refused before anything is sent."""
    allowed = {3} if wire.command in _AP_NAN_PARAM4_OK else {2, 3} if wire.command == _AP_VTOL_LAND else set()
    for k, value in enumerate((wire.param1, wire.param2, wire.param3, wire.param4)):
        if math.isinf(value) or (math.isnan(value) and k not in allowed):
            return f"param{k + 1} is {value} (MAV_MISSION_INVALID_PARAM{k + 1}, AP_Mission::sanity_check_params)"
    if wire.command in _AP_STORED_IN_LOCATION and not math.isfinite(wire.z):
        return f"the altitude (param7) is {wire.z} (MAV_MISSION_INVALID_PARAM7, AP_Mission::mavlink_int_to_mission_cmd)"
    return None


# What PX4 takes, by frame (MavlinkMissionManager::parse_mavlink_mission_item, mavlink_mission.cpp of
# UM-iRaL/PX4-Autopilot-2026 02e73e3b): a command in a global frame (0, 3 and their INT twins 5, 6) must be
# one of PX4_GLOBAL_COMMANDS, one in MAV_FRAME_MISSION (2) one of PX4_MISSION_FRAME_COMMANDS, else
# MAV_MISSION_UNSUPPORTED; any other frame (the terrain frames 10/11 included) is MAV_MISSION_UNSUPPORTED_FRAME.
# tests/test_mavlink_units.py compares these with the PX4 source where one is installed.
PX4_GLOBAL_FRAMES = frozenset({0, 3, 5, 6})
PX4_GLOBAL_COMMANDS = frozenset({16, 17, 19, 21, 22, 31, 80, 84, 85, 195, 201, 212, 400, 4501, 5000, 5001, 5002,
                                 5003, 5004, 5100})
PX4_MISSION_FRAME_COMMANDS = frozenset({20, 80, 93, 112, 114, 177, 178, 179, 187, 189, 196, 197, 200, 201, 203, 204,
                                        205, 206, 211, 212, 214, 260, 400, 530, 534, 2000, 2001, 2003, 2500, 2501,
                                        3000, 42600})


def px4_refusal(wire: WireItem) -> str | None:
    """Why PX4 would refuse this item mid-upload (its MAV_MISSION_RESULT), or None."""
    if wire.frame in PX4_GLOBAL_FRAMES:
        if wire.command not in PX4_GLOBAL_COMMANDS:
            return (f"PX4 takes no command {wire.command} with a position (frame {wire.frame}) "
                    "(MAV_MISSION_UNSUPPORTED, MavlinkMissionManager::parse_mavlink_mission_item)")
        return None
    if wire.frame == 2:
        if wire.command not in PX4_MISSION_FRAME_COMMANDS:
            return (f"PX4 takes no command {wire.command} without a position (frame 2) "
                    "(MAV_MISSION_UNSUPPORTED, MavlinkMissionManager::parse_mavlink_mission_item)")
        return None
    return (f"PX4 takes no frame {wire.frame} (MAV_MISSION_UNSUPPORTED_FRAME"
            + (": PX4 has no terrain-relative waypoints" if wire.frame in (10, 11) else "") + ")")

