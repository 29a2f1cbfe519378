"""``load_model``: built-in model names and model files to plants."""

from __future__ import annotations

import copy
from pathlib import Path

from .errors import ModelFileError
from .modelfile import apply_overrides, read_toml, validate

__all__ = ["load_model", "model_path", "builtin_models", "register_kind", "merge_tables",
           "read_model_file"]

def _data_dir(name):
    """``models/`` of a source checkout, else the copy an installed package carries."""
    import os
    import sys
    env = os.environ.get(f"SAILCTRL_{name.upper()}")
    candidates = ([Path(env)] if env else []) + [
        Path(__file__).resolve().parent.parent / name,
        Path(sys.prefix) / "share" / "sailctrl" / name,
    ]
    for c in candidates:
        if c.is_dir() and any(c.glob("*.toml")):
            return c
    return candidates[-1]


MODELS_DIR = _data_dir("models")

_KINDS = {}
_BUILTIN_REGISTERED = False


def register_kind(kind, schema, build):
    """Register a model family: ``build(config, source) -> plant``."""
    _KINDS[kind] = (schema, build)


def _register_builtin():
    global _BUILTIN_REGISTERED
    _BUILTIN_REGISTERED = True
    from .plants import rods
    register_kind("rods", rods.SCHEMA, rods.build)
    from .plants import rigid; register_kind("rigid_spacecraft", rigid.SCHEMA, rigid.build)  # noqa: E702
    from . import fem  # noqa: F401  (the finite-element families register on import)
    from . import sail  # noqa: F401


def builtin_models():
    """Names of the model files shipped in ``models/``."""
    return sorted(p.stem for p in MODELS_DIR.glob("*.toml"))


def model_path(name):
    """Resolve a built-in name (``"rods5"``) or a path to a model file."""
    p = Path(name)
    if p.suffix == ".toml" or p.exists():
        return p
    candidate = MODELS_DIR / f"{name}.toml"
    if candidate.is_file():
        return candidate
    raise ModelFileError(
        f"model {str(name)!r} is neither a file nor a built-in model; built-in: {builtin_models()}")


def merge_tables(base, child):
    """``base`` with ``child`` laid over it: tables merged key by key (recursively), every
    other value (numbers, strings, arrays, arrays of tables) replaced whole."""
    out = copy.deepcopy(base)
    for key, value in child.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge_tables(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def read_model_file(path, _chain=()):
    """Read a model file, resolving ``extends``; return ``(data, source)``.

    A top-level ``extends = "ikaros"`` (a built-in name, or a path relative to the file)
    reads that file first and lays this one over it (:func:`merge_tables`): a benchmark that
    differs from a sail by a few keys names only those.  ``source`` names the chain
    (``"models/ikaros_srp.toml (extends models/ikaros.toml)"``) for error messages.
    """
    path = Path(path)
    data = read_toml(path)
    if "extends" not in data:
        return data, str(path)
    base = data.pop("extends")
    if not isinstance(base, str) or not base.strip():
        raise ModelFileError(f"{path}: extends: must be a built-in model name or a path to a "
                             f"model file, got {base!r}")
    if base.endswith(".toml") or "/" in base:            # a path, relative to this file
        base_path = path.parent / base                   # (an absolute base stays itself)
        if not base_path.is_file():
            raise ModelFileError(f"{path}: extends: model file {str(base_path)!r} does not "
                                 "exist")
    else:
        try:
            base_path = model_path(base)
        except ModelFileError as exc:
            raise ModelFileError(f"{path}: extends: {exc}") from None
    chain = (*_chain, path.resolve())
    if base_path.resolve() in chain:
        names = " -> ".join(str(c.name) for c in (*chain, base_path.resolve()))
        raise ModelFileError(f"{path}: extends: the files extend each other in a cycle "
                             f"({names})")
    base_data, base_source = read_model_file(base_path, chain)
    return merge_tables(base_data, data), f"{path} (extends {base_source})"


def load_config(name, **overrides):
    """Read, override and validate a model file; return ``(config, path)``."""
    if not _BUILTIN_REGISTERED:   # not "if not _KINDS": importing sailctrl.fem registers kinds too
        _register_builtin()
    path = model_path(name)
    data, source = read_model_file(path)
    data = apply_overrides(data, overrides, source=source)
    kind = data.get("kind")
    if kind is None:
        raise ModelFileError(f"{source}: kind: missing required key (one of {sorted(_KINDS)})")
    if kind not in _KINDS:
        raise ModelFileError(f"{source}: kind: unknown model kind {kind!r}; known: "
                             f"{sorted(_KINDS)}")
    schema, _ = _KINDS[kind]
    return validate(data, schema, source=source), path


def load_model(name, **overrides):
    """Build a plant from a built-in model name or a TOML model file.

    Parameters
    ----------
    name : str or path
        ``"rods5"``, ``"ikaros"``, ... (files in ``models/``) or a path.
    **overrides
        Dotted keys of the file, e.g. ``load_model("rods5", **{"rods.mass": 2.0})``.

    Returns
    -------
    control.NonlinearIOSystem
        A sailctrl plant (a :class:`~sailctrl.systems.SymbolicSystem` or a
        finite-element plant).

    Raises
    ------
    ModelFileError
        Unknown name, unknown key, wrong type or value (the message names the key).

    Examples
    --------
    >>> import sailctrl
    >>> plant = sailctrl.load_model("rods5")
    >>> plant.nstates, plant.ninputs, plant.noutputs
    (10, 1, 1)
    """
    config, path = load_config(name, **overrides)
    _, build = _KINDS[config["kind"]]
    plant = build(config, str(path))
    plant.model_file = str(path)
    #: the dotted overrides it was loaded with (recorded by reduced models and exports)
    plant.model_overrides = dict(overrides)
    return plant
