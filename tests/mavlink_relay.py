"""Test helpers for the MAVLink tests: a fault-injecting UDP relay and a real MAVSDK vehicle.

`FaultyRelay` sits between a GCS (which sends to `relay.port`) and a vehicle listening on UDP; it
drops, duplicates, reorders, delays and cuts datagrams with a seeded RNG, on 127.0.0.1 only, and
stops by itself after `lifetime_s`. It records every datagram it saw, in each direction.

`MavsdkVehicle` is MAVSDK's MissionRawServer running as an autopilot component (system 1,
component 1) on udpin://127.0.0.1:PORT: the real vehicle side of the mission protocol.
"""

from __future__ import annotations

import heapq
import random
import select
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

LOOPBACK = "127.0.0.1"


def frame(data: bytes, pad: int = 64) -> tuple[int | None, bytes]:
    """(message id, payload zero-extended to `pad` bytes: MAVLink 2 trims trailing zeros) of one MAVLink 1
    or 2 datagram, or (None, b"") for anything else."""
    if len(data) > 10 and data[0] == 0xFD:
        return int.from_bytes(data[7:10], "little"), data[10:10 + data[1]].ljust(pad, b"\0")
    if len(data) > 6 and data[0] == 0xFE:
        return data[5], data[6:6 + data[1]].ljust(pad, b"\0")
    return None, b""


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


@dataclass
class Faults:
    """Fault settings: probabilities in 0..1, delays in seconds, cut after N datagrams (both ways)."""

    drop: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0  # hold a datagram back until the next one in that direction has gone
    delay_s: float = 0.0
    jitter_s: float = 0.0
    cut_after: int | None = None
    seed: int = 1
    tamper: Callable[[int, bytes], bytes] | None = None  # (direction 0 = to vehicle, datagram) → datagram
    drop_if: Callable[[int, bytes], bool] | None = None  # targeted drops: (direction, datagram) → drop it
    duplicate_if: Callable[[int, bytes], bool] | None = None  # targeted duplicates, likewise


@dataclass
class Counters:
    """What the relay did."""

    seen: int = 0
    forwarded: int = 0
    dropped: int = 0
    duplicated: int = 0
    reordered: int = 0
    cut: int = 0


@dataclass
class FaultyRelay:
    """A UDP relay GCS ⇄ vehicle on loopback with injected faults (run as a context manager)."""

    vehicle_port: int | None  # None: the vehicle sends to `vehicle_side_port` first (a udpclient serial port)
    faults: Faults = field(default_factory=Faults)
    lifetime_s: float = 120.0
    vehicle_side_port: int = 0  # the relay's own port towards the vehicle (0: any free one)

    def __post_init__(self) -> None:
        self.rng = random.Random(self.faults.seed)
        self.counters = Counters()
        self.to_vehicle: list[bytes] = []  # datagrams the GCS sent (before faults)
        self.to_gcs: list[bytes] = []  # datagrams the vehicle sent (before faults)
        self._gcs_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._gcs_sock.bind((LOOPBACK, 0))
        self._veh_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._veh_sock.bind((LOOPBACK, self.vehicle_side_port))
        self.vehicle_side_port = self._veh_sock.getsockname()[1]
        self.port = self._gcs_sock.getsockname()[1]
        self._gcs_addr: tuple[str, int] | None = None
        self._veh_addr: tuple[str, int] | None = None if self.vehicle_port is None else (LOOPBACK, self.vehicle_port)
        self._queue: list[tuple[float, int, socket.socket, bytes, tuple[str, int]]] = []
        self._held: dict[int, tuple[bytes, tuple[str, int]] | None] = {0: None, 1: None}
        self._tick = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="faulty-relay", daemon=True)
        self._lock = threading.Lock()

    @property
    def url(self) -> str:
        """The pymavlink connection string a GCS uses to talk through the relay."""
        return f"udpout:{LOOPBACK}:{self.port}"

    def __enter__(self) -> FaultyRelay:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def stop(self) -> None:
        """Stop forwarding and close the sockets."""
        self._stop.set()
        self._thread.join(timeout=5)
        self._gcs_sock.close()
        self._veh_sock.close()

    def set_faults(self, faults: Faults) -> None:
        """Change the faults while running."""
        with self._lock:
            self.faults = faults

    def _schedule(self, sock: socket.socket, data: bytes, addr: tuple[str, int], direction: int) -> None:
        f = self.faults
        c = self.counters
        c.seen += 1
        if f.cut_after is not None and c.seen > f.cut_after:
            c.cut += 1
            return
        if self.rng.random() < f.drop or (f.drop_if is not None and f.drop_if(direction, data)):
            c.dropped += 1
            return
        if f.tamper is not None:
            data = f.tamper(direction, data)
        targeted = f.duplicate_if is not None and f.duplicate_if(direction, data)
        copies = 2 if self.rng.random() < f.duplicate or targeted else 1
        c.duplicated += copies - 1
        if self.rng.random() < f.reorder and self._held[direction] is None:
            self._held[direction] = (data, addr)
            c.reordered += 1
            return
        now = time.monotonic()
        for _ in range(copies):
            when = now + f.delay_s + (self.rng.random() * f.jitter_s if f.jitter_s else 0.0)
            self._tick += 1
            heapq.heappush(self._queue, (when, self._tick, sock, data, addr))
        held = self._held[direction]
        if held is not None:  # the held-back datagram now goes after this one
            self._held[direction] = None
            self._tick += 1
            heapq.heappush(self._queue, (now + f.delay_s + 0.001, self._tick, sock, held[0], held[1]))

    def _run(self) -> None:
        end = time.monotonic() + self.lifetime_s
        while not self._stop.is_set() and time.monotonic() < end:
            timeout = 0.02
            if self._queue:
                timeout = max(0.0, min(timeout, self._queue[0][0] - time.monotonic()))
            readable, _, _ = select.select([self._gcs_sock, self._veh_sock], [], [], timeout)
            with self._lock:
                for sock in readable:
                    try:
                        data, addr = sock.recvfrom(65535)
                    except OSError:
                        continue
                    if sock is self._gcs_sock:
                        self._gcs_addr = addr
                        if self._veh_addr is None:
                            continue  # no vehicle heard yet: nowhere to send it
                        self.to_vehicle.append(data)
                        self._schedule(self._veh_sock, data, self._veh_addr, 0)
                    else:
                        if self.vehicle_port is None:
                            self._veh_addr = addr
                        if self._gcs_addr is None:
                            continue
                        self.to_gcs.append(data)
                        self._schedule(self._gcs_sock, data, self._gcs_addr, 1)
                now = time.monotonic()
                while self._queue and self._queue[0][0] <= now:
                    _, _, out, data, addr = heapq.heappop(self._queue)
                    try:
                        out.sendto(data, addr)
                        self.counters.forwarded += 1
                    except OSError:
                        pass


class MavsdkVehicle:
    """MAVSDK MissionRawServer as autopilot 1/1 on udpin://127.0.0.1:PORT (a real vehicle side)."""

    def __init__(self, port: int | None = None, timeout_s: float | None = None) -> None:
        """`timeout_s` sets MAVSDK's own protocol timeout (default 0.5 s; it re-requests after it)."""
        import ctypes

        from mavsdk import ComponentType, Configuration, Mavsdk
        from mavsdk.plugins.mission_raw_server import MissionRawServer

        self.port = port or free_udp_port()
        self.mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.AUTOPILOT))
        if timeout_s is not None:  # Mavsdk::set_timeout_s, in the C library but not wrapped in Python
            lib = self.mavsdk._lib
            lib.mavsdk_set_timeout_s.argtypes = [ctypes.c_void_p, ctypes.c_double]
            lib.mavsdk_set_timeout_s(self.mavsdk._handle, timeout_s)
        result = self.mavsdk.add_any_connection(f"udpin://{LOOPBACK}:{self.port}")
        if int(result) != 0:
            raise RuntimeError(f"MAVSDK could not listen on {LOOPBACK}:{self.port}: {result!r}")
        self.server = MissionRawServer(self.mavsdk.server_component())
        self.incoming: list[tuple[str, list]] = []
        self.cleared = 0
        self._event = threading.Event()
        self.server.subscribe_incoming_mission(self._on_incoming)
        self.server.subscribe_clear_all(self._on_clear)
        self.started = time.monotonic()

    def _on_incoming(self, result, plan, _user_data) -> None:
        self.incoming.append((result.name, list(plan.mission_items)))
        self._event.set()

    def _on_clear(self, _data, _user_data) -> None:
        self.cleared += 1

    @property
    def url(self) -> str:
        """The pymavlink connection string that reaches this vehicle directly."""
        return f"udpout:{LOOPBACK}:{self.port}"

    def close(self) -> None:
        """Shut MAVSDK down."""
        self.mavsdk.destroy()
