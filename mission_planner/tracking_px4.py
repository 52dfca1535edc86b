"""PX4's tracking of a fixed-wing mission, simulated: the path PX4 actually flies (issue #14).

The counterpart of `tracking` (ArduPlane) for PX4, flown through the guidance of PX4's own source
(UM-iRaL/PX4-Autopilot-2026 02e73e3b, the PX4 the SITL flights of docs/flights.md ran), step by step
(`tracking.DT_S`), for the vehicle's parameters; `checks` judges the predicted track as it judges
ArduPlane's.

- **Altitude setpoint**: `FixedWingModeManager::control_auto_position`, the "altitude first order hold":
  on a leg from a waypoint (or loiter) the setpoint moves linearly from the previous waypoint's
  *planned* altitude to the current one's with the smallest distance to the current waypoint achieved
  so far, and reaches it at the switch distance; after a takeoff (the previous setpoint is the takeoff)
  the current waypoint's altitude is demanded at once.
- **Height control**: `TECSAltitudeReferenceModel::update` — the setpoint is followed by a reference
  trajectory whose rate is at most the *target* climb and sink rates of auto modes, FW_T_CLMB_R_SP
  (3 m/s) and FW_T_SINK_R_SP (2 m/s), not FW_T_CLMB_MAX / FW_T_SINK_MAX, with FW_T_VERT_ACC;
  `TECSControl::_calcAltitudeControlOutput` — the demanded height rate is (reference − altitude) /
  FW_T_ALT_TC + FW_T_HRATE_FF × the reference's rate, within FW_T_CLMB_MAX / FW_T_SINK_MAX, of which
  the aircraft holds `climb_fraction`.
- **Lateral guidance**: `FixedWingModeManager::navigateWaypoints` (line following between the
  previous and current waypoint; straight to the start while in front of it beyond the switch
  distance; back to the end once past it), `navigateWaypoint` after a takeoff, `navigateLoiter` for
  circles; `DirectionalGuidance::guideToPath` (NPFG: track-error bound = ground speed × NPFG_PERIOD ×
  NPFG_DAMPING, look-ahead angle π/2·(e/bound − 1)², curvature feed-forward) and
  `AirspeedDirectionController::controlHeading` (lateral acceleration 0.8885 rad/s × the airspeed
  vector's cross product with the course setpoint), bank atan(a/g) within FW_R_LIM reached with
  FW_R_TC.
- **Waypoint switching**: `MissionBlock::is_mission_item_reached_or_completed` — within
  max(NAV_ACC_RAD, `DirectionalGuidance::switchDistance(500)` = min(500, 0.32 × track-error bound)) or
  past the waypoint, *and* within NAV_FW_ALT_RAD (10 m; NAV_FW_ALTL_RAD 5 m before a landing) of its
  altitude; `FixedWingModeManager::handle_setpoint_type` — within the switch distance of a waypoint
  but further than NAV_FW_ALT_RAD from its altitude the aircraft circles it (NAV_LOITER_RAD,
  clockwise) until it is within, then goes on.
- **Landing**: `control_auto_landing_straight` — the glide is anchored at the land point at the
  mission's glide angle (FW_LND_ANG at most), below the approach altitude, with the sink target raised
  to the glide's sink rate.
- **Speed**: FW_AIRSPD_TRIM is a calibrated airspeed; the aircraft flies the true airspeed (ISA) over
  the ground (no wind).

- **Where the takeoff ends**: `MissionBlock::is_mission_item_reached_or_completed` — a fixed-wing takeoff
  is reached once the altitude exceeds the item's, wherever the aircraft is; `control_auto_takeoff` climbs
  on the line from the launch point toward the takeoff item at the climb-rate target FW_T_CLMB_MAX, at the
  takeoff airspeed (FW_TKO_AIRSPD, else FW_AIRSPD_MIN): the flight-path angle asin(FW_T_CLMB_MAX / true
  takeoff airspeed) (`PX4Autopilot.takeoff_angles`); the proof also judges a climb 10 % faster and the
  geometric model's end at the takeoff item. The first leg after it flies straight to the waypoint.

Not modelled: wind, the takeoff's ground run, the flare;
an RTL flies home at the RTL altitude and circles once there (RTL_TYPE 0's climb in place is not).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mission_planner.jit import njit
from mission_planner.tracking import (
    DT_S,
    HELD_RATE_SHARE,
    LOITER_EXIT_DEG,
    Track,
    _turn,
    eas2tas,
    launch_state,
    measured_takeoff,
    takeoff_climb,
    time_limit,
    with_params,
)

P_GAIN = 0.8885  # AirspeedDirectionController p_gain_ [rad/s]
KINDS = {"home": 0, "start": 0, "takeoff": 1, "waypoint": 2, "loiter": 3, "land": 4, "rtl": 5}


@dataclass
class PX4Autopilot:
    """The PX4 parameters the tracking depends on (their firmware defaults)."""

    airspeed_ms: float = 15.0  # FW_AIRSPD_TRIM
    climb_max_ms: float = 5.0  # FW_T_CLMB_MAX
    sink_max_ms: float = 5.0  # FW_T_SINK_MAX
    climb_target_ms: float = 3.0  # FW_T_CLMB_R_SP: the reference's climb rate in auto modes
    sink_target_ms: float = 2.0  # FW_T_SINK_R_SP
    acc_rad_m: float = 10.0  # NAV_ACC_RAD
    alt_rad_m: float = 10.0  # NAV_FW_ALT_RAD
    altl_rad_m: float = 5.0  # NAV_FW_ALTL_RAD
    loiter_radius_m: float = 80.0  # NAV_LOITER_RAD
    period_s: float = 10.0  # NPFG_PERIOD
    damping: float = 0.7  # NPFG_DAMPING
    roll_tc_s: float = 0.5  # NPFG_ROLL_TC
    switch_mult: float = 0.32  # NPFG_SW_DST_MLT
    period_sf: float = 1.5  # NPFG_PERIOD_SF
    roll_limit_deg: float = 50.0  # FW_R_LIM
    roll_time_const_s: float = 0.4  # FW_R_TC
    alt_tc_s: float = 5.0  # FW_T_ALT_TC
    hrate_ff: float = 0.3  # FW_T_HRATE_FF
    vert_acc_ms2: float = 7.0  # FW_T_VERT_ACC
    land_angle_deg: float = 5.0  # FW_LND_ANG
    takeoff_airspeed_ms: float = -1.0  # FW_TKO_AIRSPD (≤ 0: FW_AIRSPD_MIN)
    airspeed_min_ms: float = 10.0  # FW_AIRSPD_MIN
    climb_fraction: float = HELD_RATE_SHARE  # of the rate limits, what the aircraft holds
    speed_factor: float = 1.0
    takeoff_climb_deg: float = 0.0  # the airframe's, measured ([vehicle] takeoff_climb_deg); 0: from the above

    PARAMS = {"FW_AIRSPD_TRIM": "airspeed_ms", "FW_T_CLMB_MAX": "climb_max_ms", "FW_T_SINK_MAX": "sink_max_ms",
              "FW_T_CLMB_R_SP": "climb_target_ms", "FW_T_SINK_R_SP": "sink_target_ms", "NAV_ACC_RAD": "acc_rad_m",
              "NAV_FW_ALT_RAD": "alt_rad_m", "NAV_FW_ALTL_RAD": "altl_rad_m", "NAV_LOITER_RAD": "loiter_radius_m",
              "NPFG_PERIOD": "period_s", "NPFG_DAMPING": "damping", "NPFG_ROLL_TC": "roll_tc_s",
              "NPFG_SW_DST_MLT": "switch_mult", "NPFG_PERIOD_SF": "period_sf", "FW_R_LIM": "roll_limit_deg",
              "FW_R_TC": "roll_time_const_s", "FW_T_ALT_TC": "alt_tc_s", "FW_T_HRATE_FF": "hrate_ff",
              "FW_T_VERT_ACC": "vert_acc_ms2", "FW_LND_ANG": "land_angle_deg",
              "FW_TKO_AIRSPD": "takeoff_airspeed_ms", "FW_AIRSPD_MIN": "airspeed_min_ms"}

    SIGNED = frozenset({"FW_TKO_AIRSPD"})  # ≤ 0: the takeoff flies at FW_AIRSPD_MIN

    NAME = "PX4"

    def with_params(self, params: dict) -> PX4Autopilot:
        """This autopilot with the values of a parameter dump (PX4's names) where it has them."""
        return with_params(self, params)

    @classmethod
    def of(cls, vehicle, params: dict | None = None) -> PX4Autopilot:
        """The autopilot `fly` sets up for a scenario's [vehicle] (`sitl.params`: FW_T_CLMB_R_SP and
        FW_T_SINK_R_SP are set to the airframe's rates too), overridden by `params`."""
        ap = cls(airspeed_ms=vehicle.airspeed_ms, climb_max_ms=vehicle.max_climb_rate_ms,
                 sink_max_ms=vehicle.max_sink_rate_ms, climb_target_ms=vehicle.max_climb_rate_ms,
                 sink_target_ms=vehicle.max_sink_rate_ms, acc_rad_m=vehicle.acceptance_radius_m,
                 roll_limit_deg=vehicle.max_bank_deg,
                 takeoff_climb_deg=vehicle.takeoff_climb_deg or 0.0)
        return ap.with_params(params) if params else ap

    def takeoff_angles(self, home_z: float) -> tuple[float, float]:
        """The takeoff climb's flight-path angle, degrees: as predicted (FW_T_CLMB_MAX at the takeoff airspeed,
        `control_auto_takeoff`) and the steepest judged (the climb 10 % faster)."""
        eas = self.takeoff_airspeed_ms if self.takeoff_airspeed_ms > 0 else self.airspeed_min_ms
        tas = max(eas * eas2tas(home_z), 1.0)
        predicted, earliest = (min(math.degrees(math.asin(min(1.0, f * self.climb_max_ms / tas))), 45.0)
                               for f in (1.0, 1.1))
        return measured_takeoff(self.takeoff_climb_deg, predicted, earliest)

    def describe(self) -> str:
        return (f"PX4 guidance (NPFG, altitude first order hold, TECS reference {self.climb_target_ms:g}/"
                f"{self.sink_target_ms:g} m/s, limits {self.climb_max_ms:g}/{self.sink_max_ms:g} m/s), "
                f"NAV_ACC_RAD {self.acc_rad_m:g} m, NAV_FW_ALT_RAD {self.alt_rad_m:g} m")

    def vector(self) -> np.ndarray:
        return np.array([self.airspeed_ms * self.speed_factor, self.climb_max_ms, self.sink_max_ms,
                         self.climb_target_ms, self.sink_target_ms, self.acc_rad_m, self.alt_rad_m, self.altl_rad_m,
                         self.loiter_radius_m, self.period_s, self.damping, self.roll_tc_s, self.switch_mult,
                         self.period_sf, math.radians(self.roll_limit_deg), self.roll_time_const_s, self.alt_tc_s,
                         self.hrate_ff, self.vert_acc_ms2, math.radians(self.land_angle_deg), self.climb_fraction])


@njit(cache=True, nogil=True)
def _guide(x, y, psi, v, tx, ty, px, py, curv, bound):  # pragma: no cover - compiled
    """`DirectionalGuidance::guideToPath` + `controlHeading` without wind: the lateral acceleration
    (+ left) toward the path through (px, py) with unit tangent (tx, ty) and curvature `curv` (+ right)."""
    dx, dy = x - px, y - py
    rx, ry = ty, -tx  # the tangent turned 90° clockwise (to its right)
    e = dx * rx + dy * ry  # signed track error, + right of the path
    ne = min(abs(e) / bound, 1.0)
    la = 0.5 * math.pi * (ne - 1.0) * (ne - 1.0)
    s = -1.0 if e >= 0.0 else 1.0  # toward the path
    bx = math.cos(la) * s * rx + math.sin(la) * tx
    by = math.cos(la) * s * ry + math.sin(la) * ty
    bn = math.sqrt(bx * bx + by * by)
    bx, by = bx / bn, by / bn
    vx, vy = v * math.cos(psi), v * math.sin(psi)
    cross = vx * by - vy * bx  # + : the course setpoint is left of the velocity
    if vx * bx + vy * by < 0.0:
        lat = P_GAIN * (v if cross >= 0.0 else -v)
    else:
        lat = P_GAIN * cross
    if curv != 0.0:
        frame_curv = curv / max(1.0 - curv * e, abs(curv) * 0.5)
        tangent_speed = max(vx * tx + vy * ty, 0.0)
        prox = math.sin(la) ** 2
        lat -= v * frame_curv * tangent_speed * prox  # feed-forward (+ right) to + left
    return lat


@njit(cache=True, nogil=True)
def _mission(pts, kinds, radii, st, prm, first, limit, out, reached):  # pragma: no cover - compiled
    """Fly stops first.. (pts frame x, y, z AMSL; kinds as KINDS; radii loiter radii) from the state
    st = t, x, y, z, psi, bank, ref_z, ref_v; prm = PX4Autopilot.vector(). Rows t, x, y, z, stop into
    out; the time each stop is reached into `reached`. Returns the number of rows (−1: out full)."""
    eas, climb_max, sink_max, climb_t, sink_t, acc_rad, alt_rad, altl_rad = (
        prm[0], prm[1], prm[2], prm[3], prm[4], prm[5], prm[6], prm[7])
    loiter_r, period, damping, roll_tc, mult, sf, lim, r_tc, alt_tc, hff, vacc, lnd_ang, held = (
        prm[8], prm[9], prm[10], prm[11], prm[12], prm[13], prm[14], prm[15], prm[16], prm[17], prm[18], prm[19],
        prm[20])
    t, x, y, z, psi, bank, ref_z, ref_v = st[0], st[1], st[2], st[3], st[4], st[5], st[6], st[7]
    period = max(period, math.pi * roll_tc / damping * sf)
    n_stops = pts.shape[0]
    rows = out.shape[0]
    n = 0
    k = first
    while k < n_stops and t < limit:
        kind = kinds[k]
        bx, by, bz = pts[k, 0], pts[k, 1], pts[k, 2]
        ax, ay, az = pts[k - 1, 0], pts[k - 1, 1], pts[k - 1, 2]
        pk = kinds[k - 1]
        line = pk == 2 or pk == 3  # previous setpoint a position / loiter (not a takeoff or home)
        if kind == 5:  # RTL: home (pts[0]) at the RTL altitude, from where the aircraft is
            ax, ay, line = x, y, True
            bx, by = pts[0, 0], pts[0, 1]
        nxt_land = k + 1 < n_stops and kinds[k + 1] == 4
        a_rad = altl_rad if nxt_land else alt_rad
        d_ab = math.sqrt((bx - ax) ** 2 + (by - ay) ** 2)
        dmin = 1e30
        loitering = False
        circle_r = radii[k] if kind == 3 and radii[k] > 0 else loiter_r
        swept = 0.0
        last_ang = 0.0
        phase = 0  # loiter / RTL stops: 0 flying there, 1 circling
        glide = math.tan(lnd_ang)
        if kind == 4 and d_ab > 1.0:
            glide = min(glide, max(az - bz, 0.0) / d_ab)
        done = False
        while t < limit and not done:
            v = eas * eas2tas(z)
            bound = v * period * damping
            sw = min(500.0, bound * mult)
            accept = max(acc_rad, sw)
            dx, dy = bx - x, by - y
            dxy = math.sqrt(dx * dx + dy * dy)
            # the altitude setpoint
            sink_now = sink_t
            if kind == 4:
                sp = min(az, bz + dxy * glide)
                sink_now = max(sink_t, v * glide / math.sqrt(glide * glide + 1.0))
            elif kind == 5:
                sp = bz
            else:
                sp = bz
                lr = circle_r if kind == 3 else 0.0
                if line and d_ab > max(sw, lr):
                    dmin = min(dxy, dmin, d_ab)
                    if dmin > max(sw, lr):
                        sp = az + (bz - az) * (d_ab - dmin) / (d_ab - max(sw, lr))
            # lateral guidance
            if kind == 2 and abs(z - bz) > alt_rad and (dxy < sw or loitering):
                loitering = True  # handle_setpoint_type: circle the waypoint until at its altitude
            if loitering or (kind in (3, 5) and phase == 1):
                cx, cy = (bx, by)
                r = circle_r
                ux, uy = x - cx, y - cy
                dc = math.sqrt(ux * ux + uy * uy)
                if dc < 0.1:
                    ux, uy, dc = math.cos(psi), math.sin(psi), 1.0
                ux, uy = ux / dc, uy / dc
                tx, ty = uy, -ux  # clockwise seen from above
                lat = _guide(x, y, psi, v, tx, ty, cx + ux * r, cy + uy * r, 1.0 / r, bound)
            else:
                abx, aby = bx - ax, by - ay
                if line and d_ab > 1e-3:
                    tx, ty = abx / d_ab, aby / d_ab
                    if abx * (x - ax) + aby * (y - ay) < 0.0 and math.sqrt((x - ax) ** 2 + (y - ay) ** 2) > sw:
                        qx, qy = ax - x, ay - y
                        qn = max(math.sqrt(qx * qx + qy * qy), 1e-6)
                        lat = _guide(x, y, psi, v, qx / qn, qy / qn, ax, ay, 0.0, bound)
                    elif abx * (x - bx) + aby * (y - by) > 0.0:
                        lat = _guide(x, y, psi, v, dx / max(dxy, 1e-6), dy / max(dxy, 1e-6), bx, by, 0.0, bound)
                    else:
                        along = (x - ax) * tx + (y - ay) * ty
                        lat = _guide(x, y, psi, v, tx, ty, ax + along * tx, ay + along * ty, 0.0, bound)
                else:
                    lat = _guide(x, y, psi, v, dx / max(dxy, 1e-6), dy / max(dxy, 1e-6), bx, by, 0.0, bound)
            # roll and heading (the lateral acceleration within g·tan(FW_R_LIM) is the bank within FW_R_LIM)
            psi, bank = _turn(psi, bank, lat, v, lim, max(r_tc, DT_S))
            # TECS: the reference trajectory toward the setpoint, then the height-rate loop
            delta = sp - ref_z
            target_v = math.copysign(min(math.sqrt(2.0 * vacc * abs(delta)), abs(delta) / DT_S), delta)
            target_v = max(-sink_now, min(climb_t, target_v))
            ref_v += max(-vacc * DT_S, min(vacc * DT_S, target_v - ref_v))
            ref_z += ref_v * DT_S
            hdot = (ref_z - z) / alt_tc + hff * ref_v
            hdot = max(-sink_max, min(climb_max, hdot))
            z += max(-sink_max * held, min(climb_max * held, hdot)) * DT_S
            x += v * math.cos(psi) * DT_S
            y += v * math.sin(psi) * DT_S
            t += DT_S
            if n >= rows:
                st[0], st[1], st[2], st[3], st[4], st[5], st[6], st[7] = t, x, y, z, psi, bank, ref_z, ref_v
                return -1
            out[n, 0], out[n, 1], out[n, 2], out[n, 3], out[n, 4] = t, x, y, z, k if kind != 5 else -1
            n += 1
            # reached?
            dx, dy = bx - x, by - y
            dxy = math.sqrt(dx * dx + dy * dy)
            if kind == 4:
                done = dxy <= 2.0 or (d_ab > 1e-3 and (bx - ax) * (x - bx) + (by - ay) * (y - by) > 0.0)
            elif (kind == 3 or kind == 5) and phase == 0:
                if dxy <= circle_r * 1.05:
                    phase = 1
                    last_ang = math.atan2(y - by, x - bx)
            elif kind == 3 or kind == 5:
                ang = math.atan2(y - by, x - bx)
                dang = (ang - last_ang + math.pi) % (2 * math.pi) - math.pi
                swept += abs(dang)
                last_ang = ang
                if abs(z - bz) <= a_rad or swept > 40 * math.pi:
                    if k + 1 >= n_stops or kinds[k + 1] == 5:
                        done = swept >= 2 * math.pi
                    else:
                        to = math.atan2(pts[k + 1, 1] - y, pts[k + 1, 0] - x)
                        off = (to - psi + math.pi) % (2 * math.pi) - math.pi
                        done = abs(off) < math.radians(LOITER_EXIT_DEG) or swept > 6 * math.pi
            else:
                passed = line and d_ab > 1e-3 and (bx - ax) * (x - bx) + (by - ay) * (y - by) > 0.0
                if (dxy <= accept or passed) and abs(z - bz) <= a_rad:
                    done = True
        if done:
            reached[k] = t
        if kind == 4 or kind == 5:
            break
        k += 1
    st[0], st[1], st[2], st[3], st[4], st[5], st[6], st[7] = t, x, y, z, psi, bank, ref_z, ref_v
    return n


def simulate(stops, ap: PX4Autopilot, terrain=None, start: tuple[float, float, float, float] | None = None,
             first: int | None = None, max_time_s: float | None = None, takeoff: str = "predicted") -> Track:
    """Fly `stops` (`flight.Stop`, as `checks.mission_route` makes them) through PX4's guidance.

    As `tracking.simulate`: from the takeoff's end (`takeoff`: "predicted", "earliest" or "latest", as
    `tracking.takeoff_climb`) on the launch course, or from
    `start` (x, y, z, heading in radians from east, counter-clockwise) toward stop `first`; it ends at
    a NAV_LAND's point, one circle at home after an RTL or at a final loiter, or after the last stop.
    PX4 flies no terrain-frame items (`terrain` is not read)."""
    kinds = np.array([KINDS[s.kind] for s in stops], dtype=np.int64)
    pts = np.array([np.asarray(s.xyz, float) for s in stops], dtype=float).reshape(-1, 3)
    radii = np.array([float(s.radius_m or 0.0) for s in stops])
    reached = np.full(len(stops), np.nan)
    if start is None:
        *start, first = launch_state(list(pts), len(stops) > 1 and kinds[0] == 0 and kinds[1] == 1,
                                     takeoff_climb(ap, stops, takeoff))
    x0 = tuple(float(v) for v in start)
    reached[:first] = 0.0
    limit = time_limit(list(pts), ap.airspeed_ms, max_time_s)
    st = np.array([0.0, x0[0], x0[1], x0[2], x0[3], 0.0, x0[2], 0.0])
    notes: list[str] = []
    if first >= len(stops):
        return Track(np.zeros(0), np.zeros((0, 3)), np.zeros(0, int), reached, notes)
    out = np.empty((int(limit / DT_S) + 8, 5))
    n = _mission(pts, kinds, radii, st, ap.vector(), int(first), float(limit), out, reached)
    if n < 0:
        n = out.shape[0]
    if st[0] >= limit:
        notes.append(f"the simulation stopped at {limit:.0f} s before the mission's end")
    rows = out[:n]
    return Track(rows[:, 0].copy(), rows[:, 1:4].copy(), rows[:, 4].astype(int), reached, notes)
