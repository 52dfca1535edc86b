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

from mission_planner.optimizers.base import OptimizerResult, Tracker
from mission_planner.optimizers.params import check_params


def velocity_limit(problem, vmax_frac: float) -> np.ndarray | None:
    """Per-coordinate velocity bound (Nw, 3), or None when `vmax_frac` ≤ 0 (no clamp)."""
    if vmax_frac <= 0:
        return None
    return vmax_frac * (problem.upper - problem.lower)


def clamp_velocity(v: np.ndarray, vmax: np.ndarray | None) -> np.ndarray:
    """v clamped to ±vmax (unchanged when vmax is None)."""
    return v if vmax is None else np.clip(v, -vmax, vmax)


def update_pbest(x: np.ndarray, f_x: np.ndarray, pbest: np.ndarray, f_pbest: np.ndarray) -> np.ndarray:
    """Greedy personal-best update in place: pbest_i ← x_i where F(x_i) < F(pbest_i). Returns the mask."""
    better = f_x < f_pbest
    pbest[better] = x[better]
    f_pbest[better] = f_x[better]
    return better


def move(problem, tr, x: np.ndarray, v: np.ndarray, vmax: np.ndarray | None, pbest: np.ndarray,
         f_pbest: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The step every PSO variant shares after its velocity rule: clamp v, move x into the space,
    evaluate the swarm and update the personal bests. Returns (x, v, improved mask)."""
    v = clamp_velocity(v, vmax)
    x = problem.clip(x + v)
    f_x, _ = tr.evaluate(x)
    return x, v, update_pbest(x, f_x, pbest, f_pbest)


def start_swarm(problem, rng: np.random.Generator, name: str, seed, params: dict, particles: int, callback):
    """What every PSO variant does first: its Tracker, velocity limit, the paper's initial swarm (36)–(37)
    evaluated as iteration 0, zero velocities and pbest = x. Returns (tr, vmax, x, v, pbest, f_pbest)."""
    tr = Tracker(problem, name, seed, params)
    vmax = velocity_limit(problem, params["vmax_frac"])
    x = problem.initial_swarm(particles, rng)
    f_x, _ = tr.evaluate(x)
    close_iteration(tr, 0, callback)
    return tr, vmax, x, np.zeros_like(x), x.copy(), f_x.copy()


def close_iteration(tr, it: int, callback) -> None:
    """Record the iteration's gbest and report it."""
    tr.end_iteration()
    if callback is not None:
        callback(it, tr)


class PSO:
    """Global-best PSO with constriction coefficients (Kennedy & Eberhart 1995; Clerc & Kennedy 2002)."""

    name = "pso"
    defaults: dict[str, Any] = {"w": 0.7298, "c1": 1.4960, "c2": 1.4960, "vmax_frac": 0.2}

    def run(self, problem, rng: np.random.Generator, iterations: int, particles: int, seed: int | None = None,
            callback=None, **params: Any) -> OptimizerResult:
        """Run `iterations` iterations of `particles` particles; randomness only from `rng`."""
        p = check_params(self.name, self.defaults, params)
        tr, vmax, x, v, pbest, f_pbest = start_swarm(problem, rng, self.name, seed, p, particles, callback)
        for it in range(1, iterations + 1):
            r1 = rng.random(x.shape)
            r2 = rng.random(x.shape)
            v = p["w"] * v + p["c1"] * r1 * (pbest - x) + p["c2"] * r2 * (tr.best_route - x)
            x, v, _ = move(problem, tr, x, v, vmax, pbest, f_pbest)
            close_iteration(tr, it, callback)
        return tr.result()
