"""Derivative-free optimisers behind one ask/tell interface, on the unit box ``[0, 1]^d``.

* ``cma`` (default): pycma's CMA-ES (``bounds=[0, 1]``, BoundTransform). pycma samples with its
  ``randn`` option (by default the global ``numpy.random``, which its ``seed`` option would re-seed); this
  wrapper passes the ``randn`` of a ``RandomState`` it owns (seeded from ``seed``, pickled with it) and
  no pycma seed, so the global ``numpy.random`` state is neither read nor changed: runs are reproducible
  whatever else uses ``numpy.random`` and a pickle restores the RNG exactly.
* ``de``: scipy's ``differential_evolution`` (``vectorized=True``, ``updating='deferred'``,
  ``polish=False``). scipy has no ask/tell, so the solver runs in a worker thread whose vectorised
  objective hands each generation to ``ask`` and waits for ``tell``. Its state is (arguments, told
  history): unpickling replays the history into a fresh solver (deterministic with the seed), which
  reaches exactly the same point.
* ``nelder-mead``, ``powell``: ``scipy.optimize.minimize`` with bounds, one point per ask (local
  refinement); same thread bridge.

All optimisers minimise. ``ask()`` returns ``(P, d)`` candidates or None when the optimiser has stopped;
``tell(X, f)`` takes the costs ``(P,)`` of exactly the asked rows.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from typing import Any, Callable

import numpy as np
from numpy.typing import NDArray

from lanenav_gym.errors import ConfigError

METHODS = ("cma", "de", "nelder-mead", "powell")


class AskTell:
    """Common interface and bookkeeping (best point seen, evaluation count)."""

    method: str = ""

    def __init__(self, dim: int) -> None:
        if dim < 1:
            raise ConfigError(f"optimiser dimension must be >= 1, got {dim}")
        self.dim = int(dim)
        self.evaluations = 0
        self.best_x: NDArray[np.float64] | None = None
        self.best_f = math.inf
        self.generation = 0

    def ask(self) -> NDArray[np.float64] | None:  # pragma: no cover - abstract
        raise NotImplementedError

    def tell(self, x: NDArray[np.float64], f: NDArray[np.float64]) -> None:
        x = np.asarray(x, dtype=np.float64)
        f = np.asarray(f, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != self.dim or f.shape != (x.shape[0],):
            raise ValueError(f"tell expects X (P, {self.dim}) and f (P,), got {x.shape} and {f.shape}")
        self.evaluations += x.shape[0]
        self.generation += 1
        i = int(np.argmin(f))
        if f[i] < self.best_f:
            self.best_f = float(f[i])
            self.best_x = x[i].copy()
        self._tell(x, f)

    def _tell(self, x: NDArray[np.float64], f: NDArray[np.float64]) -> None:  # pragma: no cover
        raise NotImplementedError

    def recommendation(self) -> NDArray[np.float64]:
        """The point the optimiser would return now (CMA: the distribution mean; others: best seen)."""
        if self.best_x is None:
            raise RuntimeError("no evaluations told yet")
        return self.best_x.copy()

    def close(self) -> None:
        """Release resources (worker threads)."""


# ---------------------------------------------------------------------------------------------- CMA-ES
class CMAOptimizer(AskTell):
    """pycma CMA-ES on [0, 1]^d.

    Args:
        dim: dimension d.
        x0: start point in the unit box (d,).
        sigma0: initial step size (unit-box units; 0.25 for a cold start, ~0.1 warm).
        popsize: population per generation (None = pycma's ``4 + 3 ln d``).
        seed: seed (> 0; pycma treats 0 as "clock").
    """

    method = "cma"

    def __init__(self, dim: int, x0: NDArray[np.float64], sigma0: float = 0.25, popsize: int | None = None,
                 seed: int = 1) -> None:
        super().__init__(dim)
        import cma

        if not 0 < sigma0 <= 1:
            raise ConfigError(f"sigma0 must be in (0, 1] (unit-box units), got {sigma0}")
        # pycma samples with opts["randn"]: a generator owned (and pickled) by this object; seed NaN tells
        # pycma not to seed (its seeding would re-seed the global numpy.random)
        self._rs = np.random.RandomState(int(seed) % (2**31 - 2) + 1)
        opts: dict[str, Any] = {"bounds": [0.0, 1.0], "seed": float("nan"), "randn": self._rs.randn,
                                "verbose": -9, "tolfun": 0.0, "tolfunhist": 0.0, "tolflatfitness": 10**9,
                                "tolx": 1e-6, "maxiter": 10**9}
        if popsize is not None:
            opts["popsize"] = int(popsize)
        x0 = np.clip(np.asarray(x0, dtype=np.float64), 1e-6, 1 - 1e-6)
        self.es = cma.CMAEvolutionStrategy(x0, float(sigma0), opts)
        self.popsize = int(self.es.popsize)
        self._pending: NDArray[np.float64] | None = None

    def ask(self) -> NDArray[np.float64] | None:
        if self.es.stop():
            return None
        xs = self.es.ask()
        self._pending = np.asarray(xs, dtype=np.float64)
        return np.clip(self._pending.copy(), 0.0, 1.0)

    def _tell(self, x, f) -> None:
        if self._pending is None or self._pending.shape != x.shape:
            raise RuntimeError("tell() without a matching ask()")
        self.es.tell(list(self._pending), list(f))
        self._pending = None

    def recommendation(self) -> NDArray[np.float64]:
        """CMA's ``xfavorite`` (the distribution mean, mapped into the box): robust under noise."""
        return np.clip(np.asarray(self.es.result.xfavorite, dtype=np.float64), 0.0, 1.0)

    @property
    def sigma(self) -> float:
        """Current overall step size."""
        return float(self.es.sigma)


# ---------------------------------------------------------------------------------------------- bridge
class _Abort(Exception):
    """Raised inside the scipy objective to stop the solver thread."""


class _ThreadBridge(AskTell):
    """Drives a blocking scipy routine ``run(objective)`` from ask/tell through two queues.

    The objective receives ``(d,)`` (one point) or ``(d, S)`` (vectorised) and blocks until ``tell``.
    State for pickling = constructor arguments + told history; unpickling replays the history.
    ``ask`` waits at most ``ask_timeout_s`` [s] for the solver thread's next candidates (TimeoutError).
    """

    #: longest wait [s] for the solver thread to hand over its next candidates (it needs milliseconds)
    ask_timeout_s: float = 120.0

    def __init__(self, dim: int) -> None:
        super().__init__(dim)
        self.history: list[tuple[NDArray[np.float64], NDArray[np.float64]]] = []
        self._init_runtime()

    def _init_runtime(self) -> None:
        self._to_opt: queue.Queue = queue.Queue()
        self._from_opt: queue.Queue = queue.Queue()
        self._thread: threading.Thread | None = None
        self._finished = False
        self._pending: NDArray[np.float64] | None = None
        self._vector_last = False
        self.result: Any = None
        self._error: BaseException | None = None

    # subclasses implement this: run the scipy routine with ``objective``
    def _run(self, objective: Callable[[NDArray[np.float64]], Any]) -> Any:  # pragma: no cover
        raise NotImplementedError

    def _objective(self, x: NDArray[np.float64]):
        x = np.asarray(x, dtype=np.float64)
        vector = x.ndim == 2
        pts = x.T.copy() if vector else x[None, :].copy()
        self._from_opt.put(("ask", pts, vector))
        msg = self._to_opt.get()
        if msg is None:
            raise _Abort()
        f = np.asarray(msg, dtype=np.float64)
        return f if vector else float(f[0])

    def _thread_main(self) -> None:
        try:
            self.result = self._run(self._objective)
        except _Abort:
            pass
        except BaseException as exc:  # pragma: no cover - surfaced in ask()
            self._error = exc
        self._from_opt.put(("done", None, False))

    def _start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._thread_main, daemon=True, name=f"tuning-{self.method}")
            self._thread.start()

    def _ask_raw(self) -> NDArray[np.float64] | None:
        if self._finished:
            return None
        self._start()
        kind, pts, vector = self._next_message()
        if kind == "done":
            self._finished = True
            if self._error is not None:
                raise self._error
            return None
        self._pending, self._vector_last = pts, vector
        return pts

    def _next_message(self) -> tuple[str, Any, bool]:
        """The solver thread's next message; TimeoutError after ``ask_timeout_s`` without one."""
        deadline = time.monotonic() + self.ask_timeout_s
        while True:
            try:
                return self._from_opt.get(timeout=max(0.0, min(1.0, deadline - time.monotonic())))
            except queue.Empty:
                if self._thread is not None and not self._thread.is_alive() and self._from_opt.empty():
                    raise RuntimeError(f"{self.method}: the optimiser thread ended without a result") from None
                if time.monotonic() >= deadline:
                    raise TimeoutError(
                        f"{self.method}: the scipy solver thread handed over no candidates within "
                        f"{self.ask_timeout_s:g} s (ask_timeout_s); it is stuck or the interpreter is "
                        f"starved; the run can be resumed from its last saved generation") from None

    def _replay(self) -> None:
        hist = self.history
        self.history = []
        for x_h, f_h in hist:
            x = self._ask_raw()
            if x is None or x.shape != x_h.shape or not np.array_equal(x, x_h):
                raise RuntimeError(f"{self.method}: replaying the optimiser history diverged (resume state "
                                   f"does not match this scipy version or seed)")
            self._tell_raw(f_h)
            self.history.append((x_h, f_h))

    def ask(self) -> NDArray[np.float64] | None:
        if self._needs_replay:
            self._needs_replay = False
            self._replay()
        x = self._ask_raw()
        return None if x is None else np.clip(x, 0.0, 1.0)

    def _tell_raw(self, f: NDArray[np.float64]) -> None:
        self._to_opt.put(np.asarray(f, dtype=np.float64))
        self._pending = None

    def _tell(self, x, f) -> None:
        if self._pending is None or self._pending.shape != x.shape:
            raise RuntimeError("tell() without a matching ask()")
        self.history.append((self._pending.copy(), np.asarray(f, dtype=np.float64).copy()))
        self._tell_raw(f)

    _needs_replay = False

    def close(self) -> None:
        if self._thread is not None and self._thread.is_alive():
            self._to_opt.put(None)
            self._thread.join(timeout=5)

    def __getstate__(self) -> dict[str, Any]:
        keep = ("dim", "evaluations", "best_x", "best_f", "generation", "history", "method")
        d = {k: self.__dict__[k] for k in keep if k in self.__dict__}
        d["_args"] = self._args
        return d

    def __setstate__(self, d: dict[str, Any]) -> None:
        self.__dict__.update(d)
        self._init_runtime()
        self._needs_replay = bool(self.history)


class DEOptimizer(_ThreadBridge):
    """scipy ``differential_evolution`` on [0, 1]^d, vectorised, deferred updating, no polish.

    Args:
        dim: dimension d.
        x0: start point (replaces one member of the Latin-hypercube initial population).
        popsize: total population (rounded up to a multiple of d: scipy's popsize is per dimension).
        seed: seed of scipy's generator.
        maxiter: generation limit (the runner stops earlier on its evaluation budget).
    """

    method = "de"

    def __init__(self, dim: int, x0: NDArray[np.float64] | None = None, popsize: int = 16, seed: int = 1,
                 maxiter: int = 10**6) -> None:
        self._args = {"x0": None if x0 is None else np.asarray(x0, dtype=np.float64).copy(),
                      "popsize": max(1, math.ceil(int(popsize) / dim)), "seed": int(seed), "maxiter": int(maxiter)}
        super().__init__(dim)
        self.popsize = self._args["popsize"] * dim

    def _run(self, objective):
        from scipy.optimize import differential_evolution

        a = self._args
        x0 = None if a["x0"] is None else np.clip(a["x0"], 0.0, 1.0)
        return differential_evolution(objective, bounds=[(0.0, 1.0)] * self.dim, x0=x0, popsize=a["popsize"],
                                      maxiter=a["maxiter"], vectorized=True, updating="deferred", polish=False,
                                      init="latinhypercube", tol=0.0, atol=0.0,
                                      rng=np.random.default_rng(a["seed"]))


class LocalOptimizer(_ThreadBridge):
    """``scipy.optimize.minimize`` (Nelder-Mead or Powell) with box bounds [0, 1]^d, one point per ask.

    Args:
        dim: dimension d.
        method: ``"nelder-mead"`` or ``"powell"``.
        x0: start point.
        sigma0: Nelder-Mead initial simplex edge / Powell initial direction length (unit-box units).
        maxfev: evaluation limit given to scipy.
    """

    def __init__(self, dim: int, method: str, x0: NDArray[np.float64], sigma0: float = 0.1,
                 maxfev: int = 10**6) -> None:
        if method not in ("nelder-mead", "powell"):
            raise ConfigError(f"local method must be 'nelder-mead' or 'powell', got {method!r}")
        self.method = method
        self._args = {"method": method, "x0": np.clip(np.asarray(x0, dtype=np.float64), 0.0, 1.0),
                      "sigma0": float(sigma0), "maxfev": int(maxfev)}
        super().__init__(dim)
        self.popsize = 1

    def _run(self, objective):
        from scipy.optimize import minimize

        a = self._args
        x0, s = a["x0"], a["sigma0"]
        bounds = [(0.0, 1.0)] * self.dim
        if a["method"] == "nelder-mead":
            simplex = [x0]
            for j in range(self.dim):
                v = x0.copy()
                v[j] = v[j] + s if v[j] + s <= 1.0 else v[j] - s
                simplex.append(v)
            return minimize(objective, x0, method="Nelder-Mead", bounds=bounds,
                            options={"maxfev": a["maxfev"], "initial_simplex": np.array(simplex),
                                     "xatol": 1e-4, "fatol": 1e-7, "adaptive": False})
        return minimize(objective, x0, method="Powell", bounds=bounds,
                        options={"maxfev": a["maxfev"], "direc": np.eye(self.dim) * s, "xtol": 1e-4,
                                 "ftol": 1e-7})


def make_optimizer(method: str, dim: int, x0: NDArray[np.float64], *, sigma0: float = 0.25,
                   popsize: int | None = None, seed: int = 1, budget: int | None = None) -> AskTell:
    """Build an optimiser by name (``METHODS``); unknown names raise ConfigError."""
    if method == "cma":
        return CMAOptimizer(dim, x0, sigma0=sigma0, popsize=popsize, seed=seed)
    if method == "de":
        return DEOptimizer(dim, x0=x0, popsize=popsize or 16, seed=seed)
    if method in ("nelder-mead", "powell"):
        return LocalOptimizer(dim, method, x0, sigma0=min(sigma0, 0.5), maxfev=budget or 10**6)
    raise ConfigError(f"unknown optimiser method {method!r}; allowed: {', '.join(METHODS)}")


def is_population_method(method: str) -> bool:
    """True for CMA-ES and DE (a population per ask; common random numbers per generation); local
    methods use the same seeds for the whole stage (a deterministic objective)."""
    return method in ("cma", "de")
