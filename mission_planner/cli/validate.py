"""`mission-planner validate`: a flown log against its mission (and a scenario's terrain and threats)."""

from __future__ import annotations

import json
import sys

import click

from mission_planner.cli.options import FiniteRange, OutputFile


@click.command("validate")
@click.option("--plan", "plan", required=True, type=click.Path(dir_okay=False), help="mission (.plan or .waypoints)")
@click.option("--log", "log_path", required=True, type=click.Path(dir_okay=False), help=".BIN, .tlog or .ulg")
@click.option("--scenario", type=click.Path(dir_okay=False), default=None, help="scenario TOML (DEM, threats, vehicle)")
@click.option("--json", "as_json", is_flag=True, help="print the report as one JSON object")
@click.option("-o", "--output", type=OutputFile(), default=None, help="picture of the report (.png)")
@click.option("--terminal-radius", type=FiniteRange(min=0.0, max=5000.0), default=300.0, show_default=True,
              help="takeoff/landing area (m) reported apart, not judged for clearance")
@click.option("--max-cross-track", type=FiniteRange(min=0.0, max=1e5), default=150.0, show_default=True,
              help="fail above this (m)")
@click.option("--min-clearance", type=FiniteRange(min=0.0, max=5000.0), default=None,
              help="fail below this (m); default the vehicle's")
def validate(plan, log_path, scenario, as_json, output, terminal_radius, max_cross_track, min_clearance):
    """Validate a flight log against the mission flown (exit 0 pass, 1 fail, 2 bad input)."""
    from mission_planner.export import read_mission
    from mission_planner.logs import read_log
    from mission_planner.logs import validate as run_validate

    mission = read_mission(plan)
    scen = None
    if scenario:
        from mission_planner.scenario import load_scenario

        scen = load_scenario(scenario)
    log = read_log(log_path)
    report = run_validate(mission, log, scen, terminal_radius_m=terminal_radius,
                          thresholds={"max_cross_track_m": max_cross_track, "min_clearance_m": min_clearance})
    if output:
        from mission_planner.plots.flight_report import report_figure

        report["picture"] = str(report_figure(mission, log, report, scen, output))
    if as_json:
        click.echo(json.dumps(report, allow_nan=False, default=str))
    else:
        click.echo(summary_text(report))
    sys.exit(0 if report["verdict"] == "pass" else 1)


def summary_text(report: dict) -> str:
    lines = [f"log {report['log']} ({report['log_format']}, {report['autopilot']}), {report['samples']} samples "
             f"flown in AUTO while armed"]
    reached = ", ".join(f"{e['seq']}{'*' if e['how'] == 'inferred' else ''}" for e in report["reached"])
    lines.append(f"waypoints reached: {reached or 'none'}" + ("  (* inferred)" if report["inferred"] else ""))
    for leg in report["legs"]:
        lines.append(f"  leg {leg['from_seq']}→{leg['to_seq']}: cross-track max {leg['cross_track_max_m']} m, "
                     f"rms {leg['cross_track_rms_m']} m; alt error max {leg['alt_error_max_m']} m, "
                     f"rms {leg['alt_error_rms_m']} m" +
                     (f"; min clearance {leg['min_clearance_m']} m" if leg.get("min_clearance_m") is not None else ""))
    if report.get("takeoff"):
        to = report["takeoff"]
        lines.append(f"takeoff climb-out {to['climb_deg']}° ({to['height_m']} m up over {to['run_m']} m from the start "
                     f"of the run; [vehicle] takeoff_climb_deg = {to['climb_deg']} predicts the takeoff end with it)")
    if report.get("min_clearance_m") is not None:
        at = report["min_clearance_at"]
        lines.append(f"min clearance {report['min_clearance_m']} m at {at['lat']}, {at['lon']} (t {at['t_s']} s)")
    if report.get("terminal"):
        lines.append(f"terminal (takeoff/landing, not judged): min clearance {report['terminal']['min_clearance_m']} m")
    if report.get("threat_penetration_m") is not None:
        lines.append(f"threat penetration {report['threat_penetration_m']} m")
    lines.append(f"peak bank {report.get('peak_bank_deg')}°, max climb {report.get('max_climb_ms')} m/s, "
                 f"max sink {report.get('max_sink_ms')} m/s")
    for m in report["missing"]:
        lines.append(f"missing: {m}")
    for n in report["notes"]:
        lines.append(f"note: {n}")
    lines.append(f"verdict: {report['verdict'].upper()}")
    lines.extend(f"  - {r}" for r in report["reasons"])
    return "\n".join(lines)


COMMANDS = [validate]
