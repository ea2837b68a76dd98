"""The key tables of docs/configuration.md, rendered from the models of ``schema.py``.

Each table sits in the doc between ``<!-- keys:NAME -->`` and ``<!-- /keys -->``, NAME
one of ``TABLES``; ``update_doc`` rewrites them and tests/test_config_schema.py fails when
the doc and the models drift apart. After changing a model::

    python -m pbvs_redundant.experiments.config_docs docs/configuration.md
"""

from __future__ import annotations

import re
import sys
from typing import Annotated, Any, Literal, get_args, get_origin

from pydantic import BaseModel
from pydantic.fields import FieldInfo

from .schema import (
    AdaptationConfig,
    CameraConfig,
    ControllerConfig,
    Disturbance,
    Doc,
    EstimatorConfig,
    ExperimentConfig,
    MarkerConfig,
    Motion,
    ObstacleConfig,
    OccluderConfig,
    PayloadConfig,
    PlantConfig,
    Pose,
    RobotConfig,
    Secondary,
    SimulationConfig,
    TargetConfig,
    is_model,
    is_union,
    strip_annotation,
    tagged_variants,
)

__all__ = ["TABLES", "markdown_table", "markdown_tables", "update_doc"]

#: Marker name -> the model (or the models of a ``type``) whose keys the table lists.
TABLES: dict[str, Any] = {
    "top": ExperimentConfig,
    "pose": Pose,
    "robot": RobotConfig,
    "camera": CameraConfig,
    "target": TargetConfig,
    "target.marker": MarkerConfig,
    "target.motion": Motion,
    "estimator": EstimatorConfig,
    "controller": ControllerConfig,
    "secondary": Secondary,
    "obstacles": ObstacleConfig,
    "disturbance": Disturbance,
    "plant": PlantConfig,
    "plant.payload": PayloadConfig,
    "adaptation": AdaptationConfig,
    "occluders": OccluderConfig,
    "simulation": SimulationConfig,
}

_MARKED = re.compile(r"(<!-- keys:(?P<name>[\w.]+) -->\n)(?P<body>.*?)(<!-- /keys -->)", re.S)


def _choices(values) -> str:
    quoted = [f"`{v}`" for v in values]
    return quoted[0] if len(quoted) == 1 else ", ".join(quoted[:-1]) + " or " + quoted[-1]


def _annotation_text(annotation) -> str:
    if get_origin(annotation) is Annotated:
        base, *meta = get_args(annotation)
        docs = [m.type for m in meta if isinstance(m, Doc) and m.type]
        return docs[-1] if docs else _annotation_text(base)
    args = get_args(annotation)
    if is_union(annotation) and type(None) in args:
        inner = next(a for a in args if a is not type(None))
        text = _annotation_text(inner)
        return f"{text}, or null" if " or " in text else f"{text} or null"
    if get_origin(annotation) is Literal:
        return _choices(args)
    if get_origin(annotation) is list:
        return f"list of {_annotation_text(args[0])}"
    if is_model(annotation):
        return "pose" if annotation is Pose else "mapping"
    return {bool: "bool", str: "text", float: "number", int: "integer"}.get(annotation, "mapping")


def _type_text(info: FieldInfo) -> str:
    docs = [m.type for m in info.metadata if isinstance(m, Doc) and m.type]
    return docs[-1] if docs else _annotation_text(info.annotation)


def _value(value) -> str:
    def plain(v) -> str:
        if v is None:
            return "null"
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, float):
            return re.sub(r"e\+?(-?)0*(\d)", r"e\1\2", format(v, "g"))
        if isinstance(v, list):
            return "[" + ", ".join(plain(x) for x in v) + "]"
        return '""' if v == "" else str(v)

    return "see below" if isinstance(value, BaseModel) else f"`{plain(value)}`"


def _default_text(info: FieldInfo) -> str:
    docs = [m.default for m in info.metadata if isinstance(m, Doc) and m.default]
    if docs:
        return docs[-1]
    if info.is_required():
        return "**required**"
    return _value(info.get_default(call_default_factory=True))


def _cell(text: str) -> str:
    return " ".join(text.split()).replace("|", "\\|")


def _summary(model: type[BaseModel]) -> str:
    """The first paragraph of a model's docstring, as a phrase."""
    text = " ".join((model.__doc__ or "").strip().split("\n\n")[0].split()).rstrip(".")
    word = text.split(" ", 1)[0]
    if word == "A" or (len(word) > 1 and word[1:].islower()):  # not a symbol (H = ...)
        text = text[0].lower() + text[1:]
    return text


def _rows(model: type[BaseModel]) -> list[tuple[str, str, str, str]]:
    return [
        (f"`{name}`", _type_text(info), _default_text(info), info.description or "")
        for name, info in model.model_fields.items()
    ]


def _union_rows(annotation) -> list[tuple[str, str, str, str]]:
    """One table for the models of a ``type``: each key once, with the types it belongs to."""
    variants = tagged_variants(strip_annotation(annotation))
    tags = list(variants)
    default = next(t for t, m in variants.items() if not m.model_fields["type"].is_required())
    rows = [
        (
            "`type`",
            _choices(tags),
            f"`{default}`",
            "; ".join(f"`{t}`: {_summary(m)}" for t, m in variants.items()),
        )
    ]
    keys: dict[str, list[str]] = {}
    for tag, model in variants.items():
        for name in model.model_fields:
            if name != "type":
                keys.setdefault(name, []).append(tag)
    for name, owners in keys.items():
        infos = {t: variants[t].model_fields[name] for t in owners}
        first = infos[owners[0]]
        defaults: dict[str, list[str]] = {}
        for tag, info in infos.items():
            defaults.setdefault(_default_text(info), []).append(tag)
        if len(defaults) == 1 and len(owners) == len(tags):
            default_text = next(iter(defaults))
        else:
            default_text = "; ".join(
                f"{text} ({', '.join(f'`{t}`' for t in group)})" for text, group in defaults.items()
            )
        rows.append((f"`{name}`", _type_text(first), default_text, first.description or ""))
    return rows


def markdown_table(name: str) -> str:
    """The table ``name`` of ``TABLES``: key | type | default | meaning."""
    target = TABLES[name]
    rows = _rows(target) if is_model(target) else _union_rows(target)
    lines = ["| key | type | default | meaning |", "|---|---|---|---|"]
    lines += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def markdown_tables() -> dict[str, str]:
    """Every table of ``TABLES``, by marker name."""
    return {name: markdown_table(name) for name in TABLES}


def update_doc(text: str) -> str:
    """``text`` with every marked table replaced by the one the models give.

    Raises KeyError for a marker that names no table.
    """
    tables = markdown_tables()
    return _MARKED.sub(lambda m: m.group(1) + tables[m.group("name")] + m.group(4), text)


def main(argv=None) -> int:
    """Rewrite the tables of the doc files given (``docs/configuration.md``) in place."""
    for path in sys.argv[1:] if argv is None else argv:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(update_doc(text))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
