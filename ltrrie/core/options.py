"""Options: one pydantic model per stage, ingester, detector and renderer, and from it everything else.

- ``KEY=VALUE`` items (``ltrrie build --set``, ``filter --set``, ``detect --options``): :func:`parse_value`,
  :func:`apply_overrides` (dotted keys, list items by index).
- Validation errors: :func:`format_errors` (``key 'render.width': Input should be ...``) and :func:`validate`, which
  raises an :class:`~ltrrie.core.errors.InputError` naming the file or flag.
- Command-line flags: :func:`add_flags` makes one flag per model field (name, type, choices, default and help text
  from the field), :func:`given` reads back the flags that were given, so the model fills in its own defaults.
- Paths: a field marked ``json_schema_extra=PATH`` (or ``PATH_OR_ID``: a folder or a model id) names a file or
  folder; :func:`path_fields` lists them, so a build config makes each relative one absolute by one rule.

Values typed on the command line: JSON when they are JSON (``3``, ``0.5``, ``true``, ``null``, ``[1, 2]``), else a
YAML flow list or mapping (``[cup, book]``), else the text as it is; a field that takes only text (``str``) gets the
text as typed (``model=123`` stays ``"123"``).
"""
from __future__ import annotations

import argparse
import enum
import json
import types
import typing
from typing import Any, Iterable, Optional

from pydantic import BaseModel, ValidationError

from ltrrie.core.errors import InputError

PATH = {"path": "file"}  # json_schema_extra of an option that names a file or folder
PATH_OR_ID = {"path": "or_id"}  # ... or a name that is not a path where no such file is (a model id)


def path_fields(model) -> dict[str, str]:
    """The options of ``model`` (None: none) that name a file or folder: field name -> ``file`` or ``or_id``."""
    out = {}
    for name, info in (model.model_fields.items() if model is not None else ()):
        extra = info.json_schema_extra
        if isinstance(extra, dict) and extra.get("path") in ("file", "or_id"):
            out[name] = extra["path"]
    return out


# -- KEY=VALUE -----------------------------------------------------------------------------------------------------


def parse_value(raw: str) -> Any:
    """A value typed on the command line (see the module docstring)."""
    s = raw.strip()
    try:
        return json.loads(s)
    except ValueError:
        pass
    if s[:1] in ("[", "{"):
        import yaml

        try:
            v = yaml.safe_load(s)
        except yaml.YAMLError:
            return raw
        if isinstance(v, (list, dict)):
            return v
    return raw


def split_assignment(item: str, where: str = "--set") -> tuple[str, str]:
    """``"a.b=some text"`` -> ``("a.b", "some text")``; an item without ``=`` or without a key is an error."""
    key, sep, raw = str(item).partition("=")
    key = key.strip()
    if not sep or not key:
        raise InputError(where, f"expected KEY=VALUE, got {item!r}")
    return key, raw


def _strip_optional(ann) -> tuple[Any, bool]:
    """(the annotation without None, whether None was allowed)."""
    if typing.get_origin(ann) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(ann) if a is not type(None)]
        if len(args) == 1:
            return args[0], True
    return ann, False


def _field_at(model, key: str):
    """The pydantic FieldInfo a dotted key names inside ``model`` (through nested models), or None."""
    node = model
    field = None
    for part in key.split("."):
        if part.isdigit() and typing.get_origin(node) is list and field is not None:
            node, _ = _strip_optional(typing.get_args(node)[0])  # a list item: the item's model
            continue
        if not (isinstance(node, type) and issubclass(node, BaseModel)):
            return None
        field = node.model_fields.get(part)
        if field is None:
            return None
        node, _ = _strip_optional(field.annotation)
    return field


def value_for(model, key: str, raw: str) -> Any:
    """The value of ``key=raw``: typed by :func:`parse_value`, or the raw text where ``model``'s field is text."""
    field = _field_at(model, key) if model is not None else None
    if field is not None:
        ann, optional = _strip_optional(field.annotation)
        if ann is str:
            return None if optional and raw.strip() == "null" else raw
    return parse_value(raw)


def parse_assignments(items: Optional[Iterable[str]], where: str = "--set", model=None) -> dict[str, Any]:
    """``["a=1", "b.c=x"]`` -> ``{"a": 1, "b.c": "x"}`` (keys as given, in order; a later one wins)."""
    out: dict[str, Any] = {}
    for item in items or []:
        key, raw = split_assignment(item, where)
        out[key] = value_for(model, key, raw)
    return out


def set_key(data: dict, key: str, value: Any, where: str = "--set") -> dict:
    """Set a dotted key in nested dicts (made on the way); a digit part indexes a list (grown with ``{}``)."""
    node: Any = data
    parts = key.split(".")
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        if isinstance(node, list):
            if not part.isdigit():
                raise InputError(where, f"key '{key}': '{part}' must be a list index")
            idx = int(part)
            while len(node) <= idx:
                node.append({})
            if last:
                node[idx] = value
            else:
                node = node[idx]
        elif isinstance(node, dict):
            if last:
                node[part] = value
            else:
                if node.get(part) is None:
                    node[part] = [] if parts[i + 1].isdigit() else {}
                node = node[part]
        else:
            raise InputError(where, f"key '{key}': '{'.'.join(parts[:i])}' is not a section")
    return data


def apply_overrides(data: dict, items: Optional[Iterable[str]], where: str = "--set", model=None) -> dict:
    """Apply ``KEY=VALUE`` items to ``data`` (changed in place and returned): ``scenes.0.root=/x``, ``seed=7``."""
    for key, value in parse_assignments(items, where, model).items():
        set_key(data, key, value, where)
    return data


# -- validation errors ---------------------------------------------------------------------------------------------


def error_keys(e: ValidationError, prefix: str = "") -> list[tuple[str, str]]:
    """(dotted key, message) of each error, the key under ``prefix`` (a model-level error: the prefix itself)."""
    out = []
    for err in e.errors():
        loc = ".".join(str(x) for x in err["loc"])
        key = ".".join(p for p in (prefix, loc) if p)
        msg = err["msg"]
        for noise in ("Value error, ", "Assertion failed, "):  # pydantic's wording around a validator's own message
            msg = msg[len(noise):] if msg.startswith(noise) else msg
        out.append((key, msg))
    return out


def format_errors(e: ValidationError, prefix: str = "", limit: Optional[int] = None) -> str:
    """``key 'render.width': Input should be greater than or equal to 8; key ...`` (the first ``limit`` errors)."""
    items = error_keys(e, prefix)
    shown = items[:limit] if limit else items
    text = "; ".join(f"key '{k}': {m}" if k else m for k, m in shown)
    if len(items) > len(shown):
        text += f" (and {len(items) - len(shown)} more)"
    return text


def validate(model, data, where, prefix: str = "", what: str = "", limit: Optional[int] = None):
    """``model.model_validate(data)``, or an InputError naming ``where`` (a file or a flag) and every bad key."""
    try:
        return model.model_validate({} if data is None else data)
    except ValidationError as e:
        raise InputError(where, (f"{what}: " if what else "") + format_errors(e, prefix, limit)) from None


# -- command-line flags --------------------------------------------------------------------------------------------

MODEL_ATTR = "option_model"  # set on each generated argparse action (with FIELD_ATTR): what it came from
FIELD_ATTR = "option_field"


def flag_name(field: str) -> str:
    return "--" + field.replace("_", "-")


def default_of(model, field: str) -> Any:
    """A field's default (its default factory called); ``...`` for a required field."""
    info = model.model_fields[field]
    if info.default_factory is not None:
        return info.default_factory()
    return ... if info.is_required() else info.default


def show(value: Any) -> str:
    """A default as it would be typed on the command line."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, enum.Enum):
        return show(value.value)
    if isinstance(value, (list, tuple)):
        return " ".join(show(v) for v in value)
    if isinstance(value, float):
        short = f"{value:g}"
        return short if float(short) == value else repr(value)
    return str(value)


def _flag_kind(ann) -> dict:
    """argparse keywords (type, choices, nargs) for a field annotation; {} when it has no flag form."""
    ann, _ = _strip_optional(ann)
    origin = typing.get_origin(ann)
    if origin is typing.Literal:
        values = typing.get_args(ann)
        kind = type(values[0])
        return {"type": kind, "choices": list(values)} if all(type(v) is kind for v in values) else {}
    if isinstance(ann, type) and issubclass(ann, enum.Enum):
        return {"type": str, "choices": [m.value for m in ann]}
    if ann is bool:
        return {"action": argparse.BooleanOptionalAction}
    if ann in (int, float, str):
        return {"type": ann}
    if origin in (list, tuple) and typing.get_args(ann):
        args = typing.get_args(ann)
        if origin is tuple and Ellipsis not in args:
            if len(set(args)) == 1 and args[0] in (int, float, str):
                return {"type": args[0], "nargs": len(args)}
            return {}
        item = args[0]
        if item in (int, float, str):
            return {"type": item, "nargs": "+"}
    return {}


def field_help(model, field: str, extra: str = "") -> str:
    """The field's description (and ``extra``) with its default, as ``--help`` shows it."""
    info = model.model_fields[field]
    text = " ".join(t for t in (info.description or "", extra) if t)
    default = default_of(model, field)
    if default is not ... and default is not None and not (isinstance(default, (list, dict)) and not default):
        text = f"{text} (default: {show(default)})" if text else f"default: {show(default)}"
    return text.replace("%", "%%")


def add_flags(parser, model, fields: Optional[Iterable[str]] = None, *, flags: Optional[dict[str, str]] = None,
              aliases: Optional[dict[str, list[str]]] = None, exclude: Iterable[str] = (), dest_prefix: str = "",
              help_extra: Optional[dict[str, str]] = None) -> list:
    """Add one flag per field of ``model`` (all of them that have a flag form, less ``exclude``, or ``fields``) to
    ``parser``: ``--field-name``.

    ``flags`` renames a field's flag (``{"kind": "--executor"}``), ``aliases`` adds more names for it
    (``{"hfov_deg": ["--hfov"]}``); entries for fields the model does not have are ignored. ``dest_prefix`` keeps
    two models' fields apart in the namespace. A flag that is not given leaves no attribute (:func:`given` reads
    the others), so the model supplies its default, which the help text shows. Returns the argparse actions."""
    flags, aliases, help_extra = flags or {}, aliases or {}, help_extra or {}
    names = list(fields) if fields is not None else [n for n in model.model_fields if n not in set(exclude)]
    actions = []
    for name in names:
        info = model.model_fields[name]
        kind = _flag_kind(info.annotation)
        if not kind:
            if fields is not None:
                raise TypeError(f"{model.__name__}.{name}: no command-line form for {info.annotation!r}")
            continue
        if "choices" in kind:
            kind["metavar"] = "{" + ",".join(show(c) for c in kind["choices"]) + "}"
        elif kind.get("action") is None:
            kind["metavar"] = {int: "N", float: "X"}.get(kind["type"], name.upper())
        action = parser.add_argument(flags.get(name, flag_name(name)), *aliases.get(name, ()), dest=dest_prefix + name,
                                     default=argparse.SUPPRESS, help=field_help(model, name, help_extra.get(name, "")),
                                     **kind)
        setattr(action, MODEL_ATTR, model)
        setattr(action, FIELD_ATTR, name)
        actions.append(action)
    generated = dict(parser.get_default(GENERATED) or {})
    key = _model_key(model, dest_prefix)
    generated[key] = sorted(set(generated.get(key, ())) | {a.dest for a in actions})
    parser.set_defaults(**{GENERATED: generated})
    return actions


GENERATED = "_option_flags"  # namespace attribute: {model key: the dests add_flags made for it}


def _model_key(model, dest_prefix: str) -> str:
    return f"{model.__module__}.{model.__qualname__}:{dest_prefix}"


def given(args, model, dest_prefix: str = "") -> dict[str, Any]:
    """The fields of ``model`` whose generated flags were given on the command line (a dict for
    ``model_validate``); other attributes of the namespace never count, even where a name is the same."""
    ns = vars(args)
    dests = set((ns.get(GENERATED) or {}).get(_model_key(model, dest_prefix), ()))
    return {name: ns[dest_prefix + name] for name in model.model_fields
            if dest_prefix + name in dests and dest_prefix + name in ns}


def from_args(args, model, base: Optional[dict] = None, *, flags: Optional[dict[str, str]] = None,
              dest_prefix: str = "", where: str = "command line"):
    """``model`` validated from ``base`` (e.g. a config section) with the given flags on top; an error names the
    flag (``flags``: the renames given to :func:`add_flags`) or, for a ``base`` value, the key."""
    flags = flags or {}
    data = dict(base or {})
    flagged = given(args, model, dest_prefix)
    data.update(flagged)
    try:
        return model.model_validate(data)
    except ValidationError as e:
        parts = []
        for key, msg in error_keys(e):
            top = key.split(".")[0]
            label = flags.get(top, flag_name(top)) if top in flagged else f"key '{key}'"
            parts.append(f"{label}: {msg}")
        raise InputError(where, "; ".join(parts)) from None
