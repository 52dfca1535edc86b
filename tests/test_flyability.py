"""The flyability proof (`flight`, `checks.check_mission`): every metre of the flown path is judged.

Planted faults (a ridge raised under a random leg, first, last and return legs included, beyond the
terminal segments) are found every time; the same missions without the fault pass; the issue's
hand-written mission through a ridge is refused; the README's job ends in a planned return.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from mission_planner.checks import check_mission, mission_route
from mission_planner.cli import main
from mission_planner.flight import (
    DEPARTURE,
    LANDING,
    RTL,
    TAKEOFF,
    TURN,
    FlightModel,
    Stop,
    departure,
    exact_minimum_points,
    flown_path,
    rtl_path,
)
from mission_planner.mission import NAV_LOITER_TO_ALT, NAV_RETURN_TO_LAUNCH, NAV_TAKEOFF, Mission
from mission_planner.planning import plan_route
from mission_planner.scenario import load_scenario
from tests.conftest import require_shared

ROOT = Path(__file__).resolve().parents[1]
JACKSBORO = ROOT / "examples" / "jacksboro.toml"

ISSUE_WAYPOINTS = """QGC WPL 110
0\t1\t0\t16\t0\t0\t0\t0\t44.3950000\t-71.1900000\t244.00\t1
1\t0\t3\t22\t15\t0\t0\t0\t0\t0\t100.00\t1
2\t0\t0\t16\t0\t0\t0\t0\t44.4296931\t-71.1322761\t478.57\t1
3\t0\t0\t16\t0\t0\t0\t0\t44.4250748\t-71.1145753\t640.00\t1
4\t0\t0\t20\t0\t0\t0\t0\t0\t0\t0\t1
"""


@pytest.fixture(scope="module")
def jacksboro():
    return load_scenario(JACKSBORO)


@pytest.fixture(scope="module")
def planned(jacksboro):
    """Planned missions on the README's scenario: ArduPilot RTL (planned return), PX4 landing,
    ArduPilot terrain-frame loiter; seeds the tests were not tuned on."""
    out = []
    for seed, firmware, ending, frame in ((11, "ardupilot", "rtl", "amsl"), (12, "px4", "land", "relative"),
                                          (13, "ardupilot", "loiter", "terrain")):
        res = plan_route(jacksboro.with_planner(seed=seed, iterations=60), firmware=firmware, ending=ending,
                         altitude_frame=frame)
        assert res.feasible, [v.message for v in res.check.violations]
        out.append(res)
    return out


def test_issue_mission_through_the_ridge_is_refused(tmp_path) -> None:
    dem = require_shared("dems/N44W072.hgt")
    scen = tmp_path / "wm.toml"
    scen.write_text(f"""[terrain]\ndem = "{dem}"\n[start]\nlat = 44.395\nlon = -71.19\nalt_agl_m = 60\n
[goal]\nlat = 44.425\nlon = -71.11\nalt_agl_m = 60\n
[vehicle]\nairspeed_ms = 22\nmax_bank_deg = 45\nmax_turn_deg = 90\nmax_climb_deg = 12\nmin_clearance_m = 40\n""")
    mission = tmp_path / "ridge.waypoints"
    mission.write_text(ISSUE_WAYPOINTS)
    r = CliRunner().invoke(main, ["check", str(scen), str(mission), "--json"])
    assert r.exit_code == 1, r.output
    import json

    data = json.loads(r.output)
    assert data["feasible"] is False
    # The leg from the takeoff to the first waypoint (item 1 here, row 2 of the file) passes under the
    # ridge: judged, named with its place, hundreds of metres below the floor.
    first = [v for v in data["violations"] if v["kind"] == "clearance" and "item 1 WAYPOINT" in v["message"]]
    assert first and first[0]["value"] < -300
    assert abs(first[0]["lat"] - 44.416) < 0.01 and abs(first[0]["lon"] + 71.154) < 0.01
    # The RTL ending is flown too: straight home at 100 m above home, through the same high ground.
    assert [v for v in data["violations"] if v.get("label") == "RTL" and v["value"] < 0]
    # Only a short climb-out is terminal, and it is reported with its length.
    (takeoff,) = data["terminal_segments"]
    # (22 m/s EAS is 24 m/s true at this ceiling: TECS's 5 m/s gives a 10.7° climb, not 12°)
    assert takeoff["phase"] == "takeoff" and 0 < takeoff["length_m"] < 600
    png = tmp_path / "profile.png"
    r = CliRunner().invoke(main, ["profile", str(scen), str(mission), "-o", str(png)])
    assert r.exit_code == 0 and png.stat().st_size > 10_000 and "violation(s)" in r.output


def test_the_readme_job_ends_in_a_planned_return(jacksboro, tmp_path) -> None:
    out = tmp_path / "jb.plan"
    r = CliRunner().invoke(main, ["plan", str(JACKSBORO), "-o", str(out), "--seed", "3"])
    assert r.exit_code == 0, r.output
    from mission_planner.export import read_mission

    mission = read_mission(out)
    commands = [i.command for i in mission.items]
    assert commands[0] == NAV_TAKEOFF and commands[-1] == NAV_RETURN_TO_LAUNCH and NAV_LOITER_TO_ALT in commands
    turn = commands.index(NAV_LOITER_TO_ALT)
    out_wps = [(i.x, i.y, i.z) for i in mission.items[1:turn]]
    back_wps = [(i.x, i.y, i.z) for i in mission.items[turn + 1:-1]]
    assert back_wps[:-1] == out_wps[-2::-1]  # the route flown back, then the start
    report = check_mission(jacksboro, mission)
    assert report.feasible and report.min_clearance_m >= 40.0
    r = CliRunner().invoke(main, ["check", str(JACKSBORO), str(out)])
    assert r.exit_code == 0, r.output
    # The same mission as the planner wrote it before: the route, then RTL straight home at 100 m.
    old = dataclasses.replace(mission, items=mission.items[:turn] + mission.items[-1:])
    old_report = check_mission(jacksboro, old)
    rtl = [v for v in old_report.violations if v.label == "RTL"]
    assert rtl and rtl[0].value < -300  # through the Cumberland ridge, ~390 m below its crest
    lat, lon = rtl[0].where
    assert 36.55 < lat < 36.59 and -84.30 < lon < -84.25
    assert float(jacksboro.terrain.elevation_latlon(lat, lon)) > 900


def _plant(scenario, x: float, y: float, top_m: float):
    """A copy of the scenario whose DEM has the four posts around (x, y) raised to `top_m`."""
    terrain = copy.copy(scenario.terrain)
    terrain._z = scenario.terrain._z.copy()
    col, row = terrain.pixel(x, y)
    c0, r0 = int(math.floor(col[0])), int(math.floor(row[0]))
    terrain._z[r0:r0 + 2, c0:c0 + 2] = np.maximum(terrain._z[r0:r0 + 2, c0:c0 + 2], top_m)
    return dataclasses.replace(scenario, terrain=terrain)


def test_planted_ridges_are_found_every_time(jacksboro, planned) -> None:
    rng = np.random.default_rng(20261215)
    found, cases = 0, 0
    legs_hit = set()
    for res in planned:
        model = FlightModel.of(jacksboro, firmware=res.mission.firmware)
        clean = check_mission(jacksboro, res.mission, model, failsafe=False)
        assert clean.feasible
        path = clean.flown
        # Beyond the terminal segments by three DEM cells (a raised cell moves the ground within one);
        # not on terrain-following legs, where the aircraft follows the DEM and so climbs over a ridge.
        far = np.ones(len(path.xyz), bool)
        # Likewise three cells from a terrain-frame waypoint, whose altitude is the DEM's plus its own.
        moving = [s.xyz for s in mission_route(jacksboro, res.mission, model).stops if s.agl_m is not None]
        for q in list(path.xyz[path.terminal]) + moving:
            far &= np.hypot(path.xyz[:, 0] - q[0], path.xyz[:, 1] - q[1]) > 3 * jacksboro.terrain.resolution_m
        judged = np.flatnonzero(~path.terminal & (path.phase != TURN) & np.isfinite(path.ground_m) & far
                                & ~path.following)
        legs = np.unique(path.leg[judged])
        for _ in range(70):
            leg = int(rng.choice(legs))  # every leg equally likely: first, last and the return too
            k = int(rng.choice(judged[path.leg[judged] == leg]))
            x, y, z = path.xyz[k]
            top = z - 0.5 * path.floor_m[k] if path.phase[k] != RTL else z - 0.5 * jacksboro.vehicle.min_clearance_m
            if np.isfinite(path.ground_m[k]) and top <= path.ground_m[k]:
                continue
            faulty = _plant(jacksboro, x, y, top)
            report = check_mission(faulty, res.mission, model, failsafe=False)
            cases += 1
            hit = [v for v in report.violations if v.kind == "clearance"]
            cell = jacksboro.terrain.resolution_m
            near = [v for v in hit if v.where is not None and
                    np.hypot(*(faulty.to_local([[*v.where, 0.0]])[0, :2] - (x, y))) < 3 * cell]
            found += bool(near)
            legs_hit.add((id(res), leg))
    assert cases >= 180
    assert found == cases, f"{cases - found} of {cases} planted ridges missed"
    assert len(legs_hit) >= 20


def test_planned_missions_pass_an_independent_densified_recheck(jacksboro, planned, tmp_path) -> None:
    sys.path.insert(0, str(ROOT))
    from benchmarks.bench_flyability import densified_recheck
    from mission_planner.export import read_mission, write_mission

    for k, res in enumerate(planned):
        f = write_mission(res.mission, tmp_path / f"m{k}.plan")
        bad, worst_out, worst_in = densified_recheck(jacksboro, read_mission(f), res.check)
        assert bad == 0 and worst_out >= 40.0 - 1e-3 and worst_in >= -1e-3


def test_terminal_is_only_near_the_ground(planned) -> None:
    for res in planned:
        path = res.check.flown
        assert path.terminal.any()
        # Terminal samples are on the takeoff climb or the landing approach, never elsewhere.
        assert set(np.unique(path.phase[path.terminal])) <= {TAKEOFF, LANDING}
        # The climb-out's terminal part ends before the climb does; the turn after it is judged.
        assert not path.terminal[path.phase == DEPARTURE].any()
        for t in res.check.terminal:
            assert t["length_m"] < 2500


def test_exact_minimum_is_the_dense_minimum(jacksboro) -> None:
    rng = np.random.default_rng(5)
    sp = jacksboro.space
    for _ in range(40):
        a = np.array([rng.uniform(sp.x_min, sp.x_max), rng.uniform(sp.y_min, sp.y_max), rng.uniform(400, 1200)])
        d = rng.normal(size=2)
        b = a + np.array([*(300.0 * d / np.linalg.norm(d)), rng.uniform(-60, 60)])
        if not jacksboro.terrain.contains(b[0], b[1])[0]:
            continue
        pts = exact_minimum_points(jacksboro.terrain, np.vstack([a, b]))
        exact = float(np.min(pts[:, 2] - jacksboro.terrain.elevation(pts[:, 0], pts[:, 1])))
        t = np.linspace(0, 1, 20001)[:, None]
        dense = a + t * (b - a)
        brute = float(np.min(dense[:, 2] - jacksboro.terrain.elevation(dense[:, 0], dense[:, 1])))
        assert brute - 0.01 <= exact <= brute + 1e-3  # to a millimetre (the frame-to-pixel map)


def _exact_minimum_points_chord_by_chord(terrain, p: np.ndarray) -> np.ndarray:
    """`flight.exact_minimum_points` as it was written before it cut every chord at once: one chord at a time."""
    col, row = terrain.pixel(p[:, 0], p[:, 1])
    ts = []
    for k in range(len(p) - 1):
        cut = [0.0, 1.0]
        for q0, q1 in ((col[k], col[k + 1]), (row[k], row[k + 1])):
            if q0 < 0 or q1 < 0 or q0 == q1:
                continue
            lo, hi = (q0, q1) if q0 < q1 else (q1, q0)
            cut.extend((m - q0) / (q1 - q0) for m in range(math.floor(lo) + 1, math.ceil(hi)))
        cut = sorted(set(cut))
        ts.append(cut + [0.5 * (a + b) for a, b in zip(cut[:-1], cut[1:], strict=False)])
    chord = np.concatenate([np.full(len(t), k) for k, t in enumerate(ts)])
    tt = np.concatenate([np.asarray(t) for t in ts])
    q = p[chord] + tt[:, None] * (p[chord + 1] - p[chord])
    clr = q[:, 2] - np.asarray(terrain.elevation(q[:, 0], q[:, 1], strict=False), dtype=float)
    extra_t, extra_k, pos = [], [], 0
    for k, t in enumerate(ts):
        m = (len(t) + 1) // 2
        cuts, mids = t[:m], t[m:]
        for j, tm in enumerate(mids):
            ya, yb, ym = clr[pos + j], clr[pos + j + 1], clr[pos + m + j]
            d2 = ya - 2 * ym + yb
            if np.isfinite(d2) and d2 > 1e-12:
                vert = tm + 0.5 * (cuts[j + 1] - cuts[j]) * (ya - yb) / (2 * d2)
                if cuts[j] < vert < cuts[j + 1]:
                    extra_t.append(vert)
                    extra_k.append(k)
        pos += len(t)
    keep = (tt > 0) & (tt < 1)
    chord = np.concatenate([chord[keep], np.asarray(extra_k, dtype=int), np.arange(len(p) - 1)])
    tt = np.concatenate([tt[keep], np.asarray(extra_t, dtype=float), np.zeros(len(p) - 1)])
    order = np.lexsort((tt, chord))
    chord, tt = chord[order], tt[order]
    return np.vstack([p[chord] + tt[:, None] * (p[chord + 1] - p[chord]), p[-1:]])


def test_exact_minimum_points_cut_at_once_are_the_chord_by_chord_points(jacksboro) -> None:
    """Bit for bit, on walks of short and long legs, spirals like a climb-out's, polylines partly off the DEM,
    on a grid of the frame, with vertical and repeated legs (a crossing or vertex given to the wrong chord, or a
    midpoint lost, changes the points)."""
    rng = np.random.default_rng(3)
    ter = jacksboro.terrain
    x0, x1, y0, y1 = ter.bounds
    for trial in range(120):
        n = 2 if trial % 10 == 0 else int(rng.integers(3, 50))
        kind = trial % 4
        if kind == 0:
            th = np.cumsum(rng.uniform(-2, 2, n))
            step = rng.uniform(1, 1500, n)[:, None] * np.column_stack([np.cos(th), np.sin(th)])
            xy = np.array([rng.uniform(x0 + 5000, x1 - 5000), rng.uniform(y0 + 5000, y1 - 5000)]) + np.cumsum(step, 0)
        elif kind == 1:
            th = np.linspace(0, rng.uniform(2, 30), n)
            xy = np.array([rng.uniform(x0 + 900, x1 - 900), rng.uniform(y0 + 900, y1 - 900)]) + \
                rng.uniform(50, 400) * np.column_stack([np.cos(th), np.sin(th)])
        elif kind == 2:
            xy = np.column_stack([rng.uniform(x0 - 3000, x1 + 3000, n), rng.uniform(y0 - 3000, y1 + 3000, n)])
        else:
            col, row = rng.integers(1, 60, (2, n)).astype(float)
            xy = np.column_stack([x0 + 30.0 * col, y0 + 30.0 * row])
        p = np.column_stack([xy, rng.uniform(200, 700, n)])
        if n > 6:
            p[2] = p[1] + [0.0, 0.0, 15.0]  # vertical
            p[4] = p[3]  # repeated
            p[6, 1] = p[5, 1]  # along a row of the frame
        assert np.array_equal(exact_minimum_points(ter, p), _exact_minimum_points_chord_by_chord(ter, p))


def test_exact_minimum_of_a_polyline_is_each_chords_dense_minimum(jacksboro) -> None:
    """All chords are cut at once: each one's points must stay its own (a crossing or vertex given to the
    wrong chord, or a chord's cuts lost where the one before has none, moves a chord's minimum)."""
    rng = np.random.default_rng(11)
    sp, ter = jacksboro.space, jacksboro.terrain
    for _ in range(6):
        c = np.array([rng.uniform(sp.x_min + 2000, sp.x_max - 2000), rng.uniform(sp.y_min + 2000, sp.y_max - 2000)])
        th = np.cumsum(rng.uniform(-1.5, 1.5, 14))  # a walk of legs 20–300 m long, as the test above
        step = rng.uniform(20, 300, 14)[:, None] * np.column_stack([np.cos(th), np.sin(th)])
        p = np.column_stack([c + np.cumsum(step, axis=0), rng.uniform(300, 700, 14)])
        p[5] = p[4] + [0.0, 0.0, 20.0]  # a vertical chord: no crossings
        p[9, 1] = p[8, 1]  # a chord along a row of the map
        out = exact_minimum_points(ter, p)
        at = [int(np.flatnonzero((out == q).all(axis=1))[0]) for q in p]  # the corners, kept exactly, in order
        assert at == sorted(at) and at[-1] == len(out) - 1
        clr = out[:, 2] - ter.elevation(out[:, 0], out[:, 1])
        t = np.linspace(0, 1, 20001)[:, None]
        for k in range(len(p) - 1):
            exact = float(np.min(clr[at[k]:at[k + 1] + 1]))
            dense = p[k] + t * (p[k + 1] - p[k])
            brute = float(np.min(dense[:, 2] - ter.elevation(dense[:, 0], dense[:, 1])))
            assert brute - 0.01 <= exact <= brute + 1e-3


def test_departure_turns_at_the_radius_and_points_at_the_target() -> None:
    p = np.array([0.0, 0.0, 100.0])
    target = np.array([-2000.0, 500.0, 300.0])
    path = departure(p, np.array([0.0, 1.0]), target, 50.0, 5.0)
    assert np.allclose(path[-1], target)
    # A left turn of radius 50 m about (-50, 0), then straight: the last leg points at the target.
    arc = path[np.hypot(path[:, 0] + 50, path[:, 1]) < 50.0 + 1e-6]
    assert len(arc) > 5
    straight = path[-1, :2] - path[-2, :2]
    tangent = path[-1, :2] - arc[-1, :2]
    assert np.cross(straight, tangent) == pytest.approx(0.0, abs=1e-6)
    assert np.all(np.diff(path[:, 2]) >= 0) and path[0, 2] == 100.0


def test_rtl_climbs_at_the_limit_or_glides_down() -> None:
    home = np.array([0.0, 0.0, 0.0])
    up = rtl_path(np.array([10_000.0, 0.0, 200.0]), home, 600.0, 10.0, 50.0)
    s = 10_000.0 - up[:, 0]
    assert np.allclose(up[:, 2], np.minimum(600.0, 200.0 + s * math.tan(math.radians(10.0))))
    down = rtl_path(np.array([10_000.0, 0.0, 900.0]), home, 600.0, 10.0, 50.0)
    assert down[0, 2] == 900.0 and down[-1, 2] == pytest.approx(600.0) and np.all(np.diff(down[:, 2]) <= 0)


def test_arduplane_landing_aims_short_and_flares(jacksboro) -> None:
    g = float(jacksboro.terrain.elevation(0.0, 0.0))
    stops = [Stop("start", np.array([-3000.0, 0.0, g + 300.0])), Stop("waypoint", np.array([-1500.0, 0.0, g + 150.0])),
             Stop("land", np.array([0.0, 0.0, g]))]
    path = flown_path(jacksboro, stops, FlightModel(firmware="ardupilot"))
    land = path.xyz[path.phase == LANDING]
    assert land[0, 2] == pytest.approx(g + 150.0) and land[-1, 2] == pytest.approx(g)
    # The glide aims LAND_FLARE_SEC × sink rate above the ground, a flare distance short of the point.
    slope = np.diff(land[:, 2]) / np.maximum(np.diff(land[:, 0]), 1e-9)
    assert slope.min() < -0.09 and slope[-1] > -0.02  # steep glide, shallow flare
    px4 = flown_path(jacksboro, stops, FlightModel(firmware="px4"))
    glide = px4.xyz[px4.phase == LANDING]
    # PX4: level at the previous waypoint's altitude until the 5° FW_LND_ANG slope, then down it.
    assert np.allclose(glide[:, 2], np.minimum(g + 150.0, g - glide[:, 0] * math.tan(math.radians(5.0))))
    assert path.terminal[path.phase == LANDING][-1]


def test_mission_route_stops_and_rtl(jacksboro, planned) -> None:
    res = planned[0]
    route = mission_route(jacksboro, res.mission)
    assert [s.kind for s in route.stops][:2] == ["home", "takeoff"] and route.stops[-1].kind == "rtl"
    home = res.mission.home
    assert route.stops[-1].xyz[2] == pytest.approx(home[2] + 100.0)  # ArduPlane RTL_ALTITUDE default
    model = FlightModel.of(jacksboro, firmware="ardupilot", rtl_altitude_m=250.0)
    assert mission_route(jacksboro, res.mission, model).stops[-1].xyz[2] == pytest.approx(home[2] + 250.0)
    with pytest.raises(Exception, match="no planned home"):
        mission_route(jacksboro, Mission(items=res.mission.items, home=None))


def test_failsafe_rtl_is_made_safe_with_rtl_altitude_and_rally_points(jacksboro, tmp_path) -> None:
    out = tmp_path / "jb.plan"
    report = tmp_path / "r.json"
    r = CliRunner().invoke(main, ["plan", str(JACKSBORO), "-o", str(out), "--report", str(report), "--no-progress"])
    assert r.exit_code == 0, r.output
    import json

    rep = json.loads(report.read_text())
    fs = rep["check"]["failsafe"]
    # The default 100 m RTL altitude covers a fraction of the route; the planned RTL altitude and the
    # rally points in the mission cover nearly all of it (the rest is said, with its place).
    assert fs["share_safe"] >= 0.99 and rep["rtl_altitude_m"] > 100.0
    from mission_planner.export import read_mission

    mission = read_mission(out)
    assert len(mission.rally) == fs["rally_points"] == len(rep["rally_points"])
    model = FlightModel.of(jacksboro, firmware="ardupilot", rtl_altitude_m=rep["rtl_altitude_m"])
    again = check_mission(jacksboro, mission, model).failsafe
    assert again.share_safe == pytest.approx(fs["share_safe"], abs=1e-4)
    # Without them (no rally points, RTL_ALTITUDE left at ArduPlane's 100 m) most returns hit the ridges.
    plain = check_mission(jacksboro, dataclasses.replace(mission, rally=[])).failsafe
    assert plain.share_safe < 0.5
    r = CliRunner().invoke(main, ["check", str(JACKSBORO), str(out), "--rtl-altitude", str(rep["rtl_altitude_m"])])
    assert r.exit_code == 0 and "failsafe RTL at" in r.output


def test_failsafe_coverage_judges_each_start_as_its_own_return_would(jacksboro, planned) -> None:
    """The coverage reads the ground of every start's return in one call (`flight._grounds`); each start's
    verdict is still that of its own return (`return_is_safe`, which reads its ground itself), with rally
    points proposed where the default RTL altitude hits the ridges and without them."""
    from mission_planner.flight import (
        ARDUPLANE_WP_LOITER_RAD_M,
        failsafe_coverage,
        propose_rally_points,
        return_is_safe,
    )

    res = planned[0]
    home = np.asarray(mission_route(jacksboro, res.mission).stops[0].xyz, dtype=float)
    model = FlightModel.of(jacksboro, firmware="ardupilot", rtl_altitude_m=60.0)
    flown = check_mission(jacksboro, dataclasses.replace(res.mission, rally=[]), model).flown
    rally, with_rally = propose_rally_points(jacksboro, flown, home, model)
    assert len(rally) >= 1 and with_rally.rally_points == len(rally)
    radius = max(ARDUPLANE_WP_LOITER_RAD_M, jacksboro.vehicle.turn_radius_m)
    for cover, points in ((failsafe_coverage(jacksboro, flown, home, model), np.zeros((0, 3))), (with_rally, rally)):
        dests = np.vstack([[home[0], home[1], home[2] + model.rtl_m], points])
        assert 0 < cover.safe.sum() < len(cover.safe) or points.size  # some returns fail at 60 m without rally points
        for p, safe in zip(cover.starts, cover.safe, strict=True):
            dest = dests[int(np.argmin(np.hypot(*(dests[:, :2] - p[:2]).T)))]
            assert safe == return_is_safe(jacksboro, p, dest, radius)


@pytest.mark.parametrize("args", [["check", "--rtl-altitude", "nan"], ["check", "--rtl-altitude", "-5"],
                                  ["upload", "--home-tolerance", "inf"], ["upload", "--set-rtl-altitude", "nan"]])
def test_new_numeric_options_refuse_non_finite_values(args, tmp_path) -> None:
    cmd = [args[0]] + ([str(JACKSBORO), str(tmp_path / "none.plan")] if args[0] == "check"
                       else [str(tmp_path / "none.plan"), "--connect", "udpout:127.0.0.1:9"]) + args[1:]
    r = CliRunner().invoke(main, cmd)
    assert r.exit_code == 2 and "Invalid value" in r.output and "Traceback" not in r.output


@pytest.mark.parametrize("option", ["--max-cross-track", "--min-clearance", "--terminal-radius"])
@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "-1"])
def test_validate_thresholds_are_finite_and_in_range(option, value, tmp_path) -> None:
    # NaN made every comparison false: a failing flight passed. Now it is a usage error, exit 2.
    r = CliRunner().invoke(main, ["validate", "--plan", str(tmp_path / "p.plan"), "--log", str(tmp_path / "l.BIN"),
                                  option, value])
    assert r.exit_code == 2 and "Invalid value" in r.output
