"""One plain message per problem: how biax writes a value, a key and a pydantic error.

A message reads ``<dotted.key> = <value as given>: <what is allowed>``, e.g.
``particles.porosity = 1.5: must be in (0, 1)``.  The functions here know no particular schema:
:func:`problems` and :func:`message` take the root model (the run config's
:class:`~biaxcli.config.schema.Config`), and the sweep spec's messages (:mod:`biaxcli.sweep`) are
written with the same :func:`show`, :func:`dotted` and :func:`error_text`.
"""

from __future__ import annotations

import difflib
import json
import math
from datetime import date, datetime, time
from typing import Any, Iterable

from pydantic import BaseModel, ValidationError

__all__ = ["show", "dotted", "where", "model_at", "field_at", "TYPE_TEXT", "lower_first", "error_text",
           "unique", "message", "problems"]


def show(v: Any, limit: int = 80) -> str:
    """A value as the user wrote it, in TOML syntax (``true``, ``1.5``, ``"stress"``, ``[0.0, -9.81]``,
    ``{a = 1}``, ``nan``), cut to ``limit`` characters with ``...``."""
    if isinstance(v, bool):
        s = "true" if v else "false"
    elif isinstance(v, float):
        s = "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
    elif isinstance(v, int):
        s = str(v)
    elif isinstance(v, str):
        s = json.dumps(v, ensure_ascii=False)  # a TOML basic string: quotes, backslashes, newlines escaped
    elif isinstance(v, (list, tuple)):
        s = "[" + ", ".join(show(x, limit) for x in v) + "]"
    elif isinstance(v, dict):
        s = "{" + ", ".join(f"{k} = {show(x, limit)}" for k, x in v.items()) + "}"
    elif isinstance(v, (date, datetime, time)):
        s = v.isoformat()
    else:
        s = repr(v)
    return s if len(s) <= limit else s[: limit - 3] + "..."


def dotted(loc: tuple) -> str:
    """A pydantic location as a dotted key: ``("vary", 0, "key")`` -> ``vary[0].key``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def where(loc: tuple) -> str:
    """Where a table is, for "allowed ..." hints: ``in [engine]`` or ``at the top level``."""
    return f"in [{dotted(loc)}]" if loc else "at the top level"


def model_at(root: type[BaseModel], loc: tuple) -> type[BaseModel] | None:
    """The model class whose table lives at ``loc`` below ``root`` (() is ``root`` itself); None
    where ``loc`` is a value, not a table."""
    cls: type[BaseModel] = root
    for part in loc:
        f = cls.model_fields.get(part) if isinstance(part, str) else None
        ann = f.annotation if f else None
        if not (isinstance(ann, type) and issubclass(ann, BaseModel)):
            return None
        cls = ann
    return cls


def field_at(root: type[BaseModel], loc: tuple):
    """The pydantic field at ``loc`` below ``root``, or None."""
    cls = model_at(root, loc[:-1])
    return cls.model_fields.get(loc[-1]) if cls and isinstance(loc[-1], str) else None


#: what is allowed, for pydantic's type errors
TYPE_TEXT = {
    "float_type": "must be a number",
    "int_type": "must be an integer",
    "int_from_float": "must be an integer",
    "finite_number": "must be a finite number (nan and inf are not allowed)",
    "string_type": "must be a string",
    "bool_type": "must be true or false",
    "tuple_type": "must be an array",
    "list_type": "must be an array",
    "model_type": "must be a table",
    "dict_type": "must be a table",
}


def lower_first(text: str) -> str:
    """pydantic's sentence as the tail of a message: the first letter in lower case."""
    return text[0].lower() + text[1:]


def error_text(err: dict) -> str:
    """What is allowed, for one pydantic error: biax's wording of a type error (:data:`TYPE_TEXT`),
    a validator's own text (value errors), else pydantic's message."""
    typ = err["type"]
    if typ in TYPE_TEXT:
        return TYPE_TEXT[typ]
    if typ == "value_error" and "error" in err.get("ctx", {}):
        return str(err["ctx"]["error"])
    return lower_first(err["msg"])


def unique(messages: Iterable[str]) -> list[str]:
    """The messages in order, each once."""
    out: list[str] = []
    for msg in messages:
        if msg not in out:
            out.append(msg)
    return out


def message(err: dict, root: type[BaseModel]) -> str:
    """The message of one pydantic error of the model ``root``.  A model-level check's text is
    complete as it stands (several problems joined by `` | ``)."""
    loc, typ, value = tuple(err["loc"]), err["type"], err.get("input")
    key = dotted(loc)
    if typ == "missing":
        f = field_at(root, loc)
        if f is not None and isinstance(f.annotation, type) and issubclass(f.annotation, BaseModel):
            return f"{key}: required table [{key}] is missing"
        extra = (f.json_schema_extra or {}) if f is not None else {}
        what = ""
        if extra.get("text"):
            sym = f" {extra['symbol']}" if extra.get("symbol") else ""
            what = f" ({extra['text']};{sym} in {extra['unit']})"
        return f"{key}: required key is missing{what}"
    if typ == "extra_forbidden":
        cls = model_at(root, loc[:-1])
        allowed = list(cls.model_fields) if cls else []
        near = difflib.get_close_matches(str(loc[-1]), allowed, n=1)
        hint = f"; did you mean '{near[0]}'?" if near else ""
        return (f"{key} = {show(value)}: unknown key{hint} (allowed {where(loc[:-1])}: "
                f"{', '.join(allowed)})")
    if typ == "value_error":
        text = error_text(err)
        if isinstance(value, dict):          # a model-level (cross-field) check: message is complete
            return text
        return f"{key} = {show(value)}: {text}"
    if typ == "literal_error":
        text = "must be one of " + str(err.get("ctx", {}).get("expected", "")).replace("'", '"')
    elif typ in ("too_short", "too_long"):
        f = field_at(root, loc)
        text = lower_first(err["msg"])
        if f is not None and f.annotation == tuple[float, float]:
            text = "must be an array of exactly 2 numbers"
    else:
        text = error_text(err)
        if typ in ("model_type", "dict_type"):
            text += f" ([{key}])"
    return f"{key or '<top level>'} = {show(value)}: {text}"


def problems(exc: ValidationError, root: type[BaseModel]) -> list[str]:
    """One message per problem of a validation of ``root`` (a model-level check's joined
    problems split apart), each once."""
    return unique(msg for err in exc.errors(include_url=False) for msg in message(err, root).split(" | "))
