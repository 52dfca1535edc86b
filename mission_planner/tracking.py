"""The autopilot's tracking of a mission, simulated: the path ArduPlane actually flies (issue #14).

`flight.flown_path` is the geometric model of a mission (straight legs, altitude linear from waypoint to
waypoint, the turn arc inside each corner). An autopilot does not fly that: it switches to the next leg
before the waypoint, climbs and sinks at most at its TECS limits, and starts each leg's altitude slope
from where it actually is. This module flies the mission through the guidance laws of ArduPlane's own
source, step by step (`DT_S`), for the vehicle's parameters, and returns the predicted track; `checks`
judges it beside the geometric path.

From the firmware (ArduPlane 4.7, skybrush-io/ardupilot 6a8c9b91):

- **Lateral guidance**: `AP_L1_Control::update_waypoint` — L1 distance 0.3183·NAVL1_DAMPING·
  NAVL1_PERIOD·groundspeed, lateral acceleration K_L1·V²/L1·sin ν with K_L1 = 4·damping², ν the angle
  to the L1 point on the line prev → next (cross-track capture within ±45°); `update_loiter` for
  circles (the capture law and the PD circle law). Bank = atan(a/g) within ROLL_LIMIT_DEG, reached
  with a first-order roll response (`ROLL_TAU_S`); the heading turns at g·tan(bank)/V.
- **Waypoint switching**: `Plane::verify_nav_wp` — reached at `AP_L1_Control::turn_distance`
  (min(WP_RADIUS·EAS2TAS², L1) scaled by the turn angle / 90° below 90°, the angle from
  `Plane::setup_turn_angle`) or when past the finish line (`Location::past_interval_finish_line`).
  The next leg starts from the previous *planned* waypoint (`Plane::set_next_WP`: prev_WP_loc =
  next_WP_loc, cross-tracking); the first leg after the takeoff from where the aircraft is.
- **Altitude target**: `Plane::setup_alt_slope` / `set_offset_altitude_location` /
  `set_target_altitude_proportion` — in AUTO the target moves linearly from the previous waypoint's
  altitude to the next one's with the along-track proportion; a change below ALT_SLOPE_MIN (15 m)
  is demanded at once; a climb below CLIMB_SLOPE_HGT (25 m) above home is demanded at once; when the
  aircraft is more than ALT_SLOPE_MAXHGT (5 m) above a climbing slope, the slope is rebuilt from
  where it is. In RTL a climb is demanded at once and a descent glides (`setup_alt_slope`, RTL case).
- **Height control**: `AP_TECS::_update_height_demand` — the demand is rate limited to TECS_CLMB_MAX
  up and TECS_SINK_MAX down, then low-pass filtered with TECS_HDEM_TCONST; the aircraft follows the
  filtered demand and its rate with the energy loop's time constant TECS_TIME_CONST, never faster
  than the fraction `climb_fraction` of the rate limits that SITL flights achieve (docs/flights.md).
- **Speed**: AIRSPEED_CRUISE is an equivalent airspeed; the aircraft flies the true airspeed
  EAS·EAS2TAS (ISA density at its altitude, `AP_Baro::get_EAS2TAS`) over the ground (no wind).

- **Where the takeoff ends**: `Plane::verify_takeoff` — complete once the altitude above home exceeds the
  NAV_TAKEOFF's, on the course held since the run began (`steer_state.hold_course_cd`), whatever the item's
  position; the next leg starts from there (`next_WP_loc = prev_WP_loc = current_loc`, no cross-tracking).
  The climb to it: full throttle, the pitch at least the NAV_TAKEOFF's (param 1, `Plane::
  get_takeoff_pitch_min_cd`) and at most TECS_PITCH_MAX (PTCH_LIM_MAX_DEG where 0; never below the minimum,
  `AP_TECS::_update_pitch_limits`), TECS pitching for speed (`_SKE_weighting` 2 in the TAKEOFF stage). The
  prediction climbs at the angle TECS_CLMB_MAX makes at the cruise airspeed (the parameter is defined as the
  climb the airframe makes at full throttle there) within that pitch range (`Autopilot.takeoff_angles`), and
  `checks` also judges a climb `TAKEOFF_STEEPER_DEG` steeper than the pitch maximum (the earliest end: a
  descending first leg starts down sooner) and the geometric model's shallowest one (at the takeoff item,
  `flight.takeoff_climb_end`).

Not modelled: wind, the takeoff's speed gain (ArduPlane SITL reached 28 m/s at full throttle and traded it
for height after the takeoff: flown higher than predicted on a climbing first leg), the landing flare (a
NAV_LAND is flown as a glide to its point). Terrain following: a terrain-frame leg's target is the DEM
under the aircraft plus the interpolated height plus ArduPlane's look-ahead for rising ground,
`Plane::lookahead_adjustment`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mission_planner.jit import njit
from mission_planner.raster import ground_at

G = 9.80665
# The share of the TECS rate limits the aircraft holds in a saturated climb or descent: ArduPlane SITL
# held 0.93–0.98 of TECS_CLMB_MAX (10th percentile 0.93, docs/flights.md); the prediction takes the low end.
HELD_RATE_SHARE = 0.93
# How much lower than predicted the flown track may come: the largest shortfall of the flown minimum
# clearance below the predicted one over the ArduPlane SITL flights of docs/flights.md is 5.3 m (round 3;
# round 2's was 4.4 m and gave 5 m); the proof asks the predicted track for min_clearance_m plus this.
PREDICTION_TOLERANCE_M = 6.0
# The share of the TECS rate limits a leg may ask for: below what is held, so that the energy loop has
# room to catch up after each change of slope.
PLANNED_RATE_SHARE = 0.90
# How much steeper than its pitch an aircraft may climb out: ArduPlane SITL, pitch held at TECS_PITCH_MAX
# 15°, climbed at 18.8–20.2° from lift-off (docs/flights.md round 5: 14 flights of rounds 4–5 and the two
# of ../shared/sitl, the airspeed rising to 28 m/s at full throttle); the earliest takeoff end the proof
# judges is at the pitch maximum plus this.
TAKEOFF_STEEPER_DEG = 7.0
# How far a takeoff climb-out measured on one flight (`[vehicle] takeoff_climb_deg`, from the start of the run
# to the takeoff altitude) strays on others of the same airframe: ArduPlane SITL's 14 flights of rounds 4–5
# spread over 17.5–19.2° (takeoffs to 60–80 m; the two of ../shared/sitl 16.8° to 50 m, 18.4° to 100 m: a
# longer climb dilutes the ground roll), PX4 SIH's 15 over 13.1–13.3°. With a measured climb-out the proof
# judges it this much steeper and shallower too (beside the pitch maximum's and the takeoff item's ends).
TAKEOFF_MEASURED_SPREAD_DEG = 3.0
DT_S = 0.2  # simulation step (ArduPlane runs its navigation at 10–50 Hz; 0.2 s is within ~1 m of 0.05 s)
ROLL_TAU_S = 0.6  # first-order roll response to the demanded bank (fitted on SITL flights)
LOITER_EXIT_DEG = 10.0
TERRAIN_LOOKAHEAD_M = 2000.0  # TERRAIN_LOOKAHD
TERRAIN_SPACING_M = 100.0  # TERRAIN_SPACING  # a loiter ends when the aircraft heads at the next waypoint within this


@njit(cache=True, nogil=True)
def eas2tas(alt_amsl_m: float) -> float:  # pragma: no cover - compiled
    """sqrt(ρ₀/ρ) in the ISA troposphere (`AP_Baro::get_EAS2TAS` with the standard temperature)."""
    t = 288.15 - 0.0065 * max(-500.0, min(alt_amsl_m, 11000.0))
    rho = 101325.0 * (t / 288.15) ** 5.25588 / (287.053 * t)
    return math.sqrt(1.225 / rho)


@njit(cache=True, nogil=True)
def _l1_line(x, y, psi, v, ax, ay, bx, by, damping, period):  # pragma: no cover - compiled
    """`AP_L1_Control::update_waypoint` from A to B: the demanded lateral acceleration (+ left)."""
    l1 = 0.3183099 * damping * period * v
    abx, aby = bx - ax, by - ay
    n = math.hypot(abx, aby)
    if n < 1e-6:
        abx, aby = bx - x, by - y
        n = math.hypot(abx, aby)
        if n < 1e-6:
            return 0.0
    abx, aby = abx / n, aby / n
    vx, vy = v * math.cos(psi), v * math.sin(psi)
    px, py = x - ax, y - ay
    dist_a = math.hypot(px, py)
    along = px * abx + py * aby
    if dist_a > l1 and along / max(dist_a, 1.0) < -0.7071:
        ux, uy = -px / dist_a, -py / dist_a
        nu = math.atan2(ux * vy - uy * vx, ux * vx + uy * vy)
    elif along > n + v * 3:
        qx, qy = bx - x, by - y
        d = max(math.hypot(qx, qy), 1e-6)
        ux, uy = qx / d, qy / d
        nu = math.atan2(ux * vy - uy * vx, ux * vx + uy * vy)
    else:
        xtrack = abx * py - aby * px  # + left of the line
        nu2 = math.atan2(abx * vy - aby * vx, abx * vx + aby * vy)
        nu1 = math.asin(max(-0.7071, min(0.7071, xtrack / max(l1, 0.1))))
        nu = nu1 + nu2
    nu = max(-math.pi / 2, min(math.pi / 2, nu))
    k = 4.0 * damping ** 2
    return -k * v * v / l1 * math.sin(nu)  # ν + to the right of the velocity → turn left (+)


@njit(cache=True, nogil=True)
def _turn(psi, bank, lat_acc, v, lim, tau):  # pragma: no cover - compiled
    """The bank toward atan(a/g) within ±lim (first order, time constant tau: ROLL_TAU_S for ArduPlane,
    FW_R_TC for PX4) and the heading it turns: (psi, bank)."""
    bank_dem = max(-lim, min(lim, math.atan(lat_acc / G)))
    bank += (bank_dem - bank) * min(1.0, DT_S / tau)
    psi = (psi + G * math.tan(bank) / v * DT_S + math.pi) % (2 * math.pi) - math.pi
    return psi, bank


@njit(cache=True, nogil=True)
def _tecs(target, z, h_in_prev, h_rl, h_lpf, climb, sink, hdem, tconst, held):  # pragma: no cover - compiled
    """`AP_TECS::_update_height_demand` and the energy loop's response, one step: (z, h_in_prev, h_rl, h_lpf)."""
    h_in = 0.5 * (target + h_in_prev)
    h_rl = min(max(h_in, h_rl - sink * DT_S), h_rl + climb * DT_S)
    coef = min(DT_S / (DT_S + max(hdem, DT_S)), 1.0)
    rate_dem = (h_rl - h_lpf) / hdem
    h_lpf = h_rl * coef + (1 - coef) * h_lpf
    vz = rate_dem + (h_lpf - z) / tconst
    z += max(-sink * held, min(climb * held, vz)) * DT_S
    return z, target, h_rl, h_lpf


@dataclass
class Autopilot:
    """The ArduPlane parameters the tracking depends on (their firmware defaults)."""

    airspeed_ms: float = 18.0  # AIRSPEED_CRUISE (EAS); the project's default vehicle
    climb_max_ms: float = 5.0  # TECS_CLMB_MAX
    sink_max_ms: float = 5.0  # TECS_SINK_MAX
    wp_radius_m: float = 90.0  # WP_RADIUS
    loiter_radius_m: float = 60.0  # WP_LOITER_RAD
    l1_period_s: float = 17.0  # NAVL1_PERIOD
    l1_damping: float = 0.75  # NAVL1_DAMPING
    roll_limit_deg: float = 45.0  # ROLL_LIMIT_DEG
    alt_slope_min_m: float = 15.0  # ALT_SLOPE_MIN
    alt_slope_maxhgt_m: float = 5.0  # ALT_SLOPE_MAXHGT
    climb_slope_hgt_m: float = 25.0  # CLIMB_SLOPE_HGT
    hdem_tconst_s: float = 3.0  # TECS_HDEM_TCONST
    time_const_s: float = 5.0  # TECS_TIME_CONST
    climb_fraction: float = HELD_RATE_SHARE  # of the rate limits, what the aircraft holds (SITL flights)
    speed_factor: float = 1.0  # true airspeed over EAS·EAS2TAS(ISA): a warmer day, TECS's speed drift
    takeoff_pitch_deg: float = 15.0  # the NAV_TAKEOFF's param 1 (the builder writes [vehicle] takeoff_pitch_deg)
    pitch_max_deg: float = 15.0  # TECS_PITCH_MAX (0: PTCH_LIM_MAX_DEG)
    pitch_lim_max_deg: float = 20.0  # PTCH_LIM_MAX_DEG
    takeoff_climb_deg: float = 0.0  # the airframe's, measured ([vehicle] takeoff_climb_deg); 0: from the above

    PARAMS = {"AIRSPEED_CRUISE": "airspeed_ms", "TECS_CLMB_MAX": "climb_max_ms", "TECS_SINK_MAX": "sink_max_ms",
              "WP_RADIUS": "wp_radius_m", "WP_LOITER_RAD": "loiter_radius_m", "NAVL1_PERIOD": "l1_period_s",
              "NAVL1_DAMPING": "l1_damping", "ROLL_LIMIT_DEG": "roll_limit_deg", "ALT_SLOPE_MIN": "alt_slope_min_m",
              "ALT_SLOPE_MAXHGT": "alt_slope_maxhgt_m", "CLIMB_SLOPE_HGT": "climb_slope_hgt_m",
              "TECS_HDEM_TCONST": "hdem_tconst_s", "TECS_TIME_CONST": "time_const_s",
              "TECS_PITCH_MAX": "pitch_max_deg", "PTCH_LIM_MAX_DEG": "pitch_lim_max_deg"}

    NAME = "ArduPlane"

    def with_params(self, params: dict) -> Autopilot:
        """This autopilot with the values of a parameter dump (names as ArduPlane's) where it has them."""
        return with_params(self, params)

    def describe(self) -> str:
        return (f"ArduPlane guidance, TECS {self.climb_max_ms:g}/{self.sink_max_ms:g} m/s, "
                f"WP_RADIUS {self.wp_radius_m:g} m, NAVL1_PERIOD {self.l1_period_s:g} s")

    def takeoff_angles(self, home_z: float) -> tuple[float, float]:
        """The takeoff climb's flight-path angle, degrees: as predicted (TECS_CLMB_MAX at the cruise airspeed,
        within the takeoff's pitch range) and the steepest judged (the pitch maximum + TAKEOFF_STEEPER_DEG)."""
        low = self.takeoff_pitch_deg if self.takeoff_pitch_deg > 0 else 4.0  # do_takeoff: 4° if unset
        high = max(low, self.pitch_max_deg if self.pitch_max_deg > 0 else self.pitch_lim_max_deg)
        tas = max(self.airspeed_ms * self.speed_factor * eas2tas(home_z), 1.0)
        climb = math.degrees(math.asin(min(1.0, self.climb_max_ms / tas)))
        return measured_takeoff(self.takeoff_climb_deg, min(max(climb, low), high),
                                min(high + TAKEOFF_STEEPER_DEG, 45.0))

    @classmethod
    def of(cls, vehicle, params: dict | None = None) -> Autopilot:
        """The autopilot `fly` sets up for a scenario's [vehicle] (sitl.params), overridden by `params`."""
        ap = cls(airspeed_ms=vehicle.airspeed_ms, climb_max_ms=vehicle.max_climb_rate_ms,
                 sink_max_ms=vehicle.max_sink_rate_ms, wp_radius_m=vehicle.acceptance_radius_m,
                 roll_limit_deg=vehicle.max_bank_deg, takeoff_pitch_deg=vehicle.takeoff_pitch_deg,
                 takeoff_climb_deg=vehicle.takeoff_climb_deg or 0.0)
        return ap.with_params(params) if params else ap


def measured_takeoff(measured: float, predicted: float, earliest: float) -> tuple[float, float]:
    """The takeoff angles (predicted, steepest judged) with the airframe's climb-out measured on a flight
    (`measured` > 0, `[vehicle] takeoff_climb_deg`): predicted at it, the steepest at least
    TAKEOFF_MEASURED_SPREAD_DEG above it; without one, the autopilot's own."""
    if measured > 0:
        return measured, max(earliest, min(measured + TAKEOFF_MEASURED_SPREAD_DEG, 45.0))
    return predicted, earliest


def with_params(ap, params: dict):
    """`ap` (an autopilot dataclass with PARAMS: parameter name → field) with the finite numeric values of a
    parameter dump where it has them (a value that is not a number is left out), as magnitudes except the
    parameters in its SIGNED, whose sign means something (PX4's FW_TKO_AIRSPD ≤ 0: "use FW_AIRSPD_MIN")."""
    import dataclasses

    signed = getattr(ap, "SIGNED", frozenset())
    new = {}
    for name, attr in ap.PARAMS.items():
        if name in params:
            try:
                value = float(params[name])
            except (TypeError, ValueError):
                continue
            if math.isfinite(value):
                new[attr] = value if name in signed else abs(value)
    return dataclasses.replace(ap, **new)


TAKEOFF_ENDS = ("predicted", "earliest", "latest")


def launch_state(pts: list[np.ndarray], takeoff_first: bool, climb_deg: float | None = None
                 ) -> tuple[float, float, float, float, int]:
    """Where a predicted track starts without a given state: at the takeoff's end or at the first stop, heading
    along the climb-out (else toward the next stop); (x, y, z, heading, first stop flown to). The takeoff
    (stop 1 after home, on the ground) ends where a climb at `climb_deg` from home along the course to the
    takeoff item reaches the item's altitude — before or past the item: both autopilots end it on altitude
    alone (`Plane::verify_takeoff`, PX4 `MissionBlock::is_mission_item_reached_or_completed`) — or, with
    `climb_deg` None, at the item (where `flight.takeoff_climb_end` put it)."""
    k0 = 1 if takeoff_first else 0
    a = pts[k0]
    prev = pts[k0 - 1] if k0 > 0 else a
    nxt = pts[min(k0 + 1, len(pts) - 1)]
    psi = _bearing(prev[0], prev[1], a[0], a[1]) if math.hypot(*(a[:2] - prev[:2])) > 1 else \
        _bearing(a[0], a[1], nxt[0], nxt[1])
    x, y = float(a[0]), float(a[1])
    if takeoff_first and climb_deg is not None and climb_deg > 0:
        run = max(0.0, float(a[2] - prev[2])) / math.tan(math.radians(min(climb_deg, 89.0)))
        x, y = float(prev[0]) + run * math.cos(psi), float(prev[1]) + run * math.sin(psi)
    return x, y, float(a[2]), psi, k0 + 1


def takeoff_climb(ap, stops, takeoff: str) -> float | None:
    """The takeoff climb angle a track starts from: `takeoff` is "predicted" (the autopilot's, or the
    airframe's measured climb-out), "earliest" (the steepest the proof judges) or "latest" (None: at the
    takeoff item, the geometric model's end; or a measured climb-out's shallow end where that lies beyond)."""
    if takeoff not in TAKEOFF_ENDS:
        raise ValueError(f"takeoff must be one of {TAKEOFF_ENDS}, not {takeoff!r}")
    home = np.asarray(stops[0].xyz, float)
    if takeoff == "latest":
        # At the takeoff item — or later, where a measured climb-out, made TAKEOFF_MEASURED_SPREAD_DEG shallower,
        # reaches its altitude beyond it.
        measured = ap.takeoff_climb_deg
        if measured > 0 and len(stops) > 1:
            item = np.asarray(stops[1].xyz, float)
            at_item = math.degrees(math.atan2(float(item[2] - home[2]), max(math.hypot(*(item[:2] - home[:2])), 1e-9)))
            if measured - TAKEOFF_MEASURED_SPREAD_DEG < at_item:
                return max(measured - TAKEOFF_MEASURED_SPREAD_DEG, 0.5)
        return None
    predicted, earliest = ap.takeoff_angles(float(home[2]))
    return predicted if takeoff == "predicted" else earliest


def time_limit(pts: list[np.ndarray], airspeed_ms: float, max_time_s: float | None) -> float:
    """The simulated time a mission is flown for at most: three times its length at the airspeed, plus 20
    minutes (or `max_time_s`)."""
    total = sum(math.hypot(*(pts[i][:2] - pts[i - 1][:2])) for i in range(1, len(pts)))
    return max_time_s or (3.0 * total / max(airspeed_ms, 1.0) + 1200.0)


@dataclass
class Track:
    """The predicted track: time, frame x, y, z AMSL per step; the stop index each step flies toward;
    the time each stop was reached (NaN where never)."""

    t_s: np.ndarray
    xyz: np.ndarray
    target: np.ndarray
    reached_s: np.ndarray
    notes: list[str] = field(default_factory=list)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class _Sim:
    def __init__(self, ap: Autopilot, home_z: float):
        self.ap = ap
        self.home_z = home_z
        self.t = 0.0
        self.x = self.y = self.z = self.psi = self.bank = 0.0
        self.h_in_prev = self.h_rl = self.h_lpf = None
        self.rows: list[tuple[float, float, float, float, int]] = []

    def start(self, x, y, z, psi):
        self.x, self.y, self.z, self.psi = float(x), float(y), float(z), float(psi)
        self.h_in_prev = self.h_rl = self.h_lpf = self.z

    def speed(self) -> float:
        return self.ap.airspeed_ms * self.ap.speed_factor * eas2tas(self.z)

    def l1_dist(self, v: float) -> float:
        return 0.3183099 * self.ap.l1_damping * self.ap.l1_period_s * v

    def lat_acc_line(self, ax, ay, bx, by) -> float:
        """`_l1_line` from where the aircraft is."""
        return _l1_line(self.x, self.y, self.psi, self.speed(), float(ax), float(ay), float(bx), float(by),
                        self.ap.l1_damping, self.ap.l1_period_s)

    def lat_acc_loiter(self, cx, cy, radius, direction) -> float:
        """`AP_L1_Control::update_loiter` around (cx, cy): direction +1 clockwise (ArduPlane's default)."""
        v = self.speed()
        l1 = self.l1_dist(v)
        omega = 2 * math.pi / self.ap.l1_period_s
        kx, kv = omega * omega, 2.0 * self.ap.l1_damping * omega
        k = 4.0 * self.ap.l1_damping ** 2
        rx, ry = self.x - cx, self.y - cy  # centre → aircraft
        d = math.hypot(rx, ry)
        ux, uy = (rx / d, ry / d) if d > 0.1 else (math.cos(self.psi), math.sin(self.psi))
        vx, vy = v * math.cos(self.psi), v * math.sin(self.psi)
        # ArduPilot works in north-east (x north, y east; cross product sign flips against east-north).
        xtrack_cap = -(ux * vy - uy * vx)
        ltrack_cap = -(vx * ux + vy * uy)
        nu = max(-math.pi / 2, min(math.pi / 2, math.atan2(xtrack_cap, ltrack_cap)))
        cap = k * v * v / l1 * math.sin(nu)
        err = d - radius
        pd = err * kx + (-ltrack_cap) * kv
        tangent = xtrack_cap * direction
        if ltrack_cap < 0 and tangent < 0:
            pd = max(pd, 0.0)
        ctr = tangent * tangent / max(0.5 * radius, radius + err)
        circ = direction * (pd + ctr)
        acc = cap if (err > 0 and direction * cap < direction * circ) else circ
        return -acc  # ArduPilot's + is a right turn (clockwise seen from above); here + is left

    def height(self, target: float) -> None:
        """`_tecs` on the simulator's state."""
        ap = self.ap
        self.z, self.h_in_prev, self.h_rl, self.h_lpf = _tecs(
            float(target), self.z, self.h_in_prev, self.h_rl, self.h_lpf, ap.climb_max_ms, ap.sink_max_ms,
            ap.hdem_tconst_s, ap.time_const_s, ap.climb_fraction)

    def step(self, lat_acc: float, target_z: float, aim: int) -> None:
        v = self.speed()
        self.psi, self.bank = _turn(self.psi, self.bank, float(lat_acc), v, math.radians(self.ap.roll_limit_deg),
                                    ROLL_TAU_S)
        self.height(target_z)
        vh = v  # the vertical speed is small beside the airspeed: the path is flown at v over the ground
        self.x += vh * math.cos(self.psi) * DT_S
        self.y += vh * math.sin(self.psi) * DT_S
        self.t += DT_S
        self.rows.append((self.t, self.x, self.y, self.z, aim))


@njit(cache=True, nogil=True)
def _lookahead(x, y, bx, by, dist, v, climb, cmap, rmap, mx0, my0, mstep, dem):  # pragma: no cover - compiled
    """`Plane::lookahead_adjustment` / `AP_Terrain::lookahead`: the rise of the DEM toward the next
    waypoint (within TERRAIN_LOOKAHD, every TERRAIN_SPACING) above a climb at half the TECS climb rate,
    added to a terrain-following target so that the climb starts early (0 where the DEM has no data)."""
    n = int(min(dist, TERRAIN_LOOKAHEAD_M) // TERRAIN_SPACING_M)
    if n <= 0:
        return 0.0
    bearing = math.atan2(by - y, bx - x)
    here = ground_at(x, y, cmap, rmap, mx0, my0, mstep, dem)
    best = 0.0
    for i in range(1, n + 1):
        d = TERRAIN_SPACING_M * i
        rise = (ground_at(x + d * math.cos(bearing), y + d * math.sin(bearing), cmap, rmap, mx0, my0, mstep, dem)
                - here - 0.5 * climb / v * d)
        if math.isfinite(rise) and rise > best:
            best = rise
    return min(best, 1000.0)


@njit(cache=True, nogil=True)
def _leg(st, prm, ax, ay, bx, by, bz, offset, accept, loiter_r, home_z, limit, k, out, n, following, agl_a, agl_b,
         cmap, rmap, mx0, my0, mstep, dem):  # pragma: no cover - compiled
    """The inner loop of a leg to a waypoint / loiter / land point: its target height, then `_l1_line`,
    `_turn`, `_tecs` as `_Sim.step` (st = t, x, y, z, psi, bank, h_in_prev, h_rl, h_lpf; prm = EAS·speed
    factor, L1 damping, L1 period, roll limit rad, climb max, sink max, HDEM tconst, time const, held
    share, CLIMB_SLOPE_HGT, ALT_SLOPE_MAXHGT). Without terrain `following` the target is the glide slope
    to `bz` (`offset` below it at the start); between two terrain-frame stops it is the DEM under the
    aircraft plus the height above it (`agl_a` → `agl_b` along the leg) plus `_lookahead`, asked every
    second as `Plane::update_alt` asks `AP_Terrain` at 1 Hz (`cmap`..`dem` are `Terrain.kernel_args`).
    Rows into out[n:]; returns the new n (−1: out full)."""
    t, x, y, z, psi, bank, h_in_prev, h_rl, h_lpf = st[0], st[1], st[2], st[3], st[4], st[5], st[6], st[7], st[8]
    eas, damping, period, lim, climb, sink, hdem, tconst, held, climb_hgt, maxhgt = (
        prm[0], prm[1], prm[2], prm[3], prm[4], prm[5], prm[6], prm[7], prm[8], prm[9], prm[10])
    rows = out.shape[0]
    look, next_look = 0.0, t
    while t < limit:
        abx, aby = bx - ax, by - ay
        d2 = abx * abx + aby * aby
        p = 1.0 if d2 < 1e-3 else ((x - ax) * abx + (y - ay) * aby) / d2
        dist = math.hypot(bx - x, by - y)
        if loiter_r < 0.0:
            if dist <= accept or p >= 1.0:
                break
        elif dist <= loiter_r * 1.05:
            break
        q = max(0.0, min(1.0, p))
        v = eas * eas2tas(z)
        if following:
            if t >= next_look:
                look, next_look = _lookahead(x, y, bx, by, dist, v, climb, cmap, rmap, mx0, my0, mstep, dem), t + 1.0
            target = ground_at(x, y, cmap, rmap, mx0, my0, mstep, dem) + agl_a + (agl_b - agl_a) * q + look
        else:
            target = bz - offset * (1.0 - q)
            if offset > 0 and z - home_z < climb_hgt:
                target = bz
            elif offset > 0 and z - target > maxhgt and q < 1.0:
                offset = (bz - z) / max(1.0 - q, 1e-3)  # rebuilt from where it is
                target = bz - offset * (1.0 - q)
        lat = _l1_line(x, y, psi, v, ax, ay, bx, by, damping, period)
        psi, bank = _turn(psi, bank, lat, v, lim, ROLL_TAU_S)
        z, h_in_prev, h_rl, h_lpf = _tecs(target, z, h_in_prev, h_rl, h_lpf, climb, sink, hdem, tconst, held)
        x += v * math.cos(psi) * DT_S
        y += v * math.sin(psi) * DT_S
        t += DT_S
        if n >= rows:
            n = -1
            break
        out[n, 0], out[n, 1], out[n, 2], out[n, 3], out[n, 4] = t, x, y, z, k
        n += 1
    st[0], st[1], st[2], st[3], st[4], st[5], st[6], st[7], st[8] = t, x, y, z, psi, bank, h_in_prev, h_rl, h_lpf
    return n


def _bearing(ax, ay, bx, by) -> float:
    return math.atan2(by - ay, bx - ax)


_CACHE: dict = {}
_CACHE_SIZE = 8


def simulate(stops, ap: Autopilot, terrain, start: tuple[float, float, float, float] | None = None,
             first: int | None = None, max_time_s: float | None = None, takeoff: str = "predicted") -> Track:
    """Fly `stops` (`flight.Stop`, as `checks.mission_route` makes them) through ArduPlane's guidance.

    The track starts at the takeoff's end (`launch_state`: where the climb of `takeoff_climb(ap, stops,
    takeoff)` reaches the altitude of the stop after home) on the launch course, or at `start`
    (x, y, z, heading in radians from east, counter-clockwise) flying toward stop `first`. `terrain`
    (`terrain.Terrain`) gives the DEM under terrain-frame items. It ends at a NAV_LAND's point, or one circle at home
    after an RTL, or after the last stop. Without terrain-frame stops the track does not depend on the
    ground: the last few are kept and a repeated mission is not flown again (the returned Track is
    shared; treat it as read-only)."""
    key = None
    if all(s.agl_m is None for s in stops):
        key = (tuple((s.kind, np.asarray(s.xyz, float).tobytes(), float(s.radius_m)) for s in stops),
               tuple(getattr(ap, f) for f in ap.__dataclass_fields__), start, first, max_time_s, takeoff)
        if key in _CACHE:
            return _CACHE[key]
    track = _simulate(stops, ap, terrain, start, first, max_time_s, takeoff)
    if key is not None:
        if len(_CACHE) >= _CACHE_SIZE:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = track
    return track


def _simulate(stops, ap: Autopilot, terrain, start, first, max_time_s, takeoff="predicted") -> Track:
    kinds = [s.kind for s in stops]
    pts = [np.asarray(s.xyz, float) for s in stops]
    home_z = float(pts[0][2])
    sim = _Sim(ap, home_z)
    reached = np.full(len(stops), np.nan)
    notes: list[str] = []
    if start is None:
        *start, first = launch_state(pts, len(stops) > 1 and kinds[0] == "home" and kinds[1] == "takeoff",
                                     takeoff_climb(ap, stops, takeoff))
    sim.start(*start)
    reached[: first] = 0.0
    limit = time_limit(pts, ap.airspeed_ms, max_time_s)
    crosstrack = False  # the first leg is flown from where the aircraft is (`Plane::set_next_WP`)
    prev_xyz = np.array([sim.x, sim.y, sim.z])
    k = first
    while k < len(stops) and sim.t < limit:
        b = pts[k]
        kind = kinds[k]
        if kind == "rtl":
            _fly_rtl(sim, b, pts[0], limit)
            reached[k] = sim.t
            break
        a = prev_xyz if crosstrack else np.array([sim.x, sim.y, sim.z])
        a_z = float(prev_xyz[2])
        nxt = next((j for j in range(k + 1, len(stops)) if kinds[j] != "rtl"), None)
        turn = 90.0
        if nxt is not None and kind == "waypoint":
            turn = abs(math.degrees(_wrap(_bearing(b[0], b[1], pts[nxt][0], pts[nxt][1]) -
                                          _bearing(a[0], a[1], b[0], b[1]))))
        offset = float(b[2]) - a_z
        if abs(offset) < ap.alt_slope_min_m and kind != "land":
            offset = 0.0
        agl_a = stops[k - 1].agl_m if k > 0 else None
        agl_b = stops[k].agl_m
        v = sim.speed()
        accept = min(ap.wp_radius_m * eas2tas(sim.z) ** 2, sim.l1_dist(v))
        accept = accept if turn >= 90 else accept * turn / 90.0
        if kind == "land":
            accept = 0.0
        loiter_r = max(stops[k].radius_m, ap.loiter_radius_m) if kind == "loiter" else -1.0
        following = agl_a is not None and agl_b is not None
        _compiled_leg(sim, a, b, 0.0 if following else offset, accept, loiter_r, home_z, limit, k, terrain,
                      (agl_a, agl_b) if following else None)
        if kind == "loiter":
            _fly_loiter(sim, b, loiter_r, pts[nxt] if nxt is not None else None, k, limit)
        reached[k] = sim.t
        if kind == "land":
            break
        prev_xyz = b
        crosstrack = True
        k += 1
    if sim.t >= limit:
        notes.append(f"the simulation stopped at {limit:.0f} s before the mission's end")
    rows = np.array(sim.rows) if sim.rows else np.zeros((0, 5))
    return Track(rows[:, 0], rows[:, 1:4], rows[:, 4].astype(int), reached, notes)


def _compiled_leg(sim: _Sim, a, b, offset: float, accept: float, loiter_r: float, home_z: float, limit: float,
                  k: int, terrain, agl: tuple[float, float] | None = None) -> None:
    """`_leg` on the simulator's state (its rows appended); `agl`, the heights above the DEM at both
    ends, makes it a terrain-following leg."""
    ap = sim.ap
    st = np.array([sim.t, sim.x, sim.y, sim.z, sim.psi, sim.bank, sim.h_in_prev, sim.h_rl, sim.h_lpf])
    prm = np.array([ap.airspeed_ms * ap.speed_factor, ap.l1_damping, ap.l1_period_s, math.radians(ap.roll_limit_deg),
                    ap.climb_max_ms, ap.sink_max_ms, ap.hdem_tconst_s, ap.time_const_s, ap.climb_fraction,
                    ap.climb_slope_hgt_m, ap.alt_slope_maxhgt_m])
    agl_a, agl_b = agl if agl is not None else (0.0, 0.0)
    while True:
        out = np.empty((int((limit - sim.t) / DT_S) + 8, 5))
        n = _leg(st, prm, float(a[0]), float(a[1]), float(b[0]), float(b[1]), float(b[2]), float(offset),
                 float(accept), float(loiter_r), float(home_z), float(limit), int(k), out, 0, agl is not None,
                 float(agl_a), float(agl_b), *terrain.kernel_args)
        full = n < 0
        sim.rows.extend(map(tuple, out[: out.shape[0] if full else n].tolist()))
        sim.t, sim.x, sim.y, sim.z, sim.psi, sim.bank, sim.h_in_prev, sim.h_rl, sim.h_lpf = (float(v) for v in st)
        if not full:
            return


def _fly_loiter(sim: _Sim, centre, radius: float, nxt, k: int, limit: float) -> None:
    """Circle (clockwise) to the loiter's altitude, then until heading at the next stop (ArduPlane
    `verify_loiter_to_alt` / `verify_loiter_heading`), at most two circles past reaching it."""
    z = float(centre[2])
    swept = 0.0
    last = math.atan2(sim.y - centre[1], sim.x - centre[0])
    while sim.t < limit:
        sim.step(sim.lat_acc_loiter(centre[0], centre[1], radius, 1), z, k)
        ang = math.atan2(sim.y - centre[1], sim.x - centre[0])
        swept += abs(_wrap(ang - last))
        last = ang
        if abs(sim.z - z) > 5.0 and swept < 2 * math.pi * 20:
            continue
        if nxt is None:
            if swept >= 2 * math.pi:
                return
            continue
        to = _bearing(sim.x, sim.y, nxt[0], nxt[1])
        if abs(math.degrees(_wrap(to - sim.psi))) < LOITER_EXIT_DEG or swept > 4 * math.pi + 2 * math.pi:
            return


def _fly_rtl(sim: _Sim, rtl_xyz, home, limit: float) -> None:
    """`Plane::do_RTL`: straight home at the RTL altitude (a climb demanded at once, a descent glided
    over the return), then one circle of WP_LOITER_RAD there."""
    a = np.array([sim.x, sim.y, sim.z])
    z_rtl = float(rtl_xyz[2])
    offset = z_rtl - float(a[2]) if sim.z > z_rtl else 0.0
    radius = sim.ap.loiter_radius_m
    while sim.t < limit:
        abx, aby = home[0] - a[0], home[1] - a[1]
        d2 = abx * abx + aby * aby
        q = 1.0 if d2 < 1e-3 else max(0.0, min(1.0, ((sim.x - a[0]) * abx + (sim.y - a[1]) * aby) / d2))
        if math.hypot(home[0] - sim.x, home[1] - sim.y) <= radius:
            break
        sim.step(sim.lat_acc_line(a[0], a[1], home[0], home[1]), z_rtl - offset * (1 - q), -1)
    centre = np.array([home[0], home[1], z_rtl])
    _fly_loiter(sim, centre, radius, None, -1, limit)
