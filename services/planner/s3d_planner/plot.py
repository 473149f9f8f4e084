"""PNG pictures of maps and plans (matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from s3d_shared.terrain import TerrainMap


def plot_plans(terrain: TerrainMap, paths: dict[str, list[tuple[float, float, float]]], out: str | Path,
               title: str = "") -> Path:
    """Draw the height map with each named path (waypoints + heading ticks); writes ``out`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x0, x1, y0, y1 = terrain.extent
    w, h = terrain.size_m
    fig, ax = plt.subplots(figsize=(7, 7 * h / w + 0.6), dpi=110)
    im = ax.imshow(terrain.heights, extent=(x0, x1, y0, y1), origin="upper", cmap="terrain",
                   vmin=min(-0.3, float(terrain.heights.min())), vmax=max(0.3, float(terrain.heights.max())))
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
            ax.plot(*first[0][:2], "k*", ms=12)
            ax.plot(*first[-1][:2], "kX", ms=10)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title or terrain.name)
    ax.legend(loc="upper left", fontsize=8, framealpha=0.8)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
