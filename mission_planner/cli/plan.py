"""`mission-planner plan` (scenario → checked mission file) and `show` (route on the terrain)."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import sys
from pathlib import Path

import click

from mission_planner.cli.options import FiniteRange, OutputFile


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
@click.option("-o", "--output", required=True, type=OutputFile(),
              help="Mission file to write: .plan (QGroundControl), .waypoints (Mission Planner), .geojson, .kml.")
@click.option("--algorithm", help="Optimizer (default: the scenario's [planner] algorithm, dcastar-pso).")
@click.option("--seed", type=click.IntRange(0, 2**32 - 1), help="Random seed; the same seed gives the same route.")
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
@click.option("--report", "report_path", type=OutputFile(), help="Write a JSON report here.")
@click.option("--allow-infeasible", is_flag=True,
              help="Write the mission even when the fixed-wing checker finds violations (exit 1 still).")
@click.option("--paper-collision", is_flag=True,
              help="Test only Nd dividing points per segment against the ground itself, as the paper does "
                   "(default: dividing points at DEM resolution against ground + min_clearance_m + a margin "
                   "derived from the DEM's bends and TECS's lag, so that the route passes the proof).")
@click.option("--repair/--no-repair", default=True, show_default=True,
              help="Raise the waypoints of legs the proof finds too low by their deficit, and prove again.")
@click.option("--no-fly", "no_fly", multiple=True, type=click.Path(dir_okay=False, exists=True), metavar="FILE",
              help="No-fly zones from a GeoJSON, KML or KMZ file, or the geoFence of a QGroundControl .plan "
              "(repeatable), added to the scenario's [[no_fly]].")
@click.option("--fence", is_flag=True,
              help="Write the no-fly zones into the mission's geofence, so the autopilot enforces them; a "
              "MAVLink fence has no floor or ceiling, so they are then avoided at every altitude.")
@click.option("--fence-from-threats", is_flag=True,
              help="Also fence each threat as an exclusion circle of its radius (avoided at every altitude).")
@click.option("--takeoff-heading", "takeoff_heading_deg", type=FiniteRange(min=0.0, max=360.0), default=None,
              help="Launch heading, degrees true ([mission] takeoff_heading_deg): the takeoff climbs out on it "
              "(PX4 SIH always starts facing north: 0 flies there as proven).")
@click.option("--stall-iterations", type=click.IntRange(0, 1000000), default=None,
              help="A run stops once its best route is feasible and its F has improved by less than 0.1 % over "
              "this many iterations ([planner] stall_iterations, default 20; 0: every iteration is run).")
@click.option("--altitude-weight", type=FiniteRange(min=0.01, max=100.0), default=None,
              help="Weight of J_altitude in the cost F ([planner] altitude_weight, default 0.25; the paper's F: "
              "1): below 1 the route is shorter rather than lower above sea level.")
@click.option("--takeoff-climb", "takeoff_climb_deg", type=FiniteRange(min=1.0, max=45.0), default=None,
              help="The airframe's takeoff climb-out, degrees ([vehicle] takeoff_climb_deg): from the start of "
              "the takeoff run to the takeoff altitude, as `validate` measures it on a flight; the proof's "
              "predicted track ends the takeoff there (default: from the autopilot's parameters).")
@click.option("--time-limit", "time_limit_s", type=FiniteRange(min=0.0, max=86400.0), default=None,
              help="Anytime planning ([planner] time_limit_s, default 60): while no run has found a flyable "
              "route, run again with the next seed and a larger budget within this many seconds of planning (a "
              "fresh install's compiling of the kernels not counted). 0: one run.")
@click.option("--restarts", type=click.IntRange(0, 10000), default=None,
              help="Anytime planning: at most this many runs after the first ([planner] restarts, default 20; "
              "0 switches it off).")
@click.option("--jobs", type=click.IntRange(1, 1024), default=None,
              help="Threads measuring the swarm where a pass is large enough to gain from them, and anytime "
                   "restarts run side by side (default: every core). The route is the same for any number.")
@click.option("--progress/--no-progress", default=None, help="Progress bar (default: on a terminal only).")
def plan(scenario_path, output, algorithm, seed, waypoints, particles, iterations, divisions, params, firmware,
         ending, altitude_frame, report_path, allow_infeasible, paper_collision, repair, no_fly, fence,
         fence_from_threats, stall_iterations, altitude_weight, takeoff_heading_deg, takeoff_climb_deg, time_limit_s,
         restarts, jobs, progress):
    """Plan a route for SCENARIO.toml and write it as a checked fixed-wing mission.

    Flags override the scenario's [planner] and [mission] tables. The route is checked against the
    vehicle's turn, climb/dive and clearance limits and the threats before anything is written; an
    infeasible route exits 1 with the violations listed (written only with --allow-infeasible).
    """
    from mission_planner.export import format_for, write_mission
    from mission_planner.planning import plan_anytime

    fmt = format_for(output)
    scenario = _scenario_with_flags(scenario_path, algorithm, seed, waypoints, particles, iterations, divisions,
                                    params, no_fly)
    if (fence or fence_from_threats) and fmt != "plan":
        raise click.BadParameter(f"a {fmt} file holds no geofence; write a .plan (or upload the mission)",
                                 param_hint="--fence")
    scenario = scenario.with_planner(altitude_weight=None if altitude_weight is None else float(altitude_weight),
                                     stall_iterations=stall_iterations)
    if takeoff_heading_deg is not None:
        scenario = dataclasses.replace(scenario, mission=dataclasses.replace(
            scenario.mission, takeoff_heading_deg=float(takeoff_heading_deg) % 360.0))
    if takeoff_climb_deg is not None:
        scenario = dataclasses.replace(scenario, vehicle=dataclasses.replace(
            scenario.vehicle, takeoff_climb_deg=float(takeoff_climb_deg)))
    ms = scenario.mission
    with _progress_bar(scenario.planner, sys.stderr.isatty() if progress is None else progress) as callback:
        def again(k, seed_k, iterations):
            click.echo(f"anytime: no flyable route yet; run {k + 1} with seed {seed_k}, {iterations} iterations",
                       err=True)

        planned = plan_anytime(scenario, time_limit_s=time_limit_s, restarts=restarts, progress=again,
                               firmware=firmware or ms.firmware, ending=ending or ms.ending,
                               altitude_frame=altitude_frame or ms.altitude_frame, paper_collision=paper_collision,
                               callback=callback, repair=repair, fence=fence, fence_threats=fence_from_threats,
                               jobs=jobs or os.cpu_count() or 1)
    mission, report = planned.mission, planned.report
    report["mission"].update({"file": str(output), "format": fmt})
    written = False
    if mission is not None and (planned.feasible or allow_infeasible):
        write_mission(mission, output, fmt, threats_lla=scenario.threats_lla)
        written = True
        from mission_planner.export import format_warnings

        for warning in format_warnings(mission, fmt):
            click.echo(f"warning: {warning}", err=True)
    report["mission"]["written"] = written
    if report_path:
        from mission_planner.export.atomic import atomic_write_text

        atomic_write_text(report_path, json.dumps({"scenario": str(scenario_path), **report}, indent=2,
                                                  allow_nan=False, default=_json_default) + "\n")
    _say_outcome(planned, output, written)


def _scenario_with_flags(scenario_path, algorithm, seed, waypoints, particles, iterations, divisions, params,
                         no_fly):
    """The scenario with the command line's [planner] flags over its own, the algorithm and its
    parameters checked (`optimizers.resolve`, naming the file and key or --param), --no-fly zones added."""
    from mission_planner.airspace import add_zone_files
    from mission_planner.optimizers import REGISTRY, resolve
    from mission_planner.scenario import load_scenario

    scenario = load_scenario(scenario_path)
    if algorithm is not None and algorithm not in REGISTRY:
        raise click.BadParameter(f"{algorithm!r}: choose one of {', '.join(REGISTRY)}", param_hint="--algorithm")
    extra = _parse_params(params)
    base_params = {}
    if algorithm in (None, scenario.planner.algorithm):  # the scenario's own algorithm and parameters, checked
        resolve(scenario.planner.algorithm, scenario.planner.params, where=f"{scenario_path}: [planner.params]",
                where_name=f"{scenario_path}: [planner] algorithm:")
        base_params = scenario.planner.params
    scenario = scenario.with_planner(algorithm=algorithm, seed=seed, waypoints=waypoints, particles=particles,
                                     iterations=iterations, divisions=divisions,
                                     params={**base_params, **extra})
    resolve(scenario.planner.algorithm, scenario.planner.params, where="--param:")
    return add_zone_files(scenario, no_fly) if no_fly else scenario


@contextlib.contextmanager
def _progress_bar(pl, show: bool):
    """A progress bar over the iterations on stderr (when `show`): yields the optimiser's callback."""
    if not show:
        yield None
        return
    with click.progressbar(length=pl.iterations + 1, label=f"{pl.algorithm} Nw={pl.waypoints}", file=sys.stderr,
                           show_pos=True, item_show_func=lambda s: s) as bar:
        def callback(it, tracker):
            bar.update(1, f"best F {tracker.best_cost:.4f} feasible {'yes' if tracker.gc is not None else 'not yet'}")

        yield callback


def _say_outcome(planned, output, written: bool) -> None:
    """The optimiser's line, the notes, then the proof's verdict (exit 1 with the violations)."""
    result, check, mission = planned.result, planned.check, planned.mission
    gc = "never" if result.gc is None else f"iteration {result.gc}"
    click.echo(f"{result.algorithm}: F = {result.cost:.4f} (length {result.terms['length']:.3f}, altitude "
               f"{result.terms['altitude']:.3f}, threat {result.terms['threat']:.3f}), first feasible gbest: {gc}, "
               f"{result.evaluations} evaluations in {result.runtime_s:.2f} s"
               + (f", stopped at iteration {len(result.history) - 1}: no longer improving (--stall-iterations)"
                  if "stall" in result.stopped_by else ""))
    for note in planned.notes:
        click.echo(f"note: {note}")
    if planned.feasible:
        terminal = ", ".join(f"{t['phase']} {t['length_m']:.0f} m" for t in check.terminal) or "none"
        click.echo(f"checked as flown: feasible; minimum clearance {check.min_clearance_m:.1f} m outside the "
                   f"terminal segments ({terminal}); wrote {output} ({len(mission.items)} items)")
        return
    click.echo(f"checked as flown: {len(check.violations)} violation(s):", err=True)
    for v in check.violations:
        click.echo(f"  {v.kind} {v.element} {v.index}: {v.message}", err=True)
    if written:
        click.echo(f"wrote {output} anyway (--allow-infeasible)", err=True)
    else:
        click.echo(f"not written: {output} (use --allow-infeasible to write it anyway)", err=True)
    sys.exit(1)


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
@click.option("-o", "--output", required=True, type=OutputFile(),
              help="Picture to write (.png, .svg, .pdf), or with --html an interactive 3-D page (.html).")
@click.option("--html", "as_html", is_flag=True, help="Write an interactive 3-D HTML page instead of a picture.")
def show(scenario_path, mission_path, output, as_html):
    """Draw MISSION's route over SCENARIO's terrain: hillshaded contour map beside a 3-D view."""
    from mission_planner.export import read_mission
    from mission_planner.plots import mission_route_lla, route_figure, route_html
    from mission_planner.scenario import load_scenario

    scenario = load_scenario(scenario_path)
    mission = read_mission(mission_path)
    from mission_planner.airspace import with_mission_fence

    scenario = with_mission_fence(scenario, mission.fence)  # the mission's own geofence drawn with the zones
    route_lla = mission_route_lla(scenario, mission)
    title = f"{scenario.name}: {Path(mission_path).name}"
    if as_html:
        route_html(scenario, {"route": route_lla}, output, title=title)
    else:
        route_figure(scenario, {"route": route_lla}, output, title=title)
    click.echo(f"wrote {output}")


COMMANDS = [plan, show]
