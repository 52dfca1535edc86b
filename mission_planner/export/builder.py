"""The fixed-wing mission around a planned route: takeoff, the route's waypoints, and an ending.

Home is the start on the ground (DEM elevation under S). Items: NAV_TAKEOFF (pitch, S altitude),
the free waypoints and T as NAV_WAYPOINT, then the ending: RTL, an unlimited loiter at the goal, or
DO_LAND_START + an approach waypoint + NAV_LAND under the goal on a ~4.5° glide (PX4 checks ≤ 5°).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from mission_planner.errors import MissionFileError
from mission_planner.export.qgc_plan import ALT_MODE_OF_FRAME
from mission_planner.mission import (
    DO_LAND_START,
    FRAME_GLOBAL,
    FRAME_GLOBAL_RELATIVE_ALT,
    FRAME_GLOBAL_TERRAIN_ALT,
    FRAME_MISSION,
    NAV_LAND,
    NAV_LOITER_UNLIM,
    NAV_RETURN_TO_LAUNCH,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    Mission,
    MissionItem,
)

ENDINGS = ("rtl", "loiter", "land")
DEFAULT_ENDING = {"ardupilot": "rtl", "px4": "land"}
ALTITUDE_FRAMES = {"amsl": FRAME_GLOBAL, "relative": FRAME_GLOBAL_RELATIVE_ALT, "terrain": FRAME_GLOBAL_TERRAIN_ALT}
LANDING_GLIDE_DEG = 4.5  # below PX4's 5° fixed-wing landing slope limit (FW_LND_ANG)
MAX_GLIDE_DEG = 5.0
EARTH_RADIUS_M = 6371008.8
DEFAULT_SAMPLE_M = 30.0


def _ground(terrain: Any, lat, lon) -> np.ndarray:
    """DEM ground AMSL at points (arrays in, 1-D array out)."""
    lat = np.atleast_1d(np.asarray(lat, dtype=float))
    lon = np.atleast_1d(np.asarray(lon, dtype=float))
    return np.atleast_1d(np.asarray(terrain.elevation_latlon(lat, lon), dtype=float)).reshape(lat.shape)


def _offset(lat: float, lon: float, east_m: float, north_m: float) -> tuple[float, float]:
    """(lat, lon) moved by east/north metres (local tangent plane; fine over a few km)."""
    dlat = math.degrees(north_m / EARTH_RADIUS_M)
    dlon = math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(lat))))
    return lat + dlat, lon + dlon


def _east_north(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """East/north metres from a to b (lat, lon rows)."""
    lat_mid = math.radians(0.5 * (a[0] + b[0]))
    return (math.radians(b[1] - a[1]) * EARTH_RADIUS_M * math.cos(lat_mid),
            math.radians(b[0] - a[0]) * EARTH_RADIUS_M)


def _sample_leg(terrain: Any, a: np.ndarray, b: np.ndarray, step_m: float):
    """Points along a→b (lat, lon, alt linear) at about `step_m`: (s_m, lat, lon, alt, ground)."""
    east, north = _east_north(a, b)
    length = math.hypot(east, north)
    n = max(2, int(math.ceil(length / step_m)) + 1)
    t = np.linspace(0.0, 1.0, n)
    pts = a[None, :] + t[:, None] * (b - a)[None, :]
    return t * length, pts[:, 0], pts[:, 1], pts[:, 2], _ground(terrain, pts[:, 0], pts[:, 1])


def _check_choice(name: str, value: Any, choices) -> None:
    if value not in choices:
        raise MissionFileError(f"{name} {value!r}: expected one of {', '.join(map(str, choices))}")


def build_mission(scenario: Any, route_lla: Any, *, firmware: str = "ardupilot", ending: str | None = None,
                  altitude_frame: str = "amsl", terrain: Any = None) -> tuple[Mission, list[str]]:
    """The fixed-wing mission flying `route_lla` ((N, 3) lat, lon, alt AMSL from S to T) and notes.

    Raises MissionFileError for an unknown firmware/ending/frame and for PX4 with terrain altitudes.
    """
    _check_choice("firmware", firmware, DEFAULT_ENDING)
    ending = DEFAULT_ENDING[firmware] if ending is None else ending
    _check_choice("ending", ending, ENDINGS)
    _check_choice("altitude frame", altitude_frame, ALTITUDE_FRAMES)
    if firmware == "px4" and altitude_frame == "terrain":
        raise MissionFileError("altitude frame 'terrain': PX4 accepts no terrain frame (MAV_FRAME_GLOBAL_TERRAIN_ALT"
                               "); use 'amsl' or 'relative' with --firmware px4")
    route = np.asarray(route_lla, dtype=float)
    if route.ndim != 2 or route.shape[1] != 3 or len(route) < 2 or not np.all(np.isfinite(route)):
        raise MissionFileError(f"route must be an (N ≥ 2, 3) array of finite lat, lon, alt; got shape {route.shape}")
    terrain = scenario.terrain if terrain is None else terrain
    vehicle = scenario.vehicle
    frame = ALTITUDE_FRAMES[altitude_frame]
    acceptance_m = float(vehicle.acceptance_radius_m)
    step_m = float(getattr(terrain, "resolution_m", None) or DEFAULT_SAMPLE_M)
    notes: list[str] = []

    start = route[0]
    home_ground = float(_ground(terrain, start[0], start[1])[0])
    home = (float(start[0]), float(start[1]), round(home_ground, 3))
    notes.append(f"home {home[0]:.7f}, {home[1]:.7f} on the ground at {home_ground:.1f} m AMSL (DEM at the start)")
    route_ground = _ground(terrain, route[:, 0], route[:, 1])
    if np.any(route[:, 2] <= route_ground):
        k = int(np.argmax(route[:, 2] <= route_ground))
        raise MissionFileError(f"route point {k} at {route[k, 2]:.1f} m AMSL is not above the ground "
                               f"({route_ground[k]:.1f} m)")

    def z_of(amsl: float, ground: float, item_frame: int) -> float:
        # To the centimetre: ArduPilot stores altitudes in whole centimetres, so a download matches.
        if item_frame == FRAME_GLOBAL:
            return round(float(amsl), 2)
        if item_frame == FRAME_GLOBAL_RELATIVE_ALT:
            return round(float(amsl - home_ground), 2)
        return round(float(amsl - ground), 2)

    items: list[MissionItem] = []
    # ArduPilot returns a NaN yaw (param4) as 0 and a plane ignores it: write 0 so that a download
    # verifies; PX4 keeps QGroundControl's NaN ("unchanged").
    yaw = 0.0 if firmware == "ardupilot" else None

    def add(command: int, params, lat: float, lon: float, amsl: float, ground: float,
            item_frame: int | None = None) -> None:
        item_frame = frame if item_frame is None else item_frame
        z = z_of(amsl, ground, item_frame)
        extra = {"AltitudeMode": ALT_MODE_OF_FRAME[item_frame], "Altitude": z,
                 "AMSLAltAboveTerrain": round(float(amsl), 2), "doJumpId": len(items) + 1}
        items.append(MissionItem(command, item_frame, tuple(params), float(lat), float(lon), z, True, extra))

    # The takeoff altitude is relative to home even in a terrain-frame mission: ArduPlane completes a
    # terrain-frame NAV_TAKEOFF at once, on the ground (seen in SITL: "Takeoff complete at -0.02m").
    takeoff_frame = FRAME_GLOBAL_RELATIVE_ALT if frame == FRAME_GLOBAL_TERRAIN_ALT else frame
    # PX4 takes a fixed-wing takeoff's pitch from FW_TKO_PITCH_MIN and stores no param1 (it comes
    # back 0 from PX4 1.16 SITL): write 0 there; the SITL parameter file sets FW_TKO_PITCH_MIN.
    pitch = 0.0 if firmware == "px4" else float(vehicle.takeoff_pitch_deg)
    add(NAV_TAKEOFF, (pitch, 0.0, 0.0, yaw), start[0], start[1], start[2], route_ground[0], takeoff_frame)
    for point, ground in zip(route[1:], route_ground[1:], strict=True):
        add(NAV_WAYPOINT, (0.0, acceptance_m, 0.0, yaw), point[0], point[1], point[2], ground)

    legs = [(route[k], route[k + 1]) for k in range(len(route) - 1)]
    goal, goal_ground = route[-1], float(route_ground[-1])
    if ending == "rtl":
        items.append(MissionItem(NAV_RETURN_TO_LAUNCH, FRAME_MISSION, (0.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, True,
                                 {"doJumpId": len(items) + 1}))
    elif ending == "loiter":
        radius = float(math.ceil(vehicle.turn_radius_m))
        add(NAV_LOITER_UNLIM, (0.0, 0.0, radius, 0.0), goal[0], goal[1], goal[2], goal_ground)
        notes.append(f"ending: unlimited loiter at the goal, radius {radius:.0f} m (the turn radius)")
    else:
        notes.extend(_add_landing(terrain, route, goal_ground, step_m, acceptance_m, add, legs, firmware, yaw,
                                  items))
    if firmware == "px4" and ending != "land":
        notes.append(f"PX4: ending {ending!r} has no landing; PX4 1.16 refuses such a fixed-wing mission by default "
                     f"(MIS_TKO_LAND_REQ = 2, 'Landing waypoint/pattern required'): set MIS_TKO_LAND_REQ to 0 "
                     f"or use the 'land' ending")
    if firmware == "ardupilot":
        notes.append("ArduPilot: the uploaded list starts with home as item 0 (a .plan keeps it in "
                     "plannedHomePosition, a .waypoints file in row 0)")
    if altitude_frame == "relative":
        notes.append(f"altitudes relative to home: {home_ground:.1f} m AMSL subtracted")
    elif altitude_frame == "terrain":
        notes.append(_terrain_frame_note(terrain, legs, step_m))

    mission = Mission(items=items, home=home, firmware=firmware,
                      cruise_speed_ms=float(vehicle.airspeed_ms), hover_speed_ms=None)
    return mission, notes


def _add_landing(terrain, route, goal_ground, step_m, acceptance_m, add, legs, firmware, yaw, items) -> list[str]:
    """DO_LAND_START, an approach waypoint back along the last leg, NAV_LAND under the goal.

    ArduPilot's DO_LAND_START carries the approach position (as Mission Planner writes it); PX4 1.16
    refuses a positioned one ("Invalid item"), so for PX4 it is frame 2 with zeros, as QGroundControl
    writes it."""
    goal, previous = route[-1], route[-2]
    height = float(goal[2] - goal_ground)
    east, north = _east_north(previous, goal)
    length = math.hypot(east, north)
    if length < 1.0:
        raise MissionFileError("landing: the last leg has no horizontal length to set the approach direction")
    distance = height / math.tan(math.radians(LANDING_GLIDE_DEG))
    lat_a, lon_a = _offset(goal[0], goal[1], -east / length * distance, -north / length * distance)
    approach = np.array([lat_a, lon_a, goal[2]])
    approach_ground = float(_ground(terrain, lat_a, lon_a)[0])
    touchdown = np.array([goal[0], goal[1], goal_ground])
    if firmware == "px4":
        items.append(MissionItem(DO_LAND_START, FRAME_MISSION, (0.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, True,
                                 {"doJumpId": len(items) + 1}))
    else:
        add(DO_LAND_START, (0.0, 0.0, 0.0, 0.0), lat_a, lon_a, goal[2], approach_ground)
    add(NAV_WAYPOINT, (0.0, acceptance_m, 0.0, yaw), lat_a, lon_a, goal[2], approach_ground)
    add(NAV_LAND, (0.0, 0.0, 0.0, yaw), goal[0], goal[1], goal_ground, goal_ground)
    glide_deg = math.degrees(math.atan2(height, distance))
    notes = [f"ending: landing under the goal at {goal_ground:.1f} m AMSL; DO_LAND_START and an approach waypoint "
             f"{distance:.0f} m back along the last leg at {height:.0f} m above the touchdown, glide "
             f"{glide_deg:.1f}° (≤ {MAX_GLIDE_DEG:.0f}°)"]
    # Terrain under the outbound leg (goal → approach, level) and the glide (approach → touchdown).
    for name, a, b, tail in (("approach leg", goal, approach, 0.0), ("glide", approach, touchdown, 0.1)):
        s, _, _, alt, ground = _sample_leg(terrain, a, b, step_m)
        keep = s <= s[-1] * (1.0 - tail)  # the glide meets the ground at touchdown by design
        clearance = alt[keep] - ground[keep]
        k = int(np.argmin(clearance))
        text = f"{name}: lowest terrain clearance {clearance[k]:.0f} m at {s[keep][k]:.0f} m from its start"
        notes.append(("WARNING: " + text + " (below ground: choose another ending)") if clearance[k] <= 0 else text)
    legs.extend([(goal, approach), (approach, touchdown)])
    return notes


def _terrain_frame_note(terrain, legs, step_m) -> str:
    """How far straight-line flight between AGL waypoints departs from the planned AMSL profile."""
    worst, where = 0.0, (0, 0.0)
    for k, (a, b) in enumerate(legs):
        s, _, _, _, ground = _sample_leg(terrain, a, b, step_m)
        # The autopilot interpolates AGL linearly: flown AMSL − planned AMSL = ground − its chord.
        chord = ground[0] + (ground[-1] - ground[0]) * (s / s[-1] if s[-1] > 0 else 0.0)
        diff = ground - chord
        j = int(np.argmax(np.abs(diff)))
        if abs(diff[j]) > abs(worst):
            worst, where = float(diff[j]), (k, float(s[j]))
    return (f"terrain frame: flying straight between AGL waypoints the autopilot's altitude departs from the "
            f"planned AMSL profile by up to {abs(worst):.1f} m ({'above' if worst >= 0 else 'below'} plan, "
            f"leg {where[0]} at {where[1]:.0f} m along)")
