"""The benchmark registry: a name maps to a model, its default uncertainty and a task builder."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any

from .._lcs import LCS, SDLCS
from .._task import Task


@dataclasses.dataclass(frozen=True)
class Benchmark:
    """One registered benchmark system.

    Arguments:
        name: registry name.
        model: `params -> LCS`, a pure JAX function.
        params: nominal physical parameters (including every value the paper leaves unstated).
        param_std: standard deviation of the uncertain parameters.
        noise_std: per-state std of the additive noise w (W is diagonal).
        make_task: `(system, delta, **options) -> Task`.
        paper_deltas: the Delta values of the paper's tables.
        labels: `(state_names, input_names, contact_names)`.
        unstated: every value the paper does not state -> (value chosen, why).
    """

    name: str
    model: Callable[[Mapping[str, Any]], LCS]
    params: Mapping[str, float]
    param_std: Mapping[str, float]
    noise_std: tuple[float, ...]
    make_task: Callable[..., Task]
    paper_deltas: tuple[float, ...]
    labels: tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]
    unstated: Mapping[str, tuple[Any, str]]
    summary: str
    table: int  # the paper's table number (I, II, III), also the listing order

    def system(self, params: Mapping[str, float] | None = None, **changes) -> SDLCS:
        """The benchmark's SDLCS, with optional parameter overrides.

        Arguments:
            params: overrides of physical parameters (names of `self.params` only).
            changes: replacements of the other `SDLCS` arguments (`model`, `param_std`, `W`,
                `V`, `name`, `state_names`, `input_names`, `contact_names`); e.g. `model=`
                runs another `params -> LCS` function at the benchmark's parameters, noise
                and labels.
        """
        import numpy as np

        unknown = set(params or {}) - set(self.params)
        if unknown:
            raise ValueError(
                f"{self.name}: unknown parameters {sorted(unknown)}; expected {sorted(self.params)}"
            )
        bad = set(changes) - set(_SYSTEM_CHANGES)
        if bad:
            raise TypeError(
                f"{self.name}.system: unknown arguments {sorted(bad)}; expected params or one "
                f"of {', '.join(_SYSTEM_CHANGES)}"
            )
        states, inputs, contacts = self.labels
        kwargs: dict[str, Any] = dict(
            params={**self.params, **(params or {})},
            param_std=self.param_std,
            W=np.diag(np.square(self.noise_std)),
            name=self.name,
            state_names=states,
            input_names=inputs,
            contact_names=contacts,
        )
        kwargs.update(changes)
        model = kwargs.pop("model", self.model)
        return SDLCS(model, **kwargs)


# The `SDLCS` arguments that `Benchmark.system` lets a caller replace (`params` is merged).
_SYSTEM_CHANGES = (
    "model",
    "param_std",
    "W",
    "V",
    "name",
    "state_names",
    "input_names",
    "contact_names",
)


_REGISTRY: dict[str, Benchmark] = {}


def register(benchmark: Benchmark) -> Benchmark:
    _REGISTRY[benchmark.name] = benchmark
    return benchmark


def names() -> tuple[str, ...]:
    """The registered benchmark names."""
    return tuple(sorted(_REGISTRY, key=lambda n: _REGISTRY[n].table))


def benchmark(name: str) -> Benchmark:
    """The registered `Benchmark` called `name`."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown system {name!r}; expected one of {', '.join(names())}") from None


def get(
    name: str,
    delta: float | None = None,
    *,
    params: Mapping[str, float] | None = None,
    **task_options,
) -> tuple[SDLCS, Task]:
    """`(system, task)` of the benchmark `name` at joint violation probability `delta`.

    Arguments:
        name: one of `names()`: "cartpole_softwalls", "sliding_box", "dual_manipulators".
        delta: the joint violation probability Delta (default: the paper's largest).
        params: overrides of physical parameters (e.g. `{"alpha": 2.0}`).
        task_options: overrides of task settings: `lambda_u`, `u_bound`, `sigma_y`, `big_m`,
            `horizon`, `epsilon`.

    Example:
        >>> system, task = get("sliding_box", delta=0.1)
    """
    bench = benchmark(name)
    delta = max(bench.paper_deltas) if delta is None else float(delta)
    system = bench.system(params)
    return system, bench.make_task(system, delta, **task_options)
