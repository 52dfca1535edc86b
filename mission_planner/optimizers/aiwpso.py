"""AIWPSO, PSO with an adaptive inertia weight (SPEC.md §7, Table 3 baseline: w ∈ [0, 1]).

A. Nickabadi, M. M. Ebadzadeh and R. Safabakhsh, "A novel particle swarm optimization algorithm with
adaptive inertia weight", Applied Soft Computing 11(4), pp. 3658–3670, 2011. The success of particle
i at iteration t is S_i = 1 if its pbest improved, else 0; the success percentage Ps = Σ S_i / m sets
the next inertia weight w = (w_max − w_min)·Ps + w_min. The worst particle is then replaced by a
mutated copy of the best one.

Choices where the publication leaves it open:
- Initial positions: `problem.initial_swarm(m)`; velocities start at zero; the first iteration uses
  w = w_max (no success percentage exists yet).
- c1 = c2 = 1.5 (not given by the DCA*PSO paper; the value Nickabadi et al. use).
- Velocity clamp ±vmax_frac·range (0.2), positions clamped to the flight space, as in `pso.py`.
- Mutation after each iteration: one coordinate d, chosen uniformly, of a copy of gbest moves by
  N(0, σ²)·(upper_d − lower_d) with σ decreasing linearly from sigma_start = 1.0 to sigma_end = 0.1 over
  the run; the copy (clamped to the space) becomes the worst particle's pbest (its position too),
  unconditionally; it competes for gbest like any evaluated route.
- Budget: m evaluations for the initial swarm, then m + 1 per iteration (swarm + mutant).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mission_planner.optimizers.base import OptimizerResult
from mission_planner.optimizers.operators import move, start_swarm
from mission_planner.optimizers.params import check_params


class AIWPSO:
    """PSO whose inertia weight follows the swarm's success percentage (Nickabadi et al. 2011)."""

    name = "aiwpso"
    defaults: dict[str, Any] = {"feasibility_first": False,
                                "w_min": 0.0, "w_max": 1.0, "c1": 1.5, "c2": 1.5, "vmax_frac": 0.2,
                                "sigma_start": 1.0, "sigma_end": 0.1}

    def run(self, problem, rng: np.random.Generator, iterations: int, particles: int, seed: int | None = None,
            callback=None, termination=None, **params: Any) -> OptimizerResult:
        """Run `iterations` iterations of `particles` particles; randomness only from `rng`."""
        p = check_params(self.name, self.defaults, params)
        span = (problem.upper - problem.lower).reshape(-1)
        tr, vmax, x, v, pbest, f_pbest = start_swarm(problem, rng, self.name, seed, p, particles, callback, termination)
        w = p["w_max"]
        for it in tr.iterations(iterations):
            r1 = rng.random(x.shape)
            r2 = rng.random(x.shape)
            v = w * v + p["c1"] * r1 * (pbest - x) + p["c2"] * r2 * (tr.best_route - x)
            x, v, success = move(problem, tr, x, v, vmax, pbest, f_pbest)
            w = (p["w_max"] - p["w_min"]) * success.mean() + p["w_min"]
            # Mutation of the best particle into the worst one's place.
            sigma = p["sigma_start"] + (p["sigma_end"] - p["sigma_start"]) * (it - 1) / max(iterations - 1, 1)
            mutant = tr.best_route.copy().reshape(-1)
            d = int(rng.integers(0, mutant.size))
            mutant[d] += rng.normal(0.0, sigma) * span[d]
            mutant = problem.clip(mutant.reshape(1, *x.shape[1:]))
            f_mut, _ = tr.evaluate(mutant)
            worst = int(np.argmax(f_pbest))
            pbest[worst] = x[worst] = mutant[0]
            f_pbest[worst] = f_mut[0]
            tr.end_iteration()
            if callback is not None:
                callback(it, tr)
        return tr.result()
