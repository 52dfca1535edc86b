"""Write docs/scenario.md from `mission_planner.scenario.SCHEMA` (the one place scenario keys are defined).

    python docs/gen_scenario_md.py          # rewrite docs/scenario.md
    python docs/gen_scenario_md.py --check  # exit 1 if docs/scenario.md is out of date
"""

from __future__ import annotations

import sys
from pathlib import Path

OUT = Path(__file__).resolve().parent / "scenario.md"

INTRO = """# Scenario file keys

A scenario is a TOML file (SPEC.md §8). Required: `[terrain] dem`, `[start]` and `[goal]` (lat, lon and
exactly one of `alt_agl_m` / `alt_amsl_m`). Everything else is optional. An unknown key (with a "did you
mean"), a missing required key, a wrong type, a value out of range, NaN/inf, a start, goal or threat
outside the DEM, or a start/goal inside the terrain or inside a threat is an error naming the file, the
key and the value; the command exits with status 2.

Generated from `mission_planner.scenario.SCHEMA` by `python docs/gen_scenario_md.py`; do not edit by hand.
"""


def render() -> str:
    """The Markdown text: one table per scenario table, every key with its default, range and meaning."""
    from mission_planner.scenario import LANDING_SCHEMA, REQUIRED_TABLES, SCHEMA, TOP_LEVEL

    names = {int: "integer", float: "number", str: "string", list: "list", dict: "table", bool: "boolean"}
    parts = [INTRO]
    for table, keys in [("top level", TOP_LEVEL), *SCHEMA.items(), ("mission.landing", LANDING_SCHEMA)]:
        head = {"threats": "[[threats]] (zero or more)", "no_fly": "[[no_fly]] (zero or more: airspace zones)",
                "rally": "[[rally]] (zero or more)", "mission.landing": "[mission] landing = { ... } (inline table)",
                "goals": "[[goals]] (instead of [goal]: visited in order)",
                "top level": "top level"}.get(table, f"[{table}]")
        parts.append(f"## {head}\n\n| key | type | default | range | meaning |\n| --- | --- | --- | --- | --- |")
        for key, spec in keys.items():
            kind = " or ".join(dict.fromkeys(names[t] for t in spec.types))
            if spec.types == (int, float):
                kind = "number"
            if spec.default is not None:
                default = f"`{spec.default!r}`"
            elif table == "mission.landing":
                default = "required" if key in ("lat", "lon") else "one of heading_deg / wind_from_deg" \
                    if key in ("heading_deg", "wind_from_deg") else "—"
            elif table in ("no_fly",):
                default = "—"
            elif table in REQUIRED_TABLES or table in ("threats", "rally", "goals"):
                default = "required" if key in ("dem", "lat", "lon", "alt_amsl_m", "radius_m", "alt_rel_m") else "—"
                if table in ("start", "goal", "goals") and key.startswith("alt_"):
                    default = "one of alt_agl_m / alt_amsl_m"
            else:
                default = "derived"
            if spec.lo is not None:
                rng = f"{spec.lo:g} .. {spec.hi:g}"
            elif spec.choices:
                rng = ", ".join(spec.choices)
            else:
                rng = ""
            parts.append(f"| `{key}` | {kind} | {default} | {rng} | {spec.doc.replace('|', '/')} |")
        parts.append("")
    return "\n".join(parts).rstrip() + "\n"


if __name__ == "__main__":
    sys.path.insert(0, str(OUT.parents[1]))
    text = render()
    if "--check" in sys.argv:
        sys.exit(0 if OUT.exists() and OUT.read_text() == text else 1)
    OUT.write_text(text)
    print(f"wrote {OUT}")
