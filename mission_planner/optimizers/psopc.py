"""PSOPC, PSO with passive congregation (SPEC.md §7, Table 3 baseline: w 0.9→0.7, c1 = c2 = 0.5,
c3 ∈ [0.4, 0.6]).

S. He, Q. H. Wu, J. Y. Wen, J. R. Saunders and R. C. Paton, "A particle swarm optimizer with passive
congregation", BioSystems 78, pp. 135–147, 2004:

    v_i ← w·v_i + c1·r1·(pbest_i − x_i) + c2·r2·(gbest − x_i) + c3·r3·(x_R − x_i);  x_i ← x_i + v_i

where x_R is the position of a particle R chosen at random from the swarm.

Choices where the publication leaves it open:
- Initial positions: `problem.initial_swarm(m)`; velocities start at zero.
- w decreases linearly from w_start = 0.9 (first iteration) to w_end = 0.7 (last).
- c3 is drawn uniformly from [c3_min, c3_max] = [0.4, 0.6] per particle per iteration; r1, r2, r3 per
  particle and coordinate.
- R is drawn uniformly from the other m − 1 particles (never i itself), independently for every
  particle and iteration; x_R is R's current position (before this iteration's move).
- Velocity clamp ±vmax_frac·range (0.2), positions clamped to the flight space, as in `pso.py`.
- Budget: m evaluations for the initial swarm, then m per iteration.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mission_planner.optimizers.base import OptimizerResult
from mission_planner.optimizers.operators import close_iteration, move, start_swarm
from mission_planner.optimizers.params import check_params


class PSOPC:
    """PSO with passive congregation (He et al. 2004)."""

    name = "psopc"
    defaults: dict[str, Any] = {"feasibility_first": False,
                                "w_start": 0.9, "w_end": 0.7, "c1": 0.5, "c2": 0.5, "c3_min": 0.4, "c3_max": 0.6,
                                "vmax_frac": 0.2}

    def run(self, problem, rng: np.random.Generator, iterations: int, particles: int, seed: int | None = None,
            callback=None, termination=None, **params: Any) -> OptimizerResult:
        """Run `iterations` iterations of `particles` particles; randomness only from `rng`."""
        p = check_params(self.name, self.defaults, params)
        if particles < 2:
            raise ValueError(f"psopc: needs at least 2 particles (got {particles})")
        tr, vmax, x, v, pbest, f_pbest = start_swarm(problem, rng, self.name, seed, p, particles, callback, termination)
        m = len(x)
        rows = np.arange(m)
        for it in tr.iterations(iterations):
            w = p["w_start"] + (p["w_end"] - p["w_start"]) * (it - 1) / max(iterations - 1, 1)
            r1, r2, r3 = rng.random(x.shape), rng.random(x.shape), rng.random(x.shape)
            c3 = rng.uniform(p["c3_min"], p["c3_max"], size=(m, 1, 1))
            other = (rows + rng.integers(1, m, size=m)) % m  # uniform over the m − 1 others
            v = (w * v + p["c1"] * r1 * (pbest - x) + p["c2"] * r2 * (tr.best_route - x)
                 + c3 * r3 * (x[other] - x))
            x, v, _ = move(problem, tr, x, v, vmax, pbest, f_pbest)
            close_iteration(tr, it, callback)
        return tr.result()
