"""Compiled sampling of a DEM raster, below every other module that needs it (`terrain.grid`, `cost`,
`tracking`): where a frame point falls among the posts through `Terrain`'s frame→pixel map, and the
bilinear ground there. The arguments are `Terrain.kernel_args`."""

from __future__ import annotations

import numpy as np

from mission_planner.jit import njit


@njit(cache=True, nogil=True, inline="always")
def map_cell(x, y, mx0, my0, mstep, ny_map, nx_map):  # pragma: no cover - compiled
    """The cell (j, i) of the frame→pixel map under a frame point and the fractions (fv, fu) across
    it; j = −1 outside the map."""
    u = (x - mx0) / mstep
    v = (y - my0) / mstep
    if not (u >= 0.0 and u <= nx_map - 1 and v >= 0.0 and v <= ny_map - 1):
        return -1, 0, 0.0, 0.0
    i = min(int(u), nx_map - 2)
    j = min(int(v), ny_map - 2)
    return j, i, v - j, u - i


@njit(cache=True, nogil=True, inline="always")
def cell_pixel(j, i, fv, fu, cmap, rmap, rows, cols):  # pragma: no cover - compiled
    """(r0, c0, fr, fc) of the DEM cell under map cell (j, i) at fractions (fv, fu), as `locate`."""
    c = (cmap[j, i] * (1 - fu) + cmap[j, i + 1] * fu) * (1 - fv) + \
        (cmap[j + 1, i] * (1 - fu) + cmap[j + 1, i + 1] * fu) * fv
    r = (rmap[j, i] * (1 - fu) + rmap[j, i + 1] * fu) * (1 - fv) + \
        (rmap[j + 1, i] * (1 - fu) + rmap[j + 1, i + 1] * fu) * fv
    if not (c >= 0.0 and c <= cols - 1 and r >= 0.0 and r <= rows - 1):
        return -1, 0, 0.0, 0.0
    c0 = min(int(c), cols - 2)
    r0 = min(int(r), rows - 2)
    return r0, c0, r - r0, c - c0


@njit(cache=True, nogil=True, inline="always")
def locate(x, y, cmap, rmap, mx0, my0, mstep, rows, cols):  # pragma: no cover - compiled
    """Where a frame point falls among the DEM's posts: (r0, c0, fr, fc) of the cell's upper-left
    post and the fractions towards the next row and column; r0 = −1 outside the DEM."""
    ny_map, nx_map = cmap.shape
    j, i, fv, fu = map_cell(x, y, mx0, my0, mstep, ny_map, nx_map)
    if j < 0:
        return -1, 0, 0.0, 0.0
    return cell_pixel(j, i, fv, fu, cmap, rmap, rows, cols)


@njit(cache=True, nogil=True)
def map_cell_bounds(cmap, rmap, z, margin, out):  # pragma: no cover - compiled
    """out[j, i, 0] and out[j, i, 1] (map cells, (ny_map − 1, nx_map − 1, 2), float32): an upper and a lower
    bound of the ground `ground_at` gives anywhere in map cell (j, i) — the highest and the lowest DEM post
    of the cells its pixel footprint can reach (the map is bilinear inside a cell, so the footprint lies
    within its corners' range, and a bilinear height within its four posts' range), ± `margin` for the
    interpolation's rounding, then rounded outward to float32 — or +inf and −inf where the cell reaches
    outside the DEM or onto nodata (never decide a point there without the read)."""
    rows, cols = z.shape
    ny, nx = out.shape[0], out.shape[1]
    up, down = np.float32(np.inf), np.float32(-np.inf)
    for j in range(ny):
        for i in range(nx):
            cmin = min(min(cmap[j, i], cmap[j, i + 1]), min(cmap[j + 1, i], cmap[j + 1, i + 1]))
            cmax = max(max(cmap[j, i], cmap[j, i + 1]), max(cmap[j + 1, i], cmap[j + 1, i + 1]))
            rmin = min(min(rmap[j, i], rmap[j, i + 1]), min(rmap[j + 1, i], rmap[j + 1, i + 1]))
            rmax = max(max(rmap[j, i], rmap[j, i + 1]), max(rmap[j + 1, i], rmap[j + 1, i + 1]))
            if not (cmin >= 0.0 and cmax <= cols - 1 and rmin >= 0.0 and rmax <= rows - 1):
                out[j, i, 0] = up
                out[j, i, 1] = down
                continue
            top = -np.inf
            low = np.inf
            for r in range(int(rmin), min(int(rmax), rows - 2) + 2):
                for c in range(int(cmin), min(int(cmax), cols - 2) + 2):
                    h = z[r, c]
                    if np.isnan(h):
                        top, low = np.inf, -np.inf
                        break
                    top = max(top, h)
                    low = min(low, h)
                if top == np.inf:
                    break
            hi, lo = top + margin, low - margin
            hi32, lo32 = np.float32(hi), np.float32(lo)
            if hi32 < hi:
                hi32 = np.nextafter(hi32, up)
            if lo32 > lo:
                lo32 = np.nextafter(lo32, down)
            out[j, i, 0] = hi32
            out[j, i, 1] = lo32


@njit(cache=True, nogil=True, inline="always")
def ground_at(x, y, cmap, rmap, mx0, my0, mstep, z):  # pragma: no cover - compiled
    """Ground under one frame point: the frame→pixel map, then the DEM's four posts (NaN outside)."""
    rows, cols = z.shape
    r0, c0, fr, fc = locate(x, y, cmap, rmap, mx0, my0, mstep, rows, cols)
    if r0 < 0:
        return np.nan
    top = z[r0, c0] + fc * (z[r0, c0 + 1] - z[r0, c0])
    bot = z[r0 + 1, c0] + fc * (z[r0 + 1, c0 + 1] - z[r0 + 1, c0])
    return top + fr * (bot - top)
