"""`mission-planner dem info` and `mission-planner elevation`: look at a DEM and read heights from it."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence

import click

from mission_planner.terrain.dem import FILL_MODES

DEM_HELP = "DEM: a raster path (GeoTIFF, SRTM .hgt, DTED .dt1 ...) or builtin:jacksboro"


def _source(paths: Sequence[str]) -> str | list[str]:
    """One path as itself, several as a mosaic."""
    return paths[0] if len(paths) == 1 else list(paths)


def dem_summary(dem) -> dict:
    """The facts `dem info` reports, as a JSON-ready dict."""
    import numpy as np
    from pyproj import CRS as ProjCRS

    pcrs = ProjCRS.from_user_input(dem.crs.to_wkt())
    epsg = pcrs.to_epsg()
    units = pcrs.axis_info[0].unit_name if pcrs.axis_info else "unknown"
    west, south, east, north = dem.lonlat_bounds()
    rows, cols = dem.shape
    rx, ry = dem.resolution
    valid = np.isfinite(dem.elevation)
    return {
        "source": dem.source,
        "driver": dem.driver,
        "crs": f"EPSG:{epsg}" if epsg else pcrs.to_string(),
        "crs_name": pcrs.name,
        "width": cols,
        "height": rows,
        "resolution": [rx, ry],
        "resolution_units": units,
        "resolution_m": dem.resolution_m(),
        "bounds_lonlat": {"west": west, "south": south, "east": east, "north": north},
        "elevation_min_m": float(np.nanmin(dem.elevation)),
        "elevation_max_m": float(np.nanmax(dem.elevation)),
        "nodata_count": int(dem.nodata_count),
        "nodata_fraction": float(dem.nodata_count) / (rows * cols),
        "valid_count": int(valid.sum()),
    }


@click.group()
def dem() -> None:
    """Inspect digital elevation models."""


@dem.command("info")
@click.argument("paths", nargs=-1, required=True, metavar="DEM...")
@click.option("--json", "as_json", is_flag=True, help="Print JSON instead of text.")
def info(paths: tuple[str, ...], as_json: bool) -> None:
    """Driver, CRS, size, resolution, lon/lat bounds, elevation range and nodata of DEM (several
    adjoining tiles are read as one mosaic)."""
    from mission_planner.terrain import open_dem

    s = dem_summary(open_dem(_source(paths)))
    if as_json:
        click.echo(json.dumps(s, indent=2))
        return
    b = s["bounds_lonlat"]
    rx, ry = s["resolution"]
    lines = [
        f"source:      {s['source']}",
        f"driver:      {s['driver']}",
        f"crs:         {s['crs']} ({s['crs_name']})",
        f"size:        {s['width']} x {s['height']} px",
        f"resolution:  {rx:.10g} x {ry:.10g} {s['resolution_units']} (~{s['resolution_m']:.1f} m)",
        f"bounds:      lon {b['west']:.6f} .. {b['east']:.6f}, lat {b['south']:.6f} .. {b['north']:.6f}",
        f"elevation:   {s['elevation_min_m']:.1f} .. {s['elevation_max_m']:.1f} m",
        f"nodata:      {s['nodata_count']} px ({100 * s['nodata_fraction']:.2f} %)",
    ]
    click.echo("\n".join(lines))


@click.command(context_settings={"ignore_unknown_options": True})  # so that "-84.25" is a value
@click.option("--dem", "dem_paths", multiple=True, required=True, metavar="DEM",
              help=DEM_HELP + "; repeat for a mosaic of adjoining tiles.")
@click.option("--fill", type=click.Choice(FILL_MODES), default=None,
              help="Fill nodata (voids) instead of refusing to read them.")
@click.option("--json", "as_json", is_flag=True, help="Print JSON instead of text.")
@click.argument("coords", nargs=-1, type=float, required=True, metavar="LAT LON [LAT LON ...]")
def elevation(dem_paths: tuple[str, ...], fill: str | None, as_json: bool, coords: tuple[float, ...]) -> None:
    """Ground elevation (metres AMSL, bilinear) at each LAT LON (degrees), one line per point."""
    if len(coords) % 2:
        raise click.UsageError(f"coordinates come in LAT LON pairs; got {len(coords)} values")
    if not all(math.isfinite(c) for c in coords):
        raise click.UsageError("coordinates must be finite numbers")
    import numpy as np

    from mission_planner.terrain import Terrain, open_dem

    lat = np.array(coords[0::2])
    lon = np.array(coords[1::2])
    terrain = Terrain.from_dem(open_dem(_source(dem_paths), fill=fill))
    z = terrain.elevation_latlon(lat, lon)
    if as_json:
        points = [{"lat": float(a), "lon": float(o), "elevation_m": float(h)}
                  for a, o, h in zip(lat, lon, z, strict=True)]
        click.echo(json.dumps({"dem": terrain.source, "fill": fill, "points": points}, indent=2))
        return
    for a, o, h in zip(lat, lon, z, strict=True):
        click.echo(f"{a:.6f} {o:.6f} {h:.2f}")


COMMANDS = [dem, elevation]
