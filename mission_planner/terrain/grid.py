"""Terrain in the planning frame: `elevation(x, y)` bilinear, vectorised, exact to the DEM's own posts.

The DEM is brought into the frame once, when the `Terrain` is built: for a regular grid of frame
points (a few DEM cells apart) pyproj computes where each falls in the DEM's pixel grid. A query then
interpolates that smooth map (error far below a millimetre of ground position) and interpolates the
DEM bilinearly between its four surrounding posts. Resampling the *heights* onto a new grid instead
would interpolate twice and move peaks and ridges by metres on steep terrain.
"""

from __future__ import annotations

import math

import numpy as np

from mission_planner.errors import DemError
from mission_planner.jit import njit
from mission_planner.raster import ground_at, locate  # noqa: F401 - re-exported
from mission_planner.terrain.dem import Dem
from mission_planner.terrain.frame import LocalFrame


class Terrain:
    """A DEM seen from a `LocalFrame`. Heights are AMSL metres; x, y are frame metres."""

    def __init__(self, dem: Dem, frame: LocalFrame | None = None, map_step_m: float | None = None):
        self.dem = dem
        rows, cols = dem.shape
        if frame is None:
            west, south, east, north = dem.lonlat_bounds()
            frame = LocalFrame((south + north) / 2, (west + east) / 2)
        self.frame = frame
        self.resolution_m = dem.resolution_m()
        self._z = np.ascontiguousarray(dem.elevation, dtype=np.float64)
        to_native = frame.transformer_to(dem.crs)
        inv = ~dem.transform

        # Footprint of the DEM's posts (pixel centres) in the frame, traced along its four edges.
        ci = np.linspace(0.0, cols - 1.0, min(cols, 400))
        ri = np.linspace(0.0, rows - 1.0, min(rows, 400))
        edges = {
            "top": (ci, np.zeros_like(ci)), "bottom": (ci, np.full_like(ci, rows - 1.0)),
            "left": (np.zeros_like(ri), ri), "right": (np.full_like(ri, cols - 1.0), ri),
        }
        from_native = frame.transformer_to(dem.crs)
        exy = {}
        for name, (c, r) in edges.items():
            nx, ny = dem.transform @ (c + 0.5, r + 0.5)
            fx, fy = from_native.transform(nx, ny, direction="INVERSE")
            exy[name] = (np.asarray(fx), np.asarray(fy))
        allx = np.concatenate([v[0] for v in exy.values()])
        ally = np.concatenate([v[1] for v in exy.values()])
        # The inscribed rectangle: every point in it lies inside the DEM.
        xs = sorted([exy["left"][0].max(), exy["right"][0].min()])
        ys = sorted([exy["bottom"][1].max(), exy["top"][1].min()])
        self.bounds = (float(xs[0]), float(xs[1]), float(ys[0]), float(ys[1]))

        # The frame → pixel-index map on a regular grid over the footprint's bounding box.
        step = map_step_m or min(250.0, 4.0 * self.resolution_m)
        self._mx0, self._my0 = float(allx.min()) - step, float(ally.min()) - step
        self._mstep = float(step)
        nx_map = int(math.ceil((allx.max() + step - self._mx0) / step)) + 1
        ny_map = int(math.ceil((ally.max() + step - self._my0) / step)) + 1
        gx = self._mx0 + step * np.arange(nx_map)
        gy = self._my0 + step * np.arange(ny_map)
        self._cmap = np.empty((ny_map, nx_map))  # [j, i] = (y index, x index)
        self._rmap = np.empty((ny_map, nx_map))
        # In blocks of rows: the transform's temporaries stay small on a large DEM (7201² posts: ~5 M map
        # points, ~250 MB of temporaries at once).
        block = max(1, 262144 // nx_map)
        for j0 in range(0, ny_map, block):
            GX, GY = np.meshgrid(gx, gy[j0:j0 + block])
            NX, NY = to_native.transform(GX.ravel(), GY.ravel())
            pc, pr = inv @ (np.asarray(NX), np.asarray(NY))
            # Pixel-centre index: integer values are posts.
            self._cmap[j0:j0 + block] = (np.asarray(pc) - 0.5).reshape(GX.shape)
            self._rmap[j0:j0 + block] = (np.asarray(pr) - 0.5).reshape(GX.shape)
        self._map_shape = self._cmap.shape

    # --- construction -----------------------------------------------------------------------------
    @classmethod
    def from_dem(cls, dem: Dem, frame: LocalFrame | None = None, map_step_m: float | None = None) -> Terrain:
        """The terrain of `dem` in `frame` (default: a frame centred on the DEM)."""
        return cls(dem, frame, map_step_m)

    @property
    def source(self) -> str:
        return self.dem.source

    # --- queries ----------------------------------------------------------------------------------
    def elevation(self, x, y, strict: bool = True) -> np.ndarray:
        """Ground AMSL (m) at frame points; `strict` raises `DemError` outside the DEM or on nodata,
        otherwise such points come back as NaN."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        shape = np.broadcast_shapes(x.shape, y.shape)
        xf = np.broadcast_to(x, shape).ravel()
        yf = np.broadcast_to(y, shape).ravel()
        out = self._sample(np.ascontiguousarray(xf), np.ascontiguousarray(yf))
        if strict:
            bad = ~np.isfinite(out)
            if bad.any():
                self._raise_for(xf[bad][0], yf[bad][0])
        return out.reshape(shape)

    def elevation_latlon(self, lat, lon, strict: bool = True) -> np.ndarray:
        """Ground AMSL (m) at geographic points."""
        x, y = self.frame.to_local(lat, lon)
        return self.elevation(x, y, strict=strict)

    def contains(self, x, y) -> np.ndarray:
        """True where a frame point lies inside the DEM's posts (nodata or not)."""
        c, r = self._native_index(np.atleast_1d(np.asarray(x, float)), np.atleast_1d(np.asarray(y, float)))
        rows, cols = self._z.shape
        return (c >= 0) & (c <= cols - 1) & (r >= 0) & (r <= rows - 1)

    def pixel(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """Fractional (column, row) of frame points among the DEM's posts (integers are posts)."""
        return self._native_index(np.atleast_1d(np.asarray(x, float)), np.atleast_1d(np.asarray(y, float)))

    def profile(self, a, b, step_m: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Terrain along the 3-D segment a→b at DEM resolution: (distance along the ground track m,
        points (n, 3) on the segment, ground AMSL (n,)). Raises outside the DEM or on nodata."""
        a = np.asarray(a, dtype=np.float64)
        b = np.asarray(b, dtype=np.float64)
        horiz = float(np.hypot(*(b[:2] - a[:2])))
        step = step_m or self.resolution_m
        n = max(2, int(math.ceil(horiz / step)) + 1)
        t = np.linspace(0.0, 1.0, n)
        pts = a + t[:, None] * (b - a)
        return t * horiz, pts, self.elevation(pts[:, 0], pts[:, 1])

    def grid(self, step_m: float | None = None, bounds=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A regular frame grid over `bounds` (default: the inscribed rectangle) for maps and plots:
        x (nx,), y (ny,), ground [ny, nx] with NaN for nodata."""
        x0, x1, y0, y1 = bounds or self.bounds
        step = step_m or max(self.resolution_m, max(x1 - x0, y1 - y0) / 600)
        gx = np.arange(x0, x1 + 1e-9, step)
        gy = np.arange(y0, y1 + 1e-9, step)
        X, Y = np.meshgrid(gx, gy)
        return gx, gy, self.elevation(X, Y, strict=False)

    # --- internals --------------------------------------------------------------------------------
    def _native_index(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ny_map, nx_map = self._map_shape
        u = (x - self._mx0) / self._mstep
        v = (y - self._my0) / self._mstep
        i = np.clip(np.floor(u), 0, nx_map - 2).astype(np.intp)
        j = np.clip(np.floor(v), 0, ny_map - 2).astype(np.intp)
        fu = u - i
        fv = v - j
        outside = (u < 0) | (u > nx_map - 1) | (v < 0) | (v > ny_map - 1)
        c = _bilerp(self._cmap, i, j, fu, fv)
        r = _bilerp(self._rmap, i, j, fu, fv)
        c[outside] = -1.0
        return c, r

    def _sample(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        out = np.empty(x.size, dtype=np.float64)
        sample_kernel(x, y, *self.kernel_args, out)
        return out

    def slope_change_percentile(self, q: float = 99.0) -> float:
        """The q-th percentile over the DEM's interior posts of the change of slope at the post, the larger
        of along its row and its column (|z[i+1] − 2 z[i] + z[i−1]| / resolution): how sharply the bilinear
        surface bends from one cell to the next. Cached per q."""
        cache = self.__dict__.setdefault("_slope_change", {})
        if q not in cache:
            z = np.asarray(self._z, dtype=np.float64)
            if min(z.shape) < 3:
                cache[q] = 0.0
                return 0.0
            r = float(self.resolution_m)
            dx = np.abs(z[1:-1, 2:] - 2 * z[1:-1, 1:-1] + z[1:-1, :-2]) / r
            dy = np.abs(z[2:, 1:-1] - 2 * z[1:-1, 1:-1] + z[:-2, 1:-1]) / r
            values = np.fmax(dx, dy).ravel()
            values = values[np.isfinite(values)]
            cache[q] = float(np.percentile(values, q)) if values.size else 0.0
        return cache[q]

    @property
    def kernel_args(self) -> tuple:
        """What compiled kernels pass to `ground_at` (map, its origin and step, the DEM posts)."""
        return (self._cmap, self._rmap, self._mx0, self._my0, self._mstep, self._z)

    def _raise_for(self, x: float, y: float) -> None:
        lat, lon = self.frame.to_geodetic(x, y)
        where = f"lat {float(lat):.6f}, lon {float(lon):.6f}"
        if not bool(self.contains(x, y)[0]):
            raise DemError(f"{where} (frame x {x:.0f} m, y {y:.0f} m) is outside the DEM {self.source}")
        raise DemError(f"the DEM {self.source} has no data (a void) at {where}; "
                       "use a nodata fill (nearest or interpolate) to plan over it")


def _bilerp(grid: np.ndarray, i: np.ndarray, j: np.ndarray, fu: np.ndarray, fv: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of grid[j, i] at fractional offsets (fu along i, fv along j)."""
    flat = grid.ravel()
    w = grid.shape[1]
    k = j * w + i
    z00 = flat[k]
    z01 = flat[k + 1]
    z10 = flat[k + w]
    z11 = flat[k + w + 1]
    top = z00 + fu * (z01 - z00)
    bot = z10 + fu * (z11 - z10)
    return top + fv * (bot - top)


@njit(cache=True, nogil=True)
def sample_kernel(x, y, cmap, rmap, mx0, my0, mstep, z, out):  # pragma: no cover - compiled
    """`ground_at` over arrays of frame points."""
    for k in range(x.size):
        out[k] = ground_at(x[k], y[k], cmap, rmap, mx0, my0, mstep, z)
