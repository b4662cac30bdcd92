"""The planner's exception root."""

from __future__ import annotations


class PlannerError(ValueError):
    """Bad planner input or an infeasible walking request (the message names the cause)."""
