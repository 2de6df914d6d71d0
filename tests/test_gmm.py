"""The Gaussian-mixture curriculum sampler: recovery of known mixtures, masks and weights,
degenerate inputs, warm starts, sampling by component score, and log densities checked
against a hand computation.

Every mixture function is jitted once at module level (``k``, ``iters``, ``n`` static) and
most fits share one shape (N = 3000, D = 2, k = 3) so the file compiles few programs.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zacl.curriculum import gmm as cg

FIT = jax.jit(cg.fit, static_argnames=("k", "iters"))
INIT = jax.jit(cg.init_gmm, static_argnames=("k",))
SAMPLE = jax.jit(cg.sample, static_argnames=("n",))
LOG_PROB = jax.jit(cg.log_prob)
RESP = jax.jit(cg.responsibilities)
SCORES = jax.jit(cg.with_scores)
MEAN_LP = jax.jit(cg.mean_log_prob)

# Three well-separated 2-D clusters: weights 0.5 / 0.3 / 0.2, distinct diagonal variances.
MEANS_2D = np.array([[0.0, 0.0], [6.0, 0.0], [0.0, 6.0]], np.float32)
VARS_2D = np.array([[0.49, 0.16], [0.09, 0.30], [0.25, 0.25]], np.float32)
COUNTS = (1500, 900, 600)
KEY = jax.random.PRNGKey(0)


# ---- helpers ------------------------------------------------------------------------------
def mixture_data(means, variances, counts=COUNTS, seed=0):
    """Points drawn cluster by cluster, and the cluster label of every row."""
    rng = np.random.default_rng(seed)
    x = np.concatenate([rng.normal(m, np.sqrt(v), (c, len(m)))
                        for m, v, c in zip(means, variances, counts, strict=True)])
    labels = np.repeat(np.arange(len(counts)), counts)
    return x.astype(np.float32), labels


def match(gmm, true_means):
    """Index of the fitted component nearest to each true mean (checked one-to-one)."""
    d = np.linalg.norm(np.asarray(gmm.means)[None] - true_means[:, None], axis=-1)
    idx = d.argmin(axis=1)
    assert len(set(idx.tolist())) == len(idx), f"two true means share a component: {idx}"
    return idx


def assert_finite(gmm):
    for name in ("log_weights", "means", "variances", "comp_scores"):
        leaf = np.asarray(getattr(gmm, name))
        assert np.all(np.isfinite(leaf)), f"{name} not finite: {leaf}"
    assert np.all(np.asarray(gmm.variances) > 0)
    np.testing.assert_allclose(np.exp(np.asarray(gmm.log_weights)).sum(), 1.0, rtol=1e-5)


def assert_recovers(gmm, means, variances, counts):
    idx = match(gmm, means)
    np.testing.assert_allclose(np.asarray(gmm.means)[idx], means, atol=0.1)
    np.testing.assert_allclose(np.exp(np.asarray(gmm.log_weights))[idx],
                               np.asarray(counts) / sum(counts), atol=0.05)
    np.testing.assert_allclose(np.asarray(gmm.variances)[idx], variances, rtol=0.2)


def hand_gmm(weights, means, variances, scores=None):
    k = len(weights)
    return cg.GMM(
        log_weights=jnp.log(jnp.asarray(weights, jnp.float32)),
        means=jnp.asarray(means, jnp.float32).reshape(k, -1),
        variances=jnp.asarray(variances, jnp.float32).reshape(k, -1),
        comp_scores=jnp.zeros((k,)) if scores is None else jnp.asarray(scores, jnp.float32),
    )


X2, LABELS2 = mixture_data(MEANS_2D, VARS_2D)
ALL = np.ones((len(X2),), bool)
ONES = np.ones((len(X2),), np.float32)


# ---- fitting known mixtures ---------------------------------------------------------------
def test_fit_recovers_three_2d_components():
    gmm = FIT(KEY, X2, k=3, iters=50)
    assert_finite(gmm)
    assert_recovers(gmm, MEANS_2D, VARS_2D, COUNTS)


def test_fit_recovers_three_8d_components():
    rng = np.random.default_rng(1)
    means = (rng.normal(size=(3, 8)) * 4.0).astype(np.float32)
    variances = rng.uniform(0.1, 0.6, (3, 8)).astype(np.float32)
    x, _ = mixture_data(means, variances, seed=2)
    gmm = FIT(KEY, x, k=3, iters=50, weights=np.ones((len(x),), np.float32), valid=ALL)
    assert_finite(gmm)
    assert_recovers(gmm, means, variances, COUNTS)


def test_init_seeds_valid_rows_in_distinct_clusters():
    valid = LABELS2 != 2  # cluster C masked out
    for seed in range(4):
        gmm = INIT(jax.random.PRNGKey(seed), X2, k=3, valid=valid)
        means = np.asarray(gmm.means)
        # Every mean is (up to the standardisation round trip) a valid row of x.
        d = np.linalg.norm(X2[None] - means[:, None], axis=-1)
        assert np.all(d.min(axis=1) < 1e-4)
        assert np.all(valid[d.argmin(axis=1)])
        # k-means++: the two valid clusters both get a seed.
        assert set(LABELS2[d.argmin(axis=1)].tolist()) == {0, 1}
        np.testing.assert_allclose(np.exp(np.asarray(gmm.log_weights)), 1 / 3, rtol=1e-6)
        np.testing.assert_allclose(np.asarray(gmm.variances),
                                   np.broadcast_to(X2[valid].var(axis=0), (3, 2)), rtol=1e-3)


# ---- masks and weights --------------------------------------------------------------------
def test_invalid_rows_attract_no_component():
    far = X2.copy()
    far[LABELS2 == 2] = 100.0 + far[LABELS2 == 2]
    valid = LABELS2 != 2
    gmm = FIT(KEY, far, k=3, iters=50, weights=ONES, valid=valid)
    assert_finite(gmm)
    assert np.all(np.asarray(gmm.means) < 20.0)  # every component on the valid data
    idx = match(gmm, MEANS_2D[:2])
    np.testing.assert_allclose(np.asarray(gmm.means)[idx], MEANS_2D[:2], atol=0.1)
    # The same rows, counted, do take a component: the test measures the mask.
    unmasked = FIT(KEY, far, k=3, iters=50, weights=ONES, valid=ALL)
    assert np.any(np.asarray(unmasked.means) > 90.0)
    # Invalid rows may hold anything: NaN rows give the same fit as far-away rows.
    nan = far.copy()
    nan[~valid] = np.nan
    same = FIT(KEY, nan, k=3, iters=50, weights=ONES, valid=valid)
    np.testing.assert_allclose(np.asarray(same.means), np.asarray(gmm.means), atol=1e-5)


def test_weighted_em_ignores_zero_weight_cluster_and_follows_weights():
    w = np.select([LABELS2 == 0, LABELS2 == 1], [1.0, 2.0], 0.0).astype(np.float32)
    gmm = FIT(KEY, X2, k=2, iters=50, weights=w, valid=ALL)
    assert_finite(gmm)
    idx = match(gmm, MEANS_2D[:2])
    np.testing.assert_allclose(np.asarray(gmm.means)[idx], MEANS_2D[:2], atol=0.1)
    np.testing.assert_allclose(np.asarray(gmm.variances)[idx], VARS_2D[:2], rtol=0.2)
    mass = np.array([1500 * 1.0, 900 * 2.0])
    np.testing.assert_allclose(np.exp(np.asarray(gmm.log_weights))[idx], mass / mass.sum(),
                               atol=0.02)
    # Weights are scale-free, and no weights is the same as unit weights.
    scaled = FIT(KEY, X2, k=2, iters=50, weights=5.0 * w, valid=ALL)
    np.testing.assert_allclose(np.asarray(scaled.means), np.asarray(gmm.means), atol=1e-4)
    ones = FIT(KEY, X2, k=3, iters=50, weights=ONES, valid=ALL)
    none = FIT(KEY, X2, k=3, iters=50)
    np.testing.assert_allclose(np.asarray(ones.means), np.asarray(none.means), atol=1e-4)


# ---- degenerate inputs --------------------------------------------------------------------
DEGENERATE_N, DEGENERATE_K = 60, 6


def degenerate_fit(x, valid=None):
    valid = np.ones((len(x),), bool) if valid is None else valid
    gmm = FIT(KEY, np.asarray(x, np.float32), k=DEGENERATE_K, iters=30,
              weights=np.ones((len(x),), np.float32), valid=valid)
    assert_finite(gmm)
    assert np.all(np.isfinite(np.asarray(LOG_PROB(gmm, x))))
    assert np.all(np.isfinite(np.asarray(SAMPLE(KEY, gmm, n=16))))
    return gmm


def test_all_points_identical():
    x = np.tile(np.array([[1.5, -2.0, 300.0]], np.float32), (DEGENERATE_N, 1))
    gmm = degenerate_fit(x)
    np.testing.assert_allclose(np.asarray(gmm.means), np.broadcast_to(x[0], (6, 3)),
                               rtol=1e-4)


def test_more_components_than_distinct_points():
    pts = np.array([[0.0, 0.0, 0.0], [5.0, 1.0, -1.0], [-3.0, 4.0, 2.0]], np.float32)
    x = np.repeat(pts, DEGENERATE_N // 3, axis=0)
    gmm = degenerate_fit(x)
    d = np.linalg.norm(np.asarray(gmm.means)[:, None] - pts[None], axis=-1)
    assert np.all(d.min(axis=1) < 1e-3)  # every component sits on one of the points
    assert set(d.argmin(axis=1).tolist()) == {0, 1, 2}  # and every point has one


def test_constant_dimension_empty_and_single_row_masks():
    x = np.random.default_rng(3).normal(size=(DEGENERATE_N, 3)).astype(np.float32)
    x[:, 1] = 7.0  # a constant coordinate
    gmm = degenerate_fit(x)
    np.testing.assert_allclose(np.asarray(gmm.means)[:, 1], 7.0, rtol=1e-5)
    degenerate_fit(x, valid=np.zeros((DEGENERATE_N,), bool))  # meaningless, but finite
    one = np.zeros((DEGENERATE_N,), bool)
    one[5] = True
    gmm = degenerate_fit(x, valid=one)
    np.testing.assert_allclose(np.asarray(gmm.means), np.broadcast_to(x[5], (6, 3)),
                               atol=1e-4)


def test_dead_component_is_reseeded_at_the_worst_explained_point():
    init = hand_gmm([0.25, 0.25, 0.5], [[0.0, 0.0], [6.0, 0.0], [1e3, 1e3]],
                    [[0.5, 0.2], [0.1, 0.3], [0.2, 0.2]])
    one = FIT(KEY, X2, k=3, iters=1, weights=ONES, valid=ALL, init=init)
    assert_finite(one)
    worst = int(np.argmin(np.asarray(LOG_PROB(init, X2))))
    np.testing.assert_allclose(np.asarray(one.means)[2], X2[worst], atol=1e-4)
    np.testing.assert_allclose(np.asarray(one.variances)[2], X2.var(axis=0), rtol=1e-3)
    # It then finds the cluster nobody explained.
    gmm = FIT(KEY, X2, k=3, iters=50, weights=ONES, valid=ALL, init=init)
    assert_recovers(gmm, MEANS_2D, VARS_2D, COUNTS)


# ---- jit and warm starts ------------------------------------------------------------------
def test_fit_is_pure_and_jittable():
    jitted = FIT(KEY, X2, k=3, iters=50)
    eager = cg.fit(KEY, jnp.asarray(X2), 3, iters=50)
    np.testing.assert_allclose(np.asarray(eager.means), np.asarray(jitted.means), atol=1e-4)
    again = FIT(KEY, X2, k=3, iters=50)
    np.testing.assert_array_equal(np.asarray(again.means), np.asarray(jitted.means))
    with pytest.raises(ValueError, match="init has means of shape"):
        cg.fit(KEY, X2, 2, iters=1, init=jitted)


def test_warm_start_from_previous_fit_converges_faster():
    converged = FIT(KEY, X2, k=3, iters=50, weights=ONES, valid=ALL)
    best = float(MEAN_LP(converged, X2, ONES, ALL))
    # The buffer moves a little between two training iterations.
    moved = X2 + np.float32(0.3)
    target = float(MEAN_LP(FIT(KEY, moved, k=3, iters=50, weights=ONES, valid=ALL),
                           moved, ONES, ALL))
    warm = FIT(KEY, moved, k=3, iters=1, weights=ONES, valid=ALL, init=converged)
    cold = FIT(KEY, moved, k=3, iters=1, weights=ONES, valid=ALL)
    warm_lp = float(MEAN_LP(warm, moved, ONES, ALL))
    assert warm_lp >= float(MEAN_LP(cold, moved, ONES, ALL)) + 0.05
    assert warm_lp == pytest.approx(target, abs=1e-2)
    assert target == pytest.approx(best, abs=1e-2)


# ---- scores and sampling ------------------------------------------------------------------
def test_samples_follow_component_scores():
    gmm = FIT(KEY, X2, k=3, iters=50)
    a = match(gmm, MEANS_2D)[0]
    scored = SCORES(gmm, X2, (LABELS2 == 0).astype(np.float32), ALL)
    cs = np.asarray(scored.comp_scores)
    assert cs[a] == pytest.approx(1.0, abs=1e-3) and np.all(np.delete(cs, a) < 1e-3)
    expect = 0.8 + 0.2 / 3
    np.testing.assert_allclose(np.asarray(cg.component_probs(scored, 0.2))[a], expect,
                               atol=1e-3)
    s = np.asarray(SAMPLE(jax.random.PRNGKey(1), scored, n=4000, uniform=0.2))
    near_a = np.linalg.norm(s - MEANS_2D[0], axis=1) < 2.5
    assert near_a.mean() > 0.7
    assert near_a.mean() == pytest.approx(expect, abs=0.03)
    # With every score 0 the mixture weights stand in: A then gets 0.8 * 0.5 + 0.2 / 3.
    s = np.asarray(SAMPLE(jax.random.PRNGKey(1), gmm, n=4000, uniform=0.2))
    near_a = np.linalg.norm(s - MEANS_2D[0], axis=1) < 2.5
    assert near_a.mean() == pytest.approx(0.8 * 0.5 + 0.2 / 3, abs=0.03)


def test_single_component_sample_moments():
    mean, var = np.array([1.0, -2.0, 3.0]), np.array([0.5, 2.0, 0.1])
    gmm = hand_gmm([1.0], [mean], [var])
    n = 20000
    s = np.asarray(SAMPLE(jax.random.PRNGKey(2), gmm, n=n))
    assert s.shape == (n, 3) and s.dtype == np.float32
    assert np.all(np.abs(s.mean(axis=0) - mean) < 4 * np.sqrt(var / n))
    np.testing.assert_allclose(s.var(axis=0), var, rtol=0.05)


def test_with_scores_is_the_responsibility_weighted_mean():
    gmm = hand_gmm([0.3, 0.7], [[-1.0], [2.0]], [[0.5], [2.0]])
    x = np.array([[-1.5], [-0.5], [0.5], [1.0], [3.0], [9.0]], np.float32)
    scores = np.array([1.0, 2.0, 0.5, 4.0, -3.0, -np.inf], np.float32)
    valid = np.array([True, True, True, True, True, False])
    r = np.asarray(RESP(gmm, x))[:5]
    s = np.maximum(scores[:5], 0.0)
    expect = (s @ r) / r.sum(axis=0)
    got = np.asarray(SCORES(gmm, x, scores, valid).comp_scores)
    np.testing.assert_allclose(got, expect, rtol=1e-5)


# ---- densities against a hand computation -------------------------------------------------
def test_log_prob_and_responsibilities_match_hand_computation():
    w, m, v = (0.3, 0.7), (-1.0, 2.0), (0.5, 2.0)
    gmm = hand_gmm(w, [[mi] for mi in m], [[vi] for vi in v])
    xs = [-3.0, -1.0, 0.0, 0.7, 2.0, 5.0]

    def comp(x, i):
        return w[i] / math.sqrt(2 * math.pi * v[i]) * math.exp(-((x - m[i]) ** 2) / (2 * v[i]))

    ref = [math.log(comp(x, 0) + comp(x, 1)) for x in xs]
    ref_r = [[comp(x, i) / (comp(x, 0) + comp(x, 1)) for i in (0, 1)] for x in xs]
    x = np.array(xs, np.float32)[:, None]
    np.testing.assert_allclose(np.asarray(LOG_PROB(gmm, x)), ref, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(RESP(gmm, x)), ref_r, rtol=1e-5, atol=1e-6)
    # Far away the densities underflow in linear space; in log space they stay finite.
    far = np.array([[-1e3], [1e3]], np.float32)
    lp, r = np.asarray(LOG_PROB(gmm, far)), np.asarray(RESP(gmm, far))
    assert np.all(np.isfinite(lp)) and np.all(lp < -1e5)
    np.testing.assert_allclose(r.sum(axis=1), 1.0, rtol=1e-6)
    np.testing.assert_allclose(r[1], [0.0, 1.0], atol=1e-6)  # the broad component wins
