"""Fly a planned mission in ArduPlane or PX4 SITL (or on a running vehicle) and keep its logs.

- `params`: parameter files per firmware derived from the scenario's vehicle (`derive_params`).
- `runner`: find the SITL binaries (ARDUPILOT_SITL / PX4_SITL or PATH), start one at the scenario's
  start inside a private network namespace, always stop it (`SitlProcess`, `home_for`, `reexec_in_netns`).
- `terrain_server`: answer ArduPilot's TERRAIN_REQUEST from the scenario's DEM (`TerrainServer`).
- `fly`: upload + verify, arm, AUTO, follow MISSION_ITEM_REACHED, tlog + .BIN/.ulg (`fly`).

How to build the SITL binaries: sitl/README.md at the top of the repository.
"""

from __future__ import annotations

from mission_planner.sitl.params import ParamSet, derive_params
from mission_planner.sitl.runner import Home, SitlError, SitlProcess, find_binary, home_for, require_binary
from mission_planner.sitl.terrain_server import TerrainServer

__all__ = ["Home", "ParamSet", "SitlError", "SitlProcess", "TerrainServer", "derive_params", "find_binary", "fly",
           "home_for", "require_binary"]


def fly(*args, **kwargs):
    """`mission_planner.sitl.sortie.fly` (imported on first use: it loads pymavlink)."""
    from mission_planner.sitl.sortie import fly as _fly

    return _fly(*args, **kwargs)
