"""Airspace: no-fly / keep-in zones — the exact penetration against shapely, scenario and file input,
planning around a zone on real DEMs over several seeds, and the geofence out of the plan (QGC schema,
MAVSDK's importer, MAVSDK's MissionRawServer)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from mission_planner.airspace import (
    CIRCLE,
    POLYGON,
    Zone,
    ZoneArrays,
    fence_items,
    penetration,
    read_zone_file,
    zones_from_fence_items,
)
from mission_planner.cli import main

shapely = pytest.importorskip("shapely", reason="shapely (a test dependency) is not installed")
from shapely.geometry import LineString, Point  # noqa: E402
from shapely.geometry import Polygon as SPolygon  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
JACKSBORO = REPO / "examples" / "jacksboro.toml"


# --- geometry against shapely ----------------------------------------------------------------------
def _star(rng, n: int, r0: float, r1: float) -> np.ndarray:
    """A non-convex ring: n points at alternating radii around a random centre."""
    c = rng.uniform(-500, 500, 2)
    ang = np.sort(rng.uniform(0, 2 * np.pi, n))
    rad = np.where(np.arange(n) % 2 == 0, r1, r0) * rng.uniform(0.7, 1.0, n)
    return np.column_stack([c[0] + rad * np.cos(ang), c[1] + rad * np.sin(ang)])


def _slab_clip(a, b, floor, ceil):
    """The part of 3-D segment a→b between floor and ceiling, as (a', b') or None."""
    dz = b[2] - a[2]
    if dz == 0:
        return (a, b) if floor <= a[2] <= ceil else None
    t0, t1 = sorted(((floor - a[2]) / dz, (ceil - a[2]) / dz))
    t0, t1 = max(t0, 0.0), min(t1, 1.0)
    if t1 <= t0:
        return None
    return a + t0 * (b - a), a + t1 * (b - a)


def _shapely_len(a, b, geom, floor, ceil, inclusion):
    a, b = np.asarray(a, float), np.asarray(b, float)
    seg3 = float(np.linalg.norm(b - a))
    seg2 = float(np.hypot(*(b - a)[:2]))
    if inclusion:  # horizontal: the part outside
        if seg2 == 0:
            return 0.0 if geom.covers(Point(a[:2])) else seg3
        inside = LineString([a[:2], b[:2]]).intersection(geom).length
        return (seg2 - inside) / seg2 * seg3
    clipped = _slab_clip(a, b, floor, ceil)
    if clipped is None:
        return 0.0
    p, q = clipped
    part3 = float(np.linalg.norm(q - p))
    part2 = float(np.hypot(*(q - p)[:2]))
    if part2 == 0:
        return part3 if geom.covers(Point(p[:2])) else 0.0
    return LineString([p[:2], q[:2]]).intersection(geom).length / part2 * part3


@pytest.mark.parametrize("inclusion", [False, True])
def test_polygon_penetration_matches_shapely(inclusion):
    rng = np.random.default_rng(7)
    worst = 0.0
    for case in range(300):
        ring = _star(rng, int(rng.integers(3, 14)), 200.0, 900.0)
        poly = SPolygon(ring)
        if not poly.is_valid:
            continue
        floor, ceil = sorted(rng.uniform(0, 1000, 2)) if case % 3 else (-math.inf, math.inf)
        zone = Zone("z", POLYGON, inclusion, ring=ring, floor_m=floor, ceiling_m=ceil)
        a = np.r_[rng.uniform(-1500, 1500, 2), rng.uniform(0, 1000)]
        b = np.r_[rng.uniform(-1500, 1500, 2), rng.uniform(0, 1000)]
        got = penetration(np.array([a, b]), ZoneArrays.of([zone]))[0]
        want = _shapely_len(a, b, poly, floor, ceil, inclusion)
        worst = max(worst, abs(got - want))
    assert worst < 1e-6  # metres


def test_circle_penetration_matches_shapely():
    rng = np.random.default_rng(11)
    for _ in range(200):
        c = rng.uniform(-300, 300, 2)
        r = float(rng.uniform(50, 600))
        floor, ceil = sorted(rng.uniform(0, 1000, 2))
        zone = Zone("c", CIRCLE, centre=(float(c[0]), float(c[1])), radius_m=r, floor_m=floor, ceiling_m=ceil)
        a = np.r_[rng.uniform(-1000, 1000, 2), rng.uniform(0, 1000)]
        b = np.r_[rng.uniform(-1000, 1000, 2), rng.uniform(0, 1000)]
        got = penetration(np.array([a, b]), ZoneArrays.of([zone]))[0]
        disk = Point(c).buffer(r, quad_segs=2048)
        want = _shapely_len(a, b, disk, floor, ceil, False)
        assert got == pytest.approx(want, abs=2e-3 * r)


def test_penetration_sums_over_zones_and_sees_a_segment_inside():
    ring = np.array([[0, 0], [100, 0], [100, 100], [0, 100.0]])
    zones = ZoneArrays.of([Zone("a", POLYGON, ring=ring), Zone("b", POLYGON, ring=ring + [200, 0])])
    line = np.array([[-50, 50, 10], [350, 50, 10.0]])
    assert penetration(line, zones)[0] == pytest.approx(200.0)
    inner = np.array([[10, 10, 0], [90, 90, 0.0]])  # wholly inside: no crossing at all
    assert penetration(inner, zones)[0] == pytest.approx(math.hypot(80, 80))


# --- scenario and files -------------------------------------------------------------------------------
def _scenario_text(extra: str) -> str:
    return JACKSBORO.read_text().replace("[vehicle]", extra + "\n[vehicle]")


def _load(tmp_path, extra: str):
    from mission_planner.scenario import load_scenario

    p = tmp_path / "s.toml"
    p.write_text(_scenario_text(extra))
    return load_scenario(p)


BAND = ("[[no_fly]]\nname = \"R-2\"\n"
        "polygon = [[36.575, -84.255], [36.575, -84.225], [36.545, -84.225], [36.545, -84.255]]\n")


def test_scenario_zones_and_their_errors(tmp_path):
    sc = _load(tmp_path, BAND + "floor_m = 0\nceiling_m = 3000\n"
               "[[no_fly]]\nlat = 36.70\nlon = -84.30\nradius_m = 800\nreference = \"agl\"\nceiling_m = 120\n"
               "[[rally]]\nlat = 36.58\nlon = -84.30\nalt_rel_m = 150\n")
    assert [z.kind for z in sc.zones] == ["no-fly polygon", "no-fly circle"] and sc.rally == [(36.58, -84.30, 150.0)]
    circle = sc.zones[1]
    # AGL made AMSL conservatively: the ceiling at the highest ground inside + 120 m.
    x, y = circle.centre
    g = sc.terrain.elevation(np.array([x, x + 700, x - 700]), np.array([y, y, y]))
    assert circle.ceiling_m >= g.max() + 120 and circle.floor_m == -math.inf
    bad = {
        "polygon = [[36.5, -84.2], [36.6, -84.2]]": "at least 3 distinct points",
        "polygon = [[36.5, -84.2], [36.6, -84.2], [36.6, -84.3]]\nlat = 36.5\nlon = -84.2\nradius_m = 5": "either",
        "lat = 36.60\nlon = -84.38\nradius_m = 500": "[start] lies inside no-fly circle",
        "lat = 36.55\nlon = -84.2\nradius_m = 500\nfloor_m = 900\nceiling_m = 800": "must be above floor_m",
        "polygon = [[36.5, -84.2], [36.6, \"x\"], [36.6, -84.3]]": "list of [lat, lon] number pairs",
        "lat = 36.55\nlon = -84.2\nradius_m = 500\nnmae = \"x\"": "unknown key 'nmae'",
    }
    from mission_planner.errors import ScenarioError

    for body, message in bad.items():
        with pytest.raises(ScenarioError, match=None) as exc:
            _load(tmp_path, "[[no_fly]]\n" + body + "\n")
        assert message in str(exc.value), (body, str(exc.value))


def _kml(path: Path, ring_lonlat) -> Path:
    coords = " ".join(f"{lon},{lat},0" for lat, lon in ring_lonlat)
    path.write_text(f"""<?xml version="1.0" encoding="UTF-8"?>
<kml xmlns="http://www.opengis.net/kml/2.2"><Document><Placemark><name>R-2 range</name>
<Polygon><outerBoundaryIs><LinearRing><coordinates>{coords}</coordinates></LinearRing></outerBoundaryIs></Polygon>
</Placemark></Document></kml>""")
    return path


R2 = [(36.575, -84.255), (36.575, -84.225), (36.545, -84.225), (36.545, -84.255), (36.575, -84.255)]


def test_zone_files_kml_kmz_geojson_plan(tmp_path):
    import zipfile

    from mission_planner.scenario import load_scenario

    sc = load_scenario(JACKSBORO)
    kml = _kml(tmp_path / "a.kml", R2)
    kmz = tmp_path / "a.kmz"
    with zipfile.ZipFile(kmz, "w") as zf:
        zf.write(kml, "doc.kml")
    gj = tmp_path / "a.geojson"
    gj.write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"name": "R-2 range", "ceiling_m": 2000},
         "geometry": {"type": "Polygon", "coordinates": [[[lon, lat] for lat, lon in R2]]}},
        {"type": "Feature", "properties": {"radius_m": 400},
         "geometry": {"type": "Point", "coordinates": [-84.3, 36.7]}},
        {"type": "Feature", "properties": {},
         "geometry": {"type": "LineString", "coordinates": [[-84.3, 36.7], [-84.2, 36.6]]}},
    ]}))
    a, b, c = (read_zone_file(p, sc.frame, sc.terrain) for p in (kml, kmz, gj))
    assert a[0].name == "R-2 range" and len(a[0].ring) == 4  # the closing point is dropped
    assert np.allclose(a[0].ring, b[0].ring) and np.allclose(a[0].ring, c[0].ring)
    assert c[0].ceiling_m == 2000 and c[1].shape == CIRCLE and c[1].radius_m == 400 and len(c) == 2
    # A zone written into a .plan's geoFence reads back from it, as the zone it was.
    from mission_planner.export import write_mission
    from mission_planner.mission import Mission, MissionItem

    mission = Mission(items=[MissionItem(16, 3, (0, 0, 0, 0), 36.6, -84.3, 100.0)], home=(36.6, -84.38, 470.0),
                      fence=fence_items([a[0], c[1]]))
    plan = write_mission(mission, tmp_path / "f.plan")
    d = read_zone_file(plan, sc.frame, sc.terrain)
    assert [z.shape for z in d] == [POLYGON, CIRCLE] and not d[0].inclusion and not d[1].inclusion
    assert np.allclose(d[0].ring, a[0].ring, atol=0.02) and d[1].radius_m == 400
    for text, message in (("{", "not JSON"), ('{"type": "FeatureCollection", "features": []}', "no Polygon")):
        bad = tmp_path / "bad.geojson"
        bad.write_text(text)
        r = CliRunner().invoke(main, ["plan", str(JACKSBORO), "--no-fly", str(bad), "-o", str(tmp_path / "x.plan")])
        assert r.exit_code == 2 and message in r.stderr and "Traceback" not in r.output, r.output


# --- planning around a zone ------------------------------------------------------------------------------
def _direct_line_penetration(sc, zones) -> float:
    return float(penetration(np.array([sc.start, sc.goal]), ZoneArrays.of(zones)).sum())


def test_kml_zone_across_the_direct_line_is_avoided_over_seeds(tmp_path):
    """plan --no-fly with a KML polygon across the straight line start → goal, on the Jacksboro DEM,
    3 seeds: every mission is feasible and its flown path (turn arcs, takeoff, RTL) stays out."""
    from mission_planner.airspace import add_zone_files
    from mission_planner.export import read_mission
    from mission_planner.scenario import load_scenario

    kml = _kml(tmp_path / "r2.kml", R2)
    sc = add_zone_files(load_scenario(JACKSBORO), [kml])
    assert _direct_line_penetration(sc, sc.zones) > 2000  # it does block the direct line
    ring = SPolygon(sc.zones[0].ring)
    for seed in range(1, 4):
        out = tmp_path / f"s{seed}.plan"
        r = CliRunner().invoke(main, ["plan", str(JACKSBORO), "--no-fly", str(kml), "--seed", str(seed), "-o", str(out),
                                      "--report", str(tmp_path / f"s{seed}.json")])
        assert r.exit_code == 0, (seed, r.output)
        # An independent look: the waypoints' polyline (shapely) does not enter the polygon.
        mission = read_mission(out)
        lla = np.array([[i.x, i.y, 0.0] for i in mission.items if i.command == 16])
        xy = sc.to_local(lla)[:, :2]
        assert LineString(xy).intersection(ring).length == 0.0, seed
        report = json.loads((tmp_path / f"s{seed}.json").read_text())
        assert report["feasible"] and not report["violations"]


def test_fence_out_of_the_plan(tmp_path):
    """plan --fence --fence-from-threats: the .plan's geoFence follows QGroundControl's schema, holds the
    zone and a circle per threat, MAVSDK's importer reads it, and check judges the route against it."""
    kml = _kml(tmp_path / "r2.kml", R2)
    out = tmp_path / "f.plan"
    r = CliRunner().invoke(main, ["plan", str(JACKSBORO), "--no-fly", str(kml), "--fence", "--fence-from-threats",
                                  "--seed", "2", "-o", str(out)])
    assert r.exit_code == 0, r.output
    plan = json.loads(out.read_text())
    fence = plan["geoFence"]
    assert fence["version"] == 2 and set(fence) == {"version", "polygons", "circles"}
    assert [(p["inclusion"], p["version"], len(p["polygon"])) for p in fence["polygons"]] == [(False, 1, 4)]
    assert fence["polygons"][0]["polygon"][0] == [36.575, -84.255]
    assert len(fence["circles"]) == 3 and all(c["inclusion"] is False and c["version"] == 1 and
                                              set(c["circle"]) == {"center", "radius"} for c in fence["circles"])
    assert sorted(c["circle"]["radius"] for c in fence["circles"]) == [1800, 2000, 2500]
    # check reads the fence back and finds the route clear of it ...
    ok = CliRunner().invoke(main, ["check", str(JACKSBORO), str(out)])
    assert ok.exit_code == 0, ok.output
    # ... and a fence moved onto the route is a no_fly violation, exit 1.
    on_route = [it for it in plan["mission"]["items"] if it.get("command") == 16][3]  # a waypoint of the route
    plan["geoFence"]["circles"][0]["circle"]["center"] = [on_route["params"][4], on_route["params"][5]]
    plan["geoFence"]["circles"][0]["circle"]["radius"] = 500
    moved = tmp_path / "moved.plan"
    moved.write_text(json.dumps(plan))
    bad = CliRunner().invoke(main, ["check", str(JACKSBORO), str(moved), "--json"])
    assert bad.exit_code == 1 and any(v["kind"] == "no_fly" for v in json.loads(bad.stdout)["violations"])


def test_fence_needs_a_plan_file(tmp_path):
    r = CliRunner().invoke(main, ["plan", str(JACKSBORO), "--fence", "-o", str(tmp_path / "x.kml")])
    assert r.exit_code == 2 and "geofence" in r.stderr


def test_mavsdk_importer_reads_the_fence(tmp_path):
    pytest.importorskip("mavsdk.plugins.mission_raw.mission_raw", reason="mavsdk without the native MissionRaw")
    from test_export_mavsdk import ARDUPILOT, StandInVehicle

    from mission_planner.export import read_mission

    kml = _kml(tmp_path / "r2.kml", R2)
    out = tmp_path / "f.plan"
    r = CliRunner().invoke(main, ["plan", str(JACKSBORO), "--no-fly", str(kml), "--fence", "--fence-from-threats",
                                  "--seed", "2", "-o", str(out)])
    assert r.exit_code == 0, r.output
    ours = read_mission(out).fence
    with StandInVehicle(ARDUPILOT) as mission_raw:
        data = mission_raw.import_qgroundcontrol_mission(str(out))
    got = data.geofence_items
    assert [g.command for g in got] == [i.command for i in ours] == [5002] * 4 + [5004] * 3
    for g, i in zip(got, ours, strict=True):
        assert abs(g.x / 1e7 - i.x) <= 1e-7 and abs(g.y / 1e7 - i.y) <= 1e-7
        assert g.param1 == pytest.approx(i.params[0])


def test_fence_upload_to_mavsdk_server_and_back(tmp_path):
    pytest.importorskip("mavsdk.plugins.mission_raw_server", reason="mavsdk without MissionRawServer")
    from mavlink_relay import MavsdkVehicle

    from mission_planner.export import read_mission
    from mission_planner.mavlink import download, upload

    kml = _kml(tmp_path / "r2.kml", R2)
    out = tmp_path / "f.plan"
    assert CliRunner().invoke(main, ["plan", str(JACKSBORO), "--no-fly", str(kml), "--fence", "--fence-from-threats",
                                     "--seed", "2", "-o", str(out)]).exit_code == 0
    mission = read_mission(out)
    v = MavsdkVehicle()
    try:
        result = upload(mission, v.url)
        assert result.verified and result.counts["geofence"] == 7
        back = download(v.url).mission
    finally:
        v.close()
    assert [(b.command, round(b.x, 7), round(b.y, 7), b.params[0]) for b in back.fence] == \
        [(m.command, m.x, m.y, m.params[0]) for m in mission.fence]


def test_zones_from_fence_items_refuses_a_broken_polygon():
    from mission_planner.errors import MissionFileError
    from mission_planner.mission import MissionItem
    from mission_planner.scenario import load_scenario

    sc = load_scenario(JACKSBORO)
    items = [MissionItem(5002, 0, (4.0, 0, 0, 0), 36.5 + k * 0.01, -84.2, 0.0) for k in range(3)]
    with pytest.raises(MissionFileError, match="incomplete"):
        zones_from_fence_items(items, sc.frame, sc.terrain)


def test_show_and_profile_draw_the_zones(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle as MCircle
    from matplotlib.patches import Polygon as MPolygon

    from mission_planner.plots import draw_map

    sc = _load(tmp_path, BAND + "[[no_fly]]\nname = \"C\"\nlat = 36.70\nlon = -84.30\nradius_m = 800\n")
    fig, ax = plt.subplots()
    draw_map(ax, sc, {})
    polys = [p for p in ax.patches if isinstance(p, MPolygon)]
    circles = [p for p in ax.patches if isinstance(p, MCircle) and p.get_hatch() == "//"]
    plt.close(fig)
    assert len(polys) == 1 and np.allclose(polys[0].get_xy()[:4], sc.zones[0].ring / 1e3)
    assert len(circles) == 1 and circles[0].get_radius() == pytest.approx(0.8)
    kml = _kml(tmp_path / "r2.kml", R2)
    out = tmp_path / "f.plan"
    assert CliRunner().invoke(main, ["plan", str(JACKSBORO), "--no-fly", str(kml), "--fence", "--seed", "2",
                                     "-o", str(out)]).exit_code == 0
    for cmd in (["show", str(JACKSBORO), str(out), "-o", str(tmp_path / "s.png")],
                ["profile", str(JACKSBORO), str(out), "-o", str(tmp_path / "p.png")]):
        r = CliRunner().invoke(main, cmd)
        assert r.exit_code == 0 and (tmp_path / cmd[-1].split("/")[-1]).stat().st_size > 10_000, r.output
