"""PNG pictures of maps and plans (matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from s3d_shared.terrain import TerrainMap


def _draw_map(ax, terrain: TerrainMap):
    """The height map on ``ax`` (terrain colours, at least ±0.3 m of range); returns the image."""
    x0, x1, y0, y1 = terrain.extent
    return ax.imshow(terrain.heights, extent=(x0, x1, y0, y1), origin="upper", cmap="terrain",
                     vmin=min(-0.3, float(terrain.heights.min())), vmax=max(0.3, float(terrain.heights.max())))


def _mark_ends(ax, wps) -> None:
    """Start (star) and goal (cross) of a waypoint list."""
    ax.plot(*wps[0][:2], "k*", ms=12)
    ax.plot(*wps[-1][:2], "kX", ms=10)


def _save(fig, out: str | Path) -> Path:
    """Write ``fig`` to ``out`` (PNG, folders made) and close it."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out


def plot_plans(terrain: TerrainMap, paths: dict[str, list[tuple[float, float, float]]], out: str | Path,
               title: str = "") -> Path:
    """Draw the height map with each named path (waypoints + heading ticks); writes ``out`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    w, h = terrain.size_m
    fig, ax = plt.subplots(figsize=(7, 7 * h / w + 0.6), dpi=110)
    im = _draw_map(ax, terrain)
    fig.colorbar(im, ax=ax, shrink=0.8, label="height [m]")
    colors = ["tab:red", "tab:blue", "tab:orange", "tab:purple", "tab:green"]
    for (name, wps), col in zip(paths.items(), colors):
        if not wps:
            continue
        a = np.asarray(wps)
        ax.plot(a[:, 0], a[:, 1], "-o", color=col, ms=3, lw=1.8, label=name)
        ax.quiver(a[:, 0], a[:, 1], np.cos(a[:, 2]), np.sin(a[:, 2]), color=col, scale=25, width=0.004)
    if paths:
        first = next(iter(paths.values()))
        if first:
            _mark_ends(ax, first)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title or terrain.name)
    ax.legend(loc="upper left", fontsize=8, framealpha=0.8)
    return _save(fig, out)


def plot_front(terrain: TerrainMap, plans: list[tuple[list[tuple[float, float, float]], dict[str, float]]],
               out: str | Path, title: str = "") -> Path:
    """A Pareto front: left, the map with every plan's path; right, energy (J) against time (s) per plan, coloured
    by its predicted success probability. ``plans``: (waypoints, totals) pairs. Writes ``out`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(13, 6), dpi=110)
    _draw_map(ax, terrain)
    cmap = plt.get_cmap("viridis")
    e = np.array([t["energy_j"] for _, t in plans])
    tm = np.array([t["time_s"] for _, t in plans])
    p = np.array([t["success_p"] for _, t in plans])
    for i, (wps, _) in enumerate(plans):
        a = np.asarray(wps)
        ax.plot(a[:, 0], a[:, 1], "-o", color=cmap(p[i]), ms=2.5, lw=1.5)
        ax.annotate(str(i), a[len(a) // 2, :2], fontsize=8, color="k")
    if plans:
        _mark_ends(ax, plans[0][0])
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title or terrain.name)
    sc = bx.scatter(tm, e, c=p, cmap=cmap, vmin=0.0, vmax=1.0, s=60, edgecolors="k")
    for i in range(len(plans)):
        bx.annotate(str(i), (tm[i], e[i]), textcoords="offset points", xytext=(5, 4), fontsize=8)
    fig.colorbar(sc, ax=bx, label="predicted success probability")
    bx.set_xlabel("predicted time [s]")
    bx.set_ylabel("predicted energy [J]")
    bx.set_title(f"{len(plans)} non-dominated plans (energy, time, success)")
    bx.grid(alpha=0.3)
    return _save(fig, out)
