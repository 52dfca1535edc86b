"""Offline flight-log validation: read a .BIN / .tlog / .ulg and compare the flight with its mission.

`read_log(path) -> FlightLog`; `validate(mission, log, scenario=None, ...) -> report dict`.
"""

from mission_planner.logs.readers import FlightLog, LogError, read_log
from mission_planner.logs.validation import DEFAULT_THRESHOLDS, validate

__all__ = ["DEFAULT_THRESHOLDS", "FlightLog", "LogError", "read_log", "validate"]
