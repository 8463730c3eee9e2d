"""Errors raised for bad input.

Every error that is the user's fault (a malformed scenario or profile, an impossible parameter, an
unwritable output) is a :class:`DonutsError`; the ``donuts`` command and the experiments print its
message on one line and exit with status 2.
"""


class DonutsError(ValueError):
    """Bad input: the message names the problem in one line."""
