"""docs/cli.md is the command line's own description (`sdagger cli-reference`), so the page
cannot drift from the commands, their options and their defaults."""

from __future__ import annotations

from pathlib import Path

from sdagger_cli.cli import app, cli_reference

ROOT = Path(__file__).resolve().parents[1]


def test_docs_cli_md_is_the_generated_reference():
    assert (ROOT / "docs" / "cli.md").read_text() == cli_reference(), (
        "stale: run `sdagger cli-reference > docs/cli.md`")


def test_the_reference_names_every_visible_command_and_option():
    text = cli_reference()
    for info in app.registered_commands:
        name = info.name or info.callback.__name__.replace("_", "-")
        assert (f"## `sdagger {name}`" in text) == (not info.hidden), name
    for option in ("--algo", "--seeds", "--executor", "--resume", "--doc", "--checkpoint",
                   "--video", "--out"):
        assert f"`{option}`" in text, option
