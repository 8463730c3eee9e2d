"""donuts: command-line tool for the DONUT kinematic planners and the MuJoCo simulator.

Usage: donuts COMMAND [options]   (donuts COMMAND --help for each command; donuts --version)

Each command lives in its own module under ``donuts_mj.cli.commands`` and is imported only when it is
run, so that ``donuts plan`` never loads MuJoCo.

Exit status: 0 done; 1 the run finished but some of its trials raised (results kept,
:class:`~donuts_core.errors.TrialsFailed`); 2 bad input (one line on stderr, nothing written);
130 interrupted (the files cover the work done).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from donuts_core.args import ArgumentParser
from donuts_core.errors import DonutsError

# command name -> (module under donuts_mj.cli.commands, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "plan": ("plan", "plan a scenario with one of the paper's planners and write a plan JSON"),
    "calibrate": (
        "calibrate",
        "run a calibration experiment (stiffness, magnet, charges) or the fit to the bench (bench)",
    ),
    "model": ("model", "export the compiled MJCF of a collective (modules, table, obstacles) for MuJoCo's viewer"),
    "primitive": ("primitive", "run a motion primitive physically (Monte Carlo) and classify the outcomes"),
    "tune": ("tune", "search SEP, friction and schedule parameters for reliable gear-like motion"),
    "execute": ("execute", "execute a plan physically in MuJoCo: verify each move, retry, re-sync, re-plan"),
    "run": ("run", "the main job: plan TS1 with faf1 and execute it physically (runs/<stamp>-ts1-faf1/)"),
    "magnetics": ("magnetics", "FEM of two SEPs (extra 'magnetics'): force tables, table law, summary"),
}


def version() -> str:
    """The installed package's version (``donuts_mj.__version__``)."""
    import donuts_mj

    return donuts_mj.__version__


def build_parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(prog="donuts", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"donuts {version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (_, help_text) in COMMANDS.items():
        # Parsers are filled lazily in main(); here only the names and help are registered.
        sub.add_parser(name, help=help_text, add_help=False)
    return parser


def command_parser(name: str) -> argparse.ArgumentParser:
    """The parser of ``donuts NAME`` (its module imported now)."""
    module = importlib.import_module(f"donuts_mj.cli.commands.{COMMANDS[name][0]}")
    parser = ArgumentParser(prog=f"donuts {name}", description=COMMANDS[name][1])
    module.add_arguments(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "--version") or argv[0] not in COMMANDS:
        parser = build_parser()
        if argv and argv[0] == "--version":
            print(f"donuts {version()}")
            return 0
        if argv and argv[0] not in ("-h", "--help"):
            print(
                f"donuts: error: unknown command {argv[0]!r}; choose one of {', '.join(COMMANDS)} (see donuts --help)",
                file=sys.stderr,
            )
            return 2
        parser.print_help()
        return 0
    name, rest = argv[0], argv[1:]
    try:
        args = command_parser(name).parse_args(rest)
    except SystemExit as exc:  # --help (0) or a usage error (2, its one line already printed)
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    module = importlib.import_module(f"donuts_mj.cli.commands.{COMMANDS[name][0]}")
    try:
        return int(module.run(args) or 0)
    except DonutsError as exc:
        print(f"donuts {name}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"donuts {name}: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:  # an unwritable or missing path: one line, not a traceback
        where = f": {exc.filename}" if exc.filename else ""
        print(f"donuts {name}: error: {exc.strerror or exc}{where}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
