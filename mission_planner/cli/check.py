"""`mission-planner check` and `profile`: a mission file judged against a scenario's terrain and vehicle."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from mission_planner.cli.options import FiniteRange, OutputFile


def _load(scenario_path: str, mission_path: str, rtl_altitude_m: float | None = None, firmware: str | None = None):
    from mission_planner.checks import check_mission
    from mission_planner.export import read_mission
    from mission_planner.flight import FlightModel
    from mission_planner.scenario import load_scenario

    scenario = load_scenario(scenario_path)
    mission = read_mission(mission_path)
    from mission_planner.export.qgc_plan import fill_calculated_above_terrain

    for note in fill_calculated_above_terrain(mission, lambda la, lo: scenario.terrain.elevation_latlon(
            la, lo, strict=False), scenario.terrain.source):
        click.echo(f"note: {note}", err=True)
    model = FlightModel.for_mission(scenario, mission, firmware=firmware, rtl_altitude_m=rtl_altitude_m)
    return scenario, check_mission(scenario, mission, model)


_rtl = click.option("--rtl-altitude", "rtl_altitude_m", type=FiniteRange(min=0.0, max=10000.0), default=None,
                    help="the vehicle's RTL altitude above home, m (default: [mission] rtl_altitude_m, else the "
                         "firmware's: ArduPlane RTL_ALTITUDE 100 m, PX4 RTL_RETURN_ALT 60 m)")
_firmware = click.option("--firmware", type=click.Choice(["ardupilot", "px4"]), default=None,
                         help="whose flying to model (default: the file's firmware, else [mission] firmware)")


def violation_line(v) -> str:
    """One line per violation: kind, waypoint/leg index, value, limit, then the sentence."""
    from mission_planner.checks import UNITS

    unit = UNITS[v.kind]
    element = "wp" if v.element == "waypoint" else "leg"
    return (f"{v.kind:<10} {element} {v.index:<4} value {v.value:10.1f} {unit:<3}  limit {v.limit:8.1f} {unit:<3}  "
            f"{v.message}")


@click.command("check")
@click.argument("scenario_file", metavar="SCENARIO.toml", type=click.Path(dir_okay=False))
@click.argument("mission_file", metavar="MISSION.plan", type=click.Path(dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print the report as one JSON object.")
@_rtl
@_firmware
def check(scenario_file: str, mission_file: str, as_json: bool, rtl_altitude_m: float | None,
          firmware: str | None) -> None:
    """Check a mission (.plan or .waypoints) as the autopilot flies it against the scenario's terrain,
    threats and fixed-wing limits.

    The path judged is the flown one: the takeoff climb on the launch heading and the turn after it,
    the turn arcs, the landing glide and flare, loiters, and the RTL at the vehicle's RTL altitude.
    Every sample keeps min_clearance_m above the DEM except the climb-out and the glide near the
    runway (reported as terminal segments, which keep a smaller floor). One line per violation (kind,
    waypoint or leg, value, limit), then a summary with the failsafe RTL coverage. Exit status 0 when
    the mission is feasible, 1 when it breaks a limit, 2 on bad input.
    """
    _, report = _load(scenario_file, mission_file, rtl_altitude_m, firmware)
    if as_json:
        click.echo(json.dumps(report.to_dict(), indent=2, allow_nan=False))
    else:
        for v in report.violations:
            click.echo(violation_line(v))
        for line in report.summary_lines():
            click.echo(line)
    sys.exit(0 if report.feasible else 1)


@click.command("profile")
@click.argument("scenario_file", metavar="SCENARIO.toml", type=click.Path(dir_okay=False))
@click.argument("mission_file", metavar="MISSION.plan", type=click.Path(dir_okay=False))
@click.option("-o", "--output", default="profile.png", show_default=True, type=OutputFile(),
              help="Image to write (.png, .svg, .pdf).")
@_rtl
@_firmware
def profile(scenario_file: str, mission_file: str, output: str, rtl_altitude_m: float | None,
            firmware: str | None) -> None:
    """Draw the terrain profile along a mission as flown: ground, flight altitude, clearance floor,
    terminal segments, violations."""
    scenario, report = _load(scenario_file, mission_file, rtl_altitude_m, firmware)
    from mission_planner.plots.profile import draw_profile

    out = draw_profile(report, scenario.vehicle.min_clearance_m, output, title=Path(mission_file).name)
    click.echo(f"wrote {out} ({'feasible' if report.feasible else f'{len(report.violations)} violation(s)'})")


COMMANDS = [check, profile]
