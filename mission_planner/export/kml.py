"""KML 2.2 for Google Earth: the 3-D route (altitudeMode absolute, i.e. AMSL), items and threats."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from typing import Any

from mission_planner.export.geojson import (
    COMMAND_NAMES,
    check_viewable,
    circle_lonlat,
    fence_shapes,
    threats_array,
    track,
)
from mission_planner.mission import Mission

KML_NS = "http://www.opengis.net/kml/2.2"


def _coords(points) -> str:
    return " ".join(f"{lon:.8f},{lat:.8f},{alt:.3f}" for lon, lat, alt in points)


def _sub(parent: ET.Element, tag: str, text: str | None = None, **attrib: str) -> ET.Element:
    element = ET.SubElement(parent, tag, attrib)
    if text is not None:
        element.text = text
    return element


def _style(doc: ET.Element, sid: str, line: str, poly: str | None = None, width: str = "3") -> None:
    style = _sub(doc, "Style", id=sid)
    line_style = _sub(style, "LineStyle")
    _sub(line_style, "color", line)
    _sub(line_style, "width", width)
    if poly is not None:
        _sub(_sub(style, "PolyStyle"), "color", poly)


def _placemark(parent: ET.Element, name: str, style: str | None = None) -> ET.Element:
    mark = _sub(parent, "Placemark")
    _sub(mark, "name", name)
    if style:
        _sub(mark, "styleUrl", f"#{style}")
    return mark


def _polygon(mark: ET.Element, ring_lonlat_alt, absolute: bool) -> None:
    poly = _sub(mark, "Polygon")
    _sub(poly, "altitudeMode", "absolute" if absolute else "clampToGround")
    ring = _sub(_sub(poly, "outerBoundaryIs"), "LinearRing")
    _sub(ring, "coordinates", _coords(ring_lonlat_alt))


def kml_text(mission: Mission, threats_lla: Any = None, name: str = "mission") -> str:
    """KML document text for a mission (and the scenario's threats, if given)."""
    check_viewable(mission, "KML")
    points = track(mission, "KML")
    threats = threats_array(threats_lla)
    root = ET.Element("kml", xmlns=KML_NS)
    doc = _sub(root, "Document")
    _sub(doc, "name", name)
    _style(doc, "route", "ff00a5ff", width="4")
    _style(doc, "threat", "ff0000ff", "600000ff")
    _style(doc, "fence", "ff00ff00", "2000ff00")
    if mission.home is not None:
        lat, lon, alt = mission.home
        point = _sub(_placemark(doc, "home"), "Point")
        _sub(point, "altitudeMode", "absolute")
        _sub(point, "coordinates", _coords([(lon, lat, alt)]))
    if len(points) >= 2:
        line = _sub(_placemark(doc, "route", "route"), "LineString")
        _sub(line, "tessellate", "0")
        _sub(line, "altitudeMode", "absolute")
        _sub(line, "coordinates", _coords([(i.y, i.x, a) for _, i, a in points]))
    folder = _sub(doc, "Folder")
    _sub(folder, "name", "items")
    for k, item, amsl in points:
        mark = _placemark(folder, f"{k} {COMMAND_NAMES.get(item.command, item.command)}")
        _sub(mark, "description", f"command {item.command}, frame {item.frame}, altitude {item.z:.2f} m "
                                  f"({amsl:.2f} m AMSL)")
        point = _sub(mark, "Point")
        _sub(point, "altitudeMode", "absolute")
        _sub(point, "coordinates", _coords([(item.y, item.x, amsl)]))
    for k, (lat, lon, alt, radius) in enumerate(threats):
        mark = _placemark(doc, f"threat {k} (r {radius:.0f} m)", "threat")
        _polygon(mark, [(a, b, alt) for a, b in circle_lonlat(lat, lon, radius)], absolute=True)
    for k, (shape, inclusion, ring, _radius) in enumerate(fence_shapes(mission)):
        mark = _placemark(doc, f"fence {k} ({shape}, {'inclusion' if inclusion else 'exclusion'})", "fence")
        _polygon(mark, [(a, b, 0.0) for a, b in ring], absolute=False)
    for k, item in enumerate(mission.rally):
        point = _sub(_placemark(doc, f"rally {k}"), "Point")
        _sub(point, "coordinates", _coords([(item.y, item.x, 0.0)]))
    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
