"""Every option of every subcommand says its default in ``--help`` (issue 20: the first hour of a new user)."""

from __future__ import annotations

import argparse

import pytest

from thermomap.cli.main import SUBCOMMANDS, build_parser

# Flags (store_true, count) are off unless given: argparse's convention, nothing to say.
_FLAGS = (argparse._StoreTrueAction, argparse._StoreFalseAction, argparse._CountAction)
_SKIPPED = (argparse._HelpAction, argparse._VersionAction, *_FLAGS)


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    raise AssertionError("no subcommands")


def _options() -> list[tuple[str, argparse.ArgumentParser, argparse.Action]]:
    found = []
    for name, sub in _subparsers(build_parser()).items():
        for action in sub._actions:
            if isinstance(action, _SKIPPED) or not action.option_strings:
                continue
            found.append((name, sub, action))
    return found


def test_every_subcommand_is_walked() -> None:
    assert {name for name, _, _ in _options()} == set(SUBCOMMANDS)


@pytest.mark.parametrize(
    ("command", "parser", "action"),
    _options(),
    ids=[f"{name} {action.option_strings[-1]}" for name, _, action in _options()],
)
def test_every_option_says_its_default(
    command: str, parser: argparse.ArgumentParser, action: argparse.Action
) -> None:
    text = parser._get_formatter()._expand_help(action) if action.help else ""
    if action.required:
        # A required option has no default; its help must not pretend otherwise.
        assert action.default is None, (command, action.option_strings)
        return
    # "default" itself, not just the value: "(30)" after a help text does not say what it is.
    assert "default" in text.lower(), (
        f"thermomap {command} {action.option_strings[-1]}: {text!r} names no default"
    )
    if action.default is not None and "%(default)" in (action.help or ""):
        assert str(action.default) in text or f"{action.default:g}" in text
