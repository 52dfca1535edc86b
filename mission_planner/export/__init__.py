"""Mission files: QGroundControl .plan, QGC WPL 110 .waypoints, GeoJSON and KML; the mission builder.

`read_mission` recognises a file by its content, `write_mission` picks the format from `fmt` or the
suffix and writes atomically, `build_mission` turns a planned route into a fixed-wing mission.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from mission_planner.errors import MissionFileError
from mission_planner.export.atomic import atomic_write_text, read_text
from mission_planner.export.builder import build_mission
from mission_planner.export.geojson import geojson_text
from mission_planner.export.kml import kml_text
from mission_planner.export.qgc_plan import parse_plan, plan_text
from mission_planner.export.waypoints import HEADER as WPL_HEADER
from mission_planner.export.waypoints import parse_waypoints, waypoints_text
from mission_planner.mission import Mission, check_positions

FORMATS = ("plan", "waypoints", "geojson", "kml")
SUFFIXES = {".plan": "plan", ".waypoints": "waypoints", ".txt": "waypoints", ".geojson": "geojson",
            ".kml": "kml"}

__all__ = ["FORMATS", "SUFFIXES", "build_mission", "format_for", "mission_text", "read_mission",
           "write_mission"]


def format_for(path: str | os.PathLike, fmt: str | None = None) -> str:
    """The format name for `fmt` (checked) or, when None, for the path's suffix."""
    if fmt is not None:
        if fmt not in FORMATS:
            raise MissionFileError(f"format {fmt!r}: expected one of {', '.join(FORMATS)}")
        return fmt
    suffix = Path(path).suffix.lower()
    if suffix not in SUFFIXES:
        raise MissionFileError(f"{path}: cannot tell the format from the suffix {suffix!r}; use one of "
                               f"{', '.join(SUFFIXES)} or name the format")
    return SUFFIXES[suffix]


def read_mission(path: str | os.PathLike) -> Mission:
    """Read a .plan (QGC JSON) or QGC WPL 110 file, recognised by its content; MissionFileError if neither."""
    path = Path(path)
    text = read_text(path, "; not a mission file")
    head = text.lstrip()
    if head.startswith("QGC WPL"):
        mission = parse_waypoints(head, str(path))
    elif head.startswith(("{", "[")) or (head and path.suffix.lower() in (".plan", ".json")):
        mission = parse_plan(text, str(path))
    else:
        raise MissionFileError(f"{path}: neither a QGroundControl .plan (JSON) nor a {WPL_HEADER!r} file")
    check_positions(mission, "standard input" if os.fspath(path) == "-" else str(path))  # NaN, ±91, 181
    return mission


def mission_text(mission: Mission, fmt: str, *, threats_lla: Any = None, name: str = "mission") -> str:
    """The text of `mission` in format `fmt` (plan, waypoints, geojson, kml); MissionFileError naming the item
    whose latitude/longitude is not real or out of range, or whose altitude is unknown (null, NaN) where the
    format would carry the null on (a .plan: QGroundControl refuses the file)."""
    fmt = format_for("", fmt)
    # (an unknown altitude in the other formats is refused by their writers, saying what each needs)
    check_positions(mission, "", altitude=fmt == "plan", qgc_altitude=True)
    if fmt == "plan":
        return plan_text(mission)
    if fmt == "waypoints":
        return waypoints_text(mission)
    if fmt == "geojson":
        return geojson_text(mission, threats_lla)
    return kml_text(mission, threats_lla, name=name)


def format_warnings(mission: Mission, fmt: str) -> list[str]:
    """What a reader of `fmt` will not take as this project means it."""
    from mission_planner.mission import FRAME_FROM_INT, FRAME_GLOBAL_TERRAIN_ALT

    terrain = [k for k, i in enumerate(mission.items)
               if FRAME_FROM_INT.get(i.frame, i.frame) == FRAME_GLOBAL_TERRAIN_ALT]
    if fmt == "waypoints" and terrain:
        return [f"{len(terrain)} terrain-frame row(s) (frame 10): Mission Planner and ArduPilot fly them above the "
                "terrain, but QGroundControl's .waypoints reader shows them as absolute altitudes — give QGC the "
                ".plan (AltitudeMode 4 is kept there)"]
    return []


def write_mission(mission: Mission, path: str | os.PathLike, fmt: str | None = None, *,
                  threats_lla: Any = None) -> Path:
    """Write `mission` atomically in `fmt` (or the format of the suffix); threats only for GeoJSON/KML."""
    path = Path(path)
    text = mission_text(mission, format_for(path, fmt), threats_lla=threats_lla, name=path.stem)
    return atomic_write_text(path, text)
