"""The same upload/download through MAVSDK's MissionRaw (the `mavsdk` package, native binding)."""

from __future__ import annotations

import time
from typing import Any

from mission_planner.errors import LinkError, MissionPlannerError, TransferCancelled, VehicleRefused
from mission_planner.mavlink.connection import parse_url
from mission_planner.mavlink.wire import (
    MISSION_TYPE_NAMES,
    WireItem,
    compare_items,
)
from mission_planner.mission import MISSION_TYPE_FENCE, MISSION_TYPE_MISSION, MISSION_TYPE_RALLY, Mission


def _open(url: str, baud: int | None, target_system: int | None, heartbeat_timeout_s: float):
    """A Mavsdk instance (ground station) connected to `url` and the autopilot System picked on it."""
    from mavsdk import Autopilot, ComponentType, Configuration, Mavsdk

    spec = parse_url(url, baud)
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    result = sdk.add_any_connection(spec.mavsdk_url)
    if int(result) != 0:
        sdk.destroy()
        raise LinkError(f"{url}: MAVSDK cannot open {spec.mavsdk_url}: {result.name}")
    deadline = time.monotonic() + heartbeat_timeout_s
    system = None
    while time.monotonic() < deadline and system is None:
        for candidate in sdk.get_systems():
            if candidate.has_autopilot() and target_system in (None, candidate.get_system_id()):
                system = candidate
                break
        else:
            time.sleep(0.05)
    if system is None:
        sdk.destroy()
        which = f"system {target_system}" if target_system is not None else "an autopilot"
        raise LinkError(f"{url}: MAVSDK saw no HEARTBEAT from {which} within {heartbeat_timeout_s:g} s")
    firmware = {Autopilot.ARDUPILOT: "ardupilot", Autopilot.PX4: "px4"}.get(system.autopilot_type(), "generic")
    return spec, sdk, system, firmware


# MAVSDK MissionRaw results that mean the link or the vehicle failed to answer, not that it said no
# (`mavsdk.plugins.mission_raw.MissionRawResult`, MAVSDK's MissionRaw::Result).
_LINK_RESULTS = {"TIMEOUT", "NO_SYSTEM", "BUSY", "TRANSFER_CANCELLED", "UNKNOWN", "PROTOCOL_ERROR"}


def _mavsdk_failure(result_name: str):
    """The error class for a failed MAVSDK transfer: LinkError (exit 3) or VehicleRefused (exit 1)."""
    return LinkError if result_name in _LINK_RESULTS else VehicleRefused


def _to_mavsdk(items: list[WireItem], mission_type: int) -> list[Any]:
    from mavsdk.plugins.mission_raw import MissionItem as RawItem

    return [RawItem(seq, w.frame, w.command, 1 if seq == 0 and mission_type == 0 else 0, w.autocontinue,
                    w.param1, w.param2, w.param3, w.param4, w.x, w.y, w.z, mission_type)
            for seq, w in enumerate(items)]


def _from_mavsdk(raw: list[Any]) -> list[WireItem]:
    from mission_planner.mavlink.wire import _f32

    return [WireItem(r.frame, r.command, int(r.autocontinue), _f32(r.param1), _f32(r.param2), _f32(r.param3),
                     _f32(r.param4), int(r.x), int(r.y), _f32(r.z)) for r in raw]


_UPLOAD = {MISSION_TYPE_MISSION: "upload_mission", MISSION_TYPE_FENCE: "upload_geofence",
           MISSION_TYPE_RALLY: "upload_rally_points"}
_DOWNLOAD = {MISSION_TYPE_MISSION: "download_mission", MISSION_TYPE_FENCE: "download_geofence",
             MISSION_TYPE_RALLY: "download_rallypoints"}


def upload_mavsdk(mission: Mission, url: str, *, baud: int | None = None, target_system: int | None = None,
                  verify: bool = True, timeout_s: float = 120.0, heartbeat_timeout_s: float = 10.0):
    """upload() through MAVSDK MissionRaw; the same checks and result as the pymavlink path."""
    from mavsdk.plugins.mission_raw import MissionRaw, MissionRawError

    from mission_planner.mavlink.results import UploadResult, wire_items

    start = time.monotonic()
    spec, sdk, system, firmware = _open(url, baud, target_system, heartbeat_timeout_s)
    connected = time.monotonic()
    try:
        raw = MissionRaw(system)
        ardupilot = firmware == "ardupilot"
        types = [MISSION_TYPE_MISSION] + [t for t in (MISSION_TYPE_FENCE, MISSION_TYPE_RALLY) if mission.of_type(t)]
        sent = {}
        for mtype in types:
            sent[mtype] = wire_items(mission, mtype, ardupilot)
            try:
                getattr(raw, _UPLOAD[mtype])(_to_mavsdk(sent[mtype], mtype))
            except MissionRawError as exc:
                name = exc.result.name
                raise _mavsdk_failure(name)(
                    f"{MISSION_TYPE_NAMES[mtype]} upload via MAVSDK failed: {name} ({len(sent[mtype])} "
                    "items; MAVSDK does not report how far it got)", reason=f"mavsdk_{name.lower()}") from None
            if time.monotonic() - start > timeout_s:
                raise LinkError(f"upload via MAVSDK took longer than {timeout_s:g} s")
        transferred = time.monotonic()
        timings = {"connect": connected - start, "transfer": transferred - connected}
        if verify:
            for mtype in types:
                try:
                    back = _from_mavsdk(getattr(raw, _DOWNLOAD[mtype])())
                except MissionRawError as exc:
                    raise LinkError(f"{MISSION_TYPE_NAMES[mtype]} verify download via MAVSDK failed: "
                                       f"{exc.result.name}") from None
                problems = compare_items(sent[mtype], back, ardupilot=ardupilot, mission_type=mtype,
                                         px4=firmware == "px4")
                if problems:
                    raise VehicleRefused(f"{MISSION_TYPE_NAMES[mtype]} verify failed: " + "; ".join(problems[:5]),
                                         reason="verify_mismatch")
            timings["verify"] = time.monotonic() - transferred
        counts = {MISSION_TYPE_NAMES[t]: len(mission.of_type(t)) for t in types}
        return UploadResult(spec.url, firmware, (system.get_system_id(), 1), counts, verify, "mavsdk",
                            time.monotonic() - start, timings_s=timings)
    except KeyboardInterrupt:
        raise TransferCancelled("upload via MAVSDK interrupted (Ctrl-C); MAVSDK cancels its transfer") from None
    finally:
        sdk.destroy()


def download_mavsdk(url: str, *, baud: int | None = None, target_system: int | None = None,
                    timeout_s: float = 120.0, heartbeat_timeout_s: float = 10.0):
    """download() through MAVSDK MissionRaw."""
    from mavsdk.plugins.mission_raw import MissionRaw, MissionRawError

    from mission_planner.mavlink.results import DownloadResult, mission_from_download

    spec, sdk, system, firmware = _open(url, baud, target_system, heartbeat_timeout_s)
    try:
        raw = MissionRaw(system)
        lists = {}
        for mtype, method in _DOWNLOAD.items():
            try:
                lists[mtype] = _from_mavsdk(getattr(raw, method)())
            except MissionRawError as exc:
                if mtype == MISSION_TYPE_MISSION:
                    raise _mavsdk_failure(exc.result.name)(f"mission download via MAVSDK failed: {exc.result.name}",
                                                           reason=f"mavsdk_{exc.result.name.lower()}") from None
                lists[mtype] = []
        mission = mission_from_download(lists, firmware == "ardupilot", firmware)
        counts = {MISSION_TYPE_NAMES[t]: len(mission.of_type(t)) for t in lists}
        return DownloadResult(mission, spec.url, firmware, (system.get_system_id(), 1), counts)
    except MissionPlannerError:
        raise
    finally:
        sdk.destroy()
