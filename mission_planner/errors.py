"""Errors a user can cause. The CLI turns each into one line on stderr and exit status 2."""

from __future__ import annotations


class MissionPlannerError(Exception):
    """A problem with the user's input (file, key, value): reported without a traceback, exit 2."""

    exit_code = 2


class DemError(MissionPlannerError):
    """A DEM that cannot be read, or a query it cannot answer (outside, nodata)."""


class ScenarioError(MissionPlannerError):
    """A scenario file that is malformed or inconsistent."""


class MissionFileError(MissionPlannerError):
    """A mission file (.plan, .waypoints) that cannot be read or written."""


class MavlinkError(MissionPlannerError):
    """A MAVLink link or protocol failure (no heartbeat, refused or incomplete transfer)."""

    exit_code = 1
