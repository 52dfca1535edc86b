"""`mission-planner` command line: one click group, one module per stage of the data flow.

Each module in this package defines click commands and lists them in `COMMANDS`; heavy imports
(rasterio, matplotlib, pymavlink) happen inside the commands so that `--help` stays fast.
"""

from __future__ import annotations

import importlib
import sys

import click

from mission_planner import __version__
from mission_planner.errors import MissionPlannerError

# Modules that contribute commands, in the order of the data flow.
COMMAND_MODULES = ["dem", "plan", "check", "export", "mavlink", "fly", "validate", "bench"]


class _Group(click.Group):
    """Turns a user error anywhere below into one line on stderr and its exit status (2)."""

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except MissionPlannerError as exc:
            click.echo(f"error: {exc}", err=True)
            sys.exit(exc.exit_code)
        except KeyboardInterrupt:
            click.echo("interrupted", err=True)
            sys.exit(130)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="mission-planner")
@click.option("--offline", is_flag=True, help="Never download DEM tiles: a scenario with dem = "
              "\"copernicus:auto\" uses the tile cache and names the tiles missing from it "
              "(also $MISSION_PLANNER_OFFLINE=1).")
def main(offline: bool) -> None:
    """Terrain- and threat-aware route planning for fixed-wing UAVs (PX4, ArduPilot).

    Typical flow: `plan` a scenario into a QGroundControl .plan, `check` and `profile` it,
    `export` to other formats, `upload` it over MAVLink, `fly` it in SITL, `validate` the log.
    Terrain for anywhere: `dem fetch` (or [terrain] dem = "copernicus:auto" in the scenario).
    """
    if offline:
        import os

        from mission_planner.terrain.fetch import OFFLINE_ENV

        os.environ[OFFLINE_ENV] = "1"


for _name in COMMAND_MODULES:
    try:
        _module = importlib.import_module(f"mission_planner.cli.{_name}")
    except ModuleNotFoundError as _exc:  # a stage not written yet
        if _exc.name != f"mission_planner.cli.{_name}":
            raise
        continue
    for _command in _module.COMMANDS:
        main.add_command(_command)
