"""Progress scores, GAE and the value normaliser on hand-built cases with analytic answers."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zacl.curriculum import scores as cscores
from zacl.learner.gae import gae, td_errors
from zacl.learner.value_norm import ValueNorm

GAE = jax.jit(gae, static_argnames=("gamma", "lam"))


def _f(x):
    return jnp.asarray(x, jnp.float32)


def _b(x):
    return jnp.asarray(x, bool)


# ---- scores -------------------------------------------------------------------------------
def test_ensemble_variance_is_population_variance():
    values = _f([[1.0, 2.0], [2.0, 4.0], [3.0, 9.0]])  # (m=3, 2)
    np.testing.assert_allclose(np.asarray(cscores.ensemble_variance(values)),
                               [2.0 / 3.0, 26.0 / 3.0], rtol=1e-6)


def test_ensemble_variance_of_identical_members_is_zero_and_shape():
    values = jnp.broadcast_to(_f([[0.3, -1.7, 5.0]]), (4, 3))
    np.testing.assert_allclose(np.asarray(cscores.ensemble_variance(values)), 0.0, atol=1e-12)
    assert cscores.ensemble_variance(jnp.zeros((3, 5, 7))).shape == (5, 7)


def test_ensemble_variance_two_members():
    # Var of {a, b} = ((a - b) / 2)^2.
    values = _f([[0.0, 1.0, -2.0], [4.0, 1.0, 2.0]])
    np.testing.assert_allclose(np.asarray(cscores.ensemble_variance(values)), [4.0, 0.0, 4.0])


@pytest.mark.parametrize("team, want", [("both", [2.0, 4.0]), ("team0", [1.0, 2.0]),
                                        ("team1", [3.0, 6.0])])
def test_combine_teams(team, want):
    per_team = _f([[1.0, 2.0], [3.0, 6.0]])
    np.testing.assert_allclose(np.asarray(cscores.combine_teams(per_team, team)), want)


def test_relative_variance_hand_values():
    # members 48, 50, 52: variance 8/3 around 50; members 1, 3, 2: variance 2/3 around 2
    v = jnp.array([[48.0, 1.0], [50.0, 3.0], [52.0, 2.0]])
    got = np.asarray(cscores.relative_variance(v, 10.0))
    want = [(8.0 / 3.0) / (50.0**2 + 100.0), (2.0 / 3.0) / (2.0**2 + 100.0)]
    np.testing.assert_allclose(got, want, rtol=1e-6)
    # the plain variance ranks the large-value state first, the relative one the other
    plain = np.asarray(cscores.ensemble_variance(v))
    assert plain[0] > plain[1] and got[1] > got[0]


def test_relative_variance_is_scale_free():
    v = jax.random.normal(jax.random.PRNGKey(0), (3, 7)) * 4.0 + 1.0
    a = cscores.relative_variance(v, 2.0)
    b = cscores.relative_variance(v * 5.0, 10.0)  # returns and their spread both x5
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5)


def test_score_norm_config_is_checked():
    from zacl.config import ConfigError, TrainConfig, apply_overrides, validate

    base = TrainConfig.for_env("predator-prey", "zacl")
    assert base.score_norm == "none"  # the paper's score by default
    validate(apply_overrides(base, ["score_norm=relative"]))
    with pytest.raises(ConfigError, match="score_norm"):
        validate(apply_overrides(base, ["score_norm=cv"]))
    validate(apply_overrides(base, ["score=td"]))
    with pytest.raises(ConfigError, match="variance only"):  # TD scores ignore it: refused
        validate(apply_overrides(base, ["score=td", "score_norm=relative"]))


def test_combine_teams_default_is_both():
    per_team = _f([[1.0], [5.0]])
    np.testing.assert_allclose(np.asarray(cscores.combine_teams(per_team)), [3.0])


@pytest.mark.parametrize("bad", ["team2", "", "Both"])
def test_combine_teams_bad_name_raises(bad):
    with pytest.raises(ValueError, match="score_team"):
        cscores.combine_teams(_f([[1.0], [2.0]]), bad)


def test_abs_scores():
    x = _f([-2.0, 0.0, 3.5])
    np.testing.assert_array_equal(np.asarray(cscores.abs_td(x)), [2.0, 0.0, 3.5])
    np.testing.assert_array_equal(np.asarray(cscores.abs_gae(x)), [2.0, 0.0, 3.5])


# ---- GAE ----------------------------------------------------------------------------------
# Three steps, gamma = lambda = 0.5 (so gamma * lambda = 0.25): exact binary fractions.
G, L = 0.5, 0.5
R = _f([1.0, 1.0, 1.0])
V = _f([0.5, 0.25, 1.0])
NV = _f([0.5, 4.0, 2.0])  # V(s'_t); NV[1] differs from V[2] as after an automatic reset
NONE = _b([False, False, False])
MID = _b([False, True, False])


def test_gae_no_done():
    # deltas: 1 + .5*.5 - .5 = .75, 1 + .5*4 - .25 = 2.75, 1 + .5*2 - 1 = 1
    adv, ret = GAE(R, V, NV, NONE, NONE, gamma=G, lam=L)
    a2 = 1.0
    a1 = 2.75 + 0.25 * a2
    a0 = 0.75 + 0.25 * a1
    np.testing.assert_allclose(np.asarray(adv), [a0, a1, a2], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(ret), np.asarray(adv) + np.asarray(V), rtol=1e-6)


def test_gae_termination_in_the_middle():
    # Step 1 terminates: no bootstrap (delta_1 = 1 - .25) and no carry from step 2.
    adv, ret = GAE(R, V, NV, MID, NONE, gamma=G, lam=L)
    a2 = 1.0
    a1 = 0.75
    a0 = 0.75 + 0.25 * a1
    np.testing.assert_allclose(np.asarray(adv), [a0, a1, a2], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(ret), [a0 + 0.5, a1 + 0.25, a2 + 1.0], rtol=1e-6)


def test_gae_truncation_in_the_middle():
    # Step 1 is truncated: bootstrap on NV[1] (delta_1 = 2.75), but no carry from step 2.
    adv, _ = GAE(R, V, NV, NONE, MID, gamma=G, lam=L)
    a2 = 1.0
    a1 = 2.75
    a0 = 0.75 + 0.25 * a1
    np.testing.assert_allclose(np.asarray(adv), [a0, a1, a2], rtol=1e-6)


def test_termination_and_truncation_differ_exactly_by_the_bootstrap():
    term, _ = GAE(R, V, NV, MID, NONE, gamma=G, lam=L)
    trunc, _ = GAE(R, V, NV, NONE, MID, gamma=G, lam=L)
    nv1 = float(NV[1])
    np.testing.assert_allclose(np.asarray(trunc - term), [G * L * G * nv1, G * nv1, 0.0],
                               rtol=1e-6, atol=1e-7)
    # Both cut the carry: the step after the boundary is unaffected, and equals no-done's.
    none, _ = GAE(R, V, NV, NONE, NONE, gamma=G, lam=L)
    assert float(term[2]) == float(trunc[2]) == float(none[2])
    assert float(trunc[1]) != float(none[1])  # no carry across the truncation


def test_terminated_and_truncated_together_is_a_termination():
    both, _ = GAE(R, V, NV, MID, MID, gamma=G, lam=L)
    term, _ = GAE(R, V, NV, MID, NONE, gamma=G, lam=L)
    np.testing.assert_allclose(np.asarray(both), np.asarray(term))


def test_gae_last_step_bootstraps_on_next_values():
    adv, _ = GAE(R[:1], V[:1], _f([3.0]), NONE[:1], NONE[:1], gamma=0.9, lam=0.7)
    np.testing.assert_allclose(np.asarray(adv), [1.0 + 0.9 * 3.0 - 0.5], rtol=1e-6)
    adv, _ = GAE(R[:1], V[:1], _f([3.0]), _b([True]), NONE[:1], gamma=0.9, lam=0.7)
    np.testing.assert_allclose(np.asarray(adv), [0.5], rtol=1e-6)


def test_gae_lambda_zero_is_td_error():
    adv, _ = GAE(R, V, NV, MID, NONE, gamma=0.9, lam=0.0)
    np.testing.assert_allclose(np.asarray(adv),
                               np.asarray(td_errors(R, V, NV, MID, 0.9)), rtol=1e-6)


def test_gae_lambda_one_gamma_one_is_monte_carlo():
    # Two episodes in one rollout: steps 0-1 end in a termination, steps 2-3 in a
    # truncation with bootstrap value 10. Consistent values: NV[t] = V[t + 1] inside episodes.
    r = _f([1.0, 2.0, 3.0, 4.0])
    v = _f([0.3, -0.2, 0.7, 1.1])
    nv = _f([-0.2, 99.0, 1.1, 10.0])  # 99 must be ignored (terminated)
    term = _b([False, True, False, False])
    trunc = _b([False, False, False, True])
    adv, ret = GAE(r, v, nv, term, trunc, gamma=1.0, lam=1.0)
    mc = np.array([1 + 2, 2, 3 + 4 + 10, 4 + 10], np.float32)
    np.testing.assert_allclose(np.asarray(ret), mc, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(adv), mc - np.asarray(v), rtol=1e-6)


def test_gae_discounted_monte_carlo():
    # lambda = 1, gamma = .9, single episode ending in a termination.
    r = _f([1.0, 0.0, 2.0])
    v = _f([5.0, 6.0, 7.0])
    nv = _f([6.0, 7.0, 123.0])
    term = _b([False, False, True])
    _, ret = GAE(r, v, nv, term, NONE, gamma=0.9, lam=1.0)
    np.testing.assert_allclose(np.asarray(ret), [1 + 0.81 * 2, 0.9 * 2, 2.0], rtol=1e-6)


def test_gae_batched_columns_are_independent():
    # (T, B): column 0 terminates mid-way, column 1 truncates mid-way, column 2 no done.
    r = jnp.stack([R, R, R], 1)
    v = jnp.stack([V, V, V], 1)
    nv = jnp.stack([NV, NV, NV], 1)
    term = jnp.stack([MID, NONE, NONE], 1)
    trunc = jnp.stack([NONE, MID, NONE], 1)
    adv, ret = GAE(r, v, nv, term, trunc, gamma=G, lam=L)
    assert adv.shape == (3, 3)
    for b, (te, tr) in enumerate([(MID, NONE), (NONE, MID), (NONE, NONE)]):
        want, _ = GAE(R, V, NV, te, tr, gamma=G, lam=L)
        np.testing.assert_allclose(np.asarray(adv[:, b]), np.asarray(want), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(ret), np.asarray(adv + v), rtol=1e-6)


def test_td_errors():
    td = td_errors(R, V, NV, MID, 0.5)
    np.testing.assert_allclose(np.asarray(td), [1 + 0.25 - 0.5, 1 - 0.25, 1 + 1 - 1.0])


# ---- ValueNorm ----------------------------------------------------------------------------
def test_value_norm_fresh_is_identity_like():
    vn = ValueNorm.create()
    mean, std = vn.stats()
    assert float(mean) == 0.0
    np.testing.assert_allclose(float(std), 0.1, rtol=1e-6)  # variance floored at 1e-2


def test_value_norm_debiased_moments():
    beta = 0.9
    x1 = _f([1.0, 3.0])  # mean 2, mean_sq 5
    x2 = _f([4.0, 6.0, 8.0])  # mean 6, mean_sq 116/3
    vn = ValueNorm.create().update(x1, beta=beta).update(x2, beta=beta)
    w1, w2 = (1 - beta) * beta, 1 - beta
    debias = w1 + w2  # = 1 - beta^2
    np.testing.assert_allclose(float(vn.debias), 1 - beta**2, rtol=1e-6)
    np.testing.assert_allclose(float(vn.mean), w1 * 2 + w2 * 6, rtol=1e-6)
    np.testing.assert_allclose(float(vn.mean_sq), w1 * 5 + w2 * 116 / 3, rtol=1e-6)
    mean = (w1 * 2 + w2 * 6) / debias
    var = (w1 * 5 + w2 * 116 / 3) / debias - mean**2
    m, s = vn.stats()
    np.testing.assert_allclose(float(m), mean, rtol=1e-5)
    np.testing.assert_allclose(float(s), np.sqrt(var), rtol=1e-5)


def test_value_norm_single_update_default_beta_is_batch_moments():
    x = _f([2.0, 4.0, 9.0])
    m, s = ValueNorm.create().update(x).stats()
    np.testing.assert_allclose(float(m), 5.0, rtol=1e-4)
    np.testing.assert_allclose(float(s), float(np.std(np.asarray(x))), rtol=1e-3)


def test_value_norm_variance_floor():
    m, s = ValueNorm.create().update(_f([3.0, 3.0]), beta=0.5).stats()
    np.testing.assert_allclose(float(m), 3.0, rtol=1e-6)
    np.testing.assert_allclose(float(s), 0.1, rtol=1e-3)


def test_value_norm_round_trip_and_normalised_moments():
    x = _f(np.linspace(-7.0, 13.0, 11))
    vn = ValueNorm.create()
    for shift in (0.0, 1.0, 2.0):
        vn = vn.update(x + shift, beta=0.8)
    y = _f([-3.0, 0.0, 2.5, 40.0])
    np.testing.assert_allclose(np.asarray(vn.denormalize(vn.normalize(y))), np.asarray(y),
                               rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(vn.normalize(vn.denormalize(y))), np.asarray(y),
                               rtol=1e-5, atol=1e-5)
    m, s = vn.stats()
    np.testing.assert_allclose(np.asarray(vn.normalize(y)), (np.asarray(y) - float(m))
                               / float(s), rtol=1e-5)
    assert float(s) > 1.0  # the data's spread, not the floor


def test_value_norm_jits():
    f = jax.jit(lambda vn, x: vn.update(x).normalize(x))
    out = f(ValueNorm.create(), _f([1.0, 2.0, 3.0]))
    np.testing.assert_allclose(np.asarray(out), [-np.sqrt(1.5), 0.0, np.sqrt(1.5)], rtol=1e-3)


def test_rank_correlation_is_spearman_over_the_mask():
    from zacl.curriculum.scores import rank_correlation

    rng = np.random.default_rng(0)
    x = rng.normal(size=60)
    y = x + rng.normal(size=60)
    mask = np.ones(60, bool)
    mask[45:] = False
    y[45:] = -1e6  # masked-out entries must not count

    def ranks(v):
        return np.argsort(np.argsort(v)).astype(float)

    rx, ry = ranks(x[:45]), ranks(y[:45])
    want = np.corrcoef(rx, ry)[0, 1]
    got = float(rank_correlation(jnp.asarray(x), jnp.asarray(y), jnp.asarray(mask)))
    assert abs(got - want) < 1e-5 and got > 0.3
    # monotone transforms do not change it; a reversed order gives -1
    assert abs(float(rank_correlation(jnp.asarray(x), jnp.exp(jnp.asarray(x)),
                                      jnp.asarray(mask))) - 1.0) < 1e-6
    assert abs(float(rank_correlation(jnp.asarray(x), -jnp.asarray(x),
                                      jnp.asarray(mask))) + 1.0) < 1e-6
    # too few entries or a constant side: 0
    few = np.zeros(60, bool)
    few[:2] = True
    assert float(rank_correlation(jnp.asarray(x), jnp.asarray(y), jnp.asarray(few))) == 0.0
