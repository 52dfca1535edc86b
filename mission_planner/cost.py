"""The paper's cost model (SPEC.md §2–4) over whole swarms, and the `Problem` optimizers solve.

Routes are arrays shaped (particles, Nw, 3) of the free waypoints W1..W_Nw (x, y, z AMSL); S and T are
added here. One compiled pass over all particles and segments (`_segment_kernel`) measures, per
segment, its length, mean altitude, length inside threats (exact segment–sphere intersection),
dividing points at or below the terrain and the slope flag; the six terms of F (5)–(17) and the group
costs F_g (21) are sums of those arrays, so nothing loops over particles in Python.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from time import perf_counter
from typing import Any

import numpy as np

from mission_planner.airspace import ZoneArrays, leg_penetration, swarm_penetration
from mission_planner.geometry import sphere_interval, sphere_length
from mission_planner.jit import hot, njit
from mission_planner.raster import cell_pixel, map_cell, map_cell_bounds

PE = 3.5  # penalty constant Pe of (13)–(17); optimizers rank an infeasible route as F + Pe (base.rank)
TERMS = ("length", "altitude", "threat", "collision", "turn", "slope")
# G, the constraint violations beside F (as pymoo's out["G"]): dividing points at or under the collision
# surface, waypoints turning more than θ_max, segments outside [φ_min, φ_max], metres inside threats
# and no-fly zones. A route is feasible (SPEC §3) exactly where every one is 0.
CONSTRAINTS = ("collision", "turn", "slope", "threat")


@dataclass
class SegmentMetrics:
    """Per-segment measurements of a swarm: arrays (m, Nw+1); `turn_bad` is (m, Nw) per waypoint."""

    length: np.ndarray
    altitude: np.ndarray  # mean AMSL altitude of the segment
    inside: np.ndarray  # length inside threat spheres (summed over spheres) and no-fly zones
    under: np.ndarray  # dividing points at or below the terrain (u_i)
    slope_bad: np.ndarray  # 1 where the flight-path angle is outside [φ_min, φ_max] (b_i)
    turn_bad: np.ndarray  # 1 where the heading change at W_i exceeds θ_max (a_i)


FLOAT32_COPY_MAX_POSTS = 16_000_000  # `kernel_terrain`: DEMs up to ~4000² get a float32 copy for the kernels
MIN_PARTICLES_PER_JOB = 8  # below this a thread's start-up costs more than it saves
# A call predicted to take less than this on one thread runs on one: handing work to the pool and waiting for it
# costs ~40–100 µs on the 2-core VM, and the rows' work is uneven (screening), so a smaller call ran slower
# threaded (Jacksboro's 12-waypoint plan: 0.24 s with 2 threads against 0.15 s with 1 when every call of 16 rows
# or more was threaded; 0.147 against 0.114 s at 0.5 ms; the same at 1 ms).
PARALLEL_MIN_S = 1e-3
_POOLS: dict[int, Any] = {}
_NONE_KNOWN = (np.zeros((0, 0), dtype=np.bool_), np.zeros((0, 0)), np.zeros((0, 0)))  # `metrics` without `known`


def _chunks(m: int, jobs: int) -> list[tuple[int, int]]:
    """Contiguous particle ranges for `jobs` threads (fewer where the swarm is small)."""
    if jobs <= 1:
        return [(0, m)]
    n = max(1, min(int(jobs), m // MIN_PARTICLES_PER_JOB))
    edges = [round(i * m / n) for i in range(n + 1)]
    return [(edges[i], edges[i + 1]) for i in range(n)]


class _Split:
    """Runs a kernel over particle ranges on `Problem.jobs` threads where the call is worth it: its predicted time on
    one thread — its work units (dividing points to test, an upper bound) × the seconds per unit its kind took on
    this problem's earlier one-thread calls (an exponential average) — at least PARALLEL_MIN_S. A kind's first call
    runs on one thread. Only the split depends on the timing: each route is measured on its own, so the figures
    are the same whatever it is (tested for 1–6 threads)."""

    def __init__(self) -> None:
        self.per_unit: dict[str, float] = {}

    def worth(self, kind: str, units: float) -> bool:
        """Whether a call of `kind` with `units` of work would go to threads."""
        per = self.per_unit.get(kind)
        return per is not None and units * per >= PARALLEL_MIN_S

    def run(self, kind: str, m: int, units: float, jobs: int, fn) -> None:
        chunks = _chunks(m, jobs) if self.worth(kind, units) else [(0, m)]
        if len(chunks) == 1:  # timed: a threaded call's wall time says little of one thread's
            t = perf_counter()
            fn(0, m)
            self.record(kind, units, perf_counter() - t)
        else:  # the kernels release the GIL (nogil): threads over particles
            list(_pool(len(chunks)).map(lambda ab: fn(*ab), chunks))

    def record(self, kind: str, units: float, seconds: float) -> None:
        """A call of `kind` on one thread took `seconds` for `units` of work."""
        if units > 0:
            per = self.per_unit.get(kind)
            now = seconds / units
            self.per_unit[kind] = now if per is None else 0.75 * per + 0.25 * now


def _pool(n: int):
    """One thread pool per size, kept for the process."""
    if n not in _POOLS:
        from concurrent.futures import ThreadPoolExecutor

        _POOLS[n] = ThreadPoolExecutor(max_workers=n, thread_name_prefix="swarm")
    return _POOLS[n]


class Problem:
    """A scenario as an optimisation problem over Nw free waypoints (SPEC.md §2–5).

    `clearance_m` lifts the collision surface above the terrain: 0 is the paper's C_collision
    (dividing points at or below the ground); `plan` uses the vehicle's min_clearance_m so that a
    cost-feasible route also keeps the clearance the fixed-wing checker demands.
    """

    def __init__(self, scenario, n_waypoints: int | None = None, divisions: int | None = None,
                 clearance_m: float = 0.0, threat_margin_m: float = 0.0, altitude_weight: float = 1.0):
        self.scenario = scenario
        self.n_waypoints = int(n_waypoints or scenario.planner.waypoints)
        self.divisions = int(divisions or scenario.planner.divisions)
        self.fk = np.arange(self.divisions + 1) / self.divisions  # k / Nd, as the kernels divide (`leg_under`)
        self.clearance_m = float(clearance_m)
        self.start = np.asarray(scenario.start, dtype=np.float64)
        self.goal = np.asarray(scenario.goal, dtype=np.float64)
        self.threats = np.ascontiguousarray(scenario.threats, dtype=np.float64).reshape(-1, 4).copy()
        # No-fly / keep-in zones (airspace.py) share the threat term: metres inside them count as metres
        # inside a threat, normalised by the zones' sizes as the spheres are by their diameters.
        self.zones = ZoneArrays.of(list(getattr(scenario, "zones", []) or []))
        norm = float(2.0 * self.threats[:, 3].sum()) + self.zones.norm
        # `threat_margin_m` widens every sphere (not its normalisation): room for the track the autopilot
        # flies around the polyline (`planning.build_problem`).
        self.threat_margin_m = float(threat_margin_m)
        self.threats[:, 3] += self.threat_margin_m
        self.threat_norm = norm if norm > 0 else 1.0
        v = scenario.vehicle
        self.max_turn_rad = math.radians(v.max_turn_deg)
        self.phi_min = -math.radians(v.dive_limit_deg)
        self.phi_max = math.radians(v.climb_limit_deg)
        self.safe_m = v.min_clearance_m
        self.turn_radius_m = v.turn_radius_m
        sp = scenario.space
        self.z_min, self.z_max = sp.z_min_m, sp.z_max_m
        # J_altitude (9) is (A − Z_min) / (Z_max − Z_min); weighted by `altitude_weight` (the paper's F: 1) it is
        # (A − Z_min) / (z_cost_top − Z_min): the kernels take this top in place of Z_max (bounds keep Z_max).
        if not 0.0 < float(altitude_weight) <= 100.0:
            raise ValueError(f"altitude_weight must be in (0, 100], not {altitude_weight!r}")
        self.altitude_weight = float(altitude_weight)
        self.z_cost_top = self.z_min + (self.z_max - self.z_min) / self.altitude_weight
        self.direct_m = float(np.linalg.norm(self.goal - self.start))
        n = self.n_waypoints
        self.lower = np.tile([sp.x_min, sp.y_min, sp.z_min_m], (n, 1)).astype(np.float64)
        self.upper = np.tile([sp.x_max, sp.y_max, sp.z_max_m], (n, 1)).astype(np.float64)
        self.terrain = scenario.terrain
        self.terrain_args, self.ground_bounds = kernel_terrain(scenario.terrain)
        self._tgrid = threat_grid(self.threats)
        self.jobs = 1  # threads measuring the swarm (`plan --jobs`); the figures do not depend on it
        self._split = _Split()

    # --- routes -----------------------------------------------------------------------------------
    def full(self, routes: np.ndarray) -> np.ndarray:
        """(m, Nw, 3) free waypoints → (m, Nw+2, 3) with S and T."""
        m, n = routes.shape[:2]
        out = np.empty((m, n + 2, 3))
        out[:, 0] = self.start
        out[:, 1:-1] = routes
        out[:, -1] = self.goal
        return out

    def clip(self, routes: np.ndarray) -> np.ndarray:
        """Positions clamped to the flight space (2)."""
        return np.minimum(np.maximum(routes, self.lower), self.upper)  # np.clip's values, without its wrappers

    # --- cost ---------------------------------------------------------------------------------------
    def metrics(self, routes: np.ndarray, known: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
                ) -> SegmentMetrics:
        """Per-segment measurements of every route in the swarm (one compiled pass). `known` =
        (mask, inside, under), each (m, Nw+1): segments under the mask reuse those threat and terrain
        figures (their endpoints are those of a route already measured; see `reuse_from`)."""
        pts = self.full(routes)
        m, npts, _ = pts.shape
        length, alt, inside, under, slope = np.empty((5, m, npts - 1))  # each row block C-contiguous
        turn = np.empty((m, max(npts - 2, 0)))
        if known is None:
            mask, k_inside, k_under = _NONE_KNOWN
        else:
            mask = np.ascontiguousarray(known[0], dtype=np.bool_)
            k_inside = np.ascontiguousarray(known[1], dtype=np.float64)
            k_under = np.ascontiguousarray(known[2], dtype=np.float64)

        def measure(a: int, b: int) -> None:
            # Particles a..b: each route is measured on its own, so a split gives the same figures.
            part = (slice(a, b),) if mask.shape[0] else (slice(0, 0),)
            _segment_kernel(pts[a:b], self.threats, *self._tgrid, self.divisions, self.fk, self.clearance_m,
                            self.phi_min, self.phi_max, self.max_turn_rad, *self.terrain_args, self.ground_bounds,
                            mask[part], k_inside[part], k_under[part], length[a:b], alt[a:b], inside[a:b], under[a:b],
                            slope[a:b], turn[a:b])
            if len(self.zones):
                swarm_penetration(pts[a:b], self.turn_radius_m, *self.zones.args(), mask[part], inside[a:b])

        if self.jobs <= 1:
            measure(0, m)
        else:  # the legs measured, not copied, are the work
            fresh = m * (npts - 1) - (int(np.count_nonzero(mask)) if mask.shape[0] else 0)
            self._split.run("metrics", m, fresh * self.divisions, self.jobs, measure)
        return SegmentMetrics(length, alt, inside, under, slope, turn)

    def threaded(self, kind: str, units: float) -> bool:
        """Whether a call of `kind` ("metrics", "set_in", or a caller's own) with `units` of work (dividing points
        to test) would be worth threads (`_Split`); never with one job."""
        return self.jobs > 1 and self._split.worth(kind, units)

    def timed(self, kind: str, units: float, seconds: float) -> None:
        """A call of `kind` ran on one thread in `seconds` (for `threaded`'s next answer); ignored with one job."""
        if self.jobs > 1:
            self._split.record(kind, units, seconds)

    def terms(self, routes: np.ndarray) -> dict[str, np.ndarray]:
        """The six terms of F (5)–(17) for each route: {name: (m,)}."""
        return self.terms_from(self.metrics(routes))

    def terms_from(self, mt: SegmentMetrics) -> dict[str, np.ndarray]:
        """The six terms of F (in TERMS order) from precomputed segment metrics (`_evaluate_kernel`)."""
        terms = self._evaluated(mt)[0]
        return {name: terms[:, k] for k, name in enumerate(TERMS)}

    def violations_from(self, mt: SegmentMetrics) -> np.ndarray:
        """G (m, 4) in the order of CONSTRAINTS, each ≥ 0."""
        return np.stack([mt.under.sum(axis=1), mt.turn_bad.sum(axis=1), mt.slope_bad.sum(axis=1),
                         mt.inside.sum(axis=1)], axis=1)

    def evaluate_from(self, mt: SegmentMetrics) -> tuple[np.ndarray, np.ndarray]:
        """F (5) and feasibility (every constraint of G at 0) from precomputed segment metrics: the one
        place the terms and the feasibility rule are written (`_evaluate_kernel`)."""
        return self._evaluated(mt)[1:]

    def _evaluated(self, mt: SegmentMetrics) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(terms (m, 6), F (m,), feasible (m,)) in one compiled pass."""
        m = mt.length.shape[0]
        terms = np.empty((m, len(TERMS)))
        total = np.empty(m)
        feasible = np.empty(m, dtype=np.bool_)
        _evaluate_kernel(mt.length, mt.altitude, mt.inside, mt.under, mt.slope_bad, mt.turn_bad, self.direct_m,
                         self.z_min, self.z_cost_top - self.z_min, self.threat_norm, float(self.divisions), PE, terms,
                         total, feasible)
        return terms, total, feasible

    def evaluate(self, routes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """F (5) and feasibility (SPEC §3: no collision, turn or slope penalty, J_threat = 0)."""
        return self.evaluate_from(self.metrics(routes))

    def group_costs(self, routes: np.ndarray, n_groups: int, mt: SegmentMetrics | None = None,
                    threat_penalty: float = 0.0, threat_weight: float = 0.0) -> np.ndarray:
        """F_g (21) of each of `n_groups` consecutive waypoint groups: (m, g).

        Group j's window runs from two waypoints before the group to two after it (clamped to S, T);
        its terms use the whole route's |T − S| and the window's own segment and waypoint counts.
        """
        mt = mt or self.metrics(routes)
        return group_costs_from(mt, n_groups, self.direct_m, self.z_min, self.z_cost_top, self.threat_norm,
                                self.divisions, threat_penalty, threat_weight)

    def set_in_costs(self, x, base, mask, figs_x, figs_base, n_groups: int, members, to_beat,
                     threat_penalty: float = 0.0, threat_weight: float = 0.0, screen: bool = True,
                     junctions: bool = True):
        """F_g of groups `members` of the rows of x set into `base` (one route (1, Nw, 3) or one per row):
        row r's hybrid takes x's waypoints where mask[r] (only those of each member group count for its
        window) and base's elsewhere. A segment both of whose endpoints come from one source keeps that
        source's threat and terrain figures (`figs_x` / `figs_base`: (inside, under), rows × segments);
        a junction between the two is measured — only where the window's bound (junctions taken clear)
        is below `to_beat` (rows × members) when `screen`: elsewhere the cost is inf (it cannot beat
        `to_beat`); a group with none of x's waypoints is inf too. One compiled pass, no hybrid route
        built. Returns (costs (rows, members), junction inside and under (rows, segments; 0 where not
        measured; None without `junctions`: then they are not kept), junction segments measured). The windows of
        one pass must not overlap (`_period`)."""
        rows_n, nw = mask.shape
        b = int(math.ceil(nw / n_groups))
        costs = np.empty((rows_n, len(members)))
        if junctions:
            j_inside = np.zeros((rows_n, nw + 1))
            j_under = np.zeros((rows_n, nw + 1))
        else:  # one scratch buffer the kernel writes both into, dropped
            j_inside = j_under = np.empty((rows_n, nw + 1))
        counts = np.zeros(rows_n, dtype=np.int64)
        x = np.ascontiguousarray(x, dtype=np.float64)
        base = np.ascontiguousarray(base, dtype=np.float64)
        args = (np.ascontiguousarray(mask, dtype=np.bool_), np.ascontiguousarray(figs_x[0], dtype=np.float64),
                np.ascontiguousarray(figs_x[1], dtype=np.float64))
        b_in = np.ascontiguousarray(figs_base[0], dtype=np.float64)
        b_un = np.ascontiguousarray(figs_base[1], dtype=np.float64)
        members = np.ascontiguousarray(members, dtype=np.int64)
        to_beat = np.asarray(to_beat, dtype=np.float64)
        if to_beat.shape != costs.shape or not to_beat.flags.c_contiguous:
            full = np.empty(costs.shape)
            full[...] = to_beat
            to_beat = full

        def run(a: int, c: int) -> None:
            one = base.shape[0] == 1
            bs = slice(0, 1) if one else slice(a, c)
            _set_in_kernel(x[a:c], base[bs], args[0][a:c], args[1][a:c], args[2][a:c], b_in[bs], b_un[bs],
                           self.start, self.goal, members, b, to_beat[a:c], screen, self.threats, *self._tgrid,
                           self.divisions, self.fk, self.clearance_m, self.phi_min, self.phi_max, self.max_turn_rad,
                           *self.terrain_args, self.ground_bounds, self.turn_radius_m if len(self.zones) else 0.0,
                           *self.zones.args(), self.direct_m, self.z_min, self.z_cost_top, self.threat_norm,
                           float(threat_penalty), float(threat_weight), PE, costs[a:c], j_inside[a:c], j_under[a:c],
                           counts[a:c])

        if self.jobs <= 1:
            run(0, rows_n)
        else:
            self._split.run("set_in", rows_n, float(np.count_nonzero(args[0])) * self.divisions, self.jobs, run)
        if not junctions:
            return costs, None, None, int(counts.sum())
        return costs, j_inside, j_under, int(counts.sum())

    # --- initialisation ---------------------------------------------------------------------------
    def straight_route(self) -> np.ndarray:
        """(36): Nw waypoints evenly spaced on S→T, z = terrain + D_safe. Shape (Nw, 3)."""
        n = self.n_waypoints
        f = np.arange(1, n + 1)[:, None] / (n + 1)
        xy = self.start[:2] + f * (self.goal[:2] - self.start[:2])
        z = self._safe_z(xy[:, 0], xy[:, 1])
        return self.clip(np.column_stack([xy, z])[None])[0]

    def initial_swarm(self, m: int, rng: np.random.Generator, spread: float = 1.0) -> np.ndarray:
        """(36)–(37) for m particles (no A* particle): particle 0 is the straight line; the others
        are evenly spread along S→T with uniform random cross-track offsets inside the flight space
        (the paper's "randomly within the bounds"; `spread` < 1 narrows the band around S→T to that
        fraction), z = terrain + D_safe. Shape (m, Nw, 3)."""
        n = self.n_waypoints
        base = self.straight_route()
        along = self.goal[:2] - self.start[:2]
        normal = np.array([-along[1], along[0]]) / max(np.linalg.norm(along), 1e-9)
        lo, hi = self._cross_track_range(base[:, :2], normal)
        lo, hi = lo * spread, hi * spread
        t = lo + rng.random((m - 1, n)) * (hi - lo)
        xy = base[None, :, :2] + t[..., None] * normal
        sp = self.scenario.space
        xy[..., 0] = np.clip(xy[..., 0], sp.x_min, sp.x_max)
        xy[..., 1] = np.clip(xy[..., 1], sp.y_min, sp.y_max)
        z = self._safe_z(xy[..., 0], xy[..., 1])
        swarm = np.concatenate([base[None], np.concatenate([xy, z[..., None]], axis=-1)], axis=0)
        return self.clip(swarm)

    def ground(self, x, y) -> np.ndarray:
        """Terrain height under frame points; Z_max where there is none (outside the DEM, nodata), so that
        whatever is built on it stays clear of an unknown ground."""
        ground = self.terrain.elevation(x, y, strict=False)
        return np.where(np.isfinite(ground), ground, self.z_max)

    def _safe_z(self, x, y) -> np.ndarray:
        return np.clip(self.ground(x, y) + self.safe_m, self.z_min, self.z_max)

    def _cross_track_range(self, pts: np.ndarray, normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For each point, the offsets t along `normal` that keep point + t·normal in the space."""
        sp = self.scenario.space
        lo = np.full(len(pts), -np.inf)
        hi = np.full(len(pts), np.inf)
        for k, (a, b) in enumerate(((sp.x_min, sp.x_max), (sp.y_min, sp.y_max))):
            if abs(normal[k]) < 1e-12:
                continue
            t1 = (a - pts[:, k]) / normal[k]
            t2 = (b - pts[:, k]) / normal[k]
            lo = np.maximum(lo, np.minimum(t1, t2))
            hi = np.minimum(hi, np.maximum(t1, t2))
        return lo, hi


def kernel_terrain(terrain) -> tuple[tuple, np.ndarray]:
    """What the cost kernels read of a terrain, built once per terrain and kept on it (every leg's
    `Problem` shares them): its `kernel_args` with a float32 copy of the DEM posts (up to
    `FLOAT32_COPY_MAX_POSTS`; heights exact to
    < 0.1 mm below 10 km; the same figures for a DEM read from float32 or integer files; half the
    memory for the kernels' random gathers, about 13 % faster on the 1201² SRTM tile), and per cell of
    the frame→pixel map two bounds of that copy's ground there (`raster.map_cell_bounds`, ± 1 µm for the
    interpolation's rounding, then rounded outward to float32), shaped (map rows − 1, map columns − 1, 2):
    a dividing point above [..., 0] + clearance is clear, one at or below [..., 1] + clearance is under,
    neither reading the DEM. Both bounds of a cell share a cache line and take half the memory: most of
    a full-width swarm's time is the misses of its scattered reads."""
    cache = terrain.__dict__.setdefault("_kernel_terrain", {})
    if "args" not in cache:
        cmap, rmap, mx0, my0, mstep, z = terrain.kernel_args
        # Above FLOAT32_COPY_MAX_POSTS the copy would cost more memory than its speed is worth (a 4-tile
        # 1″ mosaic: 207 MB more); the kernels then read the float64 posts themselves.
        z32 = np.ascontiguousarray(z, dtype=np.float32) if z.size <= FLOAT32_COPY_MAX_POSTS else z
        bounds = np.empty((cmap.shape[0] - 1, cmap.shape[1] - 1, 2), dtype=np.float32)
        map_cell_bounds(cmap, rmap, z32, 1e-6, bounds)  # never tighter than the float64 bound ± 1 µm
        cache["args"] = ((cmap, rmap, mx0, my0, mstep, z32), bounds)
    return cache["args"]


def reuse_from(from_other: np.ndarray, base: SegmentMetrics, other: SegmentMetrics
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`known` for `Problem.metrics` of hybrid routes: `from_other` (m, Nw) is True where a waypoint
    comes from the routes measured in `other`, False where from those in `base` (row for row).
    A segment is known when both its endpoints come from one source (S and T belong to both)."""
    return reuse_known(from_other, base.inside, base.under, other.inside, other.under)


def reuse_known(from_other: np.ndarray, base_inside, base_under, other_inside, other_under
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`reuse_from` on bare (m, Nw+1) threat and terrain arrays."""
    m, nw = from_other.shape
    src = np.full((m, nw + 2), -1, dtype=np.int8)
    src[:, 1:-1] = from_other
    a, b = src[:, :-1], src[:, 1:]
    same = (a == b) | (a < 0) | (b < 0)
    use_other = np.maximum(a, b) == 1
    inside = np.where(use_other, other_inside, base_inside)
    under = np.where(use_other, other_under, base_under)
    return same, inside, under


def group_costs_from(mt: SegmentMetrics, n_groups: int, direct_m: float, z_min: float, z_max: float,
                     threat_norm: float, divisions: int, threat_penalty: float = 0.0,
                     threat_weight: float = 0.0) -> np.ndarray:
    """F_g (21) for g consecutive groups from segment metrics (one compiled pass over particles and
    groups). `threat_penalty` is added where the window enters a threat and `threat_weight` × its
    J_threat on top (for feasibility-first comparisons; both 0 give F_g itself)."""
    m, nw = mt.turn_bad.shape
    b = int(math.ceil(nw / n_groups))
    g = int(math.ceil(nw / b))
    out = np.empty((m, g))
    _group_kernel(mt.length, mt.altitude, mt.inside, mt.under, mt.slope_bad, mt.turn_bad, b, direct_m, z_min, z_max,
                  threat_norm, float(divisions), threat_penalty, threat_weight, PE, out)
    return out


@njit(cache=True, nogil=True, inline="always")
def _pairwise_leaf(a, lo, n):  # pragma: no cover - compiled
    """numpy's pairwise summation of a[lo:lo + n] for n ≤ 128: below 8 items a loop, else eight
    accumulators combined as a tree, then the rest."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[lo + i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - (n % 8):
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@njit(cache=True, nogil=True)
def _pairwise_sum(a, lo, n):  # pragma: no cover - compiled
    """numpy's pairwise summation of a[lo:lo + n] (`pairwise_sum_DOUBLE`: blocks of ≤ 128 by
    `_pairwise_leaf`, larger runs split in two halves, a multiple of 8 first), so that a compiled sum
    is the bits `ndarray.sum` gives (tested). The halves on an explicit stack (numba caches no
    recursive function reliably)."""
    if n <= 128:
        return _pairwise_leaf(a, lo, n)
    s_lo = np.empty(128, dtype=np.int64)
    s_n = np.empty(128, dtype=np.int64)
    vals = np.empty(128)
    top = 0
    nv = 0
    s_lo[0], s_n[0] = lo, n
    top = 1
    while top > 0:
        top -= 1
        l, k = s_lo[top], s_n[top]
        if k < 0:  # combine the two values on top: left + right
            vals[nv - 2] = vals[nv - 2] + vals[nv - 1]
            nv -= 1
            continue
        if k <= 128:
            vals[nv] = _pairwise_leaf(a, l, k)
            nv += 1
            continue
        n2 = k // 2
        n2 -= n2 % 8
        s_lo[top], s_n[top] = 0, -1  # combine after both halves
        s_lo[top + 1], s_n[top + 1] = l + n2, k - n2  # right, popped second
        s_lo[top + 2], s_n[top + 2] = l, n2  # left, popped first
        top += 3
    return vals[0]


@njit(cache=True, nogil=True)
def _evaluate_kernel(length, alt, inside, under, slope, turn, direct_m, z_min, zr, threat_norm, nd, pe, terms, total,
                     feasible):  # pragma: no cover - compiled
    """Per route, the six terms of F in TERMS order — (7) length / |T − S|, (9) the mean of the segments'
    normalised mean altitudes, (11) J_threat clipped to [0, 1], (13)–(17) the collision, turn and slope
    penalties — their sum in (5)'s order and feasibility (every constraint of G at 0). The sums are
    numpy's pairwise summation (`_pairwise_sum`), so the figures are those of numpy's reductions."""
    m, nseg = length.shape
    nw = turn.shape[1]
    buf = np.empty(nseg)
    for p in range(m):
        for s in range(nseg):
            buf[s] = (alt[p, s] - z_min) / zr
        t_len = _pairwise_sum(length[p], 0, nseg) / direct_m
        t_alt = _pairwise_sum(buf, 0, nseg) / nseg
        metres_in = _pairwise_sum(inside[p], 0, nseg)
        t_threat = min(max(metres_in / threat_norm, 0.0), 1.0)
        u = 0.0
        b = 0.0
        for s in range(nseg):
            u += under[p, s]
            b += slope[p, s]
        a = 0.0
        for s in range(nw):
            a += turn[p, s]
        t_col = pe + u / nd if u > 0 else 0.0
        t_turn = pe + a / nw if a > 0 else 0.0
        t_slope = pe + b / nseg if b > 0 else 0.0
        terms[p, 0], terms[p, 1], terms[p, 2] = t_len, t_alt, t_threat
        terms[p, 3], terms[p, 4], terms[p, 5] = t_col, t_turn, t_slope
        total[p] = t_len + t_alt + t_threat + t_col + t_turn + t_slope
        feasible[p] = not (u > 0 or a > 0 or b > 0 or metres_in > 0)


@njit(cache=True, nogil=True, inline="always")
def group_window(j, b, nw):  # pragma: no cover - compiled
    """Group j of groups of b waypoints (SPEC §4): its waypoints first..last (1-based route points,
    first = j·b + 1) and its window, route points lo = max(first − 2, 0) .. hi = min(last + 2, Nw + 1)."""
    first = j * b + 1
    last = min(first + b - 1, nw)
    return first, last, max(first - 2, 0), min(last + 2, nw + 1)


@njit(cache=True, nogil=True, inline="always")
def window_cost(sl, sa, st, su, sb, sturn, nseg, direct_m, z_min, zr, threat_norm, nd, threat_penalty, threat_weight,
                pe):  # pragma: no cover - compiled
    """F_g (21) of a window of `nseg` segments from its sums: length, mean altitude, metres inside threats,
    dividing points under the terrain, slope and turn flags (the one place its formula is written)."""
    threat = min(max(st / threat_norm, 0.0), 1.0)
    f = sl / direct_m + (sa / nseg - z_min) / zr + threat
    if threat > 0.0:
        f += threat_penalty + threat_weight * threat
    if su > 0.0:
        f += pe + su / nd
    if sturn > 0.0:
        f += pe + sturn / (nseg - 1)
    if sb > 0.0:
        f += pe + sb / nseg
    return f


@hot()
def _group_kernel(length, alt, inside, under, slope, turn, b, direct_m, z_min, z_max, threat_norm, nd,
                  threat_penalty, threat_weight, pe, out):  # pragma: no cover - compiled
    """Group j holds waypoints first..last (1-based, first = j·b + 1); its window runs over route
    points lo = max(first − 2, 0) .. hi = min(last + 2, Nw + 1): segments lo..hi−1 (0-based, segment
    s joins points s and s + 1) and turn points lo+1..hi−1 (turn_bad columns lo..hi−2)."""
    m, nw = turn.shape
    g = out.shape[1]
    zr = z_max - z_min
    for p in range(m):
        for j in range(g):
            first, last, lo, hi = group_window(j, b, nw)
            sl = 0.0
            sa = 0.0
            st = 0.0
            su = 0.0
            sb = 0.0
            for s in range(lo, hi):
                sl += length[p, s]
                sa += alt[p, s]
                st += inside[p, s]
                su += under[p, s]
                sb += slope[p, s]
            sturn = 0.0
            for s in range(lo, hi - 1):
                sturn += turn[p, s]
            out[p, j] = window_cost(sl, sa, st, su, sb, sturn, hi - lo, direct_m, z_min, zr, threat_norm, nd,
                                    threat_penalty, threat_weight, pe)


def group_slices(n_waypoints: int, n_groups: int) -> list[slice]:
    """The 0-based waypoint slices of g consecutive groups of b = ceil(Nw/g) (SPEC §4)."""
    b = int(math.ceil(n_waypoints / n_groups))
    return [slice(s, min(s + b, n_waypoints)) for s in range(0, n_waypoints, b)]


@njit(cache=True, nogil=True, inline="always")
def segment_inside(ax, ay, az, bx, by, bz, tcx, tcy, tcz, tr2, tbuf):  # pragma: no cover - compiled
    """Length of segment a→b inside the threat spheres (centres `tcx`, `tcy`, `tcz`, squared radii
    `tr2`), summed over every sphere in order (exact): each sphere's share branch-free into `tbuf`
    (`geometry.sphere_length`; the loop vectorises), then the sum."""
    dx, dy, dz = bx - ax, by - ay, bz - az
    qa = dx * dx + dy * dy + dz * dz
    total = 0.0
    if not qa > 0.0:
        return total
    seg = math.sqrt(qa)
    n = tcx.shape[0]
    for k in range(n):  # the discriminant alone first: no square root or division for the spheres it misses
        fx, fy, fz = ax - tcx[k], ay - tcy[k], az - tcz[k]
        qb = 2.0 * (fx * dx + fy * dy + fz * dz)
        tbuf[k] = qb * qb - 4.0 * qa * (fx * fx + fy * fy + fz * fz - tr2[k])
    for k in range(n):
        if tbuf[k] > 0.0:  # a miss adds 0
            total += sphere_length(ax, ay, az, dx, dy, dz, qa, seg, tcx[k], tcy[k], tcz[k], tr2[k])
    return total


def threat_arrays(threats: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The spheres as `segment_inside` reads them: centres x, y, z and squared radii, contiguous."""
    return threat_scratch(np.ascontiguousarray(threats, dtype=np.float64).reshape(-1, 4))[1:5]


def threat_grid(threats: np.ndarray, max_cells: int = 65536) -> tuple:
    """Threat spheres bucketed by their horizontal bounding boxes into a uniform grid, so that a segment
    is tested only against the spheres near it: (x0, y0, 1/cell, nx, ny, cell_start (nx·ny+1,),
    cell_items). A sphere appears in every cell its bounding box touches."""
    k = len(threats)
    if k == 0:
        return 0.0, 0.0, 1.0, 1, 1, np.zeros(2, dtype=np.int64), np.zeros(0, dtype=np.int64)
    r = threats[:, 3]
    x_lo, x_hi = threats[:, 0] - r, threats[:, 0] + r
    y_lo, y_hi = threats[:, 1] - r, threats[:, 1] + r
    x0, y0 = float(x_lo.min()), float(y_lo.min())
    span_x, span_y = float(x_hi.max()) - x0, float(y_hi.max()) - y0
    # About one mean radius per cell: a sphere covers ~3 × 3 cells, a planning leg a few.
    cell = max(float(r.mean()), math.sqrt(span_x * span_y / max_cells), 1.0)
    nx = int(span_x // cell) + 1
    ny = int(span_y // cell) + 1
    i_lo = np.clip(((x_lo - x0) // cell).astype(np.int64), 0, nx - 1)
    i_hi = np.clip(((x_hi - x0) // cell).astype(np.int64), 0, nx - 1)
    j_lo = np.clip(((y_lo - y0) // cell).astype(np.int64), 0, ny - 1)
    j_hi = np.clip(((y_hi - y0) // cell).astype(np.int64), 0, ny - 1)
    buckets: list[list[int]] = [[] for _ in range(nx * ny)]
    for t in range(k):
        for j in range(j_lo[t], j_hi[t] + 1):
            for i in range(i_lo[t], i_hi[t] + 1):
                buckets[j * nx + i].append(t)
    start = np.zeros(nx * ny + 1, dtype=np.int64)
    start[1:] = np.cumsum([len(b) for b in buckets])
    items = np.array([t for b in buckets for t in b], dtype=np.int64)
    return x0, y0, 1.0 / cell, nx, ny, start, items


@njit(cache=True, nogil=True, inline="always")
def _sphere_inside(ax, ay, az, dx, dy, dz, qa, seg, cx, cy, cz, r):  # pragma: no cover - compiled
    """Length of the segment a + t·d, t ∈ [0, 1] (|d|² = qa, |d| = seg) inside one sphere."""
    t1, t2 = sphere_interval(ax, ay, az, dx, dy, dz, qa, cx, cy, cz, r)
    return (t2 - t1) * seg if t2 > t1 else 0.0


@njit(cache=True, nogil=True, inline="always")
def leg_figures(ax, ay, az, bx, by, bz, tan_min, tan_max):  # pragma: no cover - compiled
    """(length, mean altitude, slope flag b_i, horizontal length) of the leg a→b: φ = atan2(Δz, h)
    outside [φ_min, φ_max], compared as Δz against h·tan φ (no atan2)."""
    dx, dy, dz = bx - ax, by - ay, bz - az
    h = math.sqrt(dx * dx + dy * dy)  # not math.hypot: its overflow care costs ~4× here
    return math.sqrt(h * h + dz ** 2), 0.5 * (az + bz), 1.0 if (dz < h * tan_min or dz > h * tan_max) else 0.0, h


@njit(cache=True, nogil=True, inline="always")
def turn_flag(ax, ay, bx, by, cx, cy, h, cos_turn, turn_possible):  # pragma: no cover - compiled
    """a_i at b between the legs a→b (horizontal length h) and b→c (SPEC §3, C_turn): the heading
    change θ > θ_max ⇔ cos θ < cos θ_max."""
    dx, dy = bx - ax, by - ay
    ex, ey = cx - bx, cy - by
    dot = dx * ex + dy * ey
    return 1.0 if (turn_possible and dot < cos_turn * h * math.sqrt(ex * ex + ey * ey)) else 0.0


@njit(cache=True, nogil=True, inline="always")
def leg_inside(ax, ay, az, bx, by, bz, threats, tcx, tcy, tcz, tr2, tbuf, gx0, gy0, ginv, gnx, gny, gstart, gitems,
               stamp, sid):  # pragma: no cover - compiled
    """Metres of the leg a→b inside the threat spheres (exact, summed over spheres): the spheres in the
    `threat_grid` cells under its bounding box (`stamp` marks those tested for this leg, `sid` unique
    per leg), or, for a leg whose box covers more than a quarter as many cells as there are spheres, every sphere
    (`segment_inside`: the discriminants vectorised; ~4 % faster than the cells for a full-width swarm's legs;
    the two sum a leg's metres in different sphere orders). `tcx`, `tcy`, `tcz`, `tr2` are the centres and squared
    radii."""
    n_threats = threats.shape[0]
    dx, dy, dz = bx - ax, by - ay, bz - az
    total = 0.0
    qa = dx * dx + dy * dy + dz * dz
    if n_threats == 0 or not qa > 0.0:
        return total
    seg = math.sqrt(qa)
    i0 = max(int(math.floor((min(ax, bx) - gx0) * ginv)), 0)
    i1 = min(int(math.floor((max(ax, bx) - gx0) * ginv)), gnx - 1)
    j0 = max(int(math.floor((min(ay, by) - gy0) * ginv)), 0)
    j1 = min(int(math.floor((max(ay, by) - gy0) * ginv)), gny - 1)
    if i0 > i1 or j0 > j1:
        return total
    if 4 * (i1 - i0 + 1) * (j1 - j0 + 1) > n_threats:  # a long leg: every sphere (vectorised, cheaper there)
        return segment_inside(ax, ay, az, bx, by, bz, tcx, tcy, tcz, tr2, tbuf)
    for j in range(j0, j1 + 1):
        # The items of cells (j, i0) … (j, i1) lie side by side in `gitems`: one run per row of the box, in the
        # order cell by cell would visit them, without a bound per cell (most of the box's cells are empty).
        for q in range(gstart[j * gnx + i0], gstart[j * gnx + i1 + 1]):
            k = gitems[q]
            if stamp[k] != sid:
                stamp[k] = sid
                total += _sphere_inside(ax, ay, az, dx, dy, dz, qa, seg, threats[k, 0], threats[k, 1],
                                        threats[k, 2], threats[k, 3])
    return total


@njit(cache=True, nogil=True, inline="always")
def dividing_point(ax, ay, az, bx, by, bz, f, mx0, my0, mstep, map_rows, map_cols):  # pragma: no cover - compiled
    """The dividing point a + f·(b − a) of a leg: its map cell (j, i) and fractions (fv, fu) (`map_cell`, j = −1
    off the map) and its altitude."""
    px, py = ax + f * (bx - ax), ay + f * (by - ay)
    pz = az + f * (bz - az)
    j, i, fv, fu = map_cell(px, py, mx0, my0, mstep, map_rows, map_cols)
    return j, i, fv, fu, pz


@njit(cache=True, nogil=True, inline="always")
def leg_under(ax, ay, az, bx, by, bz, nd, fk, clearance, cmap, rmap, mx0, my0, mstep, zf, rows, cols,
              zb):  # pragma: no cover - compiled
    """u_i of one leg: its dividing points at or under terrain + clearance (`ground_at`'s arithmetic; `zb`:
    `kernel_terrain`'s bounds, which decide most points without a read). `fk[k]` = k / nd (`Problem.fk`: the
    same bits as the division, ~6 % of the kernels' time saved by not dividing per point)."""
    map_rows, map_cols = cmap.shape
    u = 0.0
    for kk in range(1, nd + 1):
        j, i, fv, fu, pz = dividing_point(ax, ay, az, bx, by, bz, fk[kk], mx0, my0, mstep, map_rows, map_cols)
        if j < 0:
            u += 1.0
            continue
        if pz > zb[j, i, 0] + clearance:
            continue
        if pz <= zb[j, i, 1] + clearance:
            u += 1.0
            continue
        u += read_under(j, i, fv, fu, pz, clearance, cmap, rmap, zf, rows, cols)
    return u


@njit(cache=True, nogil=True, inline="always")
def read_under(j, i, fv, fu, pz, clearance, cmap, rmap, zf, rows, cols):  # pragma: no cover - compiled
    """1.0 where a dividing point (altitude `pz`, at fractions (fv, fu) of map cell (j, i)) is at or under the
    DEM's ground + clearance or off the DEM, else 0.0: `ground_at`'s arithmetic."""
    r0, c0, fr, fc = cell_pixel(j, i, fv, fu, cmap, rmap, rows, cols)
    if r0 < 0:
        return 1.0
    w = r0 * cols + c0
    top = zf[w] + fc * (zf[w + 1] - zf[w])
    bot = zf[w + cols] + fc * (zf[w + cols + 1] - zf[w + cols])
    g = top + fr * (bot - top)
    return 0.0 if pz > g + clearance else 1.0


HELD_READS = 1024  # dividing points `leg_under_held` holds for `read_held` before they are read


@njit(cache=True, nogil=True)
def held_reads(nd):  # pragma: no cover - compiled
    """Scratch for `leg_under_held`: (p, s, j, i) and (fv, fu, pz) of up to HELD_READS + nd points."""
    return np.empty((HELD_READS + nd, 4), dtype=np.int64), np.empty((HELD_READS + nd, 3))


@njit(cache=True, nogil=True, inline="always")
def leg_under_held(ax, ay, az, bx, by, bz, nd, fk, clearance, map_rows, map_cols, mx0, my0, mstep, zb, p, s,
                   held_i, held_f, n):  # pragma: no cover - compiled
    """`leg_under` of leg (p, s) with its DEM reads held back: the points `zb`'s bounds decide are counted
    without a branch on the bound, and the rest are written to rows n, n + 1, … of `held_i` (p, s, j, i) and
    `held_f` (fv, fu, pz) for `read_held` to add. Returns (u of the decided points, the new n).

    Why: branching on each bound's verdict (three ways, ~73 / 16 / 10 % of a case III swarm's points) is a
    guess the CPU misses often, and every miss waits for the bound's load; a read's two dependent gathers (the
    frame→pixel map, then the DEM, both beyond L2) then stall the legs after it. Decided without a branch and
    read in batches, with no branch from one read to the next, a case III full-swarm evaluation runs 1.28×
    faster on the full-width swarm, 1.11× at spread 0.2 (docs/performance.md). The count is `leg_under`'s:
    u is a sum of ones, so the order the reads are added in does not change it."""
    u = 0.0
    for kk in range(1, nd + 1):
        j, i, fv, fu, pz = dividing_point(ax, ay, az, bx, by, bz, fk[kk], mx0, my0, mstep, map_rows, map_cols)
        if j < 0:
            u += 1.0
            continue
        clear = pz > zb[j, i, 0] + clearance
        low = pz <= zb[j, i, 1] + clearance
        u += 1.0 if (low and not clear) else 0.0
        held_i[n, 0] = p
        held_i[n, 1] = s
        held_i[n, 2] = j
        held_i[n, 3] = i
        held_f[n, 0] = fv
        held_f[n, 1] = fu
        held_f[n, 2] = pz
        n += 0 if (clear or low) else 1
    return u, n


@njit(cache=True, nogil=True, inline="always")
def read_held(n, held_i, held_f, under, clearance, cmap, rmap, zf, rows, cols):  # pragma: no cover - compiled
    """The DEM reads `leg_under_held` held back, each point's verdict added to its leg's `under[p, s]`."""
    for q in range(n):
        under[held_i[q, 0], held_i[q, 1]] += read_under(held_i[q, 2], held_i[q, 3], held_f[q, 0], held_f[q, 1],
                                                        held_f[q, 2], clearance, cmap, rmap, zf, rows, cols)


@njit(cache=True, nogil=True)
def threat_scratch(threats):  # pragma: no cover - compiled
    """What `leg_inside` needs beside the spheres, for a `jit.hot` body: `stamp` (−1), the centres x, y, z
    and squared radii as contiguous columns, and `tbuf` (one float per sphere)."""
    return (np.full(threats.shape[0], -1, dtype=np.int64), threats[:, 0].copy(), threats[:, 1].copy(),
            threats[:, 2].copy(), threats[:, 3] * threats[:, 3], np.empty(threats.shape[0]))


@njit(cache=True, nogil=True)
def _segment_kernel(pts, threats, gx0, gy0, ginv, gnx, gny, gstart, gitems, nd, fk, clearance, phi_min, phi_max,
                    max_turn, cmap, rmap, mx0, my0, mstep, z, zb, known, known_inside, known_under,
                    length, alt, inside, under, slope, turn):  # pragma: no cover - compiled
    """`_segment_body` with its scratch."""
    _segment_body(pts, threats, *threat_scratch(threats), gx0, gy0, ginv, gnx, gny, gstart, gitems, nd, fk, clearance,
                  phi_min, phi_max, max_turn, cmap, rmap, mx0, my0, mstep, z, z.ravel(), zb, known, known_inside,
                  known_under, length, alt, inside, under, slope, turn, *held_reads(nd))


@hot(error_model="numpy")
def _segment_body(pts, threats, stamp, tcx, tcy, tcz, tr2, tbuf, gx0, gy0, ginv, gnx, gny, gstart, gitems, nd, fk,
                  clearance, phi_min, phi_max, max_turn, cmap, rmap, mx0, my0, mstep, z, zf, zb, known, known_inside,
                  known_under, length, alt, inside, under, slope, turn, held_i, held_f):  # pragma: no cover - compiled
    """Every segment of every route: length, mean altitude, length inside threats (exact, spheres
    culled by `threat_grid`), dividing points at or below terrain + clearance (u_i), the slope flag
    (b_i), and the turn flag at every interior waypoint (a_i).

    The terrain test is `leg_under`'s (the arithmetic of `ground_at`), with the points its bounds leave open
    held and read in batches of HELD_READS (`leg_under_held`, `read_held`; an earlier two-pass form that stored
    every point's DEM cell first and decided by branches was 0–8 % slower than leg by leg). Where
    `known[p, s]` (shape (m, nseg), or (0, 0) for none) the threat and terrain figures are copied from
    `known_inside` / `known_under` instead: a segment whose two endpoints are unchanged keeps its figures."""
    m, npts, _ = pts.shape
    use_known = known.shape[0] > 0
    nseg = npts - 1
    rows, cols = z.shape
    map_rows, map_cols = cmap.shape
    tan_min, tan_max = math.tan(phi_min), math.tan(phi_max)
    cos_turn = math.cos(max_turn)
    turn_possible = max_turn < math.pi
    cap_held = held_i.shape[0] - nd  # room for one more leg's points
    n_held = 0
    for p in range(m):
        for s in range(nseg):
            ax, ay, az = pts[p, s, 0], pts[p, s, 1], pts[p, s, 2]
            bx, by, bz = pts[p, s + 1, 0], pts[p, s + 1, 1], pts[p, s + 1, 2]
            length[p, s], alt[p, s], slope[p, s], h = leg_figures(ax, ay, az, bx, by, bz, tan_min, tan_max)
            if s < nseg - 1:
                turn[p, s] = turn_flag(ax, ay, bx, by, pts[p, s + 2, 0], pts[p, s + 2, 1], h, cos_turn, turn_possible)
            if use_known and known[p, s]:
                inside[p, s] = known_inside[p, s]
                under[p, s] = known_under[p, s]
                continue
            inside[p, s] = leg_inside(ax, ay, az, bx, by, bz, threats, tcx, tcy, tcz, tr2, tbuf, gx0, gy0, ginv, gnx,
                                      gny, gstart, gitems, stamp, p * nseg + s)
            # Terrain: each dividing point D_k (4) above its map cell's highest ground + clearance (`zb[..., 0]`) is
            # clear without a read, one at or below its lowest (`zb[..., 1]`) under; the rest are held and read
            # from the DEM in a batch (`ground_at`'s arithmetic). Outside the DEM or on nodata counts as under
            # (C_collision).
            under[p, s], n_held = leg_under_held(ax, ay, az, bx, by, bz, nd, fk, clearance, map_rows, map_cols, mx0,
                                                 my0, mstep, zb, p, s, held_i, held_f, n_held)
            if n_held > cap_held:
                read_held(n_held, held_i, held_f, under, clearance, cmap, rmap, zf, rows, cols)
                n_held = 0
    read_held(n_held, held_i, held_f, under, clearance, cmap, rmap, zf, rows, cols)


@njit(cache=True, nogil=True)
def _set_in_kernel(x, base, mask, x_inside, x_under, b_inside, b_under, start, goal, members, b, to_beat, screen,
                   threats, gx0, gy0, ginv, gnx, gny, gstart, gitems, nd, fk, clearance, phi_min, phi_max, max_turn,
                   cmap, rmap, mx0, my0, mstep, z, zb, zradius, zshape, zinc, zfloor, zceil, zcircle, zbbox,
                   zstart, zvx, zvy, direct_m, z_min, z_max, threat_norm, threat_penalty, threat_weight, pe,
                   out, j_inside, j_under, counts):  # pragma: no cover - compiled
    """`_set_in_body` with its scratch."""
    nw = x.shape[1]
    _set_in_body(x, base, mask, x_inside, x_under, b_inside, b_under, start, goal, members, b, to_beat, screen,
                 threats, gx0, gy0, ginv, gnx, gny, gstart, gitems, nd, fk, clearance, phi_min, phi_max, max_turn,
                 cmap, rmap, mx0, my0, mstep, z, zb, zradius, zshape, zinc, zfloor, zceil, zcircle, zbbox,
                 zstart, zvx, zvy, direct_m, z_min, z_max, threat_norm, threat_penalty, threat_weight, pe,
                 out, j_inside, j_under, counts,
                 *threat_scratch(threats), np.empty(zvx.shape[0] + 2), z.ravel(), np.empty((nw + 2, 3)),
                 np.empty(nw + 2, dtype=np.int64), np.empty(nw + 1), np.empty(nw + 1), np.empty(nw + 1),
                 np.empty(nw + 1), np.empty(nw + 1), np.empty(nw + 1), np.zeros(nw + 1, dtype=np.bool_),
                 np.zeros(nw + 1, dtype=np.bool_), np.empty((3, 3)))


@hot(error_model="numpy")
def _set_in_body(x, base, mask, x_inside, x_under, b_inside, b_under, start, goal, members, b, to_beat, screen,
                 threats, gx0, gy0, ginv, gnx, gny, gstart, gitems, nd, fk, clearance, phi_min, phi_max, max_turn,
                 cmap, rmap, mx0, my0, mstep, z, zb, zradius, zshape, zinc, zfloor, zceil, zcircle, zbbox,
                 zstart, zvx, zvy, direct_m, z_min, z_max, threat_norm, threat_penalty, threat_weight, pe,
                 out, j_inside, j_under, counts, stamp, tcx, tcy, tcz, tr2,
                 tbuf, zbuf, zf, pts, src, f_len, f_alt, f_slope, f_h, f_in, f_un, junction, lazy,
                 xp):  # pragma: no cover - compiled
    """`Problem.set_in_costs`. The figures of every segment and waypoint of a window come from the same
    helpers as `_segment_kernel`'s and the sums run in `_group_kernel`'s order, so a cost is the one
    `group_costs(metrics(hybrid))` gives, bit for bit (tested)."""
    rows_n, nw, _ = x.shape
    one_base = base.shape[0] == 1
    n_zones = zshape.shape[0]
    rows, cols = z.shape
    tan_min, tan_max = math.tan(phi_min), math.tan(phi_max)
    cos_turn = math.cos(max_turn)
    turn_possible = max_turn < math.pi
    zr = z_max - z_min
    sid = 0
    for r in range(rows_n):
        br = 0 if one_base else r
        for mi in range(members.shape[0]):
            j = members[mi]
            first, last, lo, hi = group_window(j, b, nw)
            any_x = False
            for k in range(lo, hi + 1):
                if k == 0 or k == nw + 1:
                    src[k] = -1
                    for c in range(3):
                        pts[k, c] = start[c] if k == 0 else goal[c]
                    continue
                use_x = mask[r, k - 1] and first <= k <= last
                src[k] = 1 if use_x else 0
                any_x = any_x or use_x
                for c in range(3):
                    pts[k, c] = x[r, k - 1, c] if use_x else base[br, k - 1, c]
            if not any_x:  # the group is base's own: nothing to try
                out[r, mi] = np.inf
                continue
            sl = 0.0
            sa = 0.0
            st = 0.0
            su = 0.0
            sb = 0.0
            for s in range(lo, hi):
                f_len[s], f_alt[s], f_slope[s], f_h[s] = leg_figures(pts[s, 0], pts[s, 1], pts[s, 2], pts[s + 1, 0],
                                                                     pts[s + 1, 1], pts[s + 1, 2], tan_min, tan_max)
                a_, b_ = src[s], src[s + 1]
                junction[s] = a_ >= 0 and b_ >= 0 and a_ != b_
                lazy[s] = False
                if junction[s]:
                    f_in[s] = 0.0  # the bound: taken clear
                    f_un[s] = 0.0
                elif max(a_, b_) == 1:
                    if math.isnan(x_inside[r, s]) or math.isnan(x_under[r, s]):
                        lazy[s] = True
                        f_in[s] = 0.0  # the bound: taken clear
                        f_un[s] = 0.0
                    else:
                        f_in[s] = x_inside[r, s]
                        f_un[s] = x_under[r, s]
                else:
                    f_in[s] = b_inside[br, s]
                    f_un[s] = b_under[br, s]
                sl += f_len[s]
                sa += f_alt[s]
                st += f_in[s]
                su += f_un[s]
                sb += f_slope[s]
            sturn = 0.0
            for s in range(lo, hi - 1):
                sturn += turn_flag(pts[s, 0], pts[s, 1], pts[s + 1, 0], pts[s + 1, 1], pts[s + 2, 0], pts[s + 2, 1],
                                   f_h[s], cos_turn, turn_possible)
            nseg = hi - lo
            if screen:
                bound = window_cost(sl, sa, st, su, sb, sturn, nseg, direct_m, z_min, zr, threat_norm, nd,
                                    threat_penalty, threat_weight, pe)
                if not bound < to_beat[r, mi]:
                    out[r, mi] = np.inf
                    continue
            # x's legs not measured yet, as `Problem.metrics` measures them on x's own route (kept in x's figures
            # for the other passes, `merged` and `assemble`), each followed by the bound with the legs measured so
            # far (the others still taken clear; summed in the window's order, so that once all are measured it
            # is the bound measuring every leg of the swarm first gives): the candidate stops where it cannot win,
            # and the same junctions are measured, the same counts.
            skip = False
            for s in range(lo, hi):
                if not lazy[s]:
                    continue
                ax, ay, az = pts[s, 0], pts[s, 1], pts[s, 2]
                bx, by, bz = pts[s + 1, 0], pts[s + 1, 1], pts[s + 1, 2]
                v = leg_inside(ax, ay, az, bx, by, bz, threats, tcx, tcy, tcz, tr2, tbuf, gx0, gy0, ginv, gnx, gny,
                               gstart, gitems, stamp, sid)
                sid += 1
                if n_zones > 0:  # the chord at its far corner turns toward x's next point, not the hybrid's
                    n_xp = 3 if s + 2 <= nw + 1 else 2
                    for k in range(n_xp):
                        q = s + k
                        for c in range(3):
                            xp[k, c] = start[c] if q == 0 else (goal[c] if q == nw + 1 else x[r, q - 1, c])
                    leg, chord = leg_penetration(xp[:n_xp], 0, zradius, zshape, zinc, zfloor, zceil, zcircle, zbbox,
                                                 zstart, zvx, zvy, zbuf)
                    v += leg
                    v += chord
                f_in[s] = v
                f_un[s] = leg_under(ax, ay, az, bx, by, bz, nd, fk, clearance, cmap, rmap, mx0, my0, mstep, zf, rows,
                                    cols, zb)
                x_inside[r, s] = f_in[s]
                x_under[r, s] = f_un[s]
                if screen:
                    st = 0.0
                    su = 0.0
                    for q in range(lo, hi):
                        st += f_in[q]
                        su += f_un[q]
                    bound = window_cost(sl, sa, st, su, sb, sturn, nseg, direct_m, z_min, zr, threat_norm, nd,
                                        threat_penalty, threat_weight, pe)
                    if not bound < to_beat[r, mi]:
                        skip = True
                        break
            if skip:
                out[r, mi] = np.inf
                continue
            st = 0.0
            su = 0.0
            for s in range(lo, hi):
                if junction[s]:
                    ax, ay, az = pts[s, 0], pts[s, 1], pts[s, 2]
                    bx, by, bz = pts[s + 1, 0], pts[s + 1, 1], pts[s + 1, 2]
                    v = leg_inside(ax, ay, az, bx, by, bz, threats, tcx, tcy, tcz, tr2, tbuf, gx0, gy0, ginv, gnx,
                                   gny, gstart, gitems, stamp, sid)
                    sid += 1
                    if n_zones > 0:  # no-fly / keep-in zones count as threats (`Problem.metrics`)
                        leg, chord = leg_penetration(pts[:hi + 1], s, zradius, zshape, zinc, zfloor, zceil, zcircle,
                                                     zbbox, zstart, zvx, zvy, zbuf)
                        v += leg
                        v += chord
                    f_in[s] = v
                    f_un[s] = leg_under(ax, ay, az, bx, by, bz, nd, fk, clearance, cmap, rmap, mx0, my0, mstep, zf,
                                        rows, cols, zb)
                    j_inside[r, s] = f_in[s]
                    j_under[r, s] = f_un[s]
                    counts[r] += 1
                st += f_in[s]
                su += f_un[s]
            out[r, mi] = window_cost(sl, sa, st, su, sb, sturn, nseg, direct_m, z_min, zr, threat_norm, nd,
                                     threat_penalty, threat_weight, pe)
