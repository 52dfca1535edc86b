"""The `validate -o` picture: the plan and the flown track on a map beside the altitude profile."""

from __future__ import annotations

import numpy as np

from mission_planner.errors import MissionPlannerError
from mission_planner.logs.readers import FlightLog
from mission_planner.logs.validation import in_windows, local_xy
from mission_planner.mission import Mission, positions_amsl


def report_figure(mission: Mission, log: FlightLog, report: dict, scenario, output):
    """Plan and flown track on a map (hillshaded terrain with a scenario) beside the altitude profile
    (flown and planned altitude against time, with the DEM ground under both) → image file."""
    from mission_planner.plots import _agg, _save, draw_map

    plt = _agg()
    ground_at = None
    if scenario is not None:
        def ground_at(la, lo):
            return float(scenario.terrain.elevation_latlon(np.array([la]), np.array([lo]), strict=False)[0])
    try:
        plan = np.array([p[1:] for p in positions_amsl(mission, ground_at)])
    except ValueError as exc:
        raise MissionPlannerError(f"mission: {exc}") from None
    windows = [tuple(w) for w in report["flown_window_s"]]
    sel = in_windows(log.t_s, windows)
    ft, flat, flon, falt = log.t_s[sel], log.lat[sel], log.lon[sel], log.alt_amsl_m[sel]
    fig = plt.figure(figsize=(15, 6.5))
    ax1 = fig.add_subplot(1, 2, 1)
    if scenario is not None:
        flown = scenario.to_local(np.column_stack([flat, flon, falt]))
        planned = scenario.to_local(plan)
        draw_map(ax1, scenario, {"plan": planned, "flown": flown})
    else:
        lat0, lon0 = plan[0, 0], plan[0, 1]
        px, py = local_xy(plan[:, 0], plan[:, 1], lat0, lon0)
        fx, fy = local_xy(flat, flon, lat0, lon0)
        ax1.plot(px / 1e3, py / 1e3, "-o", color="#d62728", label="plan")
        ax1.plot(fx / 1e3, fy / 1e3, "-", color="#1f77b4", lw=1.2, label="flown")
        ax1.set_xlabel("east (km)")
        ax1.set_ylabel("north (km)")
        ax1.set_aspect("equal")
        ax1.legend(fontsize=8)
    ax2 = fig.add_subplot(1, 2, 2)
    ax2.plot(ft, falt, color="#1f77b4", lw=1.2, label="flown alt AMSL")
    reach = {e["seq"]: e["t_s"] for e in report["reached"]}
    offset = 0 if report["seq_convention"].startswith("PX4") else 1
    pts = [(reach[i + offset], plan[k, 2]) for k, (i, *_r4) in enumerate(positions_amsl(mission, ground_at))
           if (i + offset) in reach]
    if pts:
        pt = np.array(pts)
        ax2.plot(pt[:, 0], pt[:, 1], "o--", color="#d62728", label="planned (at the reach times)")
    if scenario is not None:
        g = np.asarray(scenario.terrain.elevation_latlon(flat, flon, strict=False), float)
        ax2.fill_between(ft, np.nanmin(g) - 50 if np.isfinite(g).any() else 0, g, color="#8c564b", alpha=0.5,
                         label="DEM under the flown track")
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("altitude AMSL (m)")
    ax2.legend(fontsize=8)
    fig.suptitle(f"{report['log']}: {report['verdict'].upper()}"
                 + (f" (min clearance {report['min_clearance_m']} m)" if report.get("min_clearance_m") else ""))
    fig.tight_layout()
    return _save(fig, output)
