"""The ``donuts`` command-line tool (``main``) and its sub-commands (``commands``)."""

from donuts_mj.cli.main import main

__all__ = ["main"]
