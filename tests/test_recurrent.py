"""Recurrent policies (network=mlp_lstm / attention_lstm): memory reset at every episode
start, the chunked PPO update, the memory task, exact resume, schemes and best responses."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zacl.config import ConfigError, TrainConfig, apply_overrides, validate
from zacl.envs import make
from zacl.networks.heads import logp_heads
from zacl.networks.recurrent import RecurrentActor, reset_carry
from zacl.trainer import Trainer

SMALL = dict(num_envs=8, rollout_len=20, chunk_len=10, hidden=(16,), epochs=1, minibatches=2)


def _trainer(env_name="memory-cue", algo="mappo", **kw):
    cfg = TrainConfig.for_env(env_name, algo, **{"network": "mlp_lstm", **SMALL, **kw})
    return Trainer(make(env_name, **cfg.env_kwargs), cfg)


def _sharpen(params, scale=200.0):
    """The actor with its head scaled up, so that the carry visibly moves the logits."""
    return jax.tree_util.tree_map_with_path(
        lambda p, x: x * scale if "head" in jax.tree_util.keystr(p) else x, params)


def test_reset_carry_zeroes_exactly_the_started_rows():
    c = (jnp.ones((3, 2, 4)), 2 * jnp.ones((3, 2, 4)))
    out = reset_carry(c, jnp.array([False, True, False]))
    for x, v in zip(out, (1.0, 2.0), strict=True):
        np.testing.assert_array_equal(np.asarray(x[1]), 0.0)
        np.testing.assert_array_equal(np.asarray(x)[[0, 2]], v)


def test_feed_forward_actors_have_an_empty_carry():
    tr = _trainer(network="mlp")
    ts = tr.init(jax.random.PRNGKey(0))
    assert jax.tree.leaves(ts.hidden) == []
    assert not tr.learner.recurrent


def _replay_logp(actor, params, carry0, obs, start, actions, dims):
    """Step the actor by hand along one env's trajectory (a Python loop, no scan)."""
    c, out = carry0, []
    apply = jax.jit(actor.net.apply)
    for t in range(obs.shape[0]):
        if bool(start[t]):
            c = jax.tree.map(jnp.zeros_like, c)
        c, lo = apply(params, c, obs[t], actor._ids)
        out.append(logp_heads(lo, actions[t], dims)[0])
    return jnp.stack(out)


@pytest.mark.parametrize("p_exp", [pytest.param(0.0, marks=pytest.mark.slow), 1.0])
def test_hidden_state_is_reset_exactly_where_episodes_start(p_exp):
    # memory-cue episodes of 7 steps cross the rollouts of 20 steps (the carry is handed
    # over) and the chunks of 10; with p_exp = 1 every start is drawn from the buffer
    tr = _trainer(algo="zacl", p_exp=p_exp, capacity=64, max_insert=16, delta=0.1,
                  env_kwargs={"delay": 6})
    ts = tr.init(jax.random.PRNGKey(0))
    ts = ts.replace(actor_params=tuple(_sharpen(p) for p in ts.actor_params))
    ts, _ = jax.jit(tr.iterate)(ts)  # fills the buffer, leaves the carry mid-rollout
    (_, _, _, _, hidden), traj, stats = jax.jit(lambda s: tr.rollout(s, jax.random.PRNGKey(3)))(ts)
    if p_exp == 1.0:
        assert float(stats["from_buffer"]) == float(stats["starts"]) > 0
    done = np.asarray(traj.terminated | traj.truncated)
    start = np.asarray(traj.start)
    np.testing.assert_array_equal(start[0], np.asarray(ts.fresh))
    assert not start[0].all() and start.any(axis=0).all()  # carried over, and reset later
    np.testing.assert_array_equal(start[1:], done[:-1])
    actor, dims = tr.actors[0], tr.dims
    for b in range(tr.B):
        c0 = jax.tree.map(lambda x, b=b: x[0, b], traj.hidden[0])
        want = _replay_logp(actor, ts.actor_params[0], c0, traj.obs[:, b, :1], start[:, b],
                            traj.actions[:, b, :1], dims)
        np.testing.assert_allclose(np.asarray(traj.logp[:, b, :1]), np.asarray(want),
                                   rtol=1e-5, atol=1e-5)
        # and the carry handed to the next rollout is the one this env's episode built
        c = jax.tree.map(lambda x, b=b: x[-1, b], traj.hidden[0])
        if start[-1, b]:
            c = jax.tree.map(jnp.zeros_like, c)
        c, _ = actor.net.apply(ts.actor_params[0], c, traj.obs[-1, b, :1], actor._ids)
        for x, y in zip(c, hidden["actors"][0], strict=True):
            np.testing.assert_allclose(np.asarray(x), np.asarray(y[b]), rtol=1e-5, atol=1e-6)
    # without the resets the same actions get other probabilities: the reset is what we saw
    c0 = jax.tree.map(lambda x: x[0, 0], traj.hidden[0])
    no_reset = _replay_logp(actor, ts.actor_params[0], c0, traj.obs[:, 0, :1],
                            np.zeros(tr.T, bool), traj.actions[:, 0, :1], dims)
    assert np.abs(np.asarray(no_reset) - np.asarray(traj.logp[:, 0, :1])).max() > 1e-3


def test_chunked_loss_equals_backprop_through_the_hand_built_chunk():
    actor = RecurrentActor(obs_dim=3, n_agents=2, num_actions=3, hidden=(8,), lstm_size=6)
    params = _sharpen(actor.init(jax.random.PRNGKey(0)), 50.0)
    L, mb = 7, 3
    k = jax.random.split(jax.random.PRNGKey(1), 5)
    obs = jax.random.normal(k[0], (mb, L, 2, 3))
    start = jnp.zeros((mb, L), bool).at[0, 3].set(True).at[2, 0].set(True)
    h0 = tuple(jax.random.normal(kk, (mb, 2, 6)) for kk in k[1:3])
    actions = jax.random.randint(k[3], (mb, L, 2), 0, 3)
    old_logp = jnp.full((mb, L, 2), -1.1)
    adv = jax.random.normal(k[4], (mb, L))
    tr = _trainer()
    tr.learner.actors[0] = actor

    def chunked(p):
        return tr.learner._actor_loss(0, p, obs, actions, old_logp, adv, 0.01, (h0, start))[0]

    def by_hand(p):  # every chunk stepped alone, from its own first carry, in Python
        logp, ent = [], []
        for j in range(mb):
            c = jax.tree.map(lambda x, j=j: x[j], h0)
            for t in range(L):
                if bool(start[j, t]):
                    c = jax.tree.map(jnp.zeros_like, c)
                c, lo = actor.net.apply(p, c, obs[j, t], actor._ids)
                lp, e = logp_heads(lo, actions[j, t], (3,))
                logp.append(lp)
                ent.append(e)
        logp = jnp.stack(logp).reshape(mb, L, 2)
        ent = jnp.stack(ent).mean()
        ratio = jnp.exp(logp - old_logp)
        a = adv[..., None]
        surr = jnp.minimum(ratio * a, jnp.clip(ratio, 0.8, 1.2) * a)
        return -surr.mean() - 0.01 * ent

    np.testing.assert_allclose(float(chunked(params)), float(by_hand(params)), rtol=1e-5)
    g1, g2 = jax.grad(chunked)(params), jax.grad(by_hand)(params)
    for x, y in zip(jax.tree.leaves(g1), jax.tree.leaves(g2), strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=2e-4, atol=1e-6)
    assert max(float(jnp.abs(x).max()) for x in jax.tree.leaves(g1)) > 1e-3


def test_update_replays_the_rollout_from_the_stored_chunk_carries():
    # with a vanishing learning rate the update's recomputed log-probabilities are the
    # rollout's: approx_kl ~ 0 only if every chunk starts from the carry it had
    tr = _trainer(lr=1e-12, epochs=2, env_kwargs={"delay": 6})  # chunks cross episodes
    ts = tr.init(jax.random.PRNGKey(0))
    ts = ts.replace(actor_params=tuple(_sharpen(p) for p in ts.actor_params))
    _, traj, _ = jax.jit(lambda s: tr.rollout(s, jax.random.PRNGKey(1)))(ts)
    upd = jax.jit(lambda s, t: tr.learner.update(s, t, jax.random.PRNGKey(2))[1])
    kl = float(upd(ts, traj)["recaller/approx_kl"])
    assert abs(kl) < 1e-5
    wrong = traj._replace(hidden=jax.tree.map(lambda x: x + 1.0, traj.hidden))
    assert abs(float(upd(ts, wrong)["recaller/approx_kl"])) > 100 * max(abs(kl), 1e-7)


def test_recurrent_config_errors():
    with pytest.raises(ConfigError, match="chunk_len"):
        _trainer(rollout_len=15)  # 15 steps are not chunks of 10
    with pytest.raises(ConfigError, match="--set network"):
        validate(apply_overrides(TrainConfig(), ["network=gru"]))
    with pytest.raises(ConfigError, match="--set frozen_network"):
        validate(apply_overrides(TrainConfig(), ["frozen_network=lstm"]))
    with pytest.raises(ConfigError, match="entity_layout"):
        _trainer(network="attention_lstm")  # memory-cue has no entities


@pytest.mark.slow  # CI time; R-NaD's carries and the pools' memory are tested below in CI
@pytest.mark.parametrize("algo", ["fsp", "rnad", "psro"])
def test_recurrent_policies_train_under_every_scheme(algo):
    tr = _trainer("predator-prey", algo, groups=2, env_kwargs={"horizon": 20},
                  snapshot_every=1, psro_population=2)
    ts = tr.init(jax.random.PRNGKey(0))
    ts, m = jax.jit(lambda s: tr.iterate_many(s, 2))(ts)
    for k, v in m.items():
        assert np.all(np.isfinite(np.asarray(v))), k
    assert jax.tree.leaves(ts.hidden["actors"])
    if algo == "rnad":  # the regularisation policies carry their own memory
        assert jax.tree.leaves(ts.hidden["reward"])


def test_rnad_transform_of_recurrent_policies_vanishes_at_the_regulariser():
    tr = _trainer("predator-prey", "rnad", env_kwargs={"horizon": 20})
    ts = tr.init(jax.random.PRNGKey(0))
    ts = ts.replace(actor_params=tuple(_sharpen(p) for p in ts.actor_params))
    ts = ts.replace(rnad={"reg": ts.actor_params, "prev": ts.actor_params})
    from zacl.zerosum import rnad

    _, traj, _ = jax.jit(lambda s: tr.rollout(s, jax.random.PRNGKey(1)))(ts)
    # at a step deep in the rollout, the regularisers (= the acting policies) with the
    # acting policies' memory give a zero transform; with other memory they do not
    t = tr.T - 1
    obs, start = traj.obs[t], traj.start[t]
    carry = jax.tree.map(lambda x: x[t], traj.hidden)
    _, _, logits, _ = tr.learner.act_step(ts.actor_params, jax.random.PRNGKey(2), obs,
                                          (None, None), carry, start)
    terms, new = rnad.reward_terms(tr, ts, obs, traj.actions[t], logits,
                                   {"reg": carry, "prev": carry}, start)
    np.testing.assert_allclose(np.asarray(terms), 0.0, atol=1e-4)
    assert jax.tree.structure(new["reg"]) == jax.tree.structure(carry)
    zero = jax.tree.map(jnp.zeros_like, carry)
    terms, _ = rnad.reward_terms(tr, ts, obs, traj.actions[t], logits,
                                 {"reg": zero, "prev": zero}, start)
    assert np.abs(np.asarray(terms)).max() > 1e-3


@pytest.mark.slow  # three training runs: ~1-3 min on 2 cores
def test_resume_of_a_recurrent_run_is_exact(tmp_path):
    from zacl import checkpoint
    from zacl.train import Run, load_run, train

    cfg = TrainConfig.for_env("memory-cue", "zacl", **{**SMALL, "network": "mlp_lstm",
                                                       "iters_per_call": 2,
                                                       "checkpoint_every": 1,
                                                       "capacity": 64, "delta": 0.1})
    spi = cfg.num_envs * cfg.rollout_len
    a, b = tmp_path / "a", tmp_path / "b"
    train(Run(cfg, 1, 4 * spi, str(a)), progress=False, evaluate=False)
    train(load_run(str(a), 8 * spi), resume=True, progress=False, evaluate=False)
    train(Run(cfg, 1, 8 * spi, str(b)), progress=False, evaluate=False)
    states = []
    for d in (a, b):
        run = load_run(str(d))
        states.append(checkpoint.load(run.path("checkpoint.npz"), run.init_state())[0])
    assert jax.tree.leaves(states[0].hidden)  # the memory is checkpointed ...
    for x, y in zip(jax.tree.leaves(states[0]), jax.tree.leaves(states[1]), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))  # ... and resumed


@pytest.mark.slow  # one training run and two best responses: ~1-2 min on 2 cores
def test_best_response_may_be_recurrent_or_not_against_a_recurrent_policy(tmp_path):
    from zacl.evaluation.exploit import br_config, exploit
    from zacl.train import Run, train

    cfg = TrainConfig.for_env("memory-cue", "mappo", **{**SMALL, "network": "mlp_lstm"})
    src = tmp_path / "src"
    train(Run(cfg, 1, 2 * 160, str(src)), progress=False, evaluate=False)
    same = br_config(cfg, 1)  # (also checked without training below, in CI)
    assert same.network == "mlp_lstm" and same.frozen_network == ""
    ff = br_config(cfg, 1, ["network=mlp"])
    assert ff.network == "mlp" and ff.frozen_network == "mlp_lstm"
    for name, over in (("rec", []), ("ff", ["network=mlp"])):
        r = exploit(str(src), "adversary", 2 * 160, str(tmp_path / name), overrides=over,
                    progress=False, log=lambda *a: None)
        assert np.isfinite(r["br_return_mean"]), r


def test_br_config_keeps_the_frozen_network():
    from zacl.evaluation.exploit import br_config

    cfg = TrainConfig.for_env("memory-cue", "zacl", **{**SMALL, "network": "mlp_lstm",
                                                        "lstm_size": 12})
    same = br_config(cfg, 1)
    assert (same.network, same.frozen_network, same.lstm_size) == ("mlp_lstm", "", 12)
    ff = br_config(cfg, 1, ["network=mlp"])
    assert (ff.network, ff.frozen_network) == ("mlp", "mlp_lstm")
    tr = Trainer(make("memory-cue"), ff, frozen=(1, 1))
    assert tr.actors[1].recurrent and not tr.actors[0].recurrent
    assert not tr.learner.recurrent  # only the best response learns, and it has no memory
    ts = tr.init(jax.random.PRNGKey(0))
    _, m = jax.jit(tr.iterate)(ts)
    assert np.isfinite(float(m["recaller/approx_kl"]))


@pytest.mark.slow
def test_memory_task_is_solved_by_the_lstm_and_not_by_the_mlp():
    """The cue is seen at t = 0 and answered at t = 4: the LSTM policy learns it (measured:
    mean return ~1.0 after 75-100 iterations), the feed-forward one stays at chance (0)."""
    out = {}
    for net in ("mlp_lstm", "mlp"):
        cfg = TrainConfig.for_env("memory-cue", "mappo", network=net)
        tr = Trainer(make("memory-cue"), cfg)
        ts = tr.init(jax.random.PRNGKey(0))
        ts, _ = jax.jit(lambda s, tr=tr: tr.iterate_many(s, 150))(ts)
        _, m = jax.jit(lambda s, tr=tr: tr.iterate_many(s, 10))(ts)
        out[net] = float(np.sum(m["recaller/return_sum"]) / np.sum(m["recaller/episodes"]))
        if net == "mlp_lstm":  # the evaluation players carry the memory too
            from zacl.evaluation.play import versus_random

            ev = versus_random(tr, ts.actor_params, jax.random.PRNGKey(1), episodes=1000)
            out["eval"] = ev["trained_vs_random"]["team0_return_mean"]
    assert out["mlp_lstm"] > 0.9 and out["eval"] > 0.9, out
    assert abs(out["mlp"]) < 0.2, out


def test_attention_lstm_matches_the_paper_table3_shape():
    env = make("hide-and-seek")
    cfg = TrainConfig.for_env("hide-and-seek", "zacl", network="attention_lstm")
    tr = Trainer(env, dataclasses.replace(cfg, num_envs=4, rollout_len=10))
    assert tr.actors[0].lstm_size == 256 and cfg.chunk_len == 10
    p = tr.actors[0].init(jax.random.PRNGKey(0))
    assert p["params"]["lstm"]["hi"]["kernel"].shape == (256, 256)
    assert "trunk" in p["params"]


def test_rnad_carries_move_with_the_regularisation_policies():
    from zacl.zerosum import rnad

    c = lambda v: ((jnp.full((2, 1, 3), v), jnp.full((2, 1, 3), v)),)  # noqa: E731
    carry, acting = {"reg": c(1.0), "prev": c(2.0)}, c(3.0)
    same = rnad.schedule_carry(carry, acting, jnp.int32(3), 50)  # mid-interval: unchanged
    swap = rnad.schedule_carry(carry, acting, jnp.int32(49), 50)  # the interval's last one
    assert float(same["reg"][0][0][0, 0, 0]) == 1.0 and float(same["prev"][0][0][0, 0, 0]) == 2.0
    assert float(swap["reg"][0][0][0, 0, 0]) == 3.0 and float(swap["prev"][0][0][0, 0, 0]) == 1.0
    assert rnad.schedule_carry((), acting, jnp.int32(49), 50) == ()


def test_a_newly_drawn_pool_opponent_starts_without_memory():
    tr = _trainer("predator-prey", "fsp", groups=2, env_kwargs={"horizon": 20})
    ts = tr.init(jax.random.PRNGKey(0))
    lg = tr.league
    ones = jax.tree.map(jnp.ones_like, ts.hidden["actors"])
    ts = ts.replace(hidden=dict(ts.hidden, actors=ones,
                                opp=(jnp.array([3, 4], jnp.int32), jnp.array([5, 6], jnp.int32))))
    out = lg.opponent_memory(ts, [jnp.array([3, 9], jnp.int32), jnp.array([5, 6], jnp.int32)])
    h0 = np.asarray(out.hidden["actors"][0][0])  # team 0's carry, (B, n, H)
    blk, half = lg.opp[0], (lg.opp[0].stop - lg.opp[0].start) // 2
    assert (h0[blk.start:blk.start + half] == 1).all()  # group 0 drew the same slot
    assert (h0[blk.start + half:blk.stop] == 0).all()  # group 1 drew another one: reset
    assert (np.delete(h0, np.arange(blk.start, blk.stop), axis=0) == 1).all()  # latest
    assert (np.asarray(out.hidden["actors"][1][0]) == 1).all()  # team 1: no change
    np.testing.assert_array_equal(np.asarray(out.hidden["opp"][0]), [3, 9])


def test_br_config_refuses_to_resize_the_frozen_network():
    from zacl.evaluation.exploit import br_config

    cfg = TrainConfig.for_env("memory-cue", "zacl", **{**SMALL, "network": "mlp_lstm",
                                                        "lstm_size": 12})
    with pytest.raises(ConfigError, match="lstm_size=12"):
        br_config(cfg, 1, ["lstm_size=16"])
    assert br_config(cfg, 1, ["embed=64"]).embed == 64  # not used by an mlp_lstm
