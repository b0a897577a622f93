"""The house rules that code can check: no private name imported across packages or reached
through a module object (AST scans of src/), no test file importing another (tests/), and the
deprecated homes warn, naming the new one."""

from __future__ import annotations

import ast
import importlib
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"

#: (importing module, imported or reached dotted name) pairs that may cross a package's
#: privacy, each with its reason. Every other crossing so far had a public route.
ALLOWED: dict[tuple[str, str], str] = {}


def _private(part: str) -> bool:
    return part.startswith("_") and not (part.startswith("__") and part.endswith("__"))


def _module_name(path: Path, root: Path) -> tuple[str, bool]:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        return ".".join(parts[:-1]), True
    return ".".join(parts), False


def _from_target(node: ast.ImportFrom, package: str) -> str:
    """The module `from X import ...` reads from, relative levels resolved against `package`."""
    if not node.level:
        return node.module or ""
    base = package.split(".")[: len(package.split(".")) - node.level + 1]
    return ".".join(base + ([node.module] if node.module else []))


def imports(root: Path, top: str = "sdlcs_jax") -> list[tuple[str, str]]:
    """Every import of `top` under `root`, relative ones resolved: (importer, dotted name);
    `from a.b import c` gives `a.b.c` (a name or a module)."""
    found = []
    for f in sorted(root.rglob("*.py")):
        importer, is_package = _module_name(f, root)
        package = importer if is_package else importer.rpartition(".")[0]
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            if isinstance(node, ast.ImportFrom):
                target = _from_target(node, package)
                dotted = [f"{target}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                dotted = [a.name for a in node.names]
            else:
                continue
            found += [(importer, d) for d in dotted if d.split(".")[0] == top]
    return found


def private_imports(root: Path) -> list[tuple[str, str, str]]:
    """Every import under `root` that crosses privacy, as (importer, imported name, rule).

    "package": a name whose first private component (`_y` in `a.x._y.z`) belongs to a package
    (`a.x`) that does not contain the importer. "module": a private name that is not a module
    (`from a._m import _helper`) imported from another module, whatever the package.
    """
    modules = {_module_name(f, root)[0] for f in root.rglob("*.py")}
    found = []
    for importer, dotted in imports(root):
        parts = dotted.split(".")
        owner = next((".".join(parts[:i]) for i, p in enumerate(parts) if _private(p)), None)
        if owner is not None and not (importer == owner or importer.startswith(owner + ".")):
            found.append((importer, dotted, "package"))
        elif _private(parts[-1]) and dotted not in modules:
            found.append((importer, dotted, "module"))
    return found


def _crossing(importer: str, dotted: str, modules: set[str]) -> str | None:
    """The rule that `importer` reaching `dotted` breaks ("package", "module"), or None."""
    parts = dotted.split(".")
    owner = next((".".join(parts[:i]) for i, p in enumerate(parts) if _private(p)), None)
    if owner is not None and not (importer == owner or importer.startswith(owner + ".")):
        return "package"
    if _private(parts[-1]) and dotted not in modules and importer != dotted.rpartition(".")[0]:
        return "module"
    return None


def _chain(node: ast.expr) -> list[str] | None:
    """`a.b.c` as ["a", "b", "c"]; None for anything but names and attributes."""
    names = []
    while isinstance(node, ast.Attribute):
        names.append(node.attr)
        node = node.value
    if not isinstance(node, ast.Name):
        return None
    return [node.id, *reversed(names)]


def private_attributes(root: Path, top: str = "sdlcs_jax") -> list[tuple[str, str, str]]:
    """Every private name reached through a module object, as (importer, name, rule): after
    `from . import _x` (or `import sdlcs_jax._x as x`, or `import sdlcs_jax._x`), the attribute
    `_x._helper` is the import `from ._x import _helper` written another way, and breaks the
    same rules (`private_imports`). The module objects are the names an import binds (at any
    depth of the file) to a module under `root`; a name rebound later is not followed."""
    modules = {_module_name(f, root)[0] for f in root.rglob("*.py")}
    found = set()
    for f in sorted(root.rglob("*.py")):
        importer, is_package = _module_name(f, root)
        package = importer if is_package else importer.rpartition(".")[0]
        tree = ast.parse(f.read_text(), str(f))
        bound: dict[str, str] = {}  # local name -> the module it holds
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                target = _from_target(node, package)
                for a in node.names:
                    if f"{target}.{a.name}" in modules:
                        bound[a.asname or a.name] = f"{target}.{a.name}"
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.split(".")[0] != top:
                        continue
                    if a.asname:
                        bound[a.asname] = a.name
                    else:  # `import a.b.c` binds `a`
                        bound[a.name.split(".")[0]] = a.name.split(".")[0]
        for node in ast.walk(tree):
            chain = _chain(node) if isinstance(node, ast.Attribute) else None
            if not chain or chain[0] not in bound:
                continue
            dotted = bound[chain[0]]
            for attr in chain[1:]:  # down the modules to the first name that is not one
                dotted = f"{dotted}.{attr}"
                if dotted not in modules:
                    break
            rule = _crossing(importer, dotted, modules)
            if rule is not None:
                found.add((importer, dotted, rule))
    return sorted(found)


def test_no_private_name_is_imported_across_packages():
    """Catches: e.g. `from .lcp._numpy_lemke import lemke` in `sdlcs_jax._simulate` (what
    there was: `sdlcs_jax.lcp` exports it as `numpy_lemke`), a private helper such as
    `_shape_error` imported from another module, or reached through its module
    (`_verify._validate(...)` in `_cluster`, what there was: now `validate_arguments`)."""
    every = private_imports(SRC) + private_attributes(SRC)
    found = [f for f in every if (f[0], f[1]) not in ALLOWED]
    assert found == []
    assert all((imp, name) in {(f[0], f[1]) for f in every} for imp, name in ALLOWED)  # none stale


def _small_tree(tmp_path: Path) -> Path:
    """`sdlcs_jax/` with `sub/` and `other/` packages, `_core.py` (VALUE, _helper) and
    `sub/_impl.py` (X): the scans' test tree; the tests add the importing modules."""
    pkg = tmp_path / "sdlcs_jax"
    for d in (pkg, pkg / "sub", pkg / "other"):
        d.mkdir()
        (d / "__init__.py").write_text("")
    (pkg / "_core.py").write_text("VALUE = 1\n_helper = 2\n")
    (pkg / "sub" / "_impl.py").write_text("X = 1\n")
    return pkg


def test_the_scan_finds_each_kind_of_crossing(tmp_path):
    """The scan itself on a small tree with one crossing of each kind and allowed imports
    (a package's own private module, the root's private modules from anywhere below it)."""
    pkg = _small_tree(tmp_path)
    (pkg / "sub" / "api.py").write_text("from ._impl import X\nfrom .._core import VALUE\n")
    (pkg / "other" / "bad.py").write_text(
        "from ..sub._impl import X\nfrom .._core import _helper\nimport sdlcs_jax.sub._impl\n"
    )
    assert sorted(private_imports(tmp_path)) == [
        ("sdlcs_jax.other.bad", "sdlcs_jax._core._helper", "module"),
        ("sdlcs_jax.other.bad", "sdlcs_jax.sub._impl", "package"),
        ("sdlcs_jax.other.bad", "sdlcs_jax.sub._impl.X", "package"),
    ]


def test_the_scan_finds_private_names_reached_through_a_module(tmp_path):
    """The attribute scan on a small tree: a private name of another module through the
    module object (`from .. import _core` then `_core._helper`; `import sdlcs_jax._core as c`
    then `c._helper`; `import sdlcs_jax._core` then `sdlcs_jax._core._helper`), a package's
    private module through its parent (`sub._impl`); not a public name through a private
    module of an enclosing package, nor a module's own names, nor another package's names."""
    pkg = _small_tree(tmp_path)
    (pkg / "sub" / "api.py").write_text(
        "from . import _impl\nfrom .. import _core\nimport numpy as np\n"
        "A = _impl.X + _core.VALUE + np._private\n"
    )
    (pkg / "other" / "bad.py").write_text(
        "from .. import _core, sub\nimport sdlcs_jax._core as c\nimport sdlcs_jax._core\n"
        "def f():\n    return _core._helper + c._helper + sdlcs_jax._core._helper + sub._impl.X\n"
    )
    assert private_attributes(tmp_path) == [
        ("sdlcs_jax.other.bad", "sdlcs_jax._core._helper", "module"),
        ("sdlcs_jax.other.bad", "sdlcs_jax.sub._impl", "package"),
        ("sdlcs_jax.other.bad", "sdlcs_jax.sub._impl.X", "package"),
    ]
    assert private_imports(tmp_path) == []  # what only the attribute scan sees


def test_no_test_file_imports_another():
    """Shared test code lives in tests/helpers.py (and the report tests' reader in
    tests/report_reader.py), never in a test file that another imports (which runs its tests'
    module-level set-up, and ties the two files together). Scans every import in tests/,
    nested ones included. Catches: `from test_plan_io import MALFORMED_FILES` in test_cli (what
    there was), or `from test_verify import rollout_draws` inside a test function."""
    tests = Path(__file__).resolve().parent
    test_files = {f.stem for f in tests.rglob("test_*.py")}
    found = []
    for f in sorted(tests.rglob("*.py")):
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            if isinstance(node, ast.ImportFrom):
                names = [node.module or ""] + [a.name for a in node.names if not node.module]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            parts = [n.removeprefix("tests.").split(".")[0] for n in names]
            found += [(f.name, n) for n, p in zip(names, parts, strict=True) if p in test_files]
    assert found == []


@pytest.mark.parametrize(
    "old, new",
    [
        ("sdlcs_jax.plan", "sdlcs_jax.planners"),
        ("sdlcs_jax.baselines", "sdlcs_jax.planners"),
        ("sdlcs_jax._compare", "sdlcs_jax.paper"),
        ("sdlcs_jax._planning", "sdlcs_jax.planners"),
    ],
)
def test_deprecated_homes_warn_naming_the_new_one(old, new, monkeypatch):
    """Importing an old home warns (DeprecationWarning) and names the new home; its names
    still work. Catches: a removed warning, or one that points nowhere."""
    monkeypatch.delitem(sys.modules, old, raising=False)
    with pytest.warns(DeprecationWarning, match=rf"{old} is deprecated: import from {new}"):
        module = importlib.import_module(old)
    assert module.__name__ == old


def test_nothing_in_the_project_uses_a_deprecated_home():
    """src/, notebooks/, benchmarks/ and the README import the new homes alone (the old homes'
    own files aside). Catches: an old import path left in a notebook or in a module."""
    root = SRC.parent
    old = ("sdlcs_jax.plan", "sdlcs_jax.baselines", "sdlcs_jax._compare", "sdlcs_jax._planning")
    own = {
        SRC / "sdlcs_jax" / "plan" / "__init__.py",
        SRC / "sdlcs_jax" / "baselines" / "__init__.py",
        SRC / "sdlcs_jax" / "baselines" / "__main__.py",
        SRC / "sdlcs_jax" / "_compare.py",
        SRC / "sdlcs_jax" / "_planning.py",
    }
    texts = [root / "README.md"]
    for d in ("src", "notebooks", "benchmarks"):
        texts += [p for p in (root / d).rglob("*") if p.suffix in (".py", ".ipynb", ".md")]
    users = []
    for p in texts:
        if p in own:
            continue
        text = p.read_text()
        for name in old + ("sj.plan", "sj.baselines"):
            if any(f"{name}{end}" in text for end in (" ", ".", "\n", "\\n", '"', "'", "`")):
                users.append((str(p.relative_to(root)), name))
    assert users == []
    # and no import in src/, relative ones resolved, outside the old homes themselves
    found = [
        (imp, name)
        for imp, name in imports(SRC)
        if any(name == o or name.startswith(o + ".") for o in old)
        and not any(imp == o or imp.startswith(o + ".") for o in old)
    ]
    assert found == []


@pytest.mark.parametrize("user", [None, "0"])
@pytest.mark.parametrize("first", ["", "import jax; "])
def test_float64_however_the_package_is_entered(first, user):
    """A fresh interpreter that reaches a submodule (`sdlcs_jax._lcs`, imported alone on that
    first use: no public name, so no `_api`), with JAX imported before the package or after
    it, computes in float64, also where the user exported JAX_ENABLE_X64=0; `import
    sdlcs_jax` alone imports no JAX; and the environment is left as the user had it, after
    the API is loaded too (children inherit nothing from the package). Catches: the
    package's `__init__` without its hook on the first `import jax` ("") or without
    configuring a JAX already imported ("import jax; "), float64 left to `_api` (loaded on
    first use of a public name), float64 by JAX_ENABLE_X64=1 in os.environ (left set, or the
    user's 0 overridden), a private submodule no longer reachable as an attribute (`sj._lcs`,
    as the benchmarks use it)."""
    import os
    import subprocess

    env = {k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"}  # not the parent's
    if user is not None:
        env["JAX_ENABLE_X64"] = user
    code = f"import os, sys; {first}import sdlcs_jax; print('jax' in sys.modules); "
    code += "jnp = sdlcs_jax._lcs.jnp; print(jnp.asarray(0.1).dtype, "  # a submodule, alone
    code += "'sdlcs_jax._api' in sys.modules); sdlcs_jax.verify; "
    code += "print(jnp.asarray(0.1).dtype, os.environ.get('JAX_ENABLE_X64'))"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stderr[-500:]
    assert proc.stdout == f"{bool(first)}\nfloat64 False\nfloat64 {user}\n"


def test_float64_after_a_find_spec_of_jax():
    """A `importlib.util.find_spec("jax")` between `import sdlcs_jax` and the first `import
    jax` (libraries probe for JAX that way: jaxtyping does) runs no module: the hook must still
    be there for the import that follows. Catches: the finder removing itself on its first
    `find_spec` rather than once JAX has run (it was so: float32 after the probe)."""
    import os
    import subprocess

    env = {k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"}
    code = "import importlib.util, sdlcs_jax; importlib.util.find_spec('jax'); "
    code += "import jax.numpy as jnp; print(jnp.asarray(0.1).dtype)"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stderr[-500:]
    assert proc.stdout == "float64\n"


def test_a_public_name_is_looked_up_in_the_api_first():
    """Once the API is loaded, `sdlcs_jax.NAME` comes from its names with no search for a
    submodule `sdlcs_jax.NAME` (a fresh interpreter), and no submodule shadows a public name
    (where both exist, the name is that module). Catches: `__getattr__` trying `find_spec`
    before the loaded API's names; a module file named like a public function."""
    import pkgutil
    import subprocess

    import sdlcs_jax
    import sdlcs_jax._api as api

    for info in pkgutil.iter_modules(sdlcs_jax.__path__):
        if info.name in vars(api) and not info.name.startswith("_"):
            assert getattr(api, info.name) is importlib.import_module(f"sdlcs_jax.{info.name}")
    code = (
        "import importlib.util as u; seen = []; f = u.find_spec; "
        "u.find_spec = lambda n, *a: (seen.append(n), f(n, *a))[1]; "
        "import sdlcs_jax, sdlcs_jax._api; sdlcs_jax.verify; print('sdlcs_jax.verify' in seen)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-500:]
    assert proc.stdout == "False\n"


def test_the_public_api_loads_on_first_use():
    """`sdlcs_jax.NAME`, `from sdlcs_jax import *` and `dir` give the API of `_api` (every
    public name), and a name not in it is an AttributeError. Catches: a lazy `__getattr__`
    that misses names, or a star import that gives nothing."""
    import sdlcs_jax
    import sdlcs_jax._api as api

    public = sorted(k for k in vars(api) if not k.startswith("_"))
    assert "verify" in public and "Plan" in public and "paper" in public
    assert sdlcs_jax.__all__ == public
    assert all(getattr(sdlcs_jax, k) is getattr(api, k) for k in public)
    assert set(public) <= set(dir(sdlcs_jax))
    star: dict = {}
    exec("from sdlcs_jax import *", star)
    assert {k: star[k] for k in public} == {k: getattr(api, k) for k in public}
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        sdlcs_jax.nope  # noqa: B018
