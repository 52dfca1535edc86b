"""CCPSO2, cooperatively coevolving particle swarms (SPEC.md §7, Table 5 baseline: m = 200, p = 0.5,
S = {2, 5, 10, 20, 50, 100}).

X. Li and X. Yao, "Cooperatively coevolving particle swarms for large scale optimization", IEEE Trans.
Evolutionary Computation 16(2), pp. 210–224, 2012 (Algorithm 2 there). The decision vector is split at
random into K groups of s; swarm j optimises group j of every particle, each candidate evaluated in
the context vector ŷ (the best route so far with only group j replaced, b(j, z)). Each particle's
local best ŷ'_i is the best of its ring neighbours' pbests (i − 1, i, i + 1); positions move by

    x_i,d ← y_i,d + C(1)·|y_i,d − ŷ'_i,d|     with probability p (Cauchy)
    x_i,d ← ŷ'_i,d + N(0, 1)·|y_i,d − ŷ'_i,d|  otherwise (Gaussian)

and s is redrawn from S whenever an iteration did not improve F(ŷ).

Choices where the publication or the paper leaves it open:
- Groups hold whole waypoints (3 coordinates each), as the DCA*PSO groups of SPEC.md §2/§4 do: the
  sizes in S count waypoints (Nw = 100 in case III makes S's largest entry the whole route). Sizes
  larger than Nw are dropped; if none is left, s = Nw. K = ⌈Nw/s⌉ (the last group is smaller when s
  does not divide Nw).
- The waypoint indices are permuted at random every iteration (the publication's random grouping);
  the first s is drawn uniformly from S.
- Initial positions: `problem.initial_swarm(m)`; pbests y = x; ŷ = the best initial particle.
- Swarms are processed one after another within an iteration, so swarm j sees the context that
  swarms 1..j − 1 improved (the publication's loop order); all positions move after the last swarm.
- Per swarm both b(j, x_i) and b(j, y_i) are evaluated (the context has changed since y_i was last
  scored): 2·m·K evaluations per iteration; the initial swarm costs m.
- Positions are clamped to the flight space after the move (the publication leaves bounds open).
- The swarm size is the caller's `particles`; the paper ran m = 200.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from mission_planner.optimizers.base import OptimizerResult, Tracker
from mission_planner.optimizers.params import check_params


def usable_group_sizes(sizes, n_waypoints: int) -> list[int]:
    """The group sizes of S that fit Nw waypoints (at least [Nw])."""
    ok = sorted({int(s) for s in sizes if 1 <= int(s) <= n_waypoints})
    return ok or [n_waypoints]


class CCPSO2:
    """Cooperative coevolution PSO with random grouping and Cauchy/Gaussian sampling (Li & Yao 2012)."""

    name = "ccpso2"
    defaults: dict[str, Any] = {"feasibility_first": False, "p": 0.5, "group_sizes": [2, 5, 10, 20, 50, 100]}

    def run(self, problem, rng: np.random.Generator, iterations: int, particles: int, seed: int | None = None,
            callback=None, termination=None, **params: Any) -> OptimizerResult:
        """Run `iterations` iterations of `particles` particles; randomness only from `rng`."""
        p = check_params(self.name, self.defaults, params)
        tr = Tracker(problem, self.name, seed, p, termination=termination, rank_scores=p["feasibility_first"])
        x = problem.initial_swarm(particles, rng)
        m, nw, _ = x.shape
        sizes = usable_group_sizes(p["group_sizes"], nw)
        f_x, _ = tr.evaluate(x)
        y = x.copy()
        ib = int(np.argmin(f_x))
        context, f_context = x[ib].copy(), float(f_x[ib])
        s = sizes[int(rng.integers(0, len(sizes)))]
        f_before = f_context
        tr.end_iteration()
        if callback is not None:
            callback(0, tr)
        rows = np.arange(m)
        for it in tr.iterations(iterations):
            if it > 1 and not f_context < f_before:
                s = sizes[int(rng.integers(0, len(sizes)))]
            f_before = f_context
            perm = rng.permutation(nw)
            lbest = np.empty_like(y)
            for k in range(math.ceil(nw / s)):
                idx = perm[k * s:(k + 1) * s]
                both = np.broadcast_to(context, (2 * m, nw, 3)).copy()
                both[:m, idx] = x[:, idx]  # b(j, x_i)
                both[m:, idx] = y[:, idx]  # b(j, y_i)
                f_both, _ = tr.evaluate(both)
                fx, fy = f_both[:m], f_both[m:]
                better = fx < fy
                y[np.ix_(better, idx)] = x[np.ix_(better, idx)]
                fy = np.minimum(fx, fy)
                jb = int(np.argmin(fy))
                if fy[jb] < f_context:  # the swarm's best improves ŷ's part j
                    context[idx] = y[jb, idx]
                    f_context = float(fy[jb])
                # ring topology: the best of y_{i−1}, y_i, y_{i+1} by F in context
                nb = np.stack([(rows - 1) % m, rows, (rows + 1) % m], axis=1)
                pick = nb[rows, np.argmin(fy[nb], axis=1)]
                lbest[:, idx] = y[pick[:, None], idx[None, :]]
            spread = np.abs(y - lbest)
            cauchy = rng.random(x.shape) <= p["p"]
            x = np.where(cauchy, y + rng.standard_cauchy(x.shape) * spread,
                         lbest + rng.standard_normal(x.shape) * spread)
            x = problem.clip(x)
            tr.end_iteration()
            if callback is not None:
                callback(it, tr)
        return tr.result()
