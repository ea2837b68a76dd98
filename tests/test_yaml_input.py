"""YAML as the package reads it: a key given twice is refused with its key path and both
lines, in configs, sweeps, inline sweep bases and --set values; dates stay text."""

from __future__ import annotations

import datetime
import os
import subprocess
import sys

import pytest
import yaml
from test_config import BASE

from pbvs_redundant.exceptions import ConfigError
from pbvs_redundant.experiments.batch import expand_sweep, load_sweep
from pbvs_redundant.experiments.config import apply_overrides, load_config, parse_yaml

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SIM1 = os.path.join(ROOT, "configs", "paper_sim1_obstacle.yaml")


def _lines(text: str) -> list[str]:
    return text.splitlines(keepends=True)


def _base_text(**insert) -> str:
    """BASE as block YAML, with ``insert[key] = line`` added after the line ``key`` (indented as it)."""
    lines = _lines(yaml.safe_dump(BASE, sort_keys=False, default_flow_style=False))
    for anchor, extra in insert.items():
        i = next(i for i, line in enumerate(lines) if line.strip().startswith(anchor))
        indent = lines[i][: len(lines[i]) - len(lines[i].lstrip())]
        lines.insert(i + 1, indent + extra)
    return "".join(lines)


def _line_of(text: str, fragment: str, nth: int = 0) -> int:
    hits = [i + 1 for i, line in enumerate(text.splitlines()) if fragment in line]
    return hits[nth]


@pytest.mark.parametrize(
    "text, message",
    [
        ("a: 1\nb: 2\na: 3\n", "a: duplicate key at lines 1 and 3"),
        ("a:\n  b:\n    c: 1\n    d: 2\n    c: 3\n", "a.b.c: duplicate key at lines 3 and 5"),
        ("a:\n  - {x: 1}\n  - x: 1\n    y: 2\n    x: 3\n", "a[1].x: duplicate key at lines 3 and 5"),
        ("a: {x: 1, y: 2, x: 3}\n", "a.x: duplicate key at line 1, columns 5 and 17"),
        # "true" and "yes" are one key in YAML 1.1 (both read as True).
        ("a:\n  true: 1\n  yes: 2\n", "a.True: duplicate key at lines 2 and 3"),
    ],
)
def test_a_repeated_key_names_its_path_and_both_lines(text, message):
    with pytest.raises(ConfigError) as err:
        parse_yaml(text)
    assert str(err.value).startswith(message), str(err.value)


def test_merge_keys_aliases_and_equal_keys_in_other_mappings_are_not_duplicates():
    text = (
        "common: &c {K_xi: 20, K_e: 50}\n"
        "controller:\n  <<: *c\n  K_xi: 10\n"  # a merged key overridden: allowed
        "a: {K_xi: 1}\nb: {K_xi: 2}\nc: *c\n"
    )
    data = parse_yaml(text)
    assert data["controller"] == {"K_xi": 10, "K_e": 50}
    assert data["a"]["K_xi"] == 1 and data["c"] == {"K_xi": 20, "K_e": 50}


def test_a_duplicate_in_a_config_file_names_the_file_key_and_lines(tmp_path):
    text = _base_text(**{"K_xi:": "K_xi: 30\n"})
    path = tmp_path / "dup.yaml"
    path.write_text(text)
    first, second = _line_of(text, "K_xi:"), _line_of(text, "K_xi:", 1)
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert str(err.value) == (
        f"{path}: controller.K_xi: duplicate key at lines {first} and {second} "
        "(give each key once per mapping)"
    )


def test_a_duplicate_in_a_set_value_is_refused():
    with pytest.raises(ConfigError) as err:
        apply_overrides(BASE, ["controller={K_xi: 10, K_xi: 20}"])
    assert str(err.value).startswith(
        "--set controller={K_xi: 10, K_xi: 20}: controller.K_xi: duplicate key at line 1"
    )


def test_duplicates_in_sweep_grids_inline_bases_and_base_files(tmp_path):
    grid = (
        f"base: {SIM1}\n"
        "sweep:\n  grid:\n    secondary.gain: [0, 2]\n    controller.K_xi: [10]\n"
        "    secondary.gain: [5]\n"
    )
    (tmp_path / "grid.yaml").write_text(grid)
    with pytest.raises(ConfigError, match=r"sweep\.grid\.secondary\.gain: duplicate key at lines 4 and 6"):
        load_sweep(tmp_path / "grid.yaml")

    inline = "base:\n  name: inline\n  controller:\n    K_xi: 10\n    K_xi: 20\n"
    (tmp_path / "inline.yaml").write_text(inline)
    with pytest.raises(ConfigError, match=r"base\.controller\.K_xi: duplicate key at lines 4 and 5"):
        load_sweep(tmp_path / "inline.yaml")

    (tmp_path / "base.yaml").write_text(_base_text(**{"name:": "name: again\n"}))
    (tmp_path / "uses_base.yaml").write_text("base: base.yaml\n")
    with pytest.raises(ConfigError) as err:
        load_sweep(tmp_path / "uses_base.yaml")
    assert "base.yaml: name: duplicate key at lines" in str(err.value)


def test_dates_are_read_as_text_and_a_date_object_is_refused_by_its_key(tmp_path):
    text = _base_text(**{"name:": "description: 2024-01-01\n"}).replace("name: unit", "name: 2024-05-06")
    path = tmp_path / "dated.yaml"
    path.write_text(text)
    config = load_config(path)
    assert config["name"] == "2024-05-06" and config["description"] == "2024-01-01"
    # An inline sweep base with a date (it used to stop expansion with a TypeError).
    inline = {**BASE, "description": "x", "simulation": {"duration": 0.01, "dt": 0.001}}
    sweep_text = yaml.safe_dump({"base": inline, "sweep": {"grid": {"secondary.gain": [0, 1]}}})
    sweep_text = sweep_text.replace("description: x", "description: 2024-01-01")
    (tmp_path / "sweep.yaml").write_text(sweep_text)
    assert len(load_sweep(tmp_path / "sweep.yaml").runs) == 2
    # A date object in a mapping given from Python: refused, naming the key.
    with pytest.raises(ConfigError, match=r"description: expected text, got the date 2024-01-01"):
        expand_sweep({"base": {**inline, "description": datetime.date(2024, 1, 1)}}, tmp_path)


def test_the_package_reads_yaml_only_through_parse_yaml():
    import glob
    import re

    package = os.path.join(ROOT, "pbvs_redundant")
    readers = []
    for path in glob.glob(os.path.join(package, "**", "*.py"), recursive=True):
        with open(path, encoding="utf-8") as fh:
            if re.search(r"yaml\.(safe_load|load|full_load|unsafe_load|load_all|safe_load_all)\(", fh.read()):
                readers.append(os.path.relpath(path, ROOT))
    assert readers == [], f"read YAML with config.parse_yaml instead: {readers}"


def test_cli_refuses_a_duplicate_key_with_exit_2_one_line_and_nothing_written(tmp_path):
    text = _base_text(**{"K_xi:": "K_xi: 30\n"})
    (tmp_path / "dup.yaml").write_text(text)
    sweep = "base: dup.yaml\nsweep:\n  grid:\n    secondary.gain: [0]\n"
    (tmp_path / "sweep.yaml").write_text(sweep)
    out = tmp_path / "out"
    for args in (
        ["validate", "dup.yaml"],
        ["run", "dup.yaml", "--out", str(out)],
        ["batch", "sweep.yaml", "--out", str(out)],
    ):
        proc = subprocess.run(
            [sys.executable, "-m", "pbvs_redundant", *args],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert proc.returncode == 2, (args, proc.stderr)
        assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
        assert "controller.K_xi: duplicate key at lines" in proc.stderr, proc.stderr
        assert not out.exists()
