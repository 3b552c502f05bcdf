"""Shared test set-up: fixed torch threads and seeds, without importing torch for tests that do not use it.

Every test (including the module-scoped fixtures it triggers, e.g. a tiny PPO training run) runs with
``torch.set_num_threads(1)`` and ``torch.manual_seed(0)`` whenever torch is already imported or the test
is marked ``@pytest.mark.torch``; Python's ``random`` and NumPy's legacy global RNG are seeded with 0 for
every test. The previous thread count and RNG states are restored afterwards, so a test cannot change
another one's numbers. ``torch_fixed`` gives a test the (imported, fixed) torch module explicitly.
"""

from __future__ import annotations

import random
import sys
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

SEED = 0


def _wants_torch(item: pytest.Item) -> bool:
    return "torch" in sys.modules or item.get_closest_marker("torch") is not None


class _Fixed:
    """Fix threads and seeds on enter, restore on exit."""

    def __init__(self, with_torch: bool) -> None:
        self.with_torch = with_torch
        self.torch: Any = None

    def __enter__(self) -> _Fixed:
        self._py_state = random.getstate()
        self._np_state = np.random.get_state()
        random.seed(SEED)
        np.random.seed(SEED)
        if self.with_torch:
            import torch

            self.torch = torch
            self._threads = torch.get_num_threads()
            self._torch_rng = torch.get_rng_state()
            torch.set_num_threads(1)
            torch.manual_seed(SEED)
        return self

    def __exit__(self, *exc: object) -> None:
        random.setstate(self._py_state)
        np.random.set_state(self._np_state)
        if self.torch is not None:
            self.torch.set_num_threads(self._threads)
            self.torch.set_rng_state(self._torch_rng)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> Iterator[None]:
    # wraps set-up (module fixtures too), call and tear-down of one test
    with _Fixed(_wants_torch(item)):
        return (yield)


@pytest.fixture
def torch_fixed() -> Iterator[Any]:
    """The torch module with one thread and seed 0 for this test (restored after)."""
    with _Fixed(True) as f:
        yield f.torch
