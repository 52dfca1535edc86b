"""Terrain against the real DEMs in ../shared/dems: loading, agreement with rasterio, the built-in DEM,
the local frame, nodata, mosaics and bad input."""

from __future__ import annotations

import os
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
import rasterio
from conftest import SHARED, require_shared
from pyproj import Transformer
from rasterio.transform import from_origin
from rasterio.windows import Window

from mission_planner.errors import DemError
from mission_planner.terrain import LocalFrame, Terrain, open_dem

DEM_DIR = SHARED / "dems"
DEM_NAMES = sorted(p.name for p in DEM_DIR.iterdir() if p.suffix != ".md") if DEM_DIR.is_dir() else ["<none>"]
SAOTOME = "saotome_srtm3_dted1_bbonenfant.dt1"


@pytest.fixture(scope="module")
def terrains() -> dict[str, Terrain]:
    """Terrain of each shared DEM, built once (lazily, by name)."""
    cache: dict[str, Terrain] = {}

    class _Lazy(dict):
        def __missing__(self, name: str) -> Terrain:
            cache[name] = Terrain.from_dem(open_dem(require_shared(f"dems/{name}")))
            return cache[name]

    return _Lazy()


def rasterio_bilinear(path: Path, lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
    """Reference heights: pyproj to the file's CRS, its affine transform, bilinear between the four
    posts of `dataset.read` (NaN where a post is nodata or the point is outside)."""
    with rasterio.open(path) as ds:
        z = np.ma.filled(ds.read(1, masked=True).astype(np.float64), np.nan)
        tr = Transformer.from_crs("EPSG:4326", ds.crs, always_xy=True)
        nx, ny = tr.transform(lon, lat)
        col, row = ~ds.transform * (np.asarray(nx), np.asarray(ny))
    c = np.asarray(col) - 0.5  # pixel-centre (post) index
    r = np.asarray(row) - 0.5
    rows, cols = z.shape
    inside = (c >= 0) & (c <= cols - 1) & (r >= 0) & (r <= rows - 1)
    c0 = np.clip(np.floor(c).astype(int), 0, cols - 2)
    r0 = np.clip(np.floor(r).astype(int), 0, rows - 2)
    fc, fr = c - c0, r - r0
    top = z[r0, c0] * (1 - fc) + z[r0, c0 + 1] * fc
    bot = z[r0 + 1, c0] * (1 - fc) + z[r0 + 1, c0 + 1] * fc
    return np.where(inside, top * (1 - fr) + bot * fr, np.nan)


def random_latlon(terrain: Terrain, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Uniform random points over the terrain's inscribed rectangle, as lat/lon."""
    rng = np.random.default_rng(seed)
    x0, x1, y0, y1 = terrain.bounds
    return terrain.frame.to_geodetic(rng.uniform(x0, x1, n), rng.uniform(y0, y1, n))


# --- every shared DEM --------------------------------------------------------------------------------
@pytest.mark.parametrize("name", DEM_NAMES)
def test_every_shared_dem_loads(name: str) -> None:
    dem = open_dem(require_shared(f"dems/{name}"))
    assert dem.crs is not None and dem.shape[0] > 1 and dem.shape[1] > 1
    lo, hi = np.nanmin(dem.elevation), np.nanmax(dem.elevation)
    assert -500 < lo < hi < 9000
    assert dem.nodata_count == int(np.isnan(dem.elevation).sum())


@pytest.mark.parametrize("name", DEM_NAMES)
def test_elevation_agrees_with_rasterio_bilinear(name: str, terrains) -> None:
    path = require_shared(f"dems/{name}")
    terrain = terrains[name]
    lat, lon = random_latlon(terrain, 3000, seed=len(name))
    ours = terrain.elevation_latlon(lat, lon, strict=False)
    ref = rasterio_bilinear(path, lat, lon)
    ok = np.isfinite(ref)
    assert ok.sum() > 1000  # enough real data points compared
    np.testing.assert_allclose(ours[ok], ref[ok], rtol=0, atol=0.5)
    # Nodata is never a number: wherever rasterio's posts hold a void, we report NaN too.
    assert np.isnan(ours[~ok]).all()


def test_mount_washington_summit() -> None:
    terrain = Terrain.from_dem(open_dem(require_shared("dems/N44W072.hgt")))
    z = float(terrain.elevation_latlon(44.2706, -71.3033))
    assert abs(z - 1917.0) < 15.0


# --- the built-in DEM --------------------------------------------------------------------------------
def test_builtin_jacksboro_georeference_from_its_own_bounds() -> None:
    import matplotlib.cbook as cbook

    data = cbook.get_sample_data("jacksboro_fault_dem.npz")
    dem = open_dem("builtin:jacksboro")
    assert dem.shape == data["elevation"].shape == (344, 403)
    west, south, east, north = dem.lonlat_bounds()
    # The npz stores the first row's edge as ymin (north) and the last row's as ymax (south).
    np.testing.assert_allclose([west, east, south, north],
                               [data["xmin"], data["xmax"], data["ymax"], data["ymin"]], atol=1e-9)
    np.testing.assert_allclose(dem.resolution, [data["dx"], data["dy"]])
    assert (east - west) / dem.resolution[0] == pytest.approx(403)  # extents are cell edges


def test_builtin_jacksboro_is_north_up() -> None:
    dem = open_dem("builtin:jacksboro")
    terrain = Terrain.from_dem(dem)
    # 36.60 N, 84.25 W is the centre of cell (row 159, col 196), which holds 513 m.
    assert dem.elevation[159, 196] == 513.0
    assert float(terrain.elevation_latlon(36.60, -84.25)) == pytest.approx(513.0, abs=0.01)
    col, row = ~dem.transform * (-84.25, 36.60)
    assert (int(row), int(col)) == (159, 196)
    # The high Cumberland Mountains (above 850 m) lie in the south rows, not the north.
    z = dem.elevation
    n = z.shape[0]
    high = z > 850
    assert high[n // 2:].sum() > 0.8 * high.sum()
    assert high[: n // 4].mean() < 0.001
    # So the southern half, sampled through the frame, is the higher one.
    x0, x1, y0, y1 = terrain.bounds
    gx, gy, g = terrain.grid(bounds=(x0, x1, y0, y1))
    south_half = g[gy < (y0 + y1) / 2]
    north_half = g[gy >= (y0 + y1) / 2]
    assert (south_half > 850).sum() > 4 * (north_half > 850).sum()


# --- the local frame ---------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["N44W072.hgt", "longyearbyen1990_utm33_20m_xdem.tif", "builtin"])
def test_frame_round_trip_below_a_millimetre(name: str, terrains) -> None:
    terrain = Terrain.from_dem(open_dem("builtin:jacksboro")) if name == "builtin" else terrains[name]
    frame = terrain.frame
    west, south, east, north = terrain.dem.lonlat_bounds()
    rng = np.random.default_rng(7)
    lat = rng.uniform(south, north, 20000)
    lon = rng.uniform(west, east, 20000)
    x, y = frame.to_local(lat, lon)
    lat2, lon2 = frame.to_geodetic(x, y)
    x2, y2 = frame.to_local(lat2, lon2)
    # lat/lon → frame → lat/lon: error in metres on the ground.
    dn = np.radians(lat2 - lat) * 6_371_000
    de = np.radians(lon2 - lon) * 6_371_000 * np.cos(np.radians(lat))
    assert np.hypot(dn, de).max() < 1e-3
    # frame → lat/lon → frame, from frame points anywhere over the DEM.
    xs = rng.uniform(x.min(), x.max(), 20000)
    ys = rng.uniform(y.min(), y.max(), 20000)
    xr, yr = frame.to_local(*frame.to_geodetic(xs, ys))
    assert np.hypot(xr - xs, yr - ys).max() < 1e-3
    assert np.hypot(x2 - x, y2 - y).max() < 1e-3


def test_frame_axes_point_east_and_north() -> None:
    frame = LocalFrame(44.5, -71.5)
    x, y = frame.to_local(44.5, -71.49)
    assert x > 700 and abs(y) < 1
    x, y = frame.to_local(44.51, -71.5)
    assert abs(x) < 1e-6 and y == pytest.approx(1111.6, abs=2)


def test_arrays_in_arrays_out() -> None:
    terrain = Terrain.from_dem(open_dem("builtin:jacksboro"))
    x = np.zeros((3, 4))
    assert terrain.elevation(x, x).shape == (3, 4)
    assert terrain.elevation(x, 0.0).shape == (3, 4)


# --- outside and nodata ------------------------------------------------------------------------------
def test_points_outside_are_an_error() -> None:
    terrain = Terrain.from_dem(open_dem("builtin:jacksboro"))
    x0, x1, y0, y1 = terrain.bounds
    with pytest.raises(DemError, match="outside the DEM builtin:jacksboro"):
        terrain.elevation([0.0, x1 + 20_000], [0.0, 0.0])
    with pytest.raises(DemError, match="outside"):
        terrain.elevation_latlon(36.3, -84.25)  # 16 km south of the DEM
    assert np.isnan(terrain.elevation(x1 + 20_000, 0.0, strict=False))
    assert np.isfinite(terrain.elevation(0.0, 0.0))


def _void_latlon(dem) -> tuple[float, float]:
    """lat/lon of the centre of a cell two cells deep inside a void."""
    from scipy.ndimage import binary_erosion

    rows, cols = np.nonzero(binary_erosion(np.isnan(dem.elevation), iterations=2))
    lon, lat = dem.transform * (cols[0] + 0.5, rows[0] + 0.5)
    return float(lat), float(lon)


def test_saotome_voids_raise_naming_the_location() -> None:
    path = require_shared(f"dems/{SAOTOME}")
    dem = open_dem(path)
    assert dem.nodata_count == 4072
    lat, lon = _void_latlon(dem)
    terrain = Terrain.from_dem(dem)
    with pytest.raises(DemError, match=rf"void.*lat {lat:.6f}, lon {lon:.6f}"):
        terrain.elevation_latlon(lat, lon)
    with pytest.raises(DemError, match="void"):  # one void point among valid ones poisons the query
        terrain.elevation_latlon([0.2, lat], [6.6, lon])
    assert np.isfinite(terrain.elevation_latlon(0.2, 6.6))


@pytest.mark.parametrize("fill", ["nearest", "interpolate"])
def test_saotome_fill_gives_finite_values(fill: str) -> None:
    path = require_shared(f"dems/{SAOTOME}")
    lat, lon = _void_latlon(open_dem(path))
    dem = open_dem(path, fill=fill)
    assert dem.filled == fill and np.isfinite(dem.elevation).all()
    z = float(Terrain.from_dem(dem).elevation_latlon(lat, lon))
    assert 0.0 < z < 2100.0  # a void in the island's steep interior, not sea level


def test_unknown_fill_is_refused() -> None:
    with pytest.raises(DemError, match="unknown nodata fill"):
        open_dem("builtin:jacksboro", fill="zero")


def test_longyearbyen_nodata(terrains) -> None:
    name = "longyearbyen1990_utm33_20m_xdem.tif"
    path = require_shared(f"dems/{name}")
    terrain = terrains[name]
    assert terrain.dem.nodata_count == 178413
    with rasterio.open(path) as ds:
        mask = ds.read_masks(1) == 0
    assert int(mask.sum()) == terrain.dem.nodata_count
    rows, cols = np.nonzero(mask)
    k = len(rows) // 2
    lon_lat = Transformer.from_crs(terrain.dem.crs, "EPSG:4326", always_xy=True).transform(
        *(terrain.dem.transform * (cols[k] + 0.5, rows[k] + 0.5)))
    with pytest.raises(DemError, match="no data"):
        terrain.elevation_latlon(lon_lat[1], lon_lat[0])


def test_chrismasterrain2_nodata() -> None:
    path = require_shared("dems/ChrismasTerrain2.tif")
    dem = open_dem(path)
    assert dem.nodata_count == 53131
    assert np.nanmin(dem.elevation) > -3  # the -3.4e38 sentinel never leaks in as a height
    terrain = Terrain.from_dem(dem)
    gx, gy, g = terrain.grid(step_m=50.0)
    assert np.isnan(g).any() and np.isfinite(g).any()
    j, i = np.argwhere(np.isnan(g))[0]
    with pytest.raises(DemError, match="no data"):
        terrain.elevation(gx[i], gy[j])
    filled = Terrain.from_dem(open_dem(path, fill="nearest"))
    assert np.isfinite(filled.elevation(gx[i], gy[j]))


# --- mosaics -----------------------------------------------------------------------------------------
def test_mosaic_of_two_halves_reads_as_the_original(tmp_path: Path) -> None:
    src = require_shared("dems/bigtujunga_srtm30m_utm11_topotoolbox.tif")
    with rasterio.open(src) as ds:
        half = ds.width // 2
        parts = []
        for name, win in [("left", Window(0, 0, half, ds.height)),
                          ("right", Window(half, 0, ds.width - half, ds.height))]:
            profile = ds.profile | {"driver": "GTiff", "width": win.width, "height": win.height,
                                    "transform": ds.window_transform(win)}
            out = tmp_path / f"{name}.tif"
            with rasterio.open(out, "w", **profile) as dst:
                dst.write(ds.read(1, window=win), 1)
            parts.append(str(out))
    original = open_dem(src)
    mosaic = open_dem(parts)
    assert mosaic.shape == original.shape
    assert mosaic.transform.almost_equals(original.transform)
    np.testing.assert_array_equal(mosaic.elevation, original.elevation)
    frame = Terrain.from_dem(original).frame
    t0, t1 = Terrain.from_dem(original, frame), Terrain.from_dem(mosaic, frame)
    lat, lon = random_latlon(t0, 2000, seed=3)
    np.testing.assert_array_equal(t1.elevation_latlon(lat, lon), t0.elevation_latlon(lat, lon))
    # Across the seam between the tiles, too.
    seam_lon, seam_lat = Transformer.from_crs(original.crs, "EPSG:4326", always_xy=True).transform(
        *(original.transform * (half, original.shape[0] / 2)))
    assert t1.elevation_latlon(seam_lat, seam_lon) == t0.elevation_latlon(seam_lat, seam_lon)


def test_tiles_on_one_grid_are_placed_as_rasterio_merge_builds_them(tmp_path: Path) -> None:
    """Tiles on one grid are read straight into the mosaic (one tile in memory at a time) — the same
    array and transform as rasterio.merge's (method "first"): three 1° tiles sharing their edge posts as
    SRTM's do, each with voids, one of them under a valid post of its neighbour on the shared edge."""
    from rasterio.merge import merge

    n = 61
    step = 1.0 / (n - 1)
    rng = np.random.default_rng(2)
    paths = []
    for k, (lon0, lat1) in enumerate(((-72.0, 45.0), (-71.0, 45.0), (-72.0, 44.0))):
        z = rng.uniform(100, 900, (n, n)).astype(np.int16)
        z[rng.random((n, n)) < 0.05] = -32768
        if k == 1:
            z[:, 0] = -32768  # the shared edge: the first tile's posts fill it
        path = tmp_path / f"t{k}.tif"
        with rasterio.open(path, "w", driver="GTiff", width=n, height=n, count=1, dtype="int16", crs="EPSG:4326",
                           transform=from_origin(lon0 - step / 2, lat1 + step / 2, step, step), nodata=-32768) as ds:
            ds.write(z, 1)
        paths.append(str(path))
    mosaic = open_dem(paths)
    datasets = [rasterio.open(p) for p in paths]
    try:
        want, transform = merge(datasets, nodata=-32768)
        from mission_planner.terrain.dem import _place_tiles

        assert _place_tiles(datasets, -32768) is not None  # the direct path, not merge again
    finally:
        for ds in datasets:
            ds.close()
    want = want[0].astype(np.float64)
    want[want == -32768] = np.nan
    assert mosaic.transform.almost_equals(transform)
    np.testing.assert_array_equal(mosaic.elevation, want)
    assert mosaic.nodata_count == int(np.isnan(want).sum()) > 0


def test_mosaic_of_far_apart_tiles_is_refused() -> None:
    a, b = require_shared("dems/N44W072.hgt"), require_shared(f"dems/{SAOTOME}")
    with pytest.raises(DemError, match="do not adjoin"):
        open_dem([a, b])


# --- bad input ---------------------------------------------------------------------------------------
def _text_file(tmp: Path) -> Path:
    p = tmp / "notes.tif"
    p.write_text("this is not a raster\n")
    return p


def _no_crs(tmp: Path) -> Path:
    p = tmp / "nocrs.tif"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with rasterio.open(p, "w", driver="GTiff", width=8, height=8, count=1, dtype="float32",
                           transform=from_origin(0, 8, 1, 1)) as ds:
            ds.write(np.ones((1, 8, 8), "float32"))
    return p


def _truncated(tmp: Path) -> Path:
    src = require_shared("dems/fortworth_3arcsec_pysheds.tif")
    p = tmp / "truncated.tif"
    shutil.copyfile(src, p)
    os.truncate(p, p.stat().st_size // 2)  # header intact, half the strips gone
    return p


def _zero_size(tmp: Path) -> Path:
    p = tmp / "empty.vrt"
    p.write_text('<VRTDataset rasterXSize="0" rasterYSize="0"><SRS>EPSG:4326</SRS>'
                 "<GeoTransform>0,1,0,0,0,-1</GeoTransform>"
                 '<VRTRasterBand dataType="Float32" band="1"/></VRTDataset>')
    return p


def _all_nodata(tmp: Path) -> Path:
    p = tmp / "allvoid.tif"
    with rasterio.open(p, "w", driver="GTiff", width=8, height=8, count=1, dtype="int16", crs="EPSG:4326",
                       transform=from_origin(10, 10, 0.001, 0.001), nodata=-32768) as ds:
        ds.write(np.full((1, 8, 8), -32768, "int16"))
    return p


def _missing(tmp: Path) -> Path:
    return tmp / "N45W072.hgt"


def _directory(tmp: Path) -> Path:
    p = tmp / "tiles"
    p.mkdir()
    return p


def _name_too_long(tmp: Path) -> Path:
    return tmp / ("n" * 300 + ".tif")  # os.stat: ENAMETOOLONG (Path.exists raised it on Python 3.11)


def _under_a_file(tmp: Path) -> Path:
    (tmp / "plain").write_text("x")
    return tmp / "plain" / "dem.tif"  # ENOTDIR


BAD_INPUTS = {
    "text file": (_text_file, "not a raster"),
    "no CRS": (_no_crs, "no CRS"),
    "truncated": (_truncated, "cannot read|not a raster"),
    "zero size": (_zero_size, "dimensions : 0 x 0|empty"),
    "every cell nodata": (_all_nodata, "no valid elevation"),
    "missing": (_missing, "no such file"),
    "directory": (_directory, "directory"),
    "name too long": (_name_too_long, "cannot open it: File name too long"),
    "under a file": (_under_a_file, "no such file|cannot open it: Not a directory"),
}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_input_is_a_dem_error_naming_the_file(case: str, tmp_path: Path) -> None:
    make, why = BAD_INPUTS[case]
    path = make(tmp_path)
    with pytest.raises(DemError, match=why) as info:
        open_dem(path)
    assert str(path) in str(info.value)
    # The same file as one tile of a mosaic.
    good = require_shared("dems/fortworth_3arcsec_pysheds.tif")
    with pytest.raises(DemError) as info:
        open_dem([good, path])
    assert str(path) in str(info.value)


def test_unknown_builtin_is_refused() -> None:
    with pytest.raises(DemError, match="builtin:jacksboro"):
        open_dem("builtin:everest")


# --- profile -----------------------------------------------------------------------------------------
def test_profile_spacing_and_heights(terrains) -> None:
    terrain = terrains["N44W072.hgt"]
    a = np.array([-20_000.0, -30_000.0, 1500.0])
    b = np.array([25_000.0, 40_000.0, 2500.0])
    s, pts, ground = terrain.profile(a, b)
    assert np.all(np.diff(s) <= terrain.resolution_m + 1e-9) and np.all(np.diff(s) > 0)
    assert s[0] == 0 and s[-1] == pytest.approx(np.hypot(*(b - a)[:2]))
    np.testing.assert_allclose(pts[0], a)
    np.testing.assert_allclose(pts[-1], b)
    np.testing.assert_allclose(np.diff(pts[:, 2]) / np.diff(s), (b[2] - a[2]) / s[-1])  # on the segment
    np.testing.assert_array_equal(ground, terrain.elevation(pts[:, 0], pts[:, 1]))
    assert ground.max() - ground.min() > 300  # it crosses real mountains
    with pytest.raises(DemError, match="outside"):
        terrain.profile(a, np.array([200_000.0, 0.0, 0.0]))


@pytest.mark.parametrize(("crs", "datum"), [("EPSG:4326+5773", "egm96"), ("EPSG:4326+3855", "egm2008"),
                                            ("EPSG:32633+5773", "egm96"), ("EPSG:4979", None)])
def test_compound_crs_heights_are_orthometric_and_3d_geographic_ones_ellipsoidal(tmp_path, crs, datum) -> None:
    """A DEM whose CRS is compound (a horizontal CRS + a vertical one: gravity-related heights) opens, with the
    geoid its vertical CRS names; a 3-D geographic CRS (ellipsoidal heights) is refused, naming the file."""
    west, north, step = (10.0, 50.0, 0.001) if crs.startswith("EPSG:4") else (500000.0, 5540000.0, 100.0)
    path = tmp_path / "dem.tif"
    with rasterio.open(path, "w", driver="GTiff", width=40, height=40, count=1, dtype="float32", crs=crs,
                       transform=from_origin(west, north, step, step)) as ds:
        ds.write(np.full((1, 40, 40), 321.0, dtype=np.float32))
    if datum is None:
        with pytest.raises(DemError, match=f"{path}: heights are ellipsoidal"):
            open_dem(str(path))
        return
    dem = open_dem(str(path))
    assert dem.vertical_datum == datum and np.all(dem.elevation == 321.0)
    t = Terrain.from_dem(dem)
    x0, x1, y0, y1 = t.bounds
    assert t.elevation(np.array([0.5 * (x0 + x1)]), np.array([0.5 * (y0 + y1)]))[0] == pytest.approx(321.0)
