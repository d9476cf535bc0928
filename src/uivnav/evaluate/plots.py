"""Benchmark figures: trajectories over the top-down map (the paper's Fig. 4), bar charts of
distance travelled, distance over OOI and OOI fraction per method (the paper's Fig. 5) and
coverage curves (OOI imaged share against distance flown) and each method's yaw and pitch
class histograms. Every figure names its budget and carries its own keys, so it reads without the
report."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from uivnav.sim.world import OBSTACLE, OOI, SiteMap

METHOD_COLOURS = {
    "bcd": "#1f77b4",
    "bb": "#ff7f0e",
    "expert": "#2ca02c",
    "uivnav": "#d62728",
    "uivnav-gt-ir": "#9467bd",
    "bcd-full": "#aec7e8",
    "uivnav-paper": "#ff9896",
    "uivnav-area": "#17becf",
}
_SPARE = ("#8c564b", "#e377c2", "#7f7f7f", "#bcbd22")
_ENDED_BADLY = ("collision", "lost")
REFERENCE_METHODS = ("bcd-full",)  # not held to the budget: drawn dashed
# The top-down map's colours for the class key (the flat fallback map uses them too).
MAP_KEY = {"sand": (222, 205, 160), "oyster": (112, 92, 72), "rock": (92, 98, 104)}
OBSTACLE_COLOUR = (150, 42, 30)


def method_colour(name: str, order: list[str]) -> str:
    if name in METHOD_COLOURS:
        return METHOD_COLOURS[name]
    return _SPARE[order.index(name) % len(_SPARE)] if name in order else _SPARE[0]


def site_image(site: SiteMap) -> np.ndarray:
    """The renderer's top-down map, or a flat class-colour map when it is unavailable."""
    try:
        from uivnav.sim.render import topdown_image
    except ImportError:
        img = np.full(site.classes.shape + (3,), MAP_KEY["sand"], np.uint8)
        img[site.classes == OOI] = MAP_KEY[site.ooi]
        img[site.classes == OBSTACLE] = OBSTACLE_COLOUR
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


def map_key(ooi: str) -> list:
    """Legend handles for the map's classes and the trajectory markers."""

    def rgb(c):
        return tuple(v / 255 for v in c)

    return [
        Patch(color=rgb(MAP_KEY["sand"]), label="sand"),
        Patch(color=rgb(MAP_KEY[ooi]), label=f"OOI ({ooi})"),
        Patch(color=rgb(OBSTACLE_COLOUR), label="obstacle"),
        Line2D([], [], ls="", marker="*", color="yellow", mec="black", ms=11, label="start"),
        Line2D([], [], ls="", marker="o", color="grey", mec="white", ms=7, label="end"),
        Line2D(
            [], [], ls="", marker="X", color="grey", mec="white", ms=8, label="collision / lost"
        ),
    ]


def _budget_text(site_summary: dict) -> str:
    return f"budget {site_summary['budget_m']:.0f} m"


def plot_trajectories(site: SiteMap, flown: dict, site_summary: dict, path: Path) -> None:
    """One site: each method's first-seed trajectory over the map, that run's metrics in the
    legend."""
    order = list(flown)
    labels = {}
    for name in order:
        m = flown[name]["row"]
        fraction = "collided" if m["ooi_fraction"] is None else f"{m['ooi_fraction']:.0%}"
        imaged = m["ooi_imaged_share"]
        imaged = "" if imaged is None else f", OOI imaged {imaged:.0%}"
        labels[name] = (
            f"{name} (seed {m['seed']}): {m['path_length_m']:.0f} m, OOI fraction {fraction}"
            f"{imaged}, ended by {m['termination']}"
        )
    width = 9.0
    fig = Figure(figsize=(width, width * site.height_m / site.width_m + 1.4))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    _draw_site(ax, site, flown, order, labels)
    share = site_summary["ooi_area_share"]
    ax.set_title(
        f"{site.name} ({site.ooi}, {share:.0%} of the free area is OOI, "
        f"{_budget_text(site_summary)}): first-seed trajectories",
        fontsize=9,
    )
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=1, fontsize=8, frameon=False)
    fig.legend(handles=map_key(site.ooi), loc="upper right", fontsize=7, ncol=6, frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def plot_trajectory_grid(
    sites: list[SiteMap], first: dict, order: list[str], path: Path, summary: dict
) -> None:
    """All sites side by side, each with every method's first-seed trajectory."""
    cols = min(3, len(sites))
    rows = math.ceil(len(sites) / cols)
    fig = Figure(figsize=(5.2 * cols, 3.9 * rows + 0.6))
    FigureCanvasAgg(fig)
    for i, site in enumerate(sites):
        ax = fig.add_subplot(rows, cols, i + 1)
        flown = {m: first[(site.name, m)] for m in order if (site.name, m) in first}
        _draw_site(ax, site, flown, order, None)
        ax.set_title(f"{site.name} ({_budget_text(summary['sites'][site.name])})", fontsize=10)
        ax.set_xlabel("x east (m)", fontsize=7)
        ax.set_ylabel("y north (m)", fontsize=7)
        ax.tick_params(labelsize=7)
    handles = [Line2D([], [], color=method_colour(m, order), lw=2, label=m) for m in order]
    keys = map_key("oyster")[:1] + map_key("oyster")[1:2] + map_key("rock")[1:]
    fig.legend(
        handles=handles + keys,
        loc="lower center",
        ncol=min(8, len(handles) + len(keys)),
        fontsize=8,
        frameon=False,
    )
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    fig.savefig(path, dpi=90)


def plot_bars(summary: dict, order: list[str], path: Path) -> None:
    """Distance travelled, distance over OOI, OOI fraction and OOI imaged share per site and
    method (mean ± std over seeds); a red ✕ with its count marks a site where runs collided."""
    sites = list(summary["sites"])
    panels = (
        ("path_length_m", "distance travelled (m)"),
        ("ooi_distance_m", "distance over OOI (m)"),
        ("ooi_fraction", "OOI fraction (over the budget)"),
        ("ooi_imaged_share", "OOI imaged share"),
    )
    fig = Figure(figsize=(max(10.0, 1.2 * len(sites) * 4), 4.2))
    FigureCanvasAgg(fig)
    width = 0.8 / max(len(order), 1)
    x = np.arange(len(sites))
    budgets = sorted({round(summary["sites"][s]["budget_m"]) for s in sites})
    for k, (col, title) in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), k + 1)
        top = 0.0
        for j, name in enumerate(order):
            stats = [summary["sites"][s]["methods"].get(name) for s in sites]
            mean = np.array([st[col] if st and st[col] is not None else np.nan for st in stats])
            std = np.array([st[f"{col}_std"] or 0.0 if st else 0.0 for st in stats])
            xs = x + (j - (len(order) - 1) / 2) * width
            ax.bar(
                xs, mean, width, yerr=std, color=method_colour(name, order), label=name, capsize=2
            )
            top = max(top, float(np.nanmax(np.append(mean + std, 0.0))))
            for xi, st, top_i in zip(xs, stats, np.nan_to_num(mean + std), strict=True):
                crashed = round(st["collisions"] * st["runs"]) if st else 0
                if crashed:
                    ax.annotate(
                        f"✕{crashed}",
                        (xi, top_i),
                        xytext=(0, 2),
                        textcoords="offset points",
                        ha="center",
                        va="bottom",
                        color="red",
                        fontsize=7,
                        fontweight="bold",
                        bbox={"boxstyle": "round,pad=0.1", "fc": "white", "ec": "none"},
                    )
        ax.set_xticks(x)
        ax.set_xticklabels(sites, rotation=30, ha="right", fontsize=8)
        ax.set_title(title, fontsize=10)
        ax.set_ylabel(title, fontsize=8)
        if col in ("ooi_fraction", "ooi_imaged_share"):
            ax.set_ylim(0, 1.05)
    handles = [Patch(color=method_colour(m, order), label=m) for m in order]
    handles.append(Line2D([], [], ls="", marker="$✕$", color="red", label="✕n: n runs collided"))
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8, frameon=False)
    fig.suptitle(
        f"Per site and method, mean ± std over seeds; budget {', '.join(map(str, budgets))} m",
        fontsize=10,
    )
    fig.tight_layout(rect=(0, 0.08, 1, 0.95))
    fig.savefig(path, dpi=100)


def plot_coverage(summary: dict, results: list[dict], order: list[str], path: Path) -> None:
    """Per site, OOI imaged share against distance flown for every method: the mean over seeds
    (a run that ended early holds its last share) and the band from the lowest to the highest
    seed; the budget is drawn as a dashed line."""
    sites = [s for s, e in summary["sites"].items() if e["methods"] and _has_ooi(results, s)]
    if not sites:
        return
    cols = min(3, len(sites))
    rows = math.ceil(len(sites) / cols)
    fig = Figure(figsize=(5.0 * cols, 3.6 * rows + 0.7))
    FigureCanvasAgg(fig)
    for i, site in enumerate(sites):
        ax = fig.add_subplot(rows, cols, i + 1)
        budget = summary["sites"][site]["budget_m"]
        longest = budget
        for name in order:
            curves = [
                r["curve"]
                for r in results
                if r["row"]["site"] == site and r["row"]["method"] == name
            ]
            if not curves:
                continue
            end = max(float(c[-1, 0]) for c in curves if len(c))
            longest = max(longest, end)
            grid = np.linspace(0.0, end, 200)
            shares = np.array([_share_at(c, grid) for c in curves])
            colour = method_colour(name, order)
            style = "--" if name in REFERENCE_METHODS else "-"
            ax.plot(grid, shares.mean(axis=0), style, color=colour, lw=1.6, label=name)
            if len(curves) > 1:
                ax.fill_between(
                    grid, shares.min(axis=0), shares.max(axis=0), color=colour, alpha=0.15
                )
        ax.axvline(budget, color="black", ls="--", lw=0.8)
        ax.set_xlim(0, longest)
        ax.set_ylim(0, 1.02)
        ax.set_title(f"{site} (budget {budget:.0f} m)", fontsize=10)
        ax.set_xlabel("distance flown (m)", fontsize=8)
        ax.set_ylabel("OOI imaged share", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    handles = [
        Line2D([], [], ls="--" if m in REFERENCE_METHODS else "-", color=method_colour(m, order),
               lw=2, label=m)
        for m in order
    ]  # fmt: skip
    handles.append(Line2D([], [], color="black", ls="--", lw=0.8, label="budget"))
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8, frameon=False)
    fig.suptitle(
        "Distinct OOI imaged (occlusion respected, within 10 m) against distance flown: "
        "mean over seeds, band = lowest to highest seed",
        fontsize=10,
    )
    fig.tight_layout(rect=(0, 0.06, 1, 0.95))
    fig.savefig(path, dpi=90)


def plot_class_histograms(summary: dict, order: list[str], actions, path: Path) -> None:
    """Per method (rows), the share of control periods flown in each yaw and pitch class over
    every run (``summary["classes"]``), with the pitch-flip share and the distance from the
    expert's histogram: a policy that imitates its teacher has the expert's histograms; a
    porpoising one piles on the ±15° pitch classes."""
    from uivnav.actions import N_CLASSES
    from uivnav.sim.metrics import PITCH_FLIP_CLASSES

    classes = summary.get("classes") or {}
    methods = [m for m in order if m in classes]
    if not methods:
        return
    budgets = sorted({round(e["budget_m"]) for e in summary["sites"].values()})
    fig = Figure(figsize=(9.0, 1.55 * len(methods) + 1.2))
    FigureCanvasAgg(fig)
    labels = {"yaw": actions.yaw_labels(), "pitch": actions.pitch_labels()}
    for i, name in enumerate(methods):
        entry = classes[name]
        for j, axis in enumerate(("yaw", "pitch")):
            ax = fig.add_subplot(len(methods), 2, 2 * i + j + 1)
            ax.bar(np.arange(N_CLASSES), entry[axis], color=method_colour(name, order))
            ax.set_ylim(0, 1.0)
            ax.set_xticks(np.arange(N_CLASSES))
            last = i == len(methods) - 1
            ax.set_xticklabels(labels[axis] if last else [], fontsize=7, rotation=30 if last else 0)
            ax.tick_params(axis="y", labelsize=7)
            ax.grid(axis="y", alpha=0.3)
            title = f"{name}: {axis} ({entry['periods']} periods)"
            if axis == "pitch" and entry["pitch_flip_share"] is not None:
                title += f", flips {entry['pitch_flip_share']:.0%}"
            tv = entry[f"{axis}_tv_to_expert"]
            if tv is not None and name != "expert":
                title += f", {tv:.2f} from expert's"
            ax.set_title(title, fontsize=8)
            if j == 0:
                ax.set_ylabel("share of periods", fontsize=7)
    fig.suptitle(
        "Yaw and pitch classes flown per control period (every site and seed; budget "
        f"{', '.join(map(str, budgets))} m)\nflips: consecutive periods "
        f"≥ {PITCH_FLIP_CLASSES} pitch classes apart; from expert's: total variation to the "
        "expert's histogram, per site",
        fontsize=8,
    )
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    fig.savefig(path, dpi=90)


def _has_ooi(results: list[dict], site: str) -> bool:
    return any(
        r["row"]["site"] == site and r["row"]["ooi_imaged_share"] is not None for r in results
    )


def _share_at(curve: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """A run's imaged share at each distance of ``grid`` (a step function held past its end)."""
    idx = np.searchsorted(curve[:, 0], grid, side="right") - 1
    return np.where(idx >= 0, curve[np.maximum(idx, 0), 1], 0.0)
