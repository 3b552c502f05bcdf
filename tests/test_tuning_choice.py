"""What a tuning run hands on: schedule.json with the fixed gains, the final choice on search + final
scenarios, and labels that name the controller whose defaults are the baseline."""

from __future__ import annotations

import json

import numpy as np
import pytest

import agents
from tuning.bench import smoke_config
from tuning.journal import read_journal
from tuning.objective import Scenarios
from tuning.runner import tune, write_schedule


def _stage(speed, gains):
    m = {"mae_lateral_m": 0.05, "lap_completed": 1.0}
    return {"speed": speed, "gains": gains, "cost": 1.0, "metrics": m,
            "baseline": {"gains": {k: 1.0 for k in gains}, "cost": 2.0, "metrics": m}}


def test_schedule_json_holds_the_fixed_gains(tmp_path):
    cfg = smoke_config(controller="stanley", only=("k", "k_h"), fixed={"k_s": 0.2})
    path = write_schedule(cfg, [_stage(1.5, {"k": 1.2, "k_h": 2.5}), _stage(2.0, {"k": 1.4, "k_h": 2.0})],
                          tmp_path / "schedule.json")
    d = json.loads(path.read_text())
    assert d["gains"]["k_s"] == [0.2, 0.2]
    g = agents.make("stanley", schedule=str(path)).gains_for(np.array([1.5, 1.75, 3.0]))
    np.testing.assert_array_equal(g.k_s, [0.2, 0.2, 0.2])  # not the default 0.5
    np.testing.assert_allclose(g.k, [1.2, 1.3, 1.4], rtol=1e-12)


def test_final_choice_uses_the_search_and_the_final_scenarios(tmp_path):
    final = Scenarios(lap_fraction=0.04, seeds=1)
    cfg = smoke_config(speeds=(1.5,), budget=40, popsize=4, top_k=1, final=final)
    assert cfg.reeval_evaluations() == 1 * (cfg.scenarios.per_candidate + final.per_candidate)
    res = tune(cfg, tmp_path / "run", progress=False)
    stage = res.stages[0]
    recs = [r for r in read_journal(tmp_path / "run" / "evals.jsonl") if r["type"] == "reeval"]
    by_set = {name: [r for r in recs if r["scenarios"] == name] for name in ("search", "final")}
    assert len(by_set["search"]) == cfg.scenarios.per_candidate and len(by_set["final"]) == final.per_candidate
    assert {r["covered_m"] > 0 for r in recs} == {True}
    base = [r for r in read_journal(tmp_path / "run" / "evals.jsonl") if r["type"] == "baseline"]
    assert sorted(r["scenarios"] for r in base) == ["final", "search", "search"]
    # the chosen cost is the mean over both sets
    pool = recs if stage["chosen"] == "search" else base
    assert stage["cost"] == pytest.approx(np.mean([r["cost"] for r in pool]), rel=1e-12)


def test_report_labels_name_the_controller():
    from tuning.report import Comparison, _gain_table, _summary_table

    cfg = smoke_config(controller="stanley")
    gains = _gain_table(cfg, [_stage(1.5, {"k": 1.2, "k_h": 2.5, "k_s": 0.4})])
    m = {"mae_lateral_m": 0.05, "lap_completed": True}
    summary = _summary_table([Comparison("ai-formula", 1.5, "tuned", m, m, 100.0, {})], "stanley")
    text = "\n".join(gains + summary)
    assert "k stanley defaults" in text and "MAE lat stanley defaults" in text
    assert "thesis" not in text
