"""Deprecated: `python -m sdlcs_jax.paper` (the paper's baseline plans and their replays)."""

from ..paper import benchmark_plans, format_table

print(format_table(benchmark_plans()))
