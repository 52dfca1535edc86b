"""Upload / verify / download against ArduPlane and PX4 SITL, where a SITL binary is installed.

ArduPilot: `arduplane` from $ARDUPILOT_SITL or PATH (optional $ARDUPILOT_DEFAULTS, a .parm file).
PX4: $PX4_SITL, a command that starts PX4 SITL (its GCS link sends to UDP 14550).
Each SITL runs inside a private network namespace (`unshare -n`, loopback up) together with the
client, so nothing listens on or leaves the machine's real interfaces.
"""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(300)]
REPO = Path(__file__).resolve().parents[1]


def _netns_ok() -> str | None:
    if not shutil.which("unshare") or not shutil.which("ip"):
        return "unshare/ip not installed"
    probe = subprocess.run(["unshare", "-n", "sh", "-c", "ip link set lo up"], capture_output=True)
    return None if probe.returncode == 0 else f"cannot create a network namespace: {probe.stderr.decode().strip()}"


def _arduplane() -> str | None:
    return os.environ.get("ARDUPILOT_SITL") or shutil.which("arduplane")


def _arduplane_start() -> str:
    """The shell command that starts ArduPlane SITL at CMAC (skips where no namespace can be made)."""
    reason = _netns_ok()
    if reason:
        pytest.skip(reason)
    binary = shlex.quote(str(_arduplane()))
    defaults = os.environ.get("ARDUPILOT_DEFAULTS")
    extra = f" --defaults {shlex.quote(defaults)}" if defaults else ""
    return f"{binary} --model plane --speedup 10 --home -35.363261,149.165230,584,353 -I0{extra}"


def _run_in_netns(start_sitl: str, client: str, tmp_path: Path, timeout_s: float = 240) -> str:
    """Start SITL and then the client script inside one fresh network namespace; returns client output."""
    script = tmp_path / "client.py"
    script.write_text(textwrap.dedent(client))
    shell = (f"ip link set lo up && cd {shlex.quote(str(tmp_path))} && ({start_sitl}) > sitl.log 2>&1 & "
             f"SITL=$!; {shlex.quote(sys.executable)} {shlex.quote(str(script))}; RC=$?; kill $SITL; wait $SITL; "
             "exit $RC")
    env = dict(os.environ, PYTHONPATH=str(REPO))
    done = subprocess.run(["unshare", "-n", "sh", "-c", shell], capture_output=True, text=True, timeout=timeout_s,
                          env=env)
    log = (tmp_path / "sitl.log").read_text(errors="replace")[-2000:] if (tmp_path / "sitl.log").exists() else ""
    assert done.returncode == 0, f"client failed:\n{done.stdout}\n{done.stderr}\nSITL log tail:\n{log}"
    return done.stdout


ARDUPILOT_CLIENT = """
    from mission_planner.mavlink import download, upload
    from mission_planner.mavlink.vehicle import open_vehicle
    from mission_planner.mavlink.wire import encode_item
    from mission_planner.mission import Mission, MissionItem

    home = (-35.363261, 149.165230, 584.0)
    items = [MissionItem(22, 6, (15.0, 0, 0, 0), 0, 0, 50.0)]
    items += [MissionItem(16, 6, (0, 0, 0, 0), -35.357 + 1e-3 * i, 149.1643, 100.0 + i) for i in range(40)]
    items += [MissionItem(20, 6, (0, 0, 0, 0), 0, 0, 0.0)]
    fence = [MissionItem(5001, 5, (4.0, 0, 0, 0), lat, lon, 0.0)
             for lat, lon in ((-35.35, 149.15), (-35.35, 149.18), (-35.38, 149.18), (-35.38, 149.15))]
    mission = Mission(items=items, home=home, firmware="ardupilot", fence=fence)
    url = "tcp:127.0.0.1:5760"
    # ArduPilot answers NO_SPACE until it has booted: wait for a 3-D GPS fix first.
    import time
    link = open_vehicle(url, heartbeat_timeout_s=90)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        gps = link.conn.recv_match(type="GPS_RAW_INT", blocking=True, timeout=1)
        if gps is not None and gps.fix_type >= 3:
            break
    link.close()
    result = upload(mission, url, heartbeat_timeout_s=90, timeout_s=120)
    assert result.autopilot == "ardupilot" and result.verified, result
    print(result.summary())
    back = download(url, heartbeat_timeout_s=30).mission
    assert back.home is not None and len(back.items) == len(items) and len(back.fence) == 4
    for a, b in zip(back.items, items):
        assert a.command == b.command and encode_item(a).z == encode_item(b).z
    # signing: give the vehicle a key on the unsigned first port, then upload signed on 5762
    key = bytes(range(1, 33))
    link = open_vehicle(url, heartbeat_timeout_s=30)
    link.conn.mav.setup_signing_send(link.target_system, link.target_component, list(key), 0)
    time.sleep(1.0)  # let it arrive before the TCP link closes
    link.close()
    signed = upload(mission, "tcp:127.0.0.1:5762", signing_key=key, heartbeat_timeout_s=30)
    assert signed.verified
    print(signed.summary())
    # A planned mission's geofence (plan --fence --fence-from-threats) back vertex for vertex.
    import os
    from mission_planner.export import read_mission
    if os.path.exists("fenced.plan"):
        fenced = read_mission("fenced.plan")
        # planned over Jacksboro, uploaded to a SITL at CMAC: the home check would rightly refuse it
        res = upload(fenced, "tcp:127.0.0.1:5762", signing_key=key, heartbeat_timeout_s=30, timeout_s=120,
                     home_tolerance_m=None)
        assert res.verified and res.counts["geofence"] == len(fenced.fence), res
        back = download("tcp:127.0.0.1:5762", signing_key=key, heartbeat_timeout_s=30).mission
        sent = [(m.command, round(m.x, 7), round(m.y, 7), m.params[0]) for m in fenced.fence]
        got = [(b.command, round(b.x, 7), round(b.y, 7), b.params[0]) for b in back.fence]
        assert got == sent, (got, sent)
        print("FENCE", len(got), "items back vertex for vertex")
    # Every QGroundControl/MAVSDK-made plan of the fixtures: verified on the vehicle, or refused before
    # anything is sent, or refused when read.
    import glob
    from mission_planner.errors import MissionFileError
    verified, refused, unreadable = [], [], []
    for path in sorted(glob.glob(os.path.join("FIXTURE_PLANS", "*.plan"))):
        name = os.path.basename(path)
        try:
            plan = read_mission(path)
        except MissionFileError:
            unreadable.append(name)
            continue
        try:
            res = upload(plan, "tcp:127.0.0.1:5762", signing_key=key, heartbeat_timeout_s=30, home_tolerance_m=None,
                         allow_missing_terrain=True)
            assert res.verified, (name, res)
            verified.append(name)
        except MissionFileError as exc:
            assert exc.exit_code == 2 and "nothing was sent" in str(exc), (name, str(exc))
            refused.append(name)
    print("FIXTURES verified", sorted(verified), "refused", sorted(refused), "unreadable", len(unreadable))
    print("ARDUPILOT-SITL-OK")
"""


@pytest.mark.skipif(_arduplane() is None, reason="ArduPilot SITL not installed: set ARDUPILOT_SITL or put "
                                                  "arduplane on PATH")
def test_arduplane_sitl_upload_verify_download_signing(tmp_path):
    """Upload, verify, download and signing on ArduPlane SITL; then, in the same session, the geofence
    of a planned mission (plan --no-fly KML --fence --fence-from-threats: an exclusion polygon and three
    circles) uploaded with the fence protocol and downloaded back vertex for vertex."""
    from click.testing import CliRunner
    from test_airspace import R2, _kml

    from mission_planner.cli import main

    kml = _kml(tmp_path / "r2.kml", R2)
    r = CliRunner().invoke(main, ["plan", str(REPO / "examples" / "jacksboro.toml"), "--no-fly", str(kml), "--fence",
                                  "--fence-from-threats", "--seed", "2", "-o", str(tmp_path / "fenced.plan")])
    assert r.exit_code == 0, r.output
    from conftest import require_shared

    client = ARDUPILOT_CLIENT.replace('"fenced.plan"', repr(str(tmp_path / "fenced.plan")))
    client = client.replace('"FIXTURE_PLANS"', repr(str(require_shared("fixtures/plans"))))
    out = _run_in_netns(_arduplane_start(), client, tmp_path)
    assert "ARDUPILOT-SITL-OK" in out and "FENCE 7 items back vertex for vertex" in out
    # A survey's SET_CAMERA_MODE (NaN param3) and QGC's uncomputed "calculated above terrain" altitudes
    # (NaN param7) are what ArduPilot refuses mid-upload (AP_Mission): refused before sending instead.
    line = next(s for s in out.splitlines() if s.startswith("FIXTURES"))
    for name in ("mavsdk__qgroundcontrol_sample.plan", "mavsdk__qgroundcontrol_sample_with_digicam_control.plan",
                 "qgc__simple_square.plan"):
        assert name in line.split("refused")[0], line
    for name in ("mavsdk__qgroundcontrol_sample_with_survey.plan", "qgc__ArduPilotSITL-ArduPlane.plan",
                 "qgc__TerrainTest-ArduPlane.plan"):
        assert name in line.split("refused")[1], line


PX4_CLIENT = """
    from mission_planner.errors import MavlinkError
    from mission_planner.mavlink import download, upload
    from mission_planner.mission import Mission, MissionItem

    url = "udpin:127.0.0.1:14550"
    # PX4 stores no NAV_TAKEOFF pitch (param1 comes back 0), so the plan has 0 there, as the exporter writes it.
    items = [MissionItem(22, 3, (0.0, 0, 0, None), 47.3977, 8.5456, 40.0)]
    items += [MissionItem(16, 3, (0, 0, 0, None), 47.3977 + 1e-3 * i, 8.5456, 100.0) for i in range(1, 6)]
    landing = [MissionItem(189, 2, (0, 0, 0, 0), 0, 0, 0.0),
               MissionItem(21, 3, (0, 0, 0, None), 47.3977, 8.5456, 0.0)]
    try:
        result = upload(Mission(items=items + landing, firmware="px4"), url, heartbeat_timeout_s=90)
        assert result.autopilot == "px4" and result.verified
        print(result.summary())
    except MavlinkError as exc:  # a navigator refusal must be reported, never a silent success
        assert "refused the plan" in str(exc), exc
        print("refused:", exc)
    back = download(url, heartbeat_timeout_s=30).mission
    assert len(back.items) == len(items) + len(landing)
    # The fixture plans: verified, or refused before anything is sent with the reason (the ArduPlane plans'
    # LOITER_TURNS and terrain frames, which PX4's mission parser does not take), never a false verify failure
    # and never a refusal half-way through the upload.
    import glob, os
    from mission_planner.errors import MissionFileError, VehicleRefused
    from mission_planner.export import read_mission
    verified, refused, unsent = [], [], []
    for path in sorted(glob.glob(os.path.join("FIXTURE_PLANS", "*.plan"))):
        try:
            plan = read_mission(path)
        except MissionFileError:
            continue
        try:
            assert upload(plan, url, heartbeat_timeout_s=30, home_tolerance_m=None).verified
            verified.append(os.path.basename(path))
        except MissionFileError as exc:
            assert "PX4 would refuse it mid-upload, so nothing was sent" in str(exc), exc
            unsent.append(os.path.basename(path))
        except VehicleRefused as exc:
            assert exc.reason != "verify_mismatch", (path, str(exc))
            refused.append(os.path.basename(path))
    print("FIXTURES verified", sorted(verified), "refused", sorted(refused), "unsent", sorted(unsent))
    print("PX4-SITL-OK")
"""


def _px4() -> tuple[str, str] | None:
    """(binary, etc folder) of an installed PX4 SITL ($PX4_SITL or `px4` on PATH), else None."""
    from mission_planner.sitl.runner import find_binary, px4_etc

    binary = find_binary("px4")
    if binary is None:
        return None
    try:
        return str(binary), str(px4_etc(binary))
    except Exception:  # a px4 binary without its etc folder is not a usable SITL
        return None


@pytest.mark.skipif(_px4() is None, reason="PX4 SITL not installed: set PX4_SITL or put px4 (px4_sitl_default) "
                                           "on PATH")
def test_px4_sitl_upload_verify_download(tmp_path):
    reason = _netns_ok()
    if reason:
        pytest.skip(reason)
    binary, etc = _px4()
    start = (f"PX4_SIMULATOR=sihsim PX4_SIM_MODEL=sihsim_airplane PX4_SYS_AUTOSTART=10041 "
             f"{shlex.quote(binary)} -d {shlex.quote(etc)} -w {shlex.quote(str(tmp_path / 'px4'))}")
    from conftest import require_shared

    out = _run_in_netns(start, PX4_CLIENT.replace('"FIXTURE_PLANS"', repr(str(require_shared("fixtures/plans")))),
                        tmp_path)
    assert "PX4-SITL-OK" in out
    line = next(s for s in out.splitlines() if s.startswith("FIXTURES"))
    verified, rest = line.split(" refused ")
    refused, unsent = rest.split(" unsent ")
    for name in ("mavsdk__qgroundcontrol_sample.plan", "mavsdk__qgroundcontrol_sample_with_survey.plan",
                 "mavsdk__qgroundcontrol_sample_with_digicam_control.plan", "qgc__simple_square.plan"):
        assert name in verified, line
    assert refused == "[]", line
    for name in ("qgc__ArduPilotSITL-ArduPlane.plan", "qgc__PX4SITL-ArduPlane.plan", "qgc__TerrainTest-ArduPlane.plan"):
        assert name in unsent, line


ARDUPILOT_PREFLIGHT_CLIENT = """
    import time
    from mission_planner.mavlink import upload
    from mission_planner.mavlink.vehicle import open_vehicle
    from mission_planner.mavlink.preflight import PreflightRefused, vehicle_home
    from mission_planner.mission import Mission, MissionItem

    url = "tcp:127.0.0.1:5760"
    link = open_vehicle(url, heartbeat_timeout_s=90)
    deadline = time.monotonic() + 120
    home_alt = None
    while time.monotonic() < deadline and home_alt is None:
        home_alt = vehicle_home(link, 2.0)
    link.close()
    assert home_alt is not None and abs(home_alt - 584.0) < 1.0, home_alt
    print("vehicle home", home_alt)
    items = [MissionItem(16, 10, (0, 0, 0, 0), -35.357 + 1e-3 * i, 149.1643, 80.0) for i in range(3)]
    # No GCS serves terrain here: ArduPlane's TERRAIN_REPORT says spacing 0 at every point.
    try:
        upload(Mission(items=items, home=(-35.363261, 149.165230, 584.0), firmware="ardupilot"), url,
               heartbeat_timeout_s=30)
        raise SystemExit("a terrain-frame mission without terrain data was uploaded")
    except PreflightRefused as exc:
        assert "reported no terrain data" in str(exc) and "0, 1, 2" in str(exc), exc
        print("refused:", exc)
    result = upload(Mission(items=items, home=(-35.363261, 149.165230, 584.0), firmware="ardupilot"), url,
                    heartbeat_timeout_s=30, allow_missing_terrain=True)
    assert result.verified
    # A plan made for a home 50 m lower than the vehicle's is refused with both numbers.
    relative = [MissionItem(16, 3, (0, 0, 0, 0), -35.357, 149.1643, 80.0)]
    try:
        upload(Mission(items=relative, home=(-35.363261, 149.165230, 534.0), firmware="ardupilot"), url,
               heartbeat_timeout_s=30)
        raise SystemExit("a plan for another home altitude was uploaded")
    except PreflightRefused as exc:
        assert "584." in str(exc) and "534.0 m" in str(exc) and "(+50." in str(exc), exc
        print("refused:", exc)
    print("ARDUPILOT-PREFLIGHT-OK")
"""


@pytest.mark.skipif(_arduplane() is None, reason="ArduPilot SITL not installed: set ARDUPILOT_SITL or put "
                                                  "arduplane on PATH")
def test_arduplane_sitl_refuses_terrain_frame_without_data_and_another_home(tmp_path):
    out = _run_in_netns(_arduplane_start(), ARDUPILOT_PREFLIGHT_CLIENT, tmp_path)
    assert "ARDUPILOT-PREFLIGHT-OK" in out



RELAYED_CLIENT = """
    import sys, time
    sys.path.insert(0, TESTS)
    from mavlink_relay import Faults, FaultyRelay, frame
    from mission_planner.mavlink import upload
    from mission_planner.mavlink.vehicle import open_vehicle
    from mission_planner.mission import Mission, MissionItem

    dropped, stray = [], []
    def final_ack(direction, data):
        msgid, p = frame(data)
        if direction == 1 and msgid == 47 and p[2] == 0 and p[3] == 0 and not dropped:  # ACCEPTED, mission
            dropped.append(time.monotonic())
            return True
        return False
    def watch(direction, data):
        msgid, p = frame(data)
        if direction == 1 and msgid == 47 and p[2] != 0:
            stray.append(p[2])  # the vehicle answered something with an error
        return data

    items = [MissionItem(22, 6, (15.0, 0, 0, 0), 0, 0, 50.0)]
    items += [MissionItem(16, 6, (0, 0, 0, 0), -35.357 + 1e-3 * i, 149.1643, 100.0 + i + 0.37) for i in range(20)]
    mission = Mission(items=items, home=(-35.363261, 149.165230, 584.0), firmware="ardupilot")
    with FaultyRelay(None, Faults(drop_if=final_ack, tamper=watch), vehicle_side_port=14560, lifetime_s=200) as relay:
        link = open_vehicle(relay.url, heartbeat_timeout_s=90)
        t = time.monotonic()
        while time.monotonic() - t < 120:
            gps = link.conn.recv_match(type="GPS_RAW_INT", blocking=True, timeout=1)
            if gps is not None and gps.fix_type >= 3:
                break
        link.close()
        res = upload(mission, relay.url, heartbeat_timeout_s=30, timeout_s=60, home_tolerance_m=None)
    assert res.verified and len(dropped) == 1, (res, dropped)
    assert any("final MISSION_ACK never came" in n for n in res.notes), res.notes
    assert stray == [], stray  # no item was sent after the last: ArduPilot would answer MAV_MISSION_ERROR
    # The last item duplicated on the way: ArduPilot stores the first copy and answers the second with
    # MAV_MISSION_ERROR, which reaches the verify download; that is not a refusal of the download.
    last = len(items)  # seq of the last item (home is seq 0)
    def last_item(direction, data):
        msgid, p = frame(data)
        return direction == 0 and msgid == 73 and int.from_bytes(p[28:30], "little") == last  # MISSION_ITEM_INT.seq
    mission.items[-1] = MissionItem(16, 6, (0, 0, 0, 0), -35.3, 149.1643, 160.25)
    faults = Faults(duplicate_if=last_item, tamper=watch)
    with FaultyRelay(None, faults, vehicle_side_port=14560, lifetime_s=60) as relay:
        res = upload(mission, relay.url, heartbeat_timeout_s=30, timeout_s=60, home_tolerance_m=None)
    assert res.verified and 1 in stray, (res, stray)  # the ERROR came, and was taken for what it is
    print("LOST-FINAL-ACK-OK")
"""


@pytest.mark.skipif(_arduplane() is None, reason="ArduPilot SITL not installed: set ARDUPILOT_SITL or put "
                                                  "arduplane on PATH")
def test_arduplane_sitl_lost_final_ack_is_stored_not_refused(tmp_path):
    """ArduPlane's serial port as UDP through the relay, its final MISSION_ACK dropped: a client that resent
    the last item got MAV_MISSION_ERROR ("not receiving", GCS_MAVLINK::handle_mission_item) and reported a
    refusal of a mission the vehicle had stored. Now nothing follows the last item; a download decides. And
    the last item duplicated on the way: ArduPilot's MAV_MISSION_ERROR to the copy reached the verify
    download, which reported itself refused (seen in the fault matrix at 20 % loss); now it is ignored."""
    start = _arduplane_start() + " --serial0 tcp:0 --serial2 udpclient:127.0.0.1:14560"
    out = _run_in_netns(start, RELAYED_CLIENT.replace("TESTS", repr(str(REPO / "tests"))), tmp_path)
    assert "LOST-FINAL-ACK-OK" in out
