"""pymavlink's `mavutil`, speaking MAVLink 2: the one place the package sets the `MAVLINK20` switch.

ArduPilot answers mission types 1/2 (fence, rally) and signing only over MAVLink 2, and pymavlink picks
its wire version when `mavutil` is first imported, from `MAVLINK20` in the environment. Every module
of this package that needs pymavlink imports it from here. Should `mavutil` have been imported by
someone else before (a host program), the dialect is loaded again for MAVLink 2.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

from pymavlink import mavutil  # noqa: E402

if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":  # mavutil was imported elsewhere before MAVLINK20
    mavutil.set_dialect(mavutil.current_dialect or "ardupilotmega")

MAV = mavutil.mavlink

__all__ = ["MAV", "mavutil"]
