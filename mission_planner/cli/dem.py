"""`mission-planner dem info` and `mission-planner elevation`: look at a DEM and read heights from it."""

from __future__ import annotations

import json
import math
import re
from collections.abc import Sequence

import click

from mission_planner.cli.options import FiniteRange
from mission_planner.terrain.dem import FILL_MODES

DEM_HELP = "DEM: a raster path (GeoTIFF, SRTM .hgt, DTED .dt1 ...) or builtin:jacksboro"


def _source(paths: Sequence[str]) -> str | list[str]:
    """One path as itself, several as a mosaic."""
    return paths[0] if len(paths) == 1 else list(paths)


def _crs_facts(crs) -> tuple[str, str, str]:
    """(EPSG:code or the CRS's own string, its name, the unit of its first axis). rasterio's CRS (GDAL) gives
    them for an EPSG CRS without importing pyproj (~0.07 s of `dem info`): the name is the first quoted string
    of its WKT, as PROJ names it; anything else goes to pyproj."""
    try:
        epsg = crs.to_epsg()
        found = re.match(r'\s*[A-Z_0-9]+\["([^"]*)"', crs.to_wkt())
        units = crs.units_factor[0]
        if epsg and found and units:
            return f"EPSG:{epsg}", found.group(1), units
    except Exception:  # an older rasterio, or a CRS GDAL cannot describe so: pyproj's answer
        pass
    from pyproj import CRS as ProjCRS

    pcrs = ProjCRS.from_user_input(crs.to_wkt())
    epsg = pcrs.to_epsg()
    return (f"EPSG:{epsg}" if epsg else pcrs.to_string(), pcrs.name,
            pcrs.axis_info[0].unit_name if pcrs.axis_info else "unknown")


def dem_summary(dem) -> dict:
    """The facts `dem info` reports, as a JSON-ready dict."""
    import numpy as np

    from mission_planner.terrain.datum import describe

    crs_text, crs_name, units = _crs_facts(dem.crs)
    west, south, east, north = dem.lonlat_bounds()
    rows, cols = dem.shape
    rx, ry = dem.resolution
    valid = np.isfinite(dem.elevation)
    return {
        "source": dem.source,
        "driver": dem.driver,
        "crs": crs_text,
        "crs_name": crs_name,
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
        "vertical_datum": dem.vertical_datum,
        "vertical_datum_note": describe(dem.vertical_datum),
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
        f"heights:     above the {s['vertical_datum_note']}" if s["vertical_datum"] else
        f"heights:     vertical datum {s['vertical_datum_note']}",
    ]
    click.echo("\n".join(lines))


@click.command(context_settings={"ignore_unknown_options": True})  # so that "-84.25" is a value
@click.option("--dem", "dem_paths", multiple=True, required=True, metavar="DEM",
              help=DEM_HELP + "; repeat for a mosaic of adjoining tiles.")
@click.option("--fill", type=click.Choice(FILL_MODES), default=None,
              help="Fill nodata (voids) instead of refusing to read them.")
@click.option("--datum", type=click.Choice(["egm96", "egm2008", "wgs84"]), default=None,
              help="Give heights above this vertical datum (converted with PROJ's geoid grids; default: the "
              "DEM's own).")
@click.option("--json", "as_json", is_flag=True, help="Print JSON instead of text.")
@click.argument("coords", nargs=-1, type=float, required=True, metavar="LAT LON [LAT LON ...]")
def elevation(dem_paths: tuple[str, ...], fill: str | None, datum: str | None, as_json: bool,
              coords: tuple[float, ...]) -> None:
    """Ground elevation (metres AMSL, bilinear) at each LAT LON (degrees), one line per point."""
    if len(coords) % 2:
        raise click.UsageError(f"coordinates come in LAT LON pairs; got {len(coords)} values")
    if not all(math.isfinite(c) for c in coords):
        raise click.UsageError("coordinates must be finite numbers")
    import numpy as np

    from mission_planner.terrain import Terrain, open_dem

    lat = np.array(coords[0::2])
    lon = np.array(coords[1::2])
    dem_obj = open_dem(_source(dem_paths), fill=fill)
    if datum is not None and datum != dem_obj.vertical_datum:
        from mission_planner.terrain.datum import convert

        convert(dem_obj, datum)
    terrain = Terrain.from_dem(dem_obj)
    z = terrain.elevation_latlon(lat, lon)
    if as_json:
        points = [{"lat": float(a), "lon": float(o), "elevation_m": float(h)}
                  for a, o, h in zip(lat, lon, z, strict=True)]
        click.echo(json.dumps({"dem": terrain.source, "fill": fill, "vertical_datum": dem_obj.vertical_datum,
                               "points": points}, indent=2))
        return
    for a, o, h in zip(lat, lon, z, strict=True):
        click.echo(f"{a:.6f} {o:.6f} {h:.2f}")


# --- dem sources / fetch / mosaic / clip ------------------------------------------------------------
def _area_options(f):
    options = [
        click.option("--bbox", nargs=4, type=FiniteRange(-180, 180), metavar="S W N E",
                     help="Area: south, west, north, east, degrees."),
        click.option("--around", nargs=2, type=FiniteRange(-180, 180), metavar="LAT LON",
                     help="Area: a circle around this point (with --radius)."),
        click.option("--radius", "radius_km", type=FiniteRange(0.01, 2000), metavar="KM",
                     help="Radius of --around, km."),
        click.option("--scenario", "scenario_path", type=click.Path(dir_okay=False), metavar="FILE",
                     help="Area: a scenario's start, goal and threats, plus --margin."),
        click.option("--margin", "margin_km", type=FiniteRange(0, 500), default=5.0, show_default=True,
                     metavar="KM", help="With --scenario: the margin around its points, km."),
    ]
    for option in reversed(options):  # click lists options in the order the decorators are written
        f = option(f)
    return f


def _source_options(f):
    from mission_planner.terrain.fetch import SOURCES

    options = [
        click.option("--source", type=click.Choice(list(SOURCES)), default="copernicus", show_default=True,
                     help="copernicus: GLO-30, 30 m, EGM2008; srtm1 / srtm3: SRTM 30 m / 90 m, EGM96."),
        click.option("--cache", "cache_dir", type=click.Path(file_okay=False), metavar="DIR",
                     help="Tile cache folder (default: $MISSION_PLANNER_CACHE, else the platform cache "
                     "folder, e.g. ~/.cache/mission_planner)."),
        click.option("--mirror", metavar="URL",
                     help="A copy of the source laid out exactly like it (default: "
                     "$MISSION_PLANNER_MIRROR_<SOURCE>, else the public source)."),
        click.option("--offline", is_flag=True,
                     help="Never download: use the cache, and say which tiles are missing "
                     "(also $MISSION_PLANNER_OFFLINE=1)."),
    ]
    for option in reversed(options):
        f = option(f)
    return f


def _area(bbox, around, radius_km, scenario_path, margin_km) -> tuple[float, float, float, float]:
    """(south, west, north, east) from exactly one of --bbox, --around/--radius, --scenario."""
    from mission_planner.terrain.fetch import bbox_around, scenario_bbox

    given = [n for n, v in (("--bbox", bbox), ("--around", around), ("--scenario", scenario_path)) if v]
    if len(given) != 1:
        raise click.UsageError("give the area as exactly one of --bbox S W N E, --around LAT LON --radius KM, "
                               f"--scenario FILE (got {', '.join(given) or 'none'})")
    if bbox:
        return tuple(bbox)
    if around:
        if radius_km is None:
            raise click.UsageError("--around LAT LON needs --radius KM")
        lat, lon = around
        if not -90 <= lat <= 90:
            raise click.BadParameter(f"latitude {lat:g} is outside [-90, 90]", param_hint="--around")
        return bbox_around(lat, lon, radius_km)
    from mission_planner.scenario import area_points

    return scenario_bbox(area_points(scenario_path), margin_km)


def _progress():
    """A one-line progress bar on stderr when it is a terminal."""
    import sys

    if not sys.stderr.isatty():
        return None
    def show(name: str, got: int, total: int | None) -> None:
        if total:
            width = 30
            done = int(width * got / total)
            bar = "#" * done + "-" * (width - done)
            line = f"\r{name}  [{bar}] {got / 1e6:6.1f} / {total / 1e6:.1f} MB"
        else:
            line = f"\r{name}  {got / 1e6:6.1f} MB"
        click.echo(line, err=True, nl=got == total)

    return show


@dem.command("sources")
@click.option("--json", "as_json", is_flag=True, help="Print JSON instead of text.")
def sources(as_json: bool) -> None:
    """The DEM sources `dem fetch` knows: URL, resolution, vertical datum, and the cache folder."""
    from mission_planner.terrain.datum import describe
    from mission_planner.terrain.fetch import SOURCES, Tile, TileCache, default_cache_dir

    rows = []
    for name, src in SOURCES.items():
        cache = TileCache(name, offline=True)
        rows.append({"name": name, "title": src.title, "url": cache.base_url, "example": cache.urls(Tile(44, -72))[0],
                     "mirror_env": src.mirror_env(), "vertical_datum": src.datum, "datum": describe(src.datum)})
    if as_json:
        click.echo(json.dumps({"cache": str(default_cache_dir()), "sources": rows}, indent=2))
        return
    click.echo(f"cache: {default_cache_dir()}")
    for r in rows:
        click.echo(f"{r['name']:<11} {r['title']}\n{'':11} heights above the {r['datum']}\n"
                   f"{'':11} {r['example']}  (mirror: ${r['mirror_env']})")


@dem.command("fetch")
@_area_options
@_source_options
@click.option("--json", "as_json", is_flag=True, help="Print what was done as JSON.")
def fetch(bbox, around, radius_km, scenario_path, margin_km, source, cache_dir, mirror, offline, as_json) -> None:
    """Fetch the DEM tiles covering an area into the tile cache (once: a cached tile is used without
    any network access). Tiles are downloaded atomically and resumably and checked (size, MD5 where
    the server gives one, GDAL reads every sample); open sea (no tile) is taken as sea level.

    \b
    Examples:
      mission-planner dem fetch --around 44.27 -71.30 --radius 20
      mission-planner dem fetch --bbox 44 -72 45 -71 --source srtm1
      mission-planner dem fetch --scenario mission.toml --offline      # is everything cached?
    Then plan with [terrain] dem = "copernicus:auto", or write one file with `dem mosaic`.
    """
    from mission_planner.terrain.fetch import fetch_area

    area = _area(bbox, around, radius_km, scenario_path, margin_km)
    report = fetch_area(source, area, cache=cache_dir, mirror=mirror, offline=offline or None,
                        progress=_progress())
    if as_json:
        click.echo(json.dumps(report.to_dict(), indent=2))
        return
    for note in report.notes:
        click.echo(f"note: {note}", err=True)
    for tile, state, path in report.states:
        click.echo(f"{tile}  {state:<9} {path}")
    click.echo(f"{len(report.paths)} tile(s): {len(report.fetched)} fetched ({report.bytes_downloaded / 1e6:.1f} MB), "
               f"{len(report.cached)} from the cache, {len(report.ocean)} sea level; cache {report.cache}",
               err=True)


def _write_cog(dem_obj, output: str) -> None:
    from mission_planner.export.atomic import atomic_write_bytes
    from mission_planner.terrain.dem import cog_bytes

    atomic_write_bytes(output, cog_bytes(dem_obj))
    rows, cols = dem_obj.shape
    click.echo(f"wrote {output}: {cols} x {rows} px, {dem_obj.vertical_datum or 'unknown'} heights", err=True)


@dem.command("mosaic")
@_area_options
@_source_options
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False), help="GeoTIFF (COG) to write.")
def mosaic(bbox, around, radius_km, scenario_path, margin_km, source, cache_dir, mirror, offline, output) -> None:
    """Write the tiles covering an area (fetched into the cache where missing) as one
    cloud-optimised GeoTIFF cut to the area, for other tools and for SITL."""
    from mission_planner.terrain import open_dem
    from mission_planner.terrain.fetch import fetch_area

    s, w, n, e = _area(bbox, around, radius_km, scenario_path, margin_km)
    report = fetch_area(source, (s, w, n, e), cache=cache_dir, mirror=mirror, offline=offline or None,
                        progress=_progress())
    for note in report.notes:
        click.echo(f"note: {note}", err=True)
    _write_cog(open_dem(report.paths, bounds=(w, s, e, n)), output)


@dem.command("clip")
@click.argument("paths", nargs=-1, required=True, metavar="DEM...")
@click.option("--bbox", nargs=4, type=FiniteRange(-180, 180), required=True, metavar="S W N E",
              help="Area: south, west, north, east, degrees (lon/lat DEMs).")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False), help="GeoTIFF (COG) to write.")
def clip(paths, bbox, output) -> None:
    """Cut DEM (one file, or adjoining tiles as one mosaic, in any CRS) to an area and write it as one
    cloud-optimised GeoTIFF in the DEM's CRS."""
    from mission_planner.errors import DemError
    from mission_planner.terrain import open_dem
    from mission_planner.terrain.dem import native_bounds
    from mission_planner.terrain.fetch import check_bbox

    s, w, n, e = bbox
    check_bbox(s, w, n, e)
    dem_obj = open_dem(list(paths), bounds=native_bounds(paths[0], (w, s, e, n)))
    if not (dem_obj.elevation.size and (dem_obj.elevation == dem_obj.elevation).any()):
        raise DemError(f"{' + '.join(paths)}: no data inside S {s:g} W {w:g} N {n:g} E {e:g}")
    _write_cog(dem_obj, output)


COMMANDS = [dem, elevation]
