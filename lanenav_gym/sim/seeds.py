"""The GNSS/INS estimate stream's seed of a row at each reset, computed in bulk (issue 9, core speed).

At every reset the estimate stream of row i starts from ``child.generate_state(1, np.uint64)[0]``, where
``child`` is the next spawned child (``SeedSequence.spawn``) of the row generator's seed sequence: the k-th
reset after seeding uses child k (``lanenav_gym.sim.timing``: spawning draws nothing from the row's
generator). NumPy builds each child as a ``SeedSequence`` object (about 20 us a row: a third of a
1024-row reset). :class:`ChildSeeds` gives the same 64-bit values from one compiled call for all reset
rows: it keeps each row's entropy words and its count of children, and hashes ``entropy words + spawn key
+ (k,)`` with NumPy's documented ``SeedSequence`` mixing (pool of four 32-bit words; ``hashmix`` / ``mix``
with the constants below), then draws two 32-bit words as ``generate_state`` does.

A row is counted from its seed sequence's ``n_children_spawned`` whenever it gets a new generator (the
identity of ``rngs[i].bit_generator.seed_seq`` is checked at every reset), so the values are NumPy's; the
children are counted here, not by advancing the seed sequence's own counter. A seed sequence whose entropy
or spawn key is not made of non-negative integers, or whose pool is not four words, takes NumPy's path.
``tests/test_parallel_core.py`` checks the values against ``SeedSequence.spawn`` for many seeds and
children.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_M32 = 0xFFFFFFFF
_INIT_A = 0x43B0D7E5
_MULT_A = 0x931E8875
_INIT_B = 0x8B51F9DD
_MULT_B = 0x58F38DED
_MIX_L = 0xCA01F9DD
_MIX_R = 0x4973F715
_POOL = 4
#: entropy words a row may hold (a 128-bit OS seed is 4; a spawn key adds one per level)
MAX_WORDS = 16


def _words(x: int) -> list[int]:
    """A non-negative integer as little-endian 32-bit words (0 -> [0]), as NumPy coerces entropy."""
    if x == 0:
        return [0]
    out = []
    while x:
        out.append(x & _M32)
        x >>= 32
    return out


def prefix_words(seq) -> list[int] | None:
    """The words before the child index of ``seq``'s children (entropy padded to the pool, then the spawn
    key), or None when NumPy's path must be used."""
    ent, key = seq.entropy, seq.spawn_key
    if seq.pool_size != _POOL:
        return None
    ints = (int, np.integer)
    if isinstance(ent, ints) and not isinstance(ent, bool) and ent >= 0:
        run = _words(int(ent))
    elif isinstance(ent, (list, tuple)) and ent and all(isinstance(e, ints) and e >= 0 for e in ent):
        run = [w for e in ent for w in _words(int(e))]
    else:
        return None
    if not all(isinstance(e, ints) and e >= 0 for e in key):
        return None
    run += [0] * max(0, _POOL - len(run))
    out = run + [w for e in key for w in _words(int(e))]
    return out if len(out) < MAX_WORDS else None


@njit(cache=True, nogil=True)
def _hashmix(value, hc):  # pragma: no cover - compiled
    """(hashed value, next hash constant), 32-bit words held in uint64."""
    m = np.uint64(_M32)
    value = (value ^ hc) & m
    hc = (hc * np.uint64(_MULT_A)) & m
    value = (value * hc) & m
    return value ^ (value >> np.uint64(16)), hc


@njit(cache=True, nogil=True)
def _mix(x, y):  # pragma: no cover - compiled
    m = np.uint64(_M32)
    r = (np.uint64(_MIX_L) * x - np.uint64(_MIX_R) * y) & m   # uint64 wraps: the difference mod 2^32
    return r ^ (r >> np.uint64(16))


@njit(cache=True, nogil=True)
def child_states(rows, words, nwords, child, out):  # pragma: no cover - compiled
    """``out[i]`` = the uint64 ``generate_state(1, uint64)`` of child ``child[i]`` of row i's seed sequence
    (its prefix words ``words[i, :nwords[i]]``), for i in ``rows``; then ``child[i] += 1``."""
    m = np.uint64(_M32)
    ent = np.empty(MAX_WORDS + 1, dtype=np.uint64)
    pool = np.empty(_POOL, dtype=np.uint64)
    w = np.empty(2, dtype=np.uint64)
    for r in range(rows.shape[0]):
        i = rows[r]
        n = nwords[i]
        for k in range(n):
            ent[k] = words[i, k]
        c = child[i]
        ent[n] = np.uint64(c) & m   # one word: NumPy counts children in 32 bits
        n += 1
        hc = np.uint64(_INIT_A)
        for k in range(_POOL):
            pool[k], hc = _hashmix(ent[k] if k < n else np.uint64(0), hc)
        for s in range(_POOL):
            for d in range(_POOL):
                if s != d:
                    h, hc = _hashmix(pool[s], hc)
                    pool[d] = _mix(pool[d], h)
        for s in range(_POOL, n):
            for d in range(_POOL):
                h, hc = _hashmix(ent[s], hc)
                pool[d] = _mix(pool[d], h)
        hb = np.uint64(_INIT_B)
        for k in range(2):
            v = (pool[k] ^ hb) & m
            hb = (hb * np.uint64(_MULT_B)) & m
            v = (v * hb) & m
            w[k] = v ^ (v >> np.uint64(16))
        out[i] = w[0] | (w[1] << np.uint64(32))
        child[i] = c + 1


class ChildSeeds:
    """Per-row entropy words and child counts of N row generators (see the module docstring)."""

    def __init__(self, n: int) -> None:
        self.words = np.zeros((n, MAX_WORDS), dtype=np.uint64)
        self.nwords = np.zeros(n, dtype=np.int64)
        self.child = np.zeros(n, dtype=np.int64)
        self._seq: list = [None] * n
        self._fast = np.zeros(n, dtype=bool)

    def _track(self, i: int, seq) -> None:
        self._seq[i] = seq
        pre = prefix_words(seq)
        self._fast[i] = pre is not None
        if pre is not None:
            self.words[i, :len(pre)] = pre
            self.nwords[i] = len(pre)
        self.child[i] = seq.n_children_spawned

    def next_states(self, rows, rngs, out: np.ndarray) -> None:
        """``out[i]`` = the next child's state for each row i of ``rows`` (ints), from generators ``rngs``."""
        seqs = self._seq
        slow = []
        rows = np.asarray(rows, dtype=np.int64)
        for i in rows.tolist():
            seq = rngs[i].bit_generator.seed_seq
            if seq is not seqs[i]:
                self._track(i, seq)
            if not self._fast[i]:
                slow.append(i)
        if slow:
            for i in slow:
                out[i] = seqs[i].spawn(1)[0].generate_state(1, np.uint64)[0]
            fast = rows[self._fast[rows]]
        else:
            fast = rows
        if len(fast):
            child_states(fast, self.words, self.nwords, self.child, out)
