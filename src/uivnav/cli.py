"""The ``uivnav`` command: one subcommand per user task, each a thin call into one module.

Each ``_add_*`` function registers one subcommand; its handler builds a typed config from the
arguments and calls a single entry point. Heavy imports happen inside handlers so ``uivnav
--help`` stays fast and the simulator never pulls in torch.
"""

from __future__ import annotations

import argparse
import sys

from uivnav.errors import UivnavError


def _parse_methods(text: str) -> list[str]:
    return [m.strip() for m in text.split(",") if m.strip()]


# --- sim -------------------------------------------------------------------------------------


def _add_scenarios(sub) -> None:
    p = sub.add_parser("scenarios", help="list the benchmark scenarios (or export one)")
    p.add_argument("--show", metavar="NAME", help="print one scenario's details")
    p.add_argument("--export", metavar="DIR", help="with --show: write it as a site-map file")
    p.set_defaults(func=_cmd_scenarios)


def _cmd_scenarios(args) -> int:
    from uivnav.sim.scenarios import SCENARIOS, scenario
    from uivnav.sim.world import OOI, save_site

    if args.show is None:
        for s in SCENARIOS.values():
            print(f"{s.name:20s} {s.ooi:7s} {s.description}")
        return 0
    site = scenario(args.show)
    print(
        f"{site.name}: {site.width_m:g} m × {site.height_m:g} m at {site.resolution_m} m, "
        f"ooi {site.ooi} ({100 * site.area_share(OOI):.1f}% of the free area), start {site.start}"
    )
    if args.export:
        print(f"wrote {save_site(site, args.export)}")
    return 0


# --- baselines / evaluate --------------------------------------------------------------------


# --- perception ------------------------------------------------------------------------------


# --- label -----------------------------------------------------------------------------------


# --- policy ----------------------------------------------------------------------------------


# --- reproduce -------------------------------------------------------------------------------


# --- deploy ----------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="uivnav", description="Underwater information-driven vision-based navigation."
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, value in sorted(globals().items()):
        if name.startswith("_add_") and callable(value):
            value(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        result = args.func(args)
    except UivnavError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())
