"""The README's test command also lints: `ruff check mission_planner tests benchmarks` must pass."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_clean() -> None:
    if not os.environ.get("CI"):  # under CI a missing ruff is a failure: it is one of the test extras
        pytest.importorskip("ruff", reason="ruff is not installed (pip install -e '.[test]')")
    from ruff.__main__ import find_ruff_bin

    targets = [t for t in ("mission_planner", "tests", "benchmarks") if (ROOT / t).exists()]
    r = subprocess.run([find_ruff_bin(), "check", "--no-cache", *targets], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, f"ruff check {' '.join(targets)}:\n{r.stdout}{r.stderr}"
