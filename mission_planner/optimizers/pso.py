"""PSO, global-best form with Clerc's constriction coefficients (SPEC.md §7, Table 3 baseline).

J. Kennedy and R. Eberhart, "Particle swarm optimization", Proc. ICNN'95, pp. 1942–1948, 1995; the
parameters w = 0.7298, c1 = c2 = 1.4960 are the constriction form χ = 0.7298, χ·φ/2 = 1.4960 (φ = 4.1) of
M. Clerc and J. Kennedy, "The particle swarm — explosion, stability, and convergence in a
multidimensional complex space", IEEE Trans. Evol. Comput. 6(1), 2002, written in inertia-weight form:

    v ← w·v + c1·r1·(pbest − x) + c2·r2·(gbest − x);  x ← x + v

Choices where the publications leave it open (shared by the PSO-family baselines that import the
helpers below):
- Initial positions: `problem.initial_swarm(m)` (the paper's (36)–(37), same for every algorithm);
  velocities start at zero, as in DCA*PSO.
- r1, r2 are drawn per particle and per coordinate (the usual reading of Kennedy & Eberhart).
- Velocities are clamped to ±vmax_frac·(upper − lower) per coordinate (vmax_frac = 0.2, the common
  "20 % of the range" convention; DCA*PSO uses 0.1, pass vmax_frac=0.1 to match; 0 disables the clamp);
  positions are clamped to the flight space (`problem.clip`), velocities are kept.
- gbest is the best route evaluated so far (= the best pbest), updated synchronously once per iteration.
- Budget: m evaluations for the initial swarm, then m per iteration.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mission_planner.optimizers.base import OptimizerResult
from mission_planner.optimizers.operators import close_iteration, move, start_swarm
from mission_planner.optimizers.params import check_params


class PSO:
    """Global-best PSO with constriction coefficients (Kennedy & Eberhart 1995; Clerc & Kennedy 2002)."""

    name = "pso"
    defaults: dict[str, Any] = {"feasibility_first": False, "w": 0.7298, "c1": 1.4960, "c2": 1.4960, "vmax_frac": 0.2}

    def run(self, problem, rng: np.random.Generator, iterations: int, particles: int, seed: int | None = None,
            callback=None, termination=None, **params: Any) -> OptimizerResult:
        """Run `iterations` iterations of `particles` particles; randomness only from `rng`."""
        p = check_params(self.name, self.defaults, params)
        tr, vmax, x, v, pbest, f_pbest = start_swarm(problem, rng, self.name, seed, p, particles, callback, termination)
        for it in tr.iterations(iterations):
            r1 = rng.random(x.shape)
            r2 = rng.random(x.shape)
            v = p["w"] * v + p["c1"] * r1 * (pbest - x) + p["c2"] * r2 * (tr.best_route - x)
            x, v, _ = move(problem, tr, x, v, vmax, pbest, f_pbest)
            close_iteration(tr, it, callback)
        return tr.result()
