"""The numba cache follows the sources: a changed callee or layout drops the stale cache."""

from __future__ import annotations

import os

import pytest

pytest.importorskip("numba")

from pbvs_redundant import compiled  # noqa: E402


def test_the_digest_covers_the_layout_and_the_objective_kinds():
    names = {os.path.relpath(p, os.path.dirname(os.path.dirname(compiled.__file__))) for p in compiled.SOURCES}
    assert {"control/layout.py", "tasks/base.py", "compiled/torque.py", "compiled/step.py"} <= names


def test_a_changed_source_drops_the_cache_once(tmp_path, monkeypatch):
    source = tmp_path / "callee.py"
    source.write_text("x = 1\n")
    cache = tmp_path / "__pycache__"
    cache.mkdir()
    (cache / "step.controller_step-40.py311.nbi").write_text("stale index")
    (cache / "step.controller_step-40.py311.1.nbc").write_text("stale code")
    monkeypatch.setattr(compiled, "SOURCES", [str(source)])
    monkeypatch.setattr(compiled, "_STAMP", str(cache / "compiled-sources.crc32"))
    assert compiled.drop_stale_cache()  # no stamp yet: the cache is of unknown sources
    assert sorted(os.listdir(cache)) == ["compiled-sources.crc32"]
    (cache / "step.controller_step-40.py311.nbi").write_text("fresh index")
    assert not compiled.drop_stale_cache()  # same sources: the cache stays
    assert "step.controller_step-40.py311.nbi" in os.listdir(cache)
    source.write_text("x = 2\n")  # a callee edited
    assert compiled.drop_stale_cache()
    assert sorted(os.listdir(cache)) == ["compiled-sources.crc32"]


def test_the_digest_covers_every_file_the_compiled_code_imports_from():
    # numba freezes the globals a compiled function imports (DONE, the slot enums, the
    # objective kinds): every package file compiled/ imports from must be in the digest.
    import re

    package = os.path.dirname(os.path.dirname(compiled.__file__))
    sources = {os.path.normpath(p) for p in compiled.SOURCES}
    for name in os.listdir(os.path.dirname(compiled.__file__)):
        if not name.endswith(".py"):
            continue
        with open(os.path.join(os.path.dirname(compiled.__file__), name), encoding="utf-8") as fh:
            for module in re.findall(r"^\s*from \.\.([\w.]+) import", fh.read(), re.M):
                path = os.path.normpath(os.path.join(package, *module.split("."))) + ".py"
                if os.path.exists(path):
                    assert path in sources, f"compiled/{name} imports {module}, not in compiled.SOURCES"
