"""`mission-planner fly`: a planned mission flown in ArduPlane / PX4 SITL (or on a running vehicle), logs kept."""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

import click

from mission_planner.cli.options import FiniteRange
from mission_planner.errors import EXIT_TERMINATED, MissionFileError, MissionPlannerError


@click.command()
@click.argument("scenario_path", metavar="SCENARIO.toml", type=click.Path(dir_okay=False))
@click.argument("plan_path", metavar="MISSION.plan", type=click.Path(dir_okay=False))
@click.option("--sitl", type=click.Choice(["arduplane", "px4"]), default=None,
              help="start this SITL at the scenario's start (in a private network namespace) and fly there")
@click.option("--connect", "url", default=None, metavar="URL",
              help="attach to a vehicle already running (tcp:HOST:5760, udpin:0.0.0.0:14550, a serial device)")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None,
              help="output folder for flight.tlog, the autopilot's .BIN/.ulg, flight.json "
                   "(default: MISSION-SITL beside the current folder's files)")
@click.option("--timeout", "timeout_s", type=FiniteRange(min=10.0, max=86400.0), default=900.0, show_default=True,
              help="bound on the whole flight, wall-clock seconds")
@click.option("--speedup", type=FiniteRange(min=1.0, max=100.0), default=10.0, show_default=True,
              help="simulation speed: ArduPlane SIM_SPEEDUP after arming, PX4_SIM_SPEED_FACTOR (at most 10: PX4's "
                   "mission transfer times out on simulated time beyond)")
@click.option("--arm-timeout", "arm_timeout_s", type=FiniteRange(min=5.0, max=3600.0), default=120.0, show_default=True,
              help="how long to keep retrying to arm (pre-arm checks), seconds")
@click.option("--progress/--no-progress", default=None, help="progress bar (default: on a terminal only)")
def fly(scenario_path, plan_path, sitl, url, out_dir, timeout_s, speedup, arm_timeout_s, progress):
    """Fly MISSION.plan of SCENARIO.toml: upload and verify, arm, AUTO, follow it to its last item.

    With --sitl the simulator starts at the scenario's start (home on the DEM's ground, facing the first
    waypoint) with parameters from the scenario's vehicle, and is always stopped at the end. ArduPlane is
    served the scenario's DEM as terrain. Exit 0 when the last item was reached, 1 otherwise.
    """
    from mission_planner.sitl.runner import NETNS_ENV, reexec_in_netns, require_binary

    if (sitl is None) == (url is None):
        raise MissionPlannerError("fly: give exactly one of --sitl arduplane|px4 and --connect URL")
    from mission_planner.export.atomic import check_input_file

    for label, path in (("scenario", scenario_path), ("mission", plan_path)):
        check_input_file(path, what=f"{label} file", error=MissionFileError)  # missing, a folder, too long...
    from mission_planner.export import read_mission
    from mission_planner.scenario import load_scenario

    scenario = load_scenario(scenario_path)
    mission = read_mission(plan_path)
    from mission_planner.export.qgc_plan import fill_calculated_above_terrain

    for note in fill_calculated_above_terrain(mission, lambda la, lo: scenario.terrain.elevation_latlon(
            la, lo, strict=False), scenario.terrain.source):
        click.echo(f"note: {note}", err=True)
    out = Path(out_dir) if out_dir else Path(f"{Path(plan_path).stem}-{sitl or 'flight'}")
    show = sys.stderr.isatty() if progress is None else progress
    if sitl is not None and os.environ.get(NETNS_ENV) != "1":
        require_binary(sitl)
        argv = ["fly", str(Path(scenario_path).resolve()), str(Path(plan_path).resolve()), "--sitl", sitl,
                "--out", str(out.resolve()), "--timeout", repr(timeout_s), "--speedup", repr(speedup),
                "--arm-timeout", repr(arm_timeout_s), "--progress" if show else "--no-progress"]
        sys.exit(reexec_in_netns(argv))

    from mission_planner.sitl.sortie import fly as do_fly

    if sitl is not None:  # SIGTERM unwinds like Ctrl-C, through the finally blocks that stop the SITL
        signal.signal(signal.SIGTERM, lambda *_: sys.exit(EXIT_TERMINATED))

    report = do_fly(scenario, mission, sitl=sitl, url=url, out_dir=out, timeout_s=timeout_s, speedup=speedup,
                    arm_timeout_s=arm_timeout_s, progress=show, echo=lambda s: click.echo(s, err=True))
    reached = ", ".join(str(r["seq"]) for r in report.reached) or "none"
    click.echo(f"{'completed' if report.completed else 'NOT completed'} ({report.ended_by}); reached seq {reached} "
               f"of {report.final_seq}")
    for kind, value in report.files.items():
        for path in value if isinstance(value, list) else [value]:
            click.echo(f"  {kind}: {path}")
    click.echo(f"  report: {out / 'flight.json'}")
    for note in report.notes:
        click.echo(f"note: {note}", err=True)
    sys.exit(0 if report.completed else 1)


COMMANDS = [fly]
