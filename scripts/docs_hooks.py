"""mkdocs hook: the CLI reference page (docs/cli.md) is written from ``uivnav``'s argparse
parser at build time, so it cannot drift from the command: every sub-command with its help,
description and a table of its options and defaults."""

from __future__ import annotations

import argparse

MARKER = "<!-- cli-reference -->"


def _subcommands(parser: argparse.ArgumentParser):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help for a in action._choices_actions}
            for name, sub in action.choices.items():
                yield name, helps.get(name) or "", sub


def _cell(text) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _options(parser: argparse.ArgumentParser) -> list[str]:
    rows = []
    for a in parser._actions:
        if isinstance(a, (argparse._HelpAction, argparse._SubParsersAction)):
            continue
        names = ", ".join(a.option_strings) or str(a.metavar or a.dest)
        if a.option_strings and a.nargs != 0:
            names += f" {a.metavar or a.dest.upper()}"
        flag = f"`{names}`"
        if a.choices is not None and not isinstance(a.choices, dict):
            flag += " (" + ", ".join(f"`{c}`" for c in a.choices) + ")"
        default = "" if a.default in (None, False, argparse.SUPPRESS) else f"`{a.default}`"
        if a.required and a.option_strings:
            default = "required"
        rows.append(f"| {flag} | {_cell(default)} | {_cell(a.help or '')} |")
    if not rows:
        return []
    return ["| option | default | what |", "|---|---|---|", *rows, ""]


def _section(prefix: str, parser: argparse.ArgumentParser, level: int) -> list[str]:
    lines = []
    for name, helptext, sub in _subcommands(parser):
        command = f"{prefix} {name}"
        lines += [f"{'#' * level} `{command}`", "", _cell(helptext), ""]
        if sub.description:
            lines += [sub.description, ""]
        lines += _options(sub)
        lines += _section(command, sub, level + 1)
    return lines


def cli_reference() -> str:
    """The markdown of every ``uivnav`` sub-command."""
    from uivnav.cli import build_parser

    return "\n".join(_section("uivnav", build_parser(), 2)).rstrip() + "\n"


def on_page_markdown(markdown: str, page, **kwargs) -> str:
    if page.file.src_uri == "cli.md":
        return markdown.replace(MARKER, cli_reference())
    return markdown
