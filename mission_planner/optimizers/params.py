"""Algorithm parameters, declared once with their ranges, and the one check every route into an
optimizer passes (a scenario's `[planner.params]`, `plan --param`, a direct `run_optimizer` call).

A parameter's kind is its default's (bool, int, float, list of int); `RANGES` gives the closed
interval a number (or every list element) must lie in. The same name means the same thing in every
algorithm (w, c1, c2 and vmax_frac are the PSO family's inertia, acceleration and velocity clamp), so
one table serves them all; a test holds every default of every algorithm inside its range.
"""

from __future__ import annotations

import difflib
import math
from typing import Any

from mission_planner.errors import ParameterError

INF = math.inf
RANGES: dict[str, tuple[float, float]] = {
    # the PSO family: inertia, acceleration coefficients, velocity clamp as a fraction of the space (0: none)
    "w": (0.0, 2.0), "c1": (0.0, 4.0), "c2": (0.0, 4.0), "vmax_frac": (0.0, 1.0),
    "w_min": (0.0, 2.0), "w_max": (0.0, 2.0), "w_start": (0.0, 2.0), "w_end": (0.0, 2.0),
    "c3_min": (0.0, 4.0), "c3_max": (0.0, 4.0),
    # DE's scale factor and crossover rate; QPSO's contraction–expansion coefficient
    "F": (0.0, 2.0), "Cr": (0.0, 1.0), "beta_start": (0.0, 2.0), "beta_end": (0.0, 2.0),
    # AIWPSO's mutation spread (a fraction of the space), CSO's social factor, CCPSO2's Cauchy share
    "sigma_start": (0.0, 1.0), "sigma_end": (0.0, 1.0), "phi": (0.0, 1.0), "p": (0.0, 1.0),
    "group_sizes": (1, INF),
    # DMS-PSO: sub-swarm size, iterations between regroupings, share of iterations in the global phase
    "subswarm": (1, INF), "regroup": (1, INF), "global_frac": (0.0, 1.0),
    # SL-PSO: learning-probability exponent, social-influence factor, the formulas' base swarm size M
    "alpha": (0.0, 10.0), "beta": (0.0, 1.0), "m_base": (1, INF),
    # DCA*PSO: group-count spread and bounds (0: Nw / from the route), initial swarm spread, the weight
    # of metres inside threats under feasibility-first
    "sigma": (0.0, 100.0), "groups_min": (1, INF), "groups_max": (0, INF), "g0": (0, INF),
    "init_spread": (0.0, 1.0), "threat_weight": (0.0, 1e6),
}


def _suggest(word: str, choices) -> str:
    close = difflib.get_close_matches(str(word), list(choices), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def check_params(name: str, defaults: dict[str, Any], params: dict[str, Any], where: str = "") -> dict[str, Any]:
    """`defaults` overridden by `params`, each given value checked against its kind and range; anything
    wrong is a ParameterError beginning with `where` (e.g. "scenario.toml: [planner.params]")."""
    lead = f"{where} " if where else ""
    for key, value in params.items():
        if key not in defaults:
            raise ParameterError(f"{lead}unknown parameter {key!r} for {name}{_suggest(key, defaults)}; allowed: "
                                 f"{', '.join(defaults) or 'none'}", key, value)
        default = defaults[key]
        lo, hi = RANGES.get(key, (-INF, INF))
        bounds = f"[{lo:g}, {hi:g}]" if hi < INF else f"≥ {lo:g}"
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise ParameterError(f"{lead}{key} = {value!r}: must be true or false", key, value)
        elif isinstance(default, (list, tuple)):
            if not isinstance(value, list) or not value or not all(_number(v) and float(v).is_integer()
                                                                   and lo <= v <= hi for v in value):
                raise ParameterError(f"{lead}{key} = {value!r}: must be a list of whole numbers {bounds}", key, value)
        elif isinstance(default, int):
            if not (_number(value) and float(value).is_integer() and lo <= value <= hi):
                raise ParameterError(f"{lead}{key} = {value!r}: must be a whole number {bounds}", key, value)
            value = int(value)
        else:
            if not (_number(value) and lo <= value <= hi):
                raise ParameterError(f"{lead}{key} = {value!r}: must be a finite number {bounds}", key, value)
            value = float(value)
        params = {**params, key: value}
    return {**defaults, **params}
