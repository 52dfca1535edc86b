"""Compiled sampling of a DEM raster, below every other module that needs it (`terrain.grid`, `cost`,
`tracking`): where a frame point falls among the posts through `Terrain`'s frame→pixel map, and the
bilinear ground there. The arguments are `Terrain.kernel_args`."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, inline="always")
def locate(x, y, cmap, rmap, mx0, my0, mstep, rows, cols):  # pragma: no cover - compiled
    """Where a frame point falls among the DEM's posts: (r0, c0, fr, fc) of the cell's upper-left
    post and the fractions towards the next row and column; r0 = −1 outside the DEM."""
    ny_map, nx_map = cmap.shape
    u = (x - mx0) / mstep
    v = (y - my0) / mstep
    if not (u >= 0.0 and u <= nx_map - 1 and v >= 0.0 and v <= ny_map - 1):
        return -1, 0, 0.0, 0.0
    i = min(int(u), nx_map - 2)
    j = min(int(v), ny_map - 2)
    fu = u - i
    fv = v - j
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
def ground_at(x, y, cmap, rmap, mx0, my0, mstep, z):  # pragma: no cover - compiled
    """Ground under one frame point: the frame→pixel map, then the DEM's four posts (NaN outside)."""
    rows, cols = z.shape
    r0, c0, fr, fc = locate(x, y, cmap, rmap, mx0, my0, mstep, rows, cols)
    if r0 < 0:
        return np.nan
    top = z[r0, c0] + fc * (z[r0, c0 + 1] - z[r0, c0])
    bot = z[r0 + 1, c0] + fc * (z[r0 + 1, c0 + 1] - z[r0 + 1, c0])
    return top + fr * (bot - top)
