"""The README's first set-up command installs everything the README's examples use."""

from __future__ import annotations

import ast
import json
import os
import re
import sys

import pytest

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    tomllib = pytest.importorskip("tomli")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
README = os.path.join(ROOT, "README.md")
NOTEBOOKS = os.path.join(ROOT, "notebooks")

#: What the README's examples need beyond Python: the 3D views (`run --html`, `view`, the
#: notebooks' SceneViewer), the compiled step, `batch --executor dask`, and `jupyter lab`.
USED_BY_THE_README = {"meshcat", "numba", "dask", "jupyterlab", "ipykernel"}


def _project():
    with open(os.path.join(ROOT, "pyproject.toml"), "rb") as fh:
        return tomllib.load(fh)["project"]


def _name(requirement: str) -> str:
    return re.split(r"[\s<>=!~;\[]", requirement.strip(), maxsplit=1)[0].lower().replace("_", "-")


def _installed_by(extras: set[str]) -> set[str]:
    """Distribution names that ``pip install ".[extras]"`` asks for directly (extras resolved)."""
    project = _project()
    names = {_name(r) for r in project["dependencies"]}
    todo, seen = list(extras), set()
    while todo:
        extra = todo.pop()
        if extra in seen:
            continue
        seen.add(extra)
        assert extra in project["optional-dependencies"], f"the README installs an unknown extra {extra!r}"
        for req in project["optional-dependencies"][extra]:
            inner = re.fullmatch(r"pbvs[-_]redundant\[([^\]]+)\]", req.strip())
            if inner:
                todo += [e.strip() for e in inner.group(1).split(",")]
            else:
                names.add(_name(req))
    return names


def _readme_commands() -> list[str]:
    text = open(README, encoding="utf-8").read()
    blocks = re.findall(r"```bash\n(.*?)```", text, flags=re.S)
    return [line for block in blocks for line in block.splitlines() if "pip install" in line]


def _extras(command: str) -> set[str]:
    match = re.search(r'pip install -e "\.\[([^\]]*)\]"', command)
    assert match, f"the set-up command {command!r} does not install the project with extras"
    return {e.strip() for e in match.group(1).split(",")}


def test_the_first_command_installs_what_the_examples_use():
    first = _readme_commands()[0]
    assert "pbvs-redundant reproduce" in first  # the main job
    missing = USED_BY_THE_README - _installed_by(_extras(first))
    assert not missing, f"the README's first command does not install {sorted(missing)}"


def test_the_3d_view_is_a_core_dependency():
    assert "meshcat" in {_name(r) for r in _project()["dependencies"]}


def test_the_readme_says_how_to_open_the_notebooks():
    assert "jupyter lab notebooks/" in open(README, encoding="utf-8").read()


def _notebook_imports() -> set[str]:
    modules = set()
    for name in sorted(os.listdir(NOTEBOOKS)):
        if not name.endswith(".ipynb"):
            continue
        with open(os.path.join(NOTEBOOKS, name), encoding="utf-8") as fh:
            cells = json.load(fh)["cells"]
        for cell in cells:
            if cell["cell_type"] != "code":
                continue
            for node in ast.walk(ast.parse("".join(cell["source"]))):
                if isinstance(node, ast.Import):
                    modules |= {a.name.split(".")[0] for a in node.names}
                elif isinstance(node, ast.ImportFrom) and node.level == 0:
                    modules.add(node.module.split(".")[0])
    return modules


def test_every_notebook_import_comes_with_the_first_command():
    """Each module a notebook imports is the stdlib's, the package's, or installed by the first
    command (directly, or as a dependency of what it installs)."""
    from importlib import metadata

    wanted = _installed_by(_extras(_readme_commands()[0]))
    closure, todo = set(), list(wanted)
    while todo:
        name = todo.pop()
        if name in closure:
            continue
        closure.add(name)
        try:
            requires = metadata.requires(name) or []
        except metadata.PackageNotFoundError:
            continue
        todo += [_name(r) for r in requires if "extra ==" not in r]
    provided = set()  # top-level modules of those distributions (cmeel wheels nest theirs)
    for name in closure:
        try:
            files = metadata.distribution(name).files or []
        except metadata.PackageNotFoundError:
            continue
        for path in files:
            tail = str(path).rsplit("site-packages/", 1)[-1]
            provided.add(tail.split("/", 1)[0].removesuffix(".py").split(".")[0])
    for module in sorted(_notebook_imports()):
        if module in sys.stdlib_module_names or module == "pbvs_redundant":
            continue
        assert module in provided, f"notebooks import {module!r}, which the README's first command does not install"
