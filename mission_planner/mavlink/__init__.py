"""Upload, download, verify and clear missions over MAVLink (pymavlink; MAVSDK as a second path).

MAVLink 2 is required (ArduPilot answers mission types 1/2 and signing only over MAVLink 2), so the
environment switch is set here, before anything imports pymavlink's mavutil.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

from mission_planner.mavlink.connection import ConnectionSpec, load_signing_key, parse_url  # noqa: E402
from mission_planner.mavlink.transfer import (  # noqa: E402
    DownloadResult,
    TransferCancelled,
    UploadResult,
    clear,
    download,
    upload,
)
from mission_planner.mavlink.wire import ardupilot_checksum, compare_items  # noqa: E402

__all__ = [
    "ConnectionSpec", "DownloadResult", "TransferCancelled", "UploadResult", "ardupilot_checksum", "clear",
    "compare_items", "download", "load_signing_key", "parse_url", "upload",
]
