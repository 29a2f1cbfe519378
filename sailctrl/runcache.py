"""Run independent trajectories in parallel, each cached on disk as it finishes.

A long gramian or training campaign of a finite-element plant is hundreds of
independent runs.  :func:`run_cached` sends the runs that are not yet on disk
to an executor (default: a local process pool; any ``concurrent.futures``
executor, e.g. ``dask.distributed.Client(...).get_executor()``) and writes
each result to ``cache/<key>.npz`` the moment it arrives, so an interrupted
campaign resumes where it stopped: finished runs are read back, not redone.

The key of a run is the SHA-256 of its JSON-serialized specification (the
model's identity, the scenario, horizon, step and any arrays it depends on):
change anything and the run is redone; rename nothing and it is reused.
"""

from __future__ import annotations

import concurrent.futures as cf
import hashlib
import json
import os
import zipfile
from pathlib import Path

import numpy as np

from .errors import ParameterError
from .executors import resolve_executor

__all__ = ["RunCache", "run_cached", "array_digest"]


def array_digest(a):
    """Short SHA-256 of an array's bytes (for run keys)."""
    a = np.ascontiguousarray(np.asarray(a, dtype=float))
    return hashlib.sha256(a.tobytes() + str(a.shape).encode()).hexdigest()[:16]


class RunCache:
    """Directory of finished runs, ``<key>.npz`` (arrays) with the spec inside.

    Parameters
    ----------
    directory : str or path or None
        Where to keep runs; ``None`` keeps nothing (every run is computed).
    """

    def __init__(self, directory):
        self.dir = None if directory is None else Path(directory)
        if self.dir is not None:
            self.dir.mkdir(parents=True, exist_ok=True)
        self.hits = 0
        self.misses = 0

    @staticmethod
    def key(spec):
        try:
            text = json.dumps(spec, sort_keys=True, default=str)
        except TypeError as exc:  # pragma: no cover - default=str covers most
            raise ParameterError(f"run spec is not JSON-serializable: {exc}") from None
        return hashlib.sha256(text.encode()).hexdigest()[:24]

    def path(self, spec):
        return None if self.dir is None else self.dir / f"{self.key(spec)}.npz"

    def load(self, spec):
        """The stored arrays of ``spec`` (dict) or None."""
        p = self.path(spec)
        if p is None or not p.is_file():
            return None
        try:
            with np.load(p, allow_pickle=False) as z:
                out = {k: z[k] for k in z.files if k != "__spec__"}
        except (OSError, ValueError, EOFError, zipfile.BadZipFile):   # cut short by an interruption
            return None
        return out

    def save(self, spec, arrays):
        p = self.path(spec)
        if p is None:
            return
        tmp = p.with_name(p.name + f".tmp{os.getpid()}.npz")
        np.savez_compressed(tmp, __spec__=np.array(json.dumps(spec, sort_keys=True, default=str)),
                            **{k: np.asarray(v) for k, v in arrays.items()})
        os.replace(tmp, p)                       # atomic: never a half-written run


def run_cached(fun, tasks, cache=None, executor=None, progress=True, desc="runs"):
    """``[fun(*args) for spec, args in tasks]``, from the cache where possible.

    Parameters
    ----------
    fun : callable
        Top-level (picklable) function returning a dict of arrays.
    tasks : list of (spec, args)
        ``spec`` is the run's JSON-serializable identity (its cache key);
        ``args`` the arguments of ``fun``.
    cache : RunCache, str, path or None
    executor : concurrent.futures.Executor, "serial" or None
        None: a local process pool with one worker per core (at most one
        per run).  Pass ``dask.distributed.Client(...).get_executor()`` to
        spread the runs over a cluster.
    progress : bool

    Returns
    -------
    list of dict
        In task order.  ``cache.hits`` / ``cache.misses`` count reuse.  A result
        with a true ``"_transient"`` entry (e.g. a run stopped by a wall-clock
        budget) is returned but not cached.
    """
    from tqdm.auto import tqdm
    if not isinstance(cache, RunCache):
        cache = RunCache(cache)
    results = [None] * len(tasks)
    todo = []
    for i, (spec, args) in enumerate(tasks):
        hit = cache.load(spec)
        if hit is not None:
            results[i] = hit
            cache.hits += 1
        else:
            todo.append(i)
    if todo:
        ex, owned = resolve_executor(executor, len(todo))
        try:
            futs = {ex.submit(fun, *tasks[i][1]): i for i in todo}
            with tqdm(total=len(tasks), initial=len(tasks) - len(todo), desc=desc, unit="run",
                      disable=not progress, leave=False) as bar:
                for fut in cf.as_completed(futs):
                    i = futs[fut]
                    out = fut.result()
                    if not bool(np.asarray(out.get("_transient", False))):
                        cache.save(tasks[i][0], out)      # a transient failure is redone
                    cache.misses += 1
                    results[i] = {k: np.asarray(v) for k, v in out.items()}
                    bar.update(1)
        finally:
            if owned:
                ex.shutdown(wait=True, cancel_futures=True)
    return results
