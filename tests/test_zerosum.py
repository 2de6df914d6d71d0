"""The zero-sum machinery: opponent pools, PFSP's win rates, the env blocks of FSP/PSRO and
exploitability runs, R-NaD's reward transform and PSRO's generations (hand-built cases).

Known-answer learning tests (matrix games, grid pursuit) are in test_zerosum_learning.py.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zacl.config import ConfigError, TrainConfig
from zacl.envs import make
from zacl.learner.mappo import Trainer
from zacl.zerosum import pool as zpool
from zacl.zerosum import psro, rnad


def _params(v):
    v = jnp.asarray(v, jnp.float32)
    return {"w": jnp.full((2, 3), v), "b": jnp.full((3,), v)}


# ---- pools ---------------------------------------------------------------------------------
def test_ring_pool_keeps_the_latest_snapshots():
    pool = zpool.init_pool(_params(0), 3)
    assert int(pool.size) == 1 and int(pool.next) == 1
    for v in (1, 2, 3, 4):
        pool = zpool.add(pool, _params(v))
    # slots: 0 <- 3, 1 <- 4, 2 <- 2 (ring: the oldest is overwritten first)
    np.testing.assert_array_equal(np.asarray(pool.params["b"][:, 0]), [3, 4, 2])
    assert int(pool.size) == 3 and int(pool.next) == 2
    same = zpool.add(pool, _params(9), do=False)
    np.testing.assert_array_equal(np.asarray(same.params["b"]), np.asarray(pool.params["b"]))


def test_reservoir_pool_is_a_uniform_sample_of_the_history():
    cap, offered, trials = 4, 12, 600
    add = jax.jit(lambda pool, v, k: zpool.add(pool, _params(v), True, k))
    counts = np.zeros(offered)
    for t in range(trials):
        pool = zpool.init_pool(_params(0), cap)
        key = jax.random.PRNGKey(t)
        for v in range(1, offered):
            key, k = jax.random.split(key)
            pool = add(pool, v, k)
        assert int(pool.next) == offered and int(pool.size) == cap
        held = np.asarray(pool.params["b"][:, 0]).astype(int)
        assert len(set(held)) == cap  # distinct policies
        counts[held] += 1
    # every one of the 12 policies is kept with probability 4/12
    np.testing.assert_allclose(counts / trials, cap / offered, atol=0.08)


def test_pool_probabilities_by_mode():
    pool = zpool.init_pool(_params(0), 4)
    pool = zpool.add(zpool.add(pool, _params(1)), _params(2))  # slots 0, 1, 2 valid
    np.testing.assert_allclose(zpool.probabilities(pool, "uniform"), [1 / 3] * 3 + [0])
    pool = pool.replace(winrate=jnp.array([0.0, 0.5, 1.0, 0.0]))
    # (1 - x)^2 = 1, 0.25, 0 over the valid slots, mixed 10% uniform
    hard = np.array([1.0, 0.25, 0.0, 0.0]) / 1.25
    np.testing.assert_allclose(zpool.probabilities(pool, "pfsp", 0.1),
                               0.9 * hard + 0.1 * np.array([1, 1, 1, 0]) / 3, rtol=1e-6)
    pool = pool.replace(weights=jnp.array([0.0, 3.0, 1.0, 5.0]))  # slot 3 invalid: ignored
    np.testing.assert_allclose(zpool.probabilities(pool, "weights"), [0, 0.75, 0.25, 0])
    with pytest.raises(ValueError, match="mode"):
        zpool.probabilities(pool, "greedy")


def test_pool_sampling_follows_the_weights():
    pool = zpool.from_stack(jax.tree.map(lambda *x: jnp.stack(x), _params(0), _params(1),
                                         _params(2)), [0.2, 0.0, 0.8])
    idx = np.asarray(zpool.sample(pool, jax.random.PRNGKey(0), 20000, "weights"))
    np.testing.assert_allclose(np.bincount(idx, minlength=3) / idx.size, [0.2, 0, 0.8],
                               atol=0.015)
    got = zpool.gather(pool, jnp.array([2, 0]))
    np.testing.assert_array_equal(np.asarray(got["b"][:, 0]), [2, 0])


def test_winrate_ema_averages_repeats_and_ignores_masked():
    pool = zpool.init_pool(_params(0), 3)
    idx = jnp.array([1, 1, 2, 0])
    x = jnp.array([1.0, 0.0, 1.0, 0.0])
    mask = jnp.array([True, True, True, False])
    new = zpool.update_winrate(pool, idx, x, rate=0.5, mask=mask)
    # slot 1: mean 0.5 -> stays 0.5; slot 2: 0.5 -> 0.75; slot 0: masked, unchanged
    np.testing.assert_allclose(np.asarray(new.winrate), [0.5, 0.5, 0.75])


# ---- learner layouts --------------------------------------------------------------------------
def _biased(actor_params, action):
    """The same network with its output bias set to prefer ``action`` overwhelmingly."""
    p = jax.tree.map(lambda x: x, actor_params)
    last = sorted(p["params"])[-1]
    p["params"][last]["bias"] = jnp.zeros_like(p["params"][last]["bias"]).at[action].set(30.0)
    return p


def test_fsp_blocks_play_latest_against_the_pool():
    env = make("biased-rps")
    tr = Trainer(env, TrainConfig(env="biased-rps", algo="fsp", num_envs=20, groups=2))
    assert tr.lat == [slice(0, 10), slice(10, 20)] and tr.opp == [slice(10, 20), slice(0, 10)]
    ts = tr.init(jax.random.PRNGKey(0))
    latest = (_biased(ts.actor_params[0], 0), _biased(ts.actor_params[1], 1))
    pools = tuple(p.replace(params=jax.tree.map(lambda s, x: jnp.broadcast_to(x, s.shape),
                                                p.params, _biased(ts.actor_params[i], 2)))
                  for i, p in enumerate(ts.pools))
    ts = ts.replace(actor_params=latest, pools=pools)
    idx = tr.sample_opponents(ts, jax.random.PRNGKey(1))
    _, traj, stats = tr.rollout(ts, jax.random.PRNGKey(2), idx)
    a = np.asarray(traj.actions[0])
    # team 0 learns in envs 0-9 (latest: action 0) against team 1's pool (action 2) ...
    assert (a[:10, 0] == 0).all() and (a[:10, 1] == 2).all()
    # ... and team 1 learns in envs 10-19 (latest: action 1) against team 0's pool
    assert (a[10:, 1] == 1).all() and (a[10:, 0] == 2).all()


def test_each_team_learns_only_from_its_own_block():
    env = make("biased-rps")
    tr = Trainer(env, TrainConfig(env="biased-rps", algo="fsp", num_envs=20, groups=2,
                                  minibatches=2))
    ts = tr.init(jax.random.PRNGKey(0))
    ts1, metrics = jax.jit(tr.iterate)(ts)
    assert tr.n_team == 10  # T = 1 step x 10 envs per team
    for i in range(2):
        moved = jax.tree.map(lambda a, b: float(jnp.abs(a - b).max()), ts.actor_params[i],
                             ts1.actor_params[i])
        assert max(jax.tree.leaves(moved)) > 0
    assert float(metrics["row/episodes"]) == 10 and float(metrics["episodes"]) == 20


def test_exploit_layout_freezes_one_team():
    env = make("biased-rps")
    tr = Trainer(env, TrainConfig(env="biased-rps", algo="mappo", num_envs=20, groups=4),
                 frozen=(1, 3))
    assert tr.learning == (0,) and tr.lat == [slice(0, 20), None]
    ts = tr.init(jax.random.PRNGKey(0))
    ts1, _ = jax.jit(tr.iterate)(ts)
    same = jax.tree.map(lambda a, b: bool((a == b).all()), ts.actor_params[1],
                        ts1.actor_params[1])
    assert all(jax.tree.leaves(same))  # the frozen team never changes
    assert ts1.pools[1].capacity == 3


@pytest.mark.parametrize("algo, groups, msg", [("fsp", 3, "groups"), ("psro", 7, "groups")])
def test_groups_must_divide_the_envs(algo, groups, msg):
    with pytest.raises(ConfigError, match=msg):
        Trainer(make("predator-prey"), TrainConfig(algo=algo, groups=groups))


def test_pfsp_win_rate_maps_returns_onto_the_reward_range():
    env = make("predator-prey")  # bounds (0, 10) per step, horizon 80: returns in [0, 800]
    tr = Trainer(env, TrainConfig(algo="pfsp"))
    np.testing.assert_allclose(tr.win_rate(0, jnp.array([0.0, 200.0, 800.0, 900.0])),
                               [0, 0.25, 1, 1])
    np.testing.assert_allclose(tr.win_rate(1, jnp.array([0.0, -200.0, -800.0])), [1, 0.75, 0])


# ---- R-NaD -------------------------------------------------------------------------------------
def test_rnad_transform_is_zero_sum_and_vanishes_at_the_regulariser():
    env = make("biased-rps")
    tr = Trainer(env, TrainConfig(env="biased-rps", algo="rnad", num_envs=8, rnad_eta=0.5))
    ts = tr.init(jax.random.PRNGKey(0))
    obs = jnp.broadcast_to(env.observe(env.sample_initial_state(None)), (8, 2, 2))
    actions, _, logits = tr.act(ts.actor_params, jax.random.PRNGKey(1), obs)
    # the regularisation policy is the initial policy: no transform yet
    np.testing.assert_allclose(rnad.reward_terms(tr, ts, obs, actions, logits)[0], 0, atol=1e-6)
    # move team 0's policy away: its reward drops by eta * log(pi / pi_reg), team 1 gains it
    new0 = _biased(ts.actor_params[0], 2)
    ts2 = ts.replace(actor_params=(new0, ts.actor_params[1]), iteration=jnp.int32(49))
    actions, _, logits = tr.act(ts2.actor_params, jax.random.PRNGKey(1), obs)
    terms = np.asarray(rnad.reward_terms(tr, ts2, obs, actions, logits)[0])
    np.testing.assert_allclose(terms.sum(axis=1), 0, atol=1e-6)
    lp = jax.nn.log_softmax(tr.actors[0].logits(new0, obs[:, :1]))[:, 0]
    lr = jax.nn.log_softmax(tr.actors[0].logits(ts.actor_params[0], obs[:, :1]))[:, 0]
    a0 = np.asarray(actions[:, 0])
    want = -0.5 * (np.asarray(lp)[np.arange(8), a0] - np.asarray(lr)[np.arange(8), a0])
    np.testing.assert_allclose(terms[:, 0], want, rtol=1e-5, atol=1e-5)


def test_rnad_schedule_replaces_the_regulariser_every_interval():
    assert float(rnad.alpha(jnp.int32(0), 10)) == 0.0
    assert float(rnad.alpha(jnp.int32(5), 10)) == 1.0
    assert float(rnad.alpha(jnp.int32(12), 10)) == pytest.approx(0.4)
    st = rnad.init((_params(0), _params(0)))
    cur = (_params(1), _params(1))
    kept = rnad.schedule(st, cur, jnp.int32(3), 10)
    assert float(kept["reg"][0]["b"][0]) == 0.0
    moved = rnad.schedule(st, cur, jnp.int32(9), 10)
    assert float(moved["reg"][0]["b"][0]) == 1.0 and float(moved["prev"][0]["b"][0]) == 0.0


# ---- PSRO --------------------------------------------------------------------------------------
def test_psro_plan_splits_the_budget_and_refuses_a_tiny_one():
    tr = Trainer(make("predator-prey"), TrainConfig(algo="psro", psro_eval_episodes=10))
    spi = tr.steps_per_iteration  # 8000
    iters, bounds = psro.plan(tr, 30 * spi + 9 * 10 * 80)
    assert iters == 30 and bounds == [10, 20, 30]
    with pytest.raises(ConfigError, match="--steps"):
        psro.plan(tr, 2 * spi)
    est = psro.PayoffEstimator.__new__(psro.PayoffEstimator)
    est.pairs = 5
    rows, cols, real = est.pairs_for(2)
    assert real == 3 and list(zip(rows[:3], cols[:3], strict=True)) == [(2, 1), (2, 2), (1, 2)]


def test_psro_generation_fills_the_payoff_matrix_and_solves_it():
    env = make("biased-rps")
    cfg = TrainConfig(env="biased-rps", algo="psro", num_envs=20, groups=2, psro_population=2,
                      psro_eval_episodes=200)
    tr = Trainer(env, cfg)
    ts = jax.vmap(tr.init)(jax.random.PRNGKey(0)[None])
    # make the policies pure: generation 1 stores (row: rock, column: paper)
    ts = ts.replace(actor_params=(jax.vmap(lambda p: _biased(p, 0))(ts.actor_params[0]),
                                  jax.vmap(lambda p: _biased(p, 1))(ts.actor_params[1])))
    est = psro.PayoffEstimator(tr)
    ts = psro.end_generation(est, ts, 1, jax.random.PRNGKey(1))
    a = env.game.payoff
    assert float(ts.payoff[0, 1, 1]) == pytest.approx(a[0, 1])
    np.testing.assert_allclose(ts.pools[0].weights[0], [0, 1, 0])
    assert int(ts.extra_steps[0]) == 1 * 200 * env.horizon
    # generation 2: row paper, column scissors -> a 2x2 meta-game solved exactly
    ts = ts.replace(actor_params=(jax.vmap(lambda p: _biased(p, 1))(ts.actor_params[0]),
                                  jax.vmap(lambda p: _biased(p, 2))(ts.actor_params[1])))
    ts = psro.end_generation(est, ts, 2, jax.random.PRNGKey(2))
    m = np.asarray(ts.payoff[0, 1:, 1:])
    np.testing.assert_allclose(m, a[np.ix_([0, 1], [1, 2])], atol=1e-6)
    from zacl.zerosum.nash import solve_zero_sum

    x, y, _ = solve_zero_sum(m)
    np.testing.assert_allclose(ts.pools[0].weights[0, 1:], x, atol=1e-6)
    np.testing.assert_allclose(ts.pools[1].weights[0, 1:], y, atol=1e-6)
    assert int(ts.extra_steps[0]) == 4 * 200 * env.horizon  # 1 + 3 pairs
