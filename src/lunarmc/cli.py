"""Command-line interface: argument parsing only; the work is done by the package.

Every subcommand takes ``--config FILE`` and repeated ``--set dotted.key=value``
overrides (values parsed as YAML). Bad input exits with status 2 and a one-line
message naming the bad field or file (``--debug`` shows the traceback instead).
"""

from __future__ import annotations

import argparse
import sys
from typing import Callable

from lunarmc import __version__

# name -> (help, add_arguments(parser), run(args, cfg) -> int | None)
_COMMANDS: dict[tuple[str, ...], tuple[str, Callable, Callable]] = {}


def command(*name: str, help: str):
    """Register a subcommand ``lunarmc NAME...``; the decorated function adds its arguments."""

    def deco(add_args):
        def register(run):
            _COMMANDS[name] = (help, add_args, run)
            return run

        add_args.register = register
        return add_args

    return deco


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE", help="study config (YAML); default: schema defaults")
    p.add_argument(
        "--set",
        metavar="KEY=VALUE",
        action="append",
        default=[],
        dest="overrides",
        help="override a config field, e.g. --set gravity.truth.degree=20 (repeatable)",
    )
    p.add_argument("--debug", action="store_true", help="show tracebacks on errors")


def build_parser() -> argparse.ArgumentParser:
    _load_commands()
    parser = argparse.ArgumentParser(prog="lunarmc", description="lunar landing and rendezvous Monte Carlo studies")
    parser.add_argument("--version", action="version", version=f"lunarmc {__version__}")
    subs = parser.add_subparsers(dest="command", metavar="COMMAND")
    subs.required = True
    groups: dict[str, argparse._SubParsersAction] = {}
    for name, (help_text, add_args, run) in sorted(_COMMANDS.items()):
        if len(name) == 1:
            p = subs.add_parser(name[0], help=help_text)
        else:
            if name[0] not in groups:
                gp = subs.add_parser(name[0], help=f"{name[0]} commands")
                groups[name[0]] = gp.add_subparsers(dest="subcommand", metavar="SUBCOMMAND")
                groups[name[0]].required = True
            p = groups[name[0]].add_parser(name[1], help=help_text)
        _common(p)
        add_args(p)
        p.set_defaults(_run=run)
    return parser


def _load_commands() -> None:
    """Import the modules that register subcommands (kept lazy: heavy imports on use)."""
    from lunarmc import commands  # noqa: F401


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from lunarmc.config import load_config
    from lunarmc.errors import InputError

    try:
        cfg = load_config(args.config, args.overrides)
        rc = args._run(args, cfg)
        return int(rc or 0)
    except (InputError, FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        if getattr(args, "debug", False):
            raise
        msg = str(exc).splitlines()[0] if str(exc) else exc.__class__.__name__
        print(f"lunarmc: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
