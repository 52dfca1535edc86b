"""Upload / download / verify against a real vehicle side (MAVSDK MissionRawServer) on 127.0.0.1.

The fault matrix runs through `FaultyRelay`. For the lossy cases the vehicle's MAVSDK protocol
timeout is set to 0.3 s (Mavsdk::set_timeout_s; default 0.5 s) so that its own re-requests keep the
suite short; everything else about the vehicle is MAVSDK's.
"""

from __future__ import annotations

import _thread
import hashlib
import struct
import threading
import time

import pytest
from mavlink_relay import Faults, FaultyRelay, MavsdkVehicle, frame

from mission_planner.errors import LinkError, MavlinkError, VehicleRefused
from mission_planner.mavlink import TransferCancelled, clear, download, upload
from mission_planner.mavlink.wire import encode_item
from mission_planner.mission import Mission, MissionItem

pytestmark = pytest.mark.timeout(90)


def waypoints(n: int, alt0: float = 100.0) -> list[MissionItem]:
    """n NAV_WAYPOINTs (relative altitude frame), distinct in position and altitude."""
    return [MissionItem(16, 6, (0.0, 0.0, 0.0, None), 47.397742 + i * 1e-4, 8.545594 + i * 2e-5, alt0 + i)
            for i in range(n)]


def wire(items: list[MissionItem]) -> list:
    """Items as they travel (float32 params, degE7), to compare without float noise."""
    return [tuple("nan" if v != v else v for v in encode_item(i).fields().values()) for i in items]


@pytest.fixture(scope="module")
def vehicle():
    v = MavsdkVehicle()
    time.sleep(1.2)  # it ignores a MISSION_COUNT in its first second (retransmission covers that too)
    yield v
    v.close()


@pytest.fixture(scope="module")
def lossy_vehicle():
    v = MavsdkVehicle(timeout_s=0.3)
    yield v
    v.close()


def test_upload_verify_download_round_trip_with_fence_and_rally(vehicle):
    mission = Mission(items=waypoints(12),
                      fence=[MissionItem(5001, 5, (4.0, 0, 0, 0), 47.39 + d, 8.54, 0.0) for d in (0, 1e-3, 2e-3, 3e-3)],
                      rally=[MissionItem(5100, 6, (0, 0, 0, 0), 47.398, 8.546, 60.0)])
    result = upload(mission, vehicle.url)
    assert result.verified and result.counts == {"mission": 12, "geofence": 4, "rally": 1}
    assert "MAV_MISSION_ACCEPTED" in result.summary()
    back = download(vehicle.url).mission
    assert wire(back.items) == wire(mission.items)
    assert wire(back.fence) == wire(mission.fence) and wire(back.rally) == wire(mission.rally)
    assert vehicle.incoming and vehicle.incoming[-1][0] == "SUCCESS"


def test_fresh_vehicle_ignores_first_count_and_retransmission_covers_it():
    v = MavsdkVehicle()
    try:
        result = upload(Mission(items=waypoints(5)), v.url)  # COUNT within its first second
        assert result.verified and time.monotonic() - v.started < 10
    finally:
        v.close()


def test_clear(vehicle):
    upload(Mission(items=waypoints(3)), vehicle.url)
    cleared_before = vehicle.cleared
    assert clear(vehicle.url) == ["mission"]
    # MAVSDK reports the clear to its subscriber on its own thread, possibly just after the ACK.
    deadline = time.monotonic() + 3.0
    while vehicle.cleared == cleared_before and time.monotonic() < deadline:
        time.sleep(0.02)
    assert vehicle.cleared == cleared_before + 1


def test_no_heartbeat_names_the_url():
    from mavlink_relay import free_udp_port

    url = f"udpout:127.0.0.1:{free_udp_port()}"
    with pytest.raises(MavlinkError, match=f"{url}: no autopilot HEARTBEAT within 1 s") as info:
        upload(Mission(items=waypoints(2)), url, heartbeat_timeout_s=1.0)
    assert info.value.exit_code == 3 and isinstance(info.value, LinkError)


def test_target_system_choice(vehicle):
    with pytest.raises(MavlinkError, match="no HEARTBEAT from system 7.*autopilots seen: 1/1"):
        upload(Mission(items=waypoints(2)), vehicle.url, target_system=7, heartbeat_timeout_s=1.5)
    assert upload(Mission(items=waypoints(2)), vehicle.url, target_system=1).target == (1, 1)


def test_mavsdk_path_gives_the_same_result(vehicle):
    mission = Mission(items=waypoints(20))
    via_mavsdk = upload(mission, vehicle.url, via="mavsdk")
    assert via_mavsdk.verified and via_mavsdk.counts == {"mission": 20}
    mine = download(vehicle.url).mission.items
    theirs = download(vehicle.url, via="mavsdk").mission.items
    assert wire(mine) == wire(theirs) == wire(mission.items)
    via_pymavlink = upload(mission, vehicle.url)
    assert via_pymavlink.counts == via_mavsdk.counts and via_pymavlink.autopilot == via_mavsdk.autopilot


def _signature_ok(datagram: bytes, key: bytes) -> bool:
    """MAVLink 2 signature check: sha256(key + frame up to the signature's timestamp)[:6]."""
    if datagram[0] != 0xFD or not datagram[2] & 0x01:
        return False
    length = datagram[1]
    signed_part = datagram[:10 + length + 2 + 7]
    return hashlib.sha256(key + signed_part).digest()[:6] == datagram[10 + length + 2 + 7:10 + length + 2 + 13]


def test_signing_signs_every_message(vehicle):
    key = bytes(range(32))
    with FaultyRelay(vehicle.port) as relay:
        result = upload(Mission(items=waypoints(8)), relay.url, signing_key=key.hex(), allow_unsigned=True)
        assert result.verified
    assert len(relay.to_vehicle) > 8
    assert all(_signature_ok(d, key) for d in relay.to_vehicle)
    assert not _signature_ok(relay.to_vehicle[0], bytes(32))


def test_signing_without_unsigned_replies_fails_clearly(vehicle):
    with pytest.raises(MavlinkError, match="signing key"):
        upload(Mission(items=waypoints(2)), vehicle.url, signing_key=bytes(32), heartbeat_timeout_s=1.5)


def test_lossy_link_100_items_completes_and_verifies_within_a_minute(lossy_vehicle):
    mission = Mission(items=waypoints(100))
    start = time.monotonic()
    with FaultyRelay(lossy_vehicle.port, Faults(drop=0.2, duplicate=0.05, seed=0)) as relay:
        result = upload(mission, relay.url, item_timeout_s=0.2, timeout_s=60)
    assert result.verified and result.counts == {"mission": 100}
    assert time.monotonic() - start < 60
    assert relay.counters.dropped > 50 and relay.counters.duplicated > 5
    received = lossy_vehicle.incoming[-1]
    assert received[0] == "SUCCESS" and [round(i.z, 3) for i in received[1]] == [100.0 + i for i in range(100)]


def test_reorder_and_delay(lossy_vehicle):
    faults = Faults(reorder=0.15, delay_s=0.01, jitter_s=0.02, duplicate=0.05, seed=3)
    with FaultyRelay(lossy_vehicle.port, faults) as relay:
        result = upload(Mission(items=waypoints(25, alt0=200.0)), relay.url, item_timeout_s=0.2, timeout_s=60)
    assert result.verified and relay.counters.reordered > 3


def test_cut_link_fails_and_says_how_far(lossy_vehicle):
    with FaultyRelay(lossy_vehicle.port, Faults(cut_after=60)) as relay:
        with pytest.raises(MavlinkError) as info:
            upload(Mission(items=waypoints(100)), relay.url, item_timeout_s=0.2, timeout_s=5)
    message = str(info.value)
    sent = int(message.split("sent ")[1].split(" of 100")[0])
    assert 0 < sent < 100, message
    assert info.value.exit_code == 3 and isinstance(info.value, LinkError) and relay.counters.cut > 0


def test_tampered_item_is_never_reported_as_success(lossy_vehicle):
    """The relay rewrites item 7's altitude on the way (a valid frame): verify must catch it."""
    from pymavlink.dialects.v20 import common as mavlink2

    def tamper(direction: int, data: bytes) -> bytes:
        if direction != 0 or data[0] != 0xFD or data[7:10] != b"\x49\x00\x00":
            return data
        mav = mavlink2.MAVLink(None, srcSystem=data[5], srcComponent=data[6])
        msg = mav.parse_char(bytearray(data))
        if msg is None or msg.seq != 7:
            return data
        msg.z += 50.0
        mav.seq = data[4]
        return bytes(msg.pack(mav))

    with FaultyRelay(lossy_vehicle.port, Faults(tamper=tamper)) as relay:
        with pytest.raises(VehicleRefused, match="verify failed.*item 7: z is 157.0, sent 107.0") as info:
            upload(Mission(items=waypoints(10)), relay.url)
    assert relay.counters.forwarded > 10
    assert (info.value.exit_code, info.value.reason) == (1, "verify_mismatch")


def test_ctrl_c_cancels_with_mission_ack(lossy_vehicle):
    import signal

    timer = threading.Timer(1.5, _thread.interrupt_main)
    # Ctrl-C as a terminal delivers it: a suite started in the background inherits SIGINT ignored, and
    # interrupt_main then does nothing
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    with FaultyRelay(lossy_vehicle.port, Faults(delay_s=0.05)) as relay:
        timer.start()
        try:
            with pytest.raises(TransferCancelled, match=r"cancelled \(Ctrl-C\) after sending \d+ of 200 items") as info:
                upload(Mission(items=waypoints(200)), relay.url, timeout_s=30)
        finally:
            timer.cancel()
            signal.signal(signal.SIGINT, previous)
        time.sleep(0.2)
    assert info.value.exit_code == 130
    acks = [d for d in relay.to_vehicle if d[0] == 0xFD and d[7:10] == b"\x2f\x00\x00"]
    payloads = [d[10:10 + d[1]].ljust(4, b"\0") for d in acks]
    assert any(struct.unpack_from("<BBBB", p)[2] == 15 for p in payloads)  # MAV_MISSION_OPERATION_CANCELLED


def _is_mission_ack(direction: int, data: bytes) -> bool:
    """A MISSION_ACK (id 47) from the vehicle."""
    return direction == 1 and frame(data)[0] == 47


def test_lost_final_ack_is_not_a_false_failure():
    # Every MISSION_ACK the vehicle sends is dropped: the upload cannot see its end. The vehicle holds
    # the mission; a download and compare proves it, and the result says so instead of failing.
    # A fresh vehicle: one that already held these items (or was left mid-transfer by the Ctrl-C test)
    # would let the compare pass without this upload having stored anything.
    v = MavsdkVehicle()
    try:
        mission = Mission(items=waypoints(10, alt0=300.0))
        with FaultyRelay(v.port, Faults(drop_if=_is_mission_ack)) as relay:
            result = upload(mission, relay.url, item_timeout_s=0.2, timeout_s=60)
        assert result.verified and relay.counters.dropped >= 1
        assert any("final MISSION_ACK never came" in n for n in result.notes)
        assert v.incoming and v.incoming[-1][0] == "SUCCESS"
        assert [round(i.z, 3) for i in v.incoming[-1][1]] == [300.0 + i for i in range(10)]
    finally:
        v.close()


def test_upload_computes_calculated_above_terrain_altitudes_from_a_dem(vehicle, tmp_path):
    """QGC's TerrainTest plan holds a 'calculated above terrain' item (AltitudeMode 3, Altitude 150) whose
    altitude QGC never computed (param7 null). upload --dem computes it as QGC does (terrain + Altitude,
    frame 0) and the vehicle holds that; a DEM that does not cover the item is an error naming it, exit 2,
    before anything is sent."""
    import numpy as np
    import rasterio
    from click.testing import CliRunner
    from rasterio.transform import from_origin

    from mission_planner.cli import main
    from tests.conftest import require_shared

    plan = require_shared("fixtures/plans/qgc__TerrainTest-ArduPlane.plan")
    dem = tmp_path / "issaquah.tif"
    z = np.full((60, 60), 600.0, np.float32) + np.arange(60, dtype=np.float32)[None, :]  # rising eastward
    with rasterio.open(dem, "w", driver="GTiff", width=60, height=60, count=1, dtype="float32", crs="EPSG:4326",
                       transform=from_origin(-122.16, 47.68, 0.0025, 0.0025)) as ds:
        ds.write(z, 1)
    from mission_planner.cli.mavlink import fill_from_dem
    from mission_planner.export import read_mission

    mission = read_mission(plan)
    notes = fill_from_dem(mission, str(dem))  # what upload --dem does before connecting
    assert notes == [n for n in notes if "mission item 3: 'calculated above terrain' 150 m" in n] and notes
    mission.items = [it for it in mission.items if it.frame != 10]  # MAVSDK serves no terrain for item 4
    assert upload(mission, vehicle.url, home_tolerance_m=None).verified  # MAVSDK sends no HOME_POSITION
    item = download(vehicle.url).mission.items[3]
    col = (item.y + 122.16) / 0.0025 - 0.5  # the DEM's bilinear height under the item
    assert item.frame in (0, 5) and item.z == pytest.approx(600.0 + col + 150.0, abs=0.05)
    far = tmp_path / "elsewhere.tif"
    with rasterio.open(far, "w", driver="GTiff", width=60, height=60, count=1, dtype="float32", crs="EPSG:4326",
                       transform=from_origin(8.0, 47.0, 0.0025, 0.0025)) as ds:
        ds.write(z, 1)
    r = CliRunner().invoke(main, ["upload", str(plan), "--connect", vehicle.url, "--dem", str(far)])
    assert r.exit_code == 2 and "mission item 3" in r.output and "outside the DEM" in r.output, r.output


def test_fault_matrix_slice_targeted_drops_never_mislead():
    """The benchmark's own machinery (benchmarks/fault_matrix.py), one relay seed: the vehicle's requests for
    one item withheld for 3 s (MAVSDK's server gives up on it; the client must start again) — upload +
    verify said done exactly when the vehicle holds the mission, every time. (The lost final ACK: below, and
    on ArduPlane SITL in test_mavlink_sitl.py.)"""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    done = subprocess.run([sys.executable, str(root / "benchmarks" / "fault_matrix.py"), "--seeds", "1", "--items", "8",
                           "--faults", "nth_request", "--ops", "verify"], capture_output=True, text=True,
                          timeout=170)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    rows = [line.split() for line in done.stdout.splitlines() if line.startswith("nth_request")]
    assert len(rows) == 1, done.stdout[-2000:]
    for fault, op, client, ok, false_ok, false_fail, fail, _median in rows:
        assert (op, client, ok, false_ok, false_fail, fail) == ("verify", "ours", "1", "0", "0", "0"), (fault, rows)


def test_clear_with_every_ack_lost_is_settled_by_the_vehicles_list():
    """MISSION_CLEAR_ALL whose every MISSION_ACK is lost: not "no MISSION_ACK" (a false failure, as PX4 SITL
    showed in the fault matrix) — the vehicle's list is downloaded and found empty, and the result says so."""
    v = MavsdkVehicle()
    try:
        time.sleep(1.2)
        upload(Mission(items=waypoints(5, alt0=400.0)), v.url, refusal_wait_s=0.0)
        with FaultyRelay(v.port, Faults(drop_if=_is_mission_ack)) as relay:
            cleared = clear(relay.url, timeout_s=6)
        assert v.cleared >= 1 and relay.counters.dropped >= 1
        assert cleared[0].startswith("mission (no MISSION_ACK came") and "holds none" in cleared[0], cleared
    finally:
        v.close()


def _first_of(msgid: int, seq: int, times: list[float]):
    """A drop_if that drops the first datagram to the vehicle of message `msgid` for item `seq`, and records
    when each such datagram passed the relay."""
    def drop(direction: int, data: bytes) -> bool:
        kind, payload = frame(data)
        # MISSION_ITEM_INT's seq follows its 7 float/int32 fields; MISSION_REQUEST_INT's opens the payload
        at = 28 if kind == 73 else 0
        if direction != 0 or kind != msgid or int.from_bytes(payload[at:at + 2], "little") != seq:
            return False
        times.append(time.monotonic())
        return len(times) == 1
    return drop


def test_a_lost_item_or_request_is_sent_again_within_a_few_round_trips(vehicle):
    """MAVSDK's server (its default 0.5 s timer) spends a retry on every 0.5 s of silence and on every repeat:
    a lost uploaded item, or a lost download request, is sent again after the measured round trip (loopback:
    the 0.1 s floor), not after the fixed 1 s / 0.5 s it was — which cost two of its five retries each time."""
    mission = Mission(items=waypoints(12, alt0=300.0))
    item_times: list[float] = []
    with FaultyRelay(vehicle.port, Faults(drop_if=_first_of(73, 5, item_times))) as relay:
        upload(mission, relay.url, verify=False, refusal_wait_s=0.0)
    assert len(item_times) >= 2 and relay.counters.dropped == 1
    assert 0.05 <= item_times[1] - item_times[0] < 0.3, item_times
    request_times: list[float] = []
    with FaultyRelay(vehicle.port, Faults(drop_if=_first_of(51, 5, request_times))) as relay:
        back = download(relay.url, mission_types=(0,)).mission
    assert wire(back.items) == wire(mission.items)
    assert len(request_times) >= 2 and 0.05 <= request_times[1] - request_times[0] < 0.3, request_times
