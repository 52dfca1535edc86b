"""QPSO, quantum-behaved PSO with the mean-best position (SPEC.md §7, Table 3 baseline: β ∈ [0.3, 0.7]).

J. Sun, B. Feng and W. Xu, "Particle swarm optimization with particles having quantum behavior",
Proc. CEC 2004, pp. 325–331; the mean-best form of J. Sun, W. Xu and B. Feng, "A global search strategy
of quantum-behaved particle swarm optimization", Proc. IEEE Conf. Cybernetics and Intelligent Systems,
2004, pp. 111–116:

    mbest = mean_i pbest_i;  P_i = φ·pbest_i + (1 − φ)·gbest,  φ ~ U(0, 1)
    x_i ← P_i ± β·|mbest − x_i|·ln(1/u),  u ~ U(0, 1], sign + or − with probability 1/2

Choices where the publications leave it open:
- Initial positions: `problem.initial_swarm(m)` (the paper's (36)–(37)); pbest = initial positions.
- The contraction–expansion coefficient β decreases linearly from beta_start = 0.7 (first iteration)
  to beta_end = 0.3 (last), the paper's interval [0.3, 0.7] read as Sun et al.'s linear schedule.
- φ, u and the sign are drawn per particle and per coordinate.
- New positions outside the flight space are clamped to it (`problem.clip`).
- gbest is the best route evaluated so far (= the best pbest); pbests are updated greedily.
- Budget: m evaluations for the initial swarm, then m per iteration.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mission_planner.optimizers.base import OptimizerResult, Tracker
from mission_planner.optimizers.operators import update_pbest
from mission_planner.optimizers.params import check_params


class QPSO:
    """Quantum-behaved PSO with mean-best position and a linearly decreasing β (Sun et al. 2004)."""

    name = "qpso"
    defaults: dict[str, Any] = {"feasibility_first": False, "beta_start": 0.7, "beta_end": 0.3}

    def run(self, problem, rng: np.random.Generator, iterations: int, particles: int, seed: int | None = None,
            callback=None, termination=None, **params: Any) -> OptimizerResult:
        """Run `iterations` iterations of `particles` particles; randomness only from `rng`."""
        p = check_params(self.name, self.defaults, params)
        tr = Tracker(problem, self.name, seed, p, termination=termination, rank_scores=p["feasibility_first"])
        x = problem.initial_swarm(particles, rng)
        f_x, _ = tr.evaluate(x)
        pbest, f_pbest = x.copy(), f_x.copy()
        tr.end_iteration()
        if callback is not None:
            callback(0, tr)
        for it in tr.iterations(iterations):
            beta = p["beta_start"] + (p["beta_end"] - p["beta_start"]) * (it - 1) / max(iterations - 1, 1)
            mbest = pbest.mean(axis=0)
            phi = rng.random(x.shape)
            attractor = phi * pbest + (1.0 - phi) * tr.best_route
            u = 1.0 - rng.random(x.shape)  # (0, 1]
            sign = np.where(rng.random(x.shape) < 0.5, 1.0, -1.0)
            x = problem.clip(attractor + sign * beta * np.abs(mbest - x) * np.log(1.0 / u))
            f_x, _ = tr.evaluate(x)
            update_pbest(x, f_x, pbest, f_pbest)
            tr.end_iteration()
            if callback is not None:
                callback(it, tr)
        return tr.result()
