"""The flown path: what ArduPlane and PX4 fly for a mission, sampled at DEM resolution (SPEC.md §6).

A mission file lists positions; the aircraft does not fly the polyline between them. This module
turns a sequence of `Stop`s (home, takeoff, waypoints, loiters, a landing, an RTL) into the path the
firmware flies, each sample with the height above the DEM it must keep (`FlownPath.floor_m`). It is
the one home of that model: `checks` judges it, `plan` gates on it, `profile` draws it, and the
failsafe coverage below flies from every point of it.

How each piece is flown, from the firmware sources:

- **Takeoff** (ArduPlane `commands_logic.cpp` `Plane::verify_takeoff`; PX4
  `FixedWingModeManager::control_auto_takeoff`). ArduPlane holds the course it has at launch
  (`steer_state.hold_course_cd`) and climbs until the altitude above home exceeds the NAV_TAKEOFF
  altitude; then `next_WP_loc = prev_WP_loc = current_loc` and the next leg starts from where the
  climb ended, without cross-tracking. PX4 follows the bearing from the launch point to the takeoff
  waypoint ("followed until the clearance altitude is exceeded"), or the launch yaw when the takeoff
  waypoint is at the launch point. Both: a straight climb on the launch heading at the flight-path
  angle min(takeoff pitch, max_climb_deg) (the shallower, so the longer, climb), then a turn of the
  vehicle's radius toward the next waypoint and a straight line to it.
- **Legs** between waypoints: straight, altitude linear from waypoint to waypoint (ArduPlane
  `setup_glide_slope` / `set_offset_altitude_location`); between two terrain-frame items the
  target is the DEM under the aircraft plus the height above ground interpolated linearly
  (ArduPlane terrain following, `set_target_altitude_location` with `terrain_alt`), flown within the
  climb and sink limits with ArduPlane's look-ahead for rising ground (`terrain_following`). At each turn the
  arc of radius R = V²/(g·tan β) tangent to both legs (corner cut) is flown, and both the straight
  corner and the arc are judged.
- **Landing** (NAV_LAND). ArduPlane (`AP_Landing_Slope::setup_landing_glide_slope`): a straight
  glide from the previous waypoint's altitude to an aim point `flare_distance` before the land point
  and `aim_height` above it (LAND_FLARE_SEC 2 s, LAND_FLARE_ALT 3 m, TECS_LAND_SINK 0.25 m/s), then
  the flare to touchdown at the land point. PX4 (`FixedWingModeManager::control_auto_landing_straight`):
  level at the previous waypoint's altitude until the FW_LND_ANG (5°) glide slope to the land point
  is met, then down the slope.
- **Loiters** (NAV_LOITER_UNLIM/TURNS/TIME/TO_ALT): the leg to a loiter above climbs at most at
  max_climb_deg; then the circle of the item's radius (at least the turn radius) around the point,
  judged at the lower of the arrival and the loiter altitude; the next leg starts at the centre at
  the loiter altitude (the circle covers the exit).
- **RTL** (NAV_RETURN_TO_LAUNCH, and every failsafe): ArduPlane `Plane::do_RTL` flies straight to
  home — or to the nearest rally point where one is nearer (`AP_Rally::
  calc_best_rally_or_home_location`), at its altitude — at `RTL_ALTITUDE` above home (default
  100 m); `setup_glide_slope` for RTL "glides down slowly if
  above target altitude, but ascends more rapidly if below it": modelled as a climb at max_climb_deg
  until RTL_ALTITUDE, or a straight glide to it over the whole return, then the loiter at home at
  RTL_ALTITUDE (radius max(WP_LOITER_RAD, R)). PX4 RTL_TYPE 0 (`RtlDirect`) returns at
  max(RTL_RETURN_ALT 60 m, current altitude); it climbs before heading home, which keeps it over
  ground it has already cleared, so climbing on the way home (the model) is the lower path. It then
  loiters at home at RTL_DESCEND_ALT (30 m), judged as the approach to a landing.

**Terminal** samples are only those genuinely near the ground: from the launch until the climb-out
first reaches `min_clearance_m` above the ground under it — at the latest where the takeoff climb
ends, so the turn after it and every later leg are judged in full — and, before touchdown, the
landing glide from where it last was `min_clearance_m` above the ground. There the path must keep
min(`vertical_error_m`, half its height above the launch / touchdown point) above the DEM: the DEM's
vertical error where the aircraft is high enough for it to matter, and never a lower ground than
half the height it has. Every other sample is judged against `min_clearance_m`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

# Firmware defaults used where the mission file does not say (cited in the module docstring).
ARDUPLANE_RTL_ALTITUDE_M = 100.0  # RTL_ALTITUDE (ArduPlane Parameters.cpp)
PX4_RTL_RETURN_ALT_M = 60.0  # RTL_RETURN_ALT (PX4 navigator rtl_params.c)
PX4_RTL_DESCEND_ALT_M = 30.0  # RTL_DESCEND_ALT
ARDUPLANE_WP_LOITER_RAD_M = 60.0  # WP_LOITER_RAD
PX4_NAV_LOITER_RAD_M = 80.0  # NAV_LOITER_RAD
LAND_FLARE_SEC = 2.0  # ArduPlane LAND_FLARE_SEC
LAND_FLARE_ALT_M = 3.0  # ArduPlane LAND_FLARE_ALT
TECS_LAND_SINK_MS = 0.25  # ArduPlane TECS_LAND_SINK
PX4_FW_LND_ANG_DEG = 5.0  # PX4 FW_LND_ANG
MIN_TURN_DEG = 0.5  # heading changes below this need no turn arc
DEFAULT_RTL_ALTITUDE_M = {"ardupilot": ARDUPLANE_RTL_ALTITUDE_M, "px4": PX4_RTL_RETURN_ALT_M}

PHASES = ("cruise", "turn", "takeoff", "departure", "landing", "loiter", "rtl")
CRUISE, TURN, TAKEOFF, DEPARTURE, LANDING, LOITER, RTL = range(len(PHASES))
# Kinds of stop whose position is a corner the aircraft turns at (turn limits apply there).
CORNERS = ("waypoint",)


@dataclass
class Stop:
    """One place the aircraft is sent: `kind` is home, start, takeoff, waypoint, loiter, land or rtl;
    `xyz` frame x, y and z AMSL (for rtl: home at the RTL altitude); `leg` the route leg ending here
    (for messages); `agl_m` the height above ground of a terrain-frame item; `radius_m` a loiter's."""

    kind: str
    xyz: np.ndarray
    label: str = ""
    agl_m: float | None = None
    radius_m: float = 0.0
    item: int | None = None


@dataclass
class FlightModel:
    """What the aircraft does that the mission file does not say."""

    firmware: str = "ardupilot"
    launch_heading_deg: float | None = None  # None: the bearing to the first waypoint after the takeoff
    rtl_altitude_m: float | None = None  # above home; None: the firmware's default
    vertical_error_m: float = 10.0
    # The autopilot's parameters where known (ArduPlane names: TECS_CLMB_MAX, WP_RADIUS, NAVL1_PERIOD...):
    # the predicted track (`tracking`) flies with them instead of those the scenario's vehicle derives.
    autopilot_params: dict[str, float] | None = None

    @property
    def rtl_m(self) -> float:
        return DEFAULT_RTL_ALTITUDE_M.get(self.firmware, ARDUPLANE_RTL_ALTITUDE_M) \
            if self.rtl_altitude_m is None else float(self.rtl_altitude_m)

    @classmethod
    def of(cls, scenario, firmware: str | None = None, rtl_altitude_m: float | None = None) -> FlightModel:
        """The model for a scenario's [mission] settings (overridden by the arguments given)."""
        ms = scenario.mission
        return cls(firmware=firmware or ms.firmware, launch_heading_deg=ms.takeoff_heading_deg,
                   rtl_altitude_m=ms.rtl_altitude_m if rtl_altitude_m is None else rtl_altitude_m,
                   vertical_error_m=scenario.vertical_error_m)

    @classmethod
    def for_mission(cls, scenario, mission, firmware: str | None = None,
                    rtl_altitude_m: float | None = None) -> FlightModel:
        """The model for flying `mission`: its own firmware where the file names one (else the
        scenario's), unless `firmware` is given."""
        known = mission.firmware if mission.firmware in DEFAULT_RTL_ALTITUDE_M else None
        return cls.of(scenario, firmware=firmware or known, rtl_altitude_m=rtl_altitude_m)


@dataclass
class FlownPath:
    """Samples (n) of the flown path: frame x, y, z AMSL, the DEM under them (NaN on voids/outside),
    horizontal distance along the path, the route leg and phase of each sample, the height it must
    keep above the DEM, and whether it is terminal."""

    xyz: np.ndarray
    ground_m: np.ndarray
    distance_m: np.ndarray
    leg: np.ndarray
    phase: np.ndarray
    floor_m: np.ndarray
    terminal: np.ndarray
    stop_distance_m: np.ndarray  # distance along the path where each stop is reached
    notes: list[str] = field(default_factory=list)
    following: np.ndarray | None = None  # samples flown by terrain following (terrain-frame legs)
    piece: np.ndarray | None = None  # which contiguous piece (a leg, a turn arc, a circle) each sample is on

    def segments(self) -> np.ndarray:
        """Boolean (n − 1,): sample i → i + 1 is a stretch actually flown (within one piece, or from one
        piece's end to the next piece's start where they meet); False across the jumps between the legs
        and the turn arcs listed after them."""
        if len(self.xyz) < 2:
            return np.zeros(0, bool)
        if self.piece is None:
            return np.ones(len(self.xyz) - 1, bool)
        same = self.piece[1:] == self.piece[:-1]
        gap = np.linalg.norm(np.diff(self.xyz, axis=0), axis=1)
        return same | ((self.piece[1:] == self.piece[:-1] + 1) & (gap < 1.0))

    @property
    def clearance_m(self) -> np.ndarray:
        return self.xyz[:, 2] - self.ground_m

    def terminal_segments(self, to_geodetic) -> list[dict[str, Any]]:
        """Each contiguous terminal stretch: phase, length, lowest clearance and the floor there."""
        out = []
        idx = np.flatnonzero(self.terminal)
        if idx.size == 0:
            return out
        breaks = np.flatnonzero(np.diff(idx) > 1)
        for run in np.split(idx, breaks + 1):
            c = self.clearance_m[run]
            k = run[int(np.nanargmin(c))] if np.isfinite(c).any() else run[0]
            lat, lon = to_geodetic(self.xyz[k, 0], self.xyz[k, 1])
            out.append({"phase": PHASES[int(self.phase[run[0]])], "leg": int(self.leg[run[0]]),
                        "length_m": round(float(self.distance_m[run[-1]] - self.distance_m[run[0]]), 1),
                        "min_clearance_m": _round(self.clearance_m[k]), "floor_m": _round(self.floor_m[k]),
                        "lat": round(lat, 7), "lon": round(lon, 7)})
        return out


def _round(v) -> float | None:
    v = float(v)
    return round(v, 2) if math.isfinite(v) else None


# --------------------------------------------------------------------------------------------------
def turn_angles_deg(points: np.ndarray) -> np.ndarray:
    """Horizontal heading change at each point of a polyline (0 at the ends and at vertical legs)."""
    n = len(points)
    theta = np.zeros(n)
    if n > 2:
        d = np.diff(points[:, :2], axis=0)
        a, b = d[:-1], d[1:]
        cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
        dot = (a * b).sum(axis=1)
        t = np.abs(np.degrees(np.arctan2(cross, dot)))
        horiz = np.hypot(d[:, 0], d[:, 1])
        t[(horiz[:-1] == 0) | (horiz[1:] == 0)] = 0.0
        theta[1:-1] = t
    return theta


def turn_room_m(points: np.ndarray, corner: np.ndarray, theta_deg: np.ndarray, i: int) -> float:
    """Straight length the turn at point i may use on each side: a whole adjoining leg where its other
    end has no turn (an end, a non-corner stop, or a heading change below MIN_TURN_DEG), else half."""
    horiz = np.hypot(*np.diff(points[:, :2], axis=0).T)
    n = len(points)

    def side(leg: int, other: int) -> float:
        whole = other in (0, n - 1) or not corner[other] or theta_deg[other] < MIN_TURN_DEG
        return float(horiz[leg]) if whole else float(horiz[leg]) / 2

    return min(side(i - 1, i - 1), side(i, i + 1))


def turn_arc(prev: np.ndarray, wp: np.ndarray, nxt: np.ndarray, theta_deg: float, radius: float,
             room: float, step_m: float) -> np.ndarray | None:
    """Points (n, 3) of the turn arc at `wp`: radius R tangent to both legs at R·tan(θ/2) from `wp`
    (clamped to `room`, shrinking the radius), altitude blended between the two tangent points."""
    half = math.radians(min(theta_deg, 179.0)) / 2
    tan_half = math.tan(half)
    if tan_half <= 0:
        return None
    dist = min(radius * tan_half, room)
    r = dist / tan_half
    l_in = max(float(np.linalg.norm(wp[:2] - prev[:2])), 1e-9)
    l_out = max(float(np.linalg.norm(nxt[:2] - wp[:2])), 1e-9)
    u_in = (wp[:2] - prev[:2]) / l_in
    u_out = (nxt[:2] - wp[:2]) / l_out
    t_in = wp[:2] - dist * u_in
    t_out = wp[:2] + dist * u_out
    z_in = wp[2] + (prev[2] - wp[2]) * dist / l_in
    z_out = wp[2] + (nxt[2] - wp[2]) * dist / l_out
    left = u_in[0] * u_out[1] - u_in[1] * u_out[0] > 0
    normal = np.array([-u_in[1], u_in[0]]) if left else np.array([u_in[1], -u_in[0]])
    centre = t_in + r * normal
    sweep = 2 * half * (1 if left else -1)
    start_angle = math.atan2(t_in[1] - centre[1], t_in[0] - centre[0])
    count = max(3, int(math.ceil(abs(sweep) * r / step_m)) + 1)
    f = np.linspace(0.0, 1.0, count)
    ang = start_angle + f * sweep
    xy = centre + r * np.column_stack([np.cos(ang), np.sin(ang)])
    xy[-1] = t_out
    return np.column_stack([xy, z_in + f * (z_out - z_in)])


def _line(a: np.ndarray, b: np.ndarray, step: float) -> np.ndarray:
    """Points from a to b (both included) about `step` apart horizontally; altitude linear."""
    horiz = float(np.hypot(*(b[:2] - a[:2])))
    t = np.linspace(0.0, 1.0, max(2, int(math.ceil(horiz / step)) + 1))
    return a + t[:, None] * (b - a)


def _grounds(terrain, lines: list[np.ndarray]) -> list[np.ndarray]:
    """The ground (NaN off the DEM or on nodata) under the points of each of `lines`, read in one call."""
    if not lines:
        return []
    xy = np.concatenate([q[:, :2] for q in lines])
    g = np.asarray(terrain.elevation(xy[:, 0], xy[:, 1], strict=False), dtype=float)
    return np.split(g, np.cumsum([len(q) for q in lines])[:-1])


def _circle(centre: np.ndarray, radius: float, z: float, step: float) -> np.ndarray:
    count = max(8, int(math.ceil(2 * math.pi * radius / step)) + 1)
    ang = np.linspace(0.0, 2 * math.pi, count)
    return np.column_stack([centre[0] + radius * np.cos(ang), centre[1] + radius * np.sin(ang),
                            np.full(count, z)])


def departure(p: np.ndarray, heading: np.ndarray, target: np.ndarray, radius: float,
              step: float) -> np.ndarray:
    """From `p` (x, y, z) flying along the unit `heading`: the turn of `radius` toward `target` until
    it points at it, then the straight line to it; altitude linear along the way (ArduPlane's first
    leg after the takeoff). A target inside the turn circle is flown to straight."""
    to = target[:2] - p[:2]
    left = heading[0] * to[1] - heading[1] * to[0] > 0
    normal = np.array([-heading[1], heading[0]]) if left else np.array([heading[1], -heading[0]])
    centre = p[:2] + radius * normal
    d = float(np.hypot(*(target[:2] - centre)))
    if d <= radius * 1.0001 or float(np.dot(heading, to)) >= float(np.hypot(*to)) * math.cos(math.radians(0.5)):
        return _line(p, target, step)
    phi = math.atan2(target[1] - centre[1], target[0] - centre[0])
    beta = math.acos(radius / d)
    a0 = math.atan2(p[1] - centre[1], p[0] - centre[0])
    a1 = phi - beta if left else phi + beta
    sweep = (a1 - a0) % (2 * math.pi) if left else -((a0 - a1) % (2 * math.pi))
    count = max(3, int(math.ceil(abs(sweep) * radius / step)) + 1)
    ang = a0 + np.linspace(0.0, 1.0, count) * sweep
    arc = centre + radius * np.column_stack([np.cos(ang), np.sin(ang)])
    tangent = arc[-1]
    straight_n = max(2, int(math.ceil(float(np.hypot(*(target[:2] - tangent))) / step)) + 1)
    t = np.linspace(0.0, 1.0, straight_n)[1:]
    line = tangent + t[:, None] * (target[:2] - tangent)
    xy = np.vstack([arc, line])
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    z = p[2] + (target[2] - p[2]) * (s / s[-1] if s[-1] > 0 else 0.0)
    return np.column_stack([xy, z])


def rtl_path(start: np.ndarray, home: np.ndarray, z_rtl: float, climb_deg: float, step: float) -> np.ndarray:
    """The straight return from `start` to `home` (x, y) at RTL altitude `z_rtl` (AMSL): climbing at
    `climb_deg` until z_rtl when below it, gliding straight down to it over the return when above."""
    pts = _line(np.array([start[0], start[1], 0.0]), np.array([home[0], home[1], 0.0]), step)
    s = np.hypot(pts[:, 0] - start[0], pts[:, 1] - start[1])
    pts[:, 2] = _rtl_z(start[2], z_rtl, s, s[-1], math.tan(math.radians(climb_deg)))
    return pts


def _rtl_z(z0, z_rtl, s, s_end, tan_climb):
    """Altitude at distance s along a straight RTL from altitude z0 (the return s_end long, to z_rtl):
    climbing at tan_climb until z_rtl when below it, gliding straight down to it when above. Element by
    element: scalars or per-point arrays."""
    frac = np.divide(s, s_end, out=np.ones_like(s), where=s_end > 0)
    return np.where(z0 <= z_rtl, np.minimum(z_rtl, z0 + s * tan_climb), z0 + (z_rtl - z0) * frac)


def _along(starts: np.ndarray, polylines: list[np.ndarray]):
    """Polylines from each start, flattened: per point the start it belongs to and its horizontal distance
    from it; per polyline its first point and its point count."""
    counts = np.array([len(q) for q in polylines])
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    pts = np.concatenate(polylines)
    own = np.repeat(np.arange(len(starts)), counts)
    return own, first, counts, np.hypot(pts[:, 0] - starts[own, 0], pts[:, 1] - starts[own, 1])


# --------------------------------------------------------------------------------------------------
def flown_path(scenario, stops: list[Stop], model: FlightModel | None = None) -> FlownPath:
    """The path flown through `stops` (see the module docstring), sampled at the DEM's resolution."""
    model = model or FlightModel()
    v = scenario.vehicle
    terrain = scenario.terrain
    step = float(terrain.resolution_m)
    radius = v.turn_radius_m
    pieces: list[tuple[np.ndarray, int, int, np.ndarray | None]] = []  # points, phase, leg, agl or None
    notes: list[str] = []
    # The route polyline (what turn/climb limits are judged on): every stop but the RTL.
    route = [s for s in stops if s.kind != "rtl"]
    pts = np.array([s.xyz for s in route], dtype=float)
    corner = np.array([s.kind in CORNERS for s in route])
    theta = turn_angles_deg(pts)
    home = stops[0].xyz
    launch_z = float(home[2])
    stop_at: list[int] = [0]  # sample count at which each route stop is reached
    count = [0]  # samples in `pieces` so far (a running total: summing them per stop was quadratic)

    def add(p: np.ndarray, phase: int, leg: int, agl: np.ndarray | None = None) -> None:
        pieces.append((p, phase, leg, agl))
        count[0] += len(p)

    k = 1
    while k < len(route):
        a, b = route[k - 1], route[k]
        if b.kind == "takeoff" and a.kind == "home":
            # `b.xyz` is where the climb ends (`takeoff_climb_end`); the climb runs straight there.
            add(_line(a.xyz, b.xyz, step), TAKEOFF, k)
            stop_at.append(count[0])
            if k + 1 < len(route) and float(np.hypot(*(b.xyz[:2] - a.xyz[:2]))) > 0:
                heading = (b.xyz[:2] - a.xyz[:2]) / float(np.hypot(*(b.xyz[:2] - a.xyz[:2])))
                add(departure(b.xyz, heading, route[k + 1].xyz, radius, step), DEPARTURE, k + 1)
                stop_at.append(count[0])
                k += 2
                continue
            k += 1
            continue
        if b.kind == "land":
            add(_landing(a.xyz, b.xyz, model, v, step), LANDING, k)
        elif a.agl_m is not None and b.agl_m is not None:
            line = _line(a.xyz, b.xyz, step)
            add(line, CRUISE, k, a.agl_m + np.linspace(0.0, 1.0, len(line)) * (b.agl_m - a.agl_m))
        elif b.kind == "loiter" and b.xyz[2] > a.xyz[2]:
            # To a loiter above: the glide-slope target climbs linearly, the aircraft at most at
            # max_climb_deg; it circles up to the rest (ArduPlane LOITER_TO_ALT).
            line = _line(a.xyz, b.xyz, step)
            s_h = np.hypot(line[:, 0] - a.xyz[0], line[:, 1] - a.xyz[1])
            line[:, 2] = np.minimum(line[:, 2], a.xyz[2] + s_h * math.tan(math.radians(v.climb_limit_deg)))
            add(line, CRUISE, k)
        else:
            add(_line(a.xyz, b.xyz, step), CRUISE, k)
        if b.kind == "loiter":
            r = max(b.radius_m, radius)
            arrival = float(pieces[-1][0][-1, 2])
            circle = _circle(b.xyz, r, min(arrival, float(b.xyz[2])), step)
            add(circle, LOITER, k, None if b.agl_m is None else np.full(len(circle), b.agl_m))
        stop_at.append(count[0])
        k += 1

    # Turn arcs at the corners (flown instead of the corner; both are judged).
    arcs = []
    for i in range(1, len(route) - 1):
        if not corner[i] or theta[i] < MIN_TURN_DEG:
            continue
        arc = turn_arc(pts[i - 1], pts[i], pts[i + 1], theta[i], radius, turn_room_m(pts, corner, theta, i), step)
        if arc is not None:
            arcs.append((arc, i))

    rtl = [s for s in stops if s.kind == "rtl"]
    if rtl:
        last = route[-1].xyz
        ret = rtl_path(last, home, float(rtl[0].xyz[2]), v.climb_limit_deg, step)
        add(ret, RTL, len(route))
        if model.firmware == "px4":
            z_home_loiter = launch_z + PX4_RTL_DESCEND_ALT_M
            add(_circle(home, max(PX4_NAV_LOITER_RAD_M, radius), z_home_loiter, step), LANDING, len(route))
            notes.append(f"RTL (PX4 RTL_TYPE 0): home at {rtl[0].xyz[2]:.0f} m AMSL, then a loiter at "
                         f"RTL_DESCEND_ALT {PX4_RTL_DESCEND_ALT_M:g} m above home")
        else:
            add(_circle(home, max(ARDUPLANE_WP_LOITER_RAD_M, radius), float(rtl[0].xyz[2]), step), RTL,
                len(route))
            notes.append(f"RTL: straight home at RTL_ALTITUDE {rtl[0].xyz[2] - launch_z:.0f} m above home "
                         f"({rtl[0].xyz[2]:.0f} m AMSL), then a loiter there")

    return _assemble(scenario, pieces, arcs, stop_at, launch_z, model, notes, len(route))


def launch_heading(home: np.ndarray, takeoff: np.ndarray, nxt: np.ndarray | None,
                   model: FlightModel) -> np.ndarray:
    """Unit vector (east, north) of the launch course: toward the NAV_TAKEOFF item's position when it
    is more than 10 m from home (PX4 follows that bearing; for ArduPlane, which ignores the position
    and holds the course it is launched on, this project writes the launch heading there), else the
    model's `launch_heading_deg`, else the bearing from home to the next position."""
    d = takeoff[:2] - home[:2]
    if float(np.hypot(*d)) > 10.0:
        return d / float(np.hypot(*d))
    if model.launch_heading_deg is not None:
        h = math.radians(model.launch_heading_deg)
        return np.array([math.sin(h), math.cos(h)])
    if nxt is not None:
        d = nxt[:2] - home[:2]
        if float(np.hypot(*d)) > 1.0:
            return d / float(np.hypot(*d))
    return np.array([0.0, 1.0])


def takeoff_climb_end(home: np.ndarray, heading: np.ndarray, altitude_m: float, vehicle) -> np.ndarray:
    """Where the takeoff climb from `home` (on the ground) on `heading` reaches `altitude_m` AMSL: the
    flight-path angle is min(takeoff_pitch_deg, max_climb_deg), the shallower and so longer climb — or the
    airframe's measured climb-out (`takeoff_climb_deg`) where that is shallower still."""
    pitch = vehicle.takeoff_pitch_deg if vehicle.takeoff_pitch_deg > 0 else vehicle.climb_limit_deg
    measured = vehicle.takeoff_climb_deg or 90.0
    climb = math.radians(min(pitch, vehicle.climb_limit_deg, measured))
    run = max(0.0, float(altitude_m - home[2])) / math.tan(climb)
    return np.array([home[0] + heading[0] * run, home[1] + heading[1] * run, float(altitude_m)])


def _landing(a: np.ndarray, land: np.ndarray, model: FlightModel, v, step: float) -> np.ndarray:
    """The approach from the previous stop `a` to touchdown at `land` (see the module docstring)."""
    pts = _line(a, land, step)
    total = float(np.hypot(*(land[:2] - a[:2])))
    s = np.hypot(pts[:, 0] - a[0], pts[:, 1] - a[1])
    remaining = total - s
    if model.firmware == "px4":
        pts[:, 2] = np.minimum(a[2], land[2] + remaining * math.tan(math.radians(PX4_FW_LND_ANG_DEG)))
        return pts
    # ArduPlane AP_Landing_Slope::setup_landing_glide_slope: aim point and flare distance.
    sink_height = float(a[2] - land[2])
    speed = max(v.airspeed_ms, 0.5)
    sink_rate = sink_height / max(total / speed, 0.5)
    aim = LAND_FLARE_SEC * sink_rate
    if aim <= 0:
        aim = LAND_FLARE_ALT_M
    aim = min(aim, 2 * LAND_FLARE_ALT_M)
    flare_distance = min(speed * aim / TECS_LAND_SINK_MS, total / 2)
    s_aim = total - flare_distance
    z_aim = land[2] + aim
    glide = a[2] + (z_aim - a[2]) * np.clip(s / max(s_aim, 1e-9), 0.0, 1.0)
    flare = z_aim + (land[2] - z_aim) * np.clip((s - s_aim) / max(flare_distance, 1e-9), 0.0, 1.0)
    pts[:, 2] = np.where(s <= s_aim, glide, flare)
    return pts


def exact_minimum_points(terrain, p: np.ndarray) -> np.ndarray:
    """`p` (n, 3) with points added on each chord where its clearance over the bilinear DEM can be
    least: where the chord crosses a row or a column of the DEM's posts and, between two crossings
    (where the ground along a straight chord is a quadratic and the altitude linear), at the
    clearance's vertex. The minimum clearance over these points is the chord's exact minimum (to the
    accuracy of the frame-to-pixel map), not a sample of it.

    Every chord at once (a climb-out's spiral or a long route has thousands; the launch search of
    `choose_takeoff` asks for thousands of paths): on each chord the crossings t = (m − q0) / (q1 − q0) of
    the integer columns and rows m strictly between its ends' pixel coordinates q0, q1 (an end off the DEM,
    q < 0, gives none on that axis), with t = 0 and 1, sorted and without repeats; the midpoint of each
    interval between two of them, to find the quadratic's vertex from three values; and the vertex where it
    lies inside the interval. Returned: every chord's start, its crossings, midpoints and vertices inside
    (0, 1) in order of t, and the last point."""
    if len(p) < 2:
        return p
    if not hasattr(terrain, "pixel"):
        return p
    p = np.asarray(p, dtype=float)
    nc = len(p) - 1
    col, row = terrain.pixel(p[:, 0], p[:, 1])
    chords, cuts = [np.arange(nc), np.arange(nc)], [np.zeros(nc), np.ones(nc)]
    for q in (col, row):
        q0, q1 = q[:-1], q[1:]
        ok = (q0 >= 0) & (q1 >= 0) & (q0 != q1)
        lo, hi = np.minimum(q0, q1), np.maximum(q0, q1)
        first = np.where(ok, np.floor(lo) + 1, 0.0)
        count = np.where(ok, np.maximum(np.ceil(hi) - first, 0.0), 0.0).astype(np.int64)
        k = np.repeat(np.arange(nc), count)
        m = first[k] + (np.arange(k.size) - np.repeat(np.cumsum(count) - count, count))
        chords.append(k)
        cuts.append((m - q0[k]) / (q1[k] - q0[k]))
    chord, t = np.concatenate(chords), np.concatenate(cuts)
    order = np.lexsort((t, chord))
    chord, t = chord[order], t[order]
    fresh = np.ones(t.size, dtype=bool)
    fresh[1:] = (chord[1:] != chord[:-1]) | (t[1:] != t[:-1])
    chord, t = chord[fresh], t[fresh]
    # Interval j of a chord runs from cut j to cut j + 1 (both on that chord).
    inner = np.flatnonzero(chord[:-1] == chord[1:])
    mid = 0.5 * (t[inner] + t[inner + 1])
    tt = np.concatenate([t, mid])
    kk = np.concatenate([chord, chord[inner]])
    q = p[kk] + tt[:, None] * (p[kk + 1] - p[kk])
    clr = q[:, 2] - np.asarray(terrain.elevation(q[:, 0], q[:, 1], strict=False), dtype=float)
    ya, yb, ym = clr[inner], clr[inner + 1], clr[t.size:]
    d2 = ya - 2 * ym + yb
    with np.errstate(invalid="ignore", divide="ignore"):
        curved = np.isfinite(d2) & (d2 > 1e-12)
        h = 0.5 * (t[inner + 1] - t[inner])
        vert = mid + h * (ya - yb) / (2 * np.where(curved, d2, 1.0))
    vertex = curved & (t[inner] < vert) & (vert < t[inner + 1])
    keep = (tt > 0) & (tt < 1)
    chord = np.concatenate([kk[keep], chord[inner][vertex], np.arange(nc)])
    tt = np.concatenate([tt[keep], vert[vertex], np.zeros(nc)])
    order = np.lexsort((tt, chord))
    chord, tt = chord[order], tt[order]
    out = p[chord] + tt[:, None] * (p[chord + 1] - p[chord])
    return np.vstack([out, p[-1:]])


def leading_run_below(clearance: np.ndarray, d_safe: float) -> int:
    """How many samples, from the first, are below `d_safe` above the DEM before one is not (NaN
    counts as below): the near-ground run of a climb-out, or of a landing read backwards."""
    low = np.nan_to_num(np.asarray(clearance, float), nan=-np.inf) < d_safe
    stop = np.flatnonzero(~low)
    return int(stop[0]) if stop.size else int(low.size)


def _runs(mask: np.ndarray) -> list[np.ndarray]:
    """Index runs of consecutive True values."""
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return []
    return np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)


def terrain_following(target: np.ndarray, distance_m: np.ndarray, vehicle) -> np.ndarray:
    """The altitude flown when tracking `target` (ground + height above ground) along a path:
    ArduPlane looks ahead for rising ground (`Plane::lookahead_adjustment`, TERRAIN_LOOKAHD) and
    climbs early, at most at max_climb_deg; it sinks at most at max_dive_deg. Modelled as the lowest
    profile within those angles that is never below the target ahead, starting at the target: where
    the ground rises too steeply right from the start the flown altitude falls below the target."""
    target = np.where(np.isfinite(target), target, -np.inf)
    ds = np.abs(np.diff(distance_m))
    up = ds * math.tan(math.radians(vehicle.climb_limit_deg))
    down = ds * math.tan(math.radians(vehicle.dive_limit_deg))
    need = target.copy()
    for i in range(len(need) - 2, -1, -1):  # climb early for what lies ahead
        need[i] = max(need[i], need[i + 1] - up[i])
    z = np.empty_like(need)
    z[0] = target[0]
    for i in range(1, len(z)):
        z[i] = min(max(need[i], z[i - 1] - down[i - 1]), z[i - 1] + up[i - 1])
    return z


def _assemble(scenario, pieces, arcs, stop_at, launch_z: float, model: FlightModel, notes,
              n_route: int) -> FlownPath:
    """Concatenate pieces (and arcs), read the DEM under them, and set each sample's floor."""
    v = scenario.vehicle
    terrain = scenario.terrain
    # Exact clearance minima along every chord (terrain-following pieces keep their samples: their
    # clearance is the interpolated height above ground, linear along the chord).
    count0 = [len(pc[0]) for pc in pieces]
    pieces = [(exact_minimum_points(terrain, pc[0]), pc[1], pc[2], None) if pc[3] is None else pc for pc in pieces]
    grown = np.cumsum([0] + [len(pc[0]) for pc in pieces])
    starts = np.cumsum([0] + count0)
    known = set(starts.tolist())
    stop_at = [int(grown[np.searchsorted(starts, n, side="left")]) if n in known else n for n in stop_at]
    arcs = [(exact_minimum_points(terrain, a), i) for a, i in arcs]
    xyz = np.vstack([p[0] for p in pieces]) if pieces else np.zeros((0, 3))
    phase = np.concatenate([np.full(len(p[0]), p[1]) for p in pieces]) if pieces else np.zeros(0, int)
    leg = np.concatenate([np.full(len(p[0]), p[2]) for p in pieces]) if pieces else np.zeros(0, int)
    agl = np.concatenate([p[3] if p[3] is not None else np.full(len(p[0]), np.nan) for p in pieces]) \
        if pieces else np.zeros(0)
    piece = np.concatenate([np.full(len(p[0]), k) for k, p in enumerate(pieces)]) if pieces else np.zeros(0, int)
    seg = np.hypot(*np.diff(xyz[:, :2], axis=0).T) if len(xyz) > 1 else np.zeros(0)
    distance = np.concatenate([[0.0], np.cumsum(seg)]) if len(xyz) else np.zeros(0)
    stop_distance = distance[np.clip(np.asarray(stop_at) - 1, 0, max(len(xyz) - 1, 0))] if len(xyz) else \
        np.zeros(len(stop_at))
    if arcs:
        # Arcs sit at the distance of their corner (for plots); they are judged like any sample.
        arc_xyz = np.vstack([a for a, _ in arcs])
        arc_leg = np.concatenate([np.full(len(a), i) for a, i in arcs])
        arc_d = np.concatenate([np.full(len(a), stop_distance[i]) for a, i in arcs])
        xyz = np.vstack([xyz, arc_xyz])
        phase = np.concatenate([phase, np.full(len(arc_xyz), TURN)])
        leg = np.concatenate([leg, arc_leg])
        agl = np.concatenate([agl, np.full(len(arc_xyz), np.nan)])
        distance = np.concatenate([distance, arc_d])
        piece = np.concatenate([piece] + [np.full(len(a), len(pieces) + 1 + j) for j, (a, _) in enumerate(arcs)])
    ground = np.asarray(terrain.elevation(xyz[:, 0], xyz[:, 1], strict=False), dtype=float) if len(xyz) \
        else np.zeros(0)
    follow = np.isfinite(agl)
    if follow.any():
        xyz = xyz.copy()
        for run in _runs(follow):
            xyz[run, 2] = terrain_following(ground[run] + agl[run], distance[run], v)
    clearance = xyz[:, 2] - ground
    floor = np.full(len(xyz), float(v.min_clearance_m))
    terminal = np.zeros(len(xyz), bool)
    d_safe = float(v.min_clearance_m)
    err = float(model.vertical_error_m)

    def near_ground(idx: np.ndarray) -> np.ndarray:
        return idx[: leading_run_below(clearance[idx], d_safe)]

    main = np.flatnonzero(phase != TURN)
    takeoff = main[phase[main] == TAKEOFF]  # the climb itself: the turn after it is never terminal
    if takeoff.size:
        head = near_ground(takeoff)
        terminal[head] = True
        floor[head] = np.clip(np.minimum(err, 0.5 * (xyz[head, 2] - launch_z)), 0.0, None)
    for piece_leg in np.unique(leg[main][phase[main] == LANDING]):
        idx = main[(phase[main] == LANDING) & (leg[main] == piece_leg)]
        # The touchdown (a NAV_LAND's last sample), or home for PX4's loiter before landing there after
        # an RTL (the piece after the route's last leg). A NAV_LAND away from home is judged against its
        # own touchdown, higher or lower than the launch.
        z_ref = float(xyz[idx[-1], 2]) if piece_leg < n_route else min(float(xyz[idx[-1], 2]), launch_z)
        tail = near_ground(idx[::-1])[::-1]
        terminal[tail] = True
        floor[tail] = np.clip(np.minimum(err, 0.5 * (xyz[tail, 2] - z_ref)), 0.0, None)
    return FlownPath(xyz, ground, distance, leg, phase, floor, terminal, stop_distance, notes, follow, piece)


# --------------------------------------------------------------------------------------------------
@dataclass
class FailsafeCoverage:
    """Link-loss RTL from every point of the route: the share of the route length from which the
    return keeps `min_clearance_m`, the RTL altitude (above home) that makes the straight return
    home 100 % (None where no altitude can: the climb from there is too steep for the terrain
    ahead), the rally points used, and the first unsafe starting point."""

    rtl_altitude_m: float
    share_safe: float
    needed_rtl_altitude_m: float | None
    points: int
    unsafe_from: tuple[float, float] | None
    climb_limited: int
    rally_points: int = 0
    starts: np.ndarray | None = None  # (points, 3) frame positions the RTL was flown from
    safe: np.ndarray | None = None  # per start
    need_m: np.ndarray | None = None  # per start: the RTL altitude AMSL its straight return home needs
    limited: np.ndarray | None = None  # per start: no RTL altitude makes the return home safe

    def rtl_altitude_for_coverable(self, home_alt_m: float) -> float | None:
        """The RTL altitude above home that makes every start that any altitude can cover safe."""
        if self.need_m is None or self.limited is None or self.limited.all():
            return None
        return max(0.0, float(np.max(self.need_m[~self.limited])) - home_alt_m)

    def to_dict(self) -> dict[str, Any]:
        return {"rtl_altitude_m": round(self.rtl_altitude_m, 1), "share_safe": round(self.share_safe, 4),
                "needed_rtl_altitude_m": None if self.needed_rtl_altitude_m is None
                else round(self.needed_rtl_altitude_m, 1),
                "points": self.points, "climb_limited_points": self.climb_limited,
                "rally_points": self.rally_points,
                "first_unsafe_lat": None if self.unsafe_from is None else round(self.unsafe_from[0], 7),
                "first_unsafe_lon": None if self.unsafe_from is None else round(self.unsafe_from[1], 7)}


def loiter_floor_m(scenario, centre: np.ndarray, radius: float) -> float:
    """The lowest altitude AMSL at which a loiter circle around `centre` keeps min_clearance_m."""
    ring = _circle(centre, radius, 0.0, float(scenario.terrain.resolution_m))
    ground = np.asarray(scenario.terrain.elevation(ring[:, 0], ring[:, 1], strict=False), dtype=float)
    if not np.isfinite(ground).any():  # the circle lies off the DEM: no altitude is proven safe there
        return math.inf
    return float(np.nanmax(ground)) + float(scenario.vehicle.min_clearance_m)


@dataclass
class LandingPattern:
    """A fixed-wing landing as QGroundControl's fixed-wing landing pattern writes it (and ArduPlane and
    PX4 fly it): DO_LAND_START, a NAV_LOITER_TO_ALT whose centre lies on the approach line `distance_m`
    before the touchdown, descending on the circle to the approach altitude, then NAV_LAND. The
    aircraft leaves the circle on the tangent toward the touchdown (ArduPlane `verify_loiter_to_alt` →
    `verify_loiter_heading`; PX4 `FixedWingModeManager` lines up from the loiter exit), so the glide
    runs from that tangent point: the centre is placed at sqrt(glide run² + R²) so the glide itself has
    the slope asked for."""

    touchdown: np.ndarray  # frame x, y, ground
    centre: np.ndarray  # loiter centre x, y, approach altitude AMSL
    radius_m: float
    heading_deg: float
    glide_slope_deg: float
    distance_m: float


def landing_pattern(scenario, landing: dict, radius_m: float) -> LandingPattern:
    """The pattern for a [mission] landing (scenario._landing); MissionPlannerError where its loiter
    cannot keep min_clearance_m at the approach altitude."""
    from mission_planner.errors import MissionPlannerError

    x, y = (float(np.ravel(v)[0]) for v in scenario.frame.to_local(np.array([landing["lat"]]),
                                                                    np.array([landing["lon"]])))
    ground = float(scenario.terrain.elevation(np.array([x]), np.array([y]))[0])
    h = math.radians(landing["heading_deg"])
    u = np.array([math.sin(h), math.cos(h)])
    approach = ground + landing["approach_agl_m"]
    run = landing["approach_agl_m"] / math.tan(math.radians(landing["glide_slope_deg"]))
    distance = math.hypot(run, radius_m)
    centre = np.array([x - u[0] * distance, y - u[1] * distance, approach])
    floor = loiter_floor_m(scenario, centre, radius_m)
    if floor > approach + 1e-6:
        raise MissionPlannerError(
            f"landing at {landing['lat']:.6f}, {landing['lon']:.6f} heading {landing['heading_deg']:g}°: the approach "
            f"loiter {distance:.0f} m before the touchdown needs {floor:.0f} m AMSL to keep min_clearance_m, above the "
            f"approach altitude {approach:.0f} m ({landing['approach_agl_m']:g} m over the touchdown): raise "
            "approach_agl_m, steepen glide_slope_deg, or land on another heading")
    return LandingPattern(np.array([x, y, ground]), centre, float(radius_m), float(landing["heading_deg"]),
                          float(landing["glide_slope_deg"]), float(distance))


def return_is_safe(scenario, start: np.ndarray, dest: np.ndarray, radius: float,
                   loiter_floor: float | None = None) -> bool:
    """The RTL from `start` to `dest` (x, y, altitude AMSL; `rtl_path`) and the loiter there keep
    min_clearance_m everywhere (`loiter_floor`: `loiter_floor_m` at `dest`, when known)."""
    step = float(scenario.terrain.resolution_m)
    line = _line(np.array([start[0], start[1], 0.0]), np.array([dest[0], dest[1], 0.0]), step)  # rtl_path's points
    ground = np.asarray(scenario.terrain.elevation(line[:, 0], line[:, 1], strict=False), dtype=float)
    floor = loiter_floor_m(scenario, dest, radius) if loiter_floor is None else loiter_floor
    return bool(_returns_safe(scenario, np.asarray(start, dtype=float)[None], np.array([float(dest[2])]),
                              np.array([floor]), [line], [ground])[0])


def _returns_safe(scenario, starts: np.ndarray, z_rtl: np.ndarray, floors: np.ndarray, returns: list[np.ndarray],
                  grounds: list[np.ndarray]) -> np.ndarray:
    """Per start: its straight RTL over `returns[j]` (the return's points, `_line` to the destination) to
    altitude z_rtl[j] keeps min_clearance_m above `grounds[j]` (NaN off the DEM: unsafe), and it arrives at or
    above floors[j] (`loiter_floor_m` there). All starts at once, `rtl_path`'s altitudes point by point."""
    v = scenario.vehicle
    own, first, counts, s = _along(starts, returns)
    last = first + counts - 1
    z = _rtl_z(starts[own, 2], z_rtl[own], s, s[last][own], math.tan(math.radians(v.climb_limit_deg)))
    clear = np.nan_to_num(z - np.concatenate(grounds), nan=-np.inf) >= v.min_clearance_m - 1e-3
    return np.logical_and.reduceat(clear, first) & (np.minimum(z[last], z_rtl) >= floors - 1e-3)


def failsafe_coverage(scenario, path: FlownPath, home: np.ndarray, model: FlightModel,
                      rally: np.ndarray | None = None, spacing_m: float = 200.0) -> FailsafeCoverage:
    """Fly the RTL from points `spacing_m` apart along the flown path (terminal samples and turn
    arcs excluded) and judge each return and the loiter at its end against min_clearance_m.

    The destination is home at the RTL altitude, or for ArduPilot the nearest of home and the rally
    points (`rally`, frame x, y, z AMSL), as `AP_Rally::calc_best_rally_or_home_location` picks it;
    PX4's default RTL_TYPE 0 returns home only."""
    v = scenario.vehicle
    terrain = scenario.terrain
    step = float(terrain.resolution_m)
    d_safe = float(v.min_clearance_m)
    launch_z = float(home[2])
    z_rtl = launch_z + model.rtl_m
    radius = max(ARDUPLANE_WP_LOITER_RAD_M, v.turn_radius_m)
    usable = np.flatnonzero(~path.terminal & (path.phase != TURN) & (path.phase != RTL))
    if usable.size == 0:
        return FailsafeCoverage(model.rtl_m, 1.0, model.rtl_m, 0, None, 0)
    d = path.distance_m[usable]
    pick = usable[np.unique(np.searchsorted(d, np.arange(d[0], d[-1] + spacing_m, spacing_m)).clip(0, d.size - 1))]
    tan_c = math.tan(math.radians(v.climb_limit_deg))
    loiter_need = loiter_floor_m(scenario, home, radius)
    dests = [np.array([home[0], home[1], z_rtl])]
    if rally is not None and model.firmware != "px4":
        dests += [np.asarray(r, dtype=float) for r in rally]
    dest_xy = np.array([q[:2] for q in dests])
    dest_floor = [loiter_floor_m(scenario, q, radius) for q in dests]
    starts = path.xyz[pick]
    n = len(starts)
    nearest = np.argmin(np.hypot(dest_xy[None, :, 0] - starts[:, 0, None], dest_xy[None, :, 1] - starts[:, 1, None]),
                        axis=1)
    # The line home from every start and the return to a rally point where one is nearer, read from the DEM in
    # one call (every point is sampled on its own), then judged for all starts at once (`_returns_safe`; a
    # return home runs over the line home).
    lines = [_line(np.array([p[0], p[1], 0.0]), np.array([home[0], home[1], 0.0]), step) for p in starts]
    to_rally = np.flatnonzero(nearest > 0)
    rally_lines = [_line(np.array([starts[j][0], starts[j][1], 0.0]), np.array([*dest_xy[nearest[j]], 0.0]), step)
                   for j in to_rally]
    read = _grounds(terrain, lines + rally_lines)
    returns, return_grounds = list(lines), read[:n]
    for k, j in enumerate(to_rally):
        returns[j], return_grounds[j] = rally_lines[k], read[n + k]
    own, line_start, _, s = _along(starts, lines)
    g = np.concatenate(read[:n])
    g = np.where(np.isfinite(g), g, np.inf)
    # Climb-limited: even the steepest climb from the start meets the ground + D_safe on the way home.
    limited = np.logical_or.reduceat(starts[own, 2] + s * tan_c < g + d_safe - 1e-6, line_start)
    need = np.maximum(np.maximum.reduceat(g, line_start) + d_safe, loiter_need)
    safe = _returns_safe(scenario, starts, np.array([float(q[2]) for q in dests])[nearest],
                         np.array(dest_floor)[nearest], returns, return_grounds)
    # Each point stands for the route length up to the next one.
    weight = np.diff(np.concatenate([path.distance_m[pick], [path.distance_m[usable[-1]]]]))
    weight = np.where(weight > 0, weight, spacing_m)
    share = float(weight[safe].sum() / weight.sum())
    needed = None if limited.any() else max(0.0, float(np.max(need)) - launch_z)
    first = None
    if not safe.all():
        q = path.xyz[pick[int(np.flatnonzero(~safe)[0])]]
        lat, lon = scenario.frame.to_geodetic(np.array([q[0]]), np.array([q[1]]))
        first = (float(np.ravel(lat)[0]), float(np.ravel(lon)[0]))
    return FailsafeCoverage(model.rtl_m, share, needed, int(pick.size), first, int(limited.sum()),
                            len(dests) - 1, path.xyz[pick], safe, need, limited)


def propose_rally_points(scenario, path: FlownPath, home: np.ndarray, model: FlightModel,
                         most: int = 10, reach: int = 10) -> tuple[np.ndarray, FailsafeCoverage]:
    """Rally points (frame x, y, z AMSL) that make the failsafe return safe from where the RTL home
    is not. Greedy: for the first start not yet covered, each route point within `reach` starts of
    it whose loiter circle keeps min_clearance_m at the route's altitude there is a candidate rally
    point (at that altitude); the one that makes the most starts safe is kept; until every start is
    covered, no candidate helps, or `most` are placed (ArduPlane's RALLY_TOTAL is often 10 or fewer).
    Returns them and the coverage they give."""
    cover = failsafe_coverage(scenario, path, home, model)
    if model.firmware == "px4" or cover.safe is None:
        return np.zeros((0, 3)), cover  # PX4's default RTL_TYPE 0 ignores rally points
    radius = max(ARDUPLANE_WP_LOITER_RAD_M, scenario.vehicle.turn_radius_m)
    starts, safe = cover.starts, cover.safe.copy()
    n = len(starts)
    cache: dict[tuple[int, int], bool] = {}
    floors = {}

    def safe_to(j: int, r: int) -> bool:
        if (j, r) not in cache:
            if r not in floors:
                floors[r] = loiter_floor_m(scenario, starts[r], radius)
            cache[(j, r)] = return_is_safe(scenario, starts[j], targets[r], radius, floors[r])
        return cache[(j, r)]

    # A rally point flies at the RTL altitude where that is above the route there: the starts it
    # captures (all nearer to it than to home) then climb to it as they would have for home.
    z_rtl = float(home[2]) + model.rtl_m
    starts = starts.copy()
    rally_z = np.maximum(starts[:, 2], z_rtl)
    targets = np.column_stack([starts[:, :2], rally_z])
    rally: list[int] = []
    skipped: set[int] = set()
    while not safe.all() and len(rally) < most:
        todo = [int(j) for j in np.flatnonzero(~safe) if int(j) not in skipped]
        if not todo:
            break
        j = todo[0]
        best, best_gain = None, 0
        for r in range(max(0, j - reach), min(n, j + reach + 1)):
            if r not in floors:
                floors[r] = loiter_floor_m(scenario, starts[r], radius)
            if floors[r] > starts[r][2]:
                continue
            # Starts nearer to r than to home and every rally point kept so far go to r.
            dest = np.vstack([home[:2]] + [starts[q][:2] for q in rally])
            d_now = np.min(np.hypot(starts[:, None, 0] - dest[None, :, 0], starts[:, None, 1] - dest[None, :, 1]),
                           axis=1)
            d_r = np.hypot(starts[:, 0] - starts[r][0], starts[:, 1] - starts[r][1])
            moved = np.flatnonzero(d_r < d_now)
            gain = sum(1 for q in moved if not safe[q] and safe_to(int(q), r)) - \
                sum(1 for q in moved if safe[q] and not safe_to(int(q), r))
            if j in moved and safe_to(j, r) and gain > best_gain:
                best, best_gain = r, gain
        if best is None:
            skipped.add(j)
            continue
        rally.append(best)
        points = np.array([targets[q] for q in rally])
        cover = failsafe_coverage(scenario, path, home, model, points)
        safe = cover.safe.copy()
    return np.array([targets[q] for q in rally]).reshape(-1, 3), cover


def choose_takeoff(scenario, home: np.ndarray, takeoff_alt_m: float, first: np.ndarray, model: FlightModel,
                   heading_deg: float | None = None, step_deg: float = 10.0,
                   step_m: float = 10.0) -> tuple[float, float] | None:
    """A launch heading (deg true) and takeoff altitude (AMSL) whose climb and turn toward `first`
    keep their floors, and whose leg from the climb's end to `first` is within the climb and dive
    limits: the heading closest to the bearing to `first` (or `heading_deg` only, where given) and
    the highest altitude from `takeoff_alt_m` down to min_clearance_m above home, in that order of
    preference. None when nothing works."""
    v = scenario.vehicle
    d = first[:2] - home[:2]
    bearing0 = math.degrees(math.atan2(d[0], d[1])) % 360
    if heading_deg is not None:
        headings = [float(heading_deg) % 360]
    else:
        headings = [(bearing0 + s * k * step_deg) % 360 for k in range(int(180 / step_deg) + 1) for s in (1, -1)][1:]
    lowest = float(home[2]) + v.min_clearance_m
    alts = [float(takeoff_alt_m)] + [float(a) for a in np.arange(takeoff_alt_m - step_m, lowest - 1e-9, -step_m)]
    for alt in alts:
        for h in headings:
            vec = np.array([math.sin(math.radians(h)), math.cos(math.radians(h))])
            end = takeoff_climb_end(home, vec, alt, v)
            horiz = float(np.hypot(*(first[:2] - end[:2])))
            phi = math.degrees(math.atan2(float(first[2] - end[2]), max(horiz, 1e-9)))
            if phi > v.climb_limit_deg or -phi > v.dive_limit_deg:
                continue
            path = flown_path(scenario, [Stop("home", home), Stop("takeoff", end), Stop("waypoint", first)], model)
            c = path.clearance_m
            if np.isfinite(c).all() and bool(np.all(c >= path.floor_m - 1e-3)):
                return h, alt
    return None
