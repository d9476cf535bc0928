"""report.md of a benchmark: the command, the headline against BCD beside the paper's, and
per-site tables and figures."""

from __future__ import annotations

from pathlib import Path

# The project's targets for UIVNav's OOI fraction (the paper's average is 1.36× BCD).
TARGETS = {"oyster": {"bcd": 1.5, "bb": 2.0}, "rock": {"bcd": 1.36}}


def _pct(value: float | None) -> str:
    return "–" if value is None else f"{value:.2f}×"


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
            if base not in methods or not methods[base]["ooi_fraction"] > 0:
                cells.append("–")
                continue
            theirs = methods[base]["ooi_fraction"]
            ratio = ours["ooi_fraction"] / theirs
            target = TARGETS.get(kind, {}).get(base)
            mark = "" if target is None else f" {'✓' if ratio >= target else '✗'} (≥ {target:g}×)"
            if target is not None and target * theirs > 1.0:
                mark += f", unreachable: {target:g} × {theirs:.3f} > 1"  # a fraction is ≤ 1
            cells.append(f"{ratio:.2f}×{mark}")
        crashed = round(ours["collisions"] * ours["runs"])
        collisions = f"{crashed}/{ours['runs']}" + (" ✗" if kind and crashed else "")
        gaps = [
            f"{methods[other]['ooi_fraction']:.3f}" if other in methods else "–"
            for other in ("uivnav-gt-ir", "expert")
        ]
        rows.append(
            f"| {name} | {ours['ooi_fraction']:.3f} | {' | '.join(cells)} | {collisions} | "
            f"{round(ours['out_of_site'] * ours['runs'])}/{ours['runs']} | {' | '.join(gaps)} |"
        )
    if not rows:
        return []
    return [
        "## UIVNav per site, against the targets",
        "",
        "uivnav's OOI fraction divided by BCD's and BB's (targets on the oyster sites of the "
        "headline: ≥ 1.5× BCD, ≥ 2× BB; rock sites: ≥ 1.36× BCD; zero collisions on both); "
        "uivnav-gt-ir (ground-truth IR) and expert beside it show what perception errors cost "
        "and what imitation loses.",
        "",
        "| site | uivnav | ÷ BCD | ÷ BB | collisions | left site | uivnav-gt-ir | expert |",
        "|---|---|---|---|---|---|---|---|",
        *rows,
        "",
    ]


def write_report(path: Path, summary: dict, order: list[str], figures: list[str], cfg) -> None:
    """Write the markdown report (``cfg`` is the :class:`BenchmarkConfig`)."""
    from uivnav.evaluate.benchmark import BUDGET_DIAGONALS, PAPER

    budget = (
        f"{cfg.budget_m:g} m on every site"
        if cfg.budget_m is not None
        else f"{BUDGET_DIAGONALS:g} × each site's diagonal"
    )
    lines = [
        "# UIVNav benchmark",
        "",
        f"Command: `{summary['command']}`",
        "",
        f"Methods: {', '.join(order)}. Seeds: {cfg.seeds} per site and method (BCD's seed places "
        f"its lane grid). Distance budget: {budget}; BCD flies its whole plan. Camera "
        f"{cfg.camera_size[0]}×{cfg.camera_size[1]}, usable imaging range "
        f"{cfg.usable_range_m:g} m.",
        "",
        "Metrics: *distance* is the ground track flown; *over OOI* the part of it above OOI "
        'cells; *OOI fraction* their ratio (the paper\'s "percentage of oysters"); *OOI / site '
        "seen* the share of OOI / free cells that entered the camera's view within the usable "
        "range (occlusion ignored).",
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
            "| method | runs | distance (m) | over OOI (m) | OOI fraction | OOI seen | site seen "
            "| collisions | left site | ended by |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for method in order:
            m = site["methods"].get(method)
            if m is None:
                continue
            ended = ", ".join(f"{k} {v}" for k, v in m["terminations"].items())
            lines.append(
                f"| {method} | {m['runs']}"
                f" | {m['path_length_m']:.1f} ± {m['path_length_m_std']:.1f}"
                f" | {m['ooi_distance_m']:.1f} ± {m['ooi_distance_m_std']:.1f}"
                f" | {m['ooi_fraction']:.3f} ± {m['ooi_fraction_std']:.3f}"
                f" | {m['ooi_coverage']:.3f} | {m['site_coverage']:.3f}"
                f" | {m['collisions']:.2f} | {m['out_of_site']:.2f} | {ended} |"
            )
        lines.append("")
        if name in figure_of:
            lines += [f"![{name} trajectories]({figure_of[name]})", ""]
    lines += ["## Distances and OOI fraction", "", "![bars](bars.png)", ""]
    path.write_text("\n".join(lines))
