"""Pictures of routes over the terrain: hillshaded contour map and 3-D view (the paper's Figs. 6–10),
an interactive 3-D HTML page, and convergence curves. matplotlib (Agg) only; no display needed."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mission_planner.errors import MissionPlannerError

ROUTE_COLOURS = ["#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf",
                 "#bcbd22", "#7f7f7f"]


def mission_route_lla(scenario, mission) -> np.ndarray:
    """The flown path of a mission (`flight.flown_path`: takeoff climb, departure turn, legs, loiters,
    landing glide, RTL) as (N, 3) lat, lon, alt AMSL, in flight order."""
    from mission_planner.checks import mission_route
    from mission_planner.flight import TURN, FlightModel, flown_path

    model = FlightModel.for_mission(scenario, mission)
    route = mission_route(scenario, mission, model)
    if len(route.points) < 2:
        raise MissionPlannerError("mission: fewer than two positions to draw")
    path = flown_path(scenario, route.stops, model)
    return scenario.to_geodetic(path.xyz[path.phase != TURN])


def _agg():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _terrain_grid(scenario, max_cells: int = 500):
    sp = scenario.space
    bounds = (sp.x_min, sp.x_max, sp.y_min, sp.y_max)
    step = max(scenario.terrain.resolution_m, max(sp.x_max - sp.x_min, sp.y_max - sp.y_min) / max_cells)
    return scenario.terrain.grid(step, bounds=bounds)


def draw_map(ax, scenario, routes: dict[str, np.ndarray], grid=None) -> None:
    """Hillshaded, contoured terrain (km axes) with threats, start, goal and routes (frame points)."""
    from matplotlib.colors import LightSource
    from matplotlib.patches import Circle

    gx, gy, gz = grid or _terrain_grid(scenario)
    extent = (gx[0] / 1e3, gx[-1] / 1e3, gy[0] / 1e3, gy[-1] / 1e3)
    zf = np.where(np.isfinite(gz), gz, np.nanmin(gz))
    dx = float(gx[1] - gx[0]) if len(gx) > 1 else 1.0
    ls = LightSource(azdeg=315, altdeg=45)
    import matplotlib.pyplot as plt

    rgb = ls.shade(zf, cmap=plt.get_cmap("terrain"), vert_exag=1.0, dx=dx, dy=dx, blend_mode="soft")
    ax.imshow(rgb, origin="lower", extent=extent, interpolation="bilinear")
    levels = np.linspace(np.nanmin(gz), np.nanmax(gz), 12)
    cs = ax.contour(gx / 1e3, gy / 1e3, zf, levels=levels, colors="k", linewidths=0.4, alpha=0.5)
    ax.clabel(cs, fontsize=6, fmt="%.0f")
    for x, y, _z, r in scenario.threats:
        ax.add_patch(Circle((x / 1e3, y / 1e3), r / 1e3, fill=True, fc=(1, 0, 0, 0.18), ec="red", lw=0.8))
    _draw_zones_map(ax, scenario)
    from matplotlib import patheffects

    halo = [patheffects.Stroke(linewidth=3.2, foreground="white"), patheffects.Normal()]  # seen on any terrain colour
    for k, (name, pts) in enumerate(routes.items()):
        # A long track (a flight log) is a line; a route's few waypoints are marked. The later route goes under
        # the earlier (the plan over the flown track it hides otherwise).
        many = len(pts) > 200
        ax.plot(pts[:, 0] / 1e3, pts[:, 1] / 1e3, "-" if many else "-o", color=ROUTE_COLOURS[k % len(ROUTE_COLOURS)],
                ms=2.5, lw=1.4, label=name, path_effects=halo, zorder=5 - 0.1 * k)
    ax.plot(*(scenario.start[:2] / 1e3), "k^", ms=9, label="start")
    ax.plot(*(scenario.goal[:2] / 1e3), "k*", ms=11, label="goal")
    ax.set_xlabel("x east (km)")
    ax.set_ylabel("y north (km)")
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_aspect("equal")
    ax.legend(fontsize=7, loc="best")


def _draw_zones_map(ax, scenario) -> None:
    """No-fly zones hatched purple, keep-in zones as a dashed purple outline, named."""
    from matplotlib.patches import Circle
    from matplotlib.patches import Polygon as MPolygon

    from mission_planner.airspace import CIRCLE

    for z in getattr(scenario, "zones", []) or []:
        style = {"fill": not z.inclusion, "fc": (0.5, 0.25, 0.75, 0.18), "ec": (0.45, 0.2, 0.7), "lw": 1.0,
                 "hatch": None if z.inclusion else "//", "ls": "--" if z.inclusion else "-"}
        if z.shape == CIRCLE:
            patch = Circle((z.centre[0] / 1e3, z.centre[1] / 1e3), z.radius_m / 1e3, **style)
            at = (z.centre[0] / 1e3, z.centre[1] / 1e3)
        else:
            patch = MPolygon(z.ring / 1e3, closed=True, **style)
            at = tuple(z.ring.mean(axis=0) / 1e3)
        ax.add_patch(patch)
        if z.name:
            ax.annotate(z.name, at, fontsize=7, color=(0.35, 0.1, 0.55), ha="center")


def _draw_zones_3d(ax, scenario) -> None:
    """Each zone as the outline of its prism between floor and ceiling (clipped to the flight space)."""
    from mission_planner.airspace import CIRCLE

    z_lo, z_hi = scenario.space.z_min_m, scenario.space.z_max_m
    for z in getattr(scenario, "zones", []) or []:
        if z.shape == CIRCLE:
            t = np.linspace(0, 2 * np.pi, 48)
            ring = np.column_stack([z.centre[0] + z.radius_m * np.cos(t), z.centre[1] + z.radius_m * np.sin(t)])
        else:
            ring = np.vstack([z.ring, z.ring[:1]])
        lo = max(z.floor_m, z_lo) if not z.inclusion else z_lo
        hi = min(z.ceiling_m, z_hi) if not z.inclusion else z_hi
        for h in (lo, hi):
            ax.plot(ring[:, 0] / 1e3, ring[:, 1] / 1e3, np.full(len(ring), h), color=(0.45, 0.2, 0.7), lw=0.7)
        for x, y in ring[:: max(1, len(ring) // 8)]:
            ax.plot([x / 1e3, x / 1e3], [y / 1e3, y / 1e3], [lo, hi], color=(0.45, 0.2, 0.7), lw=0.5)


def draw_3d(ax, scenario, routes: dict[str, np.ndarray], grid=None, clip: bool = True) -> None:
    """Terrain surface with the threat spheres and the routes. With `clip` the spheres are cut at the
    flight space's altitude limits (wide maps draw kilometre-sized spheres far above the z axis)."""
    gx, gy, gz = grid or _terrain_grid(scenario, max_cells=120)
    X, Y = np.meshgrid(gx / 1e3, gy / 1e3)
    ax.plot_surface(X, Y, np.where(np.isfinite(gz), gz, np.nan), cmap="terrain", linewidth=0, antialiased=False,
                    alpha=0.8, rstride=1, cstride=1)
    z_lo, z_hi = scenario.space.z_min_m, scenario.space.z_max_m
    u, v = np.mgrid[0:2 * np.pi:20j, 0:np.pi:11j]
    for x, y, z, r in scenario.threats:
        zs = z + r * np.cos(v)
        if clip:
            zs = np.where((zs >= z_lo) & (zs <= z_hi), zs, np.nan)
        ax.plot_wireframe(x / 1e3 + r / 1e3 * np.cos(u) * np.sin(v), y / 1e3 + r / 1e3 * np.sin(u) * np.sin(v), zs,
                          color="red", linewidth=0.3, alpha=0.5)
    _draw_zones_3d(ax, scenario)
    for k, (name, pts) in enumerate(routes.items()):
        ax.plot(pts[:, 0] / 1e3, pts[:, 1] / 1e3, pts[:, 2], "-", color=ROUTE_COLOURS[k % len(ROUTE_COLOURS)],
                lw=2, label=name)
    ax.scatter(*(scenario.start[:2] / 1e3), scenario.start[2], color="k", marker="^", s=40)
    ax.scatter(*(scenario.goal[:2] / 1e3), scenario.goal[2], color="k", marker="*", s=60)
    ax.set_xlabel("x (km)")
    ax.set_ylabel("y (km)")
    ax.set_zlabel("alt AMSL (m)")
    ax.set_zlim(z_lo, z_hi)
    ax.view_init(elev=35, azim=-120)


def _to_frame(scenario, routes_lla: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return {name: scenario.to_local(lla) for name, lla in routes_lla.items()}


def route_figure(scenario, routes_lla: dict[str, np.ndarray], output: str | Path, title: str = "") -> Path:
    """Map beside 3-D view of one or more routes ((N, 3) lat, lon, alt AMSL each) → image file."""
    plt = _agg()
    routes = _to_frame(scenario, routes_lla)
    fig = plt.figure(figsize=(15, 6.5))
    ax1 = fig.add_subplot(1, 2, 1)
    draw_map(ax1, scenario, routes)
    ax2 = fig.add_subplot(1, 2, 2, projection="3d")
    draw_3d(ax2, scenario, routes)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, output)


def _save(fig, output) -> Path:
    return save_figure(fig, output)


def route_html(scenario, routes_lla: dict[str, np.ndarray], output: str | Path, title: str = "") -> Path:
    """An interactive 3-D page (plotly, self-contained: opens offline) of terrain, threats and routes."""
    try:
        import plotly.graph_objects as go
    except ImportError:
        raise MissionPlannerError("--html needs plotly: pip install plotly") from None
    from mission_planner.export.atomic import atomic_write_text

    gx, gy, gz = _terrain_grid(scenario, max_cells=200)
    data = [go.Surface(x=gx / 1e3, y=gy / 1e3, z=gz, colorscale="Earth", showscale=False, opacity=0.9,
                       name="terrain")]
    u, v = np.mgrid[0:2 * np.pi:24j, 0:np.pi:12j]
    for k, (x, y, z, r) in enumerate(scenario.threats):
        data.append(go.Surface(x=x / 1e3 + r / 1e3 * np.cos(u) * np.sin(v),
                               y=y / 1e3 + r / 1e3 * np.sin(u) * np.sin(v), z=z + r * np.cos(v),
                               colorscale=[[0, "red"], [1, "red"]], opacity=0.3, showscale=False,
                               name=scenario.threat_names[k] or f"threat {k + 1}"))
    for k, (name, pts) in enumerate(_to_frame(scenario, routes_lla).items()):
        data.append(go.Scatter3d(x=pts[:, 0] / 1e3, y=pts[:, 1] / 1e3, z=pts[:, 2], mode="lines+markers",
                                 line={"color": ROUTE_COLOURS[k % len(ROUTE_COLOURS)], "width": 6},
                                 marker={"size": 3}, name=name))
    fig = go.Figure(data=data)
    fig.update_layout(title=title, scene={"xaxis_title": "x east (km)", "yaxis_title": "y north (km)",
                                          "zaxis_title": "alt AMSL (m)", "aspectmode": "manual",
                                          "aspectratio": {"x": 1, "y": (gy[-1] - gy[0]) / (gx[-1] - gx[0]),
                                                          "z": 0.35}})
    return atomic_write_text(output, fig.to_html(include_plotlyjs=True, full_html=True))


def save_figure(fig, output: str | Path, dpi: int = 130) -> Path:
    """Write a matplotlib figure atomically at `dpi` (the bench keeps its PNGs small) and close it."""
    import io

    import matplotlib.pyplot as plt

    from mission_planner.export.atomic import atomic_write_bytes

    output = Path(output)
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format=(output.suffix.lstrip(".") or "png").lower(), dpi=dpi)
    except ValueError as exc:
        raise MissionPlannerError(f"{output}: cannot write a picture of this type ({exc})") from None
    finally:
        plt.close(fig)
    atomic_write_bytes(output, buf.getvalue())
    return output


def routes_views_figure(scenario, routes_lla: dict[str, np.ndarray], output: str | Path, title: str = "",
                        dpi: int = 90) -> Path:
    """Contour map and 3-D view with threat spheres of several routes (paper Figs. 6b–c, 9b–c) → image."""
    plt = _agg()
    routes = _to_frame(scenario, routes_lla)
    fig = plt.figure(figsize=(14, 6.2))
    ax1 = fig.add_subplot(1, 2, 1)
    draw_map(ax1, scenario, routes, grid=_terrain_grid(scenario, max_cells=300))
    # Draw in the order added (surface, spheres, routes) so the routes stay visible above the terrain.
    ax2 = fig.add_subplot(1, 2, 2, projection="3d", computed_zorder=False)
    draw_3d(ax2, scenario, routes)
    ax2.legend(fontsize=7, loc="upper left")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, output, dpi=dpi)


def mean_convergence_figure(curves: dict[str, np.ndarray], output: str | Path, title: str = "",
                            dpi: int = 110) -> Path:
    """Mean gbest F per iteration (log scale) for each label, small enough for the docs (Figs. 6a, 9a, 10a, 11)."""
    plt = _agg()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for k, (name, curve) in enumerate(curves.items()):
        ax.plot(np.arange(len(curve)), curve, color=ROUTE_COLOURS[k % len(ROUTE_COLOURS)], lw=1.5, label=name)
    ax.set_xlabel("iteration (0 = initial swarm)")
    ax.set_ylabel("mean gbest F over runs")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    return save_figure(fig, output, dpi=dpi)
