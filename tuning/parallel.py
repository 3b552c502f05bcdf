"""Executors for population evaluation: serial, a local process pool, or a dask.distributed cluster.

The population is split into contiguous chunks (one per worker); each chunk is one :func:`run_task`
call (a batched rollout of its members on every scenario), and results are joined in order. Rows of a
batch are independent, so the costs are identical to the serial run (tests check bit-equality).

* ``workers=1``: in-process.
* ``workers=N``: ``concurrent.futures.ProcessPoolExecutor`` (``forkserver`` start method: safe with the
  optimiser's worker thread), created once per run; each worker process caches its tracks.
* ``scheduler="tcp://host:8786"``: ``distributed.Client(address).get_executor()``; the chunk count is the
  cluster's thread count. An unreachable scheduler raises :class:`lanenav_gym.cli.UsageError`.

Every worker sees the CLI process's controller registry: the pool initializer and a dask worker plugin
(``agents.dask_plugin.LoadControllers``) import the same ``--plugin`` modules and entry points.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lanenav_gym.workers import pool_initargs
from tuning.evaluate import EvalResult, EvalTask, run_task
from tuning.objective import Scenarios, Weights
from tuning.space import GainSpace


def _worker_init(owner_pid: int | None = None, plugins: tuple = ()) -> None:
    """One BLAS / OpenMP thread per worker process (they are single-threaded numpy loops anyway); the
    worker dies with the process that made the pool and loads the parent's user controllers
    (lanenav_gym.workers)."""
    from lanenav_gym.workers import init_worker

    init_worker(owner_pid, plugins)


def split_rows(n: int, chunks: int) -> list[slice]:
    """Contiguous, nearly equal slices covering ``range(n)`` (at most ``n`` slices)."""
    chunks = max(1, min(int(chunks), n))
    edges = np.linspace(0, n, chunks + 1).round().astype(int)
    return [slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b > a]


class Evaluator:
    """Evaluates populations serially, on a process pool, or on a dask cluster (a context manager).

    Args:
        workers: process count (1 = in-process).
        scheduler: dask scheduler address (``tcp://host:port``); overrides ``workers``.
        connect_timeout_s: how long to try to reach the scheduler [s].
    """

    def __init__(self, workers: int = 1, scheduler: str | None = None, connect_timeout_s: float = 10.0) -> None:
        from lanenav_gym.cli import UsageError

        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise UsageError(f"--workers must be an integer >= 1, got {workers!r}")
        self.workers = workers
        self.scheduler = scheduler
        self._pool: Any = None
        self._client: Any = None
        self._executor: Any = None
        self.chunks = 1
        if scheduler:
            try:
                from distributed import Client
            except ImportError:
                raise UsageError("--scheduler needs dask.distributed: pip install 'lanenav-gym[tune]'") from None
            try:
                self._client = Client(scheduler, timeout=f"{connect_timeout_s}s", set_as_default=False)
            except (OSError, TimeoutError, ValueError) as exc:
                raise UsageError(f"cannot reach the dask scheduler at {scheduler!r}: {exc}") from None
            self._load_plugins_on_workers()
            self._executor = self._client.get_executor(pure=False)
            info = self._client.scheduler_info()
            threads = sum(int(w.get("nthreads", 1)) for w in info.get("workers", {}).values())
            self.chunks = max(1, threads)
        elif workers > 1:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            method = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
            self._pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context(method),
                                             initializer=_worker_init, initargs=pool_initargs())
            self._executor = self._pool
            self.chunks = workers

    def _load_plugins_on_workers(self) -> None:
        """Register the worker plugin that loads this process's user controllers (``--plugin`` modules and
        the ``lanenav.controllers`` entry points) on every worker of the cluster, current and future."""
        from agents.dask_plugin import LoadControllers
        from agents.plugins import specs
        from lanenav_gym.cli import UsageError

        try:
            self._client.register_plugin(LoadControllers(specs()))
        except Exception as exc:
            self.close()
            raise UsageError(f"the dask workers at {self.scheduler!r} could not load the controller "
                               f"plugins: {type(exc).__name__}: {exc}") from exc

    @property
    def description(self) -> str:
        """Human-readable backend name."""
        if self._client is not None:
            return f"dask {self.scheduler} ({self.chunks} threads)"
        if self._pool is not None:
            return f"process pool ({self.workers} workers)"
        return "serial"

    def evaluate(self, space: GainSpace, u: NDArray[np.float64], speed: float, scenarios: Scenarios,
                 seeds: tuple[int, ...], weights: Weights, values: NDArray[np.float64] | None = None,
                 ) -> EvalResult:
        """Costs and records of population ``u`` (P, d) at ``speed`` on ``scenarios`` with ``seeds``
        (``values``: physical gains (P, d) used instead of ``u``)."""
        u = np.atleast_2d(np.asarray(u, dtype=np.float64))
        vals = None if values is None else np.atleast_2d(np.asarray(values, dtype=np.float64))
        if self._executor is None or u.shape[0] == 1:
            return run_task(EvalTask(space, u, speed, scenarios, tuple(seeds), weights, vals))
        tasks = [EvalTask(space, u[sl], speed, scenarios, tuple(seeds), weights,
                          None if vals is None else vals[sl])
                 for sl in split_rows(u.shape[0], self.chunks)]
        return EvalResult.concat(list(self._executor.map(run_task, tasks)))

    def close(self) -> None:
        """Shut the pool or the client down."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        if self._client is not None:
            try:
                self._client.close()
            finally:
                self._client = None
        self._executor = None

    def __enter__(self) -> Evaluator:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
