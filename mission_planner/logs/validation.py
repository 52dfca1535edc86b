"""Compare a flown log with its mission (and, with a scenario, with the terrain and threats).

What counts: only the samples flown while armed AND in the mission mode (ArduPilot AUTO, PX4
AUTO.MISSION); what follows DISARM is never flown (a force-disarm in the air makes the aircraft fall).

Mission sequence numbers: ArduPilot's seq 0 is home, so mission item k (0-based, `Mission.items`) is
seq k + 1 — the row number of a QGC WPL 110 file, and the seq QGC gives a .plan item on ArduPilot.
PX4 does not upload a home item: item k is seq k (the home row of a .waypoints file is the planned home
only). The convention follows the log's autopilot, else `Mission.firmware`.

Legs are between consecutive position items; leg k is flown from the time its start item was reached
to the time its end item was reached. Cross-track error is the horizontal distance to the straight
segment; altitude error is against the straight-line altitude profile between the two items.

Clearance (with a scenario): flown altitude minus DEM ground. Samples of the takeoff (before the
takeoff item is reached), of the landing (from the leg ending at NAV_LAND on) and within
`terminal_radius_m` of home, of the track's first/last armed positions or of a NAV_LAND item are
`terminal` — with a scenario, only while the flight is also genuinely near the ground there (the
climb-out until it is first min_clearance_m above the DEM, the landing after it last was; the
same rule as the proof, `flight.leading_run_below`): reported apart and not judged (SITL's ground is
flat at home, the DEM is not).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mission_planner.errors import MissionPlannerError
from mission_planner.flight import leading_run_below
from mission_planner.geodesy import EARTH_RADIUS_M
from mission_planner.logs.readers import MULTICOPTER_TYPES, FlightLog, LogError
from mission_planner.mission import NAV_LAND, NAV_TAKEOFF, Mission, positions_amsl

DEFAULT_THRESHOLDS = {
    "max_cross_track_m": 150.0,  # per leg, outside the terminal phases
    "min_clearance_m": None,  # None: the scenario vehicle's min_clearance_m
    "bank_margin_deg": 5.0,  # allowed over the vehicle's max bank
    "rate_margin_ms": 1.0,  # allowed over the vehicle's climb / sink rate
    "max_threat_penetration_m": 0.0,
}
# Default acceptance radius when an item gives none: ArduPilot WP_RADIUS, PX4 NAV_ACC_RAD.
DEFAULT_WP_RADIUS = {"ardupilot": ("WP_RADIUS", 90.0), "px4": ("NAV_ACC_RAD", 10.0)}
MIN_INFER_RADIUS_M = 50.0


def local_xy(lat, lon, lat0, lon0):
    lat = np.asarray(lat, float)
    lon = np.asarray(lon, float)
    x = np.radians(lon - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
    y = np.radians(lat - lat0) * EARTH_RADIUS_M
    return x, y


def in_windows(t: np.ndarray, windows: list[tuple[float, float]]) -> np.ndarray:
    mask = np.zeros(len(t), bool)
    for a, b in windows:
        mask |= (t >= a) & (t <= b)
    return mask


def _intersect(a: list[tuple[float, float]], b: list[tuple[float, float]]) -> list[tuple[float, float]]:
    out = []
    for a0, a1 in a:
        for b0, b1 in b:
            lo, hi = max(a0, b0), min(a1, b1)
            if hi > lo:
                out.append((lo, hi))
    return sorted(out)


def _r(v, nd=1):
    return None if v is None or not np.isfinite(v) else round(float(v), nd)


def _where(lat, lon, t, alt=None, ground=None):
    out = {"lat": round(float(lat), 6), "lon": round(float(lon), 6), "t_s": round(float(t), 2)}
    if alt is not None:
        out["alt_amsl_m"] = _r(alt)
    if ground is not None:
        out["ground_m"] = _r(ground)
    return out


def _firmware(mission: Mission, log: FlightLog) -> str:
    return log.autopilot or mission.firmware or "ardupilot"


@dataclass
class _Flown:
    """The samples flown while armed in the mission mode, in the validation's local plane."""

    windows: list[tuple[float, float]]
    sel: np.ndarray  # mask over the log's samples
    t: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    alt: np.ndarray
    x: np.ndarray
    y: np.ndarray
    lat0: float
    lon0: float

    def xy(self, lat, lon):
        return local_xy(lat, lon, self.lat0, self.lon0)


def validate(mission: Mission, log: FlightLog, scenario=None, terminal_radius_m: float = 300.0,
             thresholds: dict | None = None) -> dict:
    """The report (a JSON-ready dict) of `log` flown against `mission` (see the module docstring): the
    flown window, the waypoints reached, the legs, the terminal samples, then clearance and threats
    and attitude and rates, each judged against the thresholds; verdict "fail" with its reasons, or "pass"."""
    th = dict(DEFAULT_THRESHOLDS)
    th.update({k: v for k, v in (thresholds or {}).items() if v is not None})
    reasons: list[str] = []
    missing: list[str] = []
    notes = list(log.notes)

    if log.vehicle_type in MULTICOPTER_TYPES:
        raise LogError(f"{log.path}: log of a {MULTICOPTER_TYPES[log.vehicle_type]} (MAV_TYPE {log.vehicle_type}), "
                       f"not a fixed-wing aircraft; this validator checks fixed-wing flights")
    firmware = _firmware(mission, log)
    offset = 0 if firmware == "px4" else 1
    positions = _mission_positions(mission, scenario)
    home = mission.home
    lat0, lon0 = (home[0], home[1]) if home is not None else (positions[0][1], positions[0][2])
    flown = _flown_window(log, lat0, lon0, missing, notes)
    pos_seq = [(i + offset, la, lo, al) for i, la, lo, al in positions]
    seq_item = {i + offset: mission.items[i] for i in range(len(mission.items))}
    events, inferred, not_reached = _reached(log, scenario, firmware, flown, pos_seq, seq_item, reasons, notes)
    reach_time = {s: tt for s, tt, _ in events}
    ground = None
    if scenario is not None:
        ground = np.asarray(scenario.terrain.elevation_latlon(flown.lat, flown.lon, strict=False), float)
    land_seqs = [s for s, *_ in pos_seq if seq_item[s].command == NAV_LAND]
    legs, terminal = _legs(flown, pos_seq, seq_item, reach_time, land_seqs, ground, th, reasons, missing)
    terminal = _terminal(flown, terminal, home is not None, pos_seq, land_seqs, terminal_radius_m)
    terminal_clearance = terminal if ground is None else _near_ground(flown, terminal, ground, scenario, land_seqs)

    report: dict = {
        "log": log.path, "log_format": log.format, "autopilot": log.autopilot, "vehicle_type": log.vehicle_type,
        "vehicle": log.vehicle_name, "seq_convention": ("PX4: mission item k = seq k" if offset == 0 else
                                                        "ArduPilot: seq 0 = home, mission item k = seq k+1"),
        "flown_window_s": [[_r(a, 2), _r(b, 2)] for a, b in flown.windows],
        "samples": int(len(flown.t)),
        "waypoints_expected": [s for s, *_ in pos_seq],
        "waypoints_reached": [s for s, _, _ in events],
        "reached": [{"seq": s, "t_s": _r(tt, 2), "how": how} for s, tt, how in events],
        "inferred": inferred,
        "not_reached": not_reached,
        "legs": legs,
        "takeoff": _takeoff_flown(flown, pos_seq, seq_item, reach_time),
        "terminal_radius_m": terminal_radius_m,
    }
    if ground is not None:
        _judge_clearance(report, flown, ground, terminal_clearance, scenario, th, reasons, missing)
        _judge_threats(report, flown, scenario, th, reasons)
    else:
        report["min_clearance_m"] = None
        report["threat_penetration_m"] = None
        missing.append("terrain clearance and threats (no scenario given)")
    _judge_attitude_and_rates(report, log, flown, terminal, scenario, th, reasons, missing)
    report["thresholds"] = th
    report["missing"] = missing
    report["notes"] = notes
    report["verdict"] = "fail" if reasons else "pass"
    report["reasons"] = reasons
    return report


def _mission_positions(mission: Mission, scenario) -> list:
    """(item index, lat, lon, alt AMSL) of every position item, terrain-frame ones over the DEM."""
    ground_at = None
    if scenario is not None:
        def ground_at(la, lo):
            return float(scenario.terrain.elevation_latlon(np.array([la]), np.array([lo]), strict=False)[0])
    try:
        positions = positions_amsl(mission, ground_at)
    except ValueError as exc:
        raise MissionPlannerError(f"mission: {exc}") from None
    if len(positions) < 1:
        raise MissionPlannerError("mission: no position items to validate against")
    return positions


def _flown_window(log: FlightLog, lat0: float, lon0: float, missing: list, notes: list) -> _Flown:
    """The flown window: armed ∩ mission mode; a log that cannot say either is refused."""
    t = log.t_s
    windows = [(float(t[0]), float(t[-1]))]
    if log.has_arming:
        windows = _intersect(windows, log.armed)
        if not windows:
            raise LogError(f"{log.path}: the vehicle was never armed in this log ({log.duration_s:.1f} s of track)")
    else:
        missing.append("arming state (whole track used)")
    if not log.has_modes:  # the whole track would pass for a flight in AUTO: a hand-flown one, a ground test
        source = {"bin": "MODE records", "tlog": "HEARTBEAT messages from the vehicle",
                  "ulg": "vehicle_status messages"}.get(log.format, "flight-mode records")
        raise LogError(f"{log.path}: no flight-mode information (no {source}): cannot tell whether the mission "
                       f"was flown in AUTO; not validated")
    windows = _intersect(windows, log.auto)
    if not windows:
        raise LogError(f"{log.path}: never flown in the mission mode (AUTO / AUTO.MISSION) while armed; "
                       f"nothing of the mission to validate")
    sel = in_windows(t, windows)
    if sel.sum() < 2:
        raise LogError(f"{log.path}: fewer than 2 position samples flown in AUTO while armed")
    flat, flon = log.lat[sel], log.lon[sel]
    fx, fy = local_xy(flat, flon, lat0, lon0)
    if log.duration_s > 0 and t[-1] <= windows[-1][1] and log.has_arming and log.armed[-1][1] >= t[-1]:
        notes.append("log ends while still armed (truncated?)")
    return _Flown(windows, sel, t[sel], flat, flon, log.alt_amsl_m[sel], fx, fy, lat0, lon0)


def _reached(log: FlightLog, scenario, firmware: str, flown: _Flown, pos_seq, seq_item, reasons, notes):
    """The waypoints reached, in time order: (seq, t, "reported" | "inferred") events, the inferred
    ones in detail, and the seqs never reached (each a reason)."""
    ft, fx, fy = flown.t, flown.x, flown.y
    t0, t1 = float(ft[0]), float(ft[-1])
    reported = [(s, tt) for s, tt in log.reached if t0 - 1.0 <= tt <= t1 + 1.0]
    reported_seqs = {s for s, _ in reported}
    rname, rdefault = DEFAULT_WP_RADIUS.get(firmware, ("WP_RADIUS", 90.0))
    default_r = float(log.params.get(rname, rdefault))
    if scenario is not None and scenario.vehicle.acceptance_radius_m:
        default_r = max(default_r, float(scenario.vehicle.acceptance_radius_m))
    infer_r = max(2.0 * default_r, MIN_INFER_RADIUS_M)
    events = [(s, tt, "reported") for s, tt in reported]
    closest = {}
    for seq, la, lo, _al in pos_seq:
        x, y = flown.xy(la, lo)
        d = np.hypot(fx - x, fy - y)
        k = int(np.argmin(d))
        closest[seq] = (float(d[k]), float(ft[k]))
    inferred = []
    last_reported = max(reported_seqs) if reported_seqs else -1
    for seq, la, lo, _al in pos_seq:
        if seq in reported_seqs:
            continue
        item = seq_item[seq]
        if item.command == NAV_TAKEOFF and (item.x == 0 and item.y == 0):
            continue  # "here": reached is the autopilot's own report
        p2 = item.params[1]
        radius = float(p2) if p2 is not None and np.isfinite(p2) and p2 > 0 else default_r
        r_ok = max(radius, infer_r)
        d, tt = closest[seq]
        before = [rt for s, rt in reported if s < seq]
        after = [rt for s, rt in reported if s > seq]
        lo_t, hi_t = (max(before) if before else t0), (min(after) if after else t1)
        w = (ft >= lo_t) & (ft <= hi_t)
        if w.any():  # closest approach between the neighbouring reports keeps the order
            x, y = flown.xy(la, lo)
            dw = np.hypot(fx[w] - x, fy[w] - y)
            k = int(np.argmin(dw))
            d, tt = float(dw[k]), float(ft[w][k])
        if d <= r_ok or (seq < last_reported and d <= 2 * r_ok):
            events.append((seq, tt, "inferred"))
            inferred.append({"seq": seq, "closest_m": _r(d), "t_s": _r(tt, 2), "radius_m": _r(r_ok)})
    # In time order; an item inferred at the moment its successor was reported (PX4 completes a waypoint
    # and the DO_LAND_START after it in one navigator cycle) goes before it.
    events.sort(key=lambda e: (e[1], e[0]))
    reach_time = {s for s, _, _ in events}
    not_reached = [s for s, _, _, _ in pos_seq if s not in reach_time]
    for s in not_reached:
        reasons.append(f"waypoint seq {s} not reached (closest approach {closest[s][0]:.0f} m)")
    if inferred:
        notes.append("seq " + ", ".join(str(e["seq"]) for e in inferred) + " not reported by the autopilot: "
                     "inferred from the track passing the waypoint")
    return events, inferred, not_reached


def _takeoff_flown(flown: _Flown, pos_seq, seq_item, reach_time) -> dict | None:
    """The takeoff's climb-out as flown: from the first sample flown in AUTO (the start of the run, on the
    ground) to where the autopilot reported the NAV_TAKEOFF reached (both end a takeoff on altitude alone):
    the ground distance, the height gained and their angle — the airframe's `[vehicle] takeoff_climb_deg`,
    which the prediction then ends its takeoff with. None without a reached takeoff."""
    seqs = [s for s, *_ in pos_seq if seq_item[s].command == NAV_TAKEOFF]
    if not seqs or seqs[0] not in reach_time or len(flown.t) < 2:
        return None
    i = min(int(np.searchsorted(flown.t, reach_time[seqs[0]])), len(flown.t) - 1)
    run = math.hypot(float(flown.x[i] - flown.x[0]), float(flown.y[i] - flown.y[0]))
    height = float(flown.alt[i] - flown.alt[0])
    if i == 0 or run < 1.0 or height <= 0:
        return None
    return {"seq": seqs[0], "run_m": _r(run), "height_m": _r(height),
            "climb_deg": _r(math.degrees(math.atan2(height, run)), 2)}


def _legs(flown: _Flown, pos_seq, seq_item, reach_time, land_seqs, ground, th, reasons, missing):
    """Each leg between consecutive position items, as flown between the times its ends were reached:
    cross-track and altitude error against the straight leg, its lowest clearance; and the samples of
    the takeoff and of the legs into a landing (terminal)."""
    ft, fx, fy, falt = flown.t, flown.x, flown.y, flown.alt
    takeoff_seqs = [s for s, *_ in pos_seq if seq_item[s].command == NAV_TAKEOFF]
    terminal = np.zeros(len(ft), bool)
    if takeoff_seqs and takeoff_seqs[0] in reach_time:
        terminal |= ft <= reach_time[takeoff_seqs[0]]
    legs = []
    for (sa, la_a, lo_a, al_a), (sb, la_b, lo_b, al_b) in zip(pos_seq, pos_seq[1:], strict=False):
        leg = {"from_seq": sa, "to_seq": sb, "cross_track_max_m": None, "cross_track_rms_m": None,
               "alt_error_max_m": None, "alt_error_rms_m": None}
        ax, ay = flown.xy(la_a, lo_a)
        bx, by = flown.xy(la_b, lo_b)
        leg["length_m"] = _r(math.hypot(float(bx - ax), float(by - ay)))
        legs.append(leg)
        if sa not in reach_time or sb not in reach_time:
            leg["flown"] = False
            missing.append(f"leg seq {sa}→{sb}: start or end not reached")
            continue
        m = (ft >= reach_time[sa]) & (ft <= reach_time[sb])
        if seq_item[sa].command == NAV_TAKEOFF and m.any():
            # After a takeoff both autopilots fly straight to the next item from where the takeoff ended, not
            # along the line from the takeoff item (ArduPlane `Plane::set_next_WP` without cross-tracking;
            # PX4 `FixedWingModeManager::control_auto_position`: navigateWaypoint when the previous setpoint
            # is the takeoff): the leg is measured from there.
            i0 = int(np.flatnonzero(m)[0])
            ax, ay = fx[i0], fy[i0]
        if sb in land_seqs:
            terminal |= ft >= reach_time[sa]
            leg["terminal"] = True
        leg["flown"] = bool(m.sum() >= 2)
        leg["t_s"] = [_r(reach_time[sa], 2), _r(reach_time[sb], 2)]
        if not leg["flown"]:
            continue
        dx, dy = float(bx - ax), float(by - ay)
        L2 = dx * dx + dy * dy
        px, py = fx[m] - ax, fy[m] - ay
        u = np.clip((px * dx + py * dy) / L2, 0.0, 1.0) if L2 > 0 else np.zeros(int(m.sum()))
        xt = np.hypot(px - u * dx, py - u * dy)
        ae = falt[m] - (al_a + u * (al_b - al_a))
        leg["cross_track_max_m"] = _r(xt.max())
        leg["cross_track_rms_m"] = _r(np.sqrt(np.mean(xt ** 2)))
        leg["alt_error_max_m"] = _r(ae[np.argmax(np.abs(ae))])
        leg["alt_error_rms_m"] = _r(np.sqrt(np.mean(ae ** 2)))
        if ground is not None:
            c = falt[m] - ground[m]
            if np.isfinite(c).any():
                k = int(np.nanargmin(c))
                idx = np.flatnonzero(m)[k]
                leg["min_clearance_m"] = _r(c[k])
                leg["min_clearance_at"] = _where(flown.lat[idx], flown.lon[idx], ft[idx], falt[idx], ground[idx])
        if not leg.get("terminal") and leg["cross_track_max_m"] > th["max_cross_track_m"]:
            reasons.append(f"leg seq {sa}→{sb}: cross-track error {leg['cross_track_max_m']:.0f} m > "
                           f"{th['max_cross_track_m']:.0f} m")
    if land_seqs and land_seqs[-1] in reach_time:
        terminal |= ft >= reach_time[land_seqs[-1]]
    return legs, terminal


def _terminal(flown: _Flown, terminal, has_home: bool, pos_seq, land_seqs, radius_m: float) -> np.ndarray:
    """`terminal` and every sample near home, the first and last flown positions and the land items."""
    centres = [(flown.lat0, flown.lon0)] if has_home else []
    centres += [(flown.lat[0], flown.lon[0]), (flown.lat[-1], flown.lon[-1])]
    centres += [(la, lo) for s, la, lo, _ in pos_seq if s in land_seqs]
    for la, lo in centres:
        cx, cy = flown.xy(la, lo)
        terminal = terminal | (np.hypot(flown.x - cx, flown.y - cy) <= radius_m)
    return terminal


def _near_ground(flown: _Flown, terminal, ground, scenario, land_seqs) -> np.ndarray:
    """Over a DEM only the flight genuinely near the ground is terminal for the clearance, as in the
    proof (`flight`): the climb-out until it first is min_clearance_m above the DEM, the landing after it
    last was. The rest of the takeoff and landing legs, and any pass near home, is judged for clearance
    (their bank and climb rates stay the takeoff's and landing's own)."""
    d_safe = float(scenario.vehicle.min_clearance_m)
    near = np.zeros(len(flown.t), bool)
    clear_all = flown.alt - ground
    near[: leading_run_below(clear_all, d_safe)] = True
    if land_seqs:
        tail = leading_run_below(clear_all[::-1], d_safe)
        if tail:
            near[len(flown.t) - tail:] = True
    return terminal & near


def _judge_clearance(report, flown: _Flown, ground, terminal_clearance, scenario, th, reasons, missing) -> None:
    """The lowest clearance over the DEM outside the terminal samples, against the limit; the terminal
    samples' own lowest reported apart."""
    ft, flat, flon, falt = flown.t, flown.lat, flown.lon, flown.alt
    clear = falt - ground
    ok = np.isfinite(clear)
    if not ok.all():
        missing.append(f"DEM under {int((~ok).sum())} flown samples (outside the DEM)")
    judged = ok & ~terminal_clearance
    if judged.any():
        k = int(np.flatnonzero(judged)[np.argmin(clear[judged])])
        report["min_clearance_m"] = _r(clear[k])
        report["min_clearance_at"] = _where(flat[k], flon[k], ft[k], falt[k], ground[k])
    else:
        report["min_clearance_m"] = None
    term = ok & terminal_clearance
    if term.any():
        k = int(np.flatnonzero(term)[np.argmin(clear[term])])
        report["terminal"] = {"samples": int(term.sum()), "min_clearance_m": _r(clear[k]),
                              "min_clearance_at": _where(flat[k], flon[k], ft[k], falt[k], ground[k])}
    limit = th["min_clearance_m"] if th["min_clearance_m"] is not None else scenario.vehicle.min_clearance_m
    report["min_clearance_limit_m"] = limit
    if report["min_clearance_m"] is not None and report["min_clearance_m"] < limit:
        reasons.append(f"terrain clearance {report['min_clearance_m']:.1f} m < {limit:.1f} m at "
                       f"{report['min_clearance_at']['lat']}, {report['min_clearance_at']['lon']}")


def _judge_threats(report, flown: _Flown, scenario, th, reasons) -> None:
    """The deepest penetration of any threat sphere by the flown track."""
    pen_max, pen_where = 0.0, None
    for k_t, (tla, tlo, tal, tr) in enumerate(scenario.threats_lla):
        tx, ty = flown.xy(tla, tlo)
        d = np.sqrt((flown.x - tx) ** 2 + (flown.y - ty) ** 2 + (flown.alt - tal) ** 2)
        pen = tr - d
        j = int(np.argmax(pen))
        if pen[j] > pen_max:
            name = scenario.threat_names[k_t] if k_t < len(scenario.threat_names) else str(k_t)
            pen_max = float(pen[j])
            pen_where = {**_where(flown.lat[j], flown.lon[j], flown.t[j], flown.alt[j]), "threat": name}
    report["threat_penetration_m"] = _r(pen_max)
    report["threat_penetration_at"] = pen_where
    if pen_max > th["max_threat_penetration_m"]:
        reasons.append(f"threat '{pen_where['threat']}' penetrated by {pen_max:.0f} m")


def _judge_attitude_and_rates(report, log: FlightLog, flown: _Flown, terminal, scenario, th, reasons,
                              missing) -> None:
    """Peak bank and vertical rates, judged outside the terminal phases against the vehicle's limits."""
    if log.roll_deg is not None:
        rt, rr = log.roll_deg
        rm = in_windows(rt, flown.windows)
        if rm.any():
            tm = np.interp(rt[rm], flown.t, terminal.astype(float)) < 0.5
            rsel = np.abs(rr[rm])
            report["peak_bank_deg"] = _r(rsel.max())
            report["peak_bank_cruise_deg"] = _r(rsel[tm].max()) if tm.any() else None
        else:
            report["peak_bank_deg"] = None
    else:
        report["peak_bank_deg"] = None
        missing.append("attitude (roll)")
    if log.climb_ms is not None:
        cr = log.climb_ms[flown.sel]
        report["max_climb_ms"] = _r(cr.max(), 2)
        report["max_sink_ms"] = _r(-cr.min(), 2)
        cruise = cr[~terminal]
        report["max_climb_cruise_ms"] = _r(cruise.max(), 2) if len(cruise) else None
        report["max_sink_cruise_ms"] = _r(-cruise.min(), 2) if len(cruise) else None
    if scenario is None:
        return
    vehicle = scenario.vehicle
    report["limits"] = {"max_bank_deg": vehicle.max_bank_deg, "climb_rate_ms": _r(vehicle.climb_rate_ms, 2),
                        "sink_rate_ms": _r(vehicle.sink_rate_ms, 2)}
    pb = report.get("peak_bank_cruise_deg")
    if pb is not None and pb > vehicle.max_bank_deg + th["bank_margin_deg"]:
        reasons.append(f"bank {pb:.0f}° > limit {vehicle.max_bank_deg:.0f}°")
    mc = report.get("max_climb_cruise_ms")
    if mc is not None and mc > vehicle.climb_rate_ms + th["rate_margin_ms"]:
        reasons.append(f"climb rate {mc:.1f} m/s > limit {vehicle.climb_rate_ms:.1f} m/s")
    ms = report.get("max_sink_cruise_ms")
    if ms is not None and ms > vehicle.sink_rate_ms + th["rate_margin_ms"]:
        reasons.append(f"sink rate {ms:.1f} m/s > limit {vehicle.sink_rate_ms:.1f} m/s")
