"""Airspace: no-fly zones (polygons and circles with a floor and a ceiling) and keep-in fences.

A zone is a vertical prism in the planning frame: a polygon ring or a circle in x, y, between a floor
and a ceiling AMSL (±inf: from the ground / unlimited). An exclusion zone ("no-fly") must not be
entered; an inclusion zone (a keep-in fence, QGroundControl's `inclusion: true`) must not be left.
Limits given above ground are made AMSL conservatively, so the prism contains the zone as given:
the floor at the lowest ground inside it plus the floor, the ceiling at its highest ground plus the
ceiling.

The measure both the cost and the checker use is `penetration` — the length of a 3-D segment inside
an exclusion prism (exact: the segment's crossings of the polygon's edges, or of the circle, intersected
with the slab between floor and ceiling), or outside an inclusion zone (horizontally). It is compiled
(numba) and vectorised over segments, like the threat term.

Zones come from a scenario's `[[no_fly]]` tables, or from files (`plan --no-fly FILE`): GeoJSON
(Polygon, MultiPolygon, and Point features with a `radius_m` property), KML and KMZ (Polygon placemarks,
outer boundary), and the geoFence of a QGroundControl `.plan`. Out of the plan they become a
MAVLink geofence (`fence_items`): MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION / _INCLUSION (5002 / 5001,
param1 = vertex count) and MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION / _INCLUSION (5004 / 5003, param1 =
radius), the items ArduPilot's `AC_PolyFence_loader` and PX4's `Geofence` (navigator) read. Those
fences have no floor or ceiling per shape — ArduPilot and PX4 treat each shape as reaching from the
ground up without limit — so a plan that writes them avoids each zone at every altitude.
"""

from __future__ import annotations

import json
import math
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mission_planner.errors import MissionFileError, ScenarioError
from mission_planner.jit import hot, njit

POLYGON, CIRCLE = 0, 1
MAX_VERTICES = 1000  # per polygon: far above what an autopilot stores (ArduPilot's fence: ~70–100 points)


@dataclass
class Zone:
    """One zone in the planning frame. `ring` (k, 2) for a polygon (not closed), or `centre` + `radius_m`."""

    name: str
    shape: int  # POLYGON or CIRCLE
    inclusion: bool = False
    ring: np.ndarray | None = None
    centre: tuple[float, float] | None = None
    radius_m: float = 0.0
    floor_m: float = -math.inf  # AMSL
    ceiling_m: float = math.inf  # AMSL
    lla: list[tuple[float, float]] = field(default_factory=list)  # the ring (or the centre) in lat/lon
    source: str = ""

    @property
    def kind(self) -> str:
        return ("keep-in " if self.inclusion else "no-fly ") + ("polygon" if self.shape == POLYGON else "circle")

    def label(self) -> str:
        return f"{self.kind} {self.name!r}" if self.name else self.kind

    def full_height(self) -> Zone:
        """The zone from the ground up without limit: what a MAVLink geofence shape means."""
        import dataclasses

        return dataclasses.replace(self, floor_m=-math.inf, ceiling_m=math.inf)

    def key(self) -> tuple:
        """What makes two zones the same zone (to 1e-7 degrees, a centimetre)."""
        return (self.shape, self.inclusion, tuple((round(a, 7), round(b, 7)) for a, b in self.lla),
                round(self.radius_m, 2), self.floor_m, self.ceiling_m)

    def contains_xy(self, x: float, y: float) -> bool:
        if self.shape == CIRCLE:
            return math.hypot(x - self.centre[0], y - self.centre[1]) <= self.radius_m
        return bool(_point_in_ring(x, y, self.ring[:, 0], self.ring[:, 1]))

    def contains(self, x: float, y: float, z: float) -> bool:
        return self.contains_xy(x, y) and self.floor_m <= z <= self.ceiling_m


# --- the packed form the kernels read -------------------------------------------------------------
@dataclass
class ZoneArrays:
    """Zones as flat arrays: per zone shape, inclusion, floor, ceiling, circle (cx, cy, r), bounding box,
    and the polygon vertices vx, vy from `start[z]` to `start[z + 1]`."""

    shape: np.ndarray
    inclusion: np.ndarray
    floor: np.ndarray
    ceiling: np.ndarray
    circle: np.ndarray  # (n, 3)
    bbox: np.ndarray  # (n, 4) x0, y0, x1, y1
    start: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    norm: float  # the threat term's share for these zones: the sum of their horizontal sizes, m

    @classmethod
    def of(cls, zones: list[Zone]) -> ZoneArrays:
        n = len(zones)
        shape = np.array([z.shape for z in zones], dtype=np.int64)
        inclusion = np.array([z.inclusion for z in zones], dtype=np.bool_)
        floor = np.array([z.floor_m for z in zones], dtype=np.float64)
        ceiling = np.array([z.ceiling_m for z in zones], dtype=np.float64)
        circle = np.zeros((n, 3))
        bbox = np.zeros((n, 4))
        start = np.zeros(n + 1, dtype=np.int64)
        vx, vy = [], []
        norm = 0.0
        for i, z in enumerate(zones):
            if z.shape == CIRCLE:
                cx, cy = z.centre
                circle[i] = (cx, cy, z.radius_m)
                bbox[i] = (cx - z.radius_m, cy - z.radius_m, cx + z.radius_m, cy + z.radius_m)
                norm += 2.0 * z.radius_m
                start[i + 1] = start[i]
            else:
                ring = np.asarray(z.ring, dtype=np.float64)
                vx.extend(ring[:, 0])
                vy.extend(ring[:, 1])
                start[i + 1] = start[i] + len(ring)
                bbox[i] = (ring[:, 0].min(), ring[:, 1].min(), ring[:, 0].max(), ring[:, 1].max())
                norm += math.hypot(bbox[i, 2] - bbox[i, 0], bbox[i, 3] - bbox[i, 1])
        return cls(shape, inclusion, floor, ceiling, circle, bbox, start, np.asarray(vx, dtype=np.float64),
                   np.asarray(vy, dtype=np.float64), norm)

    def args(self) -> tuple:
        return (self.shape, self.inclusion, self.floor, self.ceiling, self.circle, self.bbox, self.start,
                self.vx, self.vy)

    def __len__(self) -> int:
        return len(self.shape)


# --- geometry (compiled) --------------------------------------------------------------------------
@hot()
def _point_in_ring(x, y, vx, vy):  # pragma: no cover - compiled
    """Even–odd rule."""
    n = vx.shape[0]
    inside = False
    j = n - 1
    for i in range(n):
        if (vy[i] > y) != (vy[j] > y):
            xc = vx[j] + (y - vy[j]) * (vx[i] - vx[j]) / (vy[i] - vy[j])
            if x < xc:
                inside = not inside
        j = i
    return inside


@hot()
def _inside_fraction_polygon(ax, ay, dx, dy, vx, vy, lo, hi, buf):  # pragma: no cover - compiled
    """The part of t ∈ [lo, hi] where a + t·d lies inside the polygon (vx, vy): crossings of the
    segment with every edge split [lo, hi]; each piece is inside or not (its midpoint decides)."""
    n = vx.shape[0]
    k = 0
    buf[k] = lo
    k += 1
    j = n - 1
    for i in range(n):
        ex, ey = vx[i] - vx[j], vy[i] - vy[j]
        den = dx * ey - dy * ex
        if den != 0.0:
            wx, wy = vx[j] - ax, vy[j] - ay
            t = (wx * ey - wy * ex) / den
            u = (wx * dy - wy * dx) / den
            if lo < t < hi and 0.0 <= u <= 1.0:
                buf[k] = t
                k += 1
        j = i
    buf[k] = hi
    k += 1
    # Sorted in place (insertion: a handful of crossings): a `jit.hot` function may not allocate (np.sort returns a
    # new array).
    for q in range(1, k):
        v = buf[q]
        p = q - 1
        while p >= 0 and buf[p] > v:
            buf[p + 1] = buf[p]
            p -= 1
        buf[p + 1] = v
    total = 0.0
    for q in range(k - 1):
        t0, t1 = buf[q], buf[q + 1]
        if t1 > t0:
            tm = 0.5 * (t0 + t1)
            if _point_in_ring(ax + tm * dx, ay + tm * dy, vx, vy):
                total += t1 - t0
    return total


@hot()
def _inside_fraction_circle(ax, ay, dx, dy, cx, cy, r, lo, hi):  # pragma: no cover - compiled
    qa = dx * dx + dy * dy
    fx, fy = ax - cx, ay - cy
    if qa <= 0.0:
        return (hi - lo) if fx * fx + fy * fy <= r * r else 0.0
    qb = 2.0 * (fx * dx + fy * dy)
    qc = fx * fx + fy * fy - r * r
    disc = qb * qb - 4.0 * qa * qc
    if disc <= 0.0:
        return 0.0
    sq = math.sqrt(disc)
    t1 = max((-qb - sq) / (2.0 * qa), lo)
    t2 = min((-qb + sq) / (2.0 * qa), hi)
    return t2 - t1 if t2 > t1 else 0.0


@hot()
def segment_penetration(ax, ay, az, bx, by, bz, shape, inclusion, floor, ceiling, circle, bbox, start, vx, vy,
                        buf):  # pragma: no cover - compiled
    """Metres of segment a→b inside the exclusion zones plus outside the inclusion zones (horizontally),
    summed over zones (exact)."""
    dx, dy, dz = bx - ax, by - ay, bz - az
    seg = math.sqrt(dx * dx + dy * dy + dz * dz)
    if seg <= 0.0:
        return 0.0
    total = 0.0
    x0, x1 = min(ax, bx), max(ax, bx)
    y0, y1 = min(ay, by), max(ay, by)
    for z in range(shape.shape[0]):
        if inclusion[z]:
            lo, hi = 0.0, 1.0
        else:
            if x1 < bbox[z, 0] or x0 > bbox[z, 2] or y1 < bbox[z, 1] or y0 > bbox[z, 3]:
                continue
            # the slab floor ≤ z(t) ≤ ceiling
            if dz == 0.0:
                if az < floor[z] or az > ceiling[z]:
                    continue
                lo, hi = 0.0, 1.0
            else:
                ta = (floor[z] - az) / dz
                tb = (ceiling[z] - az) / dz
                lo = max(min(ta, tb), 0.0)
                hi = min(max(ta, tb), 1.0)
                if hi <= lo:
                    continue
        if shape[z] == 1:
            f = _inside_fraction_circle(ax, ay, dx, dy, circle[z, 0], circle[z, 1], circle[z, 2], lo, hi)
        else:
            s0, s1 = start[z], start[z + 1]
            f = _inside_fraction_polygon(ax, ay, dx, dy, vx[s0:s1], vy[s0:s1], lo, hi, buf)
        total += ((hi - lo) - f) * seg if inclusion[z] else f * seg
    return total


@njit(cache=True, nogil=True)
def polyline_penetration(pts, shape, inclusion, floor, ceiling, circle, bbox, start, vx, vy
                         ):  # pragma: no cover - compiled
    """`segment_penetration` of each segment of a polyline (n, 3) → (n − 1,)."""
    n = pts.shape[0]
    out = np.zeros(max(n - 1, 0))
    buf = np.empty(vx.shape[0] + 2)
    for s in range(n - 1):
        out[s] = segment_penetration(pts[s, 0], pts[s, 1], pts[s, 2], pts[s + 1, 0], pts[s + 1, 1], pts[s + 1, 2],
                                     shape, inclusion, floor, ceiling, circle, bbox, start, vx, vy, buf)
    return out


@njit(cache=True, nogil=True, inline="always")
def leg_penetration(pts, s, radius, shape, inclusion, floor, ceiling, circle, bbox, start, vx, vy,
                    buf):  # pragma: no cover - compiled
    """(penetration of leg s of the route `pts` (n, 3), of the chord a fixed-wing turn of `radius` cuts
    at its far corner (point s + 1, when there is a point s + 2)): the arc lies between the chord and the
    corner, so a zone clear of both legs and the chord is clear of the arc unless it lies wholly inside
    that small triangle. Callers add the two in this order."""
    n = pts.shape[0]
    ax, ay, az = pts[s, 0], pts[s, 1], pts[s, 2]
    bx, by, bz = pts[s + 1, 0], pts[s + 1, 1], pts[s + 1, 2]
    leg = segment_penetration(ax, ay, az, bx, by, bz, shape, inclusion, floor, ceiling, circle, bbox, start, vx,
                              vy, buf)
    chord = 0.0
    if s + 2 < n and radius > 0.0:  # the chord of the turn at point s + 1, charged to leg s
        cx, cy, cz = pts[s + 2, 0], pts[s + 2, 1], pts[s + 2, 2]
        l1 = math.sqrt((bx - ax) ** 2 + (by - ay) ** 2)
        l2 = math.sqrt((cx - bx) ** 2 + (cy - by) ** 2)
        if l1 <= 0.0 or l2 <= 0.0:
            return leg, chord
        cosang = ((bx - ax) * (cx - bx) + (by - ay) * (cy - by)) / (l1 * l2)
        theta = math.acos(min(max(cosang, -1.0), 1.0))
        if theta < 1e-3:
            return leg, chord
        d = min(radius * math.tan(min(theta, 3.1) / 2.0), 0.5 * l1, 0.5 * l2)
        f1, f2 = d / l1, d / l2
        p1x, p1y, p1z = bx - f1 * (bx - ax), by - f1 * (by - ay), bz - f1 * (bz - az)
        p2x, p2y, p2z = bx + f2 * (cx - bx), by + f2 * (cy - by), bz + f2 * (cz - bz)
        chord = segment_penetration(p1x, p1y, p1z, p2x, p2y, p2z, shape, inclusion, floor, ceiling, circle, bbox,
                                    start, vx, vy, buf)
    return leg, chord


@njit(cache=True, nogil=True)
def swarm_penetration(pts, radius, shape, inclusion, floor, ceiling, circle, bbox, start, vx, vy, known,
                      out):  # pragma: no cover - compiled
    """For routes (m, n, 3): `leg_penetration` of every leg (out (m, n − 1), added to). Where known[p, s]
    the leg's figure is already in `out` and is left alone."""
    m, n, _ = pts.shape
    use_known = known.shape[0] > 0
    buf = np.empty(vx.shape[0] + 2)
    for p in range(m):
        for s in range(n - 1):
            if use_known and known[p, s]:
                continue
            leg, chord = leg_penetration(pts[p], s, radius, shape, inclusion, floor, ceiling, circle, bbox, start,
                                         vx, vy, buf)
            out[p, s] += leg
            out[p, s] += chord


def penetration(points: np.ndarray, zones: ZoneArrays) -> np.ndarray:
    """Per segment of a polyline (n, 3): metres inside exclusion / outside inclusion zones."""
    pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    if len(zones) == 0 or len(pts) < 2:
        return np.zeros(max(len(pts) - 1, 0))
    return polyline_penetration(pts, *zones.args())


# --- reading zones ---------------------------------------------------------------------------------
def zone_from_lla(name: str, frame, terrain, *, ring_lla=None, centre_lla=None, radius_m: float = 0.0,
                  floor_m: float | None = None, ceiling_m: float | None = None, reference: str = "amsl",
                  inclusion: bool = False, source: str = "") -> Zone:
    """A zone from lat/lon into `frame`; AGL limits made AMSL conservatively over `terrain`."""
    where = f"{source}: {'zone ' + repr(name) if name else 'a zone'}"
    if ring_lla is not None:
        ring = np.asarray(ring_lla, dtype=np.float64)
        if ring.ndim != 2 or ring.shape[1] < 2:
            raise ScenarioError(f"{where}: a polygon is a list of [lat, lon] points")
        ring = ring[:, :2]
        if len(ring) > 1 and np.allclose(ring[0], ring[-1]):
            ring = ring[:-1]  # closed rings (GeoJSON, KML) repeat the first point
        if len(ring) < 3:
            raise ScenarioError(f"{where}: a polygon needs at least 3 distinct points, got {len(ring)}")
        if len(ring) > MAX_VERTICES:
            raise ScenarioError(f"{where}: {len(ring)} vertices, more than {MAX_VERTICES}")
        if not np.all(np.isfinite(ring)) or np.any(np.abs(ring[:, 0]) > 90) or np.any(np.abs(ring[:, 1]) > 180):
            raise ScenarioError(f"{where}: polygon points must be finite lat in [-90, 90], lon in [-180, 180]")
        x, y = frame.to_local(ring[:, 0], ring[:, 1])
        xy = np.column_stack([np.asarray(x, dtype=float), np.asarray(y, dtype=float)])
        area = 0.5 * float(np.sum(xy[:, 0] * np.roll(xy[:, 1], -1) - np.roll(xy[:, 0], -1) * xy[:, 1]))
        if abs(area) < 1.0:
            raise ScenarioError(f"{where}: the polygon has no area")
        zone = Zone(name, POLYGON, inclusion, ring=xy, lla=[(float(a), float(b)) for a, b in ring], source=source)
    else:
        lat, lon = centre_lla
        if not (math.isfinite(lat) and math.isfinite(lon) and abs(lat) <= 90 and abs(lon) <= 180):
            raise ScenarioError(f"{where}: circle centre {lat}, {lon} is not a valid lat/lon")
        if not (math.isfinite(radius_m) and radius_m > 0):
            raise ScenarioError(f"{where}: radius_m = {radius_m!r} must be a finite number > 0")
        x, y = frame.to_local(np.array([lat]), np.array([lon]))
        zone = Zone(name, CIRCLE, inclusion, centre=(float(np.ravel(x)[0]), float(np.ravel(y)[0])),
                    radius_m=float(radius_m), lla=[(float(lat), float(lon))], source=source)
    lo = -math.inf if floor_m is None else float(floor_m)
    hi = math.inf if ceiling_m is None else float(ceiling_m)
    if hi <= lo:
        raise ScenarioError(f"{where}: ceiling_m {hi:g} must be above floor_m {lo:g}")
    if reference == "agl" and (math.isfinite(lo) or math.isfinite(hi)):
        gmin, gmax = _ground_range(zone, terrain)
        lo = lo + gmin if math.isfinite(lo) else lo
        hi = hi + gmax if math.isfinite(hi) else hi
    zone.floor_m, zone.ceiling_m = lo, hi
    return zone


def _ground_range(zone: Zone, terrain) -> tuple[float, float]:
    """Lowest and highest ground inside a zone (where the DEM covers it), on a grid of DEM cells."""
    if zone.shape == CIRCLE:
        (cx, cy), r = zone.centre, zone.radius_m
        x0, y0, x1, y1 = cx - r, cy - r, cx + r, cy + r
    else:
        x0, y0 = zone.ring.min(axis=0)
        x1, y1 = zone.ring.max(axis=0)
    step = max(terrain.resolution_m, max(x1 - x0, y1 - y0) / 300)
    gx, gy = np.meshgrid(np.arange(x0, x1 + step, step), np.arange(y0, y1 + step, step))
    g = terrain.elevation(gx.ravel(), gy.ravel(), strict=False)
    inside = np.array([zone.contains_xy(a, b) for a, b in zip(gx.ravel(), gy.ravel(), strict=True)])
    g = g[inside & np.isfinite(g)]
    if g.size == 0:
        g = terrain.elevation(np.array([(x0 + x1) / 2]), np.array([(y0 + y1) / 2]), strict=False)
        g = g[np.isfinite(g)]
    if g.size == 0:
        return 0.0, 0.0
    return float(g.min()), float(g.max())


def read_zone_file(path: str | Path, frame, terrain) -> list[Zone]:
    """Zones from a GeoJSON, KML, KMZ or QGroundControl .plan file (its geoFence)."""
    path = Path(path)
    suffix = path.suffix.lower()
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise MissionFileError(f"{path}: no such file") from None
    except OSError as exc:
        raise MissionFileError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if suffix == ".kmz":
        try:
            with zipfile.ZipFile(path) as zf:
                names = [n for n in zf.namelist() if n.lower().endswith(".kml")]
                if not names:
                    raise MissionFileError(f"{path}: the KMZ holds no .kml file")
                raw = zf.read("doc.kml" if "doc.kml" in names else names[0])
        except zipfile.BadZipFile:
            raise MissionFileError(f"{path}: not a KMZ (zip) file") from None
        return _kml_zones(raw, path, frame, terrain)
    if suffix == ".kml":
        return _kml_zones(raw, path, frame, terrain)
    try:
        data = json.loads(raw.decode("utf-8-sig"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise MissionFileError(f"{path}: not JSON ({exc}); no-fly zones come as GeoJSON, KML, KMZ or a .plan") from None
    if isinstance(data, dict) and data.get("fileType") == "Plan":
        return _plan_zones(data, path, frame, terrain)
    return _geojson_zones(data, path, frame, terrain)


def _limits(props: dict, where: str) -> dict:
    out = {}
    for key in ("floor_m", "ceiling_m"):
        v = props.get(key)
        if v is not None:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise MissionFileError(f"{where}: {key} = {v!r} must be a finite number")
            out[key] = float(v)
    ref = props.get("reference", "amsl")
    if ref not in ("amsl", "agl"):
        raise MissionFileError(f"{where}: reference = {ref!r} must be amsl or agl")
    out["reference"] = ref
    inc = props.get("inclusion", False)
    if not isinstance(inc, bool):
        raise MissionFileError(f"{where}: inclusion = {inc!r} must be true or false")
    out["inclusion"] = inc
    return out


def _geojson_zones(data, path, frame, terrain) -> list[Zone]:
    if not isinstance(data, dict):
        raise MissionFileError(f"{path}: GeoJSON must be an object")
    if data.get("type") == "FeatureCollection":
        features = data.get("features")
        if not isinstance(features, list):
            raise MissionFileError(f"{path}: FeatureCollection.features must be a list")
    elif data.get("type") == "Feature":
        features = [data]
    else:
        features = [{"type": "Feature", "geometry": data, "properties": {}}]
    zones = []
    for i, f in enumerate(features):
        where = f"{path}: features[{i}]"
        if not isinstance(f, dict):
            raise MissionFileError(f"{where}: must be an object")
        props = f.get("properties") or {}
        geom = f.get("geometry") or {}
        if not isinstance(props, dict) or not isinstance(geom, dict):
            raise MissionFileError(f"{where}: properties and geometry must be objects")
        name = str(props.get("name", "") or f"features[{i}]")
        lim = _limits(props, where)
        kind, coords = geom.get("type"), geom.get("coordinates")
        try:
            if kind == "Polygon":
                polys = [coords]
            elif kind == "MultiPolygon":
                polys = coords
            elif kind == "Point":
                r = props.get("radius_m")
                if r is None:
                    raise MissionFileError(f"{where}: a Point zone needs a radius_m property")
                zones.append(zone_from_lla(name, frame, terrain, centre_lla=(float(coords[1]), float(coords[0])),
                                           radius_m=float(r), source=str(path), **lim))
                continue
            else:
                continue  # LineStrings and the like are not zones (a route in the same file)
            for k, poly in enumerate(polys):
                ring = [(float(p[1]), float(p[0])) for p in poly[0]]  # GeoJSON is lon, lat; outer ring
                zones.append(zone_from_lla(name if len(polys) == 1 else f"{name}#{k + 1}", frame, terrain,
                                           ring_lla=ring, source=str(path), **lim))
        except (TypeError, IndexError, ValueError) as exc:
            raise MissionFileError(f"{where}: malformed {kind} coordinates ({exc})") from None
    if not zones:
        raise MissionFileError(f"{path}: no Polygon, MultiPolygon or Point (with radius_m) feature in it")
    return zones


def _kml_zones(raw: bytes, path, frame, terrain) -> list[Zone]:
    import xml.etree.ElementTree as ET

    try:
        root = ET.fromstring(raw)
    except ET.ParseError as exc:
        raise MissionFileError(f"{path}: not valid KML/XML ({exc})") from None
    ns = ""
    if root.tag.startswith("{"):
        ns = root.tag[: root.tag.index("}") + 1]
    zones = []
    for k, pm in enumerate(root.iter(f"{ns}Placemark")):
        name_el = pm.find(f"{ns}name")
        name = (name_el.text or "").strip() if name_el is not None else f"Placemark {k + 1}"
        for j, poly in enumerate(pm.iter(f"{ns}Polygon")):
            coords = poly.find(f"{ns}outerBoundaryIs/{ns}LinearRing/{ns}coordinates")
            if coords is None or not (coords.text or "").strip():
                raise MissionFileError(f"{path}: Placemark {name!r}: a Polygon without outer boundary coordinates")
            ring = []
            for tup in coords.text.split():
                parts = tup.split(",")
                try:
                    ring.append((float(parts[1]), float(parts[0])))  # KML is lon,lat[,alt]
                except (IndexError, ValueError):
                    raise MissionFileError(f"{path}: Placemark {name!r}: bad coordinate {tup!r}") from None
            zones.append(zone_from_lla(name if j == 0 else f"{name}#{j + 1}", frame, terrain, ring_lla=ring,
                                       source=str(path)))
    if not zones:
        raise MissionFileError(f"{path}: no Placemark with a Polygon in it")
    return zones


def _plan_zones(data: dict, path, frame, terrain) -> list[Zone]:
    fence = data.get("geoFence") or {}
    if not isinstance(fence, dict):
        raise MissionFileError(f"{path}: geoFence must be an object")
    zones = []
    for k, poly in enumerate(fence.get("polygons") or []):
        where = f"{path}: geoFence.polygons[{k}]"
        try:
            ring = [(float(p[0]), float(p[1])) for p in poly["polygon"]]  # QGC: [lat, lon]
        except (KeyError, TypeError, IndexError, ValueError):
            raise MissionFileError(f"{where}: polygon must be a list of [lat, lon]") from None
        zones.append(zone_from_lla(f"fence polygon {k + 1}", frame, terrain, ring_lla=ring,
                                   inclusion=bool(poly.get("inclusion", True)), source=str(path)))
    for k, circ in enumerate(fence.get("circles") or []):
        where = f"{path}: geoFence.circles[{k}]"
        try:
            c = circ["circle"]
            lat, lon = float(c["center"][0]), float(c["center"][1])
            r = float(c["radius"])
        except (KeyError, TypeError, IndexError, ValueError):
            raise MissionFileError(f"{where}: circle must be {{center: [lat, lon], radius}}") from None
        zones.append(zone_from_lla(f"fence circle {k + 1}", frame, terrain, centre_lla=(lat, lon), radius_m=r,
                                   inclusion=bool(circ.get("inclusion", True)), source=str(path)))
    if not zones:
        raise MissionFileError(f"{path}: the .plan has no geoFence polygons or circles")
    return zones


# --- out of the plan: a MAVLink geofence -------------------------------------------------------------
FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION = 5001, 5002
FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION = 5003, 5004


def fence_items(zones: list[Zone]) -> list:
    """The zones as MAVLink fence items (MAV_MISSION_TYPE_FENCE), in the order QGroundControl writes
    them: every polygon's vertices (param1 = vertex count), then the circles (param1 = radius)."""
    from mission_planner.mission import FRAME_GLOBAL, MissionItem

    items = []
    for z in zones:
        if z.shape == POLYGON:
            cmd = FENCE_POLYGON_INCLUSION if z.inclusion else FENCE_POLYGON_EXCLUSION
            for lat, lon in z.lla:
                items.append(MissionItem(cmd, FRAME_GLOBAL, (float(len(z.lla)), 0.0, 0.0, 0.0), round(lat, 7),
                                         round(lon, 7), 0.0))
    for z in zones:
        if z.shape == CIRCLE:
            cmd = FENCE_CIRCLE_INCLUSION if z.inclusion else FENCE_CIRCLE_EXCLUSION
            lat, lon = z.lla[0]
            items.append(MissionItem(cmd, FRAME_GLOBAL, (float(z.radius_m), 0.0, 0.0, 0.0), round(lat, 7),
                                     round(lon, 7), 0.0))
    return items


def zones_from_fence_items(items: list, frame, terrain, source: str = "the mission's geofence") -> list[Zone]:
    """A MAVLink fence (MAV_MISSION_TYPE_FENCE items) as zones from the ground up without limit — what
    ArduPilot and PX4 enforce: polygon vertices grouped by their count (param1), circles by radius."""
    zones: list[Zone] = []
    k = 0
    while k < len(items):
        it = items[k]
        cmd = it.command
        if cmd in (FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION):
            n = int(round(it.params[0]))
            group = items[k:k + n]
            if n < 3 or len(group) < n or any(g.command != cmd for g in group):
                raise MissionFileError(f"{source}: fence item {k}: a polygon of {n} vertices is incomplete")
            zones.append(zone_from_lla(f"fence polygon {len(zones) + 1}", frame, terrain,
                                       ring_lla=[(g.x, g.y) for g in group], inclusion=cmd == FENCE_POLYGON_INCLUSION,
                                       source=source))
            k += n
        elif cmd in (FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION):
            zones.append(zone_from_lla(f"fence circle {len(zones) + 1}", frame, terrain, centre_lla=(it.x, it.y),
                                       radius_m=float(it.params[0]), inclusion=cmd == FENCE_CIRCLE_INCLUSION,
                                       source=source))
            k += 1
        else:
            k += 1  # a return point (5000) or another item: not a zone
    return zones


def with_mission_fence(scenario, fence: list):
    """The scenario with a mission's geofence (MAVLink fence items) among its zones — full height, as
    the autopilot enforces it; a zone the scenario already has at full height is not added twice."""
    if not fence:
        return scenario
    import dataclasses

    have = {z.key() for z in scenario.zones if z.full_height().key() == z.key()}
    extra = [z for z in zones_from_fence_items(fence, scenario.frame, scenario.terrain) if z.key() not in have]
    return dataclasses.replace(scenario, zones=list(scenario.zones) + extra)


def threat_circles(scenario) -> list[Zone]:
    """The threat spheres as full-height exclusion circles (their horizontal extent) — for a geofence."""
    out = []
    for i, (lat, lon, _alt, r) in enumerate(scenario.threats_lla):
        name = scenario.threat_names[i] if i < len(scenario.threat_names) and scenario.threat_names[i] else \
            f"threat #{i + 1}"
        out.append(zone_from_lla(name, scenario.frame, scenario.terrain, centre_lla=(float(lat), float(lon)),
                                 radius_m=float(r), source="threats"))
    return out


def endpoint_conflict(zone: Zone, name: str, xyz) -> str | None:
    """Why `name` (start, goal) at frame point `xyz` cannot be where it is with `zone`, or None."""
    x, y, z = (float(v) for v in xyz)
    if zone.inclusion and not zone.contains_xy(x, y):
        return f"{name} lies outside {zone.label()}"
    if not zone.inclusion and zone.contains(x, y, z):
        return f"{name} lies inside {zone.label()}"
    return None


def add_zone_files(scenario, paths):
    """The scenario with the zones of `paths` (GeoJSON, KML, KMZ, .plan geoFence) added."""
    import dataclasses

    zones = list(scenario.zones)
    for p in paths:
        for zone in read_zone_file(p, scenario.frame, scenario.terrain):
            for name, xyz in (("the start", scenario.start), ("the goal", scenario.goal)):
                why = endpoint_conflict(zone, name, xyz)
                if why:
                    raise ScenarioError(f"{p}: {why}")
            zones.append(zone)
    return dataclasses.replace(scenario, zones=zones)
