"""GeoJSON and KML: 3-D route in AMSL, items as points, threats as circles with their radius."""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from test_export_builder import ROUTE, stand_in
from test_export_plan import small_mission

from mission_planner.errors import MissionFileError
from mission_planner.export import build_mission, mission_text, write_mission
from mission_planner.mission import FRAME_GLOBAL_TERRAIN_ALT, NAV_WAYPOINT, MissionItem

KML = "{http://www.opengis.net/kml/2.2}"
THREATS = np.array([[47.04, 8.54, 600.0, 500.0], [47.06, 8.57, 650.0, 1200.0]])


def _features(text: str, kind: str) -> list[dict]:
    return [f for f in json.loads(text)["features"] if f["properties"]["kind"] == kind]


def test_geojson_route_is_amsl_for_every_frame() -> None:
    for frame in ("amsl", "relative", "terrain"):
        mission, _ = build_mission(stand_in(), ROUTE, altitude_frame=frame, ending="land")
        (route,) = _features(mission_text(mission, "geojson"), "route")
        coords = np.array(route["geometry"]["coordinates"])
        assert route["geometry"]["type"] == "LineString" and coords.shape == (len(mission.items) - 1, 3)
        # lon, lat order; the takeoff (where its climb ends, at S's altitude), then the route's
        # waypoints with their planned AMSL altitude (the landing's glide replaces T)
        takeoff = mission.items[0]
        np.testing.assert_allclose(coords[0], [takeoff.y, takeoff.x, ROUTE[0, 2]], atol=1e-3)
        np.testing.assert_allclose(coords[1:3], ROUTE[1:3][:, [1, 0, 2]], atol=1e-3)


def test_geojson_threats_are_circles_of_their_radius() -> None:
    mission, _ = build_mission(stand_in(), ROUTE)
    threats = _features(mission_text(mission, "geojson", threats_lla=THREATS), "threat")
    assert [t["properties"]["radius_m"] for t in threats] == [500.0, 1200.0]
    for threat, (lat, lon, alt, radius) in zip(threats, THREATS, strict=True):
        ring = np.array(threat["geometry"]["coordinates"][0])
        assert threat["geometry"]["type"] == "Polygon" and (ring[0] == ring[-1]).all()
        north = np.radians(ring[:, 1] - lat) * 6371008.8
        east = np.radians(ring[:, 0] - lon) * 6371008.8 * math.cos(math.radians(lat))
        np.testing.assert_allclose(np.hypot(east, north), radius, rtol=1e-3)
        assert (ring[:, 2] == alt).all()
        # counter-clockwise exterior ring (RFC 7946 right-hand rule): positive shoelace area
        assert np.sum(east[:-1] * north[1:] - east[1:] * north[:-1]) > 0


def test_geojson_items_and_home() -> None:
    text = mission_text(small_mission(), "geojson")
    (home,) = _features(text, "home")
    assert home["geometry"]["coordinates"] == [8.5456075, 47.3977507, 488.5]
    items = _features(text, "item")
    assert [i["properties"]["seq"] for i in items] == [0, 1, 3, 4]  # DO_ and RTL have no position
    assert items[0]["properties"]["altitude_amsl_m"] == 538.5 and items[0]["properties"]["name"] == "TAKEOFF"


def test_kml_route_is_absolute_3d() -> None:
    mission, _ = build_mission(stand_in(), ROUTE, altitude_frame="relative")
    root = ET.fromstring(mission_text(mission, "kml", threats_lla=THREATS))
    lines = root.findall(f".//{KML}LineString")
    assert len(lines) == 1 and lines[0].find(f"{KML}altitudeMode").text == "absolute"
    coords = [tuple(map(float, c.split(","))) for c in lines[0].find(f"{KML}coordinates").text.split()]
    takeoff = mission.items[0]
    np.testing.assert_allclose(np.array(coords[0]), [takeoff.y, takeoff.x, ROUTE[0, 2]], atol=1e-3)
    np.testing.assert_allclose(np.array(coords[1:4]), ROUTE[1:][:, [1, 0, 2]], atol=1e-3)
    names = [p.find(f"{KML}name").text for p in root.iter(f"{KML}Placemark")]
    assert "threat 1 (r 1200 m)" in names and "home" in names


def test_unknown_amsl_is_refused_naming_the_item() -> None:
    mission = small_mission()
    mission.items.insert(2, MissionItem(NAV_WAYPOINT, FRAME_GLOBAL_TERRAIN_ALT, (0, 0, 0, None), 47.39, 8.54, 80.0))
    for fmt in ("geojson", "kml"):
        with pytest.raises(MissionFileError, match=r"mission item 2 \(command 16, frame 10\): its AMSL altitude"):
            mission_text(mission, fmt)


def test_bad_threats_are_refused(tmp_path: Path) -> None:
    with pytest.raises(MissionFileError, match="threats must be"):
        write_mission(small_mission(), tmp_path / "m.geojson", threats_lla=[[47.0, 8.0, 100.0]])
    assert not (tmp_path / "m.geojson").exists()
