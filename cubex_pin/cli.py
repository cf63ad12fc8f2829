"""The ``cubex`` command: sub-commands dispatch only.

What every command promises:

* Bad input, an error raised on purpose (:class:`~cubex_pin.errors.CubexError`),
  a command line argparse rejects, or a file that cannot be read or written is
  printed as ONE line ``cubex: error: ...`` with exit status 2, never as a
  traceback.  The commands check every value before any work starts.
* Warnings (parameter plausibility, an integration step raised for stiff
  friction, an input without effect) are shown by every command, once each, as
  ``cubex: warning: ...`` on stderr.
"""

from __future__ import annotations

import argparse
import sys
import warnings

from .commands import (bench, bench_target, calibrate, cog, compare, export_c, export_mjcf, log,
                       pil, run, simulate, sweep, verify, virtual_cube)
from .errors import CubexError

#: the sub-commands, in the order shown by --help
COMMANDS = (verify, simulate, cog, sweep, compare, bench, calibrate, run, virtual_cube, log,
            export_mjcf, export_c, bench_target, pil)


class _Parser(argparse.ArgumentParser):
    """argparse with the one-line error of every other bad input."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"cubex: error: {one_line(message)} (see `{self.prog} --help`)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="cubex",
        description="Cubex reaction-wheel cube (Palm & Wall 2017): verified model, "
                    "controllers, MPC solver comparison.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for command in COMMANDS:
        command.register(sub)
    return parser


def one_line(text: object) -> str:
    """``text`` with every line break replaced by a space (the one-line promise)."""
    return " ".join(str(text).splitlines())


class _WarningPrinter:
    """``warnings.showwarning`` that prints each distinct message once, on one line."""

    def __init__(self) -> None:
        self.seen: set[str] = set()

    def __call__(self, message, category, filename, lineno, file=None, line=None) -> None:
        text = one_line(message)
        if text not in self.seen:
            self.seen.add(text)
            print(f"cubex: warning: {text}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        with warnings.catch_warnings():
            # every UserWarning (params plausibility, integration step, no effect) is shown
            warnings.simplefilter("always", category=UserWarning)
            warnings.showwarning = _WarningPrinter()
            return int(args.func(args) or 0)
    except CubexError as exc:
        print(f"cubex: error: {one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("cubex: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `cubex ... | head`: the reader left, not an error
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as exc:  # writing the outputs: a full disk, a directory removed meanwhile
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"cubex: error: {where}{one_line(exc.strerror or exc)}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
