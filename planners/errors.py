"""Errors raised for bad input.

Every error that is the user's fault (a malformed scenario, an impossible parameter) is a
:class:`DonutsError`; the ``donuts`` command prints its message on one line and exits non-zero.
"""


class DonutsError(ValueError):
    """Bad input: the message names the problem in one line."""


class ScenarioError(DonutsError):
    """A scenario file or scenario parameters are invalid."""


class PlanError(DonutsError):
    """A plan file is malformed, of an unknown schema, or contains an illegal move."""
