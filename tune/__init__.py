"""Bayesian optimization of the planner weights, scenarios, runs, reports and the CLI."""

__all__: list[str] = []
