"""SL-PSO, social learning PSO (SPEC.md §7, Table 5 baseline: m = 100, α = 0.5, β = 0.01).

R. Cheng and Y. Jin, "A social learning particle swarm optimization algorithm for scalable
optimization", Information Sciences 291, pp. 43–60, 2015. The swarm is sorted by F; every particle but
the best learns, with probability P_L, from better particles (demonstrators) and from the swarm's mean
behaviour x̄, coordinate by coordinate:

    Δx_ij ← r1·Δx_ij + r2·(x_kj − x_ij) + r3·ε·(x̄_j − x_ij);  x_ij ← x_ij + Δx_ij

with k a better particle drawn per coordinate. With n = 3·Nw decision variables and base swarm size
M = m_base = 100 the publication's formulas give the social influence factor ε = β·n/M and the learning
probability P_L^i = (1 − (i − 1)/m)^(α·log⌈n/M⌉), where i = 1 is the worst particle and i = m the best.

Choices where the publication leaves it open:
- Initial positions: `problem.initial_swarm(m)` (the paper's (36)–(37)); Δx starts at zero.
- The swarm size is the caller's `particles` (the paper's Table 4 fixes m = 100,
  instead of the publication's m = M + ⌊n/10⌋); M stays 100 in ε and P_L.
- For n ≤ M, log⌈n/M⌉ = 0 and every particle (but the best) learns every iteration, as in the formula.
- Demonstrators are drawn uniformly among the strictly better-ranked particles, independently per
  coordinate; ties in F are ranked by index (stable sort); r1, r2, r3 per particle and coordinate.
- x̄ is the mean of all m current positions before the iteration's moves.
- There are no personal bests: learners move unconditionally; no velocity clamp (the publication has
  none); positions are clamped to the flight space.
- Budget: m evaluations for the initial swarm, then one per learner (≤ m − 1) per iteration.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from mission_planner.optimizers.base import OptimizerResult, Tracker
from mission_planner.optimizers.params import check_params


class SLPSO:
    """Social learning PSO: the worse learn from the better and from the mean (Cheng & Jin 2015)."""

    name = "slpso"
    defaults: dict[str, Any] = {"feasibility_first": False, "alpha": 0.5, "beta": 0.01, "m_base": 100}

    def run(self, problem, rng: np.random.Generator, iterations: int, particles: int, seed: int | None = None,
            callback=None, termination=None, **params: Any) -> OptimizerResult:
        """Run `iterations` iterations of `particles` particles; randomness only from `rng`."""
        p = check_params(self.name, self.defaults, params)
        tr = Tracker(problem, self.name, seed, p, termination=termination, rank_scores=p["feasibility_first"])
        x = problem.initial_swarm(particles, rng)
        m, nw, _ = x.shape
        n = 3 * nw
        eps = p["beta"] * n / p["m_base"]
        exponent = p["alpha"] * math.log(math.ceil(n / p["m_base"]))
        rank = np.arange(m)  # 0 = best
        p_learn = ((rank + 1) / m) ** exponent  # P_L with i = m − rank
        dx = np.zeros_like(x)
        f_x, _ = tr.evaluate(x)
        tr.end_iteration()
        if callback is not None:
            callback(0, tr)
        wp = np.arange(nw)[None, :, None]
        co = np.arange(3)[None, None, :]
        for it in tr.iterations(iterations):
            order = np.argsort(f_x, kind="stable")
            xs, dxs = x[order], dx[order]
            learn = (rng.random(m) < p_learn) & (rank > 0)
            demo_rank = np.floor(rng.random(x.shape) * rank[:, None, None]).astype(np.intp)
            demo = xs[demo_rank, wp, co]
            xbar = x.mean(axis=0)
            r1, r2, r3 = rng.random(x.shape), rng.random(x.shape), rng.random(x.shape)
            step = r1 * dxs + r2 * (demo - xs) + r3 * eps * (xbar - xs)
            who = order[learn]
            if len(who):
                dx[who] = step[learn]
                x[who] = problem.clip(xs[learn] + step[learn])
                f_x[who], _ = tr.evaluate(x[who])
            tr.end_iteration()
            if callback is not None:
                callback(it, tr)
        return tr.result()
