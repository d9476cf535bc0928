"""The README stays a newcomer's page, its links and the docs site's pages exist, nothing cites
the design contract outside the repository, and the CLI reference covers every option."""

import importlib.util
import re
from pathlib import Path

import yaml

ROOT = Path(__file__).parents[1]
README = (ROOT / "README.md").read_text()


def _hooks():
    spec = importlib.util.spec_from_file_location("docs_hooks", ROOT / "scripts" / "docs_hooks.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_readme_is_short_and_starts_with_the_two_commands():
    assert len(README.splitlines()) <= 150
    blocks = re.findall(r"```bash\n(.*?)```", README, re.S)
    assert blocks[:2] == [
        "python3 -m venv .venv && .venv/bin/pip install -e . && .venv/bin/uivnav benchmark\n",
        "bash scripts/test.sh\n",
    ]
    sections = re.findall(r"^## (.+)$", README, re.M)
    assert sections.count("Results") == 1
    results = README.split("## Results", 1)[1].split("\n## ", 1)[0]
    assert "| **uivnav**" in results and "`uivnav benchmark`" in results


def test_readme_links_resolve():
    for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", README):
        if not target.startswith(("http://", "https://")):
            assert (ROOT / target).exists(), target


def test_nothing_cites_the_design_contract_outside_the_repository():
    texts = [README] + [p.read_text() for p in (ROOT / "src").rglob("*.py")]
    texts += [p.read_text() for p in (ROOT / "docs").rglob("*.md")]
    assert not [t for t in texts if "../shared" in t or "shared/DESIGN" in t]
    assert (ROOT / "docs" / "design.md").is_file()


def _nav_pages(nav):
    for entry in nav:
        for value in entry.values():
            yield from _nav_pages(value) if isinstance(value, list) else [value]


def test_every_page_of_the_site_exists():
    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text())
    pages = list(_nav_pages(config["nav"]))
    assert {"design.md", "cli.md", "deployment.md", "performance.md"} <= set(pages)
    assert [p for p in pages if not (ROOT / "docs" / p).is_file()] == []
    assert all((ROOT / hook).is_file() for hook in config["hooks"])


def test_cli_reference_covers_every_command_and_option():
    from uivnav.cli.main import every_command
    from uivnav.cli.options import options

    hooks = _hooks()
    assert hooks.MARKER in (ROOT / "docs" / "cli.md").read_text()
    text = hooks.cli_reference()
    for command in every_command():
        section = text.split(f"`uivnav {command.name}`\n", 1)
        assert len(section) == 2, command.name
        body = section[1].split("\n#", 1)[0]
        for option in options(command):
            for flag in option.flags:
                assert flag in body, f"{command.name} {flag}"


def test_the_hook_fills_only_the_cli_page():
    hooks = _hooks()

    class Page:
        def __init__(self, uri):
            self.file = type("F", (), {"src_uri": uri})()

    assert "## `uivnav benchmark`" in hooks.on_page_markdown(hooks.MARKER, Page("cli.md"))
    assert hooks.on_page_markdown(hooks.MARKER, Page("index.md")) == hooks.MARKER
