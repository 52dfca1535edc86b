"""Terrain: real DEMs (GeoTIFF, SRTM .hgt, DTED, mosaics, built-in Jacksboro) in a local metric frame."""

from mission_planner.terrain.dem import BUILTINS, FILL_MODES, Dem, open_dem
from mission_planner.terrain.frame import LocalFrame
from mission_planner.terrain.grid import Terrain

__all__ = ["BUILTINS", "FILL_MODES", "Dem", "LocalFrame", "Terrain", "open_dem"]
