"""Reading and writing a config: a TOML file or text, or a parsed document, to a validated
:class:`~biaxcli.config.schema.Config` (every problem collected in one :class:`ConfigError`), and
a Config back to TOML."""

from __future__ import annotations

import os
import stat
import tomllib
from pathlib import Path
from typing import Any

import tomli_w
from pydantic import ValidationError

from ..errors import ConfigError
from .messages import problems, show
from .schema import STORED_DEFAULTS, Config

__all__ = ["parse_toml", "read_text", "read_toml", "config_from_dict", "config_from_toml_text", "load_config",
           "config_to_toml"]


def config_from_dict(data: Any, source: str | None = None, base_dir: str | Path | None = None,
                     stored: bool = False) -> Config:
    """Validate a parsed TOML document; raise :class:`ConfigError` listing every problem.
    ``base_dir``: where the relative paths of the files it names start (:mod:`.files`; the config
    file's directory; unset: the working directory).  ``stored``: the config of a run already made
    (read from its run file), which skips the refusals of what a *new* run may ask for
    (:data:`~biaxcli.config.schema.NEW_RUN_CHECKS`), so that a run made before such a check was
    added still reads, reports and resumes; and the keys of :data:`~biaxcli.config.schema.STORED_DEFAULTS`
    that it lacks take the value of the version that wrote it, not today's default."""
    if not isinstance(data, dict):
        raise ConfigError([f"the configuration must be a table, got {show(data)}"], source)
    if stored:
        data = _with_stored_defaults(data)
    try:
        return Config.model_validate(data, context={"base_dir": base_dir, "stored": stored})
    except ValidationError as exc:
        raise ConfigError(problems(exc, Config), source) from None


def _with_stored_defaults(data: dict) -> dict:
    """``data`` with every key of STORED_DEFAULTS it lacks filled in (a copy; tables that are not
    tables are left for validation to refuse)."""
    out = dict(data)
    for (section, key), value in STORED_DEFAULTS.items():
        table = out.get(section, {})
        if isinstance(table, dict) and key not in table:
            out[section] = {**table, key: value}
    return out


def parse_toml(text: str, source: str | None = None) -> dict:
    """The TOML document in ``text``; :class:`ConfigError` for a syntax error (line and column
    named), labelled with ``source``."""
    label = source or "<config>"
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError([f"{label}: TOML syntax error: {exc}"], source) from None
    except RecursionError:  # tomllib parses nested arrays and inline tables recursively
        raise ConfigError([f"{label}: arrays or tables nested too deeply to read"], source) from None


def read_text(path: str | Path) -> str:
    """The UTF-8 text of a file; :class:`ConfigError` for a missing, unreadable or non-UTF-8
    file, a directory, or anything else that is not a regular file (a FIFO or a device would
    block or never end; one message, the file named)."""
    src = str(path)
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise ConfigError([f"{src}: no such file"], src) from None
    except OSError as exc:
        raise ConfigError([f"{src}: cannot read: {exc.strerror or exc}"], src) from None
    if stat.S_ISDIR(mode):
        raise ConfigError([f"{src}: is a directory, not a TOML file"], src) from None
    if not stat.S_ISREG(mode):
        raise ConfigError([f"{src}: not a regular file (a FIFO, a device or a socket); give a TOML file"], src)
    try:
        raw = Path(path).read_bytes()
    except FileNotFoundError:
        raise ConfigError([f"{src}: no such file"], src) from None
    except IsADirectoryError:
        raise ConfigError([f"{src}: is a directory, not a TOML file"], src) from None
    except OSError as exc:
        raise ConfigError([f"{src}: cannot read: {exc.strerror or exc}"], src) from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError([f"{src}: not UTF-8 text (byte {exc.start})"], src) from None


def read_toml(path: str | Path) -> dict:
    """The TOML document in a file (:func:`read_text`, :func:`parse_toml`), not validated; also
    reads sweep specs."""
    return parse_toml(read_text(path), str(path))


def config_from_toml_text(text: str, source: str | None = None, stored: bool = False) -> Config:
    """Parse and validate TOML text (e.g. a config stored in a checkpoint, ``stored``: see
    :func:`config_from_dict`); raise :class:`ConfigError` for a TOML syntax error (line and
    column named) or invalid values."""
    return config_from_dict(parse_toml(text, source), source, stored=stored)


def load_config(path: str | Path) -> Config:
    """Read and validate a TOML configuration file.

    Raises :class:`ConfigError` for a missing or unreadable file, a TOML syntax error (the message
    names line and column) or any invalid value (one message per problem)."""
    return config_from_dict(read_toml(path), str(path), base_dir=Path(path).absolute().parent)


def config_to_toml(cfg: Config) -> str:
    """The resolved configuration (defaults included, unset optional keys left out) as TOML."""
    return tomli_w.dumps(cfg.model_dump(mode="python", exclude_none=True))
