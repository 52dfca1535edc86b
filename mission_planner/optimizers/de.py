"""DE/rand/1/bin, differential evolution (SPEC.md §7, Table 3 baseline: F = 0.4, Cr = 0.9).

R. Storn and K. Price, "Differential evolution — a simple and efficient heuristic for global
optimization over continuous spaces", J. Global Optimization 11, pp. 341–359, 1997. For each target
x_i: mutant v = x_r1 + F·(x_r2 − x_r3) with r1, r2, r3, i mutually distinct; binomial crossover
u_j = v_j if rand_j ≤ Cr or j = j_rand else x_ij; greedy selection x_i ← u if F(u) ≤ F(x_i).

Choices where the publication leaves it open:
- Initial population: `problem.initial_swarm(m)` (the paper's (36)–(37)).
- The vector is the 3·Nw coordinates of the free waypoints; crossover is per coordinate (not per
  waypoint) over that flattened vector, with one forced coordinate j_rand per target.
- r1, r2, r3 are drawn uniformly without replacement from the population minus i, independently for
  every target (vectorised: the three smallest of m − 1 uniform keys); needs m ≥ 4.
- Mutants outside the flight space are clamped to it (`problem.clip`) before evaluation.
- Generations are synchronous: all trials are built from the current population, then selected.
- Ties go to the trial (≤), as in Storn & Price, so the population can drift across plateaus.
- Budget: m evaluations for the initial population, then m trials per iteration.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mission_planner.optimizers.base import OptimizerResult, Tracker
from mission_planner.optimizers.params import check_params


def distinct_indices(rng: np.random.Generator, m: int, k: int) -> np.ndarray:
    """(m, k) indices: row i holds k distinct indices drawn uniformly from {0..m−1} \\ {i}."""
    keys = rng.random((m, m))
    np.fill_diagonal(keys, np.inf)
    part = np.argpartition(keys, k - 1, axis=1)[:, :k]  # the k smallest keys, then in key order
    return np.take_along_axis(part, np.argsort(np.take_along_axis(keys, part, axis=1), axis=1), axis=1)


class DE:
    """DE/rand/1/bin (Storn & Price 1997)."""

    name = "de"
    defaults: dict[str, Any] = {"feasibility_first": False, "F": 0.4, "Cr": 0.9}

    def run(self, problem, rng: np.random.Generator, iterations: int, particles: int, seed: int | None = None,
            callback=None, termination=None, **params: Any) -> OptimizerResult:
        """Run `iterations` generations of a population of `particles`; randomness only from `rng`."""
        p = check_params(self.name, self.defaults, params)
        if particles < 4:
            raise ValueError(f"de: needs at least 4 particles (got {particles})")
        tr = Tracker(problem, self.name, seed, p, termination=termination, rank_scores=p["feasibility_first"])
        x = problem.initial_swarm(particles, rng)
        m, nw, _ = x.shape
        dim = 3 * nw
        f_x, _ = tr.evaluate(x)
        tr.end_iteration()
        if callback is not None:
            callback(0, tr)
        rows = np.arange(m)
        for it in tr.iterations(iterations):
            r = distinct_indices(rng, m, 3)
            mutant = x[r[:, 0]] + p["F"] * (x[r[:, 1]] - x[r[:, 2]])
            cross = rng.random((m, dim)) <= p["Cr"]
            cross[rows, rng.integers(0, dim, size=m)] = True
            trial = problem.clip(np.where(cross.reshape(m, nw, 3), mutant, x))
            f_u, _ = tr.evaluate(trial)
            keep = f_u <= f_x
            x[keep] = trial[keep]
            f_x[keep] = f_u[keep]
            tr.end_iteration()
            if callback is not None:
                callback(it, tr)
        return tr.result()
