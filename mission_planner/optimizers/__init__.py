"""Optimizers behind one interface (`optimizers/base.py`); `REGISTRY` maps each name to its object.

Adding an algorithm is one module and one line here.
"""

from __future__ import annotations

from mission_planner.errors import ParameterError
from mission_planner.optimizers.aiwpso import AIWPSO
from mission_planner.optimizers.base import OptimizerResult, Termination, Tracker
from mission_planner.optimizers.ccpso2 import CCPSO2
from mission_planner.optimizers.cso import CSO
from mission_planner.optimizers.dcastar_pso import DCAStarPSO
from mission_planner.optimizers.de import DE
from mission_planner.optimizers.dmspso import DMSPSO
from mission_planner.optimizers.params import check_params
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


# Bytes a run needs per particle and segment slot (m x (Nw+1) float64 = 8 bytes): about 16 swarm arrays of
# m x Nw x 3 (positions, velocities, personal bests, trials, the routes with S and T, temporaries: 48) and
# 8 sets of the 6 per-segment metrics of m x (Nw+1) (the swarm's, the trials', the repaired ones', the group
# windows and their temporaries: 48). Measured peaks: 18 (cso) to 81 (dcastar-pso) at m = 4000, Nw = 300.
_BYTES_PER_SLOT = 8 * (16 * 3 + 8 * 6)


def memory_estimate(particles: int, waypoints: int) -> int:
    """Bytes a run of `particles` x `waypoints` needs at its peak (see _BYTES_PER_SLOT), an upper estimate."""
    return int(particles) * (int(waypoints) + 1) * _BYTES_PER_SLOT


def machine_memory() -> int | None:
    """This machine's memory in bytes (physical RAM, or a smaller cgroup limit); None where unknown."""
    import os

    sizes = []
    try:
        sizes.append(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, ValueError, OSError):
        pass
    for limit in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            with open(limit) as handle:
                text = handle.read().strip()
        except OSError:
            continue
        if text.isdigit() and int(text) < (1 << 60):
            sizes.append(int(text))
    return min(sizes) if sizes else None


def _gb(n: float) -> str:
    return f"{n / 1e9:.1f} GB"


def check_run(problem, particles: int) -> None:
    """Refuse, before anything is allocated, a run that cannot mean anything or cannot fit: a goal at the
    start (nothing to plan: every optimizer would divide by the zero direct distance), or a swarm whose
    estimated memory exceeds half this machine's."""
    import numpy as np

    from mission_planner.errors import MissionPlannerError

    scenario = getattr(problem, "scenario", None)
    where = f"{scenario.path}: " if getattr(scenario, "path", None) else ""
    start, goal = np.asarray(problem.start, dtype=float), np.asarray(problem.goal, dtype=float)
    apart = float(np.hypot(*(goal[:2] - start[:2])))
    if not apart >= 1.0:
        at = ""
        if scenario is not None:
            lat, lon = (float(v) for v in scenario.to_geodetic(start)[0][:2])
            at = f" ({lat:.6f}, {lon:.6f})"
        raise MissionPlannerError(f"{where}[goal] is at [start]{at}, {apart:.2f} m apart: nothing to plan; "
                                  "put the goal elsewhere (a fixed-wing route needs a start and a goal apart)")
    need = memory_estimate(particles, problem.n_waypoints)
    have = machine_memory()
    if have is not None and need > have / 2:
        raise MissionPlannerError(
            f"{where}[planner] particles = {particles} and waypoints = {problem.n_waypoints} (or --particles, "
            f"--waypoints) need about {_gb(need)} of memory, more than half of this machine's {_gb(have)}; "
            "use fewer particles or waypoints")


def resolve(name: str, params: dict | None = None, where: str = "", where_name: str | None = None):
    """(optimizer, parameters): `name` looked up in REGISTRY and `params` checked against its declared
    parameters and ranges (`params.RANGES`) over its defaults. ParameterError (exit 2) otherwise,
    beginning with `where_name` (an unknown name; default `where`) or `where` (a parameter)."""
    if name not in REGISTRY:
        from mission_planner.optimizers.params import _suggest

        where_name = where if where_name is None else where_name
        lead = f"{where_name} " if where_name else ""
        raise ParameterError(f"{lead}unknown algorithm {name!r}; choose one of {', '.join(REGISTRY)}"
                             f"{_suggest(name, REGISTRY)}", "algorithm", name)
    opt = REGISTRY[name]
    return opt, check_params(name, opt.defaults, dict(params or {}), where)


def run_optimizer(name: str, problem, seed: int, iterations: int, particles: int, callback=None,
                  max_evaluations: int | None = None, max_time_s: float | None = None,
                  stall_iterations: int | None = None, **params) -> OptimizerResult:
    """Run `name` on `problem` with a fresh `numpy.random.Generator(PCG64(seed))`, after `check_run`:
    `iterations` of `particles`, ending sooner once `max_evaluations` or `max_time_s` is spent
    (`base.Termination`; the result's `stopped_by` says which). The same seed and budget in evaluations
    give the same route; a time budget depends on the machine."""
    import numpy as np

    from mission_planner.errors import ParameterError

    opt, params = resolve(name, params)
    for key, value in (("max_evaluations", max_evaluations), ("max_time_s", max_time_s)):
        if value is not None and not (isinstance(value, (int, float)) and not isinstance(value, bool)
                                      and np.isfinite(value) and value > 0):
            raise ParameterError(f"{key} = {value!r}: must be a finite number above 0", key, value)
    check_run(problem, particles)
    rng = np.random.default_rng(seed)
    termination = (None if max_evaluations is None and max_time_s is None and stall_iterations is None
                   else Termination(max_evaluations, max_time_s, stall_iterations))
    return opt.run(problem, rng, iterations=iterations, particles=particles, seed=seed, callback=callback,
                   termination=termination, **params)


__all__ = ["REGISTRY", "OptimizerResult", "ParameterError", "Termination", "Tracker", "check_run", "memory_estimate",
           "resolve", "run_optimizer"]
