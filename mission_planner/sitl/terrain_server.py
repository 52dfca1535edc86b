"""Answer ArduPilot's TERRAIN_REQUEST with TERRAIN_DATA from the scenario's DEM (as MAVProxy's terrain module
does from SRTM), and tell when the vehicle holds the terrain a mission needs.

The terrain protocol (mavlink.io "Terrain Protocol"; ArduPilot's AP_Terrain):

- TERRAIN_REQUEST(lat, lon, grid_spacing, mask): the vehicle wants grid blocks of one grid whose south-west
  corner is (lat, lon) degE7. A grid is 8 × 7 blocks of 4 × 4 posts `grid_spacing` metres apart; bit
  `b` of the 56-bit mask is the block `b // 8` blocks north and `b % 8` blocks east of the corner.
- TERRAIN_DATA(lat, lon, grid_spacing, gridbit, data[16]): the answer for one block, lat/lon/spacing
  exactly as requested; data[4·i + j] is the height AMSL (int16 m) of the post i posts north and j
  posts east of the block's corner. ArduPilot places posts with its flat-earth `Location::offset`,
  reproduced here.
- TERRAIN_REPORT(lat, lon, spacing, terrain_height, current_height, pending, loaded): streamed by the
  vehicle, and sent for a TERRAIN_CHECK(lat, lon). `spacing` 0 means no terrain at that place;
  `pending` counts blocks still waiting to be received (or read from its disk).

The vehicle re-sends a request at most every 2 s with the blocks still missing; a block sent within
`resend_s` is not sent again. Posts the DEM cannot answer (outside it, nodata) take the height of the
nearest place inside the DEM, so that the vehicle never waits for data that will not come.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

GRID_MUL_X = 7  # blocks north in a grid
GRID_MUL_Y = 8  # blocks east in a grid
BLOCK = 4  # posts per block side
MASK_ALL = (1 << (GRID_MUL_X * GRID_MUL_Y)) - 1
LOCATION_SCALING_FACTOR = 0.011131884502145034  # m per 1e-7 degree of latitude (ArduPilot)


def _longitude_scale(lat_e7: float) -> float:
    return max(math.cos(math.radians(lat_e7 * 1.0e-7)), 0.01)


def offset_e7(lat_e7: float, lon_e7: float, north_m: float, east_m: float) -> tuple[float, float]:
    """ArduPilot's Location::offset: (lat, lon) degE7 moved north/east by metres on a flat earth."""
    dlat = north_m / LOCATION_SCALING_FACTOR
    dlon = east_m / LOCATION_SCALING_FACTOR / _longitude_scale(lat_e7 + dlat / 2)
    return lat_e7 + dlat, lon_e7 + dlon


def block_posts(lat_e7: int, lon_e7: int, spacing_m: int, gridbit: int) -> tuple[np.ndarray, np.ndarray]:
    """Latitudes and longitudes (degrees, (16,), in TERRAIN_DATA order) of the posts of one block."""
    bn, be = divmod(int(gridbit), GRID_MUL_Y)
    lats, lons = [], []
    for i in range(BLOCK):
        for j in range(BLOCK):
            la, lo = offset_e7(lat_e7, lon_e7, (bn * BLOCK + i) * spacing_m, (be * BLOCK + j) * spacing_m)
            lats.append(la * 1.0e-7)
            lons.append(lo * 1.0e-7)
    return np.array(lats), np.array(lons)


@dataclass
class TerrainStatus:
    """What the server did and what the vehicle last said about its terrain."""

    requests: int = 0
    blocks_sent: int = 0
    posts_filled: int = 0  # posts outside the DEM or on nodata, answered with the nearest DEM height
    pending: int | None = None
    loaded: int | None = None
    last_report: float = 0.0
    checks: dict[tuple[int, int], int] = field(default_factory=dict)  # TERRAIN_CHECK place → reported spacing


class TerrainServer:
    """Serves a `Terrain` (the scenario's DEM in its frame) to an ArduPilot vehicle over a pymavlink link."""

    def __init__(self, terrain, resend_s: float = 3.0):
        self.terrain = terrain
        self.resend_s = resend_s
        self.status = TerrainStatus()
        self._sent: dict[tuple[int, int, int, int], float] = {}

    # --- pure part ------------------------------------------------------------------------------
    def heights(self, lat: np.ndarray, lon: np.ndarray) -> tuple[np.ndarray, int]:
        """DEM heights AMSL (m) at the posts, NaN-free: (heights, how many came from the nearest DEM place)."""
        z = np.asarray(self.terrain.elevation_latlon(lat, lon, strict=False), dtype=float)
        bad = ~np.isfinite(z)
        if bad.any():
            x, y = self.terrain.frame.to_local(lat[bad], lon[bad])
            xmin, xmax, ymin, ymax = self.terrain.bounds
            z2 = np.asarray(self.terrain.elevation(np.clip(x, xmin, xmax), np.clip(y, ymin, ymax), strict=False),
                            dtype=float)
            if not np.all(np.isfinite(z2)):
                good = z[np.isfinite(z)]
                fill = float(np.median(good)) if good.size else float(np.nanmedian(self.terrain.dem.elevation))
                z2 = np.where(np.isfinite(z2), z2, fill)
            z[bad] = z2
        return z, int(bad.sum())

    def block(self, lat_e7: int, lon_e7: int, spacing_m: int, gridbit: int) -> list[int]:
        """The 16 int16 heights of one block, in TERRAIN_DATA order."""
        lat, lon = block_posts(lat_e7, lon_e7, spacing_m, gridbit)
        z, filled = self.heights(lat, lon)
        self.status.posts_filled += filled
        return [int(np.clip(round(float(h)), -32768, 32767)) for h in z]

    def answer(self, request, now: float | None = None) -> list[tuple[int, list[int]]]:
        """(gridbit, data) for every block of a TERRAIN_REQUEST not sent within `resend_s`."""
        now = time.monotonic() if now is None else now
        lat, lon, spacing, mask = int(request.lat), int(request.lon), int(request.grid_spacing), int(request.mask)
        self.status.requests += 1
        if spacing <= 0:
            return []
        out = []
        for bit in range(GRID_MUL_X * GRID_MUL_Y):
            if not mask & (1 << bit):
                continue
            key = (lat, lon, spacing, bit)
            if now - self._sent.get(key, -math.inf) < self.resend_s:
                continue
            self._sent[key] = now
            out.append((bit, self.block(lat, lon, spacing, bit)))
        return out

    # --- on a link --------------------------------------------------------------------------------
    def handle(self, msg, mav) -> int:
        """Handle one message from the vehicle (TERRAIN_REQUEST → TERRAIN_DATA sent on `mav`; TERRAIN_REPORT
        recorded); returns the number of blocks sent."""
        kind = msg.get_type()
        if kind == "TERRAIN_REQUEST":
            blocks = self.answer(msg)
            for bit, data in blocks:
                mav.terrain_data_send(int(msg.lat), int(msg.lon), int(msg.grid_spacing), bit, data)
            self.status.blocks_sent += len(blocks)
            return len(blocks)
        if kind == "TERRAIN_REPORT":
            self.status.pending, self.status.loaded = int(msg.pending), int(msg.loaded)
            self.status.last_report = time.monotonic()
            key = (int(msg.lat), int(msg.lon))
            if key in self.status.checks:
                # Once reported with data, a place stays known: AP_Terrain keeps TERRAIN_CACHE_SZ grids in
                # memory (12 by default) and reloads evicted ones from its terrain store, so a long
                # mission's places need not all be in the cache at once (seen in ArduPlane SITL: 11 of
                # 15 places at a time, the rest evicted by the checks of the others).
                self.status.checks[key] = max(self.status.checks[key], int(msg.spacing))
        return 0

    def check(self, mav, places) -> None:
        """Ask for a TERRAIN_REPORT at each (lat, lon) in degrees (TERRAIN_CHECK); answers land in status.checks."""
        for lat, lon in places:
            key = (int(round(lat * 1e7)), int(round(lon * 1e7)))
            self.status.checks.setdefault(key, 0)
            mav.terrain_check_send(*key)

    def ready(self) -> bool:
        """The vehicle reports nothing pending, some blocks loaded, and has reported terrain at every
        checked place (at some time: see the TERRAIN_REPORT handling)."""
        s = self.status
        return (s.pending == 0 and (s.loaded or 0) > 0 and all(v > 0 for v in s.checks.values()))

    def describe(self) -> str:
        """One line on the state of the terrain transfer."""
        s = self.status
        missing = sum(1 for v in s.checks.values() if v == 0)
        return (f"{s.requests} TERRAIN_REQUESTs, {s.blocks_sent} blocks sent, vehicle pending {s.pending} loaded "
                f"{s.loaded}, {len(s.checks) - missing}/{len(s.checks)} mission places with terrain"
                + (f", {s.posts_filled} posts outside the DEM filled from its edge" if s.posts_filled else ""))
