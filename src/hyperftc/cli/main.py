"""Entry point of the ``hyperftc`` command."""

from __future__ import annotations

import sys

from hyperftc._version import __version__
from hyperftc.cli.common import Parser
from hyperftc.errors import HyperftcError
from hyperftc.fileio import one_line

COMMANDS = ["trim", "simulate", "l1-check", "sweep", "reproduce", "montecarlo", "tune", "margins", "compare",
            "ceiling", "budget"]


def build_parser() -> Parser:
    parser = Parser(prog="hyperftc", description="Flexible hypersonic vehicle with actuator "
                    "faults: simulation, L1 adaptive and PID fault-tolerant control, studies.")
    parser.add_argument("--version", action="version", version=f"hyperftc {__version__}")
    _add_plugin_option(parser, "plugin")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    import importlib

    for name in COMMANDS:
        importlib.import_module(f"hyperftc.cli.{name.replace('-', '_')}").register(sub)
    for p in sub.choices.values():  # before or after the command: hyperftc [--plugin X] CMD [--plugin X]
        _add_plugin_option(p, "plugin_after")
    return parser


def _add_plugin_option(p, dest: str) -> None:
    p.add_argument("--plugin", dest=dest, action="append", default=[], metavar="MODULE_OR_FILE",
                   help="import a module or a .py file whose @register'ed controllers every "
                        "command (and its workers) can then fly by name (repeatable; "
                        "docs/controllers.md)")


def load_cli_plugins(args) -> None:
    """Import the modules and files given with ``--plugin`` (before the command runs)."""
    refs = [*getattr(args, "plugin", []), *getattr(args, "plugin_after", [])]
    if refs:
        from hyperftc.controllers.plugins import load_plugin

        for ref in refs:
            load_plugin(ref)


def main(argv: list[str] | None = None) -> int:
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if not getattr(args, "func", None):
            print(f"hyperftc: error: no command given; choose from {', '.join(COMMANDS)} "
                  "(see hyperftc --help)", file=sys.stderr)
            return 2
        load_cli_plugins(args)
        return int(args.func(args) or 0)
    except HyperftcError as exc:
        print(f"hyperftc: error: {one_line(exc, 2000)}", file=sys.stderr)
        return 2
    except ArithmeticError as exc:  # a safety net: inputs far outside the model's range
        print(f"hyperftc: error: the inputs are outside what the model can evaluate "
              f"({exc.__class__.__name__}: {str(exc).splitlines()[0] if str(exc) else ''})",
              file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM while work runs (Terminated)
        signum = getattr(exc, "signum", 2)
        what = "terminated" if signum != 2 else "interrupted"
        print(f"hyperftc: {what} (finished work is kept; re-run to resume)", file=sys.stderr)
        return 128 + signum
    except BrokenPipeError:
        return 0
    except OSError as exc:  # a write or read the commands did not expect to fail (a full disk)
        where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
        print(f"hyperftc: error: {one_line(exc.strerror or exc)}{where}", file=sys.stderr)
        return 2
    except Exception as exc:  # a safety net: never a traceback (HYPERFTC_DEBUG=1 shows it)
        import os

        if os.environ.get("HYPERFTC_DEBUG"):
            raise
        print(f"hyperftc: error: internal error, please report it: {exc.__class__.__name__}: "
              f"{one_line(exc)}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
