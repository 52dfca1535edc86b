"""What a transfer returns, and the item lists it sends: shared by the pymavlink client
(`transfer`) and the MAVSDK path (`via_mavsdk`), which import this and not each other."""

from __future__ import annotations

from dataclasses import dataclass, field

from mission_planner.mavlink.wire import WireItem, encode_item, home_item, wire_to_item
from mission_planner.mission import MISSION_TYPE_FENCE, MISSION_TYPE_MISSION, MISSION_TYPE_RALLY, Mission


@dataclass
class UploadResult:
    """What an accepted (and, with verify, proven) upload did."""

    url: str
    autopilot: str
    target: tuple[int, int]
    counts: dict[str, int]
    verified: bool
    via: str
    elapsed_s: float
    retransmissions: int = 0
    restarts: int = 0
    opaque_ids: dict[str, int] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    # where elapsed_s went: "connect" (until the autopilot's first HEARTBEAT, which comes at 1 Hz),
    # "preflight", "transfer" (MISSION_COUNT to the last MISSION_ACK, all lists), "verify" (the downloads)
    timings_s: dict[str, float] = field(default_factory=dict)

    def summary(self) -> str:
        """One line for the user."""
        parts = ", ".join(f"{n} {kind} items" for kind, n in self.counts.items())
        proof = "verified item by item" if self.verified else "not verified (--no-verify)"
        extra = f", {self.retransmissions} retransmissions" if self.retransmissions else ""
        extra += f", {self.restarts} restarts" if self.restarts else ""
        return (f"uploaded {parts} to {self.autopilot} {self.target[0]}/{self.target[1]} on {self.url} in "
                f"{self.elapsed_s:.1f} s via {self.via}: MAV_MISSION_ACCEPTED, {proof}{extra}")


@dataclass
class DownloadResult:
    """A downloaded mission with where it came from."""

    mission: Mission
    url: str
    autopilot: str
    target: tuple[int, int]
    counts: dict[str, int]


def wire_items(mission: Mission, mission_type: int, ardupilot: bool) -> list[WireItem]:
    """The items of one mission type as sent; ArduPilot's missions get the planned home as item 0."""
    items = [encode_item(item) for item in mission.of_type(mission_type)]
    if ardupilot and mission_type == MISSION_TYPE_MISSION:
        items.insert(0, encode_item(home_item(mission.home)))
    return items


def mission_from_download(lists: dict[int, list[WireItem]], ardupilot: bool, firmware: str) -> Mission:
    """A Mission from downloaded lists; ArduPilot's item 0 becomes the home."""
    items = [wire_to_item(w) for w in lists.get(MISSION_TYPE_MISSION, [])]
    home = None
    if ardupilot and items:
        first = items.pop(0)
        home = (first.x, first.y, first.z)
    return Mission(items=items, home=home, firmware=firmware if firmware != "generic" else None,
                   fence=[wire_to_item(w) for w in lists.get(MISSION_TYPE_FENCE, [])],
                   rally=[wire_to_item(w) for w in lists.get(MISSION_TYPE_RALLY, [])])
