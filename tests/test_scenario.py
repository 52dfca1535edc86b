"""Scenario files (SPEC.md §8): every error names the file, the key and the value, and the CLI exits 2.

A small real GeoTIFF (UTM 33N, 30 m cells, a 400 m hill in the middle of 100 m ground) is written with
rasterio into tmp_path so that the terrain-dependent errors (outside the DEM, inside the terrain,
inside a threat) are quick to provoke.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mission_planner.cli import main
from mission_planner.errors import ScenarioError
from mission_planner.scenario import SCHEMA, load_scenario, scenario_from_dict, schema_text


@pytest.fixture(scope="module")
def hill_dem(tmp_path_factory) -> str:
    rasterio = pytest.importorskip("rasterio")
    from rasterio.transform import from_origin

    yy, xx = np.mgrid[0:200, 0:200]
    z = 100.0 + 300.0 * np.exp(-((xx - 100) ** 2 + (yy - 100) ** 2) / (2 * 15.0 ** 2))
    path = tmp_path_factory.mktemp("dem") / "hill.tif"
    with rasterio.open(path, "w", driver="GTiff", height=200, width=200, count=1, dtype="float32",
                       crs="EPSG:32633", transform=from_origin(500000, 5000000, 30, 30), nodata=-9999) as ds:
        ds.write(z.astype(np.float32), 1)
    return str(path)


@pytest.fixture(scope="module")
def box(hill_dem):
    from mission_planner.terrain import open_dem

    return open_dem(hill_dem).lonlat_bounds()  # west, south, east, north


def base(hill_dem, box) -> dict:
    west, south, east, north = box
    return {
        "terrain": {"dem": hill_dem},
        "start": {"lat": south + 0.01, "lon": west + 0.01, "alt_agl_m": 60},
        "goal": {"lat": north - 0.01, "lon": east - 0.01, "alt_agl_m": 60},
        "vehicle": {"airspeed_ms": 18},
        "planner": {"waypoints": 5},
    }


def error_of(data, path="scen.toml") -> str:
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(data, path)
    return str(info.value)


def test_valid_scenario(hill_dem, box) -> None:
    sc = scenario_from_dict(base(hill_dem, box), "scen.toml")
    assert sc.start[2] == pytest.approx(float(sc.terrain.elevation(*sc.start[:2])) + 60)
    assert sc.vehicle.turn_radius_m == pytest.approx(18 ** 2 / 9.80665)  # tan 45° = 1
    assert sc.planner.waypoints == 5 and sc.threats.shape == (0, 4)


@pytest.mark.parametrize("table, key, value, expect", [
    ("vehicle", "airspeed", 18, ["[vehicle]", "'airspeed'", "did you mean 'airspeed_ms'"]),
    ("planner", "particels", 50, ["[planner]", "'particels'", "did you mean 'particles'"]),
    ("vehicle", "max_bank_deg", "45", ["[vehicle] max_bank_deg", "'45'", "must be a number"]),
    ("planner", "waypoints", 2.5, ["[planner] waypoints", "2.5", "integer"]),
    ("vehicle", "max_bank_deg", 89, ["[vehicle] max_bank_deg", "89", "out of range"]),
    ("vehicle", "airspeed_ms", math.nan, ["[vehicle] airspeed_ms", "nan", "finite"]),
    ("vehicle", "min_clearance_m", math.inf, ["[vehicle] min_clearance_m", "inf", "finite"]),
    ("vehicle", "max_turn_deg", True, ["[vehicle] max_turn_deg", "True", "number"]),
    ("mission", "firmware", "px5", ["[mission] firmware", "'px5'", "ardupilot, px4"]),
    ("start", "lat", 91.0, ["[start] lat", "91", "out of range"]),
])
def test_key_errors_name_file_key_and_value(hill_dem, box, table, key, value, expect) -> None:
    data = base(hill_dem, box)
    data.setdefault(table, {})[key] = value
    msg = error_of(data)
    assert msg.startswith("scen.toml: ")
    for word in expect:
        assert word in msg, (word, msg)


def test_unknown_table_and_missing_pieces(hill_dem, box) -> None:
    data = base(hill_dem, box)
    data["vehicel"] = {}
    assert "unknown table 'vehicel'" in error_of(data) and "did you mean 'vehicle'" in error_of(data)
    for table in ("terrain", "start", "goal"):
        data = base(hill_dem, box)
        del data[table]
        assert f"missing table [{table}]" in error_of(data)
    data = base(hill_dem, box)
    del data["terrain"]["dem"]
    assert "[terrain] missing key 'dem'" in error_of(data)
    data = base(hill_dem, box)
    del data["goal"]["lon"]
    assert "[goal] missing key 'lon'" in error_of(data)
    data = base(hill_dem, box)
    data["start"]["alt_amsl_m"] = 500
    assert "exactly one of alt_agl_m / alt_amsl_m" in error_of(data)
    data = base(hill_dem, box)
    data["vehicle"] = 5
    assert "vehicle = 5" in error_of(data) and "must be a table" in error_of(data)
    data = base(hill_dem, box)
    data["threats"] = [{"lat": box[1] + 0.02, "lon": box[0] + 0.02, "alt_amsl_m": 100}]
    assert "[threats #1] missing key 'radius_m'" in error_of(data)


def test_points_outside_the_dem(hill_dem, box) -> None:
    west, south, east, north = box
    data = base(hill_dem, box)
    data["start"]["lon"] = west - 0.5
    msg = error_of(data)
    assert "[start] lat/lon" in msg and f"{west - 0.5}" in msg and "outside the flight space" in msg
    data = base(hill_dem, box)
    data["goal"]["lat"] = north + 0.2
    assert "[goal] lat/lon" in error_of(data)
    data = base(hill_dem, box)
    data["threats"] = [{"lat": north + 1, "lon": west, "alt_amsl_m": 300, "radius_m": 100}]
    msg = error_of(data)
    assert "[threats #1] lat/lon" in msg and "outside the DEM" in msg and str(north + 1) in msg


def test_points_inside_terrain_or_a_threat(hill_dem, box) -> None:
    west, south, east, north = box
    data = base(hill_dem, box)
    data["start"] = {"lat": (south + north) / 2, "lon": (west + east) / 2, "alt_amsl_m": 250}  # hilltop ~400 m
    msg = error_of(data)
    assert "[start] alt_amsl_m = 250" in msg and "inside the terrain" in msg
    data = base(hill_dem, box)
    g = data["goal"]
    data["threats"] = [{"name": "sam", "lat": g["lat"], "lon": g["lon"], "alt_amsl_m": 160, "radius_m": 500}]
    msg = error_of(data)
    assert "[goal] lies inside threat #1 sam" in msg and "500" in msg


def write(tmp_path, text: str | bytes, name="scen.toml"):
    path = tmp_path / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    return path


def toml_of(hill_dem, box, **changes) -> str:
    west, south, east, north = box
    return f"""
[terrain]
dem = "{hill_dem}"
[start]
lat = {south + 0.01}
lon = {west + 0.01}
alt_agl_m = 60
[goal]
lat = {north - 0.01}
lon = {east - 0.01}
alt_agl_m = 60
[vehicle]
airspeed_ms = 18
max_bank_deg = 45
min_clearance_m = 40
[planner]
waypoints = 5
particles = 20
"""


def test_file_errors(tmp_path, hill_dem, box) -> None:
    with pytest.raises(ScenarioError, match="no such scenario file"):
        load_scenario(tmp_path / "none.toml")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(write(tmp_path, "[terrain\n"))
    with pytest.raises(ScenarioError, match="not UTF-8"):
        load_scenario(write(tmp_path, b"[terrain]\ndem = \"\xff\"\n"))
    with pytest.raises(ScenarioError, match="is a directory"):
        load_scenario(tmp_path)
    sc = load_scenario(write(tmp_path, toml_of(hill_dem, box)))
    assert sc.planner.particles == 20


def test_cli_exits_2_naming_file_key_value(tmp_path, hill_dem, box) -> None:
    text = toml_of(hill_dem, box).replace("max_bank_deg = 45", "max_bank_deg = 99")
    path = write(tmp_path, text)
    r = CliRunner().invoke(main, ["check", str(path), str(tmp_path / "m.plan")])
    assert r.exit_code == 2
    assert f"error: {path}: [vehicle] max_bank_deg = 99: out of range" in r.output


def test_schema_text_lists_every_key() -> None:
    text = schema_text()
    for table, keys in SCHEMA.items():
        for key in keys:
            assert key in text, (table, key)


# --- malformed files never give a traceback ----------------------------------------------------
NUMERIC_KEYS = [("start", "lat"), ("start", "lon"), ("start", "alt_agl_m"), ("goal", "lat"),
                ("vehicle", "airspeed_ms"), ("vehicle", "max_bank_deg"), ("vehicle", "min_clearance_m"),
                ("planner", "waypoints"), ("planner", "particles")]
BAD_VALUES = ['"text"', "true", "[1, 2]", "{ a = 1 }", "nan", "inf", "-inf", "1e308", "-1e308",
              "99999999999999999999999", "1979-05-27", "-1e999"]


def mutate(text: str, kind: str, data) -> str | bytes:
    if kind == "value":
        (table, key), value = data
        lines = text.splitlines()
        current = None
        for k, line in enumerate(lines):
            if line.startswith("["):
                current = line.strip("[]")
            elif current == table and line.startswith(f"{key} ="):
                lines[k] = f"{key} = {value}"
        return "\n".join(lines) + "\n"
    if kind == "drop_table":
        head = f"[{data}]"
        lines, out, skip = text.splitlines(), [], False
        for line in lines:
            if line.startswith("["):
                skip = line == head
            if not skip:
                out.append(line)
        return "\n".join(out) + "\n"
    if kind == "unknown":
        return text.replace("[vehicle]\n", f"[vehicle]\n{data} = 1\n")
    if kind == "bytes":
        pos, junk = data
        raw = text.encode()
        pos = pos % len(raw)
        return raw[:pos] + junk + raw[pos:]
    raise AssertionError(kind)


MUTATIONS = st.one_of(
    st.tuples(st.just("value"), st.tuples(st.sampled_from(NUMERIC_KEYS), st.sampled_from(BAD_VALUES))),
    st.tuples(st.just("drop_table"), st.sampled_from(["terrain", "start", "goal"])),
    st.tuples(st.just("unknown"), st.sampled_from(["airspeed", "bank", "xyz", "max_climb", "MIN_CLEARANCE_M"])),
    st.tuples(st.just("bytes"), st.tuples(st.integers(0, 10_000),
                                          st.sampled_from([b"\xff", b"\xc3\x28", b"\xed\xa0\x80", b"\x80\x80"]))),
)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(mutation=MUTATIONS)
def test_mutated_files_exit_2_with_a_message(tmp_path, hill_dem, box, mutation) -> None:
    text = mutate(toml_of(hill_dem, box), *mutation)
    path = write(tmp_path, text, "mutated.toml")
    r = CliRunner().invoke(main, ["check", str(path), str(tmp_path / "m.plan")])
    assert r.exit_code == 2, (mutation, r.output)
    assert isinstance(r.exception, SystemExit), (mutation, r.exception)
    assert r.output.startswith(f"error: {path}"), (mutation, r.output)
    assert "Traceback" not in r.output


def test_docs_scenario_md_is_up_to_date() -> None:
    """docs/scenario.md is generated from SCHEMA; regenerate with `python docs/gen_scenario_md.py`."""
    import importlib.util
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    spec = importlib.util.spec_from_file_location("gen_scenario_md", root / "docs" / "gen_scenario_md.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert (root / "docs" / "scenario.md").read_text() == module.render()
