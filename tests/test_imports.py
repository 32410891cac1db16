"""No import cycle, and the direction of imports that DESIGN.md sets.

Each module of ``bothrow``, ``sims`` and ``studies`` is imported *first*, before any other module
of the project, so a cycle that only bites when a module is the entry point (``a`` imports ``b``
which imports ``a`` back before ``a`` has defined what ``b`` needs) fails here. The fast test
does it in one interpreter, forgetting the project's modules between imports (third-party
libraries stay loaded, which does not change the order in which the project's modules run);
the slow one starts a fresh interpreter per module.
"""

from __future__ import annotations

import ast
import json
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("bothrow", "sims", "studies")


def _modules() -> list[str]:
    out = []
    for package in PACKAGES:
        out.append(package)
        path = [str(ROOT / package)]
        out += [m.name for m in pkgutil.walk_packages(path, prefix=f"{package}.")]
    return sorted(out)


MODULES = _modules()

_PROBE = """
import importlib, json, sys
ours = {packages!r}
result = {{}}
for name in {modules!r}:
    for key in [k for k in sys.modules if k.split(".")[0] in ours]:
        del sys.modules[key]
    try:
        importlib.import_module(name)
    except Exception as exc:
        result[name] = {{"error": f"{{type(exc).__name__}}: {{exc}}"}}
        continue
    result[name] = {{"loaded": sorted(k for k in sys.modules if k.split(".")[0] in ours)}}
print(json.dumps(result))
"""


def _probe(modules: list[str]) -> dict[str, dict[str, object]]:
    code = _PROBE.format(packages=PACKAGES, modules=modules)
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def probed() -> dict[str, dict[str, object]]:
    return _probe(MODULES)


def test_the_walk_finds_the_modules():
    assert {"bothrow.controller", "bothrow.presets", "bothrow.maps.plot", "sims.rim"} <= set(
        MODULES
    )


def test_every_module_imports_first_without_a_cycle(probed):
    failed = {name: r["error"] for name, r in probed.items() if "error" in r}
    assert not failed, failed


def test_bothrow_never_imports_sims_or_studies(probed):
    for name, r in probed.items():
        if name.split(".")[0] == "bothrow":
            outside = [m for m in r["loaded"] if m.split(".")[0] != "bothrow"]
            assert not outside, f"{name} imports {outside}"


def test_models_and_acquisitions_never_import_the_cell_the_store_or_the_cli(probed):
    banned = ("bothrow.cell", "bothrow.store", "bothrow.cli", "bothrow.commands")
    for name, r in probed.items():
        if name.startswith(("bothrow.models", "bothrow.acquisition")):
            bad = [m for m in r["loaded"] if m.startswith(banned)]
            assert not bad, f"{name} imports {bad}"


def test_the_preset_registry_does_not_import_the_controller():
    # Whatever the package's __init__ imports for its public names, the registry itself must
    # not need the controller (nor torch): it is imported here with the package's __init__
    # left out.
    code = (
        "import sys, types, importlib.util\n"
        f"sys.path.insert(0, {str(ROOT)!r})\n"
        "pkg = types.ModuleType('bothrow'); pkg.__path__ = [" + repr(str(ROOT / "bothrow")) + "]\n"
        "sys.modules['bothrow'] = pkg\n"
        "import bothrow.presets\n"
        "print(sorted(k for k in sys.modules if k.startswith('bothrow')))\n"
        "print('torch' in sys.modules)\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True
    )
    names, torch_loaded = done.stdout.strip().splitlines()[-2:]
    assert ast.literal_eval(names) == ["bothrow", "bothrow.errors", "bothrow.presets"]
    assert torch_loaded == "False"


@pytest.mark.slow
@pytest.mark.parametrize("module", MODULES)
def test_every_module_imports_first_in_a_fresh_interpreter(module):
    subprocess.run([sys.executable, "-c", f"import {module}"], cwd=ROOT, check=True)
