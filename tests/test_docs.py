"""The documentation covers the command line (the sqlite-utils habit): every command and
sub-command of `doorqual --help`, and every option of each, appears in README.md or a page of
docs/. A new option fails here until it is documented.

The commands and options are read from the argparse parser itself (`app.cli.build_parser()`),
so this test needs no list of its own.
"""
from __future__ import annotations

import argparse
import re
from pathlib import Path

import pytest

from app.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
# Every page a reader is sent to from the README, checked for dead links and private references.
PAGES = [*DOCS, ROOT / "bench" / "README.md"]
# Options every command has (app.cli's `common` parent and argparse's help): documented once,
# not in each command's own lines.
SHARED_OPTIONS = {"-h", "--help", "--data", "--json"}


def commands() -> list[tuple[tuple[str, ...], argparse.ArgumentParser]]:
    """(path, parser) for `doorqual` and every command and sub-command under it."""
    found = []

    def walk(path: tuple[str, ...], parser: argparse.ArgumentParser) -> None:
        found.append((path, parser))
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    walk(path + (name,), sub)

    walk((), build_parser())
    return found


def options(parser: argparse.ArgumentParser) -> list[str]:
    return [flag for action in parser._actions for flag in action.option_strings]


def documentation() -> str:
    return "\n".join(page.read_text(encoding="utf-8") for page in DOCS)


def blocks() -> list[str]:
    """The documentation cut at blank lines: a paragraph, a table or a piece of a code block."""
    return [b for page in DOCS for b in re.split(r"\n[ \t]*\n", page.read_text(encoding="utf-8"))]


def phrase(path: tuple[str, ...]) -> re.Pattern:
    """`doorqual jobs settings` as written in the docs (any spacing, not a longer name)."""
    return re.compile(r"\bdoorqual\s+" + r"\s+".join(map(re.escape, path)) + r"(?![\w-])")


def flag(option: str) -> re.Pattern:
    return re.compile(r"(?<![\w-])" + re.escape(option) + r"(?![\w-])")


COMMANDS = [path for path, _ in commands() if path]
OPTIONS = sorted({(path, option) for path, parser in commands() if path
                  for option in options(parser) if option not in SHARED_OPTIONS})


def test_the_parser_has_the_commands_this_test_walks():
    # Guards the walk itself: sub-commands two levels down are found.
    assert {("import",), ("env", "create"), ("jobs", "settings"), ("token", "revoke")} <= set(COMMANDS)


@pytest.mark.parametrize("path", COMMANDS, ids=" ".join)
def test_every_command_is_documented(path):
    assert phrase(path).search(documentation()), (
        f"`doorqual {' '.join(path)}` appears in neither README.md nor docs/*.md: add it to "
        "docs/commands.md")


@pytest.mark.parametrize("path,option", OPTIONS, ids=lambda v: " ".join(v) if isinstance(v, tuple) else v)
def test_every_option_is_documented_with_its_command(path, option):
    """The option is written in a paragraph or code lines that name its command, as
    the command reference (docs/commands.md) lists each command with all its options."""
    command = phrase(path)
    assert any(command.search(block) and flag(option).search(block) for block in blocks()), (
        f"`doorqual {' '.join(path)} {option}` is not documented: list {option} beside "
        f"`doorqual {' '.join(path)}` in docs/commands.md (and say what it does "
        "there or in docs/)")


def test_options_every_command_has_are_documented():
    text = documentation()
    shared = sorted({o for _, parser in commands() for o in options(parser)} & SHARED_OPTIONS)
    assert shared, "the parser no longer gives commands --data / --json / --help"
    for option in shared:
        assert flag(option).search(text), f"{option} is not documented"
    # --data goes before the command's name as well as after it (as `git -C`).
    assert re.search(r"\bdoorqual --data\b", text), "`doorqual --data DIR COMMAND` is not documented"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_pages_link_only_to_files_that_exist(page):
    text = page.read_text(encoding="utf-8")
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue
        assert (page.parent / target.split("#")[0]).exists(), f"{page.name} links to missing {target}"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_pages_state_rules_instead_of_pointing_outside_the_repository(page):
    """No page sends the reader to a document that is not in the repository (`../shared/`,
    DESIGN.md) or to an issue by number: it states the rule, or links a page under docs/."""
    text = page.read_text(encoding="utf-8")
    assert "../shared" not in text, f"{page.name} points to ../shared/"
    assert "DESIGN.md" not in text, f"{page.name} points to DESIGN.md, which is not in the repository"
    issue = re.search(r"\bissues?\s*#?\d+|(?<![\w&/])#\d+\b", text, re.IGNORECASE)
    assert issue is None, f"{page.name} points to an issue by number: {issue.group(0)!r}"


def named_interfaces() -> list[str]:
    """The dotted names docs/internal-interfaces.md gives with their package: `models.protocol.fine_tune(`."""
    text = (ROOT / "docs" / "internal-interfaces.md").read_text(encoding="utf-8")
    packages = "app|storage|labeling|models|sim|vocabulary"
    found = re.findall(rf"`((?:{packages})(?:\.[A-Za-z_]\w*)+)[`(\[]", text)
    files = ("py", "md", "json", "jsonl", "png", "csv", "pt", "onnx", "yaml")  # `models.py` is a file name
    return sorted({name for name in found if name.rsplit(".", 1)[-1] not in files})


@pytest.mark.parametrize("name", named_interfaces())
def test_the_interfaces_page_names_only_what_exists(name):
    import importlib

    parts = name.split(".")
    for cut in range(len(parts), 0, -1):  # the longest importable module, then attributes
        try:
            found = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        for attribute in parts[cut:]:
            assert hasattr(found, attribute), f"docs/internal-interfaces.md names {name}, which does not exist"
            found = getattr(found, attribute)
        return
    raise AssertionError(f"docs/internal-interfaces.md names {name}: no such module")
