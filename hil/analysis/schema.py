"""JSON Schemas (draft 2020-12) of every JSON the tool writes, made from the typed reports.

The reports are frozen dataclasses (:mod:`hil.analysis.reports`) serialised by
:func:`~hil.analysis.reports.as_json`; the schema follows the same rules: a dataclass is
an object of exactly its fields (``additionalProperties: false``), a field marked
``FLAT`` has its keys in its parent's object, one marked ``OMITTED`` is not required and
never null, a field with ``init=False`` is a constant (``schema_version``, ``clock``);
unions are ``anyOf``. Each property's ``description`` is the ``#:`` comment above the
field, each object's the class's docstring.

The schemas ship in the package (``hil/schemas/*.schema.json``, :func:`load_schema`);
``scripts/json_schemas.py`` writes them and ``docs/json-outputs.md`` from this module,
and the tests check that both are up to date. With ``INPIPE_CHECK_SCHEMAS=1`` (the test
suite sets it) every JSON is validated before it is written (:func:`check`).
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import os
import re
import types
from collections.abc import Iterator
from functools import cache
from pathlib import Path
from typing import Any, Union, get_args, get_origin, get_type_hints

from hil.analysis import reports
from hil.analysis.reports import (
    SCHEMA_VERSION,
    CampaignRow,
    HostMissionReport,
    ReplayReport,
    RunReport,
)
from inpipe.errors import InpipeError

SCHEMAS_DIR = Path(__file__).parents[1] / "schemas"
DIALECT = "https://json-schema.org/draft/2020-12/schema"
#: The environment variable that turns on :func:`check` before every JSON is written.
CHECK_ENV = "INPIPE_CHECK_SCHEMAS"
#: Values a sweep row's column may hold (a row is flat).
_SCALAR = {"type": ["string", "number", "boolean", "null"]}
_JSON_TYPES = {bool: "boolean", int: "integer", float: "number", str: "string",
               type(None): "null"}


class SchemaError(InpipeError):
    """A JSON output does not match its schema (a bug of the tool, not of its input)."""


def _field_comments(cls: type) -> dict[str, str]:
    """The ``#:`` comment lines above each field of ``cls`` and its bases, joined."""
    out: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        lines = inspect.getsource(klass).splitlines()
        pending: list[str] = []
        for line in lines:
            text = line.strip()
            if text.startswith("#:"):
                pending.append(text[2:].strip())
                continue
            m = re.match(r"(\w+)\s*:", text)
            if m and pending:
                out[m.group(1)] = " ".join(pending)
            pending = []
    return out


def _doc(cls: type) -> str:
    doc = inspect.getdoc(cls) or ""
    return " ".join(doc.split("\n\n")[0].split()) if not doc.startswith(cls.__name__) else ""


class _Builder:
    """Schemas of types, the dataclasses collected as ``$defs``."""

    def __init__(self) -> None:
        self.defs: dict[str, dict[str, Any]] = {}

    def of(self, tp: Any) -> dict[str, Any]:
        if tp is Any:
            return {}
        if tp in _JSON_TYPES:
            return {"type": _JSON_TYPES[tp]}
        if dataclasses.is_dataclass(tp) and isinstance(tp, type):
            self._define(tp)
            return {"$ref": f"#/$defs/{tp.__name__}"}
        origin, args = get_origin(tp), get_args(tp)
        if origin in (Union, types.UnionType):
            members = [self.of(a) for a in args]
            simple = [m for m in members if set(m) == {"type"}]
            if len(simple) == len(members):
                return {"type": [m["type"] for m in members]}
            return {"anyOf": members}
        if origin is tuple:
            if len(args) == 2 and args[1] is Ellipsis:
                return {"type": "array", "items": self.of(args[0])}
            return {"type": "array", "prefixItems": [self.of(a) for a in args],
                    "items": False, "minItems": len(args)}
        if origin is dict:
            return {"type": "object", "additionalProperties": self.of(args[1])}
        raise TypeError(f"no JSON Schema for {tp!r}")

    def _define(self, cls: type) -> None:
        if cls.__name__ in self.defs:
            return
        self.defs[cls.__name__] = {}  # recursion guard
        properties, required = self._properties(cls)
        schema: dict[str, Any] = {"type": "object"}
        if _doc(cls):
            schema["description"] = _doc(cls)
        schema.update(properties=properties, required=required, additionalProperties=False)
        self.defs[cls.__name__] = schema

    def _properties(self, cls: type) -> tuple[dict[str, Any], list[str]]:
        hints = get_type_hints(cls, vars(reports))
        comments = _field_comments(cls)
        properties: dict[str, Any] = {}
        required: list[str] = []
        for f in dataclasses.fields(cls):
            how = f.metadata.get("json")
            tp = hints[f.name]
            if how == "flat":
                for part in _without_none(tp):
                    props, req = self._properties(part)
                    properties.update(props)
                    if type(None) not in get_args(tp):
                        required.extend(req)
                continue
            if how == "omitted":
                tp = Union[tuple(_without_none(tp))]  # noqa: UP007  (built from a tuple)
            schema = {"const": f.default} if not f.init else self.of(tp)
            if f.name in comments:
                schema = {**schema, "description": comments[f.name]}
            properties[f.name] = schema
            if how != "omitted":
                required.append(f.name)
        return properties, required


def _without_none(tp: Any) -> list[Any]:
    args = get_args(tp) if get_origin(tp) in (Union, types.UnionType) else (tp,)
    return [a for a in args if a is not type(None)]


def _document(name: str, title: str, description: str, root: dict[str, Any],
              builder: _Builder) -> dict[str, Any]:
    return {"$schema": DIALECT, "$id": f"inpipe/{name}.schema.json", "title": title,
            "description": description, **root, "$defs": dict(sorted(builder.defs.items()))}


def _report_schema(name: str, cls: type, title: str, description: str) -> dict[str, Any]:
    builder = _Builder()
    return _document(name, title, description, builder.of(cls), builder)


def _sweep_row_schema() -> dict[str, Any]:
    from hil.sweep.case import derived_figure_types, row_head_types

    head: dict[str, dict[str, Any]] = {
        key: {"type": kind, "description": text} for key, (kind, text) in
        row_head_types().items()}
    head["status"] = {"enum": ["ok", "failed"], "description": head["status"]["description"]}
    head["schema_version"] = {"const": SCHEMA_VERSION,
                              "description": head["schema_version"]["description"]}
    derived = {key: {"type": kind, "description": text}
               for key, (kind, text) in derived_figure_types().items()}
    root = {"type": "object", "properties": {**head, **derived},
            "required": list(head), "additionalProperties": _SCALAR}
    return _document("sweep-row", "inpipe sweep: one row of results.parquet / results.csv",
                     "A case's inputs, provenance and status, then (status ok) every "
                     "figure of its run report flattened with dots (sections by name: "
                     "sections.elbow.ape_percent) and the derived.* figures.", root,
                     _Builder())


def schemas() -> dict[str, dict[str, Any]]:
    """Every schema by file stem, as this module makes it."""
    return {
        "run-report": _report_schema(
            "run-report", RunReport, "inpipe run --json, inpipe plant --json",
            "The report of one run (hil.analysis.reports.RunReport)."),
        "faults": _faults_schema(),
        "replay": _report_schema(
            "replay", ReplayReport, "inpipe replay --json",
            "A log's estimates recomputed (hil.analysis.reports.ReplayReport)."),
        "sweep-row": _sweep_row_schema(),
        "host-mission": _report_schema(
            "host-mission", HostMissionReport, "inpipe host --mission --json",
            "A mission as the host saw it (hil.analysis.reports.HostMissionReport)."),
    }


def _faults_schema() -> dict[str, Any]:
    builder = _Builder()
    root = {"type": "array", "items": builder.of(CampaignRow)}
    return _document("faults", "inpipe faults --json",
                     "One row per run of the fault campaign "
                     "(hil.analysis.reports.CampaignRow).", root, builder)


def schema_text(schema: dict[str, Any]) -> str:
    return json.dumps(schema, indent=2) + "\n"


@cache
def load_schema(name: str) -> dict[str, Any]:
    """The shipped schema ``hil/schemas/NAME.schema.json``."""
    loaded: dict[str, Any] = json.loads((SCHEMAS_DIR / f"{name}.schema.json").read_text())
    return loaded


def errors(name: str, data: Any) -> list[str]:
    """What in ``data`` does not match the shipped schema ``name`` (needs jsonschema)."""
    from jsonschema import Draft202012Validator

    validator = Draft202012Validator(load_schema(name))
    return [f"{'/'.join(map(str, e.absolute_path)) or '(top)'}: {e.message}"
            for e in sorted(validator.iter_errors(data), key=lambda e: list(e.path))]


def check(name: str, data: Any) -> None:
    """With ``INPIPE_CHECK_SCHEMAS=1``: a :class:`SchemaError` when ``data`` does not
    match its schema; otherwise nothing (jsonschema is a test dependency)."""
    if os.environ.get(CHECK_ENV) != "1":
        return
    found = errors(name, data)
    if found:
        raise SchemaError(f"the {name} JSON does not match its schema: {found[0]}"
                          + (f" (and {len(found) - 1} more)" if len(found) > 1 else ""))


# -- the documentation --------------------------------------------------------------------
def _type_text(schema: dict[str, Any]) -> str:
    if "$ref" in schema:
        name = schema["$ref"].rsplit("/", 1)[1]
        return f"[{name}](#{name.lower()})"
    if "const" in schema:
        return f"`{json.dumps(schema['const'])}`"
    if "enum" in schema:
        return " or ".join(f"`{json.dumps(v)}`" for v in schema["enum"])
    if "anyOf" in schema:
        return " or ".join(_type_text(s) for s in schema["anyOf"])
    kind = schema.get("type")
    if kind == "array":
        if "prefixItems" in schema:
            return "[" + ", ".join(_type_text(s) for s in schema["prefixItems"]) + "]"
        return f"list of {_type_text(schema['items'])}"
    if kind == "object":
        return f"object of {_type_text(schema['additionalProperties'])}"
    if isinstance(kind, list):
        return " or ".join(kind)
    return str(kind) if kind else "any"


def _table(properties: dict[str, Any]) -> Iterator[str]:
    yield "| key | type | meaning |"
    yield "| --- | --- | --- |"
    for key, schema in properties.items():
        text = schema.get("description", "").replace("|", "\\|")
        yield f"| `{key}` | {_type_text(schema)} | {text} |"


def docs_text() -> str:
    """docs/json-outputs.md: each schema's top level, then each object once."""
    lines = ["# JSON outputs and their schemas", "",
             "Made by `scripts/json_schemas.py` from `hil/analysis/schema.py` (do not edit: "
             "run it again). Every JSON the tool writes has a JSON Schema (draft 2020-12) "
             "in the package, `hil/schemas/`, and a `schema_version` "
             f"(now {SCHEMA_VERSION}; it changes when a key is renamed, removed or changes "
             "type). Validate a file with jsonschema:", "",
             "    python -c 'import json, sys; from jsonschema import validate; "
             "from hil.analysis.schema import load_schema; "
             "validate(json.load(open(sys.argv[1])), load_schema(\"run-report\"))' run.json",
             "", "| file | written by | top level |", "| --- | --- | --- |"]
    all_defs: dict[str, Any] = {}
    for name, schema in schemas().items():
        top = "one row (below)" if name == "sweep-row" else \
            _type_text({k: v for k, v in schema.items() if k != "title"})
        lines.append(f"| `hil/schemas/{name}.schema.json` | {schema['title']} | {top} |")
        all_defs.update(schema["$defs"])
    sweep = schemas()["sweep-row"]
    lines += ["", "## sweep rows", "", sweep["description"], "",
              "Columns every row has, and the derived figures (any other column is a "
              "report figure: a string, number, boolean or null):", "",
              *_table(sweep["properties"])]
    for name in sorted(all_defs):
        d = all_defs[name]
        lines += ["", f"## {name}", ""]
        if d.get("description"):
            lines += [d["description"], ""]
        lines += list(_table(d["properties"]))
    return "\n".join(lines) + "\n"
