"""Terrain for anywhere: public, key-free DEM tiles fetched into a local cache (`dem fetch`).

Sources (the URL patterns are in dems/README.md, one real tile name each):

- ``copernicus`` (default): Copernicus GLO-30 DSM, 1″ (~30 m), cloud-optimised GeoTIFFs in the AWS
  open-data bucket ``https://copernicus-dem-30m.s3.amazonaws.com/<stem>/<stem>.tif`` with
  ``<stem> = Copernicus_DSM_COG_10_N44_00_W072_00_DEM``. Heights above EGM2008. Ocean has no tile
  ("there one can assume height values equal to zero", the bucket's readme).
- ``srtm1`` / ``srtm3``: SRTM 1″ / 3″ ``.hgt`` tiles, zipped, from ArduPilot's terrain server — the
  one MAVProxy's terrain module (``MAVProxy/modules/lib/srtm.py``, ``SRTMDownloader``: server
  ``terrain.ardupilot.org``, ``SRTM3`` in continent folders, a flat ``SRTM1``) and Mission Planner
  use. Heights above EGM96.

A tile is downloaded into ``<cache>/<source>/.<name>.part`` (resumed with an HTTP Range request when a
connection is cut, within the run and across runs), checked — the size the server announced, the MD5
where the server publishes it (an S3 ETag of a single-part upload is the object's MD5), the tile's
layout (an ``.hgt`` of 1201² or 3601² samples; a GeoTIFF GDAL opens, in lon/lat, on its tile's
degree square) and every sample read — then renamed into place. Nothing half-downloaded or corrupt
is ever left under a tile's name. A tile in the cache is used without any network access.
A tile the source does not have (HTTP 404) is open sea: a sea-level tile is written to the cache in
its place and the fetch says so.
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import os
import re
import sys
import time
import zipfile
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

from mission_planner.errors import DemError

CACHE_ENV = "MISSION_PLANNER_CACHE"
OFFLINE_ENV = "MISSION_PLANNER_OFFLINE"
MIRROR_ENV = "MISSION_PLANNER_MIRROR_{}"  # e.g. MISSION_PLANNER_MIRROR_COPERNICUS
MAX_TILES = 64  # one request's limit: 8 × 8 degrees of 1″ tiles is already ~3 GB
USER_AGENT = "mission_planner dem fetch (https://github.com/; python urllib)"


@dataclass(frozen=True)
class Source:
    name: str
    title: str
    base_url: str
    datum: str  # terrain/datum.py name
    arcsec: int  # nominal sample spacing

    def mirror_env(self) -> str:
        return MIRROR_ENV.format(self.name.upper())


SOURCES = {
    "copernicus": Source("copernicus", "Copernicus GLO-30 DSM (1″, ~30 m), AWS open data",
                         "https://copernicus-dem-30m.s3.amazonaws.com", "egm2008", 1),
    "srtm1": Source("srtm1", "SRTM 1″ (~30 m) .hgt, ArduPilot terrain server",
                    "https://terrain.ardupilot.org/SRTM1", "egm96", 1),
    "srtm3": Source("srtm3", "SRTM 3″ (~90 m) .hgt, ArduPilot terrain server",
                    "https://terrain.ardupilot.org/SRTM3", "egm96", 3),
}
AUTO_RE = re.compile(r"^(copernicus|srtm1|srtm3):auto$")
# The continent folders of the SRTM3 layout (SRTM v2.1), in the order tried.
SRTM3_CONTINENTS = ("Eurasia", "North_America", "South_America", "Africa", "Australia", "Islands")


# --- tiles ----------------------------------------------------------------------------------------
@dataclass(frozen=True, order=True)
class Tile:
    """The 1° × 1° tile whose south-west corner is (lat, lon)."""

    lat: int
    lon: int

    @property
    def hgt_name(self) -> str:
        return f"{'N' if self.lat >= 0 else 'S'}{abs(self.lat):02d}{'E' if self.lon >= 0 else 'W'}{abs(self.lon):03d}"

    @property
    def copernicus_stem(self) -> str:
        return (f"Copernicus_DSM_COG_10_{'N' if self.lat >= 0 else 'S'}{abs(self.lat):02d}_00_"
                f"{'E' if self.lon >= 0 else 'W'}{abs(self.lon):03d}_00_DEM")


def check_bbox(south: float, west: float, north: float, east: float) -> None:
    """A DemError unless (south, west, north, east) is a box of finite degrees with south < north and
    west < east (the antimeridian is not crossed)."""
    for name, v, lo, hi in (("south", south, -90, 90), ("north", north, -90, 90),
                            ("west", west, -180, 180), ("east", east, -180, 180)):
        if not (math.isfinite(v) and lo <= v <= hi):
            raise DemError(f"area: {name} = {v!r} is not a finite number in [{lo}, {hi}]")
    if not (south < north and west < east):
        raise DemError(f"area: need south < north and west < east (got S {south:g} W {west:g} N {north:g} "
                       f"E {east:g}); an area across the antimeridian is not supported")


def tiles_for_bbox(south: float, west: float, north: float, east: float) -> list[Tile]:
    """The tiles covering the box (see `check_bbox`), at most MAX_TILES."""
    check_bbox(south, west, north, east)
    lats = range(math.floor(south), min(math.ceil(north), 90))
    lons = range(math.floor(west), min(math.ceil(east), 180))
    tiles = [Tile(a, o) for a in lats for o in lons]
    if len(tiles) > MAX_TILES:
        raise DemError(f"area S {south:g} W {west:g} N {north:g} E {east:g} needs {len(tiles)} tiles, more than "
                       f"{MAX_TILES}; fetch a smaller area")
    return tiles


def bbox_around(lat: float, lon: float, radius_km: float) -> tuple[float, float, float, float]:
    """(south, west, north, east) of a circle of `radius_km` around a point."""
    if not (math.isfinite(radius_km) and radius_km > 0):
        raise DemError(f"--radius {radius_km!r}: must be a finite number > 0 km")
    dlat = radius_km / 110.574
    coslat = max(math.cos(math.radians(lat)), 1e-6)
    dlon = radius_km / (111.320 * coslat)
    return (max(lat - dlat, -90.0), max(lon - dlon, -180.0), min(lat + dlat, 90.0), min(lon + dlon, 180.0))


def copernicus_width(lat: int) -> int:
    """Columns of a Copernicus GLO-30 tile: 3600 up to 50° of latitude, fewer towards the poles
    (the product's documented grid spacing: 1″, 1.5″, 2″, 3″, 5″, 10″ of longitude)."""
    a = abs(lat + 0.5)
    for limit, width in ((50, 3600), (60, 2400), (70, 1800), (80, 1200), (85, 720)):
        if a < limit:
            return width
    return 360


# --- cache ----------------------------------------------------------------------------------------
def default_cache_dir() -> Path:
    """`$MISSION_PLANNER_CACHE`, else the platform's cache folder + mission_planner."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env).expanduser()
    if sys.platform == "win32":
        base = Path(os.environ.get("LOCALAPPDATA", Path.home() / "AppData" / "Local"))
        return base / "mission_planner" / "Cache"
    if sys.platform == "darwin":
        return Path.home() / "Library" / "Caches" / "mission_planner"
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "mission_planner"


def offline_from_env() -> bool:
    return os.environ.get(OFFLINE_ENV, "").strip().lower() in ("1", "true", "yes", "on")


@dataclass
class FetchReport:
    """What one fetch did: per tile (in order) its name, what happened to it (fetched, cached or sea
    level) and its file in the cache."""

    source: str
    cache: Path
    states: list[tuple[str, str, Path]] = field(default_factory=list)  # (tile, fetched|cached|sea level, path)
    bytes_downloaded: int = 0
    notes: list[str] = field(default_factory=list)

    @property
    def paths(self) -> list[Path]:
        return [p for _, _, p in self.states]

    def _named(self, state: str) -> list[str]:
        return [t for t, st, _ in self.states if st == state]

    @property
    def fetched(self) -> list[str]:
        return self._named("fetched")

    @property
    def cached(self) -> list[str]:
        return self._named("cached")

    @property
    def ocean(self) -> list[str]:
        return self._named("sea level")

    def to_dict(self) -> dict:
        return {"source": self.source, "cache": str(self.cache),
                "tiles": [{"tile": t, "state": st, "path": str(p)} for t, st, p in self.states],
                "fetched": self.fetched, "cached": self.cached, "ocean": self.ocean,
                "bytes_downloaded": self.bytes_downloaded, "notes": self.notes}


class _NotFound(Exception):
    pass


class TileCache:
    """Tiles of one source in `<cache>/<source>/`, fetched from `mirror` (or the source) on a miss."""

    def __init__(self, source: str = "copernicus", cache: str | os.PathLike | None = None,
                 mirror: str | None = None, offline: bool | None = None,
                 progress: Callable[[str, int, int | None], None] | None = None,
                 timeout_s: float = 30.0, retries: int = 5) -> None:
        if source not in SOURCES:
            raise DemError(f"unknown DEM source {source!r}: choose one of {', '.join(SOURCES)}")
        self.source = SOURCES[source]
        self.root = Path(cache).expanduser() if cache is not None else default_cache_dir()
        self.dir = self.root / self.source.name
        mirror = mirror or os.environ.get(self.source.mirror_env())
        self.base_url = (mirror or self.source.base_url).rstrip("/")
        if not re.match(r"^(https?|file)://", self.base_url):
            raise DemError(f"mirror {self.base_url!r}: must be an http://, https:// or file:// URL")
        self.offline = offline_from_env() if offline is None else offline
        self.progress = progress
        self.timeout_s = timeout_s
        self.retries = retries
        self._last_url: str | None = None

    # names ---------------------------------------------------------------------------------------
    def tile_path(self, tile: Tile) -> Path:
        if self.source.name == "copernicus":
            return self.dir / f"{tile.copernicus_stem}.tif"
        return self.dir / f"{tile.hgt_name}.hgt"

    def ocean_path(self, tile: Tile) -> Path:
        return self.dir / f"{tile.hgt_name}.sea-level.tif"

    def urls(self, tile: Tile) -> list[str]:
        """Where the tile may be, in the order tried."""
        if self.source.name == "copernicus":
            stem = tile.copernicus_stem
            return [f"{self.base_url}/{stem}/{stem}.tif"]
        if self.source.name == "srtm1":
            return [f"{self.base_url}/{tile.hgt_name}.hgt.zip"]
        return [f"{self.base_url}/{c}/{tile.hgt_name}.hgt.zip" for c in _continents(tile)]

    def cached(self, tile: Tile) -> Path | None:
        """The tile's file when the cache holds a sound one (a damaged one is removed).

        Each tile has a record beside it (`.<name>.json`: size and MD5 when it was checked): a tile of
        another size is damaged. A tile without one (copied in by hand) is checked in full once.
        """
        for path in (self.tile_path(tile), self.ocean_path(tile)):
            if not path.exists():
                continue
            record = _read_record(path)
            try:
                if record is None:
                    self._check_tile(path, tile, full=True)
                    with contextlib.suppress(OSError):  # a read-only cache is still a cache
                        _write_record(path, None)
                elif record.get("size") != path.stat().st_size:
                    raise DemError(f"{path.name}: {path.stat().st_size} bytes, {record.get('size')} when fetched")
                return path
            except DemError:
                path.unlink(missing_ok=True)
                _record_path(path).unlink(missing_ok=True)
        return None

    # the fetch -----------------------------------------------------------------------------------
    def ensure(self, tiles: Iterable[Tile]) -> FetchReport:
        """Every tile in the cache (fetched where missing); refuses offline when one is missing."""
        tiles = sorted(set(tiles))
        report = FetchReport(self.source.name, self.dir)
        have = {t: self.cached(t) for t in tiles}
        missing = [t for t in tiles if have[t] is None]
        if missing and self.offline:
            raise DemError(f"offline: {len(missing)} {self.source.name} tile(s) not in the cache {self.dir}: "
                           f"{', '.join(t.hgt_name for t in missing)}; run `mission-planner dem fetch --source "
                           f"{self.source.name} ...` with a network (or a --mirror) first")
        for tile in tiles:
            path, state = (have[tile], "cached") if have[tile] is not None else self._fetch(tile, report)
            report.states.append((tile.hgt_name, state, path))
        if tiles and len(report.ocean) == len(tiles):
            for t in tiles:
                self.ocean_path(t).unlink(missing_ok=True)
            raise DemError(f"none of the {len(tiles)} {self.source.name} tile(s) exists at {self.base_url} "
                           f"({', '.join(report.ocean)}): check the area and the mirror; open sea alone needs no DEM")
        return report

    def _fetch(self, tile: Tile, report: FetchReport) -> tuple[Path, str]:
        try:
            return self._fetch_locked(tile, report)
        except OSError as exc:  # the cache folder: missing parent, read-only, full disk
            raise DemError(f"tile cache {self.dir}: cannot write ({exc.strerror or exc}); choose another "
                           f"folder with --cache or ${CACHE_ENV}") from None

    def _fetch_locked(self, tile: Tile, report: FetchReport) -> tuple[Path, str]:
        """(the tile's file, "fetched" / "cached" / "sea level")."""
        self.dir.mkdir(parents=True, exist_ok=True)
        with _Lock(self.dir / f".{tile.hgt_name}.lock"):
            path = self.cached(tile)  # another process may have fetched it meanwhile
            if path is not None:
                return path, "cached"
            for url in self.urls(tile):
                try:
                    return self._download_checked(url, tile, report), "fetched"
                except _NotFound:
                    continue
            report.notes.append(f"{tile.hgt_name}: no {self.source.name} tile (HTTP 404 at {self.urls(tile)[-1]}): "
                                "open sea, taken as sea level (0 m)")
            return self._write_sea_level(tile), "sea level"

    def _download_checked(self, url: str, tile: Tile, report: FetchReport) -> Path:
        """Download, check and move into place; a corrupt download is fetched once more from scratch."""
        part = self.dir / f".{Path(url).name}.part"
        self._last_url = url
        last: DemError | None = None
        for attempt in range(2):
            md5 = self._download(url, part, report)
            try:
                if md5 is not None:
                    got = _md5(part)
                    if got != md5:
                        raise DemError(f"{url}: MD5 {got} differs from the server's {md5}")
                return self._install(part, tile)
            except DemError as exc:
                part.unlink(missing_ok=True)
                last = exc
                report.notes.append(f"{tile.hgt_name}: download {attempt + 1} refused ({exc}); "
                                    + ("fetching it again" if attempt == 0 else "giving up"))
        raise DemError(f"{url}: the downloaded tile is corrupt twice, nothing was cached ({last})")

    def _download(self, url: str, part: Path, report: FetchReport) -> str | None:
        """Fetch `url` into `part`, resuming what is there; returns the server's MD5 if it gives one."""
        import urllib.error
        import urllib.request

        failures = 0
        while True:
            have = part.stat().st_size if part.exists() else 0
            request = urllib.request.Request(url, headers={"User-Agent": USER_AGENT})
            if have:
                request.add_header("Range", f"bytes={have}-")
            try:
                with urllib.request.urlopen(request, timeout=self.timeout_s) as response:
                    status = getattr(response, "status", 200)
                    total = _total_size(response, status, have)
                    md5 = _etag_md5(response.headers.get("ETag"))
                    mode = "ab" if status == 206 else "wb"
                    if status != 206:
                        have = 0
                    with open(part, mode) as out:
                        got = have
                        while True:
                            chunk = response.read(1 << 20)
                            if not chunk:
                                break
                            out.write(chunk)
                            got += len(chunk)
                            report.bytes_downloaded += len(chunk)
                            if self.progress is not None:
                                self.progress(Path(url).name, got, total)
                    if total is not None and got < total:
                        raise ConnectionError(f"connection closed after {got} of {total} bytes")
                    if total is not None and got > total:
                        part.unlink(missing_ok=True)
                        raise DemError(f"{url}: received {got} bytes, more than the {total} announced")
                    return md5
            except urllib.error.HTTPError as exc:
                if exc.code == 404:
                    part.unlink(missing_ok=True)
                    raise _NotFound(url) from None
                if exc.code == 416 and have:  # asked beyond the end: the .part is stale; start over
                    part.unlink(missing_ok=True)
                    continue
                raise DemError(f"{url}: HTTP {exc.code} {exc.reason}") from None
            except DemError:
                raise
            except (OSError, ConnectionError, urllib.error.URLError) as exc:
                failures += 1
                reason = getattr(exc, "reason", exc)
                if failures > self.retries:
                    kept = part.stat().st_size if part.exists() else 0
                    resume = (f"; {kept} bytes kept in {part}, the next fetch resumes there" if kept else "")
                    raise DemError(f"{url}: download failed {failures} times ({reason}){resume}") from None
                report.notes.append(f"{Path(url).name}: {reason}; resuming ({failures}/{self.retries})")
                time.sleep(min(0.2 * 2 ** failures, 5.0))

    # checks ----------------------------------------------------------------------------------------
    def _install(self, part: Path, tile: Tile) -> Path:
        """Check the downloaded file and move the tile into place under its name."""
        final = self.tile_path(tile)
        if self.source.name == "copernicus":
            self._check_tile(part, tile, full=True)
            os.replace(part, final)
            _write_record(final, self._last_url)
            return final
        # SRTMHGT takes a tile's georeferencing from its file name: stage it under that name.
        staging = self.dir / f".staging.{os.getpid()}"
        staging.mkdir(exist_ok=True)
        staged = staging / f"{tile.hgt_name}.hgt"
        try:
            try:
                with zipfile.ZipFile(part) as zf:
                    members = [m for m in zf.infolist() if m.filename.lower().endswith(".hgt")]
                    if len(members) != 1:
                        raise DemError(f"{part.name}: the zip holds {len(members)} .hgt files, not 1")
                    if members[0].file_size > 2 * 3601 * 3601:
                        raise DemError(f"{part.name}: its .hgt is {members[0].file_size} bytes, larger than a tile")
                    with zf.open(members[0]) as src, open(staged, "wb") as dst:
                        while chunk := src.read(1 << 20):
                            dst.write(chunk)
            except (zipfile.BadZipFile, OSError, EOFError, ValueError) as exc:
                raise DemError(f"{part.name}: not a readable zip ({exc})") from None
            self._check_tile(staged, tile, full=True)
            os.replace(staged, final)
            _write_record(final, self._last_url)
        finally:
            staged.unlink(missing_ok=True)
            staging.rmdir()
            part.unlink(missing_ok=True)
        return final

    def _check_tile(self, path: Path, tile: Tile, full: bool) -> None:
        """A DemError unless `path` is a sound tile for `tile` (`full`: read every sample)."""
        import warnings

        import numpy as np
        import rasterio

        is_hgt = path.suffix == ".hgt"
        if is_hgt:
            size = path.stat().st_size
            if size not in (2 * 1201 * 1201, 2 * 3601 * 3601):
                raise DemError(f"{path.name}: {size} bytes is not an SRTM tile (1201² or 3601² samples)")
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                with rasterio.open(path) as ds:
                    if ds.count < 1 or ds.crs is None or not ds.crs.is_geographic:
                        raise DemError(f"{path.name}: not a lon/lat elevation raster")
                    b = ds.bounds
                    px = max(ds.res)
                    if (abs(b.left - tile.lon) > 1.5 * px or abs(b.bottom - tile.lat) > 1.5 * px
                            or abs(b.right - tile.lon - 1) > 1.5 * px or abs(b.top - tile.lat - 1) > 1.5 * px):
                        raise DemError(f"{path.name}: covers {b.left:.4f}..{b.right:.4f} E, "
                                       f"{b.bottom:.4f}..{b.top:.4f} N, not the tile {tile.hgt_name}")
                    if full:
                        z = ds.read(1, masked=True)
                        if not np.isfinite(np.ma.filled(z.astype(np.float64), np.nan)).any():
                            raise DemError(f"{path.name}: holds no finite elevation")
        except DemError:
            raise
        except Exception as exc:  # GDAL reports truncated or corrupt files in many ways
            raise DemError(f"{path.name}: GDAL cannot read it ({type(exc).__name__}: {exc})") from None

    def _write_sea_level(self, tile: Tile) -> Path:
        """A tile of zeros on the source's own grid, so that a mosaic with it just works."""
        import numpy as np
        import rasterio
        from affine import Affine

        if self.source.name == "copernicus":
            width, height = copernicus_width(tile.lat), 3600
            dx, dy = 1.0 / width, 1.0 / height
            transform = Affine(dx, 0, tile.lon - dx / 2, 0, -dy, tile.lat + 1 + dy / 2)
        else:  # SRTM: pixel-is-point samples on the tile's edges, one row/column shared with the neighbour
            n = 3601 if self.source.arcsec == 1 else 1201
            d = 1.0 / (n - 1)
            width = height = n
            transform = Affine(d, 0, tile.lon - d / 2, 0, -d, tile.lat + 1 + d / 2)
        final = self.ocean_path(tile)
        tmp = final.with_name(f".{final.name}.tmp")
        with rasterio.open(tmp, "w", driver="GTiff", width=width, height=height, count=1, dtype="int16",
                           crs="EPSG:4326", transform=transform, nodata=-32768, compress="deflate",
                           tiled=True) as ds:
            ds.write(np.zeros((height, width), dtype=np.int16), 1)
            from mission_planner.terrain.datum import TAG

            ds.update_tags(**{TAG: self.source.datum, "MISSION_PLANNER_SEA_LEVEL": "1"})
        os.replace(tmp, final)
        _write_record(final, None)
        return final


def _record_path(tile_path: Path) -> Path:
    return tile_path.with_name(f".{tile_path.name}.json")


def _read_record(tile_path: Path) -> dict | None:
    import json

    try:
        record = json.loads(_record_path(tile_path).read_text())
    except (OSError, ValueError):
        return None
    return record if isinstance(record, dict) else None


def _write_record(tile_path: Path, url: str | None) -> None:
    """What the cache knows of a checked tile: its size and MD5, where it came from, when."""
    import json

    record = {"size": tile_path.stat().st_size, "md5": _md5(tile_path), "url": url,
              "checked": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    tmp = _record_path(tile_path).with_suffix(".tmp")
    tmp.write_text(json.dumps(record) + "\n")
    os.replace(tmp, _record_path(tile_path))


def _continents(tile: Tile) -> list[str]:
    """SRTM3 continent folders, the likeliest for the tile first."""
    lat, lon = tile.lat, tile.lon
    if -170 <= lon < -30:
        first = ["North_America", "South_America"] if lat >= 15 else ["South_America", "North_America"]
    elif -30 <= lon < 60 and lat < 35:
        first = ["Africa", "Eurasia"]
    elif lon >= 110 and lat < -10:
        first = ["Australia"]
    else:
        first = ["Eurasia", "Africa"]
    return first + [c for c in SRTM3_CONTINENTS if c not in first]


def _total_size(response, status: int, have: int) -> int | None:
    if status == 206:
        m = re.match(r"bytes\s+(\d+)-(\d+)/(\d+|\*)", response.headers.get("Content-Range", ""))
        if not m or int(m.group(1)) != have:
            raise ConnectionError("the server's Content-Range does not continue the partial file")
        return int(m.group(3)) if m.group(3) != "*" else None
    length = response.headers.get("Content-Length")
    return int(length) if length and length.isdigit() else None


def _etag_md5(etag: str | None) -> str | None:
    """The MD5 an S3-style ETag carries (a single-part upload's ETag is the object's MD5)."""
    if not etag:
        return None
    tag = etag.strip().removeprefix("W/").strip('"').lower()
    return tag if re.fullmatch(r"[0-9a-f]{32}", tag) else None


def _md5(path: Path) -> str:
    h = hashlib.md5(usedforsecurity=False)
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            h.update(chunk)
    return h.hexdigest()


class _Lock:
    """An advisory lock (POSIX flock) so that two fetches of one tile do not write one .part."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.fd: int | None = None

    def __enter__(self):
        try:
            import fcntl
        except ImportError:  # Windows: no advisory lock; the atomic rename still keeps the cache sound
            return self
        self.fd = os.open(self.path, os.O_CREAT | os.O_RDWR, 0o644)
        fcntl.flock(self.fd, fcntl.LOCK_EX)
        return self

    def __exit__(self, *exc):
        if self.fd is not None:
            os.close(self.fd)  # closing releases the flock
        return False


# --- areas ----------------------------------------------------------------------------------------
def scenario_bbox(points: Iterable[tuple[float, float, float]], margin_km: float) -> tuple[float, float, float, float]:
    """(south, west, north, east) around (lat, lon, radius_m) points — start, goal, threats — plus a margin."""
    south = west = math.inf
    north = east = -math.inf
    for lat, lon, radius_m in points:
        s, w, n, e = bbox_around(lat, lon, max(radius_m / 1000.0, 0.0) + margin_km)
        south, west, north, east = min(south, s), min(west, w), max(north, n), max(east, e)
    return south, west, north, east


def fetch_area(source: str, bbox: tuple[float, float, float, float], **kwargs) -> FetchReport:
    """Every tile of `source` covering bbox = (south, west, north, east), from the cache or fetched."""
    return TileCache(source, **kwargs).ensure(tiles_for_bbox(*bbox))
