"""``uivnav``: the explicit list of sub-commands, the top-level help and the error handling.

Each stage's module (``cli/sim.py``, ``cli/perception.py``, …) defines its commands as
:class:`~uivnav.cli.options.Command` values whose options are generated from config
dataclasses; this module lists them in pipeline order, dispatches, and turns every
:class:`~uivnav.errors.UivnavError` into one ``error: …`` line and exit status 2. Heavy
imports happen inside the commands, so ``uivnav --help`` stays fast.
"""

from __future__ import annotations

import os
import sys

from uivnav.cli import bench, deploy, evaluate, label, log, perception, policy, sim
from uivnav.cli.options import Command, parse
from uivnav.errors import UivnavError

# every command, in pipeline order: simulator, perception, labelling, policy, evaluation,
# deployment and its flight logs, speed benchmarks
COMMANDS: tuple[Command, ...] = (
    *sim.COMMANDS,
    *perception.COMMANDS,
    *label.COMMANDS,
    *policy.COMMANDS,
    *evaluate.COMMANDS,
    *deploy.COMMANDS,
    *log.COMMANDS,
    *bench.COMMANDS,
)
BY_NAME = {c.name: c for c in COMMANDS}
# groups: a first word that only has sub-commands ("bench render", "labels stats")
GROUPS = {
    "bench": "speed benchmarks (render, perception, pipeline) as JSON",
    "labels": "inspect a dataset's labels.csv",
    "log": "check a deploy run's MCAP recording; repair one a crash left open",
}
# packages a plain install leaves out, and the extra that brings each (pyproject.toml)
EXTRAS = {"torch": "train", "torchvision": "train", "onnxscript": "train"}


def usage(group: str | None = None) -> str:
    """The help of ``uivnav`` (or of a group such as ``uivnav bench``)."""
    prefix = f"{group} " if group else ""
    names = [c for c in COMMANDS if c.name.startswith(prefix)]
    rows, seen = [], set()
    for c in names:
        head = c.name.split()[0] if group is None else c.name
        if head in GROUPS and group is None:
            if head not in seen:
                rows.append((head, GROUPS[head]))
                seen.add(head)
        else:
            rows.append((c.name, c.help))
    width = max(len(n) for n, _ in rows)
    what = f"uivnav {group}" if group else "uivnav"
    lines = [
        f"usage: {what} COMMAND [OPTIONS]   ({what} COMMAND --help: its options)",
        "",
        GROUPS[group] if group else "Underwater information-driven vision-based navigation.",
        "",
        "commands:",
        *(f"  {n.ljust(width)}  {h}" for n, h in rows),
    ]
    return "\n".join(lines) + "\n"


def find(argv: list[str]) -> tuple[Command | None, str | None, list[str]]:
    """(command, group, its arguments) of ``argv``; a group alone gives (None, group, ...)."""
    if not argv:
        return None, None, []
    if argv[0] in GROUPS:
        if len(argv) > 1 and f"{argv[0]} {argv[1]}" in BY_NAME:
            return BY_NAME[f"{argv[0]} {argv[1]}"], argv[0], argv[2:]
        return None, argv[0], argv[1:]
    command, rest = BY_NAME.get(argv[0]), argv[1:]
    chosen = [v for v in (command.variants if command else ()) if v.name.split()[1] in rest]
    if len(chosen) > 1:
        flags = " or ".join(v.name.split()[1] for v in command.variants)
        raise UivnavError(f"uivnav {command.name}: give one of {flags}, not several")
    if chosen:
        command = chosen[0]
        if "-h" in rest or "--help" in rest:  # its help, also where `--from-video --help`
            rest = ["--help"]  # would leave the flag without its value
        else:
            rest = [t for t in rest if t != command.drop]
    return command, None, rest


def every_command() -> tuple[Command, ...]:
    """Every command and every variant (``dataset --blender``), in order."""
    return tuple(v for c in COMMANDS for v in (c, *c.variants))


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        command, group, rest = find(argv)
    except UivnavError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if command is None:
        if not argv or (group and not rest) or argv[-1] in ("-h", "--help") and len(argv) <= 2:
            print(usage(group), end="")
            return 0
        where = f"uivnav {group}" if group else "uivnav"
        bad = rest[0] if group else argv[0]
        print(f"error: {where}: unknown command {bad!r} (see `{where} --help`)", file=sys.stderr)
        return 2
    try:
        try:
            config = parse(command, rest, ["uivnav", *argv])
        except SystemExit as exc:  # --help
            return int(exc.code or 0)
        result = command.run(config)
        sys.stdout.flush()  # a closed pipe shows here, not at interpreter exit
    except UivnavError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as exc:
        extra = EXTRAS.get((exc.name or "").split(".")[0])
        if extra is None:
            raise
        print(
            f"error: `uivnav {command.name}` needs {exc.name}, which is not installed: "
            f"pip install 'uivnav[{extra}]' (in a clone: pip install -e '.[{extra}]')",
            file=sys.stderr,
        )
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader (`| head`) left: send what is still buffered nowhere (Python's recipe)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1
    return int(result or 0)
