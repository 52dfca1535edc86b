"""GeoJSON (RFC 7946) for viewing: the route as a 3-D LineString, items as Points, threats as circles.

Positions are [lon, lat, alt AMSL m]. Viewing formats need AMSL altitudes: relative items are
converted with the home altitude, terrain-frame items with the AMSL altitude the mission knows
(`AMSLAltAboveTerrain`), and an item whose AMSL altitude is unknown is an error naming it.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from typing import Any

import numpy as np

from mission_planner.errors import MissionFileError
from mission_planner.export.qgc_plan import (
    FENCE_CIRCLE_EXCLUSION,
    FENCE_CIRCLE_INCLUSION,
    FENCE_POLYGON_EXCLUSION,
    FENCE_POLYGON_INCLUSION,
    amsl_altitude,
    describe_passthrough,
    is_item_passthrough,
)
from mission_planner.geodesy import offset_latlon
from mission_planner.mission import NAV_LAND, NAV_TAKEOFF, Mission, MissionItem

CIRCLE_VERTICES = 72

COMMAND_NAMES = {16: "WAYPOINT", 17: "LOITER_UNLIM", 18: "LOITER_TURNS", 19: "LOITER_TIME",
                 20: "RETURN_TO_LAUNCH", 21: "LAND", 22: "TAKEOFF", 31: "LOITER_TO_ALT", 84: "VTOL_TAKEOFF",
                 85: "VTOL_LAND", 177: "DO_JUMP", 178: "DO_CHANGE_SPEED", 189: "DO_LAND_START"}


def check_viewable(mission: Mission, fmt: str) -> None:
    """Refuse a mission holding ComplexItems, which a viewing format cannot draw faithfully."""
    for entry in mission.passthrough:
        if is_item_passthrough(entry):
            raise MissionFileError(f"{describe_passthrough(entry)} cannot be written to {fmt}; keep it as a .plan")


def track(mission: Mission, fmt: str) -> list[tuple[int, MissionItem, float]]:
    """(index, item, alt AMSL) of every positioned mission item, in order; unknown AMSL is an error.

    A takeoff or land at lat/lon 0/0 means "here" to ArduPilot: it is drawn at home.
    """
    out = []
    for k, item in enumerate(mission.items):
        if not item.is_position:
            continue
        if item.x == 0.0 and item.y == 0.0 and item.command in (NAV_TAKEOFF, NAV_LAND) and mission.home:
            item = replace(item, x=mission.home[0], y=mission.home[1])
        amsl = amsl_altitude(item, mission.home)
        if amsl is None or not (math.isfinite(item.x) and math.isfinite(item.y)):
            raise MissionFileError(f"mission item {k} (command {item.command}, frame {item.frame}): its AMSL "
                                   f"altitude is unknown, which {fmt} needs (plan it with a DEM, or export "
                                   f"to .plan)")
        out.append((k, item, amsl))
    return out


def circle_lonlat(lat: float, lon: float, radius_m: float, n: int = CIRCLE_VERTICES) -> list[list[float]]:
    """A closed counter-clockwise ring [[lon, lat], …] of radius_m around (lat, lon)."""
    t = np.linspace(0.0, 2.0 * math.pi, n + 1)
    lats, lons = offset_latlon(lat, lon, radius_m * np.cos(t), radius_m * np.sin(t))
    ring = [[float(a), float(b)] for a, b in zip(lons, lats, strict=True)]
    ring[-1] = ring[0]
    return ring


def threats_array(threats_lla: Any) -> np.ndarray:
    """Threats as a (K, 4) array lat, lon, alt AMSL, radius m; anything else is an error."""
    if threats_lla is None:
        return np.zeros((0, 4))
    arr = np.asarray(threats_lla, dtype=float)
    if arr.size == 0:
        return np.zeros((0, 4))
    if arr.ndim != 2 or arr.shape[1] != 4 or not np.all(np.isfinite(arr)) or np.any(arr[:, 3] <= 0):
        raise MissionFileError(f"threats must be (K, 4) finite lat, lon, alt, radius > 0; got shape {arr.shape}")
    return arr


def fence_shapes(mission: Mission) -> list[tuple[str, bool, list[list[float]], float | None]]:
    """Fence as (kind 'polygon'|'circle', inclusion, ring [[lon, lat], …], radius or None)."""
    shapes = []
    k = 0
    fence = mission.fence
    while k < len(fence):
        item = fence[k]
        if item.command in (FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION):
            count = int(item.params[0] or 0)
            group = fence[k:k + count]
            if count < 3 or len(group) != count:
                raise MissionFileError(f"fence item {k}: polygon of {count} vertices is incomplete")
            ring = [[g.y, g.x] for g in group] + [[item.y, item.x]]
            shapes.append(("polygon", item.command == FENCE_POLYGON_INCLUSION, ring, None))
            k += count
        elif item.command in (FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION):
            radius = float(item.params[0] or 0.0)
            shapes.append(("circle", item.command == FENCE_CIRCLE_INCLUSION,
                           circle_lonlat(item.x, item.y, radius), radius))
            k += 1
        else:
            raise MissionFileError(f"fence item {k} (command {item.command}) cannot be drawn")
    return shapes


def _feature(geometry: dict, **properties: Any) -> dict:
    return {"type": "Feature", "geometry": geometry, "properties": properties}


def geojson_dict(mission: Mission, threats_lla: Any = None) -> dict[str, Any]:
    """The GeoJSON FeatureCollection of a mission (and the scenario's threats, if given)."""
    check_viewable(mission, "GeoJSON")
    points = track(mission, "GeoJSON")
    threats = threats_array(threats_lla)
    features = []
    if mission.home is not None:
        lat, lon, alt = mission.home
        features.append(_feature({"type": "Point", "coordinates": [lon, lat, alt]}, kind="home",
                                 altitude_amsl_m=alt))
    if len(points) >= 2:
        features.append(_feature({"type": "LineString",
                                  "coordinates": [[i.y, i.x, a] for _, i, a in points]},
                                 kind="route", altitude_reference="AMSL", waypoints=len(points)))
    for k, item, amsl in points:
        features.append(_feature({"type": "Point", "coordinates": [item.y, item.x, amsl]}, kind="item",
                                 seq=k, command=item.command, name=COMMAND_NAMES.get(item.command, str(item.command)),
                                 frame=item.frame, altitude_m=item.z, altitude_amsl_m=amsl))
    for k, (lat, lon, alt, radius) in enumerate(threats):
        ring = [[a, b, float(alt)] for a, b in circle_lonlat(lat, lon, radius)]
        features.append(_feature({"type": "Polygon", "coordinates": [ring]}, kind="threat", index=k,
                                 center=[float(lon), float(lat), float(alt)], radius_m=float(radius),
                                 altitude_amsl_m=float(alt)))
    for k, (shape, inclusion, ring, radius) in enumerate(fence_shapes(mission)):
        props = {"kind": "fence", "shape": shape, "inclusion": inclusion, "index": k}
        if radius is not None:
            props["radius_m"] = radius
        features.append(_feature({"type": "Polygon", "coordinates": [ring]}, **props))
    for k, item in enumerate(mission.rally):
        features.append(_feature({"type": "Point", "coordinates": [item.y, item.x]}, kind="rally", index=k,
                                 altitude_m=item.z, frame=item.frame))
    return {"type": "FeatureCollection", "features": features}


def geojson_text(mission: Mission, threats_lla: Any = None) -> str:
    """GeoJSON text (2-space indent, trailing newline)."""
    try:
        return json.dumps(geojson_dict(mission, threats_lla), indent=2, allow_nan=False) + "\n"
    except ValueError as exc:
        raise MissionFileError(f"mission cannot be written as GeoJSON: {exc}") from exc
