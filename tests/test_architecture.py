"""The folder listing is the architecture: every sub-package of src/cosim_opt is a layer, and
imports only point down (or within a layer); no module imports another's private names, no
module is over 400 lines, and no function is left untyped (mypy's disallow_untyped_defs)."""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "cosim_opt"
# lowest first; the modules at the package's root: errors and files under everything, the
# public façade (__init__) and the command line over everything
LAYERS = ["errors", "files", "fmi", "problem", "execution", "optimisers", "outputs", "campaigns", "cli"]
TOP = {"__init__"}


def layer_of(module: str) -> str:
    """'cosim_opt.problem.study' -> 'problem'."""
    return module.split(".")[1]


def modules() -> dict[str, Path]:
    found = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        found[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return found


def imports_of(module: str, path: Path) -> list[tuple[str, list[str], int]]:
    """(imported cosim_opt module, names taken from it, line) for every import in the module."""
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    result = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            result += [(a.name, [], node.lineno) for a in node.names if a.name.startswith("cosim_opt")]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.startswith("cosim_opt"):
                result.append((target, [a.name for a in node.names], node.lineno))
    return result


def test_every_module_is_in_a_layer():
    stray = [m for m in modules() if m != "cosim_opt" and layer_of(m) not in LAYERS]
    assert not stray, f"modules outside the layers {LAYERS}: {stray}"


def test_imports_point_down_the_layers():
    all_modules = modules()
    upward = []
    for module, path in all_modules.items():
        if module == "cosim_opt":
            continue
        here = LAYERS.index(layer_of(module))
        for target, names, line in imports_of(module, path):
            targets = [target] if target in all_modules else []
            targets += [f"{target}.{n}" for n in names if f"{target}.{n}" in all_modules]
            for t in targets or [target]:
                if t == "cosim_opt":
                    if set(names) - {"__version__"}:
                        upward.append(f"{module}:{line} imports {names} from the façade")
                    continue
                if LAYERS.index(layer_of(t)) > here:
                    upward.append(f"{module}:{line} imports {t} (layer {layer_of(t)} is above {layer_of(module)})")
    assert not upward, "\n".join(upward)


def test_no_module_imports_another_modules_private_names():
    private = [f"{module}:{line} takes {n} from {target}"
               for module, path in modules().items()
               for target, names, line in imports_of(module, path)
               for n in names if n.startswith("_") and n != "__version__"]
    assert not private, "\n".join(private)


def test_no_module_reaches_into_another_modules_private_names():
    """`from cosim_opt.outputs import report` then `report._table_html(...)` counts too."""
    all_modules = modules()
    private = []
    for module, path in all_modules.items():
        aliases = {}
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("cosim_opt"):
                aliases.update({a.asname or a.name: a.name for a in node.names
                                if f"{node.module}.{a.name}" in all_modules})
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in aliases \
                    and node.attr.startswith("_") and not node.attr.startswith("__"):
                private.append(f"{module}:{node.lineno} uses {node.value.id}.{node.attr}")
    assert not private, "\n".join(private)


def test_no_import_circle_between_modules():
    all_modules = modules()
    graph = {m: {t for target, names, _ in imports_of(m, p)
                 for t in [target, *(f"{target}.{n}" for n in names)] if t in all_modules and t != m
                 and t != "cosim_opt"}
             for m, p in all_modules.items() if m != "cosim_opt"}
    state: dict[str, int] = {}

    def visit(m: str, path: list[str]) -> list[str] | None:
        state[m] = 1
        for t in sorted(graph.get(m, ())):
            if state.get(t) == 1:
                return path + [m, t]
            if t not in state and (cycle := visit(t, path + [m])):
                return cycle
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state:
            cycle = visit(m, [])
            assert cycle is None, " -> ".join(cycle)


def test_no_module_is_over_400_lines():
    long = {m: n for m, p in modules().items() if (n := len(p.read_text().splitlines())) > 400}
    assert not long, long


def test_fmpy_is_imported_only_in_fmi():
    """FMPy is the FMI layer's library: the layers above reach FMUs only through fmi/."""
    outside = []
    for module, path in modules().items():
        if module == "cosim_opt" or layer_of(module) == "fmi":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level else []
            outside += [f"{module}:{node.lineno} imports {n}" for n in names if n.split(".")[0] == "fmpy"]
    assert not outside, "\n".join(outside)


def documented_modules() -> dict[str, set[str]]:
    """docs/ARCHITECTURE.md's layer table: sub-package -> the modules its last column names."""
    import re
    table = (PACKAGE.parents[1] / "docs" / "ARCHITECTURE.md").read_text()
    rows = {}
    for line in table.splitlines():
        if match := re.match(r"\| `([a-z_]+)/` \|.*\|(.*)\|\s*$", line):
            rows[match.group(1)] = set(re.findall(r"`([a-z_]+(?:\.js)?)`", match.group(2)))
    return rows


def test_the_architecture_page_lists_every_module_of_every_layer_and_no_other():
    documented = documented_modules()
    assert set(documented) == {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").exists()}
    for package, names in documented.items():
        folder = PACKAGE / package
        present = {p.stem for p in folder.glob("*.py") if p.stem != "__init__"} | {p.name for p in folder.glob("*.js")}
        assert names == present, f"docs/ARCHITECTURE.md, {package}/: missing {sorted(present - names)}, " \
                                 f"no such module {sorted(names - present)}"


def top_level_imports(path: Path) -> list[tuple[str, int]]:
    """(module, line) of every import a module makes as it loads (not those inside functions)."""
    found = []
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.Import):
            found += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            found += [(node.module, node.lineno)] + [(f"{node.module}.{a.name}", node.lineno) for a in node.names]
    return found


def test_no_module_loads_scipy_stats_with_itself():
    """scipy.stats costs a process ~0.45 s and ~40 MB to import: every worker, and every Dask
    worker's simulating child, loads the study's modules, robust or not. It is imported where
    samples are drawn."""
    loaded = [f"{module}:{line}" for module, path in modules().items() for name, line in top_level_imports(path)
              if name == "scipy.stats" or name.startswith("scipy.stats.")]
    assert loaded == []


@pytest.mark.slow
def test_a_worker_process_loads_neither_scipy_nor_pymoo():
    """What a local worker and a Dask worker's simulating child import to simulate a design
    (execution.local, the evaluator) leaves out scipy (its stats: ~0.45 s and ~40 MB a process)
    and pymoo: checked in a fresh interpreter, so that an import made indirectly counts too."""
    code = ("import sys, cosim_opt.execution.local, cosim_opt.problem.evaluator; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('scipy', 'pymoo')))")
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert loaded.strip() == "[]"
