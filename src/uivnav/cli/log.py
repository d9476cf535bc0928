"""Flight-log commands: ``log check`` (what a deploy recording holds, whether it was closed;
``--repair`` closes one a crash left open)."""

from __future__ import annotations

from dataclasses import dataclass

from uivnav.cli.options import Command, Opt


@dataclass(frozen=True)
class CheckArgs:
    """``uivnav log check RUN.mcap``."""

    recording: str  # the MCAP file of a deploy run
    repair: bool = False  # rewrite a file that was not closed into a clean one, atomically
    json: bool = False  # print the report as JSON instead of text


def _check(args: CheckArgs) -> int:
    import json

    from uivnav.deploy.recording import check_recording, format_check, repair_recording

    report = (repair_recording if args.repair else check_recording)(args.recording)
    print(json.dumps(report, indent=2) if args.json else format_check(report))
    return 0


COMMANDS = (
    Command(
        "log check",
        "what a deploy recording holds, whether it was closed; --repair closes a torn one",
        lambda: CheckArgs,
        _check,
        description="Channels and message counts, ticks, first and last time, events "
        "(failsafes), and whether the MCAP was closed cleanly or a crash left it without a "
        "summary (and with a torn tail). --repair rewrites such a file with every whole message "
        "and a summary and footer (a temporary file beside, renamed over it); a file a deploy "
        "run is still recording is left alone. Example: uivnav log check run.mcap --repair",
        options=lambda: {CheckArgs: {"recording": Opt(positional=True, metavar="RUN.mcap")}},
    ),
)
