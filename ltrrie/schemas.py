"""JSON Schemas of the records, generated into ``schemas/``; a test fails when the checked-in files differ."""
from __future__ import annotations

import json
from pathlib import Path

from ltrrie.core.records import SCHEMA_RECORDS

SCHEMA_DIR = Path(__file__).resolve().parent.parent / "schemas"


def extra_schemas() -> dict[str, dict]:
    """Schemas of non-record files (export formats, config). Modules add themselves to EXTRA_SCHEMA_SOURCES."""
    out: dict[str, dict] = {}
    import importlib

    for modname, attr in EXTRA_SCHEMA_SOURCES:
        mod = importlib.import_module(modname)
        out.update(getattr(mod, attr)())
    return out


# (module, function) pairs returning {name: schema}; stages with their own file formats register here.
EXTRA_SCHEMA_SOURCES: list[tuple[str, str]] = [
    ("ltrrie.dataset.export.dataset_schema", "export_schemas"),
    ("ltrrie.core.camera", "camera_schemas"),
]


def generate() -> dict[str, str]:
    texts = {}
    for name, model in SCHEMA_RECORDS.items():
        schema = model.model_json_schema(by_alias=True, mode="serialization")
        schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
        schema["$id"] = f"https://ltrrie.dev/schemas/{name}.schema.json"
        texts[f"{name}.schema.json"] = json.dumps(schema, indent=2, sort_keys=True) + "\n"
    for name, schema in extra_schemas().items():
        texts[f"{name}.schema.json"] = json.dumps(schema, indent=2, sort_keys=True) + "\n"
    return texts


def diff(schema_dir: Path = SCHEMA_DIR) -> list[str]:
    """Names of schema files that are missing, stale or extra."""
    want = generate()
    problems = []
    for name, text in want.items():
        p = schema_dir / name
        if not p.exists():
            problems.append(f"missing {name}")
        elif p.read_text() != text:
            problems.append(f"stale {name}")
    for p in schema_dir.glob("*.schema.json"):
        if p.name not in want:
            problems.append(f"extra {p.name}")
    return problems


def write(schema_dir: Path = SCHEMA_DIR) -> list[str]:
    schema_dir.mkdir(parents=True, exist_ok=True)
    want = generate()
    for name, text in want.items():
        (schema_dir / name).write_text(text)
    for p in schema_dir.glob("*.schema.json"):
        if p.name not in want:
            p.unlink()
    return sorted(want)
