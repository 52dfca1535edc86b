"""DCA*PSO and `mission-planner plan` / `show` end to end on the built-in Jacksboro DEM."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from mission_planner.cli import main
from mission_planner.cost import Problem
from mission_planner.optimizers import REGISTRY, run_optimizer
from mission_planner.optimizers.dcastar_pso import astar_route
from mission_planner.scenario import load_scenario

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
JACKSBORO = EXAMPLES / "jacksboro.toml"


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(JACKSBORO)


@pytest.fixture(scope="module")
def problem(scenario):
    return Problem(scenario, n_waypoints=8)


def test_same_seed_same_route_other_seed_other_route(problem):
    a = run_optimizer("dcastar-pso", problem, seed=3, iterations=30, particles=40)
    b = run_optimizer("dcastar-pso", problem, seed=3, iterations=30, particles=40)
    c = run_optimizer("dcastar-pso", problem, seed=4, iterations=30, particles=40)
    assert np.array_equal(a.route, b.route) and a.history == b.history
    assert not np.array_equal(a.route, c.route)


def test_result_is_consistent(problem):
    r = run_optimizer("dcastar-pso", problem, seed=1, iterations=40, particles=50)
    assert len(r.history) == 41
    f, feas = problem.evaluate(r.route[None])
    assert r.cost == pytest.approx(f[0])
    assert r.feasible == bool(feas[0])
    assert r.cost == pytest.approx(r.history[-1])
    assert np.all(r.route >= problem.lower - 1e-9) and np.all(r.route <= problem.upper + 1e-9)
    if r.gc is not None:
        assert r.feasible
    # Initial best is improved on: the straight line over this terrain collides.
    assert r.history[-1] < r.history[0]


def test_mechanisms_can_be_switched_off(problem):
    full = run_optimizer("dcastar-pso", problem, seed=2, iterations=20, particles=30)
    no_dc = run_optimizer("dcastar-pso", problem, seed=2, iterations=20, particles=30, dc=False)
    no_astar = run_optimizer("dcastar-pso", problem, seed=2, iterations=20, particles=30, astar=False)
    # Each switch changes the search (different evaluation budgets and routes).
    assert no_dc.evaluations < full.evaluations
    assert no_astar.evaluations < full.evaluations
    assert not np.array_equal(full.route, no_dc.route)
    assert not np.array_equal(full.route, no_astar.route)


def test_feasible_rate_on_jacksboro(problem):
    """A success-rate bound, not an exact path (OMPL style): most seeds reach a feasible route."""
    results = [run_optimizer("dcastar-pso", problem, seed=s, iterations=60, particles=60) for s in range(6)]
    assert sum(r.feasible for r in results) >= 4
    assert min(r.cost for r in results) < 1.6


def test_astar_particle_takes_layers_from_the_swarm(problem):
    rng = np.random.default_rng(0)
    swarm = problem.initial_swarm(20, rng)
    route = astar_route(problem, swarm)
    for j in range(problem.n_waypoints):
        assert any(np.array_equal(route[j], swarm[c, j]) for c in range(20))


def _astar_reference(problem, swarm, hard=True):
    """(23)–(35) written out in Python as the paper states them (angles by atan2), with the package's own
    segment–sphere and terrain helpers: the layer-by-layer greedy choice of least f (first on ties)."""
    from mission_planner.cost import PE, leg_under, segment_inside, threat_arrays

    tc = threat_arrays(problem.threats)
    tbuf = np.empty(len(problem.threats))
    cmap, rmap, mx0, my0, mstep, z = problem.terrain_args
    rows, cols = z.shape
    zf = z.ravel()

    def hazards(a, b):
        inside = segment_inside(*a, *b, *tc, tbuf)
        under = leg_under(*a, *b, problem.divisions, problem.fk, problem.clearance_m, cmap, rmap, mx0, my0, mstep, zf,
                          rows, cols, problem.ground_bounds)
        return inside, under

    def bad_turn(q, d):
        return abs(math.atan2(q[0] * d[1] - q[1] * d[0], q[0] * d[0] + q[1] * d[1])) > problem.max_turn_rad

    def bad_slope(dz, h):
        return not problem.phi_min <= math.atan2(dz, h) <= problem.phi_max

    goal, route, p, q = problem.goal, [], problem.start, None
    nw = problem.n_waypoints
    for j in range(nw):
        to_goal = float(np.linalg.norm(goal - p))
        scores = []
        for n in swarm[:, j]:
            h = math.hypot(n[0] - p[0], n[1] - p[1])
            f = (math.hypot(h, n[2] - p[2]) + float(np.linalg.norm(goal - n))) / max(to_goal, 1e-9)
            f += (0.5 * (p[2] + n[2]) - problem.z_min) / (problem.z_cost_top - problem.z_min)
            f += PE * (q is not None and bad_turn(q, n[:2] - p[:2])) + PE * bad_slope(n[2] - p[2], h)
            inside, under = hazards(p, n)
            if j == nw - 1:
                ht = math.hypot(goal[0] - n[0], goal[1] - n[1])
                f += PE * (h > 0 and ht > 0 and bad_turn(n[:2] - p[:2], goal[:2] - n[:2]))
                f += PE * bad_slope(goal[2] - n[2], ht)
                i2, u2 = hazards(n, goal)
                inside, under = inside + i2, under + u2
            f += inside / problem.threat_norm + under / problem.divisions + PE * (hard and (inside > 0 or under > 0))
            scores.append(f)
        n = swarm[int(np.argmin(scores)), j]
        if n[0] != p[0] or n[1] != p[1]:
            q = n[:2] - p[:2]
        route.append(n)
        p = n
    return np.array(route)


@pytest.mark.parametrize("case", ["jacksboro", "paper_case_iii"])
def test_astar_particle_is_the_papers_greedy_choice(case, problem):
    """The compiled A* scan (turn and slope compared as cos and tan products, as the cost kernel does; pruned
    where a candidate cannot win) picks, layer by layer, the candidates the paper's f picks with its angles,
    on full-width and narrow swarms of the built-in DEM and of case III (32 threats, a real SRTM tile)."""
    prob = problem if case == "jacksboro" else Problem(load_scenario(EXAMPLES / f"{case}.toml"), n_waypoints=12)
    for seed, spread in ((0, 1.0), (1, 0.2), (2, 0.05), (3, 0.2)):
        rng = np.random.default_rng(seed)
        swarm = prob.initial_swarm(30, rng, spread=spread)
        if seed == 3:  # altitudes anywhere in the space: steep climbs and dives that win on length otherwise
            swarm[..., 2] = rng.uniform(prob.lower[0, 2], prob.upper[0, 2], swarm.shape[:2])
        swarm[[7, 19, 23]] = swarm[[21, 4, 11]]  # repeated particles: ties, which the first candidate wins
        assert np.array_equal(astar_route(prob, swarm), _astar_reference(prob, swarm))
        # Tight limits (3° climb and dive, 20° turns): the penalties decide most layers.
        tight = copy.copy(prob)
        tight.phi_min, tight.phi_max, tight.max_turn_rad = -math.radians(3), math.radians(3), math.radians(20)
        assert np.array_equal(astar_route(tight, swarm), _astar_reference(tight, swarm))


def test_registry_has_the_paper_algorithms():
    assert {"dcastar-pso", "pso", "de", "qpso", "aiwpso", "psopc", "cso", "ccpso2", "dmspso", "slpso"} <= set(REGISTRY)


def _plan(tmp_path, *args):
    out = tmp_path / "route.plan"
    report = tmp_path / "report.json"
    res = CliRunner().invoke(main, ["plan", str(JACKSBORO), "-o", str(out), "--report", str(report), *args])
    return res, out, report


def test_plan_writes_checked_mission_and_report(tmp_path):
    res, out, report = _plan(tmp_path, "--iterations", "60", "--seed", "1")
    assert res.exit_code == 0, res.output
    plan = json.loads(out.read_text())
    assert plan["fileType"] == "Plan" and plan["mission"]["firmwareType"] == 3
    rep = json.loads(report.read_text())
    for key in ("algorithm", "seed", "cost", "feasible", "violations", "gc", "history", "runtime_s", "evaluations",
                "waypoints"):
        assert key in rep
    assert set(rep["cost"]) == {"total", "length", "altitude", "threat", "collision", "turn", "slope"}
    assert rep["feasible"] is True and rep["violations"] == []
    assert len(rep["history"]) == 61
    assert len(rep["waypoints"]) == 12 + 2  # S, Nw waypoints, T
    sc = load_scenario(JACKSBORO)
    assert rep["waypoints"][0]["lat"] == pytest.approx(sc.start_lla[0], abs=1e-9)
    assert rep["waypoints"][-1]["alt_amsl_m"] == pytest.approx(sc.goal_lla[2], abs=1e-6)


def test_plan_names_the_objective_it_minimised(tmp_path):
    """The report says which F `plan` minimised: J_altitude weighted 0.25 by default, the paper's F with
    --altitude-weight 1 (a different route for the same seed); a weight out of range exits 2, nothing written."""
    small = ("--iterations", "10", "--particles", "12", "--seed", "2", "--restarts", "0", "--allow-infeasible")
    res, out, report = _plan(tmp_path, *small)
    rep = json.loads(report.read_text())
    assert res.exit_code in (0, 1) and rep["objective"].startswith("F = J_length + 0.25 × J_altitude"), res.output
    res, out, report = _plan(tmp_path, *small, "--altitude-weight", "1")
    paper = json.loads(report.read_text())
    assert paper["objective"] == "F = J_length + J_altitude + J_threat + C (the paper's (5))"
    assert paper["waypoints"] != rep["waypoints"]
    out.unlink()
    res, out, _ = _plan(tmp_path, *small, "--altitude-weight", "0")
    assert res.exit_code == 2 and "--altitude-weight" in res.output and not out.exists()


def test_plan_flags_override_scenario(tmp_path):
    res, out, report = _plan(tmp_path, "--iterations", "5", "--particles", "20", "--waypoints", "4", "--seed", "7",
                             "--algorithm", "pso", "--allow-infeasible", "--restarts", "0")
    assert res.exit_code in (0, 1), res.output
    rep = json.loads(report.read_text())
    assert rep["algorithm"] == "pso" and rep["seed"] == 7 and rep["waypoint_count"] == 4
    assert len(rep["history"]) == 6 and len(rep["waypoints"]) == 6


def test_infeasible_route_is_not_written_without_allow(tmp_path):
    # One iteration of a tiny swarm cannot clear the ridges: the checker refuses the route (seed 3 with four
    # waypoints leaves every one above the ground, so --allow-infeasible can still build the mission).
    res, out, report = _plan(tmp_path, "--iterations", "1", "--particles", "4", "--waypoints", "4", "--seed", "3",
                             "--param", "astar=false", "--no-repair", "--restarts", "0")
    assert res.exit_code == 1
    assert "violation" in res.output
    assert not out.exists()
    assert json.loads(report.read_text())["feasible"] is False
    res2, out2, _ = _plan(tmp_path, "--iterations", "1", "--particles", "4", "--waypoints", "4", "--seed", "3",
                          "--param", "astar=false", "--allow-infeasible", "--no-repair", "--restarts", "0")
    assert res2.exit_code == 1 and out2.exists()


def test_anytime_planning_runs_again_until_a_route_is_flyable_and_says_so(tmp_path):
    # A small budget (8 iterations of 16 particles): seed 9's first run and the next find no flyable route,
    # the third (seed 9 + 2 x 7919, 18 iterations) does. The same seed gives the same route, restarts included.
    small = ("--iterations", "8", "--particles", "16", "--seed", "9")
    res, out, report = _plan(tmp_path, *small)
    assert res.exit_code == 0, res.output
    runs = json.loads(report.read_text())["anytime"]["runs"]
    assert [(r["seed"], r["iterations"], r["flyable"]) for r in runs] == [
        (9, 8, False), (9 + 7919, 12, False), (9 + 2 * 7919, 18, True)]
    assert "anytime planning: 3 runs" in res.output and "run 2 with seed 7928" in res.output
    first = out.read_bytes()
    # The restarts side by side (forked processes, two at a time) or one after the other on one core: the
    # same runs, the same chosen route.
    for jobs, parallel in (("2", 2), ("1", 0)):
        res, out, report = _plan(tmp_path, *small, "--jobs", jobs)
        anytime = json.loads(report.read_text())["anytime"]
        assert res.exit_code == 0 and out.read_bytes() == first, (jobs, res.output)
        assert [(r["seed"], r["flyable"]) for r in anytime["runs"]] == [(9, False), (7928, False), (15847, True)]
        assert anytime["parallel_restarts"] == parallel
    # switched off: the first run alone, not flyable, nothing written
    res, out, report = _plan(tmp_path / "off" if (tmp_path / "off").mkdir() is None else tmp_path, *small,
                             "--restarts", "0")
    assert res.exit_code == 1 and not out.exists()
    assert [r["seed"] for r in json.loads(report.read_text())["anytime"]["runs"]] == [9]


def test_anytime_planning_does_not_count_compiling_against_its_time_limit(tmp_path, monkeypatch):
    """A fresh install's first plan compiles the kernels inside its first run (~80 s on the 2-core VM), longer than
    the 60 s limit: it used to stop there, unflyable, where a second plan restarted to a flyable route. The first
    run here broadcasts a numba compile of 6.5 s (numba's own event, as `Dispatcher.compile` does) and the limit is
    6 s: the restarts still run, to the flyable third run of the test above, and the report says what compiling
    took, apart."""
    import time

    from numba.core import event

    from mission_planner import planning

    real, calls = planning.plan_route, []

    def compiling_first(*args, **kwargs):
        if not calls:
            with event.trigger_event("numba:compile", data={"dispatcher": None, "args": (), "return_type": None}):
                time.sleep(6.5)
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(planning, "plan_route", compiling_first)
    res, out, report = _plan(tmp_path, "--iterations", "8", "--particles", "16", "--seed", "9", "--jobs", "1",
                             "--time-limit", "6")
    assert res.exit_code == 0, res.output
    anytime = json.loads(report.read_text())["anytime"]
    assert [(r["seed"], r["flyable"]) for r in anytime["runs"]] == [(9, False), (7928, False), (15847, True)]
    assert anytime["compile_s"] >= 6.5 and anytime["runs"][0]["seconds"] < 6.0 and anytime["seconds"] < 6.0
    assert "s more compiling the kernels, not counted" in res.output


@pytest.mark.parametrize("args, needle", [
    (["--algorithm", "nope"], "nope"),
    (["--param", "bogus=1"], "bogus"),
    (["--param", "w"], "KEY=VALUE"),
])
def test_plan_bad_flags_exit_2(tmp_path, args, needle):
    res, out, _ = _plan(tmp_path, *args)
    assert res.exit_code == 2
    assert needle in res.output
    assert not out.exists()


def test_show_draws_png_and_html(tmp_path):
    res, out, _ = _plan(tmp_path, "--iterations", "40")
    assert res.exit_code == 0, res.output
    png = tmp_path / "route.png"
    r = CliRunner().invoke(main, ["show", str(JACKSBORO), str(out), "-o", str(png)])
    assert r.exit_code == 0, r.output
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    html = tmp_path / "route.html"
    r = CliRunner().invoke(main, ["show", str(JACKSBORO), str(out), "-o", str(html), "--html"])
    assert r.exit_code == 0, r.output
    assert "plotly" in html.read_text()[:200000]


def test_route_under_the_ground_is_never_written(tmp_path):
    # Seed 3 leaves a waypoint under the ground: no mission is built even with --allow-infeasible.
    res, out, report = _plan(tmp_path, "--iterations", "1", "--particles", "4", "--seed", "3", "--param",
                             "astar=false", "--allow-infeasible", "--no-repair", "--restarts", "0")
    assert res.exit_code == 1 and not out.exists()
    assert "no mission can be built" in res.output


@pytest.mark.parametrize("planner, needle", [
    ('algorithm = "dcastar"', "[planner] algorithm: unknown algorithm 'dcastar'"),
    ("params = { w = 7.5 }", "[planner.params] w = 7.5: must be a finite number [0, 2]"),
    ("params = { astar = 1 }", "[planner.params] astar = 1: must be true or false"),
])
def test_plan_refuses_the_scenarios_own_algorithm_settings_naming_file_and_key(tmp_path, planner, needle):
    """The scenario holds the planner's settings as data; `plan` checks them through optimizers.resolve."""
    scen = tmp_path / "typo.toml"
    text = JACKSBORO.read_text().replace('algorithm = "dcastar-pso"\n', "")
    scen.write_text(text.replace("[planner]\n", f"[planner]\n{planner}\n"))
    out = tmp_path / "route.plan"
    res = CliRunner().invoke(main, ["plan", str(scen), "-o", str(out)])
    assert res.exit_code == 2 and f"error: {scen}: {needle}" in res.output, res.output
    assert not out.exists()


def test_compiled_swarm_move_is_numpys_velocity_update_bit_for_bit(problem):
    """`_moved` (one compiled pass) gives the velocity update (18), its ±vmax clamp and the flight-space clamp
    exactly as the numpy expressions do, with velocities and positions beyond both limits."""
    from mission_planner.optimizers.dcastar_pso import _moved

    rng = np.random.default_rng(4)
    span = problem.upper - problem.lower
    x = problem.initial_swarm(25, rng)
    pbest, gbest = problem.initial_swarm(25, rng), problem.initial_swarm(2, rng)[1]
    v = rng.normal(0.0, 0.3, x.shape) * span
    r1, r2 = rng.random(x.shape), rng.random(x.shape)
    vmax = 0.1 * span
    want_v = np.clip(0.73 * v + 1.5 * r1 * (pbest - x) + 1.5 * r2 * (gbest - x), -vmax, vmax)
    want_x = np.clip(x + want_v, problem.lower, problem.upper)
    got_v, got_x = _moved(v, x, pbest, gbest, r1, r2, 0.73, 1.5, 1.5, vmax, problem.lower, problem.upper)
    assert np.array_equal(got_v, want_v) and np.array_equal(got_x, want_x)
    assert (np.abs(want_v) == vmax).any() and ((want_x == problem.lower) | (want_x == problem.upper)).any()


def test_compiled_repairs_are_the_numpy_repairs_bit_for_bit(problem):
    """`_repairs` (compiled passes) gives the smoothed, threat-pushed and climb-profiled copies of a route
    exactly as the numpy expressions and Python loops do, with waypoints inside, near and far from the
    threats, and without threats."""
    from mission_planner.optimizers.dcastar_pso import _repairs

    def climb_profile(prob, pts):
        z = pts[:, 2].copy()
        h = np.hypot(*(np.diff(pts[:, :2], axis=0).T))
        tan_dive, tan_climb = 0.999 * math.tan(-prob.phi_min), 0.999 * math.tan(prob.phi_max)
        n = len(z) - 1
        for i in range(n - 1):
            z[i + 1] = max(z[i + 1], z[i] - h[i] * tan_dive)
        for i in range(n - 1, 0, -1):
            z[i] = max(z[i], z[i + 1] - h[i] * tan_climb)
        route = pts[1:-1].copy()
        route[:, 2] = z[1:-1]
        return route

    def reference(prob, route):
        pts = prob.full(route[None])[0]
        mid = 0.5 * (pts[:-2] + pts[2:])
        out = [route + 0.25 * (mid - route), route + 0.5 * (mid - route)]
        th = prob.threats
        if len(th):
            pushed = route.copy()
            d = route[:, None, :2] - th[None, :, :2]
            dist = np.linalg.norm(d, axis=-1)
            dz = route[:, None, 2] - th[None, :, 2]
            r_here = np.sqrt(np.clip(th[None, :, 3] ** 2 - dz ** 2, 0.0, None))
            near = dist < 1.15 * r_here
            if near.any():
                k = np.argmax(np.where(near, r_here - dist, -np.inf), axis=1)
                rows = np.nonzero(near.any(axis=1))[0]
                kk = k[rows]
                unit = d[rows, kk] / np.maximum(dist[rows, kk], 1e-9)[:, None]
                pushed[rows, :2] = th[kk, :2] + unit * (1.15 * r_here[rows, kk])[:, None]
            out.append(pushed)
        out.append(climb_profile(prob, pts))
        return prob.clip(np.stack(out))

    bare = copy.copy(problem)
    bare.threats = problem.threats[:0]
    rng = np.random.default_rng(9)
    pushed_any = raised_any = False
    for prob in (problem, bare):
        at_threats = problem.threats[np.arange(prob.n_waypoints) % len(problem.threats), :3]
        near = [prob.clip(at_threats + rng.normal(0, sd, at_threats.shape)) for sd in (100.0, 400.0, 900.0)]
        steep = prob.initial_swarm(4, rng)
        steep[..., 2] = rng.uniform(prob.lower[0, 2], prob.upper[0, 2], steep.shape[:2])  # climbs past the limits
        for route in list(prob.initial_swarm(12, rng)) + near + list(steep):
            got, want = _repairs(prob, route), reference(prob, route)
            assert np.array_equal(got, want)
            pushed_any |= len(prob.threats) > 0 and not np.array_equal(got[2], route)
            raised_any |= bool((got[-1][:, 2] > route[:, 2]).any())
    assert pushed_any and raised_any


def _straight_route_over_the_ground(prob):
    """The straight route S → T raised over the ground under its legs and to the climb limits (the
    detours' own two steps), and the unit vectors along S → T and square to it."""
    from mission_planner.optimizers.dcastar_pso import _climb_profile, _raise_over_ground

    route = prob.straight_route()
    _raise_over_ground(prob, route, np.arange(len(route)))
    route = _climb_profile(prob, prob.full(route[None])[0])
    along = (prob.goal - prob.start)[:2] / np.linalg.norm((prob.goal - prob.start)[:2])
    return route, along, np.array([-along[1], along[0]])

def test_detours_leave_a_cluster_of_overlapping_threats_that_pushing_waypoints_cannot(problem):
    """Planted on 30 fresh cases: two spheres of random radii straddle the route, overlapping where it flies,
    so pushing each waypoint out of its deepest sphere (`_repairs`) lands it in the other one. Among
    `_detours`' copies there is always one clear of both that adds no collision, turn or slope violation
    to the route's own; a route clear of every threat gets none."""
    from mission_planner.cost import threat_grid
    from mission_planner.optimizers.dcastar_pso import _detours, _repairs

    base = Problem(problem.scenario, n_waypoints=30)
    route, along, normal = _straight_route_over_the_ground(base)
    for seed in range(30):
        rng = np.random.default_rng(seed)
        prob = copy.copy(base)
        c = route[rng.integers(10, 20)]
        r = rng.uniform(1200.0, 2200.0, 2)
        overlap = rng.uniform(0.55, 0.8)  # centres this fraction of their radii off the route
        prob.threats = np.array([[*(c[:2] + normal * r[0] * overlap), c[2] + rng.uniform(-150, 150), r[0]],
                                 [*(c[:2] - normal * r[1] * overlap), c[2] + rng.uniform(-150, 150), r[1]]])
        prob._tgrid = threat_grid(prob.threats)
        own = prob.violations_from(prob.metrics(route[None]))[0]
        assert own[3] > 0  # the planted cluster is on the route
        pushed = _repairs(prob, route)[2]
        assert prob.violations_from(prob.metrics(pushed[None]))[0][3] > 0, seed  # the fault the detours mend
        v = prob.violations_from(prob.metrics(_detours(prob, route)))
        assert ((v[:, 3] == 0) & np.all(v[:, :3] <= own[:3], axis=1)).any(), (seed, v)
        prob.threats[:, :2] += 3.0 * (r[0] + r[1]) * normal  # the same spheres well off the route
        prob._tgrid = threat_grid(prob.threats)
        assert prob.violations_from(prob.metrics(route[None]))[0][3] == 0 and len(_detours(prob, route)) == 0


def test_chords_straighten_a_route_that_doubles_back_where_smoothing_cannot(problem):
    """Planted on 30 fresh cases: two neighbouring waypoints of a good route pulled back along it (the
    route doubles back, turns beyond θ_max at three waypoints). `_detours` always has a copy with the
    waypoints round it laid on a chord that clears every turn and adds no other violation; the smoothed
    copies of `_repairs` leave a turn (or add a violation) in many of the same cases."""
    from mission_planner.cost import threat_grid
    from mission_planner.optimizers.dcastar_pso import _climb_profile, _detours, _raise_over_ground, _repairs

    prob = Problem(problem.scenario, n_waypoints=30)
    prob.threats = prob.threats[:0]
    prob._tgrid = threat_grid(prob.threats)
    route, along, normal = _straight_route_over_the_ground(prob)
    own = prob.violations_from(prob.metrics(route[None]))[0]
    assert own[1] == 0
    spacing = prob.direct_m / (prob.n_waypoints + 1)
    smoothing_failed = 0
    for seed in range(30):
        rng = np.random.default_rng(seed)
        r = route.copy()
        k = rng.integers(5, 25)
        back, side = rng.uniform(0.8, 1.6) * spacing, rng.uniform(-0.5, 0.5) * spacing
        r[k, :2] += -back * along + side * normal
        r[k + 1, :2] += -(back + 1.5 * spacing) * along - side * normal
        _raise_over_ground(prob, r, np.array([k, k + 1]))
        r = _climb_profile(prob, prob.full(r[None])[0])
        planted = prob.violations_from(prob.metrics(r[None]))[0]
        assert planted[1] >= 2, seed
        v = prob.violations_from(prob.metrics(_detours(prob, r)))
        assert ((v[:, 1] == 0) & np.all(v <= own, axis=1)).any(), (seed, v)
        vs = prob.violations_from(prob.metrics(_repairs(prob, r)))
        smoothing_failed += not ((vs[:, 1] == 0) & np.all(vs <= own, axis=1)).any()
    assert smoothing_failed >= 10
