"""report.md of a benchmark: the command, the headline against BCD beside the paper's, and
per-site tables and figures."""

from __future__ import annotations

from pathlib import Path

from uivnav.evaluate.protocol import BUDGET_DIAGONALS, PAPER
from uivnav.sim.metrics import PITCH_FLIP_CLASSES

# The project's targets for UIVNav's OOI fraction (the paper's average is 1.36× BCD).
TARGETS = {"oyster": {"bcd": 1.5, "bb": 2.0}, "rock": {"bcd": 1.36}}


def _pct(value: float | None) -> str:
    return "–" if value is None else f"{value:.2f}×"


def _num(value: float | None, fmt: str = ".3f") -> str:
    """A mean for a table cell: – when no run defines it."""
    return "–" if value is None else format(value, fmt)


def _count(stats: dict, col: str) -> str:
    """An event count as k/n runs (``stats[col]`` is the mean count a run)."""
    return f"{round(stats[col] * stats['runs'])}/{stats['runs']}"


def _reached(stats: dict, col: str) -> str:
    """Mean distance to a share, over the runs that reached it, with how many did (k/n)."""
    if stats[col] is None:
        return f"– (0/{stats['runs']})"
    return f"{stats[col]:.0f} ({stats[f'{col}_n']}/{stats['runs']})"


def _uivnav_section(summary: dict) -> list[str]:
    """Per site: uivnav's OOI fraction against BCD's and BB's with the targets met or not, its
    collisions and site exits, and what perception (vs uivnav-gt-ir) and imitation (vs expert)
    cost. Targets apply to the oyster sites of the headline and to rock sites."""
    rows = []
    for name, site in summary["sites"].items():
        methods = site["methods"]
        if "uivnav" not in methods:
            continue
        ours = methods["uivnav"]
        # the targets' kind of site; the pool and tanks have none
        kind = "oyster" if site["oyster_site"] else "rock" if site["ooi"] == "rock" else ""
        cells = []
        for base in ("bcd", "bb"):
            theirs = methods[base]["ooi_fraction"] if base in methods else None
            if theirs is None or ours["ooi_fraction"] is None or not theirs > 0:
                cells.append("–")
                continue
            ratio = ours["ooi_fraction"] / theirs
            target = TARGETS.get(kind, {}).get(base)
            mark = "" if target is None else f" {'✓' if ratio >= target else '✗'} (≥ {target:g}×)"
            if target is not None and target * theirs > 1.0:
                mark += f", unreachable: {target:g} × {theirs:.3f} > 1"  # a fraction is ≤ 1
            cells.append(f"{ratio:.2f}×{mark}")
        crashed = round(ours["collisions"] * ours["runs"])
        collisions = f"{crashed}/{ours['runs']}" + (" ✗" if kind and crashed else "")
        gaps = [
            _num(methods[other]["ooi_fraction"]) if other in methods else "–"
            for other in ("uivnav-gt-ir", "expert")
        ]
        lost = ours["terminations"].get("lost", 0)
        rows.append(
            f"| {name} | {_num(ours['ooi_fraction'])} | {' | '.join(cells)} | {collisions} | "
            f"{lost}/{ours['runs']} | {_num(ours['ooi_imaged_share'])} | {' | '.join(gaps)} |"
        )
    if not rows:
        return []
    return [
        "## UIVNav per site, against the targets",
        "",
        "uivnav's OOI fraction divided by BCD's and BB's (targets on the oyster sites of the "
        "headline: ≥ 1.5× BCD, ≥ 2× BB; rock sites: ≥ 1.36× BCD; zero collisions on both); "
        "uivnav-gt-ir (ground-truth IR) and expert beside it show what perception errors cost "
        "and what imitation loses. Fractions are means over the runs that did not collide.",
        "",
        "| site | uivnav OOI fraction | ÷ BCD | ÷ BB | collisions (runs) | lost (runs) "
        "| uivnav OOI imaged | uivnav-gt-ir OOI fraction | expert OOI fraction |",
        "|---|---|---|---|---|---|---|---|---|",
        *rows,
        "",
    ]


def _classes_section(summary: dict, order: list[str]) -> list[str]:
    classes = summary.get("classes") or {}
    if not classes:
        return []
    lines = [
        "## Yaw and pitch classes flown",
        "",
        "Over every site and seed, per control period: *±15°* the share flown in pitch class 0 "
        "or 6, *flips* the share of consecutive periods whose pitch classes differ by "
        f"{PITCH_FLIP_CLASSES} or more "
        "(porpoising), *max pitch* the largest body pitch; *from expert's* the total variation "
        "between the method's class histogram and the expert's, per site, averaged (0: the same "
        "histogram, 1: disjoint). metrics.csv has `pitch_extreme_share`, `pitch_flip_share` and "
        "`pitch_max_deg` per run.",
        "",
        "| method | periods | pitch ±15° | flips | max pitch (°) | yaw from expert's "
        "| pitch from expert's |",
        "|---|---|---|---|---|---|---|",
    ]
    for name in (m for m in order if m in classes):
        c = classes[name]
        lines.append(
            f"| {name} | {c['periods']} | {_num(c['pitch_extreme_share'], '.1%')} "
            f"| {_num(c['pitch_flip_share'], '.1%')} | {c['pitch_max_deg']:.0f} "
            f"| {_num(c['yaw_tv_to_expert'], '.2f')} | {_num(c['pitch_tv_to_expert'], '.2f')} |"
        )
    return [*lines, "", "![classes](classes.png)", ""]


def write_report(path: Path, summary: dict, order: list[str], figures: list[str], cfg) -> None:
    """Write the markdown report (``cfg`` is the :class:`BenchmarkConfig`)."""
    budget = (
        f"{cfg.budget_m:g} m on every site"
        if cfg.budget_m is not None
        else f"{BUDGET_DIAGONALS:g} × each site's diagonal (stated per site below)"
    )
    lines = [
        "# UIVNav benchmark",
        "",
        f"Command: `{summary['command']}`",
        "",
        f"Methods: {', '.join(order)}. Seeds: {cfg.seeds} per site and method (BCD's seed places "
        f"its lane grid). Distance budget: {budget}, the same for every method — BCD's plan is "
        "cut at it; `bcd-full`, BCD's whole plan, is a reference row. Leaving the map does not end "
        "a run (the world goes on as sand); a run more than 20 m beyond it ends `lost`. Camera "
        f"{cfg.camera_size[0]}×{cfg.camera_size[1]}, usable imaging range "
        f"{cfg.usable_range_m:g} m.",
        "",
        "Metrics: *distance* is the ground track flown; *over OOI* the part of it above OOI "
        "cells; *OOI fraction* = over OOI / max(distance, budget) (the paper's \"percentage of "
        'oysters", never inflated by a short flight; empty for a run that collided, and averaged '
        "over the runs that did not); *OOI imaged* the share of the site's distinct OOI area that "
        "entered the camera's view within the usable range, occlusion by obstacles respected; "
        "*to 80%* the distance flown when 80% was first imaged (mean over the runs that reached "
        "it, with how many did); *outside* the distance flown beyond the map.",
        "",
    ]
    headline = summary.get("headline") or {}
    if headline:
        sites = next(iter(headline.values()))["sites"]
        lines += [
            f"## Against BCD on the oyster sites ({', '.join(sites)})",
            "",
            "Per site the method's mean divided by BCD's, then averaged over the sites.",
            "",
            "| method | OOI fraction ÷ BCD | OOI distance ÷ BCD | distance ÷ BCD |",
            "|---|---|---|---|",
        ]
        for name, h in headline.items():
            lines.append(
                f"| {name} | {_pct(h['ooi_fraction_vs_bcd'])} | "
                f"{_pct(h['ooi_distance_vs_bcd'])} | {_pct(h['path_length_vs_bcd'])} |"
            )
        lines += [
            f"| *uivnav, paper (OysterSim)* | *{PAPER['ooi_fraction_vs_bcd']:.2f}×* | "
            f"*{PAPER['ooi_distance_vs_bcd']:.2f}× (−29%)* | "
            f"*{PAPER['path_length_vs_bcd']:.2f}× (−70%)* |",
            "",
        ]
    lines += _uivnav_section(summary)
    lines += ["## Per site", ""]
    figure_of = {f.removeprefix("trajectories_").removesuffix(".png"): f for f in figures}
    for name, site in summary["sites"].items():
        lines += [
            f"### {name}",
            "",
            f"{site['ooi']} site, {site['size_m'][0]:g} m × {site['size_m'][1]:g} m, OOI "
            f"{site['ooi_area_share']:.1%} of the free area, budget {site['budget_m']:.0f} m.",
            "",
            "| method | distance (m) | over OOI (m) | OOI fraction | OOI imaged | to 50% (m) "
            "| to 80% (m) | to 90% (m) | outside (m) | collisions (runs) | ended by (runs) |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for method in order:
            m = site["methods"].get(method)
            if m is None:
                continue
            ended = ", ".join(f"{k} {v}" for k, v in m["terminations"].items())
            fraction = (
                "–"
                if m["ooi_fraction"] is None
                else f"{m['ooi_fraction']:.3f} ± {m['ooi_fraction_std']:.3f}"
            )
            lines.append(
                f"| {method}"
                f" | {m['path_length_m']:.1f} ± {m['path_length_m_std']:.1f}"
                f" | {m['ooi_distance_m']:.1f} ± {m['ooi_distance_m_std']:.1f}"
                f" | {fraction} | {_num(m['ooi_imaged_share'])}"
                f" | {_reached(m, 'distance_to_50_m')} | {_reached(m, 'distance_to_80_m')}"
                f" | {_reached(m, 'distance_to_90_m')} | {m['outside_m']:.1f}"
                f" | {_count(m, 'collisions')} | {ended} |"
            )
        lines.append("")
        if name in figure_of:
            lines += [f"![{name} trajectories]({figure_of[name]})", ""]
    lines += [
        "## Distances, OOI fraction and OOI imaged",
        "",
        "![bars](bars.png)",
        "",
        "## Coverage curves",
        "",
        "![coverage](coverage.png)",
        "",
    ]
    lines += _classes_section(summary, order)
    path.write_text("\n".join(lines))
