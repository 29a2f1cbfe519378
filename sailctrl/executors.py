"""Executors for independent runs: a serial one, the default pool, progress while collecting.

Any ``concurrent.futures.Executor`` works where sailctrl takes ``executor``
(a process pool, a thread pool, ``dask.distributed.Client(...).get_executor()``).
"""

from __future__ import annotations

import concurrent.futures as cf
import os

from .errors import ParameterError

__all__ = ["SerialExecutor", "resolve_executor", "collect"]


class SerialExecutor(cf.Executor):
    """A ``concurrent.futures.Executor`` that runs every task at once, in process."""

    def submit(self, fn, /, *args, **kwargs):
        fut = cf.Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001 - handed to the caller
            fut.set_exception(exc)
        return fut


def resolve_executor(executor, ntasks, payload=None):
    """Return ``(executor, owned)``: ``None`` -> a local process pool (owned), ``"serial"`` -> in
    process.  With ``payload`` (what every task sends: the system, its runner), the default
    runs in process when the payload cannot be pickled for other processes (a user's system
    written with lambdas or local functions): the same results, on one core."""
    if executor == "serial":
        return SerialExecutor(), True
    if executor is None:
        if payload is not None and not _picklable(payload):
            return SerialExecutor(), True
        return cf.ProcessPoolExecutor(max_workers=min(os.cpu_count() or 1, max(1, ntasks))), True
    if not isinstance(executor, cf.Executor):
        raise ParameterError(f"executor must be a concurrent.futures.Executor or 'serial', got {executor!r}")
    return executor, False


def _picklable(obj):
    import pickle
    try:
        pickle.dumps(obj)
    except Exception:  # noqa: BLE001 - PicklingError, AttributeError, TypeError: all "no"
        return False
    return True


def collect(futures, sizes, progress, desc="runs"):
    """Results of ``futures`` in submission order; a progress bar counts ``sizes[i]`` per task."""
    from tqdm.auto import tqdm
    results = [None] * len(futures)
    index = {f: i for i, f in enumerate(futures)}
    with tqdm(total=sum(sizes), desc=desc, unit="run", disable=not progress,
              leave=False) as bar:
        for fut in cf.as_completed(futures):
            i = index[fut]
            results[i] = fut.result()
            bar.update(sizes[i])
    return results
