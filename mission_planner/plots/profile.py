"""The `profile` picture: distance against altitude along the mission as flown."""

from __future__ import annotations

from pathlib import Path

from mission_planner.errors import MissionFileError


def draw_profile(report, min_clearance_m: float, output: str | Path, title: str = "") -> Path:
    """Distance vs altitude: ground filled, flight altitude, ground + min_clearance, waypoints, violations."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    prof = report.profile
    if prof is None:
        raise MissionFileError("no leg of the mission lies over the DEM: nothing to draw")
    output = Path(output)
    if output.suffix.lower() not in (".png", ".svg", ".pdf", ".jpg", ".jpeg"):
        raise MissionFileError(f"{output}: choose a .png, .svg, .pdf or .jpg output")
    km = prof.distance_m / 1000
    fig, ax = plt.subplots(figsize=(11, 4.5), layout="constrained")
    ground = np.where(np.isfinite(prof.ground_m), prof.ground_m, np.nan)
    base = np.nanmin(ground) - 50 if np.isfinite(ground).any() else 0.0
    ax.fill_between(km, base, ground, color="#b8a07a", alpha=0.9, label="ground", linewidth=0)
    floor = prof.floor_m if prof.floor_m is not None else np.full(len(km), min_clearance_m)
    ax.plot(km, ground + floor, color="#7a5c2e", ls="--", lw=1,
            label=f"clearance floor (ground + {min_clearance_m:g} m; less near takeoff/landing)")
    ax.plot(km, prof.altitude_m, color="#1f5fbf", lw=1.8, label="flight altitude (as flown)")
    if prof.terminal is not None and prof.terminal.any():
        ax.fill_between(km, base, prof.altitude_m, where=prof.terminal, color="#f0c040", alpha=0.35,
                        label="terminal (near the runway)", linewidth=0)
    low = prof.altitude_m < ground + floor - 1e-3
    if low.any():
        ax.fill_between(km, prof.altitude_m, ground + floor, where=low, color="red", alpha=0.5,
                        label="below the clearance floor")
    _draw_zones(ax, prof, base)
    bad_legs = {v.index for v in report.violations if v.element == "leg" and v.kind in ("climb", "dive", "threat",
                                                                                          "no_fly")}
    for leg in sorted(bad_legs):
        sel = prof.leg == leg
        ax.plot(km[sel], prof.altitude_m[sel], color="red", lw=3, alpha=0.7)
    wp_km = prof.waypoint_distance_m / 1000
    wp_alt = np.interp(prof.waypoint_distance_m, prof.distance_m, prof.altitude_m)
    ax.plot(wp_km, wp_alt, "o", color="#1f5fbf", ms=4, label="waypoints")
    bad_wps = sorted({v.index for v in report.violations if v.element == "waypoint" and v.index < len(wp_km)})
    if bad_wps:
        ax.plot(wp_km[bad_wps], wp_alt[bad_wps], "X", color="red", ms=9, label="turn / waypoint violation")
    for v in report.violations:
        if v.element == "leg" and v.kind in ("climb", "dive", "threat", "clearance", "no_fly"):
            s = 0.5 * (wp_km[v.index - 1] + wp_km[v.index]) if v.index < len(wp_km) else wp_km[-1]
            ax.annotate(v.kind, (s, np.interp(s * 1000, prof.distance_m, prof.altitude_m)), color="red",
                        fontsize=8, xytext=(0, 8), textcoords="offset points", ha="center")
    ax.set_xlabel("distance along the route (km)")
    ax.set_ylabel("altitude AMSL (m)")
    verdict = "feasible" if report.feasible else f"{len(report.violations)} violation(s)"
    ax.set_title(f"{title} — {verdict}; min clearance {report.min_clearance_m:.0f} m".strip(" —"))
    ax.set_xlim(km[0], km[-1])
    ax.set_ylim(bottom=base)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    from mission_planner.plots import save_figure

    return save_figure(fig, output, dpi=120)  # through the atomic writer; closes the figure


def _draw_zones(ax, prof, base: float) -> None:
    """Each no-fly zone's floor-to-ceiling extent where the route passes over (or under) it; keep-in
    zones where the route is outside them."""
    import numpy as np

    if prof.xy is None:
        return
    top = max(float(np.nanmax(prof.altitude_m)), float(np.nanmax(prof.ground_m))) + 300.0
    for k, z in enumerate(prof.zones):
        inside = np.array([z.contains_xy(x, y) for x, y in prof.xy])
        where = ~inside if z.inclusion else inside
        if not where.any():
            continue
        lo = max(z.floor_m, base) if not z.inclusion else base
        hi = min(z.ceiling_m, top) if not z.inclusion else top
        ax.fill_between(prof.distance_m / 1000, lo, hi, where=where, color="#8040c0", alpha=0.22, linewidth=0,
                        hatch="//", label=("outside " if z.inclusion else "") + (z.name or z.kind) if k < 6 else None)
