"""Tuning on a profile with randomised uncertain parameters (robust gains): sampling, risk, the run."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from lanenav_gym import profiles
from lanenav_gym.errors import ConfigError
from lanenav_gym.sim import BatchSim
from tuning.bench import smoke_config
from tuning.evaluate import randomize_rows, sim_config
from tuning.objective import Perturbation, Scenarios
from tuning.robust import parse_risk, risk, sample_row_params
from tuning.runner import tune


def test_samples_are_keyed_by_their_seed_and_inside_the_ranges():
    prof = profiles.load("field")
    a = sample_row_params(prof, [7, 8, 9])
    b = sample_row_params(prof, [9, 1, 7])
    assert set(a) == set(prof.ranges)
    for name, (lo, hi) in prof.ranges.items():
        assert np.all((a[name] >= lo) & (a[name] <= hi))
        assert a[name][0] == b[name][2] and a[name][2] == b[name][0]   # seed 7 and 9: same draws anywhere
        assert a[name][0] != a[name][1] or lo == hi
    with pytest.raises(ConfigError, match="has no range"):
        sample_row_params(prof, [1], ["robot.tread_m"])


def test_risk_measures():
    assert risk([1.0, 2.0, 3.0, 4.0], "mean") == 2.5
    assert risk([1.0, 2.0, 3.0, 4.0], "cvar:0.5") == 3.5     # the worst half
    assert risk([1.0, 2.0, 3.0, 4.0], "cvar:1") == 2.5
    assert risk([4.0, 1.0], "cvar:0.01") == 4.0               # at least the worst one
    for bad in ("median", "cvar:0", "cvar:1.5", "cvar:x"):
        with pytest.raises(ConfigError, match="risk must be"):
            parse_risk(bad)


def test_randomize_needs_uncertain_parameters_and_profile_is_validated():
    with pytest.raises(ConfigError, match="needs uncertain parameters"):
        Scenarios(profile="ideal", randomize=True)
    with pytest.raises(ConfigError):
        Scenarios(profile="no-such-robot")
    with pytest.raises(ConfigError, match="risk must be"):
        Scenarios(risk="worst")


def test_rows_meet_the_robot_of_their_seed():
    from lanenav_gym import tracks

    sc = Scenarios(profile="field", randomize=True, seeds=2, lap_fraction=0.05)
    tr = tracks.load("ai-formula")
    cfg = sim_config(sc, tr, Perturbation(), 1.5)
    assert cfg.profile_name == "field" and cfg.dt == profiles.load("field").values["sim.dt"]
    sim = BatchSim(cfg, 6, track=tr)
    seeds = [11, 12] * 3                      # 3 candidates x 2 seeds, candidate-major
    randomize_rows(sim, sc, seeds)
    lat = sim.row_params("timing.perception_latency_s")
    assert lat[0] == lat[2] == lat[4] and lat[1] == lat[3] == lat[5] and lat[0] != lat[1]
    # without randomize the rows keep the profile's nominal values
    sim2 = BatchSim(cfg, 2, track=tr)
    randomize_rows(sim2, dataclasses.replace(sc, randomize=False), [11, 12])
    nominal = profiles.load("field").values["timing.perception_latency_s"]
    assert np.all(sim2.row_params("timing.perception_latency_s") == nominal)


def test_randomized_cvar_run_finishes_and_records_the_profile(tmp_path):
    base = smoke_config(budget=60, popsize=4, speeds=(1.5,))
    sc = dataclasses.replace(base.scenarios, profile="field", randomize=True, risk="cvar:0.5")
    cfg = dataclasses.replace(base, scenarios=sc, final=dataclasses.replace(base.final_scenarios, profile="field",
                                                                             randomize=True, risk="cvar:0.5"))
    res = tune(cfg, tmp_path / "run", progress=False)
    assert res.stages and np.isfinite(res.stages[0]["cost"])
    meta = json.loads((tmp_path / "run" / "schedule.json").read_text())["meta"]
    assert meta["profile"] == "field" and meta["randomize"] is True and meta["risk"] == "cvar:0.5"
    stored = json.loads((tmp_path / "run" / "config.json").read_text())
    assert stored["scenarios"]["randomize"] is True and stored["scenarios"]["profile"] == "field"


def test_controller_at_schedule_names_a_scheduled_policy(tmp_path):
    import agents
    from agents.schedule import Schedule

    p = tmp_path / "s.json"
    p.write_text(json.dumps(Schedule.from_points({1.0: {"lambda_a": 0.2}, 3.0: {"lambda_a": 0.6}},
                                                 controller="thesis").to_dict()))
    obs = np.array([[2.0, 0.3, 2.5, 0.4, 3.0, 0.5, 1.9, 0.01, 2.0, 1, 1]])
    a = agents.make(f"thesis@{p}").act(obs)
    b = agents.make("thesis", schedule=str(p)).act(obs)
    c = agents.make("thesis").act(obs)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    with pytest.raises(ValueError, match="empty schedule path"):
        agents.make("thesis@")
    with pytest.raises(ConfigError, match="not found"):
        agents.make(f"thesis@{tmp_path / 'missing.json'}")
