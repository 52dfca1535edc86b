"""Vertical datums: which geoid a DEM's heights are above, and converting them to another.

SRTM (1″ and 3″, and DTED made from it) is above the EGM96 geoid; Copernicus GLO-30 above EGM2008.
MAVLink's AMSL altitudes are what the vehicle's GNSS receiver reports as height above mean sea level
(ArduPilot and PX4 pass the receiver's MSL altitude through: `AP_GPS_UBLOX` reads `hMSL` from NAV-PVT,
PX4's `gps` driver `alt` likewise), and u-blox receivers model the geoid with EGM96. The two geoids
differ by up to a few metres over land; the ellipsoid (WGS 84) differs from either by up to ±100 m.

Conversion uses PROJ's geoid grids through pyproj (`us_nga_egm96_15.tif`, `us_nga_egm08_25.tif`,
from PROJ-data). A grid that is not installed is a clear error naming it and how to get it — never a
silent no-op (PROJ would otherwise fall back to a "ballpark" transformation that changes nothing).
"""

from __future__ import annotations

import numpy as np

from mission_planner.errors import DemError

# name → (PROJ vertical CRS, description)
DATUMS = {
    "egm96": ("EPSG:5773", "EGM96 geoid (SRTM, DTED; what u-blox GNSS reports as MSL)"),
    "egm2008": ("EPSG:3855", "EGM2008 geoid (Copernicus GLO-30)"),
    "wgs84": ("EPSG:4979", "WGS 84 ellipsoid (GNSS ellipsoidal height)"),
}
VERTICAL_EPSG = {5773: "egm96", 3855: "egm2008"}
TAG = "MISSION_PLANNER_VERTICAL_DATUM"  # GeoTIFF metadata tag written by `dem clip` / `dem mosaic`


def describe(datum: str | None) -> str:
    """A line for `dem info` and reports."""
    if datum is None:
        return "unknown (heights taken as AMSL as they are; declare it with [terrain] dem_datum)"
    return DATUMS[datum][1]


def altitudes_note(datum: str | None) -> str:
    """What a plan's AMSL altitudes are heights above, for its report."""
    if datum is None:
        return ("the DEM does not say its vertical datum: the AMSL altitudes are its heights as they are "
                "([terrain] dem_datum declares it)")
    note = f"the mission's AMSL altitudes are heights above the {describe(datum)}"
    if datum != "egm96":
        note += ("; the vehicle's GNSS reports MSL above EGM96 (u-blox), a difference of up to a few metres "
                 "([terrain] vertical_datum = \"egm96\" converts)")
    return note


def _crs(datum: str):
    from pyproj import CRS

    if datum == "wgs84":
        return CRS.from_epsg(4979)
    return CRS.from_user_input(f"EPSG:4326+{DATUMS[datum][0].split(':')[1]}")


def offset_function(src: str, dst: str):
    """A function (lon, lat) → metres to add to `src` heights to get `dst` heights.

    Raises DemError naming the PROJ grid(s) to install when the best transformation needs one that
    is missing (PROJ would otherwise use its grid-free "ballpark" transformation: a no-op).
    """
    import warnings

    from pyproj.transformer import TransformerGroup

    _use_grid_folders()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "Best transformation is not available": handled below
        group = TransformerGroup(_crs(src), _crs(dst), always_xy=True)
    if not group.best_available:
        best = group.unavailable_operations[0]
        grids = [g.short_name for g in best.grids if not g.available]
        raise DemError(f"converting heights from {src.upper()} to {dst.upper()} needs the PROJ grid(s) "
                       f"{', '.join(grids)}, not installed here: get them with `projsync --file {grids[0]}` "
                       f"(or from https://cdn.proj.org into a folder named by ${GRIDS_ENV}), or plan in the DEM's "
                       f"own datum")
    t = group.transformers[0]
    if "ballpark" in (t.description or ""):
        raise DemError(f"PROJ knows no transformation from {src.upper()} to {dst.upper()} heights")

    def offset(lon: np.ndarray, lat: np.ndarray) -> np.ndarray:
        lon = np.asarray(lon, dtype=np.float64)
        lat = np.asarray(lat, dtype=np.float64)
        _, _, z = t.transform(lon, lat, np.zeros_like(lon), errcheck=True)
        return np.asarray(z, dtype=np.float64)

    return offset


GRIDS_ENV = "MISSION_PLANNER_PROJ_GRIDS"


def _use_grid_folders() -> None:
    """Add the folders $MISSION_PLANNER_PROJ_GRIDS names (geoid grids kept outside PROJ's own data
    folders) to pyproj's search path. PROJ also finds grids in its user folder, where `projsync` puts
    them. (PROJ_DATA itself is not the place: rasterio's GDAL looks for proj.db there.)"""
    import os

    from pyproj import datadir

    have = datadir.get_data_dir().split(os.pathsep)
    for folder in os.environ.get(GRIDS_ENV, "").split(os.pathsep):
        if folder and folder not in have and os.path.isdir(folder):
            datadir.append_data_dir(folder)


def convert(dem, dst: str) -> None:
    """Convert `dem`'s heights (in place) from its `vertical_datum` to `dst`.

    The geoid separation varies over tens of kilometres, so it is computed on a grid of at most
    ~200 × 200 cell centres and interpolated bilinearly to every cell (error well under 1 cm).
    """
    src = dem.vertical_datum
    if src is None:
        raise DemError(f"{dem.source}: its vertical datum is unknown, so its heights cannot be converted to "
                       f"{dst.upper()}; declare it with [terrain] dem_datum")
    if src == dst:
        return
    offset = offset_function(src, dst)
    rows, cols = dem.shape
    step_r = max(1, rows // 200)
    step_c = max(1, cols // 200)
    rr = np.unique(np.r_[np.arange(0, rows, step_r), rows - 1])
    cc = np.unique(np.r_[np.arange(0, cols, step_c), cols - 1])
    gr, gc = np.meshgrid(rr + 0.5, cc + 0.5, indexing="ij")
    x, y = dem.transform @ (gc, gr)
    if not dem.crs.is_geographic:
        from rasterio.warp import transform as warp

        lon, lat = warp(dem.crs, "EPSG:4326", x.ravel(), y.ravel())
        x, y = np.reshape(lon, gr.shape), np.reshape(lat, gr.shape)
    coarse = offset(x.ravel(), y.ravel()).reshape(gr.shape)
    # Bilinear on the coarse grid, one axis after the other (no full-size coordinate arrays).
    j0, j1, wc = _lerp(cc, cols)
    along = coarse[:, j0] * (1.0 - wc) + coarse[:, j1] * wc  # (len(rr), cols)
    i0, i1, wr = _lerp(rr, rows)
    dem.elevation = dem.elevation + along[i0] * (1.0 - wr)[:, None] + along[i1] * wr[:, None]
    dem.vertical_datum = dst


def _lerp(knots: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For 0..n-1: the knots on either side (indices into `knots`, which starts at 0 and ends at n-1)
    and the weight of the upper one."""
    x = np.arange(n)
    hi = np.clip(np.searchsorted(knots, x, side="right"), 1, len(knots) - 1)
    lo = hi - 1
    span = np.maximum(knots[hi] - knots[lo], 1)
    return lo, hi, np.clip((x - knots[lo]) / span, 0.0, 1.0)
