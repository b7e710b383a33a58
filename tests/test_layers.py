"""The package's layers, read from the source: ``hdl`` <- ``sim`` <- ``gen``, no import ring between
any two modules (function-local imports count), and ``docs/modules.md`` listing every module that
exists and none that does not."""

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = {"hdl": 0, "sim": 1, "gen": 2}


def _modules():
    """``{"hdl.cordic": path, "sim.golden": path (its __init__), ...}``"""
    found = {}
    for layer in LAYERS:
        for path in sorted((ROOT / layer).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            found[".".join(parts)] = path
    return found


MODULES = _modules()


def _imports(module, path):
    """Project modules that ``module`` imports, anywhere in its source."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    targets = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(up + ([base] if base else []))
            names = [f"{base}.{a.name}" for a in node.names] + [base]
        else:
            continue
        for name in names:
            name = name.removeprefix("robocordic.")
            while name and name not in MODULES:
                name = name.rpartition(".")[0]
            if name and name != module:
                targets.add(name)
    return targets


GRAPH = {m: _imports(m, p) for m, p in MODULES.items()}


def test_the_walk_sees_the_package():
    assert {"hdl.cordic", "sim.bitexact.cordic", "gen.cli"} <= set(MODULES)
    assert {"hdl.cordic_serial", "hdl.cordic_unrolled"} <= GRAPH["hdl.cordic"]


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_run_down_the_layers(module):
    up = [t for t in GRAPH[module] if LAYERS[t.split(".")[0]] > LAYERS[module.split(".")[0]]]
    assert not up, f"{module} imports a higher layer: {up}"


def test_no_import_rings():
    # depth-first search for a back edge; reports one ring
    state, stack = {}, []

    def visit(m):
        state[m] = "open"
        stack.append(m)
        for t in sorted(GRAPH[m]):
            if state.get(t) == "open":
                ring = stack[stack.index(t):] + [t]
                pytest.fail("import ring: " + " -> ".join(ring))
            if t not in state:
                visit(t)
        stack.pop()
        state[m] = "done"

    for m in sorted(GRAPH):
        if m not in state:
            visit(m)


def test_module_map_lists_every_module():
    text = (ROOT / "docs" / "modules.md").read_text()
    listed = set()
    for section, layer in (("robocordic.hdl", "hdl"), ("robocordic.sim", "sim"), ("robocordic.gen", "gen")):
        body = text.split(f"## `{section}`", 1)[1].split("\n## ", 1)[0]
        for cell in re.findall(r"^\| ([^|]+) \|", body, re.M):
            listed |= {f"{layer}.{name}" for name in re.findall(r"`([\w.]+)`", cell)}
    packages = {m for m, p in MODULES.items() if p.name == "__init__.py"}
    assert listed == set(MODULES) - packages
