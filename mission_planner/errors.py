"""Every error the package raises on purpose, each with an exit status and a reason code.

The CLI turns any of them into one `error:` line on stderr and the class's exit status; code that must
tell one failure from another compares `reason` (a short stable word), never the message text.

Exit statuses (the same table in README "Exit status" and `mission-planner --help`, from EXIT_STATUSES):

- 0: done: the mission is feasible, the upload verified, the flight validated;
- 1: judged and refused: a check found violations, `validate` failed, or the vehicle refused (a NACK, a
  mission it holds differently, a preflight mismatch, arming or AUTO refused);
- 2: bad input: the file, key, value or option at fault is named in the message;
- 3: link or vehicle failure: no heartbeat, a cut or silent link, a transfer past its deadline, a SITL
  that died;
- 130: interrupted (Ctrl-C);
- 143: terminated (SIGTERM; `fly` stops its SITL first).
"""

from __future__ import annotations

EXIT_OK = 0
EXIT_REFUSED = 1
EXIT_BAD_INPUT = 2
EXIT_LINK = 3
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143  # `fly` stopped by SIGTERM, after its SITL was stopped (128 + 15, as a shell reports it)
EXIT_STATUSES = {
    EXIT_OK: "done (feasible, verified, validated)",
    EXIT_REFUSED: "judged and refused (check violations, validate FAIL, the vehicle refused)",
    EXIT_BAD_INPUT: "bad input (the file, key, value or option is named)",
    EXIT_LINK: "link or vehicle failure (no heartbeat, cut link, timeout, SITL died)",
    EXIT_INTERRUPTED: "interrupted (Ctrl-C)",
    EXIT_TERMINATED: "terminated (SIGTERM; fly stops its SITL first)",
}


class MissionPlannerError(Exception):
    """A problem with the user's input (file, key, value): reported without a traceback, exit 2."""

    exit_code = EXIT_BAD_INPUT
    reason = "bad_input"

    def __init__(self, message: str = "", reason: str | None = None):
        super().__init__(message)
        if reason is not None:
            self.reason = reason


class DemError(MissionPlannerError):
    """A DEM that cannot be read, or a query it cannot answer (outside, nodata)."""

    reason = "dem"


class ScenarioError(MissionPlannerError):
    """A scenario file that is malformed or inconsistent."""

    reason = "scenario"


class MissionFileError(MissionPlannerError):
    """A mission file (.plan, .waypoints) that cannot be read or written."""

    reason = "mission_file"


class LogError(MissionPlannerError):
    """A flight log that cannot be read or holds no usable flight."""

    reason = "log"


class ParameterError(MissionPlannerError):
    """An algorithm parameter that is unknown, of the wrong kind or outside its range."""

    reason = "parameter"

    def __init__(self, message: str, key: str | None = None, value=None):
        super().__init__(message)
        self.key, self.value = key, value


class SitlError(MissionPlannerError):
    """A SITL that cannot be found or set up (binary, defaults, network namespace): exit 2, the
    environment is the input at fault. One that starts and then dies is a LinkError."""

    reason = "sitl_setup"


class MavlinkError(MissionPlannerError):
    """A MAVLink exchange that did not end well: the base of LinkError (exit 3) and VehicleRefused
    (exit 1); raised as itself only for a failure of neither kind."""

    exit_code = EXIT_LINK
    reason = "mavlink"


class LinkError(MavlinkError):
    """The link or the vehicle failed: no heartbeat, a cut link, no reply within the deadline."""

    exit_code = EXIT_LINK
    reason = "link"


class VehicleRefused(MavlinkError):
    """The vehicle answered, and said no: a NACK (`reason` = its MAV_MISSION_RESULT name in lower case,
    e.g. "mav_mission_no_space"), a mission it holds differently ("verify_mismatch"), arming or a mode
    change refused."""

    exit_code = EXIT_REFUSED
    reason = "refused"


class PreflightRefused(VehicleRefused):
    """The vehicle's state does not match what the mission was proven for."""

    reason = "preflight"


class TransferCancelled(MavlinkError):
    """The user interrupted a transfer (Ctrl-C); the vehicle was told with MISSION_ACK CANCELLED."""

    exit_code = EXIT_INTERRUPTED
    reason = "interrupted"
