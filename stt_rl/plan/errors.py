"""The planner's error: no plan within the input limits satisfies the spec."""
from __future__ import annotations

__all__ = ["PlanInfeasibleError"]


class PlanInfeasibleError(ValueError):
    """No plan within the input limits satisfies the spec: ``culprits`` lists (sub-formula,
    window (a, b) in seconds, its robustness on the best plan)."""

    def __init__(self, message: str, culprits=(), best: float = float("nan")):
        super().__init__(message)
        self.culprits = list(culprits)
        self.best = best
