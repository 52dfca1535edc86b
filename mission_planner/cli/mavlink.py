"""`upload`, `download`, `clear`: missions to and from an autopilot over MAVLink."""

from __future__ import annotations

import click

from mission_planner.cli.options import FiniteRange, OutputFile
from mission_planner.errors import MissionFileError

_connect = click.option("--connect", "url", required=True, metavar="URL",
                        help="udpin:0.0.0.0:14550, udpout:HOST:PORT, tcp:HOST:5760 or a serial device")
_baud = click.option("--baud", type=click.IntRange(50, 20_000_000), default=None,
                     help="serial baud rate (serial links only; default 57600)")
_target = click.option("--target-system", type=click.IntRange(1, 255), default=None,
                       help="autopilot system id, a MAVLink system id 1..255 (default: first seen)")
_key = click.option("--signing-key", default=None, metavar="HEX|FILE",
                    help="MAVLink 2 signing key: 64 hex characters or a file holding them")
_unsigned = click.option("--allow-unsigned", is_flag=True,
                         help="with --signing-key, also accept unsigned replies from the vehicle")
_timeout = click.option("--timeout", "timeout_s", type=FiniteRange(min=1.0, max=86400.0), default=120.0,
                        show_default=True, help="bound on the whole operation, the HEARTBEAT wait included, seconds")
_heartbeat = click.option("--heartbeat-timeout", "heartbeat_s", type=FiniteRange(min=0.1, max=3600.0), default=10.0,
                          show_default=True, help="how long to wait for the autopilot's HEARTBEAT, seconds "
                          "(at most --timeout)")


def fill_from_dem(mission, dem: str) -> list[str]:
    """`export.qgc_plan.fill_calculated_above_terrain` from the DEM file `dem`."""
    from mission_planner.export.qgc_plan import fill_calculated_above_terrain
    from mission_planner.terrain import Terrain, open_dem

    terrain = Terrain.from_dem(open_dem(dem))
    return fill_calculated_above_terrain(mission, lambda la, lo: terrain.elevation_latlon(la, lo, strict=False),
                                         dem)


@click.command()
@click.argument("plan", type=click.Path(dir_okay=False))
@_connect
@_baud
@_target
@click.option("--verify/--no-verify", default=True, show_default=True,
              help="download the mission back and compare item by item")
@_key
@_unsigned
@click.option("--via", type=click.Choice(["pymavlink", "mavsdk"]), default="pymavlink", show_default=True)
@_timeout
@_heartbeat
@click.option("--home-tolerance", "home_tolerance_m", type=FiniteRange(min=0.0, max=1000.0), default=10.0,
              show_default=True, help="refuse when the vehicle's HOME_POSITION altitude differs from the plan's "
              "home by more than this, m (a quarter of the default 40 m min_clearance_m)")
@click.option("--allow-missing-terrain", is_flag=True,
              help="upload terrain-frame items even where the vehicle reports no terrain data (TERRAIN_CHECK)")
@click.option("--set-rtl-altitude", "rtl_altitude_m", type=FiniteRange(min=0.0, max=10000.0), default=None,
              help="set the vehicle's RTL altitude above home, m (ArduPlane RTL_ALTITUDE, PX4 RTL_RETURN_ALT) and "
              "read it back; `plan` says the altitude a safe failsafe return needs")
@click.option("--dem", type=click.Path(dir_okay=False), default=None,
              help="a DEM (GeoTIFF, .hgt, ...) to compute the altitude of QGroundControl 'calculated above "
              "terrain' items QGC left uncomputed (param7 null), as QGC does: terrain + the item's Altitude")
def upload(plan: str, url: str, baud: int | None, target_system: int | None, verify: bool,
           signing_key: str | None, allow_unsigned: bool, via: str, timeout_s: float, heartbeat_s: float,
           home_tolerance_m: float, allow_missing_terrain: bool, rtl_altitude_m: float | None,
           dem: str | None) -> None:
    """Upload PLAN (.plan or .waypoints) to the autopilot at --connect and prove it arrived.

    Before sending: the vehicle's home altitude is compared with the plan's, and every terrain-frame
    item is checked for terrain data on the vehicle (TERRAIN_CHECK); either refuses with exit 1.
    """
    from mission_planner import export
    from mission_planner.mavlink import upload as do_upload

    if plan != "-":
        from mission_planner.export.atomic import check_input_file

        check_input_file(plan, what="mission file")  # before connecting
    read_mission = getattr(export, "read_mission", None)
    if read_mission is None:
        raise MissionFileError(f"{plan}: reading mission files is not available in this build")
    mission = read_mission(plan)
    if dem is not None:
        for note in fill_from_dem(mission, dem):
            click.echo(f"note: {note}", err=True)
    result = do_upload(mission, url, baud=baud, target_system=target_system, verify=verify,
                       signing_key=signing_key, allow_unsigned=allow_unsigned, via=via, timeout_s=timeout_s,
                       heartbeat_timeout_s=heartbeat_s, home_tolerance_m=home_tolerance_m,
                       allow_missing_terrain=allow_missing_terrain, rtl_altitude_m=rtl_altitude_m)
    for note in result.notes:
        click.echo(f"note: {note}", err=True)
    click.echo(result.summary())


@click.command()
@_connect
@click.option("-o", "--output", "out", required=True, type=OutputFile(), help="OUT.plan to write")
@_baud
@_target
@_key
@_unsigned
@click.option("--via", type=click.Choice(["pymavlink", "mavsdk"]), default="pymavlink", show_default=True)
@_timeout
@_heartbeat
def download(url: str, out: str, baud: int | None, target_system: int | None, signing_key: str | None,
             allow_unsigned: bool, via: str, timeout_s: float, heartbeat_s: float) -> None:
    """Download the mission (and fence, rally) from the autopilot at --connect into OUT."""
    from mission_planner import export
    from mission_planner.mavlink import download as do_download

    write_mission = getattr(export, "write_mission", None)
    if write_mission is None:
        raise MissionFileError(f"{out}: writing mission files is not available in this build")
    result = do_download(url, baud=baud, target_system=target_system, signing_key=signing_key,
                         allow_unsigned=allow_unsigned, via=via, timeout_s=timeout_s,
                         heartbeat_timeout_s=heartbeat_s)
    write_mission(result.mission, out)
    counts = ", ".join(f"{n} {kind} items" for kind, n in result.counts.items())
    click.echo(f"downloaded {counts} from {result.autopilot} {result.target[0]}/{result.target[1]} "
               f"on {result.url} to {out}")


@click.command()
@_connect
@_baud
@_target
@_key
@_unsigned
@click.option("--all", "all_types", is_flag=True, help="also clear the geofence and rally points")
@_timeout
@_heartbeat
def clear(url: str, baud: int | None, target_system: int | None, signing_key: str | None, allow_unsigned: bool,
          all_types: bool, timeout_s: float, heartbeat_s: float) -> None:
    """Clear the mission on the autopilot at --connect (MISSION_CLEAR_ALL)."""
    from mission_planner.mavlink import clear as do_clear

    types = (0, 1, 2) if all_types else (0,)
    cleared = do_clear(url, baud=baud, target_system=target_system, signing_key=signing_key,
                       allow_unsigned=allow_unsigned, mission_types=types, timeout_s=timeout_s,
                       heartbeat_timeout_s=heartbeat_s)
    click.echo(f"cleared {', '.join(cleared)} on {url}")


COMMANDS = [upload, download, clear]
