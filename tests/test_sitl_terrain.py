"""The terrain server's TERRAIN_DATA against the DEM, fed real pymavlink TERRAIN_REQUEST messages (pure)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from mission_planner.scenario import load_scenario  # noqa: E402
from mission_planner.sitl.terrain_server import MASK_ALL, TerrainServer, block_posts, offset_e7  # noqa: E402

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(EXAMPLES / "jacksboro.toml")


class _Capture:
    """A pymavlink MAVLink whose output is parsed back into messages."""

    def __init__(self):
        self.out = []
        self.mav = mavlink2.MAVLink(self, srcSystem=255, srcComponent=190)
        self.parser = mavlink2.MAVLink(None)

    def write(self, buf):
        self.out.extend(self.parser.parse_buffer(bytes(buf)) or [])


def _request(lat, lon, spacing=100, mask=MASK_ALL):
    """A TERRAIN_REQUEST as the vehicle sends it, packed and parsed back by pymavlink."""
    vehicle = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    msg = mavlink2.MAVLink_terrain_request_message(int(round(lat * 1e7)), int(round(lon * 1e7)), spacing, mask)
    buf = msg.pack(vehicle)
    return mavlink2.MAVLink(None).parse_buffer(buf)[0]


def test_block_geometry_matches_ardupilot():
    # bit b is b // 8 blocks north and b % 8 blocks east; posts 4·i + j are i north, j east.
    lat, lon = block_posts(366000000, -843800000, 100, 0)
    assert lat[0] == pytest.approx(36.6) and lon[0] == pytest.approx(-84.38)
    lat9, lon9 = block_posts(366000000, -843800000, 100, 9)  # one block north, one east
    la, lo = offset_e7(366000000, -843800000, 400, 400)
    assert lat9[0] == pytest.approx(la * 1e-7, abs=1e-9) and lon9[0] == pytest.approx(lo * 1e-7, abs=1e-9)
    la, lo = offset_e7(366000000, -843800000, 400 + 300, 400 + 100)  # post (i=3, j=1)
    assert lat9[13] == pytest.approx(la * 1e-7, abs=1e-9) and lon9[13] == pytest.approx(lo * 1e-7, abs=1e-9)
    # 100 m north is 100 m on the ground
    assert (lat[4] - lat[0]) * 111_319.5 == pytest.approx(100.0, rel=1e-3)


def test_terrain_data_values_match_the_dem(scenario):
    server = TerrainServer(scenario.terrain)
    link = _Capture()
    req = _request(36.585, -84.40, spacing=100)
    assert req.get_type() == "TERRAIN_REQUEST"
    sent = server.handle(req, link.mav)
    assert sent == 56 and len(link.out) == 56
    for data in link.out:
        assert data.get_type() == "TERRAIN_DATA"
        assert (data.lat, data.lon, data.grid_spacing) == (req.lat, req.lon, req.grid_spacing)
        lat, lon = block_posts(req.lat, req.lon, req.grid_spacing, data.gridbit)
        dem = scenario.terrain.elevation_latlon(lat, lon)
        assert np.all(np.isfinite(dem))
        assert np.max(np.abs(np.array(data.data) - dem)) <= 0.5 + 1e-9
    assert sorted(d.gridbit for d in link.out) == list(range(56))
    assert server.status.posts_filled == 0


def test_only_requested_blocks_and_no_resend_within_the_window(scenario):
    server = TerrainServer(scenario.terrain, resend_s=3.0)
    req = _request(36.60, -84.35, spacing=30, mask=(1 << 3) | (1 << 50))
    first = server.answer(req, now=100.0)
    assert [b for b, _ in first] == [3, 50]
    assert server.answer(req, now=101.0) == []  # the vehicle asks again every 2 s while data is in flight
    assert [b for b, _ in server.answer(req, now=104.0)] == [3, 50]  # lost: sent again


def test_posts_outside_the_dem_take_its_edge(scenario):
    server = TerrainServer(scenario.terrain)
    west, south, east, north = scenario.terrain.dem.lonlat_bounds()
    req = _request(north - 0.002, -84.30, spacing=100, mask=1 << 55)  # the top row of blocks is off the DEM
    (bit, data), = server.answer(req, now=0.0)
    assert bit == 55
    assert server.status.posts_filled > 0
    assert all(-500 < h < 9000 for h in data)


def test_ready_needs_nothing_pending_and_terrain_at_every_checked_place(scenario):
    server = TerrainServer(scenario.terrain)
    link = _Capture()
    server.check(link.mav, [(36.61, -84.35)])
    assert link.out[0].get_type() == "TERRAIN_CHECK"
    key = (link.out[0].lat, link.out[0].lon)
    report = mavlink2.MAVLink_terrain_report_message(key[0], key[1], 0, 0.0, 0.0, 0, 20)
    server.handle(report, link.mav)
    assert not server.ready()  # spacing 0: no terrain there yet
    server.handle(mavlink2.MAVLink_terrain_report_message(key[0], key[1], 100, 600.0, 80.0, 0, 40), link.mav)
    assert server.ready()
    server.handle(mavlink2.MAVLink_terrain_report_message(1, 2, 100, 600.0, 80.0, 3, 40), link.mav)
    assert not server.ready()  # blocks pending again
    assert "1/1 mission places" in server.describe()
