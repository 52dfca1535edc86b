"""The local metric planning frame: x east, y north, z up (metres), centred on the area (SPEC.md §1)."""

from __future__ import annotations

import numpy as np


class LocalFrame:
    """Azimuthal-equidistant frame on WGS 84 centred at (lat0, lon0); pyproj does the exact maths.

    Distances and bearings from the centre are true; a 100 km area keeps scale within 0.02 %.
    """

    def __init__(self, lat0: float, lon0: float):
        from pyproj import CRS, Transformer

        self.lat0 = float(lat0)
        self.lon0 = float(lon0)
        self.crs = CRS.from_proj4(f"+proj=aeqd +lat_0={self.lat0:.12f} +lon_0={self.lon0:.12f} "
                                  "+x_0=0 +y_0=0 +ellps=WGS84 +units=m +no_defs")
        self._fwd = Transformer.from_crs("EPSG:4326", self.crs, always_xy=True)
        self._inv = Transformer.from_crs(self.crs, "EPSG:4326", always_xy=True)

    def to_local(self, lat, lon) -> tuple[np.ndarray, np.ndarray]:
        """(lat, lon) degrees → (x, y) metres; arrays in, arrays out."""
        x, y = self._fwd.transform(np.asarray(lon, dtype=float), np.asarray(lat, dtype=float))
        return np.asarray(x), np.asarray(y)

    def to_geodetic(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """(x, y) metres → (lat, lon) degrees; arrays in, arrays out."""
        lon, lat = self._inv.transform(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        return np.asarray(lat), np.asarray(lon)

    def transformer_to(self, crs):
        """A pyproj Transformer from this frame to another CRS (x, y order)."""
        from pyproj import Transformer

        return Transformer.from_crs(self.crs, crs, always_xy=True)

    def __repr__(self) -> str:
        return f"LocalFrame(lat0={self.lat0:.6f}, lon0={self.lon0:.6f})"
