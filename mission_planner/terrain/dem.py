"""Reading elevation models: any raster rasterio opens, several tiles as one mosaic, and the built-in
Jacksboro DEM that matplotlib ships. Nodata becomes NaN; it is never a silent zero (SPEC.md §1)."""

from __future__ import annotations

import math
import os
import stat
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from affine import Affine

from mission_planner.errors import DemError

BUILTIN_PREFIX = "builtin:"
BUILTINS = ("jacksboro",)
FILL_MODES = ("nearest", "interpolate")


@dataclass
class Dem:
    """A DEM in its native CRS: `elevation[row, col]` (float64, NaN = nodata), pixel-area `transform`."""

    source: str
    driver: str
    crs: object  # rasterio.crs.CRS
    transform: Affine
    elevation: np.ndarray
    nodata_count: int  # nodata cells in the file (before any fill)
    filled: str | None = None
    vertical_datum: str | None = None  # "egm96", "egm2008", "wgs84" or None (unknown): terrain/datum.py
    notes: list[str] = field(default_factory=list)  # what opening it did (sea-level tiles, datum)

    @property
    def shape(self) -> tuple[int, int]:
        return self.elevation.shape

    @property
    def resolution(self) -> tuple[float, float]:
        """Pixel size (x, y) in CRS units."""
        return abs(self.transform.a), abs(self.transform.e)

    def native_bounds(self) -> tuple[float, float, float, float]:
        """(left, bottom, right, top) of the raster in its CRS (pixel edges, as rasterio reports)."""
        rows, cols = self.shape
        x0, y0 = self.transform @ (0, 0)
        x1, y1 = self.transform @ (cols, rows)
        return min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1)

    def lonlat_bounds(self) -> tuple[float, float, float, float]:
        """(west, south, east, north) in degrees."""
        from rasterio.warp import transform_bounds

        return tuple(transform_bounds(self.crs, "EPSG:4326", *self.native_bounds(), densify_pts=21))

    def resolution_m(self) -> float:
        """Approximate ground size of one pixel in metres (the finer of its two sides)."""
        rx, ry = self.resolution
        if self.crs.is_geographic:
            west, south, east, north = self.lonlat_bounds()
            lat = np.radians((south + north) / 2)
            return float(min(rx * 111_320.0 * np.cos(lat), ry * 110_574.0))
        factor = self.crs.linear_units_factor[1] if self.crs.linear_units_factor else 1.0
        return float(min(rx, ry) * factor)


def open_dem(source: str | Path | Sequence[str | Path], fill: str | None = None,
             bounds: tuple[float, float, float, float] | None = None) -> Dem:
    """Open a DEM (path, list of adjoining tiles, or "builtin:jacksboro"); `fill` fills nodata.

    `bounds` (west, south, east, north in the DEM's CRS) reads only that part of a path or mosaic.
    """
    if fill is not None and fill not in FILL_MODES:
        raise DemError(f"unknown nodata fill {fill!r}: choose one of {', '.join(FILL_MODES)}")
    if bounds is not None:
        paths = [str(s) for s in source] if isinstance(source, (list, tuple)) else [str(source)]
        dem = _open_mosaic(paths, bounds)
    elif isinstance(source, (list, tuple)):
        dem = _open_mosaic([str(s) for s in source]) if len(source) > 1 else _open_file(str(source[0]))
    elif str(source).startswith(BUILTIN_PREFIX):
        dem = _open_builtin(str(source)[len(BUILTIN_PREFIX):])
    else:
        dem = _open_file(str(source))
    if not np.isfinite(dem.elevation).any():
        raise DemError(f"{dem.source}: the DEM holds no valid elevation (every cell is nodata)")
    if fill is not None and dem.nodata_count:
        dem.elevation = _fill(dem.elevation, fill)
        dem.filled = fill
    return dem


def native_bounds(path: str, lonlat: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    """(west, south, east, north) in degrees → the same area in the CRS of the DEM file at `path`."""
    import rasterio
    from rasterio.errors import RasterioIOError
    from rasterio.warp import transform_bounds

    if str(path).startswith(BUILTIN_PREFIX):
        return lonlat
    _check_path(str(path))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with rasterio.open(path) as ds:
                crs = ds.crs
    except RasterioIOError as exc:
        raise DemError(f"{path}: not a raster rasterio can read ({exc})") from None
    if crs is None:
        raise DemError(f"{path}: the raster has no CRS")
    return tuple(transform_bounds("EPSG:4326", crs, *lonlat, densify_pts=21))


def cog_bytes(dem: Dem) -> bytes:
    """`dem` as a cloud-optimised GeoTIFF (float32, DEFLATE, nodata −32768), its vertical datum in the
    metadata tag terrain/datum.TAG — for `dem clip` / `dem mosaic`, other tools and SITL."""
    from rasterio.io import MemoryFile

    from mission_planner.terrain.datum import TAG

    rows, cols = dem.shape
    z = np.where(np.isfinite(dem.elevation), dem.elevation, -32768.0).astype(np.float32)
    with MemoryFile() as mem:
        with mem.open(driver="COG", width=cols, height=rows, count=1, dtype="float32", crs=dem.crs,
                      transform=dem.transform, nodata=-32768.0, compress="deflate", predictor=3) as ds:
            ds.write(z, 1)
            if dem.vertical_datum is not None:
                ds.update_tags(**{TAG: dem.vertical_datum})
        return bytes(mem.read())


def _open_builtin(name: str) -> Dem:
    """The real 3-arc-second Jacksboro fault DEM (Tennessee) from matplotlib's sample data.

    The npz stores ymin = 36.7329 (first row) and ymax = 36.4463 (last row): row 0 is the north edge,
    as matplotlib's own example (`linspace(ymin, ymax, nrows)`) and the terrain (the Cumberland
    Mountains in the south rows) show. The extents are cell edges.
    """
    if name not in BUILTINS:
        raise DemError(f"unknown built-in DEM {BUILTIN_PREFIX}{name}: available: "
                       + ", ".join(BUILTIN_PREFIX + b for b in BUILTINS))
    import importlib.util

    from rasterio.crs import CRS

    # The file itself (matplotlib's mpl-data/sample_data), without importing matplotlib (~0.13 s).
    spec = importlib.util.find_spec("matplotlib")
    sample = Path(spec.origin).parent / "mpl-data" / "sample_data" / "jacksboro_fault_dem.npz" if spec else None
    if sample is None or not sample.exists():
        raise DemError(f"{BUILTIN_PREFIX}{name} is matplotlib's sample data: install matplotlib")
    data = np.load(sample)
    z = np.asarray(data["elevation"], dtype=np.float64)
    dx, dy = float(data["dx"]), float(data["dy"])
    north, west = float(data["ymin"]), float(data["xmin"])
    transform = Affine(dx, 0.0, west, 0.0, -dy, north)
    return Dem(BUILTIN_PREFIX + name, "builtin (matplotlib jacksboro_fault_dem.npz)", CRS.from_epsg(4326),
               transform, z, 0)


def _read_dataset(ds, source: str) -> tuple[np.ndarray, int]:
    MIN_ELEVATION_M, MAX_ELEVATION_M = -500.0, 9000.0  # the Dead Sea shore is -430 m, Everest 8849 m
    if ds.count < 1:
        raise DemError(f"{source}: the raster has no band")
    if ds.width == 0 or ds.height == 0:
        raise DemError(f"{source}: the raster is empty ({ds.width} x {ds.height})")
    if ds.crs is None:
        raise DemError(f"{source}: the raster has no CRS; a DEM must say where it is "
                       "(georeference it, e.g. gdal_edit.py -a_srs EPSG:4326)")
    _check_vertical(ds.crs, source)
    band = ds.read(1, masked=True)
    z = np.ma.filled(band.astype(np.float64), np.nan)
    bad = ~np.isfinite(z)
    if ds.nodata is None:
        # Without a declared nodata value, only the float sentinels GeoTIFF writers use are voids.
        bad |= np.abs(z) > 1e30
    z[bad] = np.nan
    if not bad.all():
        lo, hi = float(np.nanmin(z)), float(np.nanmax(z))
        if lo < MIN_ELEVATION_M or hi > MAX_ELEVATION_M:
            raise DemError(f"{source}: elevations {lo:g} .. {hi:g} m, outside the plausible {MIN_ELEVATION_M:g} .. "
                           f"{MAX_ELEVATION_M:g} m (an undeclared nodata value, or heights not in metres?); "
                           "set the nodata value (gdal_edit.py -a_nodata) or convert the heights")
    return z, int(bad.sum())


def _check_vertical(crs, source: str) -> None:
    """Refuse ellipsoidal heights: the planner works in orthometric (≈ AMSL) heights (SPEC.md §1). A 3-D
    geographic CRS (e.g. EPSG:4979) carries ellipsoidal heights; a compound one (a horizontal CRS + a vertical
    CRS, e.g. EPSG:4326+5773 "WGS 84 + EGM96 height") carries gravity-related heights, whose datum
    `detect_datum` reads."""
    from pyproj import CRS as ProjCRS

    pcrs = ProjCRS.from_user_input(crs.to_wkt())
    if pcrs.is_geographic and len(pcrs.axis_info) == 3 and not pcrs.is_compound:
        raise DemError(f"{source}: heights are ellipsoidal ({pcrs.name}); convert the DEM to "
                       "orthometric (AMSL) heights first")


def _check_path(path: str) -> None:
    """A DemError naming `path` when it is missing, a directory, or not a name the system can look up (too long,
    a component not a folder, no permission: `Path.exists` raises those, errno ENAMETOOLONG and the like)."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise DemError(f"{path}: no such file") from None
    except (OSError, ValueError) as exc:  # ValueError: an embedded NUL
        raise DemError(f"{path}: cannot open it: {getattr(exc, 'strerror', None) or exc}") from None
    if stat.S_ISDIR(st.st_mode):
        raise DemError(f"{path}: is a directory, not a DEM file")
    from mission_planner.export.atomic import check_input_file

    # GDAL would block on a FIFO waiting for a writer, or read a device without end. (No size cap: a DEM
    # may be large, and only the part needed is read.)
    check_input_file(path, max_bytes=1 << 62, what="DEM file", error=DemError)


def _open_file(path: str) -> Dem:
    import rasterio
    from rasterio.errors import RasterioIOError

    _check_path(path)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # NotGeoreferencedWarning: handled below as "no CRS"
            with rasterio.open(path) as ds:
                z, nodata = _read_dataset(ds, path)
                return Dem(path, ds.driver, ds.crs, ds.transform, z, nodata, vertical_datum=detect_datum(path, ds))
    except RasterioIOError as exc:
        raise DemError(f"{path}: not a raster rasterio can read ({exc})") from None
    except DemError:
        raise
    except Exception as exc:  # GDAL reports truncated/corrupt files in many ways
        raise DemError(f"{path}: cannot read the raster ({type(exc).__name__}: {exc})") from None


def detect_datum(path: str, ds) -> str | None:
    """The vertical datum of a DEM file where it can be known: the tag `dem clip`/`dem mosaic` write,
    a vertical CRS in the file, SRTM/DTED (EGM96) by driver, Copernicus (EGM2008) by its tile name."""
    from mission_planner.terrain.datum import DATUMS, TAG, VERTICAL_EPSG

    tagged = ds.tags().get(TAG)
    if tagged in DATUMS:
        return tagged
    try:
        from pyproj import CRS as ProjCRS

        for sub in getattr(ProjCRS.from_user_input(ds.crs.to_wkt()), "sub_crs_list", []) or []:
            if sub.is_vertical and sub.to_epsg() in VERTICAL_EPSG:
                return VERTICAL_EPSG[sub.to_epsg()]
    except Exception:  # a CRS pyproj cannot parse: no vertical information from it
        pass
    if ds.driver in ("SRTMHGT", "DTED"):
        return "egm96"
    if Path(path).name.startswith("Copernicus_DSM_"):
        return "egm2008"
    return None


def _open_mosaic(paths: list[str], bounds: tuple[float, float, float, float] | None = None) -> Dem:
    """Adjoining tiles as one raster (rasterio.merge); all tiles must share a CRS. `bounds`: only that
    part (west, south, east, north in the tiles' CRS), read window by window."""
    import rasterio
    from rasterio.errors import RasterioIOError
    from rasterio.merge import merge

    datasets = []
    try:
        for p in paths:
            _check_path(p)
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")  # NotGeoreferencedWarning: handled below as "no CRS"
                    ds = rasterio.open(p)
            except RasterioIOError as exc:
                raise DemError(f"{p}: not a raster rasterio can read ({exc})") from None
            datasets.append(ds)
            if ds.count < 1 or ds.width == 0 or ds.height == 0:
                raise DemError(f"{p}: the raster is empty ({ds.width} x {ds.height}, {ds.count} bands)")
            if ds.crs is None:
                raise DemError(f"{p}: the raster has no CRS")
            if ds.crs != datasets[0].crs:
                raise DemError(f"{p}: CRS {ds.crs} differs from {paths[0]}'s {datasets[0].crs}; "
                               "a mosaic needs tiles in one CRS")
            _check_vertical(ds.crs, p)
        if bounds is None:
            _check_adjoining(datasets, paths)
        nodata = datasets[0].nodata if datasets[0].nodata is not None else -32768
        datums = {detect_datum(p, ds) for p, ds in zip(paths, datasets, strict=True)}
        if len(datums) > 1:
            raise DemError(f"{' + '.join(paths)}: the tiles' heights are in different vertical datums "
                           f"({', '.join(sorted(str(d) for d in datums))}); a mosaic needs one")
        if bounds is not None:
            bounds = _snap_to_grid(datasets[0], bounds)
        try:
            placed = _place_tiles(datasets, nodata) if bounds is None else None
            if placed is not None:
                z, transform = placed
            else:
                mosaic, transform = merge(datasets, nodata=nodata, bounds=bounds)
                z = mosaic[0].astype(np.float64)
                del mosaic
                z[(z == nodata) | ~np.isfinite(z)] = np.nan
        except Exception as exc:  # a tile whose header reads but whose data does not (truncated, corrupt)
            raise DemError(f"{' + '.join(paths)}: cannot read the mosaic's tiles "
                           f"({type(exc).__name__}: {exc})") from None
        bad = np.isnan(z)
        # Cells outside every tile are not voids of the data, but they are unknown all the same.
        return Dem("+".join(paths), datasets[0].driver, datasets[0].crs, transform, z, int(bad.sum()),
                   vertical_datum=datums.pop())
    finally:
        for ds in datasets:
            ds.close()


def _place_tiles(datasets, nodata) -> tuple[np.ndarray, object] | None:
    """Tiles on one grid (same resolution, offsets whole pixels: SRTM, Copernicus, any tiling) read
    straight into the mosaic, one at a time, as `rasterio.merge.merge` would build it (method "first":
    where tiles overlap, as adjoining 1° tiles do on their shared edge, the first tile's valid post
    wins); nodata as NaN. Peak memory: the float64 mosaic and one tile, where merge holds several
    copies (a 4-tile 1″ mosaic: ~0.55 GB instead of ~1 GB). None for tiles off one grid."""
    from rasterio.transform import Affine

    t0 = datasets[0].transform
    rx, ry = t0.a, t0.e
    if t0.b or t0.d:
        return None
    left = min(ds.bounds.left for ds in datasets)
    top = max(ds.bounds.top for ds in datasets)
    offsets = []
    for ds in datasets:
        t = ds.transform
        if t.b or t.d or not (math.isclose(t.a, rx, rel_tol=1e-9) and math.isclose(t.e, ry, rel_tol=1e-9)):
            return None
        col, row = (t.c - left) / rx, (t.f - top) / ry
        if abs(col - round(col)) > 1e-6 or abs(row - round(row)) > 1e-6:
            return None
        offsets.append((int(round(row)), int(round(col))))
    height = max(r + ds.height for (r, _), ds in zip(offsets, datasets, strict=True))
    width = max(c + ds.width for (_, c), ds in zip(offsets, datasets, strict=True))
    import rasterio

    z = np.full((height, width), np.nan)
    # GDAL's block cache would keep every tile's blocks too (up to 5 % of the machine's memory).
    with rasterio.Env(GDAL_CACHEMAX=64):
        for (r, c), ds in zip(offsets, datasets, strict=True):
            tile = ds.read(1)
            ds_nodata = ds.nodata if ds.nodata is not None else nodata
            valid = (tile != ds_nodata) & np.isfinite(tile)
            dest = z[r:r + ds.height, c:c + ds.width]
            valid &= np.isnan(dest)
            np.copyto(dest, tile, where=valid)
            del tile, valid
    return z, Affine(rx, 0.0, left, 0.0, ry, top)


def _snap_to_grid(ds, bounds):
    """`bounds` grown outwards to whole pixels of `ds`'s grid, so that a part read is the file's own
    cells, not a resampling of them shifted by a fraction of a cell."""
    import math

    t = ds.transform
    rx, ry = t.a, -t.e
    west, south, east, north = bounds
    west = t.c + math.floor((west - t.c) / rx + 1e-9) * rx
    east = t.c + math.ceil((east - t.c) / rx - 1e-9) * rx
    north = t.f - math.floor((t.f - north) / ry + 1e-9) * ry
    south = t.f - math.ceil((t.f - south) / ry - 1e-9) * ry
    return west, south, east, north


def _check_adjoining(datasets, paths: list[str]) -> None:
    """Refuse tiles far apart: their mosaic would be mostly empty (and may not fit in memory)."""
    rx, ry = datasets[0].res
    lefts, bottoms, rights, tops = zip(*(ds.bounds for ds in datasets), strict=True)
    union_px = (max(rights) - min(lefts)) / rx * (max(tops) - min(bottoms)) / ry
    tiles_px = sum(ds.width * ds.height for ds in datasets)
    if union_px > 2.0 * tiles_px + 4 * (max(ds.width + ds.height for ds in datasets)):
        raise DemError(f"{' + '.join(paths)}: the tiles do not adjoin (their bounding box is "
                       f"{union_px / tiles_px:.0f} times their area); a mosaic needs adjoining tiles")


def _fill(z: np.ndarray, mode: str) -> np.ndarray:
    """Fill NaN cells: "nearest" takes the nearest valid cell, "interpolate" GDAL's inverse-distance fill."""
    bad = ~np.isfinite(z)
    if mode == "nearest":
        from scipy.ndimage import distance_transform_edt

        _, (ri, ci) = distance_transform_edt(bad, return_indices=True)
        return z[ri, ci]
    from rasterio.fill import fillnodata

    out = fillnodata(np.where(bad, 0.0, z).astype(np.float32), mask=(~bad).astype(np.uint8),
                     max_search_distance=max(z.shape))
    out = out.astype(np.float64)
    still = ~np.isfinite(out) | (bad & (out == 0.0))
    if still.any():  # beyond the search distance: fall back to nearest
        out[still] = _fill(np.where(still, np.nan, out), "nearest")[still]
    return out
