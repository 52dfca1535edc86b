"""Every optimizer in REGISTRY on a small real scenario (built-in Jacksboro DEM, three threats).

Well-formed results, reproducibility per seed, the documented evaluation budgets, improvement over the
initial swarm and a success rate over seeds (not an exact path), and the vectorised helpers.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from mission_planner.cost import Problem
from mission_planner.optimizers import REGISTRY, ParameterError, resolve, run_optimizer
from mission_planner.optimizers.ccpso2 import usable_group_sizes
from mission_planner.optimizers.de import distinct_indices
from mission_planner.optimizers.dmspso import subswarm_bests
from mission_planner.optimizers.params import RANGES
from mission_planner.scenario import scenario_from_dict

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "jacksboro.toml"
NW, M, T = 5, 30, 40  # small: the whole file runs in seconds
ALL = sorted(REGISTRY)
BASELINES = [n for n in ALL if n != "dcastar-pso"]


@pytest.fixture(scope="module")
def problem() -> Problem:
    data = tomllib.loads(EXAMPLE.read_text())
    data["planner"].update(waypoints=NW, particles=M, iterations=T)
    return Problem(scenario_from_dict(data, EXAMPLE), NW, 6)


@pytest.fixture(scope="module")
def runs(problem):
    """Ten seeds per algorithm, run once for the module."""
    return {name: [run_optimizer(name, problem, seed, T, M) for seed in range(10)] for name in ALL}


@pytest.mark.parametrize("name", ALL)
def test_result_is_well_formed(problem, name):
    seen = []
    res = run_optimizer(name, problem, 3, T, M, callback=lambda it, tr: seen.append((it, tr.best_feasible)))
    assert res.algorithm == name == REGISTRY[name].name
    assert res.seed == 3
    assert [it for it, _ in seen] == list(range(T + 1))
    assert len(res.history) == T + 1
    assert np.all(np.diff(res.history) <= 0), "gbest history must not increase"
    assert res.route.shape == (NW, 3)
    assert np.all(res.route >= problem.lower) and np.all(res.route <= problem.upper)
    f, feas = problem.evaluate(res.route[None])
    assert res.cost == pytest.approx(float(f[0]), rel=1e-12)
    assert res.history[-1] == pytest.approx(res.cost, rel=1e-12)
    assert res.feasible == bool(feas[0])
    assert sum(res.terms.values()) == pytest.approx(res.cost, rel=1e-9)
    first = next((it for it, ok in seen if ok), None)
    assert res.gc == first
    if res.feasible:
        assert res.gc is not None and 0 <= res.gc <= T
    else:
        assert res.gc is None
    assert res.evaluations >= M * (T + 1) // 2
    assert res.runtime_s > 0


@pytest.mark.parametrize("name", ALL)
def test_same_seed_same_route_different_seed_differs(problem, name):
    a = run_optimizer(name, problem, 11, 15, 20)
    b = run_optimizer(name, problem, 11, 15, 20)
    c = run_optimizer(name, problem, 12, 15, 20)
    np.testing.assert_array_equal(a.route, b.route)
    assert a.history == b.history and a.evaluations == b.evaluations
    assert not np.array_equal(a.route, c.route)


@pytest.mark.parametrize("name", ALL)
def test_no_global_random_state(problem, name):
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    run_optimizer(name, problem, 0, 5, 12)
    np.testing.assert_array_equal(np.random.get_state()[1], before)


@pytest.mark.parametrize("name", ALL)
def test_improves_and_success_rate(runs, name):
    res = runs[name]
    assert all(r.history[-1] < r.history[0] for r in res), "every run improves on the initial swarm's best"
    feasible = sum(r.feasible for r in res)
    assert feasible >= 5, f"{name}: feasible in {feasible}/10 runs"
    assert float(np.median([r.cost for r in res])) < 2.0
    assert float(np.mean([r.cost for r in res])) < 0.6 * float(np.mean([r.history[0] for r in res]))


@pytest.mark.parametrize("name", BASELINES)
def test_initial_swarm_is_the_papers(problem, name):
    """Iteration 0 is `problem.initial_swarm(m)` for every baseline (the same start for all)."""
    x0 = problem.initial_swarm(M, np.random.default_rng(5))
    f0, _ = problem.evaluate(x0)
    assert run_optimizer(name, problem, 5, 1, M).history[0] == pytest.approx(float(f0.min()))


BUDGET = {  # documented evaluations per run: m initial + per-iteration cost
    "pso": lambda m, t: m * (t + 1),
    "de": lambda m, t: m * (t + 1),
    "qpso": lambda m, t: m * (t + 1),
    "psopc": lambda m, t: m * (t + 1),
    "dmspso": lambda m, t: m * (t + 1),
    "aiwpso": lambda m, t: m * (t + 1) + t,
    "cso": lambda m, t: m + t * (m // 2),
}


@pytest.mark.parametrize("name", BASELINES)
def test_evaluation_budget(runs, name):
    r = runs[name][0]
    if name in BUDGET:
        assert r.evaluations == BUDGET[name](M, T)
    elif name == "slpso":
        assert M <= r.evaluations <= M + T * (M - 1)
    elif name == "ccpso2":  # 2·m·K per iteration, K = ⌈Nw/s⌉ for s ∈ S ∩ [1, Nw] = {2, 5}
        per_iter = (r.evaluations - M) / T
        assert 2 * M * 1 <= per_iter <= 2 * M * 3
        assert (r.evaluations - M) % (2 * M) == 0


@pytest.mark.parametrize("name", BASELINES)
def test_defaults_and_unknown_parameter(problem, name):
    opt = REGISTRY[name]
    assert opt.defaults and all(isinstance(k, str) for k in opt.defaults)
    with pytest.raises(ParameterError, match="nonsense"):
        run_optimizer(name, problem, 0, 2, 12, nonsense=1.0)
    assert (opt.run.__doc__ or "") and (type(opt).__doc__ or "")
    module_doc = __import__(type(opt).__module__, fromlist=["_"]).__doc__
    assert "SPEC.md §7" in module_doc and "per iteration" in module_doc  # cites the paper, states the budget


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_every_default_is_declared_and_inside_its_range(name):
    for key, value in REGISTRY[name].defaults.items():
        if isinstance(value, bool):  # a switch: its kind is its declaration
            continue
        assert key in RANGES, f"{name}: {key} has no declared range"
        lo, hi = RANGES[key]
        values = value if isinstance(value, list) else [value]
        assert all(lo <= float(v) <= hi for v in values), (name, key, value)
    assert resolve(name, {})[1] == REGISTRY[name].defaults


@pytest.mark.parametrize("name, params, needle", [
    ("pso", {"w": -0.1}, "w = -0.1: must be a finite number [0, 2]"),
    ("pso", {"c1": float("nan")}, "c1 = nan"),
    ("pso", {"vmax_frac": True}, "vmax_frac = True"),
    ("dcastar-pso", {"dc": 1}, "dc = 1: must be true or false"),
    ("dcastar-pso", {"groups_min": 2.5}, "groups_min = 2.5: must be a whole number ≥ 1"),
    ("dcastar-pso", {"groups_min": 0}, "groups_min = 0"),
    ("ccpso2", {"group_sizes": [2, 0]}, "group_sizes = [2, 0]: must be a list of whole numbers ≥ 1"),
    ("ccpso2", {"group_sizes": []}, "group_sizes = []"),
    ("dmspso", {"global_frac": 1.5}, "global_frac = 1.5"),
    ("dcastar-pso", {"threat_wieght": 5}, "did you mean 'threat_weight'"),
    ("dcastar", {}, "unknown algorithm 'dcastar'; choose one of dcastar-pso"),
])
def test_resolve_refuses_parameters_outside_their_declaration(name, params, needle):
    with pytest.raises(ParameterError) as info:
        resolve(name, params, where="scen.toml: [planner.params]")
    assert str(info.value).startswith("scen.toml: [planner.params] ") and needle in str(info.value), str(info.value)
    assert info.value.exit_code == 2


def test_resolve_converts_whole_numbers():
    _, p = resolve("dcastar-pso", {"groups_min": 2.0, "w": 1})
    assert p["groups_min"] == 2 and isinstance(p["groups_min"], int) and p["w"] == 1.0 and isinstance(p["w"], float)


def test_papers_parameters_are_the_defaults():
    d = {n: REGISTRY[n].defaults for n in BASELINES}
    assert (d["pso"]["w"], d["pso"]["c1"], d["pso"]["c2"]) == (0.7298, 1.4960, 1.4960)
    assert (d["de"]["F"], d["de"]["Cr"]) == (0.4, 0.9)
    assert (d["qpso"]["beta_start"], d["qpso"]["beta_end"]) == (0.7, 0.3)
    assert (d["aiwpso"]["w_min"], d["aiwpso"]["w_max"]) == (0.0, 1.0)
    assert (d["psopc"]["w_start"], d["psopc"]["w_end"], d["psopc"]["c1"], d["psopc"]["c2"]) == (0.9, 0.7, 0.5, 0.5)
    assert (d["psopc"]["c3_min"], d["psopc"]["c3_max"]) == (0.4, 0.6)
    assert d["cso"]["phi"] == 0.15
    assert d["ccpso2"]["p"] == 0.5 and d["ccpso2"]["group_sizes"] == [2, 5, 10, 20, 50, 100]
    assert (d["dmspso"]["w"], d["dmspso"]["c1"], d["dmspso"]["c2"]) == (0.729, 1.49445, 1.49445)
    assert (d["dmspso"]["subswarm"], d["dmspso"]["regroup"]) == (3, 5)
    assert (d["slpso"]["alpha"], d["slpso"]["beta"]) == (0.5, 0.01)


def test_parameters_change_the_run(problem):
    a = run_optimizer("pso", problem, 1, 10, 20)
    b = run_optimizer("pso", problem, 1, 10, 20, w=0.4, vmax_frac=0.05)
    assert not np.array_equal(a.route, b.route)
    assert b.params["w"] == 0.4


# --- vectorised helpers ---------------------------------------------------------------------------
def test_distinct_indices():
    rng = np.random.default_rng(0)
    idx = distinct_indices(rng, 7, 3)
    assert idx.shape == (7, 3)
    for i, row in enumerate(idx):
        assert len(set(row)) == 3 and i not in row
    counts = np.bincount(distinct_indices(rng, 5, 3)[0], minlength=5)  # one row: never itself
    assert counts[0] == 0
    many = np.concatenate([distinct_indices(rng, 6, 3)[2] for _ in range(3000)])
    freq = np.bincount(many, minlength=6) / len(many)
    assert freq[2] == 0 and np.allclose(np.delete(freq, 2), 0.2, atol=0.02)


@pytest.mark.parametrize("m", [60, 61, 62, 3, 1])
def test_subswarm_bests_matches_a_loop(m):
    rng = np.random.default_rng(m)
    perm = rng.permutation(m)
    f = rng.random(m)
    got = subswarm_bests(perm, f, 3)
    for start in range(0, m, 3):
        members = perm[start:start + 3]
        assert np.all(got[members] == members[np.argmin(f[members])])


def test_usable_group_sizes():
    assert usable_group_sizes([2, 5, 10, 20, 50, 100], 7) == [2, 5]
    assert usable_group_sizes([2, 5, 10, 20, 50, 100], 100) == [2, 5, 10, 20, 50, 100]
    assert usable_group_sizes([2, 5], 1) == [1]


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_an_evaluation_budget_ends_every_algorithm_early_and_reproducibly(problem, name):
    """base.Termination: checked before each iteration, so a run spends its budget and at most one more
    iteration; the same seed and budget give the same route."""
    full = run_optimizer(name, problem, 3, 40, M)
    budget = full.evaluations // 4
    a = run_optimizer(name, problem, 3, 40, M, max_evaluations=budget)
    b = run_optimizer(name, problem, 3, 40, M, max_evaluations=budget)
    assert full.stopped_by == "iterations" and a.stopped_by == "evaluations"
    per_iteration = full.evaluations / len(full.history)
    assert budget <= a.evaluations <= budget + 3 * per_iteration, (budget, a.evaluations, per_iteration)
    assert len(a.history) < len(full.history)
    assert np.array_equal(a.route, b.route) and a.cost == b.cost


def test_a_time_budget_ends_a_run_and_bad_budgets_are_refused(problem):
    r = run_optimizer("dcastar-pso", problem, 1, 100000, M, max_time_s=0.3)
    assert r.stopped_by == "time" and r.runtime_s < 5.0 and len(r.history) < 100000
    for bad in ({"max_evaluations": 0}, {"max_time_s": float("nan")}, {"max_evaluations": True}):
        with pytest.raises(ParameterError, match=next(iter(bad))):
            run_optimizer("pso", problem, 1, 5, M, **bad)


@pytest.mark.parametrize("name", BASELINES)
def test_baselines_compare_feasibility_first_as_an_option(problem, name, monkeypatch):
    """`feasibility_first=true` (off by default, the paper's baselines): every score the algorithm compares
    is `rank` (F + Pe where infeasible), so a feasible route beats an infeasible one of lower F in its
    pbest, selection and competitions too, not only in gbest; F and the reports are unchanged. Off, the
    run is the same as without the option."""
    from mission_planner.optimizers import base

    seen: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    real = base.Tracker.evaluate

    def spy(self, routes):
        scores, feasible = real(self, routes)
        seen.append((scores.copy(), *self.problem.evaluate(routes)))  # (the algorithm may write into scores)
        return scores, feasible

    monkeypatch.setattr(base.Tracker, "evaluate", spy)
    on = run_optimizer(name, problem, seed=4, iterations=8, particles=24, feasibility_first=True)
    assert seen and all(np.array_equal(s, base.rank(f, ok)) for s, f, ok in seen)
    assert any((~ok).any() for _, _, ok in seen)  # the ranking had infeasible routes to push back
    assert math.isclose(on.cost, float(problem.evaluate(on.route[None])[0][0]))
    seen.clear()
    off = run_optimizer(name, problem, seed=4, iterations=8, particles=24)
    assert all(np.array_equal(s, f) for s, f, _ in seen)
    explicit = run_optimizer(name, problem, seed=4, iterations=8, particles=24, feasibility_first=False)
    assert np.array_equal(off.route, explicit.route) and off.cost == explicit.cost
