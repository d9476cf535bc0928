"""Benchmark figures: trajectories over the top-down map (the paper's Fig. 4) and bar charts of
distance travelled, distance over OOI and OOI fraction per method (the paper's Fig. 5)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from uivnav.sim.world import OBSTACLE, OOI, SiteMap

METHOD_COLOURS = {
    "bcd": "#1f77b4",
    "bb": "#ff7f0e",
    "expert": "#2ca02c",
    "uivnav": "#d62728",
    "uivnav-gt-ir": "#9467bd",
}
_SPARE = ("#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")
_ENDED_BADLY = ("collision", "out_of_site")


def method_colour(name: str, order: list[str]) -> str:
    if name in METHOD_COLOURS:
        return METHOD_COLOURS[name]
    return _SPARE[order.index(name) % len(_SPARE)] if name in order else _SPARE[0]


def site_image(site: SiteMap) -> np.ndarray:
    """The renderer's top-down map, or a flat class-colour map when it is unavailable."""
    try:
        from uivnav.sim.render import topdown_image
    except ImportError:
        img = np.full(site.classes.shape + (3,), (222, 205, 160), np.uint8)
        img[site.classes == OOI] = (112, 92, 72) if site.ooi == "oyster" else (92, 98, 104)
        img[site.classes == OBSTACLE] = (150, 42, 30)
        return img
    return topdown_image(site, scale=1)


def _draw_site(ax, site: SiteMap, flown: dict, order: list[str], labels: dict | None) -> None:
    ax.imshow(site_image(site), extent=(0, site.width_m, 0, site.height_m), interpolation="nearest")
    s = site.start
    for name in order:
        if name not in flown:
            continue
        run = flown[name]
        xy = run["path"][:, :2]
        colour = method_colour(name, order)
        label = labels.get(name, name) if labels else name
        ax.plot(xy[:, 0], xy[:, 1], "-", color=colour, lw=1.3, alpha=0.9, label=label)
        ended = run["row"]["termination"]
        marker = "X" if ended in _ENDED_BADLY else "o"
        ax.plot(*xy[-1], marker, color=colour, ms=7, mec="white", mew=0.8)
    ax.plot(s.x_m, s.y_m, "*", color="yellow", ms=13, mec="black", mew=0.8)
    ax.set_xlim(0, site.width_m)
    ax.set_ylim(0, site.height_m)
    ax.set_aspect("equal")


def plot_trajectories(site: SiteMap, flown: dict, site_summary: dict, path: Path) -> None:
    """One site: each method's first-seed trajectory over the map, that run's metrics in the
    legend."""
    order = list(flown)
    labels = {}
    for name in order:
        m = flown[name]["row"]
        labels[name] = (
            f"{name} (seed {m['seed']}): {m['path_length_m']:.0f} m, {m['ooi_fraction']:.0%} over "
            f"OOI, site seen {m['site_coverage']:.0%}, ended by {m['termination']}"
        )
    width = 9.0
    fig = Figure(figsize=(width, width * site.height_m / site.width_m + 1.4))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    _draw_site(ax, site, flown, order, labels)
    share = site_summary["ooi_area_share"]
    ax.set_title(
        f"{site.name} ({site.ooi}, {share:.0%} of the free area is OOI): first-seed trajectories "
        "(★ start, ● end, ✕ collision / left site)",
        fontsize=9,
    )
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=1, fontsize=8, frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def plot_trajectory_grid(sites: list[SiteMap], first: dict, order: list[str], path: Path) -> None:
    """All sites side by side, each with every method's first-seed trajectory."""
    cols = min(3, len(sites))
    rows = math.ceil(len(sites) / cols)
    fig = Figure(figsize=(5.2 * cols, 3.9 * rows + 0.6))
    FigureCanvasAgg(fig)
    for i, site in enumerate(sites):
        ax = fig.add_subplot(rows, cols, i + 1)
        flown = {m: first[(site.name, m)] for m in order if (site.name, m) in first}
        _draw_site(ax, site, flown, order, None)
        ax.set_title(site.name, fontsize=10)
        ax.tick_params(labelsize=7)
    handles = [fig.axes[0].plot([], [], "-", color=method_colour(m, order), lw=2)[0] for m in order]
    fig.legend(handles, order, loc="lower center", ncol=len(order), frameon=False)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    fig.savefig(path, dpi=90)


def plot_bars(summary: dict, order: list[str], path: Path) -> None:
    """Distance travelled, distance over OOI and OOI fraction per site and method (mean ± std)."""
    sites = list(summary["sites"])
    panels = (
        ("path_length_m", "distance travelled (m)"),
        ("ooi_distance_m", "distance over OOI (m)"),
        ("ooi_fraction", "OOI fraction of the path"),
    )
    fig = Figure(figsize=(max(8.0, 1.3 * len(sites) * 3), 3.6))
    FigureCanvasAgg(fig)
    width = 0.8 / max(len(order), 1)
    x = np.arange(len(sites))
    for k, (col, title) in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), k + 1)
        for j, name in enumerate(order):
            stats = [summary["sites"][s]["methods"].get(name) for s in sites]
            mean = [st[col] if st else np.nan for st in stats]
            std = [st[f"{col}_std"] if st else 0.0 for st in stats]
            ax.bar(
                x + (j - (len(order) - 1) / 2) * width,
                mean,
                width,
                yerr=std,
                color=method_colour(name, order),
                label=name,
                capsize=2,
            )
        ax.set_xticks(x)
        ax.set_xticklabels(sites, rotation=30, ha="right", fontsize=8)
        ax.set_title(title, fontsize=10)
        if col == "ooi_fraction":
            ax.set_ylim(0, 1)
    fig.axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
