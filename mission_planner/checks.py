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
- climb / dive: each leg's flight-path angle atan(Δz / horizontal length) against the vehicle's climb
  and dive limits (reported as positive angles): max_climb_deg / max_dive_deg, or the angle 90 % of
  max_climb_rate_ms / max_sink_rate_ms gives at the true airspeed at the ceiling where that is
  shallower (`Vehicle.climb_limit_deg`: TECS limits a rate, and the aircraft flies faster up high).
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

import collections
import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mission_planner.errors import MissionFileError
from mission_planner.flight import MIN_TURN_DEG
from mission_planner.geometry import sphere_interval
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

KINDS = ("turn", "turn_leg", "climb", "dive", "clearance", "tracking", "threat", "no_fly", "nodata", "outside")
# Which element each kind's index refers to ("clearance" is a leg, or a waypoint for a turn arc).
ELEMENT = {"turn": "waypoint", "turn_leg": "waypoint", "climb": "leg", "dive": "leg", "clearance": "leg",
           "tracking": "leg",
           "threat": "leg", "no_fly": "leg", "nodata": "leg", "outside": "waypoint"}
UNITS = {"turn": "deg", "turn_leg": "m", "climb": "deg", "dive": "deg", "clearance": "m", "tracking": "m",
         "threat": "m",
         "no_fly": "m", "nodata": "m", "outside": "m"}
POSITION_COMMANDS = {NAV_TAKEOFF: "TAKEOFF", NAV_WAYPOINT: "WAYPOINT", NAV_LOITER_UNLIM: "LOITER_UNLIM",
                     NAV_LOITER_TURNS: "LOITER_TURNS", NAV_LOITER_TIME: "LOITER_TIME",
                     NAV_LOITER_TO_ALT: "LOITER_TO_ALT", NAV_LAND: "LAND"}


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
    floor_m: np.ndarray | None = None  # height above the ground each sample must keep
    terminal: np.ndarray | None = None  # samples near the takeoff / landing (terminal floor)
    xy: np.ndarray | None = None  # (n, 2) frame position of each sample
    zones: list = field(default_factory=list)  # the airspace zones judged (airspace.Zone)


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
    flown: Any = None  # flight.FlownPath
    failsafe: Any = None  # flight.FailsafeCoverage, where computed
    predicted: dict[str, Any] | None = None  # the autopilot's predicted track (`tracking`), where modelled
    points: np.ndarray | None = None  # (n, 3) the stops judged, frame x, y, z AMSL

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
            "terminal_segments": self.terminal,
            "failsafe": None if self.failsafe is None else self.failsafe.to_dict(),
            "predicted": self.predicted,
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
            lines.append(f"  terminal {t['phase']} on leg {t['leg']}: {t['length_m']:.0f} m near the ground, lowest "
                         f"clearance {_fmt(t['min_clearance_m'])} m (floor there {_fmt(t['floor_m'])} m)")
        if self.predicted is not None:
            p = self.predicted
            at = f" at {p['min_clearance_lat']:.6f}, {p['min_clearance_lon']:.6f}, leg {p['min_clearance_leg']}" \
                if p.get("min_clearance_lat") is not None else ""
            gap = max(p["legs"], key=lambda r: abs(r["diff_m"]), default=None)
            gap_text = f"; largest gap at a waypoint {gap['diff_m']:+.1f} m (item {gap['label']})" if gap else ""
            lines.append(f"  predicted track ({p['model']}): min clearance {_fmt(p['min_clearance_m'])} m{at}"
                         f"{gap_text}")
            if p.get("takeoff_ends"):
                ends = ", ".join(f"{_fmt(e['min_clearance_m'])} m "
                                 + (f"climbing out at {e['climb_deg']:g}°" if e["climb_deg"] is not None
                                    else "ending the takeoff at its item") for e in p["takeoff_ends"])
                lines.append(f"  takeoff climb-out predicted at {p['takeoff_climb_deg']:g}°; the first legs also "
                             f"judged from other takeoff ends: min clearance {ends}")
        if self.failsafe is not None:
            f = self.failsafe
            need = "no RTL altitude covers it (the climb is too steep for the terrain ahead)" \
                if f.needed_rtl_altitude_m is None else f"100 % needs RTL altitude ≥ {f.needed_rtl_altitude_m:.0f} m"
            lines.append(f"  failsafe RTL at {f.rtl_altitude_m:.0f} m above home is safe from "
                         f"{100 * f.share_safe:.1f} % of the route; {need}")
        lines.extend(f"  note: {n}" for n in self.notes)
        return lines


def _num(value: float) -> float | None:
    """A float for JSON (NaN/inf → None)."""
    value = float(value)
    return round(value, 6) if math.isfinite(value) else None


def _fmt(value: float | None) -> str:
    return "?" if value is None or not math.isfinite(value) else f"{value:.1f}"


# --------------------------------------------------------------------------------------------------
def check_route(scenario, points, labels: list[str] | None = None, stops: list | None = None,
                model=None) -> CheckReport:
    """Check a route (N, 3) of frame points against the scenario's vehicle, terrain and threats
    (SPEC.md §6). `labels` name the points in messages. `stops` (`flight.Stop`, one per point, plus an
    optional final "rtl") say what each point is — home, takeoff, waypoint, loiter, land; without them
    every point is a waypoint and the route starts in the air. Turn, climb and threat limits are judged
    on the polyline; clearance on the flown path (`flight.flown_path`) with `model` (`FlightModel`)."""
    from mission_planner.flight import TURN, FlightModel, Stop, flown_path, turn_angles_deg

    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 2:
        raise MissionFileError(f"a route needs at least two points (x, y, z); got an array shaped {pts.shape}")
    if not np.isfinite(pts).all():
        k = int(np.flatnonzero(~np.isfinite(pts).all(axis=1))[0])
        raise MissionFileError(f"waypoint {k}{_label(labels, k)} has a non-finite coordinate {pts[k].tolist()}")
    if labels is not None and len(labels) != len(pts):
        raise ValueError(f"{len(labels)} labels for {len(pts)} points")
    if stops is None:
        stops = [Stop("start", pts[0])] + [Stop("waypoint", p) for p in pts[1:]]
    model = model or FlightModel.of(scenario)
    route_stops = [s for s in stops if s.kind != "rtl"]
    if len(route_stops) != len(pts):
        raise ValueError(f"{len(route_stops)} stops for {len(pts)} points")
    kinds = [s.kind for s in route_stops]
    v = scenario.vehicle
    terrain = scenario.terrain
    radius = v.turn_radius_m
    n = len(pts)
    nlegs = n - 1
    out: list[Violation] = []

    def lla(x: float, y: float) -> tuple[float, float]:
        lat, lon = scenario.frame.to_geodetic(np.array([x]), np.array([y]))
        return float(np.asarray(lat).ravel()[0]), float(np.asarray(lon).ravel()[0])

    def add(kind: str, index: int, value: float, limit: float, message: str, where=None, element=None,
            label=None) -> None:
        element = element or ELEMENT[kind]
        label = label or (_label(labels, index) if element == "waypoint" else _leg_label(labels, index))
        out.append(Violation(kind, index, float(value), float(limit), message, where, element,
                             label.strip(" ()") or None))

    # Waypoints outside the DEM: nothing about their legs' terrain can be said.
    inside = np.asarray(terrain.contains(pts[:, 0], pts[:, 1]), dtype=bool)
    for k in np.flatnonzero(~inside):
        add("outside", int(k), 0.0, 0.0, f"waypoint {k}{_label(labels, int(k))} at "
            f"{_latlon_text(lla(pts[k, 0], pts[k, 1]))} is outside the DEM {terrain.source}",
            lla(pts[k, 0], pts[k, 1]))

    # Geometry of legs and turns (turn limits at corners only: not at a takeoff, loiter or landing).
    d = np.diff(pts, axis=0)
    horiz = np.hypot(d[:, 0], d[:, 1])
    length3 = np.sqrt(horiz ** 2 + d[:, 2] ** 2)
    phi_deg = np.degrees(np.arctan2(d[:, 2], horiz))
    corner = np.array([k == "waypoint" for k in kinds])
    corner[0] = corner[-1] = False
    theta_deg = np.where(corner, turn_angles_deg(pts), 0.0)
    _judge_turns(pts, corner, theta_deg, v, labels, add, lla)
    judged_legs = _judge_climb(pts, route_stops, horiz, phi_deg, v, labels, add, lla)
    if model.firmware == "px4":
        _judge_px4_landing(pts, route_stops, horiz, model, labels, add, lla)
    # Terrain along the flown path: every sample against its floor.
    path = flown_path(scenario, [dataclasses.replace(s, xyz=p) for s, p in zip(route_stops, pts, strict=True)]
                      + [s for s in stops if s.kind == "rtl"], model)
    best = _judge_clearance(scenario, path, inside, labels, nlegs, add, lla)
    _judge_threats(scenario, pts, d, length3, labels, add, lla)
    _judge_zones(scenario, path, nlegs, labels, add, lla)
    predicted = _judge_tracking(scenario, [dataclasses.replace(s, xyz=p) for s, p in zip(route_stops, pts, strict=True)]
                                + [s for s in stops if s.kind == "rtl"], model, inside, labels, add, lla)

    order = {k: j for j, k in enumerate(KINDS)}
    out.sort(key=lambda x: (x.index if x.element == "waypoint" else x.index - 0.5, order[x.kind]))
    main = path.phase != TURN
    profile = RouteProfile(path.distance_m[main], path.xyz[main, 2], path.ground_m[main], path.leg[main],
                           path.stop_distance_m, path.floor_m[main], path.terminal[main], path.xyz[main, :2],
                           list(getattr(scenario, "zones", []) or [])) if main.any() else None
    turn_max = float(theta_deg.max()) if n > 2 else 0.0
    return CheckReport(
        violations=out, n_waypoints=n, length_m=float(length3.sum()),
        min_clearance_m=best[0], min_clearance_where=None if best[1] is None else lla(*best[1]),
        min_clearance_leg=best[2],
        max_turn_deg=turn_max, max_turn_index=int(np.argmax(theta_deg)) if turn_max > 0 else None,
        max_climb_deg=float(max(0.0, phi_deg[judged_legs].max(initial=0.0))),
        max_dive_deg=float(max(0.0, -phi_deg[judged_legs].min(initial=0.0))),
        turn_radius_m=radius,
        limits={"max_turn_deg": v.max_turn_deg, "max_climb_deg": v.climb_limit_deg,
                "max_dive_deg": v.dive_limit_deg, "min_clearance_m": v.min_clearance_m,
                "takeoff_pitch_deg": v.takeoff_pitch_deg, "terminal_floor_m": model.vertical_error_m,
                "rtl_altitude_m": model.rtl_m},
        labels=labels, terminal=path.terminal_segments(lla), notes=list(path.notes), profile=profile,
        flown=path, predicted=predicted, points=pts)


def _judge_tracking(scenario, stops, model, inside, labels, add, lla) -> dict[str, Any] | None:
    """The autopilot's predicted track judged (`tracking.simulate`: ArduPlane's L1 guidance, waypoint
    switching, altitude slopes and TECS limits; `tracking_px4.simulate`: PX4's NPFG, altitude first order
    hold, TECS reference rates, acceptance and the circle to a waypoint's altitude): one "tracking" violation
    per leg that comes lower than min_clearance_m + PREDICTION_TOLERANCE_M, or enters a threat or zone; the
    last descent into a NAV_LAND below that floor is terminal (the geometric model judges it against its
    terminal floor). Returns the report's `predicted` section, or None where the firmware's tracking is not
    modelled or the route leaves the DEM. Per waypoint: its planned and predicted altitude where it is
    reached, their difference, and the leg's predicted minimum clearance."""
    from mission_planner import tracking, tracking_px4
    from mission_planner.flight import leading_run_below

    models = {"ardupilot": (tracking.Autopilot, tracking.simulate),
              "px4": (tracking_px4.PX4Autopilot, tracking_px4.simulate)}
    if model.firmware not in models or not inside.all():
        return None
    v = scenario.vehicle
    terrain = scenario.terrain
    autopilot, simulate = models[model.firmware]
    ap = autopilot.of(v, model.autopilot_params)
    track = simulate(stops, ap, terrain)
    who = ap.NAME
    if not len(track.t_s):
        return None
    nlegs = len([s for s in stops if s.kind != "rtl"]) - 1
    floor = float(v.min_clearance_m) + tracking.PREDICTION_TOLERANCE_M
    lands = [k for k, s in enumerate(stops) if s.kind == "land"]

    def judged_clearance(tr):
        """The track's clearance, the leg each step flies, and which steps are judged (the last descent into
        a NAV_LAND below the floor is not: the geometric model judges it against its terminal floor)."""
        ground = np.asarray(terrain.elevation(tr.xyz[:, 0], tr.xyz[:, 1], strict=False), float)
        clear = tr.xyz[:, 2] - ground
        legs = np.where(tr.target < 0, nlegs + 1, tr.target)
        ok = np.isfinite(clear)
        for k in lands:
            idx = np.flatnonzero(legs == k)
            if idx.size:
                tail = idx[::-1][: leading_run_below(clear[idx[::-1]], floor)]
                ok[tail] = False
        return clear, legs, ok

    clearance, leg, judged = judged_clearance(track)

    def what(k) -> str:
        return f"leg {k}{_leg_label(labels, int(k))}" if k <= nlegs else "the return to launch"

    flagged: set[int] = set()

    def judge_low(xyz, clear, legs, ok, how: str) -> None:
        for k in np.unique(legs[ok]):
            idx = np.flatnonzero(ok & (legs == k))
            j = int(idx[np.argmin(clear[idx])])
            if clear[j] < floor - CLEARANCE_TOLERANCE_M and int(k) not in flagged:
                flagged.add(int(k))
                where = lla(*xyz[j, :2])
                add("tracking", int(k), float(clear[j]), floor,
                    f"{what(k)} as {who} flies it ({how}) comes down to {clear[j]:.1f} m above the "
                    f"ground at {_latlon_text(where)}, below min_clearance_m {v.min_clearance_m:g} + the "
                    f"prediction's {tracking.PREDICTION_TOLERANCE_M:g} m tolerance", where)

    judge_low(track.xyz, clearance, leg, judged, "predicted track")
    # Where the takeoff ends is the airframe's: also the steepest climb-out (a descending first leg starts
    # down sooner) and the geometric model's shallowest (at the takeoff item), over the first legs after it
    # (TAKEOFF_LEGS_JUDGED; later legs start from the planned waypoints and no longer depend on it). The stop
    # beyond them is flown too, so that the last judged leg ends as it does in the whole mission.
    takeoff_ends = []
    if len(stops) > 2 and stops[0].kind == "home" and stops[1].kind == "takeoff":
        head = stops[: min(len(stops), 2 + TAKEOFF_LEGS_JUDGED + 1)]  # home, takeoff, the legs, one stop beyond
        for end in ("earliest", "latest"):
            climb = tracking.takeoff_climb(ap, stops, end)
            other = simulate(head, ap, terrain, takeoff=end)
            if not len(other.t_s):
                continue
            c, lg, ok = judged_clearance(other)
            if len(head) < len(stops):
                ok &= lg < len(head) - 1
            how = (f"climbing out at {climb:.1f}°" if climb is not None else "ending the takeoff at its item")
            judge_low(other.xyz, c, lg, ok, f"predicted track {how}")
            _judge_tracked_airspace(scenario, other.xyz[ok], lg[ok], what, add, lla, f"{who} {how}")
            if ok.any():
                takeoff_ends.append({"end": end, "climb_deg": None if climb is None else round(climb, 1),
                                     "min_clearance_m": _num(c[ok].min()), "legs": int(lg[ok].max()) - 1})
    _judge_tracked_airspace(scenario, track.xyz, leg, what, add, lla, who)
    best = {"min_clearance_m": None, "min_clearance_lat": None, "min_clearance_lon": None,
            "min_clearance_leg": None}
    if judged.any():
        j = int(np.flatnonzero(judged)[np.argmin(clearance[judged])])
        lat, lon = lla(*track.xyz[j, :2])
        best = {"min_clearance_m": _num(clearance[j]), "min_clearance_lat": round(lat, 7),
                "min_clearance_lon": round(lon, 7), "min_clearance_leg": int(leg[j])}
    rows = []
    for k, s in enumerate(stops):
        if s.kind in ("home", "takeoff", "rtl") or not math.isfinite(track.reached_s[k]) or track.reached_s[k] <= 0:
            continue
        i = min(int(np.searchsorted(track.t_s, track.reached_s[k])), len(track.t_s) - 1)
        on = judged & (leg == k)
        rows.append({"leg": k, "item": s.item, "label": _label(labels, k).strip(" ()") or str(k),
                     "planned_m": round(float(s.xyz[2]), 1), "predicted_m": round(float(track.xyz[i, 2]), 1),
                     "diff_m": round(float(track.xyz[i, 2] - s.xyz[2]), 1),
                     "min_clearance_m": _num(clearance[on].min()) if on.any() else None})
    climb = tracking.takeoff_climb(ap, stops, "predicted")
    return {"model": ap.describe(), "takeoff_climb_deg": round(climb, 1) if takeoff_ends else None,
            **best, "duration_s": round(float(track.t_s[-1]), 1), "legs": rows, "takeoff_ends": takeoff_ends,
            "notes": track.notes}


def _judge_tracked_airspace(scenario, xyz: np.ndarray, leg: np.ndarray, what, add, lla, who: str) -> None:
    """Threat spheres and no-fly / keep-in zones against the predicted track (it swings wider than the turn
    arcs at corners): one "tracking" violation per leg that enters them, with the metres inside."""
    from mission_planner.airspace import ZoneArrays, penetration

    if len(xyz) < 2:
        return
    step = np.linalg.norm(np.diff(xyz, axis=0), axis=1)
    seg_leg = leg[1:]
    inside = np.zeros(len(step))
    # The names of what each track step is inside, only for the steps inside something.
    names: dict[int, set[str]] = collections.defaultdict(set)
    threats = np.asarray(scenario.threats, float).reshape(-1, 4)
    tnames = list(getattr(scenario, "threat_names", []) or [])
    mid = 0.5 * (xyz[1:] + xyz[:-1])
    for t, (cx, cy, cz, r) in enumerate(threats):
        hit = np.linalg.norm(mid - (cx, cy, cz), axis=1) < r
        inside += np.where(hit, step, 0.0)
        for i in np.flatnonzero(hit):
            names[i].add(f"threat {tnames[t] if t < len(tnames) and tnames[t] else t}")
    for z in list(getattr(scenario, "zones", []) or []):
        p = penetration(xyz, ZoneArrays.of([z]))
        inside += p
        for i in np.flatnonzero(p > 1e-6):
            names[i].add(z.label())
    for k in np.unique(seg_leg[inside > 1e-6]):
        sel = np.flatnonzero((seg_leg == k) & (inside > 1e-6))
        total = float(inside[sel].sum())
        if total < 0.5:
            continue
        where = lla(*mid[sel[np.argmax(inside[sel])], :2])
        hit_names = ", ".join(sorted(set().union(*(names.get(int(i), set()) for i in sel))))
        add("tracking", int(k), total, 0.0, f"{what(k)} as {who} flies it (predicted track) flies {total:.0f} m "
            f"inside {hit_names}", where)


def _judge_turns(pts, corner, theta_deg, v, labels, add, lla) -> None:
    """At every corner: the heading change against max_turn_deg, and the straight leg the turn's
    tangent points need on each side (R·tan(θ/2)) against what the neighbouring turns leave."""
    from mission_planner.flight import turn_room_m

    radius = v.turn_radius_m
    for i in range(1, len(pts) - 1):
        if not corner[i]:
            continue
        if theta_deg[i] > v.max_turn_deg:
            add("turn", i, theta_deg[i], v.max_turn_deg, f"heading change {theta_deg[i]:.1f} deg at waypoint "
                f"{i}{_label(labels, i)} exceeds max_turn_deg {v.max_turn_deg:g}", lla(*pts[i, :2]))
        if theta_deg[i] >= MIN_TURN_DEG:
            need = radius * math.tan(math.radians(min(theta_deg[i], 179.9)) / 2)
            room = turn_room_m(pts, corner, theta_deg, i)
            if need > room + 1e-6:
                add("turn_leg", i, need, room, f"the {theta_deg[i]:.1f} deg turn at waypoint {i}"
                    f"{_label(labels, i)} needs {need:.1f} m of straight leg on each side (R = {radius:.1f} m); "
                    f"only {room:.1f} m available", lla(*pts[i, :2]))


def _judge_climb(pts, route_stops, horiz, phi_deg, v, labels, add, lla) -> np.ndarray:
    """Each leg's flight-path angle against max_climb_deg (the takeoff's pitch on a takeoff leg) and
    max_dive_deg; a leg into a loiter that changes altitude on the circle is not judged. Returns the
    mask of the legs judged."""
    kinds = [s.kind for s in route_stops]
    nlegs = len(pts) - 1
    judged_legs = np.ones(nlegs, bool)
    for leg in range(1, nlegs + 1):
        if kinds[leg] == "loiter" and horiz[leg - 1] <= max(route_stops[leg].radius_m, v.turn_radius_m) + 1.0:
            judged_legs[leg - 1] = False
            continue  # the altitude change is flown on the loiter circle, climbing or sinking as it can
        phi = phi_deg[leg - 1]
        limit = max(v.climb_limit_deg, v.takeoff_pitch_deg) if kinds[leg] == "takeoff" else v.climb_limit_deg
        mid = lla(*(0.5 * (pts[leg - 1, :2] + pts[leg, :2])))
        if phi > limit:
            add("climb", leg, phi, limit, f"leg {leg}{_leg_label(labels, leg)} climbs at "
                f"{phi:.1f} deg, steeper than {limit:.3g} deg{_rate_note(v, True)}", mid)
        elif -phi > v.dive_limit_deg:
            add("dive", leg, -phi, v.dive_limit_deg, f"leg {leg}{_leg_label(labels, leg)} dives at {-phi:.1f} deg, "
                f"steeper than its limit {v.dive_limit_deg:.3g} deg{_rate_note(v, False)}", mid)
    return judged_legs


PX4_FW_LND_ANG_DEG = 5.0  # FW_LND_ANG's default


def _judge_px4_landing(pts, route_stops, horiz, model, labels, add, lla) -> None:
    """PX4 refuses a mission whose glide from the waypoint before a NAV_LAND is steeper than FW_LND_ANG + 0.1°
    (`FeasibilityChecker::checkFixedWindLandApproach`, "Mission rejected: the landing glide slope is steeper
    than the vehicle setting"), or whose approach waypoint is not above the landing point: PX4 then never
    arms. Judged as a "dive" of the landing leg."""
    params = model.autopilot_params or {}
    try:
        angle = float(params.get("FW_LND_ANG", PX4_FW_LND_ANG_DEG))
    except (TypeError, ValueError):
        angle = PX4_FW_LND_ANG_DEG
    limit = angle + 0.1
    for leg in range(1, len(pts)):
        if route_stops[leg].kind != "land" or route_stops[leg - 1].kind not in ("waypoint", "takeoff"):
            continue
        drop = float(pts[leg - 1, 2] - pts[leg, 2])
        glide = math.degrees(math.atan2(drop, max(float(horiz[leg - 1]), 1e-9)))
        mid = lla(*(0.5 * (pts[leg - 1, :2] + pts[leg, :2])))
        if drop < 1e-6:
            add("dive", leg, 0.0, limit, f"leg {leg}{_leg_label(labels, leg)}: the approach waypoint is not above "
                f"the landing point; PX4 rejects the mission ('the approach waypoint must be above the landing "
                f"point')", mid)
        elif glide > limit:
            add("dive", leg, glide, limit, f"leg {leg}{_leg_label(labels, leg)}: the landing glide is {glide:.1f} deg "
                f"({drop:.0f} m over {horiz[leg - 1]:.0f} m), steeper than PX4's FW_LND_ANG {angle:g} deg + 0.1; "
                f"PX4 rejects the mission ('the landing glide slope is steeper than the vehicle setting') and "
                f"never arms", mid)


def _rate_note(v, climb: bool) -> str:
    """Where the rate limit, not the angle, sets a leg's climb (or dive) limit: say so."""
    angle, limit = (v.max_climb_deg, v.climb_limit_deg) if climb else (v.max_dive_deg, v.dive_limit_deg)
    if limit >= angle - 1e-9:
        return ""
    rate, name = (v.max_climb_rate_ms, "max_climb_rate_ms") if climb else (v.max_sink_rate_ms, "max_sink_rate_ms")
    return (f" (90 % of {name} {rate:g} m/s at {v.true_airspeed_ms:.1f} m/s true airspeed; "
            f"{'max_climb_deg' if climb else 'max_dive_deg'} is {angle:g})")


def _judge_threats(scenario, pts, d, length3, labels, add, lla) -> None:
    """Metres of each leg inside each threat sphere (`geometry.sphere_interval`, as the cost measures)."""
    for leg in range(1, len(pts)):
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
            add("threat", leg, total, 0.0, f"leg {leg}{_leg_label(labels, leg)} flies {total:.0f} m inside "
                f"threat {', '.join(names)}", lla(*mid[:2]))


CLEARANCE_TOLERANCE_M = 1e-3  # a millimetre: float noise at the launch point is not a violation
TAKEOFF_LEGS_JUDGED = 3  # legs after the takeoff judged from the earliest and the latest takeoff end too
PHASE_TEXT = {"cruise": "", "turn": "the turn arc at ", "takeoff": "the takeoff climb-out on ",
              "departure": "the turn after the takeoff on ", "landing": "the landing approach on ",
              "loiter": "the loiter circle on ", "rtl": "the return to launch after "}


def _judge_clearance(scenario, path, inside, labels, nlegs: int, add, lla):
    """Clearance and nodata violations of a flown path, one per leg and phase (its lowest sample);
    returns (lowest clearance outside the terminal samples, its (x, y), its leg)."""
    from mission_planner.flight import TURN

    clearance = path.clearance_m
    best = (math.inf, None, None)
    judged = ~path.terminal & np.isfinite(clearance)
    if judged.any():
        k = int(np.flatnonzero(judged)[np.argmin(clearance[judged])])
        best = (float(clearance[k]), (float(path.xyz[k, 0]), float(path.xyz[k, 1])), int(path.leg[k]))
    for (leg, phase), idx in _groups(path.leg, path.phase):
        ends_inside = leg > nlegs or bool(inside[leg] and (phase == TURN or inside[leg - 1]))
        if not ends_inside:
            continue
        element, index, what, label = _flown_piece(leg, phase, nlegs, labels)
        void = idx[~np.isfinite(path.ground_m[idx])]
        if void.size:
            k = int(void[0])
            add("nodata", index, float(void.size * scenario.terrain.resolution_m), 0.0,
                f"{what} crosses a DEM void at {_latlon_text(lla(*path.xyz[k, :2]))}; its clearance cannot be "
                "checked there", lla(*path.xyz[k, :2]), element=element, label=label)
        c = clearance[idx]
        low = idx[np.isfinite(c) & (c < path.floor_m[idx] - CLEARANCE_TOLERANCE_M)]
        if not low.size:
            continue
        k = int(low[np.argmin(clearance[low] - path.floor_m[low])])
        where = lla(*path.xyz[k, :2])
        floor = float(path.floor_m[k])
        terminal = " (terminal: near the takeoff/landing, floor min(vertical_error_m, half the height above the " \
            "runway))" if path.terminal[k] else ""
        add("clearance", index, float(clearance[k]), floor, f"{what} passes {clearance[k]:.1f} m above the terrain "
            f"at {_latlon_text(where)} (ground {path.ground_m[k]:.1f} m AMSL, flight {path.xyz[k, 2]:.1f} m); "
            f"it must keep {floor:.1f} m{terminal if terminal else ' (min_clearance_m)'}", where,
            element=element, label=label)
    return best


def _groups(leg: np.ndarray, phase: np.ndarray):
    """[((leg, phase), sample indices)] in (leg, phase) order — one sort, where a mask per group made
    judging a long mission quadratic in its length."""
    if len(leg) == 0:
        return []
    key = np.asarray(leg, dtype=np.int64) * 16 + np.asarray(phase, dtype=np.int64)
    order = np.argsort(key, kind="stable")
    cuts = np.flatnonzero(np.diff(key[order])) + 1
    return [((int(leg[g[0]]), int(phase[g[0]])), g) for g in np.split(order, cuts)]


def _flown_piece(leg: int, phase: int, nlegs: int, labels) -> tuple[str, int, str, str | None]:
    """(element, index, what it is in words, label) of the flown path's (leg, phase) for a violation."""
    from mission_planner.flight import PHASES, RTL, TURN

    if phase == TURN:
        return "waypoint", leg, f"the turn arc at waypoint {leg}{_label(labels, leg)}", None
    if phase == RTL:
        return "leg", nlegs + 1, "the return to launch (RTL) from the last position", "RTL"
    return "leg", leg, f"{PHASE_TEXT[PHASES[phase]]}leg {leg}{_leg_label(labels, leg)}", None


def _judge_zones(scenario, path, nlegs: int, labels, add, lla) -> None:
    """No-fly and keep-in zones against the flown path (turn arcs, loiters, takeoff, landing and RTL
    included): one violation per leg and phase, naming the zones and the metres flown in them."""
    from mission_planner.airspace import ZoneArrays, penetration

    zones = list(getattr(scenario, "zones", []) or [])
    if not zones or len(path.xyz) < 2:
        return
    flown = path.segments()
    seg_leg = path.leg[1:]
    seg_phase = path.phase[1:]
    per_zone = [np.where(flown, penetration(path.xyz, ZoneArrays.of([z])), 0.0) for z in zones]
    any_hit = np.sum(per_zone, axis=0) > 1e-6
    if not any_hit.any():
        return
    for (leg, phase), sel in _groups(seg_leg, seg_phase):
        if not any_hit[sel].any():
            continue
        hits = [(z, float(p[sel].sum()), p) for z, p in zip(zones, per_zone, strict=True) if p[sel].sum() > 1e-6]
        if not hits:
            continue
        total = sum(h for _, h, _ in hits)
        z0, _, p0 = max(hits, key=lambda h: h[1])
        k = int(sel[np.argmax(p0[sel])])
        where = lla(*(0.5 * (path.xyz[k, :2] + path.xyz[k + 1, :2])))
        element, index, what, label = _flown_piece(leg, phase, nlegs, labels)
        names = ", ".join(f"{z.label()} ({h:.0f} m {'outside' if z.inclusion else 'inside'})" for z, h, _ in hits)
        add("no_fly", index, total, 0.0, f"{what} flies {total:.0f} m in breach of {names}", where,
            element=element, label=label)


def _label(labels: list[str] | None, k: int) -> str:
    return f" ({labels[k]})" if labels and 0 <= k < len(labels) and labels[k] else ""


def _leg_label(labels: list[str] | None, leg: int) -> str:
    if not labels or not (1 <= leg < len(labels)):
        return ""
    return f" ({labels[leg - 1]} → {labels[leg]})"


def _latlon_text(where: tuple[float, float]) -> str:
    return f"lat {where[0]:.6f}, lon {where[1]:.6f}"


def _sphere_interval(a: np.ndarray, b: np.ndarray, centre: np.ndarray, r: float) -> tuple[float, float]:
    """The parameter interval [t1, t2] ⊂ [0, 1] of segment a→b inside a sphere (t2 ≤ t1: outside):
    the cost's own `geometry.sphere_interval`."""
    d = np.asarray(b, dtype=float) - np.asarray(a, dtype=float)
    qa = float(d @ d)
    if qa <= 0:
        return 0.0, 0.0
    return sphere_interval(float(a[0]), float(a[1]), float(a[2]), float(d[0]), float(d[1]), float(d[2]), qa,
                           float(centre[0]), float(centre[1]), float(centre[2]), float(r))


# --------------------------------------------------------------------------------------------------
@dataclass
class MissionRoute:
    """A mission's flight path as frame points, with the mission item behind each point."""

    points: np.ndarray  # (N, 3) frame x, y, z AMSL
    labels: list[str]
    items: list[int | None]  # mission item index of each point (None = the planned home)
    stops: list  # flight.Stop per point, plus a final "rtl" stop where the mission returns home
    notes: list[str]


LOITERS = {NAV_LOITER_UNLIM: 2, NAV_LOITER_TURNS: 2, NAV_LOITER_TIME: 2, NAV_LOITER_TO_ALT: 1}  # radius param index


def mission_route(scenario, mission: Mission, model=None) -> MissionRoute:
    """The stops of a mission's position items (NAV_TAKEOFF, NAV_WAYPOINT, NAV_LOITER_*, NAV_LAND) and
    its RTL, for `flight.flown_path`.

    Altitudes: frame 0 is AMSL, 3 is relative to the planned home's altitude, 10 is above the DEM under
    the point (INT frames alike). A NAV_TAKEOFF at lat/lon 0/0 (or unset) means "at home". A mission
    that starts with a takeoff starts at the planned home, on the ground. A NAV_RETURN_TO_LAUNCH flies
    home at the RTL altitude of `model` (`FlightModel`); items after it are not flown. Other commands
    (DO_*, ...) fly no position of their own and are listed in `notes`.
    """
    from mission_planner.flight import FlightModel, Stop

    model = model or FlightModel.for_mission(scenario, mission)
    home = mission.home
    lla_pts: list[tuple[float, float, float]] = []
    labels: list[str] = []
    items: list[int | None] = []
    notes: list[str] = []
    kinds: list[str] = []
    agl: list[float | None] = []
    radii: list[float] = []
    skipped: dict[str, int] = {}
    rtl_item = None
    for k, item in enumerate(mission.items):
        if item.command == NAV_RETURN_TO_LAUNCH:
            rtl_item = k
            if k + 1 < len(mission.items):
                notes.append(f"items after the RTL (item {k}) are never flown: {len(mission.items) - k - 1}")
            break
        name = POSITION_COMMANDS.get(item.command)
        if name is None:
            label = f"command {item.command}"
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
        if item.command == NAV_TAKEOFF and not lla_pts:
            if home is None or not all(math.isfinite(float(h)) for h in home):
                raise MissionFileError(f"mission item {k} TAKEOFF: the mission has no planned home to take off from")
            lla_pts.append((home[0], home[1], float(home[2])))
            labels.append("home")
            items.append(None)
            kinds.append("home")
            agl.append(None)
            radii.append(0.0)
        kind = {NAV_TAKEOFF: "takeoff", NAV_LAND: "land"}.get(item.command, "waypoint")
        if item.command in LOITERS:
            kind = "loiter"
            radii.append(abs(float(item.params[LOITERS[item.command]] or 0.0))
                         if math.isfinite(float(item.params[LOITERS[item.command]] or 0.0)) else 0.0)
        else:
            radii.append(0.0)
        frame = FRAME_FROM_INT.get(item.frame, item.frame)
        agl.append(float(item.z) if frame == FRAME_GLOBAL_TERRAIN_ALT else None)
        lla_pts.append((lat, lon, alt))
        labels.append(f"item {k} {name}")
        items.append(k)
        kinds.append(kind)
    if skipped:
        notes.append("not flown as positions: " + ", ".join(f"{n} × {c}" if c > 1 else n
                                                            for n, c in skipped.items()))
    if len(lla_pts) < 2 and not (rtl_item is not None and lla_pts):
        raise MissionFileError(f"the mission has {len(lla_pts)} position item(s); a route needs at least two")
    pts = scenario.to_local(np.array(lla_pts))
    notes.extend(_takeoff_climb(scenario, kinds, pts, model))
    stops = [Stop(kind, p, label, agl_m=a, radius_m=r, item=i)
             for kind, p, label, a, r, i in zip(kinds, pts, labels, agl, radii, items, strict=True)]
    if kinds[0] not in ("home",):
        stops[0] = dataclasses.replace(stops[0], kind="start")
    if rtl_item is not None:
        if home is None or not math.isfinite(float(home[2])):
            raise MissionFileError(f"mission item {rtl_item} RTL: the mission has no planned home to return to")
        hx = scenario.to_local(np.array([[home[0], home[1], float(home[2]) + model.rtl_m]]))[0]
        stops.append(Stop("rtl", hx, "RTL", item=rtl_item))
    return MissionRoute(pts, labels, items, stops, notes)


def _takeoff_climb(scenario, kinds: list[str], pts: np.ndarray, model) -> list[str]:
    """Move a takeoff that follows home to where its climb ends (`flight.takeoff_climb_end`)."""
    from mission_planner.flight import launch_heading, takeoff_climb_end

    if len(kinds) < 2 or kinds[0] != "home" or kinds[1] != "takeoff":
        return []
    nxt = pts[2] if len(pts) > 2 else None
    heading = launch_heading(pts[0], pts[1], nxt, model)
    pts[1] = takeoff_climb_end(pts[0], heading, float(pts[1, 2]), scenario.vehicle)
    bearing = math.degrees(math.atan2(heading[0], heading[1])) % 360
    run = float(np.hypot(*(pts[1, :2] - pts[0, :2])))
    return [f"takeoff: launched on {bearing:.0f}° true, climbing {run:.0f} m to {pts[1, 2]:.1f} m AMSL "
            f"at {math.degrees(math.atan2(pts[1, 2] - pts[0, 2], max(run, 1e-9))):.1f}°"]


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


def check_mission(scenario, mission: Mission, model=None, failsafe: bool = True) -> CheckReport:
    """Check a ground-station mission's flown path (see `mission_route` and `flight`), and, with
    `failsafe`, the link-loss RTL from every point of it (`flight.failsafe_coverage`)."""
    from mission_planner.flight import FlightModel, failsafe_coverage

    model = model or FlightModel.for_mission(scenario, mission)
    route = mission_route(scenario, mission, model)
    if len(route.points) < 2:
        raise MissionFileError("the mission has one position item and an RTL; a route needs at least two points")
    # The mission's own geofence is airspace too: the route must not breach what the autopilot enforces.
    from mission_planner.airspace import with_mission_fence

    scenario = with_mission_fence(scenario, mission.fence)
    report = check_route(scenario, route.points, route.labels, route.stops, model)
    report.notes.extend(route.notes)
    outside = any(v.kind == "outside" for v in report.violations)
    if failsafe and outside:
        # Returns from waypoints off the DEM cannot be judged (and from a position thousands of km
        # away the sweep would run for hours): the mission already fails for the positions themselves.
        report.notes.append("failsafe RTL not judged: the mission has waypoints outside the DEM")
    if failsafe and not outside and mission.home is not None and report.flown is not None:
        home = scenario.to_local(np.array([[mission.home[0], mission.home[1], float(mission.home[2])]]))[0]
        report.failsafe = failsafe_coverage(scenario, report.flown, home, model, rally_points(scenario, mission))
    return report


def rally_points(scenario, mission: Mission) -> np.ndarray | None:
    """The mission's rally points as frame x, y, z AMSL (None where it has none)."""
    rows = []
    for k, item in enumerate(mission.rally):
        if not (math.isfinite(item.x) and math.isfinite(item.y)):
            raise MissionFileError(f"rally point {k} has no position ({item.x}, {item.y})")
        rows.append((item.x, item.y, _amsl(scenario, mission, item, item.x, item.y, k, "RALLY_POINT")))
    return scenario.to_local(np.array(rows)) if rows else None
