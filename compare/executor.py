"""One executor for independent runs: a local process pool or a Dask cluster.

A task is a plain importable function whose arguments and result pickle (for a
sweep: a case as TOML text plus overrides in, a summary dict out); tasks share
nothing but the files they write. Both back ends hand out
:class:`concurrent.futures.Future` objects, so callers (sweep, bench, stability,
mesh convergence) use ``submit`` and :func:`concurrent.futures.as_completed` and
never see which one runs the work.

- local: :class:`concurrent.futures.ProcessPoolExecutor` with the ``spawn`` start
  method (fresh interpreters, so the thread limits below take effect before numpy,
  OpenBLAS or MKL load), one worker per available core by default;
- ``scheduler=ADDRESS``: the executor of a ``dask.distributed.Client`` connected to
  that scheduler (the optional extra ``dask``); the workers must be able to import
  this package and to write where the tasks write (a shared file system for a
  cluster of several machines). Ctrl-C does not reach Dask workers: the caller
  stops handing out tasks, and a second Ctrl-C cancels the running ones. Dask's nanny already starts worker processes with
  ``OMP_NUM_THREADS=MKL_NUM_THREADS=OPENBLAS_NUM_THREADS=1``.

Each worker solves with one numeric thread: the parallelism is across runs, and
nested BLAS / MKL-pardiso threads on the same cores would only compete.

Ctrl-C on a terminal reaches the local workers too: a worker that is running a task
gets the KeyboardInterrupt inside it (so a run can record its state and return),
an idle one ignores it and leaves the decision to the parent.

As with any ``spawn`` pool, a *script* that opens a local executor must guard its
top level with ``if __name__ == "__main__":`` (each worker imports the main module).

This module imports neither numpy nor dask at import time.
"""

from __future__ import annotations

import concurrent.futures as cf
import logging
import multiprocessing
import os
import signal
import sys
from dataclasses import dataclass, field
from typing import Any, Callable

log = logging.getLogger(__name__)

#: environment variables read by OpenMP, OpenBLAS and MKL when they load
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                    "NUMBA_NUM_THREADS")


class ExecutorError(Exception):
    """The executor cannot be created (no dask, no scheduler at the address, ...)."""


def available_cores() -> int:
    """Cores this process may run on (the affinity mask where the OS has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # macOS, Windows
        return max(1, os.cpu_count() or 1)


def limit_threads(n: int = 1) -> None:
    """Limit numeric libraries to ``n`` threads in this process.

    Sets :data:`THREAD_VARIABLES` (effective for libraries loaded afterwards, hence the
    ``spawn`` start method) and, when threadpoolctl is installed, also limits the
    libraries already loaded.
    """
    for name in THREAD_VARIABLES:
        os.environ[name] = str(n)
    limit_loaded_threads(n)


def limit_loaded_threads(n: int = 1) -> bool:
    """Limit the numeric libraries already loaded to ``n`` threads: numba's parallel
    kernels, and the BLAS/OpenMP pools with threadpoolctl when it is installed (returns
    whether it was)."""
    numba = sys.modules.get("numba")
    if numba is not None:
        numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return False
    threadpool_limits(n)
    return True


_busy = False  # a local worker is inside a task (SIGINT then interrupts it)


def _on_sigint(signum, frame) -> None:
    """SIGINT in a local worker: interrupt the running task, ignore it when idle."""
    if _busy:
        raise KeyboardInterrupt


def _run_busy(fn: Callable, args: tuple, kwargs: dict):
    """Run a task in a local worker with SIGINT armed."""
    global _busy
    _busy = True
    try:
        return fn(*args, **kwargs)
    finally:
        _busy = False


def worker_initializer(threads: int = 1) -> None:
    """Initializer of every local worker process: thread limits, SIGINT, quiet logging.

    Workers log nothing to the terminal (the parent reports every run; a run's
    own failure is written to its directory), so logging gets a NullHandler at
    level WARNING instead of Python's last-resort stderr handler.
    """
    limit_threads(threads)
    signal.signal(signal.SIGINT, _on_sigint)
    root = logging.getLogger()
    if not root.handlers:
        root.addHandler(logging.NullHandler())
    root.setLevel(logging.WARNING)


@dataclass
class Executor:
    """A started pool of workers: ``submit`` tasks, then ``shutdown`` (or ``with``).

    Attributes
    ----------
    kind : "process" (local pool) or "dask".
    workers : how many tasks run at the same time.
    address : the Dask scheduler address ("" for the local pool).
    """

    kind: str
    workers: int
    address: str = ""
    _pool: Any = field(default=None, repr=False)
    _client: Any = field(default=None, repr=False)

    def submit(self, fn: Callable, /, *args, **kwargs) -> cf.Future:
        """Schedule ``fn(*args, **kwargs)`` on a worker; returns its future."""
        if self.kind == "process":
            return self._pool.submit(_run_busy, fn, args, kwargs)
        return self._pool.submit(fn, *args, **kwargs)

    def shutdown(self, wait: bool = True, cancel: bool = False) -> None:
        """Stop the workers (``cancel``: drop the tasks not yet started)."""
        if self._pool is not None:
            if self.kind == "dask":  # ClientExecutor: wait=False cancels what is left
                self._pool.shutdown(wait=wait and not cancel)
            else:
                self._pool.shutdown(wait=wait, cancel_futures=cancel)
            self._pool = None
        if self._client is not None:
            self._client.close()
            self._client = None

    def __enter__(self) -> "Executor":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        # on an error or Ctrl-C: do not start queued tasks; the running ones end on
        # their own (a local worker gets the terminal's SIGINT inside its task)
        self.shutdown(wait=True, cancel=exc_type is not None)


def open_executor(workers: int | None = None, scheduler: str | None = None,
                  tasks: int | None = None) -> Executor:
    """Start a local process pool, or connect to a Dask scheduler.

    Parameters
    ----------
    workers : local worker processes (default: one per available core); ignored
        with ``scheduler`` (the cluster decides).
    scheduler : a ``dask.distributed`` scheduler address (``tcp://host:8786``, or
        ``cluster.scheduler_address`` of a LocalCluster).
    tasks : how many tasks will be submitted, if known: no more local workers are
        started than there are tasks.

    Raises
    ------
    ExecutorError : dask is not installed, or no scheduler answers at the address.
    ValueError : ``workers < 1``.
    """
    if scheduler:
        return _dask_executor(scheduler)
    n = available_cores() if workers is None else int(workers)
    if n < 1:
        raise ValueError(f"workers must be >= 1, not {workers}")
    if tasks is not None:
        n = max(1, min(n, tasks))
    pool = cf.ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("spawn"),
                                  initializer=worker_initializer, initargs=(1,))
    log.debug("local process pool with %d workers", n)
    return Executor("process", n, "", pool)


def _dask_executor(address: str) -> Executor:
    try:
        from distributed import Client
    except ImportError:
        raise ExecutorError("--scheduler needs dask.distributed, which is not installed "
                            "(pip install 'foamfe[dask]')") from None
    try:
        client = Client(address, timeout="10s")
    except (OSError, TimeoutError, ValueError) as e:
        raise ExecutorError(f"no Dask scheduler at {address!r}: {e}") from None
    try:
        # the environment variables are the nanny's; threadpoolctl (where the workers
        # have it) also limits libraries already loaded there
        client.run(limit_loaded_threads, 1)
        nthreads = sum(int(n) for n in client.nthreads().values())
    except Exception:
        client.close()
        raise
    if nthreads < 1:
        client.close()
        raise ExecutorError(f"the Dask scheduler at {address!r} has no workers")
    log.debug("dask scheduler %s with %d worker threads", address, nthreads)
    # pure=False: two identical tasks are two runs, never one cached result
    return Executor("dask", nthreads, address, client.get_executor(pure=False), client)
