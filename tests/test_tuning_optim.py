"""Optimisers: ask/tell on a quadratic, pickle-resume gives the identical trajectory, global RNG untouched."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from lanenav_gym.errors import ConfigError
from tuning.optimizers import METHODS, CMAOptimizer, make_optimizer

C = np.array([0.3, 0.7, 0.55])


def f(x):
    return ((x - C) ** 2).sum(axis=1) + 0.1 * (x[:, 0] - C[0]) * (x[:, 1] - C[1])


def drive(opt, budget, snapshot_at=None):
    snap = None
    while opt.evaluations < budget:
        x = opt.ask()
        if x is None:
            break
        assert x.shape[1] == 3 and np.all((x >= 0) & (x <= 1))
        opt.tell(x, f(x))
        if snapshot_at is not None and opt.generation == snapshot_at:
            snap = pickle.dumps(opt)
    return snap


@pytest.mark.parametrize("method", METHODS)
def test_minimises_a_quadratic(method):
    opt = make_optimizer(method, 3, np.full(3, 0.5), sigma0=0.2, popsize=12, seed=5, budget=400)
    drive(opt, 400)
    opt.close()
    assert opt.best_f < 1e-3
    assert np.max(np.abs(opt.recommendation() - C)) < 0.05


@pytest.mark.parametrize("method", METHODS)
def test_pickle_resume_is_identical(method):
    a = make_optimizer(method, 3, np.full(3, 0.5), sigma0=0.2, popsize=12, seed=9, budget=300)
    snap = drive(a, 300, snapshot_at=4)
    a.close()
    assert snap is not None
    b = pickle.loads(snap)
    np.random.seed(12345)  # other users of the global RNG must not matter
    drive(b, 300)
    b.close()
    assert b.evaluations == a.evaluations
    np.testing.assert_array_equal(b.recommendation(), a.recommendation())
    assert b.best_f == a.best_f


def test_cma_leaves_global_numpy_rng_alone():
    np.random.seed(7)
    expected = np.random.rand(3)
    np.random.seed(7)
    opt = CMAOptimizer(3, np.full(3, 0.5), popsize=8, seed=1)
    x = opt.ask()
    opt.tell(x, f(x))
    opt.ask()
    np.testing.assert_array_equal(np.random.rand(3), expected)


def test_different_seeds_differ_and_errors():
    a = CMAOptimizer(3, np.full(3, 0.5), popsize=8, seed=1).ask()
    b = CMAOptimizer(3, np.full(3, 0.5), popsize=8, seed=2).ask()
    assert not np.array_equal(a, b)
    with pytest.raises(ConfigError, match="unknown optimiser"):
        make_optimizer("bfgs", 3, np.full(3, 0.5))
    with pytest.raises(ConfigError, match="sigma0"):
        CMAOptimizer(3, np.full(3, 0.5), sigma0=2.0)
    opt = CMAOptimizer(3, np.full(3, 0.5), popsize=8, seed=1)
    x = opt.ask()
    with pytest.raises(ValueError, match="tell expects"):
        opt.tell(x, np.zeros(3))


@pytest.mark.parametrize("method", ["cma", "de"])
def test_optimisers_never_touch_the_global_rng_while_other_threads_use_it(method):
    """Another thread's seeded global-RNG draws stay exact while the optimiser asks and tells (an
    optimiser that swapped the global state around ask/tell would hand that thread foreign draws)."""
    import sys
    import threading

    np.random.seed(3)
    expected = np.random.rand()
    bad, stop = [], threading.Event()

    def user():
        while not stop.is_set():
            np.random.seed(3)
            if np.random.rand() != expected:
                bad.append(1)

    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)
    t = threading.Thread(target=user, daemon=True)
    t.start()
    try:
        opt = make_optimizer(method, 3, np.full(3, 0.5), popsize=8, seed=1)
        for _ in range(60):
            x = opt.ask()
            opt.tell(x, f(x))
        opt.close()
    finally:
        stop.set()
        t.join()
        sys.setswitchinterval(old)
    assert not bad


def test_thread_bridge_ask_times_out_with_a_clear_error():
    import threading

    from tuning.optimizers import _ThreadBridge

    release = threading.Event()

    class Stuck(_ThreadBridge):
        method = "stuck"
        ask_timeout_s = 0.3

        def __init__(self):
            self._args = {}
            super().__init__(2)

        def _run(self, objective):
            release.wait(10)  # a solver that never hands over candidates

    opt = Stuck()
    with pytest.raises(TimeoutError, match=r"stuck: the scipy solver thread handed over no candidates within 0.3 s"):
        opt.ask()
    release.set()
