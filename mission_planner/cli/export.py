"""`mission-planner export`: convert a mission file (.plan, .waypoints) to another format."""

from __future__ import annotations

import os
from pathlib import Path

import click

from mission_planner.cli.options import OutputFile
from mission_planner.errors import MissionFileError

TO_CHOICES = ("plan", "waypoints", "geojson", "kml")
DEFAULT_SUFFIX = {"plan": ".plan", "waypoints": ".waypoints", "geojson": ".geojson", "kml": ".kml"}


@click.command("export")
@click.argument("source", metavar="IN", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--to", "fmt", type=click.Choice(TO_CHOICES), default=None,
              help="Output format (default: from the suffix of OUT).")
@click.option("-o", "--output", type=OutputFile(path_type=Path), default=None,
              help="Output file (default: IN with the format's suffix).")
@click.option("--scenario", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Scenario whose threats to draw (GeoJSON, KML).")
def export(source: Path, fmt: str | None, output: Path | None, scenario: Path | None) -> None:
    """Convert mission file IN (QGC .plan or QGC WPL 110) to --to plan|waypoints|geojson|kml."""
    from mission_planner.export import format_for, read_mission, write_mission

    if fmt is None and output is None:
        raise MissionFileError("export: give --to FORMAT or -o OUT with a known suffix")
    if output is None:
        output = source.with_suffix(DEFAULT_SUFFIX[fmt])  # type: ignore[index]
    fmt = format_for(output, fmt)
    if os.path.realpath(output) == os.path.realpath(source):  # (Path.resolve raises on a symlink loop)
        raise MissionFileError(f"{output}: the output would overwrite the input; name another file with -o")
    threats = None
    if scenario is not None:
        if fmt not in ("geojson", "kml"):
            raise MissionFileError(f"--scenario: threats are drawn only in geojson and kml, not {fmt}")
        from mission_planner.scenario import load_scenario

        threats = load_scenario(scenario).threats_lla
    mission = read_mission(source)
    try:
        write_mission(mission, output, fmt, threats_lla=threats)
    except MissionFileError as exc:
        message = str(exc)
        raise MissionFileError(message if message.startswith(str(output)) else f"{source} → {output}: {message}") \
            from None
    from mission_planner.export import format_warnings

    for warning in format_warnings(mission, fmt):
        click.echo(f"warning: {warning}", err=True)
    extra = f", {len(mission.fence)} fence, {len(mission.rally)} rally" if mission.fence or mission.rally else ""
    click.echo(f"wrote {output} ({fmt}: {len(mission.items)} mission items{extra})")


COMMANDS = [export]
