"""The Earth as the package's flat-plane helpers see it: one radius, one small-offset rule.

Routes are planned in the DEM's local metric frame (`terrain.frame.LocalFrame`, through pyproj); these
helpers serve only what is laid out around a point over a few kilometres (loiter circles, landing
approaches, fence circles) and the log's local plane in `validate`. WGS 84's mean radius R1 =
(2a + b) / 3 = 6,371,008.8 m.
"""

from __future__ import annotations

import numpy as np

EARTH_RADIUS_M = 6371008.8


def east_north_m(a, b) -> tuple[float, float]:
    """East/north metres from a to b ((lat, lon, ...) rows), on the tangent plane at their mid-latitude."""
    lat_mid = np.radians(0.5 * (a[0] + b[0]))
    return (float(np.radians(b[1] - a[1]) * EARTH_RADIUS_M * np.cos(lat_mid)),
            float(np.radians(b[0] - a[0]) * EARTH_RADIUS_M))


def offset_latlon(lat, lon, east_m, north_m):
    """(lat, lon) moved by east/north metres on the local tangent plane (scalars or arrays)."""
    dlat = np.degrees(np.asarray(north_m, dtype=float) / EARTH_RADIUS_M)
    dlon = np.degrees(np.asarray(east_m, dtype=float) / (EARTH_RADIUS_M * np.cos(np.radians(lat))))
    return lat + dlat, lon + dlon
