"""CSO, the competitive swarm optimizer (SPEC.md §7, Table 5 baseline: φ = 0.15, m = 200).

R. Cheng and Y. Jin, "A competitive swarm optimizer for large scale optimization", IEEE Trans.
Cybernetics 45(2), pp. 191–204, 2015. Each iteration the swarm is split at random into m/2 pairs; in
each pair the particle with the lower F (the winner) passes to the next iteration unchanged and the
loser learns from it and from the swarm's mean position x̄:

    v_l ← R1·v_l + R2·(x_w − x_l) + φ·R3·(x̄ − x_l);  x_l ← x_l + v_l

Choices where the publication leaves it open:
- Initial positions: `problem.initial_swarm(m)` (the paper's (36)–(37)); velocities start at zero.
- x̄ is the global mean of all m current positions (the paper's global version, not a neighbourhood
  mean), taken before the iteration's moves.
- R1, R2, R3 are drawn per loser and per coordinate; a tie goes to the first particle of the pair.
- With an odd m the particle left unpaired passes unchanged.
- No velocity clamp (the publication has none); positions are clamped to the flight space.
- The swarm size is the caller's `particles`; the paper ran m = 200.
- Budget: m evaluations for the initial swarm, then m // 2 (the losers) per iteration.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mission_planner.optimizers.base import OptimizerResult, Tracker
from mission_planner.optimizers.params import check_params


class CSO:
    """Competitive swarm optimizer: pairwise competitions, losers learn from winners (Cheng & Jin 2015)."""

    name = "cso"
    defaults: dict[str, Any] = {"feasibility_first": False, "phi": 0.15}

    def run(self, problem, rng: np.random.Generator, iterations: int, particles: int, seed: int | None = None,
            callback=None, termination=None, **params: Any) -> OptimizerResult:
        """Run `iterations` iterations of `particles` particles; randomness only from `rng`."""
        p = check_params(self.name, self.defaults, params)
        if particles < 2:
            raise ValueError(f"cso: needs at least 2 particles (got {particles})")
        tr = Tracker(problem, self.name, seed, p, termination=termination, rank_scores=p["feasibility_first"])
        x = problem.initial_swarm(particles, rng)
        m = len(x)
        half = m // 2
        v = np.zeros_like(x)
        f_x, _ = tr.evaluate(x)
        tr.end_iteration()
        if callback is not None:
            callback(0, tr)
        for it in tr.iterations(iterations):
            perm = rng.permutation(m)
            a, b = perm[:half], perm[half:2 * half]
            a_wins = f_x[a] <= f_x[b]
            win = np.where(a_wins, a, b)
            lose = np.where(a_wins, b, a)
            xbar = x.mean(axis=0)
            shape = (half, *x.shape[1:])
            r1, r2, r3 = rng.random(shape), rng.random(shape), rng.random(shape)
            xl = x[lose]
            v[lose] = r1 * v[lose] + r2 * (x[win] - xl) + p["phi"] * r3 * (xbar - xl)
            x[lose] = problem.clip(xl + v[lose])
            f_x[lose], _ = tr.evaluate(x[lose])
            tr.end_iteration()
            if callback is not None:
                callback(it, tr)
        return tr.result()
