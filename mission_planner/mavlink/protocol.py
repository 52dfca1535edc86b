"""The MAVLink mission protocol, GCS side: upload, download and clear one mission type.

Written from the protocol (mavlink.io "Mission Protocol") and from how the vehicles behave in their
sources:

- Every wait has a per-message timeout after which the last message is sent again, and the whole
  operation one deadline: there is no fixed number of restarts that ends before it.
- Once every item has been sent, nothing is sent again on our own: the vehicle asks for what it lacks.
  ArduPilot, having stored the last item, answers any further item with MAV_MISSION_ERROR
  (`GCS_MAVLINK::handle_mission_item`: "not receiving"); PX4 re-acknowledges it
  (`MavlinkMissionManager::handle_mission_item_both`, state IDLE); QGroundControl never resends after
  the last item (`PlanManager`). When the final MISSION_ACK is lost, or an ERROR comes after the last
  item (the answer to a duplicate of it), the end is ambiguous: the vehicle's list is downloaded and
  compared, and only an exact match counts as stored (`UploadOutcome.ack_lost`, said in the notes).
- A restart from MISSION_COUNT in the middle of a transfer is preceded by MISSION_ACK
  OPERATION_CANCELLED: PX4 answers a COUNT while it is receiving with "Busy" (MAV_MISSION_ERROR,
  `handle_mission_count`) and every COUNT or item resets its 5 s protocol timeout
  (MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT); a cancel puts it back to idle (`handle_mission_ack`).
  ArduPilot lets the same GCS restart at any time (`MissionItemProtocol::cancel_upload`). A "Busy"
  answer to a COUNT is waited out (cancel, then silence past PX4's timeout) before it is a refusal.
- A MAV_MISSION_ERROR to an item while items are still going out is ArduPilot's "not receiving" (it timed
  out on us, or a late duplicate arrived after the end): started again from COUNT, at most
  ERROR_RESTARTS times, then a refusal. An ERROR soon after our own upload is the answer to one of its
  duplicates and never fails the verify download that follows.
- MISSION_CLEAR_ALL is sent again until an ACK or the deadline; without an ACK a download decides.
- Duplicates and reordering are ignored by sequence: only the item asked for next is taken.
- A download that stalls is asked again, and resumes from the items already received when the vehicle
  reports the same count and opaque_id (the same plan). ArduPilot answers a request for any item; PX4
  serves only the next item or a repeat of the last and aborts its transfer with MAV_MISSION_ERROR on any
  other (a late duplicate of our request): a new pass from item 0, at most DOWNLOAD_ABORTS times.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

from mission_planner.errors import LinkError, MavlinkError, TransferCancelled, VehicleRefused
from mission_planner.mavlink.mav2 import MAV
from mission_planner.mavlink.vehicle import Vehicle
from mission_planner.mavlink.wire import (
    MISSION_TYPE_NAMES,
    WireItem,
    decode_event,
    decode_message,
    opaque_id,
    result_name,
)

ACCEPTED = 0
ERROR = 1
INVALID_SEQUENCE = 13
OPERATION_CANCELLED = 15
PX4_PROTOCOL_TIMEOUT_S = 5.0  # MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT (mavlink_mission.h)
STRAY_ANSWER_S = 10.0  # an ERROR this soon after our own upload may answer one of its duplicates
BUSY_WAITS = 2  # "Busy" answers to MISSION_COUNT waited out before it counts as a refusal
ERROR_RESTARTS = 3  # MAV_MISSION_ERROR answers to items started again from before it is a refusal
DOWNLOAD_STALL_S = 2.0  # a download pass without progress this long is asked again
DOWNLOAD_ABORTS = 10  # downloads PX4 aborts with MAV_MISSION_ERROR started again before it is a refusal
MIN_REREQUEST_S = 0.1  # the shortest wait before a download request (or an uploaded item) is sent again
QUICK_ITEM_RESENDS = 1  # an uploaded item sent again within a few round trips, before the vehicle re-requests


class RoundTrip:
    """The wait before a request is sent again, from the round trips measured on this link (RFC 6298's
    smoothed RTT + 4 × its variation, Karn's rule: only requests answered after one send are measured),
    between MIN_REREQUEST_S and `ceiling_s` (the per-message timeout, also the wait before a first sample).

    Why it matters: MAVSDK's server counts every repeat of a request *and* every 0.5 s of silence
    (its DEFAULT_TIMEOUT_S, Mavsdk.h) against one budget of 5 per item and then gives the download up
    (`SendOutgoingMission::process_mission_request_int` / `process_timeout`). A request sent again after
    a fixed 0.5 s arrives just after its timer fired and costs two: three sends of an item in all. Asked
    again within a few round trips, the timer never fires while requests arrive: five sends.
    """

    def __init__(self, ceiling_s: float) -> None:
        self.ceiling_s = ceiling_s
        self.srtt: float | None = None
        self.rttvar = 0.0

    def sample(self, rtt_s: float) -> None:
        if self.srtt is None:
            self.srtt, self.rttvar = rtt_s, rtt_s / 2
        else:
            self.rttvar = 0.75 * self.rttvar + 0.25 * abs(self.srtt - rtt_s)
            self.srtt = 0.875 * self.srtt + 0.125 * rtt_s

    @property
    def wait_s(self) -> float:
        if self.srtt is None:
            return self.ceiling_s
        return min(self.ceiling_s, max(MIN_REREQUEST_S, self.srtt + 4 * self.rttvar))


@dataclass
class Notices:
    """What the vehicle said on the side: STATUSTEXT lines and PX4 events, with their arrival time."""

    statustext: list[tuple[float, int, str]] = field(default_factory=list)
    events: list[tuple[float, Any]] = field(default_factory=list)

    def take(self, msg: Any) -> None:
        """Record a STATUSTEXT or EVENT message; ignore anything else."""
        kind = msg.get_type()
        if kind == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode(errors="replace")
            self.statustext.append((time.monotonic(), int(msg.severity), text.rstrip("\0").strip()))
        elif msg.get_msgId() == 410:
            event = decode_event(msg)
            if event is not None:
                self.events.append((time.monotonic(), event))


@dataclass
class UploadOutcome:
    """Result of one protocol upload: ACK code, opaque id, progress and retry counts."""

    result: int
    opaque_id: int
    items_sent: int
    retransmissions: int
    restarts: int
    ack_time: float
    ack_lost: bool = False  # no final ACK came; a download showed the vehicle holds exactly the items


class MissionClient:
    """Runs the mission protocol over a Vehicle's link with bounded per-message and total time."""

    def __init__(self, link: Vehicle, item_timeout_s: float = 0.5, retries: int = 5,
                 notices: Notices | None = None, item_resend_s: float = 1.0) -> None:
        self.link = link
        self.item_timeout_s = item_timeout_s
        # Items are resent more slowly than COUNT or requests: the vehicle re-requests a lost item
        # itself (MAVSDK after 0.5 s, ArduPilot 1 s), and a duplicate item restarts MAVSDK's timer.
        self.item_resend_s = max(item_resend_s, item_timeout_s)
        self.retries = retries
        self.notices = notices if notices is not None else Notices()
        # A vehicle seen to serve a download only in order (MAVSDK's server ignores a request past the item
        # it expects next: SendOutgoingMission::process_mission_request_int) is asked from item 0 at once.
        self.in_order_only = False
        self._uploaded_at: dict[int, float] = {}  # when this client's last upload of each type ended
        self._aborts = 0  # downloads the vehicle aborted with MAV_MISSION_ERROR (PX4), started again
        self.round_trip = RoundTrip(item_timeout_s)  # download requests: when to ask again
        self.item_round_trip = RoundTrip(item_timeout_s)  # uploaded items: from an item to the next request

    # -- helpers ---------------------------------------------------------------------------------
    def _mine(self, msg: Any, mission_type: int) -> bool:
        """A mission message addressed to us (or broadcast) for this mission type."""
        if getattr(msg, "target_system", 0) not in (0, self.link.conn.source_system):
            return False
        if getattr(msg, "target_component", 0) not in (0, self.link.conn.source_component):
            return False
        return getattr(msg, "mission_type", 0) == mission_type

    def _next(self, deadline: float, wait_s: float) -> Any | None:
        """The next message from the target (recording notices), or None after `wait_s`/deadline."""
        left = min(wait_s, deadline - time.monotonic())
        msg = self.link.recv(left)
        if msg is not None:
            self.notices.take(msg)
        return msg

    def _send_ack(self, result: int, mission_type: int) -> None:
        self.link.conn.mav.mission_ack_send(self.link.target_system, self.link.target_component, result,
                                            mission_type)

    def _send_count(self, count: int, mission_type: int) -> None:
        self.link.conn.mav.mission_count_send(self.link.target_system, self.link.target_component, count,
                                              mission_type)

    def _send_item(self, seq: int, item: WireItem, mission_type: int) -> None:
        self.link.conn.mav.mission_item_int_send(
            self.link.target_system, self.link.target_component, seq, item.frame, item.command,
            1 if seq == 0 and mission_type == 0 else 0, item.autocontinue, item.param1, item.param2,
            item.param3, item.param4, item.x, item.y, item.z, mission_type)

    # -- upload ----------------------------------------------------------------------------------
    def upload(self, items: list[WireItem], mission_type: int, timeout_s: float) -> UploadOutcome:
        """Send `items` as `mission_type`; returns on MAV_MISSION_ACCEPTED, raises MavlinkError otherwise."""
        try:
            return self._upload(items, mission_type, timeout_s)
        finally:
            self._uploaded_at[mission_type] = time.monotonic()

    def _upload(self, items: list[WireItem], mission_type: int, timeout_s: float) -> UploadOutcome:
        what = MISSION_TYPE_NAMES[mission_type]
        n = len(items)
        deadline = time.monotonic() + timeout_s
        best = 0  # most items the vehicle has had from us in any attempt
        retransmissions = 0
        last_reason = ""
        attempt = -1
        busy = errors = 0
        while True:  # from MISSION_COUNT again until the deadline: no fixed count of restarts
            attempt += 1
            sent: set[int] = set()
            if attempt > 0:
                self._send_ack(OPERATION_CANCELLED, mission_type)  # PX4 is idle again only after this
            self._send_count(n, mission_type)
            resend = lambda: self._send_count(n, mission_type)  # noqa: E731 - the "last message"
            last_activity = item_at = time.monotonic()
            misses = quick = 0  # quick: resends of the current item within a few round trips
            try:
                while True:
                    now = time.monotonic()
                    if now >= deadline:
                        raise LinkError(
                            f"{what} upload timed out after {timeout_s:g} s: sent {max(best, len(sent))} of {n} "
                            f"items{last_reason}")
                    # No request for the next item within a few round trips: the item (or the request) was
                    # lost. Sent again at once, at most QUICK_ITEM_RESENDS times, before the vehicle's own timer
                    # fires and spends one of its retries (MAVSDK's server gives up after 5:
                    # ReceiveIncomingMission::process_timeout). Then the vehicle's re-request is waited for: a
                    # resent item restarts MAVSDK's timer.
                    quick_due = bool(sent) and len(sent) < n and quick < QUICK_ITEM_RESENDS
                    if quick_due:
                        wait = self.item_round_trip.wait_s
                    else:
                        wait = self.item_resend_s if sent else self.item_timeout_s
                    msg = self._next(deadline, max(0.0, min(wait, last_activity + wait - now)))
                    if msg is None or not self._is_upload_reply(msg, mission_type):
                        if time.monotonic() - last_activity < wait:
                            continue
                        if quick_due:
                            quick += 1
                        else:
                            misses += 1
                            if misses > (self.retries if not sent else max(2, self.retries // 2)):
                                if len(sent) == n and self._holds(items, mission_type, deadline):
                                    # Every item went out and no final ACK came: the end is ambiguous.
                                    # The vehicle holds exactly what was sent, so it was stored.
                                    return UploadOutcome(ACCEPTED, 0, n, retransmissions, attempt,
                                                         time.monotonic(), ack_lost=True)
                                break  # start again from MISSION_COUNT
                        if len(sent) < n:  # after the last item, only the vehicle's requests are answered
                            retransmissions += 1
                            resend()
                        last_activity = time.monotonic()
                        continue
                    kind = msg.get_type()
                    if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                        seq = msg.seq
                        if seq >= n:
                            continue  # a stale request from an earlier, longer transfer
                        if sent and quick == 0 and seq not in sent:
                            self.item_round_trip.sample(time.monotonic() - item_at)  # Karn: once-sent items only
                        self._send_item(seq, items[seq], mission_type)
                        item_at, quick = time.monotonic(), 0
                        sent.add(seq)
                        best = max(best, len(sent))
                        resend = (lambda s=seq: self._send_item(s, items[s], mission_type))  # noqa: E731
                        last_activity = time.monotonic()
                        misses = 0
                        continue
                    # MISSION_ACK
                    code = msg.type
                    if code == ACCEPTED:
                        if len(sent) == n:
                            return UploadOutcome(code, opaque_id(msg), n, retransmissions, attempt,
                                                 time.monotonic())
                        continue  # an ACK of some earlier transfer, not of this one
                    if code == INVALID_SEQUENCE:
                        continue  # ArduPilot's answer to a duplicated item; it keeps asking
                    if code == OPERATION_CANCELLED:
                        last_reason = f" (vehicle cancelled: {result_name(code)})"
                        break  # the vehicle timed out on us; start again
                    if code == ERROR and len(sent) == n:
                        # ArduPilot's answer to a duplicate of the last item once it has stored the list:
                        # ambiguous, so the vehicle's list decides.
                        if self._holds(items, mission_type, deadline):
                            return UploadOutcome(ACCEPTED, 0, n, retransmissions, attempt, time.monotonic(),
                                                 ack_lost=True)
                    if code == ERROR and sent and errors < ERROR_RESTARTS:
                        # ArduPilot answers an item with MAV_MISSION_ERROR when it is not receiving
                        # (GCS_MAVLINK::handle_mission_item): it timed out on us, or took a late duplicate
                        # after the end. Not a refusal of the plan: start again, a few times at most.
                        errors += 1
                        last_reason = f" (the vehicle answered {result_name(code)}: not receiving)"
                        break
                    if code == ERROR and not sent and busy < BUSY_WAITS:
                        # PX4's "Busy": still receiving an earlier attempt. Cancel and stay silent past its
                        # protocol timeout, then start again.
                        busy += 1
                        last_reason = " (the vehicle answered MISSION_COUNT with Busy)"
                        self._send_ack(OPERATION_CANCELLED, mission_type)
                        self._quiet(min(deadline, time.monotonic() + PX4_PROTOCOL_TIMEOUT_S + 0.5))
                        break
                    raise VehicleRefused(f"{what} upload refused by the vehicle: {result_name(code)} "
                                         f"after sending {len(sent)} of {n} items", reason=result_name(code).lower())
            except KeyboardInterrupt:
                self._send_ack(OPERATION_CANCELLED, mission_type)
                raise TransferCancelled(f"{what} upload cancelled (Ctrl-C) after sending {len(sent)} of {n} "
                                        "items; told the vehicle MAV_MISSION_OPERATION_CANCELLED") from None
            if not last_reason or "stopped answering" in last_reason:
                last_reason = (f" (in the last of {attempt + 1} attempts the vehicle stopped answering after "
                               f"{'MISSION_COUNT' if not sent else f'item {max(sent)}'})")

    def _quiet(self, until: float) -> None:
        """Read (and drop) what comes until `until`, sending nothing but heartbeats."""
        while time.monotonic() < until:
            self._next(until, until - time.monotonic())

    def _holds(self, items: list[WireItem], mission_type: int, deadline: float) -> bool:
        """Download `mission_type` and compare it with `items` (as `compare_items` allows for the
        firmware): True when the vehicle holds exactly them."""
        from mission_planner.mavlink.wire import compare_items

        left = deadline - time.monotonic()
        if left < 1.0:
            return False
        self._uploaded_at[mission_type] = time.monotonic()  # an ERROR to a duplicate of ours may still come
        back = self._held(mission_type, left)
        return back is not None and not compare_items(items, back, ardupilot=self.link.is_ardupilot,
                                                      mission_type=mission_type, px4=self.link.is_px4)

    def _held(self, mission_type: int, timeout_s: float) -> list[WireItem] | None:
        """What the vehicle holds of `mission_type` when an ACK was lost, or None where the download
        failed (Ctrl-C still cancels)."""
        try:
            return self.download(mission_type, timeout_s)[0]
        except TransferCancelled:
            raise
        except MavlinkError:
            return None

    def _is_upload_reply(self, msg: Any, mission_type: int) -> bool:
        return (msg.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")
                and self._mine(msg, mission_type))

    # -- download --------------------------------------------------------------------------------
    def download(self, mission_type: int, timeout_s: float) -> tuple[list[WireItem], int]:
        """Fetch all items of `mission_type` (MISSION_REQUEST_LIST); returns (items, opaque_id of COUNT).

        A vehicle that gives up on us mid-way (MAVSDK does after 5 sends of one item) is asked again
        from MISSION_REQUEST_LIST until the deadline, and the download resumes from the items already
        received when the vehicle reports the same count and opaque id (the same plan).
        """
        what = MISSION_TYPE_NAMES[mission_type]
        deadline = time.monotonic() + timeout_s
        received: dict[int, WireItem] = {}
        known: tuple[int, int] | None = None
        count = None
        while True:
            try:
                items, plan_id, got, count = self._download_once(mission_type, deadline, received, known)
            except KeyboardInterrupt:
                self._send_ack(OPERATION_CANCELLED, mission_type)
                raise TransferCancelled(f"{what} download cancelled (Ctrl-C)") from None
            if items is not None:
                return items, plan_id
            if count is not None:
                known = (count, plan_id)
            if time.monotonic() >= deadline:
                raise LinkError(f"{what} download timed out after {timeout_s:g} s: received {len(received)} of "
                                   f"{count if count is not None else '?'} items")

    def _download_once(self, mission_type: int, deadline: float, received: dict[int, WireItem],
                       known: tuple[int, int] | None):
        """One MISSION_REQUEST_LIST pass: (items, opaque_id, received, count); items None if it stalled.
        `received` (items 0..k-1 of the plan `known` = (count, opaque id)) is kept and continued when
        the vehicle reports that same plan again, and emptied otherwise."""
        what = MISSION_TYPE_NAMES[mission_type]
        ts, tc = self.link.target_system, self.link.target_component
        mav = self.link.conn.mav
        count: int | None = None
        plan_id = 0
        resend = lambda: mav.mission_request_list_send(ts, tc, mission_type)  # noqa: E731
        resend()
        last_activity = last_progress = time.monotonic()
        asked_at, asked_once = last_activity, False  # the request for `cursor`: first sent, and only once
        misses = 0
        cursor = 0  # the item asked for next
        stall_s = max(DOWNLOAD_STALL_S, (min(self.retries, 3) + 1) * self.item_timeout_s)
        resumed = False

        def ask(seq: int):
            nonlocal resend, asked_at, asked_once
            resend = self._request_item_fn(seq, mission_type)
            resend()
            asked_at, asked_once = time.monotonic(), True

        while True:
            if count is not None and len(received) == count:
                self._send_ack(ACCEPTED, mission_type)
                return [received[i] for i in range(count)], plan_id, count, count
            now = time.monotonic()
            if now >= deadline:
                return None, plan_id, len(received), count
            wait = self.item_timeout_s if count is None else self.round_trip.wait_s
            msg = self._next(deadline, max(0.0, min(wait, last_activity + wait - now)))
            kind = msg.get_type() if msg is not None else ""
            if msg is not None and self._mine(msg, mission_type):
                if kind == "MISSION_COUNT" and count is None:
                    count, plan_id = msg.count, opaque_id(msg)
                    if known != (count, plan_id):
                        received.clear()  # another plan (or the first pass): from item 0
                    cursor = 0 if self.in_order_only else len(received)
                    resumed = cursor > 0
                    if count and cursor < count:
                        ask(cursor)
                    last_activity = last_progress = time.monotonic()
                    misses = 0
                    continue
                if kind in ("MISSION_ITEM_INT", "MISSION_ITEM") and count is not None:
                    if msg.seq < count and msg.seq == cursor:
                        if asked_once:
                            self.round_trip.sample(time.monotonic() - asked_at)
                        if cursor == len(received):
                            received[cursor] = decode_message(msg)
                        cursor += 1  # an item already held (a vehicle that serves in order only) is skipped
                        resumed = False
                        if len(received) < count:
                            ask(cursor)
                        last_activity = last_progress = time.monotonic()
                        misses = 0
                        continue
                if kind == "MISSION_ACK" and msg.type not in (ACCEPTED, INVALID_SEQUENCE, OPERATION_CANCELLED):
                    # (those can be late answers to an earlier upload's duplicates: ignored)
                    late = time.monotonic() - self._uploaded_at.get(mission_type, -1e9) < STRAY_ANSWER_S
                    if msg.type == ERROR and late:
                        pass  # likewise an ERROR soon after our upload: ArduPilot's answer to a duplicate of
                        # the stored last item (seen in the fault matrix as a verify download "refused")
                    elif msg.type == ERROR and count is not None and self._aborts < DOWNLOAD_ABORTS:
                        # PX4 serves only the item it expects next or a repeat of the last one; any other
                        # request (a late duplicate of ours) aborts its transfer with MAV_MISSION_ERROR and it
                        # goes idle (MavlinkMissionManager::handle_mission_request_both). A new pass, from 0.
                        self._aborts += 1
                        self.in_order_only = True
                        return None, plan_id, len(received), count
                    else:
                        raise VehicleRefused(f"{what} download refused by the vehicle: {result_name(msg.type)} after "
                                             f"{len(received)} of {count if count is not None else '?'} items")
            now = time.monotonic()
            if now - last_activity >= wait:
                misses += 1
                if resumed and now - last_progress >= 2 * self.item_timeout_s:
                    # ArduPilot answers a request for any item; MAVSDK's server serves items in order only
                    # ("mission_request_int: sequence incorrect", no answer) and gives up after 5 COUNTs
                    # unanswered at 0.5 s: ask again from item 0 well before that.
                    cursor, resumed = 0, False
                    self.in_order_only = True
                    resend = self._request_item_fn(0, mission_type)
                if (misses > self.retries) if count is None else (now - last_progress >= stall_s):
                    # MAVSDK's server gives up on a download after ~5 repeats or timeouts of one item and then
                    # ignores every request: DOWNLOAD_STALL_S without progress is a stalled pass, asked again.
                    return None, plan_id, len(received), count
                resend()
                asked_once = False
                last_activity = time.monotonic()

    def _request_item_fn(self, seq: int, mission_type: int):
        ts, tc = self.link.target_system, self.link.target_component
        return lambda: self.link.conn.mav.mission_request_int_send(ts, tc, seq, mission_type)

    # -- clear -----------------------------------------------------------------------------------
    def clear(self, mission_type: int, timeout_s: float) -> str | None:
        """MISSION_CLEAR_ALL for `mission_type`, sent again until the vehicle ACKs it or the deadline. Without
        an ACK the vehicle's list decides: empty → cleared (returns a note saying so), else LinkError."""
        what = MISSION_TYPE_NAMES[mission_type]
        deadline = time.monotonic() + timeout_s
        mav = self.link.conn.mav
        tries = 0
        while time.monotonic() < deadline - min(5.0, timeout_s / 3) or tries == 0:
            tries += 1
            mav.mission_clear_all_send(self.link.target_system, self.link.target_component, mission_type)
            wait_until = time.monotonic() + self.item_timeout_s * min(tries, 4)
            while time.monotonic() < min(wait_until, deadline):
                msg = self._next(deadline, wait_until - time.monotonic())
                if msg is None or msg.get_type() != "MISSION_ACK" or not self._mine(msg, mission_type):
                    continue
                if msg.type == ACCEPTED:
                    return None
                raise VehicleRefused(f"{what} clear refused by the vehicle: {result_name(msg.type)}",
                                     reason=result_name(msg.type).lower())
        left = self._held(mission_type, max(1.0, deadline - time.monotonic()))
        if left == []:
            return f"no MISSION_ACK came to MISSION_CLEAR_ALL ({tries} sent); downloaded, the vehicle holds none"
        raise LinkError(f"{what} clear: no MISSION_ACK from the vehicle to {tries} MISSION_CLEAR_ALL"
                        + ("" if left is None else f", and it still holds {len(left)} items"))


def mav_result_name(code: int) -> str:
    """Name of a MAV_MISSION_RESULT (re-exported helper)."""
    return result_name(code)


__all__ = ["MAV", "MissionClient", "Notices", "TransferCancelled", "UploadOutcome", "mav_result_name"]
