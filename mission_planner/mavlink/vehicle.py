"""One vehicle client: the MAVLink link to one autopilot, shared by `upload`/`download`/`clear` and `fly`.

`open_vehicle(url, ...)` opens the link (retrying while a SITL's port is not up yet, `open_retry_s`),
keeps a tlog of both directions where asked (`tlog`: pymavlink's format, 8-byte big-endian UNIX µs
then the frame), waits for an autopilot HEARTBEAT and picks its system and component. Then either:

- synchronous use (the mission protocol, `protocol.MissionClient`): `recv` returns the target's next
  message and keeps our GCS heartbeat going at 1 Hz (a udpin peer learns our address from it);
- `follow(terrain)` (a flight): a reader thread keeps `state` (mode, arming, COMMAND_ACKs, parameters,
  MISSION_ITEM_REACHED, STATUSTEXT, position), sends the heartbeat, answers ArduPilot's
  TERRAIN_REQUESTs from a `sitl.terrain_server.TerrainServer`; `command`, `get_param`, `set_param`
  exchange with the vehicle through it.
"""

from __future__ import annotations

import math
import struct
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mission_planner.errors import LinkError, MissionPlannerError
from mission_planner.mavlink.connection import GCS_COMPONENT_ID, GCS_SYSTEM_ID, ConnectionSpec, parse_url
from mission_planner.mavlink.mav2 import MAV, mavutil


@dataclass
class VehicleState:
    """What the vehicle last said, kept by the reader thread of a followed vehicle."""

    base_mode: int = 0
    custom_mode: int = -1
    system_status: int = 0
    boot_s: float = 0.0
    acks: dict[int, tuple[float, int]] = field(default_factory=dict)
    params: dict[str, tuple[float, float]] = field(default_factory=dict)
    reached: dict[int, tuple[float, float]] = field(default_factory=dict)  # seq → (wall, boot s), first report
    current: int = -1
    statustext: list[tuple[float, int, str]] = field(default_factory=list)
    position: tuple[float, float, float, float] | None = None  # lat, lon, alt AMSL, alt relative

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED)


@dataclass
class Vehicle:
    """An open MAVLink link to one autopilot: the pymavlink connection and the chosen target ids."""

    spec: ConnectionSpec
    conn: Any
    target_system: int
    target_component: int
    autopilot: int  # MAV_AUTOPILOT from the target's HEARTBEAT
    vehicle_type: int
    signing: bool = False
    last_heartbeat_sent: float = field(default=0.0)
    state: VehicleState = field(default_factory=VehicleState)
    terrain: Any = None  # a TerrainServer while followed
    error: str | None = None  # what ended the reader thread
    lock: threading.Lock = field(default_factory=threading.Lock)
    _tlog: Any = None
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None

    # --- who it is --------------------------------------------------------------------------------
    @property
    def url(self) -> str:
        return self.spec.url

    @property
    def target(self) -> tuple[int, int]:
        return self.target_system, self.target_component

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

    # --- synchronous use --------------------------------------------------------------------------
    def send(self, method: str, *args) -> None:
        """`conn.mav.<method>(*args)`, serialised with the reader thread's own sends."""
        with self.lock:
            getattr(self.conn.mav, method)(*args)

    def send_heartbeat(self, force: bool = False) -> None:
        """Our GCS heartbeat, at most once a second (a udpin peer learns our address from it)."""
        now = time.monotonic()
        if force or now - self.last_heartbeat_sent >= 1.0:
            self.last_heartbeat_sent = now
            self.send("heartbeat_send", MAV.MAV_TYPE_GCS, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0)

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

    # --- followed: a reader thread keeps the state ------------------------------------------------
    def follow(self, terrain=None) -> Vehicle:
        """Start the reader thread (and serve `terrain` to ArduPilot's TERRAIN_REQUESTs)."""
        self.terrain = terrain
        self._thread = threading.Thread(target=self._read, name="mavlink-reader", daemon=True)
        self._thread.start()
        return self

    def _read(self) -> None:
        while not self._stop.is_set():
            try:
                self.send_heartbeat()
                msg = self.conn.recv_match(blocking=True, timeout=0.1)
            except (OSError, ConnectionError) as exc:
                self.error = f"link failed: {exc}"
                return
            except Exception:  # noqa: BLE001  a frame pymavlink cannot parse must not end the flight
                continue
            if msg is None or msg.get_type() == "BAD_DATA" or msg.get_srcSystem() != self.target_system:
                continue
            self._observe(msg)

    def _observe(self, msg) -> None:
        kind = msg.get_type()
        s = self.state
        now = time.monotonic()
        boot = getattr(msg, "time_boot_ms", None)
        if boot is not None:
            s.boot_s = boot / 1000.0
        if kind == "HEARTBEAT" and msg.get_srcComponent() == self.target_component:
            s.base_mode, s.custom_mode, s.system_status = msg.base_mode, msg.custom_mode, msg.system_status
        elif kind == "COMMAND_ACK":
            s.acks[msg.command] = (now, msg.result)
        elif kind == "PARAM_VALUE":
            name = msg.param_id.decode() if isinstance(msg.param_id, bytes) else msg.param_id
            s.params[name.rstrip("\x00")] = (float(msg.param_value), now)
        elif kind == "MISSION_ITEM_REACHED":
            s.reached.setdefault(int(msg.seq), (now, s.boot_s))
        elif kind == "MISSION_CURRENT":
            s.current = int(msg.seq)
        elif kind == "STATUSTEXT":
            s.statustext.append((now, int(msg.severity), str(msg.text)))
        elif kind == "GLOBAL_POSITION_INT":
            s.position = (msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3, msg.relative_alt * 1e-3)
        elif kind in ("TERRAIN_REQUEST", "TERRAIN_REPORT") and self.terrain is not None:
            with self.lock:
                self.terrain.handle(msg, self.conn.mav)

    def check(self) -> None:
        """LinkError if the reader thread found the link dead."""
        if self.error:
            raise LinkError(f"{self.spec.url}: {self.error}")

    def command(self, cmd: int, *params: float, timeout_s: float = 3.0, tries: int = 3) -> int | None:
        """COMMAND_LONG, resent up to `tries` times; the MAV_RESULT of its COMMAND_ACK, or None (followed)."""
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        for attempt in range(tries):
            sent = time.monotonic()
            self.send("command_long_send", self.target_system, self.target_component, cmd, attempt, *p)
            while time.monotonic() - sent < timeout_s:
                ack = self.state.acks.get(cmd)
                if ack and ack[0] >= sent:
                    return ack[1]
                self.check()
                time.sleep(0.05)
        return None

    def get_param(self, name: str, timeout_s: float = 3.0) -> float | None:
        """PARAM_REQUEST_READ and the value the vehicle reports (None if it does not; followed)."""
        return self._param_exchange(name, timeout_s, "param_request_read_send", name.encode(), -1)

    def set_param(self, name: str, value: float, timeout_s: float = 3.0) -> float | None:
        """PARAM_SET and the value the vehicle echoes (None if it does not; followed)."""
        return self._param_exchange(name, timeout_s, "param_set_send", name.encode(), float(value),
                                    MAV.MAV_PARAM_TYPE_REAL32)

    def _param_exchange(self, name: str, timeout_s: float, message: str, *args) -> float | None:
        """Send `message` up to three times until a PARAM_VALUE for `name` newer than the request arrives."""
        for _ in range(3):
            sent = time.monotonic()
            self.send(message, self.target_system, self.target_component, *args)
            while time.monotonic() - sent < timeout_s / 3:
                got = self.state.params.get(name)
                if got and got[1] >= sent:
                    return got[0]
                time.sleep(0.05)
        return None

    # --- closing ------------------------------------------------------------------------------------
    def close(self) -> None:
        """Stop the reader thread, close the connection and the tlog."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        try:
            self.conn.close()
        except OSError:
            pass
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None


def _is_autopilot_heartbeat(msg: Any) -> bool:
    return (msg.get_type() == "HEARTBEAT" and msg.type != MAV.MAV_TYPE_GCS
            and msg.autopilot != MAV.MAV_AUTOPILOT_INVALID)


def _connect(url: str, spec: ConnectionSpec, source_system: int, source_component: int, open_retry_s: float):
    """pymavlink's connection for `spec`, retried for `open_retry_s` while refused (a SITL starting)."""
    deadline = time.monotonic() + max(0.0, open_retry_s)
    while True:
        try:
            return mavutil.mavlink_connection(spec.pymavlink_device, baud=spec.baud, source_system=source_system,
                                              source_component=source_component, autoreconnect=False,
                                              **({"retries": 0} if open_retry_s > 0 else {}))
        except FileNotFoundError as exc:
            raise MissionPlannerError(f"--connect {url!r}: no such device") from exc
        except (OSError, ConnectionError) as exc:
            if spec.scheme == "serial":
                raise MissionPlannerError(f"--connect {url!r}: cannot open serial device: {exc}") from exc
            if time.monotonic() >= deadline:
                raise LinkError(f"{url}: cannot open link: {exc}") from exc
            time.sleep(0.5)
        except ValueError as exc:  # pymavlink's own refusal of a device string
            raise MissionPlannerError(f"--connect {url!r}: {exc}") from None


def open_vehicle(url: str, baud: int | None = None, target_system: int | None = None,
                 target_component: int | None = None, heartbeat_timeout_s: float = 10.0,
                 signing_key: bytes | None = None, allow_unsigned: bool = False,
                 source_system: int = GCS_SYSTEM_ID, source_component: int = GCS_COMPONENT_ID,
                 open_retry_s: float = 0.0, tlog: Path | None = None) -> Vehicle:
    """Open `url`, wait for an autopilot HEARTBEAT and pick its system/component (LinkError if none).
    `tlog`: every message both ways is written there from the first one on."""
    spec = parse_url(url, baud)
    if not (math.isfinite(heartbeat_timeout_s) and heartbeat_timeout_s > 0):
        raise MissionPlannerError(f"--heartbeat-timeout {heartbeat_timeout_s!r}: must be a finite number of seconds "
                                  "above 0")
    conn = _connect(url, spec, source_system, source_component, open_retry_s)
    if signing_key is not None:
        allow = (lambda _mav, _msgid: True) if allow_unsigned else None
        conn.setup_signing(signing_key, sign_outgoing=True, allow_unsigned_callback=allow)
    vehicle = Vehicle(spec, conn, 0, 0, 0, 0, signing=signing_key is not None)
    if tlog is not None:
        vehicle._tlog = open(tlog, "wb")
        conn.logfile = vehicle._tlog  # pymavlink logs every message received, with its timestamp

        def log_sent(msg, *_args, **_kw) -> None:
            f = vehicle._tlog
            if f is not None and not f.closed:
                f.write(struct.pack(">Q", int(time.time() * 1.0e6)) + msg.get_msgbuf())

        conn.mav.set_send_callback(log_sent)
    deadline = time.monotonic() + heartbeat_timeout_s
    seen: set[tuple[int, int]] = set()
    while time.monotonic() < deadline:
        vehicle.send_heartbeat()
        try:
            msg = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
        except (OSError, ConnectionError) as exc:
            vehicle.close()
            raise LinkError(f"{url}: link failed while waiting for HEARTBEAT: {exc}") from exc
        if msg is None or not _is_autopilot_heartbeat(msg):
            continue
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        seen.add((sysid, compid))
        if target_system is not None and sysid != target_system:
            continue
        if target_component is not None and compid != target_component:
            continue
        vehicle.target_system, vehicle.target_component = sysid, compid
        vehicle.autopilot, vehicle.vehicle_type = msg.autopilot, msg.type
        return vehicle
    vehicle.close()
    if seen and target_system is not None:
        others = ", ".join(f"{s}/{c}" for s, c in sorted(seen))
        raise LinkError(f"{url}: no HEARTBEAT from system {target_system} within {heartbeat_timeout_s:g} s "
                        f"(autopilots seen: {others}); check --target-system")
    hint = " (is the signing key right?)" if signing_key is not None else ""
    raise LinkError(f"{url}: no autopilot HEARTBEAT within {heartbeat_timeout_s:g} s{hint}")
