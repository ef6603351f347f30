"""Each FMU carries exactly the modules it imports, under its private package names.

:func:`fmu_build.packaging.plan_bundle` computes, from the shell's imports,
which modules an FMU bundles and their private names; these tests read every
built FMU's zip against that plan, check that no build-time module and no
plainly named package travels, that each source comes with its bytecode for
the build's CPython (checked against the source's hash, so that no process
compiles it again) but for those mypyc compiled, and that the import rewriting keeps each import form's
meaning and refuses those it cannot follow.
"""

from __future__ import annotations

import ast
import importlib.machinery
import importlib.util
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest

import build
from fmu_build.packaging import plan_bundle
from fmu_build.renaming import ImportRewriteError, import_closure, rename_imports

ROOT = Path(__file__).resolve().parents[1]
SUFFIX = importlib.machinery.EXTENSION_SUFFIXES[0]
PLAIN = ("fmu_kit", "track_fmu", "vehicle_fmus", "pythonfmu")
BUILD_TIME = ("fmu_build.packaging", "fmu_build.shim", "cosim.host", "fmu_build.model_description",
              "fmu_build.renaming", "fmu_build.compiling", "track_cosim.verify_track", "track_cosim.cli",
              "track_cosim.sweep", "cosim.master", "cosim_bench.bench", "cosim.ssp",
              "track_cosim.building",
              "pythonfmu.csvbuilder", "pythonfmu.deploy", "pythonfmu.__main__", "pythonfmu.builder")


@pytest.mark.parametrize("identifier, shell, packages", build.FMUS, ids=[row[0] for row in build.FMUS])
def test_the_fmu_carries_exactly_its_import_closure(built_fmus, identifier, shell, packages):
    plan = plan_bundle(shell, identifier, [ROOT / p for p in packages], build.COMPILED)
    with zipfile.ZipFile(built_fmus[identifier]) as fmu:
        resources = [name.removeprefix("resources/") for name in fmu.namelist() if name.startswith("resources/")]
    sources = {plan.resource(module) for module in plan.modules}
    compiled = {plan.resource(module) for module in plan.compiled}  # the extension is imported, never a pyc
    bytecode = {source: importlib.util.cache_from_source(source)
                for source in sources - compiled | {f"{plan.entry_name}.py"}}
    in_packages = {name for name in resources if "/" in name and not name.startswith("__pycache__/")}
    expected = sources | {bytecode[source] for source in sources - compiled}
    expected |= {plan.resource(module).removesuffix(".py") + SUFFIX for module in plan.compiled}
    assert in_packages == expected
    with zipfile.ZipFile(built_fmus[identifier]) as fmu:
        for source, pyc in bytecode.items():  # PEP 552: flags 0b11 (checked hash), then the source's hash
            header = fmu.read(f"resources/{pyc}")[:16]
            assert header[:4] == importlib.util.MAGIC_NUMBER and int.from_bytes(header[4:8], "little") == 0b11
            assert header[8:] == importlib.util.source_hash(fmu.read(f"resources/{source}")), source
    assert f"{plan.entry_name}.py" in resources and bytecode[f"{plan.entry_name}.py"] in resources
    assert {name.split("/")[0] for name in in_packages} <= set(plan.renames.values())
    assert not [name for name in resources if name.split("/")[0].split(".")[0] in PLAIN]
    for module in BUILD_TIME:
        assert module not in plan.modules
        top, _, rest = module.partition(".")
        assert top not in plan.renames or not [name for name in in_packages if name.startswith(f"{plan.renames[top]}/{rest}.")], module
    with zipfile.ZipFile(built_fmus[identifier]) as fmu:
        assert fmu.read("resources/slavemodule.txt").decode().strip() == plan.entry_name


def test_two_fmus_from_the_same_packages_get_different_names():
    plans = [plan_bundle(shell, identifier, [ROOT / p for p in packages]) for identifier, shell, packages in build.FMUS]
    names = [set(plan.renames.values()) | {plan.entry_name} for plan in plans]
    assert all(a.isdisjoint(b) for k, a in enumerate(names) for b in names[k + 1:])


def test_every_import_form_keeps_its_meaning_under_the_private_name(tmp_path):
    package = tmp_path / "_private_pkg"
    (package / "sub").mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "sub" / "__init__.py").write_text("from .leaf import VALUE\n")
    (package / "sub" / "leaf.py").write_text("VALUE = 3\n")
    source = "\n".join([
        "import pkg",
        "import pkg.sub.leaf",
        "import pkg.sub.leaf as leaf, math",
        "from pkg.sub import VALUE",
        "from  pkg . sub . leaf import (VALUE as V,",
        "                              VALUE as W)",
        "import importlib",
        "def late():",
        "    from pkg.sub.leaf import VALUE",
        "    return VALUE, importlib.import_module('pkg.sub.leaf').VALUE",
        "print(pkg.sub.leaf.VALUE, leaf.VALUE, VALUE, V, W, *late(), math.pi > 3, __name__)",
    ]) + "\n"
    renamed = rename_imports(source, {"pkg": "_private_pkg"})
    assert renamed.count("\n") == source.count("\n")
    imported = [alias.name for node in ast.walk(ast.parse(renamed)) if isinstance(node, ast.Import)
                for alias in node.names]
    imported += [node.module for node in ast.walk(ast.parse(renamed)) if isinstance(node, ast.ImportFrom)]
    assert not [name for name in imported if name.split(".")[0] == "pkg"]
    (tmp_path / "script.py").write_text(renamed)
    done = subprocess.run([sys.executable, "script.py"], cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["3"] * 7 + ["True", "__main__"]


@pytest.mark.parametrize("source", [
    "from pkg import *\n",
    "import importlib\nimportlib.import_module(name)\n",
    "__import__('.sub', globals())\n",
    "import pkg.missing\n",
], ids=["star import from a package", "computed dynamic import", "relative dynamic import", "missing module"])
def test_an_import_that_cannot_be_followed_fails_the_build(tmp_path, source):
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "__init__.py").write_text("")
    with pytest.raises(ImportRewriteError):
        import_closure(source, {"pkg": tmp_path / "pkg"})


def test_an_import_split_over_lines_is_refused():
    with pytest.raises(ImportRewriteError):
        rename_imports("import pkg.\\\n    sub\n", {"pkg": "_private_pkg"})


@pytest.mark.parametrize("identifier", [identifier for identifier, _, _ in build.FMUS])
def test_the_fmu_carries_its_documentation_naming_every_variable_with_its_unit(identifier, built_fmus):
    """documentation/index.html (FMI 2.0 section 2.4): every variable of the model description, its unit, range."""
    from html.parser import HTMLParser

    with zipfile.ZipFile(built_fmus[identifier]) as z:
        page = z.read("documentation/index.html").decode("utf-8")
        root = ET.fromstring(z.read("modelDescription.xml"))

    class Rows(HTMLParser):
        def __init__(self):
            super().__init__()
            self.rows, self.cell = [], None

        def handle_starttag(self, tag, attrs):
            if tag == "tr":
                self.rows.append([])
            elif tag == "td":
                self.cell = ""

        def handle_endtag(self, tag):
            if tag == "td":
                self.rows[-1].append(self.cell)
                self.cell = None

        def handle_data(self, data):
            if self.cell is not None:
                self.cell += data

    parser = Rows()
    parser.feed(page)
    rows = {row[0]: row for row in parser.rows if row}
    for vr, v in enumerate(root.find("ModelVariables")):
        row = rows[v.get("name")]
        real = v.find("Real")
        assert row[1] == str(vr) == v.get("valueReference") and row[2] == v.get("causality")
        if real is not None:
            assert row[3] == real.get("unit") and (real.get("min") is None) == (row[5] == "")
    assert len(rows) == len(root.find("ModelVariables"))
    assert "Model Exchange" in page and root.get("description") in page
