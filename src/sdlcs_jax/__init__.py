"""sdlcs_jax: chance-constrained trajectory optimisation for stochastic linear complementarity
systems, and a fast, honest JAX Monte Carlo verifier of the plans.

The public names load on first use (`sdlcs_jax.verify`, `from sdlcs_jax import verify`): the
first one imports JAX and the whole API (`_api.py`), so that `import sdlcs_jax` alone, and
`sdlcs --help`, stay light. 64-bit JAX is on however the package is entered.
"""

import importlib.metadata
import sys as _sys
from typing import TYPE_CHECKING

# float64 in the numerical core, also where a submodule is imported directly (`from
# sdlcs_jax._verify import verify`, before any public name): a JAX already imported is
# configured here; otherwise the first `import jax` in this process (ours or anyone's) is
# configured as soon as it has run (`_X64OnImport`). No environment variable is set, so child
# processes inherit nothing from this package (docs/architecture.md).


class _X64OnImport:
    """A `sys.meta_path` finder for "jax" only: the spec the other finders give, with a
    loader that turns 64-bit on once the module has run. It stays in place until then (a
    mere `importlib.util.find_spec("jax")`, which runs no module, must not use it up), and
    removes itself when the module has run."""

    def __init__(self) -> None:
        self._finding = False  # its own `find_spec("jax")` below asks the other finders

    def find_spec(self, fullname, path=None, target=None):
        if fullname != "jax" or self._finding:
            return None
        import importlib.util

        self._finding = True
        try:
            spec = importlib.util.find_spec("jax")  # the other finders (this one says None)
        finally:
            self._finding = False
        exec_module = getattr(spec.loader, "exec_module", None) if spec else None
        if exec_module is None:
            return spec

        def exec_then_x64(module, _exec=exec_module):
            try:
                _exec(module)
            finally:
                if self in _sys.meta_path:
                    _sys.meta_path.remove(self)
            module.config.update("jax_enable_x64", True)

        spec.loader.exec_module = exec_then_x64  # this spec's loader object only
        return spec


if "jax" in _sys.modules:
    _sys.modules["jax"].config.update("jax_enable_x64", True)
elif not any(isinstance(f, _X64OnImport) for f in _sys.meta_path):
    _sys.meta_path.insert(0, _X64OnImport())

if TYPE_CHECKING:
    from ._api import *  # noqa: F403

__version__ = importlib.metadata.version("sdlcs_jax")


def __getattr__(name: str):
    # The deprecated homes of the planners: `plan` imports cvxpy, so both load on first use.
    if name in ("plan", "baselines"):
        import importlib

        return importlib.import_module(f".{name}", __name__)
    import importlib.util

    if name.startswith("__") and name != "__all__":
        raise AttributeError(f"module 'sdlcs_jax' has no attribute {name!r}")
    if name.startswith("_") and name != "__all__":  # a private submodule: itself only
        if importlib.util.find_spec(f"{__name__}.{name}") is not None:
            return importlib.import_module(f".{name}", __name__)
        raise AttributeError(f"module 'sdlcs_jax' has no attribute {name!r}")
    loaded = _sys.modules.get(f"{__name__}._api")
    if loaded is not None and not name.startswith("_") and name in vars(loaded):
        globals().update({k: v for k, v in vars(loaded).items() if not k.startswith("_")})
        return vars(loaded)[name]  # the public names first, once the API is loaded
    if name != "__all__" and importlib.util.find_spec(f"{__name__}.{name}") is not None:
        # a public submodule, itself only: also `from .. import systems` inside the package
        # while it is being imported (loading the API here would be a circular import); no
        # submodule shadows a public name (tests/test_architecture.py)
        return importlib.import_module(f".{name}", __name__)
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
