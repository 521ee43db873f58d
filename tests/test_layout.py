"""The package layering, module docstrings and self-contained docs, checked over the whole tree."""

from __future__ import annotations

import ast
import importlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("core", "api", "worker")
# which top-level packages each package may import
ALLOWED = {"core": {"core"}, "worker": {"core", "worker"}, "api": {"core", "worker", "api"}}


def _modules() -> list[tuple[str, Path]]:
    out = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            rel = path.relative_to(ROOT).with_suffix("")
            parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
            out.append((".".join(parts), path))
    return out


MODULES = _modules()


def _imported_packages(path: Path) -> set[str]:
    """Top-level names of the project's packages that a module imports (any scope)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        else:
            continue
        found |= {n.split(".")[0] for n in names} & set(PACKAGES)
    return found


def test_every_module_is_found():
    names = {name for name, _ in MODULES}
    assert {"core.kinematics", "worker.engine", "api.main", "core.optim"} <= names


@pytest.mark.parametrize(("name", "path"), MODULES, ids=[n for n, _ in MODULES])
def test_layering(name: str, path: Path):
    package = name.split(".")[0]
    wrong = _imported_packages(path) - ALLOWED[package]
    assert not wrong, (
        f"{name} imports {sorted(wrong)}: {package}/ may import only {ALLOWED[package]}"
    )


@pytest.mark.parametrize(("name", "path"), MODULES, ids=[n for n, _ in MODULES])
def test_module_says_what_it_is_for(name: str, path: Path):
    doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8")))
    assert doc and doc.strip(), f"{name} has no module docstring"


def _module_imports(name: str, path: Path) -> set[str]:
    """The project's modules this module imports, in any scope, ``if TYPE_CHECKING:`` too: a
    circle that only type checkers follow is still a circle in the design."""
    is_package = path.name == "__init__.py"
    here = name if is_package else name.rpartition(".")[0]
    known = {n for n, _ in MODULES}
    # a package that loads its names on first use lists them in its stub (__init__.pyi)
    stub = path.with_suffix(".pyi")
    source = (stub if is_package and stub.exists() else path).read_text(encoding="utf-8")
    found = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = here.rsplit(".", node.level - 1)[0] if node.level > 1 else here
                base = f"{anchor}.{base}" if base else anchor
            # "from pkg import mod" names a module; "from mod import func" names mod
            targets = [
                f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names
            ]
        else:
            continue
        found |= {t for t in targets if t in known and t != name}
    return found


def test_no_import_cycle():
    # modules, not packages: a package's __init__ is a module whose imports are its exports
    graph = {name: _module_imports(name, path) for name, path in MODULES}
    state: dict[str, int] = {}  # 1 on the current path, 2 finished
    cycles: list[list[str]] = []

    def visit(n: str, path: list[str]) -> None:
        state[n] = 1
        for m in sorted(graph[n]):
            if state.get(m) == 1:
                cycles.append([*path[path.index(m) :], m])
            elif m not in state:
                visit(m, [*path, m])
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n, [n])
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


def test_every_module_imports():
    # one fresh interpreter imports them all, as a user's program would; EAGER_IMPORT makes
    # the packages that load their names on first use (lazy_loader) resolve every name now
    code = "import importlib, sys\nfor n in sys.argv[1:]:\n    importlib.import_module(n)\n"
    names = [name for name, _ in MODULES]
    proc = subprocess.run(
        [sys.executable, "-c", code, *names], cwd=ROOT, capture_output=True, text=True,
        timeout=300, env={**os.environ, "EAGER_IMPORT": "1"},
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]


# the numerical libraries the engine loads; the command line must start without them
HEAVY = ("numpy", "scipy", "numba", "trimesh", "matplotlib", "pydantic", "httpx", "celery")
LIGHT = ("core.optim.registry", "core.reachability.modes", "core.workspace.units",
         "core.handoff.formats", "core.run.front_algorithms")  # fmt: skip


def _loaded_after(code: str) -> list[str]:
    probe = f"{code}\nimport sys\nprint(sorted(m for m in {HEAVY!r} if m in sys.modules))"
    proc = subprocess.run(
        [sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, timeout=120,
        check=True,
    )  # fmt: skip
    return ast.literal_eval(proc.stdout.strip().splitlines()[-1])


def test_the_command_line_starts_without_the_engine():
    # every command's parser is built (crdesign --help) before any engine library loads
    assert _loaded_after("import api.cli\napi.cli.build_parser()") == []
    for name in LIGHT:
        assert _loaded_after(f"import {name}") == [], name
    # and the probe does see a heavy import: the registry's classes are the engine's
    assert "numpy" in _loaded_after("import core.optim\ncore.optim.ALGORITHMS['eda'].cls")


def test_the_api_starts_without_the_statistics_and_the_optimisers():
    """The HTTP API's start (a restarted API's downtime) imports no scipy.stats (a second
    of it on a loaded machine), no optimiser library and no plotting; the probe sees them
    once a sampling run needs them."""
    probe = "import api.main\nimport sys\nprint([m for m in {mods!r} if m in sys.modules])"
    mods = ("scipy.stats", "pymoo", "cma", "matplotlib")
    proc = subprocess.run([sys.executable, "-c", probe.format(mods=mods)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120, check=True)  # fmt: skip
    assert ast.literal_eval(proc.stdout.strip().splitlines()[-1]) == []
    sampled = "import core.kinematics.sampling as s\ns._unit_sobol(0, 2, 8)\n" + probe
    proc = subprocess.run([sys.executable, "-c", sampled.format(mods=mods)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120, check=True)  # fmt: skip
    assert ast.literal_eval(proc.stdout.strip().splitlines()[-1]) == ["scipy.stats"]


def test_the_light_registry_names_the_classes_it_makes():
    from core.optim import ALGORITHMS, EDA, GA, ScreenedCMA

    assert ALGORITHMS["eda"].cls is EDA and ALGORITHMS["ga-select"].cls is GA
    assert ALGORITHMS["cma-screen"].cls is ScreenedCMA
    # a saved state names its class by the class's algorithm, which resume looks up here
    assert all(ALGORITHMS[a.cls.algorithm].cls is a.cls for a in ALGORITHMS.values())
    assert all(isinstance(a.make([0.0, 0.0], [1.0, 1.0], population=4), a.cls)
               for a in ALGORITHMS.values() if not a.select)  # fmt: skip


def test_the_shipped_entry_point_is_a_function():
    import tomllib

    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    module, _, func = scripts["crdesign"].partition(":")
    assert callable(getattr(importlib.import_module(module), func))


def test_docs_and_code_cite_nothing_outside_the_repository():
    tracked = subprocess.run(
        ["git", "ls-files", "README.md", "docs", *PACKAGES, "deploy", "tests"],
        cwd=ROOT, capture_output=True, text=True, check=True,
    ).stdout.split()  # fmt: skip
    here = Path(__file__).relative_to(ROOT).as_posix()
    bad = []
    for rel in tracked:
        if rel == here or not rel.endswith((".py", ".md", ".js", ".html", ".yml", ".yaml")):
            continue
        text = (ROOT / rel).read_text(encoding="utf-8", errors="replace")
        for needle in ("DESIGN.md", "../shared", "shared/seed"):
            if needle in text:
                bad.append(f"{rel}: {needle}")
    assert not bad, "cite docs/METHOD.md instead:\n" + "\n".join(bad)
