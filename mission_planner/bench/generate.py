"""Fresh scenarios from a seed, each with a constructed flyable route (a witness), for the planner benchmark.

A scenario is drawn on a real DEM (the shared DEMs where present, else the built-in Jacksboro one):

1. start and goal 20–60 km apart (less on a DEM too small for that: at most 85 % of its diagonal), 8 %
   inside the DEM's flight space;
2. the **witness**: start → two turning points offset to one side of the direct line by 8–20 % of its
   length → goal, densified every ~300 m; its altitude is the upper envelope of ground +
   `min_clearance_m` + a buffer under a slope of 80 % of the climb / dive limits (every point is at least
   that high and no leg climbs or dives more steeply), so it is within the turn, climb and clearance limits
   by construction;
3. a **ceiling** (`[space] z_max_m`) just above the witness's highest point, so that going over the maze is
   ruled out;
4. 8–14 large **ground-based threat spheres** (centre on the ground): the first three on the direct line
   (it is always blocked), the rest anywhere in a band around it, each radius capped so that the sphere
   keeps clear of the witness, start and goal by a margin;
5. the witness is then judged by the project's checker (`checks.check_route`: clearance on the flown path,
   turns, climb, threats); a witness that fails is rebuilt with a larger buffer, and a scenario whose
   witness still fails is drawn again from the next sub-seed (`Generated.attempts` says how many).

The same seed gives the same scenario; `to_toml` writes it as a scenario file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

SHARED_DEMS = Path(__file__).resolve().parents[3] / "shared" / "dems"
# DEMs large enough for 20 km routes (the others in ../shared/dems are a few km across)
DEM_NAMES = ("N44W072.hgt", "bigtujunga_srtm30m_utm11_topotoolbox.tif", "fortworth_3arcsec_pysheds.tif",
             "longyearbyen1990_utm33_20m_xdem.tif")
VEHICLE = {"airspeed_ms": 18, "max_bank_deg": 45, "max_turn_deg": 60, "max_climb_deg": 12, "max_dive_deg": 12,
           "min_clearance_m": 40}
DIST_KM = (20.0, 60.0)
THREATS = (8, 14)
WITNESS_STEP_M = 300.0
SLOPE_SHARE = 0.8  # of the climb / dive limit the witness uses
CEILING_ABOVE_WITNESS_M = 60.0
THREAT_MARGIN_M = 400.0  # between a threat and the witness, start or goal (horizontally)


@dataclass
class Generated:
    """One generated scenario: its table (a scenario file's content), the resolved Scenario and the witness."""

    seed: int
    table: dict
    scenario: object  # mission_planner.scenario.Scenario
    witness: np.ndarray  # (n, 3) frame x, y, z AMSL: a route the checker passes
    attempts: int = 1
    notes: list[str] = field(default_factory=list)

    @property
    def straight_m(self) -> float:
        return float(np.linalg.norm(self.scenario.goal[:2] - self.scenario.start[:2]))

    @property
    def witness_lla(self) -> np.ndarray:
        return self.scenario.to_geodetic(self.witness)


def available_dems(shared: Path = SHARED_DEMS) -> list[str]:
    """The DEMs the generator draws from: the large shared ones present here, else the built-in one."""
    found = [str(shared / name) for name in DEM_NAMES if (shared / name).exists()]
    return found or ["builtin:jacksboro"]


def generate(seed: int, dems: list[str] | None = None, max_attempts: int = 8) -> Generated:
    """A fresh scenario with a witness route, drawn from `seed` (same seed → same scenario)."""
    dems = dems or available_dems()
    last: Exception | None = None
    for attempt in range(max_attempts):
        rng = np.random.default_rng([seed, attempt])
        dem = dems[int(rng.integers(len(dems)))]
        try:
            made = _draw(seed, dem, rng)
        except _Redraw as exc:
            last = exc
            continue
        if made is not None:
            made.attempts = attempt + 1
            return made
    raise RuntimeError(f"seed {seed}: no scenario with a flyable witness in {max_attempts} attempts ({last})")


class _Redraw(Exception):
    pass


def _draw(seed: int, dem: str, rng: np.random.Generator) -> Generated | None:
    from mission_planner.checks import check_route
    from mission_planner.scenario import scenario_from_dict

    probe = _probe(dem)
    terrain, sp = probe.terrain, probe.space
    x0, x1, y0, y1 = sp.x_min, sp.x_max, sp.y_min, sp.y_max
    w, h = x1 - x0, y1 - y0
    diag = math.hypot(w, h)
    lo, hi = DIST_KM[0] * 1e3, min(DIST_KM[1] * 1e3, 0.85 * diag)
    lo = min(lo, 0.6 * hi)
    for _ in range(200):
        d = float(rng.uniform(lo, hi))
        s = np.array([rng.uniform(x0 + 0.08 * w, x1 - 0.08 * w), rng.uniform(y0 + 0.08 * h, y1 - 0.08 * h)])
        ang = float(rng.uniform(0, 2 * math.pi))
        g = s + d * np.array([math.cos(ang), math.sin(ang)])
        if x0 + 0.08 * w < g[0] < x1 - 0.08 * w and y0 + 0.08 * h < g[1] < y1 - 0.08 * h:
            break
    else:
        raise _Redraw(f"{dem}: no start and goal {lo / 1e3:.0f}-{hi / 1e3:.0f} km apart inside it")
    unit = (g - s) / d
    normal = np.array([-unit[1], unit[0]]) * (1 if rng.random() < 0.5 else -1)
    offset = float(rng.uniform(0.08, 0.20)) * d
    corners = [s, s + d / 3 * unit + offset * normal, s + 2 * d / 3 * unit + offset * normal, g]
    xy = _densify(corners, WITNESS_STEP_M)
    if not (terrain.contains(xy[:, 0], xy[:, 1]).all()):
        raise _Redraw("the witness leaves the DEM")
    ground = _max_ground_along(terrain, xy)
    if not np.isfinite(ground).all():
        raise _Redraw("the witness crosses a DEM void")
    along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    slope = math.tan(math.radians(SLOPE_SHARE * min(VEHICLE["max_climb_deg"], VEHICLE["max_dive_deg"])))
    threats = _threats(rng, terrain, s, g, d, unit, normal, offset, xy)
    if threats is None:
        raise _Redraw("too few threats fit beside the witness")
    for buffer_m in (share * VEHICLE["min_clearance_m"] for share in (0.5, 1.5, 3.0)):
        z = _envelope(along, ground + VEHICLE["min_clearance_m"] + buffer_m, slope)
        table = _table(seed, dem, terrain, s, g, z, threats)
        scenario = scenario_from_dict(table, f"<generated seed {seed}>")
        if not _blocked(scenario):
            raise _Redraw("threats could not block the direct line")
        witness = np.column_stack([xy, z])
        witness[0, 2], witness[-1, 2] = scenario.start[2], scenario.goal[2]
        if check_route(scenario, witness).feasible:
            return Generated(seed, table, scenario, witness,
                             notes=[f"witness buffer {buffer_m:.0f} m, {len(witness)} points"])
    return None


def _blocked(scenario) -> bool:
    """The direct line, start to goal at their altitudes, passes through a threat (the checker's judge)."""
    from mission_planner.checks import check_route

    line = np.array([scenario.start, scenario.goal])
    return any(v.kind == "threat" for v in check_route(scenario, line).violations)


_PROBES: dict[str, object] = {}


def _probe(dem: str):
    """The DEM opened as a scenario would open it, as a scenario with start = goal at its centre (cached:
    the benchmark draws many scenarios per DEM): its terrain and flight space."""
    if dem not in _PROBES:
        from mission_planner.scenario import scenario_from_dict
        from mission_planner.terrain import open_dem

        west, south, east, north = open_dem(dem).lonlat_bounds()
        point = {"lat": (south + north) / 2, "lon": (west + east) / 2, "alt_agl_m": 80}
        _PROBES[dem] = scenario_from_dict({"name": "probe", "terrain": {"dem": dem}, "vehicle": dict(VEHICLE),
                                           "start": point, "goal": point}, "<generator probe>")
    return _PROBES[dem]


def _densify(corners: list[np.ndarray], step_m: float) -> np.ndarray:
    pts = [corners[0]]
    for a, b in zip(corners[:-1], corners[1:], strict=True):
        n = max(1, int(math.ceil(np.linalg.norm(b - a) / step_m)))
        pts += [a + (b - a) * (k / n) for k in range(1, n + 1)]
    return np.array(pts)


def _max_ground_along(terrain, xy: np.ndarray, half_m: float = 150.0) -> np.ndarray:
    """At each witness point, the highest ground within `half_m` (a 5 × 5 grid): what the flown path, which
    cuts corners and wanders a little, may pass over near that point (NaN where all 25 are nodata)."""
    d = np.linspace(-half_m, half_m, 5)
    dx, dy = np.meshgrid(d, d)
    xs = xy[:, 0, None] + dx.ravel()[None, :]
    ys = xy[:, 1, None] + dy.ravel()[None, :]
    return np.fmax.reduce(terrain.elevation(xs, ys, strict=False), axis=1)


def _envelope(along: np.ndarray, need: np.ndarray, slope: float) -> np.ndarray:
    """The lowest profile at or above `need` whose slope nowhere exceeds `slope` (two passes)."""
    z = need.copy()
    for k in range(1, len(z)):
        z[k] = max(z[k], z[k - 1] - slope * (along[k] - along[k - 1]))
    for k in range(len(z) - 2, -1, -1):
        z[k] = max(z[k], z[k + 1] - slope * (along[k + 1] - along[k]))
    return z


def _table(seed, dem, terrain, s, g, z, threats) -> dict:
    """The scenario table: start and goal at the witness's end altitudes, the ceiling above it, the threats."""
    frame = terrain.frame
    (slat, glat), (slon, glon) = frame.to_geodetic(np.array([s[0], g[0]]), np.array([s[1], g[1]]))
    gs, gg = float(terrain.elevation(s[0], s[1], strict=False)), float(terrain.elevation(g[0], g[1], strict=False))
    if not (math.isfinite(gs) and math.isfinite(gg)):
        raise _Redraw("start or goal over a DEM void")
    return {"name": f"generated-{seed}", "description": f"generated from seed {seed} on {Path(dem).name}",
            "terrain": {"dem": dem},
            "start": {"lat": round(float(slat), 6), "lon": round(float(slon), 6),
                      "alt_agl_m": round(float(z[0] - gs), 1)},
            "goal": {"lat": round(float(glat), 6), "lon": round(float(glon), 6),
                     "alt_agl_m": round(float(z[-1] - gg), 1)},
            "vehicle": dict(VEHICLE),
            "space": {"z_max_m": round(float(z.max()) + CEILING_ABOVE_WITNESS_M, 1)},
            "planner": {"algorithm": "dcastar-pso", "waypoints": 12, "particles": 100, "iterations": 100,
                        "divisions": 6, "seed": 1},
            "mission": {"firmware": "ardupilot", "altitude_frame": "amsl"},
            "threats": threats}


def _threats(rng, terrain, s, g, d, unit, normal, offset, wxy) -> list[dict] | None:
    """THREATS[0]..THREATS[1] ground-based spheres: the first three on the direct line, the rest in a band
    around it, each kept THREAT_MARGIN_M (horizontally) clear of the witness `wxy`, start and goal."""
    frame = terrain.frame
    n = int(rng.integers(THREATS[0], THREATS[1] + 1))
    threats = []
    for _ in range(4000):
        if len(threats) == n:
            break
        on_line = len(threats) < 3
        a = float(rng.uniform(0.2, 0.8)) * d
        c = float(rng.uniform(-0.05, 0.05) if on_line else rng.uniform(-0.45, 0.75)) * offset
        centre = s + a * unit + c * normal
        if not terrain.contains(centre[0], centre[1]):
            continue
        room = min(float(np.min(np.linalg.norm(wxy - centre, axis=1))), float(np.linalg.norm(centre - s)),
                   float(np.linalg.norm(centre - g))) - THREAT_MARGIN_M
        r = min(float(rng.uniform(0.06, 0.14)) * d, room)
        if r < 0.03 * d:
            continue
        ground = float(terrain.elevation(centre[0], centre[1], strict=False))
        if not math.isfinite(ground):
            continue
        lat, lon = frame.to_geodetic(centre[0], centre[1])
        threats.append({"name": f"threat {len(threats) + 1}", "lat": round(float(lat), 6),
                        "lon": round(float(lon), 6), "alt_amsl_m": round(ground, 1), "radius_m": round(r, 1)})
    return threats if len(threats) >= THREATS[0] else None


def to_toml(gen: Generated) -> str:
    """The generated scenario as a scenario file (with its witness as a comment)."""
    from mission_planner.bench.cases import to_toml as write

    lla = gen.witness_lla
    header = (f"Generated by mission_planner.bench.generate from seed {gen.seed} (attempt {gen.attempts}).\n"
              f"Straight distance {gen.straight_m / 1e3:.1f} km; a witness route of {len(lla)} points passes the "
              "checker:\n" + " ".join(f"{p[0]:.5f},{p[1]:.5f},{p[2]:.0f}" for p in lla[::max(1, len(lla) // 12)]))
    return write(gen.table, header)
