"""The operators the swarm optimizers share, apart from their own update rules (as pyswarms keeps its
operators apart from its optimizers): the start (the paper's initial swarm (36)–(37) evaluated as
iteration 0), the velocity bound, the move into the flight space with its evaluation, the greedy
personal-best update, the close of an iteration. Termination is `base.Termination`, ranking
`base.rank`."""

from __future__ import annotations

import numpy as np

from mission_planner.optimizers.base import Tracker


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


def start_swarm(problem, rng: np.random.Generator, name: str, seed, params: dict, particles: int, callback,
                termination=None):
    """What every PSO variant does first: its Tracker, velocity limit, the paper's initial swarm (36)–(37)
    evaluated as iteration 0, zero velocities and pbest = x. Returns (tr, vmax, x, v, pbest, f_pbest)."""
    tr = Tracker(problem, name, seed, params, termination=termination,
                 rank_scores=bool(params.get("feasibility_first", False)))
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
