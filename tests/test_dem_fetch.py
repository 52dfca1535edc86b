"""`dem fetch` and the tile cache, against a tile server on loopback (tests/dem_server.py) serving tiles
cut from ../shared/dems/N44W072.hgt under each source's real naming and layout. No test touches the
internet: every fetch goes to the loopback server through --mirror or $MISSION_PLANNER_MIRROR_*."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import rasterio
from click.testing import CliRunner
from conftest import require_shared
from dem_server import TileServer, copernicus_cog, srtm1_zip, srtm3_zip

from mission_planner.cli import main
from mission_planner.terrain.fetch import Tile, TileCache, copernicus_width, tiles_for_bbox

COP = "/Copernicus_DSM_COG_10_N44_00_W072_00_DEM/Copernicus_DSM_COG_10_N44_00_W072_00_DEM.tif"
COP_NAME = "Copernicus_DSM_COG_10_N44_00_W072_00_DEM.tif"
SRTM1 = "/SRTM1/N44W072.hgt.zip"
SRTM3 = "/SRTM3/North_America/N44W072.hgt.zip"
BOX = ["44.2", "-71.5", "44.4", "-71.2"]  # S W N E inside N44W072


@pytest.fixture(scope="module")
def tiles() -> dict[str, bytes]:
    hgt = require_shared("dems/N44W072.hgt")
    return {COP: copernicus_cog(hgt, 44, -72), SRTM1: srtm1_zip(hgt, "N44W072"), SRTM3: srtm3_zip(hgt, "N44W072")}


@pytest.fixture
def server(tiles):
    with TileServer(tiles) as s:
        yield s


def run(*args: str, env: dict | None = None):
    base = {"MISSION_PLANNER_OFFLINE": None, "MISSION_PLANNER_CACHE": None,
            "MISSION_PLANNER_MIRROR_COPERNICUS": None, "MISSION_PLANNER_MIRROR_SRTM1": None,
            "MISSION_PLANNER_MIRROR_SRTM3": None}
    return CliRunner().invoke(main, list(args), env={**base, **(env or {})})


def fetch(server, cache: Path, *extra: str, source: str = "copernicus", mirror: str | None = None):
    root = {"copernicus": "", "srtm1": "/SRTM1", "srtm3": "/SRTM3"}[source]
    return run("dem", "fetch", "--bbox", *BOX, "--source", source, "--cache", str(cache),
               "--mirror", mirror or server.url + root, "--json", *extra)


def _files(folder: Path) -> list[str]:
    """The files of a cache folder, without the locks and the tiles' records."""
    return sorted(p.name for p in folder.rglob("*") if p.is_file() and not p.name.endswith((".lock", ".json")))


# --- naming -----------------------------------------------------------------------------------------
def test_tile_names_follow_the_sources():
    assert Tile(44, -72).hgt_name == "N44W072" and Tile(-1, 5).hgt_name == "S01E005"
    assert Tile(-1, -1).copernicus_stem == "Copernicus_DSM_COG_10_S01_00_W001_00_DEM"
    # A box ending on a whole degree does not need the tile beyond it; one starting inside a tile does.
    assert tiles_for_bbox(44.0, -72.0, 45.0, -71.0) == [Tile(44, -72)]
    assert tiles_for_bbox(-0.5, -0.5, 0.5, 0.5) == [Tile(-1, -1), Tile(-1, 0), Tile(0, -1), Tile(0, 0)]
    assert [copernicus_width(a) for a in (44, 55, 65, 75, 82, 87, -56)] == [3600, 2400, 1800, 1200, 720, 360, 2400]
    assert TileCache("srtm3", mirror="http://m").urls(Tile(44, -72))[0] == "http://m/North_America/N44W072.hgt.zip"


# --- fetch and cache ---------------------------------------------------------------------------------
def test_fetch_then_cache_hit_without_network(server, tiles, tmp_path):
    r = fetch(server, tmp_path)
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    assert [t["state"] for t in out["tiles"]] == ["fetched"] and out["bytes_downloaded"] == len(tiles[COP])
    cached = tmp_path / "copernicus" / COP_NAME
    assert hashlib.md5(cached.read_bytes()).hexdigest() == hashlib.md5(tiles[COP]).hexdigest()
    assert _files(tmp_path) == [COP_NAME]  # nothing else: no .part, no staging
    # The second fetch reads the cache only: a mirror nobody listens on proves there is no network access.
    r2 = fetch(server, tmp_path, mirror="http://127.0.0.1:9")
    assert r2.exit_code == 0, r2.output
    assert [t["state"] for t in json.loads(r2.stdout)["tiles"]] == ["cached"] and server.gets() == 1


def test_cut_connection_resumes_with_a_range_request(server, tiles, tmp_path):
    server.faults.cut_once.add(COP)
    r = fetch(server, tmp_path)
    assert r.exit_code == 0, r.output
    ranges = [rng for p, rng in server.requests if p == COP]
    assert ranges[0] is None and ranges[1] == f"bytes={len(tiles[COP]) // 2}-"  # resumed, not restarted
    assert (tmp_path / "copernicus" / COP_NAME).read_bytes() == tiles[COP]


def test_partial_download_of_an_earlier_run_is_resumed(server, tiles, tmp_path):
    folder = tmp_path / "copernicus"
    folder.mkdir()
    (folder / f".{COP_NAME}.part").write_bytes(tiles[COP][:1_000_000])  # what a killed run leaves
    r = fetch(server, tmp_path)
    assert r.exit_code == 0, r.output
    assert server.requests == [(COP, "bytes=1000000-")]
    assert (folder / COP_NAME).read_bytes() == tiles[COP] and _files(tmp_path) == [COP_NAME]


def test_corrupt_download_is_refused_and_fetched_again(server, tiles, tmp_path):
    server.faults.corrupt_once.add(COP)
    r = fetch(server, tmp_path)
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    assert server.gets(COP_NAME) == 2 and any("refused" in n and "MD5" in n for n in out["notes"])
    assert (tmp_path / "copernicus" / COP_NAME).read_bytes() == tiles[COP]


@pytest.mark.parametrize("source,path", [("copernicus", COP), ("srtm1", SRTM1)])
def test_always_corrupt_tile_leaves_nothing_in_the_cache(server, tmp_path, source, path):
    server.faults.corrupt_always.add(path)
    r = fetch(server, tmp_path, source=source)
    assert r.exit_code == 2 and r.stderr.startswith("error: ") and "corrupt" in r.stderr, r.output
    assert "Traceback" not in r.output and _files(tmp_path) == []


def test_corrupt_file_in_the_cache_is_replaced(server, tiles, tmp_path):
    assert fetch(server, tmp_path).exit_code == 0
    cached = tmp_path / "copernicus" / COP_NAME
    cached.write_bytes(cached.read_bytes()[:5000])  # damaged on disk
    r = fetch(server, tmp_path)
    assert r.exit_code == 0 and json.loads(r.stdout)["tiles"][0]["state"] == "fetched"
    assert cached.read_bytes() == tiles[COP]


def test_missing_tile_is_sea_level_and_the_mosaic_reads_zero_there(server, tmp_path):
    r = run("dem", "fetch", "--bbox", "44.8", "-71.5", "45.2", "-71.2", "--cache", str(tmp_path),
            "--mirror", server.url, "--json")
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    assert [(t["tile"], t["state"]) for t in out["tiles"]] == [("N44W072", "fetched"), ("N45W072", "sea level")]
    assert any("N45W072" in n and "sea level" in n for n in out["notes"])
    r2 = run("dem", "mosaic", "--bbox", "44.8", "-71.5", "45.2", "-71.2", "--cache", str(tmp_path),
             "--offline", "-o", str(tmp_path / "m.tif"))
    assert r2.exit_code == 0, r2.output
    with rasterio.open(tmp_path / "m.tif") as ds:
        z = ds.read(1)
        row_sea, _ = ds.index(-71.3, 45.1)
        row_land, _ = ds.index(-71.3, 44.9)
        assert np.all(z[row_sea] == 0) and np.all(z[row_land] > 100)
        assert ds.tags()["MISSION_PLANNER_VERTICAL_DATUM"] == "egm2008"


def test_no_tile_at_all_is_an_error_not_an_ocean(server, tmp_path):
    r = run("dem", "fetch", "--bbox", "10.2", "10.2", "10.4", "10.4", "--cache", str(tmp_path),
            "--mirror", server.url)
    assert r.exit_code == 2 and "none of the 1 copernicus tile(s) exists" in r.stderr, r.output
    assert _files(tmp_path) == []


def test_offline_names_the_missing_tiles(server, tmp_path):
    for args, env in ((["--offline"], {}), ([], {"MISSION_PLANNER_OFFLINE": "1"})):
        r = run("dem", "fetch", "--bbox", *BOX, "--cache", str(tmp_path), "--mirror", server.url, *args, env=env)
        assert r.exit_code == 2 and "offline" in r.stderr and "N44W072" in r.stderr, r.output
    assert server.requests == []


@pytest.mark.parametrize("source", ["srtm1", "srtm3"])
def test_srtm_layouts(server, tmp_path, source):
    r = fetch(server, tmp_path, source=source)
    assert r.exit_code == 0, r.output
    hgt = tmp_path / source / "N44W072.hgt"
    with rasterio.open(hgt) as ds:
        assert ds.driver == "SRTMHGT" and ds.width == (3601 if source == "srtm1" else 1201)
    info = run("dem", "info", str(hgt), "--json")
    assert json.loads(info.stdout)["vertical_datum"] == "egm96"
    if source == "srtm3":  # the real tile, byte for byte
        assert hgt.read_bytes() == require_shared("dems/N44W072.hgt").read_bytes()


def test_fetch_around_a_point_and_for_a_scenario(server, tmp_path):
    r = run("dem", "fetch", "--around", "44.3", "-71.3", "--radius", "5", "--cache", str(tmp_path),
            "--mirror", server.url, "--json")
    assert r.exit_code == 0 and len(json.loads(r.stdout)["tiles"]) == 1
    example = Path(__file__).parents[1] / "examples" / "white_mountains_auto.toml"
    r = run("dem", "fetch", "--scenario", str(example), "--cache", str(tmp_path), "--offline", "--json")
    assert r.exit_code == 0 and json.loads(r.stdout)["tiles"][0]["state"] == "cached", r.output
    bad = run("dem", "fetch", "--bbox", *BOX, "--around", "44", "-71", "--cache", str(tmp_path))
    assert bad.exit_code == 2 and "exactly one of" in bad.output


# --- a scenario with copernicus:auto, planned end to end ---------------------------------------------
def test_scenario_with_copernicus_auto_plans_end_to_end(server, tmp_path):
    example = Path(__file__).parents[1] / "examples" / "white_mountains_auto.toml"
    env = {"MISSION_PLANNER_CACHE": str(tmp_path / "cache"), "MISSION_PLANNER_MIRROR_COPERNICUS": server.url}
    r = run("plan", str(example), "-o", str(tmp_path / "wm.plan"), "--report", str(tmp_path / "r.json"),
            "--iterations", "25", env=env)
    assert r.exit_code == 0, r.output
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["terrain"]["altitude_datum"] == "egm2008" and "EGM2008" in report["terrain"]["altitude_datum_note"]
    assert any("fetched copernicus tile N44W072" in n for n in report["terrain"]["notes"])
    assert (tmp_path / "wm.plan").exists() and server.gets(COP_NAME) == 1
    # Offline, from the cache: the same route, no request.
    r2 = run("--offline", "plan", str(example), "-o", str(tmp_path / "wm2.plan"), "--iterations", "25", env=env)
    assert r2.exit_code == 0, r2.output
    assert server.gets(COP_NAME) == 1
    assert json.loads((tmp_path / "wm.plan").read_text())["mission"] == json.loads(
        (tmp_path / "wm2.plan").read_text())["mission"]
    # Offline with an empty cache: refused, naming the tile.
    r3 = run("--offline", "plan", str(example), "-o", str(tmp_path / "wm3.plan"),
             env={**env, "MISSION_PLANNER_CACHE": str(tmp_path / "empty")})
    assert r3.exit_code == 2 and "N44W072" in r3.stderr and not (tmp_path / "wm3.plan").exists()


# --- mosaic / clip -------------------------------------------------------------------------------------
def test_mosaic_is_a_cog_of_the_area(server, tmp_path):
    out = tmp_path / "area.tif"
    r = run("dem", "mosaic", "--bbox", *BOX, "--cache", str(tmp_path / "c"), "--mirror", server.url, "-o", str(out))
    assert r.exit_code == 0, r.output
    with rasterio.open(out) as ds:
        assert ds.tags(ns="IMAGE_STRUCTURE").get("LAYOUT") == "COG"
        left, bottom, right, top = ds.bounds
        assert abs(left + 71.5) < 1e-3 and abs(right + 71.2) < 1e-3 and abs(bottom - 44.2) < 1e-3
        assert abs(top - 44.4) < 1e-3
    # Its heights are the tile's: the same elevation at a point through both.
    pt = ["44.2706", "-71.3033"]
    a = run("elevation", "--dem", str(out), *pt)
    b = run("elevation", "--dem", str(tmp_path / "c" / "copernicus" / COP_NAME), *pt)
    assert a.exit_code == 0 and a.stdout == b.stdout


def test_clip_a_projected_dem(tmp_path):
    src = require_shared("dems/bigtujunga_srtm30m_utm11_topotoolbox.tif")
    info = json.loads(run("dem", "info", str(src), "--json").stdout)
    b = info["bounds_lonlat"]
    mid_lat, mid_lon = (b["south"] + b["north"]) / 2, (b["west"] + b["east"]) / 2
    box = [mid_lat - 0.02, mid_lon - 0.02, mid_lat + 0.02, mid_lon + 0.02]
    out = tmp_path / "clip.tif"
    r = run("dem", "clip", str(src), "--bbox", *map(str, box), "-o", str(out))
    assert r.exit_code == 0, r.output
    with rasterio.open(out) as ds, rasterio.open(src) as orig:
        assert ds.crs == orig.crs and ds.width < orig.width and ds.height < orig.height
    pt = [str(mid_lat), str(mid_lon)]
    assert run("elevation", "--dem", str(out), *pt).stdout == run("elevation", "--dem", str(src), *pt).stdout
    outside = run("dem", "clip", str(src), "--bbox", "10", "10", "10.1", "10.1", "-o", str(tmp_path / "x.tif"))
    assert outside.exit_code == 2 and not (tmp_path / "x.tif").exists()


# --- vertical datum -------------------------------------------------------------------------------------
def test_datum_conversion_without_the_grid_names_it():
    hgt = require_shared("dems/N44W072.hgt")
    r = run("elevation", "--dem", str(hgt), "--datum", "egm2008", "44.27", "-71.30",
            env={"MISSION_PLANNER_PROJ_GRIDS": None})
    if r.exit_code == 0:
        pytest.skip("this machine has PROJ's EGM96/EGM2008 grids installed")
    assert r.exit_code == 2 and "us_nga_egm96_15.tif" in r.stderr and "projsync" in r.stderr, r.output


def _write_geoid(path: Path, undulation: float) -> None:
    """A PROJ geoid grid (GeoTIFF, TYPE=VERTICAL_OFFSET_GEOGRAPHIC_TO_VERTICAL) of constant undulation,
    named like PROJ-data's, so that PROJ's own pipeline is exercised with a known answer."""
    from rasterio.transform import from_origin

    with rasterio.open(path, "w", driver="GTiff", width=361, height=181, count=1, dtype="float32",
                       crs="EPSG:4979", transform=from_origin(-180.5, 90.5, 1, 1)) as ds:
        ds.write(np.full((181, 361), undulation, dtype=np.float32), 1)
        ds.update_tags(TYPE="VERTICAL_OFFSET_GEOGRAPHIC_TO_VERTICAL")
        ds.set_band_description(1, "geoid_undulation")


def test_datum_conversion_through_proj_grids(tmp_path):
    hgt = require_shared("dems/N44W072.hgt")
    _write_geoid(tmp_path / "us_nga_egm96_15.tif", -30.0)  # N(EGM96) = -30 m
    _write_geoid(tmp_path / "us_nga_egm08_25.tif", -29.0)  # N(EGM2008) = -29 m
    env = {**os.environ, "MISSION_PLANNER_PROJ_GRIDS": str(tmp_path)}
    got = {}
    for datum in ("egm96", "egm2008", "wgs84"):  # a fresh process: pyproj's search path is per process
        out = subprocess.run([sys.executable, "-m", "mission_planner", "elevation", "--dem", str(hgt), "--datum",
                              datum, "--json", "44.27", "-71.30"], capture_output=True, text=True, env=env, check=True)
        got[datum] = json.loads(out.stdout)["points"][0]["elevation_m"]
    # h_ellipsoid = H_96 + N_96 = H_08 + N_08
    assert got["wgs84"] == pytest.approx(got["egm96"] - 30.0, abs=1e-6)
    assert got["egm2008"] == pytest.approx(got["egm96"] - 1.0, abs=1e-6)


def test_scenario_vertical_datum_without_grid_is_a_scenario_error(tmp_path):
    hgt = require_shared("dems/N44W072.hgt")
    scenario = tmp_path / "s.toml"
    scenario.write_text(f'[terrain]\ndem = "{hgt}"\nvertical_datum = "wgs84"\n'
                        "[start]\nlat = 44.395\nlon = -71.19\nalt_agl_m = 80\n"
                        "[goal]\nlat = 44.26\nlon = -71.36\nalt_agl_m = 80\n")
    r = run("plan", str(scenario), "-o", str(tmp_path / "p.plan"), env={"MISSION_PLANNER_PROJ_GRIDS": None})
    if r.exit_code == 0:
        pytest.skip("this machine has PROJ's EGM96 grid installed")
    assert r.exit_code == 2 and "[terrain] vertical_datum = 'wgs84'" in r.stderr and "us_nga_egm96_15.tif" in r.stderr
    assert not (tmp_path / "p.plan").exists()


def test_progress_bar_on_a_terminal(server, tmp_path):
    import pty

    leader, follower = pty.openpty()
    try:
        proc = subprocess.run([sys.executable, "-m", "mission_planner", "dem", "fetch", "--bbox", *BOX,
                               "--cache", str(tmp_path), "--mirror", server.url],
                              stdout=subprocess.PIPE, stderr=follower, timeout=120, check=False)
        os.close(follower)
        follower = -1
        seen = b""
        while True:
            try:
                chunk = os.read(leader, 65536)
            except OSError:  # EIO: the terminal's other side is closed and drained
                break
            if not chunk:
                break
            seen += chunk
    finally:
        if follower >= 0:
            os.close(follower)
        os.close(leader)
    assert proc.returncode == 0
    text = seen.decode("utf-8", "replace")
    import re

    assert COP_NAME in text and "[" + "#" * 30 + "]" in text and re.search(r"/ \d+\.\d MB", text)
    # Not a terminal (a pipe, a log file): no bar.
    again = subprocess.run([sys.executable, "-m", "mission_planner", "dem", "fetch", "--bbox", *BOX, "--cache",
                            str(tmp_path / "b"), "--mirror", server.url], capture_output=True, text=True, check=True)
    assert "#" not in again.stderr


@pytest.mark.parametrize("source,path", [("copernicus", COP), ("srtm1", SRTM1)])
def test_truncated_tile_without_a_checksum_is_refused_by_its_contents(server, tmp_path, source, path):
    # No ETag and a Content-Length that matches the short body: only reading the tile can tell.
    server.faults.etag = False
    server.faults.truncate_always.add(path)
    r = fetch(server, tmp_path, source=source)
    assert r.exit_code == 2 and "corrupt" in r.stderr and "Traceback" not in r.output, r.output
    assert _files(tmp_path) == []


def test_two_fetches_at_once_download_the_tile_once(server, tmp_path):
    import threading

    results = []

    def one():
        results.append(TileCache("copernicus", cache=tmp_path, mirror=server.url).ensure([Tile(44, -72)]))

    threads = [threading.Thread(target=one) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(results) == 3 and server.gets(COP_NAME) == 1
    assert sorted(r.states[0][1] for r in results) == ["cached", "cached", "fetched"]
