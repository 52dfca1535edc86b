"""validate: real SITL flights (ArduPlane 4.8, PX4 1.16) and third-party logs in ../shared."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from mission_planner.cli import main
from mission_planner.export import read_mission
from mission_planner.logs import LogError, read_log, validate
from tests.conftest import require_shared

WM = "sitl/arduplane-white-mountains"
CMAC = "sitl/arduplane-cmac-box"
PX4 = "sitl/px4-jacksboro-landing"


def _scenario(dem, lat, lon, glat, glon, **vehicle):
    from mission_planner.scenario import scenario_from_dict

    return scenario_from_dict({"terrain": {"dem": dem}, "start": {"lat": lat, "lon": lon, "alt_amsl_m": 900},
                               "goal": {"lat": glat, "lon": glon, "alt_amsl_m": 900}, "vehicle": vehicle},
                              "test.toml")


@pytest.fixture(scope="module")
def wm_scenario():
    dem = require_shared("dems/N44W072.hgt")
    # ArduPlane plane.parm: 60° roll limit, TECS climb 5 m/s at 22 m/s (the takeoff climbs harder: terminal)
    return _scenario(str(dem), 44.395, -71.19, 44.46, -71.245, airspeed_ms=22, max_bank_deg=60,
                     max_climb_deg=14, max_dive_deg=14, min_clearance_m=150)


@pytest.fixture(scope="module")
def jb_scenario():
    return _scenario("builtin:jacksboro", 36.6, -84.25, 36.62, -84.22, airspeed_ms=15, max_bank_deg=50,
                     max_climb_deg=20, max_dive_deg=20, min_clearance_m=100)


@pytest.mark.parametrize("logname", ["00000001.BIN", "flight.tlog"])
def test_white_mountains(logname, wm_scenario):
    mission = read_mission(require_shared(f"{WM}/mission.waypoints"))
    r = validate(mission, read_log(require_shared(f"{WM}/{logname}")), wm_scenario)
    assert r["waypoints_reached"] == [1, 2, 3, 4, 5, 6, 7]
    assert r["inferred"] == []
    # README: flown per-leg min clearances 100.3/299.6/233.7/331.0/209.5/218.0 m
    readme = [100.3, 299.6, 233.7, 331.0, 209.5, 218.0]
    got = [leg["min_clearance_m"] for leg in r["legs"]]
    assert got == pytest.approx(readme, abs=2.5)
    assert [(leg["from_seq"], leg["to_seq"]) for leg in r["legs"]] == [(1, 2), (2, 3), (3, 4), (4, 5), (5, 6),
                                                                       (6, 7)]
    for leg in r["legs"]:
        assert 0 < leg["cross_track_rms_m"] < 10
        assert leg["cross_track_max_m"] < 60  # WP_RADIUS 50: corners are cut, never more
    # the takeoff ends ~300 m north at 100 m: terminal; outside it the clearance is just above 100 m
    assert 100.0 <= r["min_clearance_m"] < 110.0
    assert r["terminal"]["min_clearance_m"] < 5  # the runway itself
    assert r["threat_penetration_m"] == 0
    assert r["verdict"] == "fail"  # 101 m < the 150 m asked for, on the climb-out
    assert any("clearance" in x for x in r["reasons"])
    assert 55 < r["peak_bank_deg"] < 65
    # the takeoff climb-out: ~300 m of run (ground roll included) to 100 m (seq 1 reached)
    assert r["takeoff"]["seq"] == 1 and r["takeoff"]["climb_deg"] == pytest.approx(18.4, abs=0.3)
    assert r["takeoff"]["height_m"] == pytest.approx(100.0, abs=2.0)


@pytest.mark.parametrize("logname", ["00000001.BIN", "flight.tlog"])
def test_cmac_force_disarmed(logname):
    mission = read_mission(require_shared(f"{CMAC}/mission_flown.waypoints"))
    log = read_log(require_shared(f"{CMAC}/{logname}"))
    r = validate(mission, log)
    assert r["waypoints_reached"] == [1, 2, 3, 4]
    assert r["verdict"] == "pass", r["reasons"]
    assert r["min_clearance_m"] is None and any("scenario" in m for m in r["missing"])
    # AUTO ended at RTL (101.8 s); the fall after the disarm at 195.8 s is never counted
    assert r["flown_window_s"][-1][1] < 105
    xt = [leg["cross_track_max_m"] for leg in r["legs"]]
    assert xt[0] < 5 and all(40 < x < 65 for x in xt[1:])


@pytest.mark.parametrize("logname", ["13_06_03.ulg", "flight.tlog"])
def test_px4_inferred_waypoint(logname, jb_scenario):
    mission = read_mission(require_shared(f"{PX4}/mission.waypoints"))
    r = validate(mission, read_log(require_shared(f"{PX4}/{logname}")), jb_scenario)
    assert r["waypoints_reached"] == [0, 1, 2, 3, 4, 5, 6, 7]
    assert [e["seq"] for e in r["inferred"]] == [4]
    assert r["seq_convention"].startswith("PX4")
    legs = {(leg["from_seq"], leg["to_seq"]): leg for leg in r["legs"]}
    assert list(legs) == [(0, 1), (1, 2), (2, 3), (3, 4), (4, 6), (6, 7)]
    # README flown minima: to WP1 268.8, WP2 177.9, WP3 252.3, WP4 434.8, APP 111.9
    got = [legs[k]["min_clearance_m"] for k in [(0, 1), (1, 2), (2, 3), (3, 4), (4, 6)]]
    assert got == pytest.approx([268.8, 177.9, 252.3, 434.8, 111.9], abs=3.0)
    assert legs[(6, 7)].get("terminal")
    # Only the glide below min_clearance_m is terminal now: the approach above it is judged, so the
    # judged minimum is on the landing leg, at or above 40 m and no higher than the approach's 111.9 m.
    assert 40.0 <= r["min_clearance_m"] <= 111.9 + 3.0
    assert r["terminal"]["min_clearance_m"] < 0  # SIH flat runway vs the DEM rising north of home
    assert r["verdict"] == "pass", r["reasons"]


def test_cli_json_and_picture(tmp_path):
    plan = require_shared(f"{CMAC}/mission_flown.waypoints")
    log = require_shared(f"{CMAC}/00000001.BIN")
    out = tmp_path / "report.png"
    res = CliRunner().invoke(main, ["validate", "--plan", str(plan), "--log", str(log), "--json", "-o", str(out)])
    assert res.exit_code == 0, res.output
    report = json.loads(res.output)
    assert report["verdict"] == "pass" and report["waypoints_reached"] == [1, 2, 3, 4]
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    res = CliRunner().invoke(main, ["validate", "--plan", str(plan), "--log", str(log), "--max-cross-track", "20"])
    assert res.exit_code == 1 and "FAIL" in res.output
    assert f"takeoff climb-out {report['takeoff']['climb_deg']}°" in res.output
    assert f"[vehicle] takeoff_climb_deg = {report['takeoff']['climb_deg']}" in res.output


def _all_logs():
    from tests.conftest import SHARED

    logs = sorted((SHARED / "fixtures" / "logs").glob("*.*")) + sorted((SHARED / "sitl").glob("*/*"))
    return [p for p in logs if p.suffix.lower() in (".bin", ".tlog", ".ulg")]


@pytest.mark.parametrize("log", _all_logs(), ids=lambda p: f"{p.parent.name}/{p.name}")
def test_every_log_report_or_clear_error(log):
    plan = require_shared(f"{CMAC}/mission_flown.waypoints")
    for cand in ("mission.waypoints", "mission_flown.waypoints"):
        if (log.parent / cand).exists():
            plan = log.parent / cand
    res = CliRunner().invoke(main, ["validate", "--plan", str(plan), "--log", str(log), "--json"])
    assert res.exit_code in (0, 1, 2), res.output
    assert not isinstance(res.exception, Exception) or isinstance(res.exception, SystemExit), res.exception
    if res.exit_code == 2:
        assert res.output.startswith("error: ") and "Traceback" not in res.output
    else:
        assert json.loads(res.output)["verdict"] in ("pass", "fail")


def test_bad_inputs(tmp_path):
    junk = tmp_path / "junk.tlog"
    junk.write_bytes(b"")
    with pytest.raises(LogError, match="empty"):
        read_log(junk)
    with pytest.raises(LogError, match="no such"):
        read_log(tmp_path / "none.BIN")
    with pytest.raises(LogError, match="is a directory"):
        read_log(tmp_path)
    long_name = tmp_path / ("n" * 300 + ".BIN")  # Path.is_dir raises ENAMETOOLONG on Python 3.11
    with pytest.raises(LogError, match="File name too long") as info:
        read_log(long_name)
    assert str(long_name) in str(info.value)
    mission = read_mission(require_shared(f"{CMAC}/mission_flown.waypoints"))
    with pytest.raises(LogError, match="armed"):
        validate(mission, read_log(require_shared("fixtures/logs/pymavlink__test.BIN")))
    with pytest.raises(LogError, match="quadrotor"):
        validate(mission, read_log(require_shared("fixtures/logs/pyulog__sample_px4_events.ulg")))
    # truncated copy of a real log: still a report or a clear error
    src = require_shared(f"{CMAC}/00000001.BIN").read_bytes()
    cut = tmp_path / "cut.BIN"
    cut.write_bytes(src[: len(src) // 3])
    try:
        r = validate(mission, read_log(cut))
        assert r["verdict"] == "fail" and r["not_reached"]
    except LogError as exc:
        assert "cut.BIN" in str(exc)


def test_a_log_that_begins_armed_is_validated(tmp_path):
    """LOG_DISARMED 0 starts the DataFlash log at arming and can miss that ARM record (an ArduPlane SITL
    flight of the flight matrix held only its final forced disarm): the first arming record being a
    disarm means the log began armed, not that the vehicle never armed."""
    import struct

    from click.testing import CliRunner

    from mission_planner.cli import main

    data = bytearray(require_shared("sitl/arduplane-cmac-box/00000001.BIN").read_bytes())
    arm = data.find(b"\xa3\x95\xbb" + struct.pack("<Q", 22745065) + b"\x01")  # ARM (187), ArmState 1
    assert arm > 0
    del data[arm:arm + 18]
    ev = [i for i in range(len(data) - 12) if data[i:i + 3] == b"\xa3\x95\xb6" and data[i + 11] == 10]  # EV ARMED
    for at in reversed(ev):
        del data[at:at + 12]
    log = tmp_path / "begins_armed.BIN"
    log.write_bytes(bytes(data))
    plan = require_shared("sitl/arduplane-cmac-box/mission_flown.waypoints")
    res = CliRunner().invoke(main, ["validate", "--plan", str(plan), "--log", str(log), "--json"])
    assert res.exit_code == 0, res.output
    report = json.loads(res.output)
    assert report["verdict"] == "pass" and "armed when the log began" in " ".join(report["notes"])
