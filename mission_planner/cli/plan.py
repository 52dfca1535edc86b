"""`mission-planner plan` (scenario → checked mission file) and `show` (route on the terrain)."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import click

from mission_planner.errors import MissionPlannerError


def _parse_params(values: tuple[str, ...]) -> dict:
    """--param KEY=VALUE pairs (numbers, true/false, or comma lists of numbers)."""
    out = {}
    for text in values:
        if "=" not in text:
            raise click.BadParameter(f"{text!r}: expected KEY=VALUE", param_hint="--param")
        key, raw = (s.strip() for s in text.split("=", 1))
        low = raw.lower()
        if low in ("true", "false"):
            out[key] = low == "true"
            continue
        try:
            out[key] = [float(v) for v in raw.split(",")] if "," in raw else float(raw)
        except ValueError:
            raise click.BadParameter(f"{text!r}: VALUE must be a number, true/false or a comma list",
                                     param_hint="--param") from None
        if isinstance(out[key], float) and out[key].is_integer() and "." not in raw:
            out[key] = int(out[key])
    return out


@click.command()
@click.argument("scenario_path", metavar="SCENARIO.toml", type=click.Path(dir_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="Mission file to write: .plan (QGroundControl), .waypoints (Mission Planner), .geojson, .kml.")
@click.option("--algorithm", help="Optimizer (default: the scenario's [planner] algorithm, dcastar-pso).")
@click.option("--seed", type=click.IntRange(0), help="Random seed; the same seed gives the same route.")
@click.option("--waypoints", type=click.IntRange(1, 1000), help="Free waypoints between start and goal (Nw).")
@click.option("--particles", type=click.IntRange(4, 100000), help="Swarm size (m).")
@click.option("--iterations", type=click.IntRange(1, 1000000), help="Iterations (t_max).")
@click.option("--divisions", type=click.IntRange(1, 100), help="Dividing points per segment (Nd).")
@click.option("--param", "params", multiple=True, metavar="KEY=VALUE",
              help="Algorithm parameter, e.g. --param w=0.73 --param dc=false (repeatable).")
@click.option("--firmware", type=click.Choice(["ardupilot", "px4"]), help="Autopilot (default: [mission]).")
@click.option("--ending", type=click.Choice(["rtl", "loiter", "land"]),
              help="Mission ending (default: rtl on ArduPilot, land on PX4).")
@click.option("--altitude-frame", type=click.Choice(["amsl", "relative", "terrain"]),
              help="Waypoint altitude frame (default: [mission] altitude_frame, amsl).")
@click.option("--report", "report_path", type=click.Path(dir_okay=False), help="Write a JSON report here.")
@click.option("--allow-infeasible", is_flag=True,
              help="Write the mission even when the fixed-wing checker finds violations (exit 1 still).")
@click.option("--paper-collision", is_flag=True,
              help="Test only Nd dividing points per segment against the ground itself, as the paper does "
                   "(default: dividing points at DEM resolution against ground + 1.25 x min_clearance_m, so "
                   "that the route passes the checker).")
@click.option("--progress/--no-progress", default=None, help="Progress bar (default: on a terminal only).")
def plan(scenario_path, output, algorithm, seed, waypoints, particles, iterations, divisions, params, firmware,
         ending, altitude_frame, report_path, allow_infeasible, paper_collision, progress):
    """Plan a route for SCENARIO.toml and write it as a checked fixed-wing mission.

    Flags override the scenario's [planner] and [mission] tables. The route is checked against the
    vehicle's turn, climb/dive and clearance limits and the threats before anything is written; an
    infeasible route exits 1 with the violations listed (written only with --allow-infeasible).
    """
    from mission_planner.checks import check_route
    from mission_planner.cost import Problem
    from mission_planner.export import build_mission, format_for, write_mission
    from mission_planner.optimizers import REGISTRY, run_optimizer
    from mission_planner.scenario import _check_algorithm_params, load_scenario

    fmt = format_for(output)
    scenario = load_scenario(scenario_path)
    if algorithm is not None and algorithm not in REGISTRY:
        raise click.BadParameter(f"{algorithm!r}: choose one of {', '.join(REGISTRY)}", param_hint="--algorithm")
    extra = _parse_params(params)
    base_params = scenario.planner.params if algorithm in (None, scenario.planner.algorithm) else {}
    scenario = scenario.with_planner(algorithm=algorithm, seed=seed, waypoints=waypoints, particles=particles,
                                     iterations=iterations, divisions=divisions,
                                     params={**base_params, **extra})
    _check_algorithm_params("--param", scenario.planner)
    pl = scenario.planner
    ms = scenario.mission
    firmware = firmware or ms.firmware
    altitude_frame = altitude_frame or ms.altitude_frame
    ending = ending or ms.ending
    # The paper tests Nd dividing points per segment against the ground itself. A mission must keep
    # min_clearance_m at DEM resolution along every leg (the checker), so by default `plan` tests
    # enough dividing points for a leg three times the mean leg at DEM resolution, against the ground
    # plus 1.25 × min_clearance_m (the margin absorbs what falls between the points and turn arcs).
    if paper_collision:
        clearance, divisions_used = 0.0, pl.divisions
    else:
        clearance = 1.25 * scenario.vehicle.min_clearance_m
        mean_leg = float(math.dist(scenario.start, scenario.goal)) / (pl.waypoints + 1)
        divisions_used = max(pl.divisions, min(200, math.ceil(3.0 * mean_leg / scenario.terrain.resolution_m)))
    problem = Problem(scenario, divisions=divisions_used, clearance_m=clearance)

    show = sys.stderr.isatty() if progress is None else progress
    bar = None
    callback = None
    if show:
        bar = click.progressbar(length=pl.iterations + 1, label=f"{pl.algorithm} Nw={pl.waypoints}",
                                file=sys.stderr, show_pos=True,
                                item_show_func=lambda s: s)

        def callback(it, tracker):
            bar.update(1, f"best F {tracker.best_cost:.4f} feasible {'yes' if tracker.gc is not None else 'not yet'}")

        bar.__enter__()
    try:
        result = run_optimizer(pl.algorithm, problem, seed=pl.seed, iterations=pl.iterations,
                               particles=pl.particles, callback=callback, **pl.params)
    finally:
        if bar is not None:
            bar.__exit__(None, None, None)

    import numpy as np

    points = problem.full(result.route[None])[0]
    points, dropped = drop_close_waypoints(points, scenario.vehicle.acceptance_radius_m)
    route_lla = scenario.to_geodetic(points)
    check = check_route(scenario, points)
    from mission_planner.errors import MissionFileError

    try:
        mission, notes = build_mission(scenario, route_lla, firmware=firmware, ending=ending,
                                       altitude_frame=altitude_frame)
    except MissionFileError as exc:
        if check.feasible:
            raise
        # An infeasible route the builder cannot turn into a mission (a waypoint under the ground).
        mission, notes = None, [f"no mission can be built from this route: {exc}"]
    if dropped:
        notes.append(f"{dropped} waypoint(s) within the acceptance radius ({scenario.vehicle.acceptance_radius_m:g} m)"
                     " of the previous one were dropped: an autopilot counts both as reached at once")
    report = {
        "scenario": str(scenario_path), "algorithm": result.algorithm, "seed": pl.seed,
        "waypoint_count": pl.waypoints, "particles": pl.particles, "iterations": pl.iterations,
        "divisions": pl.divisions, "collision_divisions": divisions_used, "collision_clearance_m": clearance,
        "params": result.params,
        "cost": {"total": result.cost, **result.terms}, "feasible": bool(check.feasible),
        "cost_feasible": result.feasible, "violations": [v.to_dict() for v in check.violations],
        "check": check.to_dict(), "gc": result.gc, "history": result.history,
        "runtime_s": result.runtime_s, "evaluations": result.evaluations,
        "waypoints": [{"lat": float(a), "lon": float(b), "alt_amsl_m": float(c)} for a, b, c in route_lla],
        "mission": {"file": str(output), "format": fmt, "firmware": firmware, "ending": ending or "default",
                    "altitude_frame": altitude_frame, "items": len(mission.items) if mission else 0,
                    "notes": notes},
    }
    if not np.all(np.isfinite(points)):
        raise MissionPlannerError("the optimizer returned a non-finite route")
    written = False
    if mission is not None and (check.feasible or allow_infeasible):
        write_mission(mission, output, fmt, threats_lla=scenario.threats_lla)
        written = True
    report["mission"]["written"] = written
    if report_path:
        from mission_planner.export.atomic import atomic_write_text

        atomic_write_text(report_path, json.dumps(report, indent=2, allow_nan=False, default=_json_default) + "\n")

    gc = "never" if result.gc is None else f"iteration {result.gc}"
    click.echo(f"{result.algorithm}: F = {result.cost:.4f} (length {result.terms['length']:.3f}, altitude "
               f"{result.terms['altitude']:.3f}, threat {result.terms['threat']:.3f}), first feasible gbest: {gc}, "
               f"{result.evaluations} evaluations in {result.runtime_s:.2f} s")
    for note in notes:
        click.echo(f"note: {note}")
    if check.feasible:
        click.echo(f"checked: feasible; minimum clearance {check.min_clearance_m:.1f} m; "
                   f"wrote {output} ({len(mission.items)} items)")
        return
    click.echo(f"checked: {len(check.violations)} violation(s):", err=True)
    for v in check.violations:
        click.echo(f"  {v.kind} {v.element} {v.index}: {v.message}", err=True)
    if written:
        click.echo(f"wrote {output} anyway (--allow-infeasible)", err=True)
    else:
        click.echo(f"not written: {output} (use --allow-infeasible to write it anyway)", err=True)
    sys.exit(1)


def drop_close_waypoints(points, min_distance_m: float):
    """The route without interior waypoints closer than `min_distance_m` (horizontally) to the last one
    kept, and how many were dropped. S and T stay."""
    import numpy as np

    keep = [0]
    for k in range(1, len(points) - 1):
        if float(np.hypot(*(points[k, :2] - points[keep[-1], :2]))) >= min_distance_m:
            keep.append(k)
    keep.append(len(points) - 1)
    return points[keep], len(points) - len(keep)


def _json_default(value):
    import numpy as np

    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


@click.command()
@click.argument("scenario_path", metavar="SCENARIO.toml", type=click.Path(dir_okay=False))
@click.argument("mission_path", metavar="MISSION", type=click.Path(dir_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="Picture to write (.png, .svg, .pdf), or with --html an interactive 3-D page (.html).")
@click.option("--html", "as_html", is_flag=True, help="Write an interactive 3-D HTML page instead of a picture.")
def show(scenario_path, mission_path, output, as_html):
    """Draw MISSION's route over SCENARIO's terrain: hillshaded contour map beside a 3-D view."""
    from mission_planner.export import read_mission
    from mission_planner.plots import mission_route_lla, route_figure, route_html
    from mission_planner.scenario import load_scenario

    scenario = load_scenario(scenario_path)
    mission = read_mission(mission_path)
    route_lla = mission_route_lla(scenario, mission)
    title = f"{scenario.name}: {Path(mission_path).name}"
    if as_html:
        route_html(scenario, {"route": route_lla}, output, title=title)
    else:
        route_figure(scenario, {"route": route_lla}, output, title=title)
    click.echo(f"wrote {output}")


COMMANDS = [plan, show]
