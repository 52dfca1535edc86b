"""Property tests: mutated copies of the real fixtures read correctly or fail with MissionFileError.

Never another exception; and whatever reads also writes back (or refuses with MissionFileError).
The `shared_dir` fixture skips these (fails them when CI=true) where ../shared is missing.
"""

from __future__ import annotations

import copy
import json
import math
import os

import pytest
from conftest import SHARED
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mission_planner.errors import MissionFileError
from mission_planner.export import mission_text
from mission_planner.export.qgc_plan import parse_plan
from mission_planner.export.waypoints import parse_waypoints
from mission_planner.mission import Mission, MissionItem

PLANS = sorted((SHARED / "fixtures" / "plans").glob("*.plan")) if SHARED.is_dir() else []
WAYPOINTS = sorted((SHARED / "fixtures" / "waypoints").glob("*.txt")) if SHARED.is_dir() else []
# FUZZ_N=5000 searches harder (about 30 s); the default keeps the suite fast.
SETTINGS = settings(max_examples=int(os.environ.get("FUZZ_N", "150")), deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])

json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(10**20), 10**20) | st.floats(allow_nan=False) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
    max_leaves=8,
)
special_values = st.sampled_from([None, True, 0, -1, 2, 7, 1.5, 1e400, -1e308, 10**30, "", "SimpleItem",
                                  "ComplexItem", [], {}, [0, 0], [0, 0, 0], [None] * 7])


def _paths(node, prefix=()):
    """Every (path, value) in a JSON tree, the root included."""
    yield prefix, node
    if isinstance(node, dict):
        for key, value in node.items():
            yield from _paths(value, (*prefix, key))
    elif isinstance(node, list):
        for k, value in enumerate(node):
            yield from _paths(value, (*prefix, k))


@st.composite
def mutated_plan(draw):
    path = draw(st.sampled_from(PLANS))
    root = json.loads(path.read_text())
    for _ in range(draw(st.integers(1, 3))):
        nodes = list(_paths(root))
        where, _ = draw(st.sampled_from(nodes))
        action = draw(st.sampled_from(["replace", "delete", "duplicate"]))
        if not where:
            continue
        parent = root
        for key in where[:-1]:
            parent = parent[key]
        last = where[-1]
        if action == "replace":
            parent[last] = copy.deepcopy(draw(special_values | json_values))
        elif action == "delete":
            del parent[last]
        elif isinstance(parent, list):
            parent.insert(last, copy.deepcopy(parent[last]))
    return path.name, root


def _check_simple_items(mission: Mission, root: dict) -> None:
    """A successful read carries every SimpleItem of the JSON as it is there."""
    simple = [o for o in root["mission"]["items"] if o["type"] == "SimpleItem"]
    assert len(mission.items) == len(simple)
    for item, obj in zip(mission.items, simple, strict=True):
        assert isinstance(item, MissionItem)
        assert (item.command, item.frame, item.autocontinue) == (obj["command"], obj["frame"], obj["autoContinue"])
        for k, (got, want) in enumerate(zip(item.params7(), obj["params"], strict=True)):
            if want is None:
                assert got is None or (k >= 4 and math.isnan(got))
            else:
                assert got == float(want)


def _writes_or_refuses(mission: Mission) -> None:
    for fmt in ("plan", "waypoints", "geojson", "kml"):
        try:
            text = mission_text(mission, fmt)
        except MissionFileError:
            continue
        if fmt == "plan":
            assert mission_text(parse_plan(text), "plan") == text
        elif fmt == "waypoints":
            assert mission_text(parse_waypoints(text), "waypoints") == text


@SETTINGS
@given(mutated_plan())
def test_mutated_plans(shared_dir, case) -> None:
    name, root = case
    try:
        mission = parse_plan(json.dumps(root), name)
    except MissionFileError as exc:
        assert str(exc).startswith(f"{name}: ")
        return
    _check_simple_items(mission, root)
    _writes_or_refuses(mission)


@st.composite
def mutated_text(draw, paths):
    path = draw(st.sampled_from(paths))
    text = path.read_text()
    for _ in range(draw(st.integers(1, 3))):
        if not text:
            break
        at = draw(st.integers(0, len(text) - 1))
        span = draw(st.integers(0, 12))
        insert = draw(st.text(alphabet=st.sampled_from(list('{}[]",:0123456789.-e \t\nnaQGCWPL\x00\xff')),
                              max_size=6))
        text = text[:at] + insert + text[at + span:]
    return path.name, text


@SETTINGS
@given(st.data())
def test_mutated_text_of_every_fixture(shared_dir, data) -> None:
    name, text = data.draw(mutated_text(PLANS + WAYPOINTS))
    parse = parse_waypoints if name.endswith(".txt") else parse_plan
    try:
        mission = parse(text, name)
    except MissionFileError as exc:
        assert str(exc).startswith(f"{name}: ")
        return
    assert isinstance(mission, Mission)
    _writes_or_refuses(mission)


@SETTINGS
@given(st.data())
def test_mutated_waypoint_fields(shared_dir, data) -> None:
    path = data.draw(st.sampled_from(WAYPOINTS))
    lines = path.read_text().splitlines()
    row = data.draw(st.integers(1, len(lines) - 1))
    fields = lines[row].split("\t")
    col = data.draw(st.integers(0, len(fields) - 1))
    fields[col] = data.draw(st.sampled_from(["", "nan", "-inf", "1e999", "0x10", "1.5", "-1", "300", "99999",
                                             "abc", "1\t2", "2147483648"]) | st.text(max_size=5))
    lines[row] = "\t".join(fields)
    text = "\n".join(lines) + "\n"
    try:
        mission = parse_waypoints(text, path.name)
    except MissionFileError as exc:
        assert str(exc).startswith(f"{path.name}: line ")
        return
    rows = [ln for ln in lines[1:] if ln.strip() and not ln.strip().startswith("#")]
    held = len(mission.items) + len(mission.fence) + len(mission.rally) + (mission.home is not None)
    assert held == len(rows)
    _writes_or_refuses(mission)


@pytest.mark.parametrize("value", [10**400, -(10**400)])
def test_huge_integers_are_a_clear_error(shared_dir, value: int) -> None:
    root = json.loads(PLANS[0].read_text())
    root["mission"]["items"][0]["params"][4] = value
    with pytest.raises(MissionFileError, match=r"params\[4\]: is"):
        parse_plan(json.dumps(root), "x.plan")
