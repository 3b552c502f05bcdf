"""Batched evaluation: per-row gains, chunking does not change results, common random numbers."""

from __future__ import annotations

import dataclasses

import numpy as np

from tuning.evaluate import EvalResult, EvalTask, evaluate_members, generation_seeds, run_task
from tuning.objective import Perturbation, Scenarios, Weights
from tuning.runner import default_search_scenarios
from tuning.space import GainSpace

SP = GainSpace.from_controller("thesis")
SC = dataclasses.replace(default_search_scenarios(), lap_fraction=0.03)


def test_chunks_equal_whole_population_bit_for_bit():
    u = np.random.default_rng(0).uniform(size=(5, 3))
    seeds = (4, 5)
    whole = run_task(EvalTask(SP, u, 2.0, SC, seeds))
    parts = EvalResult.concat([run_task(EvalTask(SP, u[:2], 2.0, SC, seeds)),
                               run_task(EvalTask(SP, u[2:], 2.0, SC, seeds))])
    np.testing.assert_array_equal(whole.costs, parts.costs)
    assert whole.evaluations == 10
    assert [r["seed"] for r in whole.records[0]] == [4, 5]


def test_common_random_numbers_and_seed_effect():
    u0 = SP.default_unit()
    u = np.vstack([u0, u0, u0])
    res = run_task(EvalTask(SP, u, 2.0, SC, (1, 2)))
    assert res.costs[0] == res.costs[1] == res.costs[2]  # same gains, same seeds -> same cost
    a, b = res.records[0]
    assert a["metrics"]["mae_lateral_m"] != b["metrics"]["mae_lateral_m"]  # offsets differ per seed
    assert generation_seeds(1, 0, 3, 2) == generation_seeds(1, 0, 3, 2)
    assert generation_seeds(1, 0, 3, 2) != generation_seeds(1, 0, 4, 2)
    assert generation_seeds(1, 0, -1, 2) != generation_seeds(1, 0, 0, 2)


def test_exact_values_match_members_path_and_bad_gains_cost_more():
    sc = Scenarios(lap_fraction=0.15, perturbations=(Perturbation("nominal"),))
    vals = np.vstack([SP.defaults(), [0.005, 0.02, 0.001]])
    res = run_task(EvalTask(SP, SP.to_unit(vals), 2.0, sc, (0,), Weights(), values=vals))
    mem, traces = evaluate_members("thesis", 2.0, sc, (0,), [{}, dict(zip(SP.names, vals[1]))], record=1)
    np.testing.assert_allclose(res.costs, mem.costs, rtol=1e-12)
    assert len(traces[0][0]["x"]) > 10
    assert res.costs[1] > res.costs[0]
