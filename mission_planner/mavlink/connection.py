"""MAVLink links: connection strings, the autopilot's HEARTBEAT, target ids and message signing."""

from __future__ import annotations

import math
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mission_planner.errors import LinkError, MissionPlannerError
from mission_planner.mavlink.mav2 import MAV, mavutil

GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = 190  # MAV_COMP_ID_MISSIONPLANNER, what QGC and MAVProxy use
NETWORK_SCHEMES = ("udpin", "udpout", "udp", "udpbcast", "tcp", "tcpin")
_HOST_PORT = re.compile(r"^(?P<host>\[[^\]\s]*\]|[^:\s\[\]]+):(?P<port>\d{1,5})$")


@dataclass(frozen=True)
class ConnectionSpec:
    """A parsed connection string: `scheme` is one of NETWORK_SCHEMES or "serial"."""

    url: str
    scheme: str
    host: str | None = None
    port: int | None = None
    device: str | None = None
    baud: int = 57600

    @property
    def pymavlink_device(self) -> str:
        """The device string pymavlink's mavlink_connection takes."""
        if self.scheme == "serial":
            return str(self.device)
        return f"{self.scheme}:{self.host}:{self.port}"

    @property
    def mavsdk_url(self) -> str:
        """The same link as a MAVSDK connection URL."""
        if self.scheme == "serial":
            return f"serial://{self.device}:{self.baud}"
        scheme = {"udp": "udpin", "udpbcast": "udpout", "tcp": "tcpout"}.get(self.scheme, self.scheme)
        return f"{scheme}://{self.host}:{self.port}"


def parse_url(url: str, baud: int | None = None) -> ConnectionSpec:
    """Parse `udpin:HOST:PORT`, `udpout:HOST:PORT`, `tcp:HOST:PORT` or a serial device path (+ baud)."""
    text = url.strip()
    if not text:
        raise MissionPlannerError("--connect: empty connection string")
    scheme, sep, rest = text.partition(":")
    if sep and scheme.lower() in NETWORK_SCHEMES:
        match = _HOST_PORT.match(rest)
        if not match:
            raise MissionPlannerError(f"--connect {url!r}: expected {scheme}:HOST:PORT")
        if match["host"].startswith("["):
            raise MissionPlannerError(f"--connect {url!r}: IPv6 addresses are not supported (pymavlink opens IPv4 "
                                      f"sockets only); give an IPv4 address or a host name, e.g. {scheme}:127.0.0.1:"
                                      f"{match['port']}")
        port = int(match["port"])
        if not 1 <= port <= 65535:
            raise MissionPlannerError(f"--connect {url!r}: port {port} is outside 1..65535")
        if baud is not None:
            raise MissionPlannerError(f"--baud applies to serial links only, not {url!r}")
        return ConnectionSpec(text, scheme.lower(), host=match["host"], port=port)
    if text.startswith(("/", "COM", "com", "\\\\.\\")) and ":" not in text.lstrip("\\.:"):
        if baud is not None and baud <= 0:
            raise MissionPlannerError(f"--baud {baud}: must be positive")
        return ConnectionSpec(text, "serial", device=text, baud=baud or 57600)
    raise MissionPlannerError(
        f"--connect {url!r}: not a connection string (udpin:0.0.0.0:14550, udpout:HOST:PORT, "
        "tcp:HOST:5760, or a serial device such as /dev/ttyACM0 with --baud)")


KEY_FILE_MAX_BYTES = 4096


def bounded_waits(timeout_s: float, heartbeat_timeout_s: float) -> tuple[float, float]:
    """(timeout_s, heartbeat wait): both finite and above 0, and the HEARTBEAT wait no longer than the
    bound on the whole operation that includes it (MissionPlannerError otherwise)."""
    for name, value in (("--timeout", timeout_s), ("--heartbeat-timeout", heartbeat_timeout_s)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
            raise MissionPlannerError(f"{name} {value!r}: must be a finite number of seconds above 0")
    return float(timeout_s), float(min(heartbeat_timeout_s, timeout_s))


def load_signing_key(value: str) -> bytes:
    """A 32-byte MAVLink 2 signing key from 64 hex characters or from a file holding them (or 32 raw bytes).

    A file of hex characters other than 64 (32 hex characters is a 16-byte key, or half of one) is
    refused rather than taken as raw bytes: the key would differ from the vehicle's without a word."""
    text = value.strip()
    if re.fullmatch(r"[0-9a-fA-F]{64}", text):
        return bytes.fromhex(text)
    if re.fullmatch(r"[0-9a-fA-F]+", text) and not Path(text).exists():
        raise MissionPlannerError(f"--signing-key: {len(text)} hex characters; a MAVLink 2 key is 32 bytes, "
                                  "64 hex characters")
    path = Path(text).expanduser()
    if not path.is_file():
        raise MissionPlannerError(
            f"--signing-key: neither 64 hex characters nor a readable key file: {value!r}")
    try:
        with path.open("rb") as handle:
            data = handle.read(KEY_FILE_MAX_BYTES + 1)
    except OSError as exc:
        raise MissionPlannerError(f"--signing-key file {str(path)!r}: cannot read: {exc.strerror or exc}") from None
    if len(data) > KEY_FILE_MAX_BYTES:
        raise MissionPlannerError(f"--signing-key file {str(path)!r}: larger than {KEY_FILE_MAX_BYTES} bytes, not a "
                                  "key file")
    stripped = data.strip()
    if re.fullmatch(rb"[0-9a-fA-F]{64}", stripped):
        return bytes.fromhex(stripped.decode())
    if re.fullmatch(rb"[0-9a-fA-F]+", stripped):
        raise MissionPlannerError(
            f"--signing-key file {str(path)!r}: {len(stripped)} hex characters, ambiguous (hex or raw bytes?) and "
            "not a 32-byte key; write the key as 64 hex characters")
    if len(data) == 32:
        return data
    raise MissionPlannerError(
        f"--signing-key file {str(path)!r}: expected 64 hex characters or 32 raw bytes, got {len(data)} bytes")


@dataclass
class Link:
    """An open MAVLink link to one autopilot: the pymavlink connection and the chosen target ids."""

    spec: ConnectionSpec
    conn: Any
    target_system: int
    target_component: int
    autopilot: int  # MAV_AUTOPILOT from the target's HEARTBEAT
    vehicle_type: int
    signing: bool = False
    last_heartbeat_sent: float = field(default=0.0)

    @property
    def is_ardupilot(self) -> bool:
        """True when the target's HEARTBEAT says ArduPilot."""
        return self.autopilot == MAV.MAV_AUTOPILOT_ARDUPILOTMEGA

    @property
    def is_px4(self) -> bool:
        """True when the target's HEARTBEAT says PX4."""
        return self.autopilot == MAV.MAV_AUTOPILOT_PX4

    @property
    def firmware_name(self) -> str:
        """"ardupilot", "px4" or "generic"."""
        return "ardupilot" if self.is_ardupilot else "px4" if self.is_px4 else "generic"

    def send_heartbeat(self, force: bool = False) -> None:
        """Our GCS heartbeat, at most once a second (a udpin peer learns our address from it)."""
        now = time.monotonic()
        if force or now - self.last_heartbeat_sent >= 1.0:
            self.last_heartbeat_sent = now
            self.conn.mav.heartbeat_send(MAV.MAV_TYPE_GCS, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def recv(self, timeout_s: float) -> Any | None:
        """The next message from the target within `timeout_s` (others and bad frames are skipped)."""
        deadline = time.monotonic() + max(0.0, timeout_s)
        while True:
            self.send_heartbeat()
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            try:
                msg = self.conn.recv_match(blocking=True, timeout=min(left, 0.1))
            except (OSError, ConnectionError) as exc:
                raise LinkError(f"{self.spec.url}: link failed: {exc}") from exc
            if msg is None:
                continue
            if msg.get_type() == "BAD_DATA":
                continue
            if msg.get_srcSystem() != self.target_system:
                continue
            return msg

    def close(self) -> None:
        """Close the underlying connection."""
        try:
            self.conn.close()
        except OSError:
            pass


def _is_autopilot_heartbeat(msg: Any) -> bool:
    return (msg.get_type() == "HEARTBEAT" and msg.type != MAV.MAV_TYPE_GCS
            and msg.autopilot != MAV.MAV_AUTOPILOT_INVALID)


def open_link(url: str, baud: int | None = None, target_system: int | None = None,
              target_component: int | None = None, heartbeat_timeout_s: float = 10.0,
              signing_key: bytes | None = None, allow_unsigned: bool = False,
              source_system: int = GCS_SYSTEM_ID, source_component: int = GCS_COMPONENT_ID) -> Link:
    """Open `url`, wait for an autopilot HEARTBEAT and pick its system/component (MavlinkError if none)."""
    spec = parse_url(url, baud)
    if not (math.isfinite(heartbeat_timeout_s) and heartbeat_timeout_s > 0):
        raise MissionPlannerError(f"--heartbeat-timeout {heartbeat_timeout_s!r}: must be a finite number of seconds "
                                  "above 0")
    try:
        conn = mavutil.mavlink_connection(spec.pymavlink_device, baud=spec.baud, source_system=source_system,
                                          source_component=source_component, autoreconnect=False)
    except FileNotFoundError as exc:
        raise MissionPlannerError(f"--connect {url!r}: no such device") from exc
    except (OSError, ConnectionError) as exc:
        if spec.scheme == "serial":
            raise MissionPlannerError(f"--connect {url!r}: cannot open serial device: {exc}") from exc
        raise LinkError(f"{url}: cannot open link: {exc}") from exc
    except ValueError as exc:  # pymavlink's own refusal of a device string
        raise MissionPlannerError(f"--connect {url!r}: {exc}") from None
    if signing_key is not None:
        allow = (lambda _mav, _msgid: True) if allow_unsigned else None
        conn.setup_signing(signing_key, sign_outgoing=True, allow_unsigned_callback=allow)
    link = Link(spec, conn, 0, 0, 0, 0, signing=signing_key is not None)
    deadline = time.monotonic() + heartbeat_timeout_s
    seen: set[tuple[int, int]] = set()
    while time.monotonic() < deadline:
        link.send_heartbeat()
        try:
            msg = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
        except (OSError, ConnectionError) as exc:
            conn.close()
            raise LinkError(f"{url}: link failed while waiting for HEARTBEAT: {exc}") from exc
        if msg is None or not _is_autopilot_heartbeat(msg):
            continue
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        seen.add((sysid, compid))
        if target_system is not None and sysid != target_system:
            continue
        if target_component is not None and compid != target_component:
            continue
        link.target_system, link.target_component = sysid, compid
        link.autopilot, link.vehicle_type = msg.autopilot, msg.type
        return link
    conn.close()
    if seen and target_system is not None:
        others = ", ".join(f"{s}/{c}" for s, c in sorted(seen))
        raise LinkError(f"{url}: no HEARTBEAT from system {target_system} within {heartbeat_timeout_s:g} s "
                           f"(autopilots seen: {others}); check --target-system")
    hint = " (is the signing key right?)" if signing_key is not None else ""
    raise LinkError(f"{url}: no autopilot HEARTBEAT within {heartbeat_timeout_s:g} s{hint}")
