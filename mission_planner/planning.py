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
    min_clearance_m along every metre of the path the autopilot flies (the proof), so by default the cost
    tests enough dividing points for a leg three times the mean leg at DEM resolution (s ≤ one DEM cell
    apart), against the ground plus min_clearance_m plus a margin derived from what the dividing points
    cannot see:

    - **between two points**: along a chord the clearance is the line minus the bilinear ground; the
      line is straight, so the clearance dips below its value at two points s apart only where the
      ground bends between them, by at most ΔG·s/4 for a change of slope ΔG (a kink midway). ΔG is the
      DEM's 99th percentile of slope change from one post to the next
      (`Terrain.slope_change_percentile`), s the DEM's resolution;
    - **the autopilot's lag**: TECS follows a height demand that ramps at the leg's climb rate through
      its first-order filter (TECS_HDEM_TCONST, 3 s, `tracking`), so the aircraft flies up to
      τ·V·tan φ below a straight climb at the steepest allowed slope φ (`Vehicle.climb_limit_deg`, at the
      true airspeed V at the ceiling).

    Turn arcs and whatever else the predicted track shows are judged by the proof and repaired, not
    margined. Measured on the six examples, seeds 1–8 (plan, then the proof with the predicted track and
    its tolerance, threats widened in both): 39 feasible missions of 48 with this margin, 25 with the
    former empirical 1.25 × min_clearance_m (docs/design.md)."""
    pl = scenario.planner
    if paper_collision:
        return 0.0, pl.divisions
    from mission_planner.tracking import Autopilot

    v = scenario.vehicle
    terrain = scenario.terrain
    mean_leg = float(math.dist(scenario.start, scenario.goal)) / (pl.waypoints + 1)
    nd = max(pl.divisions, min(200, math.ceil(3.0 * mean_leg / terrain.resolution_m)))
    between = terrain.slope_change_percentile(99.0) * float(terrain.resolution_m) / 4.0
    lag = Autopilot().hdem_tconst_s * v.true_airspeed_ms * math.tan(math.radians(v.climb_limit_deg))
    return float(v.min_clearance_m) + between + lag, nd


def build_problem(scenario, paper_collision: bool = False, n_waypoints: int | None = None,
                  divisions: int | None = None):
    """The `cost.Problem` the optimiser solves for `scenario`: `plan` and the benchmark both build it here.

    By default it is the mission's problem (`collision_settings`: the ground plus the clearance margin,
    dividing points at DEM resolution). With `paper_collision` it is the paper's (SPEC §3: Nd dividing
    points against the ground itself), which the benchmark reproduces the paper's tables on.
    `n_waypoints` / `divisions` override the scenario's [planner] Nw / Nd."""
    import dataclasses

    from mission_planner.cost import Problem

    pl = scenario.planner
    if n_waypoints is not None or divisions is not None:
        pl = dataclasses.replace(pl, waypoints=int(n_waypoints or pl.waypoints),
                                 divisions=int(divisions or pl.divisions))
        scenario = dataclasses.replace(scenario, planner=pl)
    clearance, nd = collision_settings(scenario, paper_collision)
    # The autopilot's track leaves the polyline by about the acceptance radius: ArduPlane turns up to
    # WP_RADIUS before a waypoint (`AP_L1_Control::turn_distance`) and its L1 track swings about as far
    # outside after it (30–35 m largest cross-track per leg in SITL, docs/flights.md): the mission's
    # problem keeps that much more room around every threat sphere.
    margin = 0.0 if paper_collision else float(scenario.vehicle.acceptance_radius_m)
    # The paper's problem minimises the paper's F (J_altitude weighted 1); the mission's, [planner] altitude_weight's.
    weight = 1.0 if paper_collision else float(pl.altitude_weight)
    return Problem(scenario, divisions=nd, clearance_m=clearance, threat_margin_m=margin, altitude_weight=weight)


def drop_close_waypoints(points, min_distance_m: float, protected=()):
    """The route without interior waypoints closer than `min_distance_m` (horizontally) to the last one
    kept: (points, how many were dropped, the new indices of `protected`). S, T and the `protected`
    indices (goals) stay."""
    protected = set(protected)
    keep = [0]
    for k in range(1, len(points) - 1):
        if k in protected:
            if float(np.hypot(*(points[k, :2] - points[keep[-1], :2]))) < min_distance_m and keep[-1] != 0 \
                    and keep[-1] not in protected:
                keep.pop()  # the goal stays; the waypoint just before it goes
            keep.append(k)
        elif float(np.hypot(*(points[k, :2] - points[keep[-1], :2]))) >= min_distance_m:
            nxt = min((j for j in protected if j > k), default=None)
            if nxt is None or float(np.hypot(*(points[k, :2] - points[nxt, :2]))) >= min_distance_m:
                keep.append(k)
    keep.append(len(points) - 1)
    return points[keep], len(points) - len(keep), [keep.index(j) for j in sorted(protected)]


def drop_climb_out_waypoints(points, home: np.ndarray, vehicle, first_protected: int | None = None):
    """The route without its leading waypoints inside the takeoff climb-out: closer to home than the
    run of the climb from the ground to the start's altitude (`flight.takeoff_climb_end`) plus two
    turn radii. The aircraft is still climbing there; the turn after the climb goes to the next one."""
    from mission_planner.flight import takeoff_climb_end

    if not np.isfinite(home[2]):
        return points, 0
    end = takeoff_climb_end(home, np.array([1.0, 0.0]), float(points[0, 2]), vehicle)
    reach = float(end[0] - home[0]) + 2.0 * vehicle.turn_radius_m
    k = 1
    stop = len(points) - 1 if first_protected is None else first_protected
    while k < stop and float(np.hypot(*(points[k, :2] - home[:2]))) < reach:
        k += 1
    return np.vstack([points[:1], points[k:]]), k - 1


REPAIR_ROUNDS = 4


def clearance_repair(points: np.ndarray, check) -> np.ndarray | None:
    """The route with the waypoints at both ends of every cruise leg (and at every turn) the proof
    found too low — on the geometric path or on the autopilot's predicted track — raised by the
    deficit plus a metre; None when no such violation is there. A mission stop is the route point at
    its position, so a leg of the route flown back raises the same waypoints as the leg out."""
    raised = points.copy()
    n = len(points)
    lifts: dict[int, float] = {}
    for v in check.violations:
        if v.kind not in ("clearance", "tracking") or not math.isfinite(v.value):
            continue
        lift = float(v.limit - v.value) + 1.0
        ends = [v.index] if v.element == "waypoint" else [v.index - 1, v.index]
        for k in ends:
            # mission stops → route points: the route's interior waypoints only (not S, T)
            j = _route_index(check, k, points)
            if j is not None and 0 < j < n - 1:
                lifts[j] = max(lifts.get(j, 0.0), lift)
    for j, lift in lifts.items():
        raised[j, 2] += lift
    return raised if lifts else None


def _repair_helped(trial, check) -> bool:
    """A repaired route is kept only where it breaks no other limit than before (a raised waypoint can
    steepen a neighbouring leg past its climb or dive limit) and has fewer low legs, or as many, less
    low."""
    def tally(report):
        low = [v for v in report.violations if v.kind in ("clearance", "tracking")]
        other = len(report.violations) - len(low)
        return other, len(low), min((v.value - v.limit for v in low), default=0.0)

    other1, low1, worst1 = tally(trial)
    other0, low0, worst0 = tally(check)
    return other1 <= other0 and (low1 < low0 or (low1 == low0 and worst1 > worst0))


def _route_index(check, stop: int, points: np.ndarray) -> int | None:
    """The route point behind mission stop `stop`: the one at its position (within 0.5 m), or None
    for home, the takeoff and the ending's own stops."""
    labels = check.labels or []
    if check.points is None or not 0 <= stop < len(check.points) or not 0 <= stop < len(labels):
        return None
    if "WAYPOINT" not in labels[stop]:
        return None
    d = np.hypot(*(points[:, :2] - check.points[stop, :2]).T)
    j = int(np.argmin(d))
    return j if d[j] < 0.5 else None


def make_failsafe_safe(scenario, mission, check, model) -> tuple[float, list[str]]:
    """Make a link-loss RTL safe from the whole route where the planner can: the RTL altitude the
    straight returns home need (unless the scenario fixes `rtl_altitude_m`), then rally points
    (ArduPilot) where the terrain toward home rises faster than the aircraft climbs. The rally points
    go into the mission; `check.failsafe` is replaced by the coverage they give. Returns the RTL
    altitude to set on the vehicle and notes."""
    import dataclasses

    from mission_planner.checks import rally_points
    from mission_planner.flight import failsafe_coverage, propose_rally_points

    home = scenario.to_local(np.array([[mission.home[0], mission.home[1], float(mission.home[2])]]))[0]
    before = check.failsafe
    notes = []
    rtl_m = model.rtl_m
    if scenario.mission.rtl_altitude_m is None:
        wanted = before.rtl_altitude_for_coverable(float(home[2]))
        if wanted is not None and wanted > rtl_m:
            rtl_m = float(math.ceil(wanted / 10.0) * 10.0)
            model = dataclasses.replace(model, rtl_altitude_m=rtl_m)
    rally, cover = propose_rally_points(scenario, check.flown, home, model)
    for p in scenario.to_geodetic(rally) if len(rally) else []:
        mission.rally.append(rally_item(float(p[0]), float(p[1]), float(p[2]) - float(home[2])))
    check.failsafe = failsafe_coverage(scenario, check.flown, home, model, rally_points(scenario, mission))
    fs = check.failsafe
    notes.append(f"failsafe: a link-loss RTL at {before.rtl_altitude_m:.0f} m above home was safe from "
                 f"{100 * before.share_safe:.1f} % of the route; with RTL altitude {rtl_m:.0f} m"
                 + (f" and {len(rally)} rally point(s) in the mission" if len(rally) else "")
                 + f": {100 * fs.share_safe:.1f} %. Set the vehicle's RTL altitude: upload --set-rtl-altitude "
                 f"{rtl_m:.0f} (and check --rtl-altitude {rtl_m:.0f})")
    if fs.share_safe < 1.0:
        notes.append(f"failsafe: from {100 * (1 - fs.share_safe):.1f} % of the route (first at "
                     f"{fs.unsafe_from[0]:.5f}, {fs.unsafe_from[1]:.5f}) a link-loss return is not proven safe"
                     + (": PX4's default RTL_TYPE 0 goes home only" if model.firmware == "px4" else ""))
    return rtl_m, notes


def fence_scenario(scenario, fence: bool, fence_threats: bool):
    """The scenario to plan when the mission carries a geofence, and the fence's zones.

    A MAVLink fence shape has no floor or ceiling (ArduPilot AC_PolyFence_loader, PX4 Geofence: each
    polygon or circle reaches from the ground up), so every zone written to the fence is planned
    around at every altitude, and with `fence_threats` each threat becomes a full-height circle of
    its radius as well — else the autopilot would breach its own fence flying over a zone the planner
    let it overfly."""
    import dataclasses

    from mission_planner.airspace import threat_circles

    if not (fence or fence_threats):
        return scenario, []
    zones = [z.full_height() for z in scenario.zones] if fence else list(scenario.zones)
    written = list(zones) if fence else []
    if fence_threats:
        circles = threat_circles(scenario)
        zones += circles
        written += circles
    return dataclasses.replace(scenario, zones=zones), written


def rally_item(lat: float, lon: float, alt_rel_m: float):
    """A NAV_RALLY_POINT item (altitude relative to home; positions to 1e-7°, altitude to 1 cm)."""
    from mission_planner.mission import FRAME_GLOBAL_RELATIVE_ALT, NAV_RALLY_POINT, MissionItem

    return MissionItem(NAV_RALLY_POINT, FRAME_GLOBAL_RELATIVE_ALT, (0.0, 0.0, 0.0, 0.0), round(lat, 7), round(lon, 7),
                       round(alt_rel_m, 2), True, {})


def user_rally_items(scenario) -> list:
    """[[rally]] points as rally items."""
    return [rally_item(lat, lon, alt) for lat, lon, alt in scenario.rally]


def _optimise_legs(scenario, paper_collision: bool, callback, home_leg: bool = False, last=None, jobs: int = 1):
    """The optimiser on each leg between consecutive goals ([[goals]]; one leg without them), each with
    the scenario's [planner] settings and seed + leg index. Returns (result, points S..T with the goals
    in them, indices of the intermediate goals, dividing points, collision clearance). `home_leg` plans
    one more leg, from the last goal back to the start, which the goal then joins as an intermediate
    one."""
    import dataclasses

    from mission_planner.optimizers import run_optimizer
    from mission_planner.optimizers.base import OptimizerResult

    pl = scenario.planner
    stops = [scenario.start, *np.asarray(scenario.via).reshape(-1, 3), scenario.goal]
    if home_leg:
        stops.append(scenario.start)
    if last is not None:  # a landing: one more planned leg, to the approach loiter's centre
        stops.append(np.asarray(last, float))
    parts, results, goal_idx = [], [], []
    divisions_used, clearance = None, None
    for k in range(len(stops) - 1):
        leg = scenario if len(stops) == 2 else dataclasses.replace(
            scenario, start=np.asarray(stops[k], float), goal=np.asarray(stops[k + 1], float), via=np.zeros((0, 3)),
            planner=dataclasses.replace(pl, seed=pl.seed + k))
        problem = build_problem(leg, paper_collision)
        problem.jobs = jobs
        c, d = problem.clearance_m, problem.divisions
        clearance = c if clearance is None else min(clearance, c)
        divisions_used = d if divisions_used is None else max(divisions_used, d)
        r = run_optimizer(pl.algorithm, problem, seed=leg.planner.seed, iterations=pl.iterations,
                          particles=pl.particles, callback=callback if k == 0 else None,
                          stall_iterations=int(pl.stall_iterations) or None, **pl.params)
        pts = problem.full(r.route[None])[0]
        if k > 0:
            goal_idx.append(sum(len(p) for p in parts) - 1)
        parts.append(pts if k == 0 else pts[1:])
        results.append(r)
    if len(results) == 1:
        return results[0], parts[0], [], divisions_used, clearance
    points = np.vstack(parts)
    terms = {t: float(sum(r.terms[t] for r in results)) for t in results[0].terms}
    gcs = [r.gc for r in results]
    combined = OptimizerResult(
        results[0].algorithm, pl.seed, points[1:-1], float(sum(r.cost for r in results)), terms,
        all(r.feasible for r in results), [float(sum(h)) for h in zip(*(r.history for r in results), strict=False)],
        None if any(g is None for g in gcs) else max(gcs), int(sum(r.evaluations for r in results)),
        float(sum(r.runtime_s for r in results)), {**results[0].params, "legs": len(results)},
        stopped_by="/".join(dict.fromkeys(r.stopped_by for r in results)))
    return combined, points, goal_idx, divisions_used, clearance


def landing_for(scenario, ending: str | None):
    """The landing pattern of the scenario's [mission] landing (None without one)."""
    from mission_planner.export.builder import loiter_radius_m
    from mission_planner.flight import landing_pattern

    landing = getattr(scenario.mission, "landing", None)
    if landing is None:
        return None
    if ending not in (None, "land"):
        raise MissionPlannerError(f"ending {ending!r}: the scenario's [mission] landing ends the mission with a "
                                  "landing; leave --ending out (or use land)")
    return landing_pattern(scenario, landing, loiter_radius_m(scenario.vehicle))


def goal_stops(scenario, points: np.ndarray, goal_idx: list[int]) -> dict[int, tuple[str, int]]:
    """Route index → (name, loiter turns) of each intermediate goal: the turns the scenario asks for, or
    one circle where the join's heading change is sharper than max_turn_deg (the legs were planned
    apart, so the one arriving and the one leaving may meet at any angle)."""
    from mission_planner.flight import turn_angles_deg

    out = {}
    names = list(getattr(scenario, "goal_names", []) or [])
    turns = list(getattr(scenario, "goal_loiter_turns", []) or [])
    theta = turn_angles_deg(points) if len(points) > 2 else np.zeros(len(points))
    for n, j in enumerate(goal_idx):
        want = turns[n] if n < len(turns) else 0
        if want == 0 and theta[j] > scenario.vehicle.max_turn_deg:
            want = 1
        out[j] = (names[n] if n < len(names) else "", want)
    return out


def plan_route(scenario, *, firmware: str, ending: str | None, altitude_frame: str,
               paper_collision: bool = False, callback=None, repair: bool = True, fence: bool = False,
               fence_threats: bool = False, jobs: int = 1) -> PlanResult:
    """Plan, build and prove a mission for `scenario` with its [planner] settings (see the module):
    optimise each leg, thin the route, choose the takeoff, build the mission and prove it as flown
    (repairing low legs), make the failsafe return safe, report. `fence` writes the scenario's no-fly
    zones as the mission's geofence (and `fence_threats` the threats as circles); see `fence_scenario`.
    `jobs` threads measure the swarm (the route does not depend on it)."""
    from mission_planner.export.builder import DEFAULT_ENDING
    from mission_planner.flight import FlightModel

    scenario, fence_zones = fence_scenario(scenario, fence, fence_threats)
    landing = landing_for(scenario, ending)
    if landing is not None:
        ending = "land"
    # With [[goals]], an RTL ending comes home over a planned last leg (not the whole route flown back).
    home_leg = len(np.asarray(scenario.via).reshape(-1, 3)) > 0 and (ending or DEFAULT_ENDING.get(firmware)) == "rtl"
    result, points, goal_idx, divisions_used, clearance = _optimise_legs(
        scenario, paper_collision, callback, home_leg, None if landing is None else landing.centre, jobs)
    if not np.all(np.isfinite(points)):
        raise MissionPlannerError("the optimizer returned a non-finite route")
    notes: list[str] = [f"terrain: {n}" for n in scenario.terrain.dem.notes]
    points, goal_idx, home, dropped = _thin_route(scenario, points, goal_idx, notes)
    model = FlightModel.of(scenario, firmware=firmware)
    heading, takeoff_alt = _takeoff(scenario, home, points, model, notes)

    def build(pts):
        return _build_and_prove(scenario, pts, model, firmware=firmware, ending=ending,
                                altitude_frame=altitude_frame, heading=heading, takeoff_alt=takeoff_alt,
                                goal_idx=goal_idx, home_leg=home_leg, landing=landing, fence_zones=fence_zones)

    points, route_lla, mission, check, notes = _built(scenario, points, build, repair, notes)
    if dropped:
        notes.append(f"{dropped} waypoint(s) within the acceptance radius ({scenario.vehicle.acceptance_radius_m:g} m)"
                     " of the previous one were dropped: an autopilot counts both as reached at once")
    rtl_m = model.rtl_m
    if mission is not None and check.failsafe is not None and check.failsafe.share_safe < 1.0:
        rtl_m, fs_notes = make_failsafe_safe(scenario, mission, check, model)
        notes.extend(fs_notes)
    report = _plan_report(scenario, result, check, mission, route_lla, notes, firmware=firmware, ending=ending,
                          altitude_frame=altitude_frame, divisions_used=divisions_used, clearance=clearance,
                          heading=heading, takeoff_alt=takeoff_alt, rtl_m=rtl_m)
    return PlanResult(result, points, route_lla, mission, check, notes, report)


ANYTIME_SEED_STEP = 7919  # run k of anytime planning uses seed + k * this (a prime: no two runs share a seed)
ANYTIME_GROWTH = 1.5  # each further run gets this many times the iterations of the one before (at most 4 x)


def plan_anytime(scenario, *, time_limit_s: float | None = None, restarts: int | None = None, progress=None,
                 **kwargs) -> PlanResult:
    """Anytime planning: `plan_route` with the scenario's seed, and while no run has found a route the proof
    passes, again with the next seed (seed + k × ANYTIME_SEED_STEP) and a larger budget (iterations ×
    ANYTIME_GROWTH per run, at most 4 ×), within `time_limit_s` ([planner] time_limit_s) and at most
    `restarts` further runs ([planner] restarts). It stops at the first flyable route; a run is started only
    when the time left is expected to cover it (`expected`: the fastest time per iteration measured so far).
    Every run is DCA*PSO (or the scenario's algorithm) with the scenario's objective ([planner]
    altitude_weight); only the seed and the budget change. The same seed gives the same route wherever no
    run is cut short by the time limit. The report's "anytime" says what was done; `restarts` 0 (or a time
    limit of 0) is one run, as before. `progress(k, seed, iterations)` is told of each run after the first.

    With `jobs` ≥ 2 the first run measures its swarm on that many threads; the restarts, if any, then run
    side by side, one per process (`_parallel_restarts`), and are taken in seed order: the route chosen is the
    one a single core would choose (the first flyable run), found sooner.

    The time limit is planning time: seconds numba spends compiling the kernels meanwhile (a fresh install's
    first plan: ~80 s on a 2-core VM) are not counted (`_PlanningClock`), and the report says how many there were
    ("anytime" "compile_s")."""
    with _PlanningClock() as clock:
        return _anytime(scenario, clock, time_limit_s, restarts, progress, kwargs)


class _PlanningClock:
    """Wall seconds since it was entered less the seconds numba spent compiling meanwhile: numba broadcasts a
    "numba:compile" event around every compile (`Dispatcher.compile`, numba/core/dispatcher.py), and its
    `TimingListener` (numba/core/event.py) sums them, a compile inside a compile once. A kernel loaded from the
    cache is no compile."""

    def __enter__(self):
        import time

        from numba.core import event

        self._listener = event.TimingListener()
        event.register("numba:compile", self._listener)
        self._t0 = time.monotonic()
        return self

    def __exit__(self, *exc) -> None:
        from numba.core import event

        event.unregister("numba:compile", self._listener)

    def compiling(self) -> float:
        """Seconds spent compiling so far."""
        return self._listener.duration if self._listener.done else 0.0

    def now(self) -> float:
        """Seconds of planning so far."""
        import time

        return time.monotonic() - self._t0 - self.compiling()


def _anytime(scenario, clock: _PlanningClock, time_limit_s, restarts, progress, kwargs: dict) -> PlanResult:
    """`plan_anytime`'s runs, timed by `clock`."""
    pl = scenario.planner
    limit = pl.time_limit_s if time_limit_s is None else time_limit_s
    most = pl.restarts if restarts is None else restarts
    jobs = int(kwargs.get("jobs") or 1)
    runs: list[dict] = []
    best, chosen = None, 0  # the first run with the fewest violations (a flyable one has none), its number

    def iterations_of(k: int) -> int:
        return int(round(pl.iterations * min(4.0, ANYTIME_GROWTH ** k)))

    def run_of(k: int):
        return scenario.with_planner(seed=pl.seed + k * ANYTIME_SEED_STEP, iterations=iterations_of(k))

    def record(k: int, planned: PlanResult, seconds: float) -> None:
        nonlocal best, chosen
        run = run_of(k)
        runs.append({"run": k + 1, "seed": run.planner.seed, "iterations": run.planner.iterations,
                     "flyable": bool(planned.feasible), "violations": _violations(planned),
                     "seconds": round(seconds, 2)})
        if best is None or runs[-1]["violations"] < runs[chosen - 1]["violations"]:
            best, chosen = planned, k + 1

    t = clock.now()
    planned = plan_route(run_of(0), **kwargs)
    record(0, planned, clock.now() - t)

    def expected(k: int) -> float:
        """Run k's expected time: the fastest seconds per iteration measured so far times its iterations. The
        first run alone carries the process's first calls (loading the cached kernels, ~0.5 s), so while only it
        is measured and half the limit is left, a restart is expected to take at most a quarter of the limit."""
        seconds = min(r["seconds"] / max(r["iterations"], 1) for r in runs) * iterations_of(k)
        if len(runs) == 1 and clock.now() <= 0.5 * limit:
            seconds = min(seconds, 0.25 * limit)
        return seconds

    parallel = 0
    if not planned.feasible and most > 0:
        if jobs >= 2 and most >= 2 and _can_fork():
            parallel = min(jobs, most)

            def fits(k: int) -> bool:  # run k's expected time fits in what is left
                return clock.now() + expected(k) <= limit

            for k, planned, seconds in _parallel_restarts(run_of, kwargs, most, parallel, fits, progress):
                record(k, planned, seconds)
                if planned.feasible:
                    break
        else:
            k = 1
            while k <= most and clock.now() + expected(k) <= limit:
                run = run_of(k)
                if progress is not None:
                    progress(k, run.planner.seed, run.planner.iterations)
                t = clock.now()
                planned = plan_route(run, **kwargs)
                record(k, planned, clock.now() - t)
                if planned.feasible:
                    break
                k += 1
    total = round(clock.now(), 2)
    compiled = round(clock.compiling(), 2)
    stopped = ("a flyable route" if best.feasible else
               f"{len(runs)} runs, the most allowed" if len(runs) > most else f"the time limit ({limit:g} s)")
    best.report["anytime"] = {"runs": runs, "time_limit_s": limit, "restarts": most, "seconds": total,
                              "compile_s": compiled, "stopped_by": stopped, "chosen_run": chosen,
                              "parallel_restarts": parallel}
    if len(runs) > 1:
        side = f", restarts {parallel} at a time" if parallel else ""
        best.notes.append(
            f"anytime planning: {len(runs)} runs in {total:g} s (seeds {', '.join(str(r['seed']) for r in runs)}; "
            f"iterations up to {runs[-1]['iterations']}{side}"
            + (f"; {compiled:g} s more compiling the kernels, not counted" if compiled >= 0.5 else "")
            + f"); stopped by {stopped}"
            + ("" if best.feasible else "; none flyable, the run with the fewest violations is reported"))
    return best


def _can_fork() -> bool:
    """Restarts run side by side in forked processes (the scenario shared copy-on-write); where the platform
    has no fork (Windows) they run one after the other."""
    import multiprocessing as mp

    return "fork" in mp.get_all_start_methods()


_RESTART_JOB: dict = {}  # what a forked restart process runs (set before the fork, read in the child)


def _restart_child(k: int):
    """One anytime restart in a forked process: (k, its PlanResult, its wall time)."""
    import time as _time

    t = _time.monotonic()
    planned = plan_route(_RESTART_JOB["run_of"](k), **_RESTART_JOB["kwargs"])
    return k, planned, _time.monotonic() - t


def _parallel_restarts(run_of, kwargs: dict, most: int, workers: int, fits, progress):
    """Yields (k, PlanResult, seconds) for restarts k = 1, 2, … in order, run `workers` at a time in forked
    processes (each on one thread: the scenario, its DEM and the compiled kernels are shared copy-on-write).
    A restart is started while a worker is free and `fits(k)`; the rest are stopped when the caller stops
    reading (the first flyable run)."""
    import multiprocessing as mp

    _RESTART_JOB.update(run_of=run_of, kwargs=dict(kwargs, jobs=1, callback=None))
    pool = mp.get_context("fork").Pool(processes=workers)
    try:
        pending: dict[int, object] = {}
        next_k = 1

        def submit() -> None:
            nonlocal next_k
            while len(pending) < workers and next_k <= most and fits(next_k):
                run = run_of(next_k)
                if progress is not None:
                    progress(next_k, run.planner.seed, run.planner.iterations)
                pending[next_k] = pool.apply_async(_restart_child, (next_k,))
                next_k += 1

        submit()
        k = 1
        while k in pending:
            _, planned, seconds = pending.pop(k).get()
            yield k, planned, seconds
            k += 1
            submit()
    finally:
        pool.terminate()
        pool.join()
        _RESTART_JOB.clear()


def _violations(planned: PlanResult) -> int:
    """How many limits the proof found broken (a run that built no mission counts as the worst)."""
    if planned.mission is None or planned.check is None:
        return 10**9
    return len(planned.check.violations)


def _thin_route(scenario, points, goal_idx, notes):
    """The route without waypoints an autopilot would count as reached with the one before, nor those
    inside the takeoff climb-out; (points, goal indices, home over the DEM, how many were dropped close)."""
    points, dropped, goal_idx = drop_close_waypoints(points, scenario.vehicle.acceptance_radius_m, goal_idx)
    home = np.array([points[0, 0], points[0, 1],
                     float(scenario.terrain.elevation(points[:1, 0], points[:1, 1], strict=False)[0])])
    points, climbing = drop_climb_out_waypoints(points, home, scenario.vehicle,
                                                goal_idx[0] if goal_idx else None)
    goal_idx = [j - climbing for j in goal_idx]
    if climbing:
        notes.append(f"{climbing} waypoint(s) within the takeoff climb-out of home (the climb to the start's "
                     "altitude and a turn) were dropped: the aircraft is still climbing there")
    return points, goal_idx, home, dropped


def _takeoff(scenario, home, points, model, notes) -> tuple[float | None, float]:
    """(launch heading, takeoff altitude AMSL): the scenario's heading if given, else one whose climb-out
    clears the terrain and meets the first leg within the climb/dive limits (`flight.choose_takeoff`)."""
    from mission_planner.flight import choose_takeoff

    heading = scenario.mission.takeoff_heading_deg
    takeoff_alt = float(points[0, 2])
    if np.isfinite(home[2]):
        chosen = choose_takeoff(scenario, home, takeoff_alt, points[1], model, heading_deg=heading)
        if chosen is None:
            notes.append("takeoff: no launch heading and takeoff altitude give a climb-out clear of the terrain "
                         "and a first leg within the climb/dive limits (see the violations)")
        else:
            heading, takeoff_alt = chosen
    return heading, takeoff_alt


def _build_and_prove(scenario, pts, model, *, firmware, ending, altitude_frame, heading, takeoff_alt, goal_idx,
                     home_leg, landing, fence_zones):
    """(route lat/lon/alt, mission, builder notes, proof): the mission of route `pts` with its takeoff,
    goals, ending, fence and rally points, checked as flown."""
    from mission_planner.airspace import fence_items
    from mission_planner.checks import check_mission
    from mission_planner.export import build_mission

    lla = scenario.to_geodetic(pts)
    m, n = build_mission(scenario, lla, firmware=firmware, ending=ending, altitude_frame=altitude_frame,
                         launch_heading_deg=heading, takeoff_alt_m=takeoff_alt,
                         goals=goal_stops(scenario, pts, goal_idx), planned_return=home_leg, landing=landing)
    m.fence = fence_items(fence_zones)
    m.rally = user_rally_items(scenario)
    return lla, m, n, check_mission(scenario, m, model)


def _built(scenario, points, build, repair: bool, notes):
    """The route built and proven, with up to REPAIR_ROUNDS clearance repairs while they help; a route
    the builder cannot turn into a mission (a waypoint under the ground) yields mission None and the
    polyline check. (points, route lla, mission, check, notes)."""
    from mission_planner.checks import check_route

    route_lla = scenario.to_geodetic(points)
    try:
        route_lla, mission, build_notes, check = build(points)
        if repair:
            for _ in range(REPAIR_ROUNDS):
                raised = clearance_repair(points, check)
                if raised is None:
                    break
                trial = build(raised)
                if not _repair_helped(trial[3], check):
                    break
                points = raised
                route_lla, mission, build_notes, check = trial
                notes.append("clearance repair: waypoints of legs the proof found low were raised by their "
                             "deficit (plan --no-repair switches this off)")
        notes = build_notes + notes
    except MissionFileError as exc:
        check = check_route(scenario, points)
        if check.feasible:
            raise
        mission = None
        notes.append(f"no mission can be built from this route: {exc}")
    return points, route_lla, mission, check, notes


def objective_text(altitude_weight: float) -> str:
    """What `plan` minimised, named (the report's "objective")."""
    if altitude_weight == 1.0:
        return "F = J_length + J_altitude + J_threat + C (the paper's (5))"
    return (f"F = J_length + {altitude_weight:g} × J_altitude + J_threat + C (the paper's (5) weighs J_altitude 1: "
            f"[planner] altitude_weight / plan --altitude-weight 1)")


def _plan_report(scenario, result, check, mission, route_lla, notes, *, firmware, ending, altitude_frame,
                 divisions_used, clearance, heading, takeoff_alt, rtl_m) -> dict:
    """The JSON report of a plan (`plan --report`)."""
    from mission_planner.terrain.datum import altitudes_note

    pl = scenario.planner
    dem = scenario.terrain.dem
    return {
        "scenario": str(scenario.path), "algorithm": result.algorithm, "seed": pl.seed,
        "terrain": {"dem": dem.source, "altitude_datum": dem.vertical_datum or "unknown",
                    "altitude_datum_note": altitudes_note(dem.vertical_datum), "notes": list(dem.notes)},
        "waypoint_count": pl.waypoints, "particles": pl.particles, "iterations": pl.iterations,
        "divisions": pl.divisions, "collision_divisions": divisions_used, "collision_clearance_m": clearance,
        "params": result.params,
        "objective": objective_text(scenario.planner.altitude_weight),
        "cost": {"total": result.cost, **result.terms},
        "feasible": bool(mission is not None and check.feasible),
        "cost_feasible": result.feasible, "violations": [v.to_dict() for v in check.violations],
        "check": check.to_dict(), "gc": result.gc, "history": result.history,
        "runtime_s": result.runtime_s, "evaluations": result.evaluations,
        "stopped_by": result.stopped_by, "iterations_run": len(result.history) - 1,
        "launch_heading_deg": None if heading is None else round(float(heading), 1),
        "takeoff_alt_amsl_m": round(takeoff_alt, 2),
        "rtl_altitude_m": rtl_m,
        "rally_points": [] if mission is None else [{"lat": i.x, "lon": i.y, "alt_rel_m": i.z} for i in mission.rally],
        "waypoints": [{"lat": float(a), "lon": float(b), "alt_amsl_m": float(c)} for a, b, c in route_lla],
        "mission": {"firmware": firmware, "ending": ending or "default", "altitude_frame": altitude_frame,
                    "items": len(mission.items) if mission else 0, "notes": notes},
    }
