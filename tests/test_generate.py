"""The scenario generator (mission_planner.bench.generate): fresh scenarios from a seed, each with a witness
route the checker passes, the direct line blocked, on the built-in DEM (no ../shared needed) and the
shared ones where present."""

from __future__ import annotations

import numpy as np
import pytest

from mission_planner.bench.generate import THREATS, generate, to_toml


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_generated_scenario_has_a_flyable_witness_and_a_blocked_direct_line(seed):
    from mission_planner.checks import check_route

    gen = generate(seed, dems=["builtin:jacksboro"])
    sc = gen.scenario
    assert THREATS[0] <= len(sc.threats) <= THREATS[1]
    assert 15e3 <= gen.straight_m <= 60e3
    assert check_route(sc, gen.witness).feasible  # a flyable route exists
    # the straight line start -> goal passes through a threat: the planner must go round
    a, b = sc.start, sc.goal
    t = np.linspace(0, 1, 2000)[:, None]
    line = a + t * (b - a)
    inside = np.linalg.norm(line[:, None, :] - sc.threats[None, :, :3], axis=2) < sc.threats[None, :, 3]
    assert inside.any()
    # ceiling just above the witness: flying over the maze is not an option
    assert sc.space.z_max_m - gen.witness[:, 2].max() <= 100.0
    # threats sit on the ground
    ground = sc.terrain.elevation(sc.threats[:, 0], sc.threats[:, 1], strict=False)
    assert np.allclose(sc.threats[:, 2], ground, atol=1.0)


def test_the_same_seed_gives_the_same_scenario_and_another_seed_another(tmp_path):
    from mission_planner.scenario import load_scenario

    a, b, c = (generate(s, dems=["builtin:jacksboro"]) for s in (7, 7, 8))
    assert to_toml(a) == to_toml(b) and to_toml(a) != to_toml(c)
    path = tmp_path / "generated.toml"
    path.write_text(to_toml(a))
    back = load_scenario(path)  # the written file is a scenario like any other
    assert np.allclose(back.threats, a.scenario.threats) and np.allclose(back.start, a.scenario.start, atol=0.5)


def test_shared_dems_give_scenarios_on_real_terrain_where_present():
    from conftest import require_shared

    from mission_planner.bench.generate import available_dems

    require_shared("dems/N44W072.hgt")
    dems = available_dems()
    assert len(dems) >= 2 and all("builtin" not in d for d in dems)
    made = [generate(s) for s in range(20, 24)]
    assert len({g.table["terrain"]["dem"] for g in made}) >= 2
