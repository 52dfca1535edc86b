"""Flight-log readers: ArduPilot DataFlash `.BIN`, MAVLink `.tlog` and PX4 `.ulg` → one `FlightLog`.

Every reader returns the same thing: a position track (time s, lat, lon, alt AMSL m), roll and climb
rate where the log has them, the armed intervals, the intervals flown in the autopilot's mission mode
(ArduPilot AUTO = mode 10; PX4 AUTO.MISSION = nav_state 3 / main mode 4 sub mode 4), and the
MISSION_ITEM_REACHED events (mission sequence number, time). Times are the vehicle's boot time in
seconds (sim seconds in SITL) in all three formats.

Only the message types needed are decoded. A file that is not a log, is empty, or has no position data
raises `LogError` (a `MissionPlannerError`, exit status 2) naming the file and what is missing.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mission_planner.errors import LogError, MissionPlannerError

# MAV_TYPE values that are multicopters / helicopters (not fixed-wing capable).
MULTICOPTER_TYPES = {2: "quadrotor", 3: "coaxial", 4: "helicopter", 13: "hexarotor", 14: "octorotor",
                     15: "tricopter"}
ARDUPLANE_AUTO = 10
PX4_NAV_AUTO_MISSION = 3
PX4_ARMING_ARMED = 2
PX4_MAIN_AUTO, PX4_SUB_MISSION = 4, 4


@dataclass
class FlightLog:
    """A flight log reduced to what validation needs. Intervals are lists of (t_start, t_end) in s."""

    path: str
    format: str  # "bin", "tlog", "ulg"
    t_s: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    alt_amsl_m: np.ndarray
    roll_deg: tuple[np.ndarray, np.ndarray] | None = None  # (t_s, roll) on its own time base
    climb_ms: np.ndarray | None = None  # on t_s (positive up)
    armed: list[tuple[float, float]] = field(default_factory=list)
    auto: list[tuple[float, float]] = field(default_factory=list)
    reached: list[tuple[int, float]] = field(default_factory=list)  # (mission seq, t)
    autopilot: str | None = None  # "ardupilot", "px4" or None
    vehicle_type: int | None = None  # MAV_TYPE
    vehicle_name: str = ""
    params: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    has_arming: bool = True
    has_modes: bool = True

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0]) if len(self.t_s) else 0.0


def read_log(path: str | Path) -> FlightLog:
    """Read a .BIN / .tlog / .ulg flight log (by content, falling back on the suffix)."""
    from mission_planner.export.atomic import MAX_LOG_BYTES, check_input_file

    path = Path(path)
    try:
        folder = path.is_dir()
    except OSError:  # a name too long to look up (Path.is_dir raises ENAMETOOLONG): check_input_file says so
        folder = False
    if folder:
        raise LogError(f"{path}: is a directory, not a log file")
    check_input_file(path, MAX_LOG_BYTES, "log file", LogError)  # no FIFO, device, loop or huge file
    try:
        with open(path, "rb") as fh:
            head = fh.read(16)
    except OSError as exc:
        raise LogError(f"{path}: cannot read ({exc.strerror})") from None
    if not head:
        raise LogError(f"{path}: empty file")
    if head.startswith(b"ULog\x01\x12\x35"):
        reader = _read_ulg
    elif head[:2] == b"\xa3\x95":
        reader = _read_bin
    else:
        suffix = path.suffix.lower()
        if suffix == ".tlog" or (len(head) > 8 and head[8] in (0xFE, 0xFD)):
            reader = _read_tlog
        elif suffix in (".bin", ".log"):
            reader = _read_bin
        elif suffix == ".ulg":
            reader = _read_ulg
        else:
            raise LogError(f"{path}: not a DataFlash .BIN, MAVLink .tlog or PX4 .ulg log")
    sink = _Sink()
    try:
        # pymavlink prints a line per corrupt record ("bad header", "Skipped N bad bytes", "Unsupported
        # format char") to stdout and stderr: counted here, said once in the notes, never mixed into ours
        with _quiet(sink):
            log = reader(path)
    except LogError:
        raise
    except MissionPlannerError as exc:
        raise LogError(f"{path}: {exc}") from None
    except Exception as exc:  # a corrupt file inside a third-party parser
        raise LogError(f"{path}: cannot parse the log ({type(exc).__name__}: {exc})") from None
    if sink.lines:  # pymavlink stops or resynchronises at a damaged record: what follows is lost or doubtful
        raise LogError(f"{path}: damaged log: the parser reported {sink.lines} corrupt record(s) (first: "
                       f"{sink.first.strip()[:120]!r}); a damaged log is not validated")
    _finish(log)
    return log


def _flush_c_stdio() -> None:
    with contextlib.suppress(Exception):
        import ctypes

        ctypes.CDLL(None).fflush(None)


@contextlib.contextmanager
def _quiet(sink: _Sink):
    """Python's sys.stdout/sys.stderr into `sink`, and file descriptors 1 and 2 (where pymavlink's compiled
    indexer prints with printf) into a temporary file whose lines are added to `sink.lines`."""
    import sys
    import tempfile

    for stream in (sys.stdout, sys.stderr, sys.__stdout__, sys.__stderr__):
        with contextlib.suppress(Exception):
            stream.flush()
    _flush_c_stdio()
    saved = []
    spill = None
    try:
        spill = tempfile.TemporaryFile()
        for fd in (1, 2):
            try:
                saved.append((fd, os.dup(fd)))
            except OSError:
                continue
            os.dup2(spill.fileno(), fd)
    except OSError:
        pass
    try:
        with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
            yield sink
    finally:
        _flush_c_stdio()
        for fd, copy in saved:
            with contextlib.suppress(OSError):
                os.dup2(copy, fd)
            with contextlib.suppress(OSError):
                os.close(copy)
        if spill is not None:
            with contextlib.suppress(OSError):
                spill.seek(0)
                data = spill.read(1 << 20)
                if not sink.first.strip():
                    sink.first = data[:200].decode("utf-8", "replace").split("\n", 1)[0]
                sink.lines += data.count(b"\n") + (1 if data and not data.endswith(b"\n") else 0)
            spill.close()


class _Sink:
    """A text stream that keeps nothing but the count of lines written to it."""

    def __init__(self) -> None:
        self.lines = 0
        self.first = ""
        self._open = False

    def write(self, text: str) -> int:
        if not self.first.strip():
            self.first += str(text)[:200]
        for part in str(text).split("\n")[:-1] if "\n" in str(text) else ():
            if part or self._open:
                self.lines += 1
            self._open = False
        tail = str(text).rsplit("\n", 1)[-1]
        self._open = self._open or bool(tail)
        return len(text)

    def flush(self) -> None:
        pass

    def isatty(self) -> bool:
        return False


# --------------------------------------------------------------------------------------------------
def _intervals(times: list[float], states: list[bool], t_end: float) -> list[tuple[float, float]]:
    """Intervals where a piecewise-constant boolean state is True."""
    out: list[tuple[float, float]] = []
    start = None
    for t, s in zip(times, states, strict=False):
        if s and start is None:
            start = t
        elif not s and start is not None:
            out.append((start, t))
            start = None
    if start is not None:
        out.append((start, max(t_end, start)))
    return out


def _dedupe_reached(events: list[tuple[int, float]]) -> list[tuple[int, float]]:
    """First report of each consecutive run of the same seq (PX4 repeats them at 1 Hz)."""
    out: list[tuple[int, float]] = []
    for seq, t in events:
        if out and out[-1][0] == seq:
            continue
        if any(s == seq for s, _ in out):
            continue
        out.append((int(seq), float(t)))
    return out


def _finish(log: FlightLog) -> None:
    if len(log.t_s) == 0:
        raise LogError(f"{log.path}: no position data (no GPS/POS, GLOBAL_POSITION_INT or "
                       f"vehicle_global_position/vehicle_gps_position records)")
    order = np.argsort(log.t_s, kind="stable")
    t, lat, lon, alt = (np.asarray(a, float)[order] for a in (log.t_s, log.lat, log.lon, log.alt_amsl_m))
    keep = np.isfinite(lat) & np.isfinite(lon) & np.isfinite(alt) & ~((lat == 0) & (lon == 0))
    keep &= (np.abs(lat) <= 90) & (np.abs(lon) <= 180)
    if len(t) > 1:
        keep &= np.concatenate([[True], np.diff(t) > 0])
    t, lat, lon, alt = t[keep], lat[keep], lon[keep], alt[keep]
    if log.climb_ms is not None:
        log.climb_ms = np.asarray(log.climb_ms, float)[order][keep] if len(log.climb_ms) == len(order) else None
    if len(t) == 0:
        raise LogError(f"{log.path}: no valid position fix in the log")
    log.t_s, log.lat, log.lon, log.alt_amsl_m = t, lat, lon, alt
    if log.climb_ms is None and len(t) > 2:
        log.climb_ms = _climb_rate(t, alt)
    log.reached = _dedupe_reached(sorted(log.reached, key=lambda e: e[1]))


def _climb_rate(t: np.ndarray, alt: np.ndarray, window_s: float = 1.0) -> np.ndarray:
    """Climb rate (m/s) by central differences over about `window_s` either side."""
    lo = np.searchsorted(t, t - window_s, side="left")
    hi = np.searchsorted(t, t + window_s, side="right") - 1
    lo = np.clip(lo, 0, len(t) - 1)
    hi = np.clip(hi, 0, len(t) - 1)
    dt = t[hi] - t[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = np.where(dt > 0, (alt[hi] - alt[lo]) / np.where(dt > 0, dt, 1.0), 0.0)
    return rate


# --------------------------------------------------------------------------------------------------
_REACHED_RE = re.compile(r"Reached (?:waypoint|command) #(\d+)")
_MISSION_RE = re.compile(r"^Mission: (\d+) ")


def _read_bin(path: Path) -> FlightLog:
    import importlib

    from mission_planner.mavlink import mav2  # noqa: F401  (before DFReader imports mavutil itself)

    DFReader = importlib.import_module("pymavlink.DFReader")

    try:
        reader = DFReader.DFReader_binary(str(path), zero_time_base=False)
    except Exception as exc:
        raise LogError(f"{path}: not a readable DataFlash log ({type(exc).__name__}: {exc})") from None
    types = ["GPS", "POS", "ATT", "MODE", "ARM", "EV", "MSG", "CMD", "PARM", "VER"]
    gps: list[tuple[float, float, float, float]] = []
    pos: list[tuple[float, float, float, float]] = []
    att_t: list[float] = []
    att_r: list[float] = []
    mode_t: list[float] = []
    mode_auto: list[bool] = []
    arm_t: list[float] = []
    arm_s: list[bool] = []
    ev_t: list[float] = []
    ev_s: list[bool] = []
    reached: list[tuple[int, float]] = []
    params: dict[str, float] = {}
    name = ""
    current_item = None
    t_last = 0.0
    while True:
        try:
            m = reader.recv_match(type=types)
        except Exception:  # truncated record at the end
            break
        if m is None:
            break
        typ = m.get_type()
        d = m.to_dict()
        t = d.get("TimeUS")
        if t is None:
            if typ == "PARM":
                params[str(d.get("Name"))] = float(d.get("Value", math.nan))
            continue
        t = float(t) * 1e-6
        t_last = max(t_last, t)
        if typ == "GPS":
            if d.get("I", 0) == 0 and d.get("Status", 0) >= 3:
                gps.append((t, d["Lat"], d["Lng"], d["Alt"]))
        elif typ == "POS":
            pos.append((t, d["Lat"], d["Lng"], d["Alt"]))
        elif typ == "ATT":
            att_t.append(t)
            att_r.append(float(d.get("Roll", math.nan)))
        elif typ == "MODE":
            mode_t.append(t)
            mode_auto.append(int(d.get("ModeNum", d.get("Mode", -1))) == ARDUPLANE_AUTO)
        elif typ == "ARM":
            arm_t.append(t)
            arm_s.append(bool(d.get("ArmState", 0)))
        elif typ == "EV":
            if d.get("Id") in (10, 11):
                ev_t.append(t)
                ev_s.append(d.get("Id") == 10)
        elif typ == "MSG":
            text = str(d.get("Message", ""))
            if not name and text.startswith(("ArduPlane", "ArduCopter", "ArduRover", "ArduSub", "Blimp",
                                             "AntennaTracker", "ArduHeli")):
                name = text
            mm = _MISSION_RE.match(text)
            if mm:
                current_item = int(mm.group(1))
            mr = _REACHED_RE.search(text)
            if mr:
                reached.append((int(mr.group(1)), t))
            elif text.startswith("Takeoff complete") and current_item is not None:
                reached.append((current_item, t))
        elif typ == "PARM":
            params[str(d.get("Name"))] = float(d.get("Value", math.nan))
        elif typ == "VER" and not name:
            name = str(d.get("FWS", "") or "")
    track = pos if pos else gps
    notes = []
    if not pos and gps:
        notes.append("position from GPS records (no POS)")
    arr = np.array(track, float).reshape(-1, 4)
    log = FlightLog(str(path), "bin", arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3], notes=notes, params=params)
    if att_t:
        log.roll_deg = (np.array(att_t), np.array(att_r))
    if not arm_t and ev_t:
        arm_t, arm_s = ev_t, ev_s
    if arm_t and not arm_s[0] and len(arr):
        # The first arming record is a disarm: the log began armed. ArduPilot with LOG_DISARMED 0 starts
        # logging when it arms, and the ARM record of that moment can be missing (seen in ArduPlane SITL:
        # a 48-minute flight whose log held only the final forced disarm).
        arm_t, arm_s = [float(arr[0, 0]), *arm_t], [True, *arm_s]
        log.notes.append("armed when the log began (its first arming record is a disarm)")
    log.has_arming = bool(arm_t)
    log.armed = _intervals(arm_t, arm_s, t_last)
    log.has_modes = bool(mode_t)
    log.auto = _intervals(mode_t, mode_auto, t_last)
    log.reached = reached
    log.vehicle_name = name
    log.autopilot = "ardupilot"
    if name.startswith("ArduPlane"):
        log.vehicle_type = 1
    elif name.startswith(("ArduCopter", "ArduHeli")):
        log.vehicle_type = 2
    if "Q_ENABLE" in params and params["Q_ENABLE"] > 0:
        log.vehicle_type = 22
    return log


# --------------------------------------------------------------------------------------------------
TLOG_MAX_BAD = 20  # corrupt frames a tlog may hold (a lossy radio link) before it counts as damaged


def _read_tlog(path: Path) -> FlightLog:
    from mission_planner.mavlink.mav2 import mavutil

    try:
        conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega", robust_parsing=True)
    except Exception as exc:
        raise LogError(f"{path}: not a readable tlog ({type(exc).__name__}: {exc})") from None
    types = ["HEARTBEAT", "GLOBAL_POSITION_INT", "ATTITUDE", "MISSION_ITEM_REACHED", "MISSION_CURRENT",
             "PARAM_VALUE", "BAD_DATA"]
    good = bad = stuck = 0
    last_error_at = -1
    vehicle = None  # (sys, comp)
    autopilot = None
    vtype = None
    track: list[tuple[float, float, float, float, float]] = []
    att_t: list[float] = []
    att_r: list[float] = []
    hb_t: list[float] = []
    hb_armed: list[bool] = []
    hb_auto: list[bool] = []
    reached: list[tuple[int, float]] = []
    current: list[tuple[int, float]] = []
    params: dict[str, float] = {}
    t_boot = None
    try:
        while True:
            try:
                m = conn.recv_match(type=types)
            except Exception:
                # A parse error: go on from where pymavlink got to — but never twice from one place
                # (a fuzzed tlog looped here for ever) and not for long.
                here = conn.f.tell()
                stuck = stuck + 1 if here == last_error_at else 0
                last_error_at = here
                bad += 1
                if stuck or bad > TLOG_MAX_BAD:
                    raise LogError(f"{path}: damaged log: {bad} unreadable record(s) near byte {here}; a damaged "
                                   "log is not validated") from None
                continue
            if m is None:
                break
            typ = m.get_type()
            if typ == "BAD_DATA":
                # Radio telemetry logs carry some corrupt frames; many mean the file itself is damaged.
                bad += 1
                if bad > TLOG_MAX_BAD and bad > 0.01 * good:
                    raise LogError(f"{path}: damaged log: {bad} corrupt record(s) against {good} readable ones "
                                   f"(more than 1 %) by byte {conn.f.tell()}; a damaged log is not validated")
                continue
            good += 1
            src = (m.get_srcSystem(), m.get_srcComponent())
            if typ == "HEARTBEAT":
                if m.autopilot == 8 or m.type == 6 or src[0] == 255:  # a GCS or other non-autopilot
                    continue
                if vehicle is None:
                    vehicle = src
                    autopilot = {3: "ardupilot", 12: "px4"}.get(m.autopilot)
                    vtype = int(m.type)
                if src != vehicle or t_boot is None:
                    continue
                hb_t.append(t_boot)
                hb_armed.append(bool(m.base_mode & 128))
                cm = int(m.custom_mode)
                if autopilot == "px4":
                    hb_auto.append(((cm >> 16) & 0xFF) == PX4_MAIN_AUTO and ((cm >> 24) & 0xFF) == PX4_SUB_MISSION)
                else:
                    hb_auto.append(cm == ARDUPLANE_AUTO)
                continue
            if vehicle is not None and src != vehicle:
                continue
            if vehicle is None and src[0] == 255:
                continue
            if typ == "GLOBAL_POSITION_INT":
                t_boot = m.time_boot_ms * 1e-3
                track.append((t_boot, m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3, -m.vz * 1e-2))
            elif typ == "ATTITUDE":
                t_boot = m.time_boot_ms * 1e-3
                att_t.append(t_boot)
                att_r.append(math.degrees(m.roll))
            elif typ == "MISSION_ITEM_REACHED" and t_boot is not None:
                reached.append((int(m.seq), t_boot))
            elif typ == "MISSION_CURRENT" and t_boot is not None:
                current.append((int(m.seq), t_boot))
            elif typ == "PARAM_VALUE":
                pid = m.param_id if isinstance(m.param_id, str) else m.param_id.decode(errors="replace")
                params[pid.rstrip("\x00")] = float(m.param_value)
    finally:
        try:
            conn.close()
        except Exception:
            pass
    arr = np.array(track, float).reshape(-1, 5)
    t_end = float(arr[-1, 0]) if len(arr) else 0.0
    log = FlightLog(str(path), "tlog", arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3], params=params)
    if len(arr) > 2:
        log.climb_ms = arr[:, 4]
    if att_t:
        log.roll_deg = (np.array(att_t), np.array(att_r))
    log.has_arming = bool(hb_t)
    log.has_modes = bool(hb_t)
    log.armed = _intervals(hb_t, hb_armed, t_end)
    log.auto = _intervals(hb_t, hb_auto, t_end)
    log.reached = reached
    log.autopilot = autopilot
    log.vehicle_type = vtype
    if vehicle is None:
        log.notes.append("no autopilot HEARTBEAT: vehicle type, arming and mode unknown")
    if current:
        log.notes.append(f"MISSION_CURRENT went {' → '.join(str(s) for s in _runs(current))}")
    return log


def _runs(events: list[tuple[int, float]]) -> list[int]:
    out: list[int] = []
    for seq, _ in events:
        if not out or out[-1] != seq:
            out.append(seq)
    return out


# --------------------------------------------------------------------------------------------------
def _read_ulg(path: Path) -> FlightLog:
    from pyulog import ULog

    topics = ["vehicle_global_position", "vehicle_gps_position", "vehicle_attitude", "vehicle_status",
              "mission_result"]
    try:
        ulog = ULog(str(path), topics, True)
    except Exception as exc:
        raise LogError(f"{path}: not a readable ULog ({type(exc).__name__}: {exc})") from None
    data = {}
    for d in ulog.data_list:
        if d.multi_id == 0 or d.name not in data:
            data[d.name] = d.data
    params = {k: float(v) for k, v in ulog.initial_parameters.items()}
    notes: list[str] = []
    track = None
    if "vehicle_global_position" in data and len(data["vehicle_global_position"]["timestamp"]):
        g = data["vehicle_global_position"]
        track = (g["timestamp"] * 1e-6, g["lat"].astype(float), g["lon"].astype(float), g["alt"].astype(float))
    elif "vehicle_gps_position" in data and len(data["vehicle_gps_position"]["timestamp"]):
        g = data["vehicle_gps_position"]
        if "latitude_deg" in g:
            lat, lon, alt = g["latitude_deg"], g["longitude_deg"], g["altitude_msl_m"]
        else:  # old schema: int 1e-7 deg, mm
            lat, lon, alt = g["lat"] * 1e-7, g["lon"] * 1e-7, g["alt"] * 1e-3
        fix = g.get("fix_type")
        sel = np.ones(len(lat), bool) if fix is None else fix >= 3
        track = (g["timestamp"][sel] * 1e-6, np.asarray(lat, float)[sel], np.asarray(lon, float)[sel],
                 np.asarray(alt, float)[sel])
        notes.append("position from vehicle_gps_position (no vehicle_global_position)")
    if track is None:
        track = (np.zeros(0),) * 4
    log = FlightLog(str(path), "ulg", *track, params=params, notes=notes)
    t_end = float(ulog.last_timestamp) * 1e-6
    if "vehicle_attitude" in data:
        a = data["vehicle_attitude"]
        q0, q1, q2, q3 = (a[f"q[{k}]"] for k in range(4))
        roll = np.degrees(np.arctan2(2 * (q0 * q1 + q2 * q3), 1 - 2 * (q1 * q1 + q2 * q2)))
        log.roll_deg = (a["timestamp"] * 1e-6, roll)
    if "vehicle_status" in data:
        s = data["vehicle_status"]
        ts = list(s["timestamp"] * 1e-6)
        log.armed = _intervals(ts, list(s["arming_state"] == PX4_ARMING_ARMED), t_end)
        log.auto = _intervals(ts, list(s["nav_state"] == PX4_NAV_AUTO_MISSION), t_end)
    else:
        log.has_arming = log.has_modes = False
    if "mission_result" in data:
        mr = data["mission_result"]
        prev = None
        for t, seq in zip(mr["timestamp"] * 1e-6, mr["seq_reached"], strict=False):
            if seq >= 0 and seq != prev:
                log.reached.append((int(seq), float(t)))
            prev = seq
    log.autopilot = "px4"
    mav_type = params.get("MAV_TYPE")
    log.vehicle_type = int(mav_type) if mav_type is not None else None
    if log.vehicle_type is None and "vehicle_status" in data and "vehicle_type" in data["vehicle_status"]:
        vt = int(data["vehicle_status"]["vehicle_type"][-1])  # VEHICLE_TYPE_ROTARY_WING 1, FIXED_WING 2
        log.vehicle_type = {1: 2, 2: 1}.get(vt)
    log.vehicle_name = f"PX4 (SYS_AUTOSTART {int(params.get('SYS_AUTOSTART', 0))})"
    return log
