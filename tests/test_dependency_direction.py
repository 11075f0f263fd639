"""Dependencies go one way: the product (cosim/ and models_src/, the FMU sources and their tools)
imports nothing from above it (analysis/: control design, notebooks, benchmarks, reference
programs). Checked on the source of every module, function-level imports included, and on what
importing every product module actually loads.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys

from helpers import ROOT

PRODUCT = ("cosim", "models_src")
ABOVE = ("analysis", "benchmarks")
# the generator package, one module per job: the scan must see every one of them
FMUGEN_MODULES = {
    "__init__.py",
    "params.py",
    "value_types.py",
    "spec.py",
    "c_code.py",
    "fmi2.py",
    "fmi3.py",
    "pack.py",
    "__main__.py",
}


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


def test_the_scan_sees_function_level_and_dynamic_imports():
    tree = ast.parse(
        "def f():\n    from analysis.drive import design\n"
        "def g():\n    import importlib\n    importlib.import_module('benchmarks.x')\n"
    )
    assert [m for _, m in imported_modules(tree)] == ["analysis.drive", "importlib", "benchmarks.x"]


def test_no_product_module_imports_analysis_or_benchmarks():
    files = product_files()
    assert len(files) > 10
    assert {p.name for p in files if p.parent == ROOT / "models_src" / "tools" / "fmugen"} >= FMUGEN_MODULES
    upward = [
        f"{p.relative_to(ROOT)}:{line}: {module}"
        for p in files
        for line, module in imported_modules(ast.parse(p.read_text(), str(p)))
        if module.split(".")[0] in ABOVE
    ]
    assert not upward, "the product imports from above it:\n" + "\n".join(upward)


def test_the_generator_modules_import_one_way_and_leave_sys_path_alone():
    """fmugen's modules import only those before them (no circle, the parameter evaluator at the
    bottom), relatively, and run with -m from the checkout's root, not through sys.path."""
    order = ["params", "value_types", "spec", "fmi2", "fmi3", "c_code", "pack", "__main__"]
    package = ROOT / "models_src" / "tools" / "fmugen"
    assert (
        {p.name for p in package.glob("*.py")} == {f"{name}.py" for name in order} | {"__init__.py"} == FMUGEN_MODULES
    )
    for name in ["__init__", *order]:
        source = (package / f"{name}.py").read_text()
        assert "sys.path" not in source, name
        for node in ast.walk(ast.parse(source)):
            if isinstance(node, ast.ImportFrom) and node.level == 1:
                for imported in [node.module] if node.module else [alias.name for alias in node.names]:
                    assert name in order and order.index(imported) < order.index(name), (name, imported)
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                assert "fmugen" not in (getattr(node, "module", None) or ""), (name, "imports itself absolutely")


def test_importing_every_product_module_loads_nothing_from_above():
    modules = sorted(
        ".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
        for p in [*(ROOT / "cosim").rglob("*.py"), *(ROOT / "models_src" / "tools").rglob("*.py")]
        if p.name != "__main__.py"
    )
    assert "models_src.tools.fmugen.pack" in modules
    probe = (
        "import importlib, json, sys\n"
        f"for m in {modules!r}: importlib.import_module(m)\n"
        f"print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in {ABOVE!r})))\n"
    )
    r = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == []
