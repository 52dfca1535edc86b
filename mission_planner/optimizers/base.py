"""One interface for every optimizer: a `Problem`, a seed, parameters in; an `OptimizerResult` out.

An optimizer is a class with a `name`, a `defaults` dict (the paper's parameters, SPEC.md §7) and
`run(problem, rng, iterations, particles, **params) -> OptimizerResult`. It evaluates whole swarms at
once through `problem.evaluate` (routes shaped (particles, waypoints, 3)), never particle by particle.
Adding an algorithm is one module and one line in `mission_planner.optimizers.REGISTRY`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mission_planner.cost import PE


@dataclass
class OptimizerResult:
    """What every optimizer returns (the route excludes S and T: shape (Nw, 3) in the planning frame)."""

    algorithm: str
    seed: int | None
    route: np.ndarray
    cost: float
    terms: dict[str, float]
    feasible: bool
    history: list[float]  # gbest F after each iteration (index 0 = after initialisation)
    gc: int | None  # first iteration whose gbest was feasible (0 = initial swarm), None if never
    evaluations: int  # full-route evaluations (a group-cost evaluation of the window counts as its share)
    runtime_s: float
    params: dict[str, Any] = field(default_factory=dict)
    stopped_by: str = "iterations"  # or "evaluations" / "time" (Termination)


INFEASIBLE_RANK = PE  # an infeasible route ranks as if it carried one more penalty


@dataclass(frozen=True)
class Termination:
    """When a run stops, apart from its `iterations` (which also drive the algorithms' schedules): once
    `max_evaluations` full-route evaluations are spent or `max_time_s` of wall time has passed, checked
    before each iteration (as pymoo's termination criteria sit apart from its algorithms)."""

    max_evaluations: int | None = None
    max_time_s: float | None = None
    stall_iterations: int | None = None  # "stall": gbest feasible and F not improved by stall_tol over this many
    stall_tol: float = 1e-3  # relative

    def reached(self, tracker) -> str | None:
        """"evaluations" or "time" once that budget is spent, "stall" once gbest is feasible and its F has
        improved by less than `stall_tol` (relative) over the last `stall_iterations` iterations, else None."""
        if self.max_evaluations is not None and tracker.evaluations >= self.max_evaluations:
            return "evaluations"
        if self.max_time_s is not None and time.perf_counter() - tracker._t0 >= self.max_time_s:
            return "time"
        k = self.stall_iterations
        if k is not None and tracker.best_feasible and len(tracker.history) > k:
            old, now = tracker.history[-k - 1], tracker.history[-1]
            if old - now <= self.stall_tol * abs(now):
                return "stall"
        return None


def rank(costs, feasible):
    """The order optimizers compare routes by: F, plus Pe for an infeasible route (feasibility first
    for any route whose F is below Pe + 1, i.e. every reasonable one)."""
    return np.asarray(costs, dtype=float) + INFEASIBLE_RANK * ~np.asarray(feasible, dtype=bool)


class Tracker:
    """Book-keeping every optimizer shares: gbest, history, Gc, evaluation count, wall time.

    Call `update(routes, costs, feasible)` with each evaluated swarm and `end_iteration()` once per
    iteration; `result()` builds the `OptimizerResult`.
    """

    def __init__(self, problem, algorithm: str, seed: int | None, params: dict[str, Any],
                 feasibility_first: bool = True, termination: Termination | None = None, rank_scores: bool = False):
        self.problem = problem
        # `evaluate` hands the optimizer `rank` (F + Pe where infeasible) instead of F: every comparison it
        # makes (pbest, selection, competitions) is then feasibility first (the baselines' option).
        self.rank_scores = rank_scores
        self.termination = termination
        self.stopped_by = "iterations"
        self.feasibility_first = feasibility_first
        self.algorithm = algorithm
        self.seed = seed
        self.params = params
        self.best_route: np.ndarray | None = None
        self.best_cost = np.inf
        self.best_feasible = False
        self.history: list[float] = []
        self.gc: int | None = None
        self.evaluations = 0
        self._t0 = time.perf_counter()

    def evaluate(self, routes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Total cost and feasibility of a swarm (counts evaluations, updates gbest); with `rank_scores`
        the scores returned are `rank` (feasibility first), gbest and the reports keep F."""
        costs, feasible = self.problem.evaluate(routes)
        self.evaluations += len(routes)
        self.offer(routes, costs, feasible)
        return (rank(costs, feasible) if self.rank_scores else costs), feasible

    def offer(self, routes: np.ndarray, costs: np.ndarray, feasible: np.ndarray) -> None:
        """Take the best of already evaluated routes as gbest if it beats the current one.

        "Best" is feasibility first, then F (`rank`): a feasible route is never given up for an
        infeasible one of lower F. F itself is unchanged; J_threat carries no penalty constant in
        the paper's F, so without this rule a route clipping a threat (F + 0.01) would displace a
        feasible detour.
        """
        if self.feasibility_first:
            ranks = rank(costs, feasible)
            current = self.best_cost + (0.0 if self.best_feasible else INFEASIBLE_RANK)  # `rank` of gbest
        else:
            ranks, current = np.asarray(costs, dtype=float), self.best_cost
        i = int(np.argmin(ranks))
        if ranks[i] < current:
            self.best_cost = float(costs[i])
            self.best_route = routes[i].copy()
            self.best_feasible = bool(feasible[i])

    def iterations(self, last: int, first: int = 1):
        """The iteration numbers first..last, ending sooner when the termination's budget is spent."""
        for it in range(first, last + 1):
            reason = self.termination.reached(self) if self.termination is not None else None
            if reason is not None:
                self.stopped_by = reason
                return
            yield it

    def end_iteration(self) -> None:
        """Record gbest after one iteration (the first call records the initial swarm, iteration 0)."""
        if self.best_feasible and self.gc is None:
            self.gc = len(self.history)
        self.history.append(self.best_cost)

    def result(self) -> OptimizerResult:
        terms = self.problem.terms(self.best_route[None])
        return OptimizerResult(
            algorithm=self.algorithm, seed=self.seed, route=self.best_route.copy(),
            cost=self.best_cost, terms={k: float(v[0]) for k, v in terms.items()},
            feasible=self.best_feasible, history=list(self.history), gc=self.gc,
            evaluations=int(round(self.evaluations)), runtime_s=time.perf_counter() - self._t0,
            params=dict(self.params), stopped_by=self.stopped_by)
