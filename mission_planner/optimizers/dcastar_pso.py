"""DCA*PSO (C. Huang 2021): PSO with a dynamic divide-and-conquer gbest and an A* particle.

SPEC.md §4–5. Choices where the paper is silent or ambiguous (kept here, in one place):
- Velocities start at zero and are clamped to ±vmax_frac × (upper − lower) per coordinate.
- The dynamic group count (22) starts at g0 = ceil(Nw/3); "the best group cost improved" means
  F(gbest_DC) fell this iteration; then g ← round(N(g, sigma²)), else g ← randint(groups_min,
  groups_max); always clamped to [groups_min, groups_max] ⊆ [1, Nw]. Defaults sigma = 1,
  groups_min = 1, groups_max = Nw.
- Only the m − 1 swarm particles move by (18); the m-th (A*) particle is rebuilt every iteration
  from the j-th waypoints of the m − 1 particles (23)–(35) and competes for gbest. Its last layer
  also scores the final segment to T (turn, slope, threats, terrain).
- Group-wise pbest (§4): "the window uses that particle's neighbouring waypoints" is read as the
  neighbours the group would join: the offspring's group is scored set into its pbest
  (`pbest_context`; false scores it inside the offspring itself).
- gbest_DC (19)–(20): each group's F_g is likewise scored in the context it joins: pass by pass
  (alternate groups), every candidate group is set into the route assembled so far, starting from
  the previous gbest, and the lowest F_g is kept (`gbest_context`; false concatenates the groups
  with the lowest F_g in their own particles). The candidates are the personal bests and, with
  `dc_swarm`, the particles' current positions too.
- Comparisons (pbest, groups, gbest) are feasibility first (`base.rank`): a threat penetration,
  which F (11) weighs without a penalty constant, counts as a violation like C_collision, C_turn and
  C_slope do; inside threats the group comparisons weigh J_threat by `threat_weight`, so that a
  group leaving a threat beats a shorter one inside it; the A* particle pays C for entering a
  threat or the terrain. F and the reported costs are unchanged. `feasibility_first=false` compares
  by F alone, as the paper writes it.
- Beyond the paper: repaired copies of the previous gbest (`dc_repair`, see `_repairs`) join the
  gbest_DC candidates and compete for gbest whole: smoothed ones, which remove an isolated sharp
  turn, one with waypoints pushed out of the threats they sit in, and one with waypoints raised to
  the climb/dive limits. Without them, case III (Nw = 100) often ended one turn or one threat short
  of feasible, and cases I–II at Nw = 20–25 one steep leg short. While gbest is infeasible,
  `dc_detour` adds copies that change a whole stretch (`_detours`): round the threats it passes
  through (a stretch squeezed between overlapping spheres cannot be pushed out one sphere at a
  time) and straight through its sharp turns (a route doubling back survives smoothing). Case III
  at m = 200, Nd = 5, seeds 0–39: 19 runs feasible without them (the others inside threats, most in
  the cluster of spheres 7, 12 and 26), 40 with them; at m = 100, seeds 0–29: 19 and 29.
- gbest also takes the best personal best (`pbest_to_gbest`), not only gbest_DC and the A* route.
- `dc=false` falls back to whole-particle pbests and gbest = best pbest; `astar=false` drops the
  A* particle (the m-th particle then moves like the others).
- `evaluations` counts full-route evaluations; a hybrid route whose segments are mostly reused from
  routes already measured counts as the share of its segments measured anew. A candidate group
  whose F_g cannot beat the one it would replace (a lower bound: its new junction segments taken as
  clear of threats and terrain) is not measured at all (`_Groups.screened_costs`): the same groups
  win as when every candidate is measured (test_cost), for 40–45 % fewer evaluations.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from mission_planner.airspace import leg_penetration, segment_penetration
from mission_planner.cost import (
    PE,
    SegmentMetrics,
    _group_kernel,
    _segment_body,
    _set_in_body,
    group_slices,
    held_reads,
    leg_under,
    reuse_from,
    segment_inside,
    threat_arrays,
    threat_scratch,
)
from mission_planner.jit import hot, njit
from mission_planner.optimizers.base import INFEASIBLE_RANK, OptimizerResult, Tracker, rank
from mission_planner.optimizers.params import check_params

SCREEN = True  # candidate groups that cannot win are not measured (`_Groups.screened_costs`)


class DCAStarPSO:
    name = "dcastar-pso"
    defaults = {"w": 0.73, "c1": 1.5, "c2": 1.5, "dc": True, "astar": True, "vmax_frac": 0.1,
                "sigma": 1.0, "groups_min": 1, "groups_max": 0, "g0": 0, "init_spread": 1.0,
                "feasibility_first": True, "threat_weight": 50.0, "pbest_context": True,
                "gbest_context": True, "dc_swarm": True, "dc_repair": True, "dc_detour": True, "pbest_to_gbest": True}

    def run(self, problem, rng: np.random.Generator, iterations: int, particles: int, seed: int | None = None,
            callback=None, termination=None, **params) -> OptimizerResult:
        p = check_params(self.name, self.defaults, params)
        nw = problem.n_waypoints
        gmax = int(p["groups_max"]) or nw
        gmin = max(1, min(int(p["groups_min"]), gmax))
        g = int(p["g0"]) or max(gmin, min(gmax, math.ceil(nw / 3)))
        use_dc, use_astar = bool(p["dc"]), bool(p["astar"])
        ff = bool(p["feasibility_first"])
        tr = Tracker(problem, self.name, seed, p, feasibility_first=ff, termination=termination)
        ctx = _Groups(problem, tr, INFEASIBLE_RANK if ff else 0.0, float(p["threat_weight"]) if ff else 0.0)
        m_swarm = particles - 1 if use_astar else particles

        x = problem.initial_swarm(m_swarm, rng, spread=p["init_spread"])  # (36)–(37)
        vmax = p["vmax_frac"] * (problem.upper - problem.lower)
        v = np.zeros_like(x)
        pbest = x.copy()
        mt = mt_x = problem.metrics(pbest)
        f_pbest, feas = problem.evaluate_from(mt)
        tr.evaluations += m_swarm
        tr.offer(pbest, f_pbest, feas)
        f_dc_prev = np.inf
        if use_astar:
            self._astar_step(problem, x, tr, ff)

        for it in tr.iterations(iterations, first=0):
            if it > 0:
                r1 = rng.random(x.shape)
                r2 = rng.random(x.shape)
                v, x = _moved(v, x, pbest, tr.best_route, r1, r2, p["w"], p["c1"], p["c2"], vmax, problem.lower,
                              problem.upper)  # (18), clamped to ±vmax and to the flight space (2)
                tr.evaluations += m_swarm
                if use_dc:
                    slices = group_slices(nw, g)
                    in_context = bool(p["pbest_context"])
                    # Scored in context, x's legs are measured only where a group could win (`_unmeasured`).
                    mt_x = problem.metrics(x, _unmeasured(len(x), nw) if in_context else None)
                    pbest, mt, mask = _pbest_by_groups(ctx, x, mt_x, pbest, mt, slices, g, in_context)
                    f_pbest, feas = problem.evaluate_from(mt)
                    if p["pbest_to_gbest"]:
                        tr.offer(pbest, f_pbest, feas)
                else:
                    mt_x = problem.metrics(x)
                    f_x, feas_x = problem.evaluate_from(mt_x)
                    better = ctx.rank(f_x, feas_x) < ctx.rank(f_pbest, feas)
                    pbest[better] = x[better]
                    f_pbest = np.where(better, f_x, f_pbest)
                    feas = np.where(better, feas_x, feas)
                    mt = _where_rows(better, mt_x, mt)
                    tr.offer(pbest, f_pbest, feas)
                if use_astar:
                    self._astar_step(problem, x, tr, ff)
            if use_dc:
                dc_route, mt_dc = _gbest_dc(problem, ctx, tr, p, pbest, mt, x, mt_x, mask if it > 0 else None,
                                            group_slices(nw, g), g)
                f_dc, feas_dc = problem.evaluate_from(mt_dc)
                tr.evaluations += 1
                tr.offer(dc_route[None], f_dc, feas_dc)
                # (22) dynamic group count
                if f_dc[0] < f_dc_prev:
                    g = int(round(rng.normal(g, p["sigma"])))
                else:
                    g = int(rng.integers(gmin, gmax + 1))
                g = max(gmin, min(gmax, g))
                f_dc_prev = min(f_dc_prev, float(f_dc[0]))
            tr.end_iteration()
            if callback is not None:
                callback(it, tr)
        return tr.result()

    @staticmethod
    def _astar_step(problem, x: np.ndarray, tr: Tracker, hard: bool = True) -> None:
        route = astar_route(problem, x, hard)
        f, feas = problem.evaluate(route[None])
        tr.evaluations += 1 + len(x)  # the layer-by-layer candidate scoring costs about one swarm pass
        tr.offer(route[None], f, feas)


class _Groups:
    """Group scoring (21) with the feasibility-first penalties, reusing segments already measured."""

    def __init__(self, problem, tracker: Tracker, threat_penalty: float, threat_weight: float):
        self.problem = problem
        self.tracker = tracker
        self.tp = threat_penalty
        self.tw = threat_weight

    def rank(self, f, feasible):
        return rank(f, feasible) if self.tp > 0 else f

    def costs(self, routes, g, mt):
        return self.problem.group_costs(routes, g, mt, threat_penalty=self.tp, threat_weight=self.tw)

    def measure(self, hybrid, from_other, mt_base, mt_other):
        """Metrics of hybrid routes: only the segments joining the two sources are measured anew."""
        known = reuse_from(from_other, mt_base, mt_other)
        self.tracker.evaluations += int((~known[0]).sum()) / known[0].shape[1]
        return self.problem.metrics(hybrid, known)

    def screened_costs(self, mask, x, base, figs_base, figs_x, g, members, to_beat, junctions: bool = True):
        """F_g of the groups `members` of x set into `base` (`Problem.set_in_costs`: `mask` (rows, Nw)
        marks x's waypoints, `figs_base` / `figs_x` the two sources' (inside, under) per segment),
        measured only where the window's bound is below `to_beat` (rows, members), elsewhere inf (with
        `SCREEN`; the same groups win either way). Also the junctions' threat and terrain figures."""
        costs, j_in, j_un, measured = self.problem.set_in_costs(x, base, mask, figs_x, figs_base, g, members, to_beat,
                                                                self.tp, self.tw, screen=SCREEN, junctions=junctions)
        self.tracker.evaluations += measured / (x.shape[1] + 1)
        return costs, j_in, j_un

    def set_into(self, x, mt_x, base, mt_base, slices, g, gp):
        """F_g of each group of x set into `base` (row by row), where it can beat base's own F_g
        `gp`: a group whose bound is not below it is not measured and gets inf (`screened_costs`).
        Alternate groups go in per pass, so every window's neighbours are base's (three passes for
        single-waypoint groups). Also returns the passes' threat and terrain figures (pass, row,
        segment) for `merged`."""
        period = _period(slices)
        passes = min(period, len(slices))
        out = np.empty((x.shape[0], len(slices)))
        figs = np.empty((2, passes) + mt_base.inside.shape)
        phase_of = _group_of(slices, x.shape[1]) % period  # each waypoint's pass
        pr = self.problem
        units = x.shape[0] * x.shape[1] * pr.divisions / period  # a pass's, as `set_in_costs` counts them
        if not pr.threaded("set_in", units):  # every pass in one compiled call, timed for the next decision
            t = time.perf_counter()
            measured = np.zeros(passes)
            _set_into_kernel(np.ascontiguousarray(x, dtype=np.float64), np.ascontiguousarray(base, dtype=np.float64),
                             mt_x.inside, mt_x.under, mt_base.inside, mt_base.under, phase_of.astype(np.int64), period,
                             len(slices), int(math.ceil(x.shape[1] / g)), np.ascontiguousarray(gp, dtype=np.float64),
                             *self._constants(), out, figs, measured)
            self._count_passes(measured, x.shape[1])
            pr.timed("set_in", units * passes, time.perf_counter() - t)
            return out, figs
        for phase in range(passes):
            mask = np.empty(x.shape[:2], dtype=bool)
            mask[...] = phase_of == phase  # this pass's groups' waypoints, every row
            members = np.arange(phase, len(slices), period)
            out[:, members], figs[0, phase], figs[1, phase] = self.screened_costs(
                mask, x, base, (mt_base.inside, mt_base.under), (mt_x.inside, mt_x.under), g, members,
                gp[:, members])
        return out, figs

    def merged(self, routes, from_x, mt_base, mt_x, figs, slices):
        """Metrics of routes mixing base's and x's groups (`from_x` per waypoint) without measuring a
        segment anew: a segment inside one source is that source's, and a junction between an x
        group and a base group was measured in the `set_into` pass that set that x group in."""
        m, nw = from_x.shape
        known = np.empty((m, nw + 1), dtype=np.bool_)
        inside_k = np.empty((m, nw + 1))
        under_k = np.empty((m, nw + 1))
        phase_of = (_group_of(slices, nw) % _period(slices)).astype(np.int64)
        _merged_kernel(np.ascontiguousarray(from_x, dtype=np.bool_), mt_base.inside, mt_base.under, mt_x.inside,
                       mt_x.under, figs, phase_of, known, inside_k, under_k)
        # A leg of x not measured yet (`_unmeasured`: between two kept groups) is measured here.
        return self.problem.metrics(routes, (known, inside_k, under_k))

    def assemble(self, pool, inside, under, gbest, slices, g, fresh=None):
        """gbest_DC in context: pass by pass, every candidate group of `pool` is set into the route
        assembled so far (starting from gbest) and the group with the lowest F_g is kept. `inside`
        and `under` are the pool's threat and terrain figures (rows, segments); `fresh` (pool rows ×
        waypoints, bool) marks the candidates that are not repeats of another row's. A candidate
        whose bound is not below the route's own F_g there is not measured (`screened_costs`): the
        same group wins as when every candidate is measured. Returns the route and its metrics (those
        of the last pass where it took no group)."""
        route = gbest.copy()
        n, nw = pool.shape[:2]
        group_of = _group_of(slices, nw)
        period = _period(slices)
        units = n * nw * self.problem.divisions / period
        if not self.problem.threaded("assemble", units):  # one compiled call, timed for the next decision
            t = time.perf_counter()
            done = self._assembled(pool, inside, under, route, group_of, period, len(slices), g, fresh)
            self.problem.timed("assemble", units, time.perf_counter() - t)
            return done
        starts = np.array([sl.start for sl in slices])
        mt_route = own = None
        for phase in range(min(period, len(slices))):
            members = np.arange(phase, len(slices), period)
            in_pass = (group_of % period) == phase  # waypoints of this pass's groups
            mask = np.broadcast_to(in_pass, (n, nw)) if fresh is None else fresh & in_pass
            if mt_route is None:  # the first pass, or the last one changed the route
                mt_route = self.problem.metrics(route[None])
                own = self.costs(route[None], g, mt_route)[0]
            keep = own[members]
            # Every row beats the route's own F_g (one row, broadcast by `set_in_costs`); a repeated
            # candidate is not tried (−inf).
            to_beat = keep[None] if fresh is None else np.where(fresh[:, starts[members]], keep, -np.inf)
            costs = self.screened_costs(mask, pool, route[None], (mt_route.inside, mt_route.under), (inside, under), g,
                                        members, to_beat, junctions=False)[0]
            costs = np.concatenate([keep[None], costs])
            best = np.argmin(costs, axis=0)  # row 0 (keep) or 1 + the pool row
            take = best > 0
            if take.any():
                taken = np.zeros(len(slices), dtype=bool)
                taken[members[take]] = True
                keep_wp = in_pass & taken[group_of]
                row_of = np.zeros(len(slices), dtype=np.intp)
                row_of[members[take]] = best[take] - 1
                wp = np.nonzero(keep_wp)[0]
                route[wp] = pool[row_of[group_of[wp]], wp]
                mt_route = None
        return route, (self.problem.metrics(route[None]) if mt_route is None else mt_route)

    def _assembled(self, pool, inside, under, route, group_of, period, n_groups, g, fresh):
        """`assemble` in one compiled call (`_assemble_kernel`: the same passes, bounds, measurements and
        choices, without ~15 numpy calls a pass between the kernels): where the set-in runs on one thread
        anyway. The route is changed in place; returns it and its metrics."""
        nw = pool.shape[1]
        out = (np.empty((1, nw + 1)), np.empty((1, nw + 1)), np.empty((1, nw + 1)), np.empty((1, nw + 1)),
               np.empty((1, nw + 1)), np.empty((1, nw)))
        measured = np.zeros(min(period, n_groups))
        fresh = np.zeros((0, 0), dtype=np.bool_) if fresh is None else np.ascontiguousarray(fresh, dtype=np.bool_)
        _assemble_kernel(np.ascontiguousarray(pool, dtype=np.float64), inside, under, route, fresh,
                         group_of.astype(np.int64), period, n_groups, int(math.ceil(nw / g)), *self._constants(), *out,
                         measured)
        self._count_passes(measured, nw)
        return route, SegmentMetrics(*out)

    def _constants(self) -> tuple:
        """What the compiled passes (`_set_into_kernel`, `_assemble_kernel`) read of the problem, in their order:
        SCREEN, S and T, the spheres and their grid, the collision test, the terrain, the zones, F_g's
        normalisers and the feasibility-first penalties."""
        pr = self.problem
        zones = pr.zones
        return (SCREEN, pr.start, pr.goal, pr.threats, *pr._tgrid, pr.divisions, pr.fk, pr.clearance_m, pr.phi_min,
                pr.phi_max, pr.max_turn_rad, *pr.terrain_args, pr.ground_bounds,
                pr.turn_radius_m if len(zones) else 0.0, *zones.args(), pr.direct_m, pr.z_min, pr.z_cost_top,
                pr.threat_norm, float(self.tp), float(self.tw), PE)

    def _count_passes(self, measured: np.ndarray, nw: int) -> None:
        """A compiled call's junction legs measured, pass by pass, counted as `screened_costs` counts each pass."""
        for count in measured:
            self.tracker.evaluations += count / (nw + 1)


def _moved(v, x, pbest, gbest, r1, r2, w, c1, c2, vmax, lower, upper) -> tuple[np.ndarray, np.ndarray]:
    """The velocity update (18) clamped to ±vmax and the new positions clamped to the flight space, in one
    compiled pass: numpy's `w * v + c1 * r1 * (pbest - x) + c2 * r2 * (gbest - x)`, `np.clip`, bit for bit
    (the same operations in the same order, element by element), without its eight temporaries."""
    v_new = np.empty_like(v)
    x_new = np.empty_like(x)
    _move_kernel(v, x, pbest, gbest, r1, r2, float(w), float(c1), float(c2), vmax, lower, upper, v_new, x_new)
    return v_new, x_new


@hot()
def _move_kernel(v, x, pbest, gbest, r1, r2, w, c1, c2, vmax, lower, upper, v_new, x_new):  # pragma: no cover
    m, nw, _ = x.shape
    for p in range(m):
        for j in range(nw):
            for c in range(3):
                xv = x[p, j, c]
                vv = w * v[p, j, c] + c1 * r1[p, j, c] * (pbest[p, j, c] - xv) + c2 * r2[p, j, c] * (gbest[j, c] - xv)
                vm = vmax[j, c]
                vv = min(max(vv, -vm), vm)
                v_new[p, j, c] = vv
                x_new[p, j, c] = min(max(xv + vv, lower[j, c]), upper[j, c])


def _unmeasured(m: int, nw: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`known` for `Problem.metrics` of a swarm whose groups are only scored in context (`set_into`, then
    `merged` and `assemble`): every leg's threat and terrain figures taken as known, NaN. The set-in kernel
    bounds a group's F_g with its unmeasured legs taken clear and measures them (on x's own route, kept in
    x's figures) only where that bound can beat the group it would replace; `merged` measures whatever a
    new pbest still lacks (the legs between two kept groups). A measured leg has the figure measuring the
    whole swarm gives, so the costs and the routes are those of measuring every leg; most legs of a
    swarm near its pbests are never measured."""
    nan = np.full((m, nw + 1), np.nan)
    return np.ones((m, nw + 1), dtype=bool), nan, nan


@hot()
def _merged_kernel(from_x, b_in, b_un, x_in, x_un, figs, phase_of, known, inside, under):  # pragma: no cover
    """`_Groups.merged`'s figures in one pass: per leg of each new pbest, a junction between one of x's groups
    and a base group takes the figures of the `set_into` pass that set that x group in (`figs`, (2, passes,
    rows, legs); `phase_of` the pass of each waypoint's group), a leg within x's waypoints (or from S or to T)
    x's, any other base's (`reuse_known`'s rule); `known` is False where they are NaN (not measured yet)."""
    m, nw = from_x.shape
    for p in range(m):
        for s in range(nw + 1):
            a = -1 if s == 0 else (1 if from_x[p, s - 1] else 0)
            b = -1 if s == nw else (1 if from_x[p, s] else 0)
            if a >= 0 and b >= 0 and a != b:
                ph = phase_of[s - 1 if a == 1 else s]  # the waypoint that came from x
                vi, vu = figs[0, ph, p, s], figs[1, ph, p, s]
            elif max(a, b) == 1:
                vi, vu = x_in[p, s], x_un[p, s]
            else:
                vi, vu = b_in[p, s], b_un[p, s]
            inside[p, s] = vi
            under[p, s] = vu
            known[p, s] = not (np.isnan(vi) or np.isnan(vu))


def _group_of(slices: list[slice], nw: int) -> np.ndarray:
    """The group index of every waypoint."""
    group_of = np.empty(nw, dtype=np.intp)
    for j, sl in enumerate(slices):
        group_of[sl] = j
    return group_of


def _repairs(problem, route: np.ndarray, p_profile: bool = True) -> np.ndarray:
    """Repaired copies of a route, candidates for gbest_DC: two smoothed ones (each waypoint moved a
    quarter and half of the way to the midpoint of its neighbours), which remove an isolated sharp
    turn; one with every waypoint that lies within 1.15 × a threat's cross-section radius at its
    altitude pushed horizontally out to that distance from the threat's centre; and (`p_profile`)
    one raised to the climb/dive limits (`_climb_profile`)."""
    pts = problem.full(route[None])[0]
    th = problem.threats
    n_out = 2 + (1 if len(th) else 0) + (1 if p_profile else 0)
    out = np.empty((n_out, len(route), 3))
    _repairs_kernel(pts, th, out)
    if p_profile:
        out[-1] = _climb_profile(problem, pts)
    return problem.clip(out)


@hot()
def _repairs_kernel(pts, th, out):  # pragma: no cover - compiled
    """`_repairs`' smoothed copies (out[0], out[1]) and, with threats, the threat push (out[2]: the deepest
    sphere a waypoint is within 1.15 × the cross-section radius of, the first on a tie, as argmax) in one
    pass, numpy's arithmetic element by element (tested)."""
    nw = pts.shape[0] - 2
    n_th = th.shape[0]
    for i in range(nw):
        for c in range(3):
            w = pts[i + 1, c]
            mid = 0.5 * (pts[i, c] + pts[i + 2, c])
            out[0, i, c] = w + 0.25 * (mid - w)
            out[1, i, c] = w + 0.5 * (mid - w)
    k_out = 2
    if n_th > 0:
        for i in range(nw):
            wx, wy, wz = pts[i + 1, 0], pts[i + 1, 1], pts[i + 1, 2]
            out[k_out, i, 0], out[k_out, i, 1], out[k_out, i, 2] = wx, wy, wz
            best, kb = -np.inf, -1
            for k in range(n_th):
                dx, dy = wx - th[k, 0], wy - th[k, 1]
                dist = math.sqrt(dx * dx + dy * dy)
                dz = wz - th[k, 2]
                r_here = math.sqrt(max(th[k, 3] ** 2 - dz ** 2, 0.0))
                if dist < 1.15 * r_here and r_here - dist > best:
                    best, kb = r_here - dist, k
            if kb >= 0:
                dx, dy = wx - th[kb, 0], wy - th[kb, 1]
                dist = math.sqrt(dx * dx + dy * dy)
                dz = wz - th[kb, 2]
                r_here = math.sqrt(max(th[kb, 3] ** 2 - dz ** 2, 0.0))
                q = max(dist, 1e-9)
                out[k_out, i, 0] = th[kb, 0] + dx / q * (1.15 * r_here)
                out[k_out, i, 1] = th[kb, 1] + dy / q * (1.15 * r_here)


DETOUR_OFFSETS = (0.5, 1.0, 1.6, 2.4)  # `_detours`: lateral shifts, × the deepest entered threat's radius
DETOUR_GAP = 3  # `_detours`: stretches (inside threats, or sharp turns) at most this many legs apart are one
CHORD_SPANS = (1, 2, 3, 5)  # `_detours`: waypoints each side of a sharp turn laid on one straight chord
MAX_STRETCHES = 4  # `_detours`: stretches of each kind repaired per call, the first ones along the route


def _detours(problem, route: np.ndarray) -> np.ndarray:
    """Copies of an infeasible `route` that leave the two violations the swarm most often ends on,
    each a change over a stretch of waypoints that no waypoint-by-waypoint repair (`_repairs`) makes:

    - round the threats it passes through: each stretch of legs inside threat spheres (or zones) is
      shifted sideways, square to the chord from the waypoint before it to the one after, to both
      sides by DETOUR_OFFSETS × the largest radius among the spheres entered, with cosine ramps in and
      out (two ramp lengths). Pushing waypoints out one sphere at a time cannot leave a cluster of
      overlapping spheres, whose joint cross-section closes the gap the route squeezes through; a
      detour round the whole cluster is another route class, which the swarm, started across the
      whole width, has often left by then;
    - through its sharp turns: the waypoints within CHORD_SPANS of a stretch of turns beyond θ_max are
      laid evenly on the straight chord between the waypoints either side. A zigzag (the route
      doubling back for a waypoint or two) survives smoothing, which moves each waypoint towards its
      neighbours' midpoint: the turn moves to the neighbour.

    Then every moved waypoint is raised where the ground under its legs, plus D_safe and the collision
    clearance, is higher, and the route is raised to the climb and dive limits (`_climb_profile`).
    None for a route with neither violation. Shape (k, Nw, 3)."""
    nw = len(route)
    mt = problem.metrics(route[None])
    pts = problem.full(route[None])[0]
    out = []
    # Threat stretches, by segment s (full points s → s + 1, free waypoints s − 1 → s).
    spacing = problem.direct_m / (nw + 1)
    for s0, s1 in _stretches(np.nonzero(mt.inside[0] > 0.0)[0]):
        lo, hi = max(s0 - 1, 0), min(s1, nw - 1)  # free waypoints of the stretch
        r_max = _entered_radius(problem, pts[s0:s1 + 2])
        for ramp_m in (2.0 * r_max, 4.0 * r_max):
            ext = max(2, int(math.ceil(ramp_m / spacing)))
            a, b = max(lo - ext, 0), min(hi + ext, nw - 1)
            chord = pts[b + 2, :2] - pts[a, :2]
            normal = np.array([-chord[1], chord[0]]) / max(float(np.hypot(*chord)), 1e-9)
            idx = np.arange(a, b + 1)
            w = np.ones(len(idx))
            up, down = idx < lo, idx > hi
            w[up] = 0.5 - 0.5 * np.cos(np.pi * (idx[up] - a + 1) / (lo - a + 1))
            w[down] = 0.5 - 0.5 * np.cos(np.pi * (b + 1 - idx[down]) / (b + 1 - hi))
            for side in (1.0, -1.0):
                for k in DETOUR_OFFSETS:
                    r = route.copy()
                    r[idx, :2] += (side * k * r_max) * w[:, None] * normal
                    out.append(r)
    # Turn stretches, by free waypoint (turn_bad[i]: the heading change at free waypoint i).
    for t0, t1 in _stretches(np.nonzero(mt.turn_bad[0] > 0.0)[0]):
        for k in CHORD_SPANS:
            lo, hi = max(t0 - k, 0), min(t1 + k, nw - 1)
            f = np.arange(1, hi - lo + 2)[:, None] / (hi - lo + 2)
            r = route.copy()
            r[lo:hi + 1] = pts[lo] + f * (pts[hi + 2] - pts[lo])  # full points lo and hi + 2: either side
            out.append(r)
    if not out:
        return np.empty((0, nw, 3))
    out = problem.clip(np.array(out))
    idx_all = np.arange(nw)
    for r in out:
        moved = idx_all[np.any(r[:, :2] != route[:, :2], axis=1)]
        _raise_over_ground(problem, r, moved)
        r[:] = _climb_profile(problem, problem.full(r[None])[0])
    return problem.clip(out)


def _stretches(bad: np.ndarray) -> list[tuple[int, int]]:
    """Sorted indices → (first, last) of each run of them at most DETOUR_GAP apart, the first
    MAX_STRETCHES runs."""
    if len(bad) == 0:
        return []
    runs, first = [], int(bad[0])
    for a, b in zip(bad[:-1], bad[1:], strict=True):
        if b - a > DETOUR_GAP:
            runs.append((first, int(a)))
            first = int(b)
    runs.append((first, int(bad[-1])))
    return runs[:MAX_STRETCHES]


def _entered_radius(problem, pts: np.ndarray) -> float:
    """The largest radius among the threat spheres the polyline `pts` enters (the nearest point of
    a leg within the radius); the spheres' mean radius where only zones are entered, and a twentieth
    of |T − S| where there are no spheres."""
    th = problem.threats
    if len(th) == 0:
        return max(problem.direct_m / 20.0, 1.0)
    a, d = pts[:-1, None, :], (pts[1:] - pts[:-1])[:, None, :]
    c = th[None, :, :3]
    t = np.clip(np.sum((c - a) * d, axis=-1) / np.maximum(np.sum(d * d, axis=-1), 1e-12), 0.0, 1.0)
    dist = np.linalg.norm(a + t[..., None] * d - c, axis=-1)
    hit = np.any(dist < th[None, :, 3], axis=0)
    return float(th[hit, 3].max()) if hit.any() else float(th[:, 3].mean())


def _raise_over_ground(problem, r: np.ndarray, moved: np.ndarray, samples: int = 12) -> None:
    """Waypoints `moved` of the route r (in place) raised to the highest ground under their two legs
    (sampled) plus max(D_safe, the collision clearance) and 10 m; never lowered."""
    if len(moved) == 0:
        return
    pts = problem.full(r[None])[0]
    f = np.linspace(0.0, 1.0, samples)[None, :, None]
    lift = max(problem.safe_m, problem.clearance_m) + 10.0
    need = np.full(len(moved), -np.inf)
    for off in (0, 1):  # the leg into waypoint i (full points i → i + 1) and the leg out of it
        a, b = pts[moved + off, :2], pts[moved + off + 1, :2]
        q = a[:, None, :] + f * (b - a)[:, None, :]
        ground = problem.ground(q[..., 0].ravel(), q[..., 1].ravel()).reshape(q.shape[:2])
        need = np.maximum(need, ground.max(axis=1) + lift)
    r[moved, 2] = np.maximum(r[moved, 2], need)


def _climb_profile(problem, pts: np.ndarray) -> np.ndarray:
    """The route with waypoints raised just enough that no leg climbs or dives beyond the limits
    (a forward pass for the dive limit, a backward one for the climb; S and T stay). Raising only
    never takes a dividing point nearer the terrain."""
    z = pts[:, 2].copy()
    # A hair inside the limits, so that rounding does not put a leg just over them.
    tan_dive, tan_climb = 0.999 * math.tan(-problem.phi_min), 0.999 * math.tan(problem.phi_max)
    _raise_to_limits(z, np.ascontiguousarray(pts[:, :2]), tan_dive, tan_climb)
    route = pts[1:-1].copy()
    route[:, 2] = z[1:-1]
    return route


@njit(cache=True, nogil=True)
def _raise_to_limits(z, xy, tan_dive, tan_climb):  # pragma: no cover - compiled
    """`_climb_profile`'s two passes over the route's altitudes z (S .. T, in place; xy its points'
    horizontal positions, the legs' lengths h as `np.hypot` of their differences gives them): forward, no
    dive beyond tan_dive; backward, no climb beyond tan_climb."""
    n = z.shape[0] - 1  # index of T
    h = np.empty(n)
    for i in range(n):
        h[i] = math.hypot(xy[i + 1, 0] - xy[i, 0], xy[i + 1, 1] - xy[i, 1])
    for i in range(n - 1):
        z[i + 1] = max(z[i + 1], z[i] - h[i] * tan_dive)
    for i in range(n - 1, 0, -1):
        z[i] = max(z[i], z[i + 1] - h[i] * tan_climb)


def _period(slices: list[slice]) -> int:
    """Passes needed so that no two groups set in together share a window (windows reach two
    waypoints into the neighbouring groups)."""
    return 1 + math.ceil(2 / (slices[0].stop - slices[0].start))


def _fields(mt: SegmentMetrics) -> list[np.ndarray]:
    return [getattr(mt, f.name) for f in dataclasses.fields(SegmentMetrics)]


def _where_rows(rows: np.ndarray, a: SegmentMetrics, b: SegmentMetrics) -> SegmentMetrics:
    """Per route: a's metrics where `rows`, else b's."""
    return SegmentMetrics(*(np.where(rows[:, None], x, y) for x, y in zip(_fields(a), _fields(b), strict=True)))


def _pbest_by_groups(ctx, x, mt_x, pbest, mt, slices, g: int, in_context: bool):
    """(19): each group of each particle's new position replaces its pbest's group where its F_g is lower
    (scored, with `in_context`, set into the pbest it would join). (pbest, its metrics, the mask of the
    waypoints replaced)."""
    gp = ctx.costs(pbest, g, mt)
    figs = None
    if in_context:
        gx, figs = ctx.set_into(x, mt_x, pbest, mt, slices, g, gp)
    else:
        gx = ctx.costs(x, g, mt_x)
    better = gx < gp  # (m, g): the offspring's group replaces the pbest's group
    mask = better[:, _group_of(slices, x.shape[1])]  # per waypoint: its group's verdict
    pbest = np.where(mask[..., None], x, pbest)
    mt = ctx.merged(pbest, mask, mt, mt_x, figs, slices) if figs is not None else ctx.measure(pbest, mask, mt, mt_x)
    return pbest, mt, mask


def _gbest_dc(problem, ctx, tr, p, pbest, mt, x, mt_x, mask, slices, g: int):
    """(20): gbest_DC, group by group the best candidate. With `gbest_context` the candidates are the
    pbests' groups, the current positions' (`dc_swarm`; `mask` marks those that just became pbest, the
    same candidate twice) and repaired copies of gbest (`dc_repair`), each scored in gbest's context;
    otherwise the lowest-F_g group of any pbest, concatenated, as written. Returns the route and its
    metrics."""
    if not p["gbest_context"]:
        best_rows = np.argmin(ctx.costs(pbest, g, mt), axis=0)
        dc_route = np.empty((problem.n_waypoints, 3))
        for j, sl in enumerate(slices):
            dc_route[sl] = pbest[best_rows[j], sl]
        return dc_route, problem.metrics(dc_route[None])
    parts, fresh = [(pbest, mt)], None
    if p["dc_swarm"] and mask is not None:
        parts.append((x, mt_x))
        fresh = np.concatenate([np.ones_like(mask), ~mask])
    if p["dc_repair"]:
        repaired = _repairs(problem, tr.best_route)
        if p["dc_detour"] and not tr.best_feasible:  # a feasible gbest enters no threat
            repaired = np.concatenate([repaired, _detours(problem, tr.best_route)])
        mt_rep = problem.metrics(repaired)
        parts.append((repaired, mt_rep))
        tr.evaluations += len(repaired)
        tr.offer(repaired, *problem.evaluate_from(mt_rep))  # whole, too: a profile fix spans groups
        if fresh is not None:
            fresh = np.concatenate([fresh, np.ones(repaired.shape[:2], dtype=bool)])
    pool = np.concatenate([r for r, _ in parts])
    inside = np.concatenate([m_.inside for _, m_ in parts])
    under = np.concatenate([m_.under for _, m_ in parts])
    return ctx.assemble(pool, inside, under, tr.best_route, slices, g, fresh)


@njit(cache=True, nogil=True, inline="always")
def _pass_start(phase, n_groups, period, n, members, stamp, beat_buf, cost_buf):  # pragma: no cover - compiled
    """A compiled pass's scratch, set up alike by `_set_into_body` and `_assemble_body`: the pass's member groups
    phase, phase + period, ... into `members`, `stamp` reset (no leg tested yet), and the pass's bars and costs as
    (n, n_mem) C-contiguous views of the flat scratch — `_set_in_body` then gets the same array types from the
    compiled passes as from `Problem.set_in_costs` and compiles once, not twice (a column slice of an (n, m_max)
    array is 'A'-layout; ~15 s of a cold cache's ~75 s). Returns (n_mem, bars, costs)."""
    n_mem = 0
    for j in range(phase, n_groups, period):
        members[n_mem] = j
        n_mem += 1
    for t in range(stamp.shape[0]):
        stamp[t] = -1
    return n_mem, beat_buf[:n * n_mem].reshape((n, n_mem)), cost_buf[:n * n_mem].reshape((n, n_mem))


@njit(cache=True, nogil=True)
def _set_into_kernel(x, base, x_in, x_un, b_in, b_un, phase_of, period, n_groups, b, gp, screen, start, goal, threats,
                     gx0, gy0, ginv, gnx, gny, gstart, gitems, nd, fk, clearance, phi_min, phi_max, max_turn, cmap,
                     rmap, mx0, my0, mstep, z, zb, zradius, zshape, zinc, zfloor, zceil, zcircle, zbbox, zstart, zvx,
                     zvy, direct_m, z_min, z_top, threat_norm, tp, tw, pe, out, figs,
                     measured):  # pragma: no cover - compiled
    """`_set_into_body` with its scratch."""
    n, nw, _ = x.shape
    m_max = (n_groups + period - 1) // period
    _set_into_body(x, base, x_in, x_un, b_in, b_un, phase_of, period, n_groups, b, gp, screen, start, goal, threats,
                   gx0, gy0, ginv, gnx, gny, gstart, gitems, nd, fk, clearance, phi_min, phi_max, max_turn, cmap, rmap,
                   mx0, my0, mstep, z, zb, zradius, zshape, zinc, zfloor, zceil, zcircle, zbbox, zstart, zvx, zvy,
                   direct_m, z_min, z_top, threat_norm, tp, tw, pe, out, figs, measured, *threat_scratch(threats),
                   np.empty(zvx.shape[0] + 2), z.ravel(), np.empty(m_max, dtype=np.int64),
                   np.empty((n, nw), dtype=np.bool_), np.empty(n * m_max), np.empty(n * m_max),
                   np.zeros(n, dtype=np.int64), np.empty((nw + 2, 3)),
                   np.empty(nw + 2, dtype=np.int64), np.empty(nw + 1), np.empty(nw + 1), np.empty(nw + 1),
                   np.empty(nw + 1), np.empty(nw + 1), np.empty(nw + 1), np.zeros(nw + 1, dtype=np.bool_),
                   np.zeros(nw + 1, dtype=np.bool_), np.empty((3, 3)))


@hot()
def _set_into_body(x, base, x_in, x_un, b_in, b_un, phase_of, period, n_groups, b, gp, screen, start, goal, threats,
                   gx0, gy0, ginv, gnx, gny, gstart, gitems, nd, fk, clearance, phi_min, phi_max, max_turn, cmap, rmap,
                   mx0, my0, mstep, z, zb, zradius, zshape, zinc, zfloor, zceil, zcircle, zbbox, zstart, zvx, zvy,
                   direct_m, z_min, z_top, threat_norm, tp, tw, pe, out, figs, measured, stamp, tcx, tcy, tcz, tr2,
                   tbuf, zbuf, zf, members, mask, beat_buf, cost_buf, counts, w_pts, w_src, f_len, f_alt, f_slope, f_h,
                   f_in, f_un, junction, lazy, xp):  # pragma: no cover - compiled
    """`_Groups.set_into`'s passes: each pass's groups of x set into `base` row by row (`_set_in_body`, as
    `Problem.set_in_costs` with junction figures, into figs[0 / 1, phase], zero where not measured), bounded by
    base's own F_g `gp`; out[r, j] the cost of group j, measured[phase] each pass's junction legs measured."""
    n, nw, _ = x.shape
    for phase in range(min(period, n_groups)):
        n_mem, to_beat, costs = _pass_start(phase, n_groups, period, n, members, stamp, beat_buf, cost_buf)
        for r in range(n):
            for k in range(nw):
                mask[r, k] = phase_of[k] == phase
            for mi in range(n_mem):
                to_beat[r, mi] = gp[r, members[mi]]
            for s in range(nw + 1):
                figs[0, phase, r, s] = 0.0
                figs[1, phase, r, s] = 0.0
            counts[r] = 0
        _set_in_body(x, base, mask, x_in, x_un, b_in, b_un, start, goal, members[:n_mem], b, to_beat,
                     screen, threats, gx0, gy0, ginv, gnx, gny, gstart, gitems, nd, fk, clearance, phi_min, phi_max,
                     max_turn, cmap, rmap, mx0, my0, mstep, z, zb, zradius, zshape, zinc, zfloor, zceil, zcircle,
                     zbbox, zstart, zvx, zvy, direct_m, z_min, z_top, threat_norm, tp, tw, pe, costs,
                     figs[0, phase], figs[1, phase], counts, stamp, tcx, tcy, tcz, tr2, tbuf, zbuf, zf, w_pts, w_src,
                     f_len, f_alt, f_slope, f_h, f_in, f_un, junction, lazy, xp)
        total = 0
        for r in range(n):
            total += counts[r]
            for mi in range(n_mem):
                out[r, members[mi]] = costs[r, mi]
        measured[phase] = total


@njit(cache=True, nogil=True)
def _assemble_kernel(pool, inside, under, route, fresh, group_of, period, n_groups, b, screen, start, goal, threats,
                     gx0, gy0, ginv, gnx, gny, gstart, gitems, nd, fk, clearance, phi_min, phi_max, max_turn, cmap,
                     rmap, mx0, my0, mstep, z, zb, zradius, zshape, zinc, zfloor, zceil, zcircle, zbbox, zstart, zvx,
                     zvy, direct_m, z_min, z_top, threat_norm, tp, tw, pe, length, alt, r_in, r_un, slope, turn,
                     measured):  # pragma: no cover - compiled
    """`_assemble_body` with its scratch."""
    n, nw, _ = pool.shape
    m_max = (n_groups + period - 1) // period
    _assemble_body(pool, inside, under, route, fresh, group_of, period, n_groups, b, screen, start, goal, threats,
                   gx0, gy0, ginv, gnx, gny, gstart, gitems, nd, fk, clearance, phi_min, phi_max, max_turn, cmap, rmap,
                   mx0, my0, mstep, z, zb, zradius, zshape, zinc, zfloor, zceil, zcircle, zbbox, zstart, zvx, zvy,
                   direct_m, z_min, z_top, threat_norm, tp, tw, pe, length, alt, r_in, r_un, slope, turn, measured,
                   *threat_scratch(threats), np.empty(zvx.shape[0] + 2), z.ravel(), np.empty((1, nw + 2, 3)),
                   np.empty((1, nw, 3)), np.empty((1, n_groups)), np.empty(m_max, dtype=np.int64),
                   np.empty((n, nw), dtype=np.bool_), np.empty(n * m_max), np.empty(n * m_max),
                   np.empty((n, nw + 1)), np.zeros(n, dtype=np.int64), np.empty((nw + 2, 3)),
                   np.empty(nw + 2, dtype=np.int64), np.empty(nw + 1), np.empty(nw + 1), np.empty(nw + 1),
                   np.empty(nw + 1), np.empty(nw + 1), np.empty(nw + 1), np.zeros(nw + 1, dtype=np.bool_),
                   np.zeros(nw + 1, dtype=np.bool_), np.empty((3, 3)), np.zeros((0, 0), dtype=np.bool_),
                   np.zeros((0, 0)), *held_reads(nd))


@hot()
def _assemble_body(pool, inside, under, route, fresh, group_of, period, n_groups, b, screen, start, goal, threats,
                   gx0, gy0, ginv, gnx, gny, gstart, gitems, nd, fk, clearance, phi_min, phi_max, max_turn, cmap, rmap,
                   mx0, my0, mstep, z, zb, zradius, zshape, zinc, zfloor, zceil, zcircle, zbbox, zstart, zvx, zvy,
                   direct_m, z_min, z_top, threat_norm, tp, tw, pe, length, alt, r_in, r_un, slope, turn, measured,
                   stamp, tcx, tcy, tcz, tr2, tbuf, zbuf, zf, pts_r, base, own, members, mask, beat_buf, cost_buf,
                   j_scratch, counts, w_pts, w_src, f_len, f_alt, f_slope, f_h, f_in, f_un, junction, lazy, xp,
                   no_known, no_figs, held_i, held_f):  # pragma: no cover - compiled
    """`_Groups.assemble`, pass by pass: the route's metrics and its own F_g (`_segment_body` and zones as
    `Problem.metrics`, `_group_kernel` as `Problem.group_costs`), every candidate group of the pool set into
    the route (`_set_in_body`, as `Problem.set_in_costs` without junction figures), the least F_g of each
    member group kept — the route's own first, then the pool's rows in order, the first on a tie, a NaN
    first as np.argmin — and the route's waypoints of each group taken from the winning row. `measured[phase]`
    is each pass's count of junction legs measured; the route's final metrics are left in length..turn."""
    n, nw, _ = pool.shape
    use_fresh = fresh.shape[0] > 0
    passes = min(period, n_groups)
    stale = True  # the route's metrics (and, before a pass, its own costs) need measuring
    for phase in range(passes + 1):  # the last turn only measures a route the last pass changed
        if phase == passes and not stale:
            break
        if stale:
            for c in range(3):
                pts_r[0, 0, c] = start[c]
                pts_r[0, nw + 1, c] = goal[c]
                for k in range(nw):
                    pts_r[0, k + 1, c] = route[k, c]
                    base[0, k, c] = route[k, c]
            for t in range(stamp.shape[0]):
                stamp[t] = -1
            _segment_body(pts_r, threats, stamp, tcx, tcy, tcz, tr2, tbuf, gx0, gy0, ginv, gnx, gny, gstart, gitems,
                          nd, fk, clearance, phi_min, phi_max, max_turn, cmap, rmap, mx0, my0, mstep, z, zf, zb,
                          no_known, no_figs, no_figs, length, alt, r_in, r_un, slope, turn, held_i, held_f)
            if zshape.shape[0] > 0:  # no-fly / keep-in zones count as threats (`Problem.metrics`)
                for s in range(nw + 1):
                    leg, chord = leg_penetration(pts_r[0], s, zradius, zshape, zinc, zfloor, zceil, zcircle, zbbox,
                                                 zstart, zvx, zvy, zbuf)
                    r_in[0, s] += leg
                    r_in[0, s] += chord
            if phase == passes:
                break
            _group_kernel(length, alt, r_in, r_un, slope, turn, b, direct_m, z_min, z_top, threat_norm, float(nd), tp,
                          tw, pe, own)
            stale = False
        n_mem, to_beat, costs = _pass_start(phase, n_groups, period, n, members, stamp, beat_buf, cost_buf)
        for r in range(n):
            for k in range(nw):
                in_pass = group_of[k] % period == phase
                mask[r, k] = (fresh[r, k] and in_pass) if use_fresh else in_pass
            for mi in range(n_mem):
                keep = own[0, members[mi]]
                to_beat[r, mi] = keep if (not use_fresh or fresh[r, members[mi] * b]) else -np.inf
            counts[r] = 0
        _set_in_body(pool, base, mask, inside, under, r_in, r_un, start, goal, members[:n_mem], b, to_beat,
                     screen, threats, gx0, gy0, ginv, gnx, gny, gstart, gitems, nd, fk, clearance, phi_min, phi_max,
                     max_turn, cmap, rmap, mx0, my0, mstep, z, zb, zradius, zshape, zinc, zfloor, zceil, zcircle,
                     zbbox, zstart, zvx, zvy, direct_m, z_min, z_top, threat_norm, tp, tw, pe, costs,
                     j_scratch, j_scratch, counts, stamp, tcx, tcy, tcz, tr2, tbuf, zbuf, zf, w_pts, w_src, f_len,
                     f_alt, f_slope, f_h, f_in, f_un, junction, lazy, xp)
        total = 0
        for r in range(n):
            total += counts[r]
        measured[phase] = total
        for mi in range(n_mem):
            j = members[mi]
            best = own[0, j]
            row = -1
            if not np.isnan(best):
                for r in range(n):
                    v = costs[r, mi]
                    if np.isnan(v):
                        row = r
                        break
                    if v < best:
                        best = v
                        row = r
            if row >= 0:
                for k in range(j * b, min((j + 1) * b, nw)):
                    for c in range(3):
                        route[k, c] = pool[row, k, c]
                stale = True


def astar_route(problem, swarm: np.ndarray, hard: bool = True) -> np.ndarray:
    """The A* particle (23)–(35): waypoint j is the j-th waypoint of one swarm particle, chosen
    greedily, layer by layer from S, by the least f(n). With `hard`, a candidate segment that enters a
    threat or has a dividing point under the terrain also pays C (feasibility first, as f_Cturn and
    f_Cslope already do). Shape (Nw, 3)."""
    out = np.empty((problem.n_waypoints, 3))
    zones = problem.zones
    _astar_kernel(np.ascontiguousarray(swarm), problem.start, problem.goal, *threat_arrays(problem.threats),
                  problem.threat_norm, problem.divisions, problem.fk, problem.clearance_m, problem.z_min,
                  problem.z_cost_top, problem.max_turn_rad, problem.phi_min, problem.phi_max, PE, hard,
                  *problem.terrain_args,
                  problem.ground_bounds, *zones.args(), np.empty(zones.vx.shape[0] + 2), out)
    return out


@njit(cache=True, nogil=True)
def _astar_kernel(cands, start, goal, tcx, tcy, tcz, tr2, threat_norm, nd, fk, clearance, z_min, z_top, max_turn,
                  phi_min, phi_max, pen, hard, cmap, rmap, mx0, my0, mstep, z, zb, zshape, zinc, zfloor, zceil,
                  zcircle, zbbox, zstart, zvx, zvy, zbuf, out):  # pragma: no cover - compiled
    """`_astar_body` with its scratch."""
    _astar_body(cands, start, goal, tcx, tcy, tcz, tr2, threat_norm, nd, fk, clearance, z_min, z_top, max_turn, phi_min,
                phi_max, pen, hard, cmap, rmap, mx0, my0, mstep, z, zb, zshape, zinc, zfloor, zceil, zcircle, zbbox,
                zstart, zvx, zvy, zbuf, out, np.empty(tcx.shape[0]), z.ravel(), np.empty(cands.shape[0]))


@hot()
def _astar_body(cands, start, goal, tcx, tcy, tcz, tr2, threat_norm, nd, fk, clearance, z_min, z_top, max_turn,
                phi_min, phi_max, pen, hard, cmap, rmap, mx0, my0, mstep, z, zb, zshape, zinc, zfloor, zceil,
                zcircle, zbbox, zstart, zvx, zvy, zbuf, out, tbuf, zf, part):  # pragma: no cover - compiled
    m, nw, _ = cands.shape
    n_zones = zshape.shape[0]
    rows, cols = z.shape
    px, py, pz = start[0], start[1], start[2]
    qx, qy = 0.0, 0.0  # heading of the previous segment (horizontal)
    have_heading = False
    tx, ty, tz = goal[0], goal[1], goal[2]
    # The limits compared as the cost kernel compares them (`cost.turn_flag`, `cost.leg_figures`): a heading
    # change θ > θ_max as cos θ < cos θ_max, φ outside [φ_min, φ_max] as Δz against h·tan φ; no atan2.
    cos_turn = math.cos(max_turn)
    turn_possible = max_turn < math.pi
    tan_min, tan_max = math.tan(phi_min), math.tan(phi_max)
    qn = 0.0  # |q|
    # part[c], per candidate: f without the threat and terrain terms (≥ 0), a lower bound of f
    for j in range(nw):
        to_goal = math.sqrt((tx - px) ** 2 + (ty - py) ** 2 + (tz - pz) ** 2)
        last = j == nw - 1
        c0 = 0
        for c in range(m):
            nx, ny, nz = cands[c, j, 0], cands[c, j, 1], cands[c, j, 2]
            h = math.sqrt((nx - px) ** 2 + (ny - py) ** 2)
            d1 = math.sqrt(h * h + (nz - pz) ** 2)
            d2 = math.sqrt((tx - nx) ** 2 + (ty - ny) ** 2 + (tz - nz) ** 2)
            f = (d1 + d2) / max(to_goal, 1e-9)  # (26)
            f += (0.5 * (pz + nz) - z_min) / (z_top - z_min)  # (28), weighted as J_altitude (`Problem.z_cost_top`)
            if have_heading and turn_possible:  # (34)
                dt = qx * (nx - px) + qy * (ny - py)
                if dt < cos_turn * qn * h:
                    f += pen
            dz = nz - pz  # (35)
            if dz < h * tan_min or dz > h * tan_max:
                f += pen
            if last:
                # The last waypoint also commits the route to its final segment n→T: its turn at n and
                # slope are scored the same way (else the A* route ends in a violation it never saw).
                ht = math.sqrt((tx - nx) ** 2 + (ty - ny) ** 2)
                dt = (nx - px) * (tx - nx) + (ny - py) * (ty - ny)
                if turn_possible and h > 0.0 and ht > 0.0 and dt < cos_turn * h * ht:
                    f += pen
                dzt = tz - nz
                if dzt < ht * tan_min or dzt > ht * tan_max:
                    f += pen
            part[c] = f
            if f < part[c0]:
                c0 = c
        # The candidate of least bound first, for a tight `best`; then every other whose bound does not exceed
        # it, in order: the least f wins, the first candidate on a tie (as a plain scan of all).
        best = np.inf
        bi = 0
        for o in range(-1, m):
            c = c0 if o < 0 else o
            if o == c0:
                continue
            f = part[c]
            if f > best:
                continue
            nx, ny, nz = cands[c, j, 0], cands[c, j, 1], cands[c, j, 2]
            inside = segment_inside(px, py, pz, nx, ny, nz, tcx, tcy, tcz, tr2, tbuf)
            under = leg_under(px, py, pz, nx, ny, nz, nd, fk, clearance, cmap, rmap, mx0, my0, mstep, zf, rows, cols,
                              zb)
            if n_zones > 0:  # no-fly / keep-in zones count as threats (cost.Problem)
                inside += segment_penetration(px, py, pz, nx, ny, nz, zshape, zinc, zfloor, zceil, zcircle, zbbox,
                                              zstart, zvx, zvy, zbuf)
            if last:
                inside += segment_inside(nx, ny, nz, tx, ty, tz, tcx, tcy, tcz, tr2, tbuf)
                under += leg_under(nx, ny, nz, tx, ty, tz, nd, fk, clearance, cmap, rmap, mx0, my0, mstep, zf, rows,
                                   cols, zb)
                if n_zones > 0:
                    inside += segment_penetration(nx, ny, nz, tx, ty, tz, zshape, zinc, zfloor, zceil, zcircle,
                                                  zbbox, zstart, zvx, zvy, zbuf)
            f += inside / threat_norm + under / nd  # (30), (33)
            if hard and (inside > 0.0 or under > 0.0):
                f += pen
            if f < best or (f == best and c < bi):
                best = f
                bi = c
        nx, ny, nz = cands[bi, j, 0], cands[bi, j, 1], cands[bi, j, 2]
        out[j, 0], out[j, 1], out[j, 2] = nx, ny, nz
        if nx != px or ny != py:
            qx, qy = nx - px, ny - py
            qn = math.sqrt(qx * qx + qy * qy)
            have_heading = True
        px, py, pz = nx, ny, nz
