"""The fixed-wing mission around a planned route: takeoff, the route's waypoints, and an ending.

Home is the start on the ground (DEM elevation under S). Items: NAV_TAKEOFF (pitch, S altitude, at
the end of its climb on the launch heading), the free waypoints and T as NAV_WAYPOINT, then the
ending: a planned return (the route flown back after a turn on a loiter beyond the goal) and RTL;
an unlimited loiter at the goal; or DO_LAND_START + the glide from the last leg + NAV_LAND under the
goal at ~4.5° (PX4 checks ≤ 5°).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from mission_planner.errors import MissionFileError
from mission_planner.export.qgc_plan import ALT_MODE_OF_FRAME
from mission_planner.geodesy import east_north_m, offset_latlon
from mission_planner.mission import (
    DO_LAND_START,
    FRAME_GLOBAL,
    FRAME_GLOBAL_RELATIVE_ALT,
    FRAME_GLOBAL_TERRAIN_ALT,
    FRAME_MISSION,
    NAV_LAND,
    NAV_LOITER_TO_ALT,
    NAV_LOITER_TURNS,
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
DEFAULT_SAMPLE_M = 30.0


def _ground(terrain: Any, lat, lon) -> np.ndarray:
    """DEM ground AMSL at points (arrays in, 1-D array out)."""
    lat = np.atleast_1d(np.asarray(lat, dtype=float))
    lon = np.atleast_1d(np.asarray(lon, dtype=float))
    return np.atleast_1d(np.asarray(terrain.elevation_latlon(lat, lon), dtype=float)).reshape(lat.shape)


def _offset(lat: float, lon: float, east_m: float, north_m: float) -> tuple[float, float]:
    """(lat, lon) moved by east/north metres (local tangent plane; fine over a few km)."""
    moved = offset_latlon(lat, lon, east_m, north_m)
    return float(moved[0]), float(moved[1])


def _sample_leg(terrain: Any, a: np.ndarray, b: np.ndarray, step_m: float):
    """Points along a→b (lat, lon, alt linear) at about `step_m`: (s_m, lat, lon, alt, ground)."""
    east, north = east_north_m(a, b)
    length = math.hypot(east, north)
    n = max(2, int(math.ceil(length / step_m)) + 1)
    t = np.linspace(0.0, 1.0, n)
    pts = a[None, :] + t[:, None] * (b - a)[None, :]
    return t * length, pts[:, 0], pts[:, 1], pts[:, 2], _ground(terrain, pts[:, 0], pts[:, 1])


def _check_choice(name: str, value: Any, choices) -> None:
    if value not in choices:
        raise MissionFileError(f"{name} {value!r}: expected one of {', '.join(map(str, choices))}")


def build_mission(scenario: Any, route_lla: Any, *, firmware: str = "ardupilot", ending: str | None = None,
                  altitude_frame: str = "amsl", terrain: Any = None,
                  launch_heading_deg: float | None = None,
                  takeoff_alt_m: float | None = None,
                  goals: dict[int, tuple[str, int]] | None = None,
                  planned_return: bool = False, landing=None) -> tuple[Mission, list[str]]:
    """The fixed-wing mission flying `route_lla` ((N, 3) lat, lon, alt AMSL from S to T) and notes.

    The NAV_TAKEOFF is placed where its climb from home on `launch_heading_deg` (default: toward the
    first waypoint) reaches `takeoff_alt_m` (AMSL; default: the start's altitude;
    `flight.takeoff_climb_end`): PX4 climbs toward that
    position; ArduPlane ignores it and holds the course it is launched on, so the position records
    the heading to point the aircraft (`flight.launch_heading` reads it back).

    `goals` (route index → (name, loiter turns)) marks intermediate goals of a [[goals]] scenario: a
    goal with turns > 0 is a NAV_LOITER_TURNS (param1 turns, param3 the loiter radius), else a waypoint;
    the planned return flies the same loiters on the way back. `planned_return`: the route already
    ends over home (a planned last leg), so the RTL ending is the RTL item alone. `landing`
    (flight.LandingPattern): the route ends at its loiter centre; the ending is DO_LAND_START, the
    NAV_LOITER_TO_ALT there down to the approach altitude and NAV_LAND at the touchdown.

    Raises MissionFileError for an unknown firmware/ending/frame and for PX4 with terrain altitudes.
    """
    goals = dict(goals or {})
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
    if firmware == "ardupilot":
        # ArduPlane stores a waypoint's acceptance radius in whole metres, 0-255 (`AP_Mission::
        # mavlink_int_to_mission_cmd`: uint16 acp = param2, MIN(0xFF, acp)): write what it keeps
        acceptance_m = float(min(255, max(1, round(acceptance_m))))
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
        # Positions to 1e-7° (MAVLink's degE7, ~1 cm): what the wire carries, so every reader agrees.
        items.append(MissionItem(command, item_frame, tuple(params), round(float(lat), 7), round(float(lon), 7), z,
                                 True, extra))

    # The takeoff altitude is relative to home even in a terrain-frame mission: ArduPlane completes a
    # terrain-frame NAV_TAKEOFF at once, on the ground (seen in SITL: "Takeoff complete at -0.02m").
    takeoff_frame = FRAME_GLOBAL_RELATIVE_ALT if frame == FRAME_GLOBAL_TERRAIN_ALT else frame
    # PX4 takes a fixed-wing takeoff's pitch from FW_TKO_PITCH_MIN and stores no param1 (it comes
    # back 0 from PX4 1.16 SITL): write 0 there; the SITL parameter file sets FW_TKO_PITCH_MIN.
    pitch = 0.0 if firmware == "px4" else float(vehicle.takeoff_pitch_deg)
    takeoff_alt = float(start[2]) if takeoff_alt_m is None else float(takeoff_alt_m)
    t_lat, t_lon, t_ground = _takeoff_position(scenario, terrain, start, route[1], home_ground, launch_heading_deg,
                                               takeoff_alt)
    add(NAV_TAKEOFF, (pitch, 0.0, 0.0, yaw), t_lat, t_lon, takeoff_alt, t_ground, takeoff_frame)
    notes.append(f"takeoff: launch on {_bearing(start, np.array([t_lat, t_lon, 0.0])):.0f}° true (point the "
                 f"aircraft so), climb to {takeoff_alt:.1f} m AMSL ({takeoff_alt - home_ground:.0f} m above home)")
    loiter_r = loiter_radius_m(vehicle)
    body = route[1:-1] if landing is not None else route[1:]
    for k, (point, ground) in enumerate(zip(body, route_ground[1:len(body) + 1], strict=True), start=1):
        turns = goals.get(k, ("", 0))[1] if k < len(route) - 1 else 0
        _add_position(add, point, ground, turns, loiter_r, acceptance_m, yaw)
    for k, (name, turns) in sorted(goals.items()):
        what = f"{turns} loiter circle(s) of {loiter_r:.0f} m" if turns else "flown through"
        notes.append(f"goal {name or f'at route point {k}'}: item {k} ({what})")

    legs = [(route[k], route[k + 1]) for k in range(len(route) - 1)]
    notes.extend(_add_ending(scenario, terrain, route, float(route_ground[-1]), ending, landing, planned_return,
                             home_ground, step_m, acceptance_m, add, items, legs, firmware, yaw, goals))
    notes.extend(_closing_notes(firmware, ending, items, altitude_frame, home_ground, terrain, legs, step_m))
    mission = Mission(items=items, home=home, firmware=firmware,
                      cruise_speed_ms=float(vehicle.airspeed_ms), hover_speed_ms=None)
    return mission, notes


def _add_ending(scenario, terrain, route, goal_ground, ending, landing, planned_return, home_ground, step_m,
                acceptance_m, add, items, legs, firmware, yaw, goals) -> list[str]:
    """The mission's end after the last route point: RTL (with the return flown back over the route,
    unless it is planned), a landing pattern, an unlimited loiter, or a straight-in landing. Its notes."""
    notes: list[str] = []
    goal = route[-1]
    if ending == "rtl":
        if planned_return:
            notes.append("ending: the last leg, planned like the others, comes back over the start; then RTL: the "
                         "aircraft circles home at its RTL altitude")
        else:
            notes.extend(_add_return(scenario, terrain, route, home_ground, step_m, acceptance_m, add, yaw, goals))
        items.append(MissionItem(NAV_RETURN_TO_LAUNCH, FRAME_MISSION, (0.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, True,
                                 {"doJumpId": len(items) + 1}))
    elif landing is not None:
        notes.extend(_add_landing_pattern(scenario, terrain, route, landing, add, items, firmware, yaw))
    elif ending == "loiter":
        radius = loiter_radius_m(scenario.vehicle)
        add(NAV_LOITER_UNLIM, (0.0, 0.0, radius, 0.0), goal[0], goal[1], goal[2], goal_ground)
        notes.append(f"ending: unlimited loiter at the goal, radius {radius:.0f} m")
    else:
        notes.extend(_add_landing(terrain, route, goal_ground, step_m, acceptance_m, add, legs, firmware, yaw,
                                  items))
    return notes


def _closing_notes(firmware, ending, items, altitude_frame, home_ground, terrain, legs, step_m) -> list[str]:
    """What the user must know about this mission on its autopilot and in its altitude frame."""
    notes: list[str] = []
    if firmware == "px4" and ending != "land":
        notes.append(f"PX4: ending {ending!r} has no landing; PX4 1.16 refuses such a fixed-wing mission by default "
                     f"(MIS_TKO_LAND_REQ = 2, 'Landing waypoint/pattern required'): set MIS_TKO_LAND_REQ to 0 "
                     f"or use the 'land' ending")
    if firmware == "ardupilot":
        notes.append("ArduPilot: the uploaded list starts with home as item 0 (a .plan keeps it in "
                     "plannedHomePosition, a .waypoints file in row 0)")
        if any(i.command == DO_LAND_START for i in items):
            notes.append("ArduPlane will not arm with a DO_LAND_START while RTL_AUTOLAND is 0 "
                         "(AP_Arming_Plane::mission_checks): set RTL_AUTOLAND 3 to keep RTL going home as the "
                         "failsafe proof assumes (1 or 2 land through this sequence after an RTL instead)")
    if altitude_frame == "relative":
        notes.append(f"altitudes relative to home: {home_ground:.1f} m AMSL subtracted")
    elif altitude_frame == "terrain":
        notes.append(_terrain_frame_note(terrain, legs, step_m))
    return notes


def _add_landing(terrain, route, goal_ground, step_m, acceptance_m, add, legs, firmware, yaw, items) -> list[str]:
    """DO_LAND_START, an approach waypoint on the last leg, NAV_LAND under the goal.

    The approach waypoint lies on the last leg where a LANDING_GLIDE_DEG glide to the ground under
    the goal leaves it, at the leg's altitude there, so the aircraft keeps its course and slope and
    only turns the glide down (the whole glide is then judged by `flight`). A last leg too short for
    that glide makes its first waypoint the approach. ArduPilot's DO_LAND_START carries the approach
    position (as Mission Planner writes it); PX4 1.16 refuses a positioned one ("Invalid item"), so
    for PX4 it is frame 2 with zeros, as QGroundControl writes it."""
    goal, previous = route[-1], route[-2]
    east, north = east_north_m(previous, goal)
    length = math.hypot(east, north)
    if length < 1.0:
        raise MissionFileError("landing: the last leg has no horizontal length to set the approach direction")
    tan_g = math.tan(math.radians(LANDING_GLIDE_DEG))
    slope = (goal[2] - previous[2]) / length
    height = float(goal[2] - goal_ground)
    distance = height / (tan_g + slope) if tan_g + slope > 1e-6 else math.inf
    notes = []
    lower_last = 0.0  # how far the last waypoint comes down to the glide (a short last leg, PX4)
    if distance < 0.9 * length:
        lat_a, lon_a = _offset(goal[0], goal[1], -east / length * distance, -north / length * distance)
        alt_a = float(goal[2] - slope * distance)
        approach = np.array([lat_a, lon_a, alt_a])
        approach_ground = float(_ground(terrain, lat_a, lon_a)[0])
        replace_goal = True
    else:
        approach, distance, replace_goal = previous, length, False
        approach_ground = float(_ground(terrain, previous[0], previous[1])[0])
        notes.append("landing: the last leg is too short for a "
                     f"{LANDING_GLIDE_DEG:g}° glide; the glide starts at the last waypoint")
        lowered = float(goal_ground + length * tan_g)
        if firmware == "px4" and previous[2] > lowered:
            # PX4 refuses a glide steeper than FW_LND_ANG from the approach waypoint
            # (`FeasibilityChecker::checkFixedWindLandApproach`): the last waypoint comes down to the glide.
            drop = float(previous[2] - lowered)
            approach = np.array([previous[0], previous[1], lowered])
            notes.append(f"landing: the last waypoint lowered {drop:.0f} m to {lowered:.1f} m AMSL, so that PX4's "
                         f"glide from it is {LANDING_GLIDE_DEG:g}° (it refuses one steeper than FW_LND_ANG)")
            lower_last = drop
    touchdown = np.array([goal[0], goal[1], goal_ground])
    # The goal waypoint (the last item) is where the route meets the ground: the glide replaces it.
    # DO_LAND_START goes before the approach waypoint (where the last leg is too short, the route's
    # last waypoint, taken out and put back after it).
    items.pop()
    last = None if replace_goal else items.pop()
    if lower_last > 0.0:  # (only where the last waypoint was taken out: `last`)
        # the same drop in any altitude frame (AMSL, above home, above ground), and in QGC's own keys
        last.z = float(last.z) - lower_last
        if "Altitude" in last.extra:
            last.extra["Altitude"] = last.z
        if "AMSLAltAboveTerrain" in last.extra:
            last.extra["AMSLAltAboveTerrain"] = round(float(last.extra["AMSLAltAboveTerrain"]) - lower_last, 2)
    _add_land_start(add, items, firmware, approach[0], approach[1], approach[2], approach_ground)
    if last is None:
        add(NAV_WAYPOINT, (0.0, acceptance_m, 0.0, yaw), approach[0], approach[1], approach[2], approach_ground)
    else:
        last.extra["doJumpId"] = len(items) + 1
        items.append(last)
    add(NAV_LAND, (0.0, 0.0, 0.0, yaw), goal[0], goal[1], goal_ground, goal_ground)
    glide_deg = math.degrees(math.atan2(float(approach[2] - goal_ground), distance))
    notes.insert(0, f"ending: landing under the goal at {goal_ground:.1f} m AMSL; DO_LAND_START and the glide from "
                 f"{distance:.0f} m before it on the last leg, {approach[2] - goal_ground:.0f} m above the "
                 f"touchdown, glide {glide_deg:.1f}° (≤ {MAX_GLIDE_DEG:.0f}° for PX4)")
    if glide_deg > MAX_GLIDE_DEG and firmware == "px4":
        notes.append(f"WARNING: the glide of {glide_deg:.1f}° is steeper than PX4's {MAX_GLIDE_DEG:g}° FW_LND_ANG")
    legs[-1] = (previous, approach)
    legs.append((approach, touchdown))
    return notes


def _add_position(add, point, ground: float, turns: int, loiter_radius: float, acceptance_m: float, yaw) -> None:
    """A route point: NAV_LOITER_TURNS (param1 turns, param3 radius) where `turns` > 0, else NAV_WAYPOINT."""
    if turns > 0:
        add(NAV_LOITER_TURNS, (float(turns), 0.0, loiter_radius, 0.0), point[0], point[1], point[2], ground)
    else:
        add(NAV_WAYPOINT, (0.0, acceptance_m, 0.0, yaw), point[0], point[1], point[2], ground)


def _add_land_start(add, items, firmware: str, lat: float, lon: float, alt: float, ground: float) -> None:
    """DO_LAND_START: positioned for ArduPilot (as Mission Planner writes it); frame 2 with zeros for PX4,
    which refuses a positioned one ("Invalid item" in 1.16), as QGroundControl writes it."""
    if firmware == "px4":
        items.append(MissionItem(DO_LAND_START, FRAME_MISSION, (0.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, True,
                                 {"doJumpId": len(items) + 1}))
    else:
        add(DO_LAND_START, (0.0, 0.0, 0.0, 0.0), lat, lon, alt, ground)


def _add_landing_pattern(scenario, terrain, route, landing, add, items, firmware, yaw) -> list[str]:
    """DO_LAND_START, NAV_LOITER_TO_ALT at the pattern's centre (the route's last point) down to the
    approach altitude, NAV_LAND at the touchdown (see flight.LandingPattern). ArduPilot's DO_LAND_START
    carries the loiter's position (as Mission Planner writes it); PX4's is frame 2 with zeros."""
    lat_c, lon_c = float(route[-1][0]), float(route[-1][1])
    ground_c = float(_ground(terrain, lat_c, lon_c)[0])
    approach = float(landing.centre[2])
    lla = scenario.to_geodetic(np.array([landing.touchdown]))[0]
    _add_land_start(add, items, firmware, lat_c, lon_c, approach, ground_c)
    add(NAV_LOITER_TO_ALT, (0.0, landing.radius_m, 0.0, 0.0), lat_c, lon_c, approach, ground_c)
    add(NAV_LAND, (0.0, 0.0, 0.0, yaw), float(lla[0]), float(lla[1]), float(landing.touchdown[2]),
        float(landing.touchdown[2]))
    return [f"ending: landing at {lla[0]:.6f}, {lla[1]:.6f} ({landing.touchdown[2]:.1f} m AMSL) on heading "
            f"{landing.heading_deg:.0f}°: DO_LAND_START, a {landing.radius_m:.0f} m LOITER_TO_ALT "
            f"{landing.distance_m:.0f} m before the touchdown down to {approach:.0f} m AMSL "
            f"({approach - landing.touchdown[2]:.0f} m above it), "
            f"then a {landing.glide_slope_deg:g}° glide to NAV_LAND"]


def _add_return(scenario, terrain, route, home_ground, step_m, acceptance_m, add, yaw, goals=None) -> list[str]:
    """The planned return before the RTL item: the outbound route flown back, waypoint by waypoint at
    the same altitudes, so that the RTL that follows starts over home instead of flying home at
    RTL_ALTITUDE through whatever lies between. The route's legs reversed keep their clearance,
    their threat avoidance and their turn angles (climbs become dives of the same angle). The turn
    back at the goal is a NAV_LOITER_TO_ALT one loiter radius beyond it at the goal's altitude: one
    circle, then on toward the last waypoint (ArduPlane ends a loiter-to-altitude once it has turned
    and is within 5 m of its target altitude, `Plane::verify_loiter_to_alt`)."""
    vehicle = scenario.vehicle
    goal, previous = route[-1], route[-2]
    radius = loiter_radius_m(vehicle)
    lat_l, lon_l = _turnaround(terrain, goal, previous, radius, float(vehicle.min_clearance_m), step_m)
    add(NAV_LOITER_TO_ALT, (0.0, radius, 0.0, 0.0), lat_l, lon_l, float(goal[2]),
        float(_ground(terrain, lat_l, lon_l)[0]))
    back = route[-2::-1]  # W_n .. W_1, then the start
    grounds = _ground(terrain, back[:, 0], back[:, 1])
    n = len(route)
    for j, (point, ground) in enumerate(zip(back, grounds, strict=True)):
        turns = (goals or {}).get(n - 2 - j, ("", 0))[1]  # a goal's loiter again: the join is as sharp back
        _add_position(add, point, float(ground), min(turns, 1), radius, acceptance_m, yaw)
    return [f"ending: the route flown back — a turn on a {radius:.0f} m loiter beyond the goal, the {len(back) - 1} "
            f"waypoint(s) in reverse at their altitudes, the start at {route[0][2]:.0f} m AMSL "
            f"({route[0][2] - home_ground:.0f} m above home) — then RTL: the aircraft circles home at its "
            "RTL altitude"]


def _turnaround(terrain, goal, previous, radius: float, clearance_m: float, step_m: float) -> tuple[float, float]:
    """Where to centre the turn-back loiter: one radius from the goal — beyond it on the last leg's
    course if that circle and the legs to and from it keep `clearance_m` at the goal's altitude, else
    the first such direction of 45° steps to either side, else beyond."""
    east, north = east_north_m(previous, goal)
    course = math.atan2(east, north)
    ring = np.linspace(0, 2 * math.pi, 72, endpoint=False)
    for delta in (0, 45, -45, 90, -90, 135, -135, 180):
        h = course + math.radians(delta)
        lat_l, lon_l = _offset(goal[0], goal[1], radius * math.sin(h), radius * math.cos(h))
        pts = [_offset(lat_l, lon_l, radius * math.sin(a), radius * math.cos(a)) for a in ring]
        circle = _ground(terrain, [p[0] for p in pts], [p[1] for p in pts])
        centre = np.array([lat_l, lon_l, goal[2]])
        legs = [_sample_leg(terrain, goal, centre, step_m)[3:], _sample_leg(terrain, centre, previous, step_m)[3:]]
        if np.nanmax(circle) + clearance_m <= goal[2] and all(np.all(alt - g >= clearance_m) for alt, g in legs):
            return lat_l, lon_l
    return _offset(goal[0], goal[1], radius * math.sin(course), radius * math.cos(course))


def loiter_radius_m(vehicle) -> float:
    """A loiter radius the aircraft holds without its bank limit: 1.5 turn radii (a circle at exactly
    R needs the full bank all the way round, and the controller overshoots it: 50° against a 45° limit
    seen in ArduPlane SITL), at least ArduPlane's WP_LOITER_RAD default of 60 m."""
    return float(math.ceil(max(60.0, 1.5 * vehicle.turn_radius_m)))


def _bearing(a: np.ndarray, b: np.ndarray) -> float:
    east, north = east_north_m(a, b)
    return math.degrees(math.atan2(east, north)) % 360


def _takeoff_position(scenario, terrain, start, first, home_ground: float, heading_deg: float | None,
                      takeoff_alt: float):
    """lat, lon and ground of where the takeoff climb ends (see `build_mission`)."""
    from mission_planner.flight import takeoff_climb_end

    heading_deg = _bearing(start, first) if heading_deg is None else float(heading_deg)
    h = math.radians(heading_deg)
    end = takeoff_climb_end(np.array([0.0, 0.0, home_ground]), np.array([math.sin(h), math.cos(h)]),
                            takeoff_alt, scenario.vehicle)
    lat, lon = _offset(start[0], start[1], float(end[0]), float(end[1]))
    return lat, lon, float(_ground(terrain, lat, lon)[0])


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
