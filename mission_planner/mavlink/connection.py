"""MAVLink connection strings (`parse_url`), time bounds and signing keys; the link itself is
`vehicle.Vehicle`."""

from __future__ import annotations

import math
import re
import stat
from dataclasses import dataclass
from pathlib import Path

from mission_planner.errors import MissionPlannerError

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
    from mission_planner.export.atomic import stat_or_none

    if re.fullmatch(r"[0-9a-fA-F]+", text) and stat_or_none(text) is None:
        raise MissionPlannerError(f"--signing-key: {len(text)} hex characters; a MAVLink 2 key is 32 bytes, "
                                  "64 hex characters")
    path = Path(text).expanduser()
    st = stat_or_none(path)
    if st is None or not stat.S_ISREG(st.st_mode):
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
