"""Dependencies go one way: the product (cosim/ and models_src/, the FMU sources and their tools)
imports nothing from above it (analysis/: control design, notebooks, benchmarks, reference
programs), and inside cosim/ each layer imports only the layers below it (``MAY_IMPORT``), with no
import cycle among its modules. Checked on the source of every module, function-level imports
included, and on what importing a module actually loads.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

from helpers import ROOT
from helpers.imports import imported_modules, product_files

ABOVE = ("analysis", "benchmarks")
# the generator package, one module per job: the scan must see every one of them
FMUGEN_MODULES = {
    "__init__.py",
    "params.py",
    "value_types.py",
    "spec.py",
    "capabilities.py",
    "c_code.py",
    "fmi2.py",
    "fmi3.py",
    "pack.py",
    "__main__.py",
}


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
    order = ["params", "value_types", "spec", "capabilities", "fmi2", "fmi3", "c_code", "pack", "__main__"]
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


# ------------------------------------------------------------------------ the layers inside cosim
# The layers of cosim/ from the bottom up, each a module or a package, and the layers each may
# import besides its own (a name is in a layer when it is the layer or inside its package; the
# longest layer that holds it counts, so cosim.fmi.description is not cosim.fmi):
#   command (cli, __main__, run, the package) -> mrobot -> api -> results -> engine -> model -> fmi.description
#   engine -> fmi; results uses the engine only for its observers, its checkpoint file and the
#   compiled library's CSV text; nothing below mrobot imports mrobot; the command imports mrobot
#   only inside functions (scenario names, lazily: the render pool starts before the master).
COMMAND = ("cosim", "cosim.cli", "cosim.__main__", "cosim.run")
BASE = ("cosim.locations",)
MAY_IMPORT = {
    "cosim.locations": (),
    "cosim.fmi.description": (),
    "cosim.fmi": ("cosim.fmi.description", *BASE),
    "cosim.model": ("cosim.fmi.description", *BASE),
    # the engine writes its checkpoints with the atomic file IO (its results are observers above it)
    "cosim.engine": ("cosim.model", "cosim.fmi", "cosim.results.atomic", *BASE),
    "cosim.results": (
        "cosim.engine.observers",
        "cosim.engine.checkpoint",
        "cosim.engine.native_loop",
        "cosim.model",
        "cosim.fmi.description",  # the FMI 3.0 value types a typed column is recorded in
        *BASE,
    ),
    "cosim.interop": ("cosim.model", "cosim.fmi.description", *BASE),
    "cosim.api": ("cosim.results", "cosim.engine", "cosim.model", "cosim.fmi", *BASE),
    "cosim.mrobot": ("cosim.api", "cosim.interop", "cosim.results", "cosim.engine", "cosim.model", "cosim.fmi", *BASE),
    **{m: ("cosim",) for m in COMMAND},
}
# Imports against the table that are there today, each with the reason it stays for now; a test
# checks that each is still made, so the list only shrinks.
PENDING: dict[tuple[str, str], str] = {}


def cosim_modules() -> dict[str, Path]:
    """{module name: file} of every module of cosim/ (a package by its own name)."""
    return {
        ".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__"): p
        for p in sorted((ROOT / "cosim").rglob("*.py"))
    }


def layer_of(module: str) -> str | None:
    if module in COMMAND:
        return module
    held = [layer for layer in MAY_IMPORT if layer not in COMMAND and in_layer(module, layer)]
    return max(held, key=len) if held else None


def in_layer(module: str, layer: str) -> bool:
    return module == layer or module.startswith(layer + ".")


class Import:
    """One import statement's target, absolute (a submodule named by ``from package import name``
    is the submodule), and whether it is inside a function."""

    def __init__(self, line: int, target: str, in_function: bool):
        self.line, self.target, self.in_function = line, target, in_function


def cosim_imports(module: str, tree: ast.AST, is_package: bool, known: set[str]) -> list[Import]:
    """Every import of a cosim module by ``module`` (relative ones resolved), function-level ones
    included; ``known``: the names of cosim's modules (to tell ``from cosim import plots`` from
    ``from cosim import run_system``)."""
    package = module if is_package else module.rpartition(".")[0]
    found: list[Import] = []

    def visit(node, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.Import):
                found.extend(Import(child.lineno, a.name, in_function) for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:
                    parts = package.split(".")
                    base = ".".join(parts[: len(parts) - child.level + 1] + ([child.module] if child.module else []))
                for a in child.names:
                    sub = f"{base}.{a.name}"
                    found.append(Import(child.lineno, sub if sub in known else base, in_function))
            visit(child, inner)

    visit(tree, False)
    return [i for i in found if i.target.split(".")[0] == "cosim"]


def layer_violations(module: str, tree: ast.AST, is_package: bool = False, known: set[str] = frozenset()) -> list:
    """(line, target, why) of each import of ``module`` that its layer may not make."""
    layer = layer_of(module)
    assert layer is not None, f"{module} is in no layer of MAY_IMPORT: add it"
    out = []
    for imp in cosim_imports(module, tree, is_package, set(known)):
        allowed = in_layer(imp.target, layer) or any(in_layer(imp.target, a) for a in MAY_IMPORT[layer])
        if layer in COMMAND and in_layer(imp.target, "cosim.mrobot") and not imp.in_function:
            out.append((imp.line, imp.target, "the command imports the application only inside functions"))
        elif not allowed and (module, imp.target) not in PENDING:
            out.append(
                (imp.line, imp.target, f"{layer} may import {', '.join(MAY_IMPORT[layer]) or 'nothing of cosim'}")
            )
    return out


def parsed_modules() -> dict[str, tuple[ast.AST, bool]]:
    return {m: (ast.parse(p.read_text(), str(p)), p.name == "__init__.py") for m, p in cosim_modules().items()}


def test_every_cosim_module_imports_only_the_layers_below_it():
    modules = parsed_modules()
    assert {"cosim.fmi.base", "cosim.model.system", "cosim.engine.master", "cosim.mrobot.scenarios"} <= set(modules)
    known = set(modules)
    wrong = [
        f"{module}:{line}: imports {target} ({why})"
        for module, (tree, is_package) in modules.items()
        for line, target, why in layer_violations(module, tree, is_package, known)
    ]
    assert not wrong, "imports against the layers:\n" + "\n".join(wrong)


def test_the_pending_exceptions_are_still_needed():
    modules = parsed_modules()
    known = set(modules)
    for (module, target), why in PENDING.items():
        tree, is_package = modules[module]
        assert any(i.target == target for i in cosim_imports(module, tree, is_package, known)), (
            f"{module} no longer imports {target}: remove it from PENDING ({why})"
        )


def test_the_layer_check_fails_an_inner_layer_importing_an_outer_one():
    def flagged(module: str, source: str, known=()) -> list:
        return [t for _, t, _ in layer_violations(module, ast.parse(source), known=set(known))]

    # the system description importing the engine, or a ctypes wrapper: refused
    assert flagged("cosim.model.system", "from ..engine.master import Master") == ["cosim.engine.master"]
    assert flagged("cosim.model.system", "from ..fmi import fmi2", known={"cosim.fmi.fmi2"}) == ["cosim.fmi.fmi2"]
    # the description importing the bindings it must not load
    assert flagged("cosim.fmi.description", "from .base import OK") == ["cosim.fmi.base"]
    # the engine importing the application, even inside a function
    assert flagged("cosim.engine.master", "def f():\n    from cosim.mrobot import scenarios") == ["cosim.mrobot"]
    # the results importing the master (more than the observer types)
    assert flagged("cosim.results.stream", "from ..engine.master import Master") == ["cosim.engine.master"]
    # the bindings importing the system description above them
    assert flagged("cosim.fmi.loading", "import cosim.model.system") == ["cosim.model.system"]
    # the command importing the application at module level, not inside a function
    assert flagged("cosim.cli", "from .mrobot.scenarios import SCENARIOS") == ["cosim.mrobot.scenarios"]
    # and what the layers allow passes
    assert flagged("cosim.cli", "def f():\n    from .mrobot.scenarios import SCENARIOS") == []
    assert flagged("cosim.engine.master", "from ..model.schedule import SET\nfrom ..fmi.loading import X") == []
    assert flagged("cosim.mrobot.sweep", "from cosim.engine.master import Master") == []


# ---------------------------------------------------------------------------------- no cycles
def strongly_connected(graph: dict[str, set[str]]) -> list[set[str]]:
    """The strongly connected components of ``graph`` (node: the nodes it points to) with more than
    one node or a node pointing to itself: the import cycles (Tarjan's algorithm)."""
    index, low, stack, on_stack, out = {}, {}, [], set(), []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.add(w)
                if w == v:
                    break
            if len(component) > 1 or v in graph.get(v, ()):
                out.append(component)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def import_graph(modules: dict[str, tuple[ast.AST, bool]]) -> dict[str, set[str]]:
    """Module -> the cosim modules it imports, anywhere in it (a package imported by name is the
    package's __init__)."""
    known = set(modules)
    return {
        m: {i.target for i in cosim_imports(m, tree, is_package, known) if i.target in known}
        for m, (tree, is_package) in modules.items()
    }


def test_no_import_cycle_among_cosim_modules():
    graph = import_graph(parsed_modules())
    assert graph["cosim.fmi.loading"] >= {"cosim.fmi.fmi2", "cosim.fmi.fmi3_scheduled"}
    cycles = strongly_connected(graph)
    assert not cycles, "import cycles:\n" + "\n".join(" <-> ".join(sorted(c)) for c in cycles)


def test_the_cycle_check_finds_a_cycle_with_a_lazy_side():
    assert strongly_connected({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}) == [{"a", "b", "c"}]
    assert strongly_connected({"a": {"a"}}) == [{"a"}]
    # the shape the FMU wrappers had: one imports the other at the top, the other back in a function
    modules = {
        "cosim.fmi.fmi2": (ast.parse("def f():\n    from .fmi3 import Instance3"), False),
        "cosim.fmi.fmi3": (ast.parse("from .fmi2 import Slave"), False),
        "cosim.fmi.base": (ast.parse("import ctypes"), False),
    }
    assert strongly_connected(import_graph(modules)) == [{"cosim.fmi.fmi2", "cosim.fmi.fmi3"}]


# ------------------------------------------------------------------------ what an import loads
def test_the_system_description_loads_no_ctypes_wrapper():
    """Reading system files needs model descriptions, never an FMU binary: importing
    cosim.model.system loads cosim.fmi.description and nothing else of the bindings or above."""
    probe = (
        "import json, sys, cosim.model.system\n"
        "print(json.dumps(sorted(m for m in sys.modules if m.startswith('cosim'))))"
    )
    r = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    loaded = set(json.loads(r.stdout))
    description = ROOT / "cosim" / "fmi" / "description.py"
    own = [m for _, m in imported_modules(ast.parse(description.read_text()))]
    assert not [m for m in own if m == "ctypes" or m.startswith(("fmpy.fmi", "cosim.fmi.fmi"))], own
    assert loaded == {
        "cosim",
        "cosim.fmi",
        "cosim.fmi.description",
        "cosim.locations",
        "cosim.model",
        "cosim.model.input_files",
        "cosim.model.integration",
        "cosim.model.system",
        "cosim.model.units",
    }


# ------------------------------------------------------------------------------ plotting
# Drawing is the application's (cosim/mrobot/plots, matplotlib) and the report page's
# (cosim/results/report.py, which reads plotly.js from the plotly package without importing it):
# the engine and the layers below it, and the results' other modules, import no plotting library.
PLOTTING = ("matplotlib", "plotly", "bokeh")
MAY_PLOT = ("cosim.mrobot", "cosim.results.report")


def test_only_the_application_and_the_report_touch_plotting():
    modules = cosim_modules()
    assert "cosim.results.report" in modules and "cosim.results.summary" in modules
    plotting = [
        f"{m}:{line}: {target}"
        for m, path in modules.items()
        if not any(in_layer(m, allowed) for allowed in MAY_PLOT)
        for line, target in imported_modules(ast.parse(path.read_text(), str(path)))
        if target.split(".")[0] in PLOTTING
    ]
    assert not plotting, "plotting imported outside the application and the report:\n" + "\n".join(plotting)
    report = modules["cosim.results.report"].read_text()
    assert not [t for _, t in imported_modules(ast.parse(report)) if t.split(".")[0] in PLOTTING]


def test_a_run_with_a_results_folder_loads_no_plotting_library():
    """The master, the results folder and the report writer import none (the page's plotly.js is a
    file read from the package)."""
    probe = (
        "import json, sys, cosim.api, cosim.engine.master, cosim.results.folder, cosim.results.report\n"
        f"print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in {PLOTTING!r})))"
    )
    r = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == []
