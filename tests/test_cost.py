"""The cost model (SPEC.md §3–4) pinned on hand-computed routes over a real (synthetic, flat) GeoTIFF.

The raster is written with rasterio into tmp_path: 200 × 200 cells of 30 m in UTM 33N (EPSG:32633),
ground 100 m AMSL, so every expected value below can be worked out by hand.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from mission_planner import cost
from mission_planner.cost import PE, TERMS, Problem, group_slices

GROUND_M = 100.0
Z_MIN, Z_MAX = 0.0, 1000.0


def write_geotiff(path, z: np.ndarray, cell_m: float = 30.0) -> str:
    """A real GeoTIFF (UTM 33N) with heights `z`."""
    rasterio = pytest.importorskip("rasterio")
    from rasterio.transform import from_origin

    with rasterio.open(path, "w", driver="GTiff", height=z.shape[0], width=z.shape[1], count=1,
                       dtype="float32", crs="EPSG:32633", transform=from_origin(500000, 5000000, cell_m, cell_m),
                       nodata=-9999) as ds:
        ds.write(z.astype(np.float32), 1)
    return str(path)


@pytest.fixture(scope="module")
def flat_dem(tmp_path_factory) -> str:
    return write_geotiff(tmp_path_factory.mktemp("dem") / "flat.tif", np.full((200, 200), GROUND_M))


def make_scenario(dem: str, threats=(), start_alt=300.0, goal_alt=300.0, **vehicle):
    """Start near the SW corner, goal near the NE corner of the flat DEM; flight space z 0..1000 m."""
    from mission_planner.scenario import scenario_from_dict
    from mission_planner.terrain import open_dem

    west, south, east, north = open_dem(dem).lonlat_bounds()
    data = {
        "terrain": {"dem": dem},
        "start": {"lat": south + 0.01, "lon": west + 0.01, "alt_amsl_m": start_alt},
        "goal": {"lat": north - 0.01, "lon": east - 0.01, "alt_amsl_m": goal_alt},
        "space": {"z_min_m": Z_MIN, "z_max_m": Z_MAX},
        "vehicle": vehicle,
        "threats": [dict(t) for t in threats],
    }
    return scenario_from_dict(data, "test.toml")


@pytest.fixture(scope="module")
def flat(flat_dem):
    return make_scenario(flat_dem)


def straight(problem: Problem, z: float | None = None) -> np.ndarray:
    """Nw waypoints evenly spaced on S→T (z interpolated, or fixed)."""
    n = problem.n_waypoints
    f = np.arange(1, n + 1)[:, None] / (n + 1)
    pts = problem.start + f * (problem.goal - problem.start)
    if z is not None:
        pts[:, 2] = z
    return pts


def test_straight_line_over_flat_ground(flat) -> None:
    p = Problem(flat, 4, 5)
    t = p.terms(straight(p)[None])
    assert t["length"][0] == pytest.approx(1.0)  # (7)
    assert t["altitude"][0] == pytest.approx(0.3)  # (9): every segment at 300 m in [0, 1000]
    for name in ("threat", "collision", "turn", "slope"):
        assert t[name][0] == 0.0
    F, feasible = p.evaluate(straight(p)[None])
    assert F[0] == pytest.approx(1.3) and feasible[0]


def test_altitude_is_the_mean_of_segment_means(flat) -> None:
    p = Problem(flat, 3, 5)
    route = straight(p)
    route[:, 2] = [400.0, 500.0, 200.0]  # segments: (300+400)/2, 450, 350, 250 → mean 350 m
    t = p.terms(route[None])
    assert t["altitude"][0] == pytest.approx(0.35)


def test_altitude_weight_trades_height_above_sea_level_for_length(flat) -> None:
    """`altitude_weight` (`[planner] altitude_weight`, `plan`'s default 0.25; the paper's F: 1) weighs J_altitude
    alone: F falls by exactly (1 − w)·J_altitude, every other term as before. A detour 10 % longer but 200 m
    lower wins under the paper's F; with the weight 0.25 the straight route does — and the A* particle's f (28)
    is weighted alike (`z_cost_top`)."""
    paper, light = Problem(flat, 3, 5), Problem(flat, 3, 5, altitude_weight=0.25)
    straight_route = straight(paper)
    straight_route[:, 2] = 500.0
    s, g = paper.start, paper.goal
    side = np.array([-(g - s)[1], (g - s)[0], 0.0]) / np.linalg.norm(g - s)
    half = np.sqrt(1.1 ** 2 - 1.0) / 2 * np.linalg.norm(g - s)  # a two-leg detour 1.1 × as long
    apex = 0.5 * (s + g) + half * side
    detour = np.array([s + (apex - s) * 0.5, apex, apex + (g - apex) * 0.5])
    detour[:, 2] = 300.0
    routes = np.stack([straight_route, detour])
    f_paper, _ = paper.evaluate(routes)
    f_light, _ = light.evaluate(routes)
    t_paper, t_light = paper.terms(routes), light.terms(routes)
    assert t_light["altitude"] == pytest.approx(0.25 * t_paper["altitude"])
    for name in ("length", "threat", "collision", "turn", "slope"):
        assert t_light[name] == pytest.approx(t_paper[name])
    assert f_paper - f_light == pytest.approx(0.75 * t_paper["altitude"])
    assert t_paper["length"][1] == pytest.approx(1.1, abs=0.01)
    assert f_paper[1] < f_paper[0] and f_light[0] < f_light[1]
    assert light.z_cost_top == pytest.approx(Z_MIN + 4 * (Z_MAX - Z_MIN)) and light.upper[0, 2] == Z_MAX
    with pytest.raises(ValueError, match="altitude_weight"):
        Problem(flat, 3, 5, altitude_weight=0.0)


def test_the_paper_problem_keeps_the_papers_weight_and_plan_takes_the_scenarios(flat) -> None:
    """`build_problem`: the benchmark's paper problem minimises the paper's F whatever the scenario says;
    `plan`'s takes [planner] altitude_weight (default 0.25)."""
    from mission_planner.planning import build_problem

    assert flat.planner.altitude_weight == 0.25
    assert build_problem(flat).altitude_weight == 0.25
    assert build_problem(flat, paper_collision=True).altitude_weight == 1.0
    assert build_problem(flat.with_planner(altitude_weight=0.5)).altitude_weight == 0.5


def test_length_of_a_detour(flat) -> None:
    p = Problem(flat, 1, 5)
    s, g = p.start, p.goal
    corner = np.array([g[0], s[1], 300.0])  # S → (T.x, S.y) → T: the two legs of a right triangle
    t = p.terms(corner[None, None])
    assert t["length"][0] == pytest.approx((abs(g[0] - s[0]) + abs(g[1] - s[1])) / np.linalg.norm(g - s))


def test_segment_through_a_sphere_centre(flat_dem, flat) -> None:
    lat, lon, _ = flat.to_geodetic(0.5 * (flat.start + flat.goal))[0]
    far = flat.to_geodetic([flat.start[0] + 1500, flat.goal[1] - 300, 800])[0]
    sc = make_scenario(flat_dem, threats=[{"lat": lat, "lon": lon, "alt_amsl_m": 300, "radius_m": 400},
                                          {"lat": far[0], "lon": far[1], "alt_amsl_m": 800, "radius_m": 100}])
    p = Problem(sc, 1, 5)
    mid = 0.5 * (p.start + p.goal)
    # W1 off the line so that only segment 2 (W1 → T) passes through the first centre.
    w1 = p.start + 0.25 * (p.goal - p.start)
    route = np.array([w1])
    mt = p.metrics(route[None])
    assert mt.inside[0, 0] == pytest.approx(0.0, abs=1e-9)
    assert mt.inside[0, 1] == pytest.approx(800.0, rel=1e-9)  # L_inside = 2r
    assert p.terms(route[None])["threat"][0] == pytest.approx(800.0 / (800 + 200))  # (11): / Σ 2 r_k
    assert np.linalg.norm(p.threats[0, :3] - mid) < 1.0


def test_threat_term_is_clipped_to_one(flat_dem, flat) -> None:
    lat, lon, _ = flat.to_geodetic(0.5 * (flat.start + flat.goal))[0]
    sc = make_scenario(flat_dem, threats=[{"lat": lat, "lon": lon, "alt_amsl_m": 300, "radius_m": 300}])
    p = Problem(sc, 3, 5)
    # Zig-zag through the sphere three times: 3 · 2r inside, J_threat = min(3, 1) = 1.
    c = p.threats[0, :3]
    route = np.array([c + [-1000, -1000, 0], c + [1000, 1000, 0], c + [-1000, -1000, 0]])
    mt = p.metrics(route[None])
    assert mt.inside[0].sum() > 600
    assert p.terms(route[None])["threat"][0] == 1.0


def right_angle_route(p: Problem) -> np.ndarray:
    """S → midpoint → corner (T.x, S.y) → midpoint → T at 300 m: one 90° turn, at W2."""
    s, g = p.start, p.goal
    corner = np.array([g[0], s[1], 300.0])
    return np.array([0.5 * (s + corner), corner, 0.5 * (corner + g)])


def test_one_turn_over_the_limit(flat) -> None:
    p = Problem(flat, 3, 5)
    t = p.terms(right_angle_route(p)[None])
    assert t["turn"][0] == pytest.approx(PE + 1 / 3)  # (14)–(15): Pe + 1/Nw
    assert t["slope"][0] == 0.0 and t["collision"][0] == 0.0


def test_turn_limit_is_exclusive(flat_dem) -> None:
    sc = make_scenario(flat_dem, max_turn_deg=90.5)
    p = Problem(sc, 3, 5)
    assert p.terms(right_angle_route(p)[None])["turn"][0] == 0.0


def test_one_slope_violation(flat_dem) -> None:
    sc = make_scenario(flat_dem, start_alt=300.0, goal_alt=800.0)
    p = Problem(sc, 3, 5)
    route = straight(p, z=800.0)  # S → W1 climbs 500 m over a quarter of ~5.8 km: ~19° > 12°
    t = p.terms(route[None])
    assert t["slope"][0] == pytest.approx(PE + 1 / 4)  # (16)–(17): Pe + 1/(Nw+1)
    assert t["turn"][0] == 0.0


def test_collision_counts_dividing_points(flat_dem, flat) -> None:
    p = Problem(flat, 3, 5)
    route = straight(p)
    route[0, 2] = 40.0  # W1 below the 100 m ground
    mt = p.metrics(route[None])
    # S(300) → W1(40): z = 300 − 260 f, f = 0.2..1 → 92 and 40 are at or below 100 m: 2 points.
    # W1(40) → W2(300): z = 40 + 260 f → only f = 0.2 (92 m): 1 point.
    assert mt.under[0].tolist() == [2.0, 1.0, 0.0, 0.0]
    assert p.terms(route[None])["collision"][0] == pytest.approx(PE + 3 / 5)  # (13): Pe + Σ u_i / Nd
    assert not p.evaluate(route[None])[1][0]
    # Lifting the collision surface by a clearance counts the points within it too.
    lifted = Problem(flat, 3, 5, clearance_m=100.0)  # surface at 200 m: the 196 m and 144 m points count
    assert lifted.metrics(route[None]).under[0].tolist() == [4.0, 3.0, 0.0, 0.0]


def test_route_outside_the_dem_counts_as_collision(flat) -> None:
    p = Problem(flat, 1, 4)
    route = np.array([[p.start[0] - 1e5, p.start[1], 300.0]])
    assert p.metrics(route[None]).under[0].sum() > 0


def test_matches_the_terrain_model(flat) -> None:
    """The compiled collision test agrees with Terrain.elevation at the dividing points."""
    p = Problem(flat, 6, 5)
    rng = np.random.default_rng(4)
    swarm = rng.uniform(p.lower, p.upper, (20, 6, 3))
    swarm[..., 2] = rng.uniform(60, 140, (20, 6))
    pts = p.full(swarm)
    f = np.arange(1, 6) / 5
    d = pts[:, :-1, None, :] + f[None, None, :, None] * (pts[:, 1:, None, :] - pts[:, :-1, None, :])
    ground = flat.terrain.elevation(d[..., 0], d[..., 1])
    expect = (d[..., 2] <= ground).sum(axis=-1)
    assert np.array_equal(p.metrics(swarm).under, expect)


# --- properties ----------------------------------------------------------------------------------
def swarm_strategy(n_particles: int, nw: int):
    unit = arrays(np.float64, (n_particles, nw, 3), elements=st.floats(0.0, 1.0, allow_nan=False))
    return unit


def scale(p: Problem, unit: np.ndarray) -> np.ndarray:
    return p.lower + unit * (p.upper - p.lower)


@pytest.fixture(scope="module")
def threat_problem(flat_dem, flat) -> Problem:
    lat, lon, _ = flat.to_geodetic(0.5 * (flat.start + flat.goal))[0]
    lat2, lon2, _ = flat.to_geodetic(flat.start + [800, 1500, 0])[0]
    sc = make_scenario(flat_dem, threats=[{"lat": lat, "lon": lon, "alt_amsl_m": 400, "radius_m": 700},
                                          {"lat": lat2, "lon": lon2, "alt_amsl_m": 200, "radius_m": 500}])
    return Problem(sc, 5, 4)


@settings(max_examples=40, deadline=None)
@given(unit=swarm_strategy(6, 5))
def test_cost_is_at_least_one(threat_problem, unit) -> None:
    F, _ = threat_problem.evaluate(scale(threat_problem, unit))
    assert np.all(F >= 1.0 - 1e-9)


@settings(max_examples=40, deadline=None)
@given(unit=swarm_strategy(6, 5), perm=st.permutations(range(6)))
def test_permuting_particles_permutes_costs(threat_problem, unit, perm) -> None:
    swarm = scale(threat_problem, unit)
    F, feas = threat_problem.evaluate(swarm)
    Fp, feasp = threat_problem.evaluate(swarm[list(perm)])
    assert np.array_equal(Fp, F[list(perm)]) and np.array_equal(feasp, feas[list(perm)])


@settings(max_examples=40, deadline=None)
@given(unit=swarm_strategy(6, 5))
def test_threat_term_in_unit_interval(threat_problem, unit) -> None:
    t = threat_problem.terms(scale(threat_problem, unit))
    assert np.all((t["threat"] >= 0) & (t["threat"] <= 1))
    assert set(t) == set(TERMS)


# --- group costs (SPEC §4, (21)) -------------------------------------------------------------------
@settings(max_examples=25, deadline=None)
@given(unit=swarm_strategy(4, 7))
def test_one_group_is_the_full_cost(threat_problem, unit) -> None:
    p = Problem(threat_problem.scenario, 7, 4)
    swarm = scale(p, unit)
    F, _ = p.evaluate(swarm)
    assert np.allclose(p.group_costs(swarm, 1)[:, 0], F, rtol=1e-12, atol=1e-12)


def window_cost(p: Problem, route: np.ndarray, lo: int, hi: int) -> float:
    """§3 evaluated on route points lo..hi (0 = S, Nw+1 = T) with the whole route's |T − S|."""
    full = p.full(route[None])[0]
    sub = Problem(p.scenario, hi - lo - 1, p.divisions)
    sub.start, sub.goal = full[lo].copy(), full[hi].copy()
    sub.direct_m = p.direct_m
    t = sub.terms(full[lo + 1:hi][None])
    return float(sum(t[k][0] for k in TERMS))


@pytest.mark.parametrize("n_groups", [1, 2, 3, 4, 7])
def test_group_costs_are_windowed_costs(threat_problem, n_groups) -> None:
    p = Problem(threat_problem.scenario, 7, 4)
    rng = np.random.default_rng(n_groups)
    swarm = p.lower + rng.random((3, 7, 3)) * (p.upper - p.lower)
    swarm[0] = right_angle_like(p)
    gc = p.group_costs(swarm, n_groups)
    slices = group_slices(7, n_groups)
    assert gc.shape == (3, len(slices))
    for j, sl in enumerate(slices):
        first, last = sl.start + 1, sl.stop  # 1-based waypoint indices of the group
        lo, hi = max(first - 2, 0), min(last + 2, 8)
        for m in range(3):
            assert gc[m, j] == pytest.approx(window_cost(p, swarm[m], lo, hi), rel=1e-9)


def right_angle_like(p: Problem) -> np.ndarray:
    """Seven waypoints at 300 m with one 90° turn at W4."""
    s, g = p.start, p.goal
    corner = np.array([g[0], s[1], 300.0])
    a = [s + (corner - s) * f for f in (0.25, 0.5, 0.75)]
    b = [corner + (g - corner) * f for f in (0.25, 0.5, 0.75)]
    route = np.array([*a, corner, *b])
    route[:, 2] = 300.0
    return route


def test_a_violation_raises_only_the_groups_that_see_it(flat) -> None:
    p = Problem(flat, 7, 5)
    route = right_angle_like(p)  # the turn is at W4
    smooth = straight(p)
    gc = p.group_costs(np.stack([route, smooth]), 7)  # one waypoint per group: windows W(k-2)..W(k+2)
    penalised = gc[0] > PE
    # Turn points inside group k's window are W(k-1)..W(k+1): W4 is seen by groups 3, 4, 5.
    assert penalised.tolist() == [False, False, True, True, True, False, False]
    assert not (gc[1] > PE).any()
    # Each penalised window has three turn points: Pe + 1/3 on top of its length and altitude terms.
    for k in (2, 3, 4):
        assert gc[0, k] == pytest.approx(window_cost(p, route, max(k + 1 - 2, 0), min(k + 1 + 2, 8)))
    assert math.isclose(p.group_costs(route[None], 1)[0, 0], p.evaluate(route[None])[0][0])


def test_the_swarm_measured_on_threads_gives_the_same_figures_and_route(flat_dem, monkeypatch):
    """plan --jobs N: threads over particles (the kernels release the GIL) give bit-identical segment
    figures for every split, with and without reused segments, and the same DCA*PSO route. Every call is
    threaded here (`PARALLEL_MIN_S` 0; the pool is watched), small as the problem is."""
    from mission_planner import cost
    from mission_planner.optimizers import run_optimizer

    monkeypatch.setattr(cost, "PARALLEL_MIN_S", 0.0)
    handed = []
    real_pool = cost._pool
    monkeypatch.setattr(cost, "_pool", lambda n: handed.append(n) or real_pool(n))
    sc = make_scenario(flat_dem, threats=[{"lat": 45.11, "lon": 15.05, "alt_amsl_m": 200.0, "radius_m": 800.0}])
    problem = Problem(sc, n_waypoints=6)
    rng = np.random.default_rng(7)
    routes = problem.lower + rng.random((53, 6, 3)) * (problem.upper - problem.lower)
    base = problem.metrics(routes)
    mask = rng.random((53, 7)) < 0.5
    reused = problem.metrics(routes, (mask, base.inside, base.under))
    assert not handed
    for jobs in (2, 3, 6):
        problem.jobs = jobs
        for got, want in ((problem.metrics(routes), base), (problem.metrics(routes, (mask, base.inside, base.under)),
                                                            reused)):
            for name in ("length", "altitude", "inside", "under", "slope_bad", "turn_bad"):
                assert np.array_equal(getattr(got, name), getattr(want, name)), (jobs, name)
        assert handed[-1] == min(jobs, 53 // cost.MIN_PARTICLES_PER_JOB)
    runs = []
    for jobs in (1, 4):
        problem.jobs = jobs
        handed.clear()
        runs.append(run_optimizer("dcastar-pso", problem, seed=3, iterations=15, particles=40))
        assert bool(handed) == (jobs > 1)
    assert np.array_equal(runs[0].route, runs[1].route) and runs[0].cost == runs[1].cost


def test_a_call_goes_to_threads_only_when_its_predicted_time_is_worth_the_hand_off(monkeypatch):
    """`_Split`: a kind's first call runs on one thread and sets its seconds per work unit; later calls are
    threaded where units × that ≥ PARALLEL_MIN_S, else they stay on one (the pool's hand-off cost more than it
    saved on Jacksboro's small plan), and only one-thread calls update the estimate; one job never threads."""
    from mission_planner import cost

    monkeypatch.setattr(cost, "PARALLEL_MIN_S", 1e-3)
    split = cost._Split()
    ranges = []

    def fn(a, b):
        ranges.append((a, b))

    split.run("k", 64, 1000.0, 2, fn)
    assert ranges == [(0, 64)] and split.per_unit["k"] > 0  # the first call: one thread, measured
    split.per_unit["k"] = 1e-7  # 100 ns a unit
    for units, jobs, want in ((1000.0, 2, [(0, 64)]),  # 0.1 ms predicted: one thread
                              (1e5, 2, [(0, 32), (32, 64)]),  # 10 ms: two
                              (1e5, 1, [(0, 64)]),  # one job
                              (1e5, 16, [(8 * i, 8 * i + 8) for i in range(8)])):  # at most m / 8 threads
        ranges.clear()
        split.per_unit["k"] = 1e-7
        split.run("k", 64, units, jobs, fn)
        assert sorted(ranges) == want, (units, jobs)
        if len(want) > 1:  # a threaded call's wall time is not taken for one thread's
            assert split.per_unit["k"] == 1e-7


def test_screened_group_candidates_give_the_route_of_measuring_every_one(monkeypatch):
    """DCA*PSO skips measuring a candidate group whose F_g bound (its new junction segments taken as
    clear of threats and terrain) is not below the group it would replace: the same groups win, so
    the route is the one of measuring every candidate, for fewer evaluations. Real terrain (the
    built-in DEM) and threats, several seeds and group counts."""
    from pathlib import Path

    from mission_planner.optimizers import dcastar_pso, run_optimizer
    from mission_planner.scenario import load_scenario

    sc = load_scenario(Path(__file__).resolve().parents[1] / "examples" / "jacksboro.toml")
    problem = Problem(sc, n_waypoints=12, divisions=5, clearance_m=40.0)
    screened = [run_optimizer("dcastar-pso", problem, seed=s, iterations=25, particles=30, g0=g0)
                for s, g0 in ((0, 0), (1, 12), (2, 2))]
    monkeypatch.setattr(dcastar_pso, "SCREEN", False)
    every = [run_optimizer("dcastar-pso", problem, seed=s, iterations=25, particles=30, g0=g0)
             for s, g0 in ((0, 0), (1, 12), (2, 2))]
    for a, b in zip(screened, every, strict=True):
        assert np.array_equal(a.route, b.route) and a.cost == b.cost
        assert a.evaluations < b.evaluations


def test_swarm_legs_measured_only_where_a_group_can_win_give_the_route_of_measuring_every_leg(monkeypatch):
    """DCA*PSO measures the swarm's legs lazily (`_unmeasured`): the set-in kernel measures a group's legs
    (on x's own route) only where its bound with them taken clear can beat the group it would replace, and
    `merged` the legs between two kept groups. The routes, costs, histories and evaluation counts are those
    of measuring every leg first, for several seeds and group counts, with the threats of the built-in DEM
    and a no-fly zone (whose turn chords look at x's next point, not the hybrid's); and fewer legs are
    measured by the swarm evaluations."""
    import dataclasses
    from pathlib import Path

    from mission_planner.airspace import CIRCLE, Zone
    from mission_planner.optimizers import dcastar_pso, run_optimizer
    from mission_planner.scenario import load_scenario

    sc = load_scenario(Path(__file__).resolve().parents[1] / "examples" / "jacksboro.toml")
    mid = 0.5 * (sc.start + sc.goal)
    zoned = dataclasses.replace(sc, zones=[Zone("disc", CIRCLE, centre=(float(mid[0]), float(mid[1]) + 400.0),
                                                radius_m=900.0)])
    cases = [(sc, 0, 0), (sc, 1, 12), (sc, 2, 2), (zoned, 3, 0)]
    measured_legs = []
    real_metrics = Problem.metrics

    def counting(self, routes, known=None):
        measured_legs.append(routes.shape[0] * (routes.shape[1] + 1) - (0 if known is None else int(known[0].sum())))
        return real_metrics(self, routes, known)

    monkeypatch.setattr(Problem, "metrics", counting)
    skipped = [run_optimizer("dcastar-pso", Problem(s, n_waypoints=12, divisions=5, clearance_m=40.0), seed=seed,
                             iterations=20, particles=30, g0=g0) for s, seed, g0 in cases]
    fewer = sum(measured_legs)
    measured_legs.clear()
    monkeypatch.setattr(dcastar_pso, "_unmeasured", lambda m, nw: None)
    every = [run_optimizer("dcastar-pso", Problem(s, n_waypoints=12, divisions=5, clearance_m=40.0), seed=seed,
                           iterations=20, particles=30, g0=g0) for s, seed, g0 in cases]
    for a, b in zip(skipped, every, strict=True):
        assert np.array_equal(a.route, b.route) and a.cost == b.cost and a.history == b.history
        assert a.evaluations == b.evaluations
    assert fewer < sum(measured_legs)


def test_the_ground_bound_that_skips_dem_reads_never_changes_a_dividing_points_verdict(tmp_path) -> None:
    """The kernel reads the DEM only for dividing points between their map cell's bounds (`ground_bounds`):
    over real, steep terrain (the built-in DEM) and a DEM with a nodata hole, the upper bound is never below
    the ground anywhere in its cell and the lower never above it, they are +inf / −inf where a cell reaches
    nodata or the DEM's edge, and the counts of dividing points under terrain + clearance are those of
    `Terrain.elevation`, point by point, with points placed just above and just below the ground — more of
    them left open by the bounds than the segment kernel holds for one batch of DEM reads."""
    from pathlib import Path

    from mission_planner.scenario import load_scenario

    z = np.fromfunction(lambda r, c: 100.0 + 40.0 * np.sin(r / 7.0) * np.cos(c / 5.0), (200, 200))
    z[90:110, 60:80] = -9999  # nodata
    holed = make_scenario(write_geotiff(tmp_path / "holed.tif", z))
    jacksboro = load_scenario(Path(__file__).resolve().parents[1] / "examples" / "jacksboro.toml")
    for sc, clearance in ((jacksboro, 40.0), (holed, 0.0)):
        p = Problem(sc, 8, 5, clearance_m=clearance)
        cmap, rmap, mx0, my0, mstep, _ = p.terrain_args
        rng = np.random.default_rng(11)
        x0, x1, y0, y1 = sc.terrain.bounds
        x, y = rng.uniform(x0, x1, 20000), rng.uniform(y0, y1, 20000)
        g = sc.terrain.elevation(x, y, strict=False)
        i = np.minimum(((x - mx0) / mstep).astype(int), cmap.shape[1] - 2)
        j = np.minimum(((y - my0) / mstep).astype(int), cmap.shape[0] - 2)
        bound, low = p.ground_bounds[j, i, 0], p.ground_bounds[j, i, 1]
        ok = np.isfinite(g)
        assert (bound[ok] >= g[ok]).all() and np.isinf(bound[~ok]).all()
        assert (low[ok] <= g[ok]).all() and (low[~ok] == -np.inf).all()
        # Tight somewhere: bounds that are always ±inf skip nothing.
        assert (bound - g)[ok].min() < 1.0 and (g - low)[ok].min() < 1.0
        swarm = rng.uniform(p.lower, p.upper, (150, 8, 3))
        f = np.arange(1, 6) / 5
        # Waypoints hugging the ground (± 3 m about ground + clearance) so that many points are near it.
        wp_ground = sc.terrain.elevation(swarm[..., 0], swarm[..., 1], strict=False)
        swarm[..., 2] = np.nan_to_num(wp_ground, nan=500.0) + clearance + rng.uniform(-3, 3, (150, 8))
        pts = p.full(swarm)
        d = pts[:, :-1, None, :] + f[None, None, :, None] * (pts[:, 1:, None, :] - pts[:, :-1, None, :])
        ground = sc.terrain.elevation(d[..., 0], d[..., 1], strict=False)
        expect = (~(d[..., 2] > ground + clearance)).sum(axis=-1)
        got = p.metrics(swarm).under
        assert np.array_equal(got, expect)
        assert 0 < expect.sum() < 5 * expect.size  # both verdicts occur
        # Most points lie between their cell's bounds: the segment kernel holds more of them for reading than one
        # batch (`cost.HELD_READS`), so its reads are made mid-swarm and at the end, and still give these counts.
        dj = np.minimum(((d[..., 1] - my0) / mstep).astype(int), cmap.shape[0] - 2)
        di = np.minimum(((d[..., 0] - mx0) / mstep).astype(int), cmap.shape[1] - 2)
        hi, lo = p.ground_bounds[dj, di, 0] + clearance, p.ground_bounds[dj, di, 1] + clearance
        assert ((d[..., 2] <= hi) & (d[..., 2] > lo)).sum() > 2 * cost.HELD_READS


@pytest.mark.parametrize("zones", [False, True])
def test_set_in_costs_are_the_group_costs_of_the_hybrid_routes(zones) -> None:
    """`Problem.set_in_costs` (one compiled pass, no hybrid built, junctions measured in place) gives
    bit for bit the F_g that `group_costs(metrics(hybrid))` gives, for every member group, with the
    feasibility-first penalties, threats on the built-in DEM and (parametrised) a no-fly zone; the
    screened pass gives the same where its bound is below the bar and inf elsewhere."""
    from pathlib import Path

    from mission_planner.optimizers.dcastar_pso import _period
    from mission_planner.scenario import load_scenario

    sc = load_scenario(Path(__file__).resolve().parents[1] / "examples" / "jacksboro.toml")
    if zones:
        import dataclasses

        from mission_planner.airspace import CIRCLE, POLYGON, Zone

        mid = 0.5 * (sc.start + sc.goal)
        ring = mid[:2] + np.array([[-700.0, -500.0], [800.0, -400.0], [600.0, 700.0], [-500.0, 600.0]])
        sc = dataclasses.replace(sc, zones=[Zone("box", POLYGON, ring=ring),
                                            Zone("disc", CIRCLE, centre=(float(mid[0]) + 1500.0, float(mid[1])),
                                                 radius_m=500.0)])
    p = Problem(sc, 12, 5, clearance_m=40.0)
    rng = np.random.default_rng(5)
    x = p.initial_swarm(40, rng, spread=0.3)
    base = p.initial_swarm(40, np.random.default_rng(6), spread=0.3)
    mt_x, mt_b = p.metrics(x), p.metrics(base)
    for n_groups in (12, 5, 3):
        slices = group_slices(12, n_groups)
        period = _period(slices)
        for phase in range(min(period, len(slices))):
            members = np.arange(phase, len(slices), period)
            mask = np.zeros((40, 12), dtype=bool)
            for j in members:
                mask[:, slices[j]] = rng.random((40, 1)) < 0.7  # some rows keep some groups as base's
            hybrid = np.where(mask[..., None], x, base)
            want = p.group_costs(hybrid, n_groups, p.metrics(hybrid, cost.reuse_from(mask, mt_b, mt_x)),
                                 threat_penalty=3.5, threat_weight=50.0)[:, members]
            has_x = np.stack([mask[:, slices[j]].any(axis=1) for j in members], axis=1)
            got, _, _, _ = p.set_in_costs(x, base, mask, (mt_x.inside, mt_x.under), (mt_b.inside, mt_b.under),
                                          n_groups, members, np.inf, 3.5, 50.0, screen=False)
            assert np.array_equal(got[has_x], want[has_x]) and np.isinf(got[~has_x]).all()
            bar = np.broadcast_to(np.median(want, axis=0), want.shape)
            screened, _, _, _ = p.set_in_costs(x, base, mask, (mt_x.inside, mt_x.under), (mt_b.inside, mt_b.under),
                                               n_groups, members, bar, 3.5, 50.0)
            below = has_x & (want < bar)
            assert below.any() and np.array_equal(screened[below], want[below])
            assert (np.isinf(screened[~below]) | (screened[~below] >= bar[~below])).all()


def test_compiled_evaluation_is_the_terms_summed_bit_for_bit(threat_problem) -> None:
    """The compiled terms (`terms_from`) are (7)–(17) as numpy computes them, bit for bit; `evaluate_from`
    gives F as those six summed in (5)'s order and feasibility as G's rule; its sums are numpy's
    pairwise summation for every length."""
    from mission_planner.cost import _pairwise_sum

    rng = np.random.default_rng(8)
    for n in (*range(1, 140), 255, 256, 1000, 4097):
        a = rng.random(n) * 10.0 ** rng.uniform(-3, 3, n)
        assert _pairwise_sum(a, 0, n) == a.sum(), n
    p = threat_problem
    for nw, nd in ((5, 4), (40, 3), (150, 5)):
        q = Problem(p.scenario, nw, nd)
        swarm = q.lower + rng.random((30, nw, 3)) * (q.upper - q.lower)
        mt = q.metrics(swarm)
        u, a, b = mt.under.sum(axis=1), mt.turn_bad.sum(axis=1), mt.slope_bad.sum(axis=1)
        ref = {"length": mt.length.sum(axis=1) / q.direct_m,
               "altitude": ((mt.altitude - q.z_min) / (q.z_max - q.z_min)).mean(axis=1),
               "threat": np.clip(mt.inside.sum(axis=1) / q.threat_norm, 0.0, 1.0),
               "collision": np.where(u > 0, PE + u / q.divisions, 0.0),
               "turn": np.where(a > 0, PE + a / nw, 0.0),
               "slope": np.where(b > 0, PE + b / (nw + 1), 0.0)}
        t = q.terms_from(mt)
        for name in TERMS:
            assert np.array_equal(t[name], ref[name]), name
        want = ref["length"] + ref["altitude"] + ref["threat"] + ref["collision"] + ref["turn"] + ref["slope"]
        total, feasible = q.evaluate_from(mt)
        assert np.array_equal(total, want)
        assert np.array_equal(feasible, ~(q.violations_from(mt) > 0).any(axis=1))
        assert feasible.any() or not feasible.all()


def test_the_branch_free_sphere_length_is_the_sphere_interval_bit_for_bit() -> None:
    """`geometry.sphere_length` (what the cost's loops over every sphere use) is (t2 − t1)·|d| of
    `geometry.sphere_interval` (the checker's), or 0, bit for bit: misses, grazes, segments ending
    inside, through the centre, wholly inside."""
    from mission_planner.geometry import sphere_interval, sphere_length

    rng = np.random.default_rng(13)
    hits = 0
    for _ in range(20000):
        a = rng.uniform(-3000, 3000, 3)
        d = rng.uniform(-3000, 3000, 3) * rng.choice([1e-3, 1.0])
        c = rng.uniform(-2000, 2000, 3)
        r = float(rng.uniform(1.0, 2500.0))
        qa = float(d @ d)
        seg = math.sqrt(qa)
        t1, t2 = sphere_interval(*a, *d, qa, *c, r)
        want = (t2 - t1) * seg if t2 > t1 else 0.0
        got = sphere_length(*a, *d, qa, seg, *c, r * r)
        assert got == want
        hits += want > 0
    assert 1000 < hits < 19000


def test_a_legs_threat_metres_are_every_sphere_it_meets_once() -> None:
    """`leg_inside` (the spheres in the `threat_grid` cells under a leg's box, each row's cells as one run of
    items; every sphere for a long leg) gives each leg's metres inside the spheres: a leg meeting one sphere its
    `sphere_interval` length bit for bit, and every leg the sum over all spheres to 1e-12 — no sphere lost at a
    row's last cell or counted twice where it covers several cells — on 4 000 legs short and long, over 60
    spheres of mixed radii, many overlapping."""
    from numba import njit

    from mission_planner import jit
    from mission_planner.geometry import sphere_interval

    def loop(a, b, threats, stamp, tcx, tcy, tcz, tr2, tbuf, gx0, gy0, ginv, gnx, gny, gstart, gitems, out):
        for s in range(a.shape[0]):
            out[s] = cost.leg_inside(a[s, 0], a[s, 1], a[s, 2], b[s, 0], b[s, 1], b[s, 2], threats, tcx, tcy, tcz,
                                     tr2, tbuf, gx0, gy0, ginv, gnx, gny, gstart, gitems, stamp, s)

    rng = np.random.default_rng(5)
    threats = np.column_stack([rng.uniform(0, 40000, (60, 2)), rng.uniform(0, 1500, 60), rng.uniform(300, 4000, 60)])
    a = rng.uniform(-2000, 42000, (4000, 3)) * [1, 1, 0] + [0, 0, 1] * rng.uniform(0, 1500, (4000, 1))
    length = rng.choice([500.0, 3000.0, 20000.0], 4000)
    heading = rng.uniform(0, 2 * np.pi, 4000)
    b = a + np.column_stack([length * np.cos(heading), length * np.sin(heading), rng.uniform(-300, 300, 4000)])
    got = np.zeros(4000)
    njit(**{**jit.HOT, "cache": False})(loop)(a, b, threats, *cost.threat_scratch(threats),
                                             *cost.threat_grid(threats), got)
    d = b - a
    qa = (d * d).sum(axis=1)
    each = np.zeros((4000, 60))
    for s in range(4000):
        for k in range(60):
            t1, t2 = sphere_interval(*a[s], *d[s], qa[s], *threats[k])
            each[s, k] = (t2 - t1) * math.sqrt(qa[s]) if t2 > t1 else 0.0
    met = (each > 0).sum(axis=1)
    assert np.array_equal(got[met == 1], each[met == 1].sum(axis=1))
    assert np.allclose(got, each.sum(axis=1), rtol=1e-12, atol=0.0)
    assert (met == 0).any() and (met == 1).sum() > 400 and (met >= 2).sum() > 200  # misses, one sphere, several


def test_a_run_stops_once_feasible_and_no_longer_improving(flat) -> None:
    """`stall_iterations` (`[planner] stall_iterations`, plan's default 20): the run ends ("stall") at the first
    iteration whose gbest is feasible and whose F is within 0.1 % of the F `stall_iterations` iterations before;
    without it every iteration runs. The same seed stops at the same iteration with the same route."""
    from mission_planner.optimizers import run_optimizer

    problem = Problem(flat, 4, 5)
    full = run_optimizer("dcastar-pso", problem, seed=2, iterations=120, particles=20)
    assert full.stopped_by == "iterations" and len(full.history) == 121
    stalled = run_optimizer("dcastar-pso", problem, seed=2, iterations=120, particles=20, stall_iterations=5)
    h = stalled.history
    assert stalled.stopped_by == "stall" and stalled.feasible and len(h) < 121
    assert h[-6] - h[-1] <= 1e-3 * h[-1]  # the stop: five iterations without 0.1 %
    assert all(h[i - 5] - h[i] > 1e-3 * h[i] for i in range(stalled.gc + 5, len(h) - 1) if i >= 5)  # not sooner
    assert h == full.history[: len(h)]  # the same run up to there
    again = run_optimizer("dcastar-pso", problem, seed=2, iterations=120, particles=20, stall_iterations=5)
    assert np.array_equal(again.route, stalled.route)


def test_merged_figures_are_reuse_known_with_the_set_in_junctions() -> None:
    """`_merged_kernel` (one compiled pass) picks, leg by leg, what `reuse_known` and the set-in passes' junction
    figures give a new pbest — numpy's rule written out — and marks the legs still NaN as not known."""
    from mission_planner.cost import group_slices, reuse_known
    from mission_planner.optimizers.dcastar_pso import _group_of, _merged_kernel, _period

    rng = np.random.default_rng(12)
    for nw, g in ((7, 3), (12, 4), (30, 10), (9, 9)):
        m = 23
        slices = group_slices(nw, g)
        passes = _period(slices)
        from_x = rng.random((m, nw)) < 0.5
        b_in, b_un, x_in, x_un = (rng.random((m, nw + 1)) for _ in range(4))
        x_in[rng.random((m, nw + 1)) < 0.3] = np.nan
        x_un[np.isnan(x_in)] = np.nan
        figs = rng.random((2, passes, m, nw + 1))
        inside_k, under_k = reuse_known(from_x, b_in, b_un, x_in, x_un)[1:]
        src = np.full((m, nw + 2), -1, dtype=np.int8)
        src[:, 1:-1] = from_x
        a, b = src[:, :-1], src[:, 1:]
        junction = (a >= 0) & (b >= 0) & (a != b)
        seg = np.arange(nw + 1)
        ph = (_group_of(slices, nw) % passes)[np.clip(np.where(a == 1, seg - 1, seg), 0, nw - 1)]
        rows = np.broadcast_to(np.arange(m)[:, None], ph.shape)
        want_in = np.where(junction, figs[0][ph, rows, seg], inside_k)
        want_un = np.where(junction, figs[1][ph, rows, seg], under_k)
        known, got_in, got_un = np.empty((m, nw + 1), bool), np.empty((m, nw + 1)), np.empty((m, nw + 1))
        _merged_kernel(from_x, b_in, b_un, x_in, x_un, figs, (_group_of(slices, nw) % passes).astype(np.int64),
                       known, got_in, got_un)
        assert np.array_equal(got_in, want_in, equal_nan=True) and np.array_equal(got_un, want_un, equal_nan=True)
        assert np.array_equal(known, ~(np.isnan(want_in) | np.isnan(want_un))) and not known.all()


def test_hot_kernels_compile_without_reference_counting() -> None:
    """`jit.hot` bodies hold no NRT_incref/NRT_decref: the counting numba leaves around an inlined helper with a
    loop (`leg_inside`) cost ~40 ns a segment. A loop over `leg_inside` compiled as `hot` compiles it with
    none, compiled as plain njit with some (so the check can fail); the kernels' bodies are `hot`."""
    from numba import njit

    from mission_planner import cost, jit
    from mission_planner.optimizers import dcastar_pso

    def loop(pts, threats, stamp, tcx, tcy, tcz, tr2, tbuf, gx0, gy0, ginv, gnx, gny, gstart, gitems, out):
        for s in range(pts.shape[0] - 1):
            out[s] = cost.leg_inside(pts[s, 0], pts[s, 1], pts[s, 2], pts[s + 1, 0], pts[s + 1, 1], pts[s + 1, 2],
                                     threats, tcx, tcy, tcz, tr2, tbuf, gx0, gy0, ginv, gnx, gny, gstart, gitems,
                                     stamp, s)

    threats = np.array([[0.0, 0.0, 100.0, 50.0], [300.0, 20.0, 80.0, 60.0]])
    pts = np.array([[-200.0, 0.0, 100.0], [0.0, 10.0, 100.0], [400.0, 0.0, 90.0]])
    figures = {}
    for name, options in (("hot", {**jit.HOT, "cache": False}), ("plain", {"cache": False, "nogil": True})):
        f = njit(**options)(loop)
        out = np.zeros(2)
        f(pts, threats, *cost.threat_scratch(threats), *cost.threat_grid(threats), out)  # a fresh `stamp` each
        figures[name] = out
        ir = f.inspect_llvm(f.signatures[0])
        assert ("NRT_incref" in ir) == (name == "plain"), name
    assert np.array_equal(figures["hot"], figures["plain"]) and figures["hot"][0] > 0  # the same metres, some
    for body in (cost._segment_body, cost._set_in_body, cost._group_kernel, dcastar_pso._astar_body,
                 dcastar_pso._move_kernel, dcastar_pso._merged_kernel, dcastar_pso._repairs_kernel):
        assert body.targetoptions.get("_nrt") is False, body.py_func.__name__


def _hot_callee_faults(roots) -> tuple[list[str], set[str]]:
    """Walk what the `hot` functions `roots` call (by name, through inlined helpers, which compile under their
    caller's flags): each callee numba does not inline that leaves the runtime or the error model to be inherited.
    Returns (faults, every callee reached)."""
    import ast
    import inspect
    import textwrap
    import types

    from numba.core.registry import CPUDispatcher

    faults, seen, todo = [], set(), list(roots)
    while todo:
        fn = todo.pop()
        g = {**fn.py_func.__globals__, **inspect.getclosurevars(fn.py_func).nonlocals}
        for node in ast.walk(ast.parse(textwrap.dedent(inspect.getsource(fn.py_func)))):
            if not isinstance(node, ast.Call):
                continue
            f = node.func
            target = g.get(f.id) if isinstance(f, ast.Name) else None
            if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name):
                mod = g.get(f.value.id)
                target = getattr(mod, f.attr, None) if isinstance(mod, types.ModuleType) else None
            if not isinstance(target, CPUDispatcher):
                continue
            name = f"{target.py_func.__module__}.{target.py_func.__name__}"
            if name in seen:
                continue
            seen.add(name)
            opts = target.targetoptions
            if opts.get("inline") != "always" and (opts.get("_nrt") is not False or "error_model" not in opts):
                faults.append(f"{fn.py_func.__name__} -> {name}")
            todo.append(target)
    return faults, seen


def test_what_a_hot_kernel_calls_compiles_the_same_whoever_calls_it_first() -> None:
    """numba compiles a callee under its first caller's flags where the callee leaves them unset (the runtime, the
    error model): a plain njit callee of a `hot` body compiled without the runtime when that body came first, and
    there one that allocated (airspace's np.sort) failed to compile — a fresh install's first plan failed in
    `_astar_body`. Every callee of every `hot` function in the package that numba does not inline sets both (is
    `hot`); the walk finds the zone geometry the kernels call, and flags a plain callee planted under a hot one."""
    import importlib
    import pkgutil
    from pathlib import Path

    from numba import njit
    from numba.core.registry import CPUDispatcher

    import mission_planner
    from mission_planner.jit import hot

    roots = []
    for info in pkgutil.walk_packages(mission_planner.__path__, "mission_planner."):
        spec = importlib.util.find_spec(info.name)
        if spec.origin and spec.origin.endswith(".py") and "@hot(" in Path(spec.origin).read_text():
            module = importlib.import_module(info.name)
            roots += [v for v in vars(module).values()
                      if isinstance(v, CPUDispatcher) and v.targetoptions.get("_nrt") is False]
    assert len(roots) >= 12
    faults, seen = _hot_callee_faults(roots)
    assert faults == []
    assert {"mission_planner.airspace.segment_penetration", "mission_planner.airspace._inside_fraction_polygon",
            "mission_planner.cost._set_in_body", "mission_planner.cost.leg_inside"} <= seen

    @njit(cache=False)
    def plain(a):
        return np.sort(a)

    @hot(cache=False)
    def caller(a):
        return plain(a)[0]

    planted = _hot_callee_faults([caller])[0]
    assert len(planted) == 1 and planted[0].startswith("caller -> ") and planted[0].endswith(".plain")


def _cached_call_after_an_edit(tmp_path, stamped: bool) -> tuple[str, str]:
    """A package of two files, `helpers.py` (an inlined helper, x + 1) and `kern.py` (a cached kernel calling it),
    called in a fresh Python, then again after an edit of helpers.py alone (x + 100), with one numba cache; with
    `stamped` the package's functions are cached under `jit.package_locators`. The two printed results."""
    import os
    import subprocess
    import sys
    import time

    pkg = tmp_path / ("stamped" if stamped else "plain") / "pkgx"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    helper = "from numba import njit\n\n\n@njit(cache=True, inline='always')\ndef bump(x):\n    return x + {}\n"
    (pkg / "helpers.py").write_text(helper.format(1))
    (pkg / "kern.py").write_text("from numba import njit\n\nfrom pkgx.helpers import bump\n\n\n"
                                 "@njit(cache=True)\ndef f(x):\n    return bump(x)\n")
    code = ("import sys\nfrom pathlib import Path\n"
            f"sys.path.insert(0, {str(pkg.parent)!r})\n"
            "from mission_planner import jit\n"
            + (f"jit._numba_name('CacheImpl')._locator_classes[:0] = jit.package_locators(Path({str(pkg)!r}))\n"
               if stamped else "")
            + "import pkgx.kern\nprint(pkgx.kern.f(1))\n")
    env = {**os.environ, "NUMBA_CACHE_DIR": str(pkg.parent / "cache")}
    out = []
    for bump in (1, 100):
        if bump != 1:
            time.sleep(0.01)
            (pkg / "helpers.py").write_text(helper.format(bump))
        r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr[-2000:]
        out.append(r.stdout.strip())
    return out[0], out[1]


def test_a_cached_kernel_is_compiled_again_when_a_file_it_inlines_changes(tmp_path) -> None:
    """numba keys a function's cache by its own file only: a kernel that inlines a helper of another file keeps
    the old helper's code after that file changes (the stale pair below, the hazard of a `git pull` into the
    editable install, seen on the A* scan after an edit of `cost.leg_under`). Under the package's locators
    (`jit.package_locators`: the digest of every compiled source file in the stamp) it compiles again; and
    every cached function of mission_planner is under them."""
    from numba.core.registry import CPUDispatcher

    from mission_planner import airspace, cost, geometry, raster, tracking, tracking_px4
    from mission_planner.optimizers import dcastar_pso
    from mission_planner.terrain import grid

    assert _cached_call_after_an_edit(tmp_path, stamped=False) == ("2", "2")  # numba alone: stale
    assert _cached_call_after_an_edit(tmp_path, stamped=True) == ("2", "101")
    cached = [v for m in (airspace, cost, geometry, raster, tracking, tracking_px4, dcastar_pso, grid)
              for v in vars(m).values() if isinstance(v, CPUDispatcher) and type(v._cache).__name__ != "NullCache"]
    assert len(cached) > 40
    assert {type(d._cache._impl.locator).__name__ for d in cached} <= {
        "PackageUserProvidedCacheLocator", "PackageInTreeCacheLocator", "PackageUserWideCacheLocator"}


def test_the_compiled_passes_hand_the_set_in_the_array_types_set_in_costs_does() -> None:
    """`_set_in_body` compiles once per array types: the compiled passes' bars and costs are C-contiguous (n, n_mem)
    views of flat scratch (`dcastar_pso._pass_start`), the types `Problem.set_in_costs` passes, not column slices of
    an (n, m_max) array ('A' layout: a second compile of the largest kernel, ~15 s of a cold cache). The same call
    lists the pass's member groups and resets the legs' stamps."""
    import numba

    from mission_planner.optimizers.dcastar_pso import _pass_start

    n, m_max = 7, 5
    members, stamp = np.full(m_max, -9, dtype=np.int64), np.arange(4, dtype=np.int64)
    n_mem, beat, costs = _pass_start(1, 8, 3, n, members, stamp, np.arange(n * m_max, dtype=np.float64),
                                     np.zeros(n * m_max))
    assert n_mem == 3 and members[:n_mem].tolist() == [1, 4, 7] and (stamp == -1).all()  # groups 1, 4, 7 of 8
    assert beat.shape == costs.shape == (n, n_mem) and np.array_equal(beat.ravel(), np.arange(n * n_mem))
    want = numba.typeof(np.empty((n, n_mem)))  # set_in_costs's to_beat and costs (C-contiguous, made so there)
    assert numba.typeof(beat) == numba.typeof(costs) == want
    assert numba.typeof(np.empty((n, m_max))[:, :n_mem]) != want  # what the slices were


def test_a_fresh_install_compiles_the_a_star_scan_first(tmp_path) -> None:
    """The failure the rule above prevents, for real: in a process with an empty numba cache, the A* layer scan is
    the first kernel compiled (as in a fresh install's first plan, whose scenario has no zone) and it compiles
    and scans."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    scenario = Path(__file__).resolve().parents[1] / "examples" / "jacksboro.toml"
    code = (
        "import numpy as np\n"
        "from pathlib import Path\n"
        "from mission_planner.cost import Problem\n"
        "from mission_planner.optimizers.dcastar_pso import astar_route\n"
        "from mission_planner.scenario import load_scenario\n"
        f"p = Problem(load_scenario(Path({str(scenario)!r})), 6, 4)\n"
        "swarm = p.initial_swarm(8, np.random.default_rng(0))\n"
        "route = astar_route(p, swarm)\n"
        "print(route.shape, bool(np.isfinite(route).all()))\n")
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip() == "(6, 3) True"
    assert any((tmp_path / "numba").rglob("*astar_body*.nbc"))  # compiled here, not loaded


@pytest.mark.parametrize("zones", [False, True])
def test_gbest_assembled_in_one_compiled_call_is_the_one_assembled_pass_by_pass(monkeypatch, tmp_path, zones):
    """gbest_DC's assembly and the pbests' set-in passes run as one compiled call each where their set-in runs on
    one thread (`_assemble_kernel`, `_set_into_kernel`), pass by pass in Python where it is threaded: the same
    routes, costs, histories and evaluation counts, with threats, terrain, the swarm's and repaired candidates,
    and (second case) a no-fly polygon across the route."""
    from pathlib import Path

    from mission_planner.optimizers import dcastar_pso, run_optimizer
    from mission_planner.scenario import load_scenario

    path = Path(__file__).resolve().parents[1] / "examples" / "jacksboro.toml"
    if zones:
        text = path.read_text()
        path = tmp_path / "zoned.toml"
        path.write_text(text + "\n[[no_fly]]\nname = \"R-2\"\nfloor_m = 0\nceiling_m = 3000\n"
                        "polygon = [[36.575, -84.255], [36.575, -84.225], [36.545, -84.225], [36.545, -84.255]]\n")
    sc = load_scenario(path)
    assert len(sc.zones) == (1 if zones else 0)
    problem = Problem(sc, n_waypoints=12, divisions=5, clearance_m=40.0)
    calls = []
    for name in ("_assemble_kernel", "_set_into_kernel"):
        real = getattr(dcastar_pso, name)
        monkeypatch.setattr(dcastar_pso, name, lambda *a, _name=name, _real=real: calls.append(_name) or _real(*a))
    runs = {}
    for path_taken in ("compiled", "python"):
        if path_taken == "python":
            monkeypatch.setattr(Problem, "threaded", lambda self, kind, units: True)
        calls.clear()
        runs[path_taken] = [run_optimizer("dcastar-pso", problem, seed=s, iterations=20, particles=30, g0=g0)
                            for s, g0 in ((0, 0), (1, 12), (2, 2))]
        assert set(calls) == ({"_assemble_kernel", "_set_into_kernel"} if path_taken == "compiled" else set())
    for a, b in zip(runs["compiled"], runs["python"], strict=True):
        assert np.array_equal(a.route, b.route) and a.cost == b.cost
        assert a.history == b.history and a.evaluations == b.evaluations
