"""The cost-only paths of the core's step (issue 9) give what the straightforward code gives, bit for bit:
the fmod-free Python modulo, the laps / lines seen / done filled in the kernel, ``StepInfo.row`` and the
in-kernel finiteness check of the actions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from lanenav_gym.sim import BatchSim, SimConfig
from lanenav_gym.sim import core
from lanenav_gym.track.kernels import imod, pmod


@njit(cache=False)
def _pmod_all(x, y, out):
    for k in range(x.shape[0]):
        out[k] = pmod(x[k], y)


@njit(cache=False)
def _imod_all(j, m, out):
    for k in range(j.shape[0]):
        out[k] = imod(j[k], m)


@pytest.mark.parametrize("y", [2.0 * math.pi, 0.1, 187.3])
def test_pmod_is_python_modulo_bit_for_bit(y):
    rng = np.random.default_rng(0)
    tiny = np.nextafter(0.0, 1.0)
    x = np.concatenate([
        [0.0, -0.0, y, -y, np.nextafter(y, 0.0), -np.nextafter(y, 0.0), tiny, -tiny, 1e-300, -1e-300,
         np.nextafter(-y, 0.0), np.nextafter(-y, -1.0), 3 * y, -3 * y, 1e12, -1e12],
        rng.uniform(-2.5 * y, 2.5 * y, 3000), rng.uniform(-1e-12, 1e-12, 200)])
    out = np.empty_like(x)
    _pmod_all(x, y, out)
    ref = np.array([xx % y for xx in x.tolist()])   # Python float modulo
    assert out.tobytes() == ref.tobytes()


def test_imod_is_python_modulo():
    j = np.arange(-2500, 2500, dtype=np.int64)
    out = np.empty_like(j)
    _imod_all(j, 997, out)
    assert out.tolist() == [v % 997 for v in j.tolist()]


def _sim(n=5, **kw):
    sim = BatchSim(SimConfig(**kw), n)
    sim.seed(7)
    sim.reset()
    return sim


def test_laps_lines_done_and_steps_match_their_formulas():
    sim = _sim(6, sensors={"frame_drop_prob": 0.3})
    rng = np.random.default_rng(3)
    # some rows several laps on (the kernel's lap count must agree with the numpy formula there too)
    sim.progress[:] = [0.0, 0.5, 1.0, 2.0, 3.0, 7.0]
    sim.progress[:] *= sim.length
    sim.progress[1] -= 1e-9
    seen_lap = set()
    for k in range(150):
        a = np.column_stack([rng.uniform(0.5, 3.0, 6), rng.uniform(-0.5, 0.5, 6)])
        active = None if k % 3 else rng.random(6) < 0.6
        steps_before = sim.steps.copy()
        _, _, term, trunc, info = sim.step(a, active=active)
        lap = (np.maximum(sim.progress, 0.0) // sim.length).astype(np.int64)
        assert info.lap.tolist() == lap.tolist()
        assert info.lines_seen.tolist() == (sim.left_seen.astype(np.int64) + sim.right_seen).tolist()
        stepped = np.ones(6, bool) if active is None else active
        assert (sim.steps - steps_before).tolist() == stepped.astype(int).tolist()
        assert sim.done[stepped].tolist() == (term | trunc)[stepped].tolist()
        seen_lap.update(info.lap.tolist())
        if sim.done.any():
            sim.reset(mask=sim.done.copy())
    assert len(seen_lap) >= 3            # several lap counts were exercised


def test_step_info_row_equals_the_fields():
    sim = _sim(3)
    for _ in range(20):
        _, _, _, _, info = sim.step(np.tile([1.4, 0.1], (3, 1)))
    for i in range(3):
        fast = info.row(i)
        plain = core.StepInfo(**{f: getattr(info, f) for f in core.StepInfo.__dataclass_fields__}).row(i)
        assert list(fast) == list(plain)
        for key in fast:
            if key == "reward_terms":
                assert fast[key] == plain[key]
                assert [type(v) for v in fast[key].values()] == [float] * len(fast[key])
            else:
                assert fast[key] == plain[key] and type(fast[key]) is type(plain[key]), key


def test_each_step_returns_a_new_info_with_its_own_reward_terms():
    sim = _sim(2)
    a = np.tile([1.4, 0.1], (2, 1))
    info1 = sim.step(a)[4]
    info1.reward_terms["extra"] = np.zeros(2)
    info2 = sim.step(a)[4]
    assert info2 is not info1 and "extra" not in info2.reward_terms


@pytest.mark.parametrize("wheel_noise", [0.0, 0.05])
@pytest.mark.parametrize("partial", [False, True])
def test_non_finite_action_raises_and_changes_nothing(wheel_noise, partial):
    sim = _sim(4, robot={"wheel_noise_std_mps": wheel_noise})
    a = np.tile([1.4, 0.1], (4, 1))
    sim.step(a)
    before = (sim.state.copy(), sim.steps.copy(), sim._rng.copy(), sim.obs.copy(),
              [r.bit_generator.state for r in sim.rngs])
    bad = a.copy()
    bad[2, 1] = np.nan                   # a row that is not stepped is checked too
    active = np.array([True, True, False, True]) if partial else None
    with pytest.raises(ValueError, match="robot 2 is not finite"):
        sim.step(bad, active=active)
    assert sim.state.tobytes() == before[0].tobytes()
    assert sim.steps.tolist() == before[1].tolist() and sim._rng.tolist() == before[2].tolist()
    assert sim.obs.tobytes() == before[3].tobytes()
    assert [r.bit_generator.state for r in sim.rngs] == before[4]
