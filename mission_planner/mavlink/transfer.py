"""upload / download / clear a Mission: the operations the CLI and other stages call."""

from __future__ import annotations

import math
import re
import time

from mission_planner.errors import (
    MavlinkError,
    MissionFileError,
    MissionPlannerError,
    TransferCancelled,
    VehicleRefused,
)
from mission_planner.mavlink.connection import bounded_waits, load_signing_key
from mission_planner.mavlink.preflight import (
    DEFAULT_HOME_TOLERANCE_M,
    PreflightRefused,
    check_home,
    check_terrain,
    set_rtl_altitude,
    terrain_items,
)
from mission_planner.mavlink.protocol import MissionClient, Notices
from mission_planner.mavlink.results import DownloadResult, UploadResult, mission_from_download, wire_items
from mission_planner.mavlink.vehicle import Vehicle, open_vehicle
from mission_planner.mavlink.wire import (
    MISSION_TYPE_NAMES,
    PX4_REFUSAL_BY_ID,
    WireItem,
    ardupilot_rally_z,
    ardupilot_refusal,
    compare_items,
    px4_refusal,
)
from mission_planner.mission import (
    MISSION_TYPE_FENCE,
    MISSION_TYPE_MISSION,
    MISSION_TYPE_RALLY,
    Mission,
)

__all__ = ["DownloadResult", "TransferCancelled", "UploadResult", "clear", "download", "upload",
           "wire_items"]

MAV_SEVERITY_WARNING = 4
_ABOUT_PLAN = re.compile(r"mission|waypoint|\bwp\b|fence|rally|flight plan|landing|takeoff", re.I)
_REFUSAL = re.compile(r"reject|refus|denied|invalid|requir|unsupported|not supported|fail|error|violation|"
                      r"breach|too (far|low|steep|short)", re.I)


def _key(signing_key: bytes | str | None) -> bytes | None:
    if signing_key is None or isinstance(signing_key, bytes):
        if signing_key is not None and len(signing_key) != 32:
            raise MissionPlannerError(f"signing key must be 32 bytes, got {len(signing_key)}")
        return signing_key
    return load_signing_key(signing_key)


def refusals(notices: Notices, since: float) -> list[str]:
    """Lines in which the vehicle refused the plan after accepting its transfer (STATUSTEXT, PX4 events)."""
    found = []
    for when, severity, text in notices.statustext:
        if when < since or severity > MAV_SEVERITY_WARNING or text.startswith(("PreArm", "Arm:")):
            continue
        if _ABOUT_PLAN.search(text) and _REFUSAL.search(text):
            found.append(f"STATUSTEXT: {text}")
    for when, event in notices.events:
        if when >= since and event.event_id in PX4_REFUSAL_BY_ID:
            found.append(event.describe())
    return found


def _other_notes(notices: Notices, since: float) -> list[str]:
    notes = []
    for when, event in notices.events:
        if when >= since and event.event_id not in PX4_REFUSAL_BY_ID and event.level <= 4:
            notes.append(event.describe())
    return notes


def upload(mission: Mission, url: str, *, baud: int | None = None, target_system: int | None = None,
           target_component: int | None = None, verify: bool = True, signing_key: bytes | str | None = None,
           allow_unsigned: bool = False, via: str = "pymavlink", timeout_s: float = 120.0,
           heartbeat_timeout_s: float = 10.0, item_timeout_s: float = 0.5, retries: int = 5,
           refusal_wait_s: float = 1.0, home_tolerance_m: float | None = DEFAULT_HOME_TOLERANCE_M,
           allow_missing_terrain: bool = False, rtl_altitude_m: float | None = None) -> UploadResult:
    """Upload `mission` (items, and fence/rally where present) and, with `verify`, prove it arrived.

    First (`preflight`): the vehicle's home altitude against the plan's (`home_tolerance_m`, None
    skips), terrain data at every terrain-frame item (unless `allow_missing_terrain`), and the RTL
    altitude set and read back where `rtl_altitude_m` is given. Raises MavlinkError (exit 1) unless
    the vehicle accepted every list, the download matches item by item, any opaque_id checksum
    agrees (the ACK's against the download's), and no refusal was seen on STATUSTEXT / PX4 events.
    """
    timeout_s, heartbeat_timeout_s = bounded_waits(timeout_s, heartbeat_timeout_s)
    if via == "mavsdk":
        if signing_key is not None:
            raise MissionPlannerError("--signing-key is not available with --via mavsdk (MAVSDK does not sign)")
        if rtl_altitude_m is not None:
            raise MissionPlannerError("--set-rtl-altitude is not available with --via mavsdk")
        if terrain_items(mission) and not allow_missing_terrain:
            raise PreflightRefused("terrain frame: through --via mavsdk the vehicle's terrain data cannot be asked "
                                   "(TERRAIN_CHECK); use --via pymavlink, or --allow-missing-terrain")
        from mission_planner.mavlink.via_mavsdk import upload_mavsdk

        result = upload_mavsdk(mission, url, baud=baud, target_system=target_system, verify=verify,
                               timeout_s=timeout_s, heartbeat_timeout_s=heartbeat_timeout_s)
        result.notes.append("home altitude not compared (--via mavsdk)")
        return result
    if via != "pymavlink":
        raise MissionPlannerError(f"--via {via!r}: expected pymavlink or mavsdk")
    key = _key(signing_key)
    start = time.monotonic()
    link = open_vehicle(url, baud, target_system, target_component, heartbeat_timeout_s, key, allow_unsigned)
    connected = time.monotonic()
    try:
        lists = _wire_lists(mission, link)
        if link.is_ardupilot or link.is_px4:  # what the firmware would refuse mid-upload: before anything else
            _refuse_what_the_firmware_refuses(lists, px4=link.is_px4)
        notes = preflight(link, mission, home_tolerance_m, allow_missing_terrain, rtl_altitude_m)
        checked = time.monotonic()
        result = _upload_on(link, mission, lists, verify, start, timeout_s, item_timeout_s, retries, refusal_wait_s)
        result.notes[:0] = notes
        result.timings_s = {"connect": connected - start, "preflight": checked - connected, **result.timings_s}
        return result
    finally:
        link.close()


def preflight(link: Vehicle, mission: Mission, home_tolerance_m: float | None, allow_missing_terrain: bool,
              rtl_altitude_m: float | None) -> list[str]:
    """The checks of `mavlink.preflight` before anything is sent; their notes."""
    notes = []
    if home_tolerance_m is not None:
        home = check_home(link, mission, home_tolerance_m)
        if home.difference_m is not None:
            notes.append(f"home altitude: vehicle {home.vehicle_alt_m:.1f} m AMSL, planned {home.planned_alt_m:.1f} m "
                         f"({home.difference_m:+.1f} m, within {home_tolerance_m:g} m)")
        elif home.planned_alt_m is not None:
            notes.append("home altitude not compared: the vehicle reported no HOME_POSITION (no home yet?)")
    if terrain_items(mission):
        if allow_missing_terrain:
            notes.append("terrain frame: not asked (--allow-missing-terrain): where the vehicle has no terrain data "
                         "ArduPlane flies these items as heights above home")
        else:
            notes.extend(check_terrain(link, mission))
    if rtl_altitude_m is not None:
        notes.append(set_rtl_altitude(link, rtl_altitude_m))
    return notes


def _refuse_what_the_firmware_refuses(lists: dict[int, list[WireItem]], px4: bool) -> None:
    """Before anything is sent: an item the firmware would refuse mid-transfer is an error naming it (exit 2),
    so that no half-uploaded mission is left. ArduPilot: a NaN parameter or altitude (`wire.ardupilot_refusal`);
    PX4: a command or frame its parser does not take (`wire.px4_refusal`)."""
    from mission_planner.mavlink.mav2 import MAV

    for mtype, items in lists.items():
        for seq, w in enumerate(items):
            why = px4_refusal(w) if px4 else ardupilot_refusal(w)
            if why:
                name = MAV.enums["MAV_CMD"][w.command].name if w.command in MAV.enums["MAV_CMD"] else str(w.command)
                if mtype != MISSION_TYPE_MISSION:
                    where = f"{MISSION_TYPE_NAMES[mtype]} item {seq}"
                else:
                    where = f"mission item {seq}" if px4 else f"mission item {seq - 1} (seq {seq})"
                if px4:
                    hint = "leave the item out or use a command PX4 flies"
                elif "altitude" in why:
                    hint = ("upload --dem computes a 'calculated above terrain' altitude from a DEM, as "
                            "QGroundControl does; or give one")
                else:
                    hint = "give the parameter a value in the plan"
                firmware = "PX4" if px4 else "ArduPilot"
                raise MissionFileError(f"{where}, {name}: {why}; {firmware} would refuse it mid-upload, so nothing "
                                       f"was sent ({hint})")


def _wire_lists(mission: Mission, link: Vehicle) -> dict[int, list[WireItem]]:
    """The items of each mission type the mission has (the mission always), as sent to this vehicle."""
    types = [MISSION_TYPE_MISSION] + [t for t in (MISSION_TYPE_FENCE, MISSION_TYPE_RALLY) if mission.of_type(t)]
    return {mtype: wire_items(mission, mtype, link.is_ardupilot) for mtype in types}


def _upload_on(link: Vehicle, mission: Mission, lists: dict[int, list[WireItem]], verify: bool, start: float,
               timeout_s: float, item_timeout_s: float, retries: int, refusal_wait_s: float) -> UploadResult:
    """Send `lists` (`_wire_lists` of `mission`) and, with `verify`, download and compare them."""
    notices = Notices()
    client = MissionClient(link, item_timeout_s, retries, notices=notices)
    deadline = start + timeout_s
    types = list(lists)
    sent: dict[int, list[WireItem]] = {}
    ack_ids: dict[int, int] = {}
    retrans = restarts = 0
    lost: list[str] = []
    first_ack = None
    t_transfer = time.monotonic()
    for mtype in types:
        items = lists[mtype]
        outcome = client.upload(items, mtype, max(0.1, deadline - time.monotonic()))
        sent[mtype], ack_ids[mtype] = items, outcome.opaque_id
        retrans += outcome.retransmissions
        restarts += outcome.restarts
        first_ack = first_ack or outcome.ack_time
        if outcome.ack_lost:
            lost.append(f"{MISSION_TYPE_NAMES[mtype]}: the final MISSION_ACK never came; downloaded and compared, "
                        f"the vehicle holds exactly the {len(items)} items sent")
    notes: list[str] = list(lost)
    rally_z = [w.z for w in lists.get(MISSION_TYPE_RALLY, []) if math.isfinite(w.z) and ardupilot_rally_z(w.z) != w.z]
    if link.is_ardupilot and rally_z:
        notes.append(f"ArduPilot keeps rally point altitudes in whole metres: {len(rally_z)} stored truncated "
                     f"(e.g. {rally_z[0]:.2f} m as {ardupilot_rally_z(rally_z[0]):g} m)")
    t_verify = time.monotonic()
    timings = {"transfer": t_verify - t_transfer}
    if verify:
        for mtype in types:
            back, count_id = client.download(mtype, max(0.1, deadline - time.monotonic()))
            what = MISSION_TYPE_NAMES[mtype]
            problems = compare_items(sent[mtype], back, ardupilot=link.is_ardupilot, mission_type=mtype,
                                     px4=link.is_px4)
            if problems:
                shown = "; ".join(problems[:5]) + (f"; and {len(problems) - 5} more" if len(problems) > 5 else "")
                raise VehicleRefused(f"{what} verify failed: the vehicle ACKed all {len(sent[mtype])} items but "
                                     f"holds a different {what}: {shown}", reason="verify_mismatch")
            # opaque_id is opaque (MAVLink: it identifies the plan and changes when the plan does; PX4 sends a
            # CRC32 of its own, ArduPilot 4.7 none): the only valid comparison is the upload's ACK against
            # the COUNT of the download that follows it, where both are given.
            ack_id = ack_ids[mtype]
            if ack_id and count_id and ack_id != count_id:
                raise VehicleRefused(f"{what} verify failed: MISSION_ACK opaque_id 0x{ack_id:08x} differs from "
                                     f"the downloaded plan's 0x{count_id:08x}", reason="verify_mismatch")
        timings["verify"] = time.monotonic() - t_verify
    # A vehicle may accept the transfer and refuse the plan a moment later (PX4 navigator, ArduPilot).
    while time.monotonic() < (first_ack or 0) + refusal_wait_s:
        client._next(time.monotonic() + 0.1, 0.1)
    refused = refusals(notices, since=start)
    if refused:
        raise VehicleRefused("the vehicle acknowledged the upload (MAV_MISSION_ACCEPTED) but refused the plan: "
                             + "; ".join(refused), reason="plan_refused")
    notes.extend(_other_notes(notices, start))
    counts = {MISSION_TYPE_NAMES[t]: len(mission.of_type(t)) for t in types}
    return UploadResult(link.spec.url, link.firmware_name, (link.target_system, link.target_component), counts,
                        verify, "pymavlink", time.monotonic() - start, retrans, restarts,
                        {MISSION_TYPE_NAMES[t]: v for t, v in ack_ids.items() if v}, notes, timings)


def download(url: str, *, baud: int | None = None, target_system: int | None = None,
             target_component: int | None = None, signing_key: bytes | str | None = None,
             allow_unsigned: bool = False, via: str = "pymavlink",
             mission_types: tuple[int, ...] = (MISSION_TYPE_MISSION, MISSION_TYPE_FENCE, MISSION_TYPE_RALLY),
             timeout_s: float = 120.0, heartbeat_timeout_s: float = 10.0,
             item_timeout_s: float = 0.5, retries: int = 5) -> DownloadResult:
    """Download the mission (and fence, rally) held by the vehicle at `url`."""
    timeout_s, heartbeat_timeout_s = bounded_waits(timeout_s, heartbeat_timeout_s)
    if via == "mavsdk":
        if signing_key is not None:
            raise MissionPlannerError("--signing-key is not available with --via mavsdk (MAVSDK does not sign)")
        from mission_planner.mavlink.via_mavsdk import download_mavsdk

        return download_mavsdk(url, baud=baud, target_system=target_system, timeout_s=timeout_s,
                               heartbeat_timeout_s=heartbeat_timeout_s)
    start = time.monotonic()
    link = open_vehicle(url, baud, target_system, target_component, heartbeat_timeout_s, _key(signing_key),
                     allow_unsigned)
    try:
        client = MissionClient(link, item_timeout_s, retries)
        lists: dict[int, list[WireItem]] = {}
        for mtype in mission_types:
            left = max(0.1, start + timeout_s - time.monotonic())
            try:
                lists[mtype], _ = client.download(mtype, left)
            except TransferCancelled:
                raise
            except MavlinkError as exc:
                if mtype == MISSION_TYPE_MISSION or not isinstance(exc, VehicleRefused):
                    raise
                lists[mtype] = []  # the vehicle has no fence/rally support
        mission = mission_from_download(lists, link.is_ardupilot, link.firmware_name)
        counts = {MISSION_TYPE_NAMES[t]: len(mission.of_type(t)) for t in mission_types}
        return DownloadResult(mission, link.spec.url, link.firmware_name,
                              (link.target_system, link.target_component), counts)
    finally:
        link.close()


def clear(url: str, *, baud: int | None = None, target_system: int | None = None,
          target_component: int | None = None, signing_key: bytes | str | None = None,
          allow_unsigned: bool = False,
          mission_types: tuple[int, ...] = (MISSION_TYPE_MISSION,), timeout_s: float = 30.0,
          heartbeat_timeout_s: float = 10.0, item_timeout_s: float = 0.5, retries: int = 5) -> list[str]:
    """MISSION_CLEAR_ALL for each of `mission_types`; returns the names cleared (with how, where no ACK came)."""
    timeout_s, heartbeat_timeout_s = bounded_waits(timeout_s, heartbeat_timeout_s)
    start = time.monotonic()
    link = open_vehicle(url, baud, target_system, target_component, heartbeat_timeout_s, _key(signing_key),
                     allow_unsigned)
    try:
        client = MissionClient(link, item_timeout_s, retries)
        cleared = []
        for mtype in mission_types:
            note = client.clear(mtype, max(0.1, start + timeout_s - time.monotonic()))
            cleared.append(MISSION_TYPE_NAMES[mtype] + (f" ({note})" if note else ""))
        return cleared
    finally:
        link.close()
