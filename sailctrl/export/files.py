"""Saving and loading reduced models -- no pickles.

A saved reduced model is a *directory* holding four files (prefixed
``rom_`` so that a command's other products can share the directory):

``rom_function.casadi``
    The reduced dynamics and output as one ``casadi.Function``
    ``(x=z, u) -> (xdot, y)`` in CasADi's own binary serialization
    (``Function.save`` / ``Function.load``).
``rom_arrays.npz``
    ``V``, ``W`` (n x k), ``x_eq`` (n), ``u_eq`` (m) and, for balanced
    models, ``hsv`` (n): plain float64 arrays, read with ``allow_pickle=False``.
``rom_meta.json``
    Labels, name, method, ``error_bound``, ``dt_hint``, notes, source model
    file and free metadata (units, reduction options).
``rom_manifest.json``
    ``{"format": "sailctrl-rom", "version": 1, "files": {name: {"sha256",
    "bytes"}}, "digest"}``: the size and SHA-256 of every other file, and
    ``digest``, the SHA-256 of the manifest's own canonical JSON without
    ``digest``.  The manifest must equal its canonical form byte for byte.

:func:`load_rom` verifies every size and hash *before* parsing anything, so
a truncated, altered or missing file raises
:class:`~sailctrl.errors.RomFileError` naming the file.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from ..errors import RomFileError

__all__ = ["save_rom", "load_rom", "sha256_file", "sha256_array", "MANIFEST", "ROM_FILES"]

FORMAT = "sailctrl-rom"
VERSION = 1
MANIFEST = "rom_manifest.json"
FUNCTION_FILE = "rom_function.casadi"
ARRAYS_FILE = "rom_arrays.npz"
META_FILE = "rom_meta.json"
ROM_FILES = (FUNCTION_FILE, ARRAYS_FILE, META_FILE)


def sha256_file(path):
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def sha256_array(a):
    """Hex SHA-256 of an array as C-ordered little-endian float64 bytes."""
    arr = np.ascontiguousarray(np.asarray(a, dtype="<f8"))
    return hashlib.sha256(arr.tobytes()).hexdigest()


def _canonical(obj):
    return (json.dumps(obj, indent=1, sort_keys=True, allow_nan=False) + "\n").encode("utf-8")


def _manifest_bytes(files):
    body = {"format": FORMAT, "version": VERSION, "files": files}
    body["digest"] = hashlib.sha256(_canonical(body)).hexdigest()
    return _canonical(body)


def _atomic_write(path, writer):
    """Write through a temporary file in the same directory, then rename."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=".tmp_" + path.name, dir=path.parent)
    os.close(fd)
    try:
        writer(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def save_rom(rom, path):
    """Write ``rom`` (a :class:`~sailctrl.reduction.ReducedModel`) to directory ``path``.

    The directory is created if needed; existing ``rom_*`` files are
    replaced, other files are left alone.  The manifest is written last.

    Parameters
    ----------
    rom : ReducedModel
    path : str or pathlib.Path
        Directory.

    Returns
    -------
    pathlib.Path
        The directory.

    Raises
    ------
    RomFileError
        ``path`` exists and is not a directory.

    Examples
    --------
    >>> import numpy as np, control as ct, sailctrl, tempfile, os
    >>> rom = sailctrl.galerkin_projection(ct.ss(-np.eye(2), [[1], [0]], [[1, 0]], 0),
    ...                                   np.eye(2)[:, :1])
    >>> d = save_rom(rom, tempfile.mkdtemp())
    >>> sorted(f for f in os.listdir(d) if f.startswith("rom_"))
    ['rom_arrays.npz', 'rom_function.casadi', 'rom_manifest.json', 'rom_meta.json']
    """
    d = Path(path)
    if d.exists() and not d.is_dir():
        raise RomFileError(f"path must be a directory, got the file {str(d)!r}")
    d.mkdir(parents=True, exist_ok=True)
    fun = rom.to_casadi()
    arrays = {"V": rom.V, "W": rom.W, "x_eq": rom.x_eq, "u_eq": np.asarray(rom.u_eq, float)}
    hsv = getattr(rom, "hsv", None)
    if hsv is not None:
        arrays["hsv"] = hsv
    if hasattr(rom, "extra_arrays"):          # models whose state maps need more (hub frame)
        arrays.update(rom.extra_arrays())
    info = rom.describe()
    info["has_hsv"] = hsv is not None
    info["casadi_version"] = ca.__version__
    info["sha256_V"] = sha256_array(rom.V)
    info["sha256_W"] = sha256_array(rom.W)

    def write_npz(tmp):
        with open(tmp, "wb") as fh:
            np.savez(fh, **{k: np.asarray(v, dtype=float) for k, v in arrays.items()})

    _atomic_write(d / FUNCTION_FILE, lambda tmp: fun.save(tmp))
    _atomic_write(d / ARRAYS_FILE, write_npz)
    _atomic_write(d / META_FILE, lambda tmp: Path(tmp).write_bytes(_canonical(info)))
    files = {name: {"sha256": sha256_file(d / name), "bytes": (d / name).stat().st_size}
             for name in ROM_FILES}
    _atomic_write(d / MANIFEST, lambda tmp: Path(tmp).write_bytes(_manifest_bytes(files)))
    _remove_stale_export(d, info["sha256_V"], info["sha256_W"])
    return d


#: the C export's manifest (:func:`sailctrl.export.codegen.export_c`) and its format name
EXPORT_MANIFEST = "manifest.json"
EXPORT_FORMAT = "sailctrl-c-export"


def _remove_stale_export(d, sha_v, sha_w):
    """A C export of *another* model in ``d`` (its ``manifest.json`` names other bases) no
    longer matches the model just saved there: remove the files that export wrote (those its
    manifest lists, its binaries, the manifest), with a warning naming them."""
    import warnings
    mpath = d / EXPORT_MANIFEST
    try:
        man = json.loads(mpath.read_text())
    except (OSError, ValueError):
        return
    if not isinstance(man, dict) or man.get("format") != EXPORT_FORMAT:
        return
    if man.get("sha256_V") == sha_v and man.get("sha256_W") == sha_w:
        return
    prefix = str(man.get("function", "rom"))
    listed = [v for k, v in (man.get("files") or {}).items() if k != "rom" and isinstance(v, str)]
    names = [n for n in [*listed, f"{prefix}_test", f"lib{prefix}.so", EXPORT_MANIFEST]
             if "/" not in n and (d / n).is_file()]
    for n in names:
        (d / n).unlink()
    warnings.warn(f"{str(d)!r} held a C export of another model (its bases' hashes differ from "
                  f"the model saved now); removed its files {names}", UserWarning, stacklevel=3)


def _read_manifest(d):
    mpath = d / MANIFEST
    if not mpath.is_file():
        raise RomFileError(f"{str(mpath)!r}: missing manifest; {str(d)!r} is not a saved "
                           f"reduced model (no {MANIFEST})")
    raw = mpath.read_bytes()
    try:
        man = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise RomFileError(f"{str(mpath)!r}: manifest is not valid JSON ({exc})") from None
    if not isinstance(man, dict) or not isinstance(man.get("files"), dict):
        raise RomFileError(f"{str(mpath)!r}: manifest has no 'files' table")
    try:
        canonical = _canonical(man)
        body = {k: v for k, v in man.items() if k != "digest"}
        digest = hashlib.sha256(_canonical(body)).hexdigest()
    except (TypeError, ValueError) as exc:
        raise RomFileError(f"{str(mpath)!r}: manifest is unreadable ({exc})") from None
    if raw != canonical or man.get("digest") != digest:
        raise RomFileError(f"{str(mpath)!r}: manifest was altered (digest mismatch)")
    if man.get("format") != FORMAT:
        raise RomFileError(f"{str(mpath)!r}: format must be {FORMAT!r}, got "
                           f"{man.get('format')!r}")
    if man.get("version") != VERSION:
        raise RomFileError(f"{str(mpath)!r}: unsupported version {man.get('version')!r} "
                           f"(this sailctrl reads version {VERSION})")
    return man


def verify_rom_dir(path):
    """Check sizes and SHA-256 of every file of a saved model; return the directory.

    Raises
    ------
    RomFileError
        Missing directory, manifest or file; size or hash mismatch (naming the file).
    """
    d = Path(path)
    if d.is_file() and d.name == MANIFEST:
        d = d.parent
    if d.is_dir() and not (d / MANIFEST).exists() and (d / "rom" / MANIFEST).is_file():
        d = d / "rom"  # a command's --out directory holding the model in rom/
    if not d.is_dir():
        raise RomFileError(f"path must be a directory holding a saved reduced model, got "
                           f"{str(path)!r} (no such directory)")
    man = _read_manifest(d)
    for name in ROM_FILES:
        entry = man["files"].get(name)
        fpath = d / name
        if not isinstance(entry, dict):
            raise RomFileError(f"{str(d / MANIFEST)!r}: no entry for {name!r}")
        if not fpath.is_file():
            raise RomFileError(f"{str(fpath)!r}: file is missing")
        size = fpath.stat().st_size
        if size != entry.get("bytes"):
            raise RomFileError(f"{str(fpath)!r}: size {size} bytes, manifest says "
                               f"{entry.get('bytes')} (truncated or altered)")
        if sha256_file(fpath) != entry.get("sha256"):
            raise RomFileError(f"{str(fpath)!r}: SHA-256 mismatch (file altered)")
    return d


def load_rom(path):
    """Read a reduced model saved by :meth:`ReducedModel.save`.

    Parameters
    ----------
    path : str or pathlib.Path
        The directory (or its ``rom_manifest.json``).  A directory without a
        manifest but with a ``rom/`` subdirectory holding one (a command's
        ``--out`` directory) is read from ``rom/``.

    Returns
    -------
    ReducedModel
        With its dynamics, output, bases, Hankel values and metadata.

    Raises
    ------
    RomFileError
        Missing, truncated or altered file (named in the message), or
        inconsistent contents.

    Examples
    --------
    >>> import numpy as np, control as ct, sailctrl, tempfile
    >>> rom = sailctrl.galerkin_projection(ct.ss(-np.eye(2), [[1], [0]], [[1, 0]], 0),
    ...                                   np.eye(2)[:, :1])
    >>> rom2 = sailctrl.load_rom(rom.save(tempfile.mkdtemp()))
    >>> float(rom2.dynamics(0.0, [2.0], [1.0])[0])
    -1.0
    """
    from ..reduction.rom import ReducedModel, _init_from_function

    d = verify_rom_dir(path)
    try:
        info = json.loads((d / META_FILE).read_text(encoding="utf-8"))
    except ValueError as exc:
        raise RomFileError(f"{str(d / META_FILE)!r}: invalid JSON ({exc})") from None
    try:
        with np.load(d / ARRAYS_FILE, allow_pickle=False) as npz:
            arrays = {k: np.array(npz[k]) for k in npz.files}
    except Exception as exc:  # noqa: BLE001 - any reader failure is a bad file
        raise RomFileError(f"{str(d / ARRAYS_FILE)!r}: unreadable ({exc})") from None
    for key in ("V", "W", "x_eq", "u_eq"):
        if key not in arrays:
            raise RomFileError(f"{str(d / ARRAYS_FILE)!r}: missing array {key!r}")
    arrays.setdefault("hsv", None)
    try:
        fun = ca.Function.load(str(d / FUNCTION_FILE))
    except Exception as exc:  # noqa: BLE001
        raise RomFileError(f"{str(d / FUNCTION_FILE)!r}: CasADi could not load it "
                           f"({exc})") from None
    if fun.n_in() != 2 or fun.n_out() != 2:
        raise RomFileError(f"{str(d / FUNCTION_FILE)!r}: expected a function (x, u) -> "
                           f"(xdot, y), got {fun.n_in()} inputs and {fun.n_out()} outputs")
    if info.get("class") in ("hub_frame", "film_frame"):
        from ..reduction.film_frame import FilmFrameModel
        from ..reduction.floating import FloatingFrameModel
        cls = FilmFrameModel if info["class"] == "film_frame" else FloatingFrameModel
        try:
            return cls.from_saved(fun, info, arrays)
        except Exception as exc:  # noqa: BLE001
            raise RomFileError(f"{str(d)!r}: inconsistent saved hub-frame model: "
                               f"{ARRAYS_FILE} / {META_FILE} / {FUNCTION_FILE} do not fit "
                               f"together ({exc})") from None
    if arrays["V"].ndim != 2 or arrays["V"].shape[1] != fun.size1_in(0):
        raise RomFileError(f"{str(d / ARRAYS_FILE)!r}: V has shape {arrays['V'].shape}, "
                           f"the function has {fun.size1_in(0)} states")
    rom = ReducedModel.__new__(ReducedModel)
    try:
        _init_from_function(rom, fun, info, arrays)
    except Exception as exc:  # noqa: BLE001
        raise RomFileError(f"{str(d)!r}: inconsistent saved model: {ARRAYS_FILE} / "
                           f"{META_FILE} / {FUNCTION_FILE} do not fit together ({exc})") from None
    return rom
