"""`mission-planner upload / download / clear` against a real MAVSDK vehicle on 127.0.0.1."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from click.testing import CliRunner
from mavlink_relay import Faults, FaultyRelay, MavsdkVehicle

from mission_planner.cli import main
from mission_planner.export import read_mission, write_mission
from mission_planner.mavlink.wire import encode_item
from mission_planner.mission import Mission, MissionItem

pytestmark = pytest.mark.timeout(90)


def wire(items):
    return [tuple("nan" if v != v else v for v in encode_item(i).fields().values()) for i in items]


@pytest.fixture(scope="module")
def vehicle():
    v = MavsdkVehicle(timeout_s=0.3)
    time.sleep(1.1)
    yield v
    v.close()


@pytest.fixture()
def plan(tmp_path):
    items = [MissionItem(22, 3, (15.0, 0.0, 0.0, 0.0), 47.3977, 8.5456, 40.0)]
    items += [MissionItem(16, 3, (0.0, 0.0, 0.0, 0.0), 47.3977 + i * 1e-3, 8.5456, 100.0 + i) for i in range(1, 30)]
    items += [MissionItem(21, 3, (0.0, 0.0, 0.0, 0.0), 47.3977, 8.5456, 0.0)]
    mission = Mission(items=items, home=(47.3977, 8.5456, 488.0), firmware="px4")
    path = tmp_path / "m.plan"
    write_mission(mission, path)
    return path, read_mission(path)


def test_upload_download_clear(vehicle, plan, tmp_path):
    path, mission = plan
    runner = CliRunner()
    up = runner.invoke(main, ["upload", str(path), "--connect", vehicle.url])
    assert up.exit_code == 0, up.output
    assert f"uploaded {len(mission.items)} mission items" in up.output and "verified item by item" in up.output
    out = tmp_path / "back.plan"
    down = runner.invoke(main, ["download", "--connect", vehicle.url, "-o", str(out)])
    assert down.exit_code == 0, down.output
    assert wire(read_mission(out).items) == wire(mission.items)
    via = runner.invoke(main, ["upload", str(path), "--connect", vehicle.url, "--via", "mavsdk", "--no-verify"])
    assert via.exit_code == 0 and "not verified" in via.output, via.output
    cl = runner.invoke(main, ["clear", "--connect", vehicle.url])
    assert cl.exit_code == 0 and "cleared mission" in cl.output, cl.output


@pytest.mark.parametrize("args, text", [
    (["--connect", "nonsense"], "not a connection string"),
    (["--connect", "tcp:127.0.0.1:5760", "--baud", "57600"], "serial links only"),
    (["--connect", "udpout:127.0.0.1:9", "--signing-key", "abc"], "--signing-key"),
    # a key file name too long to look up (Path.is_file raised ENAMETOOLONG), and 300 hex characters
    (["--connect", "udpout:127.0.0.1:9", "--signing-key", "/tmp/" + "k" * 300], "readable key file"),
    (["--connect", "udpout:127.0.0.1:9", "--signing-key", "a" * 300], "300 hex characters"),
])
def test_bad_input_exits_2(plan, args, text):
    path, _ = plan
    result = CliRunner().invoke(main, ["upload", str(path), *args, "--heartbeat-timeout", "0.5"])
    assert result.exit_code == 2 and text in result.output, result.output


def test_missing_plan_exits_2(tmp_path):
    result = CliRunner().invoke(main, ["upload", str(tmp_path / "nope.plan"), "--connect", "udpout:127.0.0.1:9"])
    assert result.exit_code == 2 and "no such mission file" in result.output


@pytest.mark.parametrize("name", ["nope.plan", "n" * 300 + ".plan"])
def test_fly_names_a_missing_or_unreadable_mission_and_exits_2(tmp_path, name):
    """`fly` looks its files up before anything starts: a missing one, or one whose name is too long to look
    up (Path.is_file raised ENAMETOOLONG there), is an error naming it, exit 2."""
    scenario = Path(__file__).resolve().parents[1] / "examples" / "jacksboro.toml"
    result = CliRunner().invoke(main, ["fly", str(scenario), str(tmp_path / name), "--connect", "udpout:127.0.0.1:9"])
    assert result.exit_code == 2, result.output
    assert result.output.startswith("error: ") and str(tmp_path / name) in result.output
    assert "no such mission file" in result.output or "File name too long" in result.output


def test_cut_link_exits_3_saying_how_far(vehicle, plan):
    path, mission = plan
    with FaultyRelay(vehicle.port, Faults(cut_after=30)) as relay:
        result = CliRunner().invoke(main, ["upload", str(path), "--connect", relay.url, "--timeout", "6"])
    assert result.exit_code == 3, result.output  # a link failure, not a refusal (1) nor bad input (2)
    assert "error: " in result.output and f"of {len(mission.items)} items" in result.output
    sent = int(result.output.split("sent ")[1].split(" of")[0])
    assert 0 < sent < len(mission.items)


def test_no_heartbeat_exits_3_naming_url():
    from mavlink_relay import free_udp_port

    url = f"udpout:127.0.0.1:{free_udp_port()}"
    result = CliRunner().invoke(main, ["clear", "--connect", url, "--heartbeat-timeout", "0.5"])
    assert result.exit_code == 3 and url in result.output and "HEARTBEAT" in result.output
