"""``load_model``: built-in model names and model files to plants."""

from __future__ import annotations

from pathlib import Path

from .errors import ModelFileError
from .modelfile import apply_overrides, read_toml, validate

__all__ = ["load_model", "model_path", "builtin_models", "register_kind"]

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


def load_config(name, **overrides):
    """Read, override and validate a model file; return ``(config, path)``."""
    if not _BUILTIN_REGISTERED:   # not "if not _KINDS": importing sailctrl.fem registers kinds too
        _register_builtin()
    path = model_path(name)
    data = read_toml(path)
    data = apply_overrides(data, overrides, source=str(path))
    kind = data.get("kind")
    if kind not in _KINDS:
        raise ModelFileError(f"{path}: kind: unknown model kind {kind!r}; known: {sorted(_KINDS)}")
    schema, _ = _KINDS[kind]
    return validate(data, schema, source=str(path)), path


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
    return plant
