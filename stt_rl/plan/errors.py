"""The planner's error: no plan within the input limits satisfies the spec."""
from __future__ import annotations

__all__ = ["PlanInfeasibleError"]


class PlanInfeasibleError(ValueError):
    """No plan within the input limits satisfies the spec: ``culprits`` lists (sub-formula,
    window (a, b) in seconds, its robustness on the best plan); ``reference`` is that best plan
    (a ``Reference``, where the planner got that far) and ``variables`` the tube's variables it
    was planned for, so a weaker spec may still use it (``plan_with_dwell``)."""

    def __init__(self, message: str, culprits=(), best: float = float("nan"), reference=None, variables=None):
        super().__init__(message)
        self.culprits = list(culprits)
        self.best = best
        self.reference = reference
        self.variables = variables
