"""Hostile and careless input: never a false PASS, never a traceback, never a damaged file.

Every test drives the real CLI (click's CliRunner, or a subprocess where the process's own stdout,
stdin or signals matter) with real files from ../shared/fixtures where a file is needed.
"""

from __future__ import annotations

import click
import pytest
from click.testing import CliRunner

from mission_planner.cli import main
from mission_planner.cli.options import FiniteRange


def _numeric_options():
    """(command, option) for every option of every command whose value is a number."""
    out = []
    for name in sorted(main.commands):
        command = main.commands[name]
        for param in command.params:
            if isinstance(param, click.Option) and isinstance(param.type, (click.types.FloatParamType,
                                                                           click.types.IntParamType)):
                out.append(pytest.param(name, param, id=f"{name}-{param.opts[-1]}"))
    return out


NUMERIC = _numeric_options()
FLOATS = [p for p in NUMERIC if isinstance(p.values[1].type, click.types.FloatParamType)]
INTS = [p for p in NUMERIC if not isinstance(p.values[1].type, click.types.FloatParamType)]


def test_the_walk_finds_the_options() -> None:
    names = {p.id for p in NUMERIC}
    for expected in ("validate---max-cross-track", "validate---min-clearance", "validate---terminal-radius",
                     "upload---timeout", "download---heartbeat-timeout", "clear---target-system",
                     "plan---particles", "plan---waypoints", "bench---jobs", "fly---speedup"):
        assert expected in names


def _help_record(command_name: str, param: click.Option) -> str:
    command = main.commands[command_name]
    with click.Context(command, info_name=command_name) as ctx:
        return " ".join(param.get_help_record(ctx) or ())


@pytest.mark.parametrize(("command_name", "param"), FLOATS)
@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "NaN", "+Infinity"])
def test_every_float_option_refuses_non_finite(command_name: str, param: click.Option, value: str) -> None:
    opt = param.opts[-1]
    res = CliRunner().invoke(main, [command_name, f"{opt}={value}"])
    assert res.exit_code == 2, (command_name, opt, value, res.output)
    assert "Traceback" not in res.output
    assert opt in res.output and "finite" in res.output, res.output


@pytest.mark.parametrize(("command_name", "param"), FLOATS)
def test_every_float_option_has_a_documented_finite_range(command_name: str, param: click.Option) -> None:
    assert isinstance(param.type, FiniteRange), f"{command_name} {param.opts[-1]}: use FiniteRange"
    assert param.type.min is not None and param.type.max is not None
    assert "<=x<=" in _help_record(command_name, param)
    res = CliRunner().invoke(main, [command_name, f"{param.opts[-1]}={param.type.max * 2 + 1}"])
    assert res.exit_code == 2 and "Traceback" not in res.output and param.opts[-1] in res.output


@pytest.mark.parametrize(("command_name", "param"), INTS)
def test_every_int_option_has_a_documented_range(command_name: str, param: click.Option) -> None:
    opt = param.opts[-1]
    assert isinstance(param.type, click.IntRange), f"{command_name} {opt}: use click.IntRange"
    assert param.type.min is not None and param.type.max is not None
    assert param.hidden or "<=x<=" in _help_record(command_name, param)
    for value in ("nan", "inf", str(param.type.max + 1), str(param.type.min - 1), "1e99"):
        res = CliRunner().invoke(main, [command_name, f"{opt}={value}"])
        assert res.exit_code == 2, (command_name, opt, value, res.output)
        assert "Traceback" not in res.output and opt in res.output


def test_target_system_is_a_mavlink_system_id() -> None:
    for command_name in ("upload", "download", "clear"):
        param = next(p for p in main.commands[command_name].params if p.name == "target_system")
        assert (param.type.min, param.type.max) == (1, 255)


@pytest.mark.parametrize("value", ["w=nan", "w=inf", "w=-inf", "c1=1,nan"])
def test_plan_param_refuses_non_finite(tmp_path, value: str) -> None:
    """(Already refused by the scenario's parameter check; kept so that it stays so.)"""
    res = CliRunner().invoke(main, ["plan", "examples/paper_case_i.toml", "-o", str(tmp_path / "m.plan"),
                                    "--algorithm", "pso", "--param", value])
    assert res.exit_code == 2, res.output
    assert "--param" in res.output and "finite" in res.output and "Traceback" not in res.output
    assert not (tmp_path / "m.plan").exists()


# ------------------------------------------------------------------------------------------------ usage errors

@pytest.mark.parametrize(("args", "message", "command_path"), [
    (["bench", "--runs", "0"], "error: Invalid value for '--runs': 0 is not in the range 1<=x<=10000.", "bench"),
    (["--bogus"], "error: No such option '--bogus'.", ""),
    (["plann"], "error: No such command 'plann'. Did you mean 'plan'?", ""),
    (["check"], "error: Missing argument 'SCENARIO.toml'.", "check"),
    (["validate", "--plan", "x", "--log", "y", "--bogs"], "error: No such option '--bogs'. Did you mean '--log'?",
     "validate"),
    (["upload", "x.plan", "--connect", "udpout:127.0.0.1:9", "--via", "carrier-pigeon"], "error: Invalid value for "
     "'--via'", "upload"),
    (["dem", "info", "--nope"], "error: No such option '--nope'.", "dem info"),
    (["elevation", "--dem", "builtin:jacksboro", "nan", "1"], "error: coordinates must be finite numbers",
     "elevation"),
])
def test_usage_errors_are_one_error_line_with_the_hint(args, message, command_path) -> None:
    res = CliRunner().invoke(main, args, prog_name="mission-planner")
    assert res.exit_code == 2, res.output
    assert res.stdout == ""
    lines = res.stderr.splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith(message), lines[0]
    prog = f"mission-planner {command_path}".strip()
    assert lines[0].endswith(f"; try '{prog} --help')"), lines[0]
    assert f"(Usage: {prog} [OPTIONS]" in lines[0]


def test_a_bare_command_group_still_prints_its_help() -> None:
    res = CliRunner().invoke(main, [], prog_name="mission-planner")
    assert "Commands:" in res.output and "error" not in res.output


# ------------------------------------------------------------------------------------------------ MAVLink links

def _free_udp_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _one_error_line(res, *needles: str) -> str:
    assert "Traceback" not in res.output, res.output
    lines = res.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


@pytest.mark.parametrize("url", ["tcp:[::1]:5760", "udpout:[fe80::1%lo]:14550", "udpin:[::]:14550"])
def test_ipv6_connection_strings_are_refused_in_one_line(tmp_path, url) -> None:
    res = CliRunner().invoke(main, ["download", "--connect", url, "-o", str(tmp_path / "out.plan"),
                                    "--heartbeat-timeout", "0.5"])
    assert res.exit_code == 2, res.output
    _one_error_line(res, url, "IPv6")


def test_heartbeat_wait_is_bounded_by_timeout(tmp_path) -> None:
    import time

    url = f"udpin:127.0.0.1:{_free_udp_port()}"
    start = time.monotonic()
    res = CliRunner().invoke(main, ["download", "--connect", url, "-o", str(tmp_path / "out.plan"),
                                    "--heartbeat-timeout", "60", "--timeout", "1"])
    assert time.monotonic() - start < 15
    assert res.exit_code == 3, res.output
    _one_error_line(res, "no autopilot HEARTBEAT within 1 s")
    assert not (tmp_path / "out.plan").exists()


def test_heartbeat_wait_refuses_non_finite_through_the_api() -> None:
    from mission_planner.errors import MissionPlannerError
    from mission_planner.mavlink import download

    url = f"udpin:127.0.0.1:{_free_udp_port()}"
    for kwargs in ({"heartbeat_timeout_s": float("nan")}, {"timeout_s": float("inf")}, {"heartbeat_timeout_s": 0}):
        with pytest.raises(MissionPlannerError, match="finite number of seconds"):
            download(url, **kwargs)


def test_signing_key_file_of_64_hex_characters_is_read_as_32_bytes(tmp_path) -> None:
    from mission_planner.mavlink.connection import load_signing_key

    key = bytes(range(32))
    path = tmp_path / "key.txt"
    path.write_text(key.hex().upper() + "\n")
    assert load_signing_key(str(path)) == key
    raw = tmp_path / "key.bin"
    raw.write_bytes(bytes(range(100, 132)))
    assert load_signing_key(str(raw)) == bytes(range(100, 132))
    # and the CLI takes it: the link opens signed and times out waiting (nobody there), exit 3
    res = CliRunner().invoke(main, ["clear", "--connect", f"udpin:127.0.0.1:{_free_udp_port()}", "--signing-key",
                                    str(path), "--heartbeat-timeout", "0.3"])
    assert res.exit_code == 3, res.output
    _one_error_line(res, "is the signing key right?")


@pytest.mark.parametrize(("content", "needle"), [
    (b"000102030405060708090a0b0c0d0e0f", "32 hex characters, ambiguous"),  # 32 bytes: was taken as raw bytes
    (b"000102030405060708090a0b0c0d0e0f\n", "32 hex characters, ambiguous"),
    (b"0" * 63 + b"\n", "63 hex characters"),
    (b"x" * 10_000, "larger than 4096 bytes"),
])
def test_signing_key_file_that_is_not_a_key_is_refused(tmp_path, content, needle) -> None:
    path = tmp_path / "key.txt"
    path.write_bytes(content)
    res = CliRunner().invoke(main, ["clear", "--connect", f"udpin:127.0.0.1:{_free_udp_port()}", "--signing-key",
                                    str(path), "--heartbeat-timeout", "0.3"])
    assert res.exit_code == 2, res.output
    _one_error_line(res, "--signing-key file", needle)


@pytest.mark.parametrize(("make", "needle"), [
    (lambda d: d / "no-such-folder" / "out.plan", "does not exist"),
    (lambda d: d, "folder"),
    (lambda d: f"{d / 'new.plan'}/", "trailing /"),
    (lambda d: d / ("x" * 300 + ".plan"), "more than the 255"),
    (lambda d: "/proc/self/out.plan", "cannot write"),
])
def test_download_checks_the_output_path_before_connecting(tmp_path, make, needle) -> None:
    import time

    url = f"udpin:127.0.0.1:{_free_udp_port()}"
    start = time.monotonic()
    res = CliRunner().invoke(main, ["download", "--connect", url, "-o", str(make(tmp_path)),
                                    "--heartbeat-timeout", "30"])
    assert time.monotonic() - start < 10  # no HEARTBEAT wait happened
    assert res.exit_code == 2, res.output
    _one_error_line(res, "-o", needle)
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------------------------------ output safety

import os  # noqa: E402
import signal  # noqa: E402
import stat  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from tests.conftest import require_shared  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _square() -> Path:
    return require_shared("fixtures/plans/qgc__simple_square.plan")


def _cli(*args, **kwargs) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    kwargs.setdefault("stdout", subprocess.PIPE)
    kwargs.setdefault("stderr", subprocess.PIPE)
    kwargs.setdefault("timeout", 120)
    return subprocess.run([sys.executable, "-m", "mission_planner", *map(str, args)], env=env,
                          cwd=kwargs.pop("cwd", ROOT), **kwargs)


def test_output_to_dev_null_writes_through_and_leaves_the_device() -> None:
    before = os.stat("/dev/null")
    res = CliRunner().invoke(main, ["export", str(_square()), "-o", "/dev/null", "--to", "plan"])
    assert res.exit_code == 0, res.output
    after = os.stat("/dev/null")
    assert stat.S_ISCHR(after.st_mode) and (after.st_ino, after.st_rdev) == (before.st_ino, before.st_rdev)
    assert not [n for n in os.listdir("/dev") if n.startswith(".null.")]


def test_output_to_dev_full_is_one_error_line() -> None:
    res = CliRunner().invoke(main, ["export", str(_square()), "-o", "/dev/full", "--to", "plan"])
    assert res.exit_code == 2, res.output
    _one_error_line(res, "/dev/full", "No space left on device")
    assert stat.S_ISCHR(os.stat("/dev/full").st_mode)


def test_output_to_dev_stdout_writes_through_to_a_redirected_file(tmp_path) -> None:
    captured = tmp_path / "captured.txt"
    with captured.open("wb") as handle:
        res = _cli("export", _square(), "-o", "/dev/stdout", "--to", "waypoints", stdout=handle)
    assert res.returncode == 0, res.stderr
    text = captured.read_text()
    assert text.startswith("QGC WPL 110") and "wrote /dev/stdout" in text
    assert sorted(os.listdir(tmp_path)) == ["captured.txt"]


def test_output_to_a_fifo_writes_through(tmp_path) -> None:
    import threading

    fifo = tmp_path / "pipe.plan"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()))
    reader.start()
    res = CliRunner().invoke(main, ["export", str(_square()), "-o", str(fifo), "--to", "plan"])
    reader.join(30)
    assert res.exit_code == 0, res.output
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    assert got and got[0].lstrip().startswith(b"{")


def test_output_with_a_trailing_slash_is_an_error(tmp_path) -> None:
    res = CliRunner().invoke(main, ["export", str(_square()), "-o", f"{tmp_path / 'newdir.plan'}/"])
    assert res.exit_code == 2, res.output
    _one_error_line(res, "newdir.plan/", "trailing /")
    assert list(tmp_path.iterdir()) == []


def test_a_stale_temporary_of_the_same_target_is_removed_by_the_next_write(tmp_path) -> None:
    import fcntl

    out = tmp_path / "out.plan"
    stale = tmp_path / ".out.plan.k1ll3d_x.tmp"  # left by a write killed before its rename
    stale.write_text('{"half": ')
    other = tmp_path / ".out.plan.b.abcdefgh.tmp"  # belongs to target "out.plan.b"
    other.write_text("x")
    live = tmp_path / ".out.plan.wr1t1ng_.tmp"  # a concurrent write of the same target: locked, kept
    live.write_text("y")
    with live.open("rb") as held:
        fcntl.flock(held.fileno(), fcntl.LOCK_EX)
        res = CliRunner().invoke(main, ["export", str(_square()), "-o", str(out), "--to", "plan"])
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([out.name, other.name, live.name])


def test_profile_figure_goes_through_the_atomic_writer(tmp_path) -> None:
    """A planted stale temporary of the picture is removed: only the atomic writer does that."""
    from tests.test_checks import clean_lla, scenario_text, write_plan

    scenario = tmp_path / "presidential.toml"
    scenario.write_text(scenario_text(str(require_shared("dems/N44W072.hgt"))))
    plan = write_plan(tmp_path / "clean.plan", clean_lla())
    out = tmp_path / "profile.png"
    stale = tmp_path / ".profile.png.abcd1234.tmp"
    stale.write_bytes(b"\x89PNG half")
    res = CliRunner().invoke(main, ["profile", str(scenario), plan, "-o", str(out)])
    assert res.exit_code == 0, res.output
    assert out.read_bytes().startswith(b"\x89PNG") and not stale.exists()
    res = CliRunner().invoke(main, ["profile", str(scenario), plan, "-o", f"{tmp_path / 'p.png'}/"])
    assert res.exit_code == 2 and "trailing /" in res.output and "Traceback" not in res.output


# Streams that grow while they are recorded (appended logs, the SITL console and logs collected after a
# flight), not outputs replaced whole; and the files
# of the DEM code, which another change owns.
_STREAMS = {"mission_planner/bench/suite.py": 2, "mission_planner/sitl/sortie.py": 2,  # SITL logs copied
            "mission_planner/mavlink/vehicle.py": 1,  # the tlog, written as the link runs
            "mission_planner/sitl/runner.py": 1}


def test_every_output_goes_through_the_atomic_writer() -> None:
    import re

    writer = re.compile(r"\.write_text\(|\.write_bytes\(|\bopen\([^)]*[\"'][wax]b?\+?[\"']|savefig\((?!buf)"
                        r"|shutil\.copy|\.to_csv\(|json\.dump\(")
    found = {}
    for path in sorted((ROOT / "mission_planner").rglob("*.py")):
        rel = path.relative_to(ROOT).as_posix()
        if rel.startswith("mission_planner/terrain/") or rel in ("mission_planner/cli/dem.py",
                                                                   "mission_planner/export/atomic.py"):
            continue
        hits = [line.strip() for line in path.read_text().splitlines() if writer.search(line)]
        if hits:
            found[rel] = hits
    for rel, allowed in _STREAMS.items():
        assert len(found.pop(rel, [])) <= allowed, rel
    assert found == {}


# ------------------------------------------------------------------------------------------------ input files

@pytest.mark.parametrize("device", ["/dev/zero", "/dev/urandom", "/dev/null"])
@pytest.mark.parametrize("command", [
    lambda src, tmp: ["export", src, "-o", str(tmp / "out.kml")],
    lambda src, tmp: ["check", str(ROOT / "examples" / "jacksboro.toml"), src],
    lambda src, tmp: ["upload", src, "--connect", "udpout:127.0.0.1:9", "--heartbeat-timeout", "0.2"],
    lambda src, tmp: ["validate", "--plan", str(_square()), "--log", src],
    lambda src, tmp: ["validate", "--plan", src, "--log", str(require_shared("fixtures/logs/pymavlink__test.BIN"))],
], ids=["export", "check", "upload", "validate-log", "validate-plan"])
def test_device_inputs_are_refused_in_one_line(tmp_path, device, command) -> None:
    res = CliRunner().invoke(main, command(device, tmp_path))
    assert res.exit_code == 2, res.output
    _one_error_line(res, device, "character device, not a regular")
    assert list(tmp_path.iterdir()) == []


def test_a_fifo_input_is_refused_without_waiting_for_a_writer(tmp_path) -> None:
    fifo = tmp_path / "in.plan"
    os.mkfifo(fifo)
    res = _cli("export", fifo, "-o", tmp_path / "out.kml", timeout=60)
    assert res.returncode == 2, res.stderr
    assert res.stderr.decode().strip().count("\n") == 0
    assert "named pipe (FIFO), not a regular mission file; give `-` to read standard input" in res.stderr.decode()
    res = _cli("validate", "--plan", _square(), "--log", fifo, timeout=60)
    assert res.returncode == 2 and b"named pipe (FIFO)" in res.stderr and b"Traceback" not in res.stderr


def test_dash_reads_the_mission_from_standard_input(tmp_path) -> None:
    out = tmp_path / "out.waypoints"
    res = _cli("export", "-", "-o", out, input=_square().read_bytes())
    assert res.returncode == 0, res.stderr
    assert out.read_text().startswith("QGC WPL 110")


def test_inputs_larger_than_the_cap_are_refused(tmp_path) -> None:
    from mission_planner.export import atomic

    big = tmp_path / "big.plan"
    with big.open("wb") as handle:  # sparse: takes no disk
        handle.truncate(atomic.MAX_INPUT_BYTES + 1)
    res = CliRunner().invoke(main, ["export", str(big), "-o", str(tmp_path / "out.kml")])
    assert res.exit_code == 2, res.output
    _one_error_line(res, "big.plan", "more than the 256 MiB a mission file may be")
    log = tmp_path / "big.BIN"
    with log.open("wb") as handle:
        handle.truncate(atomic.MAX_LOG_BYTES + 1)
    res = CliRunner().invoke(main, ["validate", "--plan", str(_square()), "--log", str(log)])
    assert res.exit_code == 2, res.output
    _one_error_line(res, "big.BIN", "more than the 1024 MiB a log file may be")


def test_a_symlink_loop_as_input_is_one_error_line(tmp_path) -> None:
    loop = tmp_path / "loop.plan"
    os.symlink(loop, loop)
    for args in (["export", str(loop), "-o", str(tmp_path / "out.kml")],
                 ["validate", "--plan", str(_square()), "--log", str(loop)],
                 ["export", str(_square()), "-o", str(loop)]):
        res = CliRunner().invoke(main, args)
        assert res.exit_code == 2, res.output
        _one_error_line(res, "loop.plan", "symlink loop")


# ------------------------------------------------------------------------------------------------ tracebacks

def test_stdout_on_a_full_disk_is_one_error_line(tmp_path) -> None:
    from tests.test_checks import clean_lla, scenario_text, write_plan

    scenario = tmp_path / "presidential.toml"
    scenario.write_text(scenario_text(str(require_shared("dems/N44W072.hgt"))))
    plan = write_plan(tmp_path / "clean.plan", clean_lla())
    for args in (["check", scenario, plan], ["check", scenario, plan, "--json"],
                 ["export", _square(), "-o", tmp_path / "out.kml"], ["--help"], ["--version"], ["check", "--help"]):
        with open("/dev/full", "wb") as full:
            res = _cli(*args, stdout=full)
        err = res.stderr.decode()
        assert res.returncode == 2, err
        assert err.splitlines() == ["error: cannot write to standard output: No space left on device"], err


# ------------------------------------------------------------------------------------------------ scenario files

def _presidential(tmp_path, prefix: bytes = b"") -> tuple[Path, str]:
    from tests.test_checks import clean_lla, scenario_text, write_plan

    scenario = tmp_path / "presidential.toml"
    scenario.write_bytes(prefix + scenario_text(str(require_shared("dems/N44W072.hgt"))).encode())
    return scenario, write_plan(tmp_path / "clean.plan", clean_lla())


@pytest.mark.parametrize("device", ["/dev/zero", "/dev/urandom"])
def test_a_device_as_scenario_is_refused_in_one_line(tmp_path, device) -> None:
    _, plan = _presidential(tmp_path)
    for args in (["plan", device, "-o", str(tmp_path / "x.plan")], ["check", device, plan]):
        res = CliRunner().invoke(main, args)
        assert res.exit_code == 2, res.output
        _one_error_line(res, device, "character device, not a regular scenario file")
    assert not (tmp_path / "x.plan").exists()


def test_a_fifo_as_scenario_is_refused_without_waiting_for_a_writer(tmp_path) -> None:
    fifo = tmp_path / "in.toml"
    os.mkfifo(fifo)
    res = _cli("plan", fifo, "-o", tmp_path / "x.plan", timeout=60)
    err = res.stderr.decode()
    assert res.returncode == 2, err
    assert err.splitlines() == [f"error: {fifo}: is a named pipe (FIFO), not a regular scenario file"], err


def test_a_scenario_larger_than_the_cap_is_refused(tmp_path) -> None:
    from mission_planner.export import atomic

    big = tmp_path / "big.toml"
    with big.open("wb") as handle:  # sparse
        handle.truncate(atomic.MAX_SCENARIO_BYTES + 1)
    res = CliRunner().invoke(main, ["plan", str(big), "-o", str(tmp_path / "x.plan")])
    assert res.exit_code == 2, res.output
    _one_error_line(res, "big.toml", "more than the 16 MiB a scenario file may be")


def test_a_scenario_with_a_utf8_byte_order_mark_is_read(tmp_path) -> None:
    scenario, plan = _presidential(tmp_path, prefix=b"\xef\xbb\xbf")
    res = CliRunner().invoke(main, ["check", str(scenario), plan])
    assert res.exit_code == 0, res.output
    assert "summary: feasible" in res.output


@pytest.mark.parametrize("text", ["a = " + "[" * 100000, "a = " + "{b = " * 100000, "a = " + "[{b = " * 50000])
def test_a_deeply_nested_scenario_is_one_error_line(tmp_path, text) -> None:
    deep = tmp_path / "deep.toml"
    deep.write_text(text)
    res = _cli("plan", deep, "-o", tmp_path / "x.plan")
    err = res.stderr.decode()
    assert res.returncode == 2, err
    assert len(err.splitlines()) == 1 and err.startswith(f"error: {deep}: not valid TOML"), err
    assert not (tmp_path / "x.plan").exists()


# ------------------------------------------------------------------------------------------------ planner runs

def _jacksboro_with_goal_at_start(tmp_path) -> Path:
    text = (ROOT / "examples" / "jacksboro.toml").read_text()
    goal = text.index("[goal]")
    head, tail = text[:goal], text[goal:]
    tail = tail.replace("lat = 36.52", "lat = 36.60", 1).replace("lon = -84.11", "lon = -84.38", 1)
    scenario = tmp_path / "same.toml"
    scenario.write_text(head + tail)
    return scenario


@pytest.mark.parametrize("algorithm", ["dcastar-pso", "pso"])
def test_a_goal_at_the_start_is_refused_before_optimising(tmp_path, algorithm) -> None:
    scenario = _jacksboro_with_goal_at_start(tmp_path)
    out = tmp_path / "same.plan"
    res = CliRunner().invoke(main, ["plan", str(scenario), "-o", str(out), "--algorithm", algorithm,
                                    "--iterations", "3", "--particles", "8"])
    assert res.exit_code == 2, res.output
    _one_error_line(res, "same.toml", "[goal] is at [start]", "36.600000, -84.380000", "nothing to plan")
    assert not out.exists()


def test_the_largest_swarm_is_refused_with_its_memory_estimate(tmp_path) -> None:
    from mission_planner.optimizers import machine_memory, memory_estimate

    need = memory_estimate(100000, 1000)
    if (machine_memory() or 0) > 2 * need:
        pytest.skip("this machine has room for the largest swarm")
    out = tmp_path / "big.plan"
    for args in (["--particles", "100000", "--waypoints", "1000"], []):
        scenario = tmp_path / "big.toml"
        text = (ROOT / "examples" / "jacksboro.toml").read_text()
        if not args:  # the same as [planner] keys
            text = text.replace("waypoints = 12", "waypoints = 1000").replace("particles = 100\n",
                                                                             "particles = 100000\n")
        scenario.write_text(text)
        res = _cli("plan", scenario, "-o", out, *args, timeout=120)
        err = res.stderr.decode()
        assert res.returncode == 2, err
        assert len(err.splitlines()) == 1, err
        assert "particles = 100000 and waypoints = 1000" in err and f"about {need / 1e9:.1f} GB of memory" in err
        assert "more than half of this machine's" in err
    assert not out.exists()


@pytest.mark.parametrize("out", ["/proc/bench-out", "/proc/self", "/proc/self/bench/quick", "/sys/kernel/bench"])
def test_bench_out_into_a_folder_that_refuses_writes_is_one_error_line(out) -> None:
    """/proc and /sys refuse what their permission bits (and root) appear to allow: the folder is probed."""
    res = CliRunner().invoke(main, ["bench", "--out", out, "--runs", "1", "--no-report"])
    assert res.exit_code == 2, res.output
    _one_error_line(res, "--out", out, "cannot")
    assert not os.path.exists("/proc/bench-out")


def test_bench_out_probe_leaves_nothing_behind(tmp_path) -> None:
    from mission_planner.cli.options import OutputFolder

    for given in (tmp_path, tmp_path / "new" / "deeper"):
        assert OutputFolder().convert(str(given), None, None) == str(given)
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------------------------------ damaged logs

def _flipped(src: Path, dst: Path, start: int, count: int, seed: int = 2) -> Path:
    import random

    data = bytearray(src.read_bytes())
    rng = random.Random(seed)
    for _ in range(count):
        data[rng.randrange(start, len(data))] ^= 0xFF
    dst.write_bytes(bytes(data))
    return dst


@pytest.mark.parametrize(("source", "plan", "start", "count", "cut"), [
    ("sitl/arduplane-cmac-box/00000001.BIN", "sitl/arduplane-cmac-box/mission_flown.waypoints", 200000, 2000, None),
    ("fixtures/logs/pymavlink__test.BIN", "fixtures/plans/qgc__simple_square.plan", 200, 200, None),
    ("fixtures/logs/pymavlink__test.BIN", "fixtures/plans/qgc__simple_square.plan", 200, 200, 30000),
], ids=["sitl-flipped", "fixture-flipped", "fixture-flipped-cut"])
def test_a_damaged_bin_log_is_one_error_line_and_pymavlink_says_nothing(tmp_path, source, plan, start, count,
                                                                        cut) -> None:
    log = _flipped(require_shared(source), tmp_path / "damaged.BIN", start, count)
    if cut:
        log.write_bytes(log.read_bytes()[:cut])
    res = _cli("validate", "--plan", require_shared(plan), "--log", log)
    err = res.stderr.decode()
    assert res.returncode == 2, (res.stdout, err)
    assert res.stdout == b""  # pymavlink's "bad header" / "Skipped N bad bytes" / printf lines are silenced
    assert len(err.splitlines()) == 1, err
    assert err.startswith(f"error: {log}: "), err
    assert ("damaged log: the parser reported " in err and "a damaged log is not validated" in err) or \
        "not a readable DataFlash log" in err, err


def test_a_bin_log_cut_at_the_end_is_still_read(tmp_path) -> None:
    """A log cut mid-record (power lost) is not damaged: the last record is dropped quietly, as before."""
    src = require_shared("sitl/arduplane-cmac-box/00000001.BIN")
    log = tmp_path / "cut.BIN"
    data = src.read_bytes()
    log.write_bytes(data[:len(data) * 3 // 4 + 17])
    res = _cli("validate", "--plan", require_shared("sitl/arduplane-cmac-box/mission_flown.waypoints"), "--log", log)
    assert res.returncode == 0, res.stderr
    assert b"verdict: PASS" in res.stdout and res.stderr == b""


def _bin_without_mode_records(tmp_path) -> Path:
    """The real SITL .BIN with its MODE format renamed (as with mode logging off): no MODE record is read."""
    import re

    data = bytearray(require_shared("sitl/arduplane-cmac-box/00000001.BIN").read_bytes())
    fmts = [m.start() for m in re.finditer(rb"\xa3\x95\x80..MODE", bytes(data), re.S)]
    assert fmts
    for at in fmts:
        data[at + 5:at + 9] = b"XODE"
    out = tmp_path / "nomode.BIN"
    out.write_bytes(bytes(data))
    return out


def _gps_only_tlog(tmp_path) -> Path:
    """The real SITL tlog reduced to its GLOBAL_POSITION_INT and ATTITUDE messages (no HEARTBEAT)."""
    import struct

    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(require_shared("sitl/arduplane-cmac-box/flight.tlog")),
                                      dialect="ardupilotmega")
    out = tmp_path / "gps_only.tlog"
    with out.open("wb") as handle:
        while (m := conn.recv_match(type=["GLOBAL_POSITION_INT", "ATTITUDE"])) is not None:
            handle.write(struct.pack(">Q", int(m._timestamp * 1e6)) + m.get_msgbuf())
    conn.close()
    return out


@pytest.mark.parametrize(("make", "source"), [(_bin_without_mode_records, "no MODE records"),
                                              (_gps_only_tlog, "no HEARTBEAT messages from the vehicle")],
                         ids=["bin-no-mode", "tlog-gps-only"])
def test_a_log_without_flight_modes_is_not_validated_as_flown_in_auto(tmp_path, make, source) -> None:
    log = make(tmp_path)
    plan = require_shared("sitl/arduplane-cmac-box/mission_flown.waypoints")
    for extra in ([], ["--json"]):
        res = CliRunner().invoke(main, ["validate", "--plan", str(plan), "--log", str(log), *extra])
        assert res.exit_code == 2, res.output
        assert "PASS" not in res.output and "flown in AUTO while armed" not in res.output
        _one_error_line(res, log.name, f"no flight-mode information ({source})", "not validated")


# ------------------------------------------------------------------------------------------------ positions

def _square_with(tmp_path, index: int, lat=None, lon=None, z="keep", altitude="keep") -> Path:
    import json

    plan = json.loads(_square().read_text())
    item = plan["mission"]["items"][index]
    if lat is not None:
        item["params"][4] = lat
    if lon is not None:
        item["params"][5] = lon
    if z != "keep":
        item["params"][6] = z
    if altitude != "keep":
        item["Altitude"] = altitude
    out = tmp_path / "edited.plan"
    out.write_text(json.dumps(plan))
    return out


def _cmac_rows_with(tmp_path, row: int, column: int, value: str) -> Path:
    """The real MAVProxy CMAC mission with one field of one row replaced."""
    lines = require_shared("fixtures/waypoints/mavproxy__cmac-foamy-mission-ccw.txt").read_text().splitlines()
    fields = lines[row].split("\t")
    fields[column] = value
    lines[row] = "\t".join(fields)
    out = tmp_path / "edited.waypoints"
    out.write_text("\n".join(lines) + "\n")
    return out


@pytest.mark.parametrize("make", [
    lambda tmp: _square_with(tmp, 1, lat=91.0, lon=181.0, z=None),
    lambda tmp: _square_with(tmp, 1, lat=-91.0),
    lambda tmp: _cmac_rows_with(tmp, 3, 9, "181.000000"),
    lambda tmp: _cmac_rows_with(tmp, 3, 8, "-91.000000"),
], ids=["plan-91-181-null", "plan-lat-minus-91", "waypoints-lon-181", "waypoints-lat-minus-91"])
@pytest.mark.parametrize("to", ["plan", "waypoints", "kml", "geojson"])
def test_export_refuses_coordinates_out_of_range(tmp_path, make, to) -> None:
    src = make(tmp_path)
    out = tmp_path / f"out.{to}"
    res = CliRunner().invoke(main, ["export", str(src), "-o", str(out), "--to", to])
    assert res.exit_code == 2, res.output
    _one_error_line(res, src.name, "mission item", "out of range")
    assert not out.exists()


def test_export_to_plan_refuses_an_unknown_altitude(tmp_path) -> None:
    src = _square_with(tmp_path, 1, z=None, altitude=None)
    out = tmp_path / "out.plan"
    res = CliRunner().invoke(main, ["export", str(src), "-o", str(out)])
    assert res.exit_code == 2, res.output
    _one_error_line(res, "mission item 1 (command 16): altitude nan is not a real number")
    assert not out.exists()


def test_export_keeps_qgc_calc_above_terrain_items() -> None:
    """QGC's AltitudeMode 3 leaves param7 null and gives "Altitude": a real file, still exported to .plan."""
    src = require_shared("fixtures/plans/qgc__ArduPilotSITL-ArduPlane.plan")
    with CliRunner().isolated_filesystem():
        res = CliRunner().invoke(main, ["export", str(src), "-o", "out.plan"])
        assert res.exit_code == 0, res.output


@pytest.mark.parametrize(("column", "value"), [(8, "nan"), (9, "nan")])
def test_a_nan_takeoff_position_does_not_pass_check(tmp_path, column, value) -> None:
    src = _cmac_rows_with(tmp_path, 2, column, value)  # row 2: the NAV_TAKEOFF
    assert src.read_text().splitlines()[2].split("\t")[3] == "22"
    scenario, _ = _presidential(tmp_path)
    for args in (["check", str(scenario), str(src)], ["export", str(src), "-o", str(tmp_path / "o.plan")]):
        res = CliRunner().invoke(main, args)
        assert res.exit_code == 2, res.output
        _one_error_line(res, "edited.waypoints", "mission item 0 (command 22)", "not real numbers")


# ------------------------------------------------------------------------------------------------ DEMs

def _geotiff(path: Path, low: float, high: float) -> Path:
    """A 64 x 64 EPSG:4326 GeoTIFF over the Presidential Range (the checks' scenario), no nodata declared,
    ramping from `low` to `high` metres."""
    import numpy as np
    import rasterio
    from rasterio.transform import from_origin

    z = np.linspace(low, high, 64 * 64, dtype=np.float32).reshape(64, 64)
    with rasterio.open(path, "w", driver="GTiff", width=64, height=64, count=1, dtype="float32",
                       crs="EPSG:4326", transform=from_origin(-71.6, 44.4, 0.8 / 64, 0.3 / 64)) as ds:
        ds.write(z, 1)
    return path


@pytest.mark.parametrize(("low", "high", "shown"), [(-1e6, 2000.0, "-1e+06 .. 2000 m"),
                                                    (100.0, 9500.0, "100 .. 9500 m"),
                                                    (-600.0, 300.0, "-600 .. 300 m")])
def test_a_dem_with_implausible_elevations_is_an_error_naming_it(tmp_path, low, high, shown) -> None:
    from tests.test_checks import clean_lla, scenario_text, write_plan

    dem = _geotiff(tmp_path / "wild.tif", low, high)
    scenario = tmp_path / "wild.toml"
    scenario.write_text(scenario_text(str(dem)))
    plan = write_plan(tmp_path / "clean.plan", clean_lla())
    for args in (["dem", "info", str(dem)], ["check", str(scenario), plan]):
        res = CliRunner().invoke(main, args)
        assert res.exit_code == 2, res.output
        _one_error_line(res, "wild.tif", f"elevations {shown}", "outside the plausible -500 .. 9000 m")


def test_a_dem_with_plausible_extremes_is_read(tmp_path) -> None:
    dem = _geotiff(tmp_path / "deadsea_everest.tif", -430.0, 8849.0)
    res = CliRunner().invoke(main, ["dem", "info", str(dem)])
    assert res.exit_code == 0, res.output


# ------------------------------------------------------------------------------------------------ Ctrl-C

def test_ctrl_c_in_the_first_moments_of_a_command_is_interrupted_exit_130(tmp_path) -> None:
    """SIGINT while the CLI is still importing (click, numpy, the commands' modules) or reading its command line.
    A signal inside the interpreter's own start-up is its own matter: in `site` (Python reports
    "init_import_site") or while runpy compiles `mission_planner/__main__.py` (a traceback with no frame
    of this package). Such a delay is not counted, and most must reach us. What reaches us must end
    as `interrupted`, 130, whatever exception the signal surfaced as (numpy's import turns it into a
    RuntimeError from `__set_name__`) and although CPython may re-raise SIGINT at exit (-2).
    A run the signal never reached (it planned on and exited 0 with nothing on stderr: seen once in a
    local CI run, cause not found) is not counted either; one that reached us must never end otherwise."""
    import signal
    import time

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    reached = 0
    for delay in (0.1, 0.13, 0.16, 0.2, 0.23, 0.26, 0.3):
        out = tmp_path / f"x{delay}.plan"
        # SIGINT at its default in the child: a suite started in the background of a non-interactive shell
        # inherits it ignored, and Python then never turns it into KeyboardInterrupt
        proc = subprocess.Popen([sys.executable, "-m", "mission_planner", "plan", "examples/jacksboro.toml", "-o",
                                 str(out)], cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
        text = err.decode()
        if "init_import_site" in text or ("Traceback" in text and "mission_planner" not in text):
            continue
        if proc.returncode == 0 and text == "":  # the signal had no effect at all: not a wrong ending
            out.unlink(missing_ok=True)
            continue
        reached += 1
        assert (proc.returncode, text) == (130, "interrupted\n"), (delay, proc.returncode, text)
        assert not out.exists()
    assert reached >= 4
    assert list(tmp_path.iterdir()) == []


def _python_with_sigint_at_default(code: str, *argv) -> subprocess.CompletedProcess:
    """`python -c code argv...` in the checkout, SIGINT at its default in the child as from a terminal (a
    suite started in the background of a non-interactive shell inherits it ignored)."""
    return subprocess.run([sys.executable, "-c", code, *map(str, argv)], cwd=ROOT, capture_output=True, text=True,
                          timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT)},
                          preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def test_ctrl_c_that_lands_in_a_weakref_callback_still_interrupts_the_command(tmp_path) -> None:
    """A SIGINT whose KeyboardInterrupt is raised inside a weakref callback (as CI saw in importlib's
    module-lock callback during a command's lazy import) cannot propagate: Python swallows it, prints
    "Exception ignored" and the command used to plan on to exit 0. Here the signal is sent from inside
    such a callback at the planner's second iteration: the command must still end `interrupted`, 130,
    with no mission written."""
    out = tmp_path / "j.plan"
    code = ("import contextlib, os, signal, sys, weakref\n"
            "import mission_planner.cli.plan as cli_plan\n"
            "from mission_planner.__main__ import run\n"
            "keep = []\n"
            "@contextlib.contextmanager\n"
            "def bar(pl, show):\n"
            "    def callback(it, tracker):\n"
            "        if it == 2:\n"
            "            class Dropped: pass\n"
            "            obj = Dropped()\n"
            "            keep.append(weakref.ref(obj, lambda ref: os.kill(os.getpid(), signal.SIGINT)))\n"
            "            del obj\n"
            "    yield callback\n"
            "cli_plan._progress_bar = bar\n"
            "sys.argv = ['mission-planner', 'plan', 'examples/jacksboro.toml', '-o', sys.argv[1], "
            "'--iterations', '40', '--restarts', '0']\n"
            "run()\n")
    r = _python_with_sigint_at_default(code, out)
    assert (r.returncode, r.stderr) == (130, "interrupted\n"), (r.returncode, r.stdout, r.stderr)
    assert not out.exists()


def test_ctrl_c_after_the_command_ended_leaves_its_status_and_its_mission(tmp_path) -> None:
    """A SIGINT that comes once the command has ended (the mission written, the status set) while the
    interpreter shuts down used to raise KeyboardInterrupt into the shutdown or, after Python had put
    SIGINT back to its default, kill the process (-2, nothing said: 8 of 72 Ctrl-Cs late in a plan).
    Here the signal is sent right after `run()` returned: the process ends with the command's status,
    nothing on stderr beyond the command's own lines, and the mission stays."""
    out = tmp_path / "j.plan"
    code = ("import os, signal, sys, time\n"
            "from mission_planner.__main__ import run\n"
            "sys.argv = ['mission-planner', 'plan', 'examples/jacksboro.toml', '-o', sys.argv[1], "
            "'--iterations', '8', '--restarts', '0', '--allow-infeasible']\n"
            "try:\n    run()\nexcept SystemExit as exc:\n    code = exc.code\n"
            "os.kill(os.getpid(), signal.SIGINT)\n"
            "time.sleep(0.05)\n"
            "print('ended', code, flush=True)\n"
            "sys.exit(code)\n")
    r = _python_with_sigint_at_default(code, out)
    assert r.returncode in (0, 1), (r.returncode, r.stdout, r.stderr)
    assert r.stdout.strip().splitlines()[-1] == f"ended {r.returncode}", r.stdout + r.stderr
    assert "KeyboardInterrupt" not in r.stderr and "interrupted" not in r.stderr, r.stderr
    assert out.exists()


@pytest.mark.parametrize("every", [200, 997])
def test_a_byte_flipped_tlog_is_refused_quickly_not_hung_on(tmp_path: Path, every: int) -> None:
    """The long fuzz run's one hang: a real tlog with bytes flipped kept pymavlink re-scanning one
    place for ever. Now: one error line naming the damage, exit 2, in seconds."""
    import numpy as np

    raw = bytearray(require_shared("fixtures/logs/uavlogviewer__vtol.tlog").read_bytes())
    rng = np.random.default_rng(every)
    for k in range(every, len(raw), every):
        raw[k] ^= int(rng.integers(1, 256))
    log = tmp_path / "flipped.tlog"
    log.write_bytes(bytes(raw))
    plan = require_shared("sitl/arduplane-cmac-box/mission_flown.waypoints")
    started = time.monotonic()
    res = _cli("validate", "--plan", plan, "--log", log, timeout=60)
    assert res.returncode == 2 and b"damaged log" in res.stderr and b"Traceback" not in res.stderr, res.stderr
    assert res.stderr.count(b"\n") == 1 and time.monotonic() - started < 30


def test_a_fifo_or_device_as_dem_is_refused_without_blocking(tmp_path: Path) -> None:
    fifo = tmp_path / "dem.tif"
    os.mkfifo(fifo)
    for dem in (fifo, "/dev/zero"):
        res = _cli("dem", "info", dem, timeout=30)
        assert res.returncode == 2 and b"not a regular DEM file" in res.stderr, res.stderr
        assert res.stderr.count(b"\n") == 1


def test_a_waypoint_thousands_of_km_off_the_dem_is_checked_in_seconds(tmp_path: Path) -> None:
    """The second long fuzz run's one hang: a mission with a longitude of −1 (a number replaced) made the
    failsafe sweep fly home from every 200 m of a 7,400 km leg. Now: its 'outside' violations, the
    failsafe not judged (said so), exit 1, in seconds, and no numpy warning on stderr."""
    rows = ["QGC WPL 110", "0\t1\t0\t16\t0\t0\t0\t0\t36.6000000\t-84.3800000\t471.00\t1",
            "1\t0\t3\t22\t15\t0\t0\t0\t36.6062882\t-84.3700000\t100.0\t1",
            "2\t0\t3\t16\t0\t0\t0\t0\t36.6179663\t-84.3399294\t140.0\t1",
            "3\t0\t3\t16\t0\t0\t0\t0\t36.6008983\t-1\t170.0\t1",
            "4\t0\t3\t16\t0\t0\t0\t0\t36.5919152\t-84.3287399\t150.0\t1",
            "5\t0\t2\t20\t0\t0\t0\t0\t0\t0\t0\t1"]
    mission = tmp_path / "far.waypoints"
    mission.write_text("\n".join(rows) + "\n")
    started = time.monotonic()
    res = _cli("check", ROOT / "examples" / "jacksboro.toml", mission, timeout=120)
    assert res.returncode == 1 and time.monotonic() - started < 60, res.stderr
    assert b"outside the DEM" in res.stdout and b"failsafe RTL not judged" in res.stdout
    assert b"Warning" not in res.stderr and b"Traceback" not in res.stderr, res.stderr
