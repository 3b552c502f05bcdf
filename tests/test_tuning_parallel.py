"""Process pool and a real dask LocalCluster give the serial results bit for bit."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from lanenav_gym.cli import UsageError
from tuning.bench import smoke_config
from tuning.objective import Weights
from tuning.parallel import Evaluator, split_rows
from tuning.runner import default_search_scenarios, tune
from tuning.space import GainSpace

SP = GainSpace.from_controller("thesis")
SC = dataclasses.replace(default_search_scenarios(), lap_fraction=0.02)


def test_split_rows():
    assert split_rows(5, 2) == [slice(0, 2), slice(2, 5)] or split_rows(5, 2) == [slice(0, 3), slice(3, 5)]
    assert sum(s.stop - s.start for s in split_rows(7, 3)) == 7
    assert len(split_rows(2, 8)) == 2


def test_process_pool_equals_serial_and_tune_is_identical(tmp_path):
    u = np.random.default_rng(2).uniform(size=(5, 3))
    serial = Evaluator().evaluate(SP, u, 2.0, SC, (3, 4), Weights())
    with Evaluator(workers=2) as ev:
        pooled = ev.evaluate(SP, u, 2.0, SC, (3, 4), Weights())
        np.testing.assert_array_equal(serial.costs, pooled.costs)
        assert [r["metrics"] for m in serial.records for r in m] == [r["metrics"] for m in pooled.records for r in m]
        cfg = smoke_config(budget=40, popsize=4, speeds=(2.0,))
        tune(cfg, tmp_path / "pool", evaluator=ev, progress=False)
    tune(cfg, tmp_path / "serial", progress=False)
    assert (json.loads((tmp_path / "pool" / "schedule.json").read_text())
            == json.loads((tmp_path / "serial" / "schedule.json").read_text()))


def test_dask_local_cluster_equals_serial():
    distributed = pytest.importorskip("distributed")
    u = np.random.default_rng(5).uniform(size=(4, 3))
    serial = Evaluator().evaluate(SP, u, 1.5, SC, (7, 8), Weights())
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        with Evaluator(scheduler=cluster.scheduler_address) as ev:
            assert ev.chunks == 2 and "dask" in ev.description
            remote = ev.evaluate(SP, u, 1.5, SC, (7, 8), Weights())
    np.testing.assert_array_equal(serial.costs, remote.costs)


def test_unreachable_scheduler_and_bad_workers():
    pytest.importorskip("distributed")
    with pytest.raises(UsageError, match="cannot reach the dask scheduler"):
        Evaluator(scheduler="tcp://127.0.0.1:9", connect_timeout_s=1.0)
    with pytest.raises(UsageError, match="--workers"):
        Evaluator(workers=0)
