"""Executing kinematic plans physically: the local dynamic scene of a move (``neighbourhood``) and the
executor that verifies, retries, re-synchronises and re-plans (``executor``)."""
