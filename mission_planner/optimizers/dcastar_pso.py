"""DCA*PSO (C. Huang 2021): PSO with a dynamic divide-and-conquer gbest and an A* particle.

SPEC.md §4–5. Choices where the paper is silent (kept here, in one place):
- Velocities start at zero and are clamped to ±vmax_frac × (upper − lower) per coordinate.
- The dynamic group count (22) starts at g0 = ceil(Nw/3); "the best group cost improved" means
  F(gbest_DC) fell this iteration; then g ← round(N(g, sigma²)), else g ← randint(groups_min,
  groups_max); always clamped to [groups_min, groups_max] ⊆ [1, Nw]. Defaults sigma = 1,
  groups_min = 1, groups_max = Nw.
- Only the m − 1 swarm particles move by (18); the m-th (A*) particle is rebuilt every iteration
  from the j-th waypoints of the m − 1 particles (23)–(35) and competes for gbest.
- After a group-wise pbest update the merged pbest's group costs are recomputed, since each group's
  window (two waypoints either side) reaches into its neighbours.
- Comparisons (pbest, groups, gbest) are feasibility first (`base.rank`): a threat penetration,
  which F (11) weighs without a penalty constant, counts as a violation like C_collision, C_turn and
  C_slope do. F and the reported costs are unchanged. `feasibility_first=false` compares by F alone.
- `dc=false` falls back to whole-particle pbests and gbest = best pbest; `astar=false` drops the
  A* particle (the m-th particle then moves like the others).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mission_planner.cost import PE, group_slices, segment_inside, segment_under
from mission_planner.optimizers.base import INFEASIBLE_RANK, OptimizerResult, Tracker, rank


class DCAStarPSO:
    name = "dcastar-pso"
    defaults = {"w": 0.73, "c1": 1.5, "c2": 1.5, "dc": True, "astar": True, "vmax_frac": 0.1,
                "sigma": 1.0, "groups_min": 1, "groups_max": 0, "g0": 0,
                "init_spread": 1.0, "feasibility_first": True}

    def run(self, problem, rng: np.random.Generator, iterations: int, particles: int, seed: int | None = None,
            callback=None, **params) -> OptimizerResult:
        p = {**self.defaults, **params}
        nw = problem.n_waypoints
        gmax = int(p["groups_max"]) or nw
        gmin = max(1, min(int(p["groups_min"]), gmax))
        g = int(p["g0"]) or max(gmin, min(gmax, math.ceil(nw / 3)))
        use_dc, use_astar = bool(p["dc"]), bool(p["astar"])
        ff = bool(p["feasibility_first"])
        tr = Tracker(problem, self.name, seed, p, feasibility_first=ff)
        tp = INFEASIBLE_RANK if ff else 0.0

        def rank_fn(f, feasible):
            return rank(f, feasible) if ff else f
        m_swarm = particles - 1 if use_astar else particles

        x = problem.initial_swarm(m_swarm, rng, spread=p["init_spread"])
        vmax = p["vmax_frac"] * (problem.upper - problem.lower)
        v = np.zeros_like(x)
        pbest = x.copy()
        mt = problem.metrics(pbest)
        f_pbest, feas = _totals(problem, mt)
        tr.evaluations += m_swarm
        tr.offer(pbest, f_pbest, feas)
        f_dc_prev = np.inf
        if use_astar:
            self._astar_step(problem, x, tr)

        for it in range(iterations + 1):
            if it > 0:
                r1 = rng.random(x.shape)
                r2 = rng.random(x.shape)
                v = p["w"] * v + p["c1"] * r1 * (pbest - x) + p["c2"] * r2 * (tr.best_route - x)  # (18)
                v = np.clip(v, -vmax, vmax)
                x = problem.clip(x + v)
                mt_x = problem.metrics(x)
                f_x, feas_x = _totals(problem, mt_x)
                tr.evaluations += m_swarm
                if use_dc:
                    gx = problem.group_costs(x, g, mt_x, threat_penalty=tp)
                    gp = problem.group_costs(pbest, g, mt, threat_penalty=tp)
                    better = gx < gp  # (m, g): offspring's group replaces pbest's group
                    mask = np.zeros(x.shape[:2], dtype=bool)
                    for j, sl in enumerate(group_slices(nw, g)):
                        mask[:, sl] = better[:, j:j + 1]
                    pbest = np.where(mask[..., None], x, pbest)
                    mt = problem.metrics(pbest)
                    f_pbest, feas = _totals(problem, mt)
                    tr.evaluations += m_swarm
                else:
                    better = rank_fn(f_x, feas_x) < rank_fn(f_pbest, feas)
                    pbest[better] = x[better]
                    f_pbest = np.where(better, f_x, f_pbest)
                    feas = np.where(better, feas_x, feas)
                    tr.offer(pbest, f_pbest, feas)
                if use_astar:
                    self._astar_step(problem, x, tr)
            if use_dc:
                # gbest_DC (19)–(20): per group, the best group over all personal bests, concatenated.
                gp = problem.group_costs(pbest, g, mt, threat_penalty=tp)
                best_rows = np.argmin(gp, axis=0)
                dc_route = np.empty((nw, 3))
                for j, sl in enumerate(group_slices(nw, g)):
                    dc_route[sl] = pbest[best_rows[j], sl]
                f_dc, feas_dc = problem.evaluate(dc_route[None])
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
    def _astar_step(problem, x: np.ndarray, tr: Tracker) -> None:
        route = astar_route(problem, x)
        f, feas = problem.evaluate(route[None])
        tr.evaluations += 1 + len(x)  # the layer-by-layer candidate scoring costs about one swarm pass
        tr.offer(route[None], f, feas)


def _totals(problem, mt) -> tuple[np.ndarray, np.ndarray]:
    t = problem.terms_from(mt)
    total = t["length"] + t["altitude"] + t["threat"] + t["collision"] + t["turn"] + t["slope"]
    feasible = (t["collision"] == 0) & (t["turn"] == 0) & (t["slope"] == 0) & (t["threat"] == 0)
    return total, feasible


def astar_route(problem, swarm: np.ndarray) -> np.ndarray:
    """The A* particle (23)–(35): waypoint j is the j-th waypoint of one swarm particle, chosen
    greedily, layer by layer from S, by the least f(n). Shape (Nw, 3)."""
    out = np.empty((problem.n_waypoints, 3))
    _astar_kernel(np.ascontiguousarray(swarm), problem.start, problem.goal, problem.threats,
                  problem.threat_norm, problem.divisions, problem.clearance_m, problem.z_min, problem.z_max,
                  problem.max_turn_rad, problem.phi_min, problem.phi_max, PE, *problem.terrain.kernel_args, out)
    return out


@njit(cache=True, nogil=True)
def _astar_kernel(cands, start, goal, threats, threat_norm, nd, clearance, z_min, z_max, max_turn, phi_min,
                  phi_max, pen, cmap, rmap, mx0, my0, mstep, z, out):  # pragma: no cover - compiled
    m, nw, _ = cands.shape
    px, py, pz = start[0], start[1], start[2]
    qx, qy = 0.0, 0.0  # heading of the previous segment (horizontal)
    have_heading = False
    tx, ty, tz = goal[0], goal[1], goal[2]
    for j in range(nw):
        to_goal = math.sqrt((tx - px) ** 2 + (ty - py) ** 2 + (tz - pz) ** 2)
        best = np.inf
        bi = 0
        for c in range(m):
            nx, ny, nz = cands[c, j, 0], cands[c, j, 1], cands[c, j, 2]
            h = math.hypot(nx - px, ny - py)
            d1 = math.sqrt(h * h + (nz - pz) ** 2)
            d2 = math.sqrt((tx - nx) ** 2 + (ty - ny) ** 2 + (tz - nz) ** 2)
            f = (d1 + d2) / max(to_goal, 1e-9)  # (26)
            f += (0.5 * (pz + nz) - z_min) / (z_max - z_min)  # (28)
            f += segment_inside(px, py, pz, nx, ny, nz, threats) / threat_norm  # (30)
            f += segment_under(px, py, pz, nx, ny, nz, nd, clearance, cmap, rmap, mx0, my0, mstep, z) / nd  # (33)
            if have_heading:  # (34)
                cr = qx * (ny - py) - qy * (nx - px)
                dt = qx * (nx - px) + qy * (ny - py)
                if abs(math.atan2(cr, dt)) > max_turn:
                    f += pen
            phi = math.atan2(nz - pz, h)  # (35)
            if phi < phi_min or phi > phi_max:
                f += pen
            if f < best:
                best = f
                bi = c
        nx, ny, nz = cands[bi, j, 0], cands[bi, j, 1], cands[bi, j, 2]
        out[j, 0], out[j, 1], out[j, 2] = nx, ny, nz
        if nx != px or ny != py:
            qx, qy = nx - px, ny - py
            have_heading = True
        px, py, pz = nx, ny, nz
