"""Errors raised for bad input, and for a run whose trials failed.

Every error that is the user's fault (a malformed scenario or profile, an impossible parameter, an
unwritable output) is a :class:`DonutsError`; the ``donuts`` command and the experiments print its
message on one line and exit with its ``exit_code``: 2 for bad input, 1 for
:class:`TrialsFailed` (the run finished, its results are kept, but some trials raised).
"""


class DonutsError(ValueError):
    """Bad input: the message names the problem in one line."""

    exit_code = 2


class TrialsFailed(DonutsError):
    """A study ran to its end but some of its trials raised (a simulation that blew up, a bug):
    the results, with the errors counted, are written; the command exits with status 1."""

    exit_code = 1
