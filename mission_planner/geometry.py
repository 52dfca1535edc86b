"""Geometry the cost kernels and the checker share, compiled once: what counts as inside a threat is
decided by the same code whether a swarm of 200 routes is scored or one mission is proven."""

from __future__ import annotations

import math

from mission_planner.jit import njit


@njit(cache=True, nogil=True, inline="always")
def sphere_interval(ax, ay, az, dx, dy, dz, qa, cx, cy, cz, r):  # pragma: no cover - compiled
    """The parameter interval (t1, t2) ⊂ [0, 1] of the segment a + t·d (|d|² = qa > 0) inside the
    sphere (c, r); t2 ≤ t1 where it stays outside. The one segment–sphere intersection of the package:
    the cost's threat term, the A* layer scan and the checker's threat violations all use it."""
    fx, fy, fz = ax - cx, ay - cy, az - cz
    qb = 2.0 * (fx * dx + fy * dy + fz * dz)
    qc = fx * fx + fy * fy + fz * fz - r * r
    disc = qb * qb - 4.0 * qa * qc
    if disc <= 0.0:
        return 0.0, 0.0
    sq = math.sqrt(disc)
    return max((-qb - sq) / (2.0 * qa), 0.0), min((-qb + sq) / (2.0 * qa), 1.0)


@njit(cache=True, nogil=True, inline="always")
def sphere_length(ax, ay, az, dx, dy, dz, qa, seg, cx, cy, cz, r2):  # pragma: no cover - compiled
    """Metres of the segment a + t·d (|d|² = qa > 0, |d| = seg) inside the sphere (c, r² = r2):
    `sphere_interval`'s arithmetic without a branch (a loop over spheres vectorises), so its figure
    is bit for bit (t2 − t1)·seg of that interval, or 0 (tested)."""
    fx, fy, fz = ax - cx, ay - cy, az - cz
    qb = 2.0 * (fx * dx + fy * dy + fz * dz)
    disc = qb * qb - 4.0 * qa * (fx * fx + fy * fy + fz * fz - r2)
    sq = math.sqrt(max(disc, 0.0))
    t1 = max((-qb - sq) / (2.0 * qa), 0.0)
    t2 = min((-qb + sq) / (2.0 * qa), 1.0)
    return (t2 - t1) * seg if (disc > 0.0 and t2 > t1) else 0.0
