"""Terrain: real DEMs (GeoTIFF, SRTM .hgt, DTED, mosaics, built-in Jacksboro) in a local metric frame.

The names below load their module on first use (PEP 562), so that `mission-planner --help`, which
only needs the DEM fill modes for its options, does not compile-load numba and rasterio.
"""

from __future__ import annotations

import importlib

_WHERE = {"BUILTINS": "dem", "FILL_MODES": "dem", "Dem": "dem", "open_dem": "dem", "LocalFrame": "frame",
          "Terrain": "grid"}
__all__ = ["BUILTINS", "FILL_MODES", "Dem", "LocalFrame", "Terrain", "open_dem"]


def __getattr__(name: str):
    if name in _WHERE:
        return getattr(importlib.import_module(f"mission_planner.terrain.{_WHERE[name]}"), name)
    raise AttributeError(f"module 'mission_planner.terrain' has no attribute {name!r}")
