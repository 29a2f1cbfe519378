"""TOML model and controller files: loading, dotted overrides, validation.

A file is validated against a *schema*: a nested ``dict`` whose leaves are
:class:`Field` objects.  Every problem is reported as a
:class:`~sailctrl.errors.ModelFileError` naming the file and the dotted
key (``rods.mass: must be > 0, got -1.0``); nothing is built from a file
that fails.  Tables of arrays (``[[element]]``) are validated with
:class:`TableList`.
"""

from __future__ import annotations

import copy
import difflib
import math
import numbers
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .errors import ModelFileError

__all__ = ["Field", "TableList", "read_toml", "apply_overrides", "validate"]

_MISSING = object()


@dataclass
class Field:
    """One key of a schema.

    Parameters
    ----------
    type : type or tuple of types
        Accepted Python types after TOML parsing (``float`` accepts ints).
    default : optional
        Value when the key is absent; omit to make the key required.
    positive, nonnegative, integer : bool
        Range checks for numbers (applied elementwise to lists).
    choices : sequence, optional
        Allowed values.
    check : callable, optional
        ``check(value) -> str | None``: an extra check returning an error
        message.
    doc : str
        One line saying what the key is (and its unit).
    """

    type: Any = float
    default: Any = _MISSING
    positive: bool = False
    nonnegative: bool = False
    minimum: float | None = None
    choices: tuple | None = None
    check: Callable[[Any], str | None] | None = None
    doc: str = ""

    @property
    def required(self):
        return self.default is _MISSING


@dataclass
class TableList:
    """An array of tables (``[[name]]``), each validated against ``schema``."""

    schema: dict
    required: bool = False
    doc: str = ""
    default: list = field(default_factory=list)


def read_toml(path, what="model file"):
    """Read a TOML file; errors name the file (``what``: "model file", "controller file")
    and the TOML problem."""
    path = Path(path)
    if path.is_dir():
        raise ModelFileError(f"{what} {str(path)!r} is a directory, not a TOML file")
    if not path.is_file():
        raise ModelFileError(f"{what} {str(path)!r} does not exist")
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ModelFileError(f"{path}: not valid TOML: {exc}") from None


def apply_overrides(data, overrides, source="<overrides>"):
    """Return a deep copy of ``data`` with dotted-key overrides applied.

    ``{"rods.mass": 2.0}`` sets ``data["rods"]["mass"]``; an array of tables is indexed as
    the validation messages name it, ``{"element[0].EA": 2e3}``.  Overrides are
    validated with the rest of the file afterwards, so an unknown key is
    reported by :func:`validate`.
    """
    out = copy.deepcopy(data)
    for key, value in (overrides or {}).items():
        parts = key.split(".")
        node = out
        for part in parts[:-1]:
            m = re.fullmatch(r"(.+)\[(\d+)\]", part)
            if m:
                name, i = m.group(1), int(m.group(2))
                seq = node.get(name)
                if not isinstance(seq, list) or not all(isinstance(e, dict) for e in seq):
                    raise ModelFileError(f"{source}: override {key!r}: {name!r} is not an "
                                         f"array of tables ([[{name}]])")
                if i >= len(seq):
                    raise ModelFileError(f"{source}: override {key!r}: {name!r} has "
                                         f"{len(seq)} entries (indices 0..{len(seq) - 1}), "
                                         f"got [{i}]")
                node = seq[i]
                continue
            nxt = node.setdefault(part, {})
            if isinstance(nxt, list):
                raise ModelFileError(f"{source}: override {key!r}: {part!r} is an array of "
                                     f"tables; index it, e.g. '{part}[0]'")
            if not isinstance(nxt, dict):
                raise ModelFileError(f"{source}: override {key!r}: {part!r} is not a table")
            node = nxt
        node[parts[-1]] = _plain(value)
    return out


def _plain(value):
    """``value`` with NumPy scalars and arrays (also inside lists and tables) as the Python
    values TOML gives: ``np.float32(2.0)`` -> ``2.0``, ``np.bool_(True)`` -> ``True``,
    ``np.array([0.4])`` -> ``[0.4]``; anything else is returned unchanged."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, list):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


def _suggest(key, known):
    close = difflib.get_close_matches(key, list(known), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _check_number(value, spec, where):
    items = value if isinstance(value, list) else [value]
    ranged = spec.positive or spec.nonnegative or spec.minimum is not None
    for v in items:
        if isinstance(v, list):
            _check_number(v, spec, where)
            continue
        if not isinstance(v, (int, float)) or isinstance(v, bool):
            if isinstance(value, list) and ranged:     # a list of numbers with a range
                raise ModelFileError(f"{where}: expected numbers, got {v!r} in {value!r}")
            continue
        if ranged and not math.isfinite(v):
            raise ModelFileError(f"{where}: must be a finite number, got {v!r}")
        if spec.positive and not v > 0:
            raise ModelFileError(f"{where}: must be > 0, got {v!r}")
        if spec.nonnegative and not v >= 0:
            raise ModelFileError(f"{where}: must be >= 0, got {v!r}")
        if spec.minimum is not None and not v >= spec.minimum:
            raise ModelFileError(f"{where}: must be >= {spec.minimum}, got {v!r}")


def _check_type(value, spec, where):
    types = spec.type if isinstance(spec.type, tuple) else (spec.type,)
    value = _plain(value)                  # NumPy values given from Python (overrides)
    if isinstance(value, numbers.Integral) and not isinstance(value, (int, bool)):
        value = int(value)                 # another integer type
    if float in types and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if isinstance(value, bool) and bool not in types:
        raise ModelFileError(f"{where}: expected {'/'.join(t.__name__ for t in types)}, got {value!r}")
    if not isinstance(value, types):
        names = "/".join(t.__name__ for t in types)
        raise ModelFileError(f"{where}: expected {names}, got {type(value).__name__} {value!r}")
    return value


def validate(data, schema, source="<model>", prefix=""):
    """Validate ``data`` against ``schema``; return a new dict with defaults filled.

    Raises
    ------
    ModelFileError
        Naming ``source`` and the dotted key of the first problem: an
        unknown key (with a suggestion), a missing required key, a wrong
        type, or a value out of range.
    """
    if not isinstance(data, dict):
        raise ModelFileError(f"{source}: {prefix.rstrip('.') or 'file'} must be a table")
    out = {}
    for key in data:
        if key not in schema:
            raise ModelFileError(f"{source}: unknown key {prefix + key!r}{_suggest(key, schema)}")
    for key, spec in schema.items():
        where = f"{source}: {prefix + key}"
        if isinstance(spec, dict):
            out[key] = validate(data.get(key, {}), spec, source, prefix + key + ".")
        elif isinstance(spec, TableList):
            items = data.get(key, _MISSING)
            if items is _MISSING:
                if spec.required:
                    raise ModelFileError(f"{where}: missing required array of tables [[{key}]]")
                items = copy.deepcopy(spec.default)
            if not isinstance(items, list):
                raise ModelFileError(f"{where}: must be an array of tables [[{key}]]")
            out[key] = [validate(item, spec.schema, source, f"{prefix}{key}[{i}].")
                        for i, item in enumerate(items)]
        else:
            value = data.get(key, _MISSING)
            if value is None and spec.default is None:
                value = _MISSING        # None (from Python; TOML has none) is the unset default
            if value is _MISSING:
                if spec.required:
                    raise ModelFileError(f"{where}: missing required key")
                out[key] = copy.deepcopy(spec.default)
                continue
            value = _check_type(value, spec, where)
            if spec.choices is not None and value not in spec.choices:
                raise ModelFileError(f"{where}: must be one of {list(spec.choices)}, got {value!r}")
            _check_number(value, spec, where)
            if spec.check is not None:
                msg = spec.check(value)
                if msg:
                    raise ModelFileError(f"{where}: {msg}")
            out[key] = value
    return out
