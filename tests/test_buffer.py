"""The curriculum's state buffer (paper Alg. 2): hand-built cases and hypothesis properties.

Candidates carry a state pytree ``{"id": int32, "v": (2,) float32}``; ``id`` names each
candidate uniquely (0 marks an empty slot) so the tests can follow which states the buffer
keeps and check that the state leaves travel with their vectors and scores. Every buffer
function is jitted once at module level and reused.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from zacl.curriculum import buffer as cbuf

INSERT = jax.jit(cbuf.insert, static_argnames=("delta", "max_insert"))
RESCORE = jax.jit(cbuf.rescore, static_argnames=("mode",))
SAMPLE = jax.jit(cbuf.sample_indices, static_argnames=("n",))
EXAMPLE = {"id": jnp.zeros((), jnp.int32), "v": jnp.zeros((2,), jnp.float32)}
NEG_INF = -np.inf


# ---- helpers ------------------------------------------------------------------------------
def empty(capacity):
    return cbuf.init_buffer(EXAMPLE, 2, capacity)


def cands(vecs, first_id=1):
    vecs = jnp.asarray(vecs, jnp.float32)
    ids = jnp.arange(first_id, first_id + vecs.shape[0], dtype=jnp.int32)
    return {"id": ids, "v": vecs}, vecs


def put(buf, vecs, scores, *, first_id=1, delta=1.0, max_insert=16, mask=None, seed=0):
    states, v = cands(vecs, first_id)
    return INSERT(buf, jax.random.PRNGKey(seed), states, v, jnp.asarray(scores, jnp.float32),
                  delta=delta, max_insert=max_insert, mask=mask)


def contents(buf):
    """{id: (vec, score)} of the valid slots, with consistency checks of the pytree."""
    valid = np.asarray(buf.valid)
    ids = np.asarray(buf.states["id"])[valid]
    vecs = np.asarray(buf.vecs)[valid]
    svecs = np.asarray(buf.states["v"])[valid]
    scores = np.asarray(buf.scores)[valid]
    assert len(set(ids.tolist())) == len(ids), f"duplicate ids in buffer: {ids}"
    np.testing.assert_array_equal(svecs, vecs)  # the state leaves follow the vectors
    return {int(i): (v, float(s)) for i, v, s in zip(ids, vecs, scores, strict=True)}


def hand_buffer(scores, valid, capacity=None):
    """A buffer built directly: slot i holds id i + 1 at vector (3 i, 0)."""
    k = len(scores) if capacity is None else capacity
    return cbuf.StateBuffer(
        states={"id": jnp.arange(1, k + 1, dtype=jnp.int32),
                "v": jnp.stack([3.0 * jnp.arange(k), jnp.zeros(k)], -1)},
        vecs=jnp.stack([3.0 * jnp.arange(k), jnp.zeros(k)], -1).astype(jnp.float32),
        scores=jnp.asarray(scores, jnp.float32),
        valid=jnp.asarray(valid, bool),
        born=jnp.zeros((k,), jnp.int32),
    )


def chi2(counts, probs):
    expected = np.asarray(probs) * np.sum(counts)
    return float(np.sum((np.asarray(counts) - expected) ** 2 / expected))


CHI2_999 = {1: 10.83, 2: 13.82, 3: 16.27, 4: 18.47}  # 99.9% quantiles


# ---- init ---------------------------------------------------------------------------------
def test_init_buffer_empty_and_shaped():
    buf = empty(4)
    assert buf.capacity == 4
    assert int(buf.size) == 0
    assert buf.states["id"].shape == (4,) and buf.states["id"].dtype == jnp.int32
    assert buf.states["v"].shape == (4, 2)
    assert buf.vecs.shape == (4, 2)
    assert np.all(np.isneginf(np.asarray(buf.scores)))
    assert not np.any(np.asarray(buf.valid))


@pytest.mark.parametrize("capacity", [0, -1])
def test_init_buffer_refuses_capacity_below_one(capacity):
    with pytest.raises(ValueError, match="capacity"):
        cbuf.init_buffer(EXAMPLE, 2, capacity)


# ---- the distance test --------------------------------------------------------------------
def test_insert_into_empty_buffer():
    buf, n = put(empty(4), [[0.0, 0.0]], [1.0])
    assert int(n) == 1 and int(buf.size) == 1
    c = contents(buf)
    assert list(c) == [1]
    np.testing.assert_array_equal(c[1][0], [0.0, 0.0])
    assert c[1][1] == 1.0


@pytest.mark.parametrize("vec, accepted", [
    ([0.6, 0.6], False),  # distance 0.85
    ([0.0, 0.99], False),
    ([1.0, 0.0], False),  # exactly delta: must *exceed* delta
    ([0.8, 0.8], True),  # distance 1.13
    ([-1.5, 0.0], True),
])
def test_insert_distance_threshold(vec, accepted):
    buf, _ = put(empty(4), [[0.0, 0.0]], [1.0])
    buf2, n = put(buf, [vec], [2.0], first_id=2)
    assert int(n) == int(accepted)
    assert int(buf2.size) == 1 + int(accepted)
    assert (2 in contents(buf2)) == accepted
    assert 1 in contents(buf2)


def test_candidate_tested_against_every_stored_state():
    buf, n = put(empty(5), [[0.0, 0.0], [3.0, 0.0], [0.0, 3.0]], [1.0, 1.0, 1.0])
    assert int(n) == 3
    # Far from the first two stored states, close to the third one.
    buf2, n2 = put(buf, [[0.5, 2.6]], [5.0], first_id=10)
    assert int(n2) == 0 and 10 not in contents(buf2)


@pytest.mark.parametrize("seed", range(5))
def test_two_close_candidates_in_one_batch_only_one_enters(seed):
    buf, n = put(empty(4), [[0.0, 0.0], [0.5, 0.0]], [1.0, 2.0], seed=seed)
    assert int(n) == 1 and int(buf.size) == 1
    assert set(contents(buf)) <= {1, 2}


@pytest.mark.parametrize("seed", range(6))
def test_chain_of_candidates_greedy(seed):
    # 1 ~ 2 ~ 3 within delta, 1 and 3 far apart: either {1, 3} or {2} enters.
    buf, n = put(empty(5), [[0.0, 0.0], [0.8, 0.0], [1.6, 0.0]], [1.0, 1.0, 1.0], seed=seed)
    ids = set(contents(buf))
    assert ids in ({1, 3}, {2}), ids
    assert int(n) == len(ids)


def test_duplicates_in_batch_enter_once():
    buf, n = put(empty(5), [[1.0, 1.0]] * 4, [1.0, 2.0, 3.0, 4.0])
    assert int(n) == 1 and int(buf.size) == 1


# ---- eviction -----------------------------------------------------------------------------
def _full3():
    buf, n = put(empty(3), [[0.0, 0.0], [3.0, 0.0], [6.0, 0.0]], [1.0, 2.0, 3.0])
    assert int(n) == 3 and int(buf.size) == 3
    return buf


def test_eviction_drops_candidate_below_every_stored_score():
    buf, n = put(_full3(), [[0.0, 5.0]], [0.5], first_id=10)
    assert int(n) == 1  # accepted by the distance test, evicted at once
    c = contents(buf)
    assert set(c) == {1, 2, 3}
    assert sorted(s for _, s in c.values()) == [1.0, 2.0, 3.0]


def test_eviction_removes_lowest_score():
    buf, n = put(_full3(), [[0.0, 5.0]], [5.0], first_id=10)
    assert int(n) == 1 and int(buf.size) == 3
    c = contents(buf)
    assert set(c) == {2, 3, 10}  # id 1 had the lowest score
    np.testing.assert_array_equal(c[10][0], [0.0, 5.0])
    assert c[10][1] == 5.0 and c[2][1] == 2.0 and c[3][1] == 3.0
    np.testing.assert_array_equal(c[2][0], [3.0, 0.0])
    np.testing.assert_array_equal(c[3][0], [6.0, 0.0])


def test_eviction_keeps_top_k_of_pool():
    buf, n = put(_full3(), [[0.0, 5.0], [0.0, -5.0], [5.0, 5.0]], [2.5, 0.1, 9.0],
                 first_id=10)
    assert int(n) == 3
    c = contents(buf)
    assert set(c) == {3, 10, 12}
    assert sorted(s for _, s in c.values()) == [2.5, 3.0, 9.0]


def test_eviction_after_rescore_uses_new_scores():
    buf = RESCORE(_full3(), jnp.array([7.0, 0.2, 4.0]), mode="latest")
    # Which slot holds which id is up to the implementation: rescore by slot, read back by id.
    c = contents(buf)
    low = min(c, key=lambda i: c[i][1])
    buf2, _ = put(buf, [[0.0, 5.0]], [1.0], first_id=10)
    assert low not in contents(buf2) and 10 in contents(buf2)


def test_eviction_fills_free_slot_with_best_candidate():
    buf, _ = put(empty(3), [[0.0, 0.0], [3.0, 0.0]], [1.0, 2.0])
    buf2, n = put(buf, [[0.0, 5.0], [5.0, 5.0]], [0.5, 0.7], first_id=10)
    assert int(n) == 2
    # One free slot, two accepted candidates: the pool keeps the 3 best scores.
    c = contents(buf2)
    assert set(c) == {1, 2, 11}
    assert c[11][1] == np.float32(0.7)


def test_valid_entries_beat_empty_slots_whatever_their_score():
    # Empty slots with leftover finite scores must not outrank an accepted candidate ...
    buf = hand_buffer([1.0, 100.0, 100.0], [True, False, False])
    out, n = put(buf, [[0.0, 5.0]], [0.5], first_id=10)
    assert int(n) == 1 and set(contents(out)) == {1, 10}
    # ... and an accepted candidate scored -inf still takes a free slot.
    out, n = put(empty(3), [[0.0, 0.0]], [NEG_INF])
    assert int(n) == 1 and bool(out.valid.any()) and set(contents(out)) == {1}


def test_callable_scores_match_array_scores():
    vecs = [[0.0, 0.0], [0.4, 0.0], [3.0, 0.0], [0.0, 3.0], [5.0, 5.0], [3.0, 3.0]]
    states, v = cands(vecs, first_id=1)
    base, _ = put(empty(4), [[6.0, 0.0], [-3.0, 0.0]], [2.0, 7.0], first_id=50)
    seen = []

    def fn(st):
        seen.append(st["id"].shape)
        return 0.5 * st["id"].astype(jnp.float32)  # the score of candidate id i is i / 2

    f = jax.jit(lambda b, k, s, x: cbuf.insert(b, k, s, x, fn, 1.0, 3))
    for seed in range(3):
        key = jax.random.PRNGKey(seed)
        a = f(base, key, states, v)
        b = INSERT(base, key, states, v, 0.5 * jnp.arange(1.0, 7.0), delta=1.0, max_insert=3)
        for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert seen == [(3,)]  # traced once, on the min(max_insert, N) chosen candidates only


# ---- rescore ------------------------------------------------------------------------------
RS_SCORES = [1.0, NEG_INF, 3.0, NEG_INF]
RS_VALID = [True, False, True, False]
NEW = jnp.array([10.0, 20.0, 30.0, 40.0])


def test_rescore_latest():
    out = RESCORE(hand_buffer(RS_SCORES, RS_VALID), NEW, mode="latest")
    np.testing.assert_array_equal(np.asarray(out.scores), [10.0, NEG_INF, 30.0, NEG_INF])
    np.testing.assert_array_equal(np.asarray(out.valid), RS_VALID)


def test_rescore_running_average():
    out = RESCORE(hand_buffer(RS_SCORES, RS_VALID), NEW, mode="running_average", alpha=0.25)
    np.testing.assert_allclose(np.asarray(out.scores),
                               [0.75 * 1 + 0.25 * 10, NEG_INF, 0.75 * 3 + 0.25 * 30, NEG_INF])
    out = RESCORE(hand_buffer(RS_SCORES, RS_VALID), NEW, mode="running_average")
    np.testing.assert_allclose(np.asarray(out.scores), [5.5, NEG_INF, 16.5, NEG_INF])


def test_rescore_stale():
    out = RESCORE(hand_buffer(RS_SCORES, RS_VALID), NEW, mode="stale")
    np.testing.assert_array_equal(np.asarray(out.scores), RS_SCORES)


@pytest.mark.parametrize("mode", ["latest", "running_average", "stale"])
def test_rescore_empty_slots_stay_neg_inf(mode):
    # Even if an empty slot carries a finite leftover score, rescore reports -inf there.
    buf = hand_buffer([1.0, 5.0, 3.0, 7.0], RS_VALID)
    out = RESCORE(buf, NEW, mode=mode)
    s = np.asarray(out.scores)
    assert np.all(np.isneginf(s[[1, 3]]))
    assert np.all(np.isfinite(s[[0, 2]]))
    np.testing.assert_array_equal(np.asarray(out.vecs), np.asarray(buf.vecs))
    np.testing.assert_array_equal(np.asarray(out.states["id"]), np.asarray(buf.states["id"]))


def test_rescore_unknown_mode_raises():
    with pytest.raises(ValueError, match="rescore"):
        cbuf.rescore(hand_buffer(RS_SCORES, RS_VALID), NEW, mode="newest")


# ---- mask and max_insert ------------------------------------------------------------------
FAR6 = [[0.0, 0.0], [3.0, 0.0], [6.0, 0.0], [0.0, 3.0], [3.0, 3.0], [6.0, 3.0]]


def test_mask_limits_offered_candidates():
    mask = jnp.array([True, False, True, False, False, True])
    buf, n = put(empty(8), FAR6, np.arange(6.0), mask=mask)
    assert int(n) == 3
    assert set(contents(buf)) == {1, 3, 6}


def test_mask_all_false_inserts_nothing():
    buf, n = put(empty(8), FAR6, np.arange(6.0), mask=jnp.zeros(6, bool))
    assert int(n) == 0 and int(buf.size) == 0
    assert np.all(np.isneginf(np.asarray(buf.scores)))


def test_masked_candidate_does_not_block_a_close_one():
    # Candidate 1 is masked out; candidate 2 (close to 1) must still be able to enter.
    mask = jnp.array([False, True])
    buf, n = put(empty(4), [[0.0, 0.0], [0.3, 0.0]], [5.0, 1.0], mask=mask)
    assert int(n) == 1 and set(contents(buf)) == {2}


def test_no_mask_offers_all():
    buf, n = put(empty(8), FAR6, np.arange(6.0))
    assert int(n) == 6 and set(contents(buf)) == set(range(1, 7))


@pytest.mark.parametrize("max_insert", [1, 2, 4])
def test_max_insert_limits_number_inserted(max_insert):
    buf, n = put(empty(8), FAR6, np.arange(6.0), max_insert=max_insert)
    assert int(n) == max_insert and int(buf.size) == max_insert
    assert set(contents(buf)) <= set(range(1, 7))


def test_max_insert_larger_than_batch():
    buf, n = put(empty(8), FAR6[:3], [1.0, 2.0, 3.0], max_insert=50)
    assert int(n) == 3


def test_max_insert_picks_far_candidates_first():
    # Only candidates 4 and 6 are far from the stored state; max_insert=2 must take them,
    # not waste the budget on refused ones.
    buf, _ = put(empty(8), [[0.0, 0.0]], [1.0], first_id=100)
    vecs = [[0.1, 0.0], [0.0, 0.1], [0.2, 0.2], [5.0, 0.0], [0.3, 0.0], [0.0, 5.0]]
    for seed in range(4):
        buf2, n = put(buf, vecs, np.ones(6), max_insert=2, seed=seed)
        assert int(n) == 2 and set(contents(buf2)) == {100, 4, 6}


# ---- sampling -----------------------------------------------------------------------------
def test_sample_only_valid_and_proportional_to_score():
    # Invalid slots carry large leftover scores: they must never be drawn.
    buf = hand_buffer([1.0, 100.0, 3.0, 6.0, 100.0], [True, False, True, True, False])
    idx = np.asarray(SAMPLE(buf, jax.random.PRNGKey(1), 20000))
    assert idx.shape == (20000,)
    counts = np.bincount(idx, minlength=5)
    assert counts[1] == 0 and counts[4] == 0
    assert chi2(counts[[0, 2, 3]], [0.1, 0.3, 0.6]) < CHI2_999[2]
    np.testing.assert_allclose(counts[[0, 2, 3]] / 20000, [0.1, 0.3, 0.6], atol=0.015)


def test_sample_proportional_after_real_inserts():
    buf, _ = put(empty(6), FAR6[:4], [4.0, 1.0, 2.0, 3.0])
    idx = np.asarray(SAMPLE(buf, jax.random.PRNGKey(2), 20000))
    valid = np.asarray(buf.valid)
    assert np.all(valid[idx])
    counts = np.bincount(idx, minlength=6)[valid]
    probs = np.asarray(buf.scores)[valid] / 10.0
    assert chi2(counts, probs) < CHI2_999[3]


def test_sample_zero_scores_uniform_over_valid_by_floor():
    buf = hand_buffer([NEG_INF, 0.0, 0.0, NEG_INF, 0.0], [False, True, True, False, True])
    idx = np.asarray(SAMPLE(buf, jax.random.PRNGKey(3), 20000))
    counts = np.bincount(idx, minlength=5)
    assert counts[0] == 0 and counts[3] == 0
    assert chi2(counts[[1, 2, 4]], [1 / 3] * 3) < CHI2_999[2]


def test_sample_zero_score_slot_is_rarely_drawn_beside_positive_ones():
    buf = hand_buffer([0.0, 1.0, 0.0, 1.0], [True, True, True, True])
    counts = np.bincount(np.asarray(SAMPLE(buf, jax.random.PRNGKey(4), 20000)), minlength=4)
    assert counts[0] == 0 and counts[2] == 0
    assert chi2(counts[[1, 3]], [0.5, 0.5]) < CHI2_999[1]


def test_sample_negative_scores_count_as_zero():
    buf = hand_buffer([-5.0, -1.0, -2.0], [True, True, True])
    counts = np.bincount(np.asarray(SAMPLE(buf, jax.random.PRNGKey(5), 9000)), minlength=3)
    assert chi2(counts, [1 / 3] * 3) < CHI2_999[2]


def test_sample_single_valid_slot_at_either_end():
    for valid in ([True, False, False, False], [False, False, False, True]):
        buf = hand_buffer([2.0 if v else NEG_INF for v in valid], valid)
        idx = np.asarray(SAMPLE(buf, jax.random.PRNGKey(6), 2000))
        assert np.all(idx == valid.index(True))


# ---- jit ----------------------------------------------------------------------------------
def test_jit_matches_eager():
    key = jax.random.PRNGKey(7)
    states, v = cands([[0.0, 0.0], [0.5, 0.0], [3.0, 0.0], [3.2, 0.4], [6.0, 6.0]])
    s = jnp.array([1.0, 2.0, 3.0, 4.0, 5.0])
    base, _ = put(empty(3), [[6.0, 0.0]], [2.5], first_id=50)
    eager = cbuf.insert(base, key, states, v, s, 1.0, 3)
    jitted = INSERT(base, key, states, v, s, delta=1.0, max_insert=3)
    for a, b in zip(jax.tree.leaves(eager), jax.tree.leaves(jitted), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    new = jnp.arange(3.0)
    for mode in ("latest", "running_average", "stale"):
        np.testing.assert_array_equal(np.asarray(cbuf.rescore(eager[0], new, mode).scores),
                                      np.asarray(RESCORE(eager[0], new, mode=mode).scores))
    np.testing.assert_array_equal(np.asarray(cbuf.sample_indices(eager[0], key, 50)),
                                  np.asarray(SAMPLE(eager[0], key, 50)))


def test_whole_update_jits_as_one_function():
    @jax.jit
    def update(buf, key, new_scores, states, vecs, scores):
        buf = cbuf.rescore(buf, new_scores, "latest")
        buf, n = cbuf.insert(buf, key, states, vecs, scores, 1.0, 4)
        return buf, n, cbuf.sample_indices(buf, key, 8)

    buf, _ = put(empty(4), [[0.0, 0.0], [3.0, 0.0]], [1.0, 2.0], first_id=20)
    states, v = cands([[0.0, 3.0], [3.0, 3.0], [0.2, 0.2]])
    out, n, idx = update(buf, jax.random.PRNGKey(0), jnp.array([5.0, 6.0, 0.0, 0.0]),
                         states, v, jnp.array([1.0, 9.0, 9.0]))
    assert int(n) == 2 and int(out.size) == 4
    assert np.all(np.asarray(out.valid)[np.asarray(idx)])


# ---- properties ---------------------------------------------------------------------------
K, N, DELTA, MAX_INSERT = 5, 6, 1.0, 4  # MAX_INSERT <= K (see _accepted)
TOL = 1e-4

coord = st.one_of(
    st.sampled_from([-1.5, -1.0, -0.5, 0.0, 0.5, 1.0, 1.5]),
    st.floats(-3.0, 3.0, width=32, allow_nan=False, allow_infinity=False),
)
score = st.one_of(st.sampled_from([0.0, 1.0, 2.0]),
                  st.floats(-2.0, 10.0, width=32, allow_nan=False, allow_infinity=False))
insert_op = st.tuples(
    st.just("insert"),
    st.lists(st.tuples(coord, coord), min_size=N, max_size=N),
    st.lists(score, min_size=N, max_size=N),
    st.lists(st.booleans(), min_size=N, max_size=N),
    st.integers(0, 2**31 - 1),
)
rescore_op = st.tuples(
    st.just("rescore"),
    st.sampled_from(["latest", "running_average", "stale"]),
    st.lists(score, min_size=K, max_size=K),
)
ops = st.lists(st.one_of(insert_op, insert_op, rescore_op), min_size=1, max_size=8)


def _sq(a, b):
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return np.sum((a[:, None, :] - b[None, :, :]) ** 2, -1)


def _check_invariants(buf):
    valid = np.asarray(buf.valid)
    scores = np.asarray(buf.scores)
    assert int(buf.size) == valid.sum() <= K
    assert np.all(np.isfinite(scores[valid])), scores
    assert np.all(np.isneginf(scores[~valid])), scores
    vecs = np.asarray(buf.vecs)[valid]
    d2 = _sq(vecs, vecs)
    iu = np.triu_indices(len(vecs), 1)
    assert np.all(d2[iu] > DELTA**2 - TOL), d2
    ids = np.asarray(buf.states["id"])[valid]
    assert np.all(ids > 0)
    return contents(buf)


def _accepted(buf, key, states, vecs, mask):
    """The candidates accepted by the distance test (by id).

    Acceptance does not depend on the candidate scores, so the same call with scores above
    everything stored keeps every accepted candidate (at most MAX_INSERT <= K of them)."""
    boost = 1e6 + jnp.arange(N, dtype=jnp.float32)
    out, n = INSERT(buf, key, states, vecs, boost, delta=DELTA, max_insert=MAX_INSERT,
                    mask=mask)
    new = set(contents(out)) - set(contents(buf))
    assert int(n) == len(new)
    return new, int(n)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(ops)
def test_buffer_invariants_over_random_operations(seq):
    buf = empty(K)
    table = {}  # id -> vec
    for step, op in enumerate(seq):
        before = _check_invariants(buf)
        if op[0] == "rescore":
            _, mode, new = op
            new = np.asarray(new, np.float32)
            out = RESCORE(buf, jnp.asarray(new), mode=mode, alpha=0.3)
            valid = np.asarray(buf.valid)
            old = np.asarray(buf.scores)
            want = {"latest": new, "stale": old,
                    "running_average": 0.7 * old + 0.3 * new}[mode]
            got = np.asarray(out.scores)
            np.testing.assert_allclose(got[valid], want[valid], rtol=1e-6, atol=1e-6)
            if mode == "latest":
                np.testing.assert_array_equal(got[valid], new[valid])
            assert np.all(np.isneginf(got[~valid]))
            np.testing.assert_array_equal(np.asarray(out.valid), valid)
            np.testing.assert_array_equal(np.asarray(out.vecs), np.asarray(buf.vecs))
            buf = out
            continue

        _, vecs, scores, mask, seed = op
        first = 1 + step * N
        states, v = cands(vecs, first)
        s = jnp.asarray(scores, jnp.float32)
        m = jnp.asarray(mask)
        key = jax.random.PRNGKey(seed)
        acc, n_acc = _accepted(buf, key, states, v, m)
        out, n = INSERT(buf, key, states, v, s, delta=DELTA, max_insert=MAX_INSERT, mask=m)
        after = _check_invariants(out)
        assert int(n) == n_acc
        for i in range(N):
            table[first + i] = np.asarray(v[i])

        cand_v = np.asarray(v, np.float64)
        old_v = np.array([before[i][0] for i in before]).reshape(-1, 2)
        d_old = _sq(cand_v, old_v).min(axis=1) if len(old_v) else np.full(N, np.inf)
        acc_idx = sorted(i - first for i in acc)
        # Accepted candidates: offered, far from every state stored before, far from each other.
        assert all(mask[i] for i in acc_idx)
        assert np.all(d_old[acc_idx] > DELTA**2 - TOL)
        d_cc = _sq(cand_v[acc_idx], cand_v[acc_idx])
        assert np.all(d_cc[np.triu_indices(len(acc_idx), 1)] > DELTA**2 - TOL)
        # Maximality: when every far candidate fits in max_insert, a far one is refused only
        # because it clashes with an accepted one.
        offered = np.asarray(mask)
        if np.sum(offered & (d_old > DELTA**2 - TOL)) <= MAX_INSERT:
            for i in np.flatnonzero(offered & (d_old > DELTA**2 + TOL)):
                if i not in acc_idx:
                    assert acc_idx and np.any(_sq(cand_v[[i]], cand_v[acc_idx]) <= DELTA**2
                                              + TOL), (i, acc_idx)
        # Eviction: the kept scores are the top-K of (old stored U accepted).
        pool = {i: sc for i, (_, sc) in before.items()}
        pool.update({first + i: float(np.float32(scores[i])) for i in acc_idx})
        assert set(after) <= set(pool)
        want = sorted(pool.values(), reverse=True)[:K]
        got = sorted((sc for _, sc in after.values()), reverse=True)
        np.testing.assert_array_equal(got, want)
        evicted = [pool[i] for i in set(pool) - set(after)]
        if evicted:
            assert max(evicted) <= min(got)
        assert len(after) == min(K, len(before) + n_acc)
        # The states follow their vectors and scores.
        for i, (vec, sc) in after.items():
            np.testing.assert_array_equal(vec, table[i])
            assert sc == pool[i]
        buf = out
    _check_invariants(buf)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.one_of(st.just(NEG_INF), st.floats(0.0, 5.0, width=32)), min_size=K,
                max_size=K),
       st.integers(0, 2**31 - 1))
def test_sample_indices_always_valid(scores, seed):
    valid = [not np.isneginf(s) for s in scores]
    if not any(valid):
        valid[seed % K] = True
        scores[seed % K] = 0.0
    buf = hand_buffer(scores, valid)
    idx = np.asarray(SAMPLE(buf, jax.random.PRNGKey(seed), 64))
    assert np.all((idx >= 0) & (idx < K))
    assert np.all(np.asarray(valid)[idx])
