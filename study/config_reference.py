"""The study file's reference, written from the configuration models themselves: every section
and key of :class:`study.config.StudyConfig`, with its type, limits and default from the models'
JSON schema and its meaning from the docstring under the field (and the section's from the
class's). The documentation site puts it into ``docs/study-file.md`` at every build (the hook
``docs/hooks/study_file.py``), so the reference cannot drift from the code;
``python -m study.config_reference`` prints it.
"""

from __future__ import annotations

import ast
import inspect
import json
import re
import textwrap
from typing import Any

from pydantic import BaseModel

from study.config import StudyConfig
from study.texts import QUESTIONNAIRE_ITEMS

LONG_DEFAULT = 60
"""Longer defaults (the pages' English texts) are shortened to their first words."""


def field_docs(model: type[BaseModel]) -> dict[str, str]:
    """The docstring written under each field of ``model`` and its bases, by field name."""
    docs: dict[str, str] = {}
    for cls in reversed(model.__mro__):
        if not (isinstance(cls, type) and issubclass(cls, BaseModel)) or cls is BaseModel:
            continue
        body = ast.parse(textwrap.dedent(inspect.getsource(cls))).body[0]
        assert isinstance(body, ast.ClassDef)
        for stmt, after in zip(body.body, body.body[1:], strict=False):
            if (isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name)
                    and isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant)
                    and isinstance(after.value.value, str)):
                docs[stmt.target.id] = inspect.cleandoc(after.value.value)
    return docs


def _rst_to_markdown(text: str) -> str:
    """The docstrings' reStructuredText roles and literals as Markdown, on one line."""
    text = re.sub(r":(?:mod|class|func|meth|data|attr):`~?([^`]+)`", r"`\1`", text)
    text = text.replace("``", "`")
    return " ".join(text.split()).replace("|", "\\|")


def _bounds(prop: dict[str, Any]) -> str:
    marks = [("minimum", "≥"), ("exclusiveMinimum", ">"), ("maximum", "≤"),
             ("exclusiveMaximum", "<")]
    return ", ".join(f"{sign} {prop[key]:g}" for key, sign in marks if key in prop)


def _type(prop: dict[str, Any], defs: dict[str, Any]) -> str:
    """A field's type in words, with its limits."""
    if "$ref" in prop:
        return f"`[{defs[prop['$ref'].rsplit('/', 1)[1]]}]` (below)"
    if "oneOf" in prop:
        kinds = [defs[p["$ref"].rsplit("/", 1)[1]] for p in prop["oneOf"] if "$ref" in p]
        return "a table with `kind` " + " \\| ".join(f'`"{k}"`' for k in kinds) + " (below)"
    if "anyOf" in prop:
        kinds = [p for p in prop["anyOf"] if p.get("type") != "null"]
        text = " or ".join(_type(p, defs) for p in kinds)
        return text + (", or omitted" if len(kinds) < len(prop["anyOf"]) else "")
    if "enum" in prop:
        return " \\| ".join(f'`"{v}"`' if isinstance(v, str) else f"`{v}`"
                            for v in prop["enum"])
    if "const" in prop:
        return f'`"{prop["const"]}"`'
    kind = prop.get("type")
    if kind == "array":
        items = prop.get("items") or {}
        count = ""
        if prop.get("minItems") is not None and prop.get("minItems") == prop.get("maxItems"):
            count = f"{prop['minItems']} × "
        elif prop.get("minItems"):
            count = f"at least {prop['minItems']} × "
        if "prefixItems" in prop:
            return f"{len(prop['prefixItems'])} × {_type(prop['prefixItems'][0], defs)}"
        return f"list of {count}{_type(items, defs)}" if items else "list"
    if kind == "object":
        values = prop.get("additionalProperties")
        return f"table of {_type(values, defs)}" if isinstance(values, dict) else "table"
    words = {"number": "number", "integer": "integer", "string": "string",
             "boolean": "`true` \\| `false`"}.get(str(kind), str(kind))
    limits = _bounds(prop)
    if "pattern" in prop:
        limits = f"matching `{prop['pattern']}`"
    elif "maxLength" in prop:
        limits = f"up to {prop['maxLength']:,} characters"
    return f"{words} {limits}".strip()


def _default(prop: dict[str, Any], required: bool) -> str:
    if required:
        return "required"
    if "default" not in prop:
        return ""
    value = prop["default"]
    if value is None:
        return "omitted"
    if isinstance(value, dict):
        return "its defaults"
    if isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
        return f"{len(value)} items"
    text = json.dumps(value, ensure_ascii=False)
    if len(text) > LONG_DEFAULT:
        text = text[:LONG_DEFAULT].rsplit(" ", 1)[0] + " …"
    return f"`{text}`".replace("|", "\\|")


def _section(model: type[BaseModel], title: str, schema: dict[str, Any],
             defs: dict[str, Any], level: int) -> list[str]:
    out = [f"{'#' * level} {title}", ""]
    if model.__doc__:
        out += [_rst_to_markdown(inspect.cleandoc(model.__doc__)), ""]
    docs = field_docs(model)
    names = {(f.alias or name): name for name, f in model.model_fields.items()}
    required = set(schema.get("required", []))
    rows = ["| key | type | default | meaning |", "| --- | --- | --- | --- |"]
    for key, prop in schema.get("properties", {}).items():
        name = names.get(key, key)
        doc = docs.get(name, "")
        section = model.model_fields[name].annotation if name in model.model_fields else None
        if not doc and isinstance(section, type) and issubclass(section, BaseModel):
            # a table: the first paragraph of its model's docstring, without the table's name
            doc = re.sub(r"^``\[[^\]]+\]``:\s*", "", inspect.cleandoc(section.__doc__ or ""))
            doc = doc.split("\n\n")[0]
            doc = doc[:1].upper() + doc[1:]
        doc = _rst_to_markdown(doc)
        rows.append(f"| `{key}` | {_type(prop, defs)} | {_default(prop, key in required)} | "
                    f"{doc} |")
    return out + rows + [""]


def reference_markdown(level: int = 2) -> str:
    """The reference: one heading per TOML table, one table row per key."""
    schema = StudyConfig.model_json_schema()
    definitions = schema.get("$defs", {})
    tables: dict[str, str] = {}  # model name → its TOML table
    order: list[tuple[str, type[BaseModel]]] = []

    def walk(model: type[BaseModel], table: str) -> None:
        for name, field in model.model_fields.items():
            sub = field.annotation
            if isinstance(sub, type) and issubclass(sub, BaseModel):
                key = f"{table}.{field.alias or name}" if table else field.alias or name
                tables[sub.__name__] = key
                order.append((key, sub))
                walk(sub, key)

    walk(StudyConfig, "")
    names = {**tables, **{m.__name__: k for k, m in QUESTIONNAIRE_ITEMS.items()}}
    out = _section(StudyConfig, "Top level", schema, names, level)
    for table, model in order:
        out += _section(model, f"`[{table}]`", definitions[model.__name__], names, level)
    for kind, model in QUESTIONNAIRE_ITEMS.items():
        out += _section(model, f'`[[questionnaire]]` with `kind = "{kind}"`',
                        definitions[model.__name__], names, level)
    return "\n".join(out)


if __name__ == "__main__":
    print(reference_markdown())
