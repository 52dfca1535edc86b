"""The paper's five cases (SPEC.md §7) rebuilt on real DEMs, and the generator of their scenario files.

The paper's terrain is not published, so each case keeps the paper's map scale, threat count and
planner configuration on a real DEM from `../shared/dems/`. Threat layouts are drawn once from a fixed
seed (`write_case_files` writes them to `examples/paper_case_*.toml`, which are committed): centres in
a corridor around the start→goal line, sitting on the terrain, with radii scaled to the map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mission_planner.export.atomic import atomic_write_text


@dataclass(frozen=True)
class Case:
    key: str  # "I".."V"
    dem: str  # path relative to examples/
    centre: tuple[float, float]  # lat, lon of the map centre
    size_km: tuple[float, float]  # east-west, north-south extent of the crop
    threats: int
    radius_m: tuple[float, float]
    z_max_m: float
    waypoints: int
    fill: str = "none"
    note: str = ""


SHARED_DEMS = "../../shared/dems"  # from examples/ to the shared DEMs beside the checkout
CASES = {
    "I": Case("I", f"{SHARED_DEMS}/bigtujunga_srtm30m_utm11_topotoolbox.tif", (34.300, -118.255), (9.0, 9.0),
              9, (350.0, 650.0), 2600.0, 10, note="Big Tujunga, San Gabriel Mountains (SRTM 30 m, UTM 11N)"),
    "II": Case("II", f"{SHARED_DEMS}/bigtujunga_srtm30m_utm11_topotoolbox.tif", (34.300, -118.255), (9.0, 9.0),
               24, (250.0, 450.0), 2600.0, 10, note="same map as case I, 24 threats"),
    "III": Case("III", f"{SHARED_DEMS}/N44W072.hgt", (44.5, -71.5), (0.0, 0.0), 32, (1500.0, 3000.0), 2500.0,
                100, note="White Mountains, New Hampshire: the whole 1° × 1° SRTM3 tile (~80 × 110 km)"),
    "IV": Case("IV", f"{SHARED_DEMS}/bigtujunga_srtm30m_utm11_topotoolbox.tif", (34.320, -118.060),
               (15.0, 15.0), 12, (500.0, 1000.0), 2800.0, 7, note="eastern Big Tujunga (SRTM 30 m), ~15 km map"),
    "V": Case("V", f"{SHARED_DEMS}/saotome_srtm3_dted1_bbonenfant.dt1", (0.235, 6.600), (18.0, 18.0), 14,
              (600.0, 1200.0), 2600.0, 10, fill="nearest",
              note="São Tomé island (SRTM DTED1 with voids, filled nearest), ~18 km map"),
}
# Table 1: Nw per case; Table 3 / 5 configurations (SPEC.md §7).
TABLE1_NW = {"I": (5, 7, 10, 15, 20, 25), "II": (5, 7, 10, 15, 20, 25), "III": (50, 60, 70, 80, 90, 100)}


def case_path(examples_dir: Path, key: str) -> Path:
    return Path(examples_dir) / f"paper_case_{key.lower()}.toml"


def _crop(case: Case) -> tuple[float, float, float, float] | None:
    if case.size_km == (0.0, 0.0):
        return None
    lat, lon = case.centre
    dlat = case.size_km[1] / 2 / 110.574
    dlon = case.size_km[0] / 2 / (111.320 * math.cos(math.radians(lat)))
    return lon - dlon, lon + dlon, lat - dlat, lat + dlat


def case_table(case: Case, seed: int) -> dict:
    """The scenario table of one case with a threat layout drawn from `seed`."""
    from mission_planner.scenario import scenario_from_dict

    crop = _crop(case)
    base: dict = {"name": f"paper case {case.key}", "description": case.note,
                  "terrain": {"dem": case.dem, "fill": case.fill}}
    space: dict = {"z_max_m": case.z_max_m}
    if crop:
        space.update(west=crop[0], east=crop[1], south=crop[2], north=crop[3])
    base["space"] = space
    # Start and goal at opposite corners (10 % inside), 60 m above the ground.
    examples = Path(__file__).resolve().parents[2] / "examples"
    probe = scenario_from_dict({**base, "start": {"lat": case.centre[0], "lon": case.centre[1], "alt_agl_m": 60},
                                "goal": {"lat": case.centre[0], "lon": case.centre[1], "alt_agl_m": 60}},
                               examples / "probe.toml")
    sp = probe.space
    w, h = sp.x_max - sp.x_min, sp.y_max - sp.y_min
    s_xy = np.array([sp.x_min + 0.1 * w, sp.y_min + 0.1 * h])
    t_xy = np.array([sp.x_max - 0.1 * w, sp.y_max - 0.1 * h])
    frame = probe.frame
    (slat, tlat), (slon, tlon) = frame.to_geodetic(np.array([s_xy[0], t_xy[0]]), np.array([s_xy[1], t_xy[1]]))
    base["start"] = {"lat": round(float(slat), 6), "lon": round(float(slon), 6), "alt_agl_m": 60}
    base["goal"] = {"lat": round(float(tlat), 6), "lon": round(float(tlon), 6), "alt_agl_m": 60}
    rng = np.random.default_rng(seed)
    axis = t_xy - s_xy
    length = float(np.linalg.norm(axis))
    unit = axis / length
    normal = np.array([-unit[1], unit[0]])
    threats = []
    tries = 0
    while len(threats) < case.threats and tries < 10000:
        tries += 1
        r = float(rng.uniform(*case.radius_m))
        along = rng.uniform(0.12, 0.88) * length
        cross = rng.uniform(-0.3, 0.3) * min(w, h)
        c = s_xy + along * unit + cross * normal
        if not (sp.x_min < c[0] < sp.x_max and sp.y_min < c[1] < sp.y_max):
            continue
        if min(np.linalg.norm(c - s_xy), np.linalg.norm(c - t_xy)) < 2.5 * r:
            continue
        ground = float(probe.terrain.elevation(c[0], c[1], strict=False))
        if not math.isfinite(ground):
            continue
        lat, lon = frame.to_geodetic(c[0], c[1])
        threats.append({"lat": round(float(lat), 6), "lon": round(float(lon), 6),
                        "alt_amsl_m": round(ground + 0.3 * r, 1), "radius_m": round(r, 1)})
    base["threats"] = threats
    base["planner"] = {"algorithm": "dcastar-pso", "waypoints": case.waypoints, "particles": 100,
                       "iterations": 100 if case.key in TABLE1_NW else 200, "divisions": 6, "seed": 1}
    return base


def to_toml(table: dict, header: str) -> str:
    """A small TOML writer for scenario tables (strings, numbers, tables, arrays of tables)."""
    def val(v):
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, bool):
            return "true" if v else "false"
        return repr(v)

    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    lines.append("")
    for k, v in table.items():
        if not isinstance(v, (dict, list)):
            lines.append(f"{k} = {val(v)}")
    for k, v in table.items():
        if isinstance(v, dict):
            lines += ["", f"[{k}]"] + [f"{kk} = {val(vv)}" for kk, vv in v.items()]
        elif isinstance(v, list):
            for item in v:
                lines += ["", f"[[{k}]]"] + [f"{kk} = {val(vv)}" for kk, vv in item.items()]
    return "\n".join(lines) + "\n"


def write_case_files(examples_dir: Path, seed: int = 2021) -> list[Path]:
    """Write examples/paper_case_{i..v}.toml (run once; the files are committed)."""
    out = []
    for key, case in CASES.items():
        table = case_table(case, seed + len(out))
        path = case_path(examples_dir, key)
        header = (f"Paper case {key} (SPEC.md §7) on a real DEM: {case.note}.\n"
                  f"{case.threats} threats drawn with seed {seed + len(out)} by "
                  "mission_planner.bench.cases.write_case_files;\nthe DEM path is relative to this file "
                  "(../shared/dems beside the checkout).")
        atomic_write_text(path, to_toml(table, header))
        out.append(path)
    return out
