"""Every option of every command says what it does; defaults agree across commands."""

from __future__ import annotations

import argparse

import pytest

from exanav.pipeline.cli import _subparsers, build_parser
from exanav.pipeline.cli.plants import ROBOT_URL_HELP


def _parsers() -> list[tuple[str, argparse.ArgumentParser]]:
    root = build_parser()
    return [(root.prog, root)] + [(p.prog, p) for p in _subparsers(root)]


def _options(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    return [a for a in parser._actions if not isinstance(a, argparse._SubParsersAction)]


def test_every_option_of_every_command_has_help() -> None:
    missing = [f"{prog} {a.option_strings or a.dest}" for prog, parser in _parsers()
               for a in _options(parser)
               if a.help != argparse.SUPPRESS and not (a.help or "").strip()]
    assert missing == []


def test_the_walk_sees_every_command_and_their_subcommands() -> None:
    progs = {prog for prog, _ in _parsers()}
    for name in ("follow", "eval-paths", "eval-features", "teach", "replay", "experiment",
                 "firmware-sim", "sim view", "sim drive", "maps show"):
        assert f"exanav {name}" in progs


def test_help_of_every_command_renders(capsys) -> None:
    for prog, parser in _parsers():
        text = parser.format_help()
        assert prog in text


def test_the_path_follower_method_defaults_to_robust_everywhere() -> None:
    methods = {prog: a for prog, parser in _parsers() for a in _options(parser)
               if "--method" in a.option_strings and a.choices and "robust" in a.choices}
    assert {"exanav follow", "exanav eval-paths", "exanav teach", "exanav replay",
            "exanav explore"} <= set(methods)
    assert {prog: a.default for prog, a in methods.items()} == dict.fromkeys(methods, "robust")


@pytest.mark.parametrize("scheme", ["/dev/ttyUSB0", "udp://HOST:PORT", "socket://HOST:PORT",
                                    "rfc2217://", "loop://", "--robot-key"])
def test_robot_help_names_every_url_scheme(scheme: str) -> None:
    robots = [a for _, parser in _parsers() for a in _options(parser)
              if "--robot" in a.option_strings]
    assert len(robots) >= 4  # follow, teach, replay, explore, record...
    assert all(ROBOT_URL_HELP in a.help for a in robots)
    assert scheme in ROBOT_URL_HELP


def test_every_follower_preset_is_a_method_choice_with_its_help() -> None:
    from exanav.pipeline.cli.common import METHOD_HELP
    from exanav.pipeline.path_following.config import METHODS

    assert tuple(METHOD_HELP) == METHODS
    methods = [a for prog, parser in _parsers() for a in _options(parser)
               if "--method" in a.option_strings and a.choices and "robust" in a.choices]
    assert methods and all(tuple(a.choices) == METHODS for a in methods)
    helped = [a.help for a in methods if a.help.startswith("robust: chapter 4")]
    assert len(helped) >= 2 and all(METHOD_HELP["adaptive"] in h for h in helped)
