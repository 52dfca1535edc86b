"""Optimizers behind one interface (`optimizers/base.py`); `REGISTRY` maps each name to its object.

Adding an algorithm is one module and one line here.
"""

from __future__ import annotations

from mission_planner.optimizers.aiwpso import AIWPSO
from mission_planner.optimizers.base import OptimizerResult, Tracker
from mission_planner.optimizers.ccpso2 import CCPSO2
from mission_planner.optimizers.cso import CSO
from mission_planner.optimizers.dcastar_pso import DCAStarPSO
from mission_planner.optimizers.de import DE
from mission_planner.optimizers.dmspso import DMSPSO
from mission_planner.optimizers.pso import PSO
from mission_planner.optimizers.psopc import PSOPC
from mission_planner.optimizers.qpso import QPSO
from mission_planner.optimizers.slpso import SLPSO

REGISTRY = {
    "dcastar-pso": DCAStarPSO(),
    "pso": PSO(),
    "de": DE(),
    "qpso": QPSO(),
    "aiwpso": AIWPSO(),
    "psopc": PSOPC(),
    "cso": CSO(),
    "ccpso2": CCPSO2(),
    "dmspso": DMSPSO(),
    "slpso": SLPSO(),
}


def run_optimizer(name: str, problem, seed: int, iterations: int, particles: int, callback=None,
                  **params) -> OptimizerResult:
    """Run `name` on `problem` with a fresh `numpy.random.Generator(PCG64(seed))`."""
    import numpy as np

    opt = REGISTRY[name]
    rng = np.random.default_rng(seed)
    return opt.run(problem, rng, iterations=iterations, particles=particles, seed=seed, callback=callback,
                   **params)


__all__ = ["REGISTRY", "OptimizerResult", "Tracker", "run_optimizer"]
