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


@pytest.fixture(scope="module")
def plateau(tmp_path_factory):
    """Flat ground at 300 m with a plateau at 640 m east of easting 503,600 (UTM 33N, 30 m cells): the scenario
    and the edge's frame x, y."""
    import numpy as np
    from pyproj import Transformer

    from tests.test_cost import make_scenario, write_geotiff

    z = np.full((200, 200), 300.0)
    z[:, 120:] = 640.0
    dem = write_geotiff(tmp_path_factory.mktemp("dem") / "plateau.tif", z)
    sc = make_scenario(dem, start_alt=400.0, goal_alt=700.0)
    lon, lat = Transformer.from_crs("EPSG:32633", "EPSG:4326", always_xy=True).transform(503600.0, 4997000.0)
    edge = sc.to_local(np.array([[lat, lon, 0.0]]))[0]
    return sc, float(edge[0]), float(edge[1])


def climb_onto_plateau(edge_x: float, y: float, margin_m: float, run_m: float = 2200.0):
    """Level at 360 m (60 m above the flat ground) for 1 km, then a straight climb over `run_m` (8–9° over the
    default 2,200 m) that arrives `margin_m` above the plateau right at its edge, then level over it."""
    import numpy as np

    top = 640.0 + margin_m
    return np.array([[edge_x - 1000 - run_m, y, 360.0], [edge_x - run_m, y, 360.0], [edge_x, y, top],
                     [edge_x + 1500, y, top]])


def logged_takeoff_end(log, seq: int) -> tuple[float, float]:
    """Where a logged flight's takeoff ended (mission item `seq` reached): its distance from where the log
    starts (the aircraft on the ground at home) and its height above that point."""
    import numpy as np
    from pyproj import Geod

    t = min(t for s, t in log.reached if s == seq)
    i = int(np.searchsorted(log.t_s, t))
    _, _, dist = Geod(ellps="WGS84").inv(log.lon[0], log.lat[0], log.lon[i], log.lat[i])
    return float(dist), float(log.alt_amsl_m[i] - np.median(log.alt_amsl_m[:20]))


def load_benchmark(name: str):
    """A script of benchmarks/ as a module (they are scripts, not a package)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
