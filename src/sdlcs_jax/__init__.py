"""sdlcs_jax: chance-constrained trajectory optimisation for stochastic linear complementarity
systems, and a fast, honest JAX Monte Carlo verifier of the plans.

The public names load on first use (`sdlcs_jax.verify`, `from sdlcs_jax import verify`): the
first one imports JAX and the whole API (`_api.py`), so that `import sdlcs_jax` alone, and
`sdlcs --help`, stay light. 64-bit JAX is on however the package is entered.
"""

import importlib.metadata
import os as _os
import sys as _sys
from typing import TYPE_CHECKING

# float64 in the numerical core, also where a submodule is imported directly (`from
# sdlcs_jax._verify import verify`, before any public name): JAX reads JAX_ENABLE_X64 when it
# is first imported; one already imported is configured here
if "jax" in _sys.modules:
    _sys.modules["jax"].config.update("jax_enable_x64", True)
else:
    _os.environ["JAX_ENABLE_X64"] = "1"

if TYPE_CHECKING:
    from ._api import *  # noqa: F403

__version__ = importlib.metadata.version("sdlcs_jax")


def __getattr__(name: str):
    # The deprecated homes of the planners: `plan` imports cvxpy, so both load on first use.
    if name in ("plan", "baselines"):
        import importlib

        return importlib.import_module(f".{name}", __name__)
    import importlib.util

    if name == "__all__":
        pass
    elif name.startswith("__"):
        raise AttributeError(f"module 'sdlcs_jax' has no attribute {name!r}")
    elif importlib.util.find_spec(f"{__name__}.{name}") is not None:
        return importlib.import_module(f".{name}", __name__)  # a submodule: itself only
    elif name.startswith("_"):
        raise AttributeError(f"module 'sdlcs_jax' has no attribute {name!r}")
    api = importlib.import_module("._api", __name__)  # the public API, on first use
    public = {k: v for k, v in vars(api).items() if not k.startswith("_")}
    if name == "__all__":
        return sorted(public)
    if name in public:
        globals().update(public)
        return public[name]
    raise AttributeError(f"module 'sdlcs_jax' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__getattr__("__all__")))
