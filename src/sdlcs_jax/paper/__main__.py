"""`python -m sdlcs_jax.paper`: the paper's baseline plans (N = 20) and their replays."""

from . import benchmark_plans, format_table

print(format_table(benchmark_plans()))
