"""Errors of the kinematic side: bad scenarios and plans (both are :class:`DonutsError`)."""

from donuts_core.errors import DonutsError


class ScenarioError(DonutsError):
    """A scenario file or scenario parameters are invalid."""


class PlanError(DonutsError):
    """A plan file is malformed, of an unknown schema, or contains an illegal move."""


__all__ = ["DonutsError", "PlanError", "ScenarioError"]
