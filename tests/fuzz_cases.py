"""Fuzz cases for the CLI, shared by tests/test_fuzz_cli.py (a fast slice under hypothesis) and
benchmarks/fuzz_cli.py (a long run in subprocesses with a per-case timeout).

A case is (family, argv, files): `files` maps names to the bytes to write in a fresh folder first; argv may name
them as "{tmp}/NAME". Every case is drawn from a `random.Random`, so hypothesis drives it through
`st.randoms()` and the long run through a seeded generator. The families:

- options: one command (every one the click group has, walked) with some of its options given values drawn
  from the option's type and beyond it (out of range, huge, negative, NaN, ±inf, empty, garbage, a folder).
- bytes: a real input file (mission, scenario, log, DEM) with bytes flipped.
- truncated: a real input file cut short.
- json-keys: a real .plan with a key deleted, duplicated or its value replaced by another JSON type.
- toml-keys: a real scenario with a line deleted or duplicated, or a key's value replaced by another type.
- numbers: numbers in a real mission or scenario replaced by huge, negative, NaN, inf, -0 or 1e400.
"""

from __future__ import annotations

import json
import random
import re
from pathlib import Path

import click

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
FAMILIES = ("options", "bytes", "truncated", "json-keys", "toml-keys", "numbers")

# Commands that start a simulator, a network download or a long sweep whatever their options: their option
# parsing is fuzzed only with a value that click itself refuses (so nothing starts), see `_option_case`.
STARTS_SOMETHING = {"fly", "bench", "dem fetch", "dem mosaic"}
NEEDS_LINK = {"upload", "download", "clear"}  # given a dead local link and short timeouts
DEAD_LINK = ["--connect", "udpout:127.0.0.1:9", "--heartbeat-timeout", "0.2", "--timeout", "1"]
SMALL_PLAN = ["--iterations", "2", "--particles", "6", "--waypoints", "3", "--restarts", "0"]


def scenario_text() -> str:
    """The checks' Presidential Range scenario over the real N44W072.hgt (tests/test_checks.py)."""
    from tests.test_checks import scenario_text as text

    return text(str(SHARED / "dems" / "N44W072.hgt"))


def clean_plan_text() -> str:
    from tests.test_checks import clean_lla, plan_json

    lla = clean_lla()
    home = (lla[0][0], lla[0][1], 500.0)
    return json.dumps(plan_json(home, [(16, 0, la, lo, al) for la, lo, al in lla]), indent=2)


def _files(pattern: str) -> list[Path]:
    return sorted(p for p in SHARED.glob(pattern) if p.is_file() and p.suffix != ".md")


def sources() -> dict[str, list[Path]]:
    """The real inputs, by kind."""
    return {
        "plan": _files("fixtures/plans/*.plan"),
        "waypoints": _files("fixtures/waypoints/*.txt") + _files("sitl/*/*.waypoints"),
        "scenario": sorted((ROOT / "examples").glob("*.toml")),
        "log": _files("fixtures/logs/*") + [SHARED / "sitl/arduplane-cmac-box/00000001.BIN"],
        "dem": [SHARED / "dems/N44W072.hgt", SHARED / "dems/fortworth_3arcsec_pysheds.tif",
                SHARED / "dems/saotome_srtm3_dted1_bbonenfant.dt1"],
    }


def commands(group: click.Group | None = None, prefix: str = "") -> dict[str, click.Command]:
    """Every leaf command of the CLI by its full name ("dem info")."""
    if group is None:
        from mission_planner.cli import main as group
    out = {}
    for name, command in sorted(group.commands.items()):
        if isinstance(command, click.Group):
            out.update(commands(command, f"{prefix}{name} "))
        else:
            out[f"{prefix}{name}"] = command
    return out


# ------------------------------------------------------------------------------------------------ values
_NASTY = ["nan", "-nan", "inf", "-inf", "1e400", "-1e400", "1e308", "-0", "0", "-1", "99999999999999999999",
          "0x10", "1_000", " 5", "", "\x01", "é", "--", "-", "a" * 300, "../../..", "/dev/zero", "/proc"]


def option_value(rnd: random.Random, param: click.Parameter) -> str:
    kind = param.type
    if isinstance(kind, click.Choice):
        return rnd.choice([*map(str, kind.choices), rnd.choice(_NASTY), str(rnd.choice(kind.choices)).upper()])
    if isinstance(kind, (click.types.IntParamType, click.types.FloatParamType)):
        lo, hi = getattr(kind, "min", None), getattr(kind, "max", None)
        picks = list(_NASTY)
        for bound in (lo, hi):
            if bound is not None:
                picks += [str(bound), str(bound - 1), str(bound + 1), repr(bound * 10 + 1)]
        if lo is not None and hi is not None:
            picks.append(str(rnd.uniform(float(lo), float(hi))) if isinstance(kind, click.types.FloatParamType)
                         else str(rnd.randint(int(lo), int(min(hi, lo + 1000)))))
        return rnd.choice(picks)
    if isinstance(kind, click.Path):
        return rnd.choice(["{tmp}", "{tmp}/missing/x", "{tmp}/out.plan", "/dev/null", "/dev/full", "/proc/x",
                           "{tmp}/" + "n" * 300, "{tmp}/out.kml/", "/"])
    return rnd.choice(_NASTY + ["w=0.5", "k=v", "=", "a=b=c", "tcp:[::1]:1", "udpin:0.0.0.0:99999"])


# ------------------------------------------------------------------------------------------------ mutations
def flip_bytes(rnd: random.Random, data: bytes) -> bytes:
    out = bytearray(data)
    for _ in range(rnd.choice([1, 3, 20, max(1, len(out) // 200)])):
        if out:
            out[rnd.randrange(len(out))] ^= rnd.choice([0xFF, 0x80, 0x01, rnd.randrange(1, 256)])
    return bytes(out)


def truncate(rnd: random.Random, data: bytes) -> bytes:
    return data[:rnd.choice([0, 1, 16, rnd.randrange(max(1, len(data))), len(data) - 1])]


_REPLACEMENTS = ["1e400", "-1e400", "NaN", "nan", "Infinity", "-Infinity", "inf", "-inf", "1e308", "-1e308",
                 "-0", "-1", "-999999", "99999999999999999999999", "0", "null", "true", '"x"', "[]", "{}"]


def replace_numbers(rnd: random.Random, text: str) -> str:
    spans = [m.span() for m in re.finditer(r"(?<![\w.])-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?(?![\w.])", text)]
    if not spans:
        return text
    for a, b in sorted(rnd.sample(spans, min(len(spans), rnd.choice([1, 2, 5]))), reverse=True):
        text = text[:a] + rnd.choice(_REPLACEMENTS) + text[b:]
    return text


def mutate_json(rnd: random.Random, text: str) -> str:
    try:
        data = json.loads(text)
    except ValueError:
        return text
    nodes = []

    def walk(node):
        if isinstance(node, dict):
            nodes.append(node)
            for v in node.values():
                walk(v)
        elif isinstance(node, list):
            nodes.append(node)
            for v in node:
                walk(v)

    walk(data)
    node = rnd.choice(nodes)
    how = rnd.choice(["delete", "retype", "duplicate"])
    if isinstance(node, dict) and node:
        key = rnd.choice(list(node))
        if how == "delete":
            del node[key]
        elif how == "retype":
            node[key] = rnd.choice([None, "x", -1, 1e300, [], {}, True, [None] * 7])
        else:  # a key twice in one object (JSON allows it; the last wins in Python)
            out = json.dumps(data)
            token = json.dumps(key) + ":"
            at = out.find(token)
            return out if at < 0 else out[:at] + token + ' "dup", ' + out[at:]
    elif isinstance(node, list) and node:
        k = rnd.randrange(len(node))
        if how == "delete":
            del node[k]
        elif how == "retype":
            node[k] = rnd.choice([None, "x", -1, 1e300, [], {}, True])
        else:
            node.insert(k, node[k])
    return json.dumps(data)


def mutate_toml(rnd: random.Random, text: str) -> str:
    lines = text.splitlines()
    keyed = [i for i, line in enumerate(lines) if "=" in line and not line.lstrip().startswith("#")]
    if not keyed:
        return text
    i = rnd.choice(keyed)
    how = rnd.choice(["delete", "duplicate", "retype", "table"])
    if how == "delete":
        del lines[i]
    elif how == "duplicate":
        lines.insert(i, lines[i])
    elif how == "retype":
        key = lines[i].split("=", 1)[0]
        value = rnd.choice(["nan", "inf", "-inf", "1e400", "-1", '"x"', "[]", "{}", "true", "[[1]]"])
        lines[i] = f"{key}= {value}"
    else:
        tables = [j for j, line in enumerate(lines) if line.startswith("[")]
        if tables:
            lines.insert(rnd.choice(tables), lines[rnd.choice(tables)])  # a table twice
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------------ cases
def _input_case(rnd: random.Random, family: str) -> tuple[list[str], dict[str, bytes]]:
    src = sources()
    kinds = {"bytes": ["plan", "waypoints", "scenario", "log", "dem"], "truncated": ["plan", "waypoints", "scenario",
                                                                                     "log", "dem"],
             "json-keys": ["plan"], "toml-keys": ["scenario"], "numbers": ["plan", "waypoints", "scenario"]}[family]
    kind = rnd.choice(kinds)
    path = rnd.choice(src[kind])
    data = path.read_bytes()
    if kind == "scenario" and rnd.random() < 0.5:
        data = scenario_text().encode()  # the one over a real DEM file, relative paths resolved
    if family == "bytes":
        data = flip_bytes(rnd, data)
    elif family == "truncated":
        data = truncate(rnd, data)
    elif family == "json-keys":
        data = mutate_json(rnd, data.decode("utf-8", "replace")).encode()
    elif family == "toml-keys":
        data = mutate_toml(rnd, data.decode("utf-8", "replace")).encode()
    else:
        data = replace_numbers(rnd, data.decode("utf-8", "replace")).encode()
    files = {"clean.plan": clean_plan_text().encode(), "pres.toml": scenario_text().encode()}
    name = {"plan": "in.plan", "waypoints": "in.waypoints", "scenario": "in.toml", "log": "in" + path.suffix,
            "dem": "in" + path.suffix}[kind]
    files[name] = data
    given = "{tmp}/" + name
    if kind in ("plan", "waypoints"):
        argv = rnd.choice([["export", given, "-o", "{tmp}/out." + rnd.choice(["plan", "waypoints", "kml", "geojson"])],
                           ["check", "{tmp}/pres.toml", given],
                           ["upload", given, *DEAD_LINK],
                           ["validate", "--plan", given, "--log",
                            str(SHARED / "sitl/arduplane-cmac-box/00000001.BIN")]])
    elif kind == "scenario":
        argv = rnd.choice([["plan", given, "-o", "{tmp}/out.plan", *SMALL_PLAN],
                           ["check", given, "{tmp}/clean.plan"],
                           ["export", "{tmp}/clean.plan", "-o", "{tmp}/out.kml", "--scenario", given]])
    elif kind == "log":
        argv = ["validate", "--plan", str(SHARED / "sitl/arduplane-cmac-box/mission_flown.waypoints"), "--log", given]
    else:
        argv = rnd.choice([["dem", "info", given], ["elevation", "--dem", given, "44.27,-71.5"]])
    return argv, files


def _base_args(name: str) -> list[str]:
    """Arguments that make `name` run on real inputs; options drawn after them override what they give."""
    sq = str(SHARED / "fixtures/plans/qgc__simple_square.plan")
    return {
        "check": ["{tmp}/pres.toml", "{tmp}/clean.plan"],
        "profile": ["{tmp}/pres.toml", "{tmp}/clean.plan", "-o", "{tmp}/p.png"],
        "show": ["{tmp}/pres.toml", "{tmp}/clean.plan", "-o", "{tmp}/s.png"],
        "export": [sq, "-o", "{tmp}/out.kml"],
        "plan": ["{tmp}/pres.toml", "-o", "{tmp}/out.plan", *SMALL_PLAN],
        "validate": ["--plan", str(SHARED / "sitl/arduplane-cmac-box/mission_flown.waypoints"), "--log",
                     str(SHARED / "sitl/arduplane-cmac-box/00000001.BIN")],
        "upload": [sq, *DEAD_LINK],
        "download": ["-o", "{tmp}/down.plan", *DEAD_LINK],
        "clear": DEAD_LINK,
        "dem info": [str(SHARED / "dems/N44W072.hgt")],
        "dem clip": [str(SHARED / "dems/N44W072.hgt"), "--bbox", "-71.6,44.2,-71.4,44.3", "-o", "{tmp}/c.tif"],
        "elevation": ["--dem", str(SHARED / "dems/N44W072.hgt"), "44.27,-71.5"],
    }.get(name, [])


_SLOW = {"--iterations", "--particles", "--waypoints", "--divisions", "--timeout", "--heartbeat-timeout",
         "--runs", "--jobs", "--max-iterations", "--speedup", "--arm-timeout", "--connect", "--sitl", "--via"}


def _option_case(rnd: random.Random) -> tuple[list[str], dict[str, bytes]]:
    table = commands()
    name = rnd.choice(sorted(table))
    command = table[name]
    options = [p for p in command.params if isinstance(p, click.Option) and not p.hidden]
    argv = [*name.split(), *_base_args(name)]
    starts = name in STARTS_SOMETHING
    for param in rnd.sample(options, min(len(options), rnd.choice([1, 1, 2, 3]))):
        opt = max(param.opts, key=len)
        if param.is_flag:
            argv.append(rnd.choice(param.opts + param.secondary_opts))
            continue
        value = option_value(rnd, param)
        if starts or opt in _SLOW:
            # what would start a simulator, a download or a long run is fuzzed only where click refuses it
            value = rnd.choice(["nan", "inf", "-1", "1e400", "", "x"]) if not isinstance(param.type, (
                click.Choice, click.Path)) else ("NOT-A-CHOICE" if isinstance(param.type, click.Choice) else "/")
            if isinstance(param.type, click.types.StringParamType):
                continue
        argv += [opt, value]
    if starts and len(argv) == len(name.split()):
        argv.append("--no-such-option")
    return argv, {"clean.plan": clean_plan_text().encode(), "pres.toml": scenario_text().encode()}


def draw_case(rnd: random.Random, family: str | None = None) -> tuple[str, list[str], dict[str, bytes]]:
    family = family or rnd.choice(FAMILIES)
    argv, files = _option_case(rnd) if family == "options" else _input_case(rnd, family)
    return family, argv, files


def materialise(argv: list[str], files: dict[str, bytes], tmp: Path) -> list[str]:
    for name, data in files.items():
        (tmp / name).write_bytes(data)
    return [a.replace("{tmp}", str(tmp)) for a in argv]


def problems(code: int | None, stdout: str, stderr: str) -> list[str]:
    """What is wrong with one run's outcome: an exit status other than 0, 1, 2, 3 (or 130 for a Ctrl-C), a
    traceback, more than one `error:` line, or an exit 2 whose stderr does not end in one."""
    out = []
    if code not in (0, 1, 2, 3):
        out.append(f"exit status {code}")
    if "Traceback (most recent call last)" in stdout + stderr:
        out.append("traceback")
    errors = [line for line in stderr.splitlines() if line.startswith("error:")]
    if len(errors) > 1:
        out.append(f"{len(errors)} error lines")
    if code == 2 and not (stderr.strip().splitlines() or [""])[-1].startswith(("error:", "Usage:")):
        out.append("exit 2 without an error line")
    return out
