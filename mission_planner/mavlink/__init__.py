"""Upload, download, verify and clear missions over MAVLink (pymavlink; MAVSDK as a second path).

MAVLink 2 throughout: pymavlink comes from `mav2`, which sets the switch before mavutil loads.
"""

from __future__ import annotations

from mission_planner.mavlink.connection import ConnectionSpec, load_signing_key, parse_url
from mission_planner.mavlink.transfer import (
    DownloadResult,
    TransferCancelled,
    UploadResult,
    clear,
    download,
    upload,
)
from mission_planner.mavlink.wire import compare_items

__all__ = [
    "ConnectionSpec", "DownloadResult", "TransferCancelled", "UploadResult", "clear",
    "compare_items", "download", "load_signing_key", "parse_url", "upload",
]
