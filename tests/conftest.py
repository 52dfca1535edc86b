"""Shared pytest fixtures: the real-world fixture files in ../shared beside the checkout."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

SHARED = Path(__file__).resolve().parents[1].parent / "shared"


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """../shared beside the checkout; skips (or fails when CI=true) where it is missing."""
    if not SHARED.is_dir():
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"{SHARED} is missing (CI=true)")
        pytest.skip(f"{SHARED} is missing: the real-file fixtures live beside the checkout")
    return SHARED


def require_shared(subpath: str) -> Path:
    """The path ../shared/<subpath>; skips (or fails when CI=true) where it is missing."""
    path = SHARED / subpath
    if not path.exists():
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"../shared/{subpath} not found: {path} (CI=true)")
        pytest.skip(f"../shared/{subpath} not found: {path}")
    return path
