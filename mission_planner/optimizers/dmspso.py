"""DMS-PSO, the dynamic multi-swarm PSO (SPEC.md §7, Table 5 baseline: m = 60, w = 0.729,
c1 = c2 = 1.49445).

J. J. Liang and P. N. Suganthan, "Dynamic multi-swarm particle swarm optimizer", Proc. IEEE Swarm
Intelligence Symposium 2005, pp. 124–129. The swarm is divided into small sub-swarms (3 particles
each) that search with their own best (local-best PSO); every R = 5 iterations the particles are
regrouped at random, so information spreads between sub-swarms. For the last 10 % of the run the
whole swarm is one global-best PSO, as in the publication:

    v ← w·v + c1·r1·(pbest − x) + c2·r2·(lbest − x)

Choices where the publication leaves it open:
- Initial positions: `problem.initial_swarm(m)`; velocities start at zero; the first grouping is random.
- Regrouping happens before iterations 1, R + 1, 2R + 1, …; a random permutation is cut into
  consecutive sub-swarms of `subswarm` particles (the last one smaller when m is not a multiple).
- lbest is the best pbest of the particle's sub-swarm, recomputed every iteration (synchronously).
- The global phase covers the last ⌈global_frac·T⌉ iterations (global_frac = 0.1; 0 disables it).
- Velocity clamp ±vmax_frac·range with vmax_frac = 0.2 (the publication's Vmax = 20 % of the range);
  positions are clamped to the flight space.
- The swarm size is the caller's `particles`; the paper ran m = 60.
- Budget: m evaluations for the initial swarm, then m per iteration.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from mission_planner.optimizers.base import OptimizerResult
from mission_planner.optimizers.operators import close_iteration, move, start_swarm
from mission_planner.optimizers.params import check_params


def subswarm_bests(perm: np.ndarray, f_pbest: np.ndarray, size: int) -> np.ndarray:
    """For every particle, the index of the best pbest in its sub-swarm; sub-swarms are consecutive
    `size`-blocks of `perm` (vectorised with padding, no loop over sub-swarms)."""
    m = len(perm)
    n_groups = math.ceil(m / size)
    padded = np.full(n_groups * size, -1, dtype=np.intp)
    padded[:m] = perm
    blocks = padded.reshape(n_groups, size)
    costs = np.where(blocks >= 0, f_pbest[blocks], np.inf)
    best = blocks[np.arange(n_groups), np.argmin(costs, axis=1)]
    group_of = np.empty(m, dtype=np.intp)
    group_of[perm] = np.arange(m) // size
    return best[group_of]


class DMSPSO:
    """Dynamic multi-swarm PSO: randomly regrouped sub-swarms of 3 (Liang & Suganthan 2005)."""

    name = "dmspso"
    defaults: dict[str, Any] = {"feasibility_first": False,
                                "w": 0.729, "c1": 1.49445, "c2": 1.49445, "subswarm": 3, "regroup": 5,
                                "global_frac": 0.1, "vmax_frac": 0.2}

    def run(self, problem, rng: np.random.Generator, iterations: int, particles: int, seed: int | None = None,
            callback=None, termination=None, **params: Any) -> OptimizerResult:
        """Run `iterations` iterations of `particles` particles; randomness only from `rng`."""
        p = check_params(self.name, self.defaults, params)
        size = max(1, int(p["subswarm"]))
        period = max(1, int(p["regroup"]))
        global_from = iterations - math.ceil(max(0.0, p["global_frac"]) * iterations) + 1
        tr, vmax, x, v, pbest, f_pbest = start_swarm(problem, rng, self.name, seed, p, particles, callback, termination)
        m = len(x)
        perm = np.arange(m)
        for it in tr.iterations(iterations):
            if it >= global_from:
                guide = tr.best_route  # global phase
            else:
                if (it - 1) % period == 0:
                    perm = rng.permutation(m)
                guide = pbest[subswarm_bests(perm, f_pbest, size)]
            r1 = rng.random(x.shape)
            r2 = rng.random(x.shape)
            v = p["w"] * v + p["c1"] * r1 * (pbest - x) + p["c2"] * r2 * (guide - x)
            x, v, _ = move(problem, tr, x, v, vmax, pbest, f_pbest)
            close_iteration(tr, it, callback)
        return tr.result()
