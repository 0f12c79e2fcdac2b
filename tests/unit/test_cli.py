"""The ``ftc`` command line: help of every subcommand, exit codes of bad usage."""

from __future__ import annotations

import pytest

from companion.app.cli import EXIT_USAGE, build_parser, main


def _subcommand_paths(parser, prefix=()):
    for action in parser._actions:  # noqa: SLF001 - argparse exposes subparsers only this way
        if action.__class__.__name__ == "_SubParsersAction":
            for name, sub in action.choices.items():
                yield (*prefix, name)
                yield from _subcommand_paths(sub, (*prefix, name))


@pytest.mark.parametrize("path", [(), *_subcommand_paths(build_parser())])
def test_help_of_every_subcommand(path, capsys) -> None:
    assert main([*path, "--help"]) == 0
    assert "usage: ftc" in capsys.readouterr().out


def test_unknown_subcommand_and_bad_option_exit_2(capsys) -> None:
    assert main(["fly-to-the-moon"]) == EXIT_USAGE
    assert main(["bench", "plant", "--vehicle", "hexacopter"]) == EXIT_USAGE
    assert "invalid choice" in capsys.readouterr().err
