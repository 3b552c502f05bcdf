"""Journal: flushed JSONL, half-written last line tolerated and repaired; atomic state pickles."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tuning.journal import Journal, load_state, read_journal, repair_tail, save_state


def test_records_are_flushed_as_written(tmp_path):
    p = tmp_path / "evals.jsonl"
    j = Journal(p)
    j.write({"type": "eval", "x": np.array([0.5, 0.25]), "cost": np.float64(1.5), "nan": float("nan")})
    # readable before close: flushed to the OS
    recs = read_journal(p)
    assert recs == [{"type": "eval", "x": [0.5, 0.25], "cost": 1.5, "nan": None}]
    j.close()


def test_half_written_last_line_is_tolerated_and_cut(tmp_path):
    p = tmp_path / "evals.jsonl"
    with Journal(p) as j:
        j.write({"a": 1})
        j.write({"a": 2})
    with p.open("a") as fh:
        fh.write('{"a": 3, "b": [1, 2')  # killed mid-write
    assert read_journal(p) == [{"a": 1}, {"a": 2}]
    with Journal(p) as j:  # reopening repairs the tail, next record starts on a fresh line
        j.write({"a": 4})
    assert read_journal(p) == [{"a": 1}, {"a": 2}, {"a": 4}]
    # a complete-but-invalid last line with newline is also cut
    with p.open("a") as fh:
        fh.write('{"a": \n')
    assert repair_tail(p) > 0
    assert [json.loads(x) for x in p.read_text().splitlines()] == [{"a": 1}, {"a": 2}, {"a": 4}]


def test_corrupt_line_in_the_middle_raises(tmp_path):
    p = tmp_path / "evals.jsonl"
    p.write_text('{"a": 1}\nnot json\n{"a": 2}\n')
    with pytest.raises(ValueError, match=":2: corrupt"):
        read_journal(p)


def test_state_is_replaced_atomically(tmp_path):
    p = tmp_path / "state.pkl"
    save_state(p, {"gen": 1, "rng": np.random.default_rng(0).bit_generator.state})
    save_state(p, {"gen": 2})
    assert load_state(p) == {"gen": 2}
    assert not (tmp_path / "state.pkl.tmp").exists()
