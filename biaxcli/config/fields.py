"""The building blocks of the config schema: constrained numbers whose message names what is
allowed (``must be in (0, 1)``), fields that state their unit and the paper's symbol, and the
strict model settings every section shares.  Also used by the sweep spec (:func:`as_tuple`)."""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import AfterValidator, BaseModel, ConfigDict, Field

__all__ = ["interval_text", "bounded", "PosFloat", "NonNegFloat", "UnitOpen", "PosInt", "as_tuple", "param",
           "MODEL_CONFIG", "Section"]


def _g(x: float) -> str:
    return f"{x:g}"


def interval_text(lo, hi, lo_closed: bool, hi_closed: bool) -> str:
    """What an interval allows, e.g. ``must be in (0, 1]``, ``must be >= 1``, ``must be < 0``."""
    if lo is not None and hi is not None:
        return f"must be in {'[' if lo_closed else '('}{_g(lo)}, {_g(hi)}{']' if hi_closed else ')'}"
    if lo is not None:
        return f"must be {'>=' if lo_closed else '>'} {_g(lo)}"
    return f"must be {'<=' if hi_closed else '<'} {_g(hi)}"


def bounded(kind, lo=None, hi=None, *, lo_closed=False, hi_closed=False, note: str = ""):
    """``Annotated[kind, ...]`` checking lo < x < hi (closed ends where asked); the error's text is
    :func:`interval_text`, then ``note`` after a semicolon."""
    text = interval_text(lo, hi, lo_closed, hi_closed) + (f"; {note}" if note else "")

    def check(v):
        ok = True
        if lo is not None:
            ok &= v >= lo if lo_closed else v > lo
        if hi is not None:
            ok &= v <= hi if hi_closed else v < hi
        if not ok:
            raise ValueError(text)
        return v

    return Annotated[kind, AfterValidator(check)]


PosFloat = bounded(float, 0.0)
NonNegFloat = bounded(float, 0.0, lo_closed=True)
UnitOpen = bounded(float, 0.0, 1.0)          # (0, 1)
PosInt = bounded(int, 1, lo_closed=True)


def as_tuple(v):
    """A TOML array (a list) as a tuple, for frozen models; anything else unchanged (so that the
    strict type check names it).  A ``BeforeValidator``."""
    return tuple(v) if isinstance(v, list) else v


def param(default: Any = ..., *, desc: str, unit: str, symbol: str | None = None) -> Any:
    """A field whose description states the unit and the paper's symbol (also kept as metadata
    ``text``, ``unit``, ``symbol`` for the messages of a missing key)."""
    sym = f" Symbol: {symbol}." if symbol else ""
    return Field(default, description=f"{desc}.{sym} Unit: {unit}.",
                 json_schema_extra={"text": desc, "unit": unit, "symbol": symbol})


#: every model forbids unknown keys, refuses NaN and infinities and is strict about types
MODEL_CONFIG = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False,
                          validate_default=True)


class Section(BaseModel):
    """A ``[table]`` of the config."""

    model_config = MODEL_CONFIG
