"""Fixed-wing feasibility checks (SPEC.md §6): what a flown route must satisfy, reported item by item.

`check_route(scenario, points)` judges a route given as frame points (N, 3) — start, waypoints, goal —
against the scenario's vehicle, terrain and threats. Numbering follows SPEC.md §2: waypoint i is
point i (0 = start), leg i joins waypoint i−1 to waypoint i (i = 1..N−1), turns are at waypoints
1..N−2.

What is checked, and how:
- turn: the horizontal heading change θ_i at each waypoint against θ_max (`max_turn_deg`).
- turn_leg: a coordinated turn of radius R = V²/(g·tan β) and heading change θ needs R·tan(θ/2) of
  straight leg before and after the waypoint. Each turn may use at most half of an adjoining leg (the
  other half belongs to the turn at the leg's other end); a leg whose other end is the start or the
  goal (no turn there) is available whole.
- climb / dive: each leg's flight-path angle atan(Δz / horizontal length) against max_climb_deg and
  max_dive_deg (reported as positive angles).
- clearance: height above the terrain along every leg, sampled at DEM resolution (`Terrain.profile`),
  and along the turn arcs (corner-cutting): at each turn the aircraft is modelled on the arc of radius
  R tangent to both legs at R·tan(θ/2) from the waypoint (clamped to the straight leg available), its
  altitude blended linearly between the two tangent points. The minimum must be ≥ min_clearance_m.
- threat: the length of each leg inside the threat spheres (exact segment–sphere intersection).
- nodata / outside: a leg crossing a DEM void, or a waypoint outside the DEM, cannot be judged and is
  reported as such.

`check_mission(scenario, mission)` turns a ground-station `Mission` into such a route (see its
docstring for how items, frames and the takeoff/landing legs are treated) and checks it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mission_planner.errors import DemError, MissionFileError
from mission_planner.mission import (
    FRAME_FROM_INT,
    FRAME_GLOBAL,
    FRAME_GLOBAL_RELATIVE_ALT,
    FRAME_GLOBAL_TERRAIN_ALT,
    NAV_LAND,
    NAV_LOITER_TIME,
    NAV_LOITER_TO_ALT,
    NAV_LOITER_TURNS,
    NAV_LOITER_UNLIM,
    NAV_RETURN_TO_LAUNCH,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    Mission,
)

KINDS = ("turn", "turn_leg", "climb", "dive", "clearance", "threat", "nodata", "outside")
# Which element each kind's index refers to ("clearance" is a leg, or a waypoint for a turn arc).
ELEMENT = {"turn": "waypoint", "turn_leg": "waypoint", "climb": "leg", "dive": "leg", "clearance": "leg",
           "threat": "leg", "nodata": "leg", "outside": "waypoint"}
UNITS = {"turn": "deg", "turn_leg": "m", "climb": "deg", "dive": "deg", "clearance": "m", "threat": "m",
         "nodata": "m", "outside": "m"}
POSITION_COMMANDS = {NAV_TAKEOFF: "TAKEOFF", NAV_WAYPOINT: "WAYPOINT", NAV_LOITER_UNLIM: "LOITER_UNLIM",
                     NAV_LOITER_TURNS: "LOITER_TURNS", NAV_LOITER_TIME: "LOITER_TIME",
                     NAV_LOITER_TO_ALT: "LOITER_TO_ALT", NAV_LAND: "LAND"}
MIN_TURN_DEG = 0.5  # heading changes below this need no turn arc


@dataclass
class Violation:
    """One broken limit: `kind` (see KINDS), the waypoint or leg `index`, the `value` found and the
    `limit` it breaks (units in UNITS), where (lat, lon) it happens, and a sentence."""

    kind: str
    index: int
    value: float
    limit: float
    message: str
    where: tuple[float, float] | None = None
    element: str = "leg"
    label: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        d: dict[str, Any] = {"kind": self.kind, "element": self.element, "index": self.index,
                             "value": _num(self.value), "limit": _num(self.limit), "unit": UNITS[self.kind],
                             "message": self.message}
        if self.where is not None:
            d["lat"], d["lon"] = round(self.where[0], 7), round(self.where[1], 7)
        if self.label:
            d["label"] = self.label
        return d


@dataclass
class RouteProfile:
    """The route and the ground under it for plots: horizontal distance along the route (m), flight
    altitude and ground (AMSL m) at DEM resolution, the leg of each sample, each waypoint's distance."""

    distance_m: np.ndarray
    altitude_m: np.ndarray
    ground_m: np.ndarray
    leg: np.ndarray
    waypoint_distance_m: np.ndarray


@dataclass
class CheckReport:
    """Violations and a summary of a route (see the module docstring for what each check means)."""

    violations: list[Violation]
    n_waypoints: int
    length_m: float
    min_clearance_m: float
    min_clearance_where: tuple[float, float] | None
    min_clearance_leg: int | None
    max_turn_deg: float
    max_turn_index: int | None
    max_climb_deg: float
    max_dive_deg: float
    turn_radius_m: float
    limits: dict[str, float]
    labels: list[str] | None = None
    terminal: list[dict[str, Any]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    profile: RouteProfile | None = None

    @property
    def feasible(self) -> bool:
        """True when no limit is broken."""
        return not self.violations

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form: feasible, violations, min_clearance_m, length_m and the rest of the summary."""
        where = self.min_clearance_where
        return {
            "feasible": self.feasible,
            "violations": [v.to_dict() for v in self.violations],
            "min_clearance_m": _num(self.min_clearance_m),
            "min_clearance_lat": None if where is None else round(where[0], 7),
            "min_clearance_lon": None if where is None else round(where[1], 7),
            "min_clearance_leg": self.min_clearance_leg,
            "length_m": _num(self.length_m),
            "max_turn_deg": _num(self.max_turn_deg),
            "max_turn_waypoint": self.max_turn_index,
            "max_climb_deg": _num(self.max_climb_deg),
            "max_dive_deg": _num(self.max_dive_deg),
            "turn_radius_m": _num(self.turn_radius_m),
            "waypoints": self.n_waypoints,
            "legs": max(self.n_waypoints - 1, 0),
            "limits": {k: _num(v) for k, v in self.limits.items()},
            "labels": self.labels,
            "terminal_legs": self.terminal,
            "notes": self.notes,
        }

    def summary_lines(self) -> list[str]:
        """The human summary: verdict, minimum clearance and where, maximum turn, steepest climb/dive, length."""
        verdict = "feasible" if self.feasible else f"NOT feasible: {len(self.violations)} violation(s)"
        lines = [f"summary: {verdict}"]
        if math.isfinite(self.min_clearance_m):
            at = (f" at {self.min_clearance_where[0]:.6f}, {self.min_clearance_where[1]:.6f}"
                  if self.min_clearance_where else "")
            lines.append(f"  min clearance {self.min_clearance_m:.1f} m (limit {self.limits['min_clearance_m']:g} m)"
                         f"{at}, leg {self.min_clearance_leg}")
        else:
            lines.append("  min clearance: unknown (no leg could be sampled)")
        turn_at = f" at waypoint {self.max_turn_index}" if self.max_turn_index is not None else ""
        lines.append(f"  max turn {self.max_turn_deg:.1f} deg{turn_at} (limit {self.limits['max_turn_deg']:g} deg, "
                     f"turn radius {self.turn_radius_m:.1f} m)")
        lines.append(f"  steepest climb {self.max_climb_deg:.1f} deg (limit {self.limits['max_climb_deg']:g}), "
                     f"steepest dive {self.max_dive_deg:.1f} deg (limit {self.limits['max_dive_deg']:g})")
        lines.append(f"  length {self.length_m / 1000:.3f} km, {self.n_waypoints} waypoints, "
                     f"{max(self.n_waypoints - 1, 0)} legs")
        for t in self.terminal:
            lines.append(f"  terminal leg {t['leg']} ({t['phase']}): min clearance "
                         f"{_fmt(t['min_clearance_m'])} m, not judged against min_clearance_m")
        lines.extend(f"  note: {n}" for n in self.notes)
        return lines


def _num(value: float) -> float | None:
    """A float for JSON (NaN/inf → None)."""
    value = float(value)
    return round(value, 6) if math.isfinite(value) else None


def _fmt(value: float | None) -> str:
    return "?" if value is None or not math.isfinite(value) else f"{value:.1f}"


# --------------------------------------------------------------------------------------------------
def check_route(scenario, points, labels: list[str] | None = None, terminal_legs: dict[int, str] | None = None,
                takeoff_legs: set[int] | None = None) -> CheckReport:
    """Check a route (N, 3) of frame points, start and goal included, against the scenario's vehicle,
    terrain and threats (SPEC.md §6). `labels` name the waypoints in messages; `terminal_legs` maps
    leg index → phase ("takeoff"/"landing") for legs not judged against min_clearance_m (reported in
    `CheckReport.terminal`); `takeoff_legs` are judged against max(max_climb_deg, takeoff_pitch_deg)."""
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 2:
        raise MissionFileError(f"a route needs at least two points (x, y, z); got an array shaped {pts.shape}")
    if not np.isfinite(pts).all():
        k = int(np.flatnonzero(~np.isfinite(pts).all(axis=1))[0])
        raise MissionFileError(f"waypoint {k}{_label(labels, k)} has a non-finite coordinate {pts[k].tolist()}")
    if labels is not None and len(labels) != len(pts):
        raise ValueError(f"{len(labels)} labels for {len(pts)} points")
    terminal_legs = terminal_legs or {}
    takeoff_legs = takeoff_legs or set()
    v = scenario.vehicle
    terrain = scenario.terrain
    radius = v.turn_radius_m
    n = len(pts)
    nlegs = n - 1
    out: list[Violation] = []

    def lla(x: float, y: float) -> tuple[float, float]:
        lat, lon = scenario.frame.to_geodetic(np.array([x]), np.array([y]))
        return float(np.asarray(lat).ravel()[0]), float(np.asarray(lon).ravel()[0])

    def add(kind: str, index: int, value: float, limit: float, message: str, where=None, element=None) -> None:
        element = element or ELEMENT[kind]
        label = _label(labels, index) if element == "waypoint" else _leg_label(labels, index)
        out.append(Violation(kind, index, float(value), float(limit), message, where, element,
                             label.strip(" ()") or None))

    # Waypoints outside the DEM: nothing about their legs' terrain can be said.
    inside = np.asarray(terrain.contains(pts[:, 0], pts[:, 1]), dtype=bool)
    for k in np.flatnonzero(~inside):
        add("outside", int(k), 0.0, 0.0, f"waypoint {k}{_label(labels, int(k))} at "
            f"{_latlon_text(lla(pts[k, 0], pts[k, 1]))} is outside the DEM {terrain.source}",
            lla(pts[k, 0], pts[k, 1]))

    # Geometry of legs and turns.
    d = np.diff(pts, axis=0)
    horiz = np.hypot(d[:, 0], d[:, 1])
    length3 = np.sqrt(horiz ** 2 + d[:, 2] ** 2)
    phi_deg = np.degrees(np.arctan2(d[:, 2], horiz))
    theta_deg = np.zeros(n)
    if n > 2:
        a, b = d[:-1, :2], d[1:, :2]
        cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
        dot = (a * b).sum(axis=1)
        theta = np.abs(np.degrees(np.arctan2(cross, dot)))
        theta[(horiz[:-1] == 0) | (horiz[1:] == 0)] = 0.0  # no heading on a vertical leg
        theta_deg[1:-1] = theta
    need = np.zeros(n)
    need[1:-1] = radius * np.tan(np.radians(np.minimum(theta_deg[1:-1], 179.9)) / 2)

    def available(leg: int, at: int) -> float:
        """Straight length of `leg` (1-based) the turn at waypoint `at` may use."""
        other = leg - 1 if at == leg else leg
        whole = other in (0, n - 1) or theta_deg[other] < MIN_TURN_DEG
        return float(horiz[leg - 1]) if whole else float(horiz[leg - 1]) / 2

    for i in range(1, n - 1):
        if theta_deg[i] > v.max_turn_deg:
            add("turn", i, theta_deg[i], v.max_turn_deg, f"heading change {theta_deg[i]:.1f} deg at waypoint "
                f"{i}{_label(labels, i)} exceeds max_turn_deg {v.max_turn_deg:g}", lla(*pts[i, :2]))
        if theta_deg[i] >= MIN_TURN_DEG:
            room = min(available(i, i), available(i + 1, i))
            if need[i] > room + 1e-6:
                add("turn_leg", i, need[i], room, f"the {theta_deg[i]:.1f} deg turn at waypoint {i}"
                    f"{_label(labels, i)} needs {need[i]:.1f} m of straight leg on each side (R = {radius:.1f} m); "
                    f"only {room:.1f} m available", lla(*pts[i, :2]))

    climb_limit = np.full(nlegs, v.max_climb_deg)
    for leg in takeoff_legs:
        if 1 <= leg <= nlegs:
            climb_limit[leg - 1] = max(v.max_climb_deg, v.takeoff_pitch_deg)
    for leg in range(1, nlegs + 1):
        phi = phi_deg[leg - 1]
        mid = lla(*(0.5 * (pts[leg - 1, :2] + pts[leg, :2])))
        if phi > climb_limit[leg - 1]:
            add("climb", leg, phi, climb_limit[leg - 1], f"leg {leg}{_leg_label(labels, leg)} climbs at "
                f"{phi:.1f} deg, steeper than {climb_limit[leg - 1]:g} deg", mid)
        elif -phi > v.max_dive_deg:
            add("dive", leg, -phi, v.max_dive_deg, f"leg {leg}{_leg_label(labels, leg)} dives at {-phi:.1f} deg, "
                f"steeper than max_dive_deg {v.max_dive_deg:g}", mid)

    # Terrain along the legs at DEM resolution, then along the turn arcs.
    s_all, z_all, g_all, leg_all = [], [], [], []
    offset = 0.0
    wp_dist = np.concatenate([[0.0], np.cumsum(horiz)])
    best = (math.inf, None, None)  # clearance, (x, y), leg
    terminal_rows = []
    for leg in range(1, nlegs + 1):
        a, b = pts[leg - 1], pts[leg]
        offset = wp_dist[leg - 1]
        if not (inside[leg - 1] and inside[leg]):
            continue
        s, p, ground = _leg_profile(terrain, a, b)
        s_all.append(s + offset)
        z_all.append(p[:, 2])
        g_all.append(ground)
        leg_all.append(np.full(len(s), leg))
        void = ~np.isfinite(ground)
        if void.any():
            k = int(np.flatnonzero(void)[0])
            add("nodata", leg, float(s[void].size * (s[1] - s[0] if len(s) > 1 else 0.0)), 0.0,
                f"leg {leg}{_leg_label(labels, leg)} crosses a DEM void at {_latlon_text(lla(*p[k, :2]))}; "
                "its clearance cannot be checked there", lla(*p[k, :2]))
            if void.all():
                continue
        clearance = p[:, 2] - ground
        k = int(np.nanargmin(clearance))
        cmin = float(clearance[k])
        if leg in terminal_legs:
            terminal_rows.append({"leg": leg, "phase": terminal_legs[leg], "min_clearance_m": _num(cmin),
                                  "lat": round(lla(*p[k, :2])[0], 7), "lon": round(lla(*p[k, :2])[1], 7)})
            continue
        if cmin < best[0]:
            best = (cmin, (float(p[k, 0]), float(p[k, 1])), leg)
        if cmin < v.min_clearance_m:
            where = lla(*p[k, :2])
            add("clearance", leg, cmin, v.min_clearance_m, f"leg {leg}{_leg_label(labels, leg)} passes "
                f"{cmin:.1f} m above the terrain at {_latlon_text(where)} (ground {ground[k]:.1f} m AMSL, "
                f"flight {p[k, 2]:.1f} m); min_clearance_m is {v.min_clearance_m:g}", where)

    for i in range(1, n - 1):
        if theta_deg[i] < MIN_TURN_DEG or not inside[i - 1:i + 2].all():
            continue
        if i in terminal_legs or (i + 1) in terminal_legs:
            continue
        arc = _turn_arc(pts[i - 1], pts[i], pts[i + 1], theta_deg[i], radius,
                        min(available(i, i), available(i + 1, i)), terrain.resolution_m)
        if arc is None:
            continue
        ground = terrain.elevation(arc[:, 0], arc[:, 1], strict=False)
        clearance = arc[:, 2] - ground
        if not np.isfinite(clearance).any():
            continue
        k = int(np.nanargmin(clearance))
        cmin = float(clearance[k])
        if cmin < best[0]:
            best = (cmin, (float(arc[k, 0]), float(arc[k, 1])), i + 1)
        if cmin < v.min_clearance_m:
            where = lla(*arc[k, :2])
            add("clearance", i, cmin, v.min_clearance_m, f"the turn arc at waypoint {i}{_label(labels, i)} "
                f"(radius {radius:.1f} m, corner cut) passes {cmin:.1f} m above the terrain at "
                f"{_latlon_text(where)}; min_clearance_m is {v.min_clearance_m:g}", where, element="waypoint")

    # Threat penetration per leg.
    for leg in range(1, nlegs + 1):
        total, worst, mid = 0.0, None, None
        names = []
        for t, (cx, cy, cz, r) in enumerate(scenario.threats):
            t1, t2 = _sphere_interval(pts[leg - 1], pts[leg], np.array([cx, cy, cz]), r)
            if t2 > t1:
                seg = (t2 - t1) * length3[leg - 1]
                total += seg
                name = scenario.threat_names[t] if t < len(scenario.threat_names) else ""
                names.append(f"#{t + 1}" + (f" {name}" if name else "") + f" ({seg:.0f} m)")
                if worst is None or seg > worst:
                    worst = seg
                    mid = pts[leg - 1] + 0.5 * (t1 + t2) * d[leg - 1]
        if total > 0:
            where = lla(*mid[:2])
            add("threat", leg, total, 0.0, f"leg {leg}{_leg_label(labels, leg)} flies {total:.0f} m inside "
                f"threat {', '.join(names)}", where)

    order = {k: j for j, k in enumerate(KINDS)}
    out.sort(key=lambda x: (x.index if x.element == "waypoint" else x.index - 0.5, order[x.kind]))
    profile = None
    if s_all:
        profile = RouteProfile(np.concatenate(s_all), np.concatenate(z_all), np.concatenate(g_all),
                               np.concatenate(leg_all), wp_dist)
    turn_max = float(theta_deg.max()) if n > 2 else 0.0
    return CheckReport(
        violations=out, n_waypoints=n, length_m=float(length3.sum()),
        min_clearance_m=best[0], min_clearance_where=None if best[1] is None else lla(*best[1]),
        min_clearance_leg=best[2],
        max_turn_deg=turn_max, max_turn_index=int(np.argmax(theta_deg)) if turn_max > 0 else None,
        max_climb_deg=float(max(0.0, phi_deg.max())), max_dive_deg=float(max(0.0, -phi_deg.min())),
        turn_radius_m=radius,
        limits={"max_turn_deg": v.max_turn_deg, "max_climb_deg": v.max_climb_deg,
                "max_dive_deg": v.max_dive_deg, "min_clearance_m": v.min_clearance_m,
                "takeoff_pitch_deg": v.takeoff_pitch_deg},
        labels=labels, terminal=terminal_rows, profile=profile)


def _label(labels: list[str] | None, k: int) -> str:
    return f" ({labels[k]})" if labels and 0 <= k < len(labels) and labels[k] else ""


def _leg_label(labels: list[str] | None, leg: int) -> str:
    if not labels or not (1 <= leg < len(labels)):
        return ""
    return f" ({labels[leg - 1]} → {labels[leg]})"


def _latlon_text(where: tuple[float, float]) -> str:
    return f"lat {where[0]:.6f}, lon {where[1]:.6f}"


def _leg_profile(terrain, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`Terrain.profile` of a leg; over a void, the same samples with NaN ground instead of an error."""
    try:
        return terrain.profile(a, b)
    except DemError:
        horiz = float(np.hypot(*(b[:2] - a[:2])))
        count = max(2, int(math.ceil(horiz / terrain.resolution_m)) + 1)
        t = np.linspace(0.0, 1.0, count)
        p = a + t[:, None] * (b - a)
        return t * horiz, p, terrain.elevation(p[:, 0], p[:, 1], strict=False)


def _turn_arc(prev: np.ndarray, wp: np.ndarray, nxt: np.ndarray, theta_deg: float, radius: float,
              room: float, step_m: float) -> np.ndarray | None:
    """Points (n, 3) of the turn arc at `wp`: radius R tangent to both legs at R·tan(θ/2) from `wp`
    (clamped to `room`, shrinking the radius), altitude blended between the two tangent points."""
    half = math.radians(min(theta_deg, 179.0)) / 2
    tan_half = math.tan(half)
    if tan_half <= 0:
        return None
    dist = min(radius * tan_half, room)
    r = dist / tan_half
    u_in = (wp[:2] - prev[:2]) / np.linalg.norm(wp[:2] - prev[:2])
    u_out = (nxt[:2] - wp[:2]) / np.linalg.norm(nxt[:2] - wp[:2])
    t_in = wp[:2] - dist * u_in
    t_out = wp[:2] + dist * u_out
    # Altitudes where the arc meets each leg.
    z_in = wp[2] + (prev[2] - wp[2]) * dist / max(np.linalg.norm(wp[:2] - prev[:2]), 1e-9)
    z_out = wp[2] + (nxt[2] - wp[2]) * dist / max(np.linalg.norm(nxt[:2] - wp[:2]), 1e-9)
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


def _sphere_interval(a: np.ndarray, b: np.ndarray, centre: np.ndarray, r: float) -> tuple[float, float]:
    """The parameter interval [t1, t2] ⊂ [0, 1] of segment a→b inside a sphere (t2 ≤ t1: outside)."""
    dvec = b - a
    qa = float(dvec @ dvec)
    if qa <= 0:
        return 0.0, 0.0
    f = a - centre
    qb = 2.0 * float(f @ dvec)
    qc = float(f @ f) - r * r
    disc = qb * qb - 4 * qa * qc
    if disc <= 0:
        return 0.0, 0.0
    sq = math.sqrt(disc)
    return max((-qb - sq) / (2 * qa), 0.0), min((-qb + sq) / (2 * qa), 1.0)


# --------------------------------------------------------------------------------------------------
@dataclass
class MissionRoute:
    """A mission's flight path as frame points, with the mission item behind each point."""

    points: np.ndarray  # (N, 3) frame x, y, z AMSL
    labels: list[str]
    items: list[int | None]  # mission item index of each point (None = the planned home)
    terminal_legs: dict[int, str]
    takeoff_legs: set[int]
    notes: list[str]


def mission_route(scenario, mission: Mission, terminal_radius_m: float | None = None) -> MissionRoute:
    """The flight path of a mission's position items (NAV_TAKEOFF, NAV_WAYPOINT, NAV_LOITER_*, NAV_LAND).

    Altitudes: frame 0 is AMSL, 3 is relative to the planned home's altitude, 10 is above the DEM under
    the point (INT frames alike). A NAV_TAKEOFF at lat/lon 0/0 (or unset) means "at home". A mission
    that starts with a takeoff starts at the planned home, on the ground; the takeoff's climb runs from
    there to the first point away from home and is judged against max(max_climb_deg, takeoff_pitch_deg).
    Terminal legs — those with an end within `terminal_radius_m` (default: max(300 m, 4 R)) of the
    takeoff or a NAV_LAND point, and the legs ending at the landing — are not judged against
    min_clearance_m (the aircraft is meant to be near the ground there); they are reported separately.
    Other commands (DO_*, RTL, ...) fly no position of their own and are listed in `notes`.
    """
    v = scenario.vehicle
    radius_term = terminal_radius_m if terminal_radius_m is not None else max(300.0, 4.0 * v.turn_radius_m)
    home = mission.home
    lla_pts: list[tuple[float, float, float]] = []
    labels: list[str] = []
    items: list[int | None] = []
    notes: list[str] = []
    kinds: list[str] = []
    skipped: dict[str, int] = {}
    for k, item in enumerate(mission.items):
        name = POSITION_COMMANDS.get(item.command)
        if name is None:
            label = "RTL" if item.command == NAV_RETURN_TO_LAUNCH else f"command {item.command}"
            skipped[label] = skipped.get(label, 0) + 1
            continue
        lat, lon = item.x, item.y
        unset = not (math.isfinite(lat) and math.isfinite(lon)) or (lat == 0 and lon == 0)
        if unset:
            if item.command == NAV_TAKEOFF and home is not None:
                lat, lon = home[0], home[1]
            elif item.command == NAV_LAND and lla_pts:
                lat, lon = lla_pts[-1][0], lla_pts[-1][1]  # land where it is
                notes.append(f"item {k} LAND without a position: modelled as landing below the previous point")
            else:
                raise MissionFileError(f"mission item {k} ({name}) has no position (lat/lon {item.x}, {item.y})")
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise MissionFileError(f"mission item {k} ({name}): latitude/longitude {lat}, {lon} out of range")
        alt = _amsl(scenario, mission, item, lat, lon, k, name)
        if item.command == NAV_TAKEOFF and not lla_pts and home is not None:
            lla_pts.append((home[0], home[1], float(home[2])))
            labels.append("home")
            items.append(None)
            kinds.append("home")
        lla_pts.append((lat, lon, alt))
        labels.append(f"item {k} {name}")
        items.append(k)
        kinds.append(name)
    if skipped:
        notes.append("not flown as positions: " + ", ".join(f"{n} × {c}" if c > 1 else n
                                                            for n, c in skipped.items()))
    if len(lla_pts) < 2:
        raise MissionFileError(f"the mission has {len(lla_pts)} position item(s); a route needs at least two")
    pts = scenario.to_local(np.array(lla_pts))
    # A takeoff straight above home is a climb in place, not a leg: drop it (keep its altitude note).
    if len(kinds) > 1 and kinds[0] == "home" and kinds[1] == "TAKEOFF" and \
            float(np.hypot(*(pts[1, :2] - pts[0, :2]))) < 1.0:
        notes.append(f"{labels[1]}: takeoff climb from home to {lla_pts[1][2]:.1f} m AMSL, flown on the way to "
                     "the next point")
        pts = np.delete(pts, 1, axis=0)
        del labels[1], items[1], kinds[1], lla_pts[1]
    nlegs = len(pts) - 1
    takeoff_points = [j for j, kind in enumerate(kinds) if kind in ("home", "TAKEOFF")]
    land_points = [j for j, kind in enumerate(kinds) if kind == "LAND"]
    terminal: dict[int, str] = {}
    takeoff_legs: set[int] = set()
    for leg in range(1, nlegs + 1):
        ends = (leg - 1, leg)
        for j in takeoff_points:
            near = min(float(np.hypot(*(pts[e, :2] - pts[j, :2]))) for e in ends)
            if j in ends or near <= radius_term:
                terminal.setdefault(leg, "takeoff")
                takeoff_legs.add(leg)
        for j in land_points:
            near = min(float(np.hypot(*(pts[e, :2] - pts[j, :2]))) for e in ends)
            if leg == j or near <= radius_term:
                terminal.setdefault(leg, "landing")
    if terminal:
        notes.append(f"terminal legs (within {radius_term:.0f} m of takeoff/landing) are not judged against "
                     f"min_clearance_m: {', '.join(str(k) for k in sorted(terminal))}")
    return MissionRoute(pts, labels, items, terminal, takeoff_legs, notes)


def _amsl(scenario, mission: Mission, item, lat: float, lon: float, k: int, name: str) -> float:
    """An item's altitude AMSL from its frame (0 AMSL, 3 relative to home, 10 above the DEM)."""
    frame = FRAME_FROM_INT.get(item.frame, item.frame)
    z = item.z
    if z is None or not math.isfinite(z):
        raise MissionFileError(f"mission item {k} ({name}) has no altitude (z = {z})")
    if frame == FRAME_GLOBAL:
        return float(z)
    if frame == FRAME_GLOBAL_RELATIVE_ALT:
        if mission.home is None or not math.isfinite(mission.home[2]):
            raise MissionFileError(f"mission item {k} ({name}) is relative to home, but the mission has no "
                                   "planned home altitude")
        return float(z) + float(mission.home[2])
    if frame == FRAME_GLOBAL_TERRAIN_ALT:
        ground = float(scenario.terrain.elevation_latlon(lat, lon, strict=False))
        if not math.isfinite(ground):
            raise MissionFileError(f"mission item {k} ({name}) is above terrain, but the DEM "
                                   f"{scenario.terrain.source} has no height at {lat:.6f}, {lon:.6f}")
        return float(z) + ground
    raise MissionFileError(f"mission item {k} ({name}) uses MAV_FRAME {item.frame}; the checker reads frames "
                           "0 (AMSL), 3 (relative to home) and 10 (above terrain)")


def check_mission(scenario, mission: Mission, terminal_radius_m: float | None = None) -> CheckReport:
    """Check a ground-station mission's flight path (see `mission_route` for how it is built)."""
    route = mission_route(scenario, mission, terminal_radius_m)
    report = check_route(scenario, route.points, route.labels, route.terminal_legs, route.takeoff_legs)
    report.notes.extend(route.notes)
    return report
