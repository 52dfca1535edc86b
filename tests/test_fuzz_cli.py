"""Fuzzing the CLI (a fast slice; the long run is benchmarks/fuzz_cli.py, its table in docs/hostile_input.md).

Every command's options (the click group walked) and mutations of the real files in ../shared (bytes flipped,
truncated, JSON/TOML keys deleted, duplicated or retyped, numbers made huge, negative or NaN), each run through
the real CLI: the exit status is 0, 1 or 2, nothing prints a traceback, and an error is one line.
"""

from __future__ import annotations

import random
import tempfile
from pathlib import Path

import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mission_planner.cli import main
from tests import fuzz_cases
from tests.conftest import require_shared


@pytest.fixture(scope="module", autouse=True)
def _shared() -> None:
    require_shared("fixtures/plans/qgc__simple_square.plan")
    require_shared("sitl/arduplane-cmac-box/00000001.BIN")
    require_shared("dems/N44W072.hgt")


def _run(family: str, rnd: random.Random) -> None:
    family, argv, files = fuzz_cases.draw_case(rnd, family)
    with tempfile.TemporaryDirectory() as tmp:
        args = fuzz_cases.materialise(argv, files, Path(tmp))
        res = CliRunner().invoke(main, args)
    code = res.exit_code
    if res.exception is not None and not isinstance(res.exception, SystemExit):
        raise AssertionError(f"{family}: {args}: uncaught {type(res.exception).__name__}: {res.exception}")
    found = fuzz_cases.problems(code, res.stdout, res.stderr)
    assert not found, (family, args, found, res.stderr[-2000:])


def test_the_walk_finds_every_command() -> None:
    names = set(fuzz_cases.commands())
    assert {"plan", "check", "export", "validate", "upload", "dem info", "bench", "fly"} <= names


FAST = settings(max_examples=12, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow])


@pytest.mark.parametrize("family", fuzz_cases.FAMILIES)
def test_fuzz_family(family: str) -> None:
    @FAST
    @given(st.randoms(use_true_random=False))
    def case(rnd) -> None:
        _run(family, rnd)

    case()
