"""What the product's modules import, read from their source (the dependency-direction and the
packaging tests share it)."""

from __future__ import annotations

import ast

from helpers import ROOT

PRODUCT = ("cosim", "models_src")


def product_files() -> list:
    return sorted(p for d in PRODUCT for p in (ROOT / d).rglob("*.py"))


def imported_modules(tree: ast.AST) -> list[tuple[int, str]]:
    """(line, module) of every import statement anywhere in the module, absolute names."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.lineno, node.module))
        elif (
            isinstance(node, ast.Call)
            and getattr(node.func, "attr", getattr(node.func, "id", "")) in ("import_module", "__import__")
            and node.args
            and isinstance(node.args[0], ast.Constant)
        ):
            found.append((node.lineno, str(node.args[0].value)))
    return found
