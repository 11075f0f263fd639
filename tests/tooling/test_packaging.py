"""What the product imports is what pyproject.toml declares: every third-party module of cosim/ and
models_src/ (function-level imports included) comes from a distribution of the dependencies or of an
extra, and a command that needs an extra says which one when it is missing, before anything runs."""

from __future__ import annotations

import ast
import functools
import importlib.metadata
import re
import sys
import tomllib

import pytest

from cosim import cli
from helpers import ROOT
from helpers.imports import imported_modules, product_files

PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
PROJECT = PYPROJECT["project"]["name"]


# module -> the distributions that provide it (a scan of every installed distribution: once)
providers = functools.cache(importlib.metadata.packages_distributions)


def normalized(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def requirement(text: str) -> tuple[str, set[str]]:
    """(distribution, extras) of a requirement string such as 'dask[distributed]>=2024.1'."""
    match = re.match(r"\s*([A-Za-z0-9][A-Za-z0-9._-]*)\s*(?:\[([^\]]*)\])?", text)
    return normalized(match[1]), {normalized(e) for e in (match[2] or "").split(",") if e.strip()}


def distributions(text: str) -> set[str]:
    """The distributions a requirement installs: its own and those its extras add (one level, as
    'dask[distributed]' adds distributed); this project's own extras expanded from pyproject.toml."""
    name, extras = requirement(text)
    if name == normalized(PROJECT):
        return {d for e in extras for r in PYPROJECT["project"]["optional-dependencies"][e] for d in distributions(r)}
    found = {name}
    try:
        requires = importlib.metadata.requires(name) or []
    except importlib.metadata.PackageNotFoundError:  # not installed here: what it adds is unknown
        return found
    for extra_requirement in requires:
        marker = re.search(r"""extra\s*==\s*["']([^"']+)["']""", extra_requirement)
        if marker and normalized(marker[1]) in extras:
            found.add(requirement(extra_requirement)[0])
    return found


def declared() -> dict[str, str]:
    """distribution -> where pyproject.toml declares it ('dependencies' or 'extra NAME')."""
    where = {requirement(r)[0]: "dependencies" for r in PYPROJECT["project"]["dependencies"]}
    for extra, requirements in PYPROJECT["project"]["optional-dependencies"].items():
        for r in requirements:
            for d in distributions(r):
                where.setdefault(d, f"extra {extra}")
    return where


def third_party_imports() -> dict[str, list[str]]:
    """Top-level module -> 'file:line' of each import of it in the product, for every module that is
    neither the standard library's nor the checkout's own (a package of the root, or a module beside
    the importing file, as models_src/tools/ import each other)."""
    found: dict[str, list[str]] = {}
    for path in product_files():
        for line, module in imported_modules(ast.parse(path.read_text(), str(path))):
            top = module.split(".")[0]
            own = (ROOT / top).is_dir() or (path.parent / f"{top}.py").is_file() or (path.parent / top).is_dir()
            if top not in sys.stdlib_module_names and not own:
                found.setdefault(top, []).append(f"{path.relative_to(ROOT)}:{line}")
    return found


def test_every_third_party_module_the_product_imports_is_declared():
    imports = third_party_imports()
    assert {"numpy", "fmpy", "dask", "lxml"} <= imports.keys()  # the scan sees the product's imports
    by_module = providers()
    where = declared()
    undeclared = [
        f"{module} ({', '.join(by_module.get(module, ['no installed distribution']))}), imported at {at[0]}"
        for module, at in sorted(imports.items())
        if not {normalized(d) for d in by_module.get(module, [])} & where.keys()
    ]
    assert not undeclared, "imported but declared in no dependency or extra of pyproject.toml:\n" + "\n".join(
        undeclared
    )


def test_the_scan_tells_the_checkouts_own_modules_from_third_party_ones():
    imports = third_party_imports()
    assert "fmugen" not in imports and "cosim" not in imports  # models_src/tools/fmugen.py, the package
    assert "json" not in imports and "tomllib" not in imports


@pytest.mark.parametrize("what", sorted(cli.EXTRAS))
def test_each_extra_a_command_names_installs_what_it_needs(what):
    module, extra = cli.EXTRAS[what]
    requirements = PYPROJECT["project"]["optional-dependencies"][extra]
    provided = {d for r in requirements for d in distributions(r)}
    needed = {normalized(d) for d in providers()[module]}
    assert needed <= provided, (what, extra, requirements)


def test_a_sweep_without_its_extra_says_which_extra_to_install(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "distributed", None)  # as if not installed: find_spec gives None
    assert cli.main(["sweep", "--runs", "1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: `sweep` needs the 'sweep' extra") and "pip install 'mrobot-cosim[sweep]'" in err, err


def test_an_ssp_export_without_its_extra_says_which_extra_to_install(monkeypatch, capsys, tmp_path):
    monkeypatch.setitem(sys.modules, "lxml", None)
    assert cli.main(["draw_m", "--export-ssp", str(tmp_path / "draw_m.ssp")]) == 2
    err = capsys.readouterr().err
    assert "`--export-ssp` needs the 'ssp' extra" in err and "pip install 'mrobot-cosim[ssp]'" in err, err
    assert not list(tmp_path.iterdir())  # nothing written
