"""`mission-planner dem info` and `mission-planner elevation`: output, JSON, and user errors (exit 2)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import require_shared

from mission_planner.cli import main


def run(*args: str):
    return CliRunner().invoke(main, list(args))


def test_dem_info_text_builtin() -> None:
    r = run("dem", "info", "builtin:jacksboro")
    assert r.exit_code == 0, r.output
    assert "EPSG:4326" in r.output
    assert "403 x 344" in r.output
    assert "lon -84.413750 .. -84.077917, lat 36.446250 .. 36.732917" in r.output
    assert "236.0 .. 1076.0 m" in r.output
    assert "(~74.5 m)" in r.output


def test_dem_info_json_projected_with_nodata() -> None:
    path = require_shared("dems/longyearbyen1990_utm33_20m_xdem.tif")
    r = run("dem", "info", str(path), "--json")
    assert r.exit_code == 0, r.output
    info = json.loads(r.output)
    assert info["driver"] == "GTiff" and info["crs"] == "EPSG:32633"
    assert (info["width"], info["height"]) == (1332, 985)
    assert info["resolution_units"] == "metre" and info["resolution_m"] == pytest.approx(20.0)
    b = info["bounds_lonlat"]
    np.testing.assert_allclose([b["west"], b["south"], b["east"], b["north"]],
                               [15.120711, 77.960954, 16.283440, 78.140299], atol=1e-5)
    assert info["nodata_count"] == 178413
    assert 5.0 < info["elevation_min_m"] < 6.0 and 1020 < info["elevation_max_m"] < 1021


def test_dem_info_hgt_native_and_metric_resolution() -> None:
    info = json.loads(run("dem", "info", "--json", str(require_shared("dems/N44W072.hgt"))).output)
    assert info["driver"] == "SRTMHGT" and info["resolution_units"] == "degree"
    np.testing.assert_allclose(info["resolution"], [1 / 1200, 1 / 1200])
    assert 60 < info["resolution_m"] < 70  # 3" of longitude at 44.5 N
    assert info["nodata_count"] == 0


def test_elevation_text_one_line_per_point() -> None:
    path = require_shared("dems/N44W072.hgt")
    r = run("elevation", "--dem", str(path), "44.2706", "-71.3033", "44.5", "-71.5")
    assert r.exit_code == 0, r.output
    lines = r.output.strip().splitlines()
    assert len(lines) == 2
    lat, lon, z = lines[0].split()
    assert (float(lat), float(lon)) == (44.2706, -71.3033)
    assert abs(float(z) - 1917) < 15


def test_elevation_json_builtin() -> None:
    r = run("elevation", "--dem", "builtin:jacksboro", "--json", "36.60", "-84.25")
    assert r.exit_code == 0, r.output
    out = json.loads(r.output)
    assert out["dem"] == "builtin:jacksboro" and out["fill"] is None
    assert out["points"] == [{"lat": 36.6, "lon": -84.25, "elevation_m": pytest.approx(513.0, abs=0.01)}]


def test_elevation_void_error_then_fill() -> None:
    path = str(require_shared("dems/saotome_srtm3_dted1_bbonenfant.dt1"))
    void = ("0.3175", "6.583333")  # cell (819, 700), inside an SRTM void
    r = run("elevation", "--dem", path, *void)
    assert r.exit_code == 2
    assert "error:" in r.output and "void" in r.output and "lat 0.317500" in r.output
    for fill in ("nearest", "interpolate"):
        r = run("elevation", "--dem", path, "--fill", fill, *void)
        assert r.exit_code == 0, r.output
        assert np.isfinite(float(r.output.split()[2]))


def test_elevation_mosaic_with_repeated_dem(tmp_path: Path) -> None:
    import rasterio
    from rasterio.windows import Window

    src = require_shared("dems/fortworth_3arcsec_pysheds.tif")
    tiles = []
    with rasterio.open(src) as ds:
        half = ds.height // 2
        for name, win in [("north", Window(0, 0, ds.width, half)),
                          ("south", Window(0, half, ds.width, ds.height - half))]:
            p = tmp_path / f"{name}.tif"
            profile = ds.profile | {"width": win.width, "height": win.height,
                                    "transform": ds.window_transform(win)}
            with rasterio.open(p, "w", **profile) as dst:
                dst.write(ds.read(1, window=win), 1)
            tiles.append(str(p))
    pts = ["32.60", "-97.30", "32.75", "-97.40"]
    whole = run("elevation", "--dem", str(src), *pts)
    mosaic = run("elevation", "--dem", tiles[0], "--dem", tiles[1], *pts)
    assert whole.exit_code == mosaic.exit_code == 0, mosaic.output
    assert mosaic.output == whole.output


@pytest.mark.parametrize("coords", [["36.6"], ["36.6", "-84.25", "36.7"], ["36.6", "east"], ["nan", "1"]])
def test_elevation_bad_coordinates_are_usage_errors(coords: list[str]) -> None:
    r = run("elevation", "--dem", "builtin:jacksboro", *coords)
    assert r.exit_code == 2
    assert "Usage:" in r.output


def test_elevation_outside_is_an_error() -> None:
    r = run("elevation", "--dem", "builtin:jacksboro", "40.0", "-84.0")
    assert r.exit_code == 2
    assert "error:" in r.output and "outside the DEM builtin:jacksboro" in r.output


def _bad_files(tmp: Path) -> dict[str, Path]:
    import os
    import shutil
    import warnings

    import rasterio
    from rasterio.transform import from_origin

    text = tmp / "readme.txt"
    text.write_text("not a raster")
    nocrs = tmp / "nocrs.tif"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with rasterio.open(nocrs, "w", driver="GTiff", width=4, height=4, count=1, dtype="float32",
                           transform=from_origin(0, 4, 1, 1)) as ds:
            ds.write(np.ones((1, 4, 4), "float32"))
    truncated = tmp / "truncated.tif"
    shutil.copyfile(require_shared("dems/fortworth_3arcsec_pysheds.tif"), truncated)
    os.truncate(truncated, truncated.stat().st_size // 2)
    empty = tmp / "empty.vrt"
    empty.write_text('<VRTDataset rasterXSize="0" rasterYSize="0"><SRS>EPSG:4326</SRS>'
                     '<VRTRasterBand dataType="Float32" band="1"/></VRTDataset>')
    folder = tmp / "folder"
    folder.mkdir()
    return {"text": text, "nocrs": nocrs, "truncated": truncated, "empty": empty,
            "missing": tmp / "nope.hgt", "directory": folder, "name too long": tmp / ("n" * 300 + ".tif")}


@pytest.mark.parametrize("case", ["text", "nocrs", "truncated", "empty", "missing", "directory", "name too long"])
def test_bad_dem_files_exit_2_naming_the_file(case: str, tmp_path: Path) -> None:
    path = _bad_files(tmp_path)[case]
    for args in (["dem", "info", str(path)], ["elevation", "--dem", str(path), "1", "2"]):
        r = run(*args)
        assert r.exit_code == 2, r.output
        assert r.output.startswith("error: ") and str(path) in r.output
        assert "Traceback" not in r.output


def test_python_dash_m_runs_the_cli() -> None:
    r = subprocess.run([sys.executable, "-m", "mission_planner", "elevation", "--dem", "builtin:jacksboro",
                        "36.60", "-84.25"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["36.600000", "-84.250000", "513.00"]
    r = subprocess.run([sys.executable, "-m", "mission_planner", "dem", "info", "/nonexistent/x.tif"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr.startswith("error: /nonexistent/x.tif")


@pytest.mark.parametrize("crs", ["EPSG:4326", "EPSG:32633", "EPSG:28348", "EPSG:3857", "EPSG:2263", "EPSG:4326+5773",
                                 "+proj=tmerc +lat_0=0 +lon_0=15 +k=0.9996 +x_0=500000 +datum=WGS84 +units=m"])
def test_dem_info_crs_facts_without_pyproj_are_pyprojs(crs: str) -> None:
    """`dem info` reads the CRS's code, name and axis unit from rasterio (GDAL) without importing pyproj; they
    are pyproj's, for geographic, projected, feet-based and code-less CRSs (the last through pyproj itself)."""
    from pyproj import CRS as ProjCRS
    from rasterio.crs import CRS

    from mission_planner.cli.dem import _crs_facts

    rio = CRS.from_user_input(crs)
    pcrs = ProjCRS.from_user_input(rio.to_wkt())
    epsg = pcrs.to_epsg()
    assert _crs_facts(rio) == (f"EPSG:{epsg}" if epsg else pcrs.to_string(), pcrs.name, pcrs.axis_info[0].unit_name)


def test_dem_info_builtin_does_not_import_pyproj() -> None:
    code = ("import sys\nfrom mission_planner.__main__ import run\nsys.argv = ['mission-planner', 'dem', 'info', "
            "'builtin:jacksboro']\ntry:\n    run()\nfinally:\n    print('pyproj loaded:', 'pyproj' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                       cwd=Path(__file__).resolve().parents[1])
    assert r.returncode == 0 and "EPSG:4326 (WGS 84)" in r.stdout, r.stdout + r.stderr
    assert r.stdout.strip().endswith("pyproj loaded: False"), r.stdout
