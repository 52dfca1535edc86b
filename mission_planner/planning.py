"""The planning pipeline as one library call: scenario → problem → optimiser → mission → proof.

`plan_route(scenario, ...)` is what `mission-planner plan` runs (and what a script or the bench can
run): it builds the cost problem, runs the optimiser, drops waypoints an autopilot would count as
reached together, chooses a launch heading whose climb-out clears the terrain, builds the mission
(takeoff, route, ending) and judges **the mission as it will be flown** (`checks.check_mission`,
`flight`): the same proof `mission-planner check` gives the written file. Nothing here writes files.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mission_planner.errors import MissionFileError, MissionPlannerError


@dataclass
class PlanResult:
    """What `plan_route` found: the optimiser's result, the route (frame and lat/lon/alt), the mission
    (None where none can be built), the proof of the mission, notes, and the JSON report."""

    result: Any  # optimizers.OptimizerResult
    points: np.ndarray
    route_lla: np.ndarray
    mission: Any
    check: Any  # checks.CheckReport
    notes: list[str] = field(default_factory=list)
    report: dict[str, Any] = field(default_factory=dict)

    @property
    def feasible(self) -> bool:
        return self.mission is not None and self.check.feasible


def collision_settings(scenario, paper_collision: bool) -> tuple[float, int]:
    """(clearance above the ground, dividing points per segment) for the cost's collision term.

    The paper tests Nd dividing points per segment against the ground itself. A mission must keep
    min_clearance_m at DEM resolution along every leg (the proof), so by default the cost tests enough
    dividing points for a leg three times the mean leg at DEM resolution, against the ground plus
    1.25 × min_clearance_m (the margin absorbs what falls between the points and the turn arcs)."""
    pl = scenario.planner
    if paper_collision:
        return 0.0, pl.divisions
    mean_leg = float(math.dist(scenario.start, scenario.goal)) / (pl.waypoints + 1)
    return (1.25 * scenario.vehicle.min_clearance_m,
            max(pl.divisions, min(200, math.ceil(3.0 * mean_leg / scenario.terrain.resolution_m))))


def drop_close_waypoints(points, min_distance_m: float):
    """The route without interior waypoints closer than `min_distance_m` (horizontally) to the last one
    kept, and how many were dropped. S and T stay."""
    keep = [0]
    for k in range(1, len(points) - 1):
        if float(np.hypot(*(points[k, :2] - points[keep[-1], :2]))) >= min_distance_m:
            keep.append(k)
    keep.append(len(points) - 1)
    return points[keep], len(points) - len(keep)


def plan_route(scenario, *, firmware: str, ending: str | None, altitude_frame: str,
               paper_collision: bool = False, callback=None) -> PlanResult:
    """Plan, build and prove a mission for `scenario` with its [planner] settings (see the module)."""
    from mission_planner.checks import check_mission, check_route
    from mission_planner.cost import Problem
    from mission_planner.export import build_mission
    from mission_planner.flight import FlightModel, choose_launch_heading
    from mission_planner.optimizers import run_optimizer

    pl = scenario.planner
    clearance, divisions_used = collision_settings(scenario, paper_collision)
    problem = Problem(scenario, divisions=divisions_used, clearance_m=clearance)
    result = run_optimizer(pl.algorithm, problem, seed=pl.seed, iterations=pl.iterations,
                           particles=pl.particles, callback=callback, **pl.params)
    points = problem.full(result.route[None])[0]
    if not np.all(np.isfinite(points)):
        raise MissionPlannerError("the optimizer returned a non-finite route")
    points, dropped = drop_close_waypoints(points, scenario.vehicle.acceptance_radius_m)
    route_lla = scenario.to_geodetic(points)
    model = FlightModel.of(scenario, firmware=firmware)
    notes: list[str] = []

    heading = scenario.mission.takeoff_heading_deg
    home = np.array([points[0, 0], points[0, 1],
                     float(scenario.terrain.elevation(points[:1, 0], points[:1, 1], strict=False)[0])])
    if heading is None and np.isfinite(home[2]):
        heading = choose_launch_heading(scenario, home, float(points[0, 2]), points[1], model)
        if heading is None:
            notes.append("takeoff: no launch heading gives a climb-out clear of the terrain; launching toward "
                         "the first waypoint (see the violations)")
    try:
        mission, build_notes = build_mission(scenario, route_lla, firmware=firmware, ending=ending,
                                             altitude_frame=altitude_frame, launch_heading_deg=heading)
        notes = build_notes + notes
        check = check_mission(scenario, mission, model)
    except MissionFileError as exc:
        # An infeasible route the builder cannot turn into a mission (a waypoint under the ground).
        check = check_route(scenario, points)
        if check.feasible:
            raise
        mission = None
        notes.append(f"no mission can be built from this route: {exc}")
    if dropped:
        notes.append(f"{dropped} waypoint(s) within the acceptance radius ({scenario.vehicle.acceptance_radius_m:g} m)"
                     " of the previous one were dropped: an autopilot counts both as reached at once")
    fs = check.failsafe
    if fs is not None and fs.share_safe < 1.0:
        if fs.needed_rtl_altitude_m is not None:
            notes.append(f"failsafe: a link-loss RTL at {fs.rtl_altitude_m:.0f} m above home is safe from "
                         f"{100 * fs.share_safe:.1f} % of the route; set the vehicle's RTL altitude to at least "
                         f"{math.ceil(fs.needed_rtl_altitude_m):.0f} m (upload --set-rtl-altitude "
                         f"{math.ceil(fs.needed_rtl_altitude_m):.0f}) for 100 %")
        else:
            notes.append(f"failsafe: a link-loss RTL at {fs.rtl_altitude_m:.0f} m above home is safe from "
                         f"{100 * fs.share_safe:.1f} % of the route; from {fs.climb_limited} of {fs.points} points "
                         "no RTL altitude helps (the terrain toward home rises faster than the aircraft climbs): "
                         "give the vehicle rally points there")
    report = {
        "scenario": str(scenario.path), "algorithm": result.algorithm, "seed": pl.seed,
        "waypoint_count": pl.waypoints, "particles": pl.particles, "iterations": pl.iterations,
        "divisions": pl.divisions, "collision_divisions": divisions_used, "collision_clearance_m": clearance,
        "params": result.params,
        "cost": {"total": result.cost, **result.terms},
        "feasible": bool(mission is not None and check.feasible),
        "cost_feasible": result.feasible, "violations": [v.to_dict() for v in check.violations],
        "check": check.to_dict(), "gc": result.gc, "history": result.history,
        "runtime_s": result.runtime_s, "evaluations": result.evaluations,
        "launch_heading_deg": None if heading is None else round(float(heading), 1),
        "rtl_altitude_m": model.rtl_m,
        "waypoints": [{"lat": float(a), "lon": float(b), "alt_amsl_m": float(c)} for a, b, c in route_lla],
        "mission": {"firmware": firmware, "ending": ending or "default", "altitude_frame": altitude_frame,
                    "items": len(mission.items) if mission else 0, "notes": notes},
    }
    return PlanResult(result, points, route_lla, mission, check, notes, report)
