"""The import contract: data flows one way through the layers, with no cycles.

Every import of the package's modules is read from the source (module level and inside
functions alike), so an import added to reach back up fails here, in CI.
"""

from __future__ import annotations

import ast
import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGE = os.path.join(ROOT, "pbvs_redundant")

#: Bottom to top. A module may import from its own layer and the ones below, never above.
LAYERS = [
    ["exceptions", "se3", "version"],
    ["robot", "camera", "target", "obstacles", "gains", "chains", "tasks"],
    ["control"],
    ["compiled"],
    ["physics", "vision"],
    ["simulation"],
    ["visualization"],
    ["experiments"],
    ["cli", "bench", "__main__", "__init__"],
]


def _modules() -> dict[str, str]:
    """Dotted name (without the package prefix) -> file, for every module of the package."""
    found = {}
    for folder, _, files in os.walk(PACKAGE):
        for name in files:
            if name.endswith(".py"):
                rel = os.path.relpath(os.path.join(folder, name), PACKAGE)[:-3].replace(os.sep, ".")
                found[rel.removesuffix(".__init__") if rel != "__init__" else "__init__"] = os.path.join(folder, name)
    return found


MODULES = _modules()


def _layer(module: str) -> int:
    top = module.split(".")[0]
    for i, names in enumerate(LAYERS):
        if top in names:
            return i
    raise AssertionError(f"module {module!r} is in no layer of tests/test_layout.py: add it to LAYERS")


def _imports(module: str) -> set[str]:
    """The package modules that ``module`` imports (relative and absolute, anywhere in it)."""
    path = MODULES[module]
    is_package = path.endswith("__init__.py")
    here = [] if module == "__init__" else module.split(".")
    base = here if is_package else here[:-1]
    out = set()
    for node in ast.walk(ast.parse(open(path, encoding="utf-8").read())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                parts = base[: len(base) - (node.level - 1)] + (node.module.split(".") if node.module else [])
            elif node.module and node.module.split(".")[0] == "pbvs_redundant":
                parts = node.module.split(".")[1:]
            else:
                continue
            target = ".".join(parts) or "__init__"
            for alias in node.names:
                sub = f"{target}.{alias.name}" if target != "__init__" else alias.name
                out.add(sub if sub in MODULES else target)
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "pbvs_redundant":
                    out.add(".".join(alias.name.split(".")[1:]) or "__init__")
    out.discard(module)
    MISSING.update((module, m) for m in out if m not in MODULES and m != "__init__")
    return {m for m in out if m in MODULES or m == "__init__"}


#: (importer, target) pairs whose target is no module of the package: a mistyped relative import.
MISSING: set[tuple[str, str]] = set()
GRAPH = {m: _imports(m) for m in MODULES}


def test_every_package_import_names_a_module_that_exists():
    """An import inside a function runs only when it is reached: check each one resolves."""
    assert not MISSING, sorted(MISSING)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_only_from_its_own_layer_and_below(module):
    mine = _layer(module)
    upward = sorted(m for m in GRAPH[module] if _layer(m) > mine)
    assert not upward, f"{module} (layer {LAYERS[mine]}) imports from higher layers: {upward}"


def test_control_never_imports_the_compiled_code():
    """The controllers ask an adapter for their compiled step; compiled/ stays optional."""
    offenders = {m: sorted(i for i in GRAPH[m] if i.startswith("compiled")) for m in MODULES if m.startswith("control")}
    assert not any(offenders.values()), offenders


def test_no_import_cycles():
    index, low, stack, on_stack, cycles = {}, {}, [], set(), []
    counter = [0]

    def visit(v):  # Tarjan's strongly connected components
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in GRAPH.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in sorted(GRAPH):
        if v not in index:
            visit(v)
    # A package's __init__ re-exports its modules; it is not part of a cycle.
    cycles = [c for c in cycles if not all(m.endswith("__init__") or "." not in m for m in c)]
    assert not cycles, f"import cycles: {cycles}"


def test_no_module_shadows_the_standard_library():
    """A module run as a file (visualization/server_process.py) has its folder on sys.path:
    a neighbour named like a standard module (html.py) would replace it."""
    shadowing = sorted(m for m in MODULES if m.split(".")[-1] in sys.stdlib_module_names)
    assert not shadowing, shadowing


def test_both_controllers_follow_the_controller_protocol(planar):
    """What the simulation reads of a controller is the protocol, for both of the package's."""
    import pbvs_redundant as pb
    from pbvs_redundant.control.kinematic import KinematicController
    from pbvs_redundant.control.protocol import Controller

    gains = pb.Gains.create(planar.n, K_xi=20.0, K_c=100.0, K_e=50.0, W_c=0.1, W_e=1.0)
    estimator = pb.ExactEstimator()
    reference = pb.make_pose([0, 0, -0.8])
    passivity = pb.PassivityController(planar, gains, reference, estimator)
    kinematic = KinematicController(planar, gains, reference, estimator, 50.0, [0.35, 0.52, 0.35, 0.0])
    assert isinstance(passivity, Controller) and passivity.passive
    assert isinstance(kinematic, Controller) and not kinematic.passive
