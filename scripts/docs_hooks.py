"""mkdocs hook: the CLI reference page (docs/cli.md) is written from ``uivnav``'s own command
list at build time, so it cannot drift from the command: every sub-command with its help,
description and a table of its options (generated from the config dataclasses), defaults and
help text."""

from __future__ import annotations

MARKER = "<!-- cli-reference -->"


def _cell(text) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _default(value) -> str:
    if value is None or value == () or value == "":
        return ""
    if value == "(required)":
        return "required"
    if isinstance(value, tuple):
        value = " ".join(str(v) for v in value)
    return f"`{value}`"


def _options(command) -> list[str]:
    from uivnav.cli.options import options

    rows = []
    for o in options(command):
        names = ", ".join(o.flags) if o.flags else o.metavar
        if o.flags and len(o.flags) == 1:
            names += f" {o.metavar}"
        rows.append(f"| `{names}` | {_cell(_default(o.default))} | {_cell(o.help)} |")
    if not rows:
        return []
    return ["| option | default | what |", "|---|---|---|", *rows, ""]


def cli_reference() -> str:
    """The markdown of every ``uivnav`` sub-command."""
    from uivnav.cli.main import GROUPS, every_command

    lines, groups = [], set()
    for command in every_command():
        head = command.name.split()[0]
        if head in GROUPS and head not in groups:
            groups.add(head)
            lines += [f"## `uivnav {head}`", "", _cell(GROUPS[head]), ""]
        level = "###" if head in GROUPS or " --" in command.name else "##"
        lines += [f"{level} `uivnav {command.name}`", "", _cell(command.help), ""]
        if command.description and command.description != command.help:
            lines += [command.description, ""]
        lines += _options(command)
    return "\n".join(lines).rstrip() + "\n"


def on_page_markdown(markdown: str, page, **kwargs) -> str:
    if page.file.src_uri == "cli.md":
        return markdown.replace(MARKER, cli_reference())
    return markdown
