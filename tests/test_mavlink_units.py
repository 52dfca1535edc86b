"""MAVLink pieces without a peer: connection strings, keys, item encoding, verify rules, PX4 events."""

from __future__ import annotations

import dataclasses
import math

import pytest
from conftest import require_shared

from mission_planner.errors import MavlinkError, MissionPlannerError
from mission_planner.mavlink import compare_items, load_signing_key, parse_url
from mission_planner.mavlink.wire import (
    decode_message,
    encode_item,
    px4_event_id,
    wire_to_item,
)
from mission_planner.mission import MissionItem


@pytest.mark.parametrize("url, scheme, host, port", [
    ("udpin:0.0.0.0:14550", "udpin", "0.0.0.0", 14550),
    ("udpout:127.0.0.1:14551", "udpout", "127.0.0.1", 14551),
    ("tcp:127.0.0.1:5760", "tcp", "127.0.0.1", 5760),
])
def test_network_urls(url, scheme, host, port):
    spec = parse_url(url)
    assert (spec.scheme, spec.host, spec.port) == (scheme, host, port)
    assert spec.pymavlink_device == url


def test_mavsdk_urls():
    assert parse_url("tcp:127.0.0.1:5760").mavsdk_url == "tcpout://127.0.0.1:5760"
    assert parse_url("udpin:0.0.0.0:14550").mavsdk_url == "udpin://0.0.0.0:14550"
    assert parse_url("/dev/ttyACM0", 115200).mavsdk_url == "serial:///dev/ttyACM0:115200"


def test_serial_url_and_baud():
    spec = parse_url("/dev/ttyACM0", 921600)
    assert (spec.scheme, spec.device, spec.baud) == ("serial", "/dev/ttyACM0", 921600)
    assert parse_url("/dev/ttyUSB0").baud == 57600


@pytest.mark.parametrize("bad", ["", "udpin:14550", "tcp:host:99999", "http://x", "udpout:host:port", "bogus"])
def test_bad_urls_are_user_errors_exit_2(bad):
    with pytest.raises(MissionPlannerError) as info:
        parse_url(bad)
    assert not isinstance(info.value, MavlinkError)
    assert info.value.exit_code == 2


def test_baud_on_network_link_is_rejected():
    with pytest.raises(MissionPlannerError, match="serial"):
        parse_url("tcp:127.0.0.1:5760", 57600)


def test_signing_key_hex_and_files(tmp_path):
    hexkey = "00112233445566778899aabbccddeeff" * 2
    assert load_signing_key(hexkey) == bytes.fromhex(hexkey)
    (tmp_path / "k.txt").write_text(hexkey.upper() + "\n")
    assert load_signing_key(str(tmp_path / "k.txt")) == bytes.fromhex(hexkey)
    (tmp_path / "k.bin").write_bytes(bytes(range(32)))
    assert load_signing_key(str(tmp_path / "k.bin")) == bytes(range(32))
    (tmp_path / "short").write_text("abcd")
    with pytest.raises(MissionPlannerError, match="64 hex"):
        load_signing_key(str(tmp_path / "short"))
    with pytest.raises(MissionPlannerError):
        load_signing_key("zz" * 32)


def test_encode_decode_round_trip():
    item = MissionItem(16, 6, (0.0, 25.0, 0.0, None), -35.3632610, 149.1652300, 100.0)
    wire = encode_item(item)
    assert (wire.x, wire.y) == (-353632610, 1491652300)
    assert math.isnan(wire.param4)
    back = wire_to_item(wire)
    assert back.params[3] is None and back.x == pytest.approx(item.x, abs=1e-9) and back.frame == 6


def _items():
    home = MissionItem(16, 5, (0, 0, 0, 0), -35.363261, 149.16523, 584.0)
    return [encode_item(i) for i in [
        home,
        MissionItem(22, 6, (15.0, 0, 0, 0), 0, 0, 50.0),
        MissionItem(16, 6, (0, 0, 0, 0), -35.3570197, 149.1642903, 100.0),
        MissionItem(16, 11, (0, 0, 0, 0), -35.3570197, 149.1708991, 80.0),
        MissionItem(20, 6, (0, 0, 0, 0), 0, 0, 0.0),
    ]]


def test_ardupilot_quirks_are_normalised_and_nothing_else():
    from dataclasses import replace

    sent = _items()
    back = [replace(sent[0], frame=0, z=584.09, y=sent[0].y - 1),  # home replaced by the vehicle's
            replace(sent[1], frame=3), replace(sent[2], frame=3), replace(sent[3], frame=10),
            replace(sent[4], frame=0)]
    assert compare_items(sent, back, ardupilot=True) == []
    # the same rewrites are differences for a vehicle that is not ArduPilot
    assert len(compare_items(sent, back, ardupilot=False)) >= 5
    # anything else is a difference, even on ArduPilot
    assert compare_items(sent, [*back[:2], replace(back[2], z=101.0), *back[3:]], ardupilot=True) == [
        "item 2: z is 101.0, sent 100.0"]
    assert any("frame" in p for p in compare_items(sent, [*back[:2], replace(back[2], frame=0), *back[3:]],
                                                   ardupilot=True))
    assert compare_items(sent, back[:-1], ardupilot=True)[0].startswith("vehicle holds 4 items, 5 were sent")
    # fence/rally item 0 is an item like any other; ArduPilot returns their autocontinue as 0
    assert compare_items(sent, back, ardupilot=True, mission_type=1)
    fence = sent[2:4]  # frames 6 and 11, as ArduPilot returns them: 3 and 10, autocontinue 0
    fence_back = [replace(f, autocontinue=0, frame={6: 3, 11: 10}[f.frame]) for f in fence]
    assert compare_items(fence, fence_back, ardupilot=True, mission_type=1) == []
    assert compare_items(fence, fence_back, ardupilot=False, mission_type=1)
    # PX4 keeps no autocontinue for a fence point either (mission_fence_point_s), but does for rally points
    px4_fence = [replace(f, frame=5) for f in fence]
    px4_back = [replace(f, autocontinue=0) for f in px4_fence]
    assert compare_items(px4_fence, px4_back, px4=True, mission_type=1) == []
    assert compare_items(px4_fence, px4_back, px4=True, mission_type=2)
    assert compare_items(px4_fence, px4_back, px4=True, mission_type=0)


def test_ardupilot_rally_altitude_is_kept_in_whole_metres_and_nothing_else_is_allowed():
    from dataclasses import replace

    from mission_planner.mavlink.wire import WireItem

    # as ArduPlane SITL returned them: RallyLocation::alt is an int16 of metres (truncated), frame 6 -> 3
    sent = [WireItem(6, 5100, 1, 0.0, 0.0, 0.0, 0.0, 473978000, 85456000, z) for z in (60.11, 61.99, -5.5)]
    back = [replace(r, frame=3, autocontinue=0, z=z) for r, z in zip(sent, (60.0, 61.0, -5.0), strict=True)]
    assert compare_items(sent, back, ardupilot=True, mission_type=2) == []
    # a whole metre off, the wrong rounding, or the same on a mission item is a difference
    assert compare_items(sent, [replace(back[0], z=61.0), *back[1:]], ardupilot=True, mission_type=2) == [
        "item 0: z is 61.0, sent 60.11"]
    assert compare_items(sent, [back[0], replace(back[1], z=62.0), back[2]], ardupilot=True, mission_type=2)
    assert compare_items(sent, back, ardupilot=True, mission_type=0)
    assert compare_items(sent, back, ardupilot=False, mission_type=2)


def test_px4_event_id_is_fnv1a_with_autopilot_component():
    # FNV-1a of "" is the offset basis; the autopilot component sits in the top byte.
    assert px4_event_id("") == (1 << 24) | (0x811C9DC5 & 0xFFFFFF)
    assert px4_event_id("navigator_mis_land_missing") >> 24 == 1


def _px4_events_metadata():
    """PX4's events metadata (all_events.json) of the installed PX4 SITL build, else skip."""
    import json

    from mission_planner.sitl.runner import find_binary

    binary = find_binary("px4")
    path = binary.resolve().parents[1] / "events" / "all_events.json" if binary is not None else None
    if path is None or not path.exists():
        pytest.skip("PX4 SITL build with its events metadata not installed: set PX4_SITL or put px4 on PATH")
    return json.loads(path.read_text())["components"]["1"]["event_groups"]["default"]["events"]


def test_px4_refusal_table_is_the_installed_px4s():
    """Every navigator refusal of a mission or fence PX4 declares is in the table, under its id and with its
    text, and nothing else (the table had names PX4 no longer has and lacked current ones)."""
    from mission_planner.mavlink.wire import PX4_MISSION_REFUSALS, PX4_REFUSAL_BY_ID, Px4Event

    events = _px4_events_metadata()
    theirs = {e["name"]: ((1 << 24) | int(eid), e["message"]) for eid, e in events.items()
              if e["name"].startswith(("navigator_mis_", "feasibility_mis_", "navigator_geofence_invalid"))}
    assert set(PX4_MISSION_REFUSALS) == set(theirs)
    for name, (event_id, text) in theirs.items():
        assert px4_event_id(name) == event_id and PX4_MISSION_REFUSALS[name] == text, name
    for name in ("navigator_mis_glide_slope_too_steep", "navigator_mis_invalid_land", "navigator_mis_land_before_rtl",
                 "navigator_mis_takeoff_or_land_missing"):
        event = Px4Event(px4_event_id(name), 7, 3)
        assert event.event_id in PX4_REFUSAL_BY_ID and name in event.describe()


def test_px4_command_and_frame_tables_are_the_installed_px4s_parser():
    """The commands PX4 takes with and without a position are the case lists of the installed PX4's
    MavlinkMissionManager::parse_mavlink_mission_item, and the pre-check refuses exactly the others."""
    import re

    from mission_planner.mavlink.mav2 import MAV
    from mission_planner.mavlink.wire import (
        PX4_GLOBAL_COMMANDS,
        PX4_MISSION_FRAME_COMMANDS,
        WireItem,
        px4_refusal,
    )
    from mission_planner.sitl.runner import find_binary

    binary = find_binary("px4")
    source = binary.resolve().parents[3] / "src/modules/mavlink/mavlink_mission.cpp" if binary is not None else None
    if source is None or not source.exists():
        pytest.skip("PX4 SITL built from a source tree not installed: set PX4_SITL or put px4 on PATH")
    text = source.read_text()
    start = text.index("MavlinkMissionManager::parse_mavlink_mission_item(")
    mission_frame = text.index("} else if (mavlink_mission_item->frame == MAV_FRAME_MISSION)", start)
    end = text.index("mission_item->frame = MAV_FRAME_MISSION;", mission_frame)
    ids = {name: value for name, value in MAV.__dict__.items() if name.startswith("MAV_CMD_")}
    assert {ids[c] for c in re.findall(r"case (MAV_CMD_\w+):", text[start:mission_frame])} == PX4_GLOBAL_COMMANDS
    assert {ids[c] for c in re.findall(r"case (MAV_CMD_\w+):", text[mission_frame:end])} == PX4_MISSION_FRAME_COMMANDS

    def item(command, frame):
        return WireItem(frame, command, 1, 0.0, 0.0, 0.0, 0.0, 473977000, 85456000, 100.0)
    assert px4_refusal(item(16, 6)) is None and px4_refusal(item(178, 2)) is None
    assert "MAV_MISSION_UNSUPPORTED" in px4_refusal(item(18, 6))  # LOITER_TURNS, as QGC writes it for ArduPlane
    assert "MAV_MISSION_UNSUPPORTED" in px4_refusal(item(178, 6))  # a DO command given a position
    assert "terrain" in px4_refusal(item(16, 10))


def test_real_arduplane_download_verifies_against_its_upload():
    """ArduPlane 4.8 SITL's own upload and download, read from its tlog: they agree under the rules."""
    from mission_planner.mavlink.mav2 import mavutil

    tlog = require_shared("sitl/arduplane-cmac-box/flight.tlog")
    log = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    sent, back = {}, {}
    while True:
        msg = log.recv_match(type="MISSION_ITEM_INT")
        if msg is None:
            break
        (sent if msg.get_srcSystem() == 255 else back).setdefault(msg.seq, decode_message(msg))
    sent_list = [sent[i] for i in sorted(sent)]
    back_list = [back[i] for i in sorted(back)]
    assert len(sent_list) == len(back_list) == 6
    assert compare_items(sent_list, back_list, ardupilot=True) == []
    assert compare_items(sent_list, back_list, ardupilot=False)  # the quirks are real


def test_ardupilot_storage_of_altitudes_and_unstored_params() -> None:
    """ArduPilot keeps altitudes in whole centimetres and sends back alt * 0.01f (seen on ArduPlane
    SITL: 569.65 came back as 569.6499633789062); a NaN yaw it does not store comes back 0."""
    from mission_planner.mavlink.wire import compare_items, encode_item
    from mission_planner.mission import MissionItem as Item

    home = encode_item(Item(16, 0, (0, 0, 0, 0), 36.6, -84.38, 471.0))
    sent = [home, encode_item(Item(16, 0, (0.0, 33.0, 0.0, float("nan")), 36.61, -84.37, 569.65))]
    back = [home, dataclasses.replace(sent[1], z=569.6499633789062, param4=0.0)]
    assert compare_items(sent, back, ardupilot=True) == []
    assert compare_items(sent, back, ardupilot=False) != []  # a generic vehicle must return it exactly
    off = [home, dataclasses.replace(sent[1], z=569.63)]
    assert compare_items(sent, off, ardupilot=True) == ["item 1: z is 569.63, sent " + repr(sent[1].z)]


def test_every_readable_fixture_plan_encodes_for_the_wire():
    """A survey ComplexItem holds a SET_CAMERA_MODE whose position QGC writes as null: it used to crash
    the upload before sending (`cannot convert float NaN to integer`); it is sent as x = y = 0."""
    import glob

    from mission_planner.errors import MissionFileError
    from mission_planner.export import read_mission
    from mission_planner.mavlink.results import wire_items
    from mission_planner.mission import MISSION_TYPE_MISSION

    encoded = 0
    for path in sorted(glob.glob(str(require_shared("fixtures/plans") / "*.plan"))):
        try:
            mission = read_mission(path)
        except MissionFileError:
            continue  # refused when read, naming the file: never sent
        for ardupilot in (True, False):
            items = wire_items(mission, MISSION_TYPE_MISSION, ardupilot)
            assert all(isinstance(w.x, int) and isinstance(w.y, int) for w in items)
        encoded += 1
    assert encoded >= 7
    survey = read_mission(require_shared("fixtures/plans/mavsdk__qgroundcontrol_sample_with_survey.plan"))
    cam = [w for w in wire_items(survey, MISSION_TYPE_MISSION, False) if w.command == 530]
    assert cam and (cam[0].x, cam[0].y) == (0, 0)


def test_arduplane_keeps_a_waypoint_acceptance_radius_in_whole_metres():
    """`AP_Mission::mavlink_int_to_mission_cmd` (ArduPlane): param2 and param3 as one byte each, no delay.
    49.4 m comes back 49 (a false verify failure on ArduPlane SITL); 48 or a changed pass-by is a difference."""
    from dataclasses import replace

    home = encode_item(MissionItem(16, 5, (0, 0, 0, 0), -35.363261, 149.16523, 584.0))
    wp = encode_item(MissionItem(16, 6, (2.0, 49.4, 300.0, 0), -35.3570197, 149.1642903, 100.0))
    back = replace(wp, frame=3, param1=0.0, param2=49.0, param3=255.0)
    assert compare_items([home, wp], [home, back], ardupilot=True) == []
    assert compare_items([home, wp], [home, replace(back, param2=48.0)], ardupilot=True)
    assert compare_items([home, wp], [home, replace(back, param3=254.0)], ardupilot=True)
    assert compare_items([home, wp], [home, back], px4=True)  # PX4 keeps floats: not its rewrite
