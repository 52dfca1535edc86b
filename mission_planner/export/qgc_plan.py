"""QGroundControl `.plan` files (JSON), written the way QGroundControl writes them and read strictly.

Layout (QGC `PlanMasterController`): `fileType` "Plan", `version` 1, `groundStation`, `mission`
(version 2), `geoFence` (version 2: `polygons`, `circles`), `rallyPoints` (version 2: `points`).
QGC keeps the planned home in `mission.plannedHomePosition`, never in `items`. What this project does
not model (ComplexItems, unknown keys) is kept in `Mission.passthrough` and written back unchanged.
"""

from __future__ import annotations

import json
import math
from typing import Any

from mission_planner.errors import MissionFileError
from mission_planner.mission import (
    AUTOPILOT_ARDUPILOT,
    AUTOPILOT_PX4,
    DO_LAND_START,
    FRAME_GLOBAL,
    FRAME_GLOBAL_INT,
    FRAME_GLOBAL_RELATIVE_ALT,
    FRAME_GLOBAL_RELATIVE_ALT_INT,
    FRAME_GLOBAL_TERRAIN_ALT,
    FRAME_GLOBAL_TERRAIN_ALT_INT,
    MAV_TYPE_FIXED_WING,
    NAV_POSITION_COMMANDS,
    Mission,
    MissionItem,
)

PLAN_FILE_TYPE = "Plan"
PLAN_VERSION = 1
MISSION_VERSION = 2
GEOFENCE_VERSION = 2
RALLY_VERSION = 2
GROUND_STATION = "mission_planner"
# QGC's application defaults, written when the mission does not say.
QGC_DEFAULT_CRUISE_SPEED_MS = 15.0
QGC_DEFAULT_HOVER_SPEED_MS = 5.0

# QGroundControlQmlGlobal::AltMode as stored in `AltitudeMode` / `globalPlanAltitudeMode`.
ALT_MODE_MIXED = 0
ALT_MODE_RELATIVE = 1
ALT_MODE_ABSOLUTE = 2
ALT_MODE_CALC_ABOVE_TERRAIN = 3  # QGC computes the AMSL altitude from its terrain and sends frame 0
ALT_MODE_TERRAIN_FRAME = 4
ALT_MODE_OF_FRAME = {
    FRAME_GLOBAL: ALT_MODE_ABSOLUTE, FRAME_GLOBAL_INT: ALT_MODE_ABSOLUTE,
    FRAME_GLOBAL_RELATIVE_ALT: ALT_MODE_RELATIVE, FRAME_GLOBAL_RELATIVE_ALT_INT: ALT_MODE_RELATIVE,
    FRAME_GLOBAL_TERRAIN_ALT: ALT_MODE_TERRAIN_FRAME, FRAME_GLOBAL_TERRAIN_ALT_INT: ALT_MODE_TERRAIN_FRAME,
}
ALTITUDE_KEYS = ("AltitudeMode", "Altitude", "AMSLAltAboveTerrain")
# Commands QGC gives a coordinate (and so the three altitude keys) beyond the NAV position commands.
_COORDINATE_COMMANDS = NAV_POSITION_COMMANDS | {DO_LAND_START}

# MAV_CMD fence/rally commands and the QGC geoFence shapes they come from.
FENCE_POLYGON_INCLUSION = 5001
FENCE_POLYGON_EXCLUSION = 5002
FENCE_CIRCLE_INCLUSION = 5003
FENCE_CIRCLE_EXCLUSION = 5004
RALLY_POINT = 5100

FIRMWARE_TYPES = {AUTOPILOT_ARDUPILOT: "ardupilot", AUTOPILOT_PX4: "px4"}
MAV_AUTOPILOT_GENERIC = 0

# Keys this module reads into the model; any other key is kept as passthrough.
_TOP_KEYS = {"fileType", "version", "groundStation", "mission", "geoFence", "rallyPoints"}
_MISSION_KEYS = {"version", "items", "plannedHomePosition", "firmwareType", "vehicleType",
                 "cruiseSpeed", "hoverSpeed"}
_FENCE_KEYS = {"version", "circles", "polygons"}
_RALLY_KEYS = {"version", "points"}
_ITEM_KEYS = {"type", "command", "frame", "params", "autoContinue", "doJumpId", *ALTITUDE_KEYS}
SECTION_KEYS = {"plan": _TOP_KEYS, "mission": _MISSION_KEYS, "geoFence": _FENCE_KEYS,
                "rallyPoints": _RALLY_KEYS}


# ---------------------------------------------------------------------------------------------- helpers
def specifies_altitude(item: MissionItem) -> bool:
    """True where QGC writes `AltitudeMode`/`Altitude`/`AMSLAltAboveTerrain` for the item."""
    return item.command in _COORDINATE_COMMANDS and item.frame in ALT_MODE_OF_FRAME


def amsl_altitude(item: MissionItem, home: tuple[float, float, float] | None) -> float | None:
    """The item's altitude AMSL where the file says enough to know it, else None."""
    z = item.z
    if z is None or not math.isfinite(z):
        return None
    mode = ALT_MODE_OF_FRAME.get(item.frame)
    if mode == ALT_MODE_ABSOLUTE:
        return float(z)
    if mode == ALT_MODE_RELATIVE and home is not None and math.isfinite(home[2]):
        return float(z) + float(home[2])
    known = item.extra.get("AMSLAltAboveTerrain")
    if mode == ALT_MODE_TERRAIN_FRAME and _is_number(known) and math.isfinite(known):
        return float(known)
    return None


def fill_calculated_above_terrain(mission, ground_at, source: str) -> list[str]:
    """QGC's "calculated above terrain" items (AltitudeMode 3) whose AMSL altitude QGC never computed
    (param7 null: it had no terrain there) get it from a DEM, as QGC does from its own terrain
    (`SimpleMissionItem::_terrainAltChanged`: AMSL = terrain + Altitude, sent in frame 0):
    `ground_at(lat, lon)` → the DEM's height (NaN outside it). Changes `mission` in place; returns a note
    per item filled. An item the DEM does not cover is an error naming it."""
    notes = []
    for k, item in enumerate(mission.items):
        known = item.z is not None and math.isfinite(item.z)
        if item.extra.get("AltitudeMode") != ALT_MODE_CALC_ABOVE_TERRAIN or known:
            continue
        above = item.extra.get("Altitude")
        if not (_is_number(above) and math.isfinite(above)):
            raise MissionFileError(f"mission item {k}: 'calculated above terrain' without an Altitude to compute from")
        ground = float(ground_at(item.x, item.y))
        if not math.isfinite(ground):
            raise MissionFileError(f"mission item {k}: 'calculated above terrain' at {item.x:.6f}, {item.y:.6f}, "
                                   f"outside the DEM {source} (or on a void): its altitude cannot be computed")
        item.z = ground + float(above)
        item.frame = 0
        item.extra["AMSLAltAboveTerrain"] = item.z
        notes.append(f"mission item {k}: 'calculated above terrain' {float(above):g} m over the DEM's "
                     f"{ground:.1f} m → {item.z:.1f} m AMSL (frame 0), as QGroundControl computes it")
    return notes


def is_item_passthrough(entry: tuple[int, dict[str, Any]]) -> bool:
    """True for a passthrough entry that is a mission item (a ComplexItem), not a kept key."""
    return entry[0] >= 0


def describe_passthrough(entry: tuple[int, dict[str, Any]]) -> str:
    """A short name for a passthrough item in messages: `items[3] (ComplexItem 'survey')`."""
    index, obj = entry
    kind = obj.get("complexItemType", obj.get("type", "?")) if isinstance(obj, dict) else "?"
    return f"mission item {index} (ComplexItem {kind!r})"


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def json_number(value: float | None, where: str) -> int | float | None:
    """A JSON number as Qt writes it (integral doubles without `.0`); NaN/None → null; ±inf refused."""
    if value is None:
        return None
    value = float(value)
    if math.isnan(value):
        return None
    if math.isinf(value):
        raise MissionFileError(f"{where}: {value} cannot be written to a .plan file")
    if value.is_integer() and abs(value) < 2**53:
        return int(value)
    return value


def real_number(value: float | None, where: str) -> int | float:
    """Like `json_number`, but NaN/None are refused too (positions, radii, home)."""
    number = json_number(value, where)
    if number is None:
        raise MissionFileError(f"{where}: {value} is not a real number")
    return number


def latlon_json(lat: float, lon: float, where: str) -> list[int | float]:
    """[lat, lon] for a .plan geometry; refused unless real and within ±90/±180 degrees."""
    pair = [real_number(lat, where), real_number(lon, where)]
    if not (-90.0 <= pair[0] <= 90.0 and -180.0 <= pair[1] <= 180.0):
        raise MissionFileError(f"{where}: latitude/longitude {pair} out of range")
    return pair


# ---------------------------------------------------------------------------------------------- writing
def _frame_alt_mode(items: list[MissionItem]) -> int:
    modes = {ALT_MODE_OF_FRAME[i.frame] for i in items if specifies_altitude(i)}
    return modes.pop() if len(modes) == 1 else (ALT_MODE_RELATIVE if not modes else ALT_MODE_MIXED)


def _speed(value, default: float, where: str) -> int:
    v = json_number(value if value is not None else default, where)
    return int(round(v)) if v is not None else int(default)


def _item_to_json(item: MissionItem, jump_id: int, home, where: str) -> dict[str, Any]:
    obj: dict[str, Any] = {
        "autoContinue": bool(item.autocontinue),
        "command": int(item.command),
        "doJumpId": int(jump_id),
        "frame": int(item.frame),
        "params": [json_number(v, f"{where} params[{k}]") for k, v in enumerate(item.params7())],
        "type": "SimpleItem",
    }
    extra = item.extra
    if all(k in extra for k in ALTITUDE_KEYS) and _is_number(extra["Altitude"]):
        obj["AltitudeMode"] = extra["AltitudeMode"]
        for key in ("Altitude", "AMSLAltAboveTerrain"):
            value = extra[key]
            obj[key] = json_number(value, f"{where} {key}") if _is_number(value) else value
    elif all(k in extra for k in ALTITUDE_KEYS) and _is_number(item.z):
        # QGroundControl refuses a whole file with "Altitude": null ("Incorrect value type"): write
        # the item's own altitude (param7) where the file had none.
        obj["AltitudeMode"] = extra["AltitudeMode"]
        obj["Altitude"] = json_number(item.z, f"{where} Altitude")
        value = extra["AMSLAltAboveTerrain"]
        obj["AMSLAltAboveTerrain"] = json_number(value, f"{where} AMSLAltAboveTerrain") if _is_number(value) else None
    elif all(k in extra for k in ALTITUDE_KEYS):
        pass  # no altitude known at all: QGroundControl reads param7 instead of a null Altitude
    elif specifies_altitude(item):
        obj["AltitudeMode"] = ALT_MODE_OF_FRAME[item.frame]
        obj["Altitude"] = json_number(item.z, f"{where} Altitude")
        obj["AMSLAltAboveTerrain"] = json_number(amsl_altitude(item, home), f"{where} AMSLAltAboveTerrain")
    for key, value in extra.items():
        if key not in _ITEM_KEYS and not key.startswith("_"):
            obj[key] = value
    return obj


def _jump_ids(items: list[MissionItem]) -> list[int]:
    """The doJumpIds read from a file where they are all there and unique, else 1, 2, 3…"""
    ids = [i.extra.get("doJumpId") for i in items]
    if all(isinstance(j, int) and not isinstance(j, bool) for j in ids) and len(set(ids)) == len(ids):
        return ids  # type: ignore[return-value]
    return list(range(1, len(items) + 1))


def _fence_to_json(fence: list[MissionItem]) -> tuple[list, list]:
    polygons, circles = [], []
    k = 0
    while k < len(fence):
        item = fence[k]
        where = f"fence item {k} (command {item.command})"
        if item.command in (FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION):
            count = item.params[0]
            if count is None or not math.isfinite(count) or count < 3 or not float(count).is_integer():
                raise MissionFileError(f"{where}: param1 (vertex count) is {count}, expected an integer ≥ 3")
            count = int(count)
            group = fence[k:k + count]
            if len(group) != count or any(g.command != item.command for g in group):
                raise MissionFileError(f"{where}: polygon of {count} vertices is incomplete")
            polygons.append({
                "inclusion": item.command == FENCE_POLYGON_INCLUSION,
                "polygon": [latlon_json(g.x, g.y, where) for g in group],
                "version": 1,
            })
            k += count
        elif item.command in (FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION):
            if item.params[0] is None or not item.params[0] > 0:
                raise MissionFileError(f"{where}: circle radius (param1) {item.params[0]} is not > 0")
            circles.append({
                "circle": {"center": latlon_json(item.x, item.y, where),
                           "radius": real_number(item.params[0], where)},
                "inclusion": item.command == FENCE_CIRCLE_INCLUSION,
                "version": 1,
            })
            k += 1
        else:
            raise MissionFileError(f"{where}: a .plan geoFence holds only polygons and circles")
    return polygons, circles


def _rally_to_json(rally: list[MissionItem], home) -> list:
    points = []
    for k, item in enumerate(rally):
        where = f"rally item {k} (command {item.command})"
        if item.command != RALLY_POINT:
            raise MissionFileError(f"{where}: a .plan holds only rally points (command {RALLY_POINT})")
        z = item.z
        if ALT_MODE_OF_FRAME.get(item.frame) == ALT_MODE_ABSOLUTE:
            if home is None:
                raise MissionFileError(f"{where}: AMSL rally altitude needs a home to become relative")
            z = z - home[2]
        elif ALT_MODE_OF_FRAME.get(item.frame) != ALT_MODE_RELATIVE:
            raise MissionFileError(f"{where}: frame {item.frame}; .plan rally points are relative to home")
        points.append([*latlon_json(item.x, item.y, where), real_number(z, where)])
    return points


def plan_dict(mission: Mission) -> dict[str, Any]:
    """The .plan JSON object of a mission (what `plan_text` serialises)."""
    home = mission.home
    item_pt = sorted((e for e in mission.passthrough if is_item_passthrough(e)), key=lambda e: e[0])
    kept = [e[1] for e in mission.passthrough if not is_item_passthrough(e)]
    simple = list(zip(mission.items, _jump_ids(mission.items), strict=True))
    items_json: list[Any] = []
    # Each ComplexItem goes back to its index in the QGC list; the simple items fill the rest in order.
    while simple or item_pt:
        if item_pt and (item_pt[0][0] <= len(items_json) or not simple):
            items_json.append(item_pt.pop(0)[1])
            continue
        item, jump_id = simple.pop(0)
        where = f"mission item {len(items_json)} (command {item.command})"
        items_json.append(_item_to_json(item, jump_id, home, where))
    if home is None:
        home_json = [0, 0, 0]
    else:
        home_json = [*latlon_json(home[0], home[1], "plannedHomePosition"), real_number(home[2], "plannedHomePosition")]
    firmware_type = {"ardupilot": AUTOPILOT_ARDUPILOT, "px4": AUTOPILOT_PX4}.get(mission.firmware or "",
                                                                                  MAV_AUTOPILOT_GENERIC)
    polygons, circles = _fence_to_json(mission.fence)
    plan: dict[str, Any] = {
        "fileType": PLAN_FILE_TYPE,
        "geoFence": {"circles": circles, "polygons": polygons, "version": GEOFENCE_VERSION},
        "groundStation": GROUND_STATION,
        "mission": {
            # Whole numbers, as QGroundControl writes them: Mission Planner's .plan reader parses
            # them as integers (QGC uses them for time estimates only).
            "cruiseSpeed": _speed(mission.cruise_speed_ms, QGC_DEFAULT_CRUISE_SPEED_MS, "cruiseSpeed"),
            "firmwareType": firmware_type,
            "globalPlanAltitudeMode": _frame_alt_mode(mission.items),
            "hoverSpeed": _speed(mission.hover_speed_ms, QGC_DEFAULT_HOVER_SPEED_MS, "hoverSpeed"),
            "items": items_json,
            "plannedHomePosition": home_json,
            "vehicleType": int(mission.vehicle_type),
            "version": MISSION_VERSION,
        },
        "rallyPoints": {"points": _rally_to_json(mission.rally, home), "version": RALLY_VERSION},
        "version": PLAN_VERSION,
    }
    for entry in kept:  # keys read from a file that this project does not model
        section, key, value = entry.get("section"), entry.get("key"), entry.get("value")
        target = plan if section == "plan" else plan.get(section)
        if isinstance(target, dict) and isinstance(key, str) and (key not in SECTION_KEYS.get(section, ())
                                                                   or key == "firmwareType"):
            if key == "firmwareType" and mission.firmware is not None:
                continue
            target[key] = value
    return plan


def plan_text(mission: Mission) -> str:
    """The .plan file text: sorted keys, 4-space indent, trailing newline (as QGC's Qt JSON writer)."""
    try:
        return json.dumps(plan_dict(mission), indent=4, sort_keys=True, allow_nan=False) + "\n"
    except (TypeError, ValueError) as exc:
        raise MissionFileError(f"mission cannot be written as a .plan: {exc}") from exc


# ---------------------------------------------------------------------------------------------- reading
class _Reader:
    """Validates a parsed .plan, naming the file and the item at fault in every error."""

    def __init__(self, path: str):
        self.path = path

    def fail(self, where: str, problem: str) -> MissionFileError:
        return MissionFileError(f"{self.path}: {where}: {problem}")

    def section(self, parent: dict, key: str, where: str) -> dict:
        if key not in parent:
            raise self.fail(where, f"missing key {key!r}")
        value = parent[key]
        if not isinstance(value, dict):
            raise self.fail(f"{where}.{key}" if where != "plan" else key, "must be a JSON object")
        return value

    def version(self, obj: dict, where: str, expected: int) -> None:
        if "version" not in obj:
            raise self.fail(where, "missing key 'version'")
        value = obj["version"]
        if not (isinstance(value, int) and not isinstance(value, bool)) or value != expected:
            raise self.fail(f"{where}.version", f"is {value!r}; this reader (and MAVSDK) supports only "
                                                 f"the integer {expected}")

    def integer(self, obj: dict, key: str, where: str, lo: int, hi: int, required: bool = True) -> int | None:
        if key not in obj:
            if required:
                raise self.fail(where, f"missing key {key!r}")
            return None
        value = obj[key]
        if not (isinstance(value, int) and not isinstance(value, bool)) or not lo <= value <= hi:
            raise self.fail(f"{where} {key}", f"is {value!r}, expected an integer {lo}..{hi}")
        return value

    def number(self, value: Any, where: str, nullable: bool) -> float | None:
        if value is None and nullable:
            return None
        try:
            number = float(value) if _is_number(value) else math.nan
        except OverflowError:  # an integer beyond any double
            number = math.inf
        if not math.isfinite(number):
            shown = repr(value) if len(repr(value)) < 40 else repr(value)[:37] + "..."
            raise self.fail(where, f"is {shown}, expected a {'number or null' if nullable else 'number'}")
        return number

    def array(self, obj: dict, key: str, where: str, required: bool = True) -> list:
        if key not in obj:
            if required:
                raise self.fail(where, f"missing key {key!r}")
            return []
        value = obj[key]
        if not isinstance(value, list):
            raise self.fail(f"{where}.{key}", "must be a JSON array")
        return value

    def simple_item(self, obj: dict, where: str) -> MissionItem:
        command = self.integer(obj, "command", where, 0, 65535)
        where = f"{where} (command {command})"
        frame = self.integer(obj, "frame", where, 0, 255)
        params = self.array(obj, "params", where)
        if len(params) != 7:
            raise self.fail(f"{where} params", f"has {len(params)} values, expected 7")
        values = [self.number(v, f"{where} params[{k}]", nullable=True) for k, v in enumerate(params)]
        if "autoContinue" not in obj:
            raise self.fail(where, "missing key 'autoContinue'")
        if not isinstance(obj["autoContinue"], bool):
            raise self.fail(f"{where} autoContinue", f"is {obj['autoContinue']!r}, expected true or false")
        extra: dict[str, Any] = {}
        jump = self.integer(obj, "doJumpId", where, 0, 2**31 - 1, required=False)
        if jump is not None:
            extra["doJumpId"] = jump
        present = [k for k in ALTITUDE_KEYS if k in obj]
        if present:
            if len(present) != 3:
                missing = [k for k in ALTITUDE_KEYS if k not in obj]
                raise self.fail(where, f"has {present} but not {missing} (QGC needs the three together)")
            extra["AltitudeMode"] = self.integer(obj, "AltitudeMode", where, 0, 5)
            extra["Altitude"] = self.number(obj["Altitude"], f"{where} Altitude", nullable=True)
            extra["AMSLAltAboveTerrain"] = self.number(obj["AMSLAltAboveTerrain"],
                                                       f"{where} AMSLAltAboveTerrain", nullable=True)
        for key, value in obj.items():
            if key not in _ITEM_KEYS:
                extra[key] = value
        x, y, z = (math.nan if v is None else v for v in values[4:])
        return MissionItem(command, frame, (values[0], values[1], values[2], values[3]), x, y, z,
                           obj["autoContinue"], extra)

    def complex_item(self, obj: dict, where: str) -> None:
        kind = obj.get("complexItemType")
        if not isinstance(kind, str):
            raise self.fail(where, f"ComplexItem without a complexItemType string (found {kind!r})")
        if kind == "survey":  # MAVSDK's reader expands surveys from these: refuse what it refuses
            transect = obj.get("TransectStyleComplexItem")
            if not isinstance(transect, dict) or not isinstance(transect.get("Items"), list):
                raise self.fail(f"{where} (ComplexItem 'survey')", "TransectStyleComplexItem.Items is missing")

    def fence(self, geofence: dict) -> list[MissionItem]:
        items: list[MissionItem] = []
        for k, poly in enumerate(self.array(geofence, "polygons", "geoFence", required=False)):
            where = f"geoFence.polygons[{k}]"
            if not isinstance(poly, dict):
                raise self.fail(where, "must be a JSON object")
            inclusion = poly.get("inclusion", True)
            if not isinstance(inclusion, bool):
                raise self.fail(f"{where}.inclusion", f"is {inclusion!r}, expected true or false")
            vertices = self.array(poly, "polygon", where)
            if len(vertices) < 3:
                raise self.fail(f"{where}.polygon", f"has {len(vertices)} vertices, expected at least 3")
            command = FENCE_POLYGON_INCLUSION if inclusion else FENCE_POLYGON_EXCLUSION
            for j, vertex in enumerate(vertices):
                lat, lon = self.latlon(vertex, f"{where}.polygon[{j}]", 2)[:2]
                items.append(MissionItem(command, FRAME_GLOBAL, (float(len(vertices)), 0.0, 0.0, 0.0), lat, lon, 0.0))
        for k, circ in enumerate(self.array(geofence, "circles", "geoFence", required=False)):
            where = f"geoFence.circles[{k}]"
            if not isinstance(circ, dict):
                raise self.fail(where, "must be a JSON object")
            inclusion = circ.get("inclusion", True)
            if not isinstance(inclusion, bool):
                raise self.fail(f"{where}.inclusion", f"is {inclusion!r}, expected true or false")
            body = self.section(circ, "circle", where)
            lat, lon = self.latlon(body.get("center"), f"{where}.circle.center", 2)[:2]
            radius = self.number(body.get("radius"), f"{where}.circle.radius", nullable=False)
            if radius <= 0:
                raise self.fail(f"{where}.circle.radius", f"is {radius}, expected > 0")
            command = FENCE_CIRCLE_INCLUSION if inclusion else FENCE_CIRCLE_EXCLUSION
            items.append(MissionItem(command, FRAME_GLOBAL, (radius, 0.0, 0.0, 0.0), lat, lon, 0.0))
        return items

    def latlon(self, value: Any, where: str, n: int) -> list[float]:
        if not isinstance(value, list) or len(value) != n:
            raise self.fail(where, f"is {value!r}, expected {n} numbers")
        numbers = [self.number(v, where, nullable=False) for v in value]
        if not -90.0 <= numbers[0] <= 90.0 or not -180.0 <= numbers[1] <= 180.0:
            raise self.fail(where, f"latitude/longitude {numbers[:2]} out of range")
        return numbers  # type: ignore[return-value]

    def kept(self, section: str, obj: dict, known: set[str]) -> list[tuple[int, dict[str, Any]]]:
        return [(-1, {"section": section, "key": k, "value": v}) for k, v in obj.items() if k not in known]


def parse_plan(text: str, path: str = "<plan>") -> Mission:
    """Parse .plan text into a Mission; raises MissionFileError naming the file and item at fault."""
    reader = _Reader(path)

    def no_constants(token: str):
        raise MissionFileError(f"{path}: malformed JSON: {token} is not a JSON number")

    try:
        root = json.loads(text, parse_constant=no_constants)
    except json.JSONDecodeError as exc:
        raise MissionFileError(f"{path}: malformed JSON at line {exc.lineno} column {exc.colno}: "
                               f"{exc.msg}") from None
    except (ValueError, RecursionError) as exc:
        raise MissionFileError(f"{path}: malformed JSON: {exc}") from None
    if not isinstance(root, dict):
        raise reader.fail("plan", "the top level must be a JSON object")
    if root.get("fileType") != PLAN_FILE_TYPE:
        raise reader.fail("fileType", f"is {root.get('fileType')!r}, expected {PLAN_FILE_TYPE!r}")
    reader.version(root, "plan", PLAN_VERSION)
    mission_json = reader.section(root, "mission", "plan")
    reader.version(mission_json, "mission", MISSION_VERSION)
    geofence = reader.section(root, "geoFence", "plan")
    reader.version(geofence, "geoFence", GEOFENCE_VERSION)
    rally_json = reader.section(root, "rallyPoints", "plan")
    reader.version(rally_json, "rallyPoints", RALLY_VERSION)

    if "plannedHomePosition" not in mission_json:
        raise reader.fail("mission", "missing key 'plannedHomePosition'")
    home_values = reader.latlon(mission_json["plannedHomePosition"], "mission.plannedHomePosition", 3)
    home = (home_values[0], home_values[1], home_values[2])
    firmware_type = reader.integer(mission_json, "firmwareType", "mission", 0, 255)
    vehicle_type = reader.integer(mission_json, "vehicleType", "mission", 0, 255, required=False)
    speeds = {}
    for key in ("cruiseSpeed", "hoverSpeed"):
        speeds[key] = (reader.number(mission_json[key], f"mission.{key}", nullable=True)
                       if key in mission_json else None)

    items: list[MissionItem] = []
    passthrough: list[tuple[int, dict[str, Any]]] = []
    for k, obj in enumerate(reader.array(mission_json, "items", "mission")):
        where = f"mission item {k}"
        if not isinstance(obj, dict):
            raise reader.fail(where, "must be a JSON object")
        kind = obj.get("type")
        if kind == "SimpleItem":
            items.append(reader.simple_item(obj, where))
        elif kind == "ComplexItem":
            reader.complex_item(obj, where)
            passthrough.append((k, obj))
        else:
            raise reader.fail(where, f"type {kind!r} is neither 'SimpleItem' nor 'ComplexItem'")

    fence = reader.fence(geofence)
    rally = []
    for k, point in enumerate(reader.array(rally_json, "points", "rallyPoints", required=False)):
        lat, lon, alt = reader.latlon(point, f"rallyPoints.points[{k}]", 3)
        rally.append(MissionItem(RALLY_POINT, FRAME_GLOBAL_RELATIVE_ALT, (0.0, 0.0, 0.0, 0.0), lat, lon, alt))

    passthrough += reader.kept("plan", root, _TOP_KEYS)
    passthrough += reader.kept("mission", mission_json, _MISSION_KEYS)
    passthrough += reader.kept("geoFence", geofence, _FENCE_KEYS)
    passthrough += reader.kept("rallyPoints", rally_json, _RALLY_KEYS)
    firmware = FIRMWARE_TYPES.get(firmware_type)  # type: ignore[arg-type]
    if firmware is None:
        passthrough.append((-1, {"section": "mission", "key": "firmwareType", "value": firmware_type}))
    return Mission(items=items, home=home, firmware=firmware,
                   vehicle_type=MAV_TYPE_FIXED_WING if vehicle_type is None else vehicle_type,
                   cruise_speed_ms=speeds["cruiseSpeed"], hover_speed_ms=speeds["hoverSpeed"],
                   fence=fence, rally=rally, passthrough=passthrough)

