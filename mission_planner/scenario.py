"""Scenario files (TOML, SPEC.md §8): terrain, start, goal, threats, vehicle, space, planner, mission.

`load_scenario(path)` validates every key and resolves the scenario into the planning frame once;
optimizers, checkers, exporters and the validator all share the resulting `Scenario`.

Every key, its default and its range is in `SCHEMA` below, the one place they are documented
(`docs/scenario.md` is generated from it).
"""

from __future__ import annotations

import difflib
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mission_planner.errors import MissionPlannerError, ScenarioError

G = 9.80665  # m/s²

NUM = (int, float)


@dataclass(frozen=True)
class Key:
    """One scenario key: its type, default (None = required or derived), range and meaning."""

    types: tuple
    default: Any
    doc: str
    lo: float | None = None
    hi: float | None = None
    choices: tuple | None = None


# table → key → Key. "start"/"goal" take exactly one of alt_agl_m / alt_amsl_m.
_POINT = {
    "lat": Key(NUM, None, "latitude, degrees (WGS 84)", -90, 90),
    "lon": Key(NUM, None, "longitude, degrees (WGS 84)", -180, 180),
    "alt_agl_m": Key(NUM, None, "altitude above the DEM's ground, m (or give alt_amsl_m)", 0, 20000),
    "alt_amsl_m": Key(NUM, None, "altitude above mean sea level, m (or give alt_agl_m)", -500, 20000),
}
SCHEMA: dict[str, dict[str, Key]] = {
    "terrain": {
        "dem": Key((str, list), None, "DEM path (relative to the scenario file), list of adjoining tiles, "
                   "a built-in name such as \"builtin:jacksboro\", or \"copernicus:auto\" / \"srtm1:auto\" / "
                   "\"srtm3:auto\": the tiles covering the scenario, fetched once into the cache (dem fetch)"),
        "margin_km": Key(NUM, 5.0, "with a :auto DEM: the area read around start, goal and threats, km "
                         "(ignored when [space] west/east/south/north crop it)", 0.5, 500),
        "dem_datum": Key((str,), None, "vertical datum of the DEM's heights when the file does not say: "
                         "egm96 (SRTM, DTED), egm2008 (Copernicus), wgs84 (ellipsoidal)",
                         choices=("egm96", "egm2008", "wgs84")),
        "vertical_datum": Key((str,), None, "datum to plan in (the mission's AMSL altitudes): egm96, egm2008, "
                              "wgs84; converted with PROJ's geoid grids (default: the DEM's own)",
                              choices=("egm96", "egm2008", "wgs84")),
        "fill": Key((str,), "none", "nodata handling: none (a route needing a void is refused), nearest, "
                    "interpolate", choices=("none", "nearest", "interpolate")),
        "vertical_error_m": Key(NUM, 10.0, "the DEM's vertical error, m: the least height above the DEM kept "
                                "near the takeoff and the landing, where min_clearance_m is not asked", 0, 500),
    },
    "start": _POINT,
    "goal": _POINT,
    "goals": {**_POINT,
              "name": Key((str,), "", "label shown in reports and the mission"),
              "loiter_turns": Key((int,), 0, "circles to fly at this goal (NAV_LOITER_TURNS; 0: fly through it — "
                                  "but a join sharper than max_turn_deg gets one circle)", 0, 100)},
    "threats": {
        "lat": Key(NUM, None, "centre latitude, degrees", -90, 90),
        "lon": Key(NUM, None, "centre longitude, degrees", -180, 180),
        "alt_amsl_m": Key(NUM, None, "centre altitude AMSL, m", -500, 20000),
        "radius_m": Key(NUM, None, "sphere radius, m", 1, 1e6),
        "name": Key((str,), "", "label shown in reports and plots"),
    },
    "no_fly": {
        "name": Key((str,), "", "label shown in reports and plots"),
        "polygon": Key((list,), None, "the zone's ring: [[lat, lon], ...] (at least 3 points; or give lat, lon, "
                       "radius_m for a circle)"),
        "lat": Key(NUM, None, "circle centre latitude, degrees", -90, 90),
        "lon": Key(NUM, None, "circle centre longitude, degrees", -180, 180),
        "radius_m": Key(NUM, None, "circle radius, m", 1, 1e6),
        "floor_m": Key(NUM, None, "lowest altitude of the zone, m (default: from the ground)", -500, 30000),
        "ceiling_m": Key(NUM, None, "highest altitude of the zone, m (default: unlimited)", -500, 30000),
        "reference": Key((str,), "amsl", "floor_m / ceiling_m above mean sea level (amsl) or the ground (agl: "
                         "made AMSL conservatively over the zone's lowest / highest ground)", choices=("amsl", "agl")),
        "inclusion": Key((bool,), False, "true: a keep-in zone (the route must stay inside), as a QGroundControl "
                         "inclusion fence"),
    },
    "rally": {
        "lat": Key(NUM, None, "rally point latitude, degrees", -90, 90),
        "lon": Key(NUM, None, "rally point longitude, degrees", -180, 180),
        "alt_rel_m": Key(NUM, None, "altitude above home, m (the aircraft loiters there after an RTL)", 0, 10000),
    },
    "vehicle": {
        "airspeed_ms": Key(NUM, 18.0, "cruise airspeed, m/s (ArduPlane AIRSPEED_CRUISE, PX4 FW_AIRSPD_TRIM)",
                           3, 150),
        "max_bank_deg": Key(NUM, 45.0, "bank limit, deg (ROLL_LIMIT_DEG, FW_R_LIM)", 5, 80),
        "max_turn_deg": Key(NUM, 60.0, "largest heading change at a waypoint, deg (θ_max)", 1, 180),
        "max_climb_deg": Key(NUM, 12.0, "steepest climb, deg (φ_max)", 0.5, 60),
        "max_dive_deg": Key(NUM, 12.0, "steepest dive, deg (φ_min = -max_dive_deg)", 0.5, 60),
        "max_climb_rate_ms": Key(NUM, 5.0, "the airframe's climb-rate limit, m/s (ArduPlane TECS_CLMB_MAX, PX4 "
                                 "FW_T_CLMB_MAX; both default 5); legs climb at most at the angle 90 % of it "
                                 "gives at the true airspeed", 0.1, 100),
        "max_sink_rate_ms": Key(NUM, 5.0, "the airframe's sink-rate limit, m/s (TECS_SINK_MAX, FW_T_SINK_MAX)",
                                0.1, 100),
        "min_clearance_m": Key(NUM, 40.0, "minimum height above the terrain along every leg, m (D_safe)",
                               0, 5000),
        "takeoff_pitch_deg": Key(NUM, 15.0, "NAV_TAKEOFF minimum pitch, deg", 0, 45),
        "takeoff_climb_deg": Key(NUM, None, "the airframe's takeoff climb-out, deg: from the start of the takeoff "
                                 "run (its ground roll included) to the takeoff altitude, as `validate` measures "
                                 "it on a flight; the prediction ends the takeoff there (default: from the "
                                 "autopilot's parameters, TECS_CLMB_MAX / FW_T_CLMB_MAX at the takeoff airspeed)",
                                 1, 45),
        "acceptance_radius_m": Key(NUM, None, "waypoint acceptance radius, m (default: the turn radius, "
                                   "at least 10 m)", 0.5, 5000),
    },
    "space": {
        "z_min_m": Key(NUM, None, "lowest AMSL altitude of the flight space, m (default: lowest ground)",
                       -500, 20000),
        "z_max_m": Key(NUM, None, "highest AMSL altitude, m (default: highest ground + 500 m)", -500, 30000),
        "west": Key(NUM, None, "crop the DEM: western bound, degrees", -180, 180),
        "east": Key(NUM, None, "crop the DEM: eastern bound, degrees", -180, 180),
        "south": Key(NUM, None, "crop the DEM: southern bound, degrees", -90, 90),
        "north": Key(NUM, None, "crop the DEM: northern bound, degrees", -90, 90),
        "margin_m": Key(NUM, None, "keep waypoints this far inside the DEM edge, m (default: 2 DEM cells)",
                        0, 1e5),
    },
    "planner": {
        "algorithm": Key((str,), "dcastar-pso", "optimizer: dcastar-pso, pso, de, qpso, aiwpso, psopc, cso, "
                         "ccpso2, dmspso, slpso"),
        "waypoints": Key((int,), 20, "free waypoints between start and goal (Nw)", 1, 1000),
        "particles": Key((int,), 100, "swarm size (m)", 4, 100000),
        "iterations": Key((int,), 100, "iterations (t_max)", 1, 1000000),
        "divisions": Key((int,), 6, "dividing points per segment (Nd)", 1, 100),
        "seed": Key((int,), 1, "random seed (same seed, same route)", 0, 2**63 - 1),
        "stall_iterations": Key((int,), 20, "a run stops once its best route is feasible and its F has improved by "
                                "less than 0.1 % over this many iterations (0: every iteration is run)", 0, 1000000),
        "time_limit_s": Key(NUM, 60.0, "anytime planning: while no run has found a flyable route, run again "
                            "(next seed, a larger budget) within this many seconds of planning (a fresh install's "
                            "compiling of the kernels not counted); 0: one run", 0, 86400),
        "altitude_weight": Key(NUM, 0.25, "weight of J_altitude in the cost F that `plan` minimises (the paper's "
                               "F: 1): below 1 a route is shorter rather than lower above sea level — round "
                               "a ridge through a valley pays in length; the height above the ground hardly "
                               "changes (docs/benchmarks.md)", 0.01, 100),
        "restarts": Key((int,), 20, "anytime planning: at most this many runs after the first (0: one run)",
                        0, 10000),
        "params": Key((dict,), None, "algorithm parameters (table), e.g. { w = 0.73, c1 = 1.5 }"),
    },
    "mission": {
        "firmware": Key((str,), "ardupilot", "autopilot: ardupilot or px4", choices=("ardupilot", "px4")),
        "ending": Key((str,), None, "mission ending: rtl, loiter or land (default: rtl on ArduPilot, land "
                      "on PX4)", choices=("rtl", "loiter", "land")),
        "altitude_frame": Key((str,), "amsl", "altitude frame of the waypoints: amsl, relative, terrain",
                              choices=("amsl", "relative", "terrain")),
        "takeoff_heading_deg": Key(NUM, None, "launch heading, deg true (default: the bearing from home to the "
                                   "first waypoint; point the aircraft so)", 0, 360),
        "rtl_altitude_m": Key(NUM, None, "the vehicle's RTL altitude above home, m (ArduPlane RTL_ALTITUDE, PX4 "
                              "RTL_RETURN_ALT; default: the firmware's, 100 m / 60 m)", 0, 10000),
        "landing": Key((dict,), None, "a fixed-wing landing after the goal: { lat, lon, heading_deg (or "
                       "wind_from_deg), glide_slope_deg, approach_agl_m } — DO_LAND_START, a LOITER_TO_ALT "
                       "approach, NAV_LAND (sets ending = land)"),
    },
}
LANDING_SCHEMA = {
    "lat": Key(NUM, None, "touchdown latitude, degrees", -90, 90),
    "lon": Key(NUM, None, "touchdown longitude, degrees", -180, 180),
    "heading_deg": Key(NUM, None, "landing direction, deg true (the runway heading flown on final)", 0, 360),
    "wind_from_deg": Key(NUM, None, "or: the wind's direction (from), deg true; the landing is into it", 0, 360),
    "glide_slope_deg": Key(NUM, 4.5, "glide from the approach altitude to touchdown, deg (PX4 FW_LND_ANG "
                           "allows 5)", 1, 10),
    "approach_agl_m": Key(NUM, 60.0, "approach altitude above the touchdown, m: the LOITER_TO_ALT descends to "
                          "it", 10, 1000),
}
TOP_LEVEL = {"name": Key((str,), "", "scenario name"), "description": Key((str,), "", "free text")}
REQUIRED_TABLES = ("terrain", "start", "goal")  # [goal], or [[goals]] visited in order


@dataclass
class Vehicle:
    """Fixed-wing limits (SPEC.md §6); defaults are a typical 2 m-span ArduPlane."""

    airspeed_ms: float = 18.0
    max_bank_deg: float = 45.0
    max_turn_deg: float = 60.0
    max_climb_deg: float = 12.0
    max_dive_deg: float = 12.0
    min_clearance_m: float = 40.0
    takeoff_pitch_deg: float = 15.0
    acceptance_radius_m: float | None = None
    takeoff_climb_deg: float | None = None  # measured on a flight (`validate`); None: from the autopilot's params
    max_climb_rate_ms: float = 5.0
    max_sink_rate_ms: float = 5.0
    ceiling_amsl_m: float = 0.0  # the highest altitude it flies (the flight space's top): set by the scenario

    def __post_init__(self):
        if self.acceptance_radius_m is None:
            self.acceptance_radius_m = max(10.0, round(self.turn_radius_m, 1))

    @property
    def turn_radius_m(self) -> float:
        """R = V² / (g·tan β)."""
        return self.airspeed_ms ** 2 / (G * math.tan(math.radians(self.max_bank_deg)))

    @property
    def climb_rate_ms(self) -> float:
        return self.max_climb_rate_ms

    @property
    def sink_rate_ms(self) -> float:
        return self.max_sink_rate_ms

    @property
    def true_airspeed_ms(self) -> float:
        """The cruise airspeed (an equivalent airspeed) as true airspeed at the ceiling, where it is fastest
        (`tracking.eas2tas`)."""
        from mission_planner.tracking import eas2tas

        return self.airspeed_ms * eas2tas(self.ceiling_amsl_m)

    def _rate_angle_deg(self, rate_ms: float) -> float:
        from mission_planner.tracking import PLANNED_RATE_SHARE

        return math.degrees(math.asin(min(1.0, PLANNED_RATE_SHARE * rate_ms / self.true_airspeed_ms)))

    @property
    def climb_limit_deg(self) -> float:
        """The steepest climb a leg may ask for: max_climb_deg, or the angle PLANNED_RATE_SHARE of
        max_climb_rate_ms gives at the true airspeed at the ceiling, whichever is shallower (issue #14:
        TECS holds a climb rate, not an angle)."""
        return min(self.max_climb_deg, self._rate_angle_deg(self.max_climb_rate_ms))

    @property
    def dive_limit_deg(self) -> float:
        """The steepest descent, alike from max_dive_deg and max_sink_rate_ms."""
        return min(self.max_dive_deg, self._rate_angle_deg(self.max_sink_rate_ms))


@dataclass
class Space:
    """Flight space in the frame: x, y inside the DEM (minus a margin), z AMSL (SPEC.md (2))."""

    x_min: float
    x_max: float
    y_min: float
    y_max: float
    z_min_m: float
    z_max_m: float


@dataclass
class PlannerSettings:
    algorithm: str = "dcastar-pso"
    waypoints: int = 20
    particles: int = 100
    iterations: int = 100
    divisions: int = 6
    seed: int = 1
    time_limit_s: float = 60.0
    restarts: int = 20
    altitude_weight: float = 0.25  # J_altitude's weight in F (the paper's: 1); `bench` solves the paper's F
    stall_iterations: int = 20  # stop a run once feasible and no longer improving (0: run every iteration)
    params: dict[str, Any] = field(default_factory=dict)


@dataclass
class MissionSettings:
    firmware: str = "ardupilot"
    ending: str | None = None
    altitude_frame: str = "amsl"
    takeoff_heading_deg: float | None = None
    rtl_altitude_m: float | None = None
    landing: dict | None = None  # resolved [mission] landing: lat, lon, heading_deg, glide_slope_deg, approach_agl_m


@dataclass
class Scenario:
    """A scenario resolved into the planning frame (arrays are x, y, z AMSL in metres)."""

    path: str
    name: str
    terrain: Any  # mission_planner.terrain.Terrain
    start: np.ndarray
    goal: np.ndarray
    threats: np.ndarray  # (K, 4): x, y, z, r
    threat_names: list[str]
    vehicle: Vehicle
    space: Space
    planner: PlannerSettings
    mission: MissionSettings
    vertical_error_m: float = 10.0
    zones: list = field(default_factory=list)  # mission_planner.airspace.Zone: no-fly / keep-in
    rally: list = field(default_factory=list)  # (lat, lon, alt above home) from [[rally]]
    via: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # [[goals]] before the last, in order
    goal_names: list = field(default_factory=list)  # names of via goals, then of the goal
    goal_loiter_turns: list = field(default_factory=list)  # loiter_turns of via goals, then of the goal

    @property
    def frame(self):
        return self.terrain.frame

    def to_geodetic(self, points) -> np.ndarray:
        """Frame points (N, 3) → (N, 3) lat, lon, alt AMSL."""
        p = np.atleast_2d(np.asarray(points, dtype=float))
        lat, lon = self.frame.to_geodetic(p[:, 0], p[:, 1])
        return np.column_stack([lat, lon, p[:, 2]])

    def to_local(self, lla) -> np.ndarray:
        """(N, 3) lat, lon, alt AMSL → frame points (N, 3)."""
        q = np.atleast_2d(np.asarray(lla, dtype=float))
        x, y = self.frame.to_local(q[:, 0], q[:, 1])
        return np.column_stack([x, y, q[:, 2]])

    @property
    def start_lla(self) -> np.ndarray:
        return self.to_geodetic(self.start)[0]

    @property
    def goal_lla(self) -> np.ndarray:
        return self.to_geodetic(self.goal)[0]

    @property
    def threats_lla(self) -> np.ndarray:
        """(K, 4): lat, lon, alt AMSL, radius."""
        if len(self.threats) == 0:
            return np.zeros((0, 4))
        return np.column_stack([self.to_geodetic(self.threats[:, :3]), self.threats[:, 3]])

    def with_planner(self, **overrides) -> Scenario:
        """A copy whose [planner] settings have the given (non-None) overrides."""
        import dataclasses

        changes = {k: v for k, v in overrides.items() if v is not None}
        return dataclasses.replace(self, planner=dataclasses.replace(self.planner, **changes))


# --------------------------------------------------------------------------------------------------
def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file; raise `ScenarioError` naming file, key and value."""
    path = Path(path)
    return scenario_from_dict(_read_toml(path), path)


def _read_toml(path: Path) -> dict:
    """A scenario file's TOML table; ScenarioError naming the file when it cannot be read: missing, a
    folder, not a regular file (a FIFO is never waited on, /dev/zero never read), larger than
    MAX_SCENARIO_BYTES, not UTF-8 (a byte-order mark is dropped), not TOML, or nested too deeply."""
    import errno
    import os
    import stat

    from mission_planner.export.atomic import MAX_SCENARIO_BYTES, read_input_bytes

    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such scenario file") from None
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise ScenarioError(f"{path}: cannot read: a symlink loop") from None
        raise ScenarioError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if stat.S_ISDIR(st.st_mode):
        raise ScenarioError(f"{path}: is a directory, not a scenario file")
    # "-" is a file named "-" here, not standard input: the DEM path is relative to the scenario's folder
    raw = read_input_bytes(path if os.fspath(path) != "-" else "./-", MAX_SCENARIO_BYTES,
                           "scenario file", ScenarioError)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path}: not UTF-8 text (byte {exc.start}); a scenario is a TOML file") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    except RecursionError:
        raise ScenarioError(f"{path}: not valid TOML: arrays or tables nested too deeply") from None
    return data


def area_points(path: str | Path) -> list[tuple[float, float, float]]:
    """(lat, lon, radius_m) of a scenario's start, goal (radius 0) and threats, read without opening
    its DEM — the area `dem fetch --scenario` fetches."""
    path = Path(path)
    data = _read_toml(path)
    out = []
    goals = data.get("goals") if isinstance(data.get("goals"), list) else None
    named = [("start", data.get("start"), SCHEMA["start"])]
    named += ([(f"goals #{k + 1}", g, SCHEMA["goals"]) for k, g in enumerate(goals)] if goals
              else [("goal", data.get("goal"), SCHEMA["goal"])])
    for name, table, schema in named:
        if table is None:
            raise ScenarioError(f"{path}: missing table [{name}]")
        t = _check_table(path, name, table, schema)
        for k in ("lat", "lon"):
            if k not in t:
                raise ScenarioError(f"{path}: [{name}] missing key {k!r}")
        out.append((float(t["lat"]), float(t["lon"]), 0.0))
    for _, t in _array_of_tables(path, data, "threats", ("lat", "lon", "radius_m")):
        out.append((float(t["lat"]), float(t["lon"]), float(t["radius_m"])))
    return out


def scenario_from_dict(data: dict, path: str | Path = "<scenario>") -> Scenario:
    """Validate a parsed scenario table and resolve it into the planning frame."""
    path = Path(path)
    where = str(path)
    try:
        return _resolve(data, path)
    except ScenarioError:
        raise
    except MissionPlannerError as exc:  # e.g. a DemError while opening the terrain
        raise ScenarioError(f"{where}: {exc}") from None


def _fail(path, table, key, value, problem) -> ScenarioError:
    name = f"[{table}] {key}" if table else key
    shown = repr(value)
    if len(shown) > 60:
        shown = shown[:57] + "..."
    return ScenarioError(f"{path}: {name} = {shown}: {problem}")


def _suggest(word: str, options) -> str:
    close = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _check_table(path, table: str, values: Any, schema: dict[str, Key], label: str | None = None) -> dict:
    """Unknown keys, types, ranges and choices of one table; returns the values with defaults."""
    label = label or table
    if not isinstance(values, dict):
        raise _fail(path, "", label, values, "must be a table")
    out = {}
    for key, value in values.items():
        if key not in schema:
            raise ScenarioError(f"{path}: [{label}] unknown key {key!r}{_suggest(key, schema)}; "
                                f"allowed: {', '.join(schema)}")
        spec = schema[key]
        ok = isinstance(value, spec.types) and not (isinstance(value, bool) and bool not in spec.types)
        if not ok:
            want = " or ".join({int: "integer", float: "number", str: "string", list: "list", bool: "boolean",
                                dict: "table"}[t] for t in spec.types)
            if spec.types == NUM:
                want = "number"
            raise _fail(path, label, key, value, f"must be a {want}")
        if isinstance(value, float) and not math.isfinite(value):
            raise _fail(path, label, key, value, "must be a finite number")
        if spec.lo is not None and isinstance(value, NUM) and not (spec.lo <= value <= spec.hi):
            raise _fail(path, label, key, value, f"out of range [{spec.lo:g}, {spec.hi:g}]")
        if spec.choices is not None and value not in spec.choices:
            raise _fail(path, label, key, value, f"must be one of {', '.join(spec.choices)}"
                        + _suggest(str(value), spec.choices))
        out[key] = value
    return out


def _resolve(data: dict, path: Path) -> Scenario:
    """The scenario's tables checked and resolved into the planning frame, step by step: the tables
    and their keys, the DEM and its frame, the flight space, the points, the threats, the zones and
    rally points, the settings."""
    top = _check_tables(data, path)
    terrain_t, sources, auto = _terrain_sources(data, path)
    points = _point_tables(data, path)
    threats = [t for _, t in _array_of_tables(path, data, "threats", ("lat", "lon", "alt_amsl_m", "radius_m"))]
    vehicle_t = _check_table(path, "vehicle", data.get("vehicle", {}), SCHEMA["vehicle"])
    space_t = _check_table(path, "space", data.get("space", {}), SCHEMA["space"])
    planner_t = _check_table(path, "planner", data.get("planner", {}), SCHEMA["planner"])
    mission_t = _check_table(path, "mission", data.get("mission", {}), SCHEMA["mission"])
    if mission_t.get("firmware") == "px4" and mission_t.get("altitude_frame") == "terrain":
        raise _fail(path, "mission", "altitude_frame", "terrain", "PX4 accepts no terrain frame; use amsl "
                    "or relative")

    dem, frame, terrain, space_xy, margin = _terrain_and_frame(path, terrain_t, sources, auto, points, threats,
                                                               space_t)

    def inside_xy(x, y):
        return space_xy[0] <= x <= space_xy[1] and space_xy[2] <= y <= space_xy[3]

    resolved = _resolve_points(path, points, frame, terrain, dem, inside_xy, margin)
    space = _space(path, space_t, terrain, space_xy, points, resolved)
    tarr = _resolve_threats(path, threats, points, resolved, frame, terrain, dem)
    zones = _zones(path, data, frame, terrain, resolved, space)
    rally = []
    for label, t in _array_of_tables(path, data, "rally", ("lat", "lon", "alt_rel_m")):
        x, y = frame.to_local(t["lat"], t["lon"])
        if not bool(terrain.contains(float(x), float(y))[0]):
            raise _fail(path, label, "lat/lon", [t["lat"], t["lon"]], f"outside the DEM {dem.source}")
        rally.append((float(t["lat"]), float(t["lon"]), float(t["alt_rel_m"])))

    vehicle = Vehicle(**{k: float(v) for k, v in vehicle_t.items()}, ceiling_amsl_m=space.z_max_m)
    params = planner_t.pop("params", None) or {}
    planner = PlannerSettings(**planner_t, params=dict(params))
    via = [n for n in points if n.startswith("goals #")]
    if "landing" in mission_t:
        mission_t["landing"] = _landing(path, mission_t, frame, terrain, inside_xy)
    mission = MissionSettings(**{k: (float(v) if k in ("takeoff_heading_deg", "rtl_altitude_m") else v)
                                 for k, v in mission_t.items()})
    return Scenario(str(path), top.get("name") or path.stem, terrain, resolved["start"], resolved["goal"],
                    tarr, [t.get("name", "") for t in threats], vehicle, space, planner, mission,
                    float(terrain_t.get("vertical_error_m", 10.0)), zones, rally,
                    np.array([resolved[n] for n in via]).reshape(-1, 3),
                    [points[n].get("name", "") for n in [*via, "goal"]],
                    [int(points[n].get("loiter_turns", 0)) for n in [*via, "goal"]])


def _check_tables(data: dict, path: Path) -> dict:
    """Only known tables, the required ones present, [goal] or [[goals]]; the checked top-level keys."""
    for key in data:
        if key not in SCHEMA and key not in TOP_LEVEL:
            raise ScenarioError(f"{path}: unknown table {key!r}{_suggest(key, [*SCHEMA, *TOP_LEVEL])}; "
                                f"allowed: {', '.join([*SCHEMA, *TOP_LEVEL])}")
    top = _check_table(path, "", {k: v for k, v in data.items() if k in TOP_LEVEL}, TOP_LEVEL, "top level")
    if "goal" in data and "goals" in data:
        raise ScenarioError(f"{path}: give [goal] or [[goals]] (several, visited in order), not both")
    for table in REQUIRED_TABLES:
        if table not in data and not (table == "goal" and "goals" in data):
            raise ScenarioError(f"{path}: missing table [{table}] (required: "
                                f"{', '.join('[' + t + ']' for t in REQUIRED_TABLES)}; or [[goals]])")
    return top


def _terrain_sources(data: dict, path: Path) -> tuple[dict, list[str], list[str]]:
    """[terrain] checked: (the table, the DEM sources relative to the scenario, the "source:auto" one)."""
    from mission_planner.terrain.fetch import AUTO_RE

    terrain_t = _check_table(path, "terrain", data["terrain"], SCHEMA["terrain"])
    if "dem" not in terrain_t:
        raise ScenarioError(f"{path}: [terrain] missing key 'dem' (a DEM path or \"builtin:jacksboro\")")
    dem_value = terrain_t["dem"]
    dem_list = dem_value if isinstance(dem_value, list) else [dem_value]
    if not dem_list or not all(isinstance(d, str) and d for d in dem_list):
        raise _fail(path, "terrain", "dem", dem_value, "must be a non-empty string or list of strings")
    auto = [d for d in dem_list if AUTO_RE.match(d)]
    if auto and len(dem_list) > 1:
        raise _fail(path, "terrain", "dem", dem_value, f"{auto[0]!r} stands alone: it already covers the scenario")
    sources = [d if d.startswith("builtin:") or auto else str(path.parent / d) for d in dem_list]
    return terrain_t, sources, auto


def _point_tables(data: dict, path: Path) -> dict[str, dict]:
    """[start], [goal] or [[goals]] checked: {"start", "goals #k"..., "goal": table}, each with lat, lon
    and exactly one of alt_agl_m / alt_amsl_m."""
    tables = [("start", data["start"], SCHEMA["start"])]
    if "goals" in data:
        goals = data["goals"]
        if not isinstance(goals, list) or not goals:
            raise _fail(path, "", "goals", goals, "must be a non-empty array of tables ([[goals]])")
        for k, g in enumerate(goals[:-1]):
            tables.append((f"goals #{k + 1}", g, SCHEMA["goals"]))
        tables.append(("goal", goals[-1], SCHEMA["goals"]))
    else:
        tables.append(("goal", data["goal"], SCHEMA["goal"]))
    points = {}
    for name, raw_t, schema in tables:
        label = f"goals #{len(data['goals'])}" if name == "goal" and "goals" in data else name
        t = _check_table(path, label, raw_t, schema)
        for k in ("lat", "lon"):
            if k not in t:
                raise ScenarioError(f"{path}: [{label}] missing key {k!r}")
        alts = [k for k in ("alt_agl_m", "alt_amsl_m") if k in t]
        if len(alts) != 1:
            raise ScenarioError(f"{path}: [{label}] needs exactly one of alt_agl_m / alt_amsl_m"
                                + (f" (got both: {t['alt_agl_m']}, {t['alt_amsl_m']})" if len(alts) == 2 else ""))
        points[name] = t
    return points


def _terrain_and_frame(path: Path, terrain_t: dict, sources, auto, points, threats, space_t):
    """The DEM (fetched for "source:auto"), cropped to [space] west/east/south/north when given, the
    local frame at its centre, the Terrain, and the horizontal flight space inside the margin."""
    from mission_planner.terrain import LocalFrame, Terrain, open_dem

    fill = terrain_t.get("fill", "none")
    crop = {k: space_t[k] for k in ("west", "east", "south", "north") if k in space_t}
    if auto:
        dem = _open_auto(path, auto[0], terrain_t, points, threats, crop, None if fill == "none" else fill)
    else:
        dem = open_dem(sources if len(sources) > 1 else sources[0], fill=None if fill == "none" else fill)
    _set_datum(path, dem, terrain_t)
    west, south, east, north = dem.lonlat_bounds()
    if crop:
        if len(crop) != 4:
            missing = [k for k in ("west", "east", "south", "north") if k not in crop]
            raise ScenarioError(f"{path}: [space] cropping needs west, east, south and north; missing "
                                f"{', '.join(missing)}")
        if not (crop["west"] < crop["east"] and crop["south"] < crop["north"]):
            raise _fail(path, "space", "west/east/south/north", list(crop.values()),
                        "west must be < east and south < north")
        if crop["west"] < west or crop["east"] > east or crop["south"] < south or crop["north"] > north:
            raise _fail(path, "space", "west/east/south/north", list(crop.values()),
                        f"outside the DEM ({west:.5f}..{east:.5f} E, {south:.5f}..{north:.5f} N)")
        west, east, south, north = crop["west"], crop["east"], crop["south"], crop["north"]
    frame = LocalFrame((south + north) / 2, (west + east) / 2)
    terrain = Terrain.from_dem(dem, frame)
    bx0, bx1, by0, by1 = terrain.bounds
    if crop:
        cx, cy = frame.to_local(np.array([crop["south"], crop["south"], crop["north"], crop["north"]]),
                                np.array([crop["west"], crop["east"], crop["west"], crop["east"]]))
        bx0, bx1 = max(bx0, max(cx[0], cx[2])), min(bx1, min(cx[1], cx[3]))
        by0, by1 = max(by0, max(cy[0], cy[1])), min(by1, min(cy[2], cy[3]))
    margin = space_t.get("margin_m", 2 * terrain.resolution_m)
    space_xy = (bx0 + margin, bx1 - margin, by0 + margin, by1 - margin)
    if space_xy[0] >= space_xy[1] or space_xy[2] >= space_xy[3]:
        raise _fail(path, "space", "margin_m", margin, "leaves no flight space inside the DEM")
    return dem, frame, terrain, space_xy, margin


def _resolve_points(path: Path, points, frame, terrain, dem, inside_xy, margin) -> dict[str, np.ndarray]:
    """Each point in the frame (x, y, z AMSL): inside the flight space, over valid ground, above it."""
    resolved = {}
    for name, t in points.items():
        x, y = (float(v) for v in frame.to_local(t["lat"], t["lon"]))
        if not inside_xy(x, y):
            raise _fail(path, name, "lat/lon", [t["lat"], t["lon"]], "outside the flight space (the DEM "
                        f"{dem.source} minus a {margin:.0f} m margin)")
        ground = float(terrain.elevation(x, y, strict=False))
        if not math.isfinite(ground):
            raise _fail(path, name, "lat/lon", [t["lat"], t["lon"]], "the DEM has no data there (a void); "
                        "set [terrain] fill = \"nearest\" to plan over voids")
        if "alt_agl_m" in t:
            z = ground + t["alt_agl_m"]
        else:
            z = float(t["alt_amsl_m"])
            if z <= ground:
                raise _fail(path, name, "alt_amsl_m", t["alt_amsl_m"], f"inside the terrain (ground is "
                            f"{ground:.1f} m AMSL there)")
        resolved[name] = np.array([x, y, z])
    return resolved


def _space(path: Path, space_t: dict, terrain, space_xy, points, resolved) -> Space:
    """The flight space: the horizontal box and [z_min_m, z_max_m] (default: the ground's range inside
    the box, up to 500 m above its highest point), every point inside it."""
    zmin_ground, zmax_ground = _ground_range(terrain, space_xy)
    z_min = float(space_t.get("z_min_m", zmin_ground))
    z_max = float(space_t.get("z_max_m", zmax_ground + 500.0))
    if z_min >= z_max:
        raise _fail(path, "space", "z_max_m", z_max, f"must be above z_min_m ({z_min:g})")
    for name in points:
        z = resolved[name][2]
        if not (z_min <= z <= z_max):
            key = "alt_agl_m" if "alt_agl_m" in points[name] else "alt_amsl_m"
            raise _fail(path, name, key, points[name][key], f"puts the point at {z:.1f} m AMSL, outside the "
                        f"flight space [{z_min:.1f}, {z_max:.1f}] m ([space] z_min_m / z_max_m)")
    return Space(*space_xy, z_min, z_max)


def _resolve_threats(path: Path, threats, points, resolved, frame, terrain, dem) -> np.ndarray:
    """The threat spheres (x, y, z AMSL, r) in the frame: over the DEM, none holding a point."""
    tarr = np.zeros((len(threats), 4))
    for i, t in enumerate(threats):
        x, y = (float(v) for v in frame.to_local(t["lat"], t["lon"]))
        if not bool(terrain.contains(x, y)[0]):
            raise _fail(path, f"threats #{i + 1}", "lat/lon", [t["lat"], t["lon"]], f"outside the DEM "
                        f"{dem.source}")
        tarr[i] = (x, y, t["alt_amsl_m"], t["radius_m"])
        for name in points:
            if np.linalg.norm(resolved[name] - tarr[i, :3]) <= tarr[i, 3]:
                raise ScenarioError(f"{path}: [{name}] lies inside threat #{i + 1} "
                                    f"{t.get('name') or ''}(radius {t['radius_m']:g} m)".replace("  ", " "))
    return tarr


def _landing(path, mission_t: dict, frame, terrain, inside_xy) -> dict:
    """[mission] landing, checked: the touchdown inside the flight space over valid ground, one of
    heading_deg / wind_from_deg (landing into the wind), and the ending land."""
    t = _check_table(path, "mission.landing", mission_t["landing"], LANDING_SCHEMA)
    for k in ("lat", "lon"):
        if k not in t:
            raise ScenarioError(f"{path}: [mission.landing] missing key {k!r}")
    given = [k for k in ("heading_deg", "wind_from_deg") if k in t]
    if len(given) != 1:
        raise ScenarioError(f"{path}: [mission.landing] needs exactly one of heading_deg (the runway heading) and "
                            "wind_from_deg (landing into the wind)")
    if mission_t.get("ending") not in (None, "land"):
        raise _fail(path, "mission", "ending", mission_t["ending"], "a [mission] landing ends the mission with it: "
                    "use ending = \"land\" or leave ending out")
    x, y = (float(v) for v in frame.to_local(t["lat"], t["lon"]))
    if not inside_xy(x, y):
        raise _fail(path, "mission.landing", "lat/lon", [t["lat"], t["lon"]], "outside the flight space")
    if not math.isfinite(float(terrain.elevation(x, y, strict=False))):
        raise _fail(path, "mission.landing", "lat/lon", [t["lat"], t["lon"]], "the DEM has no data there")
    return {"lat": float(t["lat"]), "lon": float(t["lon"]),
            "heading_deg": float(t["heading_deg"] if "heading_deg" in t else t["wind_from_deg"]) % 360.0,
            "glide_slope_deg": float(t.get("glide_slope_deg", 4.5)),
            "approach_agl_m": float(t.get("approach_agl_m", 60.0))}


def _array_of_tables(path, data: dict, name: str, required: tuple[str, ...] = ()) -> list[tuple[str, dict]]:
    """A `[[name]]` array checked table by table: (label "name #k", table with defaults) each, every
    key of `required` present."""
    raw = data.get(name, [])
    if not isinstance(raw, list):
        raise _fail(path, "", name, raw, f"must be an array of tables ([[{name}]])")
    out = []
    for i, item in enumerate(raw):
        label = f"{name} #{i + 1}"
        t = _check_table(path, name, item, SCHEMA[name], label)
        for k in required:
            if k not in t:
                raise ScenarioError(f"{path}: [{label}] missing key {k!r}")
        out.append((label, t))
    return out


def _zones(path, data: dict, frame, terrain, resolved: dict, space) -> list:
    """[[no_fly]] tables as airspace zones; the start and the goal may lie in none (nor outside a keep-in)."""
    from mission_planner.airspace import endpoint_conflict, zone_from_lla

    zones = []
    for label, t in _array_of_tables(path, data, "no_fly"):
        circle = [k for k in ("lat", "lon", "radius_m") if k in t]
        if ("polygon" in t) == bool(circle) or (circle and len(circle) != 3):
            raise ScenarioError(f"{path}: [{label}] needs either polygon = [[lat, lon], ...] or lat, lon and "
                                "radius_m (a circle)")
        kwargs = {"floor_m": t.get("floor_m"), "ceiling_m": t.get("ceiling_m"),
                  "reference": t.get("reference", "amsl"), "inclusion": bool(t.get("inclusion", False)),
                  "source": f"{path}: [{label}]"}
        try:
            if "polygon" in t:
                ring = t["polygon"]
                if not all(isinstance(p, list) and len(p) == 2 and all(isinstance(v, NUM) and not isinstance(v, bool)
                                                                        for v in p) for p in ring):
                    raise _fail(path, label, "polygon", ring, "must be a list of [lat, lon] number pairs")
                zone = zone_from_lla(t.get("name", ""), frame, terrain, ring_lla=ring, **kwargs)
            else:
                zone = zone_from_lla(t.get("name", ""), frame, terrain, centre_lla=(t["lat"], t["lon"]),
                                     radius_m=t["radius_m"], **kwargs)
        except ScenarioError as exc:
            raise ScenarioError(str(exc).replace(f"{path}: [{label}]: ", f"{path}: [{label}] ")) from None
        for name in resolved:
            why = endpoint_conflict(zone, f"[{name}]", resolved[name])
            if why:
                raise ScenarioError(f"{path}: {why} ([{label}])")
        zones.append(zone)
    return zones


def _open_auto(path, spec: str, terrain_t: dict, points: dict, threats: list, crop: dict, fill):
    """`copernicus:auto` & co: the tiles covering start, goal and threats (+ margin_km), or the [space]
    crop, from the tile cache (fetched on first use; MISSION_PLANNER_OFFLINE=1 refuses to)."""
    from mission_planner.terrain import open_dem
    from mission_planner.terrain.fetch import bbox_around, fetch_area, scenario_bbox

    source = spec.split(":")[0]
    if len(crop) == 4:
        s, w, n, e = crop["south"], crop["west"], crop["north"], crop["east"]
        # a little more than the crop, so that it lies inside the DEM read
        s, w, _, _ = bbox_around(s, w, 0.5)
        _, _, n, e = bbox_around(n, e, 0.5)
    else:
        where = [(t["lat"], t["lon"], 0.0) for t in points.values()]
        where += [(t["lat"], t["lon"], t["radius_m"]) for t in threats]
        s, w, n, e = scenario_bbox(where, float(terrain_t.get("margin_km", 5.0)))
    report = fetch_area(source, (s, w, n, e))
    dem = open_dem(report.paths, fill=fill, bounds=(w, s, e, n))
    dem.source = f"{spec} ({len(report.paths)} tile(s) in {report.cache})"
    dem.notes.extend(report.notes)
    for tile, state, _ in report.states:
        if state == "fetched":
            dem.notes.append(f"fetched {source} tile {tile} into {report.cache}")
    return dem


def _set_datum(path, dem, terrain_t: dict) -> None:
    """[terrain] dem_datum declares the DEM's datum; vertical_datum converts the heights to another."""
    from mission_planner.terrain.datum import convert

    declared = terrain_t.get("dem_datum")
    if declared is not None:
        if dem.vertical_datum is not None and dem.vertical_datum != declared:
            dem.notes.append(f"[terrain] dem_datum = {declared!r} overrides the {dem.vertical_datum} the DEM's "
                             "source implies")
        dem.vertical_datum = declared
    target = terrain_t.get("vertical_datum")
    if target is not None and target != dem.vertical_datum:
        try:
            convert(dem, target)
        except MissionPlannerError as exc:
            raise _fail(path, "terrain", "vertical_datum", target, str(exc)) from None


def _ground_range(terrain, space_xy) -> tuple[float, float]:
    x0, x1, y0, y1 = space_xy
    step = max(terrain.resolution_m, max(x1 - x0, y1 - y0) / 400)
    _, _, z = terrain.grid(step, bounds=space_xy)
    if not np.isfinite(z).any():
        raise ScenarioError(f"{terrain.source}: no valid elevation inside the flight space")
    return float(np.nanmin(z)), float(np.nanmax(z))


def schema_text() -> str:
    """Every scenario key with its default and meaning (for `--help` and the docs)."""
    lines = []
    for table, keys in SCHEMA.items():
        head = f"[[{table}]]" if table in ("threats", "no_fly", "rally", "goals") else f"[{table}]"
        lines.append(head)
        for key, spec in keys.items():
            default = "required" if spec.default is None and table in REQUIRED_TABLES else (
                "derived" if spec.default is None else repr(spec.default))
            rng = f" [{spec.lo:g}..{spec.hi:g}]" if spec.lo is not None else ""
            lines.append(f"  {key:<22} {default:<14} {spec.doc}{rng}")
    return "\n".join(lines)
