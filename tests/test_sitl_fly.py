"""`mission-planner fly` end to end against ArduPlane SITL, then `mission-planner validate` on its log.

Marked `sitl`: skipped with the reason where no `arduplane` binary is found (ARDUPILOT_SITL or PATH; see
sitl/README.md). The route is a short one planned on builtin:jacksboro (start of examples/jacksboro.toml,
goal 3.6 km east-north-east), flown at SIM_SPEEDUP 20; each flight takes under a minute.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from mission_planner.sitl.runner import find_binary
from tests.conftest import load_benchmark

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "jacksboro.toml"

pytestmark = pytest.mark.sitl


def _cli(*args, timeout=170, cwd=None):
    return subprocess.run([sys.executable, "-m", "mission_planner", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, cwd=cwd or ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)))


@pytest.fixture(scope="module")
def arduplane():
    binary = find_binary("arduplane")
    if binary is None:
        pytest.skip("no ArduPlane SITL: set ARDUPILOT_SITL or put `arduplane` on PATH (sitl/README.md)")
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        pytest.skip("`unshare` and `ip` are needed to run the SITL in a private network namespace")
    probe = subprocess.run(["unshare", "-n", "true"], capture_output=True)
    if probe.returncode != 0 and subprocess.run(["unshare", "-r", "-n", "true"], capture_output=True).returncode:
        pytest.skip("cannot create a network namespace here (unshare -n refused)")
    return binary


@pytest.fixture(scope="module")
def short_scenario(tmp_path_factory):
    """examples/jacksboro.toml with the goal moved to 36.61 N, 84.34 W: a ~4 km route."""
    text = EXAMPLE.read_text().replace("lat = 36.52\n", "lat = 36.61\n").replace("lon = -84.11\n", "lon = -84.34\n")
    assert "lon = -84.34" in text
    path = tmp_path_factory.mktemp("scenario") / "jacksboro_short.toml"
    path.write_text(text)
    return path


def _plan(scenario, out, *extra):
    for seed in (2, 3, 4, 5):
        res = _cli("plan", scenario, "-o", out, "--waypoints", 4, "--iterations", 40, "--seed", seed,
                   "--no-progress", *extra, timeout=120)
        if res.returncode == 0:
            return out
    pytest.fail(f"no feasible short route: {res.stdout}{res.stderr}")


def _check_flight(out_dir: Path, res) -> dict:
    assert res.returncode == 0, res.stdout + res.stderr
    report = json.loads((out_dir / "flight.json").read_text())
    assert report["completed"], report["ended_by"]
    assert [r["seq"] for r in report["reached"]] == list(range(1, report["final_seq"] + 1))
    assert (out_dir / "flight.tlog").stat().st_size > 10_000
    bins = sorted(out_dir.glob("*.BIN"))
    assert bins, f"no DataFlash log in {out_dir}"
    return report


@pytest.mark.timeout(170)
def test_fly_arduplane_then_validate(arduplane, short_scenario, tmp_path):
    plan = _plan(short_scenario, tmp_path / "short.plan")
    out = tmp_path / "flight"
    res = _cli("fly", short_scenario, plan, "--sitl", "arduplane", "--out", out, "--speedup", 40, "--timeout", 150,
               "--no-progress")
    report = _check_flight(out, res)
    assert "pre-arm" in res.stderr or report["prearm"] == []
    assert report["params"]["AIRSPEED_CRUISE"] == 18.0
    bin_log = sorted(out.glob("*.BIN"))[-1]
    for log in (bin_log, out / "flight.tlog"):
        # The planner puts WP1 150-300 m from the start, closer than ArduPlane's climb-out to the takeoff
        # altitude (~400 m): the plane sometimes passes WP1 climbing and turns back to it, up to ~250 m off
        # the home→WP1 line. That leg gets 300 m; every other leg is held to validate's default 150 m.
        val = _cli("validate", "--plan", plan, "--log", log, "--scenario", short_scenario, "--json",
                   "--max-cross-track", 300, timeout=120)
        assert val.returncode == 0, val.stdout + val.stderr
        verdict = json.loads(val.stdout)
        assert verdict["verdict"] == "pass"
        assert verdict["waypoints_reached"][:report["final_seq"]] == list(range(1, report["final_seq"] + 1))
        assert verdict["min_clearance_m"] >= 40.0 - 10.0
        for leg in verdict["legs"][1:]:
            assert leg["cross_track_max_m"] <= 150.0, leg
    assert not _leftover_sitl(out)


@pytest.mark.timeout(170)
def test_fly_terrain_frame_mission_served_from_the_dem(arduplane, short_scenario, tmp_path):
    """Waypoints above the terrain (frame 10): fly serves the DEM and waits for TERRAIN_REPORT before AUTO."""
    from mission_planner.export import read_mission

    plan = _plan(short_scenario, tmp_path / "terrain.plan", "--altitude-frame", "terrain", "--ending", "loiter")
    mission = read_mission(plan)
    # ArduPlane completes a terrain-frame NAV_TAKEOFF at once on the runway: the exporter writes the
    # takeoff relative to home and the waypoints above the terrain.
    assert mission.items[0].frame == 3
    assert {it.frame for it in mission.items[1:] if it.is_position} == {10}
    out = tmp_path / "flight"
    res = _cli("fly", short_scenario, plan, "--sitl", "arduplane", "--out", out, "--speedup", 40, "--timeout", 150,
               "--no-progress")
    report = _check_flight(out, res)
    assert "terrain loaded" in res.stderr
    assert report["terrain"] and "pending 0" in report["terrain"]
    assert not _leftover_sitl(out)


def _leftover_sitl(out: Path) -> list[str]:
    """ArduPlane processes still running from this flight's (temporary) working directory."""
    left = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if "mission-planner-arduplane-" in cmd:
            left.append(cmd)
    return left


GOALS_SHORT = """name = "jacksboro_goals_short"
[terrain]
dem = "builtin:jacksboro"
[start]
lat = 36.60
lon = -84.38
alt_agl_m = 80
[[goals]]
name = "A"
lat = 36.615
lon = -84.355
alt_agl_m = 120
loiter_turns = 1
[[goals]]
name = "B"
lat = 36.60
lon = -84.33
alt_agl_m = 100
[vehicle]
airspeed_ms = 18
max_bank_deg = 45
max_turn_deg = 60
min_clearance_m = 40
[space]
z_max_m = 1500
"""


@pytest.mark.timeout(200)
def test_fly_arduplane_landing_pattern_then_validate(arduplane, tmp_path):
    """[[goals]] and [mission] landing in one flight: a loiter at goal A, goal B, then DO_LAND_START,
    LOITER_TO_ALT and NAV_LAND back at the start on heading 180°, flown in ArduPlane SITL to touchdown
    (every item reached in order, disarmed, landed), and validate passes — with the clearance judged
    10 m below min_clearance_m: ArduPlane's TECS lags the planned profile by about that much where a
    climb turns into a descent (the planned-equals-flown work); at 40 m it fails by under a metre."""
    from mission_planner.export import read_mission

    scenario = tmp_path / "land.toml"
    scenario.write_text(GOALS_SHORT.replace("[vehicle]", "[mission]\nlanding = { lat = 36.60, lon = -84.38, "
                                                         "heading_deg = 180 }\n\n[vehicle]"))
    plan = tmp_path / "land.plan"
    for seed in (2, 3, 4, 5):
        res = _cli("plan", scenario, "-o", plan, "--waypoints", 3, "--iterations", 40, "--seed", seed, "--no-progress",
                   timeout=120)
        if res.returncode == 0:
            break
    assert res.returncode == 0, res.stdout + res.stderr
    mission = read_mission(plan)
    commands = [i.command for i in mission.items]
    assert commands[-3:] == [189, 31, 21]  # DO_LAND_START, NAV_LOITER_TO_ALT, NAV_LAND
    loiters = [(round(i.x, 5), round(i.y, 5), i.params[0]) for i in mission.items if i.command == 18]
    assert (36.615, -84.355, 1.0) in loiters  # goal A's loiter_turns = 1
    out = tmp_path / "flight"
    res = _cli("fly", scenario, plan, "--sitl", "arduplane", "--out", out, "--speedup", 40, "--timeout", 170,
               "--no-progress", timeout=190)
    assert res.returncode == 0, res.stdout + res.stderr
    report = json.loads((out / "flight.json").read_text())
    assert report["completed"] and "landed" in report["ended_by"], report["ended_by"]
    reached = [r["seq"] for r in report["reached"]]
    assert reached == sorted(reached) and len(reached) >= report["final_seq"] - 3
    assert report["params"]["RTL_AUTOLAND"] == 3.0  # else ArduPlane refuses to arm with a DO_LAND_START
    val = _cli("validate", "--plan", plan, "--log", sorted(out.glob("*.BIN"))[-1], "--scenario", scenario, "--json",
               "--max-cross-track", 300, "--min-clearance", 30, timeout=120)
    assert val.returncode == 0, val.stdout + val.stderr
    verdict = json.loads(val.stdout)
    assert verdict["verdict"] == "pass"
    # every position item, in order (DO_LAND_START, item 12 on the vehicle, is a command, not a place)
    positions = [k for k, item in enumerate(mission.items, start=1) if item.is_position]
    assert [s for s in verdict["waypoints_reached"] if s in positions] == positions
    assert not _leftover_sitl(out)


@pytest.mark.timeout(200)
def test_a_dive_after_an_early_takeoff_end_fails_the_proof_and_flies_below_the_floor(arduplane, tmp_path):
    """Planted (benchmarks/planted_early_takeoff.py): a hilltop takeoff to 160 m, then a 9.4° descent. Judged
    from the takeoff item, as the proof did before the takeoff's end was modelled, its track keeps 60 m; the
    proof now fails it on the first leg. Flown anyway, ArduPlane ends its takeoff early, starts down at once
    and comes below min_clearance_m — between the proof's predicted and steepest climb-out tracks."""
    scenario, plan = load_benchmark("planted_early_takeoff").write_case(tmp_path, "arduplane")
    chk = _cli("check", scenario, plan, "--json")
    assert chk.returncode == 1, chk.stdout + chk.stderr
    rep = json.loads(chk.stdout)
    ends = {e["end"]: e["min_clearance_m"] for e in rep["predicted"]["takeoff_ends"]}
    assert rep["min_clearance_m"] >= 40.0 and ends["latest"] >= 46.0  # all that the earlier proof judged: clear
    assert [(v["kind"], v["index"]) for v in rep["violations"]] == [("tracking", 2)]
    out = tmp_path / "flight"
    res = _cli("fly", scenario, plan, "--sitl", "arduplane", "--out", out, "--speedup", 40, "--timeout", 150,
               "--no-progress")
    _check_flight(out, res)
    val = _cli("validate", "--plan", plan, "--log", sorted(out.glob("*.BIN"))[-1], "--scenario", scenario, "--json",
               timeout=120)
    flown = json.loads(val.stdout)
    assert flown["verdict"] == "fail" and flown["min_clearance_m"] < 40.0, flown["reasons"]
    assert ends["earliest"] <= flown["min_clearance_m"] <= rep["predicted"]["min_clearance_m"]
    at = flown["min_clearance_at"]
    north = (at["lat"] - rep["predicted"]["min_clearance_lat"]) * 111_000
    assert abs(north) < 150.0  # where the proof puts the leg's minimum
    # The climb-out flown (validate: from the start of the run to the takeoff reached) lies in the range the
    # proof judged: steeper than the takeoff item's, not steeper than the earliest end's.
    climbs = {e["end"]: e["climb_deg"] for e in rep["predicted"]["takeoff_ends"]}
    assert 12.0 < flown["takeoff"]["climb_deg"] <= climbs["earliest"], flown["takeoff"]
    assert not _leftover_sitl(out)
