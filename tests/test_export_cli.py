"""`mission-planner export` and atomic writes."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from click.testing import CliRunner
from conftest import require_shared
from test_export_plan import small_mission

from mission_planner.cli import main
from mission_planner.errors import MissionFileError
from mission_planner.export import atomic as atomic_mod
from mission_planner.export import read_mission, write_mission

ROOT = Path(__file__).resolve().parents[1]


def _run(*args: str):
    return CliRunner().invoke(main, ["export", *args])


def test_export_converts_between_formats(tmp_path: Path) -> None:
    plan = write_mission(small_mission(), tmp_path / "m.plan")
    for fmt, suffix in (("waypoints", ".waypoints"), ("geojson", ".geojson"), ("kml", ".kml"), ("plan", ".plan")):
        out = tmp_path / f"out{suffix}"
        result = _run(str(plan), "--to", fmt, "-o", str(out))
        assert result.exit_code == 0, result.output
        assert f"wrote {out}" in result.output and out.stat().st_size > 0
    assert read_mission(tmp_path / "out.waypoints").home == small_mission().home
    assert json.loads((tmp_path / "out.plan").read_text())["mission"]["items"] == \
        json.loads(plan.read_text())["mission"]["items"]


def test_export_defaults_the_output_name(tmp_path: Path) -> None:
    plan = write_mission(small_mission(), tmp_path / "m.plan")
    assert _run(str(plan), "--to", "waypoints").exit_code == 0
    assert (tmp_path / "m.waypoints").read_text().startswith("QGC WPL 110\n")
    assert _run(str(tmp_path / "m.waypoints"), "-o", str(tmp_path / "x.kml")).exit_code == 0
    assert (tmp_path / "x.kml").read_text().startswith("<?xml")


def test_export_threats_from_a_scenario(tmp_path: Path) -> None:
    example = ROOT / "examples" / "jacksboro.toml"
    plan = write_mission(small_mission(), tmp_path / "m.plan")
    result = _run(str(plan), "-o", str(tmp_path / "m.geojson"), "--scenario", str(example))
    assert result.exit_code == 0, result.output
    kinds = [f["properties"]["kind"] for f in json.loads((tmp_path / "m.geojson").read_text())["features"]]
    assert kinds.count("threat") == 3


@pytest.mark.parametrize("make,args,message", [
    (lambda d: d / "absent.plan", ["--to", "kml"], "cannot read"),
    (lambda d: (d / "bad.plan").write_text('{"fileType": "Plan"') and d / "bad.plan", ["--to", "kml"],
     "malformed JSON"),
    (lambda d: write_mission(small_mission(), d / "m.plan"), ["-o", "OUT.docx"], "cannot tell the format"),
    (lambda d: write_mission(small_mission(), d / "m.plan"), [], "give --to FORMAT"),
    (lambda d: write_mission(small_mission(), d / "m.plan"), ["--to", "plan"], "would overwrite the input"),
    (lambda d: require_shared("fixtures/plans/mavsdk__qgroundcontrol_sample_with_survey.plan"),
     ["-o", "OUT.kml"], "with_survey.plan → "),
])
def test_export_user_errors_exit_2(tmp_path: Path, make, args, message: str) -> None:
    source = make(tmp_path)
    args = [a.replace("OUT", str(tmp_path / "out")) for a in args]
    result = CliRunner().invoke(main, ["export", str(source), *args])
    assert result.exit_code == 2, result.output
    assert "error: " in result.output and message in result.output
    assert "Traceback" not in result.output


# ------------------------------------------------------------------------------------------- atomic writes
def test_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path: Path, monkeypatch) -> None:
    target = write_mission(small_mission(), tmp_path / "m.plan")
    before = target.read_bytes()

    def broken_fsync(fd: int) -> None:
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(atomic_mod.os, "fsync", broken_fsync)
    changed = small_mission()
    changed.items.pop()
    with pytest.raises(MissionFileError, match="cannot write: Input/output error"):
        write_mission(changed, target)
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.plan"]


def test_unwritable_mission_leaves_no_file(tmp_path: Path) -> None:
    mission = small_mission()
    mission.items[2].params = (0.0, float("nan"), 0.0, 0.0)  # NaN where ArduPilot refuses it
    with pytest.raises(MissionFileError):
        write_mission(mission, tmp_path / "m.waypoints")
    assert list(tmp_path.iterdir()) == []


def test_replacing_keeps_the_mode_and_missing_folder_is_an_error(tmp_path: Path) -> None:
    target = write_mission(small_mission(), tmp_path / "m.plan")
    os.chmod(target, 0o640)
    write_mission(small_mission(), target)
    assert target.stat().st_mode & 0o777 == 0o640
    with pytest.raises(MissionFileError, match="does not exist"):
        write_mission(small_mission(), tmp_path / "nope" / "m.plan")
