"""Fly a mission in SITL (or on a vehicle already running): upload and verify, arm, AUTO, follow, log.

`fly(scenario, mission, sitl="arduplane" | "px4" | None, url=None, ...)`:

1. With `sitl`: start it at the scenario's start (`runner`), with the vehicle's parameters (`params`),
   and follow it on its main MAVLink port while the upload goes over a second one. With `url`: upload
   over `url` first (through `mission_planner.mavlink.upload`, which verifies item by item), then
   follow on `url`.
2. Every message both ways goes into `flight.tlog` (pymavlink's tlog: 8-byte big-endian UNIX µs + frame).
3. ArduPilot: TERRAIN_REQUESTs are answered from the scenario's DEM all along (`terrain_server`); a
   mission with terrain-frame (10/11) items is not put in AUTO until TERRAIN_REPORT says nothing is
   pending and TERRAIN_CHECK finds terrain under every such item.
4. Arm, retried within a bound, every new pre-arm STATUSTEXT shown. ArduPlane: armed in its start
   mode, then AUTO (custom mode 10). PX4: AUTO.MISSION first (DO_SET_MODE base 1, main 4, sub 4), then
   arm. Both run at `speedup` from boot (ArduPlane `--speedup`, PX4 PX4_SIM_SPEED_FACTOR): booting at
   real time took ~25 s of every ArduPlane flight for the EKF and GPS to settle.
5. MISSION_ITEM_REACHED drives a progress bar; the flight ends when the last item that reports (the
   trailing RTL / LOITER_UNLIM never does) is reached, when the vehicle disarms, or at the timeout.
6. A SITL is then force-disarmed (closing its DataFlash / ULog), stopped, and its `.BIN` / `.ulg`
   copied into the output folder with `flight.json` (what happened, when).
"""

from __future__ import annotations

import json
import math
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import mission_planner.mavlink as mp_mavlink
from mission_planner.errors import LinkError, MavlinkError, MissionPlannerError, VehicleRefused
from mission_planner.geodesy import east_north_m
from mission_planner.mavlink.mav2 import mavutil
from mission_planner.mavlink.vehicle import Vehicle, open_vehicle
from mission_planner.mission import (
    DO_LAND_START,
    FRAME_GLOBAL_TERRAIN_ALT,
    FRAME_GLOBAL_TERRAIN_ALT_INT,
    NAV_LAND,
    NAV_LOITER_UNLIM,
    NAV_RETURN_TO_LAUNCH,
    NAV_TAKEOFF,
    Mission,
    positions_amsl,
)
from mission_planner.sitl.params import derive_params
from mission_planner.sitl.runner import SitlProcess, home_for, require_binary
from mission_planner.sitl.terrain_server import TerrainServer
from mission_planner.tracking import HELD_RATE_SHARE

MAV = mavutil.mavlink
GCS_SYSTEM_ID, GCS_COMPONENT_ID = 255, 190
ARDUPLANE_AUTO = 10
PX4_AUTO_MISSION = (4 << 16) | (4 << 24)  # custom_mode: main mode AUTO (4) in bits 16-23, sub MISSION (4) above
FORCE_DISARM = 21196
NEVER_REACHED = {NAV_RETURN_TO_LAUNCH, NAV_LOITER_UNLIM}
PLANE_MODES = {0: "MANUAL", 2: "STABILIZE", 5: "FBWA", 10: "AUTO", 11: "RTL", 12: "LOITER", 15: "GUIDED",
               26: "AUTOLAND"}


@dataclass
class FlightReport:
    """What `fly` did; written as flight.json in the output folder."""

    url: str
    autopilot: str
    sitl: str | None
    home: dict | None
    items: int
    final_seq: int
    reached: list[dict] = field(default_factory=list)  # {seq, boot_s, wall_s}
    completed: bool = False
    ended_by: str = ""
    prearm: list[str] = field(default_factory=list)
    statustext: list[str] = field(default_factory=list)
    params: dict = field(default_factory=dict)
    terrain: str | None = None
    upload: str = ""
    files: dict = field(default_factory=dict)
    timings_s: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def write(self, path: Path) -> Path:
        from mission_planner.export.atomic import atomic_write_text

        return atomic_write_text(path, json.dumps(asdict(self), indent=2, default=str) + "\n")


# --- helpers --------------------------------------------------------------------------------------
def seq_offset(ardupilot: bool) -> int:
    """ArduPilot numbers the planned items from 1 (seq 0 is home); PX4 from 0."""
    return 1 if ardupilot else 0


def final_item_index(mission: Mission) -> int:
    """Index of the last item the vehicle will report reached (a trailing RTL or LOITER_UNLIM never is)."""
    idx = len(mission.items) - 1
    while idx > 0 and mission.items[idx].command in NEVER_REACHED:
        idx -= 1
    return idx


def terrain_items(mission: Mission) -> list[tuple[float, float]]:
    """(lat, lon) of the items flown above the terrain (frame 10/11)."""
    return [(it.x, it.y) for it in mission.items
            if it.frame in (FRAME_GLOBAL_TERRAIN_ALT, FRAME_GLOBAL_TERRAIN_ALT_INT) and it.is_position
            and not (it.x == 0 and it.y == 0)]


def mission_warnings(mission: Mission, firmware: str) -> list[str]:
    """What is known to go wrong when this mission is flown on `firmware`."""
    out = []
    for i, it in enumerate(mission.items):
        if firmware == "ardupilot" and it.command == NAV_TAKEOFF and it.frame in (FRAME_GLOBAL_TERRAIN_ALT,
                                                                                  FRAME_GLOBAL_TERRAIN_ALT_INT):
            out.append(f"item {i + 1}: NAV_TAKEOFF in the terrain frame; ArduPlane completes it at once on the "
                       "runway and then does not leave the ground (give the takeoff relative to home, frame 3)")
    return out


SIH_TOLERANCE_DEG = 15.0


def sih_heading_warning(mission: Mission, home_lat: float, home_lon: float) -> str | None:
    """PX4 SIH always starts facing north (`Sih::init_variables`: an identity attitude; no parameter sets
    it), and PX4 climbs out toward the NAV_TAKEOFF position (`FixedWingModeManager::
    control_auto_takeoff`): a takeoff placed on another bearing is flown with a turn near the ground that
    the proof's straight climb-out did not model. The warning, or None."""
    for it in mission.items:
        if it.command != NAV_TAKEOFF or not (math.isfinite(it.x) and math.isfinite(it.y)) or (it.x == 0 and it.y == 0):
            continue
        east, north = east_north_m((home_lat, home_lon), (it.x, it.y))
        if math.hypot(east, north) < 10.0:
            return None
        bearing = math.degrees(math.atan2(east, north)) % 360.0
        off = min(bearing, 360.0 - bearing)
        if off <= SIH_TOLERANCE_DEG:
            return None
        return (f"PX4 SIH starts facing north, and this mission's takeoff climbs toward {bearing:.0f}°: it will "
                "turn near the ground where the proof modelled a straight climb-out; plan with [mission] "
                "takeoff_heading_deg = 0 to fly it in SIH as proven")
    return None


def sih_ground_warning(mission: Mission, home_alt_m: float) -> str | None:
    """PX4 SIH simulates a flat ground at its home altitude (`Sih::equations_of_motion`: the "fake ground" at
    SIH_LOC_H0), whatever the DEM: items planned at or below it (valleys lower than home) are flown into that
    ground. The warning naming the lowest item, or None."""
    try:
        pos = positions_amsl(mission)
    except ValueError:
        return None
    low = [(alt, i) for i, _, _, alt in pos if mission.items[i].command not in (NAV_TAKEOFF, NAV_LAND)
           and alt < home_alt_m + 10.0]
    if not low:
        return None
    alt, i = min(low)
    return (f"PX4 SIH's ground is flat at the home altitude {home_alt_m:.0f} m AMSL (it knows no DEM): item {i} is "
            f"planned at {alt:.0f} m AMSL and {len(low)} position item(s) within 10 m of that ground or below; the "
            "aircraft will meet SIH's ground there (start the scenario on the lowest ground it crosses, as "
            "examples/px4_sih_valley.toml does)")


# The share of its climb-rate limit (TECS_CLMB_MAX / FW_T_CLMB_MAX) an aircraft holds where the height
# demand asks for the limit (`tracking.HELD_RATE_SHARE`: the 10th percentile of ArduPlane SITL's saturated
# climbs, docs/flights.md), where legs asking for more ended tens of metres below the planned line.
HELD_CLIMB_SHARE = HELD_RATE_SHARE
# PX4's altitude reference climbs at most at FW_T_CLMB_R_SP in auto modes (default 3 m/s, below FW_T_CLMB_MAX:
# `TECSAltitudeReferenceModel::update` takes min(target climb rate, FW_T_CLMB_MAX); the mode manager sets the
# target to FW_T_CLMB_MAX only in takeoffs): its climb limit is the smaller of the two.
CLIMB_PARAMS = {"ardupilot": (("TECS_CLMB_MAX",), "AIRSPEED_CRUISE"),
                "px4": (("FW_T_CLMB_MAX", "FW_T_CLMB_R_SP"), "FW_AIRSPD_TRIM")}


def climb_warnings(mission: Mission, climb_limit_ms: float, airspeed_ms: float) -> list[str]:
    """The legs between position items whose climb, flown at `airspeed_ms`, asks for more than
    HELD_CLIMB_SHARE of the autopilot's climb-rate limit (the takeoff's own climb excepted): there the
    aircraft falls behind the planned line, and the proof's clearance is not what is flown. Terrain-frame
    legs are left out (their target follows the ground)."""
    if not (climb_limit_ms > 0 and airspeed_ms > 0):
        return []
    try:
        pos = positions_amsl(mission)
    except ValueError:
        return []
    items = mission.items
    worst = []
    for (i, la, lo, z), (j, lb, lob, zb) in zip(pos, pos[1:], strict=False):
        if items[j].command == NAV_TAKEOFF or items[j].frame in (FRAME_GLOBAL_TERRAIN_ALT,
                                                                   FRAME_GLOBAL_TERRAIN_ALT_INT):
            continue
        h = math.hypot(*east_north_m((la, lo), (lb, lob)))
        if h < 1.0 or zb <= z:
            continue
        need = (zb - z) / h * airspeed_ms
        if need > HELD_CLIMB_SHARE * climb_limit_ms:
            worst.append((need, i, j, zb - z, h))
    worst.sort(reverse=True)
    return [f"item {i + 1} → {j + 1} climbs {dz:.0f} m over {h:.0f} m: {need:.2f} m/s at {airspeed_ms:g} m/s, "
            f"more than the ~{HELD_CLIMB_SHARE:.0%} of the {climb_limit_ms:.2f} m/s climb limit the aircraft "
            "holds; it will fall behind the planned line there (docs/flights.md)" for need, i, j, dz, h in worst[:3]]


def _climb_limit(link: Vehicle) -> float | None:
    """The vehicle's climb-rate limit in missions (CLIMB_PARAMS: the smaller of PX4's two), None where it does
    not give every parameter."""
    names = CLIMB_PARAMS.get(link.firmware_name)
    limits = [link.get_param(n) for n in names[0]] if names else [None]
    return None if any(x is None for x in limits) else min(float(x) for x in limits)


def _warn_climbs(link: Vehicle, mission: Mission, report: FlightReport, echo) -> None:
    """Read the vehicle's climb limit and cruise speed, and warn where the mission needs more."""
    names = CLIMB_PARAMS.get(link.firmware_name)
    limit = _climb_limit(link)
    speed = link.get_param(names[1]) if names else None
    if limit is None or speed is None:
        return
    for warning in climb_warnings(mission, float(limit), float(speed)):
        report.notes.append(warning)
        echo(f"warning: {warning}")


class _Progress:
    """A click progress bar on a terminal, one line per reached item otherwise."""

    def __init__(self, total: int, show: bool, echo: Callable[[str], None]):
        self.total, self.done, self.echo, self.bar = total, 0, echo, None
        if show:
            import click

            self.bar = click.progressbar(length=total, label="mission", file=sys.stderr, show_pos=True,
                                         item_show_func=lambda s: s)
            self.bar.__enter__()

    def step(self, text: str, n: int) -> None:
        if self.bar is not None:
            self.bar.update(n - self.done, text)
        else:
            self.echo(f"  {text} ({n}/{self.total})")
        self.done = n

    def close(self) -> None:
        if self.bar is not None:
            self.bar.__exit__(None, None, None)
            self.bar = None


# --- the flight -----------------------------------------------------------------------------------
# ArduPlane MASK_LOG_ATTITUDE_MED | GPS | CMD | TECS (ArduPlane/defines.h)
ARDUPLANE_LOG_BITMASK = (1 << 1) | (1 << 2) | (1 << 8) | (1 << 11)
# PX4 SITL runs its MAVLink mission timeouts on the simulated clock (lockstep): beyond this speed-up a
# mission upload from here times out on PX4's side (seen at 20: "Operation timeout", a verify never answered).
PX4_MAX_SPEEDUP = 10.0


def fly(scenario, mission: Mission, *, sitl: str | None = None, url: str | None = None, out_dir: Path,
        timeout_s: float = 900.0, speedup: float = 10.0, arm_timeout_s: float = 120.0,
        terrain_timeout_s: float = 90.0, progress: bool = False,
        echo: Callable[[str], None] = print) -> FlightReport:
    """Fly `mission` in a SITL started here (`sitl`) or on the vehicle at `url`; see the module docstring."""
    if (sitl is None) == (url is None):
        raise MissionPlannerError("fly: give exactly one of --sitl and --connect")
    if not mission.items:
        raise MissionPlannerError("the mission has no items to fly")
    out_dir = Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise MissionPlannerError(f"--out {out_dir}: cannot create the folder: {exc.strerror or exc}") from None
    if sitl is None:
        return _fly_attached(scenario, mission, url, out_dir, timeout_s, progress, echo)
    want = "ardupilot" if sitl == "arduplane" else "px4"
    if mission.firmware and mission.firmware != want:
        raise MissionPlannerError(f"the mission was built for {mission.firmware}; --sitl {sitl} needs one built for "
                                  f"{want} (mission-planner plan --firmware {want})")
    binary = require_binary(sitl)
    home = home_for(scenario, mission)
    warnings = mission_warnings(mission, want)
    if sitl == "px4":
        sih = [sih_heading_warning(mission, home.lat, home.lon), sih_ground_warning(mission, home.alt)]
        warnings += [w for w in sih if w]
        if speedup > PX4_MAX_SPEEDUP:
            warnings.append(f"--speedup {speedup:g} is more than PX4 SITL's mission transfer keeps up with: its "
                            f"timeouts run on simulated time (`MavlinkMissionManager`: 5 s to answer, 250 ms between "
                            f"retries), 0.25 s and 12 ms of wall time at 20; flying at {PX4_MAX_SPEEDUP:g}")
            speedup = PX4_MAX_SPEEDUP
    for warning in warnings:
        echo(f"warning: {warning}")
    params = derive_params(scenario.vehicle, sitl)
    if sitl == "arduplane" and any(i.command == DO_LAND_START for i in mission.items):
        # ArduPlane (AP_Arming_Plane::mission_checks) refuses to arm with a DO_LAND_START while
        # RTL_AUTOLAND is 0; 3 ("only for go-around") arms and keeps RTL going home, as the proof models.
        params.values["RTL_AUTOLAND"] = 3.0
        params.notes.append("RTL_AUTOLAND 3: the mission has a DO_LAND_START (ArduPlane will not arm with 0); "
                            "RTL still goes home")
    if sitl == "px4" and not any(i.command == NAV_LAND for i in mission.items):
        # PX4 1.16 refuses a fixed-wing mission without a landing (MIS_TKO_LAND_REQ 2: "Landing waypoint/pattern
        # required", `FeasibilityChecker::checkTakeoffLandAvailable`) and then never arms.
        params.values["MIS_TKO_LAND_REQ"] = 0.0
        params.notes.append("MIS_TKO_LAND_REQ 0: the mission has no landing (PX4 refuses one without by default)")
    if sitl == "arduplane":
        # ArduPlane logs 0xffff by default (IMU, fast attitude, compass, RC...): 1.3 GB for a 6.4-hour SITL
        # flight, past what validate reads. What validate and the flight matrix read (GPS, POS and ATT at 10 Hz
        # with ATTITUDE_MED, CMD, TECS; MODE, ARM, EV and MSG are always logged; ArduPlane/defines.h MASK_LOG_*)
        # and no EKF3 streaming logs (EK3_LOG_LEVEL 3, AP_NavEKF3.cpp), as PX4 gets its topic list.
        params.values["LOG_BITMASK"] = float(ARDUPLANE_LOG_BITMASK)
        params.values["EK3_LOG_LEVEL"] = 3.0
        params.notes.append(f"LOG_BITMASK {ARDUPLANE_LOG_BITMASK}, EK3_LOG_LEVEL 3: attitude at 10 Hz, GPS, commands "
                            "and TECS (what validate reads; ArduPlane's 0xffff also logs IMU, compass, RC and the "
                            "EKF at high rates)")
    places = terrain_items(mission)
    if sitl == "arduplane" and places:
        # AP_Terrain allocates TERRAIN_CACHE_SZ grids at boot (12 by default): room for the terrain under
        # every terrain-frame place and around the aircraft, so that all can be checked before AUTO.
        params.values["TERRAIN_CACHE_SZ"] = float(min(128, max(12, 2 * len(places) + 8)))
        params.notes.append(f"TERRAIN_CACHE_SZ {params.values['TERRAIN_CACHE_SZ']:g}: terrain grids for the "
                            f"{len(places)} terrain-frame places")
    for note in params.notes:
        echo(f"note: {note}")
    params.write(out_dir / ("vehicle.parm" if sitl == "arduplane" else "vehicle.params"))
    started = time.monotonic()
    with tempfile.TemporaryDirectory(prefix=f"mission-planner-{sitl}-") as work:
        proc = SitlProcess(sitl, binary, home, Path(work), params, speedup=speedup)
        report = FlightReport(proc.main_url, want, sitl, asdict(home), len(mission.items), 0,
                              params=dict(params.values))
        link = None
        try:
            echo(f"starting {sitl} SITL ({binary}) at {home.lat:.6f}, {home.lon:.6f}, {home.alt:.1f} m AMSL, "
                 f"heading {home.heading:.0f}°")
            proc.start()
            terrain = TerrainServer(scenario.terrain) if sitl == "arduplane" else None
            link = open_vehicle(proc.main_url, heartbeat_timeout_s=60.0, open_retry_s=60.0,
                                tlog=out_dir / "flight.tlog").follow(terrain)
            report.files["tlog"] = str(out_dir / "flight.tlog")
            report.timings_s["heartbeat"] = round(time.monotonic() - started, 1)
            _request_streams(link)
            _apply_params(link, params.values, report, echo)
            _wait_standby(link, 60.0)
            t0 = time.monotonic()
            result = _upload_retrying(mission, proc.second_url, echo)
            report.upload = result.summary()
            report.notes.extend(result.notes)
            echo(report.upload)
            report.timings_s["upload"] = round(time.monotonic() - t0, 1)
            _follow(link, mission, report, proc, speedup, timeout_s, arm_timeout_s, terrain_timeout_s, progress,
                    echo, started)
        finally:
            try:
                if link is not None:
                    _end_sitl_flight(link, report, sitl)
            finally:
                if link is not None:
                    link.close()
                console_tail = proc.console_tail()
                proc.stop()
                _collect_logs(proc, out_dir, report, console_tail)
                report.timings_s["total"] = round(time.monotonic() - started, 1)
                report.write(out_dir / "flight.json")
    return report


def _fly_attached(scenario, mission, url, out_dir, timeout_s, progress, echo) -> FlightReport:
    started = time.monotonic()
    result = mp_mavlink.upload(mission, url, allow_missing_terrain=True)  # see _upload_retrying
    echo(result.summary())
    terrain = TerrainServer(scenario.terrain) if result.autopilot == "ardupilot" else None
    report = FlightReport(url, result.autopilot, None, None, len(mission.items), 0, upload=result.summary(),
                          notes=list(result.notes))
    link = open_vehicle(url, heartbeat_timeout_s=30.0, open_retry_s=30.0, tlog=out_dir / "flight.tlog").follow(terrain)
    report.files["tlog"] = str(out_dir / "flight.tlog")
    try:
        _follow(link, mission, report, None, 1.0, timeout_s, 120.0, 90.0, progress, echo, started)
        if link.state.armed:
            report.notes.append("the vehicle was left armed and flying (attached with --connect, not disarmed)")
    finally:
        link.close()
        report.timings_s["total"] = round(time.monotonic() - started, 1)
        report.write(out_dir / "flight.json")
    return report


def _wait_standby(link: Vehicle, timeout_s: float) -> None:
    """Until the autopilot's HEARTBEAT leaves BOOT/CALIBRATING (ArduPlane refuses a mission before that)."""
    deadline = time.monotonic() + timeout_s
    while link.state.system_status < MAV.MAV_STATE_STANDBY and time.monotonic() < deadline:
        link.check()
        time.sleep(0.1)


def _upload_retrying(mission: Mission, url: str, echo, tries: int = 4):
    """upload + verify (`mission_planner.mavlink.upload`: the one verify, ArduPilot's storage of
    altitudes in centimetres included); a SITL just booted may still refuse (no space before its
    storage is up): retry."""
    for attempt in range(tries):
        try:
            # The upload's own terrain preflight is left to `_wait_terrain`: ArduPilot asks for the terrain
            # under the mission's items only once it holds the mission, and fly serves it and then waits
            # for every terrain-frame item before AUTO (found in SITL: a 40 km terrain-frame mission was
            # refused before upload for items whose terrain the vehicle had not been asked for yet).
            return mp_mavlink.upload(mission, url, timeout_s=60.0, heartbeat_timeout_s=30.0,
                                     allow_missing_terrain=True)
        except MavlinkError as exc:
            if attempt == tries - 1 or exc.reason != "mav_mission_no_space":
                raise
            echo(f"  upload refused ({exc}); retrying in 3 s")
            time.sleep(3.0)
    raise LinkError(f"{url}: upload failed")


def _request_streams(link: Vehicle) -> None:
    if not link.is_ardupilot:
        return
    for stream, rate in ((MAV.MAV_DATA_STREAM_ALL, 2), (MAV.MAV_DATA_STREAM_POSITION, 5),
                         (MAV.MAV_DATA_STREAM_EXTRA1, 4), (MAV.MAV_DATA_STREAM_EXTENDED_STATUS, 2)):
        link.send("request_data_stream_send", link.target_system, link.target_component, stream, rate, 1)


def _apply_params(link: Vehicle, values: dict[str, float], report: FlightReport, echo) -> None:
    """Read each derived parameter back and set those the vehicle does not hold (PX4 airframe defaults)."""
    for name, value in values.items():
        got = link.get_param(name)
        if got is not None and math.isclose(got, value, rel_tol=1e-4, abs_tol=1e-3):
            continue
        echoed = link.set_param(name, value)
        if echoed is None or not math.isclose(echoed, value, rel_tol=1e-4, abs_tol=1e-3):
            msg = f"parameter {name}: wanted {value:g}, the vehicle holds {echoed if echoed is not None else got}"
            report.notes.append(msg)
            echo(f"warning: {msg}")


def _new_texts(link: Vehicle, seen: int) -> tuple[list[tuple[int, str]], int]:
    texts = link.state.statustext
    return [(sev, text) for _, sev, text in texts[seen:]], len(texts)


def _wait_terrain(link: Vehicle, mission: Mission, report: FlightReport, timeout_s: float, echo) -> None:
    places = terrain_items(mission)
    if not places or link.terrain is None:
        return
    echo(f"terrain-frame mission: waiting for the vehicle to load the DEM around {len(places)} waypoints")
    deadline = time.monotonic() + timeout_s
    last_check = 0.0
    while time.monotonic() < deadline:
        link.check()
        if time.monotonic() - last_check > 2.0:
            last_check = time.monotonic()
            with link.lock:
                link.terrain.check(link.conn.mav, places)
        if link.terrain.ready():
            report.terrain = link.terrain.describe()
            echo(f"terrain loaded: {report.terrain}")
            return
        time.sleep(0.1)
    report.terrain = link.terrain.describe()
    raise LinkError(f"the vehicle has not loaded the terrain for the terrain-frame waypoints within {timeout_s:g} s "
                       f"({report.terrain}); not switching to AUTO")


def px4_tecs_ready_s(mission: Mission, climb_rate_ms: float) -> float:
    """The PX4 boot time after which its TECS altitude reference has caught up with the takeoff altitude.
    PX4 (UM-iRaL/PX4-Autopilot-2026) initialises TECS at its first update after boot, before the estimator
    has an altitude (`TECSAltitudeReferenceModel::update` takes a NaN altitude as 0), and resets it only after
    a pause of DT_MAX (`TECS::update`): the reference then climbs from 0 m AMSL at FW_T_CLMB_R_SP. Armed
    before it is up, the aircraft follows it down at the end of its takeoff (PX4 SIH: from 312 m onto the
    ground at -30° pitch). A real vehicle sits on the ground long enough; a SITL armed at once does not."""
    try:
        pos = positions_amsl(mission)
    except ValueError:
        pos = []
    top = max([alt for _, _, _, alt in pos[:2]] + ([float(mission.home[2])] if mission.home else [0.0]))
    return top / max(climb_rate_ms, 0.1) * 1.1 + 5.0


def _wait_px4_tecs(link: Vehicle, mission: Mission, report: FlightReport, timeout_s: float, echo) -> None:
    """Wait (simulated time) until `px4_tecs_ready_s` before arming a PX4 SITL."""
    rate = _climb_limit(link) or 3.0  # FW_T_CLMB_R_SP's default where the vehicle does not say
    ready = px4_tecs_ready_s(mission, rate)
    if link.state.boot_s >= ready:
        return
    echo(f"waiting until PX4's boot time {ready:.0f} s (now {link.state.boot_s:.0f} s): its TECS altitude reference "
         f"climbs from 0 m at {rate:g} m/s after boot and must reach the takeoff altitude before the flight")
    report.notes.append(f"armed after PX4's boot time {ready:.0f} s (its TECS altitude reference starts at 0 m)")
    deadline = time.monotonic() + timeout_s
    while link.state.boot_s < ready and time.monotonic() < deadline:
        link.check()
        time.sleep(0.2)


def _arm(link: Vehicle, report: FlightReport, timeout_s: float, echo, sitl: SitlProcess | None) -> None:
    deadline = time.monotonic() + timeout_s
    seen_texts = 0
    shown: set[str] = set()
    attempts = 0
    while time.monotonic() < deadline:
        if sitl is not None and not sitl.alive():
            raise LinkError(f"the SITL exited while arming: {sitl.console_tail()}")
        attempts += 1
        result = link.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout_s=2.0, tries=1)
        t = time.monotonic()
        while time.monotonic() - t < 1.0 and not link.state.armed:
            time.sleep(0.05)
        new, seen_texts = _new_texts(link, seen_texts)
        for _, text in new:
            if text.startswith("Mission rejected"):
                # PX4's mission feasibility check (`FeasibilityChecker`) refused the uploaded mission; PX4 then
                # denies arming ("Resolve system health failures first") until another one is uploaded.
                report.prearm.append(text)
                raise VehicleRefused(f"PX4 rejected the mission: {text.strip()}", reason="mission_rejected")
            if text.startswith(("PreArm", "Arm:", "Preflight", "Arming denied")) or "pre-arm" in text.lower() or \
                    "prearm" in text.lower():
                if text not in shown:
                    shown.add(text)
                    report.prearm.append(text)
                    echo(f"  pre-arm: {text}")
        if link.state.armed:
            echo(f"armed after {attempts} attempt{'s' if attempts > 1 else ''}")
            return
        if result not in (None, MAV.MAV_RESULT_ACCEPTED, MAV.MAV_RESULT_TEMPORARILY_REJECTED, MAV.MAV_RESULT_FAILED,
                          MAV.MAV_RESULT_DENIED):
            raise VehicleRefused(f"the vehicle refused to arm (MAV_RESULT {result})", reason="arm_refused")
        time.sleep(1.0)
    last = "; ".join(report.prearm[-5:]) or "no pre-arm message"
    raise VehicleRefused(f"not armed within {timeout_s:g} s ({attempts} attempts); pre-arm: {last}",
                         reason="arm_refused")


def _set_auto(link: Vehicle) -> None:
    if link.is_ardupilot:
        mode, want = (1, ARDUPLANE_AUTO, 0), ARDUPLANE_AUTO
    else:
        mode, want = (1, 4, 4), PX4_AUTO_MISSION
    for _ in range(5):
        result = link.command(MAV.MAV_CMD_DO_SET_MODE, *mode)
        t = time.monotonic()
        while time.monotonic() - t < 2.0:
            if link.state.custom_mode == want:
                return
            time.sleep(0.05)
        if result not in (None, MAV.MAV_RESULT_ACCEPTED, MAV.MAV_RESULT_TEMPORARILY_REJECTED):
            raise VehicleRefused(f"the vehicle refused AUTO (DO_SET_MODE MAV_RESULT {result})", reason="mode_refused")
    raise LinkError("the vehicle did not switch to AUTO")


def _follow(link: Vehicle, mission: Mission, report: FlightReport, sitl: SitlProcess | None, speedup: float,
            timeout_s: float, arm_timeout_s: float, terrain_timeout_s: float, progress: bool, echo,
            started: float, stuck_s: float = 30.0) -> None:
    off = seq_offset(link.is_ardupilot)
    final_idx = final_item_index(mission)
    final_seq = final_idx + off
    report.final_seq = final_seq
    report.autopilot = link.firmware_name
    deadline = started + timeout_s
    _warn_climbs(link, mission, report, echo)
    if link.is_ardupilot:
        _wait_terrain(link, mission, report, min(terrain_timeout_s, max(1.0, deadline - time.monotonic())), echo)
    if not link.is_ardupilot:
        _set_auto(link)
        if sitl is not None:
            _wait_px4_tecs(link, mission, report, max(1.0, deadline - time.monotonic()), echo)
    t_arm = time.monotonic()
    _arm(link, report, min(arm_timeout_s, max(1.0, deadline - time.monotonic())), echo, sitl)
    report.timings_s["arm"] = round(time.monotonic() - t_arm, 1)
    if link.is_ardupilot:
        _set_auto(link)
    t_auto = time.monotonic()
    boot_auto = link.state.boot_s
    echo(f"AUTO at boot {boot_auto:.1f} s; following {final_idx + 1} items (seq {off}..{final_seq})")
    bar = _Progress(final_idx + 1, progress, echo)
    done = 0
    left_auto_since = None
    still_pos, still_since = link.state.position, time.monotonic()
    try:
        while True:
            link.check()
            now = time.monotonic()
            s = link.state
            reached = sorted(s.reached.items())
            for seq, (wall, boot) in reached:
                if seq < off or seq > final_seq or any(r["seq"] == seq for r in report.reached):
                    continue
                report.reached.append({"seq": seq, "boot_s": round(boot, 2), "wall_s": round(wall - t_auto, 2)})
                cmd = mission.items[seq - off].command
                done = max(done, seq - off + 1)
                bar.step(f"reached seq {seq} (MAV_CMD {cmd}) at boot {boot:.1f} s", done)
            if final_seq in s.reached:
                report.completed, report.ended_by = True, f"last item seq {final_seq} reached"
                break
            if not s.armed:
                landed = mission.items[final_idx].command == NAV_LAND and done >= final_idx
                report.completed = landed
                report.ended_by = "disarmed (landed)" if landed else "the vehicle disarmed before the last item"
                break
            if sitl is not None and not sitl.alive():
                report.ended_by = f"the SITL exited: {sitl.console_tail()}"
                break
            in_auto = s.custom_mode == (ARDUPLANE_AUTO if link.is_ardupilot else PX4_AUTO_MISSION)
            if in_auto:
                left_auto_since = None
            elif left_auto_since is None:
                left_auto_since = now
            elif now - left_auto_since > 3.0:
                mode = PLANE_MODES.get(s.custom_mode, str(s.custom_mode)) if link.is_ardupilot else hex(s.custom_mode)
                report.ended_by = f"the vehicle left AUTO (mode {mode}) after seq {s.current}"
                break
            pos = s.position
            if pos is not None and (still_pos is None or _distance_m(pos, still_pos) > 5.0):
                still_pos, still_since = pos, now
            elif now - still_since > stuck_s:
                report.ended_by = (f"the vehicle has not moved for {stuck_s:g} s in AUTO (seq {s.current}, "
                                   f"{pos[3] if pos else float('nan'):.1f} m above home)")
                break
            if now > deadline:
                report.ended_by = f"timeout after {timeout_s:g} s (last seq reached: " \
                                  f"{report.reached[-1]['seq'] if report.reached else 'none'})"
                break
            time.sleep(0.1)
    finally:
        bar.close()
    report.timings_s["auto"] = round(time.monotonic() - t_auto, 1)
    if link.state.boot_s > boot_auto:
        report.timings_s["auto_sim"] = round(link.state.boot_s - boot_auto, 1)
    report.statustext = [text for _, _, text in link.state.statustext][-200:]
    echo(f"{'completed' if report.completed else 'not completed'}: {report.ended_by}")


def _distance_m(a, b) -> float:
    dn = (a[0] - b[0]) * 111_320.0
    de = (a[1] - b[1]) * 111_320.0 * math.cos(math.radians(a[0]))
    return math.hypot(dn, de, a[2] - b[2])


def _end_sitl_flight(link: Vehicle, report: FlightReport, sitl: str) -> None:
    """Disarm a SITL (forced, in the air) so that it closes its log; ArduPlane back to real time first."""
    try:
        if link.error:
            return
        if sitl == "arduplane":
            link.set_param("SIM_SPEEDUP", 1.0, timeout_s=1.5)
        if link.state.armed:
            link.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 0, FORCE_DISARM, timeout_s=1.5, tries=2)
            t = time.monotonic()
            while link.state.armed and time.monotonic() - t < 5.0:
                time.sleep(0.1)
            report.notes.append("SITL force-disarmed at the end to close its log" if not link.state.armed
                                else "SITL did not disarm at the end")
        time.sleep(2.0)  # let the autopilot flush its log
    except MissionPlannerError as exc:
        report.notes.append(f"ending the flight: {exc}")


def _collect_logs(proc: SitlProcess, out_dir: Path, report: FlightReport, console_tail: str) -> None:
    for path in proc.logs():
        dest = out_dir / path.name
        try:
            shutil.copy2(path, dest)
        except OSError as exc:
            report.notes.append(f"could not copy {path.name}: {exc}")
            continue
        report.files.setdefault("autopilot_logs", []).append(str(dest))
    if proc.console.exists():
        try:
            shutil.copy2(proc.console, out_dir / proc.console.name)
            report.files["console"] = str(out_dir / proc.console.name)
        except OSError:
            pass
    if "autopilot_logs" not in report.files:
        report.notes.append(f"the SITL wrote no log ({'; '.join(filter(None, [console_tail]))})")
