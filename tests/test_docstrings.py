"""Every Sphinx-style cross-reference in the package's docstrings names something that exists.

A link such as :func:`chitrakar.variants.pick_variant` goes stale when code moves; the issue that
split the modules found ten of them. A reference resolves when it names, absolutely
(``chitrakar.x.y``) or from where it is written (the module's own names, its package, the
package root), a module or an attribute of one.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import pkgutil
import re
from pathlib import Path
from types import ModuleType

import pytest
from _harness import names_something

import chitrakar

_ROLE = re.compile(r":(mod|func|class|data|meth|attr|exc|obj):`([^`]+)`")
# names outside the package that the docstrings link to (resolved as imports)
_OUTSIDE = ("numpy", "scipy", "shapely", "skimage", "PIL", "click", "fastapi", "vpype", "serial")


def _modules() -> list[str]:
    names = ["chitrakar"]
    for info in pkgutil.walk_packages(chitrakar.__path__, "chitrakar."):
        if not info.name.endswith("__main__"):  # importing it runs the command line
            names.append(info.name)
    return sorted(names)


def _docstrings(path: Path) -> list[tuple[int, str, list[str]]]:
    """Every string statement (docstrings, attribute docstrings) with its line and the names of
    the classes around it (``:meth:`run``` in a class's docstring is the class's own)."""
    found: list[tuple[int, str, list[str]]] = []

    def visit(node: ast.AST, classes: list[str]) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.Expr) and isinstance(child.value, ast.Constant):
                if isinstance(child.value.value, str):
                    found.append((child.lineno, child.value.value, classes))
            inner = [*classes, child.name] if isinstance(child, ast.ClassDef) else classes
            visit(child, inner)

    visit(ast.parse(path.read_text(encoding="utf-8")), [])
    return found


def _has(obj: object, name: str) -> bool:
    """``name`` is an attribute of ``obj``, or a field a class declares without a default."""
    if hasattr(obj, name):
        return True
    if isinstance(obj, type):
        return any(
            name in getattr(k, "__annotations__", {}) or name in getattr(k, "__slots__", ())
            for k in obj.__mro__
        )
    return False


def _assigned(cls: object, name: str) -> bool:
    """``self.name = ...`` somewhere in the class (an attribute set by ``__init__``)."""
    if not isinstance(cls, type):
        return False
    try:
        source = inspect.getsource(cls)
    except (OSError, TypeError):
        return False
    return re.search(rf"self\.{re.escape(name)}\s*[:=]", source) is not None


def _walk(obj: object, names: list[str]) -> bool:
    for k, name in enumerate(names):
        if not _has(obj, name):
            return k == len(names) - 1 and _assigned(obj, name)
        obj = getattr(obj, name, None)
    return True


def _resolves(target: str, module: ModuleType, classes: list[str]) -> bool:
    target = target.lstrip("~!.").split("(")[0].strip()
    if "<" in target:  # "text <target>"
        target = target.split("<", 1)[1].rstrip(">").strip()
    if target.startswith(("chitrakar.", *(f"{o}." for o in _OUTSIDE))) or target in _OUTSIDE:
        return names_something(target)
    names = target.split(".")
    scopes: list[object] = [module]
    for cls in classes:  # the enclosing classes, innermost first
        owner = getattr(scopes[0], cls, None)
        if owner is not None:
            scopes.insert(0, owner)
    if any(_walk(scope, names) for scope in scopes):
        return True
    package = module.__name__ if hasattr(module, "__path__") else module.__name__.rpartition(".")[0]
    while package:
        if names_something(f"{package}.{target}"):
            return True
        package = package.rpartition(".")[0]
    return names_something(target)


@pytest.mark.parametrize("name", _modules())
def test_docstring_links_resolve(name: str) -> None:
    module = importlib.import_module(name)
    assert module.__file__ is not None
    broken = [
        f"{Path(module.__file__).name}:{line}: :{role}:`{target}`"
        for line, text, classes in _docstrings(Path(module.__file__))
        for role, target in _ROLE.findall(text)
        if not _resolves(target, module, classes)
    ]
    assert not broken, "links to nothing:\n" + "\n".join(broken)
